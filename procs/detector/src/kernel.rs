//! Sparse circular kernels K_r of radial unit vectors on a Bresenham circle (eq. 4).

use crate::affinity::WEIGHT_ONE;

/// Smallest radius whose circle a [`Sweep::Sparse`] response sweep visits at every other
/// point.
pub(crate) const SPARSE_SWEEP_MIN_RADIUS_PX: usize = 12;

/// Which points of a circle the response sweep S_r visits.
///
/// The coarse level of the pyramid sweeps [`Sweep::Sparse`]: from
/// [`SPARSE_SWEEP_MIN_RADIUS_PX`] on, every other point of the circle, the same ones in each
/// quarter, so the set keeps the circle's 4-fold symmetry and a uniform field still responds
/// zero. Neighbouring points of such a circle are at most 1.4 px apart and the gradient they
/// sample is smoothed over the 3×3 Sobel support, and that sweep (level 1, coarse radii 4–16
/// over 256×184 for a whole frame at r 8–40) is most of a full-frame search: it takes about a
/// fifth off its time (`procs/detector/README.md`). Each coarse candidate is then confirmed at
/// full resolution over [`Sweep::Every`] point, and the affinity A_r that eq. 3 thresholds is
/// always summed over the whole circle. A tracking window large enough for the pyramid (its
/// smallest radius 16 px or more) sweeps its coarse level so too. At full resolution half the
/// points lost a lit ball (1 of the 12 of `tests/detection.rs`'s lit-cap test), and from
/// coarse radius 8 or 10 a noisy one of the accuracy test's; from 12 on the coarse level no
/// figure of either changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Sweep {
    /// Every point of the circle.
    Every,
    /// Every other point from [`SPARSE_SWEEP_MIN_RADIUS_PX`] on.
    Sparse,
}

/// The points a response sweep visits, with the double-angle form (cos 2φ, sin 2φ) of each
/// one's radial direction φ in the sweep's fixed point ([`CircleKernel::w2`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct SweepPoints<'a> {
    pub dx: &'a [i32],
    pub dy: &'a [i32],
    pub w2: &'a [[i16; 2]],
}

/// The sparse kernel K_r of eq. 4 for one radius: the points P of the digital circle Ψ_r
/// around the origin and, at each, the radial unit vector r_P = P/|P|.
///
/// The circle is Bresenham's (integer arithmetic, one octant computed and reflected), so it
/// has 4-fold rotational symmetry and its number of points is a multiple of four, the
/// `4p` of eq. 5. Points are ordered by angle; every evaluation path uses this order, which
/// is what makes their sums identical.
#[derive(Debug, Clone)]
pub(crate) struct CircleKernel {
    /// Column offsets of the points from the centre.
    pub dx: Vec<i32>,
    /// Row offsets of the points from the centre.
    pub dy: Vec<i32>,
    /// x components of the radial unit vectors.
    pub wx: Vec<f32>,
    /// y components of the radial unit vectors.
    pub wy: Vec<f32>,
    /// (cos 2φ, sin 2φ) of each radial direction φ, the double-angle form the response sweep
    /// uses, in its fixed point: rounded to multiples of 1/[`WEIGHT_ONE`], half away from
    /// zero, so a quarter turn (which negates both) maps each point's pair onto the exact
    /// negative of another's.
    pub w2: Vec<[i16; 2]>,
    /// The points of a [`Sweep::Sparse`] sweep, from [`SPARSE_SWEEP_MIN_RADIUS_PX`] on.
    sparse: Option<SparsePoints>,
}

/// Every other point of a [`CircleKernel`], as [`SweepPoints`] shows them.
#[derive(Debug, Clone, Default)]
struct SparsePoints {
    dx: Vec<i32>,
    dy: Vec<i32>,
    w2: Vec<[i16; 2]>,
}

