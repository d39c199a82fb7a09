//! The paper's estimator (section V): linear start, continuous Levenberg–Marquardt refinement,
//! reliability test, rolling detection, catch prediction.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};
use shared_types::flight::{
    AdvanceError, BallState, BallisticModel, FlightConfig, FlightConfigError,
};
use shared_types::messages::MotionClass;

use crate::catch::{CatchConfig, CatchPrediction, flight_crossing};
use crate::covariance::{EstimateCovariance, catch_point_covariance};
use crate::linear::{LinearConfig, LinearError, fit_drag_free};
use crate::measurement::{Measurement, MeasurementError};
use crate::refine::{
    RefineConfig, RefineError, ReliabilityConfig, refine, reliability_test, residual_norms,
    solution_covariance,
};
use crate::rolling::{RollingConfig, RollingFit, RollingTest};

/// Everything the paper's estimator is configured with; an empty TOML table gives the paper's
/// values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PaperConfig {
    /// The ballistic model (eq. 12, 13).
    pub flight: FlightConfig,
    /// The linear start (V-A).
    pub linear: LinearConfig,
    /// Levenberg–Marquardt (V-B).
    pub refine: RefineConfig,
    /// The statistical reliability test (V-C).
    pub reliability: ReliabilityConfig,
    /// Rolling detection (V-D).
    pub rolling: RollingConfig,
    /// Catch plane, goal line and the end of refinement.
    pub catch: CatchConfig,
    /// Rolling is considered only while no more than this fraction of the rays miss the floor
    /// region (the paper: none; a little slack lets gross outliers miss it).
    pub max_off_floor_fraction: f64,
    /// Once the ball rolls and the flight residual is this many times the rolling residual, the
    /// flight model is refuted: its refinement pauses (the flight residual is still evaluated at
    /// the last flight estimate on every update) and the frame's time goes to the rolling fit.
    /// Infinity keeps refining the flight always. 3: on the simulated cell's rolling throws the
    /// flight fit, a train of ever smaller bounces, stays 2.5–10 times the rolling residual, and
    /// refining it took 10–75 ms per frame against a frame period of 7 ms; at 10 the real-time
    /// estimator fell a second behind the camera.
    pub flight_refuted_ratio: f64,
    /// Beyond the paper: compute the covariance of `p₀`, `v₀` (`σ²·(JᵀJ)⁻¹`) and of the catch
    /// point after every solve. Off by default: it costs one Jacobian and twelve catch searches
    /// per update, about as much again as the update itself (`benches/implementations.rs`).
    pub covariance: bool,
}

impl Default for PaperConfig {
    fn default() -> Self {
        Self {
            flight: FlightConfig::default(),
            linear: LinearConfig::default(),
            refine: RefineConfig::default(),
            reliability: ReliabilityConfig::default(),
            rolling: RollingConfig::default(),
            catch: CatchConfig::default(),
            max_off_floor_fraction: 0.2,
            flight_refuted_ratio: 3.0,
            covariance: false,
        }
    }
}

/// A [`PaperConfig`] that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PaperConfigError {
    /// The flight model's parameters are wrong.
    #[error(transparent)]
    Flight(#[from] FlightConfigError),
    /// A value is out of its range.
    #[error("estimator config: {field} is {value}, expected {expected}")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it should be.
        expected: &'static str,
    },
}

/// A measurement the estimator did not take.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UpdateError {
    /// The measurement holds unusable numbers.
    #[error(transparent)]
    Invalid(#[from] MeasurementError),
    /// Its time is not after the previous measurement's.
    #[error("measurement at {time_secs} s does not follow the previous one at {previous_secs} s")]
    OutOfOrder {
        /// Its time.
        time_secs: f64,
        /// The previous measurement's time.
        previous_secs: f64,
    },
    /// Its time lies before the throw's time origin.
    #[error("measurement at {time_secs} s lies before the time origin t0")]
    BeforeOrigin {
        /// Its time.
        time_secs: f64,
    },
    /// The current time is NaN or infinite.
    #[error("current time {now_secs} s is not finite")]
    NotFiniteNow {
        /// The time given.
        now_secs: f64,
    },
}

/// Where the estimate of `p₀`, `v₀` came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Solution {
    /// The linear start (V-A); refinement has not succeeded yet.
    Linear,
    /// Levenberg–Marquardt (V-B).
    Refined,
    /// The Kalman filter's state, carried back to `t₀`.
    Filtered,
}

