//! The messages that cross a process boundary.
//!
//! Every type here is `#[repr(C)]`, holds no heap memory and no pointers, and is moved between
//! processes by iceoryx2 without copying. Another process may have written any bit pattern, so
//! kinds and flags travel as integers (`u32`, `u8`) and are decoded through `TryFrom` with an
//! error that names the unknown value; no field is a Rust `enum` or a `bool`.
//!
//! Field order and sizes are part of the protocol: changing them means bumping the version that
//! ends each `type_name`, which makes iceoryx2 refuse to connect an old process to a new one.

use iceoryx2::prelude::ZeroCopySend;

/// Camera pixel formats a [`FrameHeader`] can announce.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    /// 8-bit grey, one byte per pixel.
    Mono8 = 1,
}

/// A kind or flag code read from a message had a value this version does not know.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} code {code}")]
pub struct UnknownCode {
    /// Which field carried the code.
    pub what: &'static str,
    /// The value found.
    pub code: u32,
}

impl TryFrom<u32> for PixelFormat {
    type Error = UnknownCode;
    fn try_from(code: u32) -> Result<Self, UnknownCode> {
        match code {
            1 => Ok(Self::Mono8),
            _ => Err(UnknownCode {
                what: "pixel format",
                code,
            }),
        }
    }
}

/// The stages of the pipeline, in the order a measurement passes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// The frame grabber (camera driver or simulated camera).
    Grabber = 0,
    /// The circle detector.
    Detector = 1,
    /// The trajectory estimator.
    Estimator = 2,
    /// The real-time controller.
    Controller = 3,
}

impl Stage {
    /// Every stage, in pipeline order.
    pub const ALL: [Stage; STAGE_COUNT] = [
        Stage::Grabber,
        Stage::Detector,
        Stage::Estimator,
        Stage::Controller,
    ];
}

/// How many stages a [`Trace`] has room for.
pub const STAGE_COUNT: usize = 4;

/// When one stage received a message and when it emitted its result (CLOCK_MONOTONIC, ns; 0 =
/// the message has not passed that stage).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct StageStamps {
    /// When the stage took the input that led to this message.
    pub received_nanos: u64,
    /// When the stage published this message.
    pub emitted_nanos: u64,
}

/// The stamps a measurement collects on its way from exposure to the controller, so latency can
/// be profiled end to end. Each stage copies its input's trace into its output and fills its own
/// entry.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct Trace {
    /// End of the exposure of the frame the measurement comes from (CLOCK_MONOTONIC, ns).
    pub exposure_end_nanos: u64,
    /// One entry per [`Stage`], indexed by `Stage as usize`.
    pub stages: [StageStamps; STAGE_COUNT],
}

impl Trace {
    /// The stamps of one stage.
    pub fn stage(&self, stage: Stage) -> StageStamps {
        self.stages[stage as usize]
    }

    /// Records when `stage` received its input.
    pub fn mark_received(&mut self, stage: Stage, now_nanos: u64) {
        self.stages[stage as usize].received_nanos = now_nanos;
    }

    /// Records when `stage` emitted its output.
    pub fn mark_emitted(&mut self, stage: Stage, now_nanos: u64) {
        self.stages[stage as usize].emitted_nanos = now_nanos;
    }
}

/// The user header in front of every camera frame's pixels. The pixels follow as a `[u8]` slice
/// of `stride_bytes * height` bytes, so the frame size is chosen at run time.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("monocatch::FrameHeader/v1")]
#[repr(C)]
pub struct FrameHeader {
    /// Frame counter of the source, from 0 when the source starts; a gap means lost frames.
    pub sequence: u64,
    /// Start of the exposure (CLOCK_MONOTONIC, ns).
    pub exposure_start_nanos: u64,
    /// End of the exposure (CLOCK_MONOTONIC, ns).
    pub exposure_end_nanos: u64,
    /// Identifies the source session: the CLOCK_MONOTONIC time at which the source started. A
    /// subscriber that sees it change knows the source restarted and the sequence began anew.
    pub source_start_nanos: u64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Bytes from the start of one row to the start of the next (≥ width for `Mono8`).
    pub stride_bytes: u32,
    /// A [`PixelFormat`] code.
    pub pixel_format: u32,
    /// Which camera produced the frame (0 for the arm's camera).
    pub source_id: u32,
    /// Keeps the layout free of implicit padding.
    pub reserved: u32,
    /// Latency stamps; the grabber fills [`Stage::Grabber`].
    pub trace: Trace,
}

