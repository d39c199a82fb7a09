//! The `sim` source's memory of ground truth: a bounded ring of the most recent truth samples,
//! from which each frame takes the samples spanning its exposure.

use std::collections::VecDeque;

use crate::render::SceneSample;

/// The most recent truth samples, oldest first, at most `capacity` of them; nothing is
/// allocated after [`TruthRing::with_capacity`].
#[derive(Debug, Clone)]
pub struct TruthRing {
    samples: VecDeque<SceneSample>,
    capacity: usize,
}

/// The samples for an exposure are not (or no longer) in the ring.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum WindowError {
    /// No truth has arrived.
    #[error("no ground truth has arrived")]
    Empty,
    /// The newest sample is older than the exposure's end: truth for it has not arrived yet.
    #[error("newest truth is at {newest_nanos} ns, the exposure ends at {end_nanos} ns")]
    NotYet {
        /// Stamp of the newest sample.
        newest_nanos: u64,
        /// Exposure end.
        end_nanos: u64,
    },
    /// The oldest sample is newer than the exposure's start: the truth before it is gone (or
    /// never came).
    #[error("oldest truth is at {oldest_nanos} ns, after the exposure's start at {start_nanos} ns")]
    Gone {
        /// Stamp of the oldest sample.
        oldest_nanos: u64,
        /// Exposure start.
        start_nanos: u64,
    },
}

impl TruthRing {
    /// An empty ring holding up to `capacity` samples (at least 2).
    pub fn with_capacity(capacity: usize) -> Self {
        let capacity = capacity.max(2);
        Self {
            samples: VecDeque::with_capacity(capacity),
            capacity,
        }
    }

    /// Adds the newest sample, dropping the oldest when full. A sample older than the newest
    /// held means the cell restarted its clock: the ring starts again from it.
    pub fn push(&mut self, sample: SceneSample) {
        if self
            .samples
            .back()
            .is_some_and(|newest| sample.stamp_nanos < newest.stamp_nanos)
        {
            self.samples.clear();
        }
        if self.samples.len() == self.capacity {
            self.samples.pop_front();
        }
        self.samples.push_back(sample);
    }

    /// How many samples are held.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether none is held.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Stamp of the newest sample.
    pub fn newest_nanos(&self) -> Option<u64> {
        self.samples.back().map(|s| s.stamp_nanos)
    }

    /// Replaces `out`'s contents with the samples spanning `[start_nanos, end_nanos]`: from the
    /// last at or before the start to the first at or after the end. `out` keeps its capacity,
    /// so with a capacity of the ring's nothing is allocated.
    pub fn window(
        &self,
        start_nanos: u64,
        end_nanos: u64,
        out: &mut Vec<SceneSample>,
    ) -> Result<(), WindowError> {
        let (Some(oldest), Some(newest)) = (self.samples.front(), self.samples.back()) else {
            return Err(WindowError::Empty);
        };
        if newest.stamp_nanos < end_nanos {
            return Err(WindowError::NotYet {
                newest_nanos: newest.stamp_nanos,
                end_nanos,
            });
        }
        if oldest.stamp_nanos > start_nanos {
            return Err(WindowError::Gone {
                oldest_nanos: oldest.stamp_nanos,
                start_nanos,
            });
        }
        let first = self
            .samples
            .partition_point(|s| s.stamp_nanos <= start_nanos)
            .saturating_sub(1);
        let last = self.samples.partition_point(|s| s.stamp_nanos < end_nanos);
        out.clear();
        out.extend(self.samples.range(first..=last).copied());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Isometry3;

    fn sample(stamp_nanos: u64) -> SceneSample {
        SceneSample {
            stamp_nanos,
            ball: None,
            world_from_camera: Isometry3::identity(),
            illumination: 1.0,
            shadow_depth: 0.0,
            sensor_noise_sd_dn: 0.0,
        }
    }

    fn stamps(samples: &[SceneSample]) -> Vec<u64> {
        samples.iter().map(|s| s.stamp_nanos).collect()
    }

    #[test]
    fn window_brackets_the_exposure_with_the_samples_just_outside_it() {
        let mut ring = TruthRing::with_capacity(8);
        for t in [0, 250, 500, 750, 1000, 1250] {
            ring.push(sample(t));
        }
        let mut out = Vec::with_capacity(8);
        ring.window(300, 900, &mut out).unwrap();
        assert_eq!(stamps(&out), vec![250, 500, 750, 1000]);
        // Stamps that fall exactly on the ends need nothing beyond them.
        ring.window(250, 750, &mut out).unwrap();
        assert_eq!(stamps(&out), vec![250, 500, 750]);
    }

    #[test]
    fn a_full_ring_forgets_its_oldest_and_says_what_is_missing() {
        let mut ring = TruthRing::with_capacity(3);
        let mut out = Vec::new();
        assert_eq!(ring.window(0, 1, &mut out), Err(WindowError::Empty));
        for t in [0, 10, 20, 30] {
            ring.push(sample(t));
        }
        assert_eq!(ring.len(), 3);
        assert_eq!(
            ring.window(5, 15, &mut out),
            Err(WindowError::Gone {
                oldest_nanos: 10,
                start_nanos: 5
            })
        );
        assert_eq!(
            ring.window(25, 35, &mut out),
            Err(WindowError::NotYet {
                newest_nanos: 30,
                end_nanos: 35
            })
        );
    }

    #[test]
    fn a_clock_that_goes_back_restarts_the_ring() {
        let mut ring = TruthRing::with_capacity(4);
        for t in [100, 200, 300] {
            ring.push(sample(t));
        }
        ring.push(sample(50));
        assert_eq!(ring.len(), 1);
        assert_eq!(ring.newest_nanos(), Some(50));
    }
}
