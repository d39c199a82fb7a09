//! A whole simulated throw: ground truth at every physics step, at any time, and at 250 Hz.

use crate::ball::{BallPhysics, BallState, Phase};
use crate::dynamics::rk4_step;
use crate::simulator::{BallEvent, BallSimulator, SimulatorCreateError};
use thiserror::Error;

/// Period of the motion-capture truth log of the paper's OptiTrack system, 250 Hz (s).
pub const MOCAP_PERIOD_S: f64 = 1.0 / 250.0;

/// The ball's state at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// Time (s).
    pub time_s: f64,
    /// State at that time.
    pub state: BallState,
}

/// Why a trajectory could not be sampled.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum SampleError {
    /// The time lies before the throw starts.
    #[error("time {time_s} s lies before the trajectory starts at {start_s} s")]
    BeforeStart {
        /// Time asked for (s).
        time_s: f64,
        /// Start of the trajectory (s).
        start_s: f64,
    },
    /// The time lies after the simulated span and the ball was still moving then.
    #[error("time {time_s} s lies after the simulated span, which ends at {end_s} s")]
    AfterEnd {
        /// Time asked for (s).
        time_s: f64,
        /// End of the simulated span (s).
        end_s: f64,
    },
    /// The time is not finite.
    #[error("cannot sample at a time that is not finite ({time_s})")]
    NotFinite {
        /// Time asked for.
        time_s: f64,
    },
}

/// A simulated throw: the state at every physics step (the knots) and every event.
///
/// Between knots [`Trajectory::sample`] integrates from the knot before, with the same RK4 as the
/// simulation, so a sample is exactly what a simulation stopped at that time would give. Events
/// are knots, so no event lies between two of them.
#[derive(Debug, Clone)]
pub struct Trajectory {
    physics: BallPhysics,
    knots: Vec<TruthSample>,
    events: Vec<BallEvent>,
}

impl Trajectory {
    /// Simulates from `initial` at `start_s` for `duration_s`, or until the ball comes to rest.
    ///
    /// # Errors
    /// As [`BallSimulator::new`].
    pub fn simulate(
        physics: BallPhysics,
        initial: BallState,
        start_s: f64,
        duration_s: f64,
        step_s: f64,
    ) -> Result<Self, SimulatorCreateError> {
        Self::simulate_until(physics, initial, start_s, duration_s, step_s, |_| false)
    }

    /// As [`Trajectory::simulate`], but also stops after the first knot where `stop` holds.
    ///
    /// # Errors
    /// As [`BallSimulator::new`].
    pub fn simulate_until(
        physics: BallPhysics,
        initial: BallState,
        start_s: f64,
        duration_s: f64,
        step_s: f64,
        mut stop: impl FnMut(&BallState) -> bool,
    ) -> Result<Self, SimulatorCreateError> {
        let mut simulator = BallSimulator::new(physics, initial, start_s, step_s)?;
        let end_s = start_s + duration_s.max(0.0);
        let expected_knots = (duration_s.max(0.0) / step_s).ceil() as usize + 2;
        let mut knots = Vec::with_capacity(expected_knots);
        let mut events = Vec::new();
        knots.push(TruthSample {
            time_s: simulator.time_s(),
            state: *simulator.state(),
        });
        while simulator.time_s() < end_s && simulator.state().phase != Phase::Resting {
            if let Some(event) = simulator.step() {
                events.push(event);
            }
            knots.push(TruthSample {
                time_s: simulator.time_s(),
                state: *simulator.state(),
            });
            if stop(simulator.state()) {
                break;
            }
        }
        Ok(Self {
            physics,
            knots,
            events,
        })
    }

    /// The physical coefficients of the throw.
    #[must_use]
    pub fn physics(&self) -> &BallPhysics {
        &self.physics
    }

    /// Start time (s).
    #[must_use]
    pub fn start_s(&self) -> f64 {
        self.knots[0].time_s
    }

    /// Time of the last knot (s): the end of the span, or when the ball came to rest.
    #[must_use]
    pub fn end_s(&self) -> f64 {
        self.knots[self.knots.len() - 1].time_s
    }

    /// The state at every physics step and every event, in time order.
    #[must_use]
    pub fn knots(&self) -> &[TruthSample] {
        &self.knots
    }

    /// The events (impacts, start of rolling, rest), in time order.
    #[must_use]
    pub fn events(&self) -> &[BallEvent] {
        &self.events
    }

    /// Whether the ball had come to rest by the end of the span.
    #[must_use]
    pub fn came_to_rest(&self) -> bool {
        self.knots[self.knots.len() - 1].state.phase == Phase::Resting
    }

    /// Ground truth at any time of the span (after it too, once the ball rests).
    ///
    /// # Errors
    /// See [`SampleError`].
    pub fn sample(&self, time_s: f64) -> Result<BallState, SampleError> {
        if !time_s.is_finite() {
            return Err(SampleError::NotFinite { time_s });
        }
        if time_s < self.start_s() {
            return Err(SampleError::BeforeStart {
                time_s,
                start_s: self.start_s(),
            });
        }
        let last = self.knots[self.knots.len() - 1];
        if time_s > last.time_s {
            return if last.state.phase == Phase::Resting {
                Ok(last.state)
            } else {
                Err(SampleError::AfterEnd {
                    time_s,
                    end_s: last.time_s,
                })
            };
        }
        // The last knot at or before `time_s`; several knots can share an event's time, and the
        // last of them holds the state after the event.
        let index = self.knots.partition_point(|k| k.time_s <= time_s) - 1;
        let knot = self.knots[index];
        Ok(rk4_step(&self.physics, &knot.state, time_s - knot.time_s))
    }

    /// Ground truth every `period_s` from the start to the end of the span, like a motion-capture
    /// log ([`MOCAP_PERIOD_S`] for the paper's 250 Hz). Empty for a period that is not positive.
    pub fn truth_log(&self, period_s: f64) -> impl Iterator<Item = TruthSample> + '_ {
        let start_s = self.start_s();
        let count = if period_s > 0.0 && period_s.is_finite() {
            ((self.end_s() - start_s) / period_s).floor() as u64 + 1
        } else {
            0
        };
        (0..count).filter_map(move |i| {
            let time_s = start_s + i as f64 * period_s;
            self.sample(time_s)
                .ok()
                .map(|state| TruthSample { time_s, state })
        })
    }

    /// The first time at or after `after_s` where `g(state)` falls from above zero to zero or
    /// below, located by bisection to within 1e-12 s; `None` if it does not happen in the span.
    /// `g` should be continuous in time between events (a plane crossing, a height).
    pub fn first_crossing(&self, after_s: f64, g: impl Fn(&BallState) -> f64) -> Option<f64> {
        let from_s = after_s.max(self.start_s());
        let mut previous = TruthSample {
            time_s: from_s,
            state: self.sample(from_s).ok()?,
        };
        let first = self.knots.partition_point(|k| k.time_s <= from_s);
        for knot in &self.knots[first..] {
            if g(&previous.state) > 0.0 && g(&knot.state) <= 0.0 {
                let (mut lo, mut hi) = (previous.time_s, knot.time_s);
                while hi - lo > 1e-12 {
                    let mid = 0.5 * (lo + hi);
                    if mid <= lo || mid >= hi {
                        break;
                    }
                    let state = self.sample(mid).ok()?;
                    if g(&state) > 0.0 {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                return Some(hi);
            }
            previous = *knot;
        }
        None
    }
}
