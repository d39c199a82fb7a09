//! `monocatch eval`: a catch campaign in the simulated cell (the paper's section VIII).
//!
//! In lockstep (the default) every throw runs the cell, the camera, the detector, the estimator
//! and the controller libraries on one virtual clock in one thread ([`lockstep`]); throws are
//! independent, so they run on as many threads as asked and the result is the same whatever
//! their number. A throw is caught only when the cell's gripper says so.

pub mod lockstep;
pub mod realtime;
pub mod report;
pub mod summary;

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use anyhow::Context;
use clap::Args;
use estimator::trajectory::Implementation;
use indicatif::{ProgressBar, ProgressStyle};
use world::{Scenario, ThrowClass, ThrowGenerator};

use lockstep::{LockstepConfig, ThrowRecord, run_throw};
use summary::Summary;

/// Arguments of `monocatch eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Scenario file (TOML); the built-in default reproduces the paper's set-up.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Number of throws.
    #[arg(long, default_value_t = 30)]
    throws: u64,
    /// Index of the first throw in the scenario.
    #[arg(long, default_value_t = 0)]
    first: u64,
    /// Only throws of this kind (flying, bouncing or rolling): the first `--throws` of them from
    /// `--first` on, as the paper threw each kind in a series of its own.
    #[arg(long)]
    class: Option<ClassArg>,
    /// `--throws` of each kind: the first of each from `--first` on, flying, bouncing, then
    /// rolling.
    #[arg(long, conflicts_with = "class")]
    each_class: bool,
    /// Estimator implementation: paper, linear or ekf.
    #[arg(long = "impl", default_value = "paper")]
    implementation: Implementation,
    /// Turn the estimator's statistical reliability test (paper V-C) off, to measure what it
    /// gives.
    #[arg(long)]
    no_outlier_rejection: bool,
    /// Threads running throws side by side (default: one per core).
    #[arg(long)]
    jobs: Option<usize>,
    /// Also write every throw and the summary as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Run the pipeline as separate processes under the supervisor, in real time, against the
    /// world process (one series per kind of throw), instead of in lockstep.
    #[arg(long)]
    realtime: bool,
    /// With --realtime: the launch file whose processes (world, grabber, detector, estimator,
    /// controller) run the cell; the built-in default is the repository's
    /// procs/supervisor/launch/cell.toml.
    #[arg(long, requires = "realtime")]
    launch: Option<PathBuf>,
    /// With --realtime: seconds between releases.
    #[arg(long, default_value_t = 4.0, requires = "realtime")]
    interval_s: f64,
    /// With --realtime: what a missed C4G reply deadline does, `strict` (drive-off, as on the
    /// real C4G) or `tolerate:N` (N misses in a row before one); the launch file's by default.
    #[arg(long, requires = "realtime")]
    c4g_policy: Option<String>,
    /// Swap the estimator for a new instance of this implementation during each throw, as
    /// `monocatch ctl swap estimator --impl` does (the hot swap under test): in real time
    /// through the supervisor, in lockstep by the replacement's own adoption of the measurement
    /// history, at once.
    #[arg(long, value_name = "IMPL")]
    swap_estimator: Option<Implementation>,
    /// With --swap-estimator: how long after each throw's first estimate (s).
    #[arg(long, default_value_t = 0.1)]
    swap_after_s: f64,
    /// Also write a report to this directory (created if missing): index.html with the catch
    /// table and SVG plots of the paper's Fig. 11, 12, 14, 15 and 16.
    #[arg(long)]
    report: Option<PathBuf>,
}

/// A kind of throw on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ClassArg {
    Flying,
    Bouncing,
    Rolling,
}

impl ClassArg {
    fn class(self) -> ThrowClass {
        match self {
            Self::Flying => ThrowClass::Flying,
            Self::Bouncing => ThrowClass::Bouncing,
            Self::Rolling => ThrowClass::Rolling,
        }
    }
}

/// The indices of the throws to run: `count` from `first` on, only those of `class` if given.
///
/// # Errors
/// A throw the scenario cannot make.
fn select_throws(
    scenario: &Scenario,
    first: u64,
    count: u64,
    class: Option<ThrowClass>,
) -> anyhow::Result<Vec<u64>> {
    let Some(class) = class else {
        return Ok((first..first + count).collect());
    };
    let generator = ThrowGenerator::new(scenario.clone()).context("the scenario")?;
    let mut indices = Vec::with_capacity(count as usize);
    let mut index = first;
    while (indices.len() as u64) < count {
        if generator
            .throw(index)
            .with_context(|| format!("throw {index}"))?
            .class
            == class
        {
            indices.push(index);
        }
        index += 1;
    }
    Ok(indices)
}

