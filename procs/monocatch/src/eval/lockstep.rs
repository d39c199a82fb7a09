//! One throw in lockstep: the simulated cell, the camera, the detector, the estimator and the
//! controller stepped on one virtual clock in one thread, each through the library code its
//! process runs, and packets, frames and messages handed over in memory with the latencies of
//! the real pipeline.
//!
//! The order of one throw: the C4G handshake and a settling time with no ball, the release, then
//! every 2 ms C4G cycle (packet → controller session → reply) and every camera frame (exposure,
//! read-out, detection, estimation) until the cell's gripper has judged the throw and the arm has
//! had time to come to rest. Only the cell's judgement decides the outcome; ground truth is read
//! only to grade the estimates afterwards.

use std::collections::VecDeque;
use std::time::Instant;

use anyhow::Context;
use controller::{C4gSession, Command, Controller, ControllerConfig, SessionEvent};
use detector::DetectorConfig;
use detector::frames::FrameDetector;
use estimator::paper::MEASUREMENT_CAPACITY;
use estimator::stream::{ProcessConfig, Tracker};
use estimator::trajectory::{Implementation, TrajectoryEstimator};
use grabber::render::{FrameRequest, Renderer, Scene, SceneSample};
use grabber::sim::TruthRing;
use nalgebra::{Point3, Quaternion, Unit, UnitQuaternion, Vector3};
use shared_types::c4g::INIT_PACKET_LEN;
use shared_types::camera::CameraIntrinsics;
use shared_types::kinematics::{ClikOptions, ClikTarget, JointVector, SmartSixOnTrack};
use shared_types::messages::{
    BallEstimate, BallMeasurement, BallPhase, CellEvent, CellTruth, Detection, FrameHeader,
    GripperAction, MotionClass, PixelFormat, RobotState, Stage, ThrowOutcome, Trace,
};
use world::cell::{Cell, CellConfig};
use world::{Scenario, ThrowClass};

/// C4G cycle (ns).
const CYCLE_NANOS: u64 = 2_000_000;
/// The virtual clock's origin: any value works; a large one keeps stamps positive.
const START_NANOS: u64 = 1_000_000_000;
/// C4G cycles between two samples of a throw's paths: 10 ms resolves a bounce to a few cm.
const SERIES_EVERY_CYCLES: u64 = 5;
/// Time between two samples of a throw's paths (ns).
pub(super) const PATH_EVERY_NANOS: u64 = SERIES_EVERY_CYCLES * CYCLE_NANOS;
/// How long a throw is followed after the gripper's judgement (ns): the follow-through and rest.
pub(super) const AFTER_OUTCOME_NANOS: u64 = 600_000_000;
/// Time step of the predicted path of [`ThrowSeries`] (s).
const PREDICTION_STEP_S: f64 = 0.005;
/// Robot states a replacement estimator finds on the bus when it takes over: 32 ms, more than
/// the frames in flight need.
const RECENT_STATES: usize = 16;

/// How the pipeline is modelled around the libraries.
#[derive(Debug, Clone)]
pub struct LockstepConfig {
    /// The estimator implementation.
    pub implementation: Implementation,
    /// The estimator's configuration.
    pub estimator: ProcessConfig,
    /// The controller's configuration.
    pub controller: ControllerConfig,
    /// The detector's configuration.
    pub detector: DetectorConfig,
    /// The camera.
    pub camera: CameraIntrinsics,
    /// The rendered scene.
    pub scene: Scene,
    /// From the end of a frame's read-out to its detection being published (ns).
    pub detection_latency_nanos: u64,
    /// From a detection to the estimate it leads to (ns).
    pub estimation_latency_nanos: u64,
    /// From the start of the C4G exchange to the release (ns): handshake and settling.
    pub settle_nanos: u64,
    /// How long the run goes on after the gripper's judgement (ns): follow-through and rest.
    pub after_outcome_nanos: u64,
    /// Whether each record carries its [`ThrowSeries`] (for a report): some 50 kB a throw.
    pub record_series: bool,
    /// Swap the estimator for a new instance of this implementation this long (s) after each
    /// throw's first estimate reached the controller, as the estimator process's replacement
    /// does in a hot swap: it takes the recent robot states and rebuilds the throw from the
    /// measurement history ([`Tracker::adopt`]). Here it takes over at once; in real time its
    /// start-up takes a few hundred milliseconds, during which the old instance goes on.
    pub swap_estimator: Option<(Implementation, f64)>,
}

impl LockstepConfig {
    /// The defaults of the pipeline with `implementation`: latencies as measured on the processes
    /// (detection well under 1 ms, one estimator update under 1 ms).
    pub fn new(implementation: Implementation) -> Self {
        Self {
            implementation,
            estimator: ProcessConfig::default(),
            controller: ControllerConfig::default(),
            detector: DetectorConfig::default(),
            camera: CameraIntrinsics::default(),
            scene: Scene::default(),
            detection_latency_nanos: 1_000_000,
            estimation_latency_nanos: 1_000_000,
            settle_nanos: 400_000_000,
            after_outcome_nanos: AFTER_OUTCOME_NANOS,
            record_series: false,
            swap_estimator: None,
        }
    }
}

/// One estimate as the controller received it, graded against ground truth.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct EstimateGrade {
    /// When it was received (s after the release).
    pub received_s: f64,
    /// Seconds from receipt to the estimated catch time.
    pub time_to_catch_s: f64,
    /// Distance from the estimated catch point to the true ball at the estimated catch time (m).
    pub catch_point_error_m: f64,
    /// Whether it was final.
    pub is_final: bool,
}

