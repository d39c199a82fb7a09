//! The ball's line of sight measured from the detections, for the rotation law before the first
//! estimate (VII).
//!
//! Until the estimator has a first estimate, the ballistic prediction of eq. 25 starts from a
//! prior, which may be far from the real throw: a ball rising at ~1 rad/s leaves the narrow image
//! within a few frames if the camera does not turn with it. The detections themselves say how the
//! ball moves: each one gives the ball's bearing in the world, `u_k = R_c(t_k)·[X, Y, 1]ᵀ/‖·‖`
//! with the camera's orientation at the exposure, and two of them its rate,
//! `ω_b = (u_{k−1} × u_k)/‖u_{k−1} × u_k‖ · ∠(u_{k−1}, u_k)/(t_k − t_{k−1})`.
//! Turning the camera at `ω_b` keeps the bearing fixed in the camera frame (a rigid rotation), so
//! `ω_b` is the feed-forward of eq. 21 in place of `ω̂_o` and the ball–camera term, and the
//! bearing extrapolated to the control time, `u(t) = exp(S(ω_b)·(t − t_k))·u_k`, gives the image
//! error without the detection's latency.
//!
//! The camera's orientation at an exposure comes from a ring of the commanded orientations of
//! the last cycles, looked up [`ACTUATION_LAG_SECS`] earlier: mode 4 targets reach the drives
//! after the C4G's transport delay, and with velocity feed-forward the servo follows them with
//! little further lag. No allocation.

use nalgebra::{Matrix3, Rotation3, Unit, UnitQuaternion, Vector2, Vector3};

/// Cycles of commanded orientations kept (at 2 ms, a quarter of a second: longer than the
/// detection latency and the frame period together).
const HISTORY_CYCLES: usize = 128;

/// How long after the cycle that records a commanded orientation the arm is there (s). The
/// orientation of cycle k is that of the command sent in cycle k − 1, which the drives take as
/// their target two cycles later (the C4G's transport delay), at k + 1; the servo follows it with
/// velocity feed-forward, a little behind when accelerating.
pub const ACTUATION_LAG_SECS: f64 = 0.003;

/// Longest gap between two detections whose bearings still give a rate (s); beyond it the ball
/// may have been lost and found again.
const MAX_RATE_GAP_SECS: f64 = 0.05;

/// The ball's bearing and its rate at one time, world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bearing {
    /// Unit vector from the camera towards the ball.
    pub direction_in_world: Vector3<f64>,
    /// Angular velocity of the line of sight (rad/s).
    pub rate_in_world: Vector3<f64>,
    /// Time of the detection it was extrapolated from (s, controller time).
    pub seen_secs: f64,
}

/// The bearings of the latest detections and the camera orientations they are measured with.
#[derive(Debug, Clone)]
pub struct BearingTracker {
    times: [f64; HISTORY_CYCLES],
    rotations: [Matrix3<f64>; HISTORY_CYCLES],
    len: usize,
    next: usize,
    last: Option<(f64, Vector3<f64>)>,
    rate: Option<Vector3<f64>>,
}

impl Default for BearingTracker {
    fn default() -> Self {
        Self {
            times: [0.0; HISTORY_CYCLES],
            rotations: [Matrix3::identity(); HISTORY_CYCLES],
            len: 0,
            next: 0,
            last: None,
            rate: None,
        }
    }
}

impl BearingTracker {
    /// Records the commanded camera orientation `R_c` of the cycle at `t_secs`.
    pub fn record_orientation(&mut self, t_secs: f64, world_from_camera_rotation: &Matrix3<f64>) {
        self.times[self.next] = t_secs;
        self.rotations[self.next] = *world_from_camera_rotation;
        self.next = (self.next + 1) % HISTORY_CYCLES;
        self.len = (self.len + 1).min(HISTORY_CYCLES);
    }

    /// Forgets the bearings (a new throw); the orientations stay.
    pub fn forget_ball(&mut self) {
        self.last = None;
        self.rate = None;
    }

