//! The report's figures, drawn as SVG text with plotters. Its SVG backend writes text as SVG
//! `<text>` for the browser to set, so no font is read here (plotters' `ttf` feature, which
//! would need fontconfig, stays off).

use plotters::coord::Shift;
use plotters::prelude::*;

use super::subpixel::DistanceError;
use crate::eval::lockstep::{DetectionTiming, ThrowRecord, ThrowSeries, TimedPoint};

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

const TRUTH: RGBColor = RGBColor(44, 160, 44);
const ESTIMATE: RGBColor = RGBColor(31, 119, 180);
const GRIPPER: RGBColor = RGBColor(214, 39, 40);
const CAMERA: RGBColor = RGBColor(127, 127, 127);
const PLANNED: RGBColor = RGBColor(255, 127, 14);
const FONT: &str = "sans-serif";
/// The camera's frame period at 140 fps (ms): the detector's budget.
const FRAME_PERIOD_MS: f64 = 1000.0 / 140.0;

/// Draws with `draw` on a white `size` (px) canvas and gives the SVG text.
fn svg(
    size: (u32, u32),
    draw: impl FnOnce(&Area<'_>) -> anyhow::Result<()>,
) -> anyhow::Result<String> {
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        root.fill(&WHITE)?;
        draw(&root)?;
        root.present()?;
    }
    Ok(text)
}

/// The range of `values` widened by `pad` of its span on each side; (0, 1) when empty, and a
/// span of at least `min_span` so a constant does not collapse the axis.
fn range(values: impl IntoIterator<Item = f64>, pad: f64, min_span: f64) -> (f64, f64) {
    let (lo, hi) = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return (0.0, 1.0);
    }
    let mid = 0.5 * (lo + hi);
    let half = (0.5 * (hi - lo)).max(0.5 * min_span) * (1.0 + 2.0 * pad);
    (mid - half, mid + half)
}

/// Widens the ranges so that a metre is as long along x as along y on a plot of
/// `width_px` × `height_px`.
fn equal_aspect(x: (f64, f64), y: (f64, f64), width_px: f64, height_px: f64) -> [(f64, f64); 2] {
    let per_px = ((x.1 - x.0) / width_px).max((y.1 - y.0) / height_px);
    let widen = |(lo, hi): (f64, f64), px: f64| {
        let mid = 0.5 * (lo + hi);
        (mid - 0.5 * per_px * px, mid + 0.5 * per_px * px)
    };
    [widen(x, width_px), widen(y, height_px)]
}

/// `value` with `decimals` decimals, without the sign of a value that rounds to zero.
fn fixed(value: f64, decimals: usize) -> String {
    let text = format!("{value:.decimals$}");
    match text.strip_prefix('-') {
        Some(unsigned) if unsigned.chars().all(|c| c == '0' || c == '.') => unsigned.to_string(),
        _ => text,
    }
}

fn positions(path: &[TimedPoint]) -> impl Iterator<Item = [f64; 3]> + Clone + '_ {
    path.iter().map(|p| p.position_in_world_m)
}

/// The true ball nearest in time to `time_s`.
fn ball_at(series: &ThrowSeries, time_s: f64) -> Option<[f64; 3]> {
    series
        .ball_in_world
        .iter()
        .min_by(|a, b| {
            (a.time_s - time_s)
                .abs()
                .total_cmp(&(b.time_s - time_s).abs())
        })
        .map(|p| p.position_in_world_m)
}