/// The record of one throw.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ThrowRecord {
    /// Index of the throw in the scenario.
    pub index: u64,
    /// The kind of throw the cell made.
    pub class: &'static str,
    /// The cell's judgement.
    pub outcome: &'static str,
    /// Whether the ball's path enters the reachable workspace.
    pub reachable: bool,
    /// The ball relative to the grasp centre when the fingers closed (m), if they did.
    pub ball_in_gripper_m: Option<[f64; 3]>,
    /// The ball's speed relative to the gripper then (m/s).
    pub relative_speed_mps: Option<f64>,
    /// The class the estimator recognised, from its last estimate.
    pub estimated_class: Option<&'static str>,
    /// Catch point error of the final estimate (m): see [`EstimateGrade`].
    pub final_catch_point_error_m: Option<f64>,
    /// Measurements used and rejected in the last estimate.
    pub measurements_used: u32,
    /// Measurements left out as outliers in the last estimate (paper V-C).
    pub measurements_rejected: u32,
    /// Frames taken from release to the judgement, and those with a ball detected.
    pub frames: u32,
    /// Frames with a ball detected.
    pub frames_with_ball: u32,
    /// Frames after the release with the whole ball in the image (ground truth, at the
    /// exposure's middle), before the judgement.
    pub frames_in_view: u32,
    /// Every estimate the controller received, graded.
    pub estimates: Vec<EstimateGrade>,
    /// The longest time between two estimates received (s): how long the controller went
    /// without a new one once they came.
    pub longest_estimate_gap_s: Option<f64>,
    /// When, after the release, the estimator was swapped for another instance (s): campaigns
    /// with `--swap-estimator` only.
    pub estimator_swap_s: Option<f64>,
    /// Frames with the ball detected, from the first estimate's frame to the judgement (or to
    /// a final estimate, after which the estimator rests), that no estimate was received for:
    /// the estimates the controller missed, across a swap for instance. Set by
    /// [`ThrowRecord::finish`].
    pub frames_without_estimate: u32,
    /// The exposure ends of the frames with the ball detected, and of the frames estimated.
    #[serde(skip)]
    ball_frames: Vec<u64>,
    #[serde(skip)]
    estimated_frames: Vec<u64>,
    /// The exposure end of the frame of the first final estimate.
    #[serde(skip)]
    final_frame: Option<u64>,
    /// When the first and the latest estimate were received (ns).
    #[serde(skip)]
    first_estimate_nanos: Option<u64>,
    #[serde(skip)]
    last_estimate_nanos: Option<u64>,
    /// Every time the C4G left open mode (a safety stop): seconds after release, and why. Known
    /// in lockstep, where the campaign holds the emulator; none in real time, where the C4G
    /// tells only the robot controller.
    pub drive_offs: Option<Vec<(f64, String)>>,
    /// The throw's paths and detection times, when [`LockstepConfig::record_series`] asks for
    /// them. Not serialised: its wall-clock times differ from run to run, and the JSON stays the
    /// same for the same campaign.
    #[serde(skip)]
    pub series: Option<ThrowSeries>,
}

impl ThrowRecord {
    /// The record of throw `index` before anything is seen of it.
    pub fn new(index: u64, class: ThrowClass, reachable: bool) -> Self {
        Self {
            index,
            class: class.name(),
            outcome: outcome_name(ThrowOutcome::NeverClosed),
            reachable,
            ball_in_gripper_m: None,
            relative_speed_mps: None,
            estimated_class: None,
            final_catch_point_error_m: None,
            measurements_used: 0,
            measurements_rejected: 0,
            frames: 0,
            frames_with_ball: 0,
            frames_in_view: 0,
            estimates: Vec::new(),
            longest_estimate_gap_s: None,
            estimator_swap_s: None,
            frames_without_estimate: 0,
            ball_frames: Vec::new(),
            estimated_frames: Vec::new(),
            final_frame: None,
            first_estimate_nanos: None,
            last_estimate_nanos: None,
            drive_offs: None,
            series: None,
        }
    }

    /// Counts a frame taken between the release and the judgement, with the whole ball in the
    /// image or not.
    pub fn count_frame(&mut self, detection: &Detection, ball_in_view: bool) {
        self.frames += 1;
        self.frames_with_ball += u32::from(detection.circle_count > 0);
        self.frames_in_view += u32::from(ball_in_view);
        if detection.circle_count > 0 {
            self.ball_frames.push(detection.exposure_end_nanos);
        }
    }

    /// Counts [`frames_without_estimate`](Self::frames_without_estimate), once every frame and
    /// estimate of the throw is in.
    pub fn finish(&mut self) {
        self.estimated_frames.sort_unstable();
        let Some(&first) = self.estimated_frames.first() else {
            return;
        };
        let last = self.final_frame.unwrap_or(u64::MAX);
        let missed = self
            .ball_frames
            .iter()
            .filter(|f| (first..=last).contains(*f))
            .filter(|f| self.estimated_frames.binary_search(f).is_err())
            .count();
        self.frames_without_estimate = missed as u32;
    }

    /// When the first estimate was received (ns), if one was.
    pub fn first_estimate_nanos(&self) -> Option<u64> {
        self.first_estimate_nanos
    }

    /// Takes the cell's judgement: the outcome, and where the ball was when the fingers closed.
    ///
    /// # Errors
    /// An outcome code the cell does not have.
    pub fn judged(&mut self, event: &CellEvent) -> anyhow::Result<()> {
        let outcome = ThrowOutcome::try_from(event.outcome)?;
        self.outcome = outcome_name(outcome);
        if matches!(
            outcome,
            ThrowOutcome::Caught
                | ThrowOutcome::ClosedEarly
                | ThrowOutcome::ClosedLate
                | ThrowOutcome::OutsideVolume
                | ThrowOutcome::TooFast
        ) {
            self.ball_in_gripper_m = Some(event.ball_in_gripper_m);
            self.relative_speed_mps = Some(event.relative_speed_mps);
        }
        Ok(())
    }
}

/// A point of a path at a time after the release.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedPoint {
    /// Seconds after the release.
    pub time_s: f64,
    /// World frame (m).
    pub position_in_world_m: [f64; 3],
}

/// One estimate's catch point as the controller received it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CatchPointSample {
    /// When the controller received it (s after release).
    pub received_s: f64,
    /// The estimated catch time (s after release).
    pub catch_time_s: f64,
    /// The catch point, world frame (m).
    pub catch_point_in_world_m: [f64; 3],
    /// Measurements the estimate rests on.
    pub measurements_used: u32,
    /// Whether it was final.
    pub is_final: bool,
}

/// One frame's detection with the ball in the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectionTiming {
    /// From the camera to the ball's centre at the middle of the exposure (m, ground truth).
    pub distance_m: f64,
    /// Time the detector took on the frame (s): in lockstep the wall time of the library call,
    /// in real time the detector process's own processing time.
    pub detect_wall_s: f64,
    /// Whether the whole frame was searched (no track, or the window lost the ball).
    pub full_frame: bool,
    /// Whether a ball was found.
    pub found: bool,
}

