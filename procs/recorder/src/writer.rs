//! Writes a recording: records appended to memory-mapped segments sized in advance.
//!
//! Each record is copied into the mapping, header first, so a writer killed at any instant
//! leaves every earlier record intact and at most the one in flight torn; the kernel keeps the
//! mapped pages of a killed process and writes them to the file. [`Writer::finish`] cuts the
//! last segment to its records. [`Writer::resume`] continues a recording after its recorder was
//! restarted: the earlier segments are repaired and never written again, and new records go to
//! segments after them.

use std::collections::VecDeque;
use std::fs::{File, OpenOptions};
use std::path::{Path, PathBuf};
use std::sync::atomic::{Ordering, compiler_fence};

use memmap2::MmapMut;
use shared_types::messages::{CellEvent, Detection, ThrowOutcome};

use crate::ServiceId;
use crate::format::{
    Checksum, FLAG_THROW_START, FORMAT_VERSION, RECORD_HEADER_BYTES, RecordHeader,
    SEGMENT_HEADER_BYTES, SegmentHeader, padded, segment_file_name, segment_number,
};
use crate::payload::decode_message;
use crate::reader::{OpenError, Recording, Tear, segment_paths};

/// How a recording is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriterOptions {
    /// Bytes of one segment file, header included; the largest record must fit in one.
    pub segment_bytes: u64,
    /// Ring mode: the most bytes the recording's segments may occupy together; the oldest
    /// segments are deleted to stay within it. `None` keeps everything.
    pub ring_bytes: Option<u64>,
}

impl Default for WriterOptions {
    /// 64 MiB segments (some 350 frames of 512 × 368), no ring.
    fn default() -> Self {
        Self {
            segment_bytes: 64 << 20,
            ring_bytes: None,
        }
    }
}

/// Why a recording could not be created.
#[derive(Debug, thiserror::Error)]
pub enum CreateError {
    /// The directory already holds a recording; a recording is never overwritten.
    #[error("{0} already holds a recording")]
    Exists(PathBuf),
    /// A segment too small for any record.
    #[error("segment size {0} bytes is too small (at least 4096)")]
    SegmentTooSmall(u64),
    /// A ring that cannot hold two segments.
    #[error("ring size {ring_bytes} bytes holds fewer than two segments of {segment_bytes} bytes")]
    RingTooSmall {
        /// The ring size.
        ring_bytes: u64,
        /// The segment size.
        segment_bytes: u64,
    },
    /// The recording to continue cannot be read or repaired.
    #[error("cannot continue the recording in {path}: {source}")]
    Unreadable {
        /// The directory.
        path: PathBuf,
        /// Why it cannot be opened.
        source: OpenError,
    },
    /// The file system refused.
    #[error("cannot create the recording in {path}: {source}")]
    Io {
        /// The directory or file.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
}

/// Why a record could not be appended.
#[derive(Debug, thiserror::Error)]
pub enum AppendError {
    /// The record does not fit in an empty segment.
    #[error(
        "a {service} record of {payload_bytes} bytes does not fit in a segment of {segment_bytes} bytes"
    )]
    TooLarge {
        /// Its service.
        service: &'static str,
        /// Its payload size.
        payload_bytes: usize,
        /// The segment size.
        segment_bytes: u64,
    },
    /// The file system refused a new segment or the deletion of an old one.
    #[error("cannot write segment {path}: {source}")]
    Io {
        /// The segment file.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
}

/// What a finished recording holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WriteSummary {
    /// Records written (including those of segments a ring dropped).
    pub records: u64,
    /// Payload bytes written.
    pub payload_bytes: u64,
    /// Segments deleted by ring mode.
    pub dropped_segments: u64,
}

#[derive(Debug)]
struct Segment {
    path: PathBuf,
    file: File,
    map: MmapMut,
    offset: usize,
}

/// Appends records to a recording of its own making (new, or continued by [`Writer::resume`]).
#[derive(Debug)]
pub struct Writer {
    dir: PathBuf,
    options: WriterOptions,
    current: Option<Segment>,
    next_number: u64,
    /// Older segments still on disk and their sizes, oldest first.
    older: VecDeque<(PathBuf, u64)>,
    ball_seen: bool,
    summary: WriteSummary,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> AppendError + '_ {
    move |source| AppendError::Io {
        path: path.to_owned(),
        source,
    }
}

