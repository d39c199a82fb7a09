//! Every service on the bus: its name, its payload type and its quality of service, in one place.
//!
//! Overflow policy, the same for every service: a full subscriber buffer loses its **oldest**
//! sample (iceoryx2's safe overflow). A slow, stopped or killed subscriber therefore never blocks a
//! publisher — the camera keeps its rate and the controller's 2 ms cycle never waits on anyone —
//! and a subscriber sees what it lost as a gap in the sequence numbers. Where every sample matters
//! (recording, verification) the subscriber asks for a deep buffer, up to the service's maximum.

use core::marker::PhantomData;

use crate::messages::{
    BallEstimate, BallMeasurement, CellEvent, CellTruth, Detection, GripperCommand, Heartbeat,
    RobotState,
};

/// The quality of service of one service, fixed when the first process creates it; every process
/// opens it with the same values, so they always agree.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Samples a subscriber that connects late receives at once.
    pub history: usize,
    /// The largest buffer a subscriber may ask for.
    pub subscriber_max_buffer: usize,
    /// Publishers that may exist at once.
    pub max_publishers: usize,
    /// Subscribers that may exist at once.
    pub max_subscribers: usize,
}

/// A service carrying fixed-size messages of type `T`.
#[derive(Debug)]
pub struct Topic<T> {
    /// Service name inside the bus domain.
    pub name: &'static str,
    /// Its quality of service.
    pub qos: Qos,
    payload: PhantomData<fn() -> T>,
}

impl<T> Topic<T> {
    const fn new(name: &'static str, qos: Qos) -> Self {
        Self {
            name,
            qos,
            payload: PhantomData,
        }
    }
}

/// Camera frames: a [`FrameHeader`](crate::messages::FrameHeader) over a `[u8]` pixel slice.
///
/// One publisher (the grabber, or a replay in its place: a second one is refused, so two cameras
/// can never interleave on one stream). No history: a stale frame is worthless. Buffers up to 32
/// frames (≈ 230 ms at 140 fps) so a recorder or a verifier rides out a scheduling stall; the
/// detector asks for 2 and takes the newest.
pub const FRAMES_SERVICE: &str = "camera/frames";
/// Quality of service of [`FRAMES_SERVICE`].
pub const FRAMES_QOS: Qos = Qos {
    history: 0,
    subscriber_max_buffer: 32,
    max_publishers: 1,
    max_subscribers: 4,
};

/// One [`Detection`] per frame. One publisher; a buffer of a second of frames for the estimator
/// and recorders.
pub const DETECTIONS: Topic<Detection> = Topic::new(
    "detector/detections",
    Qos {
        history: 0,
        subscriber_max_buffer: 256,
        max_publishers: 1,
        max_subscribers: 8,
    },
);

/// [`BallEstimate`]s. Two publishers, so a replacement estimator can start beside the running one
/// during a hot swap; a history of 1 gives a restarted controller the current estimate at once.
pub const ESTIMATES: Topic<BallEstimate> = Topic::new(
    "estimator/estimates",
    Qos {
        history: 1,
        subscriber_max_buffer: 64,
        max_publishers: 2,
        max_subscribers: 8,
    },
);

/// Every [`BallMeasurement`] the estimator uses. Two publishers, as for [`ESTIMATES`]; a history
/// of 512 (more than three seconds at 140 fps, longer than any throw) is the measurement history a
/// replacement estimator reads when it starts mid-throw.
pub const MEASUREMENTS: Topic<BallMeasurement> = Topic::new(
    "estimator/measurements",
    Qos {
        history: 512,
        subscriber_max_buffer: 512,
        max_publishers: 2,
        max_subscribers: 8,
    },
);

/// [`Heartbeat`]s of every process, for the supervisor and `monocatch ctl`.
pub const HEARTBEATS: Topic<Heartbeat> = Topic::new(
    "monocatch/heartbeats",
    Qos {
        history: 0,
        subscriber_max_buffer: 256,
        max_publishers: 32,
        max_subscribers: 4,
    },
);

/// [`RobotState`] every 2 ms. The estimator interpolates the camera pose at each exposure from
/// it, so a subscriber may buffer half a second of states.
pub const ROBOT_STATE: Topic<RobotState> = Topic::new(
    "controller/robot_state",
    Qos {
        history: 1,
        subscriber_max_buffer: 256,
        max_publishers: 1,
        max_subscribers: 8,
    },
);

/// [`GripperCommand`]s from the controller. History 1: a restarted gripper driver learns the
/// last command.
pub const GRIPPER: Topic<GripperCommand> = Topic::new(
    "controller/gripper",
    Qos {
        history: 1,
        subscriber_max_buffer: 8,
        max_publishers: 1,
        max_subscribers: 4,
    },
);

/// Ground truth of the simulated cell ([`CellTruth`]) at every physics step (0.25–0.5 ms). Only
/// the simulated camera, which renders motion blur from it, and the evaluation subscribe: the
/// pipeline never does, and a test checks it. A buffer of 256 steps holds more than one exposure.
pub const TRUTH: Topic<CellTruth> = Topic::new(
    "cell/truth",
    Qos {
        history: 0,
        subscriber_max_buffer: 1024,
        max_publishers: 1,
        max_subscribers: 4,
    },
);

/// The simulated cell's [`CellEvent`]s: throws released and their outcomes. Evaluation only.
pub const CELL_EVENTS: Topic<CellEvent> = Topic::new(
    "cell/events",
    Qos {
        history: 4,
        subscriber_max_buffer: 64,
        max_publishers: 1,
        max_subscribers: 4,
    },
);

/// The domain processes use unless told otherwise; every iceoryx2 resource of one domain is
/// separate from every other's, so tests and several cells can run side by side.
pub const DEFAULT_DOMAIN: &str = "monocatch";
