//! The controller in closed loop with a simulated robot, a ball moving under the ballistic model
//! (with its bounces and its slide on the floor), detections made by projecting the true ball
//! into the camera of the robot's *actual* pose, and estimates that converge on the truth.
//!
//! Two robots: an ideal one that is exactly where it was commanded, and a servo with a cycle of
//! delay and a first-order lag (`q ← q + Δt/τ·(q_target,k−1 − q)`), as a position-controlled C4G
//! axis behaves; the catch is judged on the actual pose.

use controller::{Controller, ControllerConfig, MeasuredJoints, Phase};
use nalgebra::{Point3, Vector3};
use shared_types::camera::CameraIntrinsics;
use shared_types::flight::{BallState, BallisticModel, FlightConfig};
use shared_types::kinematics::{JointVector, SmartSixOnTrack};
use shared_types::messages::{
    BallEstimate, Circle, Detection, ESTIMATE_FINAL, ESTIMATE_HAS_CATCH_POINT, GripperAction,
    MotionClass,
};

const CYCLE_SECS: f64 = 0.002;
const CYCLE_NANOS: u64 = 2_000_000;
const FRAME_NANOS: u64 = 7_142_857;
const START_NANOS: u64 = 1_000_000_000_000;
/// Distance from the camera to the grasp centre along the optical axis, as configured (m).
const GRASP_OFFSET_M: f64 = 0.12;
/// The cell's default gripper, from the camera along the optical axis: the palm and the
/// fingertips (m); its open gap (m) and closing time (s); and the ball's diameter (m).
const PALM_FROM_CAMERA_M: f64 = 0.0675;
const FINGERTIPS_FROM_CAMERA_M: f64 = 0.1825;
const FINGER_GAP_OPEN_M: f64 = 0.14;
const FINGERS_CLOSING_SECS: f64 = 0.05;
const BALL_DIAMETER_M: f64 = 0.085;
/// Estimates start this long after the throw (s), once the baseline has given a data set.
const FIRST_ESTIMATE_SECS: f64 = 0.32;

/// How the simulated axes follow the commands.
#[derive(Debug, Clone, Copy)]
enum Servo {
    /// Exactly at the commanded position.
    Ideal,
    /// One cycle of delay, then a first-order lag of time constant `tau_secs`.
    Lag { tau_secs: f64 },
}

/// The robot's axes as the servo moves them.
struct Axes {
    servo: Servo,
    actual: JointVector,
    velocity: JointVector,
    /// Last cycle's target, applied this cycle (the delay).
    pending: JointVector,
}

impl Axes {
    fn new(servo: Servo, q: JointVector) -> Self {
        Self {
            servo,
            actual: q,
            velocity: JointVector::zeros(),
            pending: q,
        }
    }

    fn follow(&mut self, target: &JointVector, target_velocity: &JointVector) {
        match self.servo {
            Servo::Ideal => {
                self.actual = *target;
                self.velocity = *target_velocity;
            }
            Servo::Lag { tau_secs } => {
                let before = self.actual;
                self.actual += (self.pending - self.actual) * (CYCLE_SECS / tau_secs);
                self.velocity = (self.actual - before) / CYCLE_SECS;
                self.pending = *target;
            }
        }
    }
}

/// One throw: where the ball starts, and what the estimator will report.
#[derive(Debug, Clone, Copy)]
struct Throw {
    /// Released at this time (ns).
    start_nanos: u64,
    launch: BallState,
    class: MotionClass,
    /// Seconds after the release when the ball is at the catch point.
    catch_secs: f64,
    /// The final estimate comes this long after the release (s).
    final_after_secs: f64,
    /// Between these times after the release (s) the camera does not see the ball and no
    /// estimate comes: the ball is too near and too fast for the detector, or out of view.
    blind_secs: Option<(f64, f64)>,
    /// When the ball bounces before the catch (s after the release).
    bounce_secs: Option<f64>,
}

