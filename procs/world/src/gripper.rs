//! The two-finger gripper: its closing motion, the capture volume its fingers give, the judgement
//! of a catch, and its body for contacts.
//!
//! The gripper frame is the camera frame (the camera sits at the centre of the gripper base,
//! optical axis z = approach axis). The fingers close along x, symmetric about the approach
//! axis; the palm is the plane `z = palm_offset_m` between them and the fingertips lie
//! `finger_length_m` further out. The grasp centre is `(0, 0, grasp_offset_m)`.
//!
//! Capture volume, for a ball of radius r: the box of ball-centre positions where the open
//! fingers would close around the ball,
//! - across the fingers `|x| ≤ opening/2 − r` (the ball fits between the open fingers),
//! - along them `|y| ≤ finger_width/2` (the pads reach the ball's equator),
//! - along the approach axis `palm + r ≤ z ≤ tips − r/2` (in front of the palm, at least half
//!   between the fingertips).
//!
//! With the defaults and the paper's 8.5 cm ball this is ±2.75 cm × ±2.5 cm × [11.0, 16.1] cm:
//! a few centimetres around the grasp centre at 12 cm.
//!
//! The judgement ([`judge_closure`]), when the fingers finish closing: caught iff the ball's
//! centre is inside the capture volume and its speed relative to the gripper is at most
//! `max_relative_speed_mps`; otherwise the reason.

use crate::collision::Capsule;
use nalgebra::Vector3;
use shared_types::messages::{GripperAction, ThrowOutcome};
use thiserror::Error;

/// The gripper's geometry and timing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperConfig {
    /// Time from fully open to fully closed (s); default 0.05, the controller's
    /// `gripper_closing_secs`.
    pub closing_secs: f64,
    /// Grasp centre along the optical axis from the camera origin (m); default 0.12, the
    /// controller's `grasp_offset_m`.
    pub grasp_offset_m: f64,
    /// Gap between the finger pads when open (m); default 0.14.
    pub opening_m: f64,
    /// Width of a finger across the closing direction (m); default 0.05.
    pub finger_width_m: f64,
    /// Thickness of a finger along the closing direction (m); default 0.02.
    pub finger_thickness_m: f64,
    /// Distance of the palm plane from the camera origin along z (m); default 0.0675, so a ball
    /// at the grasp centre clears it by 5 mm.
    pub palm_offset_m: f64,
    /// Palm to fingertips (m); default 0.115.
    pub finger_length_m: f64,
    /// Radius of the gripper housing between the flange and the palm (m); default 0.045.
    pub housing_radius_m: f64,
    /// Fastest ball, relative to the gripper, that closing fingers hold (m/s); default 8: the
    /// paper's throws reach a nearly still gripper at 5–7 m/s and its gripper held them.
    pub max_relative_speed_mps: f64,
    /// Normal restitution of a ball on the padded palm; default 0.1.
    pub palm_restitution: f64,
    /// Normal restitution of a ball on the fingers, the housing and the arm; default 0.6.
    pub body_restitution: f64,
}

impl Default for GripperConfig {
    fn default() -> Self {
        Self {
            closing_secs: 0.05,
            grasp_offset_m: 0.12,
            opening_m: 0.14,
            finger_width_m: 0.05,
            finger_thickness_m: 0.02,
            palm_offset_m: 0.0675,
            finger_length_m: 0.115,
            housing_radius_m: 0.045,
            max_relative_speed_mps: 8.0,
            palm_restitution: 0.1,
            body_restitution: 0.6,
        }
    }
}

/// Why a gripper configuration is unusable.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum GripperConfigError {
    /// A length, time or speed is not positive and finite.
    #[error("gripper: {name} = {value} must be positive and finite")]
    NotPositive {
        /// The field.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A restitution lies outside [0, 1].
    #[error("gripper: {name} = {value} must lie in [0, 1]")]
    Restitution {
        /// The field.
        name: &'static str,
        /// Its value.
        value: f64,
    },
}

