//! GPS quality gate: decides from each [`Fix`] whether the position may steer the robot.
//!
//! Pure: no I/O, no clock. Time is the fix's own `mono_ns`, or the `now_mono_ns` the caller
//! passes to [`Gate::stale`].
//!
//! The checks and their thresholds are ArduPilot EKF3's GPS checks (HDOP > 2.5, fewer than 6
//! satellites, horizontal accuracy > 5 m mean "bad"), the settle time is ArduPilot's and PX4
//! EKF2's 10 s of passing checks before GPS is trusted, and once trusted the accuracy
//! thresholds are widened by ArduPilot's hysteresis factor 1.3 so that a fix hovering at a
//! threshold does not flap. Unlike ArduPilot, which waits 5 s without a pass, the gate drops
//! the position at the first failing fix: a ground robot can stop and wait, and the laser-visual
//! fallback takes over.
//!
//! Unknown values are decided as follows, so that a receiver which does not send something is
//! never silently trusted on it:
//!
//! - satellites used unknown: fails ([`UnusableReason::TooFewSats`]);
//! - HDOP unknown: passes only if a horizontal error estimate is known and passes, else fails
//!   ([`UnusableReason::HdopHigh`]); EPE unknown: passes (most receivers do not send one);
//! - GGA quality unknown: passes (the list only vetoes known-bad qualities);
//! - RMC status unknown while `require_rmc_valid`: fails ([`UnusableReason::RmcInvalid`]).
//!
//! An epoch lacking a sentence the last one had (Garmin units send a GLL-only epoch between
//! full ones) is judged on the latest value seen no longer ago than `stale_timeout_s`.

use serde::{Deserialize, Serialize};

use super::epoch::Fix;
use crate::config::invalid::Invalid;

/// Thresholds of the gate: the `[gps.gate]` table of the configuration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GateConfig {
    /// Fewest satellites used in the solution. ArduPilot EKF3: GPS is bad with fewer than 6.
    pub min_sats: u8,
    /// Highest horizontal DOP. ArduPilot EKF3: GPS is bad when HDOP > 2.5.
    pub max_hdop: f64,
    /// Highest horizontal position error (DRMS, metres; see `Fix::epe_h_m`). ArduPilot EKF3:
    /// GPS is bad when the horizontal accuracy is worse than 5 m.
    pub max_epe_h_m: f64,
    /// Reject epochs whose RMC status is not `A` (and epochs with no RMC seen recently).
    /// gpsd: RMC status `V` means no fix.
    pub require_rmc_valid: bool,
    /// GGA fix qualities accepted. Default 1 GPS, 2 DGPS, 3 PPS, 4 RTK fixed, 5 RTK float;
    /// rejected: 0 invalid, 6 dead reckoning, 7 manual input, 8 simulator.
    pub accepted_quality: Vec<u8>,
    /// Seconds of uninterrupted passing checks before the position becomes usable.
    /// ArduPilot EKF3: good after 10 s without a failure; PX4 EKF2: checks must pass for 10 s.
    pub settle_s: f64,
    /// Once usable, `max_hdop` and `max_epe_h_m` are multiplied by this (ArduPilot EKF3's 1.3
    /// hysteresis). The satellite count is not scaled.
    pub relax_factor: f64,
    /// Silence (no fix) longer than this makes the position unusable and restarts settling.
    /// 3 s: Garmin handhelds at 4800 baud report every 2 s (GPSmap 76S, Geko 201, GPS 48
    /// captures), so a shorter timeout would flap on a healthy receiver; 3 s still stops the
    /// robot within one missed 1 Hz epoch plus margin.
    pub stale_timeout_s: f64,
}

impl Default for GateConfig {
    fn default() -> Self {
        Self {
            min_sats: 6,
            max_hdop: 2.5,
            max_epe_h_m: 5.0,
            require_rmc_valid: true,
            accepted_quality: vec![1, 2, 3, 4, 5],
            settle_s: 10.0,
            relax_factor: 1.3,
            stale_timeout_s: 3.0,
        }
    }
}

