//! Catch point selection (V-E) against the arm's forward kinematics and joint limits, and the
//! time scaling against the cubic it scales.

mod common;

use estimator::select::{
    CameraMotion, CatchSelector, SelectionConfig, joint_acceleration_ratio,
    planned_peak_acceleration, scale_time,
};
use nalgebra::{Point3, Vector3};
use proptest::prelude::*;
use shared_types::flight::BallState;
use shared_types::kinematics::{JointVector, SmartSixOnTrack};

/// The arm in its ready pose, the camera facing the thrower, at rest.
fn ready() -> (SmartSixOnTrack, JointVector, CameraMotion) {
    let robot = SmartSixOnTrack::default();
    let q_start = JointVector::from([0.0, 0.8, -0.5, 0.0, -0.3, 0.0, 0.0]);
    let camera = CameraMotion {
        position_in_world: Point3::from(robot.world_from_camera(&q_start).translation.vector),
        velocity_in_world: Vector3::zeros(),
    };
    (robot, q_start, camera)
}

#[test]
fn selected_catch_points_are_reachable_within_joint_limits_and_on_the_path() {
    let (robot, q_start, camera) = ready();
    let model = common::model();
    let at_rest = JointVector::zeros();
    let config = SelectionConfig::default();
    // The same selection with the joints' cubic left out (a share no move exceeds).
    let cartesian_only = SelectionConfig {
        joint_acceleration_share: 1e9,
        ..config
    };
    let joints_share = robot.acceleration_max() * config.joint_acceleration_share;
    // Throws from 6–7 m through the front of the workspace at chest height, as the cell's
    // thrower makes them (the estimator's synthetic throws aim lower, at the arm's feet).
    let (mut selected, mut in_time, mut moved_by_the_joints) = (0, 0, 0);
    for k in 0..12 {
        let p0 = Point3::new(6.0 + 0.1 * k as f64, -0.3 + 0.05 * k as f64, 1.8);
        let through = Point3::new(1.3, 0.2 - 0.04 * k as f64, 1.2 + 0.03 * k as f64);
        let v0 = common::aim(&model, p0, through, 0.9 + 0.02 * k as f64);
        let launch = BallState::launch(p0, v0);
        let now = 0.4;
        let mut sut = CatchSelector::new(robot.clone(), config);
        let Ok(chosen) = sut.select(&model, &launch, now, 2.0, &q_start, &at_rest, &camera) else {
            continue;
        };
        selected += 1;
        // What the arm is asked for: the camera's cubic to the catch, arriving at the reduced
        // velocity, against a_max, and the joints' cubic against their share of the limits.
        let arrival = chosen.ball_velocity_in_world
            * (config.max_velocity_mps / chosen.ball_velocity_in_world.norm()).min(1.0);
        let to_go = chosen.time_secs - now;
        let peak = planned_peak_acceleration(to_go, &camera, &chosen.camera_in_world, &arrival);
        let joints = joint_acceleration_ratio(to_go, &q_start, &at_rest, &chosen.q, &joints_share);
        let asked = (peak / config.max_acceleration_mps2).max(joints);
        assert!(
            (asked - chosen.acceleration_ratio).abs() < 1e-9,
            "{asked} {chosen:?}"
        );
        if chosen.acceleration_ratio <= 1.0 {
            in_time += 1;
        }
        let without = CatchSelector::new(robot.clone(), cartesian_only)
            .select(&model, &launch, now, 2.0, &q_start, &at_rest, &camera)
            .unwrap();
        let joints_without =
            joint_acceleration_ratio(to_go, &q_start, &at_rest, &without.q, &joints_share);
        if chosen.acceleration_ratio <= 1.0 && joints_without > 1.0 {
            moved_by_the_joints += 1;
        }
        robot.check_positions(&chosen.q).unwrap();
        let pose = robot.world_from_camera(&chosen.q);
        let reached = Point3::from(pose.translation.vector);
        assert!((reached - chosen.camera_in_world).norm() < 1e-4);
        let axis = pose.rotation * Vector3::z();
        assert!(axis.dot(&chosen.approach_in_world) > 1.0 - 1e-6);
        // The ball is on the true path at t×, in front of the camera along the axis.
        let truth = model.state_at(&launch, chosen.time_secs).unwrap();
        assert!((truth.position - chosen.ball_in_world).norm() < 1e-9);
        let in_front = pose.inverse_transform_point(&chosen.ball_in_world);
        assert!(
            (in_front.coords - Vector3::new(0.0, 0.0, config.ball_from_camera_m)).norm() < 1e-4
        );
        assert!(chosen.time_secs >= now + config.min_lead_secs);
        assert!(chosen.scaled_time_secs >= chosen.time_secs);
        // In front of the arm, facing the thrower.
        assert!(chosen.ball_in_world.x >= config.min_catch_x_m, "{chosen:?}");
    }
    // CLIK from the ready pose may fail on a path that only grazes the front of the workspace.
    assert!(
        selected >= 10,
        "{selected} of 12 throws through the front had a catch point"
    );
    // From rest 0.4 s after release the joints reach the first throws' catches only late
    // (the least demanding is taken); the rest are reached in time.
    assert!(in_time >= 8, "{in_time} of {selected} catches in time");
    // Where the camera's cubic alone would choose a catch the joints cannot reach in time,
    // the selection takes one they can.
    assert!(
        moved_by_the_joints >= 1,
        "the joints' cubic changed no choice"
    );
}