/// Fig. 14: the true ball, the final estimated path and the grasp centre in 3-D.
pub fn paths_3d(title: &str, series: &ThrowSeries) -> anyhow::Result<String> {
    let all = positions(&series.ball_in_world)
        .chain(positions(&series.predicted_ball_in_world))
        .chain(positions(&series.grasp_centre_in_world));
    // Each axis on its own scale, as in the paper: a throw is long and low, and one scale
    // would flatten it to a line.
    let ranges: Vec<(f64, f64)> = (0..3)
        .map(|axis| range(all.clone().map(|p| p[axis]), 0.03, 0.5))
        .collect();
    let cube = |(lo, hi): (f64, f64)| lo..hi;
    // plotters' 3-D charts have y up: world z is drawn as their y.
    let to_chart = |p: [f64; 3]| (p[0], p[2], p[1]);
    svg((600, 520), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 20))
            .margin(10)
            .build_cartesian_3d(cube(ranges[0]), cube(ranges[2]), cube(ranges[1]))?;
        chart.with_projection(|mut projection| {
            projection.yaw = 0.6;
            projection.pitch = 0.3;
            projection.scale = 0.9;
            projection.into_matrix()
        });
        // Each tick names its axis: plotters' 3-D axes carry no titles.
        let decimals = |(lo, hi): (f64, f64)| if hi - lo < 1.5 { 2 } else { 1 };
        let (dx, dy, dz) = (
            decimals(ranges[0]),
            decimals(ranges[1]),
            decimals(ranges[2]),
        );
        let x_tick = |v: &f64| format!("x {}", fixed(*v, dx));
        let y_tick = |v: &f64| format!("y {}", fixed(*v, dy));
        let z_tick = |v: &f64| format!("z {}", fixed(*v, dz));
        chart
            .configure_axes()
            .light_grid_style(BLACK.mix(0.08))
            .max_light_lines(2)
            .x_labels(6)
            .y_labels(6)
            .z_labels(5)
            .x_formatter(&x_tick)
            .y_formatter(&z_tick)
            .z_formatter(&y_tick)
            .label_style((FONT, 12))
            .draw()?;
        chart
            .draw_series(LineSeries::new(
                positions(&series.ball_in_world).map(to_chart),
                TRUTH.mix(0.35).stroke_width(8),
            ))?
            .label("ball (truth)")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], TRUTH.stroke_width(4)));
        chart
            .draw_series(LineSeries::new(
                positions(&series.predicted_ball_in_world).map(to_chart),
                ESTIMATE.stroke_width(2),
            ))?
            .label("final estimate")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], ESTIMATE.stroke_width(2)));
        chart
            .draw_series(LineSeries::new(
                positions(&series.grasp_centre_in_world).map(to_chart),
                GRIPPER.stroke_width(2),
            ))?
            .label("grasp centre")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], GRIPPER.stroke_width(2)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK.mix(0.3))
            .label_font((FONT, 13))
            .draw()?;
        Ok(())
    })
}

/// Fig. 15: x, y and z of the true ball and of the final estimate's prediction against time.
pub fn time_histories(title: &str, series: &ThrowSeries) -> anyhow::Result<String> {
    let times = series
        .ball_in_world
        .iter()
        .chain(&series.predicted_ball_in_world)
        .map(|p| p.time_s);
    let (t0, t1) = range(times, 0.02, 0.1);
    svg((600, 520), |root| {
        let root = root.titled(title, (FONT, 20))?;
        let panels = root.split_evenly((3, 1));
        for (axis, (panel, name)) in panels.iter().zip(["x (m)", "y (m)", "z (m)"]).enumerate() {
            let values = series
                .ball_in_world
                .iter()
                .chain(&series.predicted_ball_in_world)
                .map(|p| p.position_in_world_m[axis]);
            let (lo, hi) = range(values, 0.08, 0.2);
            let mut chart = ChartBuilder::on(panel)
                .margin(6)
                .x_label_area_size(if axis == 2 { 36 } else { 20 })
                .y_label_area_size(56)
                .build_cartesian_2d(t0..t1, lo..hi)?;
            chart
                .configure_mesh()
                .light_line_style(BLACK.mix(0.05))
                .x_labels(8)
                .y_labels(4)
                .x_desc(if axis == 2 {
                    "time after release (s)"
                } else {
                    ""
                })
                .y_desc(name)
                .label_style((FONT, 12))
                .draw()?;
            let at = |p: &TimedPoint| (p.time_s, p.position_in_world_m[axis]);
            chart
                .draw_series(LineSeries::new(
                    series.ball_in_world.iter().map(at),
                    TRUTH.mix(0.35).stroke_width(7),
                ))?
                .label("truth")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], TRUTH.stroke_width(4)));
            chart
                .draw_series(LineSeries::new(
                    series.predicted_ball_in_world.iter().map(at),
                    ESTIMATE.stroke_width(2),
                ))?
                .label("final estimate")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], ESTIMATE.stroke_width(2)));
            if axis == 0 {
                chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::UpperRight)
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK.mix(0.3))
                    .label_font((FONT, 12))
                    .draw()?;
            }
        }
        Ok(())
    })
}

