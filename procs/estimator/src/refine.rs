//! Nonlinear refinement (paper V-B) and the statistical reliability test (V-C).
//!
//! The cost is eq. 10 with the squared norm, as Levenberg–Marquardt needs:
//!
//! `min over p₀, v₀ of Σ_k ‖ [x̃_k^c, ỹ_k^c]ᵀ / z̃_k^c − s_k ‖²`,
//!
//! where `p̃_k^c = R_{c,k}ᵀ·(p̃_k − c_k)` (eq. 11) and `p̃_k = p̃(p₀, v₀, t_k)` comes from
//! integrating eq. 12 with the bounce of eq. 13 one sample interval after the other
//! ([`BallisticModel::advance`]). The Jacobian is by forward differences of that same
//! integration: the impact is located to round-off inside its step, so the predictions are smooth
//! in `p₀`, `v₀` on either side of a bounce and the differences are accurate to about 10⁻⁷.
//!
//! Beyond the paper, [`RefineConfig::spin`] adds the ball's spin `ω` to the unknowns: the flight
//! then bends under the spin lift of [`shared_types::flight`], which eq. 12 leaves out and a
//! thrown ball with backspin feels (decimetres over a throw). The spin along the path lifts
//! nothing and is not observable, so a weak prior residual `w·ω` keeps the solution (and its
//! covariance) defined.
//!
//! Also beyond the paper, [`RefineConfig::bounce`] adds the throw's own bounce: once enough
//! measurements follow the predicted impact, three more unknowns `δ` join the solve, added to
//! eq. 13 at the first impact (`v_out = K_b·v_in + b_b + δ`, [`BallState::bounce_correction_mps`]).
//! The model's `K_b`, `b_b` are a floor's average; a ball's spin and the spot it lands on
//! change each bounce by a few tenths of a m/s, a catch point 0.4 s later by decimetres. A prior
//! residual `w·δ` keeps the correction small until the measurements after the bounce show it.

use std::cell::RefCell;

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt, TerminationReason};
use nalgebra::{DMatrix, DVector, Dyn, Owned, Point3, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use shared_types::flight::{AdvanceError, BallState, BallisticModel, FlightPhase};

use crate::covariance::StateCovariance;
use crate::measurement::Measurement;

/// How hard Levenberg–Marquardt works on one update.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RefineConfig {
    /// Relative tolerance on the cost and on the parameters (MINPACK's ftol and xtol).
    pub tolerance: f64,
    /// Evaluations allowed per parameter and update (MINPACK's patience): 6 parameters × 20.
    pub patience: usize,
    /// Forward-difference step, relative to `max(|x_j|, 1)`.
    pub jacobian_step: f64,
    /// Beyond the paper: the detected radius as a depth measurement in the cost.
    pub radius_depth: RadiusDepthConfig,
    /// Beyond the paper: the spin as three more unknowns (module docs).
    pub spin: SpinConfig,
    /// Beyond the paper: the throw's own bounce as three more unknowns (module docs).
    pub bounce: BounceConfig,
}

impl RefineConfig {
    /// The defaults with the paper's six unknowns: for the estimators whose own model has
    /// neither spin nor a bounce of the throw's own.
    pub fn six_unknowns() -> Self {
        Self::default().without_spin().without_bounce()
    }

    /// This configuration without the spin among the unknowns.
    pub fn without_spin(self) -> Self {
        Self {
            spin: SpinConfig {
                enabled: false,
                ..self.spin
            },
            ..self
        }
    }

    /// This configuration without the bounce correction among the unknowns.
    pub fn without_bounce(self) -> Self {
        Self {
            bounce: BounceConfig {
                enabled: false,
                ..self.bounce
            },
            ..self
        }
    }
}