/// A frame header announced a geometry its pixels cannot hold.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameGeometryError {
    /// The pixel format code is not known.
    #[error("frame {sequence}: {source}")]
    PixelFormat {
        /// The frame's sequence number.
        sequence: u64,
        /// The unknown code.
        source: UnknownCode,
    },
    /// The stride is smaller than a row of pixels.
    #[error("frame {sequence}: stride {stride_bytes} B is less than the width {width} px")]
    StrideTooSmall {
        /// The frame's sequence number.
        sequence: u64,
        /// The announced stride.
        stride_bytes: u32,
        /// The announced width.
        width: u32,
    },
    /// The pixel slice does not have `stride × height` bytes.
    #[error(
        "frame {sequence}: {width}×{height} with stride {stride_bytes} needs {expected} B, got {actual} B"
    )]
    SizeMismatch {
        /// The frame's sequence number.
        sequence: u64,
        /// The announced width.
        width: u32,
        /// The announced height.
        height: u32,
        /// The announced stride.
        stride_bytes: u32,
        /// `stride × height`.
        expected: usize,
        /// Length of the pixel slice.
        actual: usize,
    },
}

impl FrameHeader {
    /// Bytes the pixel slice must hold: `stride × height`.
    pub fn pixel_bytes(&self) -> usize {
        self.stride_bytes as usize * self.height as usize
    }

    /// Checks that `pixel_len` bytes hold the image this header announces.
    pub fn validate(&self, pixel_len: usize) -> Result<PixelFormat, FrameGeometryError> {
        let format = PixelFormat::try_from(self.pixel_format).map_err(|source| {
            FrameGeometryError::PixelFormat {
                sequence: self.sequence,
                source,
            }
        })?;
        if self.stride_bytes < self.width {
            return Err(FrameGeometryError::StrideTooSmall {
                sequence: self.sequence,
                stride_bytes: self.stride_bytes,
                width: self.width,
            });
        }
        if pixel_len != self.pixel_bytes() {
            return Err(FrameGeometryError::SizeMismatch {
                sequence: self.sequence,
                width: self.width,
                height: self.height,
                stride_bytes: self.stride_bytes,
                expected: self.pixel_bytes(),
                actual: pixel_len,
            });
        }
        Ok(format)
    }
}

/// A circle found in an image, in pixels ((0, 0) = centre of the top-left pixel, x right, y down).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct Circle {
    /// Centre, x (px, sub-pixel).
    pub centre_x_px: f64,
    /// Centre, y (px, sub-pixel).
    pub centre_y_px: f64,
    /// Radius (px, sub-pixel).
    pub radius_px: f64,
    /// Circular response `C_r` of eq. 1 at the centre, in [0, 1].
    pub affinity: f64,
}

/// An axis-aligned pixel rectangle: columns `x .. x + width`, rows `y .. y + height`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct PixelRect {
    /// First column.
    pub x: u32,
    /// First row.
    pub y: u32,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
}

/// How the detector searched a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SearchKind {
    /// The whole image, through the pyramid (first detection, or the ball was lost).
    FullFrame = 1,
    /// The tracking window placed from the previous detection (paper IV-C).
    TrackingWindow = 2,
}

