//! What can go wrong with the cell, one error per operation.

use crate::arm::{ArmAdvanceError, ArmCreateError};
use crate::emulator::EmulatorCreateError;
use crate::gripper::{GripperAdvanceError, GripperConfigError};
use crate::scenario::ScenarioError;
use crate::simulator::{AdvanceError, SimulatorCreateError};
use crate::throws::ThrowError;
use shared_types::c4g::EncodeError;
use thiserror::Error;

/// Why a cell could not be made.
#[derive(Debug, Error)]
pub enum CellCreateError {
    /// The scenario does not validate.
    #[error("cell: {0}")]
    Scenario(#[from] ScenarioError),
    /// The arm configuration is unusable.
    #[error("cell: {0}")]
    Arm(#[from] ArmCreateError),
    /// The gripper configuration is unusable.
    #[error("cell: {0}")]
    Gripper(#[from] GripperConfigError),
    /// The emulator configuration is unusable.
    #[error("cell: {0}")]
    Emulator(#[from] EmulatorCreateError),
    /// The scenario's step is less than a nanosecond.
    #[error("cell: physics step {step_s} s is shorter than 1 ns")]
    Step {
        /// The scenario's step (s).
        step_s: f64,
    },
}

/// Why a throw could not begin.
#[derive(Debug, Error)]
pub enum BeginThrowError {
    /// The release time lies before the cell's time.
    #[error("cell: throw {index} released at {release_nanos} ns, before the cell's {now_nanos} ns")]
    InThePast {
        /// Throw index.
        index: u64,
        /// Release time asked for (ns).
        release_nanos: u64,
        /// The cell's time (ns).
        now_nanos: u64,
    },
    /// The scenario could not make the throw.
    #[error("cell: {0}")]
    Throw(#[from] ThrowError),
}

/// Why the cell could not advance.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CellAdvanceError {
    /// The time asked for lies before the cell's latest step.
    #[error("cell: cannot go back to {requested_nanos} ns from {now_nanos} ns")]
    Backwards {
        /// Time asked for (ns).
        requested_nanos: u64,
        /// The cell's time (ns).
        now_nanos: u64,
    },
    /// The arm model refused the step.
    #[error("cell: {0}")]
    Arm(#[from] ArmAdvanceError),
    /// The gripper refused the step.
    #[error("cell: {0}")]
    Gripper(#[from] GripperAdvanceError),
    /// The ball simulator refused the step.
    #[error("cell: ball: {0}")]
    Ball(#[from] AdvanceError),
    /// The ball's simulation could not start: at release, after a contact, or falling from the
    /// opened fingers.
    #[error("cell: ball simulation: {0}")]
    BallStart(#[from] SimulatorCreateError),
}

/// Why a C4G packet could not be produced.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum C4gPacketError {
    /// The cell could not advance to the packet's time.
    #[error("{0}")]
    Advance(#[from] CellAdvanceError),
    /// The buffer cannot hold the packet.
    #[error("{0}")]
    Encode(#[from] EncodeError),
}
