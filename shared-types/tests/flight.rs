//! The flight model against closed forms: the drag-free parabola (eq. 9), one-dimensional
//! quadratic drag, the drag-free bounce, the spin lift's circle, and RK4's order of convergence.

use approx::assert_relative_eq;
use nalgebra::{Point3, Vector3};
use shared_types::flight::{
    AdvanceError, BallState, BallisticModel, FlightConfig, FlightConfigError, FlightPhase,
    drag_free_position, drag_free_velocity,
};

/// Eq. 9 and 13 alone: no drag, and no topspin after a bounce.
fn drag_free_config() -> FlightConfig {
    FlightConfig {
        drag_coefficient: 0.0,
        bounce_topspin_gain: 0.0,
        ..FlightConfig::default()
    }
}

#[test]
fn default_drag_factor_is_the_papers_ball_cross_section() {
    let model = BallisticModel::new(&FlightConfig::default()).unwrap();
    // ½·ρ·c_w·A/m with A = π·r², r = 4.25 cm, m = 32 g.
    let area = std::f64::consts::PI * 0.0425 * 0.0425;
    let expected = 0.5 * 1.293 * 0.45 * area / 0.032;
    assert_relative_eq!(model.drag_per_m(), expected, max_relative = 1e-12);
    assert!((0.05..0.053).contains(&model.drag_per_m()));
    assert_relative_eq!(model.contact_height_m(), 0.0425);
}

#[test]
fn lift_factor_is_the_low_spin_magnus_force_of_the_papers_ball() {
    // ½·ρ·A·C_L·v² with C_L = c_L·r·ω/v and A = π·r²: ½·ρ·π·r³·c_L·ω·v = (ρ·π·d³/16)·c_L·ω·v.
    let config = FlightConfig::default();
    let model = BallisticModel::new(&config).unwrap();
    let r = 0.5 * config.ball_diameter_m;
    let force_per_spin_and_speed =
        0.5 * config.air_density_kg_m3 * std::f64::consts::PI * r * r * r * config.lift_slope;
    assert_relative_eq!(
        model.lift_per_rad(),
        force_per_spin_and_speed / config.ball_mass_kg,
        max_relative = 1e-12
    );
}

#[test]
fn a_spin_about_the_vertical_turns_a_drag_free_throw_on_a_circle_and_leaves_its_fall() {
    // With ω = ω_z·ẑ the lift m·(ω × v) is horizontal and square to the horizontal velocity:
    // that velocity turns at Ω = m·ω_z, x = (v/Ω)·sin Ωt, y = (v/Ω)·(1 − cos Ωt), while the
    // fall z = z₀ − ½·g·t² is untouched.
    let model = BallisticModel::new(&drag_free_config()).unwrap();
    let (speed, spin_z, z0) = (7.0, 60.0, 50.0);
    let omega = model.lift_per_rad() * spin_z;
    let mut state = BallState::launch_spinning(
        Point3::new(0.0, 0.0, z0),
        Vector3::new(speed, 0.0, 0.0),
        Vector3::new(0.0, 0.0, spin_z),
    );
    let g = -model.gravity().z;
    for k in 1..=100 {
        let t = k as f64 * 0.01;
        model.advance(&mut state, t).unwrap();
        let expected = Point3::new(
            speed / omega * (omega * t).sin(),
            speed / omega * (1.0 - (omega * t).cos()),
            z0 - 0.5 * g * t * t,
        );
        assert_relative_eq!(state.position, expected, epsilon = 1e-9);
    }
    assert!(
        state.position.y > 0.1,
        "the lift turned the ball by {} m",
        state.position.y
    );
}

#[test]
fn drag_free_integration_over_sample_intervals_is_the_parabola_of_eq_9() {
    let model = BallisticModel::new(&drag_free_config()).unwrap();
    let p0 = Point3::new(6.5, -0.3, 1.8);
    let v0 = Vector3::new(-6.2, 0.4, 3.1);
    let mut state = BallState::launch(p0, v0);
    // 140 fps with some jitter, integrated one interval after the other.
    let mut t = 0.0;
    for k in 1..120 {
        t += 1.0 / 140.0 + 1e-4 * ((k % 7) as f64 - 3.0);
        model.advance(&mut state, t).unwrap();
        let g = model.gravity();
        assert_relative_eq!(
            state.position,
            drag_free_position(&p0, &v0, &g, t),
            epsilon = 1e-11
        );
        assert_relative_eq!(
            state.velocity,
            drag_free_velocity(&v0, &g, t),
            epsilon = 1e-11
        );
    }
    assert_eq!(state.bounces, 0);
}

