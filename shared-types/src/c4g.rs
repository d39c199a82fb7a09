//! The C4G Open packets, byte for byte, so that the controller and the C4G emulator agree on the
//! wire, and an emulator built to this layout can be driven by the public PC-side library's own
//! programs.
//!
//! The protocol: UDP, the PC is the server (port [`DEFAULT_PORT`]), the C4G is the client and
//! sends a packet every cycle (2 ms here); the PC must answer every packet within the cycle.
//! Start-up after a C4G restart: the PC answers [`SYNC_PACKETS_BEFORE_INIT`] synchronisation
//! packets, then receives the [`InitPacket`] (sequence [`INIT_SEQUENCE`]) and sends it back, then
//! answers [`SYNC_PACKETS_AFTER_INIT`] more synchronisation packets; cyclic exchange follows. Every
//! reply carries [`reply_sequence`] of the packet it answers. The library answers a
//! synchronisation packet with its whole buffer ([`SYNC_REPLY_LEN`] bytes, contents other than the
//! sequence unspecified), and tells a C4G restart from a client restart (mode 506, the init packet
//! comes first) by the length of the first packet, so a synchronisation packet must not be
//! [`INIT_PACKET_LEN`] bytes long.
//!
//! Layout (every field 4 bytes, little-endian, no padding): a cyclic packet is a 12-byte
//! [`CyclicHeader`] and one 36-byte record per open axis ([`AxisFromC4g`] from the C4G,
//! [`AxisToC4g`] from the PC), at most [`MAX_OPEN_AXES`]: `12 + 36·n` bytes (264 for the cell's
//! seven axes). The init packet is [`INIT_PACKET_LEN`] bytes (see [`InitPacket`]). Field order is
//! part of the protocol: [`LAYOUT_VERSION`] changes whenever it does.
//!
//! Units on the wire: positions in motor-side gear rotations (revolutions), velocities in gear
//! rotations per cycle (the library's example programs send the position step of the cycle as
//! target velocity), currents in ampere. [`CellTransmission`] converts to joint units.
//!
//! Encoding and decoding never allocate: packets hold fixed arrays of [`MAX_OPEN_AXES`] records
//! and a count.

mod init;
mod units;

pub use init::{InitDecodeError, InitPacket, NOT_OPEN, SoftwareVersion};
pub use units::{CellTransmission, TransmissionError};

/// Version of this packet layout; bumped whenever a field moves.
pub const LAYOUT_VERSION: u32 = 1;

/// UDP port the PC listens on for the first arm.
pub const DEFAULT_PORT: u16 = 1000;
/// Most arms one C4G drives.
pub const MAX_ARMS: usize = 4;
/// Most axes per arm in the init packet's per-arm arrays.
pub const MAX_AXES_PER_ARM: usize = 10;
/// Most axes in open mode, over all arms.
pub const MAX_OPEN_AXES: usize = 20;

/// Bytes of the cyclic header.
pub const HEADER_LEN: usize = 12;
/// Bytes of one axis record, in either direction.
pub const AXIS_RECORD_LEN: usize = 36;
/// Header fields per cyclic packet, as the init packet announces them.
pub const FIELDS_PER_HEADER: i32 = 3;
/// Fields per axis record, as the init packet announces them.
pub const FIELDS_PER_AXIS: i32 = 9;
/// Bytes of the init packet.
pub const INIT_PACKET_LEN: usize = 1200;
/// Bytes the PC sends back for each synchronisation packet: the library answers with its full
/// cyclic buffer, a header and [`MAX_OPEN_AXES`] records.
pub const SYNC_REPLY_LEN: usize = HEADER_LEN + MAX_OPEN_AXES * AXIS_RECORD_LEN;

/// Synchronisation packets the PC answers after a C4G restart, before the init packet.
pub const SYNC_PACKETS_BEFORE_INIT: u32 = 9;
/// Sequence number of the init packet.
pub const INIT_SEQUENCE: i32 = 10;
/// Synchronisation packets the PC answers after the init packet, before the cyclic exchange.
pub const SYNC_PACKETS_AFTER_INIT: u32 = 2;
/// Largest sequence number; the next one is 1.
pub const SEQUENCE_MAX: i32 = 0x7FFF;

/// Arm status byte from the C4G: the arm is in drive on.
pub const STATUS_DRIVE_ON: u8 = 5;
/// Arm status byte from the PC: the arm is to leave open mode.
pub const STATUS_EXIT_FROM_OPEN: u8 = 1;

