//! The control interface of a running supervisor: line-delimited JSON over a Unix-domain socket.
//!
//! A client writes one [`Request`](crate::control::Request) as a JSON object on one line and
//! reads one [`Response`](crate::control::Response) line back; it may then send the next request
//! on the same connection. Requests that take a while (`restart`, `swap`, `record-start`,
//! `record-stop`, `replay`, `stop`) are answered once they are done.
//!
//! ```text
//! → {"command":"swap","name":"estimator","impl":"paper"}
//! ← {"result":"done","message":"estimator now runs pid 4242 with --impl paper; pid 4100 stopped (exit code 0)"}
//! → {"command":"replay","name":"grabber","recording":"/data/throw-7","services":"frames","pace":"as-searched"}
//! ← {"result":"done","message":"grabber replaced by a replay of /data/throw-7: pid 4300"}
//! ```

use std::io::{BufRead, BufReader, ErrorKind, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

/// A request to the supervisor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "command", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Request {
    /// Every process with its state and health.
    Status,
    /// Stop process `name` (SIGTERM, SIGKILL after its grace period) and start it again;
    /// answered once the new instance is ready.
    Restart {
        /// The process, as named in the launch file.
        name: String,
    },
    /// Start a replacement of process `name` with `--impl IMPL` in its arguments (replacing any
    /// `--impl` there), wait until it is ready, then stop the old instance; answered once the old
    /// one has stopped. A replacement that ends or is not ready in time is stopped, and the old
    /// instance keeps running.
    Swap {
        /// The process, as named in the launch file.
        name: String,
        /// The implementation the replacement runs.
        #[serde(rename = "impl")]
        implementation: String,
    },
    /// Start a recorder, shown as process `recorder`, writing `services` to directory `out`;
    /// answered once it records. A recorder that fails is restarted (its policy is on-failure)
    /// and continues the recording; the orderly stop stops it last.
    RecordStart {
        /// The recording's directory, an absolute path; it must not hold files unless
        /// `append`.
        out: PathBuf,
        /// The services, comma-separated as `monocatch-record --services` takes them.
        services: String,
        /// Ring mode: keep at most this many MiB.
        #[serde(default)]
        ring_mb: Option<u64>,
        /// Continue the recording already in `out`.
        #[serde(default)]
        append: bool,
    },
    /// Stop the recorder; answered once it has finished the recording.
    RecordStop,
    /// Replace process `name` with a replay of `recording`: stop it, then publish the recorded
    /// `services` in its place; answered once the replay runs. When the replay ends (or a
    /// `restart` of the process ends it) the process is started again.
    Replay {
        /// The process, as named in the launch file.
        name: String,
        /// The recording's directory, an absolute path.
        recording: PathBuf,
        /// The services to publish, comma-separated as `monocatch-replay --services` takes
        /// them: those the process publishes.
        services: String,
        /// How the records are paced.
        #[serde(default)]
        pace: Pace,
        /// Start at this throw of the recording (0 the first) instead of its beginning.
        #[serde(default)]
        throw: Option<usize>,
    },
    /// Stop every process in stop order, then end the supervisor; answered once all stopped.
    Stop,
}

/// How a replay paces the records it publishes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum Pace {
    /// With the recorded timing, `speed` times as fast.
    Recorded {
        /// 2 replays twice as fast as recorded.
        speed: f64,
    },
    /// Only the frames the recording's detector searched, each once the detection of the one
    /// before is on the bus (`monocatch-replay --as-searched`).
    AsSearched,
}

impl Default for Pace {
    fn default() -> Self {
        Self::Recorded { speed: 1.0 }
    }
}

/// The answer to a [`Request`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "result", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Response {
    /// The answer to `status`.
    Status {
        /// The processes in start order.
        processes: Vec<ProcessStatus>,
    },
    /// A `restart`, `swap` or `stop` completed.
    Done {
        /// What happened, for the operator.
        message: String,
    },
    /// The request was refused or failed; nothing was changed unless the message says so.
    Error {
        /// What was wrong.
        error: String,
    },
}

