//! The supervisor's state machine: starts the processes in order, watches their liveness,
//! restarts them per policy, stops them in order. Driven by
//! [`Supervisor::step`](crate::supervisor::Supervisor::step) with the current time and fed the
//! heartbeats received
//! ([`Supervisor::on_heartbeat`](crate::supervisor::Supervisor::on_heartbeat)); it reaps
//! children without blocking (`waitpid` with `WNOHANG`), so the caller loops, sleeping a little
//! between steps.
//!
//! Readiness is per process ([`Readiness`](crate::launch::Readiness)): its bus node alive and
//! its first heartbeat received, or alive for `settle_secs`. Liveness: the exit of the child, a
//! dead bus node of the process that sends its heartbeats, and — for heartbeat processes —
//! heartbeats that stop for `heartbeat_timeout_secs` (the process is hung: SIGKILL, then its
//! restart policy). Before a process is started again the stale resources of its dead nodes are
//! removed.
//!
//! Operator requests (restart, swap, stop) are answered through
//! [`Supervisor::take_answers`](crate::supervisor::Supervisor::take_answers) once they complete.

mod liveness;
mod operate;
mod record;

use std::path::PathBuf;
use std::process::Child;

pub use operate::{RestartError, SwapError, with_implementation};
pub use record::{RecordError, ReplayError};

use nix::sys::signal::Signal;

use crate::control::{Response, Ticket};
use crate::instance::Instance;
use crate::launch::{Launch, ProcessSpec, Tools};
use crate::nodes::{DomainNodes, NodesError};
use crate::policy::{Decision, Exit, RestartTracker};
use crate::spawn::{signal_group, spawn};

/// How often every dead node of the domain is looked for (ns).
const SWEEP_NANOS: u64 = 1_000_000_000;

/// A replacement instance started by a swap, not yet ready.
#[derive(Debug)]
struct Swap {
    instance: Instance,
    ticket: Ticket,
    implementation: String,
}

/// A replay that takes a process's place once its instance has stopped.
#[derive(Debug)]
struct ReplayPlan {
    ticket: Ticket,
    /// The replay, run with the process's name, scheduling and environment.
    spec: ProcessSpec,
    recording: PathBuf,
}

/// What follows when a slot's instances have stopped.
#[derive(Debug)]
enum AfterStop {
    /// It stays down (the orderly stop, or an operator's `record stop`).
    Down,
    /// It starts again at once (an operator's restart, answered through the ticket).
    Restart(Ticket),
    /// A replay runs in its place.
    Replay(Box<ReplayPlan>),
}

/// Where one process is in its life.
#[derive(Debug)]
#[expect(
    clippy::large_enum_variant,
    reason = "one per process of the launch file, moved only when the state changes"
)]
enum State {
    /// Not started yet: it waits for its turn in the start order.
    Pending,
    /// An instance runs (ready or not); a swap's replacement may run beside it.
    Running {
        instance: Instance,
        swap: Option<Swap>,
    },
    /// Ended; starts again at `restart_nanos`.
    Backoff { restart_nanos: u64 },
    /// Its instances are being stopped (they are in `retiring`).
    Stopping { then: AfterStop },
    /// A replay of `recording` publishes in its place; the process starts again when it ends.
    Replaying {
        replay: Instance,
        recording: PathBuf,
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
    /// Restarts asked for by an operator (they do not use up the policy's limit).
    operator_restarts: u32,
    /// How the latest instance ended.
    last_exit: Option<Exit>,
    /// How the latest instance ended, with the supervisor's reason if it killed it.
    last_end: Option<String>,
    /// An operator's restart or `record start`, answered when the new instance is ready with
    /// this message head (`estimator restarted`).
    ready_ticket: Option<(Ticket, String)>,
}

impl Slot {
    /// A process not started yet.
    fn new(spec: ProcessSpec) -> Self {
        Self {
            tracker: RestartTracker::new(spec.restart),
            spec,
            state: State::Pending,
            operator_restarts: 0,
            last_exit: None,
            last_end: None,
            ready_ticket: None,
        }
    }
}

/// An instance asked to stop: SIGTERM sent at `term_nanos`, SIGKILL after the grace period. Its
/// exit does not go through the restart policy.
#[derive(Debug)]
struct Retiring {
    slot: usize,
    instance: Instance,
    term_nanos: u64,
    killed: bool,
    /// Answered with `message` and the exit once it has stopped.
    answer: Option<(Ticket, String)>,
}

/// Runs the processes of a launch file in one bus domain.
#[derive(Debug)]
pub struct Supervisor {
    /// The launch file's processes, then the recorder once one was started.
    slots: Vec<Slot>,
    /// How many of `slots` are the launch file's: those the start sequence starts.
    launch_slots: usize,
    tools: Tools,
    stop_order: Vec<usize>,
    domain: String,
    nodes: DomainNodes,
    retiring: Vec<Retiring>,
    /// The first slot in start order that has not come up yet.
    start_cursor: usize,
    /// Position in `stop_order` once stopping.
    stop_cursor: Option<usize>,
    /// Processes that failed for good, and failed starts.
    failures: u32,
    answers: Vec<(Ticket, Response)>,
    /// `stop` requests, answered once every process has stopped.
    stop_tickets: Vec<Ticket>,
    last_sweep_nanos: u64,
}

impl Supervisor {
    /// A supervisor for `launch` in bus domain `domain`; nothing starts before the first step.
    pub fn new(launch: Launch, domain: &str) -> Result<Self, NodesError> {
        let slots: Vec<Slot> = launch.processes.into_iter().map(Slot::new).collect();
        Ok(Self {
            launch_slots: slots.len(),
            slots,
            tools: launch.tools,
            stop_order: launch.stop_order,
            nodes: DomainNodes::new(domain)?,
            domain: domain.to_owned(),
            retiring: Vec::new(),
            start_cursor: 0,
            stop_cursor: None,
            failures: 0,
            answers: Vec::new(),
            stop_tickets: Vec::new(),
            last_sweep_nanos: 0,
        })
    }

