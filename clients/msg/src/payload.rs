//! The payload structs. Layouts are part of the contract: field order, sizes and offsets are
//! pinned by tests below, and any change bumps [`crate::SCHEMA_VERSION`].

use iceoryx2::prelude::ZeroCopySend;

use crate::{SCHEMA_VERSION, UTC_UNKNOWN};

/// The header every payload starts with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::Header")]
pub struct Header {
    /// [`SCHEMA_VERSION`] of the publisher.
    pub schema_version: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Per-topic sequence number, starting at 1 for the first sample of a daemon run.
    pub seq: u64,
    /// CLOCK_MONOTONIC (ns) when the measurement's last byte arrived (or, for state that is
    /// republished without new input, when the daemon decided it).
    pub mono_ns: u64,
    /// UTC time of validity in ns since the Unix epoch, [`UTC_UNKNOWN`] when not known.
    pub utc_ns: i64,
}

impl Header {
    /// A header for the given sequence number and times.
    pub fn new(seq: u64, mono_ns: u64, utc_ns: i64) -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            reserved: 0,
            seq,
            mono_ns,
            utc_ns,
        }
    }
}

impl Default for Header {
    fn default() -> Self {
        Self::new(0, 0, UTC_UNKNOWN)
    }
}

/// Fix mode as gpsd's TPV defines it.
pub mod fix_mode {
    /// Nothing seen from the receiver yet.
    pub const NOT_SEEN: u8 = 0;
    /// The receiver reports no fix.
    pub const NO_FIX: u8 = 1;
    /// Two-dimensional fix (no usable altitude).
    pub const FIX_2D: u8 = 2;
    /// Three-dimensional fix.
    pub const FIX_3D: u8 = 3;

    /// Human name of a mode code.
    pub fn name(mode: u8) -> &'static str {
        match mode {
            NOT_SEEN => "not seen",
            NO_FIX => "no fix",
            FIX_2D => "2D",
            FIX_3D => "3D",
            _ => "invalid",
        }
    }
}

/// Why a fix is not usable for navigation ([`GpsFix::unusable_reason`]).
pub mod reason {
    /// The fix is usable.
    pub const NONE: u16 = 0;
    /// No sentence from the receiver yet.
    pub const NO_DATA: u16 = 1;
    /// The receiver has no 2D or 3D fix.
    pub const NO_FIX: u16 = 2;
    /// RMC status is not `A` (valid).
    pub const RMC_INVALID: u16 = 3;
    /// GGA quality not in the accepted set (invalid, dead reckoning, manual, simulator...).
    pub const QUALITY: u16 = 4;
    /// Fewer satellites used than `min_sats`.
    pub const TOO_FEW_SATS: u16 = 5;
    /// HDOP above `max_hdop`.
    pub const HDOP_HIGH: u16 = 6;
    /// Estimated horizontal error above `max_epe_h_m`.
    pub const EPE_HIGH: u16 = 7;
    /// The receiver has been silent for longer than `stale_timeout_s`.
    pub const STALE: u16 = 8;
    /// The receiver repeats its previous timestamp (frozen).
    pub const FROZEN: u16 = 9;
    /// All checks pass, but not yet for `settle_s` seconds.
    pub const SETTLING: u16 = 10;

    /// Machine name of a reason code, as `umbractl` prints it.
    pub fn name(code: u16) -> &'static str {
        match code {
            NONE => "none",
            NO_DATA => "no_data",
            NO_FIX => "no_fix",
            RMC_INVALID => "rmc_invalid",
            QUALITY => "quality",
            TOO_FEW_SATS => "too_few_sats",
            HDOP_HIGH => "hdop_high",
            EPE_HIGH => "epe_high",
            STALE => "stale",
            FROZEN => "frozen",
            SETTLING => "settling",
            _ => "unknown",
        }
    }
}

/// ROS `sensor_msgs/NavSatFix` covariance types ([`GpsFix::covariance_type`]).
pub mod covariance_type {
    /// No covariance known: the matrix is NaN. Never treat such a fix as perfect.
    pub const UNKNOWN: u8 = 0;
    /// Approximated from DOP and an assumed range error.
    pub const APPROXIMATED: u8 = 1;
    /// Diagonal known (from the receiver's own error estimates, e.g. GST).
    pub const DIAGONAL_KNOWN: u8 = 2;
    /// Full matrix known.
    pub const KNOWN: u8 = 3;
}

/// One assembled, quality-assessed GPS receiver epoch. Published on topic `gps` when the epoch's
/// last sentence arrives, and again (with `unusable_reason` = stale) while the receiver is silent.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::GpsFix")]
pub struct GpsFix {
    /// `header.mono_ns` is when this sample was decided: the arrival of the epoch's last
    /// sentence, or the staleness deadline for a stale fix.
    pub header: Header,
    /// CLOCK_MONOTONIC (ns) of the epoch the position values come from; 0 if none yet. For a
    /// stale fix, `header.mono_ns - fix_mono_ns` is the age of the values.
    pub fix_mono_ns: u64,
    /// Latitude, degrees, WGS84, north positive.
    pub lat_deg: f64,
    /// Longitude, degrees, WGS84, east positive.
    pub lon_deg: f64,
    /// Altitude above mean sea level (geoid), m.
    pub alt_msl_m: f64,
    /// Altitude above the WGS84 ellipsoid, m.
    pub alt_hae_m: f64,
    /// Speed over ground, m/s.
    pub speed_mps: f64,
    /// Course over ground, degrees true.
    pub track_deg: f64,
    /// Horizontal dilution of precision.
    pub hdop: f64,
    /// Vertical dilution of precision.
    pub vdop: f64,
    /// Position dilution of precision.
    pub pdop: f64,
    /// Estimated horizontal position error, m (1σ-equivalent radial, see docs/configuration.md, "Quality gate").
    pub epe_h_m: f64,
    /// Estimated vertical position error, m.
    pub epe_v_m: f64,
    /// Heading of the vehicle (compass HDG corrected to true, or HDT), degrees true.
    pub heading_true_deg: f64,
    /// Magnetic heading (HDG with deviation applied), degrees magnetic.
    pub heading_mag_deg: f64,
    /// Magnetic variation, degrees, east positive.
    pub magvar_deg: f64,
    /// Position covariance in ENU, m², row-major (ROS convention); NaN when unknown.
    pub position_covariance_m2: [f64; 9],
    /// Satellites used in the solution, -1 unknown.
    pub sats_used: i16,
    /// Satellites in view (all constellations), -1 unknown.
    pub sats_visible: i16,
    /// A [`reason`] code; [`reason::NONE`] when usable.
    pub unusable_reason: u16,
    /// A [`fix_mode`] code.
    pub mode: u8,
    /// GGA quality indicator 0..=8, -1 unknown.
    pub quality: i8,
    /// 1 when the quality gate passes this fix for navigation, else 0.
    pub usable: u8,
    /// A [`covariance_type`] code.
    pub covariance_type: u8,
    /// Reserved, zero.
    pub reserved: [u8; 6],
}

impl Default for GpsFix {
    fn default() -> Self {
        Self {
            header: Header::default(),
            fix_mono_ns: 0,
            lat_deg: f64::NAN,
            lon_deg: f64::NAN,
            alt_msl_m: f64::NAN,
            alt_hae_m: f64::NAN,
            speed_mps: f64::NAN,
            track_deg: f64::NAN,
            hdop: f64::NAN,
            vdop: f64::NAN,
            pdop: f64::NAN,
            epe_h_m: f64::NAN,
            epe_v_m: f64::NAN,
            heading_true_deg: f64::NAN,
            heading_mag_deg: f64::NAN,
            magvar_deg: f64::NAN,
            position_covariance_m2: [f64::NAN; 9],
            sats_used: -1,
            sats_visible: -1,
            unusable_reason: reason::NO_DATA,
            mode: fix_mode::NOT_SEEN,
            quality: -1,
            usable: 0,
            covariance_type: covariance_type::UNKNOWN,
            reserved: [0; 6],
        }
    }
}

/// Most sonar sensors one [`ObstacleState`] carries.
pub const MAX_SONARS: usize = 8;

/// What a sonar's range means ([`SonarEntry::validity`]). 0 is `missing`, so a zeroed entry
/// reads as "no sensor data".
pub mod sonar_validity {
    /// The sensor never reported.
    pub const MISSING: u8 = 0;
    /// A range within the model's limits.
    pub const OK: u8 = 1;
    /// At or under the model's minimum range: something is that close or closer.
    pub const TOO_CLOSE: u8 = 2;
    /// At or beyond the model's maximum range: nothing seen.
    pub const CLEAR: u8 = 3;
    /// The latest reading is older than `stale_ms`.
    pub const STALE: u8 = 4;
    /// The bridge saw no pulse from the sensor.
    pub const ERROR: u8 = 5;

    /// Machine name of a validity code.
    pub fn name(code: u8) -> &'static str {
        match code {
            MISSING => "missing",
            OK => "ok",
            TOO_CLOSE => "too_close",
            CLEAR => "clear",
            STALE => "stale",
            ERROR => "error",
            _ => "unknown",
        }
    }

    /// True for a sensor that currently measures (`ok`, `too_close`, `clear`).
    pub fn is_usable(code: u8) -> bool {
        matches!(code, OK | TOO_CLOSE | CLEAR)
    }
}

