//! Frames of the simulated cell with known truth, for measuring the detector: a ball at a
//! random place in view and at a distance giving a radius of 8–40 px, under one of a few
//! conditions, or no ball at all. Everything follows from one seed.
//!
//! The truth is the sphere's projected silhouette ([`silhouette`]), averaged over the exposure
//! when the ball or the camera moves.

use grabber::render::{BallTruth, FrameRequest, RenderError, Renderer, RendererCreateError};
use grabber::render::{Scene, SceneSample};
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use shared_types::camera::{CameraIntrinsics, Silhouette};

/// Radius of the simulated ball (m), the cell's default.
pub const BALL_RADIUS_M: f64 = 0.0425;
/// Smallest true radius in the image (px).
pub const RADIUS_MIN_PX: f64 = 8.0;
/// Largest true radius in the image (px).
pub const RADIUS_MAX_PX: f64 = 40.0;
/// Least gap between the silhouette and the image's border (px): "fully in view".
const BORDER_PX: f64 = 2.0;
/// Instants over the exposure at which the silhouette is averaged for the truth.
const TRUTH_INSTANTS: usize = 33;
/// Attempts at drawing a camera and ball that fit the room before giving up.
const MAX_DRAWS: usize = 1000;

/// What a frame is rendered under.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Condition {
    /// Still ball and camera, nominal light, 1 DN of noise.
    Static,
    /// The ball moving at up to 8 m/s in any direction and the camera at up to 1 m/s and
    /// 1 rad/s during the exposure.
    Blur,
    /// Sensor noise of 2–6 DN.
    Noise,
    /// Illumination 0.5–1.2 of nominal and shadow bands taking 30–80 % of the direct light.
    Light,
    /// No ball; camera, light and noise drawn as for one of the other conditions.
    Empty,
}

impl Condition {
    /// Every condition, in the order a dataset lists them.
    pub const ALL: [Condition; 5] = [
        Condition::Static,
        Condition::Blur,
        Condition::Noise,
        Condition::Light,
        Condition::Empty,
    ];

    /// The name used on the command line and in the truth file.
    pub fn name(self) -> &'static str {
        match self {
            Condition::Static => "static",
            Condition::Blur => "blur",
            Condition::Noise => "noise",
            Condition::Light => "light",
            Condition::Empty => "empty",
        }
    }
}

/// A condition name that is not one of [`Condition::ALL`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown condition {0:?}: expected static, blur, noise, light or empty")]
pub struct UnknownCondition(pub String);

impl std::str::FromStr for Condition {
    type Err = UnknownCondition;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        Condition::ALL
            .into_iter()
            .find(|c| c.name() == text.trim())
            .ok_or_else(|| UnknownCondition(text.to_owned()))
    }
}

/// The silhouette of a sphere of radius `radius_m` centred at `centre_in_camera`, or `None`
/// when the camera is inside it or it is not wholly in front of the camera: the cone of rays
/// grazing it has the half-angle θ, `sin θ = R/|c|`, about the direction of its centre `c`
/// ([`CameraIntrinsics::sphere_silhouette`]).
pub fn silhouette(
    camera: &CameraIntrinsics,
    centre_in_camera: &Vector3<f64>,
    radius_m: f64,
) -> Option<Silhouette> {
    let distance = centre_in_camera.norm();
    if distance > radius_m {
        camera.sphere_silhouette(&(centre_in_camera / distance), radius_m / distance)
    } else {
        None
    }
}

/// A ball's true place in a frame, averaged over the exposure, in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// x of the silhouette's centre.
    pub centre_x_px: f64,
    /// y of the silhouette's centre.
    pub centre_y_px: f64,
    /// The silhouette's mean radius.
    pub radius_px: f64,
    /// How far the silhouette's centre moves over the exposure.
    pub blur_px: f64,
}

/// One rendered frame and what is in it.
#[derive(Debug, Clone)]
pub struct Frame {
    /// The ball, or `None` for a ball-free frame.
    pub truth: Option<Truth>,
    /// Packed 8-bit grey pixels, `camera.width_px` per row.
    pub pixels: Vec<u8>,
}

