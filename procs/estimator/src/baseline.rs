//! The drag-free least-squares baseline (the authors' earlier estimator): the linear solution
//! of V-A (eq. 8–9) re-solved on all measurements at every update, with no drag and no
//! nonlinear refinement. The reliability test (V-C) is applied to the reprojection residuals of
//! the parabola, and the same rolling hypothesis (V-D) and catch prediction as the paper's
//! estimator, on the drag-free model with the bounce of eq. 13.

use serde::{Deserialize, Serialize};
use shared_types::flight::{BallState, BallisticModel, FlightConfig};
use shared_types::messages::{EstimatorKind, MotionClass};

use crate::catch::{CatchConfig, flight_crossing};
use crate::covariance::{EstimateCovariance, catch_point_covariance};
use crate::linear::{LinearConfig, LinearError, fit_drag_free};
use crate::measurement::Measurement;
use crate::paper::{
    Estimate, MEASUREMENT_CAPACITY, PaperConfigError, PredictError, Prediction, Solution,
    UpdateError, check_sequence, rms_of_active, rolling_catch,
};
use crate::refine::{
    RefineConfig, ReliabilityConfig, reliability_test, residual_norms, solution_covariance,
};
use crate::rolling::{RollingConfig, RollingTest};
use crate::trajectory::TrajectoryEstimator;

/// Configuration of the drag-free baseline; an empty TOML table gives the paper's values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinearEstimatorConfig {
    /// Gravity, floor and bounce (eq. 13); the drag coefficient is ignored (taken as 0).
    pub flight: FlightConfig,
    /// The linear solution (V-A).
    pub linear: LinearConfig,
    /// The reliability test (V-C) on the parabola's reprojection residuals.
    pub reliability: ReliabilityConfig,
    /// Rolling detection (V-D).
    pub rolling: RollingConfig,
    /// Catch plane, goal line and the end of estimation.
    pub catch: CatchConfig,
    /// As [`PaperConfig::max_off_floor_fraction`](crate::PaperConfig::max_off_floor_fraction).
    pub max_off_floor_fraction: f64,
    /// Compute the covariance of `p₀`, `v₀` and of the catch point (off by default, as for the
    /// paper's estimator: it costs as much again as the update).
    pub covariance: bool,
}

impl Default for LinearEstimatorConfig {
    fn default() -> Self {
        Self {
            flight: FlightConfig::default(),
            linear: LinearConfig::default(),
            reliability: ReliabilityConfig::default(),
            rolling: RollingConfig::default(),
            catch: CatchConfig::default(),
            max_off_floor_fraction: 0.2,
            covariance: false,
        }
    }
}

/// The drag-free baseline for one throw (see the module documentation).
#[derive(Debug, Clone)]
pub struct LinearEstimator {
    config: LinearEstimatorConfig,
    /// The drag-free model: eq. 9 between bounces, eq. 13 at them.
    model: BallisticModel,
    measurements: Vec<Measurement>,
    active: Vec<bool>,
    /// The active measurements, gathered for the linear solve.
    scratch: Vec<Measurement>,
    norms: Vec<f64>,
    rolling: RollingTest,
    estimate: Option<Estimate>,
    last_error: Option<LinearError>,
}

impl LinearEstimator {
    /// A baseline waiting for the first measurement of a throw.
    pub fn new(config: LinearEstimatorConfig) -> Result<Self, PaperConfigError> {
        let flight = FlightConfig {
            drag_coefficient: 0.0,
            ..config.flight
        };
        let model = BallisticModel::new(&flight)?;
        if config.linear.max_condition_number.is_nan() || config.linear.max_condition_number < 1.0 {
            return Err(PaperConfigError::OutOfRange {
                field: "linear.linear.max_condition_number",
                value: config.linear.max_condition_number,
                expected: "a number ≥ 1",
            });
        }
        Ok(Self {
            config,
            model,
            measurements: Vec::with_capacity(MEASUREMENT_CAPACITY),
            active: Vec::with_capacity(MEASUREMENT_CAPACITY),
            scratch: Vec::with_capacity(MEASUREMENT_CAPACITY),
            norms: Vec::with_capacity(MEASUREMENT_CAPACITY),
            rolling: RollingTest::with_capacity(MEASUREMENT_CAPACITY),
            estimate: None,
            last_error: None,
        })
    }

    /// Why the last linear solve was refused, if it was.
    pub fn last_error(&self) -> Option<&LinearError> {
        self.last_error.as_ref()
    }

    /// Which measurements the reliability test admits to the next solve.
    pub fn admitted(&self) -> &[bool] {
        &self.active
    }

