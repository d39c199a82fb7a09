//! A throw's start and the time between throws: the baseline moves towards the side the ball
//! is first seen on, a ball that stays in view does not start a throw, one that reappears does,
//! the estimate a finished throw left on the bus never steers the next one, and the return to
//! the ready pose does not creep through its end.

use controller::{Controller, ControllerConfig, MeasuredJoints, Phase, StopReason};
use nalgebra::{Point2, Vector3};
use shared_types::camera::CameraIntrinsics;
use shared_types::kinematics::{JointVector, SmartSixOnTrack};
use shared_types::messages::{BallEstimate, Circle, Detection, ESTIMATE_HAS_CATCH_POINT};

const CYCLE_NANOS: u64 = 2_000_000;
/// A frame every 4 cycles (8 ms, about the camera's 140 fps).
const FRAME_CYCLES: u64 = 4;

/// The ready pose the cell starts in.
const READY_JOINTS: [f64; 7] = [0.0, 0.8, -0.5, 0.0, -0.3, 0.0, 0.0];

fn detection(sequence: u64, now: u64, centre_x_px: f64) -> Detection {
    let mut circles = [Circle::default(); 4];
    circles[0] = Circle {
        centre_x_px,
        centre_y_px: 184.0,
        radius_px: 12.0,
        affinity: 1.0,
    };
    Detection {
        frame_sequence: sequence,
        exposure_start_nanos: now,
        exposure_end_nanos: now,
        circles,
        circle_count: 1,
        ..Detection::default()
    }
}

fn estimate(sequence: u64, t0_nanos: u64) -> BallEstimate {
    BallEstimate {
        sequence,
        t0_nanos,
        p0_in_world_m: [6.5, 0.3, 1.6],
        v0_in_world_mps: [-6.3, 0.25, 3.6],
        catch_point_in_world_m: [1.52, 0.5, 1.25],
        catch_time_nanos: t0_nanos + 850_000_000,
        ball_velocity_at_catch_mps: [-5.6, 0.2, -4.4],
        motion_class: 1,
        flags: ESTIMATE_HAS_CATCH_POINT,
        ..BallEstimate::default()
    }
}

struct Cell {
    sut: Controller,
    measured: MeasuredJoints,
    now: u64,
    cycle: u64,
    /// Where the ball is seen in the image (px from the left edge).
    ball_x_px: f64,
}

impl Cell {
    fn new() -> Self {
        let sut = Controller::new(
            ControllerConfig::default(),
            SmartSixOnTrack::default(),
            CameraIntrinsics::default(),
        )
        .unwrap();
        Self {
            sut,
            measured: MeasuredJoints {
                positions: JointVector::from(READY_JOINTS),
                velocities: JointVector::zeros(),
            },
            now: 1_000_000_000_000,
            cycle: 0,
            ball_x_px: 256.0,
        }
    }

    /// Runs `cycles` cycles, the ball seen in every frame if `ball_in_view`, with `estimate`
    /// as the latest on the bus; the robot follows its commands exactly.
    fn run(&mut self, cycles: u64, ball_in_view: bool, estimate: Option<&BallEstimate>) -> Phase {
        for _ in 0..cycles {
            let frame = (ball_in_view && self.cycle.is_multiple_of(FRAME_CYCLES))
                .then(|| detection(self.cycle, self.now, self.ball_x_px));
            self.step(estimate, frame.as_ref());
        }
        self.sut.phase()
    }

    fn step(
        &mut self,
        estimate: Option<&BallEstimate>,
        frame: Option<&Detection>,
    ) -> controller::Command {
        let command = self.sut.step(self.now, &self.measured, estimate, frame);
        self.measured = MeasuredJoints {
            positions: command.joints.positions,
            velocities: command.joints.velocities,
        };
        self.now += CYCLE_NANOS;
        self.cycle += 1;
        command
    }
}

