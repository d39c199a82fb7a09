//! `monocatch-grabber`: publishes camera frames on the bus at the camera's rate.
//!
//! With `--source sim` it is the simulated camera: it subscribes to the cell's ground truth,
//! free-runs at the camera's frame rate on absolute deadlines, renders each frame from the truth
//! spanning its exposure straight into the loaned shared memory, and publishes it a read-out
//! latency after the exposure ends.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use clap::{Parser, ValueEnum};
use grabber::render::{FrameRequest, Renderer, Scene, SceneSample};
use grabber::sim::{TruthRing, WindowError};
use grabber::{FrameClock, ImageSequence, TestPattern};
use shared_types::bus::{Bus, FramePublisher};
use shared_types::camera::CameraIntrinsics;
use shared_types::clock::{monotonic_nanos, sleep_until_nanos};
use shared_types::config::CellConfig;
use shared_types::messages::{FrameHeader, Stage};
use shared_types::services::{DEFAULT_DOMAIN, TRUTH};

/// Where the frames come from.
#[derive(Debug, Clone, Copy, ValueEnum)]
enum Source {
    /// A moving test pattern that subscribers can verify byte for byte.
    Pattern,
    /// The PNG/PGM images of the directory given by --images, in name order.
    Files,
    /// The simulated camera: frames rendered from the cell's ground truth.
    Sim,
}

/// Publishes camera frames on the monocatch bus.
#[derive(Debug, Parser)]
#[command(name = "monocatch-grabber", version)]
struct Args {
    /// Bus domain: processes of one cell share it.
    #[arg(long, env = "MONOCATCH_DOMAIN", default_value = DEFAULT_DOMAIN)]
    domain: String,
    /// Cell configuration (TOML); the camera's size and rate come from it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Frame source.
    #[arg(long, value_enum, default_value = "pattern")]
    source: Source,
    /// Directory of images for `--source files`.
    #[arg(long, required_if_eq("source", "files"))]
    images: Option<PathBuf>,
    /// With `--source files`, start again from the first image after the last.
    #[arg(long)]
    repeat: bool,
    /// Stop after this many frames (0: run until SIGINT/SIGTERM, or after the last image of a
    /// `files` source that does not repeat).
    #[arg(long, default_value_t = 0)]
    frames: u64,
    /// With `--source sim`: delay from the end of an exposure to the frame's publication (ms);
    /// the scenario's `camera.readout_latency_s`.
    #[arg(long, default_value_t = 4.0)]
    readout_latency_ms: f64,
    /// With `--source sim`: seed of the rendered room's textures and of the sensor noise.
    #[arg(long, default_value_t = 1)]
    scene_seed: u64,
    /// With `--source sim`: how long a frame waits for ground truth past its exposure (ms)
    /// before it is given up as lost.
    #[arg(long, default_value_t = 50.0)]
    truth_timeout_ms: f64,
}

/// The frames a source produces.
enum Frames {
    Pattern(TestPattern),
    Files(ImageSequence),
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let config = match &args.config {
        Some(path) => CellConfig::load(path)?,
        None => CellConfig::default(),
    };
    let camera = config.camera;

    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }

    let bus = Bus::open(&args.domain, "grabber")?;
    if bus.removed_dead_nodes() > 0 {
        tracing::info!(
            nodes = bus.removed_dead_nodes(),
            "removed the resources of dead nodes"
        );
    }
    let (frames, frame_bytes) = match args.source {
        Source::Pattern => (
            Frames::Pattern(TestPattern {
                width: camera.width_px,
                height: camera.height_px,
            }),
            camera.frame_bytes(),
        ),
        Source::Sim => return run_sim(&args, &bus, camera, &stop),
        Source::Files => {
            let dir = args
                .images
                .as_deref()
                .context("--source files needs --images DIR")?;
            let images = ImageSequence::load(dir)?;
            tracing::info!(images = images.len(), dir = %dir.display(), "loaded");
            let bytes = images.max_image_bytes();
            (Frames::Files(images), bytes)
        }
    };
    let limit = match &frames {
        Frames::Files(images) if !args.repeat && args.frames == 0 => images.len() as u64,
        _ => args.frames,
    };
    let publisher = bus.frame_publisher(frame_bytes)?;
    let clock = FrameClock::new(camera, monotonic_nanos());
    tracing::info!(fps = camera.frame_rate_hz, "publishing frames");

    let mut sequence = 0;
    while !stop.load(Ordering::Relaxed) && (limit == 0 || sequence < limit) {
        sleep_until_nanos(clock.ready_at_nanos(sequence));
        let stamp = |header: &mut shared_types::messages::FrameHeader| {
            header.trace.mark_emitted(Stage::Grabber, monotonic_nanos())
        };
        match &frames {
            Frames::Pattern(pattern) => publisher.publish(
                clock.header(sequence, pattern.width, pattern.height),
                |pixels| pattern.render(sequence, pattern.width as usize, pixels),
                stamp,
            )?,
            Frames::Files(images) => {
                let image = images.image(sequence);
                publisher.publish(
                    clock.header(sequence, image.width, image.height),
                    |pixels| pixels.copy_from_slice(&image.pixels),
                    stamp,
                )?
            }
        }
        sequence += 1;
    }
    tracing::info!(frames = sequence, "stopped");
    Ok(())
}