impl Throw {
    fn catch_nanos(&self) -> u64 {
        self.start_nanos + (self.catch_secs * 1e9) as u64
    }
}

/// The launch velocity that takes the ball from `p0` through `through` at `after_secs`, by
/// shooting on the ballistic model (drag makes it nonlinear; a few fixed-point rounds converge).
fn launch_velocity(
    model: &BallisticModel,
    p0: Vector3<f64>,
    through: Vector3<f64>,
    after_secs: f64,
) -> Vector3<f64> {
    let mut v0 = (through - p0) / after_secs - model.gravity() * (0.5 * after_secs);
    for _ in 0..50 {
        let state = BallState::launch(Point3::from(p0), v0);
        let reached = model.state_at(&state, after_secs).unwrap().position.coords;
        v0 += (through - reached) / after_secs;
    }
    v0
}

/// First time after the release when the ball's x falls to `x_m` (bisection on the model).
fn time_at_x(model: &BallisticModel, launch: &BallState, x_m: f64) -> f64 {
    let x_at = |t: f64| model.state_at(launch, t).unwrap().position.x;
    let mut high = 0.01;
    while x_at(high) > x_m {
        high += 0.01;
        assert!(high < 5.0, "the ball never reaches x = {x_m}");
    }
    let mut low = high - 0.01;
    for _ in 0..60 {
        let mid = 0.5 * (low + high);
        if x_at(mid) > x_m {
            low = mid;
        } else {
            high = mid;
        }
    }
    high
}

fn model() -> BallisticModel {
    BallisticModel::new(&FlightConfig::default()).unwrap()
}

/// The nominal flying throw: from 6.5 m out and 1.6 m up, 0.85 s later through the middle of
/// the shell, some 30 cm deep, where the camera can face the thrower (1.4 m out, 1.2 m up) and
/// 10 cm to the side of the ready pose, past the end of the 15 cm baseline. Catches near the
/// shell's edges miss by 2–4 cm in this loop (1.52 m out, or 1.3 m out and 1.3 m up), one 1.35 m
/// out and straight ahead by 20 cm when the ball is lost 0.15 s before the catch.
fn flying(start_nanos: u64) -> Throw {
    let model = model();
    let p0 = Vector3::new(6.5, 0.3, 1.6);
    let v0 = launch_velocity(&model, p0, Vector3::new(1.4, 0.1, 1.2), 0.85);
    Throw {
        start_nanos,
        launch: BallState::launch(Point3::from(p0), v0),
        class: MotionClass::Flying,
        catch_secs: 0.85,
        final_after_secs: 0.55,
        blind_secs: None,
        bounce_secs: None,
    }
}

/// A throw that bounces on the floor about 3.6 m out and is caught near the top of its rise,
/// 1.42 m out, 0.3 s after the bounce. Even with these exact estimates the catch after a bounce
/// is narrow in this loop: within 5 mm at 1.40–1.45 m out (2.8 mm here), but 2.1–5.2 cm off at
/// 1.35 m and from 1.50 to 1.70 m, where the ball still rises at 0.6–1.2 m/s.
fn bouncing(start_nanos: u64) -> Throw {
    let model = model();
    let p0 = Vector3::new(6.5, 0.3, 1.4);
    let launch = BallState::launch(Point3::from(p0), Vector3::new(-7.0, 0.2, 1.0));
    let catch_secs = time_at_x(&model, &launch, 1.42);
    let at_catch = model.state_at(&launch, catch_secs).unwrap();
    assert_eq!(
        at_catch.bounces, 1,
        "the throw bounces once before the catch"
    );
    let bounce_secs = (1..)
        .map(|ms| f64::from(ms) * 1e-3)
        .find(|&t| model.state_at(&launch, t).unwrap().bounces == 1);
    Throw {
        start_nanos,
        launch,
        class: MotionClass::Bouncing,
        catch_secs,
        final_after_secs: catch_secs - 0.3,
        blind_secs: None,
        bounce_secs,
    }
}

