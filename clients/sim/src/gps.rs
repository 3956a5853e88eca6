//! The simulated GPS receiver: the NMEA 0183 bytes a Garmin eTrex Vista class handheld would
//! write to its serial port for a robot whose true pose is given, with the receiver's errors
//! and the degradation of a GPS shadow (a flyover, a bridge, a tunnel mouth) at the antenna.
//!
//! Pure: no I/O, no clock. Time is an input (`t_s`, sim seconds); randomness comes from one
//! ChaCha8 stream seeded by a `u64`, drawn in a fixed order, so the same seed and inputs give
//! the same bytes on every machine.
//!
//! What one [`GpsSim::epoch`] writes, in the order of the Garmin captures in gpsd's regression
//! logs (GPSmap 76S, Geko 201, GPS 48): `$GPRMC`, `$GPRMB` (while a destination is active),
//! `$GPGGA`, `$GPGSA`, the `$GPGSV` group (every epoch up to 1 Hz, once a second above: faster
//! receivers do that), `$PGRME` and, on a unit with a compass, `$HCHDG` last. The epoch
//! opens with the time-stamped RMC and always ends with the same sentence, so the daemon learns
//! its cycle ender after two epochs and publishes each epoch at its last byte.
//!
//! The error model, per horizontal axis: white noise (`sigma_m`) plus a first-order
//! Gauss-Markov bias (`bias_sigma_m` stationary, correlation time `bias_tau_s`, propagated with
//! its exact discretisation `b' = φ b + σ √(1 − φ²) w`, φ = exp(−dt/τ)); vertically both are
//! [`VERTICAL_PER_HORIZONTAL`] times larger. In a shadow of depth d the satellites used and the
//! HDOP move linearly from their open-sky values to the zone's, the white noise from `sigma_m`
//! to the zone's `error_m`, and a multipath bias of `d · multipath_bias_m` (its direction drawn
//! when the antenna enters a shadow) is added, and a fixed offset of `d · bias_m` (east, north:
//! a reflection off a known wall, the same way every time), and the compass is deviated by `d ·
//! compass_deviation_deg` (a structure's steel; the sign goes with the multipath's direction).
//! The bias state evolves every epoch, with or
//! without a fix, so a fix that comes back carries no jump the model does not make.
//!
//! The receiver is honest in open sky: `$PGRME` states the error the model actually makes, as
//! gpsd and the daemon read it (horizontal figure = CEP50 = 1.1774 σ per axis, vertical = 50 %
//! bound = 0.6745 σ, spherical = their root sum square; see FACTS.md), the multipath and the
//! fixed offset counted as a spread of their size over both axes, and the HDOP scales with the
//! noise during reacquisition. A shadow may make it over-confident: PGRME and the HDOP are
//! then its honest figures times `1 + (reported_error_scale − 1) · d`, what a receiver that
//! takes reflected signals for direct ones does in a street canyon, so a quality gate that
//! trusts them lets the biased fix through.
//!
//! Loss of fix: after `loss_after_s` of continuous full depth the fix is lost (GGA quality 0 and
//! no position, RMC `V`, GSA mode 1, empty PGRME; the clock keeps running, so time fields stay).
//! Once the antenna is out of full shadow for `recovery_s` the fix comes back with
//! [`REACQ_ERROR_FACTOR`] times the noise and HDOP and only [`REACQ_MIN_SATS`] satellites, both
//! relaxing to the zone's values with time constant [`REACQ_TAU_S`].

use std::f64::consts::TAU;
use std::fmt::Write as _;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use thiserror::Error;
use umbrad::sim_api::civil::{civil_from_days, days_from_civil};
use umbrad::sim_api::geo::{self, EnuFrame, Geodetic, WGS84_A, WGS84_E2};

/// Vertical error per horizontal error (VDOP ≈ 1.5 HDOP in the Garmin captures: 3.0 vs 2.0).
pub const VERTICAL_PER_HORIZONTAL: f64 = 1.5;
/// CEP50 of a circular normal error per its one-axis σ.
pub const CEP50_PER_SIGMA: f64 = 1.1774;
/// 50 % bound of a normal error per its σ.
pub const HALF_BOUND_PER_SIGMA: f64 = 0.6745;
/// Noise and HDOP multiplier on the first epoch after a lost fix comes back.
pub const REACQ_ERROR_FACTOR: f64 = 3.0;
/// Time constant of the reacquisition transient (noise, HDOP and satellites), s: after 10 s the
/// excess noise is down to 5 %.
pub const REACQ_TAU_S: f64 = 3.0;
/// Satellites used on the first epoch after a lost fix comes back (the fewest for 3D).
pub const REACQ_MIN_SATS: u32 = 4;
/// Doppler speed noise per metre of per-axis position noise, (m/s)/m: 0.05 m/s at 2 m.
pub const SPEED_NOISE_PER_M: f64 = 0.025;
/// Most satellites a 12-channel receiver uses or lists.
pub const MAX_CHANNELS: u32 = 12;
/// Highest HDOP written; the daemon reads values above 89.99 as unknown.
pub const MAX_HDOP: f64 = 50.0;
/// Lowest HDOP written: no receiver claims a better geometry.
pub const MIN_HDOP: f64 = 0.5;
/// Smallest [`Shadow::reported_error_scale`]: a receiver 20 times over-confident.
pub const MIN_REPORTED_ERROR_SCALE: f64 = 0.05;

const KNOTS_PER_MPS: f64 = 3600.0 / 1852.0;
const NM_PER_M: f64 = 1.0 / 1852.0;
/// Slack on time comparisons, s (epoch times are sums of periods).
const TIME_EPS_S: f64 = 1e-6;
const DAY_CS: i64 = 8_640_000;

/// The receiver: its output cadence and line, its error model in open sky and its compass. As
/// a scenario's `[gps]` table (`crate::scenario`, which checks the ranges the file allows:
/// `rate_hz` is a whole number of hertz there), every key is optional: [`Default`] fills in
/// what is left out.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GpsParams {
    /// Epochs per second (at most 20; Garmin handhelds: 0.5 or 1).
    #[serde(deserialize_with = "whole_hz")]
    pub rate_hz: f64,
    /// Line speed, 8N1.
    pub baud: u32,
    /// White position noise per horizontal axis, 1σ, m.
    pub sigma_m: f64,
    /// Stationary 1σ of the slowly wandering (Gauss-Markov) bias per horizontal axis, m.
    pub bias_sigma_m: f64,
    /// Correlation time of the bias, s.
    pub bias_tau_s: f64,
    /// Satellites used in open sky (4..=12).
    pub sats: u32,
    /// HDOP in open sky.
    pub hdop: f64,
    /// The unit has a magnetic compass and sends `$HCHDG`.
    pub heading: bool,
    /// Compass noise, 1σ, degrees.
    pub heading_sigma_deg: f64,
    /// Magnetic variation (declination) at the site, degrees, east positive.
    pub variation_deg: f64,
}

impl Default for GpsParams {
    /// A scenario's `[gps]` with no keys: a 5 Hz receiver at 38400 baud, 0.5 m of noise and
    /// 1 m of bias per axis in open sky, with a compass.
    fn default() -> Self {
        Self {
            rate_hz: 5.0,
            baud: 38400,
            sigma_m: 0.5,
            bias_sigma_m: 1.0,
            bias_tau_s: 120.0,
            sats: 10,
            hdop: 0.9,
            heading: true,
            heading_sigma_deg: 1.0,
            variation_deg: 0.0,
        }
    }
}

/// `rate_hz` as a file gives it: a whole number of hertz.
fn whole_hz<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    u32::deserialize(d).map(f64::from)
}

/// A [`GpsParams`] or start time that cannot be simulated; `key` names the field.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{key}: {message}")]
pub struct InvalidGpsParams {
    /// The field, e.g. `rate_hz` or `utc_start.month`.
    pub key: &'static str,
    /// What is wrong with it.
    pub message: String,
}

fn invalid(key: &'static str, message: impl Into<String>) -> InvalidGpsParams {
    InvalidGpsParams {
        key,
        message: message.into(),
    }
}

