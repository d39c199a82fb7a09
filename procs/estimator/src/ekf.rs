//! An extended Kalman filter on the ball's position and velocity, in the style of Frese et al.
//! (2001), with the paper's drag and bounce model.
//!
//! State `x = [p; v]` (world frame) at the time of the last measurement, covariance `P`.
//!
//! - **Start**: a monocular filter cannot start from one ray, so the first `n_l` measurements are
//!   fitted in a batch (the linear solution of V-A refined by eq. 10, with the reliability test
//!   of V-C), which gives `p₀`, `v₀` at `t₀`; the filter starts there with a broad covariance
//!   and runs over every measurement from `t₀` on.
//! - **Predict** from `t_{k−1}` to `t_k`: `x⁻ = φ(x)` integrates eq. 12 ([`BallisticModel::advance`],
//!   which applies eq. 13 at the predicted floor contact); `F = ∂φ/∂x` by forward differences of
//!   the same integration, so it carries the bounce; `P⁻ = F·P·Fᵀ + Q`, `Q` the white-noise
//!   acceleration of spectral density `q²`: `Q = q²·[Δt³/3·I, Δt²/2·I; Δt²/2·I, Δt·I]`.
//! - **Update** with `s_k`: `h(x) = [x^c/z^c, y^c/z^c]`, `p^c = R_{c,k}ᵀ·(p − c_k)` (eq. 11 and 7),
//!   `H = [∂h/∂p, 0]`, `S = H·P⁻·Hᵀ + σ²·I`; a measurement whose Mahalanobis distance
//!   `yᵀ·S⁻¹·y` exceeds the gate is rejected (the filter's counterpart of V-C), unless too many in
//!   a row were; then `K = P⁻·Hᵀ·S⁻¹`, `x = x⁻ + K·y`, `P` in Joseph form.
//! - **Publish**: the current state is carried back to `t₀` ([`crate::rewind`]) for `p₀`, `v₀`,
//!   and `Φ⁻¹·P·Φ⁻ᵀ` (`Φ` the product of the `F`s since `t₀`) is their covariance; the catch is
//!   searched forwards from the current state.

use nalgebra::{Matrix2, Matrix6, Point3, SMatrix, Vector2, Vector3, Vector6};
use serde::{Deserialize, Serialize};
use shared_types::flight::{BallState, BallisticModel, FlightConfig};
use shared_types::messages::{EstimatorKind, MotionClass};

use crate::catch::{CatchConfig, flight_crossing};
use crate::covariance::{EstimateCovariance, catch_point_covariance, of_position_velocity};
use crate::linear::{LinearConfig, fit_drag_free};
use crate::measurement::Measurement;
use crate::paper::{
    Estimate, MEASUREMENT_CAPACITY, PaperConfigError, PredictError, Prediction, Solution,
    UpdateError, check_sequence, rms_of_active, rolling_catch,
};
use crate::refine::{RefineConfig, ReliabilityConfig, refine, reliability_test, residual_norms};
use crate::rewind::rewind;
use crate::rolling::{RollingConfig, RollingTest};
use crate::trajectory::TrajectoryEstimator;

/// Configuration of the Kalman filter; an empty TOML table gives the defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EkfConfig {
    /// The ballistic model (eq. 12, 13).
    pub flight: FlightConfig,
    /// The linear start (V-A).
    pub linear: LinearConfig,
    /// The reliability test of the start and of the rolling hypothesis (V-C).
    pub reliability: ReliabilityConfig,
    /// Rolling detection (V-D).
    pub rolling: RollingConfig,
    /// Catch plane, goal line and the end of estimation.
    pub catch: CatchConfig,
    /// As [`PaperConfig::max_off_floor_fraction`](crate::PaperConfig::max_off_floor_fraction).
    pub max_off_floor_fraction: f64,
    /// Standard deviation of the start's position (m): the drag-free start is biased by drag.
    pub initial_position_sigma_m: f64,
    /// Standard deviation of the start's velocity (m/s).
    pub initial_velocity_sigma_mps: f64,
    /// Spectral density `q` of the white-noise acceleration (m/s²/√Hz): what eq. 12 leaves out
    /// (spin, wind). Small, since the model is good over a throw.
    pub acceleration_noise: f64,
    /// Standard deviation of a measured centre (normalised image units); 3·10⁻⁴ ≈ 0.5 px at
    /// f = 1550 px.
    pub image_sigma: f64,
    /// Mahalanobis gate `yᵀ·S⁻¹·y` above which a measurement is rejected (χ² with 2 degrees of
    /// freedom: 16 keeps 99.97 % of good ones).
    pub gate_chi2: f64,
    /// After this many rejections in a row the next measurement is taken whatever its distance,
    /// so a filter that has lost the ball comes back to it.
    pub max_consecutive_rejections: usize,
    /// Compute the covariance of `p₀`, `v₀` and of the catch point.
    pub covariance: bool,
}

