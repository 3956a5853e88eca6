//! The GPS device task: owns the receiver's serial port (or a replayed log) and tells the
//! core what happened on it ([`PortTraffic`]: bytes read, the stream broken or ended) and how
//! the device is ([`DeviceTracker`]). Decoding is the core's ([`super::Receiver`]), so that a
//! record of this traffic replays to the same fixes.
//!
//! The port is reopened with bounded backoff whenever it fails, hits EOF, its path disappears,
//! or its path starts leading to another tty (a USB receiver that came back under a new name
//! behind the same `/dev/serial/by-id/...` link). A port silent for longer than the gate's
//! staleness timeout shows `stale` on `devices`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::clock;
use tokio::sync::watch;
use tokio::task::JoinSet;
use umbra_msg::{device_kind, device_state};

use super::config::{GpsSection, GpsSource};
use crate::device::{
    Backoff, DeviceRegistry, DeviceTracker, Inbox, PortEvent, PortInput, PortLink, PortTraffic,
    ReconnectingPort,
};
use crate::gps::epoch::EpochAssembler;
use crate::gps::nmea::Decoder;

/// How often counters are reported, the device path is checked and silence looked for.
const HOUSEKEEPING: Duration = Duration::from_millis(250);

/// Starts the receiver's task, with its tracker from `registry`.
pub(crate) fn spawn(
    config: &GpsSection,
    registry: &mut DeviceRegistry,
    traffic: Inbox<PortTraffic>,
    stop: &watch::Receiver<bool>,
    tasks: &mut JoinSet<()>,
) {
    let (kind, path) = match config.source() {
        GpsSource::Replay(file) => (device_kind::GPS_REPLAY, file),
        GpsSource::Serial(dev) => (device_kind::GPS, dev),
    };
    let tracker = registry.tracker(&config.name, kind, &path);
    tasks.spawn(run(config.clone(), tracker, traffic, stop.clone()));
}

/// Runs until `stop` turns true.
async fn run(
    config: GpsSection,
    tracker: DeviceTracker,
    traffic: Inbox<PortTraffic>,
    stop: watch::Receiver<bool>,
) {
    let stale_ns = (config.gate.stale_timeout_s * 1e9) as u64;
    let mut gps = Port(PortLink::new(tracker, traffic, 0, stale_ns));
    match config.source() {
        GpsSource::Serial(path) => gps.run_serial(&config, &path, stop).await,
        GpsSource::Replay(file) => gps.run_replay(&config, &file, stop).await,
    }
}

/// The receiver's port (the GPS is port 0 of its domain).
struct Port(PortLink);

impl Port {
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
        let mut housekeeping = clock::Ticker::new(HOUSEKEEPING);
        let mut buf = [0u8; 1024];
        loop {
            tokio::select! {
                _ = stop.changed() => return,
                event = port.next(&mut buf, &mut self.0.tracker) => match event {
                    PortEvent::Bytes { n, mono_ns } => self.0.received(&buf[..n], mono_ns),
                    PortEvent::Opened => {}
                    PortEvent::Lost => self.0.lost(),
                },
                _ = housekeeping.tick() => self.0.housekeeping(Some(&mut port)),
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
                self.0.tracker.fail(state, &message, clock::now_ns());
                Vec::new()
            }
        };
        let lines = replay_lines(&log);
        if !log.is_empty() {
            self.0
                .tracker
                .set_state(device_state::OPEN, clock::now_ns());
            tracing::info!(file = %file.display(), lines = lines.len(), "gps replay");
        }
        // The log is paced by its own epochs' times: this task reads them with a decoder of
        // its own (the core's does the real decoding).
        let mut pacing = Pacing {
            decoder: Decoder::new(),
            assembler: EpochAssembler::new(),
            pacer: ReplayPacer::new(config.replay_speed),
        };
        let mut next_line = 0usize;
        let mut feed_at_ns = clock::now_ns();
        let mut housekeeping = clock::Ticker::new(HOUSEKEEPING);
        let mut passes = 0u64;
        loop {
            let more = next_line < lines.len();
            tokio::select! {
                _ = stop.changed() => return,
                _ = clock::sleep_until(feed_at_ns), if more => {
                    let now_ns = clock::now_ns();
                    self.0.received(lines[next_line], now_ns);
                    feed_at_ns = clock::now_ns() + pacing.delay_after(lines[next_line]).as_nanos() as u64;
                    next_line += 1;
                    if next_line == lines.len() {
                        passes += 1;
                        self.0.send(PortInput::Ended { mono_ns: clock::now_ns() });
                        pacing.assembler.flush(&mut |_| {});
                        if config.replay_loop {
                            next_line = 0;
                            feed_at_ns = clock::now_ns() + pacing.pacer.nominal().as_nanos() as u64;
                            tracing::debug!(passes, "gps replay looping");
                        } else {
                            tracing::info!("gps replay finished");
                        }
                    }
                }
                _ = housekeeping.tick() => self.0.housekeeping(None),
            }
        }
    }
}

/// The replay's own view of the log's epochs, for pacing.
struct Pacing {
    decoder: Decoder,
    assembler: EpochAssembler,
    pacer: ReplayPacer,
}

impl Pacing {
    /// How long to wait after feeding `line`: the log time between the epoch it completed and
    /// the one before; nothing when it completed none.
    fn delay_after(&mut self, line: &[u8]) -> Duration {
        let before = self.assembler.last_time_of_day_ms();
        let mut epochs = 0;
        let assembler = &mut self.assembler;
        self.decoder
            .push_sentences(line, |s| assembler.push(s, 0, &mut |_| epochs += 1));
        if epochs == 0 {
            return Duration::ZERO;
        }
        self.pacer
            .delay(before, self.assembler.last_time_of_day_ms())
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