/// A frame could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    /// The renderer refused the scene.
    #[error("rendering frame {sequence}: {source}")]
    Render {
        /// The frame's sequence number.
        sequence: u64,
        /// Why.
        source: RenderError,
    },
    /// No camera pose and ball place fitting the room were drawn in [`MAX_DRAWS`] attempts.
    #[error("frame {sequence}: no ball place in view inside the room after {MAX_DRAWS} draws")]
    NoPlacement {
        /// The frame's sequence number.
        sequence: u64,
    },
}

/// SplitMix64: a small, fast generator whose stream is fixed by its seed, so a dataset is
/// reproducible from its seed alone.
#[derive(Debug, Clone)]
struct SplitMix(u64);

impl SplitMix {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[lo, hi)`.
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        let unit = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * unit
    }

    /// A uniformly distributed unit vector.
    fn direction(&mut self) -> Vector3<f64> {
        let z = self.uniform(-1.0, 1.0);
        let angle = self.uniform(0.0, std::f64::consts::TAU);
        let s = (1.0 - z * z).sqrt();
        Vector3::new(s * angle.cos(), s * angle.sin(), z)
    }
}

/// Camera, ball and light of one frame, before rendering.
struct Draw {
    samples: [SceneSample; 2],
}

/// Renders frames of the cell with their truth, one after another, from a seed.
pub struct Generator {
    renderer: Renderer,
    rng: SplitMix,
    sequence: u64,
}

impl Generator {
    /// A generator for the default camera and a scene painted from `seed`.
    pub fn new(seed: u64) -> Result<Self, RendererCreateError> {
        let scene = Scene {
            seed,
            ..Scene::default()
        };
        Ok(Self {
            renderer: Renderer::new(CameraIntrinsics::default(), scene)?,
            rng: SplitMix(seed ^ 0x05EE_DDA7_A5E7),
            sequence: 0,
        })
    }

    /// The camera frames are rendered for.
    pub fn camera(&self) -> &CameraIntrinsics {
        self.renderer.camera()
    }

    /// Renders the next frame under `condition`.
    pub fn frame(&mut self, condition: Condition) -> Result<Frame, FrameError> {
        let sequence = self.sequence;
        self.sequence += 1;
        let draw = (0..MAX_DRAWS)
            .find_map(|_| self.draw(condition))
            .ok_or(FrameError::NoPlacement { sequence })?;
        let camera = *self.renderer.camera();
        let truth = truth_over_exposure(&camera, &draw.samples);
        let mut pixels = vec![0u8; camera.frame_bytes()];
        let request = FrameRequest {
            sequence,
            exposure_start_nanos: draw.samples[0].stamp_nanos,
            exposure_end_nanos: draw.samples[1].stamp_nanos,
        };
        self.renderer
            .render(
                &request,
                &draw.samples,
                camera.width_px as usize,
                &mut pixels,
            )
            .map_err(|source| FrameError::Render { sequence, source })?;
        Ok(Frame { truth, pixels })
    }

    /// One attempt at a camera pose and ball place under `condition`: `None` when the ball
    /// would leave the room or the view.
    fn draw(&mut self, condition: Condition) -> Option<Draw> {
        let camera = *self.renderer.camera();
        let rng = &mut self.rng;
        // Empty frames look like any of the others, without the ball.
        let looks_like = match condition {
            Condition::Empty => Condition::ALL[(rng.next_u64() % 4) as usize],
            other => other,
        };
        let (illumination, shadow_depth, noise_sd_dn) = match looks_like {
            Condition::Noise => (1.0, 0.0, rng.uniform(2.0, 6.0)),
            Condition::Light => (rng.uniform(0.5, 1.2), rng.uniform(0.3, 0.8), 1.0),
            _ => (1.0, 0.0, 1.0),
        };
        // A camera in front of the arm's base looking towards the thrower (+x), turned a
        // little: camera z along world x, camera x along −y, camera y along −z.
        let position = Vector3::new(
            rng.uniform(-2.5, -1.5),
            rng.uniform(-0.5, 0.5),
            rng.uniform(0.8, 1.6),
        );
        let looking_forward = Rotation3::from_basis_unchecked(&[
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(1.0, 0.0, 0.0),
        ]);
        let turn = Rotation3::from_euler_angles(
            rng.uniform(-0.15, 0.15),
            rng.uniform(-0.2, 0.05),
            rng.uniform(-0.25, 0.25),
        );
        let world_from_camera = Isometry3::from_parts(
            Translation3::from(position),
            UnitQuaternion::from_rotation_matrix(&(turn * looking_forward)),
        );
        let exposure_secs = camera.exposure_secs;
        let (ball_velocity, camera_velocity, camera_rate) = if looks_like == Condition::Blur {
            (
                rng.uniform(0.0, 8.0) * rng.direction(),
                rng.uniform(0.0, 1.0) * rng.direction(),
                rng.uniform(0.0, 1.0) * rng.direction(),
            )
        } else {
            (Vector3::zeros(), Vector3::zeros(), Vector3::zeros())
        };
        let ball = if condition == Condition::Empty {
            None
        } else {
            // Depth for the radius, then a pixel for the centre; the exact silhouette decides
            // whether the ball is in view.
            let radius_px = rng.uniform(RADIUS_MIN_PX, RADIUS_MAX_PX);
            let depth_m = camera.focal_x_px * BALL_RADIUS_M / radius_px;
            let x_px = rng.uniform(0.0, f64::from(camera.width_px) - 1.0);
            let y_px = rng.uniform(0.0, f64::from(camera.height_px) - 1.0);
            let centre_in_camera = Vector3::new(
                depth_m * (x_px - camera.principal_x_px) / camera.focal_x_px,
                depth_m * (y_px - camera.principal_y_px) / camera.focal_y_px,
                depth_m,
            );
            Some(world_from_camera * nalgebra::Point3::from(centre_in_camera))
        };
        let half = 0.5 * exposure_secs;
        let mid_nanos: u64 = 1_000_000_000 + 10_000_000 * self.sequence;
        let half_nanos = (half * 1e9).round() as u64;
        let sample = |sign: f64, stamp_nanos: u64| {
            let t = sign * half;
            let rotation = UnitQuaternion::from_scaled_axis(camera_rate * t);
            SceneSample {
                stamp_nanos,
                ball: ball.map(|centre| BallTruth {
                    centre_in_world: centre.coords + ball_velocity * t,
                    velocity_in_world: ball_velocity,
                    radius_m: BALL_RADIUS_M,
                }),
                world_from_camera: Isometry3::from_parts(
                    Translation3::from(position + camera_velocity * t),
                    rotation * world_from_camera.rotation,
                ),
                illumination,
                shadow_depth,
                sensor_noise_sd_dn: noise_sd_dn,
            }
        };
        let samples = [
            sample(-1.0, mid_nanos - half_nanos),
            sample(1.0, mid_nanos + half_nanos),
        ];
        let room = self.renderer.scene().room;
        let fits = |s: &SceneSample| {
            let p = s.world_from_camera.translation.vector;
            let inside = |v: &Vector3<f64>, margin: f64| {
                v.x > room.min_x_m + margin
                    && v.x < room.max_x_m - margin
                    && v.y.abs() < room.half_width_m - margin
                    && v.z > room.floor_height_m + margin
                    && v.z < room.floor_height_m + room.height_m - margin
            };
            let ball_fits = s.ball.is_none_or(|b| {
                let in_camera = s
                    .world_from_camera
                    .inverse_transform_vector(&(b.centre_in_world - p));
                inside(&b.centre_in_world, 2.0 * BALL_RADIUS_M)
                    && silhouette(&camera, &in_camera, b.radius_m).is_some_and(|e| {
                        e.centre_x_px - e.half_width_px >= BORDER_PX
                            && e.centre_y_px - e.half_height_px >= BORDER_PX
                            && e.centre_x_px + e.half_width_px
                                <= f64::from(camera.width_px) - 1.0 - BORDER_PX
                            && e.centre_y_px + e.half_height_px
                                <= f64::from(camera.height_px) - 1.0 - BORDER_PX
                    })
            });
            inside(&p, 0.2) && ball_fits
        };
        samples.iter().all(fits).then_some(Draw { samples })
    }
}

/// The silhouette averaged over the exposure spanned by `samples` (start and end): centre and
/// radius are the means over [`TRUTH_INSTANTS`] instants, the ball moving at its constant
/// velocity and the camera along the same straight line and rotation arc as the renderer's.
fn truth_over_exposure(camera: &CameraIntrinsics, samples: &[SceneSample; 2]) -> Option<Truth> {
    let [start, end] = samples;
    let (b0, b1) = (start.ball?, end.ball?);
    let mut sum = (0.0, 0.0, 0.0);
    let mut ends = [(0.0, 0.0); 2];
    for k in 0..TRUTH_INSTANTS {
        let tau = k as f64 / (TRUTH_INSTANTS - 1) as f64;
        let centre_in_world = b0.centre_in_world.lerp(&b1.centre_in_world, tau);
        let position = start
            .world_from_camera
            .translation
            .vector
            .lerp(&end.world_from_camera.translation.vector, tau);
        let rotation = start
            .world_from_camera
            .rotation
            .slerp(&end.world_from_camera.rotation, tau);
        let in_camera = rotation.inverse_transform_vector(&(centre_in_world - position));
        let s = silhouette(camera, &in_camera, b0.radius_m)?;
        sum.0 += s.centre_x_px;
        sum.1 += s.centre_y_px;
        sum.2 += s.radius_px;
        if k == 0 {
            ends[0] = (s.centre_x_px, s.centre_y_px);
        }
        ends[1] = (s.centre_x_px, s.centre_y_px);
    }
    let n = TRUTH_INSTANTS as f64;
    Some(Truth {
        centre_x_px: sum.0 / n,
        centre_y_px: sum.1 / n,
        radius_px: sum.2 / n,
        blur_px: (ends[1].0 - ends[0].0).hypot(ends[1].1 - ends[0].1),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector2};

    /// The silhouette's boundary satisfies the cone's equation `dᵀ·(c·cᵀ − (|c|² − R²)·I)·d = 0`
    /// for the rays `d = (X, Y, 1)` through it, and a centred sphere gives a circle of
    /// radius `f·R/√(Z² − R²)`.
    #[test]
    fn silhouette_boundary_lies_on_the_tangent_cone() {
        let camera = CameraIntrinsics::default();
        let centre = Vector3::new(0.9, -0.6, 2.0);
        let radius_m = 0.0425;
        let s = silhouette(&camera, &centre, radius_m).unwrap();
        let m = centre * centre.transpose()
            - (centre.norm_squared() - radius_m.powi(2)) * Matrix3::identity();
        let e = Vector2::new(centre.x, centre.y).normalize();
        let d = centre.norm();
        let (st, ct) = (radius_m / d, (1.0 - (radius_m / d).powi(2)).sqrt());
        let (sp, cp) = (centre.xy().norm() / d, centre.z / d);
        let dd = cp * cp - st * st;
        let (a, b) = (st * ct / dd, st / dd.sqrt());
        let centre_n = Vector2::new(
            (s.centre_x_px - camera.principal_x_px) / camera.focal_x_px,
            (s.centre_y_px - camera.principal_y_px) / camera.focal_y_px,
        );
        assert!((centre_n.norm() - sp * cp / dd).abs() < 1e-12);
        for k in 0..16 {
            let t = k as f64 * std::f64::consts::TAU / 16.0;
            let p = centre_n + a * t.cos() * e + b * t.sin() * Vector2::new(-e.y, e.x);
            let ray = Vector3::new(p.x, p.y, 1.0);
            let value = ray.dot(&(m * ray)) / (ray.norm_squared() * centre.norm_squared());
            assert!(value.abs() < 1e-12, "point {k}: {value}");
        }
        let on_axis = silhouette(&camera, &Vector3::new(0.0, 0.0, 3.0), radius_m).unwrap();
        let expected = camera.focal_x_px * radius_m / (9.0 - radius_m * radius_m).sqrt();
        assert!((on_axis.radius_px - expected).abs() < 1e-9);
        assert!((on_axis.centre_x_px - camera.principal_x_px).abs() < 1e-12);
    }

    #[test]
    fn the_same_seed_renders_the_same_frames_and_truth() {
        let mut a = Generator::new(5).unwrap();
        let mut b = Generator::new(5).unwrap();
        for condition in [Condition::Blur, Condition::Empty] {
            let (fa, fb) = (a.frame(condition).unwrap(), b.frame(condition).unwrap());
            assert_eq!(fa.truth, fb.truth);
            assert!(fa.pixels == fb.pixels);
        }
    }

    #[test]
    fn condition_names_parse_back() {
        for c in Condition::ALL {
            assert_eq!(c.name().parse::<Condition>(), Ok(c));
        }
        assert!("foggy".parse::<Condition>().is_err());
    }
}
