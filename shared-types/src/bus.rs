//! The typed bus: iceoryx2 publish–subscribe plus an event per service, so a subscriber sleeps
//! (in a [`WaitSet`] or in [`Subscriber::wait`]) until data arrives instead of polling.
//!
//! Every publisher notifies its service's event after each send; every subscriber owns a listener
//! on it and can be attached to a `WaitSet`. The services and their QoS are in
//! [`crate::services`]. [`Bus::open`] first removes the stale resources of dead nodes in its
//! domain, so a process restarted after `kill -9` opens its services again.
//!
//! ```no_run
//! use shared_types::bus::Bus;
//! use shared_types::services::{DEFAULT_DOMAIN, DETECTIONS};
//! # fn main() -> Result<(), shared_types::bus::BusError> {
//! let bus = Bus::open(DEFAULT_DOMAIN, "example")?;
//! let detections = bus.subscriber(&DETECTIONS, 16)?;
//! if let Some(detection) = detections.wait(core::time::Duration::from_millis(100))? {
//!     println!("frame {} has {} circles", detection.frame_sequence, detection.circle_count);
//! }
//! # Ok(())
//! # }
//! ```

use core::fmt::Debug;
use core::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

type PubSubFactory<T, H> = PortFactory<ipc::Service, T, H>;

use crate::messages::{
    BallEstimate, BallMeasurement, CellEvent, CellTruth, Detection, FrameHeader, GripperCommand,
    Heartbeat, RobotState,
};
use crate::services::{FRAMES_QOS, FRAMES_SERVICE, Qos, Topic};

