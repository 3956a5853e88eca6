//! Fusion: one position from GPS, laser-visual planes, wheel odometry and a motion model
//! ([`filter`]), in a local ENU frame around a datum, with a structure map ([`map`]) that
//! turns plane observations into position and attitude, and the choice of what the position
//! rests on (`position_source`), published on topic `position`.
//!
//! - **GPS.** A usable fix (per the quality gate) corrects the position through the
//!   receiver's slowly varying offset: its covariance (GST σ, else PGRME, else HDOP × UERE,
//!   see `gps::wire`) is split into a white part and a Gauss-Markov part
//!   (`gps_correlated_fraction`, `gps_bias_tau_s`), so that a run of fixes never claims the
//!   receiver's bias averaged away. The fix is for the moment of its epoch, taken as the
//!   arrival of the epoch's first sentence: at 4800 baud an epoch's last byte comes up to a
//!   second after it, which at walking speed is a metre.
//! - **Return of GPS.** After `gps_gap_s` without a GPS fix taken, fixes are taken back only
//!   when `gps_return_fixes` usable fixes in a row agree with each other; the offset between
//!   them and the estimate is then blended out linearly over `gps_blend_s` (PX4's pattern of
//!   fusing relative to a bias), never jumped. A single wild fix on reacquisition is refused.
//! - **Compass.** A heading (HDT, or HDG made true) reads the heading plus the compass's
//!   deviation, a state that near a mapped surface (`compass_structure_range_m`) may wander by
//!   `compass_structure_sigma_deg` over `compass_structure_length_m` of travel (a structure's
//!   steel turns a magnetic compass) and in the open fades back to none: there the planes of
//!   the structure hold the heading, and the covariance owns what they cannot. A surface may
//!   set its own range (`magnetic_range_m`; 0 for one without steel). Every compass heading
//!   is also tested against the heading the turn rates carry ([`CompassCheck`]): while the
//!   mean of its innovations over `compass_check_s` departs by more than
//!   `compass_check_sigma` of what the filter and the compass's averaged noise explain, it
//!   is refused, so a compass bent further than the deviation's prior neither turns the
//!   heading nor gets the faces that would put it right refused.
//! - **Gyro.** An `imu` sample's yaw rate measures the turn rate plus the gyro's bias, a
//!   random-walk state learnt wherever the heading is measured (GPS course, compass, faces);
//!   it holds the heading between faces far tighter than the wheels' slip does, and so makes
//!   the compass check sharp.
//! - **Planes.** A plane observation (body frame) is matched to a map surface by the
//!   Mahalanobis distance of its innovation and by where its spots fall (inside the surface's
//!   outline, with a margin for the pose's uncertainty); coplanar surfaces are one answer, two
//!   different planes that both fit are an ambiguity and refused. It corrects the position
//!   along the surface's normal and the attitude the normal constrains; every other direction
//!   keeps growing its covariance. An observation of no known surface, made while the pose is
//!   good, registers a new surface in the world frame ("daisy-chained"). Planes are taken
//!   while GPS is good too: along their normals they hold the position, and the fixes'
//!   departure from it goes into the receiver's offset, so the robot enters a shadow with
//!   that direction's offset already known.
//! - **Output.** The published horizontal position follows the filter's motion and
//!   converges on its corrections ([`Output`]): one within `output_step_m` at once, a larger
//!   one fed in over `output_smoothing_s` at no more than `output_rate_mps`; what is still to
//!   come is in the published covariance.
//! - **Source.** `gps` while the gate passes the receiver and its fixes are taken;
//!   `laser_visual` while a plane whose surface holds the horizontal position (a normal at
//!   least 20° from vertical) was taken in the last 0.5 s; `dead_reckoning` for up to
//!   `dead_reckoning_max_s` after the last GPS fix or plane while the horizontal σ stays under
//!   `dead_reckoning_max_sigma_m`, and without odometry or a gyro in the last second only for
//!   `dead_reckoning_unaided_s`; `none` otherwise (guidance stops). Every change is logged
//!   and counted.
//!
//! Pure: no I/O, no clock; time comes from the inputs' `mono_ns`, so a record replays to the
//! same positions.

pub mod config;
pub mod filter;
pub mod map;

use nalgebra::{SMatrix, SVector, Vector3};
use umbra_msg::{
    covariance_type, fix_mode, position_source as source, reason, GpsFix, Header, Position,
    UTC_UNKNOWN,
};

use crate::geo::{Enu, EnuFrame, Geodetic};
use crate::laser::PlaneEvent;
use config::FusionSection;
use filter::{Filter, Noise, State, Update, BE, BN, D, E, G, H, NO, PITCH, ROLL, S, U, V, W};
use map::{Map, Surface};

/// A plane taken this recently makes the source `laser_visual`, ns.
pub const LASER_WINDOW_NS: u64 = 500_000_000;
/// A fix taken this recently (and the gate passing) keeps the source `gps`, ns.
const GPS_FRESH_NS: u64 = 2_500_000_000;
/// A plane observation registers a surface only this soon after the last GPS fix taken, ns.
const REGISTER_AFTER_GPS_NS: u64 = 5_000_000_000;
/// Smallest horizontal 1σ a fix is believed to, m: never zero.
const MIN_GPS_SIGMA_M: f64 = 0.3;
/// A second surface that fits a plane observation is an ambiguity unless the best one is at
/// least this many times likelier.
const AMBIGUITY_RATIO: f64 = 100.0;
/// Floors of a plane's reported uncertainty: along the normal, m, and of its direction, rad.
const MIN_PLANE_SIGMA_M: f64 = 0.005;
const MIN_PLANE_SIGMA_RAD: f64 = 0.005;

pub mod follow;

pub use crate::contract::{ImuInput, OdometryInput};

/// The track width odometry's noise is reckoned over when the sample does not give one, m.
const DEFAULT_TRACK_WIDTH_M: f64 = 0.5;
/// The longest odometry interval that counts as one: after a longer gap the sample's rates
/// cover an unknown stretch, s.
const MAX_ODOMETRY_INTERVAL_S: f64 = 0.5;
/// The time constant of the wheels' speed at which their scale's effect is linearised, s.
const ROLLING_SPEED_TAU_S: f64 = 1.0;
/// A camera's planes this close in time are compared frame to frame, s.
const PLANE_CONTINUITY_S: f64 = 0.5;
/// Normals within this angle, frame to frame, are one surface's or a parallel one's, degrees
/// (single-frame normals at 7 m scatter by several degrees).
const PLANE_CONTINUITY_DEG: f64 = 20.0;
/// A camera's spots this far off its last frame's plane (moved with the robot) have stepped
/// onto another surface, m.
const PLANE_STEP_M: f64 = 0.2;
/// A plane constrains the horizontal position when its surface's normal leans at least this
/// far from the vertical (the sine of 20°): a deck's underside gives height and attitude only.
const HORIZONTAL_NORMAL_MIN: f64 = 0.342;
/// The planes of this last while count for `constrained_axes`, ns.
const CONSTRAINED_WINDOW_NS: u64 = 1_000_000_000;
/// Two horizontal directions are constrained when the planes' horizontal normals spread so
/// far that the smaller eigenvalue of the sum of their outer products reaches this (the sine
/// squared of 20°, for two faces at that angle).
const SECOND_AXIS_MIN: f64 = 0.117;
/// A correction being smoothed in is fed in until this little of it is left, m.
const SMOOTHED_OUT_M: f64 = 0.01;
/// Without odometry or a gyro sample this recent the motion model alone carries the
/// position, ns.
const ODOMETRY_FRESH_NS: u64 = 1_000_000_000;
/// The most compass innovations the check keeps (its window at 50 Hz for 10 s).
const COMPASS_CHECK_MAX: usize = 512;