impl GripperConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// See [`GripperConfigError`].
    pub fn validate(&self) -> Result<(), GripperConfigError> {
        let positive = [
            ("closing_secs", self.closing_secs),
            ("grasp_offset_m", self.grasp_offset_m),
            ("opening_m", self.opening_m),
            ("finger_width_m", self.finger_width_m),
            ("finger_thickness_m", self.finger_thickness_m),
            ("palm_offset_m", self.palm_offset_m),
            ("finger_length_m", self.finger_length_m),
            ("housing_radius_m", self.housing_radius_m),
            ("max_relative_speed_mps", self.max_relative_speed_mps),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(GripperConfigError::NotPositive { name, value });
            }
        }
        for (name, value) in [
            ("palm_restitution", self.palm_restitution),
            ("body_restitution", self.body_restitution),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return Err(GripperConfigError::Restitution { name, value });
            }
        }
        Ok(())
    }

    /// The grasp centre in the gripper frame (m).
    #[must_use]
    pub fn grasp_centre(&self) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, self.grasp_offset_m)
    }

    /// The capture volume for a ball of `ball_radius_m` (see the module docs).
    #[must_use]
    pub fn capture_volume(&self, ball_radius_m: f64) -> CaptureVolume {
        CaptureVolume {
            half_x_m: self.opening_m / 2.0 - ball_radius_m,
            half_y_m: self.finger_width_m / 2.0,
            z_min_m: self.palm_offset_m + ball_radius_m,
            z_max_m: self.palm_offset_m + self.finger_length_m - ball_radius_m / 2.0,
        }
    }

    /// The fingers as capsules in the gripper frame at a closure (0 open, 1 closed): each finger
    /// is two rods at the edges of its width, from the palm to the tip.
    #[must_use]
    pub fn finger_capsules(&self, closure: f64) -> [Capsule; 4] {
        let r = self.finger_thickness_m / 2.0;
        let x = (self.opening_m * (1.0 - closure.clamp(0.0, 1.0))) / 2.0 + r;
        let y = (self.finger_width_m / 2.0 - r).max(0.0);
        let (z0, z1) = (
            self.palm_offset_m,
            self.palm_offset_m + self.finger_length_m,
        );
        let rod = |x: f64, y: f64| Capsule::new(Vector3::new(x, y, z0), Vector3::new(x, y, z1), r);
        [rod(x, y), rod(x, -y), rod(-x, y), rod(-x, -y)]
    }

    /// The housing behind the palm, back to the flange, in the gripper frame. Its front cap
    /// stays a radius behind the palm face, which covers it: a ball coming in between the
    /// fingers meets the padded palm, not the housing.
    #[must_use]
    pub fn housing_capsule(&self, camera_behind_flange_m: f64) -> Capsule {
        let r = self.housing_radius_m;
        Capsule::new(
            Vector3::new(0.0, 0.0, -camera_behind_flange_m),
            Vector3::new(
                0.0,
                0.0,
                (self.palm_offset_m - 2.0 * r).max(-camera_behind_flange_m),
            ),
            r,
        )
    }

    /// Whether a ball centre (gripper frame) lies in the space the open fingers enclose: across
    /// them within the opening, along them within their width, from the palm to the tips.
    #[must_use]
    pub fn between_fingers(&self, ball_in_gripper: &Vector3<f64>) -> bool {
        let tips = self.palm_offset_m + self.finger_length_m;
        ball_in_gripper.x.abs() <= self.opening_m / 2.0
            && ball_in_gripper.y.abs() <= self.finger_width_m / 2.0
            && (self.palm_offset_m..=tips).contains(&ball_in_gripper.z)
    }

    /// Half extents of the palm face (x, y) in the gripper frame (m).
    #[must_use]
    pub fn palm_half_extent(&self) -> (f64, f64) {
        (
            self.opening_m / 2.0 + self.finger_thickness_m,
            self.finger_width_m / 2.0,
        )
    }
}

/// Ball-centre positions, gripper frame, where closing fingers hold the ball.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CaptureVolume {
    /// Largest |x| (m).
    pub half_x_m: f64,
    /// Largest |y| (m).
    pub half_y_m: f64,
    /// Smallest z (m).
    pub z_min_m: f64,
    /// Largest z (m).
    pub z_max_m: f64,
}

impl CaptureVolume {
    /// Whether a ball centre (gripper frame) lies inside.
    #[must_use]
    pub fn contains(&self, ball_in_gripper: &Vector3<f64>) -> bool {
        ball_in_gripper.x.abs() <= self.half_x_m
            && ball_in_gripper.y.abs() <= self.half_y_m
            && (self.z_min_m..=self.z_max_m).contains(&ball_in_gripper.z)
    }

    /// The point of the volume's centre line (x = y = 0) nearest to the box's middle (m).
    fn middle(&self) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, 0.5 * (self.z_min_m + self.z_max_m))
    }
}

/// What the ball was doing when the fingers finished closing, in the gripper frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallAtClosure {
    /// Ball centre (m).
    pub ball_in_gripper: Vector3<f64>,
    /// Ball velocity relative to the gripper (m/s).
    pub relative_velocity_in_gripper: Vector3<f64>,
    /// Whether the centre was inside the capture volume at any step before.
    pub was_inside_before: bool,
    /// Whether the ball hit the fingers' outside, the housing or the arm before.
    pub knocked: bool,
}

/// The judgement of one closure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Judgement {
    /// The outcome (never [`ThrowOutcome::Released`], [`ThrowOutcome::NeverClosed`] or
    /// [`ThrowOutcome::OutOfReach`]: those are the cell's).
    pub outcome: ThrowOutcome,
    /// Ball centre relative to the grasp centre, gripper frame (m).
    pub ball_from_grasp_centre: Vector3<f64>,
    /// Speed relative to the gripper (m/s).
    pub relative_speed_mps: f64,
}

