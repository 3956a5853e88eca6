//! Scenario files: the TOML description of a simulated world and robot ([`Scenario`]), their
//! parsing and their validation. The format is documented for users in
//! `config/scenarios/README.md`.
//!
//! Frames: every position in a scenario is in the local east-north-up (ENU) frame whose
//! origin is `[datum]` (metres east, north and up of it, through [`umbrad::sim_api::geo::EnuFrame`]);
//! sensor mounts are in the robot's body frame (x forward, y left, z up, metres from the
//! reference point, yaw degrees left positive); headings are degrees true, clockwise from
//! north.
//!
//! Errors: every refusal is a [`ScenarioError`] naming the file, the 1-based line and column
//! of the offending value (or key) and the key's path (`zone.0.polygon`, array elements by
//! their index from 0), `FILE:LINE:COL: key.path: message`. Syntax and type errors come from
//! the TOML parser's spans; semantic checks locate their key in the parsed document.
//!
//! Pure apart from [`Scenario::from_file`] reading its file.

use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::de::{self, DeserializeSeed, Unexpected, Visitor};
use serde::{Deserialize, Deserializer};
use toml::de::{DeArray, DeTable, DeValue};
use toml::Spanned;
use umbrad::sim_api::body::{Mount, MountForm};
use umbrad::sim_api::geo::{Enu, EnuFrame, Geodetic};
use umbrad::sim_api::laser::Rig;
use umbrad::sim_api::sonar::model::{self, ModelSpec};

use crate::gps::{GpsParams, MIN_REPORTED_ERROR_SCALE};

/// Most sonars a scenario can have: the daemon's array limit.
pub const MAX_SONARS: usize = umbrad::sim_api::sonar::MAX_SENSORS;

/// Longest sonar name, bytes: the daemon's (the `devices` topic's fixed name field).
pub const MAX_SONAR_NAME_LEN: usize = umbrad::sim_api::sonar::MAX_NAME_LEN;

/// Longest waypoint name, bytes: what the bus carries without cutting it.
pub const MAX_WAYPOINT_NAME_LEN: usize = umbra_msg::WAYPOINT_NAME_BYTES;

/// Farthest a waypoint may be from the datum, m: a scenario is a local world, and a waypoint
/// farther than this is nearly always a mistyped coordinate.
pub const MAX_WAYPOINT_DISTANCE_M: f64 = 10_000.0;

/// Most cameras a scenario can have: the daemon's limit.
pub const MAX_CAMERAS: usize = umbrad::sim_api::config::MAX_CAMERAS;

/// Longest camera name, bytes: the `devices` topic's fixed name field, as the daemon has it.
pub const MAX_CAMERA_NAME_LEN: usize = umbra_msg::DEVICE_NAME_LEN - 1;

/// Highest camera frame rate, frames per second: one frame per step of the world.
pub const MAX_CAMERA_FPS: f64 = 100.0;

/// How far from the robot's reference point a camera may be mounted, m (the daemon's limit).
pub const MAX_CAMERA_OFFSET_M: f64 = 100.0;

/// How far a sonar mount may lie outside the footprint, m.
pub const MOUNT_TOLERANCE_M: f64 = 0.005;

/// How far a structure's point may lie off its plane, m; also the distance under which
/// points count as collinear when the plane is chosen.
pub const PLANAR_TOLERANCE_M: f64 = 0.01;

/// Longest fixed offset a zone may give the fix (`bias_m`), m: multipath off buildings makes
/// metres to tens of metres, more is a mistyped value.
pub const MAX_ZONE_BIAS_M: f64 = 100.0;

/// Output rates a GPS receiver is run at, Hz.
pub const GPS_RATES_HZ: &[u32] = &[1, 2, 4, 5, 10];

/// Standard serial baud rates (the daemon's list).
pub const BAUD_RATES: &[u32] = &[
    1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600,
];

/// A scenario: the simulated world and robot, what goes wrong on the way, and what the run is
/// expected to achieve.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// The scenario's name; absent or empty in the file: the file's stem.
    #[serde(default)]
    pub name: String,
    /// What the scenario exercises, for people.
    #[serde(default)]
    pub description: Option<String>,
    /// Simulated time limit, s, > 0: the run ends here whatever the robot has done.
    pub duration_s: f64,
    /// Default seed of the run's randomness (a run given no seed uses it).
    #[serde(default)]
    pub seed: Option<u64>,
    /// `[datum]`: the origin of the ENU frame every position is in.
    pub datum: Datum,
    /// `[route]`: the waypoints the daemon is given.
    pub route: Route,
    /// `[robot]`: its start, motion limits, shape and odometry.
    pub robot: Robot,
    /// `[gps]`: the simulated receiver (and compass) in open sky, the very parameters of
    /// [`crate::gps::GpsSim`]. The file's rate is one of [`GPS_RATES_HZ`], its baud one of
    /// [`BAUD_RATES`], its satellites 4..=99 and its HDOP above 0 and at most 99.9.
    #[serde(default)]
    pub gps: GpsParams,
    /// `[[sonar]]`: the range sensors, at most [`MAX_SONARS`].
    #[serde(default)]
    pub sonar: Vec<Sonar>,
    /// `[[camera]]`: the laser-pointer cameras, at most [`MAX_CAMERAS`]; the daemon knows each
    /// by its index here as its camera id.
    #[serde(default)]
    pub camera: Vec<Camera>,
    /// `[[obstacle]]`: solid things on the ground the robot can hit and the sonars see.
    #[serde(default)]
    pub obstacle: Vec<Obstacle>,
    /// `[[structure]]`: planar surfaces (walls, a deck's underside, pier faces).
    #[serde(default)]
    pub structure: Vec<Structure>,
    /// `[[zone]]`: areas where GPS reception degrades.
    #[serde(default)]
    pub zone: Vec<Zone>,
    /// `[[fault]]`: device faults at set times.
    #[serde(default)]
    pub fault: Vec<Fault>,
    /// `[expect]`: what the run must achieve to pass; empty: nothing is checked.
    #[serde(default)]
    pub expect: Expect,
    /// `[daemon]`: settings laid over the configuration generated for the daemon, table by
    /// table (`[daemon.guidance] cruise_speed_mps = 1.2`, `[daemon.gps.gate] settle_s = 2.0`);
    /// the daemon's own keys and checks apply.
    #[serde(default)]
    pub daemon: toml::Table,
}

/// `[datum]`: the ENU frame's origin on WGS84 (`lat`, `lon`, `alt_m` above the ellipsoid),
/// the same table as the daemon's `[fusion] datum`, which `umbra-sim` sets from it.
pub use umbrad::sim_api::config::Datum;

/// `[route]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Route {
    /// `[[route.waypoint]]`: at least one, in the order they are driven.
    pub waypoint: Vec<Waypoint>,
}

/// `[[route.waypoint]]`: a waypoint given in ENU (`east_m` and `north_m`) or geodetic (`lat`
/// and `lon`) coordinates; a valid scenario has exactly one of the two pairs
/// ([`Waypoint::position`]).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// A name for the daemon's route and the run's report, at most [`MAX_WAYPOINT_NAME_LEN`]
    /// bytes.
    #[serde(default)]
    pub name: Option<String>,
    /// East of the datum, m.
    #[serde(default)]
    pub east_m: Option<f64>,
    /// North of the datum, m.
    #[serde(default)]
    pub north_m: Option<f64>,
    /// Latitude, degrees WGS84.
    #[serde(default)]
    pub lat: Option<f64>,
    /// Longitude, degrees WGS84.
    #[serde(default)]
    pub lon: Option<f64>,
    /// Arrival radius, m, > 0; absent: the daemon's default.
    #[serde(default)]
    pub radius_m: Option<f64>,
}

/// Where a waypoint is, as the file gives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WaypointPosition {
    /// East and north of the datum, m.
    Enu {
        /// East, m.
        east_m: f64,
        /// North, m.
        north_m: f64,
    },
    /// Latitude and longitude, degrees WGS84.
    Geodetic {
        /// Latitude, degrees.
        lat: f64,
        /// Longitude, degrees.
        lon: f64,
    },
}

impl Waypoint {
    /// The waypoint's position; `None` only for a waypoint without a complete pair, which a
    /// validated [`Scenario`] does not have.
    pub fn position(&self) -> Option<WaypointPosition> {
        match (self.east_m, self.north_m, self.lat, self.lon) {
            (Some(east_m), Some(north_m), None, None) => {
                Some(WaypointPosition::Enu { east_m, north_m })
            }
            (None, None, Some(lat), Some(lon)) => Some(WaypointPosition::Geodetic { lat, lon }),
            _ => None,
        }
    }
}

/// `[robot]`: a differential-drive robot.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Robot {
    /// Where and how it starts.
    pub start: Start,
    /// Top speed, m/s, > 0.
    #[serde(default = "default_max_speed_mps")]
    pub max_speed_mps: f64,
    /// Top acceleration (and deceleration), m/s², > 0.
    #[serde(default = "default_max_accel_mps2")]
    pub max_accel_mps2: f64,
    /// Top turn rate, degrees/s, > 0.
    #[serde(default = "default_max_turn_rate_dps")]
    pub max_turn_rate_dps: f64,
    /// Distance between the wheels' contact lines, m, > 0.
    #[serde(default = "default_track_width_m")]
    pub track_width_m: f64,
    /// Height of the body above the ground, m, > 0.
    #[serde(default = "default_height_m")]
    pub height_m: f64,
    /// The body's outline on the ground.
    #[serde(default)]
    pub footprint: Footprint,
    /// `[robot.odometry]`: the wheel odometry's errors and rate.
    #[serde(default)]
    pub odometry: Odometry,
    /// `[robot.imu]`: an inertial unit's rate and gyro errors; none without the section.
    #[serde(default)]
    pub imu: Option<Imu>,
}

/// `robot.start`: the reference point's start pose.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Start {
    /// East of the datum, m.
    pub east_m: f64,
    /// North of the datum, m.
    pub north_m: f64,
    /// Heading, degrees true, clockwise from north.
    pub heading_deg: f64,
}

/// `robot.footprint`: a rectangle around the reference point, aligned with the body.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Footprint {
    /// Reach ahead of the reference point, m, >= 0.
    pub front_m: f64,
    /// Reach behind the reference point, m, >= 0 (front + rear > 0).
    pub rear_m: f64,
    /// Half the width, m, > 0.
    pub half_width_m: f64,
}

impl Default for Footprint {
    fn default() -> Self {
        Self {
            front_m: 0.35,
            rear_m: 0.35,
            half_width_m: 0.3,
        }
    }
}

/// `[robot.odometry]`: wheel odometry as the simulator reports it.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Odometry {
    /// Scale error of the distance, a fraction (0.01: 1 % long), -0.5..=0.5.
    pub scale_error: f64,
    /// Standard deviation of the slip, a fraction of the distance driven, 0..1.
    pub slip_sigma: f64,
    /// Heading drift, degrees/s, left positive.
    pub yaw_drift_dps: f64,
    /// Output rate, Hz, > 0 and <= 1000.
    pub rate_hz: f64,
}

impl Default for Odometry {
    fn default() -> Self {
        Self {
            scale_error: 0.01,
            slip_sigma: 0.02,
            yaw_drift_dps: 0.05,
            rate_hz: 20.0,
        }
    }
}

/// `[robot.imu]`: an inertial unit on the robot, published on `imu`: its gyros' errors and
/// its rate.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Imu {
    /// Output rate, Hz, 0 (no IMU) up to [`MAX_IMU_RATE_HZ`].
    pub rate_hz: f64,
    /// White noise of each turn rate, degrees/s per sample (1 sigma), >= 0.
    #[serde(default = "default_gyro_noise_dps")]
    pub gyro_noise_dps: f64,
    /// 1 sigma of each gyro's turn-on bias, degrees/s, drawn once per axis, >= 0.
    #[serde(default = "default_gyro_bias_dps")]
    pub gyro_bias_dps: f64,
    /// Random walk of each gyro's bias, degrees/s per √s, >= 0.
    #[serde(default = "default_gyro_bias_walk_dps")]
    pub gyro_bias_walk_dps: f64,
}

/// The fastest IMU the simulator can give: one sample a world step ([`crate::run::STEP_S`]).
pub const MAX_IMU_RATE_HZ: f64 = 100.0;

fn default_gyro_noise_dps() -> f64 {
    0.1
}

fn default_gyro_bias_dps() -> f64 {
    0.2
}

fn default_gyro_bias_walk_dps() -> f64 {
    0.002
}

impl Imu {
    /// Whether the robot has an IMU: a rate above 0.
    pub fn publishes(&self) -> bool {
        self.rate_hz > 0.0
    }
}

/// `[[sonar]]`: an ultrasonic range sensor with a serial output.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sonar {
    /// A unique name, 1 to [`MAX_SONAR_NAME_LEN`] bytes; faults name the sonar by it.
    pub name: String,
    /// A built-in model of the daemon with a serial output ([`Sonar::spec`]).
    pub model: String,
    /// Where it sits on the body, inside the footprint (its table: `SONAR_MOUNT`).
    #[serde(deserialize_with = "sonar_mount")]
    pub mount: Mount,
    /// Range noise, m (1 sigma), >= 0.
    #[serde(default = "default_sonar_sigma_m")]
    pub sigma_m: f64,
    /// Half-angle of the beam's cone, degrees, > 0 and < 90.
    #[serde(default = "default_beam_half_angle_deg")]
    pub beam_half_angle_deg: f64,
}

impl Sonar {
    /// The sonar's model; `None` only for a model a validated [`Scenario`] does not have.
    pub fn spec(&self) -> Option<ModelSpec> {
        model::builtin(&self.model)
    }
}

/// `sonar.mount`: a sonar's position and direction in the body frame (x forward, y left, z up,
/// from the reference point on the ground): `x_m`, `y_m`, `z_m` (above the ground) and `yaw_deg`
/// (the beam's axis, degrees from forward, left positive), every one required; a sonar looks
/// level (no roll or pitch).
const SONAR_MOUNT: MountForm = MountForm {
    expecting: "struct SonarMount",
    keys: &["x_m", "y_m", "z_m", "yaw_deg"],
};

fn sonar_mount<'de, D: Deserializer<'de>>(d: D) -> Result<Mount, D::Error> {
    SONAR_MOUNT.deserialize(d).map(|(mount, _)| mount)
}

