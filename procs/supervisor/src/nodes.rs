//! The bus nodes of one domain, as iceoryx2 lists them: which processes have a live node, which
//! nodes are dead (their process ended without removing them), and the removal of a dead node's
//! stale resources.
//!
//! iceoryx2 tells a dead node from a live one by the monitoring lock every node holds, which the
//! kernel releases when the process ends, however it ends.

use std::collections::BTreeSet;
use std::time::Duration;

use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::prelude::*;

/// The domain could not be used for the node listing.
#[derive(Debug, thiserror::Error)]
pub enum NodesError {
    /// The domain is not a valid iceoryx2 prefix (e.g. it holds a `/`).
    #[error("invalid bus domain {domain:?}: {reason}")]
    InvalidDomain {
        /// The domain.
        domain: String,
        /// iceoryx2's reason.
        reason: String,
    },
}

/// A dead node found by [`DomainNodes::remove_dead`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeadNode {
    /// The pid of the process that created it.
    pub pid: u32,
    /// The node's name (the process name it joined the bus with), if its details were readable.
    pub name: Option<String>,
    /// Whether its stale resources were removed now; `false` when another process is removing
    /// them already or they could not be removed.
    pub removed: bool,
}

/// The nodes of one bus domain.
#[derive(Debug)]
pub struct DomainNodes {
    config: Config,
}

/// How long removing one dead node may wait for another process that removes it at the same time
/// (a restarted process does so when it opens the bus).
const CLEANUP_WAIT: Duration = Duration::from_millis(200);

impl DomainNodes {
    /// The node listing of bus domain `domain`, with the configuration every process of the
    /// domain uses.
    pub fn new(domain: &str) -> Result<Self, NodesError> {
        // As the bus does: iceoryx2 would warn that it runs on its built-in defaults.
        set_log_level_from_env_or(LogLevel::Error);
        let mut config = Config::global_config().clone();
        config.global.prefix =
            FileName::new(domain.as_bytes()).map_err(|e| NodesError::InvalidDomain {
                domain: domain.to_owned(),
                reason: format!("{e:?}"),
            })?;
        Ok(Self { config })
    }

    /// The pids of the processes that have a live node in the domain. A listing that fails
    /// (e.g. the domain has no node yet) is empty.
    pub fn alive_pids(&self) -> BTreeSet<u32> {
        let mut pids = BTreeSet::new();
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Alive(node) = &state
                && let Some(pid) = pid_of(node)
            {
                pids.insert(pid);
            }
            CallbackProgression::Continue
        });
        pids
    }

    /// The pids of the processes whose node in the domain is dead.
    pub fn dead_pids(&self) -> BTreeSet<u32> {
        let mut pids = BTreeSet::new();
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Dead(node) = &state
                && let Some(pid) = pid_of(node)
            {
                pids.insert(pid);
            }
            CallbackProgression::Continue
        });
        pids
    }

    /// Removes the stale resources of the dead nodes created by any of `pids` (every dead node
    /// if `pids` is `None`), so that a restarted process finds its services as if the dead one
    /// had closed them.
    pub fn remove_dead(&self, pids: Option<&[u32]>) -> Vec<DeadNode> {
        let mut dead = Vec::new();
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Dead(node) = state
                && let Some(pid) = pid_of(&node)
                && pids.is_none_or(|pids| pids.contains(&pid))
            {
                let name = node
                    .details()
                    .as_ref()
                    .map(|details| details.name().to_string());
                let removed = node.blocking_remove_stale_resources(CLEANUP_WAIT).is_ok();
                dead.push(DeadNode { pid, name, removed });
            }
            CallbackProgression::Continue
        });
        dead
    }
}

fn pid_of(node: &impl NodeView) -> Option<u32> {
    let pid = node.id().pid::<ipc::Service>().ok()?.value();
    u32::try_from(pid).ok()
}