impl GpsParams {
    /// Checks every value's range.
    pub fn validate(&self) -> Result<(), InvalidGpsParams> {
        let finite_at_least = |key, v: f64, min: f64| {
            if v.is_finite() && v >= min {
                Ok(())
            } else {
                Err(invalid(
                    key,
                    format!("must be finite and >= {min}, got {v}"),
                ))
            }
        };
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 20.0) {
            return Err(invalid(
                "rate_hz",
                format!("must be in (0, 20], got {}", self.rate_hz),
            ));
        }
        if self.baud == 0 {
            return Err(invalid("baud", "must be > 0"));
        }
        finite_at_least("sigma_m", self.sigma_m, 0.0)?;
        finite_at_least("bias_sigma_m", self.bias_sigma_m, 0.0)?;
        if !(self.bias_tau_s.is_finite() && self.bias_tau_s > 0.0) {
            return Err(invalid(
                "bias_tau_s",
                format!("must be finite and > 0, got {}", self.bias_tau_s),
            ));
        }
        if !(REACQ_MIN_SATS..=MAX_CHANNELS).contains(&self.sats) {
            return Err(invalid(
                "sats",
                format!(
                    "must be in {REACQ_MIN_SATS}..={MAX_CHANNELS}, got {}",
                    self.sats
                ),
            ));
        }
        if !(self.hdop.is_finite() && (MIN_HDOP..=MAX_HDOP).contains(&self.hdop)) {
            return Err(invalid(
                "hdop",
                format!("must be in {MIN_HDOP}..={MAX_HDOP}, got {}", self.hdop),
            ));
        }
        finite_at_least("heading_sigma_deg", self.heading_sigma_deg, 0.0)?;
        if !(self.variation_deg.is_finite() && self.variation_deg.abs() <= 180.0) {
            return Err(invalid(
                "variation_deg",
                format!("must be in [-180, 180], got {}", self.variation_deg),
            ));
        }
        Ok(())
    }

    /// Seconds between epochs.
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }
}

/// UTC at sim time 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UtcTime {
    /// Year, 1980..=2079 (RMC sends two digits).
    pub year: u16,
    /// Month, 1..=12.
    pub month: u8,
    /// Day of the month, from 1.
    pub day: u8,
    /// Seconds since midnight, [0, 86400).
    pub seconds_of_day: f64,
}

impl UtcTime {
    fn validate(&self) -> Result<(), InvalidGpsParams> {
        if !(1980..=2079).contains(&self.year) {
            return Err(invalid(
                "utc_start.year",
                format!("must be in 1980..=2079, got {}", self.year),
            ));
        }
        if !(1..=12).contains(&self.month) {
            return Err(invalid(
                "utc_start.month",
                format!("must be in 1..=12, got {}", self.month),
            ));
        }
        let last = days_in_month(self.year, self.month);
        if !(1..=last).contains(&self.day) {
            return Err(invalid(
                "utc_start.day",
                format!("must be in 1..={last}, got {}", self.day),
            ));
        }
        if !(self.seconds_of_day.is_finite() && (0.0..86_400.0).contains(&self.seconds_of_day)) {
            return Err(invalid(
                "utc_start.seconds_of_day",
                format!("must be in [0, 86400), got {}", self.seconds_of_day),
            ));
        }
        Ok(())
    }
}

/// Where the antenna truly is and how it moves.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Truth {
    /// Latitude, degrees (WGS84).
    pub lat_deg: f64,
    /// Longitude, degrees (WGS84).
    pub lon_deg: f64,
    /// Altitude above mean sea level, m.
    pub alt_m: f64,
    /// Speed over ground, m/s.
    pub speed_mps: f64,
    /// Course over ground, degrees true.
    pub course_deg: f64,
    /// Heading of the body (what the compass measures), degrees true.
    pub heading_deg: f64,
}

/// The shadow at the antenna this epoch: `depth` 0 (open sky) .. 1 (full), with the zone's
/// full-depth profile. Values out of range are clamped (depth to 0..=1, sats to 0..=12, hdop to
/// 0.5..=50, `reported_error_scale` to [`MIN_REPORTED_ERROR_SCALE`]..=1, a `bias_m` that is not
/// finite to none, the rest to >= 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shadow {
    /// How deep in the shadow the antenna is, 0..=1.
    pub depth: f64,
    /// Satellites used at full depth (at least [`REACQ_MIN_SATS`] are used while a fix holds).
    pub sats: u32,
    /// HDOP at full depth.
    pub hdop: f64,
    /// White position noise per horizontal axis at full depth, 1σ, m. Keep it in proportion
    /// to `hdop` (error = HDOP × range error) for a zone whose HDOP tells the truth.
    pub error_m: f64,
    /// Multipath bias at full depth, m (horizontal, in one direction per shadow entry).
    pub multipath_bias_m: f64,
    /// Fixed offset of the position at full depth, east and north, m: the same direction on
    /// every entry, added to the multipath bias.
    pub bias_m: [f64; 2],
    /// What the receiver reports of its error (PGRME and HDOP) per its true error at full
    /// depth, 1 honest, under 1 over-confident.
    pub reported_error_scale: f64,
    /// The compass's deviation at full depth, degrees (the structure's steel; its sign drawn
    /// with the multipath's direction).
    pub compass_deviation_deg: f64,
    /// The fix is lost after this long at full depth; `None`: degraded, never lost.
    pub loss_after_s: Option<f64>,
    /// Once out of full shadow, the lost fix comes back after this long, s.
    pub recovery_s: f64,
}

/// The destination a receiver navigating to a waypoint reports in `$GPRMB`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RmbDest {
    /// Waypoint name (`,`, `*`, `$`, `!` and non-printable bytes are sent as `_`).
    pub id: String,
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// The arrival circle was entered or the perpendicular passed.
    pub arrived: bool,
}

/// What one epoch wrote.
#[derive(Debug, Clone)]
pub struct Epoch {
    /// The sentences, CR LF terminated, as they go on the wire.
    pub bytes: Vec<u8>,
    /// How many sentences.
    pub sentences: usize,
    /// Time the bytes take on the wire at the receiver's baud rate (10 bits a byte), s.
    pub burst_s: f64,
    /// What the receiver reported, before the formatting rounded it.
    pub fix: ReportedFix,
}

/// The fix as the receiver computed it. Without a fix (`valid` false) the position and error
/// fields are NaN, and `sats`/`hdop` are 0.
#[derive(Debug, Clone, Copy)]
pub struct ReportedFix {
    /// The receiver has a fix (RMC `A`, GGA quality 1).
    pub valid: bool,
    /// GGA quality: 1 GPS, 0 none.
    pub quality: u8,
    /// Reported latitude, degrees.
    pub lat_deg: f64,
    /// Reported longitude, degrees.
    pub lon_deg: f64,
    /// Satellites used.
    pub sats: u32,
    /// Reported HDOP.
    pub hdop: f64,
    /// Reported minus true position, east, m.
    pub error_east_m: f64,
    /// Reported minus true position, north, m.
    pub error_north_m: f64,
    /// The model's 1σ per horizontal axis this epoch (noise, bias, multipath and the fixed
    /// offset), m: the receiver's true error, whatever it reports.
    pub sigma_axis_m: f64,
    /// `$PGRME` horizontal figure as computed (CEP50 of `sigma_axis_m`, times the shadow's
    /// reported error scale), m.
    pub hpe_m: f64,
}

impl ReportedFix {
    fn none() -> Self {
        Self {
            valid: false,
            quality: 0,
            lat_deg: f64::NAN,
            lon_deg: f64::NAN,
            sats: 0,
            hdop: 0.0,
            error_east_m: f64::NAN,
            error_north_m: f64::NAN,
            sigma_axis_m: f64::NAN,
            hpe_m: f64::NAN,
        }
    }
}

/// A satellite in view. The sky is fixed for a run (satellites move ~0.5°/min).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Satellite {
    prn: u8,
    elevation_deg: u8,
    azimuth_deg: u16,
}

/// The leg the receiver navigates: RMB's cross-track error is measured from it.
#[derive(Debug, Clone, PartialEq)]
struct Leg {
    dest_id: String,
    dest: (f64, f64),
    /// Origin waypoint: the previous destination (a route), else where navigation began (a
    /// Garmin GoTo, no name); `None` until a fix gives one.
    origin: Option<(f64, f64)>,
    origin_id: String,
}

/// Normal draws of one epoch, always all taken so that the stream does not depend on the path.
struct Draws {
    bias: [f64; 3],
    noise: [f64; 3],
    heading: f64,
    speed: f64,
    course: f64,
    azimuth_u: f64,
    snr: [f64; MAX_CHANNELS as usize],
}

/// The simulated receiver.
#[derive(Debug, Clone)]
pub struct GpsSim {
    params: GpsParams,
    rng: ChaCha8Rng,
    /// Days since 1970-01-01 of the start date.
    start_day: i64,
    start_sod: f64,
    /// In view, highest first; the first `n` used are the `n` used in the solution.
    sky: Vec<Satellite>,
    /// GSV goes out every this many epochs.
    gsv_every: u64,
    epochs: u64,
    last_t_s: Option<f64>,
    /// Gauss-Markov bias east, north, up, m.
    bias_m: [f64; 3],
    prev_depth: f64,
    multipath_azimuth_rad: f64,
    /// Since when the antenna has been at full depth without a break.
    full_since_s: Option<f64>,
    lost: bool,
    /// While lost: since when the antenna has been out of full shadow.
    out_of_full_since_s: Option<f64>,
    /// The recovery time of the last shadow seen.
    recovery_s: f64,
    reacquired_at_s: Option<f64>,
    leg: Option<Leg>,
}