    /// The linear solve on the active measurements.
    fn solve(&mut self) -> Result<(nalgebra::Point3<f64>, nalgebra::Vector3<f64>), LinearError> {
        self.scratch.clear();
        self.scratch.extend(
            self.measurements
                .iter()
                .zip(&self.active)
                .filter(|(_, a)| **a)
                .map(|(m, _)| *m),
        );
        // n_l was checked on all measurements; the reliability test may leave fewer.
        let linear = LinearConfig {
            min_measurements: 3,
            ..self.config.linear
        };
        let fit = fit_drag_free(&self.scratch, &self.model.gravity(), &linear)?;
        Ok((fit.p0_in_world, fit.v0_in_world))
    }

    fn estimate_now(&mut self, now_secs: f64, tested_before: usize) -> Option<Estimate> {
        if self.measurements.len() < self.config.linear.min_measurements {
            return None;
        }
        let mut solved = None;
        let mut rejected = 0;
        for _ in 0..self.config.reliability.passes.max(1) {
            match self.solve() {
                Ok(p0v0) => {
                    self.last_error = None;
                    solved = Some(p0v0);
                }
                Err(error) => {
                    self.last_error = Some(error);
                    break;
                }
            }
            let (p0, v0) = solved?;
            residual_norms(
                &self.model,
                &BallState::launch(p0, v0),
                &self.measurements,
                &mut self.norms,
            )
            .ok()?;
            rejected =
                reliability_test(&self.norms, &mut self.active, &self.config.reliability).rejected;
            if !self.active[tested_before..].iter().any(|a| !a) {
                break;
            }
        }
        let (p0, v0) = match solved {
            Some(p0v0) => p0v0,
            // Keep the previous estimate while the solve is refused.
            None => return self.estimate,
        };
        let used = self.active.iter().filter(|a| **a).count();
        let flight_residual_rms = rms_of_active(&self.norms, &self.active);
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
        let catch_config = &self.config.catch;
        let (catch, motion) = if is_rolling {
            let catch = rolling.and_then(|r| rolling_catch(&r, catch_config));
            (catch, MotionClass::Rolling)
        } else {
            let launch = BallState::launch(p0, v0);
            let (catch, bounces) = flight_crossing(
                &self.model,
                &launch,
                catch_config.catch_plane_x_m,
                catch_config,
            )
            .unwrap_or((None, 0));
            let motion = if bounces > 0 {
                MotionClass::Bouncing
            } else {
                MotionClass::Flying
            };
            (catch, motion)
        };
        let is_final =
            catch.is_some_and(|c| c.time_secs - now_secs <= catch_config.gripper_closing_secs);
        let covariance = if self.config.covariance {
            solution_covariance(
                &self.model,
                &self.measurements,
                &self.active,
                &BallState::launch(p0, v0),
                &RefineConfig::six_unknowns(),
            )
            .map(|launch_covariance| EstimateCovariance {
                launch: launch_covariance,
                catch_point_m2: (motion != MotionClass::Rolling)
                    .then(|| {
                        catch_point_covariance(
                            &self.model,
                            &BallState::launch(p0, v0),
                            &launch_covariance,
                            catch_config.catch_plane_x_m,
                            catch_config,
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
            spin_in_world_rad_s: nalgebra::Vector3::zeros(),
            bounce_correction_mps: nalgebra::Vector3::zeros(),
            solution: Solution::Linear,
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

impl TrajectoryEstimator for LinearEstimator {
    fn kind(&self) -> EstimatorKind {
        EstimatorKind::Linear
    }

    fn update(
        &mut self,
        measurements: &[Measurement],
        now_secs: f64,
    ) -> Result<Option<Estimate>, UpdateError> {
        check_sequence(
            self.measurements.last().map(|m| m.time_secs),
            measurements,
            now_secs,
        )?;
        let tested_before = self.measurements.len();
        self.measurements.extend_from_slice(measurements);
        self.active.resize(self.measurements.len(), true);
        if self.estimate.is_some_and(|e| e.is_final) {
            return Ok(self.estimate);
        }
        self.estimate = self.estimate_now(now_secs, tested_before);
        Ok(self.estimate)
    }

    fn reset(&mut self) {
        self.measurements.clear();
        self.active.clear();
        self.rolling.clear();
        self.estimate = None;
        self.last_error = None;
    }

    fn estimate(&self) -> Option<&Estimate> {
        self.estimate.as_ref()
    }

    fn predict(&self, time_secs: f64) -> Result<Prediction, PredictError> {
        let estimate = self.estimate.as_ref().ok_or(PredictError::NoEstimate)?;
        estimate.predict_from(&self.model, &estimate.launch(), time_secs)
    }

    fn model(&self) -> &BallisticModel {
        &self.model
    }

    fn measurements(&self) -> &[Measurement] {
        &self.measurements
    }

    fn clone_box(&self) -> Box<dyn TrajectoryEstimator> {
        Box::new(self.clone())
    }
}
