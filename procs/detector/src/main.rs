//! `monocatch-detector`: finds the ball in every camera frame on the bus and publishes one
//! detection per frame (section IV of the paper).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use detector::{Detector, DetectorConfig, GreyImage, SearchKind};
use iceoryx2::prelude::CallbackProgression;
use shared_types::bus::Bus;
use shared_types::clock::monotonic_nanos;
use shared_types::messages::{self, Detection, FrameHeader, MAX_CIRCLES, PixelRect, Stage};
use shared_types::realtime::{RealtimeSettings, enter_realtime};
use shared_types::services::{DEFAULT_DOMAIN, DETECTIONS};

/// Finds the ball in the camera frames and publishes a detection per frame.
#[derive(Debug, Parser)]
#[command(name = "monocatch-detector", version)]
struct Args {
    /// Bus domain: processes of one cell share it.
    #[arg(long, env = "MONOCATCH_DOMAIN", default_value = DEFAULT_DOMAIN)]
    domain: String,
    /// Detector configuration (TOML); missing keys take the paper's values.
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

/// Frame size the detector is first built for, so its buffers exist (and are locked) before
/// the first frame; a larger frame rebuilds it.
const INITIAL_SIZE_PX: (usize, usize) = (512, 368);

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

/// The detector sized for the largest frame seen.
struct Pipeline {
    config: DetectorConfig,
    detector: Detector,
    max_size_px: (usize, usize),
    /// Exposure end of the last frame searched, to notice a clock that went backwards.
    last_stamp_nanos: Option<u64>,
    source_start_nanos: Option<u64>,
}

impl Pipeline {
    fn new(config: DetectorConfig) -> anyhow::Result<Self> {
        let (w, h) = INITIAL_SIZE_PX;
        let detector = Detector::new(config.clone(), w, h).context("building the detector")?;
        tracing::info!(evaluation = ?detector.evaluation(), "detector built for {w}×{h}");
        Ok(Self {
            config,
            detector,
            max_size_px: (w, h),
            last_stamp_nanos: None,
            source_start_nanos: None,
        })
    }

    /// Searches one frame and fills `out` (already holding the frame's stamps and trace);
    /// a frame that cannot be searched is logged and answered with no circle.
    fn detect(&mut self, header: &FrameHeader, pixels: &[u8], out: &mut Detection) {
        out.search_kind = messages::SearchKind::FullFrame as u32;
        if let Err(error) = self.search(header, pixels, out) {
            tracing::warn!(sequence = header.sequence, "frame not searched: {error:#}");
            out.circle_count = 0;
            out.search_region = PixelRect::default();
        }
    }

    fn search(
        &mut self,
        header: &FrameHeader,
        pixels: &[u8],
        out: &mut Detection,
    ) -> anyhow::Result<()> {
        header.validate(pixels.len())?;
        let (width, height) = (header.width as usize, header.height as usize);
        let image = GreyImage::new(pixels, width, height, header.stride_bytes as usize)?;
        if width > self.max_size_px.0 || height > self.max_size_px.1 {
            let size = (
                width.max(self.max_size_px.0),
                height.max(self.max_size_px.1),
            );
            tracing::info!(
                "{width}×{height} frame is larger than the detector's {}×{}: rebuilding it for {}×{}",
                self.max_size_px.0,
                self.max_size_px.1,
                size.0,
                size.1
            );
            self.detector = Detector::new(self.config.clone(), size.0, size.1)
                .context("rebuilding the detector")?;
            self.max_size_px = size;
        }
        // A restarted source starts a new time line: the old track says nothing about it.
        if self.source_start_nanos != Some(header.source_start_nanos) {
            self.source_start_nanos = Some(header.source_start_nanos);
            self.detector.reset_track();
        }
        let stamp_nanos = header.exposure_end_nanos;
        if self.last_stamp_nanos.is_some_and(|last| stamp_nanos < last) {
            tracing::warn!(
                sequence = header.sequence,
                "frame stamp went backwards: tracking anew"
            );
            self.detector.reset_track();
        }
        self.last_stamp_nanos = Some(stamp_nanos);
        let found = self.detector.detect(&image, stamp_nanos)?;
        let kind = match found.search {
            SearchKind::Window => messages::SearchKind::TrackingWindow,
            SearchKind::FullFrame | SearchKind::WindowThenFullFrame => {
                messages::SearchKind::FullFrame
            }
        };
        out.search_kind = kind as u32;
        // Image sizes come from a u32 header, so the region's bounds fit a u32.
        out.search_region = PixelRect {
            x: found.region.x0 as u32,
            y: found.region.y0 as u32,
            width: found.region.width as u32,
            height: found.region.height as u32,
        };
        let count = found.circles.len().min(MAX_CIRCLES);
        for (slot, circle) in out.circles.iter_mut().zip(&found.circles[..count]) {
            *slot = messages::Circle {
                centre_x_px: circle.x_px,
                centre_y_px: circle.y_px,
                radius_px: circle.radius_px,
                affinity: f64::from(circle.score),
            };
        }
        out.circle_count = count as u32;
        Ok(())
    }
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

