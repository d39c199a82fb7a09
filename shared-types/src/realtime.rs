//! Real-time set-up of a process's hot thread: pin it to a core, lock memory, take SCHED_FIFO.
//!
//! Each step that the system refuses (no privilege, no such core) is reported as a
//! [`RealtimeWarning`] and logged, and the process carries on without it: a developer's laptop
//! still runs the pipeline, and the log says plainly that latencies are then not bounded.

use nix::sched::{CpuSet, sched_setaffinity};
use nix::sys::mman::{MlockAllFlags, mlockall};
use nix::unistd::Pid;
use serde::Deserialize;
use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    set_thread_priority_and_policy, thread_native_id,
};

/// What a process asks for its hot thread.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeSettings {
    /// Pin the calling thread to this core.
    pub cpu: Option<usize>,
    /// Run the calling thread under SCHED_FIFO at this priority (1–99).
    pub fifo_priority: Option<u8>,
    /// Lock all current and future memory, so no page fault stalls the loop.
    pub lock_memory: bool,
}

/// A real-time request the system refused; the process goes on without it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RealtimeWarning {
    /// The thread could not be pinned.
    #[error("cannot pin to core {cpu}: {reason}")]
    Pin {
        /// The requested core.
        cpu: usize,
        /// Why.
        reason: String,
    },
    /// Memory could not be locked.
    #[error("cannot lock memory (mlockall): {reason}; page faults may stall the loop")]
    LockMemory {
        /// Why.
        reason: String,
    },
    /// SCHED_FIFO was refused.
    #[error(
        "cannot take SCHED_FIFO priority {priority}: {reason}; running under the normal \
         scheduler, latencies are not bounded"
    )]
    Fifo {
        /// The requested priority.
        priority: u8,
        /// Why.
        reason: String,
    },
}

/// Applies `settings` to the calling thread (and, for memory, the process), logs and returns
/// what was refused.
pub fn enter_realtime(settings: &RealtimeSettings) -> Vec<RealtimeWarning> {
    let mut warnings = Vec::new();
    if let Some(cpu) = settings.cpu {
        let mut set = CpuSet::new();
        let pinned = set
            .set(cpu)
            .and_then(|()| sched_setaffinity(Pid::from_raw(0), &set));
        if let Err(errno) = pinned {
            warnings.push(RealtimeWarning::Pin {
                cpu,
                reason: errno.desc().to_owned(),
            });
        }
    }
    if settings.lock_memory
        && let Err(errno) = mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE)
    {
        warnings.push(RealtimeWarning::LockMemory {
            reason: errno.desc().to_owned(),
        });
    }
    if let Some(priority) = settings.fifo_priority {
        let result = ThreadPriorityValue::try_from(priority)
            .map_err(|e| e.to_owned())
            .and_then(|value| {
                set_thread_priority_and_policy(
                    thread_native_id(),
                    ThreadPriority::Crossplatform(value),
                    ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
                )
                .map_err(|e| format!("{e:?}"))
            });
        if let Err(reason) = result {
            warnings.push(RealtimeWarning::Fifo { priority, reason });
        }
    }
    for warning in &warnings {
        tracing::warn!("{warning}");
    }
    warnings
}

#[cfg(test)]
mod tests {
    use super::*;
    use nix::sched::sched_getaffinity;

    #[test]
    fn pinning_restricts_the_thread_to_its_core() {
        // In a thread of its own, so the test harness's threads keep their affinity.
        std::thread::spawn(|| {
            let warnings = enter_realtime(&RealtimeSettings {
                cpu: Some(0),
                ..RealtimeSettings::default()
            });
            assert!(warnings.is_empty(), "{warnings:?}");
            let set = sched_getaffinity(Pid::from_raw(0)).unwrap();
            assert!(set.is_set(0).unwrap());
            assert!((1..CpuSet::count()).all(|cpu| !set.is_set(cpu).unwrap()));
        })
        .join()
        .unwrap();
    }

    #[test]
    fn a_core_that_does_not_exist_is_a_warning_not_a_failure() {
        let warnings = enter_realtime(&RealtimeSettings {
            cpu: Some(CpuSet::count() + 1),
            ..RealtimeSettings::default()
        });
        assert!(matches!(warnings.as_slice(), [RealtimeWarning::Pin { .. }]));
    }

    #[test]
    fn an_out_of_range_fifo_priority_is_reported() {
        std::thread::spawn(|| {
            let warnings = enter_realtime(&RealtimeSettings {
                fifo_priority: Some(200),
                ..RealtimeSettings::default()
            });
            assert!(
                matches!(
                    warnings.as_slice(),
                    [RealtimeWarning::Fifo { priority: 200, .. }]
                ),
                "{warnings:?}"
            );
        })
        .join()
        .unwrap();
    }
}
