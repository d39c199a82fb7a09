//! The `monocatch-world` process: it talks C4G Open over UDP to a peer standing in for the
//! controller, and stops cleanly on SIGTERM.

mod common;

use common::Peer;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::io::Read;
use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::Duration;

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
            let _ = child.kill();
            let _ = child.wait();
            let mut log = String::new();
            let _ = child.stderr.take().map(|mut e| e.read_to_string(&mut log));
            panic!("no packet from the world after {cyclic} cyclic ones: {log}");
        };
        let reply = peer.answer(&buffer[..len], None);
        pc.send_to(&reply, from).unwrap();
        cyclic += usize::from(!peer.modes.is_empty());
    }
    kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM).unwrap();
    let status = child.wait().unwrap();
    let mut log = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut log)
        .unwrap();
    assert!(status.success(), "{status}: {log}");
    assert!(log.contains("C4G counters"), "{log}");
    assert!(peer.measured.is_some());
}
