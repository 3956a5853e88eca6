//! The sonar device tasks: own the sonar serial ports, decode their bytes into readings,
//! sequence the readings into cycles, turn each cycle into an
//! [`ObstacleFrame`](super::ObstacleFrame) and send it to the core; report every port's state
//! on `devices`.
//!
//! Two shapes, by `[sonar] sequencing`:
//!
//! - **chained** (`commanded`, `constant_loop`): one task owns the bridge's port, its
//!   [`BridgeDecoder`], the [`Sequencer`] and the [`ObstacleModel`]. Commanded, it writes
//!   [`CMD_TRIGGER`] every `cycle_ms` and starts the cycle; the trigger runs on its timer
//!   whether or not the bridge answers, so a silent or unplugged bridge still yields a frame
//!   per cycle, with every sensor turning stale and then missing. It asks for the status line
//!   ([`CMD_STATUS`]) on every open and checks it against the configuration.
//! - **free-running**: one task per sensor port ([`SerialDecoder`], 9600 8N1) sends readings
//!   over a channel to one array task that owns the sequencer and the model and closes a cycle
//!   every `cycle_ms`.
//!
//! Every port reopens through [`ReconnectingPort`]: backoff, vanished and re-pointed paths.

use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio::task::JoinSet;
use tokio::time::{sleep_until, Instant};
use umbra_msg::{device_state, mono_now_ns};

use super::bridge::{check_status, BridgeStats, CMD_STATUS, CMD_TRIGGER};
use super::config::SonarConfig;
use super::maxbotix::{SerialStats, BAUD as SERIAL_BAUD};
use super::{
    BridgeDecoder, BridgeMessage, Cycle, ObstacleModel, Reading, Sequencer, SequencingMode,
    SerialDecoder,
};
use crate::device::{Backoff, DeviceTracker, PortEvent, ReconnectingPort};
use crate::CoreEvent;

/// How often counters are reported, device paths checked and silence looked for.
const HOUSEKEEPING: Duration = Duration::from_millis(250);

/// The trackers the core made for the sonar devices, in configuration order: the bridge
/// alone when chained, one per sensor (in `sensors` order) when free-running.
pub(crate) fn spawn(
    config: &SonarConfig,
    trackers: Vec<DeviceTracker>,
    events: &mpsc::UnboundedSender<CoreEvent>,
    stop: &watch::Receiver<bool>,
    tasks: &mut JoinSet<()>,
) {
    let specs = match config.sensor_specs() {
        Ok(specs) => specs,
        // Validation ran before the daemon started; a config built by code may skip it.
        Err((key, message)) => {
            tracing::error!(key = %format!("sonar.{key}"), %message, "sonar not started");
            return;
        }
    };
    let array = Array {
        sequencer: Sequencer::new(config.sequencing, specs.len(), config.cycle_ms),
        model: ObstacleModel::new(&specs, &config.obstacle),
        events: events.clone(),
    };
    let backoff = Backoff::new(
        Duration::from_secs_f64(config.reconnect_min_s),
        Duration::from_secs_f64(config.reconnect_max_s),
    );
    let stale_ns = u64::from(config.obstacle.stale_ms) * 1_000_000;
    if config.sequencing.is_chained() {
        let (Some(bridge), Some(tracker)) = (&config.bridge, trackers.into_iter().next()) else {
            tracing::error!("chained sonars without a bridge: not started");
            return;
        };
        let port = ReconnectingPort::new(&bridge.port, bridge.baud, "sonar bridge", backoff);
        tasks.spawn(run_chain(
            ChainSettings {
                mode: config.sequencing,
                sensor_count: specs.len(),
                cycle: Duration::from_millis(u64::from(config.cycle_ms)),
                stale_ns,
            },
            port,
            tracker,
            BridgeDecoder::new(config.chain_models()),
            array,
            stop.clone(),
        ));
        return;
    }
    let (readings_tx, readings) = mpsc::unbounded_channel();
    for (sensor, tracker) in config.sensors.iter().zip(trackers) {
        let (Some(path), Some(model)) = (&sensor.port, config.model(&sensor.model)) else {
            continue;
        };
        let Ok(decoder) = SerialDecoder::new(sensor.id, model) else {
            tracing::error!(sensor = %sensor.name, "model has no serial output: not started");
            continue;
        };
        let port = ReconnectingPort::new(path, SERIAL_BAUD, "sonar", backoff.clone());
        tasks.spawn(run_serial_sensor(
            port,
            tracker,
            decoder,
            stale_ns,
            readings_tx.clone(),
            stop.clone(),
        ));
    }
    drop(readings_tx);
    tasks.spawn(run_free_array(array, readings, stop.clone()));
}

