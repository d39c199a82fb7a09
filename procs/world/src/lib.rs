//! The simulated cell: the ground truth monocatch is judged against, and the process
//! `monocatch-world` that runs it in real time.
//!
//! The cell ([`cell::Cell`]) is the ball, the arm behind its C4G controller ([`arm`],
//! [`emulator`]: the C4G side of C4G Open, fed bytes every 2 ms), the two-finger gripper
//! ([`gripper`]) with its catch judgement, contacts of the ball with the robot ([`collision`]),
//! and the 250 Hz motion-capture log ([`truth_log`]). It runs on a virtual clock, so a lockstep
//! evaluation drives it faster than real time; the process publishes its ground truth on the
//! truth service at every physics step and its events on the cell-events service, and takes
//! gripper commands from the controller.
//!
//! The ball flies under gravity, quadratic drag (eq. 12 of the paper), Magnus lift and spin decay;
//! it bounces on the floor through a rigid-sphere impulse model with Coulomb friction, slides,
//! rolls against rolling resistance along the curve its spin gives, and comes to rest. Every
//! throw draws its own coefficients, so no single model — in particular not the estimator's
//! eq. 12 with the linear bounce of eq. 13 — fits all throws. A TOML [`scenario`] describes what
//! varies, and [`throws`] turns it into reproducible throws: the same file and seed give the same
//! throws bit for bit.
//!
//! Time is always an argument (seconds); nothing here reads a clock. The world frame is the
//! robot base frame: z up, gravity (0, 0, −g), the floor the plane z = floor height, the thrower
//! towards +x.
//!
//! ```
//! use world::{BallPhysics, BallState, Trajectory, DEFAULT_STEP_S, MOCAP_PERIOD_S};
//! use nalgebra::Vector3;
//! let throw = BallState::flying(
//!     Vector3::new(6.5, 0.0, 1.8),
//!     Vector3::new(-5.8, 0.0, 3.6),
//!     Vector3::new(0.0, 15.0, 0.0), // backspin
//! );
//! let trajectory = Trajectory::simulate(BallPhysics::default(), throw, 0.0, 1.5, DEFAULT_STEP_S)?;
//! let at_one_second = trajectory.sample(1.0)?;
//! assert!(at_one_second.position_in_world.x < 1.5);
//! assert_eq!(trajectory.truth_log(MOCAP_PERIOD_S).count(), 376);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

pub mod aim;
pub mod arm;
pub mod ball;
pub mod cell;
pub mod collision;
pub mod contact;
pub mod dynamics;
pub mod emulator;
pub mod gripper;
pub mod scenario;
pub mod simulator;
pub mod spread;
pub mod throws;
pub mod trajectory;
pub mod truth_log;

pub use arm::{ArmConfig, ArmModel, JointTarget, ServoResponse};
pub use ball::{BallPhysics, BallState, ContactParams, Phase, PhysicsError};
pub use cell::{Cell, CellConfig};
pub use contact::{ImpactOutcome, ImpactRegime, floor_impact};
pub use emulator::{C4gEmulator, DeadlinePolicy, DriveOffReason, EmulatorConfig, EmulatorCounters};
pub use gripper::{GripperConfig, judge_closure};
pub use scenario::{Scenario, ScenarioError};
pub use simulator::{
    AdvanceError, BallEvent, BallEventKind, BallSimulator, DEFAULT_STEP_S, MAX_STEP_S,
    SimulatorCreateError,
};
pub use throws::{READY_WAIT_MAX_S, Throw, ThrowClass, ThrowError, ThrowGenerator};
pub use trajectory::{MOCAP_PERIOD_S, SampleError, Trajectory, TruthSample};
