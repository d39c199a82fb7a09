//! The ball's flight as the estimator and the controller model it (paper V-A, V-B and VII-A).
//!
//! - eq. 9, drag-free: `p(t) = p₀ + v₀·t + ½·g·t²` ([`drag_free_position`]);
//! - eq. 12, with quadratic air drag: `p̈ = g − k·‖ṗ‖·ṗ`, `k = c_w·π·d_b²·ρ_a / (8·m_b)`;
//! - eq. 13, bounce on the floor: `v_out = K_b·v_in + b_b`;
//! - beyond the paper, spin lift: `+ m·(ω × ṗ)` with a constant spin `ω` (below).
//!
//! [`BallisticModel::advance`] integrates eq. 12 with a fixed-step RK4 over `(t_{k−1}, t_k]`,
//! one sample interval after the other as the paper does, locates each floor impact inside its
//! step and applies eq. 13 there. It never allocates, so it can run inside a cost function.
//!
//! **Floor contact.** The state is the ball's *centre*; the ball touches the floor with its
//! bottom, i.e. when the centre is one radius above it: `z = floor_height + d_b/2`
//! ([`BallisticModel::contact_height_m`]). The paper's test `e₂ᵀ·p̃_k > e₂ᵀ·p_f` compares the
//! centre with a floor point `p_f = [0 γ 0]ᵀ`; its γ is this contact height.
//!
//! **Axes.** World frame, z up, gravity `(0, 0, −g)`; the thrower stands towards +x, so a throw
//! travels along −x and the track (the initial baseline) runs along y. The gains are configured
//! in world axes ([`FlightConfig::bounce_gain`]), so a cell that throws along another axis sets
//! them directly.
//!
//! **The paper's bounce.** The paper calibrated `K_b = diag(0.2, −0.785, 0.55)` in its axes
//! (gravity along its y). Its vertical −0.785 is our z. Of its two horizontal gains, 0.55 goes
//! **along the throw (our x)** and 0.2 **across it (our y)**: a ball skidding on the floor
//! keeps a fraction of its tangential speed set by friction and its moment of inertia, and 0.55
//! is that kind of value, while a gain of 0.2 along the throw would stop a bounced ball almost
//! dead, which the paper's bouncing catches (Fig. 13b, 14a) contradict. `b_b = 0`. The defaults
//! are the simulated cell's own calibration, below, as the paper's are its set-up's.
//!
//! **Calibration on the simulated cell** (as the paper did on 20 motion-capture trajectories):
//! `monocatch calibrate-bounce --without-offset` on the cell's 250 Hz ground truth of the first
//! 40 bouncing throws of the default scenario (`monocatch-world --class bouncing --throws 40
//! --truth-log FILE`) gives `K_b = diag(0.546, 0.520, −0.791)`, `b_b = 0` and `κ = 0.412`. The
//! bounces scatter about it by 0.15, 0.11 and 0.13 m/s RMS per axis (spin and friction differ
//! from ball to ball); over the 0.4 s after a bounce the flight from the observed `v_out` keeps
//! within 0.4 cm RMS of the logged one with the topspin, 3.1 cm without. The defaults are that
//! fit: `K_b` and `κ` (which does not depend on `K_b`: it is fitted from each observed `v_out`).
//! The paper's 0.2 across the throw stops most of a bounced ball's sideways speed, which the
//! cell's keeps; over the first 30 bouncing throws of the default scenario (`monocatch eval
//! --class bouncing --throws 30`) the median final catch point error is 6.6 cm with the cell's
//! `K_b` against 7.8 cm with the paper's. With an offset `b_b` fitted too, a slow impact is sent
//! up at `b_b,z` = 0.7 m/s, which lost 4 of 30 rolling throws in lockstep.
//!
//! **Air drag.** Eq. 12 as printed has `c_w·π·d_b²·ρ_a / (2·m_b)`, which is the usual
//! `½·ρ_a·c_w·A/m_b` only if `d_b` is the radius (`A = π·d_b²`). With the diameter the drag would
//! be four times too strong (k = 0.21 m⁻¹ for the paper's ball, a terminal speed of 6.9 m/s). We
//! use the cross-section `A = π·d_b²/4`: `k = c_w·π·d_b²·ρ_a / (8·m_b)` = 0.0516 m⁻¹ for the
//! paper's 8.5 cm, 32 g ball with c_w = 0.45 and ρ_a = 1.293 kg/m³.
//!
//! **Spin lift** (beyond the paper). A spinning ball feels the Magnus force `½·ρ_a·A·C_L·‖ṗ‖²`
//! across its path, and for the slow spins of a throw `C_L ≈ c_L·S` with the spin ratio
//! `S = r·‖ω⊥‖/‖ṗ‖`. Together: the acceleration `m·(ω × ṗ)`, linear in both, with
//! `m = c_L·ρ_a·π·d_b³ / (16·m_b)` ([`FlightConfig::lift_slope`] is `c_L`). The spin is part of
//! the state ([`BallState::spin_rad_s`]) and constant in flight. A state launched without spin
//! follows the paper's eq. 12 exactly until its first bounce.
//!
//! **Topspin after a bounce** (beyond the paper). The floor's friction sets a bounced ball
//! spinning forwards, about `ẑ × v_out`, at about its rolling rate `‖v_out‖/r` (1.26 times it
//! for the simulated cell's ball thrown without spin); the lift of that topspin pulls the rising
//! ball down and back, by centimetres over the 0.3–0.5 s to a catch after the bounce. So at an
//! impact the model replaces the spin by `ω_out = κ·(ẑ × v_out)/r`
//! ([`FlightConfig::bounce_topspin_gain`] is `κ`). `κ` is an effective gain, fitted on observed
//! flights (below): the linear lift above overstates the lift of a fast spin, which saturates,
//! so `κ` comes out below the true `ω·r/‖v_out‖`.
//!
//! **Landing.** A bounce that sends the ball up slower than [`FlightConfig::landing_speed_mps`]
//! leaves it on the floor ([`FlightPhase::Grounded`]): it then slides along the floor under drag
//! alone. This ends the otherwise infinite sequence of ever smaller bounces; rolling balls are
//! estimated by their own model (paper V-D), not by this one.
//!
//! Time is `f64` seconds from the throw's time origin `t₀` (its first detection).
//!
//! ```
//! use approx::assert_relative_eq;
//! use nalgebra::{Point3, Vector3};
//! use shared_types::flight::{drag_free_position, BallState, BallisticModel, FlightConfig};
//!
//! let config = FlightConfig { drag_coefficient: 0.0, ..FlightConfig::default() };
//! let model = BallisticModel::new(&config).unwrap();
//! let p0 = Point3::new(6.0, 0.1, 1.8);
//! let v0 = Vector3::new(-6.0, 0.0, 2.0);
//! let mut state = BallState::launch(p0, v0);
//! model.advance(&mut state, 0.5).unwrap();
//! // Without drag RK4 integrates the parabola of eq. 9 exactly.
//! let closed = drag_free_position(&p0, &v0, &model.gravity(), 0.5);
//! assert_relative_eq!(state.position, closed, epsilon = 1e-12);
//! ```

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

