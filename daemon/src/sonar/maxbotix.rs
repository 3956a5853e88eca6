//! MaxBotix serial codec: turns one free-running sensor's byte stream (`R` + digits + CR,
//! 9600 8N1) into [`Reading`]s.
//!
//! Pure: no I/O, no clock, no heap allocation. Time comes in with the bytes: each reading
//! carries the `mono_ns` of the chunk in which its CR arrived.
//!
//! Strict by design, unlike ArduPilot's driver, which averages every reading since its last
//! update, skips non-digits and assumes inches (so a millimetre model reads 25.4 times too far).
//! Here the model decides the unit and the digit count ([`ModelSpec::serial_digits`]: 3 for LV
//! inches, 4 for HRLV millimetres); a reading is exactly `R`, that many digits and CR, and its
//! value must lie within the model's range. Anything else is counted in [`SerialStats`] and
//! dropped, never averaged in: the tail of a reading cut off by opening the port, line noise
//! (also what a TTL sensor looks like without its inverter), too few or too many digits, a
//! missing CR, a value out of range. Several readings are never merged; every good one comes
//! out on its own.

use thiserror::Error;

use super::model::ModelSpec;
use super::{Echo, Reading};

/// MaxBotix sensors talk at 9600 baud, 8N1 (TTL-level and inverted on the TX pin).
pub const BAUD: u32 = 9600;

/// Why bytes of the stream did not make a reading.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SerialError {
    /// A run of bytes outside any reading (up to the next CR or `R`): line noise, a missing
    /// inverter, or the tail of a reading that began before the port was opened.
    #[error("bytes outside a reading")]
    Noise,
    /// A new `R` arrived before the reading's CR (a missing CR, or a reading cut short).
    #[error("reading cut short by the next `R`")]
    Truncated,
    /// CR after fewer digits than the model sends.
    #[error("{got} digits, the model sends {expected}")]
    TooFewDigits {
        /// Digits seen.
        got: u8,
        /// Digits the model sends.
        expected: u8,
    },
    /// A digit where the CR should be.
    #[error("more digits than the model sends")]
    TooManyDigits,
    /// A byte that is neither a digit, `R` nor CR inside a reading.
    #[error("byte 0x{0:02x} inside a reading")]
    BadByte(u8),
    /// A well-formed reading outside the model's range.
    #[error("reading {0} outside the model's range")]
    OutOfRange(u32),
}

/// Counters of a [`SerialDecoder`], monotonic since it was created.
///
/// Every attempt lands in exactly one counter: `readings_good`, `out_of_range` (well formed,
/// value outside the model's range), `malformed` (truncated, too few or too many digits, a
/// bad byte) or `noise` (one per run of bytes outside any reading).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SerialStats {
    /// Bytes pushed into the decoder.
    pub bytes: u64,
    /// Readings decoded and in range.
    pub readings_good: u64,
    /// Readings dropped as malformed.
    pub malformed: u64,
    /// Well-formed readings outside the model's range.
    pub out_of_range: u64,
    /// Runs of bytes outside any reading.
    pub noise: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// Between readings; `noise` is true inside a run of stray bytes already counted.
    Hunt { noise: bool },
    /// After `R`: `got` digits so far, worth `value`.
    Digits { got: u8, value: u32 },
    /// A broken reading is discarded up to the next CR or `R`.
    Skip,
}

/// Decodes the serial stream of one sensor.
#[derive(Debug, Clone)]
pub struct SerialDecoder {
    sensor: u8,
    model: ModelSpec,
    state: State,
    stats: SerialStats,
}

/// The model has no serial output (`serial_digits = 0`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[error("the model has no serial output")]
pub struct NoSerialOutput;

impl SerialDecoder {
    /// A decoder for sensor `sensor` of model `model`, with zeroed counters.
    pub fn new(sensor: u8, model: ModelSpec) -> Result<Self, NoSerialOutput> {
        if !model.has_serial() {
            return Err(NoSerialOutput);
        }
        Ok(Self {
            sensor,
            model,
            state: State::Hunt { noise: false },
            stats: SerialStats::default(),
        })
    }

    /// Feeds `bytes`, which arrived at `mono_ns`; calls `on_reading` for every reading or
    /// rejection, in stream order.
    pub fn push(
        &mut self,
        bytes: &[u8],
        mono_ns: u64,
        mut on_reading: impl FnMut(Result<Reading, SerialError>),
    ) {
        self.stats.bytes += bytes.len() as u64;
        for &b in bytes {
            if let Some(result) = self.step(b, mono_ns) {
                self.count(&result);
                on_reading(result);
            }
        }
    }

    /// Forgets a reading in flight (the port was closed: its rest will never come). Not
    /// counted; the counters keep running.
    pub fn reset(&mut self) {
        self.state = State::Hunt { noise: false };
    }

