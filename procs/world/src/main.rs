//! `monocatch-world`: the simulated cell in real time.
//!
//! Every physics step (the scenario's, ≤ 0.5 ms) on absolute CLOCK_MONOTONIC deadlines it steps
//! the cell and publishes its ground truth on the truth service (stamped with the time of that
//! state); every 2 ms it sends the C4G's packet to the controller over UDP and takes the replies
//! that come back within the cycle. While its physics runs behind the clock a packet waits for
//! it (`PacketSchedule`), and the cycles passed meanwhile go unsent. It takes gripper commands
//! from the controller, publishes the cell's events, writes the 250 Hz motion-capture log, and
//! logs each throw's outcome and, at exit, the C4G's counters. Before a controller answers, the C4G keeps sending synchronisation
//! packets; after a drive-off it restarts its handshake once the arm is at rest. As a person
//! throwing would, it releases a throw only once the arm has settled back in its ready pose
//! (`--initial-joints`), up to `READY_WAIT_MAX_S` after the throw's schedule.

use std::fs::File;
use std::io::{BufWriter, ErrorKind, Write};
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, TryRecvError, sync_channel};

use anyhow::Context;
use clap::Parser;
use shared_types::bus::Bus;
use shared_types::c4g::INIT_PACKET_LEN;
use shared_types::clock::{monotonic_nanos, sleep_until_nanos};
use shared_types::kinematics::JointVector;
use shared_types::messages::{GripperAction, ThrowOutcome};
use shared_types::realtime::{RealtimeSettings, enter_realtime};
use shared_types::services::{CELL_EVENTS, DEFAULT_DOMAIN, GRIPPER, TRUTH};
use shared_types::udp::StampedSocket;
use world::cell::{Cell, CellConfig};
use world::emulator::{DeadlinePolicy, EmulatorConfig, EmulatorPhase, PacketSchedule, ReplyEffect};
use world::truth_log::{write_header, write_row};
use world::{READY_WAIT_MAX_S, Scenario, Throw, ThrowClass, ThrowGenerator};

/// Runs the simulated cell in real time.
#[derive(Debug, Parser)]
#[command(name = "monocatch-world", version)]
struct Args {
    /// Bus domain: processes of one cell share it.
    #[arg(long, env = "MONOCATCH_DOMAIN", default_value = DEFAULT_DOMAIN)]
    domain: String,
    /// Scenario file (TOML); the built-in default scenario without it.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// UDP address of the controller's C4G server.
    #[arg(long, default_value = "127.0.0.1:11000")]
    controller: SocketAddr,
    /// Throws to make (0: until SIGINT/SIGTERM).
    #[arg(long, default_value_t = 10)]
    throws: u64,
    /// Index of the first throw in the scenario.
    #[arg(long, default_value_t = 0)]
    first_throw: u64,
    /// Only throws of this kind (flying, bouncing or rolling): the first `--throws` of them from
    /// `--first-throw` on, as the paper threw each kind in a series of its own.
    #[arg(long)]
    class: Option<ThrowClass>,
    /// Seconds between releases.
    #[arg(long, default_value_t = 4.0)]
    interval_s: f64,
    /// Seconds from start to the first release (time for the controller to connect).
    #[arg(long, default_value_t = 3.0)]
    first_release_s: f64,
    /// Write the 250 Hz motion-capture log (CSV) here.
    #[arg(long)]
    truth_log: Option<PathBuf>,
    /// What a missed C4G reply deadline does: `strict` (drive-off, like the real C4G) or
    /// `tolerate:N` (hold the last target through up to N consecutive misses).
    #[arg(long, default_value = "strict")]
    c4g_policy: DeadlinePolicy,
    /// Pin the loop to this core.
    #[arg(long)]
    cpu: Option<usize>,
    /// Run the loop under SCHED_FIFO at this priority (1–99).
    #[arg(long)]
    fifo_priority: Option<u8>,
    /// Lock all memory (mlockall).
    #[arg(long)]
    lock_memory: bool,
    /// The arm's joints at start-up, `q1,…,q6` (rad) and the track (m): where the operator left
    /// it, e.g. with the camera watching the thrower. Default: the arm model's.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    initial_joints: Option<Vec<f64>>,
}

