//! `monocatch-detector`: finds the ball in every camera frame on the bus and publishes one
//! detection per frame (section IV of the paper).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use detector::DetectorConfig;
use detector::frames::FrameDetector;
use iceoryx2::prelude::CallbackProgression;
use shared_types::bus::Bus;
use shared_types::clock::monotonic_nanos;
use shared_types::messages::{Detection, Stage};
use shared_types::realtime::{RealtimeSettings, enter_realtime};
use shared_types::services::{DEFAULT_DOMAIN, DETECTIONS};

/// Finds the ball in the camera frames and publishes a detection per frame.
#[derive(Debug, Parser)]
#[command(name = "monocatch-detector", version)]
struct Args {
    /// Bus domain: processes of one cell share it.
    #[arg(long, env = "MONOCATCH_DOMAIN", default_value = DEFAULT_DOMAIN)]
    domain: String,
    /// Detector configuration (TOML); missing keys take the paper's values, and `[camera]`
    /// the cell's camera (the frames must be that camera's size).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Pin the detection thread to this core.
    #[arg(long)]
    cpu: Option<usize>,
    /// Run the detection thread under SCHED_FIFO at this priority (1–99).
    #[arg(long)]
    fifo_priority: Option<u8>,
}

/// Frames the subscriber buffers: one being searched, one waiting; older ones are stale.
const FRAME_BUFFER: usize = 2;

/// How long one wait for a frame lasts before the stop flag is checked again (the wait ends
/// at once when a frame arrives).
const WAIT: Duration = Duration::from_millis(100);

fn load_config(path: &Path) -> anyhow::Result<DetectorConfig> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    // toml's message names the key and shows the line.
    let config: DetectorConfig =
        toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    config
        .validate()
        .with_context(|| format!("{}: invalid detector configuration", path.display()))?;
    Ok(config)
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let config = match &args.config {
        Some(path) => load_config(path)?,
        None => DetectorConfig::default(),
    };

    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }

    let mut pipeline = FrameDetector::new(config).context("building the detector")?;
    let (w, h) = pipeline.max_size_px();
    tracing::info!(evaluation = ?pipeline.detector().evaluation(), "detector built for {w}×{h}");
    let bus = Bus::open(&args.domain, "detector")?;
    if bus.removed_dead_nodes() > 0 {
        tracing::info!(
            nodes = bus.removed_dead_nodes(),
            "removed the resources of dead nodes"
        );
    }
    let frames = bus.frame_subscriber(FRAME_BUFFER)?;
    let publisher = bus.publisher(&DETECTIONS)?;
    // Warnings are logged by enter_realtime; the detector runs without what was refused.
    enter_realtime(&RealtimeSettings {
        cpu: args.cpu,
        fifo_priority: args.fifo_priority,
        lock_memory: true,
    });
    // Tells a script or test that frames published from now on will be searched.
    println!("subscribed to the frames of domain {}", args.domain);

    let waitset = bus.waitset()?;
    let guard = waitset
        .attach_notification(&frames)
        .map_err(|e| anyhow::anyhow!("cannot attach the frame subscriber to a WaitSet: {e:?}"))?;
    let (mut searched, mut skipped) = (0u64, 0u64);
    while !stop.load(Ordering::Relaxed) {
        let mut woke = false;
        let waited = waitset.wait_and_process_once_with_timeout(
            |id| {
                woke |= id.has_event_from(&guard);
                CallbackProgression::Continue
            },
            WAIT,
        );
        match waited {
            Ok(_) => {}
            // A signal may interrupt the wait.
            Err(_) if stop.load(Ordering::Relaxed) => break,
            Err(error) => anyhow::bail!("waiting for frames failed: {error:?}"),
        }
        if !woke {
            continue;
        }
        let received_nanos = monotonic_nanos();
        // Wake-ups first: a frame sent after this point wakes the next wait.
        frames.take_wakeups()?;
        let Some((frame, older)) = frames.latest()? else {
            continue;
        };
        skipped += older as u64;
        let header = *frame.user_header();
        let mut trace = header.trace;
        trace.mark_received(Stage::Detector, received_nanos);
        let mut detection = Detection {
            frame_sequence: header.sequence,
            exposure_start_nanos: header.exposure_start_nanos,
            exposure_end_nanos: header.exposure_end_nanos,
            trace,
            ..Detection::default()
        };
        if let Err(error) = pipeline.detect(&header, frame.payload(), &mut detection) {
            tracing::warn!(sequence = header.sequence, "frame not searched: {error}");
        }
        drop(frame);
        let emitted_nanos = monotonic_nanos();
        detection.processing_nanos = emitted_nanos.saturating_sub(received_nanos);
        detection.trace.mark_emitted(Stage::Detector, emitted_nanos);
        publisher.publish(&detection)?;
        searched += 1;
    }
    tracing::info!(searched, skipped, "stopped");
    Ok(())
}
