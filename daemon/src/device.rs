//! Serial devices: opening a port exclusively, telling when its path has gone or now names
//! another tty, reconnect backoff, and the device's status as the `devices` topic shows it.
//!
//! A device thread owns one [`DeviceTracker`] per port and reports through it
//! ([`DeviceReport`]s into an [`Inbox`]); the core republishes the reports. Each domain makes its trackers from the
//! [`DeviceRegistry`], which hands out the places in the `devices` topic. In lockstep with a
//! simulator each device thread reads a clock of its own ([`ThreadClock`]), which the core
//! moves. Nothing here decodes bytes.

use std::io;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crate::clock;
use serde::{Deserialize, Serialize};
use serialport::{DataBits, FlowControl, Parity, StopBits, TTYPort};
use umbra_msg::{device_state, fixed_str, low_latency, set_fixed_str, DeviceEntry};

/// Counter-only reports are sent at most this often; state changes go out at once.
const REPORT_INTERVAL_NS: u64 = 1_000_000_000;

/// Where a device task sends what it has to say: the core's inbox, seen through the one type
/// of message this task sends (device code never sees the core's own event type).
pub struct Inbox<T> {
    deliver: Arc<dyn Fn(T) + Send + Sync>,
}

impl<T> Clone for Inbox<T> {
    fn clone(&self) -> Self {
        Self {
            deliver: Arc::clone(&self.deliver),
        }
    }
}

impl<T> std::fmt::Debug for Inbox<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Inbox")
    }
}

impl<T> Inbox<T> {
    /// An inbox that hands each message to `deliver`.
    pub fn new(deliver: impl Fn(T) + Send + Sync + 'static) -> Self {
        Self {
            deliver: Arc::new(deliver),
        }
    }

    /// Sends one message. The core only goes away at shutdown, when a lost message does not
    /// matter, so this never fails.
    pub fn send(&self, message: T) {
        (self.deliver)(message);
    }
}

/// What happened on a serial port, as its device task saw it: the input of the domain that
/// decodes the port (the GPS receiver, the sonar array). Recorded and replayed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum PortInput {
    /// Bytes were read.
    Read {
        /// CLOCK_MONOTONIC when the read returned, ns.
        mono_ns: u64,
        /// The bytes, as read.
        bytes: Vec<u8>,
    },
    /// The daemon wrote (or tried to write) a command to the device.
    Wrote {
        /// CLOCK_MONOTONIC of the write, ns.
        mono_ns: u64,
        /// The bytes.
        bytes: Vec<u8>,
    },
    /// The stream broke (read error, unplug, a re-pointed path): whatever was in flight is
    /// gone.
    Broken {
        /// CLOCK_MONOTONIC when that was seen, ns.
        mono_ns: u64,
    },
    /// The stream ended cleanly (the end of a replayed log): what is pending is complete.
    Ended {
        /// CLOCK_MONOTONIC when that was seen, ns.
        mono_ns: u64,
    },
    /// The decoding domain's own deadline passed (the GPS receiver's quiet line or stale fix,
    /// a sonar cycle to close): whoever drives the domain stepped its time to `mono_ns`. Recorded like the rest,
    /// so that a replay ticks the domain exactly when the live daemon did.
    Due {
        /// CLOCK_MONOTONIC the domain was stepped to, ns.
        mono_ns: u64,
    },
}

/// A port's decoding counters, kept by the domain that decodes it and shown on `devices`
/// beside the state its task reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecodeCounters {
    /// Bytes decoded.
    pub bytes: u64,
    /// Sentences (readings, lines) that passed framing, checksum and parsing.
    pub sentences_good: u64,
    /// Rejected for a missing or wrong checksum.
    pub checksum_failures: u64,
    /// Rejected as malformed.
    pub malformed: u64,
    /// Valid, but of no use to the daemon.
    pub ignored: u64,
}

impl DecodeCounters {
    /// Writes the counters into `entry`.
    pub fn apply(&self, entry: &mut DeviceEntry) {
        entry.bytes = self.bytes;
        entry.sentences_good = self.sentences_good;
        entry.checksum_failures = self.checksum_failures;
        entry.malformed = self.malformed;
        entry.ignored = self.ignored;
    }
}

/// [`PortInput`] of one port: which device (its place in `devices`) and which of the domain's
/// ports (the GPS: 0; the sonar bridge: 0; a free-running sonar: its sensor id).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PortTraffic {
    /// The device's place in the `devices` topic.
    pub device: usize,
    /// The domain's own number for the port.
    pub port: u8,
    /// What happened.
    pub input: PortInput,
}

/// One device's entry as its task last reported it: its place in the `devices` topic and its
/// state and counters. Recorded and replayed like any other input of the core.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceReport {
    /// Its place in the `devices` topic.
    pub index: usize,
    /// Its entry.
    pub entry: DeviceEntry,
}

/// The serialized form of a [`DeviceReport`]: every field of the entry, strings as text.
#[derive(Serialize, Deserialize)]
struct ReportFields {
    index: u32,
    kind: u8,
    state: u8,
    name: String,
    path: String,
    last_error: String,
    bytes: u64,
    sentences_good: u64,
    checksum_failures: u64,
    malformed: u64,
    ignored: u64,
    reconnects: u64,
    frames_dropped: u32,
    low_latency: u8,
    latency_timer_ms: u8,
    last_rx_mono_ns: u64,
    state_since_mono_ns: u64,
    last_error_mono_ns: u64,
}