impl DetectionTiming {
    /// The timing of `detection`, which took `detect_s`, with the ball `distance_m` away.
    pub fn of(detection: &Detection, distance_m: f64, detect_s: f64) -> Self {
        Self {
            distance_m,
            detect_wall_s: detect_s,
            full_frame: detection.search_kind
                == shared_types::messages::SearchKind::FullFrame as u32,
            found: detection.circle_count > 0,
        }
    }
}

impl CatchPointSample {
    /// The catch point of `estimate`, received at `received_nanos`, of a throw released at
    /// `release_nanos`.
    pub fn of(estimate: &BallEstimate, received_nanos: u64, release_nanos: u64) -> Self {
        Self {
            received_s: seconds_after(release_nanos, received_nanos),
            catch_time_s: seconds_after(release_nanos, estimate.catch_time_nanos),
            catch_point_in_world_m: estimate.catch_point_in_world_m,
            measurements_used: estimate.measurements_used,
            is_final: estimate.is_final(),
        }
    }
}

/// What a report draws of one throw, beyond its record.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ThrowSeries {
    /// When the cell judged the throw (s after release), if it did.
    pub judged_s: Option<f64>,
    /// The ball's radius (m).
    pub ball_radius_m: f64,
    /// The true ball centre, from the release to the judgement.
    pub ball_in_world: Vec<TimedPoint>,
    /// The true grasp centre (between the fingers), from the release to the end of the run.
    pub grasp_centre_in_world: Vec<TimedPoint>,
    /// The true camera origin, over the same times.
    pub camera_in_world: Vec<TimedPoint>,
    /// The camera origin the controller aimed for in each cycle (its desired position `p_c,d`);
    /// the controller exposes no more of its plan.
    pub planned_camera_in_world: Vec<TimedPoint>,
    /// Every estimate's catch point, in the order received.
    pub catch_points: Vec<CatchPointSample>,
    /// The ball the estimator predicts at its first final estimate (in its last state when
    /// none was final), from its `t₀` to the last true ball sample.
    pub predicted_ball_in_world: Vec<TimedPoint>,
    /// Every frame exposed from the release to the judgement with the ball in front of the
    /// camera.
    pub detections: Vec<DetectionTiming>,
}

impl ThrowSeries {
    /// The catch point of the first final estimate, or of the last estimate when none was final.
    pub fn final_catch_point(&self) -> Option<&CatchPointSample> {
        self.catch_points
            .iter()
            .find(|c| c.is_final)
            .or(self.catch_points.last())
    }
}

/// The name of an outcome, as in the records.
pub fn outcome_name(outcome: ThrowOutcome) -> &'static str {
    match outcome {
        ThrowOutcome::Released => "released",
        ThrowOutcome::Caught => "caught",
        ThrowOutcome::OutOfReach => "out of reach",
        ThrowOutcome::ClosedEarly => "closed early",
        ThrowOutcome::ClosedLate => "closed late",
        ThrowOutcome::OutsideVolume => "outside the capture volume",
        ThrowOutcome::KnockedAway => "knocked away",
        ThrowOutcome::TooFast => "too fast",
        ThrowOutcome::NeverClosed => "never closed",
    }
}

