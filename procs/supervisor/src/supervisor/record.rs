//! Recording and replay on an operator's request: a recorder started as one more process, and a
//! replay that publishes a recording in a process's place.

use std::path::{Path, PathBuf};

use crate::control::{Pace, Ticket};
use crate::instance::Instance;
use crate::launch::{ProcessSpec, Readiness, check_executable};
use crate::policy::{Backoff, Exit, RestartConfig, RestartPolicy};
use crate::spawn::spawn;

use super::{AfterStop, ReplayPlan, Slot, State, Supervisor, is_one_argument};

/// The recorder's name in `status` and in the log.
pub const RECORDER: &str = "recorder";

/// A recorder that writes no heartbeat for this long is hung (ns): generous, as a disk may stall
/// it for a while.
const RECORDER_HEARTBEAT_TIMEOUT_NANOS: u64 = 10_000_000_000;

/// A `record start` or `record stop` request was refused; nothing was changed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The supervisor is stopping every process.
    #[error("the supervisor is stopping every process; nothing is recorded")]
    Stopping,
    /// The launch file names a process `recorder`.
    #[error("the launch file names a process {RECORDER:?}, which is the recorder's name")]
    NameTaken,
    /// The directory is relative: the supervisor's working directory is not the client's.
    #[error("the recording's directory {0} is not an absolute path")]
    NotAbsolute(PathBuf),
    /// The directory holds files, and continuing a recording was not asked for.
    #[error("{0} is not empty; choose a new directory, or append to continue the recording in it")]
    NotEmpty(PathBuf),
    /// The service list is empty or holds white space or an option.
    #[error("--services {0:?} is not a comma-separated list of services")]
    InvalidServices(String),
    /// The recorder's program cannot be run.
    #[error("the recorder {binary} {reason} (the launch file's [tools] record)")]
    Tool {
        /// The program.
        binary: PathBuf,
        /// Why it cannot be run.
        reason: &'static str,
    },
    /// A recording is under way.
    #[error("a recording to {out} is under way ({state}); stop it first")]
    Recording {
        /// Its directory.
        out: String,
        /// The recorder's state.
        state: String,
    },
    /// The path exists and is not a directory.
    #[error("{0} is not a directory")]
    NotADirectory(PathBuf),
    /// `record stop` without a recording.
    #[error("no recording is under way")]
    NotRecording,
    /// The recorder is being stopped or started again already.
    #[error("the recorder is {0}; try again once that is done")]
    Busy(String),
}

/// A `replay` request was refused; nothing was changed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The supervisor is stopping every process.
    #[error("the supervisor is stopping every process; nothing is replayed")]
    Stopping,
    /// No process of the launch file has this name.
    #[error("no process is named {name:?}; the processes are {}", known.join(", "))]
    UnknownProcess {
        /// The name asked for.
        name: String,
        /// The names of the launch file.
        known: Vec<String>,
    },
    /// Only a running, ready process without a restart or swap under way is replaced.
    #[error("{name} is {state}, not running and ready; only a running process is replaced")]
    NotRunning {
        /// The process.
        name: String,
        /// Its state, as `status` reports it.
        state: String,
    },
    /// The recording's path is relative.
    #[error("the recording {0} is not an absolute path")]
    NotAbsolute(PathBuf),
    /// The recording's directory does not exist.
    #[error("the recording {0} is not a directory")]
    NotADirectory(PathBuf),
    /// The service list is empty or holds white space or an option.
    #[error("--services {0:?} is not a comma-separated list of services")]
    InvalidServices(String),
    /// The speed is not a positive number.
    #[error("--speed {0} is not a positive number")]
    InvalidSpeed(f64),
    /// The replay's program cannot be run.
    #[error("the replay {binary} {reason} (the launch file's [tools] replay)")]
    Tool {
        /// The program.
        binary: PathBuf,
        /// Why it cannot be run.
        reason: &'static str,
    },
}

fn path_arg(path: &Path) -> String {
    path.to_string_lossy().into_owned()
}

