//! `monocatch`: the user-facing command. Each subcommand is a tool on the running pipeline or
//! on its data; the pipeline's processes are the `monocatch-<process>` binaries.

mod calibrate;
mod ctl;
mod dataset;
mod detect;
mod estimate;
mod eval;
mod frames;
mod profile;
mod render;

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
    /// Talk to the running supervisor: status, restart, swap, record, replay, stop.
    Ctl(ctl::CtlArgs),
    /// Render frames of the simulated cell with known ball truth (PNG files and truth.jsonl).
    Dataset(dataset::DatasetArgs),
    /// Find circles in image files, as the detector does on camera frames.
    Detect(detect::DetectArgs),
    /// Estimate a throw offline from a measurement file (JSON lines), printed as JSON.
    ///
    /// Each line: {"time_s", "centre_x_px", "centre_y_px", "radius_px" (optional),
    /// "camera_position_m": [x, y, z], "camera_rotation_xyzw": [x, y, z, w]}: the time since
    /// the throw's origin t0, the detected ball in pixels, and the camera pose world_from_camera
    /// (world z up; camera x right, y down, z forward).
    Estimate(estimate::EstimateArgs),
    /// Run a catch campaign in the simulated cell and print the catch table by class.
    Eval(eval::EvalArgs),
    /// Fit the bounce model (eq. 13: K_b diagonal, b_b) to ground-truth logs of bouncing throws.
    CalibrateBounce(calibrate::CalibrateArgs),
    /// Camera frames on the bus.
    #[command(subcommand)]
    Frames(frames::FramesCommand),
    /// The pipeline's latency per stage, end to end and its losses, from the stamps its
    /// messages carry: of the running cell, or of a recording.
    Profile(profile::ProfileArgs),
    /// Render frames of a scenario's throw with the simulated camera to PNG files.
    Render(render::RenderArgs),
}

fn main() -> anyhow::Result<()> {
    let result = match Cli::parse().command {
        Command::Ctl(args) => ctl::run(&args),
        Command::Dataset(args) => dataset::run(&args),
        Command::Detect(args) => detect::run(&args),
        Command::Estimate(args) => estimate::run(&args),
        Command::CalibrateBounce(args) => calibrate::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Frames(command) => frames::run(command),
        Command::Profile(args) => profile::run(&args),
        Command::Render(args) => render::run(&args),
    };
    // A reader that stops early (`monocatch detect ... | head`) has what it asked for: no error.
    match result {
        Err(e) if is_broken_pipe(&e) => Ok(()),
        other => other,
    }
}

fn is_broken_pipe(error: &anyhow::Error) -> bool {
    error.chain().any(|cause| {
        cause
            .downcast_ref::<std::io::Error>()
            .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
