//! On-line replanning of the camera path, section VI of the paper (eq. 14–15), with the time
//! scaling of section V-E.
//!
//! On the h-th estimate, at time `t_h`, the desired camera path becomes three cubic segments
//! (eq. 14):
//!
//! `Π_h(t) = Π_h1(t)` on `[t_h, t_v1]`, `Π_h2(t)` on `[t_v1, t_v2]`, `Π_h3(t)` on `[t_v2, t_f]`,
//!
//! fixed by the 12 conditions of eq. 15 per axis: position, velocity and acceleration equal to
//! the current motion at `t_h` (15a–b), `p×`, `v_f` and zero acceleration at `t_f` (15c–d), and C²
//! continuity at the two virtual points `t_v1`, `t_v2`, a third and two thirds of the way
//! (15e–g).
//!
//! Solution: a cubic is fixed by its state `(p, v, a)` at its start and its jerk coefficient `k`
//! (`p(τ) = p + v·τ + a·τ²/2 + k·τ³`). C² continuity makes every segment start from the end state
//! of the previous one, so 15a–b and 15e–g hold by construction and only the three `k`s are
//! unknown; the end state is affine in them, and 15c–d are three linear equations in three
//! unknowns, with the same 3×3 matrix for the three axes. No allocation.

use nalgebra::{Matrix3, Vector3};

/// Position, velocity and acceleration of a point at one time (m, m/s, m/s²; world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionState {
    /// Position (m).
    pub position: Vector3<f64>,
    /// Velocity (m/s).
    pub velocity: Vector3<f64>,
    /// Acceleration (m/s²).
    pub acceleration: Vector3<f64>,
}

impl MotionState {
    /// At rest at `position`.
    pub fn at_rest(position: Vector3<f64>) -> Self {
        Self {
            position,
            velocity: Vector3::zeros(),
            acceleration: Vector3::zeros(),
        }
    }
}

/// One cubic segment `p(t) = p₀ + v₀·τ + a₀·τ²/2 + k·τ³`, `τ = t − start_secs`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CubicSegment {
    /// Time of the segment's start (s).
    pub start_secs: f64,
    /// State at the start.
    pub start: MotionState,
    /// Jerk coefficient `k` (m/s³; the jerk is `6·k`).
    pub k: Vector3<f64>,
}

impl CubicSegment {
    /// The state at `t` (extrapolated outside the segment's interval).
    pub fn state_at(&self, t_secs: f64) -> MotionState {
        propagate(&self.start, &self.k, t_secs - self.start_secs)
    }
}

/// `(p, v, a)` after `τ` seconds of a cubic with jerk coefficient `k`.
fn propagate(start: &MotionState, k: &Vector3<f64>, tau: f64) -> MotionState {
    let tau2 = tau * tau;
    MotionState {
        position: start.position
            + start.velocity * tau
            + start.acceleration * (0.5 * tau2)
            + k * (tau2 * tau),
        velocity: start.velocity + start.acceleration * tau + k * (3.0 * tau2),
        acceleration: start.acceleration + k * (6.0 * tau),
    }
}

/// Limits of section V-E: the norm of the camera's acceleration and of its velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartesianLimits {
    /// `a_max` (m/s²).
    pub max_acceleration_mps2: f64,
    /// `v_max` (m/s).
    pub max_velocity_mps: f64,
}

/// The three-segment path of eq. 14.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplannedPath {
    /// `Π_h1`, `Π_h2`, `Π_h3`.
    pub segments: [CubicSegment; 3],
    /// `t_f`: the end, where the camera is at `p×` with `v_f` (s).
    pub end_secs: f64,
    /// The end state `(p×, v_f, 0)`.
    pub end: MotionState,
}

/// Why no path was planned.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ReplanError {
    /// The end time is not after the start time by a usable margin.
    #[error("replanning: end time {end_secs} s is not after start time {start_secs} s")]
    NoTimeLeft {
        /// `t_h` (s).
        start_secs: f64,
        /// `t_f` (s).
        end_secs: f64,
    },
    /// An input holds a NaN or an infinity.
    #[error("replanning: an input is not finite")]
    NotFinite,
}

/// Shortest duration `t_f − t_h` the solver accepts (s): below it the 3×3 system becomes
/// ill-conditioned (its determinant scales with the duration's cube).
pub const MIN_DURATION_SECS: f64 = 1e-3;