/// How close a sector's nearest obstacle is ([`ObstacleSector::level`]).
pub mod obstacle_level {
    /// Nothing under `caution_m` (or no usable sensor: see [`crate::ObstacleSector::blind`]).
    pub const CLEAR: u8 = 0;
    /// Something under `caution_m`.
    pub const CAUTION: u8 = 1;
    /// Something under `stop_m`.
    pub const STOP: u8 = 2;

    /// Machine name of a level code.
    pub fn name(code: u8) -> &'static str {
        match code {
            CLEAR => "clear",
            CAUTION => "caution",
            STOP => "stop",
            _ => "unknown",
        }
    }
}

/// Sectors of the view, the indices of [`ObstacleState::sectors`].
pub mod sector {
    /// Yawed left of the centre sector.
    pub const LEFT: u8 = 0;
    /// Facing forward.
    pub const CENTRE: u8 = 1;
    /// Yawed right of the centre sector.
    pub const RIGHT: u8 = 2;

    /// Machine name of a sector code.
    pub fn name(code: u8) -> &'static str {
        match code {
            LEFT => "left",
            CENTRE => "centre",
            RIGHT => "right",
            _ => "unknown",
        }
    }
}

/// Bits of [`ObstacleState::flags`].
pub mod obstacle_flags {
    /// Some sector is at caution.
    pub const CAUTION: u16 = 1 << 0;
    /// Some sector is at stop.
    pub const STOP: u16 = 1 << 1;
    /// Some sensor is not usable (missing, stale, error).
    pub const DEGRADED: u16 = 1 << 2;
    /// Some sector has sensors but none usable.
    pub const BLIND: u16 = 1 << 3;
    /// Some sensor is flagged stuck.
    pub const STUCK: u16 = 1 << 4;
    /// Some sensor did not report in this cycle.
    pub const MISSING: u16 = 1 << 5;
    /// Chained sensors reported out of chain order.
    pub const OUT_OF_ORDER: u16 = 1 << 6;
    /// The cycle took longer than its period.
    pub const OVERRUN: u16 = 1 << 7;

    /// Every bit with its machine name, lowest bit first.
    pub const NAMES: [(u16, &str); 8] = [
        (CAUTION, "caution"),
        (STOP, "stop"),
        (DEGRADED, "degraded"),
        (BLIND, "blind"),
        (STUCK, "stuck"),
        (MISSING, "missing"),
        (OUT_OF_ORDER, "out_of_order"),
        (OVERRUN, "overrun"),
    ];

    /// The names of the bits set in `flags`, lowest bit first (unknown bits are skipped).
    pub fn names(flags: u16) -> impl Iterator<Item = &'static str> {
        NAMES
            .into_iter()
            .filter(move |(bit, _)| flags & bit != 0)
            .map(|(_, name)| name)
    }
}

/// One sonar in an [`ObstacleState`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::SonarEntry")]
pub struct SonarEntry {
    /// The median-filtered range, m, measured from the sensor face; NaN unless the validity is
    /// `ok`, `too_close` or `clear`.
    pub range_m: f64,
    /// Age of the latest reading at the state's time, ns; -1 when it never reported.
    pub age_ns: i64,
    /// The latest reading unfiltered, in the model's unit (in, cm or mm); -1 unknown.
    pub raw_value: i32,
    /// The sensor's configured id, 0..=7.
    pub id: u8,
    /// A [`sonar_validity`] code.
    pub validity: u8,
    /// 1 when the sensor reported in this cycle, else 0.
    pub fresh: u8,
    /// 1 when the stuck-sensor check flags it, else 0.
    pub stuck: u8,
}

impl Default for SonarEntry {
    fn default() -> Self {
        Self {
            range_m: f64::NAN,
            age_ns: -1,
            raw_value: -1,
            id: 0,
            validity: sonar_validity::MISSING,
            fresh: 0,
            stuck: 0,
        }
    }
}

/// One sector (left, centre or right) of an [`ObstacleState`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::ObstacleSector")]
pub struct ObstacleSector {
    /// Nearest range of the sector's `ok` and `too_close` sensors, m; NaN when none sees one.
    pub nearest_m: f64,
    /// Id of the sensor that sees `nearest_m`, -1 none.
    pub nearest_sensor: i8,
    /// An [`obstacle_level`] code.
    pub level: u8,
    /// The sector's sensors, one bit per id (bit 0 = sensor 0).
    pub sensors_mask: u8,
    /// Those of them usable in this cycle.
    pub usable_mask: u8,
    /// 1 when the sector has sensors but none usable, else 0.
    pub blind: u8,
    /// Reserved, zero.
    pub reserved: [u8; 3],
}

impl Default for ObstacleSector {
    fn default() -> Self {
        Self {
            nearest_m: f64::NAN,
            nearest_sensor: -1,
            level: obstacle_level::CLEAR,
            sensors_mask: 0,
            usable_mask: 0,
            blind: 0,
            reserved: [0; 3],
        }
    }
}

/// The obstacle picture of the sonar array after one cycle. Published on topic `obstacles` at
/// the end of every cycle (`header.mono_ns`: the cycle's end).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::ObstacleState")]
pub struct ObstacleState {
    /// Common header; `utc_ns` is unknown.
    pub header: Header,
    /// The cycle's number (from 1 at each daemon start).
    pub cycle: u64,
    /// The caution threshold in force, m.
    pub caution_m: f64,
    /// The stop threshold in force, m.
    pub stop_m: f64,
    /// Nearest obstacle: range from the sensor face, m; NaN when no sensor sees one.
    pub nearest_range_m: f64,
    /// Nearest obstacle: direction of its point from the body origin, degrees, left positive.
    pub nearest_bearing_deg: f64,
    /// Nearest obstacle: its point in the body frame (x forward), m.
    pub nearest_x_m: f64,
    /// Nearest obstacle: its point in the body frame (y left), m.
    pub nearest_y_m: f64,
    /// Left, centre, right (index = [`sector`] code).
    pub sectors: [ObstacleSector; 3],
    /// The sensors, in id order; entries past `sensor_count` are default.
    pub sensors: [SonarEntry; MAX_SONARS],
    /// [`obstacle_flags`] bits.
    pub flags: u16,
    /// Nearest obstacle: the sensor that sees it, -1 none.
    pub nearest_sensor: i8,
    /// Nearest obstacle: its [`sector`] code, -1 none.
    pub nearest_sector: i8,
    /// How many entries of `sensors` are in use.
    pub sensor_count: u8,
    /// Sensors that did not report in this cycle, one bit per id.
    pub missing_mask: u8,
    /// Sensors out of chain order in this cycle, one bit per id.
    pub out_of_order_mask: u8,
    /// Reserved, zero.
    pub reserved: u8,
}

impl Default for ObstacleState {
    fn default() -> Self {
        Self {
            header: Header::default(),
            cycle: 0,
            caution_m: f64::NAN,
            stop_m: f64::NAN,
            nearest_range_m: f64::NAN,
            nearest_bearing_deg: f64::NAN,
            nearest_x_m: f64::NAN,
            nearest_y_m: f64::NAN,
            sectors: [ObstacleSector::default(); 3],
            sensors: [SonarEntry::default(); MAX_SONARS],
            flags: 0,
            nearest_sensor: -1,
            nearest_sector: -1,
            sensor_count: 0,
            missing_mask: 0,
            out_of_order_mask: 0,
            reserved: 0,
        }
    }
}

impl ObstacleState {
    /// The entries in use.
    pub fn entries(&self) -> &[SonarEntry] {
        &self.sensors[..usize::from(self.sensor_count).min(MAX_SONARS)]
    }
}

/// Most laser spots one [`PlaneObservation`] carries.
pub const MAX_PLANE_SPOTS: usize = 8;

/// Why a camera frame gave no plane ([`PlaneObservation::refusal_reason`]). The codes and
/// names are those of the daemon's solver (`RefusalReason::code()` / `as_str()`).
pub mod plane_refusal {
    /// A plane was found.
    pub const NONE: u16 = 0;
    /// Fewer than 3 usable spots.
    pub const TOO_FEW_SPOTS: u16 = 1;
    /// The spots lie on one line.
    pub const COLLINEAR_SPOTS: u16 = 2;
    /// A spot's pixel ray is nearly parallel to its beam.
    pub const RAY_PARALLEL_TO_BEAM: u16 = 3;
    /// A spot triangulates at or behind the camera.
    pub const PLANE_BEHIND_CAMERA: u16 = 4;
    /// The plane is seen at more than the allowed incidence.
    pub const GRAZING_INCIDENCE: u16 = 5;
    /// A spot lies outside the configured depth range.
    pub const SPOT_OUT_OF_RANGE: u16 = 6;
    /// The frame's size is not the rig camera's.
    pub const FRAME_SIZE_MISMATCH: u16 = 7;
    /// A spot names no beam of the rig, repeats a beam, or is not a valid pixel.
    pub const INVALID_SPOT: u16 = 8;

