//! `monocatch estimate MEASUREMENTS.jsonl [--impl NAME]`: the estimator run offline on a
//! measurement file, its estimate printed as JSON, so it can be checked against other tools.
//!
//! **The measurement file** is JSON lines, one measurement per line, in time order (blank lines
//! and lines starting with `#` are skipped):
//!
//! ```text
//! {"time_s": 0.0, "centre_x_px": 251.3, "centre_y_px": 180.9, "radius_px": 11.2,
//!  "camera_position_m": [0.2, -0.25, 1.1], "camera_rotation_xyzw": [0.5, -0.5, 0.5, -0.5]}
//! ```
//!
//! - `time_s`: seconds since the throw's time origin `t₀` (≥ 0, increasing); `p₀`, `v₀` are
//!   the ball's state at `t₀`;
//! - `centre_x_px`, `centre_y_px`: the detected ball centre (px, `(0, 0)` the centre of the
//!   top-left pixel, x right, y down), normalised with the camera intrinsics of `--config`
//!   (default: the paper's camera, f = 1550 px, principal point (255.5, 183.5));
//! - `radius_px`: the detected radius (px), optional (0 or absent: none);
//! - `camera_position_m`: the camera centre in the world frame (m, z up);
//! - `camera_rotation_xyzw`: the camera's orientation in the world, the unit quaternion
//!   `[x, y, z, w]` of `world_from_camera` (camera frame: x right, y down, z along the optical
//!   axis).
//!
//! **The output** is one JSON object: `p0_m`, `v0_mps`, `class` (flying, bouncing, rolling),
//! `solution`, `catch` (`time_s`, `point_m`, `velocity_mps`, `bounces`, or null), `residual_rms`
//! (normalised image units), `measurements_used`, `measurements_rejected`, `final`,
//! `covariance` (`p0_v0` 6×6, `catch_point_m2` 3×3 or null; or null) and `solve_secs`, the time
//! the estimator took.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use estimator::stream::ProcessConfig;
use estimator::{Estimate, Implementation, Measurement, build};
use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use shared_types::camera::CameraIntrinsics;
use shared_types::messages::MotionClass;

/// Options of `monocatch estimate`.
#[derive(Debug, Args)]
pub struct EstimateArgs {
    /// The measurement file (JSON lines; see `monocatch estimate --help` and the estimator's
    /// README for the format).
    measurements: PathBuf,
    /// Implementation: paper, linear or ekf.
    #[arg(long = "impl", default_value = "paper")]
    implementation: Implementation,
    /// Estimator configuration (TOML, as `monocatch-estimator --config`): camera intrinsics and
    /// the implementations' parameters.
    #[arg(long)]
    config: Option<PathBuf>,
}

/// One line of the measurement file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeasurementLine {
    /// Seconds since `t₀`.
    pub time_s: f64,
    /// Ball centre, image x (px).
    pub centre_x_px: f64,
    /// Ball centre, image y (px, down).
    pub centre_y_px: f64,
    /// Detected radius (px); 0 for none.
    #[serde(default)]
    pub radius_px: f64,
    /// Camera centre in the world (m).
    pub camera_position_m: [f64; 3],
    /// `world_from_camera` rotation, `[x, y, z, w]`.
    pub camera_rotation_xyzw: [f64; 4],
}

impl MeasurementLine {
    /// The estimator's measurement, normalised with `camera`.
    pub fn measurement(&self, camera: &CameraIntrinsics) -> anyhow::Result<Measurement> {
        let world_from_camera =
            estimator::pose::pose_from_parts(self.camera_position_m, self.camera_rotation_xyzw)?;
        Ok(Measurement {
            time_secs: self.time_s,
            image_xy: camera.normalise(Point2::new(self.centre_x_px, self.centre_y_px)),
            radius_px: (self.radius_px > 0.0).then_some(self.radius_px),
            world_from_camera,
        })
    }
}

/// Reads a measurement file.
pub fn read_measurements(
    path: &Path,
    camera: &CameraIntrinsics,
) -> anyhow::Result<Vec<Measurement>> {
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let mut out = Vec::new();
    for (index, line) in BufReader::new(file).lines().enumerate() {
        let line = line.with_context(|| format!("cannot read {}", path.display()))?;
        let text = line.trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        let parsed: MeasurementLine = serde_json::from_str(text)
            .with_context(|| format!("{}:{}: not a measurement", path.display(), index + 1))?;
        let measurement = parsed
            .measurement(camera)
            .with_context(|| format!("{}:{}", path.display(), index + 1))?;
        out.push(measurement);
    }
    Ok(out)
}

/// The catch in the output.
#[derive(Debug, Serialize)]
struct CatchJson {
    time_s: f64,
    point_m: [f64; 3],
    velocity_mps: [f64; 3],
    bounces: u32,
}

