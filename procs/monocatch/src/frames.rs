//! `monocatch frames …`: look at the camera frames on the bus.

use std::io::Write;
use std::time::Duration;

use anyhow::bail;
use clap::{Args, Subcommand};
use grabber::TestPattern;
use serde::Serialize;
use shared_types::bus::Bus;
use shared_types::clock::monotonic_nanos;
use shared_types::messages::{FrameHeader, Stage};
use shared_types::services::{DEFAULT_DOMAIN, FRAMES_QOS};

use crate::profile::{Latency, latency_histogram};

/// Tools on the frame stream.
#[derive(Debug, Subcommand)]
pub enum FramesCommand {
    /// Subscribe to the frames and report their rate, losses and delivery latency; optionally
    /// check every pixel against the grabber's test pattern.
    Watch(WatchArgs),
}

/// Options of `monocatch frames watch`.
#[derive(Debug, Args)]
pub struct WatchArgs {
    /// Bus domain of the cell.
    #[arg(long, env = "MONOCATCH_DOMAIN", default_value = DEFAULT_DOMAIN)]
    domain: String,
    /// Stop after this many frames (0: until no frame came for --idle-secs).
    #[arg(long, default_value_t = 0)]
    count: u64,
    /// Check every pixel of every frame against the `pattern` source.
    #[arg(long)]
    verify_pattern: bool,
    /// Fail at the first lost or corrupt frame instead of counting it.
    #[arg(long)]
    strict: bool,
    /// Frames the subscriber buffers (the service allows up to 32).
    #[arg(long, default_value_t = FRAMES_QOS.subscriber_max_buffer)]
    buffer: usize,
    /// Give up when no frame arrives for this long (s).
    #[arg(long, default_value_t = 30.0)]
    idle_secs: f64,
    /// Print a progress line every this many frames (0: never).
    #[arg(long, default_value_t = 0)]
    progress_every: u64,
    /// Print the summary as one JSON line.
    #[arg(long)]
    json: bool,
}

/// What `watch` saw.
#[derive(Debug, Serialize)]
struct Summary {
    /// Frames received.
    frames: u64,
    /// Source sessions seen (a restarted grabber starts a new one).
    sessions: u64,
    /// Frames missing from the sequences.
    lost: u64,
    /// Frames whose geometry or pixels were wrong.
    corrupt: u64,
    /// Mean rate over the run (frames per second).
    rate_fps: f64,
    /// From the grabber's send to this process holding the frame.
    delivery: Latency,
    /// From the end of the exposure to this process holding the frame.
    since_exposure: Latency,
}

/// Follows the sequence numbers of the sessions of one source.
#[derive(Debug, Default)]
struct SequenceTracker {
    source_start_nanos: Option<u64>,
    next_sequence: u64,
    sessions: u64,
    lost: u64,
}

/// What a frame's sequence number says.
#[derive(Debug, PartialEq, Eq)]
enum Arrival {
    /// The frame expected next.
    InOrder,
    /// The first frame of a new source session.
    NewSession,
    /// `missing` frames are missing before this one.
    Gap { missing: u64 },
    /// A frame older than one already seen.
    Reordered,
}

impl SequenceTracker {
    fn observe(&mut self, header: &FrameHeader) -> Arrival {
        let arrival = if self.source_start_nanos != Some(header.source_start_nanos) {
            self.source_start_nanos = Some(header.source_start_nanos);
            self.sessions += 1;
            if header.sequence == 0 {
                Arrival::NewSession
            } else {
                Arrival::Gap {
                    missing: header.sequence,
                }
            }
        } else if header.sequence == self.next_sequence {
            Arrival::InOrder
        } else if header.sequence > self.next_sequence {
            Arrival::Gap {
                missing: header.sequence - self.next_sequence,
            }
        } else {
            return Arrival::Reordered;
        };
        if let Arrival::Gap { missing } = arrival {
            self.lost += missing;
        }
        self.next_sequence = header.sequence + 1;
        arrival
    }
}

/// Runs a `frames` subcommand.
pub fn run(command: FramesCommand) -> anyhow::Result<()> {
    match command {
        FramesCommand::Watch(args) => watch(&args),
    }
}

