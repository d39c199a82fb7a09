//! Kinematics of the cell's robot: a COMAU Smart-Six (six revolute joints) standing on a linear
//! track that carries its base along world y.
//!
//! Conventions (those of the whole system): world z up, origin on the floor below the zero of the
//! track; the joint vector is `q = [j1 … j6 in rad, track in m]`, numbered as the C4G numbers its
//! axes; the camera frame follows OpenCV (z = optical axis = the gripper's approach axis) and sits
//! at the centre of the gripper base.
//!
//! What is here, all allocation-free (fixed-size nalgebra types, `SMatrix<f64, 6, 7>` for the
//! Jacobian):
//! - [`SmartSixOnTrack`]: the model (standard DH table, joint and track limits, mounting poses),
//!   deserialisable from the configuration with the published defaults;
//! - forward kinematics ([`SmartSixOnTrack::world_from_flange`],
//!   [`SmartSixOnTrack::world_from_camera`]) and the 6×7 geometric Jacobian of the camera frame
//!   ([`SmartSixOnTrack::camera_jacobian`]), which eq. 24 of the paper pseudo-inverts;
//! - damped least-squares CLIK inverse kinematics ([`SmartSixOnTrack::clik`]), used for the
//!   catching-point selection of section V-E;
//! - the two quality indices that V-E combines convexly: [`SmartSixOnTrack::manipulability`] and
//!   [`SmartSixOnTrack::joint_limit_distance`];
//! - eq. 24, the weighted damped pseudo-inverse with its null-space term
//!   ([`SmartSixOnTrack::joint_velocities_for_camera_twist`]), and the gradient of the joint-limit
//!   index for that term;
//! - position, velocity and acceleration limit checks for the controller and the emulator.
//!
//! ```
//! use approx::assert_relative_eq;
//! use shared_types::kinematics::{JointVector, SmartSixOnTrack};
//!
//! let robot = SmartSixOnTrack::default();
//! let q = JointVector::from([0.1, 0.3, -1.2, 0.2, 0.7, -0.4, 0.25]);
//! // Moving the track by 10 cm moves the camera by 10 cm along world y, nothing else.
//! let mut q_moved = q;
//! q_moved[6] += 0.1;
//! let shift = robot.world_from_camera(&q_moved).translation.vector
//!     - robot.world_from_camera(&q).translation.vector;
//! assert_relative_eq!(shift, nalgebra::Vector3::new(0.0, 0.1, 0.0), epsilon = 1e-12);
//! ```

mod clik;
mod limits;
mod redundancy;

pub use clik::{ClikError, ClikOptions, ClikSolution, ClikTarget};
pub use limits::{LimitViolation, LimitedQuantity, ModelConfigError};
pub use redundancy::{TwistResolution, TwistResolutionError};

use nalgebra::{
    Isometry3, Matrix6, SMatrix, SVector, Translation3, UnitQuaternion, Vector3, Vector6,
};
use serde::{Deserialize, Serialize};
use std::f64::consts::FRAC_PI_2;

/// Number of revolute joints of the arm.
pub const ARM_JOINTS: usize = 6;
/// Number of axes of the cell: the six joints and the track.
pub const AXES: usize = 7;
/// Index of the track in a [`JointVector`] (axis 7 of the C4G).
pub const TRACK_INDEX: usize = 6;

/// `q = [j1 … j6 in rad, track in m]`.
pub type JointVector = SVector<f64, AXES>;

/// Geometric Jacobian of the camera frame, world coordinates: rows 0–2 map `q̇` to the linear
/// velocity of the camera origin (m/s), rows 3–5 to the angular velocity (rad/s); column 7 is the
/// track.
pub type CameraJacobian = SMatrix<f64, 6, AXES>;

