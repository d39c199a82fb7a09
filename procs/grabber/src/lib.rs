//! The frame grabber: takes images from a source and publishes them as camera frames on the bus.
//!
//! It publishes `camera/frames` (a [`FrameHeader`] over the pixels, written straight into the
//! loaned shared memory) at the camera's rate, stamping each frame's exposure interval and the
//! grabber stage of its trace. Sources:
//! - `pattern`: a test pattern, a closed-form function of the frame sequence and the pixel
//!   position, so any subscriber can check every byte it receives ([`TestPattern::verify`]);
//!   like a camera's built-in test image, it exercises the whole path without optics;
//! - `files`: a directory of PNG or PGM images ([`ImageSequence`]), e.g. real footage, so the
//!   pipeline runs on images no renderer of ours made;
//! - `sim`: the simulated camera, which renders each frame from the cell's ground truth over its
//!   exposure ([`render`]), kept in a bounded ring of recent truth ([`sim::TruthRing`]).

pub mod render;
pub mod sim;

use std::path::{Path, PathBuf};

use shared_types::camera::CameraIntrinsics;
use shared_types::messages::{FrameHeader, PixelFormat, Stage, Trace};

/// A moving test pattern: the byte at column x, row y of frame n is
/// `(x + 3·y + 7·n) mod 251 + (x·y) mod 5`, which changes every frame, every row and every
/// column, and never repeats with a period of 256, so shifted, torn or stale pixels are caught.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TestPattern {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
}

/// Where a received frame differs from the test pattern.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PatternMismatch {
    /// The frame has another size than the pattern.
    #[error(
        "frame {sequence} is {width}×{height}, the pattern is {expected_width}×{expected_height}"
    )]
    Size {
        /// Frame sequence number.
        sequence: u64,
        /// Received width.
        width: u32,
        /// Received height.
        height: u32,
        /// Pattern width.
        expected_width: u32,
        /// Pattern height.
        expected_height: u32,
    },
    /// A pixel has the wrong value.
    #[error("frame {sequence}: pixel ({x}, {y}) is {found}, the pattern has {expected}")]
    Pixel {
        /// Frame sequence number.
        sequence: u64,
        /// Column.
        x: u32,
        /// Row.
        y: u32,
        /// Received value.
        found: u8,
        /// Pattern value.
        expected: u8,
    },
}

impl TestPattern {
    /// The pattern's value at column `x`, row `y` of frame `sequence`.
    pub fn value(sequence: u64, x: u32, y: u32) -> u8 {
        let ramp = (x as u64 + 3 * y as u64 + 7 * sequence) % 251;
        let texture = (x as u64 * y as u64) % 5;
        (ramp + texture) as u8
    }

    /// Writes frame `sequence` into `pixels`, rows `stride` bytes apart.
    pub fn render(&self, sequence: u64, stride: usize, pixels: &mut [u8]) {
        for (y, row) in pixels.chunks_exact_mut(stride).enumerate() {
            for (x, pixel) in row[..self.width as usize].iter_mut().enumerate() {
                *pixel = Self::value(sequence, x as u32, y as u32);
            }
        }
    }

    /// Checks every pixel of a received frame against the pattern.
    pub fn verify(&self, header: &FrameHeader, pixels: &[u8]) -> Result<(), PatternMismatch> {
        if header.width != self.width || header.height != self.height {
            return Err(PatternMismatch::Size {
                sequence: header.sequence,
                width: header.width,
                height: header.height,
                expected_width: self.width,
                expected_height: self.height,
            });
        }
        let stride = header.stride_bytes as usize;
        for (y, row) in pixels.chunks_exact(stride).enumerate() {
            for (x, &found) in row[..self.width as usize].iter().enumerate() {
                let expected = Self::value(header.sequence, x as u32, y as u32);
                if found != expected {
                    return Err(PatternMismatch::Pixel {
                        sequence: header.sequence,
                        x: x as u32,
                        y: y as u32,
                        found,
                        expected,
                    });
                }
            }
        }
        Ok(())
    }
}

/// A grey image held in memory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GreyImage {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Row-major pixels, rows packed (`width` bytes each).
    pub pixels: Vec<u8>,
}

/// Images read from a directory: every `.png`, `.pgm` or `.pnm` file, in file-name order,
/// converted to 8-bit grey. They are all decoded at start, so no disk access or decoding delays
/// a frame once streaming begins.
#[derive(Debug, Clone)]
pub struct ImageSequence {
    images: Vec<GreyImage>,
}

