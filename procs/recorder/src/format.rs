//! The bytes of a recording, laid out once here.
//!
//! A recording is a directory of segment files `segment-NNNNNNNN.monorec`, numbered in the
//! order they were written. Each segment starts with a 64-byte header:
//!
//! | bytes | field |
//! |---|---|
//! | 0–7 | magic `MONOREC\0` |
//! | 8–11 | format version (u32) |
//! | 12–15 | header length (u32, 64) |
//! | 16–23 | segment number (u64) |
//! | 24–31 | when the segment was started (CLOCK_MONOTONIC, ns) |
//! | 32–55 | zero |
//! | 56–63 | checksum of bytes 0–55 |
//!
//! then records, each a 32-byte header and the payload padded to a multiple of 8 bytes:
//!
//! | bytes | field |
//! |---|---|
//! | 0–1 | service number ([`ServiceId`](crate::ServiceId)) |
//! | 2–3 | flags ([`FLAG_THROW_START`]) |
//! | 4–7 | payload length (u32) |
//! | 8–15 | receive stamp (CLOCK_MONOTONIC, ns) |
//! | 16–23 | checksum of the payload |
//! | 24–27 | checksum of bytes 0–23 (low half) |
//! | 28–31 | marker `RCD1` |
//!
//! All integers are little-endian. A writer fills a segment that it sized in advance, header
//! first and payload second, so a record cut by a crash has a valid header and a payload that
//! fails its checksum; after the last record the segment holds zeros, or ends.

/// The first bytes of every segment.
pub const MAGIC: [u8; 8] = *b"MONOREC\0";
/// The format this crate writes; it reads this version and older.
pub const FORMAT_VERSION: u32 = 1;
/// Bytes of a segment header.
pub const SEGMENT_HEADER_BYTES: usize = 64;
/// Bytes of a record header.
pub const RECORD_HEADER_BYTES: usize = 32;
/// The marker that closes a record header.
pub const RECORD_MARKER: [u8; 4] = *b"RCD1";
/// Record flag: the record starts a throw (a cell event announcing a release, or the first
/// detection of a ball after frames without one). Replays seek to throws by it.
pub const FLAG_THROW_START: u16 = 1 << 0;

/// A checksum that detects any change confined to one aligned 8-byte word, and nearly every
/// other: each word goes through `h ← rotl((h ⊕ w)·p, 29)`, a bijection of `h`, then the length
/// is mixed in and the result finalised (a bijection too).
pub fn checksum(bytes: &[u8]) -> u64 {
    let mut sum = Checksum::new();
    sum.update(bytes);
    sum.finish()
}

/// [`checksum`] over bytes given in parts (a frame's header, then its pixels).
#[derive(Debug, Clone)]
pub struct Checksum {
    h: u64,
    len: u64,
    tail: [u8; 8],
    tail_len: usize,
}

impl Default for Checksum {
    fn default() -> Self {
        Self::new()
    }
}

impl Checksum {
    const PRIME: u64 = 0x0000_0100_0000_01b3;

    /// The checksum of nothing yet.
    pub fn new() -> Self {
        Self {
            h: 0xcbf2_9ce4_8422_2325,
            len: 0,
            tail: [0; 8],
            tail_len: 0,
        }
    }

    fn mix(&mut self, word: [u8; 8]) {
        self.h = (self.h ^ u64::from_le_bytes(word))
            .wrapping_mul(Self::PRIME)
            .rotate_left(29);
    }

    /// Adds the next bytes.
    pub fn update(&mut self, mut bytes: &[u8]) {
        self.len += bytes.len() as u64;
        if self.tail_len > 0 {
            let take = (8 - self.tail_len).min(bytes.len());
            self.tail[self.tail_len..self.tail_len + take].copy_from_slice(&bytes[..take]);
            self.tail_len += take;
            bytes = &bytes[take..];
            if self.tail_len < 8 {
                return;
            }
            let word = self.tail;
            self.mix(word);
            self.tail_len = 0;
        }
        let mut words = bytes.chunks_exact(8);
        for chunk in &mut words {
            let mut word = [0u8; 8];
            word.copy_from_slice(chunk);
            self.mix(word);
        }
        let rest = words.remainder();
        self.tail[..rest.len()].copy_from_slice(rest);
        self.tail_len = rest.len();
    }

    /// The checksum of everything added.
    pub fn finish(mut self) -> u64 {
        let mut word = [0u8; 8];
        word[..self.tail_len].copy_from_slice(&self.tail[..self.tail_len]);
        self.mix(word);
        let len = self.len;
        self.mix(len.to_le_bytes());
        // MurmurHash3's finaliser, so that every bit reaches the low half a record header keeps.
        let mut h = self.h;
        h ^= h >> 33;
        h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
        h ^= h >> 33;
        h = h.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
        h ^ (h >> 33)
    }
}

/// The padded size a payload of `len` bytes occupies.
pub fn padded(len: usize) -> usize {
    len.div_ceil(8) * 8
}

