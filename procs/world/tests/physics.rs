//! The ball's physics against closed forms.

use approx::assert_relative_eq;
use nalgebra::Vector3;
use world::{
    BallEventKind, BallPhysics, BallSimulator, BallState, ContactParams, MAX_STEP_S, Phase,
    Trajectory,
};

const G: f64 = 9.81;
const R: f64 = 0.0425;

/// The default ball without air, with a speed-independent restitution.
fn vacuum() -> BallPhysics {
    BallPhysics {
        air_density_kg_m3: 0.0,
        contact: ContactParams {
            restitution_slope_per_m_s: 0.0,
            ..ContactParams::default()
        },
        ..BallPhysics::default()
    }
}

#[test]
fn drag_free_spin_free_flight_is_the_parabola() {
    let p0 = Vector3::new(6.5, 0.3, 1.8);
    let v0 = Vector3::new(-6.0, -0.4, 4.0);
    let trajectory = Trajectory::simulate(
        vacuum(),
        BallState::flying(p0, v0, Vector3::zeros()),
        0.0,
        0.9,
        0.25e-3,
    )
    .unwrap();
    assert!(trajectory.events().is_empty());
    for t in [0.0, 0.1234, 0.5, 0.77777, 0.9] {
        let state = trajectory.sample(t).unwrap();
        let expected = p0 + v0 * t + 0.5 * Vector3::new(0.0, 0.0, -G) * t * t;
        assert_relative_eq!(state.position_in_world, expected, epsilon = 1e-11);
        assert_relative_eq!(
            state.velocity_in_world,
            v0 + Vector3::new(0.0, 0.0, -G * t),
            epsilon = 1e-11
        );
    }
}

#[test]
fn falling_ball_follows_the_quadratic_drag_closed_form_to_terminal_velocity() {
    let physics = BallPhysics::default();
    // m v̇ = −m g + ½ρc_wA v²  ⇒  v(t) = −v_t tanh(g t / v_t),  z(t) = z₀ − (v_t²/g) ln cosh(g t / v_t).
    let k = 0.5 * 1.293 * 0.45 * std::f64::consts::PI * R * R / 0.032;
    let terminal = (G / k).sqrt();
    let z0 = 5000.0;
    let trajectory = Trajectory::simulate(
        physics,
        BallState::flying(
            Vector3::new(0.0, 0.0, z0),
            Vector3::zeros(),
            Vector3::zeros(),
        ),
        0.0,
        25.0,
        MAX_STEP_S,
    )
    .unwrap();
    for t in [0.5, 2.0, 5.0, 25.0] {
        let state = trajectory.sample(t).unwrap();
        let x = G * t / terminal;
        assert_relative_eq!(
            state.velocity_in_world.z,
            -terminal * x.tanh(),
            max_relative = 1e-9
        );
        let fallen = terminal * terminal / G * x.cosh().ln();
        assert_relative_eq!(state.position_in_world.z, z0 - fallen, max_relative = 1e-10);
    }
    let final_speed = trajectory.sample(25.0).unwrap().velocity_in_world.norm();
    assert_relative_eq!(final_speed, terminal, max_relative = 1e-6);
    assert!(
        (terminal - 13.8).abs() < 0.2,
        "paper's ball: v_t ≈ 13.8 m/s"
    );
}

