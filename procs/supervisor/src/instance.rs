//! One running instance of a process: its child, what its heartbeats say, and its CPU use.
//!
//! Rates and CPU use are measured over windows of at least [`WINDOW_NANOS`](crate::instance::WINDOW_NANOS), from the heartbeats'
//! own stamps and counters and from the kernel's CPU time in `/proc/<pid>/stat`; times come in as
//! arguments.

use std::process::Child;

use shared_types::messages::Heartbeat;

/// The shortest window over which a rate or a CPU share is measured (ns).
pub const WINDOW_NANOS: u64 = 1_000_000_000;

/// A counter sampled at two times, giving a rate once the window is long enough.
#[derive(Debug, Clone, Copy)]
struct RateWindow {
    start_nanos: u64,
    start_count: u64,
    /// The rate over the last full window (per second).
    rate_hz: Option<f64>,
}

impl RateWindow {
    fn new(now_nanos: u64, count: u64) -> Self {
        Self {
            start_nanos: now_nanos,
            start_count: count,
            rate_hz: None,
        }
    }

    /// Takes the counter's value `count` at `now_nanos`; a full window yields a new rate and
    /// starts the next window. A counter that went backwards (a foreign writer) restarts it.
    fn sample(&mut self, now_nanos: u64, count: u64) {
        if count < self.start_count || now_nanos < self.start_nanos {
            *self = Self::new(now_nanos, count);
            return;
        }
        let elapsed_nanos = now_nanos - self.start_nanos;
        if elapsed_nanos >= WINDOW_NANOS {
            self.rate_hz = Some((count - self.start_count) as f64 * 1e9 / elapsed_nanos as f64);
            self.start_nanos = now_nanos;
            self.start_count = count;
        }
    }
}

/// What the heartbeats of one instance have told so far.
#[derive(Debug, Clone, Copy)]
pub struct Beats {
    /// The pid that sends them (the child, or a process of its group).
    pub pid: u32,
    /// When the latest one was received (ns, supervisor's clock).
    pub last_received_nanos: u64,
    /// The latest one.
    pub last: Heartbeat,
    heartbeats: RateWindow,
    published: RateWindow,
}

impl Beats {
    fn new(heartbeat: &Heartbeat, received_nanos: u64) -> Self {
        Self {
            pid: heartbeat.pid,
            last_received_nanos: received_nanos,
            last: *heartbeat,
            heartbeats: RateWindow::new(heartbeat.stamp_nanos, heartbeat.sequence),
            published: RateWindow::new(heartbeat.stamp_nanos, heartbeat.published),
        }
    }

    fn update(&mut self, heartbeat: &Heartbeat, received_nanos: u64) {
        self.last_received_nanos = received_nanos;
        self.last = *heartbeat;
        // The sender's stamps, not the arrival times: delivery jitter does not enter the rate.
        self.heartbeats
            .sample(heartbeat.stamp_nanos, heartbeat.sequence);
        self.published
            .sample(heartbeat.stamp_nanos, heartbeat.published);
    }

    /// Heartbeats per second over the last full window.
    pub fn heartbeat_hz(&self) -> Option<f64> {
        self.heartbeats.rate_hz
    }

    /// Messages published per second on the main output over the last full window.
    pub fn published_hz(&self) -> Option<f64> {
        self.published.rate_hz
    }
}

/// CPU time of a process, sampled from `/proc/<pid>/stat`.
#[derive(Debug, Clone, Copy)]
struct CpuWindow {
    start_nanos: u64,
    start_ticks: u64,
    percent: Option<f64>,
}

/// The kernel's clock ticks per second for CPU times in `/proc` (`sysconf(_SC_CLK_TCK)`).
fn clock_ticks_per_sec() -> f64 {
    // SAFETY: sysconf has no memory-safety preconditions.
    let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    // 100 is the value on every Linux configuration; sysconf only fails for unknown names.
    if ticks > 0 { ticks as f64 } else { 100.0 }
}

/// User plus system CPU time of `pid` in clock ticks: fields 14 and 15 of `/proc/<pid>/stat`
/// (proc(5)), counted after the command name, which may hold spaces and parentheses.
pub fn cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let after_name = &stat[stat.rfind(')')? + 1..];
    let mut fields = after_name.split_whitespace().skip(14 - 3);
    let user: u64 = fields.next()?.parse().ok()?;
    let system: u64 = fields.next()?.parse().ok()?;
    Some(user + system)
}

/// A started child and what is known of its health.
#[derive(Debug)]
pub struct Instance {
    /// The child; its pid is also its process group id.
    pub child: Child,
    /// The arguments it was started with.
    pub args: Vec<String>,
    /// When it was started (ns).
    pub started_nanos: u64,
    /// Whether it counts as up.
    pub ready: bool,
    /// Its heartbeats, once the first has come.
    pub beats: Option<Beats>,
    /// Why it was killed, if the supervisor killed it for a fault (hung, dead node).
    pub killed_for: Option<String>,
    cpu: Option<CpuWindow>,
}

