//! The whole simulated cell as separate processes: the world (ball, arm behind its C4G emulator,
//! gripper), the simulated camera, the detector, the estimator and the controller, each a real
//! binary in a bus domain of its own. Throws are made, seen by the pipeline and judged by the
//! cell's gripper; and only the camera reads the cell's ground truth.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use monocatch_e2e::{Process, TIMEOUT, start_arm_and_world, unique_domain};
use shared_types::bus::Bus;
use shared_types::messages::{CellEvent, ThrowOutcome};
use shared_types::services::{CELL_EVENTS, DETECTIONS, ESTIMATES, TRUTH};

const THROWS: u64 = 2;

#[test]
fn throws_are_seen_and_judged_by_the_cell_and_only_the_camera_reads_ground_truth() {
    let domain = unique_domain("cell");
    let bus = Bus::open(&domain, "cell-test").expect("the test's bus node");
    let events = bus
        .subscriber::<CellEvent>(&CELL_EVENTS, 64)
        .expect("cell events");
    let detections = bus.subscriber(&DETECTIONS, 256).expect("detections");
    let estimates = bus.subscriber(&ESTIMATES, 64).expect("estimates");

    let files = std::env::temp_dir().join(&domain);
    std::fs::create_dir_all(&files).expect("a directory for the test's files");
    let estimator = Process::start("monocatch-estimator", &domain, &[]);
    let detector = Process::start("monocatch-detector", &domain, &[]);
    let camera = Process::start("monocatch-grabber", &domain, &["--source", "sim"]);
    let (controller, world) = start_arm_and_world(&domain, &files, THROWS as u32, 4.0, 10);

    let deadline = Instant::now() + TIMEOUT;
    let mut judged = Vec::new();
    let (mut with_ball, mut estimate_count) = (0u32, 0u32);
    let mut truth_readers = None;
    while judged.len() < THROWS as usize {
        assert!(
            Instant::now() < deadline,
            "only {} of {THROWS} throws judged within {TIMEOUT:?} ({with_ball} detections of a \
             ball, {estimate_count} estimates)",
            judged.len()
        );
        while let Some(detection) = detections.receive().expect("detections") {
            with_ball += u32::from(detection.circle_count > 0);
        }
        while estimates.receive().expect("estimates").is_some() {
            estimate_count += 1;
        }
        while let Some(event) = events.receive().expect("cell events") {
            let outcome = ThrowOutcome::try_from(event.outcome).expect("a known outcome");
            if outcome != ThrowOutcome::Released {
                judged.push((event.throw_index, outcome));
            }
        }
        if truth_readers.is_none() && with_ball > 0 {
            // Every process is up and the ball is in view: who reads the truth now?
            truth_readers = Some(
                bus.subscriber_processes(&TRUTH)
                    .expect("truth's subscribers"),
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }

    let readers: BTreeSet<u32> = truth_readers
        .expect("the ball was detected")
        .iter()
        .map(|r| r.pid)
        .collect();
    assert_eq!(
        readers,
        BTreeSet::from([camera.pid()]),
        "only the simulated camera subscribes to ground truth (controller {}, estimator {}, \
         detector {})",
        controller.pid(),
        estimator.pid(),
        detector.pid()
    );
    // How long the ball stays in view depends on the controller keeping it there, which this
    // test does not judge; that the pipeline saw it is the outcome asserted here.
    assert!(with_ball > 0, "the ball was never detected");
    println!("{with_ball} detections of the ball, {estimate_count} estimates, outcomes {judged:?}");
    let indices: Vec<u64> = judged.iter().map(|(index, _)| *index).collect();
    assert_eq!(indices, (0..THROWS).collect::<Vec<_>>(), "{judged:?}");

    let (status, _) = world.wait();
    assert!(status.success(), "the world exited with {status}");
}