/// Keeps a drive-off visible for a while before the C4G restarts (ns).
const RESTART_AFTER_REST_NANOS: u64 = 1_000_000_000;
/// How far ahead of its release a throw is handed to the cell (ns).
const SCHEDULE_AHEAD_NANOS: u64 = 200_000_000;
/// How often the socket is polled for replies while waiting for the next step (ns).
const REPLY_POLL_NANOS: u64 = 100_000;
/// Longest a C4G packet waits for the physics to catch up with the clock before it goes out
/// stale (ns): ten cycles, far beyond the few milliseconds a preemption costs, so only a
/// physics slower than real time sends one, and the link and its handshake still go on.
const MAX_HOLD_NANOS: u64 = 20_000_000;

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    anyhow::ensure!(
        args.interval_s.is_finite() && args.interval_s > 0.0,
        "--interval-s must be positive"
    );
    anyhow::ensure!(
        args.first_release_s.is_finite() && args.first_release_s >= 0.0,
        "--first-release-s must not be negative"
    );
    let scenario = match &args.scenario {
        Some(path) => Scenario::load(path)?,
        None => Scenario::default(),
    };

    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }

    let bus = Bus::open(&args.domain, "world")?;
    let truth_publisher = bus.publisher(&TRUTH)?;
    let event_publisher = bus.publisher(&CELL_EVENTS)?;
    let gripper_commands = bus.subscriber(&GRIPPER, 8)?;

    let socket = UdpSocket::bind("0.0.0.0:0").context("binding the C4G's UDP socket")?;
    socket
        .set_nonblocking(true)
        .context("making the C4G's socket non-blocking")?;
    let mut socket =
        StampedSocket::new(socket).context("asking for the C4G socket's receive stamps")?;
    let mut truth_log = match &args.truth_log {
        Some(path) => {
            let mut out = BufWriter::new(
                File::create(path).with_context(|| format!("creating {}", path.display()))?,
            );
            write_header(&mut out)?;
            Some(out)
        }
        None => None,
    };
    let throws = prepare_throws(&scenario, args.first_throw, args.throws, args.class)?;

    enter_realtime(&RealtimeSettings {
        cpu: args.cpu,
        fifo_priority: args.fifo_priority,
        lock_memory: args.lock_memory,
    });
    // The clock starts after every set-up step, so the loop begins on time.
    let start_nanos = monotonic_nanos();
    let mut config = CellConfig {
        emulator: EmulatorConfig {
            policy: args.c4g_policy,
            ..EmulatorConfig::default()
        },
        start_nanos,
        ..CellConfig::default()
    };
    if let Some(joints) = &args.initial_joints {
        anyhow::ensure!(
            joints.len() == JointVector::zeros().len(),
            "--initial-joints: {} values given, the arm and its track have 7 axes",
            joints.len()
        );
        config.arm.initial_joints = JointVector::from_column_slice(joints);
    }
    let mut cell = Cell::new(scenario, config)?;
    let step_nanos = cell.step_nanos();
    let cycle_nanos = cell.emulator().cycle_nanos();
    tracing::info!(
        controller = %args.controller,
        policy = %args.c4g_policy,
        step_us = step_nanos / 1000,
        "world running"
    );

    let interval_nanos = (args.interval_s * 1e9) as u64;
    let ready_wait_max_nanos = (READY_WAIT_MAX_S * 1e9) as u64;
    let mut next_release = start_nanos + (args.first_release_s * 1e9) as u64;
    let mut begun = 0_u64;
    let mut generator_done = false;
    let mut packet = vec![0_u8; INIT_PACKET_LEN];
    let mut received = vec![0_u8; 2048];
    let mut schedule = PacketSchedule::new(start_nanos, cycle_nanos, step_nanos, MAX_HOLD_NANOS);
    let mut at_rest_since: Option<u64> = None;
    let mut tick = start_nanos;
    let mut send_failures = 0_u64;

    while !stop.load(Ordering::Relaxed) {
        tick += step_nanos;
        wait_for(
            tick,
            &mut socket,
            &mut received,
            &args.controller,
            &mut cell,
        );

        cell.advance_to_with(tick, |truth| {
            if let Err(e) = truth_publisher.publish(truth) {
                tracing::warn!("publishing truth: {e}");
            }
        })?;
        // Applied from now, within the coming step.
        while let Some(command) = gripper_commands.receive()? {
            match GripperAction::try_from(command.action) {
                Ok(action) => cell.command_gripper(action, tick)?,
                Err(e) => tracing::warn!("gripper command ignored: {e}"),
            }
        }
        if schedule.due(tick, monotonic_nanos()) {
            let len = cell.c4g_packet(tick, &mut packet)?;
            // Behind its tick (the physics, a preemption), the reply's deadline runs from now.
            cell.emulator_mut().packet_left_at(monotonic_nanos());
            // Nobody listening yet gives ECONNREFUSED; the C4G just keeps sending.
            if socket
                .socket()
                .send_to(&packet[..len], args.controller)
                .is_err()
            {
                send_failures += 1;
            }
            restart_after_drive_off(&mut cell, tick, &mut at_rest_since);
        }

        for event in cell.drain_events() {
            event_publisher.publish(&event)?;
            match ThrowOutcome::try_from(event.outcome) {
                Ok(ThrowOutcome::Released) => {
                    tracing::info!(throw = event.throw_index, "released")
                }
                Ok(outcome) => tracing::info!(
                    throw = event.throw_index,
                    ?outcome,
                    ball_from_grasp_centre_m = ?event.ball_in_gripper_m,
                    relative_speed_mps = event.relative_speed_mps,
                    "outcome"
                ),
                Err(e) => tracing::warn!("{e}"),
            }
        }
        if let Some(out) = truth_log.as_mut() {
            for row in cell.drain_mocap() {
                if let Err(e) = write_row(out, &row) {
                    tracing::warn!("truth log: {e}");
                }
            }
        } else {
            cell.drain_mocap().for_each(drop);
        }

        // The next throw goes to the cell shortly before its release, once the arm has settled
        // in its ready pose: the thrower waits for it, up to READY_WAIT_MAX_S past the schedule.
        let due = !generator_done && tick + SCHEDULE_AHEAD_NANOS >= next_release;
        if due
            && (cell.emulator().arm().is_settled_in_ready_pose()
                || tick + SCHEDULE_AHEAD_NANOS >= next_release + ready_wait_max_nanos)
        {
            match throws.try_recv() {
                Ok(throw) => {
                    let release = next_release.max(tick + SCHEDULE_AHEAD_NANOS);
                    if release > next_release + step_nanos {
                        tracing::info!(
                            throw = throw.index,
                            waited_s = (release - next_release) as f64 * 1e-9,
                            settled = cell.emulator().arm().is_settled_in_ready_pose(),
                            "the thrower waited for the arm"
                        );
                    }
                    tracing::info!(throw = throw.index, class = ?throw.class, "scheduled");
                    cell.begin_prepared_throw(throw, release)?;
                    next_release = release + interval_nanos;
                    begun += 1;
                }
                Err(TryRecvError::Empty) => {}
                Err(TryRecvError::Disconnected) => generator_done = true,
            }
        }
        let all_made = args.throws != 0 && begun >= args.throws;
        if (all_made || generator_done) && cell.current_throw().is_none() {
            break;
        }
    }

    if let Some(mut out) = truth_log {
        out.flush()?;
    }
    let counters = cell.emulator().counters();
    tracing::info!(
        sent = counters.sent,
        accepted = counters.accepted,
        malformed = counters.malformed,
        late = counters.late,
        foreign = counters.foreign,
        wrong_sequence = counters.wrong_sequence,
        missed = counters.missed,
        handshake_restarts = counters.handshake_restarts,
        unsent = schedule.unsent(),
        stale = schedule.stale(),
        send_failures,
        "C4G counters"
    );
    for drive_off in cell.emulator().drive_offs() {
        tracing::info!(
            at_nanos = drive_off.at_nanos,
            "drive-off: {}",
            drive_off.reason
        );
    }
    Ok(())
}

