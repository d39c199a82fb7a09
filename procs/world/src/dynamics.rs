//! Equations of motion of each phase, and the fixed-step RK4 that integrates them.
//!
//! - **Flying**: m v̇ = m g + F_d + F_M, I ω̇ = τ_air (drag eq. 12, Magnus lift, spin decay; see
//!   [`BallPhysics`]).
//! - **Sliding** on the floor: the normal force is N = max(0, m g − F_air,z); kinetic friction
//!   F_f = −μ N û acts at the contact arm r_c = −r ẑ against the slip direction û, so
//!   m v̇ = F_air,h + F_f and I ω̇ = τ_air + r_c × F_f + τ_pivot. On a level floor û keeps its
//!   direction, the force is constant and the path is a **parabola** — the curve the paper fits to
//!   rolling balls (section V-D) — until the slip vanishes.
//! - **Rolling** without slip: static friction enforces u = 0, which leaves the centre an
//!   effective mass m (1 + k) for the horizontal air force, and the rolling resistance
//!   decelerates it: v̇ = F_air,h / (m (1 + k)) − c_rr (N/m) v̂. The horizontal spin follows the
//!   velocity, ω_h = (ẑ × v)/r; Magnus lift from spin about the vertical bends the path sideways.
//!   The horizontal part of the aerodynamic torque is taken up by the constraint. The static
//!   friction a rolling ball needs against the air, F_air k/(1 + k) ≈ 0.015 N at 5 m/s, stays far
//!   below the friction limit μ N ≈ 0.16 N, so a rolling ball is not made to slip again.
//! - **Resting**: nothing moves.
//!
//! Pivot friction, shared by both floor phases, is τ_pivot = −c_p r N tanh(ω_z / 0.5 rad/s) ẑ:
//! Coulomb friction smoothed over half a radian per second so that RK4 sees a smooth force.

use crate::ball::{BallPhysics, BallState, Phase};
use nalgebra::Vector3;

/// Spin about the vertical below which pivot friction is smoothed (rad/s).
const PIVOT_SMOOTHING_RAD_S: f64 = 0.5;

/// Position, velocity and spin.
#[derive(Debug, Clone, Copy)]
struct Motion {
    position: Vector3<f64>,
    velocity: Vector3<f64>,
    spin: Vector3<f64>,
}

/// Time derivative of a [`Motion`].
#[derive(Debug, Clone, Copy)]
struct Rate {
    velocity: Vector3<f64>,
    acceleration: Vector3<f64>,
    spin_rate: Vector3<f64>,
}

impl Motion {
    fn of(state: &BallState) -> Self {
        Self {
            position: state.position_in_world,
            velocity: state.velocity_in_world,
            spin: state.spin_in_world,
        }
    }

    fn advanced(&self, rate: &Rate, dt: f64) -> Self {
        Self {
            position: self.position + rate.velocity * dt,
            velocity: self.velocity + rate.acceleration * dt,
            spin: self.spin + rate.spin_rate * dt,
        }
    }
}

/// Normal force of the floor on a ball resting its weight on it (N).
fn normal_force(physics: &BallPhysics, air_force: &Vector3<f64>) -> f64 {
    (physics.mass_kg * physics.gravity_m_s2 - air_force.z).max(0.0)
}

fn pivot_torque(physics: &BallPhysics, normal_force_n: f64, spin: &Vector3<f64>) -> Vector3<f64> {
    let magnitude = physics.contact.pivot_friction * physics.radius_m * normal_force_n;
    Vector3::new(
        0.0,
        0.0,
        -magnitude * (spin.z / PIVOT_SMOOTHING_RAD_S).tanh(),
    )
}

/// Unit vector along `v`, or along `reference` once `v` has turned against it.
///
/// Friction on a sliding ball acts against the slip, and rolling resistance against the
/// velocity; both would flip the moment these pass through zero and make the step chatter. The
/// moment they vanish is an event the simulator locates, so within a step the force keeps the
/// direction it had at the step's start (`reference`) once the crossing is passed: the event
/// function then falls monotonically through zero and bisection finds it.
fn heading(v: &Vector3<f64>, reference: &Vector3<f64>) -> Vector3<f64> {
    let norm = v.norm();
    if v.dot(reference) > 0.0 && norm > 0.0 {
        v / norm
    } else {
        let reference_norm = reference.norm();
        if reference_norm > 0.0 {
            reference / reference_norm
        } else {
            Vector3::zeros()
        }
    }
}

/// The direction the event of a floor phase is measured along at the start of a step: the slip
/// for a sliding ball, the velocity for a rolling one.
#[must_use]
pub fn event_reference(physics: &BallPhysics, state: &BallState) -> Vector3<f64> {
    match state.phase {
        Phase::Sliding => {
            physics.contact_slip_velocity(&state.velocity_in_world, &state.spin_in_world)
        }
        Phase::Rolling => state.velocity_in_world,
        Phase::Flying | Phase::Resting => Vector3::zeros(),
    }
}

