//! The C4G session driven by a scripted peer playing the C4G: handshake, cyclic replies in
//! mode 4, leaving open mode.

use approx::assert_relative_eq;
use controller::session::SessionState;
use controller::{C4gSession, JointCommand, SessionEvent};
use shared_types::c4g::{
    AxisFromC4g, AxisMode, CellTransmission, CyclicHeader, INIT_PACKET_LEN, INIT_SEQUENCE,
    InitPacket, PacketFromC4g, PacketToC4g, STATUS_DRIVE_ON, STATUS_EXIT_FROM_OPEN,
    SYNC_PACKETS_AFTER_INIT, SYNC_PACKETS_BEFORE_INIT, SYNC_REPLY_LEN, cyclic_packet_len,
    reply_sequence,
};
use shared_types::kinematics::{AXES, JointVector};

/// Values exact in f32, the wire type, so what the session reads back compares exactly.
fn transmission() -> CellTransmission {
    CellTransmission {
        transmission_ratio: [100.0, 120.0, 90.0, 60.0, 50.0, 40.0, 200.0],
        calibration_rev: [1.5, -2.0, 0.25, 3.0, 0.0, 1.0, 10.0],
        k54: 0.125,
        k64: 0.015625,
        k65: 0.0625,
    }
}

/// The C4G side: sends what a C4G sends and follows the targets it receives exactly.
struct ScriptedC4g {
    seq: i32,
    transmission: CellTransmission,
    motor_position_rev: [f64; AXES],
    /// The target each axis follows, reported back in every packet.
    target_rev: [f64; AXES],
    modes: [AxisMode; AXES],
    /// Following-error thresholds its init packet announces (gear rotations; NaN: none).
    thresholds_rev: [f32; AXES],
}

impl ScriptedC4g {
    fn new(joints: [f64; AXES]) -> Self {
        let transmission = transmission();
        Self {
            seq: 0,
            motor_position_rev: transmission.motor_from_joints(&joints),
            target_rev: transmission.motor_from_joints(&joints),
            transmission,
            modes: [AxisMode::DrivingOn; AXES],
            thresholds_rev: [f32::NAN; AXES],
        }
    }

    fn next_seq(&mut self) -> i32 {
        self.seq = reply_sequence(self.seq);
        self.seq
    }

    fn sync_packet(&mut self) -> Vec<u8> {
        let mut bytes = vec![0u8; cyclic_packet_len(AXES)];
        bytes[..4].copy_from_slice(&self.next_seq().to_le_bytes());
        bytes
    }

    fn init_packet(&mut self) -> (InitPacket, Vec<u8>) {
        let mut init = InitPacket::empty();
        init.seq = self.next_seq();
        init.sample_time_ms = 2;
        self.transmission.store_in(&mut init);
        init.following_error_thresholds_rev[0][..AXES].copy_from_slice(&self.thresholds_rev);
        for mode in init.axis_modes[0].iter_mut().take(AXES) {
            *mode = AxisMode::AbsolutePosition.code();
        }
        let mut bytes = vec![0u8; INIT_PACKET_LEN];
        init.encode_into(&mut bytes).unwrap();
        (init, bytes)
    }

    fn cyclic_packet(&mut self) -> Vec<u8> {
        let mut header = CyclicHeader {
            seq: self.next_seq(),
            ..CyclicHeader::default()
        };
        header.set_arm_status(1, STATUS_DRIVE_ON);
        let axes: Vec<AxisFromC4g> = (0..AXES)
            .map(|i| AxisFromC4g {
                mode: self.modes[i],
                target_position_rev: self.target_rev[i] as f32,
                target_velocity_rev_per_cycle: 0.0,
                actual_position_rev: self.motor_position_rev[i] as f32,
                actual_velocity_rev_per_cycle: 0.0,
                target_current_a: 0.0,
                extra: [0.0; 3],
            })
            .collect();
        let packet = PacketFromC4g::new(header, &axes).unwrap();
        let mut bytes = vec![0u8; packet.encoded_len()];
        packet.encode_into(&mut bytes).unwrap();
        bytes
    }

    /// Applies a reply as a C4G in mode 4 would, checking its sequence.
    fn apply(&mut self, reply: &[u8]) -> PacketToC4g {
        let packet = PacketToC4g::decode_expecting(reply, AXES).unwrap();
        assert_eq!(packet.header.seq, reply_sequence(self.seq));
        for (i, axis) in packet.axes().iter().enumerate() {
            if axis.mode == AxisMode::AbsolutePosition {
                self.target_rev[i] = f64::from(axis.target_position_rev);
                self.motor_position_rev[i] = self.target_rev[i];
            }
        }
        packet
    }

