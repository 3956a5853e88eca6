//! Sonar sensor models: the unit a model reports in, its serial format, its pulse-width scale,
//! its range limits and its reading period, and the conversions from what a sensor sends to
//! metres.
//!
//! Pure: no I/O, no clock. The numbers live in a table (the built-in [`BUILTIN_MODELS`], which
//! the `[sonar.models]` configuration table extends or overrides), never in the codecs: an
//! LV-MaxSonar's pulse is 147 µs per inch of range, an HRLV's 1 µs per mm, while an HC-SR04 or
//! Ping gives the raw round-trip echo, 58 µs per cm of range (sound covers the distance twice).
//! Dividing a round-trip echo by the one-way figure (29 µs/cm, 74 µs/in) reports twice the
//! distance; with the scale a property of the model, no codec can make that mistake.

use serde::{Deserialize, Serialize};

use crate::config::invalid::Invalid;

/// Extra pulse width tolerated past either end of a model's range, µs, on top of half a unit:
/// a microcontroller's `micros()` ticks in 4 µs steps and `pulseIn` adds a few µs, so a target
/// at the minimum range can time a hair under it.
pub const PULSE_TOLERANCE_US: f64 = 16.0;

/// The unit a model reports ranges in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RangeUnit {
    /// Inches (LV-MaxSonar).
    #[serde(rename = "in")]
    Inch,
    /// Centimetres (HC-SR04, Ping).
    #[serde(rename = "cm")]
    Centimetre,
    /// Millimetres (HRLV-MaxSonar).
    #[serde(rename = "mm")]
    Millimetre,
}

impl RangeUnit {
    /// Metres in one unit.
    pub const fn metres(self) -> f64 {
        match self {
            RangeUnit::Inch => 0.0254,
            RangeUnit::Centimetre => 0.01,
            RangeUnit::Millimetre => 0.001,
        }
    }

    /// The unit's symbol, as written in the configuration.
    pub const fn symbol(self) -> &'static str {
        match self {
            RangeUnit::Inch => "in",
            RangeUnit::Centimetre => "cm",
            RangeUnit::Millimetre => "mm",
        }
    }
}

/// One sensor model: an entry of the models table (`[sonar.models.<name>]`).
///
/// `min_range`, `max_range` and `max_reading` are in `unit`, as the datasheets give them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    /// Unit of the serial digits, of the pulse scale and of the range limits: `in`, `cm`, `mm`.
    pub unit: RangeUnit,
    /// Digits after the `R` of a serial reading (3 for LV inches, 4 for HRLV millimetres);
    /// 0 when the model has no serial output.
    #[serde(default)]
    pub serial_digits: u8,
    /// Pulse width per unit of range, µs: 147 for LV (µs per inch), 1 for HRLV (µs per mm),
    /// 58 for an HC-SR04 round-trip echo (µs per cm of range). 0 when the model has no pulse
    /// output.
    #[serde(default)]
    pub pulse_us_per_unit: f64,
    /// Closest range the sensor reports; anything closer reads as this (LV: 6 in). A reading
    /// at it means "something at this range or closer".
    pub min_range: f64,
    /// Farthest range the sensor can see; a reading at or beyond it means nothing in range.
    pub max_range: f64,
    /// Largest value the sensor puts out, when above `max_range` (LV serial: 255 in; HC-SR04:
    /// its no-echo pulse of ~38 ms, 655 cm). Readings above it are out of range and dropped.
    /// Default: `max_range`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_reading: Option<f64>,
    /// Time one reading takes, ms (LV: 49). Chained sensors fire one after the other, so a
    /// chain cycle lasts at least the sum of its sensors' periods.
    pub period_ms: u32,
}

/// LV-MaxSonar-EZ (MB1000–MB1040): 6–254 in, serial `R` + 3 digits of inches up to 255, pulse
/// width 147 µs/in, 49 ms per reading.
pub const LV_MAXSONAR_EZ: ModelSpec = ModelSpec {
    unit: RangeUnit::Inch,
    serial_digits: 3,
    pulse_us_per_unit: 147.0,
    min_range: 6.0,
    max_range: 254.0,
    max_reading: Some(255.0),
    period_ms: 49,
};

