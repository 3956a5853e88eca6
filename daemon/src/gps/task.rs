//! The GPS device thread: owns the receiver's serial port (or a replayed log) on a thread of
//! its own, and is the fast path from a byte on the wire to a `gps` sample on the bus.
//!
//! It runs on the device-thread shell ([`crate::device::shell`]): a current-thread tokio
//! runtime of its own waits on the port (tokio-serial); when bytes come the same task steps the
//! thread's own [`Receiver`] on the read buffer, publishes every sample that completes on a
//! publisher of its own, notifies, and only then tells the core what happened
//! ([`PortTraffic`]: the bytes, the stream broken or ended, and each time it stepped the
//! receiver's deadline, [`PortInput::Due`]). The core steps an identical [`Receiver`] on exactly
//! that traffic, so it gets every fix (for fusion and navigation) and the record replays it,
//! without anything on the publishing path waiting for the core, allocating or formatting.
//! Between epochs, on any wake that publishes nothing, the next sample is loaned ahead
//! ([`crate::bus::TopicPublisher::prepare`]).
//!
//! In lockstep with a simulator the thread only relays the traffic: the core steps the
//! receiver on the simulator's time and publishes, as it does on a replay. The thread's own
//! timers (housekeeping, the reopening after backoff) then follow a clock of its own that the
//! core moves ([`crate::device::ThreadClock`]).
//!
//! The port is reopened with bounded backoff whenever it fails, hits EOF, its path disappears,
//! or its path starts leading to another tty (a USB receiver that came back under a new name
//! behind the same `/dev/serial/by-id/...` link). A port silent for longer than the gate's
//! staleness timeout shows `stale` on `devices`. A replayed log (`source = "replay:..."`) is fed
//! by the thread's [`Work`] on the log's own epoch times, through the same lane.

use std::path::Path;
use std::time::Duration;

use umbra_msg::{device_kind, device_state, BusConfig, GpsFix};

use super::config::{GpsSection, GpsSource};
use crate::bus::{OwnPublisher, PublishError};
use crate::clock;
use crate::device::{
    Backoff, DeviceRegistry, DeviceThread, Inbox, Io, Lane, PortInput, PortLink, PortTraffic,
    Publisher, Role, SerialPort, Shell, ThreadError, ThreadPort, Work,
};
use crate::gps::epoch::EpochAssembler;
use crate::gps::nmea::Decoder;
use crate::gps::Receiver;

/// Starts the receiver's thread, with its tracker from `registry`. With [`Role::Publish`] it
/// returns once the thread's publisher is up (or failed to come up).
pub(crate) fn spawn(
    config: &GpsSection,
    registry: &mut DeviceRegistry,
    traffic: Inbox<PortTraffic>,
    role: Role,
) -> Result<DeviceThread, ThreadError> {
    let (kind, path) = match config.source() {
        GpsSource::Replay(file) => (device_kind::GPS_REPLAY, file),
        GpsSource::Serial(dev) => (device_kind::GPS, dev),
    };
    let tracker = registry.tracker(&config.name, kind, &path);
    let config = config.clone();
    DeviceThread::spawn("gps", role.steps(), move || {
        let lane = match role {
            Role::Publish {
                bus,
                start_ns,
                refresh,
            } => Some(GpsLane::open(&config, &bus, start_ns, refresh)?),
            Role::Relay(_) => None,
        };
        let stale_ns = (config.gate.stale_timeout_s * 1e9) as u64;
        let mut link = PortLink::new(tracker, traffic, 0, stale_ns);
        let (serial, replay) = match config.source() {
            GpsSource::Serial(path) => {
                let backoff = Backoff::new(
                    Duration::from_secs_f64(config.reconnect_min_s),
                    Duration::from_secs_f64(config.reconnect_max_s),
                );
                let serial = SerialPort::new(&path, config.baud, "gps", backoff);
                (Some(serial), None)
            }
            GpsSource::Replay(file) => (None, Some(Replay::open(&config, &file, &mut link))),
        };
        let ports = vec![ThreadPort { link, serial }];
        Ok::<_, PublishError>(Shell::new(lane, ports, GpsWork { replay }))
    })
}

/// The receiver and its publisher, on the thread: everything between a read and the notify.
struct GpsLane {
    receiver: Receiver,
    out: OwnPublisher<GpsFix>,
}

impl GpsLane {
    /// Joins the bus as a node of its own and publishes the start sample, as the core's
    /// [`Receiver::start`] gives it.
    fn open(
        config: &GpsSection,
        bus: &BusConfig,
        start_ns: u64,
        refresh: Duration,
    ) -> Result<Self, PublishError> {
        let mut lane = Self {
            receiver: Receiver::new(config),
            out: OwnPublisher::open(bus, "umbrad-gps", refresh)?,
        };
        let start = lane.receiver.start(start_ns);
        lane.out.publish(start);
        Ok(lane)
    }
}

