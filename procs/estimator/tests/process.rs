//! The `monocatch-estimator` process on a bus domain of its own: it turns the robot states and
//! detections of a synthetic throw into estimates that converge on the true catch point, and a
//! second estimator started in the middle of the throw takes it over from the measurement
//! history, publishing an estimate rebuilt from more measurements than it has seen itself. A
//! stream of detections it cannot use is counted, and logged about once a second.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{Kind, camera_centre, look_at, throw};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use shared_types::bus::Bus;
use shared_types::camera::CameraIntrinsics;
use shared_types::clock::monotonic_nanos;
use shared_types::messages::{BallEstimate, Circle, Detection, EstimatorKind, RobotState, Stage};
use shared_types::services::{DETECTIONS, ESTIMATES, HEARTBEATS, ROBOT_STATE};

/// Generous: the test must pass on a loaded machine; it asserts outcomes, not timing.
const TIMEOUT: Duration = Duration::from_secs(60);
const FRAME_NANOS: u64 = 7_142_857;
const STATE_NANOS: u64 = 2_000_000;

/// An estimator process, killed when dropped.
struct Estimator(Child);

impl Estimator {
    /// Starts the estimator in `domain` with `args` and waits until it has subscribed.
    fn start(domain: &str, args: &[&str]) -> Self {
        Self::start_logging_to(domain, args, Stdio::inherit())
    }

    /// Like [`start`](Self::start), its log (plain lines) going to `stderr`.
    fn start_logging_to(domain: &str, args: &[&str], stderr: Stdio) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_monocatch-estimator"))
            .args(args)
            .env("MONOCATCH_DOMAIN", domain)
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn()
            .expect("start the estimator");
        let stdout = child.stdout.take().expect("stdout is piped");
        let mut line = String::new();
        BufReader::new(stdout)
            .read_line(&mut line)
            .expect("read the estimator's first line");
        assert!(
            line.contains("subscribed"),
            "unexpected first line {line:?}"
        );
        Self(child)
    }
}

impl Drop for Estimator {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn estimates_converge_on_the_catch_point_and_a_replacement_takes_over_mid_throw() {
    let domain = format!("mct-estimator-process-{}", std::process::id());
    // The paper's estimator, with the covariance it computes beyond the paper switched on.
    let config = std::env::temp_dir().join(format!("{domain}.toml"));
    std::fs::write(&config, "[paper]\ncovariance = true\n").expect("write the configuration");
    let config = config.to_str().expect("a UTF-8 path").to_owned();
    let first = Estimator::start(&domain, &["--impl", "paper", "--config", &config]);
    let bus = Bus::open(&domain, "estimator-test").expect("open the bus");
    let states = bus.publisher(&ROBOT_STATE).expect("robot state publisher");
    let detections = bus.publisher(&DETECTIONS).expect("detection publisher");
    let estimates = bus.subscriber(&ESTIMATES, 64).expect("estimate subscriber");
    let heartbeats = bus
        .subscriber(&HEARTBEATS, 256)
        .expect("heartbeat subscriber");

    let throw = throw(Kind::Flying, 77);
    let camera = CameraIntrinsics::default();
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let noise = Normal::new(0.0, 0.2).unwrap();
    // Stamps start ahead of the clock, so the replacement, which judges from the clock whether
    // the throw in its history is still going on, takes it over however slowly a loaded machine
    // streams the frames.
    let origin_nanos = monotonic_nanos() + 3_000_000_000;
    let pose_at = |t: f64| look_at(camera_centre(t), throw.position((t - 0.02).max(0.0)));
    // The frames end 0.25 s before the catch: the estimates, made as of their frames' times,
    // never become final (V-E's selection chose this throw's catch about 0.1 s before it).
    let frames = ((throw.catch_secs - 0.25) * 140.0) as u64;
    let swap_at = 80;
    let mut next_state_nanos = origin_nanos - 100_000_000;
    let mut cycle = 0;
    let mut received: Vec<BallEstimate> = Vec::new();
    let mut replacement = None;

