//! What the core steps on and what it hands out: the contract between the daemon's parts.
//!
//! The device threads and tasks hand the core [`CoreEvent`]s through an [`Inbox`] (a serial
//! port's [`PortTraffic`], a device's [`DeviceReport`], a camera's plane, the wheels and the
//! gyro); the core gives its samples ([`SampleRef`]) to an [`Outputs`] sink, each stamped with
//! its topic's sequence number ([`stamp`]). The record ([`crate::record`]) is a list of the
//! events, so nothing else may influence what the core publishes.
//!
//! It sits at the bottom of the daemon's imports: of the daemon it imports only the laser's own
//! event types ([`crate::laser::event`]), which a core event carries, so that every part can
//! speak to the core, and the record can hold its events, without importing the core.

use std::sync::Arc;

use serde::{Deserialize, Serialize};
use umbra_msg::{
    fixed_str, set_fixed_str, DeviceEntry, DeviceStatus, GpsFix, Guidance, ObstacleState,
    PlaneObservation, Position, Topic, ViewObservation,
};

use crate::laser::event::{PlaneEvent, SightEvent};

/// One input of the core. The record holds these in postcard's encoding, which numbers the
/// variants by their place: a new kind of event goes last, so that older records still read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum CoreEvent {
    /// The daemon started at `mono_ns` with these devices (in `devices` order), none of them
    /// tried yet.
    Start {
        /// CLOCK_MONOTONIC, ns.
        mono_ns: u64,
        /// Every device's first entry.
        devices: Vec<DeviceReport>,
    },
    /// Time reached `mono_ns`: a deadline the core asked for (a position or obstacle picture
    /// navigation can no longer trust, fusion's steady rate) has passed. The GPS receiver's and
    /// the sonar array's own deadlines come as [`PortInput::Due`] traffic on their ports.
    Tick {
        /// CLOCK_MONOTONIC, ns.
        mono_ns: u64,
    },
    /// Traffic on the GPS receiver's port.
    Gps(PortTraffic),
    /// Traffic on a sonar port.
    Sonar(PortTraffic),
    /// A camera frame was processed.
    Plane(Box<PlaneEvent>),
    /// An observing camera's frame was processed (`[[camera]] observes`).
    Sight(Box<SightEvent>),
    /// A wheel odometry sample arrived on the `odometry` topic.
    Odometry(OdometryInput),
    /// A device's state or counters changed.
    Device(Box<DeviceReport>),
    /// A client's request on the control service (the reply is not recorded: stepping the
    /// request again gives it again).
    Control(Box<ControlEvent>),
    /// An inertial sample arrived on the `imu` topic.
    Imu(ImuInput),
}

/// A control request as the core steps it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ControlEvent {
    /// When the daemon took the request, CLOCK_MONOTONIC ns.
    pub mono_ns: u64,
    /// A [`umbra_msg::control::command`] code.
    pub command: u32,
    /// The request's payload (the GPX document of a route load).
    pub payload: Vec<u8>,
}

impl CoreEvent {
    /// The event's own time, CLOCK_MONOTONIC ns.
    pub fn mono_ns(&self) -> u64 {
        match self {
            CoreEvent::Start { mono_ns, .. } | CoreEvent::Tick { mono_ns } => *mono_ns,
            CoreEvent::Gps(t) | CoreEvent::Sonar(t) => match &t.input {
                PortInput::Read { mono_ns, .. }
                | PortInput::Wrote { mono_ns, .. }
                | PortInput::Broken { mono_ns }
                | PortInput::Ended { mono_ns }
                | PortInput::Due { mono_ns } => *mono_ns,
            },
            CoreEvent::Plane(p) => p.frame_mono_ns,
            CoreEvent::Sight(s) => s.frame_mono_ns,
            CoreEvent::Odometry(o) => o.mono_ns,
            CoreEvent::Imu(i) => i.mono_ns,
            CoreEvent::Device(r) => r.entry.state_since_mono_ns.max(r.entry.last_rx_mono_ns),
            CoreEvent::Control(c) => c.mono_ns,
        }
    }
}

/// Wheel odometry as fusion takes it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OdometryInput {
    /// When the wheels were read, CLOCK_MONOTONIC ns.
    pub mono_ns: u64,
    /// Forward speed, m/s.
    pub speed_mps: f64,
    /// Turn rate, degrees per second, clockwise positive.
    pub yaw_rate_dps: f64,
    /// The distance between the wheels the rates assume, m (NaN: not given).
    #[serde(default = "unknown")]
    pub track_width_m: f64,
}