/// The ball, the air and the floor (eq. 12 and 13 of the paper).
///
/// The defaults are the paper's (VIII-A): an 8.5 cm, 32 g ball, `c_w = 0.45`, `ρ_a = 1.293 kg/m³`,
/// `K_b` mapped to our axes as the module documentation explains, `b_b = 0`; and beyond the
/// paper the topspin gain `κ` calibrated on the simulated cell.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlightConfig {
    /// Ball diameter `d_b` (m).
    pub ball_diameter_m: f64,
    /// Ball mass `m_b` (kg).
    pub ball_mass_kg: f64,
    /// Drag coefficient `c_w` (dimensionless). Zero turns eq. 12 into the drag-free eq. 9.
    pub drag_coefficient: f64,
    /// Air density `ρ_a` (kg/m³).
    pub air_density_kg_m3: f64,
    /// Gravity's magnitude (m/s²); it acts along −z.
    pub gravity_mps2: f64,
    /// Height of the floor plane (m). The ball's centre touches it one radius above.
    pub floor_height_m: f64,
    /// Diagonal of `K_b` in world axes (x, y, z), eq. 13. The z gain must be negative: a bounce
    /// reverses the vertical velocity.
    pub bounce_gain: [f64; 3],
    /// `b_b` in world axes (m/s), eq. 13. The paper found it negligible.
    pub bounce_offset_mps: [f64; 3],
    /// `κ` of the topspin a bounce leaves, `ω_out = κ·(ẑ × v_out)/r` (module docs); 0 leaves
    /// the ball without spin after a bounce.
    pub bounce_topspin_gain: f64,
    /// A bounce leaving the floor slower than this (m/s) lands the ball instead (it slides on).
    pub landing_speed_mps: f64,
    /// Slope `c_L` of the lift coefficient against the spin ratio (spin lift, module docs);
    /// 1.0 is the textbook value for a smooth ball at low spin. It acts only on a spinning state.
    pub lift_slope: f64,
    /// Longest RK4 step (s). Each sample interval is split into equal steps no longer than this.
    /// RK4 integrates the drag-free part exactly, and the paper's weak drag (k·v ≈ 0.3 s⁻¹)
    /// leaves an error below 10⁻¹⁰ m over a 1 s throw at 10 ms, i.e. one step per frame at
    /// 140 fps.
    pub max_step_secs: f64,
}

