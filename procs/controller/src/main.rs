//! `monocatch-controller`: the 2 ms real-time process. The C4G paces it: every packet it sends is
//! answered within the cycle with the next joint targets (paper VI–VII), computed from the latest
//! estimate and detection on the bus, taken without waiting.
//!
//! Each cycle's command is computed right after the previous reply went out, for the next
//! packet's expected arrival: a packet is answered with a command already made, so the reply
//! waits only for the loop's wake-up, never for the kinematics. (The controller's feedback is its
//! own commanded joints, so nothing in the packet is missing from that computation; an estimate
//! acts one cycle later for it.)
//!
//! The only blocking call of the cycle is the `recv` that waits for the C4G's next packet; its
//! timeout (`--drive-off-ms`) is how a C4G that stopped sending (drive off, cable) is noticed: the
//! process reports it and waits for a new handshake. When packets have queued up (the loop was
//! late), only the newest is answered — the older ones' deadlines have passed — and with
//! [`Controller::extrapolate`] one cycle on from the command made, which costs no kinematics.
//!
//! SIGINT/SIGTERM bring the arm to rest within its limits, then leave open mode (the exit status
//! in every reply until the C4G reports its axes out of open mode), then exit 0. SIGUSR1 prints
//! the cycle statistics, which are also printed at exit.

mod timing;

use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use controller::{C4gSession, Command, Controller, ControllerConfig, SessionEvent};
use shared_types::bus::{Bus, Publisher, Subscriber};
use shared_types::c4g::INIT_PACKET_LEN;
use shared_types::camera::CameraIntrinsics;
use shared_types::clock::monotonic_nanos;
use shared_types::config::CellConfig;
use shared_types::kinematics::SmartSixOnTrack;
use shared_types::messages::{
    BallEstimate, Detection, GripperCommand, Heartbeat, RobotState, Stage, Trace,
};
use shared_types::realtime::{RealtimeSettings, enter_realtime};
use shared_types::services::{
    DEFAULT_DOMAIN, DETECTIONS, ESTIMATES, GRIPPER, HEARTBEATS, ROBOT_STATE,
};
use shared_types::udp::StampedSocket;
use timing::CycleStats;

/// The catching controller: answers the C4G every 2 ms.
#[derive(Debug, Parser)]
#[command(name = "monocatch-controller", version)]
struct Args {
    /// UDP address to listen on; the PC is the server. A real cell uses port 1000, the
    /// simulated cell 127.0.0.1:11000.
    #[arg(long, default_value = "0.0.0.0:1000")]
    listen: SocketAddr,
    /// Controller configuration (TOML); missing keys take the paper's values.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Cell configuration (TOML) for the camera intrinsics; defaults without it.
    #[arg(long)]
    cell: Option<PathBuf>,
    /// Pin the control thread to this core.
    #[arg(long)]
    cpu: Option<usize>,
    /// Run the control thread under SCHED_FIFO at this priority (1–99).
    #[arg(long)]
    fifo_priority: Option<u8>,
    /// Bus domain: processes of one cell share it.
    #[arg(long, env = "MONOCATCH_DOMAIN", default_value = DEFAULT_DOMAIN)]
    domain: String,
    /// No packet for this long (ms) in the cyclic exchange means the C4G stopped sending.
    #[arg(long, default_value_t = 100)]
    drive_off_ms: u64,
    /// Give up leaving open mode after this long (ms) without the C4G confirming it.
    #[arg(long, default_value_t = 2000)]
    exit_timeout_ms: u64,
}

/// Cycles between heartbeats: 50 × 2 ms ≈ 10 Hz.
const HEARTBEAT_CYCLES: u64 = 50;
/// Malformed packets logged one by one before the log only counts them.
const LOGGED_MALFORMED: u64 = 10;
/// A commanded speed below this (rad/s, m/s) counts as at rest for the shutdown.
const AT_REST: f64 = 1e-6;

/// The bus ports of the process.
struct Ports {
    estimates: Subscriber<BallEstimate>,
    detections: Subscriber<Detection>,
    robot_state: Publisher<RobotState>,
    gripper: Publisher<GripperCommand>,
    heartbeats: Publisher<Heartbeat>,
}

/// What the loop keeps between cycles; nothing in it allocates once built.
struct Loop {
    args: Args,
    config: ControllerConfig,
    robot: SmartSixOnTrack,
    camera: CameraIntrinsics,
    controller: Controller,
    session: C4gSession,
    ports: Ports,
    stats: CycleStats,
    estimate: Option<BallEstimate>,
    detection: Option<Detection>,
    /// The command for the next packet, made right after the last reply.
    next_command: Option<Command>,
    /// When the command in flight was made, from the bus as it was then.
    command_made_nanos: u64,
    last_gripper: Option<u32>,
    heartbeat: Heartbeat,
    cycle: u64,
    last_cycle_nanos: Option<u64>,
    /// When SIGINT/SIGTERM asked for the stop.
    exit_started_nanos: Option<u64>,
    /// When the exit from open mode was requested of the C4G.
    exit_requested_nanos: Option<u64>,
}