/// An inertial sample as fusion takes it (topic `imu`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ImuInput {
    /// When it was measured, CLOCK_MONOTONIC ns.
    pub mono_ns: u64,
    /// Angular rates about the body's x (forward), y (left) and z (up), degrees per second,
    /// anticlockwise positive (REP 103); NaN: not measured.
    pub rate_dps: [f64; 3],
}

fn unknown() -> f64 {
    f64::NAN
}

/// Where a device task sends what it has to say: the core's inbox, seen through the one type
/// of message this task sends (device code never sees the core's own event type).
pub struct Inbox<T> {
    deliver: Arc<dyn Fn(T) + Send + Sync>,
}

impl<T> Clone for Inbox<T> {
    fn clone(&self) -> Self {
        Self {
            deliver: Arc::clone(&self.deliver),
        }
    }
}

impl<T> std::fmt::Debug for Inbox<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Inbox")
    }
}

impl<T> Inbox<T> {
    /// An inbox that hands each message to `deliver`.
    pub fn new(deliver: impl Fn(T) + Send + Sync + 'static) -> Self {
        Self {
            deliver: Arc::new(deliver),
        }
    }

    /// Sends one message. The core only goes away at shutdown, when a lost message does not
    /// matter, so this never fails.
    pub fn send(&self, message: T) {
        (self.deliver)(message);
    }
}

/// What happened on a serial port, as its device task saw it: the input of the domain that
/// decodes the port (the GPS receiver, the sonar array). Recorded and replayed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum PortInput {
    /// Bytes were read.
    Read {
        /// CLOCK_MONOTONIC when the read returned, ns.
        mono_ns: u64,
        /// The bytes, as read.
        bytes: Vec<u8>,
    },
    /// The daemon wrote (or tried to write) a command to the device.
    Wrote {
        /// CLOCK_MONOTONIC of the write, ns.
        mono_ns: u64,
        /// The bytes.
        bytes: Vec<u8>,
    },
    /// The stream broke (read error, unplug, a re-pointed path): whatever was in flight is
    /// gone.
    Broken {
        /// CLOCK_MONOTONIC when that was seen, ns.
        mono_ns: u64,
    },
    /// The stream ended cleanly (the end of a replayed log): what is pending is complete.
    Ended {
        /// CLOCK_MONOTONIC when that was seen, ns.
        mono_ns: u64,
    },
    /// The decoding domain's own deadline passed (the GPS receiver's quiet line or stale fix,
    /// a sonar cycle to close): whoever drives the domain stepped its time to `mono_ns`. Recorded like the rest,
    /// so that a replay ticks the domain exactly when the live daemon did.
    Due {
        /// CLOCK_MONOTONIC the domain was stepped to, ns.
        mono_ns: u64,
    },
}

/// A port's decoding counters, kept by the domain that decodes it and shown on `devices`
/// beside the state its task reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecodeCounters {
    /// Bytes decoded.
    pub bytes: u64,
    /// Sentences (readings, lines) that passed framing, checksum and parsing.
    pub sentences_good: u64,
    /// Rejected for a missing or wrong checksum.
    pub checksum_failures: u64,
    /// Rejected as malformed.
    pub malformed: u64,
    /// Valid, but of no use to the daemon.
    pub ignored: u64,
}

impl DecodeCounters {
    /// Writes the counters into `entry`.
    pub fn apply(&self, entry: &mut DeviceEntry) {
        entry.bytes = self.bytes;
        entry.sentences_good = self.sentences_good;
        entry.checksum_failures = self.checksum_failures;
        entry.malformed = self.malformed;
        entry.ignored = self.ignored;
    }
}

/// [`PortInput`] of one port: which device (its place in `devices`) and which of the domain's
/// ports (the GPS: 0; the sonar bridge: 0; a free-running sonar: its sensor id).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PortTraffic {
    /// The device's place in the `devices` topic.
    pub device: usize,
    /// The domain's own number for the port.
    pub port: u8,
    /// What happened.
    pub input: PortInput,
}

/// One device's entry as its task last reported it: its place in the `devices` topic and its
/// state and counters. Recorded and replayed like any other input of the core.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceReport {
    /// Its place in the `devices` topic.
    pub index: usize,
    /// Its entry.
    pub entry: DeviceEntry,
}

/// The serialized form of a [`DeviceReport`]: every field of the entry, strings as text.
#[derive(Serialize, Deserialize)]
struct ReportFields {
    index: u32,
    kind: u8,
    state: u8,
    name: String,
    path: String,
    last_error: String,
    bytes: u64,
    sentences_good: u64,
    checksum_failures: u64,
    malformed: u64,
    ignored: u64,
    reconnects: u64,
    frames_dropped: u32,
    low_latency: u8,
    latency_timer_ms: u8,
    last_rx_mono_ns: u64,
    state_since_mono_ns: u64,
    last_error_mono_ns: u64,
}