    /// Reaps exited children, then starts, restarts, kills or stops processes as due at
    /// `now_nanos` (`CLOCK_MONOTONIC`). Call it from the thread that lives as long as the
    /// supervisor (the children's parent-death signal is tied to it).
    pub fn step(&mut self, now_nanos: u64) {
        self.reap(now_nanos);
        self.drive_retiring(now_nanos);
        if self.stop_cursor.is_some() {
            self.drive_stop(now_nanos);
        } else {
            self.check_liveness(now_nanos);
            for index in 0..self.slots.len() {
                self.restart_if_due(index, now_nanos);
                self.finish_stopping(index, now_nanos);
            }
            self.mark_ready(now_nanos);
            self.advance_start(now_nanos);
        }
        if self.is_finished() {
            for ticket in std::mem::take(&mut self.stop_tickets) {
                self.answers.push((
                    ticket,
                    Response::Done {
                        message: "every process has stopped".into(),
                    },
                ));
            }
        }
    }

    /// Begins the orderly stop: pending restarts are dropped, operator requests under way are
    /// answered with an error, and the processes are stopped one at a time in stop order, each
    /// with SIGTERM, then SIGKILL after its grace period. Calling it again changes nothing.
    pub fn request_stop(&mut self, now_nanos: u64) {
        if self.stop_cursor.is_some() {
            return;
        }
        tracing::info!("stopping every process in stop order");
        self.stop_cursor = Some(0);
        let refusal = "the supervisor is stopping every process";
        for index in 0..self.slots.len() {
            let slot = &mut self.slots[index];
            let mut abandoned: Vec<(Ticket, &str)> = Vec::new();
            if let Some((ticket, _)) = slot.ready_ticket.take() {
                let what = if index < self.launch_slots {
                    "restart"
                } else {
                    "record start"
                };
                abandoned.push((ticket, what));
            }
            let mut replacement = None;
            match &mut slot.state {
                State::Stopping { then } => match std::mem::replace(then, AfterStop::Down) {
                    AfterStop::Restart(ticket) => abandoned.push((ticket, "restart")),
                    AfterStop::Replay(plan) => abandoned.push((plan.ticket, "replay")),
                    AfterStop::Down => {}
                },
                State::Running { swap, .. } => {
                    if let Some(swap) = swap.take() {
                        abandoned.push((swap.ticket, "swap"));
                        replacement = Some(swap.instance);
                    }
                }
                _ => {}
            }
            if let Some(replacement) = replacement {
                self.retire(index, replacement, now_nanos, None);
            }
            for (ticket, what) in abandoned {
                self.answer_error(ticket, format!("{refusal}; the {what} was abandoned"));
            }
        }
        self.drive_stop(now_nanos);
    }

    /// Like [`request_stop`](Self::request_stop), for an operator's `stop`, answered through
    /// `ticket` once every process has stopped.
    pub fn request_stop_for(&mut self, ticket: Ticket, now_nanos: u64) {
        self.stop_tickets.push(ticket);
        self.request_stop(now_nanos);
    }

