//! The core loop: owns the fused state and the bus, turns device events into published samples.
//!
//! It takes time only from its inputs (each event carries its own `mono_ns`), so the same
//! events always publish the same samples. The one clock it reads is the connection-refresh
//! tick, which changes who receives samples, never what they say.

use std::future::Future;
use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio::task::JoinSet;
use umbra_msg::{covariance_type, device_kind, DeviceEntry, DeviceStatus, GpsFix, Header};

use crate::bus::Bus;
use crate::config::GpsSource;
use crate::device::DeviceTracker;
use crate::gps::epoch::Fix;
use crate::gps::gate::{Gate, Verdict};
use crate::service::ServiceManager;
use crate::{gps, Config, CoreEvent, RunError};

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
    let mut bus = Bus::open(&config.bus.bus_config())?;
    tracing::info!(
        domain = %config.bus.domain,
        root = %config.bus.root.display(),
        node = %bus.node_name(),
        "bus open"
    );

    let (events_tx, mut events) = mpsc::unbounded_channel();
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut tasks = JoinSet::new();
    let mut devices: Vec<DeviceEntry> = Vec::new();
    let mut gps_gate = None;

    if let Some(gps) = config.gps.clone() {
        let (kind, path) = match gps.source() {
            GpsSource::Replay(file) => (device_kind::GPS_REPLAY, file),
            GpsSource::Serial(dev) => (device_kind::GPS, dev),
        };
        let tracker = DeviceTracker::new(devices.len(), &gps.name, kind, &path, events_tx.clone());
        devices.push(*tracker.entry());
        gps_gate = Some(Gate::new(gps.gate.clone()));
        tasks.spawn(gps::task::run(
            gps,
            tracker,
            events_tx.clone(),
            stop_rx.clone(),
        ));
    }
    drop(events_tx);

    let mut service = ServiceManager::from_env();
    let mut core = Core {
        bus: &mut bus,
        devices,
        gps_gate,
        last_fix: None,
        last_gps: None,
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
                    if let CoreEvent::Device { index, .. } = &event {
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
            CoreEvent::Device { index, entry } => {
                if let Some(slot) = self.devices.get_mut(index) {
                    *slot = entry;
                    self.publish_devices(entry.last_rx_mono_ns.max(entry.state_since_mono_ns));
                }
            }
        }
    }

    /// What the daemon is doing, in one line for systemd's STATUS=, e.g.
    /// `gps: 3D fix, 9 sats, usable; devices 1/1 receiving`.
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
