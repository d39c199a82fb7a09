//! Partitioned visual servoing, section VII of the paper (eq. 16–25).
//!
//! The translation of the camera follows the planned path (eq. 20); its rotation keeps the ball
//! at the image centre (eq. 21–23), compensating the ball–camera relative motion predicted by the
//! ballistic model (VII-A, eq. 25). The resulting camera twist becomes joint velocities through
//! eq. 24 (`shared_types::kinematics::SmartSixOnTrack::joint_velocities_for_camera_twist`).
//!
//! **Units of `e_s`.** The paper's thresholds `e_b1 = 10`, `e_b2 = 100` only make sense in pixels
//! (in normalised coordinates 100 would be a ray at 89°; in pixels 10 px is the ball's own radius
//! at first detection and 100 px a third of the image). So the dead zone (eq. 22) and the gain
//! schedule (eq. 23) are evaluated on `e_s` in pixels, `e_s,px = −(s_px − c)`, and the corrective
//! image velocity is brought back to normalised units by the focal length:
//! `ṡ* = K_so,eb2(e_s,px)·τ_eb1(e_s,px) / f` (1/s). With `f_x = f_y` this is eq. 21 with the
//! thresholds divided by `f`; `k_o` keeps its unit, 1/s.
//!
//! **β_o** (not given in the paper) defaults to 0.4: at the corner of a 512×368 image
//! (`‖e_s‖ ≈ 313 px`) the gain is then `k_o·e^{0.4·2.13} ≈ 2.3·k_o`. A cap
//! ([`RotationGains::max_gain_per_s`], default 450/s) keeps `K·Δt < 1` at the 2 ms cycle, above
//! which the discrete loop would overshoot (and diverge beyond 2).
//!
//! **Braking bound.** The wrist's acceleration is limited, so a corrective rate it cannot stop
//! in time swings the ball across the image and back (with `k_o = 200/s` a 100 px error asks
//! for several rad/s). The correction's rate is therefore also bounded by `√(2·α·‖τ‖/f)` (rad/s),
//! the speed from which a rotation decelerating at `α` stops with the ball at the dead zone's
//! edge; near the centre the linear law of eq. 21 is unchanged.

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Matrix3x2, Vector2, Vector3};

/// Eq. 20: `ṗ_c^c = R_cᵀ·(ṗ_c,d + K_p·e_p)`, `e_p = p_c,d − p_c`. Returns the camera's linear
/// velocity in the **world** frame, `R_c·ṗ_c^c = ṗ_c,d + K_p·e_p`, which is what eq. 24 needs
/// (`T_c·v_c^c`); rotate by `R_cᵀ` for the camera-frame value.
pub fn translation_velocity(
    desired_velocity_in_world: &Vector3<f64>,
    desired_position_in_world: &Vector3<f64>,
    camera_position_in_world: &Vector3<f64>,
    gain_per_s: &Vector3<f64>,
) -> Vector3<f64> {
    let error = desired_position_in_world - camera_position_in_world;
    desired_velocity_in_world + gain_per_s.component_mul(&error)
}

/// Gains of the rotation law (eq. 21–23), all in the units explained in the module docs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotationGains {
    /// `k_o` (1/s).
    pub k_o_per_s: f64,
    /// `e_b1`, the dead zone (px).
    pub e_b1_px: f64,
    /// `e_b2`, where the gain starts to grow (px).
    pub e_b2_px: f64,
    /// `β_o` (dimensionless).
    pub beta_o: f64,
    /// Upper bound on `K_so` (1/s), for the stability of the discrete loop.
    pub max_gain_per_s: f64,
    /// Angular deceleration `α` (rad/s²) the corrective term may count on: its rate is bounded
    /// by `√(2·α·‖τ‖/f)`, the speed from which a rotation can still stop on the ball.
    pub max_correction_acceleration_rad_per_s2: f64,
}

/// Eq. 22: `τ_eb1(e) = 0` if `‖e‖ ≤ e_b1`, else `(1 − e_b1/‖e‖)·e`.
pub fn dead_zone(error: &Vector2<f64>, e_b1: f64) -> Vector2<f64> {
    let norm = error.norm();
    if norm <= e_b1 {
        Vector2::zeros()
    } else {
        error * (1.0 - e_b1 / norm)
    }
}

/// Eq. 23: `K = k_o` if `‖e‖ ≤ e_b2`, else `k_o·exp(β_o·(‖e‖/e_b2 − 1))`, capped at
/// `max_gain_per_s`.
pub fn scheduled_gain(error: &Vector2<f64>, gains: &RotationGains) -> f64 {
    let norm = error.norm();
    let gain = if norm <= gains.e_b2_px {
        gains.k_o_per_s
    } else {
        gains.k_o_per_s * (gains.beta_o * (norm / gains.e_b2_px - 1.0)).exp()
    };
    gain.min(gains.max_gain_per_s)
}