impl Default for EkfConfig {
    fn default() -> Self {
        Self {
            flight: FlightConfig::default(),
            linear: LinearConfig::default(),
            reliability: ReliabilityConfig::default(),
            rolling: RollingConfig::default(),
            catch: CatchConfig::default(),
            max_off_floor_fraction: 0.2,
            initial_position_sigma_m: 0.3,
            initial_velocity_sigma_mps: 1.0,
            acceleration_noise: 0.05,
            image_sigma: 3e-4,
            gate_chi2: 16.0,
            max_consecutive_rejections: 8,
            covariance: true,
        }
    }
}

/// The filter's belief.
#[derive(Debug, Clone, Copy)]
struct Filter {
    state: BallState,
    covariance: Matrix6<f64>,
    /// `Φ = ∂x(t)/∂x(t₀)`, the product of the transition Jacobians.
    transition: Matrix6<f64>,
    /// Measurements processed (the index of the next one).
    processed: usize,
    consecutive_rejections: usize,
}

/// The Kalman filter for one throw (see the module documentation).
#[derive(Debug, Clone)]
pub struct EkfEstimator {
    config: EkfConfig,
    model: BallisticModel,
    /// Eq. 9 for the start.
    free_model: BallisticModel,
    measurements: Vec<Measurement>,
    /// Which measurements the filter took (the start's reliability test, then the gate).
    accepted: Vec<bool>,
    norms: Vec<f64>,
    rolling: RollingTest,
    filter: Option<Filter>,
    estimate: Option<Estimate>,
}

