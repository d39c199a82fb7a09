//! Stepping the ball on a fixed time grid, with located events.
//!
//! The simulator integrates with RK4 on the grid t₀ + n·h. Each step looks at its end for an
//! event of the current phase — the ball reaching the floor (flying), the slip vanishing
//! (sliding), the velocity vanishing (rolling) — and, if one happened, bisects the step to within
//! [`EVENT_TIME_TOLERANCE_S`] of the event time, so a fast ball never tunnels into the floor and
//! never bounces late. The rest of that step is integrated from the event, so the grid stays put.
//! Advancing to a time between grid points integrates a partial step that is not kept: how a
//! caller slices time never changes the trajectory.

use crate::ball::{BallPhysics, BallState, Phase, PhysicsError};
use crate::contact::{ImpactOutcome, floor_impact};
use crate::dynamics::{event_reference, rk4_step};
use nalgebra::Vector3;
use thiserror::Error;

/// Default physics step (s).
pub const DEFAULT_STEP_S: f64 = 0.25e-3;
/// Largest physics step allowed (s).
pub const MAX_STEP_S: f64 = 0.5e-3;
/// Events are located to within this time (s).
pub const EVENT_TIME_TOLERANCE_S: f64 = 1e-12;

/// Something that changed the ball's phase or velocity discontinuously.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BallEventKind {
    /// The ball hit the floor and bounced back into the air.
    Bounce(ImpactOutcome),
    /// The ball hit the floor too softly to leave it again and now slides or rolls.
    Landing(ImpactOutcome),
    /// A sliding ball's contact point stopped slipping: it rolls from here on.
    RollingStarted,
    /// A rolling ball stopped.
    CameToRest,
}

/// An event with the time it happened and the state right after it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallEvent {
    /// Time of the event (s).
    pub time_s: f64,
    /// State right after the event.
    pub state_after: BallState,
    /// What happened.
    pub kind: BallEventKind,
}

/// Why a simulator could not be created.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimulatorCreateError {
    /// A physical coefficient is meaningless.
    #[error(transparent)]
    Physics(#[from] PhysicsError),
    /// The step is not in (0, [`MAX_STEP_S`]].
    #[error("physics step {step_s} s is not in (0, {MAX_STEP_S}] s")]
    Step {
        /// The step asked for (s).
        step_s: f64,
    },
    /// The start time or a component of the initial state is not finite.
    #[error("initial time or state is not finite")]
    NotFinite,
    /// The ball starts (partly) inside the floor.
    #[error("ball centre starts {depth_m} m below its contact height with the floor")]
    BelowFloor {
        /// How far below the contact height the centre is (m).
        depth_m: f64,
    },
    /// A sliding, rolling or resting ball does not sit on the floor.
    #[error("a ball in phase {phase:?} must sit on the floor; its centre is {gap_m} m off")]
    NotOnFloor {
        /// The phase given.
        phase: Phase,
        /// Height of the centre above its contact height (m).
        gap_m: f64,
    },
}

/// Why the simulator could not advance.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum AdvanceError {
    /// The requested time lies before the simulator's current time.
    #[error("cannot advance to {requested_s} s: the simulation is already at {current_s} s")]
    Backwards {
        /// Time asked for (s).
        requested_s: f64,
        /// Current time (s).
        current_s: f64,
    },
    /// The requested time is not finite.
    #[error("cannot advance to a time that is not finite ({requested_s})")]
    NotFinite {
        /// Time asked for.
        requested_s: f64,
    },
}

/// The ball of the simulated cell, stepped in time. Allocation-free.
#[derive(Debug, Clone)]
pub struct BallSimulator {
    physics: BallPhysics,
    step_s: f64,
    origin_s: f64,
    steps_done: u64,
    time_s: f64,
    state: BallState,
}

/// Floating-point slack on the floor constraint of an on-floor initial state (m).
const ON_FLOOR_TOLERANCE_M: f64 = 1e-9;

