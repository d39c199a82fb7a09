//! The cell's kinematics against independent truths: finite differences of the forward
//! kinematics, the analytic OPW solver of `rs-opw-kinematics`, closed forms, and round trips.

use approx::assert_relative_eq;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3, Vector6};
use proptest::prelude::*;
use rs_opw_kinematics::glam::{DQuat, DVec3};
use rs_opw_kinematics::kinematic_traits::Kinematics;
use rs_opw_kinematics::kinematics_impl::OPWKinematics;
use rs_opw_kinematics::parameters::opw_kinematics::Parameters;
use rs_opw_kinematics::pose::Pose;
use shared_types::kinematics::{
    ClikError, ClikOptions, ClikTarget, JointVector, LimitedQuantity, ModelConfigError,
    SmartSixOnTrack, TwistResolution, TwistResolutionError,
};
use std::f64::consts::{FRAC_PI_2, PI};

/// A joint vector inside the default limits, shrunk by `margin` (a fraction of each range) at
/// both ends; J6's ±2700° is narrowed to ±π, which covers every distinct pose.
fn joint_vector_within_limits(margin: f64) -> impl Strategy<Value = JointVector> {
    let robot = SmartSixOnTrack::default();
    let (min, max) = (robot.position_min(), robot.position_max());
    let ranges: Vec<_> = (0..7)
        .map(|i| {
            let (lo, hi) = if i == 5 { (-PI, PI) } else { (min[i], max[i]) };
            let pad = margin * (hi - lo);
            (lo + pad)..(hi - pad)
        })
        .collect();
    ranges.prop_map(JointVector::from_iterator)
}

/// Rotation vector ω·2h of `R₊ R₋ᵀ`, the central difference of the orientation.
fn rotation_difference(plus: &Isometry3<f64>, minus: &Isometry3<f64>) -> Vector3<f64> {
    (plus.rotation * minus.rotation.inverse()).scaled_axis()
}

fn opw_smart_six() -> OPWKinematics {
    // The OPW geometry of the Smart-Six. Mapping from our DH joints to OPW's: at OPW zero the
    // forearm points up, at DH zero it points forward, so OPW's q₃ = DH q₃ + π/2 (the library
    // computes `q·sign − offset`, hence offset −π/2); every axis turns the same way (sign +1).
    // OPW's flange frame differs from DH frame 6 by a half-turn about the approach axis.
    OPWKinematics::new(Parameters {
        a1: 0.150,
        a2: -0.130,
        b: 0.0,
        c1: 0.450,
        c2: 0.590,
        c3: 0.64707,
        c4: 0.095,
        offsets: [0.0, 0.0, -FRAC_PI_2, 0.0, 0.0, 0.0],
        sign_corrections: [1; 6],
        dof: 6,
    })
}

/// DH flange frame = OPW flange frame · Rz(π).
fn dh_flange_from_opw_flange() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), PI)
}

fn isometry_from_opw(pose: &Pose) -> Isometry3<f64> {
    let t = pose.translation;
    let r = pose.rotation;
    Isometry3::from_parts(
        Translation3::new(t.x, t.y, t.z),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r.w, r.x, r.y, r.z)),
    )
}

