//! Recordings of the monocatch bus, and the replay that publishes them again.
//!
//! A recording is a directory of memory-mapped segment files. Each record holds the service it
//! came from, the time the recorder received it (CLOCK_MONOTONIC, ns) and the message's bytes (a
//! frame's header followed by its pixels). The chain of record headers is the index: opening a
//! recording reads 32 bytes per record, never a payload, and then seeks to a time or to a throw
//! without reading anything else. A recorder killed mid-record leaves a torn last record, which
//! [`Recording::open`] detects, reports and cuts. In ring mode the oldest segments are deleted, so
//! a long session stays within its size. `monocatch-record` writes recordings and
//! `monocatch-replay` publishes them with their original timing, in place of the process that
//! made them.
#![warn(missing_docs)]

pub mod format;
pub mod payload;
pub mod reader;
pub mod service;
pub mod writer;

pub use format::FORMAT_VERSION;
pub use reader::{IndexEntry, OpenError, ReadError, RecordRef, Recording, Tear};
pub use service::{ServiceId, UnknownService};
pub use writer::{AppendError, CreateError, WriteSummary, Writer, WriterOptions};