#[test]
fn a_bounce_keeps_e_of_the_normal_speed_and_e_squared_of_the_height() {
    // On a raised floor, to check that the floor height is honoured everywhere.
    let floor = 0.25;
    let physics = BallPhysics {
        floor_height_m: floor,
        ..vacuum()
    };
    let drop_m = 1.2;
    let trajectory = Trajectory::simulate(
        physics,
        BallState::flying(
            Vector3::new(0.0, 0.0, floor + R + drop_m),
            Vector3::zeros(),
            Vector3::zeros(),
        ),
        0.0,
        1.5,
        0.25e-3,
    )
    .unwrap();
    let first = trajectory.events()[0];
    let BallEventKind::Bounce(impact) = first.kind else {
        panic!("expected a bounce, got {:?}", first.kind);
    };
    let impact_speed = (2.0 * G * drop_m).sqrt();
    assert_relative_eq!(first.time_s, (2.0 * drop_m / G).sqrt(), epsilon = 1e-11);
    assert_relative_eq!(-impact.velocity_in.z, impact_speed, max_relative = 1e-11);
    assert_relative_eq!(
        impact.velocity_out.z,
        0.785 * impact_speed,
        max_relative = 1e-11
    );
    // Apex after the bounce: where the vertical velocity falls through zero.
    let apex_s = trajectory
        .first_crossing(first.time_s, |s| s.velocity_in_world.z)
        .unwrap();
    let apex = trajectory.sample(apex_s).unwrap();
    assert_relative_eq!(
        first.state_after.position_in_world.z,
        floor + R,
        epsilon = 1e-12
    );
    assert_relative_eq!(
        apex.position_in_world.z - floor - R,
        0.785 * 0.785 * drop_m,
        max_relative = 1e-9
    );
}

#[test]
fn restitution_follows_its_speed_law_at_every_bounce() {
    let physics = BallPhysics {
        air_density_kg_m3: 0.0,
        ..BallPhysics::default()
    };
    let drop_m = 2.0;
    let trajectory = Trajectory::simulate(
        physics,
        BallState::flying(
            Vector3::new(0.0, 0.0, R + drop_m),
            Vector3::zeros(),
            Vector3::zeros(),
        ),
        0.0,
        6.0,
        0.25e-3,
    )
    .unwrap();
    let mut speed = (2.0 * G * drop_m).sqrt();
    let mut bounces = 0;
    for event in trajectory.events() {
        let BallEventKind::Bounce(impact) = event.kind else {
            continue;
        };
        // e(v) = 0.785 · (1 − 0.02 · (v − 5)), the documented default law.
        let e = 0.785 * (1.0 - 0.02 * (speed - 5.0));
        assert_relative_eq!(-impact.velocity_in.z, speed, max_relative = 1e-9);
        assert_relative_eq!(impact.velocity_out.z, e * speed, max_relative = 1e-9);
        speed *= e; // in vacuum the ball comes back down as fast as it left
        bounces += 1;
    }
    assert!(bounces >= 8, "only {bounces} bounces");
}

#[test]
fn a_fast_ball_with_the_largest_step_meets_the_floor_exactly_once_at_the_right_time() {
    let physics = vacuum();
    let (z0, vz) = (1.0, -150.0); // 7.5 cm per 0.5 ms step, more than the radius
    let mut simulator = BallSimulator::new(
        physics,
        BallState::flying(
            Vector3::new(0.0, 0.0, z0),
            Vector3::new(0.0, 0.0, vz),
            Vector3::zeros(),
        ),
        0.0,
        MAX_STEP_S,
    )
    .unwrap();
    let mut events = Vec::new();
    let mut lowest = f64::INFINITY;
    let mut t = 0.0;
    while t < 0.02 {
        t += 0.37e-3; // slice time off the grid on purpose
        let state = simulator.advance_to_with(t, |e| events.push(*e)).unwrap();
        lowest = lowest.min(state.position_in_world.z);
    }
    // z₀ + v t − ½ g t² = r  ⇒  t = (v + √(v² + 2 g (z₀ − r))) / g with v = |v_z| downwards.
    let v = -vz;
    let expected_s = (-v + (v * v + 2.0 * G * (z0 - R)).sqrt()) / G;
    let first = events.first().expect("the ball must hit the floor");
    assert_relative_eq!(first.time_s, expected_s, epsilon = 1e-11);
    assert_relative_eq!(first.state_after.position_in_world.z, R, epsilon = 1e-12);
    assert!(
        lowest >= R - 1e-12,
        "centre went {} m into the floor",
        R - lowest
    );
}

