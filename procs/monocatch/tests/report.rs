//! `monocatch eval --report DIR` on the fewest consecutive throws of the default scenario that
//! hold every class: the page references exactly the SVG files written, each is an SVG document,
//! and a headless Chromium loads the page with every image decoded.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use world::{Scenario, ThrowClass, ThrowGenerator};

/// Where Debian's `chromium` package puts the browser (`.ci/run` installs it).
const CHROMIUM: &str = "/usr/bin/chromium";
/// A browser that has not exited by then is stuck, not slow: a guard, not a measurement.
const BROWSER_GUARD: Duration = Duration::from_secs(120);

/// A directory of its own under the system's temporary one, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("monocatch-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("a temporary directory");
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The first and the count of the shortest run of consecutive throws holding every class.
fn throws_of_every_class() -> (u64, u64) {
    let generator = ThrowGenerator::new(Scenario::default()).expect("the default scenario");
    let classes: Vec<ThrowClass> = (0..40)
        .map(|i| generator.throw(i).expect("a throw").class)
        .collect();
    let mut best: Option<(u64, u64)> = None;
    for first in 0..classes.len() {
        let mut seen = [false; 3];
        for (offset, class) in classes[first..].iter().enumerate() {
            let slot = match class {
                ThrowClass::Flying => 0,
                ThrowClass::Bouncing => 1,
                ThrowClass::Rolling => 2,
            };
            seen[slot] = true;
            if seen.iter().all(|s| *s) {
                let count = offset as u64 + 1;
                if best.is_none_or(|(_, c)| count < c) {
                    best = Some((first as u64, count));
                }
                break;
            }
        }
    }
    best.expect("every class among the first 40 throws")
}

/// Every `src="…"` of an `<img>` in `html`.
fn image_sources(html: &str) -> Vec<String> {
    html.split("<img ")
        .skip(1)
        .filter_map(|tag| {
            let after = tag.split_once("src=\"")?.1;
            Some(after.split_once('"')?.0.to_string())
        })
        .collect()
}

/// Runs Chromium headless on `page` with `args` and returns what it printed.
fn chromium(profile: &Path, page: &Path, args: &[&str]) -> String {
    assert!(
        Path::new(CHROMIUM).exists(),
        "{CHROMIUM} is missing: install it with `apt-get install -y chromium`"
    );
    let mut child = Command::new(CHROMIUM)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .arg(format!("file://{}", page.display()))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("chromium starts");
    // Read while it runs: a page's DOM can outgrow the pipe's buffer.
    let mut stdout = child.stdout.take().expect("chromium's stdout");
    let reader = std::thread::spawn(move || {
        let mut text = String::new();
        std::io::Read::read_to_string(&mut stdout, &mut text).map(|_| text)
    });
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().expect("chromium's status") {
            break status;
        }
        if started.elapsed() > BROWSER_GUARD {
            let _ = child.kill();
            panic!("chromium did not exit within {BROWSER_GUARD:?}");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(status.success(), "chromium failed: {status:?}");
    reader
        .join()
        .expect("the reader of chromium's output")
        .expect("chromium's output is UTF-8")
}

#[test]
fn the_report_references_every_figure_and_a_browser_loads_them_all() {
    let (first, count) = throws_of_every_class();
    eprintln!("throws {first} to {}", first + count - 1);
    let work = TempDir::new("report-test");
    let dir = work.0.join("report");
    let output = Command::new(env!("CARGO_BIN_EXE_monocatch"))
        .args(["eval", "--jobs", "2", "--first", &first.to_string()])
        .args(["--throws", &count.to_string(), "--report"])
        .arg(&dir)
        .output()
        .expect("monocatch runs");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );

    let page = dir.join("index.html");
    let html = std::fs::read_to_string(&page).expect("index.html");
    // The same catch table as printed.
    let table = stdout
        .lines()
        .find(|l| l.starts_with("all "))
        .expect("table");
    assert!(html.contains(table), "{table:?} not in the page");
    let referenced: BTreeSet<String> = image_sources(&html).into_iter().collect();
    let written: BTreeSet<String> = std::fs::read_dir(&dir)
        .expect("the report directory")
        .map(|entry| {
            entry
                .expect("an entry")
                .file_name()
                .to_string_lossy()
                .into_owned()
        })
        .filter(|name| name.ends_with(".svg"))
        .collect();
    assert_eq!(referenced, written);
    // One Fig. 14, 15 and 16 for a throw of each class, and Fig. 11 and 12.
    for prefix in ["fig14-", "fig15-", "fig16-"] {
        let figures = written.iter().filter(|f| f.starts_with(prefix)).count();
        assert_eq!(figures, 3, "{prefix}: {written:?}");
    }
    assert!(written.contains("fig11.svg") && written.contains("fig12.svg"));
    for name in &written {
        let svg = std::fs::read_to_string(dir.join(name)).expect("an SVG file");
        assert!(
            svg.trim_start().starts_with("<svg")
                && svg.contains("xmlns=\"http://www.w3.org/2000/svg\"")
                && svg.trim_end().ends_with("</svg>"),
            "{name} is not an SVG document"
        );
    }

    // An image the browser cannot decode (malformed SVG) has no natural width: the page's
    // script counts only those that decoded.
    let profile = TempDir::new("report-chromium");
    let dom = chromium(
        &profile.0,
        &page,
        &["--dump-dom", "--virtual-time-budget=5000"],
    );
    let images = referenced.len();
    assert!(
        dom.contains(&format!("data-images-loaded=\"{images}/{images}\""))
            && dom.contains("data-images=\"loaded\""),
        "not every image loaded: {}",
        dom.lines()
            .find(|l| l.contains("<body"))
            .unwrap_or("no body")
    );
}

#[test]
fn an_unwritable_report_directory_fails_before_the_campaign_naming_it() {
    let work = TempDir::new("report-unwritable");
    let file = work.0.join("a-file");
    std::fs::write(&file, "not a directory").expect("a file");
    let output = Command::new(env!("CARGO_BIN_EXE_monocatch"))
        .args(["eval", "--throws", "1", "--report"])
        .arg(file.join("report"))
        .output()
        .expect("monocatch runs");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains("cannot create the report directory")
            && stderr.contains(&file.display().to_string()),
        "{stderr}"
    );
    // Nothing ran: no catch table.
    assert!(String::from_utf8_lossy(&output.stdout).is_empty());
}