    /// Machine name of a refusal code.
    pub fn name(code: u16) -> &'static str {
        match code {
            NONE => "none",
            TOO_FEW_SPOTS => "too_few_spots",
            COLLINEAR_SPOTS => "collinear_spots",
            RAY_PARALLEL_TO_BEAM => "ray_parallel_to_beam",
            PLANE_BEHIND_CAMERA => "plane_behind_camera",
            GRAZING_INCIDENCE => "grazing_incidence",
            SPOT_OUT_OF_RANGE => "spot_out_of_range",
            FRAME_SIZE_MISMATCH => "frame_size_mismatch",
            INVALID_SPOT => "invalid_spot",
            _ => "unknown",
        }
    }
}

/// One laser spot of a [`PlaneObservation`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::PlaneSpot")]
pub struct PlaneSpot {
    /// The spot on its beam, camera frame (x right, y down, z forward), mm; NaN when it could
    /// not be triangulated.
    pub point_mm: [f64; 3],
    /// Centre, distorted pixel coordinates (pixel centres at integers).
    pub u: f64,
    /// Centre, distorted pixel coordinates.
    pub v: f64,
    /// Signed distance from the fitted plane, mm; NaN when there is no plane.
    pub residual_mm: f64,
    /// The beam's id in the rig.
    pub laser: u32,
    /// 1 when the plane fit used the spot, else 0.
    pub inlier: u8,
    /// Reserved, zero.
    pub reserved: [u8; 3],
}

impl Default for PlaneSpot {
    fn default() -> Self {
        Self {
            point_mm: [f64::NAN; 3],
            u: f64::NAN,
            v: f64::NAN,
            residual_mm: f64::NAN,
            laser: 0,
            inlier: 0,
            reserved: [0; 3],
        }
    }
}

/// The plane one camera frame shows through its laser spots, or why it shows none. Published on
/// topic `laser` for every processed frame (`header.mono_ns`: when the frame was taken or
/// arrived; `utc_ns` unknown).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::PlaneObservation")]
pub struct PlaneObservation {
    /// Common header; `utc_ns` is unknown.
    pub header: Header,
    /// CLOCK_MONOTONIC (ns) when the frame was taken (or arrived, when the source gives no
    /// capture time).
    pub frame_mono_ns: u64,
    /// Time spent detecting the spots and solving for the plane, ns.
    pub processing_ns: u64,
    /// Where the optical axis meets the plane (its z), mm; NaN when refused.
    pub distance_mm: f64,
    /// Perpendicular distance from the projection centre to the plane, mm; NaN when refused.
    pub perpendicular_mm: f64,
    /// Unit normal of the plane, camera frame, `n_z > 0`; NaN when refused.
    pub normal: [f64; 3],
    /// Attitude, `n = Rx(θx)·Ry(θy)·(0,0,1)`: θx, degrees; NaN when refused.
    pub theta_x_deg: f64,
    /// θy, degrees; NaN when refused.
    pub theta_y_deg: f64,
    /// 1σ of `distance_mm`; NaN when refused.
    pub sigma_distance_mm: f64,
    /// 1σ of `theta_x_deg`; NaN when refused.
    pub sigma_theta_x_deg: f64,
    /// 1σ of `theta_y_deg`; NaN when refused.
    pub sigma_theta_y_deg: f64,
    /// The plane's unit normal in the body frame (x forward, y left, z up): `normal` turned by
    /// the camera's configured mount; NaN when refused.
    pub body_normal: [f64; 3],
    /// Distance from the body origin to the plane along `body_normal`, mm (negative when the
    /// origin is beyond the plane); NaN when refused.
    pub body_perpendicular_mm: f64,
    /// The spots found, inliers and outliers; entries past `spot_count` are default.
    pub spots: [PlaneSpot; MAX_PLANE_SPOTS],
    /// The camera's configured id.
    pub camera_id: u32,
    /// The beam whose spot caused the refusal, -1 none (or no refusal).
    pub refusal_laser: i32,
    /// A [`plane_refusal`] code; [`plane_refusal::NONE`] when `ok`.
    pub refusal_reason: u16,
    /// 1 when a plane was found, else 0.
    pub ok: u8,
    /// How many entries of `spots` are in use.
    pub spot_count: u8,
    /// Reserved, zero.
    pub reserved: [u8; 4],
}

impl Default for PlaneObservation {
    fn default() -> Self {
        Self {
            header: Header::default(),
            frame_mono_ns: 0,
            processing_ns: 0,
            distance_mm: f64::NAN,
            perpendicular_mm: f64::NAN,
            normal: [f64::NAN; 3],
            theta_x_deg: f64::NAN,
            theta_y_deg: f64::NAN,
            sigma_distance_mm: f64::NAN,
            sigma_theta_x_deg: f64::NAN,
            sigma_theta_y_deg: f64::NAN,
            body_normal: [f64::NAN; 3],
            body_perpendicular_mm: f64::NAN,
            spots: [PlaneSpot::default(); MAX_PLANE_SPOTS],
            camera_id: 0,
            refusal_laser: -1,
            refusal_reason: plane_refusal::NONE,
            ok: 0,
            spot_count: 0,
            reserved: [0; 4],
        }
    }
}

impl PlaneObservation {
    /// The spots in use.
    pub fn entries(&self) -> &[PlaneSpot] {
        &self.spots[..usize::from(self.spot_count).min(MAX_PLANE_SPOTS)]
    }
}

/// Refusal codes of [`ViewObservation::refusal_reason`] (stable: they travel on the bus).
pub mod view_refusal {
    /// A pose was found.
    pub const NONE: u16 = 0;
    /// The subject's frame gave fewer than 4 inlier spots, or the observer saw fewer than 4.
    pub const TOO_FEW_SPOTS: u16 = 1;
    /// No four of the subject's spots are free of three on one line.
    pub const DEGENERATE_LAYOUT: u16 = 2;
    /// No matching of the seen spots to the subject's beams explains them.
    pub const NO_MATCH: u16 = 3;
    /// Two different poses explain the seen spots equally well.
    pub const AMBIGUOUS: u16 = 4;
    /// The subject's frame was refused (no plane, so no 3-D spots).
    pub const SUBJECT_REFUSED: u16 = 5;
    /// No frame of the subject's was taken close enough in time to the observer's.
    pub const NO_SUBJECT_FRAME: u16 = 6;
    /// The observer's frame is not its rig camera's size.
    pub const FRAME_SIZE_MISMATCH: u16 = 7;

    /// Machine name of a refusal code.
    pub fn name(code: u16) -> &'static str {
        match code {
            NONE => "none",
            TOO_FEW_SPOTS => "too_few_spots",
            DEGENERATE_LAYOUT => "degenerate_layout",
            NO_MATCH => "no_match",
            AMBIGUOUS => "ambiguous",
            SUBJECT_REFUSED => "subject_refused",
            NO_SUBJECT_FRAME => "no_subject_frame",
            FRAME_SIZE_MISMATCH => "frame_size_mismatch",
            _ => "unknown",
        }
    }
}

/// Where the matching of a [`ViewObservation`] started ([`ViewObservation::prior`]).
pub mod view_prior {
    /// No prior: every matching of seen spots to beams was tried.
    pub const NONE: u8 = 0;
    /// The two cameras' configured mounts.
    pub const MOUNTS: u8 = 1;
    /// The observer's last pose.
    pub const LAST_POSE: u8 = 2;

    /// Machine name of a prior code.
    pub fn name(code: u8) -> &'static str {
        match code {
            NONE => "none",
            MOUNTS => "mounts",
            LAST_POSE => "last_pose",
            _ => "unknown",
        }
    }
}

/// The objective view: where an observing camera (one without lasers, `[[camera]] observes`)
/// is, relative to the camera whose laser spots it sees, or why that is not known. Published on
/// topic `view` for every frame of an observing camera (`header.mono_ns`: when the observer's
/// frame was taken or arrived; `utc_ns` unknown).
///
/// The pose is the observer's in the subject camera's frame (x right, y down, z forward, mm):
/// a point the observer sees at `p` is at `R·p + position_mm` there, `R` the rotation
/// `rotation_xyzw`. `covariance` is row-major 6×6 over `(x, y, z, φx, φy, φz)`: the position in
/// mm and a small rotation in rad about the subject frame's axes, applied on the left of `R`
/// (the order and meaning of a ROS `PoseWithCovariance`, in mm). Every pose field is NaN when
/// refused.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::ViewObservation")]
pub struct ViewObservation {
    /// Common header; `utc_ns` is unknown.
    pub header: Header,
    /// CLOCK_MONOTONIC (ns) when the observer's frame was taken (or arrived).
    pub frame_mono_ns: u64,
    /// CLOCK_MONOTONIC (ns) when the subject's frame it was paired with was taken; 0 none.
    pub subject_frame_mono_ns: u64,
    /// Time spent finding the spots in the observer's frame, ns.
    pub processing_ns: u64,
    /// The observer's projection centre, subject camera frame, mm.
    pub position_mm: [f64; 3],
    /// Observer-to-subject rotation, unit quaternion `[x, y, z, w]`, `w ≥ 0`.
    pub rotation_xyzw: [f64; 4],
    /// Covariance of the pose, row-major 6×6 (see the type's description).
    pub covariance: [f64; 36],
    /// The observer's projection centre in the body frame (x forward, y left, z up), mm,
    /// through the subject camera's configured mount.
    pub body_position_mm: [f64; 3],
    /// Observer-camera-to-body rotation, unit quaternion `[x, y, z, w]`, `w ≥ 0`.
    pub body_rotation_xyzw: [f64; 4],
    /// RMS distance of the matched spots from where the pose puts them, pixels.
    pub rms_px: f64,
    /// Centroid noise the observer's spots' own σ missed, measured on this frame, pixels.
    pub noise_px: f64,
    /// The observing camera's configured id.
    pub camera_id: u32,
    /// The observed (subject) camera's configured id.
    pub subject_camera_id: u32,
    /// A [`view_refusal`] code; [`view_refusal::NONE`] when `ok`.
    pub refusal_reason: u16,
    /// 1 when a pose was found, else 0.
    pub ok: u8,
    /// Spots matched to the subject's beams and used.
    pub spots_used: u8,
    /// Spots the observer saw.
    pub spots_seen: u8,
    /// A [`view_prior`] code: where the matching started.
    pub prior: u8,
    /// Reserved, zero.
    pub reserved: [u8; 2],
}