/// The sequencer and the obstacle model of the array, and where frames go.
struct Array {
    sequencer: Sequencer,
    model: ObstacleModel,
    events: mpsc::UnboundedSender<CoreEvent>,
}

impl Array {
    fn emit(model: &mut ObstacleModel, events: &mpsc::UnboundedSender<CoreEvent>, cycle: &Cycle) {
        let frame = model.update(cycle);
        // The core only goes away at shutdown, when losing a frame does not matter.
        let _ = events.send(CoreEvent::Obstacles(frame));
    }

    fn reading(&mut self, r: &Reading) {
        let (model, events) = (&mut self.model, &self.events);
        self.sequencer
            .reading(r, |cycle| Self::emit(model, events, cycle));
    }

    fn cycle_start(&mut self, cycle: u32, mono_ns: u64) {
        let (model, events) = (&mut self.model, &self.events);
        self.sequencer
            .cycle_start(cycle, mono_ns, |c| Self::emit(model, events, c));
    }

    fn trigger(&mut self, now_ns: u64) {
        let (model, events) = (&mut self.model, &self.events);
        self.sequencer
            .trigger(now_ns, |c| Self::emit(model, events, c));
    }

    fn poll(&mut self, now_ns: u64) {
        let (model, events) = (&mut self.model, &self.events);
        self.sequencer
            .poll(now_ns, |c| Self::emit(model, events, c));
    }

    /// When the sequencer next has something to close, as a tokio instant.
    fn deadline(&self) -> Option<Instant> {
        let due_ns = self.sequencer.next_deadline_ns()?;
        let wait_ns = due_ns.saturating_sub(mono_now_ns());
        Some(Instant::now() + Duration::from_nanos(wait_ns))
    }
}

/// Sleeps until `at`, or forever when `None`.
async fn sleep_until_opt(at: Option<Instant>) {
    match at {
        Some(at) => sleep_until(at).await,
        None => std::future::pending().await,
    }
}

/// A port that delivered nothing for `stale_ns` is reported stale (the sensors' own
/// staleness is the obstacle model's business).
fn mark_silence(tracker: &mut DeviceTracker, stale_ns: u64, now_ns: u64) {
    let last = tracker.entry().last_rx_mono_ns;
    if tracker.state() == device_state::RECEIVING && now_ns.saturating_sub(last) > stale_ns {
        tracker.set_state(device_state::STALE, now_ns);
    }
}

fn serial_counters(tracker: &mut DeviceTracker, stats: SerialStats) {
    let c = tracker.counters();
    c.bytes = stats.bytes;
    c.sentences_good = stats.readings_good;
    // The bus has one counter for every reading that did not decode.
    c.malformed = stats.malformed + stats.out_of_range + stats.noise;
}

fn bridge_counters(tracker: &mut DeviceTracker, stats: BridgeStats) {
    let c = tracker.counters();
    c.bytes = stats.bytes;
    // Every line that passed framing, checksum and parsing.
    c.sentences_good =
        stats.readings_good + stats.no_pulse + stats.cycle_starts + stats.status_lines;
    c.checksum_failures = stats.checksum_failures;
    c.malformed = stats.malformed + stats.overlong + stats.out_of_range + stats.noise;
    // Valid lines about sensors that are not configured.
    c.ignored = stats.unknown_sensor;
}

/// How the chain is run.
struct ChainSettings {
    mode: SequencingMode,
    sensor_count: usize,
    cycle: Duration,
    stale_ns: u64,
}

