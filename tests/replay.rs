//! Record and replay, end to end, and the determinism contract: a throw of the whole simulated
//! cell is recorded (frames, detections, robot states, measurements and estimates); its frames
//! and robot states are then replayed into a fresh detector and estimator in a domain of their
//! own, the frames paced as the recorded detector searched them, both estimators holding each
//! detection for the robot states of its time. Every replayed detection, measurement and
//! estimate is the recorded one, exactly, but for its timing stamps.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Duration;

use monocatch_e2e::{Process, Scratch, json_summary, start_arm_and_world, unique_domain};
use recorder::payload::{decode_frame, decode_message};
use recorder::{Recording, ServiceId};
use shared_types::bus::Message;
use shared_types::messages::{BallEstimate, BallMeasurement, Detection, Trace};

/// What the live cell records.
const RECORDED: &str = "frames,detections,robot_state,measurements,estimates";

/// What a message decided, without its timing stamps (how long it took, when it was sent).
trait Decision {
    fn decision(self) -> Self;
}

impl Decision for Detection {
    fn decision(mut self) -> Self {
        self.processing_nanos = 0;
        self.trace = Trace::default();
        self
    }
}

impl Decision for BallMeasurement {
    fn decision(mut self) -> Self {
        self.trace = Trace::default();
        self
    }
}

impl Decision for BallEstimate {
    fn decision(mut self) -> Self {
        self.trace = Trace::default();
        self
    }
}

/// The messages of one service in a recording, by `key`, each without its timing stamps.
fn messages<T: Message + Decision>(
    recording: &Recording,
    service: ServiceId,
    key: impl Fn(&T) -> u64,
) -> BTreeMap<u64, T> {
    (0..recording.len())
        .map(|i| recording.record(i).expect("an intact record"))
        .filter(|r| r.service == service)
        .map(|r| {
            let message: T = decode_message(r.payload).expect("a decodable message");
            (key(&message), message.decision())
        })
        .collect()
}

/// Stops a recorder and checks that it lost no estimate or robot state: a replay of what it
/// missed would differ. (Gaps in the frames' sequence numbers are the camera's own drops, which
/// the grabber reports; the frames the detector searched are checked to be recorded.)
fn stop_recorder(recorder: Process, what: &str) {
    recorder.terminate();
    let (status, lines) = recorder.wait();
    assert!(status.success(), "the {what} recorder exited with {status}");
    let summary = json_summary(&lines);
    for service in ["robot_state", "estimates"] {
        let lost = &summary["lost_per_service"][service];
        assert!(
            lost.is_null() || lost.as_u64() == Some(0),
            "the {what} recorder lost {service}: {summary}"
        );
    }
}

fn stop(process: Process) {
    process.terminate();
    let (status, _) = process.wait();
    assert!(status.success(), "a process exited with {status}");
}

fn open(dir: &Path) -> Recording {
    let recording = Recording::open(dir).expect("the recording opens");
    assert!(recording.tears().is_empty(), "a clean stop tears nothing");
    recording
}

/// An estimator configuration that holds each detection until the robot states of its time
/// are in, however late they come on a loaded machine: what a recording for exact replay takes
/// (by default the estimator takes each detection at once).
fn waiting_estimator(files: &Path) -> PathBuf {
    let path = files.join("estimator.toml");
    std::fs::write(&path, "[stream]\nmax_state_wait_ms = 100.0\n")
        .expect("the estimator's configuration");
    path
}

/// Estimates with a catch point in a recording.
fn estimates_with_catch_point(recording: &Recording) -> usize {
    messages(recording, ServiceId::Estimates, |e: &BallEstimate| {
        e.sequence
    })
    .values()
    .filter(|e| e.has_catch_point())
    .count()
}

/// Records two throws of the whole simulated cell in domain `live` to `live_dir`.
fn record_live(live: &str, files: &Path, live_dir: &Path) {
    let path = |dir: &Path| dir.to_str().expect("a UTF-8 path").to_owned();
    // The live cell, each stage subscribed before the one feeding it starts, and the recorder
    // before them all.
    let mut recorder = Process::start(
        "monocatch-record",
        live,
        &["--out", &path(live_dir), "--services", RECORDED],
    );
    recorder.wait_for_line("recording");
    let estimator_config = waiting_estimator(files);
    let mut estimator = Process::start(
        "monocatch-estimator",
        live,
        &["--config", &path(&estimator_config)],
    );
    estimator.wait_for_line("subscribed to the detections");
    let mut detector = Process::start("monocatch-detector", live, &[]);
    detector.wait_for_line("subscribed to the frames");
    let camera = Process::start("monocatch-grabber", live, &["--source", "sim"]);
    // Two throws, so that a loaded machine losing the ball of one still leaves estimates to
    // compare.
    let (controller, world) = start_arm_and_world(live, files, 2, 2.5, 100);
    let (status, _) = world.wait();
    assert!(status.success(), "the world exited with {status}");
    // The frames stop first, so that every frame's results are recorded.
    stop(camera);
    std::thread::sleep(Duration::from_secs(1));
    for process in [controller, detector, estimator] {
        stop(process);
    }
    stop_recorder(recorder, "live");
}

