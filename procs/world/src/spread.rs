//! The two distributions a scenario draws from.

use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal, StandardUniform};
use serde::{Deserialize, Serialize};

/// Normal spread around a nominal value, truncated at ±3 standard deviations (clamped, not
/// redrawn, so every draw takes exactly one normal variate). Written `{ mean = …, sd = … }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NormalSpread {
    /// Nominal value.
    pub mean: f64,
    /// Standard deviation (≥ 0; 0 fixes the value).
    pub sd: f64,
}

impl NormalSpread {
    /// A spread of `sd` around `mean`.
    #[must_use]
    pub const fn new(mean: f64, sd: f64) -> Self {
        Self { mean, sd }
    }

    /// A value that does not vary.
    #[must_use]
    pub const fn fixed(value: f64) -> Self {
        Self {
            mean: value,
            sd: 0.0,
        }
    }

    /// One draw.
    pub fn sample(&self, rng: &mut ChaCha8Rng) -> f64 {
        let z: f64 = StandardNormal.sample(rng);
        self.mean + self.sd * z.clamp(-3.0, 3.0)
    }

    /// The smallest and largest values a draw can take.
    #[must_use]
    pub fn bounds(&self) -> (f64, f64) {
        (self.mean - 3.0 * self.sd, self.mean + 3.0 * self.sd)
    }

    /// Why the spread is malformed, if it is.
    #[must_use]
    pub fn problem(&self) -> Option<&'static str> {
        if !self.mean.is_finite() || !self.sd.is_finite() {
            Some("mean and sd must be finite")
        } else if self.sd < 0.0 {
            Some("sd must not be negative")
        } else {
            None
        }
    }
}

/// Uniform draw from an interval. Written `{ min = …, max = … }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UniformRange {
    /// Lower end.
    pub min: f64,
    /// Upper end (≥ min; equal fixes the value).
    pub max: f64,
}

impl UniformRange {
    /// The interval [min, max].
    #[must_use]
    pub const fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }

    /// One draw.
    pub fn sample(&self, rng: &mut ChaCha8Rng) -> f64 {
        let u: f64 = StandardUniform.sample(rng);
        self.min + (self.max - self.min) * u
    }

    /// Why the interval is malformed, if it is.
    #[must_use]
    pub fn problem(&self) -> Option<&'static str> {
        if !self.min.is_finite() || !self.max.is_finite() {
            Some("min and max must be finite")
        } else if self.max < self.min {
            Some("max must not be below min")
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_chacha::rand_core::SeedableRng;

    #[test]
    fn normal_draws_stay_within_three_sd_and_centre_on_the_mean() {
        let spread = NormalSpread::new(0.785, 0.03);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let n = 20_000;
        let draws: Vec<f64> = (0..n).map(|_| spread.sample(&mut rng)).collect();
        let (lo, hi) = spread.bounds();
        assert!(draws.iter().all(|d| (lo..=hi).contains(d)));
        let mean = draws.iter().sum::<f64>() / n as f64;
        // Five standard errors: fails by chance with probability below 1e-6.
        assert!((mean - 0.785).abs() < 5.0 * 0.03 / (n as f64).sqrt());
    }

    #[test]
    fn uniform_draws_cover_the_interval() {
        let range = UniformRange::new(-0.4, 0.4);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let draws: Vec<f64> = (0..10_000).map(|_| range.sample(&mut rng)).collect();
        assert!(draws.iter().all(|d| (-0.4..0.4).contains(d)));
        assert!(draws.iter().any(|&d| d < -0.39) && draws.iter().any(|&d| d > 0.39));
    }

    #[test]
    fn malformed_spreads_say_why() {
        assert!(NormalSpread::new(1.0, -0.1).problem().is_some());
        assert!(UniformRange::new(1.0, 0.0).problem().is_some());
        assert!(NormalSpread::new(1.0, 0.1).problem().is_none());
    }
}
