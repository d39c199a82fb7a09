//! Evaluation of the circular response along a row of centres (eq. 5–6), portable, AVX2 and
//! AVX-512.
//!
//! The sums are taken in 16-bit fixed point: the double-angle field and the kernel's weights
//! are rounded to multiples of 1/[`FIELD_ONE`] and 1/[`WEIGHT_ONE`], and each point adds the
//! exact integer u_x·w_x + u_y·w_y to a 32-bit sum. One multiply–add instruction forms that
//! pair for 16 centres from one load of the interleaved field, where the `f32` sums took two
//! loads and three operations, which made the whole sweep about twice as fast; and integer
//! sums are exact in any order, so every path gives the same responses, bit for bit. The
//! rounding moves a response by less than 10⁻³, far below the gaps its thresholds judge.

use serde::Deserialize;
use thiserror::Error;

/// The value 1 of the double-angle field in its fixed point. The field of a contrast-
/// normalised gradient C, (C_x² − C_y², 2·C_x·C_y), has components below |C|² < 2 (see
/// `sobel`), so they fit an `i16`.
pub(crate) const FIELD_ONE: f32 = 1024.0;

/// The value 1 of a kernel weight (cos 2φ, sin 2φ) in its fixed point.
pub(crate) const WEIGHT_ONE: f64 = 1024.0;

/// Most points a kernel may have: each adds at most |u|·|w| < 2049·1025 in magnitude, and
/// the sum must stay within an `i32`.
pub(crate) const MAX_KERNEL_POINTS: usize = 1022;

/// How the inner sums of eq. 5 are evaluated. Every path performs the same exact integer
/// arithmetic, so all give bit-identical responses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Evaluation {
    /// Plain Rust over row slices, which the compiler vectorises for the baseline target.
    Portable,
    /// Explicit 256-bit AVX2 intrinsics, 32 centres per pass over the kernel.
    Avx2,
    /// 512-bit AVX-512 intrinsics (AVX-512F and BW), 64 centres per pass: the path chosen
    /// where the processor has them.
    Avx512,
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
        [Self::Avx512, Self::Avx2]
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
            Self::Avx512 => {
                std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw")
            }
            #[cfg(not(target_arch = "x86_64"))]
            Self::Avx2 | Self::Avx512 => false,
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

/// The double-angle field value `(a, b)` in the sweep's fixed point, rounded to nearest
/// (ties to even). The rounding instruction is not in the baseline x86-64 the search is
/// compiled for, and a call per value took longer than the sweep; instead, adding 1.5·2²³
/// to a value below 2²² in magnitude leaves it in the binade whose step is 1, rounded there,
/// with its integer in the low bits.
#[inline(always)]
pub(crate) fn field_fixed(a: f32, b: f32) -> [i16; 2] {
    const SHIFT: f32 = 12_582_912.0;
    let fixed = |v: f32| ((v * FIELD_ONE + SHIFT).to_bits() as i32 - SHIFT.to_bits() as i32) as i16;
    [fixed(a), fixed(b)]
}

/// A kernel laid out for one field buffer: the linear offsets of its points for the buffer's
/// row pitch, with the fixed-point weight pair of each point.
pub(crate) struct PlacedKernel<'a> {
    pub offsets: &'a [isize],
    pub weights: &'a [[i16; 2]],
    pub min_offset: isize,
    pub max_offset: isize,
}