/// One row of a standard Denavit–Hartenberg table: the transform from frame i−1 to frame i is
/// `Rz(θᵢ + θ_offset,ᵢ) · Tz(dᵢ) · Tx(aᵢ) · Rx(αᵢ)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DhRow {
    /// Offset along the previous z axis, metres.
    pub d_m: f64,
    /// Length along the common normal, metres.
    pub a_m: f64,
    /// Twist about the common normal, radians.
    pub alpha_rad: f64,
    /// Added to the joint value to obtain the DH angle θ, radians.
    pub theta_offset_rad: f64,
}

/// Limits of one revolute joint of the arm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmJointLimits {
    /// Lowest joint angle, radians.
    pub min_rad: f64,
    /// Highest joint angle, radians.
    pub max_rad: f64,
    /// Top speed (either direction), rad/s.
    pub max_velocity_rad_per_s: f64,
    /// Largest acceleration (either direction), rad/s².
    pub max_acceleration_rad_per_s2: f64,
}

/// Limits of the linear track (axis 7); a field left out of the configuration keeps its default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackLimits {
    /// Lowest track position, metres.
    pub min_m: f64,
    /// Highest track position, metres.
    pub max_m: f64,
    /// Top speed (either direction), m/s.
    pub max_velocity_m_per_s: f64,
    /// Largest acceleration (either direction), m/s².
    pub max_acceleration_m_per_s2: f64,
}

/// A rigid pose in the configuration: translation, then the rotation
/// `R = Rz(yaw) · Ry(pitch) · Rx(roll)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseConfig {
    /// Translation, metres.
    pub translation_m: [f64; 3],
    /// Roll (about x), pitch (about y), yaw (about z), radians.
    pub roll_pitch_yaw_rad: [f64; 3],
}

impl PoseConfig {
    /// The pose as an isometry.
    pub fn to_isometry(&self) -> Isometry3<f64> {
        let [x, y, z] = self.translation_m;
        let [roll, pitch, yaw] = self.roll_pitch_yaw_rad;
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_euler_angles(roll, pitch, yaw),
        )
    }
}

/// Where the camera sits on the flange.
///
/// `flange_from_camera = Tz(offset_along_approach_m) · Rz(roll_about_approach_rad)`: the camera
/// looks along the flange z axis (the approach axis of the gripper), from the centre of the
/// gripper base. A field left out of the configuration keeps its default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraMount {
    /// Distance from the flange to the camera's optical centre along the approach axis, metres.
    pub offset_along_approach_m: f64,
    /// Rotation of the camera about the approach axis relative to the flange frame, radians.
    pub roll_about_approach_rad: f64,
}

/// The robot of the cell: a COMAU Smart-Six on a linear track along world y.
///
/// Defaults (all overridable in the configuration, unknown keys refused):
/// - `dh`: the standard DH table of the Smart-Six 6-1.4 (d, a, α, θ offset):
///   (0.450, 0.150, −π/2, 0), (0, 0.590, 0, −π/2), (0, 0.130, −π/2, 0), (0.64707, 0, +π/2, 0),
///   (0, 0, −π/2, 0), (0.095, 0, 0, 0). At `q = 0` the upper arm is vertical, the forearm
///   horizontal towards +x and the flange's approach axis points along +x.
/// - `joints`: the manufacturer's ranges and top speeds, J1 ±170° 140°/s · J2 −85…+155° 160°/s ·
///   J3 −170…0° 170°/s · J4 ±210° 450°/s · J5 ±130° 375°/s · J6 ±2700° 550°/s. The brochure gives
///   no accelerations; we choose them so the main axes reach top speed in ≈ 0.35 s and the wrist
///   in ≈ 0.3 s (400, 450, 480, 1500, 1250, 1800 °/s²), which a 6 kg-payload arm sustains with a
///   light gripper.
/// - `track`: a 3 m stroke (−1.5…+1.5 m), 1.0 m/s and 2.0 m/s². The paper's track is much
///   slower than the joints: J1 alone sweeps the camera at ≈ 3 m/s at full reach.
/// - `world_from_track_zero`: the arm base 0.40 m above the floor, straight above the world
///   origin, facing +x (towards the thrower).
/// - `camera`: 0.10 m beyond the flange (adapter plus gripper base, the paper's Fig. 10), rolled
///   by +π/2 about the approach axis so that at `q = 0` image x points to world −y (right, seen
///   from behind the camera) and image y to world −z (down).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SmartSixOnTrack {
    /// Standard DH rows of joints 1–6.
    pub dh: [DhRow; ARM_JOINTS],
    /// Limits of joints 1–6.
    pub joints: [ArmJointLimits; ARM_JOINTS],
    /// Limits of the track.
    pub track: TrackLimits,
    /// Pose of the arm base frame (DH frame 0) in the world when the track is at 0.
    pub world_from_track_zero: PoseConfig,
    /// Camera mounting on the flange.
    pub camera: CameraMount,
}