/// A ball rolled along the floor, caught where it crosses the goal line x = 1.15 m.
fn rolling(start_nanos: u64) -> Throw {
    let model = model();
    let radius = 0.5 * FlightConfig::default().ball_diameter_m;
    let launch = BallState::launch(
        Point3::new(5.5, 0.35, radius),
        Vector3::new(-4.0, 0.05, 0.0),
    );
    let catch_secs = time_at_x(&model, &launch, 1.15);
    Throw {
        start_nanos,
        launch,
        class: MotionClass::Rolling,
        catch_secs,
        final_after_secs: catch_secs - 0.3,
        blind_secs: None,
        bounce_secs: None,
    }
}

/// What happened at one throw's catch time.
#[derive(Debug, Clone, Copy)]
struct CatchOutcome {
    /// Grasp centre to ball (m).
    miss_m: f64,
    /// Horizontal part of the miss (m).
    horizontal_miss_m: f64,
    /// Camera height (m) and the vertical component of its optical axis.
    camera_height_m: f64,
    optical_axis_z: f64,
    /// Angle between the optical axis and the direction the ball comes from (degrees).
    axis_off_path_deg: f64,
    /// How far in front of the camera the ball was when the closing fingers' gap narrowed to
    /// its diameter (m).
    ball_depth_at_narrowing_m: Option<f64>,
    frames_out_of_view: usize,
    frames_checked: usize,
}

struct Run {
    catches: Vec<CatchOutcome>,
    worst_limit_violation: Option<String>,
    final_phase: Phase,
    final_speed: f64,
    /// Distance from the ready pose at the end (rad, track m).
    final_distance_from_ready: f64,
    /// Largest distance from the ready pose while Idle between throws (rad, track m).
    idle_distance_from_ready: f64,
    phases_seen: Vec<Phase>,
}

/// The ready pose of the arm: camera 1.2 m up, looking along +x at the thrower.
fn ready_pose() -> JointVector {
    JointVector::from([0.0, 0.8, -0.5, 0.0, -0.3, 0.0, 0.0])
}

/// The ready pose with the wrist (joint 5) bent so that the camera looks at `target`: the angle
/// that puts it nearest the image centre, by a scan over joint 5.
fn ready_pose_looking_at(target: &Point3<f64>) -> JointVector {
    let robot = SmartSixOnTrack::default();
    let off_centre = |q5: f64| {
        let mut q = ready_pose();
        q[4] = q5;
        let in_camera = robot.world_from_camera(&q).inverse_transform_point(target);
        let s = in_camera.coords.xy() / in_camera.z;
        (
            if in_camera.z > 0.0 {
                s.norm()
            } else {
                f64::INFINITY
            },
            q,
        )
    };
    (0..=400)
        .map(|i| off_centre(-1.5 + 3.0 * f64::from(i) / 400.0))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, q)| q)
        .unwrap()
}

/// After its catch time plus this (s) a throw's ball is no longer drawn: it was caught and
/// dropped out of view, or flew past.
const BALL_GONE_AFTER_CATCH_SECS: f64 = 0.5;

