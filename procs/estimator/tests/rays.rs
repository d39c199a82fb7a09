//! The optical ray equations (eq. 7, 8, 11) and the linear start (V-A) against geometry built
//! independently: points placed on and off rays, and noise-free drag-free throws.

mod common;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use proptest::prelude::*;
use shared_types::flight::drag_free_position;

use common::{camera_centre, exact_image, look_at};
use estimator::Measurement;
use estimator::linear::{LinearConfig, LinearError, fit_drag_free};

fn pose(translation: [f64; 3], axis_angle: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(translation[0], translation[1], translation[2]),
        UnitQuaternion::from_scaled_axis(Vector3::from(axis_angle)),
    )
}

fn measurement(world_from_camera: Isometry3<f64>, image_xy: Vector2<f64>) -> Measurement {
    Measurement {
        time_secs: 0.0,
        image_xy,
        radius_px: None,
        world_from_camera,
    }
}

/// The paper's eq. 8 for the ray through `c` and `r = c + R·s̃`, evaluated at `p`.
fn paper_eq_8(c: &Point3<f64>, r: &Point3<f64>, p: &Point3<f64>) -> [f64; 2] {
    [
        (r.y - c.y) * p.x + (c.x - r.x) * p.y + r.x * c.y - r.y * c.x,
        (r.z - c.z) * p.x + (c.x - r.x) * p.z + r.x * c.z - r.z * c.x,
    ]
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 128,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn points_on_the_optical_ray_satisfy_both_plane_equations_and_the_papers_eq_8(
        translation in prop::array::uniform3(-3.0..3.0f64),
        axis_angle in prop::array::uniform3(-2.0..2.0f64),
        x in -0.4..0.4f64,
        y in -0.3..0.3f64,
        depth in 0.2..10.0f64,
    ) {
        let m = measurement(pose(translation, axis_angle), Vector2::new(x, y));
        let c = m.camera_in_world();
        // eq. 7: the point at depth z^c along s̃ = [X, Y, 1]ᵀ, built in the camera frame.
        let on_ray = m.world_from_camera * Point3::new(depth * x, depth * y, depth);
        for n in m.ray_planes_in_world() {
            prop_assert!((n.norm() - 1.0).abs() < 1e-12);
            prop_assert!(n.dot(&(on_ray - c)).abs() < 1e-9);
        }
        let r = c + m.ray_in_world();
        for row in paper_eq_8(&c, &r, &on_ray) {
            prop_assert!(row.abs() < 1e-9);
        }
        // eq. 11 projects it back onto the measurement.
        let s = m.project(&on_ray).unwrap();
        prop_assert!((s - m.image_xy).norm() < 1e-12);
    }

    #[test]
    fn points_off_the_ray_violate_the_plane_equations_by_their_distance(
        translation in prop::array::uniform3(-3.0..3.0f64),
        axis_angle in prop::array::uniform3(-2.0..2.0f64),
        x in -0.4..0.4f64,
        y in -0.3..0.3f64,
        depth in 0.2..10.0f64,
        offset_angle in 0.0..std::f64::consts::TAU,
        offset in 0.001..0.5f64,
    ) {
        let m = measurement(pose(translation, axis_angle), Vector2::new(x, y));
        let c = m.camera_in_world();
        let direction = m.ray_in_world().normalize();
        // A unit vector perpendicular to the ray.
        let a = direction.cross(&Vector3::new(0.3, -0.5, 0.8)).normalize();
        let b = direction.cross(&a);
        let perpendicular = a * offset_angle.cos() + b * offset_angle.sin();
        let p = c + direction * depth + perpendicular * offset;
        let r: Vec<f64> = m.ray_planes_in_world().iter().map(|n| n.dot(&(p - c))).collect();
        let violation = (r[0] * r[0] + r[1] * r[1]).sqrt();
        // The normals are unit vectors spanning the plane across the ray, skewed by
        // cos = X·Y/√((1 + X²)(1 + Y²)) < 0.11 here: the violation is the distance to the ray
        // within a factor √(1 ± cos).
        prop_assert!(violation <= 1.06 * offset);
        prop_assert!(violation >= 0.94 * offset);
    }

    #[test]
    fn linear_start_recovers_a_drag_free_throw_from_noise_free_rays(
        x0 in 5.5..7.0f64,
        y0 in -0.5..0.5f64,
        z0 in 1.2..2.0f64,
        vx in -8.0..-5.0f64,
        vy in -0.6..0.6f64,
        vz in 0.0..4.0f64,
    ) {
        let p0 = Point3::new(x0, y0, z0);
        let v0 = Vector3::new(vx, vy, vz);
        let g = Vector3::new(0.0, 0.0, -9.81);
        let ms: Vec<Measurement> = (0..50)
            .map(|k| {
                let t = k as f64 / 140.0;
                let ball = drag_free_position(&p0, &v0, &g, t);
                let pose = look_at(camera_centre(t), ball + Vector3::new(0.0, 0.05, -0.03));
                Measurement {
                    time_secs: t,
                    image_xy: exact_image(&pose, &ball),
                    radius_px: None,
                    world_from_camera: pose,
                }
            })
            .collect();
        let fit = fit_drag_free(&ms, &g, &LinearConfig::default()).unwrap();
        prop_assert!((fit.p0_in_world - p0).norm() < 1e-6, "{:?}", fit);
        prop_assert!((fit.v0_in_world - v0).norm() < 1e-5, "{:?}", fit);
        prop_assert!(fit.rms_m < 1e-9);
    }
}

#[test]
fn linear_start_waits_for_n_l_measurements() {
    let m = measurement(pose([0.0; 3], [0.0; 3]), Vector2::zeros());
    let err = fit_drag_free(
        &[m; 44],
        &Vector3::new(0.0, 0.0, -9.81),
        &LinearConfig::default(),
    );
    assert_eq!(
        err.unwrap_err(),
        LinearError::TooFewMeasurements { have: 44, need: 45 }
    );
}

#[test]
fn linear_start_refuses_rays_that_all_coincide() {
    // A still camera and a ball that stays on one ray: p0 and v0 are not determined.
    let pose = look_at(Point3::new(0.0, 0.0, 1.0), Point3::new(6.0, 0.2, 1.5));
    let ms: Vec<Measurement> = (0..60)
        .map(|k| Measurement {
            time_secs: k as f64 / 140.0,
            ..measurement(pose, Vector2::new(0.01, -0.02))
        })
        .collect();
    let err = fit_drag_free(
        &ms,
        &Vector3::new(0.0, 0.0, -9.81),
        &LinearConfig::default(),
    );
    assert!(
        matches!(err, Err(LinearError::IllConditioned { .. })),
        "{err:?}"
    );
}
