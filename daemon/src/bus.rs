//! The publishing side of the bus: one iceoryx2 node, and for every topic a publisher and the
//! notifier of its paired event service.
//!
//! iceoryx2 ports are not `Send`: the [`Bus`] lives on the core task and is never moved to
//! another thread. Publishing never blocks (safe overflow: a subscriber that stops reading loses
//! its oldest samples, the daemon never waits for it).

use std::time::Duration;

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use thiserror::Error;
use umbra_msg::control::{self, ControlReply, ControlRequest, ControlService, RouteWaypoint};
use umbra_msg::{
    BusConfig, BusError, DeviceStatus, GpsFix, Guidance, ObstacleState, PlaneObservation, Position,
    Topic, ViewObservation,
};

use crate::config::Config;

/// Failures of the publishing side.
#[derive(Debug, Error)]
pub enum PublishError {
    /// Opening the bus failed (domain, permissions, incompatible existing services).
    #[error(transparent)]
    Open(#[from] BusError),
    /// A port could not be created.
    #[error("cannot create the {what} port of topic {topic:?}: {detail}")]
    Port {
        /// Publisher or notifier.
        what: &'static str,
        /// The topic.
        topic: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
}

/// A sample loaned ahead of its publication.
type Loaned<T> =
    iceoryx2::sample_mut_uninit::SampleMutUninit<ipc::Service, std::mem::MaybeUninit<T>, ()>;

/// One topic's publisher and notifier.
pub struct TopicPublisher<T: Topic> {
    // Dropped before the publisher it was loaned from.
    ahead: Option<Loaned<T>>,
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    // The port factories keep the services open for as long as the ports live.
    service: publish_subscribe::PortFactory<ipc::Service, T, ()>,
    _events: event::PortFactory<ipc::Service>,
    failures: u64,
    subscribers: usize,
}

impl<T: Topic> TopicPublisher<T> {
    /// Opens (or creates) the topic and its event service, with a publisher and a notifier.
    pub fn open(node: &Node<ipc::Service>, bus: &BusConfig) -> Result<Self, PublishError> {
        let service = umbra_msg::open_publish_subscribe::<T>(node, bus, true)?;
        let events = umbra_msg::open_event(node, bus, T::NAME, true)?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| PublishError::Port {
                what: "publisher",
                topic: T::NAME,
                detail: format!("{e:?}"),
            })?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(|e| PublishError::Port {
                what: "notifier",
                topic: T::NAME,
                detail: format!("{e:?}"),
            })?;
        Ok(Self {
            ahead: None,
            publisher,
            notifier,
            service,
            _events: events,
            failures: 0,
            subscribers: 0,
        })
    }

    /// Loans the next sample ahead, if none is: [`TopicPublisher::publish`] then writes
    /// into memory already taken and warm. For a thread with a wake that publishes nothing.
    pub fn prepare(&mut self) {
        if self.ahead.is_none() {
            self.ahead = self.publisher.loan_uninit().ok();
        }
    }

    /// Publishes `value` (its header stamped by the core), then wakes the subscribers. A
    /// failure is logged and counted; it never stops the daemon.
    pub fn publish(&mut self, value: &T) {
        let seq = value.header().seq;
        let value = *value;
        let loaned = match self.ahead.take() {
            Some(sample) => Ok(sample),
            None => self.publisher.loan_uninit(),
        };
        let sent = loaned
            .map_err(|e| format!("loan: {e:?}"))
            .and_then(|sample| {
                sample
                    .write_payload(value)
                    .send()
                    .map_err(|e| format!("send: {e:?}"))
            });
        if let Err(e) = sent {
            self.failures += 1;
            tracing::warn!(topic = T::NAME, seq, error = %e, "publish failed");
            return;
        }
        if let Err(e) = self.notifier.notify() {
            self.failures += 1;
            tracing::warn!(topic = T::NAME, error = ?e, "notify failed");
        }
    }

    /// How many publishers the topic has, this one included.
    pub fn publishers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// Connects new subscribers, which hands them the current sample from the history, and
    /// wakes them so that they read it at once instead of at the next publish.
    pub fn update_connections(&mut self) {
        // iceoryx2 checks a change counter first: cheap when nobody came or went.
        let subscribers = self.service.dynamic_config().number_of_subscribers();
        let joined = subscribers > self.subscribers;
        self.subscribers = subscribers;
        if let Err(e) = self.publisher.update_connections() {
            tracing::debug!(topic = T::NAME, error = ?e, "connection update incomplete");
        }
        if joined {
            if let Err(e) = self.notifier.notify() {
                tracing::debug!(topic = T::NAME, error = ?e, "notify failed");
            }
        }
    }
}

/// A device thread's own publisher of topic `T`, on a node of its own: it stamps each sample
/// with the topic's sequence number as the core counts it, and connects new subscribers on
/// its own beat.
pub(crate) struct OwnPublisher<T: Topic> {
    seq: u64,
    // Dropped before the node.
    publisher: TopicPublisher<T>,
    refresh_ns: u64,
    refresh_at_ns: u64,
    _node: Node<ipc::Service>,
}

impl<T: Topic> OwnPublisher<T> {
    /// Joins `bus` as the node `node_name` and opens the topic.
    pub(crate) fn open(
        bus: &BusConfig,
        node_name: &str,
        refresh: Duration,
    ) -> Result<Self, PublishError> {
        let node = umbra_msg::create_node(bus, node_name, false)?;
        Ok(Self {
            seq: 0,
            publisher: TopicPublisher::open(&node, bus)?,
            refresh_ns: refresh.as_nanos() as u64,
            refresh_at_ns: 0,
            _node: node,
        })
    }

