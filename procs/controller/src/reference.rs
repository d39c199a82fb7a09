//! The desired camera path `p_c,d(t)` in each phase: at rest, the initial baseline (V-A), the
//! replanned path (VI), and the follow-through after the catch (V-E).

use crate::spline::{MotionState, ReplannedPath};
use nalgebra::Vector3;

/// The initial baseline of section V-A: a straight camera motion of `length_m` in
/// `duration_secs`, with the minimum-jerk profile
/// `p(t) = p_s + d·L·σ(τ)`, `σ(τ) = 10τ³ − 15τ⁴ + 6τ⁵`, `τ = (t − t_s)/T`,
/// which starts and ends at rest with zero acceleration (peak speed `1.875·L/T`, peak
/// acceleration `5.77·L/T²`). After `T` the camera rests at the far end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Baseline {
    /// `t_s` (s).
    pub start_secs: f64,
    /// `p_s`, the camera position at the start (m, world).
    pub start_position: Vector3<f64>,
    /// Unit direction `d` (world).
    pub direction: Vector3<f64>,
    /// `L` (m).
    pub length_m: f64,
    /// `T` (s).
    pub duration_secs: f64,
}

impl Baseline {
    /// The baseline direction: `preferred` made orthogonal to the throw direction, as V-A asks
    /// ("orthogonal to the direction of the throw"), and normalised. Falls back to the horizontal
    /// perpendicular of the throw when `preferred` is (nearly) parallel to it.
    pub fn direction_orthogonal_to(
        throw_direction: &Vector3<f64>,
        preferred: &Vector3<f64>,
    ) -> Vector3<f64> {
        let throw = throw_direction
            .try_normalize(1e-9)
            .unwrap_or_else(|| -Vector3::x());
        let orthogonal = preferred - throw * throw.dot(preferred);
        orthogonal
            .try_normalize(1e-6)
            .or_else(|| Vector3::z().cross(&throw).try_normalize(1e-6))
            .unwrap_or_else(Vector3::y)
    }

    /// The desired state at `t`.
    pub fn state_at(&self, t_secs: f64) -> MotionState {
        let tau = ((t_secs - self.start_secs) / self.duration_secs).clamp(0.0, 1.0);
        let (tau2, tau3) = (tau * tau, tau * tau * tau);
        let sigma = tau3 * (10.0 - 15.0 * tau + 6.0 * tau2);
        let sigma_dot = 30.0 * tau2 * (1.0 - 2.0 * tau + tau2) / self.duration_secs;
        let sigma_ddot =
            60.0 * tau * (1.0 - 3.0 * tau + 2.0 * tau2) / (self.duration_secs * self.duration_secs);
        let span = self.direction * self.length_m;
        MotionState {
            position: self.start_position + span * sigma,
            velocity: span * sigma_dot,
            acceleration: span * sigma_ddot,
        }
    }
}

/// The follow-through after the catch (V-E): "the gripper is closed and moved along the
/// predicted path of the ball, while its velocity is decreased to zero in a fixed time/space".
///
/// From `p×` with `v_f` at `t_f`, the velocity falls as `v(τ) = v_f·(1 − 3σ² + 2σ³)`,
/// `σ = τ/T`, so the acceleration is zero at both ends (continuous with eq. 15d) and the camera
/// stops after `T` having covered `‖v_f‖·T/2`. `T` is the configured time, shortened so the
/// distance stays within the configured distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowThrough {
    /// `t_f` (s).
    pub start_secs: f64,
    /// `p×` (m, world).
    pub start_position: Vector3<f64>,
    /// `v_f` (m/s, world).
    pub start_velocity: Vector3<f64>,
    /// `T` (s).
    pub duration_secs: f64,
}

impl FollowThrough {
    /// Follow-through from `(p×, v_f)` at `t_f`, lasting at most `max_duration_secs` and
    /// covering at most `max_distance_m`.
    pub fn new(
        start_secs: f64,
        start_position: Vector3<f64>,
        start_velocity: Vector3<f64>,
        max_duration_secs: f64,
        max_distance_m: f64,
    ) -> Self {
        let speed = start_velocity.norm();
        let duration_secs = if speed * max_duration_secs / 2.0 > max_distance_m {
            2.0 * max_distance_m / speed
        } else {
            max_duration_secs
        }
        .max(1e-3);
        Self {
            start_secs,
            start_position,
            start_velocity,
            duration_secs,
        }
    }

    /// The desired state at `t`.
    pub fn state_at(&self, t_secs: f64) -> MotionState {
        let duration = self.duration_secs;
        let sigma = ((t_secs - self.start_secs) / duration).clamp(0.0, 1.0);
        let (sigma2, sigma3) = (sigma * sigma, sigma * sigma * sigma);
        let travelled = duration * (sigma - sigma3 + 0.5 * sigma2 * sigma2);
        let speed_factor = 1.0 - 3.0 * sigma2 + 2.0 * sigma3;
        let acceleration_factor = (-6.0 * sigma + 6.0 * sigma2) / duration;
        MotionState {
            position: self.start_position + self.start_velocity * travelled,
            velocity: self.start_velocity * speed_factor,
            acceleration: self.start_velocity * acceleration_factor,
        }
    }