/// Plays `throws` in order against the controller until `end_nanos`, from the pose `start`.
fn run(throws: &[Throw], servo: Servo, start: JointVector, end_nanos: u64) -> Run {
    let robot = SmartSixOnTrack::default();
    let camera = CameraIntrinsics::default();
    let config = ControllerConfig::default();
    let mut sut = Controller::new(config, robot.clone(), camera).unwrap();
    let model = model();
    let mut axes = Axes::new(servo, start);
    let mut next_frame = START_NANOS;
    let mut frame_sequence = 0u64;
    let mut detection: Option<Detection> = None;
    let mut estimate: Option<BallEstimate> = None;
    let mut estimate_sequence = 0u64;
    let mut catches: Vec<Option<CatchOutcome>> = vec![None; throws.len()];
    let mut out_of_view = vec![(0usize, 0usize); throws.len()];
    let mut closed_at: Vec<Option<u64>> = vec![None; throws.len()];
    let mut depth_at_narrowing: Vec<Option<f64>> = vec![None; throws.len()];
    let mut worst_limit_violation = None;
    let mut idle_distance_from_ready = 0.0_f64;
    let mut phases_seen = Vec::new();
    let mut now = START_NANOS;
    while now < end_nanos {
        // The current throw: the latest released.
        let current = throws.iter().rposition(|t| t.start_nanos <= now);
        let world_from_camera = robot.world_from_camera(&axes.actual);
        if now >= next_frame {
            let mut circles = [Circle::default(); 4];
            let mut circle_count = 0;
            if let Some(index) = current {
                let throw = &throws[index];
                let since = (now - throw.start_nanos) as f64 * 1e-9;
                let ball = model.state_at(&throw.launch, since).unwrap();
                let in_camera = world_from_camera.inverse_transform_point(&ball.position);
                let pixel = camera.project(&in_camera).filter(|p| {
                    p.x >= 0.0
                        && p.y >= 0.0
                        && p.x <= f64::from(camera.width_px - 1)
                        && p.y <= f64::from(camera.height_px - 1)
                });
                // About a bounce the camera looks at the ball's motion averaged over the window
                // (the controller's module docs), and the ball may leave the narrow image there.
                let about_bounce = throw.bounce_secs.is_some_and(|bounce| {
                    (since - bounce).abs() <= config.bounce_look_half_window_secs
                });
                if since < throw.final_after_secs && !about_bounce {
                    out_of_view[index].1 += 1;
                    if pixel.is_none() {
                        out_of_view[index].0 += 1;
                    }
                }
                let blind = throw
                    .blind_secs
                    .is_some_and(|(from, until)| (from..until).contains(&since));
                let gone = blind || since > throw.catch_secs + BALL_GONE_AFTER_CATCH_SECS;
                if let Some(p) = pixel.filter(|_| !gone) {
                    circles[0] = Circle {
                        centre_x_px: p.x,
                        centre_y_px: p.y,
                        radius_px: 12.0,
                        affinity: 1.0,
                    };
                    circle_count = 1;
                }
                // Estimates from FIRST_ESTIMATE_SECS on, one per frame, converging from 5 cm.
                if since >= FIRST_ESTIMATE_SECS && since < throw.final_after_secs + 0.01 && !blind {
                    let span = throw.final_after_secs - FIRST_ESTIMATE_SECS;
                    let error = 0.05 * (1.0 - (since - FIRST_ESTIMATE_SECS) / span).max(0.0);
                    let at_catch = model.state_at(&throw.launch, throw.catch_secs).unwrap();
                    let mut flags = ESTIMATE_HAS_CATCH_POINT;
                    if since >= throw.final_after_secs {
                        flags |= ESTIMATE_FINAL;
                    }
                    estimate = Some(BallEstimate {
                        sequence: estimate_sequence,
                        t0_nanos: throw.start_nanos,
                        p0_in_world_m: throw.launch.position.coords.into(),
                        v0_in_world_mps: throw.launch.velocity.into(),
                        catch_point_in_world_m: (at_catch.position.coords
                            + Vector3::new(0.0, error, -error))
                        .into(),
                        catch_time_nanos: throw.catch_nanos(),
                        ball_velocity_at_catch_mps: at_catch.velocity.into(),
                        motion_class: throw.class as u32,
                        flags,
                        ..BallEstimate::default()
                    });
                    estimate_sequence += 1;
                }
            }
            detection = Some(Detection {
                frame_sequence,
                exposure_start_nanos: now,
                exposure_end_nanos: now,
                circles,
                circle_count,
                ..Detection::default()
            });
            frame_sequence += 1;
            next_frame += FRAME_NANOS;
        }
        let measured = MeasuredJoints {
            positions: axes.actual,
            velocities: axes.velocity,
        };
        let previous_velocities = sut
            .last_command()
            .map_or(JointVector::zeros(), |c| c.velocities);
        let command = sut.step(now, &measured, estimate.as_ref(), detection.as_ref());
        let acceleration = (command.joints.velocities - previous_velocities) / CYCLE_SECS;
        let checks = [
            robot.check_positions(&command.joints.positions),
            robot.check_velocities(&command.joints.velocities),
            robot.check_accelerations(&(acceleration * (1.0 - 1e-9))),
        ];
        if let Some(Err(violation)) = checks.into_iter().find(|c| c.is_err()) {
            worst_limit_violation.get_or_insert(violation.to_string());
        }
        if phases_seen.last() != Some(&command.phase) {
            phases_seen.push(command.phase);
        }
        if command.phase == Phase::Idle && phases_seen.len() > 1 {
            let distance = (sut.ready_pose() - command.joints.positions).amax();
            idle_distance_from_ready = idle_distance_from_ready.max(distance);
        }
        axes.follow(&command.joints.positions, &command.joints.velocities);
        if let Some(index) = current
            && command.gripper == GripperAction::Close
        {
            let since_close = (now - *closed_at[index].get_or_insert(now)) as f64 * 1e-9;
            let gap = FINGER_GAP_OPEN_M * (1.0 - since_close / FINGERS_CLOSING_SECS).max(0.0);
            if gap < BALL_DIAMETER_M && depth_at_narrowing[index].is_none() {
                let throw = &throws[index];
                let since = (now - throw.start_nanos) as f64 * 1e-9;
                let ball = model.state_at(&throw.launch, since).unwrap().position;
                let in_camera = robot
                    .world_from_camera(&axes.actual)
                    .inverse_transform_point(&ball);
                depth_at_narrowing[index] = Some(in_camera.z);
            }
        }
        now += CYCLE_NANOS;
        for (index, throw) in throws.iter().enumerate() {
            if catches[index].is_none() && now >= throw.catch_nanos() {
                let pose = robot.world_from_camera(&axes.actual);
                let axis = pose.rotation * Vector3::z();
                let grasp = pose.translation.vector + axis * GRASP_OFFSET_M;
                let since = (now - throw.start_nanos) as f64 * 1e-9;
                let state = model.state_at(&throw.launch, since).unwrap();
                let ball = state.position.coords;
                let miss = grasp - ball;
                catches[index] = Some(CatchOutcome {
                    miss_m: miss.norm(),
                    horizontal_miss_m: miss.xy().norm(),
                    camera_height_m: pose.translation.vector.z,
                    optical_axis_z: axis.z,
                    axis_off_path_deg: axis.angle(&-state.velocity).to_degrees(),
                    // Filled in at the end: the gap narrows about when the catch is judged.
                    ball_depth_at_narrowing_m: None,
                    frames_out_of_view: out_of_view[index].0,
                    frames_checked: out_of_view[index].1,
                });
            }
        }
    }
    Run {
        catches: catches
            .into_iter()
            .zip(depth_at_narrowing)
            .map(|(c, depth)| CatchOutcome {
                ball_depth_at_narrowing_m: depth,
                ..c.expect("catch time reached")
            })
            .collect(),
        worst_limit_violation,
        final_phase: sut.phase(),
        final_speed: axes.velocity.norm(),
        final_distance_from_ready: (sut.ready_pose() - axes.actual).amax(),
        idle_distance_from_ready,
        phases_seen,
    }
}

