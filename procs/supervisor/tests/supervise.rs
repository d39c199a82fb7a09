//! The supervisor's state machine driving real (shell) processes: restarts per policy up to the
//! limit, ordered start and stop, SIGKILL after the grace period, and an aborted launch. What
//! happened is read back from files the processes write, not from the supervisor.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use shared_types::clock::monotonic_nanos;
use supervisor::control::{Response, Ticket};
use supervisor::launch::Launch;
use supervisor::supervisor::{RestartError, Supervisor, SwapError};

/// Generous: outcomes are asserted, not timings, on a loaded machine.
const TIMEOUT: Duration = Duration::from_secs(60);

struct Scratch(PathBuf);

impl Scratch {
    fn new(test: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("mct-supervise-{test}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temporary directory");
        Self(dir)
    }

    fn log(&self) -> PathBuf {
        self.0.join("log")
    }

    fn lines(&self) -> Vec<String> {
        std::fs::read_to_string(self.log())
            .unwrap_or_default()
            .lines()
            .map(str::to_owned)
            .collect()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A `[[process]]` running `script` in /bin/sh, with extra TOML lines.
fn shell(name: &str, script: &str, extra: &str) -> String {
    let script = script.replace('\\', "\\\\").replace('"', "\\\"");
    format!(
        "[[process]]\nname = \"{name}\"\nbinary = \"/bin/sh\"\nargs = [\"-c\", \"{script}\"]\n{extra}\n"
    )
}

fn supervisor(text: &str, domain: &str) -> Supervisor {
    let launch = Launch::parse(text, Path::new("test.toml"), Path::new("/")).expect("valid");
    Supervisor::new(launch, domain).expect("a valid domain")
}

fn step_until(supervisor: &mut Supervisor, what: &str, mut done: impl FnMut(&Supervisor) -> bool) {
    let deadline = Instant::now() + TIMEOUT;
    loop {
        supervisor.step(monotonic_nanos());
        if done(supervisor) {
            return;
        }
        assert!(Instant::now() < deadline, "timed out waiting until {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Steps until `done`, collecting the answers to operator requests on the way.
fn step_collecting(
    supervisor: &mut Supervisor,
    what: &str,
    mut done: impl FnMut(&Supervisor, &[(Ticket, Response)]) -> bool,
) -> Vec<(Ticket, Response)> {
    let deadline = Instant::now() + TIMEOUT;
    let mut answers = Vec::new();
    loop {
        supervisor.step(monotonic_nanos());
        answers.extend(supervisor.take_answers());
        if done(supervisor, &answers) {
            return answers;
        }
        assert!(Instant::now() < deadline, "timed out waiting until {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn pid_exists(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

const FAST_RESTART: &str =
    "settle_secs = 0.0\n[process.restart]\ninitial_delay_secs = 0.01\nmax_delay_secs = 0.05";

#[test]
fn a_failing_process_is_restarted_exactly_up_to_its_limit_then_given_up() {
    let scratch = Scratch::new("limit");
    let script = format!("echo run >> {}; exit 3", scratch.log().display());
    let text = shell(
        "crasher",
        &script,
        &format!("{FAST_RESTART}\npolicy = \"on-failure\"\nlimit = 3"),
    );
    let mut sut = supervisor(&text, "unused");
    step_until(&mut sut, "the crasher is given up", Supervisor::is_finished);
    assert_eq!(scratch.lines().len(), 4, "one run and three restarts");
    assert!(!sut.succeeded());
}

#[test]
fn never_runs_a_failing_process_once() {
    let scratch = Scratch::new("never");
    let script = format!("echo run >> {}; exit 3", scratch.log().display());
    let text = shell(
        "once",
        &script,
        &format!("{FAST_RESTART}\npolicy = \"never\"\nlimit = 5"),
    );
    let mut sut = supervisor(&text, "unused");
    step_until(&mut sut, "the process ends", Supervisor::is_finished);
    assert_eq!(scratch.lines().len(), 1);
    assert!(
        !sut.succeeded(),
        "a failure that is not restarted is a failure"
    );
}

#[test]
fn on_failure_leaves_a_clean_exit_down_and_always_restarts_it() {
    for (policy, runs) in [("on-failure", 1), ("always", 3)] {
        let scratch = Scratch::new(policy);
        let script = format!("echo run >> {}; exit 0", scratch.log().display());
        let text = shell(
            "clean",
            &script,
            &format!("{FAST_RESTART}\npolicy = \"{policy}\"\nlimit = 2"),
        );
        let mut sut = supervisor(&text, "unused");
        step_until(
            &mut sut,
            "the process ends for good",
            Supervisor::is_finished,
        );
        assert_eq!(scratch.lines().len(), runs, "{policy}");
        assert_eq!(sut.succeeded(), policy == "on-failure", "{policy}");
    }
}

#[test]
fn processes_start_in_start_order_and_stop_in_stop_order() {
    let scratch = Scratch::new("order");
    let log = scratch.log();
    let log = log.display();
    let process = |name: &str, extra: &str| {
        // Records its start and its SIGTERM; the signal reaches the group, so `sleep` ends too.
        let script = format!(
            "exec 2>/dev/null; trap 'echo stop-{name} >> {log}; exit 0' TERM; echo start-{name} >> {log}; while :; do sleep 0.05; done"
        );
        // A settle time far above a shell's start-up, so each start line is written before the
        // next process is started.
        shell(name, &script, &format!("settle_secs = 1.0\n{extra}"))
    };
    let text = format!(
        "stop_order = [\"b\", \"c\", \"a\"]\n{}{}{}",
        process("c", "after = [\"b\"]"),
        process("a", ""),
        process("b", "after = [\"a\"]"),
    );
    let mut sut = supervisor(&text, "unused");
    step_until(&mut sut, "all three run", |s| s.pids().len() == 3);
    step_until(&mut sut, "all three wrote their start", |_| {
        scratch.lines().len() == 3
    });
    let pids: Vec<u32> = sut.pids().into_iter().map(|(_, pid)| pid).collect();
    sut.request_stop(monotonic_nanos());
    step_until(&mut sut, "all have stopped", Supervisor::is_finished);
    assert_eq!(
        scratch.lines(),
        [
            "start-a", "start-b", "start-c", "stop-b", "stop-c", "stop-a"
        ]
    );
    assert!(sut.succeeded());
    assert!(
        pids.iter().all(|&pid| !pid_exists(pid)),
        "a child is left: {pids:?}"
    );
}

#[test]
fn a_process_that_ignores_sigterm_is_killed_after_its_grace_period() {
    let text = shell(
        "stubborn",
        "trap '' TERM; while :; do sleep 0.05; done",
        "settle_secs = 0.0\nstop_grace_secs = 0.2",
    );
    let mut sut = supervisor(&text, "unused");
    step_until(&mut sut, "it runs", |s| s.pids().len() == 1);
    let pid = sut.pids()[0].1;
    sut.request_stop(monotonic_nanos());
    // SIGTERM alone would never end it.
    step_until(&mut sut, "it is killed", Supervisor::is_finished);
    assert!(!pid_exists(pid));
}

#[test]
fn a_process_that_fails_for_good_before_it_is_ready_aborts_the_launch() {
    let scratch = Scratch::new("abort");
    let text = format!(
        "{}{}{}",
        shell("first", "exec sleep 60", "settle_secs = 0.0"),
        shell(
            "broken",
            "exit 2",
            "settle_secs = 5.0\nrestart = { policy = \"never\" }"
        ),
        shell(
            "never-started",
            &format!("echo started >> {}; exec sleep 60", scratch.log().display()),
            ""
        ),
    );
    let mut sut = supervisor(&text, "unused");
    step_until(&mut sut, "the first runs", |s| !s.pids().is_empty());
    let first = sut.pids()[0].1;
    step_until(&mut sut, "the launch is aborted", Supervisor::is_finished);
    assert!(!sut.succeeded());
    assert!(!pid_exists(first), "the running process was not stopped");
    assert!(
        scratch.lines().is_empty(),
        "a process after the failed one started"
    );
}

#[test]
fn an_operator_restart_starts_a_process_that_is_down_and_is_answered_once_it_is_ready() {
    let scratch = Scratch::new("operator-restart");
    let script = format!("echo run >> {}; exec sleep 60", scratch.log().display());
    let text = shell(
        "once",
        &script,
        "settle_secs = 0.0\nrestart = { policy = \"never\" }",
    );
    let mut sut = supervisor(&text, "mct-supervise-operator-restart");
    step_until(&mut sut, "it runs", |s| s.pids().len() == 1);
    let first = sut.pids()[0].1;
    step_until(&mut sut, "it logged its run", |_| {
        scratch.lines().len() == 1
    });
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(first as i32),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("kill");
    step_until(&mut sut, "it is down", |s| s.status()[0].state == "down");
    let swap = sut.swap("once", "other", 7, monotonic_nanos());
    assert!(
        matches!(swap, Err(SwapError::NotRunning { .. })),
        "{swap:?}"
    );
    sut.restart("once", 8, monotonic_nanos())
        .expect("a down process can be restarted");
    let answers = step_collecting(&mut sut, "the restart is answered", |_, answers| {
        !answers.is_empty()
    });
    let [(8, Response::Done { message })] = answers.as_slice() else {
        panic!("{answers:?}");
    };
    let second = sut.pids()[0].1;
    assert!(message.contains(&second.to_string()), "{message}");
    assert_ne!(second, first);
    step_until(&mut sut, "it ran again", |_| scratch.lines().len() == 2);
    assert_eq!(sut.status()[0].restarts, 1);
}

#[test]
fn requests_during_the_orderly_stop_are_refused_and_a_stop_request_is_answered_at_the_end() {
    let text = shell("sleeper", "exec sleep 60", "settle_secs = 0.0");
    let mut sut = supervisor(&text, "mct-supervise-stop-requests");
    step_until(&mut sut, "it runs", |s| s.pids().len() == 1);
    sut.request_stop_for(3, monotonic_nanos());
    assert!(matches!(
        sut.restart("sleeper", 4, monotonic_nanos()),
        Err(RestartError::Stopping)
    ));
    assert!(matches!(
        sut.swap("sleeper", "other", 5, monotonic_nanos()),
        Err(SwapError::Stopping)
    ));
    let answers = step_collecting(&mut sut, "all have stopped", |s, _| s.is_finished());
    assert!(
        matches!(answers.as_slice(), [(3, Response::Done { .. })]),
        "{answers:?}"
    );
}
