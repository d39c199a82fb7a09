//! Calibration of the bounce model, eq. 13 `v_out = K_b·v_in + b_b`, and beyond the paper the
//! topspin gain `κ` a bounce leaves (`shared_types::flight`), from ground-truth logs of bouncing
//! throws (the paper fitted eq. 13 on 20 motion-capture trajectories).
//!
//! **Log format** (CSV, one header line, then one sample per line, 250 Hz or so):
//!
//! `throw_index,time_s,phase,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,wx_radps,wy_radps,wz_radps`
//!
//! `phase` is the code of `shared_types::messages::BallPhase` (1 flying, 2 sliding, 3 rolling,
//! 4 resting); positions are the ball's centre in the world frame (z up), velocities and spins
//! in the world frame.
//!
//! **Method.** In each throw its first bounce is where the vertical velocity first turns from
//! down to up between two flying samples: a catch follows the first bounce, and the later ones
//! are slower (a linear eq. 13 does not fit both) or follow a contact with the arm. On either
//! side, the positions of the `window` flying samples nearest the bounce are fitted by a local
//! polynomial per axis, `p(t) = a + b·τ + c·τ²` (τ = t − t_ref; over 50 ms the drag of eq. 12
//! bends the path by micrometres); the impact time is where the two fitted heights meet, and
//! `v_in`, `v_out` are the fitted derivatives there. Only the positions are used, as a
//! motion-capture system would give them. Then, axis by axis, `(K_b,ii, b_b,i)` is the
//! least-squares line through the pairs `(v_in,i, v_out,i)`, or the line through the origin
//! when `b_b` is held at zero: an offset fits the impacts of a catch as well, but a linear
//! model with one sends a slow impact (a ball landing, or bowled onto the floor) up at `b_b`.
//! Last, `κ` is the gain whose topspin lift, integrated with the ball's flight model from each
//! impact at its observed `v_out`, puts the ball nearest its logged positions over the
//! [`AFTER_BOUNCE_SECS`] after the bounce (a golden-section search: the cost is smooth in `κ`).

use nalgebra::{Matrix2, Matrix3, Point3, Vector2, Vector3};
use shared_types::flight::{BallState, BallisticModel, FlightConfig, FlightConfigError};

/// How long after a bounce its logged flight is compared with the topspin's (s): the time a
/// catch after a bounce comes within.
pub const AFTER_BOUNCE_SECS: f64 = 0.4;

/// The range searched for `κ`: a ball leaves a bounce spinning at most at a few times its
/// rolling rate.
const TOPSPIN_GAIN_RANGE: (f64, f64) = (0.0, 3.0);

/// One ground-truth sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// Which throw of the log.
    pub throw_index: u64,
    /// Time (s).
    pub time_secs: f64,
    /// `BallPhase` code.
    pub phase: u32,
    /// Ball centre, world frame (m).
    pub position_m: Vector3<f64>,
    /// Ball velocity, world frame (m/s).
    pub velocity_mps: Vector3<f64>,
}

/// The `BallPhase` code of a ball in the air.
const FLYING: u32 = 1;

/// The header a log starts with.
pub const LOG_HEADER: &str =
    "throw_index,time_s,phase,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,wx_radps,wy_radps,wz_radps";

/// A log that cannot be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LogError {
    /// The first line is not the expected header.
    #[error("line 1: expected the header {LOG_HEADER:?}, found {found:?}")]
    Header {
        /// The first line.
        found: String,
    },
    /// A line does not have 12 fields.
    #[error("line {line}: expected 12 comma-separated fields, found {found}")]
    FieldCount {
        /// The line number (from 1).
        line: usize,
        /// Fields found.
        found: usize,
    },
    /// A field is not a number of the right kind.
    #[error("line {line}: field {field} is {text:?}, not a number")]
    NotANumber {
        /// The line number (from 1).
        line: usize,
        /// The field's name.
        field: &'static str,
        /// Its text.
        text: String,
    },
}

/// Reads a log (see the module documentation). A last line without its newline that does not
/// parse is a log cut off while it was written: it is left out.
pub fn parse_log(text: &str) -> Result<Vec<TruthSample>, LogError> {
    let torn = !text.ends_with('\n');
    let line_count = text.lines().count();
    match parse_lines(text) {
        Err(LogError::FieldCount { line, .. } | LogError::NotANumber { line, .. })
            if torn && line == line_count && line > 1 =>
        {
            let complete = text.rfind('\n').map_or("", |end| &text[..=end]);
            parse_lines(complete)
        }
        other => other,
    }
}