impl GpsSim {
    /// A receiver with `params`, its noise seeded by `seed`, whose clock reads `utc_start` at
    /// sim time 0. It starts with a fix (warm), and the bias in its stationary distribution.
    pub fn new(params: GpsParams, seed: u64, utc_start: UtcTime) -> Result<Self, InvalidGpsParams> {
        params.validate()?;
        utc_start.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let sky = draw_sky(&mut rng, (params.sats + 3).clamp(8, MAX_CHANNELS));
        let gsv_every = if params.rate_hz > 1.0 {
            params.rate_hz.round().max(1.0) as u64
        } else {
            1
        };
        let start_day = days_from_civil(
            i64::from(utc_start.year),
            u32::from(utc_start.month),
            u32::from(utc_start.day),
        );
        Ok(Self {
            params,
            rng,
            start_day,
            start_sod: utc_start.seconds_of_day,
            sky,
            gsv_every,
            epochs: 0,
            last_t_s: None,
            bias_m: [0.0; 3],
            prev_depth: 0.0,
            multipath_azimuth_rad: 0.0,
            full_since_s: None,
            lost: false,
            out_of_full_since_s: None,
            recovery_s: 0.0,
            reacquired_at_s: None,
            leg: None,
        })
    }

    /// Seconds between epochs.
    pub fn period_s(&self) -> f64 {
        self.params.period_s()
    }

    /// The receiver's parameters.
    pub fn params(&self) -> &GpsParams {
        &self.params
    }

    /// The epoch at sim time `t_s` (strictly increasing, multiples of [`GpsSim::period_s`]),
    /// for the antenna at `truth`, under `shadow` (`None`: open sky), navigating to `rmb`.
    pub fn epoch(
        &mut self,
        t_s: f64,
        truth: &Truth,
        shadow: Option<&Shadow>,
        rmb: Option<&RmbDest>,
    ) -> Epoch {
        let draws = self.draw();
        let dt = self.last_t_s.map(|prev| (t_s - prev).max(0.0));
        self.last_t_s = Some(t_s);
        self.propagate_bias(dt, &draws);

        let zone = shadow.map(clamped);
        let depth = zone.map_or(0.0, |z| z.depth);
        if depth > 0.0 && self.prev_depth <= 0.0 {
            self.multipath_azimuth_rad = draws.azimuth_u * TAU;
        }
        self.prev_depth = depth;
        self.update_fix_state(t_s, depth, zone.as_ref());

        let p = &self.params;
        let lerp = |open: f64, full: f64| open + (full - open) * depth;
        let (zone_sats, zone_hdop, zone_error, zone_multipath) = zone
            .map_or((f64::from(p.sats), p.hdop, p.sigma_m, 0.0), |z| {
                (f64::from(z.sats), z.hdop, z.error_m, z.multipath_bias_m)
            });
        let (zone_offset, zone_reported) =
            zone.map_or(([0.0; 2], 1.0), |z| (z.bias_m, z.reported_error_scale));
        let reported = lerp(1.0, zone_reported);
        let deviation = depth
            * zone.map_or(0.0, |z| z.compass_deviation_deg)
            * self.multipath_azimuth_rad.sin().signum();
        let n_view = self.sky.len() as u32;
        let target_sats =
            (lerp(f64::from(p.sats), zone_sats).round() as u32).clamp(REACQ_MIN_SATS, n_view);
        let since_reacq = self.reacquired_at_s.map(|t0| (t_s - t0).max(0.0));
        let relax = since_reacq.map_or(0.0, |s| (-s / REACQ_TAU_S).exp());
        let k = 1.0 + (REACQ_ERROR_FACTOR - 1.0) * relax;
        let sats = if self.lost {
            0
        } else {
            let missing = f64::from(target_sats.saturating_sub(REACQ_MIN_SATS)) * relax;
            target_sats - (missing.round() as u32)
        };
        let hdop = (lerp(p.hdop, zone_hdop) * k * reported).clamp(MIN_HDOP, MAX_HDOP);
        let noise = lerp(p.sigma_m, zone_error).max(0.0) * k;
        let multipath = depth * zone_multipath;
        let (mp_sin, mp_cos) = self.multipath_azimuth_rad.sin_cos();
        let fixed = [depth * zone_offset[0], depth * zone_offset[1]];

        let err_e = self.bias_m[0] + noise * draws.noise[0] + multipath * mp_sin + fixed[0];
        let err_n = self.bias_m[1] + noise * draws.noise[1] + multipath * mp_cos + fixed[1];
        let err_u = self.bias_m[2] + VERTICAL_PER_HORIZONTAL * noise * draws.noise[2];
        let offsets_squared = multipath * multipath + fixed[0] * fixed[0] + fixed[1] * fixed[1];
        let sigma_axis =
            (noise * noise + p.bias_sigma_m * p.bias_sigma_m + offsets_squared / 2.0).sqrt();
        let sigma_v = VERTICAL_PER_HORIZONTAL * noise.hypot(p.bias_sigma_m);
        let hpe = CEP50_PER_SIGMA * sigma_axis * reported;
        let vpe = HALF_BOUND_PER_SIGMA * sigma_v * reported;

        let (lat, lon) = offset(truth.lat_deg, truth.lon_deg, truth.alt_m, err_e, err_n);
        let alt = truth.alt_m + err_u;
        let sigma_speed = SPEED_NOISE_PER_M * noise;
        let speed = (truth.speed_mps + sigma_speed * draws.speed).abs();
        let sigma_course_deg = sigma_speed.atan2(truth.speed_mps.abs()).to_degrees();
        let course = geo::wrap_360(truth.course_deg + sigma_course_deg * draws.course);
        let heading_mag = geo::wrap_360(
            truth.heading_deg + p.heading_sigma_deg * draws.heading - p.variation_deg + deviation,
        );

        let fix = if self.lost {
            ReportedFix::none()
        } else {
            ReportedFix {
                valid: true,
                quality: 1,
                lat_deg: lat,
                lon_deg: lon,
                sats,
                hdop,
                error_east_m: err_e,
                error_north_m: err_n,
                sigma_axis_m: sigma_axis,
                hpe_m: hpe,
            }
        };
        let tracked = if !self.lost {
            sats
        } else if depth < 1.0 {
            target_sats
        } else {
            0
        };

        let mut out = Writer::default();
        let (date, time) = self.utc(t_s);
        let with_gsv = self.epochs.is_multiple_of(self.gsv_every);
        self.epochs += 1;

        // RMC
        let mut s = String::with_capacity(96);
        let _ = write!(s, "GPRMC,{time},");
        if fix.valid {
            s.push_str("A,");
            push_lat_lon(&mut s, lat, lon);
            let _ = write!(s, ",{:.2},{},{date},", speed * KNOTS_PER_MPS, deg1(course));
        } else {
            let _ = write!(s, "V,,,,,,,{date},");
        }
        push_east_west(&mut s, p.variation_deg);
        s.push_str(if fix.valid { ",A" } else { ",N" });
        out.sentence(&s);

        // RMB
        if let Some(dest) = rmb {
            let s = self.rmb(dest, &fix, speed, course);
            out.sentence(&s);
        }
        let p = &self.params;

        // GGA
        s.clear();
        let _ = write!(s, "GPGGA,{time},");
        if fix.valid {
            push_lat_lon(&mut s, lat, lon);
            let _ = write!(s, ",1,{sats:02},{hdop:.1},{alt:.1},M,,M,,");
        } else {
            s.push_str(",,,,0,00,,,M,,M,,");
        }
        out.sentence(&s);

        // GSA
        s.clear();
        s.push_str("GPGSA,A,");
        s.push_str(if fix.valid { "3" } else { "1" });
        for i in 0..MAX_CHANNELS as usize {
            s.push(',');
            if fix.valid && i < sats as usize {
                let _ = write!(s, "{:02}", self.sky[i].prn);
            }
        }
        if fix.valid {
            let vdop = VERTICAL_PER_HORIZONTAL * hdop;
            let _ = write!(s, ",{:.1},{hdop:.1},{vdop:.1}", hdop.hypot(vdop));
        } else {
            s.push_str(",,,");
        }
        out.sentence(&s);

        // GSV
        if with_gsv {
            let pages = self.sky.len().div_ceil(4);
            for (page, group) in self.sky.chunks(4).enumerate() {
                s.clear();
                let _ = write!(s, "GPGSV,{pages},{},{:02}", page + 1, self.sky.len());
                for (j, sat) in group.iter().enumerate() {
                    let i = page * 4 + j;
                    let snr = if i < tracked as usize {
                        let elevation = f64::from(sat.elevation_deg).to_radians().sin();
                        (25.0 + 25.0 * elevation - 12.0 * depth + draws.snr[i])
                            .round()
                            .clamp(20.0, 55.0) as u32
                    } else {
                        0
                    };
                    let _ = write!(
                        s,
                        ",{:02},{:02},{:03},{snr:02}",
                        sat.prn, sat.elevation_deg, sat.azimuth_deg
                    );
                }
                out.sentence(&s);
            }
        }

        // PGRME
        s.clear();
        if fix.valid {
            let _ = write!(s, "PGRME,{hpe:.1},M,{vpe:.1},M,{:.1},M", hpe.hypot(vpe));
        } else {
            s.push_str("PGRME,,M,,M,,M");
        }
        out.sentence(&s);

        // HDG
        if p.heading {
            s.clear();
            let _ = write!(s, "HCHDG,{},,,", deg1(heading_mag));
            push_east_west(&mut s, p.variation_deg);
            out.sentence(&s);
        }

        let burst_s = out.bytes.len() as f64 * 10.0 / f64::from(p.baud);
        Epoch {
            bytes: out.bytes,
            sentences: out.count,
            burst_s,
            fix,
        }
    }

