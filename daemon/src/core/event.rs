//! What the core steps on: everything the device tasks tell it, and the passing of time. The
//! record ([`crate::record`]) is a list of these, so nothing else may influence what the core
//! publishes.

use serde::{Deserialize, Serialize};

use crate::device::{DeviceReport, PortInput, PortTraffic};
use crate::fusion::{ImuInput, OdometryInput};
use crate::laser::task::SightEvent;
use crate::laser::PlaneEvent;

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
