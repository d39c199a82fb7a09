//! The whole cell on its virtual clock: a catch, a ball knocked off the arm, an unreachable
//! throw, the motion-capture log, and determinism.

mod common;

use common::Peer;
use nalgebra::{Point3, Unit, Vector3};
use shared_types::c4g::INIT_PACKET_LEN;
use shared_types::kinematics::{ClikOptions, ClikTarget, JointVector, SmartSixOnTrack};
use shared_types::messages::{BallPhase, CellEvent, CellTruth, GripperAction, ThrowOutcome};
use world::arm::{ArmConfig, JointTarget};
use world::collision::LINK_RADII_M;
use world::{Cell, CellConfig, Scenario, ThrowGenerator};

const START_NANOS: u64 = 1_000_000_000;
const RELEASE_NANOS: u64 = START_NANOS + 10_000_000;
const CYCLE_NANOS: u64 = 2_000_000;

/// Flying throws from a fixed thrower, without execution errors, at one target point.
fn aimed_scenario(target: [f64; 3], flight_time_s: f64) -> Scenario {
    let [x, y, z] = target;
    Scenario::from_toml_str(&format!(
        "seed = 11
         [mix]
         flying = 1.0
         bouncing = 0.0
         rolling = 0.0
         [thrower]
         x_m = {{ min = 6.5, max = 6.5 }}
         y_m = {{ min = 0.0, max = 0.0 }}
         speed_error = {{ mean = 0.0, sd = 0.0 }}
         aim_error_rad = {{ mean = 0.0, sd = 0.0 }}
         [flying]
         flight_time_s = {{ min = {flight_time_s}, max = {flight_time_s} }}
         target = {{ x_m = {{ min = {x}, max = {x} }}, y_m = {{ min = {y}, max = {y} }}, z_m = {{ min = {z}, max = {z} }} }}"
    ))
    .unwrap()
}

fn cell_with_arm_at(scenario: Scenario, q: JointVector) -> Cell {
    let config = CellConfig {
        arm: ArmConfig {
            initial_joints: q,
            ..ArmConfig::default()
        },
        start_nanos: START_NANOS,
        ..CellConfig::default()
    };
    Cell::new(scenario, config).unwrap()
}

fn default_joints() -> JointVector {
    ArmConfig::default().initial_joints
}

/// Distance from `p` to the segment `a–b`.
fn segment_distance(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let s = ((p - a).dot(&ab) / ab.norm_squared().max(1e-300)).clamp(0.0, 1.0);
    (p - (a + ab * s)).norm()
}

/// The arm's link segments at `q`, from the chain frames: pedestal, then frame k to k + 1.
fn link_segments(q: &JointVector) -> Vec<(Vector3<f64>, Vector3<f64>, f64)> {
    let frames = SmartSixOnTrack::default().chain_frames(q);
    let origin = |k: usize| frames[k].translation.vector;
    let base = origin(0);
    let mut out = vec![(Vector3::new(base.x, base.y, 0.0), base, LINK_RADII_M[0])];
    for k in 0..6 {
        out.push((origin(k), origin(k + 1), LINK_RADII_M[k + 1]));
    }
    out
}

fn outcomes(events: &[CellEvent]) -> Vec<ThrowOutcome> {
    events
        .iter()
        .map(|e| ThrowOutcome::try_from(e.outcome).unwrap())
        .collect()
}

fn run(cell: &mut Cell, until_nanos: u64) -> Vec<CellTruth> {
    let mut truths = Vec::new();
    cell.advance_to_with(until_nanos, |t| truths.push(*t))
        .unwrap();
    truths
}

