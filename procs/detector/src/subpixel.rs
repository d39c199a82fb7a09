//! Sub-pixel refinement of a detected circle (section IV-D): contour points along radial
//! intensity profiles, found at their inflection and placed at the intensity step there, an
//! algebraic least-squares circle fit, and iterative rejection of incoherent points.

use nalgebra::{Point2, Vector3};
use shared_types::camera::{CameraIntrinsics, Silhouette};

use crate::config::SubpixelConfig;
use crate::image::GreyImage;

/// Spacing of the samples along a radial profile, in pixels. The slope is a difference across
/// one pixel, narrow enough to keep a sharp edge peaked; the inflection found is only where
/// [`step_edge`] looks, which places the edge finely.
const STEP_PX: f32 = 0.5;

/// A circle with sub-pixel centre and radius, in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FittedCircle {
    pub x_px: f64,
    pub y_px: f64,
    pub radius_px: f64,
}

/// The image circle of a sphere's silhouette: its ellipse's centre and mean semi-axis.
impl From<Silhouette> for FittedCircle {
    fn from(s: Silhouette) -> Self {
        Self {
            x_px: s.centre_x_px,
            y_px: s.centre_y_px,
            radius_px: s.radius_px,
        }
    }
}

/// A refined circle and the RMS distance of its contour points from it, in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Refined {
    pub circle: FittedCircle,
    pub residual_rms_px: f64,
}

/// A point of the contour, in pixels, and its weight in the fit: (step / w)², the intensity
/// step it was found at over the half-width w of the window that placed it. Noise moves a
/// step's placement by about σ·w/step, so this is its inverse variance: a rim in the ball's
/// own shade, a few grey levels above the floor behind it, counts for little against the lit
/// rim's hundred, and a ramp smeared by the ball's motion for less than a sharp edge. (On
/// 800 frames of four further scenes, the blurred balls' centre RMS was 0.154 px weighted by
/// step² alone, 0.142 px by step² / w, 0.134 px so.)
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ContourPoint {
    pub x_px: f64,
    pub y_px: f64,
    pub weight: f64,
    /// The unit ray through the point, in the camera frame, when the camera is known.
    pub ray: Vector3<f64>,
}

impl ContourPoint {
    fn weight_if(&self, weighted: bool) -> f64 {
        if weighted { self.weight } else { 1.0 }
    }
}

/// Buffers and tables of the refinement, allocated once.
#[derive(Debug, Clone)]
pub(crate) struct Refiner {
    config: SubpixelConfig,
    camera: Option<CameraIntrinsics>,
    cos_sin: Vec<(f32, f32)>,
    profile: Vec<f32>,
    points: Vec<ContourPoint>,
    residuals: Vec<f64>,
}

impl Refiner {
    /// Allocates for circles up to `radius_max_px`. With `camera`, the contour is fitted
    /// with the silhouette a sphere casts through its pinhole; without, with a circle.
    pub fn new(
        config: &SubpixelConfig,
        camera: Option<CameraIntrinsics>,
        radius_max_px: usize,
    ) -> Self {
        let n = config.directions;
        let cos_sin = (0..n)
            .map(|i| {
                let theta = std::f64::consts::TAU * i as f64 / n as f64;
                (theta.cos() as f32, theta.sin() as f32)
            })
            .collect();
        let half = half_width_px(config, radius_max_px as f64);
        let samples = (2.0 * half / f64::from(STEP_PX)) as usize + 2;
        Self {
            config: config.clone(),
            camera,
            cos_sin,
            profile: Vec::with_capacity(samples),
            points: Vec::with_capacity(n),
            residuals: Vec::with_capacity(n),
        }
    }

    /// Refines the circle at centre `(x_px, y_px)` with radius `radius_px` (the integer
    /// detection). Returns `None` when too few contour points are found or agree on a circle,
    /// when they lie farther from their circle than `max_residual_px` (RMS), cover no
    /// unbroken arc of `min_arc_deg`, or when the fit leaves the searched band: then no
    /// circular edge is there.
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
        for _ in 0..self.config.passes {
            // Every pass searches the whole band: a narrower one would cut a blurred edge's
            // transition short, and with it the levels either side of its step. A later pass
            // gains its rays' origin, the previous fit's centre.
            let half = half_width_px(&self.config, current.radius_px);
            self.contour_points(image, &current, half);
            let (fitted, rms) = self.fit_with_rejection(&current)?;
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
        let arc_ok = self.longest_arc_rad(&current) >= self.config.min_arc_deg.to_radians();
        (inside && arc_ok && residual_rms_px <= max_residual_px).then_some(Refined {
            circle: current,
            residual_rms_px,
        })
    }

    /// The longest arc of `circle` the contour points cover with no gap wider than
    /// [`ARC_GAP_DIRECTIONS`] directions, in radians.
    fn longest_arc_rad(&mut self, circle: &FittedCircle) -> f64 {
        let angles = &mut self.residuals;
        angles.clear();
        angles.extend(
            self.points
                .iter()
                .map(|p| (p.y_px - circle.y_px).atan2(p.x_px - circle.x_px)),
        );
        angles.sort_unstable_by(f64::total_cmp);
        let n = angles.len();
        if n < 2 {
            return 0.0;
        }
        // Half a direction more: the rays leave the guess's centre, not the fit's, so their
        // angles about the fit are a few degrees from the directions'.
        let gap_max =
            (ARC_GAP_DIRECTIONS + 0.5) * std::f64::consts::TAU / self.cos_sin.len() as f64;
        let gap = |i: usize| (angles[(i + 1) % n] - angles[i]).rem_euclid(std::f64::consts::TAU);
        let Some(wide) = (0..n).find(|&i| gap(i) > gap_max) else {
            return std::f64::consts::TAU;
        };
        let (mut run, mut best) = (0.0f64, 0.0f64);
        for k in 1..=n {
            let i = (wide + k) % n;
            if gap(i) > gap_max {
                run = 0.0;
            } else {
                run += gap(i);
                best = best.max(run);
            }
        }
        best
    }