impl Default for SmartSixOnTrack {
    fn default() -> Self {
        let dh = |d_m, a_m, alpha_rad, theta_offset_rad| DhRow {
            d_m,
            a_m,
            alpha_rad,
            theta_offset_rad,
        };
        let joint = |min_deg: f64, max_deg: f64, vel_deg: f64, acc_deg: f64| ArmJointLimits {
            min_rad: min_deg.to_radians(),
            max_rad: max_deg.to_radians(),
            max_velocity_rad_per_s: vel_deg.to_radians(),
            max_acceleration_rad_per_s2: acc_deg.to_radians(),
        };
        Self {
            dh: [
                dh(0.450, 0.150, -FRAC_PI_2, 0.0),
                dh(0.0, 0.590, 0.0, -FRAC_PI_2),
                dh(0.0, 0.130, -FRAC_PI_2, 0.0),
                dh(0.64707, 0.0, FRAC_PI_2, 0.0),
                dh(0.0, 0.0, -FRAC_PI_2, 0.0),
                dh(0.095, 0.0, 0.0, 0.0),
            ],
            joints: [
                joint(-170.0, 170.0, 140.0, 400.0),
                joint(-85.0, 155.0, 160.0, 450.0),
                joint(-170.0, 0.0, 170.0, 480.0),
                joint(-210.0, 210.0, 450.0, 1500.0),
                joint(-130.0, 130.0, 375.0, 1250.0),
                joint(-2700.0, 2700.0, 550.0, 1800.0),
            ],
            track: TrackLimits::default(),
            world_from_track_zero: PoseConfig {
                translation_m: [0.0, 0.0, 0.40],
                roll_pitch_yaw_rad: [0.0, 0.0, 0.0],
            },
            camera: CameraMount::default(),
        }
    }
}

impl Default for TrackLimits {
    /// A 3 m stroke, 1.0 m/s, 2.0 m/s² (see [`SmartSixOnTrack`]).
    fn default() -> Self {
        Self {
            min_m: -1.5,
            max_m: 1.5,
            max_velocity_m_per_s: 1.0,
            max_acceleration_m_per_s2: 2.0,
        }
    }
}

impl Default for CameraMount {
    /// 0.10 m beyond the flange, rolled by +π/2 (see [`SmartSixOnTrack`]).
    fn default() -> Self {
        Self {
            offset_along_approach_m: 0.10,
            roll_about_approach_rad: FRAC_PI_2,
        }
    }
}

/// Frames of the kinematic chain in world coordinates: index 0 is the arm base (DH frame 0, moved
/// by the track), index i the DH frame of joint i, index 6 the flange.
pub type ChainFrames = [Isometry3<f64>; ARM_JOINTS + 1];

impl SmartSixOnTrack {
    /// Unit vector of the track's motion in the world: the track runs along world y.
    pub fn track_axis_in_world(&self) -> Vector3<f64> {
        Vector3::y()
    }

