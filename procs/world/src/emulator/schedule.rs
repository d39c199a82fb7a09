//! When the emulator's packets go out.

/// When the next C4G packet is due.
///
/// A real C4G samples its joints as it sends them, on its tick. The emulator steps its physics
/// on a fixed grid and sends a cycle's packet at the first step on or after the cycle's start.
/// Behind the clock by more than a step (its physics, a preemption on a shared core), it would
/// send joints from the past that the controller stamps with its present. In real-time campaigns
/// about one packet in a hundred went out more than 1 ms behind its step, some 6 ms, so that
/// the estimator placed the camera where it had been. A camera turning at 2 rad/s is then 12
/// mrad, some 19 px, off. So a packet waits until the physics has caught up with the clock, and
/// the cycles that pass meanwhile go unsent and are counted.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PacketSchedule {
    next_cycle_nanos: u64,
    cycle_nanos: u64,
    max_lag_nanos: u64,
    unsent: u64,
}

impl PacketSchedule {
    /// Cycles of `cycle_nanos` from `first_cycle_nanos`; a packet goes out only while the
    /// physics is at most `max_lag_nanos` behind the clock (one physics step).
    pub fn new(first_cycle_nanos: u64, cycle_nanos: u64, max_lag_nanos: u64) -> Self {
        Self {
            next_cycle_nanos: first_cycle_nanos,
            cycle_nanos: cycle_nanos.max(1),
            max_lag_nanos,
            unsent: 0,
        }
    }

    /// Whether the packet of a cycle goes out with the physics at `tick_nanos` and the clock at
    /// `now_nanos`. When it does, the cycles that began since the last packet, but the latest,
    /// count as unsent.
    pub fn due(&mut self, tick_nanos: u64, now_nanos: u64) -> bool {
        if tick_nanos < self.next_cycle_nanos
            || now_nanos.saturating_sub(tick_nanos) > self.max_lag_nanos
        {
            return false;
        }
        let begun = (tick_nanos - self.next_cycle_nanos) / self.cycle_nanos + 1;
        self.next_cycle_nanos += begun * self.cycle_nanos;
        self.unsent += begun - 1;
        true
    }

    /// Cycles whose packet never went out, the physics being behind the clock.
    pub fn unsent(&self) -> u64 {
        self.unsent
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CYCLE: u64 = 2_000_000;
    const STEP: u64 = 250_000;

    #[test]
    fn on_time_one_packet_goes_out_on_each_cycle() {
        let mut sut = PacketSchedule::new(CYCLE, CYCLE, STEP);
        let sent: Vec<u64> = (1..=80)
            .map(|k| k * STEP)
            .filter(|&tick| sut.due(tick, tick + 40_000))
            .collect();
        assert_eq!(sent, (1..=10).map(|k| k * CYCLE).collect::<Vec<_>>());
        assert_eq!(sut.unsent(), 0);
    }

    #[test]
    fn behind_the_clock_a_packet_waits_for_the_physics_and_passed_cycles_go_unsent() {
        let mut sut = PacketSchedule::new(CYCLE, CYCLE, STEP);
        assert!(sut.due(CYCLE, CYCLE + 10_000));
        // The next cycle's step runs 0.6 ms late: it waits, and goes out on the step that has
        // caught up, with that step's joints.
        let next = 2 * CYCLE;
        assert!(!sut.due(next, next + 600_000));
        assert!(!sut.due(next + STEP, next + 650_000));
        assert!(sut.due(next + 3 * STEP, next + 760_000));
        assert_eq!(sut.unsent(), 0);
        // A stall of 5 ms from the cycle at 6 ms: the physics catches up past the cycles at 6,
        // 8 and 10 ms, whose packet goes out once, late, with fresh joints; two go unsent.
        let stalled = 3 * CYCLE;
        assert!(!sut.due(stalled, stalled + 5_000_000));
        assert!(!sut.due(stalled + 2 * CYCLE, stalled + 5_200_000));
        assert!(sut.due(stalled + 2 * CYCLE + 5 * STEP, stalled + 5_400_000));
        assert_eq!(sut.unsent(), 2);
        // And the cycles after it are on time again.
        assert!(!sut.due(6 * CYCLE - STEP, 6 * CYCLE - STEP));
        assert!(sut.due(6 * CYCLE, 6 * CYCLE));
        assert_eq!(sut.unsent(), 2);
    }
}
