//! The published covariances are honest: over many noise draws of the same throw, the spread of
//! the estimated `p₀` and catch point matches the covariance the estimator reports
//! (`σ²·(JᵀJ)⁻¹` for the paper's, `Φ⁻¹·P·Φ⁻ᵀ` for the filter), and the reported catch-point
//! covariance matches the spread of the catch points.

mod common;

use common::{Kind, Noise, measurements, throw};
use estimator::{EstimatorsConfig, Implementation, build};
use nalgebra::{Matrix3, Vector3};

const DRAWS: u64 = 40;

/// The sample covariance of `values`.
fn sample_covariance(values: &[Vector3<f64>]) -> Matrix3<f64> {
    let n = values.len() as f64;
    let mean = values.iter().sum::<Vector3<f64>>() / n;
    values
        .iter()
        .map(|v| (v - mean) * (v - mean).transpose())
        .sum::<Matrix3<f64>>()
        / (n - 1.0)
}

/// Ratios of the empirical to the reported trace of the position and catch-point covariances.
fn trace_ratios(implementation: Implementation, config: &EstimatorsConfig) -> (f64, f64) {
    let throw = throw(Kind::Flying, 42);
    let noise = Noise {
        sigma_px: 0.2,
        outlier_fraction: 0.0,
    };
    let (mut p0s, mut catches) = (Vec::new(), Vec::new());
    let (mut reported_p0, mut reported_catch) = (0.0, 0.0);
    for draw in 0..DRAWS {
        let (ms, _) = measurements(&throw, throw.catch_secs - 0.15, noise, 1000 + draw);
        let mut sut = build(implementation, config).unwrap();
        let now = ms.last().unwrap().time_secs;
        // The paper's and the filter's start need n_l; then the rest at once.
        sut.update(&ms[..45], ms[44].time_secs).unwrap();
        let estimate = sut.update(&ms[45..], now).unwrap().expect("an estimate");
        let covariance = estimate.covariance.expect("a covariance");
        p0s.push(estimate.p0_in_world.coords);
        catches.push(estimate.catch.expect("a catch").point_in_world.coords);
        reported_p0 += covariance.p0_v0().fixed_view::<3, 3>(0, 0).trace() / DRAWS as f64;
        reported_catch += covariance
            .catch_point_m2
            .expect("a catch covariance")
            .trace()
            / DRAWS as f64;
    }
    let p0_ratio = sample_covariance(&p0s).trace() / reported_p0;
    let catch_ratio = sample_covariance(&catches).trace() / reported_catch;
    eprintln!(
        "{implementation}: p0 spread {:.2} mm vs reported {:.2} mm (ratio {p0_ratio:.2}); \
         catch point {:.2} mm vs {:.2} mm (ratio {catch_ratio:.2})",
        sample_covariance(&p0s).trace().sqrt() * 1e3,
        reported_p0.sqrt() * 1e3,
        sample_covariance(&catches).trace().sqrt() * 1e3,
        reported_catch.sqrt() * 1e3,
    );
    (p0_ratio, catch_ratio)
}

/// With 40 draws the sample variance of a 3-D spread is within about ±40 % of the truth at 2σ,
/// so the ratio must lie in [0.5, 2].
#[test]
fn the_papers_covariance_matches_the_spread_of_its_estimates_over_noise_draws() {
    let mut config = EstimatorsConfig::default();
    config.paper.covariance = true;
    let (p0, catch) = trace_ratios(Implementation::Paper, &config);
    assert!((0.5..=2.0).contains(&p0), "p0 ratio {p0}");
    assert!((0.5..=2.0).contains(&catch), "catch ratio {catch}");
}

/// The filter's covariance is its noise model's: with the defaults (0.5 px, and process noise
/// for what eq. 12 leaves out) it is pessimistic on a throw that follows eq. 12 exactly at
/// 0.2 px. Told the truth (0.2 px, no process noise) it must be as honest as the paper's.
#[test]
fn the_filters_covariance_matches_the_spread_of_its_estimates_when_its_noise_model_is_true() {
    let mut config = EstimatorsConfig::default();
    config.ekf.image_sigma = 0.2 / 1550.0;
    config.ekf.acceleration_noise = 0.0;
    let (p0, catch) = trace_ratios(Implementation::Ekf, &config);
    assert!((0.5..=2.0).contains(&p0), "p0 ratio {p0}");
    assert!((0.5..=2.0).contains(&catch), "catch ratio {catch}");
}