/// Writes into `out[i]` the mean over the kernel's points
///
/// R = 1/(4p) · Σₖ (u_kx·w_kx + u_ky·w_ky)
///
/// of the centre at linear index `base + i` of `field`, where u_k is the field at that centre
/// plus the k-th offset of `kernel` and w_k its weight pair, both in fixed point (module
/// docs). This is eq. 5–6's row-parallel sum over the 4p kernel points with the square moved
/// into the field: fed the double-angle field of C and the double-angle radial directions, R
/// is the radial-minus-tangential response S_r = 2·A_r − M_r (see `search`). `evaluation`
/// must be available (see [`Evaluation::checked`]).
pub(crate) fn response_row(
    evaluation: Evaluation,
    field: &[[i16; 2]],
    base: usize,
    kernel: &PlacedKernel<'_>,
    out: &mut [f32],
) {
    let n = kernel.offsets.len();
    assert!(n > 0 && n <= MAX_KERNEL_POINTS && kernel.weights.len() == n);
    // Every load below stays inside the buffer; the vector paths rely on this check.
    let lo = base as isize + kernel.min_offset;
    let hi = base as isize + kernel.max_offset + out.len() as isize;
    assert!(lo >= 0 && hi as usize <= field.len());
    assert!(evaluation.is_available());
    // The same conversion and product on every path: the responses are bit-identical.
    let scale = 1.0 / (FIELD_ONE * WEIGHT_ONE as f32 * n as f32);
    match evaluation {
        Evaluation::Portable => row_portable(field, base, kernel, scale, out),
        // SAFETY (both): the instructions are present (checked above) and all loads are in
        // bounds (checked above: every offset lies in [min_offset, max_offset]).
        #[cfg(target_arch = "x86_64")]
        Evaluation::Avx2 => unsafe { avx2::row(field, base, kernel, scale, out) },
        #[cfg(target_arch = "x86_64")]
        Evaluation::Avx512 => unsafe { avx512::row(field, base, kernel, scale, out) },
        #[cfg(not(target_arch = "x86_64"))]
        Evaluation::Avx2 | Evaluation::Avx512 => row_portable(field, base, kernel, scale, out),
    }
}

/// One point's term u·w, exact in an `i32`.
#[inline(always)]
fn dot(u: [i16; 2], w: [i16; 2]) -> i32 {
    i32::from(u[0]) * i32::from(w[0]) + i32::from(u[1]) * i32::from(w[1])
}

fn row_portable(
    field: &[[i16; 2]],
    base: usize,
    kernel: &PlacedKernel<'_>,
    scale: f32,
    out: &mut [f32],
) {
    // Centres in blocks that stay in L1 while the kernel is swept over them.
    const BLOCK: usize = 64;
    let mut sums = [0i32; BLOCK];
    for (b, chunk) in out.chunks_mut(BLOCK).enumerate() {
        let len = chunk.len();
        let acc = &mut sums[..len];
        acc.fill(0);
        let start = base + b * BLOCK;
        for (&off, &w) in kernel.offsets.iter().zip(kernel.weights) {
            let s = (start as isize + off) as usize;
            for (a, &u) in acc.iter_mut().zip(&field[s..s + len]) {
                *a += dot(u, w);
            }
        }
        for (o, &a) in chunk.iter_mut().zip(acc.iter()) {
            *o = a as f32 * scale;
        }
    }
}

