//! The monocatch supervisor: starts the cell's processes from a launch file, each in its own
//! process group with its nice value, CPU set and SCHED_FIFO priority, restarts the ones that
//! crash per their policy with exponential back-off, and stops them all in order on SIGINT or
//! SIGTERM. It publishes and subscribes to nothing; every child gets the bus domain as
//! `MONOCATCH_DOMAIN` and removes the stale resources of dead nodes itself when it opens the bus.
//!
//! ```no_run
//! use std::path::Path;
//! use supervisor::launch::Launch;
//! use supervisor::supervisor::Supervisor;
//! # fn main() -> Result<(), supervisor::launch::LaunchError> {
//! let launch = Launch::load(Path::new("launch/default.toml"), Path::new("target/debug"))?;
//! let mut supervisor = Supervisor::new(launch, "monocatch");
//! while !supervisor.is_finished() {
//!     supervisor.step(shared_types::clock::monotonic_nanos());
//!     std::thread::sleep(std::time::Duration::from_millis(20));
//! }
//! # Ok(())
//! # }
//! ```

#![warn(missing_docs)]

/// The launch file: its keys, defaults and checks.
pub mod launch;
/// The restart policy and its back-off, as a state machine with time as input.
pub mod policy;
/// Starting a child with its scheduling settings.
pub mod spawn;
/// Starting, restarting and stopping the processes of a launch file.
pub mod supervisor;