/// A catch after a bounce is chosen as the controller plans it: the camera faces the bounce
/// point (the chord of the rising arc) and is reached at rest by the bounce within `a_max`.
#[test]
fn a_catch_after_a_bounce_faces_the_bounce_point_and_is_reached_by_the_bounce() {
    let (robot, q_start, camera) = ready();
    let model = common::model();
    let config = SelectionConfig::default();
    let mut selected = 0;
    for k in 0..8 {
        // Thrown from 6.5 m to bounce 2.4–2.8 m in front of the arm.
        let p0 = Point3::new(6.5, -0.2 + 0.05 * k as f64, 1.5);
        let floor = Point3::new(2.4 + 0.05 * k as f64, 0.0, model.contact_height_m() + 1e-3);
        let v0 = common::aim(&model, p0, floor, 0.6);
        let launch = BallState::launch(p0, v0);
        let now = 0.1;
        let mut sut = CatchSelector::new(robot.clone(), config);
        let Ok(chosen) = sut.select(
            &model,
            &launch,
            now,
            2.0,
            &q_start,
            &JointVector::zeros(),
            &camera,
        ) else {
            continue;
        };
        let truth = model.state_at(&launch, chosen.time_secs).unwrap();
        if truth.bounces == 0 {
            continue;
        }
        selected += 1;
        // Where the ball met the floor on the true path.
        let impact_secs = truth.last_impact_secs.unwrap();
        let impact = model.state_at(&launch, impact_secs).unwrap().position;
        let towards_impact = (impact - chosen.ball_in_world).normalize();
        assert!(
            chosen.approach_in_world.dot(&towards_impact) > (0.5_f64).to_radians().cos(),
            "the gripper faces {:?}, the bounce lies along {towards_impact:?}",
            chosen.approach_in_world
        );
        let pose = robot.world_from_camera(&chosen.q);
        assert!((pose.rotation * Vector3::z()).dot(&chosen.approach_in_world) > 1.0 - 1e-6);
        let peak = planned_peak_acceleration(
            impact_secs - now,
            &camera,
            &chosen.camera_in_world,
            &Vector3::zeros(),
        );
        // The selection's bounce, drag-free back from the catch, is milliseconds off the
        // true one: a few per mille of the acceleration.
        assert!(
            peak <= config.max_acceleration_mps2 * 1.02,
            "{peak} m/s² to be at rest by the bounce"
        );
    }
    assert!(
        selected >= 6,
        "{selected} of 8 bouncing throws had a catch after the bounce"
    );
}

