//! The launch file: which processes make up the cell and how each one is run.
//!
//! A TOML file with one `[[process]]` table per process (see `launch/default.toml` for every key
//! with its default). Unknown keys are refused, and the whole file is checked — duplicate names,
//! unknown or cyclic `after` targets, missing binaries, values out of range — before anything is
//! started.

use std::collections::BTreeMap;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

use nix::sched::CpuSet;
use serde::Deserialize;

use crate::policy::{Backoff, RestartConfig, RestartPolicy};

/// The bus domain variable; the supervisor sets it for every child, so a launch file may not.
pub const DOMAIN_VARIABLE: &str = "MONOCATCH_DOMAIN";

/// The shortest heartbeat and ready time-outs allowed (ns): a few heartbeat periods.
pub const MIN_HEARTBEAT_TIMEOUT_NANOS: u64 = 300_000_000;

/// A checked launch file.
#[derive(Debug, Clone, PartialEq)]
pub struct Launch {
    /// The processes in start order: file order, moved where needed so that every process comes
    /// after its `after` targets.
    pub processes: Vec<ProcessSpec>,
    /// Indices into `processes` in the order they are stopped: `stop_order` of the file, or the
    /// reverse of the start order.
    pub stop_order: Vec<usize>,
    /// The programs run on an operator's request.
    pub tools: Tools,
}

/// The programs the supervisor runs on an operator's request, resolved like the processes'
/// binaries but checked only when used: a cell that never records needs no recorder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Tools {
    /// The recorder of `record start`; started with `--out DIR --services LIST --append`.
    pub record: PathBuf,
    /// The replay of `replay NAME`; started with `RECORDING --services LIST` and its pacing.
    pub replay: PathBuf,
}

/// How one process is run.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessSpec {
    /// Unique name in the launch file, used in the log.
    pub name: String,
    /// Executable, resolved to an absolute path that exists.
    pub binary: PathBuf,
    /// Command-line arguments.
    pub args: Vec<String>,
    /// CPUs the process may run on (empty: all of the supervisor's).
    pub cpus: Vec<usize>,
    /// Nice value, −20 (first) … 19 (last); `None` inherits the supervisor's.
    pub nice: Option<i32>,
    /// SCHED_FIFO priority 1 … 99; `None` keeps the default time-sharing policy.
    pub fifo_priority: Option<i32>,
    /// When and how fast it is restarted.
    pub restart: RestartConfig,
    /// Processes that must be ready before this one starts.
    pub after: Vec<String>,
    /// When the process counts as up, and whether its heartbeats are watched.
    pub ready: Readiness,
    /// With [`Readiness::Settle`]: the process counts as up once it has stayed alive this long
    /// (ns).
    pub settle_nanos: u64,
    /// With [`Readiness::Heartbeat`]: the process is hung when no heartbeat came for this long
    /// (ns).
    pub heartbeat_timeout_nanos: u64,
    /// With [`Readiness::Heartbeat`]: the process is hung when its first heartbeat has not come
    /// this long after its start (ns).
    pub ready_timeout_nanos: u64,
    /// Time between SIGTERM and SIGKILL when stopping it (ns).
    pub stop_grace_nanos: u64,
    /// Extra environment variables.
    pub env: BTreeMap<String, String>,
}

/// When a started process counts as up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Readiness {
    /// Once its bus node is alive and its first heartbeat is published; from then on its
    /// heartbeats are watched and a process whose heartbeats stop is killed as hung.
    Heartbeat,
    /// Once it has stayed alive `settle_secs`: for programs that send no heartbeat.
    Settle,
}

