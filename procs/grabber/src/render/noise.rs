//! Gaussian sensor noise, fast enough for every pixel of every frame and reproducible per frame.
//!
//! A table of 2¹⁶ standard normal deviates is drawn once (Box–Muller on SplitMix64) and then
//! standardised to zero mean and unit variance exactly; each pixel takes a table entry chosen by
//! a counter-based hash of (scene seed, frame sequence, pixel index). So frame n's noise is a
//! pure function of the seed and n — the same frame renders to the same bytes — and consecutive
//! frames are independent.

use super::room::{SplitMix, mix64};

const TABLE_BITS: u32 = 16;

/// The table of standard normal deviates.
#[derive(Debug, Clone)]
pub(crate) struct NoiseTable {
    deviates: Vec<f32>,
    seed: u64,
}

impl NoiseTable {
    /// Draws the table from `seed`.
    pub fn new(seed: u64) -> Self {
        let n = 1usize << TABLE_BITS;
        let mut rng = SplitMix(mix64(seed ^ 0x006E_6F69_7365));
        let mut deviates = Vec::with_capacity(n);
        while deviates.len() < n {
            // Box–Muller: two uniforms give two independent standard normals.
            let u1 = 1.0 - rng.next_unit(); // in (0, 1], so the logarithm is finite
            let u2 = rng.next_unit();
            let radius = (-2.0 * u1.ln()).sqrt();
            let angle = core::f64::consts::TAU * u2;
            deviates.push(radius * angle.cos());
            deviates.push(radius * angle.sin());
        }
        let mean = deviates.iter().sum::<f64>() / n as f64;
        let sd = (deviates.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        Self {
            deviates: deviates.iter().map(|d| ((d - mean) / sd) as f32).collect(),
            seed,
        }
    }

    /// The noise stream of frame `sequence`.
    pub fn frame(&self, sequence: u64) -> FrameNoise<'_> {
        FrameNoise {
            table: &self.deviates,
            key: mix64(self.seed ^ mix64(sequence.wrapping_add(0x5EED))),
        }
    }
}

/// The noise of one frame: deviate `i` belongs to pixel `i` (row-major, packed).
#[derive(Debug, Clone, Copy)]
pub(crate) struct FrameNoise<'a> {
    table: &'a [f32],
    key: u64,
}

impl FrameNoise<'_> {
    /// Four consecutive deviates starting at pixel `4·block`.
    #[inline]
    pub fn block(&self, block: u64) -> [f32; 4] {
        let bits = mix64(self.key ^ block.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let mask = (1u64 << TABLE_BITS) - 1;
        core::array::from_fn(|k| self.table[((bits >> (16 * k)) & mask) as usize])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deviates_are_standard_normal_and_frames_differ() {
        let table = NoiseTable::new(3);
        let frame = table.frame(7);
        let values: Vec<f64> = (0..50_000u64)
            .flat_map(|b| frame.block(b))
            .map(f64::from)
            .collect();
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var.sqrt() - 1.0).abs() < 0.01, "{var}");
        // About 68.3 % of a normal population lies within one sd.
        let within = values.iter().filter(|v| v.abs() < 1.0).count() as f64 / n;
        assert!((within - 0.6827).abs() < 0.01, "{within}");
        assert_eq!(frame.block(11), table.frame(7).block(11));
        assert_ne!(frame.block(11), table.frame(8).block(11));
    }
}
