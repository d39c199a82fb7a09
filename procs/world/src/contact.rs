//! Floor impacts: the classic rigid-sphere impulse model with Coulomb friction.
//!
//! With n = ẑ the floor normal, r_c = −r n the contact arm, m the mass and I = k m r²:
//!
//! - normal impulse Jₙ = m (1 + e(vₙ)) |vₙ|, so the normal speed leaves multiplied by e;
//! - the contact point slips at u = v_t + ω × r_c before the impact. A tangential impulse P
//!   changes it by Δu = P (1 + 1/k)/m, so the impulse that would stop it (and reverse it by the
//!   tangential restitution e_t) is P_stick = −(1 + e_t) m k u / (1 + k);
//! - if ‖P_stick‖ ≤ μ Jₙ the contact **sticks** and P = P_stick, otherwise it **slips** through
//!   the whole impact and P = −μ Jₙ û;
//! - v′ = v_t + P/m + e |vₙ| n and ω′ = ω + (r_c × P)/I. Spin about the normal is unchanged.
//!
//! So spin and horizontal speed trade through friction: backspin slows a bounce and topspin speeds
//! it up, which no linear map v_out = K_b v_in + b_b (eq. 13) reproduces for every throw.

use crate::ball::BallPhysics;
use nalgebra::Vector3;

/// How the contact point behaved during an impact.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ImpactRegime {
    /// Friction was strong enough to stop the slip (and reverse it by e_t).
    Sticking,
    /// The contact slipped throughout; friction was at its Coulomb limit μ Jₙ.
    Slipping,
}

/// The result of one floor impact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImpactOutcome {
    /// Velocity before the impact (m/s).
    pub velocity_in: Vector3<f64>,
    /// Spin before the impact (rad/s).
    pub spin_in: Vector3<f64>,
    /// Velocity after the impact (m/s).
    pub velocity_out: Vector3<f64>,
    /// Spin after the impact (rad/s).
    pub spin_out: Vector3<f64>,
    /// Normal restitution that applied, e(|vₙ|).
    pub restitution: f64,
    /// Normal impulse Jₙ (N s).
    pub normal_impulse_n_s: f64,
    /// Tangential (friction) impulse P, horizontal (N s).
    pub tangential_impulse_n_s: Vector3<f64>,
    /// Whether the contact stuck or slipped.
    pub regime: ImpactRegime,
}

