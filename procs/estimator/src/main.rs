//! `monocatch-estimator`: estimates the ball's trajectory from the detector's detections and the
//! controller's robot states, and publishes a measurement and an estimate per frame (section V of
//! the paper), with the implementation chosen by `--impl`.
//!
//! Started while another estimator is in the middle of a throw, it reads the measurement history
//! that one publishes, rebuilds the throw from it and publishes an estimate at once (hot swap).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use estimator::Implementation;
use estimator::stream::{ProcessConfig, ThrowEvent, Tracker};
use iceoryx2::prelude::CallbackProgression;
use shared_types::bus::{Bus, Publisher, Subscriber};
use shared_types::clock::monotonic_nanos;
use shared_types::messages::{
    BallEstimate, BallMeasurement, Detection, Heartbeat, RobotState, Stage,
};
use shared_types::services::{
    DEFAULT_DOMAIN, DETECTIONS, ESTIMATES, HEARTBEATS, MEASUREMENTS, ROBOT_STATE,
};

/// Estimates the ball's trajectory and where to catch it.
#[derive(Debug, Parser)]
#[command(name = "monocatch-estimator", version)]
struct Args {
    /// Implementation: paper (section V), linear (drag-free least squares) or ekf (extended
    /// Kalman filter with drag).
    #[arg(long = "impl", default_value = "paper")]
    implementation: Implementation,
    /// Configuration (TOML, tables camera, stream, paper, linear and ekf); missing keys take the
    /// paper's values.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Kinematics–vision latency offset (ms): the camera pose of a detection is the robot state
    /// stream interpolated at the exposure midpoint plus this. Overrides the configuration.
    #[arg(long, allow_hyphen_values = true)]
    latency_offset_ms: Option<f64>,
    /// Bus domain: processes of one cell share it.
    #[arg(long, env = "MONOCATCH_DOMAIN", default_value = DEFAULT_DOMAIN)]
    domain: String,
}

/// Detections the subscriber buffers: a second of frames, so none is lost while a solve runs.
const DETECTION_BUFFER: usize = 256;
/// Robot states buffered between two frames (and a stall): half a second.
const STATE_BUFFER: usize = 256;
/// The measurement history read at start (the service's history).
const HISTORY_BUFFER: usize = 512;
/// How long after start the history is watched for a throw to take over: the running estimator
/// publishes its history to a newcomer with its next measurement.
const JOIN_WINDOW: Duration = Duration::from_secs(2);
/// How often the bus is polled while the history is watched or a detection waits for its
/// robot states.
const POLL: Duration = Duration::from_millis(1);
/// Heartbeat period.
const HEARTBEAT_PERIOD: Duration = Duration::from_millis(100);
/// At most one line per this long for refused detections (ns).
const REFUSAL_LOG_NANOS: u64 = 1_000_000_000;

fn load_config(path: &Path) -> anyhow::Result<ProcessConfig> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// Where the estimates and measurements go, and what was published.
struct Outputs {
    measurements: Publisher<BallMeasurement>,
    estimates: Publisher<BallEstimate>,
    published: u64,
    refused: u64,
    /// When a refused detection was last logged, and how many were refused since without a
    /// line: a stream of unusable detections (a replay of old frames, robot states that
    /// stopped) would otherwise log at the camera's rate.
    refusal_logged_nanos: Option<u64>,
    refusals_unlogged: u64,
    /// Processing time of the newest estimate, for the heartbeat.
    last_processing_nanos: u64,
}

