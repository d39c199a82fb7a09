//! `monocatch profile`: the pipeline's latency, read from the [`Trace`] stamps every message
//! carries, for a running cell or a recording.
//!
//! Each stage stamps when it received its input and when it published its output, so from the
//! messages alone: each stage's processing time (received → published), the queueing delay in
//! front of it (the previous stage published → it received), and the end-to-end latency from the
//! end of a frame's exposure to the controller's first reply to the C4G that used the estimate
//! made from it. Sequence numbers show what was lost on the way. The stamps are CLOCK_MONOTONIC
//! of one machine, so a recording is profiled exactly as the live cell was.

use std::fmt;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;
use hdrhistogram::Histogram;
use recorder::payload::decode_message;
use recorder::{Recording, ServiceId};
use serde::Serialize;
use shared_types::bus::Bus;
use shared_types::messages::{BallEstimate, Detection, RobotState, Stage, Trace};
use shared_types::services::{DEFAULT_DOMAIN, DETECTIONS, ESTIMATES, ROBOT_STATE};
use supervisor::control::{Request, Response, default_socket_path, request};

/// Options of `monocatch profile`.
#[derive(Debug, Args)]
pub struct ProfileArgs {
    /// Profile this recording (a `monocatch-record` directory holding detections, estimates
    /// and robot states) instead of the running cell.
    #[arg(long)]
    recording: Option<PathBuf>,
    /// Bus domain of the running cell.
    #[arg(long, env = "MONOCATCH_DOMAIN", default_value = DEFAULT_DOMAIN)]
    domain: String,
    /// The supervisor's control socket, asked for each process's CPU use (default: the
    /// domain's).
    #[arg(long, env = "MONOCATCH_CTL_SOCKET")]
    socket: Option<PathBuf>,
    /// How long to listen to the running cell (s).
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Print the profile as JSON.
    #[arg(long)]
    json: bool,
}

/// Percentiles of a latency (µs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Latency {
    /// Median (µs).
    pub p50_us: f64,
    /// 99th percentile (µs).
    pub p99_us: f64,
    /// Largest (µs).
    pub max_us: f64,
}

impl Latency {
    /// The percentiles of a histogram of nanoseconds.
    pub fn of(histogram: &Histogram<u64>) -> Self {
        let us = |nanos: u64| nanos as f64 / 1e3;
        Self {
            p50_us: us(histogram.value_at_quantile(0.5)),
            p99_us: us(histogram.value_at_quantile(0.99)),
            max_us: us(histogram.max()),
        }
    }
}

/// Latencies of up to a minute, to three significant digits.
pub fn latency_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("constant bounds are valid")
}

/// A latency's percentiles and how many samples they rest on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Measured {
    /// Samples.
    pub samples: u64,
    /// Their percentiles.
    #[serde(flatten)]
    pub latency: Latency,
}

/// One stage's line of the profile.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageProfile {
    /// The stage, as the launch file names its process.
    pub stage: &'static str,
    /// From its input's arrival to its output's publication; the grabber's from the end of the
    /// exposure; the controller's runs from taking its inputs off the bus, when it makes a
    /// cycle's command a cycle ahead, to the reply that carries it, for every C4G cycle.
    pub processing: Option<Measured>,
    /// From the previous stage's publication to this stage's receipt; the controller's from the
    /// estimate's publication to the first C4G cycle that used it.
    pub queueing: Option<Measured>,
    /// Its mean share of one CPU (%) while the profile listened, from the supervisor; none for a
    /// recording.
    pub cpu_percent: Option<f64>,
}

/// What a service lost, from the sequence numbers of its messages.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SequenceCount {
    /// Messages seen.
    pub received: u64,
    /// Numbers skipped between consecutive messages: messages lost before they were seen.
    pub missing: u64,
    /// Times the numbers started over: a restarted publisher, or a second one during a swap.
    pub restarts: u64,
    #[serde(skip)]
    last: Option<u64>,
}

