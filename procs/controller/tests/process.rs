//! The `monocatch-controller` process against a minimal C4G played by the test over UDP on
//! 127.0.0.1: the handshake, two seconds of cyclic exchange at 2 ms with a few malformed packets
//! mixed in, then SIGTERM: the arm is brought to rest, the exit from open mode is requested, the
//! test's C4G leaves open mode and the process exits 0. Nothing else is published on its bus
//! domain, which is the test's own.

use std::io::{BufRead, BufReader, Read};
use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use shared_types::c4g::{
    AxisFromC4g, AxisMode, CellTransmission, CyclicHeader, INIT_PACKET_LEN, InitPacket,
    PacketFromC4g, PacketToC4g, STATUS_DRIVE_ON, STATUS_EXIT_FROM_OPEN, SYNC_PACKETS_AFTER_INIT,
    SYNC_PACKETS_BEFORE_INIT, SYNC_REPLY_LEN, cyclic_packet_len, reply_sequence,
};
use shared_types::clock::{monotonic_nanos, sleep_until_nanos};
use shared_types::kinematics::{AXES, JointVector, SmartSixOnTrack};

const CYCLE_NANOS: u64 = 2_000_000;
/// Two seconds of cyclic exchange.
const CYCLES: usize = 1000;
/// A reply slower than this counts as missing (generous: a debug build on a shared machine).
const REPLY_TIMEOUT: Duration = Duration::from_millis(500);

/// Kills the process if the test fails before it exits by itself.
struct Guard(Child);

impl Drop for Guard {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// The test's C4G: a transmission exact in f32 and axes that follow their targets exactly.
struct C4g {
    socket: UdpSocket,
    seq: i32,
    transmission: CellTransmission,
    motor_rev: [f64; AXES],
    modes: [AxisMode; AXES],
    /// Longest time from sending a cyclic packet to receiving its reply, as this end sees it
    /// (ns): an upper bound on the process's own reply latency.
    longest_round_trip_nanos: u64,
}

impl C4g {
    fn send(&mut self, bytes: &[u8]) {
        self.socket.send(bytes).unwrap();
    }

    fn next_seq(&mut self) -> i32 {
        self.seq = reply_sequence(self.seq);
        self.seq
    }

    fn receive(&self) -> Vec<u8> {
        let mut buffer = vec![0u8; INIT_PACKET_LEN + 64];
        let len = self
            .socket
            .recv(&mut buffer)
            .expect("a reply within the timeout");
        buffer.truncate(len);
        buffer
    }

    fn handshake(&mut self) {
        for _ in 0..SYNC_PACKETS_BEFORE_INIT {
            self.sync();
        }
        let mut init = InitPacket::empty();
        init.seq = self.next_seq();
        init.sample_time_ms = 2;
        self.transmission.store_in(&mut init);
        for mode in init.axis_modes[0].iter_mut().take(AXES) {
            *mode = AxisMode::AbsolutePosition.code();
        }
        let mut bytes = vec![0u8; INIT_PACKET_LEN];
        init.encode_into(&mut bytes).unwrap();
        self.send(&bytes);
        let echoed = self.receive();
        assert_eq!(echoed.len(), INIT_PACKET_LEN);
        assert_eq!(
            InitPacket::decode(&echoed).unwrap().seq,
            reply_sequence(self.seq)
        );
        for _ in 0..SYNC_PACKETS_AFTER_INIT {
            self.sync();
        }
    }

    fn sync(&mut self) {
        let mut bytes = vec![0u8; cyclic_packet_len(AXES)];
        let seq = self.next_seq();
        bytes[..4].copy_from_slice(&seq.to_le_bytes());
        self.send(&bytes);
        let reply = self.receive();
        assert_eq!(reply.len(), SYNC_REPLY_LEN);
        assert_eq!(
            i32::from_le_bytes(reply[..4].try_into().unwrap()),
            reply_sequence(seq)
        );
    }

    /// Sends one cyclic packet and applies the reply as a C4G in mode 4 does.
    fn cycle(&mut self) -> PacketToC4g {
        let sent_nanos = monotonic_nanos();
        let seq = self.send_cyclic();
        let reply = self.apply_reply(seq);
        self.record_round_trip(sent_nanos);
        reply
    }

    fn record_round_trip(&mut self, sent_nanos: u64) {
        let round_trip = monotonic_nanos() - sent_nanos;
        self.longest_round_trip_nanos = self.longest_round_trip_nanos.max(round_trip);
    }

