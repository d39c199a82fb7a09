//! The search for circle centres in a region: C over the region, the circular responses over
//! Ξ_r for r⁻ ≤ r ≤ r⁺ (eq. 3), local maxima whose affinity A_r reaches α_min, non-maximum
//! suppression.
//!
//! Which radius a centre takes, and which centres are the best, is decided by the
//! radial-minus-tangential response S_r = 1/(4p)·Σₖ ((u_k·r_k)² − (u_k·t_k)²) = 2·A_r − M_r,
//! where t_k is the tangent and M_r the mean purity |C|² on the circle, rather than by A_r
//! itself. A smooth gradient field, such as the shading inside a ball lit from above, gives
//! every circle within it A_r ≈ ½·|C|² whatever its centre and radius, so the strongest A_r
//! is often a small circle inside the ball rather than its rim; such a field gives S_r ≈ 0,
//! and only a radial pattern gives S_r near 1. With the double-angle identity
//! (u·r)² − (u·t)² = (u_x² − u_y², 2·u_x·u_y)·(cos 2φ, sin 2φ), S_r is a plain correlation,
//! as cheap as eq. 5. The paper's A_r (eq. 1) is then evaluated at each local maximum and
//! thresholded by α_min, as in eq. 3.

use crate::affinity::{Evaluation, PlacedKernel, field_fixed, response_row};
use crate::image::GreyImage;
use crate::kernel::{CircleKernel, Sweep};
use crate::sobel::{Region, contrast_normalised_sobel};

/// An integer circle: a centre pixel, a radius, the affinity A_r there and the response S_r
/// that ranks it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Peak {
    pub x: usize,
    pub y: usize,
    pub radius: usize,
    pub score: f32,
    pub rank: f32,
}

/// What a local maximum must reach to become a peak.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Thresholds {
    /// α_min on the affinity A_r.
    pub alpha_min: f32,
    /// Least response S_r.
    pub response_min: f32,
}

/// The kernels K_r for r = 1..=max and the buffers of a search, allocated once for images
/// up to a size.
pub(crate) struct Searcher {
    kernels: Vec<CircleKernel>,
    cx: Vec<f32>,
    cy: Vec<f32>,
    /// The double-angle field of C, (C_X² − C_Y², 2·C_X·C_Y), in the sweep's fixed point.
    field: Vec<[i16; 2]>,
    /// Best response S_r of each centre over the radii.
    best: Vec<f32>,
    /// Radius of the best affinity, as u32 so the merge vectorises with `best`.
    best_radius: Vec<u32>,
    row: Vec<f32>,
    offsets: Vec<isize>,
    /// Local maxima of the last search, best first.
    pub peaks: Vec<Peak>,
}

impl Searcher {
    /// Allocates for images up to `max_width`×`max_height` and radii up to `radius_max`.
    pub fn new(max_width: usize, max_height: usize, radius_max: usize) -> Self {
        let kernels: Vec<CircleKernel> = (1..=radius_max).map(CircleKernel::new).collect();
        let longest = kernels.iter().map(CircleKernel::len).max().unwrap_or(0);
        let area = max_width * max_height;
        // Local maxima are at least two pixels apart in both directions.
        let max_peaks = max_width.div_ceil(2) * max_height.div_ceil(2);
        Self {
            kernels,
            cx: vec![0.0; area],
            cy: vec![0.0; area],
            field: vec![[0; 2]; area],
            best: vec![0.0; area],
            best_radius: vec![0; area],
            row: vec![0.0; max_width],
            offsets: Vec::with_capacity(longest),
            peaks: Vec::with_capacity(max_peaks),
        }
    }

    /// Largest radius with a kernel.
    pub fn radius_max(&self) -> usize {
        self.kernels.len()
    }

    /// Finds in `region` of `image` the centres whose best response S_r over the radii
    /// `r_lo..=r_hi` is a local maximum over its 8 neighbours and reaches `thresholds`, with
    /// the affinity A_r of that radius, and leaves them in `peaks`, best first. Centres for
    /// radius r are those of Ξ_r of the region (eq. 3): at least r pixels inside it, so the
    /// circle lies in the region. `sweep` picks the points S_r visits (see [`Sweep`]).
    /// `region` must lie inside the image, `r_hi` must not exceed [`Self::radius_max`].
    ///
    /// With a vector `evaluation` the whole search is compiled for AVX2, which must be present:
    /// for baseline x86-64 the field's conversion and the merge of each row into the best
    /// response took about a fifth of a whole-frame search.
    pub fn search(
        &mut self,
        evaluation: Evaluation,
        image: &GreyImage<'_>,
        region: Region,
        radii: (usize, usize),
        sweep: Sweep,
        thresholds: Thresholds,
    ) {
        #[cfg(target_arch = "x86_64")]
        if evaluation != Evaluation::Portable {
            assert!(std::arch::is_x86_feature_detected!("avx2"));
            // SAFETY: AVX2 is present (checked above).
            return unsafe {
                self.search_avx2(evaluation, image, region, radii, sweep, thresholds)
            };
        }
        self.search_body(evaluation, image, region, radii, sweep, thresholds);
    }