impl TryFrom<u32> for SearchKind {
    type Error = UnknownCode;
    fn try_from(code: u32) -> Result<Self, UnknownCode> {
        match code {
            1 => Ok(Self::FullFrame),
            2 => Ok(Self::TrackingWindow),
            _ => Err(UnknownCode {
                what: "search kind",
                code,
            }),
        }
    }
}

/// How many circles a [`Detection`] can carry.
pub const MAX_CIRCLES: usize = 4;

/// The detector's answer for one frame: up to [`MAX_CIRCLES`] circles, best first, or none
/// (`circle_count == 0` is an explicit "no ball in this frame").
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("monocatch::Detection/v1")]
#[repr(C)]
pub struct Detection {
    /// Sequence number of the frame searched.
    pub frame_sequence: u64,
    /// Exposure start of that frame (CLOCK_MONOTONIC, ns).
    pub exposure_start_nanos: u64,
    /// Exposure end of that frame (CLOCK_MONOTONIC, ns).
    pub exposure_end_nanos: u64,
    /// Time the detector spent on the frame (ns).
    pub processing_nanos: u64,
    /// The circles found, best first; only the first `circle_count` are meaningful.
    pub circles: [Circle; MAX_CIRCLES],
    /// How many entries of `circles` are valid.
    pub circle_count: u32,
    /// A [`SearchKind`] code.
    pub search_kind: u32,
    /// The region of the image that was searched.
    pub search_region: PixelRect,
    /// Latency stamps; the detector fills [`Stage::Detector`].
    pub trace: Trace,
}

impl Detection {
    /// The valid circles, best first.
    pub fn circles(&self) -> &[Circle] {
        &self.circles[..(self.circle_count as usize).min(MAX_CIRCLES)]
    }

    /// The best circle, if the ball was found.
    pub fn best(&self) -> Option<&Circle> {
        self.circles().first()
    }
}

/// The class of motion the estimator has recognised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionClass {
    /// In free flight until the catch.
    Flying = 1,
    /// Bounces on the floor before the catch.
    Bouncing = 2,
    /// Rolls on the floor (paper V-D).
    Rolling = 3,
}

impl MotionClass {
    /// Its name: `flying`, `bouncing` or `rolling`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Flying => "flying",
            Self::Bouncing => "bouncing",
            Self::Rolling => "rolling",
        }
    }
}

impl TryFrom<u32> for MotionClass {
    type Error = UnknownCode;
    fn try_from(code: u32) -> Result<Self, UnknownCode> {
        match code {
            1 => Ok(Self::Flying),
            2 => Ok(Self::Bouncing),
            3 => Ok(Self::Rolling),
            _ => Err(UnknownCode {
                what: "motion class",
                code,
            }),
        }
    }
}

/// Which implementation produced an estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EstimatorKind {
    /// The paper's linear start and Levenberg–Marquardt refinement (section V).
    Paper = 1,
    /// The drag-free least-squares baseline.
    Linear = 2,
    /// An extended Kalman filter with drag.
    Ekf = 3,
}

impl TryFrom<u32> for EstimatorKind {
    type Error = UnknownCode;
    fn try_from(code: u32) -> Result<Self, UnknownCode> {
        match code {
            1 => Ok(Self::Paper),
            2 => Ok(Self::Linear),
            3 => Ok(Self::Ekf),
            _ => Err(UnknownCode {
                what: "estimator kind",
                code,
            }),
        }
    }
}

/// `BallEstimate::flags` bit: the estimate is final (refinement stopped, paper V-B).
pub const ESTIMATE_FINAL: u32 = 1 << 0;
/// `BallEstimate::flags` bit: a reachable catch point was found (the catch fields are valid).
pub const ESTIMATE_HAS_CATCH_POINT: u32 = 1 << 1;
/// `BallEstimate::flags` bit: the covariance fields are valid.
pub const ESTIMATE_HAS_COVARIANCE: u32 = 1 << 2;

