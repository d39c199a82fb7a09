//! Linear initialisation (paper V-A): the drag-free parabola through the optical rays.
//!
//! Each measurement's ray gives two plane equations `nᵢᵀ·(p − c_k) = 0` (eq. 8, see
//! [`Measurement::ray_planes_in_world`]). The ball is on the ray at `t_k`, and without drag it is
//! at `p(t_k) = p₀ + v₀·t_k + ½·g·t_k²` (eq. 9), so each plane gives one equation linear in the
//! six unknowns:
//!
//! `nᵢᵀ·p₀ + t_k·nᵢᵀ·v₀ = nᵢᵀ·(c_k − ½·g·t_k²)`.
//!
//! Stacked over the measurements this is solved in the least-squares sense. The normals are of
//! unit length, so every row weighs a distance (m) from its plane.

use nalgebra::{DMatrix, DVector, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::measurement::Measurement;

/// When and how the linear start is computed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinearConfig {
    /// Measurements before the first estimate, `n_l` (the paper: about 45, i.e. 320 ms at
    /// 140 fps along the 50 cm baseline).
    pub min_measurements: usize,
    /// The largest condition number of the scaled system that is accepted. The first 45 frames
    /// of a throw 6 m away give about 5·10²; rays that all coincide, or measurements at one
    /// instant, give 10¹⁶ or infinity.
    pub max_condition_number: f64,
}

impl Default for LinearConfig {
    fn default() -> Self {
        Self {
            min_measurements: 45,
            max_condition_number: 1e6,
        }
    }
}

/// The drag-free fit of the rays.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearFit {
    /// Ball centre at `t₀`, world frame (m).
    pub p0_in_world: Point3<f64>,
    /// Ball velocity at `t₀`, world frame (m/s).
    pub v0_in_world: Vector3<f64>,
    /// Condition number of the system, its velocity columns scaled by the time span.
    pub condition_number: f64,
    /// RMS distance of the fitted positions from their planes (m).
    pub rms_m: f64,
}

/// Why the linear start was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinearError {
    /// Fewer measurements than `n_l`.
    #[error("linear start needs {need} measurements, has {have}")]
    TooFewMeasurements {
        /// Measurements available.
        have: usize,
        /// Measurements required.
        need: usize,
    },
    /// The rays do not determine the parabola well: the camera did not move enough, or the
    /// measurements span too short a time.
    #[error(
        "linear start refused: condition number {condition_number:.3e} exceeds {limit:.1e} \
         (the rays do not determine p0 and v0; is the camera moving along its baseline?)"
    )]
    IllConditioned {
        /// The system's condition number.
        condition_number: f64,
        /// The configured limit.
        limit: f64,
    },
    /// The decomposition produced NaN or infinite numbers.
    #[error("linear start failed: the least-squares solution is not finite")]
    NotFinite,
}

/// Fits eq. 9 to the rays of `measurements` (all of them, in any order) under `gravity`.
pub fn fit_drag_free(
    measurements: &[Measurement],
    gravity: &Vector3<f64>,
    config: &LinearConfig,
) -> Result<LinearFit, LinearError> {
    let need = config.min_measurements.max(3);
    if measurements.len() < need {
        return Err(LinearError::TooFewMeasurements {
            have: measurements.len(),
            need,
        });
    }
    // Scale the velocity columns by the time span so that the condition number compares
    // metres with metres.
    let span = measurements
        .iter()
        .map(|m| m.time_secs.abs())
        .fold(0.0_f64, f64::max)
        .max(1e-3);
    let rows = 2 * measurements.len();
    let mut a = DMatrix::<f64>::zeros(rows, 6);
    let mut b = DVector::<f64>::zeros(rows);
    for (k, m) in measurements.iter().enumerate() {
        let t = m.time_secs;
        let c = m.camera_in_world().coords;
        let fall = gravity * (0.5 * t * t);
        for (i, n) in m.ray_planes_in_world().iter().enumerate() {
            let row = 2 * k + i;
            for j in 0..3 {
                a[(row, j)] = n[j];
                a[(row, 3 + j)] = n[j] * t / span;
            }
            b[row] = n.dot(&(c - fall));
        }
    }
    let svd = a.clone().svd(true, true);
    let largest = svd.singular_values.max();
    let smallest = svd.singular_values.min();
    let condition_number = if smallest > 0.0 {
        largest / smallest
    } else {
        f64::INFINITY
    };
    // NaN counts as ill-conditioned.
    if condition_number.is_nan() || condition_number > config.max_condition_number {
        return Err(LinearError::IllConditioned {
            condition_number,
            limit: config.max_condition_number,
        });
    }
    let x = svd.solve(&b, 0.0).map_err(|_| LinearError::NotFinite)?;
    if !x.iter().all(|v| v.is_finite()) {
        return Err(LinearError::NotFinite);
    }
    let rms_m = ((&a * &x - &b).norm_squared() / rows as f64).sqrt();
    Ok(LinearFit {
        p0_in_world: Point3::new(x[0], x[1], x[2]),
        v0_in_world: Vector3::new(x[3], x[4], x[5]) / span,
        condition_number,
        rms_m,
    })
}