#[test]
fn a_ball_thrown_into_the_open_gripper_is_caught_and_then_held() {
    let grasp_point = Vector3::new(1.35, 0.05, 1.2);
    let scenario = aimed_scenario(grasp_point.into(), 1.0);
    let throw = ThrowGenerator::new(scenario.clone())
        .unwrap()
        .throw(0)
        .unwrap();
    // Face the ball's path: the approach axis against its velocity at the grasp point, the
    // grasp centre 12 cm out on it.
    let arrival_s = throw
        .trajectory
        .first_crossing(0.0, |s| s.position_in_world.x - grasp_point.x)
        .unwrap();
    let incoming = throw
        .trajectory
        .sample(arrival_s)
        .unwrap()
        .velocity_in_world;
    let approach = Unit::new_normalize(-incoming);
    let camera_at = grasp_point - approach.into_inner() * 0.12;
    let robot = SmartSixOnTrack::default();
    let q = robot
        .clik(
            &ClikTarget::CameraPositionAndAxis {
                position_in_world: Point3::from(camera_at),
                approach_in_world: approach,
            },
            &default_joints(),
            &ClikOptions::default(),
        )
        .unwrap()
        .q;
    // The ball enters the capture volume (z = 16.125 cm in the gripper frame) at `entry_s`;
    // close 15 ms before, so the fingers are still wide open as it passes their tips.
    let along = |p: &Vector3<f64>| (p - camera_at).dot(&approach);
    let entry_s = throw
        .trajectory
        .first_crossing(0.0, |s| along(&s.position_in_world) - 0.16125)
        .unwrap();
    let mut sut = cell_with_arm_at(scenario, q);
    sut.begin_throw(0, RELEASE_NANOS).unwrap();
    let close_nanos = RELEASE_NANOS + ((entry_s - 0.015) * 1e9) as u64;
    sut.command_gripper(GripperAction::Close, close_nanos)
        .unwrap();
    let truths = run(&mut sut, RELEASE_NANOS + 2_000_000_000);
    let events: Vec<CellEvent> = sut.drain_events().collect();
    assert_eq!(
        outcomes(&events),
        [ThrowOutcome::Released, ThrowOutcome::Caught]
    );
    let caught = events[1];
    // 50 ms after the close command, at the end of the step in which the fingers finished.
    assert_eq!(
        caught.stamp_nanos,
        (close_nanos + 50_000_000).next_multiple_of(250_000)
    );
    assert!(caught.relative_speed_mps < 8.0);
    // Held: at rest between the fingers (the arm is still) and inside the hand-computed volume.
    let last = truths.last().unwrap();
    assert_eq!(last.ball_phase, BallPhase::Held as u32);
    let ball = Vector3::from(last.ball_position_in_world_m);
    let depth = along(&ball);
    assert!((0.11..=0.16125).contains(&depth), "{depth}");
    let lateral = (ball - camera_at - approach.into_inner() * depth).norm();
    assert!(lateral <= 0.025, "{lateral}");
    let held_from = truths
        .iter()
        .position(|t| t.ball_phase == BallPhase::Held as u32)
        .unwrap();
    for t in &truths[held_from..] {
        let moved = (Vector3::from(t.ball_position_in_world_m) - ball).norm();
        assert!(
            moved < 1e-12,
            "held ball moved {moved} m with the arm still"
        );
    }
    assert_eq!(last.gripper_closure, 1.0);
}

#[test]
fn a_ball_thrown_at_the_still_arm_bounces_off_its_links() {
    // The middle of the forearm (frames 3–4) at the default joints.
    let q = default_joints();
    let links = link_segments(&q);
    let forearm = links[4];
    let target = (forearm.0 + forearm.1) / 2.0;
    let scenario = aimed_scenario(target.into(), 1.0);
    let throw = ThrowGenerator::new(scenario.clone())
        .unwrap()
        .throw(0)
        .unwrap();
    let r = throw.physics.radius_m;
    // Without the arm the ball would fly through the forearm.
    let free_penetrates = throw.trajectory.knots().iter().any(|k| {
        segment_distance(&k.state.position_in_world, &forearm.0, &forearm.1) < r + forearm.2 - 0.02
    });
    assert!(free_penetrates);
    let mut sut = cell_with_arm_at(scenario, q);
    sut.begin_throw(0, RELEASE_NANOS).unwrap();
    let truths = run(&mut sut, RELEASE_NANOS + 3_100_000_000);
    let mut deflected_at = None;
    for truth in truths
        .iter()
        .filter(|t| t.ball_phase != BallPhase::Absent as u32)
    {
        let p = Vector3::from(truth.ball_position_in_world_m);
        // No step sinks into a link deeper than one step of motion (6 m/s × 0.25 ms).
        for (a, b, radius) in &links {
            assert!(
                segment_distance(&p, a, b) > r + radius - 2e-3,
                "into a link at step {}",
                truth.step
            );
        }
        let time_s = (truth.stamp_nanos - RELEASE_NANOS) as f64 * 1e-9;
        let free = throw.trajectory.sample(time_s).unwrap();
        if deflected_at.is_none() && (free.position_in_world - p).norm() > 1e-9 {
            deflected_at = Some(*truth);
        }
    }
    let at = deflected_at.expect("the ball left its free path");
    let p = Vector3::from(at.ball_position_in_world_m);
    let v = Vector3::from(at.ball_velocity_in_world_mps);
    let (a, b, radius) = links
        .iter()
        .min_by(|x, y| {
            segment_distance(&p, &x.0, &x.1).total_cmp(&segment_distance(&p, &y.0, &y.1))
        })
        .unwrap();
    assert!(
        segment_distance(&p, a, b) < r + radius + 2e-3,
        "deflected where it touched a link"
    );
    // Leaving the link: the velocity points away from its axis.
    let ab = b - a;
    let s = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
    let normal = (p - (a + ab * s)).normalize();
    assert!(v.dot(&normal) > 0.0);
    let events: Vec<CellEvent> = sut.drain_events().collect();
    assert_eq!(
        outcomes(&events),
        [ThrowOutcome::Released, ThrowOutcome::KnockedAway]
    );
    assert_eq!(sut.truth().ball_phase, BallPhase::Absent as u32);
}

