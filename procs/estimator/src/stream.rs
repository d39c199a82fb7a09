//! The estimator process without the bus: robot states and detections in, measurements and
//! estimates out, one throw after the other.
//!
//! **Measurements.** A detection's time is the middle of its exposure; its camera pose is the
//! [`PoseHistory`] at that time plus the configured kinematics–vision latency offset. The ball's
//! centre is normalised with the camera intrinsics.
//!
//! **Throws.** A throw starts at the first detection of a ball after the ball was absent (no
//! detection with a ball) for at least `absence_ms`; its time origin `t₀` is that detection's
//! time. It ends when its estimate becomes final (the ball is then ignored until it has been
//! absent again, so the ball in the gripper starts no throw) or when the ball is lost (absent for
//! `absence_ms`).
//!
//! **Time.** An estimate is made as of `estimate_delay_ms` after its frame's exposure ended,
//! not as of the clock: the catch point selection, the commitment to a catch and the end of
//! refinement all measure the time left to the catch from there, and the selection starts from
//! the arm's newest robot state at the exposure's end. Taken once the robot states of its time
//! have arrived ([`Tracker::has_states_for`]), a detection's estimate is then a function of the
//! detections and robot states alone: a replay of them, at any speed and however long after
//! the recording, reproduces the estimates made live.
//!
//! **Hot swap.** A replacement estimator reads the measurement history that the running one
//! publishes ([`Tracker::adopt`]): if the newest throw in it is still going on, it rebuilds the
//! estimator from those measurements (and its own of the same throw, if it already took some) and
//! carries on with that throw. Frames it never received that the history brings later (measured
//! before its subscription began, published after it first read the history) are merged in the
//! same way.

use std::collections::VecDeque;

use nalgebra::{Isometry3, Point2, Point3};
use serde::Deserialize;
use shared_types::camera::CameraIntrinsics;
use shared_types::messages::{
    BallEstimate, BallMeasurement, Detection, ESTIMATE_FINAL, ESTIMATE_HAS_CATCH_POINT,
    ESTIMATE_HAS_COVARIANCE, MotionClass, RobotState, Trace,
};

use crate::catch::CatchPrediction;
use crate::covariance::position_covariance_at;
use crate::measurement::Measurement;
use crate::paper::{Estimate, MEASUREMENT_CAPACITY, PaperConfigError, UpdateError};
use crate::pose::{PoseHistory, PoseLookupError, PosePartsError, PoseSampleError, pose_from_parts};
use crate::select::{CameraMotion, CatchSelector, SelectionConfig};
use crate::trajectory::{EstimatorsConfig, Implementation, TrajectoryEstimator, build};
use crate::{baseline::LinearEstimatorConfig, ekf::EkfConfig, paper::PaperConfig};
use shared_types::kinematics::{JointVector, SmartSixOnTrack};

/// How detections become measurements and throws.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StreamConfig {
    /// Kinematics–vision latency offset (ms): the camera pose of a detection is taken at the
    /// exposure midpoint plus this (the paper estimates it; positive when the robot state's
    /// stamps lag the camera's).
    pub latency_offset_ms: f64,
    /// How far beyond the robot states held a pose may be extrapolated (ms); two controller
    /// cycles, so a detection that arrives before the state of its exposure is still measured.
    pub max_pose_extrapolation_ms: f64,
    /// Robot states kept (one a 2 ms cycle: 512 ≈ one second).
    pub pose_history_len: usize,
    /// A throw ends when the ball has been absent this long, and the next starts after it (ms).
    pub absence_ms: f64,
    /// An estimate is made as of this long after its frame's exposure ended (ms; module docs):
    /// the pipeline's usual delay to the estimator, the sensor's 4 ms readout and 1 ms of
    /// detection.
    pub estimate_delay_ms: f64,
    /// How long the process holds a detection for the robot states of its time (ms;
    /// [`Tracker::has_states_for`]) before it takes it without them. A replay reproduces the
    /// live estimates exactly when no detection was taken without its states (the process
    /// counts them), so a recording meant for exact replay is made with a wait longer than the
    /// states ever lag (100 ms does on this machine). 0 by default, every detection taken at
    /// once: in real time, waiting cost catches, and why is not understood yet (rolling throws,
    /// campaigns of six alternated on one machine: 14 of 36 caught with a 100 ms wait and 6 of
    /// 18 with 4 ms, against 33 of 54 without).
    pub max_state_wait_ms: f64,
}

