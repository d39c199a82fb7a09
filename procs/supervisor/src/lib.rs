//! The monocatch supervisor: starts the cell's processes from a launch file, each in its own
//! process group with its nice value, CPU set and SCHED_FIFO priority, counts a process as up
//! once its bus node is alive and its first heartbeat arrived (or once it has settled, for
//! programs without heartbeats), kills a process whose heartbeats stop, restarts the ones that
//! end per their policy with exponential back-off after removing their dead nodes' resources,
//! and stops them all in order on SIGINT or SIGTERM. It subscribes to the heartbeats and
//! publishes nothing. A control socket speaking line-delimited JSON reports the processes' state
//! and health, and restarts, swaps or stops them, starts and stops a recorder, and replaces a
//! process with a replay of a recording (`monocatch ctl`).
//!
//! ```no_run
//! use std::path::Path;
//! use supervisor::control::default_socket_path;
//! use supervisor::launch::Launch;
//! use supervisor::run::Runtime;
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let launch = Launch::load(Path::new("launch/default.toml"), Path::new("target/debug"))?;
//! let mut runtime = Runtime::open(launch, "monocatch", &default_socket_path("monocatch"))?;
//! while !runtime.is_finished() {
//!     runtime.tick(shared_types::clock::monotonic_nanos());
//!     std::thread::sleep(std::time::Duration::from_millis(20));
//! }
//! # Ok(())
//! # }
//! ```

#![warn(missing_docs)]

/// The control socket: requests, answers, the server and a client.
pub mod control;
/// One running instance of a process and what its heartbeats and CPU time say.
pub mod instance;
/// The launch file: its keys, defaults and checks.
pub mod launch;
/// The bus nodes of a domain: alive, dead, and the removal of dead ones' resources.
pub mod nodes;
/// The restart policy and its back-off, as a state machine with time as input.
pub mod policy;
/// The supervisor's loop: heartbeats and control requests in, the state machine stepped.
pub mod run;
/// Starting a child with its scheduling settings.
pub mod spawn;
/// Starting, restarting and stopping the processes of a launch file.
pub mod supervisor;