    fn draw(&mut self) -> Draws {
        let rng = &mut self.rng;
        let mut normal = || -> f64 { rng.sample(StandardNormal) };
        let bias = [normal(), normal(), normal()];
        let noise = [normal(), normal(), normal()];
        let (heading, speed, course) = (normal(), normal(), normal());
        let snr = std::array::from_fn(|_| normal());
        let azimuth_u = self.rng.random::<f64>();
        Draws {
            bias,
            noise,
            heading,
            speed,
            course,
            azimuth_u,
            snr,
        }
    }

    /// Exact discretisation of the first-order Gauss-Markov bias over `dt` (`None`: the first
    /// epoch, drawn from the stationary distribution).
    fn propagate_bias(&mut self, dt: Option<f64>, draws: &Draws) {
        let p = &self.params;
        let sigma = [
            p.bias_sigma_m,
            p.bias_sigma_m,
            VERTICAL_PER_HORIZONTAL * p.bias_sigma_m,
        ];
        let phi = dt.map_or(0.0, |dt| (-dt / p.bias_tau_s).exp());
        let drive = (1.0 - phi * phi).max(0.0).sqrt();
        for ((b, sigma), w) in self.bias_m.iter_mut().zip(sigma).zip(draws.bias) {
            *b = phi * *b + sigma * drive * w;
        }
    }

    /// Loss after `loss_after_s` at full depth; recovery `recovery_s` after leaving it.
    fn update_fix_state(&mut self, t_s: f64, depth: f64, zone: Option<&Shadow>) {
        let full = depth >= 1.0;
        if full {
            self.full_since_s.get_or_insert(t_s);
        } else {
            self.full_since_s = None;
        }
        // A lost fix comes back once the antenna is out of the full depth of every profile that
        // loses it: a shallower zone, or another zone's degraded sky that keeps a fix (zones
        // overlap), counts as out. The recovery time is the losing zone's.
        let losing = full && zone.is_some_and(|z| z.loss_after_s.is_some());
        if let Some(z) = zone.filter(|z| z.loss_after_s.is_some()) {
            self.recovery_s = z.recovery_s;
        }
        if !self.lost {
            let loss_after = zone.and_then(|z| z.loss_after_s);
            if let (Some(since), Some(after)) = (self.full_since_s, loss_after) {
                if t_s - since >= after - TIME_EPS_S {
                    self.lost = true;
                    self.out_of_full_since_s = None;
                    self.reacquired_at_s = None;
                }
            }
        } else if losing {
            self.out_of_full_since_s = None;
        } else {
            let since = *self.out_of_full_since_s.get_or_insert(t_s);
            if t_s - since >= self.recovery_s - TIME_EPS_S {
                self.lost = false;
                self.out_of_full_since_s = None;
                self.reacquired_at_s = Some(t_s);
            }
        }
    }

    /// `(ddmmyy, hhmmss.ss)` at sim time `t_s`.
    fn utc(&self, t_s: f64) -> (String, String) {
        let cs = ((self.start_sod + t_s) * 100.0).round() as i64;
        let (y, m, d) = civil_from_days(self.start_day + cs.div_euclid(DAY_CS));
        let cs = cs.rem_euclid(DAY_CS);
        let (h, min, sec, frac) = (cs / 360_000, cs / 6_000 % 60, cs / 100 % 60, cs % 100);
        (
            format!("{d:02}{m:02}{:02}", y.rem_euclid(100)),
            format!("{h:02}{min:02}{sec:02}.{frac:02}"),
        )
    }

    /// The `$GPRMB` body for `dest`, measured from the reported position as a receiver does.
    fn rmb(
        &mut self,
        dest: &RmbDest,
        fix: &ReportedFix,
        speed_mps: f64,
        course_deg: f64,
    ) -> String {
        let dest_pos = (dest.lat_deg, dest.lon_deg);
        let dest_id = sanitize_id(&dest.id);
        let here = fix.valid.then_some((fix.lat_deg, fix.lon_deg));
        let same = self
            .leg
            .as_ref()
            .is_some_and(|l| l.dest_id == dest_id && l.dest == dest_pos);
        if !same {
            let previous = self.leg.take();
            self.leg = Some(match previous {
                Some(prev) => Leg {
                    origin: Some(prev.dest),
                    origin_id: prev.dest_id,
                    dest_id,
                    dest: dest_pos,
                },
                None => Leg {
                    origin: here,
                    origin_id: String::new(),
                    dest_id,
                    dest: dest_pos,
                },
            });
        }
        let Some(leg) = self.leg.as_mut() else {
            return String::new();
        };
        if leg.origin.is_none() {
            leg.origin = here;
        }

        let mut s = String::with_capacity(96);
        s.push_str(if fix.valid { "GPRMB,A," } else { "GPRMB,V," });
        match (here, leg.origin) {
            (Some(here), Some(origin)) => {
                let frame = EnuFrame::new(geodetic(origin));
                let xte = geo::cross_track_m(
                    frame.to_enu(&geodetic(origin)),
                    frame.to_enu(&geodetic(leg.dest)),
                    frame.to_enu(&geodetic(here)),
                );
                // Right of the track: steer left to get back.
                let steer = if xte > 0.0 { 'L' } else { 'R' };
                let _ = write!(s, "{:.3},{steer},", xte.abs() * NM_PER_M);
            }
            _ => s.push_str(",,"),
        }
        let _ = write!(s, "{},{},", leg.origin_id, leg.dest_id);
        push_lat_lon(&mut s, leg.dest.0, leg.dest.1);
        match here {
            Some(here) => {
                let (bearing, range) = geo::bearing_distance(&geodetic(here), &geodetic(leg.dest));
                let closing = speed_mps * (course_deg - bearing).to_radians().cos();
                let _ = write!(
                    s,
                    ",{:.3},{},{:.1},",
                    range * NM_PER_M,
                    deg1(bearing),
                    closing * KNOTS_PER_MPS
                );
            }
            None => s.push_str(",,,,"),
        }
        s.push(if dest.arrived { 'A' } else { 'V' });
        s.push_str(if fix.valid { ",A" } else { ",N" });
        s
    }
}

/// Collects sentences with their checksum and terminator.
#[derive(Default)]
struct Writer {
    bytes: Vec<u8>,
    count: usize,
}

impl Writer {
    /// Appends `$body*hh\r\n`.
    fn sentence(&mut self, body: &str) {
        if body.is_empty() {
            return;
        }
        let checksum = body.bytes().fold(0u8, |x, b| x ^ b);
        self.bytes.push(b'$');
        self.bytes.extend_from_slice(body.as_bytes());
        self.bytes
            .extend_from_slice(format!("*{checksum:02X}\r\n").as_bytes());
        self.count += 1;
    }
}

fn clamped(z: &Shadow) -> Shadow {
    let non_negative = |v: f64| if v > 0.0 { v } else { 0.0 };
    Shadow {
        depth: if z.depth > 0.0 { z.depth.min(1.0) } else { 0.0 },
        sats: z.sats.min(MAX_CHANNELS),
        hdop: if z.hdop > MIN_HDOP {
            z.hdop.min(MAX_HDOP)
        } else {
            MIN_HDOP
        },
        error_m: non_negative(z.error_m),
        multipath_bias_m: non_negative(z.multipath_bias_m),
        bias_m: if z.bias_m.iter().all(|v| v.is_finite()) {
            z.bias_m
        } else {
            [0.0; 2]
        },
        reported_error_scale: if z.reported_error_scale > MIN_REPORTED_ERROR_SCALE {
            z.reported_error_scale.min(1.0)
        } else {
            MIN_REPORTED_ERROR_SCALE
        },
        compass_deviation_deg: non_negative(z.compass_deviation_deg).min(180.0),
        loss_after_s: z.loss_after_s.map(non_negative),
        recovery_s: non_negative(z.recovery_s),
    }
}