impl Default for StreamConfig {
    fn default() -> Self {
        Self {
            latency_offset_ms: 0.0,
            max_pose_extrapolation_ms: 4.0,
            pose_history_len: 512,
            absence_ms: 150.0,
            estimate_delay_ms: 5.0,
            max_state_wait_ms: 0.0,
        }
    }
}

/// The estimator process's configuration file (TOML); every table is optional.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessConfig {
    /// The camera's intrinsics (the same keys as the cell configuration's `[camera]`).
    pub camera: CameraIntrinsics,
    /// Measurements and throws.
    pub stream: StreamConfig,
    /// The paper's estimator.
    pub paper: PaperConfig,
    /// The drag-free baseline.
    pub linear: LinearEstimatorConfig,
    /// The Kalman filter.
    pub ekf: EkfConfig,
    /// Catch point selection with the arm's kinematics (V-E), whichever implementation runs.
    pub selection: SelectionConfig,
}

impl ProcessConfig {
    /// The estimators' part.
    pub fn estimators(&self) -> EstimatorsConfig {
        EstimatorsConfig {
            paper: self.paper,
            linear: self.linear,
            ekf: self.ekf,
        }
    }
}

/// Something that happened to the throw with a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ThrowEvent {
    /// A throw started with this frame.
    Started {
        /// Its time origin (ns).
        start_nanos: u64,
    },
    /// Its estimate became final.
    Finished {
        /// Its time origin (ns).
        start_nanos: u64,
    },
    /// The ball was lost before the estimate became final.
    Lost {
        /// Its time origin (ns).
        start_nanos: u64,
    },
}

/// What one frame produced.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameOutput {
    /// The measurement taken, to publish on the measurement history.
    pub measurement: Option<BallMeasurement>,
    /// The estimate, to publish.
    pub estimate: Option<BallEstimate>,
    /// A throw started, finished or was lost.
    pub event: Option<ThrowEvent>,
}

/// A frame or a robot state the tracker could not use.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StreamError {
    /// No camera pose for the detection's exposure.
    #[error("frame {frame}: {source}")]
    NoPose {
        /// The frame's sequence number.
        frame: u64,
        /// Why.
        source: PoseLookupError,
    },
    /// The estimator refused the measurement.
    #[error("frame {frame}: {source}")]
    Refused {
        /// The frame's sequence number.
        frame: u64,
        /// Why.
        source: UpdateError,
    },
    /// The robot state's camera pose is unusable.
    #[error(transparent)]
    BadState(#[from] PoseSampleError),
    /// A measurement of the history holds an unusable camera pose.
    #[error("measurement of frame {frame} in the history: {source}")]
    BadHistory {
        /// The frame's sequence number.
        frame: u64,
        /// Why.
        source: PosePartsError,
    },
}

/// Where the tracker is in the throw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Idle,
    Tracking { start_nanos: u64 },
    Finished { start_nanos: u64 },
}

/// One estimator implementation fed from the stream (see the module documentation).
pub struct Tracker {
    config: StreamConfig,
    camera: CameraIntrinsics,
    estimator: Box<dyn TrajectoryEstimator>,
    poses: PoseHistory,
    phase: Phase,
    last_ball_nanos: Option<u64>,
    /// The measurements of the current throw, as published.
    throw_measurements: Vec<BallMeasurement>,
    scratch: Vec<Measurement>,
    sequence: u64,
    /// V-E's catch point selection, on the arm's measured joints.
    selector: CatchSelector,
    /// The measured joint positions and velocities with their stamps (ns), oldest first, as
    /// many as the poses.
    arm: VecDeque<(u64, JointVector, JointVector)>,
    /// The catch time selected for this throw (s since `t₀`).
    selected_catch_secs: Option<f64>,
    /// Whether it is too close to be moved.
    catch_committed: bool,
}