impl Writer {
    /// Creates a recording in directory `dir` (made if missing, and refused if it already holds
    /// segments).
    pub fn create(dir: &Path, options: WriterOptions) -> Result<Self, CreateError> {
        let failed = |source| CreateError::Io {
            path: dir.to_owned(),
            source,
        };
        if options.segment_bytes < 4096 {
            return Err(CreateError::SegmentTooSmall(options.segment_bytes));
        }
        if let Some(ring_bytes) = options.ring_bytes
            && ring_bytes < 2 * options.segment_bytes
        {
            return Err(CreateError::RingTooSmall {
                ring_bytes,
                segment_bytes: options.segment_bytes,
            });
        }
        std::fs::create_dir_all(dir).map_err(failed)?;
        for entry in std::fs::read_dir(dir).map_err(failed)? {
            let entry = entry.map_err(failed)?;
            if entry
                .file_name()
                .to_str()
                .and_then(segment_number)
                .is_some()
            {
                return Err(CreateError::Exists(dir.to_owned()));
            }
        }
        Ok(Self::empty(dir, options))
    }

    /// A writer of `dir` that has written nothing yet.
    fn empty(dir: &Path, options: WriterOptions) -> Self {
        Self {
            dir: dir.to_owned(),
            options,
            current: None,
            next_number: 0,
            older: VecDeque::new(),
            ball_seen: false,
            summary: WriteSummary::default(),
        }
    }

    /// Continues the recording in `dir`, as a recorder restarted in place does: its torn last
    /// record and the unused tail a killed recorder leaves are cut (the tears are returned, to
    /// be reported), and new records go to new segments numbered after its last, which count
    /// towards the ring. A directory without a recording gets a new one, as with
    /// [`create`](Self::create).
    pub fn resume(dir: &Path, options: WriterOptions) -> Result<(Self, Vec<Tear>), CreateError> {
        let mut writer = match Self::create(dir, options) {
            Ok(writer) => return Ok((writer, Vec::new())),
            Err(CreateError::Exists(_)) => Self::empty(dir, options),
            Err(error) => return Err(error),
        };
        let unreadable = |source| CreateError::Unreadable {
            path: dir.to_owned(),
            source,
        };
        let (recording, tears) = Recording::repair(dir).map_err(unreadable)?;
        // The segments are only listed and measured from here on, never mapped again.
        drop(recording);
        for (number, path) in segment_paths(dir).map_err(unreadable)? {
            let bytes = std::fs::metadata(&path)
                .map_err(|source| CreateError::Io {
                    path: path.clone(),
                    source,
                })?
                .len();
            writer.next_number = number + 1;
            writer.older.push_back((path, bytes));
        }
        Ok((writer, tears))
    }

    /// Bytes the recording's segment files occupy now.
    pub fn bytes_on_disk(&self) -> u64 {
        self.older.iter().map(|(_, bytes)| bytes).sum::<u64>()
            + self
                .current
                .as_ref()
                .map_or(0, |_| self.options.segment_bytes)
    }

    /// Counts so far.
    pub fn summary(&self) -> WriteSummary {
        self.summary
    }

    /// Whether this record starts a throw: a cell event announcing a release, or the first
    /// detection with a ball after detections without one.
    fn throw_start(&mut self, service: ServiceId, payload: &[u8]) -> bool {
        match service {
            ServiceId::CellEvents => decode_message::<CellEvent>(payload)
                .is_ok_and(|event| event.outcome == ThrowOutcome::Released as u32),
            ServiceId::Detections => {
                let Ok(detection) = decode_message::<Detection>(payload) else {
                    return false;
                };
                let has_ball = detection.circle_count > 0;
                let starts = has_ball && !self.ball_seen;
                self.ball_seen = has_ball;
                starts
            }
            _ => false,
        }
    }

