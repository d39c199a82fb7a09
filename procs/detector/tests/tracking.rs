//! Tracking over a sequence: the window follows a moving, approaching ball, loses it when it
//! leaves, and the full-frame search finds it again; a large ball smeared by its motion is kept.

mod common;

use common::{Background, Ball, Conditions, render};
use detector::{Detector, DetectorConfig, Evaluation, GreyImage, Region, SearchKind};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const W: usize = 256;
const H: usize = 192;
/// 140 frames per second, as the paper's camera (VIII-A).
const FRAME_NANOS: u64 = 1_000_000_000 / 140;

const WHOLE: Region = Region {
    x0: 0,
    y0: 0,
    width: W,
    height: H,
};

/// Whether the ball's disc lies inside `region`.
fn holds(region: &Region, ball: &Ball) -> bool {
    let (x, y, r) = (ball.x_px, ball.y_px, ball.radius_px);
    region.x0 as f64 <= x - r
        && region.y0 as f64 <= y - r
        && x + r <= (region.x0 + region.width) as f64
        && y + r <= (region.y0 + region.height) as f64
}

fn ball_at(k: usize) -> Ball {
    // 3 px per frame to the right and 1 down, growing 0.25 px per frame from 11 px.
    Ball {
        x_px: 40.3 + 3.0 * k as f64,
        y_px: 60.7 + 1.0 * k as f64,
        radius_px: 11.0 + 0.25 * k as f64,
        blur_px: (1.5, 0.5),
        light: (0.3, -0.2, 1.0),
        diffuse: 55.0,
        ambient: 170.0,
    }
}

#[test]
fn window_follows_a_moving_growing_ball_and_full_frame_recovers_it() {
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let background = Background::random(&mut rng, W, H);
    let conditions = Conditions {
        noise_sigma: 2.0,
        gain: 1.0,
    };
    let mut sut = Detector::new(common::circles(), W, H).unwrap();
    let frames = 30;
    for k in 0..frames {
        let ball = ball_at(k);
        let pixels = render(&mut rng, W, H, &background, &[ball], &conditions);
        let image = GreyImage::new(&pixels, W, H, W).unwrap();
        let detection = sut.detect(&image, k as u64 * FRAME_NANOS).unwrap();
        let expected = if k == 0 {
            SearchKind::FullFrame
        } else {
            SearchKind::Window
        };
        assert_eq!(detection.search, expected, "frame {k}");
        if expected == SearchKind::FullFrame {
            assert_eq!(detection.region, WHOLE);
        } else {
            // An odd square of at least the 38 px minimum side, around the ball.
            let region = detection.region;
            assert_eq!(region.width, region.height, "frame {k}: {region:?}");
            assert!(region.width % 2 == 1 && region.width >= 38, "{region:?}");
            assert!(
                holds(&region, &ball),
                "frame {k}: {region:?} misses the ball"
            );
        }
        let best = detection.circles[0];
        let centre_err = (best.x_px - ball.x_px).hypot(best.y_px - ball.y_px);
        assert!(
            centre_err < 0.3,
            "frame {k}: centre off by {centre_err:.3} px"
        );
        assert!((best.radius_px - ball.radius_px).abs() < 0.3, "frame {k}");
    }
    // The ball leaves: the window loses it, the full frame finds nothing.
    let empty = render(&mut rng, W, H, &background, &[], &conditions);
    let image = GreyImage::new(&empty, W, H, W).unwrap();
    let detection = sut.detect(&image, frames as u64 * FRAME_NANOS).unwrap();
    assert_eq!(detection.search, SearchKind::WindowThenFullFrame);
    assert_eq!(
        detection.region, WHOLE,
        "the last search was the whole image"
    );
    assert!(detection.circles.is_empty());
    // It comes back elsewhere: a full-frame search (nothing is tracked) finds it.
    let ball = Ball {
        x_px: 180.4,
        y_px: 120.6,
        radius_px: 12.3,
        ..ball_at(0)
    };
    let pixels = render(&mut rng, W, H, &background, &[ball], &conditions);
    let image = GreyImage::new(&pixels, W, H, W).unwrap();
    let detection = sut
        .detect(&image, (frames as u64 + 1) * FRAME_NANOS)
        .unwrap();
    assert_eq!(detection.search, SearchKind::FullFrame);
    let best = detection.circles[0];
    assert!((best.x_px - ball.x_px).hypot(best.y_px - ball.y_px) < 0.3);
    // Time must not run backwards.
    assert!(sut.detect(&image, 0).is_err());
}