/// `[[camera]]`: a camera with laser pointers beside it (a rig), whose frames the simulator
/// renders and publishes on the daemon's `frames` topic.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    /// A unique name (among cameras and sonars), 1 to [`MAX_CAMERA_NAME_LEN`] bytes; faults
    /// name the camera by it, and the daemon shows it on `devices`.
    pub name: String,
    /// The rig file (intrinsics and calibrated beams) as the scenario gives it, relative to
    /// the scenario file's directory ([`Camera::rig_path`] is the resolved path).
    pub rig: PathBuf,
    /// Where it sits in the body frame: the daemon's `[[camera]] mount` (x forward, y left, z
    /// up from the ground at the reference point, m; roll, pitch looking down and yaw left,
    /// degrees; every key 0 when left out).
    #[serde(default)]
    pub mount: Mount,
    /// Frames per second, > 0 and at most [`MAX_CAMERA_FPS`].
    #[serde(default = "default_camera_fps")]
    pub fps: f64,
    /// The lasers are pulsed: every other frame is taken with them off (and flagged so, for the
    /// daemon to subtract it from the next).
    #[serde(default)]
    pub pulsed: bool,
    /// The rig file, resolved against the scenario file's directory.
    #[serde(skip)]
    pub rig_path: PathBuf,
    /// The rig, loaded and checked with the scenario.
    #[serde(skip)]
    pub loaded_rig: Option<Rig>,
}

/// `[[obstacle]]`: a solid on the ground, standing from it to its height.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Obstacle {
    /// `kind = "box"`: a rectangular block.
    Box {
        /// A name for the run's report; unique when given.
        #[serde(default)]
        name: Option<String>,
        /// Its centre, [east_m, north_m].
        center: [f64; 2],
        /// [length_m, width_m]: along its yaw direction and across it, m, > 0.
        size: [f64; 2],
        /// Direction of its length, degrees true, clockwise from north (0: the length runs
        /// north).
        #[serde(default)]
        yaw_deg: f64,
        /// Height, m, > 0.
        #[serde(default = "default_obstacle_height_m")]
        height_m: f64,
    },
    /// `kind = "cylinder"`: an upright cylinder (a post, a tree trunk).
    Cylinder {
        /// A name for the run's report; unique when given.
        #[serde(default)]
        name: Option<String>,
        /// Its axis, [east_m, north_m].
        center: [f64; 2],
        /// Radius, m, > 0.
        radius_m: f64,
        /// Height, m, > 0.
        #[serde(default = "default_obstacle_height_m")]
        height_m: f64,
    },
}

impl Obstacle {
    /// Its name, if it has one.
    pub fn name(&self) -> Option<&str> {
        match self {
            Obstacle::Box { name, .. } | Obstacle::Cylinder { name, .. } => name.as_deref(),
        }
    }

    /// Its centre, [east_m, north_m].
    pub fn center(&self) -> [f64; 2] {
        match self {
            Obstacle::Box { center, .. } | Obstacle::Cylinder { center, .. } => *center,
        }
    }

    /// Its height, m.
    pub fn height_m(&self) -> f64 {
        match self {
            Obstacle::Box { height_m, .. } | Obstacle::Cylinder { height_m, .. } => *height_m,
        }
    }

    /// Whether the ground point [east_m, north_m] is inside it (its outline included).
    pub fn contains(&self, p: [f64; 2]) -> bool {
        match self {
            Obstacle::Box {
                center,
                size,
                yaw_deg,
                ..
            } => {
                let (d_e, d_n) = (p[0] - center[0], p[1] - center[1]);
                // The length runs along the yaw direction (east = sin, north = cos).
                let (sin, cos) = yaw_deg.to_radians().sin_cos();
                let along = d_e * sin + d_n * cos;
                let across = d_e * cos - d_n * sin;
                along.abs() <= size[0] / 2.0 && across.abs() <= size[1] / 2.0
            }
            Obstacle::Cylinder {
                center, radius_m, ..
            } => (p[0] - center[0]).hypot(p[1] - center[1]) <= *radius_m,
        }
    }
}

/// `[[structure]]`: a planar polygon (a wall, a deck's underside, a pier's face).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Structure {
    /// A unique name.
    pub name: String,
    /// Its corners in order, [east_m, north_m, up_m]: at least 3, no point repeating the one
    /// before it (nor the last the first: the polygon closes itself), within
    /// [`PLANAR_TOLERANCE_M`] of one plane, simple (no edges crossing), enclosing an area.
    pub polygon: Vec<[f64; 3]>,
    /// Whether the daemon's structure map has it (`[[fusion.surface]]`); `false` for a
    /// surface the robot must find for itself.
    #[serde(default = "default_true")]
    pub mapped: bool,
    /// A direction `[east, north, up]` out of the face's front, for the daemon's map: one side
    /// of a solid (a pier, a beam) is matched only when seen from the front.
    #[serde(default)]
    pub facing: Option<[f64; 3]>,
}

fn default_true() -> bool {
    true
}

/// `[[zone]]`: an area of degraded GPS reception (under a deck, between buildings). The
/// degradation ramps in over `edge_m` inside the polygon's edge, from the open-sky `[gps]`
/// values to this profile at full depth.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Zone {
    /// A unique name; `[[expect.zone]]` refers to it.
    pub name: String,
    /// Its outline in order, [east_m, north_m]: at least 3 points, no point repeating the one
    /// before it (nor the last the first), simple, enclosing an area.
    pub polygon: Vec<[f64; 2]>,
    /// Depth inside the edge over which the degradation ramps in, m, >= 0.
    #[serde(default = "default_zone_edge_m")]
    pub edge_m: f64,
    /// Satellites used at full depth, 0..=99.
    #[serde(default = "default_zone_sats")]
    pub sats: u32,
    /// HDOP at full depth, > 0 and <= 99.9.
    #[serde(default = "default_zone_hdop")]
    pub hdop: f64,
    /// White noise of the horizontal position at full depth, m, 1σ per axis, >= 0.
    #[serde(default = "default_zone_error_m")]
    pub error_m: f64,
    /// Multipath bias added to the position at full depth, m, >= 0, in a direction drawn on
    /// each entry.
    #[serde(default = "default_zone_multipath_bias_m")]
    pub multipath_bias_m: f64,
    /// Fixed offset added to the position at full depth, [east_m, north_m], m, at most
    /// [`MAX_ZONE_BIAS_M`] long: the same way on every entry (a reflection off one wall).
    #[serde(default)]
    pub bias_m: [f64; 2],
    /// What the receiver reports of its error at full depth (PGRME and HDOP) per what it
    /// makes, [`MIN_REPORTED_ERROR_SCALE`]..=1: 1 honest, 0.5 claiming half its error.
    #[serde(default = "default_zone_reported_error_scale")]
    pub reported_error_scale: f64,
    /// The compass's deviation at full depth (the structure's steel), degrees, 0..=180.
    #[serde(default)]
    pub compass_deviation_deg: f64,
    /// The fix is lost after this long at full depth, s, >= 0; absent: never lost.
    #[serde(default)]
    pub loss_after_s: Option<f64>,
    /// After leaving full depth with the fix lost, time until a fix comes back, s, >= 0.
    #[serde(default = "default_zone_recovery_s")]
    pub recovery_s: f64,
}

/// `[[fault]]`: a device fault over an interval of simulated time.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// Start, s of simulated time, >= 0 and before `duration_s` of the scenario.
    pub at_s: f64,
    /// How long it lasts, s, > 0.
    pub duration_s: f64,
    /// What goes wrong.
    pub kind: FaultKind,
    /// The sonar or camera it happens to (its name): required for sonar and camera faults,
    /// absent for GPS faults.
    #[serde(default)]
    pub device: Option<String>,
}

impl Fault {
    /// Its end, s of simulated time.
    pub fn end_s(&self) -> f64 {
        self.at_s + self.duration_s
    }

    /// The device it happens to: the sonar's or camera's name, or `"gps"`.
    pub fn device_name(&self) -> &str {
        match self.kind {
            FaultKind::GpsUnplugged => "gps",
            _ => self.device.as_deref().unwrap_or(""),
        }
    }
}

/// What a [`Fault`] does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The receiver's port goes away (the USB cable pulled) and comes back.
    GpsUnplugged,
    /// The sonar keeps sending the reading it had when the fault began.
    SonarStuck,
    /// The sonar sends nothing.
    SonarSilent,
    /// The camera's frames go black: it sees nothing (a covered lens, a dead sensor).
    CameraDark,
    /// The camera's frames show no laser spot (the lasers' supply is off).
    LasersOff,
}

impl FaultKind {
    /// Its name in the file.
    pub fn as_str(self) -> &'static str {
        match self {
            FaultKind::GpsUnplugged => "gps_unplugged",
            FaultKind::SonarStuck => "sonar_stuck",
            FaultKind::SonarSilent => "sonar_silent",
            FaultKind::CameraDark => "camera_dark",
            FaultKind::LasersOff => "lasers_off",
        }
    }

    /// The kind of device it happens to: `"sonar"`, `"camera"`, or `None` for the receiver.
    pub fn device_kind(self) -> Option<&'static str> {
        match self {
            FaultKind::GpsUnplugged => None,
            FaultKind::SonarStuck | FaultKind::SonarSilent => Some("sonar"),
            FaultKind::CameraDark | FaultKind::LasersOff => Some("camera"),
        }
    }
}

/// `[expect]`: what the run must achieve; each check absent is not made.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Expect {
    /// How many waypoints must be reached.
    #[serde(default)]
    pub waypoints_reached: Option<WaypointsReached>,
    /// Whether the daemon must report the route done (or must not, for `false`).
    #[serde(default)]
    pub route_done: Option<bool>,
    /// Smallest allowed distance from the footprint to an obstacle or structure, m, >= 0.
    #[serde(default)]
    pub min_clearance_m: Option<f64>,
    /// Most collisions allowed.
    #[serde(default)]
    pub max_collisions: Option<u32>,
    /// Largest allowed 95th percentile of the daemon's horizontal position error, m, > 0.
    #[serde(default)]
    pub gps_error_p95_m: Option<f64>,
    /// `[[expect.zone]]`: accuracy inside named zones.
    #[serde(default)]
    pub zone: Vec<ZoneExpect>,
    /// Largest allowed jump of the published position at a change of its source, m, > 0.
    #[serde(default)]
    pub max_switch_jump_m: Option<f64>,
    /// Longest allowed time from the first unusable GPS epoch to the published source
    /// change, s, > 0.
    #[serde(default)]
    pub max_switch_latency_s: Option<f64>,
    /// `[expect.ellipse_95]`: per source (`gps`, `laser_visual`, `dead_reckoning`), `[lo,
    /// hi]`: the share of its samples whose truth lies inside the published 95% ellipse must
    /// be in this range (checked when the run has at least [`ELLIPSE_MIN_SAMPLES`] of them).
    #[serde(default)]
    pub ellipse_95: std::collections::BTreeMap<String, [f64; 2]>,
    /// Largest allowed change of the published position between two consecutive samples
    /// beyond what the robot truly moved, m, > 0 (the summary's `max_step_m`).
    #[serde(default)]
    pub max_step_m: Option<f64>,
    /// Sources that must never be published (`gps`, `laser_visual`, `dead_reckoning`,
    /// `gps_degraded`, `none`): each is checked to have no sample.
    #[serde(default)]
    pub absent_sources: Vec<String>,
}

/// A source needs this many samples for its `expect.ellipse_95` to be checked.
pub const ELLIPSE_MIN_SAMPLES: usize = 50;

/// `expect.waypoints_reached`: `"all"` or a count.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaypointsReached {
    /// Every waypoint of the route.
    All,
    /// At least this many, no more than the route has.
    Count(u32),
}

impl<'de> Deserialize<'de> for WaypointsReached {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Reached;
        impl Visitor<'_> for Reached {
            type Value = WaypointsReached;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("\"all\" or a number of waypoints")
            }
            fn visit_str<E: de::Error>(self, s: &str) -> Result<Self::Value, E> {
                if s == "all" {
                    Ok(WaypointsReached::All)
                } else {
                    Err(E::invalid_value(Unexpected::Str(s), &self))
                }
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Self::Value, E> {
                u32::try_from(v)
                    .map(WaypointsReached::Count)
                    .map_err(|_| E::invalid_value(Unexpected::Signed(v), &self))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Self::Value, E> {
                u32::try_from(v)
                    .map(WaypointsReached::Count)
                    .map_err(|_| E::invalid_value(Unexpected::Unsigned(v), &self))
            }
        }
        deserializer.deserialize_any(Reached)
    }
}

/// `[[expect.zone]]`: accuracy inside one zone.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZoneExpect {
    /// The zone's name.
    pub name: String,
    /// Largest allowed 95th percentile of the horizontal position error inside it, m, > 0.
    #[serde(default)]
    pub p95_error_m: Option<f64>,
    /// Largest allowed horizontal position error inside it, m, > 0.
    #[serde(default)]
    pub max_error_m: Option<f64>,
}

fn default_max_speed_mps() -> f64 {
    1.5
}
fn default_max_accel_mps2() -> f64 {
    1.0
}
fn default_max_turn_rate_dps() -> f64 {
    60.0
}
fn default_track_width_m() -> f64 {
    0.5
}
fn default_height_m() -> f64 {
    0.5
}
fn default_sonar_sigma_m() -> f64 {
    0.01
}
fn default_beam_half_angle_deg() -> f64 {
    15.0
}
fn default_camera_fps() -> f64 {
    10.0
}
fn default_obstacle_height_m() -> f64 {
    1.0
}
fn default_zone_edge_m() -> f64 {
    5.0
}
fn default_zone_sats() -> u32 {
    4
}
fn default_zone_hdop() -> f64 {
    6.0
}
fn default_zone_error_m() -> f64 {
    15.0
}
fn default_zone_multipath_bias_m() -> f64 {
    4.0
}
fn default_zone_recovery_s() -> f64 {
    8.0
}
fn default_zone_reported_error_scale() -> f64 {
    1.0
}