impl ReplannedPath {
    /// Solves eq. 15 from `start` at `start_secs` (`t_h`) to `(p×, v_f, 0)` at `end_secs` (`t_f`),
    /// with `t_v1`, `t_v2` at thirds.
    pub fn solve(
        start_secs: f64,
        start: &MotionState,
        end_secs: f64,
        catch_position: &Vector3<f64>,
        catch_velocity: &Vector3<f64>,
    ) -> Result<Self, ReplanError> {
        let finite = start_secs.is_finite()
            && end_secs.is_finite()
            && [
                start.position,
                start.velocity,
                start.acceleration,
                *catch_position,
                *catch_velocity,
            ]
            .iter()
            .all(|v| v.iter().all(|x| x.is_finite()));
        if !finite {
            return Err(ReplanError::NotFinite);
        }
        let duration = end_secs - start_secs;
        if duration.is_nan() || duration < MIN_DURATION_SECS {
            return Err(ReplanError::NoTimeLeft {
                start_secs,
                end_secs,
            });
        }
        let h = duration / 3.0;
        // End state with all k = 0, and its change per unit of each k (the same on every axis).
        let base = chain(start, &[Vector3::zeros(); 3], h);
        let mut influence = Matrix3::zeros();
        for i in 0..3 {
            let mut unit = [Vector3::zeros(); 3];
            unit[i] = Vector3::new(1.0, 0.0, 0.0);
            let end = chain(start, &unit, h);
            influence[(0, i)] = end.position.x - base.position.x;
            influence[(1, i)] = end.velocity.x - base.velocity.x;
            influence[(2, i)] = end.acceleration.x - base.acceleration.x;
        }
        // Invertible for h > 0: its determinant is a non-zero multiple of h⁶.
        let inverse = influence.try_inverse().ok_or(ReplanError::NoTimeLeft {
            start_secs,
            end_secs,
        })?;
        let mut k = [Vector3::zeros(); 3];
        for axis in 0..3 {
            let residual = Vector3::new(
                catch_position[axis] - base.position[axis],
                catch_velocity[axis] - base.velocity[axis],
                -base.acceleration[axis],
            );
            let solution = inverse * residual;
            for (segment, value) in k.iter_mut().zip(solution.iter()) {
                segment[axis] = *value;
            }
        }
        let first = CubicSegment {
            start_secs,
            start: *start,
            k: k[0],
        };
        let second = CubicSegment {
            start_secs: start_secs + h,
            start: first.state_at(start_secs + h),
            k: k[1],
        };
        let third = CubicSegment {
            start_secs: start_secs + 2.0 * h,
            start: second.state_at(start_secs + 2.0 * h),
            k: k[2],
        };
        Ok(Self {
            segments: [first, second, third],
            end_secs,
            end: MotionState {
                position: *catch_position,
                velocity: *catch_velocity,
                acceleration: Vector3::zeros(),
            },
        })
    }

    /// Eq. 15 with the time scaling of section V-E.
    ///
    /// - If `‖v×‖ > v_max`, the end velocity is `v̄× = v_max·v×/‖v×‖`.
    /// - If the largest planned acceleration `‖p̈_c,d‖` exceeds `a_max`, the duration is scaled:
    ///   `t̄× − t_h = (t× − t_h)·√(‖p̈_c,d‖/a_max)` (the paper writes it for `t×` measured from
    ///   the start of the motion being planned).
    ///
    /// The paper also scales the catch time when `‖v×‖ > v_max` "similarly"; we do not: a thrown
    /// ball arrives at 6–9 m/s, above any conservative `v_max`, so that scaling would make every
    /// catch late. Reducing `v_f` already bounds the end speed, and the joint limiter bounds the
    /// rest.
    ///
    /// The initial state is fixed, so one scaling does not land exactly on the limit; it is
    /// repeated up to [`MAX_SCALING_ROUNDS`] times.
    pub fn solve_scaled(
        start_secs: f64,
        start: &MotionState,
        end_secs: f64,
        catch_position: &Vector3<f64>,
        catch_velocity: &Vector3<f64>,
        limits: &CartesianLimits,
    ) -> Result<Self, ReplanError> {
        let speed = catch_velocity.norm();
        let end_velocity = if speed > limits.max_velocity_mps {
            catch_velocity * (limits.max_velocity_mps / speed)
        } else {
            *catch_velocity
        };
        let mut path = Self::solve(start_secs, start, end_secs, catch_position, &end_velocity)?;
        for _ in 0..MAX_SCALING_ROUNDS {
            let ratio = path.peak_acceleration() / limits.max_acceleration_mps2;
            // A little tolerance so that a path already on its limit is not rescaled forever.
            if ratio <= 1.0 + 1e-6 {
                break;
            }
            let factor = ratio.sqrt();
            let duration = (path.end_secs - start_secs) * factor;
            path = Self::solve(
                start_secs,
                start,
                start_secs + duration,
                catch_position,
                &end_velocity,
            )?;
        }
        Ok(path)
    }