/// Loading or checking a launch file failed. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The file could not be read.
    #[error("cannot read launch file {path}: {reason}")]
    Read {
        /// The launch file.
        path: PathBuf,
        /// The reason.
        reason: std::io::Error,
    },
    /// The file is not valid TOML, has an unknown key, or a value of the wrong type; the message
    /// names the key, line and column.
    #[error("launch file {path}: {message}")]
    Parse {
        /// The launch file.
        path: PathBuf,
        /// TOML's description, with the key and location.
        message: String,
    },
    /// The file has no `[[process]]`.
    #[error("launch file {path} names no process: add a [[process]] table")]
    NoProcesses {
        /// The launch file.
        path: PathBuf,
    },
    /// Two processes have the same name.
    #[error("launch file {path}: two processes are named {name:?}")]
    DuplicateName {
        /// The launch file.
        path: PathBuf,
        /// The repeated name.
        name: String,
    },
    /// An `after` entry names no process of the file.
    #[error(
        "launch file {path}: process {process:?} starts after {target:?}, which is not in the file"
    )]
    UnknownAfter {
        /// The launch file.
        path: PathBuf,
        /// The process whose `after` is wrong.
        process: String,
        /// The unknown name.
        target: String,
    },
    /// The `after` entries form a cycle, so no start order exists.
    #[error("launch file {path}: `after` forms a cycle: {}", cycle.join(" → "))]
    Cycle {
        /// The launch file.
        path: PathBuf,
        /// The processes of the cycle, the first repeated at the end.
        cycle: Vec<String>,
    },
    /// The binary does not exist, or is not an executable file.
    #[error("launch file {path}: the binary of {process:?}, {binary}, {reason}")]
    Binary {
        /// The launch file.
        path: PathBuf,
        /// The process.
        process: String,
        /// The resolved binary path.
        binary: PathBuf,
        /// "does not exist" or "is not an executable file".
        reason: &'static str,
    },
    /// A key has a value out of its range.
    #[error("launch file {path}: process {process:?}: `{key}` {reason}")]
    Invalid {
        /// The launch file.
        path: PathBuf,
        /// The process (empty for a top-level key).
        process: String,
        /// The key, dotted as in the file (`restart.factor`).
        key: String,
        /// What is wrong with it.
        reason: String,
    },
    /// `stop_order` does not name every process exactly once.
    #[error("launch file {path}: `stop_order` {reason}")]
    StopOrder {
        /// The launch file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLaunch {
    #[serde(default)]
    stop_order: Option<Vec<String>>,
    #[serde(default)]
    process: Vec<RawProcess>,
    #[serde(default)]
    tools: RawTools,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTools {
    #[serde(default = "default_record")]
    record: PathBuf,
    #[serde(default = "default_replay")]
    replay: PathBuf,
}

impl Default for RawTools {
    fn default() -> Self {
        Self {
            record: default_record(),
            replay: default_replay(),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProcess {
    name: String,
    binary: PathBuf,
    #[serde(default)]
    args: Vec<String>,
    #[serde(default)]
    cpus: Vec<usize>,
    nice: Option<i32>,
    fifo_priority: Option<i32>,
    #[serde(default)]
    restart: RawRestart,
    #[serde(default)]
    after: Vec<String>,
    #[serde(default = "default_ready")]
    ready: Readiness,
    #[serde(default = "default_settle_secs")]
    settle_secs: f64,
    #[serde(default = "default_heartbeat_timeout_secs")]
    heartbeat_timeout_secs: f64,
    #[serde(default = "default_ready_timeout_secs")]
    ready_timeout_secs: f64,
    #[serde(default = "default_stop_grace_secs")]
    stop_grace_secs: f64,
    #[serde(default)]
    env: BTreeMap<String, String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRestart {
    #[serde(default = "default_policy")]
    policy: RestartPolicy,
    #[serde(default = "default_limit")]
    limit: u32,
    #[serde(default = "default_initial_delay_secs")]
    initial_delay_secs: f64,
    #[serde(default = "default_factor")]
    factor: f64,
    #[serde(default = "default_max_delay_secs")]
    max_delay_secs: f64,
}

impl Default for RawRestart {
    fn default() -> Self {
        Self {
            policy: default_policy(),
            limit: default_limit(),
            initial_delay_secs: default_initial_delay_secs(),
            factor: default_factor(),
            max_delay_secs: default_max_delay_secs(),
        }
    }
}

// The defaults are documented in launch/default.toml.
fn default_ready() -> Readiness {
    Readiness::Settle
}
fn default_settle_secs() -> f64 {
    0.5
}
fn default_heartbeat_timeout_secs() -> f64 {
    2.0
}
fn default_ready_timeout_secs() -> f64 {
    10.0
}
fn default_stop_grace_secs() -> f64 {
    5.0
}
fn default_policy() -> RestartPolicy {
    RestartPolicy::OnFailure
}
fn default_limit() -> u32 {
    5
}
fn default_initial_delay_secs() -> f64 {
    0.5
}
fn default_factor() -> f64 {
    2.0
}
fn default_max_delay_secs() -> f64 {
    30.0
}
fn default_record() -> PathBuf {
    "monocatch-record".into()
}
fn default_replay() -> PathBuf {
    "monocatch-replay".into()
}

impl Launch {
    /// Reads and checks the launch file at `path`; relative binaries are looked up in
    /// `binary_dir` (the supervisor's own directory).
    pub fn load(path: &Path, binary_dir: &Path) -> Result<Self, LaunchError> {
        let text = std::fs::read_to_string(path).map_err(|reason| LaunchError::Read {
            path: path.to_owned(),
            reason,
        })?;
        Self::parse(&text, path, binary_dir)
    }

    /// Checks the launch file `text`, read from `path` (used in errors).
    pub fn parse(text: &str, path: &Path, binary_dir: &Path) -> Result<Self, LaunchError> {
        let raw: RawLaunch = toml::from_str(text).map_err(|e| LaunchError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        if raw.process.is_empty() {
            return Err(LaunchError::NoProcesses {
                path: path.to_owned(),
            });
        }
        let mut specs = Vec::with_capacity(raw.process.len());
        for process in raw.process {
            if specs.iter().any(|s: &ProcessSpec| s.name == process.name) {
                return Err(LaunchError::DuplicateName {
                    path: path.to_owned(),
                    name: process.name,
                });
            }
            specs.push(check_process(process, path, binary_dir)?);
        }
        let processes = start_order(specs, path)?;
        let stop_order = match raw.stop_order {
            Some(names) => stop_order(&names, &processes, path)?,
            None => (0..processes.len()).rev().collect(),
        };
        Ok(Self {
            processes,
            stop_order,
            tools: Tools {
                record: resolve(&raw.tools.record, binary_dir),
                replay: resolve(&raw.tools.replay, binary_dir),
            },
        })
    }
}

fn check_process(
    raw: RawProcess,
    path: &Path,
    binary_dir: &Path,
) -> Result<ProcessSpec, LaunchError> {
    let invalid = |key: &str, reason: String| LaunchError::Invalid {
        path: path.to_owned(),
        process: raw.name.clone(),
        key: key.to_owned(),
        reason,
    };
    if raw.name.trim().is_empty() {
        return Err(invalid("name", "is empty".into()));
    }
    if let Some(nice) = raw.nice
        && !(-20..=19).contains(&nice)
    {
        return Err(invalid("nice", format!("is {nice}, outside −20 … 19")));
    }
    if let Some(priority) = raw.fifo_priority
        && !(1..=99).contains(&priority)
    {
        return Err(invalid(
            "fifo_priority",
            format!("is {priority}, outside 1 … 99"),
        ));
    }
    if let Some(&cpu) = raw.cpus.iter().find(|&&cpu| cpu >= CpuSet::count()) {
        return Err(invalid(
            "cpus",
            format!("names CPU {cpu}, beyond the largest CPU set"),
        ));
    }
    if raw.env.contains_key(DOMAIN_VARIABLE) {
        return Err(invalid(
            &format!("env.{DOMAIN_VARIABLE}"),
            "is set by the supervisor from its --domain; remove it".into(),
        ));
    }
    let secs = |key: &str, value: f64| {
        if value.is_finite() && value >= 0.0 {
            Ok((value * 1e9) as u64)
        } else {
            Err(invalid(key, format!("is {value}, not a duration ≥ 0 s")))
        }
    };
    let settle_nanos = secs("settle_secs", raw.settle_secs)?;
    let heartbeat_timeout_nanos = secs("heartbeat_timeout_secs", raw.heartbeat_timeout_secs)?;
    let ready_timeout_nanos = secs("ready_timeout_secs", raw.ready_timeout_secs)?;
    // A heartbeat comes about every 0.1 s; a timeout below that would kill healthy processes.
    for (key, nanos) in [
        ("heartbeat_timeout_secs", heartbeat_timeout_nanos),
        ("ready_timeout_secs", ready_timeout_nanos),
    ] {
        if nanos < MIN_HEARTBEAT_TIMEOUT_NANOS {
            return Err(invalid(
                key,
                format!(
                    "is {} s, below {} s: heartbeats come about every 0.1 s",
                    nanos as f64 / 1e9,
                    MIN_HEARTBEAT_TIMEOUT_NANOS as f64 / 1e9
                ),
            ));
        }
    }
    let stop_grace_nanos = secs("stop_grace_secs", raw.stop_grace_secs)?;
    let initial_nanos = secs("restart.initial_delay_secs", raw.restart.initial_delay_secs)?;
    let max_nanos = secs("restart.max_delay_secs", raw.restart.max_delay_secs)?;
    let factor = raw.restart.factor;
    if !(factor.is_finite() && factor >= 1.0) {
        return Err(invalid(
            "restart.factor",
            format!("is {factor}, must be ≥ 1 so delays do not shrink"),
        ));
    }
    if max_nanos < initial_nanos {
        return Err(invalid(
            "restart.max_delay_secs",
            format!(
                "is {}, below restart.initial_delay_secs = {}",
                raw.restart.max_delay_secs, raw.restart.initial_delay_secs
            ),
        ));
    }
    let binary = resolve(&raw.binary, binary_dir);
    let binary_error = |reason| LaunchError::Binary {
        path: path.to_owned(),
        process: raw.name.clone(),
        binary: binary.clone(),
        reason,
    };
    check_executable(&binary).map_err(binary_error)?;
    Ok(ProcessSpec {
        binary,
        args: raw.args,
        cpus: raw.cpus,
        nice: raw.nice,
        fifo_priority: raw.fifo_priority,
        restart: RestartConfig {
            policy: raw.restart.policy,
            limit: raw.restart.limit,
            backoff: Backoff {
                initial_nanos,
                factor,
                max_nanos,
            },
        },
        after: raw.after,
        ready: raw.ready,
        settle_nanos,
        heartbeat_timeout_nanos,
        ready_timeout_nanos,
        stop_grace_nanos,
        env: raw.env,
        name: raw.name,
    })
}

/// Whether `binary` is an executable file; if not, why not.
pub fn check_executable(binary: &Path) -> Result<(), &'static str> {
    match std::fs::metadata(binary) {
        Err(_) => Err("does not exist"),
        Ok(meta) if !meta.is_file() || meta.permissions().mode() & 0o111 == 0 => {
            Err("is not an executable file")
        }
        Ok(_) => Ok(()),
    }
}

/// `binary` as given if absolute, otherwise in `binary_dir`.
fn resolve(binary: &Path, binary_dir: &Path) -> PathBuf {
    if binary.is_absolute() {
        binary.to_owned()
    } else {
        binary_dir.join(binary)
    }
}

/// Sorts the processes so each follows its `after` targets, keeping file order otherwise: at each
/// step the first process (in file order) whose targets are all placed goes next.
fn start_order(specs: Vec<ProcessSpec>, path: &Path) -> Result<Vec<ProcessSpec>, LaunchError> {
    let index_of = |name: &str| specs.iter().position(|s| s.name == name);
    let mut targets = Vec::with_capacity(specs.len());
    for spec in &specs {
        let mut of_spec = Vec::with_capacity(spec.after.len());
        for target in &spec.after {
            let index = index_of(target).ok_or_else(|| LaunchError::UnknownAfter {
                path: path.to_owned(),
                process: spec.name.clone(),
                target: target.clone(),
            })?;
            of_spec.push(index);
        }
        targets.push(of_spec);
    }
    let mut placed = vec![false; specs.len()];
    let mut order = Vec::with_capacity(specs.len());
    while order.len() < specs.len() {
        let next = (0..specs.len())
            .find(|&i| !placed[i] && targets[i].iter().all(|&t| placed[t]))
            .ok_or_else(|| LaunchError::Cycle {
                path: path.to_owned(),
                cycle: find_cycle(&targets, &placed)
                    .into_iter()
                    .map(|i| specs[i].name.clone())
                    .collect(),
            })?;
        placed[next] = true;
        order.push(next);
    }
    let mut specs: Vec<Option<ProcessSpec>> = specs.into_iter().map(Some).collect();
    Ok(order.into_iter().filter_map(|i| specs[i].take()).collect())
}

/// When no unplaced process has all its targets placed, every unplaced one waits for another
/// unplaced one: following those waits from any of them must come back to a process already seen.
fn find_cycle(targets: &[Vec<usize>], placed: &[bool]) -> Vec<usize> {
    let Some(start) = placed.iter().position(|&p| !p) else {
        return Vec::new();
    };
    let mut path = vec![start];
    loop {
        let current = path[path.len() - 1];
        let Some(&next) = targets[current].iter().find(|&&t| !placed[t]) else {
            return path;
        };
        if let Some(first) = path.iter().position(|&i| i == next) {
            let mut cycle = path.split_off(first);
            cycle.push(next);
            return cycle;
        }
        path.push(next);
    }
}

fn stop_order(
    names: &[String],
    processes: &[ProcessSpec],
    path: &Path,
) -> Result<Vec<usize>, LaunchError> {
    let error = |reason: String| LaunchError::StopOrder {
        path: path.to_owned(),
        reason,
    };
    let mut order = Vec::with_capacity(names.len());
    for name in names {
        let index = processes
            .iter()
            .position(|p| &p.name == name)
            .ok_or_else(|| {
                error(format!(
                    "names {name:?}, which is not a process of the file"
                ))
            })?;
        if order.contains(&index) {
            return Err(error(format!("names {name:?} twice")));
        }
        order.push(index);
    }
    if let Some(missing) = (0..processes.len()).find(|i| !order.contains(i)) {
        return Err(error(format!(
            "leaves out {:?}; it must name every process",
            processes[missing].name
        )));
    }
    Ok(order)
}
