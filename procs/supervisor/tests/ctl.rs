//! The control socket of a running `monocatch-supervisor` binary with real child processes:
//! status, restart, swap, stop and SIGTERM, and the errors bad requests get. What the children
//! did is read back from their own log and from /proc, not from the supervisor.

mod common;

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use common::{
    MISSING_IMPL, PROCESSING_NANOS, PUBLISHED_PER_BEAT, Scratch, helper, pid_alive, run_helper,
};
use supervisor::control::{Pace, ProcessStatus, Request, Response, request};

/// Generous: outcomes are asserted, not timings, on a loaded machine.
const TIMEOUT: Duration = Duration::from_secs(60);

/// The body of the helper process the other tests start; it does something only when they
/// re-execute this binary with the helper's environment.
#[test]
#[ignore = "the helper process of the other tests, which re-execute this binary with --ignored"]
fn helper_process() {
    run_helper();
}

/// A supervisor binary running two helpers, `alpha` then `beta`, stopped beta first.
struct Cell {
    scratch: Scratch,
    supervisor: Child,
    socket: PathBuf,
}

impl Cell {
    fn start(test: &str) -> Self {
        let scratch = Scratch::new(test);
        let log = scratch.log();
        let text = format!(
            "stop_order = [\"beta\", \"alpha\"]\n{}{}",
            helper("alpha", &log, &[], ""),
            helper("beta", &log, &[], "")
        );
        let launch = scratch.0.join("cell.toml");
        std::fs::write(&launch, text).expect("launch file");
        let socket = scratch.0.join("ctl.sock");
        let stderr = std::fs::File::create(scratch.0.join("stderr")).expect("stderr file");
        let supervisor = Command::new(env!("CARGO_BIN_EXE_monocatch-supervisor"))
            .arg(&launch)
            .args(["--domain", &scratch.domain()])
            .arg("--socket")
            .arg(&socket)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .expect("start the supervisor");
        let cell = Self {
            scratch,
            supervisor,
            socket,
        };
        cell.wait_until("both processes are up", |processes| {
            processes.iter().all(|p| p.state == "running")
        });
        cell
    }

    fn ask(&self, what: &Request) -> Response {
        request(&self.socket, what, TIMEOUT).expect("an answer")
    }

    fn status(&self) -> Vec<ProcessStatus> {
        match self.ask(&Request::Status) {
            Response::Status { processes } => processes,
            other => panic!("status answered {other:?}"),
        }
    }

    fn process(&self, name: &str) -> ProcessStatus {
        self.status()
            .into_iter()
            .find(|p| p.name == name)
            .expect("the process is in the status")
    }

    fn pid(&self, name: &str) -> u32 {
        self.process(name).pid.expect("the process runs")
    }

