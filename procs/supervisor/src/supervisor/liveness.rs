//! Liveness and readiness: heartbeats matched to their instances, hung and dead processes
//! killed, instances marked ready, and the stale resources of dead nodes removed.

use nix::sys::signal::Signal;
use shared_types::messages::Heartbeat;

use crate::control::Response;
use crate::instance::Instance;
use crate::launch::Readiness;
use crate::nodes::DeadNode;

use super::{SWEEP_NANOS, State, Supervisor, send};

impl Supervisor {
    /// Takes a heartbeat received at `now_nanos`: it belongs to the instance whose child sent
    /// it or whose process group its sender is in. Heartbeats of other processes (tools, a
    /// process being stopped) are ignored.
    pub fn on_heartbeat(&mut self, heartbeat: &Heartbeat, now_nanos: u64) {
        for slot in &mut self.slots {
            let State::Running { instance, swap } = &mut slot.state else {
                continue;
            };
            let instances = std::iter::once(instance).chain(swap.as_mut().map(|s| &mut s.instance));
            for instance in instances {
                if instance.owns_pid(heartbeat.pid) {
                    if instance.beats.is_none() {
                        tracing::info!(
                            process = %slot.spec.name, pid = instance.pid(),
                            sender = heartbeat.pid, "first heartbeat"
                        );
                    }
                    instance.on_heartbeat(heartbeat, now_nanos);
                    return;
                }
            }
        }
    }

    /// Removes the stale resources of the dead nodes of `instance` (its child, and the process
    /// that sent its heartbeats), logging each.
    pub(super) fn remove_dead_nodes(&self, index: usize, instance: &Instance) {
        let mut pids = vec![instance.pid()];
        pids.extend(instance.beats.map(|beats| beats.pid));
        for dead in self.nodes.remove_dead(Some(&pids)) {
            log_dead_node(&self.slots[index].spec.name, &dead);
        }
    }

    /// Hung and dead processes: a heartbeat process whose heartbeats stopped (or never came), or
    /// whose heartbeat sender's bus node is dead, is killed; its exit then goes through its
    /// restart policy. Every second the stale resources of every dead node are removed.
    pub(super) fn check_liveness(&mut self, now_nanos: u64) {
        let sweep = now_nanos.saturating_sub(self.last_sweep_nanos) >= SWEEP_NANOS;
        let dead_pids = if sweep {
            self.last_sweep_nanos = now_nanos;
            self.nodes.dead_pids()
        } else {
            Default::default()
        };
        for slot in &mut self.slots {
            let State::Running { instance, swap } = &mut slot.state else {
                continue;
            };
            let instances = std::iter::once(instance).chain(swap.as_mut().map(|s| &mut s.instance));
            for instance in instances {
                instance.sample_cpu(now_nanos);
                if instance.killed_for.is_some() {
                    continue;
                }
                let fault = match instance.beats {
                    // The child's own dead node is its exit, which reaping reports.
                    Some(beats)
                        if beats.pid != instance.pid() && dead_pids.contains(&beats.pid) =>
                    {
                        Some(format!(
                            "its heartbeat sender pid {} has a dead bus node",
                            beats.pid
                        ))
                    }
                    _ if slot.spec.ready != Readiness::Heartbeat => None,
                    None if now_nanos.saturating_sub(instance.started_nanos)
                        >= slot.spec.ready_timeout_nanos =>
                    {
                        Some(format!(
                            "hung: no heartbeat within {} s of its start",
                            slot.spec.ready_timeout_nanos as f64 / 1e9
                        ))
                    }
                    Some(beats)
                        if now_nanos.saturating_sub(beats.last_received_nanos)
                            >= slot.spec.heartbeat_timeout_nanos =>
                    {
                        Some(format!(
                            "hung: no heartbeat for {} s",
                            slot.spec.heartbeat_timeout_nanos as f64 / 1e9
                        ))
                    }
                    _ => None,
                };
                if let Some(fault) = fault {
                    tracing::error!(process = %slot.spec.name, pid = instance.pid(), "{fault}; sending SIGKILL");
                    send(&slot.spec.name, &instance.child, Signal::SIGKILL);
                    instance.killed_for = Some(fault);
                }
            }
        }
        if sweep {
            for dead in self.nodes.remove_dead(None) {
                log_dead_node("-", &dead);
            }
        }
    }

    /// Marks instances ready: settle processes after `settle_secs`; heartbeat processes once a
    /// heartbeat came and the bus node of its sender is alive. A ready replacement completes its
    /// swap.
    pub(super) fn mark_ready(&mut self, now_nanos: u64) {
        let awaiting_node = self.slots.iter().any(|slot| {
            let State::Running { instance, swap } = &slot.state else {
                return false;
            };
            slot.spec.ready == Readiness::Heartbeat
                && std::iter::once(instance)
                    .chain(swap.as_ref().map(|s| &s.instance))
                    .any(|i| !i.ready && i.beats.is_some())
        });
        let alive = if awaiting_node {
            self.nodes.alive_pids()
        } else {
            Default::default()
        };
        for index in 0..self.slots.len() {
            let slot = &mut self.slots[index];
            let spec = &slot.spec;
            let State::Running { instance, swap } = &mut slot.state else {
                continue;
            };
            let is_ready = |instance: &Instance| match spec.ready {
                Readiness::Settle => {
                    now_nanos.saturating_sub(instance.started_nanos) >= spec.settle_nanos
                }
                Readiness::Heartbeat => instance
                    .beats
                    .is_some_and(|beats| alive.contains(&beats.pid)),
            };
            if !instance.ready && instance.killed_for.is_none() && is_ready(instance) {
                instance.ready = true;
                tracing::info!(process = %spec.name, pid = instance.pid(), "ready");
                if let Some((ticket, head)) = slot.ready_ticket.take() {
                    let message = format!("{head}: pid {} is ready", instance.pid());
                    self.answers.push((ticket, Response::Done { message }));
                }
            }
            if swap
                .as_ref()
                .is_some_and(|s| s.instance.killed_for.is_none() && is_ready(&s.instance))
            {
                self.complete_swap(index, now_nanos);
            }
        }
    }
}

fn log_dead_node(process: &str, dead: &DeadNode) {
    let node = dead.name.as_deref().unwrap_or("?");
    if dead.removed {
        tracing::info!(
            process,
            pid = dead.pid,
            node,
            "removed the stale resources of a dead bus node"
        );
    } else {
        tracing::warn!(
            process,
            pid = dead.pid,
            node,
            "could not remove the stale resources of a dead bus node"
        );
    }
}
