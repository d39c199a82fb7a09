//! The contrast-normalised Sobel filter, eq. 2 of the paper.

use crate::image::GreyImage;

/// ε of eq. 2: the discretisation unit of pixel intensity, which keeps the denominator away
/// from zero in constant areas.
pub const EPSILON: f32 = 1.0;

/// A rectangle of pixels: columns `x0..x0 + width`, rows `y0..y0 + height`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Region {
    /// First column.
    pub x0: usize,
    /// First row.
    pub y0: usize,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

/// Evaluates the two channels of the contrast-normalised Sobel filter (eq. 2)
///
/// C = √2 · [Sₓ∗I, S_y∗I]ᵀ / √(16·B∗I² − (B∗I)² + ε²),  B = [1 2 1; 2 4 2; 1 2 1],
///
/// over `region` of `image`, writing `C_X` to `cx` and `C_Y` to `cy` row by row with a row
/// pitch of `region.width`. |C| is the purity of the gradient, not its strength: a clean step
/// edge gives |C| = 1 whatever its contrast. Pixels on the border of the image, where the
/// 3×3 filters do not fit, get C = 0. |C|² < 2 everywhere: by Cauchy–Schwarz with B's
/// weights, (Sₓ∗I)² ≤ 8·16·Var_B = (16·B∗I² − (B∗I)²)/2, the same for S_y, so
/// |C|² ≤ 2·(16·B∗I² − (B∗I)²)/(16·B∗I² − (B∗I)² + ε²). The sums are exact in integers and the scaling is
/// correctly rounded `f32`, so every instruction set gives bit-identical results; with
/// `wide` the loop is compiled for AVX2, which must be present.
pub(crate) fn contrast_normalised_sobel(
    image: &GreyImage<'_>,
    region: Region,
    cx: &mut [f32],
    cy: &mut [f32],
    wide: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if wide {
        assert!(std::arch::is_x86_feature_detected!("avx2"));
        // SAFETY: AVX2 is present (checked above).
        unsafe { sobel_avx2(image, region, cx, cy) };
        return;
    }
    let _ = wide;
    sobel_body(image, region, cx, cy);
}

/// The same loop, vectorised by the compiler for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sobel_avx2(image: &GreyImage<'_>, region: Region, cx: &mut [f32], cy: &mut [f32]) {
    sobel_body(image, region, cx, cy);
}

