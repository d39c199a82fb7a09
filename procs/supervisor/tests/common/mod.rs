//! The helper process of the supervisor's tests, and their scratch directories.
//!
//! The helper is this very test binary, re-executed by the supervisor with `--ignored --exact
//! helper_process`: it joins the bus as a process of the cell does, publishes heartbeats every
//! 0.1 s, and writes what it does to a log file, so the tests read what happened from the
//! processes themselves rather than from the supervisor. The launch-file arguments end in
//! `-- helper_process`, so an `--impl NAME` that a swap appends is a free argument to the test
//! harness (an extra filter that matches no test) and the helper reads it.

use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use shared_types::bus::Bus;
use shared_types::clock::monotonic_nanos;
use shared_types::messages::Heartbeat;
use shared_types::services::HEARTBEATS;

/// The helper's name on the bus and in its heartbeats; without it the helper does nothing.
pub const NAME_VAR: &str = "MCT_HELPER_NAME";
/// Heartbeats the helper sends before it hangs (alive, node and all, but silent).
pub const BEATS_VAR: &str = "MCT_HELPER_BEATS";
/// Seconds the helper waits, with its node alive, before its first heartbeat.
pub const DELAY_VAR: &str = "MCT_HELPER_DELAY_SECS";
/// The file the helper appends its events to: `<event> <name> <pid> <impl>`.
pub const LOG_VAR: &str = "MCT_HELPER_LOG";
/// The implementation the helper refuses, as a process does an `--impl` it does not have.
pub const MISSING_IMPL: &str = "missing";
/// Messages the helper counts as published per heartbeat.
pub const PUBLISHED_PER_BEAT: u64 = 10;
/// The processing time the helper reports in every heartbeat (ns).
pub const PROCESSING_NANOS: u64 = 1_500_000;

const PERIOD: Duration = Duration::from_millis(100);

/// The helper's body; returns at once unless the tests started it.
pub fn run_helper() {
    let Ok(name) = std::env::var(NAME_VAR) else {
        return;
    };
    let number = |var: &str| std::env::var(var).ok().and_then(|v| v.parse::<f64>().ok());
    let beats = number(BEATS_VAR).map_or(u64::MAX, |n| n as u64);
    let delay = Duration::from_secs_f64(number(DELAY_VAR).unwrap_or(0.0));
    let args: Vec<String> = std::env::args().collect();
    let implementation = args
        .iter()
        .position(|a| a == "--impl")
        .and_then(|i| args.get(i + 1))
        .cloned()
        .unwrap_or_else(|| "-".into());
    let pid = std::process::id();
    let log = |event: &str| {
        if let Some(path) = std::env::var_os(LOG_VAR) {
            let mut file = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .expect("the helper's log");
            writeln!(file, "{event} {name} {pid} {implementation}").expect("log write");
        }
    };
    log("start");
    if implementation == MISSING_IMPL {
        log("refused");
        eprintln!("{name}: no implementation named {MISSING_IMPL}");
        std::process::exit(2);
    }
    let term = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&term))
        .expect("SIGTERM handler");
    let domain = std::env::var("MONOCATCH_DOMAIN").expect("the supervisor sets the domain");
    let bus = Bus::open(&domain, &name).expect("bus");
    let publisher = bus.publisher(&HEARTBEATS).expect("heartbeat publisher");
    let wait = |duration: Duration| {
        let end = monotonic_nanos() + duration.as_nanos() as u64;
        while monotonic_nanos() < end {
            if term.load(Ordering::Relaxed) {
                log("term");
                std::process::exit(0);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    };
    wait(delay);
    let mut sequence = 0;
    loop {
        if sequence < beats {
            let heartbeat = Heartbeat {
                stamp_nanos: monotonic_nanos(),
                sequence,
                published: sequence * PUBLISHED_PER_BEAT,
                last_processing_nanos: PROCESSING_NANOS,
                ..Heartbeat::named(&name, pid)
            };
            if sequence == 0 {
                log("first-beat");
            }
            publisher.publish(&heartbeat).expect("publish");
            sequence += 1;
            if sequence == beats {
                log("hang");
            }
        }
        wait(PERIOD);
    }
}

/// A `[[process]]` running the helper as `name`, ready on its heartbeat, logging to `log`, with
/// extra environment entries and extra TOML lines (which may open `[process.restart]`).
pub fn helper(name: &str, log: &std::path::Path, env: &[(&str, &str)], extra: &str) -> String {
    let exe = std::env::current_exe().expect("the test binary");
    let mut entries = vec![
        format!("{NAME_VAR} = \"{name}\""),
        format!("{LOG_VAR} = \"{}\"", log.display()),
    ];
    entries.extend(env.iter().map(|(k, v)| format!("{k} = \"{v}\"")));
    format!(
        "[[process]]\nname = \"{name}\"\nbinary = \"{}\"\n\
         args = [\"--ignored\", \"--exact\", \"--quiet\", \"--\", \"helper_process\"]\n\
         ready = \"heartbeat\"\nstop_grace_secs = 10.0\nenv = {{ {} }}\n{extra}\n",
        exe.display(),
        entries.join(", ")
    )
}

/// A directory of its own per test, removed at the end.
pub struct Scratch(pub PathBuf);

impl Scratch {
    /// A fresh directory for `test`.
    pub fn new(test: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("mct-sup-{test}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temporary directory");
        Self(dir)
    }

    /// The helpers' log file.
    pub fn log(&self) -> PathBuf {
        self.0.join("log")
    }

    /// The log's lines, split into words.
    pub fn events(&self) -> Vec<Vec<String>> {
        std::fs::read_to_string(self.log())
            .unwrap_or_default()
            .lines()
            .map(|line| line.split_whitespace().map(str::to_owned).collect())
            .collect()
    }

    /// Whether the log has the event `event` of pid `pid`.
    pub fn has(&self, event: &str, pid: u32) -> bool {
        self.position(event, pid).is_some()
    }

    /// The line number of the event `event` of pid `pid`.
    pub fn position(&self, event: &str, pid: u32) -> Option<usize> {
        let pid = pid.to_string();
        self.events()
            .iter()
            .position(|words| words.first().map(String::as_str) == Some(event) && words[2] == pid)
    }

    /// A unique bus domain for this test.
    pub fn domain(&self) -> String {
        self.0
            .file_name()
            .and_then(|n| n.to_str())
            .expect("a UTF-8 name")
            .to_owned()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Whether a process with this pid exists (and is not a zombie).
pub fn pid_alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|stat| {
            let after = &stat[stat.rfind(')')? + 1..];
            after.split_whitespace().next().map(|state| state != "Z")
        })
        .unwrap_or(false)
}
