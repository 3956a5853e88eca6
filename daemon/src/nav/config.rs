//! The `[route]` and `[guidance]` configuration: where the route comes from (waypoints in the
//! file, or the receiver's own route through RMB), and how the robot is steered along it and
//! around obstacles; their defaults and validation.
//!
//! Navigation is on when the file has either section (`[guidance]` alone: a route is loaded at
//! runtime with `umbractl route load`). The obstacle thresholds are the sonar array's
//! (`[sonar.obstacle]` `stop_m`, `caution_m`): guidance reads them from each obstacle picture,
//! so the two never disagree.
//!
//! Pure: no I/O, no clock.

use serde::{Deserialize, Serialize};

use super::route::{Route, Waypoint};
use crate::config::invalid::Invalid;

/// `[route]`.
#[derive(Debug, Clone, PartialEq, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RouteSection {
    /// Steer to the receiver's active waypoint (RMB destination) and let the receiver advance
    /// its route; excludes `waypoint`, and `umbractl route load` is refused.
    pub follow_receiver: bool,
    /// `[[route.waypoint]]`: the route followed from the start.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub waypoint: Vec<WaypointEntry>,
}

/// `[[route.waypoint]]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct WaypointEntry {
    /// Latitude, degrees WGS84, north positive.
    pub lat: f64,
    /// Longitude, degrees WGS84, east positive.
    pub lon: f64,
    /// A name for `umbractl` and the `guidance` topic.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub name: String,
    /// Arrival radius, m; `[guidance] default_radius_m` when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius_m: Option<f64>,
}

impl RouteSection {
    /// The configured route, `None` without waypoints.
    pub fn route(&self) -> Option<Route> {
        if self.waypoint.is_empty() {
            return None;
        }
        Route::new(self.waypoints()).ok()
    }

    fn waypoints(&self) -> Vec<Waypoint> {
        self.waypoint
            .iter()
            .map(|w| Waypoint {
                name: w.name.clone(),
                lat_deg: w.lat,
                lon_deg: w.lon,
                radius_m: w.radius_m,
            })
            .collect()
    }

    /// Checks the waypoints. The error names the key within `[route]`.
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        if self.follow_receiver && !self.waypoint.is_empty() {
            return Err(Invalid::new(
                &["waypoint"],
                "follow_receiver = true takes the route from the receiver: remove the \
                 [[route.waypoint]] entries, or set follow_receiver = false",
            ));
        }
        for (i, w) in self.waypoint.iter().enumerate() {
            let at = |key: &str, message: String| Invalid::new(&[key], message).at_index(i);
            if !(w.lat.is_finite() && (-90.0..=90.0).contains(&w.lat)) {
                return Err(at("lat", format!("{} is outside -90..90", w.lat)).within("waypoint"));
            }
            if !(w.lon.is_finite() && (-180.0..=180.0).contains(&w.lon)) {
                return Err(at("lon", format!("{} is outside -180..180", w.lon)).within("waypoint"));
            }
            if let Some(r) = w.radius_m {
                if !(r.is_finite() && r > 0.0 && r <= MAX_RADIUS_M) {
                    return Err(at(
                        "radius_m",
                        format!("must be > 0 and at most {MAX_RADIUS_M} m, got {r}"),
                    )
                    .within("waypoint"));
                }
            }
            if w.name.len() > umbra_msg::WAYPOINT_NAME_BYTES {
                return Err(at(
                    "name",
                    format!(
                        "{} bytes: at most {}",
                        w.name.len(),
                        umbra_msg::WAYPOINT_NAME_BYTES
                    ),
                )
                .within("waypoint"));
            }
        }
        if self.waypoint.len() > umbra_msg::control::MAX_ROUTE_WAYPOINTS {
            return Err(Invalid::new(
                &["waypoint"],
                format!(
                    "{} waypoints: at most {}",
                    self.waypoint.len(),
                    umbra_msg::control::MAX_ROUTE_WAYPOINTS
                ),
            ));
        }
        if !self.waypoint.is_empty() {
            Route::new(self.waypoints()).map_err(|e| Invalid::new(&["waypoint"], e.message))?;
        }
        Ok(())
    }
}