#[test]
fn sliding_ball_slows_as_one_dimensional_quadratic_drag() {
    // On the floor eq. 12 loses gravity: v̇ = −k·v², so v(t) = v₀/(1 + k·v₀·t) and
    // x(t) = x₀ + ln(1 + k·v₀·t)/k.
    let model = BallisticModel::new(&FlightConfig::default()).unwrap();
    let k = model.drag_per_m();
    let v0 = 7.0;
    let mut state = BallState {
        phase: FlightPhase::Grounded,
        position: Point3::new(0.0, 0.0, model.contact_height_m()),
        velocity: Vector3::new(v0, 0.0, 0.0),
        ..BallState::launch(Point3::origin(), Vector3::zeros())
    };
    for k_sample in 1..=300 {
        let t = k_sample as f64 / 100.0;
        model.advance(&mut state, t).unwrap();
        assert_relative_eq!(
            state.velocity.x,
            v0 / (1.0 + k * v0 * t),
            max_relative = 1e-9
        );
        assert_relative_eq!(
            state.position.x,
            (1.0 + k * v0 * t).ln() / k,
            max_relative = 1e-9
        );
        assert_eq!(state.position.z, model.contact_height_m());
        assert_eq!(state.velocity.y, 0.0);
    }
}

#[test]
fn airborne_drag_decelerates_a_horizontal_throw_as_the_one_dimensional_law_at_first() {
    // In flight gravity adds a vertical speed g·t, so the horizontal law holds only while g·t ≪ v.
    let model = BallisticModel::new(&FlightConfig::default()).unwrap();
    let k = model.drag_per_m();
    let v0 = 10.0;
    let start = BallState::launch(Point3::new(0.0, 0.0, 2.0), Vector3::new(v0, 0.0, 0.0));
    let t = 0.02;
    let state = model.state_at(&start, t).unwrap();
    assert_relative_eq!(
        state.velocity.x,
        v0 / (1.0 + k * v0 * t),
        max_relative = 1e-4
    );
}

#[test]
fn bounce_applies_k_b_and_b_b_exactly_at_the_located_impact_time() {
    let config = FlightConfig {
        bounce_offset_mps: [0.05, -0.02, 0.1],
        ..drag_free_config()
    };
    let model = BallisticModel::new(&config).unwrap();
    let g = model.gravity();
    let p0 = Point3::new(6.0, 0.2, 1.5);
    let v0 = Vector3::new(-7.0, -0.3, 1.0);
    // Drag-free impact: z₀ + v_z·t − ½·g·t² = contact height, the positive root.
    let gz = -g.z;
    let dz = p0.z - model.contact_height_m();
    let t_impact = (v0.z + (v0.z * v0.z + 2.0 * gz * dz).sqrt()) / gz;
    let p_impact = drag_free_position(&p0, &v0, &g, t_impact);
    let v_in = drag_free_velocity(&v0, &g, t_impact);
    let gain = Vector3::from(config.bounce_gain);
    let v_out = gain.component_mul(&v_in) + Vector3::from(config.bounce_offset_mps);

    let mut state = BallState::launch(p0, v0);
    let mut t = 0.0;
    while t < t_impact + 0.3 {
        t += 1.0 / 140.0;
        model.advance(&mut state, t).unwrap();
        let (expected_p, expected_v) = if t < t_impact {
            (
                drag_free_position(&p0, &v0, &g, t),
                drag_free_velocity(&v0, &g, t),
            )
        } else {
            let dt = t - t_impact;
            (
                drag_free_position(&p_impact, &v_out, &g, dt),
                drag_free_velocity(&v_out, &g, dt),
            )
        };
        assert_relative_eq!(state.position, expected_p, epsilon = 1e-10);
        assert_relative_eq!(state.velocity, expected_v, epsilon = 1e-10);
    }
    assert_eq!(state.bounces, 1);
    assert_relative_eq!(state.last_impact_secs.unwrap(), t_impact, epsilon = 1e-12);
    assert_eq!(state.phase, FlightPhase::Airborne);
}

