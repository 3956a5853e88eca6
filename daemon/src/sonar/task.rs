//! The sonar device tasks: own the sonar serial ports and tell the core what happened on them
//! ([`PortTraffic`]: bytes read, commands written, the stream broken) and how each device is
//! ([`DeviceTracker`]). Decoding, sequencing and the obstacle model are the core's
//! ([`super::Array`]), so that a record of this traffic replays to the same obstacles.
//!
//! Two shapes, by `[sonar] sequencing`:
//!
//! - **chained** (`commanded`, `constant_loop`): one task owns the bridge's port. Commanded,
//!   it writes [`CMD_TRIGGER`] every `cycle_ms` and reports the write, which starts the
//!   cycle; the trigger runs on its timer whether or not the bridge answers, so a silent or
//!   unplugged bridge still yields a frame per cycle, with every sensor turning stale and then
//!   missing. It asks for the status line ([`CMD_STATUS`]) on every open; the core checks it
//!   against the configuration.
//! - **free-running**: one task per sensor port (9600 8N1); the core closes a cycle every
//!   `cycle_ms`.
//!
//! Every port reopens through [`ReconnectingPort`]: backoff, vanished and re-pointed paths.

use std::time::Duration;

use tokio::sync::watch;
use tokio::task::JoinSet;
use umbra_msg::device_kind;

use crate::clock;

use super::bridge::{CMD_STATUS, CMD_TRIGGER};
use super::config::SonarConfig;
use super::maxbotix::BAUD as SERIAL_BAUD;
use super::SequencingMode;
use crate::device::{
    Backoff, DeviceRegistry, Inbox, PortEvent, PortLink, PortTraffic, ReconnectingPort,
};

/// How often counters are reported, device paths checked and silence looked for.
const HOUSEKEEPING: Duration = Duration::from_millis(250);

/// Starts the sonar ports' tasks, with their trackers from `registry`: the bridge alone when
/// chained, one per sensor with a port (in `sensors` order) when free-running. `config` is
/// validated: chained sensors have a `[sonar.bridge]`, free-running ones have none.
pub(crate) fn spawn(
    config: &SonarConfig,
    registry: &mut DeviceRegistry,
    traffic: Inbox<PortTraffic>,
    stop: &watch::Receiver<bool>,
    tasks: &mut JoinSet<()>,
) {
    let backoff = Backoff::new(
        Duration::from_secs_f64(config.reconnect_min_s),
        Duration::from_secs_f64(config.reconnect_max_s),
    );
    let stale_ns = u64::from(config.obstacle.stale_ms) * 1_000_000;
    // Chained: validation gives the chained modes a bridge, and only them.
    if let Some(bridge) = &config.bridge {
        let tracker = registry.tracker(&bridge.name, device_kind::SONAR_BRIDGE, &bridge.port);
        let port = ReconnectingPort::new(&bridge.port, bridge.baud, "sonar bridge", backoff);
        let link = PortLink::new(tracker, traffic, 0, stale_ns);
        tasks.spawn(run_chain(
            config.sequencing == SequencingMode::Commanded,
            Duration::from_millis(u64::from(config.cycle_ms)),
            port,
            link,
            stop.clone(),
        ));
        return;
    }
    for sensor in &config.sensors {
        let Some(path) = &sensor.port else {
            continue;
        };
        let tracker = registry.tracker(&sensor.name, device_kind::SONAR, path);
        let port = ReconnectingPort::new(path, SERIAL_BAUD, "sonar", backoff.clone());
        // A free-running sensor is the array's port of its id.
        let link = PortLink::new(tracker, traffic.clone(), sensor.id, stale_ns);
        tasks.spawn(run_serial_sensor(port, link, stop.clone()));
    }
}

/// The bridge task (chained modes). Runs until `stop` turns true.
async fn run_chain(
    commanded: bool,
    cycle: Duration,
    mut port: ReconnectingPort,
    mut link: PortLink,
    mut stop: watch::Receiver<bool>,
) {
    let mut trigger = clock::Ticker::new(cycle);
    let mut housekeeping = clock::Ticker::new(HOUSEKEEPING);
    let mut buf = [0u8; 1024];
    loop {
        tokio::select! {
            _ = stop.changed() => return,
            _ = trigger.tick(), if commanded => link.command(&mut port, CMD_TRIGGER).await,
            event = port.next(&mut buf, &mut link.tracker) => match event {
                PortEvent::Bytes { n, mono_ns } => link.received(&buf[..n], mono_ns),
                // What the firmware runs, checked when its status line comes back.
                PortEvent::Opened => link.command(&mut port, CMD_STATUS).await,
                PortEvent::Lost => link.lost(),
            },
            _ = housekeeping.tick() => link.housekeeping(Some(&mut port)),
        }
    }
}

/// One free-running sensor's port. Runs until `stop`.
async fn run_serial_sensor(
    mut port: ReconnectingPort,
    mut link: PortLink,
    mut stop: watch::Receiver<bool>,
) {
    let mut housekeeping = clock::Ticker::new(HOUSEKEEPING);
    let mut buf = [0u8; 256];
    loop {
        tokio::select! {
            _ = stop.changed() => return,
            event = port.next(&mut buf, &mut link.tracker) => match event {
                PortEvent::Bytes { n, mono_ns } => link.received(&buf[..n], mono_ns),
                PortEvent::Opened => {}
                PortEvent::Lost => link.lost(),
            },
            _ = housekeeping.tick() => link.housekeeping(Some(&mut port)),
        }
    }
}
