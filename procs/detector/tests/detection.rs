//! Full-frame detection on rendered frames with known truth: detection rate, no detection
//! without a ball, several balls, the pyramid against the full search, the weak-fit rule, and
//! a ball that shows only its lit cap.

mod common;

use common::{Background, Ball, Conditions, random_conditions, render};
use detector::{Detector, DetectorConfig, GreyImage, SearchKind};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const W: usize = 256;
const H: usize = 192;

#[test]
fn full_frame_detection_finds_the_ball_in_at_least_99_5_percent_of_frames() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut sut = Detector::new(common::circles(), W, H).unwrap();
    let frames = 200;
    let mut found = 0;
    let mut worst = (0.0f64, 0.0f64);
    for _ in 0..frames {
        let background = Background::random(&mut rng, W, H);
        let r = rng.random_range(10.0..14.0);
        let x = rng.random_range(r + 2.0..W as f64 - r - 3.0);
        let y = rng.random_range(r + 2.0..H as f64 - r - 3.0);
        let ball = Ball::random(&mut rng, x, y, r, 3.0);
        let conditions = random_conditions(&mut rng);
        let pixels = render(&mut rng, W, H, &background, &[ball], &conditions);
        let image = GreyImage::new(&pixels, W, H, W).unwrap();
        sut.reset_track();
        let detection = sut.detect(&image, 0).unwrap();
        assert_eq!(detection.search, SearchKind::FullFrame);
        if let Some(best) = detection.circles.first() {
            let centre_err = (best.x_px - x).hypot(best.y_px - y);
            let radius_err = (best.radius_px - r).abs();
            if centre_err < 1.5 && radius_err < 1.5 {
                found += 1;
                worst = (worst.0.max(centre_err), worst.1.max(radius_err));
            } else {
                eprintln!("wrong circle {best:?} for ball {ball:?}");
            }
        } else {
            eprintln!("missed {ball:?}");
        }
    }
    eprintln!(
        "found {found}/{frames}, worst centre {:.3} px, radius {:.3} px",
        worst.0, worst.1
    );
    assert!(
        found as f64 >= 0.995 * frames as f64,
        "found {found} of {frames}"
    );
}

#[test]
fn no_detection_on_ball_free_cluttered_frames() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let mut sut = Detector::new(common::circles(), W, H).unwrap();
    let frames = 200;
    let mut false_positives = 0;
    for _ in 0..frames {
        let background = Background::random(&mut rng, W, H);
        let conditions = random_conditions(&mut rng);
        let pixels = render(&mut rng, W, H, &background, &[], &conditions);
        let image = GreyImage::new(&pixels, W, H, W).unwrap();
        let circles = sut.detect_full_frame(&image).unwrap();
        if let Some(c) = circles.first() {
            eprintln!("false positive {c:?}");
            false_positives += 1;
        }
    }
    // ≥ 99.9% of ball-free frames without detection: none of these 200.
    assert_eq!(false_positives, 0);
}

#[test]
fn row_pitch_is_honoured_and_bad_inputs_are_refused() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let background = Background::random(&mut rng, W, H);
    let ball = Ball::random(&mut rng, 101.3, 77.8, 12.2, 1.0);
    let conditions = random_conditions(&mut rng);
    let pixels = render(&mut rng, W, H, &background, &[ball], &conditions);
    // The same frame with 13 bytes of padding after each row, filled with white.
    let stride = W + 13;
    let mut padded = vec![255u8; stride * H];
    for y in 0..H {
        padded[y * stride..y * stride + W].copy_from_slice(&pixels[y * W..(y + 1) * W]);
    }
    let mut sut = Detector::new(common::circles(), W, H).unwrap();
    let tight = sut
        .detect_full_frame(&GreyImage::new(&pixels, W, H, W).unwrap())
        .unwrap()
        .to_vec();
    let loose = sut
        .detect_full_frame(&GreyImage::new(&padded, W, H, stride).unwrap())
        .unwrap()
        .to_vec();
    assert!(!tight.is_empty());
    assert_eq!(tight, loose);

    let big = vec![0u8; (W + 1) * H];
    let too_large = GreyImage::new(&big, W + 1, H, W + 1).unwrap();
    assert!(matches!(
        sut.detect(&too_large, 0),
        Err(detector::DetectError::ImageTooLarge { .. })
    ));
    let image = GreyImage::new(&pixels, W, H, W).unwrap();
    let window = detector::SearchWindow {
        x_px: f64::NAN,
        y_px: 10.0,
        side_px: 38,
        radius_min_px: 10,
        radius_max_px: 14,
    };
    assert!(matches!(
        sut.detect_in_window(&image, &window),
        Err(detector::DetectError::InvalidWindow { .. })
    ));
    // A window far outside the image finds nothing, without error.
    let outside = detector::SearchWindow {
        x_px: -500.0,
        y_px: 3000.0,
        ..window
    };
    assert!(sut.detect_in_window(&image, &outside).unwrap().is_empty());
    // A window larger than any image is the whole image.
    let huge = detector::SearchWindow {
        x_px: 100.0,
        y_px: 80.0,
        side_px: usize::MAX,
        ..window
    };
    let whole = sut.detect_in_window(&image, &huge).unwrap();
    assert!((whole[0].x_px - ball.x_px).hypot(whole[0].y_px - ball.y_px) < 0.3);
    // Images smaller than the smallest circle hold none.
    let tiny = GreyImage::new(&pixels, 15, 15, W).unwrap();
    assert!(sut.detect_full_frame(&tiny).unwrap().is_empty());
}

