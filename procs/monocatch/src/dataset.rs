//! `monocatch dataset --out DIR`: frames of the simulated cell with known truth, as PNG files
//! and a `truth.jsonl`, to measure any circle detector against.
//!
//! Each line of `truth.jsonl`: `{"file", "condition", "centre_x_px", "centre_y_px",
//! "radius_px", "blur_px", "focal_px"}`, the ball fields `null` on ball-free frames;
//! `focal_px` is the rendering camera's focal length, its principal point the image's centre
//! (`monocatch detect --focal-px` takes it). The centre and radius
//! are the centre and mean semi-axis of the sphere's exact silhouette (an ellipse off the
//! optical axis), averaged over the exposure; see [`scenes::silhouette`]. Pixels have (0, 0)
//! at the centre of the top-left pixel, x to the right, y down. The same seed writes the same
//! files.

pub mod scenes;

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use serde::Serialize;

use scenes::{Condition, Generator};

/// Options of `monocatch dataset`.
#[derive(Debug, Args)]
pub struct DatasetArgs {
    /// Directory the PNG files and `truth.jsonl` are written to (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Frames per condition.
    #[arg(long, default_value_t = 100)]
    count: usize,
    /// Seed of the scene, the ball places and the noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Conditions, comma-separated: static, blur, noise, light, empty.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "static,blur,noise,light,empty"
    )]
    conditions: Vec<Condition>,
}

/// One line of `truth.jsonl`.
#[derive(Debug, Serialize)]
struct TruthLine<'a> {
    file: &'a str,
    condition: &'a str,
    centre_x_px: Option<f64>,
    centre_y_px: Option<f64>,
    radius_px: Option<f64>,
    blur_px: Option<f64>,
    focal_px: f64,
}

/// Runs `monocatch dataset`.
pub fn run(args: &DatasetArgs) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let truth_path = args.out.join("truth.jsonl");
    let mut truth_file = std::io::BufWriter::new(
        std::fs::File::create(&truth_path)
            .with_context(|| format!("cannot create {}", truth_path.display()))?,
    );
    let mut generator = Generator::new(args.seed).context("setting up the renderer")?;
    let camera = *generator.camera();
    let (width, height) = (camera.width_px, camera.height_px);
    // What `focal_px` says of the camera.
    anyhow::ensure!(
        camera.focal_x_px == camera.focal_y_px
            && camera.principal_x_px == 0.5 * (f64::from(width) - 1.0)
            && camera.principal_y_px == 0.5 * (f64::from(height) - 1.0),
        "the dataset's camera must have square pixels and its principal point at the centre"
    );
    for &condition in &args.conditions {
        for index in 0..args.count {
            let frame = generator.frame(condition)?;
            let file = format!("{}-{index:05}.png", condition.name());
            let path = args.out.join(&file);
            image::GrayImage::from_raw(width, height, frame.pixels)
                .context("frame size does not match the camera")?
                .save(&path)
                .with_context(|| format!("cannot write {}", path.display()))?;
            let line = TruthLine {
                file: &file,
                condition: condition.name(),
                centre_x_px: frame.truth.map(|t| t.centre_x_px),
                centre_y_px: frame.truth.map(|t| t.centre_y_px),
                radius_px: frame.truth.map(|t| t.radius_px),
                blur_px: frame.truth.map(|t| t.blur_px),
                focal_px: camera.focal_x_px,
            };
            writeln!(truth_file, "{}", serde_json::to_string(&line)?)?;
        }
    }
    truth_file.flush()?;
    eprintln!(
        "wrote {} frames and {}",
        args.count * args.conditions.len(),
        truth_path.display()
    );
    Ok(())
}
