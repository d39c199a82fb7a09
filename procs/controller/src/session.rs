//! The PC side of C4G Open as a pure state machine: bytes in, reply bytes out, no sockets and no
//! clock (`shared_types::c4g` has the packets).
//!
//! Start-up after a C4G restart: the synchronisation packets (the C4G sends
//! `shared_types::c4g::SYNC_PACKETS_BEFORE_INIT`) are answered with a [`SYNC_REPLY_LEN`]-byte
//! buffer carrying the reply sequence; the init packet (sequence
//! `shared_types::c4g::INIT_SEQUENCE`, [`INIT_PACKET_LEN`] bytes) is sent back with its contents
//! and the reply sequence, and gives the open axes, the cycle time and the transmission
//! ([`CellTransmission`]); the next [`SYNC_PACKETS_AFTER_INIT`] packets are answered like the
//! first ones. An init packet arriving at any time (a client restart, mode 506) restarts the
//! exchange there. Then every cyclic packet yields a [`SessionEvent::Cycle`] with the measured
//! joints, and [`C4gSession::reply`] writes the answer: mode 4 (absolute position and velocity
//! in motor-side units, the velocity as the position step of one cycle) on the axes the C4G has
//! in mode 4; on any other axis the C4G's mode is echoed with its actual position as target and
//! no motion, so an axis entering mode 4 later starts from where it is.
//!
//! Following error: as the PC-side library does, each cyclic packet's actual position of every
//! cell axis in mode 4 (once the session has sent it a target) is compared with the target the
//! C4G reports it is following, which trails the session's by the transport delay; over the init
//! packet's threshold (gear rotations), the session reports it
//! ([`SessionEvent::Cycle::following_error`]) and from then on answers every axis with the
//! following-error state, mode 508, which makes the C4G drive off, until the C4G restarts its
//! handshake. An axis whose threshold is not a positive number is not checked.
//!
//! Shutdown: after [`C4gSession::request_exit`] every reply carries the arm status
//! [`STATUS_EXIT_FROM_OPEN`] and zero velocity; once the C4G reports all axes out of open mode the
//! session is [`C4gSession::is_closed`].

use crate::controller::MeasuredJoints;
use crate::limits::JointCommand;
use shared_types::c4g::{
    AxisMode, AxisRecord, AxisToC4g, CellTransmission, CyclicDecodeError, CyclicHeader,
    EncodeError, INIT_PACKET_LEN, InitDecodeError, InitPacket, MAX_OPEN_AXES, PacketFromC4g,
    PacketToC4g, STATUS_EXIT_FROM_OPEN, SYNC_PACKETS_AFTER_INIT, SYNC_REPLY_LEN, TransmissionError,
    cyclic_packet_len, reply_sequence,
};
use shared_types::kinematics::{AXES, JointVector};

/// Where the exchange is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SessionState {
    /// Answering synchronisation packets before the init packet (count so far).
    SyncBeforeInit(u32),
    /// Answering the synchronisation packets after the init packet (count so far).
    SyncAfterInit(u32),
    /// The cyclic exchange.
    Cyclic,
    /// The C4G has left open mode after our exit request.
    Closed,
}

/// What a received packet was.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SessionEvent {
    /// A start-up packet, already answered: the reply is the first `reply_len` bytes of the
    /// output buffer.
    Answered {
        /// Bytes to send.
        reply_len: usize,
    },
    /// An init packet during the cyclic exchange, already answered as [`Self::Answered`]: the
    /// C4G has restarted its handshake after a drive-off, with the arm braked where it stood,
    /// so every motion planned before is void.
    Restarted {
        /// Bytes to send.
        reply_len: usize,
    },
    /// A cyclic packet: compute the command and call [`C4gSession::reply`].
    Cycle {
        /// The joints the C4G measured.
        measured: MeasuredJoints,
        /// Every cell axis is in mode 4, so the command will be applied to all of them.
        all_absolute: bool,
        /// The following error this packet showed, reported once: the reply and every one
        /// after it carry mode 508 until the C4G restarts.
        following_error: Option<FollowingError>,
    },
}