    /// End of stream: counts a reading left incomplete as malformed and reports it.
    pub fn finish(&mut self) -> Option<SerialError> {
        let cut = matches!(self.state, State::Digits { .. });
        self.state = State::Hunt { noise: false };
        if cut {
            self.stats.malformed += 1;
            return Some(SerialError::Truncated);
        }
        None
    }

    /// The counters so far.
    pub fn stats(&self) -> SerialStats {
        self.stats
    }

    /// The sensor this decoder reads.
    pub fn sensor(&self) -> u8 {
        self.sensor
    }

    fn count(&mut self, result: &Result<Reading, SerialError>) {
        let s = &mut self.stats;
        match result {
            Ok(_) => s.readings_good += 1,
            Err(SerialError::Noise) => s.noise += 1,
            Err(SerialError::OutOfRange(_)) => s.out_of_range += 1,
            Err(_) => s.malformed += 1,
        }
    }

    fn step(&mut self, b: u8, mono_ns: u64) -> Option<Result<Reading, SerialError>> {
        const START: State = State::Digits { got: 0, value: 0 };
        let digits = self.model.serial_digits;
        match self.state {
            State::Hunt { noise } => match b {
                b'R' => {
                    self.state = START;
                    None
                }
                b'\r' => {
                    self.state = State::Hunt { noise: false };
                    (!noise).then_some(Err(SerialError::Noise))
                }
                _ => {
                    self.state = State::Hunt { noise: true };
                    (!noise).then_some(Err(SerialError::Noise))
                }
            },
            State::Skip => {
                match b {
                    b'R' => self.state = START,
                    b'\r' => self.state = State::Hunt { noise: false },
                    _ => {}
                }
                None
            }
            State::Digits { got, value } => match b {
                b'0'..=b'9' if got < digits => {
                    self.state = State::Digits {
                        got: got + 1,
                        value: value * 10 + u32::from(b - b'0'),
                    };
                    None
                }
                b'0'..=b'9' => {
                    self.state = State::Skip;
                    Some(Err(SerialError::TooManyDigits))
                }
                b'\r' if got < digits => {
                    self.state = State::Hunt { noise: false };
                    Some(Err(SerialError::TooFewDigits {
                        got,
                        expected: digits,
                    }))
                }
                b'\r' => {
                    self.state = State::Hunt { noise: false };
                    Some(match self.model.from_serial(value) {
                        Ok(r) => Ok(Reading {
                            sensor: self.sensor,
                            mono_ns,
                            cycle: None,
                            echo: Echo::Range {
                                value: r.value,
                                range_m: r.range_m,
                                pulse_us: None,
                            },
                        }),
                        Err(_) => Err(SerialError::OutOfRange(value)),
                    })
                }
                b'R' => {
                    self.state = START;
                    Some(Err(SerialError::Truncated))
                }
                _ => {
                    self.state = State::Skip;
                    Some(Err(SerialError::BadByte(b)))
                }
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sonar::model::{HC_SR04, HRLV_MAXSONAR_EZ, LV_MAXSONAR_EZ};

    fn decode(model: ModelSpec, bytes: &[u8]) -> (Vec<Result<Reading, SerialError>>, SerialStats) {
        let mut d = SerialDecoder::new(2, model).unwrap();
        let mut out = Vec::new();
        d.push(bytes, 7, |r| out.push(r));
        (out, d.stats())
    }

    fn values(out: &[Result<Reading, SerialError>]) -> Vec<Result<u32, SerialError>> {
        out.iter()
            .map(|r| r.map(|r| r.echo.value().unwrap_or(u32::MAX)))
            .collect()
    }

    #[test]
    fn good_lv_readings_are_inches() {
        let (out, stats) = decode(LV_MAXSONAR_EZ, b"R039\rR254\rR006\r");
        assert_eq!(values(&out), vec![Ok(39), Ok(254), Ok(6)]);
        let r = out[0].unwrap();
        assert_eq!((r.sensor, r.mono_ns, r.cycle), (2, 7, None));
        assert!((r.echo.range_m().unwrap() - 0.9906).abs() < 1e-9);
        assert_eq!(
            stats,
            SerialStats {
                bytes: 15,
                readings_good: 3,
                ..SerialStats::default()
            }
        );
    }

    #[test]
    fn hrlv_readings_are_four_digit_millimetres() {
        let (out, _) = decode(HRLV_MAXSONAR_EZ, b"R1234\rR039\r");
        assert_eq!(
            values(&out),
            vec![
                Ok(1234),
                Err(SerialError::TooFewDigits {
                    got: 3,
                    expected: 4
                })
            ]
        );
        assert!((out[0].unwrap().echo.range_m().unwrap() - 1.234).abs() < 1e-12);
        // An LV decoder refuses the HRLV's four digits instead of reading 123 in.
        let (out, _) = decode(LV_MAXSONAR_EZ, b"R1234\r");
        assert_eq!(values(&out), vec![Err(SerialError::TooManyDigits)]);
    }

    #[test]
    fn truncated_first_reading_is_noise() {
        // The port opened in the middle of "R123\r".
        let (out, stats) = decode(LV_MAXSONAR_EZ, b"23\rR045\r");
        assert_eq!(values(&out), vec![Err(SerialError::Noise), Ok(45)]);
        assert_eq!((stats.noise, stats.readings_good), (1, 1));
    }

    #[test]
    fn every_malformed_kind_is_counted_and_dropped() {
        let cases: &[(&[u8], SerialError)] = &[
            (
                b"R12\r",
                SerialError::TooFewDigits {
                    got: 2,
                    expected: 3,
                },
            ),
            (
                b"R\r",
                SerialError::TooFewDigits {
                    got: 0,
                    expected: 3,
                },
            ),
            (b"R1234\r", SerialError::TooManyDigits),
            (b"R12x\r", SerialError::BadByte(b'x')),
            (b"R123\n", SerialError::BadByte(b'\n')),
            (b"R1 2\r", SerialError::BadByte(b' ')),
            (b"R123R", SerialError::Truncated),
            (b"R1R", SerialError::Truncated),
        ];
        for (bytes, kind) in cases {
            let (out, stats) = decode(LV_MAXSONAR_EZ, bytes);
            assert_eq!(out.first().copied(), Some(Err(*kind)), "{bytes:?}");
            assert_eq!(stats.malformed, 1, "{bytes:?}");
            assert_eq!(stats.readings_good, 0, "{bytes:?}");
        }
    }

    #[test]
    fn missing_cr_does_not_merge_readings() {
        let (out, stats) = decode(LV_MAXSONAR_EZ, b"R100R101\rR102\r");
        assert_eq!(
            values(&out),
            vec![Err(SerialError::Truncated), Ok(101), Ok(102)]
        );
        assert_eq!((stats.malformed, stats.readings_good), (1, 2));
    }

    #[test]
    fn out_of_range_is_counted_apart() {
        let (out, stats) = decode(LV_MAXSONAR_EZ, b"R005\rR256\rR999\rR000\r");
        assert_eq!(
            values(&out),
            vec![
                Err(SerialError::OutOfRange(5)),
                Err(SerialError::OutOfRange(256)),
                Err(SerialError::OutOfRange(999)),
                Err(SerialError::OutOfRange(0)),
            ]
        );
        assert_eq!((stats.out_of_range, stats.malformed), (4, 0));
    }

    #[test]
    fn noise_runs_count_once_and_resync() {
        // A missing inverter turns every byte into garbage; a burst between readings too.
        let (out, stats) = decode(LV_MAXSONAR_EZ, b"\xfa\x0b\x99R050\r\x00\x00\rR051\r\r");
        assert_eq!(
            values(&out),
            vec![
                Err(SerialError::Noise),
                Ok(50),
                Err(SerialError::Noise),
                Ok(51),
                Err(SerialError::Noise)
            ]
        );
        assert_eq!(stats.noise, 3);
    }

    #[test]
    fn a_bad_reading_skips_to_the_next_cr_without_counting_twice() {
        let (out, stats) = decode(LV_MAXSONAR_EZ, b"R1x2345678\rR077\r");
        assert_eq!(values(&out), vec![Err(SerialError::BadByte(b'x')), Ok(77)]);
        assert_eq!((stats.malformed, stats.noise), (1, 0));
    }

    #[test]
    fn readings_split_across_chunks_take_the_time_of_their_cr() {
        let mut d = SerialDecoder::new(0, LV_MAXSONAR_EZ).unwrap();
        let mut out = Vec::new();
        d.push(b"R0", 100, |r| out.push(r));
        d.push(b"4", 200, |r| out.push(r));
        d.push(b"2\rR04", 300, |r| out.push(r));
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].unwrap().mono_ns, 300);
        assert_eq!(out[0].unwrap().echo.value(), Some(42));
        assert_eq!(d.finish(), Some(SerialError::Truncated));
        assert_eq!(d.stats().malformed, 1);
        assert_eq!(d.finish(), None);
    }

    #[test]
    fn reset_forgets_without_counting() {
        let mut d = SerialDecoder::new(0, LV_MAXSONAR_EZ).unwrap();
        d.push(b"R04", 0, |_| {});
        d.reset();
        let mut out = Vec::new();
        d.push(b"2\rR042\r", 1, |r| out.push(r));
        assert_eq!(values(&out), vec![Err(SerialError::Noise), Ok(42)]);
        assert_eq!(d.stats().malformed, 0);
    }

    #[test]
    fn models_without_serial_output_are_refused() {
        assert_eq!(
            SerialDecoder::new(0, HC_SR04).map(|_| ()),
            Err(NoSerialOutput)
        );
    }
}