/// Bytes of a cyclic packet with `open_axes` records: `12 + 36·n`.
pub const fn cyclic_packet_len(open_axes: usize) -> usize {
    HEADER_LEN + AXIS_RECORD_LEN * open_axes
}

/// Sequence number of the reply to a packet: the received one plus one, and 1 after
/// [`SEQUENCE_MAX`] (the library increments the sequence of the buffer it sends back).
pub fn reply_sequence(received: i32) -> i32 {
    match received.checked_add(1) {
        Some(next) if next <= SEQUENCE_MAX => next,
        _ => 1,
    }
}

/// Mode of one open axis, as the C4G reports it and the PC answers it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(i32)]
pub enum AxisMode {
    /// Mode 0: the C4G runs its own trajectory; the PC still answers every packet.
    C4gTrajectory = 0,
    /// Mode 0 with the C4G's values echoed back for debugging.
    C4gTrajectoryDebug = 10,
    /// Mode 1: target position, velocity and feed-forward velocity and current from the PC.
    Mode1 = 1,
    /// Mode 1, standing by.
    Mode1Standby = 11,
    /// Mode 2: feed-forward velocity and current from the PC.
    Mode2 = 2,
    /// Mode 2, standing by.
    Mode2Standby = 12,
    /// Mode 4: absolute target position and velocity from the PC, the mode of this system.
    AbsolutePosition = 4,
    /// Mode 4, standing by.
    AbsolutePositionStandby = 14,
    /// Mode 5: target position and velocity relative to the C4G's trajectory.
    RelativePosition = 5,
    /// Mode 5, standing by.
    RelativePositionStandby = 15,
    /// Mode 7: position increments from the PC.
    DeltaPosition = 7,
    /// Mode 7, standing by.
    DeltaPositionStandby = 17,
    /// Mode 8: feed-forward velocity from the PC.
    FeedForwardVelocity = 8,
    /// Mode 9: an external measure from the PC.
    Mode9 = 9,
    /// Special state 500: active freezing.
    ActiveFreezing = 500,
    /// Special state 501: drives are being switched on.
    DrivingOn = 501,
    /// Special state 502: passive freezing.
    PassiveFreezing = 502,
    /// Special state 504: the axis leaves open mode.
    ExitFromOpen = 504,
    /// Special state 505: drive-off request (the PC sends it on an error).
    DriveOffRequest = 505,
    /// Special state 506: the C4G client restarted (the init packet follows directly).
    ClientRestart = 506,
    /// Special state 508: following error (the PC sends it when |actual − target| is too large).
    FollowingError = 508,
}

impl AxisMode {
    /// Every mode, in code order.
    pub const ALL: [AxisMode; 21] = [
        Self::C4gTrajectory,
        Self::Mode1,
        Self::Mode2,
        Self::AbsolutePosition,
        Self::RelativePosition,
        Self::DeltaPosition,
        Self::FeedForwardVelocity,
        Self::Mode9,
        Self::C4gTrajectoryDebug,
        Self::Mode1Standby,
        Self::Mode2Standby,
        Self::AbsolutePositionStandby,
        Self::RelativePositionStandby,
        Self::DeltaPositionStandby,
        Self::ActiveFreezing,
        Self::DrivingOn,
        Self::PassiveFreezing,
        Self::ExitFromOpen,
        Self::DriveOffRequest,
        Self::ClientRestart,
        Self::FollowingError,
    ];

    /// The code on the wire.
    pub const fn code(self) -> i32 {
        self as i32
    }

    /// The mode of a code on the wire, `None` for a code no C4G sends.
    pub fn from_code(code: i32) -> Option<Self> {
        Self::ALL.into_iter().find(|mode| mode.code() == code)
    }
}

/// The 12-byte header of a cyclic packet.
///
/// `status` and `functionality` hold one byte per arm, arm 1 in the least significant byte (the
/// library reads byte `arm − 1` of the little-endian word).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CyclicHeader {
    /// Sequence number (the reply's is [`reply_sequence`] of the request's).
    pub seq: i32,
    /// Per-arm status bytes: [`STATUS_DRIVE_ON`] from the C4G, [`STATUS_EXIT_FROM_OPEN`] from
    /// the PC.
    pub status: i32,
    /// Per-arm open-mode functionality bytes.
    pub functionality: i32,
}