/// The estimator's current belief about the throw and where to catch it (paper V).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("monocatch::BallEstimate/v1")]
#[repr(C)]
pub struct BallEstimate {
    /// Counts the estimates of one estimator process, from 0.
    pub sequence: u64,
    /// Time origin `t₀` of `p0`, `v0` (CLOCK_MONOTONIC, ns): the first detection of the throw.
    pub t0_nanos: u64,
    /// Ball centre at `t₀`, world frame (m).
    pub p0_in_world_m: [f64; 3],
    /// Ball velocity at `t₀`, world frame (m/s).
    pub v0_in_world_mps: [f64; 3],
    /// Chosen catch point `p×`, world frame (m).
    pub catch_point_in_world_m: [f64; 3],
    /// Catch time `t×` (CLOCK_MONOTONIC, ns).
    pub catch_time_nanos: u64,
    /// Ball velocity at the catch point, world frame (m/s).
    pub ball_velocity_at_catch_mps: [f64; 3],
    /// Unit direction along which the gripper approaches (the path's tangent at `p×`), world frame.
    pub approach_direction_in_world: [f64; 3],
    /// Covariance of `(p0, v0)`, row-major 6×6 (m, m/s).
    pub p0_v0_covariance: [[f64; 6]; 6],
    /// Covariance of the catch point, row-major 3×3 (m²).
    pub catch_point_covariance_m2: [[f64; 3]; 3],
    /// RMS reprojection residual of the measurements used (normalised image units).
    pub residual_rms: f64,
    /// Measurements used in the last solve.
    pub measurements_used: u32,
    /// Measurements excluded as outliers by the reliability test (paper V-C).
    pub measurements_rejected: u32,
    /// A [`MotionClass`] code.
    pub motion_class: u32,
    /// An [`EstimatorKind`] code.
    pub estimator: u32,
    /// `ESTIMATE_*` bits.
    pub flags: u32,
    /// Keeps the layout free of implicit padding.
    pub reserved: u32,
    /// Latency stamps; the estimator fills [`Stage::Estimator`].
    pub trace: Trace,
}

impl BallEstimate {
    /// Whether refinement has stopped and this is the estimate to catch on.
    pub fn is_final(&self) -> bool {
        self.flags & ESTIMATE_FINAL != 0
    }

    /// Whether the catch point fields are valid.
    pub fn has_catch_point(&self) -> bool {
        self.flags & ESTIMATE_HAS_CATCH_POINT != 0
    }

    /// Whether the covariance fields are valid.
    pub fn has_covariance(&self) -> bool {
        self.flags & ESTIMATE_HAS_COVARIANCE != 0
    }
}

/// Joints of the arm (6) and its linear track (1): `q = [j1 … j6 (rad), track (m)]`.
pub const JOINT_COUNT: usize = 7;

/// The robot's state as the controller measured it in one C4G cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("monocatch::RobotState/v1")]
#[repr(C)]
pub struct RobotState {
    /// Counts the controller's cycles, from 0.
    pub cycle: u64,
    /// When the joint positions were measured (CLOCK_MONOTONIC, ns).
    pub stamp_nanos: u64,
    /// Measured joint positions `q` (rad, last entry m).
    pub joint_positions: [f64; JOINT_COUNT],
    /// Measured joint velocities `q̇` (rad/s, last entry m/s).
    pub joint_velocities: [f64; JOINT_COUNT],
    /// Camera origin in the world frame (m), from the direct kinematics.
    pub camera_position_in_world_m: [f64; 3],
    /// Camera orientation in the world frame as a unit quaternion `[x, y, z, w]`.
    pub world_from_camera_rotation_xyzw: [f64; 4],
    /// Latency stamps of the estimate the controller used this cycle; it fills
    /// [`Stage::Controller`].
    pub trace: Trace,
}

/// What the gripper is asked to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GripperAction {
    /// Open the fingers.
    Open = 1,
    /// Close the fingers.
    Close = 2,
}