/// `L_sp(s, z)`, the first three columns of eq. 17.
pub fn interaction_translation(s: &Vector2<f64>, depth_m: f64) -> Matrix2x3<f64> {
    let inv_z = 1.0 / depth_m;
    Matrix2x3::new(-inv_z, 0.0, s.x * inv_z, 0.0, -inv_z, s.y * inv_z)
}

/// `L_so(s)`, the last three columns of eq. 17.
pub fn interaction_rotation(s: &Vector2<f64>) -> Matrix2x3<f64> {
    let (x, y) = (s.x, s.y);
    Matrix2x3::new(x * y, -1.0 - x * x, y, 1.0 + y * y, -x * y, -x)
}

/// `L_so† = L_soᵀ(L_so·L_soᵀ)⁻¹`; `L_so·L_soᵀ` is never singular (its determinant is
/// `(X² + Y² + 1)³`, the paper's text has the reciprocal).
pub fn interaction_rotation_pseudo_inverse(s: &Vector2<f64>) -> Matrix3x2<f64> {
    let l = interaction_rotation(s);
    let gram: Matrix2<f64> = l * l.transpose();
    // The determinant is at least 1, so the inverse exists.
    let inverse = gram.try_inverse().unwrap_or_else(Matrix2::identity);
    l.transpose() * inverse
}

/// `S(v)`, the skew-symmetric matrix with `S(v)·w = v × w`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The ball relative to the camera, all in the camera frame (VII-A).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallRelativeMotion {
    /// `p̂_o^c` (m).
    pub position_in_camera: Vector3<f64>,
    /// `ṗ̂_o^c`, the ball's absolute velocity expressed in the camera frame (m/s).
    pub velocity_in_camera: Vector3<f64>,
    /// `ω̂_o^c` of eq. 25 (rad/s).
    pub angular_velocity_in_camera: Vector3<f64>,
}

impl BallRelativeMotion {
    /// From the ball's world position and velocity and the camera's pose:
    /// `p̂_o^c = R_cᵀ(p_o − p_c)`, `ṗ̂_o^c = R_cᵀ·ṗ_o`, and eq. 25,
    /// `ω̂_o^c = S(p̂_o^c)·ṗ̂_o^c / ‖p̂_o^c‖²`.
    pub fn new(
        ball_in_world: &Vector3<f64>,
        ball_velocity_in_world: &Vector3<f64>,
        camera_position_in_world: &Vector3<f64>,
        world_from_camera_rotation: &Matrix3<f64>,
    ) -> Self {
        let camera_from_world = world_from_camera_rotation.transpose();
        let position_in_camera = camera_from_world * (ball_in_world - camera_position_in_world);
        let velocity_in_camera = camera_from_world * ball_velocity_in_world;
        let norm2 = position_in_camera.norm_squared().max(1e-6);
        let angular_velocity_in_camera = skew(&position_in_camera) * velocity_in_camera / norm2;
        Self {
            position_in_camera,
            velocity_in_camera,
            angular_velocity_in_camera,
        }
    }
}

/// `ṡ* = K_so,eb2(e_s)·τ_eb1(e_s)` of eq. 21–23 in normalised units (1/s), the rate bounded by
/// the braking speed of the module docs; `e_s = −s`.
pub fn corrective_image_velocity(
    s: &Vector2<f64>,
    focal_px: f64,
    gains: &RotationGains,
) -> Vector2<f64> {
    let error_px = -s * focal_px;
    let outside = dead_zone(&error_px, gains.e_b1_px);
    let correction = outside * scheduled_gain(&error_px, gains);
    let braking_px_per_s = focal_px
        * (2.0 * gains.max_correction_acceleration_rad_per_s2 * outside.norm() / focal_px).sqrt();
    let correction = if correction.norm() > braking_px_per_s {
        correction * (braking_px_per_s / correction.norm())
    } else {
        correction
    };
    correction / focal_px
}

