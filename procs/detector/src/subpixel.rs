//! Sub-pixel refinement of a detected circle (section IV-D): contour points at the
//! inflection of radial intensity profiles, an algebraic least-squares circle fit, and
//! iterative rejection of incoherent points.

use crate::config::SubpixelConfig;
use crate::image::GreyImage;

/// Spacing of the samples along a radial profile in the first pass, which searches a wide
/// band, and in the later ones, which search a narrow band finely, in pixels. The slope is
/// always a difference across one pixel, narrow enough to keep a sharp edge peaked.
const COARSE_STEP_PX: f32 = 0.5;
const FINE_STEP_PX: f32 = 0.25;

/// Half-width of the band of the passes after the first, in pixels: the first fit is within
/// a fraction of a pixel of the edge, the rest of the band is margin for blur.
const REFINE_HALF_WIDTH_PX: f64 = 2.0;

/// A circle with sub-pixel centre and radius, in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FittedCircle {
    pub x_px: f64,
    pub y_px: f64,
    pub radius_px: f64,
}

/// A refined circle and the RMS distance of its contour points from it, in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Refined {
    pub circle: FittedCircle,
    pub residual_rms_px: f64,
}

/// Buffers and tables of the refinement, allocated once.
#[derive(Debug, Clone)]
pub(crate) struct Refiner {
    config: SubpixelConfig,
    cos_sin: Vec<(f32, f32)>,
    profile: Vec<f32>,
    points: Vec<(f64, f64)>,
    residuals: Vec<f64>,
}

impl Refiner {
    /// Allocates for circles up to `radius_max_px`.
    pub fn new(config: &SubpixelConfig, radius_max_px: usize) -> Self {
        let n = config.directions;
        let cos_sin = (0..n)
            .map(|i| {
                let theta = std::f64::consts::TAU * i as f64 / n as f64;
                (theta.cos() as f32, theta.sin() as f32)
            })
            .collect();
        let half = half_width_px(config, radius_max_px as f64);
        let samples = ((2.0 * half / f64::from(COARSE_STEP_PX)) as usize)
            .max((2.0 * REFINE_HALF_WIDTH_PX / f64::from(FINE_STEP_PX)) as usize)
            + 2;
        Self {
            config: config.clone(),
            cos_sin,
            profile: Vec::with_capacity(samples),
            points: Vec::with_capacity(n),
            residuals: Vec::with_capacity(n),
        }
    }

    /// Refines the circle at centre `(x_px, y_px)` with radius `radius_px` (the integer
    /// detection). Returns `None` when too few contour points are found, when they lie
    /// farther from their circle than `max_residual_px` (RMS), or when the fit leaves the
    /// searched band: then no circular edge is there.
    pub fn refine(
        &mut self,
        image: &GreyImage<'_>,
        x_px: f64,
        y_px: f64,
        radius_px: f64,
        max_residual_px: f64,
    ) -> Option<Refined> {
        let start = FittedCircle {
            x_px,
            y_px,
            radius_px,
        };
        let mut current = start;
        let mut residual_rms_px = f64::INFINITY;
        for pass in 0..self.config.passes {
            // Later passes start on the edge: a narrow band suffices.
            let wide = half_width_px(&self.config, current.radius_px);
            let (half, step) = if pass == 0 {
                (wide, COARSE_STEP_PX)
            } else {
                (wide.min(REFINE_HALF_WIDTH_PX), FINE_STEP_PX)
            };
            self.contour_points(image, &current, half, step);
            let (fitted, rms) = self.fit_with_rejection()?;
            residual_rms_px = rms;
            // The contour was searched in a band of ±half around the guess: a fit outside it
            // was driven by something else than this circle.
            let moved = (fitted.x_px - current.x_px).hypot(fitted.y_px - current.y_px);
            if moved > half || (fitted.radius_px - current.radius_px).abs() > half {
                return None;
            }
            current = fitted;
        }
        let moved = (current.x_px - start.x_px).hypot(current.y_px - start.y_px);
        let limit = half_width_px(&self.config, start.radius_px);
        let inside = moved <= limit && (current.radius_px - start.radius_px).abs() <= limit;
        (inside && residual_rms_px <= max_residual_px).then_some(Refined {
            circle: current,
            residual_rms_px,
        })
    }