impl TryFrom<u32> for GripperAction {
    type Error = UnknownCode;
    fn try_from(code: u32) -> Result<Self, UnknownCode> {
        match code {
            1 => Ok(Self::Open),
            2 => Ok(Self::Close),
            _ => Err(UnknownCode {
                what: "gripper action",
                code,
            }),
        }
    }
}

/// A command to the gripper.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("monocatch::GripperCommand/v1")]
#[repr(C)]
pub struct GripperCommand {
    /// When the command was issued (CLOCK_MONOTONIC, ns).
    pub stamp_nanos: u64,
    /// A [`GripperAction`] code.
    pub action: u32,
    /// Keeps the layout free of implicit padding.
    pub reserved: u32,
    /// Latency stamps of the estimate the command was decided on.
    pub trace: Trace,
}

/// One measurement of the ball (paper V): a detection paired with the camera pose at its
/// exposure. The estimator publishes every measurement it uses on a service with a deep history,
/// so a replacement estimator started mid-throw rebuilds its state from them (hot swap).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("monocatch::BallMeasurement/v1")]
#[repr(C)]
pub struct BallMeasurement {
    /// The frame the detection came from.
    pub frame_sequence: u64,
    /// Time of the measurement: the middle of the exposure (CLOCK_MONOTONIC, ns).
    pub stamp_nanos: u64,
    /// Identifies the throw: the stamp of its first measurement (CLOCK_MONOTONIC, ns).
    pub throw_start_nanos: u64,
    /// Detected ball centre, image x (px, (0, 0) the centre of the top-left pixel).
    pub centre_x_px: f64,
    /// Detected ball centre, image y (px, down).
    pub centre_y_px: f64,
    /// Detected ball radius (px).
    pub radius_px: f64,
    /// Camera origin in the world frame at the measurement time (m).
    pub camera_position_in_world_m: [f64; 3],
    /// Camera orientation in the world frame at the measurement time, unit quaternion `[x, y, z, w]`.
    pub world_from_camera_rotation_xyzw: [f64; 4],
    /// Latency stamps of the detection it came from.
    pub trace: Trace,
}

/// Bytes of a process name in a [`Heartbeat`].
pub const PROCESS_NAME_LEN: usize = 32;

/// A process's sign of life, published about ten times a second, for the supervisor.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("monocatch::Heartbeat/v1")]
#[repr(C)]
pub struct Heartbeat {
    /// When it was sent (CLOCK_MONOTONIC, ns).
    pub stamp_nanos: u64,
    /// Counts this process's heartbeats, from 0.
    pub sequence: u64,
    /// Messages the process has published on its main output so far.
    pub published: u64,
    /// Processing time of its latest message (ns; 0 if none yet).
    pub last_processing_nanos: u64,
    /// The process's id.
    pub pid: u32,
    /// Bytes used in `name`.
    pub name_len: u32,
    /// The process's name (UTF-8, `name_len` bytes used).
    pub name: [u8; PROCESS_NAME_LEN],
}

impl Heartbeat {
    /// A heartbeat for the process `name`, truncated to [`PROCESS_NAME_LEN`] bytes at a character
    /// boundary.
    pub fn named(name: &str, pid: u32) -> Self {
        let mut end = name.len().min(PROCESS_NAME_LEN);
        while !name.is_char_boundary(end) {
            end -= 1;
        }
        let mut heartbeat = Self {
            pid,
            name_len: end as u32,
            ..Self::default()
        };
        heartbeat.name[..end].copy_from_slice(&name.as_bytes()[..end]);
        heartbeat
    }

    /// The process's name, or `None` if another process wrote bytes that are not UTF-8.
    pub fn name(&self) -> Option<&str> {
        let len = (self.name_len as usize).min(PROCESS_NAME_LEN);
        core::str::from_utf8(&self.name[..len]).ok()
    }
}

