//! Catch point selection (paper V-E): the best-conditioned arm configuration along the path.
//!
//! The predicted path inside the arm's workspace is sampled at a fixed time step. For each
//! candidate `P_i` the camera must sit on the path's tangent, its optical axis (the gripper's
//! approach axis) facing the incoming ball, `ball_from_camera_m` in front of it; CLIK solves the
//! inverse kinematics warm-started from the previous candidate (the paper's footnote 2). The
//! quality of a solution is the convex combination
//!
//! `Q = α·(1 + 8·w_l(q)) + (1 − α)·w_m(q)/max_i w_m(q_i)`,
//!
//! `w_l ∈ [−1/8, 0]` the joint-limit distance and `w_m` the manipulability, both normalised to
//! [0, 1]. The candidate of largest `Q` is the catch point `p×`.
//!
//! Time scaling as V-E writes it: the camera's path from its current state to `p×` is the cubic
//! with the current position and velocity at `t` and `p×`, `v×` at `t×`; its largest
//! acceleration is at an end. If `‖p̈_c,d‖ > a_max` the catch time (counted from now) becomes
//! `t̄× = t×·√(‖p̈_c,d‖/a_max)`; if `‖v×‖ > v_max` the arrival velocity becomes
//! `v̄× = v_max·v×/‖v×‖` and the time is scaled likewise, `t̄× = t×·‖v×‖/v_max`.
//!
//! **A catch after a bounce.** The controller meets a bounced ball with the camera at rest at
//! its catch pose by the bounce (its module docs). A candidate after a bounce of the path is
//! judged so too: its cubic brings the camera to rest there by the bounce
//! ([`BallisticModel::bounce_before`], which the controller uses as well), its approach axis
//! pointing at the bounce point, the chord of the rising arc, near where the camera looks at the
//! bounce. The controller turns the gripper to the tangent in the last stretch; with candidates
//! judged facing the tangent too, 8 of the first 100 bouncing throws were caught (`monocatch
//! eval --class bouncing --throws 100`), against 13 judged facing the chord. Judged
//! by the catch time and the tangent instead, the chosen catch was one the arm could not reach
//! as planned: over the first 30 bouncing throws of the default scenario (`monocatch eval
//! --class bouncing --throws 30`) the median final catch point error went from 9.3 to 7.8 cm
//! and the throws out of the capture volume from 4 to 1.
//!
//! A scaled time is a gripper arriving after the ball has passed, so the selection prefers the
//! candidates that need none for the acceleration: those whose cubic, with the reduced arrival
//! velocity `v̄×`, stays within `a_max` (the velocity's own scaling, `‖v×‖/v_max` ≈ 12 for a
//! thrown ball, would otherwise rule out every candidate).
//!
//! **The joints too.** A camera's cubic within `a_max` can still ask more of the shoulder and the
//! elbow than they give, when the catch pose turns the camera far from where it looks now: in
//! the closed loop those axes then sat at their acceleration limits through the whole catch,
//! the rotation came out opposite to the one asked and the camera arrived centimetres off.
//! A candidate is therefore in time only if the joint-space cubic from the joints' current
//! positions and velocities to its `q`, at rest after the same time, also keeps every axis
//! within `joint_acceleration_share` of its acceleration limit. Over the 60 flying throws from
//! throw 100 of the default scenario (`monocatch eval --class flying --first 100 --throws 60`)
//! this took the catches from 44 to 50, and over the first 30 from 25 to 26.

use nalgebra::{Point3, SVector, Unit, Vector3};
use serde::{Deserialize, Serialize};
use shared_types::flight::{AdvanceError, BallState, BallisticModel};
use shared_types::kinematics::{ClikOptions, ClikTarget, JointVector, SmartSixOnTrack};