/// Judges a closure (see the module docs):
/// 1. centre inside the capture volume: [`ThrowOutcome::Caught`] if the relative speed is at
///    most the limit, else [`ThrowOutcome::TooFast`];
/// 2. the ball had been knocked by the gripper or the arm: [`ThrowOutcome::KnockedAway`];
/// 3. it had been inside and left: [`ThrowOutcome::ClosedLate`];
/// 4. it is still coming, on a line of relative motion that crosses the volume:
///    [`ThrowOutcome::ClosedEarly`];
/// 5. otherwise [`ThrowOutcome::OutsideVolume`].
#[must_use]
pub fn judge_closure(
    config: &GripperConfig,
    ball_radius_m: f64,
    ball: &BallAtClosure,
) -> Judgement {
    let volume = config.capture_volume(ball_radius_m);
    let p = ball.ball_in_gripper;
    let v = ball.relative_velocity_in_gripper;
    let speed = v.norm();
    let outcome = if volume.contains(&p) {
        if speed <= config.max_relative_speed_mps {
            ThrowOutcome::Caught
        } else {
            ThrowOutcome::TooFast
        }
    } else if ball.knocked {
        ThrowOutcome::KnockedAway
    } else if ball.was_inside_before {
        ThrowOutcome::ClosedLate
    } else if will_cross(&volume, &p, &v) {
        ThrowOutcome::ClosedEarly
    } else {
        ThrowOutcome::OutsideVolume
    };
    Judgement {
        outcome,
        ball_from_grasp_centre: p - config.grasp_centre(),
        relative_speed_mps: speed,
    }
}

/// Whether the straight line `p + v·t`, t > 0, passes through the volume: the slab test.
fn will_cross(volume: &CaptureVolume, p: &Vector3<f64>, v: &Vector3<f64>) -> bool {
    let middle = volume.middle();
    let lo = Vector3::new(-volume.half_x_m, -volume.half_y_m, volume.z_min_m);
    let hi = Vector3::new(volume.half_x_m, volume.half_y_m, volume.z_max_m);
    let (mut t_in, mut t_out) = (0.0_f64, f64::INFINITY);
    for k in 0..3 {
        if v[k] == 0.0 {
            if p[k] < lo[k] || p[k] > hi[k] {
                return false;
            }
            continue;
        }
        let (a, b) = ((lo[k] - p[k]) / v[k], (hi[k] - p[k]) / v[k]);
        t_in = t_in.max(a.min(b));
        t_out = t_out.min(a.max(b));
    }
    // Moving towards the volume's middle, and the slabs overlap ahead.
    (middle - p).dot(v) > 0.0 && t_in <= t_out
}

/// How the fingers are moving.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Motion {
    Still,
    Closing,
    Opening,
}

/// The fingers' state on the virtual clock.
#[derive(Debug, Clone)]
pub struct Gripper {
    config: GripperConfig,
    closure: f64,
    motion: Motion,
}

/// Why a gripper could not be advanced.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum GripperAdvanceError {
    /// The step is negative or not finite.
    #[error("gripper: cannot advance by {dt_s} s")]
    BadStep {
        /// Step asked for (s).
        dt_s: f64,
    },
}

impl Gripper {
    /// An open gripper.
    ///
    /// # Errors
    /// See [`GripperConfigError`].
    pub fn new(config: GripperConfig) -> Result<Self, GripperConfigError> {
        config.validate()?;
        Ok(Self {
            config,
            closure: 0.0,
            motion: Motion::Still,
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &GripperConfig {
        &self.config
    }

    /// 0 open, 1 closed.
    #[must_use]
    pub fn closure(&self) -> f64 {
        self.closure
    }

    /// Whether the fingers are closing now.
    #[must_use]
    pub fn is_closing(&self) -> bool {
        self.motion == Motion::Closing
    }

    /// Starts closing or opening from where the fingers are.
    pub fn command(&mut self, action: GripperAction) {
        self.motion = match action {
            GripperAction::Close if self.closure < 1.0 => Motion::Closing,
            GripperAction::Open if self.closure > 0.0 => Motion::Opening,
            _ => Motion::Still,
        };
    }

    /// Advances the fingers by `dt_s`; returns the time into the step (s) at which they finished
    /// closing, if they did in this step.
    ///
    /// # Errors
    /// [`GripperAdvanceError::BadStep`] for a negative or non-finite step.
    pub fn advance(&mut self, dt_s: f64) -> Result<Option<f64>, GripperAdvanceError> {
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(GripperAdvanceError::BadStep { dt_s });
        }
        let rate = 1.0 / self.config.closing_secs;
        match self.motion {
            Motion::Still => Ok(None),
            Motion::Closing => {
                let left_s = (1.0 - self.closure) / rate;
                if left_s <= dt_s {
                    self.closure = 1.0;
                    self.motion = Motion::Still;
                    Ok(Some(left_s))
                } else {
                    self.closure += rate * dt_s;
                    Ok(None)
                }
            }
            Motion::Opening => {
                self.closure = (self.closure - rate * dt_s).max(0.0);
                if self.closure == 0.0 {
                    self.motion = Motion::Still;
                }
                Ok(None)
            }
        }
    }
}
