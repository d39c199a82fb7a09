//! The ball at one instant: the exact silhouette of the sphere (an ellipse off the optical axis),
//! its coverage of each pixel, and its Lambert shading.

use nalgebra::Vector3;
use shared_types::camera::CameraIntrinsics;

/// A pixel rectangle `[x0, x1) × [y0, y1)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct Bounds {
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
}

impl Bounds {
    pub fn is_empty(&self) -> bool {
        self.x0 >= self.x1 || self.y0 >= self.y1
    }

    pub fn area(&self) -> usize {
        if self.is_empty() {
            0
        } else {
            (self.x1 - self.x0) * (self.y1 - self.y0)
        }
    }

    pub fn union(&self, other: &Bounds) -> Bounds {
        if self.is_empty() {
            return *other;
        }
        if other.is_empty() {
            return *self;
        }
        Bounds {
            x0: self.x0.min(other.x0),
            y0: self.y0.min(other.y0),
            x1: self.x1.max(other.x1),
            y1: self.y1.max(other.y1),
        }
    }
}

/// The ball seen from the camera at one instant.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BallView {
    /// Ball centre in the camera frame (m).
    pub centre_in_camera: Vector3<f64>,
    /// Ball radius (m).
    pub radius_m: f64,
    /// Unit direction towards the light, camera frame.
    pub towards_light_in_camera: Vector3<f64>,
    /// Radiance of the ball's surface facing the light (DN).
    pub lit_dn: f64,
    /// Radiance under ambient light only (DN).
    pub ambient_dn: f64,
}

impl BallView {
    /// The pixels the silhouette can touch, one pixel of margin for the anti-aliased edge;
    /// empty when the ball lies wholly outside the image or the camera is inside it.
    ///
    /// The silhouette is the conic `dᵀ·M·d = 0`, `M = c·cᵀ − (|c|² − R²)·I`, of image rays
    /// `d = (X, Y, 1)`; its tangent lines `X = X₀` solve, with the dual conic
    /// `M* ∝ I − c·cᵀ/R²`: `(R² − c_z²)·X₀² + 2·c_x·c_z·X₀ + (R² − c_x²) = 0`, so
    /// `X₀ = (−c_x·c_z ± R·√(c_x² + c_z² − R²)) / (R² − c_z²)`, and likewise for Y.
    pub fn bounds(&self, camera: &CameraIntrinsics) -> Bounds {
        let c = &self.centre_in_camera;
        let r = self.radius_m;
        let (w, h) = (camera.width_px as usize, camera.height_px as usize);
        let full = Bounds {
            x0: 0,
            y0: 0,
            x1: w,
            y1: h,
        };
        if c.norm() <= r {
            return Bounds::default();
        }
        if c.z <= r * 1.000_001 {
            // The sphere reaches the camera's plane: its silhouette is unbounded (or behind).
            return if c.z + r > 0.0 {
                full
            } else {
                Bounds::default()
            };
        }
        let extent = |ci: f64| {
            let root = r * (ci * ci + c.z * c.z - r * r).sqrt();
            let denom = r * r - c.z * c.z;
            let a = (-ci * c.z + root) / denom;
            let b = (-ci * c.z - root) / denom;
            (a.min(b), a.max(b))
        };
        let (xa, xb) = extent(c.x);
        let (ya, yb) = extent(c.y);
        let to_px = |lo: f64, hi: f64, focal: f64, principal: f64, n: usize| {
            let lo = (principal + focal * lo - 1.5).floor().max(0.0);
            let hi = (principal + focal * hi + 2.5).ceil().min(n as f64);
            (lo as usize, hi.max(lo) as usize)
        };
        let (x0, x1) = to_px(xa, xb, camera.focal_x_px, camera.principal_x_px, w);
        let (y0, y1) = to_px(ya, yb, camera.focal_y_px, camera.principal_y_px, h);
        Bounds { x0, y0, x1, y1 }
    }

