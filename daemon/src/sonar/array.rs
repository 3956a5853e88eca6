//! The sonar array as the core sees it: its ports' traffic in, one `obstacles` sample per
//! cycle out. Decodes each port ([`BridgeDecoder`] for a chain, one [`SerialDecoder`] per
//! free-running sensor), sequences the readings into cycles ([`Sequencer`]) and judges each
//! cycle ([`ObstacleModel`]).
//!
//! Pure: no I/O, no clock. Commanded, a cycle starts when the bridge task says it wrote the
//! trigger ([`CMD_TRIGGER`]); otherwise cycles close at the sequencer's deadlines, which the
//! core's ticks reach.

use umbra_msg::ObstacleState;

use super::bridge::{check_status, BridgeStats, CMD_TRIGGER};
use super::config::SonarConfig;
use super::maxbotix::SerialStats;
use super::wire::obstacle_wire;
use super::{
    BridgeDecoder, BridgeMessage, Cycle, ObstacleConfig, ObstacleModel, Sequencer, SequencingMode,
    SerialDecoder,
};
use crate::device::{DecodeCounters, PortInput};

/// The decoders of the array's ports.
#[derive(Debug)]
enum Ports {
    /// A chain behind the bridge (port 0).
    Bridge(Box<BridgeDecoder>),
    /// Free-running sensors, each on its own port (port = the sensor's id).
    Serial(Vec<SerialDecoder>),
}

/// A finding about a port that belongs in its `last_error` (the bridge runs another
/// configuration than ours).
#[derive(Debug, Clone, PartialEq)]
pub struct PortProblem {
    /// The domain's port number.
    pub port: u8,
    /// When it was seen.
    pub mono_ns: u64,
    /// What is wrong.
    pub message: String,
}

/// The sonar array's decoding, sequencing and obstacle state.
#[derive(Debug)]
pub struct Array {
    mode: SequencingMode,
    sensor_count: usize,
    ports: Ports,
    sequencer: Sequencer,
    model: ObstacleModel,
    obstacle: ObstacleConfig,
    /// The last published sample, for the status line.
    last: Option<ObstacleState>,
}

impl Array {
    /// The array of a validated `[sonar]` section (see [`SonarConfig::validate`]), whose
    /// sensors are resolved.
    pub fn new(config: &SonarConfig) -> Self {
        let specs = config.sensor_specs();
        let ports = if config.sequencing.is_chained() {
            Ports::Bridge(Box::new(BridgeDecoder::new(config.chain_models())))
        } else {
            // Validated: every free-running sensor has its own port and a serial output.
            let decoders = specs
                .iter()
                .filter_map(|s| SerialDecoder::new(s.id, s.model).ok())
                .collect();
            Ports::Serial(decoders)
        };
        Self {
            mode: config.sequencing,
            sensor_count: specs.len(),
            ports,
            sequencer: Sequencer::new(config.sequencing, specs.len(), config.cycle_ms),
            model: ObstacleModel::new(specs, &config.obstacle),
            obstacle: config.obstacle.clone(),
            last: None,
        }
    }

    /// The daemon started at `mono_ns`: a free-running array starts its cycle timer.
    pub fn start(&mut self, mono_ns: u64, out: &mut impl FnMut(ObstacleState)) {
        if self.mode == SequencingMode::FreeRunning {
            self.poll(mono_ns, out);
        }
    }

    /// Takes what happened on port `port`; every cycle it completes goes to `out`, anything
    /// wrong with the port's configuration to `problem`. A [`PortInput::Due`] steps
    /// [`Array::tick`].
    pub fn input(
        &mut self,
        port: u8,
        input: &PortInput,
        out: &mut impl FnMut(ObstacleState),
        problem: &mut impl FnMut(PortProblem),
    ) {
        match input {
            PortInput::Read { mono_ns, bytes } => self.read(port, bytes, *mono_ns, out, problem),
            PortInput::Due { mono_ns } => self.tick(*mono_ns, out),
            PortInput::Wrote { mono_ns, bytes } => {
                if matches!(self.ports, Ports::Bridge(_))
                    && self.mode == SequencingMode::Commanded
                    && bytes.contains(&CMD_TRIGGER)
                {
                    let Self {
                        sequencer,
                        model,
                        obstacle,
                        last,
                        ..
                    } = self;
                    sequencer.trigger(*mono_ns, &mut |cycle: &Cycle| {
                        out(picture(model, obstacle, last, cycle));
                    });
                }
            }
            PortInput::Broken { .. } | PortInput::Ended { .. } => match &mut self.ports {
                Ports::Bridge(decoder) => decoder.reset(),
                Ports::Serial(decoders) => {
                    if let Some(d) = decoders.iter_mut().find(|d| d.sensor() == port) {
                        d.reset();
                    }
                }
            },
        }
    }

    /// The number of the array's first port: the bridge's (0), or the first free-running
    /// sensor's id.
    pub fn first_port(&self) -> u8 {
        match &self.ports {
            Ports::Bridge(_) => 0,
            Ports::Serial(decoders) => decoders.first().map_or(0, |d| d.sensor()),
        }
    }

