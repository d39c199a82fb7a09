//! Eq. 24 within the joint limits: the camera twist resolved into the next joint velocities that
//! every axis can actually reach this cycle.
//!
//! Eq. 24, `q̇ = J#·v + (I − J#J)·q̇_r`, asks for whatever joint velocities the twist needs; a
//! limiter applied afterwards either scales the whole vector by its worst axis (then one hopeless
//! axis — the slow track, a wrist turning to re-centre the ball — stops the whole camera) or
//! clamps axes one by one (then the camera moves in a direction nobody asked for). Both are what
//! made the camera lag its path by a tenth of a metre in the closed loop. Here the limits are part
//! of the resolution, in the manner of saturation in the null space (Flacco, De Luca and Khatib,
//! 2012): the axes whose request leaves their window `[low, high]` (acceleration, speed and
//! braking bounds of [`crate::limits`]) are fixed at the window's edge, one at a time, the worst
//! first, and the rest of the twist — `v − J_fixed·q̇_fixed` — is resolved again on the axes
//! still free. The result is, among the velocities the robot can reach, close to the least-squares
//! best camera twist.
//!
//! Two weights shape that least-squares sense:
//! - the **track weight** `w` of `W = diag(1, …, 1, w)`: the slow track moves less (VIII);
//! - the **rotation weight** `ρ` (m): the task error is `‖Δṗ‖² + ρ²‖Δω‖²`, so when not everything
//!   is reachable the translation, which decides the catch, is served first, while the
//!   rotation keeps its share (the image loop of eq. 21 corrects what is left).
//!
//! **Damping near singularities.** `J# = W⁻¹Jᵀ(JW⁻¹Jᵀ + λ²I)⁻¹` with `λ² = λ₀² +
//! λ_max²·(1 − σ²/ε²)` when the smallest singular value `σ` of the weighted task Jacobian is below
//! `ε` (Chiaverini's singular region), `λ₀²` elsewhere: joint speeds stay bounded where the arm
//! is nearly stretched, at the cost of the twist's component along the singular direction.
//!
//! No allocation: every matrix is fixed-size.

use crate::limits::VelocityWindow;
use nalgebra::{Matrix6, Vector6};
use shared_types::kinematics::{AXES, CameraJacobian, JointVector, TRACK_INDEX};

/// Tuning of the resolution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResolutionTuning {
    /// `λ₀`, the damping everywhere.
    pub damping: f64,
    /// `λ_max`, the extra damping at a singularity.
    pub singular_damping: f64,
    /// `ε`, the smallest singular value below which the extra damping starts.
    pub singular_region: f64,
    /// `w`, the weight of track motion (above 1: the track moves less).
    pub track_weight: f64,
    /// `ρ` (m), the weight of the angular part of the twist against the linear part.
    pub rotation_weight_m: f64,
}

/// The resolved joint velocities.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resolved {
    /// The next joint velocities, inside the window.
    pub velocities: JointVector,
    /// How many axes ended at the edge of their window.
    pub saturated_axes: usize,
}