impl GateConfig {
    /// Checks every value's range. The error names the key within `[gps.gate]`.
    pub fn validate(&self) -> Result<(), Invalid> {
        fn positive(key: &str, v: f64) -> Result<(), Invalid> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Invalid::new(
                    &[key],
                    format!("must be a finite number > 0, got {v}"),
                ))
            }
        }
        positive("max_hdop", self.max_hdop)?;
        positive("max_epe_h_m", self.max_epe_h_m)?;
        positive("stale_timeout_s", self.stale_timeout_s)?;
        if !(self.settle_s.is_finite() && self.settle_s >= 0.0) {
            return Err(Invalid::new(
                &["settle_s"],
                format!("must be a finite number >= 0, got {}", self.settle_s),
            ));
        }
        if !(self.relax_factor.is_finite() && self.relax_factor >= 1.0) {
            return Err(Invalid::new(
                &["relax_factor"],
                format!("must be a finite number >= 1, got {}", self.relax_factor),
            ));
        }
        let quality = |message: String| Invalid::new(&["accepted_quality"], message);
        if self.accepted_quality.is_empty() {
            return Err(quality("must list at least one quality".into()));
        }
        if let Some(q) = self.accepted_quality.iter().find(|&&q| q > 8) {
            return Err(quality(format!("{q} is not a GGA quality (0..=8)")));
        }
        if self.accepted_quality.contains(&0) {
            return Err(quality("must not accept 0 (invalid fix)".into()));
        }
        Ok(())
    }
}

/// Why the position is not usable. The numbers are stable (they go on the bus).
#[repr(u16)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnusableReason {
    /// Usable.
    None = 0,
    /// No fix has been assessed yet, or the receiver has reported nothing (mode 0).
    NoData = 1,
    /// The receiver has no 2D or 3D fix (mode < 2).
    NoFix = 2,
    /// RMC status is not `A`, or no RMC was seen while one is required.
    RmcInvalid = 3,
    /// GGA quality not in `accepted_quality` (dead reckoning, manual, simulator...).
    Quality = 4,
    /// Fewer satellites used than `min_sats`, or the count is unknown.
    TooFewSats = 5,
    /// HDOP above the threshold, or unknown with no error estimate to stand in.
    HdopHigh = 6,
    /// Horizontal error estimate above the threshold.
    EpeHigh = 7,
    /// No fix for longer than `stale_timeout_s`.
    Stale = 8,
    /// The receiver repeats its last timestamp (frozen).
    Frozen = 9,
    /// Every check passes, but not yet for `settle_s`.
    Settling = 10,
}

impl UnusableReason {
    /// The snake_case name used in logs and the CLI.
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::None => "none",
            Self::NoData => "no_data",
            Self::NoFix => "no_fix",
            Self::RmcInvalid => "rmc_invalid",
            Self::Quality => "quality",
            Self::TooFewSats => "too_few_sats",
            Self::HdopHigh => "hdop_high",
            Self::EpeHigh => "epe_high",
            Self::Stale => "stale",
            Self::Frozen => "frozen",
            Self::Settling => "settling",
        }
    }
}

/// The gate's decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Verdict {
    /// The position may be used.
    pub usable: bool,
    /// [`UnusableReason::None`] when usable, else the first failing check.
    pub reason: UnusableReason,
}

impl Verdict {
    const fn unusable(reason: UnusableReason) -> Self {
        Self {
            usable: false,
            reason,
        }
    }
}

/// A value with the time it was last seen.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Held<T> {
    value: T,
    at_ns: u64,
}

/// The gate: assess every fix, and call [`Gate::stale`] on a timer.
#[derive(Debug, Clone)]
pub struct Gate {
    config: GateConfig,
    usable: bool,
    passing_since_ns: Option<u64>,
    last_fix_ns: Option<u64>,
    last: Verdict,
    sats: Option<Held<u8>>,
    hdop: Option<Held<f64>>,
    epe: Option<Held<f64>>,
    rmc_valid: Option<Held<bool>>,
    quality: Option<Held<u8>>,
}

fn secs_to_ns(s: f64) -> u64 {
    // Validated config values are finite and >= 0; `as` saturates anyway.
    (s * 1e9) as u64
}

impl Gate {
    /// A gate that has seen nothing (reason [`UnusableReason::NoData`]).
    pub fn new(config: GateConfig) -> Self {
        Self {
            config,
            usable: false,
            passing_since_ns: None,
            last_fix_ns: None,
            last: Verdict::unusable(UnusableReason::NoData),
            sats: None,
            hdop: None,
            epe: None,
            rmc_valid: None,
            quality: None,
        }
    }

    /// The thresholds in force.
    pub fn config(&self) -> &GateConfig {
        &self.config
    }