impl Default for FlightConfig {
    fn default() -> Self {
        Self {
            ball_diameter_m: 0.085,
            ball_mass_kg: 0.032,
            drag_coefficient: 0.45,
            air_density_kg_m3: 1.293,
            gravity_mps2: 9.81,
            floor_height_m: 0.0,
            bounce_gain: [0.546, 0.520, -0.791],
            bounce_offset_mps: [0.0, 0.0, 0.0],
            bounce_topspin_gain: 0.412,
            landing_speed_mps: 0.15,
            lift_slope: 1.0,
            max_step_secs: 0.01,
        }
    }
}

/// A [`FlightConfig`] that cannot describe a ball in flight.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FlightConfigError {
    /// A value is NaN or infinite.
    #[error("flight config: {field} is {value}, expected a finite number")]
    NotFinite {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A value that must be positive is not.
    #[error("flight config: {field} is {value}, expected a positive number")]
    NotPositive {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A value that must not be negative is.
    #[error("flight config: {field} is {value}, expected zero or more")]
    Negative {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The vertical bounce gain does not reverse the vertical velocity.
    #[error(
        "flight config: bounce_gain[2] is {value}, expected a negative gain (a bounce reverses v_z)"
    )]
    BounceDoesNotReverse {
        /// The configured z gain.
        value: f64,
    },
}

/// Whether the ball flies or has landed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlightPhase {
    /// Above the floor under gravity and drag (eq. 12).
    Airborne,
    /// On the floor after a bounce too weak to leave it: slides horizontally under drag alone.
    Grounded,
}

/// The ball's state at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallState {
    /// Seconds since the throw's time origin `t₀`.
    pub time_secs: f64,
    /// Ball centre, world frame (m).
    pub position: Point3<f64>,
    /// Ball velocity, world frame (m/s).
    pub velocity: Vector3<f64>,
    /// Flying or landed.
    pub phase: FlightPhase,
    /// Floor impacts so far.
    pub bounces: u32,
    /// Time of the latest floor impact (s since `t₀`), if any.
    pub last_impact_secs: Option<f64>,
    /// Spin `ω`, world frame (rad/s): the lift's, constant in flight, the topspin of
    /// [`BallisticModel::topspin_after_bounce`] after a bounce.
    pub spin_rad_s: Vector3<f64>,
    /// This ball's departure from eq. 13 at its next floor impact (m/s, world): added to
    /// `K_b·v_in + b_b` there, then zero. Zero unless estimated: spin and the floor make each
    /// ball bounce a little differently from the model, as the measurements after it show.
    pub bounce_correction_mps: Vector3<f64>,
}