    /// Fills `points` with one contour point per radial direction where the profile's
    /// inflection (the extremum of its slope) is found inside the band and a step of
    /// intensity is there ([`step_edge`]).
    fn contour_points(&mut self, image: &GreyImage<'_>, guess: &FittedCircle, half: f64) {
        self.points.clear();
        let step = STEP_PX;
        let samples = ((2.0 * half / f64::from(step)) as usize + 1).min(self.profile.capacity());
        let t0 = (guess.radius_px - half) as f32;
        let (xc, yc) = (guess.x_px as f32, guess.y_px as f32);
        let min_slope = self.config.min_edge_step;
        // Half-base of the one-pixel difference, in samples.
        let hb = (0.5 / step).round() as usize;
        for &(c, s) in &self.cos_sin {
            // The image is convex, so the samples inside it are the ray's first ones: a ball
            // near the border keeps the part of its band that the image holds, and the edge
            // is still found where a step's levels either side are inside.
            let inside = |t: f32| image.interpolable(xc + t * c, yc + t * s);
            let mut samples = samples;
            while samples > 0 && !inside(t0 + (samples - 1) as f32 * step) {
                samples -= 1;
            }
            if samples < 2 * hb + 3 || !inside(t0) {
                continue;
            }
            self.profile.clear();
            self.profile.extend((0..samples).map(|j| {
                let t = t0 + j as f32 * step;
                image.bilinear_inside(xc + t * c, yc + t * s)
            }));
            // Slope over one pixel, centred on each sample; its extremum is the inflection.
            let p = &self.profile;
            let slope = |i: usize| (p[i + hb] - p[i - hb]).abs();
            let mut best = (0usize, 0.0f32);
            for j in hb..samples - hb {
                let d = slope(j);
                if d > best.1 {
                    best = (j, d);
                }
            }
            let (j, d) = best;
            // A faint slope is noise; an extremum on the band's edge is not a peak.
            if d < min_slope || j <= hb || j + hb + 1 >= samples {
                continue;
            }
            let (dm, dp) = (slope(j - 1), slope(j + 1));
            // Vertex of the parabola through the three slopes around the extremum.
            let curvature = dm - 2.0 * d + dp;
            let delta = if curvature < 0.0 {
                (0.5 * (dm - dp) / curvature).clamp(-0.5, 0.5)
            } else {
                0.0
            };
            // The transition: where the slope keeps at least half its peak. A blurred edge's
            // is wider than the pixel a sharp one's spans.
            let (mut lo, mut hi) = (j, j);
            while lo > hb && slope(lo - 1) >= 0.5 * d {
                lo -= 1;
            }
            while hi + hb + 1 < samples && slope(hi + 1) >= 0.5 * d {
                hi += 1;
            }
            let t = t0 + (j as f32 + delta) * step;
            let half_transition = 0.5 * (hi - lo) as f32 * step;
            let inner_half_px = (half_transition + 0.75).max(EDGE_INNER_HALF_PX);
            // A wide transition (a ball smeared by its motion along the ray) has its middle
            // for a guess, a sharp one the inflection. One wider than the widest window is
            // placed at its middle, the mean silhouette's edge: along a ramp the slope is flat
            // and its extremum anywhere.
            let middle = t0 + 0.5 * (lo + hi) as f32 * step;
            let edge = if inner_half_px > EDGE_MAX_INNER_HALF_PX {
                Some((middle, (p[lo - hb] - p[hi + hb]).abs()))
            } else {
                let t_guess = if half_transition > EDGE_INNER_HALF_PX {
                    middle
                } else {
                    t
                };
                step_edge(image, (xc, yc), (c, s), t_guess, inner_half_px, min_slope)
            };
            let Some((t, step)) = edge else {
                continue;
            };
            let t = f64::from(t);
            let (x_px, y_px) = (guess.x_px + t * f64::from(c), guess.y_px + t * f64::from(s));
            self.points.push(ContourPoint {
                x_px,
                y_px,
                weight: f64::from((step / inner_half_px).powi(2)),
                ray: self
                    .camera
                    .as_ref()
                    .map_or(Vector3::zeros(), |camera| ray_through(camera, x_px, y_px)),
            });
        }
    }