    /// The camera orientation the arm had at `t_secs`: the commands recorded
    /// [`ACTUATION_LAG_SECS`] earlier, interpolated between the two cycles around that time (a
    /// 2 ms step at the wrist's ~2 rad/s would be a 4 mrad error, half a rad/s on a rate taken
    /// over one frame); the oldest or newest one kept outside them.
    fn orientation_at(&self, t_secs: f64) -> Option<Matrix3<f64>> {
        let commanded_by = t_secs - ACTUATION_LAG_SECS;
        let mut later: Option<usize> = None;
        for back in 1..=self.len {
            let index = (self.next + HISTORY_CYCLES - back) % HISTORY_CYCLES;
            if self.times[index] <= commanded_by {
                let Some(after) = later else {
                    return Some(self.rotations[index]);
                };
                let span = self.times[after] - self.times[index];
                let fraction = if span > 0.0 {
                    (commanded_by - self.times[index]) / span
                } else {
                    0.0
                };
                let from = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                    self.rotations[index],
                ));
                let to = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                    self.rotations[after],
                ));
                return Some(from.slerp(&to, fraction).to_rotation_matrix().into_inner());
            }
            later = Some(index);
        }
        later.map(|index| self.rotations[index])
    }

    /// Takes the detection of the ball at normalised image position `s` seen at `seen_secs`.
    pub fn observe(&mut self, seen_secs: f64, s: &Vector2<f64>) {
        let Some(rotation) = self.orientation_at(seen_secs) else {
            return;
        };
        let direction = (rotation * Vector3::new(s.x, s.y, 1.0)).normalize();
        if !direction.iter().all(|v| v.is_finite()) {
            return;
        }
        match self.last {
            Some((last_secs, last_direction)) if seen_secs > last_secs => {
                let gap = seen_secs - last_secs;
                self.rate = if gap <= MAX_RATE_GAP_SECS {
                    let axis = last_direction.cross(&direction);
                    let angle = axis.norm().atan2(last_direction.dot(&direction));
                    Some(
                        axis.try_normalize(1e-12)
                            .map_or_else(Vector3::zeros, |a| a * (angle / gap)),
                    )
                } else {
                    None
                };
            }
            Some(_) => return,
            None => {}
        }
        self.last = Some((seen_secs, direction));
    }

    /// The direction of the latest detection (world, unit), `None` before one.
    pub fn last_direction(&self) -> Option<Vector3<f64>> {
        self.last.map(|(_, direction)| direction)
    }

    /// The bearing extrapolated to `t_secs` at its measured rate; `None` until two detections
    /// close enough in time have given a rate.
    pub fn predict(&self, t_secs: f64) -> Option<Bearing> {
        let (seen_secs, direction) = self.last?;
        let rate = self.rate?;
        let turned = Rotation3::from_scaled_axis(rate * (t_secs - seen_secs).max(0.0));
        Some(Bearing {
            direction_in_world: Unit::new_normalize(turned * direction).into_inner(),
            rate_in_world: rate,
            seen_secs,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// A ball whose line of sight turns at a known rate, seen by a camera turning at another:
    /// the tracker's bearing at a later time must be the true line of sight, and its rate the
    /// true rate.
    #[test]
    fn bearing_of_a_ball_turning_about_the_camera_is_extrapolated_to_its_true_direction() {
        // The line of sight turns on a great circle: its rate is perpendicular to it.
        let rate = Vector3::new(0.0, -0.9, 0.3);
        let start = Vector3::new(1.0, 0.1, 0.3).normalize();
        let truth = |t: f64| Rotation3::from_scaled_axis(rate * t) * start;
        let camera_rate = Vector3::new(0.2, 0.4, -0.1);
        let base = Rotation3::from_euler_angles(-1.6, 0.1, -1.5);
        let camera = |t: f64| Rotation3::from_scaled_axis(camera_rate * t) * base;
        let mut sut = BearingTracker::default();
        let cycle = 0.002;
        for k in 0..60 {
            let t = f64::from(k) * cycle;
            sut.record_orientation(t, camera(t).matrix());
            // Detections every 14 ms, seen between cycles; the arm's true orientation at a
            // detection is the one commanded an actuation lag earlier, which for a camera
            // turning at a constant rate the interpolation between cycles gives exactly.
            if k % 7 == 6 {
                let seen = t - 0.0007;
                let in_camera = camera(seen - ACTUATION_LAG_SECS).inverse() * truth(seen);
                sut.observe(
                    seen,
                    &Vector2::new(in_camera.x / in_camera.z, in_camera.y / in_camera.z),
                );
            }
        }
        let later = 0.13;
        let bearing = sut.predict(later).unwrap();
        assert_relative_eq!(bearing.rate_in_world, rate, epsilon = 1e-9);
        assert_relative_eq!(bearing.direction_in_world, truth(later), epsilon = 1e-9);
    }

    #[test]
    fn no_rate_from_a_single_detection_or_across_a_long_gap() {
        let mut sut = BearingTracker::default();
        sut.record_orientation(0.0, &Matrix3::identity());
        sut.observe(0.01, &Vector2::new(0.0, 0.0));
        assert!(sut.predict(0.02).is_none());
        sut.observe(0.01 + 2.0 * MAX_RATE_GAP_SECS, &Vector2::new(0.01, 0.0));
        assert!(sut.predict(0.2).is_none());
        sut.forget_ball();
        sut.observe(0.3, &Vector2::new(0.0, 0.0));
        sut.observe(0.31, &Vector2::new(0.01, 0.0));
        let bearing = sut.predict(0.31).unwrap();
        // A turn of atan(0.01) in 10 ms.
        assert_relative_eq!(
            bearing.rate_in_world.norm(),
            0.01_f64.atan() / 0.01,
            epsilon = 1e-9
        );
    }
}