impl Supervisor {
    /// Starts the recorder, writing `services` to `out`, as process [`RECORDER`]; answered
    /// through `ticket` once it is ready (its first heartbeat: it has subscribed). It restarts
    /// on failure, continuing the recording, and stops after every other process.
    pub fn record_start(
        &mut self,
        out: &Path,
        services: &str,
        ring_mb: Option<u64>,
        append: bool,
        ticket: Ticket,
        now_nanos: u64,
    ) -> Result<(), RecordError> {
        if self.stop_cursor.is_some() {
            return Err(RecordError::Stopping);
        }
        if self.slots[..self.launch_slots]
            .iter()
            .any(|slot| slot.spec.name == RECORDER)
        {
            return Err(RecordError::NameTaken);
        }
        let recorder = self.recorder_index();
        if let Some(index) = recorder
            && !matches!(self.slots[index].state, State::Down { .. })
        {
            return Err(RecordError::Recording {
                out: self.recording_out(index),
                state: self.state_name(index),
            });
        }
        if !out.is_absolute() {
            return Err(RecordError::NotAbsolute(out.to_owned()));
        }
        if out.exists() && !out.is_dir() {
            return Err(RecordError::NotADirectory(out.to_owned()));
        }
        if !append && std::fs::read_dir(out).is_ok_and(|mut entries| entries.next().is_some()) {
            return Err(RecordError::NotEmpty(out.to_owned()));
        }
        if !is_one_argument(services) {
            return Err(RecordError::InvalidServices(services.to_owned()));
        }
        let binary = self.tools.record.clone();
        check_executable(&binary).map_err(|reason| RecordError::Tool {
            binary: binary.clone(),
            reason,
        })?;
        // `--append` always: a restarted recorder continues what its predecessor wrote, and an
        // existing recording was refused above unless appending was asked for.
        let mut args = vec![
            "--out".to_owned(),
            path_arg(out),
            "--services".to_owned(),
            services.to_owned(),
            "--append".to_owned(),
        ];
        if let Some(ring_mb) = ring_mb {
            args.extend(["--ring-mb".to_owned(), ring_mb.to_string()]);
        }
        let restart = RestartConfig {
            policy: RestartPolicy::OnFailure,
            limit: 5,
            backoff: Backoff {
                initial_nanos: 500_000_000,
                factor: 2.0,
                max_nanos: 10_000_000_000,
            },
        };
        let spec = ProcessSpec {
            name: RECORDER.to_owned(),
            binary,
            args,
            cpus: Vec::new(),
            nice: None,
            fifo_priority: None,
            restart,
            after: Vec::new(),
            ready: Readiness::Heartbeat,
            settle_nanos: 0,
            heartbeat_timeout_nanos: RECORDER_HEARTBEAT_TIMEOUT_NANOS,
            ready_timeout_nanos: RECORDER_HEARTBEAT_TIMEOUT_NANOS,
            // Finishing hundreds of megabytes of frames may take a while on a busy disk.
            stop_grace_nanos: 30_000_000_000,
            env: Default::default(),
        };
        let slot = Slot {
            ready_ticket: Some((ticket, format!("recording {services} to {}", out.display()))),
            ..Slot::new(spec)
        };
        let index = match recorder {
            Some(index) => {
                self.slots[index] = slot;
                index
            }
            None => {
                self.slots.push(slot);
                // Stopped last: the recording holds the whole orderly stop.
                self.stop_order.push(self.slots.len() - 1);
                self.slots.len() - 1
            }
        };
        tracing::info!(out = %out.display(), services, "record start asked for");
        self.start(index, now_nanos);
        Ok(())
    }

    /// Stops the recorder; answered through `ticket` once it has finished the recording.
    pub fn record_stop(&mut self, ticket: Ticket, now_nanos: u64) -> Result<(), RecordError> {
        if self.stop_cursor.is_some() {
            return Err(RecordError::Stopping);
        }
        let Some(index) = self.recorder_index() else {
            return Err(RecordError::NotRecording);
        };
        let out = self.recording_out(index);
        let state = self.state_name(index);
        let slot = &mut self.slots[index];
        match std::mem::replace(&mut slot.state, State::Pending) {
            State::Running {
                instance,
                swap: None,
            } => {
                if let Some((started, head)) = slot.ready_ticket.take() {
                    self.answer_error(started, format!("{head}: stopped before it was ready"));
                }
                self.slots[index].state = State::Stopping {
                    then: AfterStop::Down,
                };
                let message = format!("the recording to {out} is finished");
                self.retire(index, instance, now_nanos, Some((ticket, message)));
                Ok(())
            }
            State::Backoff { .. } => {
                slot.state = State::Down {
                    exit: slot.last_exit,
                };
                let message = format!(
                    "the recording to {out} is finished (its recorder was waiting to restart)"
                );
                self.answer_done(ticket, message);
                Ok(())
            }
            state @ State::Down { .. } => {
                slot.state = state;
                Err(RecordError::NotRecording)
            }
            other => {
                slot.state = other;
                Err(RecordError::Busy(state))
            }
        }
    }

    /// The recorder's slot, once one was started: the one slot beyond the launch file's.
    fn recorder_index(&self) -> Option<usize> {
        (self.slots.len() > self.launch_slots).then_some(self.launch_slots)
    }

    /// The directory the recorder of slot `index` writes to.
    fn recording_out(&self, index: usize) -> String {
        let args = &self.slots[index].spec.args;
        args.iter()
            .position(|a| a == "--out")
            .and_then(|i| args.get(i + 1))
            .cloned()
            .unwrap_or_default()
    }

