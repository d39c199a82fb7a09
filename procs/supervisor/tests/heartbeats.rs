//! Readiness and liveness by heartbeat, with real processes on a real bus: a heartbeat process
//! counts as up on its first heartbeat and not before; one that never sends one, or whose
//! heartbeats stop, or whose heartbeat sender's bus node dies, is killed and goes through its
//! restart policy. What happened is read back from the helper processes' own log.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::{BEATS_VAR, DELAY_VAR, LOG_VAR, NAME_VAR, Scratch, helper, pid_alive, run_helper};
use shared_types::clock::monotonic_nanos;
use supervisor::control::ProcessStatus;
use supervisor::launch::Launch;
use supervisor::nodes::DomainNodes;
use supervisor::run::Runtime;

/// Generous: outcomes are asserted, not timings, on a loaded machine.
const TIMEOUT: Duration = Duration::from_secs(60);

/// The body of the helper process the other tests start; it does something only when they
/// re-execute this binary with the helper's environment.
#[test]
#[ignore = "the helper process of the other tests, which re-execute this binary with --ignored"]
fn helper_process() {
    run_helper();
}

fn runtime(scratch: &Scratch, text: &str) -> Runtime {
    let launch = Launch::parse(text, Path::new("test.toml"), Path::new("/")).expect("valid");
    Runtime::open(launch, &scratch.domain(), &scratch.0.join("ctl.sock")).expect("runtime")
}

