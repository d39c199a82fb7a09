//! The ball: its state in the world frame and the physical coefficients of one throw.
//!
//! These coefficients describe the *true* ball of the simulated cell. They are deliberately richer
//! than the estimator's model (eq. 12 drag and the linear bounce of eq. 13): spin, Magnus lift,
//! spin decay, a speed-dependent restitution, Coulomb friction at the contact point, rolling
//! resistance and pivot friction.

use nalgebra::Vector3;
use thiserror::Error;

/// What the ball is doing; it decides which equations of motion apply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Phase {
    /// In the air: gravity, drag, Magnus lift and aerodynamic spin decay.
    Flying,
    /// On the floor with its contact point slipping: kinetic friction acts at the contact.
    Sliding,
    /// On the floor rolling without slipping: rolling resistance and pivot friction act.
    Rolling,
    /// At rest on the floor; nothing changes any more.
    Resting,
}

/// Ball state in the world frame (z up, SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallState {
    /// Centre of the ball (m).
    pub position_in_world: Vector3<f64>,
    /// Velocity of the centre (m/s).
    pub velocity_in_world: Vector3<f64>,
    /// Angular velocity (rad/s), right-hand rule about the axis it points along.
    pub spin_in_world: Vector3<f64>,
    /// Which equations of motion hold.
    pub phase: Phase,
}

impl BallState {
    /// A ball in the air.
    #[must_use]
    pub fn flying(
        position_in_world: Vector3<f64>,
        velocity_in_world: Vector3<f64>,
        spin_in_world: Vector3<f64>,
    ) -> Self {
        Self {
            position_in_world,
            velocity_in_world,
            spin_in_world,
            phase: Phase::Flying,
        }
    }

    /// A ball resting its weight on the floor at `(x, y)`, moving horizontally: the phase is
    /// [`Phase::Rolling`] when its contact point does not slip, [`Phase::Sliding`] when it does,
    /// [`Phase::Resting`] when it neither moves nor slips. The vertical parts of `velocity` are
    /// dropped.
    #[must_use]
    pub fn on_floor(
        physics: &BallPhysics,
        x_m: f64,
        y_m: f64,
        velocity_in_world: Vector3<f64>,
        spin_in_world: Vector3<f64>,
    ) -> Self {
        let velocity = Vector3::new(velocity_in_world.x, velocity_in_world.y, 0.0);
        let slip = physics.contact_slip_velocity(&velocity, &spin_in_world);
        let phase = if slip.norm() > SLIP_TOLERANCE_M_S {
            Phase::Sliding
        } else if velocity.norm() > 0.0 {
            Phase::Rolling
        } else {
            Phase::Resting
        };
        Self {
            position_in_world: Vector3::new(x_m, y_m, physics.contact_height_m()),
            velocity_in_world: velocity,
            spin_in_world,
            phase,
        }
    }
}

/// Below this contact-point speed a ball on the floor counts as rolling (m/s).
pub const SLIP_TOLERANCE_M_S: f64 = 1e-6;

/// Floor contact coefficients of one throw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactParams {
    /// Normal coefficient of restitution `e` at the reference impact speed. The default 0.785 is
    /// the paper's vertical bounce coefficient (K_b's vertical entry, section VIII).
    pub restitution: f64,
    /// Normal impact speed at which `restitution` holds (m/s).
    pub restitution_reference_speed_m_s: f64,
    /// Relative fall of `e` per m/s of normal impact speed:
    /// `e(vₙ) = e_ref · (1 − s·(vₙ − v_ref))`, clamped to [0, 0.99]. Real balls bounce less the
    /// harder they hit; over the speeds of a throw a linear law is a fair description.
    pub restitution_slope_per_m_s: f64,
    /// Coulomb friction coefficient μ between ball and floor (impacts and sliding).
    pub friction_coefficient: f64,
    /// Tangential restitution `e_t` of a sticking impact: the contact point's tangential velocity
    /// leaves reversed by this fraction (0 = ends rolling, the classic rigid-sphere model).
    pub tangential_restitution: f64,
    /// Rolling resistance coefficient c_rr: a rolling ball on a level floor decelerates at
    /// c_rr·N/m (c_rr·g without lift). It stands for the torque of the normal force, which acts
    /// a little ahead of the contact point on a deforming ball.
    pub rolling_resistance: f64,
    /// Pivot friction coefficient: spin about the vertical decays under a torque
    /// `c_p · r · N` (smoothed around zero spin).
    pub pivot_friction: f64,
    /// An impact that sends the ball up slower than this stays on the floor (m/s): the bounce
    /// would rise less than v²/2g (about a millimetre by default).
    pub landing_speed_m_s: f64,
}