/// Runs one throw until the arm is back at its ready pose.
fn single(throw: Throw, servo: Servo, start: JointVector) -> (CatchOutcome, Run) {
    let end = throw.catch_nanos() + 4_000_000_000;
    let run = run(&[throw], servo, start, end);
    println!(
        "{:?}, phases {:?}, from ready {}",
        run.catches[0], run.phases_seen, run.final_distance_from_ready
    );
    (run.catches[0], run)
}

/// The closing fingers' gap, shrinking linearly from the opening, narrows to the ball's
/// diameter while the ball is between the fingers, past the fingertips and short of the palm:
/// closed earlier, the fingers would meet the ball with their tips.
fn assert_closed_in_time(outcome: &CatchOutcome) {
    let depth = outcome
        .ball_depth_at_narrowing_m
        .expect("the fingers narrow to the ball's diameter");
    assert!(
        (PALM_FROM_CAMERA_M..=FINGERTIPS_FROM_CAMERA_M).contains(&depth),
        "the gap narrowed to the ball's diameter with the ball {depth} m in front of the camera"
    );
}

fn assert_caught_in_view(outcome: &CatchOutcome, run: &Run) {
    assert_eq!(run.worst_limit_violation, None);
    assert!(
        outcome.miss_m < 0.02,
        "grasp point {} m from the ball",
        outcome.miss_m
    );
    assert_closed_in_time(outcome);
    assert_eq!(
        outcome.frames_out_of_view, 0,
        "out of {} frames",
        outcome.frames_checked
    );
    assert!(outcome.frames_checked > 30);
    assert!(
        run.phases_seen.contains(&Phase::Done),
        "{:?}",
        run.phases_seen
    );
}

