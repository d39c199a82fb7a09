//! The joint command never leaves the robot's limits.
//!
//! Every cycle the controller turns a desired joint velocity `q̇*` into the next command
//! `(q_{k+1}, q̇_{k+1})`, `q_{k+1} = q_k + q̇_{k+1}·Δt`, from the previous command `(q_k, q̇_k)`:
//!
//! 1. **Velocity**: `q̇*` is scaled as a whole, `s·q̇*` with the largest `s ≤ 1` that respects
//!    every axis' top speed, so the direction of motion in joint space (and, to first order, the
//!    camera's Cartesian direction) is kept.
//! 2. **Acceleration**: the change of the arm joints is scaled as a whole,
//!    `q̇_k + r·(s·q̇* − q̇_k)`, with the largest `r ≤ 1` such that
//!    `|q̇_{k+1,i} − q̇_{k,i}| ≤ q̈_max,i·Δt` on every joint, so the direction of the change is
//!    kept (clamping joints one by one would turn a wrist rotation into another one). The track
//!    is clamped on its own: a common factor would let the slow track (2 m/s²) throttle the
//!    whole arm; the path error this causes while it catches up is what eq. 20's feedback
//!    corrects.
//! 3. **Position**: each axis must be able to stop before its limit decelerating at its
//!    `q̈_max`. With `c = q̈_max·Δt`, the distance a discrete stop from `v` covers is at most
//!    `U(v) = v²/(2q̈_max) + v·Δt/2 + q̈_max·Δt²/8`, and `U(v − c) = U(v) − v·Δt` exactly, so a
//!    command with `U(q̇_{k+1}) ≤ d_k` (the distance left to the limit) keeps the next cycle's
//!    full-deceleration command feasible: the constraint can never trap the axis. Should rounding
//!    ever leave an axis with no feasible velocity, it decelerates towards rest at `q̈_max`.
//!
//! Non-finite desired velocities become a stop.

use shared_types::kinematics::{AXES, JointVector, SmartSixOnTrack, TRACK_INDEX};

/// A joint command: absolute position and velocity (mode 4 of the C4G).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointCommand {
    /// `q` (rad, track m).
    pub positions: JointVector,
    /// `q̇` (rad/s, track m/s).
    pub velocities: JointVector,
}

/// The next velocities every limit allows, axis by axis: `low ≤ q̇_{k+1} ≤ high`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityWindow {
    /// Lowest allowed velocity of each axis.
    pub low: JointVector,
    /// Highest allowed velocity of each axis.
    pub high: JointVector,
}

/// Applies the position, velocity and acceleration limits of a robot model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandLimiter {
    min: JointVector,
    max: JointVector,
    velocity_max: JointVector,
    acceleration_max: JointVector,
    cycle_secs: f64,
}

/// Relative margin on the braking distance, against rounding.
const BRAKING_MARGIN: f64 = 1e-9;

impl CommandLimiter {
    /// The limits of `robot` at a cycle of `cycle_secs`.
    pub fn new(robot: &SmartSixOnTrack, cycle_secs: f64) -> Self {
        Self {
            min: robot.position_min(),
            max: robot.position_max(),
            velocity_max: robot.velocity_max(),
            acceleration_max: robot.acceleration_max(),
            cycle_secs,
        }
    }

    /// The cycle `Δt` (s).
    pub fn cycle_secs(&self) -> f64 {
        self.cycle_secs
    }

    /// Largest speed from which axis `i` can still stop within `distance` (see the module docs):
    /// the positive root of `U(v) = d`, 0 when even a standstill's rounding term exceeds `d`.
    fn braking_speed(&self, i: usize, distance: f64) -> f64 {
        let a = self.acceleration_max[i];
        let dt = self.cycle_secs;
        let d = distance * (1.0 - BRAKING_MARGIN) - a * dt * dt / 8.0;
        if d <= 0.0 {
            return 0.0;
        }
        // v²/(2a) + v·dt/2 − d = 0  →  v = a·(−dt/2 + √(dt²/4 + 2d/a)).
        a * (-dt / 2.0 + (dt * dt / 4.0 + 2.0 * d / a).sqrt())
    }