    /// Fills `points` with one contour point per radial direction where the profile's
    /// inflection (the extremum of its slope) is found inside the band.
    fn contour_points(
        &mut self,
        image: &GreyImage<'_>,
        guess: &FittedCircle,
        half: f64,
        step: f32,
    ) {
        self.points.clear();
        let samples = ((2.0 * half / f64::from(step)) as usize + 1).min(self.profile.capacity());
        let t0 = (guess.radius_px - half) as f32;
        let (xc, yc) = (guess.x_px as f32, guess.y_px as f32);
        let min_slope = self.config.min_edge_step;
        // Half-base of the one-pixel difference, in samples.
        let hb = (0.5 / step).round() as usize;
        let t_end = t0 + (samples - 1) as f32 * step;
        for &(c, s) in &self.cos_sin {
            // The ray is a segment: both ends inside the image put every sample inside.
            let inside = |t: f32| image.bilinear(xc + t * c, yc + t * s).is_some();
            if !(inside(t0) && inside(t_end)) {
                continue;
            }
            self.profile.clear();
            self.profile.extend((0..samples).map(|j| {
                let t = t0 + j as f32 * step;
                image.bilinear_inside(xc + t * c, yc + t * s)
            }));
            // Slope over one pixel, centred on each sample; its extremum is the inflection.
            let p = &self.profile;
            let mut best = (0usize, 0.0f32);
            for j in hb..samples - hb {
                let d = (p[j + hb] - p[j - hb]).abs();
                if d > best.1 {
                    best = (j, d);
                }
            }
            let (j, d) = best;
            // A faint slope is noise; an extremum on the band's edge is not a peak.
            if d < min_slope || j <= hb || j + hb + 1 >= samples {
                continue;
            }
            let dm = (p[j - 1 + hb] - p[j - 1 - hb]).abs();
            let dp = (p[j + 1 + hb] - p[j + 1 - hb]).abs();
            // Vertex of the parabola through the three slopes around the extremum.
            let curvature = dm - 2.0 * d + dp;
            let delta = if curvature < 0.0 {
                (0.5 * (dm - dp) / curvature).clamp(-0.5, 0.5)
            } else {
                0.0
            };
            let t = f64::from(t0) + (j as f64 + f64::from(delta)) * f64::from(step);
            self.points
                .push((guess.x_px + t * f64::from(c), guess.y_px + t * f64::from(s)));
        }
    }

    /// The algebraic circle fit of the points, repeated without the points whose distance
    /// from the circle departs from the mean by more than `rejection_factor` standard
    /// deviations, until no point is rejected. Returns the circle and the RMS distance of
    /// the kept points from it.
    fn fit_with_rejection(&mut self) -> Option<(FittedCircle, f64)> {
        let min_points = self.config.min_points.max(3);
        if self.points.len() < min_points {
            return None;
        }
        loop {
            let circle = fit_circle(&self.points)?;
            self.residuals.clear();
            self.residuals.extend(
                self.points
                    .iter()
                    // √ rather than hypot: no overflow is possible at pixel scale, and it is
                    // several times faster.
                    .map(|&(x, y)| {
                        let (dx, dy) = (x - circle.x_px, y - circle.y_px);
                        (dx * dx + dy * dy).sqrt() - circle.radius_px
                    }),
            );
            let n = self.residuals.len() as f64;
            let mean = self.residuals.iter().sum::<f64>() / n;
            let var = self
                .residuals
                .iter()
                .map(|d| (d - mean).powi(2))
                .sum::<f64>()
                / n;
            // The floor stops exact data from rejecting its rounding errors.
            let limit = (self.config.rejection_factor * var.sqrt()).max(1e-6);
            let kept = self
                .residuals
                .iter()
                .filter(|d| (*d - mean).abs() <= limit)
                .count();
            if kept == self.points.len() || kept < min_points {
                let rms = self.residuals.iter().map(|d| d * d).sum::<f64>() / n;
                return Some((circle, rms.sqrt()));
            }
            let mut k = 0;
            let residuals = &self.residuals;
            self.points.retain(|_| {
                let keep = (residuals[k] - mean).abs() <= limit;
                k += 1;
                keep
            });
        }
    }
}

/// Half-width of the band searched for the contour around a radius, in pixels.
fn half_width_px(config: &SubpixelConfig, radius_px: f64) -> f64 {
    config
        .search_half_width_min_px
        .max(config.search_half_width_fraction * radius_px)
}

