//! The `[fusion]` configuration: the local frame's datum, the filter's noise model, the GPS
//! convention, the source-selection bounds and the structure map (`[[fusion.surface]]`), with
//! their defaults and validation.
//!
//! Pure: no I/O, no clock.

use serde::{Deserialize, Serialize};

use crate::config::invalid::Invalid;

/// Most surfaces a map may hold (configured and registered together).
pub const MAX_SURFACES: usize = 256;
/// Most corners of one surface's polygon.
pub const MAX_CORNERS: usize = 32;

/// `[fusion]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionSection {
    /// The local frame's origin; absent: the first usable fix.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub datum: Option<Datum>,
    /// `position` samples per second between updates.
    pub rate_hz: f64,
    /// The share of the receiver's error variance that is slowly varying (multipath,
    /// atmosphere), modelled as a Gauss-Markov offset; the rest is white.
    pub gps_correlated_fraction: f64,
    /// Correlation time of the receiver's slowly varying error, s.
    pub gps_bias_tau_s: f64,
    /// After GPS returns from an absence, the offset between it and the estimate is blended
    /// out over this time, never jumped, s.
    pub gps_blend_s: f64,
    /// GPS fixes missing this long make the next one a return, s.
    pub gps_gap_s: f64,
    /// Usable fixes in a row that must agree with each other before GPS is taken back.
    pub gps_return_fixes: u32,
    /// The innovation gate: a measurement further than this many standard deviations from the
    /// prediction (Mahalanobis distance) is refused and counted.
    pub gate_sigma: f64,
    /// 1σ of a compass heading (HDT/HDG made true), degrees.
    pub compass_sigma_deg: f64,
    /// How far the steel of a mapped structure may turn a magnetic compass near it, degrees
    /// (1σ; 0: never). Within `compass_structure_range_m` of a surface of the map the filter
    /// lets the compass's deviation wander by this much, over `compass_structure_length_m`
    /// of travel, and the surfaces' planes hold the heading instead.
    pub compass_structure_sigma_deg: f64,
    /// ... this near a mapped surface, m.
    pub compass_structure_range_m: f64,
    /// ... changing over this distance travelled, m.
    pub compass_structure_length_m: f64,
    /// A compass heading is tested against the heading the turn rates (a gyro's, else the
    /// wheels') carry: the mean of its innovations over this last while ...
    pub compass_check_s: f64,
    /// ... more than this many of its standard deviations from zero, and the compass is
    /// refused (counted) until it agrees again.
    pub compass_check_sigma: f64,
    /// 1σ of one gyro yaw-rate sample (`imu`), degrees per second.
    pub gyro_noise_dps: f64,
    /// 1σ of the gyro's yaw-rate bias at the start, degrees per second ...
    pub gyro_bias_sigma_dps: f64,
    /// ... and its random walk, degrees per second per √s.
    pub gyro_bias_walk_dps: f64,
    /// 1σ of a GPS course and speed's velocity, per axis, m/s.
    pub gps_velocity_sigma_mps: f64,
    /// Ground speed under which the GPS course says nothing, m/s.
    pub cog_min_speed_mps: f64,
    /// Wheel slip, 1σ per wheel per square root of the distance it rolled, m/√m: what makes
    /// each odometry sample's speed and turn rate noisy (more so the shorter its interval).
    pub odometry_slip_sigma: f64,
    /// 1σ of an odometry speed beside the slip: this fraction of the speed (a scale error
    /// the filter has not learnt yet) ...
    pub odometry_speed_fraction: f64,
    /// ... plus this floor, m/s.
    pub odometry_speed_floor_mps: f64,
    /// Floor of an odometry turn rate's 1σ, degrees per second.
    pub odometry_yaw_rate_sigma_dps: f64,
    /// The motion model's acceleration noise, m/s² (1σ).
    pub accel_sigma_mps2: f64,
    /// The motion model's turn-acceleration noise, degrees per second² (1σ).
    pub yaw_accel_sigma_dps2: f64,
    /// Dead reckoning is `dead_reckoning` for at most this long after the last GPS fix or
    /// plane taken, s; then `none`.
    pub dead_reckoning_max_s: f64,
    /// ... and while the horizontal 1σ (largest axis) stays under this, m.
    pub dead_reckoning_max_sigma_m: f64,
    /// ... and, without odometry in the last second, for at most this long after the last
    /// fix, plane or odometry sample: the motion model alone knows nothing of the motion, s.
    pub dead_reckoning_unaided_s: f64,
    /// A correction of the horizontal position larger than this (by any measurement, in any
    /// source) reaches the published position smoothed in, never as a step; a smaller one at
    /// once, m.
    pub output_step_m: f64,
    /// ... fed in with this time constant (0: every correction at once), s ...
    pub output_smoothing_s: f64,
    /// ... at no more than this speed, m/s.
    pub output_rate_mps: f64,
    /// Register plane observations that match no surface as new surfaces, from the pose.
    pub register_surfaces: bool,
    /// Register only while the horizontal 1σ (largest axis) is under this, m.
    pub register_max_sigma_m: f64,
    /// A registered surface is matched only this far from where it was seen, m.
    pub register_radius_m: f64,
    /// `[[fusion.surface]]`: the structure map.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub surface: Vec<SurfaceEntry>,
}