#[test]
fn a_bounce_correction_adds_to_the_first_bounce_only() {
    let model = BallisticModel::new(&drag_free_config()).unwrap();
    let g = model.gravity();
    let gz = -g.z;
    let correction = Vector3::new(0.3, -0.2, 0.4);
    // Dropped from rest: each impact comes at the speed the last one left with.
    let p0 = Point3::new(1.0, 0.0, 1.0);
    let t_first = (2.0 * (p0.z - model.contact_height_m()) / gz).sqrt();
    let v_in = Vector3::new(0.0, 0.0, -gz * t_first);
    let first_out = model.bounce(&v_in) + correction;
    let t_second = t_first + 2.0 * first_out.z / gz;
    let second_in = Vector3::new(first_out.x, first_out.y, -first_out.z);
    let second_out = model.bounce(&second_in);

    let mut state = BallState::launch(p0, Vector3::zeros()).with_bounce_correction(correction);
    for (bounces, impact_secs, departure) in [(1, t_first, first_out), (2, t_second, second_out)] {
        model.advance(&mut state, impact_secs + 0.01).unwrap();
        assert_eq!(state.bounces, bounces);
        assert_relative_eq!(
            state.velocity,
            drag_free_velocity(&departure, &g, 0.01),
            epsilon = 1e-9
        );
        assert_eq!(state.bounce_correction_mps, Vector3::zeros());
    }
}

#[test]
fn a_bounce_slower_than_the_landing_speed_leaves_the_ball_sliding_on_the_floor() {
    let model = BallisticModel::new(&drag_free_config()).unwrap();
    let contact = model.contact_height_m();
    // Dropped 1 mm: it hits at √(2·g·0.001) ≈ 0.14 m/s and would leave at 0.11 m/s < 0.15 m/s.
    let start = BallState::launch(
        Point3::new(1.0, 0.0, contact + 0.001),
        Vector3::new(-2.0, 0.0, 0.0),
    );
    let state = model.state_at(&start, 0.5).unwrap();
    assert_eq!(state.phase, FlightPhase::Grounded);
    assert_eq!(state.bounces, 1);
    assert_eq!(state.position.z, contact);
    assert_eq!(state.velocity.z, 0.0);
    // Without drag the horizontal velocity after the bounce is K_b·v_in, then constant.
    let t_impact = (2.0 * 0.001 / 9.81_f64).sqrt();
    assert_relative_eq!(state.last_impact_secs.unwrap(), t_impact, epsilon = 1e-12);
    let vx_out = drag_free_config().bounce_gain[0] * -2.0;
    assert_relative_eq!(state.velocity.x, vx_out, epsilon = 1e-12);
    assert_relative_eq!(
        state.position.x,
        1.0 - 2.0 * t_impact + vx_out * (0.5 - t_impact),
        epsilon = 1e-10
    );
}

#[test]
fn a_bounce_leaves_the_ball_with_topspin_whose_lift_turns_its_velocity_about_the_spin() {
    // Without drag, a ball leaving the floor along x with ω = κ·(ẑ × v_out)/r = ω_y·ŷ feels
    // m·(ω × v) = Ω·(v_z, 0, −v_x), Ω = m·ω_y: with u = v_x + i·v_z, u̇ = −iΩ·u − i·g, so
    // u(t) = −g/Ω + (u₀ + g/Ω)·e^(−iΩt), and the position is its integral.
    let config = FlightConfig {
        drag_coefficient: 0.0,
        ..FlightConfig::default()
    };
    let model = BallisticModel::new(&config).unwrap();
    let g = -model.gravity().z;
    let p0 = Point3::new(3.0, 0.0, 0.8);
    let v0 = Vector3::new(-6.0, 0.0, -1.0);
    let dz = p0.z - model.contact_height_m();
    let t_impact = (v0.z + (v0.z * v0.z + 2.0 * g * dz).sqrt()) / g;
    let p_impact = drag_free_position(&p0, &v0, &model.gravity(), t_impact);
    let v_in = drag_free_velocity(&v0, &model.gravity(), t_impact);
    let v_out = Vector3::from(config.bounce_gain).component_mul(&v_in);
    let spin_y = config.bounce_topspin_gain * v_out.x / (0.5 * config.ball_diameter_m);
    let omega = model.lift_per_rad() * spin_y;
    let (a_r, a_i) = (v_out.x + g / omega, v_out.z);

    let mut state = BallState::launch(p0, v0);
    model.advance(&mut state, t_impact + 1e-6).unwrap();
    assert_eq!(state.bounces, 1);
    assert_relative_eq!(
        state.spin_rad_s,
        Vector3::new(0.0, spin_y, 0.0),
        epsilon = 1e-9
    );
    assert!(spin_y < -25.0, "topspin {spin_y} rad/s");
    for k in 1..=40 {
        let t = t_impact + k as f64 * 0.01;
        model.advance(&mut state, t).unwrap();
        let theta = omega * (t - t_impact);
        let expected = Point3::new(
            p_impact.x - g / omega * (t - t_impact)
                + (a_r * theta.sin() + a_i * (1.0 - theta.cos())) / omega,
            p_impact.y,
            p_impact.z + (a_i * theta.sin() - a_r * (1.0 - theta.cos())) / omega,
        );
        assert_relative_eq!(state.position, expected, epsilon = 1e-9);
    }
    // The lift pulled the rising ball down: below the parabola after 0.4 s by centimetres.
    let parabola = drag_free_position(&p_impact, &v_out, &model.gravity(), 0.4);
    assert!(
        parabola.z - state.position.z > 0.03,
        "{} m below",
        parabola.z - state.position.z
    );
}