impl Serialize for DeviceReport {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let e = &self.entry;
        ReportFields {
            index: u32::try_from(self.index).unwrap_or(u32::MAX),
            kind: e.kind,
            state: e.state,
            name: fixed_str(&e.name).to_string(),
            path: fixed_str(&e.path).to_string(),
            last_error: fixed_str(&e.last_error).to_string(),
            bytes: e.bytes,
            sentences_good: e.sentences_good,
            checksum_failures: e.checksum_failures,
            malformed: e.malformed,
            ignored: e.ignored,
            reconnects: e.reconnects,
            frames_dropped: e.frames_dropped,
            low_latency: e.low_latency,
            latency_timer_ms: e.latency_timer_ms,
            last_rx_mono_ns: e.last_rx_mono_ns,
            state_since_mono_ns: e.state_since_mono_ns,
            last_error_mono_ns: e.last_error_mono_ns,
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for DeviceReport {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let f = ReportFields::deserialize(d)?;
        let mut entry = DeviceEntry {
            kind: f.kind,
            state: f.state,
            bytes: f.bytes,
            sentences_good: f.sentences_good,
            checksum_failures: f.checksum_failures,
            malformed: f.malformed,
            ignored: f.ignored,
            reconnects: f.reconnects,
            frames_dropped: f.frames_dropped,
            low_latency: f.low_latency,
            latency_timer_ms: f.latency_timer_ms,
            last_rx_mono_ns: f.last_rx_mono_ns,
            state_since_mono_ns: f.state_since_mono_ns,
            last_error_mono_ns: f.last_error_mono_ns,
            ..DeviceEntry::default()
        };
        set_fixed_str(&mut entry.name, &f.name);
        set_fixed_str(&mut entry.path, &f.path);
        set_fixed_str(&mut entry.last_error, &f.last_error);
        Ok(Self {
            index: f.index as usize,
            entry,
        })
    }
}

/// One published sample, borrowed.
#[derive(Debug, Clone, Copy)]
pub enum SampleRef<'a> {
    /// `gps`.
    Gps(&'a GpsFix),
    /// `position`.
    Position(&'a Position),
    /// `obstacles`.
    Obstacles(&'a ObstacleState),
    /// `laser`.
    Laser(&'a PlaneObservation),
    /// `view`.
    View(&'a ViewObservation),
    /// `devices`.
    Devices(&'a DeviceStatus),
    /// `guidance`.
    Guidance(&'a Guidance),
}

/// One published sample, owned (a test's or a dump's copy).
#[derive(Debug, Clone, PartialEq)]
pub enum Sample {
    /// `gps`.
    Gps(Box<GpsFix>),
    /// `position`.
    Position(Box<Position>),
    /// `obstacles`.
    Obstacles(Box<ObstacleState>),
    /// `laser`.
    Laser(Box<PlaneObservation>),
    /// `view`.
    View(Box<ViewObservation>),
    /// `devices`.
    Devices(Box<DeviceStatus>),
    /// `guidance`.
    Guidance(Box<Guidance>),
}

impl SampleRef<'_> {
    /// An owned copy.
    pub fn to_owned(self) -> Sample {
        match self {
            SampleRef::Gps(s) => Sample::Gps(Box::new(*s)),
            SampleRef::Position(s) => Sample::Position(Box::new(*s)),
            SampleRef::Obstacles(s) => Sample::Obstacles(Box::new(*s)),
            SampleRef::Laser(s) => Sample::Laser(Box::new(*s)),
            SampleRef::View(s) => Sample::View(Box::new(*s)),
            SampleRef::Devices(s) => Sample::Devices(Box::new(*s)),
            SampleRef::Guidance(s) => Sample::Guidance(Box::new(*s)),
        }
    }
}

/// Where the core's samples go.
pub trait Outputs {
    /// Publishes one sample (its header already stamped).
    fn publish(&mut self, sample: SampleRef<'_>);
}

impl Outputs for Vec<Sample> {
    fn publish(&mut self, sample: SampleRef<'_>) {
        self.push(sample.to_owned());
    }
}

/// Stamps `sample`'s header with the topic's next sequence number and the bus schema.
pub(crate) fn stamp<T: Topic>(counter: &mut u64, mut sample: T) -> T {
    *counter += 1;
    let header = sample.header_mut();
    header.seq = *counter;
    header.schema_version = umbra_msg::SCHEMA_VERSION;
    sample
}
