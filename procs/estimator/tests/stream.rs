//! The process's logic without the bus: camera poses at exposure midpoint plus the latency
//! offset, throws segmented by the ball's absence, a final estimate ending the throw, and a
//! replacement rebuilding a throw in progress from the measurement history.

mod common;

use approx::assert_relative_eq;
use common::{Kind, camera_centre, look_at, throw};
use estimator::Implementation;
use estimator::stream::{ProcessConfig, ThrowEvent, Tracker};
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use shared_types::camera::CameraIntrinsics;
use shared_types::kinematics::{ClikOptions, ClikTarget, JointVector, SmartSixOnTrack};
use shared_types::messages::{BallEstimate, BallMeasurement, Circle, Detection, RobotState};

const ORIGIN_NANOS: u64 = 10_000_000_000;
const FRAME_NANOS: u64 = 7_142_857;

/// The arm's ready pose, which the robot states carry for the catch point selection.
const READY_JOINTS: [f64; 7] = [0.0, 0.8, -0.5, 0.0, -0.3, 0.0, 0.0];

fn state(cycle: u64, stamp_nanos: u64, pose: &Isometry3<f64>) -> RobotState {
    let q = pose.rotation.coords;
    RobotState {
        cycle,
        stamp_nanos,
        joint_positions: READY_JOINTS,
        camera_position_in_world_m: pose.translation.vector.into(),
        world_from_camera_rotation_xyzw: [q.x, q.y, q.z, q.w],
        ..RobotState::default()
    }
}

/// A detection of frame `k`, exposed for 2 ms around `mid_nanos`, with a ball at `pixel`.
fn detection(k: u64, mid_nanos: u64, pixel: Option<(f64, f64)>) -> Detection {
    let mut d = Detection {
        frame_sequence: k,
        exposure_start_nanos: mid_nanos - 1_000_000,
        exposure_end_nanos: mid_nanos + 1_000_000,
        ..Detection::default()
    };
    if let Some((x, y)) = pixel {
        d.circles[0] = Circle {
            centre_x_px: x,
            centre_y_px: y,
            radius_px: 11.0,
            affinity: 0.9,
        };
        d.circle_count = 1;
    }
    d
}

/// A camera sliding along y at 1 m/s from the origin time.
fn sliding_camera(t_secs: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.2, -0.25 + t_secs, 1.1),
        UnitQuaternion::from_euler_angles(-1.5, 0.0, -1.5),
    )
}

fn feed_sliding_states(tracker: &mut Tracker, until_nanos: u64) {
    let mut k = 0;
    while ORIGIN_NANOS + k * 2_000_000 <= until_nanos {
        let stamp = ORIGIN_NANOS + k * 2_000_000;
        let t = (stamp - ORIGIN_NANOS) as f64 * 1e-9;
        tracker
            .robot_state(&state(k, stamp, &sliding_camera(t)))
            .unwrap();
        k += 1;
    }
}

#[test]
fn the_camera_pose_is_taken_at_the_exposure_midpoint_plus_the_latency_offset() {
    for offset_ms in [0.0, 3.0, -2.5] {
        let mut config = ProcessConfig::default();
        config.stream.latency_offset_ms = offset_ms;
        let mut sut = Tracker::new(Implementation::Paper, &config).unwrap();
        feed_sliding_states(&mut sut, ORIGIN_NANOS + 200_000_000);
        let mid_nanos = ORIGIN_NANOS + 100_300_000;
        let out = sut
            .detection(&detection(0, mid_nanos, Some((250.0, 180.0))))
            .unwrap();
        let m = out.measurement.expect("a measurement");
        assert_eq!(m.stamp_nanos, mid_nanos);
        // The camera moves 1 m/s along y: its y is the pose time's.
        let pose_secs = 0.1003 + offset_ms * 1e-3;
        assert_relative_eq!(
            m.camera_position_in_world_m[1],
            -0.25 + pose_secs,
            epsilon = 1e-9
        );
    }
}