/// Makes the throws on a thread of their own: solving a launch takes longer than a cycle.
fn prepare_throws(
    scenario: &Scenario,
    first: u64,
    count: u64,
    class: Option<ThrowClass>,
) -> anyhow::Result<Receiver<Throw>> {
    let generator = ThrowGenerator::new(scenario.clone())?;
    let (sender, receiver) = sync_channel(2);
    std::thread::Builder::new()
        .name("throws".into())
        .spawn(move || {
            let (mut index, mut made) = (first, 0);
            while count == 0 || made < count {
                match generator.throw(index) {
                    Ok(throw) if class.is_none_or(|class| throw.class == class) => {
                        made += 1;
                        if sender.send(throw).is_err() {
                            return;
                        }
                    }
                    Ok(_) => {}
                    Err(e) => {
                        made += 1;
                        tracing::warn!("skipping: {e}");
                    }
                }
                index += 1;
            }
        })
        .context("starting the throw generator")?;
    Ok(receiver)
}

/// Waits until `deadline_nanos`, handing every datagram that arrives meanwhile to the C4G with
/// the kernel's arrival time (see `shared_types::udp`). The socket is drained even when the
/// deadline has passed already, so replies are never left waiting behind a late loop.
fn wait_for(
    deadline_nanos: u64,
    socket: &mut StampedSocket,
    buffer: &mut [u8],
    controller: &SocketAddr,
    cell: &mut Cell,
) {
    loop {
        loop {
            match socket.receive(buffer) {
                Ok(datagram) if datagram.from == *controller => {
                    let effect = cell.c4g_reply(&buffer[..datagram.len], datagram.arrival_nanos);
                    if let Ok(ReplyEffect::DroveOff(reason)) = effect {
                        tracing::warn!("C4G drive-off: {reason}");
                    }
                }
                Ok(_) => cell.emulator_mut().count_foreign(),
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                // ECONNREFUSED from an earlier send while no controller listens: nothing to read.
                Err(_) => {}
            }
        }
        let now = monotonic_nanos();
        if now >= deadline_nanos {
            return;
        }
        sleep_until_nanos(deadline_nanos.min(now + REPLY_POLL_NANOS));
    }
}

/// After a drive-off, once the arm has been at rest for a while, the C4G restarts its
/// handshake so that a controller can connect again.
fn restart_after_drive_off(cell: &mut Cell, now_nanos: u64, at_rest_since: &mut Option<u64>) {
    let emulator = cell.emulator();
    if emulator.phase() != EmulatorPhase::DrivenOff || !emulator.arm().is_at_rest() {
        *at_rest_since = None;
        return;
    }
    let since = *at_rest_since.get_or_insert(now_nanos);
    if now_nanos - since >= RESTART_AFTER_REST_NANOS {
        tracing::info!("C4G restarting its handshake after the drive-off");
        cell.emulator_mut().restart();
        *at_rest_since = None;
    }
}