/// Fig. 16: each estimate's catch point (coloured from the first, blue, to the last, red), the
/// camera position the controller aimed for, the camera's and the grasp centre's paths, and the
/// true ball at the final catch time, seen from the side (x–z) and from the thrower (y–z).
pub fn catch_points(title: &str, series: &ThrowSeries) -> anyhow::Result<String> {
    const PANEL: (u32, u32) = (560, 500);
    const LABELS_PX: (u32, u32) = (40, 56);
    const MARGIN_PX: u32 = 10;
    let final_point = series.final_catch_point();
    let ball = final_point.and_then(|c| ball_at(series, c.catch_time_s));
    // The paths until the ball is judged: after it, the follow-through would take the scale.
    let until_s = series.judged_s.unwrap_or(f64::INFINITY);
    let before = |path: &[TimedPoint]| -> Vec<[f64; 3]> {
        path.iter()
            .take_while(|p| p.time_s <= until_s)
            .map(|p| p.position_in_world_m)
            .collect()
    };
    let (grasp, camera, planned) = (
        before(&series.grasp_centre_in_world),
        before(&series.camera_in_world),
        before(&series.planned_camera_in_world),
    );
    let count = series.catch_points.len().max(2) as f64;
    let sequence_colour = |k: usize| HSLColor(0.66 * (1.0 - k as f64 / (count - 1.0)), 0.8, 0.45);
    svg((2 * PANEL.0, PANEL.1 + 30), |root| {
        let root = root.titled(title, (FONT, 20))?;
        let (side, front) = root.split_horizontally(PANEL.0);
        for (area, horizontal, name) in [(side, 0, "x (m)"), (front, 1, "y (m)")] {
            let view = |p: &[f64; 3]| (p[horizontal], p[2]);
            let points = grasp
                .iter()
                .chain(&camera)
                .chain(&planned)
                .map(view)
                .chain(
                    series
                        .catch_points
                        .iter()
                        .map(|c| view(&c.catch_point_in_world_m)),
                )
                .chain(ball.iter().map(view));
            let (h_values, v_values): (Vec<f64>, Vec<f64>) = points.unzip();
            let [h_range, v_range] = equal_aspect(
                range(h_values, 0.05, 0.3),
                range(v_values, 0.05, 0.3),
                f64::from(PANEL.0 - LABELS_PX.1 - 2 * MARGIN_PX),
                f64::from(PANEL.1 - 30 - LABELS_PX.0 - 2 * MARGIN_PX),
            );
            let mut chart = ChartBuilder::on(&area)
                .margin(MARGIN_PX)
                .x_label_area_size(LABELS_PX.0)
                .y_label_area_size(LABELS_PX.1)
                .build_cartesian_2d(h_range.0..h_range.1, v_range.0..v_range.1)?;
            chart
                .configure_mesh()
                .light_line_style(BLACK.mix(0.05))
                .x_desc(name)
                .y_desc("z (m)")
                .label_style((FONT, 12))
                .draw()?;
            if let Some(ball) = ball {
                let (h, v) = view(&ball);
                let radius_m = series.ball_radius_m;
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        (0..32)
                            .map(|k| {
                                let angle = k as f64 * std::f64::consts::TAU / 32.0;
                                (h + radius_m * angle.cos(), v + radius_m * angle.sin())
                            })
                            .collect::<Vec<_>>(),
                        PLANNED.mix(0.35).filled(),
                    )))?
                    .label("true ball at the final catch time")
                    .legend(|(x, y)| Circle::new((x + 10, y), 5, PLANNED.mix(0.35).filled()));
            }
            chart
                .draw_series(DashedLineSeries::new(
                    planned.iter().map(view),
                    6,
                    4,
                    PLANNED.stroke_width(2),
                ))?
                .label("camera, as the controller aimed")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], PLANNED.stroke_width(2)));
            chart
                .draw_series(LineSeries::new(
                    camera.iter().map(view),
                    CAMERA.stroke_width(2),
                ))?
                .label("camera, actual")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], CAMERA.stroke_width(2)));
            chart
                .draw_series(LineSeries::new(
                    grasp.iter().map(view),
                    GRIPPER.stroke_width(2),
                ))?
                .label("grasp centre, actual")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], GRIPPER.stroke_width(2)));
            chart
                .draw_series(series.catch_points.iter().enumerate().map(|(k, c)| {
                    Cross::new(
                        view(&c.catch_point_in_world_m),
                        4,
                        sequence_colour(k).stroke_width(1),
                    )
                }))?
                .label("catch point of each estimate")
                .legend(|(x, y)| Cross::new((x + 10, y), 4, sequence_colour(0).stroke_width(1)));
            if let Some(last) = final_point {
                let at = view(&last.catch_point_in_world_m);
                chart
                    .draw_series(std::iter::once(
                        EmptyElement::at(at)
                            + Cross::new((0, 0), 9, BLACK.stroke_width(3))
                            + Text::new(
                                format!("{} measurements", last.measurements_used),
                                (12, -18),
                                (FONT, 12),
                            ),
                    ))?
                    .label("final catch point")
                    .legend(|(x, y)| Cross::new((x + 10, y), 6, BLACK.stroke_width(3)));
            }
            if horizontal == 0 {
                chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::UpperLeft)
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK.mix(0.3))
                    .label_font((FONT, 12))
                    .draw()?;
            }
        }
        Ok(())
    })
}

