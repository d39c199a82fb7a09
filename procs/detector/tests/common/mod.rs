//! An independent renderer of test frames with known truth: a shaded ball (anti-aliased by
//! supersampling, optionally motion-blurred) on a textured, cluttered background with a
//! brightness gradient, a global gain and Gaussian noise.

#![allow(dead_code)] // each test binary uses a different part of the renderer

use detector::DetectorConfig;
use rand::{Rng, RngExt};
use rand_distr::{Distribution, Normal};

/// The detector's defaults without a camera: this renderer draws circles, not a pinhole's view
/// of a sphere, so the refinement fits circles.
pub fn circles() -> DetectorConfig {
    DetectorConfig {
        camera: None,
        ..DetectorConfig::default()
    }
}

/// A ball in a frame: true centre (midpoint of the exposure) and radius, in pixels.
#[derive(Debug, Clone, Copy)]
pub struct Ball {
    pub x_px: f64,
    pub y_px: f64,
    pub radius_px: f64,
    /// Displacement of the centre during the exposure, in pixels (motion blur).
    pub blur_px: (f64, f64),
    /// Direction the ball is lit from (not normalised; z towards the camera).
    pub light: (f64, f64, f64),
    /// Intensity of the lit side and of the ambient term.
    pub diffuse: f64,
    pub ambient: f64,
}

/// A textured background: sinusoids, a linear brightness gradient and rectangles.
#[derive(Debug, Clone)]
pub struct Background {
    pub base: f64,
    pub gradient: (f64, f64),
    pub waves: Vec<(f64, f64, f64, f64)>,
    /// (x0, y0, x1, y1, intensity offset).
    pub rects: Vec<(f64, f64, f64, f64, f64)>,
}

/// The conditions a frame is rendered under.
#[derive(Debug, Clone, Copy)]
pub struct Conditions {
    pub noise_sigma: f64,
    /// Global gain (lighting change).
    pub gain: f64,
}

impl Background {
    /// A random background for a `w`×`h` frame: dark-to-mid grey with texture and clutter.
    pub fn random(rng: &mut impl Rng, w: usize, h: usize) -> Self {
        let waves = (0..6)
            .map(|_| {
                // Amplitude grows with the wavelength (a 1/f spectrum, as in natural
                // scenes): slopes stay below a grey level per pixel per wave.
                let wavelength: f64 = rng.random_range(4.0..80.0);
                let angle: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let k = std::f64::consts::TAU / wavelength;
                (
                    k * angle.cos(),
                    k * angle.sin(),
                    rng.random_range(0.0..std::f64::consts::TAU),
                    wavelength * rng.random_range(0.02..0.12),
                )
            })
            .collect();
        let rects = (0..rng.random_range(3..9))
            .map(|_| {
                let x0 = rng.random_range(0.0..w as f64);
                let y0 = rng.random_range(0.0..h as f64);
                let x1 = x0 + rng.random_range(4.0..w as f64 / 2.0);
                let y1 = y0 + rng.random_range(4.0..h as f64 / 2.0);
                (x0, y0, x1, y1, rng.random_range(-25.0..25.0))
            })
            .collect();
        Self {
            base: rng.random_range(50.0..90.0),
            gradient: (
                rng.random_range(-25.0..25.0) / w as f64,
                rng.random_range(-25.0..25.0) / h as f64,
            ),
            waves,
            rects,
        }
    }

    /// Intensity of the pixel centred at (x, y): the smooth parts at the centre, each
    /// rectangle weighted by the exact fraction of the pixel it covers.
    fn pixel(&self, x: f64, y: f64) -> f64 {
        let mut v = self.base + self.gradient.0 * x + self.gradient.1 * y;
        for &(kx, ky, phase, amplitude) in &self.waves {
            v += amplitude * (kx * x + ky * y + phase).sin();
        }
        for &(x0, y0, x1, y1, offset) in &self.rects {
            let cover_x = ((x + 0.5).min(x1) - (x - 0.5).max(x0)).max(0.0);
            let cover_y = ((y + 0.5).min(y1) - (y - 0.5).max(y0)).max(0.0);
            v += offset * cover_x * cover_y;
        }
        v
    }
}