impl Default for ViewObservation {
    fn default() -> Self {
        Self {
            header: Header::default(),
            frame_mono_ns: 0,
            subject_frame_mono_ns: 0,
            processing_ns: 0,
            position_mm: [f64::NAN; 3],
            rotation_xyzw: [f64::NAN; 4],
            covariance: [f64::NAN; 36],
            body_position_mm: [f64::NAN; 3],
            body_rotation_xyzw: [f64::NAN; 4],
            rms_px: f64::NAN,
            noise_px: f64::NAN,
            camera_id: 0,
            subject_camera_id: 0,
            refusal_reason: view_refusal::NONE,
            ok: 0,
            spots_used: 0,
            spots_seen: 0,
            prior: view_prior::NONE,
            reserved: [0; 2],
        }
    }
}

/// Flags of a [`CameraFrame`] ([`CameraFrame::flags`]).
pub mod frame_flags {
    /// The frame was taken with the lasers off (their pulses alternate with the frames): the
    /// daemon subtracts it from the next laser-on frame of the camera instead of solving it.
    pub const LASER_OFF: u8 = 1;
}

/// Pixel formats of a [`CameraFrame`] ([`CameraFrame::format`]).
pub mod frame_format {
    /// 8-bit grey, one byte per pixel.
    pub const GRAY8: u32 = 1;
    /// YUYV 4:2:2 (`Y0 U Y1 V`), two bytes per pixel.
    pub const YUYV: u32 = 2;
    /// 8-bit RGB, three bytes per pixel.
    pub const RGB8: u32 = 3;

    /// Machine name of a format code.
    pub fn name(code: u32) -> &'static str {
        match code {
            GRAY8 => "gray8",
            YUYV => "yuyv",
            RGB8 => "rgb8",
            _ => "unknown",
        }
    }

    /// Bytes per pixel of a format, `None` for an unknown code.
    pub fn bytes_per_pixel(code: u32) -> Option<usize> {
        match code {
            GRAY8 => Some(1),
            YUYV => Some(2),
            RGB8 => Some(3),
            _ => None,
        }
    }
}

/// Capacity of [`CameraFrame::data`]: a 1280×720 YUYV frame.
pub const MAX_FRAME_BYTES: usize = 1280 * 720 * 2;

/// One camera frame, published on topic `frames` by a camera process (or a simulator) for the
/// daemon to detect laser spots in. The only topic the daemon subscribes to. Written in place
/// in a loaned sample (see [`crate::FramePublisher`]): the struct is too big for a stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::CameraFrame")]
pub struct CameraFrame {
    /// Common header: `mono_ns` is when the frame was taken (CLOCK_MONOTONIC); `utc_ns`
    /// unknown.
    pub header: Header,
    /// The camera's configured id (`[[camera]] id`).
    pub camera_id: u32,
    /// Pixels per row.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Bytes from one row's start to the next (at least `width` × bytes per pixel).
    pub stride: u32,
    /// Bytes of `data` in use: `stride` × `height`.
    pub byte_len: u32,
    /// A [`frame_format`] code.
    pub format: u32,
    /// [`frame_flags`] bits.
    pub flags: u8,
    /// Reserved, zero.
    pub reserved: [u8; 7],
    /// The pixels, row after row; bytes past `byte_len` are zero.
    pub data: [u8; MAX_FRAME_BYTES],
}

impl CameraFrame {
    /// The bytes in use (`byte_len` clamped to the capacity: the value comes from another
    /// process).
    pub fn bytes(&self) -> &[u8] {
        let n = usize::try_from(self.byte_len).unwrap_or(usize::MAX);
        &self.data[..n.min(MAX_FRAME_BYTES)]
    }
}

/// Device kinds ([`DeviceEntry::kind`]).
pub mod device_kind {
    /// A serial NMEA GPS receiver.
    pub const GPS: u8 = 1;
    /// A recorded NMEA log replayed in place of a receiver.
    pub const GPS_REPLAY: u8 = 2;
    /// A sonar rangefinder on its own serial port.
    pub const SONAR: u8 = 3;
    /// A microcontroller bridge timing chained sonars.
    pub const SONAR_BRIDGE: u8 = 4;
    /// A camera.
    pub const CAMERA: u8 = 5;

    /// Machine name of a kind code.
    pub fn name(kind: u8) -> &'static str {
        match kind {
            GPS => "gps",
            GPS_REPLAY => "gps-replay",
            SONAR => "sonar",
            SONAR_BRIDGE => "sonar-bridge",
            CAMERA => "camera",
            _ => "unknown",
        }
    }
}

/// Device states ([`DeviceEntry::state`]).
pub mod device_state {
    /// The device path does not exist (unplugged, not yet enumerated).
    pub const ABSENT: u8 = 0;
    /// Opened, nothing received yet.
    pub const OPEN: u8 = 1;
    /// Opened and delivering data.
    pub const RECEIVING: u8 = 2;
    /// Opened, but silent for longer than its staleness timeout.
    pub const STALE: u8 = 3;
    /// Exists but cannot be opened or read (permissions, busy, I/O error); see `last_error`.
    pub const ERROR: u8 = 4;

    /// Machine name of a state code.
    pub fn name(state: u8) -> &'static str {
        match state {
            ABSENT => "absent",
            OPEN => "open",
            RECEIVING => "receiving",
            STALE => "stale",
            ERROR => "error",
            _ => "unknown",
        }
    }
}

/// What the daemon could do to make a serial port's driver deliver bytes at once
/// ([`DeviceEntry::low_latency`]).
pub mod low_latency {
    /// Not a serial port, or not opened yet.
    pub const NOT_SERIAL: u8 = 0;
    /// `ASYNC_LOW_LATENCY` set through `TIOCSSERIAL`, and read back.
    pub const SET: u8 = 1;
    /// The driver has no such setting (a pty, and USB bridges such as CP210x or PL2303).
    pub const UNSUPPORTED: u8 = 2;
    /// The driver refused it.
    pub const REFUSED: u8 = 3;

    /// Machine name of a code; `None` for [`NOT_SERIAL`].
    pub fn name(code: u8) -> Option<&'static str> {
        match code {
            SET => Some("set"),
            UNSUPPORTED => Some("unsupported"),
            REFUSED => Some("refused"),
            _ => None,
        }
    }
}

/// Capacity of [`DeviceEntry::name`].
pub const DEVICE_NAME_LEN: usize = 32;
/// Capacity of [`DeviceEntry::path`].
pub const DEVICE_PATH_LEN: usize = 128;
/// Capacity of [`DeviceEntry::last_error`].
pub const DEVICE_ERROR_LEN: usize = 160;
/// How many devices one [`DeviceStatus`] can carry.
pub const MAX_DEVICES: usize = 16;

/// One device's state and counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::DeviceEntry")]
pub struct DeviceEntry {
    /// Bytes read from the device since the daemon started.
    pub bytes: u64,
    /// Sentences (or readings, or frames) that passed framing, checksum and parsing.
    pub sentences_good: u64,
    /// Sentences rejected for a missing or wrong checksum.
    pub checksum_failures: u64,
    /// Sentences rejected as malformed (framing, length, non-printable bytes, too few fields).
    pub malformed: u64,
    /// Valid sentences of types the daemon does not use (counted and skipped).
    pub ignored: u64,
    /// How many times the device was (re)opened after the first open.
    pub reconnects: u64,
    /// CLOCK_MONOTONIC (ns) of the last byte received; 0 never.
    pub last_rx_mono_ns: u64,
    /// CLOCK_MONOTONIC (ns) when the device entered its current state.
    pub state_since_mono_ns: u64,
    /// CLOCK_MONOTONIC (ns) of `last_error`; 0 never.
    pub last_error_mono_ns: u64,
    /// A [`device_kind`] code.
    pub kind: u8,
    /// A [`device_state`] code.
    pub state: u8,
    /// For a serial port, a [`low_latency`] code: whether the daemon could make its driver
    /// hand over bytes at once (`ASYNC_LOW_LATENCY`). In what was reserved space: the layout is
    /// unchanged.
    pub low_latency: u8,
    /// The latency timer of the USB serial bridge behind the port after the daemon opened it
    /// (an FTDI's, which buffers up to this long before sending, 16 ms by default), ms; 0 when
    /// it has none. In what was reserved space.
    pub latency_timer_ms: u8,
    /// Frames the driver dropped (gaps in a camera's V4L2 sequence numbers) since the daemon
    /// started; 0 for other devices. In what was reserved space: the layout is unchanged.
    pub frames_dropped: u32,
    /// Configured name (e.g. `gps`), UTF-8, NUL padded.
    pub name: [u8; DEVICE_NAME_LEN],
    /// Configured path (e.g. `/dev/serial/by-id/...`), UTF-8, NUL padded.
    pub path: [u8; DEVICE_PATH_LEN],
    /// The last error, e.g. `open /dev/ttyUSB0: No such file or directory`; empty when none.
    pub last_error: [u8; DEVICE_ERROR_LEN],
}

