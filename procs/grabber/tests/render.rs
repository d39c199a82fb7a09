//! The simulated camera's frames against independent truths: the closed-form projection of the
//! sphere, exact pixel coverage by dense point sampling, the variance a uniform motion adds,
//! still frames averaged over the exposure, and the statistics of the configured noise.

use grabber::render::{
    BallTruth, FrameRequest, Light, RenderError, Renderer, Scene, SceneSample, TruthError,
};
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use shared_types::camera::CameraIntrinsics;
use shared_types::messages::{BallPhase, CellTruth};

const EXPOSURE_START: u64 = 1_000_000;
const EXPOSURE_END: u64 = 3_000_000;
const BALL_RADIUS_M: f64 = 0.0425;

/// Camera at `position`, its optical axis along world +x (image x = world −y, image y = −z).
fn looking_along_x(position: Vector3<f64>) -> Isometry3<f64> {
    let rotation = UnitQuaternion::from_matrix(&Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0,
    ));
    Isometry3::from_parts(Translation3::from(position), rotation)
}

fn camera_position() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, 1.2)
}

/// A scene lit by ambient light only, every face of one albedo: ball and background are flat,
/// so a pixel's value is `b + c·(L − b)` with its coverage c. The ball's level L is a whole
/// number (0.8 · 230 = 184 DN), so rounding leaves it exact.
fn flat_scene() -> Scene {
    Scene {
        texture_contrast: 0.0,
        ball_albedo: 0.8,
        light: Light {
            ambient: 1.0,
            direct: 0.0,
            ..Light::default()
        },
        ..Scene::default()
    }
}

/// The flat scene's ball level (DN): albedo · ambient · full scale.
fn flat_ball_dn(scene: &Scene) -> f64 {
    scene.ball_albedo * scene.light.ambient * scene.full_scale_dn
}

/// Samples every 0.25 ms from 0 to 4 ms of a ball moving at `ball_velocity` from `ball_at_0` and
/// a camera turning about its own y axis at `yaw_radps`.
fn samples(
    ball_at_0: Option<Vector3<f64>>,
    ball_velocity: Vector3<f64>,
    yaw_radps: f64,
    radius_m: f64,
) -> Vec<SceneSample> {
    (0..=16)
        .map(|k| {
            let t = k as f64 * 0.25e-3;
            let pose = looking_along_x(camera_position());
            let turn = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw_radps * t);
            SceneSample {
                stamp_nanos: (t * 1e9).round() as u64,
                ball: ball_at_0.map(|p| BallTruth {
                    centre_in_world: p + ball_velocity * t,
                    velocity_in_world: ball_velocity,
                    radius_m,
                }),
                world_from_camera: Isometry3::from_parts(pose.translation, pose.rotation * turn),
                illumination: 1.0,
                shadow_depth: 0.0,
                sensor_noise_sd_dn: 0.0,
            }
        })
        .collect()
}

fn still(ball: Option<Vector3<f64>>, radius_m: f64) -> Vec<SceneSample> {
    samples(ball, Vector3::zeros(), 0.0, radius_m)
}

fn render(renderer: &mut Renderer, samples: &[SceneSample], sequence: u64) -> Vec<u8> {
    let camera = *renderer.camera();
    let mut pixels = vec![0u8; camera.frame_bytes()];
    renderer
        .render(
            &FrameRequest {
                sequence,
                exposure_start_nanos: EXPOSURE_START,
                exposure_end_nanos: EXPOSURE_END,
            },
            samples,
            camera.width_px as usize,
            &mut pixels,
        )
        .expect("render");
    pixels
}

/// Per-pixel ball coverage recovered from a flat-scene frame and its ball-free twin.
fn coverage(scene: &Scene, with_ball: &[u8], without: &[u8]) -> Vec<f64> {
    let ball = flat_ball_dn(scene);
    with_ball
        .iter()
        .zip(without)
        .map(|(&a, &b)| (a as f64 - b as f64) / (ball - b as f64))
        .collect()
}