/// What the ball is doing, as the simulated cell's ground truth reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BallPhase {
    /// No ball in the scene (between throws).
    Absent = 0,
    /// In the air.
    Flying = 1,
    /// On the floor, its contact point slipping.
    Sliding = 2,
    /// On the floor, rolling without slipping.
    Rolling = 3,
    /// At rest on the floor.
    Resting = 4,
    /// Held between the gripper's fingers.
    Held = 5,
}

impl TryFrom<u32> for BallPhase {
    type Error = UnknownCode;
    fn try_from(code: u32) -> Result<Self, UnknownCode> {
        match code {
            0 => Ok(Self::Absent),
            1 => Ok(Self::Flying),
            2 => Ok(Self::Sliding),
            3 => Ok(Self::Rolling),
            4 => Ok(Self::Resting),
            5 => Ok(Self::Held),
            _ => Err(UnknownCode {
                what: "ball phase",
                code,
            }),
        }
    }
}

/// Ground truth of the simulated cell at one physics step, as a motion-capture system would give
/// it: the ball, the arm and the gripper. Only the simulated camera and the evaluation read it;
/// the pipeline never does.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("monocatch::CellTruth/v1")]
#[repr(C)]
pub struct CellTruth {
    /// Counts the cell's physics steps, from 0.
    pub step: u64,
    /// Simulation time of this state (CLOCK_MONOTONIC, ns).
    pub stamp_nanos: u64,
    /// Index of the current throw in its scenario (meaningful while the ball is not absent).
    pub throw_index: u64,
    /// When the current throw was released (CLOCK_MONOTONIC, ns).
    pub release_nanos: u64,
    /// Ball centre, world frame (m).
    pub ball_position_in_world_m: [f64; 3],
    /// Ball velocity, world frame (m/s).
    pub ball_velocity_in_world_mps: [f64; 3],
    /// Ball angular velocity, world frame (rad/s).
    pub ball_spin_in_world_radps: [f64; 3],
    /// Ball radius (m).
    pub ball_radius_m: f64,
    /// Actual joint positions `q` (rad, last entry m).
    pub joint_positions: [f64; JOINT_COUNT],
    /// Actual joint velocities `q̇` (rad/s, last entry m/s).
    pub joint_velocities: [f64; JOINT_COUNT],
    /// Camera origin in the world frame (m).
    pub camera_position_in_world_m: [f64; 3],
    /// Camera orientation in the world frame as a unit quaternion `[x, y, z, w]`.
    pub world_from_camera_rotation_xyzw: [f64; 4],
    /// How far the fingers are closed: 0 open, 1 closed.
    pub gripper_closure: f64,
    /// Relative scene illumination the camera sees (1 nominal), drawn per throw.
    pub illumination: f64,
    /// Fraction of the light lost where the ball's path crosses shadows, drawn per throw.
    pub shadow_depth: f64,
    /// Standard deviation of the camera's sensor noise the scenario asks for (8-bit numbers): the
    /// scenario owns it, the simulated camera applies it.
    pub sensor_noise_sd_dn: f64,
    /// A [`BallPhase`] code.
    pub ball_phase: u32,
    /// Keeps the layout free of implicit padding.
    pub reserved: u32,
}

/// How a throw ended, as the cell's gripper judged it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ThrowOutcome {
    /// The ball was released; the outcome is not known yet.
    Released = 0,
    /// The fingers closed with the ball inside the capture volume, slowly enough.
    Caught = 1,
    /// The ball's path never entered the arm's reachable workspace: not a miss.
    OutOfReach = 2,
    /// The fingers closed before the ball reached the capture volume.
    ClosedEarly = 3,
    /// The ball had passed the capture volume when the fingers closed.
    ClosedLate = 4,
    /// The fingers closed with the ball beside the capture volume.
    OutsideVolume = 5,
    /// The ball hit the gripper or the arm and was deflected.
    KnockedAway = 6,
    /// The ball was inside the volume but too fast relative to the gripper.
    TooFast = 7,
    /// The fingers never closed while the ball was in play.
    NeverClosed = 8,
}

