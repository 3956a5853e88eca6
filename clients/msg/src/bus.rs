//! Opening umbra's bus: the domain settings, the quality of service every topic is created with,
//! and the client side ([`Client`], [`Subscription`]).
//!
//! The iceoryx2 configuration is always built here from [`BusConfig`], never looked up from the
//! working directory or the user's home (iceoryx2 would otherwise silently load
//! `./config/iceoryx2.toml`).

use core::fmt;
use core::time::Duration;
use std::path::PathBuf;

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::service_name;

/// The default domain: the daemon's and every client's iceoryx2 file prefix.
pub const DEFAULT_DOMAIN: &str = "umbra";
/// The default iceoryx2 root directory (iceoryx2's own default on Linux).
pub const DEFAULT_ROOT: &str = "/tmp/iceoryx2";
/// Subscribers a topic accepts by default (`[bus] max_subscribers`): a UI, a logger, a motor
/// controller and a dozen `umbractl watch` sessions fit with room to spare. The bound costs the
/// publisher on every loan and send, whether the places are taken or not (see the latency
/// figures in docs/benchmarks.md), so it is sized to need rather than to the most a machine
/// could run.
pub const DEFAULT_MAX_SUBSCRIBERS: usize = 32;
/// The largest `max_subscribers` a bus may be given (what [`MAX_NODES`] leaves room for).
pub const MAX_SUBSCRIBERS: usize = 128;
/// Processes (iceoryx2 nodes) that can hold one topic open at once.
pub const MAX_NODES: usize = 160;
/// Samples a subscriber queues before the oldest is overwritten (safe overflow).
pub const SUBSCRIBER_BUFFER: usize = 16;

/// A payload type and the topic it travels on.
pub trait Topic: fmt::Debug + Copy + ZeroCopySend + 'static {
    /// The topic name (see [`crate::topic`]).
    const NAME: &'static str;
    /// The payload's header.
    fn header(&self) -> &crate::Header;
    /// The payload's header, to stamp before publishing.
    fn header_mut(&mut self) -> &mut crate::Header;
}

macro_rules! topic {
    ($ty:ty, $name:expr) => {
        impl Topic for $ty {
            const NAME: &'static str = $name;
            fn header(&self) -> &crate::Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut crate::Header {
                &mut self.header
            }
        }
    };
}

topic!(crate::GpsFix, crate::topic::GPS);
topic!(crate::Position, crate::topic::POSITION);
topic!(crate::ObstacleState, crate::topic::OBSTACLES);
topic!(crate::PlaneObservation, crate::topic::LASER);
topic!(crate::ViewObservation, crate::topic::VIEW);
topic!(crate::DeviceStatus, crate::topic::DEVICES);
topic!(crate::Guidance, crate::topic::GUIDANCE);
topic!(crate::Odometry, crate::topic::ODOMETRY);
topic!(crate::Imu, crate::topic::IMU);
topic!(crate::SimTruth, crate::topic::SIM_TRUTH);
topic!(crate::SimClock, crate::topic::SIM_CLOCK);
topic!(crate::SimAck, crate::topic::SIM_ACK);

/// The longest path a unix socket address holds (`sun_path` less its terminating NUL).
const MAX_SOCKET_PATH: usize = 107;
/// Decimal digits of the largest u128: iceoryx2's listener ids.
const EVENT_ID_DIGITS: usize = 39;
/// The suffix iceoryx2 gives event socket files.
const EVENT_SUFFIX: &str = ".event";

/// Where a daemon's bus lives: the `[bus]` section of its configuration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BusConfig {
    /// The domain: iceoryx2's file prefix. Two daemons (or test runs) with different domains never
    /// see each other.
    pub domain: String,
    /// iceoryx2's root directory for its management files.
    pub root: PathBuf,
    /// Subscribers (and event listeners) each topic the creator of its service accepts; a
    /// client that only opens topics ignores it.
    pub max_subscribers: usize,
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            domain: DEFAULT_DOMAIN.to_string(),
            root: PathBuf::from(DEFAULT_ROOT),
            max_subscribers: DEFAULT_MAX_SUBSCRIBERS,
        }
    }
}

