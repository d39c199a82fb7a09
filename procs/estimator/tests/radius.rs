//! Beyond the paper: the detected radius as a depth measurement in the cost, measured against
//! the paper's centre-only cost on the same throws, with the radius as noisy as a detector
//! gives it (0.3 px, against 0.2 px for the centre).

mod common;

use common::{Kind, Noise, measurements, quantile, throw};
use estimator::{PaperConfig, PaperEstimator};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const THROWS: u64 = 10;
const RADIUS_SIGMA_PX: f64 = 0.3;

/// Catch-time errors (m) of the paper's estimator with `config` on `kind` throws.
fn errors(kind: Kind, config: PaperConfig, seed_base: u64) -> Vec<f64> {
    let noise = Noise {
        sigma_px: 0.2,
        outlier_fraction: 0.0,
    };
    let radius_noise = Normal::new(0.0, RADIUS_SIGMA_PX).unwrap();
    (0..THROWS)
        .map(|i| {
            let seed = seed_base + i;
            let throw = throw(kind, seed);
            let (mut ms, _) = measurements(&throw, throw.catch_secs - 0.15, noise, seed);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            for m in &mut ms {
                m.radius_px = m.radius_px.map(|r| r + radius_noise.sample(&mut rng));
            }
            let mut sut = PaperEstimator::new(config).unwrap();
            for chunk in ms.chunks(5) {
                sut.extend(chunk, chunk.last().unwrap().time_secs).unwrap();
            }
            let predicted = sut.predict(throw.catch_secs).unwrap().position_in_world;
            (predicted - throw.position(throw.catch_secs)).norm()
        })
        .collect()
}

#[test]
fn the_radius_in_the_cost_keeps_the_catch_within_the_papers_bounds() {
    let mut with_radius = PaperConfig::default();
    with_radius.refine.radius_depth.weight = 0.2 / RADIUS_SIGMA_PX;
    for (kind, seed) in [(Kind::Flying, 700), (Kind::Bouncing, 800)] {
        let centre_only = errors(kind, PaperConfig::default(), seed);
        let radius = errors(kind, with_radius, seed);
        eprintln!(
            "{kind:?}: centre only median {:.2} mm p95 {:.2} mm; with radius median {:.2} mm p95 {:.2} mm",
            quantile(&centre_only, 0.5) * 1e3,
            quantile(&centre_only, 0.95) * 1e3,
            quantile(&radius, 0.5) * 1e3,
            quantile(&radius, 0.95) * 1e3
        );
        assert!(quantile(&radius, 0.5) <= 0.01 && quantile(&radius, 0.95) <= 0.02);
    }
}
