//! The `monocatch-world` process: it talks C4G Open over UDP to a peer standing in for the
//! controller, and stops cleanly on SIGTERM.

mod common;

use common::{CYCLE_S, Peer};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use shared_types::c4g::AxisMode;
use shared_types::kinematics::JointVector;
use std::io::Read;
use std::net::UdpSocket;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::Duration;
use world::arm::JointTarget;

#[test]
fn the_world_completes_the_handshake_with_a_udp_peer_and_stops_on_sigterm() {
    let pc = UdpSocket::bind("127.0.0.1:0").unwrap();
    pc.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let address = pc.local_addr().unwrap().to_string();
    let domain = format!("world-process-test-{}", std::process::id());
    let mut child = Command::new(env!("CARGO_BIN_EXE_monocatch-world"))
        .args([
            "--controller",
            &address,
            "--throws",
            "0",
            "--domain",
            &domain,
        ])
        // A loaded test machine may answer late; this test is about the exchange, not timing.
        .args(["--c4g-policy", "tolerate:1000000"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut peer = Peer::default();
    let mut buffer = [0u8; 2048];
    let mut cyclic = 0;
    while cyclic < 100 {
        let Ok((len, from)) = pc.recv_from(&mut buffer) else {
            let (_, log) = stop(&mut child);
            panic!("no packet from the world after {cyclic} cyclic ones: {log}");
        };
        let reply = peer.answer(&buffer[..len], None);
        pc.send_to(&reply, from).unwrap();
        cyclic += usize::from(!peer.modes.is_empty());
    }
    let (status, log) = stop(&mut child);
    assert!(status.success(), "{status}: {log}");
    assert!(log.contains("C4G counters"), "{log}");
    assert!(peer.measured.is_some());
}

#[test]
fn the_thrower_waits_for_the_arm_to_settle_in_its_ready_pose() {
    let pc = UdpSocket::bind("127.0.0.1:0").unwrap();
    pc.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let address = pc.local_addr().unwrap().to_string();
    let domain = format!("world-thrower-test-{}", std::process::id());
    let ready = [0.0, 0.8, -0.5, 0.0, -0.3, 0.0, 0.0];
    let ready_list: Vec<String> = ready.iter().map(f64::to_string).collect();
    let mut child = Command::new(env!("CARGO_BIN_EXE_monocatch-world"))
        .args([
            "--controller",
            &address,
            "--throws",
            "1",
            "--domain",
            &domain,
        ])
        .args([
            "--first-release-s",
            "1",
            "--initial-joints",
            &ready_list.join(","),
        ])
        .args(["--c4g-policy", "tolerate:1000000"])
        .env("NO_COLOR", "1")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The arm is moved 0.01 rad off its ready pose on axis 1 and held there for 2 s of cyclic
    // exchange, past the release scheduled 1 s after start, then brought back; both moves are
    // smooth steps of 0.2 s, within the axis's acceleration limit.
    let ready = JointVector::from(ready);
    let offset = |cycle: u32| -> (f64, f64) {
        let (size_rad, move_cycles) = (0.01, 100.0);
        let smooth_step = |c: f64| {
            let u = (c / move_cycles).clamp(0.0, 1.0);
            let rate = 6.0 * u * (1.0 - u) / (move_cycles * CYCLE_S);
            (u * u * (3.0 - 2.0 * u), rate)
        };
        let c = f64::from(cycle);
        let (away, away_rate) = smooth_step(c);
        let (back, back_rate) = smooth_step(c - 1000.0);
        (size_rad * (away - back), size_rad * (away_rate - back_rate))
    };
    let mut peer = Peer::default();
    let mut buffer = [0u8; 2048];
    let mut cyclic = 0_u32;
    while cyclic < 2000 {
        let Ok((len, from)) = pc.recv_from(&mut buffer) else {
            break;
        };
        let target = peer.measured.is_some().then(|| {
            let (position, rate) = offset(cyclic);
            let mut target = JointTarget::hold(ready);
            target.positions[0] += position;
            target.velocities[0] = rate;
            target
        });
        let reply = peer.answer(&buffer[..len], target.as_ref());
        pc.send_to(&reply, from).unwrap();
        cyclic += u32::from(peer.modes.contains(&AxisMode::AbsolutePosition));
    }
    let (_, log) = stop(&mut child);
    assert_eq!(cyclic, 2000, "the exchange ended early: {log}");
    // Released once back, at least a second past its schedule, not at the longest wait.
    let waited = log
        .lines()
        .find(|line| line.contains("the thrower waited for the arm"))
        .unwrap_or_else(|| panic!("the thrower did not wait: {log}"));
    assert!(waited.contains("settled=true"), "{waited}");
    let waited_s: f64 = waited
        .split("waited_s=")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|value| value.parse().ok())
        .unwrap_or_else(|| panic!("no wait in {waited}"));
    assert!(waited_s >= 1.0, "{waited}");
    assert!(log.contains("released"), "{log}");
}

/// SIGTERM to the world, then its exit status and everything it logged.
fn stop(child: &mut Child) -> (ExitStatus, String) {
    // Already gone, it has nothing to stop.
    let _ = kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM);
    let status = child.wait().unwrap();
    let mut log = String::new();
    if let Some(mut stderr) = child.stderr.take() {
        let _ = stderr.read_to_string(&mut log);
    }
    (status, log)
}
