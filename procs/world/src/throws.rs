//! Turning a scenario into throws.
//!
//! Determinism contract: throw `i` of a scenario depends only on the scenario and `i`. It draws
//! from ChaCha8 stream `i` of the scenario's seed, in a fixed order — kind of throw, then (per
//! attempt) the ball's coefficients, the release point, the kind's own draws, the thrower's
//! errors, the lighting — and the simulation is deterministic floating point. So the same file
//! and seed give the same throws bit for bit, in any order, on any number of threads.
//!
//! A draw whose launch cannot be solved, or whose ball does not behave as its kind requires (a
//! flying ball touching the floor before the target, a bouncing ball not bouncing exactly once
//! before it), is redrawn from the same stream, up to [`MAX_ATTEMPTS`] times.

use crate::aim::{
    AimError, BounceGoal, RollSpin, ThrowSpin, aim_bouncing, aim_flying, aim_rolling,
};
use crate::ball::{BallPhysics, BallState, Phase};
use crate::scenario::{Scenario, ScenarioError, SpinSpreads, TargetBox};
use crate::simulator::{BallEventKind, SimulatorCreateError};
use crate::trajectory::Trajectory;
use nalgebra::{Vector2, Vector3};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_distr::{Distribution, StandardUniform};
use thiserror::Error;

/// Longest a thrower waits past a throw's scheduled release for the arm to settle in its ready
/// pose (s), as a person throwing waits for the robot: after it the throw goes anyway, since an
/// arm that drove off may not come back.
pub const READY_WAIT_MAX_S: f64 = 3.0;

/// Draws tried per throw before giving up.
pub const MAX_ATTEMPTS: usize = 8;

/// A bouncing throw whose solved arrival lies further than this outside the scenario's
/// `bouncing.arrival_time_s` is redrawn (s).
pub const BOUNCE_ARRIVAL_SLACK_S: f64 = 0.3;

/// The three kinds of throw of the paper's campaign.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ThrowClass {
    /// Reaches the arm in the air.
    Flying,
    /// Bounces once on the floor before reaching the arm.
    Bouncing,
    /// Rolls along the floor to the goal line.
    Rolling,
}

impl ThrowClass {
    /// Every kind, in the paper's order.
    pub const ALL: [ThrowClass; 3] = [Self::Flying, Self::Bouncing, Self::Rolling];

    /// Its name: `flying`, `bouncing` or `rolling`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Flying => "flying",
            Self::Bouncing => "bouncing",
            Self::Rolling => "rolling",
        }
    }
}

/// A name that is not a [`ThrowClass`]'s.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown throw class {0:?}: flying, bouncing or rolling")]
pub struct UnknownThrowClass(pub String);

impl std::str::FromStr for ThrowClass {
    type Err = UnknownThrowClass;
    fn from_str(name: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|class| class.name() == name)
            .ok_or_else(|| UnknownThrowClass(name.to_owned()))
    }
}

/// One throw: its coefficients, its launch, its ground-truth trajectory from release (t = 0).
#[derive(Debug, Clone)]
pub struct Throw {
    /// Index of the throw in its scenario.
    pub index: u64,
    /// Kind of throw.
    pub class: ThrowClass,
    /// The coefficients drawn for this throw.
    pub physics: BallPhysics,
    /// The state at release, t = 0.
    pub release: BallState,
    /// Where the thrower aimed: the interception point, or the point on the goal line (m).
    pub aim_point_in_world: Vector3<f64>,
    /// When the ball was meant to get there, after release (s).
    pub intended_arrival_s: f64,
    /// Ground truth from release.
    pub trajectory: Trajectory,
    /// First time the ball's centre is inside the arm's reachable sphere (s), if ever.
    pub workspace_entry_s: Option<f64>,
    /// Closest distance of the ball's centre to the centre of the reachable sphere (m).
    pub closest_to_reach_centre_m: f64,
    /// Scene illumination for the renderer, relative to nominal.
    pub illumination: f64,
    /// Depth of the shadows on the path for the renderer (fraction of light lost).
    pub shadow_depth: f64,
}

impl Throw {
    /// Whether the path passes through the reachable workspace at all: a throw for which this
    /// is false is unreachable, not a miss.
    #[must_use]
    pub fn passes_through_workspace(&self) -> bool {
        self.workspace_entry_s.is_some()
    }
}

/// Why a throw could not be made.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ThrowError {
    /// Every draw failed to give a throw of its kind.
    #[error("throw {index} ({class:?}): no valid launch in {attempts} draws; last: {last}")]
    Unsolvable {
        /// Index of the throw.
        index: u64,
        /// Its kind.
        class: ThrowClass,
        /// Draws tried.
        attempts: usize,
        /// Why the last draw failed.
        last: AimError,
    },
    /// The simulation of the solved launch could not start.
    #[error("throw {index}: {source}")]
    Simulation {
        /// Index of the throw.
        index: u64,
        /// The simulator's error.
        source: SimulatorCreateError,
    },
}