impl Default for DeviceEntry {
    fn default() -> Self {
        Self {
            bytes: 0,
            sentences_good: 0,
            checksum_failures: 0,
            malformed: 0,
            ignored: 0,
            reconnects: 0,
            last_rx_mono_ns: 0,
            state_since_mono_ns: 0,
            last_error_mono_ns: 0,
            kind: 0,
            state: device_state::ABSENT,
            low_latency: low_latency::NOT_SERIAL,
            latency_timer_ms: 0,
            frames_dropped: 0,
            name: [0; DEVICE_NAME_LEN],
            path: [0; DEVICE_PATH_LEN],
            last_error: [0; DEVICE_ERROR_LEN],
        }
    }
}

/// Every configured device, published on topic `devices` whenever one of them changes state
/// and at least once a second while counters move.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::DeviceStatus")]
pub struct DeviceStatus {
    /// Common header; `utc_ns` is unknown.
    pub header: Header,
    /// How many entries of `devices` are in use.
    pub count: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// The devices, in configuration order; entries past `count` are zeroed.
    pub devices: [DeviceEntry; MAX_DEVICES],
}

impl Default for DeviceStatus {
    fn default() -> Self {
        Self {
            header: Header::default(),
            count: 0,
            reserved: 0,
            devices: [DeviceEntry::default(); MAX_DEVICES],
        }
    }
}

impl DeviceStatus {
    /// The entries in use.
    pub fn entries(&self) -> &[DeviceEntry] {
        &self.devices[..(self.count as usize).min(MAX_DEVICES)]
    }
}

/// What the robot should do ([`Guidance::command`]).
pub mod guidance_command {
    /// Stop: position or heading unusable or stale, an obstacle inside the stop distance, or a
    /// blind sonar array configured to stop (see [`Guidance::reason`](crate::Guidance)). Zero,
    /// so that a zeroed sample means stop.
    pub const STOP: u8 = 0;
    /// Drive on: the heading error is inside the dead band.
    pub const FORWARD: u8 = 1;
    /// Turn left (`turn_rate_dps` < 0).
    pub const LEFT: u8 = 2;
    /// Turn right (`turn_rate_dps` > 0).
    pub const RIGHT: u8 = 3;
    /// The last waypoint of the route was reached.
    pub const ARRIVED: u8 = 4;
    /// Turning (or holding the turned course) left, away from an obstacle; at speed 0 (reason
    /// `OBSTACLE_STOP`), turning on the spot away from one that stayed inside the stop distance.
    pub const AVOID_LEFT: u8 = 5;
    /// Turning (or holding the turned course) right, away from an obstacle; at speed 0 (reason
    /// `OBSTACLE_STOP`), turning on the spot away from one that stayed inside the stop distance.
    pub const AVOID_RIGHT: u8 = 6;
    /// Navigation is paused (`umbractl pause`).
    pub const PAUSED: u8 = 7;
    /// No route is loaded.
    pub const NO_ROUTE: u8 = 8;

    /// Machine name of a command code, as `umbractl` prints it.
    pub fn name(code: u8) -> &'static str {
        match code {
            STOP => "stop",
            FORWARD => "forward",
            LEFT => "left",
            RIGHT => "right",
            ARRIVED => "arrived",
            AVOID_LEFT => "avoid_left",
            AVOID_RIGHT => "avoid_right",
            PAUSED => "paused",
            NO_ROUTE => "no_route",
            _ => "unknown",
        }
    }
}

/// Why the robot stops, slows or avoids ([`Guidance::reason`]).
pub mod guidance_reason {
    /// Nothing holds the robot back.
    pub const NONE: u8 = 0;
    /// No usable position: no fix, or the GPS gate refuses it.
    pub const NO_POSITION: u8 = 1;
    /// The last position is older than the guidance allows (or the receiver went silent).
    pub const STALE_POSITION: u8 = 2;
    /// No usable true heading: no compass with a known declination, and too slow for the course
    /// over ground.
    pub const NO_HEADING: u8 = 3;
    /// An obstacle inside the stop distance.
    pub const OBSTACLE_STOP: u8 = 4;
    /// An obstacle inside the caution distance: avoiding it.
    pub const OBSTACLE_CAUTION: u8 = 5;
    /// The sonar array is blind or degraded (or silent): slowed or stopped as configured.
    pub const SONAR_BLIND: u8 = 6;
    /// Navigation is paused.
    pub const PAUSED: u8 = 7;
    /// The route is done.
    pub const ROUTE_DONE: u8 = 8;
    /// Moving on, slowed, by a degraded position (source `gps_degraded`) whose 95% error
    /// fits the route's corridor.
    pub const DEGRADED_POSITION: u8 = 9;

    /// Machine name of a reason code, as `umbractl` prints it.
    pub fn name(code: u8) -> &'static str {
        match code {
            NONE => "none",
            NO_POSITION => "no_position",
            STALE_POSITION => "stale_position",
            NO_HEADING => "no_heading",
            OBSTACLE_STOP => "obstacle_stop",
            OBSTACLE_CAUTION => "obstacle_caution",
            SONAR_BLIND => "sonar_blind",
            PAUSED => "paused",
            ROUTE_DONE => "route_done",
            DEGRADED_POSITION => "degraded_position",
            _ => "unknown",
        }
    }
}

/// Where the heading guidance steers by came from ([`Guidance::heading_source`]).
pub mod heading_source {
    /// No usable heading.
    pub const NONE: u8 = 0;
    /// The receiver's compass: HDT, or HDG made true with its variation (or the configured
    /// declination).
    pub const HDG: u8 = 1;
    /// RMC course over ground, used while moving faster than the configured speed.
    pub const COG: u8 = 2;
    /// The fused heading.
    pub const FUSED: u8 = 3;

    /// Machine name of a source code, as `umbractl` prints it.
    pub fn name(code: u8) -> &'static str {
        match code {
            NONE => "none",
            HDG => "hdg",
            COG => "cog",
            FUSED => "fused",
            _ => "unknown",
        }
    }
}

/// Bytes of a waypoint name on the bus (UTF-8, NUL-padded; longer names are cut at a character
/// boundary).
pub const WAYPOINT_NAME_BYTES: usize = 32;

/// What the robot should do next, for the motor controller. Published on topic `guidance` after
/// every position, heading or obstacle update and after every control request that changes the
/// route (`header.mono_ns`: the update's time; `utc_ns`: the fix's UTC time when known).
/// Angles are degrees, true north, clockwise; unknown numbers are NaN.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::Guidance")]
pub struct Guidance {
    /// Common header.
    pub header: Header,
    /// Turn rate to command, degrees per second, positive = turn right (clockwise seen from
    /// above); 0 when driving straight or stopped.
    pub turn_rate_dps: f64,
    /// Suggested speed, m/s; 0 to stop.
    pub speed_mps: f64,
    /// Signed smallest angle from the heading to the course being steered, degrees in
    /// (-180, 180], positive = turn right; NaN without heading or target.
    pub heading_error_deg: f64,
    /// The true heading steered by, degrees in [0, 360); NaN when none.
    pub heading_deg: f64,
    /// Bearing from the position to the active waypoint, degrees true in [0, 360), on WGS84
    /// (local ENU); NaN when unknown.
    pub bearing_deg: f64,
    /// Distance to the active waypoint, m, on WGS84 (local ENU); NaN when unknown.
    pub distance_m: f64,
    /// Signed distance from the leg (from where it started to the active waypoint), m,
    /// positive = the robot is right of it; NaN when unknown.
    pub cross_track_m: f64,
    /// CLOCK_MONOTONIC (ns) of the fix the position came from, 0 when none.
    pub fix_mono_ns: u64,
    /// Index of the active waypoint in the route (from 0), -1 when none.
    pub waypoint_index: i32,
    /// Waypoints in the route (when following the receiver's route: destinations seen so
    /// far).
    pub waypoint_count: u32,
    /// A [`guidance_command`] code.
    pub command: u8,
    /// A [`heading_source`] code.
    pub heading_source: u8,
    /// A [`guidance_reason`] code.
    pub reason: u8,
    /// Reserved, zero.
    pub reserved: [u8; 5],
    /// The active waypoint's name ([`crate::fixed_str`]); empty when it has none.
    pub waypoint_name: [u8; WAYPOINT_NAME_BYTES],
}