    fn wait_until(&self, what: &str, mut done: impl FnMut(&[ProcessStatus]) -> bool) {
        let deadline = Instant::now() + TIMEOUT;
        loop {
            if let Ok(Response::Status { processes }) =
                request(&self.socket, &Request::Status, TIMEOUT)
                && done(&processes)
            {
                return;
            }
            assert!(Instant::now() < deadline, "timed out waiting until {what}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// A raw line to the socket, and the raw answer.
    fn raw(&self, line: &str) -> Response {
        let mut stream = UnixStream::connect(&self.socket).expect("connect");
        stream.set_read_timeout(Some(TIMEOUT)).expect("timeout");
        stream
            .write_all(format!("{line}\n").as_bytes())
            .expect("write");
        let mut answer = String::new();
        BufReader::new(stream).read_line(&mut answer).expect("read");
        serde_json::from_str(&answer).expect("a response")
    }

    fn wait_for_exit(&mut self) -> ExitStatus {
        let deadline = Instant::now() + TIMEOUT;
        loop {
            if let Some(status) = self.supervisor.try_wait().expect("wait") {
                return status;
            }
            assert!(Instant::now() < deadline, "the supervisor did not end");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The helpers' stop events, in order, as (name, pid).
    fn terms(&self) -> Vec<(String, u32)> {
        self.scratch
            .events()
            .into_iter()
            .filter(|e| e[0] == "term")
            .map(|e| (e[1].clone(), e[2].parse().expect("pid")))
            .collect()
    }
}

impl Drop for Cell {
    fn drop(&mut self) {
        // Its children die with it (parent-death signal).
        let _ = self.supervisor.kill();
        let _ = self.supervisor.wait();
    }
}

fn done(response: Response) -> String {
    match response {
        Response::Done { message } => message,
        other => panic!("expected success, got {other:?}"),
    }
}

fn error(response: Response) -> String {
    match response {
        Response::Error { error } => error,
        other => panic!("expected an error, got {other:?}"),
    }
}

#[test]
fn status_reports_each_process_with_its_pid_and_the_health_its_heartbeats_give() {
    let cell = Cell::start("status");
    cell.wait_until("rates and CPU use are measured", |processes| {
        processes
            .iter()
            .all(|p| p.heartbeat_hz.is_some() && p.cpu_percent.is_some())
    });
    let processes = cell.status();
    assert_eq!(
        processes
            .iter()
            .map(|p| p.name.as_str())
            .collect::<Vec<_>>(),
        ["alpha", "beta"]
    );
    for p in &processes {
        let pid = p.pid.expect("runs");
        assert!(
            cell.scratch.has("first-beat", pid),
            "{} pid {pid} is not the helper that logged",
            p.name
        );
        assert_eq!((p.state.as_str(), p.restarts), ("running", 0));
        assert_eq!(p.args.last().map(String::as_str), Some("helper_process"));
        // The helper counts PUBLISHED_PER_BEAT messages per heartbeat, so the two rates, taken
        // over the same window of its own stamps, keep that ratio whatever its pace.
        let (beats, published) = (p.heartbeat_hz.unwrap(), p.published_hz.unwrap());
        assert!(beats > 0.0, "{p:?}");
        approx::assert_relative_eq!(
            published / beats,
            PUBLISHED_PER_BEAT as f64,
            max_relative = 1e-9
        );
        assert_eq!(p.last_processing_ms, Some(PROCESSING_NANOS as f64 / 1e6));
        let cpu = p.cpu_percent.unwrap();
        assert!(cpu.is_finite() && cpu >= 0.0, "{p:?}");
        assert_eq!((p.replacement_pid, p.last_exit.as_deref()), (None, None));
    }
}

#[test]
fn restart_stops_the_instance_with_sigterm_and_starts_a_new_one() {
    let cell = Cell::start("restart");
    let old = cell.pid("alpha");
    let beta = cell.pid("beta");
    let message = done(cell.ask(&Request::Restart {
        name: "alpha".into(),
    }));
    let alpha = cell.process("alpha");
    let new = alpha.pid.expect("alpha runs");
    assert!(message.contains(&new.to_string()), "{message}");
    assert_ne!(new, old);
    assert!(!pid_alive(old));
    assert_eq!(cell.terms(), [("alpha".to_owned(), old)]);
    assert!(cell.scratch.has("first-beat", new));
    assert_eq!((alpha.state.as_str(), alpha.restarts), ("running", 1));
    assert_eq!(cell.pid("beta"), beta, "beta was touched");
}

#[test]
fn swap_starts_the_replacement_with_the_new_impl_and_stops_the_old_once_it_is_ready() {
    let cell = Cell::start("swap");
    let old = cell.pid("alpha");
    let message = done(cell.ask(&Request::Swap {
        name: "alpha".into(),
        implementation: "fast".into(),
    }));
    let alpha = cell.process("alpha");
    let new = alpha.pid.expect("alpha runs");
    assert_ne!(new, old);
    assert!(message.contains("--impl fast"), "{message}");
    assert!(!pid_alive(old));
    let cmdline = std::fs::read(format!("/proc/{new}/cmdline")).expect("cmdline");
    let words: Vec<&[u8]> = cmdline.split(|&b| b == 0).collect();
    assert!(
        words.windows(2).any(|w| w == [&b"--impl"[..], b"fast"]),
        "the replacement runs without --impl fast"
    );
    // The newcomer was up before the old one was told to stop.
    let ready = cell.scratch.position("first-beat", new).expect("new beat");
    let term = cell.scratch.position("term", old).expect("old stopped");
    assert!(ready < term, "{:?}", cell.scratch.events());
    assert_eq!(alpha.state, "running");
    assert_eq!(alpha.restarts, 0, "a swap is not a restart");

    // A second swap replaces the --impl of the first.
    done(cell.ask(&Request::Swap {
        name: "alpha".into(),
        implementation: "slow".into(),
    }));
    let args = cell.process("alpha").args;
    assert_eq!(
        args.iter().filter(|a| *a == "--impl").count(),
        1,
        "{args:?}"
    );
    assert_eq!(&args[args.len() - 2..], ["--impl", "slow"]);
}

#[test]
fn a_swap_to_an_implementation_that_does_not_exist_fails_and_the_old_instance_runs_on() {
    let cell = Cell::start("swap-missing");
    let before = cell.process("alpha");
    let message = error(cell.ask(&Request::Swap {
        name: "alpha".into(),
        implementation: MISSING_IMPL.into(),
    }));
    let old = before.pid.expect("alpha ran");
    assert!(message.contains(MISSING_IMPL), "{message}");
    assert!(message.contains("exit code 2"), "{message}");
    assert!(
        message.contains(&format!("still runs pid {old}")),
        "{message}"
    );
    assert!(
        cell.scratch.events().iter().any(|e| e[0] == "refused"),
        "the replacement never ran"
    );
    let after = cell.process("alpha");
    assert_eq!(after.pid, Some(old));
    assert!(pid_alive(old));
    assert_eq!(
        (after.state.as_str(), &after.args),
        ("running", &before.args)
    );
    assert!(cell.terms().is_empty(), "a process was stopped");
}

#[test]
fn bad_requests_get_errors_that_name_the_problem_and_change_nothing() {
    let cell = Cell::start("bad");
    let before: Vec<Option<u32>> = cell.status().iter().map(|p| p.pid).collect();
    for (line, needle) in [
        ("hello", "bad request"),
        (r#"{"command":"fly"}"#, "fly"),
        (r#"{"command":"restart"}"#, "name"),
        (r#"{"command":"status","verbose":true}"#, "verbose"),
    ] {
        let message = error(cell.raw(line));
        assert!(message.contains(needle), "{line}: {message}");
    }
    let unknown = error(cell.ask(&Request::Restart {
        name: "ghost".into(),
    }));
    assert!(
        unknown.contains("\"ghost\"") && unknown.contains("alpha, beta"),
        "{unknown}"
    );
    let unknown = error(cell.ask(&Request::Swap {
        name: "ghost".into(),
        implementation: "fast".into(),
    }));
    assert!(unknown.contains("\"ghost\""), "{unknown}");
    for implementation in ["", "--evil", "two words"] {
        let message = error(cell.ask(&Request::Swap {
            name: "alpha".into(),
            implementation: implementation.into(),
        }));
        assert!(message.contains("not an implementation name"), "{message}");
    }
    let dir = cell.scratch.0.clone();
    let record = |out: PathBuf, services: &str| Request::RecordStart {
        out,
        services: services.into(),
        ring_mb: None,
        append: false,
    };
    for (request, needle) in [
        (record("relative".into(), "frames"), "not an absolute path"),
        // The scratch directory holds the launch file and the helpers' log.
        (record(dir.clone(), "frames"), "is not empty"),
        (
            record(dir.join("new"), "--all"),
            "not a comma-separated list",
        ),
        (Request::RecordStop, "no recording is under way"),
    ] {
        let message = error(cell.ask(&request));
        assert!(message.contains(needle), "{request:?}: {message}");
    }
    let replay = |name: &str, recording: PathBuf, pace: Pace| Request::Replay {
        name: name.into(),
        recording,
        services: "frames".into(),
        pace,
        throw: None,
    };
    let at_speed = |speed| Pace::Recorded { speed };
    for (request, needle) in [
        (replay("ghost", dir.clone(), Pace::AsSearched), "\"ghost\""),
        (
            replay("alpha", "relative".into(), Pace::AsSearched),
            "not an absolute path",
        ),
        (
            replay("alpha", dir.join("none"), Pace::AsSearched),
            "not a directory",
        ),
        (replay("alpha", dir.clone(), at_speed(0.0)), "--speed 0"),
        (
            replay("alpha", dir.clone(), at_speed(-2.0)),
            "not a positive number",
        ),
    ] {
        let message = error(cell.ask(&request));
        assert!(message.contains(needle), "{request:?}: {message}");
    }
    let after: Vec<Option<u32>> = cell.status().iter().map(|p| p.pid).collect();
    assert_eq!(before, after);
    assert!(cell.status().iter().all(|p| p.restarts == 0));
    assert!(cell.terms().is_empty());
}

#[test]
fn stop_stops_every_process_in_stop_order_and_ends_the_supervisor() {
    let mut cell = Cell::start("stop");
    let (alpha, beta) = (cell.pid("alpha"), cell.pid("beta"));
    let message = done(cell.ask(&Request::Stop));
    assert!(message.contains("every process has stopped"), "{message}");
    assert!(cell.wait_for_exit().success());
    assert_eq!(
        cell.terms(),
        [("beta".to_owned(), beta), ("alpha".to_owned(), alpha)]
    );
    assert!(!pid_alive(alpha) && !pid_alive(beta));
    assert!(!cell.socket.exists(), "the socket was left behind");
    // Every event the supervisor logged carries its time.
    let log = std::fs::read_to_string(cell.scratch.0.join("stderr")).expect("stderr");
    let events: Vec<&str> = log.lines().filter(|l| l.contains("supervisor::")).collect();
    assert!(events.len() >= 6, "{log}");
    for line in events {
        let stamp = line.split_whitespace().next().unwrap_or("");
        let bytes = stamp.as_bytes();
        assert!(
            bytes.len() >= 20 && bytes[4] == b'-' && bytes[10] == b'T' && stamp.ends_with('Z'),
            "no timestamp: {line}"
        );
    }
}

#[test]
fn sigterm_to_the_supervisor_stops_every_process_in_stop_order() {
    let mut cell = Cell::start("sigterm");
    let (alpha, beta) = (cell.pid("alpha"), cell.pid("beta"));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(cell.supervisor.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .expect("SIGTERM");
    assert!(cell.wait_for_exit().success());
    assert_eq!(
        cell.terms(),
        [("beta".to_owned(), beta), ("alpha".to_owned(), alpha)]
    );
}

#[test]
fn a_second_supervisor_on_the_same_socket_is_refused() {
    let cell = Cell::start("in-use");
    let launch = cell.scratch.0.join("cell.toml");
    let output = Command::new(env!("CARGO_BIN_EXE_monocatch-supervisor"))
        .arg(&launch)
        .args(["--domain", &format!("{}-second", cell.scratch.domain())])
        .arg("--socket")
        .arg(&cell.socket)
        .output()
        .expect("run a second supervisor");
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("another supervisor is listening"),
        "{stderr}"
    );
    assert_eq!(cell.process("alpha").state, "running", "the first was hurt");
}
