//! The ball's predicted position and velocity at the control time (VII-A): the ballistic model
//! of eq. 12–13 (`shared_types::flight`) integrated from the current estimate `(p₀, v₀)`, or from
//! the prior before the first estimate.
//!
//! Integrating `[0, t]` anew every 2 ms would cost up to a few hundred RK4 steps per cycle; the
//! predictor keeps the state of the last cycle and integrates only the new interval, restarting
//! from `t₀` when the estimate changes. No allocation.
//!
//! About a bounce the camera looks at the ball's motion averaged over a window of time
//! ([`WindowPredictor`]), whose path is smooth where the ball's turns sharply.
//!
//! A rolling ball (paper V-D) is predicted on the floor at constant velocity, `p₀ + v₀·(t − t₀)`
//! with the vertical parts dropped: the flight model would make it fall and bounce. Its origin
//! may lie ahead of the control time (the controller takes the catch point, the one point of the
//! floor path the estimate gives), so the line is extrapolated backwards as well as forwards.

use nalgebra::{Point3, Vector3};
use shared_types::flight::{BallState, BallisticModel};

/// Where the ball's motion starts and how it is modelled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallOrigin {
    /// `t₀` (s, controller time).
    pub t0_secs: f64,
    /// `p₀` (m, world).
    pub p0: Vector3<f64>,
    /// `v₀` (m/s, world).
    pub v0: Vector3<f64>,
    /// Rolling on the floor (constant velocity) rather than flying.
    pub rolling: bool,
}

/// The predicted ball at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictedBall {
    /// Position (m, world).
    pub position: Vector3<f64>,
    /// Velocity (m/s, world).
    pub velocity: Vector3<f64>,
}

/// Incremental integrator of the ballistic model.
#[derive(Debug, Clone)]
pub struct BallPredictor {
    model: BallisticModel,
    origin: Option<BallOrigin>,
    state: Option<BallState>,
}

impl BallPredictor {
    /// A predictor for the ballistic `model`, with no ball yet.
    pub fn new(model: BallisticModel) -> Self {
        Self {
            model,
            origin: None,
            state: None,
        }
    }

    /// Starts predicting from `origin` (a new estimate or the prior). Nothing changes if it is
    /// the origin already in use.
    pub fn set_origin(&mut self, origin: BallOrigin) {
        if self.origin != Some(origin) {
            self.origin = Some(origin);
            self.state = None;
        }
    }

    /// The origin in use.
    pub fn origin(&self) -> Option<&BallOrigin> {
        self.origin.as_ref()
    }

    /// The ballistic model it integrates.
    pub fn model(&self) -> &BallisticModel {
        &self.model
    }

    /// The ball at `t_secs` (controller time), `None` without an origin or if the model cannot
    /// integrate (a non-finite origin). For a flying ball a time before `t₀` gives the state at
    /// `t₀`; a rolling one is on its line at any time.
    pub fn predict(&mut self, t_secs: f64) -> Option<PredictedBall> {
        let origin = self.origin?;
        if origin.rolling {
            let velocity = Vector3::new(origin.v0.x, origin.v0.y, 0.0);
            return Some(PredictedBall {
                position: origin.p0 + velocity * (t_secs - origin.t0_secs),
                velocity,
            });
        }
        let since_t0 = (t_secs - origin.t0_secs).max(0.0);
        let mut state = match self.state {
            Some(state) if state.time_secs <= since_t0 => state,
            _ => BallState::launch(Point3::from(origin.p0), origin.v0),
        };
        self.model.advance(&mut state, since_t0).ok()?;
        self.state = Some(state);
        Some(PredictedBall {
            position: state.position.coords,
            velocity: state.velocity,
        })
    }
}

/// Where the camera looks `since_bounce_secs` after a planned bounce: the window's mean until
/// the bounce, then the ball itself, reached `return_secs` after it along a smoothstep, so that
/// the look point and its velocity change without a jump. After the bounce the window's mean
/// lags below the rising ball by the half of it still before the bounce, and the ball left the
/// top of the image 0.07–0.1 s after it.
pub fn look_after_bounce(
    window: &PredictedBall,
    ball: &PredictedBall,
    since_bounce_secs: f64,
    return_secs: f64,
) -> PredictedBall {
    let u = (since_bounce_secs / return_secs).clamp(0.0, 1.0);
    let share = u * u * (3.0 - 2.0 * u);
    PredictedBall {
        position: window.position.lerp(&ball.position, share),
        velocity: window.velocity.lerp(&ball.velocity, share),
    }
}

/// Number of predictions [`WindowPredictor`] averages.
pub const WINDOW_SAMPLES: usize = 9;

