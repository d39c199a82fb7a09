//! The scene at any instant of an exposure, interpolated between ground-truth samples.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use super::{BallTruth, SceneSample};

/// The ball and the camera at one instant.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Instant {
    /// The ball, if it is in the scene.
    pub ball: Option<BallTruth>,
    /// The camera's pose.
    pub world_from_camera: Isometry3<f64>,
}

/// The state at `time_nanos` (within the samples' span, which the caller has checked).
///
/// The ball follows the cubic Hermite curve through the bracketing samples' positions and
/// velocities, `p(τ) = h₀₀·p₀ + h₁₀·Δ·v₀ + h₀₁·p₁ + h₁₁·Δ·v₁` (exact for a parabola, so for a
/// drag-free flight). The camera's position is interpolated linearly and its rotation along the
/// shorter arc (normalised linear interpolation of the quaternions: over a physics step of a
/// fraction of a millisecond it is indistinguishable from slerp). Equal samples give exactly the
/// sample, so a still camera has a bit-identical pose all through the exposure.
pub(crate) fn at(samples: &[SceneSample], time_nanos: f64) -> Instant {
    let after = samples
        .partition_point(|s| (s.stamp_nanos as f64) < time_nanos)
        .clamp(1, samples.len() - 1);
    let (s0, s1) = (&samples[after - 1], &samples[after]);
    let span_nanos = (s1.stamp_nanos - s0.stamp_nanos) as f64;
    let tau = if span_nanos > 0.0 {
        ((time_nanos - s0.stamp_nanos as f64) / span_nanos).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let ball = match (s0.ball, s1.ball) {
        (Some(b0), Some(b1)) => Some(hermite(&b0, &b1, span_nanos * 1e-9, tau)),
        // The ball appears or vanishes within the step: present only at its own sample.
        (Some(b0), None) if tau == 0.0 => Some(b0),
        (None, Some(b1)) if tau == 1.0 => Some(b1),
        _ => None,
    };
    Instant {
        ball,
        world_from_camera: interpolate_pose(&s0.world_from_camera, &s1.world_from_camera, tau),
    }
}

fn hermite(b0: &BallTruth, b1: &BallTruth, span_s: f64, tau: f64) -> BallTruth {
    let (t2, t3) = (tau * tau, tau * tau * tau);
    let h00 = 2.0 * t3 - 3.0 * t2 + 1.0;
    let h10 = t3 - 2.0 * t2 + tau;
    let h01 = -2.0 * t3 + 3.0 * t2;
    let h11 = t3 - t2;
    let centre_in_world = h00 * b0.centre_in_world
        + h10 * span_s * b0.velocity_in_world
        + h01 * b1.centre_in_world
        + h11 * span_s * b1.velocity_in_world;
    // Derivative of the Hermite curve, so the sub-sample carries a consistent velocity.
    let velocity_in_world = if span_s > 0.0 {
        ((6.0 * t2 - 6.0 * tau) * b0.centre_in_world
            + (3.0 * t2 - 4.0 * tau + 1.0) * span_s * b0.velocity_in_world
            + (-6.0 * t2 + 6.0 * tau) * b1.centre_in_world
            + (3.0 * t2 - 2.0 * tau) * span_s * b1.velocity_in_world)
            / span_s
    } else {
        b0.velocity_in_world
    };
    BallTruth {
        centre_in_world,
        velocity_in_world,
        radius_m: b0.radius_m + tau * (b1.radius_m - b0.radius_m),
    }
}

/// The pose a fraction `tau` of the way from `a` to `b`.
pub(crate) fn interpolate_pose(a: &Isometry3<f64>, b: &Isometry3<f64>, tau: f64) -> Isometry3<f64> {
    let translation = if a.translation == b.translation {
        a.translation
    } else {
        Translation3::from(
            a.translation.vector + tau * (b.translation.vector - a.translation.vector),
        )
    };
    let rotation = if a.rotation == b.rotation {
        a.rotation
    } else {
        let qa = a.rotation.into_inner();
        let mut qb = b.rotation.into_inner();
        // q and −q are the same rotation: take the one on the shorter arc.
        if qa.dot(&qb) < 0.0 {
            qb = -qb;
        }
        let q: Quaternion<f64> = qa + (qb - qa) * tau;
        UnitQuaternion::from_quaternion(q)
    };
    Isometry3::from_parts(translation, rotation)
}

/// Whether a pose moved between `a` and `b` (bit-identical poses did not).
pub(crate) fn moved(a: &Isometry3<f64>, b: &Isometry3<f64>) -> bool {
    a.translation != b.translation || a.rotation != b.rotation
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::Vector3;

    fn sample(stamp_nanos: u64, t_s: f64) -> SceneSample {
        // A drag-free flight p(t) = p₀ + v₀·t + ½·g·t²: the Hermite curve must reproduce it.
        let g = Vector3::new(0.0, 0.0, -9.81);
        let p0 = Vector3::new(6.0, 0.2, 1.8);
        let v0 = Vector3::new(-6.0, 0.1, 3.0);
        SceneSample {
            stamp_nanos,
            ball: Some(BallTruth {
                centre_in_world: p0 + v0 * t_s + 0.5 * g * t_s * t_s,
                velocity_in_world: v0 + g * t_s,
                radius_m: 0.0425,
            }),
            world_from_camera: Isometry3::translation(t_s, 0.0, 1.0),
            illumination: 1.0,
            shadow_depth: 0.0,
            sensor_noise_sd_dn: 0.0,
        }
    }

    #[test]
    fn hermite_interpolation_is_exact_for_a_parabola_and_the_pose_is_linear() {
        let samples = [
            sample(0, 0.0),
            sample(1_000_000, 1e-3),
            sample(3_000_000, 3e-3),
        ];
        let at_2ms = at(&samples, 2_000_000.0);
        let expected = sample(2_000_000, 2e-3);
        assert_relative_eq!(
            at_2ms.ball.unwrap().centre_in_world,
            expected.ball.unwrap().centre_in_world,
            epsilon = 1e-12
        );
        assert_relative_eq!(
            at_2ms.ball.unwrap().velocity_in_world,
            expected.ball.unwrap().velocity_in_world,
            epsilon = 1e-9
        );
        assert_relative_eq!(
            at_2ms.world_from_camera.translation.x,
            2e-3,
            epsilon = 1e-15
        );
    }

    #[test]
    fn a_ball_absent_at_either_end_of_a_step_is_absent_between() {
        let mut late = sample(1_000, 1e-6);
        late.ball = None;
        let samples = [sample(0, 0.0), late];
        assert!(at(&samples, 500.0).ball.is_none());
        assert!(at(&samples, 0.0).ball.is_some());
    }

    #[test]
    fn rotation_takes_the_shorter_arc_even_across_a_sign_flip() {
        let a = Isometry3::rotation(Vector3::new(0.0, 0.0, 0.1));
        let b_rot = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.3));
        let b = Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::new_unchecked(-b_rot.into_inner()),
        );
        let mid = interpolate_pose(&a, &b, 0.5);
        assert_relative_eq!(mid.rotation.angle(), 0.2, epsilon = 1e-3);
    }
}
