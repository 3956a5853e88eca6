//! The daemon's clock: `CLOCK_MONOTONIC`, or, under a simulator, a clock running `rate` times
//! faster than it from an origin the simulator gives (`[clock]`), as ROS's `use_sim_time`
//! hands a robot's nodes the simulator's time.
//!
//! Every `mono_ns` the daemon stamps and every timer its tasks wait on comes from here: the
//! staleness checks, the gate's settling, the quiet rule, reconnect backoff and the core's
//! deadlines all follow the simulated time, so a simulated robot driven at ten times real
//! time sees the daemon behave as it would in real time. Waits for the outside world that are
//! not about the simulated devices (the service watchdog, the bus's connection refresh, the
//! control service's polling, shutdown grace) stay in wall time.
//!
//! The pure parts of the daemon never read a clock: their time comes with their inputs.

use std::sync::OnceLock;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::config::Invalid;

/// The fastest simulated clock, as a multiple of real time.
pub const MAX_RATE: f64 = 1000.0;

/// `[clock]`: where the daemon's time comes from. Set by a simulator only.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClockSection {
    /// How many times faster than `CLOCK_MONOTONIC` the daemon's clock runs: 1 on a robot.
    pub rate: f64,
    /// The `CLOCK_MONOTONIC` instant (ns) at which the daemon's clock equals it; the scaled
    /// clock runs from there. 0: the daemon's start. A simulator gives its own start here, so
    /// that the daemon's clock and the simulator's agree.
    pub origin_mono_ns: u64,
}

impl Default for ClockSection {
    fn default() -> Self {
        Self {
            rate: 1.0,
            origin_mono_ns: 0,
        }
    }
}

impl ClockSection {
    /// Checks the rate.
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        if !(self.rate.is_finite() && (1.0..=MAX_RATE).contains(&self.rate)) {
            return Err(Invalid::new(
                &["rate"],
                format!(
                    "must be 1 (real time) to {MAX_RATE} (a simulator's faster clock), got {}",
                    self.rate
                ),
            ));
        }
        Ok(())
    }
}

/// A clock scaled from `CLOCK_MONOTONIC`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Scaled {
    origin_ns: u64,
    rate: f64,
}

impl Scaled {
    fn at(&self, mono_ns: u64) -> u64 {
        let since = mono_ns.saturating_sub(self.origin_ns) as f64;
        self.origin_ns + (since * self.rate) as u64
    }
}

static SCALED: OnceLock<Scaled> = OnceLock::new();

/// Sets the clock from `[clock]`, once, before any task starts. A rate of 1 leaves the daemon
/// on `CLOCK_MONOTONIC` itself.
pub fn init(section: &ClockSection) {
    if section.rate == 1.0 {
        return;
    }
    let origin_ns = if section.origin_mono_ns == 0 {
        umbra_msg::mono_now_ns()
    } else {
        section.origin_mono_ns
    };
    let _ = SCALED.set(Scaled {
        origin_ns,
        rate: section.rate,
    });
}

/// The daemon's time now, ns: `CLOCK_MONOTONIC`, or the simulated clock.
pub fn now_ns() -> u64 {
    let mono = umbra_msg::mono_now_ns();
    match SCALED.get() {
        Some(s) => s.at(mono),
        None => mono,
    }
}

/// The wall time a wait of `d` on the daemon's clock takes.
pub fn wall(d: Duration) -> Duration {
    match SCALED.get() {
        Some(s) => d.div_f64(s.rate),
        None => d,
    }
}

/// The tokio instant at which the daemon's clock reads `ns` (now, when that has passed).
pub fn instant_at(ns: u64) -> tokio::time::Instant {
    let wait = Duration::from_nanos(ns.saturating_sub(now_ns()));
    tokio::time::Instant::now() + wall(wait)
}

/// A tokio interval of `period` on the daemon's clock.
pub fn interval(period: Duration) -> tokio::time::Interval {
    tokio::time::interval(wall(period))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scaled_clock_runs_from_its_origin() {
        let s = Scaled {
            origin_ns: 1_000,
            rate: 10.0,
        };
        assert_eq!(s.at(1_000), 1_000);
        assert_eq!(s.at(1_100), 2_000);
        // Before the origin (a simulator's start given a moment ahead): the origin.
        assert_eq!(s.at(500), 1_000);
    }

    #[test]
    fn the_rate_is_checked() {
        assert_eq!(ClockSection::default().validate(), Ok(()));
        let bad = |rate: f64| {
            ClockSection {
                rate,
                origin_mono_ns: 0,
            }
            .validate()
            .unwrap_err()
            .to_string()
        };
        assert!(bad(0.5).starts_with("rate: must be 1 (real time) to 1000"));
        assert!(bad(f64::NAN).starts_with("rate: must be 1"));
        assert!(bad(2000.0).starts_with("rate: must be 1"));
    }

    #[test]
    fn without_a_rate_the_clock_is_monotonic() {
        // Tests run without `init`: the daemon's clock is CLOCK_MONOTONIC, and waits are
        // their own length.
        let before = umbra_msg::mono_now_ns();
        let now = now_ns();
        assert!(now >= before && now - before < 1_000_000_000);
        assert_eq!(wall(Duration::from_millis(250)), Duration::from_millis(250));
    }
}
