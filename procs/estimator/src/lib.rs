//! The estimator: from the ball's detections and the camera's poses to the ball's trajectory and
//! where to catch it (paper section V).
//!
//! The process subscribes to the detector's detections and the controller's robot state (which
//! gives the camera pose at each exposure), and publishes an estimate after every frame while the
//! throw is being refined. This library holds the algorithm, free of the bus and of clocks: a
//! [`Measurement`] carries its own time and camera pose, and [`PaperEstimator::update`] takes the
//! current time as an argument. One update (a Levenberg–Marquardt refinement warm-started from the
//! previous estimate, the reliability test, the rolling test and the catch prediction) is meant to
//! fit within a frame period at 140 fps; `benches/refine.rs` measures it.
//!
//! - [`measurement`]: one measurement and its optical ray (eq. 7, 8, 11);
//! - [`linear`]: the linear start on the drag-free parabola (V-A, eq. 8–9);
//! - [`refine`]: Levenberg–Marquardt on the reprojection error with drag and bounce (V-B,
//!   eq. 10–13) and the statistical reliability test (V-C);
//! - [`rolling`]: the rolling hypothesis on the floor (V-D);
//! - [`catch`]: the catch plane, the goal line and the end of refinement;
//! - [`select`]: the paper's catch point selection along the path with the arm's kinematics
//!   and its time scaling (V-E);
//! - [`paper`]: the paper's estimator, which combines them.
//!
//! The ballistic model itself (eq. 9, 12, 13) is `shared_types::flight`, shared with the
//! controller.
#![warn(missing_docs)]

pub mod catch;
pub mod linear;
pub mod measurement;
pub mod paper;
pub mod refine;
pub mod rolling;
pub mod select;

pub use measurement::Measurement;
pub use paper::{Estimate, PaperConfig, PaperEstimator};