/// Runs throw `index` of `scenario` in lockstep.
///
/// # Errors
/// When a stage cannot be built, or the cell refuses a step: the message names it.
pub fn run_throw(
    scenario: &Scenario,
    index: u64,
    config: &LockstepConfig,
) -> anyhow::Result<ThrowRecord> {
    let robot = SmartSixOnTrack::default();
    let class = world::ThrowGenerator::new(scenario.clone())
        .context("the scenario")?
        .throw(index)
        .with_context(|| format!("throw {index}"))?
        .class;
    let mut cell_config = CellConfig {
        start_nanos: START_NANOS,
        ..CellConfig::default()
    };
    let ready_joints = watch_pose(&robot, scenario, class, &cell_config.arm.initial_joints)?;
    let grasp_offset_m = cell_config.gripper.grasp_offset_m;
    cell_config.arm.initial_joints = ready_joints;
    let mut controller_config = config.controller;
    controller_config.ready_joints = Some(ready_joints.into());
    let mut cell = Cell::new(scenario.clone(), cell_config).context("building the cell")?;
    let release_nanos = START_NANOS + config.settle_nanos;
    let since_release_s = |nanos: u64| seconds_after(release_nanos, nanos);
    cell.begin_throw(index, release_nanos)
        .with_context(|| format!("throw {index}"))?;
    let (throw, _) = cell.current_throw().context("the throw just begun")?;
    let (reachable, trajectory) = (throw.passes_through_workspace(), throw.trajectory.clone());

    let camera = config.camera;
    let mut session = C4gSession::new();
    let mut controller = Controller::new(controller_config, robot.clone(), camera)
        .context("building the controller")?;
    let mut tracker =
        Tracker::new(config.implementation, &config.estimator).context("building the estimator")?;
    let mut detector =
        FrameDetector::new(config.detector.clone()).context("building the detector")?;
    let mut renderer =
        Renderer::new(camera, config.scene.clone()).context("building the renderer")?;

    let frame_period = camera.frame_period_nanos();
    let exposure_nanos = (camera.exposure_secs * 1e9).round() as u64;
    let readout_nanos = (scenario.camera.readout_latency_s * 1e9).round() as u64;
    let (width, height) = (camera.width_px, camera.height_px);
    let mut pixels = vec![0u8; camera.frame_bytes()];
    let mut ring = TruthRing::with_capacity(256);
    ring.push(SceneSample::from_truth(cell.truth()).context("the cell's first truth")?);
    let mut window = Vec::with_capacity(64);
    let mut packet = vec![0u8; INIT_PACKET_LEN.max(2048)];
    let mut reply = vec![0u8; INIT_PACKET_LEN.max(2048)];
    // Messages on their way to the next stage, with the time they arrive; each stage's latency
    // is constant, so each queue stays in time order.
    let mut detections_in_flight: VecDeque<(u64, Detection)> = VecDeque::new();
    let mut estimates_in_flight: VecDeque<(u64, BallEstimate)> = VecDeque::new();
    // What a replacement estimator finds on the bus, kept while a swap is to come: the
    // measurement history, and the robot states of the last cycles.
    let mut history: Vec<BallMeasurement> = Vec::with_capacity(MEASUREMENT_CAPACITY);
    let mut recent_states: VecDeque<RobotState> = VecDeque::with_capacity(RECENT_STATES);
    let mut swap_pending = config.swap_estimator;

    let mut next_cycle = START_NANOS;
    let mut cycle_count = 0u64;
    let mut next_frame_start = START_NANOS;
    let mut frame_sequence = 0u64;
    let mut latest_estimate: Option<BallEstimate> = None;
    let mut latest_detection: Option<Detection> = None;
    // As the controller process does, each cycle's command is made right after the previous
    // reply, from the bus as it was then; kept with its estimate's trace.
    let mut next_command: Option<(Command, Trace)> = None;
    let mut gripper = GripperAction::Open;
    let mut judged: Option<CellEvent> = None;
    let mut end_nanos =
        release_nanos + (scenario.duration_s * 1e9) as u64 + config.after_outcome_nanos;
    let mut record = ThrowRecord::new(index, class, reachable);
    let mut series = config.record_series.then(ThrowSeries::default);
    // The estimator as it was at its first final estimate, whose path the report draws.
    let mut at_final: Option<Box<dyn TrajectoryEstimator>> = None;

    loop {
        let frame_ready = next_frame_start + exposure_nanos + readout_nanos;
        let now = [
            next_cycle,
            frame_ready,
            detections_in_flight
                .front()
                .map_or(u64::MAX, |(due, _)| *due),
            estimates_in_flight
                .front()
                .map_or(u64::MAX, |(due, _)| *due),
        ]
        .into_iter()
        .min()
        .unwrap_or(next_cycle);
        if now >= end_nanos {
            break;
        }
        let mut truth_error = None;
        cell.advance_to_with(now, |truth| match SceneSample::from_truth(truth) {
            Ok(sample) => ring.push(sample),
            Err(error) => truth_error = Some(error),
        })
        .context("advancing the cell")?;
        if let Some(error) = truth_error {
            anyhow::bail!("the cell's truth cannot be rendered: {error}");
        }
        for event in cell.drain_events() {
            let outcome = ThrowOutcome::try_from(event.outcome)?;
            if outcome != ThrowOutcome::Released && judged.is_none() {
                judged = Some(event);
                end_nanos = end_nanos.min(now + config.after_outcome_nanos);
            }
        }

        if now == next_cycle {
            next_cycle += CYCLE_NANOS;
            let len = cell
                .c4g_packet(now, &mut packet)
                .context("the C4G packet")?;
            let reply_len = match session
                .receive(&packet[..len], &mut reply)
                .context("the controller's C4G session")?
            {
                SessionEvent::Answered { reply_len } => reply_len,
                // As the controller process does: a drive-off voids the planned motion.
                SessionEvent::Restarted { reply_len } => {
                    controller = Controller::new(controller_config, robot.clone(), camera)
                        .context("rebuilding the controller")?;
                    next_command = None;
                    reply_len
                }
                SessionEvent::Cycle { measured, .. } => {
                    let make = |controller: &mut Controller, for_nanos| {
                        let command = controller.step(
                            for_nanos,
                            &measured,
                            latest_estimate.as_ref(),
                            latest_detection.as_ref(),
                        );
                        let mut trace = latest_estimate.map(|e| e.trace).unwrap_or_default();
                        trace.mark_received(Stage::Controller, now);
                        (command, trace)
                    };
                    let (command, mut trace) = match next_command.take() {
                        Some(made) => made,
                        None => make(&mut controller, now),
                    };
                    if let Some(series) = series.as_mut()
                        && now >= release_nanos
                        && cycle_count.is_multiple_of(SERIES_EVERY_CYCLES)
                    {
                        record_paths(
                            series,
                            cell.truth(),
                            since_release_s(now),
                            grasp_offset_m,
                            Some(command.desired_camera_position),
                            judged.is_none(),
                        );
                    }
                    if command.gripper != gripper {
                        gripper = command.gripper;
                        cell.command_gripper(gripper, now)
                            .context("commanding the gripper")?;
                    }
                    trace.mark_emitted(Stage::Controller, now);
                    let state = measured.robot_state(&robot, cycle_count, now, trace);
                    cycle_count += 1;
                    // A state the estimator cannot use is its problem, as on the bus.
                    let _ = tracker.robot_state(&state);
                    if swap_pending.is_some() {
                        if recent_states.len() == RECENT_STATES {
                            recent_states.pop_front();
                        }
                        recent_states.push_back(state);
                    }
                    if let (Some((implementation, after_s)), Some(first_nanos)) =
                        (swap_pending, record.first_estimate_nanos())
                        && seconds_after(first_nanos, now) >= after_s
                    {
                        swap_pending = None;
                        let mut replacement = Tracker::new(implementation, &config.estimator)
                            .context("building the replacement estimator")?;
                        for state in &recent_states {
                            let _ = replacement.robot_state(state);
                        }
                        let adopted = replacement
                            .adopt(&history, now)
                            .context("the replacement estimator's adoption")?;
                        if let Some(mut estimate) = adopted {
                            let at = now + config.estimation_latency_nanos;
                            estimate.trace.mark_emitted(Stage::Estimator, at);
                            estimates_in_flight.push_back((at, estimate));
                        }
                        tracker = replacement;
                        record.estimator_swap_s = Some(since_release_s(now));
                    }
                    let reply_len = session
                        .reply(Some(&command.joints), &mut reply)
                        .context("the controller's reply")?;
                    next_command = Some(make(&mut controller, now + CYCLE_NANOS));
                    reply_len
                }
            };
            // A refused reply is counted by the emulator, which drives off if it must.
            let _ = cell.c4g_reply(&reply[..reply_len], now);
        }

        if now == frame_ready {
            let request = FrameRequest {
                sequence: frame_sequence,
                exposure_start_nanos: next_frame_start,
                exposure_end_nanos: next_frame_start + exposure_nanos,
            };
            next_frame_start += frame_period;
            frame_sequence += 1;
            ring.window(
                request.exposure_start_nanos,
                request.exposure_end_nanos,
                &mut window,
            )
            .context("the truth of an exposure")?;
            renderer
                .render(&request, &window, width as usize, &mut pixels)
                .context("rendering a frame")?;
            let mut trace = shared_types::messages::Trace {
                exposure_end_nanos: request.exposure_end_nanos,
                ..Default::default()
            };
            trace.mark_emitted(Stage::Grabber, now);
            trace.mark_received(Stage::Detector, now);
            let header = FrameHeader {
                sequence: request.sequence,
                exposure_start_nanos: request.exposure_start_nanos,
                exposure_end_nanos: request.exposure_end_nanos,
                source_start_nanos: START_NANOS,
                width,
                height,
                stride_bytes: width,
                pixel_format: PixelFormat::Mono8 as u32,
                trace,
                ..FrameHeader::default()
            };
            let mut detection = Detection {
                frame_sequence: header.sequence,
                exposure_start_nanos: header.exposure_start_nanos,
                exposure_end_nanos: header.exposure_end_nanos,
                trace,
                ..Detection::default()
            };
            let detect_started = Instant::now();
            detector
                .detect(&header, &pixels, &mut detection)
                .context("detecting")?;
            let detect_wall_s = detect_started.elapsed().as_secs_f64();
            let due = now + config.detection_latency_nanos;
            detection.processing_nanos = config.detection_latency_nanos;
            detection.trace.mark_emitted(Stage::Detector, due);
            if request.exposure_start_nanos >= release_nanos && judged.is_none() {
                record.count_frame(&detection, ball_in_view(&camera, &window));
            }
            // Also the frame whose exposure the release falls in: the first full-frame
            // detection is often made on it. The distance is the ball's from the middle of the
            // exposure on, where there is a ball.
            if let Some(series) = series.as_mut()
                && request.exposure_end_nanos >= release_nanos
                && judged.is_none()
                && let Some(distance_m) = ball_distance_m(&window)
            {
                series
                    .detections
                    .push(DetectionTiming::of(&detection, distance_m, detect_wall_s));
            }
            detections_in_flight.push_back((due, detection));
        }

        while let Some(&(due, detection)) = detections_in_flight.front()
            && due <= now
        {
            detections_in_flight.pop_front();
            latest_detection = Some(detection);
            let Ok(output) = tracker.detection(&detection) else {
                continue;
            };
            if let Some(measurement) = output.measurement
                && swap_pending.is_some()
                && history.len() < MEASUREMENT_CAPACITY
            {
                history.push(measurement);
            }
            if let Some(mut estimate) = output.estimate {
                if series.is_some() && at_final.is_none() && estimate.is_final() {
                    at_final = Some(tracker.estimator().clone_box());
                }
                let at = due + config.estimation_latency_nanos;
                estimate.trace.mark_received(Stage::Estimator, due);
                estimate.trace.mark_emitted(Stage::Estimator, at);
                estimates_in_flight.push_back((at, estimate));
            }
        }
        while let Some(&(due, estimate)) = estimates_in_flight.front()
            && due <= now
        {
            estimates_in_flight.pop_front();
            latest_estimate = Some(estimate);
            grade(&mut record, &estimate, due, release_nanos, &trajectory);
            if let Some(series) = series.as_mut()
                && estimate.has_catch_point()
            {
                series
                    .catch_points
                    .push(CatchPointSample::of(&estimate, due, release_nanos));
            }
        }
    }

    if let Some(mut series) = series {
        series.judged_s = judged.map(|event| since_release_s(event.stamp_nanos));
        if let Some(t0_nanos) = latest_estimate.map(|e| e.t0_nanos) {
            let estimator = at_final.as_deref().unwrap_or(tracker.estimator());
            series.predicted_ball_in_world =
                predicted_path(estimator, since_release_s(t0_nanos), &series.ball_in_world);
        }
        record.series = Some(series);
    }
    if let Some(event) = judged {
        record.judged(&event)?;
    } else if !reachable {
        record.outcome = outcome_name(ThrowOutcome::OutOfReach);
    }
    record.drive_offs = Some(
        cell.emulator()
            .drive_offs()
            .iter()
            .map(|d| {
                (
                    seconds_after(release_nanos, d.at_nanos),
                    d.reason.to_string(),
                )
            })
            .collect(),
    );
    record.finish();
    Ok(record)
}