/// The throw's own bounce among the unknowns (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BounceConfig {
    /// Whether the bounce correction `δ` is estimated once measurements follow the impact.
    pub enabled: bool,
    /// Measurements after the predicted first impact before `δ` joins the unknowns: before,
    /// nothing observes it.
    pub min_measurements_after: usize,
    /// Weight `w` of the prior residual `w·δ` (normalised image units per m/s): 10⁻² makes a
    /// correction of 0.15 m/s, the scatter of the simulated cell's bounces about the calibrated
    /// model, cost as much as one measurement 2.3 px off. The rising ball comes at a camera
    /// that faces its bounce nearly along the line of sight, where its image barely moves: that
    /// part of `δ` stays near the model, the parts across the line of sight follow the
    /// measurements.
    pub prior_weight: f64,
    /// Largest plausible correction (m/s): a solution beyond it has fitted outliers, and is
    /// solved again without `δ`.
    pub max_mps: f64,
}

impl Default for BounceConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            min_measurements_after: 3,
            prior_weight: 1e-2,
            max_mps: 3.0,
        }
    }
}

/// The spin among the unknowns (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpinConfig {
    /// Whether the spin is estimated; off, the paper's six unknowns. On by default: in the
    /// simulated cell, whose balls leave the hand with 15 ± 10 rad/s of backspin, it takes the
    /// flying throws' median final catch point error from 9.9 to 1.3 cm and their catches from
    /// 2 to 9 of 16 (`monocatch eval --throws 16 --class flying`).
    pub enabled: bool,
    /// Weight `w` of the prior residual `w·ω` (normalised image units per rad/s): 10⁻⁵ makes a
    /// spin of 30 rad/s cost as much as one measurement 0.5 px off, so what the measurements
    /// show decides, and the unobservable part stays near zero.
    pub prior_weight: f64,
    /// Fastest plausible spin (rad/s): a solution spinning faster has fitted outliers, not lift,
    /// and the solve is made again without the spin.
    pub max_rad_s: f64,
}

impl Default for SpinConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            prior_weight: 1e-5,
            max_rad_s: 100.0,
        }
    }
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            tolerance: 1e-7,
            patience: 20,
            jacobian_step: 1e-7,
            radius_depth: RadiusDepthConfig::default(),
            spin: SpinConfig::default(),
            bounce: BounceConfig::default(),
        }
    }
}

/// The detected radius `r` as a measurement of the depth, `Z ≈ f·R/r` (beyond the paper, which
/// uses the centre only). Each measurement with a radius adds the residual
/// `w·(R/z̃_k^c − r_k/f)`: the predicted and the detected radius in normalised image units, the
/// same units as the centre's residual, so `w = σ_centre/σ_radius` weighs them by their noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RadiusDepthConfig {
    /// The weight `w`; 0 leaves the radius out (the paper's cost).
    pub weight: f64,
    /// Focal length `f` (px) that converts the detected radius.
    pub focal_px: f64,
    /// The ball's radius `R` (m).
    pub ball_radius_m: f64,
}

impl Default for RadiusDepthConfig {
    fn default() -> Self {
        Self {
            weight: 0.0,
            focal_px: 1550.0,
            ball_radius_m: 0.0425,
        }
    }
}

impl RadiusDepthConfig {
    /// Whether the radius is in the cost.
    pub fn enabled(&self) -> bool {
        self.weight > 0.0 && self.focal_px > 0.0 && self.ball_radius_m > 0.0
    }

    /// The radius residual rows of the `active` measurements.
    fn rows(&self, measurements: &[Measurement], active: &[bool]) -> usize {
        if !self.enabled() {
            return 0;
        }
        measurements
            .iter()
            .zip(active)
            .filter(|(m, a)| **a && m.radius_px.is_some())
            .count()
    }
}

/// The statistical reliability test (paper V-C).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReliabilityConfig {
    /// A measurement whose residual norm exceeds the mean by this many standard deviations is
    /// left out of the next solve. For pure noise the norms follow a Rayleigh law, and 2.5σ above
    /// the mean keeps about 99 % of them.
    pub sigma_factor: f64,
    /// Residual norms below this (normalised image units) are never outliers, so a near-perfect
    /// fit does not discard half of its measurements. 3·10⁻⁴ ≈ 0.5 px at f = 1550 px.
    pub min_threshold: f64,
    /// The test never leaves fewer measurements than this in the solve.
    pub min_inliers: usize,
    /// Solves per update: solve, test, and solve again while the test finds a measurement that
    /// arrived with this update incoherent, at most this many times. The paper solves once and
    /// leaves the exclusions to the next update; a second pass keeps a gross outlier that
    /// arrived with this frame out of the estimate published now.
    pub passes: usize,
}

