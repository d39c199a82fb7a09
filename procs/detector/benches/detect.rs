//! Speed of the detector on a rendered 512×368 frame (the paper's image size, VIII-A):
//! first detection over the whole frame (radius 10–14 px), with and without the pyramid,
//! and the 38×38 tracking window with and without sub-pixel refinement, each on every
//! evaluation path the processor has (AVX-512, AVX2, portable); and the whole frame over
//! radius 8–40 px with one pyramid level and with two, on the vector paths.
//!
//! Times are the CPU time of the benchmarking thread, not wall time: on a machine shared
//! with other work, wall time counts the time the thread waits for a core, CPU time only the
//! work of the detector, which is what a pinned detector process would take.

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;

use common::{Background, Ball, Conditions, render};
use criterion::measurement::{Measurement, ValueFormatter};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use detector::{Detector, DetectorConfig, Evaluation, GreyImage, SearchWindow, SubpixelConfig};
use nix::time::{ClockId, clock_gettime};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// CPU time consumed by the calling thread.
struct ThreadCpuTime;

fn thread_cpu_nanos() -> u64 {
    let t = clock_gettime(ClockId::CLOCK_THREAD_CPUTIME_ID).expect("Linux has a thread CPU clock");
    t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
}

impl Measurement for ThreadCpuTime {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        thread_cpu_nanos()
    }
    fn end(&self, start: u64) -> u64 {
        thread_cpu_nanos() - start
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, value: &u64) -> f64 {
        *value as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &Nanos
    }
}

/// Formats nanoseconds in ns, µs or ms.
struct Nanos;

impl ValueFormatter for Nanos {
    fn scale_values(&self, typical: f64, values: &mut [f64]) -> &'static str {
        let (divisor, unit) = if typical < 1e3 {
            (1.0, "ns")
        } else if typical < 1e6 {
            (1e3, "µs")
        } else {
            (1e6, "ms")
        };
        values.iter_mut().for_each(|v| *v /= divisor);
        unit
    }
    fn scale_throughputs(&self, _: f64, _: &Throughput, values: &mut [f64]) -> &'static str {
        values.iter_mut().for_each(|v| *v = 1e9 / *v);
        "calls/s"
    }
    fn scale_for_machines(&self, _: &mut [f64]) -> &'static str {
        "ns"
    }
}

const W: usize = 512;
const H: usize = 368;

fn frame() -> (Vec<u8>, Ball) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let background = Background::random(&mut rng, W, H);
    let ball = Ball {
        x_px: 300.4,
        y_px: 170.7,
        radius_px: 12.3,
        blur_px: (2.0, 1.0),
        light: (0.3, -0.2, 1.0),
        diffuse: 55.0,
        ambient: 170.0,
    };
    let conditions = Conditions {
        noise_sigma: 2.0,
        gain: 1.0,
    };
    (
        render(&mut rng, W, H, &background, &[ball], &conditions),
        ball,
    )
}

fn paths() -> Vec<(&'static str, Evaluation)> {
    [
        ("avx512", Evaluation::Avx512),
        ("avx2", Evaluation::Avx2),
        ("portable", Evaluation::Portable),
    ]
    .into_iter()
    .filter(|(_, e)| e.is_available())
    .collect()
}

fn detector(pyramid_levels: u32, subpixel: bool, evaluation: Evaluation) -> Detector {
    detector_with(
        pyramid_levels,
        subpixel,
        evaluation,
        DetectorConfig::default(),
    )
}

/// As [`detector`], over `base` instead of the defaults.
fn detector_with(
    pyramid_levels: u32,
    subpixel: bool,
    evaluation: Evaluation,
    base: DetectorConfig,
) -> Detector {
    let config = DetectorConfig {
        pyramid_levels,
        evaluation: Some(evaluation),
        subpixel: SubpixelConfig {
            enabled: subpixel,
            ..base.subpixel.clone()
        },
        ..base
    };
    Detector::new(config, W, H).expect("default configuration is valid")
}