/// Eq. 21 with the measured rate of the line of sight `ω_b` (camera frame, see `bearing`) as
/// the feed-forward: `ω_c^c = L_so†·ṡ* + ω_b`. A camera turning at `ω_b` keeps the bearing, and
/// so `s`, fixed; `ω_b` already holds the camera's translation and the ball's motion, which the
/// model-based law of [`rotation_velocity`] predicts through `L̂_sp` and `ω̂_o`.
pub fn rotation_velocity_from_bearing(
    s: &Vector2<f64>,
    focal_px: f64,
    bearing_rate_in_camera: &Vector3<f64>,
    gains: &RotationGains,
) -> Vector3<f64> {
    interaction_rotation_pseudo_inverse(s) * corrective_image_velocity(s, focal_px, gains)
        + bearing_rate_in_camera
}

/// Eq. 21:
/// `ω_c^c = L_so†·[K_so,eb2(e_s)·τ_eb1(e_s) − L̂_sp·(ṗ_c^c − ṗ̂_o^c + S(−p̂_o^c)·ω̂_o^c)] + ω̂_o^c`,
/// with `e_s = −s`.
///
/// `s` is the ball's measured normalised image position, `focal_px` converts the pixel-space
/// correction to normalised units (module docs), `camera_velocity_in_camera` is `ṗ_c^c` of eq. 20,
/// and the depth in `L̂_sp` is that of `p̂_o^c` (at least 5 cm, so a bad prediction cannot divide
/// by zero). Returns `ω_c^c` in the camera frame (rad/s).
pub fn rotation_velocity(
    s: &Vector2<f64>,
    focal_px: f64,
    camera_velocity_in_camera: &Vector3<f64>,
    ball: &BallRelativeMotion,
    gains: &RotationGains,
) -> Vector3<f64> {
    let correction_normalised = corrective_image_velocity(s, focal_px, gains);
    let depth = ball.position_in_camera.z.max(0.05);
    let l_sp = interaction_translation(s, depth);
    let relative = camera_velocity_in_camera - ball.velocity_in_camera
        + skew(&-ball.position_in_camera) * ball.angular_velocity_in_camera;
    interaction_rotation_pseudo_inverse(s) * (correction_normalised - l_sp * relative)
        + ball.angular_velocity_in_camera
}