    /// Stamps `sample` with the topic's next sequence number and publishes it.
    pub(crate) fn publish(&mut self, sample: T) {
        let sample = crate::contract::stamp(&mut self.seq, sample);
        self.publisher.publish(&sample);
    }

    /// When the next refresh is due, ns.
    pub(crate) fn refresh_at_ns(&self) -> u64 {
        self.refresh_at_ns
    }
}

impl<T: Topic> crate::device::Publisher for OwnPublisher<T> {
    /// Work that may wait for a wake with nothing to publish: new subscribers connected, the
    /// next sample loaned.
    fn idle(&mut self, now_ns: u64) {
        self.refresh(now_ns);
        self.publisher.prepare();
    }

    /// Connects new subscribers (which hands them the current sample), when that is due.
    fn refresh(&mut self, now_ns: u64) {
        if now_ns >= self.refresh_at_ns {
            self.publisher.update_connections();
            self.refresh_at_ns = now_ns + self.refresh_ns;
        }
    }
}

/// The daemon's bus: node and every topic's ports.
pub struct Bus {
    /// `gps`: unless the receiver's own thread publishes it ([`crate::gps::task`]).
    pub gps: Option<TopicPublisher<GpsFix>>,
    /// `position`: only with a GPS receiver (fusion starts from its first usable fix).
    pub position: Option<TopicPublisher<Position>>,
    /// `obstacles`: only with a `[sonar]` array configured, so that a daemon without sonars
    /// offers no topic that would never carry a sample.
    pub obstacles: Option<TopicPublisher<ObstacleState>>,
    /// `laser`: only with cameras configured.
    pub laser: Option<TopicPublisher<PlaneObservation>>,
    /// `view`: only with an observing camera configured.
    pub view: Option<TopicPublisher<ViewObservation>>,
    /// `guidance`: only with navigation on.
    pub guidance: Option<TopicPublisher<Guidance>>,
    /// `devices`.
    pub devices: TopicPublisher<DeviceStatus>,
    /// `sim_ack`: only in lockstep with a simulator.
    pub sim_ack: Option<TopicPublisher<umbra_msg::SimAck>>,
    // Dropped last: ports first, then the node (field order is drop order).
    node: Node<ipc::Service>,
}

/// The topics a daemon offers beyond `devices`: only those that will carry samples, and
/// `gps` unless another port of the daemon's publishes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Offered {
    /// `gps` on this bus's node: always, but where the receiver's thread publishes it.
    pub gps: bool,
    /// `position`: a GPS receiver is configured.
    pub position: bool,
    /// `obstacles`: a `[sonar]` array is configured.
    pub obstacles: bool,
    /// `laser`: cameras are configured.
    pub laser: bool,
    /// `view`: a camera observes another.
    pub view: bool,
    /// `guidance`: navigation is on.
    pub guidance: bool,
    /// `sim_ack`: the daemon runs in lockstep with a simulator.
    pub sim_ack: bool,
}

