//! `monocatch`: the user-facing command. Each subcommand is a tool on the running pipeline or
//! on its data; the pipeline's processes are the `monocatch-<process>` binaries.

mod detect;
mod frames;

use clap::{Parser, Subcommand};

/// monocatch: catch a thrown ball with an eye-in-hand camera.
#[derive(Debug, Parser)]
#[command(name = "monocatch", version, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Find circles in image files, as the detector does on camera frames.
    Detect(detect::DetectArgs),
    /// Camera frames on the bus.
    #[command(subcommand)]
    Frames(frames::FramesCommand),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Detect(args) => detect::run(&args),
        Command::Frames(command) => frames::run(command),
    }
}
