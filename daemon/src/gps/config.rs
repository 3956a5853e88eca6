//! The `[gps]` configuration: the receiver (or a replayed NMEA log), its serial settings and
//! reconnect delays, and the quality gate's `[gps.gate]` thresholds; its defaults and its
//! validation.
//!
//! Pure: no I/O, no clock. Paths are kept as written (the daemon's configuration resolves them
//! against the file's directory). `GpsSection::validate` names the failing key within
//! `[gps]`.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::gate::GateConfig;
use crate::config::invalid::Invalid;

/// `[gps]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct GpsSection {
    /// Name shown on the `devices` topic.
    #[serde(default = "default_gps_name")]
    pub name: String,
    /// Serial port of the receiver; prefer a stable path (`/dev/serial/by-id/...`, `/dev/umbra/gps`).
    #[serde(default)]
    pub device: Option<PathBuf>,
    /// An NMEA log to replay instead of a receiver (demos, tests). Exclusive with `device`.
    #[serde(default)]
    pub replay: Option<PathBuf>,
    /// Baud rate of the serial port (8N1).
    #[serde(default = "default_baud")]
    pub baud: u32,
    /// First reconnect delay after the device fails or vanishes, s.
    #[serde(default = "default_reconnect_min_s")]
    pub reconnect_min_s: f64,
    /// Longest reconnect delay (the delay doubles up to this), s.
    #[serde(default = "default_reconnect_max_s")]
    pub reconnect_max_s: f64,
    /// Replay speed factor (2.0 = twice as fast as recorded).
    #[serde(default = "default_replay_speed")]
    pub replay_speed: f64,
    /// Start the replay again at its end.
    #[serde(default = "default_true")]
    pub replay_loop: bool,
    /// `[gps.gate]`: when a fix is usable for navigation.
    #[serde(default)]
    pub gate: GateConfig,
}

/// The receiver's path in the reference configuration (the udev rules shipped with umbra
/// create it).
pub const DEFAULT_GPS_DEVICE: &str = "/dev/umbra/gps";

fn default_gps_name() -> String {
    "gps".to_string()
}
fn default_baud() -> u32 {
    4800
}
fn default_reconnect_min_s() -> f64 {
    0.25
}
fn default_reconnect_max_s() -> f64 {
    5.0
}
fn default_replay_speed() -> f64 {
    1.0
}
fn default_true() -> bool {
    true
}

/// Where GPS sentences come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum GpsSource {
    /// A serial receiver at this path.
    Serial(PathBuf),
    /// A recorded NMEA log.
    Replay(PathBuf),
}

impl GpsSection {
    /// The source. Validation guarantees exactly one of `device` and `replay`; a replay wins
    /// should both be set in a section built by code.
    pub fn source(&self) -> GpsSource {
        match (&self.replay, &self.device) {
            (Some(file), _) => GpsSource::Replay(file.clone()),
            (None, Some(dev)) => GpsSource::Serial(dev.clone()),
            (None, None) => GpsSource::Serial(PathBuf::from(DEFAULT_GPS_DEVICE)),
        }
    }

    /// A receiver on `device` with every other setting at its default.
    pub fn with_device(device: impl Into<PathBuf>) -> Self {
        Self {
            name: default_gps_name(),
            device: Some(device.into()),
            replay: None,
            baud: default_baud(),
            reconnect_min_s: default_reconnect_min_s(),
            reconnect_max_s: default_reconnect_max_s(),
            replay_speed: default_replay_speed(),
            replay_loop: true,
            gate: GateConfig::default(),
        }
    }
}

/// Baud rates a serial GPS is run at.
const BAUD_RATES: &[u32] = &[
    1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600,
];

impl GpsSection {
    /// Checks every value, and the gate's. The error names the key within `[gps]`.
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        match (&self.device, &self.replay) {
            (None, None) => {
                return Err(Invalid::new(
                    &[],
                    "missing key `device` (the receiver's serial port) or `replay` (an NMEA log)",
                ))
            }
            (Some(_), Some(_)) => {
                return Err(Invalid::new(
                    &["replay"],
                    "`device` and `replay` exclude each other: set one",
                ))
            }
            _ => {}
        }
        for (key, path) in [("device", &self.device), ("replay", &self.replay)] {
            if let Some(p) = path {
                if p.as_os_str().is_empty() {
                    return Err(Invalid::new(&[key], "must not be empty"));
                }
                if p.as_os_str().len() > umbra_msg::DEVICE_PATH_LEN - 1 {
                    return Err(Invalid::new(
                        &[key],
                        format!("longer than {} bytes", umbra_msg::DEVICE_PATH_LEN - 1),
                    ));
                }
            }
        }
        if self.name.is_empty() || self.name.len() >= umbra_msg::DEVICE_NAME_LEN {
            return Err(Invalid::new(
                &["name"],
                format!("must be 1 to {} bytes", umbra_msg::DEVICE_NAME_LEN - 1),
            ));
        }
        if !BAUD_RATES.contains(&self.baud) {
            return Err(Invalid::new(
                &["baud"],
                format!(
                    "{} is not a serial baud rate; use one of {BAUD_RATES:?}",
                    self.baud
                ),
            ));
        }
        if !(self.reconnect_min_s > 0.0 && self.reconnect_min_s <= 60.0) {
            return Err(Invalid::new(
                &["reconnect_min_s"],
                "must be > 0 and at most 60 s",
            ));
        }
        if !(self.reconnect_max_s >= self.reconnect_min_s && self.reconnect_max_s <= 600.0) {
            return Err(Invalid::new(
                &["reconnect_max_s"],
                "must be at least reconnect_min_s and at most 600 s",
            ));
        }
        if !(self.replay_speed > 0.0 && self.replay_speed <= 1000.0) {
            return Err(Invalid::new(
                &["replay_speed"],
                "must be > 0 and at most 1000",
            ));
        }
        self.gate.validate().map_err(|e| e.within("gate"))
    }
}