impl SequenceCount {
    fn see(&mut self, sequence: u64) {
        match self.last {
            Some(last) if sequence > last => self.missing += sequence - last - 1,
            Some(_) => self.restarts += 1,
            None => {}
        }
        self.last = Some(sequence);
        self.received += 1;
    }
}

/// One service's line of the losses.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ServiceCount {
    /// What the numbers count.
    pub service: &'static str,
    /// What was seen and lost.
    #[serde(flatten)]
    pub count: SequenceCount,
}

/// The latency profile of a pipeline.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Profile {
    /// Grabber, detector, estimator and controller, in pipeline order.
    pub stages: Vec<StageProfile>,
    /// From the end of a frame's exposure to the controller's first reply using the estimate
    /// made from it.
    pub end_to_end: Option<Measured>,
    /// Losses per service: frames (numbers of the frames detected), estimates, robot states.
    pub services: Vec<ServiceCount>,
    /// Mean CPU use (%) of the processes that are not pipeline stages (the simulated cell),
    /// from the supervisor.
    pub other_cpu_percent: Vec<(String, f64)>,
}

/// A stage's two histograms.
struct StageHistograms {
    processing: Histogram<u64>,
    queueing: Histogram<u64>,
}

impl StageHistograms {
    fn new() -> Self {
        Self {
            processing: latency_histogram(),
            queueing: latency_histogram(),
        }
    }
}

/// Collects the stamps of the messages it is given into a [`Profile`].
pub struct Profiler {
    stages: [StageHistograms; 4],
    end_to_end: Histogram<u64>,
    frames: SequenceCount,
    estimates: SequenceCount,
    robot_states: SequenceCount,
    /// When the estimate the controller used last was published, to tell a cycle that takes a
    /// new estimate from one that reuses it.
    last_estimate_emitted_nanos: u64,
    /// Each process's CPU samples: name, sum (%) and count.
    cpu_sums: Vec<(String, f64, u32)>,
}

impl Default for Profiler {
    fn default() -> Self {
        Self {
            stages: [(); 4].map(|()| StageHistograms::new()),
            end_to_end: latency_histogram(),
            frames: SequenceCount::default(),
            estimates: SequenceCount::default(),
            robot_states: SequenceCount::default(),
            last_estimate_emitted_nanos: 0,
            cpu_sums: Vec::new(),
        }
    }
}

/// From `from_nanos` to `to_nanos`, when both are stamped and in order.
fn span(from_nanos: u64, to_nanos: u64) -> Option<u64> {
    (from_nanos > 0 && to_nanos >= from_nanos).then(|| to_nanos - from_nanos)
}

fn record(histogram: &mut Histogram<u64>, nanos: Option<u64>) {
    if let Some(nanos) = nanos {
        histogram.saturating_record(nanos.max(1));
    }
}

impl Profiler {
    fn stage(&mut self, stage: Stage) -> &mut StageHistograms {
        &mut self.stages[stage as usize]
    }

    /// Records how the stage received its input from `previous` and how long it took.
    fn record_stage(&mut self, trace: &Trace, stage: Stage, previous_emitted_nanos: u64) {
        let stamps = trace.stage(stage);
        let histograms = self.stage(stage);
        record(
            &mut histograms.queueing,
            span(previous_emitted_nanos, stamps.received_nanos),
        );
        record(
            &mut histograms.processing,
            span(stamps.received_nanos, stamps.emitted_nanos),
        );
    }

    /// A detection: the frame's trip through the grabber and the detector.
    pub fn detection(&mut self, detection: &Detection) {
        let trace = &detection.trace;
        self.frames.see(detection.frame_sequence);
        let grabbed_nanos = trace.stage(Stage::Grabber).emitted_nanos;
        record(
            &mut self.stage(Stage::Grabber).processing,
            span(trace.exposure_end_nanos, grabbed_nanos),
        );
        self.record_stage(trace, Stage::Detector, grabbed_nanos);
    }