/// The ready pose the operator sets before a throw of `class`: the camera where the arm's
/// default pose puts it (for a rolling ball, low over the goal line), its optical axis on where
/// the ball of that kind is when the detector first needs it. The camera's field of view
/// (19° × 14°) cannot hold a release from the floor and one from two metres at once, and a ball
/// lobbed upwards at 4 m/s leaves a view centred on its release in a few frames, so the
/// operator, as in the paper's campaign (one series per kind), knows the kind of the next
/// throw:
/// - flying: a nominal lob (drag-free, from the middle of the thrower's release region to the
///   middle of the target box in the middle flight time) [`FIRST_SIGHT_S`] after release, so
///   the high releases rise through the image rather than out of it;
/// - bouncing: the middle of its release heights, as it is thrown down towards the bounce,
///   from the top of its target box's heights: the catch after the bounce is down there, and
///   from the default pose, 1.2 m up, the arm had to descend half a metre in the 0.2–0.4 s
///   between the first estimate and the bounce, its joints' speed all going to translation
///   while the rotation fell behind the ball. Over 100 bouncing throws in lockstep
///   (`monocatch eval --class bouncing --throws 100`) the camera waiting at 1.2 m caught none,
///   at this height (0.8 m) 3, and the median final catch point error went from 6.6 to 5.9 cm;
/// - rolling: the floor where it is released, from [`ROLLING_WATCH_HEIGHT_M`] above the goal
///   line. The catch (V-D) has the camera a few centimetres off the floor with a level axis:
///   from the default pose, 1.2 m up, that is more than 2 s of travel at the controller's
///   Cartesian speed limit, and a rolling ball arrives 1.3–1.8 s after release.
///
/// This uses what the operator knows of the thrower, never the throw itself.
pub(super) fn watch_pose(
    robot: &SmartSixOnTrack,
    scenario: &Scenario,
    class: ThrowClass,
    default_joints: &JointVector,
) -> anyhow::Result<JointVector> {
    let middle = |range: &world::spread::UniformRange| 0.5 * (range.min + range.max);
    let release = Vector3::new(
        middle(&scenario.thrower.x_m),
        middle(&scenario.thrower.y_m),
        match class {
            ThrowClass::Flying => middle(&scenario.flying.release_height_m),
            ThrowClass::Bouncing => middle(&scenario.bouncing.release_height_m),
            ThrowClass::Rolling => scenario.floor_height_m + scenario.ball.radius_m.mean,
        },
    );
    let watch = match class {
        ThrowClass::Flying => {
            let target = &scenario.flying.target;
            let target = Vector3::new(
                middle(&target.x_m),
                middle(&target.y_m),
                middle(&target.z_m),
            );
            let flight_s = middle(&scenario.flying.flight_time_s);
            let gravity = Vector3::new(0.0, 0.0, -scenario.air.gravity_m_s2);
            let launch_velocity = (target - release) / flight_s - 0.5 * gravity * flight_s;
            release + launch_velocity * FIRST_SIGHT_S + 0.5 * gravity * FIRST_SIGHT_S.powi(2)
        }
        ThrowClass::Bouncing | ThrowClass::Rolling => release,
    };
    let mut camera = robot.world_from_camera(default_joints).translation.vector;
    if class == ThrowClass::Bouncing {
        camera.z = scenario.bouncing.target.z_m.max;
    }
    if class == ThrowClass::Rolling {
        camera.x = scenario.rolling.goal_line_x_m;
        camera.z = scenario.floor_height_m + ROLLING_WATCH_HEIGHT_M;
    }
    let target = ClikTarget::CameraPositionAndAxis {
        position_in_world: Point3::from(camera),
        approach_in_world: Unit::new_normalize(watch - camera),
    };
    let solution = robot
        .clik(&target, default_joints, &ClikOptions::default())
        .map_err(|e| anyhow::anyhow!("no ready pose watching {watch:?}: {e}"))?;
    Ok(solution.q)
}