impl EkfEstimator {
    /// A filter waiting for the first measurement of a throw.
    pub fn new(config: EkfConfig) -> Result<Self, PaperConfigError> {
        let model = BallisticModel::new(&config.flight)?;
        let free_model = BallisticModel::new(&FlightConfig {
            drag_coefficient: 0.0,
            ..config.flight
        })?;
        for (field, value) in [
            (
                "ekf.initial_position_sigma_m",
                config.initial_position_sigma_m,
            ),
            (
                "ekf.initial_velocity_sigma_mps",
                config.initial_velocity_sigma_mps,
            ),
            ("ekf.image_sigma", config.image_sigma),
            ("ekf.gate_chi2", config.gate_chi2),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(PaperConfigError::OutOfRange {
                    field,
                    value,
                    expected: "a positive number",
                });
            }
        }
        if !(config.acceleration_noise.is_finite() && config.acceleration_noise >= 0.0) {
            return Err(PaperConfigError::OutOfRange {
                field: "ekf.acceleration_noise",
                value: config.acceleration_noise,
                expected: "a number ≥ 0",
            });
        }
        Ok(Self {
            config,
            model,
            free_model,
            measurements: Vec::with_capacity(MEASUREMENT_CAPACITY),
            accepted: Vec::with_capacity(MEASUREMENT_CAPACITY),
            norms: Vec::with_capacity(MEASUREMENT_CAPACITY),
            rolling: RollingTest::with_capacity(MEASUREMENT_CAPACITY),
            filter: None,
            estimate: None,
        })
    }

    /// Which measurements the filter took.
    pub fn admitted(&self) -> &[bool] {
        &self.accepted
    }

    /// The filter's current state and its time, once started.
    pub fn current_state(&self) -> Option<&BallState> {
        self.filter.as_ref().map(|f| &f.state)
    }

    /// The start: the linear solution on the first `n_l` measurements, refined by
    /// Levenberg–Marquardt on eq. 10 and solved again without those the reliability test finds
    /// incoherent (a monocular batch start: a drag-free fit through gross outliers can miss by
    /// metres, and a filter started there never recovers).
    fn start(&mut self) -> Option<Filter> {
        let n = self.config.linear.min_measurements.max(3);
        let first = &self.measurements[..n];
        let fit = fit_drag_free(first, &self.free_model.gravity(), &self.config.linear).ok()?;
        let mut p0v0 = Some((fit.p0_in_world, fit.v0_in_world));
        for _ in 0..self.config.reliability.passes.max(1) + 1 {
            let (p0, v0) = p0v0?;
            let refined = refine(
                &self.model,
                first,
                &self.accepted[..n],
                &BallState::launch(p0, v0),
                &RefineConfig::six_unknowns(),
            )
            .ok()?;
            let (p0, v0) = (refined.p0_in_world, refined.v0_in_world);
            p0v0 = Some((p0, v0));
            residual_norms(
                &self.model,
                &BallState::launch(p0, v0),
                first,
                &mut self.norms,
            )
            .ok()?;
            let test = reliability_test(
                &self.norms,
                &mut self.accepted[..n],
                &self.config.reliability,
            );
            if !test.changed {
                break;
            }
        }
        let (p0, v0) = p0v0?;
        let (sp, sv) = (
            self.config.initial_position_sigma_m.powi(2),
            self.config.initial_velocity_sigma_mps.powi(2),
        );
        Some(Filter {
            state: BallState::launch(p0, v0),
            covariance: Matrix6::from_diagonal(&Vector6::new(sp, sp, sp, sv, sv, sv)),
            transition: Matrix6::identity(),
            processed: 0,
            consecutive_rejections: 0,
        })
    }

    /// Predicts `filter` to `time_secs` (eq. 12, 13) and returns `F`.
    fn predict_to(&self, filter: &mut Filter, time_secs: f64) -> Option<Matrix6<f64>> {
        let before = filter.state;
        let dt = time_secs - before.time_secs;
        self.model.advance(&mut filter.state, time_secs).ok()?;
        let mean = as_vector(&filter.state);
        let mut f = Matrix6::zeros();
        let x = as_vector(&before);
        for j in 0..6 {
            let mut shifted = before;
            let mut xj = x;
            let h = 1e-6 * x[j].abs().max(1.0);
            xj[j] += h;
            set_vector(&mut shifted, &xj);
            self.model.advance(&mut shifted, time_secs).ok()?;
            f.set_column(j, &((as_vector(&shifted) - mean) / (xj[j] - x[j])));
        }
        let q2 = self.config.acceleration_noise.powi(2);
        let mut q = Matrix6::zeros();
        for i in 0..3 {
            q[(i, i)] = q2 * dt.powi(3) / 3.0;
            q[(i, i + 3)] = q2 * dt * dt / 2.0;
            q[(i + 3, i)] = q2 * dt * dt / 2.0;
            q[(i + 3, i + 3)] = q2 * dt;
        }
        filter.covariance = f * filter.covariance * f.transpose() + q;
        filter.transition = f * filter.transition;
        Some(f)
    }

    /// The measurement update with `m`; whether it was taken.
    fn correct(&self, filter: &mut Filter, m: &Measurement, force: bool) -> bool {
        let rotation_t = m.world_from_camera.rotation.inverse();
        let in_camera = m
            .world_from_camera
            .inverse_transform_point(&filter.state.position);
        if in_camera.z <= 0.01 {
            return false;
        }
        let (x, y, z) = (in_camera.x, in_camera.y, in_camera.z);
        let predicted = Vector2::new(x / z, y / z);
        let d_h_d_pc =
            SMatrix::<f64, 2, 3>::new(1.0 / z, 0.0, -x / (z * z), 0.0, 1.0 / z, -y / (z * z));
        let d_h_d_p = d_h_d_pc * rotation_t.to_rotation_matrix().matrix();
        let mut h = SMatrix::<f64, 2, 6>::zeros();
        h.fixed_view_mut::<2, 3>(0, 0).copy_from(&d_h_d_p);
        let r = Matrix2::identity() * self.config.image_sigma.powi(2);
        let s = h * filter.covariance * h.transpose() + r;
        let Some(s_inv) = s.try_inverse() else {
            return false;
        };
        let innovation = m.image_xy - predicted;
        let distance = (innovation.transpose() * s_inv * innovation)[(0, 0)];
        // NaN fails the gate too.
        let within_gate = distance <= self.config.gate_chi2;
        if !force && !within_gate {
            return false;
        }
        let k = filter.covariance * h.transpose() * s_inv;
        let mut x_new = as_vector(&filter.state) + k * innovation;
        if !x_new.iter().all(|v| v.is_finite()) {
            return false;
        }
        // A ball on the floor stays on it.
        if filter.state.phase == shared_types::flight::FlightPhase::Grounded {
            x_new[2] = filter.state.position.z;
            x_new[5] = 0.0;
        }
        set_vector(&mut filter.state, &x_new);
        let i_kh = Matrix6::identity() - k * h;
        filter.covariance = i_kh * filter.covariance * i_kh.transpose() + k * r * k.transpose();
        true
    }

    /// Runs the filter over the measurements it has not processed.
    fn run(&mut self, filter: &mut Filter) -> Option<()> {
        let start_end = self.config.linear.min_measurements.max(3);
        while filter.processed < self.measurements.len() {
            let k = filter.processed;
            let m = self.measurements[k];
            self.predict_to(filter, m.time_secs.max(filter.state.time_secs))?;
            // The start's reliability test has spoken for its measurements.
            let excluded_by_start = k < start_end && !self.accepted[k];
            if !excluded_by_start {
                let force = filter.consecutive_rejections >= self.config.max_consecutive_rejections;
                let taken = self.correct(filter, &m, force);
                self.accepted[k] = taken;
                if taken {
                    filter.consecutive_rejections = 0;
                } else {
                    filter.consecutive_rejections += 1;
                }
            }
            filter.processed += 1;
        }
        Some(())
    }

    fn estimate_now(&mut self, now_secs: f64) -> Option<Estimate> {
        let mut filter = match self.filter {
            Some(f) => f,
            None if self.measurements.len() < self.config.linear.min_measurements.max(3) => {
                return None;
            }
            None => self.start()?,
        };
        self.run(&mut filter)?;
        self.filter = Some(filter);
        let state = filter.state;
        let (p0, v0) = rewind(
            &self.model,
            &state,
            0.0,
            self.config.flight.landing_speed_mps,
        )
        .ok()?;
        // The flight residual on every measurement, from p₀, v₀, as the paper's estimator
        // computes it, so the rolling test compares like with like.
        residual_norms(
            &self.model,
            &BallState::launch(p0, v0),
            &self.measurements,
            &mut self.norms,
        )
        .ok()?;
        let flight_residual_rms = rms_of_active(&self.norms, &self.accepted);
        let used = self.accepted.iter().filter(|a| **a).count();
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
        let plane_x_m = catch_config.catch_plane_x_m;
        let (catch, motion) = if is_rolling {
            let catch = rolling.and_then(|r| rolling_catch(&r, catch_config));
            (catch, MotionClass::Rolling)
        } else {
            let start = if state.position.x > plane_x_m {
                state
            } else {
                BallState::launch(p0, v0)
            };
            let (catch, bounces) =
                flight_crossing(&self.model, &start, plane_x_m, catch_config).unwrap_or((None, 0));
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
            filter
                .transition
                .try_inverse()
                .map(|back| back * filter.covariance * back.transpose())
                .filter(|c| c.iter().all(|v| v.is_finite()))
                .map(|p0_v0| EstimateCovariance {
                    launch: of_position_velocity(&p0_v0),
                    catch_point_m2: (motion != MotionClass::Rolling
                        && state.position.x > plane_x_m)
                        .then(|| {
                            catch_point_covariance(
                                &self.model,
                                &state,
                                &of_position_velocity(&filter.covariance),
                                plane_x_m,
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
            spin_in_world_rad_s: Vector3::zeros(),
            bounce_correction_mps: Vector3::zeros(),
            solution: Solution::Filtered,
            motion,
            catch,
            flight_residual_rms,
            rolling,
            measurements_used: used,
            measurements_rejected: self.measurements.len() - used,
            is_final,
            covariance,
        })
    }
}

/// `[p; v]` of a state.
fn as_vector(state: &BallState) -> Vector6<f64> {
    let (p, v) = (state.position, state.velocity);
    Vector6::new(p.x, p.y, p.z, v.x, v.y, v.z)
}

/// Sets `[p; v]` of a state.
fn set_vector(state: &mut BallState, x: &Vector6<f64>) {
    state.position = Point3::new(x[0], x[1], x[2]);
    state.velocity = Vector3::new(x[3], x[4], x[5]);
}

impl TrajectoryEstimator for EkfEstimator {
    fn kind(&self) -> EstimatorKind {
        EstimatorKind::Ekf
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
        self.measurements.extend_from_slice(measurements);
        self.accepted.resize(self.measurements.len(), true);
        if self.estimate.is_some_and(|e| e.is_final) {
            return Ok(self.estimate);
        }
        if let Some(estimate) = self.estimate_now(now_secs) {
            self.estimate = Some(estimate);
        }
        Ok(self.estimate)
    }

    fn reset(&mut self) {
        self.measurements.clear();
        self.accepted.clear();
        self.rolling.clear();
        self.filter = None;
        self.estimate = None;
    }

    fn estimate(&self) -> Option<&Estimate> {
        self.estimate.as_ref()
    }

    fn predict(&self, time_secs: f64) -> Result<Prediction, PredictError> {
        let estimate = self.estimate.as_ref().ok_or(PredictError::NoEstimate)?;
        let start = match &self.filter {
            Some(f) if f.state.time_secs <= time_secs => f.state,
            _ => estimate.launch(),
        };
        estimate.predict_from(&self.model, &start, time_secs)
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