/// The bridge task (chained modes). Runs until `stop` turns true.
async fn run_chain(
    settings: ChainSettings,
    mut port: ReconnectingPort,
    mut tracker: DeviceTracker,
    mut decoder: BridgeDecoder,
    mut array: Array,
    mut stop: watch::Receiver<bool>,
) {
    let commanded = settings.mode == SequencingMode::Commanded;
    let mut trigger = tokio::time::interval(settings.cycle);
    trigger.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut housekeeping = tokio::time::interval(HOUSEKEEPING);
    let mut buf = [0u8; 1024];
    loop {
        // Commanded, the trigger timer closes every cycle (complete or not); the sequencer's
        // own deadline (the same instant) would only race it and call the cycle an overrun.
        let deadline = if commanded { None } else { array.deadline() };
        tokio::select! {
            _ = stop.changed() => return,
            _ = trigger.tick(), if commanded => {
                port.write(&[CMD_TRIGGER], &mut tracker).await;
                array.trigger(mono_now_ns());
            }
            _ = sleep_until_opt(deadline) => array.poll(mono_now_ns()),
            event = port.next(&mut buf, &mut tracker) => match event {
                PortEvent::Bytes { n, mono_ns } => {
                    decoder.push(&buf[..n], mono_ns, |message| match message {
                        Ok(BridgeMessage::Reading(r)) => array.reading(&r),
                        Ok(BridgeMessage::CycleStart { cycle, mono_ns }) => {
                            array.cycle_start(cycle, mono_ns);
                        }
                        Ok(BridgeMessage::Status { version, mode, sensors, mono_ns }) => {
                            let status = check_status(
                                version,
                                mode,
                                sensors,
                                settings.mode,
                                settings.sensor_count,
                            );
                            match status {
                                Ok(()) => tracing::info!(version, sensors, "sonar bridge agrees"),
                                Err(mismatch) => {
                                    let message =
                                        format!("{}: {mismatch}", port.path().display());
                                    tracing::error!(error = %message, "sonar bridge misconfigured");
                                    let state = tracker.state();
                                    tracker.fail(state, &message, mono_ns);
                                }
                            }
                        }
                        Err(e) => tracing::debug!(error = %e, "sonar bridge line dropped"),
                    });
                    bridge_counters(&mut tracker, decoder.stats());
                    tracker.set_state(device_state::RECEIVING, mono_ns);
                    tracker.report_if_due(mono_ns);
                }
                PortEvent::Opened => {
                    // What the firmware runs, checked when its status line comes back.
                    port.write(&[CMD_STATUS], &mut tracker).await;
                }
                PortEvent::Lost => decoder.reset(),
            },
            _ = housekeeping.tick() => {
                let now_ns = mono_now_ns();
                if port.check_path(&mut tracker) {
                    decoder.reset();
                }
                mark_silence(&mut tracker, settings.stale_ns, now_ns);
                tracker.report_if_due(now_ns);
            }
        }
    }
}

/// One free-running sensor's port: readings go to the array task. Runs until `stop`.
async fn run_serial_sensor(
    mut port: ReconnectingPort,
    mut tracker: DeviceTracker,
    mut decoder: SerialDecoder,
    stale_ns: u64,
    readings: mpsc::UnboundedSender<Reading>,
    mut stop: watch::Receiver<bool>,
) {
    let mut housekeeping = tokio::time::interval(HOUSEKEEPING);
    let mut buf = [0u8; 256];
    loop {
        tokio::select! {
            _ = stop.changed() => return,
            event = port.next(&mut buf, &mut tracker) => match event {
                PortEvent::Bytes { n, mono_ns } => {
                    let sensor = decoder.sensor();
                    decoder.push(&buf[..n], mono_ns, |reading| match reading {
                        Ok(r) => {
                            let _ = readings.send(r);
                        }
                        Err(e) => tracing::debug!(sensor, error = %e, "sonar reading dropped"),
                    });
                    serial_counters(&mut tracker, decoder.stats());
                    tracker.set_state(device_state::RECEIVING, mono_ns);
                    tracker.report_if_due(mono_ns);
                }
                PortEvent::Opened => {}
                PortEvent::Lost => decoder.reset(),
            },
            _ = housekeeping.tick() => {
                let now_ns = mono_now_ns();
                if port.check_path(&mut tracker) {
                    decoder.reset();
                }
                mark_silence(&mut tracker, stale_ns, now_ns);
                tracker.report_if_due(now_ns);
            }
        }
    }
}

/// The free-running array: collects every sensor's readings and closes a cycle every
/// `cycle_ms`. Runs until `stop` (or until every sensor task ended).
async fn run_free_array(
    mut array: Array,
    mut readings: mpsc::UnboundedReceiver<Reading>,
    mut stop: watch::Receiver<bool>,
) {
    // The first poll starts the cycle timer.
    array.poll(mono_now_ns());
    loop {
        let deadline = array.deadline();
        tokio::select! {
            _ = stop.changed() => return,
            reading = readings.recv() => match reading {
                Some(r) => array.reading(&r),
                None => return,
            },
            _ = sleep_until_opt(deadline) => array.poll(mono_now_ns()),
        }
    }
}