impl std::fmt::Debug for Tracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tracker")
            .field("implementation", &self.estimator.kind())
            .field("phase", &self.phase)
            .field("measurements", &self.throw_measurements.len())
            .finish_non_exhaustive()
    }
}

/// Nanoseconds of a (possibly negative) number of milliseconds.
fn ms_to_nanos(ms: f64) -> i64 {
    (ms * 1e6).round() as i64
}

/// Seconds from `origin_nanos` to `nanos` (negative before it).
fn secs_since(nanos: u64, origin_nanos: u64) -> f64 {
    (nanos as i128 - origin_nanos as i128) as f64 * 1e-9
}

/// The middle of an exposure (ns); the end if the stamps are inconsistent.
pub fn exposure_midpoint_nanos(start_nanos: u64, end_nanos: u64) -> u64 {
    if end_nanos >= start_nanos {
        start_nanos + (end_nanos - start_nanos) / 2
    } else {
        end_nanos
    }
}

/// The estimator's measurement of a published one, timed from `throw_start_nanos`.
pub fn measurement_of(
    message: &BallMeasurement,
    throw_start_nanos: u64,
    camera: &CameraIntrinsics,
) -> Result<Measurement, PosePartsError> {
    let world_from_camera: Isometry3<f64> = pose_from_parts(
        message.camera_position_in_world_m,
        message.world_from_camera_rotation_xyzw,
    )?;
    Ok(Measurement {
        time_secs: secs_since(message.stamp_nanos, throw_start_nanos),
        image_xy: camera.normalise(Point2::new(message.centre_x_px, message.centre_y_px)),
        radius_px: (message.radius_px > 0.0).then_some(message.radius_px),
        world_from_camera,
    })
}

/// The wire form of `estimate`, for a throw whose time origin is `t0_nanos`.
pub fn estimate_message(
    estimate: &Estimate,
    implementation: Implementation,
    t0_nanos: u64,
    sequence: u64,
    trace: Trace,
) -> BallEstimate {
    let nanos_after = |secs: f64| (t0_nanos as f64 + secs.max(0.0) * 1e9).round() as u64;
    let mut message = BallEstimate {
        sequence,
        t0_nanos,
        p0_in_world_m: estimate.p0_in_world.coords.into(),
        v0_in_world_mps: estimate.v0_in_world.into(),
        residual_rms: match (estimate.motion, &estimate.rolling) {
            (MotionClass::Rolling, Some(r)) => r.residual_rms,
            _ => estimate.flight_residual_rms,
        },
        measurements_used: estimate.measurements_used as u32,
        measurements_rejected: estimate.measurements_rejected as u32,
        motion_class: estimate.motion as u32,
        estimator: implementation.kind() as u32,
        trace,
        ..BallEstimate::default()
    };
    if estimate.is_final {
        message.flags |= ESTIMATE_FINAL;
    }
    if let Some(catch) = &estimate.catch {
        message.flags |= ESTIMATE_HAS_CATCH_POINT;
        message.catch_point_in_world_m = catch.point_in_world.coords.into();
        message.catch_time_nanos = nanos_after(catch.time_secs);
        message.ball_velocity_at_catch_mps = catch.velocity_in_world.into();
        // The gripper approaches along the path's tangent (V-E).
        if let Some(direction) = catch.velocity_in_world.try_normalize(1e-9) {
            message.approach_direction_in_world = direction.into();
        }
    }
    if let Some(covariance) = &estimate.covariance {
        // Valid only when the catch point's covariance is there too, if there is a catch point.
        let catch_covariance = covariance.catch_point_m2;
        if estimate.catch.is_none() || catch_covariance.is_some() {
            message.flags |= ESTIMATE_HAS_COVARIANCE;
            let p0_v0 = covariance.p0_v0();
            for i in 0..6 {
                for j in 0..6 {
                    message.p0_v0_covariance[i][j] = p0_v0[(i, j)];
                }
            }
            if let Some(c) = catch_covariance {
                for i in 0..3 {
                    for j in 0..3 {
                        message.catch_point_covariance_m2[i][j] = c[(i, j)];
                    }
                }
            }
        }
    }
    message
}