/// Makes the throws of a scenario.
#[derive(Debug, Clone)]
pub struct ThrowGenerator {
    scenario: Scenario,
}

impl ThrowGenerator {
    /// A generator for a validated scenario.
    ///
    /// # Errors
    /// [`ScenarioError::Invalid`] if the scenario does not validate.
    pub fn new(scenario: Scenario) -> Result<Self, ScenarioError> {
        scenario.validate()?;
        Ok(Self { scenario })
    }

    /// The scenario.
    #[must_use]
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Throw number `index` of the scenario.
    ///
    /// # Errors
    /// See [`ThrowError`].
    pub fn throw(&self, index: u64) -> Result<Throw, ThrowError> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.scenario.seed);
        rng.set_stream(index);
        let class = self.draw_class(&mut rng);
        let mut last = AimError::NoSolution {
            what: "no draw tried",
        };
        for _ in 0..MAX_ATTEMPTS {
            match self.attempt(index, class, &mut rng) {
                Ok(throw) => return Ok(throw),
                Err(Failure::Aim(e)) => last = e,
                Err(Failure::Simulation(source)) => {
                    return Err(ThrowError::Simulation { index, source });
                }
            }
        }
        Err(ThrowError::Unsolvable {
            index,
            class,
            attempts: MAX_ATTEMPTS,
            last,
        })
    }

    fn draw_class(&self, rng: &mut ChaCha8Rng) -> ThrowClass {
        let mix = &self.scenario.mix;
        let u: f64 = StandardUniform.sample(rng);
        let pick = u * (mix.flying + mix.bouncing + mix.rolling);
        if pick < mix.flying {
            ThrowClass::Flying
        } else if pick < mix.flying + mix.bouncing || mix.rolling == 0.0 {
            ThrowClass::Bouncing
        } else {
            ThrowClass::Rolling
        }
    }

    fn attempt(
        &self,
        index: u64,
        class: ThrowClass,
        rng: &mut ChaCha8Rng,
    ) -> Result<Throw, Failure> {
        let s = &self.scenario;
        let physics = s.physics_with(|spread| spread.sample(rng));
        let thrower = Vector2::new(s.thrower.x_m.sample(rng), s.thrower.y_m.sample(rng));
        let (release, aim_point, intended_arrival_s, launch) = match class {
            ThrowClass::Flying => {
                let f = &s.flying;
                let release = Vector3::new(thrower.x, thrower.y, f.release_height_m.sample(rng));
                let target = draw_target(&f.target, rng);
                let flight_time_s = f.flight_time_s.sample(rng);
                let spin = draw_spin(&f.spin, rng);
                let v = aim_flying(&physics, &release, &target, flight_time_s, &spin, s.step_s)?;
                (
                    release,
                    target,
                    flight_time_s,
                    Launch::Air { velocity: v, spin },
                )
            }
            ThrowClass::Bouncing => {
                let b = &s.bouncing;
                let release = Vector3::new(thrower.x, thrower.y, b.release_height_m.sample(rng));
                let target = draw_target(&b.target, rng);
                let fraction = b.bounce_fraction.sample(rng);
                let preferred_arrival_s = b.arrival_time_s.sample(rng);
                let spin = draw_spin(&b.spin, rng);
                let window = &b.arrival_time_s;
                let slack = BOUNCE_ARRIVAL_SLACK_S;
                let goal = BounceGoal {
                    target_in_world: target,
                    bounce_fraction: fraction,
                    preferred_arrival_s,
                    acceptable_arrival_s: window.min - slack..=window.max + slack,
                };
                let aim = aim_bouncing(&physics, &release, &goal, &spin, s.step_s)?;
                let launch = Launch::Air {
                    velocity: aim.velocity_in_world,
                    spin,
                };
                (release, target, aim.arrival_time_s, launch)
            }
            ThrowClass::Rolling => {
                let r = &s.rolling;
                let goal_y_m = r.goal_y_m.sample(rng);
                let arrival_time_s = r.arrival_time_s.sample(rng);
                let spin = RollSpin {
                    roll_fraction: r.roll_fraction.sample(rng),
                    hook_spin_rad_s: r.hook_spin_rad_s.sample(rng),
                    vertical_spin_rad_s: r.vertical_spin_rad_s.sample(rng),
                };
                let v = aim_rolling(
                    &physics,
                    &thrower,
                    r.goal_line_x_m,
                    goal_y_m,
                    arrival_time_s,
                    &spin,
                    s.step_s,
                )?;
                let release = Vector3::new(thrower.x, thrower.y, physics.contact_height_m());
                let goal = Vector3::new(r.goal_line_x_m, goal_y_m, physics.contact_height_m());
                (
                    release,
                    goal,
                    arrival_time_s,
                    Launch::Floor { velocity: v, spin },
                )
            }
        };

        // The thrower's execution errors, drawn for every kind so the stream stays aligned.
        let speed_factor = 1.0 + s.thrower.speed_error.sample(rng);
        let azimuth_error = s.thrower.aim_error_rad.sample(rng);
        let elevation_error = s.thrower.aim_error_rad.sample(rng);
        let illumination = s.camera.illumination.sample(rng);
        let shadow_depth = s.camera.shadow_depth.sample(rng);

        let release_state = match launch {
            Launch::Air { velocity, spin } => {
                let v = perturb(&velocity, speed_factor, azimuth_error, elevation_error);
                BallState::flying(release, v, spin.in_world(&v))
            }
            Launch::Floor { velocity, spin } => {
                let v = perturb(&velocity, speed_factor, azimuth_error, 0.0);
                BallState::on_floor(
                    &physics,
                    release.x,
                    release.y,
                    v,
                    spin.in_world(&physics, &v),
                )
            }
        };
        let trajectory = Trajectory::simulate(physics, release_state, 0.0, s.duration_s, s.step_s)
            .map_err(Failure::Simulation)?;
        check_class(class, &trajectory, &aim_point)?;

        let centre = Vector3::from(s.arm.reach_centre_in_world);
        let mut workspace_entry_s = None;
        let mut closest = f64::INFINITY;
        for knot in trajectory.knots() {
            let distance = (knot.state.position_in_world - centre).norm();
            closest = closest.min(distance);
            if workspace_entry_s.is_none() && distance <= s.arm.reach_radius_m {
                workspace_entry_s = Some(knot.time_s);
            }
        }
        Ok(Throw {
            index,
            class,
            physics,
            release: release_state,
            aim_point_in_world: aim_point,
            intended_arrival_s,
            trajectory,
            workspace_entry_s,
            closest_to_reach_centre_m: closest,
            illumination,
            shadow_depth,
        })
    }
}

