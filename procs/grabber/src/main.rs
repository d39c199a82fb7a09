//! `monocatch-grabber`: publishes camera frames on the bus at the camera's rate.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use clap::{Parser, ValueEnum};
use grabber::{FrameClock, ImageSequence, TestPattern};
use shared_types::bus::Bus;
use shared_types::clock::{monotonic_nanos, sleep_until_nanos};
use shared_types::config::CellConfig;
use shared_types::messages::Stage;
use shared_types::services::DEFAULT_DOMAIN;

/// Where the frames come from.
#[derive(Debug, Clone, Copy, ValueEnum)]
enum Source {
    /// A moving test pattern that subscribers can verify byte for byte.
    Pattern,
    /// The PNG/PGM images of the directory given by --images, in name order.
    Files,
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