/// A weight pair as the 32-bit lane the multiply–add instructions take: x in the low half.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn weight_lane(w: [i16; 2]) -> i32 {
    i32::from(w[0] as u16) | (i32::from(w[1] as u16) << 16)
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{PlacedKernel, dot, weight_lane};
    use std::arch::x86_64::*;

    /// The row with AVX2.
    ///
    /// SAFETY: AVX2 must be present, and `base + i + offset` must index `field` for every
    /// `i < out.len()` and every offset of the kernel.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn row(
        field: &[[i16; 2]],
        base: usize,
        kernel: &PlacedKernel<'_>,
        scale: f32,
        out: &mut [f32],
    ) {
        let n = out.len();
        let p = field.as_ptr();
        let o = out.as_mut_ptr();
        let points = || kernel.offsets.iter().zip(kernel.weights);
        let mut i = 0;
        // SAFETY (whole block): the caller guarantees that base + i + offset stays within
        // the field for every i < n and every offset of the kernel; a register of 8 centres
        // loads the 8 pairs from its first.
        unsafe {
            let k = _mm256_set1_ps(scale);
            let store = |at: usize, acc: __m256i| {
                _mm256_storeu_ps(o.add(at), _mm256_mul_ps(_mm256_cvtepi32_ps(acc), k));
            };
            let load = |s: usize| _mm256_loadu_si256(p.add(s).cast());
            // Four registers of 8 centres at a time (eq. 6, with the partial sums z_i
            // spread over lanes): R += u·w. The last pass is moved back to end at the row's
            // end, recomputing some centres to identical values: a pass per register for the
            // rest cost as much per centre as the four together.
            while i < n && n >= 32 {
                let at = i.min(n - 32);
                let mut acc = [_mm256_setzero_si256(); 4];
                for (&off, &w) in points() {
                    let s = ((base + at) as isize + off) as usize;
                    let b = _mm256_set1_epi32(weight_lane(w));
                    for (j, a) in acc.iter_mut().enumerate() {
                        *a = _mm256_add_epi32(*a, _mm256_madd_epi16(load(s + 8 * j), b));
                    }
                }
                for (j, a) in acc.iter().enumerate() {
                    store(at + 8 * j, *a);
                }
                i = at + 32;
            }
            // Rows shorter than that in registers of 8, the last one moved back likewise.
            while i < n && n >= 8 {
                let at = i.min(n - 8);
                let mut a = _mm256_setzero_si256();
                for (&off, &w) in points() {
                    let s = ((base + at) as isize + off) as usize;
                    let b = _mm256_set1_epi32(weight_lane(w));
                    a = _mm256_add_epi32(a, _mm256_madd_epi16(load(s), b));
                }
                store(at, a);
                i = at + 8;
            }
        }
        // Rows shorter than a register.
        while i < n {
            let sum = points()
                .map(|(&off, &w)| dot(field[((base + i) as isize + off) as usize], w))
                .sum::<i32>();
            out[i] = sum as f32 * scale;
            i += 1;
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{PlacedKernel, weight_lane};
    use std::arch::x86_64::*;

    /// The row with AVX-512F and BW.
    ///
    /// SAFETY: AVX-512F and AVX-512BW must be present, and `base + i + offset` must index
    /// `field` for every `i < out.len()` and every offset of the kernel.
    #[target_feature(enable = "avx512f,avx512bw")]
    pub(super) unsafe fn row(
        field: &[[i16; 2]],
        base: usize,
        kernel: &PlacedKernel<'_>,
        scale: f32,
        out: &mut [f32],
    ) {
        let n = out.len();
        let p = field.as_ptr();
        let o = out.as_mut_ptr();
        let points = || kernel.offsets.iter().zip(kernel.weights);
        let mut i = 0;
        // SAFETY (whole block): the caller guarantees that base + i + offset stays within
        // the field for every i < n and every offset of the kernel; the masked loads and
        // stores of the last pass touch no lane at or beyond n.
        unsafe {
            let k = _mm512_set1_ps(scale);
            let response = |acc: __m512i| _mm512_mul_ps(_mm512_cvtepi32_ps(acc), k);
            // R registers of 16 centres at a time from centre `at`.
            let pass = |at: usize, acc: &mut [__m512i]| {
                for (&off, &w) in points() {
                    let s = ((base + at) as isize + off) as usize;
                    let b = _mm512_set1_epi32(weight_lane(w));
                    for (j, a) in acc.iter_mut().enumerate() {
                        let u = _mm512_loadu_si512(p.add(s + 16 * j).cast());
                        *a = _mm512_add_epi32(*a, _mm512_madd_epi16(u, b));
                    }
                }
                for (j, a) in acc.iter().enumerate() {
                    _mm512_storeu_ps(o.add(at + 16 * j), response(*a));
                }
            };
            // Eight registers at a time on a long row, where four left a quarter of the time
            // to each point's loop and broadcast; four on a shorter one. The last pass is
            // moved back to end at the row's end, as in the AVX2 path.
            while i < n && n >= 128 {
                let at = i.min(n - 128);
                pass(at, &mut [_mm512_setzero_si512(); 8]);
                i = at + 128;
            }
            while i < n && n >= 64 {
                let at = i.min(n - 64);
                pass(at, &mut [_mm512_setzero_si512(); 4]);
                i = at + 64;
            }
            // Rows shorter than that in registers of 16, the last one masked to the centres
            // left.
            while i < n {
                let lanes = (n - i).min(16);
                let mask: __mmask16 = if lanes == 16 { !0 } else { (1 << lanes) - 1 };
                let mut a = _mm512_setzero_si512();
                for (&off, &w) in points() {
                    let s = ((base + i) as isize + off) as usize;
                    let u = _mm512_maskz_loadu_epi32(mask, p.add(s).cast());
                    let b = _mm512_set1_epi32(weight_lane(w));
                    a = _mm512_add_epi32(a, _mm512_madd_epi16(u, b));
                }
                _mm512_mask_storeu_ps(o.add(i), mask, response(a));
                i += lanes;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::CircleKernel;

    /// The linear offsets of `kernel`'s points for a row pitch of `stride`.
    fn offsets(kernel: &CircleKernel, stride: usize) -> Vec<isize> {
        kernel
            .dx
            .iter()
            .zip(&kernel.dy)
            .map(|(&dx, &dy)| dy as isize * stride as isize + dx as isize)
            .collect()
    }

    /// `kernel` placed with `offsets` (from [`offsets`]).
    fn placed<'a>(kernel: &'a CircleKernel, offsets: &'a [isize]) -> PlacedKernel<'a> {
        PlacedKernel {
            offsets,
            weights: &kernel.w2,
            min_offset: *offsets.iter().min().unwrap(),
            max_offset: *offsets.iter().max().unwrap(),
        }
    }

    /// A xorshift sequence from `state`.
    fn xorshift(mut state: u32) -> impl FnMut() -> u32 {
        move || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            state
        }
    }

    const ALL: [Evaluation; 3] = [Evaluation::Portable, Evaluation::Avx2, Evaluation::Avx512];

    /// The double-angle field (cos 2θ, sin 2θ) of unit vectors at angle θ.
    fn double_angle(x: f64, y: f64) -> [i16; 2] {
        let n2 = (x * x + y * y).max(1e-24);
        field_fixed(((x * x - y * y) / n2) as f32, (2.0 * x * y / n2) as f32)
    }

    /// Fields of unit vectors around (x0, y0), in double-angle form against the kernel's
    /// double-angle radial directions: a radial pattern (a ball's rim) responds 1, a uniform
    /// field (a straight edge, a smooth shading) exactly 0 (a quarter turn pairs each weight
    /// with its exact negative), a tangential pattern −1.
    #[test]
    fn radial_field_responds_one_uniform_field_zero_and_tangential_field_minus_one() {
        let (w, h) = (41usize, 41usize);
        let (x0, y0) = (20.0f64, 20.0f64);
        let field = |f: &dyn Fn(f64, f64) -> (f64, f64)| {
            let mut u = vec![[0i16; 2]; w * h];
            for y in 0..h {
                for x in 0..w {
                    let (vx, vy) = f(x as f64 - x0, y as f64 - y0);
                    u[y * w + x] = double_angle(vx, vy);
                }
            }
            u
        };
        let radial = field(&|dx, dy| (dx, dy));
        let uniform = field(&|_, _| (0.8, 0.6));
        let tangential = field(&|dx, dy| (-dy, dx));
        for r in [3usize, 7, 12] {
            let k = CircleKernel::new(r);
            let offsets = offsets(&k, w);
            let kernel = placed(&k, &offsets);
            let mut out = [0.0f32; 1];
            for evaluation in ALL.into_iter().filter(|e| e.is_available()) {
                // The fixed point rounds field and weights to 1/1024 each.
                for (u, expected, tolerance) in [
                    (&radial, 1.0, 2e-3),
                    (&uniform, 0.0, 0.0),
                    (&tangential, -1.0, 2e-3),
                ] {
                    response_row(evaluation, u, 20 * w + 20, &kernel, &mut out);
                    assert!(
                        (out[0] - expected).abs() <= tolerance,
                        "r = {r}, {evaluation:?}: {} against {expected}",
                        out[0]
                    );
                }
            }
        }
    }

    /// The fixed-point sums against the same sums in `f64` over the unrounded values: within
    /// the rounding of field and weights, on fields of the largest magnitude C can give.
    #[test]
    fn fixed_point_responses_match_the_exact_sums_to_the_rounding() {
        let (w, h) = (120usize, 110usize);
        let mut bits = xorshift(0x9e37_79b9);
        let mut next = || (bits() as f64 / u32::MAX as f64) * 2.0 - 1.0;
        // |(a, b)| up to |C|² < 2.
        let exact: Vec<(f64, f64)> = (0..w * h)
            .map(|_| {
                let (a, b, m) = (next(), next(), 1.0 + next().abs());
                let n = a.hypot(b).max(1e-9);
                (m * a / n, m * b / n)
            })
            .collect();
        let u: Vec<[i16; 2]> = exact
            .iter()
            .map(|&(a, b)| field_fixed(a as f32, b as f32))
            .collect();
        for r in [4usize, 16, 40, 54] {
            let k = CircleKernel::new(r);
            let offsets = offsets(&k, w);
            let kernel = placed(&k, &offsets);
            let base = r * w + r;
            let len = w - 2 * r;
            let mut out = vec![0.0f32; len];
            response_row(Evaluation::Portable, &u, base, &kernel, &mut out);
            for (i, &got) in out.iter().enumerate() {
                let want = offsets
                    .iter()
                    .zip(k.dx.iter().zip(&k.dy))
                    .map(|(&off, (&dx, &dy))| {
                        let (a, b) = exact[(base as isize + i as isize + off) as usize];
                        let (x, y) = (f64::from(dx), f64::from(dy));
                        let n2 = x * x + y * y;
                        a * (x * x - y * y) / n2 + b * 2.0 * x * y / n2
                    })
                    .sum::<f64>()
                    / offsets.len() as f64;
                assert!(
                    (f64::from(got) - want).abs() < 2e-3,
                    "r = {r}, centre {i}: {got} against {want}"
                );
            }
        }
    }

    #[test]
    fn every_path_is_bit_identical_to_the_portable_one() {
        let (w, h) = (197usize, 40usize);
        let mut bits = xorshift(0x1234_5678);
        let mut next = || ((bits() >> 16) as i32 - 32768).clamp(-2048, 2048) as i16;
        let field: Vec<[i16; 2]> = (0..w * h).map(|_| [next(), next()]).collect();
        let run = |evaluation: Evaluation, base: usize, kernel: &PlacedKernel<'_>, len: usize| {
            evaluation.is_available().then(|| {
                let mut out = vec![1.0f32; len];
                response_row(evaluation, &field, base, kernel, &mut out);
                out.iter().map(|v| v.to_bits()).collect::<Vec<u32>>()
            })
        };
        for r in [2usize, 5, 9, 14] {
            let k = CircleKernel::new(r);
            let offsets = offsets(&k, w);
            let kernel = placed(&k, &offsets);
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
                for evaluation in [Evaluation::Avx2, Evaluation::Avx512] {
                    if let Some(bits) = run(evaluation, base, &kernel, len) {
                        assert_eq!(bits, portable, "{evaluation:?}, r = {r}, len = {len}");
                    }
                }
            }
        }
    }

    /// The shifted rounding is the standard one on every value the field can hold.
    #[test]
    fn field_values_round_to_nearest_even() {
        for k in -2_100_000..=2_100_000 {
            let v = k as f32 / 1024.0 / 1024.0;
            let want = (v * FIELD_ONE).round_ties_even() as i16;
            assert_eq!(field_fixed(v, -v), [want, -want], "{v}");
        }
    }

    /// The largest kernel the sums allow holds every radius a detector can be built for.
    #[test]
    fn the_largest_radius_allowed_fits_the_sums() {
        let r = crate::config::MAX_RADIUS_PX;
        assert!(CircleKernel::new(r).len() <= MAX_KERNEL_POINTS, "r = {r}");
    }
}