fn parse_lines(text: &str) -> Result<Vec<TruthSample>, LogError> {
    let names: Vec<&'static str> = LOG_HEADER.split(',').collect();
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("").trim();
    if header != LOG_HEADER {
        return Err(LogError::Header {
            found: header.to_owned(),
        });
    }
    let mut samples = Vec::new();
    for (index, line) in lines.enumerate() {
        let line_number = index + 2;
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != names.len() {
            return Err(LogError::FieldCount {
                line: line_number,
                found: fields.len(),
            });
        }
        let bad = |i: usize| LogError::NotANumber {
            line: line_number,
            field: names[i],
            text: fields[i].to_owned(),
        };
        let real = |i: usize| {
            fields[i]
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(i))
        };
        samples.push(TruthSample {
            throw_index: fields[0].parse().map_err(|_| bad(0))?,
            time_secs: real(1)?,
            phase: fields[2].parse().map_err(|_| bad(2))?,
            position_m: Vector3::new(real(3)?, real(4)?, real(5)?),
            velocity_mps: Vector3::new(real(6)?, real(7)?, real(8)?),
        });
    }
    Ok(samples)
}

/// One bounce seen in a log.
#[derive(Debug, Clone, PartialEq)]
pub struct BounceObservation {
    /// The throw.
    pub throw_index: u64,
    /// Estimated impact time (s).
    pub impact_secs: f64,
    /// The ball's centre at the impact (m).
    pub impact_position_m: Vector3<f64>,
    /// Velocity just before the impact (m/s).
    pub velocity_in_mps: Vector3<f64>,
    /// Velocity just after it (m/s).
    pub velocity_out_mps: Vector3<f64>,
    /// The logged flight after it, up to [`AFTER_BOUNCE_SECS`] or the next impact: time (s)
    /// and centre (m).
    pub after: Vec<(f64, Vector3<f64>)>,
}

/// A local quadratic per axis, `p(τ) = a + b·τ + c·τ²`, `τ = t − t_ref`.
#[derive(Debug, Clone, Copy)]
struct LocalFit {
    reference_secs: f64,
    coefficients: Matrix3<f64>,
}

impl LocalFit {
    fn fit(samples: &[TruthSample]) -> Option<Self> {
        let reference_secs =
            samples.iter().map(|s| s.time_secs).sum::<f64>() / samples.len() as f64;
        let mut normal = Matrix3::zeros();
        let mut rhs = Matrix3::zeros();
        for s in samples {
            let tau = s.time_secs - reference_secs;
            let basis = Vector3::new(1.0, tau, tau * tau);
            normal += basis * basis.transpose();
            rhs += basis * s.position_m.transpose();
        }
        let coefficients = normal.try_inverse()? * rhs;
        Some(Self {
            reference_secs,
            coefficients,
        })
    }

    fn position(&self, t: f64) -> Vector3<f64> {
        let tau = t - self.reference_secs;
        (Vector3::new(1.0, tau, tau * tau).transpose() * self.coefficients).transpose()
    }

    fn velocity(&self, t: f64) -> Vector3<f64> {
        let tau = t - self.reference_secs;
        (Vector3::new(0.0, 1.0, 2.0 * tau).transpose() * self.coefficients).transpose()
    }
}

/// Where the fitted heights before and after the impact meet, between `low` and `high` (s); the
/// time between them where they are closest if they do not meet there.
fn impact_time(before: &LocalFit, after: &LocalFit, low: f64, high: f64) -> f64 {
    let gap = |t: f64| before.position(t).z - after.position(t).z;
    let (mut a, mut b) = (low, high);
    if gap(a) * gap(b) > 0.0 {
        // No sign change: take the end with the smaller gap.
        return if gap(a).abs() < gap(b).abs() { a } else { b };
    }
    for _ in 0..100 {
        let mid = 0.5 * (a + b);
        if gap(a) * gap(mid) <= 0.0 {
            b = mid;
        } else {
            a = mid;
        }
    }
    0.5 * (a + b)
}

