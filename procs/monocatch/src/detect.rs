//! `monocatch detect IMAGE…`: the circles the detector finds in image files, best first.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use detector::{Circle, Detector, DetectorConfig, GreyImage};
use serde::Serialize;
use shared_types::camera::CameraIntrinsics;

/// Options of `monocatch detect`.
#[derive(Debug, Args)]
pub struct DetectArgs {
    /// PNG or PGM images to search.
    #[arg(required = true)]
    images: Vec<PathBuf>,
    /// Radii searched, `MIN..MAX` in pixels (default: the detector's first-detection range).
    #[arg(long, value_parser = parse_radius_range)]
    radius: Option<RadiusRange>,
    /// Focal length of the images' camera, in pixels, with the principal point at the image's
    /// centre: the contour is then fitted with the silhouette a sphere casts through that
    /// pinhole (an ellipse away from the centre) instead of a circle.
    #[arg(long, value_parser = parse_focal_px)]
    focal_px: Option<f64>,
    /// Print one JSON line per image.
    #[arg(long)]
    json: bool,
    /// Also report the detection time per image (after decoding, detector already built),
    /// as `detect_us` in JSON.
    #[arg(long)]
    time: bool,
}

/// Radii searched, in pixels, both ends included.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RadiusRange {
    /// Smallest radius.
    pub min_px: usize,
    /// Largest radius.
    pub max_px: usize,
}

/// Why a `--radius` value is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RadiusRangeError {
    /// The text has no `..` between the two radii.
    #[error("radius range {0:?} is not MIN..MAX (e.g. 10..14)")]
    Syntax(String),
    /// One end is not a whole number of pixels.
    #[error("radius {0:?} is not a whole number of pixels")]
    NotANumber(String),
    /// The range is empty or starts at 0.
    #[error("radius range {min}..{max} must satisfy 1 ≤ MIN ≤ MAX")]
    Empty {
        /// The smallest radius given.
        min: usize,
        /// The largest radius given.
        max: usize,
    },
}

/// Parses `MIN..MAX`, e.g. `10..14`.
pub fn parse_radius_range(text: &str) -> Result<RadiusRange, RadiusRangeError> {
    let (min, max) = text
        .split_once("..")
        .ok_or_else(|| RadiusRangeError::Syntax(text.to_owned()))?;
    let number = |s: &str| {
        s.trim()
            .parse::<usize>()
            .map_err(|_| RadiusRangeError::NotANumber(s.to_owned()))
    };
    let (min, max) = (number(min)?, number(max)?);
    if min == 0 || min > max {
        return Err(RadiusRangeError::Empty { min, max });
    }
    Ok(RadiusRange {
        min_px: min,
        max_px: max,
    })
}

/// Parses a focal length in pixels: finite and positive.
fn parse_focal_px(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(f) if f.is_finite() && f > 0.0 => Ok(f),
        _ => Err(format!(
            "focal length {text:?} is not a positive number of pixels"
        )),
    }
}

/// The detector configuration for `radius`: the paper's values, without the pyramid when the
/// smallest radius would shrink below 3 px on its first, half-resolution level. The images'
/// camera is unknown ([`camera_for`] sets it per image size), so circles are fitted.
fn config_for(radius: Option<RadiusRange>) -> DetectorConfig {
    let mut config = DetectorConfig {
        camera: None,
        ..DetectorConfig::default()
    };
    if let Some(range) = radius {
        config.radius_min_px = range.min_px;
        config.radius_max_px = range.max_px;
        config.track_radius_max_px = config.track_radius_max_px.max(range.max_px);
        if range.min_px >> 1 < 3 {
            config.pyramid_levels = 0;
        }
    }
    config
}

/// One circle as printed.
#[derive(Debug, Serialize)]
struct CircleJson {
    x: f64,
    y: f64,
    r: f64,
    score: f32,
}

/// One image's line of `--json` output.
#[derive(Debug, Serialize)]
struct ImageJson<'a> {
    image: &'a str,
    circles: Vec<CircleJson>,
    #[serde(skip_serializing_if = "Option::is_none")]
    detect_us: Option<f64>,
}

/// The pinhole of focal length `focal_px` whose principal point is the centre of a
/// `width`×`height` image.
fn camera_for(focal_px: f64, width: usize, height: usize) -> CameraIntrinsics {
    CameraIntrinsics {
        width_px: width as u32,
        height_px: height as u32,
        focal_x_px: focal_px,
        focal_y_px: focal_px,
        principal_x_px: 0.5 * (width as f64 - 1.0),
        principal_y_px: 0.5 * (height as f64 - 1.0),
        ..CameraIntrinsics::default()
    }
}