    /// Appends one record: `service`, the time it was received and its payload, given in parts
    /// that are stored one after the other (a frame's header, then its pixels).
    pub fn append(
        &mut self,
        service: ServiceId,
        stamp_nanos: u64,
        parts: &[&[u8]],
    ) -> Result<(), AppendError> {
        let payload_len: usize = parts.iter().map(|p| p.len()).sum();
        let record_bytes = RECORD_HEADER_BYTES + padded(payload_len);
        let capacity = self.options.segment_bytes as usize - SEGMENT_HEADER_BYTES;
        if record_bytes > capacity || payload_len > u32::MAX as usize {
            return Err(AppendError::TooLarge {
                service: service.name(),
                payload_bytes: payload_len,
                segment_bytes: self.options.segment_bytes,
            });
        }
        let flags = if parts.len() == 1 && self.throw_start(service, parts[0]) {
            FLAG_THROW_START
        } else {
            0
        };
        let mut sum = Checksum::new();
        for part in parts {
            sum.update(part);
        }
        let header = RecordHeader {
            service: service as u16,
            flags,
            payload_len: payload_len as u32,
            stamp_nanos,
            payload_checksum: sum.finish(),
        };
        let segment = match self.current.take() {
            Some(segment) if segment.offset + record_bytes <= segment.map.len() => {
                self.current.insert(segment)
            }
            other => {
                self.current = other;
                self.start_segment(stamp_nanos)?
            }
        };
        let at = segment.offset;
        segment.map[at..at + RECORD_HEADER_BYTES].copy_from_slice(&header.encode());
        // Header before payload, so a record cut by a kill is recognised by its header.
        compiler_fence(Ordering::SeqCst);
        let mut cursor = at + RECORD_HEADER_BYTES;
        for part in parts {
            segment.map[cursor..cursor + part.len()].copy_from_slice(part);
            cursor += part.len();
        }
        segment.offset = at + record_bytes;
        self.summary.records += 1;
        self.summary.payload_bytes += payload_len as u64;
        Ok(())
    }

    /// Closes the segment being written. A full one only has its write-back started: waiting
    /// for 64 MiB to reach the disk would stall the recording for longer than the subscribers'
    /// buffers last, and a killed recorder's writes are in the page cache anyway. The last
    /// one, at `finish`, is waited for.
    fn close_current(&mut self, wait_for_disk: bool) -> Result<(), AppendError> {
        if let Some(segment) = self.current.take() {
            if wait_for_disk {
                segment.map.flush()
            } else {
                segment.map.flush_async()
            }
            .map_err(io(&segment.path))?;
            drop(segment.map);
            segment
                .file
                .set_len(segment.offset as u64)
                .map_err(io(&segment.path))?;
            self.older.push_back((segment.path, segment.offset as u64));
        }
        Ok(())
    }

    fn start_segment(&mut self, now_nanos: u64) -> Result<&mut Segment, AppendError> {
        self.close_current(false)?;
        if let Some(ring_bytes) = self.options.ring_bytes {
            while self.bytes_on_disk() + self.options.segment_bytes > ring_bytes {
                let Some((path, _)) = self.older.pop_front() else {
                    break;
                };
                std::fs::remove_file(&path).map_err(io(&path))?;
                self.summary.dropped_segments += 1;
            }
        }
        let number = self.next_number;
        let path = self.dir.join(segment_file_name(number));
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(io(&path))?;
        file.set_len(self.options.segment_bytes)
            .map_err(io(&path))?;
        // SAFETY: the file was created here and is written only through this mapping; a reader
        // that maps it concurrently only reads.
        let mut map = unsafe { MmapMut::map_mut(&file) }.map_err(io(&path))?;
        let header = SegmentHeader {
            version: FORMAT_VERSION,
            number,
            started_nanos: now_nanos,
        };
        map[..SEGMENT_HEADER_BYTES].copy_from_slice(&header.encode());
        self.next_number += 1;
        Ok(self.current.insert(Segment {
            path,
            file,
            map,
            offset: SEGMENT_HEADER_BYTES,
        }))
    }

    /// Flushes the mapping and cuts the last segment to its records.
    pub fn finish(mut self) -> Result<WriteSummary, AppendError> {
        self.close_current(true)?;
        Ok(self.summary)
    }
}
