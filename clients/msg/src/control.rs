//! The control service: requests to the daemon (load, show, skip or clear the route; pause and
//! resume navigation) and its replies. One iceoryx2 request-response service named
//! `umbra/v2/control` in the bus domain; the daemon is its only server and answers every
//! request once, from its core loop, within [`SERVER_POLL_MS`] (plus the time the request
//! takes).
//!
//! A request is a [`ControlRequest`] user header and a byte payload: the GPX document for
//! [`command::ROUTE_LOAD`], nothing for the others. A payload longer than
//! [`MAX_REQUEST_BYTES`] is refused unread ([`status::BAD_REQUEST`]). A reply is a
//! [`ControlReply`] user header and the route's waypoints ([`RouteWaypoint`], at most
//! [`MAX_ROUTE_WAYPOINTS`]): all of them for [`command::ROUTE_SHOW`], none for the others.

use core::fmt;
use core::time::Duration;

use iceoryx2::port::client::Client as IoxClient;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::request_response::RequestResponseOpenError;
use iceoryx2::service::port_factory::request_response;

use crate::{service_name, BusConfig, BusError, SCHEMA_VERSION, WAYPOINT_NAME_BYTES};

/// The service's topic name: `umbra/v2/control`.
pub const CONTROL: &str = "control";
/// The largest request payload the daemon reads, bytes (a GPX document of a few thousand
/// points).
pub const MAX_REQUEST_BYTES: usize = 2 * 1024 * 1024;
/// The most waypoints a route may have.
pub const MAX_ROUTE_WAYPOINTS: usize = 4096;
/// How often the daemon looks for requests, ms.
pub const SERVER_POLL_MS: u64 = 20;
/// Clients the service accepts at once.
pub const MAX_CLIENTS: usize = 16;
/// Bytes of [`ControlReply::message`].
pub const MESSAGE_BYTES: usize = 256;

/// Request codes ([`ControlRequest::command`]).
pub mod command {
    /// Replace the route with the GPX document in the payload, whole or not at all.
    pub const ROUTE_LOAD: u32 = 1;
    /// Reply with every waypoint of the route.
    pub const ROUTE_SHOW: u32 = 2;
    /// Count the active waypoint as reached and go on to the next.
    pub const ROUTE_SKIP: u32 = 3;
    /// Drop the route.
    pub const ROUTE_CLEAR: u32 = 4;
    /// Stop and hold (guidance says `paused`) until resumed.
    pub const PAUSE: u32 = 5;
    /// Go on from where the robot is.
    pub const RESUME: u32 = 6;

    /// Machine name of a command code.
    pub fn name(code: u32) -> &'static str {
        match code {
            ROUTE_LOAD => "route_load",
            ROUTE_SHOW => "route_show",
            ROUTE_SKIP => "route_skip",
            ROUTE_CLEAR => "route_clear",
            PAUSE => "pause",
            RESUME => "resume",
            _ => "unknown",
        }
    }
}

/// Reply codes ([`ControlReply::status`]).
pub mod status {
    /// Done.
    pub const OK: u32 = 0;
    /// The request itself is wrong: an unknown command, another schema, a payload over
    /// [`super::MAX_REQUEST_BYTES`].
    pub const BAD_REQUEST: u32 = 1;
    /// The payload is not a usable route (bad GPX, no waypoint, a coordinate out of range);
    /// `line` says where when known. The previous route stays active.
    pub const DATA_ERROR: u32 = 2;
    /// Navigation is switched off in the daemon's configuration, or the route is the
    /// receiver's own (`route.follow_receiver`).
    pub const UNAVAILABLE: u32 = 3;

    /// Machine name of a status code.
    pub fn name(code: u32) -> &'static str {
        match code {
            OK => "ok",
            BAD_REQUEST => "bad_request",
            DATA_ERROR => "data_error",
            UNAVAILABLE => "unavailable",
            _ => "unknown",
        }
    }
}

/// A request's user header.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::ControlRequest")]
pub struct ControlRequest {
    /// [`SCHEMA_VERSION`] of the client.
    pub schema_version: u32,
    /// A [`command`] code.
    pub command: u32,
}

impl Default for ControlRequest {
    fn default() -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            command: 0,
        }
    }
}