/// A scenario refused: where and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScenarioError {
    /// The file, as it was named to the parser.
    pub file: String,
    /// Line of the offending value, from 1; 0 for errors of the file as a whole (unreadable).
    pub line: usize,
    /// Column of the offending value, in characters from 1; 0 with `line`.
    pub col: usize,
    /// The key's path (`zone.0.polygon`, array elements by index from 0); empty for errors of
    /// the file as a whole, and for syntax errors before any key.
    pub key: String,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if self.line > 0 {
            write!(f, ":{}:{}", self.line, self.col)?;
        }
        if !self.key.is_empty() {
            write!(f, ": {}", self.key)?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for ScenarioError {}

impl Scenario {
    /// Reads, parses and validates the scenario file at `path`; errors name the file as
    /// `path` is written.
    pub fn from_file(path: &Path) -> Result<Scenario, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            file: file.clone(),
            line: 0,
            col: 0,
            key: String::new(),
            message: format!("cannot read: {e}"),
        })?;
        Self::from_str(&text, &file)
    }

    /// Parses and validates scenario text; `file` names it in errors, its stem is the
    /// scenario's name when the text gives none, and cameras' rig files are read relative to
    /// its directory.
    pub fn from_str(text: &str, file: &str) -> Result<Scenario, ScenarioError> {
        let error = |span: Range<usize>, key: String, message: String| {
            let (line, col) = line_col(text, span.start);
            ScenarioError {
                file: file.to_string(),
                line,
                col,
                key,
                message,
            }
        };
        let (doc, errors) = DeTable::parse_recoverable(text);
        let entries = entries(&doc);
        if let Some(e) = errors
            .iter()
            .min_by_key(|e| e.span().map_or(0, |s| s.start))
        {
            let span = e.span().unwrap_or(0..0);
            let key = syntax_key(&entries, text, span.start);
            return Err(error(span, key, e.message().trim().to_string()));
        }
        let located = |bad: Invalid| error(locate(&doc, &bad.key), bad.key, bad.message);
        check_tuples(&doc).map_err(located)?;
        let mut scenario: Scenario = toml::from_str(text).map_err(|e| {
            let (span, key, message) = serde_error(&doc, &entries, &e);
            error(span, key, message)
        })?;
        if scenario.name.is_empty() {
            scenario.name = Path::new(file)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
        }
        scenario.validate().map_err(located)?;
        let dir = Path::new(file).parent().unwrap_or(Path::new(""));
        scenario.load_rigs(dir).map_err(located)?;
        Ok(scenario)
    }

    /// The ENU frame at the datum.
    pub fn frame(&self) -> EnuFrame {
        EnuFrame::new(Geodetic {
            lat_deg: self.datum.lat,
            lon_deg: self.datum.lon,
            h_m: self.datum.alt_m,
        })
    }

    /// The route's waypoints in the ENU frame: name (empty without one), [east_m, north_m] and
    /// arrival radius, m. Geodetic waypoints are taken at the datum's height.
    pub fn waypoints_enu(&self) -> Vec<(String, [f64; 2], Option<f64>)> {
        let frame = self.frame();
        self.route
            .waypoint
            .iter()
            .map(|w| {
                let at = match w.position() {
                    Some(WaypointPosition::Enu { east_m, north_m }) => [east_m, north_m],
                    Some(WaypointPosition::Geodetic { lat, lon }) => {
                        let p = frame.to_enu(&Geodetic {
                            lat_deg: lat,
                            lon_deg: lon,
                            h_m: self.datum.alt_m,
                        });
                        [p.e, p.n]
                    }
                    None => [f64::NAN, f64::NAN],
                };
                (w.name.clone().unwrap_or_default(), at, w.radius_m)
            })
            .collect()
    }

    /// The route's waypoints on WGS84 (what the daemon's route is given): name (empty without
    /// one), position (ENU waypoints on the datum's tangent plane) and arrival radius, m.
    pub fn waypoints_geodetic(&self) -> Vec<(String, Geodetic, Option<f64>)> {
        let frame = self.frame();
        self.route
            .waypoint
            .iter()
            .map(|w| {
                let at = match w.position() {
                    Some(WaypointPosition::Geodetic { lat, lon }) => Geodetic {
                        lat_deg: lat,
                        lon_deg: lon,
                        h_m: self.datum.alt_m,
                    },
                    Some(WaypointPosition::Enu { east_m, north_m }) => frame.to_geodetic(Enu {
                        e: east_m,
                        n: north_m,
                        u: 0.0,
                    }),
                    None => Geodetic {
                        lat_deg: f64::NAN,
                        lon_deg: f64::NAN,
                        h_m: f64::NAN,
                    },
                };
                (w.name.clone().unwrap_or_default(), at, w.radius_m)
            })
            .collect()
    }

    /// The sonar called `name`.
    pub fn sonar(&self, name: &str) -> Option<&Sonar> {
        self.sonar.iter().find(|s| s.name == name)
    }

    /// The zone called `name`.
    pub fn zone(&self, name: &str) -> Option<&Zone> {
        self.zone.iter().find(|z| z.name == name)
    }

    /// The camera called `name`.
    pub fn camera(&self, name: &str) -> Option<&Camera> {
        self.camera.iter().find(|c| c.name == name)
    }

    /// Resolves every camera's rig against `dir` and loads it; a rig that does not load is the
    /// `rig` key's error.
    fn load_rigs(&mut self, dir: &Path) -> Result<(), Invalid> {
        for (i, c) in self.camera.iter_mut().enumerate() {
            let key = format!("camera.{i}.rig");
            // Absolute: the daemon reads it from a configuration file elsewhere.
            let joined = dir.join(&c.rig);
            c.rig_path = std::fs::canonicalize(&joined)
                .or_else(|_| std::path::absolute(&joined))
                .unwrap_or(joined);
            let rig = Rig::load(&c.rig_path)
                .map_err(|e| Invalid::new(&key, format!("the rig does not load: {e}")))?;
            let (w, h) = (rig.camera.width as usize, rig.camera.height as usize);
            if w * h > umbra_msg::MAX_FRAME_BYTES {
                return Err(Invalid::new(
                    &key,
                    format!(
                        "its {w}x{h} frames ({} bytes in Gray8) are larger than a `frames` sample \
                         carries ({} bytes)",
                        w * h,
                        umbra_msg::MAX_FRAME_BYTES
                    ),
                ));
            }
            c.loaded_rig = Some(rig);
        }
        Ok(())
    }

    /// Checks every section in file order of the format (top level, datum, route, robot, gps,
    /// sonars, cameras, obstacles, structures, zones, faults, expect): the first error found
    /// is the one reported, naming its key by its full path. The cameras' rigs are loaded
    /// after (`load_rigs`).
    fn validate(&self) -> Result<(), Invalid> {
        positive("duration_s", self.duration_s)?;
        self.validate_datum()?;
        self.validate_route()?;
        self.validate_robot()?;
        self.validate_gps()?;
        self.validate_sonars()?;
        self.validate_cameras()?;
        self.validate_obstacles()?;
        self.validate_structures()?;
        self.validate_zones()?;
        self.validate_faults()?;
        self.validate_expect()
    }

    fn validate_datum(&self) -> Result<(), Invalid> {
        within("datum.lat", self.datum.lat, -90.0, 90.0, "degrees")?;
        within("datum.lon", self.datum.lon, -180.0, 180.0, "degrees")?;
        finite("datum.alt_m", self.datum.alt_m)
    }

    fn validate_route(&self) -> Result<(), Invalid> {
        if self.route.waypoint.is_empty() {
            return Err(Invalid::new(
                "route.waypoint",
                "needs at least one waypoint",
            ));
        }
        let frame = self.frame();
        for (i, w) in self.route.waypoint.iter().enumerate() {
            let p = format!("route.waypoint.{i}");
            if let Some(name) = &w.name {
                if name.len() > MAX_WAYPOINT_NAME_LEN {
                    return Err(Invalid::new(
                        format!("{p}.name"),
                        format!(
                            "must be at most {MAX_WAYPOINT_NAME_LEN} bytes, got {}",
                            name.len()
                        ),
                    ));
                }
            }
            let enu = w.east_m.is_some() || w.north_m.is_some();
            let geodetic = w.lat.is_some() || w.lon.is_some();
            if enu && geodetic {
                let key = if w.lat.is_some() { "lat" } else { "lon" };
                return Err(Invalid::new(
                    format!("{p}.{key}"),
                    "give either east_m and north_m or lat and lon, not both",
                ));
            }
            let pair = |a: Option<f64>, b: Option<f64>, a_key: &str, b_key: &str| match (a, b) {
                (Some(_), None) => Err(Invalid::new(
                    format!("{p}.{a_key}"),
                    format!("{a_key} needs {b_key} beside it"),
                )),
                (None, Some(_)) => Err(Invalid::new(
                    format!("{p}.{b_key}"),
                    format!("{b_key} needs {a_key} beside it"),
                )),
                _ => Ok(()),
            };
            pair(w.east_m, w.north_m, "east_m", "north_m")?;
            pair(w.lat, w.lon, "lat", "lon")?;
            let (at, key) = match w.position() {
                Some(WaypointPosition::Enu { east_m, north_m }) => {
                    finite(&format!("{p}.east_m"), east_m)?;
                    finite(&format!("{p}.north_m"), north_m)?;
                    ([east_m, north_m], "east_m")
                }
                Some(WaypointPosition::Geodetic { lat, lon }) => {
                    within(&format!("{p}.lat"), lat, -90.0, 90.0, "degrees")?;
                    within(&format!("{p}.lon"), lon, -180.0, 180.0, "degrees")?;
                    let e = frame.to_enu(&Geodetic {
                        lat_deg: lat,
                        lon_deg: lon,
                        h_m: self.datum.alt_m,
                    });
                    ([e.e, e.n], "lat")
                }
                None => {
                    return Err(Invalid::new(
                        p,
                        "needs a position: east_m and north_m, or lat and lon",
                    ))
                }
            };
            let distance = at[0].hypot(at[1]);
            if distance > MAX_WAYPOINT_DISTANCE_M {
                return Err(Invalid::new(
                    format!("{p}.{key}"),
                    format!(
                        "is {:.1} km from the datum; waypoints must be within {} km of it",
                        distance / 1000.0,
                        MAX_WAYPOINT_DISTANCE_M / 1000.0
                    ),
                ));
            }
            if let Some(r) = w.radius_m {
                positive(&format!("{p}.radius_m"), r)?;
            }
        }
        Ok(())
    }

    fn validate_robot(&self) -> Result<(), Invalid> {
        let r = &self.robot;
        finite("robot.start.east_m", r.start.east_m)?;
        finite("robot.start.north_m", r.start.north_m)?;
        finite("robot.start.heading_deg", r.start.heading_deg)?;
        positive("robot.max_speed_mps", r.max_speed_mps)?;
        positive("robot.max_accel_mps2", r.max_accel_mps2)?;
        positive("robot.max_turn_rate_dps", r.max_turn_rate_dps)?;
        positive("robot.track_width_m", r.track_width_m)?;
        positive("robot.height_m", r.height_m)?;
        let f = &r.footprint;
        non_negative("robot.footprint.front_m", f.front_m)?;
        non_negative("robot.footprint.rear_m", f.rear_m)?;
        if f.front_m + f.rear_m <= 0.0 {
            return Err(Invalid::new(
                "robot.footprint.front_m",
                "front_m + rear_m must be more than 0",
            ));
        }
        positive("robot.footprint.half_width_m", f.half_width_m)?;
        let o = &r.odometry;
        within("robot.odometry.scale_error", o.scale_error, -0.5, 0.5, "")?;
        finite("robot.odometry.slip_sigma", o.slip_sigma)?;
        if !(0.0..1.0).contains(&o.slip_sigma) {
            return Err(Invalid::new(
                "robot.odometry.slip_sigma",
                format!("must be at least 0 and under 1, got {}", o.slip_sigma),
            ));
        }
        finite("robot.odometry.yaw_drift_dps", o.yaw_drift_dps)?;
        positive("robot.odometry.rate_hz", o.rate_hz)?;
        if o.rate_hz > 1000.0 {
            return Err(Invalid::new(
                "robot.odometry.rate_hz",
                format!("must be at most 1000 Hz, got {}", o.rate_hz),
            ));
        }
        if let Some(imu) = &r.imu {
            non_negative("robot.imu.rate_hz", imu.rate_hz)?;
            if imu.rate_hz > MAX_IMU_RATE_HZ {
                return Err(Invalid::new(
                    "robot.imu.rate_hz",
                    format!(
                        "must be at most {MAX_IMU_RATE_HZ} Hz (a sample every world step of \
                         10 ms; 0: no IMU), got {}",
                        imu.rate_hz
                    ),
                ));
            }
            non_negative("robot.imu.gyro_noise_dps", imu.gyro_noise_dps)?;
            non_negative("robot.imu.gyro_bias_dps", imu.gyro_bias_dps)?;
            non_negative("robot.imu.gyro_bias_walk_dps", imu.gyro_bias_walk_dps)?;
        }
        Ok(())
    }

    fn validate_gps(&self) -> Result<(), Invalid> {
        let g = &self.gps;
        if !GPS_RATES_HZ.iter().any(|&r| f64::from(r) == g.rate_hz) {
            return Err(Invalid::new(
                "gps.rate_hz",
                format!(
                    "{} Hz is not a receiver rate; use one of {GPS_RATES_HZ:?}",
                    g.rate_hz
                ),
            ));
        }
        if !BAUD_RATES.contains(&g.baud) {
            return Err(Invalid::new(
                "gps.baud",
                format!(
                    "{} is not a serial baud rate; use one of {BAUD_RATES:?}",
                    g.baud
                ),
            ));
        }
        non_negative("gps.sigma_m", g.sigma_m)?;
        non_negative("gps.bias_sigma_m", g.bias_sigma_m)?;
        positive("gps.bias_tau_s", g.bias_tau_s)?;
        if !(4..=99).contains(&g.sats) {
            return Err(Invalid::new(
                "gps.sats",
                format!(
                    "must be 4 (a 3-D fix) to 99 (what GGA carries), got {}",
                    g.sats
                ),
            ));
        }
        hdop("gps.hdop", g.hdop)?;
        non_negative("gps.heading_sigma_deg", g.heading_sigma_deg)?;
        within(
            "gps.variation_deg",
            g.variation_deg,
            -180.0,
            180.0,
            "degrees",
        )
    }

    fn validate_sonars(&self) -> Result<(), Invalid> {
        if self.sonar.len() > MAX_SONARS {
            return Err(Invalid::new(
                format!("sonar.{MAX_SONARS}"),
                format!(
                    "at most {MAX_SONARS} sonars (the daemon's limit), got {}",
                    self.sonar.len()
                ),
            ));
        }
        let f = &self.robot.footprint;
        for (i, s) in self.sonar.iter().enumerate() {
            let p = format!("sonar.{i}");
            if s.name.is_empty() || s.name.len() > MAX_SONAR_NAME_LEN {
                return Err(Invalid::new(
                    format!("{p}.name"),
                    format!(
                        "must be 1 to {MAX_SONAR_NAME_LEN} bytes, got {}",
                        s.name.len()
                    ),
                ));
            }
            let names = self.sonar.iter().map(|o| Some(o.name.as_str()));
            unique_name(&p, &s.name, i, names, "sonar")?;
            let serial: Vec<&str> = model::BUILTIN_MODELS
                .iter()
                .filter(|(_, m)| m.serial_digits > 0)
                .map(|(n, _)| *n)
                .collect();
            match model::builtin(&s.model) {
                None => {
                    return Err(Invalid::new(
                        format!("{p}.model"),
                        format!("unknown model `{}`; use one of {serial:?}", s.model),
                    ))
                }
                Some(m) if m.serial_digits == 0 => {
                    return Err(Invalid::new(
                        format!("{p}.model"),
                        format!(
                            "`{}` has no serial output, which the simulator writes; use one of {serial:?}",
                            s.model
                        ),
                    ))
                }
                Some(_) => {}
            }
            let m = &s.mount;
            let mp = format!("{p}.mount");
            finite(&format!("{mp}.x_m"), m.x_m)?;
            finite(&format!("{mp}.y_m"), m.y_m)?;
            finite(&format!("{mp}.z_m"), m.z_m)?;
            finite(&format!("{mp}.yaw_deg"), m.yaw_deg)?;
            let tol = MOUNT_TOLERANCE_M;
            if m.x_m < -f.rear_m - tol || m.x_m > f.front_m + tol {
                return Err(Invalid::new(
                    format!("{mp}.x_m"),
                    format!(
                        "{} m is outside the footprint, which runs from x = {} to {} m",
                        m.x_m, -f.rear_m, f.front_m
                    ),
                ));
            }
            if m.y_m.abs() > f.half_width_m + tol {
                return Err(Invalid::new(
                    format!("{mp}.y_m"),
                    format!(
                        "{} m is outside the footprint, which runs from y = {} to {} m",
                        m.y_m, -f.half_width_m, f.half_width_m
                    ),
                ));
            }
            non_negative(&format!("{p}.sigma_m"), s.sigma_m)?;
            let a = s.beam_half_angle_deg;
            if !(a.is_finite() && a > 0.0 && a < 90.0) {
                return Err(Invalid::new(
                    format!("{p}.beam_half_angle_deg"),
                    format!("must be more than 0 and under 90 degrees, got {a}"),
                ));
            }
        }
        Ok(())
    }

    fn validate_cameras(&self) -> Result<(), Invalid> {
        if self.camera.len() > MAX_CAMERAS {
            return Err(Invalid::new(
                format!("camera.{MAX_CAMERAS}"),
                format!(
                    "at most {MAX_CAMERAS} cameras (the daemon's limit), got {}",
                    self.camera.len()
                ),
            ));
        }
        for (i, c) in self.camera.iter().enumerate() {
            let p = format!("camera.{i}");
            if c.name.is_empty() || c.name.len() > MAX_CAMERA_NAME_LEN {
                return Err(Invalid::new(
                    format!("{p}.name"),
                    format!(
                        "must be 1 to {MAX_CAMERA_NAME_LEN} bytes, got {}",
                        c.name.len()
                    ),
                ));
            }
            let names = self.camera.iter().map(|o| Some(o.name.as_str()));
            unique_name(&p, &c.name, i, names, "camera")?;
            if let Some(j) = self.sonar.iter().position(|s| s.name == c.name) {
                return Err(Invalid::new(
                    format!("{p}.name"),
                    format!(
                        "`{}` is already the name of sonar.{j}; devices need names of their own",
                        c.name
                    ),
                ));
            }
            if c.rig.as_os_str().is_empty() {
                return Err(Invalid::new(format!("{p}.rig"), "must not be empty"));
            }
            let m = &c.mount;
            let mp = format!("{p}.mount");
            for (k, v) in [("x_m", m.x_m), ("y_m", m.y_m), ("z_m", m.z_m)] {
                within(
                    &format!("{mp}.{k}"),
                    v,
                    -MAX_CAMERA_OFFSET_M,
                    MAX_CAMERA_OFFSET_M,
                    "m",
                )?;
            }
            if m.z_m < 0.0 {
                return Err(Invalid::new(
                    format!("{mp}.z_m"),
                    format!("{} m is below the ground", m.z_m),
                ));
            }
            for (k, v) in [
                ("roll_deg", m.roll_deg),
                ("pitch_deg", m.pitch_deg),
                ("yaw_deg", m.yaw_deg),
            ] {
                within(&format!("{mp}.{k}"), v, -180.0, 180.0, "degrees")?;
            }
            positive(&format!("{p}.fps"), c.fps)?;
            if c.fps > MAX_CAMERA_FPS {
                return Err(Invalid::new(
                    format!("{p}.fps"),
                    format!(
                        "must be at most {MAX_CAMERA_FPS} (one frame per 10 ms step of the world), got {}",
                        c.fps
                    ),
                ));
            }
        }
        Ok(())
    }

    fn validate_obstacles(&self) -> Result<(), Invalid> {
        for (i, o) in self.obstacle.iter().enumerate() {
            let p = format!("obstacle.{i}");
            if let Some(name) = o.name() {
                unique_name(
                    &p,
                    name,
                    i,
                    self.obstacle.iter().map(|o| o.name()),
                    "obstacle",
                )?;
            }
            let c = o.center();
            finite(&format!("{p}.center.0"), c[0])?;
            finite(&format!("{p}.center.1"), c[1])?;
            match o {
                Obstacle::Box { size, yaw_deg, .. } => {
                    positive(&format!("{p}.size.0"), size[0])?;
                    positive(&format!("{p}.size.1"), size[1])?;
                    finite(&format!("{p}.yaw_deg"), *yaw_deg)?;
                }
                Obstacle::Cylinder { radius_m, .. } => {
                    positive(&format!("{p}.radius_m"), *radius_m)?;
                }
            }
            positive(&format!("{p}.height_m"), o.height_m())?;
            let start = [self.robot.start.east_m, self.robot.start.north_m];
            if o.contains(start) {
                return Err(Invalid::new(
                    format!("{p}.center"),
                    format!(
                        "the robot starts inside this obstacle (robot.start at [{}, {}])",
                        start[0], start[1]
                    ),
                ));
            }
        }
        Ok(())
    }

    fn validate_structures(&self) -> Result<(), Invalid> {
        for (i, s) in self.structure.iter().enumerate() {
            let p = format!("structure.{i}");
            let names = self.structure.iter().map(|s| Some(s.name.as_str()));
            unique_name(&p, &s.name, i, names, "structure")?;
            check_planar_polygon(&format!("{p}.polygon"), &s.polygon)?;
        }
        Ok(())
    }

    fn validate_zones(&self) -> Result<(), Invalid> {
        for (i, z) in self.zone.iter().enumerate() {
            let p = format!("zone.{i}");
            let names = self.zone.iter().map(|z| Some(z.name.as_str()));
            unique_name(&p, &z.name, i, names, "zone")?;
            let polygon = format!("{p}.polygon");
            check_points(&polygon, &z.polygon)?;
            check_simple(&polygon, &z.polygon)?;
            non_negative(&format!("{p}.edge_m"), z.edge_m)?;
            if z.sats > 99 {
                return Err(Invalid::new(
                    format!("{p}.sats"),
                    format!("must be 0 to 99 (what GGA carries), got {}", z.sats),
                ));
            }
            hdop(&format!("{p}.hdop"), z.hdop)?;
            non_negative(&format!("{p}.error_m"), z.error_m)?;
            non_negative(&format!("{p}.multipath_bias_m"), z.multipath_bias_m)?;
            for (j, v) in z.bias_m.iter().enumerate() {
                finite(&format!("{p}.bias_m.{j}"), *v)?;
            }
            let bias = z.bias_m[0].hypot(z.bias_m[1]);
            if bias > MAX_ZONE_BIAS_M {
                return Err(Invalid::new(
                    format!("{p}.bias_m"),
                    format!("is {bias:.1} m long; at most {MAX_ZONE_BIAS_M} m"),
                ));
            }
            within(
                &format!("{p}.reported_error_scale"),
                z.reported_error_scale,
                MIN_REPORTED_ERROR_SCALE,
                1.0,
                "",
            )?;
            within(
                &format!("{p}.compass_deviation_deg"),
                z.compass_deviation_deg,
                0.0,
                180.0,
                "",
            )?;
            if let Some(t) = z.loss_after_s {
                non_negative(&format!("{p}.loss_after_s"), t)?;
            }
            non_negative(&format!("{p}.recovery_s"), z.recovery_s)?;
        }
        Ok(())
    }

    fn validate_faults(&self) -> Result<(), Invalid> {
        for (i, f) in self.fault.iter().enumerate() {
            let p = format!("fault.{i}");
            non_negative(&format!("{p}.at_s"), f.at_s)?;
            if f.at_s >= self.duration_s {
                return Err(Invalid::new(
                    format!("{p}.at_s"),
                    format!(
                        "starts at {} s, when the scenario is over (duration_s = {})",
                        f.at_s, self.duration_s
                    ),
                ));
            }
            positive(&format!("{p}.duration_s"), f.duration_s)?;
            let kind = f.kind.as_str();
            match (f.kind.device_kind(), &f.device) {
                (None, Some(_)) => {
                    return Err(Invalid::new(
                        format!("{p}.device"),
                        format!("a {kind} fault takes no device (there is one receiver)"),
                    ))
                }
                (None, None) => {}
                (Some(what), None) => {
                    return Err(Invalid::new(
                        format!("{p}.device"),
                        format!("a {kind} fault needs `device`, the name of a {what}"),
                    ))
                }
                (Some(what), Some(device)) => {
                    let names: Vec<&str> = if what == "sonar" {
                        self.sonar.iter().map(|s| s.name.as_str()).collect()
                    } else {
                        self.camera.iter().map(|c| c.name.as_str()).collect()
                    };
                    if !names.contains(&device.as_str()) {
                        let known = if names.is_empty() {
                            format!("the scenario has no {what}s")
                        } else {
                            format!("{what}s are {names:?}")
                        };
                        return Err(Invalid::new(
                            format!("{p}.device"),
                            format!("`{device}` names no {what}; {known}"),
                        ));
                    }
                }
            }
            let device = f.device_name();
            let earlier = self.fault[..i].iter().enumerate();
            for (j, g) in earlier.filter(|(_, g)| g.device_name() == device) {
                if f.at_s < g.end_s() && g.at_s < f.end_s() {
                    return Err(Invalid::new(
                        format!("{p}.at_s"),
                        format!(
                            "{} to {} s overlaps fault.{j} ({} of {device}, {} to {} s); faults of one device must not overlap",
                            f.at_s,
                            f.end_s(),
                            g.kind.as_str(),
                            g.at_s,
                            g.end_s()
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    fn validate_expect(&self) -> Result<(), Invalid> {
        let e = &self.expect;
        if let Some(WaypointsReached::Count(n)) = e.waypoints_reached {
            let route = self.route.waypoint.len();
            if n as usize > route {
                return Err(Invalid::new(
                    "expect.waypoints_reached",
                    format!("{n} is more than the route's {route} waypoints"),
                ));
            }
        }
        if let Some(d) = e.min_clearance_m {
            non_negative("expect.min_clearance_m", d)?;
        }
        if let Some(d) = e.gps_error_p95_m {
            positive("expect.gps_error_p95_m", d)?;
        }
        if let Some(d) = e.max_switch_jump_m {
            positive("expect.max_switch_jump_m", d)?;
        }
        if let Some(d) = e.max_switch_latency_s {
            positive("expect.max_switch_latency_s", d)?;
        }
        if let Some(d) = e.max_step_m {
            positive("expect.max_step_m", d)?;
        }
        for (i, source) in e.absent_sources.iter().enumerate() {
            if crate::report::Source::named(source).is_none() {
                return Err(Invalid::new(
                    format!("expect.absent_sources.{i}"),
                    format!(
                        "`{source}` names no source: gps, laser_visual, dead_reckoning, \
                         gps_degraded or none"
                    ),
                ));
            }
        }
        for (source, &[lo, hi]) in &e.ellipse_95 {
            let key = format!("expect.ellipse_95.{source}");
            // `none` has no covariance.
            if crate::report::Source::named(source).is_none_or(|s| s == crate::report::Source::None)
            {
                return Err(Invalid::new(
                    key,
                    "names no source with a covariance: gps, laser_visual, dead_reckoning or \
                     gps_degraded",
                ));
            }
            if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi <= 1.0) {
                return Err(Invalid::new(
                    key,
                    format!("must be [lo, hi] with 0 <= lo <= hi <= 1, got [{lo}, {hi}]"),
                ));
            }
        }
        for (i, z) in e.zone.iter().enumerate() {
            let p = format!("expect.zone.{i}");
            if self.zone(&z.name).is_none() {
                let names: Vec<&str> = self.zone.iter().map(|z| z.name.as_str()).collect();
                let known = if names.is_empty() {
                    "the scenario has no zones".to_string()
                } else {
                    format!("zones are {names:?}")
                };
                return Err(Invalid::new(
                    format!("{p}.name"),
                    format!("`{}` names no zone; {known}", z.name),
                ));
            }
            if let Some(j) = e.zone[..i].iter().position(|o| o.name == z.name) {
                return Err(Invalid::new(
                    format!("{p}.name"),
                    format!("zone `{}` already has expect.zone.{j}", z.name),
                ));
            }
            if let Some(d) = z.p95_error_m {
                positive(&format!("{p}.p95_error_m"), d)?;
            }
            if let Some(d) = z.max_error_m {
                positive(&format!("{p}.max_error_m"), d)?;
            }
            if let (Some(p95), Some(max)) = (z.p95_error_m, z.max_error_m) {
                if p95 > max {
                    return Err(Invalid::new(
                        format!("{p}.p95_error_m"),
                        format!("{p95} m is more than max_error_m ({max} m)"),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// A value that fails a check: its key's full path and why.
#[derive(Debug)]
struct Invalid {
    key: String,
    message: String,
}

impl Invalid {
    fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            message: message.into(),
        }
    }
}

fn finite(key: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Invalid::new(
            key,
            format!("must be a finite number, got {v}"),
        ))
    }
}

fn positive(key: &str, v: f64) -> Result<(), Invalid> {
    finite(key, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(Invalid::new(key, format!("must be more than 0, got {v}")))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), Invalid> {
    finite(key, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(Invalid::new(key, format!("must be at least 0, got {v}")))
    }
}

/// `v` in `lo..=hi`; `unit` (may be empty) for the message.
fn within(key: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<(), Invalid> {
    finite(key, v)?;
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        let unit = if unit.is_empty() {
            String::new()
        } else {
            format!(" {unit}")
        };
        Err(Invalid::new(
            key,
            format!("must be between {lo} and {hi}{unit}, got {v}"),
        ))
    }
}

fn hdop(key: &str, v: f64) -> Result<(), Invalid> {
    positive(key, v)?;
    if v <= 99.9 {
        Ok(())
    } else {
        Err(Invalid::new(key, format!("must be at most 99.9, got {v}")))
    }
}

/// `name` (of element `i` of the array at `prefix`'s parent) is not empty and not the name of
/// an element before it.
fn unique_name<'a>(
    prefix: &str,
    name: &str,
    i: usize,
    names: impl Iterator<Item = Option<&'a str>>,
    what: &str,
) -> Result<(), Invalid> {
    if name.is_empty() {
        return Err(Invalid::new(format!("{prefix}.name"), "must not be empty"));
    }
    if let Some(j) = names.take(i).position(|n| n == Some(name)) {
        return Err(Invalid::new(
            format!("{prefix}.name"),
            format!("`{name}` is already the name of {what}.{j}"),
        ));
    }
    Ok(())
}

/// A polygon's points: at least 3, finite, none repeating the one before it (nor the last the
/// first).
fn check_points<const N: usize>(key: &str, points: &[[f64; N]]) -> Result<(), Invalid> {
    let n = points.len();
    if n < 3 {
        return Err(Invalid::new(
            key,
            format!("needs at least 3 points, got {n}"),
        ));
    }
    for (i, p) in points.iter().enumerate() {
        if let Some(c) = p.iter().position(|v| !v.is_finite()) {
            return Err(Invalid::new(
                format!("{key}.{i}.{c}"),
                format!("must be a finite number, got {}", p[c]),
            ));
        }
    }
    for i in 1..n {
        if points[i] == points[i - 1] {
            return Err(Invalid::new(
                format!("{key}.{i}"),
                format!("repeats point {}", i - 1),
            ));
        }
    }
    if points[n - 1] == points[0] {
        return Err(Invalid::new(
            format!("{key}.{}", n - 1),
            "repeats point 0: the polygon closes itself, leave the last point out",
        ));
    }
    Ok(())
}

/// A structure's polygon: its points ([`check_points`]), within [`PLANAR_TOLERANCE_M`] of the
/// plane through its first three non-collinear points, and simple in that plane.
fn check_planar_polygon(key: &str, points: &[[f64; 3]]) -> Result<(), Invalid> {
    check_points(key, points)?;
    let tol = PLANAR_TOLERANCE_M;
    let p0 = points[0];
    // The plane: point 0, the first point away from it, the first point away from their line.
    let Some(a) = points.iter().position(|&p| norm(sub(p, p0)) > tol) else {
        return Err(Invalid::new(
            key,
            format!("all points lie within {tol} m of point 0: the polygon encloses no area"),
        ));
    };
    let u = sub(points[a], p0);
    let line_distance = |p: [f64; 3]| norm(cross(u, sub(p, p0))) / norm(u);
    let Some(b) = points.iter().position(|&p| line_distance(p) > tol) else {
        return Err(Invalid::new(
            key,
            format!("all points lie within {tol} m of one line: the polygon encloses no area"),
        ));
    };
    let normal = cross(u, sub(points[b], p0));
    let normal = normal.map(|c| c / norm(normal));
    for (i, &p) in points.iter().enumerate() {
        let d = dot(normal, sub(p, p0)).abs();
        if d > tol {
            return Err(Invalid::new(
                format!("{key}.{i}"),
                format!(
                    "is {d:.3} m off the plane of points 0, {a} and {b}; a structure must be planar within {tol} m"
                ),
            ));
        }
    }
    // Simple in its plane: seen along the normal's largest component.
    let axis = (0..3)
        .max_by(|&i, &j| normal[i].abs().total_cmp(&normal[j].abs()))
        .unwrap_or(2);
    let (x, y) = ((axis + 1) % 3, (axis + 2) % 3);
    let flat: Vec<[f64; 2]> = points.iter().map(|p| [p[x], p[y]]).collect();
    check_simple(key, &flat)
}

/// A polygon of checked points ([`check_points`]) is simple (no edge crosses or touches
/// another except where neighbours meet, none folds back on the one before it) and encloses
/// an area. Edge `i` runs from point `i` to point `i + 1` (the last back to point 0).
fn check_simple(key: &str, points: &[[f64; 2]]) -> Result<(), Invalid> {
    let n = points.len();
    let edge = |i: usize| (points[i], points[(i + 1) % n]);
    for i in 0..n {
        // The edges into and out of point i.
        let (prev, here, next) = (points[(i + n - 1) % n], points[i], points[(i + 1) % n]);
        let (d1, d2) = (sub2(here, prev), sub2(next, here));
        if d1[0] * d2[1] - d1[1] * d2[0] == 0.0 && d1[0] * d2[0] + d1[1] * d2[1] < 0.0 {
            return Err(Invalid::new(
                format!("{key}.{i}"),
                "the polygon folds back on itself here; it must be simple",
            ));
        }
    }
    for j in 2..n {
        for i in 0..j - 1 {
            if i == 0 && j == n - 1 {
                continue; // Neighbours through point 0.
            }
            let ((a, b), (c, d)) = (edge(i), edge(j));
            if segments_meet(a, b, c, d) {
                return Err(Invalid::new(
                    format!("{key}.{j}"),
                    format!(
                        "the edge from point {j} to point {} meets the edge from point {i} to point {}; the polygon must be simple",
                        (j + 1) % n,
                        i + 1
                    ),
                ));
            }
        }
    }
    let twice_area: f64 = (0..n)
        .map(|i| {
            let (a, b) = edge(i);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum();
    if twice_area.abs() / 2.0 < 1e-6 {
        return Err(Invalid::new(key, "the polygon encloses no area"));
    }
    Ok(())
}

/// Whether the closed segments ab and cd have a point in common.
fn segments_meet(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let orient = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| {
        (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    };
    // r, collinear with pq, lies between them.
    let between = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| {
        r[0] >= p[0].min(q[0])
            && r[0] <= p[0].max(q[0])
            && r[1] >= p[1].min(q[1])
            && r[1] <= p[1].max(q[1])
    };
    let (o1, o2) = (orient(c, d, a), orient(c, d, b));
    let (o3, o4) = (orient(a, b, c), orient(a, b, d));
    if o1 * o2 < 0.0 && o3 * o4 < 0.0 {
        return true;
    }
    (o1 == 0.0 && between(c, d, a))
        || (o2 == 0.0 && between(c, d, b))
        || (o3 == 0.0 && between(a, b, c))
        || (o4 == 0.0 && between(a, b, d))
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn sub2(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// 1-based line and column (in characters) of a byte offset.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = char_boundary(text, offset);
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    // A byte order mark is not a column an editor shows.
    let line_text = &text[line_start..offset];
    let line_text = line_text.strip_prefix('\u{feff}').unwrap_or(line_text);
    (line, line_text.chars().count() + 1)
}

/// `offset`, within `text` and moved back to the start of the character it is in.
fn char_boundary(text: &str, offset: usize) -> usize {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    offset
}

/// One key (or array element) of the parsed document.
struct Entry<'a> {
    /// Its path, array elements by index.
    path: String,
    /// How many parts the path has.
    depth: usize,
    /// The key's span; `None` for array elements.
    key: Option<Range<usize>>,
    /// The value's span (for a `[table]` or `[[array]]` element: its header).
    span: Range<usize>,
    value: &'a DeValue<'a>,
}

/// Every key and array element of the document, depth first.
fn entries<'a>(doc: &'a Spanned<DeTable<'a>>) -> Vec<Entry<'a>> {
    fn table<'a>(t: &'a DeTable<'a>, prefix: &str, depth: usize, out: &mut Vec<Entry<'a>>) {
        for (k, v) in t.iter() {
            let path = join(prefix, k.get_ref());
            value(v, path, Some(k.span()), depth + 1, out);
        }
    }
    fn array<'a>(a: &'a DeArray<'a>, prefix: &str, depth: usize, out: &mut Vec<Entry<'a>>) {
        for (i, v) in a.iter().enumerate() {
            value(v, join(prefix, &i.to_string()), None, depth + 1, out);
        }
    }
    fn value<'a>(
        v: &'a Spanned<DeValue<'a>>,
        path: String,
        key: Option<Range<usize>>,
        depth: usize,
        out: &mut Vec<Entry<'a>>,
    ) {
        out.push(Entry {
            path: path.clone(),
            depth,
            key,
            span: v.span(),
            value: v.get_ref(),
        });
        match v.get_ref() {
            DeValue::Table(t) => table(t, &path, depth, out),
            DeValue::Array(a) => array(a, &path, depth, out),
            _ => {}
        }
    }
    let mut out = Vec::new();
    table(doc.get_ref(), "", 0, &mut out);
    out
}

fn join(prefix: &str, part: &str) -> String {
    if prefix.is_empty() {
        part.to_string()
    } else {
        format!("{prefix}.{part}")
    }
}

fn contains(span: &Range<usize>, offset: usize) -> bool {
    span.contains(&offset) || (span.is_empty() && span.start == offset && offset > 0)
}

/// The deepest entry whose key or value holds `offset` (the smaller span among equals).
fn entry_at<'e, 'a>(entries: &'e [Entry<'a>], offset: usize) -> Option<&'e Entry<'a>> {
    entries
        .iter()
        .filter(|e| {
            contains(&e.span, offset) || e.key.as_ref().is_some_and(|k| contains(k, offset))
        })
        .max_by_key(|e| (e.depth, std::cmp::Reverse(e.span.len())))
}

/// The key a syntax error at `offset` is in, as well as a document that does not parse
/// tells: the last key the parser recovered on the error's line before it; else the array or
/// inline table whose value holds it; else, from the text, the table of the last header up to
/// the error's line and the key starting that line. Empty before any of them.
fn syntax_key(entries: &[Entry], text: &str, offset: usize) -> String {
    let offset = char_boundary(text, offset);
    let line_start = text[..offset].rfind('\n').map_or(0, |i| i + 1);
    let on_line = entries
        .iter()
        .filter_map(|e| e.key.as_ref().map(|k| (k.start, e)))
        .filter(|(start, _)| (line_start..=offset).contains(start))
        .max_by_key(|(start, e)| (*start, e.depth));
    if let Some((_, e)) = on_line {
        return e.path.clone();
    }
    // Recovered spans can be out of place: a value must come after its key.
    let inside = entries
        .iter()
        .filter(|e| matches!(e.value, DeValue::Array(_) | DeValue::Table(_)))
        .filter(|e| e.key.as_ref().is_some_and(|k| k.end <= e.span.start))
        .filter(|e| e.span.start < offset && offset < e.span.end)
        .max_by_key(|e| e.depth);
    if let Some(e) = inside {
        return e.path.clone();
    }
    // The text: headers up to the error's line, then the key its line starts with.
    let line_end = text[offset..].find('\n').map_or(text.len(), |i| offset + i);
    let mut table = String::new();
    let mut seen: Vec<String> = Vec::new();
    for line in text[..line_end].lines() {
        match header(line) {
            Some((name, true)) => {
                let index = seen.iter().filter(|n| **n == name).count();
                seen.push(name.clone());
                table = format!("{name}.{index}");
            }
            Some((name, false)) => table = name,
            None => {}
        }
    }
    let line = &text[line_start..line_end];
    let key = line
        .split_once('=')
        .map(|(k, _)| k.trim())
        .filter(|k| !k.is_empty() && line_start + line.find(k).unwrap_or(0) <= offset)
        .filter(|k| {
            k.chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
        });
    match key {
        Some(k) => join(&table, k),
        None => table,
    }
}

/// The table a line is the header of, and whether it is an array of tables' (`[[name]]`):
/// a bracketed key (the closing bracket may be missing) with nothing after it but a comment.
/// A line of a multi-line array (`[1.0, 2.0],`) is not one.
fn header(line: &str) -> Option<(String, bool)> {
    let line = line.trim();
    let (rest, array) = match line.strip_prefix("[[") {
        Some(rest) => (rest, true),
        None => (line.strip_prefix('[')?, false),
    };
    let close = if array { "]]" } else { "]" };
    let (name, after) = rest.split_once(close).unwrap_or((rest, ""));
    let after = after.trim();
    let name = name.trim();
    let key_like = name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | ' ' | '"' | '\''));
    (key_like && !name.is_empty() && (after.is_empty() || after.starts_with('#')))
        .then(|| (name.to_string(), array))
}

/// Location, key and message of a deserialization error. The parser places errors inside an
/// internally tagged enum (`[[obstacle]]`) at the whole table; those naming a field or
/// describing a value are moved to it.
fn serde_error(
    doc: &Spanned<DeTable>,
    entries: &[Entry],
    e: &toml::de::Error,
) -> (Range<usize>, String, String) {
    let message = e.message().trim().to_string();
    let span = e.span().unwrap_or(0..0);
    if span == doc.span() {
        // The document itself: a top-level key is missing.
        let key = backticked(&message, "missing field ").unwrap_or_default();
        return (span, key.to_string(), message);
    }
    let Some(hit) = entry_at(entries, span.start) else {
        return (span, String::new(), message);
    };
    if !(matches!(hit.value, DeValue::Table(_)) && hit.span == span) {
        return (span, hit.path.clone(), message);
    }
    // The error is the table's: find what in it the message is about.
    if let Some(field) = backticked(&message, "missing field ") {
        return (span, join(&hit.path, field), message);
    }
    let prefix = format!("{}.", hit.path);
    let mut inside: Vec<&Entry> = entries
        .iter()
        .filter(|e| e.path.starts_with(&prefix))
        .collect();
    inside.sort_by_key(|e| e.span.start);
    if let Some(field) = backticked(&message, "unknown field ") {
        let path = join(&hit.path, field);
        if let Some(e) = inside.iter().find(|e| e.path == path) {
            return (e.key.clone().unwrap_or(e.span.clone()), path, message);
        }
    }
    let described = ["invalid type: ", "invalid value: "]
        .iter()
        .find_map(|p| message.strip_prefix(p))
        .and_then(|rest| rest.split_once(", expected"))
        .map(|(what, _)| what);
    let length = message
        .strip_prefix("invalid length ")
        .and_then(|rest| rest.split_once(','))
        .and_then(|(n, _)| n.parse::<usize>().ok());
    let variant = backticked(&message, "unknown variant ").map(|v| format!("{v:?}"));
    let found = inside.iter().find(|e| match e.value {
        DeValue::Array(a) => described == Some("sequence") || length == Some(a.len()),
        DeValue::Table(_) => described == Some("map"),
        DeValue::String(s) => {
            let quoted = format!("{:?}", s.as_ref());
            described == Some(format!("string {quoted}").as_str()) || variant == Some(quoted)
        }
        DeValue::Integer(i) => described
            .and_then(|d| d.strip_prefix("integer `"))
            .and_then(|d| d.strip_suffix('`'))
            .is_some_and(|d| {
                d.parse::<i128>().ok() == i128::from_str_radix(i.as_str(), i.radix()).ok()
            }),
        DeValue::Float(f) => described
            .and_then(|d| d.strip_prefix("floating point `"))
            .and_then(|d| d.strip_suffix('`'))
            .and_then(|d| d.parse::<f64>().ok())
            .is_some_and(|d| f.as_str().parse::<f64>().is_ok_and(|v| v == d)),
        DeValue::Boolean(b) => described == Some(format!("boolean `{b}`").as_str()),
        DeValue::Datetime(_) => false,
    });
    match found {
        Some(e) => (e.span.clone(), e.path.clone(), message),
        None => (span, hit.path.clone(), message),
    }
}

/// The first backticked word after `prefix` at the start of `message`.
fn backticked<'m>(message: &'m str, prefix: &str) -> Option<&'m str> {
    let rest = message.strip_prefix(prefix)?.strip_prefix('`')?;
    rest.split_once('`').map(|(word, _)| word)
}

/// The span of the value at `key` (parts separated by dots, array elements by index), or of
/// the deepest value on the way that the document has (so that a missing key is placed at
/// the table that lacks it); the document's start when it has none of it.
fn locate(doc: &Spanned<DeTable>, key: &str) -> Range<usize> {
    enum Node<'a> {
        Table(&'a DeTable<'a>),
        Array(&'a DeArray<'a>),
        Leaf,
    }
    let mut span = 0..0;
    let mut node = Node::Table(doc.get_ref());
    for part in key.split('.').filter(|p| !p.is_empty()) {
        let next = match node {
            Node::Table(t) => t
                .iter()
                .find(|(k, _)| k.get_ref().as_ref() == part)
                .map(|(_, v)| v),
            Node::Array(a) => part.parse::<usize>().ok().and_then(|i| a.get(i)),
            Node::Leaf => None,
        };
        let Some(v) = next else { break };
        span = v.span();
        node = match v.get_ref() {
            DeValue::Table(t) => Node::Table(t),
            DeValue::Array(a) => Node::Array(a),
            _ => Node::Leaf,
        };
    }
    span
}

/// The fixed-length arrays have their length: the parser would drop extra numbers silently
/// (`center = [1, 2, 3]` read as `[1, 2]`). Values that are not arrays are left to the type
/// check.
fn check_tuples(doc: &Spanned<DeTable>) -> Result<(), Invalid> {
    let array_of = |v: &DeValue| match v {
        DeValue::Array(a) => Some(a.len()),
        _ => None,
    };
    let tables = |name: &str| -> Vec<(usize, &DeTable)> {
        match doc.get_ref().get(name).map(|v| v.get_ref()) {
            Some(DeValue::Array(a)) => a
                .iter()
                .enumerate()
                .filter_map(|(i, v)| match v.get_ref() {
                    DeValue::Table(t) => Some((i, t)),
                    _ => None,
                })
                .collect(),
            _ => Vec::new(),
        }
    };
    let check = |key: String, len: Option<usize>, want: usize, what: &str| match len {
        Some(n) if n != want => Err(Invalid::new(
            key,
            format!("must be {what}: {want} numbers, got {n}"),
        )),
        _ => Ok(()),
    };
    for (name, want, what) in [
        ("zone", 2, "[east_m, north_m]"),
        ("structure", 3, "[east_m, north_m, up_m]"),
    ] {
        for (i, t) in tables(name) {
            if let Some(DeValue::Array(points)) = t.get("polygon").map(|v| v.get_ref()) {
                for (j, point) in points.iter().enumerate() {
                    let key = format!("{name}.{i}.polygon.{j}");
                    check(key, array_of(point.get_ref()), want, what)?;
                }
            }
        }
    }
    for (i, t) in tables("zone") {
        if let Some(v) = t.get("bias_m") {
            let what = "[east_m, north_m]";
            check(format!("zone.{i}.bias_m"), array_of(v.get_ref()), 2, what)?;
        }
    }
    for (i, t) in tables("obstacle") {
        for (field, what) in [
            ("center", "[east_m, north_m]"),
            ("size", "[length_m, width_m]"),
        ] {
            if let Some(v) = t.get(field) {
                check(
                    format!("obstacle.{i}.{field}"),
                    array_of(v.get_ref()),
                    2,
                    what,
                )?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHIPPED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/scenarios/");

    fn shipped(name: &str) -> Scenario {
        let path = Path::new(SHIPPED).join(name);
        Scenario::from_file(&path).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Nine lines: what every scenario needs. Text appended to it starts on line 10.
    const BASE: &str = "\
duration_s = 60.0
[datum]
lat = 52.0
lon = 0.1
[[route.waypoint]]
east_m = 10.0
north_m = 0.0
[robot]
start = { east_m = 0.0, north_m = 0.0, heading_deg = 90.0 }
";

    const SONAR: &str = "\
[[sonar]]
name = \"front\"
model = \"lv_maxsonar_ez\"
mount = { x_m = 0.3, y_m = 0.0, z_m = 0.2, yaw_deg = 0.0 }
";

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::from_str(text, "t.toml")
    }

    /// The error of `text`, displayed.
    fn error(text: &str) -> String {
        parse(text).unwrap_err().to_string()
    }

    /// The error of BASE followed by `extra`, displayed.
    fn error_with(extra: &str) -> String {
        error(&format!("{BASE}{extra}"))
    }

    /// Length of the route from the robot's start through every waypoint, m.
    fn route_length_m(s: &Scenario) -> f64 {
        let mut at = [s.robot.start.east_m, s.robot.start.north_m];
        let mut length = 0.0;
        for (_, p, _) in s.waypoints_enu() {
            length += (p[0] - at[0]).hypot(p[1] - at[1]);
            at = p;
        }
        length
    }

    #[test]
    fn base_is_valid_and_defaults_apply() {
        let s = parse(BASE).unwrap();
        assert_eq!(s.name, "t");
        assert_eq!(s.description, None);
        assert_eq!(s.duration_s, 60.0);
        assert_eq!(s.seed, None);
        assert_eq!(s.datum.alt_m, 0.0);
        assert_eq!(s.robot.max_speed_mps, 1.5);
        assert_eq!(s.robot.max_accel_mps2, 1.0);
        assert_eq!(s.robot.max_turn_rate_dps, 60.0);
        assert_eq!(s.robot.track_width_m, 0.5);
        assert_eq!(s.robot.height_m, 0.5);
        assert_eq!(s.robot.footprint, Footprint::default());
        assert_eq!(s.robot.footprint.front_m, 0.35);
        assert_eq!(s.robot.footprint.half_width_m, 0.3);
        assert_eq!(s.robot.odometry.scale_error, 0.01);
        assert_eq!(s.robot.odometry.slip_sigma, 0.02);
        assert_eq!(s.robot.odometry.yaw_drift_dps, 0.05);
        assert_eq!(s.robot.odometry.rate_hz, 20.0);
        assert_eq!(s.gps, GpsParams::default());
        assert_eq!((s.gps.rate_hz, s.gps.baud, s.gps.sats), (5.0, 38400, 10));
        assert_eq!(
            (s.gps.sigma_m, s.gps.bias_sigma_m, s.gps.bias_tau_s),
            (0.5, 1.0, 120.0)
        );
        assert_eq!(
            (s.gps.hdop, s.gps.heading_sigma_deg, s.gps.variation_deg),
            (0.9, 1.0, 0.0)
        );
        assert!(s.gps.heading);
        assert!(s.sonar.is_empty() && s.obstacle.is_empty() && s.structure.is_empty());
        assert!(s.zone.is_empty() && s.fault.is_empty());
        assert_eq!(s.expect, Expect::default());
        assert_eq!(s.waypoints_enu(), vec![(String::new(), [10.0, 0.0], None)]);
    }

    #[test]
    fn section_defaults_apply() {
        let s = parse(&format!(
            "{BASE}{SONAR}\
[[obstacle]]
kind = \"box\"
center = [5.0, 5.0]
size = [1.0, 2.0]
[[obstacle]]
kind = \"cylinder\"
center = [5.0, -5.0]
radius_m = 0.5
[[zone]]
name = \"z\"
polygon = [[0, 0], [10, 0], [10, 10]]
[[expect.zone]]
name = \"z\"
"
        ))
        .unwrap();
        assert_eq!(s.sonar[0].sigma_m, 0.01);
        assert_eq!(s.sonar[0].beam_half_angle_deg, 15.0);
        assert_eq!(s.sonar[0].spec(), Some(model::LV_MAXSONAR_EZ));
        assert_eq!(
            s.obstacle[0],
            Obstacle::Box {
                name: None,
                center: [5.0, 5.0],
                size: [1.0, 2.0],
                yaw_deg: 0.0,
                height_m: 1.0
            }
        );
        assert_eq!(s.obstacle[1].height_m(), 1.0);
        let z = &s.zone[0];
        assert_eq!((z.edge_m, z.sats, z.hdop, z.error_m), (5.0, 4, 6.0, 15.0));
        assert_eq!(
            (z.multipath_bias_m, z.loss_after_s, z.recovery_s),
            (4.0, None, 8.0)
        );
        assert_eq!((z.bias_m, z.reported_error_scale), ([0.0, 0.0], 1.0));
        assert_eq!(s.expect.zone[0].p95_error_m, None);
    }

    #[test]
    fn a_zone_biases_and_over_confidence_are_read_and_checked() {
        let zone = "[[zone]]\nname = \"canyon\"\npolygon = [[0, 0], [10, 0], [10, 10]]\n";
        let s = parse(&format!(
            "{BASE}{zone}bias_m = [2.5, -1]\nreported_error_scale = 0.4\n"
        ))
        .unwrap();
        assert_eq!(s.zone[0].bias_m, [2.5, -1.0]);
        assert_eq!(s.zone[0].reported_error_scale, 0.4);
        for (extra, message) in [
            (
                "bias_m = [2.5]\n",
                "t.toml:13:10: zone.0.bias_m: must be [east_m, north_m]: 2 numbers, got 1",
            ),
            (
                "bias_m = [1, 2, 3]\n",
                "t.toml:13:10: zone.0.bias_m: must be [east_m, north_m]: 2 numbers, got 3",
            ),
            (
                "bias_m = 3.0\n",
                "t.toml:13:10: zone.0.bias_m: invalid type: floating point `3.0`, expected an \
                 array of length 2",
            ),
            (
                "bias_m = [0, nan]\n",
                "t.toml:13:14: zone.0.bias_m.1: must be a finite number, got NaN",
            ),
            (
                "bias_m = [80, 80]\n",
                "t.toml:13:10: zone.0.bias_m: is 113.1 m long; at most 100 m",
            ),
            (
                "reported_error_scale = 0\n",
                "t.toml:13:24: zone.0.reported_error_scale: must be between 0.05 and 1, got 0",
            ),
            (
                "reported_error_scale = 1.5\n",
                "t.toml:13:24: zone.0.reported_error_scale: must be between 0.05 and 1, got 1.5",
            ),
            (
                "reported_error_scale = \"half\"\n",
                "t.toml:13:24: zone.0.reported_error_scale: invalid type: string \"half\", \
                 expected f64",
            ),
        ] {
            assert_eq!(error_with(&format!("{zone}{extra}")), message, "{extra}");
        }
    }

    #[test]
    fn plain_parses() {
        let s = shipped("plain.toml");
        assert_eq!(s.name, "plain");
        assert_eq!(s.seed, Some(1));
        assert_eq!(s.route.waypoint.len(), 4);
        assert!((route_length_m(&s) - 300.0).abs() < 1e-9);
        let yaws: Vec<f64> = s.sonar.iter().map(|s| s.mount.yaw_deg).collect();
        assert_eq!(yaws, [30.0, 0.0, -30.0]);
        assert!(s.sonar.iter().all(|s| s.model == "lv_maxsonar_ez"));
        assert!(s.obstacle.is_empty() && s.structure.is_empty() && s.zone.is_empty());
        assert!(s.fault.is_empty());
        assert_eq!(s.expect.waypoints_reached, Some(WaypointsReached::All));
        assert_eq!(s.expect.route_done, Some(true));
        assert_eq!(s.expect.gps_error_p95_m, Some(3.0));
    }

    #[test]
    fn obstacles_parses() {
        let s = shipped("obstacles.toml");
        assert_eq!(s.route.waypoint.len(), 2);
        assert!((route_length_m(&s) - 80.0).abs() < 1e-9);
        assert_eq!(s.obstacle.len(), 4);
        let boxes = s
            .obstacle
            .iter()
            .filter(|o| matches!(o, Obstacle::Box { .. }))
            .count();
        assert_eq!(boxes, 2);
        let names: Vec<_> = s.obstacle.iter().map(|o| o.name().unwrap()).collect();
        assert_eq!(names, ["crate", "post", "bench", "tree"]);
        // The crate and the bench lie across the legs (east_m = 0, then north_m = 40).
        assert!(s.obstacle[0].contains([0.0, 14.0]));
        assert!(s.obstacle[2].contains([18.0, 40.0]));
        assert_eq!(s.expect.waypoints_reached, Some(WaypointsReached::All));
        assert_eq!(s.expect.min_clearance_m, Some(0.35));
        assert_eq!(s.expect.max_collisions, Some(0));
    }

    #[test]
    fn faults_parses() {
        let s = shipped("faults.toml");
        let w = s.waypoints_enu();
        assert_eq!(w.len(), 2);
        assert_eq!(w[0].0, "north");
        // The geodetic waypoints are 50 m north, then 50 m east.
        assert!(
            (w[0].1[0]).abs() < 0.05 && (w[0].1[1] - 50.0).abs() < 0.05,
            "{w:?}"
        );
        assert!((w[1].1[0] - 50.0).abs() < 0.05 && (w[1].1[1] - 50.0).abs() < 0.05);
        assert_eq!(w[1].2, Some(1.5));
        assert!((route_length_m(&s) - 100.0).abs() < 0.1);
        let faults: Vec<_> = s
            .fault
            .iter()
            .map(|f| (f.kind, f.device_name(), f.at_s, f.duration_s))
            .collect();
        assert_eq!(
            faults,
            [
                (FaultKind::GpsUnplugged, "gps", 20.0, 10.0),
                (FaultKind::SonarStuck, "front_right", 40.0, 8.0),
                (FaultKind::SonarSilent, "front", 55.0, 10.0),
            ]
        );
    }

    #[test]
    fn flyover_parses() {
        let s = shipped("flyover.toml");
        assert!((route_length_m(&s) - 300.0).abs() < 1e-9);
        // The deck, its two fascias, two pier caps of three faces, eight pier faces.
        assert_eq!(s.structure.len(), 17);
        assert!(s
            .structure
            .iter()
            .all(|st| st.mapped && st.facing.is_some()));
        let deck = &s.structure[0];
        assert!(deck.polygon.iter().all(|p| p[2] == 5.5));
        let along = |f: fn(f64, f64) -> f64| deck.polygon.iter().map(|p| p[1]).fold(f64::NAN, f);
        assert!(along(f64::max) - along(f64::min) >= 60.0);
        // Pier faces: vertical, on both sides of the route (east_m = 0 under the deck).
        let piers: Vec<_> = s
            .structure
            .iter()
            .filter(|st| st.name.starts_with("pier"))
            .collect();
        assert!(piers
            .iter()
            .all(|p| p.polygon.iter().all(|q| q[0] == p.polygon[0][0])));
        let west = piers.iter().filter(|p| p.polygon[0][0] < 0.0).count();
        assert_eq!((west, piers.len() - west), (4, 4));
        assert_eq!(s.zone.len(), 1);
        assert_eq!(s.zone[0].loss_after_s, Some(15.0));
        assert_eq!(s.zone[0].recovery_s, 8.0);
        // The fused position's expectations: the error under the deck, the switches, the
        // covariance where the filter models the error.
        assert_eq!(s.expect.zone.len(), 1);
        assert_eq!(s.expect.zone[0].p95_error_m, Some(0.5));
        assert_eq!(s.expect.max_switch_jump_m, Some(0.2));
        assert_eq!(s.expect.max_switch_latency_s, Some(1.1));
        assert_eq!(s.expect.ellipse_95.len(), 2);
        assert_eq!(s.expect.waypoints_reached, Some(WaypointsReached::All));
        // The cameras: up and ahead at the deck, left at the west piers, with the shipped rig.
        let mounts: Vec<_> = s
            .camera
            .iter()
            .map(|c| (c.name.as_str(), c.mount.pitch_deg, c.mount.yaw_deg, c.fps))
            .collect();
        assert_eq!(
            mounts,
            [("up", -45.0, 0.0, 10.0), ("left", 0.0, 90.0, 10.0)]
        );
        for c in &s.camera {
            assert!(c.rig_path.ends_with("config/rigs/example-5beam.toml"));
            assert!(c.loaded_rig.is_some() && !c.pulsed);
        }
    }

    #[test]
    fn readme_examples_parse() {
        let readme = std::fs::read_to_string(Path::new(SHIPPED).join("README.md")).unwrap();
        let blocks: Vec<&str> = readme
            .split("```toml\n")
            .skip(1)
            .map(|b| b.split("```").next().unwrap())
            .collect();
        assert_eq!(
            blocks.len(),
            7,
            "the minimal scenario, cameras, obstacles, structures, an over-confident zone, \
             ellipses, daemon settings"
        );
        let minimal = parse(blocks[0]).unwrap();
        assert_eq!(
            minimal.waypoints_enu(),
            vec![(String::new(), [0.0, 50.0], None)]
        );
        // The cameras' rigs are beside the scenarios, in config/rigs.
        let all = Scenario::from_str(&blocks.concat(), &format!("{SHIPPED}readme.toml")).unwrap();
        assert_eq!((all.obstacle.len(), all.structure.len()), (2, 2));
        assert_eq!(all.camera.len(), 2);
        assert_eq!(all.structure[1].facing, Some([1.0, 0.0, 0.0]));
        let canyon = all.zone.iter().find(|z| z.name == "canyon").unwrap();
        assert_eq!(
            (canyon.bias_m, canyon.reported_error_scale),
            ([2.5, 0.0], 0.4)
        );
        assert_eq!(all.expect.ellipse_95["laser_visual"], [0.85, 0.99]);
        let gate = all.daemon["gps"]["gate"]["settle_s"].as_float();
        assert_eq!(gate, Some(2.0));
    }

    #[test]
    fn waypoints_convert_both_ways() {
        let s = parse(&BASE.replace(
            "east_m = 10.0\nnorth_m = 0.0\n",
            "east_m = 10.0\nnorth_m = 0.0\nname = \"a\"\n[[route.waypoint]]\nlat = 52.001\nlon = 0.1\nradius_m = 2.0\n",
        ))
        .unwrap();
        let enu = s.waypoints_enu();
        assert_eq!(enu[0], ("a".to_string(), [10.0, 0.0], None));
        // 0.001 degrees of latitude at 52 degrees north: 111.26 m.
        assert!(
            enu[1].1[0].abs() < 1e-6 && (enu[1].1[1] - 111.26).abs() < 0.01,
            "{enu:?}"
        );
        assert_eq!(enu[1].2, Some(2.0));
        let geo = s.waypoints_geodetic();
        assert!((geo[1].1.lat_deg - 52.001).abs() < 1e-12 && geo[1].1.lon_deg == 0.1);
        let back = s.frame().to_enu(&geo[0].1);
        assert!(
            (back.e - 10.0).abs() < 1e-6 && back.n.abs() < 1e-6,
            "{back:?}"
        );
    }

    #[test]
    fn unreadable_file() {
        let e = Scenario::from_file(Path::new("/nonexistent/x.toml")).unwrap_err();
        assert_eq!((e.line, e.col), (0, 0));
        assert!(
            e.to_string()
                .starts_with("/nonexistent/x.toml: cannot read: "),
            "{e}"
        );
    }

    #[test]
    fn syntax_error() {
        let e = parse(&format!("{BASE}[gps]\nrate_hz = = 5\n")).unwrap_err();
        assert_eq!((e.line, e.col, e.key.as_str()), (11, 11, "gps.rate_hz"));
        assert_eq!(
            e.to_string(),
            "t.toml:11:11: gps.rate_hz: extra `=`, expected nothing"
        );
    }

    #[test]
    fn the_imu_is_off_without_its_section_and_has_its_defaults_with_one() {
        let s = parse(BASE).unwrap();
        assert_eq!(s.robot.imu, None);
        let s = parse(&format!("{BASE}[robot.imu]\nrate_hz = 50\n")).unwrap();
        assert_eq!(
            s.robot.imu,
            Some(Imu {
                rate_hz: 50.0,
                gyro_noise_dps: 0.1,
                gyro_bias_dps: 0.2,
                gyro_bias_walk_dps: 0.002,
            })
        );
        assert!(s.robot.imu.unwrap().publishes());
        let off = parse(&format!("{BASE}[robot.imu]\nrate_hz = 0\n")).unwrap();
        assert!(!off.robot.imu.unwrap().publishes());
    }

    #[test]
    fn imu_errors_name_their_key() {
        assert_eq!(
            error_with("[robot.imu]\nrate_hz = 200\n"),
            "t.toml:11:11: robot.imu.rate_hz: must be at most 100 Hz (a sample every world step \
             of 10 ms; 0: no IMU), got 200"
        );
        assert_eq!(
            error_with("[robot.imu]\nrate_hz = -1\n"),
            "t.toml:11:11: robot.imu.rate_hz: must be at least 0, got -1"
        );
        assert_eq!(
            error_with("[robot.imu]\nrate_hz = 50\ngyro_noise_dps = -0.1\n"),
            "t.toml:12:18: robot.imu.gyro_noise_dps: must be at least 0, got -0.1"
        );
        assert_eq!(
            error_with("[robot.imu]\nrate_hz = 50\ngyro_bias_dps = nan\n"),
            "t.toml:12:17: robot.imu.gyro_bias_dps: must be a finite number, got NaN"
        );
        assert_eq!(
            error_with("[robot.imu]\nrate_hz = 50\ngyro_bias_walk_dps = -1e-3\n"),
            "t.toml:12:22: robot.imu.gyro_bias_walk_dps: must be at least 0, got -0.001"
        );
        assert!(
            error_with("[robot.imu]\ngyro_noise_dps = 0.1\n").contains("missing field `rate_hz`"),
            "{}",
            error_with("[robot.imu]\ngyro_noise_dps = 0.1\n")
        );
        assert_eq!(
            error_with("[robot.imu]\nrate_hz = 50\naccel_noise = 0.1\n"),
            "t.toml:12:1: robot.imu.accel_noise: unknown field `accel_noise`, expected one of \
             `rate_hz`, `gyro_noise_dps`, `gyro_bias_dps`, `gyro_bias_walk_dps`"
        );
    }

    #[test]
    fn syntax_errors_name_their_key() {
        assert_eq!(
            error_with("[gps\nrate_hz = 5\n"),
            "t.toml:10:5: gps: unclosed table, expected `]`"
        );
        assert_eq!(
            error_with("[robot.footprint]\nfront_m = 0.3\nfront_m = 0.4\n"),
            "t.toml:12:1: robot.footprint.front_m: duplicate key"
        );
        assert_eq!(
            error_with("[[structure]]\nname = \"s\"\npolygon = [\n  [0, 0, 0],\n  [1, 0, 0]\n  [1, 1, 0],\n]\n"),
            "t.toml:15:3: structure.0.polygon: missing comma between array elements, expected `,`"
        );
        // Before any key or table.
        assert_eq!(
            error("= 5\n"),
            "t.toml:1:1: unquoted keys cannot be empty, expected letters, numbers, `-`, `_`"
        );
    }

    #[test]
    fn byte_order_mark_is_no_column() {
        assert_eq!(
            error("\u{feff}x = 1\n").split(", expected").next().unwrap(),
            "t.toml:1:1: x: unknown field `x`"
        );
    }

    #[test]
    fn unknown_key() {
        assert_eq!(
            error_with("[robot.odometry]\nrate_hz = 10\nyaw_drift = 0.1\n"),
            "t.toml:12:1: robot.odometry.yaw_drift: unknown field `yaw_drift`, expected one of \
             `scale_error`, `slip_sigma`, `yaw_drift_dps`, `rate_hz`"
        );
    }

    #[test]
    fn type_error() {
        assert_eq!(
            error_with("[gps]\nheading = \"yes\"\n"),
            "t.toml:11:11: gps.heading: invalid type: string \"yes\", expected a boolean"
        );
    }

    #[test]
    fn missing_keys() {
        assert_eq!(
            error(&BASE.replace("duration_s = 60.0\n", "")),
            "t.toml:1:1: duration_s: missing field `duration_s`"
        );
        assert_eq!(
            error(&BASE.replace("lat = 52.0\n", "")),
            "t.toml:2:1: datum.lat: missing field `lat`"
        );
    }

    #[test]
    fn zone_needs_three_points() {
        assert_eq!(
            error_with("[[zone]]\nname = \"bridge\"\npolygon = [[0, 0], [10, 0]]\n"),
            "t.toml:12:11: zone.0.polygon: needs at least 3 points, got 2"
        );
    }

    #[test]
    fn zone_must_be_simple() {
        // A bow tie: the edge 2-3 crosses the edge 0-1.
        assert_eq!(
            error_with("[[zone]]\nname = \"z\"\npolygon = [[0, 0], [10, 10], [10, 0], [0, 10]]\n"),
            "t.toml:12:30: zone.0.polygon.2: the edge from point 2 to point 3 meets the edge \
             from point 0 to point 1; the polygon must be simple"
        );
    }

    #[test]
    fn polygon_must_not_close_itself() {
        assert_eq!(
            error_with("[[zone]]\nname = \"z\"\npolygon = [[0, 0], [10, 0], [10, 10], [0, 0]]\n"),
            "t.toml:12:39: zone.0.polygon.3: repeats point 0: the polygon closes itself, \
             leave the last point out"
        );
    }

    #[test]
    fn point_length_is_checked() {
        assert_eq!(
            error_with("[[zone]]\nname = \"z\"\npolygon = [[0, 0], [10, 0, 1], [10, 10]]\n"),
            "t.toml:12:20: zone.0.polygon.1: must be [east_m, north_m]: 2 numbers, got 3"
        );
    }

    #[test]
    fn structure_must_be_planar() {
        let text = format!(
            "{BASE}[[structure]]\nname = \"wall\"\npolygon = [\n  [0.0, 0.0, 0.0],\n  \
             [10.0, 0.0, 0.0],\n  [10.0, 0.0, 3.0],\n  [0.0, 0.05, 3.0],\n]\n"
        );
        assert_eq!(
            error(&text),
            "t.toml:16:3: structure.0.polygon.3: is 0.050 m off the plane of points 0, 1 and 2; \
             a structure must be planar within 0.01 m"
        );
    }

    #[test]
    fn structure_must_not_be_a_line() {
        assert_eq!(
            error_with(
                "[[structure]]\nname = \"s\"\npolygon = [[0, 0, 0], [1, 0, 0], [2, 0, 0.001]]\n"
            ),
            "t.toml:12:11: structure.0.polygon: all points lie within 0.01 m of one line: \
             the polygon encloses no area"
        );
    }

    #[test]
    fn waypoint_takes_one_pair() {
        let text = BASE.replace("north_m = 0.0\n", "north_m = 0.0\nlat = 52.0\nlon = 0.1\n");
        assert_eq!(
            error(&text),
            "t.toml:8:7: route.waypoint.0.lat: give either east_m and north_m or lat and lon, not both"
        );
        let text = BASE.replace("north_m = 0.0\n", "");
        assert_eq!(
            error(&text),
            "t.toml:6:10: route.waypoint.0.east_m: east_m needs north_m beside it"
        );
        let text = BASE.replace("east_m = 10.0\nnorth_m = 0.0\n", "radius_m = 1.0\n");
        assert_eq!(
            error(&text),
            "t.toml:5:1: route.waypoint.0: needs a position: east_m and north_m, or lat and lon"
        );
    }

    #[test]
    fn unknown_sonar_model() {
        let text = format!("{BASE}{}", SONAR.replace("lv_maxsonar_ez", "srf05"));
        assert_eq!(
            error(&text),
            "t.toml:12:9: sonar.0.model: unknown model `srf05`; use one of \
             [\"lv_maxsonar_ez\", \"hrlv_maxsonar_ez\"]"
        );
        let text = format!("{BASE}{}", SONAR.replace("lv_maxsonar_ez", "hc_sr04"));
        assert_eq!(
            error(&text),
            "t.toml:12:9: sonar.0.model: `hc_sr04` has no serial output, which the simulator \
             writes; use one of [\"lv_maxsonar_ez\", \"hrlv_maxsonar_ez\"]"
        );
    }

    #[test]
    fn sonar_mount_keys_are_located() {
        assert_eq!(
            error_with(&SONAR.replace("yaw_deg = 0.0", "yaw_deg = 0.0, pitch_deg = 1.0")),
            "t.toml:13:59: sonar.0.mount.pitch_deg: unknown field `pitch_deg`, expected one of \
             `x_m`, `y_m`, `z_m`, `yaw_deg`"
        );
        assert_eq!(
            error_with(&SONAR.replace("z_m = 0.2, ", "")),
            "t.toml:13:9: sonar.0.mount.z_m: missing field `z_m`"
        );
        assert_eq!(
            error_with(&SONAR.replace("y_m = 0.0", "y_m = \"left\"")),
            "t.toml:13:28: sonar.0.mount.y_m: invalid type: string \"left\", expected f64"
        );
    }

    #[test]
    fn sonar_mount_inside_footprint() {
        // 4 mm outside is within the tolerance; 6 mm is not.
        parse(&format!(
            "{BASE}{}",
            SONAR.replace("x_m = 0.3", "x_m = 0.354")
        ))
        .unwrap();
        assert_eq!(
            error_with(&SONAR.replace("x_m = 0.3", "x_m = 0.356")),
            "t.toml:13:17: sonar.0.mount.x_m: 0.356 m is outside the footprint, which runs \
             from x = -0.35 to 0.35 m"
        );
    }

    #[test]
    fn sonar_names_are_unique() {
        assert_eq!(
            error_with(&format!("{SONAR}{SONAR}")),
            "t.toml:15:8: sonar.1.name: `front` is already the name of sonar.0"
        );
    }

    #[test]
    fn fault_names_a_sonar() {
        let fault =
            "[[fault]]\nkind = \"sonar_silent\"\ndevice = \"rear\"\nat_s = 5.0\nduration_s = 1.0\n";
        assert_eq!(
            error_with(&format!("{SONAR}{fault}")),
            "t.toml:16:10: fault.0.device: `rear` names no sonar; sonars are [\"front\"]"
        );
        let fault = "[[fault]]\nkind = \"sonar_stuck\"\nat_s = 5.0\nduration_s = 1.0\n";
        assert_eq!(
            error_with(&format!("{SONAR}{fault}")),
            "t.toml:14:1: fault.0.device: a sonar_stuck fault needs `device`, the name of a sonar"
        );
        let fault =
            "[[fault]]\nkind = \"gps_unplugged\"\ndevice = \"gps\"\nat_s = 5.0\nduration_s = 1.0\n";
        assert_eq!(
            error_with(fault),
            "t.toml:12:10: fault.0.device: a gps_unplugged fault takes no device (there is one receiver)"
        );
    }

    #[test]
    fn faults_of_one_device_do_not_overlap() {
        let faults = "\
[[fault]]
kind = \"sonar_stuck\"
device = \"front\"
at_s = 10.0
duration_s = 5.0
[[fault]]
kind = \"gps_unplugged\"
at_s = 12.0
duration_s = 5.0
[[fault]]
kind = \"sonar_silent\"
device = \"front\"
at_s = 14.5
duration_s = 5.0
";
        assert_eq!(
            error_with(&format!("{SONAR}{faults}")),
            "t.toml:26:8: fault.2.at_s: 14.5 to 19.5 s overlaps fault.0 (sonar_stuck of front, \
             10 to 15 s); faults of one device must not overlap"
        );
        // End to start is no overlap.
        parse(&format!("{BASE}{SONAR}{}", faults.replace("14.5", "15.0"))).unwrap();
    }

    /// A camera looking up, with the shipped 5-beam rig (absolute path); lines 10 to 13 after
    /// BASE.
    fn camera(name: &str) -> String {
        format!(
            "[[camera]]\nname = \"{name}\"\nrig = \"{SHIPPED}../rigs/example-5beam.toml\"\n\
             mount = {{ z_m = 0.4, pitch_deg = -90.0 }}\n"
        )
    }

    #[test]
    fn cameras_parse_with_their_rigs_and_defaults() {
        let s = parse(&format!(
            "{BASE}{}{}fps = 5\npulsed = true\n",
            camera("up"),
            camera("side")
        ))
        .unwrap();
        let (up, side) = (&s.camera[0], &s.camera[1]);
        assert_eq!((up.name.as_str(), up.fps, up.pulsed), ("up", 10.0, false));
        assert_eq!((side.fps, side.pulsed), (5.0, true));
        assert_eq!(
            up.mount,
            Mount {
                z_m: 0.4,
                pitch_deg: -90.0,
                ..Mount::default()
            }
        );
        assert!(up.rig_path.is_absolute() && up.rig_path.ends_with("example-5beam.toml"));
        assert_eq!(up.loaded_rig.as_ref().map(|r| r.beams.len()), Some(5));
        assert_eq!(s.camera("side").map(|c| c.fps), Some(5.0));
    }

    #[test]
    fn a_rig_is_found_beside_the_scenario() {
        let text =
            format!("{BASE}[[camera]]\nname = \"up\"\nrig = \"../rigs/example-3beam.toml\"\n");
        let file = format!("{SHIPPED}t.toml");
        let s = Scenario::from_str(&text, &file).unwrap();
        let rig = s.camera[0].loaded_rig.as_ref().unwrap();
        assert_eq!(rig.beams.len(), 3);
        assert!(s.camera[0].rig_path.is_absolute());
        // From elsewhere, the same text finds no rig: the error is at the rig's value.
        let e = Scenario::from_str(&text, "/nonexistent/t.toml").unwrap_err();
        assert_eq!((e.line, e.col, e.key.as_str()), (12, 7, "camera.0.rig"));
        assert!(
            e.message
                .starts_with("the rig does not load: /nonexistent/../rigs/example-3beam.toml: "),
            "{e}"
        );
    }

    #[test]
    fn a_rig_that_does_not_load_is_the_rig_keys_error() {
        let dir = std::env::temp_dir().join(format!("umbra-sim-rig-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // Two beams cannot measure a plane: the daemon's rig check refuses it.
        let three =
            std::fs::read_to_string(format!("{SHIPPED}../rigs/example-3beam.toml")).unwrap();
        let two = three.rsplit_once("[[laser]]").unwrap().0;
        std::fs::write(dir.join("two.toml"), two).unwrap();
        let text = format!("{BASE}[[camera]]\nname = \"up\"\nrig = \"two.toml\"\n");
        let e = Scenario::from_str(&text, dir.join("t.toml").to_str().unwrap()).unwrap_err();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!((e.line, e.col, e.key.as_str()), (12, 7, "camera.0.rig"));
        assert!(e.message.contains("two.toml"), "{e}");
        assert!(e.message.contains("at least 3"), "{e}");
    }

    #[test]
    fn camera_errors_are_located() {
        assert_eq!(
            error_with(&camera("up").replace("pitch_deg", "pitch")),
            "t.toml:13:22: camera.0.mount.pitch: unknown field `pitch`, expected one of `x_m`, \
             `y_m`, `z_m`, `roll_deg`, `pitch_deg`, `yaw_deg`"
        );
        assert_eq!(
            error_with(&camera("up").replace("-90.0", "-200.0")),
            "t.toml:13:34: camera.0.mount.pitch_deg: must be between -180 and 180 degrees, got -200"
        );
        assert_eq!(
            error_with(&camera("up").replace("z_m = 0.4", "z_m = -0.1")),
            "t.toml:13:17: camera.0.mount.z_m: -0.1 m is below the ground"
        );
        assert_eq!(
            error_with(&format!("{}fps = 0\n", camera("up"))),
            "t.toml:14:7: camera.0.fps: must be more than 0, got 0"
        );
        assert_eq!(
            error_with(&format!("{}fps = 200.0\n", camera("up"))),
            "t.toml:14:7: camera.0.fps: must be at most 100 (one frame per 10 ms step of the \
             world), got 200"
        );
        assert_eq!(
            error_with(&format!("{}{}", camera("up"), camera("up"))),
            "t.toml:15:8: camera.1.name: `up` is already the name of camera.0"
        );
        assert_eq!(
            error_with(&format!("{SONAR}{}", camera("front"))),
            "t.toml:15:8: camera.0.name: `front` is already the name of sonar.0; devices need \
             names of their own"
        );
        assert_eq!(
            error_with(&camera("up").replace("name = \"up\"\n", "")),
            "t.toml:10:1: camera.0.name: missing field `name`"
        );
        let five: String = (0..5).map(|i| camera(&format!("c{i}"))).collect();
        assert_eq!(
            error_with(&five),
            "t.toml:26:1: camera.4: at most 4 cameras (the daemon's limit), got 5"
        );
    }

    #[test]
    fn camera_faults_name_a_camera() {
        let fault = |kind: &str, device: &str, at: f64| {
            format!("[[fault]]\nkind = \"{kind}\"\n{device}at_s = {at}\nduration_s = 5.0\n")
        };
        let up = camera("up");
        let s = parse(&format!(
            "{BASE}{up}{}{}",
            fault("camera_dark", "device = \"up\"\n", 10.0),
            fault("lasers_off", "device = \"up\"\n", 15.0)
        ))
        .unwrap();
        let kinds: Vec<_> = s.fault.iter().map(|f| (f.kind, f.device_name())).collect();
        assert_eq!(
            kinds,
            [(FaultKind::CameraDark, "up"), (FaultKind::LasersOff, "up")]
        );
        assert_eq!(
            error_with(&format!(
                "{up}{}",
                fault("camera_dark", "device = \"down\"\n", 1.0)
            )),
            "t.toml:16:10: fault.0.device: `down` names no camera; cameras are [\"up\"]"
        );
        assert_eq!(
            error_with(&format!(
                "{SONAR}{}",
                fault("lasers_off", "device = \"front\"\n", 1.0)
            )),
            "t.toml:16:10: fault.0.device: `front` names no camera; the scenario has no cameras"
        );
        assert_eq!(
            error_with(&format!("{up}{}", fault("lasers_off", "", 1.0))),
            "t.toml:14:1: fault.0.device: a lasers_off fault needs `device`, the name of a camera"
        );
        assert_eq!(
            error_with(&format!(
                "{up}{}{}",
                fault("camera_dark", "device = \"up\"\n", 10.0),
                fault("lasers_off", "device = \"up\"\n", 12.0)
            )),
            "t.toml:22:8: fault.1.at_s: 12 to 17 s overlaps fault.0 (camera_dark of up, 10 to \
             15 s); faults of one device must not overlap"
        );
    }

    #[test]
    fn obstacle_errors_point_into_the_table() {
        // The obstacle is an internally tagged enum: the parser places these at the table.
        let obstacle = "[[obstacle]]\nkind = \"box\"\ncenter = [5.0, 5.0]\nsize = [1.0, 1.0]\n";
        assert_eq!(
            error_with(&format!("{obstacle}radius_m = 1.0\n")),
            "t.toml:14:1: obstacle.0.radius_m: unknown field `radius_m`, expected one of \
             `name`, `center`, `size`, `yaw_deg`, `height_m`"
        );
        assert_eq!(
            error_with(&format!("{obstacle}height_m = \"tall\"\n")),
            "t.toml:14:12: obstacle.0.height_m: invalid type: string \"tall\", expected f64"
        );
        assert_eq!(
            error_with(&obstacle.replace("kind = \"box\"", "kind = \"sphere\"")),
            "t.toml:11:8: obstacle.0.kind: unknown variant `sphere`, expected `box` or `cylinder`"
        );
        assert_eq!(
            error_with(&obstacle.replace("size = [1.0, 1.0]\n", "")),
            "t.toml:10:1: obstacle.0.size: missing field `size`"
        );
        assert_eq!(
            error_with(&obstacle.replace("[5.0, 5.0]", "[5.0, 5.0, 0.0]")),
            "t.toml:12:10: obstacle.0.center: must be [east_m, north_m]: 2 numbers, got 3"
        );
        assert_eq!(
            error_with(&obstacle.replace("[5.0, 5.0]", "[0.2, 0.0]")),
            "t.toml:12:10: obstacle.0.center: the robot starts inside this obstacle \
             (robot.start at [0, 0])"
        );
    }

    #[test]
    fn value_checks() {
        assert_eq!(
            error_with("[gps]\nrate_hz = 3\n"),
            "t.toml:11:11: gps.rate_hz: 3 Hz is not a receiver rate; use one of [1, 2, 4, 5, 10]"
        );
        assert_eq!(
            error(&BASE.replace("duration_s = 60.0", "duration_s = -1.0")),
            "t.toml:1:14: duration_s: must be more than 0, got -1"
        );
        assert_eq!(
            error_with("[expect]\nwaypoints_reached = 2\n"),
            "t.toml:11:21: expect.waypoints_reached: 2 is more than the route's 1 waypoints"
        );
        assert_eq!(
            error_with("[expect]\nwaypoints_reached = \"most\"\n"),
            "t.toml:11:21: expect.waypoints_reached: invalid value: string \"most\", expected \
             \"all\" or a number of waypoints"
        );
        assert_eq!(
            error_with("[[expect.zone]]\nname = \"tunnel\"\np95_error_m = 5.0\n"),
            "t.toml:11:8: expect.zone.0.name: `tunnel` names no zone; the scenario has no zones"
        );
    }
}