#[test]
fn a_rolling_ball_decelerates_at_the_rolling_resistance_rate_and_stops() {
    let physics = vacuum();
    let c_rr = physics.contact.rolling_resistance;
    let v0 = 2.0;
    let velocity = Vector3::new(-v0, 0.0, 0.0);
    let start = BallState::on_floor(
        &physics,
        5.0,
        0.0,
        velocity,
        physics.rolling_spin(&velocity, 0.0),
    );
    assert_eq!(start.phase, Phase::Rolling);
    let trajectory = Trajectory::simulate(physics, start, 0.0, 10.0, 0.25e-3).unwrap();
    for t in [0.5, 1.0, 4.0] {
        let state = trajectory.sample(t).unwrap();
        assert_relative_eq!(
            state.velocity_in_world.x,
            -(v0 - c_rr * G * t),
            epsilon = 1e-10
        );
        assert_relative_eq!(
            state.position_in_world.x,
            5.0 - (v0 * t - 0.5 * c_rr * G * t * t),
            epsilon = 1e-10
        );
        assert_relative_eq!(state.position_in_world.z, R, epsilon = 1e-15);
    }
    let rest = trajectory.events().last().unwrap();
    assert_eq!(rest.kind, BallEventKind::CameToRest);
    assert_relative_eq!(rest.time_s, v0 / (c_rr * G), epsilon = 1e-9);
    assert_relative_eq!(
        rest.state_after.position_in_world.x,
        5.0 - v0 * v0 / (2.0 * c_rr * G),
        epsilon = 1e-9
    );
    assert_eq!(trajectory.sample(100.0).unwrap().phase, Phase::Resting);
}

#[test]
fn a_skidding_ball_starts_rolling_at_the_closed_form_time_and_speed() {
    let physics = vacuum();
    let (mu, k) = (physics.contact.friction_coefficient, physics.inertia_factor);
    let v0 = 3.0;
    let start = BallState::on_floor(
        &physics,
        0.0,
        0.0,
        Vector3::new(v0, 0.0, 0.0),
        Vector3::zeros(),
    );
    assert_eq!(start.phase, Phase::Sliding);
    let trajectory = Trajectory::simulate(physics, start, 0.0, 1.0, 0.25e-3).unwrap();
    let rolling = trajectory.events()[0];
    assert_eq!(rolling.kind, BallEventKind::RollingStarted);
    // v = v₀ − μ g t,  r ω = μ g t / k;  they meet at t = k v₀ / (μ g (1 + k)) with v = v₀/(1 + k).
    assert_relative_eq!(
        rolling.time_s,
        k * v0 / (mu * G * (1.0 + k)),
        epsilon = 1e-11
    );
    assert_relative_eq!(
        rolling.state_after.velocity_in_world.x,
        v0 / (1.0 + k),
        epsilon = 1e-9
    );
}

#[test]
fn hook_spin_bends_a_skidding_ball_along_a_parabola() {
    let physics = vacuum();
    let mu = physics.contact.friction_coefficient;
    let v0 = Vector3::new(-4.0, 0.0, 0.0);
    let hook = 60.0; // rad/s about the direction of travel (−x)
    let spin = hook * Vector3::new(-1.0, 0.0, 0.0);
    let start = BallState::on_floor(&physics, 6.0, 0.0, v0, spin);
    let trajectory = Trajectory::simulate(physics, start, 0.0, 2.0, 0.25e-3).unwrap();
    // Contact point velocity u = v + ω × (−r ẑ) = (−4, −r·hook); friction −μ g û is constant.
    let slip = Vector3::new(v0.x, -R * hook, 0.0);
    let a = -mu * G * slip / slip.norm();
    let rolling_s = trajectory.events()[0].time_s;
    for t in [0.05, 0.1, 0.8 * rolling_s] {
        let p = trajectory.sample(t).unwrap().position_in_world;
        let expected = Vector3::new(6.0, 0.0, R) + v0 * t + 0.5 * a * t * t;
        assert_relative_eq!(p, expected, epsilon = 1e-10);
    }
    let end = trajectory.sample(2.0).unwrap().position_in_world;
    assert!(
        end.y > 0.05,
        "the path must bend towards +y, ends at y = {}",
        end.y
    );
}