#[test]
fn rk4_error_falls_with_the_fourth_power_of_the_step() {
    let p0 = Point3::new(6.5, 0.0, 1.8);
    let v0 = Vector3::new(-12.0, 1.0, 4.0);
    let end_position = |step: f64| {
        let config = FlightConfig {
            drag_coefficient: 4.5, // ten times the drag, so the error is well above round-off
            max_step_secs: step,
            ..FlightConfig::default()
        };
        let model = BallisticModel::new(&config).unwrap();
        model
            .state_at(&BallState::launch(p0, v0), 0.6)
            .unwrap()
            .position
    };
    let reference = end_position(0.000_5);
    let error = |step: f64| (end_position(step) - reference).norm();
    let ratio = error(0.02) / error(0.01);
    assert!((13.0..19.0).contains(&ratio), "ratio {ratio}");
}

#[test]
fn integrating_backwards_to_nan_or_for_ever_is_refused() {
    let model = BallisticModel::new(&FlightConfig::default()).unwrap();
    let mut state = BallState::launch(Point3::new(0.0, 0.0, 1.0), Vector3::zeros());
    model.advance(&mut state, 0.1).unwrap();
    assert!(matches!(
        model.advance(&mut state, 0.05),
        Err(AdvanceError::Backwards { .. })
    ));
    assert!(matches!(
        model.advance(&mut state, f64::NAN),
        Err(AdvanceError::NotFiniteTime { .. })
    ));
    let mut copy = state;
    assert!(matches!(
        model.advance(&mut copy, 1e9),
        Err(AdvanceError::TooLong { .. })
    ));
    state.velocity.x = f64::INFINITY;
    assert!(matches!(
        model.advance(&mut state, 0.2),
        Err(AdvanceError::NotFiniteState { .. })
    ));
}

#[test]
fn config_reads_from_toml_and_refuses_unknown_keys_and_bad_values() {
    let config: FlightConfig =
        toml::from_str("ball_mass_kg = 0.05\nfloor_height_m = -0.1").unwrap();
    assert_eq!(config.ball_mass_kg, 0.05);
    assert_eq!(config.bounce_gain, FlightConfig::default().bounce_gain);
    assert!(toml::from_str::<FlightConfig>("ball_weight = 1.0").is_err());

    let bad = |config: FlightConfig| BallisticModel::new(&config).unwrap_err();
    assert!(matches!(
        bad(FlightConfig {
            ball_mass_kg: 0.0,
            ..FlightConfig::default()
        }),
        FlightConfigError::NotPositive {
            field: "ball_mass_kg",
            ..
        }
    ));
    assert!(matches!(
        bad(FlightConfig {
            bounce_gain: [0.5, 0.5, 0.7],
            ..FlightConfig::default()
        }),
        FlightConfigError::BounceDoesNotReverse { .. }
    ));
    assert!(matches!(
        bad(FlightConfig {
            floor_height_m: f64::NAN,
            ..FlightConfig::default()
        }),
        FlightConfigError::NotFinite { .. }
    ));
}

#[test]
fn the_bounce_before_a_point_is_found_back_along_a_drag_free_arc() {
    let model = BallisticModel::new(&FlightConfig {
        drag_coefficient: 0.0,
        ..FlightConfig::default()
    })
    .unwrap();
    // Truth: an arc leaving the floor point at (2.4, 0.4) with (−3, 0.1, 3.5) m/s.
    let contact = Point3::new(2.4, 0.4, model.contact_height_m());
    let v_out = Vector3::new(-3.0, 0.1, 3.5);
    for after in [0.1, 0.3, 0.5, 0.65] {
        let at = drag_free_position(&contact, &v_out, &model.gravity(), after);
        let velocity = drag_free_velocity(&v_out, &model.gravity(), after);
        let sut = model.bounce_before(&at.coords, &velocity).unwrap();
        assert_relative_eq!(sut.before_secs, after, epsilon = 1e-9);
        assert_relative_eq!(sut.point, contact.coords, epsilon = 1e-9);
    }
    let on_floor = Vector3::new(1.0, 0.0, 0.5 * model.contact_height_m());
    assert_eq!(model.bounce_before(&on_floor, &v_out), None);
    let nan = Vector3::new(f64::NAN, 0.0, 1.0);
    assert_eq!(model.bounce_before(&nan, &v_out), None);
}