/// One process as `status` reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessStatus {
    /// Its name in the launch file.
    pub name: String,
    /// Its current instance's pid (or its replay's), if one runs.
    pub pid: Option<u32>,
    /// `pending`, `starting`, `running`, `swapping`, `backoff`, `stopping`, `restarting`,
    /// `replacing` (stopping for a replay), `replaying` or `down`.
    pub state: String,
    /// Times it was started again after its first start (by its policy or an operator).
    pub restarts: u32,
    /// The arguments of its current (or next) instance.
    pub args: Vec<String>,
    /// Heartbeats per second.
    pub heartbeat_hz: Option<f64>,
    /// Messages per second on its main output, from its heartbeats.
    pub published_hz: Option<f64>,
    /// Share of one CPU (%).
    pub cpu_percent: Option<f64>,
    /// Processing time of its latest message, from its latest heartbeat (ms).
    pub last_processing_ms: Option<f64>,
    /// The replacement's pid while a swap is under way.
    pub replacement_pid: Option<u32>,
    /// How its last instance ended, if one did: `ended (exit code 3)`, `stopped (killed by
    /// SIGTERM)`, `was killed (hung: no heartbeat for 2 s): killed by SIGKILL`.
    pub last_exit: Option<String>,
}

/// The socket of the supervisor of bus domain `domain`: `monocatch-<domain>.sock` in
/// `$XDG_RUNTIME_DIR`, or in the temporary directory without one.
pub fn default_socket_path(domain: &str) -> PathBuf {
    let dir = std::env::var_os("XDG_RUNTIME_DIR")
        .map(PathBuf::from)
        .filter(|dir| dir.is_dir())
        .unwrap_or_else(std::env::temp_dir);
    dir.join(format!("monocatch-{domain}.sock"))
}

/// Opening the control socket failed.
#[derive(Debug, thiserror::Error)]
pub enum ListenError {
    /// A supervisor answers on this socket already.
    #[error(
        "another supervisor is listening on {path}; stop it or choose another --domain or --socket"
    )]
    InUse {
        /// The socket.
        path: PathBuf,
    },
    /// The socket could not be created.
    #[error("cannot listen on {path}: {reason}")]
    Bind {
        /// The socket.
        path: PathBuf,
        /// The reason.
        reason: std::io::Error,
    },
}

/// Identifies a request that is answered later.
pub type Ticket = u64;

/// A client connection with the bytes of a partial request line.
#[derive(Debug)]
struct Connection {
    stream: UnixStream,
    pending: Vec<u8>,
    /// The request being worked on: no further line is read until it is answered.
    busy: Option<Ticket>,
    closed: bool,
}

/// The longest request line accepted (bytes); longer ones are answered with an error.
const MAX_LINE_BYTES: usize = 64 * 1024;

/// How long writing one response may block on a client that does not read.
const WRITE_TIMEOUT: Duration = Duration::from_secs(1);

/// The listening socket and its client connections, polled without blocking.
#[derive(Debug)]
pub struct ControlServer {
    path: PathBuf,
    listener: UnixListener,
    connections: Vec<(Ticket, Connection)>,
    next_ticket: Ticket,
}

impl ControlServer {
    /// Listens on `path`. A leftover socket file nobody answers on (from a supervisor killed with
    /// SIGKILL) is replaced.
    pub fn bind(path: &Path) -> Result<Self, ListenError> {
        if UnixStream::connect(path).is_ok() {
            return Err(ListenError::InUse {
                path: path.to_owned(),
            });
        }
        let bind_error = |reason| ListenError::Bind {
            path: path.to_owned(),
            reason,
        };
        match std::fs::remove_file(path) {
            Err(e) if e.kind() != ErrorKind::NotFound => return Err(bind_error(e)),
            _ => {}
        }
        let listener = UnixListener::bind(path).map_err(bind_error)?;
        listener.set_nonblocking(true).map_err(bind_error)?;
        Ok(Self {
            path: path.to_owned(),
            listener,
            connections: Vec::new(),
            next_ticket: 1,
        })
    }