/// The first bounce of each throw of `samples` (any number of throws, in any order within the
/// log), fitted from the `window` flying samples on either side (at least 3). A throw whose first
/// bounce is not clear of the floor, the log's ends or another bounce on either side gives none.
pub fn find_bounces(samples: &[TruthSample], window: usize) -> Vec<BounceObservation> {
    let window = window.max(3);
    let mut throws: Vec<u64> = samples.iter().map(|s| s.throw_index).collect();
    throws.sort_unstable();
    throws.dedup();
    let mut bounces = Vec::new();
    for throw_index in throws {
        let mut flight: Vec<TruthSample> = samples
            .iter()
            .filter(|s| s.throw_index == throw_index)
            .copied()
            .collect();
        flight.sort_by(|a, b| a.time_secs.total_cmp(&b.time_secs));
        let first_bounce = (0..flight.len().saturating_sub(1))
            .find(|&k| flight[k].velocity_mps.z < 0.0 && flight[k + 1].velocity_mps.z > 0.0);
        let Some(k) = first_bounce else {
            continue;
        };
        // A sample or two in contact with the floor may be logged as sliding.
        let Some(first_out) =
            (k + 1..(k + 4).min(flight.len())).find(|&i| flight[i].phase == FLYING)
        else {
            continue;
        };
        let Some(last_in) = (k.saturating_sub(3)..=k)
            .rev()
            .find(|&i| flight[i].phase == FLYING)
        else {
            continue;
        };
        // The flying samples on either side, without crossing another bounce or a landing.
        let before = &flight[(last_in + 1).saturating_sub(window)..=last_in];
        let after = &flight[first_out..(first_out + window).min(flight.len())];
        let turns_up = |w: &[TruthSample]| w[0].velocity_mps.z < 0.0 && w[1].velocity_mps.z > 0.0;
        let clean = before.len() == window
            && after.len() == window
            && before.iter().all(|s| s.phase == FLYING)
            && after.iter().all(|s| s.phase == FLYING)
            && !before.windows(2).any(turns_up)
            && !after.windows(2).any(turns_up);
        if !clean {
            continue;
        }
        let (Some(fit_in), Some(fit_out)) = (LocalFit::fit(before), LocalFit::fit(after)) else {
            continue;
        };
        let impact_secs = impact_time(
            &fit_in,
            &fit_out,
            flight[last_in].time_secs,
            flight[first_out].time_secs,
        );
        let rest = &flight[first_out..];
        let next_impact = rest
            .windows(2)
            .position(turns_up)
            .map_or(rest.len(), |i| i + 1);
        let flight_after = rest[..next_impact]
            .iter()
            .take_while(|s| s.phase == FLYING && s.time_secs <= impact_secs + AFTER_BOUNCE_SECS)
            .map(|s| (s.time_secs, s.position_m))
            .collect();
        bounces.push(BounceObservation {
            throw_index,
            impact_secs,
            impact_position_m: fit_out.position(impact_secs),
            velocity_in_mps: fit_in.velocity(impact_secs),
            velocity_out_mps: fit_out.velocity(impact_secs),
            after: flight_after,
        });
    }
    bounces
}

/// The fitted bounce model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BounceFit {
    /// Diagonal of `K_b`, world axes (x, y, z).
    pub gain: [f64; 3],
    /// `b_b`, world axes (m/s).
    pub offset_mps: [f64; 3],
    /// Bounces used.
    pub bounces: usize,
    /// RMS of `v_out − (K_b·v_in + b_b)` per axis (m/s).
    pub residual_rms_mps: [f64; 3],
    /// `κ`, the topspin gain of the flight model (module docs).
    pub topspin_gain: f64,
    /// RMS distance from the logged flight after the bounces to the flight model's from the
    /// observed `v_out`, with the fitted `κ` (m).
    pub after_bounce_rms_m: f64,
    /// The same without topspin (`κ = 0`), for comparison (m).
    pub after_bounce_rms_without_topspin_m: f64,
}

/// Why the bounce model could not be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Fewer than two bounces: a gain and an offset per axis need two.
    #[error("found {found} bounces in the logs; fitting K_b and b_b needs at least 2")]
    TooFewBounces {
        /// Bounces found.
        found: usize,
    },
    /// The flight model the topspin is fitted with is not a valid one.
    #[error("the flight model to fit the topspin with: {0}")]
    Model(#[from] FlightConfigError),
    /// The incoming velocities along one axis are all (nearly) the same, so its gain and offset
    /// cannot be told apart.
    #[error(
        "the incoming velocities along axis {axis} do not vary (spread {spread_mps:.2e} m/s): \
         K_b and b_b along it are not determined; throw with more varied velocities"
    )]
    Unexcited {
        /// The axis (0 = x).
        axis: usize,
        /// The standard deviation of the incoming velocities along it.
        spread_mps: f64,
    },
}

