//! Solving launch conditions: what a thrower must do for a throw to arrive where it should.
//!
//! Each kind of throw is a shooting problem on the full simulation (drag, lift, spin, friction),
//! solved by damped Newton iterations with a forward-difference Jacobian:
//!
//! - **flying**: the launch velocity v₀ such that p(T) = target (3 equations, 3 unknowns);
//! - **bouncing**: v₀ such that the first impact lies a given fraction of the way to the target
//!   and the ball then crosses the plane x = x_target at the target's (y, z);
//! - **rolling**: launch speed and heading on the floor such that the ball crosses the goal line
//!   at the aimed y at the given time.

use crate::ball::{BallPhysics, BallState};
use crate::simulator::{BallEventKind, BallSimulator, SimulatorCreateError};
use crate::trajectory::Trajectory;
use nalgebra::{DMatrix, DVector, SMatrix, SVector, Vector2, Vector3};
use std::ops::RangeInclusive;
use thiserror::Error;

/// Why no launch could be found.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum AimError {
    /// The simulation could not start from a trial launch.
    #[error(transparent)]
    Simulation(#[from] SimulatorCreateError),
    /// No trial launch produced what the throw needs (a bounce, a crossing of the target plane).
    #[error("no launch found: {what}")]
    NoSolution {
        /// What was missing.
        what: &'static str,
    },
    /// Newton's iterations stalled before the residual fell below tolerance.
    #[error("launch solve did not converge; residual {residual} after {iterations} iterations")]
    NoConvergence {
        /// Norm of the best residual (m, or m and s for rolling throws).
        residual: f64,
        /// Iterations run.
        iterations: usize,
    },
}

/// Spin at release in the throw's frame (forward f̂ = horizontal launch direction, up ẑ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrowSpin {
    /// About f̂ × ẑ (rad/s): lifts the ball.
    pub backspin_rad_s: f64,
    /// About ẑ (rad/s): bends the path to the left of f̂.
    pub sidespin_rad_s: f64,
    /// About f̂ (rad/s).
    pub gyrospin_rad_s: f64,
}

impl ThrowSpin {
    /// The spin in the world frame for a ball launched at `velocity`.
    #[must_use]
    pub fn in_world(&self, velocity: &Vector3<f64>) -> Vector3<f64> {
        let forward = horizontal_direction(velocity);
        self.backspin_rad_s * forward.cross(&Vector3::z())
            + self.sidespin_rad_s * Vector3::z()
            + self.gyrospin_rad_s * forward
    }
}

/// Spin of a ball released on the floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RollSpin {
    /// Forward spin as a fraction of the rolling spin (1 rolls at once, 0 skids).
    pub roll_fraction: f64,
    /// Spin about the direction of travel (rad/s).
    pub hook_spin_rad_s: f64,
    /// Spin about the vertical (rad/s).
    pub vertical_spin_rad_s: f64,
}

impl RollSpin {
    /// The spin in the world frame for a ball released on the floor at `velocity`.
    #[must_use]
    pub fn in_world(&self, physics: &BallPhysics, velocity: &Vector3<f64>) -> Vector3<f64> {
        self.roll_fraction * physics.rolling_spin(velocity, 0.0)
            + self.hook_spin_rad_s * horizontal_direction(velocity)
            + self.vertical_spin_rad_s * Vector3::z()
    }
}

fn horizontal_direction(v: &Vector3<f64>) -> Vector3<f64> {
    let h = Vector3::new(v.x, v.y, 0.0);
    let n = h.norm();
    if n > 0.0 { h / n } else { Vector3::x() }
}

/// Residual tolerance of the solves (m; s for the rolling arrival time).
const TOLERANCE: f64 = 1e-6;
const MAX_ITERATIONS: usize = 30;