impl Lane for GpsLane {
    fn read(&mut self, _port: u8, bytes: &[u8], mono_ns: u64) -> bool {
        let Self { receiver, out } = self;
        let mut published = false;
        receiver.read(bytes, mono_ns, &mut |fix, _| {
            out.publish(fix);
            published = true;
        });
        published
    }

    fn input(&mut self, _port: u8, input: &PortInput) {
        let Self { receiver, out } = self;
        receiver.input(input, &mut |fix, _| out.publish(fix));
    }

    fn next_deadline_ns(&self) -> Option<u64> {
        self.receiver.next_deadline_ns()
    }

    fn out(&mut self) -> &mut dyn Publisher {
        &mut self.out
    }

    fn refresh_at_ns(&self) -> u64 {
        self.out.refresh_at_ns()
    }
}

/// The receiver's part of the thread: a replayed log's lines, when the source is one.
struct GpsWork {
    replay: Option<Replay>,
}

impl Work for GpsWork {
    type Lane = GpsLane;

    fn due(&mut self, _now_ns: u64, io: &mut Io<'_, GpsLane>) {
        if let Some(replay) = &mut self.replay {
            replay.feed(io);
        }
    }

    fn next_ns(&self) -> Option<u64> {
        self.replay.as_ref().and_then(Replay::next_ns)
    }
}

/// A replayed log, fed line by line on its own epochs' times.
struct Replay {
    log: Vec<u8>,
    /// Where each line (with its ending) starts and ends in `log`, without `#` comments.
    lines: Vec<(usize, usize)>,
    next_line: usize,
    feed_at_ns: u64,
    passes: u64,
    looped: bool,
    pacing: Pacing,
}

impl Replay {
    /// Reads `file`: an unreadable one is reported on the port's tracker and feeds nothing.
    fn open(config: &GpsSection, file: &Path, link: &mut PortLink) -> Self {
        let log = match std::fs::read(file) {
            Ok(bytes) => bytes,
            Err(e) => {
                let message = format!("read {}: {e}", file.display());
                tracing::error!(error = %message, "gps replay unavailable");
                let state = if e.kind() == std::io::ErrorKind::NotFound {
                    device_state::ABSENT
                } else {
                    device_state::ERROR
                };
                link.tracker.fail(state, &message, clock::now_ns());
                Vec::new()
            }
        };
        let lines = replay_lines(&log);
        if !log.is_empty() {
            link.tracker.set_state(device_state::OPEN, clock::now_ns());
            tracing::info!(file = %file.display(), lines = lines.len(), "gps replay");
        }
        Self {
            log,
            lines,
            next_line: 0,
            feed_at_ns: clock::now_ns(),
            passes: 0,
            looped: config.replay_loop,
            // The log is paced by its own epochs' times: the thread reads them with a decoder
            // of its own (the receiver's does the real decoding).
            pacing: Pacing {
                decoder: Decoder::new(),
                assembler: EpochAssembler::new(),
                pacer: ReplayPacer::new(config.replay_speed),
            },
        }
    }

    /// When the next line is due, while there is one.
    fn next_ns(&self) -> Option<u64> {
        (self.next_line < self.lines.len()).then_some(self.feed_at_ns)
    }

    /// Feeds every line that is due.
    fn feed(&mut self, io: &mut Io<'_, GpsLane>) {
        while self.next_line < self.lines.len() && clock::now_ns() >= self.feed_at_ns {
            let (start, end) = self.lines[self.next_line];
            let line = &self.log[start..end];
            io.received(0, line, clock::now_ns());
            self.feed_at_ns = clock::now_ns() + self.pacing.delay_after(line).as_nanos() as u64;
            self.next_line += 1;
            if self.next_line == self.lines.len() {
                self.passes += 1;
                io.forward(
                    0,
                    PortInput::Ended {
                        mono_ns: clock::now_ns(),
                    },
                );
                self.pacing.assembler.flush(&mut |_| {});
                if self.looped {
                    self.next_line = 0;
                    self.feed_at_ns =
                        clock::now_ns() + self.pacing.pacer.nominal().as_nanos() as u64;
                    tracing::debug!(passes = self.passes, "gps replay looping");
                } else {
                    tracing::info!("gps replay finished");
                }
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

/// Where the lines of a replay log start and end (with their line endings), without `#`
/// comment lines.
fn replay_lines(log: &[u8]) -> Vec<(usize, usize)> {
    let mut start = 0;
    let mut lines = Vec::new();
    for line in log.split_inclusive(|&b| b == b'\n') {
        if !line.starts_with(b"#") {
            lines.push((start, start + line.len()));
        }
        start += line.len();
    }
    lines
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
        let lines: Vec<&[u8]> = replay_lines(log)
            .into_iter()
            .map(|(start, end)| &log[start..end])
            .collect();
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
