//! Opens a recording: checks its segments, indexes its records by reading only their headers,
//! and cuts a torn last record.

use std::fs::OpenOptions;
use std::path::{Path, PathBuf};

use memmap2::Mmap;

use crate::format::{
    FLAG_THROW_START, RECORD_HEADER_BYTES, RecordHeader, RecordSlot, SEGMENT_HEADER_BYTES,
    SegmentHeader, SegmentHeaderError, checksum, padded, segment_number,
};
use crate::{ServiceId, UnknownService};

/// Why a recording could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The directory could not be listed or a segment not read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The directory or segment.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
    /// The directory holds no segment.
    #[error("{0} holds no recording (no segment files)")]
    Empty(PathBuf),
    /// A segment's header was refused: corrupted, not a recording, or from a newer version.
    #[error("segment {path}: {error}")]
    Header {
        /// The segment.
        path: PathBuf,
        /// What is wrong with its header.
        error: SegmentHeaderError,
    },
    /// A segment's header names another segment number than its file name.
    #[error("segment {path} says it is segment {found}")]
    Misnumbered {
        /// The segment.
        path: PathBuf,
        /// The number in its header.
        found: u64,
    },
}

/// A record that could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReadError {
    /// No record at this position.
    #[error("record {index} requested, the recording holds {len}")]
    OutOfRange {
        /// The position asked for.
        index: usize,
        /// Records in the recording.
        len: usize,
    },
    /// The payload no longer matches its checksum: the file was damaged after it was written.
    #[error("record {index} ({service}) is corrupted: its payload fails its checksum")]
    Corrupted {
        /// The record's position.
        index: usize,
        /// Its service number.
        service: u16,
    },
    /// The record names a service this program does not know.
    #[error("record {index}: {error}")]
    UnknownService {
        /// The record's position.
        index: usize,
        /// The unknown number.
        error: UnknownService,
    },
}

/// A torn record found and cut when the recording was opened: the recorder died while writing
/// it, or the file was damaged there. Everything before it is intact.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Tear {
    /// The segment file.
    pub segment: PathBuf,
    /// Where the record started in it (bytes).
    pub offset: u64,
    /// The service number the record's header names, when readable.
    pub service: Option<u16>,
    /// The bytes of the segment cut from there on (the torn record's part present in the file).
    pub bytes_cut: u64,
}

impl core::fmt::Display for Tear {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let service = match self.service.map(ServiceId::try_from) {
            Some(Ok(service)) => service.name().to_owned(),
            Some(Err(_)) | None => "an unreadable service".to_owned(),
        };
        write!(
            f,
            "torn record of {service} at byte {} of {}: {} bytes cut",
            self.offset,
            self.segment.display(),
            self.bytes_cut
        )
    }
}

/// One record's place in the recording, known from its header alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IndexEntry {
    /// Service number.
    pub service: u16,
    /// Record flags ([`FLAG_THROW_START`]).
    pub flags: u16,
    /// Receive stamp (CLOCK_MONOTONIC, ns).
    pub stamp_nanos: u64,
    segment: usize,
    payload_at: usize,
    payload_len: usize,
    payload_checksum: u64,
}

/// A record read from a recording; the payload is borrowed from the mapping.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecordRef<'a> {
    /// The service it came from.
    pub service: ServiceId,
    /// When the recorder received it (CLOCK_MONOTONIC, ns).
    pub stamp_nanos: u64,
    /// Whether it starts a throw.
    pub throw_start: bool,
    /// The message's bytes.
    pub payload: &'a [u8],
}

#[derive(Debug)]
struct SegmentView {
    map: Option<Mmap>,
    /// Bytes of records (header included) before any tear or the trailing zeros.
    data_end: usize,
    path: PathBuf,
}

impl SegmentView {
    fn bytes(&self) -> &[u8] {
        self.map.as_deref().unwrap_or(&[])
    }
}

/// An open recording.
#[derive(Debug)]
pub struct Recording {
    segments: Vec<SegmentView>,
    index: Vec<IndexEntry>,
    tears: Vec<Tear>,
    /// A last segment whose header was never written.
    unwritten: Option<PathBuf>,
}

