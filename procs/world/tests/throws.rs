//! Scenario throws: determinism and the behaviour each kind of throw promises.

use nalgebra::Vector3;
use world::{BallEventKind, Phase, Scenario, Throw, ThrowClass, ThrowGenerator};

const DEFAULT_TOML: &str = include_str!("../scenarios/default.toml");

fn generator(text: &str) -> ThrowGenerator {
    ThrowGenerator::new(Scenario::from_toml_str(text).unwrap()).unwrap()
}

fn bits(throw: &Throw) -> Vec<u64> {
    throw
        .trajectory
        .knots()
        .iter()
        .flat_map(|k| {
            let s = &k.state;
            [k.time_s]
                .into_iter()
                .chain(s.position_in_world.iter().copied())
                .chain(s.velocity_in_world.iter().copied())
                .chain(s.spin_in_world.iter().copied())
        })
        .map(f64::to_bits)
        .collect()
}

#[test]
fn same_file_and_seed_give_the_same_throws_bit_for_bit() {
    let (a, b) = (generator(DEFAULT_TOML), generator(DEFAULT_TOML));
    // Throws are independent of the order they are made in: b makes them backwards.
    let forward: Vec<_> = (0..6).map(|i| a.throw(i).unwrap()).collect();
    let backward: Vec<_> = (0..6).rev().map(|i| b.throw(i).unwrap()).collect();
    for (x, y) in forward.iter().zip(backward.iter().rev()) {
        assert_eq!(x.class, y.class);
        assert_eq!(x.physics, y.physics);
        assert_eq!(x.release, y.release);
        assert_eq!(bits(x), bits(y), "throw {}", x.index);
    }
}

#[test]
fn a_different_seed_gives_different_throws() {
    let a = generator(DEFAULT_TOML);
    let b = generator("seed = 2\n");
    for i in 0..3 {
        let (x, y) = (a.throw(i).unwrap(), b.throw(i).unwrap());
        assert_ne!(
            x.physics, y.physics,
            "throw {i}: coefficients must be redrawn"
        );
        assert_ne!(x.release, y.release, "throw {i}");
    }
}

#[test]
fn every_throw_draws_its_own_coefficients() {
    let g = generator(DEFAULT_TOML);
    let throws: Vec<_> = (0..4).map(|i| g.throw(i).unwrap()).collect();
    for pair in throws.windows(2) {
        let (p, q) = (&pair[0].physics, &pair[1].physics);
        assert_ne!(p.contact.restitution, q.contact.restitution);
        assert_ne!(
            p.contact.friction_coefficient,
            q.contact.friction_coefficient
        );
        assert_ne!(p.drag_coefficient, q.drag_coefficient);
        assert_ne!(p.lift_slope, q.lift_slope);
        assert_ne!(p.mass_kg, q.mass_kg);
    }
}

fn impacts_before(throw: &Throw, time_s: f64) -> usize {
    throw
        .trajectory
        .events()
        .iter()
        .filter(|e| e.time_s <= time_s)
        .filter(|e| matches!(e.kind, BallEventKind::Bounce(_) | BallEventKind::Landing(_)))
        .count()
}

#[test]
fn default_throws_behave_as_their_kind_promises() {
    let g = generator(DEFAULT_TOML);
    let scenario = g.scenario().clone();
    let mut seen = [0usize; 3];
    for i in 0..30 {
        let throw = g.throw(i).unwrap();
        let release = throw.release.position_in_world;
        assert!(
            (6.0..=7.0).contains(&release.x),
            "thrower 6–7 m away, got {}",
            release.x
        );
        let aim = throw.aim_point_in_world;
        let crossing_s = throw
            .trajectory
            .first_crossing(0.0, |s| s.position_in_world.x - aim.x)
            .expect("every throw reaches its target plane");
        let at_target = throw
            .trajectory
            .sample(crossing_s)
            .unwrap()
            .position_in_world;
        // The thrower's errors move the ball by centimetres, not decimetres.
        assert!(
            (at_target.y - aim.y).abs() < 0.15,
            "throw {i}: off by {} m sideways",
            at_target.y - aim.y
        );
        match throw.class {
            ThrowClass::Flying => {
                seen[0] += 1;
                assert_eq!(
                    impacts_before(&throw, crossing_s),
                    0,
                    "throw {i} touched the floor"
                );
                assert!(
                    (at_target.z - aim.z).abs() < 0.15,
                    "throw {i}: off by {} m in height",
                    at_target.z - aim.z
                );
                let f = &scenario.flying.flight_time_s;
                assert!(
                    (f.min - 0.05..=f.max + 0.05).contains(&crossing_s),
                    "flight of {crossing_s} s"
                );
            }
            ThrowClass::Bouncing => {
                seen[1] += 1;
                assert_eq!(
                    impacts_before(&throw, crossing_s),
                    1,
                    "throw {i} must bounce once"
                );
                assert!(
                    (at_target.z - aim.z).abs() < 0.15,
                    "throw {i}: off by {} m in height",
                    at_target.z - aim.z
                );
                assert!(
                    (0.5..=1.6).contains(&crossing_s),
                    "arrival after {crossing_s} s"
                );
            }
            ThrowClass::Rolling => {
                seen[2] += 1;
                let contact_z = throw.physics.contact_height_m();
                for knot in throw.trajectory.knots() {
                    assert_ne!(knot.state.phase, Phase::Flying, "throw {i} left the floor");
                    assert_eq!(knot.state.position_in_world.z, contact_z);
                }
                let r = &scenario.rolling.arrival_time_s;
                assert!(
                    (r.min - 0.1..=r.max + 0.1).contains(&crossing_s),
                    "rolled for {crossing_s} s"
                );
            }
        }
        assert!(
            throw.passes_through_workspace(),
            "throw {i} aimed inside the reach must enter it"
        );
        assert!(throw.workspace_entry_s.unwrap() <= crossing_s);
    }
    assert!(seen.iter().all(|&n| n >= 5), "every kind appears: {seen:?}");
}