/// Least-squares fit of x² + y² + ξ₁x + ξ₂y + ξ₃ = 0 to `points` (section IV-D), giving
/// x_c = −ξ₁/2, y_c = −ξ₂/2, r_c = √(¼(ξ₁² + ξ₂²) − ξ₃). `None` for collinear or too few
/// points.
pub(crate) fn fit_circle(points: &[(f64, f64)]) -> Option<FittedCircle> {
    if points.len() < 3 {
        return None;
    }
    // Centred coordinates keep the normal equations well conditioned.
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), &(x, y)| (a + x / n, b + y / n));
    // Normal equations Mᵀ M ξ = Mᵀ b with rows [u v 1] and b = −(u² + v²).
    let (mut suu, mut suv, mut svv, mut su, mut sv) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut bu, mut bv, mut b1) = (0.0, 0.0, 0.0);
    for &(x, y) in points {
        let (u, v) = (x - mx, y - my);
        let q = -(u * u + v * v);
        suu += u * u;
        suv += u * v;
        svv += v * v;
        su += u;
        sv += v;
        bu += u * q;
        bv += v * q;
        b1 += q;
    }
    let m = [[suu, suv, su], [suv, svv, sv], [su, sv, n]];
    let xi = solve3(m, [bu, bv, b1])?;
    let (uc, vc) = (-0.5 * xi[0], -0.5 * xi[1]);
    let r2 = uc * uc + vc * vc - xi[2];
    (r2 > 0.0).then(|| FittedCircle {
        x_px: uc + mx,
        y_px: vc + my,
        radius_px: r2.sqrt(),
    })
}

/// Solves the 3×3 system m·x = b by Cramer's rule; `None` when m is (nearly) singular.
fn solve3(m: [[f64; 3]; 3], b: [f64; 3]) -> Option<[f64; 3]> {
    let det = |a: &[[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let d = det(&m);
    let scale = m[0][0].abs().max(m[1][1].abs()).max(m[2][2].abs());
    // Written to also refuse a NaN determinant.
    if d.is_nan() || d.abs() <= 1e-12 * scale.powi(3) {
        return None;
    }
    let mut x = [0.0; 3];
    for (col, xc) in x.iter_mut().enumerate() {
        let mut mc = m;
        for row in 0..3 {
            mc[row][col] = b[row];
        }
        *xc = det(&mc) / d;
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_recovers_an_exact_circle_from_an_arc() {
        let (xc, yc, r) = (13.37, -4.21, 8.9);
        let points: Vec<(f64, f64)> = (0..9)
            .map(|i| {
                let t = 0.3 + 0.2 * f64::from(i);
                (xc + r * t.cos(), yc + r * t.sin())
            })
            .collect();
        let sut = fit_circle(&points).unwrap();
        assert!((sut.x_px - xc).abs() < 1e-9);
        assert!((sut.y_px - yc).abs() < 1e-9);
        assert!((sut.radius_px - r).abs() < 1e-9);
    }

    #[test]
    fn fit_refuses_collinear_points() {
        let points: Vec<(f64, f64)> = (0..5).map(|i| (f64::from(i), 2.0 * f64::from(i))).collect();
        assert!(fit_circle(&points).is_none());
    }

    #[test]
    fn rejection_discards_outliers_and_recovers_the_circle() {
        let config = SubpixelConfig::default();
        let mut sut = Refiner::new(&config, 20);
        let (xc, yc, r) = (30.25, 20.75, 11.4);
        sut.points.clear();
        for i in 0..48 {
            let t = std::f64::consts::TAU * f64::from(i) / 48.0;
            // Every twelfth point is pulled 3 px outward by a clutter edge.
            let ri = if i % 12 == 0 { r + 3.0 } else { r };
            sut.points.push((xc + ri * t.cos(), yc + ri * t.sin()));
        }
        let (fitted, rms) = sut.fit_with_rejection().unwrap();
        assert_eq!(sut.points.len(), 44);
        assert!(rms < 1e-9);
        assert!((fitted.x_px - xc).abs() < 1e-9 && (fitted.y_px - yc).abs() < 1e-9);
        assert!((fitted.radius_px - r).abs() < 1e-9);
    }
}
