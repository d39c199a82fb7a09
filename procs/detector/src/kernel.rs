//! Sparse circular kernels K_r of radial unit vectors on a Bresenham circle (eq. 4).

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
    /// cos 2φ of each radial direction φ: the double-angle form the response sweep uses.
    pub w2x: Vec<f32>,
    /// sin 2φ of each radial direction φ.
    pub w2y: Vec<f32>,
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
            w2x: Vec::with_capacity(points.len()),
            w2y: Vec::with_capacity(points.len()),
        };
        for (x, y) in points {
            let norm = f64::from(x).hypot(f64::from(y));
            kernel.dx.push(x);
            kernel.dy.push(y);
            kernel.wx.push((f64::from(x) / norm) as f32);
            kernel.wy.push((f64::from(y) / norm) as f32);
            let (x, y) = (f64::from(x), f64::from(y));
            kernel.w2x.push(((x * x - y * y) / (norm * norm)) as f32);
            kernel.w2y.push((2.0 * x * y / (norm * norm)) as f32);
        }
        kernel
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
                let (c, s) = (f64::from(sut.wx[k]), f64::from(sut.wy[k]));
                assert!((f64::from(sut.w2x[k]) - (c * c - s * s)).abs() < 1e-6);
                assert!((f64::from(sut.w2y[k]) - 2.0 * c * s).abs() < 1e-6);
            }
            // A closed 8-connected curve: consecutive points (by angle) are neighbours.
            for k in 0..sut.len() {
                let n = (k + 1) % sut.len();
                let step = (sut.dx[n] - sut.dx[k])
                    .abs()
                    .max((sut.dy[n] - sut.dy[k]).abs());
                assert_eq!(step, 1, "gap in the circle of r = {r}");
            }
            // 90° rotation maps the circle onto itself.
            for k in 0..sut.len() {
                let (x, y) = (-sut.dy[k], sut.dx[k]);
                assert!((0..sut.len()).any(|m| sut.dx[m] == x && sut.dy[m] == y));
            }
        }
    }
}