fn full_frame(c: &mut Criterion<ThreadCpuTime>) {
    let (pixels, ball) = frame();
    let image = GreyImage::new(&pixels, W, H, W).expect("frame matches its size");
    let mut group = c.benchmark_group("full_frame_512x368_r10-14");
    for (name, evaluation) in paths() {
        for (levels, label) in [(1, "pyramid"), (0, "no_pyramid")] {
            let mut sut = detector(levels, true, evaluation);
            let found = sut.detect_full_frame(&image).expect("frame fits").to_vec();
            assert!(
                found
                    .first()
                    .is_some_and(|c| (c.x_px - ball.x_px).abs() < 0.5),
                "{label}/{name} must find the ball: {found:?}"
            );
            group.bench_function(format!("{label}/{name}"), |b| {
                b.iter(|| black_box(sut.detect_full_frame(black_box(&image)).map(<[_]>::len)))
            });
        }
    }
    group.finish();
}

/// The whole radius range of `monocatch detect --radius 8..40` and of a search after the
/// tracked ball was lost close to the camera: one pyramid level against two.
fn full_frame_wide(c: &mut Criterion<ThreadCpuTime>) {
    let (pixels, ball) = frame();
    let image = GreyImage::new(&pixels, W, H, W).expect("frame matches its size");
    let mut group = c.benchmark_group("full_frame_512x368_r8-40");
    let vector = [Evaluation::Avx512, Evaluation::Avx2];
    for evaluation in vector.into_iter().filter(|e| e.is_available()) {
        for (levels, label) in [(2, "two_levels"), (1, "one_level")] {
            let config = DetectorConfig {
                radius_min_px: 8,
                radius_max_px: 40,
                pyramid_levels: levels,
                evaluation: Some(evaluation),
                ..DetectorConfig::default()
            };
            let mut sut = Detector::new(config, W, H).expect("valid configuration");
            let found = sut.detect_full_frame(&image).expect("frame fits").to_vec();
            assert!(
                found
                    .first()
                    .is_some_and(|c| (c.x_px - ball.x_px).abs() < 0.5),
                "{label} must find the ball: {found:?}"
            );
            group.bench_function(format!("{label}/{evaluation:?}"), |b| {
                b.iter(|| black_box(sut.detect_full_frame(black_box(&image)).map(<[_]>::len)))
            });
        }
    }
    group.finish();
}

fn tracking_window(c: &mut Criterion<ThreadCpuTime>) {
    let (pixels, ball) = frame();
    let image = GreyImage::new(&pixels, W, H, W).expect("frame matches its size");
    // The paper's first window: 38×38 around the predicted position, radii 10–14 px.
    let window = SearchWindow {
        x_px: ball.x_px + 1.6,
        y_px: ball.y_px - 1.2,
        side_px: 38,
        radius_min_px: 10,
        radius_max_px: 14,
    };
    let mut group = c.benchmark_group("window_38x38_r10-14");
    // The default refinement fits the sphere's silhouette through the cell's camera; the
    // circle's, without a camera, beside it.
    let circle = DetectorConfig {
        camera: None,
        ..DetectorConfig::default()
    };
    for (name, evaluation) in paths() {
        for (subpixel, label, base) in [
            (true, "subpixel", DetectorConfig::default()),
            (true, "subpixel_circle", circle.clone()),
            (false, "integer", DetectorConfig::default()),
        ] {
            let mut sut = detector_with(1, subpixel, evaluation, base);
            let found = sut
                .detect_in_window(&image, &window)
                .expect("valid")
                .to_vec();
            assert!(!found.is_empty(), "{label}/{name} must find the ball");
            group.bench_function(format!("{label}/{name}"), |b| {
                b.iter(|| {
                    black_box(
                        sut.detect_in_window(black_box(&image), &window)
                            .map(<[_]>::len),
                    )
                })
            });
        }
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = full_frame, full_frame_wide, tracking_window
}
criterion_main!(benches);
