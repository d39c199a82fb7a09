//! The detector process finds a ball drawn in image files that the grabber streams, one
//! detection per frame, to within half a pixel of the drawn centre and radius; `monocatch
//! detect` finds it in the same files.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use monocatch_e2e::{Process, TIMEOUT, binary, unique_domain};
use shared_types::bus::Bus;
use shared_types::messages::{Detection, SearchKind, Stage};
use shared_types::services::DETECTIONS;

const WIDTH: usize = 160;
const HEIGHT: usize = 120;
/// Sub-samples per pixel along each axis when drawing.
const SUPERSAMPLING: usize = 8;

/// The disc drawn in frame `k`: centre x, centre y, radius (px). It moves and grows steadily,
/// as a ball approaching the camera, so the detector tracks it through its window.
fn ball(k: usize) -> (f64, f64, f64) {
    let k = k as f64;
    (52.3 + 7.4 * k, 41.7 + 4.9 * k, 11.2 + 0.45 * k)
}

/// Grey level of the textured background at (x, y): smooth shading plus fine hashed noise.
fn background(x: f64, y: f64, seed: u64) -> f64 {
    let (xi, yi) = (x.floor() as i64 as u64, y.floor() as i64 as u64);
    let mut h =
        xi.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ yi.wrapping_mul(0xC2B2_AE3D_27D4_EB4F) ^ seed;
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 32;
    let noise = (h % 9) as f64 - 4.0;
    70.0 + 18.0 * (x / 13.0).sin() * (y / 17.0).cos() + 0.15 * x + noise
}

/// A `WIDTH`×`HEIGHT` image of a bright disc on the background, each pixel the mean of its
/// sub-samples; pixel (i, j) covers [i − ½, i + ½] × [j − ½, j + ½].
fn render(k: usize) -> Vec<u8> {
    let (cx, cy, r) = ball(k);
    let n = SUPERSAMPLING;
    let mut pixels = Vec::with_capacity(WIDTH * HEIGHT);
    for j in 0..HEIGHT {
        for i in 0..WIDTH {
            let mut sum = 0.0;
            for sy in 0..n {
                for sx in 0..n {
                    let x = i as f64 - 0.5 + (sx as f64 + 0.5) / n as f64;
                    let y = j as f64 - 0.5 + (sy as f64 + 0.5) / n as f64;
                    sum += if (x - cx).hypot(y - cy) <= r {
                        200.0
                    } else {
                        background(i as f64, j as f64, k as u64)
                    };
                }
            }
            pixels.push((sum / (n * n) as f64).round().clamp(0.0, 255.0) as u8);
        }
    }
    pixels
}

/// Writes `count` frames as binary PGM (P5) files into a fresh directory.
fn write_frames(test: &str, count: usize) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("monocatch-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create the image directory");
    for k in 0..count {
        let mut bytes = format!("P5\n{WIDTH} {HEIGHT}\n255\n").into_bytes();
        bytes.extend(render(k));
        std::fs::write(frame_path(&dir, k), bytes).expect("write a frame");
    }
    dir
}

fn frame_path(dir: &Path, k: usize) -> PathBuf {
    dir.join(format!("frame-{k:03}.pgm"))
}

fn assert_near_truth(k: usize, x: f64, y: f64, r: f64) {
    let (tx, ty, tr) = ball(k);
    assert!(
        (x - tx).abs() <= 0.5 && (y - ty).abs() <= 0.5 && (r - tr).abs() <= 0.5,
        "frame {k}: found ({x:.2}, {y:.2}) r {r:.2}, drawn ({tx:.2}, {ty:.2}) r {tr:.2}"
    );
}

