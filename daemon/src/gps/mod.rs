//! GPS: NMEA codec, epoch assembly and quality gate, and their `[gps]` section ([`config`]).
//!
//! Pure, except `task`: no I/O, no clock. The device task (`task`) reads the serial port and
//! passes bytes and their arrival times to the core, whose [`Receiver`] turns them into
//! sentences ([`nmea`]), one [`Fix`] per receiver epoch ([`epoch`]), a usable/unusable
//! [`Verdict`] ([`gate`]) and the `gps` sample ([`wire`]). [`conformance`] replays recorded
//! logs against gpsd's decoding of them.

pub mod config;
pub mod conformance;
pub mod epoch;
pub mod gate;
pub mod nmea;
pub mod receiver;
pub(crate) mod task;
pub mod wire;

pub use config::GpsSection;
pub use epoch::{EpochAssembler, Fix, RouteStatus};
pub use gate::{Gate, GateConfig, UnusableReason, Verdict};
pub use nmea::{CodecStats, Decoded, Decoder, Sentence};
pub use receiver::Receiver;