/// Resolves `twist` (`[ṗ_c; ω_c]`, world) with the secondary velocities `secondary` (`q̇_r` of
/// eq. 24) into velocities inside `window`. Non-finite inputs resolve to the window's velocity
/// closest to rest.
pub fn resolve_within(
    jacobian: &CameraJacobian,
    twist: &Vector6<f64>,
    secondary: &JointVector,
    window: &VelocityWindow,
    tuning: &ResolutionTuning,
) -> Resolved {
    let rest = window
        .low
        .zip_map(&window.high, |lo, hi| 0.0_f64.max(lo).min(hi));
    let finite = jacobian.iter().all(|v| v.is_finite())
        && twist.iter().all(|v| v.is_finite())
        && secondary.iter().all(|v| v.is_finite());
    if !finite {
        return Resolved {
            velocities: rest,
            saturated_axes: AXES,
        };
    }
    let rho = tuning.rotation_weight_m;
    let task_weights = Vector6::new(1.0, 1.0, 1.0, rho, rho, rho);
    let weighted_jacobian = CameraJacobian::from_fn(|r, c| jacobian[(r, c)] * task_weights[r]);
    let weighted_twist = twist.component_mul(&task_weights);
    let mut inverse_weights = JointVector::repeat(1.0);
    inverse_weights[TRACK_INDEX] = 1.0 / tuning.track_weight.max(f64::MIN_POSITIVE);
    let damping2 = damping_squared(&weighted_jacobian, &inverse_weights, tuning);

    let mut fixed = [false; AXES];
    let mut velocities = JointVector::zeros();
    for _ in 0..=AXES {
        let mut free_jacobian = weighted_jacobian;
        let mut residual = weighted_twist;
        let mut free_secondary = *secondary;
        for i in 0..AXES {
            if fixed[i] {
                residual -= weighted_jacobian.column(i) * velocities[i];
                free_jacobian.column_mut(i).fill(0.0);
                free_secondary[i] = 0.0;
            }
        }
        let mut scaled = free_jacobian;
        for (mut column, weight) in scaled.column_iter_mut().zip(inverse_weights.iter()) {
            column *= *weight;
        }
        let normal: Matrix6<f64> =
            scaled * free_jacobian.transpose() + Matrix6::identity() * damping2;
        let Some(cholesky) = normal.cholesky() else {
            break;
        };
        let multipliers = cholesky.solve(&(residual - free_jacobian * free_secondary));
        let free = free_secondary + scaled.transpose() * multipliers;
        let mut worst: Option<(usize, f64)> = None;
        for i in 0..AXES {
            if fixed[i] {
                continue;
            }
            velocities[i] = free[i];
            let excess = (window.low[i] - free[i]).max(free[i] - window.high[i]);
            if excess > 0.0 {
                let relative = excess / (window.high[i] - window.low[i]).max(1e-12);
                if worst.is_none_or(|(_, w)| relative > w) {
                    worst = Some((i, relative));
                }
            }
        }
        let Some((axis, _)) = worst else {
            break;
        };
        fixed[axis] = true;
        velocities[axis] = velocities[axis]
            .max(window.low[axis])
            .min(window.high[axis]);
    }
    let velocities = velocities.zip_zip_map(&window.low, &window.high, |v, lo, hi| {
        if v.is_finite() {
            v.max(lo).min(hi)
        } else {
            0.0_f64.max(lo).min(hi)
        }
    });
    Resolved {
        velocities,
        saturated_axes: fixed.iter().filter(|f| **f).count(),
    }
}

