//! Evaluation of the circular response along a row of centres (eq. 5–6), portable, AVX2 and
//! AVX-512.

use serde::Deserialize;
use thiserror::Error;

/// How the inner sums of eq. 5 are evaluated. [`Evaluation::Portable`],
/// [`Evaluation::Avx2`] and [`Evaluation::Avx512`] perform the same `f32` multiplications and
/// additions in the same order for each centre, so they give bit-identical responses;
/// [`Evaluation::Avx2Fma`] and [`Evaluation::Avx512Fma`] fuse them, which rounds less often
/// and so can differ from the others in the last bits, but not from each other.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Evaluation {
    /// Plain Rust over row slices, which the compiler vectorises for the baseline target.
    Portable,
    /// Explicit 256-bit AVX2 intrinsics, 32 centres per pass over the kernel, without fused
    /// multiply–add: bit-identical to the portable path.
    Avx2,
    /// As `Avx2` with fused multiply–add (u·w = u_y·w_y + u_x·w_x in one rounding), equal
    /// to the unfused paths to within float rounding.
    Avx2Fma,
    /// 512-bit AVX-512F intrinsics, 64 centres per pass, without fused multiply–add:
    /// bit-identical to the portable path.
    Avx512,
    /// As `Avx512` with fused multiply–add: bit-identical to `Avx2Fma`, and the path chosen
    /// where the processor has AVX-512F.
    Avx512Fma,
}

/// Why an [`Evaluation`] cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum EvaluationError {
    /// The processor running this program lacks the instructions the path needs.
    #[error("the {0:?} evaluation path needs instructions this processor does not have")]
    Unsupported(Evaluation),
}

impl Evaluation {
    /// The fastest path this processor supports, detected at run time.
    pub fn fastest_available() -> Self {
        [Self::Avx512Fma, Self::Avx2Fma, Self::Avx2]
            .into_iter()
            .find(|e| e.is_available())
            .unwrap_or(Self::Portable)
    }

    /// Whether this processor can run the path.
    pub fn is_available(self) -> bool {
        match self {
            Self::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Self::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            Self::Avx2Fma => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            // AVX-512F has the fused multiply–add of its own registers.
            #[cfg(target_arch = "x86_64")]
            Self::Avx512 | Self::Avx512Fma => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            Self::Avx2 | Self::Avx2Fma | Self::Avx512 | Self::Avx512Fma => false,
        }
    }

    /// `self` if it is available, else [`EvaluationError::Unsupported`].
    pub fn checked(self) -> Result<Self, EvaluationError> {
        if self.is_available() {
            Ok(self)
        } else {
            Err(EvaluationError::Unsupported(self))
        }
    }
}

/// A kernel laid out for one pair of channel buffers: the linear offsets of its points for
/// the buffers' row pitch, with the weight vector of each point.
pub(crate) struct PlacedKernel<'a> {
    pub offsets: &'a [isize],
    pub wx: &'a [f32],
    pub wy: &'a [f32],
    pub min_offset: isize,
    pub max_offset: isize,
}