/// Orientation law of the catch (V-E) and of rolling balls (V-D): turn the optical axis `z_c`
/// towards `desired_axis_in_world` at `gain_per_s`: `ω = k·(z_c × d)` (world frame), which
/// decays the angle between them as `θ̇ = −k·sin θ`.
pub fn align_optical_axis(
    world_from_camera_rotation: &Matrix3<f64>,
    desired_axis_in_world: &Vector3<f64>,
    gain_per_s: f64,
) -> Vector3<f64> {
    let optical_axis = world_from_camera_rotation.column(2).into_owned();
    optical_axis.cross(desired_axis_in_world) * gain_per_s
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::{Rotation3, Vector6};

    fn paper_gains() -> RotationGains {
        RotationGains {
            k_o_per_s: 200.0,
            e_b1_px: 10.0,
            e_b2_px: 100.0,
            beta_o: 0.4,
            max_gain_per_s: 450.0,
            max_correction_acceleration_rad_per_s2: f64::INFINITY,
        }
    }

    #[test]
    fn interaction_matrix_predicts_the_image_motion_of_a_static_point() {
        // Eq. 16 for a static ball: ṡ = L_s·v_c^c. Check against finite differences of the
        // projection of a point seen from a camera moving with twist (v, ω) (camera frame).
        let point_in_camera = Vector3::new(0.3, -0.2, 2.5);
        let v = Vector3::new(0.4, -0.1, 0.7);
        let w = Vector3::new(0.2, 0.5, -0.3);
        let project = |p: Vector3<f64>| Vector2::new(p.x / p.z, p.y / p.z);
        let dt = 1e-7;
        // The camera moves by v·dt and turns by ω·dt: the point's new camera coordinates.
        let rotation = Rotation3::new(w * dt);
        let moved = rotation.inverse() * (point_in_camera - v * dt);
        let s_dot = (project(moved) - project(point_in_camera)) / dt;
        let s = project(point_in_camera);
        let mut l = nalgebra::Matrix2x6::zeros();
        l.fixed_view_mut::<2, 3>(0, 0)
            .copy_from(&interaction_translation(&s, point_in_camera.z));
        l.fixed_view_mut::<2, 3>(0, 3)
            .copy_from(&interaction_rotation(&s));
        let predicted = l * Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z);
        assert_relative_eq!(predicted, s_dot, epsilon = 1e-5);
    }

    #[test]
    fn pseudo_inverse_is_a_right_inverse_and_the_determinant_is_as_stated() {
        let s = Vector2::new(0.3, -0.15);
        let l = interaction_rotation(&s);
        assert_relative_eq!(
            l * interaction_rotation_pseudo_inverse(&s),
            Matrix2::identity(),
            epsilon = 1e-12
        );
        let det = (l * l.transpose()).determinant();
        assert_relative_eq!(det, (s.norm_squared() + 1.0).powi(3), epsilon = 1e-12);
    }

    #[test]
    fn dead_zone_and_gain_follow_eq_22_and_23() {
        let gains = paper_gains();
        assert_eq!(dead_zone(&Vector2::new(6.0, 8.0), 10.0), Vector2::zeros());
        let outside = dead_zone(&Vector2::new(30.0, 40.0), 10.0);
        assert_relative_eq!(outside, Vector2::new(24.0, 32.0), epsilon = 1e-12);
        assert_relative_eq!(scheduled_gain(&Vector2::new(60.0, 80.0), &gains), 200.0);
        let far = Vector2::new(120.0, 160.0); // ‖e‖ = 200 px = 2·e_b2
        assert_relative_eq!(
            scheduled_gain(&far, &gains),
            200.0 * 0.4_f64.exp(),
            epsilon = 1e-9
        );
        let very_far = Vector2::new(3000.0, 0.0);
        assert_relative_eq!(scheduled_gain(&very_far, &gains), 450.0);
    }

    #[test]
    fn eq_25_angular_velocity_makes_the_bearing_turn_like_the_ball() {
        // The line of sight ρ = p/‖p‖ of a ball moving with ṗ turns with ρ̇ = ω × ρ for the ω of
        // eq. 25 (the radial part of ṗ does not turn it).
        let camera_rotation = Rotation3::from_euler_angles(0.3, -0.2, 0.9).into_inner();
        let camera = Vector3::new(1.0, 0.1, 1.3);
        let ball = Vector3::new(4.0, 0.5, 2.0);
        let velocity = Vector3::new(-6.0, 0.3, 1.0);
        let sut = BallRelativeMotion::new(&ball, &velocity, &camera, &camera_rotation);
        let dt = 1e-7;
        let later = BallRelativeMotion::new(
            &(ball + velocity * dt),
            &velocity,
            &camera,
            &camera_rotation,
        );
        let bearing = sut.position_in_camera.normalize();
        let bearing_rate = (later.position_in_camera.normalize() - bearing) / dt;
        assert_relative_eq!(
            bearing_rate,
            sut.angular_velocity_in_camera.cross(&bearing),
            epsilon = 1e-5
        );
    }

    /// Closed loop of eq. 21 with an ideal velocity-controlled camera and a static ball: the
    /// camera's rotation is integrated exactly; the image error must end inside the dead zone.
    #[test]
    fn rotation_law_drives_a_static_ball_into_the_dead_zone() {
        let gains = paper_gains();
        let focal = 1550.0;
        let ball = Vector3::new(5.0, 0.8, 2.2);
        let camera = Vector3::new(1.0, 0.0, 1.4);
        // Camera looking along +x (z_c = x), so the ball starts far off-centre.
        let mut rotation = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        ));
        let dt = 0.002;
        let mut error_px = f64::INFINITY;
        for _ in 0..500 {
            let relative =
                BallRelativeMotion::new(&ball, &Vector3::zeros(), &camera, rotation.matrix());
            let p = relative.position_in_camera;
            let s = Vector2::new(p.x / p.z, p.y / p.z);
            error_px = s.norm() * focal;
            let omega_camera = rotation_velocity(&s, focal, &Vector3::zeros(), &relative, &gains);
            // Body-frame angular velocity: R ← R·exp(ω dt).
            rotation *= Rotation3::new(omega_camera * dt);
        }
        assert!(error_px <= gains.e_b1_px + 0.5, "final error {error_px} px");
        assert!(error_px > 0.0);
    }

    #[test]
    fn the_corrective_rate_is_bounded_by_the_speed_that_can_still_stop_on_the_ball() {
        // Static ball and camera: ṡ* of eq. 21 is then L_so·ω (L_so·L_so† = I). Its size in
        // pixels must be min(K·‖τ‖, f·√(2α‖τ‖/f)), with τ the dead-zoned error of eq. 22.
        let focal = 1550.0;
        let gains = RotationGains {
            max_correction_acceleration_rad_per_s2: 10.0,
            ..paper_gains()
        };
        let relative = BallRelativeMotion {
            position_in_camera: Vector3::new(0.0, 0.0, 4.0),
            velocity_in_camera: Vector3::zeros(),
            angular_velocity_in_camera: Vector3::zeros(),
        };
        for error_px in [10.5, 12.0, 40.0, 250.0] {
            let s = Vector2::new(-error_px / focal, 0.0);
            let omega = rotation_velocity(&s, focal, &Vector3::zeros(), &relative, &gains);
            let rate_px = (interaction_rotation(&s) * omega).norm() * focal;
            let outside = error_px - gains.e_b1_px;
            let gain = scheduled_gain(&Vector2::new(error_px, 0.0), &gains);
            let braking = focal * (2.0 * 10.0 * outside / focal).sqrt();
            assert_relative_eq!(rate_px, (gain * outside).min(braking), epsilon = 1e-6);
        }
    }

    #[test]
    fn rotation_law_cancels_the_ball_motion_it_is_told_about() {
        // A ball at the image centre moving sideways: with a perfect estimate, the commanded
        // rotation keeps ṡ = 0 (eq. 19 with ω_c from eq. 21, dead zone inactive).
        let gains = paper_gains();
        let p = Vector3::new(0.0, 0.0, 3.0);
        let ball_velocity = Vector3::new(1.5, -0.4, -2.0);
        let camera_velocity = Vector3::new(0.3, 0.2, 0.0);
        let relative = BallRelativeMotion {
            position_in_camera: p,
            velocity_in_camera: ball_velocity,
            angular_velocity_in_camera: skew(&p) * ball_velocity / p.norm_squared(),
        };
        let s = Vector2::zeros();
        let omega = rotation_velocity(&s, 1550.0, &camera_velocity, &relative, &gains);
        let s_dot = interaction_translation(&s, p.z) * (camera_velocity - ball_velocity)
            + interaction_rotation(&s) * omega;
        assert_relative_eq!(s_dot, Vector2::zeros(), epsilon = 1e-12);
    }

    #[test]
    fn bearing_feed_forward_keeps_a_turning_line_of_sight_still_in_the_image() {
        // A bearing turning at ω_b about the camera; a camera turning at the commanded ω_c sees
        // the bearing u_c = R_cᵀ·u move as u̇_c = (ω_b − ω_c) × u_c. Inside the dead zone, the
        // projection of u_c must not move (finite differences).
        let gains = paper_gains();
        let s = Vector2::new(0.004, -0.003);
        let u = Vector3::new(s.x, s.y, 1.0);
        let rate = Vector3::new(0.9, -0.2, 0.1);
        let omega = rotation_velocity_from_bearing(&s, 1550.0, &rate, &gains);
        let dt = 1e-7;
        let moved = u + (rate - omega).cross(&u) * dt;
        let s_later = Vector2::new(moved.x / moved.z, moved.y / moved.z);
        assert_relative_eq!((s_later - s) / dt, Vector2::zeros(), epsilon = 1e-9);
    }

    #[test]
    fn translation_law_gives_exponential_decay_of_the_position_error() {
        // Theorem 1: ė_p = −K_p·e_p. Integrate the camera exactly under eq. 20 with a moving
        // reference and compare with e_p(0)·exp(−K_p·t).
        let gain = Vector3::repeat(500.0);
        let reference = |t: f64| Vector3::new(1.0 + 0.3 * t, (2.0 * t).sin() * 0.2, 1.2);
        let reference_velocity = |t: f64| Vector3::new(0.3, 0.4 * (2.0 * t).cos(), 0.0);
        let mut camera = Vector3::new(1.05, -0.02, 1.17);
        let initial_error = reference(0.0) - camera;
        let dt = 1e-5;
        let mut t = 0.0;
        while t < 0.008 - 1e-12 {
            // RK2 midpoint integration of ṗ_c = ṗ_c,d + K_p·(p_c,d − p_c).
            let k1 = translation_velocity(&reference_velocity(t), &reference(t), &camera, &gain);
            let mid = camera + k1 * (dt / 2.0);
            let k2 = translation_velocity(
                &reference_velocity(t + dt / 2.0),
                &reference(t + dt / 2.0),
                &mid,
                &gain,
            );
            camera += k2 * dt;
            t += dt;
        }
        let expected = initial_error * (-500.0 * t).exp();
        assert_relative_eq!(reference(t) - camera, expected, epsilon = 1e-6);
    }

    #[test]
    fn alignment_turns_the_optical_axis_onto_the_target() {
        let mut rotation = Rotation3::from_euler_angles(0.2, 0.4, -0.3);
        let target = Vector3::new(-1.0, 0.3, 0.2).normalize();
        for _ in 0..2000 {
            let omega = align_optical_axis(rotation.matrix(), &target, 20.0);
            rotation = Rotation3::new(omega * 0.001) * rotation;
        }
        assert_relative_eq!(rotation * Vector3::z(), target, epsilon = 1e-6);
    }
}
