//! Cycle timing of the process, in histograms allocated once at start-up: the period between
//! C4G packets as the loop reads them, the compute time of each cycle's command (made a cycle
//! ahead, after the previous reply), and the reply latency from the packet's arrival at the
//! socket (the kernel's stamp) to handing its reply to the kernel's send: the loop's wake-up and
//! the packet's decoding and encoding.

use hdrhistogram::Histogram;

/// Largest value a histogram holds (ns): a second; longer values are clamped to it.
const MAX_NANOS: u64 = 1_000_000_000;

/// The process's cycle statistics.
pub struct CycleStats {
    period: Histogram<u64>,
    compute: Histogram<u64>,
    reply: Histogram<u64>,
    /// Packets the session refused, or could not have taken when they were dropped as stale.
    pub malformed: u64,
    /// Cycles answered with the extrapolated command because they started late.
    pub extrapolated: u64,
    /// Well-formed packets dropped unanswered because a newer one was already queued.
    pub stale: u64,
    /// Times the C4G stopped sending in the cyclic exchange.
    pub drive_offs: u64,
}

impl CycleStats {
    /// Empty statistics; every allocation happens here.
    pub fn new() -> anyhow::Result<Self> {
        let histogram = || Histogram::<u64>::new_with_bounds(1, MAX_NANOS, 3);
        Ok(Self {
            period: histogram()?,
            compute: histogram()?,
            reply: histogram()?,
            malformed: 0,
            extrapolated: 0,
            stale: 0,
            drive_offs: 0,
        })
    }

    /// Records the time between two consecutive cyclic packets (ns).
    pub fn record_period(&mut self, nanos: u64) {
        self.period.saturating_record(nanos.clamp(1, MAX_NANOS));
    }

    /// Records the time one cycle's command took to make (ns).
    pub fn record_compute(&mut self, nanos: u64) {
        self.compute.saturating_record(nanos.clamp(1, MAX_NANOS));
    }

    /// Records the time from a packet's arrival at the socket to handing its reply to the
    /// kernel's send (ns).
    pub fn record_reply(&mut self, nanos: u64) {
        self.reply.saturating_record(nanos.clamp(1, MAX_NANOS));
    }

    /// Prints p50/p99/max of the histograms and the counters to stdout.
    pub fn print(&self, when: &str) {
        let micros = |h: &Histogram<u64>, q: f64| h.value_at_quantile(q) as f64 * 1e-3;
        for (name, h) in [
            ("cycle period", &self.period),
            ("compute", &self.compute),
            ("reply latency", &self.reply),
        ] {
            println!(
                "{name} ({when}): n {} p50 {:.1} µs p99 {:.1} µs max {:.1} µs",
                h.len(),
                micros(h, 0.5),
                micros(h, 0.99),
                h.max() as f64 * 1e-3,
            );
        }
        println!(
            "counters ({when}): malformed {} extrapolated {} stale {} drive-offs {}",
            self.malformed, self.extrapolated, self.stale, self.drive_offs
        );
    }
}
