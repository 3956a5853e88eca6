//! The GPS device task: owns the receiver's serial port (or a replayed log), decodes its bytes
//! into epochs, and tells the core about epochs, silence and the device's state.
//!
//! The port is reopened with bounded backoff whenever it fails, hits EOF, its path disappears,
//! or its path starts leading to another tty (a USB receiver that came back under a new name
//! behind the same `/dev/serial/by-id/...` link). Silence longer than the gate's staleness
//! timeout is reported to the core every second until epochs flow again, whatever the port's
//! state, so the published fix turns stale instead of silently ageing.

use std::path::{Path, PathBuf};
use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio::time::{sleep_until, Instant};
use umbra_msg::{device_state, mono_now_ns};

use crate::config::{GpsSection, GpsSource};
use crate::device::{Backoff, DeviceTracker, PortEvent, ReconnectingPort};
use crate::gps::epoch::{EpochAssembler, Fix};
use crate::gps::nmea::Decoder;
use crate::CoreEvent;

/// While silent, the stale fix is republished this often so that its age is visible.
const STALE_REPEAT: Duration = Duration::from_secs(1);
/// How often counters are reported and the device path is checked.
const HOUSEKEEPING: Duration = Duration::from_secs(1);

/// Runs until `stop` turns true.
pub(crate) async fn run(
    config: GpsSection,
    tracker: DeviceTracker,
    events: mpsc::UnboundedSender<CoreEvent>,
    stop: watch::Receiver<bool>,
) {
    let stale_timeout = Duration::from_secs_f64(config.gate.stale_timeout_s);
    let mut gps = Receiver {
        decoder: Decoder::new(),
        assembler: EpochAssembler::new(),
        tracker,
        events,
        stale_timeout,
        stale_at: Instant::now() + stale_timeout,
    };
    match config.source() {
        GpsSource::Serial(path) => gps.run_serial(&config, &path, stop).await,
        GpsSource::Replay(file) => gps.run_replay(&config, &file, stop).await,
    }
}

/// Decoding state and reporting shared by the serial and replay paths.
struct Receiver {
    decoder: Decoder,
    assembler: EpochAssembler,
    tracker: DeviceTracker,
    events: mpsc::UnboundedSender<CoreEvent>,
    stale_timeout: Duration,
    stale_at: Instant,
}

impl Receiver {
    /// Decodes bytes that arrived at `mono_ns`; returns the fixes completed by them.
    fn ingest(&mut self, bytes: &[u8], mono_ns: u64) -> usize {
        let mut epochs = 0;
        let assembler = &mut self.assembler;
        let events = &self.events;
        let mut emit = |fix: Fix| {
            epochs += 1;
            let _ = events.send(CoreEvent::GpsEpoch(fix));
        };
        self.decoder.push_sentences(bytes, |sentence| {
            assembler.push(sentence, mono_ns, &mut emit)
        });
        let stats = self.decoder.stats();
        let c = self.tracker.counters();
        c.bytes = stats.bytes;
        c.sentences_good = stats.sentences_good;
        c.checksum_failures = stats.checksum_failures;
        // The bus has no separate counter for lines over the length limit: they are malformed.
        c.malformed = stats.malformed + stats.overlong;
        c.ignored = stats.ignored;
        c.last_rx_mono_ns = mono_ns;
        if epochs > 0 {
            self.stale_at = Instant::now() + self.stale_timeout;
        }
        epochs
    }

    /// The staleness deadline passed: tell the core, and look again in a second.
    fn silent(&mut self) {
        let now_ns = mono_now_ns();
        let _ = self.events.send(CoreEvent::GpsSilent { now_ns });
        if self.tracker.state() == device_state::RECEIVING {
            self.tracker.set_state(device_state::STALE, now_ns);
        }
        self.stale_at = Instant::now() + STALE_REPEAT;
    }

    async fn run_serial(
        &mut self,
        config: &GpsSection,
        path: &Path,
        mut stop: watch::Receiver<bool>,
    ) {
        let backoff = Backoff::new(
            Duration::from_secs_f64(config.reconnect_min_s),
            Duration::from_secs_f64(config.reconnect_max_s),
        );
        let mut port = ReconnectingPort::new(path, config.baud, "gps", backoff);
        let mut housekeeping = tokio::time::interval(HOUSEKEEPING);
        let mut buf = [0u8; 1024];
        loop {
            tokio::select! {
                _ = stop.changed() => return,
                event = port.next(&mut buf, &mut self.tracker) => match event {
                    PortEvent::Bytes { n, mono_ns } => {
                        self.ingest(&buf[..n], mono_ns);
                        // After ingesting, so that the report carries these bytes.
                        self.tracker.set_state(device_state::RECEIVING, mono_ns);
                        self.tracker.report_if_due(mono_ns);
                    }
                    PortEvent::Opened => {}
                    // Whatever half-sentence was in flight belongs to a stream that no longer
                    // exists.
                    PortEvent::Lost => self.decoder.reset(),
                },
                _ = sleep_until(self.stale_at) => self.silent(),
                _ = housekeeping.tick() => {
                    if port.check_path(&mut self.tracker) {
                        self.decoder.reset();
                    }
                    self.tracker.report_if_due(mono_now_ns());
                }
            }
        }
    }