    let mut pipeline = Pipeline::new(config)?;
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
        pipeline.detect(&header, frame.payload(), &mut detection);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A `width`×`height` frame of a disc of radius 12 centred at (cx, cy), drawn with a
    /// hard edge (a pixel is inside when its centre is), rows `stride` bytes apart.
    fn disc_frame(
        width: u32,
        height: u32,
        stride: u32,
        cx: f64,
        cy: f64,
    ) -> (FrameHeader, Vec<u8>) {
        let header = FrameHeader {
            sequence: 3,
            exposure_end_nanos: 1_000,
            width,
            height,
            stride_bytes: stride,
            pixel_format: messages::PixelFormat::Mono8 as u32,
            ..FrameHeader::default()
        };
        let mut pixels = vec![40u8; header.pixel_bytes()];
        for y in 0..height as usize {
            for x in 0..width as usize {
                if (x as f64 - cx).hypot(y as f64 - cy) <= 12.0 {
                    pixels[y * stride as usize + x] = 210;
                }
            }
        }
        (header, pixels)
    }

    #[test]
    fn a_frame_larger_than_the_detector_rebuilds_it_and_is_searched() {
        let mut sut = Pipeline::new(DetectorConfig::default()).expect("a detector");
        let (w, h) = (INITIAL_SIZE_PX.0 as u32 + 88, 100);
        let (header, pixels) = disc_frame(w, h, w + 8, 580.0, 50.0);
        let mut out = Detection::default();
        sut.detect(&header, &pixels, &mut out);
        assert_eq!(sut.max_size_px, (w as usize, INITIAL_SIZE_PX.1));
        let best = out.best().expect("the disc");
        assert!((best.centre_x_px - 580.0).abs() < 0.5 && (best.centre_y_px - 50.0).abs() < 0.5);
        assert!((best.radius_px - 12.0).abs() < 0.5);
        assert_eq!(out.search_region.width, w);
    }

    #[test]
    fn a_malformed_frame_is_answered_with_no_ball() {
        let mut sut = Pipeline::new(DetectorConfig::default()).expect("a detector");
        let (header, pixels) = disc_frame(100, 80, 100, 50.0, 40.0);
        for bad in [
            FrameHeader {
                stride_bytes: 90,
                ..header
            },
            FrameHeader {
                pixel_format: 77,
                ..header
            },
            FrameHeader {
                height: 81,
                ..header
            },
            FrameHeader {
                width: 0,
                height: 0,
                stride_bytes: 0,
                ..header
            },
        ] {
            let mut out = Detection::default();
            sut.detect(
                &bad,
                &pixels[..bad.pixel_bytes().min(pixels.len())],
                &mut out,
            );
            assert_eq!(out.circle_count, 0, "{bad:?}");
        }
        // The pipeline carries on with good frames.
        let mut out = Detection::default();
        sut.detect(&header, &pixels, &mut out);
        assert!(out.best().is_some(), "the disc is found");
    }
}