impl BusConfig {
    /// A bus in `domain` under the default root.
    pub fn with_domain(domain: &str) -> Self {
        Self {
            domain: domain.to_string(),
            ..Self::default()
        }
    }

    /// Checks that the domain can be a file prefix, the root an absolute directory path and the
    /// subscriber bound 1 to [`MAX_SUBSCRIBERS`].
    pub fn validate(&self) -> Result<(), String> {
        validate_domain(&self.domain)?;
        if !(1..=MAX_SUBSCRIBERS).contains(&self.max_subscribers) {
            return Err(format!(
                "max_subscribers must be 1 to {MAX_SUBSCRIBERS}, got {}",
                self.max_subscribers
            ));
        }
        if !self.root.is_absolute() {
            return Err(format!(
                "bus root {:?} must be an absolute path",
                self.root.display()
            ));
        }
        // iceoryx2 binds each listener's unix socket at `<root>/<domain>_<id>.event`, the id a
        // u128 in decimal; a longer path than a socket address holds fails only when a client
        // first listens, with nothing naming the path. Refuse it here instead.
        let socket = self.root.as_os_str().len()
            + 1
            + self.domain.len()
            + 1
            + EVENT_ID_DIGITS
            + EVENT_SUFFIX.len();
        if socket > MAX_SOCKET_PATH {
            return Err(format!(
                "bus root {:?} with domain {:?} is too long: iceoryx2's event sockets there \
                 would take up to {socket} bytes and a unix socket path holds {MAX_SOCKET_PATH}; \
                 shorten the root or the domain by {} bytes",
                self.root.display(),
                self.domain,
                socket - MAX_SOCKET_PATH
            ));
        }
        Ok(())
    }

    /// The iceoryx2 configuration for this bus, built explicitly.
    pub fn iceoryx_config(&self) -> Result<Config, BusError> {
        self.validate().map_err(BusError::Config)?;
        let mut config = Config::default();
        let prefix = format!("{}_", self.domain);
        config.global.prefix = FileName::new(prefix.as_bytes())
            .map_err(|e| BusError::Config(format!("domain {:?}: {e:?}", self.domain)))?;
        let mut root = self.root.to_string_lossy().into_owned();
        if !root.ends_with('/') {
            root.push('/');
        }
        let root_path = iceoryx2::prelude::Path::new(root.as_bytes())
            .map_err(|e| BusError::Config(format!("bus root {root:?}: {e:?}")))?;
        config.global.set_root_path(&root_path);
        Ok(config)
    }
}

/// A domain is a short name made of ASCII letters, digits, `-` and `_`.
pub fn validate_domain(domain: &str) -> Result<(), String> {
    if domain.is_empty() || domain.len() > 48 {
        return Err(format!(
            "bus domain {domain:?} must be 1 to 48 characters long"
        ));
    }
    if let Some(c) = domain
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '-' || *c == '_'))
    {
        return Err(format!(
            "bus domain {domain:?} contains {c:?}: use ASCII letters, digits, '-' and '_'"
        ));
    }
    Ok(())
}

/// What can go wrong on the client side of the bus.
#[derive(Debug)]
pub enum BusError {
    /// The bus settings themselves are invalid.
    Config(String),
    /// No daemon publishes the topic in this domain.
    NoDaemon {
        /// The domain looked in.
        domain: String,
        /// The topic that is missing.
        topic: &'static str,
    },
    /// The bus exists but this user may not open it.
    Permission {
        /// The domain.
        domain: String,
        /// The bus root directory.
        root: PathBuf,
    },
    /// Any other iceoryx2 failure, with what was being done.
    Iceoryx(String),
}

impl fmt::Display for BusError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BusError::Config(msg) => write!(f, "invalid bus settings: {msg}"),
            BusError::NoDaemon { domain, topic } => write!(
                f,
                "no umbrad is publishing topic {topic:?} in bus domain {domain:?} \
                 (is the daemon running, and with this domain?)"
            ),
            BusError::Permission { domain, root } => write!(
                f,
                "permission denied opening bus domain {domain:?} under {}: the bus belongs to \
                 the daemon's user; run this client as that user (e.g. `sudo -u umbra ...`)",
                root.display()
            ),
            BusError::Iceoryx(msg) => f.write_str(msg),
        }
    }
}

