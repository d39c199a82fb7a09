//! Synthetic throws for the estimator's tests and benches, made from ground truth.
//!
//! The ball follows the estimator's own models (eq. 12–13 for flying and bouncing throws, the
//! timed parabola of V-D for rolling ones); the camera runs the paper's initial baseline (50 cm
//! along y in 0.5 s, then holds) and points at where the ball was 20 ms earlier, as a tracking
//! loop that lags. Its image is the pinhole projection plus Gaussian noise in pixels, with
//! optional gross outliers.
#![allow(dead_code)] // each test binary uses its own part of the generator

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use shared_types::camera::CameraIntrinsics;
use shared_types::flight::{BallState, BallisticModel, FlightConfig};

use estimator::Measurement;

/// The kinds of throw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Flying,
    Bouncing,
    Rolling,
}

/// The goal: the catch plane and the rolling goal line of the default configuration.
pub const GOAL_X_M: f64 = 0.8;
pub const FRAME_RATE_HZ: f64 = 140.0;

/// A rolling ball's truth: `x(t) = x₀ + ẋ₀·t + ½·ẍ·t²`, `y = a + b·x + c·x²`.
#[derive(Debug, Clone, Copy)]
pub struct RollingTruth {
    pub x0: f64,
    pub vx: f64,
    pub ax: f64,
    pub path: [f64; 3],
    pub height_m: f64,
}

impl RollingTruth {
    pub fn position(&self, t: f64) -> Point3<f64> {
        let x = self.x0 + self.vx * t + 0.5 * self.ax * t * t;
        let y = self.path[0] + self.path[1] * x + self.path[2] * x * x;
        Point3::new(x, y, self.height_m)
    }
}

/// A throw's ground truth.
#[derive(Debug, Clone, Copy)]
pub enum Truth {
    Flight {
        p0: Point3<f64>,
        v0: Vector3<f64>,
        spin: Vector3<f64>,
    },
    Rolling(RollingTruth),
}

/// One synthetic throw.
pub struct Throw {
    pub kind: Kind,
    pub truth: Truth,
    /// When the true ball crosses `x = GOAL_X_M`.
    pub catch_secs: f64,
    pub model: BallisticModel,
}

impl Throw {
    pub fn position(&self, t: f64) -> Point3<f64> {
        match self.truth {
            Truth::Flight { p0, v0, spin } => {
                self.model
                    .state_at(&BallState::launch_spinning(p0, v0, spin), t)
                    .unwrap()
                    .position
            }
            Truth::Rolling(r) => r.position(t),
        }
    }

    pub fn bounces_before_catch(&self) -> u32 {
        match self.truth {
            Truth::Flight { p0, v0, spin } => {
                self.model
                    .state_at(&BallState::launch_spinning(p0, v0, spin), self.catch_secs)
                    .unwrap()
                    .bounces
            }
            Truth::Rolling(_) => 0,
        }
    }
}

pub fn model() -> BallisticModel {
    BallisticModel::new(&FlightConfig::default()).unwrap()
}

/// The drag-and-bounce launch velocity that takes the ball from `p0` to `target` in `secs`
/// (shooting: correct the launch by the miss until it vanishes).
pub fn aim(
    model: &BallisticModel,
    p0: Point3<f64>,
    target: Point3<f64>,
    secs: f64,
) -> Vector3<f64> {
    let g = model.gravity();
    let mut v0 = (target - p0 - g * (0.5 * secs * secs)) / secs;
    for _ in 0..60 {
        let reached = model
            .state_at(&BallState::launch(p0, v0), secs)
            .unwrap()
            .position;
        let miss = target - reached;
        if miss.norm() < 1e-10 {
            break;
        }
        v0 += miss / secs;
    }
    v0
}

