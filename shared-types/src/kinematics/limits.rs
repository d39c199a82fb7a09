//! Limits of the cell's axes: checks for the controller and the emulator, clamping and velocity
//! scaling, and the validation of a configured model.

use super::{AXES, JointVector, SmartSixOnTrack, TRACK_INDEX};
use std::fmt;

/// Which limited quantity a [`LimitViolation`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LimitedQuantity {
    /// Joint angle or track position.
    Position,
    /// Joint or track speed.
    Velocity,
    /// Joint or track acceleration.
    Acceleration,
}

impl LimitedQuantity {
    fn name(self) -> &'static str {
        match self {
            Self::Position => "position",
            Self::Velocity => "velocity",
            Self::Acceleration => "acceleration",
        }
    }

    /// Unit of this quantity on an axis (1-based, axis 7 is the track).
    fn unit(self, axis: usize) -> &'static str {
        let linear = axis == TRACK_INDEX + 1;
        match (self, linear) {
            (Self::Position, false) => "rad",
            (Self::Position, true) => "m",
            (Self::Velocity, false) => "rad/s",
            (Self::Velocity, true) => "m/s",
            (Self::Acceleration, false) => "rad/s²",
            (Self::Acceleration, true) => "m/s²",
        }
    }
}

/// The error of [`SmartSixOnTrack::check_positions`], [`SmartSixOnTrack::check_velocities`] and
/// [`SmartSixOnTrack::check_accelerations`]: the first axis whose value lies outside
/// `[allowed_min, allowed_max]` (a NaN lies outside every range).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimitViolation {
    /// Axis number as the C4G numbers them: 1–6 the joints, 7 the track.
    pub axis: usize,
    /// What was checked.
    pub quantity: LimitedQuantity,
    /// The offending value (rad, m, or their rates).
    pub value: f64,
    /// Lowest allowed value.
    pub allowed_min: f64,
    /// Highest allowed value.
    pub allowed_max: f64,
}

impl fmt::Display for LimitViolation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let unit = self.quantity.unit(self.axis);
        write!(
            f,
            "axis {} {} {} {unit} outside [{}, {}] {unit}",
            self.axis,
            self.quantity.name(),
            self.value,
            self.allowed_min,
            self.allowed_max
        )
    }
}

impl std::error::Error for LimitViolation {}

/// Why a configured [`SmartSixOnTrack`] is unusable ([`SmartSixOnTrack::validate`]).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ModelConfigError {
    /// A length, angle or limit is NaN or infinite.
    #[error("robot model: {field} of axis {axis} is not finite")]
    NotFinite {
        /// Axis number (1–7) the field belongs to; 0 for the mounting poses.
        axis: usize,
        /// Name of the field.
        field: &'static str,
    },
    /// A position range is empty or inverted.
    #[error("robot model: axis {axis} position range [{min}, {max}] is empty")]
    EmptyRange {
        /// Axis number (1–7).
        axis: usize,
        /// Configured lower limit.
        min: f64,
        /// Configured upper limit.
        max: f64,
    },
    /// A velocity or acceleration limit is zero or negative.
    #[error("robot model: axis {axis} {quantity} limit {value} must be positive")]
    NonPositiveRate {
        /// Axis number (1–7).
        axis: usize,
        /// "velocity" or "acceleration".
        quantity: &'static str,
        /// Configured value.
        value: f64,
    },
}

