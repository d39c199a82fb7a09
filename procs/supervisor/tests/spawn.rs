//! A child gets its own process group, the bus domain, its nice value, CPU set and SCHED_FIFO
//! priority (or a refusal saying why not), and dies when the thread that started it ends. The
//! kernel's view in /proc is the truth.

use std::path::Path;

use supervisor::launch::{Launch, ProcessSpec};
use supervisor::policy::Exit;
use supervisor::spawn::{Setting, spawn};

fn spec(extra: &str) -> ProcessSpec {
    let text = format!(
        "[[process]]\nname = \"sleeper\"\nbinary = \"/bin/sleep\"\nargs = [\"60\"]\n{extra}\n"
    );
    let launch = Launch::parse(&text, Path::new("test.toml"), Path::new("/")).expect("valid");
    launch.processes[0].clone()
}

/// Fields of /proc/PID/stat from field 3 (state) on: the command name in parentheses may hold
/// spaces, so split after its closing parenthesis. Field n (1-based, as in proc(5)) is at n − 3.
fn stat_fields(pid: u32) -> Vec<String> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).expect("stat");
    let after_name = &stat[stat.rfind(')').expect("comm") + 1..];
    after_name.split_whitespace().map(str::to_owned).collect()
}

fn field(pid: u32, n: usize) -> i64 {
    stat_fields(pid)[n - 3].parse().expect("a number")
}

#[test]
fn a_child_runs_in_its_own_group_with_its_domain_nice_value_and_cpus() {
    let mut spawned = spawn(&spec("nice = 7\ncpus = [0]"), "mct-spawn-test").expect("spawn");
    let pid = spawned.child.id();
    assert!(spawned.refused.is_empty(), "{:?}", spawned.refused);
    assert_eq!(field(pid, 5), i64::from(pid), "process group id");
    assert_eq!(field(pid, 19), 7, "nice");
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).expect("status");
    assert!(
        status
            .lines()
            .any(|l| l.split_whitespace().collect::<Vec<_>>() == ["Cpus_allowed_list:", "0"]),
        "{status}"
    );
    let environ = std::fs::read(format!("/proc/{pid}/environ")).expect("environ");
    assert!(
        environ
            .split(|&b| b == 0)
            .any(|var| var == b"MONOCATCH_DOMAIN=mct-spawn-test"),
        "the domain is not in the environment"
    );
    spawned.child.kill().expect("kill");
    spawned.child.wait().expect("reap");
}

#[test]
fn a_fifo_priority_is_applied_or_its_refusal_reported() {
    let mut spawned = spawn(&spec("fifo_priority = 5"), "mct-spawn-fifo").expect("spawn");
    let pid = spawned.child.id();
    // proc(5): field 40 is rt_priority, field 41 the policy (1 = SCHED_FIFO).
    let (rt_priority, policy) = (field(pid, 40), field(pid, 41));
    match spawned.refused.as_slice() {
        [] => assert_eq!((rt_priority, policy), (5, 1)),
        [refusal] => {
            assert_eq!(refusal.setting, Setting::FifoPriority(5));
            assert_eq!(policy, 0, "refused, yet the policy is not SCHED_OTHER");
            assert!(
                refusal
                    .to_string()
                    .contains("SCHED_FIFO priority 5 refused")
            );
        }
        more => panic!("one setting, several refusals: {more:?}"),
    }
    spawned.child.kill().expect("kill");
    spawned.child.wait().expect("reap");
}

#[test]
fn a_child_is_killed_when_the_thread_that_started_it_ends() {
    let starter = std::thread::spawn(|| spawn(&spec(""), "mct-spawn-death").expect("spawn"));
    let mut spawned = starter.join().expect("the starting thread");
    let status = spawned.child.wait().expect("reap");
    assert_eq!(Exit::from(status), Exit::Signal(9));
}
