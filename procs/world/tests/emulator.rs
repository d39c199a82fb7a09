//! The C4G emulator driven by a minimal PC peer written here with the shared-types codecs: the
//! handshake, the 2 ms exchange (also over real UDP sockets), the deadline policies, the
//! drive-offs, and what it drops.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};
use shared_types::c4g::{
    AxisMode, CellTransmission, INIT_PACKET_LEN, InitPacket, PacketFromC4g, PacketToC4g,
    STATUS_DRIVE_ON, STATUS_EXIT_FROM_OPEN,
};
use shared_types::kinematics::{AXES, JointVector, LimitedQuantity};
use std::f64::consts::PI;
use world::arm::{ArmConfig, ArmModel, JointTarget};
use world::emulator::{
    C4gEmulator, DeadlinePolicy, DriveOffReason, EmulatorConfig, EmulatorPhase, ReplyEffect,
    ReplyError,
};

mod common;
use common::{CYCLE_S, Peer};

const CYCLE_NANOS: u64 = 2_000_000;
/// When the peer answers within a cycle (ns after the packet).
const ANSWER_AFTER_NANOS: u64 = 150_000;

fn emulator(policy: DeadlinePolicy) -> C4gEmulator {
    let arm = ArmModel::new(ArmConfig::default()).unwrap();
    C4gEmulator::new(
        EmulatorConfig {
            policy,
            ..EmulatorConfig::default()
        },
        arm,
    )
    .unwrap()
}

/// One cycle at `cycle`: the arm advanced to its start, the packet out, returned.
fn send(sut: &mut C4gEmulator, cycle: u64) -> Vec<u8> {
    if cycle > 0 {
        for _ in 0..8 {
            sut.arm_mut().advance(CYCLE_S / 8.0).unwrap();
        }
    }
    let mut out = vec![0; INIT_PACKET_LEN];
    let len = sut.packet(cycle * CYCLE_NANOS, &mut out).unwrap();
    out.truncate(len);
    out
}

fn answer_at(cycle: u64) -> u64 {
    cycle * CYCLE_NANOS + ANSWER_AFTER_NANOS
}

/// Runs `cycles` cycles from `first`, answering each with `command(cycle)`.
fn exchange(
    sut: &mut C4gEmulator,
    peer: &mut Peer,
    cycles: std::ops::Range<u64>,
    mut command: impl FnMut(u64) -> Option<JointTarget>,
) {
    for cycle in cycles {
        let packet = send(sut, cycle);
        let reply = peer.answer(&packet, command(cycle).as_ref());
        sut.receive(&reply, answer_at(cycle)).unwrap();
    }
}

/// The cycle after which the exchange is cyclic with every axis in mode 4: 12 start-up packets
/// and axis 7 entering mode 4 at cyclic cycle 6.
const ALL_MODE4: u64 = 12 + 7;

fn started(policy: DeadlinePolicy) -> (C4gEmulator, Peer) {
    let mut sut = emulator(policy);
    let mut peer = Peer::default();
    exchange(&mut sut, &mut peer, 0..ALL_MODE4, |_| None);
    (sut, peer)
}