/// The first time the flight crosses `x = GOAL_X_M`, bisected on the truth.
fn flight_catch(model: &BallisticModel, launch: &BallState) -> f64 {
    let at = |t: f64| model.state_at(launch, t).unwrap().position.x;
    let mut high = 0.0;
    while at(high) > GOAL_X_M {
        high += 0.01;
    }
    let mut low = high - 0.01;
    for _ in 0..60 {
        let mid = 0.5 * (low + high);
        if at(mid) > GOAL_X_M {
            low = mid;
        } else {
            high = mid;
        }
    }
    high
}

/// A flying throw of `seed` with the backspin `backspin_rad_s` about the horizontal axis across
/// it, which lifts it (the spin lift of the estimator's model).
pub fn spinning(seed: u64, backspin_rad_s: f64) -> Throw {
    let mut throw = throw(Kind::Flying, seed);
    let Truth::Flight { p0, v0, .. } = throw.truth else {
        unreachable!("a flying throw has a flight truth")
    };
    let across = v0.cross(&Vector3::z()).normalize();
    let spin = across * backspin_rad_s;
    throw.truth = Truth::Flight { p0, v0, spin };
    throw.catch_secs = flight_catch(&throw.model, &BallState::launch_spinning(p0, v0, spin));
    throw
}

/// A bouncing throw of `seed` whose floor bounces unlike the estimator's model: gains
/// (0.62, 0.35, −0.66) and offset (0.15, −0.05, 0.3) m/s instead of the model's
/// (0.546, 0.520, −0.791) and zero, a ball leaving the floor some 0.3 m/s off.
pub fn bouncing_off_model(seed: u64) -> Throw {
    let mut throw = throw(Kind::Bouncing, seed);
    throw.model = BallisticModel::new(&FlightConfig {
        bounce_gain: [0.62, 0.35, -0.66],
        bounce_offset_mps: [0.15, -0.05, 0.3],
        ..FlightConfig::default()
    })
    .unwrap();
    let Truth::Flight { p0, v0, .. } = throw.truth else {
        unreachable!("a bouncing throw has a flight truth")
    };
    throw.catch_secs = flight_catch(&throw.model, &BallState::launch(p0, v0));
    throw
}

/// A seeded throw of `kind`, in the ranges of the simulated cell's default scenario.
pub fn throw(kind: Kind, seed: u64) -> Throw {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let model = model();
    let x0 = rng.random_range(6.0..7.0);
    let y0 = rng.random_range(-0.5..0.5);
    match kind {
        Kind::Flying => {
            let p0 = Point3::new(x0, y0, rng.random_range(1.6..2.0));
            let target = Point3::new(
                GOAL_X_M,
                rng.random_range(-0.4..0.4),
                rng.random_range(0.7..1.3),
            );
            let v0 = aim(&model, p0, target, rng.random_range(0.9..1.1));
            let catch_secs = flight_catch(&model, &BallState::launch(p0, v0));
            Throw {
                kind,
                truth: Truth::Flight {
                    p0,
                    v0,
                    spin: Vector3::zeros(),
                },
                catch_secs,
                model,
            }
        }
        Kind::Bouncing => {
            let p0 = Point3::new(x0, y0, rng.random_range(1.2..1.8));
            let fraction = rng.random_range(0.65..0.8);
            let yt = rng.random_range(-0.4..0.4);
            // Aim at a point just above the floor; the ball bounces there.
            let bounce = Point3::new(
                x0 + fraction * (GOAL_X_M - x0),
                y0 + fraction * (yt - y0),
                model.contact_height_m() + 1e-3,
            );
            let v0 = aim(&model, p0, bounce, rng.random_range(0.6..0.75));
            let catch_secs = flight_catch(&model, &BallState::launch(p0, v0));
            Throw {
                kind,
                truth: Truth::Flight {
                    p0,
                    v0,
                    spin: Vector3::zeros(),
                },
                catch_secs,
                model,
            }
        }
        Kind::Rolling => {
            let arrival = rng.random_range(1.3..1.8);
            // Rolling resistance of about 0.03·g.
            let ax = rng.random_range(0.2..0.4);
            let vx = (GOAL_X_M - x0 - 0.5 * ax * arrival * arrival) / arrival;
            let yt = rng.random_range(-0.5..0.5);
            // A path bent by spin: y(x₀) = y₀, y(goal) = yt, with a random bow.
            let c = rng.random_range(-0.02..0.02);
            let b = (yt - y0) / (GOAL_X_M - x0) - c * (GOAL_X_M + x0);
            let a = y0 - b * x0 - c * x0 * x0;
            let truth = RollingTruth {
                x0,
                vx,
                ax,
                path: [a, b, c],
                height_m: model.contact_height_m(),
            };
            Throw {
                kind,
                truth: Truth::Rolling(truth),
                catch_secs: arrival,
                model,
            }
        }
    }
}

