//! One update of each implementation (`paper`, `linear`, `ekf`) with 50, 150 and 300
//! measurements already held: the cost of the frame that brings the next measurement, side by
//! side, through the interface the process uses; and the paper's with the covariance it can
//! compute beyond the paper.

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;

use common::{Kind, Noise, measurements};
use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use estimator::{EstimatorsConfig, Implementation, TrajectoryEstimator, build};

fn update(c: &mut Criterion) {
    let mut group = c.benchmark_group("update");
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
        // The paper's estimator with the covariance it can compute beyond the paper shows what
        // that costs.
        let mut with_covariance = EstimatorsConfig::default();
        with_covariance.paper.covariance = true;
        let variants = [
            ("paper", Implementation::Paper, EstimatorsConfig::default()),
            (
                "paper-with-covariance",
                Implementation::Paper,
                with_covariance,
            ),
            (
                "linear",
                Implementation::Linear,
                EstimatorsConfig::default(),
            ),
            ("ekf", Implementation::Ekf, EstimatorsConfig::default()),
        ];
        for (name, implementation, config) in variants {
            let mut warm = build(implementation, &config).unwrap();
            for m in &ms[..count] {
                warm.update(std::slice::from_ref(m), m.time_secs).unwrap();
            }
            let next = ms[count];
            group.bench_with_input(BenchmarkId::new(name, count), &next, |b, next| {
                b.iter_batched_ref(
                    || warm.clone_box(),
                    |sut: &mut Box<dyn TrajectoryEstimator>| {
                        black_box(
                            sut.update(std::slice::from_ref(next), next.time_secs)
                                .unwrap(),
                        );
                    },
                    BatchSize::SmallInput,
                )
            });
        }
    }
    group.finish();
}

criterion_group!(benches, update);
criterion_main!(benches);
