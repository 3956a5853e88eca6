//! The steering law: from a heading error to a command, a turn rate and a speed.
//!
//! The seed paper steers LEFT, RIGHT or FORWARD on the bare comparison of two angles, which
//! turns the wrong way across north and flickers around "equal". Here the error is the signed
//! smallest angle ([`crate::geo::angle_diff_deg`]), the turn rate is proportional to it up to a
//! limit, and a dead band with hysteresis decides `forward`: a turn starts when the error
//! leaves the dead band and ends when it is back under half of it. The speed drops as the error
//! grows (to zero from 90° on: the robot turns on the spot rather than drive away from its
//! course) and to the approach speed near a waypoint where the route turns or ends.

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
    /// The decision for heading error `error_deg` (positive = the course is to the right).
    pub fn steer(&mut self, error_deg: f64, config: &GuidanceSection) -> Steering {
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
        let rate = (config.turn_gain * error_deg).clamp(-limit, limit);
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
        let d = s.steer(4.9, &c);
        assert_eq!(
            (d.command, d.turn_rate_dps),
            (guidance_command::FORWARD, 0.0)
        );
        let d = s.steer(-4.9, &c);
        assert_eq!(d.command, guidance_command::FORWARD);
    }

    #[test]
    fn the_turn_rate_is_proportional_and_limited() {
        let mut s = Steer::default();
        let c = config();
        let d = s.steer(20.0, &c);
        assert_eq!(
            (d.command, d.turn_rate_dps),
            (guidance_command::RIGHT, 30.0)
        );
        let d = s.steer(-20.0, &c);
        assert_eq!(
            (d.command, d.turn_rate_dps),
            (guidance_command::LEFT, -30.0)
        );
        let d = s.steer(170.0, &c);
        assert_eq!(d.turn_rate_dps, c.max_turn_rate_dps);
    }

    #[test]
    fn the_dead_band_has_hysteresis() {
        let mut s = Steer::default();
        let c = config();
        assert_eq!(s.steer(6.0, &c).command, guidance_command::RIGHT);
        // Back inside the band but above half of it: the turn goes on.
        assert_eq!(s.steer(3.0, &c).command, guidance_command::RIGHT);
        assert_eq!(s.steer(2.0, &c).command, guidance_command::FORWARD);
        // Not turning: 3 degrees stays forward.
        assert_eq!(s.steer(3.0, &c).command, guidance_command::FORWARD);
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
