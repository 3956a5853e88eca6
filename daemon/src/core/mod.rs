//! The core: a dispatcher from [`CoreEvent`]s to published samples. It owns no device, no bus
//! and no clock: [`Core::step`] hands each event to the domain it belongs to (the GPS
//! [`Receiver`], the sonar [`Array`], the [`Cameras`], the device table) and gives what they
//! produce to an [`Outputs`] sink, stamped with each topic's sequence number. The live daemon's
//! sink is the bus ([`live`]), a replay's the bus or JSON lines ([`replay`]), a test's a
//! `Vec<Sample>`. Because the core takes time only from its events, the same events always
//! give the same samples: a record replays bit for bit.
//!
//! Adding a capability costs a field here and an arm in [`Core::step`].

mod devices;
pub(crate) mod live;
pub mod replay;

use umbra_msg::control::{ControlReply, RouteWaypoint};
use umbra_msg::{
    DeviceStatus, GpsFix, Guidance, ObstacleState, PlaneObservation, Position, ViewObservation,
};

use crate::contract::stamp;
pub use crate::contract::{ControlEvent, CoreEvent, Outputs, Sample, SampleRef};

use crate::config::Config;
use crate::device::{PortInput, PortTraffic};
use crate::fusion::Fusion;
use crate::gps::Receiver;
use crate::laser::views::Views;
use crate::laser::Cameras;
use crate::nav::Nav;
use crate::sonar::Array;
use devices::DeviceTable;

/// Each topic's next sequence number.
#[derive(Debug, Default)]
struct Sequence {
    gps: u64,
    position: u64,
    obstacles: u64,
    laser: u64,
    view: u64,
    devices: u64,
    guidance: u64,
}

/// The sink, seen through each topic: every sample is stamped with its topic's next sequence
/// number on its way out.
struct Stamped<'a, O> {
    out: &'a mut O,
    seq: &'a mut Sequence,
}

impl<O: Outputs> Stamped<'_, O> {
    fn gps(&mut self, sample: GpsFix) {
        self.out
            .publish(SampleRef::Gps(&stamp(&mut self.seq.gps, sample)));
    }

    fn position(&mut self, sample: Position) {
        let sample = stamp(&mut self.seq.position, sample);
        self.out.publish(SampleRef::Position(&sample));
    }

    fn obstacles(&mut self, sample: ObstacleState) {
        let sample = stamp(&mut self.seq.obstacles, sample);
        self.out.publish(SampleRef::Obstacles(&sample));
    }

    fn laser(&mut self, sample: PlaneObservation) {
        self.out
            .publish(SampleRef::Laser(&stamp(&mut self.seq.laser, sample)));
    }

    fn view(&mut self, sample: ViewObservation) {
        self.out
            .publish(SampleRef::View(&stamp(&mut self.seq.view, sample)));
    }

    fn devices(&mut self, sample: DeviceStatus) {
        let sample = stamp(&mut self.seq.devices, sample);
        self.out.publish(SampleRef::Devices(&sample));
    }

    fn guidance(&mut self, sample: Guidance) {
        let sample = stamp(&mut self.seq.guidance, sample);
        self.out.publish(SampleRef::Guidance(&sample));
    }
}

/// The daemon's state: every domain's, and the device table.
#[derive(Debug)]
pub struct Core {
    gps: Option<Receiver>,
    sonar: Option<Array>,
    cameras: Cameras,
    views: Views,
    fusion: Option<Fusion>,
    nav: Option<Nav>,
    devices: DeviceTable,
    seq: Sequence,
    /// The GPS receiver's place in `devices`, from the start.
    gps_device: Option<usize>,
    /// The first sonar port's place in `devices` (and its port number), from the start.
    sonar_device: Option<(usize, u8)>,
    /// The `gps` samples of one input with their epochs' first arrival, before fusion and
    /// navigation see them (kept to reuse its allocation).
    fixes: Vec<(GpsFix, u64)>,
}