/// `n` satellites in view with distinct PRNs, highest first.
fn draw_sky(rng: &mut ChaCha8Rng, n: u32) -> Vec<Satellite> {
    let mut prns: Vec<u8> = (1..=32).collect();
    for i in 0..n as usize {
        let j = rng.random_range(i..prns.len());
        prns.swap(i, j);
    }
    let mut sky: Vec<Satellite> = prns[..n as usize]
        .iter()
        .map(|&prn| Satellite {
            prn,
            elevation_deg: rng.random_range(5..=85),
            azimuth_deg: rng.random_range(0..360),
        })
        .collect();
    sky.sort_by_key(|s| std::cmp::Reverse(s.elevation_deg));
    sky
}

/// `(lat, lon)` moved `east_m`, `north_m` on the ellipsoid (radii of curvature at the point).
fn offset(lat_deg: f64, lon_deg: f64, h_m: f64, east_m: f64, north_m: f64) -> (f64, f64) {
    let (sin_lat, cos_lat) = lat_deg.to_radians().sin_cos();
    let w2 = 1.0 - WGS84_E2 * sin_lat * sin_lat;
    let prime_vertical = WGS84_A / w2.sqrt();
    let meridian = WGS84_A * (1.0 - WGS84_E2) / (w2 * w2.sqrt());
    let lat = (lat_deg + (north_m / (meridian + h_m)).to_degrees()).clamp(-90.0, 90.0);
    let lon = lon_deg + (east_m / ((prime_vertical + h_m) * cos_lat.max(1e-9))).to_degrees();
    (lat, (lon + 180.0).rem_euclid(360.0) - 180.0)
}

fn geodetic((lat_deg, lon_deg): (f64, f64)) -> Geodetic {
    Geodetic {
        lat_deg,
        lon_deg,
        h_m: 0.0,
    }
}

/// `ddmm.mmmm,N,dddmm.mmmm,E`.
fn push_lat_lon(s: &mut String, lat_deg: f64, lon_deg: f64) {
    push_ddmm(s, lat_deg, 2, 'N', 'S');
    s.push(',');
    push_ddmm(s, lon_deg, 3, 'E', 'W');
}

/// Degrees as NMEA `[d]ddmm.mmmm,H`, rounded to 0.0001 minute with the carry into the degrees
/// done on integers (59.99995' never prints as 60.0000').
fn push_ddmm(s: &mut String, deg: f64, width: usize, positive: char, negative: char) {
    let units = (deg.abs() * 600_000.0).round() as u64;
    let (whole, rest) = (units / 600_000, units % 600_000);
    let hemisphere = if deg < 0.0 { negative } else { positive };
    let _ = write!(
        s,
        "{whole:0width$}{:02}.{:04},{hemisphere}",
        rest / 10_000,
        rest % 10_000
    );
}

/// `x.x,E` or `x.x,W`.
fn push_east_west(s: &mut String, deg: f64) {
    let _ = write!(s, "{:.1},{}", deg.abs(), if deg < 0.0 { 'W' } else { 'E' });
}

/// An angle in [0, 360) to one decimal, never printed as 360.0.
fn deg1(deg: f64) -> String {
    let tenths = (geo::wrap_360(deg) * 10.0).round() as u32 % 3600;
    format!("{}.{}", tenths / 10, tenths % 10)
}

