//! The paper's Fig. 11 on the simulated camera: a still ball rendered at 15 distances 30 cm
//! apart, its distance recovered from the detected radius with and without the sub-pixel
//! refinement, the error normalised to the ball's radius.

use anyhow::Context;
use detector::{Detector, DetectorConfig, GreyImage, SearchWindow};
use grabber::render::{BallTruth, FrameRequest, Renderer, Scene, SceneSample};
use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use shared_types::camera::CameraIntrinsics;

use crate::dataset::scenes::{BALL_RADIUS_M, silhouette};

/// Distances of the paper's experiment: 15, 30 cm apart.
const DISTANCES: usize = 15;
const DISTANCE_STEP_M: f64 = 0.3;
/// The nearest distance: 1.8–6.0 m gives radii of 37–11 px with the default lens, inside the
/// radii the detector tracks.
const NEAREST_M: f64 = 1.8;
/// Sub-pixel offsets of the ball's image from the principal point (px), one frame each, so the
/// error is not that of one lucky pixel phase.
const OFFSETS_PX: [(f64, f64); 4] = [(0.1, 0.6), (0.35, 0.1), (0.6, 0.85), (0.85, 0.35)];
/// Exposure of the still frames (ns): any; the ball does not move.
const EXPOSURE_NANOS: u64 = 2_000_000;

/// The error at one distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DistanceError {
    /// From the camera to the ball's centre (m).
    pub distance_m: f64,
    /// The true radius of the ball's image (px).
    pub radius_px: f64,
    /// Mean |distance error| / ball radius with the sub-pixel refinement, over the frames
    /// where a ball was found (`None` if in none).
    pub refined: Option<f64>,
    /// The same with the integer circle of the search alone.
    pub integer: Option<f64>,
    /// Mean detected minus true radius with the refinement (px).
    pub refined_radius_error_px: Option<f64>,
    /// The same with the integer circle.
    pub integer_radius_error_px: Option<f64>,
}

/// Measures Fig. 11 with `config` (refinement on, then off) on frames of `camera` in `scene`.
///
/// # Errors
/// A detector or renderer that cannot be built, or a frame that cannot be rendered.
pub fn measure(
    config: &DetectorConfig,
    camera: &CameraIntrinsics,
    scene: &Scene,
) -> anyhow::Result<Vec<DistanceError>> {
    let (width, height) = (camera.width_px as usize, camera.height_px as usize);
    let with_refinement = |enabled: bool| {
        let mut config = config.clone();
        config.subpixel.enabled = enabled;
        Detector::new(config, width, height).context("building the detector for Fig. 11")
    };
    let mut refined = with_refinement(true)?;
    let mut integer = with_refinement(false)?;
    let mut renderer =
        Renderer::new(*camera, scene.clone()).context("building the renderer for Fig. 11")?;
    // A camera in front of the arm's base looking towards the thrower (+x), level: camera z
    // along world x, camera x along −y, camera y along −z. The hall's far wall is behind.
    let world_from_camera = Isometry3::from_parts(
        Translation3::new(-2.0, 0.0, 1.2),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(1.0, 0.0, 0.0),
        ])),
    );
    let mut pixels = vec![0u8; camera.frame_bytes()];
    let mut sequence = 0u64;
    let mut errors = Vec::with_capacity(DISTANCES);
    for step in 0..DISTANCES {
        let distance_m = NEAREST_M + DISTANCE_STEP_M * step as f64;
        // Per detector: the sums of |distance error|/R and of the radius error, and the count.
        let (mut sums, mut radius_sums, mut counts) = ([0.0; 2], [0.0; 2], [0usize; 2]);
        let mut radius_px = 0.0;
        for (dx_px, dy_px) in OFFSETS_PX {
            let centre_in_camera =
                Vector3::new(dx_px / camera.focal_x_px, dy_px / camera.focal_y_px, 1.0).normalize()
                    * distance_m;
            let truth = silhouette(camera, &centre_in_camera, BALL_RADIUS_M)
                .context("the Fig. 11 ball is in front of the camera")?;
            radius_px = truth.radius_px;
            let ball_in_world = world_from_camera * Point3::from(centre_in_camera);
            let start_nanos = 1_000_000_000 + sequence * 10_000_000;
            let sample = |stamp_nanos| SceneSample {
                stamp_nanos,
                ball: Some(BallTruth {
                    centre_in_world: ball_in_world.coords,
                    velocity_in_world: Vector3::zeros(),
                    radius_m: BALL_RADIUS_M,
                }),
                world_from_camera,
                illumination: 1.0,
                shadow_depth: 0.0,
                sensor_noise_sd_dn: 1.0,
            };
            let request = FrameRequest {
                sequence,
                exposure_start_nanos: start_nanos,
                exposure_end_nanos: start_nanos + EXPOSURE_NANOS,
            };
            sequence += 1;
            renderer
                .render(
                    &request,
                    &[sample(start_nanos), sample(start_nanos + EXPOSURE_NANOS)],
                    width,
                    &mut pixels,
                )
                .context("rendering a Fig. 11 frame")?;
            let image = GreyImage::new(&pixels, width, height, width)
                .context("a Fig. 11 frame fits its camera")?;
            // The window a tracker would search around the ball, as in the detector's tests.
            let r = truth.radius_px.round() as usize;
            let window = SearchWindow {
                x_px: truth.centre_x_px,
                y_px: truth.centre_y_px,
                side_px: ((3.2 * truth.radius_px) as usize)
                    .max(38)
                    .max(2 * (r + 5) + 1),
                radius_min_px: r.saturating_sub(2).max(1),
                radius_max_px: r + 2,
            };
            for (k, detector) in [&mut refined, &mut integer].into_iter().enumerate() {
                let circles = detector
                    .detect_in_window(&image, &window)
                    .context("searching a Fig. 11 frame")?;
                if let Some(circle) = circles.first().filter(|c| c.radius_px > 0.0) {
                    // The exact inverse of the silhouette's radius r = f·R/√(d² − R²) on the
                    // axis: Z = f·R/r would be off by r²/(2f²) of the distance, 1 % of R here.
                    let f = camera.focal_x_px;
                    let estimated_m = BALL_RADIUS_M * f.hypot(circle.radius_px) / circle.radius_px;
                    sums[k] += (estimated_m - distance_m).abs() / BALL_RADIUS_M;
                    radius_sums[k] += circle.radius_px - truth.radius_px;
                    counts[k] += 1;
                }
            }
        }
        let mean = |sums: [f64; 2], k: usize| (counts[k] > 0).then(|| sums[k] / counts[k] as f64);
        errors.push(DistanceError {
            distance_m,
            radius_px,
            refined: mean(sums, 0),
            integer: mean(sums, 1),
            refined_radius_error_px: mean(radius_sums, 0),
            integer_radius_error_px: mean(radius_sums, 1),
        });
    }
    Ok(errors)
}
