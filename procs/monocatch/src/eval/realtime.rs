//! `monocatch eval --realtime`: the campaign with the pipeline as separate processes under the
//! supervisor, in real time, against the world process.
//!
//! Each kind of throw is a series of its own, as in the paper's campaign and as in lockstep: the
//! operator sets the arm's ready pose for the kind, so each series launches the cell afresh — the
//! launch file with the series' throws, ready pose and estimator filled in — in a bus domain of
//! its own. The campaign only listens: the cell's events say when a throw was released and how
//! the gripper judged it, its ground truth grades the estimates and the frames, and the stamps
//! of the pipeline's messages give the latency profile. The pipeline itself never sees any of it.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use estimator::trajectory::Implementation;
use grabber::render::SceneSample;
use grabber::sim::TruthRing;
use shared_types::bus::Bus;
use shared_types::camera::CameraIntrinsics;
use shared_types::clock::monotonic_nanos;
use shared_types::messages::{CellEvent, CellTruth, Stage, ThrowOutcome};
use shared_types::services::{CELL_EVENTS, TRUTH};
use supervisor::control::{Request, Response, request};
use world::cell::CellConfig;
use world::{READY_WAIT_MAX_S, Scenario, ThrowClass, ThrowGenerator};

use super::lockstep::{
    AFTER_OUTCOME_NANOS, CatchPointSample, DetectionTiming, PATH_EVERY_NANOS, ThrowRecord,
    ThrowSeries, ball_distance_m, ball_in_view, grade, record_paths, seconds_after, watch_pose,
};
use crate::profile::{Listener, Profile, Profiler, Seen};

/// The launch file of the whole simulated cell, which a series fills in.
pub const CELL_LAUNCH: &str = include_str!("../../../supervisor/launch/cell.toml");

/// From the world's start to its first release (s): the other processes start after it, one
/// after the other, and the controller must have done its handshake.
const FIRST_RELEASE_S: f64 = 6.0;
/// How long a series may take beyond its releases before it counts as hung (s).
const SERIES_GRACE_S: f64 = 60.0;
/// Truth samples kept to grade the frames: a second of the cell's 4 kHz steps, far more than a
/// detection's delay.
const TRUTH_RING: usize = 4096;

/// How a real-time campaign runs.
#[derive(Debug, Clone)]
pub struct RealtimeOptions {
    /// The launch file's text: processes named world, grabber, detector, estimator and
    /// controller.
    pub launch: String,
    /// The scenario file the world reads, if not the built-in default.
    pub scenario_path: Option<PathBuf>,
    /// The estimator implementation.
    pub implementation: Implementation,
    /// The estimator's configuration file (TOML), if not its defaults.
    pub estimator_config: Option<String>,
    /// Seconds between releases.
    pub interval_s: f64,
    /// The C4G emulator's deadline policy (`strict` or `tolerate:N`), if not the launch file's.
    pub c4g_policy: Option<String>,
    /// Swap the estimator to this implementation (`monocatch ctl swap estimator --impl`) this
    /// long after each throw's first estimate (s): the hot swap under test. A throw judged
    /// sooner than that after its first estimate is swapped after its judgement.
    pub swap_estimator: Option<(Implementation, f64)>,
    /// Whether each record carries its paths and detection times, for a report.
    pub record_series: bool,
    /// Set by SIGINT or SIGTERM: the series stops its cell and the campaign ends.
    pub interrupted: Arc<AtomicBool>,
    /// Where the supervisor's log and the filled-in files go.
    pub work_dir: PathBuf,
}

/// What a real-time campaign gives.
#[derive(Debug)]
pub struct RealtimeCampaign {
    /// Every throw, in the order given.
    pub records: Vec<ThrowRecord>,
    /// The pipeline's latency and each process's mean CPU use over the whole campaign.
    pub profile: Profile,
}