/// The weak-fit rule of the full-frame search: a candidate whose response is below
/// `response_clear` must also fit its contour within `weak_max_residual_px`. With every response
/// counted weak (`response_clear` 1, the response's maximum), a residual bound below the ball's
/// own fit residual refuses it and one above admits it.
#[test]
fn a_weak_full_frame_candidate_is_kept_only_if_its_contour_fits_within_the_bound() {
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let background = Background::random(&mut rng, W, H);
    let (x, y, r) = (120.3, 90.6, 12.4);
    let ball = Ball::random(&mut rng, x, y, r, 0.0);
    let conditions = random_conditions(&mut rng);
    let pixels = render(&mut rng, W, H, &background, &[ball], &conditions);
    let image = GreyImage::new(&pixels, W, H, W).unwrap();
    let on_the_ball = |circle: &detector::Circle| {
        (circle.x_px - x).hypot(circle.y_px - y) < 1.0 && (circle.radius_px - r).abs() < 1.0
    };

    // The ball's own fit, with the default rule.
    let mut sut = Detector::new(common::circles(), W, H).unwrap();
    let found = *sut
        .detect(&image, 0)
        .unwrap()
        .circles
        .first()
        .expect("the ball");
    assert!(on_the_ball(&found), "{found:?} for {ball:?}");
    let residual_px = found.fit_residual_px.expect("a sub-pixel fit");

    let weak = |bound_px: f64| DetectorConfig {
        response_clear: 1.0,
        weak_max_residual_px: bound_px,
        ..common::circles()
    };
    let mut strict = Detector::new(weak(0.5 * residual_px), W, H).unwrap();
    let refused = strict.detect(&image, 0).unwrap();
    assert_eq!(refused.search, SearchKind::FullFrame);
    assert!(
        !refused.circles.iter().any(on_the_ball),
        "a fit of {residual_px} px passed a bound of half that: {:?}",
        refused.circles
    );
    let mut lenient = Detector::new(weak(2.0 * residual_px), W, H).unwrap();
    let admitted = lenient.detect(&image, 0).unwrap();
    assert!(
        admitted.circles.first().is_some_and(on_the_ball),
        "{:?}",
        admitted.circles
    );
}

/// A ball lit from straight above whose unlit lower half has the grey of the floor behind it:
/// only its lit cap stands out, and the cap reads as a smaller circle through the ball's upper
/// rim and its terminator. The full-frame search must still find the ball's own circle: it
/// grows the refused cap, or a coarse candidate no full-resolution peak confirmed. Without
/// growing, 3 of these 12 balls are missed, and growing only the refused candidates finds
/// none of the three: their caps were never confirmed at full resolution.
#[test]
fn a_ball_whose_lower_half_is_as_dark_as_the_floor_is_found_by_its_own_circle() {
    let mut found = 0;
    let trials = 12;
    for seed in 0..trials {
        let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
        let floor = 70.0;
        let background = Background {
            base: floor,
            gradient: (0.0, 0.0),
            waves: Vec::new(),
            rects: Vec::new(),
        };
        let (x, y) = (rng.random_range(40.0..88.0), rng.random_range(30.0..66.0));
        let r = rng.random_range(11.0..16.0);
        let ball = Ball {
            x_px: x,
            y_px: y,
            radius_px: r,
            blur_px: (0.0, 0.0),
            // From above the ball (−y in the image), a little from the camera's side.
            light: (0.0, -1.0, 0.2),
            diffuse: 90.0,
            ambient: floor,
        };
        let conditions = Conditions {
            noise_sigma: 2.0,
            gain: 1.0,
        };
        let pixels = render(&mut rng, 128, 96, &background, &[ball], &conditions);
        let image = GreyImage::new(&pixels, 128, 96, 128).unwrap();
        let config = DetectorConfig {
            radius_min_px: 6,
            radius_max_px: 20,
            ..common::circles()
        };
        let mut sut = Detector::new(config, 128, 96).unwrap();
        let best = sut.detect(&image, 0).unwrap().circles.first().copied();
        eprintln!("seed {seed}: ball ({x:.2}, {y:.2}) r {r:.2}: {best:?}");
        if best
            .is_some_and(|c| (c.x_px - x).hypot(c.y_px - y) < 1.0 && (c.radius_px - r).abs() < 1.0)
        {
            found += 1;
        }
    }
    assert_eq!(found, trials, "{found} of {trials} balls found");
}
