//! Support for the end-to-end tests: find the built process binaries, start them in a bus domain
//! of their own (so tests run side by side without sharing services), read their output, and
//! never leave one running.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::OnceLock;
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use nalgebra::{Point3, Unit, Vector3};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use shared_types::kinematics::{ClikOptions, ClikTarget, JointVector, SmartSixOnTrack};

/// Generous: the tests must pass on a loaded two-core machine; they assert outcomes, not timing.
pub const TIMEOUT: Duration = Duration::from_secs(120);

/// A bus domain no other test or process uses.
pub fn unique_domain(test: &str) -> String {
    format!("mct-{test}-{}", std::process::id())
}

/// The path of a workspace binary, in the same profile as the running test.
///
/// `cargo test` builds the test harnesses, not the process binaries the end-to-end tests start,
/// so the first call builds every binary of the workspace (a no-op when they are up to date):
/// a test never runs a stale binary.
pub fn binary(name: &str) -> PathBuf {
    static BUILT: OnceLock<PathBuf> = OnceLock::new();
    let profile_dir = BUILT.get_or_init(|| {
        // The test executable lives in target/<profile>/deps/.
        let exe = std::env::current_exe().expect("the test knows its own path");
        let profile_dir = exe
            .parent()
            .and_then(|deps| deps.parent())
            .expect("the test binary lives in target/<profile>/deps")
            .to_owned();
        let profile = match profile_dir.file_name().and_then(|n| n.to_str()) {
            Some("debug") => "dev".to_owned(),
            Some(other) => other.to_owned(),
            None => panic!("no profile directory above {}", exe.display()),
        };
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
        let status = Command::new(cargo)
            .args(["build", "--workspace", "--bins", "--profile", &profile])
            .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .status()
            .expect("run cargo build");
        assert!(status.success(), "building the process binaries failed");
        profile_dir
    });
    let path = profile_dir.join(name);
    assert!(path.exists(), "{} was not built", path.display());
    path
}

/// A process started by a test; killed when dropped so a failing test leaves nothing behind.
pub struct Process {
    child: Child,
    lines: Option<Receiver<String>>,
    name: String,
}

impl Process {
    /// Starts workspace binary `name` with `args` in bus domain `domain`.
    pub fn start(name: &str, domain: &str, args: &[&str]) -> Self {
        let mut child = Command::new(binary(name))
            .args(args)
            .env("MONOCATCH_DOMAIN", domain)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let stdout = child.stdout.take().expect("stdout is piped");
        Self {
            child,
            lines: Some(forward_lines(stdout, false)),
            name: name.to_owned(),
        }
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Waits for an output line that contains `needle` and returns it; panics after
    /// [`TIMEOUT`] or if the process ends first.
    pub fn wait_for_line(&mut self, needle: &str) -> String {
        let lines = self.lines.as_ref().expect("stdout is read");
        let deadline = Instant::now() + TIMEOUT;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match lines.recv_timeout(left) {
                Ok(line) if line.contains(needle) => return line,
                Ok(_) => {}
                Err(e) => panic!("{} printed no line with {needle:?}: {e}", self.name),
            }
        }
    }

    /// Waits for the process to exit (panics after [`TIMEOUT`]) and returns its status and the
    /// output lines not read yet.
    pub fn wait(mut self) -> (ExitStatus, Vec<String>) {
        let status = wait_for_exit(&mut self.child, &self.name);
        let rest = self
            .lines
            .take()
            .map_or_else(Vec::new, |lines| lines.iter().collect());
        (status, rest)
    }

    /// Sends SIGKILL and reaps the process, as a crash would end it.
    pub fn kill(mut self) {
        self.child.kill().expect("SIGKILL");
        self.child.wait().expect("reap");
    }