/// Runs the throws `indices` of `scenario` in real time, in one series per kind of throw.
///
/// # Errors
/// A launch file that cannot be filled in, a process that cannot be started, or a series whose
/// throws are not all judged in time: the message names the supervisor's log.
pub fn run_campaign(
    scenario: &Scenario,
    indices: &[u64],
    options: &RealtimeOptions,
    mut on_done: impl FnMut(&ThrowRecord),
) -> anyhow::Result<RealtimeCampaign> {
    let generator = ThrowGenerator::new(scenario.clone()).context("the scenario")?;
    let mut throws = Vec::with_capacity(indices.len());
    for &index in indices {
        throws.push(
            generator
                .throw(index)
                .with_context(|| format!("throw {index}"))?,
        );
    }
    std::fs::create_dir_all(&options.work_dir)
        .with_context(|| format!("creating {}", options.work_dir.display()))?;
    let mut profiler = Profiler::default();
    let mut records = Vec::with_capacity(indices.len());
    for class in ThrowClass::ALL {
        let series: Vec<&world::Throw> = throws.iter().filter(|t| t.class == class).collect();
        if series.is_empty() {
            continue;
        }
        profiler.publishers_restarted();
        let series_records = run_series(
            scenario,
            class,
            &series,
            options,
            &mut profiler,
            &mut on_done,
        )
        .with_context(|| format!("the series of {} throws", class.name()))?;
        records.extend(series_records);
    }
    records.sort_by_key(|r: &ThrowRecord| indices.iter().position(|&i| i == r.index));
    // Kept when a series failed: its logs say why.
    let _ = std::fs::remove_dir_all(&options.work_dir);
    Ok(RealtimeCampaign {
        records,
        profile: profiler.profile(),
    })
}

/// A throw while the campaign watches it.
struct Watched<'a> {
    throw: &'a world::Throw,
    record: ThrowRecord,
    release_nanos: u64,
    judged_nanos: Option<u64>,
    /// When the next point of its paths is due.
    next_path_nanos: u64,
    /// The estimator swap asked for during it, answered on its own thread (the answer comes
    /// once the replacement is up).
    swap: Option<std::thread::JoinHandle<anyhow::Result<()>>>,
}

impl Watched<'_> {
    /// Whether something stamped at `nanos` belongs to this throw: from its release to
    /// `after_nanos` after its judgement.
    fn covers(&self, nanos: u64, after_nanos: u64) -> bool {
        nanos >= self.release_nanos
            && self
                .judged_nanos
                .is_none_or(|judged| nanos < judged + after_nanos)
    }

    fn since_release_s(&self, nanos: u64) -> f64 {
        seconds_after(self.release_nanos, nanos)
    }
}