/// Truth samples the sim source keeps: 256 ms at the world's 0.25 ms step.
const TRUTH_RING: usize = 1024;

/// The simulated camera's loop: one frame per period, rendered from ground truth.
fn run_sim(
    args: &Args,
    bus: &Bus,
    camera: CameraIntrinsics,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let truth = bus.subscriber(&TRUTH, TRUTH.qos.subscriber_max_buffer)?;
    let publisher = bus.frame_publisher(camera.frame_bytes())?;
    let scene = Scene {
        seed: args.scene_seed,
        ..Scene::default()
    };
    let mut renderer = Renderer::new(camera, scene).context("setting up the renderer")?;
    let mut ring = TruthRing::with_capacity(TRUTH_RING);
    let mut window: Vec<SceneSample> = Vec::with_capacity(TRUTH_RING);
    let readout_nanos = (args.readout_latency_ms.max(0.0) * 1e6).round() as u64;
    let timeout_nanos = (args.truth_timeout_ms.max(0.0) * 1e6).round() as u64;
    let clock = FrameClock::new(camera, monotonic_nanos());
    let period_nanos = camera.frame_period_nanos();
    tracing::info!(
        fps = camera.frame_rate_hz,
        readout_ms = args.readout_latency_ms,
        "simulated camera waiting for ground truth"
    );

    let mut world_absent_logged = false;
    let (mut slot, mut published, mut lost) = (0u64, 0u64, 0u64);
    while !stop.load(Ordering::Relaxed) && (args.frames == 0 || published < args.frames) {
        let header = clock.header(slot, camera.width_px, camera.height_px);
        let request = FrameRequest {
            sequence: slot,
            exposure_start_nanos: header.exposure_start_nanos,
            exposure_end_nanos: header.exposure_end_nanos,
        };
        sleep_until_nanos(header.exposure_end_nanos);
        // Bounded wait for truth beyond the exposure's end.
        let give_up_nanos = header.exposure_end_nanos + timeout_nanos;
        let outcome = loop {
            while let Some(sample) = truth.receive()? {
                match SceneSample::from_truth(&sample) {
                    Ok(sample) => ring.push(sample),
                    Err(error) => tracing::warn!(%error, "ignoring a truth sample"),
                }
            }
            match ring.window(
                request.exposure_start_nanos,
                request.exposure_end_nanos,
                &mut window,
            ) {
                Err(WindowError::NotYet { .. } | WindowError::Empty)
                    if monotonic_nanos() < give_up_nanos && !stop.load(Ordering::Relaxed) =>
                {
                    if let Some(sample) = truth.wait(std::time::Duration::from_millis(1))? {
                        match SceneSample::from_truth(&sample) {
                            Ok(sample) => ring.push(sample),
                            Err(error) => tracing::warn!(%error, "ignoring a truth sample"),
                        }
                    }
                }
                other => break other,
            }
        };
        let outcome = outcome.map_err(|e| e.to_string()).and_then(|()| {
            renderer
                .validate(
                    &request,
                    &window,
                    header.stride_bytes as usize,
                    header.pixel_bytes(),
                )
                .map_err(|e| e.to_string())
        });
        match outcome {
            Ok(()) => {
                if world_absent_logged {
                    tracing::info!(frame = slot, "ground truth is back: publishing frames");
                    world_absent_logged = false;
                }
                publish_sim_frame(
                    &publisher,
                    &mut renderer,
                    header,
                    &request,
                    &window,
                    header.exposure_end_nanos + readout_nanos,
                )?;
                published += 1;
            }
            Err(error) => {
                lost += 1;
                if !world_absent_logged {
                    tracing::warn!(
                        %error,
                        frame = slot,
                        "no usable ground truth for the exposure: not publishing until it comes"
                    );
                    world_absent_logged = true;
                }
            }
        }
        // Free-running: the next exposure is the next slot that has not ended yet, so a late
        // frame costs the frames exposed meanwhile (a gap in the sequence), never the rate.
        slot += 1;
        let now = monotonic_nanos();
        let ended = clock.ready_at_nanos(slot);
        if now > ended + period_nanos {
            let behind = (now - ended) / period_nanos;
            slot += behind;
            lost += behind;
        }
    }
    tracing::info!(frames = published, lost, "stopped");
    Ok(())
}

/// Renders one frame into the loaned sample and sends it at `publish_at_nanos`.
fn publish_sim_frame(
    publisher: &FramePublisher,
    renderer: &mut Renderer,
    header: FrameHeader,
    request: &FrameRequest,
    window: &[SceneSample],
    publish_at_nanos: u64,
) -> anyhow::Result<()> {
    let stride = header.stride_bytes as usize;
    let mut rendered = Ok(());
    publisher.publish(
        header,
        |pixels| {
            rendered = renderer.render(request, window, stride, pixels);
            // The camera delivers a frame once it has been read out.
            sleep_until_nanos(publish_at_nanos);
        },
        |header| header.trace.mark_emitted(Stage::Grabber, monotonic_nanos()),
    )?;
    // Validated before the loan, so this cannot fail; if it did the frame would be garbage.
    rendered.context("rendering a simulated frame")?;
    Ok(())
}
