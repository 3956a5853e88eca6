//! The steering law: from a heading error to a command, a turn rate and a speed.
//!
//! The seed paper steers LEFT, RIGHT or FORWARD on the bare comparison of two angles, which
//! turns the wrong way across north and flickers around "equal". Here the error is the signed
//! smallest angle ([`crate::geo::angle_diff_deg`]), the turn rate is proportional to it up to a
//! limit, and a dead band with hysteresis decides `forward`: a turn starts when the error
//! leaves the dead band and ends when it is back under half of it. The speed drops as the error
//! grows (to zero from 90° on: the robot turns on the spot rather than drive away from its
//! course) and to the approach speed near a waypoint where the route turns or ends.
//!
//! The heading loop closes once per heading update: the turn rate commanded on one heading
//! holds until the next, so over an update period `T` the robot turns `gain × error × T`.
//! With `gain × T` above 1 every correction overshoots (a 1 Hz receiver with the default
//! gain of 1.5 swings right, left, right after every turn; at 0.5 Hz the loop is unstable),
//! so the gain is capped at [`LOOP_FRACTION`]` / T`, `T` the measured interval between
//! heading updates: one period never takes out more than three quarters of the error.

/// The largest share of the heading error one heading update's turn may take out.
pub const LOOP_FRACTION: f64 = 0.75;

use umbra_msg::guidance_command;

use super::config::GuidanceSection;

/// The steering state: whether a turn is under way (the dead band's hysteresis).
#[derive(Debug, Clone, Default)]
pub struct Steer {
    turning: bool,
}

/// A steering decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Steering {
    /// `forward`, `left` or `right`.
    pub command: u8,
    /// Degrees per second, positive = right.
    pub turn_rate_dps: f64,
}

impl Steer {
    /// The decision for heading error `error_deg` (positive = the course is to the right),
    /// with headings coming every `period_s` (`None`: not known yet).
    pub fn steer(
        &mut self,
        error_deg: f64,
        period_s: Option<f64>,
        config: &GuidanceSection,
    ) -> Steering {
        let band = config.dead_band_deg;
        let exit = if self.turning { band / 2.0 } else { band };
        self.turning = error_deg.abs() > exit;
        if !self.turning {
            return Steering {
                command: guidance_command::FORWARD,
                turn_rate_dps: 0.0,
            };
        }
        let limit = config.max_turn_rate_dps;
        let gain = match period_s {
            Some(t) if t > 0.0 => config.turn_gain.min(LOOP_FRACTION / t),
            _ => config.turn_gain,
        };
        let rate = (gain * error_deg).clamp(-limit, limit);
        Steering {
            command: if error_deg > 0.0 {
                guidance_command::RIGHT
            } else {
                guidance_command::LEFT
            },
            turn_rate_dps: rate,
        }
    }

    /// Forgets the turn under way (after a stop, an avoidance, a new waypoint).
    pub fn reset(&mut self) {
        self.turning = false;
    }
}

/// The suggested speed: cruise, or the approach speed within `approach_distance_m` of a
/// waypoint where the robot must slow (`slow_at_waypoint`: the route turns there or ends),
/// scaled by the cosine of the heading error and zero from 90° on.
pub fn speed(
    config: &GuidanceSection,
    error_deg: f64,
    distance_m: f64,
    slow_at_waypoint: bool,
) -> f64 {
    let base = if slow_at_waypoint && distance_m <= config.approach_distance_m {
        config.approach_speed_mps
    } else {
        config.cruise_speed_mps
    };
    base * error_deg.to_radians().cos().max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> GuidanceSection {
        GuidanceSection::default()
    }

    #[test]
    fn inside_the_dead_band_is_forward() {
        let mut s = Steer::default();
        let c = config();
        let d = s.steer(4.9, None, &c);
        assert_eq!(
            (d.command, d.turn_rate_dps),
            (guidance_command::FORWARD, 0.0)
        );
        let d = s.steer(-4.9, None, &c);
        assert_eq!(d.command, guidance_command::FORWARD);
    }

    #[test]
    fn the_turn_rate_is_proportional_and_limited() {
        let mut s = Steer::default();
        let c = config();
        let d = s.steer(20.0, None, &c);
        assert_eq!(
            (d.command, d.turn_rate_dps),
            (guidance_command::RIGHT, 30.0)
        );
        let d = s.steer(-20.0, None, &c);
        assert_eq!(
            (d.command, d.turn_rate_dps),
            (guidance_command::LEFT, -30.0)
        );
        let d = s.steer(170.0, None, &c);
        assert_eq!(d.turn_rate_dps, c.max_turn_rate_dps);
    }

    #[test]
    fn slow_headings_lower_the_gain() {
        let mut s = Steer::default();
        let c = config();
        // 5 Hz: 0.75 / 0.2 = 3.75 is above the configured gain, which stands.
        assert_eq!(s.steer(10.0, Some(0.2), &c).turn_rate_dps, 15.0);
        // 1 Hz: three quarters of the error per second.
        assert_eq!(s.steer(10.0, Some(1.0), &c).turn_rate_dps, 7.5);
        // 0.5 Hz: three eighths.
        assert_eq!(s.steer(-20.0, Some(2.0), &c).turn_rate_dps, -7.5);
    }

    #[test]
    fn the_dead_band_has_hysteresis() {
        let mut s = Steer::default();
        let c = config();
        assert_eq!(s.steer(6.0, None, &c).command, guidance_command::RIGHT);
        // Back inside the band but above half of it: the turn goes on.
        assert_eq!(s.steer(3.0, None, &c).command, guidance_command::RIGHT);
        assert_eq!(s.steer(2.0, None, &c).command, guidance_command::FORWARD);
        // Not turning: 3 degrees stays forward.
        assert_eq!(s.steer(3.0, None, &c).command, guidance_command::FORWARD);
    }

    #[test]
    fn speed_drops_with_the_error_and_near_a_turning_waypoint() {
        let c = config();
        assert_eq!(speed(&c, 0.0, 100.0, true), c.cruise_speed_mps);
        assert_eq!(speed(&c, 0.0, 3.0, true), c.approach_speed_mps);
        assert_eq!(speed(&c, 0.0, 3.0, false), c.cruise_speed_mps);
        assert!((speed(&c, 60.0, 100.0, false) - 0.5 * c.cruise_speed_mps).abs() < 1e-12);
        assert_eq!(speed(&c, 120.0, 100.0, false), 0.0);
        assert_eq!(
            speed(&c, -90.0, 100.0, false).max(0.0),
            speed(&c, -90.0, 100.0, false)
        );
    }
}
