//! How sure an estimate is: the covariance of `(p₀, v₀)` and of the catch point (beyond the
//! paper, which publishes none).
//!
//! The estimators give the covariance `Σ` of a ball state `[p; v; ω; δ]`, spin and bounce
//! correction included (the launch state for the least-squares estimators, `σ²·(JᵀJ)⁻¹` of their
//! last solve; the current state for the Kalman filter; the rows of what is not estimated are
//! zero). The catch point `p×(x)` is where the path from that state crosses the catch plane, so
//! to first order its covariance is `J×·Σ·J×ᵀ`, `J× = ∂p×/∂x` by central differences of the same
//! crossing search the catch comes from.

use nalgebra::{Matrix3, Matrix6, SMatrix, SVector};
use shared_types::flight::{BallState, BallisticModel};

use crate::catch::{CatchConfig, flight_crossing};

/// Entries of a state vector `[p; v; ω; δ]`: position, velocity, spin, bounce correction.
pub const STATE_LEN: usize = 12;

/// The covariance of a state's `[p; v; ω; δ]` (m², m²/s, m²/s², m·rad/s, …), world frame.
pub type StateCovariance = SMatrix<f64, STATE_LEN, STATE_LEN>;

/// The covariance of `[p; v; ω; δ]` for one of `[p; v]` alone: the spin and the bounce known to
/// be what they are.
pub fn of_position_velocity(p_v: &Matrix6<f64>) -> StateCovariance {
    let mut full = StateCovariance::zeros();
    full.fixed_view_mut::<6, 6>(0, 0).copy_from(p_v);
    full
}

/// The uncertainty published with an estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateCovariance {
    /// Covariance of the launch state `[p₀; v₀; ω; δ]`, world frame.
    pub launch: StateCovariance,
    /// Covariance of the catch point (m²), world frame, when the path reaches the catch plane.
    pub catch_point_m2: Option<Matrix3<f64>>,
}

impl EstimateCovariance {
    /// Covariance of `[p₀; v₀]` (m², m²/s, m²/s²), world frame: what the estimate publishes.
    pub fn p0_v0(&self) -> Matrix6<f64> {
        self.launch.fixed_view::<6, 6>(0, 0).into_owned()
    }
}

/// The state as `[p; v; ω; δ]`.
fn as_vector(state: &BallState) -> SVector<f64, STATE_LEN> {
    let (p, v, w, d) = (
        state.position,
        state.velocity,
        state.spin_rad_s,
        state.bounce_correction_mps,
    );
    SVector::<f64, STATE_LEN>::from_column_slice(&[
        p.x, p.y, p.z, v.x, v.y, v.z, w.x, w.y, w.z, d.x, d.y, d.z,
    ])
}

/// `J×·Σ·J×ᵀ`: the covariance of where the path from `start` crosses the plane
/// `x = plane_x_m`, given the covariance `start_covariance` of `start`'s `[p; v; ω; δ]`. `None`
/// when a path near `start` does not reach the plane within the horizon.
pub fn catch_point_covariance(
    model: &BallisticModel,
    start: &BallState,
    start_covariance: &StateCovariance,
    plane_x_m: f64,
    config: &CatchConfig,
) -> Option<Matrix3<f64>> {
    propagated(start, start_covariance, |state| {
        flight_crossing(model, state, plane_x_m, config)
            .ok()
            .and_then(|(c, _)| c)
            .map(|c| c.point_in_world.coords)
    })
}

/// The covariance of the ball's position at `time_secs` on the path from `start`, given the
/// covariance of `start`'s `[p; v; ω; δ]`: the catch point's when the catch time is fixed (V-E).
pub fn position_covariance_at(
    model: &BallisticModel,
    start: &BallState,
    start_covariance: &StateCovariance,
    time_secs: f64,
) -> Option<Matrix3<f64>> {
    propagated(start, start_covariance, |state| {
        model
            .state_at(state, time_secs)
            .ok()
            .map(|s| s.position.coords)
    })
}

/// `J·Σ·Jᵀ` with `J` the central-difference Jacobian of `point` with respect to `start`'s
/// `[p; v; ω; δ]`; the components without variance are skipped.
fn propagated(
    start: &BallState,
    start_covariance: &StateCovariance,
    point: impl Fn(&BallState) -> Option<nalgebra::Vector3<f64>>,
) -> Option<Matrix3<f64>> {
    let x = as_vector(start);
    let at = |x: &SVector<f64, STATE_LEN>| {
        let mut state = *start;
        state.position = nalgebra::Point3::new(x[0], x[1], x[2]);
        state.velocity = nalgebra::Vector3::new(x[3], x[4], x[5]);
        state.spin_rad_s = nalgebra::Vector3::new(x[6], x[7], x[8]);
        state.bounce_correction_mps = nalgebra::Vector3::new(x[9], x[10], x[11]);
        point(&state)
    };
    let mut jacobian = SMatrix::<f64, 3, STATE_LEN>::zeros();
    for j in (0..STATE_LEN).filter(|&j| start_covariance[(j, j)] != 0.0) {
        // A step far above the crossing's round-off (it is bisected to 1e-15 s) and far below
        // the state's uncertainty.
        let h = 1e-5 * x[j].abs().max(1.0);
        let (mut plus, mut minus) = (x, x);
        plus[j] += h;
        minus[j] -= h;
        let column = (at(&plus)? - at(&minus)?) / (plus[j] - minus[j]);
        jacobian.set_column(j, &column);
    }
    let covariance = jacobian * start_covariance * jacobian.transpose();
    covariance
        .iter()
        .all(|v| v.is_finite())
        .then_some(covariance)
}
