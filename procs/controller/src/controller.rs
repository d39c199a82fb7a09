//! The controller of one throw: phases, replanning on each estimate, the visual servo, the catch
//! and the safe stops, tied together in [`Controller::step`].
//!
//! Phases: [`Phase::Idle`] (holding) → first detection → [`Phase::Baseline`] (V-A) → first
//! estimate with a catch point → [`Phase::Tracking`] (replanned on every estimate, VI) → final
//! estimate → [`Phase::Catching`] (optical axis onto the ball's path, gripper closed early by its
//! closing time) → catch time → [`Phase::FollowThrough`] → [`Phase::Done`]. From Baseline or
//! Tracking, a lost ball or stopped estimates lead to [`Phase::Stopping`]: the desired joint
//! velocity becomes zero and the limiter brings the arm to rest within its acceleration limits.
//!
//! **When to close.** The paper closes the gripper early by its closing time, so that it is
//! shut at the catch. But closing fingers narrow below the ball's diameter `d` long before they
//! are shut — after `(1 − d/opening)` of the closing time, 39% for the default 14 cm gap and
//! 8.5 cm ball — and a ball arriving at 6 m/s relative to the gripper covers the whole closing
//! time's 30 cm in the meantime: it would meet the fingertips, not pass between them. So the
//! close goes out `(1 − d/opening)·closing` before the catch time: the gap is the ball's
//! diameter when its centre reaches the grasp centre, between the fingers; the ball then stops
//! on the palm and the fingers finish closing around it.
//!
//! **A catch after a bounce.** Up to the bounce the rotation keeps the falling ball in the image,
//! so when the ball lands the camera looks down while the tangent of the rising ball at the
//! catch, V-E's axis, is shallow, and with the path still moving the arm saturated and the grasp
//! centre missed. So for a bouncing ball the path comes to rest at the catch pose by the bounce,
//! leaving the arm's accelerations to the last alignment; after the bounce it comes to rest by
//! the catch time. The gripper then meets the ball at rest: no follow-through. Its axis is the
//! tangent. It faced the bounce point instead, the chord of the rising arc, about the direction
//! the camera already looks in at the bounce, while the camera waited above the target box and
//! no wrist turned to the tangent in time; from the lowered ready pose for bouncing throws it
//! does, and a ball arriving along the chord, 15–40° off the tangent, slid sideways off the
//! pads: over the first 100 bouncing throws of the default scenario (`monocatch eval --class
//! bouncing --throws 100`) the tangent catches 13, the chord 5. The estimator's catch selection
//! judges a catch after a bounce by the same rest and the same bounce
//! ([`shared_types::flight::BallisticModel::bounce_before`]), facing the bounce point (its
//! module docs).
//!
//! **Seeing the ball after its bounce.** The estimate after the bounce needs the ball in the
//! image, but at the bounce the ball's image reverses within a frame, from falling at the
//! wrist's angular limit to rising as fast, and no wrist reverses with it: kept on the ball
//! itself, the camera was still turning down 0.15 s later while the ball left the top of the
//! image. So while a catch after a bounce is planned, eq. 21 keeps in view the ball's predicted
//! motion averaged over `±bounce_look_half_window_secs` ([`WindowPredictor`]), whose image
//! turns over the window; a fresh detection's error is moved by the predicted offset from the
//! ball to that mean. The ball may leave the image about the bounce, so there the lost-ball
//! and estimate time-outs count from the bounce. After the bounce the look point returns to the
//! ball itself within `bounce_look_return_secs` ([`look_after_bounce`]), and until the ball is
//! seen again after it, a ball out of view does not commit the arm to the plan made before the
//! bounce.
//!
//! **A sequence of throws.** Once `Done`, or stopped for any reason but a requested one, the arm
//! rests for `return_after_secs` (holding a caught ball), then [`Phase::Returning`] brings it back
//! in joint space to the ready pose (the joints of the first cycle, or `ready_joints`) within its
//! limits, the gripper open, and the controller is `Idle` again. A new throw starts on a
//! detection in `Idle` only when the ball was **gone** before it — no detection for
//! `ball_lost_secs` — so a ball still in view (held, dropped at the feet of the robot) does not
//! start one; and an estimate whose `t₀` lies more than `ball_lost_secs` before this throw's
//! first detection is never applied to it: it is an earlier ball's, of a finished throw (the
//! bus keeps the last estimate) or of one no throw started on (a ball that came while the arm
//! was still returning).
//!
//! **Feedback.** `e_p` of eq. 20 is computed on the direct kinematics of the *commanded* joint
//! positions, the reference the C4G's own servo tracks in mode 4. Closing `K_p = 500/s` at 2 ms
//! around the measured positions would put the C4G's servo lag inside a loop with `K_p·Δt = 1`.
//! The measured joints initialise the command on the first cycle.
//!
//! **Saturations** (the paper notes its bounded quantities "can be also saturated by
//! programming code"): the feedback term `K_p·e_p` of eq. 20 is bounded in norm by
//! `max_position_correction_mps`, and the camera's angular velocity by
//! `max_angular_velocity_rad_per_s`. Without them a lag of the arm behind its path (an axis at
//! its limit) asks for tens of m/s, and scaling that into the joint limits also scales away the
//! rotation that keeps the ball in view; in the closed-loop test the ball then leaves the image
//! during the baseline. Both are also bounded by the speed from which they can still be braked
//! (`√(2·a·‖e‖)`, `max_correction_acceleration_mps2` and the rotation's `α`), so that the
//! high gains meet the joints' acceleration limits without overshooting; and the joint
//! velocities come from eq. 24 solved within each cycle's limits (`saturation`), so one axis at
//! its limit does not stop the camera.
//!
//! **Before the first estimate** the rotation follows the detections' line of sight
//! (`bearing`): its measured rate is the feed-forward of eq. 21, not the prior's prediction.
//!
//! **Margins for the C4G's servo**, which saturates at the axes' limits and has no acceleration
//! feed-forward: the joints are commanded within `joint_acceleration_share` of their limits and
//! the track within `max_track_acceleration_mps2`, and a stop, the follow-through and the rest
//! after it change speed at half of those (`SETTLING_ACCELERATION_SHARE`).

