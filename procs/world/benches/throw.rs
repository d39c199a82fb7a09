//! Cost of simulating one 1.5 s throw of the paper's ball at the default 0.25 ms step, and of
//! making a scenario throw (drawing it, solving its launch, simulating it).

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use std::hint::black_box;
use world::{BallPhysics, BallState, DEFAULT_STEP_S, Scenario, ThrowGenerator, Trajectory};

fn simulate_one_throw(c: &mut Criterion) {
    let physics = BallPhysics::default();
    // A bouncing throw: flight, one bounce, flight.
    let release = BallState::flying(
        Vector3::new(6.5, 0.0, 1.5),
        Vector3::new(-6.5, 0.0, 0.6),
        Vector3::new(0.0, 10.0, 0.0),
    );
    c.bench_function("simulate_1_5_s_throw", |b| {
        b.iter(|| {
            Trajectory::simulate(physics, black_box(release), 0.0, 1.5, DEFAULT_STEP_S)
                .expect("valid throw")
        });
    });
}

fn generate_scenario_throws(c: &mut Criterion) {
    let generator = ThrowGenerator::new(Scenario::default()).expect("default scenario is valid");
    let mut group = c.benchmark_group("generate_default_throw");
    group.sample_size(10);
    // Throws 0, 1 and 8 of the default scenario are bouncing, rolling and flying.
    for index in [0_u64, 1, 8] {
        group.bench_function(format!("throw_{index}"), |b| {
            b.iter(|| generator.throw(black_box(index)).expect("default throw"));
        });
    }
    group.finish();
}

criterion_group!(benches, simulate_one_throw, generate_scenario_throws);
criterion_main!(benches);
