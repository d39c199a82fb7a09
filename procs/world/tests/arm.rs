//! The servo model of the arm against the closed form of a second-order system, and its limits.

use shared_types::kinematics::{JointVector, SmartSixOnTrack};
use world::arm::{ArmConfig, ArmModel, JointTarget, ServoResponse};

const CYCLE_S: f64 = 0.002;
const STEP_S: f64 = 0.25e-3;

/// Step response of `ẍ = ω²(p − x) − 2ζω ẋ` from rest at 0, ζ < 1:
/// `x(τ) = p·(1 − e^{−ζωτ}(cos ω_d τ + ζ/√(1−ζ²)·sin ω_d τ))`, `ω_d = ω√(1−ζ²)`.
fn underdamped_step(p: f64, omega: f64, zeta: f64, tau: f64) -> f64 {
    if tau <= 0.0 {
        return 0.0;
    }
    let root = (1.0 - zeta * zeta).sqrt();
    let wd = omega * root;
    p * (1.0 - (-zeta * omega * tau).exp() * ((wd * tau).cos() + zeta / root * (wd * tau).sin()))
}

fn arm(delay_cycles: usize, start: JointVector) -> ArmModel {
    ArmModel::new(ArmConfig {
        joint_servo: ServoResponse {
            natural_frequency_rad_s: 40.0,
            damping_ratio: 0.6,
        },
        track_servo: ServoResponse {
            natural_frequency_rad_s: 8.0,
            damping_ratio: 0.7,
        },
        delay_cycles,
        initial_joints: start,
        ..ArmConfig::default()
    })
    .unwrap()
}

/// Runs the arm for `cycles` C4G cycles, commanding `target` at every boundary; returns the
/// position of `axis` after every physics step, with its time from the first command.
fn run(sut: &mut ArmModel, target: JointTarget, cycles: usize, axis: usize) -> Vec<(f64, f64)> {
    let steps_per_cycle = (CYCLE_S / STEP_S).round() as usize;
    let mut out = Vec::new();
    for cycle in 0..cycles {
        sut.command(target);
        for step in 0..steps_per_cycle {
            sut.advance(STEP_S).unwrap();
            let t = (cycle * steps_per_cycle + step + 1) as f64 * STEP_S;
            out.push((t, sut.positions()[axis]));
        }
    }
    out
}

#[test]
fn joint_step_response_matches_the_closed_form_after_the_transport_delay() {
    let start = JointVector::from([0.0, 0.8, -0.5, 0.0, -0.3, 0.0, 0.0]);
    for delay in [1, 2] {
        let mut sut = arm(delay, start);
        // Small enough that neither the velocity nor the acceleration limit binds.
        let step_rad = 0.002;
        let mut target = JointTarget::hold(start);
        target.positions[0] += step_rad;
        let dead_time = (delay - 1) as f64 * CYCLE_S;
        for (t, q) in run(&mut sut, target, 150, 0) {
            let expected = underdamped_step(step_rad, 40.0, 0.6, t - dead_time);
            assert!(
                (q - expected).abs() < 1e-9,
                "delay {delay}: t = {t}: q = {q}, closed form {expected}"
            );
        }
    }
}

#[test]
fn track_step_response_is_its_own_slower_second_order_system() {
    let start = JointVector::from([0.0, 0.8, -0.5, 0.0, -0.3, 0.0, 0.0]);
    let mut sut = arm(1, start);
    let mut target = JointTarget::hold(start);
    target.positions[6] = 0.01;
    for (t, q) in run(&mut sut, target, 400, 6) {
        let expected = underdamped_step(0.01, 8.0, 0.7, t);
        assert!((q - expected).abs() < 1e-9, "t = {t}: {q} vs {expected}");
    }
}