#[test]
fn spin_about_the_vertical_bends_a_rolling_ball_by_magnus_lift() {
    let physics = BallPhysics::default();
    let velocity = Vector3::new(-4.0, 0.0, 0.0);
    let spin_z = 40.0;
    let start = BallState::on_floor(
        &physics,
        6.0,
        0.0,
        velocity,
        physics.rolling_spin(&velocity, spin_z),
    );
    let trajectory = Trajectory::simulate(physics, start, 0.0, 1.0, 0.25e-3).unwrap();
    // Initial lateral force ½ρA C_L v² along ω̂⊥ × v̂, with ω⊥ the spin part across v (the
    // rolling spin along +y, ω_z along +z) and C_L = S/(1 + 2S); static friction leaves the centre
    // an effective mass m (1 + k).
    let rolling = 4.0 / R;
    let spin_perp = Vector3::new(0.0, rolling, spin_z);
    let s = R * spin_perp.norm() / 4.0;
    let c_l = s / (1.0 + 2.0 * s);
    let lift = 0.5 * 1.293 * std::f64::consts::PI * R * R * c_l * 16.0;
    let lateral = lift * spin_perp.normalize().cross(&Vector3::new(-1.0, 0.0, 0.0)).y;
    let a_y = lateral / (0.032 * 1.6);
    let t = 0.01;
    let y = trajectory.sample(t).unwrap().position_in_world.y;
    assert_relative_eq!(y, 0.5 * a_y * t * t, max_relative = 0.02);
    assert!(
        a_y < 0.0,
        "ω_z > 0 on a ball moving along −x pushes it towards −y"
    );
    assert!(trajectory.sample(1.0).unwrap().position_in_world.y < -0.05);
}

#[test]
fn backspin_lifts_a_flying_ball_by_the_closed_form_magnus_force() {
    let physics = BallPhysics::default();
    let v0 = Vector3::new(-7.0, 0.0, 0.0);
    let spin = Vector3::new(0.0, 25.0, 0.0);
    let trajectory = Trajectory::simulate(
        physics,
        BallState::flying(Vector3::new(6.0, 0.0, 2.0), v0, spin),
        0.0,
        0.1,
        0.25e-3,
    )
    .unwrap();
    let s = R * 25.0 / 7.0;
    let area = std::f64::consts::PI * R * R;
    let lift = 0.5 * 1.293 * area * (s / (1.0 + 2.0 * s)) * 49.0 / 0.032;
    let t = 0.002;
    let v = trajectory.sample(t).unwrap().velocity_in_world;
    assert_relative_eq!((v.z) / t, lift - G, max_relative = 1e-3);
}

#[test]
fn how_time_is_sliced_never_changes_the_trajectory() {
    let physics = BallPhysics::default();
    let start = BallState::flying(
        Vector3::new(6.5, 0.0, 1.5),
        Vector3::new(-6.5, 0.2, 0.6),
        Vector3::new(3.0, 10.0, -4.0),
    );
    let trajectory = Trajectory::simulate(physics, start, 0.0, 2.0, 0.25e-3).unwrap();
    assert!(!trajectory.events().is_empty());
    let mut simulator = BallSimulator::new(physics, start, 0.0, 0.25e-3).unwrap();
    let mut live_events = Vec::new();
    let mut t = 0.0;
    while t + 0.000_713 <= 2.0 {
        t += 0.000_713;
        let live = simulator
            .advance_to_with(t, |e| live_events.push(*e))
            .unwrap();
        let recorded = trajectory.sample(t).unwrap();
        assert_eq!(
            live.position_in_world, recorded.position_in_world,
            "at {t} s"
        );
        assert_eq!(live.spin_in_world, recorded.spin_in_world, "at {t} s");
    }
    let recorded_events: Vec<_> = trajectory
        .events()
        .iter()
        .filter(|e| e.time_s <= t)
        .copied()
        .collect();
    assert_eq!(live_events, recorded_events);
}

