//! The core loop: owns the fused state and the bus, turns device events into published samples.
//!
//! It takes time only from its inputs (each event carries its own `mono_ns`), so the same
//! events always publish the same samples. The one clock it reads is the connection-refresh
//! tick, which changes who receives samples, never what they say.

use std::future::Future;
use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio::task::JoinSet;
use umbra_msg::{
    covariance_type, device_kind, DeviceEntry, DeviceStatus, GpsFix, Header, ObstacleSector,
    ObstacleState, SonarEntry,
};

use crate::bus::Bus;
use crate::config::GpsSource;
use crate::device::{DeviceRegistry, DeviceReport, Inbox};
use crate::gps::epoch::Fix;
use crate::gps::gate::{Gate, Verdict};
use crate::service::ServiceManager;
use crate::sonar::{ObstacleConfig, ObstacleFrame};
use crate::{gps, sonar, Config, CoreEvent, RunError};

/// How long stopping tasks may take before they are aborted.
const STOP_GRACE: Duration = Duration::from_millis(1500);
/// How long readiness waits for every device task's first open attempt.
const FIRST_ATTEMPT_GRACE: Duration = Duration::from_secs(5);

/// Range error assumed per unit of DOP when a receiver gives no error estimate of its own, m
/// (a typical 1σ user-equivalent range error of single-frequency GPS).
const UERE_M: f64 = 3.0;