/// One series: the cell launched with `throws` (all of `class`, consecutive among the
/// scenario's throws of that kind), watched until each is judged, then stopped.
fn run_series(
    scenario: &Scenario,
    class: ThrowClass,
    throws: &[&world::Throw],
    options: &RealtimeOptions,
    profiler: &mut Profiler,
    on_done: &mut impl FnMut(&ThrowRecord),
) -> anyhow::Result<Vec<ThrowRecord>> {
    let dir = options.work_dir.join(class.name());
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let domain = format!("eval-{}-{}", std::process::id(), class.name());
    let socket = dir.join("ctl.sock");
    let address = format!("127.0.0.1:{}", free_udp_port()?);

    let robot = shared_types::kinematics::SmartSixOnTrack::default();
    let ready = watch_pose(
        &robot,
        scenario,
        class,
        &CellConfig::default().arm.initial_joints,
    )?;
    let controller_config = dir.join("controller.toml");
    let ready_list: Vec<String> = ready.iter().map(|q| q.to_string()).collect();
    std::fs::write(
        &controller_config,
        format!("ready_joints = [{}]\n", ready_list.join(", ")),
    )
    .with_context(|| format!("writing {}", controller_config.display()))?;
    let first = throws[0].index;
    let mut world = vec![
        ("--controller", address.clone()),
        ("--first-throw", first.to_string()),
        ("--class", class.name().to_owned()),
        ("--throws", throws.len().to_string()),
        ("--initial-joints", ready_list.join(",")),
        ("--first-release-s", FIRST_RELEASE_S.to_string()),
        ("--interval-s", options.interval_s.to_string()),
    ];
    if let Some(policy) = &options.c4g_policy {
        world.push(("--c4g-policy", policy.clone()));
    }
    if let Some(path) = &options.scenario_path {
        let path = std::path::absolute(path).context("the scenario's path")?;
        world.push(("--scenario", path.display().to_string()));
    }
    let mut estimator = vec![("--impl", options.implementation.name().to_owned())];
    if let Some(text) = &options.estimator_config {
        let path = dir.join("estimator.toml");
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
        estimator.push(("--config", path.display().to_string()));
    }
    let launch = fill_launch(
        &options.launch,
        &[
            ("world", world),
            ("estimator", estimator),
            (
                "controller",
                vec![
                    ("--listen", address.clone()),
                    ("--config", controller_config.display().to_string()),
                ],
            ),
        ],
    )?;
    let launch_path = dir.join("launch.toml");
    std::fs::write(&launch_path, launch)
        .with_context(|| format!("writing {}", launch_path.display()))?;

    // Listening before anything starts, so no release goes unseen.
    let bus = Bus::open(&domain, "eval").context("joining the series' bus")?;
    let events = bus
        .subscriber::<CellEvent>(&CELL_EVENTS, CELL_EVENTS.qos.subscriber_max_buffer)
        .context("subscribing to the cell's events")?;
    let truth = bus
        .subscriber::<CellTruth>(&TRUTH, TRUTH.qos.subscriber_max_buffer)
        .context("subscribing to the cell's truth")?;
    let mut listener = Listener::open(&bus, &socket)?;

    let log_path = dir.join("supervisor.log");
    let mut supervisor = Supervisor::start(&launch_path, &domain, &socket, &log_path)?;
    let camera = CameraIntrinsics::default();
    let mut ring = TruthRing::with_capacity(TRUTH_RING);
    let mut window = Vec::with_capacity(64);
    let mut watched: Vec<Watched> = Vec::with_capacity(throws.len());
    let mut done = 0;
    let deadline = Instant::now()
        + Duration::from_secs_f64(
            // The thrower may wait for the arm before each release.
            FIRST_RELEASE_S
                + throws.len() as f64 * (options.interval_s + READY_WAIT_MAX_S)
                + SERIES_GRACE_S,
        );
    let grasp_offset_m = CellConfig::default().gripper.grasp_offset_m;
    loop {
        if options.interrupted.load(Ordering::Relaxed) {
            // Dropping the supervisor stops the cell in order.
            bail!(
                "interrupted after {done} of {} throws were judged",
                throws.len()
            );
        }
        if let Some(status) = supervisor.exited()? {
            bail!(
                "the supervisor ended ({status}) after {done} of {} throws were judged; its log: {}",
                throws.len(),
                log_path.display()
            );
        }
        if Instant::now() > deadline {
            bail!(
                "only {done} of {} throws judged in time; the supervisor's log: {}",
                throws.len(),
                log_path.display()
            );
        }
        // Events first: a release in this batch starts what the truth, frames and estimates
        // after it belong to.
        while let Some(event) = events.receive()? {
            let outcome = ThrowOutcome::try_from(event.outcome)?;
            if outcome == ThrowOutcome::Released {
                let throw = throws
                    .iter()
                    .find(|t| t.index == event.throw_index)
                    .with_context(|| format!("the cell released throw {}", event.throw_index))?;
                let mut record =
                    ThrowRecord::new(throw.index, class, throw.passes_through_workspace());
                record.series = options.record_series.then(ThrowSeries::default);
                watched.push(Watched {
                    throw,
                    record,
                    release_nanos: event.stamp_nanos,
                    judged_nanos: None,
                    next_path_nanos: event.stamp_nanos,
                    swap: None,
                });
            } else if let Some(w) = watched
                .iter_mut()
                .find(|w| w.throw.index == event.throw_index)
            {
                w.judged_nanos = Some(event.stamp_nanos);
                w.record.judged(&event)?;
                let judged_s = w.since_release_s(event.stamp_nanos);
                if let Some(series) = &mut w.record.series {
                    series.judged_s = Some(judged_s);
                }
            }
        }
        while let Some(sample) = truth.receive()? {
            let stamp_nanos = sample.stamp_nanos;
            if let Some(w) = watched.iter_mut().find(|w| {
                w.covers(stamp_nanos, AFTER_OUTCOME_NANOS) && stamp_nanos >= w.next_path_nanos
            }) {
                w.next_path_nanos = stamp_nanos + PATH_EVERY_NANOS;
                let in_flight = w.covers(stamp_nanos, 0);
                let time_s = w.since_release_s(stamp_nanos);
                if let Some(series) = &mut w.record.series {
                    record_paths(series, &sample, time_s, grasp_offset_m, None, in_flight);
                }
            }
            if let Ok(sample) = SceneSample::from_truth(&sample) {
                ring.push(sample);
            }
        }
        listener.poll_with(profiler, |seen| match seen {
            Seen::Detection(detection) => {
                let Some(w) = watched
                    .iter_mut()
                    .find(|w| w.covers(detection.exposure_start_nanos, 0))
                else {
                    return;
                };
                let exposure = ring.window(
                    detection.exposure_start_nanos,
                    detection.exposure_end_nanos,
                    &mut window,
                );
                let in_view = exposure.is_ok() && ball_in_view(&camera, &window);
                w.record.count_frame(detection, in_view);
                if let Some(series) = &mut w.record.series
                    && exposure.is_ok()
                    && let Some(distance_m) = ball_distance_m(&window)
                {
                    let detect_s = detection.processing_nanos as f64 * 1e-9;
                    series
                        .detections
                        .push(DetectionTiming::of(detection, distance_m, detect_s));
                }
            }
            Seen::Estimate(estimate) => {
                // The controller takes it within a cycle of its publication.
                let received_nanos = estimate.trace.stage(Stage::Estimator).emitted_nanos;
                let Some(w) = watched.iter_mut().find(|w| w.covers(received_nanos, 0)) else {
                    return;
                };
                grade(
                    &mut w.record,
                    estimate,
                    received_nanos,
                    w.release_nanos,
                    &w.throw.trajectory,
                );
                if let Some(series) = &mut w.record.series
                    && estimate.has_catch_point()
                {
                    series.catch_points.push(CatchPointSample::of(
                        estimate,
                        received_nanos,
                        w.release_nanos,
                    ));
                }
            }
        })?;
        if let Some((implementation, after_s)) = options.swap_estimator {
            let now_nanos = monotonic_nanos();
            for w in watched.iter_mut().filter(|w| w.swap.is_none()) {
                let Some(first_nanos) = w.record.first_estimate_nanos() else {
                    continue;
                };
                if now_nanos >= first_nanos + (after_s * 1e9) as u64 {
                    w.record.estimator_swap_s = Some(w.since_release_s(now_nanos));
                    w.swap = Some(swap_estimator(&socket, implementation)?);
                }
            }
        }
        let judged = watched.iter().filter(|w| w.judged_nanos.is_some()).count();
        for w in watched
            .iter()
            .filter(|w| w.judged_nanos.is_some())
            .skip(done)
        {
            on_done(&w.record);
        }
        done = judged;
        // After the last judgement, the follow-through too.
        let last_judged = watched.last().and_then(|w| w.judged_nanos);
        if done == throws.len()
            && last_judged.is_some_and(|j| monotonic_nanos() >= j + AFTER_OUTCOME_NANOS)
        {
            break;
        }
        std::thread::sleep(Listener::POLL_PERIOD);
    }
    for w in &mut watched {
        if let Some(swap) = w.swap.take() {
            swap.join()
                .map_err(|_| anyhow::anyhow!("the swap's thread panicked"))?
                .with_context(|| {
                    format!("swapping the estimator during throw {}", w.throw.index)
                })?;
        }
    }
    supervisor.stop(&socket)?;
    Ok(watched
        .into_iter()
        .map(|mut w| {
            w.record.finish();
            w.record
        })
        .collect())
}

