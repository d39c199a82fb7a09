//! What an operator asks of a running supervisor: its status, restarting a process, and swapping
//! a process for another implementation of it.

use crate::control::{ProcessStatus, Ticket};
use crate::instance::Instance;
use crate::launch::ProcessSpec;
use crate::spawn::{SpawnError, spawn};

use super::{AfterStop, State, Supervisor, Swap, is_one_argument};

/// A `restart` request was refused; nothing was changed.
#[derive(Debug, thiserror::Error)]
pub enum RestartError {
    /// No process of the launch file has this name.
    #[error("no process is named {name:?}; the processes are {}", known.join(", "))]
    UnknownProcess {
        /// The name asked for.
        name: String,
        /// The names of the launch file.
        known: Vec<String>,
    },
    /// The supervisor is stopping every process.
    #[error("the supervisor is stopping every process; nothing is restarted")]
    Stopping,
    /// The process has not been started yet: it waits for its turn in the start order.
    #[error("{name} has not been started yet; it starts in its turn")]
    NotStarted {
        /// The process.
        name: String,
    },
    /// Another restart, a swap or a replacement by a replay of the process is under way.
    #[error("{name} is being {what} already; wait until that is done")]
    Busy {
        /// The process.
        name: String,
        /// "restarted", "swapped" or "replaced".
        what: &'static str,
    },
    /// The recorder is down: its recording is finished, and a restart would continue it.
    #[error("no recording is under way; `record start` begins one")]
    NotRecording,
}

/// A `swap` request was refused; nothing was changed.
#[derive(Debug, thiserror::Error)]
pub enum SwapError {
    /// No process of the launch file has this name.
    #[error("no process is named {name:?}; the processes are {}", known.join(", "))]
    UnknownProcess {
        /// The name asked for.
        name: String,
        /// The names of the launch file.
        known: Vec<String>,
    },
    /// The supervisor is stopping every process.
    #[error("the supervisor is stopping every process; nothing is swapped")]
    Stopping,
    /// The implementation name is empty, starts with `-` or holds white space.
    #[error("--impl {implementation:?} is not an implementation name")]
    InvalidImplementation {
        /// The name given.
        implementation: String,
    },
    /// Only a running, ready process is swapped.
    #[error("{name} is {state}, not running and ready; only a running process is swapped")]
    NotRunning {
        /// The process.
        name: String,
        /// Its state, as `status` reports it.
        state: String,
    },
    /// Another swap of the process is under way.
    #[error("{name} is being swapped already; wait until that is done")]
    Busy {
        /// The process.
        name: String,
    },
    /// The recorder has no implementations.
    #[error("the recorder is not swapped; `record stop` and `record start` replace it")]
    Recorder,
    /// The replacement could not be started.
    #[error("cannot start the replacement: {0}")]
    Spawn(#[from] SpawnError),
}

/// The arguments `args` with `--impl implementation`: an existing `--impl X` or `--impl=X` is
/// replaced, otherwise the pair is appended.
pub fn with_implementation(args: &[String], implementation: &str) -> Vec<String> {
    let mut out = Vec::with_capacity(args.len() + 2);
    let mut replaced = false;
    let mut iter = args.iter();
    while let Some(arg) = iter.next() {
        if arg == "--impl" {
            // Its value follows, unless it was the last argument.
            iter.next();
            out.extend(["--impl".to_owned(), implementation.to_owned()]);
            replaced = true;
        } else if arg.starts_with("--impl=") {
            out.push(format!("--impl={implementation}"));
            replaced = true;
        } else {
            out.push(arg.clone());
        }
    }
    if !replaced {
        out.extend(["--impl".to_owned(), implementation.to_owned()]);
    }
    out
}

impl Supervisor {
    fn index_of(&self, name: &str) -> Option<usize> {
        self.slots.iter().position(|slot| slot.spec.name == name)
    }

    pub(super) fn names(&self) -> Vec<String> {
        self.slots
            .iter()
            .map(|slot| slot.spec.name.clone())
            .collect()
    }