    /// Drops the contour points whose distance from `circle` departs from the median of
    /// those distances by more than `rejection_factor` robust standard deviations (1.4826 ×
    /// their median absolute deviation) and by more than `floor_px`, until none is dropped.
    /// Returns whether any was.
    fn drop_far_from(&mut self, outline: &Outline, floor_px: f64) -> bool {
        let before = self.points.len();
        loop {
            let n = self.points.len();
            if n < 3 {
                break;
            }
            let d = &mut self.residuals;
            d.clear();
            d.extend(self.points.iter().map(|p| outline.residual_px(p)));
            let median = *d.select_nth_unstable_by(n / 2, f64::total_cmp).1;
            for v in d.iter_mut() {
                *v = (*v - median).abs();
            }
            let mad = *d.select_nth_unstable_by(n / 2, f64::total_cmp).1;
            let gate = (self.config.rejection_factor * 1.4826 * mad).max(floor_px);
            self.points
                .retain(|p| (outline.residual_px(p) - median).abs() <= gate);
            if self.points.len() == n {
                break;
            }
        }
        self.points.len() < before
    }

    /// The algebraic fit of the points (a circle, or the sphere's cone with a pinhole),
    /// repeated without the points whose distance from it departs from the mean by more than
    /// `rejection_factor` standard deviations, until no point is rejected. Returns the fit of
    /// the kept points weighted by their steps, and the RMS distance of the kept points from
    /// the unweighted fit.
    ///
    /// The rejection and the RMS, which decide whether this is a ball at all, weigh every
    /// point alike: weighted, a clutter edge's strong part would carry its weak rest, and three
    /// times as many ball-free frames gave a circle. Only the place of a ball's outline comes
    /// from the weighted fit: a rim in the ball's own shade, found a few grey levels above the
    /// floor, is placed as noisily as its step is small.
    ///
    /// Where a ball's rim shows no step (its lower rim in its own shade, as dark as the floor
    /// behind it) the ray finds the next step out, the ball's shadow or the background, 1–9
    /// px beyond the rim. A few such points pull the least-squares circle a pixel or more off
    /// and widen the standard deviation so much that this rejection keeps them all. So the
    /// points far from the rest are dropped first by a robust gate ([`Self::drop_far_from`]):
    /// against the `guess` the rays were cast from (the integer circle on the first pass,
    /// within a pixel or so of the ball), with a floor of [`GUESS_GATE_FLOOR_PX`], then
    /// against each fit, with [`FIT_GATE_FLOOR_PX`]. Fewer than `min_points` left by the
    /// gates is no circle: the contour does not agree on one.
    fn fit_with_rejection(&mut self, guess: &FittedCircle) -> Option<(FittedCircle, f64)> {
        let min_points = self.config.min_points.max(3);
        let guess = Outline {
            circle: *guess,
            cone: None,
        };
        self.drop_far_from(&guess, GUESS_GATE_FLOOR_PX);
        let mut outline = loop {
            if self.points.len() < min_points {
                return None;
            }
            let outline = self.fit(false)?;
            if !self.drop_far_from(&outline, FIT_GATE_FLOOR_PX) {
                break outline;
            }
        };
        loop {
            self.residuals.clear();
            self.residuals
                .extend(self.points.iter().map(|p| outline.residual_px(p)));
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
                return Some((self.fit(true)?.circle, rms.sqrt()));
            }
            let mut k = 0;
            let residuals = &self.residuals;
            self.points.retain(|_| {
                let keep = (residuals[k] - mean).abs() <= limit;
                k += 1;
                keep
            });
            outline = self.fit(false)?;
        }
    }

    /// The outline that fits the points, `weighted` by their steps or not: the sphere's
    /// silhouette with the pinhole, else a circle.
    fn fit(&self, weighted: bool) -> Option<Outline> {
        match &self.camera {
            Some(camera) => {
                let focal_px = 0.5 * (camera.focal_x_px + camera.focal_y_px);
                let cone = fit_cone(&self.points, weighted, focal_px)?;
                Some(Outline {
                    circle: camera.sphere_silhouette(&cone.axis, cone.sin)?.into(),
                    cone: Some(cone),
                })
            }
            None => Some(Outline {
                circle: fit_circle(&self.points, weighted)?,
                cone: None,
            }),
        }
    }
}

/// The distance of `(x, y)` from the circle, positive outside it. √ rather than hypot: no
/// overflow is possible at pixel scale, and it is several times faster.
fn radial_residual(circle: &FittedCircle, p: &ContourPoint) -> f64 {
    let (dx, dy) = (p.x_px - circle.x_px, p.y_px - circle.y_px);
    (dx * dx + dy * dy).sqrt() - circle.radius_px
}

/// The unit ray through the pixel `(x, y)` of `camera`, in the camera frame.
fn ray_through(camera: &CameraIntrinsics, x_px: f64, y_px: f64) -> Vector3<f64> {
    let s = camera.normalise(Point2::new(x_px, y_px));
    Vector3::new(s.x, s.y, 1.0).normalize()
}

/// The rays grazing a sphere: a cone about the unit `axis` towards its centre, of half-angle θ,
/// and the pixels per radian across its rim.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Cone {
    axis: Vector3<f64>,
    cos: f64,
    sin: f64,
    px_per_rad: f64,
}

/// A fitted outline: its circle in the image and, with a pinhole, the sphere's cone.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Outline {
    circle: FittedCircle,
    cone: Option<Cone>,
}

impl Outline {
    /// The distance of the point from the outline, in pixels, positive outside it.
    fn residual_px(&self, p: &ContourPoint) -> f64 {
        match &self.cone {
            Some(cone) => {
                let (along, across) = (cone.axis.dot(&p.ray), cone.axis.cross(&p.ray).norm());
                // The ray's angle from the axis less θ: sin(α − θ) from α's sine and cosine.
                cone.px_per_rad * (across * cone.cos - along * cone.sin)
            }
            None => radial_residual(&self.circle, p),
        }
    }
}

