//! `monocatch-record`: writes any set of bus services to a recording until SIGINT/SIGTERM, then
//! reports what it wrote and the messages it lost (gaps in the publishers' sequence numbers).
//! Its heartbeats, from once it has subscribed, count the records written.

use std::cell::Cell;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use iceoryx2::prelude::{CallbackProgression, WaitSet, ipc};
use iceoryx2::waitset::WaitSetGuard;
use recorder::payload::{frame_header_bytes, message_bytes};
use recorder::{CreateError, ServiceId, Writer, WriterOptions};
use shared_types::bus::{Bus, FrameSubscriber, Message, Subscriber};
use shared_types::clock::monotonic_nanos;
use shared_types::messages::{
    BallEstimate, BallMeasurement, CellEvent, CellTruth, Detection, GripperCommand, Heartbeat,
    RobotState,
};
use shared_types::services::{
    CELL_EVENTS, DEFAULT_DOMAIN, DETECTIONS, ESTIMATES, FRAMES_QOS, GRIPPER, HEARTBEATS,
    MEASUREMENTS, ROBOT_STATE, TRUTH, Topic,
};

/// Records bus services to a recording directory.
#[derive(Debug, Parser)]
#[command(name = "monocatch-record", version)]
struct Args {
    /// Bus domain: processes of one cell share it.
    #[arg(long, env = "MONOCATCH_DOMAIN", default_value = DEFAULT_DOMAIN)]
    domain: String,
    /// The recording's directory (created; refused if it already holds a recording, unless
    /// `--append`).
    #[arg(long)]
    out: PathBuf,
    /// Continue the recording already in `--out`, if there is one, after cutting the torn
    /// record a killed recorder leaves: what a recorder restarted by the supervisor does.
    #[arg(long)]
    append: bool,
    /// Services to record, comma-separated (frames, detections, estimates, measurements,
    /// heartbeats, robot_state, gripper, truth, cell_events), or `all`.
    #[arg(long, default_value = "all")]
    services: String,
    /// Ring mode: keep at most this many MiB, deleting the oldest segments.
    #[arg(long)]
    ring_mb: Option<u64>,
    /// Size of one segment file (MiB); 64 by default, an eighth of the ring in ring mode.
    #[arg(long)]
    segment_mb: Option<u64>,
}

/// How long one wait lasts before the stop flag is checked again and a heartbeat is due.
const WAIT: Duration = Duration::from_millis(50);
/// Time between heartbeats (ns).
const HEARTBEAT_PERIOD_NANOS: u64 = 100_000_000;

/// Messages lost per service, seen as gaps in a sequence number the publisher counts.
#[derive(Debug, Default, Clone, Copy)]
struct Gaps {
    last: Option<u64>,
    lost: u64,
}

impl Gaps {
    fn see(&mut self, sequence: u64) {
        if let Some(last) = self.last
            && sequence > last + 1
        {
            self.lost += sequence - last - 1;
        }
        // A smaller number means the publisher restarted and counts from 0 again.
        self.last = Some(sequence);
    }
}

/// One recorded service: its subscriber and what it has lost.
trait Source: core::fmt::Debug {
    fn service(&self) -> ServiceId;
    fn attach<'w>(
        &'w self,
        waitset: &'w WaitSet<ipc::Service>,
    ) -> anyhow::Result<WaitSetGuard<'w, 'w, ipc::Service>>;
    /// Writes every buffered message; returns how many.
    fn drain(&self, writer: &mut Writer) -> anyhow::Result<u64>;
    fn lost(&self) -> Option<u64>;
}

#[derive(Debug)]
struct TopicSource<T: Message> {
    service: ServiceId,
    subscriber: Subscriber<T>,
    sequence: Option<fn(&T) -> u64>,
    gaps: Cell<Gaps>,
}

impl<T: Message> Source for TopicSource<T> {
    fn service(&self) -> ServiceId {
        self.service
    }