    /// An estimate: its measurement's trip through the estimator.
    pub fn estimate(&mut self, estimate: &BallEstimate) {
        self.estimates.see(estimate.sequence);
        let detected_nanos = estimate.trace.stage(Stage::Detector).emitted_nanos;
        self.record_stage(&estimate.trace, Stage::Estimator, detected_nanos);
    }

    /// A robot state: one C4G cycle of the controller, and the estimate it used.
    pub fn robot_state(&mut self, state: &RobotState) {
        let trace = &state.trace;
        self.robot_states.see(state.cycle);
        let controller = trace.stage(Stage::Controller);
        record(
            &mut self.stage(Stage::Controller).processing,
            span(controller.received_nanos, controller.emitted_nanos),
        );
        let estimated_nanos = trace.stage(Stage::Estimator).emitted_nanos;
        if estimated_nanos == 0 || estimated_nanos == self.last_estimate_emitted_nanos {
            return;
        }
        self.last_estimate_emitted_nanos = estimated_nanos;
        record(
            &mut self.stage(Stage::Controller).queueing,
            span(estimated_nanos, controller.received_nanos),
        );
        record(
            &mut self.end_to_end,
            span(trace.exposure_end_nanos, controller.emitted_nanos),
        );
    }

    /// Every publisher was started afresh (a new cell): their numbers start over without that
    /// counting as a restart.
    pub fn publishers_restarted(&mut self) {
        for count in [
            &mut self.frames,
            &mut self.estimates,
            &mut self.robot_states,
        ] {
            count.last = None;
        }
        self.last_estimate_emitted_nanos = 0;
    }

    /// One sample of each process's CPU use; the profile gives each one's mean.
    pub fn cpu_sample(&mut self, cpu_percent: &[(String, Option<f64>)]) {
        for (process, percent) in cpu_percent {
            let Some(percent) = percent else { continue };
            match self.cpu_sums.iter_mut().find(|(name, ..)| name == process) {
                Some((_, sum, count)) => {
                    *sum += percent;
                    *count += 1;
                }
                None => self.cpu_sums.push((process.clone(), *percent, 1)),
            }
        }
    }

    /// The profile so far.
    pub fn profile(&self) -> Profile {
        let cpu_percent: Vec<(String, f64)> = self
            .cpu_sums
            .iter()
            .map(|(name, sum, count)| (name.clone(), sum / f64::from(*count)))
            .collect();
        let measured = |histogram: &Histogram<u64>| {
            (!histogram.is_empty()).then(|| Measured {
                samples: histogram.len(),
                latency: Latency::of(histogram),
            })
        };
        let name = |stage: Stage| match stage {
            Stage::Grabber => "grabber",
            Stage::Detector => "detector",
            Stage::Estimator => "estimator",
            Stage::Controller => "controller",
        };
        let cpu_of = |process: &str| {
            cpu_percent
                .iter()
                .find(|(name, _)| name == process)
                .map(|(_, cpu)| *cpu)
        };
        Profile {
            stages: Stage::ALL
                .iter()
                .map(|&stage| {
                    let histograms = &self.stages[stage as usize];
                    StageProfile {
                        stage: name(stage),
                        processing: measured(&histograms.processing),
                        queueing: measured(&histograms.queueing),
                        cpu_percent: cpu_of(name(stage)),
                    }
                })
                .collect(),
            end_to_end: measured(&self.end_to_end),
            services: vec![
                ServiceCount {
                    service: "frames",
                    count: self.frames,
                },
                ServiceCount {
                    service: "estimates",
                    count: self.estimates,
                },
                ServiceCount {
                    service: "robot states",
                    count: self.robot_states,
                },
            ],
            other_cpu_percent: cpu_percent
                .iter()
                .filter(|(process, _)| !Stage::ALL.iter().any(|&s| name(s) == process))
                .cloned()
                .collect(),
        }
    }
}

