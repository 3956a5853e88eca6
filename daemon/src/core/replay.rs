//! Replaying a record ([`crate::record`]) through the same [`Core`] the live daemon runs:
//! on the bus, paced by the record's own times (`--speed X`) or as fast as the CPU allows
//! (`--max`), or straight into any [`Outputs`] (`--dump`, tests). Time comes only from the
//! record, so a replay gives the samples the live run published, and every replay of one
//! record gives the same samples.

use std::future::Future;
use std::io::Write as _;
use std::time::Duration;

use umbra_msg::BusConfig;

use super::{Core, CoreEvent, Outputs};
use crate::bus::Bus;
use crate::config::Config;
use crate::record::Record;
use crate::RunError;

/// How a replay on the bus is paced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// The record's own time, sped up by this factor (1 = as recorded).
    Speed(f64),
    /// As fast as the CPU allows.
    Max,
}

/// What a replay did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ReplayStats {
    /// Events stepped.
    pub events: u64,
    /// Record time covered (last log time − first), ns.
    pub span_ns: u64,
}

/// Steps every event of `record` through a core of `config` into `out`, at once.
pub fn replay_into(record: &Record, config: &Config, out: &mut impl Outputs) -> ReplayStats {
    let mut core = Core::new(config);
    for (_, event) in &record.events {
        core.step(event, out);
    }
    stats(record)
}

fn stats(record: &Record) -> ReplayStats {
    let first = record.events.first().map_or(0, |(t, _)| *t);
    let last = record.events.last().map_or(0, |(t, _)| *t);
    ReplayStats {
        events: record.events.len() as u64,
        span_ns: last.saturating_sub(first),
    }
}

/// Replays `record` on the bus `bus` as a live daemon would publish it, paced by `pace`, until
/// its end or until `shutdown` completes. `ready` is called once the bus is up.
pub async fn replay_on_bus(
    record: &Record,
    config: &Config,
    bus: &BusConfig,
    pace: Pace,
    shutdown: impl Future<Output = ()>,
    ready: impl FnOnce(),
) -> Result<ReplayStats, RunError> {
    let mut outputs = Bus::open(bus, crate::bus::Offered::of(config))?;
    // A robot's clients must never see replayed samples mixed into the live ones.
    let taken = |publishers: usize| publishers > 1;
    if outputs
        .gps
        .as_ref()
        .is_some_and(|gps| taken(gps.publishers()))
        || taken(outputs.devices.publishers())
    {
        return Err(RunError::DomainTaken {
            domain: bus.domain.clone(),
        });
    }
    tracing::info!(domain = %bus.domain, root = %bus.root.display(), "replay bus open");
    ready();
    let mut core = Core::new(config);
    tokio::pin!(shutdown);
    let first = record.events.first().map_or(0, |(t, _)| *t);
    let started = tokio::time::Instant::now();
    let mut refreshed = started;
    for (stepped, (log_time, event)) in record.events.iter().enumerate() {
        let stepped = stepped as u64;
        if let Pace::Speed(speed) = pace {
            let due = started
                + Duration::from_secs_f64(log_time.saturating_sub(first) as f64 / 1e9 / speed);
            loop {
                let next_refresh = refreshed + Duration::from_millis(config.bus.refresh_ms);
                tokio::select! {
                    biased;
                    _ = &mut shutdown => return Ok(ReplayStats { events: stepped, ..stats(record) }),
                    _ = tokio::time::sleep_until(due) => break,
                    _ = tokio::time::sleep_until(next_refresh) => {
                        outputs.update_connections();
                        refreshed = tokio::time::Instant::now();
                    }
                }
            }
        } else if stepped.is_multiple_of(1024) {
            // As fast as possible, but still stoppable and still connecting subscribers.
            tokio::select! {
                biased;
                _ = &mut shutdown => return Ok(ReplayStats { events: stepped, ..stats(record) }),
                _ = tokio::task::yield_now() => {}
            }
            if refreshed.elapsed() >= Duration::from_millis(config.bus.refresh_ms) {
                outputs.update_connections();
                refreshed = tokio::time::Instant::now();
            }
        }
        core.step(event, &mut outputs);
        if let CoreEvent::Start { .. } = event {
            outputs.update_connections();
        }
    }
    Ok(stats(record))
}

/// An [`Outputs`] that writes every sample as one JSON line, with the field names of
/// `umbractl --format json` ([`umbra_msg::json`]). The first write error stops the output and
/// is returned by [`JsonLines::finish`].
pub struct JsonLines<W: std::io::Write> {
    out: std::io::BufWriter<W>,
    error: Option<std::io::Error>,
}

impl<W: std::io::Write> JsonLines<W> {
    /// Lines to `out`.
    pub fn new(out: W) -> Self {
        Self {
            out: std::io::BufWriter::new(out),
            error: None,
        }
    }

    /// Flushes; the first error met, if any.
    pub fn finish(mut self) -> std::io::Result<()> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        std::io::Write::flush(&mut self.out)
    }
}

impl<W: std::io::Write> Outputs for JsonLines<W> {
    fn publish(&mut self, sample: super::SampleRef<'_>) {
        use super::SampleRef;
        if self.error.is_some() {
            return;
        }
        let line = match sample {
            SampleRef::Gps(s) => umbra_msg::json::gps(s),
            SampleRef::Position(s) => umbra_msg::json::position(s),
            SampleRef::Obstacles(s) => umbra_msg::json::obstacles(s),
            SampleRef::Laser(s) => umbra_msg::json::laser(s),
            SampleRef::View(s) => umbra_msg::json::view(s),
            SampleRef::Devices(s) => umbra_msg::json::devices(s),
            SampleRef::Guidance(s) => umbra_msg::json::guidance(s),
        };
        if let Err(e) = writeln!(self.out, "{line}") {
            self.error = Some(e);
        }
    }
}