impl BallState {
    /// The ball at `t₀ = 0`, in flight, at `p0` with velocity `v0`.
    pub fn launch(p0: Point3<f64>, v0: Vector3<f64>) -> Self {
        Self {
            time_secs: 0.0,
            position: p0,
            velocity: v0,
            phase: FlightPhase::Airborne,
            bounces: 0,
            last_impact_secs: None,
            spin_rad_s: Vector3::zeros(),
            bounce_correction_mps: Vector3::zeros(),
        }
    }

    /// The ball at `t₀ = 0`, in flight, at `p0` with velocity `v0` and spin `spin`.
    pub fn launch_spinning(p0: Point3<f64>, v0: Vector3<f64>, spin: Vector3<f64>) -> Self {
        Self {
            spin_rad_s: spin,
            ..Self::launch(p0, v0)
        }
    }

    /// This state with `correction_mps` to come at its next bounce.
    pub fn with_bounce_correction(self, correction_mps: Vector3<f64>) -> Self {
        Self {
            bounce_correction_mps: correction_mps,
            ..self
        }
    }
}

/// [`BallisticModel::advance`] was asked for something it cannot do.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AdvanceError {
    /// The target time is NaN or infinite.
    #[error("cannot integrate the flight to t = {until_secs} s: not a finite time")]
    NotFiniteTime {
        /// The requested time.
        until_secs: f64,
    },
    /// The target time lies before the state's time; the model integrates forwards only.
    #[error("cannot integrate the flight backwards, from t = {from_secs} s to {until_secs} s")]
    Backwards {
        /// The state's time.
        from_secs: f64,
        /// The requested time.
        until_secs: f64,
    },
    /// The interval needs more than [`MAX_STEPS_PER_ADVANCE`] steps: no throw lasts that long.
    #[error(
        "cannot integrate the flight over {span_secs} s: more than {MAX_STEPS_PER_ADVANCE} steps"
    )]
    TooLong {
        /// The requested span.
        span_secs: f64,
    },
    /// The state holds a NaN or infinite position or velocity.
    #[error("cannot integrate the flight from a state that is not finite at t = {time_secs} s")]
    NotFiniteState {
        /// The state's time.
        time_secs: f64,
    },
}

/// Eq. 9: the drag-free parabola `p(t) = p₀ + v₀·t + ½·g·t²`.
pub fn drag_free_position(
    p0: &Point3<f64>,
    v0: &Vector3<f64>,
    gravity: &Vector3<f64>,
    time_secs: f64,
) -> Point3<f64> {
    p0 + v0 * time_secs + gravity * (0.5 * time_secs * time_secs)
}

/// The velocity along eq. 9: `ṗ(t) = v₀ + g·t`.
pub fn drag_free_velocity(
    v0: &Vector3<f64>,
    gravity: &Vector3<f64>,
    time_secs: f64,
) -> Vector3<f64> {
    v0 + gravity * time_secs
}

/// The floor contact that starts the arc through a point of the path: where the gripper of a
/// catch after a bounce looks ([`BallisticModel::bounce_before`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounce {
    /// Where the ball's centre is at the contact (m, world).
    pub point: Vector3<f64>,
    /// How long before the ball passes the point the contact is (s).
    pub before_secs: f64,
}

/// Most RK4 steps one [`BallisticModel::advance`] takes (hours of flight at the default step), so
/// that an absurd target time is refused rather than integrated for ever.
pub const MAX_STEPS_PER_ADVANCE: u64 = 10_000_000;

/// Most bounces handled inside one RK4 step before the ball is considered landed; only a
/// configuration with a tiny landing speed can get there.
const MAX_BOUNCES_PER_STEP: u32 = 8;

/// Eq. 12 and 13, ready to integrate (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallisticModel {
    gravity: Vector3<f64>,
    drag_per_m: f64,
    lift_per_rad: f64,
    contact_height_m: f64,
    bounce_gain: Vector3<f64>,
    bounce_offset_mps: Vector3<f64>,
    /// `κ/r` (1/m): the topspin a bounce leaves per m/s of `ẑ × v_out`.
    topspin_per_m: f64,
    landing_speed_mps: f64,
    max_step_secs: f64,
}

