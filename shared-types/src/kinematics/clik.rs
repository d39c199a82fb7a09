//! Closed-loop inverse kinematics (CLIK) by damped least squares, for the catching-point selection
//! of section V-E: each candidate point is solved warm-started from the solution of the previous
//! one, so a few iterations suffice (the paper's footnote 2).

use super::{CameraJacobian, JointVector, SmartSixOnTrack, TRACK_INDEX};
use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, Unit, Vector3, Vector6};

/// What the camera frame must reach.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClikTarget {
    /// The full pose of the camera frame in the world.
    CameraPose(Isometry3<f64>),
    /// The camera origin and the direction of its optical (approach) axis; the roll about that
    /// axis is left free, which is what catching needs: the gripper must face the ball's path.
    CameraPositionAndAxis {
        /// Where the camera origin must be, world frame, metres.
        position_in_world: Point3<f64>,
        /// Where the optical axis must point, world frame.
        approach_in_world: Unit<Vector3<f64>>,
    },
}

/// Tuning of [`SmartSixOnTrack::clik`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClikOptions {
    /// Most damped least-squares steps (accepted or rejected) before giving up.
    pub max_iterations: u32,
    /// Converged when the camera origin is this close to the target, metres.
    pub position_tolerance_m: f64,
    /// Converged when the orientation (or the approach axis) is this close, radians.
    pub orientation_tolerance_rad: f64,
    /// Initial damping λ of `Δq = W⁻¹Jᵀ(J W⁻¹ Jᵀ + λ²I)⁻¹ e`; it adapts between steps.
    pub initial_damping: f64,
    /// Largest change of any axis in one step (rad for joints, m for the track), which keeps the
    /// linearisation honest far from the target.
    pub max_step: f64,
    /// Weight of track motion relative to joint motion (`W = diag(1, …, 1, w)`): above 1 the
    /// solver prefers the joints, as the paper does because the track is much slower.
    pub track_weight: f64,
}

impl Default for ClikOptions {
    fn default() -> Self {
        Self {
            max_iterations: 200,
            position_tolerance_m: 1e-6,
            orientation_tolerance_rad: 1e-6,
            initial_damping: 0.05,
            max_step: 0.2,
            track_weight: 4.0,
        }
    }
}

/// A converged CLIK solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClikSolution {
    /// The joint vector, within the position limits.
    pub q: JointVector,
    /// Damped least-squares steps taken (accepted or rejected).
    pub iterations: u32,
    /// Remaining distance of the camera origin from the target, metres.
    pub position_residual_m: f64,
    /// Remaining orientation (or approach-axis) error, radians.
    pub orientation_residual_rad: f64,
}

/// Why [`SmartSixOnTrack::clik`] gave no solution.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ClikError {
    /// The start configuration, the target or the options hold a NaN or an infinity, or the
    /// options' step or track weight is not positive.
    #[error(
        "CLIK: the start configuration, the target or the options are not finite, \
         or max_step / track_weight are not positive"
    )]
    InvalidInput,
    /// The tolerance was not reached within the iteration budget: the target is out of reach
    /// (or beyond the joint limits), or too far from the start for the budget.
    #[error(
        "CLIK did not converge in {iterations} iterations: \
         position residual {position_residual_m} m, \
         orientation residual {orientation_residual_rad} rad"
    )]
    NotConverged {
        /// Steps taken.
        iterations: u32,
        /// Distance of the camera origin from the target at the closest configuration, metres.
        position_residual_m: f64,
        /// Orientation error at the closest configuration, radians.
        orientation_residual_rad: f64,
        /// The closest configuration found (within the limits).
        closest: JointVector,
    },
}

/// Smallest and largest damping of the adaptive schedule.
const MIN_DAMPING: f64 = 1e-9;
const MAX_DAMPING: f64 = 1e3;

/// Task error at one configuration, `e = [p_d − p_c; e_o]`, and its residuals.
struct TaskError {
    error: Vector6<f64>,
    position_residual_m: f64,
    orientation_residual_rad: f64,
}

impl TaskError {
    fn cost(&self) -> f64 {
        self.error.norm_squared()
    }
}