/// The largest arrival radius, m.
const MAX_RADIUS_M: f64 = 1000.0;

/// What guidance does while the sonar array cannot see.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SonarFallback {
    /// Stop until the array sees again.
    Stop,
    /// Go on at `slow_speed_mps`.
    Slow,
}

/// `[guidance]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuidanceSection {
    /// Heading errors up to this are steered as `forward`, degrees. Once turning, the robot
    /// turns until the error is under half of it (hysteresis: no left/right/forward flicker at
    /// the edge).
    pub dead_band_deg: f64,
    /// Turn rate per degree of heading error, deg/s per deg.
    pub turn_gain: f64,
    /// The largest turn rate commanded, deg/s.
    pub max_turn_rate_dps: f64,
    /// Speed on a leg, m/s.
    pub cruise_speed_mps: f64,
    /// Speed within `approach_distance_m` of a waypoint where the route turns or ends, m/s.
    pub approach_speed_mps: f64,
    /// Distance before such a waypoint from which the approach speed applies, m.
    pub approach_distance_m: f64,
    /// Arrival radius of waypoints that give none, m.
    pub default_radius_m: f64,
    /// A waypoint is also reached when the robot passes the line through it perpendicular to
    /// the leg (ArduPilot's and RMB's rule), not only inside its radius.
    pub finish_line: bool,
    /// How far ahead along the leg the steering aims, m: the robot converges on the leg
    /// instead of homing on the waypoint from wherever it drifted.
    pub lookahead_m: f64,
    /// A position older than this is stale: stop, s.
    pub max_fix_age_s: f64,
    /// Course over ground is used as heading above this speed, m/s (it means nothing at rest).
    pub cog_min_speed_mps: f64,
    /// Magnetic declination, degrees east positive, for a compass heading (HDG) whose
    /// receiver gives no variation. Absent: such a heading is not used.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub declination_deg: Option<f64>,
    /// Turn rate while turning away from an obstacle, deg/s.
    pub avoid_turn_rate_dps: f64,
    /// Speed while avoiding an obstacle, m/s.
    pub avoid_speed_mps: f64,
    /// After turning away, the path ahead must stay clear for this distance driven before the
    /// robot re-plans from where it is to the waypoint, m.
    pub avoid_clear_m: f64,
    /// The braking the speed limit ahead of an obstacle counts on, m/s²: the robot comes down
    /// to `avoid_speed_mps` at the caution distance, and to 0 at the stop distance. Set it
    /// to what the robot brakes at with margin.
    pub obstacle_decel_mps2: f64,
    /// An obstacle that stays inside the stop distance this long is turned away from on the
    /// spot, s; `inf`: wait for it to go, however long.
    pub obstacle_wait_s: f64,
    /// An obstacle picture older than this counts as blind, s.
    pub max_obstacle_age_s: f64,
    /// With a blind sector (or no recent picture): `stop` or `slow`.
    pub sonar_blind: SonarFallback,
    /// With some sensor unusable but no sector blind: `stop` or `slow`.
    pub sonar_degraded: SonarFallback,
    /// The speed of `slow`, m/s.
    pub slow_speed_mps: f64,
    /// Half the width of the route's corridor, m: a fused position of source `gps_degraded`
    /// (fixes the quality gate refuses, taken with their stated error once the position was
    /// lost) is steered by, at `slow_speed_mps`, only while its 95% horizontal error radius
    /// fits in it; otherwise the robot waits for it (`no_position`).
    pub corridor_m: f64,
}