/// A cell axis further from its target than the init packet's threshold allows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowingError {
    /// The axis, 1–7 (7 the track).
    pub axis: usize,
    /// |actual − target| (gear rotations).
    pub error_rev: f64,
    /// The threshold (gear rotations).
    pub threshold_rev: f64,
}

/// What went wrong with a packet.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SessionError {
    /// A packet too short to hold a sequence number.
    #[error("C4G session: packet of {got} bytes has no sequence number")]
    ShortPacket {
        /// Bytes received.
        got: usize,
    },
    /// The init packet could not be decoded.
    #[error("C4G session: {0}")]
    Init(#[from] InitDecodeError),
    /// The init packet does not describe the cell's seven axes.
    #[error("C4G session: {0}")]
    Transmission(#[from] TransmissionError),
    /// The init packet's cycle time is not positive.
    #[error("C4G session: init packet sample time {0} ms is not positive")]
    BadSampleTime(i32),
    /// A cyclic packet could not be decoded.
    #[error("C4G session: {0}")]
    Cyclic(#[from] CyclicDecodeError),
    /// The reply does not fit the output buffer.
    #[error("C4G session: {0}")]
    Encode(#[from] EncodeError),
    /// [`C4gSession::reply`] was called with no cyclic packet waiting for its answer.
    #[error("C4G session: no cyclic packet is waiting for a reply")]
    NothingToAnswer,
}

/// The PC side of one C4G Open connection.
#[derive(Debug, Clone)]
pub struct C4gSession {
    state: SessionState,
    open_axes: usize,
    /// Open index (record position) of cell axes 1–7.
    open_index: [usize; AXES],
    transmission: Option<CellTransmission>,
    cycle_secs: f64,
    pending: Option<PacketFromC4g>,
    exit_requested: bool,
    /// Last mode-4 target of each cell axis (gear rotations), `None` while not in mode 4.
    last_target_rev: [Option<f64>; AXES],
    /// The init packet's following-error threshold of each cell axis (gear rotations).
    following_error_threshold_rev: [f64; AXES],
    /// The following error found, until the C4G restarts.
    following_error: Option<FollowingError>,
}

impl Default for C4gSession {
    fn default() -> Self {
        Self::new()
    }
}

impl C4gSession {
    /// A session waiting for the C4G's first synchronisation packet.
    pub fn new() -> Self {
        Self {
            state: SessionState::SyncBeforeInit(0),
            open_axes: 0,
            open_index: [0; AXES],
            transmission: None,
            cycle_secs: 0.0,
            pending: None,
            exit_requested: false,
            last_target_rev: [None; AXES],
            following_error_threshold_rev: [f64::NAN; AXES],
            following_error: None,
        }
    }

    /// Whether a packet of `len` bytes could be one the session takes now: in the cyclic
    /// exchange a cyclic packet of its axes or an init packet (a restart), before it anything.
    /// A packet skipped unread because a newer one is queued behind it is stale if it could,
    /// malformed if it could not.
    pub fn could_take(&self, len: usize) -> bool {
        !matches!(self.state, SessionState::Cyclic)
            || len == INIT_PACKET_LEN
            || len == cyclic_packet_len(self.open_axes)
    }

    /// Where the exchange is.
    pub fn state(&self) -> SessionState {
        self.state
    }

    /// The cycle time announced by the init packet (s), 0 before it.
    pub fn cycle_secs(&self) -> f64 {
        self.cycle_secs
    }

    /// The transmission announced by the init packet.
    pub fn transmission(&self) -> Option<&CellTransmission> {
        self.transmission.as_ref()
    }

    /// Asks the C4G to leave open mode; bring the arm to rest first.
    pub fn request_exit(&mut self) {
        self.exit_requested = true;
    }

    /// The C4G has left open mode after [`C4gSession::request_exit`].
    pub fn is_closed(&self) -> bool {
        self.state == SessionState::Closed
    }

    /// Handles one packet from the C4G; start-up packets are answered into `out` at once.
    /// `out` must hold at least [`INIT_PACKET_LEN`] bytes.
    pub fn receive(&mut self, bytes: &[u8], out: &mut [u8]) -> Result<SessionEvent, SessionError> {
        if bytes.len() == INIT_PACKET_LEN {
            return self.answer_init(bytes, out);
        }
        match self.state {
            SessionState::SyncBeforeInit(count) => {
                let reply_len = answer_sync(bytes, out)?;
                self.state = SessionState::SyncBeforeInit(count.saturating_add(1));
                Ok(SessionEvent::Answered { reply_len })
            }
            SessionState::SyncAfterInit(count) => {
                let reply_len = answer_sync(bytes, out)?;
                self.state = if count + 1 >= SYNC_PACKETS_AFTER_INIT {
                    SessionState::Cyclic
                } else {
                    SessionState::SyncAfterInit(count + 1)
                };
                Ok(SessionEvent::Answered { reply_len })
            }
            SessionState::Cyclic | SessionState::Closed => self.receive_cyclic(bytes),
        }
    }

    fn answer_init(&mut self, bytes: &[u8], out: &mut [u8]) -> Result<SessionEvent, SessionError> {
        let restarted = matches!(self.state, SessionState::Cyclic | SessionState::Closed);
        let mut init = InitPacket::decode(bytes)?;
        let transmission = CellTransmission::from_init_packet(&init)?;
        if init.sample_time_ms <= 0 {
            return Err(SessionError::BadSampleTime(init.sample_time_ms));
        }
        for (axis, slot) in self.open_index.iter_mut().enumerate() {
            // from_init_packet checked that axes 1–7 of arm 1 are open.
            *slot = init.open_index(1, axis + 1).unwrap_or(axis);
        }
        self.open_axes = init.open_axes;
        self.transmission = Some(transmission);
        self.following_error_threshold_rev =
            std::array::from_fn(|i| f64::from(init.following_error_thresholds_rev[0][i]));
        self.following_error = None;
        self.last_target_rev = [None; AXES];
        self.cycle_secs = f64::from(init.sample_time_ms) * 1e-3;
        self.pending = None;
        init.seq = reply_sequence(init.seq);
        let reply_len = init.encode_into(out)?;
        self.state = SessionState::SyncAfterInit(0);
        Ok(if restarted {
            SessionEvent::Restarted { reply_len }
        } else {
            SessionEvent::Answered { reply_len }
        })
    }

    fn receive_cyclic(&mut self, bytes: &[u8]) -> Result<SessionEvent, SessionError> {
        let packet = PacketFromC4g::decode_expecting(bytes, self.open_axes)?;
        let transmission = self.transmission.ok_or(SessionError::NothingToAnswer)?;
        let axes = packet.axes();
        let mut motor_position = [0.0; AXES];
        let mut motor_rate = [0.0; AXES];
        let mut all_absolute = true;
        let mut all_out = true;
        let mut found = None;
        for (i, &index) in self.open_index.iter().enumerate() {
            let record = axes[index.min(axes.len().saturating_sub(1))];
            motor_position[i] = f64::from(record.actual_position_rev);
            let threshold_rev = self.following_error_threshold_rev[i];
            if self.last_target_rev[i].is_some()
                && record.mode == AxisMode::AbsolutePosition
                && threshold_rev > 0.0
                && found.is_none()
            {
                let error_rev = (motor_position[i] - f64::from(record.target_position_rev)).abs();
                if error_rev > threshold_rev {
                    found = Some(FollowingError {
                        axis: i + 1,
                        error_rev,
                        threshold_rev,
                    });
                }
            }
            motor_rate[i] = f64::from(record.actual_velocity_rev_per_cycle) / self.cycle_secs;
            all_absolute &= record.mode == AxisMode::AbsolutePosition;
            all_out &= matches!(
                record.mode,
                AxisMode::ExitFromOpen | AxisMode::C4gTrajectory
            );
        }
        if self.exit_requested && all_out {
            self.state = SessionState::Closed;
        }
        self.pending = Some(packet);
        let following_error = found.filter(|_| self.following_error.is_none());
        self.following_error = self.following_error.or(following_error);
        Ok(SessionEvent::Cycle {
            measured: MeasuredJoints {
                positions: JointVector::from(transmission.joints_from_motor(&motor_position)),
                velocities: JointVector::from(
                    transmission.joint_rates_from_motor_rates(&motor_rate),
                ),
            },
            all_absolute,
            following_error,
        })
    }

    /// Answers the cyclic packet of the last [`SessionEvent::Cycle`] into `out`, with `command`
    /// on the axes in mode 4 (`None`: hold them where they are). Returns the bytes to send.
    pub fn reply(
        &mut self,
        command: Option<&JointCommand>,
        out: &mut [u8],
    ) -> Result<usize, SessionError> {
        let received = self.pending.take().ok_or(SessionError::NothingToAnswer)?;
        let transmission = self.transmission.ok_or(SessionError::NothingToAnswer)?;
        let mut header = CyclicHeader {
            seq: reply_sequence(received.header.seq),
            status: 0,
            functionality: received.header.functionality,
        };
        if self.exit_requested {
            header.set_arm_status(1, STATUS_EXIT_FROM_OPEN);
        }
        let moving = command.filter(|_| !self.exit_requested);
        let motion = moving.map(|command| {
            let positions: [f64; AXES] = command.positions.into();
            let velocities: [f64; AXES] = command.velocities.into();
            let rate = transmission.motor_rates_from_joint_rates(&velocities);
            (
                transmission.motor_from_joints(&positions),
                rate.map(|r| r * self.cycle_secs),
            )
        });
        let mut records = [AxisToC4g::UNUSED; MAX_OPEN_AXES];
        // Every axis first gets its mode echoed and its actual position, no motion; that stays
        // for axes outside the cell's seven and for cell axes not in mode 4.
        for (slot, from) in records.iter_mut().zip(received.axes()) {
            slot.mode = from.mode;
            slot.target_position_rev = from.actual_position_rev;
        }
        for (i, &index) in self.open_index.iter().enumerate() {
            let Some(from) = received.axes().get(index) else {
                continue;
            };
            if self.following_error.is_some() {
                records[index].mode = AxisMode::FollowingError;
                self.last_target_rev[i] = None;
                continue;
            }
            if from.mode != AxisMode::AbsolutePosition {
                self.last_target_rev[i] = None;
                continue;
            }
            let slot = &mut records[index];
            let (target, rate) = match motion {
                Some((target, rate)) => (target[i], rate[i]),
                // Holding: the last target, or where the axis is if it just entered mode 4.
                None => (
                    self.last_target_rev[i].unwrap_or(f64::from(from.actual_position_rev)),
                    0.0,
                ),
            };
            slot.target_position_rev = target as f32;
            slot.target_velocity_rev_per_cycle = rate as f32;
            self.last_target_rev[i] = Some(target);
        }
        let packet = PacketToC4g::new(header, &records[..received.open_axes()])
            .map_err(|_| SessionError::NothingToAnswer)?;
        Ok(packet.encode_into(out)?)
    }
}

/// Answers a synchronisation packet: a [`SYNC_REPLY_LEN`]-byte buffer, zero but for the reply
/// sequence.
fn answer_sync(bytes: &[u8], out: &mut [u8]) -> Result<usize, SessionError> {
    let Some(seq_bytes) = bytes.get(..4) else {
        return Err(SessionError::ShortPacket { got: bytes.len() });
    };
    let Some(reply) = out.get_mut(..SYNC_REPLY_LEN) else {
        return Err(SessionError::Encode(EncodeError::BufferTooSmall {
            packet: "synchronisation reply",
            needed: SYNC_REPLY_LEN,
            got: out.len(),
        }));
    };
    let mut seq = [0u8; 4];
    seq.copy_from_slice(seq_bytes);
    reply.fill(0);
    reply[..4].copy_from_slice(&reply_sequence(i32::from_le_bytes(seq)).to_le_bytes());
    Ok(SYNC_REPLY_LEN)
}