    async fn run_replay(
        &mut self,
        config: &GpsSection,
        file: &PathBuf,
        mut stop: watch::Receiver<bool>,
    ) {
        let log = match tokio::fs::read(file).await {
            Ok(bytes) => bytes,
            Err(e) => {
                let message = format!("read {}: {e}", file.display());
                tracing::error!(error = %message, "gps replay unavailable");
                let state = if e.kind() == std::io::ErrorKind::NotFound {
                    device_state::ABSENT
                } else {
                    device_state::ERROR
                };
                self.tracker.fail(state, &message, mono_now_ns());
                Vec::new()
            }
        };
        let lines = replay_lines(&log);
        if !log.is_empty() {
            self.tracker.set_state(device_state::OPEN, mono_now_ns());
            tracing::info!(file = %file.display(), lines = lines.len(), "gps replay");
        }
        let pacer = ReplayPacer::new(config.replay_speed);
        let mut next_line = 0usize;
        let mut feed_at = Instant::now();
        let mut housekeeping = tokio::time::interval(HOUSEKEEPING);
        let mut passes = 0u64;
        loop {
            let more = next_line < lines.len();
            tokio::select! {
                _ = stop.changed() => return,
                _ = sleep_until(feed_at), if more => {
                    let now_ns = mono_now_ns();
                    let before = self.last_time_of_day();
                    let epochs = self.ingest(lines[next_line], now_ns);
                    self.tracker.set_state(device_state::RECEIVING, now_ns);
                    next_line += 1;
                    let delay = if epochs > 0 { pacer.delay(before, self.last_time_of_day()) } else { Duration::ZERO };
                    feed_at = Instant::now() + delay;
                    if next_line == lines.len() {
                        passes += 1;
                        self.assembler.flush(&mut |fix| {
                            let _ = self.events.send(CoreEvent::GpsEpoch(fix));
                        });
                        if config.replay_loop {
                            next_line = 0;
                            feed_at = Instant::now() + pacer.nominal();
                            tracing::debug!(passes, "gps replay looping");
                        } else {
                            tracing::info!("gps replay finished");
                        }
                    }
                    self.tracker.report_if_due(now_ns);
                }
                _ = sleep_until(self.stale_at) => self.silent(),
                _ = housekeeping.tick() => self.tracker.report_if_due(mono_now_ns()),
            }
        }
    }

    fn last_time_of_day(&self) -> Option<u32> {
        self.assembler.last_time_of_day_ms()
    }
}

/// The lines of a replay log with their line endings, without `#` comment lines.
fn replay_lines(log: &[u8]) -> Vec<&[u8]> {
    log.split_inclusive(|&b| b == b'\n')
        .filter(|line| !line.starts_with(b"#"))
        .collect()
}

/// Paces a replay by the epochs' own UTC times.
struct ReplayPacer {
    speed: f64,
}

impl ReplayPacer {
    fn new(speed: f64) -> Self {
        Self { speed }
    }

    /// One second of log time at the replay speed: the step when the log gives no usable times.
    fn nominal(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.speed)
    }

    /// The wait after an epoch at time of day `now_ms` that followed one at `before_ms`.
    /// Backward steps (midnight, a log that loops) and gaps over 10 s become one nominal step.
    fn delay(&self, before_ms: Option<u32>, now_ms: Option<u32>) -> Duration {
        match (before_ms, now_ms) {
            (Some(b), Some(n)) if n > b && n - b <= 10_000 => {
                Duration::from_secs_f64((n - b) as f64 / 1000.0 / self.speed)
            }
            (Some(b), Some(n)) if n == b => Duration::ZERO,
            _ => self.nominal(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replay_lines_drop_comments_and_keep_endings() {
        let log = b"# header\n$GPGGA,1*00\r\n# note\n$GPRMC,2*00\r\n$GPGSA";
        let lines = replay_lines(log);
        assert_eq!(
            lines,
            vec![
                &b"$GPGGA,1*00\r\n"[..],
                &b"$GPRMC,2*00\r\n"[..],
                &b"$GPGSA"[..]
            ]
        );
    }

    #[test]
    fn pacer_follows_log_time_and_bounds_jumps() {
        let p = ReplayPacer::new(2.0);
        assert_eq!(p.delay(Some(1000), Some(2000)), Duration::from_millis(500));
        assert_eq!(p.delay(Some(1000), Some(1000)), Duration::ZERO);
        // Backwards (loop or midnight) and long gaps: one nominal second at 2x.
        assert_eq!(p.delay(Some(5000), Some(1000)), Duration::from_millis(500));
        assert_eq!(p.delay(Some(0), Some(60_000)), Duration::from_millis(500));
        assert_eq!(p.delay(None, Some(1000)), Duration::from_millis(500));
    }
}