impl Offered {
    /// The topics `config` gives samples on.
    pub fn of(config: &Config) -> Self {
        Self {
            gps: true,
            position: config.gps.is_some(),
            obstacles: config.sonar.is_some(),
            laser: !config.camera.is_empty(),
            view: config.camera.iter().any(|c| c.observes.is_some()),
            guidance: config.navigation().is_some(),
            sim_ack: config.clock.lockstep,
        }
    }
}

impl Bus {
    /// Joins the bus and creates (or re-opens, after a restart) every offered topic.
    /// iceoryx2's own signal handlers stay off: the daemon's shutdown path owns SIGINT and
    /// SIGTERM.
    pub fn open(bus: &BusConfig, offered: Offered) -> Result<Self, PublishError> {
        let node = umbra_msg::create_node(bus, "umbrad", false)?;
        Ok(Self {
            gps: offered
                .gps
                .then(|| TopicPublisher::open(&node, bus))
                .transpose()?,
            position: offered
                .position
                .then(|| TopicPublisher::open(&node, bus))
                .transpose()?,
            obstacles: offered
                .obstacles
                .then(|| TopicPublisher::open(&node, bus))
                .transpose()?,
            laser: offered
                .laser
                .then(|| TopicPublisher::open(&node, bus))
                .transpose()?,
            view: offered
                .view
                .then(|| TopicPublisher::open(&node, bus))
                .transpose()?,
            guidance: offered
                .guidance
                .then(|| TopicPublisher::open(&node, bus))
                .transpose()?,
            devices: TopicPublisher::open(&node, bus)?,
            sim_ack: offered
                .sim_ack
                .then(|| TopicPublisher::open(&node, bus))
                .transpose()?,
            node,
        })
    }

    /// Creates the control service's server on this bus's node (the live daemon's; a replay
    /// serves no requests).
    pub fn control_server(&self, bus: &BusConfig) -> Result<ControlServer, PublishError> {
        ControlServer::open(&self.node, bus)
    }

    /// Connects subscribers that appeared since the last call and hands them every topic's
    /// current sample (iceoryx2 delivers history from the publisher's side).
    pub fn update_connections(&mut self) {
        if let Some(gps) = &mut self.gps {
            gps.update_connections();
        }
        if let Some(position) = &mut self.position {
            position.update_connections();
        }
        if let Some(obstacles) = &mut self.obstacles {
            obstacles.update_connections();
        }
        if let Some(laser) = &mut self.laser {
            laser.update_connections();
        }
        if let Some(view) = &mut self.view {
            view.update_connections();
        }
        if let Some(guidance) = &mut self.guidance {
            guidance.update_connections();
        }
        self.devices.update_connections();
        if let Some(ack) = &mut self.sim_ack {
            ack.update_connections();
        }
    }

    /// The iceoryx2 node name, for logs.
    pub fn node_name(&self) -> String {
        self.node.name().to_string()
    }
}

impl crate::contract::Outputs for Bus {
    fn publish(&mut self, sample: crate::contract::SampleRef<'_>) {
        use crate::contract::SampleRef;
        match sample {
            SampleRef::Gps(s) => {
                if let Some(gps) = &mut self.gps {
                    gps.publish(s);
                }
            }
            SampleRef::Position(s) => {
                if let Some(position) = &mut self.position {
                    position.publish(s);
                }
            }
            SampleRef::Obstacles(s) => {
                if let Some(obstacles) = &mut self.obstacles {
                    obstacles.publish(s);
                }
            }
            SampleRef::Laser(s) => {
                if let Some(laser) = &mut self.laser {
                    laser.publish(s);
                }
            }
            SampleRef::View(s) => {
                if let Some(view) = &mut self.view {
                    view.publish(s);
                }
            }
            SampleRef::Devices(s) => self.devices.publish(s),
            SampleRef::Guidance(s) => {
                if let Some(guidance) = &mut self.guidance {
                    guidance.publish(s);
                }
            }
        }
    }
}