/// Asks the supervisor on `socket`, on a thread of its own, to swap the estimator to
/// `implementation`.
///
/// # Errors
/// The thread cannot be started.
fn swap_estimator(
    socket: &Path,
    implementation: Implementation,
) -> anyhow::Result<std::thread::JoinHandle<anyhow::Result<()>>> {
    let socket = socket.to_owned();
    let swap = Request::Swap {
        name: "estimator".to_owned(),
        implementation: implementation.name().to_owned(),
    };
    std::thread::Builder::new()
        .name("swap".into())
        .spawn(
            move || match request(&socket, &swap, Duration::from_secs(60))? {
                Response::Done { .. } => Ok(()),
                Response::Error { error } => bail!("the supervisor refused: {error}"),
                Response::Status { .. } => bail!("the supervisor answered a status"),
            },
        )
        .context("starting the swap's thread")
}

/// The launch file `text` with the given flags of the given processes set: each flag's value
/// replaced where the process has the flag, appended where not.
///
/// # Errors
/// Text that is not TOML, or that lacks a process named in `edits`.
pub fn fill_launch(text: &str, edits: &[(&str, Vec<(&str, String)>)]) -> anyhow::Result<String> {
    let mut table: toml::Table = text.parse().context("the launch file")?;
    let processes = table
        .get_mut("process")
        .and_then(toml::Value::as_array_mut)
        .context("the launch file has no [[process]]")?;
    for (name, flags) in edits {
        let process = processes
            .iter_mut()
            .filter_map(toml::Value::as_table_mut)
            .find(|p| p.get("name").and_then(toml::Value::as_str) == Some(name))
            .with_context(|| format!("the launch file has no process named {name:?}"))?;
        let args = process
            .entry("args")
            .or_insert_with(|| toml::Value::Array(Vec::new()))
            .as_array_mut()
            .with_context(|| format!("the args of process {name:?} are not a list"))?;
        for (flag, value) in flags {
            let at = args.iter().position(|a| a.as_str() == Some(flag));
            match at {
                Some(at) if at + 1 < args.len() => args[at + 1] = value.clone().into(),
                _ => {
                    args.truncate(at.unwrap_or(args.len()));
                    args.push((*flag).into());
                    args.push(value.clone().into());
                }
            }
        }
    }
    toml::to_string(&table).context("writing the filled-in launch file")
}