fn load_controller_config(path: &PathBuf) -> anyhow::Result<ControllerConfig> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    ControllerConfig::from_toml_str(&text).with_context(|| path.display().to_string())
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let config = match &args.config {
        Some(path) => load_controller_config(path)?,
        None => ControllerConfig::default(),
    };
    let camera = match &args.cell {
        Some(path) => CellConfig::load(path)?.camera,
        None => CameraIntrinsics::default(),
    };
    let robot = SmartSixOnTrack::default();
    let controller = Controller::new(config, robot.clone(), camera)?;

    let stop = Arc::new(AtomicBool::new(false));
    let report = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("signal handlers")?;
    }
    signal_hook::flag::register(signal_hook::consts::SIGUSR1, Arc::clone(&report))
        .context("signal handlers")?;

    let bus = Bus::open(&args.domain, "controller")?;
    let ports = Ports {
        estimates: bus.subscriber(&ESTIMATES, ESTIMATES.qos.subscriber_max_buffer)?,
        detections: bus.subscriber(&DETECTIONS, DETECTIONS.qos.subscriber_max_buffer)?,
        robot_state: bus.publisher(&ROBOT_STATE)?,
        gripper: bus.publisher(&GRIPPER)?,
        heartbeats: bus.publisher(&HEARTBEATS)?,
    };
    let socket = UdpSocket::bind(args.listen)
        .with_context(|| format!("cannot listen on UDP {}", args.listen))?;
    socket.set_read_timeout(Some(Duration::from_millis(args.drive_off_ms.max(1))))?;
    let mut socket =
        StampedSocket::new(socket).context("asking for the UDP socket's receive stamps")?;
    // Warnings (no privilege for SCHED_FIFO, no such core) are logged by enter_realtime: the
    // loop then runs without bounded latency, and says so once here.
    let warnings = enter_realtime(&RealtimeSettings {
        cpu: args.cpu,
        fifo_priority: args.fifo_priority,
        lock_memory: true,
    });
    if !warnings.is_empty() {
        tracing::warn!("real-time set-up incomplete: cycle latencies are not bounded");
    }
    // Tells a script or test that packets sent from now on are answered.
    println!(
        "listening on {} in domain {}",
        socket.socket().local_addr()?,
        args.domain
    );

    let heartbeat = Heartbeat::named("controller", std::process::id());
    let mut state = Loop {
        args,
        config,
        robot,
        camera,
        controller,
        session: C4gSession::new(),
        ports,
        stats: CycleStats::new()?,
        estimate: None,
        detection: None,
        next_command: None,
        command_made_nanos: 0,
        last_gripper: None,
        heartbeat,
        cycle: 0,
        last_cycle_nanos: None,
        exit_started_nanos: None,
        exit_requested_nanos: None,
    };
    let outcome = state.run(&mut socket, &stop, &report);
    state.stats.print("at exit");
    outcome
}