    /// Whether every process has ended for good.
    pub fn is_finished(&self) -> bool {
        self.retiring.is_empty()
            && self
                .slots
                .iter()
                .all(|slot| matches!(slot.state, State::Down { .. }))
    }

    /// No process failed for good (gave up, or ended with a failure its policy does not
    /// restart), every start succeeded, and the start sequence completed or was stopped.
    pub fn succeeded(&self) -> bool {
        self.failures == 0
    }

    /// The pids of the running children (also their process group ids): current instances (or
    /// the replays in their place) in start order, then swap replacements, then instances being
    /// stopped.
    pub fn pids(&self) -> Vec<(String, u32)> {
        let mut pids: Vec<(String, u32)> = Vec::new();
        for slot in &self.slots {
            match &slot.state {
                State::Running { instance, .. }
                | State::Replaying {
                    replay: instance, ..
                } => pids.push((slot.spec.name.clone(), instance.pid())),
                _ => {}
            }
        }
        for slot in &self.slots {
            if let State::Running {
                swap: Some(swap), ..
            } = &slot.state
            {
                pids.push((slot.spec.name.clone(), swap.instance.pid()));
            }
        }
        for retiring in &self.retiring {
            let name = self.slots[retiring.slot].spec.name.clone();
            pids.push((name, retiring.instance.pid()));
        }
        pids
    }

    /// The answers to operator requests completed since the last call.
    pub fn take_answers(&mut self) -> Vec<(Ticket, Response)> {
        std::mem::take(&mut self.answers)
    }

    fn answer_error(&mut self, ticket: Ticket, error: String) {
        self.answers.push((ticket, Response::Error { error }));
    }

    fn answer_done(&mut self, ticket: Ticket, message: String) {
        self.answers.push((ticket, Response::Done { message }));
    }

    fn reap(&mut self, now_nanos: u64) {
        let stopping = self.stop_cursor.is_some();
        for index in 0..self.slots.len() {
            let slot = &mut self.slots[index];
            if let State::Running {
                swap: Some(swap), ..
            } = &mut slot.state
                && let Some(exit) = try_reap(&slot.spec.name, &mut swap.instance.child)
            {
                self.on_replacement_exit(index, exit);
            }
            let slot = &mut self.slots[index];
            if let State::Replaying { replay, .. } = &mut slot.state
                && let Some(exit) = try_reap(&slot.spec.name, &mut replay.child)
            {
                self.on_replay_exit(index, exit, now_nanos);
                continue;
            }
            let slot = &mut self.slots[index];
            let State::Running { instance, .. } = &mut slot.state else {
                continue;
            };
            let Some(exit) = try_reap(&slot.spec.name, &mut instance.child) else {
                continue;
            };
            let State::Running { instance, swap } =
                std::mem::replace(&mut slot.state, State::Pending)
            else {
                continue;
            };
            self.remove_dead_nodes(index, &instance);
            let name = self.slots[index].spec.name.clone();
            let pid = instance.pid();
            let how = describe(&instance, exit);
            self.slots[index].last_exit = Some(exit);
            self.slots[index].last_end = Some(how.clone());
            if let Some(swap) = swap {
                let ticket = swap.ticket;
                self.retire(index, swap.instance, now_nanos, None);
                self.answer_error(
                    ticket,
                    format!(
                        "{name} (pid {pid}) {how} during the swap; the replacement was stopped"
                    ),
                );
            }
            if let Some((ticket, head)) = self.slots[index].ready_ticket.take() {
                self.answer_error(
                    ticket,
                    format!("{head}, but pid {pid} {how} before it was ready"),
                );
            }
            // A recorder that ends before it records (its directory unusable, say) failed the
            // operator's request, which was answered above: it is not retried.
            let unstarted_recorder = index >= self.launch_slots && !instance.ready;
            if stopping || unstarted_recorder {
                tracing::info!(process = %name, pid, "stopped: {how}");
                self.slots[index].state = State::Down { exit: Some(exit) };
                continue;
            }
            let slot = &mut self.slots[index];
            slot.state = match slot.tracker.on_exit(exit, now_nanos) {
                Decision::Restart { at_nanos, attempt } => {
                    let delay_secs = at_nanos.saturating_sub(now_nanos) as f64 / 1e9;
                    tracing::warn!(
                        process = %name, pid, attempt, delay_secs,
                        "{how}; restarting after the back-off delay"
                    );
                    State::Backoff {
                        restart_nanos: at_nanos,
                    }
                }
                Decision::StayDown => {
                    if exit.is_success() {
                        tracing::info!(process = %name, pid, "{how}; not restarted by its policy");
                    } else {
                        self.failures += 1;
                        tracing::error!(process = %name, pid, "failed: {how}; not restarted by its policy");
                    }
                    State::Down { exit: Some(exit) }
                }
                Decision::GiveUp { restarts } => {
                    self.failures += 1;
                    tracing::error!(
                        process = %name, pid, restarts,
                        "{how}; restart limit reached, giving up"
                    );
                    State::Down { exit: Some(exit) }
                }
            };
        }
        let mut index = 0;
        while index < self.retiring.len() {
            let retiring = &mut self.retiring[index];
            let slot = retiring.slot;
            let Some(exit) = try_reap(&self.slots[slot].spec.name, &mut retiring.instance.child)
            else {
                index += 1;
                continue;
            };
            let retiring = self.retiring.swap_remove(index);
            let pid = retiring.instance.pid();
            tracing::info!(process = %self.slots[slot].spec.name, pid, "stopped: {exit}");
            self.remove_dead_nodes(slot, &retiring.instance);
            self.slots[slot].last_exit = Some(exit);
            self.slots[slot].last_end = Some(format!("stopped ({exit})"));
            if let Some((ticket, message)) = retiring.answer {
                self.answer_done(ticket, format!("{message}; pid {pid} stopped ({exit})"));
            }
        }
    }

