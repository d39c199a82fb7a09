//! Contacts between the ball and the robot: capsules for the arm links and the gripper, and a
//! restitution reflection.
//!
//! A capsule is the set of points within `radius` of the segment `a–b`. The arm's links are
//! capsules between consecutive frame origins of the kinematic chain (the pedestal down to the
//! floor, shoulder, upper arm, elbow, forearm, wrist), each with the radius of that part of a
//! Smart-Six. A ball of radius r touches a capsule when its centre is closer than `r + R` to
//! the segment. The response is the reflection of the ball's velocity relative to the surface,
//! along the contact normal n, with restitution e:
//!
//! `u = v − v_s`, and if `u·n < 0`: `u′ = u − (1 + e)(u·n) n`, `v′ = v_s + u′`,
//!
//! the centre being put back on the surface. Friction and spin transfer are neglected.

use nalgebra::{Isometry3, Vector3};
use shared_types::kinematics::{ARM_JOINTS, ChainFrames};

/// Radii of the arm's capsules (m), in [`arm_capsules`] order: pedestal, base to shoulder,
/// upper arm, elbow, forearm, wrist, wrist to flange.
pub const LINK_RADII_M: [f64; ARM_JOINTS + 1] = [0.20, 0.13, 0.09, 0.08, 0.065, 0.06, 0.05];

/// Points within `radius` of the segment `a–b`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    /// One end of the axis.
    pub a: Vector3<f64>,
    /// The other end.
    pub b: Vector3<f64>,
    /// Radius (m).
    pub radius: f64,
}

impl Capsule {
    /// A capsule from its axis and radius.
    #[must_use]
    pub fn new(a: Vector3<f64>, b: Vector3<f64>, radius: f64) -> Self {
        Self { a, b, radius }
    }

    /// The parameter s ∈ [0, 1] of the axis point nearest to `p`, and that point.
    #[must_use]
    pub fn closest_on_axis(&self, p: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let axis = self.b - self.a;
        let length2 = axis.norm_squared();
        let s = if length2 > 0.0 {
            ((p - self.a).dot(&axis) / length2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (s, self.a + axis * s)
    }

    /// The capsule moved by a rigid transform.
    #[must_use]
    pub fn transformed(&self, by: &Isometry3<f64>) -> Self {
        Self {
            a: by.transform_point(&self.a.into()).coords,
            b: by.transform_point(&self.b.into()).coords,
            radius: self.radius,
        }
    }

    /// The point at parameter s of the axis.
    #[must_use]
    pub fn axis_point(&self, s: f64) -> Vector3<f64> {
        self.a + (self.b - self.a) * s
    }
}

/// The arm's links as capsules in the world: the pedestal from the floor (z = `floor_m`) up to
/// the base, then one capsule between each pair of consecutive chain frames.
#[must_use]
pub fn arm_capsules(frames: &ChainFrames, floor_m: f64) -> [Capsule; ARM_JOINTS + 1] {
    let origin = |k: usize| frames[k].translation.vector;
    let base = origin(0);
    let mut out = [Capsule::new(Vector3::new(base.x, base.y, floor_m), base, LINK_RADII_M[0]);
        ARM_JOINTS + 1];
    for k in 0..ARM_JOINTS {
        out[k + 1] = Capsule::new(origin(k), origin(k + 1), LINK_RADII_M[k + 1]);
    }
    out
}

/// A contact found between the ball and a surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Unit normal from the surface to the ball centre.
    pub normal: Vector3<f64>,
    /// Where the ball centre goes: on the surface, `r` along the normal.
    pub resolved_centre: Vector3<f64>,
    /// Velocity of the surface at the contact (m/s).
    pub surface_velocity: Vector3<f64>,
}

/// The contact of a ball (centre `p`, radius `r`) with a capsule that was `before` one step of
/// `dt_s` earlier and is `now` now (for the surface velocity), if they overlap.
#[must_use]
pub fn capsule_contact(
    p: &Vector3<f64>,
    r: f64,
    now: &Capsule,
    before: &Capsule,
    dt_s: f64,
) -> Option<Contact> {
    let (s, nearest) = now.closest_on_axis(p);
    let offset = p - nearest;
    let distance = offset.norm();
    let reach = r + now.radius;
    if distance >= reach {
        return None;
    }
    // A centre exactly on the axis has no direction of its own: push it out sideways from the
    // segment, along any perpendicular.
    let normal = if distance > 1e-12 {
        offset / distance
    } else {
        any_perpendicular(&(now.b - now.a))
    };
    let surface_velocity = if dt_s > 0.0 {
        (nearest - before.axis_point(s)) / dt_s
    } else {
        Vector3::zeros()
    };
    Some(Contact {
        normal,
        resolved_centre: nearest + normal * reach,
        surface_velocity,
    })
}

fn any_perpendicular(axis: &Vector3<f64>) -> Vector3<f64> {
    let candidate = axis.cross(&Vector3::z());
    if candidate.norm() > 1e-12 {
        candidate.normalize()
    } else {
        Vector3::x()
    }
}

/// The ball's velocity after the restitution reflection (see the module docs); unchanged when
/// it is already leaving the surface.
#[must_use]
pub fn reflect(velocity: &Vector3<f64>, contact: &Contact, restitution: f64) -> Vector3<f64> {
    let relative = velocity - contact.surface_velocity;
    let normal_speed = relative.dot(&contact.normal);
    if normal_speed >= 0.0 {
        return *velocity;
    }
    contact.surface_velocity + relative - contact.normal * ((1.0 + restitution) * normal_speed)
}