impl Default for FusionSection {
    fn default() -> Self {
        Self {
            datum: None,
            rate_hz: 20.0,
            gps_correlated_fraction: 0.8,
            gps_bias_tau_s: 60.0,
            gps_blend_s: 10.0,
            gps_gap_s: 3.0,
            gps_return_fixes: 3,
            gate_sigma: 5.0,
            compass_sigma_deg: 2.0,
            compass_structure_sigma_deg: 2.0,
            compass_structure_range_m: 6.0,
            compass_structure_length_m: 30.0,
            compass_check_s: 2.0,
            compass_check_sigma: 3.0,
            gyro_noise_dps: 0.1,
            gyro_bias_sigma_dps: 0.5,
            gyro_bias_walk_dps: 0.002,
            gps_velocity_sigma_mps: 0.2,
            cog_min_speed_mps: 0.5,
            odometry_slip_sigma: 0.02,
            odometry_speed_fraction: 0.01,
            odometry_speed_floor_mps: 0.02,
            odometry_yaw_rate_sigma_dps: 0.3,
            accel_sigma_mps2: 0.5,
            yaw_accel_sigma_dps2: 30.0,
            dead_reckoning_max_s: 60.0,
            dead_reckoning_max_sigma_m: 5.0,
            dead_reckoning_unaided_s: 5.0,
            output_step_m: 0.05,
            output_smoothing_s: 0.5,
            output_rate_mps: 1.0,
            register_surfaces: true,
            register_max_sigma_m: 0.5,
            register_radius_m: 10.0,
            surface: Vec::new(),
        }
    }
}

/// `[fusion] datum`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Datum {
    /// Degrees WGS84.
    pub lat: f64,
    /// Degrees WGS84.
    pub lon: f64,
    /// Metres above the ellipsoid.
    #[serde(default)]
    pub alt_m: f64,
}

/// `[[fusion.surface]]`: one planar surface of a structure, its corners in order around it.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SurfaceEntry {
    /// A name for the log and the status.
    #[serde(default)]
    pub name: String,
    /// Corners as `[east_m, north_m, up_m]` of the local frame (needs `datum`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub polygon: Vec<[f64; 3]>,
    /// Corners as `[lat, lon, alt_hae_m]`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub geodetic: Vec<[f64; 3]>,
    /// How well the surface is known, 1σ along its normal, m.
    #[serde(default = "default_surface_sigma")]
    pub sigma_m: f64,
    /// A direction `[east, north, up]` out of the surface's front: a one-sided face (one
    /// side of a solid pier or beam) is matched only when seen from the front. Left out:
    /// seen from either side (a thin wall, a deck's underside seen only from below anyway).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub facing: Option<[f64; 3]>,
    /// How near the surface its steel turns a magnetic compass, m: within it the compass's
    /// deviation may wander by `compass_structure_sigma_deg` (0: a structure with no steel).
    /// Left out: `compass_structure_range_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub magnetic_range_m: Option<f64>,
}