    for k in 0..frames {
        let stamp_nanos = origin_nanos + k * FRAME_NANOS;
        // Robot states up to a cycle past the exposure, as the controller streams them.
        while next_state_nanos <= stamp_nanos + STATE_NANOS {
            let t = (next_state_nanos as f64 - origin_nanos as f64) * 1e-9;
            let pose = pose_at(t.max(0.0));
            let q = pose.rotation.coords;
            states
                .publish(&RobotState {
                    cycle,
                    stamp_nanos: next_state_nanos,
                    camera_position_in_world_m: pose.translation.vector.into(),
                    world_from_camera_rotation_xyzw: [q.x, q.y, q.z, q.w],
                    ..RobotState::default()
                })
                .expect("publish a robot state");
            cycle += 1;
            next_state_nanos += STATE_NANOS;
        }
        let t = k as f64 * FRAME_NANOS as f64 * 1e-9;
        let ball_in_camera = pose_at(t).inverse_transform_point(&throw.position(t));
        let pixel = camera
            .project(&ball_in_camera)
            .expect("the ball is in view");
        let mut detection = Detection {
            frame_sequence: k,
            exposure_start_nanos: stamp_nanos - 1_000_000,
            exposure_end_nanos: stamp_nanos + 1_000_000,
            circle_count: 1,
            ..Detection::default()
        };
        detection.circles[0] = Circle {
            centre_x_px: pixel.x + noise.sample(&mut rng),
            centre_y_px: pixel.y + noise.sample(&mut rng),
            radius_px: camera.apparent_radius_px(0.0425, ball_in_camera.z),
            affinity: 0.9,
        };
        detection.trace.exposure_end_nanos = detection.exposure_end_nanos;
        detections.publish(&detection).expect("publish a detection");
        if k == swap_at {
            replacement = Some(Estimator::start(&domain, &["--impl", "ekf"]));
        }
        // Pace the stream so a debug build keeps up; nothing is lost if it does not.
        std::thread::sleep(Duration::from_millis(4));
        while let Some(estimate) = estimates.receive().expect("receive") {
            received.push(estimate);
        }
    }
    // One estimate per frame from the 45th on; the replacement's from its take-over on, the
    // last one covering every frame.
    let expected_paper = frames as usize - 44;
    let covered = |e: &BallEstimate| (e.measurements_used + e.measurements_rejected) as u64;
    let deadline = Instant::now() + TIMEOUT;
    loop {
        while let Some(estimate) = estimates.receive().expect("receive") {
            received.push(estimate);
        }
        let count = |kind: EstimatorKind| {
            received
                .iter()
                .filter(|e| e.estimator == kind as u32)
                .count()
        };
        let replacement_done = received
            .iter()
            .any(|e| e.estimator == EstimatorKind::Ekf as u32 && covered(e) == frames);
        let all_in = count(EstimatorKind::Paper) >= expected_paper && replacement_done;
        if all_in || Instant::now() > deadline {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut beats = Vec::new();
    while let Some(beat) = heartbeats.receive().expect("receive") {
        beats.push(beat);
    }
    drop(first);
    drop(replacement);
    let estimator_beats: Vec<_> = beats
        .iter()
        .filter(|b| b.name() == Some("estimator"))
        .collect();
    assert!(
        estimator_beats.len() >= 2,
        "{} heartbeats from the estimators",
        estimator_beats.len()
    );
    assert!(
        estimator_beats.iter().any(|b| b.published > 0),
        "the heartbeats count the estimates published"
    );

    // Against the true ball at each estimate's own catch time: the process selects it (V-E).
    let catch_error_m = |e: &BallEstimate| {
        assert!(
            e.has_catch_point(),
            "estimate {} has no catch point",
            e.sequence
        );
        let truth = throw.position((e.catch_time_nanos - origin_nanos) as f64 * 1e-9);
        let p = e.catch_point_in_world_m;
        (nalgebra::Point3::new(p[0], p[1], p[2]) - truth).norm()
    };
    let paper: Vec<&BallEstimate> = received
        .iter()
        .filter(|e| e.estimator == EstimatorKind::Paper as u32)
        .collect();
    assert!(
        paper.len() >= expected_paper,
        "{} paper estimates, expected {expected_paper}",
        paper.len()
    );
    for e in &paper {
        assert_eq!(e.t0_nanos, origin_nanos, "t0 is the first detection's time");
        assert!(e.trace.stage(Stage::Estimator).emitted_nanos > 0);
    }
    let (first_error, last_error) = (
        catch_error_m(paper[0]),
        catch_error_m(paper[paper.len() - 1]),
    );
    eprintln!(
        "paper: {} estimates, catch point error first {:.1} mm, last {:.1} mm",
        paper.len(),
        first_error * 1e3,
        last_error * 1e3
    );
    assert!(last_error <= 0.02, "last catch point off by {last_error} m");
    assert!(
        paper.last().is_some_and(|e| e.has_covariance()),
        "the paper's estimate carries its covariance"
    );

    let ekf: Vec<&BallEstimate> = received
        .iter()
        .filter(|e| e.estimator == EstimatorKind::Ekf as u32)
        .collect();
    let taken_over = ekf.first().expect("the replacement published an estimate");
    let expected_ekf = (frames - covered(taken_over) + 1) as usize;
    assert!(
        ekf.len() >= expected_ekf,
        "{} estimates from the replacement, expected {expected_ekf}",
        ekf.len()
    );
    eprintln!(
        "ekf: {} estimates, the first from {} measurements, last catch point error {:.1} mm",
        ekf.len(),
        covered(taken_over),
        catch_error_m(ekf[ekf.len() - 1]) * 1e3
    );
    assert_eq!(
        taken_over.t0_nanos, origin_nanos,
        "the same throw, the same t0"
    );
    assert!(
        covered(taken_over) >= swap_at,
        "the first estimate of the replacement was rebuilt from the history"
    );
    assert!(catch_error_m(ekf[ekf.len() - 1]) <= 0.02);
}

#[test]
fn a_stream_of_unusable_detections_is_logged_about_once_a_second_and_counted() {
    let domain = format!("mct-estimator-refusals-{}", std::process::id());
    let mut estimator = Estimator::start_logging_to(&domain, &["--impl", "paper"], Stdio::piped());
    let bus = Bus::open(&domain, "estimator-test").expect("open the bus");
    let detections = bus.publisher(&DETECTIONS).expect("detection publisher");
    // Detections of a ball, but no robot state ever: the estimator has no camera pose for any.
    let sent = 250;
    let started = Instant::now();
    let origin_nanos = monotonic_nanos();
    for k in 0..sent {
        let stamp_nanos = origin_nanos + k * FRAME_NANOS;
        let mut detection = Detection {
            frame_sequence: k,
            exposure_start_nanos: stamp_nanos,
            exposure_end_nanos: stamp_nanos + 1_000_000,
            circle_count: 1,
            ..Detection::default()
        };
        detection.circles[0] = Circle {
            centre_x_px: 256.0,
            centre_y_px: 184.0,
            radius_px: 10.0,
            affinity: 0.9,
        };
        detections.publish(&detection).expect("publish a detection");
        std::thread::sleep(Duration::from_millis(4));
    }
    // Time for the last ones to be taken, then an orderly stop, which logs the count.
    std::thread::sleep(Duration::from_millis(500));
    let streamed_secs = started.elapsed().as_secs_f64();
    let pid = nix::unistd::Pid::from_raw(estimator.0.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).expect("SIGTERM");
    let stderr = estimator.0.stderr.take().expect("stderr is piped");
    let lines: Vec<String> = BufReader::new(stderr)
        .lines()
        .map(|line| line.expect("a log line"))
        .collect();
    let refusal_lines = lines
        .iter()
        .filter(|l| l.contains("detection not used"))
        .count();
    assert!(
        refusal_lines >= 1 && refusal_lines as f64 <= streamed_secs + 1.0,
        "{refusal_lines} refusal lines in {streamed_secs:.1} s:\n{}",
        lines.join("\n")
    );
    let stopped = lines
        .iter()
        .find(|l| l.contains("stopped"))
        .unwrap_or_else(|| panic!("no stop line:\n{}", lines.join("\n")));
    // Every detection taken was refused, and counted, logged or not.
    let refused: u64 = stopped
        .split_whitespace()
        .find_map(|word| word.strip_prefix("refused="))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no refused count in {stopped:?}"));
    assert!(
        refused > sent / 2 && refused <= sent,
        "{refused} of {sent} refused: {stopped}"
    );
}
