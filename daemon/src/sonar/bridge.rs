//! Pulse-width bridge codec: the line protocol of the small microcontroller that times a chain
//! of sensors' PW pins and reports each pulse on one serial port.
//!
//! Pure: no I/O, no clock, no heap allocation. Time comes in with the bytes: each message
//! carries the `mono_ns` of the chunk in which its line ended.
//!
//! Chained LV-MaxSonar sensors cannot be read on serial: with BW high their TX pin carries the
//! pulse that fires the next sensor. So the bridge times the PW pins and sends, in ASCII so that
//! a terminal shows what it does, one checksummed line per event (the full grammar, with the
//! firmware's side, is in `config/sonar-bridge/README.md`):
//!
//! ```text
//! $SBS,<version>,<mode>,<sensors>*HH   status: at boot and in answer to `?`; mode C or L
//! $SBC,<cycle>*HH                      a chain cycle starts (first sensor strobed)
//! $SB,<cycle>,<id>,<pulse_us>*HH       sensor <id> of that cycle: its pulse width, µs
//! $SB,<cycle>,<id>,T*HH                sensor <id> gave no pulse within the bridge's timeout
//! ```
//!
//! `HH` is the XOR of the bytes between `$` and `*` in two hex digits, as in NMEA 0183; a line
//! ends with CR LF (CR or LF alone also end it). The daemon sends single command bytes:
//! [`CMD_TRIGGER`] (`T`, run one chain cycle: the commanded loop) and [`CMD_STATUS`] (`?`).
//! Every line is verified, parsed strictly and converted with the sensor's model; lines that
//! fail are counted in [`BridgeStats`] and dropped.

use core::fmt::Write as _;

use thiserror::Error;

use super::model::ModelSpec;
use super::sequence::SequencingMode;
use super::{Echo, Reading, MAX_SENSORS};

/// Command byte: run one chain cycle (commanded loop).
pub const CMD_TRIGGER: u8 = b'T';
/// Command byte: send a status line.
pub const CMD_STATUS: u8 = b'?';
/// The protocol version this codec speaks, sent in the status line.
pub const PROTOCOL_VERSION: u8 = 1;
/// Default baud rate of the bridge's port (8N1). At 115200 a 26-byte line takes 2.3 ms.
pub const DEFAULT_BAUD: u32 = 115_200;
/// Longest line kept, from `$` to the checksum digits, terminator excluded. The longest valid
/// line, `$SB,4294967295,7,999999*HH`, has 26 bytes.
pub const MAX_LINE_LEN: usize = 40;
/// Most digits of a pulse width, µs.
const MAX_PULSE_DIGITS: usize = 6;
/// Most digits of a cycle number (u32).
const MAX_CYCLE_DIGITS: usize = 10;

// ---------------------------------------------------------------------------------------------
// Lines
// ---------------------------------------------------------------------------------------------

/// How the bridge runs the chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BridgeMode {
    /// `C`: one chain cycle per [`CMD_TRIGGER`].
    Commanded,
    /// `L`: the chain free-runs (last TX wired back to the first RX).
    ConstantLoop,
}

impl BridgeMode {
    /// The mode's letter on the wire.
    pub const fn letter(self) -> u8 {
        match self {
            BridgeMode::Commanded => b'C',
            BridgeMode::ConstantLoop => b'L',
        }
    }
}

/// How a bridge's status line disagrees with the configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum StatusMismatch {
    /// The firmware speaks another protocol version.
    #[error("bridge speaks protocol version {0}, the daemon {PROTOCOL_VERSION}")]
    Version(u8),
    /// The firmware runs the chain in another mode than `sequencing` says.
    #[error("bridge runs the chain in {bridge:?} mode, the configuration says {config:?}")]
    Mode {
        /// What the bridge says.
        bridge: BridgeMode,
        /// What the configuration says.
        config: SequencingMode,
    },
    /// The firmware times another number of sensors than are configured.
    #[error("bridge times {bridge} sensors, the configuration has {config}")]
    SensorCount {
        /// What the bridge says.
        bridge: u8,
        /// Sensors configured.
        config: usize,
    },
}

