//! The `monocatch-grabber --source sim` process, driven by ground truth the test publishes on a
//! bus domain of its own: frames arrive, read out after the latency, with the ball where the
//! truth puts it.

use std::process::{Child, Command, Stdio};

use grabber::render::{FrameRequest, Renderer, Scene, SceneSample};
use nalgebra::{Matrix3, Point3, UnitQuaternion};
use shared_types::bus::Bus;
use shared_types::camera::CameraIntrinsics;
use shared_types::clock::{monotonic_nanos, sleep_until_nanos};
use shared_types::messages::{BallPhase, CellTruth, PixelFormat, Stage};
use shared_types::services::TRUTH;

/// Kills the grabber if the test fails before it exits.
struct Grabber(Child);

impl Drop for Grabber {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A still camera 1.2 m above the floor looking down the hall (+x), a ball hanging 5 m ahead.
fn truth(step: u64, stamp_nanos: u64) -> CellTruth {
    let rotation = UnitQuaternion::from_matrix(&Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0,
    ));
    let q = rotation.coords;
    CellTruth {
        step,
        stamp_nanos,
        ball_position_in_world_m: [5.0, -0.3, 1.35],
        ball_radius_m: 0.0425,
        camera_position_in_world_m: [0.0, 0.0, 1.2],
        world_from_camera_rotation_xyzw: [q.x, q.y, q.z, q.w],
        illumination: 0.9,
        shadow_depth: 0.0,
        sensor_noise_sd_dn: 0.0,
        ball_phase: BallPhase::Flying as u32,
        ..CellTruth::default()
    }
}

#[test]
fn sim_source_streams_frames_rendered_from_the_published_truth() {
    let domain = format!("mct-grabber-sim-{}", std::process::id());
    let bus = Bus::open(&domain, "sim-test-world").expect("bus");
    let truth_publisher = bus.publisher(&TRUTH).expect("truth publisher");
    let frames = bus.frame_subscriber(8).expect("frame subscriber");
    let readout_ms = 4.0;
    let grabber = Grabber(
        Command::new(env!("CARGO_BIN_EXE_monocatch-grabber"))
            .args(["--domain", &domain, "--source", "sim", "--frames", "3"])
            .args(["--readout-latency-ms", &readout_ms.to_string()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start monocatch-grabber"),
    );

    // The world's role: truth every 0.25 ms on the real clock, until three frames came.
    let step_nanos = 250_000;
    let give_up = monotonic_nanos() + 60_000_000_000;
    let mut next = monotonic_nanos();
    let mut received = Vec::new();
    let mut step = 0;
    while received.len() < 3 && monotonic_nanos() < give_up {
        truth_publisher
            .publish(&truth(step, next))
            .expect("publish truth");
        step += 1;
        while let Some(frame) = frames.receive().expect("receive") {
            received.push((*frame.user_header(), frame.payload().to_vec()));
        }
        next += step_nanos;
        sleep_until_nanos(next);
    }
    drop(grabber);
    assert_eq!(received.len(), 3, "frames received");

    let camera = CameraIntrinsics::default();
    let mut renderer = Renderer::new(camera, Scene::default()).unwrap();
    let ball_in_camera = {
        let t = truth(0, 0);
        let sample = SceneSample::from_truth(&t).unwrap();
        sample
            .world_from_camera
            .inverse_transform_point(&Point3::from(t.ball_position_in_world_m))
    };
    let expected_centre = camera.project(&ball_in_camera).unwrap();
    for (header, pixels) in &received {
        assert_eq!(header.validate(pixels.len()), Ok(PixelFormat::Mono8));
        assert_eq!(
            header.exposure_end_nanos - header.exposure_start_nanos,
            2_000_000
        );
        let emitted = header.trace.stage(Stage::Grabber).emitted_nanos;
        assert!(
            emitted >= header.exposure_end_nanos + (readout_ms * 1e6) as u64,
            "published before the read-out latency had passed"
        );
        // The scene is still, so the frame is the library's render of that truth, byte for byte.
        let still: Vec<SceneSample> = [header.exposure_start_nanos, header.exposure_end_nanos]
            .iter()
            .map(|&t| SceneSample::from_truth(&truth(0, t)).unwrap())
            .collect();
        let request = FrameRequest {
            sequence: header.sequence,
            exposure_start_nanos: header.exposure_start_nanos,
            exposure_end_nanos: header.exposure_end_nanos,
        };
        let mut expected = vec![0u8; camera.frame_bytes()];
        renderer
            .render(&request, &still, camera.width_px as usize, &mut expected)
            .unwrap();
        assert!(pixels == &expected, "frame {} differs", header.sequence);
        // And the ball is where the truth projects: the centroid of the pixels that differ from
        // the same view without the ball (a silhouette, unlike intensity, that its shading
        // does not pull towards the light).
        let empty: Vec<SceneSample> = still
            .iter()
            .map(|s| SceneSample { ball: None, ..*s })
            .collect();
        let mut background = vec![0u8; camera.frame_bytes()];
        renderer
            .render(&request, &empty, camera.width_px as usize, &mut background)
            .unwrap();
        let width = camera.width_px as usize;
        let (mut sum, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for (i, (&a, &b)) in pixels.iter().zip(&background).enumerate() {
            let weight = if a != b { 1.0 } else { 0.0 };
            sum += weight;
            sx += weight * (i % width) as f64;
            sy += weight * (i / width) as f64;
        }
        let (cx, cy) = (sx / sum, sy / sum);
        assert!(
            (cx - expected_centre.x).abs() < 0.5 && (cy - expected_centre.y).abs() < 0.5,
            "ball at ({cx:.2}, {cy:.2}), truth projects to ({:.2}, {:.2})",
            expected_centre.x,
            expected_centre.y
        );
    }
}