impl std::error::Error for BusError {}

/// Opens (or, for the daemon, creates) a topic's publish-subscribe service with the contract's
/// quality of service: history 1 (a late subscriber gets the current state at once), safe
/// overflow (a slow subscriber never blocks the publisher).
pub fn open_publish_subscribe<T: Topic>(
    node: &Node<ipc::Service>,
    bus: &BusConfig,
    create: bool,
) -> Result<publish_subscribe::PortFactory<ipc::Service, T, ()>, BusError> {
    let name = service_name(T::NAME);
    let service_name = ServiceName::new(&name)
        .map_err(|e| BusError::Iceoryx(format!("service name {name:?}: {e:?}")))?;
    let builder = node.service_builder(&service_name).publish_subscribe::<T>();
    if create {
        builder
            .history_size(1)
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .max_subscribers(bus.max_subscribers)
            .max_publishers(2)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| {
                BusError::Iceoryx(format!(
                    "cannot open or create service {name:?} in domain {:?}: {e:?}",
                    bus.domain
                ))
            })
    } else {
        builder.open().map_err(|e| match e {
            PublishSubscribeOpenError::DoesNotExist => BusError::NoDaemon {
                domain: bus.domain.clone(),
                topic: T::NAME,
            },
            PublishSubscribeOpenError::InsufficientPermissions => BusError::Permission {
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

/// Opens (or creates) the event service paired with a topic.
pub fn open_event(
    node: &Node<ipc::Service>,
    bus: &BusConfig,
    topic: &'static str,
    create: bool,
) -> Result<event::PortFactory<ipc::Service>, BusError> {
    let name = service_name(topic);
    let service_name = ServiceName::new(&name)
        .map_err(|e| BusError::Iceoryx(format!("service name {name:?}: {e:?}")))?;
    let builder = node.service_builder(&service_name).event();
    if create {
        builder
            .max_listeners(bus.max_subscribers)
            .max_notifiers(4)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| {
                BusError::Iceoryx(format!(
                    "cannot open or create event service {name:?} in domain {:?}: {e:?}",
                    bus.domain
                ))
            })
    } else {
        builder.open().map_err(|e| match e {
            EventOpenError::DoesNotExist => BusError::NoDaemon {
                domain: bus.domain.clone(),
                topic,
            },
            EventOpenError::InsufficientPermissions => BusError::Permission {
                domain: bus.domain.clone(),
                root: bus.root.clone(),
            },
            e => BusError::Iceoryx(format!(
                "cannot open event service {name:?} in domain {:?}: {e:?}",
                bus.domain
            )),
        })
    }
}

/// Creates an iceoryx2 node in the bus's domain. Signal handling is left to the caller's process
/// (`signals = false` disables iceoryx2's own SIGINT/SIGTERM handlers, as the daemon needs).
pub fn create_node(
    bus: &BusConfig,
    name: &str,
    iceoryx_signals: bool,
) -> Result<Node<ipc::Service>, BusError> {
    let config = bus.iceoryx_config()?;
    // iceoryx2 reports an unwritable root as an internal error; say what it is.
    if bus.root.exists() && !writable_dir(&bus.root) {
        return Err(BusError::Permission {
            domain: bus.domain.clone(),
            root: bus.root.clone(),
        });
    }
    let node_name =
        NodeName::new(name).map_err(|e| BusError::Iceoryx(format!("node name {name:?}: {e:?}")))?;
    let mode = if iceoryx_signals {
        SignalHandlingMode::HandleTerminationRequests
    } else {
        SignalHandlingMode::Disabled
    };
    NodeBuilder::new()
        .config(&config)
        .name(&node_name)
        .signal_handling_mode(mode)
        .create::<ipc::Service>()
        .map_err(|e| match e {
            NodeCreationFailure::InsufficientPermissions => BusError::Permission {
                domain: bus.domain.clone(),
                root: bus.root.clone(),
            },
            e => BusError::Iceoryx(format!(
                "cannot create a bus node in domain {:?} under {}: {e:?}",
                bus.domain,
                bus.root.display()
            )),
        })
}

/// Removes what is left of a bus domain nobody uses any more: the resources of nodes whose
/// process died, then the domain's node counter, which iceoryx2 keeps in shared memory for as
/// long as the domain may be used (one file in /dev/shm per domain otherwise).
///
/// # Safety
///
/// No process may be using the domain, or be about to: its node counter goes with it.
pub unsafe fn remove_domain(bus: &BusConfig) {
    let Ok(config) = bus.iceoryx_config() else {
        return;
    };
    let _ = Node::<ipc::Service>::list(&config, |state| {
        if let NodeState::Dead(dead) = state {
            let _ = dead.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
    // SAFETY: the caller vouches that nothing uses the domain.
    let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&config) };
}

/// Whether this process may create entries in `dir` (write and search permission).
fn writable_dir(dir: &std::path::Path) -> bool {
    use std::os::unix::ffi::OsStrExt;
    let Ok(path) = std::ffi::CString::new(dir.as_os_str().as_bytes()) else {
        return false;
    };
    // SAFETY: access reads a NUL-terminated path we own.
    unsafe { libc::access(path.as_ptr(), libc::W_OK | libc::X_OK) == 0 }
}

/// A client's connection to a daemon's bus.
pub struct Client {
    node: Node<ipc::Service>,
    bus: BusConfig,
}

impl fmt::Debug for Client {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Client").field("bus", &self.bus).finish()
    }
}

impl Client {
    /// Joins the bus (creates this process's node). `name` identifies the client in `iox2` listings.
    pub fn connect(bus: &BusConfig, name: &str) -> Result<Self, BusError> {
        // A client keeps iceoryx2's handlers so that Ctrl-C ends a wait cleanly (the WaitSet
        // reports it) and the node is removed instead of left dead.
        let node = create_node(bus, name, true)?;
        Ok(Self {
            node,
            bus: bus.clone(),
        })
    }

    /// Joins the bus without iceoryx2's SIGINT/SIGTERM handlers, for a client inside a process
    /// that handles its signals itself (the daemon's own subscribers): iceoryx2's handlers are
    /// process-wide and would take the termination request from the process's shutdown path.
    pub fn connect_without_signal_handlers(bus: &BusConfig, name: &str) -> Result<Self, BusError> {
        let node = create_node(bus, name, false)?;
        Ok(Self {
            node,
            bus: bus.clone(),
        })
    }

    /// The node, for waiting on several subscriptions with a `WaitSet`.
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// The bus settings.
    pub fn bus(&self) -> &BusConfig {
        &self.bus
    }

    /// Subscribes to a topic of a running daemon. Fails with [`BusError::NoDaemon`] when the
    /// topic does not exist in this domain.
    pub fn subscribe<T: Topic>(&self) -> Result<Subscription<T>, BusError> {
        let service = open_publish_subscribe::<T>(&self.node, &self.bus, false)?;
        let events = open_event(&self.node, &self.bus, T::NAME, false)?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| BusError::Iceoryx(format!("cannot subscribe to {:?}: {e:?}", T::NAME)))?;
        let listener = events
            .listener_builder()
            .create()
            .map_err(|e| BusError::Iceoryx(format!("cannot listen on {:?}: {e:?}", T::NAME)))?;
        Ok(Subscription {
            service,
            subscriber,
            listener,
            _events: events,
        })
    }

    /// Like [`Client::subscribe`], but waits up to `timeout` for a daemon to create the topic,
    /// checking every 50 ms (a daemon that is not there yet cannot wake us).
    pub fn subscribe_when_available<T: Topic>(
        &self,
        timeout: Duration,
    ) -> Result<Subscription<T>, BusError> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            match self.subscribe::<T>() {
                Err(BusError::NoDaemon { .. }) if std::time::Instant::now() < deadline => {
                    if self.node.wait(Duration::from_millis(50)).is_err() {
                        return Err(BusError::Iceoryx("interrupted".into()));
                    }
                }
                other => return other,
            }
        }
    }
}