/// Least-squares fit of the cone of rays grazing a sphere to the contour's rays `d_i`,
/// `weighted` (by `w_i`) or not: every ray on the cone about the unit axis `c` of half-angle θ has `d_i · c = cos θ`,
/// which with `v = c / cos θ` is linear, `d_i · v = 1`. So `v` solves the 3×3 normal
/// equations of Σ w_i (d_i · v − 1)², and `c = v / |v|`, `cos θ = 1 / |v|`. `None` for too few
/// or degenerate points. A circle fitted to the same points in the image would put the
/// centre of an off-axis ball's elliptical silhouette up to (a − b) off, 0.4 px for a 40 px
/// ball at this lens's corner, when only part of its rim is found.
fn fit_cone(points: &[ContourPoint], weighted: bool, focal_px: f64) -> Option<Cone> {
    if points.len() < 3 {
        return None;
    }
    let (mut m, mut b) = ([[0.0; 3]; 3], [0.0; 3]);
    for p in points {
        let w = p.weight_if(weighted);
        for ((row, bi), &ri) in m.iter_mut().zip(&mut b).zip(p.ray.iter()) {
            *bi += w * ri;
            for (mij, &rj) in row.iter_mut().zip(p.ray.iter()) {
                *mij += w * ri * rj;
            }
        }
    }
    let v = Vector3::from(solve3(m, b)?);
    let norm = v.norm();
    if norm.is_nan() || norm <= 1.0 {
        return None;
    }
    let cos = 1.0 / norm;
    let axis = v * cos;
    Some(Cone {
        axis,
        cos,
        sin: (1.0 - cos * cos).sqrt(),
        // Within 2 % over this lens's field, enough for the gates and the fit's RMS.
        px_per_rad: focal_px / axis.z,
    })
}

/// Widest gap, in directions, within a covered arc (see [`Refiner::longest_arc_rad`]).
const ARC_GAP_DIRECTIONS: f64 = 3.0;

/// Least gate against the integer guess, in pixels: twice its own error, which moves true
/// contour points up to that far apart in their distance from the guess's circle.
const GUESS_GATE_FLOOR_PX: f64 = 2.0;
/// Least gate against a fit, in pixels: no point within it of the rest is dropped by the
/// robust gate, whatever their spread (the rejection by the standard deviation follows).
const FIT_GATE_FLOOR_PX: f64 = 0.5;

/// Least half-width of the window's inner part, which holds the step: the pixel a sharp step
/// is blurred over by area sampling and interpolation, and a margin for the guess. Inner parts
/// are rounded to whole samples (this one to 1.5 px).
const EDGE_INNER_HALF_PX: f32 = 1.25;
/// Widest inner part, for a step blurred over up to about 14 px (a 45 px ball rising off a
/// bounce at 7 m/s, 1.5 m away, in a 2 ms exposure); the samples it takes.
const EDGE_MAX_INNER_HALF_PX: f32 = 8.0;
const EDGE_MAX_SAMPLES: usize =
    (2.0 * (EDGE_MAX_INNER_HALF_PX + EDGE_OUTER_PX) / STEP_PX) as usize + 1;
/// Offset of the two rays beside each direction's, across it.
const EDGE_ACROSS_PX: f32 = 1.0;
/// Length of each of the window's outer parts, beyond the inner one: the levels either side.
const EDGE_OUTER_PX: f32 = 1.5;

