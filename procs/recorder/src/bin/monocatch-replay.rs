//! `monocatch-replay`: publishes the services of a recording with their original timing (or
//! faster, or one record per Enter, or frames paced by a detector), in place of the processes
//! that made them.

use std::collections::{BTreeMap, BTreeSet};
use std::io::BufRead;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use clap::Parser;
use recorder::payload::{decode_frame, decode_message};
use recorder::{RecordRef, Recording, ServiceId};
use shared_types::bus::{Bus, BusError, FramePublisher, Message, Publisher, Subscriber};
use shared_types::clock::{monotonic_nanos, sleep_until_nanos};
use shared_types::messages::{
    BallEstimate, BallMeasurement, CellEvent, CellTruth, Detection, GripperCommand, Heartbeat,
    RobotState,
};
use shared_types::services::{
    CELL_EVENTS, DEFAULT_DOMAIN, DETECTIONS, ESTIMATES, FRAMES_SERVICE, GRIPPER, HEARTBEATS,
    MEASUREMENTS, ROBOT_STATE, TRUTH, Topic,
};

/// Publishes a recording's services on the bus.
#[derive(Debug, Parser)]
#[command(name = "monocatch-replay", version)]
struct Args {
    /// The recording's directory.
    path: PathBuf,
    /// Bus domain to publish in.
    #[arg(long, env = "MONOCATCH_DOMAIN", default_value = DEFAULT_DOMAIN)]
    domain: String,
    /// Services to publish, comma-separated, or `all`.
    #[arg(long, default_value = "all")]
    services: String,
    /// Playback speed: 2 publishes twice as fast as recorded.
    #[arg(long, default_value_t = 1.0, conflicts_with_all = ["as_fast_as_possible", "step"])]
    speed: f64,
    /// Publish without waiting between records.
    #[arg(long, conflicts_with = "step")]
    as_fast_as_possible: bool,
    /// Publish one record each time Enter is pressed on standard input.
    #[arg(long)]
    step: bool,
    /// Publish only the frames the recording's detector searched (those it holds a detection
    /// of), each once the detection of the frame before is on the bus: the detector replayed
    /// into then searches exactly the frames the recorded one did, however slow it is, and so
    /// reproduces its detections.
    #[arg(long, conflicts_with = "step")]
    as_searched: bool,
    /// Start this many seconds after the recording's first record.
    #[arg(long, conflicts_with = "throw")]
    from_s: Option<f64>,
    /// Start at throw N (0 the first): a cell's release event, or a ball's first detection.
    #[arg(long)]
    throw: Option<usize>,
    /// How long the publishers stay up after the last record (ms): a subscriber loses the
    /// samples of a publisher that is gone, so a slow subscriber needs this to take the last ones.
    #[arg(long, default_value_t = 1000)]
    linger_ms: u64,
}

/// How long `--as-searched` waits for the detection of a frame it published.
const DETECTION_WAIT_NANOS: u64 = 10_000_000_000;
/// How long one wait for it lasts before the stop flag and the deadline are checked again.
const DETECTION_POLL: std::time::Duration = std::time::Duration::from_millis(100);

/// A frame as its detection names it: sequence number and exposure end (a restarted camera
/// counts from 0 again).
type FrameKey = (u64, u64);

/// `--as-searched`: the frames the recording's detector searched, and the detection awaited.
struct AsSearched {
    searched: BTreeSet<FrameKey>,
    detections: Subscriber<Detection>,
    /// The frame published last, whose detection is awaited before the next is published.
    awaited: Option<FrameKey>,
    /// Frames left out because the recording's detector did not search them.
    left_out: u64,
}

impl AsSearched {
    fn new(bus: &Bus, recording: &Recording) -> anyhow::Result<Self> {
        let mut searched = BTreeSet::new();
        for position in 0..recording.len() {
            let Ok(record) = recording.record(position) else {
                continue;
            };
            if record.service == ServiceId::Detections {
                let detection: Detection =
                    decode_message(record.payload).context("a detections record")?;
                searched.insert((detection.frame_sequence, detection.exposure_end_nanos));
            }
        }
        anyhow::ensure!(
            !searched.is_empty(),
            "--as-searched: the recording holds no detections, so which frames its detector \
             searched is not known (record detections along with frames)"
        );
        Ok(Self {
            searched,
            detections: bus.subscriber(&DETECTIONS, 256)?,
            awaited: None,
            left_out: 0,
        })
    }