/// HRLV-MaxSonar-EZ (MB1003–MB1043): 300–5000 mm, serial `R` + 4 digits of millimetres, pulse
/// width 1 µs/mm, 100 ms per reading.
pub const HRLV_MAXSONAR_EZ: ModelSpec = ModelSpec {
    unit: RangeUnit::Millimetre,
    serial_digits: 4,
    pulse_us_per_unit: 1.0,
    min_range: 300.0,
    max_range: 5000.0,
    max_reading: None,
    period_ms: 100,
};

/// HC-SR04: 2–400 cm, round-trip echo 58 µs per cm of range, no serial output; the echo pin
/// stays high ~38 ms (655 cm) when nothing answers; at least 60 ms between readings.
pub const HC_SR04: ModelSpec = ModelSpec {
    unit: RangeUnit::Centimetre,
    serial_digits: 0,
    pulse_us_per_unit: 58.0,
    min_range: 2.0,
    max_range: 400.0,
    max_reading: Some(700.0),
    period_ms: 60,
};

/// The models every configuration knows, by the name a sensor's `model` key uses.
pub const BUILTIN_MODELS: &[(&str, ModelSpec)] = &[
    ("lv_maxsonar_ez", LV_MAXSONAR_EZ),
    ("hrlv_maxsonar_ez", HRLV_MAXSONAR_EZ),
    ("hc_sr04", HC_SR04),
];

/// The built-in model called `name`.
pub fn builtin(name: &str) -> Option<ModelSpec> {
    BUILTIN_MODELS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|&(_, m)| m)
}

/// A range a model accepted: its value in the model's unit and in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelRange {
    /// The range in the model's unit, rounded to a whole unit (what the stuck-sensor check
    /// compares: pulse-timing jitter of a few µs does not change it).
    pub value: u32,
    /// The range, metres (from the exact pulse width, not the rounded value).
    pub range_m: f64,
}

/// A value outside what the model can report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OutOfRange;

impl ModelSpec {
    /// The largest value the sensor puts out.
    pub fn max_reading(&self) -> f64 {
        self.max_reading.unwrap_or(self.max_range)
    }

    /// True when the model sends `R` + digits on a serial line.
    pub fn has_serial(&self) -> bool {
        self.serial_digits > 0
    }

    /// True when the model has a pulse-width (or echo) output.
    pub fn has_pulse(&self) -> bool {
        self.pulse_us_per_unit > 0.0
    }

    /// Closest reportable range, metres.
    pub fn min_range_m(&self) -> f64 {
        self.min_range * self.unit.metres()
    }

    /// Range at and beyond which a reading means "nothing there", metres.
    pub fn max_range_m(&self) -> f64 {
        self.max_range * self.unit.metres()
    }

    /// A serial reading (the digits after `R`, in the model's unit), checked against
    /// `min_range..=max_reading`.
    pub fn from_serial(&self, value: u32) -> Result<ModelRange, OutOfRange> {
        let v = f64::from(value);
        if !(self.min_range..=self.max_reading()).contains(&v) {
            return Err(OutOfRange);
        }
        Ok(ModelRange {
            value,
            range_m: v * self.unit.metres(),
        })
    }

    /// A pulse width, µs, converted with the model's scale and checked against its range
    /// (with half a unit plus [`PULSE_TOLERANCE_US`] of slack at either end).
    pub fn from_pulse_us(&self, pulse_us: u32) -> Result<ModelRange, OutOfRange> {
        if !self.has_pulse() {
            return Err(OutOfRange);
        }
        let us = f64::from(pulse_us);
        let units = us / self.pulse_us_per_unit;
        let slack = 0.5 + PULSE_TOLERANCE_US / self.pulse_us_per_unit;
        // NaN is in no range.
        if !(self.min_range - slack..=self.max_reading() + slack).contains(&units) {
            return Err(OutOfRange);
        }
        // In range, so the rounded value fits a u32 (validated limits are far below it).
        let value = units.round().clamp(0.0, f64::from(u32::MAX)) as u32;
        Ok(ModelRange {
            value,
            range_m: units * self.unit.metres(),
        })
    }