/// The segment files of the recording in `dir`, by number.
pub(crate) fn segment_paths(dir: &Path) -> Result<Vec<(u64, PathBuf)>, OpenError> {
    let failed = |source| OpenError::Io {
        path: dir.to_owned(),
        source,
    };
    let mut paths = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(failed)? {
        let entry = entry.map_err(failed)?;
        if let Some(number) = entry.file_name().to_str().and_then(segment_number) {
            paths.push((number, entry.path()));
        }
    }
    paths.sort();
    if paths.is_empty() {
        return Err(OpenError::Empty(dir.to_owned()));
    }
    Ok(paths)
}

impl Recording {
    /// Opens the recording in `dir` without changing it. A torn record is reported by
    /// [`tears`](Self::tears) and left out of the index, as is everything after it in its
    /// segment.
    pub fn open(dir: &Path) -> Result<Self, OpenError> {
        let mut recording = Self {
            segments: Vec::new(),
            index: Vec::new(),
            tears: Vec::new(),
            unwritten: None,
        };
        let paths = segment_paths(dir)?;
        let last_number = paths.last().map(|(number, _)| *number);
        for (number, path) in paths {
            let failed = |source| OpenError::Io {
                path: path.clone(),
                source,
            };
            let file = std::fs::File::open(&path).map_err(failed)?;
            let len = file.metadata().map_err(failed)?.len();
            // A zero-length file cannot be mapped; it is refused as a short header below.
            let map = if len == 0 {
                None
            } else {
                // SAFETY: mapped read-only; a recording is not modified while it is read (the
                // recorder only appends to a segment of its own).
                Some(unsafe { Mmap::map(&file) }.map_err(failed)?)
            };
            let bytes = map.as_deref().unwrap_or(&[]);
            let header = match SegmentHeader::decode(bytes) {
                Ok(header) => header,
                // A writer killed between creating its last segment and writing the header
                // leaves zeros: nothing of it was recorded.
                Err(_)
                    if Some(number) == last_number
                        && bytes[..bytes.len().min(SEGMENT_HEADER_BYTES)]
                            .iter()
                            .all(|b| *b == 0) =>
                {
                    recording.tears.push(Tear {
                        segment: path.clone(),
                        offset: 0,
                        service: None,
                        bytes_cut: bytes.len() as u64,
                    });
                    recording.unwritten = Some(path);
                    continue;
                }
                Err(error) => return Err(OpenError::Header { path, error }),
            };
            if header.number != number {
                return Err(OpenError::Misnumbered {
                    path,
                    found: header.number,
                });
            }
            let segment = recording.segments.len();
            let (data_end, tear) = recording.index_segment(segment, bytes, &path);
            recording.tears.extend(tear);
            recording.segments.push(SegmentView {
                map,
                data_end,
                path,
            });
        }
        Ok(recording)
    }

    /// Opens the recording in `dir` and cuts each of its segments to its intact records: a
    /// torn record and the unused tail a killed recorder leaves are removed from the files, and
    /// a last segment it created but never began is deleted.
    /// Returns the recording and the tears it cut.
    pub fn repair(dir: &Path) -> Result<(Self, Vec<Tear>), OpenError> {
        let recording = Self::open(dir)?;
        for segment in &recording.segments {
            if segment.data_end < segment.bytes().len() {
                let failed = |source| OpenError::Io {
                    path: segment.path.clone(),
                    source,
                };
                let file = OpenOptions::new()
                    .write(true)
                    .open(&segment.path)
                    .map_err(failed)?;
                file.set_len(segment.data_end as u64).map_err(failed)?;
            }
        }
        if let Some(path) = &recording.unwritten {
            std::fs::remove_file(path).map_err(|source| OpenError::Io {
                path: path.clone(),
                source,
            })?;
        }
        let tears = recording.tears.clone();
        drop(recording);
        Ok((Self::open(dir)?, tears))
    }

