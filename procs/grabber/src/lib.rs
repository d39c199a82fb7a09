//! The frame grabber: takes images from a source and publishes them as camera frames on the bus.
//!
//! It publishes `camera/frames` (a [`FrameHeader`] over the pixels, written straight into the
//! loaned shared memory) at the camera's rate, stamping each frame's exposure interval and the
//! grabber stage of its trace. Sources:
//! - `pattern`: a test pattern, a closed-form function of the frame sequence and the pixel
//!   position, so any subscriber can check every byte it receives ([`TestPattern::verify`]);
//!   like a camera's built-in test image, it exercises the whole path without optics.
//!
//! The simulated camera (`sim`) and a directory of images (`files`) are the cell's sources.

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

/// Paces the frames of a source at the camera's rate and fills their headers.
///
/// Frame n's exposure starts at `start + n·period`; the grabber publishes it once the exposure
/// has ended (at `exposure_end`), as a camera delivers a frame after reading it out.
#[derive(Debug, Clone)]
pub struct FrameClock {
    camera: CameraIntrinsics,
    source_start_nanos: u64,
    period_nanos: u64,
    exposure_nanos: u64,
}

impl FrameClock {
    /// A clock for `camera` whose first exposure starts at `source_start_nanos`.
    pub fn new(camera: CameraIntrinsics, source_start_nanos: u64) -> Self {
        Self {
            camera,
            source_start_nanos,
            period_nanos: camera.frame_period_nanos(),
            exposure_nanos: (camera.exposure_secs * 1e9).round() as u64,
        }
    }

    /// When frame `sequence` has been exposed and may be published (CLOCK_MONOTONIC, ns).
    pub fn ready_at_nanos(&self, sequence: u64) -> u64 {
        self.source_start_nanos + sequence * self.period_nanos + self.exposure_nanos
    }

    /// The header of frame `sequence` (packed rows, 8-bit grey), its trace stamped with the
    /// exposure end; the publisher stamps the emission.
    pub fn header(&self, sequence: u64) -> FrameHeader {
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
            width: self.camera.width_px,
            height: self.camera.height_px,
            stride_bytes: self.camera.width_px,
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

    #[test]
    fn frame_clock_spaces_exposures_by_the_frame_period() {
        let camera = CameraIntrinsics::default();
        let clock = FrameClock::new(camera, 1_000);
        let first = clock.header(0);
        let second = clock.header(1);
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