impl BallSimulator {
    /// A simulator starting from `initial` at `time_s` (the origin of its time grid), with a
    /// physics step of `step_s`. A ball given in a floor phase must sit on the floor; its phase
    /// is then recomputed from its slip (see [`BallState::on_floor`]).
    ///
    /// # Errors
    /// See [`SimulatorCreateError`].
    pub fn new(
        physics: BallPhysics,
        initial: BallState,
        time_s: f64,
        step_s: f64,
    ) -> Result<Self, SimulatorCreateError> {
        physics.validate()?;
        if !(step_s > 0.0 && step_s <= MAX_STEP_S) {
            return Err(SimulatorCreateError::Step { step_s });
        }
        let finite = |v: &Vector3<f64>| v.iter().all(|c| c.is_finite());
        if !time_s.is_finite()
            || !finite(&initial.position_in_world)
            || !finite(&initial.velocity_in_world)
            || !finite(&initial.spin_in_world)
        {
            return Err(SimulatorCreateError::NotFinite);
        }
        let gap_m = initial.position_in_world.z - physics.contact_height_m();
        let mut state = initial;
        if initial.phase == Phase::Flying {
            if gap_m < -ON_FLOOR_TOLERANCE_M {
                return Err(SimulatorCreateError::BelowFloor { depth_m: -gap_m });
            }
            state.position_in_world.z = state.position_in_world.z.max(physics.contact_height_m());
        } else {
            if gap_m.abs() > ON_FLOOR_TOLERANCE_M {
                return Err(SimulatorCreateError::NotOnFloor {
                    phase: initial.phase,
                    gap_m,
                });
            }
            let p = initial.position_in_world;
            state = BallState::on_floor(
                &physics,
                p.x,
                p.y,
                initial.velocity_in_world,
                initial.spin_in_world,
            );
        }
        Ok(Self {
            physics,
            step_s,
            origin_s: time_s,
            steps_done: 0,
            time_s,
            state,
        })
    }

    /// The physical coefficients.
    #[must_use]
    pub fn physics(&self) -> &BallPhysics {
        &self.physics
    }

    /// The physics step h (s).
    #[must_use]
    pub fn step_s(&self) -> f64 {
        self.step_s
    }

    /// Time of the latest committed state (s): a grid point or an event.
    #[must_use]
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The latest committed state.
    #[must_use]
    pub fn state(&self) -> &BallState {
        &self.state
    }

    /// The next grid point after the current time (s).
    #[must_use]
    pub fn next_grid_time_s(&self) -> f64 {
        self.grid_time(self.steps_done + 1)
    }

    fn grid_time(&self, index: u64) -> f64 {
        // Computed from the index, not accumulated, so the grid never drifts.
        self.origin_s + index as f64 * self.step_s
    }

    fn event_within(&self, start: &BallState, end: &BallState) -> bool {
        match start.phase {
            Phase::Flying => end.position_in_world.z < self.physics.contact_height_m(),
            Phase::Sliding => {
                let reference = event_reference(&self.physics, start);
                let slip = self
                    .physics
                    .contact_slip_velocity(&end.velocity_in_world, &end.spin_in_world);
                slip.dot(&reference) <= 0.0
            }
            Phase::Rolling => end.velocity_in_world.dot(&start.velocity_in_world) <= 0.0,
            Phase::Resting => false,
        }
    }

    /// Applies the event that the phase of `at_event` just reached.
    fn resolve(&self, at_event: BallState, time_s: f64) -> BallEvent {
        let physics = &self.physics;
        let p = at_event.position_in_world;
        let (state_after, kind) = match at_event.phase {
            Phase::Flying => {
                let outcome = floor_impact(
                    physics,
                    &at_event.velocity_in_world,
                    &at_event.spin_in_world,
                );
                if outcome.velocity_out.z < physics.contact.landing_speed_m_s {
                    let state = BallState::on_floor(
                        physics,
                        p.x,
                        p.y,
                        outcome.velocity_out,
                        outcome.spin_out,
                    );
                    (state, BallEventKind::Landing(outcome))
                } else {
                    let mut position = p;
                    position.z = physics.contact_height_m();
                    let state = BallState::flying(position, outcome.velocity_out, outcome.spin_out);
                    (state, BallEventKind::Bounce(outcome))
                }
            }
            Phase::Sliding => {
                let velocity = at_event.velocity_in_world;
                let state = BallState {
                    spin_in_world: physics.rolling_spin(&velocity, at_event.spin_in_world.z),
                    phase: Phase::Rolling,
                    ..at_event
                };
                (state, BallEventKind::RollingStarted)
            }
            Phase::Rolling | Phase::Resting => {
                let state = BallState {
                    velocity_in_world: Vector3::zeros(),
                    spin_in_world: Vector3::zeros(),
                    phase: Phase::Resting,
                    ..at_event
                };
                (state, BallEventKind::CameToRest)
            }
        };
        BallEvent {
            time_s,
            state_after,
            kind,
        }
    }