/// Counters for the status line and the position samples.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Planes taken.
    pub planes_matched: u32,
    /// Planes refused (no surface, ambiguous, gated).
    pub planes_rejected: u32,
    /// Of those, ambiguous.
    pub planes_ambiguous: u32,
    /// GPS fixes refused by the gate or by the return check.
    pub gps_rejected: u32,
    /// Compass headings refused: by the gate, or while they depart from the turn rates.
    pub compass_rejected: u32,
    /// Source changes.
    pub transitions: u32,
}

/// An offset being blended out after GPS returned.
#[derive(Debug, Clone, Copy)]
struct Blend {
    offset: [f64; 2],
    start_ns: u64,
    length_ns: u64,
}

impl Blend {
    fn at(&self, now_ns: u64) -> [f64; 2] {
        if self.length_ns == 0 {
            return [0.0; 2];
        }
        let k = 1.0 - now_ns.saturating_sub(self.start_ns) as f64 / self.length_ns as f64;
        let k = k.clamp(0.0, 1.0);
        [self.offset[0] * k, self.offset[1] * k]
    }
}

/// The published horizontal position, kept apart from the filter's (PX4's output predictor):
/// it moves with the filter's motion, and converges on the filter's position where an update
/// moved that. A correction within `output_step_m` is published at once; a larger one is fed
/// in exponentially (`output_smoothing_s`) at no more than `output_rate_mps`, so no sample
/// steps, whatever the source and whatever corrected it.
#[derive(Debug, Clone, Copy)]
struct Output {
    /// East and north, m.
    en: [f64; 2],
    /// The time it is for, ns.
    at_ns: u64,
    /// How far it was off the filter's position then, m (0: converged).
    left_m: f64,
}

impl Output {
    /// The published position at `now_ns` with the filter at `x`: this one moved by the
    /// filter's motion since `at_ns`, then a share of its offset from the filter fed in.
    fn follow(&self, now_ns: u64, x: &State, config: &FusionSection) -> Output {
        let dt = now_ns.saturating_sub(self.at_ns) as f64 / 1e9;
        let heading = x[H] - x[W] * dt / 2.0;
        let moved = [
            self.en[0] + x[V] * heading.sin() * dt,
            self.en[1] + x[V] * heading.cos() * dt,
        ];
        let offset = [moved[0] - x[E], moved[1] - x[NO]];
        let size = offset[0].hypot(offset[1]);
        let tau = config.output_smoothing_s;
        // Converged, a small correction is taken at once; once smoothing, everything is fed
        // in down to the last centimetre (a larger last step would be a step of its own).
        let at_once = self.left_m == 0.0 && size <= config.output_step_m;
        let left = if at_once || tau <= 0.0 || !size.is_finite() {
            0.0
        } else {
            let fed = (size * (1.0 - (-dt / tau).exp())).min(config.output_rate_mps * dt);
            let left = size - fed;
            if left <= SMOOTHED_OUT_M {
                0.0
            } else {
                left
            }
        };
        let k = if size > 0.0 { left / size } else { 0.0 };
        Output {
            en: [x[E] + offset[0] * k, x[NO] + offset[1] * k],
            at_ns: now_ns,
            left_m: left,
        }
    }
}

/// The compass tested against the heading the turn rates carry. Each compass heading's
/// innovation is the compass's departure from the filter's heading, which between absolute
/// measurements moves only with the measured turn rate (a gyro's, else the wheels'). A
/// structure's steel turns the compass by degrees over metres: its innovations then keep
/// one sign, and their mean over the window leaves what the heading's uncertainty and the
/// compass's averaged noise explain. While it does, the compass is refused, and the heading
/// rests on the rates and the surfaces; it is taken again once it agrees (it has come back,
/// or the heading's uncertainty has grown to cover it).
#[derive(Debug, Default)]
struct CompassCheck {
    /// The recent headings' times (s), innovations (rad) and the filter's share of their
    /// variance (rad²).
    recent: std::collections::VecDeque<(f64, f64, f64)>,
    /// Refused at the last heading: a change is logged.
    departed: bool,
}

impl CompassCheck {
    /// Adds a compass heading's `innovation` at `t_s`, `filter_var` the variance the filter
    /// gives it beside the compass's own `compass_var`; whether the compass agrees with the
    /// turn rates over the last `compass_check_s`.
    fn agrees(
        &mut self,
        t_s: f64,
        innovation: f64,
        filter_var: f64,
        compass_var: f64,
        config: &FusionSection,
    ) -> bool {
        if !(innovation.is_finite() && filter_var.is_finite()) {
            return false;
        }
        while self
            .recent
            .front()
            .is_some_and(|&(t, _, _)| t_s - t > config.compass_check_s)
            || self.recent.len() >= COMPASS_CHECK_MAX
        {
            self.recent.pop_front();
        }
        self.recent
            .push_back((t_s, innovation, filter_var.max(0.0)));
        let n = self.recent.len() as f64;
        let mean = self.recent.iter().map(|r| r.1).sum::<f64>() / n;
        // The filter's uncertainty is common to the window's headings and does not average
        // out; the compass's own noise does.
        let filter_var = self.recent.iter().map(|r| r.2).sum::<f64>() / n;
        let sigma = (filter_var + compass_var / n).sqrt();
        mean.abs() <= config.compass_check_sigma * sigma
    }
}

/// The fusion state.
#[derive(Debug)]
pub struct Fusion {
    config: FusionSection,
    declination_deg: Option<f64>,
    frame: Option<EnuFrame>,
    map: Map,
    filter: Option<Filter>,
    /// The time base: CLOCK_MONOTONIC of the first input, ns.
    origin_ns: Option<u64>,
    /// UTC minus CLOCK_MONOTONIC, from the last fix with a UTC time, ns.
    utc_offset_ns: Option<i64>,
    gps_usable: bool,
    last_gps_ns: Option<u64>,
    /// The last plane taken, of any surface.
    last_plane_ns: Option<u64>,
    /// The last plane taken that constrains the horizontal position.
    last_horizontal_plane_ns: Option<u64>,
    /// The last fix the strict gate refused that was taken with its stated error.
    last_degraded_ns: Option<u64>,
    /// The horizontal normals of the planes taken in the last second, with their times.
    recent_normals: std::collections::VecDeque<(u64, [f64; 2])>,
    last_odometry_ns: Option<u64>,
    last_imu_ns: Option<u64>,
    /// The compass's recent innovations against the turn rates' heading.
    compass_check: CompassCheck,
    /// The wheels' speed over about the last [`ROLLING_SPEED_TAU_S`], m/s: where their scale's
    /// effect is linearised.
    rolling_speed_mps: Option<f64>,
    /// Each camera's last plane, by camera id.
    last_planes: std::collections::BTreeMap<u32, LastPlane>,
    /// Innovations of the usable fixes since GPS went away, while they are checked.
    returning: Vec<[f64; 2]>,
    blend: Option<Blend>,
    output: Option<Output>,
    source: u8,
    counters: Counters,
    last_publish_ns: Option<u64>,
}