/// Damped Newton on `residual`, with a forward-difference Jacobian of relative step 1e-7.
fn newton<const N: usize>(
    start: SVector<f64, N>,
    mut residual: impl FnMut(&SVector<f64, N>) -> Result<Option<SVector<f64, N>>, AimError>,
) -> Result<SVector<f64, N>, AimError> {
    let mut x = start;
    let mut r = residual(&x)?.ok_or(AimError::NoSolution {
        what: "the first guess misses the target plane",
    })?;
    for iteration in 0..MAX_ITERATIONS {
        if r.norm() < TOLERANCE {
            return Ok(x);
        }
        let mut jacobian = SMatrix::<f64, N, N>::zeros();
        for j in 0..N {
            let h = 1e-7 * x[j].abs().max(1.0);
            let mut xh = x;
            xh[j] += h;
            let rh = residual(&xh)?.ok_or(AimError::NoConvergence {
                residual: r.norm(),
                iterations: iteration,
            })?;
            jacobian.set_column(j, &((rh - r) / h));
        }
        // Dynamic storage: nalgebra's LU is not generic over a const dimension.
        let step = DMatrix::from_column_slice(N, N, jacobian.as_slice())
            .lu()
            .solve(&DVector::from_column_slice((-r).as_slice()))
            .map(|d| SVector::<f64, N>::from_column_slice(d.as_slice()))
            .ok_or(AimError::NoConvergence {
                residual: r.norm(),
                iterations: iteration,
            })?;
        // Halve the step until the residual falls (the event structure can change far away).
        let mut scale = 1.0;
        let mut accepted = false;
        for _ in 0..12 {
            let trial = x + step * scale;
            if let Some(rt) = residual(&trial)?
                && rt.norm() < r.norm()
            {
                x = trial;
                r = rt;
                accepted = true;
                break;
            }
            scale *= 0.5;
        }
        if !accepted {
            return Err(AimError::NoConvergence {
                residual: r.norm(),
                iterations: iteration,
            });
        }
    }
    if r.norm() < TOLERANCE {
        Ok(x)
    } else {
        Err(AimError::NoConvergence {
            residual: r.norm(),
            iterations: MAX_ITERATIONS,
        })
    }
}

/// Launch velocity that brings a ball released at `release_in_world` with `spin` to
/// `target_in_world` after `flight_time_s`. The drag-free parabola gives the first guess
/// v₀ = (target − release − ½ g T²)/T.
///
/// # Errors
/// See [`AimError`].
pub fn aim_flying(
    physics: &BallPhysics,
    release_in_world: &Vector3<f64>,
    target_in_world: &Vector3<f64>,
    flight_time_s: f64,
    spin: &ThrowSpin,
    step_s: f64,
) -> Result<Vector3<f64>, AimError> {
    let t = flight_time_s;
    let guess = (target_in_world - release_in_world - 0.5 * physics.gravity() * t * t) / t;
    newton(guess, |v| {
        let start = BallState::flying(*release_in_world, *v, spin.in_world(v));
        let mut simulator = BallSimulator::new(*physics, start, 0.0, step_s)?;
        let end = simulator.advance_to(t).map_err(|_| AimError::NoSolution {
            what: "flight time is not a finite positive time",
        })?;
        Ok(Some(end.position_in_world - target_in_world))
    })
}

/// A solved bouncing throw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BounceAim {
    /// Launch velocity (m/s).
    pub velocity_in_world: Vector3<f64>,
    /// Time of the bounce after release (s).
    pub bounce_time_s: f64,
    /// Time at which the ball reaches the target after release (s).
    pub arrival_time_s: f64,
}