    fn joints(&self) -> [f64; AXES] {
        self.transmission
            .joints_from_motor(&self.motor_position_rev)
    }
}

fn handshake(sut: &mut C4gSession, peer: &mut ScriptedC4g, out: &mut [u8]) -> InitPacket {
    for _ in 0..SYNC_PACKETS_BEFORE_INIT {
        let packet = peer.sync_packet();
        let event = sut.receive(&packet, out).unwrap();
        assert_eq!(
            event,
            SessionEvent::Answered {
                reply_len: SYNC_REPLY_LEN
            }
        );
        let seq = i32::from_le_bytes(out[..4].try_into().unwrap());
        assert_eq!(seq, reply_sequence(peer.seq));
    }
    let (init, bytes) = peer.init_packet();
    assert_eq!(init.seq, INIT_SEQUENCE);
    let event = sut.receive(&bytes, out).unwrap();
    assert_eq!(
        event,
        SessionEvent::Answered {
            reply_len: INIT_PACKET_LEN
        }
    );
    let echoed = InitPacket::decode(&out[..INIT_PACKET_LEN]).unwrap();
    assert_eq!(echoed.seq, INIT_SEQUENCE + 1);
    // Contents echoed byte for byte (NaNs included) after the sequence number.
    assert_eq!(&out[4..INIT_PACKET_LEN], &bytes[4..], "contents echoed");
    for _ in 0..SYNC_PACKETS_AFTER_INIT {
        let packet = peer.sync_packet();
        let event = sut.receive(&packet, out).unwrap();
        assert_eq!(
            event,
            SessionEvent::Answered {
                reply_len: SYNC_REPLY_LEN
            }
        );
    }
    assert_eq!(sut.state(), SessionState::Cyclic);
    init
}

#[test]
fn handshake_echoes_sync_and_init_then_answers_cycles() {
    let start = [0.1, 0.3, -1.2, 0.2, 0.7, -0.4, 0.25];
    let mut peer = ScriptedC4g::new(start);
    let mut sut = C4gSession::new();
    let mut out = vec![0u8; INIT_PACKET_LEN];
    // Before the cyclic exchange any packet may be a sync packet.
    assert!(sut.could_take(3));
    handshake(&mut sut, &mut peer, &mut out);
    assert_relative_eq!(sut.cycle_secs(), 0.002);
    assert_eq!(sut.transmission(), Some(&transmission()));
    // In it, a cyclic packet of the seven axes, or an init packet (a restart), and nothing else.
    assert!(sut.could_take(cyclic_packet_len(AXES)));
    assert!(sut.could_take(INIT_PACKET_LEN));
    assert!(!sut.could_take(cyclic_packet_len(AXES) + 5));
    assert!(!sut.could_take(3));
}

#[test]
fn mode_4_replies_carry_the_command_in_motor_units_and_measured_joints_round_trip() {
    let start = [0.1, 0.3, -1.2, 0.2, 0.7, -0.4, 0.25];
    let mut peer = ScriptedC4g::new(start);
    let mut sut = C4gSession::new();
    let mut out = vec![0u8; INIT_PACKET_LEN];
    handshake(&mut sut, &mut peer, &mut out);

    // First cycle: drives still coming on; every axis is held where it is.
    let packet = peer.cyclic_packet();
    let SessionEvent::Cycle {
        measured,
        all_absolute,
        following_error: None,
    } = sut.receive(&packet, &mut out).unwrap()
    else {
        panic!("expected a cycle");
    };
    assert!(!all_absolute);
    assert_relative_eq!(measured.positions, JointVector::from(start), epsilon = 1e-5);
    let len = sut.reply(None, &mut out).unwrap();
    let reply = peer.apply(&out[..len]);
    for axis in reply.axes() {
        assert_eq!(axis.mode, AxisMode::DrivingOn, "mode echoed");
        assert_eq!(axis.target_velocity_rev_per_cycle, 0.0);
    }

    // Axes enter mode 4 on different cycles: the track last.
    peer.modes = [AxisMode::AbsolutePosition; AXES];
    peer.modes[6] = AxisMode::DrivingOn;
    let mut q = JointVector::from(start);
    let q_dot = JointVector::from([0.5, -0.2, 0.3, 1.0, -0.8, 2.0, 0.1]);
    for cycle in 0..20 {
        if cycle == 5 {
            peer.modes[6] = AxisMode::AbsolutePosition;
        }
        let packet = peer.cyclic_packet();
        let SessionEvent::Cycle { measured, .. } = sut.receive(&packet, &mut out).unwrap() else {
            panic!("expected a cycle");
        };
        // What the session measured is what the peer holds, converted independently.
        assert_relative_eq!(
            measured.positions,
            JointVector::from(peer.joints()),
            epsilon = 1e-5
        );
        if cycle >= 5 {
            q += q_dot * 0.002;
        } else {
            // Move the arm axes only while the track is not in mode 4.
            let mut step = q_dot * 0.002;
            step[6] = 0.0;
            q += step;
        }
        let command = JointCommand {
            positions: q,
            velocities: q_dot,
        };
        let len = sut.reply(Some(&command), &mut out).unwrap();
        let reply = peer.apply(&out[..len]);
        let expected_motor = transmission().motor_from_joints(&q.into());
        let expected_rate = transmission().motor_rates_from_joint_rates(&q_dot.into());
        for (i, axis) in reply.axes().iter().enumerate() {
            if i == 6 && cycle < 5 {
                assert_eq!(axis.mode, AxisMode::DrivingOn);
                continue;
            }
            assert_eq!(axis.mode, AxisMode::AbsolutePosition);
            assert_relative_eq!(
                f64::from(axis.target_position_rev),
                expected_motor[i],
                max_relative = 1e-6
            );
            assert_relative_eq!(
                f64::from(axis.target_velocity_rev_per_cycle),
                expected_rate[i] * 0.002,
                max_relative = 1e-6
            );
        }
    }
    // The peer followed the commands: joints converted back equal the command.
    assert_relative_eq!(JointVector::from(peer.joints()), q, epsilon = 1e-4);
}