/// Checks a status line (`$SBS`) against the configuration's sequencing and sensor count.
pub fn check_status(
    version: u8,
    mode: BridgeMode,
    sensors: u8,
    sequencing: SequencingMode,
    sensor_count: usize,
) -> Result<(), StatusMismatch> {
    if version != PROTOCOL_VERSION {
        return Err(StatusMismatch::Version(version));
    }
    let expected = match sequencing {
        SequencingMode::Commanded => Some(BridgeMode::Commanded),
        SequencingMode::ConstantLoop => Some(BridgeMode::ConstantLoop),
        SequencingMode::FreeRunning => None,
    };
    if expected != Some(mode) {
        return Err(StatusMismatch::Mode {
            bridge: mode,
            config: sequencing,
        });
    }
    if usize::from(sensors) != sensor_count {
        return Err(StatusMismatch::SensorCount {
            bridge: sensors,
            config: sensor_count,
        });
    }
    Ok(())
}

/// One line of the protocol, as on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Line {
    /// `$SBS,<version>,<mode>,<sensors>`.
    Status {
        /// Protocol version of the firmware.
        version: u8,
        /// How it runs the chain.
        mode: BridgeMode,
        /// Sensors on its chain, 1..=8.
        sensors: u8,
    },
    /// `$SBC,<cycle>`.
    CycleStart {
        /// The bridge's cycle counter (wraps at 2^32).
        cycle: u32,
    },
    /// `$SB,<cycle>,<id>,<pulse_us>`.
    Pulse {
        /// Cycle the pulse belongs to.
        cycle: u32,
        /// Sensor id, its position on the chain (0 fires first).
        sensor: u8,
        /// Pulse width, µs.
        pulse_us: u32,
    },
    /// `$SB,<cycle>,<id>,T`.
    NoPulse {
        /// Cycle the timeout belongs to.
        cycle: u32,
        /// Sensor id.
        sensor: u8,
    },
}

/// Why a framed line was rejected by [`parse_line`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum LineError {
    /// No `*` checksum delimiter, or no `$`.
    #[error("checksum missing")]
    ChecksumMissing,
    /// The `*` is not followed by exactly two hex digits.
    #[error("checksum is not two hex digits")]
    ChecksumBadHex,
    /// The checksum does not match the bytes.
    #[error("checksum mismatch: line says {stated:02X}, bytes give {computed:02X}")]
    ChecksumMismatch {
        /// Value written in the line.
        stated: u8,
        /// XOR of the bytes between `$` and `*`.
        computed: u8,
    },
    /// Not `SB`, `SBC` or `SBS`.
    #[error("unknown line type")]
    UnknownType,
    /// Wrong number of fields for the type.
    #[error("wrong number of fields")]
    FieldCount,
    /// Field `0` (counted from the type, 1 = first data field) is not what the type needs.
    #[error("field {0} is malformed")]
    BadField(u8),
}

impl LineError {
    /// True for the checksum failures, which [`BridgeStats`] counts apart.
    pub fn is_checksum(&self) -> bool {
        matches!(
            self,
            Self::ChecksumMissing | Self::ChecksumBadHex | Self::ChecksumMismatch { .. }
        )
    }
}

fn hex_value(b: u8) -> Option<u8> {
    match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'A'..=b'F' => Some(b - b'A' + 10),
        b'a'..=b'f' => Some(b - b'a' + 10),
        _ => None,
    }
}

/// XOR of `bytes`: the checksum of the bytes between `$` and `*`.
pub fn checksum(bytes: &[u8]) -> u8 {
    bytes.iter().fold(0, |acc, &b| acc ^ b)
}

/// A decimal number of 1..=`max_digits` digits that fits `T`.
fn number<T: TryFrom<u64>>(s: &[u8], max_digits: usize) -> Option<T> {
    if s.is_empty() || s.len() > max_digits || !s.iter().all(u8::is_ascii_digit) {
        return None;
    }
    let v = s
        .iter()
        .fold(0u64, |acc, &d| acc * 10 + u64::from(d - b'0'));
    T::try_from(v).ok()
}