/// A reply's user header: the outcome, and the route as it stands after the request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::ControlReply")]
pub struct ControlReply {
    /// [`SCHEMA_VERSION`] of the daemon.
    pub schema_version: u32,
    /// A [`status`] code.
    pub status: u32,
    /// The line of the payload an error is on (from 1), 0 when none.
    pub line: u32,
    /// Waypoints in the route.
    pub waypoint_count: u32,
    /// The active waypoint, -1 when none (no route, or the route is done).
    pub active_index: i32,
    /// 1 when navigation is paused.
    pub paused: u8,
    /// 1 when the route is the receiver's (RMB).
    pub follow_receiver: u8,
    /// Reserved, zero.
    pub reserved: [u8; 2],
    /// What happened, for people: an error without the file name, or a note on a request that
    /// did nothing (`no waypoint to skip`); empty when the request simply succeeded.
    pub message: [u8; MESSAGE_BYTES],
}

impl Default for ControlReply {
    fn default() -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            status: status::OK,
            line: 0,
            waypoint_count: 0,
            active_index: -1,
            paused: 0,
            follow_receiver: 0,
            reserved: [0; 2],
            message: [0; MESSAGE_BYTES],
        }
    }
}

impl ControlReply {
    /// The message as text.
    pub fn message(&self) -> std::borrow::Cow<'_, str> {
        crate::fixed_str(&self.message)
    }
}

/// One waypoint of a route, as `route show` lists it.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::RouteWaypoint")]
pub struct RouteWaypoint {
    /// Latitude, degrees, WGS84.
    pub lat_deg: f64,
    /// Longitude, degrees, WGS84.
    pub lon_deg: f64,
    /// Arrival radius, m.
    pub radius_m: f64,
    /// Position in the route, from 0.
    pub index: u32,
    /// 1 once reached (or skipped).
    pub reached: u8,
    /// Reserved, zero.
    pub reserved: [u8; 3],
    /// The name ([`crate::fixed_str`]); empty when it has none.
    pub name: [u8; WAYPOINT_NAME_BYTES],
}

impl Default for RouteWaypoint {
    fn default() -> Self {
        Self {
            lat_deg: f64::NAN,
            lon_deg: f64::NAN,
            radius_m: f64::NAN,
            index: 0,
            reached: 0,
            reserved: [0; 3],
            name: [0; WAYPOINT_NAME_BYTES],
        }
    }
}

/// The service as both sides open it.
pub type ControlService = request_response::PortFactory<
    ipc::Service,
    [u8],
    ControlRequest,
    [RouteWaypoint],
    ControlReply,
>;

/// Opens (`create`: or creates, for the daemon) the control service.
pub fn open_control(
    node: &Node<ipc::Service>,
    bus: &BusConfig,
    create: bool,
) -> Result<ControlService, BusError> {
    let name = service_name(CONTROL);
    let service_name = ServiceName::new(&name)
        .map_err(|e| BusError::Iceoryx(format!("service name {name:?}: {e:?}")))?;
    let builder = node
        .service_builder(&service_name)
        .request_response::<[u8], [RouteWaypoint]>()
        .request_user_header::<ControlRequest>()
        .response_user_header::<ControlReply>();
    if create {
        builder
            .max_servers(2)
            .max_clients(MAX_CLIENTS)
            .max_nodes(crate::MAX_NODES)
            .max_active_requests_per_client(1)
            .max_response_buffer_size(1)
            .open_or_create()
            .map_err(|e| {
                BusError::Iceoryx(format!(
                    "cannot open or create service {name:?} in domain {:?}: {e:?}",
                    bus.domain
                ))
            })
    } else {
        builder.open().map_err(|e| match e {
            RequestResponseOpenError::DoesNotExist => BusError::NoDaemon {
                domain: bus.domain.clone(),
                topic: CONTROL,
            },
            RequestResponseOpenError::InsufficientPermissions => BusError::Permission {
                domain: bus.domain.clone(),
                root: bus.root.clone(),
            },
            e => BusError::Iceoryx(format!(
                "cannot open service {name:?} in domain {:?}: {e:?}",
                bus.domain
            )),
        })
    }
}

/// A finished request: the daemon's reply and the waypoints it sent.
#[derive(Debug, Clone, PartialEq)]
pub struct Answer {
    /// The reply header.
    pub reply: ControlReply,
    /// The waypoints (all of them for `route show`, else none).
    pub waypoints: Vec<RouteWaypoint>,
}

/// Why a request got no answer.
#[derive(Debug)]
pub enum ControlError {
    /// The bus could not be opened, or no daemon serves it.
    Bus(BusError),
    /// The payload is larger than [`MAX_REQUEST_BYTES`]: not sent.
    TooLarge(usize),
    /// No daemon answered within the timeout.
    Timeout(Duration),
    /// SIGINT or SIGTERM arrived while waiting for the reply (the request may still be
    /// served).
    Interrupted,
    /// iceoryx2 failed while sending or receiving.
    Iceoryx(String),
}