impl Fusion {
    /// Fusion as configured; `declination_deg` turns a magnetic-only compass heading true.
    pub fn new(config: &FusionSection, declination_deg: Option<f64>) -> Self {
        let mut fusion = Self {
            config: config.clone(),
            declination_deg,
            frame: None,
            map: Map::default(),
            filter: None,
            origin_ns: None,
            utc_offset_ns: None,
            gps_usable: false,
            last_gps_ns: None,
            last_plane_ns: None,
            last_horizontal_plane_ns: None,
            last_degraded_ns: None,
            recent_normals: std::collections::VecDeque::new(),
            last_odometry_ns: None,
            last_imu_ns: None,
            compass_check: CompassCheck::default(),
            rolling_speed_mps: None,
            last_planes: std::collections::BTreeMap::new(),
            returning: Vec::new(),
            blend: None,
            output: None,
            source: source::NONE,
            counters: Counters::default(),
            last_publish_ns: None,
        };
        if let Some(d) = config.datum {
            fusion.set_frame(Geodetic {
                lat_deg: d.lat,
                lon_deg: d.lon,
                h_m: d.alt_m,
            });
        }
        fusion
    }

    fn set_frame(&mut self, datum: Geodetic) {
        let frame = EnuFrame::new(datum);
        for (i, entry) in self.config.surface.iter().enumerate() {
            match Surface::configured(entry, &frame) {
                Ok(s) => self.map.surfaces.push(s),
                // Validation checked the ENU polygons; geodetic corners are checked here.
                Err(e) => tracing::error!(
                    surface = i,
                    name = %entry.name,
                    error = %e,
                    "[fusion] surface left out of the map"
                ),
            }
        }
        tracing::info!(
            lat = datum.lat_deg,
            lon = datum.lon_deg,
            surfaces = self.map.surfaces.len(),
            "fusion: local frame set"
        );
        self.frame = Some(frame);
    }

    /// The surfaces in the map (configured and registered).
    pub fn map(&self) -> &Map {
        &self.map
    }

    /// The counters so far.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// The current source, a [`source`] code.
    pub fn source(&self) -> u8 {
        self.source
    }

    fn t_s(&mut self, mono_ns: u64) -> f64 {
        let origin = *self.origin_ns.get_or_insert(mono_ns);
        (mono_ns as f64 - origin as f64) / 1e9
    }

    fn noise(&self) -> Noise {
        Noise {
            accel: self.config.accel_sigma_mps2,
            yaw_accel: self.config.yaw_accel_sigma_dps2.to_radians(),
            bias_tau_s: self.config.gps_bias_tau_s,
            deviation_length_m: self.config.compass_structure_length_m,
            gyro_bias_walk: self.config.gyro_bias_walk_dps.to_radians(),
        }
    }

    /// The first sample, at the daemon's start: nothing known yet.
    pub fn start(&mut self, mono_ns: u64) -> Position {
        self.publish(mono_ns)
    }

