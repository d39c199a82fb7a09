//! The one clock of monocatch: CLOCK_MONOTONIC in nanoseconds, shared by every process on the
//! machine. Only process `main`s read it; library code takes the time as an argument.

use nix::sys::time::TimeSpec;
use nix::time::{ClockId, ClockNanosleepFlags, clock_gettime, clock_nanosleep};

/// Now, on CLOCK_MONOTONIC (ns).
pub fn monotonic_nanos() -> u64 {
    // CLOCK_MONOTONIC cannot fail on Linux; a zero would only make a stamp obviously wrong.
    clock_gettime(ClockId::CLOCK_MONOTONIC).map_or(0, |t| timespec_nanos(&t))
}

/// CLOCK_REALTIME minus CLOCK_MONOTONIC now (ns): only to carry the kernel's socket stamps,
/// which it takes on the wall clock, over to CLOCK_MONOTONIC (`udp`). The wall clock is read
/// between two monotonic readings and the tightest of a few brackets kept, so a preemption
/// between the readings cannot pass for a shift of the clocks.
pub(crate) fn realtime_minus_monotonic_nanos() -> i128 {
    let mut best = (u64::MAX, 0_i128);
    for _ in 0..4 {
        let before = monotonic_nanos();
        let realtime = clock_gettime(ClockId::CLOCK_REALTIME).map_or(0, |t| timespec_nanos(&t));
        let after = monotonic_nanos();
        let gap = after.saturating_sub(before);
        if gap < best.0 {
            best = (gap, realtime as i128 - (before / 2 + after / 2) as i128);
        }
        // Uninterrupted readings take a few tens of nanoseconds.
        if gap < 1_000 {
            break;
        }
    }
    best.1
}

/// A time of either clock in nanoseconds (negative parts, which neither gives, as zero).
pub(crate) fn timespec_nanos(t: &TimeSpec) -> u64 {
    t.tv_sec().max(0) as u64 * 1_000_000_000 + t.tv_nsec().max(0) as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_nanos`, so a periodic loop keeps
/// its period however long each iteration took (no drift from relative sleeps).
pub fn sleep_until_nanos(deadline_nanos: u64) {
    let deadline = TimeSpec::new(
        (deadline_nanos / 1_000_000_000) as i64,
        (deadline_nanos % 1_000_000_000) as i64,
    );
    // EINTR just ends the sleep early; callers re-check their deadline.
    let _ = clock_nanosleep(
        ClockId::CLOCK_MONOTONIC,
        ClockNanosleepFlags::TIMER_ABSTIME,
        &deadline,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_offset_carries_a_wall_clock_reading_over_to_the_monotonic_clock() {
        let before = monotonic_nanos();
        let realtime = clock_gettime(ClockId::CLOCK_REALTIME).map(|t| timespec_nanos(&t));
        let after = monotonic_nanos();
        let carried = realtime.unwrap() as i128 - realtime_minus_monotonic_nanos();
        // Within the bracket, with a millisecond for a preemption and the wall clock's slew.
        assert!(
            carried + 1_000_000 >= before as i128,
            "{carried} vs {before}"
        );
        assert!(carried <= after as i128 + 1_000_000, "{carried} vs {after}");
    }

    #[test]
    fn sleeping_until_a_deadline_wakes_at_or_after_it() {
        let deadline = monotonic_nanos() + 2_000_000;
        sleep_until_nanos(deadline);
        assert!(monotonic_nanos() >= deadline);
    }
}