/// A subscription to one topic: its subscriber port and the listener of its event service.
pub struct Subscription<T: Topic> {
    service: publish_subscribe::PortFactory<ipc::Service, T, ()>,
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
    _events: event::PortFactory<ipc::Service>,
}

impl<T: Topic> fmt::Debug for Subscription<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Subscription")
            .field("topic", &T::NAME)
            .finish()
    }
}

impl<T: Topic> Subscription<T> {
    /// How many publishers (daemons) are attached to the topic now.
    pub fn publishers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// The next queued sample, without waiting.
    pub fn try_next(&self) -> Result<Option<T>, BusError> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Ok(Some(*sample.payload())),
            Ok(None) => Ok(None),
            Err(e) => Err(BusError::Iceoryx(format!(
                "receive on {:?} failed: {e:?}",
                T::NAME
            ))),
        }
    }

    /// The newest sample available now (the topic's history gives a new subscriber the current
    /// state at once), discarding older queued ones.
    pub fn latest(&self) -> Result<Option<T>, BusError> {
        let mut last = None;
        while let Some(v) = self.try_next()? {
            last = Some(v);
        }
        Ok(last)
    }

    /// Waits up to `timeout` for the next sample, sleeping on the topic's event service (no busy
    /// polling). Returns `Ok(None)` on timeout.
    ///
    /// The wait is `ppoll` on the listener's socket, and a wake-up goes to the sample at once:
    /// the wake-up itself is read (drained) only when no sample is left, on the way to the next
    /// wait, so that nothing stands between the publisher's notification and the caller holding
    /// the sample (iceoryx2's own timed wait reads every wake-up first).
    pub fn next(&self, timeout: Duration) -> Result<Option<T>, BusError> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            if let Some(v) = self.try_next()? {
                return Ok(Some(v));
            }
            // The wake-ups of the samples already taken, then a sample that came meanwhile.
            self.clear_events()?;
            if let Some(v) = self.try_next()? {
                return Ok(Some(v));
            }
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            self.wait_readable(left)?;
        }
    }

    /// Sleeps until the listener's socket has a wake-up to read or `timeout` passed (a signal
    /// also ends it early: the caller looks again).
    fn wait_readable(&self, timeout: Duration) -> Result<(), BusError> {
        use iceoryx2::prelude::FileDescriptorBased;
        // SAFETY: the listener owns the descriptor for as long as `self` lives; it is only
        // polled here, never closed or read.
        let fd = unsafe { self.listener.file_descriptor().native_handle() };
        let mut poll = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: timeout.as_secs().min(i64::MAX as u64) as libc::time_t,
            tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
        };
        // SAFETY: one pollfd we own, a timespec we own, no signal mask.
        let rc = unsafe { libc::ppoll(&mut poll, 1, &ts, std::ptr::null()) };
        if rc < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(BusError::Iceoryx(format!(
                    "waiting on {:?} failed: {e}",
                    T::NAME
                )));
            }
        }
        Ok(())
    }

    /// Consumes pending wake-ups of the event listener without blocking (after a `WaitSet`
    /// reported it), so that the next wait sleeps until a new sample.
    pub fn clear_events(&self) -> Result<(), BusError> {
        self.listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(|e| BusError::Iceoryx(format!("event on {:?} failed: {e:?}", T::NAME)))
    }

    /// The event listener, to attach to a `WaitSet`.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_root_is_refused_when_event_socket_paths_would_not_fit() {
        let bus = |root: &str| BusConfig {
            domain: "robot7".into(),
            root: PathBuf::from(root),
            ..BusConfig::default()
        };
        // "/" + "robot7_" + 39 digits + ".event" take 53 bytes: 54 are left for the root.
        let longest = format!("/{}", "a".repeat(53));
        assert_eq!(bus(&longest).validate(), Ok(()));
        let e = bus(&format!("{longest}b")).validate().unwrap_err();
        assert!(e.contains("up to 108 bytes"), "{e}");
        assert!(e.contains("by 1 bytes"), "{e}");
        assert_eq!(BusConfig::default().validate(), Ok(()));
        assert!(bus("run/umbra")
            .validate()
            .unwrap_err()
            .contains("absolute"));
    }
}