impl SmartSixOnTrack {
    /// Checks that every length, range and rate of the model is usable.
    pub fn validate(&self) -> Result<(), ModelConfigError> {
        for (i, row) in self.dh.iter().enumerate() {
            let fields = [
                ("DH d", row.d_m),
                ("DH a", row.a_m),
                ("DH alpha", row.alpha_rad),
                ("DH theta offset", row.theta_offset_rad),
            ];
            for (field, value) in fields {
                if !value.is_finite() {
                    return Err(ModelConfigError::NotFinite { axis: i + 1, field });
                }
            }
        }
        let mount = self.world_from_track_zero;
        let camera = self.camera;
        let mut mounting = mount
            .translation_m
            .iter()
            .chain(&mount.roll_pitch_yaw_rad)
            .chain([
                &camera.offset_along_approach_m,
                &camera.roll_about_approach_rad,
            ]);
        if mounting.any(|value| !value.is_finite()) {
            return Err(ModelConfigError::NotFinite {
                axis: 0,
                field: "mounting pose",
            });
        }
        let (min, max) = (self.position_min(), self.position_max());
        let (velocity, acceleration) = (self.velocity_max(), self.acceleration_max());
        for i in 0..AXES {
            let axis = i + 1;
            let fields = [
                ("position min", min[i]),
                ("position max", max[i]),
                ("velocity limit", velocity[i]),
                ("acceleration limit", acceleration[i]),
            ];
            for (field, value) in fields {
                if !value.is_finite() {
                    return Err(ModelConfigError::NotFinite { axis, field });
                }
            }
            if min[i] >= max[i] {
                return Err(ModelConfigError::EmptyRange {
                    axis,
                    min: min[i],
                    max: max[i],
                });
            }
            for (quantity, value) in [("velocity", velocity[i]), ("acceleration", acceleration[i])]
            {
                if value <= 0.0 {
                    return Err(ModelConfigError::NonPositiveRate {
                        axis,
                        quantity,
                        value,
                    });
                }
            }
        }
        Ok(())
    }

    /// Checks `q_min ≤ q ≤ q_max` on every axis.
    pub fn check_positions(&self, q: &JointVector) -> Result<(), LimitViolation> {
        check_within(
            q,
            &self.position_min(),
            &self.position_max(),
            LimitedQuantity::Position,
        )
    }

    /// Checks `|q̇ᵢ| ≤ q̇_max,i` on every axis.
    pub fn check_velocities(&self, q_dot: &JointVector) -> Result<(), LimitViolation> {
        let max = self.velocity_max();
        check_within(q_dot, &-max, &max, LimitedQuantity::Velocity)
    }

    /// Checks `|q̈ᵢ| ≤ q̈_max,i` on every axis.
    pub fn check_accelerations(&self, q_ddot: &JointVector) -> Result<(), LimitViolation> {
        let max = self.acceleration_max();
        check_within(q_ddot, &-max, &max, LimitedQuantity::Acceleration)
    }

    /// `q` with every axis clamped into its position range (a NaN stays NaN).
    pub fn clamp_positions(&self, q: &JointVector) -> JointVector {
        let (min, max) = (self.position_min(), self.position_max());
        // max/min rather than f64::clamp, which panics on an inverted range.
        q.zip_zip_map(&min, &max, |value, lo, hi| value.max(lo).min(hi))
    }

    /// Largest factor `s ∈ (0, 1]` such that `s · q̇` respects every velocity limit: scaling the
    /// whole vector keeps the direction of motion in joint space (and so the Cartesian path, to
    /// first order). Returns 0 if `q̇` holds a NaN or an infinity.
    pub fn velocity_scale(&self, q_dot: &JointVector) -> f64 {
        let max = self.velocity_max();
        let mut scale = 1.0_f64;
        for (value, limit) in q_dot.iter().zip(max.iter()) {
            if !value.is_finite() {
                return 0.0;
            }
            if value.abs() > *limit {
                scale = scale.min(limit / value.abs());
            }
        }
        scale
    }
}

fn check_within(
    value: &JointVector,
    min: &JointVector,
    max: &JointVector,
    quantity: LimitedQuantity,
) -> Result<(), LimitViolation> {
    for i in 0..AXES {
        // Written so that a NaN fails the test.
        if !(value[i] >= min[i] && value[i] <= max[i]) {
            return Err(LimitViolation {
                axis: i + 1,
                quantity,
                value: value[i],
                allowed_min: min[i],
                allowed_max: max[i],
            });
        }
    }
    Ok(())
}
