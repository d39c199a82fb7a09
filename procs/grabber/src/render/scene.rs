//! What is rendered: the room, the light, the shadows ([`Scene`]), and the ground truth of one
//! instant ([`SceneSample`]).

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use shared_types::messages::{BallPhase, CellTruth};

/// The room the cell stands in (world frame, z up, m): a box that the camera is inside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Room {
    /// The wall behind the arm, at `x = min_x_m`.
    pub min_x_m: f64,
    /// The wall behind the thrower, at `x = max_x_m`.
    pub max_x_m: f64,
    /// The side walls at `y = ±half_width_m`.
    pub half_width_m: f64,
    /// Ceiling height above the floor.
    pub height_m: f64,
    /// The floor, at `z = floor_height_m`.
    pub floor_height_m: f64,
}

impl Default for Room {
    /// A 12 m × 10 m hall, 4 m high: the back wall 9 m out, behind a thrower 6–7 m away.
    fn default() -> Self {
        Self {
            min_x_m: -3.0,
            max_x_m: 9.0,
            half_width_m: 5.0,
            height_m: 4.0,
            floor_height_m: 0.0,
        }
    }
}

/// A distant light plus ambient light, as fractions of a white surface's full-scale radiance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Light {
    /// Direction towards the light, world frame (any length but zero).
    pub towards_light_in_world: Vector3<f64>,
    /// Irradiance from everywhere (fraction).
    pub ambient: f64,
    /// Irradiance from the light onto a surface facing it (fraction).
    pub direct: f64,
}

impl Default for Light {
    /// Overhead, somewhat behind the arm and to its left: the throw is lit from the front.
    fn default() -> Self {
        Self {
            towards_light_in_world: Vector3::new(-0.4, 0.3, 1.0),
            ambient: 0.35,
            direct: 0.65,
        }
    }
}

/// A shadow across the ball's path: the slab `x_min_m ≤ x ≤ x_max_m` of the world, where the
/// fraction `shadow_depth` of the direct light is blocked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShadowBand {
    /// Near edge (m).
    pub x_min_m: f64,
    /// Far edge (m).
    pub x_max_m: f64,
}

/// Everything about the rendered world that ground truth does not carry.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Seed of the painted textures and of the sensor noise.
    pub seed: u64,
    /// The room.
    pub room: Room,
    /// The light.
    pub light: Light,
    /// Albedo of the ball (the paper's ball is light against a darker hall).
    pub ball_albedo: f64,
    /// Texture contrast: 1 paints the room as designed, 0 gives every face a uniform albedo.
    pub texture_contrast: f64,
    /// Boards, posters and bars on each wall.
    pub clutter_per_wall: usize,
    /// Shadow bands across the throw.
    pub shadow_bands: Vec<ShadowBand>,
    /// Width of a shadow's penumbra (m).
    pub shadow_softness_m: f64,
    /// Digital number of a white surface facing the light under nominal illumination.
    pub full_scale_dn: f64,
    /// Size of a texel of the walls and floor (m); the ceiling's are 4× larger.
    pub texel_m: f64,
}

impl Default for Scene {
    fn default() -> Self {
        Self {
            seed: 1,
            room: Room::default(),
            light: Light::default(),
            ball_albedo: 0.85,
            texture_contrast: 1.0,
            clutter_per_wall: 14,
            shadow_bands: vec![
                ShadowBand {
                    x_min_m: 1.6,
                    x_max_m: 2.1,
                },
                ShadowBand {
                    x_min_m: 3.4,
                    x_max_m: 3.7,
                },
                ShadowBand {
                    x_min_m: 4.8,
                    x_max_m: 5.5,
                },
            ],
            shadow_softness_m: 0.08,
            full_scale_dn: 230.0,
            texel_m: 0.01,
        }
    }
}

/// The ball's ground truth at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallTruth {
    /// Centre, world frame (m).
    pub centre_in_world: Vector3<f64>,
    /// Velocity, world frame (m/s).
    pub velocity_in_world: Vector3<f64>,
    /// Radius (m).
    pub radius_m: f64,
}

/// Ground truth at one instant, as the renderer needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneSample {
    /// Time (CLOCK_MONOTONIC, ns).
    pub stamp_nanos: u64,
    /// The ball, or `None` when there is none in the scene.
    pub ball: Option<BallTruth>,
    /// The camera's pose.
    pub world_from_camera: Isometry3<f64>,
    /// Scene illumination relative to nominal.
    pub illumination: f64,
    /// Fraction of the direct light the shadow bands block.
    pub shadow_depth: f64,
    /// Sensor noise standard deviation (DN).
    pub sensor_noise_sd_dn: f64,
}

/// A [`CellTruth`] could not be turned into a [`SceneSample`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TruthError {
    /// The camera rotation quaternion is not (close to) a unit quaternion.
    #[error("truth step {step}: camera rotation quaternion has norm {norm}, not 1")]
    Rotation {
        /// The truth's step.
        step: u64,
        /// The quaternion's norm.
        norm: f64,
    },
    /// The ball phase code is unknown.
    #[error("truth step {step}: {source}")]
    Phase {
        /// The truth's step.
        step: u64,
        /// The unknown code.
        source: shared_types::messages::UnknownCode,
    },
}

impl SceneSample {
    /// The sample of one cell truth: the ball is in the scene unless its phase is `Absent`.
    pub fn from_truth(truth: &CellTruth) -> Result<Self, TruthError> {
        let [x, y, z, w] = truth.world_from_camera_rotation_xyzw;
        let q = Quaternion::new(w, x, y, z);
        let norm = q.norm();
        if (norm - 1.0).abs() >= 1e-3 || norm.is_nan() {
            return Err(TruthError::Rotation {
                step: truth.step,
                norm,
            });
        }
        let phase = BallPhase::try_from(truth.ball_phase).map_err(|source| TruthError::Phase {
            step: truth.step,
            source,
        })?;
        let ball = (phase != BallPhase::Absent).then(|| BallTruth {
            centre_in_world: Vector3::from(truth.ball_position_in_world_m),
            velocity_in_world: Vector3::from(truth.ball_velocity_in_world_mps),
            radius_m: truth.ball_radius_m,
        });
        Ok(Self {
            stamp_nanos: truth.stamp_nanos,
            ball,
            world_from_camera: Isometry3::from_parts(
                Translation3::from(Vector3::from(truth.camera_position_in_world_m)),
                UnitQuaternion::from_quaternion(q),
            ),
            illumination: truth.illumination,
            shadow_depth: truth.shadow_depth,
            sensor_noise_sd_dn: truth.sensor_noise_sd_dn,
        })
    }
}