#[test]
fn the_handshake_is_nine_syncs_the_init_packet_at_ten_two_syncs_then_cyclic_packets() {
    let mut sut = emulator(DeadlinePolicy::Strict);
    let mut peer = Peer::default();
    let mut packets = Vec::new();
    for cycle in 0..14 {
        let packet = send(&mut sut, cycle);
        let reply = peer.answer(&packet, None);
        assert!(matches!(
            sut.receive(&reply, answer_at(cycle)),
            Ok(ReplyEffect::Handshake | ReplyEffect::Target)
        ));
        packets.push(packet);
    }
    let seqs: Vec<i32> = packets
        .iter()
        .map(|p| i32::from_le_bytes(p[..4].try_into().unwrap()))
        .collect();
    assert_eq!(seqs, (1..=14).collect::<Vec<_>>());
    let lengths: Vec<usize> = packets.iter().map(Vec::len).collect();
    assert_eq!(lengths[9], INIT_PACKET_LEN);
    assert!(
        lengths
            .iter()
            .enumerate()
            .all(|(k, &n)| k == 9 || n == 12 + 36 * 7)
    );
    // The init packet announces the configured transmission (through f32).
    let init = InitPacket::decode(&packets[9]).unwrap();
    assert_eq!(init.seq, 10);
    assert_eq!(init.open_axes, 7);
    assert_eq!(init.sample_time_ms, 2);
    let announced = CellTransmission::from_init_packet(&init).unwrap();
    let configured = EmulatorConfig::default().transmission;
    for i in 0..AXES {
        assert_eq!(
            announced.transmission_ratio[i],
            configured.transmission_ratio[i]
        );
        assert_eq!(announced.calibration_rev[i], configured.calibration_rev[i]);
    }
    // Following-error thresholds in gear rotations: 0.05 rad on axis 1 → 0.05·147/(2π).
    let expected = (0.05 * 147.0 / (2.0 * PI)) as f32;
    assert_eq!(init.following_error_thresholds_rev[0][0], expected);
    // Packets 13 and 14 are cyclic, arm in drive on; axis 1 in mode 4 from the first, axis 2
    // from the second.
    for (k, packet) in packets[12..].iter().enumerate() {
        let cyclic = PacketFromC4g::decode_expecting(packet, AXES).unwrap();
        assert_eq!(cyclic.header.arm_status(1), Some(STATUS_DRIVE_ON));
        let in_mode4 = cyclic
            .axes()
            .iter()
            .filter(|a| a.mode == AxisMode::AbsolutePosition)
            .count();
        assert_eq!(in_mode4, k + 1);
    }
    // The second cyclic packet belongs to cycle 1 of the exchange.
    assert_eq!(sut.phase(), EmulatorPhase::Cyclic(1));
}

#[test]
fn without_a_pc_the_emulator_keeps_sending_the_first_sync_packet() {
    let mut sut = emulator(DeadlinePolicy::Strict);
    for cycle in 0..50 {
        let packet = send(&mut sut, cycle);
        assert_eq!(i32::from_le_bytes(packet[..4].try_into().unwrap()), 1);
    }
    assert_eq!(sut.phase(), EmulatorPhase::SyncBeforeInit(0));
    assert_eq!(sut.counters().handshake_restarts, 0);
    assert!(sut.drive_offs().is_empty());
}

/// Joint 1 on `q₀ + A(1 − cos ωt)` from cycle `start`, with its velocity.
fn swing(q0: &JointVector, cycle: u64, start: u64) -> JointTarget {
    let (a, w) = (0.2, PI);
    let t = cycle.saturating_sub(start) as f64 * CYCLE_S;
    let mut target = JointTarget::hold(*q0);
    target.positions[0] += a * (1.0 - (w * t).cos());
    target.velocities[0] = a * w * (w * t).sin();
    target
}

#[test]
fn in_the_cyclic_exchange_the_arm_follows_the_pcs_targets_and_reports_its_joints() {
    let (mut sut, mut peer) = started(DeadlinePolicy::Strict);
    let q0 = *sut.arm().positions();
    let start = ALL_MODE4;
    exchange(&mut sut, &mut peer, start..start + 500, |c| {
        Some(swing(&q0, c, start))
    });
    assert!(sut.drive_offs().is_empty(), "{:?}", sut.drive_offs());
    let counters = *sut.counters();
    assert_eq!(counters.missed, 0);
    assert_eq!(counters.accepted, counters.sent);
    // One second in: the arm is on the swing, behind it by the transport delay and the servo lag.
    let target = swing(&q0, start + 500, start);
    let error = (sut.arm().positions()[0] - target.positions[0]).abs();
    assert!(error < 0.01, "tracking error {error} rad");
    assert!(sut.arm().positions()[0] - q0[0] > 0.1, "the arm moved");
    // What the peer read from the last packet is the arm's position at that time, to f32.
    let packet = send(&mut sut, start + 500);
    peer.answer(&packet, None);
    let measured = peer.measured.unwrap();
    for i in 0..AXES {
        assert!(
            (measured[i] - sut.arm().positions()[i]).abs() < 1e-4,
            "axis {}",
            i + 1
        );
    }
}

#[test]
fn a_strict_c4g_drives_off_at_the_first_missed_reply() {
    let (mut sut, mut peer) = started(DeadlinePolicy::Strict);
    send(&mut sut, ALL_MODE4); // unanswered
    let packet = send(&mut sut, ALL_MODE4 + 1);
    assert_eq!(sut.phase(), EmulatorPhase::DrivenOff);
    let reason = sut.drive_offs()[0].reason;
    assert_eq!(
        reason,
        DriveOffReason::MissedDeadline {
            consecutive: 1,
            policy: DeadlinePolicy::Strict
        }
    );
    // Open mode is left: the axes report 504 and the arm is no longer in drive on.
    let cyclic = PacketFromC4g::decode_expecting(&packet, AXES).unwrap();
    assert!(
        cyclic
            .axes()
            .iter()
            .all(|a| a.mode == AxisMode::ExitFromOpen)
    );
    assert_ne!(cyclic.header.arm_status(1), Some(STATUS_DRIVE_ON));
    // A reply after the drive-off changes nothing.
    let reply = peer.answer(&packet, None);
    assert_eq!(
        sut.receive(&reply, answer_at(ALL_MODE4 + 1)),
        Ok(ReplyEffect::Ignored)
    );
}