impl Default for Guidance {
    fn default() -> Self {
        Self {
            header: Header::default(),
            turn_rate_dps: 0.0,
            speed_mps: 0.0,
            heading_error_deg: f64::NAN,
            heading_deg: f64::NAN,
            bearing_deg: f64::NAN,
            distance_m: f64::NAN,
            cross_track_m: f64::NAN,
            fix_mono_ns: 0,
            waypoint_index: -1,
            waypoint_count: 0,
            command: guidance_command::STOP,
            heading_source: heading_source::NONE,
            reason: guidance_reason::NONE,
            reserved: [0; 5],
            waypoint_name: [0; WAYPOINT_NAME_BYTES],
        }
    }
}

/// Wheel odometry from the motor controller (or the simulator): what the wheels say the robot
/// did, with the errors wheels have (slip, a scale error, a slow yaw drift). An input topic:
/// the daemon subscribes to it.
///
/// `header.mono_ns`: when the wheel encoders were read. The travel fields are cumulative from
/// the publisher's start, so a lost sample loses nothing; the rates are over the last interval.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::Odometry")]
pub struct Odometry {
    /// Common header.
    pub header: Header,
    /// Distance the left wheel has rolled since the start, m (forward positive).
    pub left_m: f64,
    /// Distance the right wheel has rolled since the start, m (forward positive).
    pub right_m: f64,
    /// Forward speed over the last interval, m/s.
    pub speed_mps: f64,
    /// Turn rate over the last interval, degrees per second, positive = right (clockwise seen
    /// from above).
    pub yaw_rate_dps: f64,
    /// The distance between the wheels the rates assume, m.
    pub track_width_m: f64,
}

impl Default for Odometry {
    fn default() -> Self {
        Self {
            header: Header::default(),
            left_m: 0.0,
            right_m: 0.0,
            speed_mps: f64::NAN,
            yaw_rate_dps: f64::NAN,
            track_width_m: f64::NAN,
        }
    }
}

/// Inertial samples from an IMU on the robot (the motor controller's, or the simulator's): the
/// body's turn rates and the specific force its accelerometers feel. An input topic: the daemon
/// subscribes to it.
///
/// Body frame per ROS REP 103: x forward, y left, z up; rates anticlockwise positive about each
/// axis (a left turn is a positive `rate_z_dps`, the opposite sign of
/// [`Odometry::yaw_rate_dps`]). The accelerations are specific force as ROS `sensor_msgs/Imu`
/// gives it, gravity included: a robot at rest on level ground reads about +9.81 m/s² on z.
/// NaN: the axis is not measured. `header.mono_ns`: when the sample was taken.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::Imu")]
pub struct Imu {
    /// Common header.
    pub header: Header,
    /// Turn rate about the body's x axis (forward; roll), degrees per second.
    pub rate_x_dps: f64,
    /// Turn rate about the body's y axis (left; pitch), degrees per second.
    pub rate_y_dps: f64,
    /// Turn rate about the body's z axis (up; yaw), degrees per second, positive = left
    /// (anticlockwise seen from above).
    pub rate_z_dps: f64,
    /// Specific force along the body's x axis, m/s².
    pub accel_x_mps2: f64,
    /// Specific force along the body's y axis, m/s².
    pub accel_y_mps2: f64,
    /// Specific force along the body's z axis, m/s² (gravity included).
    pub accel_z_mps2: f64,
}

impl Default for Imu {
    fn default() -> Self {
        Self {
            header: Header::default(),
            rate_x_dps: f64::NAN,
            rate_y_dps: f64::NAN,
            rate_z_dps: f64::NAN,
            accel_x_mps2: f64::NAN,
            accel_y_mps2: f64::NAN,
            accel_z_mps2: f64::NAN,
        }
    }
}

/// The simulator's ground truth: where the simulated robot really is, beside what the daemon
/// publishes. Published only by `umbra-sim`, on its own topic.
///
/// `header.mono_ns`: the simulation time the pose is for, on the daemon's clock.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::SimTruth")]
pub struct SimTruth {
    /// Common header.
    pub header: Header,
    /// Simulated seconds since the run started.
    pub sim_time_s: f64,
    /// True position, degrees (WGS84).
    pub lat_deg: f64,
    /// True position, degrees (WGS84).
    pub lon_deg: f64,
    /// True position, m above the ellipsoid.
    pub alt_hae_m: f64,
    /// True position in the scenario's local frame, m east of its datum.
    pub east_m: f64,
    /// m north of the datum.
    pub north_m: f64,
    /// m up from the datum.
    pub up_m: f64,
    /// True heading, degrees true in [0, 360).
    pub heading_deg: f64,
    /// True forward speed, m/s.
    pub speed_mps: f64,
    /// True turn rate, degrees per second, positive = right.
    pub turn_rate_dps: f64,
    /// Distance from the robot's footprint to the nearest obstacle, m; infinite when there
    /// is none.
    pub clearance_m: f64,
    /// Collisions so far.
    pub collisions: u32,
    /// The shadow zone the antenna is in (index in the scenario), -1 when in the open.
    pub zone: i32,
}

impl Default for SimTruth {
    fn default() -> Self {
        Self {
            header: Header::default(),
            sim_time_s: 0.0,
            lat_deg: f64::NAN,
            lon_deg: f64::NAN,
            alt_hae_m: f64::NAN,
            east_m: f64::NAN,
            north_m: f64::NAN,
            up_m: f64::NAN,
            heading_deg: f64::NAN,
            speed_mps: f64::NAN,
            turn_rate_dps: f64::NAN,
            clearance_m: f64::INFINITY,
            collisions: 0,
            zone: -1,
        }
    }
}

/// Where [`Position`] comes from.
pub mod position_source {
    /// No usable position: guidance stops.
    pub const NONE: u8 = 0;
    /// The GPS receiver, usable per the quality gate, fused with everything else.
    pub const GPS: u8 = 1;
    /// GPS unusable; at least one laser-visual plane matched to a known surface in the last
    /// 0.5 s corrects the position.
    pub const LASER_VISUAL: u8 = 2;
    /// Neither: the motion model and the wheel odometry (and a gyro, where one is given)
    /// carry the position, within the configured time and covariance bounds. Also while the
    /// planes taken constrain no horizontal direction (a deck's underside alone).
    pub const DEAD_RECKONING: u8 = 3;
    /// The position was lost (it would be `NONE`), and fixes the quality gate refuses but
    /// whose error the receiver states are taken with that error: a position good to its
    /// covariance, which guidance steers by only while it fits the route's corridor.
    pub const GPS_DEGRADED: u8 = 4;

    /// Machine name of a source code, as `umbractl` prints it.
    pub fn name(code: u8) -> &'static str {
        match code {
            NONE => "none",
            GPS => "gps",
            LASER_VISUAL => "laser_visual",
            DEAD_RECKONING => "dead_reckoning",
            GPS_DEGRADED => "gps_degraded",
            _ => "unknown",
        }
    }
}

/// The fused position: one estimate from GPS, laser-visual planes, wheel odometry and a motion
/// model, published on topic `position` after every update and at a steady rate in between.
///
/// `header.mono_ns`: the time the estimate is for; `utc_ns`: that time in UTC once a GPS fix
/// has tied the two clocks, else [`crate::UTC_UNKNOWN`]. The local frame is east-north-up on
/// WGS84 around the datum (`datum_*`): configured, or the first usable fix. Angles are
/// degrees; heading is true, clockwise from north; roll right side down, pitch nose up
/// positive. Covariances are ENU, m² (ROS convention). Unknown numbers are NaN: before the
/// first usable fix everything but the header and the counters is.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::Position")]
pub struct Position {
    /// Common header.
    pub header: Header,
    /// Degrees (WGS84).
    pub lat_deg: f64,
    /// Degrees (WGS84).
    pub lon_deg: f64,
    /// Metres above the WGS84 ellipsoid.
    pub alt_hae_m: f64,
    /// Metres east of the datum.
    pub east_m: f64,
    /// Metres north of the datum.
    pub north_m: f64,
    /// Metres up from the datum.
    pub up_m: f64,
    /// Velocity east, m/s.
    pub vel_east_mps: f64,
    /// Velocity north, m/s.
    pub vel_north_mps: f64,
    /// Heading, degrees true in [0, 360).
    pub heading_deg: f64,
    /// Roll, degrees, right side down positive.
    pub roll_deg: f64,
    /// Pitch, degrees, nose up positive.
    pub pitch_deg: f64,
    /// Horizontal position covariance `[ee, en, nn]`, m².
    pub cov_en_m2: [f64; 3],
    /// Variance of `up_m`, m².
    pub var_up_m2: f64,
    /// Variance of `heading_deg`, deg².
    pub var_heading_deg2: f64,
    /// Seconds since the last GPS fix the filter took (NaN: none yet).
    pub age_gps_s: f64,
    /// Seconds since the last laser-visual plane the filter took (NaN: none yet).
    pub age_laser_s: f64,
    /// Seconds since the last odometry sample the filter took (NaN: none yet).
    pub age_odometry_s: f64,
    /// The datum of the local frame, degrees (NaN until it is set).
    pub datum_lat_deg: f64,
    /// The datum, degrees.
    pub datum_lon_deg: f64,
    /// The datum, m above the ellipsoid.
    pub datum_alt_hae_m: f64,
    /// The part of the GPS offset still being blended out after GPS returned, m (0 when none).
    pub gps_blend_m: f64,
    /// Plane observations matched to a surface and taken, since the start.
    pub planes_matched: u32,
    /// Plane observations refused: no surface, an ambiguous match, or the innovation gate.
    pub planes_rejected: u32,
    /// GPS fixes the innovation gate refused, since the start.
    pub gps_rejected: u32,
    /// Source changes since the start.
    pub transitions: u32,
    /// Surfaces registered from the robot's own pose (not in the configured map).
    pub surfaces_registered: u32,
    /// A [`position_source`] code.
    pub source: u8,
    /// 1 when the position may be steered by (`source` is not `none`).
    pub usable: u8,
    /// How many horizontal directions (0, 1 or 2) the planes taken in the last second
    /// constrain: 0 for none or a deck's underside alone, 1 for one wall or parallel faces,
    /// 2 for faces at an angle to each other. GPS is not counted.
    pub constrained_axes: u8,
    /// Reserved, 0.
    pub reserved: u8,
}