    /// A `gps` sample was published; `epoch_start_ns` is the arrival of its epoch's first
    /// sentence (0: not known). The position it gives.
    pub fn gps(&mut self, fix: &GpsFix, epoch_start_ns: u64) -> Position {
        let now_ns = fix.header.mono_ns;
        // A stale republication says nothing new but that the receiver is silent.
        if fix.unusable_reason == reason::STALE {
            self.gps_usable = false;
            return self.publish(now_ns);
        }
        self.gps_usable = fix.usable == 1;
        if fix.header.utc_ns != UTC_UNKNOWN {
            self.utc_offset_ns = Some(fix.header.utc_ns - now_ns as i64);
        }
        // The moment the fix is for: its epoch's first sentence, when known.
        let epoch_ns = if epoch_start_ns > 0 && epoch_start_ns <= now_ns {
            epoch_start_ns
        } else {
            now_ns
        };
        let t_meas = self.t_s(epoch_ns);
        let has_position = fix.lat_deg.is_finite() && fix.lon_deg.is_finite();
        // Once the position is lost, a fix the strict gate refuses is still taken with the
        // error the receiver states for it: better than standing still for ever.
        let degraded = !self.gps_usable
            && has_position
            && self.filter.is_some()
            && matches!(self.source, source::NONE | source::GPS_DEGRADED)
            && degraded_but_stated(fix);
        if !((self.gps_usable || degraded) && has_position) {
            // A compass works without satellites: its heading is taken all the same.
            if let Some(f) = &mut self.filter {
                predict(&self.map, &self.config, f, t_meas);
            }
            self.heading_and_velocity(fix, t_meas, false);
            return self.publish(now_ns);
        }
        // Without a height above the ellipsoid the fix is placed at the datum's (or its own
        // MSL height, before there is a datum): only its horizontal position counts then.
        let alt = if fix.alt_hae_m.is_finite() {
            fix.alt_hae_m
        } else {
            self.frame.as_ref().map_or(
                if fix.alt_msl_m.is_finite() {
                    fix.alt_msl_m
                } else {
                    0.0
                },
                |f| f.origin().h_m,
            )
        };
        let here = Geodetic {
            lat_deg: fix.lat_deg,
            lon_deg: fix.lon_deg,
            h_m: alt,
        };
        if self.frame.is_none() {
            self.set_frame(here);
        }
        let frame = self.frame.as_ref().expect("set above");
        let enu = frame.to_enu(&here);
        let cov = &fix.position_covariance_m2;
        let var_h = if cov[0].is_finite() && cov[4].is_finite() {
            (cov[0] + cov[4]) / 2.0
        } else {
            // No figure from the receiver: the gate passed it, so assume its worst.
            25.0
        }
        .max(MIN_GPS_SIGMA_M.powi(2));
        let var_u = if cov[8].is_finite() {
            cov[8]
        } else {
            4.0 * var_h
        }
        .max(0.25);
        let rho = self.config.gps_correlated_fraction;
        let gate = self.config.gate_sigma;
        let Some(filter) = &mut self.filter else {
            let filter = Filter::new(
                t_meas,
                [
                    enu.e,
                    enu.n,
                    if fix.alt_hae_m.is_finite() {
                        enu.u
                    } else {
                        0.0
                    },
                ],
                var_h,
                var_u,
                self.noise(),
                rho * var_h,
                self.config.gyro_bias_sigma_dps.to_radians().powi(2),
            );
            self.filter = Some(filter);
            self.last_gps_ns = Some(epoch_ns);
            self.heading_and_velocity(fix, t_meas, true);
            return self.publish(now_ns);
        };
        filter.bias_var = rho * var_h;
        predict(&self.map, &self.config, filter, t_meas);
        let lag = (filter.t_s - t_meas).max(0.0);
        let blend = self.blend.map_or([0.0; 2], |b| b.at(epoch_ns));
        let z = SVector::<f64, 2>::new(enu.e - blend[0], enu.n - blend[1]);
        let r = SMatrix::<f64, 2, 2>::identity() * ((1.0 - rho) * var_h);
        let model = move |x: &State| {
            let p = back(x, lag);
            SVector::<f64, 2>::new(p[0] + x[BE], p[1] + x[BN])
        };
        if degraded {
            match filter.update(&z, &r, &[], gate, false, model) {
                Update::Taken(_) => self.last_degraded_ns = Some(epoch_ns),
                Update::Gated(d) => {
                    self.counters.gps_rejected += 1;
                    tracing::debug!(distance = d, "fusion: degraded fix refused by the gate");
                }
                Update::Degenerate => {}
            }
            self.heading_and_velocity(fix, t_meas, false);
            return self.publish(now_ns);
        }
        let gap = self
            .last_gps_ns
            .is_none_or(|t| epoch_ns.saturating_sub(t) > secs_ns(self.config.gps_gap_s));
        let taken = if gap {
            // GPS returns: take it back once enough fixes agree, and blend out the offset.
            let predicted = model(&filter.x);
            self.returning
                .push([z[0] - predicted[0], z[1] - predicted[1]]);
            let need = self.config.gps_return_fixes as usize;
            if self.returning.len() > need {
                self.returning.remove(0);
            }
            let agree = self.returning.len() == need && {
                let n = need as f64;
                let mean = self
                    .returning
                    .iter()
                    .fold([0.0; 2], |a, d| [a[0] + d[0] / n, a[1] + d[1] / n]);
                let white = ((1.0 - rho) * var_h).sqrt();
                // Consecutive fixes share the receiver's slow error: they agree to within
                // the white part (and what the robot's motion model may have missed).
                self.returning
                    .iter()
                    .all(|d| (d[0] - mean[0]).hypot(d[1] - mean[1]) <= 3.0 * white + 0.3)
            };
            if agree {
                let d = *self.returning.last().expect("need >= 1");
                self.returning.clear();
                let length_ns = secs_ns(self.config.gps_blend_s);
                self.blend = Some(Blend {
                    offset: [blend[0] + d[0], blend[1] + d[1]],
                    start_ns: epoch_ns,
                    length_ns,
                });
                let offset = self.blend.expect("set").offset;
                tracing::info!(
                    offset_east_m = offset[0],
                    offset_north_m = offset[1],
                    blend_s = self.config.gps_blend_s,
                    "fusion: GPS taken back; its offset from the estimate is blended out"
                );
                let z = SVector::<f64, 2>::new(enu.e - offset[0], enu.n - offset[1]);
                let update = filter.update(&z, &r, &[], gate, true, model);
                matches!(update, Update::Taken(_))
            } else {
                self.counters.gps_rejected += u32::from(self.returning.len() == need);
                false
            }
        } else {
            match filter.update(&z, &r, &[], gate, false, model) {
                Update::Taken(_) => true,
                Update::Gated(d) => {
                    self.counters.gps_rejected += 1;
                    tracing::debug!(distance = d, "fusion: GPS fix refused by the gate");
                    false
                }
                Update::Degenerate => false,
            }
        };
        if taken {
            self.last_gps_ns = Some(epoch_ns);
            // The surfaces a camera was kept off (it had stepped off them onto something
            // else) were kept off because a loose pose let the gate pass anything near them;
            // with a fix taken the pose is the receiver's, and the gate judges again. Kept,
            // one false step (a turn the motion model had wrong) kept a wall off for as long
            // as the camera went on seeing it.
            for last in self.last_planes.values_mut() {
                last.excluded.clear();
            }
            if fix.alt_hae_m.is_finite() {
                let z = SVector::<f64, 1>::new(enu.u);
                let r = SMatrix::<f64, 1, 1>::new(var_u);
                filter.update(&z, &r, &[], gate, false, |x: &State| {
                    SVector::<f64, 1>::new(x[U])
                });
            }
            self.heading_and_velocity(fix, t_meas, true);
        } else {
            self.heading_and_velocity(fix, t_meas, false);
        }
        self.publish(now_ns)
    }

    /// The compass heading of a fix for `t_meas`, and with `velocity` its course and speed.
    fn heading_and_velocity(&mut self, fix: &GpsFix, t_meas: f64, velocity: bool) {
        let (gate, compass_var, vel_var, cog_min) = (
            self.config.gate_sigma,
            self.config.compass_sigma_deg.to_radians().powi(2),
            self.config.gps_velocity_sigma_mps.powi(2),
            self.config.cog_min_speed_mps,
        );
        let declination = self.declination_deg;
        let Some(filter) = &mut self.filter else {
            return;
        };
        let lag = (filter.t_s - t_meas).max(0.0);
        let compass = if fix.heading_true_deg.is_finite() {
            Some(fix.heading_true_deg)
        } else {
            declination
                .filter(|_| fix.heading_mag_deg.is_finite())
                .map(|d| fix.heading_mag_deg + d)
        };
        if let Some(deg) = compass {
            let z = SVector::<f64, 1>::new(filter::wrap_pi(deg.to_radians()));
            let r = SMatrix::<f64, 1, 1>::new(compass_var);
            let model = move |x: &State| SVector::<f64, 1>::new(x[H] + x[D] - x[W] * lag);
            // The first heading is taken whatever the prior says.
            let first = filter.p[(H, H)] > 1.0;
            let (innovation, s) = filter.innovation(&z, &r, &[0], model);
            let agrees = first
                || self.compass_check.agrees(
                    t_meas,
                    innovation[0],
                    s[(0, 0)] - compass_var,
                    compass_var,
                    &self.config,
                );
            let taken = agrees
                && matches!(
                    filter.update(&z, &r, &[0], gate, first, model),
                    Update::Taken(_)
                );
            if !taken {
                self.counters.compass_rejected += 1;
            }
            if agrees == self.compass_check.departed {
                self.compass_check.departed = !agrees;
                tracing::info!(
                    departed = !agrees,
                    innovation_deg = innovation[0].to_degrees(),
                    "fusion: the compass {} the turn rates",
                    if agrees {
                        "agrees again with"
                    } else {
                        "departs from"
                    }
                );
            }
        }
        if velocity
            && fix.speed_mps.is_finite()
            && fix.track_deg.is_finite()
            && fix.speed_mps >= cog_min
        {
            let (sin, cos) = fix.track_deg.to_radians().sin_cos();
            let z = SVector::<f64, 2>::new(fix.speed_mps * sin, fix.speed_mps * cos);
            let r = SMatrix::<f64, 2, 2>::identity() * vel_var;
            let first = filter.p[(H, H)] > 1.0;
            filter.update(&z, &r, &[], gate, first, |x: &State| {
                let (s, c) = x[H].sin_cos();
                SVector::<f64, 2>::new(x[V] * s, x[V] * c)
            });
        }
    }

