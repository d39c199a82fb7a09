//! The `monocatch-supervisor` binary with a real grabber: a grabber killed with SIGKILL is
//! restarted and frames flow again; SIGTERM stops the grabber cleanly and leaves no child; a
//! supervisor killed with SIGKILL takes its children with it; a bad launch file starts nothing.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use nix::sys::signal::Signal;

use monocatch_e2e::{Supervisor, TIMEOUT, binary as workspace_binary, signal, unique_domain};

/// A launch file in a directory of its own; removed when dropped.
struct LaunchFile {
    dir: PathBuf,
    path: PathBuf,
}

impl LaunchFile {
    fn new(test: &str, text: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("mct-cell-{test}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temporary directory");
        let path = dir.join("launch.toml");
        std::fs::write(&path, text).expect("write the launch file");
        Self { dir, path }
    }

    fn grabber(test: &str) -> Self {
        let text = format!(
            r#"
            [[process]]
            name = "grabber"
            binary = "{}"
            settle_secs = 0.5
            stop_grace_secs = 10.0
            # Plain log lines, so the test can read the grabber's.
            env = {{ NO_COLOR = "1" }}
            restart = {{ policy = "on-failure", limit = 3, initial_delay_secs = 0.2 }}
            "#,
            workspace_binary("monocatch-grabber").display()
        );
        Self::new(test, &text)
    }
}

impl Drop for LaunchFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// The supervisor of `launch`, with a control socket beside the file.
fn start(launch: &LaunchFile, domain: &str) -> Supervisor {
    Supervisor::start(&launch.path, domain, launch.dir.join("ctl.sock"))
}

/// Waits until the supervisor has exactly one child and returns its pid.
fn only_child(supervisor: &mut Supervisor) -> u32 {
    let deadline = Instant::now() + TIMEOUT;
    loop {
        if let [pid] = children_of(supervisor.pid()).as_slice() {
            return *pid;
        }
        assert!(
            Instant::now() < deadline,
            "no single child: {:?}",
            supervisor.log()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The pids whose parent is `parent`, from /proc: the kernel's view, not the supervisor's.
fn children_of(parent: u32) -> Vec<u32> {
    let mut children = Vec::new();
    for entry in std::fs::read_dir("/proc").expect("/proc").flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // Field 4 (ppid) is the second after the parenthesised command name.
        let Some(after_name) = stat.rfind(')').map(|i| &stat[i + 1..]) else {
            continue;
        };
        if after_name.split_whitespace().nth(1) == Some(&parent.to_string()) {
            children.push(pid);
        }
    }
    children
}

/// Dead: no longer in /proc, or a zombie nobody has reaped yet.
fn is_dead(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(stat) => {
            stat[stat.rfind(')').map_or(0, |i| i + 1)..]
                .split_whitespace()
                .next()
                == Some("Z")
        }
    }
}

fn wait_dead(pid: u32) {
    let deadline = Instant::now() + TIMEOUT;
    while !is_dead(pid) {
        assert!(Instant::now() < deadline, "process {pid} is still alive");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `monocatch frames watch --count N` in `domain` succeeds: N frames arrived.
fn frames_flow(domain: &str, count: u64) {
    let output = Command::new(workspace_binary("monocatch"))
        .args([
            "frames",
            "watch",
            "--count",
            &count.to_string(),
            "--idle-secs",
            "60",
            "--json",
        ])
        .env("MONOCATCH_DOMAIN", domain)
        .stdin(Stdio::null())
        .output()
        .expect("run monocatch frames watch");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "watch failed: {stdout} {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = stdout
        .lines()
        .rev()
        .find(|line| line.starts_with('{'))
        .unwrap_or_else(|| panic!("no summary in {stdout}"));
    assert!(
        summary.contains(&format!("\"frames\":{count}")),
        "{summary}"
    );
}

#[test]
fn a_killed_grabber_is_restarted_and_sigterm_stops_it_cleanly() {
    let domain = unique_domain("supervisor-restart");
    let launch = LaunchFile::grabber("restart");
    let mut supervisor = start(&launch, &domain);

    let first = only_child(&mut supervisor);
    frames_flow(&domain, 20);

    signal(first, Signal::SIGKILL);
    let deadline = Instant::now() + TIMEOUT;
    let second = loop {
        let pid = only_child(&mut supervisor);
        if pid != first {
            break pid;
        }
        assert!(Instant::now() < deadline, "the grabber was not restarted");
        std::thread::sleep(Duration::from_millis(50));
    };
    frames_flow(&domain, 20);

    let (succeeded, log) = supervisor.stop();
    assert!(succeeded, "the supervisor failed: {log:#?}");
    assert!(is_dead(first) && is_dead(second));
    let restarted = log
        .iter()
        .any(|l| l.contains("killed by SIGKILL") && l.contains("restarting"));
    assert!(restarted, "no restart in the log: {log:#?}");
    // The grabber logs "stopped" only when SIGTERM ends its loop, not when it is killed.
    let grabber_stopped = log.iter().filter(|l| l.contains("stopped frames=")).count();
    assert_eq!(grabber_stopped, 1, "{log:#?}");
}

#[test]
fn children_die_with_a_supervisor_killed_by_sigkill() {
    let domain = unique_domain("supervisor-death");
    let launch = LaunchFile::grabber("death");
    let mut supervisor = start(&launch, &domain);
    let grabber = only_child(&mut supervisor);
    signal(supervisor.pid(), Signal::SIGKILL);
    let _ = supervisor.wait();
    wait_dead(grabber);
}

#[test]
fn a_launch_file_with_an_unknown_key_starts_nothing_and_names_the_key() {
    let launch = LaunchFile::new(
        "unknown-key",
        "[[process]]\nname = \"a\"\nbinary = \"/bin/sleep\"\nargs = [\"60\"]\nrestart_policy = \"never\"\n",
    );
    let supervisor = start(&launch, &unique_domain("supervisor-bad"));
    let pid = supervisor.pid();
    let (succeeded, log) = supervisor.wait();
    assert!(!succeeded);
    assert!(children_of(pid).is_empty());
    let text = log.join("\n");
    assert!(
        text.contains("restart_policy") && text.contains("launch.toml"),
        "{text}"
    );
}