#[test]
fn a_tolerant_c4g_holds_the_last_target_through_n_misses_and_drives_off_at_n_plus_one() {
    let (mut sut, mut peer) = started(DeadlinePolicy::Tolerate { consecutive: 2 });
    let mut cycle = ALL_MODE4;
    let q0 = *sut.arm().positions();
    let mut hold = JointTarget::hold(q0);
    hold.positions[1] += 0.001;
    exchange(&mut sut, &mut peer, cycle..cycle + 3, |_| Some(hold));
    cycle += 3;
    for _ in 0..2 {
        send(&mut sut, cycle);
        cycle += 1;
    }
    exchange(&mut sut, &mut peer, cycle..cycle + 3, |_| Some(hold));
    cycle += 3;
    assert!(sut.drive_offs().is_empty());
    assert_eq!(sut.counters().missed, 2);
    // Held through the misses: the last target, as it came through f32 motor units.
    let held = sut.arm().active_target().positions - hold.positions;
    assert!(held.amax() < 1e-6, "{held}");
    // Three unanswered packets; the fourth closes the third missed cycle.
    for _ in 0..4 {
        send(&mut sut, cycle);
        cycle += 1;
    }
    assert_eq!(
        sut.drive_offs()[0].reason,
        DriveOffReason::MissedDeadline {
            consecutive: 3,
            policy: DeadlinePolicy::Tolerate { consecutive: 2 }
        }
    );
    // The arm brakes to rest.
    for k in 0..200 {
        send(&mut sut, cycle + k);
    }
    assert!(sut.arm().is_at_rest());
}

#[test]
fn a_target_the_arm_cannot_follow_raises_a_following_error_naming_the_axis() {
    let (mut sut, mut peer) = started(DeadlinePolicy::Strict);
    let q0 = *sut.arm().positions();
    let mut jump = JointTarget::hold(q0);
    jump.positions[0] += 0.3;
    exchange(&mut sut, &mut peer, ALL_MODE4..ALL_MODE4 + 5, |_| {
        Some(jump)
    });
    let Some(drive_off) = sut.drive_offs().first() else {
        panic!("no drive-off");
    };
    let DriveOffReason::FollowingError {
        axis,
        error_rev,
        threshold_rev,
    } = drive_off.reason
    else {
        panic!("{:?}", drive_off.reason);
    };
    assert_eq!(axis, 1);
    // 0.05 rad and (nearly) 0.3 rad through 147 gear rotations per revolution.
    assert!((threshold_rev - 0.05 * 147.0 / (2.0 * PI)).abs() < 1e-5);
    assert!(
        error_rev > threshold_rev && error_rev <= 0.3 * 147.0 / (2.0 * PI) + 1e-4,
        "{error_rev}"
    );
    let message = drive_off.reason.to_string();
    assert!(message.contains("axis 1"), "{message}");
}

#[test]
fn targets_outside_the_position_velocity_or_acceleration_limits_drive_off() {
    let cases: [(usize, f64, f64, LimitedQuantity); 3] = [
        (2, 0.1, 0.0, LimitedQuantity::Position), // joint 3 must stay ≤ 0
        (3, 0.0, 10.0, LimitedQuantity::Velocity), // joint 4 tops at 7.85 rad/s
        (0, 0.0, 0.5, LimitedQuantity::Acceleration), // 0.5 rad/s in 2 ms is 250 rad/s²
    ];
    for (index, position, velocity, quantity) in cases {
        let (mut sut, mut peer) = started(DeadlinePolicy::Strict);
        let mut target = JointTarget::hold(*sut.arm().positions());
        if position != 0.0 {
            target.positions[index] = position;
        }
        target.velocities[index] = velocity;
        let packet = send(&mut sut, ALL_MODE4);
        let reply = peer.answer(&packet, Some(&target));
        let effect = sut.receive(&reply, answer_at(ALL_MODE4)).unwrap();
        let ReplyEffect::DroveOff(DriveOffReason::TargetOutOfLimits(violation)) = effect else {
            panic!("{effect:?}");
        };
        assert_eq!((violation.axis, violation.quantity), (index + 1, quantity));
        assert_eq!(sut.phase(), EmulatorPhase::DrivenOff);
    }
}