    /// An odometry sample arrived. The position it gives (none before the first fix).
    pub fn odometry(&mut self, o: &OdometryInput) -> Option<Position> {
        if !(o.speed_mps.is_finite() && o.yaw_rate_dps.is_finite()) {
            return None;
        }
        let t = self.t_s(o.mono_ns);
        let (gate, floor, frac, yaw_floor, slip) = (
            self.config.gate_sigma,
            self.config.odometry_speed_floor_mps,
            self.config.odometry_speed_fraction,
            self.config.odometry_yaw_rate_sigma_dps.to_radians(),
            self.config.odometry_slip_sigma,
        );
        // The sample's interval: its rates are the wheels' travel over it.
        let interval = self
            .last_odometry_ns
            .map(|last| o.mono_ns.saturating_sub(last) as f64 / 1e9)
            .filter(|&dt| dt > 0.0 && dt <= MAX_ODOMETRY_INTERVAL_S);
        self.filter.as_ref()?;
        self.last_odometry_ns = Some(o.mono_ns);
        let filter = self.filter.as_mut()?;
        predict(&self.map, &self.config, filter, t);
        let Some(dt) = interval else {
            return Some(self.publish_at_or_after(o.mono_ns));
        };
        let track = if o.track_width_m.is_finite() && o.track_width_m > 0.0 {
            o.track_width_m
        } else {
            DEFAULT_TRACK_WIDTH_M
        };
        // Each wheel slips by slip·√(rolled) over the interval: the mean speed's share and
        // the wheels' difference over the track.
        // (At the speed the filter expects them to read: a noise taken from the reading
        // itself would weigh the slower readings more, and the speed would come out low.)
        let expected = ((1.0 + filter.x[S]) * filter.x[V]).abs();
        let wheel = slip * (expected * dt).sqrt();
        let speed_sigma = (wheel / std::f64::consts::SQRT_2 / dt).hypot(floor + frac * expected);
        let yaw_sigma = (std::f64::consts::SQRT_2 * wheel / track / dt).hypot(yaw_floor);
        let z = SVector::<f64, 2>::new(o.speed_mps, o.yaw_rate_dps.to_radians());
        let r = SMatrix::<f64, 2, 2>::from_diagonal(&SVector::from([
            speed_sigma.powi(2),
            yaw_sigma.powi(2),
        ]));
        // The wheels are the motion's own measurement: never gated (a robot that starts to
        // turn does so faster than any motion model expects, and refusing that would leave
        // the filter turning the wrong way), their slip is in their noise. They measure
        // their scale times the speed, never the two apart: their scale is learnt from GPS
        // alone (through its correlation with the speed), or the slip's noise would walk
        // both along their product, the speed several per cent off within minutes.
        //
        // Their scale's effect is linearised at their speed of the last second, not at the
        // filter's speed now: that one moves with each sample's slip, and a gain that follows
        // the noise of the innovation it multiplies pushes the position one way (ahead,
        // several per cent of the distance, when the scale and position are correlated).
        let s0 = filter.x[S];
        let rolling = *self.rolling_speed_mps.get_or_insert(o.speed_mps);
        filter.update_holding(&z, &r, &[], gate, true, &[S], move |x: &State| {
            // (1 + S)·V where the filter is now, with ∂/∂S at the rolling speed.
            SVector::<f64, 2>::new((1.0 + s0) * x[V] + (x[S] - s0) * rolling, x[W])
        });
        let k = (dt / ROLLING_SPEED_TAU_S).min(1.0);
        self.rolling_speed_mps = Some(rolling + k * (o.speed_mps - rolling));
        Some(self.publish_at_or_after(o.mono_ns))
    }

    /// An inertial sample arrived: its yaw rate measures the turn rate, through the gyro's
    /// bias (a state, learnt wherever the heading is measured). The position it gives (none
    /// before the first fix). The rate about the body's z is taken as the heading's: on a
    /// slope of 10° that is 1.5% of the rate.
    pub fn imu(&mut self, i: &ImuInput) -> Option<Position> {
        let rate = i.rate_dps[2];
        if !rate.is_finite() {
            return None;
        }
        let t = self.t_s(i.mono_ns);
        let (gate, var) = (
            self.config.gate_sigma,
            self.config.gyro_noise_dps.to_radians().powi(2),
        );
        let filter = self.filter.as_mut()?;
        self.last_imu_ns = Some(i.mono_ns);
        predict(&self.map, &self.config, filter, t);
        // Anticlockwise about up, the filter's turn rate clockwise. Never gated, as the
        // wheels are not: the motion's own measurement.
        let z = SVector::<f64, 1>::new(-rate.to_radians());
        let r = SMatrix::<f64, 1, 1>::new(var);
        filter.update(&z, &r, &[], gate, true, |x: &State| {
            SVector::<f64, 1>::new(x[W] + x[G])
        });
        Some(self.publish_at_or_after(i.mono_ns))
    }

