//! `monocatch ctl …`: talk to the running supervisor of a cell through its control socket.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use shared_types::services::DEFAULT_DOMAIN;
use supervisor::control::{ProcessStatus, Request, Response, default_socket_path, request};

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
