//! The supervisor's state machine: starts the processes in order, restarts them per policy, stops
//! them in order. Driven by [`Supervisor::step`] with the current time; it reaps children without
//! blocking (`waitpid` with `WNOHANG`), so the caller loops, sleeping a little between steps.
//!
//! Readiness is, for now, "alive for `settle_secs`"; a process counts as up on its node being
//! alive and its first sample published once processes send heartbeats.

use std::process::Child;

use nix::sys::signal::Signal;

use crate::launch::{Launch, ProcessSpec};
use crate::policy::{Decision, Exit, RestartTracker};
use crate::spawn::{signal_group, spawn};

/// Where one process is in its life.
#[derive(Debug)]
enum State {
    /// Not started yet: it waits for its turn in the start order.
    Pending,
    /// Running since `started_nanos`; `ready` once it has settled.
    Running {
        child: Child,
        started_nanos: u64,
        ready: bool,
    },
    /// Ended; starts again at `restart_nanos`.
    Backoff { restart_nanos: u64 },
    /// Asked to stop with SIGTERM at `term_nanos`; SIGKILL follows after the grace period.
    Stopping {
        child: Child,
        term_nanos: u64,
        killed: bool,
    },
    /// Ended for good: its policy does not restart it, its restart limit is used up, or the
    /// supervisor stopped it. `exit` is `None` if it never ran.
    Down { exit: Option<Exit> },
}

#[derive(Debug)]
struct Slot {
    spec: ProcessSpec,
    state: State,
    tracker: RestartTracker,
}

/// Runs the processes of a launch file in one bus domain.
#[derive(Debug)]
pub struct Supervisor {
    slots: Vec<Slot>,
    stop_order: Vec<usize>,
    domain: String,
    /// The first slot in start order that has not come up yet.
    start_cursor: usize,
    /// Position in `stop_order` once stopping.
    stop_cursor: Option<usize>,
    /// Processes that failed for good, and failed starts.
    failures: u32,
}

impl Supervisor {
    /// A supervisor for `launch` in bus domain `domain`; nothing starts before the first step.
    pub fn new(launch: Launch, domain: &str) -> Self {
        let slots = launch
            .processes
            .into_iter()
            .map(|spec| Slot {
                tracker: RestartTracker::new(spec.restart),
                spec,
                state: State::Pending,
            })
            .collect();
        Self {
            slots,
            stop_order: launch.stop_order,
            domain: domain.to_owned(),
            start_cursor: 0,
            stop_cursor: None,
            failures: 0,
        }
    }

    /// Reaps exited children, then starts, restarts or stops processes as due at `now_nanos`
    /// (`CLOCK_MONOTONIC`). Call it from the thread that lives as long as the supervisor (the
    /// children's parent-death signal is tied to it).
    pub fn step(&mut self, now_nanos: u64) {
        self.reap(now_nanos);
        if self.stop_cursor.is_some() {
            self.drive_stop(now_nanos);
            return;
        }
        for index in 0..self.slots.len() {
            self.restart_if_due(index, now_nanos);
            self.mark_ready(index, now_nanos);
        }
        self.advance_start(now_nanos);
    }

    /// Begins the orderly stop: pending restarts are dropped and the processes are stopped one
    /// at a time in stop order, each with SIGTERM, then SIGKILL after its grace period. Calling it
    /// again changes nothing.
    pub fn request_stop(&mut self, now_nanos: u64) {
        if self.stop_cursor.is_none() {
            tracing::info!("stopping every process in stop order");
            self.stop_cursor = Some(0);
            self.drive_stop(now_nanos);
        }
    }

    /// Whether every process has ended for good.
    pub fn is_finished(&self) -> bool {
        self.all_down()
    }

    /// No process failed for good (gave up, or ended with a failure its policy does not
    /// restart), every start succeeded, and the start sequence completed or was stopped.
    pub fn succeeded(&self) -> bool {
        self.failures == 0
    }

    /// The pids of the running children (also their process group ids), in start order.
    pub fn pids(&self) -> Vec<(String, u32)> {
        self.slots
            .iter()
            .filter_map(|slot| match &slot.state {
                State::Running { child, .. } | State::Stopping { child, .. } => {
                    Some((slot.spec.name.clone(), child.id()))
                }
                _ => None,
            })
            .collect()
    }

    fn all_down(&self) -> bool {
        self.slots
            .iter()
            .all(|slot| matches!(slot.state, State::Down { .. }))
    }

