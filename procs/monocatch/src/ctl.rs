//! `monocatch ctl …`: talk to the running supervisor of a cell through its control socket; a
//! recording is checked here before its replay is asked for, as the supervisor reads none.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use recorder::{Recording, ServiceId};
use shared_types::services::DEFAULT_DOMAIN;
use supervisor::control::{Pace, ProcessStatus, Request, Response, default_socket_path, request};

/// Options of `monocatch ctl`.
#[derive(Debug, Args)]
pub struct CtlArgs {
    /// Bus domain of the cell; picks the supervisor's default socket.
    #[arg(long, env = "MONOCATCH_DOMAIN", default_value = DEFAULT_DOMAIN, global = true)]
    domain: String,
    /// The supervisor's control socket (default: monocatch-DOMAIN.sock in $XDG_RUNTIME_DIR, or
    /// in the temporary directory).
    #[arg(long, env = "MONOCATCH_CTL_SOCKET", global = true)]
    socket: Option<PathBuf>,
    /// How long to wait for the answer (s): a restart or a swap is answered once the new
    /// instance is up, a stop once every process has stopped.
    #[arg(long, default_value_t = 120.0, global = true)]
    timeout_secs: f64,
    #[command(subcommand)]
    command: CtlCommand,
}

/// What to ask the supervisor.
#[derive(Debug, Subcommand)]
enum CtlCommand {
    /// Each process: pid, state, restarts, heartbeat and message rates, CPU, last latency.
    Status {
        /// Print the processes as one JSON array.
        #[arg(long)]
        json: bool,
    },
    /// Stop a process (SIGTERM, then SIGKILL after its grace period) and start it again.
    Restart {
        /// The process, as named in the launch file.
        name: String,
    },
    /// Stop every process in stop order (the controller first), then the supervisor.
    Stop,
    /// Start a replacement of a process with `--impl IMPL`, then stop the old one once the
    /// replacement is up.
    Swap {
        /// The process, as named in the launch file.
        name: String,
        /// The implementation the replacement runs.
        #[arg(long = "impl", value_name = "IMPL")]
        implementation: String,
    },
    /// Record services of the running cell (a recorder process, `recorder` in the status).
    Record {
        #[command(subcommand)]
        command: RecordCommand,
    },
    /// Replace a process with a replay of a recording: the process is stopped and the replay
    /// publishes the recorded services in its place; when the replay ends, or on `restart NAME`,
    /// the process is started again.
    Replay {
        /// The process, as named in the launch file (`grabber` to replay frames into the live
        /// detector).
        name: String,
        /// The recording's directory.
        recording: PathBuf,
        /// The services to publish, comma-separated: those the process publishes (`frames`
        /// for the grabber).
        #[arg(long)]
        services: String,
        /// Playback speed: 2 replays twice as fast as recorded.
        #[arg(long, default_value_t = 1.0, conflicts_with = "as_searched")]
        speed: f64,
        /// Publish only the frames the recording's detector searched, each once the live
        /// detector has answered the one before: it then reproduces the recorded detections.
        #[arg(long)]
        as_searched: bool,
        /// Start at throw N of the recording (0 the first).
        #[arg(long)]
        throw: Option<usize>,
    },
}

/// `monocatch ctl record …`.
#[derive(Debug, Subcommand)]
enum RecordCommand {
    /// Start recording to a new directory; answered once the recorder has subscribed.
    Start {
        /// The recording's directory (created).
        out: PathBuf,
        /// Services to record, comma-separated (frames, detections, estimates, measurements,
        /// heartbeats, robot_state, gripper, truth, cell_events), or `all`.
        #[arg(long, default_value = "all")]
        services: String,
        /// Ring mode: keep at most this many MiB, deleting the oldest segments.
        #[arg(long)]
        ring_mb: Option<u64>,
        /// Continue the recording already in the directory.
        #[arg(long)]
        append: bool,
    },
    /// Stop the recorder; answered once the recording is finished.
    Stop,
}

/// Sends the request and prints the answer; an error answer is an error of the command.
pub fn run(args: &CtlArgs) -> anyhow::Result<()> {
    if !(args.timeout_secs.is_finite() && args.timeout_secs > 0.0) {
        bail!(
            "--timeout-secs {} is not a positive duration",
            args.timeout_secs
        );
    }
    let socket = args
        .socket
        .clone()
        .unwrap_or_else(|| default_socket_path(&args.domain));
    let (what, json) = match &args.command {
        CtlCommand::Status { json } => (Request::Status, *json),
        CtlCommand::Restart { name } => (Request::Restart { name: name.clone() }, false),
        CtlCommand::Stop => (Request::Stop, false),
        CtlCommand::Swap {
            name,
            implementation,
        } => (
            Request::Swap {
                name: name.clone(),
                implementation: implementation.clone(),
            },
            false,
        ),
        CtlCommand::Record {
            command:
                RecordCommand::Start {
                    out,
                    services,
                    ring_mb,
                    append,
                },
        } => {
            ServiceId::parse_list(services)?;
            let request = Request::RecordStart {
                out: std::path::absolute(out)
                    .with_context(|| format!("the directory {}", out.display()))?,
                services: services.clone(),
                ring_mb: *ring_mb,
                append: *append,
            };
            (request, false)
        }
        CtlCommand::Record {
            command: RecordCommand::Stop,
        } => (Request::RecordStop, false),
        CtlCommand::Replay {
            name,
            recording,
            services,
            speed,
            as_searched,
            throw,
        } => {
            let recording = std::path::absolute(recording)
                .with_context(|| format!("the recording {}", recording.display()))?;
            check_replay(&recording, services, *as_searched, *throw)?;
            let pace = if *as_searched {
                Pace::AsSearched
            } else {
                Pace::Recorded { speed: *speed }
            };
            let request = Request::Replay {
                name: name.clone(),
                recording,
                services: services.clone(),
                pace,
                throw: *throw,
            };
            (request, false)
        }
    };
    let answer = request(&socket, &what, Duration::from_secs_f64(args.timeout_secs))?;
    match answer {
        Response::Status { processes } if json => {
            println!(
                "{}",
                serde_json::to_string(&processes).context("encoding the status")?
            );
        }
        Response::Status { processes } => print!("{}", table(&processes)),
        Response::Done { message } => println!("{message}"),
        Response::Error { error } => bail!("the supervisor refused: {error}"),
    }
    Ok(())
}

