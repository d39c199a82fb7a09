//! Levenberg–Marquardt from the linear start (V-B), the reliability test (V-C) and the
//! estimator's update contract, against ground-truth throws.

mod common;

use common::{Kind, Noise, measurements, throw};
use estimator::linear::{LinearConfig, fit_drag_free};
use estimator::paper::{Pending, Solution, UpdateError};
use estimator::refine::{
    RefineConfig, ReliabilityConfig, refine, reliability_test, solution_covariance,
};
use estimator::{PaperConfig, PaperEstimator};
use nalgebra::Vector2;
use shared_types::flight::BallState;

const NOISE_FREE: Noise = Noise {
    sigma_px: 0.0,
    outlier_fraction: 0.0,
};

#[test]
fn refinement_from_the_linear_start_converges_to_the_true_throw_with_drag_and_bounce() {
    for (kind, seed) in [(Kind::Flying, 1), (Kind::Flying, 2), (Kind::Bouncing, 3)] {
        let throw = throw(kind, seed);
        let common::Truth::Flight { p0, v0, .. } = throw.truth else {
            unreachable!("flying and bouncing throws have a flight truth")
        };
        let (ms, _) = measurements(&throw, throw.catch_secs - 0.15, NOISE_FREE, seed);
        let g = throw.model.gravity();
        // The linear start sees only the first n_l rays and neglects drag: it is off by cm.
        let linear = fit_drag_free(&ms[..45], &g, &LinearConfig::default()).unwrap();
        let linear_error = (linear.p0_in_world - p0).norm() + (linear.v0_in_world - v0).norm();
        let active = vec![true; ms.len()];
        let refined = refine(
            &throw.model,
            &ms,
            &active,
            &BallState::launch(linear.p0_in_world, linear.v0_in_world),
            &RefineConfig::default(),
        )
        .unwrap();
        let error = (refined.p0_in_world - p0).norm() + (refined.v0_in_world - v0).norm();
        eprintln!("{kind:?} {seed}: linear error {linear_error:.2e}, refined {error:.2e}");
        assert!(refined.converged);
        assert!(error < 1e-5, "{kind:?}: refined error {error}");
        assert!(linear_error > 100.0 * error);
    }
}

#[test]
fn with_the_spin_among_the_unknowns_a_lifted_throw_is_recovered_and_without_it_is_not() {
    for seed in [1, 2, 3] {
        let throw = common::spinning(seed, 20.0);
        let common::Truth::Flight { spin, .. } = throw.truth else {
            unreachable!("a spinning throw has a flight truth")
        };
        let (ms, _) = measurements(&throw, throw.catch_secs - 0.15, NOISE_FREE, seed);
        let linear =
            fit_drag_free(&ms[..45], &throw.model.gravity(), &LinearConfig::default()).unwrap();
        let start = BallState::launch(linear.p0_in_world, linear.v0_in_world);
        let active = vec![true; ms.len()];
        let miss_at_catch = |config: &RefineConfig| {
            let refined = refine(&throw.model, &ms, &active, &start, config).unwrap();
            let predicted = throw
                .model
                .state_at(&refined.launch(), throw.catch_secs)
                .unwrap();
            (
                (predicted.position - throw.position(throw.catch_secs)).norm(),
                refined,
            )
        };
        let (miss, refined) = miss_at_catch(&RefineConfig::default());
        let (paper_miss, _) = miss_at_catch(&RefineConfig::six_unknowns());
        eprintln!("seed {seed}: catch point {miss:.2e} m with spin, {paper_miss:.2e} m without");
        assert!(miss < 1e-3, "seed {seed}: {miss} m");
        assert!(paper_miss > 10.0 * miss, "seed {seed}: {paper_miss} m");
        // The spin across the path is what lifts, and it is what comes out.
        let v = refined.v0_in_world.normalize();
        let across = |w: nalgebra::Vector3<f64>| w - v * w.dot(&v);
        assert!((across(refined.spin_in_world_rad_s) - across(spin)).norm() < 2.0);
    }
}