impl ContactParams {
    /// Normal restitution at a normal impact speed (m/s), the law documented on
    /// [`ContactParams::restitution_slope_per_m_s`].
    #[must_use]
    pub fn restitution_at(&self, normal_speed_m_s: f64) -> f64 {
        let e = self.restitution
            * (1.0
                - self.restitution_slope_per_m_s
                    * (normal_speed_m_s - self.restitution_reference_speed_m_s));
        e.clamp(0.0, 0.99)
    }
}

impl Default for ContactParams {
    fn default() -> Self {
        Self {
            restitution: 0.785,
            restitution_reference_speed_m_s: 5.0,
            restitution_slope_per_m_s: 0.02,
            friction_coefficient: 0.5,
            tangential_restitution: 0.15,
            rolling_resistance: 0.03,
            pivot_friction: 0.05,
            landing_speed_m_s: 0.15,
        }
    }
}

/// The physical coefficients of one throw: the ball, the air and the floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallPhysics {
    /// Ball radius r (m); the paper's ball has a diameter of 8.5 cm.
    pub radius_m: f64,
    /// Ball mass m (kg); the paper's ball weighs about 32 g.
    pub mass_kg: f64,
    /// Moment of inertia as a fraction k of m·r² (2/5 solid, 2/3 thin shell). The default 0.6, a
    /// thick-walled hollow ball, with `tangential_restitution` 0.15 makes a spin-free bounce keep
    /// 1 − 1.15·k/(1+k) ≈ 0.57 of its horizontal speed, close to the paper's fitted 0.55.
    pub inertia_factor: f64,
    /// Drag coefficient c_w (the paper tunes 0.45).
    pub drag_coefficient: f64,
    /// Slope C_Lα of the lift coefficient at small spin parameter (see [`BallPhysics::lift_coefficient`]).
    pub lift_slope: f64,
    /// Saturation C_Lmax of the lift coefficient at large spin parameter.
    pub lift_max: f64,
    /// Aerodynamic spin-decay coefficient C_M (see [`BallPhysics::spin_decay_torque`]).
    pub spin_decay_coefficient: f64,
    /// Air density ρ (kg/m³); the paper uses 1.293.
    pub air_density_kg_m3: f64,
    /// Gravitational acceleration g (m/s²), pointing along −z.
    pub gravity_m_s2: f64,
    /// Height of the floor plane z = floor_height (m).
    pub floor_height_m: f64,
    /// Floor contact coefficients.
    pub contact: ContactParams,
}

impl Default for BallPhysics {
    /// The paper's ball (section VIII) on a floor at z = 0.
    fn default() -> Self {
        Self {
            radius_m: 0.0425,
            mass_kg: 0.032,
            inertia_factor: 0.6,
            drag_coefficient: 0.45,
            lift_slope: 1.0,
            lift_max: 0.5,
            spin_decay_coefficient: 0.05,
            air_density_kg_m3: 1.293,
            gravity_m_s2: 9.81,
            floor_height_m: 0.0,
            contact: ContactParams::default(),
        }
    }
}

/// A physical coefficient outside the range where the model means anything.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PhysicsError {
    /// The named coefficient is not finite or lies outside its physical range.
    #[error("ball physics: {name} = {value} is outside its physical range ({expected})")]
    OutOfRange {
        /// Name of the coefficient.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The range it must lie in.
        expected: &'static str,
    },
}

fn check(
    name: &'static str,
    value: f64,
    ok: impl Fn(f64) -> bool,
    expected: &'static str,
) -> Result<(), PhysicsError> {
    if value.is_finite() && ok(value) {
        Ok(())
    } else {
        Err(PhysicsError::OutOfRange {
            name,
            value,
            expected,
        })
    }
}