impl Ball {
    /// A random ball of `radius_px` centred at (x, y), lit from a random side.
    pub fn random(rng: &mut impl Rng, x_px: f64, y_px: f64, radius_px: f64, max_blur: f64) -> Self {
        let blur = rng.random_range(0.0..=max_blur);
        let angle: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        Self {
            x_px,
            y_px,
            radius_px,
            blur_px: (blur * angle.cos(), blur * angle.sin()),
            light: (
                rng.random_range(-0.6..0.6),
                rng.random_range(-0.6..0.6),
                1.0,
            ),
            diffuse: rng.random_range(40.0..70.0),
            ambient: rng.random_range(160.0..180.0),
        }
    }

    /// Intensity of the ball surface at (x, y) relative to centre (cx, cy): Lambertian.
    fn shade(&self, dx: f64, dy: f64) -> f64 {
        let (u, v) = (dx / self.radius_px, dy / self.radius_px);
        let nz = (1.0 - u * u - v * v).max(0.0).sqrt();
        let (lx, ly, lz) = self.light;
        let norm = (lx * lx + ly * ly + lz * lz).sqrt();
        let lambert = ((u * lx + v * ly + nz * lz) / norm).max(0.0);
        self.ambient + self.diffuse * lambert
    }
}

/// Renders a `w`×`h` frame (stride `w`) of `balls` over `background`.
pub fn render(
    rng: &mut impl Rng,
    w: usize,
    h: usize,
    background: &Background,
    balls: &[Ball],
    conditions: &Conditions,
) -> Vec<u8> {
    const SUPER: usize = 8;
    let mut value: Vec<f64> = (0..w * h)
        .map(|i| background.pixel((i % w) as f64, (i / w) as f64))
        .collect();
    for ball in balls {
        let blur_len = ball.blur_px.0.hypot(ball.blur_px.1);
        let times = if blur_len > 0.0 {
            (blur_len * 4.0).ceil() as usize + 1
        } else {
            1
        };
        let reach = ball.radius_px + 0.5 * blur_len + 1.5;
        let x0 = (ball.x_px - reach).floor().max(0.0) as usize;
        let y0 = (ball.y_px - reach).floor().max(0.0) as usize;
        let x1 = ((ball.x_px + reach).ceil() as usize).min(w - 1);
        let y1 = ((ball.y_px + reach).ceil() as usize).min(h - 1);
        for py in y0..=y1 {
            for px in x0..=x1 {
                let bg = value[py * w + px];
                let mut sum = 0.0;
                let mut n = 0usize;
                for t in 0..times {
                    // Centre at this instant of the exposure, spread evenly over it.
                    let f = if times > 1 {
                        t as f64 / (times - 1) as f64 - 0.5
                    } else {
                        0.0
                    };
                    let cx = ball.x_px + f * ball.blur_px.0;
                    let cy = ball.y_px + f * ball.blur_px.1;
                    let (dx0, dy0) = (px as f64 - cx, py as f64 - cy);
                    let d = dx0.hypot(dy0);
                    // Pixels wholly inside or outside need no supersampling.
                    if d <= ball.radius_px - 0.75 {
                        sum += ball.shade(dx0, dy0) * (SUPER * SUPER) as f64;
                    } else if d >= ball.radius_px + 0.75 {
                        sum += bg * (SUPER * SUPER) as f64;
                    } else {
                        for sy in 0..SUPER {
                            for sx in 0..SUPER {
                                let dx = dx0 + (sx as f64 + 0.5) / SUPER as f64 - 0.5;
                                let dy = dy0 + (sy as f64 + 0.5) / SUPER as f64 - 0.5;
                                sum += if dx * dx + dy * dy <= ball.radius_px * ball.radius_px {
                                    ball.shade(dx, dy)
                                } else {
                                    bg
                                };
                            }
                        }
                    }
                    n += SUPER * SUPER;
                }
                value[py * w + px] = sum / n as f64;
            }
        }
    }
    let noise = Normal::new(0.0, conditions.noise_sigma.max(1e-9)).unwrap();
    value
        .iter()
        .map(|&v| {
            (v * conditions.gain + noise.sample(rng))
                .round()
                .clamp(0.0, 255.0) as u8
        })
        .collect()
}

/// Random conditions: noise σ 1–4 grey levels, gain 0.6–1.2.
pub fn random_conditions(rng: &mut impl Rng) -> Conditions {
    Conditions {
        noise_sigma: rng.random_range(1.0..4.0),
        gain: rng.random_range(0.6..1.2),
    }
}
