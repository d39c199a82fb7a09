//! The supervisor as a process: its bus node (for the heartbeats), its control socket, and the
//! state machine, stepped by [`Runtime::tick`](crate::run::Runtime::tick) with the current time.

use std::path::Path;

use shared_types::bus::{Bus, BusError, Subscriber};
use shared_types::messages::Heartbeat;
use shared_types::services::HEARTBEATS;

use crate::control::{ControlServer, ListenError, Request, Response};
use crate::launch::Launch;
use crate::nodes::NodesError;
use crate::supervisor::Supervisor;

/// The supervisor's node name on the bus.
pub const NODE_NAME: &str = "supervisor";

/// Opening the supervisor's bus node or control socket failed.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The domain is not a valid bus domain.
    #[error(transparent)]
    Domain(#[from] NodesError),
    /// The bus node or the heartbeat subscriber could not be created.
    #[error("cannot subscribe to the heartbeats: {0}")]
    Bus(#[from] BusError),
    /// The control socket could not be opened.
    #[error(transparent)]
    Listen(#[from] ListenError),
}

/// A running supervisor: the state machine with its inputs and outputs.
#[derive(Debug)]
pub struct Runtime {
    supervisor: Supervisor,
    heartbeats: Subscriber<Heartbeat>,
    control: ControlServer,
    // Kept for the subscriber's lifetime; opening it removed the domain's dead nodes.
    _bus: Bus,
}

impl Runtime {
    /// Joins bus domain `domain`, subscribes to the heartbeats and listens on `socket`; nothing
    /// starts before the first tick.
    pub fn open(launch: Launch, domain: &str, socket: &Path) -> Result<Self, OpenError> {
        let supervisor = Supervisor::new(launch, domain)?;
        let bus = Bus::open(domain, NODE_NAME)?;
        let heartbeats = bus.subscriber(&HEARTBEATS, HEARTBEATS.qos.subscriber_max_buffer)?;
        let control = ControlServer::bind(socket)?;
        Ok(Self {
            supervisor,
            heartbeats,
            control,
            _bus: bus,
        })
    }

    /// The control socket's path.
    pub fn socket(&self) -> &Path {
        self.control.path()
    }

    /// Takes the heartbeats and control requests that arrived, steps the state machine at
    /// `now_nanos` and sends the answers that are due. Never blocks.
    pub fn tick(&mut self, now_nanos: u64) {
        loop {
            match self.heartbeats.receive() {
                Ok(Some(heartbeat)) => self.supervisor.on_heartbeat(&heartbeat, now_nanos),
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!("{e}");
                    break;
                }
            }
        }
        for (ticket, request) in self.control.poll() {
            tracing::info!(?request, "control request");
            let refusal = match request {
                Request::Status => {
                    let processes = self.supervisor.status();
                    self.control.answer(ticket, &Response::Status { processes });
                    None
                }
                Request::Restart { name } => self
                    .supervisor
                    .restart(&name, ticket, now_nanos)
                    .err()
                    .map(|e| e.to_string()),
                Request::Swap {
                    name,
                    implementation,
                } => self
                    .supervisor
                    .swap(&name, &implementation, ticket, now_nanos)
                    .err()
                    .map(|e| e.to_string()),
                Request::RecordStart {
                    out,
                    services,
                    ring_mb,
                    append,
                } => self
                    .supervisor
                    .record_start(&out, &services, ring_mb, append, ticket, now_nanos)
                    .err()
                    .map(|e| e.to_string()),
                Request::RecordStop => self
                    .supervisor
                    .record_stop(ticket, now_nanos)
                    .err()
                    .map(|e| e.to_string()),
                Request::Replay {
                    name,
                    recording,
                    services,
                    pace,
                    throw,
                } => self
                    .supervisor
                    .replay(&name, &recording, &services, pace, throw, ticket, now_nanos)
                    .err()
                    .map(|e| e.to_string()),
                Request::Stop => {
                    self.supervisor.request_stop_for(ticket, now_nanos);
                    None
                }
            };
            if let Some(error) = refusal {
                tracing::warn!("control request refused: {error}");
                self.control.answer(ticket, &Response::Error { error });
            }
        }
        self.supervisor.step(now_nanos);
        for (ticket, response) in self.supervisor.take_answers() {
            self.control.answer(ticket, &response);
        }
    }

    /// The state machine, e.g. for its [`status`](Supervisor::status).
    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// Begins the orderly stop (see [`Supervisor::request_stop`]).
    pub fn request_stop(&mut self, now_nanos: u64) {
        self.supervisor.request_stop(now_nanos);
    }

    /// Whether every process has ended for good.
    pub fn is_finished(&self) -> bool {
        self.supervisor.is_finished()
    }

    /// See [`Supervisor::succeeded`].
    pub fn succeeded(&self) -> bool {
        self.supervisor.succeeded()
    }
}
