//! The flight integrated backwards in time: from a state of the ball at `t` to its launch state
//! at `t₀`, so a filter that tracks the current state can publish `p₀`, `v₀` like the others.
//!
//! Eq. 12 is integrated with RK4 steps of negative length; where the path, followed backwards,
//! comes down to the floor contact height, the bounce of eq. 13 is undone,
//! `v_in = K_b⁻¹·(v_out − b_b)`, and the integration goes on with the incoming velocity. A ball
//! that had landed (it slides on the floor) is carried back along the floor to its last impact;
//! its vertical speed after that impact was below the landing speed and is not known, so it is
//! taken as the landing speed itself.

use nalgebra::{Point3, Vector3};
use shared_types::flight::{BallState, BallisticModel, FlightPhase};

/// Why a state could not be carried back.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RewindError {
    /// The state or the target time is not finite, or the target lies after the state.
    #[error("cannot integrate the flight back from t = {from_secs} s to t = {to_secs} s")]
    BadInterval {
        /// The state's time.
        from_secs: f64,
        /// The target time.
        to_secs: f64,
    },
    /// A bounce gain is zero, so the bounce cannot be undone.
    #[error("the bounce gain along axis {axis} is zero: a bounce cannot be undone")]
    SingularBounce {
        /// The axis (0 = x).
        axis: usize,
    },
}

/// The longest backward RK4 step (s).
const STEP_SECS: f64 = 0.01;

/// One RK4 step of `h` (negative backwards) from `(p, v)` in `phase`.
fn rk4(
    model: &BallisticModel,
    p: &Point3<f64>,
    v: &Vector3<f64>,
    spin: &Vector3<f64>,
    phase: FlightPhase,
    h: f64,
) -> (Point3<f64>, Vector3<f64>) {
    let a1 = model.acceleration(v, spin, phase);
    let v2 = v + a1 * (0.5 * h);
    let a2 = model.acceleration(&v2, spin, phase);
    let v3 = v + a2 * (0.5 * h);
    let a3 = model.acceleration(&v3, spin, phase);
    let v4 = v + a3 * h;
    let a4 = model.acceleration(&v4, spin, phase);
    (
        p + (v + v2 * 2.0 + v3 * 2.0 + v4) * (h / 6.0),
        v + (a1 + a2 * 2.0 + a3 * 2.0 + a4) * (h / 6.0),
    )
}

/// Undoes eq. 13: `v_in = K_b⁻¹·(v_out − b_b)`.
fn unbounce(model: &BallisticModel, v_out: &Vector3<f64>) -> Result<Vector3<f64>, RewindError> {
    let offset = model.bounce(&Vector3::zeros());
    let mut v_in = Vector3::zeros();
    for axis in 0..3 {
        let gain = model.bounce(&Vector3::ith(axis, 1.0))[axis] - offset[axis];
        if gain == 0.0 {
            return Err(RewindError::SingularBounce { axis });
        }
        v_in[axis] = (v_out[axis] - offset[axis]) / gain;
    }
    Ok(v_in)
}

/// Carries `state` back to `to_secs` (see the module documentation); `landing_speed_mps` is the
/// model's landing speed, used for a ball that had landed.
pub fn rewind(
    model: &BallisticModel,
    state: &BallState,
    to_secs: f64,
    landing_speed_mps: f64,
) -> Result<(Point3<f64>, Vector3<f64>), RewindError> {
    let bad = || RewindError::BadInterval {
        from_secs: state.time_secs,
        to_secs,
    };
    let finite = state
        .position
        .iter()
        .chain(state.velocity.iter())
        .all(|v| v.is_finite());
    if !finite || !to_secs.is_finite() || !state.time_secs.is_finite() || to_secs > state.time_secs
    {
        return Err(bad());
    }
    let contact = model.contact_height_m();
    let (mut p, mut v, mut t) = (state.position, state.velocity, state.time_secs);
    let mut spin = state.spin_rad_s;
    if state.phase == FlightPhase::Grounded {
        // Back along the floor to the landing impact, then out of it.
        let impact = state.last_impact_secs.unwrap_or(to_secs).max(to_secs);
        while t > impact {
            let h = (t - impact).min(STEP_SECS);
            (p, v) = rk4(model, &p, &v, &spin, FlightPhase::Grounded, -h);
            t -= h;
        }
        if t > to_secs {
            v.z = landing_speed_mps;
            v = unbounce(model, &v)?;
        }
    }
    while t > to_secs {
        let h = (t - to_secs).min(STEP_SECS);
        let (trial_p, trial_v) = rk4(model, &p, &v, &spin, FlightPhase::Airborne, -h);
        if !(p.z >= contact && trial_p.z < contact) {
            (p, v, t) = (trial_p, trial_v, t - h);
            continue;
        }
        // Bisect the backward step length at which the centre reaches the contact height.
        let (mut low, mut high) = (0.0, h);
        for _ in 0..60 {
            let mid = 0.5 * (low + high);
            if rk4(model, &p, &v, &spin, FlightPhase::Airborne, -mid).0.z >= contact {
                low = mid;
            } else {
                high = mid;
            }
        }
        let (impact_p, impact_v) = rk4(model, &p, &v, &spin, FlightPhase::Airborne, -low);
        p = Point3::new(impact_p.x, impact_p.y, contact);
        v = unbounce(model, &impact_v)?;
        // The spin before an impact is not known (the model forgets it there): none.
        spin = Vector3::zeros();
        // Before the impact the ball came down to it: followed backwards it rises, so the next
        // step starts at the contact height going up and finds no crossing there.
        t -= low;
    }
    Ok((p, v))
}