    /// Bytes read on port `port` at `mono_ns` ([`PortInput::Read`] without the copy: the
    /// sonar thread steps it on its read buffer).
    pub fn read(
        &mut self,
        port: u8,
        bytes: &[u8],
        mono_ns: u64,
        out: &mut impl FnMut(ObstacleState),
        problem: &mut impl FnMut(PortProblem),
    ) {
        let Self {
            mode,
            sensor_count,
            ports,
            sequencer,
            model,
            obstacle,
            last,
        } = self;
        let mut emit = |cycle: &Cycle| out(picture(model, obstacle, last, cycle));
        match ports {
            Ports::Bridge(decoder) => {
                decoder.push(bytes, mono_ns, |message| match message {
                    Ok(BridgeMessage::Reading(r)) => sequencer.reading(&r, &mut emit),
                    Ok(BridgeMessage::CycleStart { cycle, mono_ns }) => {
                        sequencer.cycle_start(cycle, mono_ns, &mut emit);
                    }
                    Ok(BridgeMessage::Status {
                        version,
                        mode: bridge_mode,
                        sensors,
                        mono_ns,
                    }) => match check_status(version, bridge_mode, sensors, *mode, *sensor_count) {
                        Ok(()) => tracing::info!(version, sensors, "sonar bridge agrees"),
                        Err(mismatch) => problem(PortProblem {
                            port,
                            mono_ns,
                            message: mismatch.to_string(),
                        }),
                    },
                    Err(e) => tracing::debug!(error = %e, "sonar bridge line dropped"),
                });
            }
            Ports::Serial(decoders) => {
                let Some(decoder) = decoders.iter_mut().find(|d| d.sensor() == port) else {
                    return;
                };
                decoder.push(bytes, mono_ns, |reading| match reading {
                    Ok(r) => sequencer.reading(&r, &mut emit),
                    Err(e) => tracing::debug!(sensor = port, error = %e, "sonar reading dropped"),
                });
            }
        }
    }

    /// Time passed to `now_ns`: closes the cycles that are due.
    pub fn tick(&mut self, now_ns: u64, out: &mut impl FnMut(ObstacleState)) {
        if self.next_deadline_ns().is_some_and(|due| now_ns >= due) {
            self.poll(now_ns, out);
        }
    }

    fn poll(&mut self, now_ns: u64, out: &mut impl FnMut(ObstacleState)) {
        let Self {
            sequencer,
            model,
            obstacle,
            last,
            ..
        } = self;
        sequencer.poll(now_ns, |cycle| out(picture(model, obstacle, last, cycle)));
    }

    /// When [`Array::tick`] next has something to do. Commanded, the bridge task's trigger
    /// timer closes every cycle (complete or not); the sequencer's own deadline (the same
    /// instant) would only race it and call the cycle an overrun.
    pub fn next_deadline_ns(&self) -> Option<u64> {
        if self.mode == SequencingMode::Commanded {
            return None;
        }
        self.sequencer.next_deadline_ns()
    }

    /// Port `port`'s decoding counters.
    pub fn counters(&self, port: u8) -> DecodeCounters {
        match &self.ports {
            Ports::Bridge(decoder) => bridge_counters(decoder.stats()),
            Ports::Serial(decoders) => decoders
                .iter()
                .find(|d| d.sensor() == port)
                .map(|d| serial_counters(d.stats()))
                .unwrap_or_default(),
        }
    }

    /// This part of the status line: sensors that measure (`ok`, `too_close` or `clear`) of
    /// those configured, e.g. `sonar 4/4; `.
    pub fn status(&self, line: &mut String) {
        use std::fmt::Write as _;
        let measuring = self.last.as_ref().map_or(0, |o| {
            o.entries()
                .iter()
                .filter(|e| umbra_msg::sonar_validity::is_usable(e.validity))
                .count()
        });
        let _ = write!(line, "sonar {measuring}/{}; ", self.sensor_count);
    }
}

fn serial_counters(stats: SerialStats) -> DecodeCounters {
    DecodeCounters {
        bytes: stats.bytes,
        sentences_good: stats.readings_good,
        checksum_failures: 0,
        // The bus has one counter for every reading that did not decode.
        malformed: stats.malformed + stats.out_of_range + stats.noise,
        ignored: 0,
    }
}

fn bridge_counters(stats: BridgeStats) -> DecodeCounters {
    DecodeCounters {
        bytes: stats.bytes,
        // Every line that passed framing, checksum and parsing.
        sentences_good: stats.readings_good
            + stats.no_pulse
            + stats.cycle_starts
            + stats.status_lines,
        checksum_failures: stats.checksum_failures,
        malformed: stats.malformed + stats.overlong + stats.out_of_range + stats.noise,
        // Valid lines about sensors that are not configured.
        ignored: stats.unknown_sensor,
    }
}

/// The obstacle picture of a closed cycle, kept as the last one published.
fn picture(
    model: &mut ObstacleModel,
    obstacle: &ObstacleConfig,
    last: &mut Option<ObstacleState>,
    cycle: &Cycle,
) -> ObstacleState {
    let wire = obstacle_wire(&model.update(cycle), obstacle);
    *last = Some(wire);
    wire
}