impl Tracker {
    /// A tracker running `implementation`.
    pub fn new(
        implementation: Implementation,
        config: &ProcessConfig,
    ) -> Result<Self, PaperConfigError> {
        let stream = config.stream;
        let extrapolation = ms_to_nanos(stream.max_pose_extrapolation_ms).max(0) as u64;
        Ok(Self {
            config: stream,
            camera: config.camera,
            estimator: build(implementation, &config.estimators())?,
            poses: PoseHistory::new(stream.pose_history_len, extrapolation),
            phase: Phase::Idle,
            last_ball_nanos: None,
            throw_measurements: Vec::with_capacity(MEASUREMENT_CAPACITY),
            scratch: Vec::with_capacity(MEASUREMENT_CAPACITY),
            sequence: 0,
            selector: CatchSelector::new(SmartSixOnTrack::default(), config.selection),
            arm: VecDeque::with_capacity(stream.pose_history_len.max(2)),
            selected_catch_secs: None,
            catch_committed: false,
        })
    }

    /// The implementation running.
    pub fn implementation(&self) -> Implementation {
        match self.estimator.kind() {
            shared_types::messages::EstimatorKind::Paper => Implementation::Paper,
            shared_types::messages::EstimatorKind::Linear => Implementation::Linear,
            shared_types::messages::EstimatorKind::Ekf => Implementation::Ekf,
        }
    }

    /// The estimator, for inspection.
    pub fn estimator(&self) -> &dyn TrajectoryEstimator {
        self.estimator.as_ref()
    }

    /// The time origin of the throw in progress (or just finished), if any.
    pub fn throw_start_nanos(&self) -> Option<u64> {
        match self.phase {
            Phase::Idle => None,
            Phase::Tracking { start_nanos } | Phase::Finished { start_nanos } => Some(start_nanos),
        }
    }

    /// Takes a robot state's camera pose.
    pub fn robot_state(&mut self, state: &RobotState) -> Result<(), StreamError> {
        self.poses.push_state(state)?;
        let (q, q_dot) = (
            JointVector::from(state.joint_positions),
            JointVector::from(state.joint_velocities),
        );
        if q.iter().chain(q_dot.iter()).all(|v| v.is_finite()) {
            if self.arm.len() == self.arm.capacity() {
                self.arm.pop_front();
            }
            self.arm.push_back((state.stamp_nanos, q, q_dot));
        }
        Ok(())
    }

    /// The arm's newest measured joints stamped no later than `at_nanos`.
    fn arm_at(&self, at_nanos: u64) -> Option<(JointVector, JointVector)> {
        self.arm
            .iter()
            .rev()
            .find(|(stamp, ..)| *stamp <= at_nanos)
            .map(|&(_, q, q_dot)| (q, q_dot))
    }

