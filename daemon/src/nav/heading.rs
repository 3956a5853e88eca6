//! Which true heading guidance steers by: the receiver's compass (HDT, or HDG made true with
//! the receiver's variation, else the configured declination), else the course over ground
//! while the robot moves fast enough for it to mean something, else none.
//!
//! A compass heading compared with a true bearing is off by the local declination, so a
//! magnetic heading without a known declination is never used. A compass heading missing from
//! one epoch is held for up to `max_fix_age_s` (receivers interleave HDG with their fix
//! sentences); the course over ground is never held.
//!
//! Pure: time comes from the fixes.

use umbra_msg::{heading_source, GpsFix};

use crate::geo::wrap_360;

/// A heading and where it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heading {
    /// Degrees true, [0, 360).
    pub deg: f64,
    /// A [`heading_source`] code.
    pub source: u8,
    /// CLOCK_MONOTONIC of the fix it came from, ns.
    pub mono_ns: u64,
}

/// The heading chooser.
#[derive(Debug, Clone)]
pub struct HeadingSelector {
    declination_deg: Option<f64>,
    cog_min_speed_mps: f64,
    hold_ns: u64,
    last_compass: Option<Heading>,
}

impl HeadingSelector {
    /// A chooser with the configured declination, course-over-ground speed and hold time.
    pub fn new(declination_deg: Option<f64>, cog_min_speed_mps: f64, hold_s: f64) -> Self {
        Self {
            declination_deg,
            cog_min_speed_mps,
            hold_ns: (hold_s * 1e9) as u64,
            last_compass: None,
        }
    }

    /// The true compass heading of one fix: HDT, else HDG's magnetic heading made true by the
    /// receiver (`heading_true_deg`), else by the configured declination.
    fn compass(&self, fix: &GpsFix) -> Option<f64> {
        if fix.heading_true_deg.is_finite() {
            return Some(wrap_360(fix.heading_true_deg));
        }
        let declination = self.declination_deg?;
        fix.heading_mag_deg
            .is_finite()
            .then(|| wrap_360(fix.heading_mag_deg + declination))
    }

    /// The heading at fix `fix` (received at `fix.header.mono_ns`), `None` when there is none.
    pub fn update(&mut self, fix: &GpsFix) -> Option<Heading> {
        let mono_ns = fix.header.mono_ns;
        if let Some(deg) = self.compass(fix) {
            let heading = Heading {
                deg,
                source: heading_source::HDG,
                mono_ns,
            };
            self.last_compass = Some(heading);
            return Some(heading);
        }
        if let Some(held) = self.held(mono_ns) {
            return Some(held);
        }
        let moving = fix.speed_mps.is_finite() && fix.speed_mps >= self.cog_min_speed_mps;
        (moving && fix.track_deg.is_finite() && fix.usable == 1).then(|| Heading {
            deg: wrap_360(fix.track_deg),
            source: heading_source::COG,
            mono_ns,
        })
    }

    /// The last compass heading, while younger than the hold time at `now_ns`.
    fn held(&self, now_ns: u64) -> Option<Heading> {
        self.last_compass
            .filter(|h| now_ns.saturating_sub(h.mono_ns) <= self.hold_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fix(mono_ns: u64) -> GpsFix {
        let mut f = GpsFix::default();
        f.header.mono_ns = mono_ns;
        f.usable = 1;
        f
    }

    #[test]
    fn hdt_and_receiver_corrected_hdg_come_first() {
        let mut s = HeadingSelector::new(None, 0.5, 2.0);
        let mut f = fix(1);
        f.heading_true_deg = 359.5;
        f.heading_mag_deg = 10.0;
        f.track_deg = 90.0;
        f.speed_mps = 3.0;
        let h = s.update(&f).unwrap();
        assert_eq!((h.deg, h.source), (359.5, heading_source::HDG));
    }

    #[test]
    fn a_magnetic_heading_needs_a_declination() {
        let mut f = fix(1);
        f.heading_mag_deg = 355.0;
        // No variation from the receiver and none configured: not a true heading.
        assert_eq!(HeadingSelector::new(None, 0.5, 2.0).update(&f), None);
        // East declination is added, west subtracted; the result wraps.
        let h = HeadingSelector::new(Some(7.5), 0.5, 2.0)
            .update(&f)
            .unwrap();
        assert_eq!((h.deg, h.source), (2.5, heading_source::HDG));
        let h = HeadingSelector::new(Some(-4.0), 0.5, 2.0)
            .update(&f)
            .unwrap();
        assert_eq!(h.deg, 351.0);
    }

    #[test]
    fn course_over_ground_only_when_moving_and_never_held() {
        let mut s = HeadingSelector::new(None, 0.5, 2.0);
        let mut f = fix(1);
        f.track_deg = 123.0;
        f.speed_mps = 0.4;
        assert_eq!(s.update(&f), None, "too slow: course means nothing");
        f.speed_mps = 0.6;
        let h = s.update(&f).unwrap();
        assert_eq!((h.deg, h.source), (123.0, heading_source::COG));
        let mut slow = fix(2);
        slow.track_deg = 123.0;
        slow.speed_mps = 0.1;
        assert_eq!(s.update(&slow), None);
    }

    #[test]
    fn a_compass_heading_is_held_across_epochs_without_one() {
        let mut s = HeadingSelector::new(None, 0.5, 2.0);
        let mut f = fix(1_000_000_000);
        f.heading_true_deg = 45.0;
        s.update(&f).unwrap();
        let later = fix(2_500_000_000);
        let h = s.update(&later).unwrap();
        assert_eq!((h.deg, h.mono_ns), (45.0, 1_000_000_000));
        // Past the hold time it is gone.
        assert_eq!(s.update(&fix(3_100_000_000)), None);
    }
}
