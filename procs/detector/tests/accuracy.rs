//! Sub-pixel accuracy against rendered truth, over radii 8–40 px with motion blur, noise,
//! brightness gradients and lighting changes, and the paper's Fig. 11 experiment.

mod common;

use common::{Background, Ball, Conditions, random_conditions, render};
use detector::{Circle, Detector, DetectorConfig, GreyImage, SearchWindow, SubpixelConfig};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The frame is sized to hold the largest ball with its blur and a margin of clutter.
const W: usize = 112;
const H: usize = 112;

fn detectors() -> (Detector, Detector) {
    let refined = Detector::new(common::circles(), W, H).unwrap();
    let integer = Detector::new(
        DetectorConfig {
            subpixel: SubpixelConfig {
                enabled: false,
                ..SubpixelConfig::default()
            },
            ..common::circles()
        },
        W,
        H,
    )
    .unwrap();
    (refined, integer)
}

/// The window a tracker would search: around a prior off by up to 2 px and 1.5 px of radius
/// from the truth, with the detector's default window sizing.
fn window_around(rng: &mut ChaCha8Rng, ball: &Ball) -> SearchWindow {
    let prior_r = ball.radius_px + rng.random_range(-1.5..1.5);
    let r = prior_r.round() as usize;
    SearchWindow {
        x_px: ball.x_px + rng.random_range(-2.0..2.0),
        y_px: ball.y_px + rng.random_range(-2.0..2.0),
        side_px: ((1.6 * 2.0 * prior_r) as usize)
            .max(38)
            .max(2 * (r + 5) + 1),
        radius_min_px: r - 2,
        radius_max_px: r + 2,
    }
}

fn errors(circle: &Circle, ball: &Ball) -> (f64, f64) {
    (
        (circle.x_px - ball.x_px).hypot(circle.y_px - ball.y_px),
        circle.radius_px - ball.radius_px,
    )
}

fn rms(values: &[f64]) -> f64 {
    (values.iter().map(|v| v * v).sum::<f64>() / values.len() as f64).sqrt()
}

#[test]
fn refined_centre_and_radius_errors_meet_the_bounds_over_radii_8_to_40_px() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let (mut refined, mut integer) = detectors();
    let frames = 80;
    let (mut centre, mut radius) = (Vec::new(), Vec::new());
    let (mut centre_int, mut radius_int) = (Vec::new(), Vec::new());
    for k in 0..frames {
        // Radii spread evenly over 8–40 px, each at a random sub-pixel position.
        let r = 8.0 + 32.0 * (k as f64 + rng.random_range(0.0..1.0)) / frames as f64;
        let x = W as f64 / 2.0 + rng.random_range(-3.0..3.0);
        let y = H as f64 / 2.0 + rng.random_range(-3.0..3.0);
        let ball = Ball::random(&mut rng, x, y, r, 3.0);
        let background = Background::random(&mut rng, W, H);
        let conditions = random_conditions(&mut rng);
        let pixels = render(&mut rng, W, H, &background, &[ball], &conditions);
        let image = GreyImage::new(&pixels, W, H, W).unwrap();
        let window = window_around(&mut rng, &ball);
        let best = refined.detect_in_window(&image, &window).unwrap();
        let best = best
            .first()
            .unwrap_or_else(|| panic!("no circle for {ball:?}"));
        assert!(best.fit_residual_px.is_some());
        let (c, e) = errors(best, &ball);
        centre.push(c);
        radius.push(e);
        let raw = integer.detect_in_window(&image, &window).unwrap();
        let raw = raw
            .first()
            .unwrap_or_else(|| panic!("no integer circle for {ball:?}"));
        let (c, e) = errors(raw, &ball);
        centre_int.push(c);
        radius_int.push(e);
    }
    let (c, r) = (rms(&centre), rms(&radius));
    let (ci, ri) = (rms(&centre_int), rms(&radius_int));
    eprintln!("refined: centre RMS {c:.3} px, radius RMS {r:.3} px");
    eprintln!("integer: centre RMS {ci:.3} px, radius RMS {ri:.3} px");
    assert!(c <= 0.15, "centre error RMS {c:.3} px");
    assert!(r <= 0.2, "radius error RMS {r:.3} px");
    // Clearly better than the integer detection it starts from.
    assert!(c < 0.5 * ci && r < 0.5 * ri);
}

/// Fig. 11: a 9 cm ball at 15 distances 30 cm apart; the distance follows from the radius
/// as Z = f·R/r; its error normalised to the ball's radius, with and without the sub-pixel
/// step, over a few positions in the 30 cm bin of each distance (a ball at one fixed depth
/// would favour the integer radius wherever that depth's radius happens to be whole).
#[test]
fn distance_from_radius_error_is_smaller_with_refinement_at_every_distance() {
    // A lens of the paper's class: its 9 cm ball spans 10–14 px at 5–6 m.
    const FOCAL_PX: f64 = 1330.0;
    const BALL_RADIUS_M: f64 = 0.045;
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let (mut refined, mut integer) = detectors();
    let mut total = (0.0, 0.0);
    for step in 0..15 {
        let bin_m = 1.6 + 0.3 * step as f64;
        let (mut err_refined, mut err_integer) = (0.0, 0.0);
        let positions = 4;
        for _ in 0..positions {
            let distance_m = bin_m + rng.random_range(-0.15..0.15);
            let r = FOCAL_PX * BALL_RADIUS_M / distance_m;
            let x = W as f64 / 2.0 + rng.random_range(-0.5..0.5);
            let y = H as f64 / 2.0 + rng.random_range(-0.5..0.5);
            // A fixed ball: no blur, the lab's steady lighting.
            let ball = Ball::random(&mut rng, x, y, r, 0.0);
            let background = Background::random(&mut rng, W, H);
            let conditions = Conditions {
                noise_sigma: 2.0,
                gain: 1.0,
            };
            let pixels = render(&mut rng, W, H, &background, &[ball], &conditions);
            let image = GreyImage::new(&pixels, W, H, W).unwrap();
            let window = window_around(&mut rng, &ball);
            let distance_error = |circle: &Circle| {
                (FOCAL_PX * BALL_RADIUS_M / circle.radius_px - distance_m).abs() / BALL_RADIUS_M
            };
            let best = refined.detect_in_window(&image, &window).unwrap();
            err_refined += distance_error(&best[0]) / positions as f64;
            let raw = integer.detect_in_window(&image, &window).unwrap();
            err_integer += distance_error(&raw[0]) / positions as f64;
        }
        eprintln!(
            "{bin_m:.1} m (r ≈ {:.1} px): |ΔZ|/R refined {err_refined:.3}, integer {err_integer:.3}",
            FOCAL_PX * BALL_RADIUS_M / bin_m
        );
        assert!(err_refined < err_integer, "at {bin_m:.1} m");
        total.0 += err_refined;
        total.1 += err_integer;
    }
    assert!(
        total.0 < 0.3 * total.1,
        "refined {:.3} vs integer {:.3}",
        total.0,
        total.1
    );
}