impl BallisticModel {
    /// The model of `config`, or what is wrong with it.
    pub fn new(config: &FlightConfig) -> Result<Self, FlightConfigError> {
        let finite = |field: &'static str, value: f64| {
            if value.is_finite() {
                Ok(value)
            } else {
                Err(FlightConfigError::NotFinite { field, value })
            }
        };
        let positive = |field: &'static str, value: f64| {
            finite(field, value).and_then(|v| {
                if v > 0.0 {
                    Ok(v)
                } else {
                    Err(FlightConfigError::NotPositive { field, value })
                }
            })
        };
        let non_negative = |field: &'static str, value: f64| {
            finite(field, value).and_then(|v| {
                if v >= 0.0 {
                    Ok(v)
                } else {
                    Err(FlightConfigError::Negative { field, value })
                }
            })
        };
        let diameter = positive("ball_diameter_m", config.ball_diameter_m)?;
        let mass = positive("ball_mass_kg", config.ball_mass_kg)?;
        let c_w = non_negative("drag_coefficient", config.drag_coefficient)?;
        let rho = non_negative("air_density_kg_m3", config.air_density_kg_m3)?;
        let g = positive("gravity_mps2", config.gravity_mps2)?;
        let floor = finite("floor_height_m", config.floor_height_m)?;
        let names_gain = ["bounce_gain[0]", "bounce_gain[1]", "bounce_gain[2]"];
        let names_offset = [
            "bounce_offset_mps[0]",
            "bounce_offset_mps[1]",
            "bounce_offset_mps[2]",
        ];
        for i in 0..3 {
            finite(names_gain[i], config.bounce_gain[i])?;
            finite(names_offset[i], config.bounce_offset_mps[i])?;
        }
        if config.bounce_gain[2] >= 0.0 {
            return Err(FlightConfigError::BounceDoesNotReverse {
                value: config.bounce_gain[2],
            });
        }
        let landing = non_negative("landing_speed_mps", config.landing_speed_mps)?;
        let step = positive("max_step_secs", config.max_step_secs)?;
        let lift = non_negative("lift_slope", config.lift_slope)?;
        let topspin = non_negative("bounce_topspin_gain", config.bounce_topspin_gain)?;
        Ok(Self {
            gravity: Vector3::new(0.0, 0.0, -g),
            // ½·ρ_a·c_w·(π·d_b²/4) / m_b, see the module documentation.
            drag_per_m: c_w * std::f64::consts::PI * diameter * diameter * rho / (8.0 * mass),
            lift_per_rad: lift * rho * std::f64::consts::PI * diameter.powi(3) / (16.0 * mass),
            contact_height_m: floor + 0.5 * diameter,
            bounce_gain: Vector3::from(config.bounce_gain),
            bounce_offset_mps: Vector3::from(config.bounce_offset_mps),
            topspin_per_m: topspin / (0.5 * diameter),
            landing_speed_mps: landing,
            max_step_secs: step,
        })
    }

    /// Gravity `g = (0, 0, −g)` (m/s²).
    pub fn gravity(&self) -> Vector3<f64> {
        self.gravity
    }

    /// The drag factor `k = c_w·π·d_b²·ρ_a / (8·m_b)` of eq. 12 (1/m).
    pub fn drag_per_m(&self) -> f64 {
        self.drag_per_m
    }

    /// Height of the ball's centre when it touches the floor: `floor_height + d_b/2` (m).
    pub fn contact_height_m(&self) -> f64 {
        self.contact_height_m
    }

    /// The bounce of the arc that passes `point` with `velocity`: the arc followed back in
    /// time, drag-free and spin-free, to where the ball's centre is at the contact height. The
    /// estimator's catch selection and the controller both face it, so they take it from here.
    /// Drag changes the last few tenths of a second of a 3–4 m/s arc by millimetres. `None`
    /// when the point is not above the contact height or the inputs are not finite.
    pub fn bounce_before(&self, point: &Vector3<f64>, velocity: &Vector3<f64>) -> Option<Bounce> {
        let height = point.z - self.contact_height_m;
        // Back in time τ: z(τ) = z − v_z·τ + g_z·τ²/2 = contact height, the positive root.
        let half_g = -0.5 * self.gravity.z;
        let discriminant = velocity.z * velocity.z + 4.0 * half_g * height;
        if !(height > 0.0 && half_g > 0.0 && discriminant.is_finite()) {
            return None;
        }
        let before_secs = (discriminant.sqrt() - velocity.z) / (2.0 * half_g);
        let contact =
            point - velocity * before_secs + self.gravity * (0.5 * before_secs * before_secs);
        contact.iter().all(|v| v.is_finite()).then_some(Bounce {
            point: contact,
            before_secs,
        })
    }

    /// The spin lift's factor `m = c_L·ρ_a·π·d_b³ / (16·m_b)` (module docs), m/rad.
    pub fn lift_per_rad(&self) -> f64 {
        self.lift_per_rad
    }

    /// Eq. 12: `p̈ = g − k·‖ṗ‖·ṗ` in flight, plus the spin lift `m·(ω × ṗ)`; on the floor the
    /// drag alone, horizontally.
    pub fn acceleration(
        &self,
        velocity: &Vector3<f64>,
        spin: &Vector3<f64>,
        phase: FlightPhase,
    ) -> Vector3<f64> {
        let drag = velocity * (-self.drag_per_m * velocity.norm());
        match phase {
            FlightPhase::Airborne => self.gravity + drag + spin.cross(velocity) * self.lift_per_rad,
            FlightPhase::Grounded => Vector3::new(drag.x, drag.y, 0.0),
        }
    }

    /// Eq. 13: `v_out = K_b·v_in + b_b`.
    pub fn bounce(&self, velocity_in: &Vector3<f64>) -> Vector3<f64> {
        self.bounce_gain.component_mul(velocity_in) + self.bounce_offset_mps
    }

    /// The spin a bounce leaving at `velocity_out` leaves: `κ·(ẑ × v_out)/r` (module docs).
    pub fn topspin_after_bounce(&self, velocity_out: &Vector3<f64>) -> Vector3<f64> {
        Vector3::z().cross(velocity_out) * self.topspin_per_m
    }

    /// Integrates `state` over `(state.time_secs, until_secs]` (eq. 12), bouncing on the floor
    /// where the ball meets it (eq. 13). The interval is split into equal RK4 steps no longer
    /// than the configured step; an impact is located inside its step to round-off.
    pub fn advance(&self, state: &mut BallState, until_secs: f64) -> Result<(), AdvanceError> {
        if !until_secs.is_finite() {
            return Err(AdvanceError::NotFiniteTime { until_secs });
        }
        if until_secs < state.time_secs {
            return Err(AdvanceError::Backwards {
                from_secs: state.time_secs,
                until_secs,
            });
        }
        let finite = state.time_secs.is_finite()
            && state.position.iter().all(|v| v.is_finite())
            && state.velocity.iter().all(|v| v.is_finite())
            && state.spin_rad_s.iter().all(|v| v.is_finite())
            && state.bounce_correction_mps.iter().all(|v| v.is_finite());
        if !finite {
            return Err(AdvanceError::NotFiniteState {
                time_secs: state.time_secs,
            });
        }
        let span = until_secs - state.time_secs;
        if span == 0.0 {
            return Ok(());
        }
        let steps = (span / self.max_step_secs).ceil().max(1.0);
        if steps > MAX_STEPS_PER_ADVANCE as f64 {
            return Err(AdvanceError::TooLong { span_secs: span });
        }
        let step_secs = span / steps;
        // `steps` is at least 1 and finite: span and the step are finite and positive.
        for i in 1..=steps as u64 {
            let step_end = if i == steps as u64 {
                until_secs
            } else {
                state.time_secs + step_secs
            };
            self.step_with_impacts(state, step_end);
        }
        Ok(())
    }

    /// The state at `time_secs`, integrated from `start` (which is left untouched).
    pub fn state_at(&self, start: &BallState, time_secs: f64) -> Result<BallState, AdvanceError> {
        let mut state = *start;
        self.advance(&mut state, time_secs)?;
        Ok(state)
    }

    /// One RK4 step to `step_end`, split at every floor impact inside it.
    fn step_with_impacts(&self, state: &mut BallState, step_end: f64) {
        let mut bounces_here = 0;
        loop {
            let h = step_end - state.time_secs;
            if h <= 0.0 {
                return;
            }
            let trial = self.rk4(state, h);
            let crosses = state.phase == FlightPhase::Airborne
                && state.position.z >= self.contact_height_m
                && trial.0.z < self.contact_height_m;
            if !crosses {
                state.position = trial.0;
                state.velocity = trial.1;
                state.time_secs = step_end;
                return;
            }
            let tau = self.locate_impact(state, h);
            let (mut position, velocity_in) = self.rk4(state, tau);
            position.z = self.contact_height_m;
            let mut velocity = self.bounce(&velocity_in) + state.bounce_correction_mps;
            state.bounce_correction_mps = Vector3::zeros();
            bounces_here += 1;
            state.bounces += 1;
            state.last_impact_secs = Some(state.time_secs + tau);
            if velocity.z <= self.landing_speed_mps || bounces_here >= MAX_BOUNCES_PER_STEP {
                velocity.z = 0.0;
                state.phase = FlightPhase::Grounded;
            }
            // A landed ball lifts nothing (drag alone on the floor): its spin is moot.
            state.spin_rad_s = self.topspin_after_bounce(&velocity);
            state.position = position;
            state.velocity = velocity;
            // The remainder of the step, from the impact.
            state.time_secs += tau;
        }
    }

    /// The time `τ ∈ (0, h]` after `state` at which an RK4 step of length `τ` puts the centre at
    /// the contact height, given that a step of `h` takes it below. Safeguarded Newton: the step's
    /// end position is a smooth function of `τ` whose derivative is close to the end velocity.
    fn locate_impact(&self, state: &BallState, h: f64) -> f64 {
        let mut low = 0.0; // above or at contact
        let mut high = h; // below contact
        let vz = state.velocity.z;
        let mut tau = if vz < 0.0 {
            ((state.position.z - self.contact_height_m) / -vz).clamp(0.0, h)
        } else {
            0.5 * h
        };
        for _ in 0..60 {
            let (p, v) = self.rk4(state, tau);
            let height = p.z - self.contact_height_m;
            if height.abs() <= 1e-13 {
                return tau;
            }
            if height > 0.0 {
                low = tau;
            } else {
                high = tau;
            }
            let newton = tau - height / v.z;
            tau = if v.z < 0.0 && newton > low && newton < high {
                newton
            } else {
                0.5 * (low + high)
            };
            if high - low <= 1e-15 {
                break;
            }
        }
        tau
    }

    /// One classic RK4 step of `h` from `state` (position, velocity at its end).
    fn rk4(&self, state: &BallState, h: f64) -> (Point3<f64>, Vector3<f64>) {
        let (phase, spin) = (state.phase, state.spin_rad_s);
        let v1 = state.velocity;
        let a1 = self.acceleration(&v1, &spin, phase);
        let v2 = v1 + a1 * (0.5 * h);
        let a2 = self.acceleration(&v2, &spin, phase);
        let v3 = v1 + a2 * (0.5 * h);
        let a3 = self.acceleration(&v3, &spin, phase);
        let v4 = v1 + a3 * h;
        let a4 = self.acceleration(&v4, &spin, phase);
        let position = state.position + (v1 + v2 * 2.0 + v3 * 2.0 + v4) * (h / 6.0);
        let velocity = v1 + (a1 + a2 * 2.0 + a3 * 2.0 + a4) * (h / 6.0);
        (position, velocity)
    }
}