/// What a trial bouncing throw did: its residual, bounce time and arrival time.
fn bounce_trial(
    physics: &BallPhysics,
    release: &Vector3<f64>,
    target: &Vector3<f64>,
    bounce_fraction: f64,
    spin: &ThrowSpin,
    step_s: f64,
    velocity: &Vector3<f64>,
) -> Result<Option<(Vector3<f64>, f64, f64)>, AimError> {
    let to_target = Vector3::new(target.x - release.x, target.y - release.y, 0.0);
    let distance = to_target.norm();
    let direction = to_target / distance;
    let start = BallState::flying(*release, *velocity, spin.in_world(velocity));
    // Long enough for any throw that bounces before the target at a sensible speed.
    let duration_s = 4.0;
    let beyond_x = target.x - 0.2;
    let trajectory = Trajectory::simulate_until(*physics, start, 0.0, duration_s, step_s, |s| {
        s.position_in_world.x < beyond_x
    })?;
    let Some(bounce) = trajectory.events().first() else {
        return Ok(None);
    };
    let BallEventKind::Bounce(_) = bounce.kind else {
        return Ok(None);
    };
    let at_bounce = bounce.state_after.position_in_world - release;
    let along = Vector3::new(at_bounce.x, at_bounce.y, 0.0).dot(&direction);
    let Some(arrival_s) =
        trajectory.first_crossing(bounce.time_s, |s| s.position_in_world.x - target.x)
    else {
        return Ok(None);
    };
    if trajectory
        .events()
        .get(1)
        .is_some_and(|second| second.time_s <= arrival_s)
    {
        return Ok(None); // bounced twice before the target
    }
    let Ok(at_target) = trajectory.sample(arrival_s) else {
        return Ok(None);
    };
    let p = at_target.position_in_world;
    Ok(Some((
        Vector3::new(
            along - bounce_fraction * distance,
            p.y - target.y,
            p.z - target.z,
        ),
        bounce.time_s,
        arrival_s,
    )))
}

/// What a bouncing throw must do.
#[derive(Debug, Clone, PartialEq)]
pub struct BounceGoal {
    /// The point the ball must pass through after its bounce (m).
    pub target_in_world: Vector3<f64>,
    /// Where the bounce lies, as a fraction of the horizontal way from release to target.
    pub bounce_fraction: f64,
    /// The arrival time to prefer among the launches that do it (s after release).
    pub preferred_arrival_s: f64,
    /// Arrival times that are acceptable at all (s after release).
    pub acceptable_arrival_s: RangeInclusive<f64>,
}

/// Launch velocity for a ball released at `release_in_world` that bounces once, the goal's
/// `bounce_fraction` of the horizontal way to its target, and then passes through the target.
///
/// Several launches do that — a low fast one that bounces early, lobs that bounce late, ones that
/// meet the target rising or falling — so the first guess comes from a scan over the time to the
/// bounce: for each time, the drag-free launch that reaches the bounce point then is simulated,
/// and where the height error at the target plane changes sign between two scan points a
/// solution lies. These are refined by Newton's method in order of how close their arrival is
/// to `preferred_arrival_s`; the first whose arrival time lies in `acceptable_arrival_s` wins.
///
/// # Errors
/// See [`AimError`].
pub fn aim_bouncing(
    physics: &BallPhysics,
    release_in_world: &Vector3<f64>,
    goal: &BounceGoal,
    spin: &ThrowSpin,
    step_s: f64,
) -> Result<BounceAim, AimError> {
    let release = release_in_world;
    let target = &goal.target_in_world;
    let bounce_fraction = goal.bounce_fraction;
    let preferred_arrival_s = goal.preferred_arrival_s;
    let acceptable_arrival_s = &goal.acceptable_arrival_s;
    let to_target = Vector3::new(target.x - release.x, target.y - release.y, 0.0);
    let bounce_offset = bounce_fraction * to_target;
    let drop_m = physics.contact_height_m() - release.z;
    let g = physics.gravity_m_s2;
    let trial =
        |v: &Vector3<f64>| bounce_trial(physics, release, target, bounce_fraction, spin, step_s, v);
    let guess_for = |time_to_bounce: f64| {
        let horizontal = bounce_offset / time_to_bounce;
        let vertical = (drop_m + 0.5 * g * time_to_bounce * time_to_bounce) / time_to_bounce;
        Vector3::new(horizontal.x, horizontal.y, vertical)
    };

    // (time to bounce, height error, arrival time) of the last scan point that bounced and
    // arrived; candidate times to the bounce with their distance from the preferred arrival.
    let mut previous: Option<(f64, f64, f64)> = None;
    let mut candidates: Vec<(f64, f64)> = Vec::new();
    let mut closest: Option<(f64, f64)> = None; // (|residual|, time to bounce), the fallback
    for i in 0..=22 {
        let time_to_bounce = 0.12 + 0.04 * f64::from(i);
        let Some((r, _, arrival_s)) = trial(&guess_for(time_to_bounce))? else {
            previous = None;
            continue;
        };
        if closest.is_none_or(|(norm, _)| r.norm() < norm) {
            closest = Some((r.norm(), time_to_bounce));
        }
        if let Some((t0, z0, a0)) = previous
            && z0 * r.z <= 0.0
            && z0 != r.z
        {
            let w = z0 / (z0 - r.z);
            let root = t0 + w * (time_to_bounce - t0);
            let arrival_gap = (a0 + w * (arrival_s - a0) - preferred_arrival_s).abs();
            candidates.push((arrival_gap, root));
        }
        previous = Some((time_to_bounce, r.z, arrival_s));
    }
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
    candidates.extend(closest);
    // Refine the candidates in order of preference; the first that converges wins.
    let mut last_error = AimError::NoSolution {
        what: "no trial throw bounced and then reached the target plane",
    };
    for (_, time_to_bounce) in candidates {
        let solved = newton(guess_for(time_to_bounce), |v| {
            Ok(trial(v)?.map(|(r, _, _)| r))
        });
        let velocity = match solved {
            Ok(velocity) => velocity,
            Err(e @ AimError::Simulation(_)) => return Err(e),
            Err(e) => {
                last_error = e;
                continue;
            }
        };
        let Some((_, bounce_time_s, arrival_time_s)) = trial(&velocity)? else {
            continue;
        };
        if !acceptable_arrival_s.contains(&arrival_time_s) {
            last_error = AimError::NoSolution {
                what: "the bouncing throws found arrive outside the acceptable times",
            };
            continue;
        }
        return Ok(BounceAim {
            velocity_in_world: velocity,
            bounce_time_s,
            arrival_time_s,
        });
    }
    Err(last_error)
}