impl fmt::Display for ControlError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ControlError::Bus(e) => e.fmt(f),
            ControlError::TooLarge(n) => write!(
                f,
                "{n} bytes: the daemon takes requests of at most {MAX_REQUEST_BYTES} bytes"
            ),
            ControlError::Timeout(t) => write!(
                f,
                "the daemon did not answer within {:.1} s",
                t.as_secs_f64()
            ),
            ControlError::Interrupted => f.write_str("interrupted while waiting for the reply"),
            ControlError::Iceoryx(m) => f.write_str(m),
        }
    }
}

impl std::error::Error for ControlError {}

impl From<BusError> for ControlError {
    fn from(e: BusError) -> Self {
        ControlError::Bus(e)
    }
}

/// A client of the control service.
pub struct ControlClient {
    client: IoxClient<ipc::Service, [u8], ControlRequest, [RouteWaypoint], ControlReply>,
    // The port factory keeps the service open while the port lives; the node outlives both.
    _service: ControlService,
    node: Node<ipc::Service>,
}

impl ControlClient {
    /// Opens the control service of the daemon on `bus` as iceoryx2 node `node_name` (with
    /// iceoryx2's SIGINT/SIGTERM handling, see [`ControlClient::request`]);
    /// [`BusError::NoDaemon`] when no daemon serves it.
    pub fn open(bus: &BusConfig, node_name: &str) -> Result<Self, ControlError> {
        let node = crate::create_node(bus, node_name, true)?;
        let service = open_control(&node, bus, false)?;
        if service.dynamic_config().number_of_servers() == 0 {
            return Err(BusError::NoDaemon {
                domain: bus.domain.clone(),
                topic: CONTROL,
            }
            .into());
        }
        let client = service
            .client_builder()
            .initial_max_slice_len(4096)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| ControlError::Iceoryx(format!("cannot create a control client: {e:?}")))?;
        Ok(Self {
            client,
            _service: service,
            node,
        })
    }

    /// Sends `command` with `payload` and waits up to `timeout` for the reply; SIGINT or
    /// SIGTERM ends the wait with [`ControlError::Interrupted`].
    pub fn request(
        &self,
        command: u32,
        payload: &[u8],
        timeout: Duration,
    ) -> Result<Answer, ControlError> {
        if payload.len() > MAX_REQUEST_BYTES {
            return Err(ControlError::TooLarge(payload.len()));
        }
        let mut request = self
            .client
            .loan_slice_uninit(payload.len())
            .map_err(|e| ControlError::Iceoryx(format!("cannot loan a request: {e:?}")))?;
        *request.user_header_mut() = ControlRequest {
            schema_version: SCHEMA_VERSION,
            command,
        };
        let request = request.write_from_slice(payload);
        let pending = request
            .send()
            .map_err(|e| ControlError::Iceoryx(format!("cannot send the request: {e:?}")))?;
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let response = pending
                .receive()
                .map_err(|e| ControlError::Iceoryx(format!("cannot receive the reply: {e:?}")))?;
            if let Some(response) = response {
                return Ok(Answer {
                    reply: *response.user_header(),
                    waypoints: response.payload().to_vec(),
                });
            }
            if std::time::Instant::now() >= deadline {
                return Err(ControlError::Timeout(timeout));
            }
            if self.node.wait(Duration::from_millis(2)).is_err() {
                return Err(ControlError::Interrupted);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{offset_of, size_of};

    #[test]
    fn layouts_are_pinned() {
        assert_eq!(size_of::<ControlRequest>(), 8);
        assert_eq!(offset_of!(ControlReply, active_index), 16);
        assert_eq!(offset_of!(ControlReply, message), 24);
        assert_eq!(size_of::<ControlReply>(), 24 + MESSAGE_BYTES);
        assert_eq!(offset_of!(RouteWaypoint, index), 24);
        assert_eq!(offset_of!(RouteWaypoint, name), 32);
        assert_eq!(size_of::<RouteWaypoint>(), 64);
    }

    #[test]
    fn code_names() {
        assert_eq!(command::name(command::ROUTE_LOAD), "route_load");
        assert_eq!(command::name(0), "unknown");
        assert_eq!(status::name(status::UNAVAILABLE), "unavailable");
        assert_eq!(status::name(99), "unknown");
        assert_eq!(service_name(CONTROL), "umbra/v2/control");
    }
}