#[test]
fn the_baseline_moves_towards_the_side_the_ball_is_seen_on() {
    let robot = SmartSixOnTrack::default();
    let camera = CameraIntrinsics::default();
    let world_from_camera = robot.world_from_camera(&JointVector::from(READY_JOINTS));
    let preferred = Vector3::from(ControllerConfig::default().baseline_preferred_direction);
    for ball_x_px in [60.0, 452.0] {
        // The line of sight of the first detection, from the ready pose's kinematics.
        let s = camera.normalise(Point2::new(ball_x_px, 184.0));
        let bearing = world_from_camera.rotation * Vector3::new(s.x, s.y, 1.0);
        let mut cell = Cell::new();
        cell.ball_x_px = ball_x_px;
        let start = cell.step(None, None).desired_camera_position;
        assert_eq!(cell.run(200, true, None), Phase::Baseline);
        let moved = cell.step(None, None).desired_camera_position - start;
        assert!(
            moved.norm() > 0.05,
            "the baseline moved the camera {:.3} m in 0.4 s",
            moved.norm()
        );
        assert!(
            moved.dot(&bearing) > 0.0,
            "ball at x = {ball_x_px} px, bearing {bearing:?}: the baseline moved {moved:?}"
        );
        // Along the preferred line, one sense or the other.
        let along = moved.normalize().dot(&preferred).abs();
        assert!(
            along > 0.95,
            "the baseline left the preferred line: {moved:?}"
        );
    }
}

#[test]
fn a_ball_that_stays_in_view_starts_no_new_throw_and_one_that_reappears_does() {
    let mut cell = Cell::new();
    // One frame period, so that exactly one frame falls in it.
    let frame = FRAME_CYCLES;
    assert_eq!(
        cell.run(frame, true, None),
        Phase::Baseline,
        "the first sighting starts a throw"
    );
    // No estimate comes: the throw is given up, the arm rests, returns and is ready again.
    assert_eq!(
        cell.run(600, true, None),
        Phase::Stopping(StopReason::NoFirstEstimate)
    );
    assert_eq!(
        cell.run(2000, true, None),
        Phase::Idle,
        "back at the ready pose"
    );
    // The ball never left the image: no new throw however long it stays.
    assert_eq!(cell.run(500, true, None), Phase::Idle);
    // Gone for longer than ball_lost_secs, then back: a new throw.
    assert_eq!(cell.run(100, false, None), Phase::Idle);
    assert_eq!(cell.run(frame, true, None), Phase::Baseline);
}

#[test]
fn the_estimate_of_a_finished_throw_does_not_steer_the_next() {
    let mut cell = Cell::new();
    let first_t0 = cell.now;
    let frame = FRAME_CYCLES;
    cell.run(frame, true, None);
    let old = estimate(7, first_t0);
    assert_eq!(cell.run(20, true, Some(&old)), Phase::Tracking);
    // The ball is lost before the final estimate: the throw ends, the arm returns.
    cell.run(2500, false, Some(&old));
    assert_eq!(cell.sut.phase(), Phase::Idle);
    // The next throw: the bus still holds the first throw's estimate.
    assert_eq!(cell.run(frame, true, Some(&old)), Phase::Baseline);
    assert_eq!(
        cell.run(60, true, Some(&old)),
        Phase::Baseline,
        "old estimate ignored"
    );
    let new = estimate(0, cell.now);
    assert_eq!(cell.run(1, true, Some(&new)), Phase::Tracking);
}

/// A rolling ball (V-D) on the floor towards the arm: its catch point on the goal line, the
/// ball's centre a radius (8.5 cm ball) above the floor.
fn rolling_estimate(sequence: u64, t0_nanos: u64) -> BallEstimate {
    BallEstimate {
        catch_point_in_world_m: [0.8, 0.2, 0.0425],
        catch_time_nanos: t0_nanos + 1_200_000_000,
        ball_velocity_at_catch_mps: [-3.0, 0.1, 0.0],
        motion_class: 3,
        ..estimate(sequence, t0_nanos)
    }
}