impl Core {
    /// The core of a validated configuration, before its [`CoreEvent::Start`].
    pub fn new(config: &Config) -> Self {
        Self {
            gps: config.gps.as_ref().map(Receiver::new),
            sonar: config.sonar.as_ref().map(Array::new),
            cameras: Cameras::new(&config.camera),
            views: Views::new(&config.camera),
            fusion: config.gps.as_ref().map(|_| {
                let declination = config.guidance.as_ref().and_then(|g| g.declination_deg);
                Fusion::new(&config.fusion, declination)
            }),
            nav: config
                .navigation()
                .map(|(route, guidance)| Nav::new(&route, &guidance, config.sonar.is_some())),
            devices: DeviceTable::default(),
            seq: Sequence::default(),
            gps_device: None,
            sonar_device: None,
            fixes: Vec::new(),
        }
    }

    /// Steps one event: every sample it gives goes to `out`.
    pub fn step(&mut self, event: &CoreEvent, out: &mut impl Outputs) {
        if let CoreEvent::Control(request) = event {
            self.request(request, out);
            return;
        }
        let Self {
            gps,
            sonar,
            cameras,
            views,
            fusion,
            nav,
            devices,
            seq,
            gps_device,
            sonar_device,
            fixes,
        } = self;
        let mut out = Stamped { out, seq };
        // Every obstacle picture goes on to navigation, after it is published.
        let obstacles = |out: &mut Stamped<'_, _>, nav: &mut Option<Nav>, o: ObstacleState| {
            out.obstacles(o);
            if let Some(nav) = nav {
                out.guidance(nav.obstacles(&o));
            }
        };
        // And every fused position, the same way.
        let position = |out: &mut Stamped<'_, _>, nav: &mut Option<Nav>, p: Position| {
            out.position(p);
            if let Some(nav) = nav {
                out.guidance(nav.position(&p));
            }
        };
        fixes.clear();
        match event {
            CoreEvent::Start {
                mono_ns,
                devices: entries,
            } => {
                devices.start(entries);
                *gps_device = entries
                    .iter()
                    .find(|r| {
                        matches!(
                            r.entry.kind,
                            umbra_msg::device_kind::GPS | umbra_msg::device_kind::GPS_REPLAY
                        )
                    })
                    .map(|r| r.index);
                *sonar_device = first_sonar_port(entries, sonar.as_ref());
                if let Some(gps) = gps {
                    out.gps(gps.start(*mono_ns));
                }
                if let Some(fusion) = fusion {
                    out.position(fusion.start(*mono_ns));
                }
                if let Some(sonar) = sonar {
                    sonar.start(*mono_ns, &mut |o| obstacles(&mut out, nav, o));
                }
                if let Some(nav) = nav {
                    out.guidance(nav.start(*mono_ns));
                }
                out.devices(devices.sample(*mono_ns));
            }
            CoreEvent::Tick { .. } => {}
            CoreEvent::Gps(traffic) => {
                if let Some(gps) = gps {
                    gps.input(&traffic.input, &mut |f, first| fixes.push((f, first)));
                    devices.decoded(traffic.device, gps.counters());
                }
            }
            CoreEvent::Sonar(traffic) => {
                let Some(sonar) = sonar else {
                    return;
                };
                let mut problems = Vec::new();
                sonar.input(
                    traffic.port,
                    &traffic.input,
                    &mut |o| obstacles(&mut out, nav, o),
                    &mut |p| problems.push(p),
                );
                devices.decoded(traffic.device, sonar.counters(traffic.port));
                for problem in problems {
                    if let Some(mono_ns) = devices.problem(traffic.device, &problem) {
                        out.devices(devices.sample(mono_ns));
                    }
                }
            }
            CoreEvent::Plane(event) => {
                if let Some(wire) = cameras.plane(event) {
                    out.laser(wire);
                    views.plane(event, &mut |v| out.view(v));
                    if let Some(p) = fusion.as_mut().and_then(|f| f.plane(event)) {
                        position(&mut out, nav, p);
                    }
                }
            }
            CoreEvent::Sight(event) => views.sight(event, &mut |v| out.view(v)),
            CoreEvent::Odometry(o) => {
                if let Some(p) = fusion.as_mut().and_then(|f| f.odometry(o)) {
                    position(&mut out, nav, p);
                }
            }
            CoreEvent::Imu(i) => {
                if let Some(p) = fusion.as_mut().and_then(|f| f.imu(i)) {
                    position(&mut out, nav, p);
                }
            }
            CoreEvent::Device(report) => {
                if let Some(mono_ns) = devices.report(report) {
                    out.devices(devices.sample(mono_ns));
                }
            }
            CoreEvent::Control(_) => unreachable!("served above"),
        }
        // The receiver's samples, each followed by the guidance it gives. Several epochs in
        // one read share the receiver's route as the last of them left it.
        let route = gps.as_ref().and_then(Receiver::route);
        // The fix goes out first: fusion and guidance must not delay it. With fusion,
        // guidance steers by the fused position; the fix still brings the receiver's route.
        for (fix, first) in fixes.drain(..) {
            out.gps(fix);
            match fusion {
                Some(fusion) => {
                    let p = fusion.gps(&fix, first);
                    out.position(p);
                    if let Some(nav) = nav {
                        nav.receiver(&fix, route.as_ref());
                        out.guidance(nav.position(&p));
                    }
                }
                None => {
                    if let Some(nav) = nav {
                        out.guidance(nav.gps(&fix, route.as_ref()));
                    }
                }
            }
        }
        if let CoreEvent::Tick { mono_ns } = event {
            // The steady-rate position between updates.
            if let Some(p) = fusion.as_mut().and_then(|f| f.tick(*mono_ns)) {
                position(&mut out, nav, p);
            }
            // What navigation knew went stale with nothing new to say so.
            if let Some(nav) = nav {
                if nav.next_deadline_ns().is_some_and(|due| due <= *mono_ns) {
                    out.guidance(nav.tick(*mono_ns));
                }
            }
        }
    }

    /// Serves a control request: the reply, and the waypoints it lists. Guidance it changes
    /// goes to `out`. Without navigation every request is refused as unavailable.
    pub fn request(
        &mut self,
        request: &ControlEvent,
        out: &mut impl Outputs,
    ) -> (ControlReply, Vec<RouteWaypoint>) {
        let Some(nav) = &mut self.nav else {
            let mut reply = ControlReply {
                status: umbra_msg::control::status::UNAVAILABLE,
                ..ControlReply::default()
            };
            umbra_msg::set_fixed_str(
                &mut reply.message,
                "navigation is switched off: the daemon's configuration has no [route] or \
                 [guidance] section",
            );
            return (reply, Vec::new());
        };
        let (reply, waypoints, guidance) =
            nav.request(request.command, &request.payload, request.mono_ns);
        if let Some(g) = guidance {
            Stamped {
                out,
                seq: &mut self.seq,
            }
            .guidance(g);
        }
        (reply, waypoints)
    }

    /// Whether the daemon navigates (publishes `guidance`).
    pub fn navigates(&self) -> bool {
        self.nav.is_some()
    }

    /// When the core next wants a [`CoreEvent::Tick`], CLOCK_MONOTONIC ns. The GPS
    /// receiver's and the sonar array's deadlines are not among them: see [`Core::gps_due`]
    /// and [`Core::sonar_due`].
    pub fn next_deadline_ns(&self) -> Option<u64> {
        let nav = self.nav.as_ref().and_then(Nav::next_deadline_ns);
        let fusion = self.fusion.as_ref().and_then(Fusion::next_deadline_ns);
        [nav, fusion].into_iter().flatten().min()
    }

    /// When the sonar array's own deadline (a cycle to close) comes, CLOCK_MONOTONIC ns: moved,
    /// like the GPS receiver's ([`Core::gps_deadline_ns`]), by the sonar thread or in lockstep
    /// by the core loop.
    pub fn sonar_deadline_ns(&self) -> Option<u64> {
        self.sonar.as_ref().and_then(Array::next_deadline_ns)
    }

    /// The event that steps the sonar array to `now_ns`, when its deadline has come.
    pub fn sonar_due(&self, now_ns: u64) -> Option<CoreEvent> {
        let (device, port) = self.sonar_device?;
        self.sonar_deadline_ns().filter(|&due| due <= now_ns)?;
        Some(CoreEvent::Sonar(PortTraffic {
            device,
            port,
            input: PortInput::Due { mono_ns: now_ns },
        }))
    }

    /// When the GPS receiver's own deadline (a quiet line, a stale fix) comes, CLOCK_MONOTONIC
    /// ns. Its time is moved by whoever drives the receiver: the receiver's thread, which
    /// steps its own copy and reports each such step as [`PortInput::Due`] traffic, or in
    /// lockstep the core loop, with [`Core::gps_due`].
    pub fn gps_deadline_ns(&self) -> Option<u64> {
        self.gps.as_ref().and_then(Receiver::next_deadline_ns)
    }

    /// The event that steps the GPS receiver to `now_ns`, when its deadline has come.
    pub fn gps_due(&self, now_ns: u64) -> Option<CoreEvent> {
        let device = self.gps_device?;
        self.gps_deadline_ns().filter(|&due| due <= now_ns)?;
        Some(CoreEvent::Gps(PortTraffic {
            device,
            port: 0,
            input: PortInput::Due { mono_ns: now_ns },
        }))
    }

    /// The next event of time alone up to `until_ns`, the earliest first: the GPS receiver's
    /// [`Core::gps_due`], the sonar array's [`Core::sonar_due`] or a [`CoreEvent::Tick`] (for
    /// tests and tools that step a core by hand, as the lockstep loop does).
    pub fn next_timed_event(&self, until_ns: u64) -> Option<CoreEvent> {
        let gps = self
            .gps_deadline_ns()
            .filter(|_| self.gps_device.is_some())
            .map(|t| (t, 0));
        let sonar = self
            .sonar_deadline_ns()
            .filter(|_| self.sonar_device.is_some())
            .map(|t| (t, 1));
        let tick = self.next_deadline_ns().map(|t| (t, 2));
        let (t, which) = [gps, sonar, tick].into_iter().flatten().min()?;
        if t > until_ns {
            return None;
        }
        match which {
            0 => self.gps_due(t),
            1 => self.sonar_due(t),
            _ => Some(CoreEvent::Tick { mono_ns: t }),
        }
    }

    /// Whether every device has reported at least once since the start (its first open
    /// attempt).
    pub fn every_device_tried(&self) -> bool {
        self.devices.every_device_reported()
    }

    /// What the daemon is doing, in one line for systemd's STATUS=, e.g.
    /// `gps: 3D fix, 9 sats, usable; sonar 4/4; camera 1/1; devices 1/1 receiving` (sonar:
    /// sensors that measure, `ok`, `too_close` or `clear`, of those configured; camera: cameras
    /// whose last frame gave a plane, of those configured; view: observing cameras whose last
    /// frame gave their pose, of those configured). Each domain writes its own part.
    pub fn status_line(&self) -> String {
        let mut line = String::new();
        if let Some(gps) = &self.gps {
            gps.status(&mut line);
        }
        if let Some(fusion) = &self.fusion {
            fusion.status(&mut line);
        }
        if let Some(sonar) = &self.sonar {
            sonar.status(&mut line);
        }
        self.cameras.status(&mut line);
        self.views.status(&mut line);
        if let Some(nav) = &self.nav {
            nav.status(&mut line);
        }
        self.devices.status(&mut line);
        line
    }
}

/// The place in `devices` and the port number of the sonar array's first port: the bridge
/// (port 0), or the first free-running sensor with a port (its id).
fn first_sonar_port(
    entries: &[crate::device::DeviceReport],
    sonar: Option<&Array>,
) -> Option<(usize, u8)> {
    let sonar = sonar?;
    let first = entries.iter().find(|r| {
        matches!(
            r.entry.kind,
            umbra_msg::device_kind::SONAR | umbra_msg::device_kind::SONAR_BRIDGE
        )
    })?;
    Some((first.index, sonar.first_port()))
}

#[cfg(test)]
mod tests;
