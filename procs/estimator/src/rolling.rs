//! Rolling detection (paper V-D): the ball's rays meet the floor on a parabola.
//!
//! Each optical ray (eq. 8) is intersected with the plane of a rolling ball's centre,
//! `z = floor_height + d_b/2`, giving `p_int,k`. Where the rays meet the floor where a ball can
//! roll, a parabola `y = a + b·u + c·u²`, `u = x − x̄`, is fitted to the intersections by least
//! squares (the paper's three coefficients; the ball rolls along −x towards the arm, so y is a
//! function of x), and the point `p_cur,k` of the parabola closest to each `p_int,k` is found.
//!
//! The timing is "determined by the timing of the measurement on the parabolic path": the x of
//! `p_cur,k` against `t_k` is fitted with `x(t) = x₀ + ẋ₀·t + ½·ẍ·t²` (constant deceleration),
//! which places the ball on the path at any time and gives the time it crosses the goal line.
//! The fit takes the latest `timing_window_secs` of the measurements only: a released ball first
//! slides, braked by friction several times harder than the rolling resistance that follows, and
//! one deceleration through both predicts the ball at the goal line tens of milliseconds late.
//!
//! The hypothesis' residual is the RMS of `‖ŝ_k − s_k‖`, `ŝ_k` the projection of the ball placed
//! on the path *at* `t_k`. The paper projects `p_cur,k` itself, which tests the path's shape
//! only: a ball flying straight at the camera also meets the floor along a line. Projecting the
//! timed point tests shape and timing together, and equals the paper's residual when the timing
//! fits. The estimator compares it with the flight residual of eq. 10.

use nalgebra::{DMatrix, DVector, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::measurement::Measurement;
use crate::refine::{ReliabilityConfig, reliability_test};

/// Where a ball can roll, and how many points a fit needs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RollingConfig {
    /// The floor region's extent along x (m): from behind the goal line to beyond the thrower.
    pub region_x_m: [f64; 2],
    /// The floor region's extent along y (m).
    pub region_y_m: [f64; 2],
    /// Fewest intersections to fit a parabola and its timing through.
    pub min_points: usize,
    /// The timing is fitted to the measurements of this last stretch of the throw (s), all of
    /// them while fewer than `min_points` lie in it.
    pub timing_window_secs: f64,
}

impl Default for RollingConfig {
    fn default() -> Self {
        Self {
            region_x_m: [0.0, 9.0],
            region_y_m: [-3.0, 3.0],
            min_points: 10,
            timing_window_secs: 0.4,
        }
    }
}

/// Why the rolling hypothesis does not apply.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RollingError {
    /// Too few measurements to fit through.
    #[error("rolling fit needs {need} measurements, has {have}")]
    TooFewPoints {
        /// Measurements available.
        have: usize,
        /// Measurements required.
        need: usize,
    },
    /// Too many rays miss the region of the floor where a ball can roll: the ball is flying.
    #[error("{off_floor} of {total} rays miss the floor where a ball can roll")]
    OffFloor {
        /// Rays that miss it.
        off_floor: usize,
        /// All rays.
        total: usize,
    },
    /// The intersections do not determine a parabola (or its timing).
    #[error("the floor intersections do not determine a parabolic path")]
    Degenerate,
}

/// A rolling ball's path on the floor and its timing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RollingFit {
    /// `x̄` (m), the mean x of the intersections.
    pub x_mean_m: f64,
    /// `[a, b, c]` of `y = a + b·u + c·u²`, `u = x − x̄` (m, 1, 1/m).
    pub path: [f64; 3],
    /// `[x₀, ẋ₀, ẍ]` of `x(t) = x₀ + ẋ₀·t + ½·ẍ·t²` (m, m/s, m/s²).
    pub timing: [f64; 3],
    /// Height of the rolling ball's centre (m).
    pub centre_height_m: f64,
    /// RMS of the back-projection residual norms (normalised image units).
    pub residual_rms: f64,
    /// Measurements fitted.
    pub points: usize,
}

impl RollingFit {
    /// Lateral position on the path at `x_m`.
    pub fn y_at(&self, x_m: f64) -> f64 {
        let u = x_m - self.x_mean_m;
        self.path[0] + self.path[1] * u + self.path[2] * u * u
    }