impl fmt::Display for Profile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let cell = |m: &Option<Measured>| match m {
            Some(m) => format!(
                "{:>9.0} {:>9.0} {:>9.0} {:>7}",
                m.latency.p50_us, m.latency.p99_us, m.latency.max_us, m.samples
            ),
            None => format!("{:>9} {:>9} {:>9} {:>7}", "-", "-", "-", 0),
        };
        let cpu = |c: Option<f64>| c.map_or_else(|| "-".to_owned(), |c| format!("{c:.1}"));
        writeln!(
            f,
            "{:<11} {:^37} {:^37} {:>6}",
            "latency", "processing (µs)", "queueing before it (µs)", "CPU"
        )?;
        writeln!(
            f,
            "{:<11} {:>9} {:>9} {:>9} {:>7} {:>9} {:>9} {:>9} {:>7} {:>6}",
            "stage", "p50", "p99", "max", "n", "p50", "p99", "max", "n", "%"
        )?;
        for stage in &self.stages {
            writeln!(
                f,
                "{:<11} {} {} {:>6}",
                stage.stage,
                cell(&stage.processing),
                cell(&stage.queueing),
                cpu(stage.cpu_percent)
            )?;
        }
        writeln!(
            f,
            "{:<11} {}  (exposure end → the controller's first reply using the estimate)",
            "end to end",
            cell(&self.end_to_end)
        )?;
        for (process, cpu_percent) in &self.other_cpu_percent {
            writeln!(f, "{process:<11} CPU {cpu_percent:.1} %")?;
        }
        for service in &self.services {
            let c = service.count;
            writeln!(
                f,
                "{:<13} {} seen, {} missing from the sequence, {} restarts",
                service.service, c.received, c.missing, c.restarts
            )?;
        }
        Ok(())
    }
}

/// Each process's share of one CPU (%), by name, where known.
pub type CpuByProcess = Vec<(String, Option<f64>)>;

/// Each process's CPU use, from the supervisor on `socket`; empty when none answers.
pub fn supervisor_cpu(socket: &std::path::Path) -> CpuByProcess {
    match request(socket, &Request::Status, Duration::from_secs(5)) {
        Ok(Response::Status { processes }) => processes
            .into_iter()
            .map(|p| (p.name, p.cpu_percent))
            .collect(),
        _ => Vec::new(),
    }
}

/// Profiles the running cell or a recording and prints the profile.
///
/// # Errors
/// A recording that cannot be read, or a bus that cannot be joined.
pub fn run(args: &ProfileArgs) -> anyhow::Result<()> {
    let profile = match &args.recording {
        Some(dir) => profile_recording(dir)?,
        None => {
            if !(args.seconds.is_finite() && args.seconds > 0.0) {
                bail!("--seconds {} is not a positive duration", args.seconds);
            }
            let socket = args
                .socket
                .clone()
                .unwrap_or_else(|| default_socket_path(&args.domain));
            if supervisor_cpu(&socket).is_empty() {
                eprintln!(
                    "no supervisor answers on {}: CPU use unknown",
                    socket.display()
                );
            }
            let mut profiler = Profiler::default();
            let bus = Bus::open(&args.domain, "profile").context("joining the bus")?;
            let mut listener = Listener::open(&bus, &socket)?;
            let end = Instant::now() + Duration::from_secs_f64(args.seconds);
            while Instant::now() < end {
                listener.poll(&mut profiler)?;
                std::thread::sleep(Listener::POLL_PERIOD);
            }
            profiler.profile()
        }
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&profile)?);
    } else {
        print!("{profile}");
    }
    Ok(())
}

/// Subscriptions to the services a profile reads, deep enough to be polled every
/// [`Listener::POLL_PERIOD`] without losing a message.
pub struct Listener {
    /// The supervisor's control socket, asked for CPU use every [`Listener::CPU_PERIOD`].
    socket: PathBuf,
    next_cpu_sample: Instant,
    detections: shared_types::bus::Subscriber<Detection>,
    estimates: shared_types::bus::Subscriber<BallEstimate>,
    robot_states: shared_types::bus::Subscriber<RobotState>,
}