fn assert_back_at_rest_and_ready(run: &Run) {
    assert_eq!(run.final_phase, Phase::Idle, "{:?}", run.phases_seen);
    assert!(
        run.final_speed < 1e-3,
        "still moving at {}",
        run.final_speed
    );
}

#[test]
fn a_nominal_flying_throw_is_caught_within_limits_with_the_ball_in_view() {
    let (outcome, run) = single(
        flying(START_NANOS + 100_000_000),
        Servo::Ideal,
        ready_pose(),
    );
    assert_caught_in_view(&outcome, &run);
    assert_back_at_rest_and_ready(&run);
}

#[test]
fn a_ball_lost_from_view_just_before_the_catch_is_caught_on_the_last_plan() {
    // No final estimate: the detections and the estimates stop 0.2 s before the catch, within
    // the commit horizon, as when the ball grows too large for the detector.
    let mut throw = flying(START_NANOS + 100_000_000);
    // The estimates converge as the ball goes blind, but none of them is final.
    throw.final_after_secs = throw.catch_secs - 0.2;
    throw.blind_secs = Some((throw.final_after_secs, f64::INFINITY));
    let (outcome, run) = single(throw, Servo::Ideal, ready_pose());
    assert!(
        run.phases_seen.contains(&Phase::Catching),
        "{:?}",
        run.phases_seen
    );
    assert_closed_in_time(&outcome);
    // Within the capture volume's narrowest half-width (2.5 cm along the fingers): the axis is
    // aligned for the catch later than after a final estimate, so less tightly than nominal.
    assert!(
        outcome.miss_m < 0.025,
        "grasp point {} m from the ball",
        outcome.miss_m
    );
}

#[test]
fn the_catch_survives_a_lagging_servo_with_a_cycle_of_delay() {
    let (outcome, run) = single(
        flying(START_NANOS + 100_000_000),
        Servo::Lag { tau_secs: 0.008 },
        ready_pose(),
    );
    assert_caught_in_view(&outcome, &run);
    assert_back_at_rest_and_ready(&run);
}

#[test]
fn a_bouncing_throw_is_caught_after_its_bounce() {
    let (outcome, run) = single(
        bouncing(START_NANOS + 100_000_000),
        Servo::Ideal,
        ready_pose(),
    );
    assert_caught_in_view(&outcome, &run);
    // The rising ball meets the gripper along its axis, the tangent (13° in this test), not
    // 28° off it, as along the chord to the bounce point, sliding sideways off the pads.
    assert!(
        outcome.axis_off_path_deg < 20.0,
        "the ball comes {:.1}° off the gripper's axis",
        outcome.axis_off_path_deg
    );
    assert_back_at_rest_and_ready(&run);
}