/// The file name of segment `number`.
pub fn segment_file_name(number: u64) -> String {
    format!("segment-{number:08}.monorec")
}

/// The segment number of a file name, if it is a segment's.
pub fn segment_number(file_name: &str) -> Option<u64> {
    let digits = file_name
        .strip_prefix("segment-")?
        .strip_suffix(".monorec")?;
    if digits.len() != 8 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

/// A segment header's fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SegmentHeader {
    /// Format version.
    pub version: u32,
    /// Segment number.
    pub number: u64,
    /// When the segment was started (CLOCK_MONOTONIC, ns).
    pub started_nanos: u64,
}

/// Why a segment header was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SegmentHeaderError {
    /// Fewer bytes than a header.
    #[error("{found} bytes, shorter than the {SEGMENT_HEADER_BYTES}-byte segment header")]
    Short {
        /// Bytes present.
        found: usize,
    },
    /// The magic is not `MONOREC\0`: not a recording.
    #[error("not a monocatch recording (magic {found:02x?})")]
    Magic {
        /// The first eight bytes.
        found: [u8; 8],
    },
    /// The header's checksum does not match: it was damaged.
    #[error("corrupted segment header (checksum mismatch)")]
    Checksum,
    /// Written by a newer monocatch.
    #[error("format version {found} is newer than this program's {FORMAT_VERSION}")]
    NewerVersion {
        /// The segment's version.
        found: u32,
    },
    /// A header length this version does not know.
    #[error("segment header length {found}, expected {SEGMENT_HEADER_BYTES}")]
    HeaderLength {
        /// The announced length.
        found: u32,
    },
}

fn u16_at(bytes: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([bytes[at], bytes[at + 1]])
}

fn u32_at(bytes: &[u8], at: usize) -> u32 {
    let mut b = [0u8; 4];
    b.copy_from_slice(&bytes[at..at + 4]);
    u32::from_le_bytes(b)
}

fn u64_at(bytes: &[u8], at: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&bytes[at..at + 8]);
    u64::from_le_bytes(b)
}

impl SegmentHeader {
    /// The header's bytes.
    pub fn encode(&self) -> [u8; SEGMENT_HEADER_BYTES] {
        let mut bytes = [0u8; SEGMENT_HEADER_BYTES];
        bytes[0..8].copy_from_slice(&MAGIC);
        bytes[8..12].copy_from_slice(&self.version.to_le_bytes());
        bytes[12..16].copy_from_slice(&(SEGMENT_HEADER_BYTES as u32).to_le_bytes());
        bytes[16..24].copy_from_slice(&self.number.to_le_bytes());
        bytes[24..32].copy_from_slice(&self.started_nanos.to_le_bytes());
        let sum = checksum(&bytes[..56]);
        bytes[56..64].copy_from_slice(&sum.to_le_bytes());
        bytes
    }

    /// The header at the start of `bytes`, checked.
    pub fn decode(bytes: &[u8]) -> Result<Self, SegmentHeaderError> {
        if bytes.len() < SEGMENT_HEADER_BYTES {
            return Err(SegmentHeaderError::Short { found: bytes.len() });
        }
        let mut magic = [0u8; 8];
        magic.copy_from_slice(&bytes[..8]);
        if magic != MAGIC {
            return Err(SegmentHeaderError::Magic { found: magic });
        }
        if checksum(&bytes[..56]) != u64_at(bytes, 56) {
            return Err(SegmentHeaderError::Checksum);
        }
        let version = u32_at(bytes, 8);
        if version > FORMAT_VERSION {
            return Err(SegmentHeaderError::NewerVersion { found: version });
        }
        let header_len = u32_at(bytes, 12);
        if header_len as usize != SEGMENT_HEADER_BYTES {
            return Err(SegmentHeaderError::HeaderLength { found: header_len });
        }
        Ok(Self {
            version,
            number: u64_at(bytes, 16),
            started_nanos: u64_at(bytes, 24),
        })
    }
}

/// A record header's fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecordHeader {
    /// Service number (not checked against [`ServiceId`](crate::ServiceId) here).
    pub service: u16,
    /// Flags.
    pub flags: u16,
    /// Payload length (unpadded).
    pub payload_len: u32,
    /// Receive stamp (CLOCK_MONOTONIC, ns).
    pub stamp_nanos: u64,
    /// Checksum of the payload.
    pub payload_checksum: u64,
}

/// What lies at a record position.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecordSlot {
    /// A valid header.
    Header(RecordHeader),
    /// Zeros (or nothing) to the end: no more records.
    End,
    /// Bytes that are not a valid header: a record cut or damaged here. Holds the service
    /// number when its two bytes are present.
    Broken {
        /// The service number in the first two bytes, if present.
        service: Option<u16>,
    },
}