    /// Adds `weight` times this instant's ball to the coverage and radiance accumulators
    /// (packed rows of the image width) over `bounds`.
    ///
    /// Each pixel's ray `d̂` from the camera centre meets the sphere iff the angle β between
    /// `d̂` and the centre `c` is below the silhouette's half-angle α, `sin α = R/|c|`. The signed
    /// angle to the silhouette, `sin(β − α) = (h·√(|c|² − R²) − (c·d̂)·R)/|c|²` with
    /// `h = |c × d̂|`, is turned into pixels by the ray's angular rate along the image direction
    /// away from the ball centre, and the pixel's coverage is the exact area of the unit pixel
    /// square on the inner side of a straight edge at that distance and normal (a box filter,
    /// exact for straight edges, within 1/(8r) px of the true arc). The shading at the pixel is
    /// Lambert's `ρ·(E_a + E_d·max(0, n·l))` at the ray's hit point, or at the silhouette point
    /// nearest the ray for an edge pixel whose centre misses.
    ///
    /// The body is free of branches (each case computed and selected) so that a row
    /// vectorises; the renderer's AVX2 and AVX-512 builds inline it into theirs.
    #[inline(always)]
    pub fn accumulate(
        &self,
        camera: &CameraIntrinsics,
        bounds: Bounds,
        weight: f64,
        coverage: &mut [f32],
        radiance: &mut [f32],
    ) {
        let c = self.centre_in_camera;
        let r = self.radius_m;
        let c2 = c.norm_squared();
        let inv_c2 = 1.0 / c2;
        let tangent_length = (c2 - r * r).sqrt();
        let (inv_r, r2) = (1.0 / r, r * r);
        let width = camera.width_px as usize;
        let (fx, inv_fx, inv_fy) = (
            camera.focal_x_px,
            1.0 / camera.focal_x_px,
            1.0 / camera.focal_y_px,
        );
        let (cx_px, cy_px) = (camera.principal_x_px, camera.principal_y_px);
        // A centre behind the camera has no image: the edge normal is then taken along x.
        let centre_px = camera.project(&c.into());
        let has_centre = centre_px.is_some();
        let (centre_x_px, centre_y_px) = centre_px.map_or((0.0, 0.0), |p| (p.x, p.y));
        let l = self.towards_light_in_camera;
        let c_dot_l = c.dot(&l);
        let (ambient, lit) = (self.ambient_dn, self.lit_dn);
        for y in bounds.y0..bounds.y1 {
            let yf = y as f64;
            let ny = (yf - cy_px) * inv_fy;
            let ey = yf - centre_y_px;
            let row = y * width;
            let cells = coverage[row + bounds.x0..row + bounds.x1]
                .iter_mut()
                .zip(&mut radiance[row + bounds.x0..row + bounds.x1]);
            for (x, (cell_coverage, cell_radiance)) in (bounds.x0 as i32..).zip(cells) {
                let xf = f64::from(x);
                let nx = (xf - cx_px) * inv_fx;
                let n2 = nx * nx + ny * ny + 1.0;
                let inv_n = 1.0 / n2.sqrt();
                let (dx, dy, dz) = (nx * inv_n, ny * inv_n, inv_n);
                let along = c.x * dx + c.y * dy + c.z * dz;
                let (hx, hy, hz) = (
                    c.y * dz - c.z * dy,
                    c.z * dx - c.x * dz,
                    c.x * dy - c.y * dx,
                );
                let h = (hx * hx + hy * hy + hz * hz).sqrt();
                let sin_offset = (h * tangent_length - along * r) * inv_c2;
                // Image direction away from the ball's centre: the edge normal.
                let ex = xf - centre_x_px;
                let e2 = ex * ex + ey * ey;
                let inv_e = 1.0 / e2.sqrt();
                let radial = has_centre & (e2 > 1e-18);
                let ux = if radial { ex * inv_e } else { 1.0 };
                let uy = if radial { ey * inv_e } else { 0.0 };
                // Angle swept by the ray per pixel along (ux, uy): |r × δr|/|r|² for
                // r = (X, Y, 1) and δr = (ux, uy, 0)/f; the distance is the angle over it.
                let s_dot_u = nx * ux + ny * uy;
                let distance_px = sin_offset * n2 * fx / (n2 - s_dot_u * s_dot_u).max(0.0).sqrt();
                let cover = square_coverage(distance_px, ux.abs(), uy.abs());
                let cover = if along > 0.0 && distance_px < 1.0 {
                    cover
                } else {
                    0.0
                };
                // Surface normal at the hit point, or at the silhouette point nearest the ray;
                // only its product with the light is needed.
                let hit = h < r;
                let t = if hit {
                    along - (r2 - h * h).max(0.0).sqrt()
                } else {
                    along
                };
                let scale = if hit { inv_r } else { 1.0 / h.max(1e-12) };
                let d_dot_l = dx * l.x + dy * l.y + dz * l.z;
                let lambert = ((t * d_dot_l - c_dot_l) * scale).max(0.0);
                let shade = ambient + (lit - ambient) * lambert;
                *cell_coverage += (weight * cover) as f32;
                *cell_radiance += (weight * cover * shade) as f32;
            }
        }
    }
}

