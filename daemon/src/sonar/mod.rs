//! Sonar rangefinders: sensor codecs, sequencing and the obstacle model.
//!
//! Pure: no I/O, no clock. The device tasks own the serial ports and pass bytes in with their
//! arrival time (`mono_ns`, CLOCK_MONOTONIC); everything here turns them into values:
//!
//! - [`model`]: the per-model table (unit, serial digits, pulse scale, range, period) and the
//!   conversions to metres;
//! - [`maxbotix`]: the MaxBotix serial stream (`R` + digits + CR) of one free-running sensor;
//! - [`bridge`]: the line protocol of the pulse-width bridge, a small microcontroller that
//!   times a chain of sensors (chained LV sensors cannot use their serial output: with BW high,
//!   TX carries the chaining pulse);
//! - [`sequence`]: sensors' readings -> one cycle of the array (free-running on a timer, or a
//!   chain, commanded or constant loop), with missing, out-of-order and overrun reports;
//! - [`obstacle`]: cycles -> ranges with a validity code, left / centre / right sectors, the
//!   nearest obstacle and the caution / stop flags ([`ObstacleFrame`]);
//! - [`config`]: the `[sonar]` configuration types and their validation;
//! - [`wire`]: the `obstacles` sample;
//! - [`array`]: all of the above as the core drives it: port traffic in, samples out.
//!
//! The one exception is `task`, the device tasks that own the ports and feed the [`Array`].

pub mod array;
pub mod bridge;
pub mod config;
pub mod maxbotix;
pub mod model;
pub mod obstacle;
pub mod sequence;
pub(crate) mod task;
pub mod wire;

pub use array::{Array, PortProblem};
pub use bridge::{BridgeDecoder, BridgeError, BridgeMessage, BridgeStats};
pub use config::SonarConfig;
pub use maxbotix::{SerialDecoder, SerialError, SerialStats};
pub use model::{ModelSpec, RangeUnit};
pub use obstacle::{ObstacleConfig, ObstacleFrame, ObstacleModel, Validity};
pub use sequence::{Cycle, SequenceStats, Sequencer, SequencingMode};

/// Most sensors one array has (the bridge protocol's ids are one digit, 0..=7; the bus payload
/// is fixed-size).
pub const MAX_SENSORS: usize = 8;

/// One reading of one sensor, as a codec decoded it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// The sensor's id (its `id` in the configuration; on a chain, its position).
    pub sensor: u8,
    /// CLOCK_MONOTONIC when the reading's last byte arrived, ns.
    pub mono_ns: u64,
    /// The bridge's cycle number, for readings from a bridge.
    pub cycle: Option<u32>,
    /// What the sensor reported.
    pub echo: Echo,
}

/// What a sensor reported in one reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Echo {
    /// A range.
    Range {
        /// The range in the model's unit, rounded to a whole unit (what the sensor sent on
        /// serial; the pulse width divided by the model's scale from a bridge).
        value: u32,
        /// The range, metres.
        range_m: f64,
        /// The pulse width the bridge timed, µs (None for serial readings).
        pulse_us: Option<u32>,
    },
    /// The bridge saw no pulse from the sensor within its timeout (unplugged, broken chain,
    /// dead sensor).
    NoPulse,
}

impl Echo {
    /// The range in metres, if there is one.
    pub fn range_m(&self) -> Option<f64> {
        match self {
            Echo::Range { range_m, .. } => Some(*range_m),
            Echo::NoPulse => None,
        }
    }

    /// The value in the model's unit, if there is one.
    pub fn value(&self) -> Option<u32> {
        match self {
            Echo::Range { value, .. } => Some(*value),
            Echo::NoPulse => None,
        }
    }
}

/// One configured sensor, resolved: its id, its model's numbers and where it sits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorSpec {
    /// The sensor's id, 0..=7 (on a chain, its position: 0 fires first).
    pub id: u8,
    /// Its model.
    pub model: ModelSpec,
    /// Where it sits on the body: its face's position and the yaw it faces (sonars are
    /// mounted level).
    pub mount: crate::body::Mount,
    /// Full width of its beam, degrees (depends on the model variant: an LV EZ0 is the
    /// widest, an EZ4 the narrowest).
    pub beam_width_deg: f64,
}

/// A set of sensors, one bit per sensor id (bit 0 = sensor 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct SensorMask(pub u8);

impl SensorMask {
    /// No sensor.
    pub const EMPTY: SensorMask = SensorMask(0);

    /// Sensors `0..count`.
    pub const fn first(count: usize) -> SensorMask {
        if count >= 8 {
            SensorMask(0xff)
        } else {
            SensorMask(((1u16 << count) - 1) as u8)
        }
    }

    /// True when `sensor` is in the set.
    pub const fn contains(self, sensor: u8) -> bool {
        sensor < 8 && self.0 & (1 << sensor) != 0
    }

    /// Adds `sensor` (ids past 7 are ignored).
    pub fn insert(&mut self, sensor: u8) {
        if sensor < 8 {
            self.0 |= 1 << sensor;
        }
    }

    /// True when no sensor is in the set.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// Number of sensors in the set.
    pub const fn len(self) -> u32 {
        self.0.count_ones()
    }

    /// The ids in the set, ascending.
    pub fn iter(self) -> impl Iterator<Item = u8> {
        (0..8u8).filter(move |&s| self.contains(s))
    }
}