#[test]
fn the_mix_decides_the_kind_of_throw() {
    let g = generator("[mix]\nflying = 0.0\nbouncing = 0.0\nrolling = 1.0\n");
    for i in 0..3 {
        assert_eq!(g.throw(i).unwrap().class, ThrowClass::Rolling);
    }
    let g = generator("[mix]\nflying = 1.0\nbouncing = 0.0\nrolling = 0.0\n");
    for i in 0..3 {
        assert_eq!(g.throw(i).unwrap().class, ThrowClass::Flying);
    }
}

#[test]
fn a_throw_aimed_out_of_reach_is_reported_as_unreachable() {
    // Targets 3 m to the side of the arm: far outside the 1.6 m reach.
    let g = generator(
        "[mix]\nflying = 1.0\nbouncing = 0.0\nrolling = 0.0\n\
         [flying]\ntarget.x_m = { min = 0.8, max = 0.8 }\ntarget.y_m = { min = 3.0, max = 3.0 }\n\
         target.z_m = { min = 1.0, max = 1.0 }\n",
    );
    let throw = g.throw(0).unwrap();
    assert!(!throw.passes_through_workspace());
    assert!(throw.closest_to_reach_centre_m > 1.6);
}

#[test]
fn no_single_linear_bounce_model_fits_every_throw() {
    // Fit the estimator's bounce model v_out = K_b v_in (eq. 13, diagonal K_b, b_b = 0) by least
    // squares to the first bounce of default bouncing throws, as the paper fitted it to 20 mocap
    // throws: the vertical coefficient comes out near the paper's 0.785, and what it leaves
    // unexplained is far above measurement-level noise.
    let g = generator("[mix]\nflying = 0.0\nbouncing = 1.0\nrolling = 0.0\n");
    let impacts: Vec<_> = (0..12)
        .map(|i| {
            let throw = g.throw(i).unwrap();
            match throw.trajectory.events()[0].kind {
                BallEventKind::Bounce(impact) => impact,
                other => panic!("throw {i}: first event {other:?}"),
            }
        })
        .collect();
    let fit = |axis: usize| {
        let num: f64 = impacts
            .iter()
            .map(|b| b.velocity_in[axis] * b.velocity_out[axis])
            .sum();
        let den: f64 = impacts.iter().map(|b| b.velocity_in[axis].powi(2)).sum();
        let k = num / den;
        let rms = (impacts
            .iter()
            .map(|b| (b.velocity_out[axis] - k * b.velocity_in[axis]).powi(2))
            .sum::<f64>()
            / impacts.len() as f64)
            .sqrt();
        (k, rms)
    };
    let (k_along, rms_along) = fit(0);
    let (k_vertical, rms_vertical) = fit(2);
    assert!(
        (-0.84..=-0.72).contains(&k_vertical),
        "vertical K_b {k_vertical}"
    );
    assert!((0.3..=0.8).contains(&k_along), "along-throw K_b {k_along}");
    assert!(rms_along > 0.1, "along-throw residual only {rms_along} m/s");
    assert!(
        rms_vertical > 0.05,
        "vertical residual only {rms_vertical} m/s"
    );
}

#[test]
fn the_bouncing_throws_without_spin_are_thrown_spin_free_with_the_nominal_ball() {
    let generator = generator(include_str!("../scenarios/bouncing-without-spin.toml"));
    let nominal = Scenario::default().ball;
    for i in 0..5 {
        let throw = generator.throw(i).unwrap();
        assert_eq!(throw.class, ThrowClass::Bouncing, "throw {i}");
        assert_eq!(throw.release.spin_in_world, Vector3::zeros(), "throw {i}");
        let contact = throw.physics.contact;
        assert_eq!(contact.restitution, nominal.restitution.mean, "throw {i}");
        assert_eq!(
            contact.friction_coefficient, nominal.friction_coefficient.mean,
            "throw {i}"
        );
        assert_eq!(throw.physics.mass_kg, nominal.mass_kg.mean, "throw {i}");
    }
}