/// The edge along the ray `centre + t·direction` near `t_guess`, where the profile steps from
/// the ball's intensity to the background's, placed by balancing areas, and the step's height
/// there; `None` unless the step is at least `min_step` grey levels.
///
/// The inflection of the profile is not the edge of a shaded sphere: towards its rim the
/// shading falls steeply to the ambient level (as the square root of the distance from the
/// rim, where the light comes partly from the camera's side), and that slope joins the step's
/// and pulls the inflection inside. Here straight lines fitted to the profile either side of
/// the step, beyond the pixel it blurs over, are its two levels `N(t)` (inside) and `O(t)`
/// (outside). A step at `e` between them holds the area `∫ₐᵇ (I − O) dt = ∫ₐᵉ (N − O) dt`
/// over the inner part `[a, b]`, which area sampling and bilinear interpolation keep; with
/// `N − O` linear that is a quadratic in `e`. A shading kink (the terminator) or texture has
/// no step between the two levels and gives no point.
fn step_edge(
    image: &GreyImage<'_>,
    (xc, yc): (f32, f32),
    (c, s): (f32, f32),
    t_guess: f32,
    inner_half_px: f32,
    min_step: f32,
) -> Option<(f32, f32)> {
    let k = (EDGE_OUTER_PX / STEP_PX).round() as usize;
    let n = 2 * (k + (inner_half_px / STEP_PX).round() as usize) + 1;
    debug_assert!(n <= EDGE_MAX_SAMPLES, "inner part {inner_half_px} px");
    let half = (n - 1) as f32 * 0.5 * STEP_PX;
    let t_first = t_guess - half;
    // Three parallel rays, the profile their mean: a third of the noise's variance. The side
    // rays, w off the centre ray, meet a circle of radius R at √(R² − w²) ≈ R − w²/(2R), so
    // the mean profile's step lies w²/(3R) inside it, which the result gives back.
    let (ax, ay) = (-s * EDGE_ACROSS_PX, c * EDGE_ACROSS_PX);
    let rays = [(xc, yc), (xc + ax, yc + ay), (xc - ax, yc - ay)];
    for (x0, y0) in rays {
        let inside = |t: f32| image.interpolable(x0 + t * c, y0 + t * s);
        if !(inside(t_first) && inside(t_guess + half)) {
            return None;
        }
    }
    let mut p = [0.0f32; EDGE_MAX_SAMPLES];
    for (j, v) in p[..n].iter_mut().enumerate() {
        let t = t_first + j as f32 * STEP_PX;
        *v = rays
            .iter()
            .map(|&(x0, y0)| image.bilinear_inside(x0 + t * c, y0 + t * s))
            .sum::<f32>()
            / 3.0;
    }
    // Offsets from the guess, in samples: the outer parts are [0, k) and [n − k, n).
    let offset = |j: usize| (j as f32 - (n - 1) as f32 * 0.5) * STEP_PX;
    let line = |range: std::ops::Range<usize>| {
        let m = range.len() as f32;
        let (mut st, mut sv, mut stt, mut stv) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
        for j in range {
            let t = offset(j);
            st += t;
            sv += p[j];
            stt += t * t;
            stv += t * p[j];
        }
        let slope = (m * stv - st * sv) / (m * stt - st * st);
        let level = (sv - slope * st) / m;
        (level, slope)
    };
    let (inner_level, inner_slope) = line(0..k);
    let (outer_level, outer_slope) = line(n - k..n);
    // D(τ) = N − O at the offset τ from the guess, and the area of I − O over [a, b].
    let (d0, d1) = (inner_level - outer_level, inner_slope - outer_slope);
    if d0.abs() < min_step {
        return None;
    }
    let (first, last) = (k - 1, n - k);
    let above_outer = |j: usize| p[j] - (outer_level + outer_slope * offset(j));
    let area = (first..last)
        .map(|j| 0.5 * (above_outer(j) + above_outer(j + 1)) * STEP_PX)
        .sum::<f32>();
    // ∫ₐᵉ D = D(a)·u + d1·u²/2 = area with u = e − a, solved in the form that stays exact as
    // d1 → 0; signs folded so that the step is positive.
    let a = offset(first);
    let sign = d0.signum();
    let (da, q, r) = (sign * (d0 + d1 * a), sign * d1, sign * area);
    let disc = da * da + 2.0 * q * r;
    if da <= 0.0 || disc < 0.0 {
        return None;
    }
    let u = 2.0 * r / (da + disc.sqrt());
    let width = offset(last) - a;
    let edge = t_guess + a + u;
    ((0.0..=width).contains(&u) && edge > EDGE_ACROSS_PX).then(|| {
        (
            edge + EDGE_ACROSS_PX * EDGE_ACROSS_PX / (3.0 * edge),
            da + q * u,
        )
    })
}

/// Half-width of the band searched for the contour around a radius, in pixels.
fn half_width_px(config: &SubpixelConfig, radius_px: f64) -> f64 {
    config
        .search_half_width_min_px
        .max(config.search_half_width_fraction * radius_px)
}

