//! The sonar device thread: owns the sonar serial ports on a thread of its own, and is the fast
//! path from a sensor's last byte to an `obstacles` sample on the bus, as the GPS receiver's
//! thread is for `gps` ([`crate::gps::task`]).
//!
//! It runs on the device-thread shell ([`crate::device::shell`]): a current-thread tokio
//! runtime of its own waits on every sonar port at once (tokio-serial); when bytes come the same
//! task steps the thread's own [`Array`] on the read buffer, publishes the obstacle picture of
//! every cycle that completes on a publisher of its own, notifies, and only then tells the core
//! what happened ([`PortTraffic`]: bytes read, commands written, the stream broken, and each
//! time it stepped the array's deadline, [`PortInput::Due`]). The core steps an identical
//! [`Array`] on exactly that traffic: navigation gets every picture, `devices` the counters and
//! the bridge's configuration check, and the record replays it. In lockstep with a simulator
//! the thread only relays: the core steps the array on the simulator's time and publishes, and
//! the thread's own timers (housekeeping, reopening, the trigger) follow a clock of its own
//! that the core moves ([`crate::device::ThreadClock`]).
//!
//! Two shapes, by `[sonar] sequencing`:
//!
//! - **chained** (`commanded`, `constant_loop`): the bridge's port. Commanded, the thread
//!   writes [`CMD_TRIGGER`] every `cycle_ms` and reports the write, which starts the cycle; the
//!   trigger runs on its timer whether or not the bridge answers, so a silent or unplugged
//!   bridge still yields a frame per cycle, with every sensor turning stale and then missing.
//!   It asks for the status line ([`CMD_STATUS`]) on every open; the core checks it against the
//!   configuration.
//! - **free-running**: one port per sensor (9600 8N1); the array closes a cycle every
//!   `cycle_ms`.
//!
//! Every port reopens on its own: backoff, vanished and re-pointed paths.

use std::time::Duration;

use umbra_msg::{device_kind, BusConfig, ObstacleState};

use super::bridge::{CMD_STATUS, CMD_TRIGGER};
use super::config::SonarConfig;
use super::maxbotix::BAUD as SERIAL_BAUD;
use super::{Array, SequencingMode};
use crate::bus::{OwnPublisher, PublishError};
use crate::device::{
    Backoff, DeviceRegistry, DeviceThread, Inbox, Io, Lane, PortInput, PortLink, PortTraffic,
    Publisher, Role, SerialPort, Shell, ThreadError, ThreadPort, Work,
};

/// Starts the sonar ports' thread, with their trackers from `registry`: the bridge alone when
/// chained, one per sensor with a port (in `sensors` order) when free-running. `config` is
/// validated: chained sensors have a `[sonar.bridge]`, free-running ones have none. With
/// [`Role::Publish`] it returns once the thread's publisher is up (or failed to come up).
pub(crate) fn spawn(
    config: &SonarConfig,
    registry: &mut DeviceRegistry,
    traffic: Inbox<PortTraffic>,
    role: Role,
) -> Result<DeviceThread, ThreadError> {
    let backoff = Backoff::new(
        Duration::from_secs_f64(config.reconnect_min_s),
        Duration::from_secs_f64(config.reconnect_max_s),
    );
    let stale_ns = u64::from(config.obstacle.stale_ms) * 1_000_000;
    // Where each port is and at what speed, and its link: made into ports on the thread.
    let mut ports = Vec::new();
    // Chained: validation gives the chained modes a bridge, and only them.
    if let Some(bridge) = &config.bridge {
        let tracker = registry.tracker(&bridge.name, device_kind::SONAR_BRIDGE, &bridge.port);
        ports.push((
            SerialPort::new(&bridge.port, bridge.baud, "sonar bridge", backoff),
            PortLink::new(tracker, traffic, 0, stale_ns),
        ));
    } else {
        for sensor in &config.sensors {
            let Some(path) = &sensor.port else {
                continue;
            };
            let tracker = registry.tracker(&sensor.name, device_kind::SONAR, path);
            // A free-running sensor is the array's port of its id.
            ports.push((
                SerialPort::new(path, SERIAL_BAUD, "sonar", backoff.clone()),
                PortLink::new(tracker, traffic.clone(), sensor.id, stale_ns),
            ));
        }
    }
    let chained = config.bridge.is_some();
    let commanded = chained && config.sequencing == SequencingMode::Commanded;
    let cycle_ns = u64::from(config.cycle_ms) * 1_000_000;
    let config = config.clone();
    DeviceThread::spawn("sonar", role.steps(), move || {
        let lane = match role {
            Role::Publish {
                bus,
                start_ns,
                refresh,
            } => Some(SonarLane::open(&config, &bus, start_ns, refresh)?),
            Role::Relay(_) => None,
        };
        let ports = ports
            .into_iter()
            .map(|(serial, link)| ThreadPort {
                link,
                serial: Some(serial),
            })
            .collect();
        let work = SonarWork {
            chained,
            trigger: commanded.then_some(Trigger {
                cycle_ns,
                next_ns: crate::clock::now_ns(),
            }),
        };
        Ok::<_, PublishError>(Shell::new(lane, ports, work))
    })
}

