//! `monocatch eval --report DIR`: the campaign as a page, `DIR/index.html`, with the catch
//! table and SVG figures after the paper's section VIII: the paths of one throw of each class
//! (Fig. 14), the true and predicted ball against time (Fig. 15), the catch points and the
//! gripper's paths (Fig. 16), the detector's time per frame (Fig. 12) and its distance error with
//! and without the sub-pixel step (Fig. 11, measured here on rendered frames).

mod plots;
mod subpixel;

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;

use super::lockstep::{LockstepConfig, ThrowRecord, ThrowSeries};

/// The page's file name in the report directory.
pub const INDEX: &str = "index.html";

/// What the report shows of a campaign.
pub struct Campaign<'a> {
    /// The catch table, as `monocatch eval` printed it.
    pub table: &'a str,
    /// Every throw, with its [`ThrowSeries`].
    pub records: &'a [ThrowRecord],
    /// How the throws were run (the detector, camera and scene of Fig. 11 too).
    pub config: &'a LockstepConfig,
    /// How the throws ran.
    pub mode: Mode,
}

/// How a campaign's throws ran.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// On one virtual clock, on `jobs` threads side by side: they share the cores the
    /// detection times of Fig. 12 were measured on.
    Lockstep {
        /// Threads.
        jobs: usize,
    },
    /// As separate processes under the supervisor, in real time.
    Realtime,
}

/// One figure of the page.
struct Figure {
    file: String,
    caption: String,
    svg: String,
    /// Whether it takes the page's whole width (two panels side by side).
    wide: bool,
}

/// Creates the report directory and checks that a file can be written there.
///
/// # Errors
/// A directory that cannot be created or written to, named.
pub fn create_dir(dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create the report directory {}", dir.display()))?;
    write_file(
        &dir.join(INDEX),
        "<!doctype html><title>monocatch report</title><p>The campaign is running.</p>\n",
    )
}