fn watch(args: &WatchArgs) -> anyhow::Result<()> {
    let bus = Bus::open(&args.domain, "frames-watch")?;
    let subscriber = bus.frame_subscriber(args.buffer)?;
    let mut out = std::io::stdout().lock();
    // Tells a script or test that frames published from now on will be seen.
    writeln!(out, "subscribed to the frames of domain {}", args.domain)?;
    out.flush()?;

    let mut tracker = SequenceTracker::default();
    // 1 ns to 60 s at 3 significant digits; longer waits saturate at 60 s.
    let mut delivery = latency_histogram();
    let mut since_exposure = latency_histogram();
    let (mut frames, mut corrupt) = (0u64, 0u64);
    let mut first_nanos = None;
    let mut last_nanos = monotonic_nanos();
    let idle_nanos = (args.idle_secs * 1e9) as u64;

    while args.count == 0 || frames < args.count {
        let Some(frame) = subscriber.wait(Duration::from_millis(100))? else {
            if monotonic_nanos() - last_nanos > idle_nanos {
                if args.count > 0 {
                    bail!(
                        "no frame for {} s after {frames} of {} frames",
                        args.idle_secs,
                        args.count
                    );
                }
                break;
            }
            continue;
        };
        let now = monotonic_nanos();
        last_nanos = now;
        first_nanos.get_or_insert(now);
        frames += 1;
        let header = *frame.user_header();
        let grabber = header.trace.stage(Stage::Grabber);
        delivery.saturating_record(now.saturating_sub(grabber.emitted_nanos));
        since_exposure.saturating_record(now.saturating_sub(header.exposure_end_nanos));

        match tracker.observe(&header) {
            Arrival::InOrder => {}
            Arrival::NewSession => {
                writeln!(out, "session {} started", tracker.sessions)?;
                out.flush()?;
            }
            Arrival::Gap { missing } if args.strict => {
                bail!("{missing} frames lost before frame {}", header.sequence)
            }
            Arrival::Gap { .. } => {}
            Arrival::Reordered => bail!(
                "frame {} arrived after frame {}",
                header.sequence,
                tracker.next_sequence - 1
            ),
        }

        let check = header
            .validate(frame.payload().len())
            .map_err(anyhow::Error::from)
            .and_then(|_| {
                if args.verify_pattern {
                    let pattern = TestPattern {
                        width: header.width,
                        height: header.height,
                    };
                    pattern.verify(&header, frame.payload())?;
                }
                Ok(())
            });
        if let Err(error) = check {
            corrupt += 1;
            if args.strict {
                return Err(error.context("corrupt frame"));
            }
        }
        if args.progress_every > 0 && frames % args.progress_every == 0 {
            writeln!(out, "received {frames} frames")?;
            out.flush()?;
        }
    }

    let span_secs = first_nanos.map_or(0.0, |first| (last_nanos - first) as f64 / 1e9);
    let summary = Summary {
        frames,
        sessions: tracker.sessions,
        lost: tracker.lost,
        corrupt,
        rate_fps: if span_secs > 0.0 {
            (frames - 1) as f64 / span_secs
        } else {
            0.0
        },
        delivery: Latency::of(&delivery),
        since_exposure: Latency::of(&since_exposure),
    };
    if args.json {
        writeln!(out, "{}", serde_json::to_string(&summary)?)?;
    } else {
        writeln!(
            out,
            "{} frames in {} session(s), {} lost, {} corrupt, {:.1} fps\n\
             delivery        p50 {:.1} µs  p99 {:.1} µs  max {:.1} µs\n\
             since exposure  p50 {:.1} µs  p99 {:.1} µs  max {:.1} µs",
            summary.frames,
            summary.sessions,
            summary.lost,
            summary.corrupt,
            summary.rate_fps,
            summary.delivery.p50_us,
            summary.delivery.p99_us,
            summary.delivery.max_us,
            summary.since_exposure.p50_us,
            summary.since_exposure.p99_us,
            summary.since_exposure.max_us,
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(source_start_nanos: u64, sequence: u64) -> FrameHeader {
        FrameHeader {
            source_start_nanos,
            sequence,
            ..FrameHeader::default()
        }
    }

    #[test]
    fn tracker_counts_gaps_sessions_and_reordering() {
        let mut sut = SequenceTracker::default();
        assert_eq!(sut.observe(&frame(7, 0)), Arrival::NewSession);
        assert_eq!(sut.observe(&frame(7, 1)), Arrival::InOrder);
        assert_eq!(sut.observe(&frame(7, 4)), Arrival::Gap { missing: 2 });
        assert_eq!(sut.observe(&frame(7, 3)), Arrival::Reordered);
        // A restarted source starts a new session from 0 ...
        assert_eq!(sut.observe(&frame(9, 0)), Arrival::NewSession);
        assert_eq!(sut.observe(&frame(9, 1)), Arrival::InOrder);
        // ... and one joined late has lost its first frames.
        assert_eq!(sut.observe(&frame(11, 5)), Arrival::Gap { missing: 5 });
        assert_eq!(sut.sessions, 3);
        assert_eq!(sut.lost, 7);
    }
}
