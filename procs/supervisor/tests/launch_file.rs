//! The launch file is checked as a whole before anything starts: each kind of mistake gets an
//! error that names the file and the offending key, process or binary.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

use supervisor::launch::{Launch, LaunchError, Readiness};
use supervisor::policy::RestartPolicy;

const FILE: &str = "cell.toml";

/// A directory of its own per test, with an executable `tool` and a non-executable `notes`.
fn binary_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mct-launch-{test}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temporary directory");
    let tool = dir.join("tool");
    std::fs::write(&tool, "#!/bin/sh\n").expect("write tool");
    std::fs::set_permissions(&tool, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    std::fs::write(dir.join("notes"), "not a program").expect("write notes");
    dir
}

fn parse(test: &str, text: &str) -> Result<Launch, LaunchError> {
    let dir = binary_dir(test);
    let result = Launch::parse(text, Path::new(FILE), &dir);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn error(test: &str, text: &str) -> (LaunchError, String) {
    let e = parse(test, text).expect_err("the launch file must be refused");
    let message = e.to_string();
    assert!(
        message.contains(FILE),
        "error does not name the file: {message}"
    );
    (e, message)
}

fn names(launch: &Launch) -> Vec<&str> {
    launch.processes.iter().map(|p| p.name.as_str()).collect()
}

#[test]
fn a_minimal_process_gets_the_documented_defaults_and_resolves_next_to_the_supervisor() {
    let dir = binary_dir("defaults");
    let launch = Launch::parse(
        "[[process]]\nname = \"a\"\nbinary = \"tool\"\n",
        Path::new(FILE),
        &dir,
    )
    .expect("valid");
    let a = &launch.processes[0];
    assert_eq!(a.binary, dir.join("tool"));
    assert_eq!(a.restart.policy, RestartPolicy::OnFailure);
    assert_eq!(a.restart.limit, 5);
    assert_eq!(a.restart.backoff.initial_nanos, 500_000_000);
    assert_eq!(a.restart.backoff.factor, 2.0);
    assert_eq!(a.restart.backoff.max_nanos, 30_000_000_000);
    assert_eq!(a.settle_nanos, 500_000_000);
    assert_eq!(a.ready, Readiness::Settle);
    assert_eq!(a.heartbeat_timeout_nanos, 2_000_000_000);
    assert_eq!(a.ready_timeout_nanos, 10_000_000_000);
    assert_eq!(a.stop_grace_nanos, 5_000_000_000);
    assert_eq!((a.nice, a.fifo_priority), (None, None));
    assert!(a.cpus.is_empty() && a.args.is_empty() && a.env.is_empty());
    // The recorder and the replay are looked up next to the supervisor too, but only when used.
    assert_eq!(launch.tools.record, dir.join("monocatch-record"));
    assert_eq!(launch.tools.replay, dir.join("monocatch-replay"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_tools_table_names_the_recorder_and_the_replay() {
    let launch = parse(
        "tools",
        "[tools]\nrecord = \"/opt/rec\"\nreplay = \"tool\"\n\
         [[process]]\nname = \"a\"\nbinary = \"tool\"\n",
    )
    .expect("valid");
    assert_eq!(launch.tools.record, Path::new("/opt/rec"));
    assert!(launch.tools.replay.ends_with("tool"));
}

#[test]
fn the_default_launch_file_of_the_repository_is_valid() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("launch/default.toml");
    let dir = binary_dir("default-file");
    std::fs::copy(dir.join("tool"), dir.join("monocatch-grabber")).expect("copy");
    let launch = Launch::load(&path, &dir).expect("the default launch file is valid");
    assert_eq!(names(&launch), ["grabber"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_cell_launch_file_runs_the_whole_simulated_cell_with_the_controller_stopped_first() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("launch/cell.toml");
    let dir = binary_dir("cell-file");
    for binary in [
        "monocatch-world",
        "monocatch-grabber",
        "monocatch-detector",
        "monocatch-estimator",
        "monocatch-controller",
    ] {
        std::fs::copy(dir.join("tool"), dir.join(binary)).expect("copy");
    }
    let launch = Launch::load(&path, &dir).expect("the cell launch file is valid");
    assert_eq!(
        names(&launch),
        ["world", "grabber", "detector", "estimator", "controller"]
    );
    let process = |name: &str| {
        launch
            .processes
            .iter()
            .find(|p| p.name == name)
            .expect("in the file")
    };
    assert_eq!(
        process("world").args,
        [
            "--controller",
            "127.0.0.1:11000",
            "--c4g-policy",
            "tolerate:5",
            "--class",
            "flying",
            "--initial-joints",
            "0,0.8207,-0.4717,0,-0.5605,0,0"
        ]
    );
    assert_eq!(process("grabber").args, ["--source", "sim"]);
    assert_eq!(process("detector").cpus, [1]);
    assert_eq!(process("estimator").args, ["--impl", "paper"]);
    assert_eq!(process("estimator").ready, Readiness::Heartbeat);
    assert_eq!(process("controller").args, ["--listen", "127.0.0.1:11000"]);
    assert!(process("controller").fifo_priority.is_some());
    let first_stopped = &launch.processes[launch.stop_order[0]];
    assert_eq!(first_stopped.name, "controller");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_key_is_read() {
    let launch = parse(
        "all-keys",
        r#"
        stop_order = ["b", "a"]
        [[process]]
        name = "a"
        binary = "/bin/sh"
        args = ["-c", "exit 0"]
        cpus = [0, 1]
        nice = 3
        fifo_priority = 10
        ready = "heartbeat"
        settle_secs = 1.5
        heartbeat_timeout_secs = 0.75
        ready_timeout_secs = 4.0
        stop_grace_secs = 0.25
        env = { LEVEL = "debug" }
        restart = { policy = "always", limit = 2, initial_delay_secs = 0.1, factor = 3.0, max_delay_secs = 1.0 }
        [[process]]
        name = "b"
        binary = "tool"
        after = ["a"]
        "#,
    )
    .expect("valid");
    let a = &launch.processes[0];
    assert_eq!(a.args, ["-c", "exit 0"]);
    assert_eq!(a.cpus, [0, 1]);
    assert_eq!((a.nice, a.fifo_priority), (Some(3), Some(10)));
    assert_eq!(
        (a.settle_nanos, a.stop_grace_nanos),
        (1_500_000_000, 250_000_000)
    );
    assert_eq!(a.ready, Readiness::Heartbeat);
    assert_eq!(
        (a.heartbeat_timeout_nanos, a.ready_timeout_nanos),
        (750_000_000, 4_000_000_000)
    );
    assert_eq!(a.env["LEVEL"], "debug");
    assert_eq!(a.restart.policy, RestartPolicy::Always);
    assert_eq!(a.restart.limit, 2);
    assert_eq!(a.restart.backoff.initial_nanos, 100_000_000);
    assert_eq!(a.restart.backoff.factor, 3.0);
    assert_eq!(a.restart.backoff.max_nanos, 1_000_000_000);
    assert_eq!(launch.stop_order, [1, 0]);
}

#[test]
fn unknown_keys_are_refused_by_name_at_every_level() {
    for (test, text, key) in [
        (
            "top-key",
            "colour = 1\n[[process]]\nname = \"a\"\nbinary = \"tool\"\n",
            "colour",
        ),
        (
            "process-key",
            "[[process]]\nname = \"a\"\nbinary = \"tool\"\npriority = 3\n",
            "priority",
        ),
        (
            "tools-key",
            "[tools]\nplay = \"x\"\n[[process]]\nname = \"a\"\nbinary = \"tool\"\n",
            "play",
        ),
        (
            "restart-key",
            "[[process]]\nname = \"a\"\nbinary = \"tool\"\nrestart = { backoff = 1.0 }\n",
            "backoff",
        ),
    ] {
        let (e, message) = error(test, text);
        assert!(matches!(e, LaunchError::Parse { .. }), "{message}");
        assert!(message.contains(key), "{key} not named: {message}");
    }
}

#[test]
fn an_unknown_restart_policy_is_refused_by_name() {
    let (_, message) = error(
        "policy",
        "[[process]]\nname = \"a\"\nbinary = \"tool\"\nrestart = { policy = \"sometimes\" }\n",
    );
    assert!(message.contains("sometimes"), "{message}");
}

#[test]
fn an_unknown_readiness_is_refused_by_name() {
    let (_, message) = error(
        "readiness",
        "[[process]]\nname = \"a\"\nbinary = \"tool\"\nready = \"soon\"\n",
    );
    assert!(message.contains("soon"), "{message}");
}

#[test]
fn a_file_without_processes_is_refused() {
    let (e, _) = error("empty", "stop_order = []\n");
    assert!(matches!(e, LaunchError::NoProcesses { .. }));
}

#[test]
fn duplicate_names_are_refused() {
    let (e, message) = error(
        "duplicate",
        "[[process]]\nname = \"a\"\nbinary = \"tool\"\n[[process]]\nname = \"a\"\nbinary = \"tool\"\n",
    );
    assert!(
        matches!(e, LaunchError::DuplicateName { ref name, .. } if name == "a"),
        "{message}"
    );
}

#[test]
fn an_after_target_that_is_not_a_process_is_refused() {
    let (e, message) = error(
        "unknown-after",
        "[[process]]\nname = \"a\"\nbinary = \"tool\"\nafter = [\"ghost\"]\n",
    );
    assert!(
        matches!(e, LaunchError::UnknownAfter { ref process, ref target, .. }
            if process == "a" && target == "ghost"),
        "{message}"
    );
}

#[test]
fn a_cycle_of_after_is_refused_and_shown() {
    let (e, message) = error(
        "cycle",
        r#"
        [[process]]
        name = "free"
        binary = "tool"
        [[process]]
        name = "a"
        binary = "tool"
        after = ["c"]
        [[process]]
        name = "b"
        binary = "tool"
        after = ["a"]
        [[process]]
        name = "c"
        binary = "tool"
        after = ["b", "free"]
        "#,
    );
    let LaunchError::Cycle { cycle, .. } = e else {
        panic!("not a cycle error: {message}");
    };
    // A closed walk over a, b, c: it ends where it began and visits each once.
    assert_eq!(cycle.first(), cycle.last(), "{message}");
    let mut members = cycle[1..].to_vec();
    members.sort();
    assert_eq!(members, ["a", "b", "c"], "{message}");
}

#[test]
fn a_process_after_itself_is_a_cycle() {
    let (e, _) = error(
        "self-cycle",
        "[[process]]\nname = \"a\"\nbinary = \"tool\"\nafter = [\"a\"]\n",
    );
    assert!(matches!(e, LaunchError::Cycle { ref cycle, .. } if cycle == &["a", "a"]));
}

#[test]
fn a_missing_or_non_executable_binary_is_refused_with_its_resolved_path() {
    for (test, binary, reason) in [
        ("missing-relative", "no-such-tool", "does not exist"),
        ("missing-absolute", "/no/such/tool", "does not exist"),
        ("not-executable", "notes", "is not an executable file"),
        ("directory", "/", "is not an executable file"),
    ] {
        let text = format!("[[process]]\nname = \"a\"\nbinary = \"{binary}\"\n");
        let (e, message) = error(test, &text);
        let LaunchError::Binary { binary: path, .. } = &e else {
            panic!("not a binary error: {message}");
        };
        assert!(path.ends_with(binary.trim_start_matches('/')), "{message}");
        assert!(path.is_absolute(), "{message}");
        assert!(message.contains(reason), "{message}");
    }
}

#[test]
fn values_out_of_range_are_refused_by_key() {
    let base = "[[process]]\nname = \"a\"\nbinary = \"tool\"\n";
    for (test, extra, key) in [
        ("nice-low", "nice = -21", "nice"),
        ("nice-high", "nice = 20", "nice"),
        ("fifo-zero", "fifo_priority = 0", "fifo_priority"),
        ("fifo-high", "fifo_priority = 100", "fifo_priority"),
        ("cpu-huge", "cpus = [100000]", "cpus"),
        ("settle", "settle_secs = -1.0", "settle_secs"),
        ("grace", "stop_grace_secs = nan", "stop_grace_secs"),
        (
            "heartbeat-timeout",
            "heartbeat_timeout_secs = 0.1",
            "heartbeat_timeout_secs",
        ),
        (
            "ready-timeout",
            "ready_timeout_secs = inf",
            "ready_timeout_secs",
        ),
        ("factor", "restart = { factor = 0.5 }", "restart.factor"),
        (
            "max-below-initial",
            "restart = { initial_delay_secs = 2.0, max_delay_secs = 1.0 }",
            "restart.max_delay_secs",
        ),
        (
            "domain",
            "env = { MONOCATCH_DOMAIN = \"x\" }",
            "env.MONOCATCH_DOMAIN",
        ),
        ("name", "", "name"),
    ] {
        let text = if test == "name" {
            "[[process]]\nname = \" \"\nbinary = \"tool\"\n".to_owned()
        } else {
            format!("{base}{extra}\n")
        };
        let (e, message) = error(test, &text);
        assert!(
            matches!(e, LaunchError::Invalid { key: ref k, .. } if k == key),
            "{test}: {message}"
        );
    }
}

#[test]
fn a_stop_order_must_name_every_process_once() {
    let processes = "[[process]]\nname = \"a\"\nbinary = \"tool\"\n[[process]]\nname = \"b\"\nbinary = \"tool\"\n";
    for (test, order, needle) in [
        ("stop-unknown", r#"["a", "b", "c"]"#, "\"c\""),
        ("stop-twice", r#"["a", "a", "b"]"#, "twice"),
        ("stop-missing", r#"["a"]"#, "\"b\""),
    ] {
        let (e, message) = error(test, &format!("stop_order = {order}\n{processes}"));
        assert!(matches!(e, LaunchError::StopOrder { .. }), "{message}");
        assert!(message.contains(needle), "{test}: {message}");
    }
}

#[test]
fn the_start_order_puts_every_process_after_its_targets_and_keeps_file_order_otherwise() {
    let launch = parse(
        "order",
        r#"
        [[process]]
        name = "controller"
        binary = "tool"
        after = ["estimator", "world"]
        [[process]]
        name = "world"
        binary = "tool"
        [[process]]
        name = "estimator"
        binary = "tool"
        after = ["detector"]
        [[process]]
        name = "detector"
        binary = "tool"
        [[process]]
        name = "viewer"
        binary = "tool"
        "#,
    )
    .expect("valid");
    // Worked by hand: at each step the first process in file order whose targets are placed.
    assert_eq!(
        names(&launch),
        ["world", "detector", "estimator", "controller", "viewer"]
    );
    // Without stop_order the stop is the start order reversed.
    let stop: Vec<&str> = launch
        .stop_order
        .iter()
        .map(|&i| launch.processes[i].name.as_str())
        .collect();
    assert_eq!(
        stop,
        ["viewer", "controller", "estimator", "detector", "world"]
    );
}