fn write_file(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// Writes the figures and `index.html` of `campaign` into `dir`.
///
/// # Errors
/// A figure that cannot be drawn or a file that cannot be written, named.
pub fn write(dir: &Path, campaign: &Campaign<'_>) -> anyhow::Result<()> {
    let shown = shown_throws(campaign.records);
    let mut sections = String::new();
    let mut figures = Vec::new();
    for (record, series) in &shown {
        let name = format!(
            "throw {} ({}, {})",
            record.index, record.class, record.outcome
        );
        let first = figures.len();
        figures.push(Figure {
            file: format!("fig14-throw{}.svg", record.index),
            caption: format!(
                "Fig. 14, {name}: the true ball (green tube), the path the estimator predicts at its \
                 final estimate (in its last state when none was final) from its first \
                 detection (blue) and the grasp centre (red), from the \
                 release to the cell's judgement and the follow-through after it."
            ),
            svg: plots::paths_3d(&format!("Fig. 14: {name}"), series)?,
            wide: false,
        });
        figures.push(Figure {
            file: format!("fig15-throw{}.svg", record.index),
            caption: format!(
                "Fig. 15, {name}: the true ball (green) and the prediction of Fig. 14 (blue) \
                 against time, world frame (m)."
            ),
            svg: plots::time_histories(&format!("Fig. 15: {name}"), series)?,
            wide: false,
        });
        figures.push(Figure {
            file: format!("fig16-throw{}.svg", record.index),
            caption: format!(
                "Fig. 16, {name}: the catch point of every estimate the controller received \
                 (crosses, first blue to last red; the large black cross is the final one, or \
                 the last when none was final, labelled with its measurements), the camera position the controller aimed for \
                 in each cycle (dashed; the controller exposes no more of its planned path), the \
                 camera's and the grasp centre's actual paths up to the judgement, and the true \
                 ball at the final catch time (orange disc, to scale)."
            ),
            svg: plots::catch_points(&format!("Fig. 16: {name}"), series)?,
            wide: true,
        });
        let _ = writeln!(sections, "<h2>{}</h2>", escape(&capitalised(&name)));
        sections.push_str(&figure_grid(&figures[first..]));
    }

    let detector_first = figures.len();
    if let Some((record, series)) = shown.first() {
        let build = if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        };
        let measured = match campaign.mode {
            Mode::Lockstep { jobs } => format!(
                "the wall time of each detector call, measured around the detector library in \
                 this {build} build with {jobs} throw(s) running side by side"
            ),
            Mode::Realtime => "the processing time the detector process stamped on each \
                               detection, in real time"
                .to_owned(),
        };
        figures.push(Figure {
            file: "fig12.svg".to_string(),
            caption: format!(
                "Fig. 12, throw {} ({}): {measured}, on the frames exposed from the release to \
                 the judgement, against the true distance from the camera to the ball, with the \
                 140 fps frame period (dashed). The paper's separate time of the sub-pixel step \
                 is not measured, the detector does not expose it.",
                record.index, record.class
            ),
            svg: plots::detection_times(
                &format!("Fig. 12: detection time, throw {}", record.index),
                &series.detections,
            )?,
            wide: false,
        });
    }
    let config = campaign.config;
    let errors = subpixel::measure(&config.detector, &config.camera, &config.scene)?;
    figures.push(Figure {
        file: "fig11.svg".to_string(),
        caption: "Fig. 11: a still ball rendered at 15 distances 30 cm apart (4 frames each, \
                  its image at different sub-pixel places near the image centre), its distance \
                  recovered from the detected radius, with the sub-pixel refinement (green) and \
                  with the integer circle of the search alone (red); the mean error, normalised \
                  to the ball's radius."
            .to_string(),
        svg: plots::subpixel_errors(&errors)?,
        wide: false,
    });
    let _ = writeln!(sections, "<h2>Detector</h2>");
    sections.push_str(&figure_grid(&figures[detector_first..]));
    sections.push_str(&subpixel_table(&errors));

    let summary_first = figures.len();
    figures.push(Figure {
        file: "error-by-time-to-catch.svg".to_string(),
        caption: "The catch point error of every estimate the controller received, against the \
                  time left to its estimated catch; those flagged final in red."
            .to_string(),
        svg: plots::error_by_time_to_catch(campaign.records)?,
        wide: false,
    });
    let summary_figures = figure_grid(&figures[summary_first..]);

    for figure in &figures {
        write_file(&dir.join(&figure.file), &figure.svg)?;
    }
    let page = page(campaign, &summary_figures, &sections);
    write_file(&dir.join(INDEX), &page)
}

/// The throws drawn: of each class thrown, the first caught, or the first.
fn shown_throws(records: &[ThrowRecord]) -> Vec<(&ThrowRecord, &ThrowSeries)> {
    ["flying", "bouncing", "rolling"]
        .into_iter()
        .filter_map(|class| {
            let of_class = || {
                records
                    .iter()
                    .filter(move |r| r.class == class && r.series.is_some())
            };
            let record = of_class()
                .find(|r| r.outcome == "caught")
                .or_else(|| of_class().next())?;
            Some((record, record.series.as_ref()?))
        })
        .collect()
}

fn capitalised(text: &str) -> String {
    let mut chars = text.chars();
    chars
        .next()
        .map(|first| first.to_uppercase().chain(chars).collect())
        .unwrap_or_default()
}

/// `text` safe inside HTML elements and attribute values.
fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn figure_grid(figures: &[Figure]) -> String {
    let mut html = String::from("<div class=\"grid\">\n");
    for figure in figures {
        let _ = writeln!(
            html,
            "<figure{}><img src=\"{}\" alt=\"{}\"><figcaption>{}</figcaption></figure>",
            if figure.wide { " class=\"wide\"" } else { "" },
            escape(&figure.file),
            escape(&figure.file),
            escape(&figure.caption)
        );
    }
    html.push_str("</div>\n");
    html
}