impl Serialize for DeviceReport {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let e = &self.entry;
        ReportFields {
            index: u32::try_from(self.index).unwrap_or(u32::MAX),
            kind: e.kind,
            state: e.state,
            name: fixed_str(&e.name).to_string(),
            path: fixed_str(&e.path).to_string(),
            last_error: fixed_str(&e.last_error).to_string(),
            bytes: e.bytes,
            sentences_good: e.sentences_good,
            checksum_failures: e.checksum_failures,
            malformed: e.malformed,
            ignored: e.ignored,
            reconnects: e.reconnects,
            frames_dropped: e.frames_dropped,
            low_latency: e.low_latency,
            latency_timer_ms: e.latency_timer_ms,
            last_rx_mono_ns: e.last_rx_mono_ns,
            state_since_mono_ns: e.state_since_mono_ns,
            last_error_mono_ns: e.last_error_mono_ns,
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for DeviceReport {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let f = ReportFields::deserialize(d)?;
        let mut entry = DeviceEntry {
            kind: f.kind,
            state: f.state,
            bytes: f.bytes,
            sentences_good: f.sentences_good,
            checksum_failures: f.checksum_failures,
            malformed: f.malformed,
            ignored: f.ignored,
            reconnects: f.reconnects,
            frames_dropped: f.frames_dropped,
            low_latency: f.low_latency,
            latency_timer_ms: f.latency_timer_ms,
            last_rx_mono_ns: f.last_rx_mono_ns,
            state_since_mono_ns: f.state_since_mono_ns,
            last_error_mono_ns: f.last_error_mono_ns,
            ..DeviceEntry::default()
        };
        set_fixed_str(&mut entry.name, &f.name);
        set_fixed_str(&mut entry.path, &f.path);
        set_fixed_str(&mut entry.last_error, &f.last_error);
        Ok(Self {
            index: f.index as usize,
            entry,
        })
    }
}

/// Hands out the places in the `devices` topic: each domain asks it for a tracker per device
/// it owns, in its own order, and the topic lists them in the order they were asked for.
#[derive(Debug)]
pub struct DeviceRegistry {
    entries: Vec<DeviceEntry>,
    reports: Inbox<DeviceReport>,
}

impl DeviceRegistry {
    /// An empty registry whose trackers report to `reports`.
    pub fn new(reports: Inbox<DeviceReport>) -> Self {
        Self {
            entries: Vec::new(),
            reports,
        }
    }

    /// A tracker for the next device.
    pub fn tracker(&mut self, name: &str, kind: u8, path: &Path) -> DeviceTracker {
        let tracker =
            DeviceTracker::new(self.entries.len(), name, kind, path, self.reports.clone());
        self.entries.push(*tracker.entry());
        tracker
    }

    /// How many devices it has handed out places to.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether it has handed out none.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Consumes the registry: every device's first entry, in topic order.
    pub fn into_entries(self) -> Vec<DeviceEntry> {
        self.entries
    }
}

/// A device's state and counters, and the inbox its reports go to.
#[derive(Debug)]
pub struct DeviceTracker {
    index: usize,
    entry: DeviceEntry,
    reports: Inbox<DeviceReport>,
    last_report_ns: u64,
    dirty: bool,
}

impl DeviceTracker {
    /// A tracker for device number `index` (its place in the `devices` topic).
    pub fn new(
        index: usize,
        name: &str,
        kind: u8,
        path: &Path,
        reports: Inbox<DeviceReport>,
    ) -> Self {
        let mut entry = DeviceEntry {
            kind,
            state: device_state::ABSENT,
            ..DeviceEntry::default()
        };
        set_fixed_str(&mut entry.name, name);
        set_fixed_str(&mut entry.path, &path.to_string_lossy());
        Self {
            index,
            entry,
            reports,
            last_report_ns: 0,
            dirty: true,
        }
    }

    /// Its place in the `devices` topic.
    pub fn index(&self) -> usize {
        self.index
    }

    /// The current entry.
    pub fn entry(&self) -> &DeviceEntry {
        &self.entry
    }

    /// The current state code.
    pub fn state(&self) -> u8 {
        self.entry.state
    }

    /// Moves to `state` (reported at once if it changed).
    pub fn set_state(&mut self, state: u8, now_ns: u64) {
        if self.entry.state != state {
            self.entry.state = state;
            self.entry.state_since_mono_ns = now_ns;
            self.send(now_ns);
        }
    }

    /// Records an error and moves to `state` (reported at once).
    pub fn fail(&mut self, state: u8, error: &str, now_ns: u64) {
        set_fixed_str(&mut self.entry.last_error, error);
        self.entry.last_error_mono_ns = now_ns;
        self.entry.state = state;
        self.entry.state_since_mono_ns = now_ns;
        self.send(now_ns);
    }

    /// What was done to the port's latency when it was opened (reported with the next
    /// report).
    pub fn set_latency(&mut self, latency: PortLatency) {
        self.entry.low_latency = latency.serial;
        self.entry.latency_timer_ms = latency.timer_ms;
        self.dirty = true;
    }

    /// Counts a reopen after the first open.
    pub fn count_reconnect(&mut self) {
        self.entry.reconnects += 1;
        self.dirty = true;
    }

    /// Lets the caller update the counters (bytes, sentences, ...).
    pub fn counters(&mut self) -> &mut DeviceEntry {
        self.dirty = true;
        &mut self.entry
    }

    /// Sends a report if counters moved and the last report is older than a second.
    pub fn report_if_due(&mut self, now_ns: u64) {
        if self.dirty && now_ns.saturating_sub(self.last_report_ns) >= REPORT_INTERVAL_NS {
            self.send(now_ns);
        }
    }

    fn send(&mut self, now_ns: u64) {
        self.last_report_ns = now_ns;
        self.dirty = false;
        self.reports.send(DeviceReport {
            index: self.index,
            entry: self.entry,
        });
    }
}

/// Doubling reconnect delay between a floor and a ceiling.
#[derive(Debug, Clone)]
pub struct Backoff {
    min: Duration,
    max: Duration,
    next: Duration,
}

impl Backoff {
    /// Starts at `min`, doubles up to `max`.
    pub fn new(min: Duration, max: Duration) -> Self {
        Self {
            min,
            max,
            next: min,
        }
    }

    /// The delay before the next attempt; each call doubles the one after.
    pub fn next_delay(&mut self) -> Duration {
        let d = self.next;
        self.next = (self.next * 2).min(self.max);
        d
    }

