//! The GPS device thread: owns the receiver's serial port (or a replayed log) on a thread of
//! its own, and is the fast path from a byte on the wire to a `gps` sample on the bus.
//!
//! It blocks in `ppoll` on the port ([`BlockingPort`]); when bytes come it steps its own
//! [`Receiver`] on the read buffer, publishes every sample that completes on a publisher of its
//! own, notifies, and only then tells the core what happened ([`PortTraffic`]: the bytes, the
//! stream broken or ended, and each time it stepped the receiver's deadline,
//! [`PortInput::Due`]). The core steps an identical [`Receiver`] on exactly that traffic, so it
//! gets every fix (for fusion and navigation) and the record replays it, without anything on
//! the publishing path waiting for the core, allocating or formatting. Between epochs, on any
//! wake that publishes nothing, the next sample is loaned ahead ([`crate::bus::TopicPublisher::prepare`]).
//!
//! In lockstep with a simulator the thread only relays the traffic: the core steps the
//! receiver on the simulator's time and publishes, as it does on a replay. The thread's own
//! timers (housekeeping, the reopening after backoff) then follow a clock of its own that the
//! core moves ([`crate::device::ThreadClock`]).
//!
//! The port is reopened with bounded backoff whenever it fails, hits EOF, its path disappears,
//! or its path starts leading to another tty (a USB receiver that came back under a new name
//! behind the same `/dev/serial/by-id/...` link). A port silent for longer than the gate's
//! staleness timeout shows `stale` on `devices`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use umbra_msg::{device_kind, device_state, BusConfig, GpsFix};

use super::config::{GpsSection, GpsSource};
use crate::bus::{OwnPublisher, PublishError, Role};
use crate::clock;
use crate::device::{
    Backoff, BlockingPort, DeviceRegistry, DeviceThread, Inbox, PortEvent, PortInput, PortLink,
    PortTraffic, Wait, Wake,
};
use crate::gps::epoch::EpochAssembler;
use crate::gps::nmea::Decoder;
use crate::gps::Receiver;

/// How often counters are reported, the device path is checked and silence looked for.
const HOUSEKEEPING: Duration = Duration::from_millis(250);

/// Starts the receiver's thread, with its tracker from `registry`. With [`Role::Publish`] it
/// returns once the thread's publisher is up (or failed to come up).
pub(crate) fn spawn(
    config: &GpsSection,
    registry: &mut DeviceRegistry,
    traffic: Inbox<PortTraffic>,
    role: Role,
) -> Result<DeviceThread, PublishError> {
    let (kind, path) = match config.source() {
        GpsSource::Replay(file) => (device_kind::GPS_REPLAY, file),
        GpsSource::Serial(dev) => (device_kind::GPS, dev),
    };
    let tracker = registry.tracker(&config.name, kind, &path);
    let config = config.clone();
    let lane_config = config.clone();
    DeviceThread::spawn(
        "gps",
        role.steps(),
        move || match role {
            Role::Publish {
                bus,
                start_ns,
                refresh,
            } => Lane::open(&lane_config, &bus, start_ns, refresh).map(Some),
            Role::Relay(_) => Ok(None),
        },
        move |lane, stop| {
            let stale_ns = (config.gate.stale_timeout_s * 1e9) as u64;
            let mut thread = Thread {
                lane,
                link: PortLink::new(tracker, traffic, 0, stale_ns),
                stop,
                housekeeping_at_ns: 0,
            };
            match config.source() {
                GpsSource::Serial(path) => thread.run_serial(&config, &path),
                GpsSource::Replay(file) => thread.run_replay(&config, &file),
            }
        },
    )
}

/// The receiver and its publisher, on the thread: everything between a read and the notify.
struct Lane {
    receiver: Receiver,
    out: OwnPublisher<GpsFix>,
}

impl Lane {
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

    /// Bytes read at `mono_ns`: whatever they complete goes out now. True if anything did.
    fn read(&mut self, bytes: &[u8], mono_ns: u64) -> bool {
        let Self { receiver, out } = self;
        let mut published = false;
        receiver.read(bytes, mono_ns, &mut |fix, _| {
            out.publish(fix);
            published = true;
        });
        published
    }

    /// Any other input of the port.
    fn input(&mut self, input: &PortInput) {
        let Self { receiver, out } = self;
        receiver.input(input, &mut |fix, _| out.publish(fix));
    }
}

/// The thread's state: the lane (when it publishes), the port's link to the core.
struct Thread<'a> {
    lane: Option<Lane>,
    link: PortLink,
    stop: &'a Wake,
    housekeeping_at_ns: u64,
}