impl Instance {
    /// A child just started at `now_nanos` with `args`.
    pub fn new(child: Child, args: Vec<String>, now_nanos: u64) -> Self {
        Self {
            child,
            args,
            started_nanos: now_nanos,
            ready: false,
            beats: None,
            killed_for: None,
            cpu: None,
        }
    }

    /// The child's pid.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Whether `pid` is this instance: the child itself, or a process of its group (a wrapper
    /// script's program, say).
    pub fn owns_pid(&self, pid: u32) -> bool {
        if pid == self.pid() || self.beats.is_some_and(|beats| beats.pid == pid) {
            return true;
        }
        let Ok(raw) = i32::try_from(pid) else {
            return false;
        };
        nix::unistd::getpgid(Some(nix::unistd::Pid::from_raw(raw)))
            .is_ok_and(|group| i64::from(group.as_raw()) == i64::from(self.pid()))
    }

    /// Takes a heartbeat of this instance received at `now_nanos`.
    pub fn on_heartbeat(&mut self, heartbeat: &Heartbeat, now_nanos: u64) {
        match &mut self.beats {
            Some(beats) => beats.update(heartbeat, now_nanos),
            None => self.beats = Some(Beats::new(heartbeat, now_nanos)),
        }
    }

    /// Samples the child's CPU time at `now_nanos`; a full window yields a new CPU share.
    pub fn sample_cpu(&mut self, now_nanos: u64) {
        if self
            .cpu
            .is_some_and(|window| now_nanos.saturating_sub(window.start_nanos) < WINDOW_NANOS)
        {
            return;
        }
        let Some(ticks) = cpu_ticks(self.pid()) else {
            return;
        };
        match &mut self.cpu {
            None => {
                self.cpu = Some(CpuWindow {
                    start_nanos: now_nanos,
                    start_ticks: ticks,
                    percent: None,
                });
            }
            Some(window) => {
                let elapsed_nanos = now_nanos.saturating_sub(window.start_nanos);
                if ticks >= window.start_ticks {
                    let cpu_secs = (ticks - window.start_ticks) as f64 / clock_ticks_per_sec();
                    window.percent = Some(100.0 * cpu_secs * 1e9 / elapsed_nanos as f64);
                    window.start_nanos = now_nanos;
                    window.start_ticks = ticks;
                }
            }
        }
    }

    /// The share of one CPU the child used over the last full window (%; above 100 for several
    /// busy threads).
    pub fn cpu_percent(&self) -> Option<f64> {
        self.cpu.and_then(|window| window.percent)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// This process's user plus system CPU time from getrusage (s).
    fn rusage_secs() -> f64 {
        let usage = nix::sys::resource::getrusage(nix::sys::resource::UsageWho::RUSAGE_SELF)
            .expect("getrusage");
        let secs = |t: nix::sys::time::TimeVal| t.tv_sec() as f64 + t.tv_usec() as f64 / 1e6;
        secs(usage.user_time()) + secs(usage.system_time())
    }

    #[test]
    fn the_cpu_time_read_from_proc_agrees_with_getrusage() {
        // Burn some CPU so both counters have something to count.
        let mut x = 0u64;
        for i in 0..50_000_000u64 {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(i);
        }
        std::hint::black_box(x);
        let before = rusage_secs();
        let ticks = cpu_ticks(std::process::id()).expect("our own stat");
        let after = rusage_secs();
        let proc_secs = ticks as f64 / clock_ticks_per_sec();
        // /proc counts whole ticks; the test's other threads may add a little meanwhile.
        let tick = 1.0 / clock_ticks_per_sec();
        assert!(
            proc_secs >= before - 2.0 * tick && proc_secs <= after + 2.0 * tick,
            "/proc says {proc_secs} s, getrusage {before}…{after} s"
        );
    }

    #[test]
    fn a_rate_is_the_counter_change_over_a_full_window() {
        let mut window = RateWindow::new(1_000, 10);
        window.sample(1_000 + WINDOW_NANOS / 2, 14);
        assert_eq!(window.rate_hz, None, "half a window gives no rate");
        // 25 counts over 1.25 s.
        window.sample(1_000 + WINDOW_NANOS * 5 / 4, 35);
        approx::assert_relative_eq!(window.rate_hz.expect("a full window"), 20.0);
        // A counter that went back restarts the window rather than giving a negative rate.
        window.sample(1_000 + WINDOW_NANOS * 3, 2);
        window.sample(1_000 + WINDOW_NANOS * 4, 12);
        approx::assert_relative_eq!(window.rate_hz.expect("a new window"), 10.0);
    }
}