impl Listener {
    /// How often to poll: the robot state buffer holds 512 ms of cycles.
    pub const POLL_PERIOD: Duration = Duration::from_millis(20);
    /// How often to sample CPU use: the supervisor measures it over windows of about a second.
    pub const CPU_PERIOD: Duration = Duration::from_secs(1);

    /// Subscribes on `bus`, whose cell's supervisor answers on `socket`.
    ///
    /// # Errors
    /// A service cannot be subscribed to.
    pub fn open(bus: &Bus, socket: &std::path::Path) -> anyhow::Result<Self> {
        Ok(Self {
            socket: socket.to_owned(),
            next_cpu_sample: Instant::now() + Self::CPU_PERIOD,
            detections: bus
                .subscriber(&DETECTIONS, DETECTIONS.qos.subscriber_max_buffer)
                .context("subscribing to the detections")?,
            estimates: bus
                .subscriber(&ESTIMATES, ESTIMATES.qos.subscriber_max_buffer)
                .context("subscribing to the estimates")?,
            robot_states: bus
                .subscriber(&ROBOT_STATE, ROBOT_STATE.qos.subscriber_max_buffer)
                .context("subscribing to the robot state")?,
        })
    }

    /// Gives `profiler` everything that arrived since the last poll.
    ///
    /// # Errors
    /// A service cannot be read.
    pub fn poll(&mut self, profiler: &mut Profiler) -> anyhow::Result<()> {
        self.poll_with(profiler, |_| {})
    }