    /// V-E: the catch point of a flight estimate becomes the best-conditioned point of its path
    /// the arm reaches in time, selected from the arm's joints at `arm_nanos`, while the catch
    /// is more than `commit_secs` away; from then on the catch time stays and only the ball's
    /// predicted state at it follows the estimates. A rolling ball keeps its goal-line catch (V-D), and an
    /// estimate keeps the estimator's own catch while no robot state or no reachable point is
    /// known.
    fn select_catch(&mut self, estimate: &mut Estimate, arm_nanos: u64, now_secs: f64) {
        let Some((q, q_dot)) = self.arm_at(arm_nanos) else {
            return;
        };
        if estimate.motion == MotionClass::Rolling {
            return;
        }
        let config = *self.selector.config();
        let time_secs = match self.selected_catch_secs {
            Some(time) if self.catch_committed => time,
            previous => {
                let robot = self.selector.robot();
                let camera = CameraMotion {
                    position_in_world: Point3::from(robot.world_from_camera(&q).translation.vector),
                    velocity_in_world: (robot.camera_jacobian(&q) * q_dot)
                        .fixed_rows::<3>(0)
                        .into_owned(),
                };
                match self.selector.select(
                    self.estimator.model(),
                    &estimate.launch(),
                    now_secs,
                    config.horizon_secs,
                    &q,
                    &q_dot,
                    &camera,
                ) {
                    Ok(chosen) => chosen.time_secs,
                    // An estimate on which no candidate converges keeps the catch chosen
                    // before: a catch point jumping between the selection and the estimator's
                    // own would send the arm back and forth.
                    Err(_) => match previous {
                        Some(time) => time,
                        None => return,
                    },
                }
            }
        };
        self.selected_catch_secs = Some(time_secs);
        self.catch_committed = time_secs - now_secs <= config.commit_secs;
        let Ok(at_catch) = self.estimator.predict(time_secs) else {
            return;
        };
        let launch = estimate.launch();
        if let Some(covariance) = estimate.covariance.as_mut() {
            covariance.catch_point_m2 = position_covariance_at(
                self.estimator.model(),
                &launch,
                &covariance.launch,
                time_secs,
            );
        }
        estimate.catch = Some(CatchPrediction {
            time_secs,
            point_in_world: at_catch.position_in_world,
            velocity_in_world: at_catch.velocity_in_world,
            bounces: estimate.catch.map_or(0, |c| c.bounces),
        });
        estimate.is_final |= time_secs - now_secs <= config.min_lead_secs;
    }

    fn absence_nanos(&self) -> u64 {
        ms_to_nanos(self.config.absence_ms).max(0) as u64
    }

    fn next_message(
        &mut self,
        estimate: &Estimate,
        start_nanos: u64,
        trace: Trace,
    ) -> BallEstimate {
        let message = estimate_message(
            estimate,
            self.implementation(),
            start_nanos,
            self.sequence,
            trace,
        );
        self.sequence += 1;
        message
    }

    /// The time an estimate from `detection` is made as of (module docs).
    fn estimate_nanos(&self, detection: &Detection) -> u64 {
        detection
            .exposure_end_nanos
            .saturating_add(ms_to_nanos(self.config.estimate_delay_ms).max(0) as u64)
    }

    /// The time the camera pose of `detection` is looked up at: its exposure midpoint plus the
    /// latency offset.
    fn pose_nanos(&self, detection: &Detection) -> u64 {
        let mid_nanos =
            exposure_midpoint_nanos(detection.exposure_start_nanos, detection.exposure_end_nanos);
        (mid_nanos as i64)
            .saturating_add(ms_to_nanos(self.config.latency_offset_ms))
            .max(0) as u64
    }

    /// Whether every robot state that `detection`'s measurement and estimate depend on has
    /// arrived: one stamped at or after both its pose time and its exposure's end (where the
    /// selection takes the arm's joints) has, and states come in stamp order. A process that
    /// holds a detection until then makes the same estimate from it however its inputs
    /// interleave, live or replayed; and as a detection comes after its frame's readout, it
    /// waits only while the robot states lag behind the camera.
    pub fn has_states_for(&self, detection: &Detection) -> bool {
        let needed_nanos = detection.exposure_end_nanos.max(self.pose_nanos(detection));
        self.poses
            .newest()
            .is_some_and(|newest| newest.stamp_nanos >= needed_nanos)
    }

