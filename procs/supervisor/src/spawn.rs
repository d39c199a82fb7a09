//! Starting one child process with its scheduling settings, and signalling its process group.
//!
//! The child gets its own process group (so a terminal's Ctrl-C reaches only the supervisor,
//! which then stops the children in order), `PR_SET_PDEATHSIG` = SIGKILL (so it dies with the
//! supervisor, even one killed by SIGKILL), and its nice value, CPU affinity and SCHED_FIFO
//! priority — all set between `fork` and `exec`, so every thread the program creates inherits
//! them. A setting the system refuses does not stop the child: it reports the refusal to the
//! parent through a close-on-exec pipe and runs on without it.

use std::io::Read;
use std::os::fd::{AsRawFd, RawFd};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};

use core::fmt;
use nix::errno::Errno;
use nix::sched::CpuSet;
use nix::sys::signal::{Signal, killpg};
use nix::unistd::Pid;

use crate::launch::{DOMAIN_VARIABLE, ProcessSpec};

/// A scheduling setting of the launch file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Setting {
    /// `nice`.
    Nice(i32),
    /// `cpus`.
    Cpus,
    /// `fifo_priority`.
    FifoPriority(i32),
}

/// A setting the system refused for a child, which runs without it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Refusal {
    /// What was refused.
    pub setting: Setting,
    /// The system's reason.
    pub errno: Errno,
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let hint = match (self.setting, self.errno) {
            (Setting::Nice(_) | Setting::FifoPriority(_), Errno::EPERM | Errno::EACCES) => {
                " (needs CAP_SYS_NICE or a higher RLIMIT_NICE/RLIMIT_RTPRIO)"
            }
            (Setting::Cpus, Errno::EINVAL) => " (none of these CPUs is available)",
            _ => "",
        };
        match self.setting {
            Setting::Nice(nice) => write!(f, "nice {nice} refused: {}{hint}", self.errno),
            Setting::Cpus => write!(f, "CPU affinity refused: {}{hint}", self.errno),
            Setting::FifoPriority(priority) => write!(
                f,
                "SCHED_FIFO priority {priority} refused: {}{hint}",
                self.errno
            ),
        }
    }
}

/// A started child.
#[derive(Debug)]
pub struct Spawned {
    /// The child; its pid is also its process group id.
    pub child: Child,
    /// Settings it runs without.
    pub refused: Vec<Refusal>,
}

/// Starting a child failed.
#[derive(Debug, thiserror::Error)]
pub enum SpawnError {
    /// The pipe for the settings report could not be made.
    #[error("cannot create a pipe to start {process:?}: {reason}")]
    Pipe {
        /// The process.
        process: String,
        /// The reason.
        reason: std::io::Error,
    },
    /// `fork`, `exec` or the parent-death signal failed.
    #[error("cannot start {process:?} ({binary}): {reason}")]
    Start {
        /// The process.
        process: String,
        /// Its binary.
        binary: PathBuf,
        /// The reason.
        reason: std::io::Error,
    },
}

// Codes of the refusal records the child writes: one byte, then the errno as 4 bytes.
const NICE: u8 = 1;
const CPUS: u8 = 2;
const FIFO: u8 = 3;
const RECORD_BYTES: usize = 5;

/// What the child applies to itself before `exec`; plain data, so the child need not allocate.
#[derive(Clone, Copy)]
struct ChildSettings {
    parent: Pid,
    nice: Option<i32>,
    cpus: Option<CpuSet>,
    fifo_priority: Option<i32>,
    report: RawFd,
}