#[test]
fn a_throw_ends_when_the_ball_is_lost_and_the_next_starts_after_its_absence() {
    let mut sut = Tracker::new(Implementation::Paper, &ProcessConfig::default()).unwrap();
    feed_sliding_states(&mut sut, ORIGIN_NANOS + 1_000_000_000);
    let mid = |k: u64| ORIGIN_NANOS + 10_000_000 + k * FRAME_NANOS;
    let mut events = Vec::new();
    let mut starts = Vec::new();
    // Ball in frames 0–19, absent in 20–49 (214 ms), back from 50 on.
    for k in 0..60 {
        let pixel = (!(20..50).contains(&k)).then_some((250.0 + k as f64, 180.0));
        let out = sut.detection(&detection(k, mid(k), pixel)).unwrap();
        if let Some(m) = out.measurement {
            starts.push((k, m.throw_start_nanos));
        }
        if let Some(event) = out.event {
            events.push((k, event));
        }
    }
    // 150 ms of absence after frame 19 is reached at frame 41 (22 frames = 157 ms).
    assert_eq!(
        events,
        vec![
            (
                0,
                ThrowEvent::Started {
                    start_nanos: mid(0)
                }
            ),
            (
                41,
                ThrowEvent::Lost {
                    start_nanos: mid(0)
                }
            ),
            (
                50,
                ThrowEvent::Started {
                    start_nanos: mid(50)
                }
            ),
        ]
    );
    assert!(
        starts
            .iter()
            .all(|(k, start)| *start == if *k < 20 { mid(0) } else { mid(50) })
    );
    assert_eq!(starts.len(), 30);
}

/// Robot states and detections of a synthetic flying throw, frame `k` at `mid(k)`.
struct SyntheticThrow {
    throw: common::Throw,
    camera: CameraIntrinsics,
}

impl SyntheticThrow {
    fn new(seed: u64) -> Self {
        Self {
            throw: throw(Kind::Flying, seed),
            camera: CameraIntrinsics::default(),
        }
    }
    fn mid(k: u64) -> u64 {
        ORIGIN_NANOS + k * FRAME_NANOS
    }
    fn pose(&self, t: f64) -> Isometry3<f64> {
        look_at(camera_centre(t), self.throw.position((t - 0.02).max(0.0)))
    }
    fn states(&self, tracker: &mut Tracker, from_cycle: u64, to_cycle: u64) {
        for c in from_cycle..to_cycle {
            let stamp = ORIGIN_NANOS + c * 2_000_000;
            let t = (stamp - ORIGIN_NANOS) as f64 * 1e-9;
            tracker
                .robot_state(&state(c, stamp, &self.pose(t)))
                .unwrap();
        }
    }
    fn detection(&self, k: u64) -> Detection {
        let t = (Self::mid(k) - ORIGIN_NANOS) as f64 * 1e-9;
        let in_camera = self
            .pose(t)
            .inverse_transform_point(&self.throw.position(t));
        let pixel = self.camera.project(&in_camera).unwrap();
        detection(k, Self::mid(k), Some((pixel.x, pixel.y)))
    }
    /// Feeds frames `frames` (with their states) and returns the measurements published.
    fn feed(&self, tracker: &mut Tracker, frames: std::ops::Range<u64>) -> Vec<BallMeasurement> {
        let mut out = Vec::new();
        let cycle_of = |k: u64| (Self::mid(k) - ORIGIN_NANOS) / 2_000_000;
        let mut next_cycle = cycle_of(frames.start).saturating_sub(1);
        for k in frames {
            // The states around the exposure, as the controller streams them.
            let until = cycle_of(k) + 2;
            self.states(tracker, next_cycle, until);
            next_cycle = until;
            let result = tracker.detection(&self.detection(k)).unwrap();
            out.extend(result.measurement);
        }
        out
    }
}

/// A throw's first 80 frames, the measurement history the paper's estimator published of them,
/// and an EKF that saw them one by one: its state is the truth a rebuild must reach.
fn eighty_frames_and_their_witness()
-> (SyntheticThrow, ProcessConfig, Vec<BallMeasurement>, Tracker) {
    let synthetic = SyntheticThrow::new(5);
    let config = ProcessConfig::default();
    let mut running = Tracker::new(Implementation::Paper, &config).unwrap();
    let history = synthetic.feed(&mut running, 0..80);
    let mut witness = Tracker::new(Implementation::Ekf, &config).unwrap();
    synthetic.feed(&mut witness, 0..80);
    (synthetic, config, history, witness)
}

/// The published estimate is the witness's, which saw every frame of the throw from frame 0.
fn assert_same_throw_as(published: &BallEstimate, witness: &Tracker) {
    let expected = witness.estimator().estimate().unwrap();
    assert_eq!(published.t0_nanos, SyntheticThrow::mid(0));
    assert_eq!(
        published.measurements_used as usize,
        expected.measurements_used
    );
    for i in 0..3 {
        assert_relative_eq!(
            published.p0_in_world_m[i],
            expected.p0_in_world[i],
            epsilon = 1e-9
        );
        assert_relative_eq!(
            published.v0_in_world_mps[i],
            expected.v0_in_world[i],
            epsilon = 1e-9
        );
    }
}