/// How catch points are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SelectionConfig {
    /// Time step between candidates along the path (s).
    pub step_secs: f64,
    /// Weight `α` of the joint-limit index; `1 − α` goes to manipulability.
    pub joint_limit_weight: f64,
    /// Distance from the camera origin to the caught ball's centre along the optical axis (m):
    /// the gripper's grasp centre, 0.12 m, which the controller aims the camera behind.
    pub ball_from_camera_m: f64,
    /// Centre of the arm's reachable workspace, world frame (m).
    pub workspace_centre_in_world: [f64; 3],
    /// Radius of that workspace (m), around the ball's centre: 1.6, the camera's reach of about
    /// 1.45 m from the shoulder plus the grasp offset in front of it. (At 1.4 the sphere cut
    /// off the best-conditioned catches in front of a stretched arm: 5 of 16 flying throws
    /// caught in lockstep against 9.)
    pub workspace_radius_m: f64,
    /// Nearest catch to the arm along world x (m): the front of the workspace, facing the
    /// thrower. The sphere above also reaches behind the arm, where the camera would have to
    /// look back over the arm at a ball that has passed it.
    pub min_catch_x_m: f64,
    /// Earliest candidate, after now (s): the gripper needs its closing time.
    pub min_lead_secs: f64,
    /// `a_max`, the camera's largest acceleration (m/s²): 10, what the arm's joints give the
    /// camera over most of the workspace in front of it.
    pub max_acceleration_mps2: f64,
    /// `v_max`, the camera's largest linear velocity at the catch (m/s): the controller's
    /// reduced catch velocity, 0.5.
    pub max_velocity_mps: f64,
    /// Share of each axis's acceleration limit the joint-space cubic to a candidate may use
    /// (module docs): 0.85, the controller's own `joint_acceleration_share`.
    pub joint_acceleration_share: f64,
    /// How far ahead the path is searched (s since `t₀`).
    pub horizon_secs: f64,
    /// A catch this close (s) is not moved again: the arm is on its way to it.
    pub commit_secs: f64,
}

impl Default for SelectionConfig {
    fn default() -> Self {
        Self {
            step_secs: 0.01,
            joint_limit_weight: 0.5,
            ball_from_camera_m: 0.12,
            workspace_centre_in_world: [0.0, 0.0, 0.85],
            workspace_radius_m: 1.6,
            min_catch_x_m: 1.0,
            min_lead_secs: 0.1,
            max_acceleration_mps2: 10.0,
            max_velocity_mps: 0.5,
            joint_acceleration_share: 0.85,
            horizon_secs: 3.0,
            commit_secs: 0.25,
        }
    }
}

/// The chosen catch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CatchPoint {
    /// `t×`, when the ball passes `p×` (s since `t₀`).
    pub time_secs: f64,
    /// `p×`, the ball's centre there, world frame (m).
    pub ball_in_world: Point3<f64>,
    /// `v×`, the ball's velocity there, world frame (m/s).
    pub ball_velocity_in_world: Vector3<f64>,
    /// The gripper's approach axis (the camera's optical axis): against the ball's velocity, or
    /// towards the bounce point after a bounce.
    pub approach_in_world: Unit<Vector3<f64>>,
    /// Where the camera origin must be, world frame (m).
    pub camera_in_world: Point3<f64>,
    /// The joint vector that puts it there.
    pub q: JointVector,
    /// Its quality `Q`.
    pub quality: f64,
    /// `t̄×` after time scaling (s since `t₀`); equal to `time_secs` when no scaling was needed.
    pub scaled_time_secs: f64,
    /// `v̄×`, the camera's velocity on arrival after velocity scaling (m/s).
    pub arrival_velocity_in_world: Vector3<f64>,
    /// The largest share of the acceleration allowed that the move to it asks for: of `a_max`
    /// by the camera's cubic, of the joints' share of their limits by the joints' cubic. At most
    /// 1 when the arm gets there in time (module docs).
    pub acceleration_ratio: f64,
}

/// Why no catch point was found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SelectionError {
    /// The predicted path never enters the workspace in time, or no candidate has a converged
    /// inverse kinematics within the joint limits.
    #[error("no reachable catch point among {candidates} candidates on the predicted path")]
    Unreachable {
        /// Candidates inside the workspace that were tried.
        candidates: usize,
    },
    /// The flight could not be integrated.
    #[error(transparent)]
    Flight(#[from] AdvanceError),
}

/// The camera's current state, for the time scaling.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraMotion {
    /// Camera origin, world frame (m).
    pub position_in_world: Point3<f64>,
    /// Its velocity, world frame (m/s).
    pub velocity_in_world: Vector3<f64>,
}

/// One candidate that CLIK solved.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    time_secs: f64,
    ball_in_world: Point3<f64>,
    ball_velocity_in_world: Vector3<f64>,
    approach_in_world: Unit<Vector3<f64>>,
    camera_in_world: Point3<f64>,
    q: JointVector,
    manipulability: f64,
    joint_limit_distance: f64,
    /// Peak acceleration of the camera's cubic to it over `a_max`, or of the joints' cubic over
    /// their share of the limits if larger: in time when at most 1.
    acceleration_ratio: f64,
}

/// The catch point selection of V-E with its candidate buffer, so that selecting on every
/// estimate allocates nothing.
#[derive(Debug, Clone)]
pub struct CatchSelector {
    robot: SmartSixOnTrack,
    config: SelectionConfig,
    candidates: Vec<Candidate>,
}

