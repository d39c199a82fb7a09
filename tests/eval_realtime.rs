//! `monocatch eval --realtime`: a throw made by the world process, seen and caught by the
//! pipeline's processes under the supervisor, judged by the cell's gripper, graded against the
//! cell's ground truth, and profiled from the stamps of the pipeline's messages; while the
//! estimator tracks each throw, it is hot-swapped for a new instance, the controller misses at
//! most one frame's estimate across the swap, and throws are still caught. On a loaded two-core
//! machine the arm's own misses (knocked away with a final catch point within a centimetre) come
//! and go with the load, swap or no swap, so the test asks for a catch in one of six swapped
//! throws (about three in four are caught); that every throw the swap leaves unharmed is caught
//! the same is asserted in lockstep (`eval::lockstep`'s swap test), where the cell's judgement is
//! the same every run.

use std::process::{Child, Command, Stdio};

use monocatch_e2e::{binary, wait_for_exit};

/// The campaign's process; on a failed test, SIGTERM makes it stop the cell it launched.
struct Campaign(Child);

impl Drop for Campaign {
    fn drop(&mut self) {
        if matches!(self.0.try_wait(), Ok(None)) {
            let pid = nix::unistd::Pid::from_raw(self.0.id() as i32);
            let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
            let _ = self.0.wait();
        }
    }
}

#[test]
fn a_real_time_campaign_judges_grades_and_profiles_its_throws_across_estimator_swaps() {
    let dir = std::env::temp_dir().join(format!("mct-eval-realtime-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a directory for the test's files");
    let json_path = dir.join("campaign.json");
    let child = Command::new(binary("monocatch"))
        .args(["eval", "--realtime", "--throws", "6", "--class", "flying"])
        // A stock kernel on a loaded machine misses a 2 ms deadline now and then.
        .args(["--c4g-policy", "tolerate:100"])
        .args([
            "--swap-estimator",
            "paper",
            "--swap-after-s",
            "0.1",
            "--json",
        ])
        .arg(&json_path)
        .stdin(Stdio::null())
        .spawn()
        .expect("starting monocatch eval");
    let mut campaign = Campaign(child);
    let status = wait_for_exit(&mut campaign.0, "the real-time campaign");
    assert!(
        status.success(),
        "monocatch eval --realtime ended with {status}"
    );

    let text = std::fs::read_to_string(&json_path).expect("the campaign's JSON");
    let json: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    assert_eq!(json["mode"], "realtime");
    let throws = json["throws"].as_array().expect("throws");
    assert_eq!(throws.len(), 6, "{text}");
    // The campaign ends only once the cell has judged every throw. Now and then a throw's ball
    // is lost before its first estimate, so the grading is asserted of the throws estimated,
    // and at least one must be.
    let mut estimated = 0;
    let mut caught = 0;
    for throw in throws {
        assert_eq!(throw["class"], "flying");
        let estimates = throw["estimates"].as_array().expect("graded estimates");
        if estimates.is_empty() {
            continue;
        }
        estimated += 1;
        assert!(throw["frames_with_ball"].as_u64() > Some(10), "{throw}");
        assert!(throw["frames_in_view"].as_u64() > Some(0), "{throw}");
        // Graded against the cell's truth: on a loaded machine a late first estimate may be
        // 25 cm off, a mix-up of clocks or throws would be metres off.
        assert!(
            throw["final_catch_point_error_m"].as_f64() < Some(0.5),
            "{throw}"
        );
        // The swap came while the old instance was estimating, and the supervisor completed it
        // (a refused or failed swap fails the campaign).
        let swap_s = throw["estimator_swap_s"]
            .as_f64()
            .expect("the swap was made");
        assert!(
            estimates
                .iter()
                .any(|e| e["received_s"].as_f64().is_some_and(|t| t < swap_s)),
            "no estimate before the swap at {swap_s} s: {throw}"
        );
        // Across the swap the controller missed at most one frame's estimate.
        assert!(
            throw["frames_without_estimate"].as_u64() <= Some(1),
            "{throw}"
        );
        if throw["outcome"] == "caught" {
            caught += 1;
        }
    }
    assert!(estimated > 0, "no throw was estimated: {text}");
    assert!(caught > 0, "no throw was caught across its swap: {text}");
    let profile = &json["profile"];
    for stage in profile["stages"].as_array().expect("stages") {
        assert!(
            stage["processing"]["samples"].as_u64() > Some(0),
            "no processing time for {stage}"
        );
    }
    assert!(
        profile["end_to_end"]["samples"].as_u64() > Some(0),
        "no end-to-end latency: {profile}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