#[test]
fn the_pcs_exit_from_open_status_leaves_open_mode() {
    let (mut sut, mut peer) = started(DeadlinePolicy::Strict);
    let packet = send(&mut sut, ALL_MODE4);
    let mut reply = peer.answer(&packet, None);
    let mut decoded = PacketToC4g::decode(&reply).unwrap();
    decoded.header.set_arm_status(1, STATUS_EXIT_FROM_OPEN);
    decoded.encode_into(&mut reply).unwrap();
    assert_eq!(
        sut.receive(&reply, answer_at(ALL_MODE4)),
        Ok(ReplyEffect::DroveOff(DriveOffReason::ExitRequested))
    );
}

#[test]
fn malformed_foreign_late_and_wrong_sequence_packets_are_counted_and_dropped() {
    let (mut sut, mut peer) = started(DeadlinePolicy::Strict);
    let mut cycle = ALL_MODE4;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut garbage_sent = 0;
    for _ in 0..200 {
        let packet = send(&mut sut, cycle);
        let len = (rng.next_u32() % 1300) as usize;
        let mut garbage = vec![0u8; len];
        rng.fill_bytes(&mut garbage);
        assert!(sut.receive(&garbage, answer_at(cycle)).is_err());
        garbage_sent += 1;
        let reply = peer.answer(&packet, None);
        assert_eq!(
            sut.receive(&reply, answer_at(cycle)),
            Ok(ReplyEffect::Target)
        );
        cycle += 1;
    }
    let c = *sut.counters();
    assert_eq!(c.malformed + c.wrong_sequence, garbage_sent);
    assert!(sut.drive_offs().is_empty());

    // Specific cases, each in its own cycle, each followed by the valid reply.
    let packet = send(&mut sut, cycle);
    let reply = peer.answer(&packet, None);
    let seq_ok = &reply[..4];
    let short = [seq_ok, &[0u8; 96]].concat();
    assert!(matches!(
        sut.receive(&short, answer_at(cycle)),
        Err(ReplyError::Malformed { .. })
    ));
    assert!(matches!(
        sut.receive(&[], answer_at(cycle)),
        Err(ReplyError::Malformed { .. })
    ));
    let mut unknown_mode = reply.clone();
    unknown_mode[12..16].copy_from_slice(&77i32.to_le_bytes());
    assert!(matches!(
        sut.receive(&unknown_mode, answer_at(cycle)),
        Err(ReplyError::Malformed { .. })
    ));
    let mut not_finite = reply.clone();
    not_finite[16..20].copy_from_slice(&f32::NAN.to_le_bytes());
    assert!(matches!(
        sut.receive(&not_finite, answer_at(cycle)),
        Err(ReplyError::Malformed { .. })
    ));
    let mut wrong = reply.clone();
    wrong[..4].copy_from_slice(&(i32::from_le_bytes(seq_ok.try_into().unwrap()) + 5).to_le_bytes());
    assert!(matches!(
        sut.receive(&wrong, answer_at(cycle)),
        Err(ReplyError::WrongSequence { .. })
    ));
    sut.count_foreign();
    assert_eq!(
        sut.receive(&reply, answer_at(cycle)),
        Ok(ReplyEffect::Target)
    );
    // The same reply again is a duplicate.
    assert!(matches!(
        sut.receive(&reply, answer_at(cycle)),
        Err(ReplyError::WrongSequence { .. })
    ));
    cycle += 1;
    // A reply at the deadline is late.
    let packet = send(&mut sut, cycle);
    let reply = peer.answer(&packet, None);
    let deadline = cycle * CYCLE_NANOS + CYCLE_NANOS;
    assert!(matches!(
        sut.receive(&reply, deadline),
        Err(ReplyError::Late { .. })
    ));
    let after = *sut.counters();
    assert_eq!(after.malformed, c.malformed + 4);
    assert_eq!(after.wrong_sequence, c.wrong_sequence + 2);
    assert_eq!(after.foreign, 1);
    assert_eq!(after.late, 1);
    // The late reply was dropped: the strict C4G drives off at the next boundary.
    send(&mut sut, cycle + 1);
    assert!(matches!(
        sut.drive_offs()[0].reason,
        DriveOffReason::MissedDeadline { .. }
    ));
}