impl Default for Position {
    fn default() -> Self {
        Self {
            header: Header::default(),
            lat_deg: f64::NAN,
            lon_deg: f64::NAN,
            alt_hae_m: f64::NAN,
            east_m: f64::NAN,
            north_m: f64::NAN,
            up_m: f64::NAN,
            vel_east_mps: f64::NAN,
            vel_north_mps: f64::NAN,
            heading_deg: f64::NAN,
            roll_deg: f64::NAN,
            pitch_deg: f64::NAN,
            cov_en_m2: [f64::NAN; 3],
            var_up_m2: f64::NAN,
            var_heading_deg2: f64::NAN,
            age_gps_s: f64::NAN,
            age_laser_s: f64::NAN,
            age_odometry_s: f64::NAN,
            datum_lat_deg: f64::NAN,
            datum_lon_deg: f64::NAN,
            datum_alt_hae_m: f64::NAN,
            gps_blend_m: 0.0,
            planes_matched: 0,
            planes_rejected: 0,
            gps_rejected: 0,
            transitions: 0,
            surfaces_registered: 0,
            source: position_source::NONE,
            usable: 0,
            constrained_axes: 0,
            reserved: 0,
        }
    }
}

/// A simulator's clock, for a daemon run in lockstep with it (`[clock] lockstep = true`): the
/// daemon's time is `now_ns`, and it moves only when the simulator publishes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::SimClock")]
pub struct SimClock {
    /// Common header (`mono_ns` = `now_ns`).
    pub header: Header,
    /// The simulated time, ns, on the daemon's time base.
    pub now_ns: u64,
}