impl BallPhysics {
    /// Checks that every coefficient is finite and physically meaningful.
    ///
    /// # Errors
    /// [`PhysicsError::OutOfRange`] naming the first coefficient that is not.
    pub fn validate(&self) -> Result<(), PhysicsError> {
        let c = &self.contact;
        check("radius_m", self.radius_m, |v| v > 0.0, "> 0")?;
        check("mass_kg", self.mass_kg, |v| v > 0.0, "> 0")?;
        check(
            "inertia_factor",
            self.inertia_factor,
            |v| v > 0.0 && v <= 1.0,
            "(0, 1]",
        )?;
        check(
            "drag_coefficient",
            self.drag_coefficient,
            |v| v >= 0.0,
            ">= 0",
        )?;
        check("lift_slope", self.lift_slope, |v| v >= 0.0, ">= 0")?;
        check("lift_max", self.lift_max, |v| v > 0.0, "> 0")?;
        check(
            "spin_decay_coefficient",
            self.spin_decay_coefficient,
            |v| v >= 0.0,
            ">= 0",
        )?;
        check(
            "air_density_kg_m3",
            self.air_density_kg_m3,
            |v| v >= 0.0,
            ">= 0",
        )?;
        check("gravity_m_s2", self.gravity_m_s2, |v| v > 0.0, "> 0")?;
        check("floor_height_m", self.floor_height_m, |_| true, "finite")?;
        check(
            "restitution",
            c.restitution,
            |v| v > 0.0 && v < 1.0,
            "(0, 1)",
        )?;
        check(
            "restitution_reference_speed_m_s",
            c.restitution_reference_speed_m_s,
            |v| v >= 0.0,
            ">= 0",
        )?;
        check(
            "restitution_slope_per_m_s",
            c.restitution_slope_per_m_s,
            |v| v >= 0.0,
            ">= 0",
        )?;
        check(
            "friction_coefficient",
            c.friction_coefficient,
            |v| v >= 0.0,
            ">= 0",
        )?;
        check(
            "tangential_restitution",
            c.tangential_restitution,
            |v| (0.0..1.0).contains(&v),
            "[0, 1)",
        )?;
        check(
            "rolling_resistance",
            c.rolling_resistance,
            |v| v >= 0.0,
            ">= 0",
        )?;
        check("pivot_friction", c.pivot_friction, |v| v >= 0.0, ">= 0")?;
        check(
            "landing_speed_m_s",
            c.landing_speed_m_s,
            |v| v >= 0.0,
            ">= 0",
        )?;
        Ok(())
    }

    /// Height of the ball's centre when it touches the floor (m).
    #[must_use]
    pub fn contact_height_m(&self) -> f64 {
        self.floor_height_m + self.radius_m
    }

    /// Cross-section A = π r² (m²).
    #[must_use]
    pub fn cross_section_m2(&self) -> f64 {
        std::f64::consts::PI * self.radius_m * self.radius_m
    }

    /// Moment of inertia I = k m r² (kg m²).
    #[must_use]
    pub fn inertia_kg_m2(&self) -> f64 {
        self.inertia_factor * self.mass_kg * self.radius_m * self.radius_m
    }