    /// [`poll`](Self::poll), showing each detection and estimate to `seen` too.
    ///
    /// # Errors
    /// A service cannot be read.
    pub fn poll_with(
        &mut self,
        profiler: &mut Profiler,
        mut seen: impl FnMut(Seen<'_>),
    ) -> anyhow::Result<()> {
        while let Some(detection) = self.detections.receive()? {
            profiler.detection(&detection);
            seen(Seen::Detection(&detection));
        }
        while let Some(estimate) = self.estimates.receive()? {
            profiler.estimate(&estimate);
            seen(Seen::Estimate(&estimate));
        }
        while let Some(state) = self.robot_states.receive()? {
            profiler.robot_state(&state);
        }
        if Instant::now() >= self.next_cpu_sample {
            self.next_cpu_sample += Self::CPU_PERIOD;
            profiler.cpu_sample(&supervisor_cpu(&self.socket));
        }
        Ok(())
    }
}

/// A message a [`Listener`] received.
pub enum Seen<'a> {
    /// From the detector.
    Detection(&'a Detection),
    /// From the estimator.
    Estimate(&'a BallEstimate),
}

/// The profile of a recording's detections, estimates and robot states.
///
/// # Errors
/// The recording cannot be opened, holds none of them, or holds a record of the wrong size.
pub fn profile_recording(dir: &std::path::Path) -> anyhow::Result<Profile> {
    let recording = Recording::open(dir).with_context(|| format!("{}", dir.display()))?;
    for tear in recording.tears() {
        eprintln!("{tear}");
    }
    let mut profiler = Profiler::default();
    let mut used = 0usize;
    for index in 0..recording.len() {
        let record = recording
            .record(index)
            .with_context(|| format!("record {index} of {}", dir.display()))?;
        let what = || format!("record {index} ({})", record.service.name());
        match record.service {
            ServiceId::Detections => {
                profiler.detection(&decode_message(record.payload).with_context(what)?)
            }
            ServiceId::Estimates => {
                profiler.estimate(&decode_message(record.payload).with_context(what)?)
            }
            ServiceId::RobotState => {
                profiler.robot_state(&decode_message(record.payload).with_context(what)?)
            }
            _ => continue,
        }
        used += 1;
    }
    if used == 0 {
        bail!(
            "{} holds no detections, estimates or robot states to profile",
            dir.display()
        );
    }
    Ok(profiler.profile())
}

#[cfg(test)]
mod tests {
    use recorder::payload::message_bytes;
    use shared_types::messages::CellEvent;

    use super::*;

    const MS: u64 = 1_000_000;

    /// The stamps of a frame exposed until `exposure_end_nanos` that each stage held for the
    /// given times: (queueing, processing) in ns, grabber processing only.
    fn trace(exposure_end_nanos: u64, grabber: u64, stages: [(u64, u64); 3]) -> Trace {
        let mut trace = Trace {
            exposure_end_nanos,
            ..Trace::default()
        };
        let mut now = exposure_end_nanos + grabber;
        trace.mark_emitted(Stage::Grabber, now);
        for (stage, (queueing, processing)) in
            [Stage::Detector, Stage::Estimator, Stage::Controller]
                .into_iter()
                .zip(stages)
        {
            now += queueing;
            trace.mark_received(stage, now);
            now += processing;
            trace.mark_emitted(stage, now);
        }
        trace
    }

    /// A message of the pipeline.
    enum Sample {
        Detection(Box<Detection>),
        Estimate(Box<BallEstimate>),
        RobotState(Box<RobotState>),
    }

    impl Sample {
        fn feed(&self, profiler: &mut Profiler) {
            match self {
                Sample::Detection(m) => profiler.detection(m),
                Sample::Estimate(m) => profiler.estimate(m),
                Sample::RobotState(m) => profiler.robot_state(m),
            }
        }
    }

    /// Ten frames whose every stage takes the same known times: the detector queues 0.1 ms
    /// and works 2 ms, the estimator 0.2 and 3 ms, the controller's cycle comes 1 ms after the
    /// estimate and takes 0.05 ms; the grabber publishes 0.5 ms after the exposure.
    fn samples() -> Vec<Sample> {
        let stages = [(MS / 10, 2 * MS), (MS / 5, 3 * MS), (MS, MS / 20)];
        let mut samples = Vec::new();
        for frame in 0..10u64 {
            let trace = trace(1_000 * MS + frame * 7 * MS, MS / 2, stages);
            samples.push(Sample::Detection(Box::new(Detection {
                frame_sequence: frame,
                trace,
                ..Detection::default()
            })));
            samples.push(Sample::Estimate(Box::new(BallEstimate {
                sequence: frame,
                trace,
                ..BallEstimate::default()
            })));
            // Three cycles use the estimate; only the first counts for its latency, every one
            // for the controller's compute time.
            for repeat in 0..3 {
                let mut state_trace = trace;
                let cycle = trace.stage(Stage::Controller);
                state_trace
                    .mark_received(Stage::Controller, cycle.received_nanos + repeat * 2 * MS);
                state_trace.mark_emitted(Stage::Controller, cycle.emitted_nanos + repeat * 2 * MS);
                samples.push(Sample::RobotState(Box::new(RobotState {
                    cycle: frame * 3 + repeat,
                    trace: state_trace,
                    ..RobotState::default()
                })));
            }
        }
        samples
    }

    /// A recording in a fresh directory named after `test`.
    fn new_recording(test: &str) -> (std::path::PathBuf, recorder::Writer) {
        let dir = std::env::temp_dir().join(format!("{test}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let writer =
            recorder::Writer::create(&dir, recorder::WriterOptions::default()).expect("a writer");
        (dir, writer)
    }

    fn append_cell_event(writer: &mut recorder::Writer) {
        writer
            .append(
                ServiceId::CellEvents,
                5_000,
                &[message_bytes(&CellEvent::default())],
            )
            .expect("a record");
    }

    #[test]
    fn a_recording_is_profiled_as_its_messages_were_live() {
        let (dir, mut writer) = new_recording("profile-recording");
        let mut live = Profiler::default();
        for (k, sample) in samples().iter().enumerate() {
            sample.feed(&mut live);
            let (service, bytes) = match sample {
                Sample::Detection(m) => (ServiceId::Detections, message_bytes(&**m)),
                Sample::Estimate(m) => (ServiceId::Estimates, message_bytes(&**m)),
                Sample::RobotState(m) => (ServiceId::RobotState, message_bytes(&**m)),
            };
            writer
                .append(service, 1_000 + k as u64, &[bytes])
                .expect("a record");
        }
        // Records of services a profile does not read are passed over.
        append_cell_event(&mut writer);
        writer.finish().expect("the recording");
        let recorded = profile_recording(&dir).expect("a profile");
        assert_eq!(recorded, live.profile());
        std::fs::remove_dir_all(&dir).expect("removing the recording");
    }

    #[test]
    fn a_recording_without_stamped_messages_is_refused_by_name() {
        let (dir, mut writer) = new_recording("profile-empty");
        append_cell_event(&mut writer);
        writer.finish().expect("the recording");
        let error = profile_recording(&dir).unwrap_err().to_string();
        assert!(
            error.contains("no detections, estimates or robot states"),
            "{error}"
        );
        std::fs::remove_dir_all(&dir).expect("removing the recording");
    }

    fn close(measured: Option<Measured>, expected_us: f64) {
        let measured = measured.expect("samples");
        for value in [
            measured.latency.p50_us,
            measured.latency.p99_us,
            measured.latency.max_us,
        ] {
            assert!(
                (value - expected_us).abs() <= expected_us * 1e-3,
                "{value} µs, expected {expected_us}"
            );
        }
    }

    #[test]
    fn each_stage_and_the_whole_trip_are_timed_from_the_stamps() {
        let mut profiler = Profiler::default();
        for sample in samples() {
            sample.feed(&mut profiler);
        }
        profiler.cpu_sample(&[
            ("detector".to_owned(), Some(70.0)),
            ("world".to_owned(), None),
        ]);
        profiler.cpu_sample(&[("detector".to_owned(), Some(90.0))]);
        let profile = profiler.profile();
        let [grabber, detector, estimator, controller] = &profile.stages[..] else {
            panic!("four stages: {profile:?}");
        };
        close(grabber.processing, 500.0);
        assert_eq!(grabber.queueing, None);
        close(detector.queueing, 100.0);
        close(detector.processing, 2_000.0);
        close(estimator.queueing, 200.0);
        close(estimator.processing, 3_000.0);
        close(controller.queueing, 1_000.0);
        close(controller.processing, 50.0);
        assert_eq!(controller.processing.map(|m| m.samples), Some(30));
        assert_eq!(controller.queueing.map(|m| m.samples), Some(10));
        close(
            profile.end_to_end,
            500.0 + 100.0 + 2_000.0 + 200.0 + 3_000.0 + 1_000.0 + 50.0,
        );
        assert_eq!(detector.cpu_percent, Some(80.0));
        assert_eq!(grabber.cpu_percent, None);
        for service in &profile.services {
            assert_eq!((service.count.missing, service.count.restarts), (0, 0));
        }
    }

    #[test]
    fn gaps_and_restarts_of_the_numbers_are_counted() {
        let mut count = SequenceCount::default();
        for sequence in [0, 1, 2, 5, 6, 0, 1, 9] {
            count.see(sequence);
        }
        assert_eq!(
            (count.received, count.missing, count.restarts),
            (8, 2 + 7, 1)
        );
    }

    #[test]
    fn missing_stamps_are_left_out_rather_than_counted_as_zero_or_huge() {
        let mut profiler = Profiler::default();
        // A frame from a source that stamps nothing, and a cycle before any estimate.
        profiler.detection(&Detection::default());
        profiler.robot_state(&RobotState::default());
        let profile = profiler.profile();
        assert!(profile.end_to_end.is_none());
        for stage in &profile.stages {
            assert!(stage.queueing.is_none(), "{stage:?}");
        }
        assert!(profile.stages[0].processing.is_none());
    }
}