    /// Waits for the detection of the frame published last, if any.
    fn wait(&mut self, domain: &str, stop: &AtomicBool) -> anyhow::Result<()> {
        let Some(frame) = self.awaited.take() else {
            return Ok(());
        };
        let deadline = monotonic_nanos().saturating_add(DETECTION_WAIT_NANOS);
        while !stop.load(Ordering::Relaxed) {
            // Only the detection of that very frame: the bus may still hold a live detector's
            // detections of other frames with any sequence number.
            if let Some(detection) = self.detections.wait(DETECTION_POLL)?
                && (detection.frame_sequence, detection.exposure_end_nanos) == frame
            {
                return Ok(());
            }
            anyhow::ensure!(
                monotonic_nanos() < deadline,
                "--as-searched: no detection of frame {} in domain {domain} within {} s \
                 (is a monocatch-detector running there?)",
                frame.0,
                DETECTION_WAIT_NANOS / 1_000_000_000
            );
        }
        Ok(())
    }
}

/// Publishes the records of one service.
enum Sink {
    Frames(FramePublisher),
    Detections(Publisher<Detection>),
    Estimates(Publisher<BallEstimate>),
    Measurements(Publisher<BallMeasurement>),
    Heartbeats(Publisher<Heartbeat>),
    RobotState(Publisher<RobotState>),
    Gripper(Publisher<GripperCommand>),
    Truth(Publisher<CellTruth>),
    CellEvents(Publisher<CellEvent>),
}

fn publish<T: Message>(publisher: &Publisher<T>, record: &RecordRef<'_>) -> anyhow::Result<()> {
    let message: T = decode_message(record.payload)
        .with_context(|| format!("a {} record", record.service.name()))?;
    publisher.publish(&message)?;
    Ok(())
}

impl Sink {
    fn open(bus: &Bus, service: ServiceId, domain: &str) -> anyhow::Result<Self> {
        fn topic<T: Message>(bus: &Bus, topic: &Topic<T>) -> Result<Publisher<T>, BusError> {
            bus.publisher(topic)
        }
        Ok(match service {
            ServiceId::Frames => {
                Sink::Frames(bus.frame_publisher(1 << 16).map_err(|error| match error {
                    BusError::Port {
                        port: "publisher", ..
                    } => anyhow::anyhow!(
                        "another process already publishes {FRAMES_SERVICE} in domain {domain} \
                         (is monocatch-grabber running?): the frame service takes one \
                         publisher, stop it before replaying frames ({error})"
                    ),
                    other => other.into(),
                })?)
            }
            ServiceId::Detections => Sink::Detections(topic(bus, &DETECTIONS)?),
            ServiceId::Estimates => Sink::Estimates(topic(bus, &ESTIMATES)?),
            ServiceId::Measurements => Sink::Measurements(topic(bus, &MEASUREMENTS)?),
            ServiceId::Heartbeats => Sink::Heartbeats(topic(bus, &HEARTBEATS)?),
            ServiceId::RobotState => Sink::RobotState(topic(bus, &ROBOT_STATE)?),
            ServiceId::Gripper => Sink::Gripper(topic(bus, &GRIPPER)?),
            ServiceId::Truth => Sink::Truth(topic(bus, &TRUTH)?),
            ServiceId::CellEvents => Sink::CellEvents(topic(bus, &CELL_EVENTS)?),
        })
    }