    /// [`Self::search`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn search_avx2(
        &mut self,
        evaluation: Evaluation,
        image: &GreyImage<'_>,
        region: Region,
        radii: (usize, usize),
        sweep: Sweep,
        thresholds: Thresholds,
    ) {
        self.search_body(evaluation, image, region, radii, sweep, thresholds);
    }

    #[inline(always)]
    fn search_body(
        &mut self,
        evaluation: Evaluation,
        image: &GreyImage<'_>,
        region: Region,
        (r_lo, r_hi): (usize, usize),
        sweep: Sweep,
        thresholds: Thresholds,
    ) {
        self.peaks.clear();
        let r_lo = r_lo.max(1);
        if r_lo > r_hi || 2 * r_lo + 1 > region.width.min(region.height) {
            return;
        }
        let r_hi = r_hi.min(self.kernels.len());
        let wide = evaluation != Evaluation::Portable;
        contrast_normalised_sobel(image, region, &mut self.cx, &mut self.cy, wide);
        let area = region.width * region.height;
        for ((u, &x), &y) in self.field[..area]
            .iter_mut()
            .zip(&self.cx[..area])
            .zip(&self.cy[..area])
        {
            *u = field_fixed(x * x - y * y, 2.0 * x * y);
        }
        // Centres of the smallest radius span the widest box.
        let (bx0, by0) = (region.x0 + r_lo, region.y0 + r_lo);
        let (bw, bh) = (region.width - 2 * r_lo, region.height - 2 * r_lo);
        self.best[..bw * bh].fill(0.0);
        self.best_radius[..bw * bh].fill(0);
        let rw = region.width;
        for r in r_lo..=r_hi {
            if 2 * r + 1 > region.width.min(region.height) {
                break;
            }
            let points = self.kernels[r - 1].sweep_points(sweep);
            self.offsets.clear();
            self.offsets.extend(
                points
                    .dx
                    .iter()
                    .zip(points.dy)
                    .map(|(&dx, &dy)| dy as isize * rw as isize + dx as isize),
            );
            let placed = PlacedKernel {
                offsets: &self.offsets,
                weights: points.w2,
                min_offset: self.offsets.iter().copied().min().unwrap_or(0),
                max_offset: self.offsets.iter().copied().max().unwrap_or(0),
            };
            let n = region.width - 2 * r;
            let row = &mut self.row[..n];
            for y in region.y0 + r..region.y0 + region.height - r {
                let base = (y - region.y0) * rw + r;
                response_row(evaluation, &self.field, base, &placed, row);
                let start = (y - by0) * bw + (region.x0 + r - bx0);
                let best = &mut self.best[start..start + n];
                let best_radius = &mut self.best_radius[start..start + n];
                let r32 = r as u32;
                // Branch-free: a mask selects the radius, so the merge runs as vector code.
                for ((b, br), &a) in best.iter_mut().zip(best_radius.iter_mut()).zip(row.iter()) {
                    let mask = u32::from(a > *b).wrapping_neg();
                    *br = (r32 & mask) | (*br & !mask);
                    *b = if a > *b { a } else { *b };
                }
            }
        }
        self.collect_peaks(region, r_lo, thresholds);
    }

    /// The affinity A_r of eq. 1 at the centre `(x, y)` of the region, from C.
    fn affinity(&self, region: Region, x: usize, y: usize, radius: usize) -> f32 {
        let kernel = &self.kernels[radius - 1];
        let rw = region.width;
        let (cx, cy) = (x - region.x0, y - region.y0);
        let mut sum = 0.0f32;
        for k in 0..kernel.len() {
            let i = (cy as isize + kernel.dy[k] as isize) as usize * rw
                + (cx as isize + kernel.dx[k] as isize) as usize;
            let q = self.cx[i] * kernel.wx[k] + self.cy[i] * kernel.wy[k];
            sum += q * q;
        }
        sum / kernel.len() as f32
    }

    fn collect_peaks(&mut self, region: Region, r_lo: usize, thresholds: Thresholds) {
        let (bx0, by0) = (region.x0 + r_lo, region.y0 + r_lo);
        let (bw, bh) = (region.width - 2 * r_lo, region.height - 2 * r_lo);
        let best = &self.best[..bw * bh];
        for j in 0..bh {
            for i in 0..bw {
                let v = best[j * bw + i];
                if v < thresholds.response_min || v <= 0.0 {
                    continue;
                }
                // Strictly above the neighbours scanned before, at least the ones after:
                // a plateau yields exactly one peak.
                let mut is_peak = true;
                'n: for dj in -1i64..=1 {
                    for di in -1i64..=1 {
                        if di == 0 && dj == 0 {
                            continue;
                        }
                        let (ni, nj) = (i as i64 + di, j as i64 + dj);
                        if ni < 0 || nj < 0 || ni >= bw as i64 || nj >= bh as i64 {
                            continue;
                        }
                        let u = best[nj as usize * bw + ni as usize];
                        let before = dj < 0 || (dj == 0 && di < 0);
                        if (before && u >= v) || (!before && u > v) {
                            is_peak = false;
                            break 'n;
                        }
                    }
                }
                if !is_peak || self.peaks.len() >= self.peaks.capacity() {
                    continue;
                }
                let (x, y) = (bx0 + i, by0 + j);
                let radius = self.best_radius[j * bw + i] as usize;
                let score = self.affinity(region, x, y, radius);
                if score >= thresholds.alpha_min {
                    self.peaks.push(Peak {
                        x,
                        y,
                        radius,
                        score,
                        rank: v,
                    });
                }
            }
        }
        // Best first; ties in scan order, so the result never depends on the sort.
        self.peaks.sort_unstable_by(|a, b| {
            b.rank
                .total_cmp(&a.rank)
                .then(a.y.cmp(&b.y))
                .then(a.x.cmp(&b.x))
        });
    }
}