enum Launch {
    Air {
        velocity: Vector3<f64>,
        spin: ThrowSpin,
    },
    Floor {
        velocity: Vector3<f64>,
        spin: RollSpin,
    },
}

enum Failure {
    Aim(AimError),
    Simulation(SimulatorCreateError),
}

impl From<AimError> for Failure {
    fn from(e: AimError) -> Self {
        Failure::Aim(e)
    }
}

fn draw_target(target: &TargetBox, rng: &mut ChaCha8Rng) -> Vector3<f64> {
    let x = target.x_m.sample(rng);
    let y = target.y_m.sample(rng);
    let z = target.z_m.sample(rng);
    Vector3::new(x, y, z)
}

fn draw_spin(spin: &SpinSpreads, rng: &mut ChaCha8Rng) -> ThrowSpin {
    let backspin_rad_s = spin.backspin_rad_s.sample(rng);
    let sidespin_rad_s = spin.sidespin_rad_s.sample(rng);
    let gyrospin_rad_s = spin.gyrospin_rad_s.sample(rng);
    ThrowSpin {
        backspin_rad_s,
        sidespin_rad_s,
        gyrospin_rad_s,
    }
}

/// Scales the speed and turns the direction by azimuth and elevation errors (rad).
fn perturb(v: &Vector3<f64>, speed_factor: f64, azimuth: f64, elevation: f64) -> Vector3<f64> {
    let speed = v.norm() * speed_factor;
    let psi = v.y.atan2(v.x) + azimuth;
    let theta = v.z.atan2(v.x.hypot(v.y)) + elevation;
    speed
        * Vector3::new(
            theta.cos() * psi.cos(),
            theta.cos() * psi.sin(),
            theta.sin(),
        )
}

/// Refuses a ball that does not behave as its kind requires.
fn check_class(
    class: ThrowClass,
    trajectory: &Trajectory,
    aim_point: &Vector3<f64>,
) -> Result<(), Failure> {
    let crossing = trajectory.first_crossing(0.0, |s| s.position_in_world.x - aim_point.x);
    let Some(crossing_s) = crossing else {
        return Err(AimError::NoSolution {
            what: "the ball never reaches the target plane",
        }
        .into());
    };
    let impacts_before = trajectory
        .events()
        .iter()
        .filter(|e| e.time_s <= crossing_s)
        .filter(|e| matches!(e.kind, BallEventKind::Bounce(_) | BallEventKind::Landing(_)))
        .count();
    match class {
        ThrowClass::Flying if impacts_before > 0 => Err(AimError::NoSolution {
            what: "the flying ball touches the floor before the target",
        }
        .into()),
        ThrowClass::Bouncing if impacts_before != 1 => Err(AimError::NoSolution {
            what: "the bouncing ball does not bounce exactly once before the target",
        }
        .into()),
        ThrowClass::Rolling
            if trajectory
                .knots()
                .iter()
                .any(|k| k.state.phase == Phase::Flying) =>
        {
            Err(AimError::NoSolution {
                what: "the rolling ball leaves the floor",
            }
            .into())
        }
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_names_round_trip_and_an_unknown_one_is_named() {
        for class in ThrowClass::ALL {
            assert_eq!(class.name().parse(), Ok(class));
        }
        let error = "lobbed".parse::<ThrowClass>().unwrap_err();
        assert!(error.to_string().contains("\"lobbed\""), "{error}");
    }
}