/// Verifies the checksum of one framed line (`$...*HH`, no terminator) and parses it.
pub fn parse_line(line: &[u8]) -> Result<Line, LineError> {
    let Some(rest) = line.strip_prefix(b"$") else {
        return Err(LineError::ChecksumMissing);
    };
    let star = rest
        .iter()
        .rposition(|&b| b == b'*')
        .ok_or(LineError::ChecksumMissing)?;
    let (payload, tail) = (&rest[..star], &rest[star + 1..]);
    let stated = match tail {
        [h, l] => match (hex_value(*h), hex_value(*l)) {
            (Some(h), Some(l)) => (h << 4) | l,
            _ => return Err(LineError::ChecksumBadHex),
        },
        _ => return Err(LineError::ChecksumBadHex),
    };
    let computed = checksum(payload);
    if stated != computed {
        return Err(LineError::ChecksumMismatch { stated, computed });
    }
    let mut fields = payload.split(|&b| b == b',');
    let kind = fields.next().unwrap_or_default();
    let mut f = [&[][..]; 3];
    let mut n = 0;
    for field in fields {
        if n == f.len() {
            return Err(LineError::FieldCount);
        }
        f[n] = field;
        n += 1;
    }
    let bad = LineError::BadField;
    match (kind, n) {
        (b"SB", 3) => {
            let cycle = number(f[0], MAX_CYCLE_DIGITS).ok_or(bad(1))?;
            let sensor = match f[1] {
                [d @ b'0'..=b'7'] => d - b'0',
                _ => return Err(bad(2)),
            };
            if f[2] == b"T" {
                Ok(Line::NoPulse { cycle, sensor })
            } else {
                let pulse_us = number(f[2], MAX_PULSE_DIGITS).ok_or(bad(3))?;
                Ok(Line::Pulse {
                    cycle,
                    sensor,
                    pulse_us,
                })
            }
        }
        (b"SBC", 1) => Ok(Line::CycleStart {
            cycle: number(f[0], MAX_CYCLE_DIGITS).ok_or(bad(1))?,
        }),
        (b"SBS", 3) => {
            let version = number(f[0], 3).ok_or(bad(1))?;
            let mode = match f[1] {
                b"C" => BridgeMode::Commanded,
                b"L" => BridgeMode::ConstantLoop,
                _ => return Err(bad(2)),
            };
            let sensors = match f[2] {
                [d @ b'1'..=b'8'] => d - b'0',
                _ => return Err(bad(3)),
            };
            Ok(Line::Status {
                version,
                mode,
                sensors,
            })
        }
        (b"SB" | b"SBC" | b"SBS", _) => Err(LineError::FieldCount),
        _ => Err(LineError::UnknownType),
    }
}

/// A fixed buffer that `write!` fills; overflowing it is an error, never an allocation.
struct LineBuf<'a> {
    buf: &'a mut [u8; MAX_LINE_LEN + 2],
    len: usize,
}

impl core::fmt::Write for LineBuf<'_> {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        let end = self.len + s.len();
        let dst = self.buf.get_mut(self.len..end).ok_or(core::fmt::Error)?;
        dst.copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}

/// Writes `line` into `buf` as the bridge sends it, checksum and CR LF included; returns the
/// number of bytes written. For tests, simulators and firmware authors.
pub fn encode_line(line: &Line, buf: &mut [u8; MAX_LINE_LEN + 2]) -> usize {
    let mut w = LineBuf { buf, len: 0 };
    // Every line fits (the longest is 26 + 2 bytes), so the writes cannot fail.
    let _ = match *line {
        Line::Status {
            version,
            mode,
            sensors,
        } => write!(w, "$SBS,{version},{},{sensors}", char::from(mode.letter())),
        Line::CycleStart { cycle } => write!(w, "$SBC,{cycle}"),
        Line::Pulse {
            cycle,
            sensor,
            pulse_us,
        } => write!(w, "$SB,{cycle},{sensor},{pulse_us}"),
        Line::NoPulse { cycle, sensor } => write!(w, "$SB,{cycle},{sensor},T"),
    };
    let sum = checksum(w.buf.get(1..w.len).unwrap_or_default());
    let _ = write!(w, "*{sum:02X}\r\n");
    w.len
}

// ---------------------------------------------------------------------------------------------
// Decoder
// ---------------------------------------------------------------------------------------------