impl RecordHeader {
    /// The header's bytes.
    pub fn encode(&self) -> [u8; RECORD_HEADER_BYTES] {
        let mut bytes = [0u8; RECORD_HEADER_BYTES];
        bytes[0..2].copy_from_slice(&self.service.to_le_bytes());
        bytes[2..4].copy_from_slice(&self.flags.to_le_bytes());
        bytes[4..8].copy_from_slice(&self.payload_len.to_le_bytes());
        bytes[8..16].copy_from_slice(&self.stamp_nanos.to_le_bytes());
        bytes[16..24].copy_from_slice(&self.payload_checksum.to_le_bytes());
        let sum = checksum(&bytes[..24]) as u32;
        bytes[24..28].copy_from_slice(&sum.to_le_bytes());
        bytes[28..32].copy_from_slice(&RECORD_MARKER);
        bytes
    }

    /// Reads the record slot at the start of `bytes` (the rest of a segment).
    pub fn decode(bytes: &[u8]) -> RecordSlot {
        let present = &bytes[..bytes.len().min(RECORD_HEADER_BYTES)];
        if present.iter().all(|b| *b == 0) {
            return RecordSlot::End;
        }
        let service = (present.len() >= 2).then(|| u16_at(present, 0));
        if present.len() < RECORD_HEADER_BYTES
            || present[28..32] != RECORD_MARKER
            || checksum(&present[..24]) as u32 != u32_at(present, 24)
        {
            return RecordSlot::Broken { service };
        }
        RecordSlot::Header(Self {
            service: u16_at(present, 0),
            flags: u16_at(present, 2),
            payload_len: u32_at(present, 4),
            stamp_nanos: u64_at(present, 8),
            payload_checksum: u64_at(present, 16),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_segment_header_round_trips_and_each_flipped_bit_is_refused() {
        let sut = SegmentHeader {
            version: FORMAT_VERSION,
            number: 7,
            started_nanos: 123_456_789,
        };
        let bytes = sut.encode();
        assert_eq!(SegmentHeader::decode(&bytes), Ok(sut));
        for bit in 0..SEGMENT_HEADER_BYTES * 8 {
            let mut flipped = bytes;
            flipped[bit / 8] ^= 1 << (bit % 8);
            assert!(SegmentHeader::decode(&flipped).is_err(), "bit {bit}");
        }
    }

    #[test]
    fn a_newer_version_is_refused_by_name() {
        let bytes = SegmentHeader {
            version: FORMAT_VERSION + 1,
            number: 0,
            started_nanos: 0,
        }
        .encode();
        assert_eq!(
            SegmentHeader::decode(&bytes),
            Err(SegmentHeaderError::NewerVersion {
                found: FORMAT_VERSION + 1
            })
        );
    }

    #[test]
    fn a_record_header_round_trips_and_a_flipped_bit_breaks_it() {
        let sut = RecordHeader {
            service: 3,
            flags: FLAG_THROW_START,
            payload_len: 1234,
            stamp_nanos: 99,
            payload_checksum: checksum(b"payload"),
        };
        let bytes = sut.encode();
        assert_eq!(RecordHeader::decode(&bytes), RecordSlot::Header(sut));
        for bit in 0..RECORD_HEADER_BYTES * 8 {
            let mut flipped = bytes;
            flipped[bit / 8] ^= 1 << (bit % 8);
            assert!(
                matches!(RecordHeader::decode(&flipped), RecordSlot::Broken { .. }),
                "bit {bit}"
            );
        }
        assert_eq!(RecordHeader::decode(&[0; 40]), RecordSlot::End);
        assert_eq!(RecordHeader::decode(&[]), RecordSlot::End);
        assert_eq!(
            RecordHeader::decode(&bytes[..5]),
            RecordSlot::Broken { service: Some(3) }
        );
    }

    #[test]
    fn the_checksum_sees_every_single_bit_flip_of_a_payload() {
        let payload: Vec<u8> = (0..61u32).map(|i| (i * 37 % 256) as u8).collect();
        let reference = checksum(&payload);
        for bit in 0..payload.len() * 8 {
            let mut flipped = payload.clone();
            flipped[bit / 8] ^= 1 << (bit % 8);
            assert_ne!(checksum(&flipped), reference, "bit {bit}");
        }
        assert_ne!(checksum(&payload[..60]), reference);
    }

    #[test]
    fn the_checksum_of_parts_equals_the_checksum_of_their_concatenation() {
        let payload: Vec<u8> = (0..100u32).map(|i| (i * 91 % 256) as u8).collect();
        for split_a in [0, 1, 7, 8, 9, 33] {
            for split_b in [split_a, split_a + 5, 64, 100] {
                let mut sum = Checksum::new();
                sum.update(&payload[..split_a]);
                sum.update(&payload[split_a..split_b]);
                sum.update(&payload[split_b..]);
                assert_eq!(sum.finish(), checksum(&payload), "{split_a} {split_b}");
            }
        }
    }

    #[test]
    fn segment_names_round_trip_and_other_names_are_not_segments() {
        assert_eq!(segment_number(&segment_file_name(42)), Some(42));
        assert_eq!(segment_number("segment-42.monorec"), None);
        assert_eq!(segment_number("notes.txt"), None);
    }
}