    /// The replacement of a swap ended before it was ready: the swap failed, the old instance
    /// runs on.
    fn on_replacement_exit(&mut self, index: usize, exit: Exit) {
        let State::Running { instance, swap } = &mut self.slots[index].state else {
            return;
        };
        let Some(swap) = swap.take() else {
            return;
        };
        let old_pid = instance.pid();
        let name = self.slots[index].spec.name.clone();
        let how = describe(&swap.instance, exit);
        tracing::error!(
            process = %name, pid = swap.instance.pid(), implementation = %swap.implementation,
            "the replacement {how} before it was ready; the swap failed"
        );
        self.remove_dead_nodes(index, &swap.instance);
        self.answer_error(
            swap.ticket,
            format!(
                "the replacement of {name} with --impl {} (pid {}) {how} before it was ready; \
                 {name} still runs pid {old_pid}, unchanged",
                swap.implementation,
                swap.instance.pid()
            ),
        );
    }

    fn restart_if_due(&mut self, index: usize, now_nanos: u64) {
        if let State::Backoff { restart_nanos } = self.slots[index].state
            && now_nanos >= restart_nanos
        {
            self.start(index, now_nanos);
        }
    }

    /// A slot whose instances have all stopped goes on as its operator asked: it starts again
    /// after a restart, a replay takes its place, or it stays down.
    fn finish_stopping(&mut self, index: usize, now_nanos: u64) {
        if !matches!(self.slots[index].state, State::Stopping { .. })
            || self.retiring.iter().any(|r| r.slot == index)
        {
            return;
        }
        let slot = &mut self.slots[index];
        let State::Stopping { then } = std::mem::replace(&mut slot.state, State::Pending) else {
            return;
        };
        match then {
            AfterStop::Restart(ticket) => {
                slot.ready_ticket = Some((ticket, format!("{} restarted", slot.spec.name)));
                slot.operator_restarts += 1;
                self.start(index, now_nanos);
            }
            AfterStop::Replay(plan) => self.start_replay(index, *plan, now_nanos),
            AfterStop::Down => {
                slot.state = State::Down {
                    exit: slot.last_exit,
                };
            }
        }
    }