impl CyclicHeader {
    /// Status byte of arm 1–4, `None` for another arm number.
    pub fn arm_status(&self, arm: usize) -> Option<u8> {
        arm_byte(self.status, arm)
    }

    /// Sets the status byte of arm 1–4; returns `false` (and changes nothing) for another arm.
    pub fn set_arm_status(&mut self, arm: usize, status: u8) -> bool {
        set_arm_byte(&mut self.status, arm, status)
    }

    /// Functionality byte of arm 1–4, `None` for another arm number.
    pub fn arm_functionality(&self, arm: usize) -> Option<u8> {
        arm_byte(self.functionality, arm)
    }

    fn encode(&self, out: &mut [u8]) {
        put_i32(out, 0, self.seq);
        put_i32(out, 4, self.status);
        put_i32(out, 8, self.functionality);
    }

    fn decode(bytes: &[u8]) -> Self {
        Self {
            seq: get_i32(bytes, 0),
            status: get_i32(bytes, 4),
            functionality: get_i32(bytes, 8),
        }
    }
}

fn arm_byte(word: i32, arm: usize) -> Option<u8> {
    (1..=MAX_ARMS)
        .contains(&arm)
        .then(|| word.to_le_bytes()[arm - 1])
}

fn set_arm_byte(word: &mut i32, arm: usize, value: u8) -> bool {
    if !(1..=MAX_ARMS).contains(&arm) {
        return false;
    }
    let mut bytes = word.to_le_bytes();
    bytes[arm - 1] = value;
    *word = i32::from_le_bytes(bytes);
    true
}

/// One axis record from the C4G to the PC (36 bytes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisFromC4g {
    /// Mode of the axis.
    pub mode: AxisMode,
    /// Target position of the C4G's own trajectory, gear rotations.
    pub target_position_rev: f32,
    /// Target velocity of the C4G's own trajectory, gear rotations per cycle.
    pub target_velocity_rev_per_cycle: f32,
    /// Measured position, gear rotations (meaningful in every mode).
    pub actual_position_rev: f32,
    /// Measured velocity, gear rotations per cycle (meaningful in every mode).
    pub actual_velocity_rev_per_cycle: f32,
    /// Current the C4G commands, ampere.
    pub target_current_a: f32,
    /// Spare fields (the library reads the first two as dynamic model current and diagonal
    /// inertia).
    pub extra: [f32; 3],
}

/// One axis record from the PC to the C4G (36 bytes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisToC4g {
    /// Mode the PC answers (the received one in normal operation).
    pub mode: AxisMode,
    /// Absolute target position, gear rotations (mode 4).
    pub target_position_rev: f32,
    /// Target velocity, gear rotations per cycle (mode 4).
    pub target_velocity_rev_per_cycle: f32,
    /// External measure (mode 9).
    pub measure: f32,
    /// Feed-forward velocity, gear rotations per cycle.
    pub ffw_velocity_rev_per_cycle: f32,
    /// Feed-forward current, ampere.
    pub ffw_current_a: f32,
    /// Spare fields.
    pub extra: [f32; 3],
}

/// An axis record of either direction: its nine fields after the mode.
pub trait AxisRecord: Copy {
    /// The record used to fill unused slots.
    const UNUSED: Self;
    /// The mode field.
    fn mode(&self) -> AxisMode;
    /// The eight `f32` fields after the mode, in wire order.
    fn values(&self) -> [f32; 8];
    /// A record from its mode and its eight `f32` fields in wire order.
    fn from_parts(mode: AxisMode, values: [f32; 8]) -> Self;
}

impl AxisRecord for AxisFromC4g {
    const UNUSED: Self = Self {
        mode: AxisMode::C4gTrajectory,
        target_position_rev: 0.0,
        target_velocity_rev_per_cycle: 0.0,
        actual_position_rev: 0.0,
        actual_velocity_rev_per_cycle: 0.0,
        target_current_a: 0.0,
        extra: [0.0; 3],
    };

    fn mode(&self) -> AxisMode {
        self.mode
    }

    fn values(&self) -> [f32; 8] {
        let [e1, e2, e3] = self.extra;
        [
            self.target_position_rev,
            self.target_velocity_rev_per_cycle,
            self.actual_position_rev,
            self.actual_velocity_rev_per_cycle,
            self.target_current_a,
            e1,
            e2,
            e3,
        ]
    }