    /// A camera frame was processed. The position it gives (none before the first fix or for
    /// a frame without a plane).
    pub fn plane(&mut self, event: &PlaneEvent) -> Option<Position> {
        let solution = event.result.as_ref().ok()?;
        let n_b = Vector3::from(event.body_normal);
        let d_b = event.body_perpendicular_mm / 1000.0;
        if !(n_b.iter().all(|v| v.is_finite()) && d_b.is_finite()) {
            return None;
        }
        let spots_b = Vector3::from(event.body_spots_mm) / 1000.0;
        let t = self.t_s(event.frame_mono_ns);
        let gate = self.config.gate_sigma;
        let filter = self.filter.as_mut()?;
        predict(&self.map, &self.config, filter, t);
        let lag = (filter.t_s - t).max(0.0);
        let n_b = n_b.normalize();
        // Where on the plane the spots are, body frame: the plane is known best there (its
        // normal is the loose part at a distance), so that is the point held to the surface.
        let spots_b = if spots_b.iter().all(|v| v.is_finite()) {
            spots_b
        } else {
            n_b * d_b
        };
        // The solver's σ is along the optical axis; square to the surface it is that times the
        // cosine of the incidence (the normal's z in the camera frame).
        let incidence = solution.normal[2].abs().clamp(0.1, 1.0);
        let sigma_d = (solution.sigma_distance_mm / 1000.0 * incidence).max(MIN_PLANE_SIGMA_M);
        let sigma_a = solution
            .sigma_theta_x_deg
            .max(solution.sigma_theta_y_deg)
            .to_radians()
            .max(MIN_PLANE_SIGMA_RAD);
        let noise = |surface_sigma: f64| {
            SMatrix::<f64, 3, 3>::from_diagonal(&SVector::from([
                sigma_d.powi(2) + surface_sigma.powi(2),
                sigma_a.powi(2),
                sigma_a.powi(2),
            ]))
        };
        let z = SVector::<f64, 3>::zeros();
        let observed = Observed {
            spots_b,
            tangents_b: map::in_plane_axes(&n_b),
        };
        let pose = back(&filter.x, lag);
        let rotation = Filter::rotation(&pose);
        let spots_w = Some(rotation * spots_b + Vector3::new(pose[0], pose[1], pose[2]));
        let sigma_h = horizontal_sigma(&filter.p);
        let margin = 3.0 * sigma_h + 0.3;
        let mut fits: Vec<(usize, f64)> = Vec::new();
        let mut near = false;
        let seen_w = rotation * n_b;
        // The surface this camera saw a moment ago, or the one it stepped off: a plane whose
        // spots lie off the last frame's plane by more than the robot moved is another
        // surface (a fence before the mapped wall), though the pose may have grown uncertain
        // enough by then for the gate to let it pass as the old one.
        let excluded = self
            .last_planes
            .get(&event.camera_id)
            .map(|last| last.excluded_now(t, &spots_b, &n_b, filter.x[V], filter.x[W]))
            .unwrap_or_default();
        let surfaces = &self.map.surfaces;
        let is_excluded = |s: &Surface| {
            excluded
                .iter()
                .any(|&e| surfaces.get(e).is_some_and(|x| Map::same_plane(x, s)))
        };
        for (i, s) in self.map.surfaces.iter().enumerate() {
            if is_excluded(s) {
                continue;
            }
            if let Some(p) = spots_w {
                if !s.contains(&p, margin) {
                    continue;
                }
            }
            // A one-sided face seen from behind is something else.
            if s.front.is_some_and(|front| seen_w.dot(&front) > 0.0) {
                continue;
            }
            near = true;
            let (normal, offset) = seen_side(s, &seen_w);
            let d = filter.distance(&z, &noise(s.sigma_m), move |x: &State| {
                plane_model(x, lag, &normal, offset, &observed)
            });
            if let Some(d) = d.filter(|&d| d <= gate) {
                fits.push((i, d));
            }
        }
        fits.sort_by(|a, b| a.1.total_cmp(&b.1));
        let Some(&(best, _)) = fits.first() else {
            // No surface fits: a new one, if the pose is good enough to place it.
            let recent_gps = self
                .last_gps_ns
                .is_some_and(|g| event.frame_mono_ns.saturating_sub(g) <= REGISTER_AFTER_GPS_NS);
            // A mapped surface around the spots, facing the way the plane does, is what the
            // camera sees from a pose that is off (or one it is kept off): registered again
            // beside itself it would only make every later plane of it ambiguous.
            let parallel = PLANE_CONTINUITY_DEG.to_radians().cos();
            let beside_mapped = spots_w.is_some_and(|p| {
                self.map.surfaces.iter().any(|s| {
                    s.disc.is_none()
                        && s.normal.dot(&seen_w).abs() >= parallel
                        && s.contains(&p, margin)
                })
            });
            if !near
                && !beside_mapped
                && self.config.register_surfaces
                && recent_gps
                && sigma_h <= self.config.register_max_sigma_m
            {
                if let Some(p) = spots_w {
                    let normal = rotation * n_b;
                    let offset = normal.dot(&p);
                    let sigma = (sigma_h.powi(2) + sigma_d.powi(2)).sqrt();
                    if self
                        .map
                        .register(normal, offset, p, self.config.register_radius_m, sigma)
                        .is_some()
                    {
                        tracing::info!(
                            east_m = p.x,
                            north_m = p.y,
                            up_m = p.z,
                            "fusion: surface registered from the pose"
                        );
                    }
                }
            } else {
                self.counters.planes_rejected += 1;
            }
            self.last_planes.insert(
                event.camera_id,
                LastPlane::new(t, spots_b, n_b, None, excluded),
            );
            return Some(self.publish_at_or_after(event.frame_mono_ns));
        };
        // Another surface is an ambiguity when it explains the observation nearly as well:
        // within a likelihood ratio of AMBIGUITY_RATIO of the best.
        let best_d = fits[0].1;
        let ambiguous = fits[1..].iter().any(|&(i, d)| {
            d * d - best_d * best_d < 2.0 * AMBIGUITY_RATIO.ln()
                && !Map::same_plane(&self.map.surfaces[best], &self.map.surfaces[i])
        });
        let mut taken = None;
        if ambiguous {
            self.counters.planes_rejected += 1;
            self.counters.planes_ambiguous += 1;
            tracing::debug!("fusion: plane fits two different surfaces: refused");
        } else {
            let s = &self.map.surfaces[best];
            let (normal, offset) = seen_side(s, &seen_w);
            let update = filter.update(&z, &noise(s.sigma_m), &[], gate, false, move |x| {
                plane_model(x, lag, &normal, offset, &observed)
            });
            if matches!(update, Update::Taken(_)) {
                taken = Some(best);
                self.counters.planes_matched += 1;
                self.last_plane_ns = Some(event.frame_mono_ns);
                let horizontal = [normal.x, normal.y];
                if horizontal[0].hypot(horizontal[1]) >= HORIZONTAL_NORMAL_MIN {
                    self.last_horizontal_plane_ns = Some(event.frame_mono_ns);
                    self.recent_normals
                        .push_back((event.frame_mono_ns, horizontal));
                }
                // A registered surface extends as far as it goes on being seen.
                if let (Some(p), Some((centre, radius))) =
                    (spots_w, &mut self.map.surfaces[best].disc)
                {
                    let d = p - *centre;
                    let along = (d - normal * normal.dot(&d)).norm();
                    *radius = radius.max(along + self.config.register_radius_m);
                }
            } else {
                self.counters.planes_rejected += 1;
            }
        }
        let excluded = if taken.is_some() {
            Vec::new()
        } else {
            excluded
        };
        self.last_planes.insert(
            event.camera_id,
            LastPlane::new(t, spots_b, n_b, taken, excluded),
        );
        Some(self.publish_at_or_after(event.frame_mono_ns))
    }

    /// When the next steady-rate sample is due, CLOCK_MONOTONIC ns.
    pub fn next_deadline_ns(&self) -> Option<u64> {
        let last = self.last_publish_ns?;
        Some(last.saturating_add((1e9 / self.config.rate_hz).round() as u64))
    }

    /// Time passed to `now_ns`: the steady-rate sample, when due.
    pub fn tick(&mut self, now_ns: u64) -> Option<Position> {
        self.next_deadline_ns()
            .filter(|&due| due <= now_ns)
            .map(|_| self.publish(now_ns))
    }