    fn attach<'w>(
        &'w self,
        waitset: &'w WaitSet<ipc::Service>,
    ) -> anyhow::Result<WaitSetGuard<'w, 'w, ipc::Service>> {
        waitset
            .attach_notification(&self.subscriber)
            .map_err(|e| anyhow::anyhow!("cannot wait on {}: {e:?}", self.service.name()))
    }

    fn drain(&self, writer: &mut Writer) -> anyhow::Result<u64> {
        self.subscriber.take_wakeups()?;
        let mut written = 0;
        while let Some(message) = self.subscriber.receive()? {
            let stamp = monotonic_nanos();
            if let Some(sequence) = self.sequence {
                let mut gaps = self.gaps.get();
                gaps.see(sequence(&message));
                self.gaps.set(gaps);
            }
            writer.append(self.service, stamp, &[message_bytes(&message)])?;
            written += 1;
        }
        Ok(written)
    }

    fn lost(&self) -> Option<u64> {
        self.sequence.map(|_| self.gaps.get().lost)
    }
}

#[derive(Debug)]
struct FrameSource {
    subscriber: FrameSubscriber,
    source_start_nanos: Cell<u64>,
    gaps: Cell<Gaps>,
}

impl Source for FrameSource {
    fn service(&self) -> ServiceId {
        ServiceId::Frames
    }

    fn attach<'w>(
        &'w self,
        waitset: &'w WaitSet<ipc::Service>,
    ) -> anyhow::Result<WaitSetGuard<'w, 'w, ipc::Service>> {
        waitset
            .attach_notification(&self.subscriber)
            .map_err(|e| anyhow::anyhow!("cannot wait on frames: {e:?}"))
    }

    fn drain(&self, writer: &mut Writer) -> anyhow::Result<u64> {
        self.subscriber.take_wakeups()?;
        let mut written = 0;
        while let Some(frame) = self.subscriber.receive()? {
            let stamp = monotonic_nanos();
            let header = *frame.user_header();
            let mut gaps = self.gaps.get();
            if header.source_start_nanos != self.source_start_nanos.get() {
                // A restarted grabber counts from 0 again: not a loss.
                self.source_start_nanos.set(header.source_start_nanos);
                gaps.last = None;
            }
            gaps.see(header.sequence);
            self.gaps.set(gaps);
            writer.append(
                ServiceId::Frames,
                stamp,
                &[frame_header_bytes(&header), frame.payload()],
            )?;
            written += 1;
        }
        Ok(written)
    }

    fn lost(&self) -> Option<u64> {
        Some(self.gaps.get().lost)
    }
}

fn topic<T: Message>(
    bus: &Bus,
    service: ServiceId,
    topic: &Topic<T>,
    sequence: Option<fn(&T) -> u64>,
) -> anyhow::Result<Box<dyn Source>> {
    // The deepest buffer the service allows: a recorder must not lose what a stall delays.
    let subscriber = bus.subscriber(topic, topic.qos.subscriber_max_buffer)?;
    Ok(Box::new(TopicSource {
        service,
        subscriber,
        sequence,
        gaps: Cell::default(),
    }))
}