use crate::ball::{BallOrigin, BallPredictor, PredictedBall, WindowPredictor, look_after_bounce};
use crate::bearing::BearingTracker;
use crate::config::{ControllerConfig, ControllerConfigError};
use crate::limits::{CommandLimiter, JointCommand};
use crate::reference::{Baseline, FollowThrough, Reference};
use crate::saturation::{ResolutionTuning, resolve_within};
use crate::servo::{
    BallRelativeMotion, RotationGains, align_optical_axis, rotation_velocity,
    rotation_velocity_from_bearing, translation_velocity,
};
use crate::spline::{CartesianLimits, ReplannedPath};
use nalgebra::{Matrix3, Point2, Vector2, Vector3, Vector6};
use shared_types::camera::CameraIntrinsics;
use shared_types::flight::BallisticModel;
use shared_types::kinematics::{JointVector, SmartSixOnTrack};
use shared_types::messages::{
    BallEstimate, Detection, GripperAction, MotionClass, RobotState, Trace,
};

/// The joints as the C4G measured them this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredJoints {
    /// `q` (rad, track m).
    pub positions: JointVector,
    /// `q̇` (rad/s, track m/s).
    pub velocities: JointVector,
}

impl MeasuredJoints {
    /// The robot state the controller publishes for these joints measured at `stamp_nanos` in
    /// cycle `cycle`: the joints and the camera pose from the direct kinematics, with `trace`.
    pub fn robot_state(
        &self,
        robot: &SmartSixOnTrack,
        cycle: u64,
        stamp_nanos: u64,
        trace: Trace,
    ) -> RobotState {
        let pose = robot.world_from_camera(&self.positions);
        let rotation = pose.rotation.coords;
        RobotState {
            cycle,
            stamp_nanos,
            joint_positions: self.positions.into(),
            joint_velocities: self.velocities.into(),
            camera_position_in_world_m: pose.translation.vector.into(),
            world_from_camera_rotation_xyzw: [rotation.x, rotation.y, rotation.z, rotation.w],
            trace,
        }
    }
}

/// Why the controller is stopping.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// No detection for `ball_lost_secs` before the final estimate.
    BallLost,
    /// No estimate for `estimate_timeout_secs` before the final one.
    EstimatesStopped,
    /// No first estimate within `first_estimate_timeout_secs` of the first detection.
    NoFirstEstimate,
    /// The final estimate has no reachable catch point.
    NoCatchPoint,
    /// [`Controller::request_stop`] was called (shutdown).
    Requested,
}

/// Where the controller is in a throw (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Holding still, waiting for the ball.
    Idle,
    /// On the initial baseline.
    Baseline,
    /// On a path replanned on the latest estimate.
    Tracking,
    /// On the path of the final estimate.
    Catching,
    /// After the catch time, slowing down along the ball's path.
    FollowThrough,
    /// The follow-through ended.
    Done,
    /// Decelerating to rest.
    Stopping(StopReason),
    /// Back to the ready pose after a throw.
    Returning,
}

/// The output of one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// The joint targets, within every limit.
    pub joints: JointCommand,
    /// What the gripper should be doing.
    pub gripper: GripperAction,
    /// The phase after this cycle.
    pub phase: Phase,
    /// The desired camera position `p_c,d` (m, world).
    pub desired_camera_position: Vector3<f64>,
}

/// The catch of the final estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
struct CatchPlan {
    /// `t_f` (s).
    end_secs: f64,
    /// When the close is commanded (s; module docs).
    close_secs: f64,
    /// Desired optical axis (world, unit).
    optical_axis: Vector3<f64>,
}

/// The throw being handled.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Throw {
    first_detection_secs: Option<f64>,
    last_detection_secs: Option<f64>,
    last_detection_sequence: Option<u64>,
    last_s: Vector2<f64>,
    last_estimate_key: Option<(u64, u64, u32)>,
    last_estimate_secs: Option<f64>,
    /// The optical axis of the catch the current path was planned for.
    planned_axis: Option<Vector3<f64>>,
    /// The catch time of that catch (s): the path's end, or after it when the path comes to rest
    /// at its catch pose before a bounce.
    planned_catch_secs: f64,
    /// Whether that catch is of a rolling ball (V-D).
    planned_rolling: bool,
    /// When the bounce that catch follows is (s), if it follows one.
    planned_bounce_secs: Option<f64>,
    catch: Option<CatchPlan>,
    /// Since when the arm has rested at the end of the throw (s).
    at_rest_since_secs: Option<f64>,
}

