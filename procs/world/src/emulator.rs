//! The C4G side of C4G Open, as a state machine fed bytes: the C4G is the UDP client and sends a
//! packet every 2 ms cycle; the PC must answer each one within the cycle. When the packets go
//! out is the process's to decide: [`PacketSchedule`] holds one back while the physics is behind
//! the clock.
//!
//! Start-up ([`EmulatorPhase`]): [`SYNC_PACKETS_BEFORE_INIT`] synchronisation packets (sequence
//! 1…9), the [`INIT_PACKET_LEN`]-byte init packet at sequence [`INIT_SEQUENCE`](shared_types::c4g::INIT_SEQUENCE) announcing the
//! seven axes (modes, maps, transmission ratios, calibration, wrist coupling, following-error
//! thresholds, written by `CellTransmission::store_in`), [`SYNC_PACKETS_AFTER_INIT`] more
//! synchronisation packets, then cyclic packets with the actual positions and velocities in
//! motor-side units. Every packet's sequence is the previous one plus one. A start-up packet left
//! unanswered (or answered wrongly) restarts the handshake from the first synchronisation packet,
//! as a real C4G does: before any PC answers, the emulator keeps sending synchronisation packets.
//!
//! In the cyclic exchange, axes enter mode 4 at the cycles [`EmulatorConfig::mode4_entry_cycles`]
//! gives (a real C4G switches them one by one); before that an axis is in mode 0 and holds still.
//! A reply must carry [`reply_sequence`] of the packet it answers; its mode-4 targets are
//! converted to joint units and handed to the [`ArmModel`] at the next cycle boundary.
//!
//! Drive-off ([`DriveOffReason`]): the emulator leaves open mode (axes report mode 504, the arm
//! status is no longer "drive on"), the arm brakes to rest, and the reason names the axis and the
//! values, on: a missed reply deadline (see [`DeadlinePolicy`]), a following error over the
//! threshold, a target outside the position, velocity or acceleration limits, a reply whose mode
//! disagrees with the packet's, a drive-off or following-error request from the PC, or the PC's
//! exit-from-open status. Malformed, late, foreign-address and wrong-sequence packets are counted
//! and dropped ([`EmulatorCounters`]); nothing the PC sends can make the emulator panic.

mod config;
mod schedule;

pub use config::{DeadlinePolicy, EmulatorConfig, EmulatorCreateError, ParsePolicyError};
pub use schedule::PacketSchedule;

use crate::arm::{ArmModel, JointTarget};
use config::build_init_packet;
use shared_types::c4g::{
    AxisFromC4g, AxisMode, AxisRecord, CellTransmission, CyclicHeader, EncodeError,
    INIT_PACKET_LEN, InitPacket, PacketFromC4g, PacketToC4g, SEQUENCE_MAX, STATUS_DRIVE_ON,
    STATUS_EXIT_FROM_OPEN, SYNC_PACKETS_AFTER_INIT, SYNC_PACKETS_BEFORE_INIT, reply_sequence,
};
use shared_types::kinematics::{AXES, JointVector, LimitViolation};
use thiserror::Error;

/// Where the exchange is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EmulatorPhase {
    /// Synchronisation packets before the init packet: this many answered so far.
    SyncBeforeInit(u32),
    /// The init packet is out (or about to go out).
    Init,
    /// Synchronisation packets after the init packet: this many answered so far.
    SyncAfterInit(u32),
    /// The cyclic exchange: index of the current cycle (0 for the first cyclic packet).
    Cyclic(u32),
    /// Open mode was left; the arm brakes and stays at rest.
    DrivenOff,
}

