//! The paper's estimator on synthetic throws seen from a moving camera: the position it predicts
//! for the catch time from the measurements available 150 ms before, against the ground truth.

mod common;

use common::{Kind, Noise, measurements, quantile, throw};
use estimator::{PaperConfig, PaperEstimator};
use shared_types::messages::MotionClass;

const THROWS_PER_KIND: u64 = 10;
/// Frames the estimator takes per solve after the linear start: the process refines on every
/// frame, the tests every fifth to stay fast in debug builds.
const FRAMES_PER_SOLVE: usize = 5;

struct Outcome {
    errors_m: Vec<f64>,
    classes: Vec<MotionClass>,
    outliers_caught: usize,
    outliers: usize,
    inliers_rejected: usize,
    inliers: usize,
}

fn run(kind: Kind, noise: Noise, seed_base: u64) -> Outcome {
    let mut outcome = Outcome {
        errors_m: Vec::new(),
        classes: Vec::new(),
        outliers_caught: 0,
        outliers: 0,
        inliers_rejected: 0,
        inliers: 0,
    };
    for i in 0..THROWS_PER_KIND {
        let seed = seed_base + i;
        let throw = throw(kind, seed);
        let horizon = throw.catch_secs - 0.15;
        let (ms, is_outlier) = measurements(&throw, horizon, noise, seed);
        let mut sut = PaperEstimator::new(PaperConfig::default()).unwrap();
        let first = PaperConfig::default().linear.min_measurements;
        sut.extend(&ms[..first], ms[first - 1].time_secs).unwrap();
        for chunk in ms[first..].chunks(FRAMES_PER_SOLVE) {
            let now = chunk.last().unwrap().time_secs + 0.004;
            sut.extend(chunk, now).unwrap();
        }
        let estimate = *sut.estimate().expect("an estimate after the linear start");
        let predicted = sut.predict(throw.catch_secs).unwrap().position_in_world;
        let truth = throw.position(throw.catch_secs);
        outcome.errors_m.push((predicted - truth).norm());
        outcome.classes.push(estimate.motion);
        if kind != Kind::Rolling {
            for (admitted, outlier) in sut.admitted().iter().zip(&is_outlier) {
                if *outlier {
                    outcome.outliers += 1;
                    outcome.outliers_caught += usize::from(!admitted);
                } else {
                    outcome.inliers += 1;
                    outcome.inliers_rejected += usize::from(!admitted);
                }
            }
        }
    }
    outcome
}