    /// The last verdict given.
    pub fn verdict(&self) -> Verdict {
        self.last
    }

    /// Judges one fix, at its own `mono_ns`.
    pub fn assess(&mut self, fix: &Fix) -> Verdict {
        let now = fix.mono_ns;
        let timeout = secs_to_ns(self.config.stale_timeout_s);
        if self
            .last_fix_ns
            .is_some_and(|t| now.saturating_sub(t) > timeout)
        {
            self.reset();
        }
        self.last_fix_ns = Some(now);

        hold(&mut self.sats, fix.sats_used, now);
        hold(&mut self.hdop, fix.hdop, now);
        hold(&mut self.epe, fix.epe_h_m, now);
        hold(&mut self.rmc_valid, fix.rmc_valid, now);
        hold(&mut self.quality, fix.quality, now);

        let verdict = match self.check(fix, now, timeout) {
            Some(reason) => {
                self.reset();
                Verdict::unusable(reason)
            }
            None => {
                let since = *self.passing_since_ns.get_or_insert(now);
                if self.usable || now.saturating_sub(since) >= secs_to_ns(self.config.settle_s) {
                    self.usable = true;
                    Verdict {
                        usable: true,
                        reason: UnusableReason::None,
                    }
                } else {
                    Verdict::unusable(UnusableReason::Settling)
                }
            }
        };
        self.last = verdict;
        verdict
    }

    /// Called without a fix: after more than `stale_timeout_s` of silence the position is
    /// unusable ([`UnusableReason::Stale`]) and settling starts over. Otherwise returns the
    /// last verdict.
    pub fn stale(&mut self, now_mono_ns: u64) -> Verdict {
        let timeout = secs_to_ns(self.config.stale_timeout_s);
        match self.last_fix_ns {
            None => self.last,
            Some(t) if now_mono_ns.saturating_sub(t) > timeout => {
                self.reset();
                self.last = Verdict::unusable(UnusableReason::Stale);
                self.last
            }
            Some(_) => self.last,
        }
    }

    fn reset(&mut self) {
        self.usable = false;
        self.passing_since_ns = None;
    }

    /// The first failing check, if any.
    fn check(&self, fix: &Fix, now: u64, max_age: u64) -> Option<UnusableReason> {
        let c = &self.config;
        let fresh = |at: u64| now.saturating_sub(at) <= max_age;
        let sats = self.sats.filter(|h| fresh(h.at_ns)).map(|h| h.value);
        let hdop = self.hdop.filter(|h| fresh(h.at_ns)).map(|h| h.value);
        let epe = self.epe.filter(|h| fresh(h.at_ns)).map(|h| h.value);
        let rmc_valid = self.rmc_valid.filter(|h| fresh(h.at_ns)).map(|h| h.value);
        let quality = self.quality.filter(|h| fresh(h.at_ns)).map(|h| h.value);
        let scale = if self.usable { c.relax_factor } else { 1.0 };

        if fix.frozen {
            return Some(UnusableReason::Frozen);
        }
        match fix.mode {
            0 => return Some(UnusableReason::NoData),
            1 => return Some(UnusableReason::NoFix),
            _ => {}
        }
        if fix.lat_deg.is_none() || fix.lon_deg.is_none() {
            return Some(UnusableReason::NoFix);
        }
        if c.require_rmc_valid && rmc_valid != Some(true) {
            return Some(UnusableReason::RmcInvalid);
        }
        if let Some(q) = quality {
            if !c.accepted_quality.contains(&q) {
                return Some(UnusableReason::Quality);
            }
        }
        if sats.is_none_or(|n| n < c.min_sats) {
            return Some(UnusableReason::TooFewSats);
        }
        let epe_ok = epe.map(|e| e <= c.max_epe_h_m * scale);
        match hdop {
            Some(h) if h > c.max_hdop * scale => return Some(UnusableReason::HdopHigh),
            None if epe_ok != Some(true) => return Some(UnusableReason::HdopHigh),
            _ => {}
        }
        if epe_ok == Some(false) {
            return Some(UnusableReason::EpeHigh);
        }
        None
    }
}

fn hold<T: Copy>(slot: &mut Option<Held<T>>, value: Option<T>, now: u64) {
    if let Some(value) = value {
        *slot = Some(Held { value, at_ns: now });
    }
}

#[cfg(test)]
mod tests;
