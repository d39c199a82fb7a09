//! The pinhole camera every process agrees on: intrinsics, projection, and the ball's apparent
//! radius.
//!
//! Pixel convention: `(0, 0)` is the centre of the top-left pixel, x right, y down. The camera
//! frame is OpenCV's: x right, y down, z along the optical axis. Normalised image coordinates
//! `s = [X, Y]` are those of eq. 7 of the paper: `p_o^c = z^c·[X, Y, 1]ᵀ`.

use nalgebra::{Point2, Point3, Vector2};
use serde::Deserialize;

/// Pinhole intrinsics and image size (no lens distortion: the frames are rectified).
///
/// The defaults reproduce the paper's set-up (VIII-A): a 512×368 grey image at 140 fps in which the
/// 8.5 cm ball 5–6 m away has a radius of 10–14 px. With `r = f·R/Z`, `f = 1550 px` gives
/// 13.2 px at 5 m and 11.0 px at 6 m.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraIntrinsics {
    /// Image width (px).
    pub width_px: u32,
    /// Image height (px).
    pub height_px: u32,
    /// Focal length along x (px).
    pub focal_x_px: f64,
    /// Focal length along y (px).
    pub focal_y_px: f64,
    /// Principal point, x (px).
    pub principal_x_px: f64,
    /// Principal point, y (px).
    pub principal_y_px: f64,
    /// Frame rate (frames per second).
    pub frame_rate_hz: f64,
    /// Exposure time of one frame (s).
    pub exposure_secs: f64,
}

impl Default for CameraIntrinsics {
    fn default() -> Self {
        Self {
            width_px: 512,
            height_px: 368,
            focal_x_px: 1550.0,
            focal_y_px: 1550.0,
            principal_x_px: 255.5,
            principal_y_px: 183.5,
            frame_rate_hz: 140.0,
            exposure_secs: 0.002,
        }
    }
}

impl CameraIntrinsics {
    /// Normalised image coordinates `s = [(x − c_x)/f_x, (y − c_y)/f_y]` of a pixel.
    pub fn normalise(&self, pixel: Point2<f64>) -> Vector2<f64> {
        Vector2::new(
            (pixel.x - self.principal_x_px) / self.focal_x_px,
            (pixel.y - self.principal_y_px) / self.focal_y_px,
        )
    }

    /// The pixel of normalised image coordinates `s`.
    pub fn to_pixel(&self, s: Vector2<f64>) -> Point2<f64> {
        Point2::new(
            self.principal_x_px + self.focal_x_px * s.x,
            self.principal_y_px + self.focal_y_px * s.y,
        )
    }

    /// The pixel at which a point in the camera frame projects, or `None` behind the camera.
    pub fn project(&self, point_in_camera: &Point3<f64>) -> Option<Point2<f64>> {
        (point_in_camera.z > 0.0).then(|| {
            self.to_pixel(Vector2::new(
                point_in_camera.x / point_in_camera.z,
                point_in_camera.y / point_in_camera.z,
            ))
        })
    }

    /// Apparent radius (px) of a sphere of `radius_m` whose centre lies `depth_m` in front of the
    /// camera, near the optical axis: `r = f·R/Z` (the paper's "detected radius carries depth").
    pub fn apparent_radius_px(&self, radius_m: f64, depth_m: f64) -> f64 {
        self.focal_x_px * radius_m / depth_m
    }

    /// Depth (m) of a sphere of `radius_m` that appears with `radius_px`: `Z = f·R/r`.
    pub fn depth_from_radius(&self, radius_m: f64, radius_px: f64) -> f64 {
        self.focal_x_px * radius_m / radius_px
    }

    /// The frame period (ns).
    pub fn frame_period_nanos(&self) -> u64 {
        (1e9 / self.frame_rate_hz).round() as u64
    }

    /// Bytes of one 8-bit grey frame with rows packed (`stride = width`).
    pub fn frame_bytes(&self) -> usize {
        self.width_px as usize * self.height_px as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn default_camera_sees_the_papers_ball_at_10_to_14_px_from_5_to_6_m() {
        let camera = CameraIntrinsics::default();
        let ball_radius_m = 0.085 / 2.0;
        let near = camera.apparent_radius_px(ball_radius_m, 5.0);
        let far = camera.apparent_radius_px(ball_radius_m, 6.0);
        assert!((10.0..=14.0).contains(&near), "{near}");
        assert!((10.0..=14.0).contains(&far), "{far}");
        assert_relative_eq!(
            camera.depth_from_radius(ball_radius_m, near),
            5.0,
            epsilon = 1e-12
        );
    }

    #[test]
    fn projection_inverts_normalisation() {
        let camera = CameraIntrinsics::default();
        let point = Point3::new(0.3, -0.2, 4.0);
        let pixel = camera.project(&point).unwrap();
        let s = camera.normalise(pixel);
        assert_relative_eq!(s.x, 0.3 / 4.0, epsilon = 1e-15);
        assert_relative_eq!(s.y, -0.2 / 4.0, epsilon = 1e-15);
        // The optical axis pierces the centre of the image.
        let centre = camera.project(&Point3::new(0.0, 0.0, 2.0)).unwrap();
        assert_relative_eq!(centre.x, (camera.width_px as f64 - 1.0) / 2.0);
        assert_relative_eq!(centre.y, (camera.height_px as f64 - 1.0) / 2.0);
        assert!(camera.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn frame_period_is_the_inverse_rate() {
        let camera = CameraIntrinsics::default();
        assert_eq!(camera.frame_period_nanos(), 7_142_857);
        assert_eq!(camera.frame_bytes(), 512 * 368);
    }
}