/// Refuses, before the process is stopped, a replay the recording cannot serve: one that does
/// not open, lacks a service asked for or the throw, or (`as_searched`) lacks detections.
fn check_replay(
    recording: &Path,
    services: &str,
    as_searched: bool,
    throw: Option<usize>,
) -> anyhow::Result<()> {
    let services = ServiceId::parse_list(services)?;
    let opened = Recording::open(recording)?;
    for tear in opened.tears() {
        eprintln!("warning: {tear}; the records before it are replayed");
    }
    let holds = |service: ServiceId| {
        opened
            .index()
            .iter()
            .any(|entry| entry.service == service as u16)
    };
    let held: Vec<&str> = ServiceId::ALL
        .into_iter()
        .filter(|s| holds(*s))
        .map(ServiceId::name)
        .collect();
    for service in &services {
        if !holds(*service) {
            bail!(
                "{} holds no {}; it holds {}",
                recording.display(),
                service.name(),
                held.join(", ")
            );
        }
    }
    if as_searched
        && !(services.contains(&ServiceId::Frames)
            && !services.contains(&ServiceId::Detections)
            && holds(ServiceId::Detections))
    {
        bail!(
            "--as-searched replays frames paced by the live detector's detections of them: \
             --services must include frames and not detections, and the recording must hold \
             detections"
        );
    }
    if let Some(throw) = throw {
        let throws = opened.throws().len();
        if throw >= throws {
            bail!(
                "--throw {throw}: {} holds {throws} throws (numbered from 0)",
                recording.display()
            );
        }
    }
    Ok(())
}

/// The status as an aligned table, one row per process.
fn table(processes: &[ProcessStatus]) -> String {
    let number = |value: Option<f64>, decimals: usize| {
        value.map_or_else(|| "-".to_owned(), |v| format!("{v:.decimals$}"))
    };
    let mut rows = vec![
        [
            "NAME",
            "PID",
            "STATE",
            "RESTARTS",
            "HB/S",
            "MSG/S",
            "CPU%",
            "LAST MS",
            "LAST EXIT",
        ]
        .map(str::to_owned),
    ];
    for p in processes {
        let pid = match (p.pid, p.replacement_pid) {
            (Some(pid), Some(new)) => format!("{pid}→{new}"),
            (Some(pid), None) => pid.to_string(),
            (None, _) => "-".to_owned(),
        };
        rows.push([
            p.name.clone(),
            pid,
            p.state.clone(),
            p.restarts.to_string(),
            number(p.heartbeat_hz, 1),
            number(p.published_hz, 1),
            number(p.cpu_percent, 1),
            number(p.last_processing_ms, 3),
            p.last_exit.clone().unwrap_or_else(|| "-".to_owned()),
        ]);
    }
    let columns = rows[0].len();
    let widths: Vec<usize> = (0..columns)
        .map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0))
        .collect();
    let mut out = String::new();
    for row in &rows {
        let cells: Vec<String> = row
            .iter()
            .zip(&widths)
            .enumerate()
            .map(|(c, (cell, &width))| {
                if c + 1 == columns {
                    cell.clone()
                } else {
                    format!("{cell:<width$}")
                }
            })
            .collect();
        out.push_str(cells.join("  ").trim_end());
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn process(name: &str, pid: Option<u32>) -> ProcessStatus {
        ProcessStatus {
            name: name.into(),
            pid,
            state: "running".into(),
            restarts: 2,
            args: Vec::new(),
            heartbeat_hz: Some(10.04),
            published_hz: None,
            cpu_percent: Some(3.24),
            last_processing_ms: Some(1.5),
            replacement_pid: None,
            last_exit: None,
        }
    }

    #[test]
    fn the_table_has_a_row_per_process_with_every_column_aligned() {
        let processes = [process("estimator", Some(4242)), process("grabber", None)];
        let text = table(&processes);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        // Each column starts at the same character in every row.
        let starts = |line: &str, word: &str| line.find(word).expect("the word");
        assert_eq!(starts(lines[0], "PID"), starts(lines[1], "4242"));
        assert_eq!(starts(lines[0], "HB/S"), starts(lines[2], "10.0"));
        assert_eq!(starts(lines[0], "CPU%"), starts(lines[1], "3.2"));
        let cells: Vec<&str> = lines[2].split_whitespace().collect();
        assert_eq!(
            cells,
            [
                "grabber", "-", "running", "2", "10.0", "-", "3.2", "1.500", "-"
            ]
        );
    }
}
