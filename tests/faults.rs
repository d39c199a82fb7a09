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
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use monocatch_e2e::{
    FLYING_SCENARIO, TIMEOUT, binary, forward_lines, free_udp_port, joint_list, unique_domain,
    wait_for_exit, watch_pose,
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

/// A directory of the test's own (launch file, controller configuration, control socket);
/// removed when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new(domain: &str) -> Self {
        let dir = std::env::temp_dir().join(domain);
        std::fs::create_dir_all(&dir).expect("a directory for the test's files");
        Self(dir)
    }

    fn write(&self, name: &str, text: &str) -> PathBuf {
        let path = self.0.join(name);
        std::fs::write(&path, text).expect("write a file of the test");
        path
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The launch file of the whole cell, as `procs/supervisor/launch/cell.toml` has it, with the
/// test's C4G port, throws until stopped, the camera aimed at the thrower, and a restart delay
/// long enough that the survivors' output while the killed process is down is plainly seen.
fn launch_file(address: &str, controller_config: &Path, estimator_config: &Path) -> String {
    let scenario = FLYING_SCENARIO;
    let joints = joint_list(&watch_pose());
    let controller_config = controller_config.to_str().expect("a UTF-8 path");
    let estimator_config = estimator_config.to_str().expect("a UTF-8 path");
    // Plain log lines (no colour codes), so that the test can read the world's.
    let common = r#"env = { NO_COLOR = "1", RUST_LOG = "info" }
restart = { policy = "on-failure", limit = 3, initial_delay_secs = 1.0 }"#;
    format!(
        r#"
stop_order = ["controller", "estimator", "detector", "grabber", "world"]

[[process]]
name = "world"
binary = "monocatch-world"
# Throws until stopped, 3 s apart: a flight lasts about a second, so throws follow each other
# with short pauses.
args = ["--scenario", "{scenario}", "--controller", "{address}", "--throws", "0",
        "--first-release-s", "3", "--interval-s", "3", "--initial-joints", "{joints}",
        "--c4g-policy", "tolerate:{TOLERATED_MISSES}"]
{common}

[[process]]
name = "grabber"
binary = "monocatch-grabber"
args = ["--source", "sim"]
after = ["world"]
{common}

[[process]]
name = "detector"
binary = "monocatch-detector"
after = ["grabber"]
{common}

[[process]]
name = "estimator"
binary = "monocatch-estimator"
args = ["--impl", "paper", "--config", "{estimator_config}"]
after = ["detector"]
ready = "heartbeat"
# Generous: a loaded machine must not make it look hung, which would restart a process this
# test counts as a survivor.
heartbeat_timeout_secs = 30.0
ready_timeout_secs = 60.0
{common}

[[process]]
name = "controller"
binary = "monocatch-controller"
args = ["--listen", "{address}", "--config", "{controller_config}"]
after = ["estimator"]
# Ready on settling: its heartbeats pause while the C4G is silent or driven off.
ready = "settle"
{common}
"#
    )
}

/// One process as `monocatch ctl status --json` reports it.
#[derive(Debug, Clone, PartialEq)]
struct Status {
    pid: Option<u32>,
    state: String,
    restarts: u64,
}

impl Status {
    fn running_pid(&self) -> Option<u32> {
        (self.state == "running").then_some(self.pid).flatten()
    }
}

/// The running supervisor, its stderr (its log and its children's, which share it) read line by
/// line; killed, with its children, when dropped.
struct Supervisor {
    child: Child,
    log: Receiver<String>,
    seen: Vec<String>,
    socket: PathBuf,
}

impl Supervisor {
    fn start(launch: &Path, domain: &str, socket: PathBuf) -> Self {
        let mut child = Command::new(binary("monocatch-supervisor"))
            .arg(launch)
            .args(["--domain", domain, "--socket"])
            .arg(&socket)
            .stdin(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start the supervisor");
        let log = forward_lines(child.stderr.take().expect("piped"), true);
        Self {
            child,
            log,
            seen: Vec::new(),
            socket,
        }
    }

    /// Every process by name, as the supervisor reports it.
    fn status(&self) -> BTreeMap<String, Status> {
        self.try_status().unwrap_or_else(|e| panic!("{e}"))
    }

    /// The status, or why `monocatch ctl status` failed (e.g. no control socket yet).
    fn try_status(&self) -> Result<BTreeMap<String, Status>, String> {
        let output = Command::new(binary("monocatch"))
            .args(["ctl", "status", "--json", "--socket"])
            .arg(&self.socket)
            .stdin(Stdio::null())
            .output()
            .expect("run monocatch ctl status");
        if !output.status.success() {
            return Err(format!(
                "ctl status failed: {}",
                String::from_utf8_lossy(&output.stderr)
            ));
        }
        let processes: serde_json::Value =
            serde_json::from_slice(&output.stdout).expect("a JSON status");
        let processes = processes.as_array().expect("an array of processes");
        Ok(processes
            .iter()
            .map(|p| {
                let status = Status {
                    pid: p["pid"].as_u64().map(|pid| pid as u32),
                    state: p["state"].as_str().expect("a state").to_owned(),
                    restarts: p["restarts"].as_u64().expect("a restart count"),
                };
                (p["name"].as_str().expect("a name").to_owned(), status)
            })
            .collect())
    }

    fn saw(&mut self, needle: &str) -> bool {
        self.seen.extend(self.log.try_iter());
        self.seen.iter().any(|line| line.contains(needle))
    }

    /// SIGTERM: every process stops in stop order; returns whether the supervisor succeeded and
    /// its whole log.
    fn stop(mut self) -> (bool, Vec<String>) {
        signal(self.child.id(), Signal::SIGTERM);
        let status = wait_for_exit(&mut self.child, "the supervisor");
        // The log ends when the supervisor and every child holding its stderr are gone.
        while let Ok(line) = self.log.recv_timeout(TIMEOUT) {
            self.seen.push(line);
        }
        (status.success(), std::mem::take(&mut self.seen))
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        // The children have the supervisor's death as their parent-death signal.
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn signal(pid: u32, signal: Signal) {
    kill(Pid::from_raw(pid as i32), signal).expect("send a signal");
}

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
    // The arm keeps its watch pose, barely moving: the camera stays on the thrower for every
    // throw, and no motion of the arm drives the C4G off (a following error, a target's
    // acceleration). This test judges faults, not catches.
    let controller_config = scratch.write(
        "controller.toml",
        &format!(
            "ready_joints = {:?}\n\
             baseline_length_m = 0.0\n\
             null_space_gain = 0.0\n\
             alignment_gain_per_s = 0.001\n\
             max_cartesian_velocity_mps = 0.001\n\
             max_cartesian_acceleration_mps2 = 0.001\n\
             max_track_acceleration_mps2 = 0.001\n\
             max_position_correction_mps = 0.001\n\
             max_correction_acceleration_mps2 = 0.001\n\
             max_angular_velocity_rad_per_s = 0.001\n\
             max_correction_angular_acceleration_rad_per_s2 = 0.001\n",
            watch_pose()
        ),
    );
    // The still camera sees a ball for a few frames of its flight, fewer than the paper's 45
    // before its first estimate. This test needs estimates to flow, not good ones.
    let estimator_config =
        scratch.write("estimator.toml", "[paper.linear]\nmin_measurements = 5\n");
    let launch = scratch.write(
        "launch.toml",
        &launch_file(&address, &controller_config, &estimator_config),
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
