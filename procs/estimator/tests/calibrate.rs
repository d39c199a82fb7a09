//! The bounce calibration recovers a known `K_b`, `b_b` and topspin gain `κ` from 250 Hz
//! ground-truth logs of bouncing throws generated with them (eq. 12 with drag between the
//! bounces, eq. 13 at them and the topspin's lift after them), and refuses logs it cannot read.

use estimator::calibrate::{
    BounceFit, FitError, LOG_HEADER, LogError, find_bounces, fit_bounce, parse_log,
};
use nalgebra::{Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared_types::flight::{BallState, BallisticModel, FlightConfig, FlightPhase};

const GAIN: [f64; 3] = [0.62, 0.35, -0.72];
const OFFSET_MPS: [f64; 3] = [0.04, -0.03, 0.12];
const TOPSPIN_GAIN: f64 = 0.7;
const RATE_HZ: f64 = 250.0;

/// A log of `throws` bouncing throws, as the simulated cell writes it, with the bounce offset
/// `offset_mps`.
fn log(throws: u64, seed: u64, offset_mps: [f64; 3]) -> String {
    let model = BallisticModel::new(&FlightConfig {
        bounce_gain: GAIN,
        bounce_offset_mps: offset_mps,
        bounce_topspin_gain: TOPSPIN_GAIN,
        ..FlightConfig::default()
    })
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut text = format!("{LOG_HEADER}\n");
    for throw_index in 0..throws {
        let p0 = Point3::new(
            rng.random_range(5.0..7.0),
            rng.random_range(-0.5..0.5),
            rng.random_range(0.8..1.8),
        );
        let v0 = Vector3::new(
            rng.random_range(-7.0..-3.0),
            rng.random_range(-1.5..1.5),
            rng.random_range(-2.0..2.5),
        );
        let mut state = BallState::launch(p0, v0);
        // Release 1.5 s into the log's clock: the fit must not assume t = 0 at release.
        let clock_secs = 1.5 + throw_index as f64 * 10.0;
        for k in 0..(2.0 * RATE_HZ) as u64 {
            let t = k as f64 / RATE_HZ;
            model.advance(&mut state, t).unwrap();
            let phase = match state.phase {
                FlightPhase::Airborne => 1,
                FlightPhase::Grounded => 2,
            };
            let (p, v) = (state.position, state.velocity);
            text.push_str(&format!(
                "{throw_index},{:.6},{phase},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},0,0,0\n",
                clock_secs + t,
                p.x,
                p.y,
                p.z,
                v.x,
                v.y,
                v.z
            ));
        }
    }
    text
}

/// Asserts `fit` found the logs' `K_b`, `b_b = offset_mps` and `κ`.
fn assert_recovered(fit: &BounceFit, offset_mps: [f64; 3]) {
    eprintln!("{fit:?}");
    for axis in 0..3 {
        assert!(
            (fit.gain[axis] - GAIN[axis]).abs() < 0.002,
            "K_b[{axis}] = {} instead of {}",
            fit.gain[axis],
            GAIN[axis]
        );
        assert!(
            (fit.offset_mps[axis] - offset_mps[axis]).abs() < 0.002,
            "b_b[{axis}] = {} instead of {}",
            fit.offset_mps[axis],
            offset_mps[axis]
        );
    }
    assert!(
        (fit.topspin_gain - TOPSPIN_GAIN).abs() < 0.01,
        "κ = {} instead of {TOPSPIN_GAIN}",
        fit.topspin_gain
    );
    // The topspin's lift is what the flight after the bounces shows.
    assert!(fit.after_bounce_rms_m < 1e-3, "{fit:?}");
    assert!(fit.after_bounce_rms_without_topspin_m > 0.01, "{fit:?}");
}

#[test]
fn the_fit_recovers_the_bounce_gain_offset_and_topspin_the_logs_were_made_with() {
    let samples = parse_log(&log(20, 9, OFFSET_MPS)).unwrap();
    let bounces = find_bounces(&samples, 12);
    // One bounce per throw, the first: every throw here bounces clear of the log's ends.
    assert_eq!(bounces.len(), 20);
    assert!(bounces.iter().all(|b| b.after.len() >= 50), "{bounces:?}");
    assert_recovered(
        &fit_bounce(&bounces, &FlightConfig::default(), true).unwrap(),
        OFFSET_MPS,
    );
}

#[test]
fn without_the_offset_the_fit_recovers_the_gain_of_logs_made_without_one() {
    let samples = parse_log(&log(20, 5, [0.0; 3])).unwrap();
    let bounces = find_bounces(&samples, 12);
    let fit = fit_bounce(&bounces, &FlightConfig::default(), false).unwrap();
    assert_recovered(&fit, [0.0; 3]);
    // On logs made with an offset, the fit through the origin leaves a larger residual.
    let with_offset = find_bounces(&parse_log(&log(20, 5, OFFSET_MPS)).unwrap(), 12);
    let through_origin = fit_bounce(&with_offset, &FlightConfig::default(), false).unwrap();
    assert!(
        through_origin.residual_rms_mps[2] > 10.0 * fit.residual_rms_mps[2],
        "{through_origin:?} against {fit:?}"
    );
}

#[test]
fn a_log_without_the_header_or_with_a_bad_number_is_refused_with_its_line() {
    assert!(matches!(
        parse_log("time,x\n1,2\n"),
        Err(LogError::Header { .. })
    ));
    let bad = format!("{LOG_HEADER}\n0,0.004,1,1.0,2.0,abc,0,0,0,0,0,0\n");
    assert_eq!(
        parse_log(&bad),
        Err(LogError::NotANumber {
            line: 2,
            field: "z_m",
            text: "abc".into()
        })
    );
    let short = format!("{LOG_HEADER}\n0,0.004,1\n");
    assert_eq!(
        parse_log(&short),
        Err(LogError::FieldCount { line: 2, found: 3 })
    );
}

#[test]
fn a_log_cut_off_in_its_last_line_keeps_its_complete_lines() {
    let text = format!("{LOG_HEADER}\n0,0.004,1,1,2,3,0,0,0,0,0,0\n0,0.008,1,1,2");
    let samples = parse_log(&text).unwrap();
    assert_eq!(samples.len(), 1);
    assert_eq!(samples[0].time_secs, 0.004);
}

#[test]
fn a_single_bounce_is_not_enough_to_fit() {
    let samples = parse_log(&log(20, 9, OFFSET_MPS)).unwrap();
    let bounces = find_bounces(&samples, 12);
    assert_eq!(
        fit_bounce(&bounces[..1], &FlightConfig::default(), true),
        Err(FitError::TooFewBounces { found: 1 })
    );
}