/// A bus operation failed. Each variant names the service and what was attempted.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The domain or a service name is not a valid iceoryx2 name.
    #[error("invalid bus name {name:?}: {reason}")]
    InvalidName {
        /// The offending name.
        name: String,
        /// Why iceoryx2 refused it.
        reason: String,
    },
    /// The node of this process could not be created.
    #[error("cannot create the bus node {node:?} in domain {domain:?}: {reason}")]
    Node {
        /// Domain.
        domain: String,
        /// Node (process) name.
        node: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// A service could not be opened or created, e.g. because another process created it with a
    /// different message type version.
    #[error("cannot open service {service:?}: {reason}")]
    Service {
        /// Service name.
        service: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
    /// A publisher, subscriber, notifier or listener could not be created.
    #[error("cannot create a {port} on {service:?}: {reason}")]
    Port {
        /// Service name.
        service: &'static str,
        /// What kind of port.
        port: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
    /// A subscriber asked for a buffer beyond the service's maximum.
    #[error("subscriber buffer {requested} on {service:?} exceeds the service's maximum {max}")]
    BufferTooLarge {
        /// Service name.
        service: &'static str,
        /// Requested size.
        requested: usize,
        /// The maximum of the service's QoS.
        max: usize,
    },
    /// Loaning, sending, receiving or waiting failed.
    #[error("{operation} on {service:?} failed: {reason}")]
    Transfer {
        /// Service name.
        service: &'static str,
        /// What was attempted.
        operation: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
}

fn transfer<E: Debug>(
    service: &'static str,
    operation: &'static str,
) -> impl FnOnce(E) -> BusError {
    move |reason| BusError::Transfer {
        service,
        operation,
        reason: format!("{reason:?}"),
    }
}

fn port<E: Debug>(service: &'static str, port: &'static str) -> impl FnOnce(E) -> BusError {
    move |reason| BusError::Port {
        service,
        port,
        reason: format!("{reason:?}"),
    }
}

fn service<E: Debug>(service: &'static str) -> impl FnOnce(E) -> BusError {
    move |reason| BusError::Service {
        service,
        reason: format!("{reason:?}"),
    }
}

/// A message type that travels on a [`Topic`].
pub trait Message: Debug + Copy + ZeroCopySend + 'static {}
impl Message for Detection {}
impl Message for BallEstimate {}
impl Message for RobotState {}
impl Message for GripperCommand {}
impl Message for CellTruth {}
impl Message for CellEvent {}
impl Message for BallMeasurement {}
impl Message for Heartbeat {}

/// A process subscribed to a service ([`Bus::subscriber_processes`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SubscriberProcess {
    /// The name its node was opened with ([`Bus::open`]'s `process`).
    pub node_name: String,
    /// Its process id.
    pub pid: u32,
}

/// One process's connection to the bus.
#[derive(Debug)]
pub struct Bus {
    node: Node<ipc::Service>,
    removed_dead_nodes: u64,
}

impl Bus {
    /// Joins `domain` as the node `process`, after removing the stale resources of every dead
    /// node of the domain (a process killed with SIGKILL leaves its ports registered).
    pub fn open(domain: &str, process: &str) -> Result<Self, BusError> {
        // iceoryx2 warns on stderr that it runs on its built-in defaults, which is what we want;
        // IOX2_LOG_LEVEL still raises its verbosity when debugging.
        set_log_level_from_env_or(LogLevel::Error);
        let mut config = Config::global_config().clone();
        config.global.prefix =
            FileName::new(domain.as_bytes()).map_err(|e| BusError::InvalidName {
                name: domain.to_owned(),
                reason: format!("{e:?}"),
            })?;
        let name = NodeName::new(process).map_err(|e| BusError::InvalidName {
            name: process.to_owned(),
            reason: format!("{e:?}"),
        })?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            // The process decides what SIGINT/SIGTERM mean (e.g. bring the arm to rest first).
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| BusError::Node {
                domain: domain.to_owned(),
                node: process.to_owned(),
                reason: format!("{e:?}"),
            })?;
        let cleanup = node.blocking_cleanup_dead_nodes(Duration::from_secs(1));
        if cleanup.failed_cleanups > 0 {
            tracing::warn!(
                failed = cleanup.failed_cleanups,
                "could not remove the resources of some dead nodes"
            );
        }
        Ok(Self {
            node,
            removed_dead_nodes: cleanup.cleanups,
        })
    }

    /// The live processes subscribed to `topic`: each subscriber's node name and process id. This
    /// is how a test proves which processes read a service (ground truth, say).
    pub fn subscriber_processes<T: Message>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Vec<SubscriberProcess>, BusError> {
        let mut node_ids = Vec::new();
        self.topic_service(topic)?
            .dynamic_config()
            .list_subscribers(|details| {
                node_ids.push(details.node_id);
                CallbackProgression::Continue
            });
        let mut found = Vec::new();
        Node::<ipc::Service>::list(self.node.config(), |state| {
            if let NodeState::Alive(view) = state
                && node_ids.contains(view.id())
                && let Some(details) = view.details()
            {
                for _ in node_ids.iter().filter(|id| *id == view.id()) {
                    found.push(SubscriberProcess {
                        node_name: details.name().as_str().to_owned(),
                        pid: details.process_id().value() as u32,
                    });
                }
            }
            CallbackProgression::Continue
        })
        .map_err(|e| BusError::Service {
            service: topic.name,
            reason: format!("listing the nodes: {e:?}"),
        })?;
        Ok(found)
    }

    /// How many dead nodes [`Bus::open`] cleaned up.
    pub fn removed_dead_nodes(&self) -> u64 {
        self.removed_dead_nodes
    }

    /// A WaitSet to which subscribers can be attached.
    pub fn waitset(&self) -> Result<WaitSet<ipc::Service>, BusError> {
        WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(port("-", "waitset"))
    }

    fn service_name(name: &'static str) -> Result<ServiceName, BusError> {
        ServiceName::new(name).map_err(|e| BusError::InvalidName {
            name: name.to_owned(),
            reason: format!("{e:?}"),
        })
    }

    fn event(&self, name: &'static str, qos: &Qos) -> Result<EventFactory<ipc::Service>, BusError> {
        self.node
            .service_builder(&Self::service_name(name)?)
            .event()
            .max_notifiers(qos.max_publishers)
            .max_listeners(qos.max_subscribers)
            .open_or_create()
            .map_err(service(name))
    }

    fn notifier(&self, name: &'static str, qos: &Qos) -> Result<Notifier<ipc::Service>, BusError> {
        self.event(name, qos)?
            .notifier_builder()
            .create()
            .map_err(port(name, "notifier"))
    }

    fn listener(&self, name: &'static str, qos: &Qos) -> Result<Listener<ipc::Service>, BusError> {
        self.event(name, qos)?
            .listener_builder()
            .create()
            .map_err(port(name, "listener"))
    }

    fn check_buffer(name: &'static str, qos: &Qos, buffer: usize) -> Result<usize, BusError> {
        if buffer > qos.subscriber_max_buffer {
            return Err(BusError::BufferTooLarge {
                service: name,
                requested: buffer,
                max: qos.subscriber_max_buffer,
            });
        }
        Ok(buffer.max(1))
    }

    fn topic_service<T: Message>(
        &self,
        topic: &Topic<T>,
    ) -> Result<PubSubFactory<T, ()>, BusError> {
        self.node
            .service_builder(&Self::service_name(topic.name)?)
            .publish_subscribe::<T>()
            .history_size(topic.qos.history)
            .subscriber_max_buffer_size(topic.qos.subscriber_max_buffer)
            .max_publishers(topic.qos.max_publishers)
            .max_subscribers(topic.qos.max_subscribers)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(service(topic.name))
    }

    /// A publisher of `topic`.
    pub fn publisher<T: Message>(&self, topic: &Topic<T>) -> Result<Publisher<T>, BusError> {
        let publisher = self
            .topic_service(topic)?
            .publisher_builder()
            .create()
            .map_err(port(topic.name, "publisher"))?;
        Ok(Publisher {
            publisher,
            notifier: self.notifier(topic.name, &topic.qos)?,
            service: topic.name,
        })
    }

    /// A subscriber of `topic` that buffers up to `buffer` samples (oldest lost first).
    pub fn subscriber<T: Message>(
        &self,
        topic: &Topic<T>,
        buffer: usize,
    ) -> Result<Subscriber<T>, BusError> {
        let buffer = Self::check_buffer(topic.name, &topic.qos, buffer)?;
        let subscriber = self
            .topic_service(topic)?
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(port(topic.name, "subscriber"))?;
        Ok(Subscriber {
            subscriber,
            listener: self.listener(topic.name, &topic.qos)?,
            service: topic.name,
        })
    }

    fn frame_service(&self) -> Result<PubSubFactory<[u8], FrameHeader>, BusError> {
        self.node
            .service_builder(&Self::service_name(FRAMES_SERVICE)?)
            .publish_subscribe::<[u8]>()
            .user_header::<FrameHeader>()
            .history_size(FRAMES_QOS.history)
            .subscriber_max_buffer_size(FRAMES_QOS.subscriber_max_buffer)
            .max_publishers(FRAMES_QOS.max_publishers)
            .max_subscribers(FRAMES_QOS.max_subscribers)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(service(FRAMES_SERVICE))
    }

    /// The publisher of camera frames. `frame_bytes` sizes its shared memory; a larger frame later
    /// grows it (power-of-two steps).
    pub fn frame_publisher(&self, frame_bytes: usize) -> Result<FramePublisher, BusError> {
        let publisher = self
            .frame_service()?
            .publisher_builder()
            .initial_max_slice_len(frame_bytes.max(1))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(port(FRAMES_SERVICE, "publisher"))?;
        Ok(FramePublisher {
            publisher,
            notifier: self.notifier(FRAMES_SERVICE, &FRAMES_QOS)?,
        })
    }

    /// A subscriber of camera frames buffering up to `buffer` frames (oldest lost first).
    pub fn frame_subscriber(&self, buffer: usize) -> Result<FrameSubscriber, BusError> {
        let buffer = Self::check_buffer(FRAMES_SERVICE, &FRAMES_QOS, buffer)?;
        let subscriber = self
            .frame_service()?
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(port(FRAMES_SERVICE, "subscriber"))?;
        Ok(FrameSubscriber {
            subscriber,
            listener: self.listener(FRAMES_SERVICE, &FRAMES_QOS)?,
        })
    }
}

/// Publishes messages of one topic and wakes its subscribers.
#[derive(Debug)]
pub struct Publisher<T: Message> {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    service: &'static str,
}

impl<T: Message> Publisher<T> {
    /// Copies `message` into shared memory, delivers it, and wakes the subscribers.
    pub fn publish(&self, message: &T) -> Result<(), BusError> {
        self.publisher
            .send_copy(*message)
            .map_err(transfer(self.service, "send"))?;
        self.notifier
            .notify()
            .map_err(transfer(self.service, "notify"))?;
        Ok(())
    }
}

/// Receives the messages of one topic.
#[derive(Debug)]
pub struct Subscriber<T: Message> {
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
    service: &'static str,
}

impl<T: Message> Subscriber<T> {
    /// The oldest buffered message, if any; never blocks.
    pub fn receive(&self) -> Result<Option<T>, BusError> {
        let sample = self
            .subscriber
            .receive()
            .map_err(transfer(self.service, "receive"))?;
        Ok(sample.map(|s| *s.payload()))
    }

    /// The newest buffered message, discarding the older ones; never blocks.
    pub fn latest(&self) -> Result<Option<T>, BusError> {
        let mut newest = None;
        while let Some(message) = self.receive()? {
            newest = Some(message);
        }
        Ok(newest)
    }

    /// Sleeps until a message is buffered, `timeout` passes or a signal arrives (the caller
    /// checks its stop flag), then returns the oldest one.
    pub fn wait(&self, timeout: Duration) -> Result<Option<T>, BusError> {
        if let Some(message) = self.receive()? {
            return Ok(Some(message));
        }
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
            Err(error) => return Err(transfer(self.service, "wait")(error)),
        }
        self.receive()
    }

    /// Consumes the pending wake-ups. Call it when a WaitSet reports this subscriber, then
    /// [`receive`](Self::receive) until `None`; otherwise the WaitSet keeps reporting it.
    pub fn take_wakeups(&self) -> Result<(), BusError> {
        self.listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(transfer(self.service, "wake-up"))
    }
}