fn default_surface_sigma() -> f64 {
    0.02
}

impl FusionSection {
    /// Checks every key; the error names the key within `[fusion]`.
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        let range = |key: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(Invalid::new(
                    &[key],
                    format!("must be {lo} to {hi}, got {v}"),
                ))
            }
        };
        let positive = |key: &str, v: f64, hi: f64| {
            if v.is_finite() && v > 0.0 && v <= hi {
                Ok(())
            } else {
                Err(Invalid::new(
                    &[key],
                    format!("must be > 0 and at most {hi}, got {v}"),
                ))
            }
        };
        if let Some(d) = &self.datum {
            let at = |key: &str, m: String| Invalid::new(&[key], m).within("datum");
            if !(d.lat.is_finite() && (-90.0..=90.0).contains(&d.lat)) {
                return Err(at("lat", format!("{} is outside -90..90", d.lat)));
            }
            if !(d.lon.is_finite() && (-180.0..=180.0).contains(&d.lon)) {
                return Err(at("lon", format!("{} is outside -180..180", d.lon)));
            }
            if !(d.alt_m.is_finite() && d.alt_m.abs() <= 20_000.0) {
                return Err(at("alt_m", format!("{} is outside -20000..20000", d.alt_m)));
            }
        }
        positive("rate_hz", self.rate_hz, 200.0)?;
        range(
            "gps_correlated_fraction",
            self.gps_correlated_fraction,
            0.0,
            0.95,
        )?;
        positive("gps_bias_tau_s", self.gps_bias_tau_s, 3600.0)?;
        range("gps_blend_s", self.gps_blend_s, 0.0, 600.0)?;
        positive("gps_gap_s", self.gps_gap_s, 600.0)?;
        if !(1..=50).contains(&self.gps_return_fixes) {
            return Err(Invalid::new(
                &["gps_return_fixes"],
                format!("must be 1 to 50, got {}", self.gps_return_fixes),
            ));
        }
        range("gate_sigma", self.gate_sigma, 2.0, 100.0)?;
        positive("compass_sigma_deg", self.compass_sigma_deg, 90.0)?;
        range(
            "compass_structure_sigma_deg",
            self.compass_structure_sigma_deg,
            0.0,
            90.0,
        )?;
        range(
            "compass_structure_range_m",
            self.compass_structure_range_m,
            0.0,
            1000.0,
        )?;
        positive(
            "compass_structure_length_m",
            self.compass_structure_length_m,
            10000.0,
        )?;
        range("compass_check_s", self.compass_check_s, 0.0, 60.0)?;
        range("compass_check_sigma", self.compass_check_sigma, 1.0, 100.0)?;
        positive("gyro_noise_dps", self.gyro_noise_dps, 100.0)?;
        range("gyro_bias_sigma_dps", self.gyro_bias_sigma_dps, 0.0, 100.0)?;
        range("gyro_bias_walk_dps", self.gyro_bias_walk_dps, 0.0, 10.0)?;
        positive("gps_velocity_sigma_mps", self.gps_velocity_sigma_mps, 10.0)?;
        range("cog_min_speed_mps", self.cog_min_speed_mps, 0.0, 50.0)?;
        range("odometry_slip_sigma", self.odometry_slip_sigma, 0.0, 1.0)?;
        range(
            "odometry_speed_fraction",
            self.odometry_speed_fraction,
            0.0,
            1.0,
        )?;
        positive(
            "odometry_speed_floor_mps",
            self.odometry_speed_floor_mps,
            10.0,
        )?;
        positive(
            "odometry_yaw_rate_sigma_dps",
            self.odometry_yaw_rate_sigma_dps,
            90.0,
        )?;
        positive("accel_sigma_mps2", self.accel_sigma_mps2, 50.0)?;
        positive("yaw_accel_sigma_dps2", self.yaw_accel_sigma_dps2, 1000.0)?;
        range(
            "dead_reckoning_max_s",
            self.dead_reckoning_max_s,
            0.0,
            3600.0,
        )?;
        positive(
            "dead_reckoning_max_sigma_m",
            self.dead_reckoning_max_sigma_m,
            1000.0,
        )?;
        range(
            "dead_reckoning_unaided_s",
            self.dead_reckoning_unaided_s,
            0.0,
            3600.0,
        )?;
        range("output_step_m", self.output_step_m, 0.0, 10.0)?;
        range("output_smoothing_s", self.output_smoothing_s, 0.0, 60.0)?;
        positive("output_rate_mps", self.output_rate_mps, 100.0)?;
        positive("register_max_sigma_m", self.register_max_sigma_m, 100.0)?;
        positive("register_radius_m", self.register_radius_m, 1000.0)?;
        if self.surface.len() > MAX_SURFACES {
            return Err(Invalid::new(
                &["surface"],
                format!("{} surfaces: at most {MAX_SURFACES}", self.surface.len()),
            ));
        }
        for (i, s) in self.surface.iter().enumerate() {
            s.validate(self.datum.is_some())
                .map_err(|e| e.at_index(i).within("surface"))?;
        }
        Ok(())
    }
}