/// Area of the unit pixel square on the inner side of a straight edge that passes `distance_px`
/// from the pixel's centre (positive: the centre lies outside), with unit outward normal whose
/// absolute components are `a` and `b`: the fraction of points `p` of the square, relative to
/// its centre, with `n·p < −distance`.
///
/// The square's extent along the normal is the sum of two uniform variables of widths `a` and
/// `b`, so the covered area is their (trapezoidal) distribution function at `−distance`.
#[inline(always)]
pub(crate) fn square_coverage(distance_px: f64, a: f64, b: f64) -> f64 {
    let (a, b) = (a.max(b), a.min(b));
    let s = -distance_px + 0.5 * (a + b);
    // One division: 1/(2ab), and 1/a from it (a ≥ 1/√2 for a unit normal).
    let b_safe = b.max(1e-9);
    let q = 1.0 / (2.0 * a * b_safe);
    let inv_a = 2.0 * b_safe * q;
    let t = a + b - s;
    let value = if s < b {
        s * s * q
    } else if s <= a {
        (s - 0.5 * b) * inv_a
    } else {
        1.0 - t * t * q
    };
    let value = if b < 1e-9 {
        (s * inv_a).min(1.0)
    } else {
        value
    };
    if s <= 0.0 {
        0.0
    } else if s >= a + b {
        1.0
    } else {
        value
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// The covered fraction of the unit square by point sampling on a fine grid.
    fn sampled(distance: f64, angle: f64) -> f64 {
        let (nx, ny) = (angle.cos(), angle.sin());
        let n = 400;
        let mut inside = 0;
        for j in 0..n {
            for i in 0..n {
                let (px, py) = (
                    (i as f64 + 0.5) / n as f64 - 0.5,
                    (j as f64 + 0.5) / n as f64 - 0.5,
                );
                // The pixel centre lies `distance` outside the edge: the edge is at n·p = −d.
                if nx * px + ny * py < -distance {
                    inside += 1;
                }
            }
        }
        inside as f64 / (n * n) as f64
    }

    #[test]
    fn square_coverage_matches_point_sampling_at_every_edge_angle() {
        for angle in [0.0, 0.3, std::f64::consts::FRAC_PI_4, 1.2, 2.0, 3.5] {
            for distance in [-0.8, -0.5, -0.3, -0.1, 0.0, 0.2, 0.45, 0.6, 0.8] {
                let (a, b) = (f64::cos(angle).abs(), f64::sin(angle).abs());
                assert_relative_eq!(
                    square_coverage(distance, a, b),
                    sampled(distance, angle),
                    epsilon = 4e-3
                );
            }
        }
    }
}
