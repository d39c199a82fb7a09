//! From a camera frame on the bus to the detection published for it: the detector process's
//! whole per-frame work, as a library so that the lockstep evaluation runs the same code.

use shared_types::messages::{
    self, Detection, FrameGeometryError, FrameHeader, MAX_CIRCLES, PixelRect,
};

use crate::{
    DetectError, Detector, DetectorConfig, DetectorCreateError, GreyImage, ImageError, SearchKind,
};

/// Frame size a [`FrameDetector`] is first built for, so its buffers exist (and are locked)
/// before the first frame; a larger frame rebuilds it.
pub const INITIAL_SIZE_PX: (usize, usize) = (512, 368);

/// A frame that could not be searched.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// The header announces a geometry the pixels cannot hold.
    #[error(transparent)]
    Geometry(#[from] FrameGeometryError),
    /// The pixels do not form an image the detector can read.
    #[error(transparent)]
    Image(#[from] ImageError),
    /// The detector could not be rebuilt for a larger frame.
    #[error("rebuilding the detector for a larger frame: {0}")]
    Rebuild(#[from] DetectorCreateError),
    /// The search itself failed.
    #[error(transparent)]
    Detect(#[from] DetectError),
    /// The frame is not the size of the camera the detector is configured with.
    #[error("a {width}×{height} frame from a camera configured as {camera_width}×{camera_height}")]
    NotTheCamerasSize {
        /// The frame's width.
        width: u32,
        /// The frame's height.
        height: u32,
        /// The configured camera's width.
        camera_width: u32,
        /// The configured camera's height.
        camera_height: u32,
    },
}

/// The detector sized for the largest frame seen, keeping its track across frames of one
/// source session.
pub struct FrameDetector {
    config: DetectorConfig,
    detector: Detector,
    max_size_px: (usize, usize),
    /// Exposure end of the last frame searched, to notice a clock that went backwards.
    last_stamp_nanos: Option<u64>,
    source_start_nanos: Option<u64>,
}

impl FrameDetector {
    /// A detector with all its buffers for [`INITIAL_SIZE_PX`] frames.
    ///
    /// # Errors
    /// When the configuration does not give a usable detector.
    pub fn new(config: DetectorConfig) -> Result<Self, DetectorCreateError> {
        let (w, h) = INITIAL_SIZE_PX;
        let detector = Detector::new(config.clone(), w, h)?;
        Ok(Self {
            config,
            detector,
            max_size_px: (w, h),
            last_stamp_nanos: None,
            source_start_nanos: None,
        })
    }

    /// The detector in use.
    pub fn detector(&self) -> &Detector {
        &self.detector
    }

    /// The largest frame size the detector is built for (width, height).
    pub fn max_size_px(&self) -> (usize, usize) {
        self.max_size_px
    }

    /// Searches one frame and fills the circles, search kind and region of `out` (which already
    /// holds the frame's stamps and trace). A frame that cannot be searched leaves `out` with no
    /// circle and returns why.
    ///
    /// # Errors
    /// [`FrameError`] names what was wrong with the frame.
    pub fn detect(
        &mut self,
        header: &FrameHeader,
        pixels: &[u8],
        out: &mut Detection,
    ) -> Result<(), FrameError> {
        out.search_kind = messages::SearchKind::FullFrame as u32;
        out.circle_count = 0;
        out.search_region = PixelRect::default();
        self.search(header, pixels, out)
    }

    fn search(
        &mut self,
        header: &FrameHeader,
        pixels: &[u8],
        out: &mut Detection,
    ) -> Result<(), FrameError> {
        header.validate(pixels.len())?;
        // The pinhole's pixels are the camera's: another size would fit a wrong silhouette.
        if let Some(camera) = &self.config.camera
            && (header.width, header.height) != (camera.width_px, camera.height_px)
        {
            return Err(FrameError::NotTheCamerasSize {
                width: header.width,
                height: header.height,
                camera_width: camera.width_px,
                camera_height: camera.height_px,
            });
        }
        let (width, height) = (header.width as usize, header.height as usize);
        let image = GreyImage::new(pixels, width, height, header.stride_bytes as usize)?;
        if width > self.max_size_px.0 || height > self.max_size_px.1 {
            let size = (
                width.max(self.max_size_px.0),
                height.max(self.max_size_px.1),
            );
            self.detector = Detector::new(self.config.clone(), size.0, size.1)?;
            self.max_size_px = size;
        }
        // A restarted source starts a new time line, and a stamp that went backwards breaks
        // the old one: the old track says nothing about what follows.
        let stamp_nanos = header.exposure_end_nanos;
        if self.source_start_nanos != Some(header.source_start_nanos)
            || self.last_stamp_nanos.is_some_and(|last| stamp_nanos < last)
        {
            self.source_start_nanos = Some(header.source_start_nanos);
            self.detector.reset_track();
        }
        self.last_stamp_nanos = Some(stamp_nanos);
        let found = self.detector.detect(&image, stamp_nanos)?;
        let kind = match found.search {
            SearchKind::Window => messages::SearchKind::TrackingWindow,
            SearchKind::FullFrame | SearchKind::WindowThenFullFrame => {
                messages::SearchKind::FullFrame
            }
        };
        out.search_kind = kind as u32;
        // Image sizes come from a u32 header, so the region's bounds fit a u32.
        out.search_region = PixelRect {
            x: found.region.x0 as u32,
            y: found.region.y0 as u32,
            width: found.region.width as u32,
            height: found.region.height as u32,
        };
        let count = found.circles.len().min(MAX_CIRCLES);
        for (slot, circle) in out.circles.iter_mut().zip(&found.circles[..count]) {
            *slot = messages::Circle {
                centre_x_px: circle.x_px,
                centre_y_px: circle.y_px,
                radius_px: circle.radius_px,
                affinity: f64::from(circle.score),
            };
        }
        out.circle_count = count as u32;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `width`×`height` frame of a disc of radius 12 centred at (cx, cy), drawn with a
    /// hard edge (a pixel is inside when its centre is), rows `stride` bytes apart.
    fn disc_frame(
        width: u32,
        height: u32,
        stride: u32,
        cx: f64,
        cy: f64,
    ) -> (FrameHeader, Vec<u8>) {
        let header = FrameHeader {
            sequence: 3,
            exposure_end_nanos: 1_000,
            width,
            height,
            stride_bytes: stride,
            pixel_format: messages::PixelFormat::Mono8 as u32,
            ..FrameHeader::default()
        };
        let mut pixels = vec![40u8; header.pixel_bytes()];
        for y in 0..height as usize {
            for x in 0..width as usize {
                if (x as f64 - cx).hypot(y as f64 - cy) <= 12.0 {
                    pixels[y * stride as usize + x] = 210;
                }
            }
        }
        (header, pixels)
    }

    /// A detector for frames of any size: no camera, so circles are fitted.
    fn any_camera() -> FrameDetector {
        FrameDetector::new(DetectorConfig {
            camera: None,
            ..DetectorConfig::default()
        })
        .expect("a detector")
    }

    #[test]
    fn a_frame_larger_than_the_detector_rebuilds_it_and_is_searched() {
        let mut sut = any_camera();
        let (w, h) = (INITIAL_SIZE_PX.0 as u32 + 88, 100);
        let (header, pixels) = disc_frame(w, h, w + 8, 580.0, 50.0);
        let mut out = Detection::default();
        sut.detect(&header, &pixels, &mut out).expect("searched");
        assert_eq!(sut.max_size_px(), (w as usize, INITIAL_SIZE_PX.1));
        let best = out.best().expect("the disc");
        assert!((best.centre_x_px - 580.0).abs() < 0.5 && (best.centre_y_px - 50.0).abs() < 0.5);
        assert!((best.radius_px - 12.0).abs() < 0.5);
        assert_eq!(out.search_region.width, w);
    }

    #[test]
    fn a_frame_of_another_size_than_the_cameras_is_refused_by_name() {
        let mut sut = FrameDetector::new(DetectorConfig::default()).expect("a detector");
        let (w, h) = (INITIAL_SIZE_PX.0 as u32, INITIAL_SIZE_PX.1 as u32);
        let (header, pixels) = disc_frame(w - 2, h, w - 2, 200.0, 150.0);
        let mut out = Detection::default();
        let error = sut.detect(&header, &pixels, &mut out).unwrap_err();
        assert!(
            matches!(error, FrameError::NotTheCamerasSize { width, camera_width: 512, .. } if width == w - 2),
            "{error}"
        );
        assert!(error.to_string().contains("510×368"), "{error}");
        let (header, pixels) = disc_frame(w, h, w, 200.0, 150.0);
        sut.detect(&header, &pixels, &mut out).expect("searched");
        assert!(out.best().is_some(), "the disc is found");
    }

    #[test]
    fn a_malformed_frame_is_answered_with_no_ball_and_a_reason() {
        let mut sut = any_camera();
        let (header, pixels) = disc_frame(100, 80, 100, 50.0, 40.0);
        for bad in [
            FrameHeader {
                stride_bytes: 90,
                ..header
            },
            FrameHeader {
                pixel_format: 77,
                ..header
            },
            FrameHeader {
                height: 81,
                ..header
            },
            FrameHeader {
                width: 0,
                height: 0,
                stride_bytes: 0,
                ..header
            },
        ] {
            let mut out = Detection {
                circle_count: 3,
                ..Detection::default()
            };
            let error = sut.detect(
                &bad,
                &pixels[..bad.pixel_bytes().min(pixels.len())],
                &mut out,
            );
            assert!(error.is_err(), "{bad:?}");
            assert_eq!(out.circle_count, 0, "{bad:?}");
        }
        // The detector carries on with good frames.
        let mut out = Detection::default();
        sut.detect(&header, &pixels, &mut out).expect("searched");
        assert!(out.best().is_some(), "the disc is found");
    }
}