    /// The source at `now_ns`.
    fn choose(&self, now_ns: u64) -> u8 {
        let Some(filter) = &self.filter else {
            return source::NONE;
        };
        let recent =
            |t: Option<u64>, window: u64| t.is_some_and(|t| now_ns.saturating_sub(t) <= window);
        if self.gps_usable && self.returning.is_empty() && recent(self.last_gps_ns, GPS_FRESH_NS) {
            return source::GPS;
        }
        // Only planes that hold the horizontal position: an underside alone gives height and
        // attitude, and the horizontal position is dead reckoned under it.
        if recent(self.last_horizontal_plane_ns, LASER_WINDOW_NS) {
            return source::LASER_VISUAL;
        }
        let sigma = horizontal_sigma(&filter.p);
        let last_absolute = self.last_gps_ns.max(self.last_horizontal_plane_ns);
        // Without the wheels or a gyro the motion model alone carries the position: only a
        // short while after the last thing that measured the motion.
        let motion = self.last_odometry_ns.max(self.last_imu_ns);
        let aided = recent(motion, ODOMETRY_FRESH_NS)
            || recent(
                last_absolute.max(motion),
                secs_ns(self.config.dead_reckoning_unaided_s),
            );
        if aided
            && recent(last_absolute, secs_ns(self.config.dead_reckoning_max_s))
            && sigma <= self.config.dead_reckoning_max_sigma_m
        {
            return source::DEAD_RECKONING;
        }
        if recent(self.last_degraded_ns, GPS_FRESH_NS)
            && sigma <= self.config.dead_reckoning_max_sigma_m
        {
            return source::GPS_DEGRADED;
        }
        source::NONE
    }

    /// How many horizontal directions the planes taken in the last second constrain at
    /// `now_ns`: the rank of their horizontal normals' spread.
    fn constrained_axes(&mut self, now_ns: u64) -> u8 {
        while self
            .recent_normals
            .front()
            .is_some_and(|&(t, _)| now_ns.saturating_sub(t) > CONSTRAINED_WINDOW_NS)
        {
            self.recent_normals.pop_front();
        }
        if self.recent_normals.is_empty() {
            return 0;
        }
        // The sum of the unit horizontal normals' outer products: its smaller eigenvalue is
        // how far they spread (0 when all are parallel, n/2 for two equal families square).
        let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
        for &(_, h) in &self.recent_normals {
            let norm = h[0].hypot(h[1]);
            let (x, y) = (h[0] / norm, h[1] / norm);
            a += x * x;
            b += x * y;
            c += y * y;
        }
        if eigenvalues_2x2(&[a, b, c]).1 >= SECOND_AXIS_MIN {
            2
        } else {
            1
        }
    }

    /// The position after a measurement of `mono_ns`, never earlier than the last published
    /// (a frame or a wheel sample may be older than what the filter has already taken).
    fn publish_at_or_after(&mut self, mono_ns: u64) -> Position {
        self.publish(mono_ns.max(self.last_publish_ns.unwrap_or(0)))
    }

    /// The position at `now_ns` (the filter moved there), its source chosen.
    fn publish(&mut self, now_ns: u64) -> Position {
        let t = self.t_s(now_ns);
        if let Some(f) = &mut self.filter {
            predict(&self.map, &self.config, f, t);
        }
        let chosen = self.choose(now_ns);
        if chosen != self.source {
            self.counters.transitions += 1;
            tracing::info!(
                from = source::name(self.source),
                to = source::name(chosen),
                "fusion: position source changed"
            );
            self.source = chosen;
        }
        self.last_publish_ns = Some(now_ns);
        let mut p = Position {
            header: Header::new(0, now_ns, UTC_UNKNOWN),
            planes_matched: self.counters.planes_matched,
            planes_rejected: self.counters.planes_rejected,
            gps_rejected: self.counters.gps_rejected,
            transitions: self.counters.transitions,
            surfaces_registered: self.map.registered,
            source: self.source,
            usable: u8::from(self.source != source::NONE),
            constrained_axes: self.constrained_axes(now_ns),
            ..Position::default()
        };
        if let Some(offset) = self.utc_offset_ns {
            p.header.utc_ns = now_ns as i64 + offset;
        }
        let age = |t: Option<u64>| t.map_or(f64::NAN, |t| now_ns.saturating_sub(t) as f64 / 1e9);
        p.age_gps_s = age(self.last_gps_ns);
        p.age_laser_s = age(self.last_plane_ns);
        p.age_odometry_s = age(self.last_odometry_ns);
        if let Some(frame) = &self.frame {
            let o = frame.origin();
            p.datum_lat_deg = o.lat_deg;
            p.datum_lon_deg = o.lon_deg;
            p.datum_alt_hae_m = o.h_m;
        }
        let (Some(f), Some(frame)) = (&self.filter, &self.frame) else {
            return p;
        };
        let x = &f.x;
        let output = match &self.output {
            Some(o) => o.follow(now_ns, x, &self.config),
            None => Output {
                en: [x[E], x[NO]],
                at_ns: now_ns,
                left_m: 0.0,
            },
        };
        self.output = Some(output);
        let [east, north] = output.en;
        // What the output has still to feed in: the published position is this far off the
        // filter's.
        let smoothing = [east - x[E], north - x[NO]];
        let g = frame.to_geodetic(Enu {
            e: east,
            n: north,
            u: x[U],
        });
        p.lat_deg = g.lat_deg;
        p.lon_deg = g.lon_deg;
        p.alt_hae_m = g.h_m;
        p.east_m = east;
        p.north_m = north;
        p.up_m = x[U];
        let (sin, cos) = x[H].sin_cos();
        p.vel_east_mps = x[V] * sin;
        p.vel_north_mps = x[V] * cos;
        p.heading_deg = crate::geo::wrap_360(x[H].to_degrees());
        p.roll_deg = x[ROLL].to_degrees();
        p.pitch_deg = -x[PITCH].to_degrees();
        // What is still being blended out is part of what the position does not know, and so
        // is what is still being smoothed in.
        let blend = self.blend.map_or([0.0; 2], |b| b.at(now_ns));
        p.gps_blend_m = blend[0].hypot(blend[1]);
        let off = [blend[0] - smoothing[0], blend[1] - smoothing[1]];
        p.cov_en_m2 = [
            f.p[(E, E)] + off[0] * off[0],
            f.p[(E, NO)] + off[0] * off[1],
            f.p[(NO, NO)] + off[1] * off[1],
        ];
        p.var_up_m2 = f.p[(U, U)];
        p.var_heading_deg2 = f.p[(H, H)] * (180.0 / std::f64::consts::PI).powi(2);
        p
    }

    /// This part of the status line, e.g. `position: laser_visual, ±0.21 m, planes 42; `.
    pub fn status(&self, line: &mut String) {
        use std::fmt::Write as _;
        let _ = write!(line, "position: {}", source::name(self.source));
        if let Some(f) = &self.filter {
            let _ = write!(line, ", ±{:.2} m", horizontal_sigma(&f.p));
        }
        if self.counters.planes_matched > 0 {
            let _ = write!(line, ", planes {}", self.counters.planes_matched);
        }
        line.push_str("; ");
    }
}