impl Loop {
    fn run(
        &mut self,
        socket: &mut StampedSocket,
        stop: &AtomicBool,
        report: &AtomicBool,
    ) -> anyhow::Result<()> {
        let mut input = [0u8; INIT_PACKET_LEN + 64];
        let mut output = [0u8; INIT_PACKET_LEN + 64];
        loop {
            if report.swap(false, Ordering::Relaxed) {
                self.stats.print("on SIGUSR1");
            }
            if stop.load(Ordering::Relaxed) && self.exit_started_nanos.is_none() {
                self.begin_shutdown();
            }
            let datagram = match socket.receive(&mut input) {
                Ok(datagram) => datagram,
                // A signal: its flag is looked at on the next turn.
                Err(error) if error.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(error)
                    if matches!(
                        error.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    if self.on_silence(stop)? {
                        return Ok(());
                    }
                    continue;
                }
                Err(error) => return Err(error).context("receiving from the C4G"),
            };
            // Packets queued behind this one mean the loop is late: their predecessors' deadlines
            // have passed, and a reply to them would only carry a stale sequence number. Answer
            // the newest, cheaply (extrapolated), and count the others: stale, or malformed
            // when they could not have been taken anyway.
            let (mut datagram, mut late) = (datagram, false);
            while datagram_waiting(socket.socket()) {
                match socket.receive(&mut input) {
                    Ok(newer) => {
                        if self.session.could_take(datagram.len) {
                            self.stats.stale += 1;
                        } else {
                            self.stats.malformed += 1;
                        }
                        (datagram, late) = (newer, true);
                    }
                    Err(_) => break,
                }
            }
            let (len, peer, received_nanos) = (datagram.len, datagram.from, datagram.read_nanos);
            let event = match self.session.receive(&input[..len], &mut output) {
                Ok(event) => event,
                Err(error) => {
                    self.stats.malformed += 1;
                    if self.stats.malformed <= LOGGED_MALFORMED {
                        tracing::warn!(from = %peer, "packet refused: {error}");
                    }
                    continue;
                }
            };
            let reply_len = match event {
                SessionEvent::Answered { reply_len } => reply_len,
                SessionEvent::Restarted { reply_len } => {
                    self.stats.drive_offs += 1;
                    tracing::warn!("the C4G restarted its handshake (drive off); starting over");
                    self.start_over()?;
                    reply_len
                }
                SessionEvent::Cycle {
                    measured,
                    following_error,
                    ..
                } => {
                    if let Some(error) = following_error {
                        tracing::error!(
                            axis = error.axis,
                            error_rev = error.error_rev,
                            threshold_rev = error.threshold_rev,
                            "following error over the C4G's threshold: reported, the C4G drives off"
                        );
                    }
                    let command = match self.next_command.take() {
                        Some(_) if late => {
                            self.stats.extrapolated += 1;
                            self.controller.extrapolate()
                        }
                        Some(command) => Some(command),
                        // The first cycle: nothing made ahead yet.
                        None => Some(self.compute(received_nanos, &measured)),
                    };
                    if self.shutdown_overdue(received_nanos) {
                        tracing::warn!("the C4G did not confirm leaving open mode; exiting");
                        return Ok(());
                    }
                    match self
                        .session
                        .reply(command.as_ref().map(|c| &c.joints), &mut output)
                    {
                        Ok(reply_len) => {
                            // Timed as handed to the kernel: once sent, the receiver it wakes
                            // may preempt this loop before it could read the clock.
                            let sent_nanos = monotonic_nanos();
                            send(socket.socket(), &output[..reply_len], peer);
                            self.after_cycle(
                                datagram.arrival_nanos,
                                received_nanos,
                                sent_nanos,
                                &measured,
                                command,
                            );
                            if self.session.is_closed() {
                                tracing::info!("the C4G has left open mode");
                                return Ok(());
                            }
                            let next_nanos = datagram.arrival_nanos + self.cycle_nanos();
                            self.next_command = Some(self.compute(next_nanos, &measured));
                            continue;
                        }
                        Err(error) => {
                            tracing::warn!("no reply: {error}");
                            continue;
                        }
                    }
                }
            };
            send(socket.socket(), &output[..reply_len], peer);
        }
    }

    fn cycle_nanos(&self) -> u64 {
        (self.config.cycle_secs * 1e9).round() as u64
    }

    /// The command for the packet expected at `for_nanos`, from what the bus holds now; its
    /// time is the compute histogram's.
    fn compute(&mut self, for_nanos: u64, measured: &controller::MeasuredJoints) -> Command {
        let started_nanos = monotonic_nanos();
        // Drain the bus without waiting; a newer sample replaces the one kept.
        if let Ok(Some(estimate)) = self.ports.estimates.latest() {
            let mut estimate = estimate;
            estimate
                .trace
                .mark_received(Stage::Controller, started_nanos);
            self.estimate = Some(estimate);
        }
        if let Ok(Some(detection)) = self.ports.detections.latest() {
            self.detection = Some(detection);
        }
        let command = self.controller.step(
            for_nanos,
            measured,
            self.estimate.as_ref(),
            self.detection.as_ref(),
        );
        self.command_made_nanos = started_nanos;
        let took_nanos = monotonic_nanos().saturating_sub(started_nanos);
        self.stats.record_compute(took_nanos);
        self.heartbeat.last_processing_nanos = took_nanos;
        command
    }