/// Height of the camera above the floor while it waits for a rolling ball (m): low, so the
/// arm has little to descend to the catch, yet high enough that its rays meet the floor at an
/// angle (2° at the release, 5 m away), which is what places a ball on the floor (V-D). Over 30
/// rolling throws in lockstep, this constant at 0.15, 0.2 and 0.25 m caught 25, 27 and 23
/// (`monocatch eval --class rolling --throws 30 --first 200`); from 5 cm the floor positions
/// are metres off.
const ROLLING_WATCH_HEIGHT_M: f64 = 0.2;

/// How long after release a flying throw's ball should cross the middle of the image: the first
/// detection's frames, about 14 at 140 fps.
const FIRST_SIGHT_S: f64 = 0.1;

/// Adds one C4G cycle's truth at `time_s` after release, and the camera position the
/// controller aimed for where known, to the paths of `series`; the ball only while `ball_in_flight` (after
/// the judgement it is the gripper's).
pub(super) fn record_paths(
    series: &mut ThrowSeries,
    truth: &CellTruth,
    time_s: f64,
    grasp_offset_m: f64,
    planned_camera_in_world: Option<Vector3<f64>>,
    ball_in_flight: bool,
) {
    let at = |position: Vector3<f64>| TimedPoint {
        time_s,
        position_in_world_m: position.into(),
    };
    let [x, y, z, w] = truth.world_from_camera_rotation_xyzw;
    let rotation = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    let camera = Vector3::from(truth.camera_position_in_world_m);
    // The grasp centre lies on the optical axis (camera z), where the cell's gripper puts it.
    let grasp_centre = camera + rotation * Vector3::new(0.0, 0.0, grasp_offset_m);
    series.ball_radius_m = truth.ball_radius_m;
    series.camera_in_world.push(at(camera));
    series.grasp_centre_in_world.push(at(grasp_centre));
    if let Some(planned) = planned_camera_in_world {
        series.planned_camera_in_world.push(at(planned));
    }
    if ball_in_flight && truth.ball_phase != BallPhase::Absent as u32 {
        series
            .ball_in_world
            .push(at(Vector3::from(truth.ball_position_in_world_m)));
    }
}

/// The ball `estimator` predicts, every [`PREDICTION_STEP_S`] from its `t₀` (`t0_s` after
/// release) to the last of `truth`; empty without an estimate.
fn predicted_path(
    estimator: &dyn TrajectoryEstimator,
    t0_s: f64,
    truth: &[TimedPoint],
) -> Vec<TimedPoint> {
    let Some(span_s) = truth
        .last()
        .map(|p| p.time_s - t0_s)
        .filter(|span_s| *span_s > 0.0)
    else {
        return Vec::new();
    };
    let steps = (span_s / PREDICTION_STEP_S).ceil() as usize;
    (0..=steps)
        .map_while(|k| {
            let since_t0_s = (k as f64 * PREDICTION_STEP_S).min(span_s);
            let prediction = estimator.predict(since_t0_s).ok()?;
            Some(TimedPoint {
                time_s: t0_s + since_t0_s,
                position_in_world_m: prediction.position_in_world.coords.into(),
            })
        })
        .collect()
}

/// From `from_nanos` to `to_nanos` (s), negative when `to_nanos` is earlier.
pub(super) fn seconds_after(from_nanos: u64, to_nanos: u64) -> f64 {
    (to_nanos as i128 - from_nanos as i128) as f64 * 1e-9
}

/// From the camera to the ball over an exposure's truth samples (m): the first sample from the
/// middle of the exposure on with the ball in front of the camera.
pub(super) fn ball_distance_m(exposure: &[SceneSample]) -> Option<f64> {
    exposure
        .iter()
        .skip(exposure.len() / 2)
        .find_map(sample_ball_distance_m)
}

/// Whether the whole ball is in the image at the middle of an exposure's truth samples.
pub(super) fn ball_in_view(camera: &CameraIntrinsics, exposure: &[SceneSample]) -> bool {
    exposure
        .get(exposure.len() / 2)
        .is_some_and(|s| fully_in_view(camera, s))
}

/// From the camera to the ball of a sample (m), if the ball is in front of it.
fn sample_ball_distance_m(sample: &SceneSample) -> Option<f64> {
    let ball = sample.ball?;
    let in_camera = sample
        .world_from_camera
        .inverse_transform_point(&Point3::from(ball.centre_in_world));
    (in_camera.z > 0.0).then(|| in_camera.coords.norm())
}

/// Whether the whole ball of a sample is in the image, in front of the camera.
fn fully_in_view(camera: &CameraIntrinsics, sample: &SceneSample) -> bool {
    let Some(ball) = sample.ball else {
        return false;
    };
    let in_camera = sample
        .world_from_camera
        .inverse_transform_point(&Point3::from(ball.centre_in_world));
    let Some(centre) = camera.project(&in_camera) else {
        return false;
    };
    let radius = camera.apparent_radius_px(ball.radius_m, in_camera.z);
    let (w, h) = (f64::from(camera.width_px), f64::from(camera.height_px));
    centre.x - radius >= -0.5
        && centre.y - radius >= -0.5
        && centre.x + radius <= w - 0.5
        && centre.y + radius <= h - 0.5
}

