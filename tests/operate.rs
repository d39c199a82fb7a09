//! The operator command on the running cell: the whole simulated cell runs under its
//! supervisor; `monocatch ctl record start` records a throw's frames and detections,
//! `monocatch ctl replay grabber` replaces the camera with that recording, and the live detector
//! finds in the replayed frames the circles the recorded detector found. When the replay
//! ends the supervisor starts the camera again. Requests a recording cannot serve are refused
//! by name, and the running cell is untouched. Then `restart` and `swap` replace the detector
//! and the estimator.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::time::{Duration, Instant};

use monocatch_e2e::{
    Scratch, Supervisor, TIMEOUT, cell_launch_file, free_udp_port, still_arm_controller_config,
    unique_domain,
};
use recorder::payload::{decode_frame, decode_message};
use recorder::{Recording, ServiceId};
use shared_types::bus::{Bus, Subscriber};
use shared_types::messages::Detection;
use shared_types::services::DETECTIONS;

/// A frame as detections name it: its sequence number and exposure end. A restarted camera
/// counts its frames from 0 again, so the number alone does not tell a replayed frame from a
/// live one.
type FrameKey = (u64, u64);

fn key(detection: &Detection) -> FrameKey {
    (detection.frame_sequence, detection.exposure_end_nanos)
}

/// The detections that arrived, by frame.
#[derive(Default)]
struct Detections(BTreeMap<FrameKey, Detection>);

impl Detections {
    fn take(&mut self, subscriber: &Subscriber<Detection>) {
        while let Some(detection) = subscriber.receive().expect("receive a detection") {
            self.0.insert(key(&detection), detection);
        }
    }

    fn with_ball(&self) -> usize {
        self.0.values().filter(|d| d.best().is_some()).count()
    }
}