    /// Start time `t_h` (s).
    pub fn start_secs(&self) -> f64 {
        self.segments[0].start_secs
    }

    /// The desired state `(p_c,d, ṗ_c,d, p̈_c,d)` at `t`: the start state before `t_h`, the end
    /// state's uniform motion after `t_f` is NOT extrapolated (the caller switches to the catch
    /// follow-through there), so after `t_f` this returns the end state.
    pub fn state_at(&self, t_secs: f64) -> MotionState {
        if t_secs >= self.end_secs {
            return self.end;
        }
        let index = self
            .segments
            .iter()
            .rposition(|segment| t_secs >= segment.start_secs)
            .unwrap_or(0);
        if index == 0 && t_secs < self.segments[0].start_secs {
            return self.segments[0].start;
        }
        self.segments[index].state_at(t_secs)
    }

    /// Largest `‖p̈_c,d‖` along the path. The acceleration is linear in time on each segment and
    /// the norm of a linear function is convex, so the largest value lies at a junction.
    pub fn peak_acceleration(&self) -> f64 {
        self.junction_states()
            .iter()
            .map(|s| s.acceleration.norm())
            .fold(0.0, f64::max)
    }

    /// The state at `t_h`, `t_v1`, `t_v2` and `t_f`.
    fn junction_states(&self) -> [MotionState; 4] {
        [
            self.segments[0].start,
            self.segments[1].start,
            self.segments[2].start,
            self.segments[2].state_at(self.end_secs),
        ]
    }
}

/// Most rounds of time scaling in [`ReplannedPath::solve_scaled`].
pub const MAX_SCALING_ROUNDS: usize = 4;