/// The catching controller (paper VI and VII).
#[derive(Debug, Clone)]
pub struct Controller {
    config: ControllerConfig,
    robot: SmartSixOnTrack,
    camera: CameraIntrinsics,
    limiter: CommandLimiter,
    predictor: BallPredictor,
    /// The ball averaged over `bounce_look_half_window_secs`: where the camera looks while a
    /// bounce is planned (module docs).
    bounce_look: WindowPredictor,
    bearing: BearingTracker,
    resolution: ResolutionTuning,
    gains: RotationGains,
    epoch_nanos: Option<u64>,
    command: Option<JointCommand>,
    reference: Reference,
    phase: Phase,
    gripper: GripperAction,
    throw: Throw,
    /// The pose to return to between throws.
    ready: JointVector,
    /// The latest time any detection saw the ball (s), across throws.
    ball_seen_secs: Option<f64>,
}

/// Joint-space speed gain of the return to the ready pose near its end (1/s): the last
/// stretch closes exponentially with this rate. At 5/s the last 2·10⁻³ took 0.14 s, and a cell
/// whose thrower goes once the arm is within that of the pose released rolling balls the
/// controller, not yet `Idle`, then took for one still in view and never caught.
const RETURN_GAIN_PER_S: f64 = 20.0;
/// Fraction of each axis' acceleration limit the return plans with, so its braking stays
/// inside the limiter's.
const RETURN_ACCELERATION_SHARE: f64 = 0.5;
/// Fraction of each axis' acceleration limit the arm changes speed at once nothing is urgent:
/// in a stop, in the follow-through after the catch time and in coming to rest after it.
/// Commanding the full limit leaves the C4G's servo, which saturates at the same limit and has
/// no acceleration feed-forward, behind its target with no headroom to catch up, until the
/// following-error check drives the arm off: the slow track braking (about `a/ω²` = 14 mm of a
/// 20 mm window at 2 m/s²), or a wrist the approach left lagging at full acceleration and the
/// follow-through kept there.
const SETTLING_ACCELERATION_SHARE: f64 = 0.5;
/// Distance to the ready pose (rad, track m) and speed below which the return is complete.
const READY_TOLERANCE: f64 = 1e-3;