fn tick_until(runtime: &mut Runtime, what: &str, mut done: impl FnMut(&Runtime) -> bool) {
    let deadline = Instant::now() + TIMEOUT;
    loop {
        runtime.tick(monotonic_nanos());
        if done(runtime) {
            return;
        }
        assert!(Instant::now() < deadline, "timed out waiting until {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn status(runtime: &Runtime, name: &str) -> ProcessStatus {
    runtime
        .supervisor()
        .status()
        .into_iter()
        .find(|p| p.name == name)
        .expect("the process is in the status")
}

/// A settle process that logs its start, then sleeps.
fn next_process(log: &Path) -> String {
    format!(
        "[[process]]\nname = \"next\"\nbinary = \"/bin/sh\"\n\
         args = [\"-c\", \"echo start next $$ - >> {}; exec sleep 60\"]\nsettle_secs = 0.0\n",
        log.display()
    )
}

#[test]
fn a_heartbeat_process_is_up_on_its_first_heartbeat_and_the_next_starts_only_then() {
    let scratch = Scratch::new("ready");
    let log = scratch.log();
    // The first heartbeat comes well after the default settle time of 0.5 s.
    let text = format!(
        "{}{}",
        helper("slow", &log, &[(DELAY_VAR, "1.5")], ""),
        next_process(&log)
    );
    let mut sut = runtime(&scratch, &text);
    tick_until(&mut sut, "both run", |r| r.supervisor().pids().len() == 2);
    let slow = status(&sut, "slow").pid.expect("slow runs");
    let next = status(&sut, "next").pid.expect("next runs");
    tick_until(&mut sut, "next logged its start", |_| {
        scratch.has("start", next)
    });
    let first_beat = scratch
        .position("first-beat", slow)
        .expect("slow sent a heartbeat");
    assert!(
        first_beat < scratch.position("start", next).expect("next started"),
        "next started before slow's first heartbeat: {:?}",
        scratch.events()
    );
    assert_eq!(status(&sut, "slow").state, "running");
}

#[test]
fn a_heartbeat_process_that_never_sends_one_is_killed_at_its_ready_time_out_and_blocks_the_launch()
{
    let scratch = Scratch::new("mute");
    let log = scratch.log();
    let text = format!(
        "{}{}",
        helper(
            "mute",
            &log,
            &[(BEATS_VAR, "0")],
            "ready_timeout_secs = 0.5\nrestart = { policy = \"never\" }"
        ),
        next_process(&log)
    );
    let mut sut = runtime(&scratch, &text);
    tick_until(&mut sut, "mute runs", |r| !r.supervisor().pids().is_empty());
    let mute = status(&sut, "mute").pid.expect("mute runs");
    tick_until(&mut sut, "the launch ends", Runtime::is_finished);
    assert!(!sut.succeeded());
    let end = status(&sut, "mute").last_exit.expect("mute ended");
    assert!(
        end.contains("no heartbeat within") && end.contains("SIGKILL"),
        "{end}"
    );
    assert!(scratch.has("start", mute) && !scratch.has("first-beat", mute));
    assert!(!pid_alive(mute));
    assert_eq!(status(&sut, "next").pid, None);
    assert!(
        !scratch.events().iter().any(|e| e[1] == "next"),
        "next started although mute never came up"
    );
}

#[test]
fn a_process_whose_heartbeats_stop_is_killed_its_dead_node_removed_and_it_is_restarted() {
    let scratch = Scratch::new("hung");
    let text = helper(
        "hanger",
        &scratch.log(),
        &[(BEATS_VAR, "5")],
        "heartbeat_timeout_secs = 0.5\n[process.restart]\npolicy = \"on-failure\"\nlimit = 1\ninitial_delay_secs = 0.01",
    );
    let mut sut = runtime(&scratch, &text);
    tick_until(&mut sut, "hanger is up", |r| {
        status(r, "hanger").state == "running"
    });
    let first = status(&sut, "hanger").pid.expect("hanger runs");
    tick_until(&mut sut, "hanger is restarted", |r| {
        let s = status(r, "hanger");
        s.restarts == 1 && s.pid.is_some_and(|pid| pid != first)
    });
    assert!(scratch.has("hang", first), "{:?}", scratch.events());
    assert!(!pid_alive(first), "the hung process was not killed");
    let end = status(&sut, "hanger").last_exit.expect("it ended");
    assert!(
        end.contains("hung: no heartbeat for") && end.contains("SIGKILL"),
        "{end}"
    );
    let nodes = DomainNodes::new(&scratch.domain()).expect("domain");
    assert!(
        !nodes.dead_pids().contains(&first),
        "the hung process's node is still registered"
    );
    // The second instance hangs too; its one restart used, the policy gives up.
    let second = status(&sut, "hanger").pid.expect("restarted");
    tick_until(&mut sut, "hanger is given up", Runtime::is_finished);
    assert!(scratch.has("hang", second));
    assert!(!pid_alive(second));
    assert!(!sut.succeeded());
}

#[test]
fn a_dead_bus_node_of_the_heartbeat_sender_kills_its_process_group() {
    let scratch = Scratch::new("dead-node");
    let exe = std::env::current_exe().expect("the test binary");
    // A wrapper whose own process lives on when the heartbeat sender in its group dies: only the
    // sender's dead node tells, long before its heartbeat time-out.
    let text = format!(
        "[[process]]\nname = \"wrapped\"\nbinary = \"/bin/sh\"\n\
         args = [\"-c\", \"'{}' --ignored --exact --quiet -- helper_process & exec sleep 600\"]\n\
         ready = \"heartbeat\"\nheartbeat_timeout_secs = 30.0\n\
         env = {{ {NAME_VAR} = \"wrapped\", {LOG_VAR} = \"{}\" }}\n\
         [process.restart]\ninitial_delay_secs = 0.01\n",
        exe.display(),
        scratch.log().display()
    );
    let mut sut = runtime(&scratch, &text);
    tick_until(&mut sut, "wrapped is up", |r| {
        status(r, "wrapped").state == "running"
    });
    let wrapper = status(&sut, "wrapped").pid.expect("wrapped runs");
    let sender = scratch.events()[0][2]
        .parse::<i32>()
        .expect("the helper's pid");
    assert_ne!(sender as u32, wrapper, "the sender is the wrapper's child");
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(sender),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("kill the sender");
    tick_until(&mut sut, "wrapped is restarted", |r| {
        status(r, "wrapped").restarts == 1
    });
    let end = status(&sut, "wrapped").last_exit.expect("it ended");
    assert!(end.contains("dead bus node"), "{end}");
    assert!(!pid_alive(wrapper), "the wrapper was not killed");
}
