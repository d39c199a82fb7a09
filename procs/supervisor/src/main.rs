//! `monocatch-supervisor LAUNCH_FILE`: runs the processes of a launch file until SIGINT/SIGTERM
//! or a `stop` on its control socket (then stops them in order), or until all have ended for
//! good.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use shared_types::clock::monotonic_nanos;
use shared_types::services::DEFAULT_DOMAIN;
use supervisor::control::default_socket_path;
use supervisor::launch::Launch;
use supervisor::run::Runtime;

/// How often exits are reaped, heartbeats and requests read, and deadlines checked: fine enough
/// for restart delays of a fraction of a second and heartbeats every 0.1 s, coarse enough to cost
/// nothing.
const TICK: Duration = Duration::from_millis(20);

/// Starts, watches, restarts and stops the processes of a monocatch cell.
#[derive(Debug, Parser)]
#[command(name = "monocatch-supervisor", version)]
struct Args {
    /// Launch file (TOML) naming the processes; relative binaries are looked up next to this
    /// executable.
    launch_file: PathBuf,
    /// Bus domain, passed to every process as MONOCATCH_DOMAIN.
    #[arg(long, env = "MONOCATCH_DOMAIN", default_value = DEFAULT_DOMAIN)]
    domain: String,
    /// Control socket for `monocatch ctl` (default: monocatch-DOMAIN.sock in $XDG_RUNTIME_DIR,
    /// or in the temporary directory).
    #[arg(long, env = "MONOCATCH_CTL_SOCKET")]
    socket: Option<PathBuf>,
}

fn main() -> anyhow::Result<ExitCode> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    let args = Args::parse();
    let exe = std::env::current_exe().context("finding the supervisor's own executable")?;
    let binary_dir = exe
        .parent()
        .context("the supervisor's executable has no directory")?;
    let launch = Launch::load(&args.launch_file, binary_dir)?;

    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }

    let socket = args
        .socket
        .unwrap_or_else(|| default_socket_path(&args.domain));
    let processes = launch.processes.len();
    let mut runtime = Runtime::open(launch, &args.domain, &socket)?;
    tracing::info!(
        launch_file = %args.launch_file.display(), domain = %args.domain,
        socket = %socket.display(), processes, "supervising"
    );
    loop {
        let now_nanos = monotonic_nanos();
        if stop.load(Ordering::Relaxed) {
            runtime.request_stop(now_nanos);
        }
        runtime.tick(now_nanos);
        if runtime.is_finished() {
            break;
        }
        std::thread::sleep(TICK);
    }
    tracing::info!("every process has ended");
    Ok(if runtime.succeeded() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