impl TryFrom<u32> for ThrowOutcome {
    type Error = UnknownCode;
    fn try_from(code: u32) -> Result<Self, UnknownCode> {
        match code {
            0 => Ok(Self::Released),
            1 => Ok(Self::Caught),
            2 => Ok(Self::OutOfReach),
            3 => Ok(Self::ClosedEarly),
            4 => Ok(Self::ClosedLate),
            5 => Ok(Self::OutsideVolume),
            6 => Ok(Self::KnockedAway),
            7 => Ok(Self::TooFast),
            8 => Ok(Self::NeverClosed),
            _ => Err(UnknownCode {
                what: "throw outcome",
                code,
            }),
        }
    }
}

/// An event of the simulated cell: a throw released, or its outcome judged.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("monocatch::CellEvent/v1")]
#[repr(C)]
pub struct CellEvent {
    /// When it happened (CLOCK_MONOTONIC, ns).
    pub stamp_nanos: u64,
    /// Index of the throw in its scenario.
    pub throw_index: u64,
    /// The ball relative to the grasp centre when the fingers closed, gripper frame (m); zero
    /// when they did not close.
    pub ball_in_gripper_m: [f64; 3],
    /// The ball's speed relative to the gripper when the fingers closed (m/s).
    pub relative_speed_mps: f64,
    /// A [`ThrowOutcome`] code.
    pub outcome: u32,
    /// A [`MotionClass`] code: the kind of throw the cell made.
    pub throw_class: u32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_unknown_codes_are_named() {
        for kind in [SearchKind::FullFrame, SearchKind::TrackingWindow] {
            assert_eq!(SearchKind::try_from(kind as u32), Ok(kind));
        }
        for class in [
            MotionClass::Flying,
            MotionClass::Bouncing,
            MotionClass::Rolling,
        ] {
            assert_eq!(MotionClass::try_from(class as u32), Ok(class));
        }
        for kind in [
            EstimatorKind::Paper,
            EstimatorKind::Linear,
            EstimatorKind::Ekf,
        ] {
            assert_eq!(EstimatorKind::try_from(kind as u32), Ok(kind));
        }
        for code in 0..=5 {
            assert_eq!(BallPhase::try_from(code).map(|p| p as u32), Ok(code));
        }
        for code in 0..=8 {
            assert_eq!(ThrowOutcome::try_from(code).map(|o| o as u32), Ok(code));
        }
        assert!(BallPhase::try_from(6).is_err());
        assert!(ThrowOutcome::try_from(9).is_err());
        for action in [GripperAction::Open, GripperAction::Close] {
            assert_eq!(GripperAction::try_from(action as u32), Ok(action));
        }
        let error = MotionClass::try_from(0).unwrap_err();
        assert_eq!(error.to_string(), "unknown motion class code 0");
        assert!(PixelFormat::try_from(7).is_err());
    }

    #[test]
    fn frame_header_validation_names_the_mismatch() {
        let header = FrameHeader {
            sequence: 9,
            width: 512,
            height: 368,
            stride_bytes: 512,
            pixel_format: PixelFormat::Mono8 as u32,
            ..FrameHeader::default()
        };
        assert_eq!(header.validate(512 * 368), Ok(PixelFormat::Mono8));
        let error = header.validate(1000).unwrap_err();
        assert_eq!(
            error.to_string(),
            "frame 9: 512×368 with stride 512 needs 188416 B, got 1000 B"
        );
        let narrow = FrameHeader {
            stride_bytes: 500,
            ..header
        };
        assert!(matches!(
            narrow.validate(500 * 368),
            Err(FrameGeometryError::StrideTooSmall { .. })
        ));
        let unknown = FrameHeader {
            pixel_format: 99,
            ..header
        };
        assert!(matches!(
            unknown.validate(512 * 368),
            Err(FrameGeometryError::PixelFormat { .. })
        ));
    }

