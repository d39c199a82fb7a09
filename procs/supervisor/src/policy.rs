//! The restart policy: a pure state machine that turns exit events into restart times.
//!
//! Time is an input (`now_nanos`, `CLOCK_MONOTONIC` nanoseconds); nothing here reads a clock, so
//! the policy is tested by feeding it exits at chosen times.

use core::fmt;
use std::os::unix::process::ExitStatusExt;
use std::process::ExitStatus;

use serde::Deserialize;

/// When a process that ended is started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never: the process stays down whatever its exit.
    Never,
    /// Only when it failed: a non-zero exit code or death by a signal.
    OnFailure,
    /// Whenever it ends, even with exit code 0.
    Always,
}

/// Exponential back-off: the k-th restart (k = 0, 1, …) waits
/// `delay(k) = min(initial · factorᵏ, max)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backoff {
    /// Delay before the first restart (ns).
    pub initial_nanos: u64,
    /// Growth per restart (≥ 1).
    pub factor: f64,
    /// Upper bound of the delay (ns), ≥ `initial_nanos`.
    pub max_nanos: u64,
}

/// A process's restart policy with its limit and back-off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestartConfig {
    /// Which exits lead to a restart.
    pub policy: RestartPolicy,
    /// Restarts allowed over the process's life; the exit after the last one gives up.
    pub limit: u32,
    /// Delays between an exit and the restart.
    pub backoff: Backoff,
}

/// How a process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// It returned from `main` or called `exit` with this code.
    Code(i32),
    /// A signal with this number killed it.
    Signal(i32),
}

impl Exit {
    /// Exit code 0 is the only success.
    pub fn is_success(self) -> bool {
        self == Exit::Code(0)
    }
}

impl From<ExitStatus> for Exit {
    fn from(status: ExitStatus) -> Self {
        match (status.code(), status.signal()) {
            (Some(code), _) => Exit::Code(code),
            (None, Some(signal)) => Exit::Signal(signal),
            // Only a stopped or continued child has neither, and waiting reports neither.
            (None, None) => Exit::Code(-1),
        }
    }
}

impl fmt::Display for Exit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Exit::Code(code) => write!(f, "exit code {code}"),
            Exit::Signal(number) => match nix::sys::signal::Signal::try_from(number) {
                Ok(signal) => write!(f, "killed by {signal}"),
                Err(_) => write!(f, "killed by signal {number}"),
            },
        }
    }
}

/// What to do after an exit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// Start the process again at `at_nanos`; this is restart number `attempt` (1-based).
    Restart {
        /// When to start it (ns, same clock as `now_nanos`).
        at_nanos: u64,
        /// 1 for the first restart.
        attempt: u32,
    },
    /// The policy does not restart this exit (`never`, or `on-failure` after exit code 0).
    StayDown,
    /// The policy would restart, but the limit of restarts is used up.
    GiveUp {
        /// Restarts made before giving up.
        restarts: u32,
    },
}

/// Tracks one process's restarts and the next back-off delay.
#[derive(Debug, Clone)]
pub struct RestartTracker {
    config: RestartConfig,
    restarts: u32,
    next_delay_nanos: f64,
}

impl RestartTracker {
    /// A tracker for a process that has not restarted yet.
    pub fn new(config: RestartConfig) -> Self {
        Self {
            config,
            restarts: 0,
            next_delay_nanos: config.backoff.initial_nanos.min(config.backoff.max_nanos) as f64,
        }
    }

    /// Restarts decided so far.
    pub fn restarts(&self) -> u32 {
        self.restarts
    }

    /// Decides what follows an exit that happened at `now_nanos`.
    pub fn on_exit(&mut self, exit: Exit, now_nanos: u64) -> Decision {
        let wants_restart = match self.config.policy {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => !exit.is_success(),
            RestartPolicy::Always => true,
        };
        if !wants_restart {
            return Decision::StayDown;
        }
        if self.restarts >= self.config.limit {
            return Decision::GiveUp {
                restarts: self.restarts,
            };
        }
        // Grown by multiplication in f64, not recomputed from a power nor rounded on the way, so
        // the delays never decrease and stay within rounding of the closed form.
        let delay_nanos = self.next_delay_nanos as u64;
        self.next_delay_nanos = (self.next_delay_nanos * self.config.backoff.factor)
            .min(self.config.backoff.max_nanos as f64);
        self.restarts += 1;
        Decision::Restart {
            at_nanos: now_nanos.saturating_add(delay_nanos),
            attempt: self.restarts,
        }
    }
}