impl CatchSelector {
    /// A selector for `robot`; its buffer holds every candidate of the longest horizon.
    pub fn new(robot: SmartSixOnTrack, config: SelectionConfig) -> Self {
        Self {
            robot,
            config,
            candidates: Vec::with_capacity(MAX_CANDIDATES),
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> &SelectionConfig {
        &self.config
    }

    /// The arm it selects for.
    pub fn robot(&self) -> &SmartSixOnTrack {
        &self.robot
    }

    /// Picks the catch point on the flight from its launch state `launch` (V-E), searching from
    /// `now_secs + min_lead_secs` to `horizon_secs`, CLIK warm-started from `q_now`.
    ///
    /// The quality `Q` decides among the candidates the arm reaches in time from its joints
    /// `q_now`, `q_dot_now` and its camera's state `camera` (module docs): a better-conditioned
    /// point the arm reaches late is a miss. When no candidate is reached in time, the one
    /// needing the least acceleration is taken.
    #[allow(clippy::too_many_arguments)] // the paper's inputs, each distinct
    pub fn select(
        &mut self,
        model: &BallisticModel,
        launch: &BallState,
        now_secs: f64,
        horizon_secs: f64,
        q_now: &JointVector,
        q_dot_now: &JointVector,
        camera: &CameraMotion,
    ) -> Result<CatchPoint, SelectionError> {
        let config = self.config;
        let joint_acceleration = self.robot.acceleration_max() * config.joint_acceleration_share;
        let centre = Point3::from(Vector3::from(config.workspace_centre_in_world));
        let step = config.step_secs.max(1e-3);
        // The first candidate can be far from the arm's pose: more steps than the warm starts
        // from a solved neighbour need.
        let first_options = ClikOptions {
            max_iterations: 1000,
            ..ClikOptions::default()
        };
        let warm_options = ClikOptions::default();
        let mut entered = false;
        let mut state = *launch;
        let mut t = (now_secs + config.min_lead_secs).max(0.0);
        let mut q_warm = *q_now;
        let mut tried = 0;
        self.candidates.clear();
        while t <= horizon_secs && self.candidates.len() < MAX_CANDIDATES {
            model.advance(&mut state, t)?;
            t += step;
            let speed = state.velocity.norm();
            if (state.position - centre).norm() > config.workspace_radius_m
                || state.position.x < config.min_catch_x_m
                || speed < 1e-6
            {
                // Once the ball has passed the front of the workspace, nothing later is.
                if entered {
                    break;
                }
                continue;
            }
            entered = true;
            tried += 1;
            let to_catch = (state.time_secs - now_secs).max(1e-6);
            // After a bounce (module docs): facing the bounce point, at rest by the bounce.
            let bounce = (state.bounces > launch.bounces)
                .then(|| model.bounce_before(&state.position.coords, &state.velocity))
                .flatten();
            let (approach, to_go, arrival) = match bounce {
                Some(bounce) => {
                    let rest_by = state.time_secs - bounce.before_secs - now_secs;
                    (
                        Unit::try_new(bounce.point - state.position.coords, 1e-6)
                            .unwrap_or_else(|| Unit::new_normalize(-state.velocity)),
                        if rest_by > 0.0 { rest_by } else { to_catch },
                        Vector3::zeros(),
                    )
                }
                None => (
                    Unit::new_normalize(-state.velocity),
                    to_catch,
                    state.velocity * (config.max_velocity_mps / speed).min(1.0),
                ),
            };
            let camera_in_world =
                state.position - approach.into_inner() * config.ball_from_camera_m;
            let target = ClikTarget::CameraPositionAndAxis {
                position_in_world: camera_in_world,
                approach_in_world: approach,
            };
            let options = if self.candidates.is_empty() {
                &first_options
            } else {
                &warm_options
            };
            let Ok(solution) = self.robot.clik(&target, &q_warm, options) else {
                continue;
            };
            if self.robot.check_positions(&solution.q).is_err() {
                continue;
            }
            q_warm = solution.q;
            let acceleration = planned_peak_acceleration(to_go, camera, &camera_in_world, &arrival);
            let joint_ratio =
                joint_acceleration_ratio(to_go, q_now, q_dot_now, &solution.q, &joint_acceleration);
            self.candidates.push(Candidate {
                time_secs: state.time_secs,
                ball_in_world: state.position,
                ball_velocity_in_world: state.velocity,
                approach_in_world: approach,
                camera_in_world,
                q: solution.q,
                manipulability: self.robot.manipulability(&solution.q),
                joint_limit_distance: self.robot.joint_limit_distance(&solution.q),
                acceleration_ratio: (acceleration / config.max_acceleration_mps2).max(joint_ratio),
            });
        }
        let max_manipulability = self
            .candidates
            .iter()
            .map(|c| c.manipulability)
            .fold(0.0_f64, f64::max)
            .max(f64::MIN_POSITIVE);
        let alpha = config.joint_limit_weight.clamp(0.0, 1.0);
        let quality = |c: &Candidate| {
            alpha * (1.0 + 8.0 * c.joint_limit_distance)
                + (1.0 - alpha) * c.manipulability / max_manipulability
        };
        let in_time = |c: &&Candidate| c.acceleration_ratio <= 1.0 + 1e-9;
        let best = if self.candidates.iter().any(|c| in_time(&c)) {
            self.candidates
                .iter()
                .filter(in_time)
                .max_by(|a, b| quality(a).total_cmp(&quality(b)))
        } else {
            self.candidates
                .iter()
                .min_by(|a, b| a.acceleration_ratio.total_cmp(&b.acceleration_ratio))
        }
        .ok_or(SelectionError::Unreachable { candidates: tried })?;
        let (scaled, arrival) = scale_time(
            best.time_secs - now_secs,
            camera,
            &best.camera_in_world,
            &best.ball_velocity_in_world,
            &config,
        );
        Ok(CatchPoint {
            time_secs: best.time_secs,
            ball_in_world: best.ball_in_world,
            ball_velocity_in_world: best.ball_velocity_in_world,
            approach_in_world: best.approach_in_world,
            camera_in_world: best.camera_in_world,
            q: best.q,
            quality: quality(best),
            scaled_time_secs: now_secs + scaled,
            arrival_velocity_in_world: arrival,
            acceleration_ratio: best.acceleration_ratio,
        })
    }
}

/// Most candidates one selection solves: 3 s of path at the default 10 ms step.
const MAX_CANDIDATES: usize = 300;

/// V-E's time scaling of the time to go `duration_secs` (see the module documentation); returns
/// the scaled time to go and the arrival velocity.
pub fn scale_time(
    duration_secs: f64,
    camera: &CameraMotion,
    camera_at_catch: &Point3<f64>,
    ball_velocity: &Vector3<f64>,
    config: &SelectionConfig,
) -> (f64, Vector3<f64>) {
    let t = duration_secs.max(1e-6);
    let mut arrival = *ball_velocity;
    let mut scaled = t;
    let speed = ball_velocity.norm();
    if speed > config.max_velocity_mps {
        arrival = ball_velocity * (config.max_velocity_mps / speed);
        scaled = scaled.max(t * speed / config.max_velocity_mps);
    }
    let acceleration = planned_peak_acceleration(t, camera, camera_at_catch, &arrival);
    if acceleration > config.max_acceleration_mps2 {
        scaled = scaled.max(t * (acceleration / config.max_acceleration_mps2).sqrt());
    }
    (scaled, arrival)
}

/// The largest acceleration of the cubic from `camera` (position, velocity) now to
/// `camera_at_catch` with `arrival` after `t` (at an end, [`cubic_end_accelerations`]).
pub fn planned_peak_acceleration(
    t: f64,
    camera: &CameraMotion,
    camera_at_catch: &Point3<f64>,
    arrival: &Vector3<f64>,
) -> f64 {
    let delta = camera_at_catch - camera.position_in_world;
    let (start, end) = cubic_end_accelerations(t, &delta, &camera.velocity_in_world, arrival);
    start.norm().max(end.norm())
}

/// The largest, over the axes, of the peak acceleration of the joint-space cubic from `q`,
/// `q_dot` now to `target` at rest after `t` (at an end, [`cubic_end_accelerations`]), over
/// that axis's `max_acceleration`.
pub fn joint_acceleration_ratio(
    t: f64,
    q: &JointVector,
    q_dot: &JointVector,
    target: &JointVector,
    max_acceleration: &JointVector,
) -> f64 {
    let (start, end) = cubic_end_accelerations(t, &(target - q), q_dot, &JointVector::zeros());
    start
        .abs()
        .sup(&end.abs())
        .component_div(max_acceleration)
        .max()
}

/// The accelerations at the start and the end of the cubic that moves by `delta` in `t` from
/// the velocity `v0` to `v1`. A cubic's acceleration is linear in time, so these are its
/// largest: `p̈(0) = (6·Δ − 2·t·(2·v₀ + v₁))/t²` and `p̈(t) = (−6·Δ + 2·t·(v₀ + 2·v₁))/t²`.
fn cubic_end_accelerations<const D: usize>(
    t: f64,
    delta: &SVector<f64, D>,
    v0: &SVector<f64, D>,
    v1: &SVector<f64, D>,
) -> (SVector<f64, D>, SVector<f64, D>) {
    let start = (delta * 6.0 - (v0 * 2.0 + v1) * (2.0 * t)) / (t * t);
    let end = (-delta * 6.0 + (v0 + v1 * 2.0) * (2.0 * t)) / (t * t);
    (start, end)
}