    fn publish(&self, record: &RecordRef<'_>) -> anyhow::Result<()> {
        match self {
            Sink::Frames(publisher) => {
                let (header, pixels) = decode_frame(record.payload).context("a frame record")?;
                // The frame goes out as recorded, stamps included: the replay stands in for
                // the grabber that made it.
                publisher.publish(header, |out| out.copy_from_slice(pixels), |_| {})?;
            }
            Sink::Detections(p) => publish(p, record)?,
            Sink::Estimates(p) => publish(p, record)?,
            Sink::Measurements(p) => publish(p, record)?,
            Sink::Heartbeats(p) => publish(p, record)?,
            Sink::RobotState(p) => publish(p, record)?,
            Sink::Gripper(p) => publish(p, record)?,
            Sink::Truth(p) => publish(p, record)?,
            Sink::CellEvents(p) => publish(p, record)?,
        }
        Ok(())
    }
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    anyhow::ensure!(
        args.speed.is_finite() && args.speed > 0.0,
        "--speed must be a positive number, not {}",
        args.speed
    );
    let services = ServiceId::parse_list(&args.services)?;
    if args.as_searched {
        anyhow::ensure!(
            services.contains(&ServiceId::Frames),
            "--as-searched paces frames by their detections: --services must include frames"
        );
        anyhow::ensure!(
            !services.contains(&ServiceId::Detections),
            "--as-searched waits for a detector's detections of the replayed frames: --services \
             must not include detections"
        );
    }
    let recording = Recording::open(&args.path)?;
    for tear in recording.tears() {
        tracing::warn!("{tear}; replaying the records before it");
    }
    let first = match (args.from_s, args.throw) {
        (Some(seconds), _) => {
            anyhow::ensure!(seconds >= 0.0, "--from-s must not be negative");
            let start = recording.start_nanos().unwrap_or(0);
            recording.seek_time(start.saturating_add((seconds * 1e9) as u64))
        }
        (None, Some(throw)) => {
            let throws = recording.throws();
            *throws.get(throw).with_context(|| {
                format!(
                    "--throw {throw}: the recording holds {} throws (numbered from 0)",
                    throws.len()
                )
            })?
        }
        (None, None) => 0,
    };

    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }
    let bus = Bus::open(&args.domain, "replay")?;
    let present: Vec<ServiceId> = services
        .into_iter()
        .filter(|s| recording.index().iter().any(|e| e.service == *s as u16))
        .collect();
    let mut sinks = BTreeMap::new();
    for service in &present {
        sinks.insert(*service as u16, Sink::open(&bus, *service, &args.domain)?);
    }
    let mut as_searched = if args.as_searched {
        Some(AsSearched::new(&bus, &recording)?)
    } else {
        None
    };
    let selected: Vec<usize> = (first..recording.len())
        .filter(|i| sinks.contains_key(&recording.index()[*i].service))
        .collect();
    println!(
        "replaying {} records of {} from {} into domain {}",
        selected.len(),
        present
            .iter()
            .map(|s| s.name())
            .collect::<Vec<_>>()
            .join(","),
        args.path.display(),
        args.domain
    );

    let mut stdin = std::io::stdin().lock();
    let mut published: BTreeMap<&str, u64> = BTreeMap::new();
    let mut corrupted = 0u64;
    let mut max_late_nanos = 0u64;
    let origin_stamp = selected
        .first()
        .map_or(0, |i| recording.index()[*i].stamp_nanos);
    let origin_now = monotonic_nanos();
    for position in selected {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let record = match recording.record(position) {
            Ok(record) => record,
            Err(error) => {
                tracing::warn!("skipped: {error}");
                corrupted += 1;
                continue;
            }
        };
        if args.step {
            println!(
                "record {position}: {} at {:.6} s — Enter publishes it",
                record.service.name(),
                record.stamp_nanos.saturating_sub(origin_stamp) as f64 * 1e-9
            );
            let mut line = String::new();
            if stdin
                .read_line(&mut line)
                .context("reading standard input")?
                == 0
            {
                break;
            }
        } else if !args.as_fast_as_possible {
            // Absolute deadlines from one origin: the replay keeps the recorded timing however
            // long each publish takes, without drift.
            let offset = record.stamp_nanos.saturating_sub(origin_stamp) as f64 / args.speed;
            let deadline = origin_now.saturating_add(offset as u64);
            sleep_until_nanos(deadline);
            max_late_nanos = max_late_nanos.max(monotonic_nanos().saturating_sub(deadline));
        }
        if let Some(pacing) = as_searched.as_mut()
            && record.service == ServiceId::Frames
        {
            let (header, _) = decode_frame(record.payload).context("a frame record")?;
            let frame = (header.sequence, header.exposure_end_nanos);
            if !pacing.searched.contains(&frame) {
                pacing.left_out += 1;
                continue;
            }
            pacing.wait(&args.domain, &stop)?;
            pacing.awaited = Some(frame);
        }
        if let Some(sink) = sinks.get(&(record.service as u16)) {
            sink.publish(&record)?;
            *published.entry(record.service.name()).or_default() += 1;
        }
    }
    if let Some(pacing) = as_searched.as_mut() {
        pacing.wait(&args.domain, &stop)?;
    }
    if !stop.load(Ordering::Relaxed) {
        sleep_until_nanos(
            monotonic_nanos().saturating_add(args.linger_ms.saturating_mul(1_000_000)),
        );
    }
    println!(
        "{}",
        serde_json::json!({
            "published_per_service": published,
            "corrupted_skipped": corrupted,
            "tears": recording.tears().iter().map(|t| t.to_string()).collect::<Vec<_>>(),
            "max_late_nanos": max_late_nanos,
            "frames_left_out_as_unsearched": as_searched.map(|p| p.left_out),
        })
    );
    Ok(())
}