#[test]
fn a_rolling_ball_lost_from_view_is_still_awaited_between_the_fingers_on_the_floor() {
    // The gripper's fingers are 5 cm wide across the closing direction: on a level optical
    // axis they hold a ball whose centre is within 2.5 cm of the axis' height.
    const HALF_FINGER_WIDTH_M: f64 = 0.025;
    let mut cell = Cell::new();
    let t0 = cell.now;
    cell.run(FRAME_CYCLES, true, None);
    let rolling = rolling_estimate(3, t0);
    assert_eq!(cell.run(20, true, Some(&rolling)), Phase::Tracking);
    // Coming down to the floor, the camera loses the ball 0.9 s before the catch.
    assert_eq!(cell.run(150, false, Some(&rolling)), Phase::Catching);
    let catch_nanos = rolling.catch_time_nanos;
    let mut at_catch = None;
    while cell.now <= catch_nanos {
        let command = cell
            .sut
            .step(cell.now, &cell.measured, Some(&rolling), None);
        cell.measured = MeasuredJoints {
            positions: command.joints.positions,
            velocities: command.joints.velocities,
        };
        at_catch = Some(command.desired_camera_position);
        cell.now += CYCLE_NANOS;
    }
    let camera = at_catch.expect("cycles up to the catch");
    let ball_centre_z = rolling.catch_point_in_world_m[2];
    assert!(
        (camera.z - ball_centre_z).abs() <= HALF_FINGER_WIDTH_M,
        "camera axis at {} m, ball centre at {ball_centre_z} m",
        camera.z
    );
    // The camera origin waits behind the catch point, on the ball's line.
    assert!((camera.y - 0.2).abs() < 0.01, "camera y {}", camera.y);
    assert!(camera.x < 0.8, "camera x {}", camera.x);

    // A flying ball lost as far from its catch is given up.
    let mut cell = Cell::new();
    let t0 = cell.now;
    cell.run(FRAME_CYCLES, true, None);
    let flying = estimate(3, t0);
    assert_eq!(cell.run(20, true, Some(&flying)), Phase::Tracking);
    let phase = cell.run(150, false, Some(&flying));
    assert!(matches!(phase, Phase::Stopping(_)), "{phase:?}");
}

/// A thrower waits for the arm to stand in its ready pose before the next throw; the cell
/// takes every axis within 2·10⁻³ of it as standing there (rad, track m). The controller must
/// be ready for that throw a moment later, not still creeping through the last millimetres of
/// its return while the ball comes: a ball already in view when it is ready again starts no
/// throw (a_ball_that_stays_in_view_…).
#[test]
fn the_return_to_the_ready_pose_ends_soon_after_the_arm_is_nearly_there() {
    const NEARLY_THERE: f64 = 2e-3;
    let ready = JointVector::from(READY_JOINTS);
    let mut cell = Cell::new();
    cell.run(FRAME_CYCLES, true, None);
    // No estimate comes: the throw is given up 1 s after its baseline took the arm away.
    while cell.sut.phase() != Phase::Stopping(StopReason::NoFirstEstimate) {
        assert!(cell.cycle < 1000, "the throw is given up");
        cell.run(1, true, None);
    }
    let away = (cell.measured.positions - ready).amax();
    assert!(
        away > 0.05,
        "the baseline moved the arm {away} from the ready pose"
    );
    let mut nearly_there_nanos = None;
    let mut returning_nanos = None;
    while cell.sut.phase() != Phase::Idle {
        assert!(cell.cycle < 5000, "no return within 10 s");
        cell.run(1, false, None);
        if cell.sut.phase() == Phase::Returning {
            returning_nanos.get_or_insert(cell.now);
        }
        if (cell.measured.positions - ready).amax() < NEARLY_THERE {
            nearly_there_nanos.get_or_insert(cell.now);
        }
    }
    let returning = returning_nanos.expect("the arm returned");
    let nearly_there = nearly_there_nanos.expect("the return ends at the ready pose");
    let tail_secs = (cell.now - nearly_there) as f64 * 1e-9;
    let return_secs = (cell.now - returning) as f64 * 1e-9;
    eprintln!("return {return_secs:.3} s from {away:.3}, its last 2e-3 {tail_secs:.3} s");
    // The cell releases a throw 0.2 s after it saw the arm there.
    assert!(
        tail_secs < 0.1,
        "the last 2e-3 of the return took {tail_secs:.3} s"
    );
}

/// A ball thrown while no throw could start (the arm still returning) is estimated all the
/// same, and its last estimate stays on the bus: it must not steer the next throw, whose first
/// detection comes long after that ball's `t₀`.
#[test]
fn the_estimate_of_a_ball_no_throw_started_on_does_not_steer_the_next() {
    let mut cell = Cell::new();
    let earlier_t0 = cell.now;
    // That ball came and went unseen by this controller; two seconds on, the next one.
    cell.run(1000, false, None);
    let earlier = estimate(40, earlier_t0);
    let first_detection = cell.now;
    assert_eq!(
        cell.run(FRAME_CYCLES, true, Some(&earlier)),
        Phase::Baseline
    );
    assert_eq!(
        cell.run(60, true, Some(&earlier)),
        Phase::Baseline,
        "the earlier ball's estimate ignored"
    );
    let new = estimate(0, first_detection);
    assert_eq!(cell.run(1, true, Some(&new)), Phase::Tracking);
}