    /// After a success: the next failure waits `min` again.
    pub fn reset(&mut self) {
        self.next = self.min;
    }
}

/// Which file a path leads to (after following symlinks): a stable name such as
/// `/dev/serial/by-id/...` can be re-pointed at a new tty when a USB device comes back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceIdentity {
    dev: u64,
    ino: u64,
    rdev: u64,
}

impl DeviceIdentity {
    /// Follows `path` to its device node. (`stat` on a device node is a quick syscall that does
    /// not touch the device, fine to call from an async task once a second.)
    pub fn of(path: &Path) -> io::Result<Self> {
        let m = std::fs::metadata(path)?;
        Ok(Self {
            dev: m.dev(),
            ino: m.ino(),
            rdev: m.rdev(),
        })
    }
}

/// An open serial port and what its path led to when it was opened.
pub struct OpenPort {
    /// The port.
    pub stream: TTYPort,
    /// The identity of the device node opened.
    pub identity: DeviceIdentity,
    /// The path as configured.
    pub path: PathBuf,
    /// What was done to have its bytes delivered at once.
    pub latency: PortLatency,
}

/// What the daemon did to have a serial port's bytes delivered as they come, as `devices`
/// shows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PortLatency {
    /// A [`low_latency`] code: `ASYNC_LOW_LATENCY` through `TIOCSSERIAL`.
    pub serial: u8,
    /// The USB bridge's latency timer after opening, ms (an FTDI's); 0: it has none.
    pub timer_ms: u8,
}

/// Where sysfs is.
const SYSFS: &str = "/sys";

/// Opens a serial port exclusively (TIOCEXCL and flock: a second opener is refused) at `baud`
/// 8N1, no flow control, at the lowest latency its driver allows (never failing for it).
pub fn open_serial(path: &Path, baud: u32) -> Result<OpenPort, OpenError> {
    use std::os::fd::AsRawFd;
    let identity = DeviceIdentity::of(path).map_err(|e| OpenError::from_io(path, e))?;
    let stream = serialport::new(path.to_string_lossy(), baud)
        .data_bits(DataBits::Eight)
        .parity(Parity::None)
        .stop_bits(StopBits::One)
        .flow_control(FlowControl::None)
        .timeout(Duration::from_millis(0))
        .open_native()
        .map_err(|e| OpenError::from_serial(path, e))?;
    let tty = std::fs::canonicalize(path)
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()));
    let latency = PortLatency {
        serial: set_low_latency(stream.as_raw_fd()),
        timer_ms: tty.map_or(0, |tty| lower_latency_timer(Path::new(SYSFS), &tty)),
    };
    Ok(OpenPort {
        stream,
        identity,
        path: path.to_path_buf(),
        latency,
    })
}

/// `struct serial_struct` of `<linux/serial.h>`, for `TIOCGSERIAL` / `TIOCSSERIAL`.
#[repr(C)]
#[derive(Default)]
struct SerialStruct {
    kind: libc::c_int,
    line: libc::c_int,
    port: libc::c_uint,
    irq: libc::c_int,
    flags: libc::c_int,
    xmit_fifo_size: libc::c_int,
    custom_divisor: libc::c_int,
    baud_base: libc::c_int,
    close_delay: libc::c_ushort,
    io_type: libc::c_char,
    reserved_char: libc::c_char,
    hub6: libc::c_int,
    closing_wait: libc::c_ushort,
    closing_wait2: libc::c_ushort,
    iomem_base: usize,
    iomem_reg_shift: libc::c_ushort,
    port_high: libc::c_uint,
    iomap_base: libc::c_ulong,
}

/// `ASYNC_LOW_LATENCY` of `<linux/tty_flags.h>`: the driver hands each byte over as it comes.
const ASYNC_LOW_LATENCY: libc::c_int = 1 << 13;

/// Sets `ASYNC_LOW_LATENCY` on the tty `fd` where its driver has the setting (8250 UARTs,
/// FTDI bridges): a [`low_latency`] code. Never fails the port.
pub fn set_low_latency(fd: std::os::fd::RawFd) -> u8 {
    let mut serial = SerialStruct::default();
    // SAFETY: TIOCGSERIAL writes one `struct serial_struct`, which `SerialStruct` lays out, into
    // memory we own; `fd` is an open tty for the duration of the call.
    if unsafe { libc::ioctl(fd, libc::TIOCGSERIAL, &mut serial as *mut SerialStruct) } != 0 {
        return low_latency::UNSUPPORTED;
    }
    if serial.flags & ASYNC_LOW_LATENCY == 0 {
        serial.flags |= ASYNC_LOW_LATENCY;
        // SAFETY: as above; TIOCSSERIAL reads the struct. The flag is one a user may set.
        if unsafe { libc::ioctl(fd, libc::TIOCSSERIAL, &serial as *const SerialStruct) } != 0 {
            let e = io::Error::last_os_error();
            return match e.raw_os_error() {
                Some(libc::ENOTTY | libc::EINVAL) => low_latency::UNSUPPORTED,
                _ => low_latency::REFUSED,
            };
        }
        // SAFETY: as above. Some drivers take the call and drop the flag: read it back.
        if unsafe { libc::ioctl(fd, libc::TIOCGSERIAL, &mut serial as *mut SerialStruct) } != 0 {
            return low_latency::REFUSED;
        }
    }
    if serial.flags & ASYNC_LOW_LATENCY != 0 {
        low_latency::SET
    } else {
        low_latency::UNSUPPORTED
    }
}