    /// Distance covered by the end (m).
    pub fn distance_m(&self) -> f64 {
        self.start_velocity.norm() * self.duration_secs / 2.0
    }
}

/// The current desired camera path.
#[expect(
    clippy::large_enum_variant,
    reason = "boxing the replanned path would allocate in the control cycle on every estimate"
)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reference {
    /// At rest at a point.
    Hold(Vector3<f64>),
    /// The initial baseline.
    Baseline(Baseline),
    /// The path replanned on the latest estimate.
    Replanned(ReplannedPath),
    /// After the catch.
    FollowThrough(FollowThrough),
}

impl Reference {
    /// The desired state at `t`.
    pub fn state_at(&self, t_secs: f64) -> MotionState {
        match self {
            Self::Hold(position) => MotionState::at_rest(*position),
            Self::Baseline(baseline) => baseline.state_at(t_secs),
            Self::Replanned(path) => path.state_at(t_secs),
            Self::FollowThrough(follow) => follow.state_at(t_secs),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn baseline_covers_its_length_in_its_time_starting_and_ending_at_rest() {
        let sut = Baseline {
            start_secs: 1.0,
            start_position: Vector3::new(1.0, 0.0, 1.4),
            direction: Vector3::y(),
            length_m: 0.5,
            duration_secs: 0.5,
        };
        let end = sut.state_at(1.5);
        assert_relative_eq!(end.position, Vector3::new(1.0, 0.5, 1.4), epsilon = 1e-12);
        for state in [sut.state_at(1.0), end] {
            assert_relative_eq!(state.velocity, Vector3::zeros(), epsilon = 1e-12);
            assert_relative_eq!(state.acceleration, Vector3::zeros(), epsilon = 1e-9);
        }
        // Peak speed of the minimum-jerk profile is 15/8·L/T, at the middle.
        assert_relative_eq!(sut.state_at(1.25).velocity.norm(), 1.875, epsilon = 1e-12);
        // Derivatives against finite differences.
        let h = 1e-6;
        for t in [1.1, 1.2, 1.37, 1.45] {
            let v = (sut.state_at(t + h).position - sut.state_at(t - h).position) / (2.0 * h);
            assert_relative_eq!(v, sut.state_at(t).velocity, epsilon = 1e-6);
            let a = (sut.state_at(t + h).velocity - sut.state_at(t - h).velocity) / (2.0 * h);
            assert_relative_eq!(a, sut.state_at(t).acceleration, epsilon = 1e-5);
        }
    }

    #[test]
    fn baseline_direction_is_orthogonal_to_the_throw() {
        let throw = Vector3::new(-6.0, 0.8, 2.0);
        let sut = Baseline::direction_orthogonal_to(&throw, &Vector3::y());
        assert_relative_eq!(sut.dot(&throw), 0.0, epsilon = 1e-12);
        assert_relative_eq!(sut.norm(), 1.0, epsilon = 1e-12);
        assert!(sut.y > 0.0, "keeps the preferred side");
        let parallel = Baseline::direction_orthogonal_to(&Vector3::y(), &Vector3::y());
        assert_relative_eq!(parallel.dot(&Vector3::y()), 0.0, epsilon = 1e-12);
    }

    #[test]
    fn follow_through_stops_within_its_time_and_distance_along_the_ball_path() {
        let velocity = Vector3::new(-4.0, 0.0, -3.0);
        let sut = FollowThrough::new(2.0, Vector3::new(1.0, 0.2, 1.0), velocity, 0.3, 0.25);
        // 5 m/s × 0.3 s / 2 = 0.75 m > 0.25 m, so the time is shortened to 2·0.25/5 = 0.1 s.
        assert_relative_eq!(sut.duration_secs, 0.1, epsilon = 1e-12);
        let end = sut.state_at(2.0 + sut.duration_secs);
        assert_relative_eq!(end.velocity, Vector3::zeros(), epsilon = 1e-12);
        let moved = end.position - Vector3::new(1.0, 0.2, 1.0);
        assert_relative_eq!(moved.norm(), 0.25, epsilon = 1e-12);
        assert_relative_eq!(moved.normalize(), velocity.normalize(), epsilon = 1e-12);
        let start = sut.state_at(2.0);
        assert_relative_eq!(start.velocity, velocity, epsilon = 1e-12);
        assert_relative_eq!(start.acceleration, Vector3::zeros(), epsilon = 1e-12);
        let h = 1e-6;
        let t = 2.04;
        let v = (sut.state_at(t + h).position - sut.state_at(t - h).position) / (2.0 * h);
        assert_relative_eq!(v, sut.state_at(t).velocity, epsilon = 1e-6);
    }
}
