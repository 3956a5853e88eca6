//! The `devices` table as the core keeps it: each device's entry as its task last reported it,
//! with the counters and findings of the domain that decodes its bytes laid over it.

use umbra_msg::{device_state, set_fixed_str, DeviceEntry, DeviceStatus, Header};

use crate::device::{DecodeCounters, DeviceReport};
use crate::sonar::PortProblem;

/// One device: its last report, and what the core knows of its bytes.
#[derive(Debug, Clone)]
struct Slot {
    entry: DeviceEntry,
    /// Counters of the domain that decodes the device's bytes (none for cameras, whose tasks
    /// count their own frames).
    decoded: Option<DecodeCounters>,
    /// A finding of that domain, with its time: shown as `last_error` unless the task
    /// reported a newer error.
    problem: Option<(String, u64)>,
    /// Whether the task reported since the start.
    reported: bool,
}

/// Every device, in `devices` order.
#[derive(Debug, Default)]
pub(super) struct DeviceTable {
    slots: Vec<Slot>,
}

impl DeviceTable {
    /// The devices the daemon started with.
    pub fn start(&mut self, devices: &[DeviceReport]) {
        self.slots = devices
            .iter()
            .map(|r| Slot {
                entry: r.entry,
                decoded: None,
                problem: None,
                reported: false,
            })
            .collect();
    }

    /// A task's report. Returns the time to publish the table at, or `None` for a device not
    /// in the table.
    pub fn report(&mut self, report: &DeviceReport) -> Option<u64> {
        let slot = self.slots.get_mut(report.index)?;
        slot.entry = report.entry;
        slot.reported = true;
        Some(
            report
                .entry
                .last_rx_mono_ns
                .max(report.entry.state_since_mono_ns),
        )
    }

    /// The decoding counters of device `index` moved (shown with its next report).
    pub fn decoded(&mut self, index: usize, counters: DecodeCounters) {
        if let Some(slot) = self.slots.get_mut(index) {
            slot.decoded = Some(counters);
        }
    }

    /// A finding about device `index`, shown at once. Returns the time to publish the table
    /// at, or `None` for a device not in the table.
    pub fn problem(&mut self, index: usize, problem: &PortProblem) -> Option<u64> {
        let slot = self.slots.get_mut(index)?;
        let path = umbra_msg::fixed_str(&slot.entry.path).into_owned();
        let message = format!("{path}: {}", problem.message);
        tracing::error!(error = %message, "sonar bridge misconfigured");
        slot.problem = Some((message, problem.mono_ns));
        Some(problem.mono_ns)
    }

    /// Whether every device has reported since the start.
    pub fn every_device_reported(&self) -> bool {
        self.slots.iter().all(|s| s.reported)
    }

    /// The `devices` sample at `mono_ns`.
    pub fn sample(&self, mono_ns: u64) -> DeviceStatus {
        let mut status = DeviceStatus {
            header: Header::new(0, mono_ns, umbra_msg::UTC_UNKNOWN),
            ..DeviceStatus::default()
        };
        let n = self.slots.len().min(umbra_msg::MAX_DEVICES);
        for (out, slot) in status.devices.iter_mut().zip(&self.slots) {
            *out = slot.entry;
            if let Some(counters) = &slot.decoded {
                counters.apply(out);
            }
            if let Some((message, at)) = &slot.problem {
                if *at >= out.last_error_mono_ns {
                    set_fixed_str(&mut out.last_error, message);
                    out.last_error_mono_ns = *at;
                }
            }
        }
        status.count = n as u32;
        status
    }

    /// This part of the status line: devices receiving of those configured, e.g.
    /// `devices 3/3 receiving`.
    pub fn status(&self, line: &mut String) {
        use std::fmt::Write as _;
        let receiving = self
            .slots
            .iter()
            .filter(|s| s.entry.state == device_state::RECEIVING)
            .count();
        let _ = write!(line, "devices {receiving}/{} receiving", self.slots.len());
    }
}