#[test]
fn every_streamed_frame_gets_one_detection_of_the_drawn_ball() {
    const FRAMES: usize = 6;
    let dir = write_frames("stream", FRAMES);
    let domain = unique_domain("detector-stream");
    // A slow camera, so even a loaded machine searches every frame before the next arrives.
    let cell = dir.join("cell.toml");
    std::fs::write(&cell, "[camera]\nframe_rate_hz = 5.0\n").expect("write the cell config");
    // The detector is told the camera the frames come from (their size and pinhole).
    let lens = dir.join("detector.toml");
    std::fs::write(
        &lens,
        format!(
            "[camera]\nwidth_px = {WIDTH}\nheight_px = {HEIGHT}\nprincipal_x_px = {}\nprincipal_y_px = {}\n",
            0.5 * (WIDTH as f64 - 1.0),
            0.5 * (HEIGHT as f64 - 1.0)
        ),
    )
    .expect("write the detector config");

    let mut detector = Process::start(
        "monocatch-detector",
        &domain,
        &["--config", lens.to_str().expect("a UTF-8 path")],
    );
    detector.wait_for_line("subscribed");
    let bus = Bus::open(&domain, "detector-stream-test").expect("open the bus");
    let detections = bus.subscriber(&DETECTIONS, 64).expect("subscribe");
    let grabber = Process::start(
        "monocatch-grabber",
        &domain,
        &[
            "--config",
            cell.to_str().expect("a UTF-8 path"),
            "--source",
            "files",
            "--images",
            dir.to_str().expect("a UTF-8 path"),
            "--frames",
            &FRAMES.to_string(),
        ],
    );

    let mut received: Vec<Detection> = Vec::new();
    let deadline = Instant::now() + TIMEOUT;
    while received.len() < FRAMES && Instant::now() < deadline {
        if let Some(detection) = detections
            .wait(Duration::from_millis(200))
            .expect("wait for detections")
        {
            received.push(detection);
        }
    }
    assert!(grabber.wait().0.success(), "the grabber ran to its end");
    // Any detection beyond one per frame would be here by now.
    std::thread::sleep(Duration::from_millis(500));
    while let Some(extra) = detections.receive().expect("receive") {
        received.push(extra);
    }
    detector.terminate();
    assert!(
        detector.wait().0.success(),
        "the detector stops cleanly on SIGTERM"
    );

    let sequences: Vec<u64> = received.iter().map(|d| d.frame_sequence).collect();
    assert_eq!(sequences, (0..FRAMES as u64).collect::<Vec<_>>());
    for (k, detection) in received.iter().enumerate() {
        let best = detection
            .best()
            .unwrap_or_else(|| panic!("frame {k}: no ball found"));
        assert_near_truth(k, best.centre_x_px, best.centre_y_px, best.radius_px);
        let stamps = detection.trace.stage(Stage::Detector);
        assert!(stamps.received_nanos > 0 && stamps.emitted_nanos >= stamps.received_nanos);
        assert!(detection.trace.stage(Stage::Grabber).emitted_nanos > 0);
        assert_eq!(
            detection.exposure_end_nanos,
            detection.trace.exposure_end_nanos
        );
        let kind = SearchKind::try_from(detection.search_kind).expect("a known search kind");
        let region = detection.search_region;
        if kind == SearchKind::TrackingWindow {
            // The window holds the ball it found.
            assert!(
                f64::from(region.x) <= best.centre_x_px - best.radius_px
                    && best.centre_x_px + best.radius_px <= f64::from(region.x + region.width)
                    && f64::from(region.y) <= best.centre_y_px - best.radius_px
                    && best.centre_y_px + best.radius_px <= f64::from(region.y + region.height),
                "frame {k}: ball outside the window {region:?}"
            );
        } else {
            assert_eq!((region.width, region.height), (WIDTH as u32, HEIGHT as u32));
        }
    }
    // Past the first detection, the ball moves little enough to be tracked in its window.
    assert_eq!(
        SearchKind::try_from(received[FRAMES - 1].search_kind),
        Ok(SearchKind::TrackingWindow)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn detect_json_finds_the_drawn_ball_and_names_an_unreadable_file() {
    const FRAMES: usize = 3;
    let dir = write_frames("detect", FRAMES);
    let missing = dir.join("missing.pgm");
    let mut args: Vec<PathBuf> = (0..FRAMES).map(|k| frame_path(&dir, k)).collect();
    args.insert(1, missing.clone());
    let output = Command::new(binary("monocatch"))
        .arg("detect")
        .arg("--json")
        .args(&args)
        .output()
        .expect("run monocatch detect");
    assert!(
        !output.status.success(),
        "an unreadable file fails the command"
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains(&missing.display().to_string()), "{stderr}");

    let stdout = String::from_utf8(output.stdout).expect("UTF-8 output");
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|line| serde_json::from_str(line).unwrap_or_else(|e| panic!("{line}: {e}")))
        .collect();
    assert_eq!(lines.len(), FRAMES, "one line per readable image: {stdout}");
    for (k, line) in lines.iter().enumerate() {
        assert_eq!(line["image"], frame_path(&dir, k).display().to_string());
        let best = &line["circles"][0];
        let value = |key: &str| {
            best[key]
                .as_f64()
                .unwrap_or_else(|| panic!("{key} in {line}"))
        };
        assert_near_truth(k, value("x"), value("y"), value("r"));
        let scores: Vec<f64> = line["circles"]
            .as_array()
            .expect("a circle list")
            .iter()
            .map(|c| c["score"].as_f64().expect("a score"))
            .collect();
        assert!(
            scores.windows(2).all(|w| w[0] >= w[1]),
            "best first: {scores:?}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