/// Launch velocity (horizontal) for a ball released on the floor at `(x, y)` with `spin` that
/// crosses the goal line x = `goal_line_x_m` at y = `goal_y_m` after `arrival_time_s`.
///
/// The first guess aims straight and takes the speed a rolling ball needs under its rolling
/// resistance alone: v₀ = D/T + ½ c_rr g T.
///
/// # Errors
/// See [`AimError`].
pub fn aim_rolling(
    physics: &BallPhysics,
    start_xy_m: &Vector2<f64>,
    goal_line_x_m: f64,
    goal_y_m: f64,
    arrival_time_s: f64,
    spin: &RollSpin,
    step_s: f64,
) -> Result<Vector3<f64>, AimError> {
    let to_goal = Vector2::new(goal_line_x_m - start_xy_m.x, goal_y_m - start_xy_m.y);
    let distance = to_goal.norm();
    let deceleration = physics.contact.rolling_resistance * physics.gravity_m_s2;
    let speed = distance / arrival_time_s + 0.5 * deceleration * arrival_time_s;
    let heading = to_goal.y.atan2(to_goal.x);
    let velocity_of = |x: &SVector<f64, 2>| Vector3::new(x[0] * x[1].cos(), x[0] * x[1].sin(), 0.0);
    let beyond_x = goal_line_x_m - 0.2;
    let solution = newton(SVector::<f64, 2>::new(speed, heading), |x| {
        let v = velocity_of(x);
        let start = BallState::on_floor(
            physics,
            start_xy_m.x,
            start_xy_m.y,
            v,
            spin.in_world(physics, &v),
        );
        let trajectory =
            Trajectory::simulate_until(*physics, start, 0.0, 3.0 * arrival_time_s, step_s, |s| {
                s.position_in_world.x < beyond_x
            })?;
        let Some(crossing_s) =
            trajectory.first_crossing(0.0, |s| s.position_in_world.x - goal_line_x_m)
        else {
            return Ok(None);
        };
        let Ok(at_goal) = trajectory.sample(crossing_s) else {
            return Ok(None);
        };
        Ok(Some(SVector::<f64, 2>::new(
            at_goal.position_in_world.y - goal_y_m,
            crossing_s - arrival_time_s,
        )))
    })?;
    Ok(velocity_of(&solution))
}