    /// Checks the entry. The error names the key within the model's table.
    pub fn validate(&self) -> Result<(), Invalid> {
        if !matches!(self.serial_digits, 0 | 3 | 4) {
            return Err(Invalid::new(
                &["serial_digits"],
                format!(
                    "must be 0 (no serial output), 3 (LV inches) or 4 (HRLV millimetres), got {}",
                    self.serial_digits
                ),
            ));
        }
        if !(self.pulse_us_per_unit.is_finite() && self.pulse_us_per_unit >= 0.0) {
            return Err(Invalid::new(
                &["pulse_us_per_unit"],
                format!(
                    "must be a finite number >= 0 (0: no pulse output), got {}",
                    self.pulse_us_per_unit
                ),
            ));
        }
        if !self.has_serial() && !self.has_pulse() {
            return Err(Invalid::new(
                &["serial_digits"],
                "the model needs an output: serial_digits > 0 or pulse_us_per_unit > 0",
            ));
        }
        if !(self.min_range.is_finite() && self.min_range > 0.0) {
            return Err(Invalid::new(
                &["min_range"],
                format!("must be a finite number > 0, got {}", self.min_range),
            ));
        }
        if !(self.max_range.is_finite() && self.max_range > self.min_range) {
            return Err(Invalid::new(
                &["max_range"],
                format!(
                    "must be a finite number > min_range ({}), got {}",
                    self.min_range, self.max_range
                ),
            ));
        }
        let max_m = self.max_reading() * self.unit.metres();
        if !(self.max_reading().is_finite()
            && self.max_reading() >= self.max_range
            && max_m <= 100.0)
        {
            return Err(Invalid::new(
                &["max_reading"],
                format!(
                    "must be at least max_range ({}) and at most 100 m, got {}",
                    self.max_range,
                    self.max_reading()
                ),
            ));
        }
        if self.has_serial() {
            let largest = 10f64.powi(i32::from(self.serial_digits)) - 1.0;
            if self.max_reading() > largest {
                return Err(Invalid::new(
                    &["max_reading"],
                    format!(
                        "{} does not fit in {} serial digits",
                        self.max_reading(),
                        self.serial_digits
                    ),
                ));
            }
        }
        if !(1..=1000).contains(&self.period_ms) {
            return Err(Invalid::new(
                &["period_ms"],
                format!("must be 1 to 1000 ms, got {}", self.period_ms),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn builtins_are_valid() {
        for (name, m) in BUILTIN_MODELS {
            assert_eq!(m.validate(), Ok(()), "{name}");
            assert_eq!(builtin(name), Some(*m));
        }
        assert_eq!(builtin("srf04"), None);
    }

    #[test]
    fn lv_pulse_is_147_us_per_inch() {
        let r = LV_MAXSONAR_EZ.from_pulse_us(147 * 100).unwrap();
        assert_eq!(r.value, 100);
        assert!(close(r.range_m, 2.54, 1e-9));
        // cm = µs / 57.9 (147 / 2.54 = 57.87).
        let r = LV_MAXSONAR_EZ.from_pulse_us(5790).unwrap();
        assert!(close(r.range_m * 100.0, 100.0, 0.1), "{}", r.range_m);
    }

    #[test]
    fn lv_serial_is_inches() {
        let r = LV_MAXSONAR_EZ.from_serial(39).unwrap();
        assert!(close(r.range_m, 0.9906, 1e-9));
        assert_eq!(LV_MAXSONAR_EZ.from_serial(5), Err(OutOfRange));
        assert!(LV_MAXSONAR_EZ.from_serial(6).is_ok());
        assert!(LV_MAXSONAR_EZ.from_serial(255).is_ok());
        assert_eq!(LV_MAXSONAR_EZ.from_serial(256), Err(OutOfRange));
    }

    #[test]
    fn hrlv_is_millimetres() {
        let r = HRLV_MAXSONAR_EZ.from_serial(1234).unwrap();
        assert!(close(r.range_m, 1.234, 1e-12));
        let r = HRLV_MAXSONAR_EZ.from_pulse_us(1234).unwrap();
        assert!(close(r.range_m, 1.234, 1e-12));
        assert_eq!(HRLV_MAXSONAR_EZ.from_serial(299), Err(OutOfRange));
        assert_eq!(HRLV_MAXSONAR_EZ.from_serial(5001), Err(OutOfRange));
    }

    #[test]
    fn hc_sr04_echo_is_round_trip() {
        // A target at 20 cm: sound travels 40 cm, 1160 µs of echo.
        let echo_us = 1160;
        let r = HC_SR04.from_pulse_us(echo_us).unwrap();
        assert!(close(r.range_m, 0.20, 1e-9));
        assert_eq!(r.value, 20);
        // The seed paper's formula divides the same echo by the one-way figure: twice as far.
        let paper_cm = f64::from(echo_us) / 29.0;
        assert!(close(paper_cm / (r.range_m * 100.0), 2.0, 1e-9));
        // Its inch formula (/74) errs by the same factor against inches = µs / 148.
        let paper_in = f64::from(echo_us) / 74.0;
        let in_of_ours = r.range_m / RangeUnit::Inch.metres();
        assert!(
            close(paper_in / in_of_ours, 2.0, 0.01),
            "{paper_in} {in_of_ours}"
        );
        // No echo: the pin stays high ~38 ms, 655 cm, which is beyond max_range (clear) but
        // still a reading, not garbage.
        let r = HC_SR04.from_pulse_us(38_000).unwrap();
        assert!(r.range_m >= HC_SR04.max_range_m());
    }

    #[test]
    fn pulse_slack_covers_timer_jitter_only() {
        // 6 in is 882 µs; a few µs short still reads (as a hair under 6 in).
        assert!(LV_MAXSONAR_EZ.from_pulse_us(878).is_ok());
        assert_eq!(LV_MAXSONAR_EZ.from_pulse_us(700), Err(OutOfRange));
        assert_eq!(LV_MAXSONAR_EZ.from_pulse_us(0), Err(OutOfRange));
        assert_eq!(LV_MAXSONAR_EZ.from_pulse_us(60_000), Err(OutOfRange));
        assert_eq!(LV_MAXSONAR_EZ.from_pulse_us(u32::MAX), Err(OutOfRange));
    }

    #[test]
    fn validation_names_the_key() {
        let bad = |f: fn(&mut ModelSpec)| {
            let mut m = LV_MAXSONAR_EZ;
            f(&mut m);
            m.validate().map_err(|e| e.key_path())
        };
        assert_eq!(bad(|m| m.serial_digits = 5), Err("serial_digits".into()));
        assert_eq!(
            bad(|m| m.pulse_us_per_unit = f64::NAN),
            Err("pulse_us_per_unit".into())
        );
        assert_eq!(bad(|m| m.min_range = 0.0), Err("min_range".into()));
        assert_eq!(bad(|m| m.max_range = 3.0), Err("max_range".into()));
        assert_eq!(
            bad(|m| m.max_reading = Some(1000.0)),
            Err("max_reading".into())
        );
        assert_eq!(
            bad(|m| m.max_reading = Some(100.0)),
            Err("max_reading".into())
        );
        assert_eq!(bad(|m| m.period_ms = 0), Err("period_ms".into()));
        assert_eq!(
            bad(|m| {
                m.serial_digits = 0;
                m.pulse_us_per_unit = 0.0;
            }),
            Err("serial_digits".into())
        );
    }
}