/// What the bridge told the daemon.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BridgeMessage {
    /// A sensor's reading (a range, or [`Echo::NoPulse`] when it timed out), converted with
    /// its model; `cycle` is set.
    Reading(Reading),
    /// A chain cycle started.
    CycleStart {
        /// The bridge's cycle counter.
        cycle: u32,
        /// CLOCK_MONOTONIC when the line arrived, ns.
        mono_ns: u64,
    },
    /// The bridge's status line.
    Status {
        /// Protocol version of the firmware ([`PROTOCOL_VERSION`] is what this codec speaks).
        version: u8,
        /// How the firmware runs the chain.
        mode: BridgeMode,
        /// Sensors on its chain.
        sensors: u8,
        /// CLOCK_MONOTONIC when the line arrived, ns.
        mono_ns: u64,
    },
}

/// Why bytes from the bridge did not make a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum BridgeError {
    /// A run of bytes outside any line (boot messages, line noise).
    #[error("bytes outside a line")]
    Noise,
    /// A new `$` arrived before the line's terminator.
    #[error("line cut short by the start of another one")]
    Truncated,
    /// The line grew past [`MAX_LINE_LEN`] without a terminator.
    #[error("line longer than {MAX_LINE_LEN} bytes")]
    Overlong,
    /// A byte outside printable ASCII inside a line.
    #[error("non-printable byte 0x{0:02x} inside a line")]
    NonPrintable(u8),
    /// The line failed its checksum or did not parse.
    #[error(transparent)]
    Line(#[from] LineError),
    /// A well-formed line about a sensor that is not configured on the chain.
    #[error("sensor {0} is not configured on the bridge")]
    UnknownSensor(u8),
    /// A pulse outside the sensor's model's range.
    #[error("sensor {sensor}: pulse of {pulse_us} µs is outside its model's range")]
    OutOfRange {
        /// The sensor.
        sensor: u8,
        /// The pulse width, µs.
        pulse_us: u32,
    },
}

/// Counters of a [`BridgeDecoder`], monotonic since it was created.
///
/// Every framed line lands in exactly one of `readings_good`, `no_pulse`, `cycle_starts`,
/// `status_lines`, `checksum_failures`, `malformed` (truncated, non-printable, unparsable),
/// `overlong`, `unknown_sensor` or `out_of_range`; `noise` counts runs of bytes between lines.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BridgeStats {
    /// Bytes pushed into the decoder.
    pub bytes: u64,
    /// Pulse lines decoded into an in-range reading.
    pub readings_good: u64,
    /// Timeout lines (`T`): a sensor gave no pulse.
    pub no_pulse: u64,
    /// Cycle-start lines.
    pub cycle_starts: u64,
    /// Status lines.
    pub status_lines: u64,
    /// Lines dropped for their checksum.
    pub checksum_failures: u64,
    /// Lines dropped as malformed.
    pub malformed: u64,
    /// Lines dropped for being longer than [`MAX_LINE_LEN`].
    pub overlong: u64,
    /// Valid lines about a sensor that is not configured.
    pub unknown_sensor: u64,
    /// Valid pulse lines outside the sensor's model's range.
    pub out_of_range: u64,
    /// Runs of bytes outside any line.
    pub noise: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// Between lines; `noise` is true inside a run of stray bytes already counted.
    Hunt { noise: bool },
    /// Inside a line, collecting bytes.
    Body,
    /// A broken line is discarded up to the next terminator or `$`.
    Skip,
}

/// Decodes the bridge's byte stream into [`BridgeMessage`]s.
#[derive(Debug, Clone)]
pub struct BridgeDecoder {
    models: [Option<ModelSpec>; MAX_SENSORS],
    buf: [u8; MAX_LINE_LEN],
    len: usize,
    state: State,
    stats: BridgeStats,
}

impl BridgeDecoder {
    /// A decoder for a chain whose sensor `id` has model `models[id]` (`None`: no such
    /// sensor), with zeroed counters.
    pub fn new(models: [Option<ModelSpec>; MAX_SENSORS]) -> Self {
        Self {
            models,
            buf: [0; MAX_LINE_LEN],
            len: 0,
            state: State::Hunt { noise: false },
            stats: BridgeStats::default(),
        }
    }

    /// Feeds `bytes`, which arrived at `mono_ns`; calls `on_message` for every message or
    /// rejection, in stream order.
    pub fn push(
        &mut self,
        bytes: &[u8],
        mono_ns: u64,
        mut on_message: impl FnMut(Result<BridgeMessage, BridgeError>),
    ) {
        self.stats.bytes += bytes.len() as u64;
        for &b in bytes {
            if let Some(result) = self.step(b, mono_ns) {
                count(&mut self.stats, &result);
                on_message(result);
            }
        }
    }

