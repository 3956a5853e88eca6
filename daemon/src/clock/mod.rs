//! The daemon's clock: `CLOCK_MONOTONIC`, or, under a simulator, a clock running `rate` times
//! faster than it from an origin the simulator gives, or the simulator's own clock, moving
//! only when the simulator says (`[clock] lockstep`, the `sim_clock` topic), as ROS's
//! `use_sim_time` hands a robot's nodes the simulator's `/clock`.
//!
//! Every `mono_ns` the daemon stamps and every timer its tasks wait on comes from here: the
//! staleness checks, the gate's settling, the quiet rule, reconnect backoff and the core's
//! deadlines all follow the simulated time, so a simulated robot driven at ten times real
//! time sees the daemon behave as it would in real time. Waits for the outside world that are
//! not about the simulated devices (the service watchdog, the bus's connection refresh, the
//! control service's polling, shutdown grace) stay in wall time.
//!
//! In lockstep a device thread (the GPS receiver's, the sonar ports') reads a clock of its own
//! ([`follow`]), which the core loop moves to the simulator's time once the core has stepped
//! its own deadlines there (`device::ThreadClock`): the thread's timers fire, and what it reads
//! is stamped, at the simulated time it happens at, never at whatever the simulator's clock
//! reads when the thread gets round to it.
//!
//! The pure parts of the daemon never read a clock: their time comes with their inputs.

pub(crate) mod lockstep;

use std::cell::OnceCell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::config::invalid::Invalid;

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
    /// Take the time from the simulator's `sim_clock` topic, and answer each step on
    /// `sim_ack`: the daemon's time stands still between the simulator's steps (`rate` and
    /// `origin_mono_ns` do not apply).
    pub lockstep: bool,
}

impl Default for ClockSection {
    fn default() -> Self {
        Self {
            rate: 1.0,
            origin_mono_ns: 0,
            lockstep: false,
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

/// A clock the simulator moves.
struct Driven {
    tx: tokio::sync::watch::Sender<u64>,
    // Held so that the channel always has a receiver and every move is kept.
    _rx: tokio::sync::watch::Receiver<u64>,
}

static DRIVEN: OnceLock<Driven> = OnceLock::new();

/// Sets the clock from `[clock]`, once, before any task starts. A rate of 1 leaves the daemon
/// on `CLOCK_MONOTONIC` itself; in lockstep the time is 0 until [`drive`] first moves it.
pub fn init(section: &ClockSection) {
    if section.lockstep {
        let (tx, rx) = tokio::sync::watch::channel(0);
        let _ = DRIVEN.set(Driven { tx, _rx: rx });
        return;
    }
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

/// Whether the daemon's time is the simulator's (lockstep).
pub fn lockstep() -> bool {
    DRIVEN.get().is_some()
}

/// In lockstep: the simulator's clock reads `ns` (never backwards).
pub fn drive(ns: u64) {
    if let Some(d) = DRIVEN.get() {
        d.tx.send_if_modified(|now| {
            let moved = ns > *now;
            if moved {
                *now = ns;
            }
            moved
        });
    }
}

/// In lockstep, a receiver of the clock's moves (for the core loop to step its deadlines).
pub fn moves() -> Option<tokio::sync::watch::Receiver<u64>> {
    DRIVEN.get().map(|d| d.tx.subscribe())
}

thread_local! {
    /// In lockstep, the time of the thread this is, when it has a clock of its own.
    static OWN: OnceCell<Arc<AtomicU64>> = const { OnceCell::new() };
}

/// In lockstep: from now on the calling thread's time is `time` (ns), which its owner moves,
/// not the simulator's clock as it reads at the moment. Once per thread; a second call is
/// ignored.
pub fn follow(time: Arc<AtomicU64>) {
    OWN.with(|own| {
        let _ = own.set(time);
    });
}

/// The daemon's time now, ns: `CLOCK_MONOTONIC`, the scaled clock, or the simulator's (on a
/// thread that [`follow`]s a clock of its own, that clock).
pub fn now_ns() -> u64 {
    if let Some(d) = DRIVEN.get() {
        return OWN
            .with(|own| own.get().map(|t| t.load(Ordering::Acquire)))
            .unwrap_or_else(|| *d.tx.borrow());
    }
    let mono = umbra_msg::mono_now_ns();
    match SCALED.get() {
        Some(s) => s.at(mono),
        None => mono,
    }
}

/// `CLOCK_MONOTONIC` itself, ns, whatever the daemon's clock is: for what is stamped on that
/// clock outside the daemon (a V4L2 driver's buffer times), a timer on it, and a record's log
/// times. Everything the daemon decides on reads [`now_ns`].
pub fn monotonic_ns() -> u64 {
    umbra_msg::mono_now_ns()
}

/// The wall time a wait of `d` on the daemon's clock takes.
pub fn wall(d: Duration) -> Duration {
    match SCALED.get() {
        Some(s) => d.div_f64(s.rate),
        None => d,
    }
}

/// The `CLOCK_MONOTONIC` time (ns) at which the daemon's clock reads `ns`, for a timer on
/// `CLOCK_MONOTONIC` (a device thread's `timerfd`). Not in lockstep, where the simulator moves
/// the time: there it is the time itself.
pub fn mono_at(ns: u64) -> u64 {
    match SCALED.get() {
        Some(s) => s.origin_ns + (ns.saturating_sub(s.origin_ns) as f64 / s.rate) as u64,
        None => ns,
    }
}

/// The tokio instant at which the daemon's clock reads `ns` (now, when that has passed).
pub fn instant_at(ns: u64) -> tokio::time::Instant {
    let wait = Duration::from_nanos(ns.saturating_sub(now_ns()));
    tokio::time::Instant::now() + wall(wait)
}

/// Waits until the daemon's clock reads `ns`.
pub async fn sleep_until(ns: u64) {
    if let Some(d) = DRIVEN.get() {
        let mut rx = d.tx.subscribe();
        loop {
            if *rx.borrow_and_update() >= ns {
                return;
            }
            if rx.changed().await.is_err() {
                return std::future::pending().await;
            }
        }
    }
    tokio::time::sleep_until(instant_at(ns)).await;
}

/// Ticks every `period` of the daemon's clock, the first at once; a tick missed (the task was
/// busy, or the simulator stepped past several) is skipped, not made up.
#[derive(Debug)]
pub struct Ticker {
    period_ns: u64,
    next_ns: u64,
}

impl Ticker {
    /// A ticker of `period` whose first tick is now.
    pub fn new(period: Duration) -> Self {
        Self {
            period_ns: (period.as_nanos() as u64).max(1),
            next_ns: now_ns(),
        }
    }

    /// Waits for the next tick.
    pub async fn tick(&mut self) {
        sleep_until(self.next_ns).await;
        let now = now_ns();
        self.next_ns += self.period_ns;
        if self.next_ns <= now {
            self.next_ns = now + self.period_ns;
        }
    }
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
                ..ClockSection::default()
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
