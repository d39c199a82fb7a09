//! Motor-side gear rotations ↔ joint units for the cell's seven axes.
//!
//! The model (the one the public C4G drivers use for arm axes, applied uniformly):
//! - each axis has a motor-side coordinate `θᵢ` (rad for a joint, m for the track) read from its
//!   motor position `mᵢ` (gear rotations) through its transmission ratio `kᵣ,ᵢ` and calibration
//!   constant `cᵢ` (the motor position at zero): `mᵢ = kᵣ,ᵢ·θᵢ/(2π) + cᵢ` for a joint,
//!   `mᵢ = kᵣ,ᵢ·θᵢ + cᵢ` for the track (`kᵣ` in gear rotations per joint revolution, or per
//!   metre);
//! - the wrist motors are coupled: axis 5's transmission runs through axis 4, axis 6's through
//!   4 and 5, with the kinematic influence coefficients of the init packet:
//!   `q₄ = θ₄`, `q₅ = θ₅ + k₅₄·θ₄`, `q₆ = θ₆ + k₆₅·θ₅ + k₆₄·θ₄`; every other axis is `qᵢ = θᵢ`.
//!
//! Inverting the coupling gives `θ₅ = q₅ − k₅₄·q₄`, `θ₆ = q₆ − k₆₅·q₅ + (k₆₅·k₅₄ − k₆₄)·q₄`.
//! Velocities follow the same linear map without the calibration offsets.

use super::{InitPacket, NOT_OPEN};
use crate::kinematics::{AXES, TRACK_INDEX};
use std::f64::consts::TAU;

/// Index in an arm's kinematic-influence array of k₅₄, k₆₄ and k₆₅.
const K54_INDEX: usize = 3;
const K64_INDEX: usize = 4;
const K65_INDEX: usize = 5;

/// Transmission of the cell's seven axes: arm 1 axes 1–6 (the Smart-Six) and arm 1 axis 7 (the
/// track), as the init packet gives them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellTransmission {
    /// `kᵣ` of each axis: gear rotations per joint revolution (per metre for the track).
    pub transmission_ratio: [f64; AXES],
    /// `c` of each axis: motor position at joint zero, gear rotations.
    pub calibration_rev: [f64; AXES],
    /// Influence of axis 4 on axis 5.
    pub k54: f64,
    /// Influence of axis 4 on axis 6.
    pub k64: f64,
    /// Influence of axis 5 on axis 6.
    pub k65: f64,
}

/// Why the init packet does not describe the cell's seven axes.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum TransmissionError {
    /// One of arm 1's axes 1–7 is not in open mode.
    #[error("C4G init packet: arm 1 axis {axis} is not open")]
    AxisNotOpen {
        /// Axis number, 1-based.
        axis: usize,
    },
    /// A transmission ratio is zero, NaN or infinite.
    #[error("C4G init packet: arm 1 axis {axis} transmission ratio {value} is unusable")]
    BadRatio {
        /// Axis number, 1-based.
        axis: usize,
        /// Ratio received.
        value: f64,
    },
    /// A calibration constant is NaN or infinite.
    #[error("C4G init packet: arm 1 axis {axis} calibration constant {value} is not finite")]
    BadCalibration {
        /// Axis number, 1-based.
        axis: usize,
        /// Constant received.
        value: f64,
    },
    /// A wrist coupling coefficient is NaN or infinite.
    #[error("C4G init packet: kinematic influence coefficient {name} = {value} is not finite")]
    BadCoupling {
        /// "k54", "k64" or "k65".
        name: &'static str,
        /// Coefficient received.
        value: f64,
    },
}

impl CellTransmission {
    /// Reads arm 1's axes 1–7 from an init packet.
    pub fn from_init_packet(init: &InitPacket) -> Result<Self, TransmissionError> {
        let arm = 0;
        let mut transmission_ratio = [0.0; AXES];
        let mut calibration_rev = [0.0; AXES];
        for i in 0..AXES {
            let axis = i + 1;
            if init.open_index(arm + 1, axis).is_none() {
                return Err(TransmissionError::AxisNotOpen { axis });
            }
            let ratio = f64::from(init.transmission_ratios[arm][i]);
            if !ratio.is_finite() || ratio == 0.0 {
                return Err(TransmissionError::BadRatio { axis, value: ratio });
            }
            let calibration = f64::from(init.calibration_constants_rev[arm][i]);
            if !calibration.is_finite() {
                return Err(TransmissionError::BadCalibration {
                    axis,
                    value: calibration,
                });
            }
            transmission_ratio[i] = ratio;
            calibration_rev[i] = calibration;
        }
        let coupling = |name, index: usize| {
            let value = f64::from(init.kinematic_influence[arm][index]);
            if value.is_finite() {
                Ok(value)
            } else {
                Err(TransmissionError::BadCoupling { name, value })
            }
        };
        Ok(Self {
            transmission_ratio,
            calibration_rev,
            k54: coupling("k54", K54_INDEX)?,
            k64: coupling("k64", K64_INDEX)?,
            k65: coupling("k65", K65_INDEX)?,
        })
    }