/// Grades an estimate the controller received at `received_nanos` against ground truth.
pub(super) fn grade(
    record: &mut ThrowRecord,
    estimate: &BallEstimate,
    received_nanos: u64,
    release_nanos: u64,
    trajectory: &world::Trajectory,
) {
    if let Some(last_nanos) = record.last_estimate_nanos {
        let gap_s = received_nanos.saturating_sub(last_nanos) as f64 * 1e-9;
        record.longest_estimate_gap_s =
            Some(record.longest_estimate_gap_s.unwrap_or(0.0).max(gap_s));
    }
    record.first_estimate_nanos.get_or_insert(received_nanos);
    record.last_estimate_nanos = Some(received_nanos);
    let frame = estimate.trace.exposure_end_nanos;
    record.estimated_frames.push(frame);
    if estimate.is_final() && record.final_frame.is_none() {
        record.final_frame = Some(frame);
    }
    record.measurements_used = estimate.measurements_used;
    record.measurements_rejected = estimate.measurements_rejected;
    record.estimated_class = MotionClass::try_from(estimate.motion_class)
        .ok()
        .map(MotionClass::name);
    if !estimate.has_catch_point() {
        return;
    }
    let Ok(truth) = trajectory.sample(seconds_after(release_nanos, estimate.catch_time_nanos))
    else {
        return;
    };
    let estimated = Point3::from(estimate.catch_point_in_world_m);
    let error_m = (estimated.coords - truth.position_in_world).norm();
    let time_to_catch_s = seconds_after(received_nanos, estimate.catch_time_nanos);
    // The final estimate's error, or the latest one's while there is none.
    if estimate.is_final() || !record.estimates.iter().any(|g| g.is_final) {
        record.final_catch_point_error_m = Some(error_m);
    }
    record.estimates.push(EstimateGrade {
        received_s: seconds_after(release_nanos, received_nanos),
        time_to_catch_s,
        catch_point_error_m: error_m,
        is_final: estimate.is_final(),
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first throw of `class` in the default scenario.
    fn first_of(scenario: &Scenario, class: ThrowClass) -> u64 {
        let generator = world::ThrowGenerator::new(scenario.clone()).expect("the scenario");
        (0..)
            .find(|&i| generator.throw(i).expect("a throw").class == class)
            .expect("every class is thrown")
    }

    /// The default scenario, the ready pose for `class`, and the first 40 throws of that kind.
    fn ready_pose_and_throws(class: ThrowClass) -> (Scenario, JointVector, Vec<world::Throw>) {
        let scenario = Scenario::default();
        let cell = CellConfig::default();
        let ready = watch_pose(
            &SmartSixOnTrack::default(),
            &scenario,
            class,
            &cell.arm.initial_joints,
        )
        .expect("a ready pose");
        let generator = world::ThrowGenerator::new(scenario.clone()).expect("the scenario");
        let throws = (0..)
            .map(|i| generator.throw(i).expect("a throw"))
            .filter(|throw| throw.class == class)
            .take(40)
            .collect();
        (scenario, ready, throws)
    }

    /// Frames of the first 0.2 s after release with the whole ball inside the image of a camera
    /// held still in the `ready` pose.
    fn first_frames_in_view(
        scenario: &Scenario,
        ready: &JointVector,
        throw: &world::Throw,
    ) -> usize {
        let world_from_camera = SmartSixOnTrack::default().world_from_camera(ready);
        let camera = LockstepConfig::new(Implementation::Paper).camera;
        (0..FIRST_FRAMES)
            .filter(|frame| {
                let time_s = throw.trajectory.start_s() + *frame as f64 / 140.0;
                let ball = throw.trajectory.sample(time_s).expect("the ball");
                let in_camera = world_from_camera
                    .inverse_transform_point(&Point3::from(ball.position_in_world));
                let radius_px = camera.focal_x_px * scenario.ball.radius_m.mean / in_camera.z;
                let inside =
                    |at: f64, size: u32| at >= radius_px && at <= f64::from(size) - radius_px;
                camera
                    .project(&in_camera)
                    .is_some_and(|c| inside(c.x, camera.width_px) && inside(c.y, camera.height_px))
            })
            .count()
    }

    const FIRST_FRAMES: usize = 28;

    #[test]
    fn from_the_flying_ready_pose_every_flying_throw_is_in_view_for_most_of_its_first_frames() {
        let (scenario, ready, flying) = ready_pose_and_throws(ThrowClass::Flying);
        for throw in flying {
            let in_view = first_frames_in_view(&scenario, &ready, &throw);
            // Aimed at 1.6 m, the middle of both airborne kinds' releases, throws 20 and 25
            // were in view for 4 and 5 frames in all.
            assert!(
                in_view >= 20,
                "throw {}: {in_view} of its first {FIRST_FRAMES} frames in view",
                throw.index
            );
        }
    }

    #[test]
    fn from_the_lowered_bouncing_ready_pose_every_bouncing_throw_is_in_view_for_its_first_frames() {
        let (scenario, ready, bouncing) = ready_pose_and_throws(ThrowClass::Bouncing);
        let camera_height_m = SmartSixOnTrack::default()
            .world_from_camera(&ready)
            .translation
            .vector
            .z;
        assert!(
            (camera_height_m - scenario.bouncing.target.z_m.max).abs() < 1e-3,
            "the camera waits at {camera_height_m} m"
        );
        for throw in bouncing {
            let in_view = first_frames_in_view(&scenario, &ready, &throw);
            assert!(
                in_view >= 20,
                "throw {}: {in_view} of its first {FIRST_FRAMES} frames in view",
                throw.index
            );
        }
    }

    #[test]
    fn from_the_rolling_ready_pose_every_rolling_throw_has_a_reachable_catch_on_the_goal_line() {
        let (scenario, ready, rolling) = ready_pose_and_throws(ThrowClass::Rolling);
        let robot = SmartSixOnTrack::default();
        let controller = ControllerConfig::default();
        let goal_x_m = scenario.rolling.goal_line_x_m;
        for throw in rolling {
            // V-D's catch on the cell's own path: the grasp centre on the ball where it crosses
            // the goal line, the optical axis level and facing the ball, the camera at the
            // controller's safety height.
            let crossing_s = throw
                .trajectory
                .first_crossing(0.0, |b| b.position_in_world.x - goal_x_m)
                .expect("the ball reaches the goal line");
            let ball = throw.trajectory.sample(crossing_s).expect("the ball");
            let v = ball.velocity_in_world;
            let axis = Unit::new_normalize(Vector3::new(-v.x, -v.y, 0.0));
            let mut camera = ball.position_in_world - axis.into_inner() * controller.grasp_offset_m;
            camera.z = controller.floor_height_m + controller.rolling_camera_height_m;
            let target = ClikTarget::CameraPositionAndAxis {
                position_in_world: Point3::from(camera),
                approach_in_world: axis,
            };
            let catch = robot.clik(&target, &ready, &ClikOptions::default());
            // With the goal line at 0.8 m, as it was, no such pose exists: CLIK towards it
            // stops 10 cm short (and no rolling ready pose over that line exists either).
            assert!(
                catch.is_ok(),
                "throw {}: no catch pose at {camera:?}: {catch:?}",
                throw.index
            );
        }
    }

    #[test]
    fn a_throw_whose_estimator_is_swapped_mid_flight_is_caught_as_without_the_swap() {
        let scenario = Scenario::default();
        let index = first_of(&scenario, ThrowClass::Flying);
        let plain = run_throw(
            &scenario,
            index,
            &LockstepConfig::new(Implementation::Paper),
        )
        .expect("the throw");
        // The nominal throw this test is about: caught without a swap.
        assert_eq!(plain.outcome, "caught", "{plain:?}");
        let mut config = LockstepConfig::new(Implementation::Paper);
        config.swap_estimator = Some((Implementation::Paper, 0.1));
        let swapped = run_throw(&scenario, index, &config).expect("the swapped throw");

        let first_s = swapped.estimates.first().expect("estimates").received_s;
        let swap_s = swapped.estimator_swap_s.expect("the swap was made");
        assert!(
            swap_s >= first_s + 0.1,
            "swapped at {swap_s} s, first estimate {first_s} s"
        );
        // The replacement took over from the measurement history without missing a frame, and
        // estimates on: more than a third of the throw's estimates come after the swap.
        assert!(
            swapped
                .estimates
                .iter()
                .filter(|e| e.received_s > swap_s)
                .count()
                > swapped.estimates.len() / 3,
            "{swapped:?}"
        );
        assert_eq!(swapped.frames_without_estimate, 0, "{swapped:?}");
        assert_eq!(swapped.outcome, plain.outcome, "{swapped:?}");
        // Rebuilt from the same measurements, the final catch point is the one without the
        // swap to within the refinement's tolerance on a few frames' difference.
        let error = |r: &ThrowRecord| r.final_catch_point_error_m.expect("a final estimate");
        assert!(
            (error(&swapped) - error(&plain)).abs() < 0.01,
            "final catch point error {} m swapped, {} m without",
            error(&swapped),
            error(&plain)
        );
    }

    #[test]
    fn the_follow_through_after_a_missed_bouncing_throw_keeps_the_arm_on_the_c4g() {
        // Bouncing throw 243 of the default scenario is missed with the wrist near its
        // singularity, axes 4 and 6 counter-rotating at 5 rad/s: a follow-through at the full
        // acceleration limit left axis 4 0.6456 gear rotations behind its target, over the
        // emulated C4G's 0.6446, and it drove the arm off 1.18 s after the release.
        let scenario = Scenario::default();
        let index = 243;
        let throw = world::ThrowGenerator::new(scenario.clone())
            .expect("the scenario")
            .throw(index)
            .expect("the throw");
        assert_eq!(throw.class, ThrowClass::Bouncing);
        let record = run_throw(
            &scenario,
            index,
            &LockstepConfig::new(Implementation::Paper),
        )
        .expect("the throw");
        // The throw this test is about: one the arm did not catch, so it followed through
        // with the wrist spinning.
        assert_ne!(record.outcome, "caught", "{record:?}");
        assert_eq!(record.drive_offs, Some(Vec::new()), "{record:?}");
    }

    #[test]
    fn a_lockstep_throw_is_seen_judged_by_the_cell_and_reproducible_bit_for_bit() {
        let scenario = Scenario::default();
        let index = first_of(&scenario, ThrowClass::Flying);
        let mut config = LockstepConfig::new(Implementation::Paper);
        let first = run_throw(&scenario, index, &config).expect("a throw");
        // The camera saw the ball after its release, and the cell judged the throw.
        assert!(first.frames_with_ball > 0, "{first:?}");
        assert_ne!(first.outcome, outcome_name(ThrowOutcome::Released));
        assert_eq!(first.class, "flying");
        assert!(first.series.is_none());
        // In lockstep the estimator answers every frame with the ball once it estimates.
        assert!(!first.estimates.is_empty());
        assert_eq!(first.frames_without_estimate, 0, "{first:?}");
        // Recording the series for a report changes nothing of the throw.
        config.record_series = true;
        let again = run_throw(&scenario, index, &config).expect("the same throw");
        assert_eq!(
            serde_json::to_string(&first).expect("json"),
            serde_json::to_string(&again).expect("json")
        );

        let series = again.series.expect("recorded");
        let judged_s = series.judged_s.expect("the cell judged the throw");
        assert!(series.ball_in_world.iter().all(|p| p.time_s <= judged_s));
        assert!(series.grasp_centre_in_world.len() > series.ball_in_world.len());
        assert!(series.detections.len() as u32 <= first.frames + 1);
        assert!(series.detections.iter().any(|d| d.found && !d.full_frame));
        // Every graded estimate had a catch point.
        assert!(series.catch_points.len() >= first.estimates.len());
        // The final estimate's path against the thrower's own trajectory of the ball.
        let trajectory = world::ThrowGenerator::new(scenario.clone())
            .expect("the scenario")
            .throw(index)
            .expect("the throw")
            .trajectory;
        let final_point = series.final_catch_point().expect("an estimate");
        let predicted = series
            .predicted_ball_in_world
            .iter()
            .min_by(|a, b| {
                (a.time_s - final_point.catch_time_s)
                    .abs()
                    .total_cmp(&(b.time_s - final_point.catch_time_s).abs())
            })
            .expect("a predicted path");
        let truth = trajectory.sample(predicted.time_s).expect("the true ball");
        let error_m =
            (Vector3::from(predicted.position_in_world_m) - truth.position_in_world).norm();
        assert!(
            error_m < 0.1,
            "predicted {error_m} m from the truth at the catch"
        );
    }
}