#[test]
fn a_packet_sent_late_gives_its_reply_a_cycle_from_when_it_left() {
    // Tolerant of the one late reply below, so the exchange goes on after it.
    let (mut sut, mut peer) = started(DeadlinePolicy::Tolerate { consecutive: 1 });
    let cycle = ALL_MODE4;
    let left_nanos = cycle * CYCLE_NANOS + 700_000;
    let packet = send(&mut sut, cycle);
    sut.packet_left_at(left_nanos);
    let reply = peer.answer(&packet, None);
    // Past the tick's deadline, within a cycle of the send.
    assert_eq!(
        sut.receive(&reply, left_nanos + CYCLE_NANOS - 1),
        Ok(ReplyEffect::Target)
    );
    // A cycle after the send is late, however late the packet left.
    let packet = send(&mut sut, cycle + 1);
    sut.packet_left_at((cycle + 1) * CYCLE_NANOS + 300_000);
    let reply = peer.answer(&packet, None);
    assert!(matches!(
        sut.receive(&reply, (cycle + 1) * CYCLE_NANOS + 300_000 + CYCLE_NANOS),
        Err(ReplyError::Late { .. })
    ));
    // A stamp before the tick cannot move the deadline earlier.
    let packet = send(&mut sut, cycle + 2);
    sut.packet_left_at(0);
    let reply = peer.answer(&packet, None);
    assert_eq!(
        sut.receive(&reply, (cycle + 3) * CYCLE_NANOS - 1),
        Ok(ReplyEffect::Target)
    );
}

#[test]
fn a_changed_init_echo_is_malformed_and_restarts_the_handshake() {
    let mut sut = emulator(DeadlinePolicy::Strict);
    let mut peer = Peer::default();
    exchange(&mut sut, &mut peer, 0..9, |_| None);
    let packet = send(&mut sut, 9);
    let mut reply = peer.answer(&packet, None);
    reply[600] ^= 0x40;
    assert!(matches!(
        sut.receive(&reply, answer_at(9)),
        Err(ReplyError::Malformed { .. })
    ));
    let next = send(&mut sut, 10);
    assert_eq!(i32::from_le_bytes(next[..4].try_into().unwrap()), 1);
    assert_eq!(sut.phase(), EmulatorPhase::SyncBeforeInit(0));
    assert_eq!(sut.counters().handshake_restarts, 1);
}

#[test]
fn the_exchange_runs_over_real_udp_sockets() {
    use std::net::UdpSocket;
    use std::time::Duration;
    let c4g = UdpSocket::bind("127.0.0.1:0").unwrap();
    let pc = UdpSocket::bind("127.0.0.1:0").unwrap();
    for socket in [&c4g, &pc] {
        socket
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
    }
    let pc_address = pc.local_addr().unwrap();
    let mut sut = emulator(DeadlinePolicy::Strict);
    let mut peer = Peer::default();
    let q0 = *sut.arm().positions();
    let mut buf = [0u8; 2048];
    for cycle in 0..100 {
        let packet = send(&mut sut, cycle);
        c4g.send_to(&packet, pc_address).unwrap();
        let (n, from) = pc.recv_from(&mut buf).unwrap();
        let reply = peer.answer(&buf[..n], Some(&swing(&q0, cycle, ALL_MODE4)));
        pc.send_to(&reply, from).unwrap();
        let (n, from) = c4g.recv_from(&mut buf).unwrap();
        assert_eq!(from, pc_address);
        sut.receive(&buf[..n], answer_at(cycle)).unwrap();
    }
    assert!(matches!(sut.phase(), EmulatorPhase::Cyclic(_)));
    assert_eq!(sut.counters().accepted, 100);
    assert!(sut.arm().positions()[0] > q0[0], "the arm moved");
    assert_eq!(peer.modes.len(), AXES);
}

#[test]
fn the_policy_reads_from_text() {
    assert_eq!("strict".parse(), Ok(DeadlinePolicy::Strict));
    assert_eq!(
        "tolerate:3".parse(),
        Ok(DeadlinePolicy::Tolerate { consecutive: 3 })
    );
    for bad in ["", "tolerate", "tolerate:x", "lenient:2", "strict:1"] {
        assert!(bad.parse::<DeadlinePolicy>().is_err(), "{bad}");
    }
}