/// Runs the campaign and prints the summary.
///
/// # Errors
/// A scenario that cannot be read, or a throw whose simulation fails.
pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    let scenario = match &args.scenario {
        Some(path) => Scenario::load(path).with_context(|| format!("{}", path.display()))?,
        None => Scenario::default(),
    };
    anyhow::ensure!(
        args.swap_after_s.is_finite() && args.swap_after_s >= 0.0,
        "--swap-after-s {} is not a time after the first estimate",
        args.swap_after_s
    );
    let mut config = LockstepConfig::new(args.implementation);
    config.swap_estimator = args.swap_estimator.map(|i| (i, args.swap_after_s));
    if args.no_outlier_rejection {
        config.estimator.paper.reliability.sigma_factor = f64::INFINITY;
    }
    if let Some(dir) = &args.report {
        // Before the campaign, which may take long, rather than after it.
        report::create_dir(dir)?;
        config.record_series = true;
    }
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from))
        .max(1);
    let indices = if args.each_class {
        let mut indices = Vec::new();
        for class in ThrowClass::ALL {
            indices.extend(select_throws(
                &scenario,
                args.first,
                args.throws,
                Some(class),
            )?);
        }
        indices
    } else {
        select_throws(
            &scenario,
            args.first,
            args.throws,
            args.class.map(ClassArg::class),
        )?
    };
    let progress = ProgressBar::new(indices.len() as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} throws, {msg} [{elapsed} < {eta}]")
            .context("the progress bar's template")?,
    );
    let on_done = |r: &ThrowRecord| {
        progress.inc(1);
        progress.set_message(format!("throw {} {}", r.index, r.outcome));
    };
    let (records, profile) = if args.realtime {
        let campaign =
            realtime::run_campaign(&scenario, &indices, &realtime_options(args)?, on_done)?;
        (campaign.records, Some(campaign.profile))
    } else {
        (
            run_campaign(&scenario, &indices, &config, jobs, on_done)?,
            None,
        )
    };
    progress.finish_and_clear();

    let summary = Summary::of(&records);
    let mut table = summary.table(args.implementation.name());
    if let Some(profile) = &profile {
        table.push_str(&format!("\n{profile}"));
    }
    print!("{table}");
    if let Some(path) = &args.json {
        let json = serde_json::json!({
            "implementation": args.implementation.name(),
            "mode": if args.realtime { "realtime" } else { "lockstep" },
            "outlier_rejection": !args.no_outlier_rejection,
            "summary": summary,
            "profile": profile,
            "throws": records,
        });
        std::fs::write(path, serde_json::to_string_pretty(&json)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some(dir) = &args.report {
        let campaign = report::Campaign {
            table: &table,
            records: &records,
            config: &config,
            mode: if args.realtime {
                report::Mode::Realtime
            } else {
                report::Mode::Lockstep { jobs }
            },
        };
        report::write(dir, &campaign)?;
        eprintln!("wrote {}", dir.join(report::INDEX).display());
    }
    Ok(())
}

/// What a real-time campaign needs from the command line: the launch file, the scenario file
/// the world reads, and the estimator's configuration.
///
/// # Errors
/// A launch file that cannot be read.
fn realtime_options(args: &EvalArgs) -> anyhow::Result<realtime::RealtimeOptions> {
    let launch = match &args.launch {
        Some(path) => std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the launch file {}", path.display()))?,
        None => realtime::CELL_LAUNCH.to_owned(),
    };
    anyhow::ensure!(
        args.interval_s.is_finite() && args.interval_s > 0.0,
        "--interval-s {} is not a positive duration",
        args.interval_s
    );
    let interrupted = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&interrupted))
            .context("installing signal handlers")?;
    }
    Ok(realtime::RealtimeOptions {
        launch,
        scenario_path: args.scenario.clone(),
        implementation: args.implementation,
        // TOML's `inf`: the reliability test never rejects.
        estimator_config: args
            .no_outlier_rejection
            .then(|| "[paper.reliability]\nsigma_factor = inf\n".to_owned()),
        interval_s: args.interval_s,
        c4g_policy: args.c4g_policy.clone(),
        swap_estimator: args.swap_estimator.map(|i| (i, args.swap_after_s)),
        record_series: args.report.is_some(),
        interrupted,
        work_dir: std::env::temp_dir().join(format!("monocatch-eval-{}", std::process::id())),
    })
}

/// Runs the throws `indices` on `jobs` threads; the records come back in the order given.
///
/// # Errors
/// The first throw that failed, naming it.
pub fn run_campaign(
    scenario: &Scenario,
    indices: &[u64],
    config: &LockstepConfig,
    jobs: usize,
    on_done: impl Fn(&ThrowRecord) + Sync,
) -> anyhow::Result<Vec<ThrowRecord>> {
    let next = AtomicUsize::new(0);
    let results = Mutex::new(Vec::with_capacity(indices.len()));
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(indices.len().max(1)) {
            scope.spawn(|| {
                while let Some(&index) = indices.get(next.fetch_add(1, Ordering::Relaxed)) {
                    let result = run_throw(scenario, index, config)
                        .with_context(|| format!("throw {index}"));
                    if let Ok(record) = &result {
                        on_done(record);
                    }
                    let failed = result.is_err();
                    results
                        .lock()
                        .unwrap_or_else(std::sync::PoisonError::into_inner)
                        .push((index, result));
                    if failed {
                        break;
                    }
                }
            });
        }
    });
    let mut results = results
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    results.sort_by_key(|(index, _)| indices.iter().position(|i| i == index));
    results.into_iter().map(|(_, result)| result).collect()
}