    /// The socket's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Accepts new clients and reads what they sent, without blocking. Returns the complete
    /// requests, each with the ticket to [`answer`](Self::answer) it by; a line that is not a
    /// request is answered with an error at once.
    pub fn poll(&mut self) -> Vec<(Ticket, Request)> {
        loop {
            match self.listener.accept() {
                Ok((stream, _)) => {
                    if stream.set_nonblocking(true).is_ok() {
                        let ticket = self.fresh_ticket();
                        self.connections.push((
                            ticket,
                            Connection {
                                stream,
                                pending: Vec::new(),
                                busy: None,
                                closed: false,
                            },
                        ));
                    }
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(_) => break,
            }
        }
        let mut requests = Vec::new();
        let mut refusals = Vec::new();
        for index in 0..self.connections.len() {
            let (id, connection) = &mut self.connections[index];
            if connection.busy.is_some() || connection.closed {
                continue;
            }
            read_available(connection);
            let Some(end) = connection.pending.iter().position(|&b| b == b'\n') else {
                if connection.pending.len() > MAX_LINE_BYTES {
                    connection.pending.clear();
                    refusals.push((
                        *id,
                        format!("bad request: a line longer than {MAX_LINE_BYTES} bytes"),
                    ));
                }
                continue;
            };
            let line: Vec<u8> = connection.pending.drain(..=end).collect();
            connection.busy = Some(*id);
            match parse_request(&line) {
                Ok(request) => requests.push((*id, request)),
                Err(error) => refusals.push((*id, error)),
            }
        }
        for (ticket, error) in refusals {
            self.answer(ticket, &Response::Error { error });
        }
        self.connections
            .retain(|(_, c)| !(c.closed && c.busy.is_none()));
        requests
    }

    /// Sends `response` to the client that made request `ticket` (if it is still connected);
    /// its connection may then send the next request.
    pub fn answer(&mut self, ticket: Ticket, response: &Response) {
        let Some(position) = self.connections.iter().position(|(id, _)| *id == ticket) else {
            return;
        };
        let (_, connection) = &mut self.connections[position];
        connection.busy = None;
        let mut line = serde_json::to_vec(response).unwrap_or_else(|e| {
            format!("{{\"result\":\"error\",\"error\":\"cannot encode the answer: {e}\"}}")
                .into_bytes()
        });
        line.push(b'\n');
        let written = connection.stream.set_nonblocking(false).is_ok()
            && connection
                .stream
                .set_write_timeout(Some(WRITE_TIMEOUT))
                .is_ok()
            && connection.stream.write_all(&line).is_ok()
            && connection.stream.set_nonblocking(true).is_ok();
        if !written || connection.closed {
            self.connections.remove(position);
        } else {
            // The same connection gets a fresh ticket for its next request.
            let fresh = self.fresh_ticket();
            self.connections[position].0 = fresh;
        }
    }

    fn fresh_ticket(&mut self) -> Ticket {
        let ticket = self.next_ticket;
        self.next_ticket += 1;
        ticket
    }
}

impl Drop for ControlServer {
    fn drop(&mut self) {
        // Nobody answers on it any more; a client then gets "no supervisor" instead of a hang.
        let _ = std::fs::remove_file(&self.path);
    }
}

fn read_available(connection: &mut Connection) {
    let mut buffer = [0u8; 4096];
    loop {
        match connection.stream.read(&mut buffer) {
            Ok(0) => {
                connection.closed = true;
                return;
            }
            Ok(n) => connection.pending.extend_from_slice(&buffer[..n]),
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) if e.kind() == ErrorKind::WouldBlock => return,
            Err(_) => {
                connection.closed = true;
                return;
            }
        }
    }
}

fn parse_request(line: &[u8]) -> Result<Request, String> {
    let text = std::str::from_utf8(line)
        .map_err(|_| "bad request: the line is not UTF-8".to_owned())?
        .trim();
    let bad = |reason: String| {
        format!(
            "bad request {text:?}: {reason}; expected a JSON object with \"command\" one of \
             \"status\", \"restart\" (with \"name\"), \"swap\" (with \"name\" and \"impl\"), \
             \"record-start\" (with \"out\" and \"services\"), \"record-stop\", \"replay\" (with \
             \"name\", \"recording\" and \"services\"), \"stop\""
        )
    };
    let request: Request = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
    // serde ignores the extra keys of a unit variant (`status`, `stop`) even with
    // deny_unknown_fields: find them by comparing with the request's own keys.
    let given: serde_json::Value = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
    let known = serde_json::to_value(&request).map_err(|e| bad(e.to_string()))?;
    if let (Some(given), Some(known)) = (given.as_object(), known.as_object())
        && let Some(extra) = given.keys().find(|key| !known.contains_key(*key))
    {
        return Err(bad(format!("unknown key {extra:?}")));
    }
    Ok(request)
}