/// A lockstep daemon's answer to the simulator's clock: everything up to `now_ns` is done (the
/// core's deadlines, and every device thread's timers: housekeeping, reopening, triggers).
/// Published after every step of the daemon's core, only in lockstep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("umbra::v2::SimAck")]
pub struct SimAck {
    /// Common header.
    pub header: Header,
    /// The clock the core has stepped its deadlines to, ns.
    pub now_ns: u64,
    /// Bytes read from every serial device and stepped by the core, in all.
    pub serial_bytes: u64,
    /// Camera frames the core has stepped, in all.
    pub frames: u64,
    /// Odometry samples the core has stepped, in all.
    pub odometry: u64,
    /// Serial ports found broken (a read error, end of file, a vanished path) and stepped by
    /// the core, in all.
    pub ports_lost: u64,
    /// Which devices are open (`open`, `receiving` or `stale`), by their place in the
    /// `devices` topic: bit i for device i (the first 64).
    pub devices_open: u64,
    /// IMU samples the core has stepped, in all (last, so the fields before it keep their
    /// places).
    pub imu: u64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of};

    // The layouts are read by other languages: pin them.
    #[test]
    fn header_layout() {
        assert_eq!(size_of::<Header>(), 32);
        assert_eq!(offset_of!(Header, seq), 8);
        assert_eq!(offset_of!(Header, mono_ns), 16);
        assert_eq!(offset_of!(Header, utc_ns), 24);
    }

    #[test]
    fn gps_fix_layout() {
        assert_eq!(align_of::<GpsFix>(), 8);
        assert_eq!(offset_of!(GpsFix, fix_mono_ns), 32);
        assert_eq!(offset_of!(GpsFix, lat_deg), 40);
        assert_eq!(offset_of!(GpsFix, position_covariance_m2), 152);
        assert_eq!(offset_of!(GpsFix, sats_used), 224);
        assert_eq!(offset_of!(GpsFix, unusable_reason), 228);
        assert_eq!(offset_of!(GpsFix, mode), 230);
        assert_eq!(offset_of!(GpsFix, covariance_type), 233);
        assert_eq!(size_of::<GpsFix>(), 240);
    }

    #[test]
    fn device_layout() {
        assert_eq!(offset_of!(DeviceEntry, kind), 72);
        assert_eq!(offset_of!(DeviceEntry, low_latency), 74);
        assert_eq!(offset_of!(DeviceEntry, latency_timer_ms), 75);
        assert_eq!(offset_of!(DeviceEntry, frames_dropped), 76);
        assert_eq!(offset_of!(DeviceEntry, name), 80);
        assert_eq!(offset_of!(DeviceEntry, path), 112);
        assert_eq!(offset_of!(DeviceEntry, last_error), 240);
        assert_eq!(size_of::<DeviceEntry>(), 400);
        assert_eq!(offset_of!(DeviceStatus, devices), 40);
        assert_eq!(size_of::<DeviceStatus>(), 40 + 16 * 400);
        assert_eq!(offset_of!(Guidance, turn_rate_dps), 32);
        assert_eq!(offset_of!(Guidance, cross_track_m), 80);
        assert_eq!(offset_of!(Guidance, fix_mono_ns), 88);
        assert_eq!(offset_of!(Guidance, waypoint_index), 96);
        assert_eq!(offset_of!(Guidance, command), 104);
        assert_eq!(offset_of!(Guidance, waypoint_name), 112);
        assert_eq!(size_of::<Guidance>(), 144);
    }

    #[test]
    fn position_layout() {
        assert_eq!(align_of::<Position>(), 8);
        assert_eq!(offset_of!(Position, lat_deg), 32);
        assert_eq!(offset_of!(Position, east_m), 56);
        assert_eq!(offset_of!(Position, vel_east_mps), 80);
        assert_eq!(offset_of!(Position, heading_deg), 96);
        assert_eq!(offset_of!(Position, pitch_deg), 112);
        assert_eq!(offset_of!(Position, cov_en_m2), 120);
        assert_eq!(offset_of!(Position, var_up_m2), 144);
        assert_eq!(offset_of!(Position, var_heading_deg2), 152);
        assert_eq!(offset_of!(Position, age_gps_s), 160);
        assert_eq!(offset_of!(Position, age_odometry_s), 176);
        assert_eq!(offset_of!(Position, datum_lat_deg), 184);
        assert_eq!(offset_of!(Position, datum_alt_hae_m), 200);
        assert_eq!(offset_of!(Position, gps_blend_m), 208);
        assert_eq!(offset_of!(Position, planes_matched), 216);
        assert_eq!(offset_of!(Position, planes_rejected), 220);
        assert_eq!(offset_of!(Position, gps_rejected), 224);
        assert_eq!(offset_of!(Position, transitions), 228);
        assert_eq!(offset_of!(Position, surfaces_registered), 232);
        assert_eq!(offset_of!(Position, source), 236);
        assert_eq!(offset_of!(Position, usable), 237);
        assert_eq!(offset_of!(Position, constrained_axes), 238);
        assert_eq!(offset_of!(Position, reserved), 239);
        assert_eq!(size_of::<Position>(), 240);
    }

    #[test]
    fn position_source_names_every_code() {
        let named: Vec<(u8, &str)> = (0..=u8::MAX)
            .map(|code| (code, position_source::name(code)))
            .filter(|&(_, name)| name != "unknown")
            .collect();
        assert_eq!(
            named,
            [
                (position_source::NONE, "none"),
                (position_source::GPS, "gps"),
                (position_source::LASER_VISUAL, "laser_visual"),
                (position_source::DEAD_RECKONING, "dead_reckoning"),
                (position_source::GPS_DEGRADED, "gps_degraded"),
            ]
        );
    }

    #[test]
    fn position_defaults_say_nothing_is_known() {
        // A zeroed source is `none`: a zeroed sample is not steered by.
        assert_eq!(position_source::NONE, 0);
        let p = Position::default();
        assert_eq!((p.source, p.usable), (position_source::NONE, 0));
        assert_eq!(p.header.utc_ns, UTC_UNKNOWN);
        assert!(p.lat_deg.is_nan() && p.heading_deg.is_nan() && p.age_gps_s.is_nan());
        assert!(p.cov_en_m2.iter().all(|v| v.is_nan()));
        assert_eq!((p.planes_matched, p.transitions), (0, 0));
    }

    #[test]
    fn a_zeroed_guidance_means_stop() {
        assert_eq!(guidance_command::STOP, 0);
        assert_eq!(guidance_command::name(0), "stop");
        assert_eq!(
            guidance_command::name(guidance_command::NO_ROUTE),
            "no_route"
        );
        assert_eq!(
            guidance_reason::name(guidance_reason::ROUTE_DONE),
            "route_done"
        );
        assert_eq!(heading_source::name(heading_source::COG), "cog");
        assert_eq!(guidance_command::name(200), "unknown");
        let g = Guidance::default();
        assert_eq!((g.waypoint_index, g.command), (-1, guidance_command::STOP));
        assert!(g.bearing_deg.is_nan() && g.heading_deg.is_nan());
    }

    #[test]
    fn defaults_say_nothing_is_known() {
        let fix = GpsFix::default();
        assert!(fix.lat_deg.is_nan() && fix.hdop.is_nan());
        assert_eq!(fix.usable, 0);
        assert_eq!(fix.unusable_reason, reason::NO_DATA);
        assert_eq!(fix.header.utc_ns, UTC_UNKNOWN);
        assert_eq!(fix.header.schema_version, SCHEMA_VERSION);
        assert!(fix.position_covariance_m2.iter().all(|v| v.is_nan()));
    }

    #[test]
    fn code_names() {
        assert_eq!(reason::name(reason::SETTLING), "settling");
        assert_eq!(reason::name(999), "unknown");
        assert_eq!(device_state::name(device_state::STALE), "stale");
        assert_eq!(device_kind::name(device_kind::GPS_REPLAY), "gps-replay");
        assert_eq!(fix_mode::name(fix_mode::FIX_3D), "3D");
    }

    #[test]
    fn obstacle_layout() {
        assert_eq!(size_of::<SonarEntry>(), 24);
        assert_eq!(offset_of!(SonarEntry, raw_value), 16);
        assert_eq!(offset_of!(SonarEntry, id), 20);
        assert_eq!(offset_of!(SonarEntry, stuck), 23);
        assert_eq!(size_of::<ObstacleSector>(), 16);
        assert_eq!(offset_of!(ObstacleSector, nearest_sensor), 8);
        assert_eq!(offset_of!(ObstacleSector, blind), 12);
        assert_eq!(align_of::<ObstacleState>(), 8);
        assert_eq!(offset_of!(ObstacleState, cycle), 32);
        assert_eq!(offset_of!(ObstacleState, caution_m), 40);
        assert_eq!(offset_of!(ObstacleState, nearest_range_m), 56);
        assert_eq!(offset_of!(ObstacleState, nearest_y_m), 80);
        assert_eq!(offset_of!(ObstacleState, sectors), 88);
        assert_eq!(offset_of!(ObstacleState, sensors), 136);
        assert_eq!(offset_of!(ObstacleState, flags), 328);
        assert_eq!(offset_of!(ObstacleState, nearest_sensor), 330);
        assert_eq!(offset_of!(ObstacleState, sensor_count), 332);
        assert_eq!(offset_of!(ObstacleState, reserved), 335);
        assert_eq!(size_of::<ObstacleState>(), 336);
    }

    #[test]
    fn plane_layout() {
        assert_eq!(size_of::<PlaneSpot>(), 56);
        assert_eq!(offset_of!(PlaneSpot, u), 24);
        assert_eq!(offset_of!(PlaneSpot, residual_mm), 40);
        assert_eq!(offset_of!(PlaneSpot, laser), 48);
        assert_eq!(offset_of!(PlaneSpot, inlier), 52);
        assert_eq!(align_of::<PlaneObservation>(), 8);
        assert_eq!(offset_of!(PlaneObservation, frame_mono_ns), 32);
        assert_eq!(offset_of!(PlaneObservation, processing_ns), 40);
        assert_eq!(offset_of!(PlaneObservation, distance_mm), 48);
        assert_eq!(offset_of!(PlaneObservation, normal), 64);
        assert_eq!(offset_of!(PlaneObservation, theta_x_deg), 88);
        assert_eq!(offset_of!(PlaneObservation, sigma_theta_y_deg), 120);
        assert_eq!(offset_of!(PlaneObservation, body_normal), 128);
        assert_eq!(offset_of!(PlaneObservation, body_perpendicular_mm), 152);
        assert_eq!(offset_of!(PlaneObservation, spots), 160);
        assert_eq!(offset_of!(PlaneObservation, camera_id), 608);
        assert_eq!(offset_of!(PlaneObservation, refusal_laser), 612);
        assert_eq!(offset_of!(PlaneObservation, refusal_reason), 616);
        assert_eq!(offset_of!(PlaneObservation, ok), 618);
        assert_eq!(offset_of!(PlaneObservation, spot_count), 619);
        assert_eq!(offset_of!(PlaneObservation, reserved), 620);
        assert_eq!(size_of::<PlaneObservation>(), 624);
    }

    #[test]
    fn plane_defaults_say_nothing_is_known() {
        let obs = PlaneObservation::default();
        assert_eq!(obs.ok, 0);
        assert!(obs.distance_mm.is_nan() && obs.normal.iter().all(|v| v.is_nan()));
        assert_eq!(obs.refusal_laser, -1);
        assert_eq!(obs.header.utc_ns, UTC_UNKNOWN);
        assert!(obs.entries().is_empty());
        assert!(obs
            .spots
            .iter()
            .all(|s| s.u.is_nan() && s.reserved == [0; 3]));
        assert_eq!(
            plane_refusal::name(plane_refusal::GRAZING_INCIDENCE),
            "grazing_incidence"
        );
        assert_eq!(plane_refusal::name(999), "unknown");
    }

    #[test]
    fn camera_frame_layout() {
        assert_eq!(align_of::<CameraFrame>(), 8);
        assert_eq!(offset_of!(CameraFrame, camera_id), 32);
        assert_eq!(offset_of!(CameraFrame, width), 36);
        assert_eq!(offset_of!(CameraFrame, height), 40);
        assert_eq!(offset_of!(CameraFrame, stride), 44);
        assert_eq!(offset_of!(CameraFrame, byte_len), 48);
        assert_eq!(offset_of!(CameraFrame, format), 52);
        assert_eq!(offset_of!(CameraFrame, flags), 56);
        assert_eq!(offset_of!(CameraFrame, reserved), 57);
        assert_eq!(offset_of!(CameraFrame, data), 64);
        assert_eq!(size_of::<CameraFrame>(), 64 + 1280 * 720 * 2);
        assert_eq!(frame_format::name(frame_format::YUYV), "yuyv");
        assert_eq!(frame_format::bytes_per_pixel(frame_format::RGB8), Some(3));
        assert_eq!(frame_format::bytes_per_pixel(0), None);
    }

    #[test]
    fn imu_layout() {
        assert_eq!(align_of::<Imu>(), 8);
        assert_eq!(offset_of!(Imu, rate_x_dps), 32);
        assert_eq!(offset_of!(Imu, rate_y_dps), 40);
        assert_eq!(offset_of!(Imu, rate_z_dps), 48);
        assert_eq!(offset_of!(Imu, accel_x_mps2), 56);
        assert_eq!(offset_of!(Imu, accel_y_mps2), 64);
        assert_eq!(offset_of!(Imu, accel_z_mps2), 72);
        assert_eq!(size_of::<Imu>(), 80);
        let imu = Imu::default();
        assert!([imu.rate_x_dps, imu.rate_y_dps, imu.rate_z_dps]
            .iter()
            .all(|v| v.is_nan()));
        assert!([imu.accel_x_mps2, imu.accel_y_mps2, imu.accel_z_mps2]
            .iter()
            .all(|v| v.is_nan()));
        assert_eq!(imu.header.utc_ns, UTC_UNKNOWN);
    }

    #[test]
    fn sim_ack_layout() {
        assert_eq!(offset_of!(SimAck, now_ns), 32);
        assert_eq!(offset_of!(SimAck, serial_bytes), 40);
        assert_eq!(offset_of!(SimAck, frames), 48);
        assert_eq!(offset_of!(SimAck, odometry), 56);
        assert_eq!(offset_of!(SimAck, ports_lost), 64);
        assert_eq!(offset_of!(SimAck, devices_open), 72);
        assert_eq!(offset_of!(SimAck, imu), 80);
        assert_eq!(size_of::<SimAck>(), 88);
    }

    #[test]
    fn obstacle_defaults_say_nothing_is_known() {
        let state = ObstacleState::default();
        assert!(state.nearest_range_m.is_nan() && state.caution_m.is_nan());
        assert_eq!((state.nearest_sensor, state.nearest_sector), (-1, -1));
        assert!(state.entries().is_empty());
        assert!(state
            .sectors
            .iter()
            .all(|s| s.nearest_m.is_nan() && s.nearest_sensor == -1));
        assert!(state
            .sensors
            .iter()
            .all(|s| s.validity == sonar_validity::MISSING && s.age_ns == -1));
    }

    #[test]
    fn obstacle_flag_names() {
        let flags = obstacle_flags::STOP | obstacle_flags::DEGRADED | obstacle_flags::OVERRUN;
        let names: Vec<_> = obstacle_flags::names(flags | 1 << 12).collect();
        assert_eq!(names, ["stop", "degraded", "overrun"]);
        assert_eq!(sonar_validity::name(sonar_validity::TOO_CLOSE), "too_close");
        assert_eq!(obstacle_level::name(obstacle_level::STOP), "stop");
        assert_eq!(sector::name(sector::RIGHT), "right");
    }
}