/// The latency timer of the USB serial bridge behind the tty named `tty` (`ttyUSB0`), under
/// `sysfs`: lowered to 1 ms where the daemon may write it (root, or a udev rule's group), and
/// what it is after, ms; 0 when the bridge has none (not an FTDI, a pty).
pub fn lower_latency_timer(sysfs: &Path, tty: &str) -> u8 {
    let file = sysfs
        .join("bus/usb-serial/devices")
        .join(tty)
        .join("latency_timer");
    let read = || -> Option<u8> {
        let text = std::fs::read_to_string(&file).ok()?;
        text.trim().parse::<u8>().ok().filter(|&ms| ms > 0)
    };
    let Some(before) = read() else {
        return 0;
    };
    if before > 1 {
        if let Err(e) = std::fs::write(&file, "1") {
            tracing::warn!(
                file = %file.display(),
                error = %e,
                latency_timer_ms = before,
                "the USB serial bridge buffers bytes this long: lower its latency timer \
                 (the udev rule in 99-umbra.rules does)"
            );
        }
    }
    read().unwrap_or(before)
}

/// Whether the configured path still leads to the tty that is open; `Some(reason)` if not.
pub fn path_changed(open: &OpenPort) -> Option<String> {
    match DeviceIdentity::of(&open.path) {
        Ok(now) if now == open.identity => None,
        Ok(_) => Some(format!(
            "{} now leads to another device",
            open.path.display()
        )),
        Err(e) => Some(format!("{} vanished: {e}", open.path.display())),
    }
}

/// What happened on a port, as [`BlockingPort`] saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PortEvent {
    /// `n` bytes arrived (in the caller's buffer) at `mono_ns`.
    Bytes {
        /// How many.
        n: usize,
        /// CLOCK_MONOTONIC when the read returned.
        mono_ns: u64,
    },
    /// The port was (re)opened.
    Opened,
    /// The port failed and was closed; whatever was in flight is gone.
    Lost,
}

/// What [`BlockingPort::wait`] saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    /// Something happened on the port.
    Port(PortEvent),
    /// The time asked for came, or the wait was woken with nothing to do.
    Timeout,
    /// The stop signal was raised.
    Stop,
}

/// A serial port that reopens itself, for a thread of its own: the reconnect loop every serial
/// device needs. On a read error, EOF, a vanished path or a path that now leads to another tty
/// it closes the port, reports the failure through the device's tracker, and reopens with
/// backoff. Its thread waits in `ppoll` on the port (and a [`Wake`]) until a time on the
/// daemon's clock: a read costs one `ppoll` and one `read`, with no runtime in between.
pub struct BlockingPort {
    path: PathBuf,
    baud: u32,
    /// Name in logs (`gps`, `sonar`, ...).
    what: &'static str,
    backoff: Backoff,
    port: Option<OpenPort>,
    opened_once: bool,
    /// When to try opening again, on the daemon's clock, ns.
    retry_at_ns: u64,
}

impl BlockingPort {
    /// A closed port that is first opened by the first [`BlockingPort::reopen_if_due`].
    pub fn new(path: &Path, baud: u32, what: &'static str, backoff: Backoff) -> Self {
        Self {
            path: path.to_path_buf(),
            baud,
            what,
            backoff,
            port: None,
            opened_once: false,
            retry_at_ns: 0,
        }
    }

    /// When the next open attempt is due, while the port is closed (daemon clock, ns).
    pub fn retry_at_ns(&self) -> Option<u64> {
        self.port.is_none().then_some(self.retry_at_ns)
    }

    /// The open port's fd, to wait on.
    pub fn fd(&self) -> Option<std::os::fd::RawFd> {
        use std::os::fd::AsRawFd;
        self.port.as_ref().map(|p| p.stream.as_raw_fd())
    }

