//! End to end: a live grabber and detector recorded, the recorder killed mid-stream, the
//! recording reopened with every frame checked against the test pattern's formula, a replay
//! refused while the grabber runs, and the recorded frames replayed into a fresh detector in a
//! fresh domain giving exactly the recorded detections (the determinism contract); and a
//! recorder killed under the supervisor, restarted in place, continuing the same recording.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use recorder::payload::{decode_frame, decode_message};
use recorder::{Recording, ServiceId};
use shared_types::messages::{Detection, FrameHeader};

/// Generous: the test must pass on a loaded two-core machine; it asserts outcomes, not timing.
const TIMEOUT: Duration = Duration::from_secs(180);

/// Builds the binaries this test starts (a no-op when they are up to date) and returns the
/// directory they are in: the test's own profile directory.
fn binary(name: &str) -> PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    let dir = DIR.get_or_init(|| {
        let exe = std::env::current_exe().expect("the test knows its path");
        let dir = exe
            .parent()
            .and_then(|deps| deps.parent())
            .expect("the test lives in target/<profile>/deps")
            .to_owned();
        let profile = match dir.file_name().and_then(|n| n.to_str()) {
            Some("debug") => "dev".to_owned(),
            Some(other) => other.to_owned(),
            None => panic!("no profile directory above {}", exe.display()),
        };
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
        let status = Command::new(cargo)
            .args(["build", "--bins", "--profile", &profile])
            .args([
                "-p",
                "grabber",
                "-p",
                "detector",
                "-p",
                "recorder",
                "-p",
                "supervisor",
            ])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .status()
            .expect("run cargo build");
        assert!(status.success(), "building the binaries failed");
        dir
    });
    dir.join(name)
}

/// A started process, killed when dropped so a failing test leaves nothing running.
struct Process {
    child: Child,
    lines: Receiver<String>,
    name: String,
}