/// Why the emulator left open mode.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum DriveOffReason {
    /// No valid reply before the deadline, more often in a row than the policy allows.
    #[error("no reply to {consecutive} consecutive cycles (policy {policy})")]
    MissedDeadline {
        /// Consecutive misses, this one included.
        consecutive: u32,
        /// The policy in force.
        policy: DeadlinePolicy,
    },
    /// |actual − target| exceeded the following-error threshold.
    #[error(
        "axis {axis} following error {error_rev} gear rotations over the threshold {threshold_rev}"
    )]
    FollowingError {
        /// Axis number (1–7).
        axis: usize,
        /// |actual − target| (gear rotations).
        error_rev: f64,
        /// Threshold (gear rotations).
        threshold_rev: f64,
    },
    /// A target lies outside the limits (joint units).
    #[error("target outside the limits: {0}")]
    TargetOutOfLimits(LimitViolation),
    /// The reply's mode for an axis is not the packet's.
    #[error("axis {axis} answered in mode {got} to a packet in mode {sent}")]
    ModeMismatch {
        /// Axis number (1–7).
        axis: usize,
        /// Mode code of the packet.
        sent: i32,
        /// Mode code of the reply.
        got: i32,
    },
    /// The PC asked for a drive-off (mode 505) or reported a following error (mode 508).
    #[error("the PC requested a drive-off on axis {axis} (mode {mode})")]
    Requested {
        /// Axis number (1–7).
        axis: usize,
        /// Mode code sent.
        mode: i32,
    },
    /// The PC's reply carried the exit-from-open status.
    #[error("the PC asked to leave open mode")]
    ExitRequested,
}

/// A drive-off and when it happened.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveOff {
    /// Time of the drive-off (ns).
    pub at_nanos: u64,
    /// Why.
    pub reason: DriveOffReason,
}

/// Counters of what the emulator saw; dropped packets never reach the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EmulatorCounters {
    /// Packets sent.
    pub sent: u64,
    /// Replies accepted.
    pub accepted: u64,
    /// Replies that were not a valid packet (length, layout, mode codes, init contents).
    pub malformed: u64,
    /// Replies that came after their deadline (dropped).
    pub late: u64,
    /// Packets from an address other than the PC's (dropped).
    pub foreign: u64,
    /// Replies whose sequence answers no packet of this cycle, or a second time (dropped).
    pub wrong_sequence: u64,
    /// Cycles of the cyclic exchange that ended without a valid reply.
    pub missed: u64,
    /// Handshakes restarted after a start-up packet went unanswered, once some had been.
    pub handshake_restarts: u64,
}

/// Why a reply was dropped.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ReplyError {
    /// Not a valid reply to what was sent.
    #[error("C4G emulator: malformed reply: {reason}")]
    Malformed {
        /// What was wrong.
        reason: String,
    },
    /// The reply came after the deadline of the packet it answers.
    #[error("C4G emulator: reply with sequence {seq} came {late_by_nanos} ns after its deadline")]
    Late {
        /// Sequence of the reply.
        seq: i32,
        /// How late (ns).
        late_by_nanos: u64,
    },
    /// The sequence answers no packet of this cycle, or this cycle was answered already.
    #[error("C4G emulator: reply with sequence {got}, expected {expected}")]
    WrongSequence {
        /// Sequence expected.
        expected: i32,
        /// Sequence received.
        got: i32,
    },
    /// Nothing was sent yet.
    #[error("C4G emulator: reply before any packet was sent")]
    NothingSent,
}

/// What an accepted reply did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReplyEffect {
    /// A start-up packet was answered.
    Handshake,
    /// A cyclic target was accepted; it reaches the arm at the next cycle boundary.
    Target,
    /// The reply made the emulator leave open mode.
    DroveOff(DriveOffReason),
    /// Open mode was left already; the reply changes nothing.
    Ignored,
}

/// The emulated C4G, owning the arm it drives.
#[derive(Debug, Clone)]
pub struct C4gEmulator {
    config: EmulatorConfig,
    arm: ArmModel,
    init: InitPacket,
    /// A cyclic packet with seven records, filled in for every packet.
    template: PacketFromC4g,
    threshold_rev: [f64; AXES],
    cycle_nanos: u64,
    phase: EmulatorPhase,
    next_seq: i32,
    /// Sequence and send time of the latest packet, and whether it was answered.
    outstanding: Option<Outstanding>,
    /// Accepted target of the current cycle, handed to the arm at the next boundary.
    accepted: Option<JointTarget>,
    /// Target of the previous cycle, held on a tolerated miss and used for the acceleration check.
    last_target: JointTarget,
    /// Modes sent in the latest cyclic packet.
    sent_modes: [AxisMode; AXES],
    consecutive_misses: u32,
    counters: EmulatorCounters,
    drive_offs: Vec<DriveOff>,
}

#[derive(Debug, Clone, Copy)]
struct Outstanding {
    seq: i32,
    sent_nanos: u64,
    answered: bool,
}