    /// Stops process `name` (SIGTERM, SIGKILL after its grace period) and starts it again at
    /// once, without using up its policy's restarts; a process that is down or in back-off is
    /// started at once, one replaced by a replay once the replay has stopped. Answered through
    /// `ticket` when the new instance is ready.
    pub fn restart(
        &mut self,
        name: &str,
        ticket: Ticket,
        now_nanos: u64,
    ) -> Result<(), RestartError> {
        if self.stop_cursor.is_some() {
            return Err(RestartError::Stopping);
        }
        let index = self
            .index_of(name)
            .ok_or_else(|| RestartError::UnknownProcess {
                name: name.to_owned(),
                known: self.names(),
            })?;
        if index >= self.launch_slots && matches!(self.slots[index].state, State::Down { .. }) {
            return Err(RestartError::NotRecording);
        }
        let slot = &mut self.slots[index];
        if slot.ready_ticket.is_some() {
            return Err(RestartError::Busy {
                name: name.to_owned(),
                what: "restarted",
            });
        }
        match std::mem::replace(&mut slot.state, State::Pending) {
            State::Pending => Err(RestartError::NotStarted {
                name: name.to_owned(),
            }),
            State::Running {
                instance,
                swap: None,
            } => {
                tracing::info!(process = %name, pid = instance.pid(), "restart asked for");
                slot.state = State::Stopping {
                    then: AfterStop::Restart(ticket),
                };
                self.retire(index, instance, now_nanos, None);
                Ok(())
            }
            state @ State::Running { swap: Some(_), .. } => {
                slot.state = state;
                Err(RestartError::Busy {
                    name: name.to_owned(),
                    what: "swapped",
                })
            }
            state @ State::Stopping { .. } => {
                let what = match &state {
                    State::Stopping {
                        then: AfterStop::Replay(_),
                    } => "replaced",
                    _ => "restarted",
                };
                slot.state = state;
                Err(RestartError::Busy {
                    name: name.to_owned(),
                    what,
                })
            }
            State::Replaying { replay, .. } => {
                tracing::info!(process = %name, pid = replay.pid(), "restart asked for; ending the replay");
                slot.state = State::Stopping {
                    then: AfterStop::Restart(ticket),
                };
                self.retire(index, replay, now_nanos, None);
                Ok(())
            }
            State::Backoff { .. } | State::Down { .. } => {
                tracing::info!(process = %name, "restart asked for; starting it now");
                // Started on this step, not after it: the answer comes when it is ready.
                slot.state = State::Stopping {
                    then: AfterStop::Restart(ticket),
                };
                self.finish_stopping(index, now_nanos);
                Ok(())
            }
        }
    }

    /// Starts a replacement of process `name` with `--impl implementation` in its arguments,
    /// beside the running instance. Once the replacement is ready the old instance is stopped and
    /// the request answered through `ticket`; later restarts use the new arguments. A replacement
    /// that ends, or is not ready within the process's ready time-out, fails the swap and the
    /// old instance runs on.
    pub fn swap(
        &mut self,
        name: &str,
        implementation: &str,
        ticket: Ticket,
        now_nanos: u64,
    ) -> Result<(), SwapError> {
        if self.stop_cursor.is_some() {
            return Err(SwapError::Stopping);
        }
        if !is_one_argument(implementation) {
            return Err(SwapError::InvalidImplementation {
                implementation: implementation.to_owned(),
            });
        }
        let index = self
            .index_of(name)
            .ok_or_else(|| SwapError::UnknownProcess {
                name: name.to_owned(),
                known: self.names(),
            })?;
        if index >= self.launch_slots {
            return Err(SwapError::Recorder);
        }
        let state = self.state_name(index);
        let slot = &mut self.slots[index];
        let State::Running { instance, swap } = &mut slot.state else {
            return Err(SwapError::NotRunning {
                name: name.to_owned(),
                state,
            });
        };
        if swap.is_some() {
            return Err(SwapError::Busy {
                name: name.to_owned(),
            });
        }
        if !instance.ready || slot.ready_ticket.is_some() {
            return Err(SwapError::NotRunning {
                name: name.to_owned(),
                state,
            });
        }
        let spec = ProcessSpec {
            args: with_implementation(&instance.args, implementation),
            ..slot.spec.clone()
        };
        let spawned = spawn(&spec, &self.domain)?;
        let pid = spawned.child.id();
        tracing::info!(
            process = %name, pid, old_pid = instance.pid(), args = ?spec.args,
            "started a replacement for the swap"
        );
        for refusal in &spawned.refused {
            tracing::warn!(process = %name, pid, "{refusal}; running without it");
        }
        *swap = Some(Swap {
            instance: Instance::new(spawned.child, spec.args, now_nanos),
            ticket,
            implementation: implementation.to_owned(),
        });
        Ok(())
    }