impl Default for ReliabilityConfig {
    fn default() -> Self {
        Self {
            sigma_factor: 2.5,
            min_threshold: 3e-4,
            min_inliers: 10,
            passes: 2,
        }
    }
}

/// The refined initial conditions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refined {
    /// Ball centre at `t₀`, world frame (m).
    pub p0_in_world: Point3<f64>,
    /// Ball velocity at `t₀`, world frame (m/s).
    pub v0_in_world: Vector3<f64>,
    /// Spin, world frame (rad/s); zero unless estimated.
    pub spin_in_world_rad_s: Vector3<f64>,
    /// The correction of the first bounce (m/s, world); zero unless estimated.
    pub bounce_correction_mps: Vector3<f64>,
    /// Residual evaluations Levenberg–Marquardt made.
    pub evaluations: usize,
    /// Whether it met its tolerances (otherwise it ran out of patience, still improving).
    pub converged: bool,
}

impl Refined {
    /// The ball's launch state at `t₀`, spin and bounce correction included.
    pub fn launch(&self) -> BallState {
        BallState::launch_spinning(self.p0_in_world, self.v0_in_world, self.spin_in_world_rad_s)
            .with_bounce_correction(self.bounce_correction_mps)
    }
}

/// Why a refinement produced no result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RefineError {
    /// Fewer than three measurements in the solve: six unknowns need six residuals.
    #[error("refinement needs at least 3 measurements, has {have}")]
    TooFewMeasurements {
        /// Measurements in the solve.
        have: usize,
    },
    /// The starting point or an iterate made the prediction non-finite.
    #[error("refinement failed: {reason}")]
    Failed {
        /// What Levenberg–Marquardt reported.
        reason: String,
    },
}

/// What the reliability test decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reliability {
    /// Mean residual norm of the measurements used in the solve.
    pub mean: f64,
    /// Their standard deviation.
    pub std_dev: f64,
    /// The norm above which a measurement is left out of the next solve.
    pub threshold: f64,
    /// Measurements left out of the next solve.
    pub rejected: usize,
    /// Whether the test changed which measurements are in the solve.
    pub changed: bool,
}

/// The ball's predicted image coordinates for each measurement, in time order, from the launch
/// state at `t₀` (eq. 11 and 7), with the depth `z̃_k^c` (m) of each prediction; returns the ball's
/// state at the last measurement. A prediction behind the camera is projected as if 1 cm in
/// front, which keeps the cost finite and continuous while the solver moves it back into view.
pub fn predict_image(
    model: &BallisticModel,
    launch: &BallState,
    measurements: &[Measurement],
    mut each: impl FnMut(usize, Vector2<f64>, f64),
) -> Result<BallState, AdvanceError> {
    let mut state = *launch;
    for (k, m) in measurements.iter().enumerate() {
        let until = m.time_secs.max(state.time_secs);
        model.advance(&mut state, until)?;
        let in_camera = m.world_from_camera.inverse_transform_point(&state.position);
        let depth = in_camera.z.max(0.01);
        each(
            k,
            Vector2::new(in_camera.x / depth, in_camera.y / depth),
            depth,
        );
    }
    Ok(state)
}

/// The norm of every measurement's reprojection residual `‖ŝ_k − s_k‖`, into `norms`; returns
/// the ball's state at the last measurement.
pub fn residual_norms(
    model: &BallisticModel,
    launch: &BallState,
    measurements: &[Measurement],
    norms: &mut Vec<f64>,
) -> Result<BallState, AdvanceError> {
    norms.clear();
    predict_image(model, launch, measurements, |k, s, _| {
        norms.push((s - measurements[k].image_xy).norm());
    })
}