    /// Takes one detection, as of `estimate_delay_ms` after its exposure ended (module docs).
    /// The trace of the estimate is the detection's: the caller marks
    /// [`Stage::Estimator`](shared_types::messages::Stage).
    pub fn detection(&mut self, detection: &Detection) -> Result<FrameOutput, StreamError> {
        let now_nanos = self.estimate_nanos(detection);
        let frame = detection.frame_sequence;
        let mid_nanos =
            exposure_midpoint_nanos(detection.exposure_start_nanos, detection.exposure_end_nanos);
        let absence = self.absence_nanos();
        let absent_long = self
            .last_ball_nanos
            .is_none_or(|last| mid_nanos.saturating_sub(last) >= absence);
        let mut output = FrameOutput::default();
        let Some(circle) = detection.best() else {
            if absent_long && self.phase != Phase::Idle {
                if let Phase::Tracking { start_nanos } = self.phase {
                    output.event = Some(ThrowEvent::Lost { start_nanos });
                }
                self.phase = Phase::Idle;
            }
            return Ok(output);
        };
        let start_nanos = match self.phase {
            Phase::Finished { .. } if !absent_long => {
                self.last_ball_nanos = Some(mid_nanos);
                return Ok(output);
            }
            Phase::Tracking { start_nanos } if !absent_long => start_nanos,
            _ => {
                if let Phase::Tracking { start_nanos } = self.phase {
                    output.event = Some(ThrowEvent::Lost { start_nanos });
                }
                self.estimator.reset();
                self.selected_catch_secs = None;
                self.catch_committed = false;
                self.throw_measurements.clear();
                self.phase = Phase::Tracking {
                    start_nanos: mid_nanos,
                };
                output.event = Some(ThrowEvent::Started {
                    start_nanos: mid_nanos,
                });
                mid_nanos
            }
        };
        self.last_ball_nanos = Some(mid_nanos);
        if self
            .throw_measurements
            .last()
            .is_some_and(|m| m.stamp_nanos >= mid_nanos)
        {
            // Already measured: taken over from the history while this frame waited.
            return Ok(output);
        }
        let world_from_camera = self
            .poses
            .pose_at(self.pose_nanos(detection))
            .map_err(|source| StreamError::NoPose { frame, source })?;
        let measurement = Measurement {
            time_secs: secs_since(mid_nanos, start_nanos),
            image_xy: self
                .camera
                .normalise(Point2::new(circle.centre_x_px, circle.centre_y_px)),
            radius_px: (circle.radius_px > 0.0).then_some(circle.radius_px),
            world_from_camera,
        };
        let now_secs = secs_since(now_nanos, start_nanos);
        let mut estimate = self
            .estimator
            .update(&[measurement], now_secs)
            .map_err(|source| StreamError::Refused { frame, source })?;
        if let Some(estimate) = estimate.as_mut() {
            self.select_catch(estimate, detection.exposure_end_nanos, now_secs);
        }
        let message = BallMeasurement {
            frame_sequence: frame,
            stamp_nanos: mid_nanos,
            throw_start_nanos: start_nanos,
            centre_x_px: circle.centre_x_px,
            centre_y_px: circle.centre_y_px,
            radius_px: circle.radius_px,
            camera_position_in_world_m: world_from_camera.translation.vector.into(),
            world_from_camera_rotation_xyzw: world_from_camera.rotation.coords.into(),
            trace: detection.trace,
        };
        if self.throw_measurements.len() < MEASUREMENT_CAPACITY {
            self.throw_measurements.push(message);
        }
        output.measurement = Some(message);
        if let Some(estimate) = estimate {
            if estimate.is_final {
                self.phase = Phase::Finished { start_nanos };
                output.event = Some(ThrowEvent::Finished { start_nanos });
            }
            output.estimate = Some(self.next_message(&estimate, start_nanos, detection.trace));
        }
        Ok(output)
    }