    /// Replaces process `name` with a replay of `recording`: the process is stopped (SIGTERM,
    /// SIGKILL after its grace period), then the replay started with the process's scheduling
    /// and environment; answered through `ticket` once the replay runs. When the replay ends,
    /// the process is started again.
    #[expect(
        clippy::too_many_arguments,
        reason = "the fields of the operator's request, each checked here"
    )]
    pub fn replay(
        &mut self,
        name: &str,
        recording: &Path,
        services: &str,
        pace: Pace,
        throw: Option<usize>,
        ticket: Ticket,
        now_nanos: u64,
    ) -> Result<(), ReplayError> {
        if self.stop_cursor.is_some() {
            return Err(ReplayError::Stopping);
        }
        let index = self.slots[..self.launch_slots]
            .iter()
            .position(|slot| slot.spec.name == name)
            .ok_or_else(|| ReplayError::UnknownProcess {
                name: name.to_owned(),
                known: self.slots[..self.launch_slots]
                    .iter()
                    .map(|slot| slot.spec.name.clone())
                    .collect(),
            })?;
        if !recording.is_absolute() {
            return Err(ReplayError::NotAbsolute(recording.to_owned()));
        }
        if !recording.is_dir() {
            return Err(ReplayError::NotADirectory(recording.to_owned()));
        }
        if !is_one_argument(services) {
            return Err(ReplayError::InvalidServices(services.to_owned()));
        }
        let mut args = vec![
            path_arg(recording),
            "--services".to_owned(),
            services.to_owned(),
        ];
        match pace {
            Pace::Recorded { speed } if speed.is_finite() && speed > 0.0 => {
                args.extend(["--speed".to_owned(), speed.to_string()]);
            }
            Pace::Recorded { speed } => return Err(ReplayError::InvalidSpeed(speed)),
            Pace::AsSearched => args.push("--as-searched".to_owned()),
        }
        let binary = self.tools.replay.clone();
        check_executable(&binary).map_err(|reason| ReplayError::Tool {
            binary: binary.clone(),
            reason,
        })?;
        if let Some(throw) = throw {
            args.extend(["--throw".to_owned(), throw.to_string()]);
        }
        let state = self.state_name(index);
        let slot = &mut self.slots[index];
        let busy = slot.ready_ticket.is_some();
        let instance = match std::mem::replace(&mut slot.state, State::Pending) {
            State::Running {
                instance,
                swap: None,
            } if instance.ready && !busy => instance,
            other => {
                slot.state = other;
                return Err(ReplayError::NotRunning {
                    name: name.to_owned(),
                    state,
                });
            }
        };
        let spec = ProcessSpec {
            binary,
            args,
            restart: RestartConfig {
                policy: RestartPolicy::Never,
                ..slot.spec.restart
            },
            ready: Readiness::Settle,
            ..slot.spec.clone()
        };
        tracing::info!(
            process = %name, pid = instance.pid(), recording = %recording.display(),
            "replay asked for; stopping the process"
        );
        slot.state = State::Stopping {
            then: AfterStop::Replay(Box::new(ReplayPlan {
                ticket,
                spec,
                recording: recording.to_owned(),
            })),
        };
        self.retire(index, instance, now_nanos, None);
        Ok(())
    }

    /// The process of slot `index` has stopped: its replay starts in its place. A replay that
    /// cannot be started fails the request, and the process starts again.
    pub(super) fn start_replay(&mut self, index: usize, plan: ReplayPlan, now_nanos: u64) {
        let name = self.slots[index].spec.name.clone();
        match spawn(&plan.spec, &self.domain) {
            Ok(spawned) => {
                let pid = spawned.child.id();
                tracing::info!(
                    process = %name, pid, recording = %plan.recording.display(),
                    args = ?plan.spec.args, "replaying in place of the process"
                );
                for refusal in &spawned.refused {
                    tracing::warn!(process = %name, pid, "{refusal}; running without it");
                }
                self.slots[index].state = State::Replaying {
                    replay: Instance::new(spawned.child, plan.spec.args, now_nanos),
                    recording: plan.recording.clone(),
                };
                self.answer_done(
                    plan.ticket,
                    format!(
                        "{name} replaced by a replay of {}: pid {pid}",
                        plan.recording.display()
                    ),
                );
            }
            Err(e) => {
                tracing::error!(process = %name, "{e}; starting the process again");
                self.answer_error(
                    plan.ticket,
                    format!("cannot start the replay: {e}; {name} is started again"),
                );
                self.slots[index].operator_restarts += 1;
                self.start(index, now_nanos);
            }
        }
    }

    /// The replay in slot `index` ended: the process starts again, unless the supervisor is
    /// stopping every process.
    pub(super) fn on_replay_exit(&mut self, index: usize, exit: Exit, now_nanos: u64) {
        let slot = &mut self.slots[index];
        let State::Replaying { replay, recording } =
            std::mem::replace(&mut slot.state, State::Pending)
        else {
            return;
        };
        let how = format!("the replay of {} ended ({exit})", recording.display());
        if exit.is_success() {
            tracing::info!(process = %slot.spec.name, pid = replay.pid(), "{how}");
        } else {
            tracing::error!(process = %slot.spec.name, pid = replay.pid(), "{how}");
        }
        slot.last_exit = Some(exit);
        slot.last_end = Some(how);
        self.remove_dead_nodes(index, &replay);
        if self.stop_cursor.is_some() {
            self.slots[index].state = State::Down { exit: Some(exit) };
        } else {
            self.slots[index].operator_restarts += 1;
            self.start(index, now_nanos);
        }
    }
}