    /// Forgets a line in flight (the port was closed). Not counted.
    pub fn reset(&mut self) {
        self.len = 0;
        self.state = State::Hunt { noise: false };
    }

    /// End of stream: counts a line left incomplete as malformed and reports it.
    pub fn finish(&mut self) -> Option<BridgeError> {
        let cut = self.state == State::Body;
        self.reset();
        if cut {
            self.stats.malformed += 1;
            return Some(BridgeError::Truncated);
        }
        None
    }

    /// The counters so far.
    pub fn stats(&self) -> BridgeStats {
        self.stats
    }

    fn step(&mut self, b: u8, mono_ns: u64) -> Option<Result<BridgeMessage, BridgeError>> {
        let is_end = b == b'\r' || b == b'\n';
        match self.state {
            State::Hunt { noise } => {
                if b == b'$' {
                    self.start();
                    None
                } else if is_end {
                    // CR LF leaves a bare LF between lines: not noise.
                    self.state = State::Hunt { noise: false };
                    None
                } else {
                    self.state = State::Hunt { noise: true };
                    (!noise).then_some(Err(BridgeError::Noise))
                }
            }
            State::Skip => {
                if b == b'$' {
                    self.start();
                } else if is_end {
                    self.state = State::Hunt { noise: false };
                }
                None
            }
            State::Body => {
                if b == b'$' {
                    self.start();
                    Some(Err(BridgeError::Truncated))
                } else if is_end {
                    self.state = State::Hunt { noise: false };
                    Some(self.decode(mono_ns))
                } else if !(0x20..=0x7e).contains(&b) {
                    self.state = State::Skip;
                    Some(Err(BridgeError::NonPrintable(b)))
                } else if self.len == MAX_LINE_LEN {
                    self.state = State::Skip;
                    Some(Err(BridgeError::Overlong))
                } else {
                    self.buf[self.len] = b;
                    self.len += 1;
                    None
                }
            }
        }
    }

    fn start(&mut self) {
        self.buf[0] = b'$';
        self.len = 1;
        self.state = State::Body;
    }

    fn decode(&self, mono_ns: u64) -> Result<BridgeMessage, BridgeError> {
        let line = parse_line(&self.buf[..self.len])?;
        let model = |sensor: u8| {
            self.models
                .get(usize::from(sensor))
                .copied()
                .flatten()
                .ok_or(BridgeError::UnknownSensor(sensor))
        };
        Ok(match line {
            Line::Status {
                version,
                mode,
                sensors,
            } => BridgeMessage::Status {
                version,
                mode,
                sensors,
                mono_ns,
            },
            Line::CycleStart { cycle } => BridgeMessage::CycleStart { cycle, mono_ns },
            Line::NoPulse { cycle, sensor } => {
                model(sensor)?;
                BridgeMessage::Reading(Reading {
                    sensor,
                    mono_ns,
                    cycle: Some(cycle),
                    echo: Echo::NoPulse,
                })
            }
            Line::Pulse {
                cycle,
                sensor,
                pulse_us,
            } => {
                let r = model(sensor)?
                    .from_pulse_us(pulse_us)
                    .map_err(|_| BridgeError::OutOfRange { sensor, pulse_us })?;
                BridgeMessage::Reading(Reading {
                    sensor,
                    mono_ns,
                    cycle: Some(cycle),
                    echo: Echo::Range {
                        value: r.value,
                        range_m: r.range_m,
                        pulse_us: Some(pulse_us),
                    },
                })
            }
        })
    }
}