impl SurfaceEntry {
    fn validate(&self, has_datum: bool) -> Result<(), Invalid> {
        let corners = match (self.polygon.is_empty(), self.geodetic.is_empty()) {
            (false, true) => {
                if !has_datum {
                    return Err(Invalid::new(
                        &["polygon"],
                        "ENU corners need [fusion] datum: set it, or give the corners as \
                         geodetic = [[lat, lon, alt_hae_m], ...]",
                    ));
                }
                ("polygon", &self.polygon)
            }
            (true, false) => ("geodetic", &self.geodetic),
            (true, true) => {
                return Err(Invalid::new(
                    &["polygon"],
                    "a surface needs its corners: polygon = [[east_m, north_m, up_m], ...] or \
                     geodetic = [[lat, lon, alt_hae_m], ...]",
                ))
            }
            (false, false) => {
                return Err(Invalid::new(
                    &["geodetic"],
                    "give the corners once: polygon or geodetic, not both",
                ))
            }
        };
        let (key, points) = corners;
        if !(3..=MAX_CORNERS).contains(&points.len()) {
            return Err(Invalid::new(
                &[key],
                format!("{} corners: a surface has 3 to {MAX_CORNERS}", points.len()),
            ));
        }
        if points.iter().flatten().any(|v| !v.is_finite()) {
            return Err(Invalid::new(
                &[key],
                "every coordinate must be a finite number",
            ));
        }
        if key == "geodetic"
            && points
                .iter()
                .any(|p| p[0].abs() > 90.0 || p[1].abs() > 180.0)
        {
            return Err(Invalid::new(
                &[key],
                "latitudes must be within -90..90 and longitudes within -180..180",
            ));
        }
        if let Some(f) = self.facing {
            let norm = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
            if !(norm.is_finite() && norm > 1e-9) {
                return Err(Invalid::new(
                    &["facing"],
                    "must be a direction out of the face's front, e.g. [0.0, -1.0, 0.0]",
                ));
            }
        }
        if let Some(r) = self.magnetic_range_m {
            if !(r.is_finite() && (0.0..=1000.0).contains(&r)) {
                return Err(Invalid::new(
                    &["magnetic_range_m"],
                    format!("must be 0 to 1000 m, got {r}"),
                ));
            }
        }
        if !(self.sigma_m.is_finite() && self.sigma_m > 0.0 && self.sigma_m <= 10.0) {
            return Err(Invalid::new(
                &["sigma_m"],
                format!("must be > 0 and at most 10 m, got {}", self.sigma_m),
            ));
        }
        Ok(())
    }
}