impl<T: Message> FileDescriptorBased for Subscriber<T> {
    fn file_descriptor(&self) -> &FileDescriptor {
        self.listener.file_descriptor()
    }
}

impl<T: Message> SynchronousMultiplexing for Subscriber<T> {}

/// A received camera frame, still in shared memory: header and pixels are read in place.
pub type FrameSample = Sample<ipc::Service, [u8], FrameHeader>;

/// Publishes camera frames: the pixels are written straight into shared memory.
#[derive(Debug)]
pub struct FramePublisher {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, [u8], FrameHeader>,
    notifier: Notifier<ipc::Service>,
}

impl FramePublisher {
    /// Loans `header.pixel_bytes()` bytes of shared memory, lets `render` write the pixels in
    /// place, then stamps the header through `finish` (e.g. with the emission time, so that the
    /// stamp follows the rendering), sends the frame and wakes the subscribers.
    pub fn publish(
        &self,
        header: FrameHeader,
        render: impl FnOnce(&mut [u8]),
        finish: impl FnOnce(&mut FrameHeader),
    ) -> Result<(), BusError> {
        let mut sample = self
            .publisher
            .loan_slice(header.pixel_bytes())
            .map_err(transfer(FRAMES_SERVICE, "loan"))?;
        render(sample.payload_mut());
        *sample.user_header_mut() = header;
        finish(sample.user_header_mut());
        sample.send().map_err(transfer(FRAMES_SERVICE, "send"))?;
        self.notifier
            .notify()
            .map_err(transfer(FRAMES_SERVICE, "notify"))?;
        Ok(())
    }
}