fn source(bus: &Bus, service: ServiceId) -> anyhow::Result<Box<dyn Source>> {
    // Sequences are checked only where the publisher counts its own messages.
    match service {
        ServiceId::Frames => Ok(Box::new(FrameSource {
            subscriber: bus.frame_subscriber(FRAMES_QOS.subscriber_max_buffer)?,
            source_start_nanos: Cell::new(0),
            gaps: Cell::default(),
        })),
        ServiceId::Detections => topic::<Detection>(bus, service, &DETECTIONS, None),
        ServiceId::Estimates => {
            topic::<BallEstimate>(bus, service, &ESTIMATES, Some(|e| e.sequence))
        }
        ServiceId::Measurements => topic::<BallMeasurement>(bus, service, &MEASUREMENTS, None),
        ServiceId::Heartbeats => topic::<Heartbeat>(bus, service, &HEARTBEATS, None),
        ServiceId::RobotState => topic::<RobotState>(bus, service, &ROBOT_STATE, Some(|s| s.cycle)),
        ServiceId::Gripper => topic::<GripperCommand>(bus, service, &GRIPPER, None),
        ServiceId::Truth => topic::<CellTruth>(bus, service, &TRUTH, Some(|t| t.step)),
        ServiceId::CellEvents => topic::<CellEvent>(bus, service, &CELL_EVENTS, None),
    }
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let services = ServiceId::parse_list(&args.services)?;
    anyhow::ensure!(!services.is_empty(), "--services names no service");
    let segment_mb = args
        .segment_mb
        .unwrap_or_else(|| args.ring_mb.map_or(64, |ring| ring / 8))
        .max(1);
    let options = WriterOptions {
        segment_bytes: segment_mb << 20,
        ring_bytes: args.ring_mb.map(|mb| mb << 20),
    };
    let mut writer = if args.append {
        let (writer, tears) = Writer::resume(&args.out, options)?;
        for tear in &tears {
            tracing::warn!("continuing {}: {tear}", args.out.display());
        }
        writer
    } else {
        Writer::create(&args.out, options).map_err(|error| match error {
            CreateError::Exists(_) => {
                anyhow::anyhow!("{error}; --append continues it, another --out starts a new one")
            }
            error => error.into(),
        })?
    };

    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }
    let bus = Bus::open(&args.domain, "recorder")?;
    let sources = services
        .iter()
        .map(|service| source(&bus, *service))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let heartbeats = bus.publisher(&HEARTBEATS)?;
    let mut heartbeat = Heartbeat::named("recorder", std::process::id());
    let mut next_heartbeat_nanos = 0;
    let waitset = bus.waitset()?;
    let mut records: BTreeMap<&'static str, u64> = BTreeMap::new();
    {
        let _guards = sources
            .iter()
            .map(|source| source.attach(&waitset))
            .collect::<anyhow::Result<Vec<_>>>()?;
        // Tells a script or test that messages published from now on are recorded.
        println!(
            "recording {} of domain {} to {}",
            args.services,
            args.domain,
            args.out.display()
        );
        while !stop.load(Ordering::Relaxed) {
            match waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, WAIT)
            {
                Ok(_) => {}
                Err(_) if stop.load(Ordering::Relaxed) => break,
                Err(error) => anyhow::bail!("waiting for messages failed: {error:?}"),
            }
            // Every subscriber is drained after any wake-up: cheap, and nothing waits for a
            // second wake-up.
            drain_all(&sources, &mut writer, &mut records)?;
            let now_nanos = monotonic_nanos();
            if now_nanos >= next_heartbeat_nanos {
                heartbeat.stamp_nanos = now_nanos;
                heartbeat.published = records.values().sum();
                heartbeats.publish(&heartbeat)?;
                heartbeat.sequence += 1;
                next_heartbeat_nanos = now_nanos + HEARTBEAT_PERIOD_NANOS;
            }
        }
    }
    // What arrived between the last wake-up and the signal.
    drain_all(&sources, &mut writer, &mut records)?;
    let summary = writer.finish()?;
    let lost: BTreeMap<&str, u64> = sources
        .iter()
        .filter_map(|s| s.lost().map(|lost| (s.service().name(), lost)))
        .collect();
    for (service, lost) in &lost {
        if *lost > 0 {
            tracing::warn!(service, lost, "messages lost before they were recorded");
        }
    }
    println!(
        "{}",
        serde_json::json!({
            "records": summary.records,
            "payload_bytes": summary.payload_bytes,
            "dropped_segments": summary.dropped_segments,
            "records_per_service": records,
            "lost_per_service": lost,
        })
    );
    Ok(())
}

fn drain_all(
    sources: &[Box<dyn Source>],
    writer: &mut Writer,
    records: &mut BTreeMap<&'static str, u64>,
) -> anyhow::Result<()> {
    for source in sources {
        let written = source.drain(writer)?;
        *records.entry(source.service().name()).or_default() += written;
    }
    Ok(())
}