/// Fig. 12: each detect call's wall time against the ball's distance, the full-frame searches
/// apart from the tracking window's, against the 140 fps frame period.
pub fn detection_times(title: &str, detections: &[DetectionTiming]) -> anyhow::Result<String> {
    let ms = |d: &DetectionTiming| d.detect_wall_s * 1e3;
    let (_, far_m) = range(detections.iter().map(|d| d.distance_m), 0.05, 1.0);
    let fastest_ms = detections
        .iter()
        .map(ms)
        .filter(|t| *t > 0.0)
        .fold(FRAME_PERIOD_MS, f64::min);
    let slowest_ms = detections.iter().map(ms).fold(FRAME_PERIOD_MS, f64::max);
    svg((600, 420), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 20))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..far_m, (0.5 * fastest_ms..2.0 * slowest_ms).log_scale())?;
        chart
            .configure_mesh()
            .light_line_style(BLACK.mix(0.05))
            .x_desc("distance from the camera to the ball (m)")
            .y_desc("detection time (ms)")
            .y_label_formatter(&|v| format!("{v:.2}"))
            .label_style((FONT, 12))
            .draw()?;
        chart
            .draw_series(DashedLineSeries::new(
                [(0.0, FRAME_PERIOD_MS), (far_m, FRAME_PERIOD_MS)],
                8,
                5,
                BLACK.stroke_width(1),
            ))?
            .label("frame period at 140 fps (7.14 ms)")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(1)));
        // 0: the tracking window found the ball, 1: the full frame did, 2: no ball found.
        let kind = |d: &DetectionTiming| match (d.found, d.full_frame) {
            (true, false) => 0,
            (true, true) => 1,
            (false, _) => 2,
        };
        let kinds = [
            ("tracking window", TRUTH),
            ("full frame, ball found", GRIPPER),
            ("full frame, no ball found", CAMERA),
        ];
        for (k, (label, colour)) in kinds.into_iter().enumerate() {
            chart
                .draw_series(
                    detections
                        .iter()
                        .filter(|d| kind(d) == k)
                        .map(|d| Circle::new((d.distance_m, ms(d)), 3, colour.filled())),
                )?
                .label(label)
                .legend(move |(x, y)| Circle::new((x + 10, y), 3, colour.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font((FONT, 12))
            .draw()?;
        Ok(())
    })
}