/// Least squares for `(K_b,ii, b_b,i)` on each axis through the observed pairs (with
/// `fit_offset` false, for `K_b,ii` alone with `b_b = 0`), then `κ` for the ball and air of
/// `flight` (module docs).
pub fn fit_bounce(
    observations: &[BounceObservation],
    flight: &FlightConfig,
    fit_offset: bool,
) -> Result<BounceFit, FitError> {
    let n = observations.len();
    if n < 2 {
        return Err(FitError::TooFewBounces { found: n });
    }
    let mut fit = BounceFit {
        gain: [0.0; 3],
        offset_mps: [0.0; 3],
        bounces: n,
        residual_rms_mps: [0.0; 3],
        topspin_gain: 0.0,
        after_bounce_rms_m: 0.0,
        after_bounce_rms_without_topspin_m: 0.0,
    };
    for axis in 0..3 {
        let mean = observations
            .iter()
            .map(|o| o.velocity_in_mps[axis])
            .sum::<f64>()
            / n as f64;
        let spread_mps = (observations
            .iter()
            .map(|o| (o.velocity_in_mps[axis] - mean).powi(2))
            .sum::<f64>()
            / n as f64)
            .sqrt();
        if spread_mps < 1e-6 {
            return Err(FitError::Unexcited { axis, spread_mps });
        }
        let solution = if fit_offset {
            let mut normal = Matrix2::zeros();
            let mut rhs = Vector2::zeros();
            for o in observations {
                let row = Vector2::new(o.velocity_in_mps[axis], 1.0);
                normal += row * row.transpose();
                rhs += row * o.velocity_out_mps[axis];
            }
            normal
                .try_inverse()
                .map(|inverse| inverse * rhs)
                .ok_or(FitError::Unexcited { axis, spread_mps })?
        } else {
            let (xy, xx) = observations.iter().fold((0.0, 0.0), |(xy, xx), o| {
                let v_in = o.velocity_in_mps[axis];
                (xy + v_in * o.velocity_out_mps[axis], xx + v_in * v_in)
            });
            Vector2::new(xy / xx, 0.0)
        };
        fit.gain[axis] = solution[0];
        fit.offset_mps[axis] = solution[1];
        let sum_sq: f64 = observations
            .iter()
            .map(|o| {
                (o.velocity_out_mps[axis] - solution[0] * o.velocity_in_mps[axis] - solution[1])
                    .powi(2)
            })
            .sum();
        fit.residual_rms_mps[axis] = (sum_sq / n as f64).sqrt();
    }
    BallisticModel::new(flight)?;
    let rms = |gain: f64| after_bounce_rms_m(observations, flight, gain);
    fit.topspin_gain = golden_section_minimum(rms, TOPSPIN_GAIN_RANGE, 1e-4);
    fit.after_bounce_rms_m = rms(fit.topspin_gain);
    fit.after_bounce_rms_without_topspin_m = rms(0.0);
    Ok(fit)
}

/// The minimum of `cost` over `(low, high)`, to within `tolerance`, for a cost with one minimum
/// there.
fn golden_section_minimum(
    cost: impl Fn(f64) -> f64,
    (mut low, mut high): (f64, f64),
    tolerance: f64,
) -> f64 {
    let ratio = 0.5 * (5f64.sqrt() - 1.0);
    let (mut a, mut b) = (high - ratio * (high - low), low + ratio * (high - low));
    let (mut cost_a, mut cost_b) = (cost(a), cost(b));
    while high - low > tolerance {
        if cost_a < cost_b {
            (high, b, cost_b) = (b, a, cost_a);
            a = high - ratio * (high - low);
            cost_a = cost(a);
        } else {
            (low, a, cost_a) = (a, b, cost_b);
            b = low + ratio * (high - low);
            cost_b = cost(b);
        }
    }
    0.5 * (low + high)
}

/// RMS distance between the logged flight after each bounce and the flight model's, with
/// topspin gain `gain`, from the impact at the observed `v_out` (m); 0 without samples.
fn after_bounce_rms_m(observations: &[BounceObservation], flight: &FlightConfig, gain: f64) -> f64 {
    let Ok(model) = BallisticModel::new(&FlightConfig {
        bounce_topspin_gain: gain,
        ..*flight
    }) else {
        return f64::INFINITY;
    };
    let (mut sum_sq, mut count) = (0.0, 0usize);
    for o in observations {
        let mut state = BallState::launch_spinning(
            Point3::from(o.impact_position_m),
            o.velocity_out_mps,
            model.topspin_after_bounce(&o.velocity_out_mps),
        );
        state.time_secs = o.impact_secs;
        for &(time_secs, position) in &o.after {
            if time_secs < state.time_secs || model.advance(&mut state, time_secs).is_err() {
                continue;
            }
            sum_sq += (state.position.coords - position).norm_squared();
            count += 1;
        }
    }
    if count == 0 {
        0.0
    } else {
        (sum_sq / count as f64).sqrt()
    }
}
