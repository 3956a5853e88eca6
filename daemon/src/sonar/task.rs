//! The sonar device thread: owns the sonar serial ports on a thread of its own, and is the fast
//! path from a sensor's last byte to an `obstacles` sample on the bus, as the GPS receiver's
//! thread is for `gps` ([`crate::gps::task`]).
//!
//! It blocks in `ppoll` on every sonar port at once ([`BlockingPort`]); when bytes come it
//! steps its own [`Array`] on the read buffer, publishes the obstacle picture of every cycle
//! that completes on a publisher of its own, notifies, and only then tells the core what
//! happened ([`PortTraffic`]: bytes read, commands written, the stream broken, and each time it
//! stepped the array's deadline, [`PortInput::Due`]). The core steps an identical [`Array`] on
//! exactly that traffic: navigation gets every picture, `devices` the counters and the
//! bridge's configuration check, and the record replays it. In lockstep with a simulator the
//! thread only relays: the core steps the array on the simulator's time and publishes, and the
//! thread's own timers (housekeeping, reopening, the trigger) follow a clock of its own that the
//! core moves ([`crate::device::ThreadClock`]).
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
use crate::bus::{OwnPublisher, PublishError, Role};
use crate::clock;
use crate::device::{
    poll_until, Backoff, BlockingPort, DeviceRegistry, DeviceThread, Inbox, Polled, PortEvent,
    PortInput, PortLink, PortTraffic, Wake,
};

/// How often counters are reported, device paths checked and silence looked for.
const HOUSEKEEPING: Duration = Duration::from_millis(250);

/// Starts the sonar ports' thread, with their trackers from `registry`: the bridge alone when
/// chained, one per sensor with a port (in `sensors` order) when free-running. `config` is
/// validated: chained sensors have a `[sonar.bridge]`, free-running ones have none. With
/// [`Role::Publish`] it returns once the thread's publisher is up (or failed to come up).
pub(crate) fn spawn(
    config: &SonarConfig,
    registry: &mut DeviceRegistry,
    traffic: Inbox<PortTraffic>,
    role: Role,
) -> Result<DeviceThread, PublishError> {
    let backoff = Backoff::new(
        Duration::from_secs_f64(config.reconnect_min_s),
        Duration::from_secs_f64(config.reconnect_max_s),
    );
    let stale_ns = u64::from(config.obstacle.stale_ms) * 1_000_000;
    let mut ports = Vec::new();
    // Chained: validation gives the chained modes a bridge, and only them.
    if let Some(bridge) = &config.bridge {
        let tracker = registry.tracker(&bridge.name, device_kind::SONAR_BRIDGE, &bridge.port);
        ports.push(Port {
            port: BlockingPort::new(&bridge.port, bridge.baud, "sonar bridge", backoff),
            link: PortLink::new(tracker, traffic, 0, stale_ns),
        });
    } else {
        for sensor in &config.sensors {
            let Some(path) = &sensor.port else {
                continue;
            };
            let tracker = registry.tracker(&sensor.name, device_kind::SONAR, path);
            // A free-running sensor is the array's port of its id.
            ports.push(Port {
                port: BlockingPort::new(path, SERIAL_BAUD, "sonar", backoff.clone()),
                link: PortLink::new(tracker, traffic.clone(), sensor.id, stale_ns),
            });
        }
    }
    let chained = config.bridge.is_some();
    let commanded = chained && config.sequencing == SequencingMode::Commanded;
    let cycle_ns = u64::from(config.cycle_ms) * 1_000_000;
    let config = config.clone();
    DeviceThread::spawn(
        "sonar",
        role.steps(),
        move || match role {
            Role::Publish {
                bus,
                start_ns,
                refresh,
            } => Lane::open(&config, &bus, start_ns, refresh).map(Some),
            Role::Relay(_) => Ok(None),
        },
        move |lane, stop| {
            let now_ns = clock::now_ns();
            Thread {
                lane,
                ports,
                stop,
                chained,
                trigger: commanded.then_some(Trigger {
                    cycle_ns,
                    next_ns: now_ns,
                }),
                housekeeping_at_ns: now_ns,
            }
            .run();
        },
    )
}

/// One sonar port and its link to the core.
struct Port {
    port: BlockingPort,
    link: PortLink,
}

/// The array and its publisher, on the thread: everything between a read and the notify.
struct Lane {
    array: Array,
    out: OwnPublisher<ObstacleState>,
}

impl Lane {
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

    /// What happened on port `port`: every picture it completes goes out now. (The port's
    /// problems are the core's to report: its copy of the array finds them.)
    fn input(&mut self, port: u8, input: &PortInput) {
        let Self { array, out } = self;
        array.input(port, input, &mut |o| out.publish(o), &mut |_| {});
    }

    /// Bytes read on port `port` at `mono_ns`, on the read buffer ([`Array::read`]). True if
    /// a picture went out.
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
}

/// The commanded trigger's timer.
struct Trigger {
    cycle_ns: u64,
    next_ns: u64,
}