    /// Sends one cyclic packet; returns its sequence number.
    fn send_cyclic(&mut self) -> i32 {
        let mut header = CyclicHeader {
            seq: self.next_seq(),
            ..CyclicHeader::default()
        };
        header.set_arm_status(1, STATUS_DRIVE_ON);
        let axes: Vec<AxisFromC4g> = (0..AXES)
            .map(|i| AxisFromC4g {
                mode: self.modes[i],
                target_position_rev: self.motor_rev[i] as f32,
                target_velocity_rev_per_cycle: 0.0,
                actual_position_rev: self.motor_rev[i] as f32,
                actual_velocity_rev_per_cycle: 0.0,
                target_current_a: 0.0,
                extra: [0.0; 3],
            })
            .collect();
        let packet = PacketFromC4g::new(header, &axes).unwrap();
        let mut bytes = vec![0u8; packet.encoded_len()];
        packet.encode_into(&mut bytes).unwrap();
        self.send(&bytes);
        header.seq
    }

    /// Receives the reply to the packet `seq` and applies it.
    fn apply_reply(&mut self, seq: i32) -> PacketToC4g {
        let reply = PacketToC4g::decode_expecting(&self.receive(), AXES).unwrap();
        assert_eq!(reply.header.seq, reply_sequence(seq), "answers this packet");
        for (i, axis) in reply.axes().iter().enumerate() {
            if self.modes[i] == AxisMode::AbsolutePosition {
                assert_eq!(axis.mode, AxisMode::AbsolutePosition);
                self.motor_rev[i] = f64::from(axis.target_position_rev);
            }
        }
        reply
    }

    fn joints(&self) -> JointVector {
        JointVector::from(self.transmission.joints_from_motor(&self.motor_rev))
    }