/// The estimator's current belief about the throw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Ball centre at `t₀`, world frame (m).
    pub p0_in_world: Point3<f64>,
    /// Ball velocity at `t₀`, world frame (m/s).
    pub v0_in_world: Vector3<f64>,
    /// Ball spin, world frame (rad/s): zero unless the refinement estimates it.
    pub spin_in_world_rad_s: Vector3<f64>,
    /// The first bounce's departure from the model (m/s, world): zero unless the refinement
    /// estimates it ([`BallState::bounce_correction_mps`]).
    pub bounce_correction_mps: Vector3<f64>,
    /// Where `p₀`, `v₀` came from.
    pub solution: Solution,
    /// Flying, bouncing or rolling.
    pub motion: MotionClass,
    /// The predicted catch, if the path reaches the catch plane (or goal line).
    pub catch: Option<CatchPrediction>,
    /// RMS reprojection residual of the flight model over the measurements in the solve
    /// (normalised image units).
    pub flight_residual_rms: f64,
    /// The rolling hypothesis, when the rays meet the floor where a ball can roll.
    pub rolling: Option<RollingFit>,
    /// Measurements in the last solve.
    pub measurements_used: usize,
    /// Measurements the reliability test excludes from the next solve (V-C).
    pub measurements_rejected: usize,
    /// Refinement has stopped: the catch is within the gripper's closing time (V-B).
    pub is_final: bool,
    /// The uncertainty of `p₀`, `v₀` and of the catch point, when computed.
    pub covariance: Option<EstimateCovariance>,
}

/// Where the estimator stands before it has an estimate.
#[derive(Debug, Clone, PartialEq)]
pub enum Pending {
    /// Collecting the first `n_l` measurements.
    Collecting {
        /// Measurements so far.
        have: usize,
        /// Measurements needed.
        need: usize,
    },
    /// The linear start was refused; it is retried with the next measurement.
    Refused(LinearError),
}

/// The ball's predicted state at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Ball centre, world frame (m).
    pub position_in_world: Point3<f64>,
    /// Ball velocity, world frame (m/s).
    pub velocity_in_world: Vector3<f64>,
}

impl Estimate {
    /// The ball at `p₀`, `v₀` with its spin and bounce correction, time `t₀`.
    pub fn launch(&self) -> BallState {
        BallState::launch_spinning(self.p0_in_world, self.v0_in_world, self.spin_in_world_rad_s)
            .with_bounce_correction(self.bounce_correction_mps)
    }

    /// The ball at `time_secs` (s since `t₀`): on the rolling path if the ball rolls, otherwise
    /// integrated with `model` (eq. 12, 13) from `start`, a state of the estimated flight at or
    /// before that time ([`Estimate::launch`], or a filter's current state).
    ///
    /// # Errors
    /// When the flight cannot be integrated to that time.
    pub fn predict_from(
        &self,
        model: &BallisticModel,
        start: &BallState,
        time_secs: f64,
    ) -> Result<Prediction, PredictError> {
        if self.motion == MotionClass::Rolling
            && let Some(rolling) = &self.rolling
        {
            return Ok(Prediction {
                position_in_world: rolling.position_at(time_secs),
                velocity_in_world: rolling.velocity_at(time_secs),
            });
        }
        let state = model.state_at(start, time_secs)?;
        Ok(Prediction {
            position_in_world: state.position,
            velocity_in_world: state.velocity,
        })
    }
}

/// [`PaperEstimator::predict`] could not predict.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PredictError {
    /// There is no estimate yet.
    #[error("no estimate yet")]
    NoEstimate,
    /// The flight cannot be integrated to that time.
    #[error(transparent)]
    Flight(#[from] AdvanceError),
}

/// The paper's estimator for one throw. Feed it measurements in time order with
/// [`update`](Self::update); time is an input (`now_secs`, seconds since `t₀`), never read.
///
/// On every update with at least `n_l` measurements it refines `p₀`, `v₀` by Levenberg–Marquardt
/// from the previous estimate (from the linear start the first time), applies the reliability
/// test, tests the rolling hypothesis and predicts the catch, until the catch is within the
/// gripper's closing time; after that the estimate is final and further measurements are kept
/// but not used.
#[derive(Debug, Clone)]
pub struct PaperEstimator {
    config: PaperConfig,
    model: BallisticModel,
    measurements: Vec<Measurement>,
    /// Measurements in the next flight solve (V-C).
    active: Vec<bool>,
    /// The rolling hypothesis and the measurements it admits (V-C applied to V-D).
    rolling: RollingTest,
    norms: Vec<f64>,
    /// Measurements already through a reliability test; later ones are new.
    tested: usize,
    estimate: Option<Estimate>,
    pending: Pending,
    last_refine_error: Option<RefineError>,
}