#[inline(always)]
fn sobel_body(image: &GreyImage<'_>, region: Region, cx: &mut [f32], cy: &mut [f32]) {
    let (w, h) = (image.width(), image.height());
    let rw = region.width;
    let eps2 = (EPSILON * EPSILON) as i32;
    for j in 0..region.height {
        let y = region.y0 + j;
        let out_x = &mut cx[j * rw..(j + 1) * rw];
        let out_y = &mut cy[j * rw..(j + 1) * rw];
        if y == 0 || y + 1 >= h {
            out_x.fill(0.0);
            out_y.fill(0.0);
            continue;
        }
        // Interior columns of the image inside the region.
        let xs = region.x0.max(1);
        let xe = (region.x0 + rw).min(w - 1);
        let lead = xs - region.x0;
        out_x[..lead].fill(0.0);
        out_y[..lead].fill(0.0);
        let n = xe.saturating_sub(xs);
        out_x[lead + n..].fill(0.0);
        out_y[lead + n..].fill(0.0);
        if n == 0 {
            continue;
        }
        let (a, b, c) = (image.row(y - 1), image.row(y), image.row(y + 1));
        // Slices of equal length let the compiler drop bounds checks and vectorise.
        let (a0, a1, a2) = (&a[xs - 1..xe - 1], &a[xs..xe], &a[xs + 1..xe + 1]);
        let (b0, b1, b2) = (&b[xs - 1..xe - 1], &b[xs..xe], &b[xs + 1..xe + 1]);
        let (c0, c1, c2) = (&c[xs - 1..xe - 1], &c[xs..xe], &c[xs + 1..xe + 1]);
        let ox = &mut out_x[lead..lead + n];
        let oy = &mut out_y[lead..lead + n];
        for i in 0..n {
            let (pa0, pa1, pa2) = (i32::from(a0[i]), i32::from(a1[i]), i32::from(a2[i]));
            let (pb0, pb1, pb2) = (i32::from(b0[i]), i32::from(b1[i]), i32::from(b2[i]));
            let (pc0, pc1, pc2) = (i32::from(c0[i]), i32::from(c1[i]), i32::from(c2[i]));
            let gx = (pa2 + 2 * pb2 + pc2) - (pa0 + 2 * pb0 + pc0);
            let top = pa0 + 2 * pa1 + pa2;
            let mid = pb0 + 2 * pb1 + pb2;
            let bottom = pc0 + 2 * pc1 + pc2;
            let gy = bottom - top;
            let s1 = top + 2 * mid + bottom;
            let top2 = pa0 * pa0 + 2 * pa1 * pa1 + pa2 * pa2;
            let mid2 = pb0 * pb0 + 2 * pb1 * pb1 + pb2 * pb2;
            let bottom2 = pc0 * pc0 + 2 * pc1 * pc1 + pc2 * pc2;
            let s2 = top2 + 2 * mid2 + bottom2;
            // 16·s2 − s1² is 16² times the weighted variance of the 3×3 patch: ≥ 0, and
            // below 2²⁴, so exact in f32.
            let den2 = (16 * s2 - s1 * s1 + eps2) as f32;
            let scale = std::f32::consts::SQRT_2 / den2.sqrt();
            ox[i] = gx as f32 * scale;
            oy[i] = gy as f32 * scale;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Eq. 2 written out literally in f64 with explicit 3×3 convolutions.
    fn eq2_reference(pixels: &[u8], w: usize, x: usize, y: usize) -> (f64, f64) {
        let i = |dx: i64, dy: i64| {
            f64::from(pixels[(y as i64 + dy) as usize * w + (x as i64 + dx) as usize])
        };
        let sx = [[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]];
        let sy = [[-1.0, -2.0, -1.0], [0.0, 0.0, 0.0], [1.0, 2.0, 1.0]];
        let b = [[1.0, 2.0, 1.0], [2.0, 4.0, 2.0], [1.0, 2.0, 1.0]];
        let (mut gx, mut gy, mut s1, mut s2) = (0.0, 0.0, 0.0, 0.0);
        for r in 0..3 {
            for c in 0..3 {
                let v = i(c as i64 - 1, r as i64 - 1);
                gx += sx[r][c] * v;
                gy += sy[r][c] * v;
                s1 += b[r][c] * v;
                s2 += b[r][c] * v * v;
            }
        }
        let den = (16.0 * s2 - s1 * s1 + 1.0).sqrt();
        (2f64.sqrt() * gx / den, 2f64.sqrt() * gy / den)
    }

    #[test]
    fn matches_literal_eq2_on_random_pixels_and_zeroes_the_border() {
        let (w, h) = (23, 17);
        // A fixed pseudo-random pattern (xorshift) covering the full 0–255 range.
        let mut s = 0x9e37_79b9_u32;
        let pixels: Vec<u8> = (0..w * h)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                (s >> 24) as u8
            })
            .collect();
        let image = GreyImage::new(&pixels, w, h, w).unwrap();
        let region = Region {
            x0: 0,
            y0: 0,
            width: w,
            height: h,
        };
        let mut cx = vec![9.0; w * h];
        let mut cy = vec![9.0; w * h];
        contrast_normalised_sobel(&image, region, &mut cx, &mut cy, false);
        for y in 0..h {
            for x in 0..w {
                let (gx, gy) = (cx[y * w + x], cy[y * w + x]);
                if x == 0 || y == 0 || x == w - 1 || y == h - 1 {
                    assert_eq!((gx, gy), (0.0, 0.0));
                } else {
                    let (rx, ry) = eq2_reference(&pixels, w, x, y);
                    assert!((f64::from(gx) - rx).abs() < 1e-6, "C_X at ({x}, {y})");
                    assert!((f64::from(gy) - ry).abs() < 1e-6, "C_Y at ({x}, {y})");
                    assert!(rx.hypot(ry) <= 1.0 + 1e-9, "|C| ≤ 1 at ({x}, {y})");
                }
            }
        }
        // The AVX2 build of the loop gives the very same bits.
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            let (mut wx, mut wy) = (vec![0.0; w * h], vec![0.0; w * h]);
            contrast_normalised_sobel(&image, region, &mut wx, &mut wy, true);
            assert!(wx.iter().zip(&cx).all(|(a, b)| a.to_bits() == b.to_bits()));
            assert!(wy.iter().zip(&cy).all(|(a, b)| a.to_bits() == b.to_bits()));
        }
        // A sub-region gives the same values as the whole image.
        let sub = Region {
            x0: 4,
            y0: 3,
            width: 9,
            height: 7,
        };
        let mut sx = vec![0.0; 63];
        let mut sy = vec![0.0; 63];
        contrast_normalised_sobel(&image, sub, &mut sx, &mut sy, false);
        for j in 0..7 {
            for i in 0..9 {
                assert_eq!(sx[j * 9 + i], cx[(j + 3) * w + i + 4]);
                assert_eq!(sy[j * 9 + i], cy[(j + 3) * w + i + 4]);
            }
        }
    }

    /// The bound the response sweep's fixed point rests on (`affinity`), over random patches
    /// and over every two-level one.
    #[test]
    fn purity_stays_below_root_two() {
        let (w, h) = (3, 3);
        let region = Region {
            x0: 0,
            y0: 0,
            width: w,
            height: h,
        };
        let mut s = 0x2545_f491_u32;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            s
        };
        let mut largest = 0.0f32;
        for k in 0..200_000 {
            let pixels: Vec<u8> = if k < 512 {
                (0..9)
                    .map(|i| if k >> i & 1 == 1 { 255 } else { 0 })
                    .collect()
            } else {
                (0..9).map(|_| next() as u8).collect()
            };
            let image = GreyImage::new(&pixels, w, h, w).unwrap();
            let (mut cx, mut cy) = (vec![0.0; 9], vec![0.0; 9]);
            contrast_normalised_sobel(&image, region, &mut cx, &mut cy, false);
            largest = largest.max(cx[4] * cx[4] + cy[4] * cy[4]);
        }
        assert!(largest < 2.0, "|C|² reached {largest}");
        // The two-level patches reach about 0.98: the strongest purities were seen.
        assert!(largest > 0.95, "|C|² at most {largest}");
    }

    #[test]
    fn step_edge_purity_does_not_depend_on_its_contrast() {
        let (w, h) = (6, 5);
        for (dark, bright) in [(10u8, 20u8), (0, 255), (100, 101)] {
            let pixels: Vec<u8> = (0..w * h)
                .map(|i| if i % w >= 3 { bright } else { dark })
                .collect();
            let image = GreyImage::new(&pixels, w, h, w).unwrap();
            let region = Region {
                x0: 0,
                y0: 0,
                width: w,
                height: h,
            };
            let (mut cx, mut cy) = (vec![0.0; w * h], vec![0.0; w * h]);
            contrast_normalised_sobel(&image, region, &mut cx, &mut cy, false);
            // On the edge columns 2 and 3 the gradient points along +x.
            let d = f32::from(bright - dark);
            // A pixel-aligned step (middle column equal to one side): 16·s2 − s1² = 48·d², so
            // |C| = √2·4d / √(48d² + ε²) ≈ 0.816 for any contrast d ≫ ε.
            let expect = (2f32.sqrt() * 4.0 * d) / (48.0 * d * d + 1.0).sqrt();
            assert!((cx[2 * w + 2] - expect).abs() < 1e-6);
            assert!((cx[2 * w + 3] - expect).abs() < 1e-6);
            assert_eq!(cy[2 * w + 2], 0.0);
            // Flat areas give no gradient at all.
            assert_eq!(cx[2 * w + 1], 0.0);
        }
    }
}