pub(crate) async fn run(
    config: Config,
    shutdown: impl Future<Output = ()>,
    ready: impl FnOnce(),
) -> Result<(), RunError> {
    let mut bus = Bus::open(
        &config.bus.bus_config(),
        config.sonar.is_some(),
        !config.camera.is_empty(),
    )?;
    tracing::info!(
        domain = %config.bus.domain,
        root = %config.bus.root.display(),
        node = %bus.node_name(),
        "bus open"
    );

    let (events_tx, mut events) = mpsc::unbounded_channel();
    let reports = {
        let tx = events_tx.clone();
        Inbox::new(move |r| {
            let _ = tx.send(CoreEvent::Device(r));
        })
    };
    let planes = {
        let tx = events_tx.clone();
        Inbox::new(move |p| {
            let _ = tx.send(CoreEvent::Plane(Box::new(p)));
        })
    };
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut tasks = JoinSet::new();
    let mut registry = DeviceRegistry::new(reports.clone());
    let mut gps_gate = None;

    if let Some(gps) = config.gps.clone() {
        let (kind, path) = match gps.source() {
            GpsSource::Replay(file) => (device_kind::GPS_REPLAY, file),
            GpsSource::Serial(dev) => (device_kind::GPS, dev),
        };
        let tracker = registry.tracker(&gps.name, kind, &path);
        gps_gate = Some(Gate::new(gps.gate.clone()));
        tasks.spawn(gps::task::run(
            gps,
            tracker,
            events_tx.clone(),
            stop_rx.clone(),
        ));
    }
    let mut sonar_configured = 0;
    if let Some(sonar) = &config.sonar {
        sonar_configured = sonar.sensors.len();
        let mut trackers = Vec::new();
        let mut add = |name: &str, kind: u8, path: &std::path::Path| {
            trackers.push(registry.tracker(name, kind, path));
        };
        match (&sonar.bridge, sonar.sequencing.is_chained()) {
            (Some(bridge), true) => add(&bridge.name, device_kind::SONAR_BRIDGE, &bridge.port),
            _ => {
                for sensor in &sonar.sensors {
                    if let Some(port) = &sensor.port {
                        add(&sensor.name, device_kind::SONAR, port);
                    }
                }
            }
        }
        sonar::task::spawn(sonar, trackers, &events_tx, &stop_rx, &mut tasks);
    }
    crate::laser::task::spawn(
        &config.camera,
        &config.bus.bus_config(),
        &mut registry,
        planes.clone(),
        &stop_rx,
        &mut tasks,
    );
    let devices = registry.into_entries();
    drop((events_tx, reports, planes));

    let mut service = ServiceManager::from_env();
    let mut core = Core {
        bus: &mut bus,
        devices,
        gps_gate,
        last_fix: None,
        last_gps: None,
        obstacle_config: config.sonar.as_ref().map(|s| s.obstacle.clone()),
        sonar_configured,
        last_obstacles: None,
        cameras: config.camera.iter().map(|c| (c.id, false)).collect(),
    };
    if core.gps_gate.is_some() {
        // Nothing heard yet: say so, so that a client sees "no data" rather than nothing.
        core.publish_gps_nothing_yet(umbra_msg::mono_now_ns());
    }
    core.publish_devices(umbra_msg::mono_now_ns());

    tokio::pin!(shutdown);
    // Ready once every device has been tried (its task's first open attempt is reported),
    // so that the first STATUS line and `umbractl devices` say something true.
    let mut untried: Vec<bool> = vec![true; core.devices.len()];
    let tried_by = tokio::time::Instant::now() + FIRST_ATTEMPT_GRACE;
    while untried.iter().any(|&u| u) {
        tokio::select! {
            biased;
            _ = &mut shutdown => return finish(core.bus, &mut service, stop_tx, tasks).await,
            event = events.recv() => match event {
                Some(event) => {
                    if let CoreEvent::Device(DeviceReport { index, .. }) = &event {
                        if let Some(u) = untried.get_mut(*index) {
                            *u = false;
                        }
                    }
                    core.handle(event);
                }
                None => break,
            },
            _ = tokio::time::sleep_until(tried_by) => {
                tracing::warn!("not every device reported its first open attempt in time");
                break;
            }
        }
    }
    ready();
    service.ready();
    service.status(&core.status_line());

    let mut refresh = tokio::time::interval(Duration::from_millis(config.bus.refresh_ms));
    refresh.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    // Pinged from this loop and nowhere else: if the loop stops, systemd sees it.
    let watchdog_period = service
        .watchdog_interval()
        .unwrap_or(Duration::from_secs(3600));
    let mut watchdog = tokio::time::interval(watchdog_period);
    let stall_at = (config.debug.stall_core_after_s > 0.0).then(|| {
        tokio::time::Instant::now() + Duration::from_secs_f64(config.debug.stall_core_after_s)
    });
    loop {
        tokio::select! {
            biased;
            _ = &mut shutdown => break,
            event = events.recv() => match event {
                Some(event) => {
                    core.handle(event);
                    service.status(&core.status_line());
                }
                // Every device task ended (they only end when told to): nothing left to do.
                None => break,
            },
            _ = refresh.tick() => core.bus.update_connections(),
            _ = watchdog.tick(), if service.watchdog_interval().is_some() => service.watchdog(),
            _ = sleep_until_opt(stall_at) => {
                tracing::error!("[debug] stall_core_after_s: blocking the core loop for good");
                loop {
                    std::thread::sleep(Duration::from_secs(3600));
                }
            }
        }
    }
    finish(core.bus, &mut service, stop_tx, tasks).await
}

/// Sleeps until `at`, or forever when `None`.
async fn sleep_until_opt(at: Option<tokio::time::Instant>) {
    match at {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}

/// Stops the device tasks and says so to the service manager. The caller drops the bus after
/// this, which removes the daemon's iceoryx2 node.
async fn finish(
    _bus: &mut Bus,
    service: &mut ServiceManager,
    stop_tx: watch::Sender<bool>,
    mut tasks: JoinSet<()>,
) -> Result<(), RunError> {
    service.stopping();
    tracing::info!("shutting down");
    let _ = stop_tx.send(true);
    let stopped = tokio::time::timeout(STOP_GRACE, async {
        while let Some(result) = tasks.join_next().await {
            if let Err(e) = result {
                tracing::error!(error = %e, "device task failed");
            }
        }
    })
    .await;
    if stopped.is_err() {
        tracing::warn!("device tasks did not stop in time; aborting them");
        tasks.abort_all();
    }
    Ok(())
}

struct Core<'a> {
    bus: &'a mut Bus,
    devices: Vec<DeviceEntry>,
    gps_gate: Option<Gate>,
    last_fix: Option<Fix>,
    /// The last published GPS sample, for the status line.
    last_gps: Option<GpsFix>,
    /// `[sonar.obstacle]`, when sonars are configured.
    obstacle_config: Option<ObstacleConfig>,
    /// Sensors configured, for the status line.
    sonar_configured: usize,
    /// The last published obstacle state, for the status line.
    last_obstacles: Option<ObstacleState>,
    /// Every configured camera's id, and whether its last frame gave a plane.
    cameras: Vec<(u32, bool)>,
}