/// Camera centre at `t`: the baseline from y = −0.25 m to +0.25 m in 0.5 s, then still.
pub fn camera_centre(t: f64) -> Point3<f64> {
    let s = (t / 0.5).clamp(0.0, 1.0);
    Point3::new(0.2, -0.25 + 0.5 * s, 1.1)
}

/// A camera at `centre` whose optical axis points at `target`, image y down (OpenCV), the
/// world's z up in the image.
pub fn look_at(centre: Point3<f64>, target: Point3<f64>) -> Isometry3<f64> {
    let z = (target - centre).normalize();
    let x = z.cross(&Vector3::z()).normalize();
    let y = z.cross(&x);
    let rotation = Rotation3::from_basis_unchecked(&[x, y, z]);
    Isometry3::from_parts(
        Translation3::from(centre.coords),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

/// Image noise and outliers.
#[derive(Debug, Clone, Copy)]
pub struct Noise {
    pub sigma_px: f64,
    /// Fraction of measurements displaced by 5–30 px in a random direction.
    pub outlier_fraction: f64,
}

/// Measurements of `throw` at 140 fps from t = 0 until `until_secs`; also which are outliers.
pub fn measurements(
    throw: &Throw,
    until_secs: f64,
    noise: Noise,
    seed: u64,
) -> (Vec<Measurement>, Vec<bool>) {
    let camera = CameraIntrinsics::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let pixel_noise = Normal::new(0.0, noise.sigma_px.max(1e-300)).unwrap();
    let mut out = Vec::new();
    let mut outliers = Vec::new();
    let mut k = 0;
    loop {
        let t = k as f64 / FRAME_RATE_HZ;
        if t > until_secs {
            break;
        }
        k += 1;
        let ball = throw.position(t);
        let aim_at = throw.position((t - 0.02).max(0.0));
        let world_from_camera = look_at(camera_centre(t), aim_at);
        let in_camera = world_from_camera.inverse_transform_point(&ball);
        let mut pixel = camera.project(&in_camera).unwrap();
        if noise.sigma_px > 0.0 {
            pixel.x += pixel_noise.sample(&mut rng);
            pixel.y += pixel_noise.sample(&mut rng);
        }
        let outlier = k > 1 && rng.random_bool(noise.outlier_fraction);
        if outlier {
            let angle = rng.random_range(0.0..std::f64::consts::TAU);
            let distance = rng.random_range(5.0..30.0);
            pixel.x += distance * angle.cos();
            pixel.y += distance * angle.sin();
        }
        let radius_px = camera.apparent_radius_px(0.0425, in_camera.z);
        out.push(Measurement {
            time_secs: t,
            image_xy: camera.normalise(pixel),
            radius_px: Some(radius_px),
            world_from_camera,
        });
        outliers.push(outlier);
    }
    (out, outliers)
}

/// The exact normalised image coordinates of `point` seen from `pose`.
pub fn exact_image(pose: &Isometry3<f64>, point: &Point3<f64>) -> Vector2<f64> {
    let p = pose.inverse_transform_point(point);
    Vector2::new(p.x / p.z, p.y / p.z)
}

/// The `q`-quantile (0..=1) of `values`, by the nearest rank.
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}