/// Receives camera frames without copying them.
#[derive(Debug)]
pub struct FrameSubscriber {
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, [u8], FrameHeader>,
    listener: Listener<ipc::Service>,
}

impl FrameSubscriber {
    /// The oldest buffered frame, if any; never blocks.
    pub fn receive(&self) -> Result<Option<FrameSample>, BusError> {
        self.subscriber
            .receive()
            .map_err(transfer(FRAMES_SERVICE, "receive"))
    }

    /// The newest buffered frame and how many older ones were skipped to reach it.
    pub fn latest(&self) -> Result<Option<(FrameSample, usize)>, BusError> {
        let mut newest = None;
        let mut skipped = 0;
        while let Some(frame) = self.receive()? {
            if newest.replace(frame).is_some() {
                skipped += 1;
            }
        }
        Ok(newest.map(|frame| (frame, skipped)))
    }

    /// Sleeps until a frame is buffered, `timeout` passes or a signal arrives, then returns the
    /// oldest one.
    pub fn wait(&self, timeout: Duration) -> Result<Option<FrameSample>, BusError> {
        if let Some(frame) = self.receive()? {
            return Ok(Some(frame));
        }
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
            Err(error) => return Err(transfer(FRAMES_SERVICE, "wait")(error)),
        }
        self.receive()
    }

    /// Consumes the pending wake-ups; see [`Subscriber::take_wakeups`].
    pub fn take_wakeups(&self) -> Result<(), BusError> {
        self.listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(transfer(FRAMES_SERVICE, "wake-up"))
    }
}