impl Core<'_> {
    fn handle(&mut self, event: CoreEvent) {
        match event {
            CoreEvent::GpsEpoch(fix) => {
                let Some(gate) = self.gps_gate.as_mut() else {
                    return;
                };
                let verdict = gate.assess(&fix);
                let wire = gps_wire(Some(&fix), verdict, fix.mono_ns);
                self.bus.gps.publish(wire);
                self.last_fix = Some(fix);
                self.last_gps = Some(wire);
            }
            CoreEvent::GpsSilent { now_ns } => {
                let Some(gate) = self.gps_gate.as_mut() else {
                    return;
                };
                let verdict = gate.stale(now_ns);
                let wire = gps_wire(self.last_fix.as_ref(), verdict, now_ns);
                self.bus.gps.publish(wire);
                self.last_gps = Some(wire);
            }
            CoreEvent::Obstacles(frame) => {
                let Some(config) = &self.obstacle_config else {
                    return;
                };
                let wire = obstacle_wire(&frame, config);
                if let Some(obstacles) = &mut self.bus.obstacles {
                    obstacles.publish(wire);
                }
                self.last_obstacles = Some(wire);
            }
            CoreEvent::Plane(event) => {
                let Some(slot) = self
                    .cameras
                    .iter_mut()
                    .find(|(id, _)| *id == event.camera_id)
                else {
                    return;
                };
                let wire = crate::laser::wire::plane_wire(&event);
                slot.1 = wire.ok != 0;
                if let Some(laser) = &mut self.bus.laser {
                    laser.publish(wire);
                }
            }
            CoreEvent::Device(DeviceReport { index, entry }) => {
                if let Some(slot) = self.devices.get_mut(index) {
                    *slot = entry;
                    self.publish_devices(entry.last_rx_mono_ns.max(entry.state_since_mono_ns));
                }
            }
        }
    }

    /// What the daemon is doing, in one line for systemd's STATUS=, e.g.
    /// `gps: 3D fix, 9 sats, usable; sonar 4/4; camera 1/1; devices 1/1 receiving` (sonar:
    /// sensors that measure, `ok`, `too_close` or `clear`, of those configured; camera: cameras
    /// whose last frame gave a plane, of those configured).
    fn status_line(&self) -> String {
        use std::fmt::Write as _;
        let mut line = String::new();
        if let Some(gps) = &self.last_gps {
            let _ = write!(line, "gps: {}", umbra_msg::fix_mode::name(gps.mode));
            if gps.mode >= umbra_msg::fix_mode::FIX_2D {
                line.push_str(" fix");
            }
            if gps.sats_used >= 0 {
                let _ = write!(line, ", {} sats", gps.sats_used);
            }
            if gps.usable == 1 {
                line.push_str(", usable");
            } else {
                let _ = write!(
                    line,
                    ", unusable ({})",
                    umbra_msg::reason::name(gps.unusable_reason)
                );
            }
            line.push_str("; ");
        } else if self.gps_gate.is_some() {
            line.push_str("gps: no data; ");
        }
        if self.sonar_configured > 0 {
            let measuring = self.last_obstacles.as_ref().map_or(0, |o| {
                o.entries()
                    .iter()
                    .filter(|e| umbra_msg::sonar_validity::is_usable(e.validity))
                    .count()
            });
            let _ = write!(line, "sonar {measuring}/{}; ", self.sonar_configured);
        }
        if !self.cameras.is_empty() {
            let seeing = self.cameras.iter().filter(|(_, ok)| *ok).count();
            let _ = write!(line, "camera {seeing}/{}; ", self.cameras.len());
        }
        let receiving = self
            .devices
            .iter()
            .filter(|d| d.state == umbra_msg::device_state::RECEIVING)
            .count();
        let _ = write!(line, "devices {receiving}/{} receiving", self.devices.len());
        line
    }

    fn publish_gps_nothing_yet(&mut self, now_ns: u64) {
        let mut wire = GpsFix::default();
        wire.header.mono_ns = now_ns;
        self.bus.gps.publish(wire);
    }

    fn publish_devices(&mut self, mono_ns: u64) {
        let mut status = DeviceStatus {
            header: Header::new(0, mono_ns, umbra_msg::UTC_UNKNOWN),
            ..DeviceStatus::default()
        };
        let n = self.devices.len().min(umbra_msg::MAX_DEVICES);
        status.devices[..n].copy_from_slice(&self.devices[..n]);
        status.count = n as u32;
        self.bus.devices.publish(status);
    }
}