    /// The replacement of slot `index` is ready: it becomes the process's instance and the old
    /// one is stopped; the swap is answered once the old one has stopped.
    pub(super) fn complete_swap(&mut self, index: usize, now_nanos: u64) {
        let slot = &mut self.slots[index];
        let State::Running {
            instance: old,
            swap,
        } = &mut slot.state
        else {
            return;
        };
        let Some(swap) = swap.take() else {
            return;
        };
        let mut new = swap.instance;
        new.ready = true;
        let (old_pid, new_pid) = (old.pid(), new.pid());
        tracing::info!(
            process = %slot.spec.name, pid = new_pid, old_pid,
            implementation = %swap.implementation, "the replacement is ready; stopping the old instance"
        );
        slot.spec.args = new.args.clone();
        let old = std::mem::replace(old, new);
        let message = format!(
            "{} now runs pid {new_pid} with --impl {}",
            slot.spec.name, swap.implementation
        );
        self.retire(index, old, now_nanos, Some((swap.ticket, message)));
    }

    pub(super) fn state_name(&self, index: usize) -> String {
        let slot = &self.slots[index];
        match &slot.state {
            State::Pending => "pending",
            State::Running { swap: Some(_), .. } => "swapping",
            State::Running { instance, .. } if instance.ready => "running",
            State::Running { .. } => "starting",
            State::Backoff { .. } => "backoff",
            State::Stopping {
                then: AfterStop::Restart(_),
            } => "restarting",
            State::Stopping {
                then: AfterStop::Replay(_),
            } => "replacing",
            State::Stopping { .. } => "stopping",
            State::Replaying { .. } => "replaying",
            State::Down { .. } => "down",
        }
        .to_owned()
    }

    /// Every process with its state and health, in start order.
    pub fn status(&self) -> Vec<ProcessStatus> {
        (0..self.slots.len())
            .map(|index| {
                let slot = &self.slots[index];
                let (instance, swap) = match &slot.state {
                    State::Running { instance, swap } => (Some(instance), swap.as_ref()),
                    State::Replaying { replay, .. } => (Some(replay), None),
                    _ => (None, None),
                };
                let beats = instance.and_then(|i| i.beats);
                ProcessStatus {
                    name: slot.spec.name.clone(),
                    pid: instance.map(Instance::pid),
                    state: self.state_name(index),
                    restarts: slot.tracker.restarts() + slot.operator_restarts,
                    args: instance.map_or_else(|| slot.spec.args.clone(), |i| i.args.clone()),
                    heartbeat_hz: beats.and_then(|b| b.heartbeat_hz()),
                    published_hz: beats.and_then(|b| b.published_hz()),
                    cpu_percent: instance.and_then(Instance::cpu_percent),
                    last_processing_ms: beats
                        .map(|b| b.last.last_processing_nanos)
                        .filter(|&nanos| nanos > 0)
                        .map(|nanos| nanos as f64 / 1e6),
                    replacement_pid: swap.map(|s| s.instance.pid()),
                    last_exit: slot.last_end.clone(),
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::with_implementation;

    fn args(words: &[&str]) -> Vec<String> {
        words.iter().map(|w| (*w).to_owned()).collect()
    }

    #[test]
    fn an_existing_impl_is_replaced_in_place_in_either_spelling() {
        assert_eq!(
            with_implementation(&args(&["--impl", "paper", "--config", "c.toml"]), "ekf"),
            args(&["--impl", "ekf", "--config", "c.toml"])
        );
        assert_eq!(
            with_implementation(&args(&["-v", "--impl=paper"]), "ekf"),
            args(&["-v", "--impl=ekf"])
        );
    }

    #[test]
    fn without_an_impl_the_pair_is_appended() {
        assert_eq!(
            with_implementation(&args(&["--config", "c.toml"]), "ekf"),
            args(&["--config", "c.toml", "--impl", "ekf"])
        );
        assert_eq!(with_implementation(&[], "ekf"), args(&["--impl", "ekf"]));
    }

    #[test]
    fn a_trailing_impl_without_a_value_gets_the_new_one() {
        assert_eq!(
            with_implementation(&args(&["--impl"]), "ekf"),
            args(&["--impl", "ekf"])
        );
    }
}