    /// Publishes the cycle's state and records its timing.
    fn after_cycle(
        &mut self,
        arrival_nanos: u64,
        received_nanos: u64,
        sent_nanos: u64,
        measured: &controller::MeasuredJoints,
        command: Option<Command>,
    ) {
        if let Some(previous) = self.last_cycle_nanos {
            self.stats
                .record_period(received_nanos.saturating_sub(previous));
        }
        self.last_cycle_nanos = Some(received_nanos);
        self.stats
            .record_reply(sent_nanos.saturating_sub(arrival_nanos));
        // The estimate the sent command was made from, from the making to the send.
        let mut trace = self.estimate.map_or(Trace::default(), |e| e.trace);
        trace.mark_received(Stage::Controller, self.command_made_nanos);
        trace.mark_emitted(Stage::Controller, sent_nanos);
        let state = measured.robot_state(&self.robot, self.cycle, received_nanos, trace);
        if self.ports.robot_state.publish(&state).is_ok() {
            self.heartbeat.published += 1;
        }
        if let Some(command) = command {
            let action = command.gripper as u32;
            if self.last_gripper != Some(action) {
                let message = GripperCommand {
                    stamp_nanos: sent_nanos,
                    action,
                    trace,
                    ..GripperCommand::default()
                };
                if self.ports.gripper.publish(&message).is_ok() {
                    self.last_gripper = Some(action);
                }
            }
        }
        if self.cycle.is_multiple_of(HEARTBEAT_CYCLES) {
            self.heartbeat.stamp_nanos = sent_nanos;
            // Best effort: a heartbeat that cannot be sent is the supervisor's to notice.
            let _ = self.ports.heartbeats.publish(&self.heartbeat);
            self.heartbeat.sequence += 1;
            // Nothing waits on these subscribers' notifications; drop them so none pile up.
            let _ = self.ports.estimates.take_wakeups();
            let _ = self.ports.detections.take_wakeups();
        }
        self.cycle += 1;
    }

    /// SIGINT/SIGTERM: stop the arm; the exit request follows once it is at rest.
    fn begin_shutdown(&mut self) {
        tracing::info!("stopping: bringing the arm to rest");
        self.controller.request_stop();
        self.exit_started_nanos = Some(monotonic_nanos());
    }

    /// No packet within the drive-off time. Returns whether the process should end.
    fn on_silence(&mut self, stop: &AtomicBool) -> anyhow::Result<bool> {
        if stop.load(Ordering::Relaxed) {
            // Shutting down and the C4G is silent: nothing more to bring to rest.
            tracing::info!("stopping: the C4G is silent");
            return Ok(true);
        }
        if self.session.state() == controller::session::SessionState::Cyclic {
            self.stats.drive_offs += 1;
            tracing::warn!(
                silent_ms = self.args.drive_off_ms,
                "the C4G stopped sending (drive off?); waiting for a new handshake"
            );
            self.session = C4gSession::new();
            self.start_over()?;
        }
        Ok(false)
    }

    /// Drops the motion planned so far: after a drive-off the arm stands braked where it
    /// stopped, and the next cyclic exchange starts from there.
    fn start_over(&mut self) -> anyhow::Result<()> {
        self.controller = Controller::new(self.config, self.robot.clone(), self.camera)?;
        self.next_command = None;
        self.last_cycle_nanos = None;
        Ok(())
    }

    /// Called before each reply while shutting down: asks the C4G to leave open mode once the
    /// arm is at rest. Returns whether the C4G has failed to confirm for too long.
    fn shutdown_overdue(&mut self, now_nanos: u64) -> bool {
        if self.exit_started_nanos.is_none() {
            return false;
        }
        let at_rest = self
            .controller
            .last_command()
            .is_none_or(|c| c.velocities.amax() < AT_REST);
        if at_rest && self.exit_requested_nanos.is_none() {
            tracing::info!("the arm is at rest: leaving open mode");
            self.session.request_exit();
            self.exit_requested_nanos = Some(now_nanos);
        }
        self.exit_requested_nanos.is_some_and(|requested| {
            now_nanos.saturating_sub(requested) > self.args.exit_timeout_ms * 1_000_000
        })
    }
}

/// Sends a reply; a failure (the C4G's port closed for a moment) is logged, the loop goes on and
/// the C4G's next packet is answered as usual.
fn send(socket: &UdpSocket, bytes: &[u8], peer: SocketAddr) {
    if let Err(error) = socket.send_to(bytes, peer) {
        tracing::warn!(to = %peer, "reply not sent: {error}");
    }
}

/// Whether another datagram is already queued: this cycle started late, so its reply must not
/// wait for a full computation. A non-blocking peek; no data is consumed.
fn datagram_waiting(socket: &UdpSocket) -> bool {
    let mut byte = [0u8; 1];
    // SAFETY: `byte` is a valid, writable buffer of the length passed, alive for the call; the
    // descriptor belongs to `socket`, which outlives it.
    let peeked = unsafe {
        libc::recv(
            socket.as_raw_fd(),
            byte.as_mut_ptr().cast(),
            byte.len(),
            libc::MSG_PEEK | libc::MSG_DONTWAIT,
        )
    };
    peeked >= 0
}
