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
/// the cycles that pass meanwhile go unsent and are counted. A physics that never catches up
/// (slower than real time) still sends a packet every `max_hold_nanos` of the clock, counted as
/// stale, so the link and its handshake go on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PacketSchedule {
    next_cycle_nanos: u64,
    cycle_nanos: u64,
    max_lag_nanos: u64,
    max_hold_nanos: u64,
    /// When the clock first found the pending packet held back.
    held_since_nanos: Option<u64>,
    unsent: u64,
    stale: u64,
}

impl PacketSchedule {
    /// Cycles of `cycle_nanos` (at least 1 ns) from `first_cycle_nanos`. A packet goes out
    /// while the physics is at most `max_lag_nanos` (one physics step) behind the clock, or
    /// once it has been held back for `max_hold_nanos` of the clock.
    pub fn new(
        first_cycle_nanos: u64,
        cycle_nanos: u64,
        max_lag_nanos: u64,
        max_hold_nanos: u64,
    ) -> Self {
        Self {
            next_cycle_nanos: first_cycle_nanos,
            cycle_nanos: cycle_nanos.max(1),
            max_lag_nanos,
            max_hold_nanos,
            held_since_nanos: None,
            unsent: 0,
            stale: 0,
        }
    }

    /// Whether the packet of a cycle goes out with the physics at `tick_nanos` and the clock at
    /// `now_nanos`. When it does, the cycles that began since the last packet, but the latest,
    /// count as unsent.
    pub fn due(&mut self, tick_nanos: u64, now_nanos: u64) -> bool {
        if tick_nanos < self.next_cycle_nanos {
            return false;
        }
        if now_nanos.saturating_sub(tick_nanos) > self.max_lag_nanos {
            let since = *self.held_since_nanos.get_or_insert(now_nanos);
            if now_nanos.saturating_sub(since) < self.max_hold_nanos {
                return false;
            }
            self.stale += 1;
        }
        self.held_since_nanos = None;
        let begun = (tick_nanos - self.next_cycle_nanos) / self.cycle_nanos + 1;
        self.next_cycle_nanos += begun * self.cycle_nanos;
        self.unsent += begun - 1;
        true
    }

    /// Cycles whose packet never went out, the physics being behind the clock.
    pub fn unsent(&self) -> u64 {
        self.unsent
    }

    /// Packets sent held back `max_hold_nanos`, the physics still behind the clock.
    pub fn stale(&self) -> u64 {
        self.stale
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CYCLE: u64 = 2_000_000;
    const STEP: u64 = 250_000;
    const HOLD: u64 = 20_000_000;

    #[test]
    fn on_time_one_packet_goes_out_on_each_cycle() {
        // The physics ticks a step after the first cycle's start, as the world's loop does.
        let mut sut = PacketSchedule::new(0, CYCLE, STEP, HOLD);
        let sent: Vec<u64> = (1..=80)
            .map(|k| k * STEP)
            .filter(|&tick| sut.due(tick, tick + 40_000))
            .collect();
        let starts = std::iter::once(STEP).chain((1..=10).map(|k| k * CYCLE));
        assert_eq!(sent, starts.collect::<Vec<_>>());
        assert_eq!((sut.unsent(), sut.stale()), (0, 0));
    }

    #[test]
    fn behind_the_clock_a_packet_waits_for_the_physics_and_passed_cycles_go_unsent() {
        let mut sut = PacketSchedule::new(CYCLE, CYCLE, STEP, HOLD);
        assert!(sut.due(CYCLE, CYCLE + 10_000));
        // The next cycle's step runs 0.6 ms late: it waits, and goes out on the step that has
        // caught up (exactly one step behind is caught up), with that step's joints.
        let next = 2 * CYCLE;
        assert!(!sut.due(next, next + 600_000));
        assert!(!sut.due(next + STEP, next + 650_000));
        assert!(sut.due(next + 2 * STEP, next + 3 * STEP));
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
        assert_eq!((sut.unsent(), sut.stale()), (2, 0));
    }

    #[test]
    fn a_physics_that_never_catches_up_still_sends_every_hold() {
        // Physics at half the clock's speed, ever further behind it.
        let mut sut = PacketSchedule::new(0, CYCLE, STEP, HOLD);
        let sent: Vec<u64> = (1..=800)
            .map(|k| k * STEP)
            .filter(|&tick| sut.due(tick, 2 * tick))
            .collect();
        // The first tick is within a step of the clock. Then each packet is held from the start
        // of the next cycle (2 ms of the physics, 4 ms of the clock, after the last one) for 20
        // ms of the clock: one packet every 24 ms of the clock, 12 ms of the physics.
        let gap = (HOLD + 2 * CYCLE) / 2;
        let expected: Vec<u64> = std::iter::once(STEP)
            .chain((1..=16).map(|k| k * gap))
            .collect();
        assert_eq!(sent, expected);
        assert_eq!(sut.stale(), sent.len() as u64 - 1);
    }
}