    /// Opens the port when it is closed and an attempt is due; true when it opened now.
    pub fn reopen_if_due(&mut self, tracker: &mut DeviceTracker) -> bool {
        if self.port.is_some() || clock::now_ns() < self.retry_at_ns {
            return false;
        }
        self.port = self.try_open(tracker).and_then(|open| {
            // Reads and writes never block the thread: its waits are in `ppoll` alone.
            let fd = std::os::fd::AsRawFd::as_raw_fd(&open.stream);
            // SAFETY: F_GETFL/F_SETFL on the fd the port owns; no pointers.
            let nonblocking = unsafe {
                let flags = libc::fcntl(fd, libc::F_GETFL);
                flags >= 0 && libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK) == 0
            };
            if nonblocking {
                Some(open)
            } else {
                let e = io::Error::last_os_error();
                let message = format!("fcntl {}: {e}", self.path.display());
                self.lose(tracker, &message, clock::now_ns());
                None
            }
        });
        self.port.is_some()
    }

    /// One open attempt; a failure is reported and sets the next attempt's time.
    fn try_open(&mut self, tracker: &mut DeviceTracker) -> Option<OpenPort> {
        let now_ns = clock::now_ns();
        match open_serial(&self.path, self.baud) {
            Ok(opened) => {
                if self.opened_once {
                    tracker.count_reconnect();
                }
                self.opened_once = true;
                self.backoff.reset();
                tracing::info!(
                    device = %self.path.display(),
                    baud = self.baud,
                    "{} open",
                    self.what
                );
                tracker.set_latency(opened.latency);
                tracker.set_state(device_state::OPEN, now_ns);
                Some(opened)
            }
            Err(e) => {
                if tracker.state() != e.state
                    || umbra_msg::fixed_str(&tracker.entry().last_error) != e.message
                {
                    tracing::warn!(
                        device = %self.path.display(),
                        error = %e.message,
                        "{} unavailable",
                        self.what
                    );
                }
                tracker.fail(e.state, &e.message, now_ns);
                self.retry_at_ns = clock::now_ns() + self.backoff.next_delay().as_nanos() as u64;
                None
            }
        }
    }

    /// Reads what the port has (after a wait said it is readable): `None` when it had nothing
    /// after all.
    pub fn read_ready(&mut self, buf: &mut [u8], tracker: &mut DeviceTracker) -> Option<PortEvent> {
        let fd = self.fd()?;
        // SAFETY: `fd` is the open port's, owned by `self.port` for the whole call; the kernel
        // writes at most `buf.len()` bytes into memory we own.
        let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
        let now_ns = clock::now_ns();
        match n {
            0 => {
                self.lose(tracker, "end of file on the device (unplugged?)", now_ns);
                Some(PortEvent::Lost)
            }
            n if n > 0 => {
                tracker.counters().last_rx_mono_ns = now_ns;
                Some(PortEvent::Bytes {
                    n: n as usize,
                    mono_ns: now_ns,
                })
            }
            _ => {
                let e = io::Error::last_os_error();
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                ) {
                    return None;
                }
                let message = format!("read {}: {e}", self.path.display());
                self.lose(tracker, &message, now_ns);
                Some(PortEvent::Lost)
            }
        }
    }

    /// Writes `bytes` (a command to the device) without waiting: a tty that cannot take them
    /// at once is wedged, and closed like a read error.
    pub fn write(&mut self, bytes: &[u8], tracker: &mut DeviceTracker) -> bool {
        let Some(fd) = self.fd() else {
            return false;
        };
        // SAFETY: `fd` is the open port's; the kernel reads `bytes.len()` bytes we own.
        let n = unsafe { libc::write(fd, bytes.as_ptr().cast(), bytes.len()) };
        if n == bytes.len() as isize {
            return true;
        }
        let why = if n < 0 {
            io::Error::last_os_error().to_string()
        } else {
            format!("took {n} of {} bytes", bytes.len())
        };
        let message = format!("write {}: {why}", self.path.display());
        self.lose(tracker, &message, clock::now_ns());
        false
    }

    /// Waits for bytes (into `buf`) while the port is open, opens it when an attempt is due,
    /// and returns by `until_ns` (daemon clock) at the latest, or when `stop` is raised.
    pub fn wait(
        &mut self,
        buf: &mut [u8],
        until_ns: u64,
        stop: &Wake,
        tracker: &mut DeviceTracker,
    ) -> Wait {
        if self.reopen_if_due(tracker) {
            return Wait::Port(PortEvent::Opened);
        }
        let until_ns = self
            .retry_at_ns()
            .map_or(until_ns, |retry| retry.min(until_ns));
        match poll_until(&[self.fd()], stop, until_ns) {
            Polled::Stop => Wait::Stop,
            Polled::Timeout => Wait::Timeout,
            Polled::Readable(_) => self
                .read_ready(buf, tracker)
                .map_or(Wait::Timeout, Wait::Port),
        }
    }

    /// Closes the port if its path vanished or now leads to another tty (and reopens at once).
    /// Returns true when it did.
    pub fn check_path(&mut self, tracker: &mut DeviceTracker) -> bool {
        let Some(why) = self.port.as_ref().and_then(path_changed) else {
            return false;
        };
        self.lose(tracker, &why, clock::now_ns());
        self.retry_at_ns = clock::now_ns();
        true
    }

    fn lose(&mut self, tracker: &mut DeviceTracker, why: &str, now_ns: u64) {
        self.port = None;
        tracing::warn!(device = %self.path.display(), error = %why, "{} lost", self.what);
        tracker.fail(device_state::ABSENT, why, now_ns);
        self.retry_at_ns = clock::now_ns() + self.backoff.next_delay().as_nanos() as u64;
    }
}

/// A flag another thread raises to wake a thread blocked in [`BlockingPort::wait`] or
/// [`Wake::sleep_until`] (an eventfd): raised, it stays raised (a stop flag for good; a
/// [`ThreadClock`]'s until the thread has seen it).
#[derive(Debug)]
pub struct Wake {
    fd: std::os::fd::OwnedFd,
}

impl Wake {
    /// A lowered flag.
    pub fn new() -> io::Result<Self> {
        use std::os::fd::FromRawFd;
        // SAFETY: eventfd takes no pointers; a non-negative result is a new fd we own.
        let fd = unsafe { libc::eventfd(0, libc::EFD_CLOEXEC | libc::EFD_NONBLOCK) };
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: `fd` was just created and is owned by nothing else.
        Ok(Self {
            fd: unsafe { std::os::fd::OwnedFd::from_raw_fd(fd) },
        })
    }

    /// Raises the flag.
    pub fn raise(&self) {
        use std::os::fd::AsRawFd;
        let one: u64 = 1;
        // SAFETY: writes 8 bytes from a u64 we own to our eventfd. A full counter (EAGAIN)
        // means it is raised already.
        unsafe {
            libc::write(
                self.fd.as_raw_fd(),
                (&one as *const u64).cast(),
                std::mem::size_of::<u64>(),
            )
        };
    }

    /// Lowers the flag.
    fn lower(&self) {
        use std::os::fd::AsRawFd;
        let mut count: u64 = 0;
        // SAFETY: reads 8 bytes into a u64 we own from our non-blocking eventfd; a lowered
        // flag gives EAGAIN.
        unsafe {
            libc::read(
                self.fd.as_raw_fd(),
                (&mut count as *mut u64).cast(),
                std::mem::size_of::<u64>(),
            )
        };
    }

    /// Sleeps until `until_ns` on the daemon's clock; false when woken by the flag.
    pub fn sleep_until(&self, until_ns: u64) -> bool {
        !matches!(poll_until(&[], self, until_ns), Polled::Stop)
    }
}

/// In lockstep, the clock of one device thread, as the core loop holds it: the core moves it
/// to the simulator's time after its own deadlines, and wakes the thread when one of the
/// thread's own times (housekeeping, a reopen, a trigger) has come; the thread answers
/// ([`ClockAnswer`]) when it has done everything that time asks and waits again.
///
/// Without it a thread would look at the simulator's clock whenever it happened to wake, and
/// its timers would fire at a simulated time that depends on the machine: a reopen after an
/// unplug some tens of steps late in one run and not in the next.
#[derive(Debug)]
pub struct ThreadClock {
    time: Arc<AtomicU64>,
    wake: Arc<Wake>,
}

/// The thread's side of its [`ThreadClock`]: the time it reads ([`clock::now_ns`] on the
/// thread), the flag that wakes it when the time has moved, and where it answers.
#[derive(Debug, Clone)]
pub struct ClockSteps {
    thread: usize,
    time: Arc<AtomicU64>,
    wake: Arc<Wake>,
    answers: Inbox<ClockAnswer>,
    /// The clock when the thread's loop last went round (from a wait), ns.
    went_round_at_ns: std::cell::Cell<u64>,
}