/// The covariance in the output.
#[derive(Debug, Serialize)]
struct CovarianceJson {
    p0_v0: [[f64; 6]; 6],
    catch_point_m2: Option<[[f64; 3]; 3]>,
}

/// The estimate as printed.
#[derive(Debug, Serialize)]
struct EstimateJson {
    implementation: String,
    p0_m: [f64; 3],
    v0_mps: [f64; 3],
    class: &'static str,
    solution: String,
    catch: Option<CatchJson>,
    residual_rms: f64,
    measurements_used: usize,
    measurements_rejected: usize,
    #[serde(rename = "final")]
    is_final: bool,
    covariance: Option<CovarianceJson>,
    solve_secs: f64,
}

fn to_json(implementation: Implementation, estimate: &Estimate, solve_secs: f64) -> EstimateJson {
    let residual_rms = match (estimate.motion, &estimate.rolling) {
        (MotionClass::Rolling, Some(r)) => r.residual_rms,
        _ => estimate.flight_residual_rms,
    };
    EstimateJson {
        implementation: implementation.to_string(),
        p0_m: estimate.p0_in_world.coords.into(),
        v0_mps: estimate.v0_in_world.into(),
        class: estimate.motion.name(),
        solution: format!("{:?}", estimate.solution).to_lowercase(),
        catch: estimate.catch.map(|c| CatchJson {
            time_s: c.time_secs,
            point_m: c.point_in_world.coords.into(),
            velocity_mps: c.velocity_in_world.into(),
            bounces: c.bounces,
        }),
        residual_rms,
        measurements_used: estimate.measurements_used,
        measurements_rejected: estimate.measurements_rejected,
        is_final: estimate.is_final,
        covariance: estimate.covariance.map(|c| CovarianceJson {
            p0_v0: std::array::from_fn(|i| std::array::from_fn(|j| c.p0_v0()[(i, j)])),
            catch_point_m2: c
                .catch_point_m2
                .map(|m| std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))),
        }),
        solve_secs,
    }
}

/// Runs `monocatch estimate`.
pub fn run(args: &EstimateArgs) -> anyhow::Result<()> {
    let config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            toml::from_str::<ProcessConfig>(&text)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
        }
        None => ProcessConfig::default(),
    };
    let measurements = read_measurements(&args.measurements, &config.camera)?;
    let last = measurements
        .last()
        .with_context(|| format!("{}: no measurement", args.measurements.display()))?;
    let mut sut =
        build(args.implementation, &config.estimators()).context("building the estimator")?;
    let started = Instant::now();
    let estimate = sut
        .update(&measurements, last.time_secs)
        .context("the estimator refused the measurements")?;
    let solve_secs = started.elapsed().as_secs_f64();
    let estimate = estimate.with_context(|| {
        format!(
            "no estimate from {} measurements (the {} estimator needs at least n_l of them, \
             from a camera that moves)",
            measurements.len(),
            args.implementation
        )
    })?;
    let json = to_json(args.implementation, &estimate, solve_secs);
    let mut stdout = std::io::stdout().lock();
    serde_json::to_writer(&mut stdout, &json)?;
    writeln!(stdout)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_without_radius_gives_a_measurement_without_radius_at_the_normalised_centre() {
        let line = r#"{"time_s": 0.25, "centre_x_px": 410.5, "centre_y_px": 183.5,
            "camera_position_m": [1, 2, 3], "camera_rotation_xyzw": [0, 0, 0, 1]}"#;
        let parsed: MeasurementLine = serde_json::from_str(line).expect("a valid line");
        let camera = CameraIntrinsics::default();
        let m = parsed.measurement(&camera).expect("a usable pose");
        assert_eq!(m.radius_px, None);
        // (410.5 − 255.5) / 1550 = 0.1, (183.5 − 183.5) / 1550 = 0.
        assert!((m.image_xy.x - 0.1).abs() < 1e-15 && m.image_xy.y.abs() < 1e-15);
        assert_eq!(m.camera_in_world(), nalgebra::Point3::new(1.0, 2.0, 3.0));
    }

    #[test]
    fn a_line_with_an_unknown_key_or_a_bad_quaternion_is_refused() {
        let unknown = r#"{"time_s": 0, "centre_x_px": 1, "centre_y_px": 1, "colour": 3,
            "camera_position_m": [0, 0, 0], "camera_rotation_xyzw": [0, 0, 0, 1]}"#;
        assert!(serde_json::from_str::<MeasurementLine>(unknown).is_err());
        let bad = MeasurementLine {
            time_s: 0.0,
            centre_x_px: 1.0,
            centre_y_px: 1.0,
            radius_px: 0.0,
            camera_position_m: [0.0; 3],
            camera_rotation_xyzw: [0.0, 0.0, 0.0, 2.0],
        };
        assert!(bad.measurement(&CameraIntrinsics::default()).is_err());
    }
}