/// The ball's motion averaged over the window `[t − h, t + h]` about the control time `t`: the
/// mean of [`WINDOW_SAMPLES`] predictions evenly spread over it, each integrated incrementally
/// by its own [`BallPredictor`]. Where the ball's path is smooth the mean is the ball itself, up
/// to `g·h²/6` of sag; at a bounce, where the ball's image reverses within a frame, its
/// vertical velocity turns over the window's `2h` instead. No allocation.
#[derive(Debug, Clone)]
pub struct WindowPredictor {
    samples: [BallPredictor; WINDOW_SAMPLES],
    half_window_secs: f64,
}

impl WindowPredictor {
    /// A window of `±half_window_secs` on the ballistic `model`, with no ball yet.
    pub fn new(model: BallisticModel, half_window_secs: f64) -> Self {
        Self {
            samples: std::array::from_fn(|_| BallPredictor::new(model)),
            half_window_secs,
        }
    }

    /// Starts predicting from `origin`, as [`BallPredictor::set_origin`].
    pub fn set_origin(&mut self, origin: BallOrigin) {
        for sample in &mut self.samples {
            sample.set_origin(origin);
        }
    }

    /// The mean position and velocity over the window about `t_secs`, `None` where a
    /// prediction is.
    pub fn predict(&mut self, t_secs: f64) -> Option<PredictedBall> {
        let step = 2.0 * self.half_window_secs / (WINDOW_SAMPLES - 1) as f64;
        let share = 1.0 / WINDOW_SAMPLES as f64;
        let mut mean = PredictedBall {
            position: Vector3::zeros(),
            velocity: Vector3::zeros(),
        };
        for (k, sample) in self.samples.iter_mut().enumerate() {
            let ball = sample.predict(t_secs - self.half_window_secs + step * k as f64)?;
            mean.position += ball.position * share;
            mean.velocity += ball.velocity * share;
        }
        Some(mean)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use shared_types::flight::{FlightConfig, drag_free_position, drag_free_velocity};

    fn drag_free_model() -> BallisticModel {
        let config = FlightConfig {
            drag_coefficient: 0.0,
            ..FlightConfig::default()
        };
        BallisticModel::new(&config).unwrap()
    }

    #[test]
    fn the_look_after_a_bounce_goes_from_the_window_to_the_ball_without_a_jump() {
        let window = PredictedBall {
            position: Vector3::new(2.0, 0.0, 0.2),
            velocity: Vector3::new(-3.0, 0.0, 0.0),
        };
        let ball = PredictedBall {
            position: Vector3::new(1.9, 0.1, 0.5),
            velocity: Vector3::new(-3.5, 0.2, 2.5),
        };
        let at = |since: f64| look_after_bounce(&window, &ball, since, 0.05);
        assert_eq!(at(-0.01), window);
        assert_eq!(at(0.0), window);
        assert_eq!(at(0.05), ball);
        assert_eq!(at(0.2), ball);
        // Halfway in time, halfway between (the smoothstep's symmetry).
        assert_relative_eq!(
            at(0.025).position,
            (window.position + ball.position) / 2.0,
            epsilon = 1e-12
        );
        // Continuous and monotone: each 1 ms moves the look point a little, always towards the
        // ball, and its speed of change is zero at both ends.
        let path = ball.position - window.position;
        let mut previous = at(0.0).position;
        for ms in 1..=50 {
            let now = at(f64::from(ms) * 1e-3).position;
            let step = (now - previous).dot(&path) / path.norm_squared();
            assert!((0.0..=0.05).contains(&step), "{ms} ms: step {step}");
            previous = now;
        }
        let first_step = (at(1e-3).position - window.position).norm() / path.norm();
        assert!(first_step < 2e-3, "{first_step}");
    }

    #[test]
    fn incremental_prediction_matches_the_drag_free_parabola() {
        let model = drag_free_model();
        let mut sut = BallPredictor::new(model);
        let origin = BallOrigin {
            t0_secs: 10.0,
            p0: Vector3::new(6.0, 0.2, 1.7),
            v0: Vector3::new(-6.0, 0.1, 3.0),
            rolling: false,
        };
        sut.set_origin(origin);
        let p0 = Point3::from(origin.p0);
        for step in 0..200 {
            let t = 10.0 + 0.002 * f64::from(step);
            let predicted = sut.predict(t).unwrap();
            let expected = drag_free_position(&p0, &origin.v0, &model.gravity(), t - 10.0);
            assert_relative_eq!(predicted.position, expected.coords, epsilon = 1e-9);
            let velocity = drag_free_velocity(&origin.v0, &model.gravity(), t - 10.0);
            assert_relative_eq!(predicted.velocity, velocity, epsilon = 1e-9);
        }
        // Going back in time restarts from t₀ and stays right.
        let back = sut.predict(10.1).unwrap();
        let expected = drag_free_position(&p0, &origin.v0, &model.gravity(), 0.1);
        assert_relative_eq!(back.position, expected.coords, epsilon = 1e-9);
    }

    #[test]
    fn the_window_of_a_parabola_is_the_parabola_sagged_by_its_mean_square_offset() {
        // Drag-free: the mean of p(t + s) over offsets s symmetric about 0 is
        // p(t) + g·mean(s²)/2, and the mean velocity is v(t).
        let model = drag_free_model();
        let half = 0.12;
        let mut sut = WindowPredictor::new(model, half);
        let origin = BallOrigin {
            t0_secs: 0.0,
            p0: Vector3::new(6.0, 0.2, 1.7),
            v0: Vector3::new(-6.0, 0.1, 3.0),
            rolling: false,
        };
        sut.set_origin(origin);
        let offsets = (0..WINDOW_SAMPLES)
            .map(|k| -half + 2.0 * half * k as f64 / (WINDOW_SAMPLES - 1) as f64);
        let mean_square = offsets.map(|s| s * s).sum::<f64>() / WINDOW_SAMPLES as f64;
        let p0 = Point3::from(origin.p0);
        for step in 0..100 {
            let t = 0.2 + 0.002 * f64::from(step);
            let mean = sut.predict(t).unwrap();
            let ball = drag_free_position(&p0, &origin.v0, &model.gravity(), t);
            let sag = model.gravity() * (0.5 * mean_square);
            assert_relative_eq!(mean.position, ball.coords + sag, epsilon = 1e-9);
            let velocity = drag_free_velocity(&origin.v0, &model.gravity(), t);
            assert_relative_eq!(mean.velocity, velocity, epsilon = 1e-9);
        }
    }

    #[test]
    fn the_window_turns_the_bounce_over_its_width() {
        // The peer: the same model integrated from the launch to each offset alone. At the
        // bounce the ball's vertical velocity flips; the window's is the mean of both sides.
        let model = BallisticModel::new(&FlightConfig::default()).unwrap();
        let origin = BallOrigin {
            t0_secs: 0.0,
            p0: Vector3::new(4.0, 0.0, 1.2),
            v0: Vector3::new(-5.0, 0.0, -1.0),
            rolling: false,
        };
        let mut ball = BallPredictor::new(model);
        ball.set_origin(origin);
        let bounce_secs = (1..1000)
            .map(|k| 0.001 * f64::from(k))
            .find(|&t| ball.predict(t).unwrap().velocity.z > 0.0)
            .unwrap();
        let half = 0.1;
        let mut sut = WindowPredictor::new(model, half);
        sut.set_origin(origin);
        for t in [bounce_secs - 0.15, bounce_secs, bounce_secs + 0.05] {
            let mean = sut.predict(t).unwrap();
            let mut expected = Vector3::zeros();
            for k in 0..WINDOW_SAMPLES {
                let s = -half + 2.0 * half * k as f64 / (WINDOW_SAMPLES - 1) as f64;
                let mut alone = BallPredictor::new(model);
                alone.set_origin(origin);
                expected += alone.predict(t + s).unwrap().velocity / WINDOW_SAMPLES as f64;
            }
            assert_relative_eq!(mean.velocity, expected, epsilon = 1e-9);
        }
        let falling = ball.predict(bounce_secs - 0.01).unwrap().velocity.z;
        let at_bounce = sut.predict(bounce_secs).unwrap().velocity.z;
        assert!(
            at_bounce.abs() < 0.5 * falling.abs(),
            "{at_bounce} vs {falling}"
        );
    }

    #[test]
    fn rolling_ball_moves_on_the_floor_at_constant_velocity() {
        let model = BallisticModel::new(&FlightConfig::default()).unwrap();
        let mut sut = BallPredictor::new(model);
        sut.set_origin(BallOrigin {
            t0_secs: 0.0,
            p0: Vector3::new(5.0, 0.3, 0.0425),
            v0: Vector3::new(-3.0, 0.2, 0.1),
            rolling: true,
        });
        let predicted = sut.predict(1.0).unwrap();
        assert_relative_eq!(predicted.position, Vector3::new(2.0, 0.5, 0.0425));
        assert_relative_eq!(predicted.velocity, Vector3::new(-3.0, 0.2, 0.0));
        // Before t₀ the ball was on the same line, behind p₀.
        let earlier = sut.predict(-0.5).unwrap();
        assert_relative_eq!(earlier.position, Vector3::new(6.5, 0.2, 0.0425));
    }
}