/// The cubic `p(s) = a + b·s + c·s² + d·s³` with the given end positions and velocities,
/// its acceleration sampled along `[0, t]`.
fn sampled_peak_acceleration(
    t: f64,
    p0: Vector3<f64>,
    v0: Vector3<f64>,
    p1: Vector3<f64>,
    v1: Vector3<f64>,
) -> f64 {
    // Solve the 2×2 system for c, d: p1 = p0 + v0·t + c·t² + d·t³, v1 = v0 + 2c·t + 3d·t².
    let r1 = p1 - p0 - v0 * t;
    let r2 = v1 - v0;
    let d = (r2 * t - r1 * 2.0) / (t * t * t);
    let c = (r1 - d * (t * t * t)) / (t * t);
    (0..=1000)
        .map(|i| {
            let s = t * i as f64 / 1000.0;
            (c * 2.0 + d * (6.0 * s)).norm()
        })
        .fold(0.0, f64::max)
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 64,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn peak_planned_acceleration_is_the_cubics_largest(
        t in 0.1..1.5f64,
        p0 in prop::array::uniform3(-1.0..1.0f64),
        v0 in prop::array::uniform3(-2.0..2.0f64),
        p1 in prop::array::uniform3(-1.0..1.0f64),
        v1 in prop::array::uniform3(-3.0..3.0f64),
    ) {
        let camera = CameraMotion {
            position_in_world: Point3::from(Vector3::from(p0)),
            velocity_in_world: Vector3::from(v0),
        };
        let peak = planned_peak_acceleration(t, &camera, &Point3::from(Vector3::from(p1)), &Vector3::from(v1));
        let sampled = sampled_peak_acceleration(t, p0.into(), v0.into(), p1.into(), v1.into());
        prop_assert!((peak - sampled).abs() <= 1e-9 * peak.max(1.0));
    }

    #[test]
    fn the_joint_ratio_is_the_joint_cubics_largest_acceleration_over_its_limit(
        t in 0.1..1.5f64,
        q in prop::array::uniform7(-2.0..2.0f64),
        q_dot in prop::array::uniform7(-3.0..3.0f64),
        target in prop::array::uniform7(-2.0..2.0f64),
    ) {
        let max = SmartSixOnTrack::default().acceleration_max();
        let ratio = joint_acceleration_ratio(t, &q.into(), &q_dot.into(), &target.into(), &max);
        let axis = |v: f64| Vector3::new(v, 0.0, 0.0);
        let sampled = (0..7)
            .map(|i| {
                sampled_peak_acceleration(t, axis(q[i]), axis(q_dot[i]), axis(target[i]), Vector3::zeros())
                    / max[i]
            })
            .fold(0.0, f64::max);
        prop_assert!((ratio - sampled).abs() <= 1e-9 * ratio.max(1.0));
    }

    #[test]
    fn time_scaling_brings_a_rest_to_rest_move_to_exactly_a_max(
        t in 0.05..1.0f64,
        distance in prop::array::uniform3(-1.5..1.5f64),
    ) {
        let config = SelectionConfig::default();
        let camera = CameraMotion { position_in_world: Point3::origin(), velocity_in_world: Vector3::zeros() };
        let target = Point3::from(Vector3::from(distance));
        let (scaled, arrival) = scale_time(t, &camera, &target, &Vector3::zeros(), &config);
        prop_assert_eq!(arrival, Vector3::zeros());
        // A rest-to-rest cubic peaks at 6·‖Δ‖/t², so scaling t by √(a/a_max) meets a_max.
        let before = 6.0 * target.coords.norm() / (t * t);
        let after = 6.0 * target.coords.norm() / (scaled * scaled);
        if before > config.max_acceleration_mps2 {
            prop_assert!((after - config.max_acceleration_mps2).abs() < 1e-9 * config.max_acceleration_mps2);
        } else {
            prop_assert_eq!(scaled, t);
        }
    }

    #[test]
    fn a_ball_faster_than_v_max_is_met_at_v_max_along_its_direction_and_later(
        speed in 2.5..10.0f64,
        direction in prop::array::uniform3(-1.0..1.0f64),
    ) {
        let direction = Vector3::from(direction);
        prop_assume!(direction.norm() > 0.1);
        let velocity = direction.normalize() * speed;
        let config = SelectionConfig::default();
        let camera = CameraMotion { position_in_world: Point3::origin(), velocity_in_world: Vector3::zeros() };
        let (scaled, arrival) = scale_time(0.5, &camera, &Point3::new(0.3, 0.0, 0.0), &velocity, &config);
        prop_assert!((arrival.norm() - config.max_velocity_mps).abs() < 1e-12);
        prop_assert!(arrival.normalize().dot(&velocity.normalize()) > 1.0 - 1e-12);
        prop_assert!(scaled >= 0.5 * speed / config.max_velocity_mps - 1e-12);
    }
}