    fn reap(&mut self, now_nanos: u64) {
        let stopping = self.stop_cursor.is_some();
        for slot in &mut self.slots {
            let (child, was_stopping) = match &mut slot.state {
                State::Running { child, .. } => (child, false),
                State::Stopping { child, .. } => (child, true),
                _ => continue,
            };
            let pid = child.id();
            let exit = match child.try_wait() {
                Ok(Some(status)) => Exit::from(status),
                Ok(None) => continue,
                Err(e) => {
                    // Only a child that is not ours fails waitpid; treat it as lost.
                    tracing::error!(process = %slot.spec.name, pid, "cannot wait for the process: {e}");
                    Exit::Code(-1)
                }
            };
            if was_stopping || stopping {
                tracing::info!(process = %slot.spec.name, pid, "stopped: {exit}");
                slot.state = State::Down { exit: Some(exit) };
                continue;
            }
            match slot.tracker.on_exit(exit, now_nanos) {
                Decision::Restart { at_nanos, attempt } => {
                    let delay_secs = at_nanos.saturating_sub(now_nanos) as f64 / 1e9;
                    tracing::warn!(
                        process = %slot.spec.name, pid, attempt, delay_secs,
                        "ended ({exit}); restarting after the back-off delay"
                    );
                    slot.state = State::Backoff {
                        restart_nanos: at_nanos,
                    };
                }
                Decision::StayDown => {
                    if exit.is_success() {
                        tracing::info!(process = %slot.spec.name, pid, "ended ({exit}); not restarted by its policy");
                    } else {
                        self.failures += 1;
                        tracing::error!(process = %slot.spec.name, pid, "failed ({exit}); not restarted by its policy");
                    }
                    slot.state = State::Down { exit: Some(exit) };
                }
                Decision::GiveUp { restarts } => {
                    self.failures += 1;
                    tracing::error!(
                        process = %slot.spec.name, pid, restarts,
                        "ended ({exit}); restart limit reached, giving up"
                    );
                    slot.state = State::Down { exit: Some(exit) };
                }
            }
        }
    }

    fn restart_if_due(&mut self, index: usize, now_nanos: u64) {
        if let State::Backoff { restart_nanos } = self.slots[index].state
            && now_nanos >= restart_nanos
        {
            self.start(index, now_nanos);
        }
    }

    fn mark_ready(&mut self, index: usize, now_nanos: u64) {
        let slot = &mut self.slots[index];
        if let State::Running {
            child,
            started_nanos,
            ready: ready @ false,
        } = &mut slot.state
            && now_nanos.saturating_sub(*started_nanos) >= slot.spec.settle_nanos
        {
            *ready = true;
            tracing::info!(process = %slot.spec.name, pid = child.id(), "ready");
        }
    }

    /// Starts the processes one at a time in start order, each once the one before is ready. One
    /// that ends for good before it is ready aborts the launch, unless it ended successfully.
    fn advance_start(&mut self, now_nanos: u64) {
        while let Some(slot) = self.slots.get(self.start_cursor) {
            match &slot.state {
                State::Pending => {
                    self.start(self.start_cursor, now_nanos);
                    return;
                }
                State::Running { ready: true, .. }
                | State::Down {
                    exit: Some(Exit::Code(0)),
                } => {
                    self.start_cursor += 1;
                }
                State::Down { .. } => {
                    tracing::error!(
                        process = %slot.spec.name,
                        "ended for good before it was ready; aborting the launch"
                    );
                    self.failures += 1;
                    self.request_stop(now_nanos);
                    return;
                }
                State::Running { .. } | State::Backoff { .. } | State::Stopping { .. } => return,
            }
        }
    }

    fn start(&mut self, index: usize, now_nanos: u64) {
        let slot = &mut self.slots[index];
        match spawn(&slot.spec, &self.domain) {
            Ok(spawned) => {
                let pid = spawned.child.id();
                tracing::info!(
                    process = %slot.spec.name, pid, restarts = slot.tracker.restarts(),
                    binary = %slot.spec.binary.display(), "started"
                );
                for refusal in &spawned.refused {
                    tracing::warn!(process = %slot.spec.name, pid, "{refusal}; running without it");
                }
                slot.state = State::Running {
                    child: spawned.child,
                    started_nanos: now_nanos,
                    ready: false,
                };
            }
            Err(e) => {
                self.failures += 1;
                tracing::error!(process = %slot.spec.name, "{e}");
                slot.state = State::Down { exit: None };
            }
        }
    }

    fn drive_stop(&mut self, now_nanos: u64) {
        let Some(mut cursor) = self.stop_cursor else {
            return;
        };
        while let Some(&index) = self.stop_order.get(cursor) {
            let slot = &mut self.slots[index];
            match std::mem::replace(&mut slot.state, State::Down { exit: None }) {
                State::Running { child, .. } => {
                    tracing::info!(process = %slot.spec.name, pid = child.id(), "sending SIGTERM");
                    send(&slot.spec.name, &child, Signal::SIGTERM);
                    slot.state = State::Stopping {
                        child,
                        term_nanos: now_nanos,
                        killed: false,
                    };
                    break;
                }
                State::Stopping {
                    child,
                    term_nanos,
                    killed,
                } => {
                    let overdue =
                        now_nanos.saturating_sub(term_nanos) >= slot.spec.stop_grace_nanos;
                    if overdue && !killed {
                        tracing::warn!(
                            process = %slot.spec.name, pid = child.id(),
                            "still running after its grace period; sending SIGKILL"
                        );
                        send(&slot.spec.name, &child, Signal::SIGKILL);
                    }
                    slot.state = State::Stopping {
                        child,
                        term_nanos,
                        killed: killed || overdue,
                    };
                    break;
                }
                // Pending, in back-off or already down: nothing runs.
                State::Down { exit } => {
                    slot.state = State::Down { exit };
                    cursor += 1;
                }
                State::Pending | State::Backoff { .. } => cursor += 1,
            }
        }
        self.stop_cursor = Some(cursor);
    }
}

fn send(process: &str, child: &Child, signal: Signal) {
    if let Err(errno) = signal_group(child, signal) {
        // ESRCH: the group is gone already; the exit is reaped on the next step.
        tracing::warn!(process, pid = child.id(), "cannot send {signal}: {errno}");
    }
}