/// Minimises eq. 10 over the `active` measurements (sorted by time), from the launch state
/// `start` (its spin and bounce correction start their search when those are estimated, else
/// are ignored).
pub fn refine(
    model: &BallisticModel,
    measurements: &[Measurement],
    active: &[bool],
    start: &BallState,
    config: &RefineConfig,
) -> Result<Refined, RefineError> {
    let used = active.iter().filter(|a| **a).count();
    if used < 3 {
        return Err(RefineError::TooFewMeasurements { have: used });
    }
    let problem = FlightProblem::new(model, measurements, active, start, config);
    let solver = LevenbergMarquardt::new()
        .with_ftol(config.tolerance)
        .with_xtol(config.tolerance)
        .with_gtol(config.tolerance)
        .with_patience(config.patience.max(1));
    let (problem, report) = solver.minimize(problem);
    let converged = report.termination.was_successful();
    if !converged && report.termination != TerminationReason::LostPatience {
        return Err(RefineError::Failed {
            reason: format!("{:?}", report.termination),
        });
    }
    let x = &problem.params;
    if !x.iter().all(|v| v.is_finite()) {
        return Err(RefineError::Failed {
            reason: "the solution is not finite".into(),
        });
    }
    let launch = problem.layout.launch_of(x);
    if problem.layout.spin && launch.spin_rad_s.norm() > config.spin.max_rad_s {
        return refine(model, measurements, active, start, &config.without_spin());
    }
    if problem.layout.bounce && launch.bounce_correction_mps.norm() > config.bounce.max_mps {
        return refine(model, measurements, active, start, &config.without_bounce());
    }
    Ok(Refined {
        p0_in_world: launch.position,
        v0_in_world: launch.velocity,
        spin_in_world_rad_s: launch.spin_rad_s,
        bounce_correction_mps: launch.bounce_correction_mps,
        evaluations: report.number_of_evaluations,
        converged,
    })
}

/// The covariance of the unknowns `[p₀; v₀; ω; δ]` at a solution of eq. 10, `σ²·(JᵀJ)⁻¹`, from
/// the same forward-difference Jacobian `J` Levenberg–Marquardt uses, with the noise variance
/// estimated from the residual: `σ² = ‖r‖² / (m − n)` over its `m` measurement rows (two per
/// active measurement, three with the radius in the cost) and `n` unknowns. The rows and
/// columns of the spin or the bounce correction are zero where they are not among the unknowns.
/// `None` when fewer than four measurements are active or `JᵀJ` is singular.
pub fn solution_covariance(
    model: &BallisticModel,
    measurements: &[Measurement],
    active: &[bool],
    launch: &BallState,
    config: &RefineConfig,
) -> Option<StateCovariance> {
    let used = active.iter().filter(|a| **a).count();
    if used < 4 {
        return None;
    }
    let problem = FlightProblem::new(model, measurements, active, launch, config);
    let residuals = problem.residuals()?;
    let jacobian = problem.jacobian()?;
    let unknowns = problem.params.len();
    let measured_rows = problem.rows - problem.layout.prior_rows();
    let fit: f64 = residuals.rows(0, measured_rows).norm_squared();
    let sigma2 = fit / (measured_rows.saturating_sub(unknowns).max(1)) as f64;
    let information = jacobian.transpose() * &jacobian;
    let inverse = information.try_inverse()? * sigma2;
    let in_state = problem.layout.state_indices();
    let mut covariance = StateCovariance::zeros();
    for (i, &si) in in_state.iter().enumerate() {
        for (j, &sj) in in_state.iter().enumerate() {
            covariance[(si, sj)] = inverse[(i, j)];
        }
    }
    covariance
        .iter()
        .all(|v| v.is_finite())
        .then_some(covariance)
}