fn assert_accurate(kind: Kind, outcome: &Outcome, expected: MotionClass) {
    let median = quantile(&outcome.errors_m, 0.5);
    let p95 = quantile(&outcome.errors_m, 0.95);
    eprintln!(
        "{kind:?}: catch-time error median {:.2} mm, p95 {:.2} mm, max {:.2} mm",
        median * 1e3,
        p95 * 1e3,
        quantile(&outcome.errors_m, 1.0) * 1e3
    );
    assert!(
        median <= 0.01,
        "{kind:?} median {median} m: {:?}",
        outcome.errors_m
    );
    assert!(p95 <= 0.02, "{kind:?} p95 {p95} m: {:?}", outcome.errors_m);
    assert!(
        outcome.classes.iter().all(|c| *c == expected),
        "{kind:?} classified as {:?}",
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
fn flying_throws_are_classified_flying_and_predicted_within_1_cm_median_2_cm_p95() {
    let outcome = run(Kind::Flying, CLEAN, 100);
    assert_accurate(Kind::Flying, &outcome, MotionClass::Flying);
}

#[test]
fn bouncing_throws_are_classified_bouncing_and_predicted_within_1_cm_median_2_cm_p95() {
    let outcome = run(Kind::Bouncing, CLEAN, 200);
    assert_accurate(Kind::Bouncing, &outcome, MotionClass::Bouncing);
}

#[test]
fn rolling_throws_are_classified_rolling_and_predicted_within_1_cm_median_2_cm_p95() {
    let outcome = run(Kind::Rolling, CLEAN, 300);
    assert_accurate(Kind::Rolling, &outcome, MotionClass::Rolling);
}

#[test]
fn ten_percent_gross_outliers_are_excluded_and_flying_throws_stay_within_bounds() {
    let outcome = run(Kind::Flying, WITH_OUTLIERS, 400);
    assert_accurate(Kind::Flying, &outcome, MotionClass::Flying);
    let caught = outcome.outliers_caught as f64 / outcome.outliers as f64;
    let lost = outcome.inliers_rejected as f64 / outcome.inliers as f64;
    eprintln!(
        "outliers excluded {:.1} %, inliers excluded {:.1} %",
        caught * 100.0,
        lost * 100.0
    );
    assert!(caught >= 0.95, "only {caught} of the outliers excluded");
    assert!(lost <= 0.05, "{lost} of the good measurements excluded");
}

#[test]
fn ten_percent_gross_outliers_leave_bouncing_throws_within_bounds() {
    let outcome = run(Kind::Bouncing, WITH_OUTLIERS, 500);
    assert_accurate(Kind::Bouncing, &outcome, MotionClass::Bouncing);
}

#[test]
fn ten_percent_gross_outliers_leave_rolling_throws_within_bounds() {
    let outcome = run(Kind::Rolling, WITH_OUTLIERS, 600);
    assert_accurate(Kind::Rolling, &outcome, MotionClass::Rolling);
}

/// Over a rolling throw, how many updates after a rolling estimate left the flight launch
/// exactly as it was, out of how many; and the catch-time error.
fn flight_pauses(config: PaperConfig, seed: u64) -> (usize, usize, f64) {
    let throw = throw(Kind::Rolling, seed);
    let (ms, _) = measurements(&throw, throw.catch_secs - 0.15, CLEAN, seed);
    let mut sut = PaperEstimator::new(config).unwrap();
    let first = config.linear.min_measurements;
    sut.extend(&ms[..first], ms[first - 1].time_secs).unwrap();
    let (mut paused, mut updates) = (0, 0);
    for chunk in ms[first..].chunks(FRAMES_PER_SOLVE) {
        let before = *sut.estimate().expect("an estimate after the linear start");
        sut.extend(chunk, chunk.last().unwrap().time_secs + 0.004)
            .unwrap();
        let after = sut.estimate().unwrap();
        if before.motion == MotionClass::Rolling {
            updates += 1;
            paused += usize::from(
                after.p0_in_world == before.p0_in_world && after.v0_in_world == before.v0_in_world,
            );
        }
    }
    let predicted = sut.predict(throw.catch_secs).unwrap().position_in_world;
    (
        paused,
        updates,
        (predicted - throw.position(throw.catch_secs)).norm(),
    )
}

/// Once a ball rolls, its flight fit is refuted and no longer refined (the frames' time goes to
/// the rolling fit), and the rolling catch still meets the truth.
#[test]
fn a_rolling_ball_refutes_the_flight_model_and_keeps_its_catch() {
    for seed in 300..305 {
        let (paused, updates, error_m) = flight_pauses(PaperConfig::default(), seed);
        let always = PaperConfig {
            flight_refuted_ratio: f64::INFINITY,
            ..PaperConfig::default()
        };
        let (paused_always, updates_always, error_always_m) = flight_pauses(always, seed);
        eprintln!(
            "seed {seed}: flight launch unchanged in {paused} of {updates} rolling updates \
             ({paused_always} of {updates_always} refining always), catch error {:.2} mm \
             ({:.2} mm refining always)",
            error_m * 1e3,
            error_always_m * 1e3
        );
        assert!(updates > 10, "seed {seed}: {updates} rolling updates");
        assert!(
            4 * paused >= 3 * updates,
            "seed {seed}: the flight refinement went on in {} of {updates}",
            updates - paused
        );
        assert!(
            paused_always < updates_always,
            "seed {seed}: refining always never moved the flight launch"
        );
        assert!(error_m <= 0.01, "seed {seed}: {error_m} m off at the catch");
    }
}