impl Process {
    fn start(name: &str, domain: &str, args: &[&str]) -> Self {
        let mut child = Command::new(binary(name))
            .args(args)
            .env("MONOCATCH_DOMAIN", domain)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let stdout = child.stdout.take().expect("piped");
        let (sender, lines) = channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if sender.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            child,
            lines,
            name: name.to_owned(),
        }
    }

    fn wait_for_line(&self, needle: &str) -> String {
        let deadline = Instant::now() + TIMEOUT;
        loop {
            match self
                .lines
                .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            {
                Ok(line) if line.contains(needle) => return line,
                Ok(_) => {}
                Err(e) => panic!("{} printed no line with {needle:?}: {e}", self.name),
            }
        }
    }

    /// Waits for the exit; returns whether it succeeded and the lines not read yet.
    fn wait(mut self) -> (bool, Vec<String>) {
        let deadline = Instant::now() + TIMEOUT;
        let status = loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                break status;
            }
            assert!(Instant::now() < deadline, "{} did not exit", self.name);
            std::thread::sleep(Duration::from_millis(20));
        };
        (status.success(), self.lines.try_iter().collect())
    }

    fn signal(&self, signal: nix::sys::signal::Signal) {
        let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
        nix::sys::signal::kill(pid, signal).expect("signal");
    }

    fn kill(mut self) {
        self.child.kill().expect("SIGKILL");
        self.child.wait().expect("reap");
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("recorder-e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The grabber's test pattern, from its documented formula: the byte at column x, row y of
/// frame n is `(x + 3·y + 7·n) mod 251 + (x·y) mod 5`.
fn pattern_value(n: u64, x: u64, y: u64) -> u8 {
    ((x + 3 * y + 7 * n) % 251 + (x * y) % 5) as u8
}

fn assert_pattern(header: &FrameHeader, pixels: &[u8]) {
    let stride = header.stride_bytes as usize;
    for y in 0..header.height as usize {
        for x in 0..header.width as usize {
            let expected = pattern_value(header.sequence, x as u64, y as u64);
            assert_eq!(
                pixels[y * stride + x],
                expected,
                "frame {} pixel ({x}, {y})",
                header.sequence
            );
        }
    }
}

/// What the detector decided for one frame: everything but its own timing stamps.
fn decision(d: &Detection) -> impl PartialEq + core::fmt::Debug {
    (
        d.frame_sequence,
        d.exposure_start_nanos,
        d.exposure_end_nanos,
        d.circles,
        d.circle_count,
        d.search_kind,
        d.search_region,
    )
}

fn detections(recording: &Recording) -> BTreeMap<u64, Detection> {
    (0..recording.len())
        .map(|i| recording.record(i).expect("an intact record"))
        .filter(|r| r.service == ServiceId::Detections)
        .map(|r| {
            let d: Detection = decode_message(r.payload).expect("a detection");
            (d.frame_sequence, d)
        })
        .collect()
}

fn wait_for_records(dir: &Path, service: ServiceId, count: usize) {
    let deadline = Instant::now() + TIMEOUT;
    loop {
        if let Ok(recording) = Recording::open(dir) {
            let found = recording
                .index()
                .iter()
                .filter(|e| e.service == service as u16)
                .count();
            if found >= count {
                return;
            }
        }
        assert!(Instant::now() < deadline, "fewer than {count} records");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_killed_recording_keeps_every_frame_intact_and_its_replay_reproduces_the_detections() {
    let live = format!("mct-record-live-{}", std::process::id());
    let replayed = format!("mct-record-replay-{}", std::process::id());
    let live_dir = scratch("live");
    let replay_dir = scratch("replayed");

    // The live run: detector and recorder subscribed before the first frame.
    let detector = Process::start("monocatch-detector", &live, &[]);
    detector.wait_for_line("subscribed to the frames");
    let out = live_dir.to_str().unwrap();
    let recorder = Process::start(
        "monocatch-record",
        &live,
        &["--out", out, "--services", "frames,detections"],
    );
    recorder.wait_for_line("recording frames,detections");
    let grabber = Process::start("monocatch-grabber", &live, &["--source", "pattern"]);
    wait_for_records(&live_dir, ServiceId::Detections, 150);

    // A replay of frames into the live domain is refused while the grabber publishes them,
    // and the error says why.
    let refused = Command::new(binary("monocatch-replay"))
        .args([out, "--services", "frames", "--as-fast-as-possible"])
        .env("MONOCATCH_DOMAIN", &live)
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("run monocatch-replay");
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success(),
        "a second frame publisher must be refused"
    );
    assert!(stderr.contains("monocatch-grabber"), "{stderr}");

    // Killed mid-stream, as a crash would end it.
    recorder.kill();
    grabber.signal(nix::sys::signal::Signal::SIGTERM);
    detector.signal(nix::sys::signal::Signal::SIGTERM);
    assert!(grabber.wait().0 && detector.wait().0);

    let (recording, tears) = Recording::repair(&live_dir).expect("the killed recording opens");
    assert!(
        tears.len() <= 1,
        "at most the record in flight is torn: {tears:?}"
    );
    let mut frames = Vec::new();
    for i in 0..recording.len() {
        let record = recording
            .record(i)
            .expect("every record before the tear is intact");
        if record.service == ServiceId::Frames {
            let (header, pixels) = decode_frame(record.payload).expect("a frame");
            assert_pattern(&header, pixels);
            frames.push(header.sequence);
        }
    }
    assert!(frames.len() >= 150, "{} frames", frames.len());
    assert!(
        frames.windows(2).all(|w| w[1] == w[0] + 1),
        "the deep buffer lost no frame: {frames:?}"
    );
    let live_detections = detections(&recording);

    // The replay: a fresh detector in a fresh domain, its detections recorded.
    let detector = Process::start("monocatch-detector", &replayed, &[]);
    detector.wait_for_line("subscribed to the frames");
    let out = replay_dir.to_str().unwrap();
    let recorder = Process::start(
        "monocatch-record",
        &replayed,
        &["--out", out, "--services", "detections"],
    );
    recorder.wait_for_line("recording detections");
    let replay = Process::start(
        "monocatch-replay",
        &replayed,
        &[live_dir.to_str().unwrap(), "--services", "frames"],
    );
    replay.wait_for_line("replaying");
    let (ok, _) = replay.wait();
    assert!(ok, "the replay failed");
    // The last frame is always searched (the detector takes the newest); once its detection
    // is recorded, every detection is.
    let last_frame = *frames.last().unwrap();
    let deadline = Instant::now() + TIMEOUT;
    while !Recording::open(&replay_dir).is_ok_and(|r| detections(&r).contains_key(&last_frame)) {
        assert!(Instant::now() < deadline, "no detection of the last frame");
        std::thread::sleep(Duration::from_millis(100));
    }
    recorder.signal(nix::sys::signal::Signal::SIGTERM);
    let (ok, lines) = recorder.wait();
    assert!(ok, "the recorder did not stop cleanly");
    assert!(lines.iter().any(|l| l.starts_with('{')), "{lines:?}");
    detector.signal(nix::sys::signal::Signal::SIGTERM);
    assert!(detector.wait().0);

    let recording = Recording::open(&replay_dir).unwrap();
    assert!(recording.tears().is_empty(), "a clean stop tears nothing");
    let replayed_detections = detections(&recording);
    // Every frame the live detector searched and the replay carried was searched again, with
    // the same result.
    let mut compared = 0;
    for (sequence, live) in &live_detections {
        if let Some(again) = replayed_detections.get(sequence) {
            assert_eq!(decision(again), decision(live), "frame {sequence}");
            compared += 1;
        }
    }
    // Both detectors skip a frame when they fall behind (they take the newest); on a loaded
    // machine that happens to different frames, so only most are searched by both.
    assert!(
        compared * 2 >= live_detections.len(),
        "only {compared} of {} live detections were reproduced",
        live_detections.len()
    );
    eprintln!(
        "{} frames recorded before the kill, tears {tears:?}; {compared} of {} live detections \
         searched again, all identical",
        frames.len(),
        live_detections.len()
    );
    std::fs::remove_dir_all(&live_dir).unwrap();
    std::fs::remove_dir_all(&replay_dir).unwrap();
}

#[test]
fn a_replay_from_a_throw_publishes_exactly_the_records_of_its_services_from_there_on() {
    let domain = format!("mct-record-seek-{}", std::process::id());
    let source_dir = scratch("seek-source");
    let out_dir = scratch("seek-out");
    // Detections 0..60; the cell releases throws before detections 10, 25 and 40.
    let mut writer = recorder::Writer::create(&source_dir, recorder::WriterOptions::default())
        .expect("a new recording");
    for sequence in 0..60u64 {
        let stamp = 1_000_000 * (sequence + 1);
        if [10, 25, 40].contains(&sequence) {
            let event = shared_types::messages::CellEvent {
                outcome: shared_types::messages::ThrowOutcome::Released as u32,
                ..Default::default()
            };
            let bytes = recorder::payload::message_bytes(&event);
            writer
                .append(ServiceId::CellEvents, stamp - 1, &[bytes])
                .unwrap();
        }
        let detection = Detection {
            frame_sequence: sequence,
            circle_count: (sequence % 3 == 0) as u32,
            ..Default::default()
        };
        let bytes = recorder::payload::message_bytes(&detection);
        writer
            .append(ServiceId::Detections, stamp, &[bytes])
            .unwrap();
    }
    writer.finish().unwrap();

    let out = out_dir.to_str().unwrap();
    let recorder = Process::start(
        "monocatch-record",
        &domain,
        &["--out", out, "--services", "detections,cell_events"],
    );
    recorder.wait_for_line("recording detections");
    let replay = Process::start(
        "monocatch-replay",
        &domain,
        &[
            source_dir.to_str().unwrap(),
            "--services",
            "detections",
            "--throw",
            "1",
            "--as-fast-as-possible",
        ],
    );
    let (ok, lines) = replay.wait();
    assert!(ok, "the replay failed: {lines:?}");
    wait_for_records(&out_dir, ServiceId::Detections, 35);
    recorder.signal(nix::sys::signal::Signal::SIGTERM);
    assert!(recorder.wait().0);

    let recording = Recording::open(&out_dir).unwrap();
    let found: Vec<u64> = detections(&recording).into_keys().collect();
    assert_eq!(found, (25..60).collect::<Vec<u64>>());
    assert!(
        recording
            .index()
            .iter()
            .all(|e| e.service == ServiceId::Detections as u16),
        "cell events were not asked for"
    );
    std::fs::remove_dir_all(&source_dir).unwrap();
    std::fs::remove_dir_all(&out_dir).unwrap();
}

#[test]
fn a_replay_as_searched_without_frames_or_with_detections_or_from_a_recording_without_them_is_refused()
 {
    let dir = scratch("as-searched");
    let mut writer = recorder::Writer::create(&dir, recorder::WriterOptions::default())
        .expect("a new recording");
    let event = shared_types::messages::CellEvent::default();
    writer
        .append(
            ServiceId::CellEvents,
            1_000,
            &[recorder::payload::message_bytes(&event)],
        )
        .unwrap();
    writer.finish().unwrap();
    let refusal = |services: &str| {
        let output = Command::new(binary("monocatch-replay"))
            .arg(&dir)
            .args(["--services", services, "--as-searched"])
            .env(
                "MONOCATCH_DOMAIN",
                format!("mct-as-searched-{}", std::process::id()),
            )
            .env("RUST_BACKTRACE", "0")
            .output()
            .expect("run monocatch-replay");
        assert!(
            !output.status.success(),
            "--services {services} was accepted"
        );
        String::from_utf8_lossy(&output.stderr).into_owned()
    };
    assert!(refusal("detections").contains("must include frames"));
    assert!(refusal("frames,detections").contains("must not include detections"));
    assert!(refusal("frames").contains("holds no detections"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The pids of the processes whose command line holds `needle`, from /proc.
fn pids_with_argument(needle: &str) -> Vec<u32> {
    let mut pids = Vec::new();
    for entry in std::fs::read_dir("/proc").expect("/proc").flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(format!("/proc/{pid}/cmdline")) else {
            continue;
        };
        if cmdline
            .split(|b| *b == 0)
            .any(|arg| arg == needle.as_bytes())
        {
            pids.push(pid);
        }
    }
    pids
}

#[test]
fn a_recorder_killed_under_the_supervisor_is_restarted_in_place_and_continues_its_recording() {
    let domain = format!("mct-record-restart-{}", std::process::id());
    let dir = scratch("restart");
    let out = dir.join("recording");
    let out_arg = out.to_str().unwrap().to_owned();
    std::fs::create_dir_all(&dir).unwrap();
    let launch = dir.join("launch.toml");
    std::fs::write(
        &launch,
        format!(
            r#"
            [[process]]
            name = "grabber"
            binary = "{grabber}"
            args = ["--source", "pattern"]
            settle_secs = 0.5

            [[process]]
            name = "recorder"
            binary = "{recorder}"
            args = ["--out", "{out_arg}", "--services", "frames", "--append"]
            after = ["grabber"]
            settle_secs = 0.5
            restart = {{ policy = "on-failure", limit = 3, initial_delay_secs = 0.2 }}
            "#,
            grabber = binary("monocatch-grabber").display(),
            recorder = binary("monocatch-record").display(),
        ),
    )
    .unwrap();
    let mut supervisor = Command::new(binary("monocatch-supervisor"))
        .arg(&launch)
        .args(["--domain", &domain])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start the supervisor");

    wait_for_records(&out, ServiceId::Frames, 60);
    let first = match pids_with_argument(&out_arg).as_slice() {
        [pid] => *pid,
        pids => panic!("not one recorder: {pids:?}"),
    };
    // Everything recorded up to here must survive the kill.
    let before: Vec<u64> = Recording::open(&out)
        .unwrap()
        .index()
        .iter()
        .map(|e| e.stamp_nanos)
        .collect();
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(first as i32),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("SIGKILL the recorder");
    let deadline = Instant::now() + TIMEOUT;
    loop {
        if let [pid] = pids_with_argument(&out_arg).as_slice()
            && *pid != first
        {
            break;
        }
        assert!(Instant::now() < deadline, "the recorder was not restarted");
        std::thread::sleep(Duration::from_millis(50));
    }
    wait_for_records(&out, ServiceId::Frames, before.len() + 60);

    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(supervisor.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .expect("SIGTERM the supervisor");
    let deadline = Instant::now() + TIMEOUT;
    let status = loop {
        if let Some(status) = supervisor.try_wait().expect("try_wait") {
            break status;
        }
        assert!(Instant::now() < deadline, "the supervisor did not stop");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "the supervisor failed");

    // One recording: the restart cut what the kill left and the clean stop tore nothing.
    let recording = Recording::open(&out).unwrap();
    assert!(recording.tears().is_empty(), "{:?}", recording.tears());
    let stamps: Vec<u64> = recording.index().iter().map(|e| e.stamp_nanos).collect();
    assert_eq!(
        stamps[..before.len()],
        before[..],
        "a record from before the kill was lost or changed"
    );
    let mut sequences = Vec::new();
    for i in 0..recording.len() {
        let record = recording.record(i).expect("every record is intact");
        let (header, pixels) = decode_frame(record.payload).expect("a frame");
        assert_pattern(&header, pixels);
        sequences.push(header.sequence);
    }
    assert!(sequences.len() >= before.len() + 60);
    assert!(
        sequences.windows(2).all(|w| w[1] > w[0]),
        "frames out of order across the restart: {sequences:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