impl Thread<'_> {
    /// Steps `input` on the lane, then tells the core.
    fn forward(&mut self, input: PortInput) {
        if let Some(lane) = &mut self.lane {
            lane.input(&input);
        }
        self.link.send(input);
    }

    /// Bytes read at `mono_ns`: published first, then to the core.
    fn received(&mut self, bytes: &[u8], mono_ns: u64) {
        let published = self
            .lane
            .as_mut()
            .is_some_and(|lane| lane.read(bytes, mono_ns));
        self.link.received(bytes, mono_ns);
        if !published {
            self.idle(mono_ns);
        }
    }

    /// The receiver's deadline, when it has passed: the stale fix or the quiet line.
    fn due(&mut self, now_ns: u64) {
        let due = self
            .lane
            .as_ref()
            .and_then(|lane| lane.receiver.next_deadline_ns())
            .is_some_and(|due| due <= now_ns);
        if due {
            self.forward(PortInput::Due { mono_ns: now_ns });
        }
    }

    fn idle(&mut self, now_ns: u64) {
        if let Some(lane) = &mut self.lane {
            lane.out.idle(now_ns);
        }
    }

    fn refresh(&mut self, now_ns: u64) {
        if let Some(lane) = &mut self.lane {
            lane.out.refresh(now_ns);
        }
    }

    /// When the thread must next wake with nothing read: the receiver's deadline, the next
    /// housekeeping, the next connection refresh.
    fn wake_at_ns(&self) -> u64 {
        let lane = self.lane.as_ref();
        let receiver = lane.and_then(|l| l.receiver.next_deadline_ns());
        let refresh = lane.map(|l| l.out.refresh_at_ns());
        [Some(self.housekeeping_at_ns), receiver, refresh]
            .into_iter()
            .flatten()
            .min()
            .unwrap_or(self.housekeeping_at_ns)
    }

    /// Housekeeping, when it is due: the port's path (a changed one breaks the stream), its
    /// silence, a counter report.
    fn housekeeping(&mut self, now_ns: u64, port: Option<&mut BlockingPort>) {
        if now_ns < self.housekeeping_at_ns {
            return;
        }
        self.housekeeping_at_ns = now_ns + HOUSEKEEPING.as_nanos() as u64;
        if port.is_some_and(|port| port.check_path(&mut self.link.tracker)) {
            self.forward(PortInput::Broken { mono_ns: now_ns });
        }
        self.link.housekeeping();
        self.idle(now_ns);
    }

    fn run_serial(&mut self, config: &GpsSection, path: &Path) {
        let backoff = Backoff::new(
            Duration::from_secs_f64(config.reconnect_min_s),
            Duration::from_secs_f64(config.reconnect_max_s),
        );
        let mut port = BlockingPort::new(path, config.baud, "gps", backoff);
        let mut buf = [0u8; 1024];
        loop {
            let now_ns = clock::now_ns();
            self.due(now_ns);
            self.refresh(now_ns);
            self.housekeeping(now_ns, Some(&mut port));
            let wake_at = self.wake_at_ns();
            match port.wait(&mut buf, wake_at, self.stop, &mut self.link.tracker) {
                Wait::Stop => return,
                Wait::Timeout | Wait::Port(PortEvent::Opened) => {}
                Wait::Port(PortEvent::Bytes { n, mono_ns }) => self.received(&buf[..n], mono_ns),
                Wait::Port(PortEvent::Lost) => self.forward(PortInput::Broken {
                    mono_ns: clock::now_ns(),
                }),
            }
        }
    }

    fn run_replay(&mut self, config: &GpsSection, file: &PathBuf) {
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
                self.link.tracker.fail(state, &message, clock::now_ns());
                Vec::new()
            }
        };
        let lines = replay_lines(&log);
        if !log.is_empty() {
            self.link
                .tracker
                .set_state(device_state::OPEN, clock::now_ns());
            tracing::info!(file = %file.display(), lines = lines.len(), "gps replay");
        }
        // The log is paced by its own epochs' times: this thread reads them with a decoder of
        // its own (the receiver's does the real decoding).
        let mut pacing = Pacing {
            decoder: Decoder::new(),
            assembler: EpochAssembler::new(),
            pacer: ReplayPacer::new(config.replay_speed),
        };
        let mut next_line = 0usize;
        let mut feed_at_ns = clock::now_ns();
        let mut passes = 0u64;
        loop {
            let now_ns = clock::now_ns();
            self.due(now_ns);
            self.refresh(now_ns);
            self.housekeeping(now_ns, None);
            let more = next_line < lines.len();
            if more && now_ns >= feed_at_ns {
                self.received(lines[next_line], now_ns);
                feed_at_ns =
                    clock::now_ns() + pacing.delay_after(lines[next_line]).as_nanos() as u64;
                next_line += 1;
                if next_line == lines.len() {
                    passes += 1;
                    self.forward(PortInput::Ended {
                        mono_ns: clock::now_ns(),
                    });
                    pacing.assembler.flush(&mut |_| {});
                    if config.replay_loop {
                        next_line = 0;
                        feed_at_ns = clock::now_ns() + pacing.pacer.nominal().as_nanos() as u64;
                        tracing::debug!(passes, "gps replay looping");
                    } else {
                        tracing::info!("gps replay finished");
                    }
                }
                continue;
            }
            let mut wake_at = self.wake_at_ns();
            if next_line < lines.len() {
                wake_at = wake_at.min(feed_at_ns);
            }
            if !self.stop.sleep_until(wake_at) {
                return;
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
