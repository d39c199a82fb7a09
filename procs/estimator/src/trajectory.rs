//! One interface, several estimators: the process runs whichever is named, and each publishes
//! the same [`Estimate`].
//!
//! - `paper`: [`PaperEstimator`], the paper's section V;
//! - `linear`: [`LinearEstimator`], the drag-free least-squares baseline (V-A re-solved on every
//!   measurement, the authors' earlier work);
//! - `ekf`: [`EkfEstimator`], an extended Kalman filter on the ball's position and velocity with
//!   the drag and bounce model.

use serde::{Deserialize, Serialize};
use shared_types::flight::BallisticModel;
use shared_types::messages::EstimatorKind;

use crate::baseline::{LinearEstimator, LinearEstimatorConfig};
use crate::ekf::{EkfConfig, EkfEstimator};
use crate::measurement::Measurement;
use crate::paper::{
    Estimate, PaperConfig, PaperConfigError, PaperEstimator, PredictError, Prediction, UpdateError,
};

/// A trajectory estimator for one throw at a time. Time is an input (`now_secs`, seconds since
/// the throw's `t₀`), never read.
pub trait TrajectoryEstimator: Send {
    /// Which implementation this is.
    fn kind(&self) -> EstimatorKind;

    /// Takes new measurements, in time order and after those already held, and re-estimates
    /// once; the estimate, if there is one yet.
    fn update(
        &mut self,
        measurements: &[Measurement],
        now_secs: f64,
    ) -> Result<Option<Estimate>, UpdateError>;

    /// Forgets the throw, ready for the next one.
    fn reset(&mut self);

    /// Rebuilds the state of a throw in progress from its measurement history (a replacement
    /// estimator started mid-throw).
    fn rebuild(
        &mut self,
        history: &[Measurement],
        now_secs: f64,
    ) -> Result<Option<Estimate>, UpdateError> {
        self.reset();
        self.update(history, now_secs)
    }

    /// The current estimate, if any.
    fn estimate(&self) -> Option<&Estimate>;

    /// The ball predicted at `time_secs` (s since `t₀`).
    fn predict(&self, time_secs: f64) -> Result<Prediction, PredictError>;

    /// The measurements of the throw so far.
    fn measurements(&self) -> &[Measurement];

    /// The ballistic model its estimates are predicted with.
    fn model(&self) -> &BallisticModel;

    /// A copy of this estimator in its current state (to try a measurement without committing
    /// to it, or to time one update from the same state again and again).
    fn clone_box(&self) -> Box<dyn TrajectoryEstimator>;
}

impl TrajectoryEstimator for PaperEstimator {
    fn kind(&self) -> EstimatorKind {
        EstimatorKind::Paper
    }

    fn update(
        &mut self,
        measurements: &[Measurement],
        now_secs: f64,
    ) -> Result<Option<Estimate>, UpdateError> {
        self.extend(measurements, now_secs)
            .map(Option::<&_>::copied)
    }

    fn reset(&mut self) {
        PaperEstimator::reset(self);
    }

    fn estimate(&self) -> Option<&Estimate> {
        PaperEstimator::estimate(self)
    }

    fn predict(&self, time_secs: f64) -> Result<Prediction, PredictError> {
        PaperEstimator::predict(self, time_secs)
    }

    fn measurements(&self) -> &[Measurement] {
        PaperEstimator::measurements(self)
    }

    fn model(&self) -> &BallisticModel {
        PaperEstimator::model(self)
    }

    fn clone_box(&self) -> Box<dyn TrajectoryEstimator> {
        Box::new(self.clone())
    }
}

/// The implementations, by the name `--impl` takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Implementation {
    /// The paper's section V.
    Paper,
    /// The drag-free least-squares baseline.
    Linear,
    /// The extended Kalman filter with drag.
    Ekf,
}

impl Implementation {
    /// Every implementation.
    pub const ALL: [Implementation; 3] = [Self::Paper, Self::Linear, Self::Ekf];

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::Linear => "linear",
            Self::Ekf => "ekf",
        }
    }

    /// Its code on the wire.
    pub fn kind(self) -> EstimatorKind {
        match self {
            Self::Paper => EstimatorKind::Paper,
            Self::Linear => EstimatorKind::Linear,
            Self::Ekf => EstimatorKind::Ekf,
        }
    }
}

impl std::fmt::Display for Implementation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is no implementation.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown estimator implementation {0:?}: expected paper, linear or ekf")]
pub struct UnknownImplementation(pub String);

impl std::str::FromStr for Implementation {
    type Err = UnknownImplementation;
    fn from_str(name: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|i| i.name() == name)
            .ok_or_else(|| UnknownImplementation(name.to_owned()))
    }
}

/// The configuration of every implementation; an empty TOML table gives the defaults.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorsConfig {
    /// The paper's estimator.
    pub paper: PaperConfig,
    /// The drag-free baseline.
    pub linear: LinearEstimatorConfig,
    /// The Kalman filter.
    pub ekf: EkfConfig,
}

/// The estimator named `implementation`, configured by `config`.
pub fn build(
    implementation: Implementation,
    config: &EstimatorsConfig,
) -> Result<Box<dyn TrajectoryEstimator>, PaperConfigError> {
    Ok(match implementation {
        Implementation::Paper => Box::new(PaperEstimator::new(config.paper)?),
        Implementation::Linear => Box::new(LinearEstimator::new(config.linear)?),
        Implementation::Ekf => Box::new(EkfEstimator::new(config.ekf)?),
    })
}