    /// Pose of the arm base (DH frame 0) in the world for a track position.
    pub fn world_from_base(&self, track_m: f64) -> Isometry3<f64> {
        Translation3::from(self.track_axis_in_world() * track_m)
            * self.world_from_track_zero.to_isometry()
    }

    /// The fixed pose of the camera in the flange frame (see [`CameraMount`]).
    pub fn flange_from_camera(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.0, 0.0, self.camera.offset_along_approach_m),
            UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                self.camera.roll_about_approach_rad,
            ),
        )
    }

    /// Pose of the flange in the arm base frame for joints 1–6 (the 6-joint arm alone):
    /// `base_T_flange = A₁(q₁) · … · A₆(q₆)`,
    /// `Aᵢ = Rz(qᵢ + θ_offset,ᵢ) · Tz(dᵢ) · Tx(aᵢ) · Rx(αᵢ)`.
    pub fn base_from_flange(&self, arm_joints_rad: &[f64; ARM_JOINTS]) -> Isometry3<f64> {
        let mut base_from_frame = Isometry3::identity();
        for (row, &q) in self.dh.iter().zip(arm_joints_rad) {
            base_from_frame *= dh_transform(row, q);
        }
        base_from_frame
    }

    /// World poses of every frame of the chain (see [`ChainFrames`]).
    pub fn chain_frames(&self, q: &JointVector) -> ChainFrames {
        let mut frames = [self.world_from_base(q[TRACK_INDEX]); ARM_JOINTS + 1];
        for i in 0..ARM_JOINTS {
            frames[i + 1] = frames[i] * dh_transform(&self.dh[i], q[i]);
        }
        frames
    }

    /// Forward kinematics of the flange:
    /// `world_T_flange(q) = world_T_base(q₇) · base_T_flange(q₁…q₆)`.
    pub fn world_from_flange(&self, q: &JointVector) -> Isometry3<f64> {
        self.chain_frames(q)[ARM_JOINTS]
    }

    /// Forward kinematics of the camera: `world_T_camera(q) = world_T_flange(q) · flange_T_camera`.
    pub fn world_from_camera(&self, q: &JointVector) -> Isometry3<f64> {
        self.world_from_flange(q) * self.flange_from_camera()
    }

    /// Geometric Jacobian of the camera frame in world coordinates, 6×7.
    ///
    /// For a revolute joint i, with `zᵢ₋₁` and `pᵢ₋₁` the axis and origin of DH frame i−1 in the
    /// world and `p_c` the camera origin: `Jᵢ = [zᵢ₋₁ × (p_c − pᵢ₋₁); zᵢ₋₁]`. For the track:
    /// `J₇ = [t; 0]`, t its unit direction. Then `[ṗ_c; ω_c] = J(q) · q̇` (the `J(q)` of eq. 24).
    pub fn camera_jacobian(&self, q: &JointVector) -> CameraJacobian {
        let frames = self.chain_frames(q);
        let camera_in_world = (frames[ARM_JOINTS] * self.flange_from_camera())
            .translation
            .vector;
        let mut jacobian = CameraJacobian::zeros();
        for (i, frame) in frames.iter().take(ARM_JOINTS).enumerate() {
            let axis = frame.rotation * Vector3::z();
            let linear = axis.cross(&(camera_in_world - frame.translation.vector));
            jacobian
                .fixed_view_mut::<6, 1>(0, i)
                .copy_from(&Vector6::new(
                    linear.x, linear.y, linear.z, axis.x, axis.y, axis.z,
                ));
        }
        let track = self.track_axis_in_world();
        jacobian
            .fixed_view_mut::<3, 1>(0, TRACK_INDEX)
            .copy_from(&track);
        jacobian
    }

    /// Manipulability measure `w_m(q) = √det(J(q) J(q)ᵀ)` of the camera Jacobian (the product of
    /// its singular values); zero at a singularity of the whole 7-axis chain.
    pub fn manipulability(&self, q: &JointVector) -> f64 {
        let jacobian = self.camera_jacobian(q);
        let gram: Matrix6<f64> = jacobian * jacobian.transpose();
        // Rounding can make the determinant of a singular Gram matrix slightly negative.
        gram.determinant().max(0.0).sqrt()
    }

    /// Distance from the joint limits, the measure of ref. \[32\] of the paper:
    /// `w_l(q) = −1/(2n) · Σᵢ ((qᵢ − q̄ᵢ) / (q_max,i − q_min,i))²`, with `q̄ᵢ` the middle of the
    /// range and n = 7 axes (the track included). It is 0 with every axis at mid-range and
    /// −1/8 with every axis at a limit; larger is better.
    pub fn joint_limit_distance(&self, q: &JointVector) -> f64 {
        let (min, max) = (self.position_min(), self.position_max());
        let sum: f64 = (0..AXES)
            .map(|i| {
                let middle = 0.5 * (min[i] + max[i]);
                ((q[i] - middle) / (max[i] - min[i])).powi(2)
            })
            .sum();
        -sum / (2.0 * AXES as f64)
    }

    /// Lower position limits of all axes (rad for joints, m for the track).
    pub fn position_min(&self) -> JointVector {
        self.per_axis(|j| j.min_rad, self.track.min_m)
    }

    /// Upper position limits of all axes (rad for joints, m for the track).
    pub fn position_max(&self) -> JointVector {
        self.per_axis(|j| j.max_rad, self.track.max_m)
    }

    /// Top speeds of all axes (rad/s for joints, m/s for the track).
    pub fn velocity_max(&self) -> JointVector {
        self.per_axis(
            |j| j.max_velocity_rad_per_s,
            self.track.max_velocity_m_per_s,
        )
    }

    /// Largest accelerations of all axes (rad/s² for joints, m/s² for the track).
    pub fn acceleration_max(&self) -> JointVector {
        self.per_axis(
            |j| j.max_acceleration_rad_per_s2,
            self.track.max_acceleration_m_per_s2,
        )
    }

    fn per_axis(&self, joint: impl Fn(&ArmJointLimits) -> f64, track: f64) -> JointVector {
        let mut out = JointVector::zeros();
        for (slot, limits) in out.iter_mut().zip(&self.joints) {
            *slot = joint(limits);
        }
        out[TRACK_INDEX] = track;
        out
    }
}