fn opw_from_isometry(pose: &Isometry3<f64>) -> Pose {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    Pose::from_parts(
        DVec3::new(t.x, t.y, t.z),
        DQuat::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

fn arm_joints(q: &JointVector) -> [f64; 6] {
    std::array::from_fn(|i| q[i])
}

/// Angle difference folded into (−π, π].
fn angle_difference(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(2.0 * PI);
    if d > PI { d - 2.0 * PI } else { d }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn camera_jacobian_matches_central_differences_of_forward_kinematics(
        q in joint_vector_within_limits(0.0)
    ) {
        let sut = SmartSixOnTrack::default();
        let jacobian = sut.camera_jacobian(&q);
        let h = 1e-6;
        for axis in 0..7 {
            let mut plus = q;
            let mut minus = q;
            plus[axis] += h;
            minus[axis] -= h;
            let (pose_plus, pose_minus) = (sut.world_from_camera(&plus), sut.world_from_camera(&minus));
            let linear = (pose_plus.translation.vector - pose_minus.translation.vector) / (2.0 * h);
            let angular = rotation_difference(&pose_plus, &pose_minus) / (2.0 * h);
            for row in 0..3 {
                prop_assert!((jacobian[(row, axis)] - linear[row]).abs() < 1e-7,
                    "axis {} linear row {}: {} vs {}", axis + 1, row, jacobian[(row, axis)], linear[row]);
                prop_assert!((jacobian[(row + 3, axis)] - angular[row]).abs() < 1e-7,
                    "axis {} angular row {}: {} vs {}", axis + 1, row, jacobian[(row + 3, axis)], angular[row]);
            }
        }
    }

    #[test]
    fn flange_pose_agrees_with_the_opw_solver(q in joint_vector_within_limits(0.0)) {
        let sut = SmartSixOnTrack::default();
        let ours = sut.base_from_flange(&arm_joints(&q));
        let opw = isometry_from_opw(&opw_smart_six().forward(&arm_joints(&q)));
        let opw_as_dh = Isometry3::from_parts(opw.translation, opw.rotation * dh_flange_from_opw_flange());
        prop_assert!((ours.translation.vector - opw_as_dh.translation.vector).norm() < 1e-12);
        prop_assert!(ours.rotation.angle_to(&opw_as_dh.rotation) < 1e-9);
    }

    #[test]
    fn opw_inverse_of_our_flange_pose_contains_our_joints(q in joint_vector_within_limits(0.02)) {
        // Away from the wrist singularity, where OPW's q₄ and q₆ are not unique.
        prop_assume!(q[4].abs() > 0.05);
        let sut = SmartSixOnTrack::default();
        let base_from_flange = sut.base_from_flange(&arm_joints(&q));
        let opw_flange = Isometry3::from_parts(
            base_from_flange.translation,
            base_from_flange.rotation * dh_flange_from_opw_flange().inverse(),
        );
        let solutions = opw_smart_six().inverse(&opw_from_isometry(&opw_flange));
        let matches = solutions.iter().any(|solution| {
            (0..6).all(|i| angle_difference(solution[i], q[i]).abs() < 1e-6)
        });
        prop_assert!(matches, "q {:?} not among {:?}", arm_joints(&q), solutions);
    }

    #[test]
    fn clik_recovers_a_reachable_pose_from_a_perturbed_start(
        q_true in joint_vector_within_limits(0.05),
        perturbation in proptest::collection::vec(-0.15..0.15_f64, 7),
    ) {
        let sut = SmartSixOnTrack::default();
        let target_pose = sut.world_from_camera(&q_true);
        let start = q_true + JointVector::from_iterator(perturbation);
        let options = ClikOptions::default();
        let solution = sut
            .clik(&ClikTarget::CameraPose(target_pose), &start, &options)
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        let reached = sut.world_from_camera(&solution.q);
        prop_assert!((reached.translation.vector - target_pose.translation.vector).norm() <= 1e-6);
        prop_assert!(reached.rotation.angle_to(&target_pose.rotation) <= 1e-6);
        prop_assert!(sut.check_positions(&solution.q).is_ok());
        prop_assert!(solution.position_residual_m <= options.position_tolerance_m);
    }

    #[test]
    fn clik_on_position_and_axis_aligns_the_optical_axis(
        q_true in joint_vector_within_limits(0.05),
        perturbation in proptest::collection::vec(-0.15..0.15_f64, 7),
    ) {
        let sut = SmartSixOnTrack::default();
        let target_pose = sut.world_from_camera(&q_true);
        let target = ClikTarget::CameraPositionAndAxis {
            position_in_world: Point3::from(target_pose.translation.vector),
            approach_in_world: nalgebra::Unit::new_normalize(target_pose.rotation * Vector3::z()),
        };
        let start = q_true + JointVector::from_iterator(perturbation);
        let solution = match sut.clik(&target, &start, &ClikOptions::default()) {
            Ok(solution) => solution,
            // The one way it may fail from near a solution, as documented: the redundant axis
            // wandered onto a joint limit, where the clamped steps crawl (the track at its end,
            // in the saved regression case). Anywhere else it must converge.
            Err(ClikError::NotConverged { closest, .. }) => {
                let (min, max) = (sut.position_min(), sut.position_max());
                prop_assert!(
                    (0..7).any(|i| closest[i] <= min[i] || closest[i] >= max[i]),
                    "CLIK did not converge, and no axis is on a limit: {closest:?}"
                );
                return Ok(());
            }
            Err(error) => return Err(TestCaseError::fail(error.to_string())),
        };
        let reached = sut.world_from_camera(&solution.q);
        let axis_reached = reached.rotation * Vector3::z();
        let axis_wanted = target_pose.rotation * Vector3::z();
        prop_assert!((reached.translation.vector - target_pose.translation.vector).norm() <= 1e-6);
        prop_assert!(axis_reached.angle(&axis_wanted) <= 1e-6);
    }

    #[test]
    fn manipulability_is_the_product_of_the_jacobian_singular_values(
        q in joint_vector_within_limits(0.0)
    ) {
        let sut = SmartSixOnTrack::default();
        let singular_values = sut.camera_jacobian(&q).svd(false, false).singular_values;
        let product: f64 = singular_values.iter().product();
        prop_assert!((sut.manipulability(&q) - product).abs() <= 1e-9 * (1.0 + product));
    }

    #[test]
    fn velocity_scale_puts_the_fastest_axis_on_its_limit(
        q_dot in proptest::collection::vec(-20.0..20.0_f64, 7)
    ) {
        let sut = SmartSixOnTrack::default();
        let q_dot = JointVector::from_iterator(q_dot);
        let scale = sut.velocity_scale(&q_dot);
        let scaled = q_dot * scale;
        // Float rounding may leave the saturated axis a hair above its limit.
        prop_assert!(sut.check_velocities(&(scaled * (1.0 - 1e-12))).is_ok());
        let max = sut.velocity_max();
        let largest_ratio = (0..7).map(|i| scaled[i].abs() / max[i]).fold(0.0, f64::max);
        if scale < 1.0 {
            prop_assert!((largest_ratio - 1.0).abs() < 1e-12);
        } else {
            prop_assert!(largest_ratio <= 1.0);
        }
    }
}

#[test]
fn clik_reports_a_target_out_of_reach_with_the_closest_configuration() {
    // The track runs along y only, and the arm reaches ≈ 1.6 m: x = 10 m is out of reach.
    let sut = SmartSixOnTrack::default();
    let target = ClikTarget::CameraPositionAndAxis {
        position_in_world: Point3::new(10.0, 0.0, 1.0),
        approach_in_world: Vector3::x_axis(),
    };
    let start = JointVector::from([0.0, 0.3, -1.0, 0.0, 0.5, 0.0, 0.0]);
    let result = sut.clik(&target, &start, &ClikOptions::default());
    let Err(ClikError::NotConverged {
        position_residual_m,
        closest,
        ..
    }) = result
    else {
        panic!("expected NotConverged, got {result:?}");
    };
    assert!(
        position_residual_m > 10.0 - 1.8,
        "residual {position_residual_m}"
    );
    assert!(sut.check_positions(&closest).is_ok());
}

#[test]
fn clik_refuses_a_non_finite_start() {
    let sut = SmartSixOnTrack::default();
    let mut start = JointVector::zeros();
    start[2] = f64::NAN;
    let target = ClikTarget::CameraPose(sut.world_from_camera(&JointVector::zeros()));
    assert_eq!(
        sut.clik(&target, &start, &ClikOptions::default()),
        Err(ClikError::InvalidInput)
    );
}

#[test]
fn joint_limit_distance_is_zero_at_mid_range_and_minus_one_fifty_sixth_with_one_axis_at_a_limit() {
    // w = −1/(2n)·Σ((qᵢ − q̄ᵢ)/(q_max − q_min))², n = 7: one axis at a limit contributes
    // (½)², so w = −(1/14)·(1/4) = −1/56.
    let sut = SmartSixOnTrack::default();
    let middle = (sut.position_min() + sut.position_max()) / 2.0;
    assert_relative_eq!(sut.joint_limit_distance(&middle), 0.0, epsilon = 1e-15);
    let mut at_limit = middle;
    at_limit[1] = sut.position_max()[1];
    assert_relative_eq!(
        sut.joint_limit_distance(&at_limit),
        -1.0 / 56.0,
        epsilon = 1e-15
    );
    assert_relative_eq!(
        sut.joint_limit_distance(&sut.position_min()),
        -1.0 / 8.0,
        epsilon = 1e-15
    );
}

#[test]
fn position_check_accepts_the_limits_and_names_the_first_axis_beyond() {
    let sut = SmartSixOnTrack::default();
    assert!(sut.check_positions(&sut.position_max()).is_ok());
    assert!(sut.check_positions(&sut.position_min()).is_ok());
    let mut q = JointVector::zeros();
    q[2] = -0.5; // J3 lives in −170°…0°
    q[3] = 210.5_f64.to_radians();
    q[6] = 1.6;
    let violation = sut.check_positions(&q).unwrap_err();
    assert_eq!(violation.axis, 4);
    assert_eq!(violation.quantity, LimitedQuantity::Position);
    assert_relative_eq!(
        violation.allowed_max,
        210.0_f64.to_radians(),
        epsilon = 1e-15
    );
    assert!(violation.to_string().starts_with("axis 4 position"));
    q[3] = 0.0;
    let track = sut.check_positions(&q).unwrap_err();
    assert_eq!(track.axis, 7);
    assert!(track.to_string().contains(" m "), "{track}");
}

#[test]
fn every_check_rejects_nan() {
    let sut = SmartSixOnTrack::default();
    let mut value = JointVector::zeros();
    value[2] = -0.5;
    value[5] = f64::NAN;
    assert_eq!(sut.check_positions(&value).unwrap_err().axis, 6);
    assert_eq!(sut.check_velocities(&value).unwrap_err().axis, 6);
    assert_eq!(sut.check_accelerations(&value).unwrap_err().axis, 6);
    assert_eq!(sut.velocity_scale(&value), 0.0);
}

#[test]
fn acceleration_check_uses_the_track_limit_for_axis_seven() {
    let sut = SmartSixOnTrack::default();
    let mut q_ddot = JointVector::zeros();
    q_ddot[6] = sut.track.max_acceleration_m_per_s2 * 1.01;
    let violation = sut.check_accelerations(&q_ddot).unwrap_err();
    assert_eq!(violation.axis, 7);
    assert_eq!(violation.quantity, LimitedQuantity::Acceleration);
    q_ddot[6] = -sut.track.max_acceleration_m_per_s2;
    assert!(sut.check_accelerations(&q_ddot).is_ok());
}

#[test]
fn clamping_moves_only_the_axes_beyond_their_limits() {
    let sut = SmartSixOnTrack::default();
    let q = JointVector::from([4.0, 0.1, 0.3, -0.2, -3.0, 0.5, -2.0]);
    let clamped = sut.clamp_positions(&q);
    let (min, max) = (sut.position_min(), sut.position_max());
    let expected = JointVector::from([max[0], 0.1, max[2], -0.2, min[4], 0.5, min[6]]);
    assert_relative_eq!(clamped, expected, epsilon = 0.0);
}

#[test]
fn an_empty_table_gives_the_default_model_and_unknown_keys_are_refused() {
    let empty: SmartSixOnTrack = toml::from_str("").unwrap();
    assert_eq!(empty, SmartSixOnTrack::default());
    assert!(empty.validate().is_ok());
    let unknown = toml::from_str::<SmartSixOnTrack>("stroke_m = 3.0");
    assert!(unknown.is_err());
    let overridden: SmartSixOnTrack =
        toml::from_str("[track]\nmax_m = 2.0\n[camera]\noffset_along_approach_m = 0.12\n").unwrap();
    let default = SmartSixOnTrack::default();
    assert_eq!(overridden.track.max_m, 2.0);
    assert_eq!(overridden.track.min_m, default.track.min_m);
    assert_eq!(overridden.camera.offset_along_approach_m, 0.12);
    assert_eq!(
        overridden.camera.roll_about_approach_rad,
        default.camera.roll_about_approach_rad
    );
    assert_eq!(overridden.dh, default.dh);
    assert!(toml::from_str::<SmartSixOnTrack>("[track]\nstroke = 1.0\n").is_err());
}

#[test]
fn validation_names_an_inverted_range_and_a_zero_speed() {
    let mut sut = SmartSixOnTrack::default();
    sut.track.min_m = 2.0;
    assert_eq!(
        sut.validate(),
        Err(ModelConfigError::EmptyRange {
            axis: 7,
            min: 2.0,
            max: 1.5
        })
    );
    let mut sut = SmartSixOnTrack::default();
    sut.joints[4].max_velocity_rad_per_s = 0.0;
    assert!(matches!(
        sut.validate(),
        Err(ModelConfigError::NonPositiveRate { axis: 5, .. })
    ));
    let mut sut = SmartSixOnTrack::default();
    sut.dh[3].d_m = f64::INFINITY;
    assert!(matches!(
        sut.validate(),
        Err(ModelConfigError::NotFinite { axis: 4, .. })
    ));
}

#[test]
fn camera_sits_on_the_approach_axis_at_the_configured_offset() {
    let sut = SmartSixOnTrack::default();
    let q = JointVector::from([0.4, 0.2, -1.1, 0.6, -0.9, 1.3, -0.3]);
    let flange = sut.world_from_flange(&q);
    let camera = sut.world_from_camera(&q);
    let approach = flange.rotation * Vector3::z();
    assert_relative_eq!(
        camera.translation.vector - flange.translation.vector,
        approach * sut.camera.offset_along_approach_m,
        epsilon = 1e-12
    );
    assert_relative_eq!(camera.rotation * Vector3::z(), approach, epsilon = 1e-12);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn eq24_velocities_produce_the_requested_twist_and_the_null_term_leaves_it_unchanged(
        q in joint_vector_within_limits(0.05),
        twist in proptest::array::uniform6(-1.0..1.0_f64),
        secondary in proptest::collection::vec(-1.0..1.0_f64, 7),
    ) {
        let sut = SmartSixOnTrack::default();
        // Away from singularities, where a tiny damping leaves J·J# = I.
        prop_assume!(sut.manipulability(&q) > 1e-3);
        let resolution = TwistResolution { damping: 1e-7, track_weight: 4.0 };
        let twist = Vector6::from(twist);
        let secondary = JointVector::from_iterator(secondary);
        let q_dot = sut
            .joint_velocities_for_camera_twist(&q, &twist, &JointVector::zeros(), &resolution)
            .unwrap();
        let jacobian = sut.camera_jacobian(&q);
        prop_assert!((jacobian * q_dot - twist).norm() < 1e-6, "{}", (jacobian * q_dot - twist).norm());
        let with_secondary = sut
            .joint_velocities_for_camera_twist(&q, &twist, &secondary, &resolution)
            .unwrap();
        prop_assert!((jacobian * (with_secondary - q_dot)).norm() < 1e-6);
    }

    #[test]
    fn joint_limit_gradient_matches_central_differences(q in joint_vector_within_limits(0.0)) {
        let sut = SmartSixOnTrack::default();
        let gradient = sut.joint_limit_distance_gradient(&q);
        let h = 1e-6;
        for i in 0..7 {
            let (mut plus, mut minus) = (q, q);
            plus[i] += h;
            minus[i] -= h;
            let numeric = (sut.joint_limit_distance(&plus) - sut.joint_limit_distance(&minus)) / (2.0 * h);
            prop_assert!((gradient[i] - numeric).abs() < 1e-8, "axis {}: {} vs {}", i + 1, gradient[i], numeric);
        }
    }
}

#[test]
fn a_heavy_track_weight_leaves_the_track_still_when_the_arm_suffices() {
    let sut = SmartSixOnTrack::default();
    let q = JointVector::from([0.2, 0.4, -1.3, 0.3, 0.8, -0.2, 0.0]);
    let twist = Vector6::new(0.3, -0.2, 0.1, 0.0, 0.2, -0.1);
    let heavy = TwistResolution {
        damping: 1e-7,
        track_weight: 1e9,
    };
    let q_dot = sut
        .joint_velocities_for_camera_twist(&q, &twist, &JointVector::zeros(), &heavy)
        .unwrap();
    assert!(q_dot[6].abs() < 1e-6, "track {}", q_dot[6]);
    assert!((sut.camera_jacobian(&q) * q_dot - twist).norm() < 1e-6);
    let light = TwistResolution {
        damping: 1e-7,
        track_weight: 1.0,
    };
    let q_dot_light = sut
        .joint_velocities_for_camera_twist(&q, &twist, &JointVector::zeros(), &light)
        .unwrap();
    assert!(q_dot_light[6].abs() > 1e-3, "track {}", q_dot_light[6]);
}

#[test]
fn eq24_refuses_a_zero_damping() {
    let sut = SmartSixOnTrack::default();
    let resolution = TwistResolution {
        damping: 0.0,
        track_weight: 1.0,
    };
    assert_eq!(
        sut.joint_velocities_for_camera_twist(
            &JointVector::zeros(),
            &Vector6::zeros(),
            &JointVector::zeros(),
            &resolution
        ),
        Err(TwistResolutionError::InvalidInput)
    );
}