/// The wire sample for an epoch (or for the last epoch, when the receiver has gone silent) and
/// the gate's verdict on it. `mono_ns` is when the verdict was reached.
pub(crate) fn gps_wire(fix: Option<&Fix>, verdict: Verdict, mono_ns: u64) -> GpsFix {
    let mut wire = GpsFix {
        header: Header::new(0, mono_ns, umbra_msg::UTC_UNKNOWN),
        usable: u8::from(verdict.usable),
        unusable_reason: verdict.reason as u16,
        ..GpsFix::default()
    };
    let Some(fix) = fix else {
        return wire;
    };
    let nan = |v: Option<f64>| v.unwrap_or(f64::NAN);
    wire.header.utc_ns = fix.utc_ns.unwrap_or(umbra_msg::UTC_UNKNOWN);
    wire.fix_mono_ns = fix.mono_ns;
    wire.mode = fix.mode;
    wire.quality = fix.quality.map_or(-1, |q| q.min(i8::MAX as u8) as i8);
    wire.lat_deg = nan(fix.lat_deg);
    wire.lon_deg = nan(fix.lon_deg);
    wire.alt_msl_m = nan(fix.alt_msl_m);
    wire.alt_hae_m = nan(fix.alt_hae_m);
    wire.speed_mps = nan(fix.speed_mps);
    wire.track_deg = nan(fix.track_deg);
    wire.hdop = nan(fix.hdop);
    wire.vdop = nan(fix.vdop);
    wire.pdop = nan(fix.pdop);
    wire.epe_h_m = nan(fix.epe_h_m);
    wire.epe_v_m = nan(fix.epe_v_m);
    wire.heading_true_deg = nan(fix.heading_true_deg);
    wire.heading_mag_deg = nan(fix.heading_mag_deg);
    wire.magvar_deg = nan(fix.magvar_deg);
    wire.sats_used = fix.sats_used.map_or(-1, i16::from);
    wire.sats_visible = fix.sats_visible.map_or(-1, i16::from);
    if wire.mode >= umbra_msg::fix_mode::FIX_2D {
        let (kind, cov) = position_covariance(fix);
        wire.covariance_type = kind;
        wire.position_covariance_m2 = cov;
    }
    wire
}