impl PaperEstimator {
    /// An estimator waiting for the first measurement of a throw.
    pub fn new(config: PaperConfig) -> Result<Self, PaperConfigError> {
        let model = BallisticModel::new(&config.flight)?;
        let check = |field: &'static str, value: f64, ok: bool, expected: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(PaperConfigError::OutOfRange {
                    field,
                    value,
                    expected,
                })
            }
        };
        let r = &config.refine;
        check(
            "refine.tolerance",
            r.tolerance,
            r.tolerance.is_finite() && r.tolerance >= 0.0,
            "a finite number ≥ 0",
        )?;
        check(
            "refine.jacobian_step",
            r.jacobian_step,
            r.jacobian_step.is_finite() && r.jacobian_step > 0.0,
            "a positive number",
        )?;
        let s = &config.reliability;
        check(
            "reliability.sigma_factor",
            s.sigma_factor,
            s.sigma_factor > 0.0,
            "a positive number",
        )?;
        check(
            "reliability.min_threshold",
            s.min_threshold,
            s.min_threshold >= 0.0,
            "a number ≥ 0",
        )?;
        check(
            "linear.max_condition_number",
            config.linear.max_condition_number,
            config.linear.max_condition_number >= 1.0,
            "a number ≥ 1",
        )?;
        check(
            "flight_refuted_ratio",
            config.flight_refuted_ratio,
            config.flight_refuted_ratio >= 1.0,
            "a ratio ≥ 1",
        )?;
        check(
            "max_off_floor_fraction",
            config.max_off_floor_fraction,
            (0.0..=1.0).contains(&config.max_off_floor_fraction),
            "a fraction in [0, 1]",
        )?;
        let c = &config.catch;
        for (field, value) in [
            ("catch.catch_plane_x_m", c.catch_plane_x_m),
            ("catch.goal_line_x_m", c.goal_line_x_m),
        ] {
            check(field, value, value.is_finite(), "a finite number")?;
        }
        for (field, value) in [
            ("catch.gripper_closing_secs", c.gripper_closing_secs),
            ("catch.horizon_secs", c.horizon_secs),
            ("catch.search_step_secs", c.search_step_secs),
        ] {
            check(
                field,
                value,
                value.is_finite() && value > 0.0,
                "a positive number",
            )?;
        }
        Ok(Self {
            config,
            model,
            measurements: Vec::with_capacity(MEASUREMENT_CAPACITY),
            active: Vec::with_capacity(MEASUREMENT_CAPACITY),
            rolling: RollingTest::with_capacity(MEASUREMENT_CAPACITY),
            norms: Vec::with_capacity(MEASUREMENT_CAPACITY),
            tested: 0,
            estimate: None,
            pending: Pending::Collecting {
                have: 0,
                need: config.linear.min_measurements,
            },
            last_refine_error: None,
        })
    }

    /// Forgets the throw, ready for the next one.
    pub fn reset(&mut self) {
        self.measurements.clear();
        self.active.clear();
        self.rolling.clear();
        self.tested = 0;
        self.estimate = None;
        self.pending = Pending::Collecting {
            have: 0,
            need: self.config.linear.min_measurements,
        };
        self.last_refine_error = None;
    }

    /// Takes one measurement and re-estimates (see the type's documentation).
    pub fn update(
        &mut self,
        measurement: Measurement,
        now_secs: f64,
    ) -> Result<Option<&Estimate>, UpdateError> {
        self.extend(&[measurement], now_secs)
    }

    /// Takes several measurements, in time order, and re-estimates once.
    pub fn extend(
        &mut self,
        measurements: &[Measurement],
        now_secs: f64,
    ) -> Result<Option<&Estimate>, UpdateError> {
        check_sequence(
            self.measurements.last().map(|m| m.time_secs),
            measurements,
            now_secs,
        )?;
        self.measurements.extend_from_slice(measurements);
        self.active.resize(self.measurements.len(), true);
        if self.estimate.is_some_and(|e| e.is_final) {
            return Ok(self.estimate.as_ref());
        }
        self.estimate = self.estimate_now(now_secs);
        Ok(self.estimate.as_ref())
    }

    /// The current estimate, if any.
    pub fn estimate(&self) -> Option<&Estimate> {
        self.estimate.as_ref()
    }

    /// Why there is no estimate yet (meaningful while [`estimate`](Self::estimate) is `None`).
    pub fn pending(&self) -> &Pending {
        &self.pending
    }

    /// Why the last refinement failed, if it did (the previous estimate was kept).
    pub fn last_refine_error(&self) -> Option<&RefineError> {
        self.last_refine_error.as_ref()
    }

    /// The measurements of the throw so far, in time order.
    pub fn measurements(&self) -> &[Measurement] {
        &self.measurements
    }

    /// Which measurements the reliability test admits to the next flight solve.
    pub fn admitted(&self) -> &[bool] {
        &self.active
    }

    /// The flight model the estimator integrates.
    pub fn model(&self) -> &BallisticModel {
        &self.model
    }

    /// The ball at `time_secs` (s since `t₀`): on the rolling path if the ball rolls, otherwise
    /// integrated from `p₀`, `v₀` (eq. 12, 13; paper VII-A).
    pub fn predict(&self, time_secs: f64) -> Result<Prediction, PredictError> {
        let estimate = self.estimate.as_ref().ok_or(PredictError::NoEstimate)?;
        estimate.predict_from(&self.model, &estimate.launch(), time_secs)
    }

    /// One estimation step over the measurements held.
    fn estimate_now(&mut self, now_secs: f64) -> Option<Estimate> {
        let need = self.config.linear.min_measurements;
        let (start, mut solution) = match &self.estimate {
            Some(e) => (e.launch(), e.solution),
            None if self.measurements.len() < need => {
                self.pending = Pending::Collecting {
                    have: self.measurements.len(),
                    need,
                };
                return None;
            }
            None => match fit_drag_free(
                &self.measurements,
                &self.model.gravity(),
                &self.config.linear,
            ) {
                Ok(fit) => (
                    BallState::launch(fit.p0_in_world, fit.v0_in_world),
                    Solution::Linear,
                ),
                Err(refusal) => {
                    self.pending = Pending::Refused(refusal);
                    return None;
                }
            },
        };
        // V-B and V-C: solve, test every measurement against the solution, and solve again
        // without the newly excluded ones (up to `passes` solves). A refuted flight model is
        // only evaluated, at its last estimate.
        let mut launch = start;
        let mut used = 0;
        let mut rejected = 0;
        let mut flight_residual_rms = f64::INFINITY;
        let mut last_state = None;
        let tested_before = self.tested;
        let refuted = self.estimate.is_some_and(|e| {
            e.motion == MotionClass::Rolling
                && e.rolling.is_some_and(|r| {
                    e.flight_residual_rms > self.config.flight_refuted_ratio * r.residual_rms
                })
        });
        let passes = if refuted {
            0
        } else {
            self.config.reliability.passes.max(1)
        };
        // The spin and the bounce correction join the unknowns only from a refined estimate on,
        // whose reliability test has already left the gross outliers out: from the linear
        // start, more unknowns fit outliers as readily as lift.
        let refine_config = if solution == Solution::Refined {
            self.config.refine
        } else {
            RefineConfig::six_unknowns()
        };
        for pass in 0..passes.max(1) {
            used = self.active.iter().filter(|a| **a).count();
            let solved = if pass < passes {
                refine(
                    &self.model,
                    &self.measurements,
                    &self.active,
                    &launch,
                    &refine_config,
                )
                .map(Some)
            } else {
                Ok(None)
            };
            match solved {
                Ok(None) => {}
                Ok(Some(refined)) => {
                    self.last_refine_error = None;
                    solution = Solution::Refined;
                    launch = refined.launch();
                }
                Err(error) => self.last_refine_error = Some(error),
            }
            match residual_norms(&self.model, &launch, &self.measurements, &mut self.norms) {
                Ok(state) => last_state = Some(state),
                Err(_) => {
                    last_state = None;
                    flight_residual_rms = f64::INFINITY;
                    break;
                }
            }
            flight_residual_rms = rms_of_active(&self.norms, &self.active);
            let test = reliability_test(&self.norms, &mut self.active, &self.config.reliability);
            rejected = test.rejected;
            self.tested = self.measurements.len();
            // Solve again only if a measurement new in this update was found incoherent.
            if !self.active[tested_before..].iter().any(|a| !a) {
                break;
            }
        }
        let (p0, v0) = (launch.position, launch.velocity);
        let rolling = self
            .rolling
            .run(
                &self.measurements,
                self.model.contact_height_m(),
                &self.config.rolling,
                &self.config.reliability,
                self.config.max_off_floor_fraction,
            )
            .ok();
        let is_rolling = rolling.is_some_and(|r| r.residual_rms < flight_residual_rms);
        let (catch, motion) = if is_rolling {
            let catch = rolling.and_then(|r| rolling_catch(&r, &self.config.catch));
            (catch, MotionClass::Rolling)
        } else {
            // Search on from the last measurement if the ball is still short of the plane.
            let plane_x_m = self.config.catch.catch_plane_x_m;
            let start = last_state
                .filter(|s| s.position.x > plane_x_m)
                .unwrap_or(launch);
            let (catch, bounces) =
                flight_crossing(&self.model, &start, plane_x_m, &self.config.catch)
                    .unwrap_or((None, 0));
            let motion = if bounces > 0 {
                MotionClass::Bouncing
            } else {
                MotionClass::Flying
            };
            (catch, motion)
        };
        let is_final =
            catch.is_some_and(|c| c.time_secs - now_secs <= self.config.catch.gripper_closing_secs);
        let covariance = if self.config.covariance && solution == Solution::Refined {
            solution_covariance(
                &self.model,
                &self.measurements,
                &self.active,
                &launch,
                &refine_config,
            )
            .map(|launch_covariance| EstimateCovariance {
                launch: launch_covariance,
                catch_point_m2: (motion != MotionClass::Rolling)
                    .then(|| {
                        catch_point_covariance(
                            &self.model,
                            &launch,
                            &launch_covariance,
                            self.config.catch.catch_plane_x_m,
                            &self.config.catch,
                        )
                    })
                    .flatten(),
            })
        } else {
            None
        };
        Some(Estimate {
            p0_in_world: p0,
            v0_in_world: v0,
            spin_in_world_rad_s: launch.spin_rad_s,
            bounce_correction_mps: launch.bounce_correction_mps,
            solution,
            motion,
            catch,
            flight_residual_rms,
            rolling,
            measurements_used: used,
            measurements_rejected: rejected,
            is_final,
            covariance,
        })
    }
}