/// `λ²` of the module docs, from the smallest eigenvalue `σ²` of `J W⁻¹ Jᵀ`.
fn damping_squared(
    weighted_jacobian: &CameraJacobian,
    inverse_weights: &JointVector,
    tuning: &ResolutionTuning,
) -> f64 {
    let mut scaled = *weighted_jacobian;
    for (mut column, weight) in scaled.column_iter_mut().zip(inverse_weights.iter()) {
        column *= weight.sqrt();
    }
    let gram: Matrix6<f64> = scaled * scaled.transpose();
    let smallest = gram.symmetric_eigenvalues().min().max(0.0);
    let region2 = tuning.singular_region * tuning.singular_region;
    let base = tuning.damping * tuning.damping;
    if smallest < region2 {
        base + tuning.singular_damping * tuning.singular_damping * (1.0 - smallest / region2)
    } else {
        base
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use shared_types::kinematics::{SmartSixOnTrack, TwistResolution};

    fn configuration() -> JointVector {
        JointVector::from([0.2, 0.9, -0.7, 0.3, -0.6, 0.4, 0.1])
    }

    fn wide() -> VelocityWindow {
        VelocityWindow {
            low: JointVector::repeat(-100.0),
            high: JointVector::repeat(100.0),
        }
    }

    fn tuning() -> ResolutionTuning {
        ResolutionTuning {
            damping: 1e-3,
            singular_damping: 0.0,
            singular_region: 0.1,
            track_weight: 4.0,
            rotation_weight_m: 1.0,
        }
    }

    #[test]
    fn inside_the_windows_the_resolution_is_the_damped_pseudo_inverse_of_eq_24() {
        // The peer: shared-types' own eq. 24, with the same damping and track weight.
        let robot = SmartSixOnTrack::default();
        let q = configuration();
        let twist = Vector6::new(0.4, -0.3, 0.2, 0.5, -0.2, 0.3);
        let secondary = JointVector::from([0.01, -0.02, 0.03, 0.0, 0.01, -0.01, 0.02]);
        let expected = robot
            .joint_velocities_for_camera_twist(
                &q,
                &twist,
                &secondary,
                &TwistResolution {
                    damping: 1e-3,
                    track_weight: 4.0,
                },
            )
            .unwrap();
        let sut = resolve_within(
            &robot.camera_jacobian(&q),
            &twist,
            &secondary,
            &wide(),
            &tuning(),
        );
        assert_eq!(sut.saturated_axes, 0);
        assert_relative_eq!(sut.velocities, expected, epsilon = 1e-9);
    }

    #[test]
    fn a_saturated_track_is_held_and_the_arm_makes_up_the_whole_twist() {
        let robot = SmartSixOnTrack::default();
        let q = configuration();
        let jacobian = robot.camera_jacobian(&q);
        // The track may not change its velocity at all this cycle; the twist asks for motion
        // along the track, which the six arm joints can give on their own.
        let mut window = wide();
        window.low[TRACK_INDEX] = 0.05;
        window.high[TRACK_INDEX] = 0.05;
        let twist = Vector6::new(0.0, 1.2, 0.0, 0.0, 0.0, 0.0);
        let sut = resolve_within(&jacobian, &twist, &JointVector::zeros(), &window, &tuning());
        assert_eq!(sut.velocities[TRACK_INDEX], 0.05);
        assert_relative_eq!(jacobian * sut.velocities, twist, epsilon = 1e-4);
    }

    #[test]
    fn whatever_the_request_every_velocity_stays_in_its_window() {
        let robot = SmartSixOnTrack::default();
        let q = configuration();
        let jacobian = robot.camera_jacobian(&q);
        let window = VelocityWindow {
            low: JointVector::from([-0.1, 0.2, -0.3, -0.05, -0.2, 0.0, -0.01]),
            high: JointVector::from([0.1, 0.3, -0.1, 0.05, 0.2, 0.1, 0.01]),
        };
        for k in 0..50 {
            let f = f64::from(k);
            let twist = Vector6::new(
                (0.7 * f).sin() * 20.0,
                (1.3 * f).cos() * 20.0,
                (0.4 * f).sin() * 5.0,
                (2.1 * f).cos() * 30.0,
                (0.9 * f).sin() * 30.0,
                (1.7 * f).cos() * 3.0,
            );
            let sut = resolve_within(&jacobian, &twist, &JointVector::zeros(), &window, &tuning());
            for i in 0..AXES {
                assert!(
                    window.low[i] <= sut.velocities[i] && sut.velocities[i] <= window.high[i],
                    "axis {i}: {} outside [{}, {}]",
                    sut.velocities[i],
                    window.low[i],
                    window.high[i]
                );
            }
        }
    }

    #[test]
    fn a_non_finite_request_gives_the_velocity_closest_to_rest() {
        let robot = SmartSixOnTrack::default();
        let jacobian = robot.camera_jacobian(&configuration());
        let window = VelocityWindow {
            low: JointVector::from([0.1, -0.2, -0.3, 0.0, -0.1, 0.2, -0.4]),
            high: JointVector::from([0.3, 0.2, -0.1, 0.0, 0.1, 0.4, 0.4]),
        };
        let twist = Vector6::new(f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0);
        let sut = resolve_within(&jacobian, &twist, &JointVector::zeros(), &window, &tuning());
        let expected = JointVector::from([0.1, 0.0, -0.1, 0.0, 0.0, 0.2, 0.0]);
        assert_eq!(sut.velocities, expected);
    }

    #[test]
    fn singular_damping_bounds_the_joint_speeds_of_a_nearly_stretched_arm() {
        let robot = SmartSixOnTrack::default();
        // Joint 3 at the stretched-elbow angle −(π/2 − atan(a₃/d₄)): the arm's reach direction
        // is singular.
        let stretched = -(std::f64::consts::FRAC_PI_2 - (0.130_f64 / 0.64707).atan());
        let q = JointVector::from([0.0, 0.6, stretched + 1e-3, 0.0, -0.5, 0.0, 0.0]);
        let jacobian = robot.camera_jacobian(&q);
        let twist = Vector6::new(0.5, 0.0, 0.3, 0.0, 0.0, 0.0);
        let undamped = resolve_within(&jacobian, &twist, &JointVector::zeros(), &wide(), &tuning());
        let damped = resolve_within(
            &jacobian,
            &twist,
            &JointVector::zeros(),
            &wide(),
            &ResolutionTuning {
                singular_damping: 0.08,
                ..tuning()
            },
        );
        assert!(undamped.velocities.amax() > 10.0, "{}", undamped.velocities);
        assert!(damped.velocities.amax() < 10.0, "{}", damped.velocities);
    }
}