fn count(stats: &mut BridgeStats, result: &Result<BridgeMessage, BridgeError>) {
    match result {
        Ok(BridgeMessage::Reading(Reading {
            echo: Echo::NoPulse,
            ..
        })) => stats.no_pulse += 1,
        Ok(BridgeMessage::Reading(_)) => stats.readings_good += 1,
        Ok(BridgeMessage::CycleStart { .. }) => stats.cycle_starts += 1,
        Ok(BridgeMessage::Status { .. }) => stats.status_lines += 1,
        Err(BridgeError::Noise) => stats.noise += 1,
        Err(BridgeError::Overlong) => stats.overlong += 1,
        Err(BridgeError::UnknownSensor(_)) => stats.unknown_sensor += 1,
        Err(BridgeError::OutOfRange { .. }) => stats.out_of_range += 1,
        Err(BridgeError::Line(e)) if e.is_checksum() => stats.checksum_failures += 1,
        Err(_) => stats.malformed += 1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sonar::model::{HC_SR04, LV_MAXSONAR_EZ};

    /// Four LV sensors, ids 0..=3.
    fn lv_chain() -> BridgeDecoder {
        let mut models = [None; MAX_SENSORS];
        for m in models.iter_mut().take(4) {
            *m = Some(LV_MAXSONAR_EZ);
        }
        BridgeDecoder::new(models)
    }

    fn line(l: Line) -> Vec<u8> {
        let mut buf = [0; MAX_LINE_LEN + 2];
        let n = encode_line(&l, &mut buf);
        buf[..n].to_vec()
    }

    fn decode(d: &mut BridgeDecoder, bytes: &[u8]) -> Vec<Result<BridgeMessage, BridgeError>> {
        let mut out = Vec::new();
        d.push(bytes, 42, |m| out.push(m));
        out
    }

    #[test]
    fn encodes_with_nmea_checksum() {
        let bytes = line(Line::Pulse {
            cycle: 17,
            sensor: 2,
            pulse_us: 5880,
        });
        let text = std::str::from_utf8(&bytes).unwrap();
        let sum = checksum(b"SB,17,2,5880");
        assert_eq!(text, format!("$SB,17,2,5880*{sum:02X}\r\n"));
        assert_eq!(
            std::str::from_utf8(&line(Line::NoPulse {
                cycle: 0,
                sensor: 3
            }))
            .unwrap(),
            format!("$SB,0,3,T*{:02X}\r\n", checksum(b"SB,0,3,T"))
        );
    }

    #[test]
    fn every_line_type_round_trips() {
        let lines = [
            Line::Status {
                version: 1,
                mode: BridgeMode::Commanded,
                sensors: 4,
            },
            Line::Status {
                version: 1,
                mode: BridgeMode::ConstantLoop,
                sensors: 8,
            },
            Line::CycleStart { cycle: u32::MAX },
            Line::Pulse {
                cycle: u32::MAX,
                sensor: 7,
                pulse_us: 999_999,
            },
            Line::NoPulse {
                cycle: 5,
                sensor: 0,
            },
        ];
        for l in lines {
            let bytes = line(l);
            assert!(bytes.len() <= MAX_LINE_LEN + 2);
            assert_eq!(parse_line(&bytes[..bytes.len() - 2]), Ok(l));
        }
    }

    #[test]
    fn a_cycle_decodes_into_messages() {
        let mut d = lv_chain();
        let mut stream = line(Line::CycleStart { cycle: 9 });
        stream.extend(line(Line::Pulse {
            cycle: 9,
            sensor: 0,
            pulse_us: 147 * 40,
        }));
        stream.extend(line(Line::NoPulse {
            cycle: 9,
            sensor: 1,
        }));
        let out = decode(&mut d, &stream);
        assert_eq!(
            out[0],
            Ok(BridgeMessage::CycleStart {
                cycle: 9,
                mono_ns: 42
            })
        );
        let Ok(BridgeMessage::Reading(r)) = out[1] else {
            panic!("{:?}", out[1])
        };
        assert_eq!((r.sensor, r.cycle, r.echo.value()), (0, Some(9), Some(40)));
        assert!((r.echo.range_m().unwrap() - 1.016).abs() < 1e-9);
        let Ok(BridgeMessage::Reading(r)) = out[2] else {
            panic!("{:?}", out[2])
        };
        assert_eq!(r.echo, Echo::NoPulse);
        let s = d.stats();
        assert_eq!((s.cycle_starts, s.readings_good, s.no_pulse), (1, 1, 1));
        assert_eq!(s.bytes, stream.len() as u64);
    }

    #[test]
    fn pulses_convert_with_each_sensors_model() {
        let mut models = [None; MAX_SENSORS];
        models[0] = Some(LV_MAXSONAR_EZ);
        models[1] = Some(HC_SR04);
        let mut d = BridgeDecoder::new(models);
        let mut stream = line(Line::Pulse {
            cycle: 1,
            sensor: 0,
            pulse_us: 1160,
        });
        stream.extend(line(Line::Pulse {
            cycle: 1,
            sensor: 1,
            pulse_us: 1160,
        }));
        let ranges: Vec<f64> = decode(&mut d, &stream)
            .into_iter()
            .filter_map(|m| match m {
                Ok(BridgeMessage::Reading(r)) => r.echo.range_m(),
                _ => None,
            })
            .collect();
        // The same 1160 µs: 7.9 in (0.2 m) of LV pulse, 20 cm of HC-SR04 round-trip echo.
        assert!((ranges[0] - 1160.0 / 147.0 * 0.0254).abs() < 1e-9);
        assert!((ranges[1] - 0.20).abs() < 1e-9);
    }

    #[test]
    fn checksum_failures_are_counted_apart() {
        let mut d = lv_chain();
        let good = line(Line::CycleStart { cycle: 3 });
        let mut flipped = good.clone();
        flipped[5] = b'4';
        let out = decode(&mut d, &flipped);
        assert!(matches!(
            out[0],
            Err(BridgeError::Line(LineError::ChecksumMismatch { .. }))
        ));
        let out = decode(&mut d, b"$SBC,3\r\n$SBC,3*G1\r\n$SBC,3*1\r\n$SBC,3*123\r\n");
        assert_eq!(
            out,
            vec![
                Err(BridgeError::Line(LineError::ChecksumMissing)),
                Err(BridgeError::Line(LineError::ChecksumBadHex)),
                Err(BridgeError::Line(LineError::ChecksumBadHex)),
                Err(BridgeError::Line(LineError::ChecksumBadHex)),
            ]
        );
        assert_eq!(d.stats().checksum_failures, 5);
        // Lowercase hex is accepted.
        let lower = String::from_utf8(good)
            .unwrap()
            .to_lowercase()
            .replace("$sbc", "$SBC");
        assert!(decode(&mut d, lower.as_bytes())[0].is_ok());
    }

    /// `$<payload>*HH\r\n` with a correct checksum, whatever the payload.
    fn framed(payload: &str) -> Vec<u8> {
        format!("${payload}*{:02X}\r\n", checksum(payload.as_bytes())).into_bytes()
    }

    #[test]
    fn every_malformed_kind_is_counted_and_dropped() {
        use LineError::*;
        let cases: &[(&str, LineError)] = &[
            ("XX,1", UnknownType),
            ("SB,1,2", FieldCount),
            ("SB,1,2,3,4", FieldCount),
            ("SBC", FieldCount),
            ("SBS,1,C", FieldCount),
            ("SB,,2,300", BadField(1)),
            ("SB,-1,2,300", BadField(1)),
            ("SB,4294967296,2,300", BadField(1)),
            ("SB,1,8,300", BadField(2)),
            ("SB,1,12,300", BadField(2)),
            ("SB,1,a,300", BadField(2)),
            ("SB,1,2,", BadField(3)),
            ("SB,1,2,1000000", BadField(3)),
            ("SB,1,2,30.5", BadField(3)),
            ("SB,1,2,t", BadField(3)),
            ("SB,1,2, 300", BadField(3)),
            ("SBC,x", BadField(1)),
            ("SBS,1,X,4", BadField(2)),
            ("SBS,1,C,0", BadField(3)),
            ("SBS,1,C,9", BadField(3)),
            ("SBS,1000,C,4", BadField(1)),
        ];
        for (payload, kind) in cases {
            let mut d = lv_chain();
            let out = decode(&mut d, &framed(payload));
            assert_eq!(out, vec![Err(BridgeError::Line(*kind))], "{payload}");
            assert_eq!(d.stats().malformed, 1, "{payload}");
        }
    }

    #[test]
    fn framing_errors_resync_on_the_next_line() {
        let mut d = lv_chain();
        let good = line(Line::CycleStart { cycle: 1 });
        let mut stream = b"$SB,1,0,88".to_vec(); // cut short by the next '$'
        stream.extend(&good);
        stream.extend(b"$SB,1,\x00,880*00\r\n"); // non-printable
        stream.extend(&good);
        stream.extend(format!("${}\r\n", "9".repeat(60)).bytes()); // overlong
        stream.extend(&good);
        let out = decode(&mut d, &stream);
        assert_eq!(out.len(), 6);
        assert_eq!(out[0], Err(BridgeError::Truncated));
        assert_eq!(out[2], Err(BridgeError::NonPrintable(0)));
        assert_eq!(out[4], Err(BridgeError::Overlong));
        for i in [1, 3, 5] {
            assert!(out[i].is_ok());
        }
        let s = d.stats();
        assert_eq!((s.malformed, s.overlong, s.cycle_starts), (2, 1, 3));
    }

    #[test]
    fn boot_noise_counts_one_per_run() {
        let mut d = lv_chain();
        let mut stream = b"\x00\xffsonar-bridge v1 ready\r\n\r\nhello\n".to_vec();
        stream.extend(line(Line::Status {
            version: 1,
            mode: BridgeMode::Commanded,
            sensors: 4,
        }));
        let out = decode(&mut d, &stream);
        assert_eq!(out[..2], [Err(BridgeError::Noise), Err(BridgeError::Noise)]);
        assert!(matches!(
            out[2],
            Ok(BridgeMessage::Status {
                version: 1,
                mode: BridgeMode::Commanded,
                sensors: 4,
                ..
            })
        ));
        assert_eq!(d.stats().noise, 2);
    }

    #[test]
    fn unknown_sensor_and_out_of_range_are_counted() {
        let mut d = lv_chain();
        let mut stream = line(Line::Pulse {
            cycle: 1,
            sensor: 5,
            pulse_us: 1000,
        });
        stream.extend(line(Line::NoPulse {
            cycle: 1,
            sensor: 6,
        }));
        stream.extend(line(Line::Pulse {
            cycle: 1,
            sensor: 1,
            pulse_us: 100,
        }));
        stream.extend(line(Line::Pulse {
            cycle: 1,
            sensor: 1,
            pulse_us: 60_000,
        }));
        let out = decode(&mut d, &stream);
        assert_eq!(
            out,
            vec![
                Err(BridgeError::UnknownSensor(5)),
                Err(BridgeError::UnknownSensor(6)),
                Err(BridgeError::OutOfRange {
                    sensor: 1,
                    pulse_us: 100
                }),
                Err(BridgeError::OutOfRange {
                    sensor: 1,
                    pulse_us: 60_000
                }),
            ]
        );
        let s = d.stats();
        assert_eq!((s.unknown_sensor, s.out_of_range), (2, 2));
    }

    #[test]
    fn status_is_checked_against_the_configuration() {
        use SequencingMode::*;
        assert_eq!(
            check_status(1, BridgeMode::Commanded, 4, Commanded, 4),
            Ok(())
        );
        assert_eq!(
            check_status(1, BridgeMode::ConstantLoop, 4, ConstantLoop, 4),
            Ok(())
        );
        assert_eq!(
            check_status(2, BridgeMode::Commanded, 4, Commanded, 4),
            Err(StatusMismatch::Version(2))
        );
        assert!(matches!(
            check_status(1, BridgeMode::ConstantLoop, 4, Commanded, 4),
            Err(StatusMismatch::Mode { .. })
        ));
        assert_eq!(
            check_status(1, BridgeMode::Commanded, 3, Commanded, 4),
            Err(StatusMismatch::SensorCount {
                bridge: 3,
                config: 4
            })
        );
    }

    #[test]
    fn bare_cr_or_lf_end_a_line_and_split_chunks_join() {
        let mut d = lv_chain();
        let good = line(Line::CycleStart { cycle: 1 });
        let body = &good[..good.len() - 2];
        let mut out = Vec::new();
        for (i, chunk) in body.chunks(3).enumerate() {
            d.push(chunk, i as u64, |m| out.push(m));
        }
        d.push(b"\n", 99, |m| out.push(m));
        assert_eq!(
            out,
            vec![Ok(BridgeMessage::CycleStart {
                cycle: 1,
                mono_ns: 99
            })]
        );
        d.push(body, 0, |_| {});
        assert_eq!(d.finish(), Some(BridgeError::Truncated));
        assert_eq!(d.stats().malformed, 1);
    }
}
