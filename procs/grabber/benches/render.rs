//! One full 512×368 frame of the simulated camera: a ball 5.5 m out, moving at throwing speed,
//! seen by a still camera (background reused from the previous frame) and by a moving one
//! (background ray cast and blurred anew every frame); and a ball 0.8 m out (about 82 px in
//! radius, wholly in view), as in the last moments before a catch, whose render the pixel
//! budget bounds.
//!
//! Times are the CPU time of the benchmarking thread (CLOCK_THREAD_CPUTIME_ID), so that other
//! load on a shared machine does not count: the figure is the cost on one core.

use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use grabber::render::{BallTruth, FrameRequest, Renderer, Scene, SceneSample};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use shared_types::camera::CameraIntrinsics;

/// Truth every 0.25 ms over one exposure, the ball `ball_distance_m` ahead at the start; the
/// camera turns at `camera_radps` about its y axis.
fn samples(camera_radps: f64, ball_distance_m: f64) -> Vec<SceneSample> {
    // Camera at 1.2 m looking along world +x (optical axis x, image x = −y, image y = −z).
    let looking_along_x = UnitQuaternion::from_matrix(&nalgebra::Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0,
    ));
    (0..=12)
        .map(|k| {
            let t = k as f64 * 0.25e-3;
            let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), camera_radps * t);
            SceneSample {
                stamp_nanos: (t * 1e9).round() as u64,
                ball: Some(BallTruth {
                    // Off the optical axis by 0.1 m at 5.5 m, the same angle nearer: in view.
                    centre_in_world: Vector3::new(
                        ball_distance_m - 6.0 * t,
                        0.1 * ball_distance_m / 5.5 + 0.2 * t,
                        1.2 + 0.1 * ball_distance_m / 5.5 + 2.0 * t,
                    ),
                    velocity_in_world: Vector3::new(-6.0, 0.2, 2.0),
                    radius_m: 0.0425,
                }),
                world_from_camera: Isometry3::from_parts(
                    Translation3::new(0.0, 0.0, 1.2),
                    turn * looking_along_x,
                ),
                illumination: 0.9,
                shadow_depth: 0.3,
                sensor_noise_sd_dn: 2.0,
            }
        })
        .collect()
}

/// CPU time of the calling thread.
fn thread_cpu_time() -> Duration {
    let mut now = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `now` is a valid, writable timespec; the clock id is a constant Linux knows.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut now) };
    Duration::new(now.tv_sec as u64, now.tv_nsec as u32)
}

fn bench(c: &mut Criterion) {
    let camera = CameraIntrinsics::default();
    let mut renderer = Renderer::new(camera, Scene::default()).expect("scene");
    let mut pixels = vec![0u8; camera.frame_bytes()];
    let width = camera.width_px as usize;
    let mut sequence = 0;
    let frame = |sequence: u64| FrameRequest {
        sequence,
        exposure_start_nanos: 500_000,
        exposure_end_nanos: 2_500_000,
    };
    // A still camera: the background is rendered once and reused.
    for (name, ball_distance_m) in [
        ("render_512x368_still_camera", 5.5),
        ("render_512x368_near_ball", 0.8),
    ] {
        let still = samples(0.0, ball_distance_m);
        c.bench_function(name, |b| {
            b.iter_custom(|iterations| {
                let begin = thread_cpu_time();
                for _ in 0..iterations {
                    sequence += 1;
                    renderer
                        .render(&frame(sequence), &still, width, &mut pixels)
                        .expect("render");
                }
                thread_cpu_time() - begin
            })
        });
    }
    // 1.5 rad/s: about 4.6 px of background blur over the 2 ms exposure.
    let moving = samples(1.5, 5.5);
    c.bench_function("render_512x368_moving_camera", |b| {
        let mut shifted = moving.clone();
        b.iter_custom(|iterations| {
            let begin = thread_cpu_time();
            for _ in 0..iterations {
                sequence += 1;
                // A moving camera never repeats its poses: force a fresh background each frame.
                for (s, m) in shifted.iter_mut().zip(&moving) {
                    s.world_from_camera.translation.vector.y =
                        m.world_from_camera.translation.vector.y + sequence as f64 * 1e-9;
                }
                renderer
                    .render(&frame(sequence), &shifted, width, &mut pixels)
                    .expect("render");
            }
            thread_cpu_time() - begin
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
