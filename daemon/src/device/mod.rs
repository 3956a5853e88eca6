//! Devices: the device threads that own the serial ports, and what they say of them.
//!
//! - [`serial`]: a serial port opened exclusively with tokio-serial at the lowest latency its
//!   driver allows, its path's identity, and [`SerialPort`], which reopens itself with backoff.
//! - [`shell`]: the device-thread shell every serial domain runs on (the GPS receiver's port,
//!   the sonar ports): a current-thread tokio runtime of its own, the reconnects, the
//!   housekeeping beat, the fast path from a read to a publish, the hand-off to the core and
//!   the lockstep relay.
//! - [`wait`]: how such a thread waits, and in lockstep the clock of its own
//!   ([`ThreadClock`]) that the core moves.
//!
//! Here: what a device thread hands the core ([`PortTraffic`], [`DeviceReport`]s into an
//! [`Inbox`]), and each device's status as the `devices` topic shows it ([`DeviceTracker`],
//! one per port, from the [`DeviceRegistry`], which hands out the places in the topic).
//! Nothing here decodes bytes.

pub mod serial;
pub(crate) mod shell;
pub mod wait;

use std::path::Path;
use std::time::Duration;

use crate::clock;
use umbra_msg::{device_state, set_fixed_str, DeviceEntry};

pub use crate::contract::{DecodeCounters, DeviceReport, Inbox, PortInput, PortTraffic};
pub use serial::{
    lower_latency_timer, open_serial, path_changed, set_low_latency, DeviceIdentity, OpenError,
    OpenPort, PortLatency, PortRead, SerialPort,
};
pub(crate) use shell::{
    DeviceThread, Io, Lane, Publisher, Role, Shell, ThreadError, ThreadPort, Work,
};
pub use wait::{ClockAnswer, ClockSteps, ThreadClock, Wake};

/// Counter-only reports are sent at most this often; state changes go out at once.
const REPORT_INTERVAL_NS: u64 = 1_000_000_000;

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
        assert_eq!(umbra_msg::fixed_str(&entries[1].name), "sonar");
        assert_eq!(umbra_msg::fixed_str(&entries[1].path), "/dev/b");
    }
}