/// Takes detections until `done` holds, failing after the time-out.
fn collect_until(
    subscriber: &Subscriber<Detection>,
    into: &mut Detections,
    what: &str,
    mut done: impl FnMut(&Detections) -> bool,
) {
    let deadline = Instant::now() + TIMEOUT;
    loop {
        into.take(subscriber);
        if done(into) {
            return;
        }
        assert!(Instant::now() < deadline, "timed out waiting until {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The recorded detections of the recorded frames, by frame: what a replay of the frames paced
/// by their detections publishes. (The recording may begin with detections of frames from
/// before the recorder subscribed.)
fn recorded_detections(recording: &Recording) -> BTreeMap<FrameKey, Detection> {
    let mut frames = BTreeSet::new();
    let mut detections = BTreeMap::new();
    for position in 0..recording.len() {
        let record = recording.record(position).expect("an intact record");
        match record.service {
            ServiceId::Frames => {
                let (header, _) = decode_frame(record.payload).expect("a frame");
                frames.insert((header.sequence, header.exposure_end_nanos));
            }
            ServiceId::Detections => {
                let detection: Detection = decode_message(record.payload).expect("a detection");
                detections.insert(key(&detection), detection);
            }
            _ => {}
        }
    }
    detections.retain(|frame, _| frames.contains(frame));
    detections
}

fn path(dir: &Path) -> &str {
    dir.to_str().expect("a UTF-8 path")
}

#[test]
fn the_operator_command_records_a_throw_replays_it_in_place_of_the_camera_restarts_and_swaps() {
    let domain = unique_domain("operate");
    let scratch = Scratch::new(&domain);
    let address = format!("127.0.0.1:{}", free_udp_port());
    let controller_config = scratch.write("controller.toml", &still_arm_controller_config());
    let estimator_config = scratch.write("estimator.toml", "");
    let launch = scratch.write(
        "launch.toml",
        &cell_launch_file(&address, &controller_config, &estimator_config, 100),
    );
    let bus = Bus::open(&domain, "operate-test").expect("the test's bus node");
    let detections: Subscriber<Detection> = bus
        .subscriber(&DETECTIONS, DETECTIONS.qos.subscriber_max_buffer)
        .expect("a detection subscriber");
    let mut supervisor = Supervisor::start(&launch, &domain, scratch.0.join("ctl.sock"));
    let deadline = Instant::now() + TIMEOUT;
    let grabber_pid = loop {
        if let Ok(status) = supervisor.try_status()
            && status.values().all(|p| p.state == "running")
        {
            break status["grabber"].pid.expect("the grabber runs");
        }
        assert!(Instant::now() < deadline, "the cell did not come up");
        std::thread::sleep(Duration::from_millis(100));
    };

    // Record until the detector has found a ball in 20 frames, and a little more.
    let recording_dir = scratch.0.join("recording");
    let answer = supervisor
        .ctl(&[
            "record",
            "start",
            path(&recording_dir),
            "--services",
            "frames,detections",
        ])
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        answer.contains("recording frames,detections to"),
        "{answer}"
    );
    assert_eq!(supervisor.status()["recorder"].state, "running");
    let mut live = Detections::default();
    live.take(&detections);
    let before = live.with_ball();
    collect_until(&detections, &mut live, "20 frames show the ball", |d| {
        d.with_ball() >= before + 20
    });
    std::thread::sleep(Duration::from_millis(300));
    let answer = supervisor
        .ctl(&["record", "stop"])
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(answer.contains("is finished"), "{answer}");
    assert!(answer.contains("exit code 0"), "{answer}");
    assert_eq!(supervisor.status()["recorder"].state, "down");

    let recording = Recording::open(&recording_dir).expect("the recording opens");
    assert!(
        recording.tears().is_empty(),
        "a stopped recorder tears nothing"
    );
    let recorded = recorded_detections(&recording);
    let recorded_with_ball: Vec<FrameKey> = recorded
        .iter()
        .filter(|(_, d)| d.best().is_some())
        .map(|(k, _)| *k)
        .collect();
    assert!(
        recorded_with_ball.len() >= 10,
        "the recording holds {} detections of the ball",
        recorded_with_ball.len()
    );

    // What the recording cannot serve is refused, naming the problem; the cell runs on.
    let recording = path(&recording_dir);
    let missing = scratch.0.join("none");
    for (args, needle) in [
        (
            &["record", "start", recording, "--services", "frames"][..],
            "is not empty",
        ),
        (
            &["replay", "grabber", recording, "--services", "truth"],
            "holds no truth",
        ),
        (
            &[
                "replay",
                "grabber",
                recording,
                "--services",
                "frames",
                "--throw",
                "99",
            ],
            "--throw 99",
        ),
        (
            &["replay", "camera", recording, "--services", "frames"],
            "no process is named \"camera\"",
        ),
        (
            &["replay", "grabber", path(&missing), "--services", "frames"],
            "none",
        ),
        (
            &["record", "start", path(&launch), "--services", "frames"],
            "is not a directory",
        ),
        // Accepted by the supervisor; the recorder cannot create it and ends before it is
        // ready, which fails the request and is not retried.
        (
            &["record", "start", "/proc/monocatch", "--services", "frames"],
            "before it was ready",
        ),
    ] {
        let error = match supervisor.ctl(args) {
            Ok(output) => panic!("ctl {args:?} was accepted: {output}"),
            Err(error) => error,
        };
        assert!(error.contains(needle), "ctl {args:?}: {error}");
    }
    let status = supervisor.status();
    assert_eq!(status["recorder"].state, "down", "{status:?}");
    assert_eq!(status["grabber"].pid, Some(grabber_pid), "{status:?}");
    assert_eq!(status["grabber"].state, "running");
    let restarts_before = status["grabber"].restarts;

    // The replay takes the camera's place: the live detector searches exactly the frames the
    // recorded one did.
    let mut replayed = Detections::default();
    let answer = supervisor
        .ctl(&[
            "replay",
            "grabber",
            path(&recording_dir),
            "--services",
            "frames",
            "--as-searched",
        ])
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        answer.contains("grabber replaced by a replay of"),
        "{answer}"
    );
    collect_until(
        &detections,
        &mut replayed,
        "every recorded frame is searched again",
        |d| recorded.keys().all(|k| d.0.contains_key(k)),
    );
    // A frame searched in the region it was recorded with gives the same circles: the detector
    // is a function of the frame and its search. Its tracking window carries over from the live
    // frames before the replay, so the first replayed frames may be searched otherwise.
    let mut same_search = 0;
    for (frame, then) in &recorded {
        let now = &replayed.0[frame];
        if (now.search_kind, now.search_region) != (then.search_kind, then.search_region) {
            continue;
        }
        assert_eq!(now.circles(), then.circles(), "frame {frame:?}");
        same_search += 1;
    }
    assert!(
        same_search + 3 >= recorded.len(),
        "{same_search} of {} frames were searched as recorded",
        recorded.len()
    );
    let found_again = recorded_with_ball
        .iter()
        .filter(|frame| replayed.0[*frame].best().is_some())
        .count();
    assert!(
        found_again + 3 >= recorded_with_ball.len(),
        "the ball was found again in {found_again} of {} frames",
        recorded_with_ball.len()
    );
    eprintln!(
        "{same_search} of {} frames searched as recorded; the ball found again in {found_again} of {}",
        recorded.len(),
        recorded_with_ball.len()
    );

    // Once the replay has ended the camera runs again, and live frames are detected.
    let deadline = Instant::now() + TIMEOUT;
    let restarted = loop {
        let status = supervisor.status();
        if let Some(pid) = status["grabber"].running_pid()
            && pid != grabber_pid
        {
            break status["grabber"].clone();
        }
        assert!(
            Instant::now() < deadline,
            "the camera did not start again: {status:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    // Started once more, for the replay's end.
    assert_eq!(restarted.restarts, restarts_before + 1, "{restarted:?}");
    let mut after = Detections::default();
    collect_until(
        &detections,
        &mut after,
        "live frames are detected again",
        |d| {
            d.0.keys()
                .any(|k| !recorded.contains_key(k) && !live.0.contains_key(k))
        },
    );
    let replay_ended = format!("the replay of {} ended (exit code 0)", path(&recording_dir));
    assert!(supervisor.saw(&replay_ended), "the replay ended cleanly");

    // Restart and swap from the same command.
    let detector_pid = supervisor.status()["detector"].pid;
    let answer = supervisor
        .ctl(&["restart", "detector"])
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(answer.contains("detector restarted"), "{answer}");
    let detector = supervisor.status()["detector"].clone();
    assert!(detector.running_pid().is_some() && detector.pid != detector_pid);
    let estimator_pid = supervisor.status()["estimator"].pid;
    let answer = supervisor
        .ctl(&["swap", "estimator", "--impl", "linear"])
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(answer.contains("with --impl linear"), "{answer}");
    let estimator = supervisor.status()["estimator"].clone();
    assert!(estimator.running_pid().is_some() && estimator.pid != estimator_pid);
    let mut later = Detections::default();
    collect_until(
        &detections,
        &mut later,
        "the restarted detector detects",
        |d| !d.0.is_empty(),
    );

    let (succeeded, log) = supervisor.stop();
    assert!(succeeded, "the supervisor failed:\n{}", log.join("\n"));
}
