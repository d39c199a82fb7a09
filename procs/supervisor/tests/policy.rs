//! The restart policy, checked against its closed form: the k-th restart waits
//! min(initial · factorᵏ, max), `never` never restarts, `on-failure` does not restart exit 0, and
//! the limit is exact.

use proptest::prelude::*;
use supervisor::policy::{Backoff, Decision, Exit, RestartConfig, RestartPolicy, RestartTracker};

fn any_exit() -> impl Strategy<Value = Exit> {
    prop_oneof![
        (-255i32..=255).prop_map(Exit::Code),
        (1i32..=64).prop_map(Exit::Signal),
    ]
}

fn failure() -> impl Strategy<Value = Exit> {
    any_exit().prop_filter("a failure", |exit| !exit.is_success())
}

fn backoff() -> impl Strategy<Value = Backoff> {
    (1u64..=2_000_000_000, 1.0f64..4.0, 0u64..=60_000_000_000).prop_map(
        |(initial_nanos, factor, extra)| Backoff {
            initial_nanos,
            factor,
            max_nanos: initial_nanos + extra,
        },
    )
}

fn config(policy: RestartPolicy, limit: u32, backoff: Backoff) -> RestartConfig {
    RestartConfig {
        policy,
        limit,
        backoff,
    }
}

proptest! {
    #[test]
    fn delays_follow_the_closed_form_never_decrease_and_stop_at_the_max(
        backoff in backoff(),
        exits in prop::collection::vec(failure(), 1..40),
        gaps in prop::collection::vec(0u64..10_000_000_000, 40),
        policy in prop_oneof![Just(RestartPolicy::OnFailure), Just(RestartPolicy::Always)],
    ) {
        let mut tracker = RestartTracker::new(config(policy, u32::MAX, backoff));
        let mut now_nanos = 1_000_000u64;
        let mut previous = 0u64;
        for (k, (&exit, &gap)) in exits.iter().zip(&gaps).enumerate() {
            now_nanos += gap;
            let Decision::Restart { at_nanos, attempt } = tracker.on_exit(exit, now_nanos) else {
                panic!("a failure under {policy:?} without limit must restart");
            };
            prop_assert_eq!(attempt as usize, k + 1);
            let delay = at_nanos - now_nanos;
            let closed = (backoff.initial_nanos as f64 * backoff.factor.powi(k as i32))
                .min(backoff.max_nanos as f64);
            prop_assert!(delay >= previous, "delay {delay} < previous {previous}");
            prop_assert!(delay <= backoff.max_nanos);
            prop_assert!(
                (delay as f64 - closed).abs() <= 1e-12 * closed * (k as f64 + 1.0) + 1.0,
                "restart {k}: delay {delay}, closed form {closed}"
            );
            previous = delay;
        }
    }

    #[test]
    fn never_does_not_restart_any_exit(
        backoff in backoff(),
        exits in prop::collection::vec(any_exit(), 1..20),
        limit in 0u32..10,
    ) {
        let mut tracker = RestartTracker::new(config(RestartPolicy::Never, limit, backoff));
        for (k, &exit) in exits.iter().enumerate() {
            prop_assert_eq!(tracker.on_exit(exit, k as u64 * 1_000), Decision::StayDown);
        }
        prop_assert_eq!(tracker.restarts(), 0);
    }

    #[test]
    fn on_failure_does_not_restart_exit_code_zero_but_restarts_failures(
        backoff in backoff(),
        failures_before in 0u32..5,
    ) {
        let mut tracker = RestartTracker::new(config(RestartPolicy::OnFailure, 10, backoff));
        for k in 0..failures_before {
            let restarted = matches!(
                tracker.on_exit(Exit::Signal(9), u64::from(k)),
                Decision::Restart { .. }
            );
            prop_assert!(restarted);
        }
        prop_assert_eq!(tracker.on_exit(Exit::Code(0), 100), Decision::StayDown);
        prop_assert_eq!(tracker.restarts(), failures_before);
    }

    #[test]
    fn the_limit_allows_exactly_that_many_restarts_then_gives_up(
        backoff in backoff(),
        limit in 0u32..12,
        policy in prop_oneof![Just(RestartPolicy::OnFailure), Just(RestartPolicy::Always)],
    ) {
        let mut tracker = RestartTracker::new(config(policy, limit, backoff));
        let mut restarts = 0;
        let decision = loop {
            match tracker.on_exit(Exit::Code(1), 0) {
                Decision::Restart { .. } => restarts += 1,
                other => break other,
            }
            prop_assert!(restarts <= limit);
        };
        prop_assert_eq!(restarts, limit);
        prop_assert_eq!(decision, Decision::GiveUp { restarts: limit });
    }
}

#[test]
fn always_restarts_a_clean_exit() {
    let backoff = Backoff {
        initial_nanos: 100,
        factor: 2.0,
        max_nanos: 1_000,
    };
    let mut tracker = RestartTracker::new(config(RestartPolicy::Always, 3, backoff));
    assert_eq!(
        tracker.on_exit(Exit::Code(0), 50),
        Decision::Restart {
            at_nanos: 150,
            attempt: 1
        }
    );
}

#[test]
fn exits_read_as_their_cause() {
    assert_eq!(Exit::Code(3).to_string(), "exit code 3");
    assert_eq!(Exit::Signal(9).to_string(), "killed by SIGKILL");
}