    /// Gravity vector g = (0, 0, −g) (m/s²).
    #[must_use]
    pub fn gravity(&self) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, -self.gravity_m_s2)
    }

    /// Quadratic drag, the force of eq. 12: F_d = −½ ρ c_w A ‖v‖ v (N).
    #[must_use]
    pub fn drag_force(&self, velocity: &Vector3<f64>) -> Vector3<f64> {
        -0.5 * self.air_density_kg_m3
            * self.drag_coefficient
            * self.cross_section_m2()
            * velocity.norm()
            * velocity
    }

    /// Lift coefficient from the spin parameter S = r‖ω⊥‖/‖v‖:
    /// C_L(S) = C_Lα·S / (1 + C_Lα·S / C_Lmax).
    ///
    /// Linear at small S, saturating at C_Lmax; with C_Lα = 1 and C_Lmax = 0.5 it is the
    /// S/(1 + 2S) fit that Nathan and Sawicki report for spinning balls.
    #[must_use]
    pub fn lift_coefficient(&self, spin_parameter: f64) -> f64 {
        let linear = self.lift_slope * spin_parameter;
        linear / (1.0 + linear / self.lift_max)
    }

    /// Magnus lift F_M = ½ ρ A C_L(S) ‖v‖² (ω̂⊥ × v̂) (N), where ω⊥ is the part of the spin
    /// perpendicular to the velocity (spin about the direction of travel lifts nothing).
    #[must_use]
    pub fn magnus_force(&self, velocity: &Vector3<f64>, spin: &Vector3<f64>) -> Vector3<f64> {
        let speed = velocity.norm();
        if speed <= f64::MIN_POSITIVE {
            return Vector3::zeros();
        }
        let direction = velocity / speed;
        let spin_perpendicular = spin - spin.dot(&direction) * direction;
        let spin_perpendicular_norm = spin_perpendicular.norm();
        if spin_perpendicular_norm <= f64::MIN_POSITIVE {
            return Vector3::zeros();
        }
        let spin_parameter = self.radius_m * spin_perpendicular_norm / speed;
        let magnitude = 0.5
            * self.air_density_kg_m3
            * self.cross_section_m2()
            * self.lift_coefficient(spin_parameter)
            * speed
            * speed;
        // ω̂⊥ ⊥ v̂, so their cross product is already a unit vector.
        magnitude * (spin_perpendicular / spin_perpendicular_norm).cross(&direction)
    }

    /// Aerodynamic torque that slows the spin: τ = −½ ρ A r² C_M (‖v‖ + r‖ω‖) ω (N m).
    ///
    /// Skin friction of the boundary layer; it scales with the air speed over the surface, which
    /// is the flight speed plus the surface speed of the spin.
    #[must_use]
    pub fn spin_decay_torque(&self, velocity: &Vector3<f64>, spin: &Vector3<f64>) -> Vector3<f64> {
        -0.5 * self.air_density_kg_m3
            * self.cross_section_m2()
            * self.radius_m
            * self.radius_m
            * self.spin_decay_coefficient
            * (velocity.norm() + self.radius_m * spin.norm())
            * spin
    }

    /// Velocity of the material point of the ball touching the floor, v + ω × (−r ẑ) (m/s).
    #[must_use]
    pub fn contact_slip_velocity(
        &self,
        velocity: &Vector3<f64>,
        spin: &Vector3<f64>,
    ) -> Vector3<f64> {
        let contact_arm = Vector3::new(0.0, 0.0, -self.radius_m);
        let horizontal = Vector3::new(velocity.x, velocity.y, 0.0);
        horizontal + spin.cross(&contact_arm)
    }

    /// Spin of a ball rolling without slipping at `velocity`: ω = (ẑ × v)/r, plus the given spin
    /// about the vertical, which does not move the contact point.
    #[must_use]
    pub fn rolling_spin(&self, velocity: &Vector3<f64>, vertical_spin_rad_s: f64) -> Vector3<f64> {
        let mut spin = Vector3::z().cross(velocity) / self.radius_m;
        spin.z = vertical_spin_rad_s;
        spin
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn drag_constant_matches_the_papers_figure() {
        // REFERENCE: ½ρc_wA/m ≈ 0.05 m⁻¹ for the paper's ball.
        let physics = BallPhysics::default();
        let v = Vector3::new(6.0, 0.0, 0.0);
        let deceleration = -physics.drag_force(&v).x / physics.mass_kg;
        let k = 0.5 * 1.293 * 0.45 * std::f64::consts::PI * 0.0425_f64.powi(2) / 0.032;
        assert_relative_eq!(deceleration, k * 36.0, max_relative = 1e-12);
        assert!((k - 0.05).abs() < 0.003);
    }

    #[test]
    fn backspin_lifts_a_ball_thrown_towards_minus_x() {
        let physics = BallPhysics::default();
        let velocity = Vector3::new(-7.0, 0.0, 0.0);
        // Backspin for travel along −x: axis +y (the top surface moves back towards +x).
        let spin = Vector3::new(0.0, 20.0, 0.0);
        let force = physics.magnus_force(&velocity, &spin);
        let s = 0.0425 * 20.0 / 7.0;
        let c_l = s / (1.0 + 2.0 * s);
        let expected = 0.5 * 1.293 * physics.cross_section_m2() * c_l * 49.0;
        assert_relative_eq!(force, Vector3::new(0.0, 0.0, expected), epsilon = 1e-12);
    }

    #[test]
    fn spin_about_the_direction_of_travel_gives_no_lift() {
        let physics = BallPhysics::default();
        let velocity = Vector3::new(3.0, -4.0, 1.0);
        let force = physics.magnus_force(&velocity, &(velocity * 7.0));
        assert_relative_eq!(force.norm(), 0.0, epsilon = 1e-15);
    }

    #[test]
    fn rolling_spin_leaves_the_contact_point_at_rest() {
        let physics = BallPhysics::default();
        let velocity = Vector3::new(2.0, -1.5, 0.0);
        let spin = physics.rolling_spin(&velocity, 3.0);
        assert_relative_eq!(
            physics.contact_slip_velocity(&velocity, &spin).norm(),
            0.0,
            epsilon = 1e-14
        );
    }

    #[test]
    fn validate_names_the_bad_coefficient() {
        let physics = BallPhysics {
            mass_kg: -1.0,
            ..BallPhysics::default()
        };
        let err = physics.validate().unwrap_err();
        assert!(err.to_string().contains("mass_kg"), "{err}");
        assert!(BallPhysics::default().validate().is_ok());
    }
}