#[test]
fn a_large_step_is_bounded_by_the_velocity_and_acceleration_limits() {
    let robot = SmartSixOnTrack::default();
    let start = JointVector::from([0.0, 0.8, -0.5, 0.0, -0.3, 0.0, 0.0]);
    let mut sut = arm(1, start);
    let mut target = JointTarget::hold(start);
    target.positions[0] += 1.5;
    let v_max = robot.velocity_max()[0];
    let a_max = robot.acceleration_max()[0];
    let mut peak_speed: f64 = 0.0;
    let mut previous_speed = 0.0;
    for _ in 0..400 {
        sut.command(target);
        for _ in 0..8 {
            sut.advance(STEP_S).unwrap();
            let v = sut.velocities()[0];
            assert!(v.abs() <= v_max + 1e-12, "speed {v} over {v_max}");
            assert!(
                ((v - previous_speed) / STEP_S).abs() <= a_max * (1.0 + 1e-9),
                "acceleration over {a_max}"
            );
            previous_speed = v;
            peak_speed = peak_speed.max(v.abs());
        }
    }
    // The step is large enough for the joint to reach its top speed.
    assert!(
        (peak_speed - v_max).abs() < 1e-9,
        "peak {peak_speed}, limit {v_max}"
    );
}

#[test]
fn an_axis_stops_at_the_end_of_its_range() {
    let robot = SmartSixOnTrack::default();
    let start = JointVector::from([0.0, 0.8, -0.5, 0.0, -0.3, 0.0, 1.45]);
    let mut sut = arm(1, start);
    let mut target = JointTarget::hold(start);
    target.positions[6] = 1.6; // beyond the 1.5 m end of the track
    run(&mut sut, target, 1000, 6);
    assert_eq!(sut.positions()[6], robot.track.max_m);
    assert_eq!(sut.velocities()[6], 0.0);
}

#[test]
fn braking_brings_every_axis_to_rest_at_the_largest_deceleration() {
    let robot = SmartSixOnTrack::default();
    let start = JointVector::from([0.0, 0.8, -0.5, 0.0, -0.3, 0.0, 0.0]);
    let mut sut = arm(1, start);
    let mut target = JointTarget::hold(start);
    target.positions[0] += 1.0;
    run(&mut sut, target, 100, 0);
    let v0 = sut.velocities()[0];
    assert!(v0 > 1.0, "moving at {v0}");
    sut.brake();
    // Still commanded: a braking drive ignores targets.
    sut.command(target);
    let a_max = robot.acceleration_max()[0];
    let stop_s = v0 / a_max;
    let q0 = sut.positions()[0];
    let mut t = 0.0;
    while t < stop_s + 0.1 {
        sut.advance(STEP_S).unwrap();
        t += STEP_S;
    }
    assert!(sut.is_at_rest());
    // Uniform deceleration covers v₀²/(2a).
    let travelled = sut.positions()[0] - q0;
    assert!(
        (travelled - v0 * v0 / (2.0 * a_max)).abs() < v0 * STEP_S,
        "travelled {travelled}"
    );
}

#[test]
fn bad_configurations_and_steps_are_refused() {
    let bad_delay = ArmConfig {
        delay_cycles: 0,
        ..ArmConfig::default()
    };
    assert!(ArmModel::new(bad_delay).is_err());
    let mut outside = ArmConfig::default();
    outside.initial_joints[2] = 0.5; // joint 3 ranges over −170°…0°
    let error = ArmModel::new(outside).unwrap_err();
    assert!(error.to_string().contains("axis 3"), "{error}");
    let mut sut = ArmModel::new(ArmConfig::default()).unwrap();
    assert!(sut.advance(f64::NAN).is_err());
    assert!(sut.advance(-1.0).is_err());
}

#[test]
fn the_arm_is_settled_in_its_ready_pose_only_back_there_and_slow() {
    let ready = JointVector::from([0.1, 0.8, -0.5, 0.0, -0.3, 0.0, 0.2]);
    let mut sut = arm(1, ready);
    assert!(sut.is_settled_in_ready_pose(), "starts there, at rest");
    // Away on axis 2, then commanded back: settled only once the servo has brought it home.
    let mut away = ready;
    away[1] += 0.3;
    run(&mut sut, JointTarget::hold(away), 500, 1);
    assert!(!sut.is_settled_in_ready_pose(), "0.3 rad away");
    let back = run(&mut sut, JointTarget::hold(ready), 3, 1);
    assert!(
        !sut.is_settled_in_ready_pose(),
        "moving back: {:?}",
        back.last()
    );
    run(&mut sut, JointTarget::hold(ready), 1000, 1);
    assert!(sut.is_settled_in_ready_pose(), "back at rest");
}