/// End state of three chained cubics of duration `h` each, starting from `start`.
fn chain(start: &MotionState, k: &[Vector3<f64>; 3], h: f64) -> MotionState {
    k.iter().fold(*start, |state, k| propagate(&state, k, h))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn sample_start() -> MotionState {
        MotionState {
            position: Vector3::new(0.9, 0.2, 1.3),
            velocity: Vector3::new(0.1, 1.2, -0.3),
            acceleration: Vector3::new(-2.0, 0.5, 3.0),
        }
    }

    #[test]
    fn end_conditions_of_eq_15c_15d_hold() {
        let catch = Vector3::new(1.1, -0.3, 1.0);
        let velocity = Vector3::new(-3.0, 0.2, -1.5);
        let sut = ReplannedPath::solve(0.4, &sample_start(), 0.9, &catch, &velocity).unwrap();
        // Evaluate the last segment itself at t_f, not the stored end state.
        let end = sut.segments[2].state_at(0.9);
        assert_relative_eq!(end.position, catch, epsilon = 1e-9);
        assert_relative_eq!(end.velocity, velocity, epsilon = 1e-9);
        assert_relative_eq!(end.acceleration, Vector3::zeros(), epsilon = 1e-8);
    }

    #[test]
    fn start_and_virtual_points_are_c2_continuous_by_finite_differences() {
        let start = sample_start();
        let sut = ReplannedPath::solve(
            0.4,
            &start,
            0.9,
            &Vector3::new(1.1, -0.3, 1.0),
            &Vector3::new(-3.0, 0.2, -1.5),
        )
        .unwrap();
        // Position, velocity and acceleration by central differences of the evaluated path at
        // each junction from both sides must agree; at t_h they must match the start state.
        let h = 1e-5;
        let position = |t: f64| sut.state_at(t).position;
        for junction in [sut.segments[1].start_secs, sut.segments[2].start_secs] {
            let left = position(junction - 1e-9);
            let right = position(junction + 1e-9);
            assert_relative_eq!(left, right, epsilon = 1e-7);
            let velocity_left = (position(junction) - position(junction - h)) / h;
            let velocity_right = (position(junction + h) - position(junction)) / h;
            assert_relative_eq!(velocity_left, velocity_right, epsilon = 1e-3);
            let acceleration_left = (position(junction) - 2.0 * position(junction - h)
                + position(junction - 2.0 * h))
                / (h * h);
            let acceleration_right = (position(junction + 2.0 * h) - 2.0 * position(junction + h)
                + position(junction))
                / (h * h);
            assert_relative_eq!(acceleration_left, acceleration_right, epsilon = 0.05);
        }
        let t_h = 0.4;
        // One-sided: the path starts at t_h.
        let velocity_at_start = (position(t_h + h) - position(t_h)) / h;
        assert_relative_eq!(velocity_at_start, start.velocity, epsilon = 1e-3);
        let acceleration_at_start =
            (position(t_h + 2.0 * h) - 2.0 * position(t_h + h) + position(t_h)) / (h * h);
        assert_relative_eq!(acceleration_at_start, start.acceleration, epsilon = 0.05);
    }

    #[test]
    fn analytic_derivatives_match_finite_differences_inside_segments() {
        let sut = ReplannedPath::solve(
            0.0,
            &sample_start(),
            0.6,
            &Vector3::new(1.0, 0.5, 0.8),
            &Vector3::new(-2.0, 0.0, 0.0),
        )
        .unwrap();
        let h = 1e-5;
        for t in [0.05, 0.25, 0.33, 0.5] {
            let d = (sut.state_at(t + h).position - sut.state_at(t - h).position) / (2.0 * h);
            assert_relative_eq!(d, sut.state_at(t).velocity, epsilon = 1e-6);
            let dd = (sut.state_at(t + h).velocity - sut.state_at(t - h).velocity) / (2.0 * h);
            assert_relative_eq!(dd, sut.state_at(t).acceleration, epsilon = 1e-5);
        }
    }

    #[test]
    fn a_replan_mid_path_continues_the_previous_path_in_c2() {
        let first = ReplannedPath::solve(
            0.0,
            &MotionState::at_rest(Vector3::new(1.0, 0.0, 1.2)),
            0.8,
            &Vector3::new(1.2, 0.4, 1.0),
            &Vector3::new(-2.0, 0.0, -1.0),
        )
        .unwrap();
        let t_h = 0.37;
        let here = first.state_at(t_h);
        let second = ReplannedPath::solve(
            t_h,
            &here,
            0.82,
            &Vector3::new(1.15, 0.45, 0.95),
            &Vector3::new(-2.1, 0.1, -1.1),
        )
        .unwrap();
        let h = 1e-5;
        let before = |t: f64| first.state_at(t).position;
        let after = |t: f64| second.state_at(t).position;
        assert_relative_eq!(before(t_h), after(t_h), epsilon = 1e-12);
        let v_before = (before(t_h) - before(t_h - h)) / h;
        let v_after = (after(t_h + h) - after(t_h)) / h;
        assert_relative_eq!(v_before, v_after, epsilon = 1e-3);
        let a_before = (before(t_h) - 2.0 * before(t_h - h) + before(t_h - 2.0 * h)) / (h * h);
        let a_after = (after(t_h + 2.0 * h) - 2.0 * after(t_h + h) + after(t_h)) / (h * h);
        assert_relative_eq!(a_before, a_after, epsilon = 0.05);
    }

    #[test]
    fn time_scaling_brings_the_acceleration_within_its_limit_and_caps_the_end_speed() {
        let limits = CartesianLimits {
            max_acceleration_mps2: 8.0,
            max_velocity_mps: 2.0,
        };
        let start = MotionState::at_rest(Vector3::new(1.0, 0.0, 1.2));
        let catch = Vector3::new(1.3, 0.8, 0.9);
        let ball_velocity = Vector3::new(-5.0, 0.0, -2.0);
        let unscaled = ReplannedPath::solve(0.0, &start, 0.3, &catch, &ball_velocity).unwrap();
        assert!(unscaled.peak_acceleration() > limits.max_acceleration_mps2);
        let sut =
            ReplannedPath::solve_scaled(0.0, &start, 0.3, &catch, &ball_velocity, &limits).unwrap();
        assert!(sut.end_secs > 0.3, "the catch time was scaled");
        // Independent check: sample the path densely.
        let mut peak_acceleration = 0.0_f64;
        for i in 0..=2000 {
            let t = sut.end_secs * f64::from(i) / 2000.0;
            let state = sut.state_at(t);
            peak_acceleration = peak_acceleration.max(state.acceleration.norm());
        }
        assert!(peak_acceleration <= limits.max_acceleration_mps2 * 1.05);
        // v̄× = v_max·v×/‖v×‖.
        assert_relative_eq!(
            sut.end.velocity,
            ball_velocity.normalize() * 2.0,
            epsilon = 1e-12
        );
        assert_relative_eq!(sut.end.position, catch);
    }

    #[test]
    fn too_short_a_horizon_is_refused() {
        let start = sample_start();
        let error = ReplannedPath::solve(1.0, &start, 1.0, &Vector3::zeros(), &Vector3::zeros())
            .unwrap_err();
        assert!(matches!(error, ReplanError::NoTimeLeft { .. }));
        let error =
            ReplannedPath::solve(0.0, &start, f64::NAN, &Vector3::zeros(), &Vector3::zeros())
                .unwrap_err();
        assert_eq!(error, ReplanError::NotFinite);
    }
}