#[test]
fn with_the_bounce_among_the_unknowns_a_bounce_unlike_the_models_is_recovered_and_without_it_is_not()
 {
    let model = common::model();
    for seed in [3, 4, 5] {
        let throw = common::bouncing_off_model(seed);
        let common::Truth::Flight { p0, v0, .. } = throw.truth else {
            unreachable!("a bouncing throw has a flight truth")
        };
        let truth = |t: f64| throw.model.state_at(&BallState::launch(p0, v0), t).unwrap();
        let bounce_secs = (1..3000)
            .map(|k| f64::from(k) * 1e-3)
            .find(|t| truth(*t).bounces == 1)
            .expect("a bouncing throw bounces");
        // Seen for 0.2 s after the bounce, predicted 0.15 s on, still before a second one.
        let check_secs = bounce_secs + 0.35;
        assert_eq!(truth(check_secs).bounces, 1);
        let noise = Noise {
            sigma_px: 0.2,
            outlier_fraction: 0.0,
        };
        let (ms, _) = measurements(&throw, bounce_secs + 0.2, noise, seed);
        let linear = fit_drag_free(&ms[..45], &model.gravity(), &LinearConfig::default()).unwrap();
        let start = BallState::launch(linear.p0_in_world, linear.v0_in_world);
        let active = vec![true; ms.len()];
        // The estimator's own model, which bounces the ball otherwise than the truth did.
        let solve = |config: &RefineConfig| {
            let refined = refine(&model, &ms, &active, &start, config).unwrap();
            let predicted = model.state_at(&refined.launch(), check_secs).unwrap();
            let covariance =
                solution_covariance(&model, &ms, &active, &refined.launch(), config).unwrap();
            let bounce_variance: f64 = (9..12).map(|i| covariance[(i, i)]).sum();
            (
                (predicted.position - truth(check_secs).position).norm(),
                bounce_variance,
            )
        };
        let (miss, bounce_variance) = solve(&RefineConfig::default().without_spin());
        let (paper_miss, paper_bounce_variance) = solve(&RefineConfig::six_unknowns());
        // The covariance is over the unknowns solved for.
        assert!(bounce_variance > 0.0, "seed {seed}");
        assert_eq!(paper_bounce_variance, 0.0, "seed {seed}");
        eprintln!("seed {seed}: {miss:.2e} m off with the bounce, {paper_miss:.2e} m without");
        assert!(miss < 0.035, "seed {seed}: {miss} m");
        assert!(paper_miss > 4.0 * miss, "seed {seed}: {paper_miss} m");
    }
}

#[test]
fn reliability_test_excludes_incoherent_residuals_and_readmits_them_when_they_fit_again() {
    let config = ReliabilityConfig::default();
    // Noise around 1e-3 with one residual ten times larger.
    let mut norms: Vec<f64> = (0..40)
        .map(|k| 1e-3 * (1.0 + 0.2 * ((k % 5) as f64 - 2.0)))
        .collect();
    norms[17] = 1e-2;
    let mut active = vec![true; norms.len()];
    let test = reliability_test(&norms, &mut active, &config);
    assert_eq!(test.rejected, 1);
    assert!(test.changed);
    assert!(!active[17]);
    assert!(active.iter().enumerate().all(|(k, a)| *a == (k != 17)));
    // The next solve fits it: it comes back.
    norms[17] = 1e-3;
    let test = reliability_test(&norms, &mut active, &config);
    assert_eq!(test.rejected, 0);
    assert!(test.changed);
    assert!(active.iter().all(|a| *a));
}

#[test]
fn reliability_test_keeps_a_near_perfect_fit_whole() {
    let norms: Vec<f64> = (0..40).map(|k| 1e-9 * k as f64).collect();
    let mut active = vec![true; norms.len()];
    let test = reliability_test(&norms, &mut active, &ReliabilityConfig::default());
    assert_eq!(test.rejected, 0);
}

