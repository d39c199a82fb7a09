//! One update of the paper's estimator (Levenberg–Marquardt refinement, reliability test,
//! rolling test and catch prediction) with 50, 150 and 300 measurements already held: the cost
//! of the frame that brings the next measurement; with the spin among the unknowns (the default)
//! and without it (the paper's six), side by side.

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;

use common::{Kind, Noise, measurements};
use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use estimator::{PaperConfig, PaperEstimator};

fn refine_update(c: &mut Criterion) {
    let mut without_spin = PaperConfig::default();
    without_spin.refine = estimator::refine::RefineConfig::default().without_spin();
    for (name, config) in [
        ("paper_update", PaperConfig::default()),
        ("paper_update_without_spin", without_spin),
    ] {
        update(c, name, config);
    }
}

fn update(c: &mut Criterion, name: &str, config: PaperConfig) {
    let mut group = c.benchmark_group(name);
    for count in [50usize, 150, 300] {
        // A throw long enough for `count` frames at 140 fps: a lob for 300.
        let mut throw = common::throw(Kind::Flying, 11);
        let common::Truth::Flight { p0, .. } = throw.truth else {
            unreachable!("a flying throw has a flight truth")
        };
        let secs = count as f64 / common::FRAME_RATE_HZ + 0.2;
        let target = nalgebra::Point3::new(common::GOAL_X_M, 0.1, 1.0);
        let v0 = common::aim(&throw.model, p0, target, secs);
        throw.truth = common::Truth::Flight {
            p0,
            v0,
            spin: nalgebra::Vector3::zeros(),
        };
        let noise = Noise {
            sigma_px: 0.2,
            outlier_fraction: 0.0,
        };
        let (ms, _) = measurements(&throw, secs, noise, 11);
        let ms = &ms[..count + 1];
        let mut warm = PaperEstimator::new(config).unwrap();
        for m in &ms[..count] {
            warm.update(*m, m.time_secs).unwrap();
        }
        let next = ms[count];
        group.bench_with_input(BenchmarkId::from_parameter(count), &next, |b, next| {
            b.iter_batched_ref(
                || warm.clone(),
                |sut| {
                    black_box(sut.update(*next, next.time_secs).unwrap());
                },
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, refine_update);
criterion_main!(benches);