#[test]
fn a_dropped_ball_comes_to_rest_on_the_floor() {
    let physics = BallPhysics::default();
    let start = BallState::flying(
        Vector3::new(0.0, 0.0, 1.0),
        Vector3::new(1.0, 0.0, 0.0),
        Vector3::new(0.0, 0.0, 5.0),
    );
    let trajectory = Trajectory::simulate(physics, start, 0.0, 60.0, 0.5e-3).unwrap();
    assert!(trajectory.came_to_rest());
    let events = trajectory.events();
    assert!(
        events
            .iter()
            .filter(|e| matches!(e.kind, BallEventKind::Bounce(_)))
            .count()
            >= 3
    );
    assert!(
        events
            .iter()
            .any(|e| matches!(e.kind, BallEventKind::Landing(_)))
    );
    assert_eq!(events.last().unwrap().kind, BallEventKind::CameToRest);
    let last = trajectory.knots().last().unwrap().state;
    assert_relative_eq!(last.position_in_world.z, R, epsilon = 1e-12);
    assert_eq!(last.velocity_in_world, Vector3::zeros());
}

#[test]
fn the_truth_log_samples_every_four_milliseconds() {
    let physics = BallPhysics::default();
    let start = BallState::flying(
        Vector3::new(6.0, 0.0, 1.8),
        Vector3::new(-6.0, 0.0, 3.5),
        Vector3::zeros(),
    );
    let trajectory = Trajectory::simulate(physics, start, 0.0, 1.0, 0.25e-3).unwrap();
    let log: Vec<_> = trajectory.truth_log(world::MOCAP_PERIOD_S).collect();
    assert_eq!(log.len(), 251);
    for (i, sample) in log.iter().enumerate() {
        assert_relative_eq!(sample.time_s, i as f64 * 0.004, epsilon = 1e-12);
        assert_eq!(sample.state, trajectory.sample(sample.time_s).unwrap());
    }
}

#[test]
fn bad_inputs_are_refused_with_typed_errors() {
    let physics = BallPhysics::default();
    let below = BallState::flying(
        Vector3::new(0.0, 0.0, 0.01),
        Vector3::zeros(),
        Vector3::zeros(),
    );
    assert!(matches!(
        BallSimulator::new(physics, below, 0.0, 0.25e-3),
        Err(world::SimulatorCreateError::BelowFloor { .. })
    ));
    let fine = BallState::flying(
        Vector3::new(0.0, 0.0, 1.0),
        Vector3::zeros(),
        Vector3::zeros(),
    );
    assert!(matches!(
        BallSimulator::new(physics, fine, 0.0, 1e-3),
        Err(world::SimulatorCreateError::Step { .. })
    ));
    let mut simulator = BallSimulator::new(physics, fine, 0.0, 0.25e-3).unwrap();
    simulator.advance_to(0.1).unwrap();
    assert!(matches!(
        simulator.advance_to(0.05),
        Err(world::AdvanceError::Backwards { .. })
    ));
    let trajectory = Trajectory::simulate(physics, fine, 0.0, 0.1, 0.25e-3).unwrap();
    assert!(matches!(
        trajectory.sample(0.2),
        Err(world::SampleError::AfterEnd { .. })
    ));
    assert!(matches!(
        trajectory.sample(-0.1),
        Err(world::SampleError::BeforeStart { .. })
    ));
}