impl CircleKernel {
    /// Builds K_r for `radius` ≥ 1.
    pub fn new(radius: usize) -> Self {
        let mut points = bresenham_circle(radius as i32);
        points.sort_by(|a, b| {
            let ta = f64::from(a.1).atan2(f64::from(a.0));
            let tb = f64::from(b.1).atan2(f64::from(b.0));
            ta.total_cmp(&tb)
        });
        let mut kernel = Self {
            dx: Vec::with_capacity(points.len()),
            dy: Vec::with_capacity(points.len()),
            wx: Vec::with_capacity(points.len()),
            wy: Vec::with_capacity(points.len()),
            w2: Vec::with_capacity(points.len()),
            sparse: None,
        };
        for (x, y) in points {
            let norm = f64::from(x).hypot(f64::from(y));
            kernel.dx.push(x);
            kernel.dy.push(y);
            kernel.wx.push((f64::from(x) / norm) as f32);
            kernel.wy.push((f64::from(y) / norm) as f32);
            let (x, y) = (f64::from(x), f64::from(y));
            let fixed = |v: f64| (v * WEIGHT_ONE).round() as i16;
            kernel.w2.push([
                fixed((x * x - y * y) / (norm * norm)),
                fixed(2.0 * x * y / (norm * norm)),
            ]);
        }
        if radius >= SPARSE_SWEEP_MIN_RADIUS_PX {
            // Sorted by angle, a quarter turn moves point k to k + p: the same indices in each
            // quarter keep the 4-fold symmetry.
            let quarter = kernel.len() / 4;
            let mut sparse = SparsePoints::default();
            for k in (0..kernel.len()).filter(|k| (k % quarter).is_multiple_of(2)) {
                sparse.dx.push(kernel.dx[k]);
                sparse.dy.push(kernel.dy[k]);
                sparse.w2.push(kernel.w2[k]);
            }
            kernel.sparse = Some(sparse);
        }
        kernel
    }

    /// The points `sweep` visits.
    pub fn sweep_points(&self, sweep: Sweep) -> SweepPoints<'_> {
        match (sweep, &self.sparse) {
            (Sweep::Sparse, Some(sparse)) => SweepPoints {
                dx: &sparse.dx,
                dy: &sparse.dy,
                w2: &sparse.w2,
            },
            _ => SweepPoints {
                dx: &self.dx,
                dy: &self.dy,
                w2: &self.w2,
            },
        }
    }

    /// Number of points, 4p.
    pub fn len(&self) -> usize {
        self.dx.len()
    }
}

