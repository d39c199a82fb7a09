//! What crosses a monocatch process boundary, and the models several processes must agree on.
//!
//! - [`messages`]: the `#[repr(C)]` zero-copy messages (frames, detections, estimates, robot
//!   state, gripper commands) and the [`messages::Trace`] of latency stamps each carries;
//! - [`services`]: every service's name and quality of service, in one place;
//! - [`bus`]: the typed layer over iceoryx2 that every process uses to publish and subscribe;
//! - [`config`] and [`camera`]: the cell's configuration and the camera model;
//! - [`kinematics`] and [`c4g`]: the arm on its track, and the C4G Open packets;
//! - [`flight`]: the ball-flight model the estimator and the controller share;
//! - [`clock`] and [`realtime`]: the monotonic clock, absolute-deadline sleeps, and the real-time
//!   set-up of a hot thread (core pinning, mlockall, SCHED_FIFO).
//!
//! Conventions, stated once: the world (robot base) frame is right-handed with **z up** and
//! gravity `(0, 0, −g)` — the paper has gravity along y, and its constants are mapped where they
//! are used; the camera frame is OpenCV's (x right, y down, z the optical axis = the gripper's
//! approach axis); pixel `(0, 0)` is the centre of the top-left pixel; the joint vector is
//! `[j1 … j6 (rad), track (m)]`; SI units throughout; time on the wire is `u64` nanoseconds of
//! CLOCK_MONOTONIC ([`clock`]). ARCHITECTURE.md at the repository root says more.
#![warn(missing_docs)]

pub mod bus;
pub mod c4g;
pub mod camera;
pub mod clock;
pub mod config;
pub mod flight;
pub mod kinematics;
pub mod messages;
pub mod realtime;
pub mod services;
pub mod udp;
