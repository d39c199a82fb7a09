//! Cost of one 2 ms C4G cycle of the simulated cell with a ball in flight: eight 0.25 ms physics
//! steps (servos, fingers, ball, contact checks against 12 capsules) and the C4G packet.

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use world::{Cell, CellConfig, Scenario};

fn one_cycle_with_a_ball_in_flight(c: &mut Cell) -> usize {
    let mut out = [0u8; 1200];
    let now = c.now_nanos() + 2_000_000;
    c.c4g_packet(now, &mut out).expect("the cell advances")
}

fn cell_cycle(criterion: &mut Criterion) {
    let mut cell = Cell::new(Scenario::default(), CellConfig::default()).expect("default cell");
    cell.begin_throw(0, 1_000_000).expect("throw 0");
    cell.advance_to(300_000_000).expect("the ball flies");
    criterion.bench_function("cell_2ms_cycle_ball_in_flight", |b| {
        b.iter_batched_ref(
            || cell.clone(),
            |c| black_box(one_cycle_with_a_ball_in_flight(c)),
            BatchSize::SmallInput,
        )
    });
}

criterion_group!(benches, cell_cycle);
criterion_main!(benches);