/// The thread's state.
struct Thread<'a> {
    lane: Option<Lane>,
    ports: Vec<Port>,
    stop: &'a Wake,
    /// One bridge port (asked for its status line on every open).
    chained: bool,
    trigger: Option<Trigger>,
    housekeeping_at_ns: u64,
}

impl Thread<'_> {
    fn run(&mut self) {
        let mut buf = [0u8; 1024];
        let mut fds = [None; 8];
        loop {
            let now_ns = clock::now_ns();
            self.due(now_ns);
            self.trigger(now_ns);
            if let Some(lane) = &mut self.lane {
                lane.out.refresh(now_ns);
            }
            self.housekeeping(now_ns);
            for i in 0..self.ports.len() {
                let Port { port, link } = &mut self.ports[i];
                if port.reopen_if_due(&mut link.tracker) && self.chained {
                    // What the firmware runs, checked when its status line comes back.
                    self.command(i, CMD_STATUS);
                }
            }
            let n = self.ports.len().min(fds.len());
            for (fd, port) in fds.iter_mut().zip(&self.ports) {
                *fd = port.port.fd();
            }
            match poll_until(&fds[..n], self.stop, self.wake_at_ns()) {
                Polled::Stop => return,
                Polled::Timeout => {}
                Polled::Readable(i) => {
                    let Port { port, link } = &mut self.ports[i];
                    match port.read_ready(&mut buf, &mut link.tracker) {
                        Some(PortEvent::Bytes { n, mono_ns }) => {
                            self.received(i, &buf[..n], mono_ns);
                        }
                        Some(PortEvent::Lost) => self.forward(
                            i,
                            PortInput::Broken {
                                mono_ns: clock::now_ns(),
                            },
                        ),
                        Some(PortEvent::Opened) | None => {}
                    }
                }
            }
        }
    }

    /// Steps `input` of port `i` on the lane, then tells the core.
    fn forward(&mut self, i: usize, input: PortInput) {
        let link = &self.ports[i].link;
        if let Some(lane) = &mut self.lane {
            lane.input(link.port(), &input);
        }
        link.send(input);
    }

    /// Bytes read on port `i` at `mono_ns`: published first, then to the core.
    fn received(&mut self, i: usize, bytes: &[u8], mono_ns: u64) {
        let link = &mut self.ports[i].link;
        let published = self
            .lane
            .as_mut()
            .is_some_and(|lane| lane.read(link.port(), bytes, mono_ns));
        link.received(bytes, mono_ns);
        if !published {
            if let Some(lane) = &mut self.lane {
                lane.out.idle(mono_ns);
            }
        }
    }

    /// Writes `command` to port `i` and reports it whether or not the write went through (a
    /// trigger starts its cycle either way).
    fn command(&mut self, i: usize, command: u8) {
        let Port { port, link } = &mut self.ports[i];
        port.write(&[command], &mut link.tracker);
        self.forward(
            i,
            PortInput::Wrote {
                mono_ns: clock::now_ns(),
                bytes: vec![command],
            },
        );
    }

    /// The array's deadline (a cycle to close), when it has passed.
    fn due(&mut self, now_ns: u64) {
        let due = self
            .lane
            .as_ref()
            .and_then(|lane| lane.array.next_deadline_ns())
            .is_some_and(|due| due <= now_ns);
        if due && !self.ports.is_empty() {
            self.forward(0, PortInput::Due { mono_ns: now_ns });
        }
    }

    /// The commanded trigger, when it is due (a missed one is not made up for).
    fn trigger(&mut self, now_ns: u64) {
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
        self.command(0, CMD_TRIGGER);
    }

    /// Housekeeping, when it is due: every port's path (a changed one breaks its stream), its
    /// silence, a counter report; new subscribers and the next sample.
    fn housekeeping(&mut self, now_ns: u64) {
        if now_ns < self.housekeeping_at_ns {
            return;
        }
        self.housekeeping_at_ns = now_ns + HOUSEKEEPING.as_nanos() as u64;
        for i in 0..self.ports.len() {
            let Port { port, link } = &mut self.ports[i];
            if port.check_path(&mut link.tracker) {
                self.forward(i, PortInput::Broken { mono_ns: now_ns });
            }
            self.ports[i].link.housekeeping();
        }
        if let Some(lane) = &mut self.lane {
            lane.out.idle(now_ns);
        }
    }

    /// When the thread must next wake with nothing read.
    fn wake_at_ns(&self) -> u64 {
        let lane = self.lane.as_ref();
        let array = lane.and_then(|l| l.array.next_deadline_ns());
        let refresh = lane.map(|l| l.out.refresh_at_ns());
        let trigger = self.trigger.as_ref().map(|t| t.next_ns);
        let retries = self.ports.iter().filter_map(|p| p.port.retry_at_ns());
        [Some(self.housekeeping_at_ns), array, refresh, trigger]
            .into_iter()
            .flatten()
            .chain(retries)
            .min()
            .unwrap_or(self.housekeeping_at_ns)
    }
}