/// A UDP port free on the loopback interface now.
fn free_udp_port() -> anyhow::Result<u16> {
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").context("finding a free UDP port")?;
    Ok(socket.local_addr()?.port())
}

/// The supervisor of one series, as a child process.
struct Supervisor {
    child: Child,
}

impl Supervisor {
    /// Starts `monocatch-supervisor` (next to this executable) on `launch`.
    fn start(launch: &Path, domain: &str, socket: &Path, log: &Path) -> anyhow::Result<Self> {
        let exe = std::env::current_exe().context("finding monocatch's own executable")?;
        let binary = exe.with_file_name("monocatch-supervisor");
        if !binary.is_file() {
            bail!(
                "{} is missing: build the cell's binaries (cargo build --release) first",
                binary.display()
            );
        }
        let log_file = File::create(log).with_context(|| format!("creating {}", log.display()))?;
        let child = Command::new(&binary)
            .arg(launch)
            .args(["--domain", domain, "--socket"])
            .arg(socket)
            .stdin(Stdio::null())
            .stdout(log_file.try_clone()?)
            .stderr(log_file)
            .spawn()
            .with_context(|| format!("starting {}", binary.display()))?;
        Ok(Self { child })
    }

    /// SIGTERM: it stops its processes in order, as on Ctrl-C.
    fn terminate(&self) {
        let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
    }

    /// How it ended, if it has.
    fn exited(&mut self) -> anyhow::Result<Option<std::process::ExitStatus>> {
        self.child.try_wait().context("watching the supervisor")
    }

    /// Asks it to stop every process in order, and waits for it to end.
    fn stop(mut self, socket: &Path) -> anyhow::Result<()> {
        if let Err(error) = request(socket, &Request::Stop, Duration::from_secs(60)) {
            eprintln!("the supervisor did not take the stop request ({error}); terminating it");
            self.terminate();
        }
        let end = Instant::now() + Duration::from_secs(30);
        while self.exited()?.is_none() {
            if Instant::now() > end {
                self.child.kill().context("killing the supervisor")?;
                bail!("the supervisor did not stop within 30 s");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        Ok(())
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        // A series that failed must not leave the cell running.
        if matches!(self.child.try_wait(), Ok(None)) {
            self.terminate();
            let _ = self.child.wait();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cell_launch_file_is_filled_in_replacing_flags_it_has_and_adding_the_others() {
        let filled = fill_launch(
            CELL_LAUNCH,
            &[
                (
                    "world",
                    vec![
                        ("--controller", "127.0.0.1:9".to_owned()),
                        ("--class", "rolling".to_owned()),
                        ("--throws", "3".to_owned()),
                    ],
                ),
                ("estimator", vec![("--impl", "ekf".to_owned())]),
            ],
        )
        .expect("the cell's launch file");
        let table: toml::Table = filled.parse().expect("TOML");
        let args = |name: &str| -> Vec<String> {
            table["process"]
                .as_array()
                .expect("processes")
                .iter()
                .find(|p| p["name"].as_str() == Some(name))
                .expect("the process")["args"]
                .as_array()
                .expect("args")
                .iter()
                .map(|a| a.as_str().expect("a string").to_owned())
                .collect()
        };
        assert_eq!(
            args("world"),
            [
                "--controller",
                "127.0.0.1:9",
                "--c4g-policy",
                "tolerate:5",
                "--class",
                "rolling",
                "--initial-joints",
                "0,0.8207,-0.4717,0,-0.5605,0,0",
                "--throws",
                "3"
            ]
        );
        assert_eq!(args("estimator"), ["--impl", "ekf"]);
        assert_eq!(args("controller"), ["--listen", "127.0.0.1:11000"]);
        let error = fill_launch(CELL_LAUNCH, &[("camera", Vec::new())]).unwrap_err();
        assert!(error.to_string().contains("\"camera\""), "{error}");
    }
}
