//! Serial ports: opening one exclusively with tokio-serial at the lowest latency its driver
//! allows, telling when its path has gone or now names another tty, and [`SerialPort`], the
//! port that reopens itself with backoff, read on its device thread's runtime.

use std::io;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Duration;

use tokio::io::{AsyncRead, ReadBuf};
use tokio_serial::{DataBits, FlowControl, Parity, SerialPortBuilderExt, SerialStream, StopBits};
use umbra_msg::{device_state, low_latency};

use super::{Backoff, DeviceTracker};
use crate::clock;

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
    /// The port, on the reactor of the runtime it was opened on.
    pub stream: SerialStream,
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

/// Opens a serial port with tokio-serial, exclusively (TIOCEXCL and flock: a second opener is
/// refused), non-blocking, at `baud` 8N1, no flow control, at the lowest latency its driver
/// allows (never failing for it). The port joins the reactor of the calling thread's tokio
/// runtime; without one it is not opened.
pub fn open_serial(path: &Path, baud: u32) -> Result<OpenPort, OpenError> {
    use std::os::fd::AsRawFd;
    let identity = DeviceIdentity::of(path).map_err(|e| OpenError::from_io(path, e))?;
    if tokio::runtime::Handle::try_current().is_err() {
        return Err(OpenError {
            state: device_state::ERROR,
            message: format!("open {}: no tokio runtime on this thread", path.display()),
        });
    }
    let stream = tokio_serial::new(path.to_string_lossy(), baud)
        .data_bits(DataBits::Eight)
        .parity(Parity::None)
        .stop_bits(StopBits::One)
        .flow_control(FlowControl::None)
        .timeout(Duration::ZERO)
        .open_native_async()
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

    fn from_serial(path: &Path, e: tokio_serial::Error) -> Self {
        let state = match e.kind() {
            tokio_serial::ErrorKind::NoDevice => device_state::ABSENT,
            tokio_serial::ErrorKind::Io(io::ErrorKind::NotFound) => device_state::ABSENT,
            _ => device_state::ERROR,
        };
        Self {
            state,
            message: format!("open {}: {}", path.display(), e.description),
        }
    }
}

/// What a [`SerialPort`] read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PortRead {
    /// `n` bytes arrived (in the caller's buffer) at `mono_ns`.
    Bytes {
        /// How many.
        n: usize,
        /// The daemon's clock when the read returned, ns.
        mono_ns: u64,
    },
    /// The port failed and was closed; whatever was in flight is gone.
    Lost,
}

/// A serial port that reopens itself: the reconnect loop every serial device needs. On a read
/// error, EOF, a vanished path or a path that now leads to another tty it closes the port,
/// reports the failure through the device's tracker, and reopens with backoff. It is read on
/// its device thread's current-thread runtime ([`super::shell`]): a read is the reactor's
/// wake-up and one `read`, on the thread that decodes and publishes.
pub struct SerialPort {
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

impl SerialPort {
    /// A closed port that is first opened by the first [`SerialPort::reopen_if_due`].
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

    /// Whether the port is open.
    pub fn is_open(&self) -> bool {
        self.port.is_some()
    }

    /// Opens the port when it is closed and an attempt is due; true when it opened now.
    pub fn reopen_if_due(&mut self, tracker: &mut DeviceTracker) -> bool {
        if self.port.is_some() || clock::now_ns() < self.retry_at_ns {
            return false;
        }
        self.port = self.try_open(tracker);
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

    /// Reads what the open port has into `buf`, or registers `cx` to be woken when it has
    /// something: `Pending` while it has nothing (and when it is closed).
    pub fn poll_read(
        &mut self,
        cx: &mut Context<'_>,
        buf: &mut [u8],
        tracker: &mut DeviceTracker,
    ) -> Poll<PortRead> {
        let Some(open) = &mut self.port else {
            return Poll::Pending;
        };
        let mut read = ReadBuf::new(buf);
        let result = match Pin::new(&mut open.stream).poll_read(cx, &mut read) {
            Poll::Pending => return Poll::Pending,
            Poll::Ready(result) => result,
        };
        let now_ns = clock::now_ns();
        let n = read.filled().len();
        Poll::Ready(match result {
            Ok(()) if n > 0 => {
                tracker.counters().last_rx_mono_ns = now_ns;
                PortRead::Bytes { n, mono_ns: now_ns }
            }
            Ok(()) => {
                let message = format!("end of file on {} (unplugged?)", self.path.display());
                self.lose(tracker, &message, now_ns);
                PortRead::Lost
            }
            Err(e) => {
                let message = format!("read {}: {e}", self.path.display());
                self.lose(tracker, &message, now_ns);
                PortRead::Lost
            }
        })
    }

    /// Writes `bytes` (a command to the device) without waiting: a tty that cannot take them
    /// at once is wedged, and closed like a read error.
    pub fn write(&mut self, bytes: &[u8], tracker: &mut DeviceTracker) -> bool {
        let Some(open) = &mut self.port else {
            return false;
        };
        let why = match open.stream.try_write(bytes) {
            Ok(n) if n == bytes.len() => return true,
            Ok(n) => format!("took {n} of {} bytes", bytes.len()),
            Err(e) => e.to_string(),
        };
        let message = format!("write {}: {why}", self.path.display());
        self.lose(tracker, &message, clock::now_ns());
        false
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

#[cfg(test)]
mod tests {
    use super::*;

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
        use std::os::fd::AsRawFd;
        let pty = crate::pty::Pty::open().unwrap();
        assert_eq!(
            set_low_latency(pty.slave().as_raw_fd()),
            low_latency::UNSUPPORTED
        );
        drop(pty);
        let file = std::fs::File::open("/dev/null").unwrap();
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
}
