//! `monocatch-grabber`: publishes camera frames on the bus at the camera's rate.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use clap::{Parser, ValueEnum};
use grabber::{FrameClock, TestPattern};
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
    /// Stop after this many frames (0: run until SIGINT/SIGTERM).
    #[arg(long, default_value_t = 0)]
    frames: u64,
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
    let publisher = bus.frame_publisher(camera.frame_bytes())?;
    let Source::Pattern = args.source;
    let pattern = TestPattern {
        width: camera.width_px,
        height: camera.height_px,
    };
    let clock = FrameClock::new(camera, monotonic_nanos());
    tracing::info!(
        width = camera.width_px,
        height = camera.height_px,
        fps = camera.frame_rate_hz,
        "publishing frames"
    );

    let mut sequence = 0;
    while !stop.load(Ordering::Relaxed) && (args.frames == 0 || sequence < args.frames) {
        sleep_until_nanos(clock.ready_at_nanos(sequence));
        let header = clock.header(sequence);
        let stride = header.stride_bytes as usize;
        publisher.publish(
            header,
            |pixels| pattern.render(sequence, stride, pixels),
            |header| header.trace.mark_emitted(Stage::Grabber, monotonic_nanos()),
        )?;
        sequence += 1;
    }
    tracing::info!(frames = sequence, "stopped");
    Ok(())
}