#[test]
fn estimator_collects_n_l_measurements_then_estimates_and_counts_them() {
    let throw = throw(Kind::Flying, 7);
    let noise = Noise {
        sigma_px: 0.2,
        outlier_fraction: 0.0,
    };
    let (ms, _) = measurements(&throw, 0.6, noise, 7);
    let mut sut = PaperEstimator::new(PaperConfig::default()).unwrap();
    for (k, m) in ms.iter().enumerate().take(44) {
        assert!(sut.update(*m, m.time_secs).unwrap().is_none());
        assert_eq!(
            sut.pending(),
            &Pending::Collecting {
                have: k + 1,
                need: 45
            }
        );
    }
    let first = *sut.update(ms[44], ms[44].time_secs).unwrap().unwrap();
    assert_eq!(first.solution, Solution::Refined);
    assert!((40..=45).contains(&first.measurements_used));
    for m in &ms[45..] {
        sut.update(*m, m.time_secs).unwrap();
    }
    let last = sut.estimate().unwrap();
    // Used in the last solve, and excluded from the next: the two add up to all measurements
    // unless the last solve's test changed the set again.
    let counted = last.measurements_used + last.measurements_rejected;
    assert!(counted.abs_diff(ms.len()) <= 3, "{counted} of {}", ms.len());
    assert!(last.measurements_used as f64 >= 0.9 * ms.len() as f64);
    assert!(!last.is_final);
    let catch = last.catch.unwrap();
    assert!((catch.time_secs - throw.catch_secs).abs() < 0.01);
}

#[test]
fn estimate_becomes_final_within_the_gripper_closing_time_and_stops_refining() {
    let throw = throw(Kind::Flying, 8);
    let (ms, _) = measurements(&throw, throw.catch_secs - 0.05, NOISE_FREE, 8);
    let mut sut = PaperEstimator::new(PaperConfig::default()).unwrap();
    let closing = PaperConfig::default().catch.gripper_closing_secs;
    let mut final_at = None;
    for chunk in ms.chunks(10) {
        let now = chunk.last().unwrap().time_secs;
        let estimate = sut.extend(chunk, now).unwrap().copied();
        if let Some(e) = estimate
            && e.is_final
            && final_at.is_none()
        {
            final_at = Some((now, e));
        }
    }
    let (now, frozen) = final_at.expect("the estimate became final");
    assert!(frozen.catch.unwrap().time_secs - now <= closing);
    // Measurements after that are kept but the estimate does not change.
    assert_eq!(sut.estimate().unwrap(), &frozen);
    assert_eq!(sut.measurements().len(), ms.len());
}

#[test]
fn estimator_refuses_measurements_out_of_order_or_not_finite() {
    let throw = throw(Kind::Flying, 9);
    let (ms, _) = measurements(&throw, 0.1, NOISE_FREE, 9);
    let mut sut = PaperEstimator::new(PaperConfig::default()).unwrap();
    sut.update(ms[3], 0.1).unwrap();
    assert!(matches!(
        sut.update(ms[2], 0.1),
        Err(UpdateError::OutOfOrder { .. })
    ));
    let mut bad = ms[4];
    bad.image_xy = Vector2::new(f64::NAN, 0.0);
    assert!(matches!(sut.update(bad, 0.1), Err(UpdateError::Invalid(_))));
    assert!(matches!(
        sut.update(ms[4], f64::INFINITY),
        Err(UpdateError::NotFiniteNow { .. })
    ));
    // None of the refused measurements was taken.
    assert_eq!(sut.measurements().len(), 1);
    sut.reset();
    assert!(sut.measurements().is_empty());
    sut.update(ms[0], 0.0).unwrap();
}

#[test]
fn config_reads_from_toml_with_paper_defaults_and_refuses_unknown_keys() {
    let config: PaperConfig =
        toml::from_str("[linear]\nmin_measurements = 30\n[flight]\nball_mass_kg = 0.05\n").unwrap();
    assert_eq!(config.linear.min_measurements, 30);
    assert_eq!(config.flight.ball_mass_kg, 0.05);
    assert_eq!(config.reliability, ReliabilityConfig::default());
    assert!(toml::from_str::<PaperConfig>("[linear]\nn_l = 45\n").is_err());
    let mut bad = PaperConfig::default();
    bad.catch.gripper_closing_secs = -1.0;
    assert!(PaperEstimator::new(bad).is_err());
}