/// The wire sample of an obstacle frame; `config` gives the thresholds it was judged by.
/// Absent values become NaN / -1, as everywhere on the bus.
pub(crate) fn obstacle_wire(frame: &ObstacleFrame, config: &ObstacleConfig) -> ObstacleState {
    let id = |s: Option<u8>| s.map_or(-1, |s| s.min(i8::MAX as u8) as i8);
    let mut wire = ObstacleState {
        header: Header::new(0, frame.mono_ns, umbra_msg::UTC_UNKNOWN),
        cycle: frame.cycle,
        caution_m: config.caution_m,
        stop_m: config.stop_m,
        flags: frame.flags.0,
        sensor_count: frame.sensor_count.min(umbra_msg::MAX_SONARS as u8),
        missing_mask: frame.missing.0,
        out_of_order_mask: frame.out_of_order.0,
        ..ObstacleState::default()
    };
    for (slot, s) in wire.sensors.iter_mut().zip(frame.sensors()) {
        *slot = SonarEntry {
            range_m: s.range_m.unwrap_or(f64::NAN),
            age_ns: s
                .age_ns
                .map_or(-1, |a| i64::try_from(a).unwrap_or(i64::MAX)),
            raw_value: s.value.map_or(-1, |v| i32::try_from(v).unwrap_or(i32::MAX)),
            id: s.id,
            validity: s.validity.code(),
            fresh: u8::from(s.fresh),
            stuck: u8::from(s.stuck),
        };
    }
    for (slot, s) in wire.sectors.iter_mut().zip(&frame.sectors) {
        *slot = ObstacleSector {
            nearest_m: s.nearest_m.unwrap_or(f64::NAN),
            nearest_sensor: id(s.nearest_sensor),
            level: s.level as u8,
            sensors_mask: s.sensors.0,
            usable_mask: s.usable.0,
            blind: u8::from(s.blind()),
            reserved: [0; 3],
        };
    }
    if let Some(n) = &frame.nearest {
        wire.nearest_range_m = n.range_m;
        wire.nearest_bearing_deg = n.bearing_deg;
        wire.nearest_x_m = n.x_m;
        wire.nearest_y_m = n.y_m;
        wire.nearest_sensor = id(Some(n.sensor));
        wire.nearest_sector = n.sector as i8;
    }
    wire
}