/// Searches the image at `path`; the detector is rebuilt only when the image size changes.
/// Returns the circles and the time the search took.
fn search(
    path: &std::path::Path,
    config: &DetectorConfig,
    focal_px: Option<f64>,
    detector: &mut Option<((usize, usize), Detector)>,
) -> anyhow::Result<(Vec<Circle>, std::time::Duration)> {
    let grey = image::open(path)
        .with_context(|| format!("cannot read {}", path.display()))?
        .into_luma8();
    let (width, height) = (grey.width() as usize, grey.height() as usize);
    let image = GreyImage::new(grey.as_raw(), width, height, width)
        .with_context(|| format!("{}", path.display()))?;
    let detector = match detector {
        Some((size, built)) if *size == (width, height) => built,
        _ => {
            let config = DetectorConfig {
                camera: focal_px.map(|f| camera_for(f, width, height)),
                ..config.clone()
            };
            let built = Detector::new(config, width, height).context("building the detector")?;
            &mut detector.insert(((width, height), built)).1
        }
    };
    let start = std::time::Instant::now();
    let circles = detector.detect_full_frame(&image)?.to_vec();
    Ok((circles, start.elapsed()))
}

/// Runs `monocatch detect`.
pub fn run(args: &DetectArgs) -> anyhow::Result<()> {
    let config = config_for(args.radius);
    config.validate().context("invalid --radius")?;
    let mut out = std::io::stdout().lock();
    let mut failed = 0usize;
    let mut detector = None;
    for path in &args.images {
        let (circles, took) = match search(path, &config, args.focal_px, &mut detector) {
            Ok(found) => found,
            Err(error) => {
                eprintln!("error: {error:#}");
                failed += 1;
                continue;
            }
        };
        let name = path.display().to_string();
        if args.json {
            let line = ImageJson {
                image: &name,
                circles: circles
                    .iter()
                    .map(|c| CircleJson {
                        x: c.x_px,
                        y: c.y_px,
                        r: c.radius_px,
                        score: c.score,
                    })
                    .collect(),
                detect_us: args.time.then_some(took.as_secs_f64() * 1e6),
            };
            writeln!(out, "{}", serde_json::to_string(&line)?)?;
        } else {
            write!(out, "{name}: {} circle(s)", circles.len())?;
            if args.time {
                write!(out, " in {:.1} µs", took.as_secs_f64() * 1e6)?;
            }
            writeln!(out)?;
            for c in &circles {
                writeln!(
                    out,
                    "  x {:.2} px  y {:.2} px  r {:.2} px  score {:.3}",
                    c.x_px, c.y_px, c.radius_px, c.score
                )?;
            }
        }
    }
    if failed > 0 {
        bail!(
            "{failed} of {} images could not be searched",
            args.images.len()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_radius_range_parses_both_ends_inclusive() {
        assert_eq!(
            parse_radius_range("10..14"),
            Ok(RadiusRange {
                min_px: 10,
                max_px: 14
            })
        );
        assert_eq!(
            parse_radius_range("7..7"),
            Ok(RadiusRange {
                min_px: 7,
                max_px: 7
            })
        );
    }

    #[test]
    fn bad_radius_ranges_are_refused_with_what_is_wrong() {
        assert_eq!(
            parse_radius_range("10-14"),
            Err(RadiusRangeError::Syntax("10-14".to_owned()))
        );
        assert_eq!(
            parse_radius_range("10..x"),
            Err(RadiusRangeError::NotANumber("x".to_owned()))
        );
        assert_eq!(
            parse_radius_range("..14"),
            Err(RadiusRangeError::NotANumber(String::new()))
        );
        assert_eq!(
            parse_radius_range("14..10"),
            Err(RadiusRangeError::Empty { min: 14, max: 10 })
        );
        assert_eq!(
            parse_radius_range("0..3"),
            Err(RadiusRangeError::Empty { min: 0, max: 3 })
        );
        assert!(
            parse_radius_range("1.5..3")
                .unwrap_err()
                .to_string()
                .contains("\"1.5\"")
        );
    }

    #[test]
    fn a_focal_length_is_a_positive_number_and_centres_its_principal_point() {
        assert_eq!(parse_focal_px("1550"), Ok(1550.0));
        for bad in ["0", "-3", "inf", "NaN", "f"] {
            let error = parse_focal_px(bad).unwrap_err();
            assert!(error.contains(&format!("{bad:?}")), "{error}");
        }
        // The cell's camera is such a pinhole.
        let cell = CameraIntrinsics::default();
        let camera = camera_for(cell.focal_x_px, 512, 368);
        assert_eq!(camera, cell);
        // Without one, circles are fitted: the images' camera is unknown.
        assert_eq!(config_for(None).camera, None);
    }

    #[test]
    fn small_radii_use_a_shallower_pyramid_and_large_ones_extend_tracking() {
        let small = config_for(parse_radius_range("3..8").ok());
        assert_eq!(small.pyramid_levels, 0);
        assert_eq!(small.validate(), Ok(()));
        let large = config_for(parse_radius_range("40..90").ok());
        assert_eq!(large.track_radius_max_px, 90);
        assert_eq!(large.validate(), Ok(()));
    }
}