/// `Aᵢ(q) = Rz(q + θ_offset) · Tz(d) · Tx(a) · Rx(α)` as one isometry.
fn dh_transform(row: &DhRow, q: f64) -> Isometry3<f64> {
    let theta = q + row.theta_offset_rad;
    let (sin_theta, cos_theta) = theta.sin_cos();
    Isometry3::from_parts(
        Translation3::new(row.a_m * cos_theta, row.a_m * sin_theta, row.d_m),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), row.alpha_rad),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn zero_configuration_matches_the_hand_derived_geometry() {
        // At q = 0 the DH table puts the shoulder at (a₁, 0, d₁), the upper arm (a₂) vertical,
        // the elbow offset a₃ vertical too, the forearm d₄ and the flange d₆ along +x.
        let sut = SmartSixOnTrack::default();
        let world_from_camera = sut.world_from_camera(&JointVector::zeros());
        let expected_x = 0.150 + 0.64707 + 0.095 + 0.10;
        let expected_z = 0.40 + 0.450 + 0.590 + 0.130;
        assert_relative_eq!(
            world_from_camera.translation.vector,
            Vector3::new(expected_x, 0.0, expected_z),
            epsilon = 1e-12
        );
        let rotation = world_from_camera.rotation;
        assert_relative_eq!(rotation * Vector3::z(), Vector3::x(), epsilon = 1e-12);
        assert_relative_eq!(rotation * Vector3::y(), -Vector3::z(), epsilon = 1e-12);
        assert_relative_eq!(rotation * Vector3::x(), -Vector3::y(), epsilon = 1e-12);
    }
}
