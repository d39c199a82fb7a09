//! The camera pose at an exposure, from the robot state stream: exact for a camera moving at
//! constant linear and angular velocity (the closed form that linear interpolation and slerp
//! reproduce), extrapolated only up to its bound, and refusing unusable states.

use approx::assert_relative_eq;
use estimator::pose::{PoseHistory, PoseLookupError, PoseSample, PoseSampleError};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use shared_types::messages::RobotState;

const PERIOD_NANOS: u64 = 2_000_000;
const ORIGIN_NANOS: u64 = 5_000_000_000;

/// The camera at `t` seconds: moving at 0.5 m/s along a slanted line and turning at 2 rad/s about
/// a fixed axis of its own frame.
fn camera_at(t: f64) -> Isometry3<f64> {
    let start = UnitQuaternion::from_euler_angles(0.3, -1.2, 0.7);
    let axis = Vector3::new(0.2, 1.0, -0.4).normalize();
    let turn = UnitQuaternion::from_scaled_axis(axis * (2.0 * t));
    Isometry3::from_parts(
        Translation3::new(0.2 + 0.1 * t, -0.25 + 0.5 * t, 1.1 - 0.05 * t),
        start * turn,
    )
}

fn secs(nanos: u64) -> f64 {
    (nanos - ORIGIN_NANOS) as f64 * 1e-9
}

/// A ring of `capacity` filled with `count` states, one every 2 ms from the origin.
fn history(capacity: usize, count: u64, extrapolation_nanos: u64) -> PoseHistory {
    let mut ring = PoseHistory::new(capacity, extrapolation_nanos);
    for k in 0..count {
        let stamp_nanos = ORIGIN_NANOS + k * PERIOD_NANOS;
        ring.push(PoseSample {
            stamp_nanos,
            world_from_camera: camera_at(secs(stamp_nanos)),
        })
        .unwrap();
    }
    ring
}

fn assert_pose_eq(actual: &Isometry3<f64>, expected: &Isometry3<f64>) {
    assert_relative_eq!(
        actual.translation.vector,
        expected.translation.vector,
        epsilon = 1e-9
    );
    assert!(
        actual.rotation.angle_to(&expected.rotation) < 1e-9,
        "rotation off by {} rad",
        actual.rotation.angle_to(&expected.rotation)
    );
}

proptest! {
    #[test]
    fn poses_between_states_are_exact_for_constant_linear_and_angular_velocity(
        offset_nanos in 0u64..(PERIOD_NANOS * 99),
    ) {
        // 300 states through a ring of 100: the ring has wrapped twice.
        let ring = history(100, 300, 0);
        let at_nanos = ORIGIN_NANOS + 200 * PERIOD_NANOS + offset_nanos;
        let pose = ring.pose_at(at_nanos).unwrap();
        assert_pose_eq(&pose, &camera_at(secs(at_nanos)));
    }
}

#[test]
fn a_pose_past_the_newest_state_is_extrapolated_within_the_bound_and_refused_beyond() {
    let ring = history(64, 50, 3_000_000);
    let newest_nanos = ORIGIN_NANOS + 49 * PERIOD_NANOS;
    let within = newest_nanos + 2_500_000;
    assert_pose_eq(&ring.pose_at(within).unwrap(), &camera_at(secs(within)));
    let beyond = newest_nanos + 3_000_001;
    assert!(matches!(
        ring.pose_at(beyond),
        Err(PoseLookupError::OutOfRange {
            limit_nanos: 3_000_000,
            ..
        })
    ));
}

#[test]
fn a_pose_older_than_the_ring_holds_is_refused() {
    // 100 states through a ring of 40: the oldest held is state 60.
    let ring = history(40, 100, 1_000_000);
    let oldest_nanos = ORIGIN_NANOS + 60 * PERIOD_NANOS;
    assert!(ring.pose_at(oldest_nanos).is_ok());
    assert!(matches!(
        ring.pose_at(oldest_nanos - 1_000_001),
        Err(PoseLookupError::OutOfRange { .. })
    ));
}

#[test]
fn an_empty_history_has_no_pose() {
    let ring = PoseHistory::new(8, 1_000_000);
    assert_eq!(ring.pose_at(ORIGIN_NANOS), Err(PoseLookupError::Empty));
}

#[test]
fn robot_states_out_of_order_or_with_a_bad_quaternion_are_refused() {
    let mut ring = PoseHistory::new(8, 1_000_000);
    let state = |cycle, stamp_nanos, rotation| RobotState {
        cycle,
        stamp_nanos,
        camera_position_in_world_m: [0.2, 0.0, 1.1],
        world_from_camera_rotation_xyzw: rotation,
        ..RobotState::default()
    };
    ring.push_state(&state(1, 10, [0.0, 0.0, 0.0, 1.0]))
        .unwrap();
    assert!(matches!(
        ring.push_state(&state(2, 10, [0.0, 0.0, 0.0, 1.0])),
        Err(PoseSampleError::OutOfOrder {
            newest_nanos: 10,
            ..
        })
    ));
    assert!(matches!(
        ring.push_state(&state(3, 20, [0.0, 0.0, 0.0, 1.5])),
        Err(PoseSampleError::NotUnit { .. })
    ));
    assert!(matches!(
        ring.push_state(&state(4, 30, [f64::NAN, 0.0, 0.0, 1.0])),
        Err(PoseSampleError::NotFinite { cycle: 4 })
    ));
    assert_eq!(ring.len(), 1);
}
