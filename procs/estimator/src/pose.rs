//! The camera pose at an exposure, interpolated from the robot's state stream.
//!
//! The paper synchronises kinematics and vision by estimating the latency between them; here that
//! offset is a configured parameter: the pose of a detection is the [`PoseHistory`] evaluated at
//! the exposure midpoint plus the offset. Between two states the position is interpolated
//! linearly and the rotation by slerp,
//!
//! `c(t) = c_a + s·(c_b − c_a)`, `R(t) = R_a·(R_aᵀ·R_b)^s`, `s = (t − t_a)/(t_b − t_a)`,
//!
//! and beyond the newest (or oldest) state the same formulas extrapolate from the two nearest
//! states, but only up to a bound: a pose guessed far from any measured state is refused.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use shared_types::messages::RobotState;

/// One camera pose of the robot state stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    /// When the joints were measured (CLOCK_MONOTONIC, ns).
    pub stamp_nanos: u64,
    /// Camera pose in the world at that time.
    pub world_from_camera: Isometry3<f64>,
}

/// A [`RobotState`] whose camera pose cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseSampleError {
    /// The position or the quaternion holds a NaN or an infinity.
    #[error("robot state {cycle}: the camera pose is not finite")]
    NotFinite {
        /// The controller cycle.
        cycle: u64,
    },
    /// The quaternion's norm is far from 1 (it is normalised when within 1 %).
    #[error("robot state {cycle}: camera quaternion norm {norm} is not 1")]
    NotUnit {
        /// The controller cycle.
        cycle: u64,
        /// Its norm.
        norm: f64,
    },
    /// Its stamp is not after the newest state held.
    #[error(
        "robot state {cycle} at {stamp_nanos} ns does not follow the newest at {newest_nanos} ns"
    )]
    OutOfOrder {
        /// The controller cycle.
        cycle: u64,
        /// Its stamp.
        stamp_nanos: u64,
        /// The newest stamp held.
        newest_nanos: u64,
    },
}

/// A camera position and quaternion that do not make a pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PosePartsError {
    /// A number is NaN or infinite.
    #[error("the camera pose is not finite")]
    NotFinite,
    /// The quaternion's norm is more than 1 % away from 1.
    #[error("camera quaternion norm {norm} is not 1")]
    NotUnit {
        /// Its norm.
        norm: f64,
    },
}

/// The camera pose of a position (m) and an `[x, y, z, w]` quaternion, which is normalised when
/// its norm is within 1 % of 1.
pub fn pose_from_parts(
    position_m: [f64; 3],
    rotation_xyzw: [f64; 4],
) -> Result<Isometry3<f64>, PosePartsError> {
    let finite = position_m
        .iter()
        .chain(&rotation_xyzw)
        .all(|v| v.is_finite());
    if !finite {
        return Err(PosePartsError::NotFinite);
    }
    let [x, y, z, w] = rotation_xyzw;
    let q = Quaternion::new(w, x, y, z);
    let norm = q.norm();
    if (norm - 1.0).abs() > 0.01 {
        return Err(PosePartsError::NotUnit { norm });
    }
    Ok(Isometry3::from_parts(
        Translation3::from(Vector3::from(position_m)),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// Why no pose could be given for a time.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseLookupError {
    /// No robot state has been received yet.
    #[error("no robot state received yet")]
    Empty,
    /// The time lies further from the states held than extrapolation is allowed.
    #[error(
        "no camera pose at {at_nanos} ns: the robot states held span {oldest_nanos}..{newest_nanos} ns \
         and extrapolation is limited to {limit_nanos} ns"
    )]
    OutOfRange {
        /// The time asked for.
        at_nanos: u64,
        /// The oldest state held.
        oldest_nanos: u64,
        /// The newest state held.
        newest_nanos: u64,
        /// The extrapolation bound.
        limit_nanos: u64,
    },
}

/// The last second (or so) of camera poses, in a ring allocated once.
#[derive(Debug, Clone)]
pub struct PoseHistory {
    samples: Vec<PoseSample>,
    /// Index of the oldest sample once the ring is full.
    head: usize,
    capacity: usize,
    max_extrapolation_nanos: u64,
}

impl PoseHistory {
    /// A ring of `capacity` poses (at least 2) that extrapolates up to `max_extrapolation_nanos`.
    pub fn new(capacity: usize, max_extrapolation_nanos: u64) -> Self {
        let capacity = capacity.max(2);
        Self {
            samples: Vec::with_capacity(capacity),
            head: 0,
            capacity,
            max_extrapolation_nanos,
        }
    }