/// Fig. 11: the distance error from the detected radius, normalised to the ball's radius, with
/// and without the sub-pixel refinement.
pub fn subpixel_errors(errors: &[DistanceError]) -> anyhow::Result<String> {
    let (near_m, far_m) = range(errors.iter().map(|e| e.distance_m), 0.05, 1.0);
    let (_, worst) = range(
        errors.iter().flat_map(|e| [e.refined, e.integer]).flatten(),
        0.05,
        0.1,
    );
    svg((600, 420), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption("Fig. 11: distance from the radius", (FONT, 20))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(near_m..far_m, 0.0..worst.max(0.1))?;
        chart
            .configure_mesh()
            .light_line_style(BLACK.mix(0.05))
            .x_desc("distance from the camera (m)")
            .y_desc("|distance error| / ball radius")
            .label_style((FONT, 12))
            .draw()?;
        for (label, colour, pick) in [
            (
                "with sub-pixel refinement",
                TRUTH,
                (|e: &DistanceError| e.refined) as fn(&DistanceError) -> Option<f64>,
            ),
            ("integer circle only", GRIPPER, |e: &DistanceError| {
                e.integer
            }),
        ] {
            let points: Vec<(f64, f64)> = errors
                .iter()
                .filter_map(|e| pick(e).map(|v| (e.distance_m, v)))
                .collect();
            chart.draw_series(LineSeries::new(
                points.iter().copied(),
                colour.stroke_width(2),
            ))?;
            chart
                .draw_series(points.iter().map(|&p| Circle::new(p, 4, colour.filled())))?
                .label(label)
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, colour.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font((FONT, 12))
            .draw()?;
        Ok(())
    })
}

/// The summary's catch point error against time to catch: every graded estimate of the
/// campaign, the final ones marked.
pub fn error_by_time_to_catch(records: &[ThrowRecord]) -> anyhow::Result<String> {
    // Estimates received after their own catch time have nothing left to catch.
    let grades: Vec<_> = records
        .iter()
        .flat_map(|r| &r.estimates)
        .filter(|g| g.time_to_catch_s >= 0.0)
        .collect();
    let (_, latest_s) = range(grades.iter().map(|g| g.time_to_catch_s), 0.02, 0.1);
    let error_cm = |e: f64| (e * 100.0).max(0.01);
    let (small, large) = grades
        .iter()
        .map(|g| error_cm(g.catch_point_error_m))
        .fold((f64::INFINITY, 1.0_f64), |(lo, hi), e| {
            (lo.min(e), hi.max(e))
        });
    let small = if small.is_finite() { small } else { 0.1 };
    svg((600, 420), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption("Catch point error by time to catch", (FONT, 20))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(
                0.0..latest_s.max(0.1),
                (0.5 * small..2.0 * large).log_scale(),
            )?;
        chart
            .configure_mesh()
            .light_line_style(BLACK.mix(0.05))
            .x_desc("time from receipt to the estimated catch (s)")
            .y_desc("catch point error (cm)")
            .y_label_formatter(&|v| format!("{v:.1}"))
            .label_style((FONT, 12))
            .draw()?;
        for (label, is_final, colour, size) in [
            ("estimate", false, ESTIMATE.mix(0.4), 2),
            ("final estimate", true, GRIPPER.mix(1.0), 4),
        ] {
            chart
                .draw_series(grades.iter().filter(|g| g.is_final == is_final).map(|g| {
                    Circle::new(
                        (g.time_to_catch_s, error_cm(g.catch_point_error_m)),
                        size,
                        colour.filled(),
                    )
                }))?
                .label(label)
                .legend(move |(x, y)| Circle::new((x + 10, y), size, colour.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font((FONT, 12))
            .draw()?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_pad_their_values_and_never_collapse() {
        assert_eq!(range([1.0, 3.0], 0.0, 0.0), (1.0, 3.0));
        assert_eq!(range([1.0, 3.0], 0.25, 0.0), (0.5, 3.5));
        assert_eq!(range([2.0], 0.0, 1.0), (1.5, 2.5));
        assert_eq!(range([f64::NAN], 0.0, 1.0), (0.0, 1.0));
        let [x, y] = equal_aspect((0.0, 1.0), (0.0, 1.0), 200.0, 100.0);
        assert_eq!((x, y), ((-0.5, 1.5), (0.0, 1.0)));
        assert_eq!(fixed(-0.001, 2), "0.00");
        assert_eq!(fixed(-0.3, 1), "-0.3");
    }
}