    /// Reads the measurement history of another estimator (a hot swap; see the module
    /// documentation). Returns the rebuilt estimate when it took over a throw in progress at
    /// `now_nanos`, or filled frames missing from the throw it carries on with; `None` when
    /// there was nothing to do.
    pub fn adopt(
        &mut self,
        history: &[BallMeasurement],
        now_nanos: u64,
    ) -> Result<Option<BallEstimate>, StreamError> {
        let current = self.throw_start_nanos();
        // The newest throw that began before ours: ours (or one already taken over) is in the
        // history too, once we publish.
        let theirs = history
            .iter()
            .map(|m| m.throw_start_nanos)
            .filter(|start| current.is_none_or(|c| *start < c))
            .max();
        let group_start = match (theirs, current) {
            (Some(start), _) if self.in_progress(history, start, current, now_nanos) => start,
            // The throw we carry on with, taken over or our own, lacks frames the history has:
            // those the other estimator measured before our subscription to the detections
            // began, whose measurements it published after we first read the history.
            (_, Some(start)) if self.misses_frames_of(history, start) => start,
            _ => return Ok(None),
        };
        // Ours and theirs of the same frames agree; theirs are kept.
        let mut merged: Vec<BallMeasurement> = history
            .iter()
            .filter(|m| m.throw_start_nanos == group_start)
            .chain(&self.throw_measurements)
            .copied()
            .collect();
        merged.sort_by_key(|m| m.stamp_nanos);
        merged.dedup_by_key(|m| m.stamp_nanos);
        merged.truncate(MEASUREMENT_CAPACITY);
        self.scratch.clear();
        for m in &merged {
            let measurement = measurement_of(m, group_start, &self.camera).map_err(|source| {
                StreamError::BadHistory {
                    frame: m.frame_sequence,
                    source,
                }
            })?;
            self.scratch.push(measurement);
        }
        let Some(newest) = merged.last().copied() else {
            return Ok(None);
        };
        let now_secs = secs_since(now_nanos, group_start);
        let mut estimate = self
            .estimator
            .rebuild(&self.scratch, now_secs)
            .map_err(|source| StreamError::Refused {
                frame: newest.frame_sequence,
                source,
            })?;
        // A throw carried on with keeps the catch it chose (and may have committed to).
        if current != Some(group_start) {
            self.selected_catch_secs = None;
            self.catch_committed = false;
        }
        if let Some(estimate) = estimate.as_mut() {
            self.select_catch(estimate, now_nanos, now_secs);
        }
        self.throw_measurements.clear();
        self.throw_measurements.extend_from_slice(&merged);
        self.last_ball_nanos = Some(self.last_ball_nanos.unwrap_or(0).max(newest.stamp_nanos));
        self.phase = if estimate.is_some_and(|e| e.is_final) {
            Phase::Finished {
                start_nanos: group_start,
            }
        } else {
            Phase::Tracking {
                start_nanos: group_start,
            }
        };
        Ok(estimate.map(|e| self.next_message(&e, group_start, newest.trace)))
    }

    /// Whether the history's throw that began at `start_nanos` is still going on: at
    /// `now_nanos`, or when ours began (`current`), which is then theirs joined late.
    fn in_progress(
        &self,
        history: &[BallMeasurement],
        start_nanos: u64,
        current: Option<u64>,
        now_nanos: u64,
    ) -> bool {
        let Some(last_nanos) = history
            .iter()
            .filter(|m| m.throw_start_nanos == start_nanos)
            .map(|m| m.stamp_nanos)
            .max()
        else {
            return false;
        };
        let absence = self.absence_nanos();
        match current {
            Some(ours) => ours <= last_nanos.saturating_add(absence),
            None => now_nanos.saturating_sub(last_nanos) < absence,
        }
    }

    /// Whether the history holds a measurement of the throw that began at `start_nanos` older
    /// than our newest and missing from ours: a frame we will never receive.
    fn misses_frames_of(&self, history: &[BallMeasurement], start_nanos: u64) -> bool {
        let Some(newest) = self.throw_measurements.last() else {
            return false;
        };
        history.iter().any(|m| {
            m.throw_start_nanos == start_nanos
                && m.stamp_nanos < newest.stamp_nanos
                && self
                    .throw_measurements
                    .binary_search_by_key(&m.stamp_nanos, |own| own.stamp_nanos)
                    .is_err()
        })
    }
}
