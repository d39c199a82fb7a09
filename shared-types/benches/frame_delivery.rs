//! One-way delivery latency of a camera frame between two processes, side by side in one run:
//! the bus (iceoryx2 zero-copy) with a polling subscriber and with a WaitSet wake-up, against a
//! Unix-domain stream socket and UDP over loopback (datagrams ≤ 64 KiB) copying the same bytes.
//!
//! Latency runs from just before the sender hands the frame over to the moment the receiving
//! process holds all of it: for the bus a reference to the frame in shared memory, for the
//! sockets the last byte copied into its buffer. Both ends read CLOCK_MONOTONIC.
//!
//! `cargo bench -p shared-types --bench frame_delivery [-- --frames N]`. The benchmark runs itself
//! again as the receiving process (selected by environment variables).

use std::io::{BufRead, BufReader, Read, Write};
use std::net::UdpSocket;
use std::os::unix::net::{UnixListener, UnixStream};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use hdrhistogram::Histogram;
use iceoryx2::prelude::*;
use shared_types::bus::Bus;
use shared_types::clock::{monotonic_nanos, sleep_until_nanos};
use shared_types::messages::{FrameHeader, PixelFormat, Stage};

const ROLE: &str = "MONOCATCH_BENCH_ROLE";
/// A frame is sent every 2 ms: the pace of the controller, faster than the camera.
const INTERVAL_NANOS: u64 = 2_000_000;
/// UDP over IPv4 carries at most 65 507 bytes per datagram.
const DATAGRAM_BYTES: usize = 65_507;
/// Per datagram: frame number, chunk index, chunk count, send stamp.
const DATAGRAM_HEADER: usize = 24;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Transport {
    BusPolling,
    BusWaitSet,
    UnixSocket,
    Udp,
}

impl Transport {
    const ALL: [Transport; 4] = [
        Transport::BusPolling,
        Transport::BusWaitSet,
        Transport::UnixSocket,
        Transport::Udp,
    ];

    fn name(self) -> &'static str {
        match self {
            Transport::BusPolling => "bus, polling",
            Transport::BusWaitSet => "bus, WaitSet wake-up",
            Transport::UnixSocket => "Unix socket copy",
            Transport::Udp => "UDP loopback copy",
        }
    }

    fn code(self) -> &'static str {
        match self {
            Transport::BusPolling => "poll",
            Transport::BusWaitSet => "waitset",
            Transport::UnixSocket => "unix",
            Transport::Udp => "udp",
        }
    }

    fn from_code(code: &str) -> Self {
        Self::ALL
            .into_iter()
            .find(|t| t.code() == code)
            .unwrap_or_else(|| panic!("unknown transport {code}"))
    }
}

/// What the receiver measured.
struct Measured {
    histogram: Histogram<u64>,
    lost: u64,
}

fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("histogram bounds")
}

fn main() {
    if let Ok(role) = std::env::var(ROLE) {
        receiver(&role);
        return;
    }
    let args: Vec<String> = std::env::args().collect();
    let frames = args
        .iter()
        .position(|a| a == "--frames")
        .and_then(|i| args.get(i + 1))
        .map_or(3000, |n| n.parse().expect("--frames takes a number"));

    println!(
        "One-way frame delivery between two processes, {frames} frames per case, one every {} ms.\n",
        INTERVAL_NANOS / 1_000_000
    );
    println!("| frame | transport | p50 µs | p99 µs | max µs | lost |");
    println!("|---|---|---:|---:|---:|---:|");
    for (width, height) in [(512usize, 368usize), (1920, 1080)] {
        for transport in Transport::ALL {
            let measured = run_case(transport, width, height, frames);
            let us = |q: f64| measured.histogram.value_at_quantile(q) as f64 / 1e3;
            println!(
                "| {width}×{height} | {} | {:.1} | {:.1} | {:.1} | {} |",
                transport.name(),
                us(0.5),
                us(0.99),
                measured.histogram.max() as f64 / 1e3,
                measured.lost
            );
        }
    }
}

