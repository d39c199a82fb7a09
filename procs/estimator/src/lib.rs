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
//! Three implementations share one interface, [`TrajectoryEstimator`], and the process runs the
//! one named by `--impl`: `paper` ([`PaperEstimator`]), `linear` (the drag-free baseline,
//! [`LinearEstimator`]) and `ekf` (an extended Kalman filter, [`EkfEstimator`]);
//! `benches/implementations.rs` times them side by side.
//!
//! - [`measurement`]: one measurement and its optical ray (eq. 7, 8, 11);
//! - [`linear`]: the linear start on the drag-free parabola (V-A, eq. 8–9);
//! - [`refine`]: Levenberg–Marquardt on the reprojection error with drag and bounce (V-B,
//!   eq. 10–13), beyond the paper with the spin and the throw's own bounce among the unknowns,
//!   and the statistical reliability test (V-C);
//! - [`rolling`]: the rolling hypothesis on the floor (V-D);
//! - [`catch`]: the catch plane, the goal line and the end of refinement;
//! - [`select`]: the paper's catch point selection along the path with the arm's kinematics
//!   and its time scaling (V-E);
//! - [`paper`]: the paper's estimator, which combines them;
//! - [`trajectory`]: the interface every implementation offers, and choosing one by name;
//! - [`baseline`]: the drag-free least-squares baseline (`linear`);
//! - [`ekf`]: an extended Kalman filter with drag and bounce (`ekf`);
//! - [`rewind`]: the flight integrated backwards, for the filter's `p₀`, `v₀`;
//! - [`covariance`]: the uncertainty of `p₀`, `v₀` and of the catch point (beyond the paper);
//! - [`pose`]: the camera pose at an exposure, interpolated from the robot state stream;
//! - [`stream`]: detections and robot states in, measurements and estimates out: what the
//!   process runs, without the bus;
//! - [`calibrate`]: the bounce model's `K_b`, `b_b` fitted from ground-truth logs.
//!
//! The ballistic model itself (eq. 9, 12, 13) is `shared_types::flight`, shared with the
//! controller.
#![warn(missing_docs)]

pub mod baseline;
pub mod calibrate;
pub mod catch;
pub mod covariance;
pub mod ekf;
pub mod linear;
pub mod measurement;
pub mod paper;
pub mod pose;
pub mod refine;
pub mod rewind;
pub mod rolling;
pub mod select;
pub mod stream;
pub mod trajectory;

pub use baseline::{LinearEstimator, LinearEstimatorConfig};
pub use ekf::{EkfConfig, EkfEstimator};
pub use measurement::Measurement;
pub use paper::{Estimate, PaperConfig, PaperEstimator};
pub use trajectory::{EstimatorsConfig, Implementation, TrajectoryEstimator, build};