fn rate(physics: &BallPhysics, phase: Phase, motion: &Motion, reference: &Vector3<f64>) -> Rate {
    let mass = physics.mass_kg;
    let inertia = physics.inertia_kg_m2();
    // Inside an RK4 step a rolling ball's horizontal spin must follow its velocity too.
    let spin = if phase == Phase::Rolling {
        physics.rolling_spin(&motion.velocity, motion.spin.z)
    } else {
        motion.spin
    };
    let air_force =
        physics.drag_force(&motion.velocity) + physics.magnus_force(&motion.velocity, &spin);
    let air_torque = physics.spin_decay_torque(&motion.velocity, &spin);
    match phase {
        Phase::Flying => Rate {
            velocity: motion.velocity,
            acceleration: physics.gravity() + air_force / mass,
            spin_rate: air_torque / inertia,
        },
        Phase::Sliding => {
            let normal = normal_force(physics, &air_force);
            let slip = physics.contact_slip_velocity(&motion.velocity, &motion.spin);
            let friction =
                -physics.contact.friction_coefficient * normal * heading(&slip, reference);
            let mut acceleration = (air_force + friction) / mass;
            acceleration.z = 0.0;
            let contact_arm = Vector3::new(0.0, 0.0, -physics.radius_m);
            Rate {
                velocity: motion.velocity,
                acceleration,
                spin_rate: (air_torque
                    + contact_arm.cross(&friction)
                    + pivot_torque(physics, normal, &motion.spin))
                    / inertia,
            }
        }
        Phase::Rolling => {
            let normal = normal_force(physics, &air_force);
            let resistance = -physics.contact.rolling_resistance * normal / mass
                * heading(&motion.velocity, reference);
            let mut acceleration = air_force / (mass * (1.0 + physics.inertia_factor)) + resistance;
            acceleration.z = 0.0;
            // Only the vertical spin is free; the horizontal spin is slaved to the velocity
            // after each step (see `project`).
            let spin_rate_z = (air_torque.z + pivot_torque(physics, normal, &spin).z) / inertia;
            Rate {
                velocity: motion.velocity,
                acceleration,
                spin_rate: Vector3::new(0.0, 0.0, spin_rate_z),
            }
        }
        Phase::Resting => Rate {
            velocity: Vector3::zeros(),
            acceleration: Vector3::zeros(),
            spin_rate: Vector3::zeros(),
        },
    }
}

/// Puts a state back on its phase's constraint manifold after an integration step.
fn project(physics: &BallPhysics, phase: Phase, motion: Motion) -> BallState {
    let mut state = BallState {
        position_in_world: motion.position,
        velocity_in_world: motion.velocity,
        spin_in_world: motion.spin,
        phase,
    };
    match phase {
        Phase::Flying | Phase::Resting => {}
        Phase::Sliding => {
            state.position_in_world.z = physics.contact_height_m();
            state.velocity_in_world.z = 0.0;
        }
        Phase::Rolling => {
            state.position_in_world.z = physics.contact_height_m();
            state.velocity_in_world.z = 0.0;
            state.spin_in_world = physics.rolling_spin(&state.velocity_in_world, motion.spin.z);
        }
    }
    state
}

/// One classic fourth-order Runge–Kutta step of `dt` seconds in the state's phase, without
/// looking for events (the caller locates them). Allocation-free.
///
/// ```
/// use approx::assert_relative_eq;
/// use nalgebra::Vector3;
/// use world::{BallPhysics, BallState, dynamics::rk4_step};
/// // Without air, RK4 is exact on the parabola p(t) = p₀ + v₀·t + ½·g·t².
/// let physics = BallPhysics { air_density_kg_m3: 0.0, ..BallPhysics::default() };
/// let start = BallState::flying(Vector3::new(0.0, 0.0, 2.0), Vector3::new(1.0, 0.0, 3.0), Vector3::zeros());
/// let end = rk4_step(&physics, &start, 0.1);
/// assert_relative_eq!(end.position_in_world.z, 2.0 + 0.3 - 0.5 * 9.81 * 0.01, epsilon = 1e-14);
/// ```
#[must_use]
pub fn rk4_step(physics: &BallPhysics, state: &BallState, dt: f64) -> BallState {
    let phase = state.phase;
    if phase == Phase::Resting {
        return *state;
    }
    let reference = event_reference(physics, state);
    let y0 = Motion::of(state);
    let k1 = rate(physics, phase, &y0, &reference);
    let k2 = rate(physics, phase, &y0.advanced(&k1, 0.5 * dt), &reference);
    let k3 = rate(physics, phase, &y0.advanced(&k2, 0.5 * dt), &reference);
    let k4 = rate(physics, phase, &y0.advanced(&k3, dt), &reference);
    let sixth = dt / 6.0;
    let y1 = Motion {
        position: y0.position
            + (k1.velocity + 2.0 * k2.velocity + 2.0 * k3.velocity + k4.velocity) * sixth,
        velocity: y0.velocity
            + (k1.acceleration + 2.0 * k2.acceleration + 2.0 * k3.acceleration + k4.acceleration)
                * sixth,
        spin: y0.spin
            + (k1.spin_rate + 2.0 * k2.spin_rate + 2.0 * k3.spin_rate + k4.spin_rate) * sixth,
    };
    project(physics, phase, y1)
}