/// The server side of the control service ([`umbra_msg::control`]).
pub struct ControlServer {
    server: iceoryx2::port::server::Server<
        ipc::Service,
        [u8],
        ControlRequest,
        [RouteWaypoint],
        ControlReply,
    >,
    _service: ControlService,
}

/// A request taken from a client: its command and payload, already checked against the
/// schema and [`control::MAX_REQUEST_BYTES`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Request {
    /// A [`control::command`] code.
    pub command: u32,
    /// The payload, copied out of the client's memory.
    pub payload: Vec<u8>,
}

impl ControlServer {
    /// Opens (or creates) the topic and its event service, with a publisher and a notifier.
    pub fn open(node: &Node<ipc::Service>, bus: &BusConfig) -> Result<Self, PublishError> {
        let service = control::open_control(node, bus, true)?;
        let server = service
            .server_builder()
            .initial_max_slice_len(control::MAX_ROUTE_WAYPOINTS)
            .create()
            .map_err(|e| PublishError::Port {
                what: "server",
                topic: control::CONTROL,
                detail: format!("{e:?}"),
            })?;
        Ok(Self {
            server,
            _service: service,
        })
    }

    /// Serves every request waiting: each valid one is handed to `serve`, whose reply goes back
    /// to its client; a malformed one (another schema, a payload over the bound) is answered
    /// `bad_request` without `serve` seeing it. Never blocks.
    pub fn serve(&self, mut serve: impl FnMut(Request) -> (ControlReply, Vec<RouteWaypoint>)) {
        loop {
            let active = match self.server.receive() {
                Ok(Some(active)) => active,
                Ok(None) => return,
                Err(e) => {
                    tracing::warn!(error = ?e, "control: cannot receive a request");
                    return;
                }
            };
            let header = *active.user_header();
            let payload = active.payload();
            let (reply, waypoints) = if header.schema_version != umbra_msg::SCHEMA_VERSION {
                refused(format!(
                    "request of bus schema {}, this daemon speaks {}",
                    header.schema_version,
                    umbra_msg::SCHEMA_VERSION
                ))
            } else if payload.len() > control::MAX_REQUEST_BYTES {
                refused(format!(
                    "request of {} bytes: at most {} are accepted",
                    payload.len(),
                    control::MAX_REQUEST_BYTES
                ))
            } else {
                serve(Request {
                    command: header.command,
                    payload: payload.to_vec(),
                })
            };
            tracing::info!(
                command = control::command::name(header.command),
                bytes = payload.len(),
                status = control::status::name(reply.status),
                message = %reply.message(),
                "control request"
            );
            let waypoints = &waypoints[..waypoints.len().min(control::MAX_ROUTE_WAYPOINTS)];
            let sent = active
                .loan_slice_uninit(waypoints.len())
                .map_err(|e| format!("loan: {e:?}"))
                .and_then(|mut response| {
                    *response.user_header_mut() = reply;
                    response
                        .write_from_slice(waypoints)
                        .send()
                        .map_err(|e| format!("send: {e:?}"))
                });
            if let Err(e) = sent {
                tracing::warn!(error = %e, "control: cannot reply");
            }
        }
    }
}

fn refused(message: String) -> (ControlReply, Vec<RouteWaypoint>) {
    let mut reply = ControlReply {
        status: control::status::BAD_REQUEST,
        ..ControlReply::default()
    };
    umbra_msg::set_fixed_str(&mut reply.message, &message);
    (reply, Vec::new())
}

/// A thread of the daemon's that subscribes to a topic other processes publish, told to stop
/// and joined when dropped.
pub(crate) struct BusThread {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl BusThread {
    /// Runs `body` on a thread named `name`; `body` returns once its flag is set.
    pub(crate) fn spawn(
        name: &str,
        body: impl FnOnce(std::sync::Arc<std::sync::atomic::AtomicBool>) + Send + 'static,
    ) -> Self {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let stopped = stop.clone();
        let thread = std::thread::Builder::new()
            .name(name.into())
            .spawn(move || body(stopped))
            .ok();
        Self { stop, thread }
    }
}

impl Drop for BusThread {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
