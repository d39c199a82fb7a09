//! Camera frames cross from the grabber process to a subscriber process intact, and the pair
//! recovers when the grabber is killed with SIGKILL and restarted.

use monocatch_e2e::{Process, json_summary, unique_domain};

#[test]
fn thousand_frames_arrive_in_order_and_intact() {
    let domain = unique_domain("thousand");
    let mut watcher = Process::start(
        "monocatch",
        &domain,
        &[
            "frames",
            "watch",
            "--count",
            "1000",
            "--verify-pattern",
            "--strict",
            "--json",
        ],
    );
    watcher.wait_for_line("subscribed");
    let grabber = Process::start("monocatch-grabber", &domain, &["--frames", "1000"]);

    let (status, lines) = watcher.wait();
    assert!(status.success(), "watcher failed: {lines:?}");
    let summary = json_summary(&lines);
    assert_eq!(summary["frames"], 1000);
    assert_eq!(summary["sessions"], 1);
    assert_eq!(summary["lost"], 0);
    assert_eq!(summary["corrupt"], 0);
    assert!(grabber.wait().0.success());
}

#[test]
fn frames_flow_again_after_the_grabber_is_killed_and_restarted() {
    let domain = unique_domain("restart");
    let mut watcher = Process::start(
        "monocatch",
        &domain,
        &[
            "frames",
            "watch",
            "--count",
            "600",
            "--verify-pattern",
            "--strict",
            "--progress-every",
            "50",
            "--json",
        ],
    );
    watcher.wait_for_line("subscribed");

    let first = Process::start("monocatch-grabber", &domain, &[]);
    watcher.wait_for_line("session 1 started");
    watcher.wait_for_line("received 200 frames");
    // A crash: no destructor runs, the grabber's node and publisher stay registered.
    first.kill();

    // The new grabber removes the dead node's resources and takes over the single publisher slot.
    let second = Process::start("monocatch-grabber", &domain, &[]);
    watcher.wait_for_line("session 2 started");

    let (status, lines) = watcher.wait();
    assert!(status.success(), "watcher failed: {lines:?}");
    let summary = json_summary(&lines);
    assert_eq!(summary["frames"], 600);
    assert_eq!(summary["sessions"], 2);
    assert_eq!(summary["lost"], 0);
    assert_eq!(summary["corrupt"], 0);

    second.terminate();
    assert!(
        second.wait().0.success(),
        "the grabber stops cleanly on SIGTERM"
    );
}