    /// `dy/dx` on the path at `x_m`.
    pub fn slope_at(&self, x_m: f64) -> f64 {
        self.path[1] + 2.0 * self.path[2] * (x_m - self.x_mean_m)
    }

    /// The ball's centre at `time_secs` (s since `t₀`).
    pub fn position_at(&self, time_secs: f64) -> Point3<f64> {
        let [x0, vx, ax] = self.timing;
        let x = x0 + vx * time_secs + 0.5 * ax * time_secs * time_secs;
        Point3::new(x, self.y_at(x), self.centre_height_m)
    }

    /// The ball's velocity at `time_secs`.
    pub fn velocity_at(&self, time_secs: f64) -> Vector3<f64> {
        let [_, vx, ax] = self.timing;
        let x_dot = vx + ax * time_secs;
        let x = self.position_at(time_secs).x;
        Vector3::new(x_dot, self.slope_at(x) * x_dot, 0.0)
    }

    /// `‖ŝ − s_k‖` of the ball placed on the path at the measurement's time and projected into
    /// its image (infinite if that point is behind the camera).
    pub fn residual_norm(&self, m: &Measurement) -> f64 {
        m.project(&self.position_at(m.time_secs))
            .map_or(f64::INFINITY, |s| (s - m.image_xy).norm())
    }

    /// The first time not before `after_secs` at which the ball reaches the line `x = goal_x_m`,
    /// or `None` if it stops short of it.
    pub fn goal_crossing_secs(&self, goal_x_m: f64, after_secs: f64) -> Option<f64> {
        let [x0, vx, ax] = self.timing;
        // ½·ẍ·t² + ẋ₀·t + (x₀ − goal) = 0.
        let (a, b, c) = (0.5 * ax, vx, x0 - goal_x_m);
        let mut roots = [f64::NAN; 2];
        if a.abs() < 1e-12 {
            if b != 0.0 {
                roots[0] = -c / b;
            }
        } else {
            let disc = b * b - 4.0 * a * c;
            if disc >= 0.0 {
                // The numerically stable pair of roots.
                let q = -0.5 * (b + b.signum() * disc.sqrt());
                roots = [q / a, if q != 0.0 { c / q } else { f64::NAN }];
            }
        }
        roots
            .into_iter()
            .filter(|t| t.is_finite() && *t >= after_secs)
            .min_by(f64::total_cmp)
    }
}

/// Where the ray of `m` meets the plane `z = centre_height_m`, if it does so in front of the
/// camera and inside the region where a ball can roll.
pub fn floor_point(
    m: &Measurement,
    centre_height_m: f64,
    config: &RollingConfig,
) -> Option<Point3<f64>> {
    let c = m.camera_in_world();
    let d = m.ray_in_world();
    if d.z >= 0.0 {
        return None;
    }
    let lambda = (centre_height_m - c.z) / d.z;
    let p = c + d * lambda;
    let inside = lambda > 0.0
        && (config.region_x_m[0]..=config.region_x_m[1]).contains(&p.x)
        && (config.region_y_m[0]..=config.region_y_m[1]).contains(&p.y);
    inside.then_some(p)
}