/// Starts the receiving process for one case, sends `frames` frames, and collects its figures.
fn run_case(transport: Transport, width: usize, height: usize, frames: u64) -> Measured {
    let tag = format!(
        "{}-{width}x{height}-{}",
        transport.code(),
        std::process::id()
    );
    let domain = format!("mcbench-{tag}");
    let socket_path = std::env::temp_dir().join(format!("mcbench-{tag}.sock"));
    let _ = std::fs::remove_file(&socket_path);
    let udp = UdpSocket::bind("127.0.0.1:0").expect("bind UDP sender");

    let mut child: Child = Command::new(std::env::current_exe().expect("own path"))
        .env(ROLE, transport.code())
        .env("BENCH_WIDTH", width.to_string())
        .env("BENCH_HEIGHT", height.to_string())
        .env("BENCH_FRAMES", frames.to_string())
        .env("BENCH_DOMAIN", &domain)
        .env("BENCH_SOCKET", &socket_path)
        .stdout(Stdio::piped())
        .spawn()
        .expect("start the receiver");
    let mut lines = BufReader::new(child.stdout.take().expect("piped")).lines();
    let ready = lines.next().expect("receiver ready line").expect("read");
    let frame_bytes = width * height;
    let mut buffer = vec![0u8; frame_bytes];

    let start = monotonic_nanos() + 50_000_000;
    match transport {
        Transport::BusPolling | Transport::BusWaitSet => {
            let bus = Bus::open(&domain, "bench-sender").expect("bus");
            let publisher = bus.frame_publisher(frame_bytes).expect("frame publisher");
            let header = FrameHeader {
                width: width as u32,
                height: height as u32,
                stride_bytes: width as u32,
                pixel_format: PixelFormat::Mono8 as u32,
                ..FrameHeader::default()
            };
            // Let the receiver's subscriber connect before the first frame.
            std::thread::sleep(Duration::from_millis(100));
            for sequence in 0..frames {
                sleep_until_nanos(start + sequence * INTERVAL_NANOS);
                publisher
                    .publish(
                        FrameHeader { sequence, ..header },
                        |pixels| pixels[0] = sequence as u8,
                        |header| header.trace.mark_emitted(Stage::Grabber, monotonic_nanos()),
                    )
                    .expect("publish");
            }
        }
        Transport::UnixSocket => {
            let mut stream = UnixStream::connect(&socket_path).expect("connect");
            for sequence in 0..frames {
                sleep_until_nanos(start + sequence * INTERVAL_NANOS);
                buffer[8..16].copy_from_slice(&sequence.to_le_bytes());
                buffer[..8].copy_from_slice(&monotonic_nanos().to_le_bytes());
                stream.write_all(&buffer).expect("send frame");
            }
        }
        Transport::Udp => {
            let target: std::net::SocketAddr = ready.trim().parse().expect("receiver address");
            let chunk = DATAGRAM_BYTES - DATAGRAM_HEADER;
            let count = frame_bytes.div_ceil(chunk) as u32;
            let mut datagram = vec![0u8; DATAGRAM_BYTES];
            for sequence in 0..frames {
                sleep_until_nanos(start + sequence * INTERVAL_NANOS);
                let stamp = monotonic_nanos();
                for (index, piece) in buffer.chunks(chunk).enumerate() {
                    datagram[..8].copy_from_slice(&sequence.to_le_bytes());
                    datagram[8..12].copy_from_slice(&(index as u32).to_le_bytes());
                    datagram[12..16].copy_from_slice(&count.to_le_bytes());
                    datagram[16..24].copy_from_slice(&stamp.to_le_bytes());
                    datagram[DATAGRAM_HEADER..DATAGRAM_HEADER + piece.len()].copy_from_slice(piece);
                    udp.send_to(&datagram[..DATAGRAM_HEADER + piece.len()], target)
                        .expect("send datagram");
                }
            }
        }
    }

    let report = lines.next().expect("receiver report").expect("read");
    child.wait().expect("receiver exit");
    let _ = std::fs::remove_file(&socket_path);
    let mut fields = report.split_whitespace();
    let encoded = fields.next().expect("histogram");
    let lost = fields.next().expect("lost").parse().expect("lost count");
    Measured {
        histogram: decode(encoded),
        lost,
    }
}

fn env_usize(name: &str) -> usize {
    std::env::var(name)
        .expect(name)
        .parse()
        .unwrap_or_else(|_| panic!("{name} is a number"))
}

