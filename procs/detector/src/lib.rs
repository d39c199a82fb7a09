//! The ball detector of section IV of the paper: finds circles in a grey image by their
//! circular response to the contrast-normalised Sobel filter (eq. 1–6), first over the whole
//! image through a pyramid, then in a tracking window placed from the previous position,
//! velocity and radius, and refines each circle below a pixel (IV-D). Each centre's radius
//! and the order of the candidates come from the radial-minus-tangential part of the
//! affinity, which a ball's own shading does not imitate; the paper's affinity thresholds
//! them (see `search`).
//!
//! The algorithm is pure: images come in as borrowed pixels, time as an argument, and a
//! [`Detector`] allocates all its buffers when built, none per frame. Pixel coordinates
//! have (0, 0) at the centre of the top-left pixel, x to the right, y down.
//!
//! ```
//! use detector::{Detector, DetectorConfig, GreyImage};
//!
//! // A bright disc of radius 12 centred at (40, 30) on a dark background.
//! let (w, h) = (80, 60);
//! let pixels: Vec<u8> = (0..w * h)
//!     .map(|i| {
//!         let (x, y) = ((i % w) as f64 - 40.0, (i / w) as f64 - 30.0);
//!         if x.hypot(y) <= 12.0 { 200 } else { 50 }
//!     })
//!     .collect();
//! let image = GreyImage::new(&pixels, w, h, w).unwrap();
//! let mut detector = Detector::new(DetectorConfig::default(), w, h).unwrap();
//! let found = detector.detect(&image, 0).unwrap();
//! let ball = found.circles[0];
//! assert!((ball.x_px - 40.0).abs() < 0.5 && (ball.y_px - 30.0).abs() < 0.5);
//! assert!((ball.radius_px - 12.0).abs() < 0.5);
//! ```

#![warn(missing_docs)]

/// Evaluation paths of the affinity sums (eq. 5–6): portable, AVX2 and AVX-512.
pub mod affinity;
/// Configuration, with the paper's parameters as defaults.
pub mod config;
mod detector;
/// From a bus frame to the detection published for it.
pub mod frames;
/// Borrowed grey images.
pub mod image;
mod kernel;
mod search;
mod sobel;
mod subpixel;

pub use affinity::{Evaluation, EvaluationError};
pub use config::{ConfigError, DetectorConfig, SubpixelConfig, WindowConfig};
pub use detector::{
    Circle, DetectError, Detection, Detector, DetectorCreateError, SearchKind, SearchWindow,
};
pub use image::{GreyImage, ImageError};
pub use sobel::Region;