    fn joint_rates(&self, reply: &PacketToC4g) -> JointVector {
        let mut motor_rate = [0.0; AXES];
        for (rate, axis) in motor_rate.iter_mut().zip(reply.axes()) {
            *rate = f64::from(axis.target_velocity_rev_per_cycle) / 0.002;
        }
        JointVector::from(self.transmission.joint_rates_from_motor_rates(&motor_rate))
    }
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn the_process_answers_every_cycle_survives_bad_packets_and_leaves_open_mode_on_sigterm() {
    let port = free_udp_port();
    let domain = format!("ctrl-proc-{}-{}", std::process::id(), monotonic_nanos());
    let mut child = Command::new(env!("CARGO_BIN_EXE_monocatch-controller"))
        .args(["--listen", &format!("127.0.0.1:{port}")])
        .env("MONOCATCH_DOMAIN", &domain)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let pid = Pid::from_raw(child.id() as i32);
    let _guard = Guard(child);
    // Read stdout on a thread: the first line says it listens, the rest is kept for the end.
    let (lines, lines_in) = mpsc::channel::<String>();
    std::thread::spawn(move || {
        let mut reader = BufReader::new(stdout);
        let mut line = String::new();
        while reader.read_line(&mut line).unwrap_or(0) > 0 {
            let _ = lines.send(std::mem::take(&mut line));
        }
        let mut rest = String::new();
        let _ = reader.read_to_string(&mut rest);
    });
    let first = lines_in.recv_timeout(Duration::from_secs(60)).unwrap();
    assert!(first.starts_with("listening on"), "{first}");

    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    socket.connect(("127.0.0.1", port)).unwrap();
    socket.set_read_timeout(Some(REPLY_TIMEOUT)).unwrap();
    let transmission = CellTransmission {
        transmission_ratio: [100.0, 120.0, 90.0, 60.0, 50.0, 40.0, 200.0],
        calibration_rev: [1.5, -2.0, 0.25, 3.0, 0.0, 1.0, 10.0],
        k54: 0.125,
        k64: 0.015625,
        k65: 0.0625,
    };
    let start = [0.0, 0.8, -0.5, 0.0, -0.3, 0.0, 0.0];
    let mut c4g = C4g {
        socket,
        seq: 0,
        motor_rev: transmission.motor_from_joints(&start),
        transmission,
        modes: [AxisMode::AbsolutePosition; AXES],
        longest_round_trip_nanos: 0,
    };
    c4g.handshake();

    let robot = SmartSixOnTrack::default();
    let mut deadline = monotonic_nanos();
    let malformed_at = [100, 401, 700];
    let late_at = [200, 500, 800];
    for cycle in 0..CYCLES {
        deadline += CYCLE_NANOS;
        sleep_until_nanos(deadline);
        if malformed_at.contains(&cycle) {
            // A runt or a cyclic packet of the wrong length, alone in its cycle: refused,
            // counted, not answered; counted as malformed too when the process, late on a
            // loaded machine, finds the next packet queued behind it and skips it unread.
            if cycle % 2 == 0 {
                c4g.send(&[1, 2, 3]);
            } else {
                c4g.send(&vec![0u8; cyclic_packet_len(AXES) + 5]);
            }
            deadline += CYCLE_NANOS;
            sleep_until_nanos(deadline);
        }
        if late_at.contains(&cycle) {
            // A burst, as after a stall: by the time the first packet is read the others are
            // queued; only the newest is answered (by extrapolation), the others are stale.
            // (The first may still be answered if the second had not arrived when it was read;
            // replies come in order and the newest is always answered.)
            let oldest = reply_sequence(c4g.seq);
            let burst_nanos = monotonic_nanos();
            for _ in 0..3 {
                c4g.send_cyclic();
            }
            let newest = c4g.seq;
            loop {
                let reply = PacketToC4g::decode_expecting(&c4g.receive(), AXES).unwrap();
                let answered = reply.header.seq - 1;
                assert!((oldest..=newest).contains(&answered), "answers the burst");
                if answered == newest {
                    for (i, axis) in reply.axes().iter().enumerate() {
                        c4g.motor_rev[i] = f64::from(axis.target_position_rev);
                    }
                    c4g.record_round_trip(burst_nanos);
                    break;
                }
            }
        }
        let reply = c4g.cycle();
        let q = c4g.joints();
        assert!(robot.check_positions(&q).is_ok(), "cycle {cycle}: {q:?}");
        let rates = c4g.joint_rates(&reply);
        assert!(
            robot.check_velocities(&rates).is_ok(),
            "cycle {cycle}: {rates:?}"
        );
    }

    kill(pid, Signal::SIGTERM).unwrap();
    let mut exit_requested = false;
    for _ in 0..1000 {
        deadline += CYCLE_NANOS;
        sleep_until_nanos(deadline);
        let reply = c4g.cycle();
        if reply.header.arm_status(1) == Some(STATUS_EXIT_FROM_OPEN) {
            // At rest when it asks to leave: no motion in the reply.
            for axis in reply.axes() {
                assert_eq!(axis.target_velocity_rev_per_cycle, 0.0);
            }
            exit_requested = true;
            break;
        }
    }
    assert!(exit_requested, "the process asked to leave open mode");
    // The C4G leaves open mode; the process answers that packet and exits.
    c4g.modes = [AxisMode::ExitFromOpen; AXES];
    let _ = c4g.cycle();

    let mut guard = _guard;
    let started = Instant::now();
    let status = loop {
        if let Some(status) = guard.0.try_wait().unwrap() {
            break status;
        }
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "the process did not exit"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(status.success(), "{status}");
    let printed: String = lines_in.try_iter().collect();
    assert!(printed.contains("cycle period (at exit)"), "{printed}");
    // The process times each reply from its packet's arrival at its socket, which comes after
    // this end sent it, to its send, which comes before this end received the reply: its
    // longest reply latency is within the longest round trip measured here (with a margin for
    // the histogram's three significant digits, the print's 0.1 µs and the microsecond within
    // which the process relates the kernel's wall-clock stamp to the monotonic clock).
    let reply_line = printed
        .lines()
        .find(|line| line.starts_with("reply latency (at exit)"))
        .unwrap_or_else(|| panic!("no reply latency line in {printed}"));
    let longest_reply_micros: f64 = reply_line
        .split("max ")
        .nth(1)
        .and_then(|after| after.split(' ').next())
        .and_then(|value| value.parse().ok())
        .unwrap_or_else(|| panic!("no maximum in {reply_line}"));
    let longest_round_trip_micros = c4g.longest_round_trip_nanos as f64 * 1e-3;
    assert!(
        longest_reply_micros > 0.0
            && longest_reply_micros <= longest_round_trip_micros * 1.001 + 1.1,
        "reply latency max {longest_reply_micros} µs, round trip max {longest_round_trip_micros} µs"
    );
    assert!(
        printed.contains(&format!("malformed {}", malformed_at.len())),
        "{printed}"
    );
    // How many burst packets were found stale depends on the scheduling; that they are counted
    // is what is checked.
    assert!(printed.contains(" stale "), "{printed}");
}