/// Appends to `out` (up to `max` entries) the peaks of `sorted` (best first) that lie farther
/// than `factor` times the smaller radius from every peak already kept, or whose radius
/// differs from it by more than that distance.
///
/// A near-duplicate of a kept circle (a centre a pixel or two off, a radius a pixel or two
/// off) is suppressed; a circle of clearly different radius around about the same centre is
/// not: the shading inside a sphere lit from above forms a smaller, often stronger, radial
/// pattern than its rim, and must not hide the rim from the verification that tells them
/// apart.
pub(crate) fn suppress_non_maxima(sorted: &[Peak], factor: f64, max: usize, out: &mut Vec<Peak>) {
    for p in sorted {
        if out.len() >= max {
            break;
        }
        let clear = out.iter().all(|q| {
            let d = (p.x as f64 - q.x as f64).hypot(p.y as f64 - q.y as f64);
            let dr = (p.radius as f64 - q.radius as f64).abs();
            d > factor * p.radius.min(q.radius) as f64 || dr > d.max(1.0) + 1.0
        });
        if clear {
            out.push(*p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The whole of a `w`×`h` image.
    fn whole(w: usize, h: usize) -> Region {
        Region {
            x0: 0,
            y0: 0,
            width: w,
            height: h,
        }
    }

    /// Thresholds a clean binary disc clears.
    const DISC_THRESHOLDS: Thresholds = Thresholds {
        alpha_min: 0.5,
        response_min: 0.3,
    };

    /// A sharp disc of radius 9 centred on a pixel, drawn by exact point-in-circle tests.
    fn disc_image(w: usize, h: usize, xc: usize, yc: usize, r: f64) -> Vec<u8> {
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64 - xc as f64, (i / w) as f64 - yc as f64);
                if x.hypot(y) <= r { 200 } else { 40 }
            })
            .collect()
    }

    #[test]
    fn finds_one_peak_at_the_disc_centre_with_its_radius() {
        let (w, h) = (60, 50);
        let pixels = disc_image(w, h, 27, 22, 9.0);
        let image = GreyImage::new(&pixels, w, h, w).unwrap();
        let mut sut = Searcher::new(w, h, 14);
        let region = whole(w, h);
        sut.search(
            Evaluation::Portable,
            &image,
            region,
            (6, 12),
            Sweep::Every,
            DISC_THRESHOLDS,
        );
        let best = sut.peaks[0];
        assert_eq!((best.x, best.y, best.radius), (27, 22, 9));
        // An aliased binary disc has staircase edges of purity |C| ≈ 0.8, so A ≈ 0.6; flat
        // areas score 0 and random directions about half of |C|².
        assert!(best.score > 0.55, "score of a clean disc: {}", best.score);
        let mut kept = Vec::new();
        suppress_non_maxima(&sut.peaks, 1.0, 5, &mut kept);
        assert_eq!(kept.len(), 1, "one disc, one candidate: {kept:?}");
    }

    /// A sparse sweep ranks a large disc's centre and radius first too, with the affinity of
    /// the whole circle: the one it reports is the full sweep's, bit for bit.
    #[test]
    fn a_sparse_sweep_finds_a_large_disc_with_the_whole_circles_affinity() {
        let (w, h) = (90, 80);
        let pixels = disc_image(w, h, 41, 38, 19.0);
        let image = GreyImage::new(&pixels, w, h, w).unwrap();
        let mut sut = Searcher::new(w, h, 24);
        let region = whole(w, h);
        let mut best = |sweep: Sweep| {
            sut.search(
                Evaluation::Portable,
                &image,
                region,
                (14, 24),
                sweep,
                DISC_THRESHOLDS,
            );
            sut.peaks[0]
        };
        let (every, sparse) = (best(Sweep::Every), best(Sweep::Sparse));
        assert_eq!((sparse.x, sparse.y, sparse.radius), (41, 38, 19));
        assert_eq!((every.x, every.y, every.radius), (41, 38, 19));
        assert_eq!(sparse.score.to_bits(), every.score.to_bits());
        assert!(
            sparse.rank > 0.5 && sparse.rank != every.rank,
            "{sparse:?} {every:?}"
        );
    }

    /// A ball lit from above: bright at the top, shaded down to the background's grey at the
    /// bottom, so the lower rim has no edge at all. Its smooth shading gives every circle
    /// inside it an affinity near ½, as high as the half-visible rim's; the response still
    /// puts the best peak on the ball's centre with its radius.
    #[test]
    fn a_shaded_balls_rim_outranks_the_circles_inside_its_shading() {
        let (w, h) = (90usize, 90usize);
        let (xc, yc, r) = (44.0f64, 46.0f64, 18.0f64);
        let pixels: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64 - xc, (i / w) as f64 - yc);
                if x.hypot(y) <= r {
                    // 200 at the top down to the background's 80 at the bottom.
                    (80.0 + 120.0 * (r - y) / (2.0 * r)) as u8
                } else {
                    80
                }
            })
            .collect();
        let image = GreyImage::new(&pixels, w, h, w).unwrap();
        let mut sut = Searcher::new(w, h, 24);
        let region = whole(w, h);
        let thresholds = Thresholds {
            alpha_min: 0.3,
            response_min: 0.2,
        };
        sut.search(
            Evaluation::Portable,
            &image,
            region,
            (6, 22),
            Sweep::Every,
            thresholds,
        );
        let best = sut.peaks[0];
        assert!(
            (best.x as f64 - xc).abs() <= 1.0
                && (best.y as f64 - yc).abs() <= 2.0
                && (best.radius as f64 - r).abs() <= 1.0,
            "best peak {best:?}"
        );
    }

    #[test]
    fn flat_image_has_no_peak_and_tiny_regions_are_skipped() {
        let (w, h) = (40, 30);
        let pixels = vec![77u8; w * h];
        let image = GreyImage::new(&pixels, w, h, w).unwrap();
        let mut sut = Searcher::new(w, h, 10);
        let region = whole(w, h);
        let low = Thresholds {
            alpha_min: 0.1,
            response_min: 0.01,
        };
        sut.search(
            Evaluation::Portable,
            &image,
            region,
            (3, 10),
            Sweep::Every,
            low,
        );
        assert!(sut.peaks.is_empty());
        let tiny = Region {
            x0: 5,
            y0: 5,
            width: 6,
            height: 6,
        };
        let none = Thresholds {
            alpha_min: 0.0,
            response_min: 0.0,
        };
        sut.search(
            Evaluation::Portable,
            &image,
            tiny,
            (3, 10),
            Sweep::Every,
            none,
        );
        assert!(sut.peaks.is_empty());
    }

    /// The stronger inner pattern of a shaded sphere (radius 8) must not hide its rim
    /// (radius 17, two pixels off), while the inner pattern's own near-duplicate (radius 9,
    /// one pixel off) goes.
    #[test]
    fn suppression_keeps_a_larger_concentric_circle_and_drops_near_duplicates() {
        let p = |x, y, radius, score| Peak {
            x,
            y,
            radius,
            score,
            rank: score,
        };
        let sorted = [p(50, 50, 8, 0.9), p(51, 50, 9, 0.85), p(52, 50, 17, 0.7)];
        let mut out = Vec::new();
        suppress_non_maxima(&sorted, 1.0, 3, &mut out);
        assert_eq!(out, vec![sorted[0], sorted[2]]);
    }

    #[test]
    fn suppression_keeps_distant_circles_best_first() {
        let p = |x, y, score| Peak {
            x,
            y,
            radius: 10,
            score,
            rank: score,
        };
        let sorted = [
            p(50, 50, 0.9),
            p(55, 52, 0.8),
            p(80, 50, 0.7),
            p(10, 10, 0.6),
        ];
        let mut out = Vec::new();
        suppress_non_maxima(&sorted, 1.0, 2, &mut out);
        assert_eq!(out, vec![sorted[0], sorted[2]]);
    }
}