/// Least-squares fit of x² + y² + ξ₁x + ξ₂y + ξ₃ = 0 to `points` (section IV-D), `weighted`
/// by their weights or not, giving x_c = −ξ₁/2, y_c = −ξ₂/2, r_c = √(¼(ξ₁² + ξ₂²) − ξ₃).
/// `None` for collinear or too few points.
pub(crate) fn fit_circle(points: &[ContourPoint], weighted: bool) -> Option<FittedCircle> {
    if points.len() < 3 {
        return None;
    }
    // Centred coordinates keep the normal equations well conditioned.
    let w: f64 = points.iter().map(|p| p.weight_if(weighted)).sum();
    if w.is_nan() || w <= 0.0 {
        return None;
    }
    let (mx, my) = points.iter().fold((0.0, 0.0), |(a, b), p| {
        let k = p.weight_if(weighted);
        (a + k * p.x_px / w, b + k * p.y_px / w)
    });
    // Normal equations Mᵀ W M ξ = Mᵀ W b with rows [u v 1] and b = −(u² + v²).
    let (mut suu, mut suv, mut svv, mut su, mut sv) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut bu, mut bv, mut b1) = (0.0, 0.0, 0.0);
    for p in points {
        let (u, v, k) = (p.x_px - mx, p.y_px - my, p.weight_if(weighted));
        let q = -(u * u + v * v);
        suu += k * u * u;
        suv += k * u * v;
        svv += k * v * v;
        su += k * u;
        sv += k * v;
        bu += k * u * q;
        bv += k * v * q;
        b1 += k * q;
    }
    let m = [[suu, suv, su], [suv, svv, sv], [su, sv, w]];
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
    use nalgebra::Point3;

    /// An N×N image of a disk of radius `radius` centred 0.7 px left of and 0.6 px below its
    /// middle, area-sampled on a 16×16 grid per pixel, over a background of 60 grey levels;
    /// `inside(ρ)` is the disk's intensity at the distance ρ from its centre.
    fn disk<const N: usize>(radius: f64, inside: impl Fn(f64) -> f64) -> (Vec<u8>, (f64, f64)) {
        const SUB: usize = 16;
        let centre = ((N / 2) as f64 - 0.7, (N / 2) as f64 + 0.6);
        let mut pixels = vec![0u8; N * N];
        for (i, p) in pixels.iter_mut().enumerate() {
            let (x, y) = ((i % N) as f64, (i / N) as f64);
            let mut sum = 0.0;
            for k in 0..SUB * SUB {
                let sx = x - 0.5 + ((k % SUB) as f64 + 0.5) / SUB as f64;
                let sy = y - 0.5 + ((k / SUB) as f64 + 0.5) / SUB as f64;
                let rho = (sx - centre.0).hypot(sy - centre.1);
                sum += if rho < radius { inside(rho) } else { 60.0 };
            }
            *p = (sum / (SUB * SUB) as f64).round() as u8;
        }
        (pixels, centre)
    }

    #[test]
    fn a_step_under_shading_that_falls_to_the_rim_is_placed_at_the_rim() {
        // Shading that falls by 12 grey levels per pixel towards the rim, where it meets the
        // background with a step of 40: the slope's extremum lies inside the ball. Placed
        // within 0.06 px (0.005–0.058 here; without the shading −0.02 to +0.006).
        let radius = 14.37;
        let (pixels, (xc, yc)) = disk::<64>(radius, |rho| 100.0 + 12.0 * (radius - rho));
        let image = GreyImage::new(&pixels, 64, 64, 64).unwrap();
        for k in 0..16 {
            let theta = std::f32::consts::TAU * k as f32 / 16.0;
            let (c, s) = (theta.cos(), theta.sin());
            let (edge, step) = step_edge(&image, (xc as f32, yc as f32), (c, s), 14.0, 1.25, 8.0)
                .expect("a step of 40 grey levels is an edge");
            assert!(
                (f64::from(edge) - radius).abs() < 0.06,
                "at {theta:.2} rad: {edge} px against {radius}"
            );
            // The levels either side meet at the rim at 100 and 60 grey levels.
            assert!((step - 40.0).abs() < 1.0, "at {theta:.2} rad: step {step}");
        }
    }

    #[test]
    fn a_ramp_too_wide_for_the_step_window_is_placed_at_its_middle() {
        // A ball smeared by its motion in every direction: 240 grey levels out to 30 px, then
        // a ramp to the background's 60 at 50 px, whose middle, 40 px, is the edge.
        let (pixels, (xc, yc)) = disk::<128>(50.0, |rho| 240.0 - 9.0 * (rho - 30.0).max(0.0));
        let image = GreyImage::new(&pixels, 128, 128, 128).unwrap();
        let config = SubpixelConfig::default();
        let mut sut = Refiner::new(&config, None, 42);
        let refined = sut
            .refine(&image, xc.round(), yc.round(), 41.0, 1.0)
            .expect("the ramp is circular");
        let c = refined.circle;
        assert!((c.radius_px - 40.0).abs() < 0.3, "{c:?}");
        assert!(
            (c.x_px - xc).hypot(c.y_px - yc) < 0.3,
            "{c:?} against ({xc}, {yc})"
        );
    }

    #[test]
    fn a_kink_without_a_step_gives_no_edge() {
        // The terminator: shading that falls to the background's level and stays there.
        let (pixels, (xc, yc)) = disk::<64>(14.37, |rho| 60.0 + 12.0 * (9.0 - rho).max(0.0));
        let image = GreyImage::new(&pixels, 64, 64, 64).unwrap();
        for t_guess in [8.5f32, 9.0, 9.5] {
            let edge = step_edge(
                &image,
                (xc as f32, yc as f32),
                (1.0, 0.0),
                t_guess,
                1.25,
                8.0,
            );
            assert_eq!(edge, None, "guess {t_guess}");
        }
    }

    /// An unweighted contour point at `(x, y)`, without its ray.
    fn point(x_px: f64, y_px: f64) -> ContourPoint {
        ContourPoint {
            x_px,
            y_px,
            weight: 1.0,
            ray: Vector3::zeros(),
        }
    }

    #[test]
    fn the_covered_arc_spans_gaps_of_up_to_three_directions_only() {
        let config = SubpixelConfig::default();
        let mut sut = Refiner::new(&config, None, 20);
        let circle = FittedCircle {
            x_px: 30.0,
            y_px: 20.0,
            radius_px: 10.0,
        };
        let arc = |sut: &mut Refiner, directions: &[i32]| {
            sut.points = directions
                .iter()
                .map(|&k| {
                    let t = f64::from(k) * 7.5f64.to_radians();
                    point(30.0 + 10.0 * t.cos(), 20.0 + 10.0 * t.sin())
                })
                .collect();
            sut.longest_arc_rad(&circle).to_degrees()
        };
        // All 48 directions: the whole circle.
        let all: Vec<i32> = (0..48).collect();
        assert!((arc(&mut sut, &all) - 360.0).abs() < 1e-9);
        // 27 directions (195°) with two missing inside: a gap of 3 directions is bridged.
        let cap: Vec<i32> = (-26..=0).filter(|k| *k != -9 && *k != -10).collect();
        assert!(
            (arc(&mut sut, &cap) - 195.0).abs() < 1e-6,
            "{}",
            arc(&mut sut, &cap)
        );
        // A gap of four directions splits it, into 97.5° and 67.5°.
        let split: Vec<i32> = (-26..=0).filter(|k| !(-12..=-10).contains(k)).collect();
        assert!(
            (arc(&mut sut, &split) - 97.5).abs() < 1e-6,
            "{}",
            arc(&mut sut, &split)
        );
        // A bar's end: three arcs of 45° about its sides, split at its corners.
        let end: Vec<i32> = (-3..=3).chain(9..=15).chain(-15..=-9).collect();
        assert!(
            (arc(&mut sut, &end) - 45.0).abs() < 1e-6,
            "{}",
            arc(&mut sut, &end)
        );
    }

    #[test]
    fn fit_recovers_an_exact_circle_from_an_arc() {
        let (xc, yc, r) = (13.37, -4.21, 8.9);
        let points: Vec<ContourPoint> = (0..9)
            .map(|i| {
                let t = 0.3 + 0.2 * f64::from(i);
                point(xc + r * t.cos(), yc + r * t.sin())
            })
            .collect();
        let sut = fit_circle(&points, false).unwrap();
        assert!((sut.x_px - xc).abs() < 1e-9);
        assert!((sut.y_px - yc).abs() < 1e-9);
        assert!((sut.radius_px - r).abs() < 1e-9);
    }

    #[test]
    fn the_cone_fit_recovers_an_off_axis_spheres_silhouette_from_part_of_its_rim() {
        // A 9 cm ball 1.2 m out near the image's corner: its silhouette is an ellipse whose
        // semi-axes differ by 0.5 px. Its centre and mean semi-axis, the truth, are measured
        // on 20 000 projected points of the whole rim: the midpoints and half-lengths of its
        // extents along and across the major axis. Only the upper 150° of the rim is given.
        let camera = CameraIntrinsics::default();
        let axis = Vector3::new(0.125, -0.08, 1.2f64);
        let (distance, axis) = (axis.norm(), axis.normalize());
        let sin = 0.045 / distance;
        let cos = (1.0 - sin * sin).sqrt();
        // An orthonormal pair across the axis, e1 in the plane of the axis and the optical axis.
        let lateral = axis.x.hypot(axis.y);
        let e2 = Vector3::new(-axis.y / lateral, axis.x / lateral, 0.0);
        let e1 = e2.cross(&axis);
        let rim = |psi: f64| {
            let d = cos * axis + sin * (psi.cos() * e1 + psi.sin() * e2);
            let pixel = camera.project(&Point3::from(d)).unwrap();
            (pixel.x, pixel.y)
        };
        let (ex, ey) = (axis.x / lateral, axis.y / lateral);
        let (mut along, mut across) = ((f64::MAX, f64::MIN), (f64::MAX, f64::MIN));
        for k in 0..20_000 {
            let (x, y) = rim(std::f64::consts::TAU * f64::from(k) / 20_000.0);
            let (a, c) = (x * ex + y * ey, -x * ey + y * ex);
            along = (along.0.min(a), along.1.max(a));
            across = (across.0.min(c), across.1.max(c));
        }
        let (a_mid, c_mid) = (0.5 * (along.0 + along.1), 0.5 * (across.0 + across.1));
        let truth = (a_mid * ex - c_mid * ey, a_mid * ey + c_mid * ex);
        let (semi_major, semi_minor) = (0.5 * (along.1 - along.0), 0.5 * (across.1 - across.0));
        assert!(semi_major - semi_minor > 0.4, "{semi_major} {semi_minor}");
        let truth_radius = 0.5 * (semi_major + semi_minor);
        // The upper 150° of the rim in the image (y up is −y), 1° apart, as contour points.
        let points: Vec<ContourPoint> = (0..20_000)
            .map(|k| rim(std::f64::consts::TAU * f64::from(k) / 20_000.0))
            .filter(|&(x, y)| {
                let angle = (-(y - truth.1)).atan2(x - truth.0).to_degrees();
                (15.0..165.0).contains(&angle)
            })
            .step_by(50)
            .map(|(x_px, y_px)| ContourPoint {
                x_px,
                y_px,
                weight: 1.0,
                ray: ray_through(&camera, x_px, y_px),
            })
            .collect();
        assert!(points.len() > 100);
        let cone = fit_cone(&points, false, 1550.0).unwrap();
        let fitted: FittedCircle = camera
            .sphere_silhouette(&cone.axis, cone.sin)
            .unwrap()
            .into();
        let off = |c: &FittedCircle| (c.x_px - truth.0).hypot(c.y_px - truth.1);
        assert!(off(&fitted) < 1e-3, "{fitted:?} against {truth:?}");
        assert!((fitted.radius_px - truth_radius).abs() < 1e-3, "{fitted:?}");
        let outline = Outline {
            circle: fitted,
            cone: Some(cone),
        };
        assert!(points.iter().all(|p| outline.residual_px(p).abs() < 1e-6));
        // A circle through the same arc is off by a quarter of a pixel.
        let circle = fit_circle(&points, false).unwrap();
        assert!(off(&circle) > 0.25, "{circle:?}");
    }

    #[test]
    fn fit_refuses_collinear_points() {
        let points: Vec<ContourPoint> = (0..5)
            .map(|i| point(f64::from(i), 2.0 * f64::from(i)))
            .collect();
        assert!(fit_circle(&points, false).is_none());
    }

    #[test]
    fn rejection_discards_outliers_and_recovers_the_circle() {
        let config = SubpixelConfig::default();
        let mut sut = Refiner::new(&config, None, 20);
        let (xc, yc, r) = (30.25, 20.75, 11.4);
        sut.points.clear();
        for i in 0..48 {
            let t = std::f64::consts::TAU * f64::from(i) / 48.0;
            // Every twelfth point is pulled 0.4 px outward by a clutter edge: within the
            // robust gates' floors, so that the rejection by the standard deviation drops it.
            let ri = if i % 12 == 0 { r + 0.4 } else { r };
            sut.points.push(point(xc + ri * t.cos(), yc + ri * t.sin()));
        }
        let guess = FittedCircle {
            x_px: 30.0,
            y_px: 21.0,
            radius_px: 11.0,
        };
        let (fitted, rms) = sut.fit_with_rejection(&guess).unwrap();
        assert_eq!(sut.points.len(), 44);
        assert!(rms < 1e-9);
        assert!((fitted.x_px - xc).abs() < 1e-9 && (fitted.y_px - yc).abs() < 1e-9);
        assert!((fitted.radius_px - r).abs() < 1e-9);
    }

    /// The exact contour of the circle `(xc, yc, r)` over the upper half of the image and a
    /// little more (image y points down), 25 of 48 directions, and `extra` more points at the
    /// given angles (degrees) and distances from the centre.
    fn upper_arc_and(xc: f64, yc: f64, r: f64, extra: &[(f64, f64)]) -> Vec<ContourPoint> {
        let at = |degrees: f64, rho: f64| {
            let t = degrees.to_radians();
            point(xc + rho * t.cos(), yc + rho * t.sin())
        };
        (0..48)
            .map(|i| 7.5 * f64::from(i))
            .filter(|&a| a == 0.0 || a >= 180.0)
            .map(|a| at(a, r))
            .chain(extra.iter().map(|&(a, rho)| at(a, rho)))
            .collect()
    }

    #[test]
    fn steps_found_beyond_a_shadowed_rim_do_not_pull_the_fit() {
        // A ball's lower rim as dark as the floor: three rays there find the shadow's edge
        // 4.5 px out. The rejection by the standard deviation alone keeps them all and puts
        // the centre 2.1 px low; the robust gates drop exactly those three.
        let (xc, yc, r) = (30.25, 40.75, 20.3);
        let config = SubpixelConfig::default();
        let mut sut = Refiner::new(&config, None, 30);
        sut.points = upper_arc_and(
            xc,
            yc,
            r,
            &[(82.5, r + 4.5), (90.0, r + 4.5), (97.5, r + 4.5)],
        );
        let guess = FittedCircle {
            x_px: 30.0,
            y_px: 41.0,
            radius_px: 20.0,
        };
        let (fitted, rms) = sut.fit_with_rejection(&guess).unwrap();
        assert_eq!(sut.points.len(), 25);
        assert!(rms < 1e-9, "{rms}");
        assert!(
            (fitted.x_px - xc).hypot(fitted.y_px - yc) < 1e-9,
            "{fitted:?}"
        );
        assert!((fitted.radius_px - r).abs() < 1e-9, "{fitted:?}");
    }

    #[test]
    fn the_gate_keeps_a_one_sided_contour_against_a_guess_a_pixel_off() {
        // The guess 0.8 px off the centre and 0.5 px in radius moves the contour's distances
        // from its circle by up to 1.3 px, most of them one way: none is an outlier.
        let (xc, yc, r) = (30.25, 40.75, 20.3);
        let config = SubpixelConfig::default();
        let mut sut = Refiner::new(&config, None, 30);
        sut.points = upper_arc_and(xc, yc, r, &[(60.0, r), (120.0, r)]);
        let guess = FittedCircle {
            x_px: 30.0,
            y_px: 40.0,
            radius_px: 19.8,
        };
        let (fitted, _) = sut.fit_with_rejection(&guess).unwrap();
        assert_eq!(sut.points.len(), 27);
        assert!(
            (fitted.x_px - xc).hypot(fitted.y_px - yc) < 1e-9,
            "{fitted:?}"
        );
    }

    #[test]
    fn a_ball_near_the_border_keeps_the_contour_points_the_image_holds() {
        // The top of a 30 px disk 2.3 px below the image's first row: the band searched
        // around the radius, ±9 px, runs out of the image for the rays within 34° of straight
        // up, but the step and the levels either side of it are inside for all but the
        // steepest three.
        let radius = 30.3;
        let (pixels, (xc, yc)) = disk::<96>(radius, |rho| 100.0 + 2.0 * (radius - rho));
        let top_row = 16;
        let image = GreyImage::new(&pixels[96 * top_row..], 96, 96 - top_row, 96).unwrap();
        let yc = yc - top_row as f64;
        assert!((yc - radius - 2.3).abs() < 0.01, "{yc}");
        let config = SubpixelConfig::default();
        let mut sut = Refiner::new(&config, None, 40);
        let guess = FittedCircle {
            x_px: xc.round(),
            y_px: yc.round(),
            radius_px: 30.0,
        };
        sut.contour_points(&image, &guess, half_width_px(&config, 30.0));
        assert!(
            sut.points.len() >= 44,
            "{} of 48 directions",
            sut.points.len()
        );
        let refined = sut
            .refine(&image, guess.x_px, guess.y_px, 30.0, 0.6)
            .expect("the ball is in view");
        let c = refined.circle;
        assert!(
            (c.x_px - xc).hypot(c.y_px - yc) < 0.1,
            "{c:?} against ({xc}, {yc})"
        );
        assert!((c.radius_px - radius).abs() < 0.1, "{c:?}");
    }
}