    /// Reads the record headers of one segment into the index. Returns where its intact
    /// records end and the tear found there, if any.
    fn index_segment(
        &mut self,
        segment: usize,
        bytes: &[u8],
        path: &Path,
    ) -> (usize, Option<Tear>) {
        let mut at = SEGMENT_HEADER_BYTES;
        let mut last: Option<usize> = None;
        let tear = |offset: usize, service| Tear {
            segment: path.to_owned(),
            offset: offset as u64,
            service,
            bytes_cut: (bytes.len() - offset) as u64,
        };
        loop {
            match RecordHeader::decode(&bytes[at..]) {
                RecordSlot::End => break,
                RecordSlot::Broken { service } => return (at, Some(tear(at, service))),
                RecordSlot::Header(header) => {
                    let payload_at = at + RECORD_HEADER_BYTES;
                    let end = payload_at.saturating_add(padded(header.payload_len as usize));
                    if end > bytes.len() {
                        return (at, Some(tear(at, Some(header.service))));
                    }
                    last = Some(self.index.len());
                    self.index.push(IndexEntry {
                        service: header.service,
                        flags: header.flags,
                        stamp_nanos: header.stamp_nanos,
                        segment,
                        payload_at,
                        payload_len: header.payload_len as usize,
                        payload_checksum: header.payload_checksum,
                    });
                    at = end;
                }
            }
        }
        // Only the last record can be cut by a kill (records are written in order): its payload
        // is checked now, every other one when it is read.
        if let Some(position) = last {
            let entry = self.index[position];
            let payload = &bytes[entry.payload_at..entry.payload_at + entry.payload_len];
            if checksum(payload) != entry.payload_checksum {
                self.index.pop();
                let start = entry.payload_at - RECORD_HEADER_BYTES;
                return (start, Some(tear(start, Some(entry.service))));
            }
        }
        (at, None)
    }

    /// The torn records found when the recording was opened.
    pub fn tears(&self) -> &[Tear] {
        &self.tears
    }

    /// Records in the recording.
    pub fn len(&self) -> usize {
        self.index.len()
    }

    /// Whether the recording holds no record.
    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// The index: every record's service, flags and stamp, in recording order.
    pub fn index(&self) -> &[IndexEntry] {
        &self.index
    }

    /// The record at position `index`, its payload checked against its checksum.
    pub fn record(&self, index: usize) -> Result<RecordRef<'_>, ReadError> {
        let entry = self.index.get(index).ok_or(ReadError::OutOfRange {
            index,
            len: self.index.len(),
        })?;
        let bytes = self.segments[entry.segment].bytes();
        let payload = &bytes[entry.payload_at..entry.payload_at + entry.payload_len];
        if checksum(payload) != entry.payload_checksum {
            return Err(ReadError::Corrupted {
                index,
                service: entry.service,
            });
        }
        let service = ServiceId::try_from(entry.service)
            .map_err(|error| ReadError::UnknownService { index, error })?;
        Ok(RecordRef {
            service,
            stamp_nanos: entry.stamp_nanos,
            throw_start: entry.flags & FLAG_THROW_START != 0,
            payload,
        })
    }

    /// The stamp of the first record, if any.
    pub fn start_nanos(&self) -> Option<u64> {
        self.index.first().map(|e| e.stamp_nanos)
    }

    /// The position of the first record received at or after `stamp_nanos` (the length when
    /// none is). Receive stamps never decrease along a recording, so this is a binary search.
    pub fn seek_time(&self, stamp_nanos: u64) -> usize {
        self.index.partition_point(|e| e.stamp_nanos < stamp_nanos)
    }

    /// The positions of the records that start a throw, in order, of one service or of all.
    /// Only the index is read.
    pub fn throw_starts(&self, service: Option<ServiceId>) -> Vec<usize> {
        self.index
            .iter()
            .enumerate()
            .filter(|(_, e)| e.flags & FLAG_THROW_START != 0)
            .filter(|(_, e)| service.is_none_or(|s| s as u16 == e.service))
            .map(|(i, _)| i)
            .collect()
    }

    /// The positions where throws start, one per throw: the cell's release events when the
    /// recording has them (a simulated cell), otherwise the first detection of each ball.
    pub fn throws(&self) -> Vec<usize> {
        let released = self.throw_starts(Some(ServiceId::CellEvents));
        if released.is_empty() {
            self.throw_starts(Some(ServiceId::Detections))
        } else {
            released
        }
    }
}