/// A directory of images could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ImageSequenceError {
    /// The directory could not be listed.
    #[error("cannot list {dir}: {source}")]
    List {
        /// The directory.
        dir: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The directory holds no PNG or PGM file.
    #[error("{dir} holds no .png, .pgm or .pnm image")]
    Empty {
        /// The directory.
        dir: PathBuf,
    },
    /// A file could not be decoded.
    #[error("cannot decode {path}: {source}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// Why.
        source: image::ImageError,
    },
}

impl ImageSequence {
    /// Decodes every image of `dir`.
    pub fn load(dir: &Path) -> Result<Self, ImageSequenceError> {
        let list = |source| ImageSequenceError::List {
            dir: dir.to_owned(),
            source,
        };
        let mut paths = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(list)? {
            let path = entry.map_err(list)?.path();
            let extension = path
                .extension()
                .and_then(|e| e.to_str())
                .map(str::to_lowercase);
            if matches!(extension.as_deref(), Some("png" | "pgm" | "pnm")) {
                paths.push(path);
            }
        }
        if paths.is_empty() {
            return Err(ImageSequenceError::Empty {
                dir: dir.to_owned(),
            });
        }
        paths.sort();
        let images = paths
            .into_iter()
            .map(|path| {
                let grey = image::open(&path)
                    .map_err(|source| ImageSequenceError::Decode { path, source })?
                    .into_luma8();
                Ok(GreyImage {
                    width: grey.width(),
                    height: grey.height(),
                    pixels: grey.into_raw(),
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(Self { images })
    }

    /// How many images there are.
    pub fn len(&self) -> usize {
        self.images.len()
    }

    /// Whether there are none (never, once loaded).
    pub fn is_empty(&self) -> bool {
        self.images.is_empty()
    }

    /// The image shown as frame `sequence`; the sequence loops over the images.
    pub fn image(&self, sequence: u64) -> &GreyImage {
        &self.images[(sequence % self.images.len() as u64) as usize]
    }

    /// The largest image (bytes), to size the shared memory.
    pub fn max_image_bytes(&self) -> usize {
        self.images
            .iter()
            .map(|i| i.pixels.len())
            .max()
            .unwrap_or(0)
    }
}

/// Paces the frames of a source at the camera's rate and fills their headers.
///
/// Frame n's exposure starts at `start + n·period`; the grabber publishes it once the exposure
/// has ended (at `exposure_end`), as a camera delivers a frame after reading it out.
#[derive(Debug, Clone)]
pub struct FrameClock {
    source_start_nanos: u64,
    period_nanos: u64,
    exposure_nanos: u64,
}

impl FrameClock {
    /// A clock for `camera` whose first exposure starts at `source_start_nanos`.
    pub fn new(camera: CameraIntrinsics, source_start_nanos: u64) -> Self {
        Self {
            source_start_nanos,
            period_nanos: camera.frame_period_nanos(),
            exposure_nanos: (camera.exposure_secs * 1e9).round() as u64,
        }
    }

    /// When frame `sequence` has been exposed and may be published (CLOCK_MONOTONIC, ns).
    pub fn ready_at_nanos(&self, sequence: u64) -> u64 {
        self.source_start_nanos + sequence * self.period_nanos + self.exposure_nanos
    }

    /// The header of frame `sequence`, a `width`×`height` 8-bit grey image with packed rows,
    /// its trace stamped with the exposure end; the publisher stamps the emission.
    pub fn header(&self, sequence: u64, width: u32, height: u32) -> FrameHeader {
        let exposure_start_nanos = self.source_start_nanos + sequence * self.period_nanos;
        let exposure_end_nanos = exposure_start_nanos + self.exposure_nanos;
        let mut trace = Trace {
            exposure_end_nanos,
            ..Trace::default()
        };
        trace.mark_received(Stage::Grabber, exposure_end_nanos);
        FrameHeader {
            sequence,
            exposure_start_nanos,
            exposure_end_nanos,
            source_start_nanos: self.source_start_nanos,
            width,
            height,
            stride_bytes: width,
            pixel_format: PixelFormat::Mono8 as u32,
            source_id: 0,
            reserved: 0,
            trace,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(pattern: &TestPattern, sequence: u64) -> FrameHeader {
        FrameHeader {
            sequence,
            width: pattern.width,
            height: pattern.height,
            stride_bytes: pattern.width + 3,
            ..FrameHeader::default()
        }
    }

    #[test]
    fn rendered_pattern_verifies_and_every_corruption_is_caught() {
        let pattern = TestPattern {
            width: 37,
            height: 11,
        };
        let stride = 40;
        let mut pixels = vec![0u8; stride * 11];
        pattern.render(5, stride, &mut pixels);
        assert_eq!(pattern.verify(&header(&pattern, 5), &pixels), Ok(()));
        // Announced as another frame: every frame differs from its neighbours.
        assert!(pattern.verify(&header(&pattern, 6), &pixels).is_err());
        // One flipped bit anywhere in the image.
        pixels[stride * 7 + 20] ^= 1;
        assert_eq!(
            pattern.verify(&header(&pattern, 5), &pixels),
            Err(PatternMismatch::Pixel {
                sequence: 5,
                x: 20,
                y: 7,
                found: TestPattern::value(5, 20, 7) ^ 1,
                expected: TestPattern::value(5, 20, 7),
            })
        );
    }

    #[test]
    fn pattern_shifted_by_a_row_or_a_column_does_not_verify() {
        // A torn or misaligned copy must not pass: the pattern has no short period.
        for (dx, dy) in [(1u32, 0u32), (0, 1), (256, 0)] {
            let differs = (0..64)
                .any(|x| TestPattern::value(3, x, 2) != TestPattern::value(3, x + dx, 2 + dy));
            assert!(differs, "shift ({dx}, {dy}) is invisible");
        }
    }

    fn scratch_dir(test: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("grabber-{test}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn image_directory_is_read_in_name_order_as_grey() {
        let dir = scratch_dir("order");
        // A binary PGM written by hand: header, then rows of bytes.
        let mut pgm = b"P5\n3 2\n255\n".to_vec();
        pgm.extend_from_slice(&[10, 20, 30, 40, 50, 60]);
        std::fs::write(dir.join("b.pgm"), &pgm).unwrap();
        let png = image::GrayImage::from_raw(2, 2, vec![1, 2, 3, 4]).unwrap();
        png.save(dir.join("a.png")).unwrap();
        std::fs::write(dir.join("notes.txt"), "not an image").unwrap();

        let sut = ImageSequence::load(&dir).unwrap();
        assert_eq!(sut.len(), 2);
        assert_eq!(
            sut.image(0),
            &GreyImage {
                width: 2,
                height: 2,
                pixels: vec![1, 2, 3, 4]
            }
        );
        assert_eq!(sut.image(1).pixels, vec![10, 20, 30, 40, 50, 60]);
        assert_eq!((sut.image(1).width, sut.image(1).height), (3, 2));
        assert_eq!(sut.image(2), sut.image(0), "the sequence loops");
        assert_eq!(sut.max_image_bytes(), 6);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_broken_image_is_named_and_an_empty_directory_refused() {
        let dir = scratch_dir("broken");
        assert!(matches!(
            ImageSequence::load(&dir),
            Err(ImageSequenceError::Empty { .. })
        ));
        std::fs::write(dir.join("torn.pgm"), b"P5\n64 64\n255\n\x01\x02").unwrap();
        let error = ImageSequence::load(&dir).unwrap_err();
        assert!(error.to_string().contains("torn.pgm"), "{error}");
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(matches!(
            ImageSequence::load(&dir),
            Err(ImageSequenceError::List { .. })
        ));
    }

    #[test]
    fn frame_clock_spaces_exposures_by_the_frame_period() {
        let camera = CameraIntrinsics::default();
        let clock = FrameClock::new(camera, 1_000);
        let first = clock.header(0, camera.width_px, camera.height_px);
        let second = clock.header(1, camera.width_px, camera.height_px);
        assert_eq!(first.exposure_start_nanos, 1_000);
        assert_eq!(
            second.exposure_start_nanos - first.exposure_start_nanos,
            camera.frame_period_nanos()
        );
        assert_eq!(
            first.exposure_end_nanos - first.exposure_start_nanos,
            2_000_000
        );
        assert_eq!(clock.ready_at_nanos(1), second.exposure_end_nanos);
        assert_eq!(first.validate(camera.frame_bytes()), Ok(PixelFormat::Mono8));
        assert_eq!(first.trace.exposure_end_nanos, first.exposure_end_nanos);
    }
}