impl C4gEmulator {
    /// An emulator at the start of its handshake, driving `arm`.
    ///
    /// # Errors
    /// See [`EmulatorCreateError`].
    pub fn new(config: EmulatorConfig, arm: ArmModel) -> Result<Self, EmulatorCreateError> {
        if config.cycle_ms == 0 {
            return Err(EmulatorCreateError::Cycle);
        }
        if !(config.limit_margin.is_finite() && config.limit_margin >= 0.0) {
            return Err(EmulatorCreateError::Margin(config.limit_margin));
        }
        for (i, &value) in config.following_error_threshold.iter().enumerate() {
            if !(value.is_finite() && value > 0.0) {
                return Err(EmulatorCreateError::Threshold { axis: i + 1, value });
            }
        }
        let init = build_init_packet(&config);
        // Validates ratios, calibration and coupling exactly as the PC will read them.
        CellTransmission::from_init_packet(&init)?;
        let threshold_rev =
            std::array::from_fn(|i| f64::from(init.following_error_thresholds_rev[0][i]));
        let template = PacketFromC4g::new(CyclicHeader::default(), &[AxisFromC4g::UNUSED; AXES])?;
        let hold = JointTarget::hold(*arm.positions());
        Ok(Self {
            template,
            cycle_nanos: u64::from(config.cycle_ms) * 1_000_000,
            config,
            arm,
            init,
            threshold_rev,
            phase: EmulatorPhase::SyncBeforeInit(0),
            next_seq: 1,
            outstanding: None,
            accepted: None,
            last_target: hold,
            sent_modes: [AxisMode::C4gTrajectory; AXES],
            consecutive_misses: 0,
            counters: EmulatorCounters::default(),
            drive_offs: Vec::new(),
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &EmulatorConfig {
        &self.config
    }

    /// The init packet this emulator sends (sequence [`INIT_SEQUENCE`](shared_types::c4g::INIT_SEQUENCE)).
    #[must_use]
    pub fn init_packet(&self) -> &InitPacket {
        &self.init
    }

    /// The cycle time (ns).
    #[must_use]
    pub fn cycle_nanos(&self) -> u64 {
        self.cycle_nanos
    }

    /// The arm behind the C4G.
    #[must_use]
    pub fn arm(&self) -> &ArmModel {
        &self.arm
    }

    /// The arm, to advance it in time (the cell does, at every physics step).
    pub fn arm_mut(&mut self) -> &mut ArmModel {
        &mut self.arm
    }

    /// Where the exchange is.
    #[must_use]
    pub fn phase(&self) -> EmulatorPhase {
        self.phase
    }

    /// What was counted so far.
    #[must_use]
    pub fn counters(&self) -> &EmulatorCounters {
        &self.counters
    }

    /// Every drive-off so far, oldest first.
    #[must_use]
    pub fn drive_offs(&self) -> &[DriveOff] {
        &self.drive_offs
    }

    /// The packet written last left at `sent_nanos`, later than the cycle it was written for: a
    /// real C4G sends on its tick, this one may send behind its own physics, and its lateness
    /// is not the PC's to answer for. The reply's cycle runs from here.
    pub fn packet_left_at(&mut self, sent_nanos: u64) {
        if let Some(outstanding) = self.outstanding.as_mut() {
            outstanding.sent_nanos = outstanding.sent_nanos.max(sent_nanos);
        }
    }

    /// Counts a packet that came from an address other than the PC's; it is dropped.
    pub fn count_foreign(&mut self) {
        self.counters.foreign += 1;
    }

    /// Restarts the C4G after a drive-off (or at any time): the handshake begins again and the
    /// arm holds where it is.
    pub fn restart(&mut self) {
        self.phase = EmulatorPhase::SyncBeforeInit(0);
        self.next_seq = 1;
        self.outstanding = None;
        self.accepted = None;
        self.consecutive_misses = 0;
        self.arm.hold_here();
        self.last_target = JointTarget::hold(*self.arm.positions());
    }

    /// Closes the cycle that just ended and writes the packet of the cycle starting at
    /// `now_nanos` into `out` (at least [`INIT_PACKET_LEN`] bytes); returns its length. Call it
    /// once per cycle, after advancing the arm to `now_nanos`.
    ///
    /// # Errors
    /// [`EncodeError::BufferTooSmall`] if `out` cannot hold the packet.
    pub fn packet(&mut self, now_nanos: u64, out: &mut [u8]) -> Result<usize, EncodeError> {
        self.close_cycle(now_nanos);
        let seq = self.next_seq;
        let len = match self.phase {
            EmulatorPhase::Init => {
                let mut init = self.init;
                init.seq = seq;
                init.encode_into(out)?
            }
            EmulatorPhase::SyncBeforeInit(_) | EmulatorPhase::SyncAfterInit(_) => {
                let modes = [AxisMode::C4gTrajectory; AXES];
                self.cyclic_packet(seq, 0, &modes).encode_into(out)?
            }
            EmulatorPhase::Cyclic(cycle) => {
                let modes = std::array::from_fn(|i| {
                    if cycle >= self.config.mode4_entry_cycles[i] {
                        AxisMode::AbsolutePosition
                    } else {
                        AxisMode::C4gTrajectory
                    }
                });
                self.sent_modes = modes;
                self.cyclic_packet(seq, i32::from(STATUS_DRIVE_ON), &modes)
                    .encode_into(out)?
            }
            EmulatorPhase::DrivenOff => {
                let modes = [AxisMode::ExitFromOpen; AXES];
                self.cyclic_packet(seq, 0, &modes).encode_into(out)?
            }
        };
        self.outstanding = Some(Outstanding {
            seq,
            sent_nanos: now_nanos,
            answered: false,
        });
        self.next_seq = if seq >= SEQUENCE_MAX { 1 } else { seq + 1 };
        self.counters.sent += 1;
        Ok(len)
    }

    /// Handles a reply from the PC received at `now_nanos`.
    ///
    /// # Errors
    /// See [`ReplyError`]; every error is counted and the reply dropped.
    pub fn receive(&mut self, bytes: &[u8], now_nanos: u64) -> Result<ReplyEffect, ReplyError> {
        let result = self.check_and_apply(bytes, now_nanos);
        match &result {
            Ok(_) => self.counters.accepted += 1,
            Err(ReplyError::Malformed { .. }) => self.counters.malformed += 1,
            Err(ReplyError::Late { .. }) => self.counters.late += 1,
            Err(ReplyError::WrongSequence { .. } | ReplyError::NothingSent) => {
                self.counters.wrong_sequence += 1;
            }
        }
        result
    }

    fn check_and_apply(&mut self, bytes: &[u8], now_nanos: u64) -> Result<ReplyEffect, ReplyError> {
        let Some(outstanding) = self.outstanding else {
            return Err(ReplyError::NothingSent);
        };
        let Some(seq_bytes) = bytes.get(..4) else {
            return Err(malformed(format!(
                "{} bytes hold no sequence number",
                bytes.len()
            )));
        };
        let got = i32::from_le_bytes([seq_bytes[0], seq_bytes[1], seq_bytes[2], seq_bytes[3]]);
        let expected = reply_sequence(outstanding.seq);
        if got != expected || outstanding.answered {
            return Err(ReplyError::WrongSequence { expected, got });
        }
        let deadline = outstanding.sent_nanos + self.cycle_nanos;
        if now_nanos >= deadline {
            return Err(ReplyError::Late {
                seq: got,
                late_by_nanos: now_nanos - deadline,
            });
        }
        let effect = match self.phase {
            EmulatorPhase::SyncBeforeInit(_) | EmulatorPhase::SyncAfterInit(_) => {
                if bytes.len() == INIT_PACKET_LEN {
                    return Err(malformed(
                        "an init-sized answer to a synchronisation packet",
                    ));
                }
                ReplyEffect::Handshake
            }
            EmulatorPhase::Init => {
                let mut echo = self.init;
                echo.seq = expected;
                let mut expected_bytes = [0u8; INIT_PACKET_LEN];
                echo.encode_into(&mut expected_bytes)
                    .map_err(|e| malformed(e.to_string()))?;
                if bytes != expected_bytes.as_slice() {
                    return Err(malformed(format!(
                        "the init packet did not come back unchanged ({} bytes)",
                        bytes.len()
                    )));
                }
                ReplyEffect::Handshake
            }
            EmulatorPhase::Cyclic(_) => self.apply_cyclic(bytes, now_nanos)?,
            EmulatorPhase::DrivenOff => ReplyEffect::Ignored,
        };
        if let Some(o) = self.outstanding.as_mut() {
            o.answered = true;
        }
        Ok(effect)
    }

    fn apply_cyclic(&mut self, bytes: &[u8], now_nanos: u64) -> Result<ReplyEffect, ReplyError> {
        let reply =
            PacketToC4g::decode_expecting(bytes, AXES).map_err(|e| malformed(e.to_string()))?;
        if reply.header.arm_status(1) == Some(STATUS_EXIT_FROM_OPEN) {
            return Ok(self.drive_off(DriveOffReason::ExitRequested, now_nanos));
        }
        let records = reply.axes();
        let mut motor_position = [0.0; AXES];
        let mut motor_rate = [0.0; AXES];
        for (i, record) in records.iter().enumerate() {
            let sent = self.sent_modes[i];
            if matches!(
                record.mode,
                AxisMode::DriveOffRequest | AxisMode::FollowingError
            ) {
                let reason = DriveOffReason::Requested {
                    axis: i + 1,
                    mode: record.mode.code(),
                };
                return Ok(self.drive_off(reason, now_nanos));
            }
            if record.mode != sent {
                let reason = DriveOffReason::ModeMismatch {
                    axis: i + 1,
                    sent: sent.code(),
                    got: record.mode.code(),
                };
                return Ok(self.drive_off(reason, now_nanos));
            }
            motor_position[i] = f64::from(record.target_position_rev);
            motor_rate[i] = f64::from(record.target_velocity_rev_per_cycle) * 1e3
                / f64::from(self.config.cycle_ms);
        }
        if motor_position
            .iter()
            .chain(&motor_rate)
            .any(|v| !v.is_finite())
        {
            return Err(malformed("a target is not finite"));
        }
        let t = &self.config.transmission;
        let commanded = JointTarget {
            positions: JointVector::from(t.joints_from_motor(&motor_position)),
            velocities: JointVector::from(t.joint_rates_from_motor_rates(&motor_rate)),
        };
        // Axes not in mode 4 keep their C4G target (holding still).
        let mut target = self.last_target;
        for i in 0..AXES {
            if self.sent_modes[i] == AxisMode::AbsolutePosition {
                target.positions[i] = commanded.positions[i];
                target.velocities[i] = commanded.velocities[i];
            }
        }
        if let Err(violation) = self.check_limits(&target) {
            return Ok(self.drive_off(DriveOffReason::TargetOutOfLimits(violation), now_nanos));
        }
        self.accepted = Some(target);
        Ok(ReplyEffect::Target)
    }

    /// Position, velocity (with margin) and acceleration (with margin, from the change of the
    /// target velocity over the cycles since the previous target) limits.
    fn check_limits(&self, target: &JointTarget) -> Result<(), LimitViolation> {
        let robot = self.arm.robot();
        robot.check_positions(&target.positions)?;
        let margin = 1.0 + self.config.limit_margin;
        let cycles = f64::from(self.consecutive_misses + 1);
        let dt = cycles * f64::from(self.config.cycle_ms) * 1e-3;
        let acceleration = (target.velocities - self.last_target.velocities) / dt;
        let checks = [
            (
                shared_types::kinematics::LimitedQuantity::Velocity,
                &target.velocities,
                robot.velocity_max(),
            ),
            (
                shared_types::kinematics::LimitedQuantity::Acceleration,
                &acceleration,
                robot.acceleration_max(),
            ),
        ];
        for (quantity, values, max) in checks {
            for i in 0..AXES {
                let limit = max[i] * margin;
                if values[i].is_nan() || values[i].abs() > limit {
                    return Err(LimitViolation {
                        axis: i + 1,
                        quantity,
                        value: values[i],
                        allowed_min: -limit,
                        allowed_max: limit,
                    });
                }
            }
        }
        Ok(())
    }

    fn drive_off(&mut self, reason: DriveOffReason, now_nanos: u64) -> ReplyEffect {
        self.phase = EmulatorPhase::DrivenOff;
        self.accepted = None;
        self.arm.brake();
        self.drive_offs.push(DriveOff {
            at_nanos: now_nanos,
            reason,
        });
        ReplyEffect::DroveOff(reason)
    }

    /// Ends the cycle of the outstanding packet: the handshake advances or restarts; in the
    /// cyclic exchange the following error is checked, then the accepted target (or, on a
    /// tolerated miss, the last one) goes to the arm.
    fn close_cycle(&mut self, now_nanos: u64) {
        let answered = self.outstanding.is_some_and(|o| o.answered);
        match self.phase {
            EmulatorPhase::SyncBeforeInit(count) => {
                if self.outstanding.is_none() {
                    return;
                }
                if !answered {
                    self.restart_handshake(count > 0);
                } else if count + 1 >= SYNC_PACKETS_BEFORE_INIT {
                    self.phase = EmulatorPhase::Init;
                } else {
                    self.phase = EmulatorPhase::SyncBeforeInit(count + 1);
                }
            }
            EmulatorPhase::Init => {
                if answered {
                    self.phase = EmulatorPhase::SyncAfterInit(0);
                } else {
                    self.restart_handshake(true);
                }
            }
            EmulatorPhase::SyncAfterInit(count) => {
                if !answered {
                    self.restart_handshake(true);
                } else if count + 1 >= SYNC_PACKETS_AFTER_INIT {
                    self.phase = EmulatorPhase::Cyclic(0);
                    self.arm.hold_here();
                    self.last_target = JointTarget::hold(*self.arm.positions());
                    self.consecutive_misses = 0;
                } else {
                    self.phase = EmulatorPhase::SyncAfterInit(count + 1);
                }
            }
            EmulatorPhase::Cyclic(cycle) => {
                if let Some(reason) = self.following_error() {
                    self.drive_off(reason, now_nanos);
                    return;
                }
                match self.accepted.take() {
                    Some(target) => {
                        self.consecutive_misses = 0;
                        self.last_target = target;
                        self.arm.command(target);
                    }
                    None => {
                        self.counters.missed += 1;
                        self.consecutive_misses += 1;
                        let tolerated = match self.config.policy {
                            DeadlinePolicy::Strict => 0,
                            DeadlinePolicy::Tolerate { consecutive } => consecutive,
                        };
                        if self.consecutive_misses > tolerated {
                            let reason = DriveOffReason::MissedDeadline {
                                consecutive: self.consecutive_misses,
                                policy: self.config.policy,
                            };
                            self.drive_off(reason, now_nanos);
                            return;
                        }
                        self.arm.command(self.last_target);
                    }
                }
                self.phase = EmulatorPhase::Cyclic(cycle.saturating_add(1));
            }
            EmulatorPhase::DrivenOff => {}
        }
    }

    fn restart_handshake(&mut self, had_progress: bool) {
        if had_progress {
            self.counters.handshake_restarts += 1;
        }
        self.phase = EmulatorPhase::SyncBeforeInit(0);
        self.next_seq = 1;
    }

    /// |motor(actual) − motor(active target)| against the thresholds, in gear rotations.
    fn following_error(&self) -> Option<DriveOffReason> {
        let t = &self.config.transmission;
        let actual = t.motor_from_joints(&(*self.arm.positions()).into());
        let target = t.motor_from_joints(&self.arm.active_target().positions.into());
        (0..AXES).find_map(|i| {
            let error_rev = (actual[i] - target[i]).abs();
            (error_rev > self.threshold_rev[i]).then_some(DriveOffReason::FollowingError {
                axis: i + 1,
                error_rev,
                threshold_rev: self.threshold_rev[i],
            })
        })
    }

    fn cyclic_packet(&self, seq: i32, status: i32, modes: &[AxisMode; AXES]) -> PacketFromC4g {
        let t = &self.config.transmission;
        let cycle_s = f64::from(self.config.cycle_ms) * 1e-3;
        let actual = t.motor_from_joints(&(*self.arm.positions()).into());
        let rate = t.motor_rates_from_joint_rates(&(*self.arm.velocities()).into());
        let target = t.motor_from_joints(&self.arm.active_target().positions.into());
        let target_rate =
            t.motor_rates_from_joint_rates(&self.arm.active_target().velocities.into());
        let mut packet = self.template;
        packet.header = CyclicHeader {
            seq,
            status,
            functionality: 0,
        };
        for (i, record) in packet.axes_mut().iter_mut().enumerate() {
            *record = AxisFromC4g {
                mode: modes[i],
                target_position_rev: target[i] as f32,
                target_velocity_rev_per_cycle: (target_rate[i] * cycle_s) as f32,
                actual_position_rev: actual[i] as f32,
                actual_velocity_rev_per_cycle: (rate[i] * cycle_s) as f32,
                ..AxisFromC4g::UNUSED
            };
        }
        packet
    }
}

fn malformed(reason: impl Into<String>) -> ReplyError {
    ReplyError::Malformed {
        reason: reason.into(),
    }
}