impl Outputs {
    /// Takes one detection into the tracker and publishes what it gives.
    fn take(&mut self, tracker: &mut Tracker, detection: &Detection) -> anyhow::Result<()> {
        let received_nanos = monotonic_nanos();
        let output = match tracker.detection(detection) {
            Ok(output) => output,
            Err(error) => {
                self.refused += 1;
                if self
                    .refusal_logged_nanos
                    .is_none_or(|logged| received_nanos.saturating_sub(logged) >= REFUSAL_LOG_NANOS)
                {
                    let unlogged = std::mem::take(&mut self.refusals_unlogged);
                    tracing::warn!(
                        unlogged_since_last = unlogged,
                        "detection not used: {error}"
                    );
                    self.refusal_logged_nanos = Some(received_nanos);
                } else {
                    self.refusals_unlogged += 1;
                }
                return Ok(());
            }
        };
        if let Some(m) = &output.measurement {
            self.measurements.publish(m)?;
        }
        match output.event {
            Some(ThrowEvent::Started { start_nanos }) => {
                tracing::info!(start_nanos, "throw started")
            }
            Some(ThrowEvent::Finished { start_nanos }) => {
                tracing::info!(start_nanos, "throw estimate final")
            }
            Some(ThrowEvent::Lost { start_nanos }) => tracing::info!(start_nanos, "ball lost"),
            None => {}
        }
        if let Some(mut estimate) = output.estimate {
            estimate
                .trace
                .mark_received(Stage::Estimator, received_nanos);
            let emitted_nanos = monotonic_nanos();
            estimate.trace.mark_emitted(Stage::Estimator, emitted_nanos);
            self.estimates.publish(&estimate)?;
            self.published += 1;
            self.last_processing_nanos = emitted_nanos.saturating_sub(received_nanos);
        }
        Ok(())
    }
}

