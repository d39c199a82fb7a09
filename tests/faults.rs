//! Faults during throws: the whole simulated cell runs under its supervisor, and during a throw
//! each process is killed with SIGKILL in turn, as a crash would end it. The others run on with
//! the same pids and keep publishing (no publisher waits for a dead subscriber, no subscriber for
//! a dead publisher), the supervisor starts the killed one again, and on a later throw the
//! pipeline sees the ball and estimates it again. The controller's death is a missed reply
//! deadline for the world's C4G emulator: it drives off at the first cycle its policy does not
//! tolerate, restarts its handshake once the arm is at rest, and the restarted controller
//! completes it.
//!
//! The recorder is not part of the cell's launch file, and a restarted recorder would refuse its
//! `--out` directory, which holds the killed one's recording; that a SIGKILLed recording loses at
//! most the record in flight is `procs/recorder/tests/record_replay.rs`'s to show.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use nix::sys::signal::Signal;

use monocatch_e2e::{
    Scratch, Status, Supervisor, TIMEOUT, cell_launch_file, free_udp_port, signal,
    still_arm_controller_config, unique_domain,
};
use shared_types::bus::{Bus, FrameSubscriber, Subscriber};
use shared_types::clock::monotonic_nanos;
use shared_types::messages::{
    BallEstimate, CellEvent, CellTruth, Detection, Heartbeat, RobotState, Stage, ThrowOutcome,
    Trace,
};
use shared_types::services::{CELL_EVENTS, DETECTIONS, ESTIMATES, HEARTBEATS, ROBOT_STATE, TRUTH};

/// Killed in this order, each during a throw; the controller last, as its death also drives the
/// C4G off and brakes the arm.
const VICTIMS: [&str; 4] = ["grabber", "detector", "estimator", "controller"];

/// Every process of the cell, in start order.
const PROCESSES: [&str; 5] = ["world", "grabber", "detector", "estimator", "controller"];

/// The C4G's deadline policy: up to this many consecutive cycles (0.2 s) may go unanswered
/// before it drives off. A controller without SCHED_FIFO on a loaded machine misses 10 in a row
/// now and then; a spontaneous drive-off would blur the one the controller's death causes.
const TOLERATED_MISSES: u32 = 100;

/// What the test reads on the bus.
struct Watch {
    events: Subscriber<CellEvent>,
    truth: Subscriber<CellTruth>,
    frames: FrameSubscriber,
    detections: Subscriber<Detection>,
    estimates: Subscriber<BallEstimate>,
    heartbeats: Subscriber<Heartbeat>,
    robot_states: Subscriber<RobotState>,
}

/// What arrived since a moment of the test.
#[derive(Debug, Default)]
struct Seen {
    /// Signs of life by process: ground truth (world), frames (grabber), detections (detector),
    /// heartbeats (estimator, which sends them at a steady rate whatever its input) and robot
    /// states (controller, one per C4G cycle).
    output: BTreeMap<&'static str, u64>,
    /// Throws released after the moment: index and release time (ns).
    releases: Vec<(u64, u64)>,
    /// Detections of a ball in frames exposed after the first of those releases.
    ball_detections: u64,
    /// Estimates from frames exposed after the first of those releases.
    estimates: u64,
}

impl Watch {
    fn new(bus: &Bus) -> Self {
        Self {
            events: bus.subscriber(&CELL_EVENTS, 64).expect("cell events"),
            truth: bus.subscriber(&TRUTH, 1024).expect("truth"),
            frames: bus.frame_subscriber(32).expect("frames"),
            detections: bus.subscriber(&DETECTIONS, 256).expect("detections"),
            estimates: bus.subscriber(&ESTIMATES, 64).expect("estimates"),
            heartbeats: bus.subscriber(&HEARTBEATS, 256).expect("heartbeats"),
            robot_states: bus.subscriber(&ROBOT_STATE, 256).expect("robot states"),
        }
    }