#[test]
fn a_ball_lost_after_growing_beyond_the_first_detections_radii_is_found_again() {
    let mut rng = ChaCha8Rng::seed_from_u64(33);
    let background = Background::random(&mut rng, W, H);
    let conditions = Conditions {
        noise_sigma: 2.0,
        gain: 1.0,
    };
    let config = common::circles();
    let mut sut = Detector::new(config.clone(), W, H).unwrap();
    // Tracked up to 18 px, beyond r⁺ = 14 of the first detection.
    let frames = 29;
    for k in 0..frames {
        let pixels = render(&mut rng, W, H, &background, &[ball_at(k)], &conditions);
        let image = GreyImage::new(&pixels, W, H, W).unwrap();
        assert!(
            !sut.detect(&image, k as u64 * FRAME_NANOS)
                .unwrap()
                .circles
                .is_empty()
        );
    }
    let grown = Ball {
        x_px: 60.4,
        y_px: 140.6,
        ..ball_at(frames)
    };
    assert!(grown.radius_px > config.radius_max_px as f64 + 3.0);
    // It jumps out of the window (the camera turned): the full-frame fallback searches the
    // radii of the ball it lost, and finds it.
    let pixels = render(&mut rng, W, H, &background, &[grown], &conditions);
    let image = GreyImage::new(&pixels, W, H, W).unwrap();
    let detection = sut.detect(&image, frames as u64 * FRAME_NANOS).unwrap();
    assert_eq!(detection.search, SearchKind::WindowThenFullFrame);
    let best = detection
        .circles
        .first()
        .expect("the grown ball is found again");
    assert!(
        (best.x_px - grown.x_px).hypot(best.y_px - grown.y_px) < 0.3,
        "{best:?}"
    );
    assert!((best.radius_px - grown.radius_px).abs() < 0.3, "{best:?}");
    // A search of r⁻..=r⁺ alone, as after a reset, does not find it.
    sut.reset_track();
    let detection = sut
        .detect(&image, (frames as u64 + 1) * FRAME_NANOS)
        .unwrap();
    assert!(
        detection
            .circles
            .iter()
            .all(|c| (c.radius_px - grown.radius_px).abs() > 1.0),
        "{:?}",
        detection.circles
    );
}

#[test]
fn two_balls_give_two_candidates_best_first() {
    let mut rng = ChaCha8Rng::seed_from_u64(32);
    let background = Background::random(&mut rng, W, H);
    let conditions = Conditions {
        noise_sigma: 2.0,
        gain: 1.0,
    };
    let sharp = Ball {
        x_px: 70.2,
        y_px: 90.9,
        radius_px: 12.4,
        blur_px: (0.0, 0.0),
        ..ball_at(0)
    };
    let other = Ball {
        x_px: 185.6,
        y_px: 70.1,
        radius_px: 11.2,
        blur_px: (4.0, 0.0),
        ..ball_at(0)
    };
    let pixels = render(&mut rng, W, H, &background, &[sharp, other], &conditions);
    let image = GreyImage::new(&pixels, W, H, W).unwrap();
    let mut sut = Detector::new(common::circles(), W, H).unwrap();
    let circles = sut.detect_full_frame(&image).unwrap();
    assert_eq!(circles.len(), 2, "{circles:?}");
    assert!(circles[0].score >= circles[1].score, "best first");
    for ball in [sharp, other] {
        let hit = circles.iter().any(|c| {
            (c.x_px - ball.x_px).hypot(c.y_px - ball.y_px) < 0.4
                && (c.radius_px - ball.radius_px).abs() < 0.4
        });
        assert!(hit, "{ball:?} not among {circles:?}");
    }
}