/// Starts `spec` in bus domain `domain` (passed as `MONOCATCH_DOMAIN`), with stdin closed and
/// stdout/stderr shared with the supervisor. Call from the thread that lives as long as the
/// supervisor: the parent-death signal fires when the thread that forked the child ends.
pub fn spawn(spec: &ProcessSpec, domain: &str) -> Result<Spawned, SpawnError> {
    let (mut report_reader, report_writer) =
        std::io::pipe().map_err(|reason| SpawnError::Pipe {
            process: spec.name.clone(),
            reason,
        })?;
    let cpus = if spec.cpus.is_empty() {
        None
    } else {
        let mut set = CpuSet::new();
        for &cpu in &spec.cpus {
            // The launch file was checked: every CPU is below CpuSet::count().
            set.set(cpu).map_err(|errno| SpawnError::Start {
                process: spec.name.clone(),
                binary: spec.binary.clone(),
                reason: errno.into(),
            })?;
        }
        Some(set)
    };
    let settings = ChildSettings {
        parent: nix::unistd::getpid(),
        nice: spec.nice,
        cpus,
        fifo_priority: spec.fifo_priority,
        report: report_writer.as_raw_fd(),
    };
    let mut command = Command::new(&spec.binary);
    command
        .args(&spec.args)
        .envs(&spec.env)
        .env(DOMAIN_VARIABLE, domain)
        .stdin(Stdio::null())
        .process_group(0);
    // SAFETY: the closure runs in the forked child before exec and only makes async-signal-safe
    // system calls (prctl, getppid, setpriority, sched_setaffinity, sched_setscheduler, write) on
    // data copied into it; it neither allocates nor takes locks.
    unsafe {
        command.pre_exec(move || apply_in_child(&settings));
    }
    let spawned = command.spawn();
    // The child's copy of the write end closed at exec (std's pipes are close-on-exec); closing
    // ours makes the read below end.
    drop(report_writer);
    let child = spawned.map_err(|reason| SpawnError::Start {
        process: spec.name.clone(),
        binary: spec.binary.clone(),
        reason,
    })?;
    let mut records = Vec::new();
    // A failed read only loses the warnings, not the child.
    let _ = report_reader.read_to_end(&mut records);
    let refused = records
        .chunks_exact(RECORD_BYTES)
        .filter_map(|record| {
            let errno = Errno::from_raw(i32::from_le_bytes([
                record[1], record[2], record[3], record[4],
            ]));
            let setting = match record[0] {
                NICE => Setting::Nice(spec.nice?),
                CPUS => Setting::Cpus,
                FIFO => Setting::FifoPriority(spec.fifo_priority?),
                _ => return None,
            };
            Some(Refusal { setting, errno })
        })
        .collect();
    Ok(Spawned { child, refused })
}

fn apply_in_child(settings: &ChildSettings) -> std::io::Result<()> {
    nix::sys::prctl::set_pdeathsig(Signal::SIGKILL)
        .map_err(|errno| std::io::Error::from_raw_os_error(errno as i32))?;
    // The supervisor may have died between fork and prctl; then nobody would stop this child.
    if nix::unistd::getppid() != settings.parent {
        return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
    }
    if let Some(nice) = settings.nice {
        // SAFETY: setpriority has no memory-safety preconditions.
        if unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice) } != 0 {
            report(settings.report, NICE, Errno::last_raw());
        }
    }
    if let Some(cpus) = &settings.cpus
        && let Err(errno) = nix::sched::sched_setaffinity(Pid::from_raw(0), cpus)
    {
        report(settings.report, CPUS, errno as i32);
    }
    if let Some(priority) = settings.fifo_priority {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: `param` is a valid sched_param for the duration of the call.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
            report(settings.report, FIFO, Errno::last_raw());
        }
    }
    Ok(())
}

fn report(fd: RawFd, code: u8, errno: i32) {
    let bytes = errno.to_le_bytes();
    let record = [code, bytes[0], bytes[1], bytes[2], bytes[3]];
    // SAFETY: `record` is valid for RECORD_BYTES bytes; write is async-signal-safe. Five bytes
    // into an empty pipe never block or write partially. A failed write only loses a warning.
    let _ = unsafe { libc::write(fd, record.as_ptr().cast(), RECORD_BYTES) };
}

/// Sends `signal` to the process group of `child` (its own pid, see [`spawn`]), reaching any
/// process it started too. Only call it before the child is reaped, while its pid is reserved.
pub fn signal_group(child: &Child, signal: Signal) -> nix::Result<()> {
    // A pid always fits an i32 on Linux.
    killpg(Pid::from_raw(child.id() as i32), signal)
}