#[test]
fn a_replacement_rebuilds_the_throw_in_progress_exactly_as_if_it_had_seen_every_frame() {
    let (synthetic, config, history, witness) = eighty_frames_and_their_witness();
    let mut sut = Tracker::new(Implementation::Ekf, &config).unwrap();
    let rebuilt = sut
        .adopt(&history, SyntheticThrow::mid(80))
        .unwrap()
        .expect("a throw in progress is taken over");
    assert_same_throw_as(&rebuilt, &witness);
    // It carries on with the same throw.
    let next = synthetic.feed(&mut sut, 80..81);
    assert_eq!(next[0].throw_start_nanos, SyntheticThrow::mid(0));
}

#[test]
fn frames_the_replacement_never_received_are_merged_from_the_history_when_they_reach_it() {
    let (synthetic, config, history, witness) = eighty_frames_and_their_witness();
    // The replacement reads the history while the running estimator has published up to frame
    // 59, but its own subscription to the detections begins at frame 70: frames 60–69 reach it
    // only through the history, later.
    let mut sut = Tracker::new(Implementation::Ekf, &config).unwrap();
    let taken_over = sut
        .adopt(&history[..60], SyntheticThrow::mid(60))
        .unwrap()
        .expect("a throw in progress is taken over");
    assert_eq!(taken_over.measurements_used, 60);
    synthetic.feed(&mut sut, 70..80);
    assert_eq!(sut.estimator().estimate().unwrap().measurements_used, 70);

    let merged = sut
        .adopt(&history, SyntheticThrow::mid(80))
        .unwrap()
        .expect("the missing frames are merged");
    assert_same_throw_as(&merged, &witness);
    // Nothing more to merge: the history now holds only frames the replacement has, and the
    // newest of its own.
    assert_eq!(sut.adopt(&history, SyntheticThrow::mid(80)).unwrap(), None);
    let next = synthetic.feed(&mut sut, 80..81);
    assert_eq!(next[0].throw_start_nanos, SyntheticThrow::mid(0));
}

#[test]
fn a_history_whose_throw_ended_long_ago_is_not_taken_over() {
    let synthetic = SyntheticThrow::new(6);
    let config = ProcessConfig::default();
    let mut running = Tracker::new(Implementation::Paper, &config).unwrap();
    let history = synthetic.feed(&mut running, 0..60);
    let mut sut = Tracker::new(Implementation::Linear, &config).unwrap();
    let long_after = SyntheticThrow::mid(60) + 1_000_000_000;
    assert_eq!(sut.adopt(&history, long_after).unwrap(), None);
    assert_eq!(sut.throw_start_nanos(), None);
}

#[test]
fn with_the_arms_joints_the_catch_is_a_reachable_point_of_the_path_in_front_of_the_arm() {
    let synthetic = SyntheticThrow::new(5);
    let config = ProcessConfig::default();
    let mut sut = Tracker::new(Implementation::Paper, &config).unwrap();
    let robot = SmartSixOnTrack::default();
    let mut last = None;
    let cycle_of = |k: u64| (SyntheticThrow::mid(k) - ORIGIN_NANOS) / 2_000_000;
    let mut next_cycle = 0;
    for k in 0..80 {
        let until = cycle_of(k) + 2;
        synthetic.states(&mut sut, next_cycle, until);
        next_cycle = until;
        let output = sut.detection(&synthetic.detection(k)).unwrap();
        last = output.estimate.or(last);
    }
    let estimate = last.expect("estimates after 45 frames");
    assert!(estimate.has_catch_point(), "{estimate:?}");
    let catch = Vector3::from(estimate.catch_point_in_world_m);
    let t = (estimate.catch_time_nanos - ORIGIN_NANOS) as f64 * 1e-9;
    // On the true path at the catch time (0.2 px of noise-free detections: a few mm).
    assert!(
        (catch - synthetic.throw.position(t).coords).norm() < 0.01,
        "{catch} at {t}"
    );
    assert!(catch.x >= config.selection.min_catch_x_m, "{catch}");
    // The camera reaches its place behind the ball, facing it, within the joint limits.
    let velocity = Vector3::from(estimate.ball_velocity_at_catch_mps);
    let approach = Unit::new_normalize(-velocity);
    let target = ClikTarget::CameraPositionAndAxis {
        position_in_world: Point3::from(
            catch - approach.into_inner() * config.selection.ball_from_camera_m,
        ),
        approach_in_world: approach,
    };
    // From the ready pose the target is far: more steps than CLIK's default.
    let options = ClikOptions {
        max_iterations: 1000,
        ..ClikOptions::default()
    };
    let solution = robot
        .clik(&target, &JointVector::from(READY_JOINTS), &options)
        .expect("a reachable catch");
    robot.check_positions(&solution.q).unwrap();
}