/// A device thread waits again, with everything up to `at_ns` of its clock done.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClockAnswer {
    /// The thread's number (its [`ThreadClock`]'s, as the core loop made them).
    pub thread: usize,
    /// Its clock, ns.
    pub at_ns: u64,
    /// When it next has something to do with nothing read, ns.
    pub next_ns: u64,
}

impl ThreadClock {
    /// The clock of device thread number `thread`, at `now_ns`, answering to `answers`.
    pub fn new(
        thread: usize,
        now_ns: u64,
        answers: Inbox<ClockAnswer>,
    ) -> io::Result<(Self, ClockSteps)> {
        let time = Arc::new(AtomicU64::new(now_ns));
        let wake = Arc::new(Wake::new()?);
        let steps = ClockSteps {
            thread,
            time: Arc::clone(&time),
            wake: Arc::clone(&wake),
            answers,
            // Not yet: its first wait sends it round first.
            went_round_at_ns: std::cell::Cell::new(u64::MAX),
        };
        Ok((Self { time, wake }, steps))
    }

    /// Moves the thread's clock to `now_ns` (while it waits: it reads the time only when it
    /// wakes).
    pub fn set(&self, now_ns: u64) {
        self.time.store(now_ns, Ordering::Release);
    }

    /// Wakes the thread to do what its clock asks now; it answers when done.
    pub fn wake(&self) {
        self.wake.raise();
    }
}

impl ClockSteps {
    /// The thread's time, ns.
    #[cfg(test)]
    pub(crate) fn time_ns(&self) -> u64 {
        self.time.load(Ordering::Acquire)
    }
}

thread_local! {
    /// In lockstep, the steps of the device thread this is.
    static STEPS: std::cell::OnceCell<ClockSteps> = const { std::cell::OnceCell::new() };
}

/// A device's thread (the GPS receiver's, the sonar ports'): stopped through its [`Wake`] and
/// joined when dropped.
pub struct DeviceThread {
    what: &'static str,
    wake: Arc<Wake>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl DeviceThread {
    /// Starts the thread `umbrad-<what>`: on it, `open` makes what the thread owns (ports are
    /// not `Send`, so they are made there), then `run` runs until the [`Wake`] it is given is
    /// raised. In lockstep, `steps` is the thread's clock: it reads its time there and answers
    /// every time it waits. Returns once `open` has succeeded, or with its error.
    pub(crate) fn spawn<S>(
        what: &'static str,
        steps: Option<ClockSteps>,
        open: impl FnOnce() -> Result<S, crate::bus::PublishError> + Send + 'static,
        run: impl FnOnce(S, &Wake) + Send + 'static,
    ) -> Result<Self, crate::bus::PublishError> {
        let failed = |detail: String| crate::bus::PublishError::Thread { what, detail };
        let wake = Arc::new(Wake::new().map_err(|e| failed(format!("eventfd: {e}")))?);
        let (up_tx, up) = std::sync::mpsc::channel();
        let stop = Arc::clone(&wake);
        let thread = std::thread::Builder::new()
            .name(format!("umbrad-{what}"))
            .spawn(move || {
                if let Some(steps) = steps {
                    clock::follow(Arc::clone(&steps.time));
                    STEPS.with(|own| {
                        let _ = own.set(steps);
                    });
                }
                match open() {
                    Ok(owned) => {
                        let _ = up_tx.send(Ok(()));
                        run(owned, &stop);
                    }
                    Err(e) => {
                        let _ = up_tx.send(Err(e));
                    }
                }
            })
            .map_err(|e| failed(format!("spawn: {e}")))?;
        let running = Self {
            what,
            wake,
            thread: Some(thread),
        };
        match up.recv() {
            Ok(Ok(())) => Ok(running),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(failed("it ended at its start".into())),
        }
    }
}

impl Drop for DeviceThread {
    fn drop(&mut self) {
        self.wake.raise();
        if let Some(thread) = self.thread.take() {
            if thread.join().is_err() {
                tracing::error!("the {} thread panicked", self.what);
            }
        }
    }
}

/// How long a thread waiting for a time on the simulator's clock without a clock of its own
/// ([`ClockSteps`]: every device thread the daemon runs has one) sleeps before it looks again.
const LOCKSTEP_POLL: Duration = Duration::from_millis(5);

/// What [`poll_until`] saw.
pub enum Polled {
    /// The fd at this index is readable or has hung up.
    Readable(usize),
    /// The time came (in lockstep: the thread's clock moved).
    Timeout,
    /// The stop flag was raised.
    Stop,
}

/// The most fds [`poll_until`] waits on besides the stop flag: a sonar array's ports.
const MAX_POLLED: usize = 8;

/// Blocks until one of `fds` (the first [`MAX_POLLED`]; `None`s are skipped) is readable or
/// has hung up, `stop` is raised, or the daemon's clock reaches `until_ns`.
///
/// In lockstep, on a device thread with a clock of its own ([`ClockSteps`]), the time is up
/// when the core has moved that clock, and the thread tells the core before it blocks that it
/// has done everything up to its clock's time and next wants to wake at `until_ns`. It tells
/// only when its clock has not moved since it last went round its loop: then everything that
/// time asks has been done (a clock moved between its loop's look at the time and this wait
/// sends it round again first).
pub fn poll_until(fds: &[Option<std::os::fd::RawFd>], stop: &Wake, until_ns: u64) -> Polled {
    let now_ns = clock::now_ns();
    let wait = clock::wall(Duration::from_nanos(until_ns.saturating_sub(now_ns)));
    if !clock::lockstep() {
        return ppoll(fds, stop, None, Some(wait));
    }
    STEPS.with(|steps| {
        let Some(steps) = steps.get() else {
            return ppoll(fds, stop, None, Some(wait.min(LOCKSTEP_POLL)));
        };
        let polled = if until_ns <= now_ns || steps.went_round_at_ns.get() != now_ns {
            ppoll(fds, stop, None, Some(Duration::ZERO))
        } else {
            steps.answers.send(ClockAnswer {
                thread: steps.thread,
                at_ns: now_ns,
                next_ns: until_ns,
            });
            match ppoll(fds, stop, Some(&steps.wake), None) {
                Polled::Readable(i) if i == fds.len().min(MAX_POLLED) => {
                    steps.wake.lower();
                    Polled::Timeout
                }
                polled => polled,
            }
        };
        // What the caller's loop sees when it goes round now.
        steps
            .went_round_at_ns
            .set(steps.time.load(Ordering::Acquire));
        polled
    })
}

/// `ppoll` on `fds`, the stop flag and `also` (its index after the fds), for `timeout` (none:
/// for ever).
fn ppoll(
    fds: &[Option<std::os::fd::RawFd>],
    stop: &Wake,
    also: Option<&Wake>,
    timeout: Option<Duration>,
) -> Polled {
    use std::os::fd::AsRawFd;
    let timeout = timeout.map(|wait| libc::timespec {
        tv_sec: wait.as_secs() as libc::time_t,
        tv_nsec: libc::c_long::from(wait.subsec_nanos() as i32),
    });
    let unused = libc::pollfd {
        fd: -1,
        events: libc::POLLIN,
        revents: 0,
    };
    let mut polled = [unused; MAX_POLLED + 2];
    polled[0].fd = stop.fd.as_raw_fd();
    let n_fds = fds.len().min(MAX_POLLED);
    for (slot, fd) in polled[1..].iter_mut().zip(&fds[..n_fds]) {
        slot.fd = fd.unwrap_or(-1);
    }
    let mut n_polled = 1 + n_fds;
    if let Some(also) = also {
        polled[n_polled].fd = also.fd.as_raw_fd();
        n_polled += 1;
    }
    // SAFETY: `polled` is an array of pollfds we own, of which the first `n_polled` are passed
    // (a negative fd is ignored by the kernel); `timeout` lives across the call (null: no
    // timeout) and the signal mask pointer may be null.
    let n = unsafe {
        libc::ppoll(
            polled.as_mut_ptr(),
            n_polled as libc::nfds_t,
            timeout
                .as_ref()
                .map_or(std::ptr::null(), |t| t as *const libc::timespec),
            std::ptr::null(),
        )
    };
    if n <= 0 {
        return Polled::Timeout;
    }
    if polled[0].revents != 0 {
        return Polled::Stop;
    }
    match polled[1..n_polled].iter().position(|p| p.revents != 0) {
        Some(i) => Polled::Readable(i),
        None => Polled::Timeout,
    }
}

/// A serial device task's side of one port: its tracker, and where the port's traffic goes.
/// What every such task does the same way: traffic to the core, `receiving` on bytes,
/// `stale` after silence, path checks and counter reports.
#[derive(Debug)]
pub struct PortLink {
    /// The device's tracker.
    pub tracker: DeviceTracker,
    traffic: Inbox<PortTraffic>,
    /// The domain's number for the port ([`PortTraffic::port`]).
    port: u8,
    /// Silence after which a receiving port shows `stale`, ns.
    stale_ns: u64,
}

impl PortLink {
    /// The link of port `port` of the device `tracker` tracks, whose traffic goes to
    /// `traffic`; it shows `stale` after `stale_ns` without bytes.
    pub fn new(
        tracker: DeviceTracker,
        traffic: Inbox<PortTraffic>,
        port: u8,
        stale_ns: u64,
    ) -> Self {
        Self {
            tracker,
            traffic,
            port,
            stale_ns,
        }
    }