    fn from_parts(mode: AxisMode, values: [f32; 8]) -> Self {
        let [tp, tv, ap, av, tc, e1, e2, e3] = values;
        Self {
            mode,
            target_position_rev: tp,
            target_velocity_rev_per_cycle: tv,
            actual_position_rev: ap,
            actual_velocity_rev_per_cycle: av,
            target_current_a: tc,
            extra: [e1, e2, e3],
        }
    }
}

impl AxisRecord for AxisToC4g {
    const UNUSED: Self = Self {
        mode: AxisMode::C4gTrajectory,
        target_position_rev: 0.0,
        target_velocity_rev_per_cycle: 0.0,
        measure: 0.0,
        ffw_velocity_rev_per_cycle: 0.0,
        ffw_current_a: 0.0,
        extra: [0.0; 3],
    };

    fn mode(&self) -> AxisMode {
        self.mode
    }

    fn values(&self) -> [f32; 8] {
        let [e1, e2, e3] = self.extra;
        [
            self.target_position_rev,
            self.target_velocity_rev_per_cycle,
            self.measure,
            self.ffw_velocity_rev_per_cycle,
            self.ffw_current_a,
            e1,
            e2,
            e3,
        ]
    }

    fn from_parts(mode: AxisMode, values: [f32; 8]) -> Self {
        let [tp, tv, me, fv, fc, e1, e2, e3] = values;
        Self {
            mode,
            target_position_rev: tp,
            target_velocity_rev_per_cycle: tv,
            measure: me,
            ffw_velocity_rev_per_cycle: fv,
            ffw_current_a: fc,
            extra: [e1, e2, e3],
        }
    }
}

/// A cyclic packet: the header and one record per open axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CyclicPacket<A: AxisRecord> {
    /// The header.
    pub header: CyclicHeader,
    records: [A; MAX_OPEN_AXES],
    open_axes: usize,
}

/// A cyclic packet from the C4G to the PC.
pub type PacketFromC4g = CyclicPacket<AxisFromC4g>;
/// A cyclic packet from the PC to the C4G.
pub type PacketToC4g = CyclicPacket<AxisToC4g>;

/// A packet was given more axes than C4G Open carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("C4G packet: {got} open axes, at most {MAX_OPEN_AXES}")]
pub struct TooManyAxesError {
    /// Axes given.
    pub got: usize,
}

/// Why a packet could not be written into a buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The buffer is shorter than the packet.
    #[error("C4G {packet}: buffer of {got} bytes, the packet needs {needed}")]
    BufferTooSmall {
        /// Which packet ("cyclic packet" or "init packet").
        packet: &'static str,
        /// Bytes the packet takes.
        needed: usize,
        /// Bytes the buffer has.
        got: usize,
    },
}

/// Why bytes are not a valid cyclic packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CyclicDecodeError {
    /// The length is not `12 + 36·n` for any n from 0 to 20.
    #[error("C4G cyclic packet: expected 12 + 36·n bytes with n ≤ {MAX_OPEN_AXES}, got {got}")]
    BadLength {
        /// Bytes received.
        got: usize,
    },
    /// The length does not match the number of open axes the init packet announced.
    #[error("C4G cyclic packet: expected 12 + 36·{open_axes} = {expected} bytes, got {got}")]
    WrongAxisCount {
        /// Open axes expected.
        open_axes: usize,
        /// Bytes expected.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// More open axes were expected than C4G Open carries.
    #[error("C4G cyclic packet: {open_axes} open axes expected, at most {MAX_OPEN_AXES}")]
    TooManyAxes {
        /// Open axes expected.
        open_axes: usize,
    },
    /// An axis record holds a mode code no C4G sends.
    #[error("C4G cyclic packet, axis {axis}: unknown mode {mode}")]
    UnknownMode {
        /// Position of the record, 1-based.
        axis: usize,
        /// The code received.
        mode: i32,
    },
}

impl<A: AxisRecord> CyclicPacket<A> {
    /// A packet with these records (at most [`MAX_OPEN_AXES`]).
    pub fn new(header: CyclicHeader, axes: &[A]) -> Result<Self, TooManyAxesError> {
        if axes.len() > MAX_OPEN_AXES {
            return Err(TooManyAxesError { got: axes.len() });
        }
        let mut records = [A::UNUSED; MAX_OPEN_AXES];
        records[..axes.len()].copy_from_slice(axes);
        Ok(Self {
            header,
            records,
            open_axes: axes.len(),
        })
    }