/// Writes into `out[i]` the mean over the kernel's points
///
/// R = 1/(4p) · Σₖ (u_kx·w_kx + u_ky·w_ky)
///
/// of the centre at linear index `base + i` of the channel buffers `ux`, `uy`, where u_k is
/// the field at that centre plus the k-th offset of `kernel` and w_k its weight vector. This
/// is eq. 5–6's row-parallel sum over the 4p kernel points with the square moved into the
/// channels: fed the double-angle field of C and the double-angle radial directions, R is
/// the radial-minus-tangential response S_r = 2·A_r − M_r (see `search`).
/// `evaluation` must be available (see [`Evaluation::checked`]).
pub(crate) fn response_row(
    evaluation: Evaluation,
    ux: &[f32],
    uy: &[f32],
    base: usize,
    kernel: &PlacedKernel<'_>,
    out: &mut [f32],
) {
    let n = kernel.offsets.len();
    assert!(n > 0 && kernel.wx.len() == n && kernel.wy.len() == n);
    // Every load below stays inside both buffers; the vector paths rely on this check.
    let lo = base as isize + kernel.min_offset;
    let hi = base as isize + kernel.max_offset + out.len() as isize;
    assert!(lo >= 0 && hi as usize <= ux.len() && hi as usize <= uy.len());
    assert!(evaluation.is_available());
    match evaluation {
        Evaluation::Portable => row_portable(ux, uy, base, kernel, out),
        // SAFETY (all four): the instructions are present (checked above) and all loads are
        // in bounds (checked above: every offset lies in [min_offset, max_offset]).
        #[cfg(target_arch = "x86_64")]
        Evaluation::Avx2 => unsafe { avx2::row(ux, uy, base, kernel, out) },
        #[cfg(target_arch = "x86_64")]
        Evaluation::Avx2Fma => unsafe { avx2::row_fma(ux, uy, base, kernel, out) },
        #[cfg(target_arch = "x86_64")]
        Evaluation::Avx512 => unsafe { avx512::row(ux, uy, base, kernel, out) },
        #[cfg(target_arch = "x86_64")]
        Evaluation::Avx512Fma => unsafe { avx512::row_fma(ux, uy, base, kernel, out) },
        #[cfg(not(target_arch = "x86_64"))]
        Evaluation::Avx2 | Evaluation::Avx2Fma | Evaluation::Avx512 | Evaluation::Avx512Fma => {
            row_portable(ux, uy, base, kernel, out)
        }
    }
}