    /// Writes these values into arm 1 of an init packet and opens axes 1–7 at open indices 0–6
    /// (what the emulator announces); `open_axes` becomes at least 7.
    pub fn store_in(&self, init: &mut InitPacket) {
        let arm = 0;
        for i in 0..AXES {
            init.transmission_ratios[arm][i] = self.transmission_ratio[i] as f32;
            init.calibration_constants_rev[arm][i] = self.calibration_rev[i] as f32;
            init.open_axis_maps[arm][i] = i as i32;
        }
        for slot in init.open_axis_maps[arm].iter_mut().skip(AXES) {
            *slot = NOT_OPEN;
        }
        init.kinematic_influence[arm][K54_INDEX] = self.k54 as f32;
        init.kinematic_influence[arm][K64_INDEX] = self.k64 as f32;
        init.kinematic_influence[arm][K65_INDEX] = self.k65 as f32;
        init.open_axes = init.open_axes.max(AXES);
    }

    /// Motor positions (gear rotations) of joint positions `q` (rad, track in m).
    pub fn motor_from_joints(&self, q: &[f64; AXES]) -> [f64; AXES] {
        let theta = self.decouple(q);
        std::array::from_fn(|i| self.rev_of_motor_side(i, theta[i]) + self.calibration_rev[i])
    }

    /// Joint positions (rad, track in m) of motor positions `m` (gear rotations).
    pub fn joints_from_motor(&self, m: &[f64; AXES]) -> [f64; AXES] {
        let theta =
            std::array::from_fn(|i| self.motor_side_of_rev(i, m[i] - self.calibration_rev[i]));
        self.couple(&theta)
    }

    /// Motor rates (gear rotations per second) of joint rates `q̇` (rad/s, track m/s); multiply
    /// by the cycle time for the per-cycle velocities on the wire.
    pub fn motor_rates_from_joint_rates(&self, q_dot: &[f64; AXES]) -> [f64; AXES] {
        let theta_dot = self.decouple(q_dot);
        std::array::from_fn(|i| self.rev_of_motor_side(i, theta_dot[i]))
    }

    /// Joint rates (rad/s, track m/s) of motor rates (gear rotations per second).
    pub fn joint_rates_from_motor_rates(&self, m_dot: &[f64; AXES]) -> [f64; AXES] {
        let theta_dot = std::array::from_fn(|i| self.motor_side_of_rev(i, m_dot[i]));
        self.couple(&theta_dot)
    }

    /// Motor-side coordinate of axis i to gear rotations (no offset).
    fn rev_of_motor_side(&self, i: usize, theta: f64) -> f64 {
        let revolutions = if i == TRACK_INDEX { theta } else { theta / TAU };
        self.transmission_ratio[i] * revolutions
    }

    /// Gear rotations (no offset) to the motor-side coordinate of axis i.
    fn motor_side_of_rev(&self, i: usize, rev: f64) -> f64 {
        let revolutions = rev / self.transmission_ratio[i];
        if i == TRACK_INDEX {
            revolutions
        } else {
            revolutions * TAU
        }
    }

    /// `q = C·θ`: the wrist coupling.
    fn couple(&self, theta: &[f64; AXES]) -> [f64; AXES] {
        let mut q = *theta;
        q[4] = theta[4] + self.k54 * theta[3];
        q[5] = theta[5] + self.k65 * theta[4] + self.k64 * theta[3];
        q
    }

    /// `θ = C⁻¹·q`.
    fn decouple(&self, q: &[f64; AXES]) -> [f64; AXES] {
        let mut theta = *q;
        theta[4] = q[4] - self.k54 * q[3];
        theta[5] = q[5] - self.k65 * theta[4] - self.k64 * q[3];
        theta
    }
}