    /// The records of the open axes, in open-index order.
    pub fn axes(&self) -> &[A] {
        &self.records[..self.open_axes]
    }

    /// The records of the open axes, to change in place.
    pub fn axes_mut(&mut self) -> &mut [A] {
        &mut self.records[..self.open_axes]
    }

    /// Number of open axes.
    pub fn open_axes(&self) -> usize {
        self.open_axes
    }

    /// Bytes on the wire: `12 + 36·n`.
    pub fn encoded_len(&self) -> usize {
        cyclic_packet_len(self.open_axes)
    }

    /// Writes the packet at the start of `buf`; returns the bytes written.
    pub fn encode_into(&self, buf: &mut [u8]) -> Result<usize, EncodeError> {
        let needed = self.encoded_len();
        let Some(out) = buf.get_mut(..needed) else {
            return Err(EncodeError::BufferTooSmall {
                packet: "cyclic packet",
                needed,
                got: buf.len(),
            });
        };
        self.header.encode(out);
        for (record, chunk) in self
            .axes()
            .iter()
            .zip(out[HEADER_LEN..].chunks_exact_mut(AXIS_RECORD_LEN))
        {
            put_i32(chunk, 0, record.mode().code());
            for (k, value) in record.values().into_iter().enumerate() {
                put_f32(chunk, 4 + 4 * k, value);
            }
        }
        Ok(needed)
    }

    /// Reads a packet, taking the number of axes from its length.
    pub fn decode(bytes: &[u8]) -> Result<Self, CyclicDecodeError> {
        let got = bytes.len();
        let body = got.checked_sub(HEADER_LEN);
        match body {
            Some(body)
                if body % AXIS_RECORD_LEN == 0 && body / AXIS_RECORD_LEN <= MAX_OPEN_AXES =>
            {
                Self::decode_records(bytes, body / AXIS_RECORD_LEN)
            }
            _ => Err(CyclicDecodeError::BadLength { got }),
        }
    }

    /// Reads a packet that must hold exactly `open_axes` records, the number the init packet
    /// announced.
    pub fn decode_expecting(bytes: &[u8], open_axes: usize) -> Result<Self, CyclicDecodeError> {
        if open_axes > MAX_OPEN_AXES {
            return Err(CyclicDecodeError::TooManyAxes { open_axes });
        }
        let expected = cyclic_packet_len(open_axes);
        if bytes.len() != expected {
            return Err(CyclicDecodeError::WrongAxisCount {
                open_axes,
                expected,
                got: bytes.len(),
            });
        }
        Self::decode_records(bytes, open_axes)
    }

    /// `bytes` is known to be `12 + 36·open_axes` long, `open_axes ≤ 20`.
    fn decode_records(bytes: &[u8], open_axes: usize) -> Result<Self, CyclicDecodeError> {
        let mut records = [A::UNUSED; MAX_OPEN_AXES];
        for (i, (slot, chunk)) in records
            .iter_mut()
            .zip(bytes[HEADER_LEN..].chunks_exact(AXIS_RECORD_LEN))
            .enumerate()
        {
            let code = get_i32(chunk, 0);
            let mode = AxisMode::from_code(code).ok_or(CyclicDecodeError::UnknownMode {
                axis: i + 1,
                mode: code,
            })?;
            let values = std::array::from_fn(|k| get_f32(chunk, 4 + 4 * k));
            *slot = A::from_parts(mode, values);
        }
        Ok(Self {
            header: CyclicHeader::decode(bytes),
            records,
            open_axes,
        })
    }
}

/// Little-endian field access; callers guarantee the offsets lie inside the slice.
fn put_i32(out: &mut [u8], offset: usize, value: i32) {
    out[offset..offset + 4].copy_from_slice(&value.to_le_bytes());
}

fn put_f32(out: &mut [u8], offset: usize, value: f32) {
    out[offset..offset + 4].copy_from_slice(&value.to_le_bytes());
}

fn get_i32(bytes: &[u8], offset: usize) -> i32 {
    i32::from_le_bytes(field(bytes, offset))
}

fn get_f32(bytes: &[u8], offset: usize) -> f32 {
    f32::from_le_bytes(field(bytes, offset))
}

fn field(bytes: &[u8], offset: usize) -> [u8; 4] {
    let mut word = [0; 4];
    word.copy_from_slice(&bytes[offset..offset + 4]);
    word
}