/// Whether `fix`, which the quality gate refuses, may still be taken once the position is
/// lost: a 2-D or 3-D fix refused only for its quality (HDOP, satellites, its stated error,
/// or not yet settled), with an error the receiver states (GST, or PGRME's estimate), never
/// one reckoned from HDOP alone.
fn degraded_but_stated(fix: &GpsFix) -> bool {
    let quality_only = matches!(
        fix.unusable_reason,
        reason::HDOP_HIGH | reason::TOO_FEW_SATS | reason::EPE_HIGH | reason::SETTLING
    );
    let stated = fix.covariance_type >= covariance_type::DIAGONAL_KNOWN || fix.epe_h_m.is_finite();
    let cov = &fix.position_covariance_m2;
    quality_only
        && stated
        && fix.mode >= fix_mode::FIX_2D
        && cov[0].is_finite()
        && cov[4].is_finite()
}

/// Moves `filter` to `t_s`, the compass deviation's stationary variance first set for where
/// the robot is: what a mapped structure within range may turn the compass by, nothing in the
/// open.
fn predict(map: &Map, config: &FusionSection, filter: &mut Filter, t_s: f64) {
    let sigma = config.compass_structure_sigma_deg.to_radians();
    let near =
        |x: &State| map.magnetic_near(&Filter::position(x), config.compass_structure_range_m);
    filter.deviation_var = if sigma > 0.0 && near(&filter.x) {
        sigma * sigma
    } else {
        0.0
    };
    filter.predict(t_s);
}

/// The pose `lag` seconds before the state's time, by the state's own motion.
fn back(x: &State, lag: f64) -> State {
    if lag <= 0.0 {
        return *x;
    }
    let mut p = *x;
    let heading = x[H] - x[W] * lag / 2.0;
    p[E] -= x[V] * heading.sin() * lag;
    p[NO] -= x[V] * heading.cos() * lag;
    p[H] = x[H] - x[W] * lag;
    p
}

/// A plane observation in the body frame: the spots' centre and two unit vectors square to
/// its normal.
#[derive(Debug, Clone, Copy)]
struct Observed {
    spots_b: Vector3<f64>,
    tangents_b: (Vector3<f64>, Vector3<f64>),
}

/// Surface `s` as the plane `normal·p = offset` whose normal points the way the observed one
/// does (`seen_w`, world frame): away from the camera, on the side it is seen from. Decided
/// once, at the estimate, not inside the model: a sign that flipped between the Jacobian's
/// two evaluations (a surface square to what was seen) would make its derivative huge, the
/// innovation's covariance with it, and the surface fit anything.
fn seen_side(s: &Surface, seen_w: &Vector3<f64>) -> (Vector3<f64>, f64) {
    if seen_w.dot(&s.normal) >= 0.0 {
        (s.normal, s.offset_m)
    } else {
        (-s.normal, -s.offset_m)
    }
}

/// The residuals of observation `o` against the plane `towards·p = offset` (its normal
/// pointing away from the camera, see [`seen_side`]) with the robot at state `x` (`lag` s
/// earlier): the spots' centre's distance from the plane, m, and the surface's normal seen
/// from the body along the observed normal's two tangents (0 when the two normals agree).
fn plane_model(
    x: &State,
    lag: f64,
    towards: &Vector3<f64>,
    offset: f64,
    o: &Observed,
) -> SVector<f64, 3> {
    let pose = back(x, lag);
    let rotation = Filter::rotation(&pose);
    let spots_w = rotation * o.spots_b + Filter::position(&pose);
    let distance = towards.dot(&spots_w) - offset;
    let in_body = rotation.transpose() * towards;
    SVector::<f64, 3>::new(
        distance,
        o.tangents_b.0.dot(&in_body),
        o.tangents_b.1.dot(&in_body),
    )
}

/// A camera's last plane: when, where in the body frame, and what it was taken for.
#[derive(Debug, Clone)]
struct LastPlane {
    t_s: f64,
    /// Its spots' centre and its normal, body frame.
    spots_b: Vector3<f64>,
    n_b: Vector3<f64>,
    /// The surface it was taken for.
    matched: Option<usize>,
    /// The surfaces it was not: stepped off, or not one of.
    excluded: Vec<usize>,
}

impl LastPlane {
    fn new(
        t_s: f64,
        spots_b: Vector3<f64>,
        n_b: Vector3<f64>,
        matched: Option<usize>,
        excluded: Vec<usize>,
    ) -> Self {
        Self {
            t_s,
            spots_b,
            n_b,
            matched,
            excluded,
        }
    }

    /// The surfaces a plane of the same camera at `t_s` (its spots' centre `spots_b`, normal
    /// `n_b`; the robot going `speed_mps` forward, turning `yaw_rate` rad/s) cannot be. Its
    /// spots on this plane, moved with the robot: what this one was not. Off it: the surface
    /// this one was taken for. (The spots' centre, not the plane's distance: at 7 m a single
    /// frame's normal is loose by degrees, and the distance with it.)
    fn excluded_now(
        &self,
        t_s: f64,
        spots_b: &Vector3<f64>,
        n_b: &Vector3<f64>,
        speed_mps: f64,
        yaw_rate: f64,
    ) -> Vec<usize> {
        let dt = t_s - self.t_s;
        let parallel = n_b.dot(&self.n_b) >= PLANE_CONTINUITY_DEG.to_radians().cos();
        if !(dt > 0.0 && dt <= PLANE_CONTINUITY_S && parallel) {
            return Vec::new();
        }
        // The last plane in the body frame now: as far from the origin as it was, less what
        // the robot moved towards it; its normal turned back by what the robot turned.
        let offset = self.n_b.dot(&self.spots_b) - speed_mps * dt * self.n_b.x;
        let (s, c) = (-yaw_rate * dt).sin_cos();
        let normal = Vector3::new(
            c * self.n_b.x - s * self.n_b.y,
            s * self.n_b.x + c * self.n_b.y,
            self.n_b.z,
        );
        if (normal.dot(spots_b) - offset).abs() <= PLANE_STEP_M {
            self.excluded.clone()
        } else {
            self.matched.into_iter().collect()
        }
    }
}

/// The horizontal 1σ along the worst axis, m.
pub fn horizontal_sigma(p: &filter::Cov) -> f64 {
    horizontal_sigma_of(&[p[(E, E)], p[(E, NO)], p[(NO, NO)]])
}

/// The 1σ along the worst axis of a horizontal covariance `[ee, en, nn]`, m.
pub fn horizontal_sigma_of(cov: &[f64; 3]) -> f64 {
    eigenvalues_2x2(cov).0.max(0.0).sqrt()
}

/// The larger and the smaller eigenvalue of the symmetric 2×2 matrix `[a, b; b, c]` given as
/// `[a, b, c]`.
fn eigenvalues_2x2(m: &[f64; 3]) -> (f64, f64) {
    let [a, b, c] = *m;
    let mean = (a + c) / 2.0;
    let spread = ((a - c) / 2.0).hypot(b);
    (mean + spread, mean - spread)
}

fn secs_ns(s: f64) -> u64 {
    (s * 1e9).round() as u64
}

#[cfg(test)]
mod tests;
