//! The three implementations behind one interface on the same synthetic throws (seen from a
//! moving camera, 0.2 px noise): the position each predicts for the catch time from the
//! measurements available 150 ms before it, against the ground truth.
//!
//! `paper` must meet the bounds (1 cm median, 2 cm p95; `tests/throws.rs` checks it
//! through its own API, this through the trait). The others are measured against it, with
//! looser bounds justified beside each test.

mod common;

use common::{Kind, Noise, measurements, quantile, throw};
use estimator::{EstimatorsConfig, Implementation, build};
use shared_types::messages::MotionClass;

const THROWS_PER_KIND: u64 = 8;
/// Frames per update after the start: every fifth, to stay fast in debug builds.
const FRAMES_PER_UPDATE: usize = 5;

struct Outcome {
    errors_m: Vec<f64>,
    classes: Vec<MotionClass>,
}

fn run(implementation: Implementation, kind: Kind, noise: Noise, seed_base: u64) -> Outcome {
    let mut outcome = Outcome {
        errors_m: Vec::new(),
        classes: Vec::new(),
    };
    for i in 0..THROWS_PER_KIND {
        let seed = seed_base + i;
        let throw = throw(kind, seed);
        let (ms, _) = measurements(&throw, throw.catch_secs - 0.15, noise, seed);
        let mut sut = build(implementation, &EstimatorsConfig::default()).unwrap();
        for chunk in ms.chunks(FRAMES_PER_UPDATE) {
            let now = chunk.last().unwrap().time_secs + 0.004;
            sut.update(chunk, now).unwrap();
        }
        let estimate = *sut.estimate().expect("an estimate");
        let predicted = sut.predict(throw.catch_secs).unwrap().position_in_world;
        outcome
            .errors_m
            .push((predicted - throw.position(throw.catch_secs)).norm());
        outcome.classes.push(estimate.motion);
    }
    let median = quantile(&outcome.errors_m, 0.5);
    let p95 = quantile(&outcome.errors_m, 0.95);
    eprintln!(
        "{implementation} {kind:?} (outliers {:.0} %): catch-time error median {:.1} mm, p95 {:.1} mm; classes {:?}",
        noise.outlier_fraction * 100.0,
        median * 1e3,
        p95 * 1e3,
        outcome.classes
    );
    outcome
}

fn assert_within(outcome: &Outcome, median_m: f64, p95_m: f64) {
    let median = quantile(&outcome.errors_m, 0.5);
    let p95 = quantile(&outcome.errors_m, 0.95);
    assert!(
        median <= median_m,
        "median {median} m: {:?}",
        outcome.errors_m
    );
    assert!(p95 <= p95_m, "p95 {p95} m: {:?}", outcome.errors_m);
}

fn assert_classified(outcome: &Outcome, expected: MotionClass) {
    assert!(
        outcome.classes.iter().all(|c| *c == expected),
        "classified as {:?}",
        outcome.classes
    );
}

const CLEAN: Noise = Noise {
    sigma_px: 0.2,
    outlier_fraction: 0.0,
};
const WITH_OUTLIERS: Noise = Noise {
    sigma_px: 0.2,
    outlier_fraction: 0.1,
};

#[test]
fn paper_through_the_trait_meets_the_bounds_on_every_kind_of_throw() {
    for (kind, class, seed) in [
        (Kind::Flying, MotionClass::Flying, 1000),
        (Kind::Bouncing, MotionClass::Bouncing, 1100),
        (Kind::Rolling, MotionClass::Rolling, 1200),
    ] {
        let outcome = run(Implementation::Paper, kind, CLEAN, seed);
        assert_within(&outcome, 0.01, 0.02);
        assert_classified(&outcome, class);
    }
}

#[test]
fn ekf_meets_the_bounds_on_flying_and_bouncing_throws() {
    for (kind, class, seed) in [
        (Kind::Flying, MotionClass::Flying, 2000),
        (Kind::Bouncing, MotionClass::Bouncing, 2100),
    ] {
        let outcome = run(Implementation::Ekf, kind, CLEAN, seed);
        assert_within(&outcome, 0.01, 0.02);
        assert_classified(&outcome, class);
    }
}

#[test]
fn ekf_classifies_rolling_throws_and_predicts_them_on_the_rolling_path() {
    let outcome = run(Implementation::Ekf, Kind::Rolling, CLEAN, 2200);
    assert_within(&outcome, 0.01, 0.02);
    assert_classified(&outcome, MotionClass::Rolling);
}

#[test]
fn ekf_gates_ten_percent_gross_outliers() {
    let outcome = run(Implementation::Ekf, Kind::Flying, WITH_OUTLIERS, 2300);
    assert_within(&outcome, 0.01, 0.02);
    assert_classified(&outcome, MotionClass::Flying);
}

/// Without drag the parabola misses the real path by `½·k·v²·t²`-like terms: for the paper's
/// ball at 6–7 m/s, k = 0.0516 m⁻¹, that is about 2 m/s² of unmodelled deceleration, i.e.
/// decimetres over a one-second throw. The baseline is therefore bounded at 30 cm median and
/// 60 cm p95: the point of the test is that it runs behind the same interface and fails the way
/// physics says it must, which is what the paper's drag model buys.
#[test]
fn linear_baseline_misses_by_the_unmodelled_drag_but_stays_within_decimetres() {
    let outcome = run(Implementation::Linear, Kind::Flying, CLEAN, 3000);
    assert_within(&outcome, 0.3, 0.6);
    assert_classified(&outcome, MotionClass::Flying);
}

#[test]
fn linear_baseline_classifies_rolling_throws_like_the_paper() {
    // The rolling hypothesis (V-D) does not depend on the flight model.
    let outcome = run(Implementation::Linear, Kind::Rolling, CLEAN, 3200);
    assert_within(&outcome, 0.01, 0.02);
    assert_classified(&outcome, MotionClass::Rolling);
}