#[test]
fn exit_request_holds_still_flags_the_arm_and_closes_when_the_c4g_leaves() {
    let start = [0.0, 0.2, -1.0, 0.0, 0.5, 0.0, 0.0];
    let mut peer = ScriptedC4g::new(start);
    peer.modes = [AxisMode::AbsolutePosition; AXES];
    let mut sut = C4gSession::new();
    let mut out = vec![0u8; INIT_PACKET_LEN];
    handshake(&mut sut, &mut peer, &mut out);
    let packet = peer.cyclic_packet();
    sut.receive(&packet, &mut out).unwrap();
    let command = JointCommand {
        positions: JointVector::from(start),
        velocities: JointVector::zeros(),
    };
    let len = sut.reply(Some(&command), &mut out).unwrap();
    let held = peer.apply(&out[..len]);

    sut.request_exit();
    for _ in 0..3 {
        let packet = peer.cyclic_packet();
        sut.receive(&packet, &mut out).unwrap();
        let len = sut.reply(Some(&command), &mut out).unwrap();
        let reply = peer.apply(&out[..len]);
        assert_eq!(reply.header.arm_status(1), Some(STATUS_EXIT_FROM_OPEN));
        for (axis, before) in reply.axes().iter().zip(held.axes()) {
            assert_eq!(axis.target_velocity_rev_per_cycle, 0.0);
            assert_eq!(axis.target_position_rev, before.target_position_rev);
        }
        assert!(!sut.is_closed());
    }
    peer.modes = [AxisMode::ExitFromOpen; AXES];
    let packet = peer.cyclic_packet();
    sut.receive(&packet, &mut out).unwrap();
    sut.reply(None, &mut out).unwrap();
    assert!(sut.is_closed());
}

#[test]
fn a_client_restart_init_packet_restarts_the_handshake_and_bad_packets_are_errors() {
    let mut peer = ScriptedC4g::new([0.0; AXES]);
    let mut sut = C4gSession::new();
    let mut out = vec![0u8; INIT_PACKET_LEN];
    // Init packet first (client restart): accepted without sync packets.
    let (_, bytes) = peer.init_packet();
    assert!(matches!(
        sut.receive(&bytes, &mut out),
        Ok(SessionEvent::Answered { .. })
    ));
    assert_eq!(sut.state(), SessionState::SyncAfterInit(0));
    // A sync packet too short for a sequence number.
    assert!(sut.receive(&[1, 2], &mut out).is_err());
    for _ in 0..SYNC_PACKETS_AFTER_INIT {
        let packet = peer.sync_packet();
        sut.receive(&packet, &mut out).unwrap();
    }
    // A cyclic packet with the wrong number of axes.
    assert!(sut.receive(&[0u8; 48], &mut out).is_err());
    // A reply with nothing to answer.
    assert!(sut.reply(None, &mut out).is_err());
}

