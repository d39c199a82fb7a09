//! The catch judgement against hand-computed geometry, and the fingers' timing.
//!
//! Default gripper, the paper's ball (r = 4.25 cm): the capture volume is |x| ≤ 7 − 4.25 =
//! 2.75 cm, |y| ≤ 2.5 cm, 6.75 + 4.25 = 11 cm ≤ z ≤ 6.75 + 11.5 − 2.125 = 16.125 cm, the grasp
//! centre at z = 12 cm.

use approx::assert_relative_eq;
use nalgebra::Vector3;
use shared_types::messages::{GripperAction, ThrowOutcome};
use world::gripper::{BallAtClosure, Gripper, GripperConfig, judge_closure};

const R: f64 = 0.0425;

fn judge(
    p: [f64; 3],
    v: [f64; 3],
    was_inside_before: bool,
    knocked: bool,
) -> world::gripper::Judgement {
    judge_closure(
        &GripperConfig::default(),
        R,
        &BallAtClosure {
            ball_in_gripper: Vector3::from(p),
            relative_velocity_in_gripper: Vector3::from(v),
            was_inside_before,
            knocked,
        },
    )
}

#[test]
fn the_capture_volume_is_sized_from_the_opening_and_the_ball() {
    let volume = GripperConfig::default().capture_volume(R);
    assert_relative_eq!(volume.half_x_m, 0.0275, epsilon = 1e-12);
    assert_relative_eq!(volume.half_y_m, 0.025, epsilon = 1e-12);
    assert_relative_eq!(volume.z_min_m, 0.11, epsilon = 1e-12);
    assert_relative_eq!(volume.z_max_m, 0.16125, epsilon = 1e-12);
}

#[test]
fn a_slow_ball_inside_the_volume_is_caught_and_reported_from_the_grasp_centre() {
    let sut = judge([0.01, -0.02, 0.13], [0.0, 0.0, -3.0], false, false);
    assert_eq!(sut.outcome, ThrowOutcome::Caught);
    assert_relative_eq!(
        sut.ball_from_grasp_centre,
        Vector3::new(0.01, -0.02, 0.01),
        epsilon = 1e-12
    );
    assert_relative_eq!(sut.relative_speed_mps, 3.0, epsilon = 1e-12);
}

#[test]
fn a_ball_just_beside_the_fingers_is_outside_the_volume() {
    // 3 cm across the fingers is 2.5 mm beyond the 2.75 cm half-width; moving straight at the
    // palm it never enters the volume.
    let sut = judge([0.03, 0.0, 0.13], [0.0, 0.0, -5.0], false, false);
    assert_eq!(sut.outcome, ThrowOutcome::OutsideVolume);
    // The same ball 1 mm inside the half-width is caught.
    let inside = judge([0.0265, 0.0, 0.13], [0.0, 0.0, -5.0], false, false);
    assert_eq!(inside.outcome, ThrowOutcome::Caught);
}

#[test]
fn a_ball_inside_but_faster_than_the_limit_is_too_fast() {
    let limit = GripperConfig::default().max_relative_speed_mps;
    let sut = judge([0.0, 0.0, 0.12], [0.0, 0.0, -(limit + 0.5)], false, false);
    assert_eq!(sut.outcome, ThrowOutcome::TooFast);
    let at_limit = judge([0.0, 0.0, 0.12], [0.0, 0.0, -limit], false, false);
    assert_eq!(at_limit.outcome, ThrowOutcome::Caught);
}

#[test]
fn closing_before_the_ball_arrives_is_early() {
    // 38 cm ahead on the approach axis, coming straight in.
    let sut = judge([0.0, 0.0, 0.5], [0.0, 0.0, -6.0], false, false);
    assert_eq!(sut.outcome, ThrowOutcome::ClosedEarly);
    // Coming in on a line 10 cm to the side: that ball would never have been caught.
    let beside = judge([0.1, 0.0, 0.5], [0.0, 0.0, -6.0], false, false);
    assert_eq!(beside.outcome, ThrowOutcome::OutsideVolume);
}

#[test]
fn closing_after_the_ball_went_through_is_late() {
    let sut = judge([0.0, 0.1, 0.13], [0.0, 2.0, 0.0], true, false);
    assert_eq!(sut.outcome, ThrowOutcome::ClosedLate);
}

#[test]
fn a_ball_knocked_off_the_robot_is_knocked_away_unless_it_lands_inside() {
    assert_eq!(
        judge([0.2, 0.0, 0.3], [1.0, 0.0, 1.0], true, true).outcome,
        ThrowOutcome::KnockedAway
    );
    assert_eq!(
        judge([0.0, 0.0, 0.12], [0.0, 0.0, 0.5], true, true).outcome,
        ThrowOutcome::Caught
    );
}

#[test]
fn the_fingers_finish_closing_after_the_closing_time() {
    let mut sut = Gripper::new(GripperConfig::default()).unwrap();
    sut.command(GripperAction::Close);
    let mut finished = None;
    let step = 0.25e-3;
    for k in 0..400 {
        if let Some(into_step) = sut.advance(step).unwrap() {
            finished = Some(k as f64 * step + into_step);
            break;
        }
    }
    assert_relative_eq!(finished.unwrap(), 0.05, epsilon = 1e-9);
    assert_eq!(sut.closure(), 1.0);
    sut.command(GripperAction::Open);
    sut.advance(0.025).unwrap();
    assert_relative_eq!(sut.closure(), 0.5, epsilon = 1e-12);
}

#[test]
fn the_open_fingers_leave_room_for_the_ball_and_closed_ones_meet() {
    let config = GripperConfig::default();
    let open = config.finger_capsules(0.0);
    // Rod axes at ±(7 + 1) cm: the pad faces 14 cm apart.
    assert_relative_eq!(open[0].a.x - open[0].radius, 0.07, epsilon = 1e-12);
    assert_relative_eq!(open[2].a.x + open[2].radius, -0.07, epsilon = 1e-12);
    let closed = config.finger_capsules(1.0);
    assert_relative_eq!(closed[0].a.x - closed[0].radius, 0.0, epsilon = 1e-12);
}

#[test]
fn an_invalid_configuration_is_refused_with_its_field() {
    let error = Gripper::new(GripperConfig {
        closing_secs: 0.0,
        ..GripperConfig::default()
    })
    .unwrap_err();
    assert!(error.to_string().contains("closing_secs"), "{error}");
}
