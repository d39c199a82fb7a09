//! The pinhole camera every process agrees on: intrinsics, projection, and the ball's apparent
//! radius.
//!
//! Pixel convention: `(0, 0)` is the centre of the top-left pixel, x right, y down. The camera
//! frame is OpenCV's: x right, y down, z along the optical axis. Normalised image coordinates
//! `s = [X, Y]` are those of eq. 7 of the paper: `p_o^c = z^c·[X, Y, 1]ᵀ`.

use nalgebra::{Point2, Point3, Vector2, Vector3};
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

/// A sphere's silhouette in the image: an ellipse, in pixels
/// ([`CameraIntrinsics::sphere_silhouette`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Silhouette {
    /// x of the ellipse's centre.
    pub centre_x_px: f64,
    /// y of the ellipse's centre.
    pub centre_y_px: f64,
    /// Mean of the two semi-axes.
    pub radius_px: f64,
    /// Half the ellipse's extent along x.
    pub half_width_px: f64,
    /// Half the ellipse's extent along y.
    pub half_height_px: f64,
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

    /// The silhouette of a sphere seen within the half-angle θ (`sin θ = sin_half_angle`, the
    /// sphere's radius over its distance) about the unit direction `towards_centre` in the
    /// camera frame, or `None` when that cone of grazing rays is not wholly in front of the
    /// camera.
    ///
    /// The cone's axis makes the angle φ with the optical axis, `cos φ = c_z`. The plane
    /// `z = 1` of normalised coordinates cuts it in an ellipse whose major axis points along
    /// `e = (c_x, c_y)/|(c_x, c_y)|`; with `D = cos²φ − sin²θ`, the rays at φ ± θ reach
    /// `tan(φ ± θ)`, so the centre lies at `ρ = sin φ·cos φ / D` along `e` and the semi-axes are
    /// `a = sin θ·cos θ / D` (along `e`) and `b = sin θ / √D` (across it). In pixels the axes are
    /// `a·(f_x·e_x, f_y·e_y)` and `b·(−f_x·e_y, f_y·e_x)`; the radius reported is the mean of
    /// their lengths (which a least-squares circle through the whole contour approaches, the
    /// ellipse being within (a − b)²/(8a) px of that circle's equal-area radius), exact for a
    /// circle.
    pub fn sphere_silhouette(
        &self,
        towards_centre: &Vector3<f64>,
        sin_half_angle: f64,
    ) -> Option<Silhouette> {
        let c = towards_centre;
        let sin_theta = sin_half_angle;
        let d = c.z * c.z - sin_theta * sin_theta;
        if !(d > 0.0 && c.z > 0.0 && sin_theta < 1.0) {
            return None;
        }
        let cos_theta = (1.0 - sin_theta * sin_theta).sqrt();
        let lateral = c.x.hypot(c.y);
        let (ex, ey) = if lateral > 0.0 {
            (c.x / lateral, c.y / lateral)
        } else {
            (1.0, 0.0)
        };
        let rho = lateral * c.z / d;
        let a = sin_theta * cos_theta / d;
        let b = sin_theta / d.sqrt();
        let (fx, fy) = (self.focal_x_px, self.focal_y_px);
        let major = (a * fx * ex, a * fy * ey);
        let minor = (-b * fx * ey, b * fy * ex);
        Some(Silhouette {
            centre_x_px: self.principal_x_px + fx * rho * ex,
            centre_y_px: self.principal_y_px + fy * rho * ey,
            radius_px: 0.5 * (major.0.hypot(major.1) + minor.0.hypot(minor.1)),
            half_width_px: major.0.hypot(minor.0),
            half_height_px: major.1.hypot(minor.1),
        })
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