    /// Sends SIGTERM, asking for an orderly stop.
    pub fn terminate(&self) {
        let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
        nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).expect("SIGTERM");
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Waits for `child` to exit and returns its status; panics, naming it `what`, after
/// [`TIMEOUT`].
pub fn wait_for_exit(child: &mut Child, what: &str) -> ExitStatus {
    let deadline = Instant::now() + TIMEOUT;
    loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            return status;
        }
        assert!(
            Instant::now() < deadline,
            "{what} did not exit within {TIMEOUT:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The lines of a child's output stream as they come, read on a thread of their own so the
/// child never blocks on a full pipe; with `echo`, each is also printed to the test's stderr
/// behind `| `.
pub fn forward_lines<R: Read + Send + 'static>(stream: R, echo: bool) -> Receiver<String> {
    let (sender, receiver) = channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stream).lines().map_while(Result::ok) {
            if echo {
                eprintln!("| {line}");
            }
            if sender.send(line).is_err() {
                break;
            }
        }
    });
    receiver
}

/// The JSON summary line among a process's output lines.
pub fn json_summary(lines: &[String]) -> serde_json::Value {
    let line = lines
        .iter()
        .rev()
        .find(|line| line.starts_with('{'))
        .unwrap_or_else(|| panic!("no JSON summary in {lines:?}"));
    serde_json::from_str(line).unwrap_or_else(|e| panic!("bad summary {line}: {e}"))
}

/// A UDP port on the loopback interface that nothing listens on now.
pub fn free_udp_port() -> u16 {
    let socket = UdpSocket::bind("127.0.0.1:0").expect("an ephemeral port");
    socket.local_addr().expect("its address").port()
}

/// Joints that keep the camera where the arm's default pose puts it, its optical axis on the
/// middle of the thrower's release region of airborne throws (x 6–7 m, y ±0.5 m, 1.2–2.0 m
/// high): where an operator aims the camera before a series of throws.
pub fn watch_pose() -> [f64; 7] {
    let robot = SmartSixOnTrack::default();
    let start = JointVector::from([0.0, 0.8, -0.5, 0.0, -0.3, 0.0, 0.0]);
    let camera = robot.world_from_camera(&start).translation.vector;
    let target = ClikTarget::CameraPositionAndAxis {
        position_in_world: Point3::from(camera),
        approach_in_world: Unit::new_normalize(Vector3::new(6.5, 0.0, 1.6) - camera),
    };
    let solution = robot
        .clik(&target, &start, &ClikOptions::default())
        .expect("the watch pose is reachable");
    solution.q.into()
}

/// The repository's scenario of flying throws only.
pub const FLYING_SCENARIO: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../procs/world/scenarios/flying.toml"
);

/// Starts the controller on `address` with [`watch_pose`] as its ready pose (its configuration
/// written into `files`), and the world with `throws` flying throws from that pose, the first
/// 3 s after start and `interval_s` apart, its C4G tolerating `tolerated_misses` missed reply
/// deadlines in a row (a stock kernel on a loaded machine misses one now and then). Returns
/// the controller and the world.
pub fn start_arm_and_world(
    domain: &str,
    files: &Path,
    throws: u32,
    interval_s: f64,
    tolerated_misses: u32,
) -> (Process, Process) {
    let address = format!("127.0.0.1:{}", free_udp_port());
    let ready = watch_pose();
    let config = files.join("controller.toml");
    std::fs::write(&config, format!("ready_joints = {ready:?}\n"))
        .expect("the controller's configuration");
    let controller = Process::start(
        "monocatch-controller",
        domain,
        &[
            "--listen",
            &address,
            "--config",
            config.to_str().expect("a UTF-8 path"),
        ],
    );
    let world = Process::start(
        "monocatch-world",
        domain,
        &[
            "--scenario",
            FLYING_SCENARIO,
            "--initial-joints",
            &joint_list(&ready),
            "--controller",
            &address,
            "--throws",
            &throws.to_string(),
            "--first-release-s",
            "3",
            "--interval-s",
            &interval_s.to_string(),
            "--c4g-policy",
            &format!("tolerate:{tolerated_misses}"),
        ],
    );
    (controller, world)
}