    /// Drains every subscriber into `seen`: what was published after `since_nanos` (by the
    /// publisher's stamp, so that samples queued before are not taken for signs of life), and
    /// the pipeline's view of the ball from the first release after it on.
    fn poll(&self, seen: &mut Seen, since_nanos: u64, estimator_pid: Option<u32>) {
        // Events first: a frame exposed after a release may be drained in the same call.
        while let Some(event) = self.events.receive().expect("cell events") {
            let outcome = ThrowOutcome::try_from(event.outcome).expect("a known outcome");
            if outcome == ThrowOutcome::Released && event.stamp_nanos > since_nanos {
                seen.releases.push((event.throw_index, event.stamp_nanos));
            }
        }
        let released_nanos = seen.releases.first().map(|(_, stamp)| *stamp);
        let in_throw = |trace: &Trace| released_nanos.is_some_and(|r| trace.exposure_end_nanos > r);
        let mut count = |process: &'static str, published_nanos: u64| {
            if published_nanos > since_nanos {
                *seen.output.entry(process).or_default() += 1;
            }
        };
        while let Some(truth) = self.truth.receive().expect("truth") {
            // The world publishes a state once its time has come.
            count("world", truth.stamp_nanos);
        }
        while let Some(frame) = self.frames.receive().expect("frames") {
            count(
                "grabber",
                emitted(&frame.user_header().trace, Stage::Grabber),
            );
        }
        while let Some(detection) = self.detections.receive().expect("detections") {
            count("detector", emitted(&detection.trace, Stage::Detector));
            if detection.circle_count > 0 && in_throw(&detection.trace) {
                seen.ball_detections += 1;
            }
        }
        while let Some(heartbeat) = self.heartbeats.receive().expect("heartbeats") {
            if estimator_pid == Some(heartbeat.pid) {
                count("estimator", heartbeat.stamp_nanos);
            }
        }
        while let Some(state) = self.robot_states.receive().expect("robot states") {
            count("controller", emitted(&state.trace, Stage::Controller));
        }
        while let Some(estimate) = self.estimates.receive().expect("estimates") {
            if in_throw(&estimate.trace) {
                seen.estimates += 1;
            }
        }
    }

    /// Polls until `done` holds of what was seen since now; panics after [`TIMEOUT`].
    fn until(
        &self,
        estimator_pid: Option<u32>,
        what: &str,
        mut done: impl FnMut(&Seen) -> bool,
    ) -> Seen {
        let since_nanos = monotonic_nanos();
        let mut seen = Seen::default();
        let deadline = Instant::now() + TIMEOUT;
        loop {
            self.poll(&mut seen, since_nanos, estimator_pid);
            if done(&seen) {
                return seen;
            }
            assert!(
                Instant::now() < deadline,
                "{what}: not within {TIMEOUT:?}: {seen:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits for a throw released from now on, and for the pipeline to see it: a detection of the
    /// ball and an estimate, both from frames exposed after its release.
    fn pipeline_sees_a_throw(&self, estimator_pid: Option<u32>, what: &str) -> Seen {
        self.until(estimator_pid, what, |seen| {
            !seen.releases.is_empty() && seen.ball_detections > 0 && seen.estimates > 0
        })
    }
}

/// Every process of the cell running, by name: waits until all are.
fn all_running(supervisor: &Supervisor) -> BTreeMap<String, Status> {
    let deadline = Instant::now() + TIMEOUT;
    loop {
        // Before the supervisor has opened its control socket, asking fails.
        let status = supervisor.try_status();
        if let Ok(status) = &status {
            if PROCESSES
                .iter()
                .all(|name| status.get(*name).is_some_and(|s| s.running_pid().is_some()))
            {
                return status.clone();
            }
            assert!(
                status.values().all(|s| s.state != "down"),
                "a process failed for good: {status:?}"
            );
        }
        assert!(
            Instant::now() < deadline,
            "the cell did not come up: {status:?}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

fn running_pid(status: &BTreeMap<String, Status>, name: &str) -> u32 {
    status[name]
        .running_pid()
        .unwrap_or_else(|| panic!("{name} is not running: {status:?}"))
}

#[test]
fn each_process_killed_during_a_throw_is_restarted_while_the_others_run_on() {
    let domain = unique_domain("faults");
    let scratch = Scratch::new(&domain);
    let address = format!("127.0.0.1:{}", free_udp_port());
    // This test judges faults, not catches.
    let controller_config = scratch.write("controller.toml", &still_arm_controller_config());
    // The still camera sees a ball for a few frames of its flight, fewer than the paper's 45
    // before its first estimate. This test needs estimates to flow, not good ones.
    let estimator_config =
        scratch.write("estimator.toml", "[paper.linear]\nmin_measurements = 5\n");
    let launch = scratch.write(
        "launch.toml",
        &cell_launch_file(
            &address,
            &controller_config,
            &estimator_config,
            TOLERATED_MISSES,
        ),
    );
    // The test's subscribers exist before any publisher, so they miss nothing.
    let bus = Bus::open(&domain, "faults-test").expect("the test's bus node");
    let watch = Watch::new(&bus);
    let mut supervisor = Supervisor::start(&launch, &domain, scratch.0.join("ctl.sock"));

    let mut status = all_running(&supervisor);
    watch.pipeline_sees_a_throw(
        Some(running_pid(&status, "estimator")),
        "the pipeline before any fault",
    );

    let mut controller_killed_nanos = None;
    for victim in VICTIMS {
        let estimator_pid = Some(running_pid(&status, "estimator"));
        // During a throw: just released, the ball on its way. The controller is killed while
        // robot states show it exchanging cyclic packets with the C4G, past the handshake.
        watch.until(estimator_pid, "a throw", |seen| {
            !seen.releases.is_empty()
                && (victim != "controller" || seen.output.contains_key("controller"))
        });
        let killed = running_pid(&status, victim);
        let killed_nanos = monotonic_nanos();
        signal(killed, Signal::SIGKILL);
        if victim == "controller" {
            controller_killed_nanos = Some(killed_nanos);
        }

        // Until the supervisor reports the new instance running, the survivors carry on.
        let mut seen = Seen::default();
        let deadline = Instant::now() + TIMEOUT;
        let after = loop {
            watch.poll(&mut seen, killed_nanos, estimator_pid);
            let now = supervisor.status();
            if now[victim].running_pid().is_some_and(|pid| pid != killed) {
                break now;
            }
            assert!(
                Instant::now() < deadline,
                "{victim} (pid {killed}) was not restarted: {now:?}"
            );
            std::thread::sleep(Duration::from_millis(100));
        };
        watch.poll(&mut seen, killed_nanos, estimator_pid);
        assert_eq!(
            after[victim].restarts,
            status[victim].restarts + 1,
            "{victim}: one restart more"
        );
        for survivor in PROCESSES.iter().filter(|name| **name != victim) {
            assert_eq!(
                after[*survivor], status[*survivor],
                "{survivor} ran on untouched while {victim} was killed and restarted"
            );
            // The detector has nothing to publish while the camera is down.
            let starved = victim == "grabber" && *survivor == "detector";
            if !starved {
                assert!(
                    seen.output.get(*survivor).is_some_and(|n| *n > 0),
                    "{survivor} published nothing while {victim} was down: {seen:?}"
                );
            }
        }
        status = after;

        let estimator_pid = Some(running_pid(&status, "estimator"));
        if victim == "controller" {
            // The emulator drove off, brought the arm to rest and offered a new handshake, which
            // the restarted controller completed: robot states flow again.
            watch.until(
                estimator_pid,
                "the C4G link after the controller's restart",
                |seen| seen.output.contains_key("controller"),
            );
            assert!(
                supervisor.saw("C4G restarting its handshake after the drive-off"),
                "the C4G did not restart its handshake"
            );
        }
        let seen = watch.pipeline_sees_a_throw(
            estimator_pid,
            &format!("the pipeline after {victim} was restarted"),
        );
        println!(
            "{victim}: pid {killed} killed, restarted as pid {}; then throws {:?} seen in {} \
             detections and {} estimates",
            running_pid(&status, victim),
            seen.releases
                .iter()
                .map(|(index, _)| index)
                .collect::<Vec<_>>(),
            seen.ball_detections,
            seen.estimates
        );
    }
    assert_eq!(supervisor.status(), status, "nothing else was restarted");

    let (succeeded, log) = supervisor.stop();
    assert!(succeeded, "the supervisor failed");
    // The world lists its drive-offs when it stops: the controller's death is one, at the first
    // cycle past the tolerated misses.
    let killed_nanos = controller_killed_nanos.expect("the controller was killed");
    let expected = format!(
        "drive-off: no reply to {} consecutive cycles (policy tolerate:{TOLERATED_MISSES})",
        TOLERATED_MISSES + 1
    );
    let drive_off = log
        .iter()
        .filter(|line| line.contains(&expected))
        .find(|line| at_nanos(line).is_some_and(|at| at > killed_nanos));
    assert!(
        drive_off.is_some(),
        "no drive-off after the controller was killed: {:#?}",
        log.iter()
            .filter(|line| line.contains("drive-off"))
            .collect::<Vec<_>>()
    );
}

/// When `stage` published the message of `trace`.
fn emitted(trace: &Trace, stage: Stage) -> u64 {
    trace.stage(stage).emitted_nanos
}

/// The `at_nanos=` field of a log line.
fn at_nanos(line: &str) -> Option<u64> {
    let (_, rest) = line.split_once("at_nanos=")?;
    rest.split(|c: char| !c.is_ascii_digit())
        .next()?
        .parse()
        .ok()
}
