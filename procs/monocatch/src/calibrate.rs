//! `monocatch calibrate-bounce LOG.csv…`: fits the bounce model of eq. 13,
//! `v_out = K_b·v_in + b_b` (`K_b` diagonal), by least squares on the first bounces of
//! ground-truth logs of bouncing throws, and the topspin gain `κ` the estimator's flight model
//! gives a bounced ball, and prints them as the estimator's configuration.
//!
//! A log is CSV with the header
//! `throw_index,time_s,phase,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,wx_radps,wy_radps,wz_radps`
//! (phase: 1 flying, 2 sliding, 3 rolling, 4 resting), as the simulated cell writes it; the method
//! is in the estimator library's `calibrate` module.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use estimator::calibrate::{AFTER_BOUNCE_SECS, find_bounces, fit_bounce, parse_log};
use serde::Serialize;
use shared_types::flight::FlightConfig;

/// Options of `monocatch calibrate-bounce`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Ground-truth logs (CSV) of bouncing throws.
    #[arg(required = true)]
    logs: Vec<PathBuf>,
    /// Flying samples fitted on either side of a bounce (12 at 250 Hz = 48 ms).
    #[arg(long, default_value_t = 12)]
    window: usize,
    /// Fit `K_b` alone, with `b_b = 0`: the offset also sends a slow impact (a ball landing or
    /// bowled onto the floor) up at `b_b`, which the default configuration must not do.
    #[arg(long)]
    without_offset: bool,
    /// Print JSON instead of the configuration snippet.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Serialize)]
struct FitJson {
    bounce_gain: [f64; 3],
    bounce_offset_mps: [f64; 3],
    bounce_topspin_gain: f64,
    bounces: usize,
    residual_rms_mps: [f64; 3],
    after_bounce_rms_m: f64,
    after_bounce_rms_without_topspin_m: f64,
}

/// Runs `monocatch calibrate-bounce`.
pub fn run(args: &CalibrateArgs) -> anyhow::Result<()> {
    let mut bounces = Vec::new();
    for (file_index, path) in args.logs.iter().enumerate() {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let mut samples = parse_log(&text).with_context(|| path.display().to_string())?;
        // Throw indices restart in every file: keep the files' throws apart.
        for s in &mut samples {
            s.throw_index += (file_index as u64) << 32;
        }
        bounces.extend(find_bounces(&samples, args.window));
    }
    // The ball and air of the estimator's defaults: the ones its configuration is for.
    let fit = fit_bounce(&bounces, &FlightConfig::default(), !args.without_offset)
        .context("fitting K_b, b_b and κ")?;
    let mut stdout = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer(
            &mut stdout,
            &FitJson {
                bounce_gain: fit.gain,
                bounce_offset_mps: fit.offset_mps,
                bounce_topspin_gain: fit.topspin_gain,
                bounces: fit.bounces,
                residual_rms_mps: fit.residual_rms_mps,
                after_bounce_rms_m: fit.after_bounce_rms_m,
                after_bounce_rms_without_topspin_m: fit.after_bounce_rms_without_topspin_m,
            },
        )?;
        writeln!(stdout)?;
    } else {
        let [rx, ry, rz] = fit.residual_rms_mps;
        writeln!(
            stdout,
            "# eq. 13 fitted on {} bounces; residual RMS per axis {rx:.4} {ry:.4} {rz:.4} m/s",
            fit.bounces
        )?;
        writeln!(
            stdout,
            "# flight over {:.1} s after a bounce: RMS {:.4} m with the topspin, {:.4} m without",
            AFTER_BOUNCE_SECS, fit.after_bounce_rms_m, fit.after_bounce_rms_without_topspin_m
        )?;
        for table in ["paper", "linear", "ekf"] {
            writeln!(stdout, "[{table}.flight]")?;
            writeln!(stdout, "bounce_gain = {:?}", fit.gain)?;
            writeln!(stdout, "bounce_offset_mps = {:?}", fit.offset_mps)?;
            writeln!(stdout, "bounce_topspin_gain = {:?}", fit.topspin_gain)?;
        }
    }
    Ok(())
}