    /// The domain's number for the port.
    pub fn port(&self) -> u8 {
        self.port
    }

    /// Tells the core what happened on the port.
    pub fn send(&self, input: PortInput) {
        self.traffic.send(PortTraffic {
            device: self.tracker.index(),
            port: self.port,
            input,
        });
    }

    /// Bytes that arrived at `mono_ns` go to the core; the device is receiving.
    pub fn received(&mut self, bytes: &[u8], mono_ns: u64) {
        self.send(PortInput::Read {
            mono_ns,
            bytes: bytes.to_vec(),
        });
        self.tracker.counters().last_rx_mono_ns = mono_ns;
        // After sending, so that the report follows these bytes.
        self.tracker.set_state(device_state::RECEIVING, mono_ns);
        self.tracker.report_if_due(mono_ns);
    }

    /// The stream broke now: whatever was in flight is gone.
    pub fn lost(&self) {
        self.send(PortInput::Broken {
            mono_ns: clock::now_ns(),
        });
    }

    /// Now and then: the port's silence (a receiving port that delivered nothing for
    /// `stale_ns` shows `stale`; what the data says about staleness is the domain's business)
    /// and a counter report if one is due. (Its thread checks the port's path: a changed one
    /// breaks the stream, which the thread's own copy of the domain must see too.)
    pub fn housekeeping(&mut self) {
        let now_ns = clock::now_ns();
        let last = self.tracker.entry().last_rx_mono_ns;
        if self.tracker.state() == device_state::RECEIVING
            && now_ns.saturating_sub(last) > self.stale_ns
        {
            self.tracker.set_state(device_state::STALE, now_ns);
        }
        self.tracker.report_if_due(now_ns);
    }
}

/// Why a device could not be opened.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OpenError {
    /// `ABSENT` when the path does not exist, `ERROR` otherwise.
    pub state: u8,
    /// The message for `last_error`.
    pub message: String,
}

impl OpenError {
    fn from_io(path: &Path, e: io::Error) -> Self {
        let state = if e.kind() == io::ErrorKind::NotFound {
            device_state::ABSENT
        } else {
            device_state::ERROR
        };
        Self {
            state,
            message: format!("open {}: {e}", path.display()),
        }
    }

