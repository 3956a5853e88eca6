//! The publishing side of the bus: one iceoryx2 node, and for every topic a publisher and the
//! notifier of its paired event service.
//!
//! iceoryx2 ports are not `Send`: the [`Bus`] lives on the core task and is never moved to
//! another thread. Publishing never blocks (safe overflow: a subscriber that stops reading loses
//! its oldest samples, the daemon never waits for it).

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use thiserror::Error;
use umbra_msg::{
    BusConfig, BusError, DeviceStatus, GpsFix, ObstacleState, PlaneObservation, Topic,
};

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

/// One topic's publisher and notifier.
pub struct TopicPublisher<T: Topic> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    // The port factories keep the services open for as long as the ports live.
    service: publish_subscribe::PortFactory<ipc::Service, T, ()>,
    _events: event::PortFactory<ipc::Service>,
    failures: u64,
    subscribers: usize,
}

impl<T: Topic> TopicPublisher<T> {
    fn open(node: &Node<ipc::Service>, bus: &BusConfig) -> Result<Self, PublishError> {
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
            publisher,
            notifier,
            service,
            _events: events,
            failures: 0,
            subscribers: 0,
        })
    }

    /// Publishes `value` (its header stamped by the core), then wakes the subscribers. A
    /// failure is logged and counted; it never stops the daemon.
    pub fn publish(&mut self, value: &T) {
        let seq = value.header().seq;
        let value = *value;
        let sent = self
            .publisher
            .loan_uninit()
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
    fn update_connections(&mut self) {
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

/// The daemon's bus: node and every topic's ports.
pub struct Bus {
    /// `gps`.
    pub gps: TopicPublisher<GpsFix>,
    /// `obstacles`: only with a `[sonar]` array configured, so that a daemon without sonars
    /// offers no topic that would never carry a sample.
    pub obstacles: Option<TopicPublisher<ObstacleState>>,
    /// `laser`: only with cameras configured.
    pub laser: Option<TopicPublisher<PlaneObservation>>,
    /// `devices`.
    pub devices: TopicPublisher<DeviceStatus>,
    // Dropped last: ports first, then the node (field order is drop order).
    node: Node<ipc::Service>,
}

impl Bus {
    /// Joins the bus and creates (or re-opens, after a restart) every topic. iceoryx2's own
    /// signal handlers stay off: the daemon's shutdown path owns SIGINT and SIGTERM. The
    /// `obstacles` topic is created only when `obstacles` is true, `laser` only when `laser`
    /// is.
    pub fn open(bus: &BusConfig, obstacles: bool, laser: bool) -> Result<Self, PublishError> {
        let node = umbra_msg::create_node(bus, "umbrad", false)?;
        Ok(Self {
            gps: TopicPublisher::open(&node, bus)?,
            obstacles: if obstacles {
                Some(TopicPublisher::open(&node, bus)?)
            } else {
                None
            },
            laser: if laser {
                Some(TopicPublisher::open(&node, bus)?)
            } else {
                None
            },
            devices: TopicPublisher::open(&node, bus)?,
            node,
        })
    }

    /// Connects subscribers that appeared since the last call and hands them every topic's
    /// current sample (iceoryx2 delivers history from the publisher's side).
    pub fn update_connections(&mut self) {
        self.gps.update_connections();
        if let Some(obstacles) = &mut self.obstacles {
            obstacles.update_connections();
        }
        if let Some(laser) = &mut self.laser {
            laser.update_connections();
        }
        self.devices.update_connections();
    }

    /// The iceoryx2 node name, for logs.
    pub fn node_name(&self) -> String {
        self.node.name().to_string()
    }
}

impl crate::core::Outputs for Bus {
    fn publish(&mut self, sample: crate::core::SampleRef<'_>) {
        use crate::core::SampleRef;
        match sample {
            SampleRef::Gps(s) => self.gps.publish(s),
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
            SampleRef::Devices(s) => self.devices.publish(s),
        }
    }
}