/// After a drive-off the C4G brakes the arm and starts its handshake again: the init packet
/// that arrives during the cyclic exchange is answered, and reported as a restart so that the
/// controller drops the motion it had planned.
#[test]
fn an_init_packet_during_the_cyclic_exchange_is_reported_as_a_restart() {
    let mut peer = ScriptedC4g::new([0.2; AXES]);
    let mut sut = C4gSession::new();
    let mut out = vec![0u8; INIT_PACKET_LEN];
    handshake(&mut sut, &mut peer, &mut out);
    let packet = peer.cyclic_packet();
    assert!(matches!(
        sut.receive(&packet, &mut out),
        Ok(SessionEvent::Cycle { .. })
    ));
    let (init, bytes) = peer.init_packet();
    assert_eq!(
        sut.receive(&bytes, &mut out).unwrap(),
        SessionEvent::Restarted {
            reply_len: INIT_PACKET_LEN
        }
    );
    assert_eq!(sut.state(), SessionState::SyncAfterInit(0));
    let echoed = InitPacket::decode(&out[..INIT_PACKET_LEN]).unwrap();
    assert_eq!(echoed.seq, reply_sequence(init.seq));
}

/// Whether every axis of `reply` is in `mode`.
fn all_in(reply: &PacketToC4g, mode: AxisMode) -> bool {
    reply.axes().iter().all(|a| a.mode == mode)
}

#[test]
fn an_axis_beyond_its_following_error_threshold_is_reported_once_and_answered_with_mode_508() {
    let start = [0.1, 0.3, -1.2, 0.2, 0.7, -0.4, 0.25];
    let mut peer = ScriptedC4g::new(start);
    let mut sut = C4gSession::new();
    let mut out = vec![0u8; INIT_PACKET_LEN];
    // Thresholds of 0.5 gear rotations on every axis but the fifth, which is left unchecked.
    peer.thresholds_rev = [0.5; AXES];
    peer.thresholds_rev[4] = f32::NAN;
    handshake(&mut sut, &mut peer, &mut out);
    peer.modes = [AxisMode::AbsolutePosition; AXES];
    let command = JointCommand {
        positions: JointVector::from(start),
        velocities: JointVector::zeros(),
    };
    let cycle = |peer: &mut ScriptedC4g, sut: &mut C4gSession, out: &mut [u8]| {
        let packet = peer.cyclic_packet();
        let SessionEvent::Cycle {
            following_error, ..
        } = sut.receive(&packet, out).unwrap()
        else {
            panic!("expected a cycle");
        };
        let len = sut.reply(Some(&command), out).unwrap();
        (following_error, peer.apply(&out[..len]))
    };
    // Following its targets: nothing to report.
    for _ in 0..3 {
        let (error, reply) = cycle(&mut peer, &mut sut, &mut out);
        assert_eq!(error, None);
        assert!(all_in(&reply, AxisMode::AbsolutePosition));
    }
    // The unchecked fifth axis far off, the second 0.4 off: within its threshold.
    let held = peer.motor_position_rev;
    peer.motor_position_rev[4] += 5.0;
    peer.motor_position_rev[1] += 0.4;
    let (error, _) = cycle(&mut peer, &mut sut, &mut out);
    assert_eq!(error, None);
    // The third 0.75 gear rotations off the target the C4G follows.
    peer.motor_position_rev = held;
    peer.motor_position_rev[2] -= 0.75;
    let (error, reply) = cycle(&mut peer, &mut sut, &mut out);
    let error = error.expect("the following error is reported");
    assert_eq!(error.axis, 3);
    assert_relative_eq!(error.error_rev, 0.75, epsilon = 1e-5);
    assert_eq!(error.threshold_rev, 0.5);
    assert!(
        all_in(&reply, AxisMode::FollowingError),
        "every axis answered with mode 508"
    );
    // Reported once; the state stays until the C4G restarts.
    let (error, reply) = cycle(&mut peer, &mut sut, &mut out);
    assert_eq!(error, None);
    assert!(all_in(&reply, AxisMode::FollowingError));
    // The C4G drives off and restarts: its init packet follows directly.
    let (_, bytes) = peer.init_packet();
    assert!(matches!(
        sut.receive(&bytes, &mut out).unwrap(),
        SessionEvent::Restarted { .. }
    ));
    for _ in 0..SYNC_PACKETS_AFTER_INIT {
        sut.receive(&peer.sync_packet(), &mut out).unwrap();
    }
    let (error, reply) = cycle(&mut peer, &mut sut, &mut out);
    assert_eq!(error, None);
    assert!(all_in(&reply, AxisMode::AbsolutePosition));
}