impl FileDescriptorBased for FrameSubscriber {
    fn file_descriptor(&self) -> &FileDescriptor {
        self.listener.file_descriptor()
    }
}

impl SynchronousMultiplexing for FrameSubscriber {}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{
        BallMeasurement, BallPhase, ESTIMATE_FINAL, FrameHeader, GripperAction, Heartbeat,
        MotionClass, PixelFormat, Stage, ThrowOutcome,
    };
    use crate::services::{
        CELL_EVENTS, DETECTIONS, ESTIMATES, GRIPPER, HEARTBEATS, MEASUREMENTS, ROBOT_STATE, TRUTH,
    };

    const WAIT: Duration = Duration::from_secs(5);

    fn bus(test: &str) -> Bus {
        Bus::open(&format!("mct-unit-{test}-{}", std::process::id()), test).unwrap()
    }

    fn round_trip<T: Message + PartialEq>(bus: &Bus, topic: &Topic<T>, message: T) {
        let subscriber = bus.subscriber(topic, 4).unwrap();
        let publisher = bus.publisher(topic).unwrap();
        publisher.publish(&message).unwrap();
        assert_eq!(
            subscriber.wait(WAIT).unwrap(),
            Some(message),
            "{}",
            topic.name
        );
        assert_eq!(subscriber.receive().unwrap(), None);
    }

    #[test]
    fn every_message_type_round_trips_through_its_service() {
        let bus = bus("roundtrip");
        let mut trace = crate::messages::Trace {
            exposure_end_nanos: 11,
            ..Default::default()
        };
        trace.mark_emitted(Stage::Detector, 12);

        let mut detection = Detection {
            frame_sequence: 3,
            circle_count: 1,
            trace,
            ..Default::default()
        };
        detection.circles[0].centre_x_px = 100.25;
        round_trip(&bus, &DETECTIONS, detection);

        let mut estimate = BallEstimate {
            sequence: 4,
            p0_in_world_m: [6.0, 0.1, 1.5],
            motion_class: MotionClass::Bouncing as u32,
            flags: ESTIMATE_FINAL,
            trace,
            ..Default::default()
        };
        estimate.p0_v0_covariance[5][4] = 0.5;
        round_trip(&bus, &ESTIMATES, estimate);

        let state = RobotState {
            cycle: 9,
            joint_positions: [0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7],
            world_from_camera_rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
            trace,
            ..Default::default()
        };
        round_trip(&bus, &ROBOT_STATE, state);

        let command = GripperCommand {
            stamp_nanos: 77,
            action: GripperAction::Close as u32,
            trace,
            ..Default::default()
        };
        round_trip(&bus, &GRIPPER, command);

        let truth = CellTruth {
            step: 3,
            stamp_nanos: 1_000,
            ball_position_in_world_m: [6.0, 0.1, 1.7],
            ball_phase: BallPhase::Flying as u32,
            ..Default::default()
        };
        round_trip(&bus, &TRUTH, truth);

        let event = CellEvent {
            throw_index: 4,
            outcome: ThrowOutcome::Caught as u32,
            ..Default::default()
        };
        round_trip(&bus, &CELL_EVENTS, event);

        let measurement = BallMeasurement {
            frame_sequence: 12,
            centre_x_px: 250.5,
            radius_px: 11.2,
            world_from_camera_rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
            trace,
            ..Default::default()
        };
        round_trip(&bus, &MEASUREMENTS, measurement);
        round_trip(&bus, &HEARTBEATS, Heartbeat::named("estimator", 42));
    }

    #[test]
    fn the_processes_subscribed_to_a_service_are_listed_by_node_and_pid() {
        let bus = bus("who-subscribes");
        assert_eq!(bus.subscriber_processes(&TRUTH).unwrap(), Vec::new());
        let _first = bus.subscriber::<CellTruth>(&TRUTH, 4).unwrap();
        let _second = bus.subscriber::<CellTruth>(&TRUTH, 4).unwrap();
        let _elsewhere = bus.subscriber::<CellEvent>(&CELL_EVENTS, 4).unwrap();
        let me = SubscriberProcess {
            node_name: "who-subscribes".to_owned(),
            pid: std::process::id(),
        };
        assert_eq!(
            bus.subscriber_processes(&TRUTH).unwrap(),
            vec![me.clone(), me]
        );
    }

    #[test]
    fn frames_round_trip_with_header_and_every_pixel() {
        let bus = bus("frames");
        let subscriber = bus.frame_subscriber(2).unwrap();
        let publisher = bus.frame_publisher(16).unwrap();
        let header = FrameHeader {
            sequence: 5,
            width: 7,
            height: 3,
            stride_bytes: 8,
            pixel_format: PixelFormat::Mono8 as u32,
            ..FrameHeader::default()
        };
        // Larger than the first guess of 16 bytes: the publisher grows its memory.
        publisher
            .publish(
                header,
                |pixels| {
                    for (i, pixel) in pixels.iter_mut().enumerate() {
                        *pixel = (i * 7 % 256) as u8;
                    }
                },
                |header| header.trace.mark_emitted(Stage::Grabber, 42),
            )
            .unwrap();
        let frame = subscriber.wait(WAIT).unwrap().expect("a frame");
        assert_eq!(frame.user_header().sequence, 5);
        assert_eq!(
            frame
                .user_header()
                .trace
                .stage(Stage::Grabber)
                .emitted_nanos,
            42
        );
        let expected: Vec<u8> = (0..24).map(|i| (i * 7 % 256) as u8).collect();
        assert_eq!(frame.payload(), &expected[..]);
    }

    #[test]
    fn a_full_subscriber_buffer_loses_its_oldest_sample_and_latest_skips_to_the_newest() {
        let bus = bus("overflow");
        let subscriber = bus.subscriber(&DETECTIONS, 3).unwrap();
        let publisher = bus.publisher(&DETECTIONS).unwrap();
        for frame_sequence in 0..5 {
            publisher
                .publish(&Detection {
                    frame_sequence,
                    ..Default::default()
                })
                .unwrap();
        }
        // The publisher never blocked; the subscriber kept the newest three.
        assert_eq!(
            subscriber.receive().unwrap().map(|d| d.frame_sequence),
            Some(2)
        );
        assert_eq!(
            subscriber.latest().unwrap().map(|d| d.frame_sequence),
            Some(4)
        );
        assert_eq!(subscriber.latest().unwrap(), None);
    }

    #[test]
    fn a_buffer_beyond_the_service_maximum_is_refused_with_the_service_named() {
        let bus = bus("buffer");
        let error = bus.frame_subscriber(1000).unwrap_err();
        assert_eq!(
            error.to_string(),
            "subscriber buffer 1000 on \"camera/frames\" exceeds the service's maximum 32"
        );
    }

    #[test]
    fn a_second_frame_publisher_is_refused() {
        let bus = bus("single");
        let _first = bus.frame_publisher(16).unwrap();
        let error = bus.frame_publisher(16).unwrap_err();
        assert!(
            matches!(
                error,
                BusError::Port {
                    port: "publisher",
                    ..
                }
            ),
            "{error}"
        );
    }

    #[test]
    fn an_invalid_domain_is_named() {
        let error = Bus::open("no/slashes", "x").unwrap_err();
        assert!(error.to_string().contains("no/slashes"), "{error}");
    }
}