    /// Advances to the next grid point, or to the first event before it; returns that event.
    pub fn step(&mut self) -> Option<BallEvent> {
        let grid_time = self.next_grid_time_s();
        let dt = grid_time - self.time_s;
        let end = rk4_step(&self.physics, &self.state, dt);
        if !self.event_within(&self.state, &end) {
            self.state = end;
            self.time_s = grid_time;
            self.steps_done += 1;
            return None;
        }
        // Bisect [0, dt] for the event; `hi` always has the event behind it.
        let (mut lo, mut hi, mut at_hi) = (0.0_f64, dt, end);
        while hi - lo > EVENT_TIME_TOLERANCE_S {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            let trial = rk4_step(&self.physics, &self.state, mid);
            if self.event_within(&self.state, &trial) {
                hi = mid;
                at_hi = trial;
            } else {
                lo = mid;
            }
        }
        let event_time = if hi >= dt {
            self.steps_done += 1;
            grid_time
        } else {
            self.time_s + hi
        };
        let event = self.resolve(at_hi, event_time);
        self.state = event.state_after;
        self.time_s = event_time;
        Some(event)
    }

    /// Advances to `time_s`, calling `on_event` for every event on the way, and returns the state
    /// at `time_s`. Events are located within [`EVENT_TIME_TOLERANCE_S`]; if one falls that close
    /// to `time_s`, the state returned is the one right after it.
    ///
    /// # Errors
    /// [`AdvanceError::Backwards`] if `time_s` lies before the current time,
    /// [`AdvanceError::NotFinite`] if it is not finite.
    pub fn advance_to_with(
        &mut self,
        time_s: f64,
        mut on_event: impl FnMut(&BallEvent),
    ) -> Result<BallState, AdvanceError> {
        if !time_s.is_finite() {
            return Err(AdvanceError::NotFinite {
                requested_s: time_s,
            });
        }
        if time_s < self.time_s - EVENT_TIME_TOLERANCE_S {
            return Err(AdvanceError::Backwards {
                requested_s: time_s,
                current_s: self.time_s,
            });
        }
        loop {
            if self.time_s >= time_s {
                return Ok(self.state);
            }
            if self.state.phase == Phase::Resting {
                // Nothing changes any more: jump over the grid points instead of stepping them.
                let passed = ((time_s - self.origin_s) / self.step_s).floor().max(0.0) as u64;
                self.steps_done = self.steps_done.max(passed);
                return Ok(self.state);
            }
            if self.next_grid_time_s() <= time_s {
                if let Some(event) = self.step() {
                    on_event(&event);
                }
                continue;
            }
            let partial = rk4_step(&self.physics, &self.state, time_s - self.time_s);
            if !self.event_within(&self.state, &partial) {
                return Ok(partial);
            }
            // An event lies before `time_s`: the full step finds it exactly as it would have
            // without the partial look, which keeps the trajectory independent of the caller.
            if let Some(event) = self.step() {
                on_event(&event);
            }
        }
    }

    /// [`BallSimulator::advance_to_with`] without looking at the events.
    ///
    /// # Errors
    /// As [`BallSimulator::advance_to_with`].
    pub fn advance_to(&mut self, time_s: f64) -> Result<BallState, AdvanceError> {
        self.advance_to_with(time_s, |_| {})
    }
}