#[test]
fn a_throw_that_never_enters_the_workspace_is_out_of_reach_not_a_miss() {
    let scenario = aimed_scenario([0.8, 2.6, 1.0], 1.0);
    let throw = ThrowGenerator::new(scenario.clone())
        .unwrap()
        .throw(0)
        .unwrap();
    assert!(!throw.passes_through_workspace());
    let mut sut = cell_with_arm_at(scenario, default_joints());
    sut.begin_throw(0, RELEASE_NANOS).unwrap();
    sut.command_gripper(GripperAction::Close, RELEASE_NANOS + 900_000_000)
        .unwrap();
    run(&mut sut, RELEASE_NANOS + 3_100_000_000);
    let events: Vec<CellEvent> = sut.drain_events().collect();
    assert_eq!(
        outcomes(&events),
        [ThrowOutcome::Released, ThrowOutcome::OutOfReach]
    );
}

#[test]
fn before_and_between_throws_the_ball_is_absent_and_mocap_rows_come_every_4_ms() {
    let mut sut = cell_with_arm_at(Scenario::default(), default_joints());
    assert_eq!(sut.truth().ball_phase, BallPhase::Absent as u32);
    sut.begin_throw(0, RELEASE_NANOS).unwrap();
    let before = run(&mut sut, RELEASE_NANOS - 250_000);
    assert!(
        before
            .iter()
            .all(|t| t.ball_phase == BallPhase::Absent as u32)
    );
    let truths = run(&mut sut, RELEASE_NANOS + 500_000_000);
    assert_eq!(truths[0].ball_phase, BallPhase::Flying as u32);
    let rows: Vec<_> = sut.drain_mocap().collect();
    assert_eq!(rows.len(), 126, "0 to 0.5 s at 250 Hz");
    for (k, row) in rows.iter().enumerate() {
        assert!((row.time_s - k as f64 * 0.004).abs() < 1e-12);
        let truth = truths
            .iter()
            .find(|t| t.stamp_nanos == RELEASE_NANOS + (row.time_s * 1e9).round() as u64)
            .unwrap();
        assert_eq!(
            <[f64; 3]>::from(row.position_in_world_m),
            truth.ball_position_in_world_m
        );
        assert_eq!(row.phase as u32, truth.ball_phase);
    }
    // The throw is over after the scenario's duration: absent again, an outcome reported.
    run(&mut sut, RELEASE_NANOS + 3_100_000_000);
    assert_eq!(sut.truth().ball_phase, BallPhase::Absent as u32);
    let events: Vec<CellEvent> = sut.drain_events().collect();
    assert_eq!(events.len(), 2);
    assert_ne!(events[1].outcome, ThrowOutcome::Caught as u32);
}

/// A run with the C4G exchanged every 2 ms with the test peer, which swings joint 1, and a
/// gripper closure: every truth, every event.
fn scripted_run() -> (Vec<CellTruth>, Vec<CellEvent>) {
    let mut sut = cell_with_arm_at(Scenario::default(), default_joints());
    let mut peer = Peer::default();
    let q0 = default_joints();
    sut.begin_throw(0, RELEASE_NANOS).unwrap();
    let mut truths = Vec::new();
    let mut events = Vec::new();
    let mut out = vec![0u8; INIT_PACKET_LEN];
    for cycle in 0..800u64 {
        let now = START_NANOS + cycle * CYCLE_NANOS;
        sut.advance_to_with(now, |t| truths.push(*t)).unwrap();
        let len = sut.c4g_packet(now, &mut out).unwrap();
        let t = cycle as f64 * 0.002;
        let mut target = JointTarget::hold(q0);
        target.positions[0] += 0.1 * (1.0 - t.cos());
        target.velocities[0] = 0.1 * t.sin();
        let reply = peer.answer(&out[..len], Some(&target));
        let _ = sut.c4g_reply(&reply, now + 100_000);
        if cycle == 450 {
            sut.command_gripper(GripperAction::Close, now + 1_000)
                .unwrap();
        }
        events.extend(sut.drain_events());
    }
    (truths, events)
}

#[test]
fn the_same_scenario_and_calls_give_the_same_truth_bit_for_bit() {
    let (a, events_a) = scripted_run();
    let (b, events_b) = scripted_run();
    assert_eq!(a.len(), b.len());
    let bits = |t: &CellTruth| -> Vec<u64> {
        t.ball_position_in_world_m
            .iter()
            .chain(&t.ball_velocity_in_world_mps)
            .chain(&t.ball_spin_in_world_radps)
            .chain(&t.joint_positions)
            .chain(&t.joint_velocities)
            .chain(&t.camera_position_in_world_m)
            .chain(&t.world_from_camera_rotation_xyzw)
            .chain([&t.gripper_closure])
            .map(|x| x.to_bits())
            .chain([t.step, t.stamp_nanos, u64::from(t.ball_phase)])
            .collect()
    };
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(bits(x), bits(y), "step {}", x.step);
    }
    assert_eq!(events_a, events_b);
    // The run did move the arm through the C4G and the ball through the air.
    assert!(a.last().unwrap().joint_positions[0] > 0.05);
    assert!(a.iter().any(|t| t.ball_phase == BallPhase::Flying as u32));
}