#[test]
fn a_bouncing_ball_unseen_about_its_bounce_is_still_caught() {
    // Neither detections nor estimates for 0.16 s about the bounce, longer than both the lost-ball
    // time (0.15 s) and the estimate time-out (0.1 s): the planned bounce is where the ball
    // is expected out of view, so the arm does not give up the throw there.
    let mut throw = bouncing(START_NANOS + 100_000_000);
    let bounce = throw.bounce_secs.expect("the throw bounces");
    throw.blind_secs = Some((bounce - 0.1, bounce + 0.06));
    let (outcome, run) = single(throw, Servo::Ideal, ready_pose());
    assert!(
        !run.phases_seen
            .iter()
            .any(|phase| matches!(phase, Phase::Stopping(_))),
        "{:?}",
        run.phases_seen
    );
    // The blind spell swallows the final estimate (0.3 s before the catch), so the catch is on
    // the last plan, from an estimate this test's converging errors leave 1.8 cm off: within a
    // few centimetres, where an arm that gave up would be tens of centimetres away.
    assert!(
        outcome.miss_m < 0.035,
        "grasp point {} m from the ball",
        outcome.miss_m
    );
    assert_closed_in_time(&outcome);
}

#[test]
fn a_ball_unseen_about_its_bounce_is_caught_on_the_estimates_after_it() {
    // Blind from 0.1 s before the bounce to 0.06 s after it, within the commit horizon of the
    // catch 0.3 s after the bounce; the estimates converge until 0.1 s after the bounce, so
    // the plan made before the blind spell is a centimetre and a half off. The arm must not
    // commit to it while the ball is merely out of view about its bounce.
    let mut throw = bouncing(START_NANOS + 100_000_000);
    let bounce = throw.bounce_secs.expect("the throw bounces");
    throw.blind_secs = Some((bounce - 0.1, bounce + 0.06));
    throw.final_after_secs = bounce + 0.1;
    let (outcome, run) = single(throw, Servo::Ideal, ready_pose());
    assert_caught_in_view(&outcome, &run);
}

#[test]
fn a_rolling_ball_meets_open_fingers_on_the_floor_with_the_camera_level() {
    let throw = rolling(START_NANOS + 100_000_000);
    // Waiting for a rolling ball, the camera looks down at the floor where it comes from.
    let start = ready_pose_looking_at(&throw.launch.position);
    let (outcome, run) = single(throw, Servo::Ideal, start);
    let config = ControllerConfig::default();
    assert_eq!(run.worst_limit_violation, None);
    // V-D: the camera parallel to the floor at its safety height, the grasp centre on the
    // ball's line along the floor (the fingers reach down to it).
    assert!(
        outcome.optical_axis_z.abs() < 0.05,
        "axis z {}",
        outcome.optical_axis_z
    );
    let height = config.floor_height_m + config.rolling_camera_height_m;
    assert!(
        (outcome.camera_height_m - height).abs() < 0.02,
        "camera at {} m",
        outcome.camera_height_m
    );
    assert!(
        outcome.horizontal_miss_m < 0.02,
        "grasp centre {} m from the ball's line",
        outcome.horizontal_miss_m
    );
    assert_eq!(
        outcome.frames_out_of_view, 0,
        "of {}",
        outcome.frames_checked
    );
    assert_back_at_rest_and_ready(&run);
}

#[test]
fn throws_in_sequence_are_each_caught_from_the_ready_pose() {
    let first = flying(START_NANOS + 100_000_000);
    let second = flying(first.catch_nanos() + 3_000_000_000);
    let end = second.catch_nanos() + 3_000_000_000;
    let run = run(&[first, second], Servo::Ideal, ready_pose(), end);
    println!("{:?}, phases {:?}", run.catches, run.phases_seen);
    for outcome in &run.catches {
        assert_caught_in_view(outcome, &run);
    }
    // Between the throws the arm was back at the ready pose, and the first throw's final
    // estimate (still the latest on the bus) did not steer the second.
    let idles = run
        .phases_seen
        .iter()
        .filter(|p| **p == Phase::Idle)
        .count();
    assert_eq!(idles, 3, "{:?}", run.phases_seen);
    assert!(run.idle_distance_from_ready < 2e-3);
    assert_back_at_rest_and_ready(&run);
}