    /// Poses held.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether no pose is held.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Forgets every pose (the controller restarted, its clock may differ).
    pub fn clear(&mut self) {
        self.samples.clear();
        self.head = 0;
    }

    /// The `i`-th oldest pose.
    fn get(&self, i: usize) -> &PoseSample {
        &self.samples[(self.head + i) % self.samples.len()]
    }

    /// The newest pose, if any.
    pub fn newest(&self) -> Option<&PoseSample> {
        (!self.samples.is_empty()).then(|| self.get(self.samples.len() - 1))
    }

    /// Adds a pose newer than every pose held, dropping the oldest when full.
    pub fn push(&mut self, sample: PoseSample) -> Result<(), u64> {
        if let Some(newest) = self.newest()
            && sample.stamp_nanos <= newest.stamp_nanos
        {
            return Err(newest.stamp_nanos);
        }
        if self.samples.len() < self.capacity {
            self.samples.push(sample);
        } else {
            self.samples[self.head] = sample;
            self.head = (self.head + 1) % self.capacity;
        }
        Ok(())
    }

    /// Adds the camera pose of a robot state.
    pub fn push_state(&mut self, state: &RobotState) -> Result<(), PoseSampleError> {
        let cycle = state.cycle;
        let world_from_camera = pose_from_parts(
            state.camera_position_in_world_m,
            state.world_from_camera_rotation_xyzw,
        )
        .map_err(|e| match e {
            PosePartsError::NotUnit { norm } => PoseSampleError::NotUnit { cycle, norm },
            PosePartsError::NotFinite => PoseSampleError::NotFinite { cycle },
        })?;
        self.push(PoseSample {
            stamp_nanos: state.stamp_nanos,
            world_from_camera,
        })
        .map_err(|newest_nanos| PoseSampleError::OutOfOrder {
            cycle,
            stamp_nanos: state.stamp_nanos,
            newest_nanos,
        })
    }

    /// The camera pose at `at_nanos` (see the module documentation).
    pub fn pose_at(&self, at_nanos: u64) -> Result<Isometry3<f64>, PoseLookupError> {
        let n = self.samples.len();
        if n == 0 {
            return Err(PoseLookupError::Empty);
        }
        let oldest = *self.get(0);
        let newest = *self.get(n - 1);
        let limit = self.max_extrapolation_nanos;
        let out_of_range = || PoseLookupError::OutOfRange {
            at_nanos,
            oldest_nanos: oldest.stamp_nanos,
            newest_nanos: newest.stamp_nanos,
            limit_nanos: limit,
        };
        if at_nanos.saturating_add(limit) < oldest.stamp_nanos
            || at_nanos > newest.stamp_nanos.saturating_add(limit)
        {
            return Err(out_of_range());
        }
        if n == 1 {
            return Ok(oldest.world_from_camera);
        }
        // The two states around `at_nanos`, or the two nearest when it lies outside.
        let (a, b) = if at_nanos <= oldest.stamp_nanos {
            (oldest, *self.get(1))
        } else if at_nanos >= newest.stamp_nanos {
            (*self.get(n - 2), newest)
        } else {
            // Binary search for the first pose after `at_nanos`.
            let (mut low, mut high) = (0, n - 1);
            while high - low > 1 {
                let mid = (low + high) / 2;
                if self.get(mid).stamp_nanos <= at_nanos {
                    low = mid;
                } else {
                    high = mid;
                }
            }
            (*self.get(low), *self.get(high))
        };
        Ok(interpolate(&a, &b, at_nanos))
    }
}

/// Linear interpolation of the position and slerp of the rotation between `a` and `b` at
/// `at_nanos` (extrapolating when it lies outside them); `a` is older than `b`.
pub fn interpolate(a: &PoseSample, b: &PoseSample, at_nanos: u64) -> Isometry3<f64> {
    let span = b.stamp_nanos as f64 - a.stamp_nanos as f64;
    let s = if span > 0.0 {
        (at_nanos as f64 - a.stamp_nanos as f64) / span
    } else {
        0.0
    };
    let ca = a.world_from_camera.translation.vector;
    let cb = b.world_from_camera.translation.vector;
    let position = ca + (cb - ca) * s;
    let ra = a.world_from_camera.rotation;
    let rb = b.world_from_camera.rotation;
    // R_a·(R_aᵀ·R_b)^s, through the shorter arc.
    let delta = ra.inverse() * rb;
    let rotation = match delta.axis_angle() {
        Some((axis, angle)) => ra * UnitQuaternion::from_axis_angle(&axis, angle * s),
        None => ra,
    };
    Isometry3::from_parts(Translation3::from(position), rotation)
}