    /// The next command from `previous` towards `desired_velocities`.
    pub fn limit(&self, previous: &JointCommand, desired_velocities: &JointVector) -> JointCommand {
        let desired = if desired_velocities.iter().all(|v| v.is_finite()) {
            *desired_velocities
        } else {
            JointVector::zeros()
        };
        // 1. Velocity: scale the whole vector.
        let mut speed_scale = 1.0_f64;
        for i in 0..AXES {
            if desired[i].abs() > self.velocity_max[i] {
                speed_scale = speed_scale.min(self.velocity_max[i] / desired[i].abs());
            }
        }
        let target = desired * speed_scale;
        // 2–3. Per-axis window of the next velocity: acceleration, speed and braking bounds.
        let window = self.window(previous, 1.0);
        let (low, high) = (window.low, window.high);
        // Arm joints: the largest common r ∈ [0, 1] with previous + r·(target − previous) inside
        // every window, so the arm's (and the camera's) direction of change is kept. The track
        // is clamped on its own.
        let change = target - previous.velocities;
        let mut ratio = 1.0_f64;
        for i in 0..TRACK_INDEX {
            let from = previous.velocities[i];
            if from < low[i] || from > high[i] {
                continue; // outside its own window: clamped below
            }
            if from + change[i] > high[i] {
                ratio = ratio.min((high[i] - from) / change[i]);
            } else if from + change[i] < low[i] {
                ratio = ratio.min((low[i] - from) / change[i]);
            }
        }
        let mut velocities = previous.velocities + change * ratio.max(0.0);
        velocities[TRACK_INDEX] = target[TRACK_INDEX];
        self.command_within(previous, &window, &velocities)
    }

    /// The window `[low, high]` of next velocities that respect every limit from `previous`
    /// (steps 2–3 of the module docs), the change of velocity within `acceleration_share` (at
    /// most 1) of each axis' acceleration limit. The braking bounds keep the full limit, so an
    /// axis is never trapped before its position limit; on an axis where they (or rounding)
    /// leave no feasible velocity the window is the single velocity that decelerates towards
    /// rest as hard as allowed.
    pub fn window(&self, previous: &JointCommand, acceleration_share: f64) -> VelocityWindow {
        let share = acceleration_share.clamp(0.0, 1.0);
        let mut low = JointVector::zeros();
        let mut high = JointVector::zeros();
        for i in 0..AXES {
            let from = previous.velocities[i];
            let full_step = self.acceleration_max[i] * self.cycle_secs;
            let up = self.braking_speed(i, self.max[i] - previous.positions[i]);
            let down = self.braking_speed(i, previous.positions[i] - self.min[i]);
            let bounds = |step: f64| {
                let low = (from - step).max(-self.velocity_max[i]).max(-down);
                let high = (from + step).min(self.velocity_max[i]).min(up);
                (low, high)
            };
            let (mut lo, mut hi) = bounds(share * full_step);
            if lo > hi {
                (lo, hi) = bounds(full_step);
            }
            if lo > hi {
                let rest = 0.0_f64.max(from - full_step).min(from + full_step);
                (lo, hi) = (rest, rest);
            }
            (low[i], high[i]) = (lo, hi);
        }
        VelocityWindow { low, high }
    }