/// The reliability test (paper V-C): from the residual norms of *all* measurements after a solve,
/// marks as active for the next solve those within `mean + sigma_factor·σ` of the measurements
/// that were used. A measurement left out earlier comes back once it fits again.
pub fn reliability_test(
    norms: &[f64],
    active: &mut [bool],
    config: &ReliabilityConfig,
) -> Reliability {
    let used = || {
        norms
            .iter()
            .zip(active.iter())
            .filter(|(_, a)| **a)
            .map(|(n, _)| *n)
    };
    let count = used().count().max(1) as f64;
    let mean = used().sum::<f64>() / count;
    let std_dev = (used().map(|n| (n - mean).powi(2)).sum::<f64>() / count).sqrt();
    let threshold = (mean + config.sigma_factor * std_dev).max(config.min_threshold);
    let keep = norms.iter().filter(|n| **n <= threshold).count();
    let mut changed = false;
    if keep < config.min_inliers.min(norms.len()) {
        for a in active.iter_mut() {
            changed |= !*a;
            *a = true;
        }
        return Reliability {
            mean,
            std_dev,
            threshold: f64::INFINITY,
            rejected: 0,
            changed,
        };
    }
    for (a, n) in active.iter_mut().zip(norms) {
        let admit = *n <= threshold;
        changed |= *a != admit;
        *a = admit;
    }
    Reliability {
        mean,
        std_dev,
        threshold,
        rejected: norms.len() - keep,
        changed,
    }
}

/// Which unknowns beyond `[p₀; v₀]` a solve has: the spin `ω`, then the bounce correction `δ`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Layout {
    spin: bool,
    bounce: bool,
}

impl Layout {
    /// The unknowns for a solve from `start`: the bounce correction only once the measurements
    /// show the ball after its predicted first impact (module docs), and only while the ball
    /// flies on from it: a ball the model lands on the floor rolls, which the rolling
    /// hypothesis (V-D), not three more unknowns of the flight, is there to fit.
    fn of(
        model: &BallisticModel,
        measurements: &[Measurement],
        active: &[bool],
        start: &BallState,
        config: &RefineConfig,
    ) -> Self {
        // A correction already fitted stays among the unknowns, so that the covariance of a
        // solution is taken over the unknowns it was solved for.
        let fitted = start.bounce_correction_mps != Vector3::zeros();
        let bounce = config.bounce.enabled
            && (fitted || seen_after_bounce(model, measurements, active, start, config));
        Self {
            spin: config.spin.enabled,
            bounce,
        }
    }

    /// Where each unknown sits in a state's `[p; v; ω; δ]` (the covariance's order).
    fn state_indices(&self) -> Vec<usize> {
        let mut indices: Vec<usize> = (0..6).collect();
        if self.spin {
            indices.extend(6..9);
        }
        if self.bounce {
            indices.extend(9..12);
        }
        indices
    }

    /// The unknowns at `start`.
    fn params_of(&self, start: &BallState) -> DVector<f64> {
        let mut x = Vec::with_capacity(12);
        x.extend(start.position.iter());
        x.extend(start.velocity.iter());
        if self.spin {
            x.extend(start.spin_rad_s.iter());
        }
        if self.bounce {
            x.extend(start.bounce_correction_mps.iter());
        }
        DVector::from_vec(x)
    }

    /// The launch state of the unknowns `x`.
    fn launch_of(&self, x: &DVector<f64>) -> BallState {
        let three = |at: usize| Vector3::new(x[at], x[at + 1], x[at + 2]);
        let spin = if self.spin {
            three(6)
        } else {
            Vector3::zeros()
        };
        let bounce_at = if self.spin { 9 } else { 6 };
        let bounce = if self.bounce {
            three(bounce_at)
        } else {
            Vector3::zeros()
        };
        BallState::launch_spinning(Point3::new(x[0], x[1], x[2]), three(3), spin)
            .with_bounce_correction(bounce)
    }

    /// Rows of the priors, at the end: the spin's, then the bounce correction's.
    fn prior_rows(&self) -> usize {
        3 * (usize::from(self.spin) + usize::from(self.bounce))
    }
}

/// Whether at least `min_measurements_after` active measurements follow the ball's first
/// predicted impact from `start`, and the ball still flies at the last of them.
fn seen_after_bounce(
    model: &BallisticModel,
    measurements: &[Measurement],
    active: &[bool],
    start: &BallState,
    config: &RefineConfig,
) -> bool {
    let mut state = *start;
    let mut after = 0;
    for (m, a) in measurements.iter().zip(active) {
        let until = m.time_secs.max(state.time_secs);
        if model.advance(&mut state, until).is_err() {
            return false;
        }
        if *a && state.bounces > 0 {
            after += 1;
        }
    }
    after >= config.bounce.min_measurements_after && state.phase == FlightPhase::Airborne
}

