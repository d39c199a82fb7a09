//! `monocatch render`: a few frames of a simulated throw, as the simulated camera renders them,
//! written to PNG files for a person to look at.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use grabber::render::{BallTruth, FrameRequest, Renderer, Scene, SceneSample};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use shared_types::camera::CameraIntrinsics;
use shared_types::config::CellConfig;
use shared_types::kinematics::{JointVector, SmartSixOnTrack};
use world::{Scenario, ThrowGenerator};

/// The arm's pose for the pictures: the camera at the shoulder's height, looking down the hall.
const VIEW_JOINTS: [f64; 7] = [0.0, 0.8, -0.5, 0.0, -0.3, 0.0, 0.0];

/// Truth step for the rendered exposures (s): the world's physics step.
const TRUTH_STEP_S: f64 = 0.25e-3;

/// Options of `monocatch render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Scenario file (TOML) of the throws.
    #[arg(long)]
    scenario: PathBuf,
    /// Cell configuration (TOML); the camera comes from it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Index of the throw in the scenario.
    #[arg(long, default_value_t = 0)]
    throw: u64,
    /// Frames to write.
    #[arg(long, default_value_t = 6)]
    frames: u64,
    /// Camera periods between two written frames.
    #[arg(long, default_value_t = 10)]
    every: u64,
    /// Directory for the PNG files (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Seed of the room's textures and of the noise.
    #[arg(long, default_value_t = 1)]
    scene_seed: u64,
}

/// Where the camera looks from for the pictures, and why.
fn camera_pose(
    camera: &CameraIntrinsics,
    release_in_world: &Vector3<f64>,
) -> (Isometry3<f64>, &'static str) {
    let arm = SmartSixOnTrack::default().world_from_camera(&JointVector::from(VIEW_JOINTS));
    let in_view = arm
        .inverse_transform_point(&Point3::from(*release_in_world))
        .coords;
    let visible = camera.project(&Point3::from(in_view)).is_some_and(|p| {
        (0.0..camera.width_px as f64).contains(&p.x)
            && (0.0..camera.height_px as f64).contains(&p.y)
    });
    if visible {
        return (arm, "arm pose q = [0, 0.8, -0.5, 0, -0.3, 0, 0]");
    }
    // Same place, turned to look at the release point (image y stays as close to world −z as
    // the view allows).
    let forward = (release_in_world - arm.translation.vector).normalize();
    let right = forward.cross(&Vector3::z()).normalize();
    let down = forward.cross(&right);
    let rotation =
        UnitQuaternion::from_matrix(&nalgebra::Matrix3::from_columns(&[right, down, forward]));
    (
        Isometry3::from_parts(arm.translation, rotation),
        "camera of arm pose q = [0, 0.8, -0.5, 0, -0.3, 0, 0], turned to the release point",
    )
}

/// Writes the frames and prints, for each, its file and the true ball centre and radius.
pub fn run(args: &RenderArgs) -> anyhow::Result<()> {
    if args.frames == 0 || args.every == 0 {
        bail!("--frames and --every must be at least 1");
    }
    let config = match &args.config {
        Some(path) => CellConfig::load(path)?,
        None => CellConfig::default(),
    };
    let camera = config.camera;
    let scenario = Scenario::load(&args.scenario)?;
    let noise_sd_dn = scenario.camera.noise_sd_dn;
    let generator = ThrowGenerator::new(scenario)?;
    let throw = generator.throw(args.throw)?;
    let radius_m = throw.physics.radius_m;
    let (world_from_camera, pose_note) = camera_pose(&camera, &throw.release.position_in_world);
    println!("camera: {pose_note}");

    let scene = Scene {
        seed: args.scene_seed,
        ..Scene::default()
    };
    let mut renderer = Renderer::new(camera, scene)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    // The truth's clock starts a second before release, so every stamp is positive.
    let offset_s = 1.0;
    let to_nanos = |t_s: f64| ((t_s + offset_s) * 1e9).round() as u64;
    let period_s = 1.0 / camera.frame_rate_hz;
    let mut pixels = vec![0u8; camera.frame_bytes()];
    let mut samples = Vec::new();
    for k in 0..args.frames {
        let sequence = k * args.every;
        let start_s = sequence as f64 * period_s;
        let end_s = start_s + camera.exposure_secs;
        samples.clear();
        // Truth at the physics step across the exposure, the last sample at its very end.
        let steps = ((end_s - start_s) / TRUTH_STEP_S).ceil() as u64;
        for step in 0..=steps {
            let t_s = (start_s + step as f64 * TRUTH_STEP_S).min(end_s);
            let Ok(state) = throw.trajectory.sample(t_s) else {
                break;
            };
            samples.push(SceneSample {
                stamp_nanos: to_nanos(t_s),
                ball: Some(BallTruth {
                    centre_in_world: state.position_in_world,
                    velocity_in_world: state.velocity_in_world,
                    radius_m,
                }),
                world_from_camera,
                illumination: throw.illumination,
                shadow_depth: throw.shadow_depth,
                sensor_noise_sd_dn: noise_sd_dn,
            });
        }
        if samples.last().map(|s| s.stamp_nanos) != Some(to_nanos(end_s)) {
            println!("throw ends before frame {sequence}; stopping");
            break;
        }
        let request = FrameRequest {
            sequence,
            exposure_start_nanos: to_nanos(start_s),
            exposure_end_nanos: to_nanos(end_s),
        };
        renderer.render(&request, &samples, camera.width_px as usize, &mut pixels)?;
        let path = args
            .out
            .join(format!("throw{}-frame{sequence:04}.png", args.throw));
        image::GrayImage::from_raw(camera.width_px, camera.height_px, pixels.clone())
            .context("frame buffer of the wrong size")?
            .save(&path)
            .with_context(|| format!("writing {}", path.display()))?;
        let mid_s = 0.5 * (start_s + end_s);
        let ball = throw.trajectory.sample(mid_s)?.position_in_world;
        let in_camera = world_from_camera.inverse_transform_point(&Point3::from(ball));
        match camera.project(&in_camera) {
            Some(centre) => {
                let distance = in_camera.coords.norm();
                // Silhouette radius of a sphere seen head-on: f·R/√(d² − R²).
                let radius_px = camera.focal_x_px * radius_m
                    / (distance * distance - radius_m * radius_m).sqrt();
                println!(
                    "{}  t = {mid_s:.4} s  ball centre ({:.2}, {:.2}) px  radius {radius_px:.2} px  distance {distance:.2} m",
                    path.display(),
                    centre.x,
                    centre.y
                );
            }
            None => println!(
                "{}  t = {mid_s:.4} s  ball behind the camera",
                path.display()
            ),
        }
    }
    Ok(())
}