impl Default for GuidanceSection {
    fn default() -> Self {
        Self {
            dead_band_deg: 5.0,
            turn_gain: 1.5,
            max_turn_rate_dps: 45.0,
            cruise_speed_mps: 1.0,
            approach_speed_mps: 0.4,
            approach_distance_m: 4.0,
            default_radius_m: 2.0,
            finish_line: true,
            lookahead_m: 3.0,
            max_fix_age_s: 2.0,
            cog_min_speed_mps: 0.5,
            declination_deg: None,
            avoid_turn_rate_dps: 30.0,
            avoid_speed_mps: 0.3,
            avoid_clear_m: 1.5,
            obstacle_decel_mps2: 0.5,
            obstacle_wait_s: 3.0,
            max_obstacle_age_s: 1.0,
            sonar_blind: SonarFallback::Stop,
            sonar_degraded: SonarFallback::Slow,
            slow_speed_mps: 0.3,
            corridor_m: 5.0,
        }
    }
}

impl GuidanceSection {
    /// Checks every value. The error names the key within `[guidance]`.
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        let within = |key: &str, v: f64, lo: f64, hi: f64, what: &str| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(Invalid::new(
                    &[key],
                    format!("must be {lo} to {hi} {what}, got {v}"),
                ))
            }
        };
        let positive = |key: &str, v: f64, hi: f64, what: &str| {
            if v.is_finite() && v > 0.0 && v <= hi {
                Ok(())
            } else {
                Err(Invalid::new(
                    &[key],
                    format!("must be > 0 and at most {hi} {what}, got {v}"),
                ))
            }
        };
        within("dead_band_deg", self.dead_band_deg, 0.0, 45.0, "degrees")?;
        positive("turn_gain", self.turn_gain, 100.0, "deg/s per degree")?;
        positive("max_turn_rate_dps", self.max_turn_rate_dps, 360.0, "deg/s")?;
        positive("cruise_speed_mps", self.cruise_speed_mps, 20.0, "m/s")?;
        positive("approach_speed_mps", self.approach_speed_mps, 20.0, "m/s")?;
        if self.approach_speed_mps > self.cruise_speed_mps {
            return Err(Invalid::new(
                &["approach_speed_mps"],
                format!(
                    "must not be above cruise_speed_mps ({}), got {}",
                    self.cruise_speed_mps, self.approach_speed_mps
                ),
            ));
        }
        within(
            "approach_distance_m",
            self.approach_distance_m,
            0.0,
            1000.0,
            "m",
        )?;
        positive("default_radius_m", self.default_radius_m, MAX_RADIUS_M, "m")?;
        within("lookahead_m", self.lookahead_m, 0.0, 1000.0, "m")?;
        positive("max_fix_age_s", self.max_fix_age_s, 60.0, "s")?;
        within(
            "cog_min_speed_mps",
            self.cog_min_speed_mps,
            0.0,
            20.0,
            "m/s",
        )?;
        if let Some(d) = self.declination_deg {
            within("declination_deg", d, -180.0, 180.0, "degrees")?;
        }
        positive(
            "avoid_turn_rate_dps",
            self.avoid_turn_rate_dps,
            360.0,
            "deg/s",
        )?;
        positive("avoid_speed_mps", self.avoid_speed_mps, 20.0, "m/s")?;
        within("avoid_clear_m", self.avoid_clear_m, 0.0, 100.0, "m")?;
        positive(
            "obstacle_decel_mps2",
            self.obstacle_decel_mps2,
            20.0,
            "m/s²",
        )?;
        if self.obstacle_wait_s.is_nan() || self.obstacle_wait_s < 0.0 {
            return Err(Invalid::new(
                &["obstacle_wait_s"],
                format!(
                    "must be 0 or more seconds (inf: wait for good), got {}",
                    self.obstacle_wait_s
                ),
            ));
        }
        positive("max_obstacle_age_s", self.max_obstacle_age_s, 60.0, "s")?;
        positive("slow_speed_mps", self.slow_speed_mps, 20.0, "m/s")?;
        positive("corridor_m", self.corridor_m, 1000.0, "m")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn route(text: &str) -> Result<RouteSection, String> {
        let section: RouteSection = toml::from_str(text).map_err(|e| e.to_string())?;
        section.validate().map_err(|e| e.to_string())?;
        Ok(section)
    }

    #[test]
    fn waypoints_from_the_file_become_the_route() {
        let s = route(
            "[[waypoint]]\nlat = 52.5\nlon = 4.25\nname = \"Gate\"\n\
             [[waypoint]]\nlat = 52.501\nlon = 4.251\nradius_m = 3.5\n",
        )
        .unwrap();
        let r = s.route().unwrap();
        let w = r.waypoints();
        assert_eq!(w.len(), 2);
        assert_eq!(
            (w[0].name.as_str(), w[0].lat_deg, w[0].radius_m),
            ("Gate", 52.5, None)
        );
        assert_eq!((w[1].name.as_str(), w[1].radius_m), ("", Some(3.5)));
        assert!(RouteSection::default().route().is_none());
    }

    #[test]
    fn bad_waypoints_are_named_by_index_and_key() {
        let e =
            route("[[waypoint]]\nlat = 1\nlon = 2\n[[waypoint]]\nlat = 91\nlon = 2\n").unwrap_err();
        assert_eq!(e, "waypoint.1.lat: 91 is outside -90..90");
        let e = route("[[waypoint]]\nlat = 1\nlon = 200\n").unwrap_err();
        assert_eq!(e, "waypoint.0.lon: 200 is outside -180..180");
        let e = route("[[waypoint]]\nlat = 1\nlon = 2\nradius_m = 0\n").unwrap_err();
        assert!(e.starts_with("waypoint.0.radius_m: must be > 0"), "{e}");
        let e = route("follow_receiver = true\n[[waypoint]]\nlat = 1\nlon = 2\n").unwrap_err();
        assert!(e.starts_with("waypoint: follow_receiver = true"), "{e}");
        assert!(route("[[waypoint]]\nlat = 1\n").is_err());
        assert!(route("[[waypoint]]\nlat = 1\nlon = 2\nalt = 3\n").is_err());
    }

    #[test]
    fn guidance_values_are_checked() {
        assert_eq!(GuidanceSection::default().validate(), Ok(()));
        let bad = |f: fn(&mut GuidanceSection)| {
            let mut g = GuidanceSection::default();
            f(&mut g);
            g.validate().unwrap_err().to_string()
        };
        assert!(bad(|g| g.dead_band_deg = -1.0).starts_with("dead_band_deg: must be 0 to 45"));
        assert!(bad(|g| g.cruise_speed_mps = 0.0).starts_with("cruise_speed_mps: must be > 0"));
        assert!(bad(|g| g.approach_speed_mps = 2.0)
            .starts_with("approach_speed_mps: must not be above cruise_speed_mps"));
        assert!(bad(|g| g.max_fix_age_s = f64::NAN).starts_with("max_fix_age_s"));
        assert!(bad(|g| g.declination_deg = Some(200.0)).starts_with("declination_deg"));
        assert!(bad(|g| g.obstacle_decel_mps2 = 0.0).starts_with("obstacle_decel_mps2"));
        assert!(bad(|g| g.obstacle_wait_s = -1.0).starts_with("obstacle_wait_s: must be 0"));
        let g: GuidanceSection = toml::from_str(
            "obstacle_wait_s = inf
",
        )
        .unwrap();
        assert_eq!(g.validate(), Ok(()));
        assert_eq!(g.obstacle_wait_s, f64::INFINITY);
        let g: GuidanceSection =
            toml::from_str("sonar_blind = \"slow\"\ndeclination_deg = -3.5\n").unwrap();
        assert_eq!(g.sonar_blind, SonarFallback::Slow);
        assert_eq!(g.declination_deg, Some(-3.5));
        assert!(toml::from_str::<GuidanceSection>("sonar_blind = \"ignore\"\n").is_err());
    }
}
