//! One visual measurement of the ball and the geometry of its optical ray (paper eq. 7, 8, 11).

use nalgebra::{Isometry3, Point3, Vector2, Vector3};

/// The ball seen once: where in the image, when, and from where.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Exposure time, seconds since the throw's time origin `t₀` (its first detection).
    pub time_secs: f64,
    /// Normalised image coordinates `s = [X, Y]` of the ball's centre (eq. 7).
    pub image_xy: Vector2<f64>,
    /// Detected radius (px), if the detector gave one. The paper's estimator does not use it.
    pub radius_px: Option<f64>,
    /// Camera pose at the exposure time: `c_k` is its translation, `R_{c,k}` its rotation.
    pub world_from_camera: Isometry3<f64>,
}

/// A [`Measurement`] that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeasurementError {
    /// The time is NaN or infinite.
    #[error("measurement time {time_secs} s is not finite")]
    NotFiniteTime {
        /// The time.
        time_secs: f64,
    },
    /// The image coordinates are NaN or infinite.
    #[error("measurement at {time_secs} s: image coordinates ({x}, {y}) are not finite")]
    NotFiniteImage {
        /// The time.
        time_secs: f64,
        /// Normalised X.
        x: f64,
        /// Normalised Y.
        y: f64,
    },
    /// The camera pose holds a NaN or infinite number.
    #[error("measurement at {time_secs} s: the camera pose is not finite")]
    NotFinitePose {
        /// The time.
        time_secs: f64,
    },
    /// The radius is not a positive finite number.
    #[error("measurement at {time_secs} s: radius {radius_px} px is not a positive finite number")]
    BadRadius {
        /// The time.
        time_secs: f64,
        /// The radius.
        radius_px: f64,
    },
}

impl Measurement {
    /// Whether every number is usable, or the first that is not.
    pub fn validate(&self) -> Result<(), MeasurementError> {
        let time_secs = self.time_secs;
        if !time_secs.is_finite() {
            return Err(MeasurementError::NotFiniteTime { time_secs });
        }
        if !self.image_xy.iter().all(|v| v.is_finite()) {
            return Err(MeasurementError::NotFiniteImage {
                time_secs,
                x: self.image_xy.x,
                y: self.image_xy.y,
            });
        }
        let pose = &self.world_from_camera;
        let pose_finite = pose.translation.vector.iter().all(|v| v.is_finite())
            && pose.rotation.coords.iter().all(|v| v.is_finite());
        if !pose_finite {
            return Err(MeasurementError::NotFinitePose { time_secs });
        }
        if let Some(radius_px) = self.radius_px
            && !(radius_px.is_finite() && radius_px > 0.0)
        {
            return Err(MeasurementError::BadRadius {
                time_secs,
                radius_px,
            });
        }
        Ok(())
    }

    /// The camera centre `c_k` in the world (m).
    pub fn camera_in_world(&self) -> Point3<f64> {
        Point3::from(self.world_from_camera.translation.vector)
    }

    /// The optical ray's direction `R_{c,k}·s̃` in the world (not of unit length), so that the
    /// ray is `c_k + λ·R_{c,k}·s̃`, `λ` being the depth `z^c` of eq. 7.
    pub fn ray_in_world(&self) -> Vector3<f64> {
        self.world_from_camera.rotation * Vector3::new(self.image_xy.x, self.image_xy.y, 1.0)
    }

    /// The two planes whose intersection is the optical ray, as unit normals `n` with the ray's
    /// points `p` satisfying `nᵀ·(p − c_k) = 0` (eq. 8).
    ///
    /// In the camera frame the ray is `x^c − X·z^c = 0`, `y^c − Y·z^c = 0` (eq. 7); the normals
    /// are those two rows rotated into the world. The paper writes the same ray as the planes
    /// through it parallel to the world's y and z axes (eq. 8), which degenerate when the ray is
    /// perpendicular to x; these do not degenerate for any ray.
    pub fn ray_planes_in_world(&self) -> [Vector3<f64>; 2] {
        let rotation = &self.world_from_camera.rotation;
        let n1 = rotation * Vector3::new(1.0, 0.0, -self.image_xy.x);
        let n2 = rotation * Vector3::new(0.0, 1.0, -self.image_xy.y);
        [n1.normalize(), n2.normalize()]
    }

    /// Eq. 11 and 7: the normalised image coordinates at which `ball_in_world` projects, or
    /// `None` when it is not in front of the camera.
    pub fn project(&self, ball_in_world: &Point3<f64>) -> Option<Vector2<f64>> {
        let in_camera = self
            .world_from_camera
            .inverse_transform_point(ball_in_world);
        (in_camera.z > 0.0)
            .then(|| Vector2::new(in_camera.x / in_camera.z, in_camera.y / in_camera.z))
    }
}