#[test]
fn rolling_fit_recovers_the_true_path_and_goal_crossing_from_noise_free_rays() {
    use estimator::rolling::{RollingConfig, fit_rolling};
    let throw = throw(Kind::Rolling, 21);
    let common::Truth::Rolling(truth) = throw.truth else {
        unreachable!("a rolling throw has a rolling truth")
    };
    let (ms, _) = measurements(&throw, throw.catch_secs - 0.15, NOISE_FREE, 21);
    let active = vec![true; ms.len()];
    let fit = fit_rolling(&ms, &active, truth.height_m, &RollingConfig::default()).unwrap();
    assert!(fit.residual_rms < 1e-9, "{}", fit.residual_rms);
    for x in [1.0, 3.0, 6.0] {
        let y = truth.path[0] + truth.path[1] * x + truth.path[2] * x * x;
        assert!((fit.y_at(x) - y).abs() < 1e-7);
    }
    let crossing = fit.goal_crossing_secs(common::GOAL_X_M, 0.0).unwrap();
    assert!((crossing - throw.catch_secs).abs() < 1e-7);
    // A ball that stops short of the goal never crosses it.
    let mut short = fit;
    short.timing[2] = 5.0;
    assert!(short.goal_crossing_secs(common::GOAL_X_M, 0.0).is_none());
}

#[test]
fn a_flying_ball_is_never_fitted_as_rolling_because_its_rays_miss_the_floor() {
    use estimator::rolling::{RollingConfig, floor_point};
    let throw = throw(Kind::Flying, 22);
    let (ms, _) = measurements(&throw, throw.catch_secs - 0.15, NOISE_FREE, 22);
    let height = throw.model.contact_height_m();
    let off = ms
        .iter()
        .filter(|m| floor_point(m, height, &RollingConfig::default()).is_none())
        .count();
    assert!(off as f64 > PaperConfig::default().max_off_floor_fraction * ms.len() as f64);
}

#[test]
fn a_ball_that_slides_before_it_rolls_is_timed_at_the_goal_line_on_its_rolling_alone() {
    use estimator::measurement::Measurement;
    use estimator::rolling::{RollingConfig, fit_rolling};
    use nalgebra::Point3;
    // Released at 5 m/s without spin, the ball slides, braked at 4 m/s² by friction, for
    // 0.25 s; it then rolls on, braked at 0.3 m/s², along y = 0.1 m.
    let (x0, v0, sliding_mps2, slide_secs, rolling_mps2) = (6.5, 5.0, 4.0, 0.25, 0.3);
    let x_at = |t: f64| {
        let s = t.min(slide_secs);
        let x = x0 - v0 * s + 0.5 * sliding_mps2 * s * s;
        let r = (t - slide_secs).max(0.0);
        x - (v0 - sliding_mps2 * slide_secs) * r + 0.5 * rolling_mps2 * r * r
    };
    let height_m = common::model().contact_height_m();
    let ball = |t: f64| Point3::new(x_at(t), 0.1, height_m);
    // The true crossing of the goal line, by bisection on the monotonic x(t).
    let (mut lo, mut hi) = (0.0, 3.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if x_at(mid) > common::GOAL_X_M {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let crossing_secs = 0.5 * (lo + hi);
    // Seen until 0.5 s before the crossing, as a camera coming down to the floor loses it.
    let ms: Vec<Measurement> = (0..)
        .map(|k| f64::from(k) / common::FRAME_RATE_HZ)
        .take_while(|t| *t <= crossing_secs - 0.5)
        .map(|t| {
            let world_from_camera = common::look_at(common::camera_centre(t), ball(t));
            Measurement {
                time_secs: t,
                image_xy: common::exact_image(&world_from_camera, &ball(t)),
                radius_px: None,
                world_from_camera,
            }
        })
        .collect();
    let active = vec![true; ms.len()];
    let config = RollingConfig::default();
    let fit = fit_rolling(&ms, &active, height_m, &config).unwrap();
    let predicted = fit.goal_crossing_secs(common::GOAL_X_M, 0.0).unwrap();
    assert!(
        (predicted - crossing_secs).abs() < 0.003,
        "predicted {predicted} s, true {crossing_secs} s"
    );
    // One deceleration through the slide and the roll arrives tens of milliseconds late.
    let whole = RollingConfig {
        timing_window_secs: f64::INFINITY,
        ..config
    };
    let fit = fit_rolling(&ms, &active, height_m, &whole).unwrap();
    let predicted = fit.goal_crossing_secs(common::GOAL_X_M, 0.0).unwrap();
    assert!(predicted - crossing_secs > 0.01, "{predicted} s");
}