/// Talking to a supervisor failed.
#[derive(Debug, thiserror::Error)]
pub enum RequestError {
    /// Nothing listens on the socket.
    #[error("no supervisor answers on {path} ({reason}); is it running, with this --domain?")]
    Connect {
        /// The socket.
        path: PathBuf,
        /// The reason.
        reason: std::io::Error,
    },
    /// Sending the request or reading the answer failed, or timed out.
    #[error("talking to the supervisor on {path} failed: {reason}")]
    Io {
        /// The socket.
        path: PathBuf,
        /// The reason.
        reason: std::io::Error,
    },
    /// The supervisor closed the connection without answering.
    #[error("the supervisor on {path} closed the connection without answering")]
    NoAnswer {
        /// The socket.
        path: PathBuf,
    },
    /// The answer is not a [`Response`].
    #[error("the supervisor on {path} answered {line:?}, which is not a response: {reason}")]
    BadAnswer {
        /// The socket.
        path: PathBuf,
        /// The line received.
        line: String,
        /// Why it does not parse.
        reason: String,
    },
}

/// Sends `request` to the supervisor listening on `path` and waits up to `timeout` for its
/// answer.
pub fn request(
    path: &Path,
    request: &Request,
    timeout: Duration,
) -> Result<Response, RequestError> {
    let io = |reason| RequestError::Io {
        path: path.to_owned(),
        reason,
    };
    let mut stream = UnixStream::connect(path).map_err(|reason| RequestError::Connect {
        path: path.to_owned(),
        reason,
    })?;
    stream.set_read_timeout(Some(timeout)).map_err(io)?;
    stream.set_write_timeout(Some(timeout)).map_err(io)?;
    let mut line = serde_json::to_vec(request).map_err(|e| io(std::io::Error::other(e)))?;
    line.push(b'\n');
    stream.write_all(&line).map_err(io)?;
    let mut answer = String::new();
    BufReader::new(stream).read_line(&mut answer).map_err(io)?;
    if answer.is_empty() {
        return Err(RequestError::NoAnswer {
            path: path.to_owned(),
        });
    }
    serde_json::from_str(answer.trim()).map_err(|e| RequestError::BadAnswer {
        path: path.to_owned(),
        line: answer.trim().to_owned(),
        reason: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_documented_request_lines_parse_to_their_requests() {
        for (line, expected) in [
            (r#"{"command":"status"}"#, Request::Status),
            (r#"{"command":"stop"}"#, Request::Stop),
            (
                r#"{"command":"restart","name":"detector"}"#,
                Request::Restart {
                    name: "detector".into(),
                },
            ),
            (
                r#"{"command":"swap","name":"estimator","impl":"paper"}"#,
                Request::Swap {
                    name: "estimator".into(),
                    implementation: "paper".into(),
                },
            ),
        ] {
            assert_eq!(parse_request(line.as_bytes()), Ok(expected), "{line}");
        }
    }

    #[test]
    fn extra_keys_are_refused_even_on_requests_without_fields() {
        for (line, key) in [
            (r#"{"command":"stop","now":true}"#, "now"),
            (r#"{"command":"restart","name":"a","force":1}"#, "force"),
        ] {
            let error = parse_request(line.as_bytes()).expect_err(line);
            assert!(error.contains(key), "{error}");
        }
    }

    #[test]
    fn a_response_round_trips_through_its_json_line() {
        let status = Response::Status {
            processes: vec![ProcessStatus {
                name: "estimator".into(),
                pid: Some(7),
                state: "running".into(),
                restarts: 1,
                args: vec!["--impl".into(), "paper".into()],
                heartbeat_hz: Some(10.0),
                published_hz: Some(140.0),
                cpu_percent: None,
                last_processing_ms: Some(0.25),
                replacement_pid: None,
                last_exit: Some("ended (exit code 3)".into()),
            }],
        };
        for response in [
            status,
            Response::Done {
                message: "done".into(),
            },
            Response::Error { error: "no".into() },
        ] {
            let line = serde_json::to_string(&response).expect("encode");
            assert!(!line.contains('\n'));
            let back: Response = serde_json::from_str(&line).expect("decode");
            assert_eq!(back, response);
        }
    }

    #[test]
    fn the_default_socket_is_named_after_the_domain() {
        let path = default_socket_path("cell-7");
        assert_eq!(
            path.file_name().and_then(|n| n.to_str()),
            Some("monocatch-cell-7.sock")
        );
    }
}