fn sanitize_id(id: &str) -> String {
    id.chars()
        .map(|c| {
            if c.is_ascii_graphic() && !matches!(c, ',' | '*' | '$' | '!') {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn is_leap(y: u16) -> bool {
    (y.is_multiple_of(4) && !y.is_multiple_of(100)) || y.is_multiple_of(400)
}

fn days_in_month(y: u16, m: u8) -> u8 {
    match m {
        2 if is_leap(y) => 29,
        2 => 28,
        4 | 6 | 9 | 11 => 30,
        _ => 31,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use umbrad::sim_api::geo::Enu;
    use umbrad::sim_api::gps::{DecodeError, Decoder};
    use umbrad::sim_api::gps::{EpochAssembler, Fix};

    /// Half the resolution of `ddmm.mmmm`, degrees, plus rounding slack.
    const LAT_LON_RES_DEG: f64 = 0.5e-4 / 60.0 + 1e-12;

    /// The daemon's codec and epoch assembler, fed as its device task would.
    #[derive(Default)]
    struct Daemon {
        decoder: Decoder,
        assembler: EpochAssembler,
        errors: Vec<DecodeError>,
    }

    impl Daemon {
        /// Feeds one epoch's bytes; returns the fixes completed and whether the line had to go
        /// quiet to complete one (the cycle ender not yet learned).
        fn feed(&mut self, bytes: &[u8], mono_ns: u64) -> (Vec<Fix>, bool) {
            let mut fixes = Vec::new();
            let Self {
                decoder,
                assembler,
                errors,
            } = self;
            decoder.push(bytes, |d| match d.result {
                Ok(s) => assembler.push(&s, mono_ns, &mut |f| fixes.push(f)),
                Err(e) => errors.push(e),
            });
            let quiet = assembler.pending_since_ns().is_some();
            if quiet {
                assembler.flush_quiet(&mut |f| fixes.push(f));
            }
            (fixes, quiet)
        }
    }

    /// An eTrex Vista class handheld: ~2.5 m per axis in open sky, reporting every 2 s at 4800
    /// baud as Garmin handhelds do (its full output with a route is ~530 bytes, more than the
    /// 480 bytes a second the line carries).
    fn etrex() -> GpsParams {
        GpsParams {
            rate_hz: 0.5,
            baud: 4800,
            sigma_m: 1.5,
            bias_sigma_m: 2.0,
            bias_tau_s: 60.0,
            sats: 9,
            hdop: 1.0,
            heading: true,
            heading_sigma_deg: 2.0,
            variation_deg: 0.0,
        }
    }

    /// A 1 Hz receiver on a 9600 baud line (its full output fits in a second).
    fn one_hz() -> GpsParams {
        GpsParams {
            rate_hz: 1.0,
            baud: 9600,
            ..etrex()
        }
    }

    fn start() -> UtcTime {
        UtcTime {
            year: 2026,
            month: 6,
            day: 14,
            seconds_of_day: 12.0 * 3600.0,
        }
    }

    fn ns(t_s: f64) -> u64 {
        (t_s * 1e9) as u64 + 1_000_000_000
    }

    fn home() -> Geodetic {
        Geodetic {
            lat_deg: 48.8566,
            lon_deg: 2.3522,
            h_m: 35.0,
        }
    }

    /// A robot driving at 1 m/s on course 60°, its body turning slowly.
    fn driving(t_s: f64) -> Truth {
        let (sin, cos) = 60f64.to_radians().sin_cos();
        let p = EnuFrame::new(home()).to_geodetic(Enu {
            e: t_s * sin,
            n: t_s * cos,
            u: 0.0,
        });
        Truth {
            lat_deg: p.lat_deg,
            lon_deg: p.lon_deg,
            alt_m: 35.0,
            speed_mps: 1.0,
            course_deg: 60.0,
            heading_deg: geo::wrap_360(t_s * 7.0),
        }
    }

    /// Decoded minus true, east and north, m.
    fn decoded_error(f: &Fix, truth: &Truth) -> (f64, f64) {
        let frame = EnuFrame::new(Geodetic {
            lat_deg: truth.lat_deg,
            lon_deg: truth.lon_deg,
            h_m: 0.0,
        });
        let p = frame.to_enu(&Geodetic {
            lat_deg: f.lat_deg.unwrap(),
            lon_deg: f.lon_deg.unwrap(),
            h_m: 0.0,
        });
        (p.e, p.n)
    }

    fn lines(bytes: &[u8]) -> Vec<&str> {
        let text = std::str::from_utf8(bytes).unwrap();
        assert!(text.ends_with("\r\n"));
        text.split_terminator("\r\n").collect()
    }

    fn rms(v: &[f64]) -> f64 {
        (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
    }

    fn zone() -> Shadow {
        Shadow {
            depth: 1.0,
            sats: 5,
            hdop: 4.0,
            error_m: 6.0,
            multipath_bias_m: 4.0,
            bias_m: [0.0; 2],
            reported_error_scale: 1.0,
            compass_deviation_deg: 0.0,
            loss_after_s: Some(5.0),
            recovery_s: 4.0,
        }
    }

    #[test]
    fn the_daemon_decodes_every_epoch_cleanly_and_once() {
        let params = GpsParams {
            rate_hz: 5.0,
            baud: 38_400,
            ..etrex()
        };
        let mut sim = GpsSim::new(params, 7, start()).unwrap();
        let dest = RmbDest {
            id: "WP1".into(),
            lat_deg: 48.857,
            lon_deg: 2.353,
            arrived: false,
        };
        let mut daemon = Daemon::default();
        for i in 0..300u32 {
            let t = f64::from(i) * sim.period_s();
            let truth = driving(t);
            let epoch = sim.epoch(t, &truth, None, Some(&dest));
            let (fixes, quiet) = daemon.feed(&epoch.bytes, ns(t));
            assert_eq!(fixes.len(), 1, "epoch {i}");
            // From the third epoch on, the learned cycle ender closes the epoch at its last byte.
            assert!(i < 2 || !quiet, "epoch {i} needed the line to go quiet");
            let f = &fixes[0];
            let r = &epoch.fix;
            assert!(r.valid);
            assert_eq!(f.time_of_day_ms, Some(12 * 3_600_000 + i * 200));
            assert_eq!(f.mode, 3);
            assert_eq!(f.quality, Some(1));
            assert_eq!(f.rmc_valid, Some(true));
            assert!((f.lat_deg.unwrap() - r.lat_deg).abs() <= LAT_LON_RES_DEG);
            assert!((f.lon_deg.unwrap() - r.lon_deg).abs() <= LAT_LON_RES_DEG);
            assert_eq!(f.sats_used, Some(9));
            assert_eq!(r.sats, 9);
            assert!((f.hdop.unwrap() - r.hdop).abs() <= 0.05 + 1e-9);
            let drms = core::f64::consts::SQRT_2 * r.sigma_axis_m;
            assert!((f.epe_h_m.unwrap() - drms).abs() < 0.07, "{f:?}");
            assert_eq!(f.sats_visible, Some(12));
            assert!((f.speed_mps.unwrap() - 1.0).abs() < 0.2);
            let route = f.route.unwrap();
            assert!(route.valid);
            assert_eq!(route.destination.as_str(), "WP1");
            assert!(!route.arrived);

            let lines = lines(&epoch.bytes);
            assert_eq!(lines.len(), epoch.sentences);
            assert!(lines.iter().all(|l| l.len() + 2 <= 82), "{lines:?}");
            assert!(lines[0].starts_with("$GPRMC,"));
            assert!(lines[1].starts_with("$GPRMB,"));
            assert!(lines[2].starts_with("$GPGGA,"));
            assert!(lines[3].starts_with("$GPGSA,A,3,"));
            assert!(lines.last().unwrap().starts_with("$HCHDG,"));
            let gsv = lines.iter().filter(|l| l.starts_with("$GPGSV,")).count();
            // Once a second at 5 Hz, all three pages.
            assert_eq!(gsv, if i % 5 == 0 { 3 } else { 0 }, "epoch {i}");
        }
        assert!(daemon.errors.is_empty(), "{:?}", daemon.errors);
        let stats = daemon.decoder.stats();
        assert_eq!(stats.checksum_failures, 0);
        assert_eq!(stats.malformed, 0);
        assert_eq!(stats.overlong, 0);
        assert_eq!(stats.ignored, 0);
        assert_eq!(stats.sentences_good, 300 * 6 + 60 * 3);
    }

    #[test]
    fn burst_time_is_the_bytes_on_the_wire() {
        let dest = RmbDest {
            id: "WP1".into(),
            lat_deg: 48.857,
            lon_deg: 2.353,
            arrived: false,
        };
        for rate_hz in [0.5, 1.0] {
            let params = GpsParams { rate_hz, ..etrex() };
            let mut sim = GpsSim::new(params, 1, start()).unwrap();
            for i in 0..20 {
                let t = f64::from(i) * sim.period_s();
                let rmb = (i % 2 == 0).then_some(&dest);
                let epoch = sim.epoch(t, &driving(t), None, rmb);
                assert_eq!(epoch.burst_s, epoch.bytes.len() as f64 * 10.0 / 4800.0);
                // At 4800 baud the full output with a route needs more than a second (which is
                // why Garmin handhelds report every 2 s); without one it fits in a second.
                if rate_hz == 0.5 || rmb.is_none() {
                    assert!(epoch.burst_s < sim.period_s(), "{}", epoch.burst_s);
                } else {
                    assert!(epoch.burst_s > 1.0, "{}", epoch.burst_s);
                }
            }
        }
    }

    #[test]
    fn open_sky_errors_follow_the_model() {
        let params = GpsParams {
            sigma_m: 1.5,
            bias_sigma_m: 1.0,
            bias_tau_s: 10.0,
            ..one_hz()
        };
        let mut sim = GpsSim::new(params, 11, start()).unwrap();
        let mut daemon = Daemon::default();
        let (mut east, mut north) = (Vec::new(), Vec::new());
        for i in 0..2000 {
            let t = f64::from(i);
            let truth = driving(t);
            let epoch = sim.epoch(t, &truth, None, None);
            let (fixes, _) = daemon.feed(&epoch.bytes, ns(t));
            let (e, n) = decoded_error(&fixes[0], &truth);
            assert!((e - epoch.fix.error_east_m).abs() < 0.2);
            assert!((n - epoch.fix.error_north_m).abs() < 0.2);
            east.push(e);
            north.push(n);
        }
        let stationary = (1.5f64 * 1.5 + 1.0).sqrt();
        for axis in [&east, &north] {
            let r = rms(axis);
            assert!(
                (r / stationary - 1.0).abs() < 0.2,
                "rms {r}, model {stationary}"
            );
            let mean = axis.iter().sum::<f64>() / axis.len() as f64;
            assert!(mean.abs() < 0.5, "mean {mean}");
            // Lag-1 correlation: only the bias is correlated, φ = exp(-1/10).
            let lag1 = axis.windows(2).map(|w| w[0] * w[1]).sum::<f64>()
                / (axis.len() - 1) as f64
                / (r * r);
            let expected = (-0.1f64).exp() * 1.0 / (stationary * stationary);
            assert!(
                (lag1 - expected).abs() < 0.1,
                "lag1 {lag1}, model {expected}"
            );
        }
        assert!(daemon.errors.is_empty());
    }

    #[test]
    fn a_partial_shadow_degrades_honestly() {
        let params = GpsParams {
            baud: 9600,
            bias_tau_s: 10.0,
            ..one_hz()
        };
        let mut sim = GpsSim::new(params, 5, start()).unwrap();
        let half = Shadow {
            depth: 0.5,
            loss_after_s: None,
            ..zone()
        };
        let mut daemon = Daemon::default();
        let (mut squares, mut sigma) = (0.0, 0.0);
        for i in 0..2000 {
            let t = f64::from(i);
            let truth = driving(t);
            let epoch = sim.epoch(t, &truth, Some(&half), None);
            let (fixes, _) = daemon.feed(&epoch.bytes, ns(t));
            let f = &fixes[0];
            // Halfway from open sky (9 sats, HDOP 1.0) to the zone's 5 sats and HDOP 4.0.
            assert_eq!(f.sats_used, Some(7));
            assert_eq!(f.hdop, Some(2.5));
            let (e, n) = decoded_error(f, &truth);
            squares += (e * e + n * n) / 2.0;
            sigma = epoch.fix.sigma_axis_m;
        }
        // Noise 3.75 m, bias 2 m, multipath 2 m in one direction: per axis sqrt(14.06+4+2).
        assert!((sigma - (3.75f64.powi(2) + 4.0 + 2.0).sqrt()).abs() < 1e-9);
        let measured = (squares / 2000.0).sqrt();
        assert!(
            (measured / sigma - 1.0).abs() < 0.2,
            "{measured} vs {sigma}"
        );
    }

    #[test]
    fn a_full_shadow_loses_the_fix_and_it_comes_back_after_recovery() {
        let params = GpsParams {
            baud: 9600,
            bias_tau_s: 10.0,
            ..one_hz()
        };
        let mut sim = GpsSim::new(params, 3, start()).unwrap();
        let mut daemon = Daemon::default();
        let mut bias = Vec::new();
        for i in 0..120u32 {
            let t = f64::from(i);
            let shadow = match i {
                20..=59 => Some(zone()),
                60..=79 => Some(Shadow {
                    depth: 0.5,
                    ..zone()
                }),
                _ => None,
            };
            let truth = driving(t);
            let epoch = sim.epoch(t, &truth, shadow.as_ref(), None);
            bias.push(sim.bias_m);
            let (fixes, _) = daemon.feed(&epoch.bytes, ns(t));
            let f = &fixes[0];
            let r = &epoch.fix;
            let lines = lines(&epoch.bytes);
            let lost = (25..64).contains(&i);
            assert_eq!(r.valid, !lost, "epoch {i}");
            if lost {
                assert_eq!(f.quality, Some(0));
                assert_eq!(f.rmc_valid, Some(false));
                assert_eq!(f.mode, 1);
                assert_eq!(f.lat_deg, None);
                assert_eq!(f.epe_h_m, None);
                assert!(lines[0].contains(",V,"));
                assert!(lines[1].starts_with("$GPGGA,") && lines[1].contains(".00,,,,,0,00,,"));
                assert!(lines[2].starts_with("$GPGSA,A,1,,"));
                assert!(lines.iter().any(|l| l.starts_with("$PGRME,,M,,M,,M*")));
                // The clock keeps running.
                assert_eq!(f.time_of_day_ms, Some(12 * 3_600_000 + i * 1000));
                continue;
            }
            assert_eq!(f.mode, 3, "epoch {i}");
            assert_eq!(f.quality, Some(1));
            assert_eq!(f.rmc_valid, Some(true));
            assert!((f.lat_deg.unwrap() - r.lat_deg).abs() <= LAT_LON_RES_DEG);
            match i {
                // Full depth, before the loss: the zone's own profile.
                20..=24 => {
                    assert_eq!(r.sats, 5);
                    assert!((r.hdop - 4.0).abs() < 1e-9);
                }
                // First fix back: 4 sats, 3x noise and HDOP (2.5 at half depth).
                64 => {
                    assert_eq!(f.sats_used, Some(4));
                    assert!((r.hdop - 7.5).abs() < 1e-9);
                    let noise = 3.0 * 3.75;
                    let sigma = (noise * noise + 4.0 + 2.0f64).sqrt();
                    assert!((r.sigma_axis_m - sigma).abs() < 1e-9);
                }
                // Relaxing: more satellites, less noise.
                65..=79 => {
                    assert!(r.sats >= 4 && r.sats <= 7);
                    assert!(r.hdop < 7.5 && r.hdop > 2.5);
                }
                80.. => {
                    assert_eq!(r.sats, 9);
                    assert!(r.hdop < 1.05);
                }
                _ => {
                    assert_eq!(r.sats, 9);
                    assert!((r.hdop - 1.0).abs() < 1e-9);
                }
            }
            if i == 79 {
                assert_eq!(r.sats, 7);
            }
        }
        // The bias never steps more than its exact discretisation allows (5 sigma), across the
        // loss and the reacquisition too.
        let phi = (-1.0f64 / 10.0).exp();
        let step_sigma = 2.0 * (1.0 - phi * phi).sqrt();
        for w in bias.windows(2) {
            for (now, before) in w[1].iter().zip(w[0]).take(2) {
                let innovation = now - phi * before;
                assert!(innovation.abs() < 5.0 * step_sigma, "{innovation}");
            }
        }
        assert!(daemon.errors.is_empty());
    }

    #[test]
    fn a_fix_lost_in_full_shadow_stays_lost_until_out_for_the_recovery_time() {
        let mut sim = GpsSim::new(one_hz(), 3, start()).unwrap();
        let valid: Vec<bool> = (0..40u32)
            .map(|i| {
                let shadow = match i {
                    // Full depth, a brief dip to 0.9 that does not last the recovery time,
                    // full again, then out at 30 straight to open sky.
                    5..=14 | 17..=29 => Some(zone()),
                    15..=16 => Some(Shadow {
                        depth: 0.9,
                        ..zone()
                    }),
                    _ => None,
                };
                let t = f64::from(i);
                sim.epoch(t, &driving(t), shadow.as_ref(), None).fix.valid
            })
            .collect();
        // Lost at 10 (5 s at full depth); the zone's recovery time of 4 s is remembered after
        // it is left: back at 34.
        let expected: Vec<bool> = (0..40).map(|i| !(10..34).contains(&i)).collect();
        assert_eq!(valid, expected);
    }

    #[test]
    fn an_over_confident_receiver_reports_a_share_of_the_error_it_makes() {
        let honest = Shadow {
            loss_after_s: None,
            ..zone()
        };
        let over = Shadow {
            reported_error_scale: 0.4,
            ..honest
        };
        let mut a = GpsSim::new(one_hz(), 8, start()).unwrap();
        let mut b = GpsSim::new(one_hz(), 8, start()).unwrap();
        let (mut da, mut db) = (Daemon::default(), Daemon::default());
        for (i, depth) in [0.0, 0.5, 1.0, 1.0, 0.0].into_iter().enumerate() {
            let t = i as f64;
            let truth = driving(t);
            let shadow = |z: &Shadow| (depth > 0.0).then_some(Shadow { depth, ..*z });
            let ea = a.epoch(t, &truth, shadow(&honest).as_ref(), None);
            let eb = b.epoch(t, &truth, shadow(&over).as_ref(), None);
            // The same position and true error: only what it says of them changes.
            assert_eq!(
                (ea.fix.lat_deg, ea.fix.lon_deg),
                (eb.fix.lat_deg, eb.fix.lon_deg)
            );
            assert_eq!(ea.fix.sigma_axis_m, eb.fix.sigma_axis_m);
            // 1 in open sky, 0.7 half way in, 0.4 at full depth.
            let scale = 1.0 - 0.6 * depth;
            assert!(
                (eb.fix.hpe_m - scale * ea.fix.hpe_m).abs() < 1e-9,
                "epoch {i}"
            );
            assert!(
                (eb.fix.hdop - scale * ea.fix.hdop).abs() < 1e-9,
                "epoch {i}"
            );
            let (fa, fb) = (
                &da.feed(&ea.bytes, ns(t)).0[0],
                &db.feed(&eb.bytes, ns(t)).0[0],
            );
            let (epe_a, epe_b) = (fa.epe_h_m.unwrap(), fb.epe_h_m.unwrap());
            // PGRME carries a tenth of a metre.
            assert!(
                (epe_b - scale * epe_a).abs() < 0.15,
                "epoch {i}: {epe_b} {epe_a}"
            );
            assert!((fb.hdop.unwrap() - eb.fix.hdop).abs() <= 0.05 + 1e-9);
        }
        // At full depth: HDOP 4.0 said as 1.6, the error of 6 m noise, 2 m bias and 4 m
        // multipath said as 40 % of its CEP50.
        let e = b.epoch(5.0, &driving(5.0), Some(&over), None);
        assert!((e.fix.hdop - 1.6).abs() < 1e-9);
        let sigma = (36.0f64 + 4.0 + 8.0).sqrt();
        assert!((e.fix.sigma_axis_m - sigma).abs() < 1e-9);
        assert!((e.fix.hpe_m - 0.4 * CEP50_PER_SIGMA * sigma).abs() < 1e-9);
        // The HDOP it writes stays a receiver's: never under 0.5.
        let tiny = Shadow {
            hdop: 1.0,
            reported_error_scale: 0.1,
            ..honest
        };
        assert_eq!(b.epoch(6.0, &driving(6.0), Some(&tiny), None).fix.hdop, 0.5);
        assert!(da.errors.is_empty() && db.errors.is_empty());
    }

    #[test]
    fn a_fixed_bias_moves_the_fix_by_the_depth_into_the_shadow() {
        let exact = GpsParams {
            sigma_m: 0.0,
            bias_sigma_m: 0.0,
            ..one_hz()
        };
        let mut sim = GpsSim::new(exact, 4, start()).unwrap();
        let mut daemon = Daemon::default();
        let shadow = Shadow {
            error_m: 0.0,
            multipath_bias_m: 0.0,
            bias_m: [3.0, -4.0],
            loss_after_s: None,
            ..zone()
        };
        for (i, depth) in [0.0, 0.5, 1.0, 0.25, 0.0].into_iter().enumerate() {
            let t = i as f64;
            let truth = driving(t);
            let here = Shadow { depth, ..shadow };
            let epoch = sim.epoch(t, &truth, (depth > 0.0).then_some(&here), None);
            let (fixes, _) = daemon.feed(&epoch.bytes, ns(t));
            let (e, n) = decoded_error(&fixes[0], &truth);
            // East and north in the zone's direction, every entry the same.
            assert!((e - 3.0 * depth).abs() < 0.15, "epoch {i}: {e}");
            assert!((n + 4.0 * depth).abs() < 0.15, "epoch {i}: {n}");
            assert_eq!(epoch.fix.error_east_m, 3.0 * depth);
            assert_eq!(epoch.fix.error_north_m, -4.0 * depth);
            // Honest: the offset counts in the error it states, spread over both axes.
            let sigma = 5.0 * depth / 2f64.sqrt();
            assert!((epoch.fix.sigma_axis_m - sigma).abs() < 1e-9, "epoch {i}");
            assert!((epoch.fix.hpe_m - CEP50_PER_SIGMA * sigma).abs() < 1e-9);
        }
        assert!(daemon.errors.is_empty());
    }

    #[test]
    fn a_structures_steel_deviates_the_compass_by_the_depth_into_its_shadow() {
        let params = GpsParams {
            heading_sigma_deg: 0.0,
            ..one_hz()
        };
        let mut sim = GpsSim::new(params, 9, start()).unwrap();
        let mut daemon = Daemon::default();
        let mut error_at = |t: f64, depth: f64| {
            let shadow = Shadow {
                depth,
                compass_deviation_deg: 12.0,
                loss_after_s: None,
                ..zone()
            };
            let truth = driving(t);
            let epoch = sim.epoch(t, &truth, (depth > 0.0).then_some(&shadow), None);
            let (fixes, _) = daemon.feed(&epoch.bytes, ns(t));
            geo::angle_diff_deg(fixes[0].heading_true_deg.unwrap(), truth.heading_deg)
        };
        assert!(error_at(0.0, 0.0).abs() < 0.1);
        // Half way in, half the deviation; at full depth all of it, the same way.
        let half = error_at(1.0, 0.5);
        assert!((half.abs() - 6.0).abs() < 0.1, "{half}");
        let full = error_at(2.0, 1.0);
        assert!((full - 2.0 * half).abs() < 0.1, "{full} {half}");
        assert!(error_at(3.0, 0.0).abs() < 0.1);
    }

    #[test]
    fn the_compass_decodes_to_true_heading_with_the_variation_applied() {
        let params = GpsParams {
            heading_sigma_deg: 1.0,
            variation_deg: -7.5,
            ..one_hz()
        };
        let mut sim = GpsSim::new(params, 9, start()).unwrap();
        let mut daemon = Daemon::default();
        let mut errors = Vec::new();
        for i in 0..1000 {
            let t = f64::from(i);
            let truth = driving(t);
            let epoch = sim.epoch(t, &truth, None, None);
            let line = *lines(&epoch.bytes).last().unwrap();
            assert!(
                line.starts_with("$HCHDG,") && line.contains(",,,7.5,W*"),
                "{line}"
            );
            let (fixes, _) = daemon.feed(&epoch.bytes, ns(t));
            let f = &fixes[0];
            let true_deg = f.heading_true_deg.unwrap();
            let mag_deg = f.heading_mag_deg.unwrap();
            assert_eq!(f.magvar_deg, Some(-7.5));
            assert!(geo::angle_diff_deg(true_deg, mag_deg - 7.5).abs() < 1e-9);
            let error = geo::angle_diff_deg(true_deg, truth.heading_deg);
            assert!(error.abs() < 5.0, "{error}");
            errors.push(error);
        }
        let r = rms(&errors);
        assert!((r - 1.0).abs() < 0.2, "{r}");
        assert!(daemon.errors.is_empty());
    }

    #[test]
    fn rmb_reports_the_leg_from_the_reported_position() {
        let exact = GpsParams {
            sigma_m: 0.0,
            bias_sigma_m: 0.0,
            ..one_hz()
        };
        let mut sim = GpsSim::new(exact, 2, start()).unwrap();
        let frame = EnuFrame::new(home());
        let at = |e: f64, n: f64| frame.to_geodetic(Enu { e, n, u: 0.0 });
        let wp1 = at(0.0, 0.0);
        let wp2 = at(0.0, 100.0);
        let leg1 = RmbDest {
            id: "WP1".into(),
            lat_deg: wp1.lat_deg,
            lon_deg: wp1.lon_deg,
            arrived: true,
        };
        let leg2 = RmbDest {
            id: "WP,2".into(),
            lat_deg: wp2.lat_deg,
            lon_deg: wp2.lon_deg,
            arrived: false,
        };
        let mut daemon = Daemon::default();
        let mut route = Vec::new();
        for (i, dest, robot) in [
            (0, &leg1, at(0.0, -5.0)),
            (1, &leg2, at(10.0, 40.0)),
            (2, &leg2, at(-10.0, 40.0)),
        ] {
            let t = f64::from(i);
            let truth = Truth {
                lat_deg: robot.lat_deg,
                lon_deg: robot.lon_deg,
                alt_m: 35.0,
                speed_mps: 1.0,
                course_deg: 0.0,
                heading_deg: 0.0,
            };
            let epoch = sim.epoch(t, &truth, None, Some(dest));
            route.push(daemon.feed(&epoch.bytes, ns(t)).0[0].route.unwrap());
        }
        // A GoTo: no origin, starts where the robot is, so on the track.
        assert_eq!(route[0].origin.as_str(), "");
        assert_eq!(route[0].destination.as_str(), "WP1");
        assert!(route[0].arrived && route[0].valid);
        assert!((route[0].range_m.unwrap() - 5.0).abs() < 1.0);
        assert!(route[0].bearing_true_deg.unwrap().abs() < 0.1);
        assert!((route[0].closing_mps.unwrap() - 1.0).abs() < 0.06);
        assert!(route[0].xte_m.unwrap().abs() < 1e-9);
        // The next leg runs from WP1; 10 m right of it the receiver says steer left.
        for (r, steer) in [(&route[1], b'L'), (&route[2], b'R')] {
            assert_eq!(r.origin.as_str(), "WP1");
            assert_eq!(r.destination.as_str(), "WP_2");
            assert!(!r.arrived);
            assert!((r.xte_m.unwrap() - 10.0).abs() < 1.0, "{r:?}");
            assert_eq!(r.steer, Some(steer));
            assert!((r.dest_lat_deg.unwrap() - wp2.lat_deg).abs() <= LAT_LON_RES_DEG);
            assert!((r.dest_lon_deg.unwrap() - wp2.lon_deg).abs() <= LAT_LON_RES_DEG);
            assert!((r.range_m.unwrap() - 10f64.hypot(60.0)).abs() < 1.0);
        }
        assert!(daemon.errors.is_empty());
    }

    fn run(seed: u64) -> Vec<u8> {
        let params = GpsParams {
            rate_hz: 5.0,
            baud: 38_400,
            ..one_hz()
        };
        let mut sim = GpsSim::new(params, seed, start()).unwrap();
        let dest = RmbDest {
            id: "WP1".into(),
            lat_deg: 48.857,
            lon_deg: 2.353,
            arrived: false,
        };
        let mut bytes = Vec::new();
        for i in 0..400u32 {
            let t = f64::from(i) * 0.2;
            let shadow = (100..300).contains(&i).then(zone);
            let epoch = sim.epoch(t, &driving(t), shadow.as_ref(), Some(&dest));
            bytes.extend_from_slice(&epoch.bytes);
        }
        bytes
    }

    #[test]
    fn the_same_seed_gives_the_same_bytes() {
        let a = run(42);
        assert_eq!(a, run(42));
        assert_ne!(a, run(43));
    }

    #[test]
    fn utc_runs_over_midnight() {
        let eve = UtcTime {
            year: 2026,
            month: 12,
            day: 31,
            seconds_of_day: 86_399.0,
        };
        let mut sim = GpsSim::new(one_hz(), 1, eve).unwrap();
        let mut daemon = Daemon::default();
        let mut utc = Vec::new();
        for i in 0..3 {
            let t = f64::from(i);
            let epoch = sim.epoch(t, &driving(t), None, None);
            utc.push(daemon.feed(&epoch.bytes, ns(t)).0[0].utc_ns.unwrap());
            let rmc = lines(&epoch.bytes)[0];
            let expected = [
                "$GPRMC,235959.00,",
                "$GPRMC,000000.00,",
                "$GPRMC,000001.00,",
            ];
            assert!(rmc.starts_with(expected[i as usize]), "{rmc}");
            assert!(
                rmc.contains(if i == 0 { ",311226," } else { ",010127," }),
                "{rmc}"
            );
        }
        // 2027-01-01T00:00:00Z.
        assert_eq!(utc[1], 1_798_761_600 * 1_000_000_000);
        assert_eq!(utc[2] - utc[1], 1_000_000_000);
        assert_eq!(utc[1] - utc[0], 1_000_000_000);
    }

    #[test]
    fn fields_are_formatted_as_receivers_do() {
        let mut s = String::new();
        push_lat_lon(&mut s, 48.999_999_999, -2.5);
        assert_eq!(s, "4900.0000,N,00230.0000,W");
        s.clear();
        push_lat_lon(&mut s, -33.856_78, 151.215_3);
        assert_eq!(s, "3351.4068,S,15112.9180,E");
        assert_eq!(deg1(359.97), "0.0");
        assert_eq!(deg1(-0.04), "0.0");
        assert_eq!(deg1(12.34), "12.3");
        s.clear();
        push_east_west(&mut s, -1.25);
        assert_eq!(s, "1.2,W");
        assert_eq!(sanitize_id("A,B*C$D\r"), "A_B_C_D_");
    }

    #[test]
    fn impossible_parameters_are_rejected_by_name() {
        let bad = |p: GpsParams| GpsSim::new(p, 0, start()).unwrap_err().key;
        let ok = etrex();
        assert_eq!(bad(GpsParams { rate_hz: 0.0, ..ok }), "rate_hz");
        assert_eq!(bad(GpsParams { baud: 0, ..ok }), "baud");
        assert_eq!(
            bad(GpsParams {
                bias_tau_s: 0.0,
                ..ok
            }),
            "bias_tau_s"
        );
        assert_eq!(bad(GpsParams { sats: 3, ..ok }), "sats");
        assert_eq!(
            bad(GpsParams {
                sigma_m: f64::NAN,
                ..ok
            }),
            "sigma_m"
        );
        let feb30 = UtcTime {
            month: 2,
            day: 30,
            ..start()
        };
        assert_eq!(GpsSim::new(ok, 0, feb30).unwrap_err().key, "utc_start.day");
    }
}