/// Takes every buffered robot state into the tracker's pose history.
fn drain_states(
    states: &Subscriber<RobotState>,
    tracker: &mut Tracker,
    bad_states: &mut u64,
) -> anyhow::Result<()> {
    while let Some(state) = states.receive()? {
        if let Err(error) = tracker.robot_state(&state) {
            *bad_states += 1;
            tracing::debug!("robot state not used: {error}");
        }
    }
    Ok(())
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let mut config = match &args.config {
        Some(path) => load_config(path)?,
        None => ProcessConfig::default(),
    };
    if let Some(offset) = args.latency_offset_ms {
        anyhow::ensure!(
            offset.is_finite(),
            "--latency-offset-ms {offset} is not a finite number"
        );
        config.stream.latency_offset_ms = offset;
    }
    let wait_ms = config.stream.max_state_wait_ms;
    anyhow::ensure!(
        wait_ms.is_finite() && wait_ms >= 0.0,
        "stream.max_state_wait_ms = {wait_ms}: expected a finite number of milliseconds, 0 or more"
    );
    let state_wait_nanos = (wait_ms * 1e6) as u64;
    let mut tracker =
        Tracker::new(args.implementation, &config).context("building the estimator")?;

    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }

    let bus = Bus::open(&args.domain, "estimator")?;
    // Subscribe to the history before publishing on it, so it holds the other estimator's.
    let mut history = Some(bus.subscriber(&MEASUREMENTS, HISTORY_BUFFER)?);
    let detections = bus.subscriber(&DETECTIONS, DETECTION_BUFFER)?;
    let states = bus.subscriber(&ROBOT_STATE, STATE_BUFFER)?;
    let mut outputs = Outputs {
        measurements: bus.publisher(&MEASUREMENTS)?,
        estimates: bus.publisher(&ESTIMATES)?,
        published: 0,
        refused: 0,
        refusal_logged_nanos: None,
        refusals_unlogged: 0,
        last_processing_nanos: 0,
    };
    let heartbeats = bus.publisher(&HEARTBEATS)?;
    println!(
        "subscribed to the detections of domain {} ({} estimator)",
        args.domain, args.implementation
    );

    let waitset = bus.waitset()?;
    let attach_error = |e| anyhow::anyhow!("cannot attach a subscriber to a WaitSet: {e:?}");
    let _detection_guard = waitset
        .attach_notification(&detections)
        .map_err(attach_error)?;
    let started_nanos = monotonic_nanos();
    let join_until_nanos = started_nanos + JOIN_WINDOW.as_nanos() as u64;
    let mut history_buffer: Vec<BallMeasurement> = Vec::with_capacity(2 * HISTORY_BUFFER);
    let mut heartbeat = Heartbeat::named("estimator", std::process::id());
    let mut next_heartbeat_nanos = started_nanos;
    let mut bad_states = 0u64;
    // Detections taken before the robot states of their time arrived (module docs of
    // `estimator::stream`): their estimates may differ in a replay.
    let mut without_states = 0u64;
    // Detections waiting for the robot states of their time, each with when it arrived.
    let mut waiting: VecDeque<(Detection, u64)> = VecDeque::with_capacity(DETECTION_BUFFER);

    while !stop.load(Ordering::Relaxed) {
        // While the history is watched, poll it often: a throw taken over must be published
        // within a frame period of its history arriving.
        let timeout = if history.is_some() || !waiting.is_empty() {
            POLL
        } else {
            HEARTBEAT_PERIOD
        };
        let waited =
            waitset.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout);
        match waited {
            Ok(_) => {}
            Err(_) if stop.load(Ordering::Relaxed) => break,
            Err(error) => anyhow::bail!("waiting for detections failed: {error:?}"),
        }
        // Wake-ups first: a message sent after this point wakes the next wait.
        detections.take_wakeups()?;
        drain_states(&states, &mut tracker, &mut bad_states)?;

        if let Some(subscriber) = &history {
            while let Some(m) = subscriber.receive()? {
                if history_buffer.len() == history_buffer.capacity() {
                    history_buffer.drain(..HISTORY_BUFFER);
                }
                history_buffer.push(m);
            }
            let now_nanos = monotonic_nanos();
            let carried_on = tracker.throw_start_nanos();
            match tracker.adopt(&history_buffer, now_nanos) {
                Ok(Some(mut estimate)) => {
                    estimate.trace.mark_received(Stage::Estimator, now_nanos);
                    estimate
                        .trace
                        .mark_emitted(Stage::Estimator, monotonic_nanos());
                    outputs.estimates.publish(&estimate)?;
                    outputs.published += 1;
                    let what = if carried_on == Some(estimate.t0_nanos) {
                        "merged frames never received"
                    } else {
                        "took over the throw in progress"
                    };
                    tracing::info!(
                        measurements = estimate.measurements_used,
                        "{what} from the measurement history"
                    );
                }
                Ok(None) => {}
                Err(error) => tracing::warn!("measurement history not used: {error}"),
            }
            // Watched for the whole window: frames published before our subscription began may
            // reach the history after a take-over.
            if now_nanos >= join_until_nanos {
                history = None;
                history_buffer = Vec::new();
            }
        }

        while let Some(detection) = detections.receive()? {
            if waiting.len() == waiting.capacity()
                && let Some((oldest, _)) = waiting.pop_front()
            {
                outputs.take(&mut tracker, &oldest)?;
            }
            waiting.push_back((detection, monotonic_nanos()));
        }
        while let Some(&(detection, arrived_nanos)) = waiting.front() {
            // The states of a backlog of frames must not be overwritten while it is worked off.
            drain_states(&states, &mut tracker, &mut bad_states)?;
            let waited_nanos = monotonic_nanos().saturating_sub(arrived_nanos);
            if !tracker.has_states_for(&detection) {
                if waited_nanos < state_wait_nanos {
                    break;
                }
                without_states += 1;
            }
            waiting.pop_front();
            outputs.take(&mut tracker, &detection)?;
        }

        let now_nanos = monotonic_nanos();
        if now_nanos >= next_heartbeat_nanos {
            heartbeat.stamp_nanos = now_nanos;
            heartbeat.published = outputs.published;
            heartbeat.last_processing_nanos = outputs.last_processing_nanos;
            heartbeats.publish(&heartbeat)?;
            heartbeat.sequence += 1;
            next_heartbeat_nanos = now_nanos + HEARTBEAT_PERIOD.as_nanos() as u64;
        }
    }
    tracing::info!(
        published = outputs.published,
        refused = outputs.refused,
        bad_states,
        without_states,
        "stopped"
    );
    Ok(())
}
