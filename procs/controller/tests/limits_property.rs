//! Whatever the estimates, detections and measured states, no command leaves the limits.

use controller::{Controller, ControllerConfig, MeasuredJoints};
use proptest::prelude::*;
use shared_types::camera::CameraIntrinsics;
use shared_types::kinematics::{AXES, JointVector, SmartSixOnTrack};
use shared_types::messages::{
    BallEstimate, Circle, Detection, ESTIMATE_FINAL, ESTIMATE_HAS_CATCH_POINT,
};

/// `p₀`, `v₀`, catch point, catch velocity, catch time from now (ns), motion class code, flags
/// choice.
type RandomEstimate = ([f64; 3], [f64; 3], [f64; 3], [f64; 3], i64, u32, u32);

#[derive(Debug, Clone)]
struct Cycle {
    estimate: Option<RandomEstimate>,
    detection: Option<(f64, f64)>,
    measured_noise: [f64; AXES],
    overrun: bool,
}

fn vec3(range: f64) -> impl Strategy<Value = [f64; 3]> {
    [-range..range, -range..range, -range..range]
}

fn cycle() -> impl Strategy<Value = Cycle> {
    (
        proptest::option::weighted(
            0.3,
            (
                vec3(8.0),
                vec3(12.0),
                vec3(3.0),
                vec3(12.0),
                -200_000_000i64..900_000_000,
                0u32..4,
                0u32..4,
            ),
        ),
        proptest::option::weighted(0.7, (-100.0..612.0, -100.0..468.0)),
        [
            -0.5..0.5f64,
            -0.5..0.5,
            -0.5..0.5,
            -0.5..0.5,
            -0.5..0.5,
            -0.5..0.5,
            -0.5..0.5,
        ],
        proptest::bool::weighted(0.05),
    )
        .prop_map(|(estimate, detection, measured_noise, overrun)| Cycle {
            estimate,
            detection,
            measured_noise,
            overrun,
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn random_inputs_never_produce_a_command_beyond_the_limits(
        start in [-0.9..0.9f64, -0.9..0.9, -0.9..0.9, -0.9..0.9, -0.9..0.9, -0.9..0.9, -0.9..0.9],
        cycles in proptest::collection::vec(cycle(), 150),
    ) {
        let robot = SmartSixOnTrack::default();
        let (min, max) = (robot.position_min(), robot.position_max());
        let q0 = JointVector::from_fn(|i, _| {
            let middle = 0.5 * (min[i] + max[i]);
            middle + start[i] * 0.5 * (max[i] - min[i])
        });
        let mut sut = Controller::new(
            ControllerConfig::default(),
            robot.clone(),
            CameraIntrinsics::default(),
        )
        .unwrap();
        let amax = robot.acceleration_max();
        let mut previous_velocity = JointVector::zeros();
        let mut now = 5_000_000_000u64;
        for (k, cycle) in cycles.iter().enumerate() {
            let estimate = cycle.estimate.map(|(p0, v0, catch, velocity, dt, class, flags)| {
                BallEstimate {
                    sequence: k as u64,
                    t0_nanos: now.saturating_sub(300_000_000),
                    p0_in_world_m: p0,
                    v0_in_world_mps: v0,
                    catch_point_in_world_m: catch,
                    catch_time_nanos: now.saturating_add_signed(dt),
                    ball_velocity_at_catch_mps: velocity,
                    motion_class: class,
                    flags: [0, ESTIMATE_HAS_CATCH_POINT, ESTIMATE_FINAL,
                        ESTIMATE_HAS_CATCH_POINT | ESTIMATE_FINAL][flags as usize],
                    ..BallEstimate::default()
                }
            });
            let detection = cycle.detection.map(|(x, y)| {
                let mut circles = [Circle::default(); 4];
                circles[0] = Circle { centre_x_px: x, centre_y_px: y, radius_px: 12.0, affinity: 1.0 };
                Detection {
                    frame_sequence: k as u64,
                    exposure_start_nanos: now,
                    exposure_end_nanos: now,
                    circles,
                    circle_count: 1,
                    ..Detection::default()
                }
            });
            let measured = MeasuredJoints {
                positions: q0 + JointVector::from(cycle.measured_noise),
                velocities: JointVector::from(cycle.measured_noise),
            };
            let command = if cycle.overrun && k > 0 {
                sut.extrapolate().unwrap()
            } else {
                sut.step(now, &measured, estimate.as_ref(), detection.as_ref())
            };
            let joints = command.joints;
            prop_assert!(robot.check_positions(&joints.positions).is_ok(), "{:?}", robot.check_positions(&joints.positions));
            prop_assert!(robot.check_velocities(&joints.velocities).is_ok(), "{:?}", robot.check_velocities(&joints.velocities));
            let acceleration = (joints.velocities - previous_velocity) / 0.002;
            for i in 0..AXES {
                prop_assert!(acceleration[i].abs() <= amax[i] * (1.0 + 1e-9),
                    "axis {} acceleration {} > {}", i + 1, acceleration[i], amax[i]);
            }
            previous_velocity = joints.velocities;
            now += 2_000_000;
        }
    }
}