/// Eq. 10 as a least-squares problem over `[p₀; v₀]`, and `ω`, `δ` where the layout has them,
/// with their priors' rows last.
struct FlightProblem<'a> {
    model: &'a BallisticModel,
    measurements: &'a [Measurement],
    active: &'a [bool],
    layout: Layout,
    rows: usize,
    params: DVector<f64>,
    jacobian_step: f64,
    radius_depth: RadiusDepthConfig,
    spin_prior_weight: f64,
    bounce_prior_weight: f64,
    /// The residuals last computed and where: the solver asks for the Jacobian at the point
    /// whose residuals it has just evaluated, and the forward differences reuse them.
    last: RefCell<Option<(DVector<f64>, DVector<f64>)>>,
}

impl<'a> FlightProblem<'a> {
    fn new(
        model: &'a BallisticModel,
        measurements: &'a [Measurement],
        active: &'a [bool],
        start: &BallState,
        config: &RefineConfig,
    ) -> Self {
        let used = active.iter().filter(|a| **a).count();
        let layout = Layout::of(model, measurements, active, start, config);
        Self {
            model,
            measurements,
            active,
            layout,
            rows: 2 * used + config.radius_depth.rows(measurements, active) + layout.prior_rows(),
            params: layout.params_of(start),
            jacobian_step: config.jacobian_step,
            radius_depth: config.radius_depth,
            spin_prior_weight: config.spin.prior_weight,
            bounce_prior_weight: config.bounce.prior_weight,
            last: RefCell::new(None),
        }
    }

    /// Residuals `ŝ_k − s_k` of the active measurements at `x`, into `out` (2 rows each, and a
    /// third for the radius when it is in the cost), then the priors'.
    fn residuals_into(&self, x: &DVector<f64>, out: &mut [f64]) -> Option<()> {
        let launch = self.layout.launch_of(x);
        let radius = self.radius_depth;
        let with_radius = radius.enabled();
        let mut row = 0;
        predict_image(self.model, &launch, self.measurements, |k, s, depth| {
            let m = &self.measurements[k];
            if self.active[k] {
                let r = s - m.image_xy;
                out[row] = r.x;
                out[row + 1] = r.y;
                row += 2;
                if let (true, Some(radius_px)) = (with_radius, m.radius_px) {
                    out[row] = radius.weight
                        * (radius.ball_radius_m / depth - radius_px / radius.focal_px);
                    row += 1;
                }
            }
        })
        .ok()?;
        if self.layout.spin {
            for i in 0..3 {
                out[row + i] = self.spin_prior_weight * launch.spin_rad_s[i];
            }
            row += 3;
        }
        if self.layout.bounce {
            for i in 0..3 {
                out[row + i] = self.bounce_prior_weight * launch.bounce_correction_mps[i];
            }
        }
        out.iter().all(|v| v.is_finite()).then_some(())
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for FlightProblem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.params.copy_from(x);
    }

    fn params(&self) -> DVector<f64> {
        self.params.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        let mut r = DVector::zeros(self.rows);
        self.residuals_into(&self.params, r.as_mut_slice())?;
        *self.last.borrow_mut() = Some((self.params.clone(), r.clone()));
        Some(r)
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let cached = self
            .last
            .borrow_mut()
            .take()
            .filter(|(at, _)| *at == self.params);
        let base = match cached {
            Some((_, base)) => base,
            None => {
                let mut base = DVector::zeros(self.rows);
                self.residuals_into(&self.params, base.as_mut_slice())?;
                base
            }
        };
        let n = self.params.len();
        let mut jacobian = DMatrix::zeros(self.rows, n);
        let mut shifted = DVector::zeros(self.rows);
        let mut x = self.params.clone();
        for j in 0..n {
            let h = self.jacobian_step * self.params[j].abs().max(1.0);
            x[j] = self.params[j] + h;
            // The step actually taken, after rounding.
            let h = x[j] - self.params[j];
            self.residuals_into(&x, shifted.as_mut_slice())?;
            x[j] = self.params[j];
            let mut column = jacobian.column_mut(j);
            column.copy_from(&((&shifted - &base) / h));
        }
        Some(jacobian)
    }
}