/// Fits the rolling hypothesis to the `active` measurements whose rays meet the floor region
/// (paper V-D).
pub fn fit_rolling(
    measurements: &[Measurement],
    active: &[bool],
    centre_height_m: f64,
    config: &RollingConfig,
) -> Result<RollingFit, RollingError> {
    let (used, points): (Vec<&Measurement>, Vec<Point3<f64>>) = measurements
        .iter()
        .zip(active)
        .filter(|(_, a)| **a)
        .filter_map(|(m, _)| floor_point(m, centre_height_m, config).map(|p| (m, p)))
        .unzip();
    let need = config.min_points.max(4);
    if used.len() < need {
        return Err(RollingError::TooFewPoints {
            have: used.len(),
            need,
        });
    }
    let n = points.len();
    let x_mean_m = points.iter().map(|p| p.x).sum::<f64>() / n as f64;
    let basis = DMatrix::from_fn(n, 3, |k, j| (points[k].x - x_mean_m).powi(j as i32));
    let lateral = DVector::from_iterator(n, points.iter().map(|p| p.y));
    let path = least_squares(basis, &lateral).ok_or(RollingError::Degenerate)?;
    let mut fit = RollingFit {
        x_mean_m,
        path: [path[0], path[1], path[2]],
        timing: [0.0; 3],
        centre_height_m,
        residual_rms: 0.0,
        points: n,
    };
    // p_cur,k, the closest point of the parabola: minimise (x − x_k)² + (y(x) − y_k)² by Newton.
    let closest_x: Vec<f64> = points
        .iter()
        .map(|p| {
            let mut x = p.x;
            for _ in 0..8 {
                let dy = fit.y_at(x) - p.y;
                let slope = fit.slope_at(x);
                let gradient = (x - p.x) + dy * slope;
                let curvature = 1.0 + slope * slope + dy * 2.0 * fit.path[2];
                if curvature <= 0.0 {
                    break;
                }
                x -= gradient / curvature;
            }
            x
        })
        .collect();
    // The measurements are in time order: the window is a tail of them.
    let recent_from_secs = used[n - 1].time_secs - config.timing_window_secs;
    let first = used
        .iter()
        .position(|m| m.time_secs >= recent_from_secs)
        .filter(|first| n - first >= need)
        .unwrap_or(0);
    let times = DMatrix::from_fn(n - first, 3, |k, j| {
        used[first + k].time_secs.powi(j as i32)
    });
    let along = DVector::from_column_slice(&closest_x[first..]);
    let timing = least_squares(times, &along).ok_or(RollingError::Degenerate)?;
    fit.timing = [timing[0], timing[1], 2.0 * timing[2]];
    let sum_sq: f64 = used.iter().map(|m| fit.residual_norm(m).powi(2)).sum();
    fit.residual_rms = (sum_sq / n as f64).sqrt();
    Ok(fit)
}

/// Least squares by SVD; `None` when the columns are (nearly) dependent.
fn least_squares(a: DMatrix<f64>, b: &DVector<f64>) -> Option<DVector<f64>> {
    let svd = a.svd(true, true);
    let largest = svd.singular_values.max();
    let smallest = svd.singular_values.min();
    if smallest.is_nan() || smallest <= 1e-9 * largest {
        return None;
    }
    let x = svd.solve(b, 0.0).ok()?;
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// The rolling hypothesis with its own reliability test (paper V-C applied to V-D): fit, score
/// every measurement on the fitted path, exclude the incoherent ones, fit again. It keeps which
/// measurements it admits from one update to the next; any estimator can run it.
#[derive(Debug, Clone, Default)]
pub struct RollingTest {
    active: Vec<bool>,
    norms: Vec<f64>,
}

impl RollingTest {
    /// A test that has seen no measurement, with room for `capacity` of them.
    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            active: Vec::with_capacity(capacity),
            norms: Vec::with_capacity(capacity),
        }
    }

    /// Forgets the throw.
    pub fn clear(&mut self) {
        self.active.clear();
        self.norms.clear();
    }

    /// Tests the hypothesis on `measurements` (all of the throw, in time order): refused when
    /// more than `max_off_floor_fraction` of the rays miss the floor region.
    pub fn run(
        &mut self,
        measurements: &[Measurement],
        centre_height_m: f64,
        config: &RollingConfig,
        reliability: &ReliabilityConfig,
        max_off_floor_fraction: f64,
    ) -> Result<RollingFit, RollingError> {
        self.active.resize(measurements.len(), true);
        let total = measurements.len();
        let mut off_floor = 0;
        for (m, a) in measurements.iter().zip(self.active.iter_mut()) {
            if floor_point(m, centre_height_m, config).is_none() {
                off_floor += 1;
                *a = false;
            }
        }
        if off_floor as f64 > max_off_floor_fraction * total as f64 {
            return Err(RollingError::OffFloor { off_floor, total });
        }
        let mut fit = fit_rolling(measurements, &self.active, centre_height_m, config)?;
        for _ in 0..2 {
            self.norms.clear();
            self.norms.extend(measurements.iter().map(|m| {
                if floor_point(m, centre_height_m, config).is_none() {
                    f64::INFINITY
                } else {
                    fit.residual_norm(m)
                }
            }));
            reliability_test(&self.norms, &mut self.active, reliability);
            fit = fit_rolling(measurements, &self.active, centre_height_m, config)?;
        }
        Ok(fit)
    }
}
