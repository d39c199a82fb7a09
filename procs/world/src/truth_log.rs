//! The 250 Hz motion-capture log of the ball, as the paper's OptiTrack gave it: CSV.
//!
//! Format (this is the contract the estimator's bounce calibration reads):
//! - UTF-8 text, one record per line, each line ending in `\n`, fields separated by `,`;
//! - the first line is exactly the header [`HEADER`]:
//!   `throw_index,time_s,phase,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,wx_radps,wy_radps,wz_radps`;
//! - `throw_index`: the throw's index in its scenario (unsigned integer);
//! - `time_s`: seconds since that throw's release;
//! - `phase`: the `BallPhase` code (0 absent, 1 flying, 2 sliding, 3 rolling, 4 resting,
//!   5 held);
//! - `x_m … z_m`: ball centre, world frame (m); `vx_mps … vz_mps`: its velocity (m/s);
//!   `wx_radps … wz_radps`: its angular velocity (rad/s);
//! - numbers are written in Rust's shortest round-trip form, so reading gives back the very
//!   `f64` that was written.
//!
//! A log cut off while being written ends in a line without its `\n`: [`read_truth_log`]
//! reports that line as torn ([`TruthLog::torn_last_line`]) and keeps every complete row.

use nalgebra::Vector3;
use shared_types::messages::BallPhase;
use std::io::{BufRead, Write};
use thiserror::Error;

/// The header line (without its `\n`).
pub const HEADER: &str =
    "throw_index,time_s,phase,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,wx_radps,wy_radps,wz_radps";

/// Fields per line.
const FIELDS: usize = 12;

/// One motion-capture sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MocapRow {
    /// Index of the throw in its scenario.
    pub throw_index: u64,
    /// Seconds since the throw's release.
    pub time_s: f64,
    /// What the ball was doing.
    pub phase: BallPhase,
    /// Ball centre, world frame (m).
    pub position_in_world_m: Vector3<f64>,
    /// Ball velocity, world frame (m/s).
    pub velocity_in_world_mps: Vector3<f64>,
    /// Ball angular velocity, world frame (rad/s).
    pub spin_in_world_radps: Vector3<f64>,
}

/// Writes the header line.
///
/// # Errors
/// What the writer reports.
pub fn write_header(out: &mut impl Write) -> std::io::Result<()> {
    writeln!(out, "{HEADER}")
}

/// Writes one row.
///
/// # Errors
/// What the writer reports.
pub fn write_row(out: &mut impl Write, row: &MocapRow) -> std::io::Result<()> {
    let (p, v, w) = (
        row.position_in_world_m,
        row.velocity_in_world_mps,
        row.spin_in_world_radps,
    );
    writeln!(
        out,
        "{},{},{},{},{},{},{},{},{},{},{},{}",
        row.throw_index, row.time_s, row.phase as u32, p.x, p.y, p.z, v.x, v.y, v.z, w.x, w.y, w.z
    )
}

/// A last line that ended without its `\n`: the log was cut off while it was written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TornLine {
    /// Its line number (1-based, the header is line 1).
    pub line_number: usize,
    /// What it held.
    pub text: String,
}

/// A log read back.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthLog {
    /// Every complete row, in file order.
    pub rows: Vec<MocapRow>,
    /// The torn last line, if the log was cut off.
    pub torn_last_line: Option<TornLine>,
}

/// Why a log could not be read.
#[derive(Debug, Error)]
pub enum TruthLogReadError {
    /// Reading failed.
    #[error("truth log: {0}")]
    Io(#[from] std::io::Error),
    /// The file is empty or its first line is incomplete.
    #[error("truth log: no header line")]
    MissingHeader,
    /// The first line is not [`HEADER`].
    #[error("truth log: the header is `{got}`, expected `{HEADER}`")]
    WrongHeader {
        /// The first line.
        got: String,
    },
    /// A complete line is not a valid row.
    #[error("truth log line {line_number}: {reason}")]
    BadLine {
        /// Line number (1-based).
        line_number: usize,
        /// What is wrong.
        reason: String,
    },
}

/// Reads a log (see the module docs for the format).
///
/// # Errors
/// See [`TruthLogReadError`]; a torn last line is not an error.
pub fn read_truth_log(mut input: impl BufRead) -> Result<TruthLog, TruthLogReadError> {
    let mut line = String::new();
    if input.read_line(&mut line)? == 0 || !line.ends_with('\n') {
        return Err(TruthLogReadError::MissingHeader);
    }
    let header = line.trim_end_matches(['\n', '\r']);
    if header != HEADER {
        return Err(TruthLogReadError::WrongHeader {
            got: header.to_owned(),
        });
    }
    let mut rows = Vec::new();
    let mut line_number = 1;
    loop {
        line.clear();
        if input.read_line(&mut line)? == 0 {
            return Ok(TruthLog {
                rows,
                torn_last_line: None,
            });
        }
        line_number += 1;
        if !line.ends_with('\n') {
            return Ok(TruthLog {
                rows,
                torn_last_line: Some(TornLine {
                    line_number,
                    text: line.clone(),
                }),
            });
        }
        let text = line.trim_end_matches(['\n', '\r']);
        let row = parse_row(text).map_err(|reason| TruthLogReadError::BadLine {
            line_number,
            reason,
        })?;
        rows.push(row);
    }
}

fn parse_row(text: &str) -> Result<MocapRow, String> {
    let fields: Vec<&str> = text.split(',').collect();
    if fields.len() != FIELDS {
        return Err(format!("{} fields, expected {FIELDS}", fields.len()));
    }
    let throw_index = fields[0]
        .parse::<u64>()
        .map_err(|e| format!("throw_index `{}`: {e}", fields[0]))?;
    let number = |k: usize| {
        fields[k]
            .parse::<f64>()
            .map_err(|e| format!("field {} `{}`: {e}", k + 1, fields[k]))
    };
    let phase_code = fields[2]
        .parse::<u32>()
        .map_err(|e| format!("phase `{}`: {e}", fields[2]))?;
    let phase = BallPhase::try_from(phase_code).map_err(|e| e.to_string())?;
    let vector = |k: usize| -> Result<Vector3<f64>, String> {
        Ok(Vector3::new(number(k)?, number(k + 1)?, number(k + 2)?))
    };
    Ok(MocapRow {
        throw_index,
        time_s: number(1)?,
        phase,
        position_in_world_m: vector(3)?,
        velocity_in_world_mps: vector(6)?,
        spin_in_world_radps: vector(9)?,
    })
}