#[test]
fn all_evaluation_paths_give_identical_circles_and_pyramid_agrees_with_full_search() {
    let mut rng = ChaCha8Rng::seed_from_u64(33);
    let mut portable = Detector::new(
        DetectorConfig {
            evaluation: Some(Evaluation::Portable),
            ..common::circles()
        },
        W,
        H,
    )
    .unwrap();
    let mut fastest = Detector::new(common::circles(), W, H).unwrap();
    let mut no_pyramid = Detector::new(
        DetectorConfig {
            pyramid_levels: 0,
            ..common::circles()
        },
        W,
        H,
    )
    .unwrap();
    for k in 0..6 {
        let background = Background::random(&mut rng, W, H);
        let ball = Ball {
            x_px: 60.0 + 25.0 * k as f64 + 0.37,
            y_px: 50.0 + 15.0 * k as f64 + 0.81,
            radius_px: 10.0 + 0.7 * k as f64,
            ..ball_at(0)
        };
        let conditions = Conditions {
            noise_sigma: 3.0,
            gain: 0.8,
        };
        let pixels = render(&mut rng, W, H, &background, &[ball], &conditions);
        let image = GreyImage::new(&pixels, W, H, W).unwrap();
        let a = portable.detect_full_frame(&image).unwrap().to_vec();
        // Every path gives bit-identical circles.
        for evaluation in [Evaluation::Avx2, Evaluation::Avx512] {
            if fastest.set_evaluation(evaluation).is_ok() {
                assert_eq!(a, fastest.detect_full_frame(&image).unwrap(), "frame {k}");
            }
        }
        let c = no_pyramid.detect_full_frame(&image).unwrap();
        assert!(!a.is_empty() && !c.is_empty());
        // Both searches find the ball; the full search may settle on a neighbouring
        // integer circle, which the refinement brings to the same edge.
        assert!((a[0].x_px - c[0].x_px).hypot(a[0].y_px - c[0].y_px) < 0.1);
        assert!((a[0].radius_px - c[0].radius_px).abs() < 0.1);
    }
}

#[test]
fn a_window_at_the_image_border_is_clipped_to_the_image() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let background = Background::random(&mut rng, W, H);
    let conditions = Conditions {
        noise_sigma: 1.0,
        gain: 1.0,
    };
    let ball = Ball {
        x_px: 14.2,
        y_px: 15.6,
        radius_px: 11.5,
        ..ball_at(0)
    };
    let pixels = render(&mut rng, W, H, &background, &[ball], &conditions);
    let image = GreyImage::new(&pixels, W, H, W).unwrap();
    let mut sut = Detector::new(common::circles(), W, H).unwrap();
    assert_eq!(sut.detect(&image, 0).unwrap().search, SearchKind::FullFrame);
    let detection = sut.detect(&image, FRAME_NANOS).unwrap();
    assert_eq!(detection.search, SearchKind::Window);
    let region = detection.region;
    // The square around (14, 16) reaches past the top-left corner: what is left starts at the
    // image's first row and column, and is narrower than the full side.
    assert_eq!((region.x0, region.y0), (0, 0), "{region:?}");
    let side = 2 * (region.x0 + region.width - 14) - 1;
    assert!(region.width < side && region.height < side, "{region:?}");
    assert!(holds(&region, &ball), "{region:?}");
}

#[test]
fn a_large_ball_smeared_by_its_motion_is_refined_near_its_mean_centre() {
    // A ball 1.5 m away rising off a bounce: 45 px, 14 px of vertical blur in one exposure.
    // Along the blur its edge is a ramp 14 px long; the step placement, its levels taken
    // beyond the ramp, finds the middle of it, where the mean silhouette's edge is. The
    // inflection alone, moved along the ramp by the shading, had the centre up to 2.3 px off
    // and the contour fitting a circle only to 0.5–0.85 px; now 0.02–0.35 px and 0.1–0.3 px.
    let mut rng = ChaCha8Rng::seed_from_u64(47);
    let conditions = Conditions {
        noise_sigma: 2.0,
        gain: 1.0,
    };
    let window = |ball: &Ball| detector::SearchWindow {
        x_px: ball.x_px.round() + 3.0,
        y_px: ball.y_px.round() - 2.0,
        side_px: 121,
        radius_min_px: 41,
        radius_max_px: 49,
    };
    let mut kept = 0;
    let mut sut = Detector::new(common::circles(), W, H).unwrap();
    let balls = 20;
    for _ in 0..balls {
        let background = Background::random(&mut rng, W, H);
        let ball = Ball {
            blur_px: (0.0, -14.0),
            ..Ball::random(&mut rng, 128.3, 95.6, 45.0, 0.0)
        };
        let pixels = render(&mut rng, W, H, &background, &[ball], &conditions);
        let image = GreyImage::new(&pixels, W, H, W).unwrap();
        if let Some(best) = sut
            .detect_in_window(&image, &window(&ball))
            .unwrap()
            .first()
        {
            // The ball's (x, y) is its centre at mid-exposure.
            let centre_err = (best.x_px - ball.x_px).hypot(best.y_px - ball.y_px);
            eprintln!(
                "centre {centre_err:.2} px, radius {:.2} px, fit {:?}",
                best.radius_px - ball.radius_px,
                best.fit_residual_px
            );
            assert!(centre_err < 0.5, "{best:?} for {ball:?}");
            assert!((best.radius_px - ball.radius_px).abs() < 0.3, "{best:?}");
            kept += 1;
        }
    }
    eprintln!("kept {kept} of {balls}");
    assert!(kept >= 19, "kept {kept} of {balls}");
}
