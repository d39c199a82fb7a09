//! The search for circle centres in a region: C over the region, the affinity matrices
//! A_r over Ξ_r for r⁻ ≤ r ≤ r⁺ (eq. 3), local maxima over α_min, non-maximum suppression.

use crate::affinity::{Evaluation, PlacedKernel, affinity_row};
use crate::image::GreyImage;
use crate::kernel::CircleKernel;
use crate::sobel::{Region, contrast_normalised_sobel};

/// An integer circle: a centre pixel, a radius and the affinity A_r there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Peak {
    pub x: usize,
    pub y: usize,
    pub radius: usize,
    pub score: f32,
}

/// The kernels K_r for r = 1..=max and the buffers of a search, allocated once for images
/// up to a size.
pub(crate) struct Searcher {
    kernels: Vec<CircleKernel>,
    cx: Vec<f32>,
    cy: Vec<f32>,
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

    /// Finds in `region` of `image` the centres whose best affinity over the radii
    /// `r_lo..=r_hi` is at least `alpha` and is a local maximum over its 8 neighbours, and
    /// leaves them in `peaks`, best first. Centres for radius r are those of Ξ_r of the region
    /// (eq. 3): at least r pixels inside it, so the circle lies in the region. `region` must
    /// lie inside the image, `r_hi` must not exceed [`Self::radius_max`].
    pub fn search(
        &mut self,
        evaluation: Evaluation,
        image: &GreyImage<'_>,
        region: Region,
        r_lo: usize,
        r_hi: usize,
        alpha: f32,
    ) {
        self.peaks.clear();
        let r_lo = r_lo.max(1);
        if r_lo > r_hi || 2 * r_lo + 1 > region.width.min(region.height) {
            return;
        }
        let r_hi = r_hi.min(self.kernels.len());
        let wide = evaluation != Evaluation::Portable;
        contrast_normalised_sobel(image, region, &mut self.cx, &mut self.cy, wide);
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
            let kernel = &self.kernels[r - 1];
            self.offsets.clear();
            self.offsets.extend(
                kernel
                    .dx
                    .iter()
                    .zip(&kernel.dy)
                    .map(|(&dx, &dy)| dy as isize * rw as isize + dx as isize),
            );
            let placed = PlacedKernel {
                offsets: &self.offsets,
                wx: &kernel.wx,
                wy: &kernel.wy,
                min_offset: self.offsets.iter().copied().min().unwrap_or(0),
                max_offset: self.offsets.iter().copied().max().unwrap_or(0),
            };
            let n = region.width - 2 * r;
            let row = &mut self.row[..n];
            for y in region.y0 + r..region.y0 + region.height - r {
                let base = (y - region.y0) * rw + r;
                affinity_row(evaluation, &self.cx, &self.cy, base, &placed, row);
                let start = (y - by0) * bw + (region.x0 + r - bx0);
                let best = &mut self.best[start..start + n];
                let best_radius = &mut self.best_radius[start..start + n];
                let r32 = r as u32;
                // Branch-free: a mask selects the radius, so the merge runs as vector code
                // on any x86-64.
                for ((b, br), &a) in best.iter_mut().zip(best_radius.iter_mut()).zip(row.iter()) {
                    let mask = u32::from(a > *b).wrapping_neg();
                    *br = (r32 & mask) | (*br & !mask);
                    *b = if a > *b { a } else { *b };
                }
            }
        }
        self.collect_peaks(bx0, by0, bw, bh, alpha);
    }

    fn collect_peaks(&mut self, bx0: usize, by0: usize, bw: usize, bh: usize, alpha: f32) {
        let best = &self.best[..bw * bh];
        for j in 0..bh {
            for i in 0..bw {
                let v = best[j * bw + i];
                if v < alpha || v <= 0.0 {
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
                if is_peak && self.peaks.len() < self.peaks.capacity() {
                    self.peaks.push(Peak {
                        x: bx0 + i,
                        y: by0 + j,
                        radius: self.best_radius[j * bw + i] as usize,
                        score: v,
                    });
                }
            }
        }
        // Best first; ties in scan order, so the result never depends on the sort.
        self.peaks.sort_unstable_by(|a, b| {
            b.score
                .total_cmp(&a.score)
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
        let region = Region {
            x0: 0,
            y0: 0,
            width: w,
            height: h,
        };
        sut.search(Evaluation::Portable, &image, region, 6, 12, 0.5);
        let best = sut.peaks[0];
        assert_eq!((best.x, best.y, best.radius), (27, 22, 9));
        // An aliased binary disc has staircase edges of purity |C| ≈ 0.8, so A ≈ 0.6; flat
        // areas score 0 and random directions about half of |C|².
        assert!(best.score > 0.55, "score of a clean disc: {}", best.score);
        let mut kept = Vec::new();
        suppress_non_maxima(&sut.peaks, 1.0, 5, &mut kept);
        assert_eq!(kept.len(), 1, "one disc, one candidate: {kept:?}");
    }

    #[test]
    fn flat_image_has_no_peak_and_tiny_regions_are_skipped() {
        let (w, h) = (40, 30);
        let pixels = vec![77u8; w * h];
        let image = GreyImage::new(&pixels, w, h, w).unwrap();
        let mut sut = Searcher::new(w, h, 10);
        let region = Region {
            x0: 0,
            y0: 0,
            width: w,
            height: h,
        };
        sut.search(Evaluation::Portable, &image, region, 3, 10, 0.1);
        assert!(sut.peaks.is_empty());
        let tiny = Region {
            x0: 5,
            y0: 5,
            width: 6,
            height: 6,
        };
        sut.search(Evaluation::Portable, &image, tiny, 3, 10, 0.0);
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