#[test]
fn a_final_estimate_ends_the_throw_and_the_ball_is_ignored_until_it_was_absent() {
    let synthetic = SyntheticThrow::new(7);
    let mut config = ProcessConfig::default();
    // Final as soon as there is an estimate: the catch is always "within the closing time".
    config.paper.catch.gripper_closing_secs = 10.0;
    let mut sut = Tracker::new(Implementation::Paper, &config).unwrap();
    let measured = synthetic.feed(&mut sut, 0..60);
    // Frames 0–44 are measured; the 45th gives the first, final estimate; the rest are ignored.
    assert_eq!(measured.len(), 45);
    assert_eq!(sut.throw_start_nanos(), Some(SyntheticThrow::mid(0)));
    // 31 frames (221 ms) without a ball, then a ball: a new throw.
    let next = synthetic.feed(&mut sut, 90..92);
    assert_eq!(next.len(), 2);
    assert_eq!(next[0].throw_start_nanos, SyntheticThrow::mid(90));
}

#[test]
fn the_estimates_depend_on_the_detections_and_robot_states_not_on_when_they_arrive() {
    let synthetic = SyntheticThrow::new(5);
    let config = ProcessConfig::default();
    // The arm turns on its base and its shoulder while the camera follows the ball, so the
    // selection's start (the arm's joints) changes from frame to frame.
    let moving_state = |c: u64| {
        let stamp = ORIGIN_NANOS + c * 2_000_000;
        let t = (stamp - ORIGIN_NANOS) as f64 * 1e-9;
        let mut s = state(c, stamp, &synthetic.pose(t));
        s.joint_positions[0] = 0.2 * t;
        s.joint_positions[1] = READY_JOINTS[1] + 0.1 * t;
        s.joint_velocities[0] = 0.2;
        s.joint_velocities[1] = 0.1;
        s
    };
    let cycle_of = |k: u64| (SyntheticThrow::mid(k) - ORIGIN_NANOS) / 2_000_000;
    let frames = 0..80;
    // Live: each frame's detection taken as the process takes it, as soon as the states of its
    // time are in: the first state stamped at or after its exposure's end, where the selection
    // takes the arm's joints.
    let mut live = Tracker::new(Implementation::Paper, &config).unwrap();
    let mut live_estimates = Vec::new();
    let mut next_cycle = 0;
    for k in frames.clone() {
        let detection = synthetic.detection(k);
        let end_nanos = detection.exposure_end_nanos;
        while !live.has_states_for(&detection) {
            let state = moving_state(next_cycle);
            assert!(
                state.stamp_nanos < end_nanos + 2_000_000,
                "frame {k}: states up to {} ns do not do, though its exposure ended at {end_nanos} ns",
                state.stamp_nanos
            );
            live.robot_state(&state).unwrap();
            next_cycle += 1;
        }
        assert!(
            moving_state(next_cycle - 1).stamp_nanos >= end_nanos,
            "frame {k} was taken before the state of its exposure's end"
        );
        live_estimates.extend(live.detection(&detection).unwrap().estimate);
    }
    // A replay whose states all come first (the whole throw's, and a while beyond it).
    let mut replay = Tracker::new(Implementation::Paper, &config).unwrap();
    for c in 0..cycle_of(frames.end) + 100 {
        replay.robot_state(&moving_state(c)).unwrap();
    }
    let replayed: Vec<_> = frames
        .filter_map(|k| replay.detection(&synthetic.detection(k)).unwrap().estimate)
        .collect();
    assert!(
        live_estimates.len() > 30,
        "{} estimates",
        live_estimates.len()
    );
    assert!(live_estimates.iter().all(|e| e.has_catch_point()));
    assert_eq!(replayed, live_estimates);
}