/// Applies the impulse model to a ball hitting the floor with `velocity_in` (its vertical part
/// should point down; an upward one is treated by its magnitude) and `spin_in`.
#[must_use]
pub fn floor_impact(
    physics: &BallPhysics,
    velocity_in: &Vector3<f64>,
    spin_in: &Vector3<f64>,
) -> ImpactOutcome {
    let contact = &physics.contact;
    let mass = physics.mass_kg;
    let k = physics.inertia_factor;
    let normal_speed = velocity_in.z.abs();
    let restitution = contact.restitution_at(normal_speed);
    let normal_impulse = mass * (1.0 + restitution) * normal_speed;

    let slip = physics.contact_slip_velocity(velocity_in, spin_in);
    let stick_impulse = -(1.0 + contact.tangential_restitution) * mass * k / (1.0 + k) * slip;
    let friction_limit = contact.friction_coefficient * normal_impulse;
    let slip_speed = slip.norm();
    let (tangential_impulse, regime) = if stick_impulse.norm() <= friction_limit {
        (stick_impulse, ImpactRegime::Sticking)
    } else {
        // slip_speed > 0 here: a zero slip needs a zero stick impulse, which is within any limit.
        (-friction_limit / slip_speed * slip, ImpactRegime::Slipping)
    };

    let contact_arm = Vector3::new(0.0, 0.0, -physics.radius_m);
    let mut velocity_out = velocity_in + tangential_impulse / mass;
    velocity_out.z = restitution * normal_speed;
    let spin_out = spin_in + contact_arm.cross(&tangential_impulse) / physics.inertia_kg_m2();

    ImpactOutcome {
        velocity_in: *velocity_in,
        spin_in: *spin_in,
        velocity_out,
        spin_out,
        restitution,
        normal_impulse_n_s: normal_impulse,
        tangential_impulse_n_s: tangential_impulse,
        regime,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ball::ContactParams;
    use approx::assert_relative_eq;

    fn physics_with(friction: f64, tangential_restitution: f64) -> BallPhysics {
        BallPhysics {
            contact: ContactParams {
                friction_coefficient: friction,
                tangential_restitution,
                restitution_slope_per_m_s: 0.0,
                ..ContactParams::default()
            },
            ..BallPhysics::default()
        }
    }

    // Closed forms in the x–z plane, written out scalar by scalar: ball moving along +x with
    // spin ω_y about +y. The contact point (at −r ẑ) moves at u = v_x − r ω_y.

    #[test]
    fn sticking_impact_matches_the_scalar_closed_form() {
        let physics = physics_with(0.8, 0.2);
        let (vx, vz, wy) = (5.0, -4.0, -30.0); // backspin for +x travel is −y
        let out = floor_impact(
            &physics,
            &Vector3::new(vx, 0.0, vz),
            &Vector3::new(0.0, wy, 0.0),
        );
        let (m, r, k, e, et) = (0.032, 0.0425, 0.6, 0.785, 0.2);
        let u = vx - r * wy;
        let p = -(1.0 + et) * m * k / (1.0 + k) * u;
        assert!(p.abs() <= 0.8 * m * (1.0 + e) * 4.0, "test case must stick");
        assert_eq!(out.regime, ImpactRegime::Sticking);
        assert_relative_eq!(out.velocity_out.x, vx + p / m, epsilon = 1e-12);
        // r_c × P ŷ-component: (−r ẑ) × (P x̂) = −r P ŷ.
        assert_relative_eq!(out.spin_out.y, wy - r * p / (k * m * r * r), epsilon = 1e-9);
        assert_relative_eq!(out.velocity_out.z, e * 4.0, epsilon = 1e-12);
        // The contact point leaves reversed by e_t.
        let u_out = out.velocity_out.x - r * out.spin_out.y;
        assert_relative_eq!(u_out, -et * u, epsilon = 1e-9);
    }

    #[test]
    fn slipping_impact_matches_the_scalar_closed_form() {
        let physics = physics_with(0.1, 0.0);
        let (vx, vz, wy) = (6.0, -3.0, 40.0); // topspin for +x travel: slip u = vx − r·wy
        let out = floor_impact(
            &physics,
            &Vector3::new(vx, 0.0, vz),
            &Vector3::new(0.0, wy, 0.0),
        );
        let (m, r, k, e, mu) = (0.032, 0.0425, 0.6, 0.785, 0.1);
        let u: f64 = vx - r * wy;
        let jn = m * (1.0 + e) * 3.0;
        let p = -mu * jn * u.signum();
        assert!(
            (m * k / (1.0 + k) * u).abs() > mu * jn,
            "test case must slip"
        );
        assert_eq!(out.regime, ImpactRegime::Slipping);
        assert_relative_eq!(out.velocity_out.x, vx + p / m, epsilon = 1e-12);
        assert_relative_eq!(out.spin_out.y, wy - r * p / (k * m * r * r), epsilon = 1e-9);
        assert_relative_eq!(out.normal_impulse_n_s, jn, epsilon = 1e-15);
    }

    #[test]
    fn sidespin_about_the_normal_survives_an_impact() {
        let physics = BallPhysics::default();
        let out = floor_impact(
            &physics,
            &Vector3::new(2.0, 1.0, -3.0),
            &Vector3::new(5.0, -7.0, 11.0),
        );
        assert_eq!(out.spin_out.z, 11.0);
    }

    #[test]
    fn restitution_falls_linearly_with_impact_speed() {
        let contact = ContactParams::default();
        let at = |v: f64| contact.restitution_at(v);
        assert_relative_eq!(at(5.0), 0.785, epsilon = 1e-15);
        assert_relative_eq!(at(7.0), 0.785 * (1.0 - 0.02 * 2.0), epsilon = 1e-15);
        assert!(at(1000.0) == 0.0);
    }
}