/// The receiving process: prints a ready line, receives the frames, prints its histogram.
fn receiver(code: &str) {
    let transport = Transport::from_code(code);
    let frame_bytes = env_usize("BENCH_WIDTH") * env_usize("BENCH_HEIGHT");
    let frames = env_usize("BENCH_FRAMES") as u64;
    let domain = std::env::var("BENCH_DOMAIN").expect("domain");
    let socket_path = std::env::var("BENCH_SOCKET").expect("socket path");
    let mut histogram = histogram();
    let mut received = 0u64;
    // The sender gives up nothing on the bus and the Unix socket, but UDP may drop; stop at the
    // last frame or when the stream has been quiet for a second.
    let quiet = Duration::from_secs(1);

    match transport {
        Transport::BusPolling | Transport::BusWaitSet => {
            let bus = Bus::open(&domain, "bench-receiver").expect("bus");
            let subscriber = bus.frame_subscriber(32).expect("frame subscriber");
            ready_line("bus");
            let mut record = |header: &FrameHeader| {
                let sent = header.trace.stage(Stage::Grabber).emitted_nanos;
                histogram.saturating_record(monotonic_nanos() - sent);
            };
            if transport == Transport::BusPolling {
                let mut last = monotonic_nanos();
                while received < frames && monotonic_nanos() - last < quiet.as_nanos() as u64 {
                    if let Some(frame) = subscriber.receive().expect("receive") {
                        record(frame.user_header());
                        received += 1;
                        last = monotonic_nanos();
                    }
                }
            } else {
                let waitset = bus.waitset().expect("waitset");
                let guard = waitset.attach_notification(&subscriber).expect("attach");
                while received < frames {
                    let mut woke = false;
                    waitset
                        .wait_and_process_once_with_timeout(
                            |id| {
                                if id.has_event_from(&guard) {
                                    woke = true;
                                    subscriber.take_wakeups().expect("wake-ups");
                                    while let Some(frame) = subscriber.receive().expect("receive") {
                                        record(frame.user_header());
                                        received += 1;
                                    }
                                }
                                CallbackProgression::Continue
                            },
                            quiet,
                        )
                        .expect("wait");
                    if !woke {
                        break;
                    }
                }
            }
        }
        Transport::UnixSocket => {
            let listener = UnixListener::bind(&socket_path).expect("bind");
            ready_line("unix");
            let (mut stream, _) = listener.accept().expect("accept");
            let mut buffer = vec![0u8; frame_bytes];
            while received < frames && stream.read_exact(&mut buffer).is_ok() {
                let sent = u64::from_le_bytes(buffer[..8].try_into().expect("8 bytes"));
                histogram.saturating_record(monotonic_nanos() - sent);
                received += 1;
            }
        }
        Transport::Udp => {
            let socket = UdpSocket::bind("127.0.0.1:0").expect("bind");
            // Room for a few whole 1080p frames, so a scheduling hiccup does not drop datagrams
            // (root may exceed rmem_max with SO_RCVBUFFORCE).
            let room = 16 << 20;
            if nix::sys::socket::setsockopt(&socket, nix::sys::socket::sockopt::RcvBufForce, &room)
                .is_err()
            {
                let _ =
                    nix::sys::socket::setsockopt(&socket, nix::sys::socket::sockopt::RcvBuf, &room);
            }
            socket.set_read_timeout(Some(quiet)).expect("timeout");
            ready_line(&socket.local_addr().expect("address").to_string());
            let mut frame = vec![0u8; frame_bytes];
            let mut datagram = vec![0u8; DATAGRAM_BYTES];
            let chunk = DATAGRAM_BYTES - DATAGRAM_HEADER;
            let (mut current, mut pieces) = (u64::MAX, 0u32);
            while let Ok(len) = socket.recv(&mut datagram) {
                let sequence = u64::from_le_bytes(datagram[..8].try_into().expect("8"));
                let index = u32::from_le_bytes(datagram[8..12].try_into().expect("4")) as usize;
                let count = u32::from_le_bytes(datagram[12..16].try_into().expect("4"));
                let sent = u64::from_le_bytes(datagram[16..24].try_into().expect("8"));
                if sequence != current {
                    (current, pieces) = (sequence, 0);
                }
                let at = index * chunk;
                frame[at..at + len - DATAGRAM_HEADER]
                    .copy_from_slice(&datagram[DATAGRAM_HEADER..len]);
                pieces += 1;
                if pieces == count {
                    histogram.saturating_record(monotonic_nanos() - sent);
                    received += 1;
                    if sequence + 1 == frames {
                        break;
                    }
                }
            }
        }
    }
    println!("{} {}", encode(&histogram), frames - received);
}

fn ready_line(text: &str) {
    println!("{text}");
    std::io::stdout().flush().expect("flush");
}

/// Histograms cross back to the parent as `value:count,…` of the recorded values.
fn encode(histogram: &Histogram<u64>) -> String {
    let pairs: Vec<String> = histogram
        .iter_recorded()
        .map(|v| format!("{}:{}", v.value_iterated_to(), v.count_at_value()))
        .collect();
    if pairs.is_empty() {
        "-".to_owned()
    } else {
        pairs.join(",")
    }
}

fn decode(text: &str) -> Histogram<u64> {
    let mut histogram = histogram();
    for pair in text.split(',').filter(|p| *p != "-") {
        let (value, count) = pair.split_once(':').expect("value:count");
        histogram
            .record_n(value.parse().expect("value"), count.parse().expect("count"))
            .expect("record");
    }
    histogram
}