/// ENU position covariance, ROS style: from the receiver's own per-axis error estimates (GST)
/// when it has them, else approximated from its error estimate or from DOP × [`UERE_M`]; NaN
/// and "unknown" when nothing supports a figure. Never zero: a zero covariance tells
/// downstream filters that the fix is perfect.
fn position_covariance(fix: &Fix) -> (u8, [f64; 9]) {
    let diag = |e: f64, n: f64, u: f64| [e * e, 0.0, 0.0, 0.0, n * n, 0.0, 0.0, 0.0, u * u];
    if let (Some(lat), Some(lon)) = (fix.std_lat_m, fix.std_lon_m) {
        let up = fix.std_alt_m.unwrap_or(f64::NAN);
        return (covariance_type::DIAGONAL_KNOWN, diag(lon, lat, up));
    }
    // A radial (2-D) error splits into two equal axes: σ_axis = σ_radial / √2.
    let horizontal = fix
        .epe_h_m
        .map(|e| e / std::f64::consts::SQRT_2)
        .or(fix.hdop.map(|h| h * UERE_M / std::f64::consts::SQRT_2));
    let vertical = fix.epe_v_m.or(fix.vdop.map(|v| v * UERE_M));
    match horizontal {
        Some(h) => (
            covariance_type::APPROXIMATED,
            diag(h, h, vertical.unwrap_or(f64::NAN)),
        ),
        None => (covariance_type::UNKNOWN, [f64::NAN; 9]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::Mount;
    use crate::sonar::model::LV_MAXSONAR_EZ;
    use crate::sonar::{Echo, ObstacleModel, Reading, SensorSpec, Sequencer, SequencingMode};
    use umbra_msg::{obstacle_flags, obstacle_level, sector, sonar_validity};

    const MS: u64 = 1_000_000;

    /// Two LVs, one facing forward and one yawed 45° right; the forward one sees a wall at
    /// 12 in, the right one never reports.
    fn frame() -> (ObstacleFrame, ObstacleConfig) {
        let mount = |y_m, yaw_deg| Mount {
            x_m: 0.3,
            y_m,
            yaw_deg,
            ..Mount::default()
        };
        let specs = [
            SensorSpec {
                id: 0,
                model: LV_MAXSONAR_EZ,
                mount: mount(0.0, 0.0),
                beam_width_deg: 30.0,
            },
            SensorSpec {
                id: 1,
                model: LV_MAXSONAR_EZ,
                mount: mount(-0.1, -45.0),
                beam_width_deg: 30.0,
            },
        ];
        let config = ObstacleConfig {
            median_len: 1,
            ..ObstacleConfig::default()
        };
        let mut model = ObstacleModel::new(&specs, &config);
        let mut seq = Sequencer::new(SequencingMode::FreeRunning, 2, 100);
        let mut frames = Vec::new();
        seq.poll(0, |_| {});
        seq.reading(
            &Reading {
                sensor: 0,
                mono_ns: 40 * MS,
                cycle: None,
                echo: Echo::Range {
                    value: 12,
                    range_m: 12.0 * 0.0254,
                    pulse_us: None,
                },
            },
            |_| {},
        );
        seq.poll(100 * MS, |c| frames.push(model.update(c)));
        (frames.remove(0), config)
    }

    #[test]
    fn obstacle_frames_map_onto_the_wire_field_by_field() {
        let (frame, config) = frame();
        let wire = obstacle_wire(&frame, &config);
        assert_eq!(wire.header.mono_ns, 100 * MS);
        assert_eq!(wire.header.utc_ns, umbra_msg::UTC_UNKNOWN);
        assert_eq!(wire.cycle, frame.cycle);
        assert_eq!((wire.caution_m, wire.stop_m), (1.0, 0.35));
        assert_eq!(wire.sensor_count, 2);
        let s0 = wire.sensors[0];
        assert_eq!(
            (s0.id, s0.validity, s0.raw_value),
            (0, sonar_validity::OK, 12)
        );
        assert!((s0.range_m - 0.3048).abs() < 1e-12);
        assert_eq!((s0.age_ns, s0.fresh, s0.stuck), (60_000_000, 1, 0));
        let s1 = wire.sensors[1];
        assert_eq!(
            (s1.id, s1.validity, s1.raw_value),
            (1, sonar_validity::MISSING, -1)
        );
        assert!(s1.range_m.is_nan());
        assert_eq!((s1.age_ns, s1.fresh), (-1, 0));
        // Unused slots keep the "nothing known" defaults.
        let unused = wire.sensors[2];
        assert!(unused.range_m.is_nan());
        assert_eq!(
            (unused.age_ns, unused.raw_value, unused.validity),
            (-1, -1, 0)
        );

        let centre = wire.sectors[usize::from(sector::CENTRE)];
        assert_eq!(centre.level, obstacle_level::STOP);
        assert_eq!((centre.nearest_sensor, centre.sensors_mask), (0, 0b01));
        let right = wire.sectors[usize::from(sector::RIGHT)];
        assert_eq!(
            (right.blind, right.nearest_sensor, right.usable_mask),
            (1, -1, 0)
        );
        assert!(right.nearest_m.is_nan());
        let left = wire.sectors[usize::from(sector::LEFT)];
        assert_eq!((left.sensors_mask, left.blind), (0, 0));

        assert_eq!(wire.nearest_sensor, 0);
        assert_eq!(wire.nearest_sector, sector::CENTRE as i8);
        assert!((wire.nearest_x_m - (0.3 + 0.3048)).abs() < 1e-12);
        assert_eq!((wire.nearest_y_m, wire.nearest_bearing_deg), (0.0, 0.0));
        assert_eq!(wire.missing_mask, 0b10);
        for bit in [
            obstacle_flags::STOP,
            obstacle_flags::DEGRADED,
            obstacle_flags::BLIND,
            obstacle_flags::MISSING,
        ] {
            assert_ne!(wire.flags & bit, 0, "flag {bit}: {:#x}", wire.flags);
        }
        assert_eq!(wire.flags, frame.flags.0);
    }

    #[test]
    fn nothing_seen_is_nan_and_minus_one() {
        let (mut frame, config) = frame();
        frame.nearest = None;
        let wire = obstacle_wire(&frame, &config);
        assert!(wire.nearest_range_m.is_nan() && wire.nearest_x_m.is_nan());
        assert_eq!((wire.nearest_sensor, wire.nearest_sector), (-1, -1));
    }
}