/// Area, centroid and variances (x, y) of a coverage image.
fn moments(camera: &CameraIntrinsics, coverage: &[f64]) -> (f64, f64, f64, f64, f64) {
    let width = camera.width_px as usize;
    let (mut area, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for (i, &c) in coverage.iter().enumerate() {
        let (x, y) = ((i % width) as f64, (i / width) as f64);
        area += c;
        sx += c * x;
        sy += c * y;
    }
    let (mx, my) = (sx / area, sy / area);
    let (mut vx, mut vy) = (0.0, 0.0);
    for (i, &c) in coverage.iter().enumerate() {
        let (x, y) = ((i % width) as f64, (i / width) as f64);
        vx += c * (x - mx).powi(2);
        vy += c * (y - my).powi(2);
    }
    (area, mx, my, vx / area, vy / area)
}

/// Length of the blur ramps on the rows through the ball's centre (px): a disc swept uniformly
/// by d has, along the sweep, coverage falling linearly from 1 to 0 over d at each end, so d is
/// the inverse of the ramps' slope (fitted where the coverage is between 0.2 and 0.8).
fn ramp_length(camera: &CameraIntrinsics, coverage: &[f64], centre_x: f64) -> f64 {
    let width = camera.width_px as usize;
    let (r0, r1) = (
        camera.principal_y_px.floor() as usize,
        camera.principal_y_px.ceil() as usize,
    );
    let row: Vec<f64> = (0..width)
        .map(|x| 0.5 * (coverage[r0 * width + x] + coverage[r1 * width + x]))
        .collect();
    let slope = |points: Vec<(f64, f64)>| {
        let n = points.len() as f64;
        let (mx, my) = (
            points.iter().map(|p| p.0).sum::<f64>() / n,
            points.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
        assert!(points.len() >= 3, "too few ramp points: {points:?}");
        sxy / sxx
    };
    let ramp = |left: bool| {
        (0..width)
            .filter(|&x| ((x as f64) < centre_x) == left && row[x] > 0.2 && row[x] < 0.8)
            .map(|x| (x as f64, row[x]))
            .collect::<Vec<_>>()
    };
    0.5 * (1.0 / slope(ramp(true)).abs() + 1.0 / slope(ramp(false)).abs())
}

fn in_camera(ball_in_world: Vector3<f64>) -> Vector3<f64> {
    looking_along_x(camera_position())
        .inverse_transform_point(&Point3::from(ball_in_world))
        .coords
}

#[test]
fn on_axis_ball_has_the_centre_and_radius_of_the_true_spheres_projection() {
    let camera = CameraIntrinsics::default();
    let scene = flat_scene();
    let mut sut = Renderer::new(camera, scene.clone()).unwrap();
    let depth_m = 5.0;
    let ball = camera_position() + Vector3::new(depth_m, 0.0, 0.0);
    let with_ball = render(&mut sut, &still(Some(ball), BALL_RADIUS_M), 0);
    let without = render(&mut sut, &still(None, BALL_RADIUS_M), 0);
    let (area, mx, my, _, _) = moments(&camera, &coverage(&scene, &with_ball, &without));
    // The silhouette of a sphere seen head-on is a circle of angular radius asin(R/Z):
    // r = f·tan(asin(R/Z)) = f·R/√(Z² − R²), slightly more than f·R/Z.
    let expected_radius = camera.focal_x_px * BALL_RADIUS_M
        / (depth_m * depth_m - BALL_RADIUS_M * BALL_RADIUS_M).sqrt();
    let radius = (area / std::f64::consts::PI).sqrt();
    println!(
        "on axis: centre ({mx:.4}, {my:.4}), radius {radius:.4} px (true {expected_radius:.4})"
    );
    assert!((mx - camera.principal_x_px).abs() < 0.05, "{mx}");
    assert!((my - camera.principal_y_px).abs() < 0.05, "{my}");
    assert!(
        (radius - expected_radius).abs() < 0.03,
        "{radius} vs {expected_radius}"
    );
}

/// Centre and area of the ellipse the sphere (centre c in the camera frame, radius R) projects
/// to: the cone of rays d = K⁻¹·(x, y, 1) with (c·d)² = (|c|² − R²)·|d|².
fn ellipse_of_sphere(camera: &CameraIntrinsics, c: Vector3<f64>, r: f64) -> (f64, f64, f64) {
    let k = c.norm_squared() - r * r;
    let m = c * c.transpose() - Matrix3::identity() * k;
    let k_inv = Matrix3::new(
        1.0 / camera.focal_x_px,
        0.0,
        -camera.principal_x_px / camera.focal_x_px,
        0.0,
        1.0 / camera.focal_y_px,
        -camera.principal_y_px / camera.focal_y_px,
        0.0,
        0.0,
        1.0,
    );
    // Conic in pixels: pᵀ·A·p = 0, A = K⁻ᵀ·M·K⁻¹, interior where pᵀ·A·p > 0.
    let a = -(k_inv.transpose() * m * k_inv);
    let a2 = a.fixed_view::<2, 2>(0, 0).into_owned();
    let b = a.fixed_view::<2, 1>(0, 2).into_owned();
    let centre = -a2.try_inverse().unwrap() * b;
    // (p − p₀)ᵀ·A₂·(p − p₀) = p₀ᵀ·A₂·p₀ − a₃₃ bounds an ellipse of area π·rhs/√det A₂.
    let rhs = (centre.transpose() * a2 * centre)[(0, 0)] - a[(2, 2)];
    let area = std::f64::consts::PI * rhs / a2.determinant().sqrt();
    (centre.x, centre.y, area)
}

#[test]
fn off_axis_ball_is_the_ellipse_of_the_projected_sphere_not_a_circle_at_its_centre() {
    let camera = CameraIntrinsics::default();
    let scene = flat_scene();
    let mut sut = Renderer::new(camera, scene.clone()).unwrap();
    // 3 m out, 5–6° off the axis (up and to the left), large enough for its shape to show.
    let radius_m = 0.15;
    let ball = Vector3::new(3.0, 0.27, 1.38);
    let with_ball = render(&mut sut, &still(Some(ball), radius_m), 0);
    let without = render(&mut sut, &still(None, radius_m), 0);
    let (area, mx, my, _, _) = moments(&camera, &coverage(&scene, &with_ball, &without));
    let c = in_camera(ball);
    let (ex, ey, e_area) = ellipse_of_sphere(&camera, c, radius_m);
    let projected = camera.project(&Point3::from(c)).unwrap();
    println!(
        "off axis: centroid ({mx:.3}, {my:.3}), ellipse centre ({ex:.3}, {ey:.3}), projected centre ({:.3}, {:.3}); area {area:.1} vs {e_area:.1} px²",
        projected.x, projected.y
    );
    assert!((mx - ex).abs() < 0.05 && (my - ey).abs() < 0.05);
    assert!((area / e_area - 1.0).abs() < 1e-3, "{area} vs {e_area}");
    // The ellipse's centre lies measurably outward of the projected ball centre.
    let offset = ((ex - projected.x).powi(2) + (ey - projected.y).powi(2)).sqrt();
    assert!(offset > 0.2, "{offset}");
    let measured = ((mx - projected.x).powi(2) + (my - projected.y).powi(2)).sqrt();
    assert!((measured - offset).abs() < 0.05, "{measured} vs {offset}");
}

#[test]
fn edge_pixels_hold_the_fraction_of_their_area_inside_the_silhouette() {
    let camera = CameraIntrinsics::default();
    let scene = flat_scene();
    let mut sut = Renderer::new(camera, scene.clone()).unwrap();
    let depth_m = 5.0;
    let ball = camera_position() + Vector3::new(depth_m, 0.0, 0.0);
    let with_ball = render(&mut sut, &still(Some(ball), BALL_RADIUS_M), 0);
    let without = render(&mut sut, &still(None, BALL_RADIUS_M), 0);
    let measured = coverage(&scene, &with_ball, &without);
    let r = camera.focal_x_px * BALL_RADIUS_M
        / (depth_m * depth_m - BALL_RADIUS_M * BALL_RADIUS_M).sqrt();
    let width = camera.width_px as usize;
    let (cx, cy) = (camera.principal_x_px, camera.principal_y_px);
    let n = 48;
    let (mut partial, mut worst) = (0, 0.0f64);
    for y in (cy - r - 2.0) as usize..(cy + r + 3.0) as usize {
        for x in (cx - r - 2.0) as usize..(cx + r + 3.0) as usize {
            // Exact coverage of the pixel square by the disc, by dense point sampling.
            let mut inside = 0;
            for j in 0..n {
                for i in 0..n {
                    let px = x as f64 - 0.5 + (i as f64 + 0.5) / n as f64;
                    let py = y as f64 - 0.5 + (j as f64 + 0.5) / n as f64;
                    if (px - cx).powi(2) + (py - cy).powi(2) < r * r {
                        inside += 1;
                    }
                }
            }
            let exact = inside as f64 / (n * n) as f64;
            if exact > 0.05 && exact < 0.95 {
                partial += 1;
                let value = with_ball[y * width + x];
                assert!(
                    value > without[y * width + x] && (value as f64) < flat_ball_dn(&scene),
                    "edge pixel ({x}, {y}) is {value}, not between the two levels"
                );
            }
            worst = worst.max((measured[y * width + x] - exact).abs());
        }
    }
    println!("{partial} edge pixels, worst coverage error {worst:.4}");
    assert!(
        partial as f64 > 2.0 * std::f64::consts::PI * r * 0.8,
        "{partial}"
    );
    assert!(worst < 0.03, "{worst}");
}

#[test]
fn a_moving_balls_streak_is_its_speed_times_the_exposure_projected() {
    let camera = CameraIntrinsics::default();
    let scene = flat_scene();
    let mut sut = Renderer::new(camera, scene.clone()).unwrap();
    let depth_m = 5.0;
    let start = camera_position() + Vector3::new(depth_m, 0.0, 0.0);
    // 12 m/s across the view (world −y is image +x).
    let velocity = Vector3::new(0.0, -12.0, 0.0);
    let without = render(&mut sut, &still(None, BALL_RADIUS_M), 0);
    let resting = render(&mut sut, &still(Some(start), BALL_RADIUS_M), 0);
    let moving = render(
        &mut sut,
        &samples(Some(start), velocity, 0.0, BALL_RADIUS_M),
        0,
    );
    let (still_area, ..) = moments(&camera, &coverage(&scene, &resting, &without));
    let blurred = coverage(&scene, &moving, &without);
    let (area, mx, my, ..) = moments(&camera, &blurred);
    let streak_px = ramp_length(&camera, &blurred, mx);
    let at = |t_nanos: u64| {
        let p = start + velocity * (t_nanos as f64 * 1e-9);
        camera.project(&Point3::from(in_camera(p))).unwrap()
    };
    let expected_px = at(EXPOSURE_END).x - at(EXPOSURE_START).x;
    let mid = at((EXPOSURE_START + EXPOSURE_END) / 2);
    println!(
        "streak {streak_px:.3} px, expected {expected_px:.3} px; centroid x {mx:.3} vs {:.3}",
        mid.x
    );
    assert!(
        (streak_px / expected_px - 1.0).abs() < 0.03,
        "{streak_px} vs {expected_px}"
    );
    assert!((mx - mid.x).abs() < 0.05, "{mx} vs {}", mid.x);
    assert!((my - mid.y).abs() < 0.05, "no drift across the motion");
    // Blur spreads the ball, it does not make it larger or smaller (to the rounding of the
    // many more edge pixels a streak has).
    assert!(
        (area / still_area - 1.0).abs() < 5e-3,
        "{area} vs {still_area}"
    );
}

#[test]
fn a_turning_camera_blurs_a_still_ball_by_the_angle_it_turns() {
    let camera = CameraIntrinsics::default();
    let scene = flat_scene();
    let mut sut = Renderer::new(camera, scene.clone()).unwrap();
    let ball = camera_position() + Vector3::new(5.0, 0.0, 0.0);
    let yaw_radps = 2.5;
    let without = render(
        &mut sut,
        &samples(None, Vector3::zeros(), yaw_radps, BALL_RADIUS_M),
        0,
    );
    let blurred = render(
        &mut sut,
        &samples(Some(ball), Vector3::zeros(), yaw_radps, BALL_RADIUS_M),
        0,
    );
    let blurred = coverage(&scene, &blurred, &without);
    let (_, mx, ..) = moments(&camera, &blurred);
    let streak_px = ramp_length(&camera, &blurred, mx);
    // Turning about the camera's y axis sweeps a point on the axis by f·tan(ω·t).
    let angle = |t: u64| yaw_radps * t as f64 * 1e-9;
    let expected_px = camera.focal_x_px * (angle(EXPOSURE_END).tan() - angle(EXPOSURE_START).tan());
    println!("camera-motion streak {streak_px:.3} px, expected {expected_px:.3} px");
    assert!(
        (streak_px / expected_px - 1.0).abs() < 0.03,
        "{streak_px} vs {expected_px}"
    );
}

#[test]
fn background_blur_of_a_turning_camera_is_the_mean_of_still_frames_over_the_exposure() {
    let camera = CameraIntrinsics::default();
    let mut sut = Renderer::new(camera, Scene::default()).unwrap();
    let yaw_radps = 1.5;
    let turning = samples(None, Vector3::zeros(), yaw_radps, BALL_RADIUS_M);
    let blurred = render(&mut sut, &turning, 0);
    // Independent truth: still frames at 40 instants of the exposure, averaged.
    let instants = 40;
    let mut mean = vec![0.0f64; camera.frame_bytes()];
    for k in 0..instants {
        let t = EXPOSURE_START as f64
            + (k as f64 + 0.5) / instants as f64 * (EXPOSURE_END - EXPOSURE_START) as f64;
        let pose = looking_along_x(camera_position())
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw_radps * t * 1e-9);
        let frozen: Vec<SceneSample> = turning
            .iter()
            .map(|s| SceneSample {
                world_from_camera: pose,
                ..*s
            })
            .collect();
        for (m, &v) in mean.iter_mut().zip(&render(&mut sut, &frozen, 0)) {
            *m += v as f64 / instants as f64;
        }
    }
    let width = camera.width_px as usize;
    let margin = 8; // the blur reads beyond the image's sides, which a camera cannot
    let mut diffs = Vec::new();
    for y in margin..camera.height_px as usize - margin {
        for x in margin..width - margin {
            diffs.push((blurred[y * width + x] as f64 - mean[y * width + x]).abs());
        }
    }
    let mean_abs = diffs.iter().sum::<f64>() / diffs.len() as f64;
    diffs.sort_by(f64::total_cmp);
    let p99 = diffs[diffs.len() * 99 / 100];
    println!("blurred vs averaged stills: mean |Δ| {mean_abs:.3} DN, p99 {p99:.3} DN");
    assert!(mean_abs < 0.5, "{mean_abs}");
    assert!(p99 < 2.0, "{p99}");
}

#[test]
fn illumination_scales_every_pixel_and_a_shadow_dims_the_balls_direct_light() {
    let camera = CameraIntrinsics::default();
    let scene = Scene::default();
    let mut sut = Renderer::new(camera, scene.clone()).unwrap();
    let ball = camera_position() + Vector3::new(5.0, 0.0, 0.0);
    let mut bright = still(Some(ball), BALL_RADIUS_M);
    let nominal = render(&mut sut, &bright, 0);
    for s in &mut bright {
        s.illumination = 0.5;
    }
    let dim = render(&mut sut, &bright, 0);
    for (&n, &d) in nominal.iter().zip(&dim) {
        if n < 255 {
            // Both values are rounded: half the one differs from the other by at most 0.75.
            assert!((d as f64 - 0.5 * n as f64).abs() <= 0.75, "{n} → {d}");
        }
    }
    // Inside a shadow band (x 4.8–5.5 m) the ball loses `depth` of its direct light: at any
    // pixel, (value − ambient part) scales by 1 − depth.
    let in_band = camera_position() + Vector3::new(5.15, 0.0, 0.0);
    let width = camera.width_px as usize;
    let (px, py) = (256usize, 180usize);
    let mut lit = still(Some(in_band), BALL_RADIUS_M);
    let unshadowed = render(&mut sut, &lit, 0)[py * width + px] as f64;
    for s in &mut lit {
        s.shadow_depth = 0.6;
    }
    let shadowed = render(&mut sut, &lit, 0)[py * width + px] as f64;
    // Lambert at that pixel, by intersecting its ray with the sphere (camera frame).
    let c = in_camera(in_band);
    let d = Vector3::new(
        (px as f64 - camera.principal_x_px) / camera.focal_x_px,
        (py as f64 - camera.principal_y_px) / camera.focal_y_px,
        1.0,
    )
    .normalize();
    let along = d.dot(&c);
    let t = along - (along * along - c.norm_squared() + BALL_RADIUS_M * BALL_RADIUS_M).sqrt();
    let normal = (d * t - c) / BALL_RADIUS_M;
    let towards_light = looking_along_x(camera_position())
        .inverse_transform_vector(&scene.light.towards_light_in_world.normalize());
    let lambert = normal.dot(&towards_light).max(0.0);
    let gain = scene.ball_albedo * scene.full_scale_dn;
    let expected =
        |depth: f64| gain * (scene.light.ambient + scene.light.direct * (1.0 - depth) * lambert);
    println!(
        "ball pixel: {unshadowed} DN lit (expected {:.2}), {shadowed} DN in shadow (expected {:.2})",
        expected(0.0),
        expected(0.6)
    );
    assert!((unshadowed - expected(0.0)).abs() <= 0.6);
    assert!((shadowed - expected(0.6)).abs() <= 0.6);
}

#[test]
fn sensor_noise_has_the_configured_spread_and_differs_between_frames() {
    let camera = CameraIntrinsics::default();
    let mut sut = Renderer::new(camera, Scene::default()).unwrap();
    let sd_dn = 3.0;
    let mut quiet = still(None, BALL_RADIUS_M);
    for s in &mut quiet {
        s.sensor_noise_sd_dn = sd_dn;
    }
    let frames: Vec<Vec<f64>> = (1..=4)
        .map(|sequence| {
            render(&mut sut, &quiet, sequence)
                .iter()
                .map(|&v| v as f64)
                .collect()
        })
        .collect();
    // Differences of two frames of one still scene hold only noise: √2·σ, with the rounding of
    // each frame adding 1/12 DN² to σ² (the scene itself, the same in both, cancels).
    let difference = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x - y).collect::<Vec<_>>();
    let d12 = difference(&frames[0], &frames[1]);
    let d34 = difference(&frames[2], &frames[3]);
    let n = d12.len() as f64;
    let mean = d12.iter().sum::<f64>() / n;
    let sd = (d12.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n / 2.0).sqrt();
    let expected = (sd_dn * sd_dn + 1.0 / 12.0).sqrt();
    // Integer differences within ±4 DN: a normal of sd √2·σ puts P(|z| ≤ 4.5/(√2·σ)) there.
    let within = d12.iter().filter(|d| d.abs() <= 4.0).count() as f64 / n;
    let bound = 4.5 / (2f64.sqrt() * expected);
    let steps = 10_000;
    let normal_mass = (0..steps)
        .map(|i| {
            let z = -bound + (i as f64 + 0.5) * 2.0 * bound / steps as f64;
            (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt() * 2.0 * bound / steps as f64
        })
        .sum::<f64>();
    let correlation = d12.iter().zip(&d34).map(|(a, b)| a * b).sum::<f64>() / (n * 2.0 * sd * sd);
    println!(
        "noise: mean {mean:.4}, sd {sd:.4} (expected {expected:.4}), within ±4 DN {within:.4} (normal {normal_mass:.4}), correlation {correlation:.4}"
    );
    assert!(mean.abs() < 0.03, "{mean}");
    assert!((sd / expected - 1.0).abs() < 0.02, "{sd} vs {expected}");
    assert!(
        (within - normal_mass).abs() < 0.01,
        "{within} vs {normal_mass}"
    );
    assert!(correlation.abs() < 0.02, "{correlation}");
}

#[test]
fn the_same_inputs_render_the_same_bytes_and_another_sequence_other_noise() {
    let camera = CameraIntrinsics::default();
    let ball = Vector3::new(5.0, 0.1, 1.4);
    let mut moving = samples(Some(ball), Vector3::new(-6.0, 0.3, 2.0), 0.7, BALL_RADIUS_M);
    for s in &mut moving {
        s.sensor_noise_sd_dn = 2.0;
        s.shadow_depth = 0.3;
    }
    let mut first = Renderer::new(camera, Scene::default()).unwrap();
    let a = render(&mut first, &moving, 9);
    // A renderer that rendered something else in between, and a fresh one.
    render(&mut first, &still(Some(ball), BALL_RADIUS_M), 3);
    let b = render(&mut first, &moving, 9);
    let mut second = Renderer::new(camera, Scene::default()).unwrap();
    let c = render(&mut second, &moving, 9);
    assert!(a == b && b == c, "renders differ");
    assert_ne!(a, render(&mut second, &moving, 10));
}

#[test]
fn bad_inputs_are_refused_with_what_was_wrong() {
    let camera = CameraIntrinsics::default();
    let mut sut = Renderer::new(camera, Scene::default()).unwrap();
    let samples = still(None, BALL_RADIUS_M);
    let mut pixels = vec![0u8; camera.frame_bytes()];
    let frame = |start, end| FrameRequest {
        sequence: 0,
        exposure_start_nanos: start,
        exposure_end_nanos: end,
    };
    let error = sut
        .render(&frame(3_000_000, 5_000_000), &samples, 512, &mut pixels)
        .unwrap_err();
    assert!(
        matches!(
            error,
            RenderError::NotCovered {
                last_nanos: 4_000_000,
                ..
            }
        ),
        "{error}"
    );
    assert!(matches!(
        sut.render(&frame(2, 2), &samples, 512, &mut pixels),
        Err(RenderError::EmptyExposure { .. })
    ));
    assert!(matches!(
        sut.render(&frame(0, 10), &samples, 512, &mut pixels[..1000]),
        Err(RenderError::Buffer { .. })
    ));
    let mut reversed = samples.clone();
    reversed.swap(3, 4);
    assert!(matches!(
        sut.render(&frame(0, 10), &reversed, 512, &mut pixels),
        Err(RenderError::OutOfOrder { index: 4, .. })
    ));
    let bad_scene = Scene {
        texel_m: 0.0,
        ..Scene::default()
    };
    assert!(
        Renderer::new(camera, bad_scene)
            .unwrap_err()
            .to_string()
            .contains("texel_m")
    );
}

#[test]
fn cell_truth_becomes_a_scene_sample_and_a_broken_one_is_named() {
    let truth = CellTruth {
        step: 7,
        stamp_nanos: 123,
        ball_position_in_world_m: [5.0, 0.2, 1.5],
        ball_velocity_in_world_mps: [-6.0, 0.0, 2.0],
        ball_radius_m: 0.0425,
        camera_position_in_world_m: [0.1, 0.2, 1.3],
        world_from_camera_rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
        illumination: 0.8,
        shadow_depth: 0.2,
        sensor_noise_sd_dn: 1.5,
        ball_phase: BallPhase::Flying as u32,
        ..CellTruth::default()
    };
    let sample = SceneSample::from_truth(&truth).unwrap();
    assert_eq!(sample.stamp_nanos, 123);
    assert_eq!(
        sample.ball.unwrap().centre_in_world,
        Vector3::new(5.0, 0.2, 1.5)
    );
    assert_eq!(
        sample.world_from_camera.translation.vector,
        Vector3::new(0.1, 0.2, 1.3)
    );
    assert_eq!((sample.illumination, sample.sensor_noise_sd_dn), (0.8, 1.5));
    let absent = CellTruth {
        ball_phase: BallPhase::Absent as u32,
        ..truth
    };
    assert!(SceneSample::from_truth(&absent).unwrap().ball.is_none());
    let broken = CellTruth {
        world_from_camera_rotation_xyzw: [0.0; 4],
        ..truth
    };
    assert!(matches!(
        SceneSample::from_truth(&broken),
        Err(TruthError::Rotation { step: 7, .. })
    ));
    let unknown = CellTruth {
        ball_phase: 99,
        ..truth
    };
    assert!(
        SceneSample::from_truth(&unknown)
            .unwrap_err()
            .to_string()
            .contains("99")
    );
}