    #[test]
    fn detection_exposes_only_the_valid_circles() {
        let mut detection = Detection {
            circle_count: 2,
            ..Detection::default()
        };
        detection.circles[0].radius_px = 12.0;
        detection.circles[1].radius_px = 11.0;
        detection.circles[2].radius_px = 99.0;
        assert_eq!(detection.circles().len(), 2);
        assert_eq!(detection.best().map(|c| c.radius_px), Some(12.0));
        // A count beyond capacity written by a foreign process is clamped, not trusted.
        detection.circle_count = 1000;
        assert_eq!(detection.circles().len(), MAX_CIRCLES);
        assert!(Detection::default().best().is_none());
    }

    #[test]
    fn layouts_have_no_implicit_padding() {
        use core::mem::size_of;
        // Sizes summed field by field from the declarations: padding would make them differ,
        // and uninitialised padding bytes must never reach shared memory.
        let trace = 8 + STAGE_COUNT * 16;
        assert_eq!(size_of::<Trace>(), trace);
        assert_eq!(size_of::<FrameHeader>(), 4 * 8 + 6 * 4 + trace);
        assert_eq!(size_of::<Circle>(), 4 * 8);
        assert_eq!(size_of::<PixelRect>(), 4 * 4);
        assert_eq!(
            size_of::<Detection>(),
            4 * 8 + MAX_CIRCLES * 32 + 2 * 4 + 16 + trace
        );
        assert_eq!(
            size_of::<BallEstimate>(),
            2 * 8 + 3 * 24 + 8 + 2 * 24 + 36 * 8 + 9 * 8 + 8 + 6 * 4 + trace
        );
        assert_eq!(
            size_of::<RobotState>(),
            2 * 8 + 2 * JOINT_COUNT * 8 + 3 * 8 + 4 * 8 + trace
        );
        assert_eq!(size_of::<GripperCommand>(), 8 + 2 * 4 + trace);
        assert_eq!(
            size_of::<CellTruth>(),
            4 * 8 + 3 * 24 + 8 + 2 * JOINT_COUNT * 8 + 24 + 32 + 4 * 8 + 2 * 4
        );
        assert_eq!(size_of::<CellEvent>(), 2 * 8 + 24 + 8 + 2 * 4);
        assert_eq!(
            size_of::<BallMeasurement>(),
            3 * 8 + 3 * 8 + 24 + 32 + trace
        );
        assert_eq!(size_of::<Heartbeat>(), 4 * 8 + 2 * 4 + PROCESS_NAME_LEN);
    }

    #[test]
    fn heartbeat_names_are_truncated_at_a_character_boundary() {
        assert_eq!(Heartbeat::named("detector", 7).name(), Some("detector"));
        let long = "é".repeat(20); // 40 bytes; 32 is a boundary, 33 would not be
        assert_eq!(
            Heartbeat::named(&long, 1).name(),
            Some("é".repeat(16).as_str())
        );
        let odd = format!("x{long}"); // the boundary before byte 32 is byte 31
        assert_eq!(Heartbeat::named(&odd, 1).name_len, 31);
        let mut foreign = Heartbeat::named("ok", 1);
        foreign.name[0] = 0xFF;
        assert_eq!(foreign.name(), None);
    }

    #[test]
    fn trace_marks_each_stage_separately() {
        let mut trace = Trace::default();
        trace.mark_received(Stage::Detector, 10);
        trace.mark_emitted(Stage::Detector, 20);
        trace.mark_emitted(Stage::Estimator, 30);
        assert_eq!(
            trace.stage(Stage::Detector),
            StageStamps {
                received_nanos: 10,
                emitted_nanos: 20
            }
        );
        assert_eq!(trace.stage(Stage::Estimator).emitted_nanos, 30);
        assert_eq!(trace.stage(Stage::Grabber), StageStamps::default());
    }
}