    /// Starts the processes one at a time in start order, each once the one before is ready. One
    /// that ends for good before it is ready aborts the launch, unless it ended successfully.
    fn advance_start(&mut self, now_nanos: u64) {
        while let Some(slot) = self.slots[..self.launch_slots].get(self.start_cursor) {
            match &slot.state {
                State::Pending => {
                    self.start(self.start_cursor, now_nanos);
                    return;
                }
                State::Running { instance, .. } if instance.ready => {
                    self.start_cursor += 1;
                }
                State::Down {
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
                State::Running { .. }
                | State::Backoff { .. }
                | State::Stopping { .. }
                | State::Replaying { .. } => return,
            }
        }
    }

    fn start(&mut self, index: usize, now_nanos: u64) {
        let slot = &mut self.slots[index];
        match spawn(&slot.spec, &self.domain) {
            Ok(spawned) => {
                let pid = spawned.child.id();
                tracing::info!(
                    process = %slot.spec.name, pid,
                    restarts = slot.tracker.restarts() + slot.operator_restarts,
                    binary = %slot.spec.binary.display(), args = ?slot.spec.args, "started"
                );
                for refusal in &spawned.refused {
                    tracing::warn!(process = %slot.spec.name, pid, "{refusal}; running without it");
                }
                slot.state = State::Running {
                    instance: Instance::new(spawned.child, slot.spec.args.clone(), now_nanos),
                    swap: None,
                };
            }
            Err(e) => {
                self.failures += 1;
                tracing::error!(process = %slot.spec.name, "{e}");
                slot.state = State::Down { exit: None };
                if let Some((ticket, _)) = slot.ready_ticket.take() {
                    self.answers.push((
                        ticket,
                        Response::Error {
                            error: e.to_string(),
                        },
                    ));
                }
            }
        }
    }

    /// Sends SIGTERM to `instance` of slot `index` and keeps it until it has stopped; `answer`
    /// is completed then.
    fn retire(
        &mut self,
        index: usize,
        instance: Instance,
        now_nanos: u64,
        answer: Option<(Ticket, String)>,
    ) {
        let name = &self.slots[index].spec.name;
        tracing::info!(process = %name, pid = instance.pid(), "sending SIGTERM");
        send(name, &instance.child, Signal::SIGTERM);
        self.retiring.push(Retiring {
            slot: index,
            instance,
            term_nanos: now_nanos,
            killed: false,
            answer,
        });
    }

    /// SIGKILL for the instances still running after their grace period.
    fn drive_retiring(&mut self, now_nanos: u64) {
        for retiring in &mut self.retiring {
            let spec = &self.slots[retiring.slot].spec;
            if !retiring.killed
                && now_nanos.saturating_sub(retiring.term_nanos) >= spec.stop_grace_nanos
            {
                tracing::warn!(
                    process = %spec.name, pid = retiring.instance.pid(),
                    "still running after its grace period; sending SIGKILL"
                );
                send(&spec.name, &retiring.instance.child, Signal::SIGKILL);
                retiring.killed = true;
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
                State::Running { instance, swap } => {
                    slot.state = State::Stopping {
                        then: AfterStop::Down,
                    };
                    self.retire(index, instance, now_nanos, None);
                    if let Some(swap) = swap {
                        self.retire(index, swap.instance, now_nanos, None);
                    }
                    break;
                }
                State::Replaying { replay, .. } => {
                    slot.state = State::Stopping {
                        then: AfterStop::Down,
                    };
                    self.retire(index, replay, now_nanos, None);
                    break;
                }
                State::Stopping { .. } => {
                    if self.retiring.iter().any(|r| r.slot == index) {
                        slot.state = State::Stopping {
                            then: AfterStop::Down,
                        };
                        break;
                    }
                    slot.state = State::Down {
                        exit: slot.last_exit,
                    };
                    cursor += 1;
                }
                // In back-off or already down: nothing runs.
                State::Down { exit } => {
                    slot.state = State::Down { exit };
                    cursor += 1;
                }
                State::Backoff { .. } => {
                    slot.state = State::Down {
                        exit: slot.last_exit,
                    };
                    cursor += 1;
                }
                State::Pending => cursor += 1,
            }
        }
        self.stop_cursor = Some(cursor);
    }
}

/// Whether an operator's value (an implementation, a service list) can be passed on as one
/// argument: not empty, not an option, no white space.
fn is_one_argument(value: &str) -> bool {
    !value.is_empty() && !value.starts_with('-') && !value.chars().any(char::is_whitespace)
}

/// The exit of `child`, if it has ended; never blocks.
fn try_reap(process: &str, child: &mut Child) -> Option<Exit> {
    match child.try_wait() {
        Ok(Some(status)) => Some(Exit::from(status)),
        Ok(None) => None,
        Err(e) => {
            // Only a child that is not ours fails waitpid; treat it as lost.
            tracing::error!(
                process,
                pid = child.id(),
                "cannot wait for the process: {e}"
            );
            Some(Exit::Code(-1))
        }
    }
}

/// How an instance ended, with the supervisor's reason if it killed it.
fn describe(instance: &Instance, exit: Exit) -> String {
    match &instance.killed_for {
        Some(reason) => format!("was killed ({reason}): {exit}"),
        None => format!("ended ({exit})"),
    }
}

fn send(process: &str, child: &Child, signal: Signal) {
    if let Err(errno) = signal_group(child, signal) {
        // ESRCH: the group is gone already; the exit is reaped on the next step.
        tracing::warn!(process, pid = child.id(), "cannot send {signal}: {errno}");
    }
}