impl SmartSixOnTrack {
    /// Solves the inverse kinematics of the camera frame from the warm start `q_start`.
    ///
    /// Damped least squares with an adaptive damping (a Levenberg–Marquardt schedule): a step
    /// `Δq = W⁻¹Jᵀ(J W⁻¹ Jᵀ + λ²I)⁻¹ e` is kept only if it lowers `‖e‖²`, and λ shrinks after a
    /// kept step and grows after a rejected one. The position error is `e_p = p_d − p_c`; the
    /// orientation error is `e_o = θ·u` with `θ·u` the axis-angle of `R_d R_cᵀ` for a full pose,
    /// or, for an approach axis, `θ·(z_c × z_d)/‖z_c × z_d‖` with `θ = ∠(z_c, z_d)`, the angular
    /// rows of J then projected on the plane normal to `z_c` (the roll is free). After every step
    /// each axis is clamped into its position range.
    pub fn clik(
        &self,
        target: &ClikTarget,
        q_start: &JointVector,
        options: &ClikOptions,
    ) -> Result<ClikSolution, ClikError> {
        if !inputs_are_valid(target, q_start, options) {
            return Err(ClikError::InvalidInput);
        }
        let mut inverse_weights = JointVector::repeat(1.0);
        inverse_weights[TRACK_INDEX] = 1.0 / options.track_weight;

        let mut q = self.clamp_positions(q_start);
        let mut current = self.task_error(target, &q);
        let mut damping = options.initial_damping.max(MIN_DAMPING);
        let mut iterations = 0;
        while !converged(&current, options) && iterations < options.max_iterations {
            iterations += 1;
            let jacobian = self.task_jacobian(target, &q);
            let mut weighted = jacobian;
            for (mut column, weight) in weighted.column_iter_mut().zip(inverse_weights.iter()) {
                column *= *weight;
            }
            let normal: Matrix6<f64> =
                weighted * jacobian.transpose() + Matrix6::identity() * damping * damping;
            let Some(cholesky) = normal.cholesky() else {
                damping = (damping * 10.0).min(MAX_DAMPING);
                continue;
            };
            let mut step: JointVector = weighted.transpose() * cholesky.solve(&current.error);
            let largest = step.amax();
            if largest > options.max_step {
                step *= options.max_step / largest;
            }
            let q_trial = self.clamp_positions(&(q + step));
            let trial = self.task_error(target, &q_trial);
            if trial.cost() < current.cost() {
                q = q_trial;
                current = trial;
                damping = (damping * 0.3).max(MIN_DAMPING);
            } else {
                damping = (damping * 4.0).min(MAX_DAMPING);
            }
        }
        if converged(&current, options) {
            Ok(ClikSolution {
                q,
                iterations,
                position_residual_m: current.position_residual_m,
                orientation_residual_rad: current.orientation_residual_rad,
            })
        } else {
            Err(ClikError::NotConverged {
                iterations,
                position_residual_m: current.position_residual_m,
                orientation_residual_rad: current.orientation_residual_rad,
                closest: q,
            })
        }
    }

    fn task_error(&self, target: &ClikTarget, q: &JointVector) -> TaskError {
        let world_from_camera = self.world_from_camera(q);
        let camera_in_world = world_from_camera.translation.vector;
        let (position_error, orientation_error, orientation_residual_rad) = match target {
            ClikTarget::CameraPose(desired) => {
                let rotation_error = desired.rotation * world_from_camera.rotation.inverse();
                (
                    desired.translation.vector - camera_in_world,
                    rotation_error.scaled_axis(),
                    rotation_error.angle(),
                )
            }
            ClikTarget::CameraPositionAndAxis {
                position_in_world,
                approach_in_world,
            } => {
                let approach = world_from_camera.rotation * Vector3::z();
                let (error, angle) = axis_error(&approach, approach_in_world, || {
                    world_from_camera.rotation * Vector3::x()
                });
                (position_in_world.coords - camera_in_world, error, angle)
            }
        };
        let mut error = Vector6::zeros();
        error.fixed_rows_mut::<3>(0).copy_from(&position_error);
        error.fixed_rows_mut::<3>(3).copy_from(&orientation_error);
        TaskError {
            error,
            position_residual_m: position_error.norm(),
            orientation_residual_rad,
        }
    }

    fn task_jacobian(&self, target: &ClikTarget, q: &JointVector) -> CameraJacobian {
        let mut jacobian = self.camera_jacobian(q);
        if let ClikTarget::CameraPositionAndAxis { .. } = target {
            // ż_c = ω × z_c: only the part of ω normal to z_c turns the approach axis.
            let approach = self.world_from_camera(q).rotation * Vector3::z();
            let projector = Matrix3::identity() - approach * approach.transpose();
            let angular = projector * jacobian.fixed_rows::<3>(3);
            jacobian.fixed_rows_mut::<3>(3).copy_from(&angular);
        }
        jacobian
    }
}

/// Rotation vector turning `current` onto `desired` about their common normal, and its angle.
/// For opposite axes any normal works: `fallback_normal` supplies one normal to `current`.
fn axis_error(
    current: &Vector3<f64>,
    desired: &Unit<Vector3<f64>>,
    fallback_normal: impl Fn() -> Vector3<f64>,
) -> (Vector3<f64>, f64) {
    let cross = current.cross(desired);
    let sine = cross.norm();
    let angle = sine.atan2(current.dot(desired));
    if sine > 1e-12 {
        (cross * (angle / sine), angle)
    } else if angle < 1.0 {
        (Vector3::zeros(), angle)
    } else {
        (fallback_normal() * angle, angle)
    }
}

fn converged(current: &TaskError, options: &ClikOptions) -> bool {
    current.position_residual_m <= options.position_tolerance_m
        && current.orientation_residual_rad <= options.orientation_tolerance_rad
}

fn inputs_are_valid(target: &ClikTarget, q_start: &JointVector, options: &ClikOptions) -> bool {
    let target_finite = match target {
        ClikTarget::CameraPose(pose) => {
            pose.translation.vector.iter().all(|v| v.is_finite())
                && pose.rotation.coords.iter().all(|v| v.is_finite())
        }
        ClikTarget::CameraPositionAndAxis {
            position_in_world,
            approach_in_world,
        } => position_in_world
            .iter()
            .chain(approach_in_world.iter())
            .all(|v| v.is_finite()),
    };
    let option_values = [
        options.position_tolerance_m,
        options.orientation_tolerance_rad,
        options.initial_damping,
        options.max_step,
        options.track_weight,
    ];
    target_finite
        && q_start.iter().all(|v| v.is_finite())
        && option_values.iter().all(|v| v.is_finite())
        && options.max_step > 0.0
        && options.track_weight > 0.0
}