/// The array and its publisher, on the thread: everything between a read and the notify.
struct SonarLane {
    array: Array,
    out: OwnPublisher<ObstacleState>,
}

impl SonarLane {
    /// Joins the bus as a node of its own and publishes what [`Array::start`] gives, as the
    /// core does at its start.
    fn open(
        config: &SonarConfig,
        bus: &BusConfig,
        start_ns: u64,
        refresh: Duration,
    ) -> Result<Self, PublishError> {
        let mut lane = Self {
            array: Array::new(config),
            out: OwnPublisher::open(bus, "umbrad-sonar", refresh)?,
        };
        let Self { array, out } = &mut lane;
        array.start(start_ns, &mut |o| out.publish(o));
        Ok(lane)
    }
}

impl Lane for SonarLane {
    /// Bytes read on port `port` at `mono_ns`, on the read buffer ([`Array::read`]).
    fn read(&mut self, port: u8, bytes: &[u8], mono_ns: u64) -> bool {
        let Self { array, out } = self;
        let mut published = false;
        let mut publish = |o| {
            out.publish(o);
            published = true;
        };
        array.read(port, bytes, mono_ns, &mut publish, &mut |_| {});
        published
    }

    /// What happened on port `port`: every picture it completes goes out now. (The port's
    /// problems are the core's to report: its copy of the array finds them.)
    fn input(&mut self, port: u8, input: &PortInput) {
        let Self { array, out } = self;
        array.input(port, input, &mut |o| out.publish(o), &mut |_| {});
    }

    fn next_deadline_ns(&self) -> Option<u64> {
        self.array.next_deadline_ns()
    }

    fn out(&mut self) -> &mut dyn Publisher {
        &mut self.out
    }

    fn refresh_at_ns(&self) -> u64 {
        self.out.refresh_at_ns()
    }
}

/// The commanded trigger's timer.
struct Trigger {
    cycle_ns: u64,
    next_ns: u64,
}

/// The sonar's part of the thread: the bridge's status request on every open, and the
/// commanded trigger.
struct SonarWork {
    /// One bridge port (asked for its status line on every open).
    chained: bool,
    trigger: Option<Trigger>,
}

impl Work for SonarWork {
    type Lane = SonarLane;

    fn opened(&mut self, port: usize, io: &mut Io<'_, SonarLane>) {
        if self.chained {
            // What the firmware runs, checked when its status line comes back.
            io.command(port, &[CMD_STATUS]);
        }
    }

    /// The commanded trigger, when it is due (a missed one is not made up for).
    fn due(&mut self, now_ns: u64, io: &mut Io<'_, SonarLane>) {
        let Some(trigger) = &mut self.trigger else {
            return;
        };
        if now_ns < trigger.next_ns {
            return;
        }
        trigger.next_ns += trigger.cycle_ns;
        if trigger.next_ns <= now_ns {
            trigger.next_ns = now_ns + trigger.cycle_ns;
        }
        io.command(0, &[CMD_TRIGGER]);
    }

    fn next_ns(&self) -> Option<u64> {
        self.trigger.as_ref().map(|t| t.next_ns)
    }
}