/// Joints as the world's `--initial-joints` takes them: comma-separated.
pub fn joint_list(q: &[f64; 7]) -> String {
    q.iter().map(f64::to_string).collect::<Vec<_>>().join(",")
}

/// A directory of the test's own (launch file, configurations, control socket, recordings);
/// removed when dropped, also when the test fails: recordings of frames take hundreds of
/// megabytes.
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new(domain: &str) -> Self {
        let dir = std::env::temp_dir().join(domain);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("a directory for the test's files");
        Self(dir)
    }

    pub fn write(&self, name: &str, text: &str) -> PathBuf {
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
pub fn cell_launch_file(
    address: &str,
    controller_config: &Path,
    estimator_config: &Path,
    tolerated_misses: u32,
) -> String {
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
        "--c4g-policy", "tolerate:{tolerated_misses}"]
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
pub struct Status {
    /// Its current instance's pid.
    pub pid: Option<u32>,
    /// `running`, `replaying`, `down`, ….
    pub state: String,
    /// Times it was started again.
    pub restarts: u64,
}

impl Status {
    pub fn running_pid(&self) -> Option<u32> {
        (self.state == "running").then_some(self.pid).flatten()
    }
}

/// The running supervisor, its stderr (its log and its children's, which share it) read line by
/// line; killed, with its children, when dropped.
pub struct Supervisor {
    child: Child,
    log: Receiver<String>,
    seen: Vec<String>,
    socket: PathBuf,
}

impl Supervisor {
    pub fn start(launch: &Path, domain: &str, socket: PathBuf) -> Self {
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
    pub fn status(&self) -> BTreeMap<String, Status> {
        self.try_status().unwrap_or_else(|e| panic!("{e}"))
    }

    /// The status, or why `monocatch ctl status` failed (e.g. no control socket yet).
    pub fn try_status(&self) -> Result<BTreeMap<String, Status>, String> {
        let output = self.ctl(&["status", "--json"])?;
        let processes: serde_json::Value = serde_json::from_str(&output).expect("a JSON status");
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

    /// Runs `monocatch ctl ARGS` on the supervisor's socket: its standard output, or why it
    /// failed.
    pub fn ctl(&self, args: &[&str]) -> Result<String, String> {
        let output = Command::new(binary("monocatch"))
            .arg("ctl")
            .args(args)
            .arg("--socket")
            .arg(&self.socket)
            .stdin(Stdio::null())
            .output()
            .expect("run monocatch ctl");
        if output.status.success() {
            Ok(String::from_utf8_lossy(&output.stdout).into_owned())
        } else {
            Err(format!(
                "ctl {} failed: {}",
                args.join(" "),
                String::from_utf8_lossy(&output.stderr)
            ))
        }
    }

    pub fn saw(&mut self, needle: &str) -> bool {
        self.log().iter().any(|line| line.contains(needle))
    }

    /// The supervisor's pid.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Its log so far.
    pub fn log(&mut self) -> &[String] {
        self.seen.extend(self.log.try_iter());
        &self.seen
    }

    /// SIGTERM: every process stops in stop order; returns whether the supervisor succeeded and
    /// its whole log.
    pub fn stop(self) -> (bool, Vec<String>) {
        signal(self.child.id(), Signal::SIGTERM);
        self.wait()
    }

    /// Waits for the supervisor to end; returns whether it succeeded and its whole log.
    pub fn wait(mut self) -> (bool, Vec<String>) {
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

pub fn signal(pid: u32, signal: Signal) {
    kill(Pid::from_raw(pid as i32), signal).expect("send a signal");
}

/// A controller configuration that keeps the arm in its watch pose, barely moving: the camera
/// stays on the thrower for every throw, and no motion of the arm drives the C4G off (a
/// following error, a target's acceleration). For tests that judge the pipeline, not catches.
pub fn still_arm_controller_config() -> String {
    format!(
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
    )
}