    fn from_serial(path: &Path, e: serialport::Error) -> Self {
        let state = match e.kind() {
            serialport::ErrorKind::NoDevice => device_state::ABSENT,
            serialport::ErrorKind::Io(io::ErrorKind::NotFound) => device_state::ABSENT,
            _ => device_state::ERROR,
        };
        Self {
            state,
            message: format!("open {}: {}", path.display(), e.description),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_to_the_ceiling_and_resets() {
        let mut b = Backoff::new(Duration::from_millis(250), Duration::from_secs(1));
        let delays: Vec<_> = (0..4).map(|_| b.next_delay().as_millis()).collect();
        assert_eq!(delays, [250, 500, 1000, 1000]);
        b.reset();
        assert_eq!(b.next_delay().as_millis(), 250);
    }

    #[test]
    fn missing_path_is_absent_not_error() {
        let e = open_serial(Path::new("/nonexistent/umbra-test-tty"), 4800)
            .err()
            .map(|e| (e.state, e.message));
        let (state, message) = e.unwrap_or_default();
        assert_eq!(state, device_state::ABSENT);
        assert!(message.contains("/nonexistent/umbra-test-tty"), "{message}");
    }

    #[test]
    fn a_file_that_is_not_a_tty_is_an_error() {
        let dir = std::env::temp_dir().join(format!("umbra-dev-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("plain");
        std::fs::write(&file, b"x").unwrap();
        let e = open_serial(&file, 4800).err().map(|e| e.state);
        assert_eq!(e, Some(device_state::ERROR));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_pty_or_a_file_has_no_low_latency_setting_and_says_so() {
        let (mut master, mut slave) = (0, 0);
        // SAFETY: openpty writes two fds into the integers we own; name, termios and winsize
        // may be null.
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(rc, 0, "openpty: {}", io::Error::last_os_error());
        assert_eq!(set_low_latency(slave), low_latency::UNSUPPORTED);
        // SAFETY: both fds came from openpty above and are closed once.
        unsafe {
            libc::close(slave);
            libc::close(master);
        }
        let file = std::fs::File::open("/dev/null").unwrap();
        use std::os::fd::AsRawFd;
        assert_eq!(set_low_latency(file.as_raw_fd()), low_latency::UNSUPPORTED);
    }

    #[test]
    fn an_ftdi_latency_timer_is_lowered_to_one_millisecond() {
        let sysfs = std::env::temp_dir().join(format!("umbra-sysfs-test-{}", std::process::id()));
        let device = |tty: &str| sysfs.join("bus/usb-serial/devices").join(tty);
        for (tty, timer) in [
            ("ttyUSB0", "16\n"),
            ("ttyUSB1", "1\n"),
            ("ttyUSB2", "junk\n"),
        ] {
            std::fs::create_dir_all(device(tty)).unwrap();
            std::fs::write(device(tty).join("latency_timer"), timer).unwrap();
        }
        // The FTDI default of 16 ms goes to 1 ms, and 1 is what is reported.
        assert_eq!(lower_latency_timer(&sysfs, "ttyUSB0"), 1);
        let written = std::fs::read_to_string(device("ttyUSB0").join("latency_timer")).unwrap();
        assert_eq!(written.trim(), "1");
        assert_eq!(lower_latency_timer(&sysfs, "ttyUSB1"), 1);
        // No timer (a PL2303, a CP210x, a pty), or none that reads as one: 0, nothing written.
        assert_eq!(lower_latency_timer(&sysfs, "ttyUSB2"), 0);
        let kept = std::fs::read_to_string(device("ttyUSB2").join("latency_timer")).unwrap();
        assert_eq!(kept, "junk\n");
        assert_eq!(lower_latency_timer(&sysfs, "ttyACM0"), 0);
        std::fs::remove_dir_all(&sysfs).unwrap();
    }

    fn inbox() -> (Inbox<DeviceReport>, std::sync::mpsc::Receiver<DeviceReport>) {
        let (tx, rx) = std::sync::mpsc::channel();
        let tx = std::sync::Mutex::new(tx);
        let inbox = Inbox::new(move |r| {
            if let Ok(tx) = tx.lock() {
                let _ = tx.send(r);
            }
        });
        (inbox, rx)
    }

    #[test]
    fn tracker_reports_state_changes_at_once_and_counters_once_a_second() {
        let (tx, rx) = inbox();
        let mut t = DeviceTracker::new(3, "gps", 1, Path::new("/dev/x"), tx);
        t.set_state(device_state::OPEN, 10);
        let Ok(DeviceReport { index, entry }) = rx.try_recv() else {
            panic!("no report");
        };
        assert_eq!(
            (index, entry.state, entry.state_since_mono_ns),
            (3, device_state::OPEN, 10)
        );
        t.counters().bytes += 5;
        t.report_if_due(20);
        assert!(
            rx.try_recv().is_err(),
            "counter report within a second of the last one"
        );
        t.report_if_due(10 + REPORT_INTERVAL_NS);
        let Ok(DeviceReport { entry, .. }) = rx.try_recv() else {
            panic!("no counter report");
        };
        assert_eq!(entry.bytes, 5);
        t.fail(device_state::ABSENT, "gone", 5_000_000_000);
        let Ok(DeviceReport { entry, .. }) = rx.try_recv() else {
            panic!("no failure report");
        };
        assert_eq!(umbra_msg::fixed_str(&entry.last_error), "gone");
        assert_eq!(entry.state, device_state::ABSENT);
    }

    #[test]
    fn registry_numbers_devices_in_the_order_they_are_asked_for() {
        let (tx, _rx) = inbox();
        let mut registry = DeviceRegistry::new(tx);
        let a = registry.tracker("gps", 1, Path::new("/dev/a"));
        let b = registry.tracker("sonar", 3, Path::new("/dev/b"));
        assert_eq!((a.index, b.index), (0, 1));
        let entries = registry.into_entries();
        assert_eq!(entries.len(), 2);
        assert_eq!(fixed_str(&entries[1].name), "sonar");
        assert_eq!(fixed_str(&entries[1].path), "/dev/b");
    }
}