fn row_portable(ux: &[f32], uy: &[f32], base: usize, kernel: &PlacedKernel<'_>, out: &mut [f32]) {
    // Centres in blocks that stay in L1 while the kernel is swept over them.
    const BLOCK: usize = 64;
    let inv_n = 1.0 / kernel.offsets.len() as f32;
    for (b, acc) in out.chunks_mut(BLOCK).enumerate() {
        acc.fill(0.0);
        let len = acc.len();
        let start = base + b * BLOCK;
        for ((&off, &a), &c) in kernel.offsets.iter().zip(kernel.wx).zip(kernel.wy) {
            let s = (start as isize + off) as usize;
            let vx = &ux[s..s + len];
            let vy = &uy[s..s + len];
            for i in 0..len {
                acc[i] += vx[i] * a + vy[i] * c;
            }
        }
        for v in acc.iter_mut() {
            *v *= inv_n;
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::PlacedKernel;
    use std::arch::x86_64::*;

    /// acc + u·w: as the portable path (the dot rounded, then added), or with the dot fused,
    /// which keeps the chain through `acc` one addition long.
    #[inline(always)]
    unsafe fn accumulate<const FUSED: bool>(
        acc: __m256,
        ux: __m256,
        wx: __m256,
        uy: __m256,
        wy: __m256,
    ) -> __m256 {
        // SAFETY: the callers enable AVX2, and FMA when FUSED.
        unsafe {
            let dot = if FUSED {
                _mm256_fmadd_ps(uy, wy, _mm256_mul_ps(ux, wx))
            } else {
                _mm256_add_ps(_mm256_mul_ps(ux, wx), _mm256_mul_ps(uy, wy))
            };
            _mm256_add_ps(acc, dot)
        }
    }

    /// The row with AVX2, bit-identical to the portable path.
    ///
    /// SAFETY: AVX2 must be present, and `base + i + offset` must index both buffers for
    /// every `i < out.len()` and every offset of the kernel.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn row(
        ux: &[f32],
        uy: &[f32],
        base: usize,
        kernel: &PlacedKernel<'_>,
        out: &mut [f32],
    ) {
        // SAFETY: the caller's contract.
        unsafe { body::<false>(ux, uy, base, kernel, out) }
    }

    /// The row with AVX2 and fused multiply–add.
    ///
    /// SAFETY: AVX2 and FMA must be present; the bounds as for [`row`].
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn row_fma(
        ux: &[f32],
        uy: &[f32],
        base: usize,
        kernel: &PlacedKernel<'_>,
        out: &mut [f32],
    ) {
        // SAFETY: the caller's contract.
        unsafe { body::<true>(ux, uy, base, kernel, out) }
    }

    #[inline(always)]
    unsafe fn body<const FUSED: bool>(
        ux: &[f32],
        uy: &[f32],
        base: usize,
        kernel: &PlacedKernel<'_>,
        out: &mut [f32],
    ) {
        let n = out.len();
        let inv_n = 1.0 / kernel.offsets.len() as f32;
        let (px, py) = (ux.as_ptr(), uy.as_ptr());
        let o = out.as_mut_ptr();
        let points = || kernel.offsets.iter().zip(kernel.wx).zip(kernel.wy);
        let mut i = 0;
        // SAFETY (whole block): the caller guarantees that base + i + offset stays within
        // both buffers for every i < n and every offset of the kernel.
        unsafe {
            let inv = _mm256_set1_ps(inv_n);
            // Four registers of 8 centres at a time (eq. 6, with the partial sums z_i
            // spread over lanes): R += u·w.
            while i + 32 <= n {
                let mut acc = [_mm256_setzero_ps(); 4];
                for ((&off, &wx), &wy) in points() {
                    let s = ((base + i) as isize + off) as usize;
                    let (bx, by) = (_mm256_set1_ps(wx), _mm256_set1_ps(wy));
                    for (k, a) in acc.iter_mut().enumerate() {
                        let vx = _mm256_loadu_ps(px.add(s + 8 * k));
                        let vy = _mm256_loadu_ps(py.add(s + 8 * k));
                        *a = accumulate::<FUSED>(*a, vx, bx, vy, by);
                    }
                }
                for (k, a) in acc.iter().enumerate() {
                    _mm256_storeu_ps(o.add(i + 8 * k), _mm256_mul_ps(*a, inv));
                }
                i += 32;
            }
            // The rest in registers of 8; a last partial register is moved back to overlap
            // the previous one, recomputing some centres to identical values.
            while i < n && n >= 8 {
                let at = i.min(n - 8);
                let mut a = _mm256_setzero_ps();
                for ((&off, &wx), &wy) in points() {
                    let s = ((base + at) as isize + off) as usize;
                    let vx = _mm256_loadu_ps(px.add(s));
                    let vy = _mm256_loadu_ps(py.add(s));
                    a = accumulate::<FUSED>(a, vx, _mm256_set1_ps(wx), vy, _mm256_set1_ps(wy));
                }
                _mm256_storeu_ps(o.add(at), _mm256_mul_ps(a, inv));
                i = at + 8;
            }
        }
        // Rows shorter than a register, with the same scalar operations in the same order.
        while i < n {
            let mut acc = 0.0f32;
            for ((&off, &wx), &wy) in points() {
                let s = ((base + i) as isize + off) as usize;
                acc += if FUSED {
                    uy[s].mul_add(wy, ux[s] * wx)
                } else {
                    ux[s] * wx + uy[s] * wy
                };
            }
            out[i] = acc * inv_n;
            i += 1;
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::PlacedKernel;
    use std::arch::x86_64::*;

    /// acc + u·w, as the AVX2 path's, on 16 lanes.
    #[inline(always)]
    unsafe fn accumulate<const FUSED: bool>(
        acc: __m512,
        ux: __m512,
        wx: __m512,
        uy: __m512,
        wy: __m512,
    ) -> __m512 {
        // SAFETY: the callers enable AVX-512F.
        unsafe {
            let dot = if FUSED {
                _mm512_fmadd_ps(uy, wy, _mm512_mul_ps(ux, wx))
            } else {
                _mm512_add_ps(_mm512_mul_ps(ux, wx), _mm512_mul_ps(uy, wy))
            };
            _mm512_add_ps(acc, dot)
        }
    }

    /// The row with AVX-512F, bit-identical to the portable path.
    ///
    /// SAFETY: AVX-512F must be present, and `base + i + offset` must index both buffers for
    /// every `i < out.len()` and every offset of the kernel.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn row(
        ux: &[f32],
        uy: &[f32],
        base: usize,
        kernel: &PlacedKernel<'_>,
        out: &mut [f32],
    ) {
        // SAFETY: the caller's contract.
        unsafe { body::<false>(ux, uy, base, kernel, out) }
    }

    /// The row with AVX-512F and fused multiply–add, bit-identical to the fused AVX2 path.
    ///
    /// SAFETY: as for [`row`].
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn row_fma(
        ux: &[f32],
        uy: &[f32],
        base: usize,
        kernel: &PlacedKernel<'_>,
        out: &mut [f32],
    ) {
        // SAFETY: the caller's contract.
        unsafe { body::<true>(ux, uy, base, kernel, out) }
    }

    #[inline(always)]
    unsafe fn body<const FUSED: bool>(
        ux: &[f32],
        uy: &[f32],
        base: usize,
        kernel: &PlacedKernel<'_>,
        out: &mut [f32],
    ) {
        let n = out.len();
        let inv_n = 1.0 / kernel.offsets.len() as f32;
        let (px, py) = (ux.as_ptr(), uy.as_ptr());
        let o = out.as_mut_ptr();
        let points = || kernel.offsets.iter().zip(kernel.wx).zip(kernel.wy);
        let mut i = 0;
        // SAFETY (whole block): the caller guarantees that base + i + offset stays within
        // both buffers for every i < n and every offset of the kernel; the masked loads and
        // stores of the last pass touch no lane at or beyond n.
        unsafe {
            let inv = _mm512_set1_ps(inv_n);
            // Four registers of 16 centres at a time.
            while i + 64 <= n {
                let mut acc = [_mm512_setzero_ps(); 4];
                for ((&off, &wx), &wy) in points() {
                    let s = ((base + i) as isize + off) as usize;
                    let (bx, by) = (_mm512_set1_ps(wx), _mm512_set1_ps(wy));
                    for (k, a) in acc.iter_mut().enumerate() {
                        let vx = _mm512_loadu_ps(px.add(s + 16 * k));
                        let vy = _mm512_loadu_ps(py.add(s + 16 * k));
                        *a = accumulate::<FUSED>(*a, vx, bx, vy, by);
                    }
                }
                for (k, a) in acc.iter().enumerate() {
                    _mm512_storeu_ps(o.add(i + 16 * k), _mm512_mul_ps(*a, inv));
                }
                i += 64;
            }
            // The rest in registers of 16, the last one masked to the centres left.
            while i < n {
                let lanes = (n - i).min(16);
                let mask: __mmask16 = if lanes == 16 { !0 } else { (1 << lanes) - 1 };
                let mut a = _mm512_setzero_ps();
                for ((&off, &wx), &wy) in points() {
                    let s = ((base + i) as isize + off) as usize;
                    let vx = _mm512_maskz_loadu_ps(mask, px.add(s));
                    let vy = _mm512_maskz_loadu_ps(mask, py.add(s));
                    a = accumulate::<FUSED>(a, vx, _mm512_set1_ps(wx), vy, _mm512_set1_ps(wy));
                }
                _mm512_mask_storeu_ps(o.add(i), mask, _mm512_mul_ps(a, inv));
                i += lanes;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::CircleKernel;

    fn placed(kernel: &CircleKernel, stride: usize) -> (Vec<isize>, isize, isize) {
        let offsets: Vec<isize> = kernel
            .dx
            .iter()
            .zip(&kernel.dy)
            .map(|(&dx, &dy)| dy as isize * stride as isize + dx as isize)
            .collect();
        let (lo, hi) = (
            *offsets.iter().min().unwrap(),
            *offsets.iter().max().unwrap(),
        );
        (offsets, lo, hi)
    }

    /// The double-angle field (cos 2θ, sin 2θ) of unit vectors at angle θ.
    fn double_angle(x: f64, y: f64) -> (f32, f32) {
        let n2 = (x * x + y * y).max(1e-24);
        (((x * x - y * y) / n2) as f32, (2.0 * x * y / n2) as f32)
    }

    /// Fields of unit vectors around (x0, y0), in double-angle form against the kernel's
    /// double-angle radial directions: a radial pattern (a ball's rim) responds 1, a uniform
    /// field (a straight edge, a smooth shading) 0 up to the discretisation, a tangential
    /// pattern −1.
    #[test]
    fn radial_field_responds_one_uniform_field_zero_and_tangential_field_minus_one() {
        let (w, h) = (41usize, 41usize);
        let (x0, y0) = (20.0f64, 20.0f64);
        let field = |f: &dyn Fn(f64, f64) -> (f64, f64)| {
            let (mut ux, mut uy) = (vec![0.0f32; w * h], vec![0.0f32; w * h]);
            for y in 0..h {
                for x in 0..w {
                    let (vx, vy) = f(x as f64 - x0, y as f64 - y0);
                    (ux[y * w + x], uy[y * w + x]) = double_angle(vx, vy);
                }
            }
            (ux, uy)
        };
        let radial = field(&|dx, dy| (dx, dy));
        let uniform = field(&|_, _| (1.0, 0.0));
        let tangential = field(&|dx, dy| (-dy, dx));
        for r in [3usize, 7, 12] {
            let k = CircleKernel::new(r);
            let (offsets, lo, hi) = placed(&k, w);
            let kernel = PlacedKernel {
                offsets: &offsets,
                wx: &k.w2x,
                wy: &k.w2y,
                min_offset: lo,
                max_offset: hi,
            };
            let mut out = [0.0f32; 1];
            let all = [
                Evaluation::Portable,
                Evaluation::Avx2,
                Evaluation::Avx2Fma,
                Evaluation::Avx512,
                Evaluation::Avx512Fma,
            ];
            for evaluation in all.into_iter().filter(|e| e.is_available()) {
                for ((ux, uy), expected, tolerance) in [
                    (&radial, 1.0, 1e-5),
                    // Σ cos 2θ over the symmetric digital circle: 0 within its digital error.
                    (&uniform, 0.0, 0.04),
                    (&tangential, -1.0, 1e-5),
                ] {
                    response_row(evaluation, ux, uy, 20 * w + 20, &kernel, &mut out);
                    assert!(
                        (out[0] - expected).abs() < tolerance,
                        "r = {r}, {evaluation:?}: {} against {expected}",
                        out[0]
                    );
                }
            }
        }
    }

    #[test]
    fn unfused_paths_are_bit_identical_to_portable_and_fused_ones_to_each_other() {
        let (w, h) = (197usize, 40usize);
        let mut s = 0x1234_5678_u32;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s as f32 / u32::MAX as f32) * 2.0 - 1.0
        };
        let cx: Vec<f32> = (0..w * h).map(|_| next()).collect();
        let cy: Vec<f32> = (0..w * h).map(|_| next()).collect();
        let run = |evaluation: Evaluation, base: usize, kernel: &PlacedKernel<'_>, len: usize| {
            evaluation.is_available().then(|| {
                let mut out = vec![1.0f32; len];
                response_row(evaluation, &cx, &cy, base, kernel, &mut out);
                out.iter().map(|v| v.to_bits()).collect::<Vec<u32>>()
            })
        };
        for r in [2usize, 5, 9, 14] {
            let k = CircleKernel::new(r);
            let (offsets, lo, hi) = placed(&k, w);
            let kernel = PlacedKernel {
                offsets: &offsets,
                wx: &k.wx,
                wy: &k.wy,
                min_offset: lo,
                max_offset: hi,
            };
            // Row lengths that exercise the 64-, 32-, 16- and 8-wide, overlapping, masked and
            // scalar parts.
            for len in [
                1usize,
                7,
                8,
                9,
                15,
                16,
                17,
                31,
                32,
                45,
                63,
                64,
                65,
                100,
                197 - 2 * r,
            ] {
                let base = r * w + r;
                let portable = run(Evaluation::Portable, base, &kernel, len).unwrap();
                for unfused in [Evaluation::Avx2, Evaluation::Avx512] {
                    if let Some(bits) = run(unfused, base, &kernel, len) {
                        assert_eq!(bits, portable, "{unfused:?}, r = {r}, len = {len}");
                    }
                }
                let avx2_fma = run(Evaluation::Avx2Fma, base, &kernel, len);
                if let Some(fused) = &avx2_fma {
                    for (p, f) in portable.iter().zip(fused) {
                        let (p, f) = (f32::from_bits(*p), f32::from_bits(*f));
                        // A mean of 4p terms of magnitude ≤ 2: an absolute error of a few ulps.
                        assert!((p - f).abs() <= 1e-5, "{p} vs {f}");
                    }
                }
                if let (Some(a), Some(b)) =
                    (&avx2_fma, run(Evaluation::Avx512Fma, base, &kernel, len))
                {
                    assert_eq!(*a, b, "Avx512Fma against Avx2Fma, r = {r}, len = {len}");
                }
            }
        }
    }
}