#[test]
fn a_recorded_throw_replayed_through_detector_and_estimator_gives_the_recorded_results_exactly() {
    let again = unique_domain("replay-again");
    let files = Scratch::new(&unique_domain("replay"));
    let again_dir = files.0.join("again");
    let path = |dir: &Path| dir.to_str().expect("a UTF-8 path").to_owned();
    // A loaded machine now and then loses both balls before their first estimates: the
    // recording is made again then, since with no estimate it would test less. Whatever is
    // recorded is compared exactly.
    let mut attempt = 0;
    let live_dir = loop {
        attempt += 1;
        let live = unique_domain(&format!("replay-live-{attempt}"));
        let live_dir = files.0.join(&live);
        record_live(&live, &files.0, &live_dir);
        let found = estimates_with_catch_point(&open(&live_dir));
        if found > 5 || attempt == 3 {
            break live_dir;
        }
        eprintln!("recording {attempt} holds {found} estimates with a catch point; again");
    };

    // The replay: a fresh detector and estimator, and a recorder of their results.
    let mut detector = Process::start("monocatch-detector", &again, &[]);
    detector.wait_for_line("subscribed to the frames");
    let estimator_config = waiting_estimator(&files.0);
    let mut estimator = Process::start(
        "monocatch-estimator",
        &again,
        &["--config", &path(&estimator_config)],
    );
    estimator.wait_for_line("subscribed to the detections");
    let mut recorder = Process::start(
        "monocatch-record",
        &again,
        &[
            "--out",
            &path(&again_dir),
            "--services",
            "detections,measurements,estimates",
        ],
    );
    recorder.wait_for_line("recording");
    let replay = Process::start(
        "monocatch-replay",
        &again,
        &[
            &path(&live_dir),
            "--services",
            "frames,robot_state",
            "--as-searched",
        ],
    );
    let (status, lines) = replay.wait();
    assert!(status.success(), "the replay exited with {status}");
    let replay_summary = json_summary(&lines);
    // The replay lingers after its last record, and the last frame's detection was awaited:
    // by now every result is out.
    stop(detector);
    stop(estimator);
    stop_recorder(recorder, "replay");

    let recorded = open(&live_dir);
    let replayed = open(&again_dir);
    let by_frame = |d: &Detection| d.frame_sequence;
    let live_detections = messages(&recorded, ServiceId::Detections, by_frame);
    let again_detections = messages(&replayed, ServiceId::Detections, by_frame);
    let frames: BTreeSet<u64> = (0..recorded.len())
        .map(|i| recorded.record(i).expect("an intact record"))
        .filter(|r| r.service == ServiceId::Frames)
        .map(|r| decode_frame(r.payload).expect("a frame").0.sequence)
        .collect();
    let unrecorded: Vec<_> = live_detections
        .keys()
        .filter(|frame| !frames.contains(frame))
        .collect();
    assert!(
        unrecorded.is_empty(),
        "searched frames missing from the recording: {unrecorded:?}"
    );
    let with_ball = live_detections
        .values()
        .filter(|d| d.circle_count > 0)
        .count();
    assert!(
        with_ball > 10,
        "the ball was detected in {with_ball} frames"
    );
    assert_eq!(
        again_detections.keys().collect::<Vec<_>>(),
        live_detections.keys().collect::<Vec<_>>(),
        "the replayed detector searched other frames ({replay_summary})"
    );
    for (frame, live) in &live_detections {
        assert_eq!(&again_detections[frame], live, "frame {frame}'s detection");
    }

    let by_frame = |m: &BallMeasurement| m.frame_sequence;
    let live_measurements = messages(&recorded, ServiceId::Measurements, by_frame);
    let again_measurements = messages(&replayed, ServiceId::Measurements, by_frame);
    assert_eq!(again_measurements, live_measurements);

    let by_sequence = |e: &BallEstimate| e.sequence;
    let live_estimates = messages(&recorded, ServiceId::Estimates, by_sequence);
    let again_estimates = messages(&replayed, ServiceId::Estimates, by_sequence);
    assert!(
        live_estimates
            .values()
            .filter(|e| e.has_catch_point())
            .count()
            > 5,
        "{} estimates in the last of {attempt} recordings, too few to compare",
        live_estimates.len()
    );
    assert_eq!(again_estimates, live_estimates);
    eprintln!(
        "{} detections ({with_ball} of the ball), {} measurements and {} estimates replayed \
         identically; replay {replay_summary}",
        live_detections.len(),
        live_measurements.len(),
        live_estimates.len()
    );
}