fn subpixel_table(errors: &[subpixel::DistanceError]) -> String {
    let cell = |v: Option<f64>| v.map_or("not found".to_string(), |v| format!("{v:.3}"));
    let mut html = String::from(
        "<table><tr><th>distance (m)</th><th>radius (px)</th>\
         <th>|error|/R refined</th><th>|error|/R integer</th>\
         <th>radius error refined (px)</th><th>radius error integer (px)</th></tr>\n",
    );
    for e in errors {
        let _ = writeln!(
            html,
            "<tr><td>{:.1}</td><td>{:.2}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            e.distance_m,
            e.radius_px,
            cell(e.refined),
            cell(e.integer),
            cell(e.refined_radius_error_px),
            cell(e.integer_radius_error_px)
        );
    }
    html.push_str("</table>\n");
    html
}

fn throws_table(records: &[ThrowRecord]) -> String {
    let mut html = String::from(
        "<table><tr><th>throw</th><th>class</th><th>outcome</th><th>reachable</th>\
         <th>estimated class</th><th>final catch point error (cm)</th>\
         <th>frames with ball / taken</th><th>outliers rejected</th></tr>\n",
    );
    for r in records {
        let _ = writeln!(
            html,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>\
             <td>{} / {}</td><td>{} of {}</td></tr>",
            r.index,
            r.class,
            escape(r.outcome),
            if r.reachable { "yes" } else { "no" },
            r.estimated_class.unwrap_or("—"),
            r.final_catch_point_error_m
                .map_or("—".to_string(), |e| format!("{:.1}", e * 100.0)),
            r.frames_with_ball,
            r.frames,
            r.measurements_rejected,
            r.measurements_used + r.measurements_rejected
        );
    }
    html.push_str("</table>\n");
    html
}

/// The whole page. Its script marks the body with how many images loaded, for a headless
/// browser to read back.
fn page(campaign: &Campaign<'_>, summary_figures: &str, sections: &str) -> String {
    format!(
        r#"<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>monocatch catch campaign</title>
<style>
body {{ font-family: sans-serif; margin: 1.5em; max-width: 1240px; color: #222; }}
pre {{ background: #f4f4f4; padding: 0.8em; font-size: 14px; }}
.grid {{ display: flex; flex-wrap: wrap; gap: 12px; }}
figure {{ margin: 0; flex: 1 1 560px; max-width: 600px; }}
figure.wide {{ flex-basis: 100%; max-width: 1140px; }}
figure img {{ width: 100%; border: 1px solid #ddd; }}
figcaption {{ font-size: 13px; }}
table {{ border-collapse: collapse; font-size: 13px; margin: 0.8em 0; }}
td, th {{ border: 1px solid #ccc; padding: 2px 8px; text-align: right; }}
</style>
</head>
<body data-images="pending">
<h1>monocatch catch campaign: {throws} throws</h1>
<p>{mode}. World frame: z up, x towards the thrower, y along the linear track; times are after
the ball's release.</p>
<h2>Catch table</h2>
<pre>{table}</pre>
{summary_figures}
<h2>Throws</h2>
{throws_table}
{sections}
<script>
window.addEventListener("load", () => {{
  const images = Array.from(document.images);
  const loaded = images.filter((image) => image.complete && image.naturalWidth > 0).length;
  document.body.dataset.imagesLoaded = loaded + "/" + images.length;
  document.body.dataset.images = loaded === images.length ? "loaded" : "failed";
}});
</script>
</body>
</html>
"#,
        throws = campaign.records.len(),
        mode = match campaign.mode {
            Mode::Lockstep { .. } => {
                "Lockstep campaign of the simulated cell (<code>monocatch eval</code>): the cell, \
                 the camera, the detector, the estimator and the controller on one virtual clock"
            }
            Mode::Realtime => {
                "Real-time campaign of the simulated cell (<code>monocatch eval --realtime</code>): \
                 the world, the simulated camera, the detector, the estimator and the controller as \
                 separate processes under the supervisor, graded from the cell's ground truth; the \
                 controller's planned path is not on the bus, so Fig. 16 has none, and the \
                 estimator's predicted path is not either, so Fig. 14 and 15 have none"
            }
        },
        table = escape(campaign.table),
        throws_table = throws_table(campaign.records),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_escaped_for_html() {
        assert_eq!(
            escape("a < b & \"c\" > d"),
            "a &lt; b &amp; &quot;c&quot; &gt; d"
        );
        assert_eq!(capitalised("throw 3"), "Throw 3");
    }
}