    /// The command with `velocities` clamped into `window`, the positions integrated over one
    /// cycle (and kept in range against rounding).
    pub fn command_within(
        &self,
        previous: &JointCommand,
        window: &VelocityWindow,
        velocities: &JointVector,
    ) -> JointCommand {
        let velocities = velocities.zip_zip_map(&window.low, &window.high, |v, lo, hi| {
            if v.is_finite() {
                v.max(lo).min(hi)
            } else {
                lo.max(0.0).min(hi)
            }
        });
        let positions = (previous.positions + velocities * self.cycle_secs).zip_zip_map(
            &self.min,
            &self.max,
            |q, lo, hi| q.max(lo).min(hi),
        );
        JointCommand {
            positions,
            velocities,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn sut() -> (SmartSixOnTrack, CommandLimiter) {
        let robot = SmartSixOnTrack::default();
        let limiter = CommandLimiter::new(&robot, 0.002);
        (robot, limiter)
    }

    #[test]
    fn a_too_fast_request_is_scaled_as_a_whole_keeping_its_direction_once_ramped_up() {
        let (robot, limiter) = sut();
        let vmax = robot.velocity_max();
        let desired = vmax * 3.0;
        // Started far from the limits the request points away from, so that no braking bound
        // acts; after 0.52 s every axis (the track last, 1 m/s at 2 m/s²) has ramped up.
        let mut ramped = JointCommand {
            positions: JointVector::from([0.0, 0.3, -2.5, -3.0, -1.5, 0.0, -1.0]),
            velocities: JointVector::zeros(),
        };
        for _ in 0..260 {
            ramped = limiter.limit(&ramped, &desired);
        }
        let direction = ramped.velocities.normalize();
        assert_relative_eq!(direction, desired.normalize(), epsilon = 1e-9);
        assert!(robot.check_velocities(&ramped.velocities).is_ok());
    }

    #[test]
    fn an_axis_driven_at_its_limit_stops_at_it_without_overshoot() {
        let (robot, limiter) = sut();
        let mut command = JointCommand {
            positions: JointVector::from([2.5, 0.3, -1.2, 0.0, 0.5, 0.0, 1.2]),
            velocities: JointVector::zeros(),
        };
        let push = JointVector::from([10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0]);
        let amax = robot.acceleration_max();
        for _ in 0..3000 {
            let next = limiter.limit(&command, &push);
            assert!(robot.check_positions(&next.positions).is_ok());
            assert!(robot.check_velocities(&next.velocities).is_ok());
            let acceleration = (next.velocities - command.velocities) / 0.002;
            for i in 0..AXES {
                assert!(acceleration[i].abs() <= amax[i] * (1.0 + 1e-9));
            }
            command = next;
        }
        // Both pushed axes came to rest close to their upper limits.
        let max = robot.position_max();
        assert!(command.velocities[0].abs() < 1e-9);
        assert!(max[0] - command.positions[0] < 0.01);
        assert!(max[6] - command.positions[6] < 0.01);
    }

    #[test]
    fn a_share_of_the_acceleration_changes_speed_by_that_share_yet_brakes_fully_at_a_limit() {
        let (robot, limiter) = sut();
        let amax = robot.acceleration_max();
        let dt = limiter.cycle_secs();
        // Far from every limit the window is the share of one cycle's acceleration either side.
        let cruising = JointCommand {
            positions: JointVector::from([0.0, 0.3, -1.2, 0.0, 0.5, 0.0, 0.0]),
            velocities: JointVector::from([0.5, -0.3, 0.2, 1.0, -0.5, 0.4, 0.1]),
        };
        let window = limiter.window(&cruising, 0.5);
        for i in 0..AXES {
            let half_step = 0.5 * amax[i] * dt;
            assert_relative_eq!(window.high[i] - cruising.velocities[i], half_step);
            assert_relative_eq!(cruising.velocities[i] - window.low[i], half_step);
        }
        // Axis 1 at full speed 0.5 rad short of its upper limit: at half its acceleration it
        // would need 0.85 rad to stop, at the full limit 0.43. Pushed on, it stops in range,
        // braking harder than the share where it must.
        let vmax = robot.velocity_max();
        let max = robot.position_max();
        let mut command = JointCommand {
            positions: JointVector::from([max[0] - 0.5, 0.3, -1.2, 0.0, 0.5, 0.0, 0.0]),
            velocities: JointVector::from([vmax[0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        };
        let push = JointVector::from([10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let mut hardest_braking = 0.0_f64;
        for _ in 0..1000 {
            let window = limiter.window(&command, 0.5);
            let next = limiter.command_within(&command, &window, &push);
            assert!(robot.check_positions(&next.positions).is_ok());
            hardest_braking =
                hardest_braking.max((command.velocities[0] - next.velocities[0]) / dt);
            command = next;
        }
        assert!(command.velocities[0].abs() < 1e-9);
        assert!(max[0] - command.positions[0] < 0.01);
        assert!(hardest_braking > 0.9 * amax[0], "{hardest_braking}");
        assert!(
            hardest_braking <= amax[0] * (1.0 + 1e-9),
            "{hardest_braking}"
        );
    }

    #[test]
    fn a_nan_request_brings_the_arm_to_rest() {
        let (_, limiter) = sut();
        let mut command = JointCommand {
            positions: JointVector::from([0.0, 0.3, -1.2, 0.0, 0.5, 0.0, 0.0]),
            velocities: JointVector::from([1.0, -0.5, 0.2, 2.0, 0.0, 0.0, 0.3]),
        };
        let nan = JointVector::repeat(f64::NAN);
        for _ in 0..500 {
            command = limiter.limit(&command, &nan);
        }
        assert_relative_eq!(command.velocities, JointVector::zeros());
    }
}