/// The distinct points of Bresenham's circle of `radius` around the origin.
fn bresenham_circle(radius: i32) -> Vec<(i32, i32)> {
    let mut octant = Vec::new();
    let (mut x, mut y, mut d) = (0, radius, 3 - 2 * radius);
    while y >= x {
        octant.push((x, y));
        // The decision variable d tracks the sign of the squared-radius error of the
        // midpoint between the two next candidates, updated in integers.
        if d > 0 {
            d += 4 * (x - y) + 10;
            y -= 1;
        } else {
            d += 4 * x + 6;
        }
        x += 1;
    }
    let mut points = Vec::with_capacity(8 * octant.len());
    for &(a, b) in &octant {
        for (px, py) in [(a, b), (b, a)] {
            for (sx, sy) in [(1, 1), (1, -1), (-1, 1), (-1, -1)] {
                points.push((sx * px, sy * py));
            }
        }
    }
    points.sort_unstable();
    points.dedup();
    points
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circle_points_are_the_best_integer_fit_to_r_and_come_in_fours() {
        for r in 1..=60 {
            let sut = CircleKernel::new(r);
            let r = r as i32;
            assert_eq!(sut.len() % 4, 0, "4p points for r = {r}");
            for k in 0..sut.len() {
                let (x, y) = (sut.dx[k], sut.dy[k]);
                // Each point minimises |x² + y² − r²| along its minor axis: moving it one
                // step along that axis never gets closer to the true circle.
                let err = |x: i32, y: i32| (x * x + y * y - r * r).abs();
                if x.abs() <= y.abs() {
                    assert!(err(x, y) <= err(x, y + 1) && err(x, y) <= err(x, y - 1));
                } else {
                    assert!(err(x, y) <= err(x + 1, y) && err(x, y) <= err(x - 1, y));
                }
                let w = f64::from(sut.wx[k]).hypot(f64::from(sut.wy[k]));
                assert!((w - 1.0).abs() < 1e-6);
                // The unit vector points from the centre to the point.
                assert!(f64::from(sut.wx[k]) * f64::from(x) >= 0.0);
                assert!(f64::from(sut.wy[k]) * f64::from(y) >= 0.0);
                // The double angle of that direction: (cos 2φ, sin 2φ).
                // The double angle of that direction, (cos 2φ, sin 2φ), to the nearest step of
                // the fixed point.
                let (c, s) = (f64::from(sut.wx[k]), f64::from(sut.wy[k]));
                let [w2x, w2y] = sut.w2[k].map(|v| f64::from(v) / WEIGHT_ONE);
                assert!((w2x - (c * c - s * s)).abs() <= 0.5 / WEIGHT_ONE + 1e-6);
                assert!((w2y - 2.0 * c * s).abs() <= 0.5 / WEIGHT_ONE + 1e-6);
            }
            // A closed 8-connected curve: consecutive points (by angle) are neighbours.
            for k in 0..sut.len() {
                let n = (k + 1) % sut.len();
                let step = (sut.dx[n] - sut.dx[k])
                    .abs()
                    .max((sut.dy[n] - sut.dy[k]).abs());
                assert_eq!(step, 1, "gap in the circle of r = {r}");
            }
            // 90° rotation maps the circle onto itself, and negates the double angle exactly.
            for k in 0..sut.len() {
                let (x, y) = (-sut.dy[k], sut.dx[k]);
                let m = (0..sut.len())
                    .find(|&m| sut.dx[m] == x && sut.dy[m] == y)
                    .expect("the turned point is on the circle");
                assert_eq!(sut.w2[m], sut.w2[k].map(|v| -v), "r = {r}");
            }
        }
    }

    #[test]
    fn a_sparse_sweep_takes_every_other_point_of_a_large_circle_in_each_quarter() {
        for r in 1..=60 {
            let sut = CircleKernel::new(r);
            let every = sut.sweep_points(Sweep::Every);
            assert_eq!(every.dx, &sut.dx[..]);
            assert_eq!(every.w2, &sut.w2[..]);
            let sparse = sut.sweep_points(Sweep::Sparse);
            // Every other point of each quarter of p points, its first included.
            let expected = if r < SPARSE_SWEEP_MIN_RADIUS_PX {
                sut.len()
            } else {
                (sut.len() / 4).div_ceil(2) * 4
            };
            assert_eq!(sparse.dx.len(), expected, "r = {r}");
            assert_eq!(sparse.w2.len(), expected, "r = {r}");
            for k in 0..sparse.dx.len() {
                let (x, y) = (sparse.dx[k], sparse.dy[k]);
                // A point of the circle, with the double angle of its radial direction.
                let m = (0..sut.len())
                    .find(|&m| sut.dx[m] == x && sut.dy[m] == y)
                    .expect("a point of the circle");
                assert_eq!(sparse.w2[k], sut.w2[m]);
                // A quarter turn maps the swept points onto themselves.
                let (rx, ry) = (-y, x);
                assert!(
                    (0..sparse.dx.len()).any(|n| sparse.dx[n] == rx && sparse.dy[n] == ry),
                    "r = {r}: ({x}, {y}) turned a quarter is not swept"
                );
            }
            // Consecutive swept points are at most one skipped point apart.
            for k in 0..sparse.dx.len() {
                let n = (k + 1) % sparse.dx.len();
                let gap = (sparse.dx[n] - sparse.dx[k])
                    .abs()
                    .max((sparse.dy[n] - sparse.dy[k]).abs());
                assert!(gap <= 2, "r = {r}: gap {gap}");
            }
        }
    }
}
