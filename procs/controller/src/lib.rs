//! The catching controller of monocatch: sections VI and VII of the paper, as a library the
//! real-time process drives every 2 ms C4G cycle.
//!
//! The process subscribes to the estimator's estimates and the detector's detections, answers
//! every C4G packet with the next joint targets (mode 4: absolute position and velocity), and
//! publishes the robot state and gripper commands. This library holds everything but the wiring:
//! time is an argument, nothing reads a clock, nothing allocates in the per-cycle path.
//!
//! - [`spline`]: on-line replanning, three cubic segments solving eq. 15, time scaling of V-E;
//! - [`reference`]: the desired camera path of each phase — the initial baseline (V-A), the
//!   replanned path, the follow-through after the catch;
//! - [`servo`]: partitioned visual servoing, eq. 20 (translation) and eq. 21–23 (rotation) with
//!   the ball–camera relative motion of VII-A / eq. 25;
//! - [`ball`]: the ball predicted by the ballistic model (eq. 12–13) from the latest estimate, or
//!   from the prior before the first;
//! - [`bearing`]: the ball's line of sight and its rate measured from the detections, the
//!   rotation's feed-forward before the first estimate;
//! - [`limits`]: no command beyond the position, velocity and acceleration limits;
//! - [`saturation`]: eq. 24 solved within each cycle's joint limits, so a saturated axis is
//!   made up for by the others instead of stopping the camera;
//! - [`controller`]: the phases of a throw and [`Controller::step`], which ties them together;
//! - [`session`]: the PC side of C4G Open as a pure state machine — handshake, cyclic replies in
//!   mode 4 in motor-side units, leaving open mode;
//! - [`config`]: [`ControllerConfig`], the paper's gains as defaults.
#![warn(missing_docs)]

pub mod ball;
pub mod bearing;
pub mod config;
pub mod controller;
pub mod limits;
pub mod reference;
pub mod saturation;
pub mod servo;
pub mod session;
pub mod spline;

pub use config::{ControllerConfig, ControllerConfigError};
pub use controller::{
    Command, Controller, ControllerBuildError, MeasuredJoints, Phase, StopReason,
};
pub use limits::{CommandLimiter, JointCommand};
pub use session::{C4gSession, FollowingError, SessionError, SessionEvent};