/// The catch of a rolling ball: where its path crosses the goal line (V-D).
pub(crate) fn rolling_catch(fit: &RollingFit, config: &CatchConfig) -> Option<CatchPrediction> {
    let time_secs = fit.goal_crossing_secs(config.goal_line_x_m, 0.0)?;
    Some(CatchPrediction {
        time_secs,
        point_in_world: fit.position_at(time_secs),
        velocity_in_world: fit.velocity_at(time_secs),
        bounces: 0,
    })
}

/// RMS of the norms of the active measurements.
pub(crate) fn rms_of_active(norms: &[f64], active: &[bool]) -> f64 {
    let (sum, count) = norms
        .iter()
        .zip(active)
        .filter(|(_, a)| **a)
        .fold((0.0, 0usize), |(s, c), (n, _)| (s + n * n, c + 1));
    if count == 0 {
        f64::INFINITY
    } else {
        (sum / count as f64).sqrt()
    }
}

/// Measurements an estimator makes room for when it is built: more than three seconds at
/// 140 fps, longer than any throw, so a throw does not reallocate.
pub const MEASUREMENT_CAPACITY: usize = 512;

/// Checks `measurements` before an estimator takes any of them: usable numbers, times at or
/// after `t₀`, strictly increasing from `previous_secs`, and a finite `now_secs`.
pub fn check_sequence(
    previous_secs: Option<f64>,
    measurements: &[Measurement],
    now_secs: f64,
) -> Result<(), UpdateError> {
    if !now_secs.is_finite() {
        return Err(UpdateError::NotFiniteNow { now_secs });
    }
    let mut previous = previous_secs;
    for m in measurements {
        m.validate()?;
        if m.time_secs < 0.0 {
            return Err(UpdateError::BeforeOrigin {
                time_secs: m.time_secs,
            });
        }
        if let Some(previous_secs) = previous
            && m.time_secs <= previous_secs
        {
            return Err(UpdateError::OutOfOrder {
                time_secs: m.time_secs,
                previous_secs,
            });
        }
        previous = Some(m.time_secs);
    }
    Ok(())
}