/// Why a [`Controller`] could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerBuildError {
    /// The controller configuration is unusable.
    #[error(transparent)]
    Config(#[from] ControllerConfigError),
    /// The robot model is unusable.
    #[error("controller: {0}")]
    Robot(#[from] shared_types::kinematics::ModelConfigError),
    /// The camera's focal length is not positive and finite.
    #[error("controller: camera focal length {0} px is unusable")]
    Camera(f64),
}

impl Controller {
    /// A controller for `robot` seeing through `camera`.
    pub fn new(
        config: ControllerConfig,
        mut robot: SmartSixOnTrack,
        camera: CameraIntrinsics,
    ) -> Result<Self, ControllerBuildError> {
        config.validate()?;
        robot.validate()?;
        // The axes are commanded within a margin below their limits (config): the servo needs
        // room above the target's acceleration to follow it.
        robot.track.max_acceleration_m_per_s2 = robot
            .track
            .max_acceleration_m_per_s2
            .min(config.max_track_acceleration_mps2);
        for joint in &mut robot.joints {
            joint.max_acceleration_rad_per_s2 *= config.joint_acceleration_share;
        }
        for focal in [camera.focal_x_px, camera.focal_y_px] {
            if !(focal.is_finite() && focal > 0.0) {
                return Err(ControllerBuildError::Camera(focal));
            }
        }
        let model = BallisticModel::new(&config.flight).map_err(ControllerConfigError::from)?;
        Ok(Self {
            limiter: CommandLimiter::new(&robot, config.cycle_secs),
            predictor: BallPredictor::new(model),
            bounce_look: WindowPredictor::new(model, config.bounce_look_half_window_secs),
            bearing: BearingTracker::default(),
            resolution: ResolutionTuning {
                damping: config.pseudo_inverse_damping,
                singular_damping: config.singular_damping,
                singular_region: config.singular_region,
                track_weight: config.track_weight,
                rotation_weight_m: config.rotation_task_weight_m,
            },
            gains: RotationGains {
                k_o_per_s: config.rotation_gain_per_s,
                e_b1_px: config.dead_zone_px,
                e_b2_px: config.gain_growth_threshold_px,
                beta_o: config.gain_growth_rate,
                max_gain_per_s: config.max_rotation_gain_per_s,
                max_correction_acceleration_rad_per_s2: config
                    .max_correction_angular_acceleration_rad_per_s2,
            },
            config,
            robot,
            camera,
            epoch_nanos: None,
            command: None,
            reference: Reference::Hold(Vector3::zeros()),
            phase: Phase::Idle,
            gripper: GripperAction::Open,
            throw: Throw::default(),
            ready: JointVector::zeros(),
            ball_seen_secs: None,
        })
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The last command, `None` before the first cycle.
    pub fn last_command(&self) -> Option<&JointCommand> {
        self.command.as_ref()
    }

    /// The robot model in use, its accelerations reduced to what the controller commands.
    pub fn robot(&self) -> &SmartSixOnTrack {
        &self.robot
    }

    /// Asks for a stop (shutdown): the arm decelerates to rest within its limits.
    pub fn request_stop(&mut self) {
        self.phase = Phase::Stopping(StopReason::Requested);
    }

    /// The pose the arm returns to between throws.
    pub fn ready_pose(&self) -> &JointVector {
        &self.ready
    }

    /// Forgets the throw and waits, holding still where it is, for the next one. Meant for when
    /// the arm is at rest; the command continues from the last one.
    pub fn reset_for_next_throw(&mut self) {
        self.throw = Throw::default();
        self.phase = Phase::Idle;
        self.gripper = GripperAction::Open;
        if let Some(command) = self.command {
            let position = self
                .robot
                .world_from_camera(&command.positions)
                .translation
                .vector;
            self.reference = Reference::Hold(position);
        }
    }

    /// The safe reply when this cycle's computation would overrun: the last command's velocity
    /// carried on for one cycle, through the limiter (so still within every limit and braking
    /// before any position limit). No kinematics, no prediction. `None` before the first cycle.
    pub fn extrapolate(&mut self) -> Option<Command> {
        let previous = self.command?;
        let joints = self.limiter.limit(&previous, &previous.velocities);
        self.command = Some(joints);
        Some(Command {
            joints,
            gripper: self.gripper,
            phase: self.phase,
            desired_camera_position: self.reference_position_hint(),
        })
    }

    fn reference_position_hint(&self) -> Vector3<f64> {
        match self.reference {
            Reference::Hold(position) => position,
            Reference::Baseline(b) => b.start_position,
            Reference::Replanned(p) => p.end.position,
            Reference::FollowThrough(f) => f.start_position,
        }
    }

    /// Joint velocities towards the ready pose: per axis `min(k·|e|, √(2·a·|e|))` towards it,
    /// the speed from which it can still stop there at a share of its acceleration limit.
    fn return_velocities(&self, positions: &JointVector) -> JointVector {
        let acceleration = self.robot.acceleration_max();
        JointVector::from_fn(|i, _| {
            let error = self.ready[i] - positions[i];
            let braking = (2.0 * RETURN_ACCELERATION_SHARE * acceleration[i] * error.abs()).sqrt();
            error.signum() * (RETURN_GAIN_PER_S * error.abs()).min(braking)
        })
    }

    /// The velocities one cycle closer to rest, each axis decelerating at
    /// `SETTLING_ACCELERATION_SHARE` of its limit (the limiter still brakes harder before a
    /// position limit).
    fn braking_velocities(&self, velocities: &JointVector) -> JointVector {
        let acceleration = self.robot.acceleration_max();
        JointVector::from_fn(|i, _| {
            let step = SETTLING_ACCELERATION_SHARE * acceleration[i] * self.config.cycle_secs;
            velocities[i] - velocities[i].clamp(-step, step)
        })
    }

    /// Seconds since the first cycle of a CLOCK_MONOTONIC stamp (negative before it).
    fn secs(&self, stamp_nanos: u64) -> f64 {
        let epoch = self.epoch_nanos.unwrap_or(stamp_nanos);
        (i128::from(stamp_nanos) - i128::from(epoch)) as f64 * 1e-9
    }

    /// One control cycle at `now_nanos`: the next joint targets from the measured joints, the
    /// latest estimate and the latest detection (either may be the same as last cycle's).
    pub fn step(
        &mut self,
        now_nanos: u64,
        measured: &MeasuredJoints,
        latest_estimate: Option<&BallEstimate>,
        latest_detection: Option<&Detection>,
    ) -> Command {
        let previous = match self.command {
            Some(command) => command,
            None => self.initialise(now_nanos, measured),
        };
        let t = self.secs(now_nanos);
        let world_from_camera = self.robot.world_from_camera(&previous.positions);
        let camera_position = world_from_camera.translation.vector;
        let rotation: Matrix3<f64> = world_from_camera.rotation.to_rotation_matrix().into_inner();
        self.bearing.record_orientation(t, &rotation);

        if let Some(detection) = latest_detection {
            self.ingest_detection(t, detection);
        }
        if let Some(estimate) = latest_estimate {
            self.ingest_estimate(t, estimate);
        }
        self.advance_phase(t);
        // At rest in Idle, decelerating in Stopping and Done: no servo, no null-space motion.
        let desired = if matches!(
            self.phase,
            Phase::Idle | Phase::Done | Phase::Stopping(_) | Phase::Returning
        ) {
            None
        } else {
            let desired = self.reference.state_at(t);
            // Eq. 20, with the feedback term K_p·e_p bounded in norm: after the arm has lagged
            // its path (an axis at its limit), 500/s times the lag would ask for tens of m/s,
            // and scaling that into the joint limits would also stop the rotation that keeps
            // the ball in view.
            let feedforward = desired.velocity;
            let corrected = translation_velocity(
                &feedforward,
                &desired.position,
                &camera_position,
                &Vector3::from(self.config.translation_gain_per_s),
            );
            let correction = corrected - feedforward;
            let bound = self.config.max_position_correction_mps.min(
                (2.0 * self.config.max_correction_acceleration_mps2
                    * (desired.position - camera_position).norm())
                .sqrt(),
            );
            let linear = if correction.norm() > bound {
                feedforward + correction * (bound / correction.norm())
            } else {
                corrected
            };
            let angular = self.angular_velocity(t, &linear, &camera_position, &rotation);
            let angular_cap = self.config.max_angular_velocity_rad_per_s;
            let angular = if angular.norm() > angular_cap {
                angular * (angular_cap / angular.norm())
            } else {
                angular
            };
            let secondary = self
                .robot
                .joint_limit_distance_gradient(&previous.positions)
                * self.config.null_space_gain;
            let twist = Vector6::new(
                linear.x, linear.y, linear.z, angular.x, angular.y, angular.z,
            );
            Some((twist, secondary))
        };
        let joints = match desired {
            None if self.phase == Phase::Returning => {
                let towards = self.return_velocities(&previous.positions);
                self.limiter.limit(&previous, &towards)
            }
            None if matches!(self.phase, Phase::Stopping(_) | Phase::Done) => {
                let slower = self.braking_velocities(&previous.velocities);
                self.limiter.limit(&previous, &slower)
            }
            None => self.limiter.limit(&previous, &JointVector::zeros()),
            Some((twist, secondary)) => {
                // Eq. 24 solved within this cycle's joint windows (see `saturation`).
                let share = if self.phase == Phase::FollowThrough {
                    SETTLING_ACCELERATION_SHARE
                } else {
                    1.0
                };
                let window = self.limiter.window(&previous, share);
                let jacobian = self.robot.camera_jacobian(&previous.positions);
                // A catch off the floor needs the rotation more (config docs).
                let mut tuning = self.resolution;
                if self.throw.planned_bounce_secs.is_some() || self.throw.planned_rolling {
                    tuning.rotation_weight_m = self.config.floor_rotation_task_weight_m;
                }
                let resolved = resolve_within(&jacobian, &twist, &secondary, &window, &tuning);
                self.limiter
                    .command_within(&previous, &window, &resolved.velocities)
            }
        };
        self.command = Some(joints);
        self.advance_between_throws(t, &joints);
        Command {
            joints,
            gripper: self.gripper,
            phase: self.phase,
            desired_camera_position: self.reference.state_at(t).position,
        }
    }

    /// After a throw: rest, return to the ready pose, be ready for the next (module docs).
    fn advance_between_throws(&mut self, t: f64, joints: &JointCommand) {
        let resting = joints.velocities.amax() < READY_TOLERANCE;
        match self.phase {
            Phase::Done
            | Phase::Stopping(StopReason::BallLost)
            | Phase::Stopping(StopReason::EstimatesStopped)
            | Phase::Stopping(StopReason::NoFirstEstimate)
            | Phase::Stopping(StopReason::NoCatchPoint) => {
                if !resting {
                    self.throw.at_rest_since_secs = None;
                    return;
                }
                let since = *self.throw.at_rest_since_secs.get_or_insert(t);
                if t - since >= self.config.return_after_secs {
                    self.phase = Phase::Returning;
                    self.gripper = GripperAction::Open;
                }
            }
            Phase::Returning => {
                // Within the tolerance the return's speed is at most k·tolerance, which the
                // limiter takes away within a cycle or two once Idle holds still.
                let there = (self.ready - joints.positions).amax() < READY_TOLERANCE;
                let slow = joints.velocities.amax() <= RETURN_GAIN_PER_S * READY_TOLERANCE;
                if there && slow {
                    self.reset_for_next_throw();
                }
            }
            _ => {}
        }
    }

    /// First cycle: start from the measured joints (clamped into range), at rest.
    fn initialise(&mut self, now_nanos: u64, measured: &MeasuredJoints) -> JointCommand {
        self.epoch_nanos = Some(now_nanos);
        let finite = measured.positions.iter().all(|v| v.is_finite());
        let middle = (self.robot.position_min() + self.robot.position_max()) * 0.5;
        let positions =
            self.robot
                .clamp_positions(if finite { &measured.positions } else { &middle });
        let command = JointCommand {
            positions,
            velocities: JointVector::zeros(),
        };
        self.ready = match self.config.ready_joints {
            Some(ready) => self.robot.clamp_positions(&JointVector::from(ready)),
            None => positions,
        };
        let camera = self.robot.world_from_camera(&positions).translation.vector;
        self.reference = Reference::Hold(camera);
        self.command = Some(command);
        command
    }

    fn ingest_detection(&mut self, t: f64, detection: &Detection) {
        if self.throw.last_detection_sequence == Some(detection.frame_sequence) {
            return;
        }
        let Some(circle) = detection.best() else {
            return;
        };
        if !(circle.centre_x_px.is_finite() && circle.centre_y_px.is_finite()) {
            return;
        }
        let mid_exposure = detection.exposure_start_nanos / 2
            + detection.exposure_end_nanos / 2
            + (detection.exposure_start_nanos % 2 + detection.exposure_end_nanos % 2) / 2;
        // A stamp from the future (clock trouble) is taken as now.
        let seen_secs = self.secs(mid_exposure).min(t);
        self.throw.last_detection_sequence = Some(detection.frame_sequence);
        self.throw.last_detection_secs = Some(seen_secs);
        self.throw.last_s = self
            .camera
            .normalise(Point2::new(circle.centre_x_px, circle.centre_y_px));
        // A throw starts when the ball appears, not while one stays in view (module docs).
        let was_gone = self
            .ball_seen_secs
            .is_none_or(|seen| seen_secs - seen > self.config.ball_lost_secs);
        self.ball_seen_secs = Some(seen_secs);
        let starts =
            self.throw.first_detection_secs.is_none() && self.phase == Phase::Idle && was_gone;
        if starts {
            self.bearing.forget_ball();
        }
        self.bearing.observe(seen_secs, &self.throw.last_s);
        if starts {
            self.throw.first_detection_secs = Some(seen_secs);
            let prior_velocity = Vector3::from(self.config.prior_ball_velocity_mps);
            self.set_ball_origin(BallOrigin {
                t0_secs: seen_secs,
                p0: Vector3::from(self.config.prior_ball_position_m),
                v0: prior_velocity,
                rolling: false,
            });
            let start = self.reference.state_at(t);
            let mut direction = Baseline::direction_orthogonal_to(
                &prior_velocity,
                &Vector3::from(self.config.baseline_preferred_direction),
            );
            // Towards the side the ball is seen on (config docs).
            if let Some(bearing) = self.bearing.last_direction()
                && direction.dot(&bearing) < 0.0
            {
                direction = -direction;
            }
            self.reference = Reference::Baseline(Baseline {
                start_secs: t,
                start_position: start.position,
                direction,
                length_m: self.config.baseline_length_m,
                duration_secs: self.config.baseline_duration_secs,
            });
            self.phase = Phase::Baseline;
        }
    }

    fn ingest_estimate(&mut self, t: f64, estimate: &BallEstimate) {
        let key = (estimate.sequence, estimate.t0_nanos, estimate.flags);
        // `t₀` is the estimator's first detection of its throw: one well before this throw's
        // first detection is an earlier ball's (module docs).
        let earlier_ball = self
            .throw
            .first_detection_secs
            .is_some_and(|first| self.secs(estimate.t0_nanos) < first - self.config.ball_lost_secs);
        if self.throw.last_estimate_key == Some(key)
            || !matches!(self.phase, Phase::Baseline | Phase::Tracking)
            || earlier_ball
        {
            return;
        }
        self.throw.last_estimate_key = Some(key);
        self.throw.last_estimate_secs = Some(t);
        let rolling = MotionClass::try_from(estimate.motion_class) == Ok(MotionClass::Rolling);
        // A rolling ball's floor path is known through its catch point, from the estimator's fit
        // on the floor (V-D); `p₀`, `v₀` are the flight model's, which a ball on the floor does
        // not follow (it predicts the ball far ahead of where it rolls, and the rotation turns
        // the camera away from it).
        let (origin_secs, p0, v0) = if rolling && estimate.has_catch_point() {
            (
                self.secs(estimate.catch_time_nanos),
                Vector3::from(estimate.catch_point_in_world_m),
                Vector3::from(estimate.ball_velocity_at_catch_mps),
            )
        } else {
            (
                self.secs(estimate.t0_nanos),
                Vector3::from(estimate.p0_in_world_m),
                Vector3::from(estimate.v0_in_world_mps),
            )
        };
        if p0.iter().chain(v0.iter()).all(|v| v.is_finite()) {
            self.set_ball_origin(BallOrigin {
                t0_secs: origin_secs,
                p0,
                v0,
                rolling,
            });
        }
        if !estimate.has_catch_point() {
            if estimate.is_final() {
                self.phase = Phase::Stopping(StopReason::NoCatchPoint);
            }
            return;
        }
        let catch_point = Vector3::from(estimate.catch_point_in_world_m);
        let ball_velocity = Vector3::from(estimate.ball_velocity_at_catch_mps);
        let end_secs = self.secs(estimate.catch_time_nanos);
        // A contact before `t₀` is not this throw's: the arc goes back to the thrower, and the
        // catch is on the first flight, whatever the class says.
        let t0_secs = self.secs(estimate.t0_nanos);
        let bounce = (MotionClass::try_from(estimate.motion_class) == Ok(MotionClass::Bouncing))
            .then(|| {
                self.predictor
                    .model()
                    .bounce_before(&catch_point, &ball_velocity)
            })
            .flatten()
            .filter(|bounce| end_secs - bounce.before_secs > t0_secs);
        let (optical_axis, target, velocity, arrival_secs) = if rolling {
            // V-D: optical axis parallel to the floor, facing the incoming ball, the camera at
            // its safety height.
            let horizontal = Vector3::new(-ball_velocity.x, -ball_velocity.y, 0.0);
            let axis = horizontal.try_normalize(1e-6).unwrap_or_else(Vector3::x);
            let mut target = catch_point - axis * self.config.grasp_offset_m;
            target.z = self.config.floor_height_m + self.config.rolling_camera_height_m;
            let velocity = Vector3::new(ball_velocity.x, ball_velocity.y, 0.0);
            (axis, target, velocity, end_secs)
        } else {
            // V-E: optical axis along the tangent of the ball's path, facing the ball.
            let tangent = (-ball_velocity)
                .try_normalize(1e-6)
                .unwrap_or_else(Vector3::x);
            match bounce {
                // At rest at the catch pose by the bounce (module docs); once the bounce is too
                // close to plan for, at rest by the catch.
                Some(bounce) => {
                    let bounce_secs = end_secs - bounce.before_secs;
                    let arrival = if bounce_secs - t >= self.config.min_replan_horizon_secs {
                        bounce_secs
                    } else {
                        end_secs
                    };
                    (
                        tangent,
                        catch_point - tangent * self.config.grasp_offset_m,
                        Vector3::zeros(),
                        arrival,
                    )
                }
                None => (
                    tangent,
                    catch_point - tangent * self.config.grasp_offset_m,
                    ball_velocity,
                    end_secs,
                ),
            }
        };
        let finite = target.iter().chain(velocity.iter()).all(|v| v.is_finite());
        if finite && end_secs - t >= self.config.min_replan_horizon_secs {
            let start = self.reference.state_at(t);
            let limits = CartesianLimits {
                max_acceleration_mps2: self.config.max_cartesian_acceleration_mps2,
                max_velocity_mps: self.config.max_cartesian_velocity_mps,
            };
            if let Ok(path) =
                ReplannedPath::solve_scaled(t, &start, arrival_secs, &target, &velocity, &limits)
            {
                // The time scaling may end the path after the estimate's catch time: the catch
                // is then at the path's end, as before the path came to rest early.
                self.throw.planned_catch_secs = end_secs.max(path.end_secs);
                self.reference = Reference::Replanned(path);
                self.throw.planned_axis = Some(optical_axis);
                self.throw.planned_rolling = rolling;
                self.throw.planned_bounce_secs = bounce.map(|bounce| end_secs - bounce.before_secs);
                if self.phase == Phase::Baseline {
                    self.phase = Phase::Tracking;
                }
            }
        }
        if estimate.is_final() {
            match self.planned_catch() {
                Some(plan) => {
                    self.throw.catch = Some(plan);
                    self.phase = Phase::Catching;
                }
                None => self.phase = Phase::Stopping(StopReason::NoCatchPoint),
            }
        }
    }

    /// The catch of the path in use, if it is a replanned one.
    fn planned_catch(&self) -> Option<CatchPlan> {
        match (self.reference, self.throw.planned_axis) {
            (Reference::Replanned(_), Some(optical_axis)) => Some(CatchPlan {
                end_secs: self.throw.planned_catch_secs,
                close_secs: self.throw.planned_catch_secs - self.close_lead_secs(),
                optical_axis,
            }),
            _ => None,
        }
    }

    /// How long before the catch time the close is commanded (module docs).
    fn close_lead_secs(&self) -> f64 {
        let diameter = self.config.flight.ball_diameter_m;
        self.config.gripper_closing_secs
            * (1.0 - diameter / self.config.gripper_opening_m).clamp(0.0, 1.0)
    }

    /// Timeouts, the gripper and the end of the path.
    fn advance_phase(&mut self, t: f64) {
        match self.phase {
            Phase::Baseline | Phase::Tracking => {
                // About a planned bounce the ball is out of view for a while (module docs): it
                // is lost, and its estimates have stopped, only that long after the bounce.
                let since = |secs: f64| match self.throw.planned_bounce_secs {
                    Some(bounce) => t - secs.max(bounce),
                    None => t - secs,
                };
                let lost = self
                    .throw
                    .last_detection_secs
                    .is_none_or(|seen| since(seen) > self.config.ball_lost_secs);
                let estimates_stopped = match self.throw.last_estimate_secs {
                    Some(last) => since(last) > self.config.estimate_timeout_secs,
                    None => false,
                };
                let no_first = self.throw.last_estimate_secs.is_none()
                    && self
                        .throw
                        .first_detection_secs
                        .is_some_and(|first| t - first > self.config.first_estimate_timeout_secs);
                // Near the gripper the ball is too large and fast for the camera: once the
                // catch is this close, the last plan is the final one.
                let committed = self
                    .planned_catch()
                    .filter(|plan| plan.end_secs - t <= self.config.commit_horizon_secs);
                // So close, a detection missing for a frame or two already means the ball is
                // out of the detector's reach, and every cycle of alignment counts. But about a
                // planned bounce the ball is expected out of view: until it is seen again after
                // the bounce, it is out of reach only once it stays unseen for `ball_lost_secs`
                // past the bounce. Committing at the bounce kept the plan made before it, and
                // a bounce changes a catch point by centimetres.
                let unseen = match (
                    self.throw.last_detection_secs,
                    self.throw.planned_bounce_secs,
                ) {
                    (Some(seen), Some(bounce)) if seen < bounce => {
                        t - bounce > self.config.ball_lost_secs
                    }
                    (seen, _) => {
                        seen.is_none_or(|seen| t - seen > self.config.detection_fresh_secs)
                    }
                };
                // A rolling ball keeps to the path fitted on the floor, and the camera coming
                // down to its safety height loses it from the narrow image some 0.5 s before
                // the catch, before it levels and sees the ball coming again (V-D): its last
                // plan becomes final at any horizon.
                let rolling = self.planned_catch().filter(|_| self.throw.planned_rolling);
                if let (true, Some(plan)) = (unseen || estimates_stopped, committed) {
                    self.throw.catch = Some(plan);
                    self.phase = Phase::Catching;
                } else if let (true, Some(plan)) = (lost || estimates_stopped, rolling) {
                    self.throw.catch = Some(plan);
                    self.phase = Phase::Catching;
                } else if lost {
                    self.phase = Phase::Stopping(StopReason::BallLost);
                } else if estimates_stopped {
                    self.phase = Phase::Stopping(StopReason::EstimatesStopped);
                } else if no_first {
                    self.phase = Phase::Stopping(StopReason::NoFirstEstimate);
                }
            }
            Phase::Catching => {
                let Some(plan) = self.throw.catch else {
                    return;
                };
                if t >= plan.close_secs {
                    self.gripper = GripperAction::Close;
                }
                if t >= plan.end_secs {
                    if let Reference::Replanned(path) = self.reference {
                        self.reference = Reference::FollowThrough(FollowThrough::new(
                            plan.end_secs,
                            path.end.position,
                            path.end.velocity,
                            self.config.follow_through_secs,
                            self.config.follow_through_max_distance_m,
                        ));
                    }
                    self.phase = Phase::FollowThrough;
                }
            }
            Phase::FollowThrough => {
                if let Reference::FollowThrough(follow) = self.reference
                    && t >= follow.start_secs + follow.duration_secs
                {
                    self.reference = Reference::Hold(follow.state_at(t).position);
                    self.phase = Phase::Done;
                }
            }
            Phase::Idle | Phase::Done | Phase::Stopping(_) | Phase::Returning => {}
        }
    }

    /// `ω_c` in the world frame for this phase.
    fn angular_velocity(
        &mut self,
        t: f64,
        linear_in_world: &Vector3<f64>,
        camera_position: &Vector3<f64>,
        rotation: &Matrix3<f64>,
    ) -> Vector3<f64> {
        let gain = self.config.alignment_gain_per_s;
        match self.phase {
            Phase::Catching | Phase::FollowThrough => match self.throw.catch {
                Some(plan) => align_optical_axis(rotation, &plan.optical_axis, gain),
                None => Vector3::zeros(),
            },
            Phase::Baseline | Phase::Tracking => {
                // A rolling ball too is kept in view until the final estimate: levelled high
                // above the floor, the camera's narrow field would lose it (V-D levels the camera
                // for the catch, in `Catching`).
                if let Some(omega) = self.bearing_rotation(t, rotation) {
                    return rotation * omega;
                }
                let Some(ball) = self.predictor.predict(t) else {
                    return Vector3::zeros();
                };
                let look = self.throw.planned_bounce_secs.and_then(|bounce| {
                    let window = self.bounce_look.predict(t)?;
                    Some(look_after_bounce(
                        &window,
                        &ball,
                        t - bounce,
                        self.config.bounce_look_return_secs,
                    ))
                });
                rotation
                    * self.servo_rotation(
                        t,
                        &ball,
                        look.as_ref(),
                        linear_in_world,
                        camera_position,
                        rotation,
                    )
            }
            Phase::Idle | Phase::Done | Phase::Stopping(_) | Phase::Returning => Vector3::zeros(),
        }
    }

    /// Before the first estimate, eq. 21 on the detections' line of sight (`bearing`): its
    /// measured rate as the feed-forward and its extrapolation to `t` as the image error. `None`
    /// once an estimate is in, or while the detections give no rate yet. Camera frame.
    fn bearing_rotation(&self, t: f64, rotation: &Matrix3<f64>) -> Option<Vector3<f64>> {
        if self.throw.last_estimate_secs.is_some() {
            return None;
        }
        let bearing = self.bearing.predict(t)?;
        let in_camera = rotation.transpose() * bearing.direction_in_world;
        if in_camera.z <= 0.05 {
            return None;
        }
        let s = Vector2::new(in_camera.x / in_camera.z, in_camera.y / in_camera.z);
        let focal = 0.5 * (self.camera.focal_x_px + self.camera.focal_y_px);
        let rate_in_camera = rotation.transpose() * bearing.rate_in_world;
        Some(rotation_velocity_from_bearing(
            &s,
            focal,
            &rate_in_camera,
            &self.gains,
        ))
    }

    /// Eq. 21 with the image error of the freshest measurement, or of the prediction when the
    /// last detection is stale. Camera frame. With a `look` point (the window about a bounce)
    /// the camera turns with it instead of the ball, and a fresh measurement's error is moved by
    /// the predicted offset from the ball to it.
    fn servo_rotation(
        &self,
        t: f64,
        ball: &PredictedBall,
        look: Option<&PredictedBall>,
        linear_in_world: &Vector3<f64>,
        camera_position: &Vector3<f64>,
        rotation: &Matrix3<f64>,
    ) -> Vector3<f64> {
        let in_image = |p: &Vector3<f64>| (p.z > 0.05).then(|| Vector2::new(p.x / p.z, p.y / p.z));
        let relative =
            BallRelativeMotion::new(&ball.position, &ball.velocity, camera_position, rotation);
        let target = look.map_or(relative, |look| {
            BallRelativeMotion::new(&look.position, &look.velocity, camera_position, rotation)
        });
        let fresh = self
            .throw
            .last_detection_secs
            .is_some_and(|seen| t - seen <= self.config.detection_fresh_secs);
        let predicted = in_image(&target.position_in_camera);
        let s = match (fresh, predicted) {
            (true, Some(predicted)) => {
                let offset = in_image(&relative.position_in_camera)
                    .map_or(Vector2::zeros(), |ball| predicted - ball);
                self.throw.last_s + offset
            }
            (true, None) if look.is_none() => self.throw.last_s,
            (_, Some(predicted)) => predicted,
            (_, None) => return Vector3::zeros(),
        };
        let focal = 0.5 * (self.camera.focal_x_px + self.camera.focal_y_px);
        let linear_in_camera = rotation.transpose() * linear_in_world;
        rotation_velocity(&s, focal, &linear_in_camera, &target, &self.gains)
    }

    /// Starts predicting the ball, and its window about a bounce, from `origin`.
    fn set_ball_origin(&mut self, origin: BallOrigin) {
        self.predictor.set_origin(origin);
        self.bounce_look.set_origin(origin);
    }
}
