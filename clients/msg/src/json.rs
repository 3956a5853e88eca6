//! The JSON encoding of the bus payloads: one object per sample, on one line, always with
//! `"topic"` first (feature `json`); and of the waypoints the control service answers with,
//! one object per waypoint, without `"topic"`.
//!
//! This is the one place the encoding lives, so that every program that prints samples as JSON
//! (`umbractl --format json`, the daemon's replay dump) prints the same field names and values.
//! The shapes are a contract: `umbractl --help` documents them (JSON OUTPUT), and other programs
//! parse them. Keys come out in the documented order (serde_json's `preserve_order`). Unknown
//! values are `null`: NaN or infinite floats, negative counts, monotonic times of 0 ("never"),
//! [`crate::UTC_UNKNOWN`] times. Codes are their machine names (`reason::name`,
//! `device_state::name`, ...). Strings from the bus (device names, paths, errors) come from
//! another process: JSON escaping keeps them harmless, so they are encoded as read.
//!
//! Pure: payloads in, strings out, no I/O and no clock.

use serde_json::{Map, Value};

use crate::control::RouteWaypoint;
use crate::{
    device_kind, device_state, fixed_str, guidance_command, guidance_reason, heading_source,
    iso8601_utc_ms, low_latency, obstacle_flags, obstacle_level, plane_refusal, position_source,
    reason, sector, sonar_validity, topic, view_prior, view_refusal, DeviceEntry, DeviceStatus,
    GpsFix, Guidance, Imu, ObstacleState, Odometry, PlaneObservation, Position, SimTruth,
    ViewObservation,
};

/// An `odometry` sample as one JSON object: `topic, seq, mono_ns, left_m, right_m, speed_mps,
/// yaw_rate_dps, track_width_m`.
pub fn odometry(o: &Odometry) -> String {
    let mut m = Obj::new();
    m.insert("topic", topic::ODOMETRY.into());
    m.insert("seq", o.header.seq.into());
    m.insert("mono_ns", o.header.mono_ns.into());
    m.insert("left_m", number(o.left_m));
    m.insert("right_m", number(o.right_m));
    m.insert("speed_mps", number(o.speed_mps));
    m.insert("yaw_rate_dps", number(o.yaw_rate_dps));
    m.insert("track_width_m", number(o.track_width_m));
    m.finish()
}

/// An `imu` sample as one JSON object: `topic, seq, mono_ns, rate_x_dps, rate_y_dps,
/// rate_z_dps, accel_x_mps2, accel_y_mps2, accel_z_mps2` (null: not measured).
pub fn imu(i: &Imu) -> String {
    let mut m = Obj::new();
    m.insert("topic", topic::IMU.into());
    m.insert("seq", i.header.seq.into());
    m.insert("mono_ns", i.header.mono_ns.into());
    m.insert("rate_x_dps", number(i.rate_x_dps));
    m.insert("rate_y_dps", number(i.rate_y_dps));
    m.insert("rate_z_dps", number(i.rate_z_dps));
    m.insert("accel_x_mps2", number(i.accel_x_mps2));
    m.insert("accel_y_mps2", number(i.accel_y_mps2));
    m.insert("accel_z_mps2", number(i.accel_z_mps2));
    m.finish()
}

/// A `sim_truth` sample as one JSON object: `topic, seq, mono_ns, time, sim_time_s, lat, lon,
/// alt_hae_m, east_m, north_m, up_m, heading_deg, speed_mps, turn_rate_dps, clearance_m`
/// (null without obstacles), `collisions, zone` (null when in the open).
pub fn sim_truth(t: &SimTruth) -> String {
    let mut m = Obj::new();
    m.insert("topic", topic::SIM_TRUTH.into());
    m.insert("seq", t.header.seq.into());
    m.insert("mono_ns", t.header.mono_ns.into());
    m.insert(
        "time",
        iso8601_utc_ms(t.header.utc_ns).map_or(Value::Null, Value::String),
    );
    m.insert("sim_time_s", number(t.sim_time_s));
    m.insert("lat", number(t.lat_deg));
    m.insert("lon", number(t.lon_deg));
    m.insert("alt_hae_m", number(t.alt_hae_m));
    m.insert("east_m", number(t.east_m));
    m.insert("north_m", number(t.north_m));
    m.insert("up_m", number(t.up_m));
    m.insert("heading_deg", number(t.heading_deg));
    m.insert("speed_mps", number(t.speed_mps));
    m.insert("turn_rate_dps", number(t.turn_rate_dps));
    m.insert("clearance_m", number(t.clearance_m));
    m.insert("collisions", t.collisions.into());
    m.insert("zone", count(t.zone));
    m.finish()
}

/// A `gps` sample as one JSON object; keys in the documented order.
pub fn gps(fix: &GpsFix) -> String {
    let mut o = Obj::new();
    o.insert("topic", topic::GPS.into());
    o.insert("seq", fix.header.seq.into());
    o.insert("mono_ns", fix.header.mono_ns.into());
    o.insert(
        "time",
        iso8601_utc_ms(fix.header.utc_ns).map_or(Value::Null, Value::String),
    );
    o.insert("mode", fix.mode.into());
    o.insert("quality", count(fix.quality.into()));
    o.insert("lat", number(fix.lat_deg));
    o.insert("lon", number(fix.lon_deg));
    o.insert("alt_msl_m", number(fix.alt_msl_m));
    o.insert("alt_hae_m", number(fix.alt_hae_m));
    o.insert("speed_mps", number(fix.speed_mps));
    o.insert("track_deg", number(fix.track_deg));
    o.insert("sats_used", count(fix.sats_used.into()));
    o.insert("sats_visible", count(fix.sats_visible.into()));
    o.insert("hdop", number(fix.hdop));
    o.insert("vdop", number(fix.vdop));
    o.insert("pdop", number(fix.pdop));
    o.insert("epe_h_m", number(fix.epe_h_m));
    o.insert("heading_true_deg", number(fix.heading_true_deg));
    o.insert("usable", (fix.usable != 0).into());
    o.insert(
        "unusable_reason",
        match fix.unusable_reason {
            reason::NONE => Value::Null,
            code => reason::name(code).into(),
        },
    );
    o.finish()
}

/// A `position` sample as one JSON object: `topic, seq, mono_ns, time` (null until a GPS fix
/// has tied the clocks), `source` (its name), `usable, lat, lon, alt_hae_m, east_m, north_m,
/// up_m, vel_east_mps, vel_north_mps, heading_deg, roll_deg, pitch_deg, cov_en_m2` (`[ee, en,
/// nn]`), `var_up_m2, var_heading_deg2, age_gps_s, age_laser_s, age_odometry_s,
/// planes_matched, transitions`.
pub fn position(p: &Position) -> String {
    let mut o = Obj::new();
    o.insert("topic", topic::POSITION.into());
    o.insert("seq", p.header.seq.into());
    o.insert("mono_ns", p.header.mono_ns.into());
    o.insert(
        "time",
        iso8601_utc_ms(p.header.utc_ns).map_or(Value::Null, Value::String),
    );
    o.insert("source", position_source::name(p.source).into());
    o.insert("usable", (p.usable != 0).into());
    o.insert("lat", number(p.lat_deg));
    o.insert("lon", number(p.lon_deg));
    o.insert("alt_hae_m", number(p.alt_hae_m));
    o.insert("east_m", number(p.east_m));
    o.insert("north_m", number(p.north_m));
    o.insert("up_m", number(p.up_m));
    o.insert("vel_east_mps", number(p.vel_east_mps));
    o.insert("vel_north_mps", number(p.vel_north_mps));
    o.insert("heading_deg", number(p.heading_deg));
    o.insert("roll_deg", number(p.roll_deg));
    o.insert("pitch_deg", number(p.pitch_deg));
    o.insert("cov_en_m2", numbers(&p.cov_en_m2));
    o.insert("var_up_m2", number(p.var_up_m2));
    o.insert("var_heading_deg2", number(p.var_heading_deg2));
    o.insert("age_gps_s", number(p.age_gps_s));
    o.insert("age_laser_s", number(p.age_laser_s));
    o.insert("age_odometry_s", number(p.age_odometry_s));
    o.insert("planes_matched", p.planes_matched.into());
    o.insert("transitions", p.transitions.into());
    o.insert("constrained_axes", p.constrained_axes.into());
    o.finish()
}

/// A `devices` sample as one JSON object with every device in a `"devices"` array.
pub fn devices(status: &DeviceStatus) -> String {
    let mut o = devices_head(status);
    o.insert(
        "devices".into(),
        Value::Array(
            status
                .entries()
                .iter()
                .map(|e| Value::Object(device_fields(e, Map::new())))
                .collect(),
        ),
    );
    Value::Object(o).to_string()
}

/// A `devices` sample as one JSON object per device (what `umbractl devices --format json`
/// prints): the sample's `topic`, `seq` and `mono_ns`, then the device's fields.
pub fn device_lines(status: &DeviceStatus) -> Vec<String> {
    status
        .entries()
        .iter()
        .map(|e| Value::Object(device_fields(e, devices_head(status))).to_string())
        .collect()
}

/// An `obstacles` sample as one JSON object: `topic, seq, mono_ns, cycle, flags` (names),
/// `caution_m, stop_m`, `sectors` (left, centre, right), `nearest` (null when nothing is seen),
/// `sensors`, and the `missing` and `out_of_order` sensor ids of the cycle.
pub fn obstacles(state: &ObstacleState) -> String {
    let mut o = Obj::new();
    o.insert("topic", topic::OBSTACLES.into());
    o.insert("seq", state.header.seq.into());
    o.insert("mono_ns", state.header.mono_ns.into());
    o.insert("cycle", state.cycle.into());
    o.insert(
        "flags",
        obstacle_flags::names(state.flags)
            .map(Value::from)
            .collect::<Vec<_>>()
            .into(),
    );
    o.insert("caution_m", number(state.caution_m));
    o.insert("stop_m", number(state.stop_m));
    let sectors = state
        .sectors
        .iter()
        .zip([sector::LEFT, sector::CENTRE, sector::RIGHT])
        .map(|(s, code)| {
            let mut o = Map::new();
            o.insert("sector".into(), sector::name(code).into());
            o.insert("nearest_m".into(), number(s.nearest_m));
            o.insert("nearest_sensor".into(), count(s.nearest_sensor.into()));
            o.insert("level".into(), obstacle_level::name(s.level).into());
            o.insert("blind".into(), (s.blind != 0).into());
            o.insert("sensors".into(), mask_ids(s.sensors_mask));
            o.insert("usable".into(), mask_ids(s.usable_mask));
            Value::Object(o)
        })
        .collect::<Vec<_>>();
    o.insert("sectors", sectors.into());
    let nearest = if state.nearest_sensor < 0 {
        Value::Null
    } else {
        let mut n = Map::new();
        n.insert("sensor".into(), state.nearest_sensor.into());
        n.insert(
            "sector".into(),
            match u8::try_from(state.nearest_sector) {
                Ok(code) => sector::name(code).into(),
                Err(_) => Value::Null,
            },
        );
        n.insert("range_m".into(), number(state.nearest_range_m));
        n.insert("bearing_deg".into(), number(state.nearest_bearing_deg));
        n.insert("x_m".into(), number(state.nearest_x_m));
        n.insert("y_m".into(), number(state.nearest_y_m));
        Value::Object(n)
    };
    o.insert("nearest", nearest);
    let sensors = state
        .entries()
        .iter()
        .map(|e| {
            let mut o = Map::new();
            o.insert("id".into(), e.id.into());
            o.insert("validity".into(), sonar_validity::name(e.validity).into());
            o.insert("range_m".into(), number(e.range_m));
            o.insert("raw_value".into(), count(e.raw_value));
            o.insert(
                "age_ns".into(),
                if e.age_ns < 0 {
                    Value::Null
                } else {
                    e.age_ns.into()
                },
            );
            o.insert("fresh".into(), (e.fresh != 0).into());
            o.insert("stuck".into(), (e.stuck != 0).into());
            Value::Object(o)
        })
        .collect::<Vec<_>>();
    o.insert("sensors", sensors.into());
    o.insert("missing", mask_ids(state.missing_mask));
    o.insert("out_of_order", mask_ids(state.out_of_order_mask));
    o.finish()
}

/// A `laser` sample as one JSON object: `topic, seq, mono_ns, frame_mono_ns, processing_ns,
/// camera_id, ok`, `refusal` (its name, null when ok) and `refusal_laser`, the plane
/// (`distance_mm, perpendicular_mm, normal, theta_x_deg, theta_y_deg` and their sigmas, then
/// `body_normal, body_perpendicular_mm`; null when refused) and `spots` (`laser, u, v,
/// point_mm, residual_mm, inlier`).
pub fn laser(obs: &PlaneObservation) -> String {
    let mut o = Obj::new();
    o.insert("topic", topic::LASER.into());
    o.insert("seq", obs.header.seq.into());
    o.insert("mono_ns", obs.header.mono_ns.into());
    o.insert("frame_mono_ns", mono_or_never(obs.frame_mono_ns));
    o.insert("processing_ns", obs.processing_ns.into());
    o.insert("camera_id", obs.camera_id.into());
    o.insert("ok", (obs.ok != 0).into());
    o.insert(
        "refusal",
        if obs.refusal_reason == plane_refusal::NONE {
            Value::Null
        } else {
            plane_refusal::name(obs.refusal_reason).into()
        },
    );
    o.insert("refusal_laser", count(obs.refusal_laser));
    o.insert("distance_mm", number(obs.distance_mm));
    o.insert("perpendicular_mm", number(obs.perpendicular_mm));
    o.insert("normal", numbers(&obs.normal));
    o.insert("theta_x_deg", number(obs.theta_x_deg));
    o.insert("theta_y_deg", number(obs.theta_y_deg));
    o.insert("sigma_distance_mm", number(obs.sigma_distance_mm));
    o.insert("sigma_theta_x_deg", number(obs.sigma_theta_x_deg));
    o.insert("sigma_theta_y_deg", number(obs.sigma_theta_y_deg));
    o.insert("body_normal", numbers(&obs.body_normal));
    o.insert("body_perpendicular_mm", number(obs.body_perpendicular_mm));
    let spots = obs
        .entries()
        .iter()
        .map(|s| {
            let mut o = Map::new();
            o.insert("laser".into(), s.laser.into());
            o.insert("u".into(), number(s.u));
            o.insert("v".into(), number(s.v));
            o.insert("point_mm".into(), numbers(&s.point_mm));
            o.insert("residual_mm".into(), number(s.residual_mm));
            o.insert("inlier".into(), (s.inlier != 0).into());
            Value::Object(o)
        })
        .collect::<Vec<_>>();
    o.insert("spots", spots.into());
    o.finish()
}

/// A `view` sample as one JSON object: `topic, seq, mono_ns, frame_mono_ns,
/// subject_frame_mono_ns` (null when no subject frame was paired), `processing_ns, camera_id,
/// subject_camera_id, ok`, `refusal` (its name, null when ok), `prior` (its name),
/// `spots_used, spots_seen`, then the observer's pose in the subject camera's frame
/// (`position_mm` [x, y, z], `rotation_xyzw` [x, y, z, w], `covariance`, 36 numbers row-major
/// over x, y, z, φx, φy, φz), in the body frame (`body_position_mm, body_rotation_xyzw`), and
/// `rms_px, noise_px`; every pose field null when refused.
pub fn view(obs: &ViewObservation) -> String {
    let mut o = Obj::new();
    o.insert("topic", topic::VIEW.into());
    o.insert("seq", obs.header.seq.into());
    o.insert("mono_ns", obs.header.mono_ns.into());
    o.insert("frame_mono_ns", mono_or_never(obs.frame_mono_ns));
    o.insert(
        "subject_frame_mono_ns",
        mono_or_never(obs.subject_frame_mono_ns),
    );
    o.insert("processing_ns", obs.processing_ns.into());
    o.insert("camera_id", obs.camera_id.into());
    o.insert("subject_camera_id", obs.subject_camera_id.into());
    o.insert("ok", (obs.ok != 0).into());
    o.insert(
        "refusal",
        if obs.refusal_reason == view_refusal::NONE {
            Value::Null
        } else {
            view_refusal::name(obs.refusal_reason).into()
        },
    );
    o.insert("prior", view_prior::name(obs.prior).into());
    o.insert("spots_used", obs.spots_used.into());
    o.insert("spots_seen", obs.spots_seen.into());
    o.insert("position_mm", numbers(&obs.position_mm));
    o.insert("rotation_xyzw", numbers(&obs.rotation_xyzw));
    o.insert("covariance", numbers(&obs.covariance));
    o.insert("body_position_mm", numbers(&obs.body_position_mm));
    o.insert("body_rotation_xyzw", numbers(&obs.body_rotation_xyzw));
    o.insert("rms_px", number(obs.rms_px));
    o.insert("noise_px", number(obs.noise_px));
    o.finish()
}

/// A `guidance` sample as one JSON object: `topic, seq, mono_ns, command, turn_rate_dps,
/// speed_mps, heading_error_deg, heading_deg, heading_source, bearing_deg, distance_m,
/// cross_track_m, waypoint_index` (null when none), `waypoint_count, waypoint_name` (null when
/// empty), `reason`. Codes are their names; `reason` is `"none"` when nothing holds the robot
/// back.
pub fn guidance(g: &Guidance) -> String {
    let name = fixed_str(&g.waypoint_name);
    let mut o = Obj::new();
    o.insert("topic", topic::GUIDANCE.into());
    o.insert("seq", g.header.seq.into());
    o.insert("mono_ns", g.header.mono_ns.into());
    o.insert("command", guidance_command::name(g.command).into());
    o.insert("turn_rate_dps", number(g.turn_rate_dps));
    o.insert("speed_mps", number(g.speed_mps));
    o.insert("heading_error_deg", number(g.heading_error_deg));
    o.insert("heading_deg", number(g.heading_deg));
    o.insert(
        "heading_source",
        heading_source::name(g.heading_source).into(),
    );
    o.insert("bearing_deg", number(g.bearing_deg));
    o.insert("distance_m", number(g.distance_m));
    o.insert("cross_track_m", number(g.cross_track_m));
    o.insert("waypoint_index", count(g.waypoint_index));
    o.insert("waypoint_count", g.waypoint_count.into());
    o.insert(
        "waypoint_name",
        if name.is_empty() {
            Value::Null
        } else {
            name.into()
        },
    );
    o.insert("reason", guidance_reason::name(g.reason).into());
    o.finish()
}

/// One waypoint of a route as one JSON object (what `umbractl route show --format json` prints
/// per waypoint): `index, name` (null when empty), `lat, lon, radius_m, reached`. No `topic`:
/// a route is a control service's answer, not a topic's sample.
pub fn route_waypoint(w: &RouteWaypoint) -> String {
    let name = fixed_str(&w.name);
    let mut o = Obj::new();
    o.insert("index", w.index.into());
    o.insert(
        "name",
        if name.is_empty() {
            Value::Null
        } else {
            name.into()
        },
    );
    o.insert("lat", number(w.lat_deg));
    o.insert("lon", number(w.lon_deg));
    o.insert("radius_m", number(w.radius_m));
    o.insert("reached", (w.reached != 0).into());
    o.finish()
}

/// `topic`, `seq` and `mono_ns` of a devices sample.
fn devices_head(status: &DeviceStatus) -> Map<String, Value> {
    let mut o = Map::new();
    o.insert("topic".into(), topic::DEVICES.into());
    o.insert("seq".into(), status.header.seq.into());
    o.insert("mono_ns".into(), status.header.mono_ns.into());
    o
}

/// Appends one device's fields to `o`. Monotonic times that are 0 ("never") are null.
fn device_fields(e: &DeviceEntry, mut o: Map<String, Value>) -> Map<String, Value> {
    let error = fixed_str(&e.last_error);
    o.insert("name".into(), fixed_str(&e.name).into());
    o.insert("kind".into(), device_kind::name(e.kind).into());
    o.insert("path".into(), fixed_str(&e.path).into());
    o.insert("state".into(), device_state::name(e.state).into());
    o.insert("bytes".into(), e.bytes.into());
    o.insert("sentences_good".into(), e.sentences_good.into());
    o.insert("checksum_failures".into(), e.checksum_failures.into());
    o.insert("malformed".into(), e.malformed.into());
    o.insert("ignored".into(), e.ignored.into());
    o.insert("reconnects".into(), e.reconnects.into());
    o.insert("frames_dropped".into(), e.frames_dropped.into());
    o.insert(
        "low_latency".into(),
        low_latency::name(e.low_latency).map_or(Value::Null, Value::from),
    );
    o.insert(
        "latency_timer_ms".into(),
        if e.latency_timer_ms == 0 {
            Value::Null
        } else {
            e.latency_timer_ms.into()
        },
    );
    o.insert("last_rx_mono_ns".into(), mono_or_never(e.last_rx_mono_ns));
    o.insert("state_since_mono_ns".into(), e.state_since_mono_ns.into());
    o.insert(
        "last_error".into(),
        if error.is_empty() {
            Value::Null
        } else {
            error.into()
        },
    );
    o.insert(
        "last_error_mono_ns".into(),
        mono_or_never(e.last_error_mono_ns),
    );
    o
}

/// A JSON object written out field by field as they are inserted, in that order: what a `Map`
/// with `preserve_order` prints, without building the map (its keys, their hashing and its
/// index). `umbractl watch` encodes every sample it prints: a `gps` sample takes 0.33 µs
/// this way, 3.8 µs through the map (release build, warm).
struct Obj {
    out: Vec<u8>,
}

impl Obj {
    fn new() -> Self {
        let mut out = Vec::with_capacity(512);
        out.push(b'{');
        Self { out }
    }

    /// Appends `"key":value`. Keys are the encoder's own names, which need no escaping.
    fn insert(&mut self, key: &str, value: Value) {
        if self.out.len() > 1 {
            self.out.push(b',');
        }
        self.out.push(b'"');
        self.out.extend_from_slice(key.as_bytes());
        self.out.extend_from_slice(b"\":");
        // Writing into a Vec cannot fail, and serde_json writes valid UTF-8.
        let _ = serde_json::to_writer(&mut self.out, &value);
    }

    fn finish(mut self) -> String {
        self.out.push(b'}');
        String::from_utf8(self.out)
            .unwrap_or_else(|e| String::from_utf8_lossy(e.as_bytes()).into_owned())
    }
}

/// A float, or null when unknown (NaN) or not representable in JSON (infinite).
fn number(v: f64) -> Value {
    serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number)
}

/// Floats as a JSON array, NaN as null.
fn numbers(v: &[f64]) -> Value {
    v.iter().copied().map(number).collect::<Vec<_>>().into()
}

/// A small signed count, or null when unknown (negative).
fn count(v: i32) -> Value {
    if v < 0 {
        Value::Null
    } else {
        v.into()
    }
}

/// A monotonic time, or null when 0 ("never").
fn mono_or_never(ns: u64) -> Value {
    if ns == 0 {
        Value::Null
    } else {
        ns.into()
    }
}

/// The sensor ids set in a one-bit-per-id mask, as a JSON array.
fn mask_ids(mask: u8) -> Value {
    (0..8u8)
        .filter(|id| mask & (1 << id) != 0)
        .map(Value::from)
        .collect::<Vec<_>>()
        .into()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{fix_mode, set_fixed_str, Header, UTC_UNKNOWN};

    const SEC: u64 = 1_000_000_000;

    fn good_fix() -> GpsFix {
        GpsFix {
            header: Header::new(123, 5 * SEC, 1_594_507_065_000_000_000),
            fix_mono_ns: 5 * SEC,
            lat_deg: 38.110494,
            lon_deg: -122.626897,
            alt_msl_m: 83.1,
            alt_hae_m: 51.2,
            speed_mps: 0.02,
            track_deg: 0.0,
            hdop: 0.54,
            vdop: 0.9,
            pdop: 1.05,
            epe_h_m: 2.6,
            sats_used: 12,
            sats_visible: 26,
            unusable_reason: reason::NONE,
            mode: fix_mode::FIX_3D,
            quality: 1,
            usable: 1,
            ..GpsFix::default()
        }
    }

    fn entry(name: &str, kind: u8, state: u8, path: &str, error: &str) -> DeviceEntry {
        let mut e = DeviceEntry {
            kind,
            state,
            ..DeviceEntry::default()
        };
        set_fixed_str(&mut e.name, name);
        set_fixed_str(&mut e.path, path);
        set_fixed_str(&mut e.last_error, error);
        e
    }

    fn two_devices() -> DeviceStatus {
        let mut status = DeviceStatus {
            header: Header::new(45, 7 * SEC, UTC_UNKNOWN),
            count: 2,
            ..DeviceStatus::default()
        };
        status.devices[0] = DeviceEntry {
            bytes: 123_456,
            sentences_good: 2000,
            checksum_failures: 3,
            malformed: 1,
            ignored: 250,
            reconnects: 0,
            low_latency: crate::low_latency::SET,
            latency_timer_ms: 1,
            last_rx_mono_ns: 7 * SEC - 1000,
            state_since_mono_ns: 2 * SEC,
            ..entry(
                "gps",
                device_kind::GPS,
                device_state::RECEIVING,
                "/dev/ttyUSB0",
                "",
            )
        };
        status.devices[1] = DeviceEntry {
            reconnects: 12,
            state_since_mono_ns: 6 * SEC,
            last_error_mono_ns: 6 * SEC,
            ..entry(
                "sonar-front",
                device_kind::SONAR,
                device_state::ABSENT,
                "/dev/serial/by-id/usb-MaxBotix",
                "open /dev/serial/by-id/usb-MaxBotix: No such file or directory",
            )
        };
        status
    }

    fn obstacle_scene() -> ObstacleState {
        use crate::{ObstacleSector, SonarEntry};
        let mut state = ObstacleState {
            header: Header::new(12, 5 * SEC, UTC_UNKNOWN),
            cycle: 41,
            caution_m: 1.5,
            stop_m: 0.5,
            nearest_range_m: 0.3,
            nearest_bearing_deg: -3.2,
            nearest_x_m: 0.55,
            nearest_y_m: -0.03,
            nearest_sensor: 2,
            nearest_sector: sector::CENTRE as i8,
            flags: obstacle_flags::CAUTION | obstacle_flags::STOP | obstacle_flags::DEGRADED,
            sensor_count: 4,
            missing_mask: 0b1000,
            ..ObstacleState::default()
        };
        state.sectors[0] = ObstacleSector {
            nearest_m: 1.2,
            nearest_sensor: 0,
            level: obstacle_level::CAUTION,
            sensors_mask: 0b0001,
            usable_mask: 0b0001,
            ..ObstacleSector::default()
        };
        state.sectors[1] = ObstacleSector {
            nearest_m: 0.3,
            nearest_sensor: 2,
            level: obstacle_level::STOP,
            sensors_mask: 0b0110,
            usable_mask: 0b0110,
            ..ObstacleSector::default()
        };
        state.sectors[2] = ObstacleSector {
            sensors_mask: 0b1000,
            blind: 1,
            ..ObstacleSector::default()
        };
        let sensor = |id, validity, range_m, raw_value, stuck| SonarEntry {
            range_m,
            age_ns: if raw_value < 0 { -1 } else { 20_000_000 },
            raw_value,
            id,
            validity,
            fresh: u8::from(raw_value >= 0),
            stuck,
        };
        state.sensors[0] = sensor(0, sonar_validity::OK, 1.2, 47, 0);
        state.sensors[1] = sensor(1, sonar_validity::CLEAR, 6.45, 254, 0);
        state.sensors[2] = sensor(2, sonar_validity::OK, 0.3, 12, 1);
        state.sensors[3] = sensor(3, sonar_validity::MISSING, f64::NAN, -1, 0);
        state
    }

    fn plane_scene() -> PlaneObservation {
        use crate::PlaneSpot;
        let mut obs = PlaneObservation {
            header: Header::new(12, 5 * SEC, UTC_UNKNOWN),
            frame_mono_ns: 5 * SEC,
            processing_ns: 120_000,
            distance_mm: 2000.24,
            perpendicular_mm: 1900.5,
            normal: [-0.25, -0.125, 0.96],
            theta_x_deg: 10.2,
            theta_y_deg: -14.91,
            sigma_distance_mm: 0.46,
            sigma_theta_x_deg: 0.02,
            sigma_theta_y_deg: 0.03,
            body_normal: [0.96, 0.25, 0.125],
            body_perpendicular_mm: 2300.5,
            camera_id: 0,
            ok: 1,
            spot_count: 5,
            ..PlaneObservation::default()
        };
        for (i, spot) in obs.spots.iter_mut().take(5).enumerate() {
            *spot = PlaneSpot {
                point_mm: [10.0 * i as f64, -20.0, 2000.0],
                u: 100.5 + i as f64,
                v: 200.25,
                residual_mm: 0.5,
                laser: i as u32,
                inlier: u8::from(i != 4),
                reserved: [0; 3],
            };
        }
        obs
    }

    /// A JSON array of `n` nulls.
    fn nulls(n: usize) -> Value {
        Value::Array(vec![Value::Null; n])
    }

    fn view_scene() -> ViewObservation {
        let mut covariance = [0.0; 36];
        for (i, v) in [30.0, 20.0, 17.24, 1e-4, 2e-4, 3e-4]
            .into_iter()
            .enumerate()
        {
            covariance[i * 7] = v;
        }
        covariance[1] = 1.5;
        covariance[6] = 1.5;
        ViewObservation {
            header: Header::new(12, 5 * SEC, UTC_UNKNOWN),
            frame_mono_ns: 5 * SEC,
            subject_frame_mono_ns: 5 * SEC - 20_000_000,
            processing_ns: 850_000,
            position_mm: [412.3, -98.1, 35.0],
            rotation_xyzw: [0.02, 0.122, -0.01, 0.99232],
            covariance,
            body_position_mm: [185.0, -412.3, 98.1],
            body_rotation_xyzw: [0.5, -0.5, 0.5, 0.5],
            rms_px: 0.42,
            noise_px: 0.15,
            camera_id: 1,
            subject_camera_id: 0,
            refusal_reason: view_refusal::NONE,
            ok: 1,
            spots_used: 5,
            spots_seen: 6,
            prior: view_prior::MOUNTS,
            ..ViewObservation::default()
        }
    }

    #[test]
    fn gps_json_has_every_field_in_order() {
        assert_eq!(
            gps(&good_fix()),
            r#"{"topic":"gps","seq":123,"mono_ns":5000000000,"time":"2020-07-11T22:37:45.000Z","mode":3,"quality":1,"lat":38.110494,"lon":-122.626897,"alt_msl_m":83.1,"alt_hae_m":51.2,"speed_mps":0.02,"track_deg":0.0,"sats_used":12,"sats_visible":26,"hdop":0.54,"vdop":0.9,"pdop":1.05,"epe_h_m":2.6,"heading_true_deg":null,"usable":true,"unusable_reason":null}"#
        );
    }

    #[test]
    fn gps_json_says_null_for_everything_unknown() {
        assert_eq!(
            gps(&GpsFix::default()),
            r#"{"topic":"gps","seq":0,"mono_ns":0,"time":null,"mode":0,"quality":null,"lat":null,"lon":null,"alt_msl_m":null,"alt_hae_m":null,"speed_mps":null,"track_deg":null,"sats_used":null,"sats_visible":null,"hdop":null,"vdop":null,"pdop":null,"epe_h_m":null,"heading_true_deg":null,"usable":false,"unusable_reason":"no_data"}"#
        );
    }

    #[test]
    fn gps_json_keeps_full_precision_and_names_reasons() {
        let fix = GpsFix {
            lat_deg: 38.11049412345678,
            lon_deg: f64::INFINITY,
            usable: 0,
            unusable_reason: reason::HDOP_HIGH,
            ..good_fix()
        };
        let v: Value = serde_json::from_str(&gps(&fix)).unwrap();
        assert_eq!(v["lat"].as_f64(), Some(38.11049412345678));
        assert_eq!(v["lon"], Value::Null);
        assert_eq!(v["usable"], Value::Bool(false));
        assert_eq!(v["unusable_reason"], "hdop_high");
        let unknown = GpsFix {
            unusable_reason: 999,
            ..fix
        };
        let v: Value = serde_json::from_str(&gps(&unknown)).unwrap();
        assert_eq!(v["unusable_reason"], "unknown");
    }
    fn fused() -> Position {
        Position {
            header: Header::new(12, 5 * SEC, 1_594_507_065_000_000_000),
            lat_deg: 52.00001,
            lon_deg: 4.00002,
            alt_hae_m: 10.5,
            east_m: 1.36,
            north_m: 1.11,
            up_m: 0.25,
            vel_east_mps: 0.5,
            vel_north_mps: -0.25,
            heading_deg: 45.0,
            roll_deg: 1.5,
            pitch_deg: -0.5,
            cov_en_m2: [0.5, 0.14, 0.5],
            var_up_m2: 0.09,
            var_heading_deg2: 4.0,
            age_gps_s: 0.1,
            age_odometry_s: 0.02,
            datum_lat_deg: 52.0,
            datum_lon_deg: 4.0,
            datum_alt_hae_m: 10.0,
            planes_matched: 3,
            planes_rejected: 2,
            gps_rejected: 1,
            transitions: 4,
            surfaces_registered: 1,
            source: position_source::GPS,
            constrained_axes: 1,
            usable: 1,
            ..Position::default()
        }
    }

    #[test]
    fn position_json_has_every_field_in_order() {
        assert_eq!(
            position(&fused()),
            concat!(
                r#"{"topic":"position","seq":12,"mono_ns":5000000000,"#,
                r#""time":"2020-07-11T22:37:45.000Z","source":"gps","usable":true,"#,
                r#""lat":52.00001,"lon":4.00002,"alt_hae_m":10.5,"east_m":1.36,"north_m":1.11,"#,
                r#""up_m":0.25,"vel_east_mps":0.5,"vel_north_mps":-0.25,"heading_deg":45.0,"#,
                r#""roll_deg":1.5,"pitch_deg":-0.5,"cov_en_m2":[0.5,0.14,0.5],"var_up_m2":0.09,"#,
                r#""var_heading_deg2":4.0,"age_gps_s":0.1,"age_laser_s":null,"#,
                r#""age_odometry_s":0.02,"planes_matched":3,"transitions":4,"constrained_axes":1}"#
            )
        );
    }

    #[test]
    fn position_json_says_null_for_everything_unknown() {
        assert_eq!(
            position(&Position::default()),
            concat!(
                r#"{"topic":"position","seq":0,"mono_ns":0,"time":null,"source":"none","#,
                r#""usable":false,"lat":null,"lon":null,"alt_hae_m":null,"east_m":null,"#,
                r#""north_m":null,"up_m":null,"vel_east_mps":null,"vel_north_mps":null,"#,
                r#""heading_deg":null,"roll_deg":null,"pitch_deg":null,"#,
                r#""cov_en_m2":[null,null,null],"var_up_m2":null,"var_heading_deg2":null,"#,
                r#""age_gps_s":null,"age_laser_s":null,"age_odometry_s":null,"#,
                r#""planes_matched":0,"transitions":0,"constrained_axes":0}"#
            )
        );
    }

    #[test]
    fn position_json_names_every_source() {
        let source = |code: u8| {
            let p = Position {
                source: code,
                ..fused()
            };
            let v: Value = serde_json::from_str(&position(&p)).unwrap();
            v["source"].as_str().unwrap().to_string()
        };
        let names: Vec<String> = (0..=5).map(source).collect();
        assert_eq!(
            names,
            [
                "none",
                "gps",
                "laser_visual",
                "dead_reckoning",
                "gps_degraded",
                "unknown"
            ]
        );
        let p = Position {
            cov_en_m2: [0.5, f64::NAN, f64::INFINITY],
            heading_deg: f64::INFINITY,
            ..fused()
        };
        let v: Value = serde_json::from_str(&position(&p)).unwrap();
        assert_eq!(v["cov_en_m2"], serde_json::json!([0.5, null, null]));
        assert_eq!(v["heading_deg"], Value::Null);
    }

    #[test]
    fn devices_json_with_all_devices_in_one_object() {
        assert_eq!(
            devices(&two_devices()),
            concat!(
                r#"{"topic":"devices","seq":45,"mono_ns":7000000000,"devices":["#,
                r#"{"name":"gps","kind":"gps","path":"/dev/ttyUSB0","state":"receiving","bytes":123456,"#,
                r#""sentences_good":2000,"checksum_failures":3,"malformed":1,"ignored":250,"reconnects":0,"#,
                r#""frames_dropped":0,"low_latency":"set","latency_timer_ms":1,"#,
                r#""last_rx_mono_ns":6999999000,"state_since_mono_ns":2000000000,"last_error":null,"#,
                r#""last_error_mono_ns":null},"#,
                r#"{"name":"sonar-front","kind":"sonar","path":"/dev/serial/by-id/usb-MaxBotix","#,
                r#""state":"absent","bytes":0,"sentences_good":0,"checksum_failures":0,"malformed":0,"#,
                r#""ignored":0,"reconnects":12,"frames_dropped":0,"low_latency":null,"#,
                r#""latency_timer_ms":null,"last_rx_mono_ns":null,"#,
                r#""state_since_mono_ns":6000000000,"#,
                r#""last_error":"open /dev/serial/by-id/usb-MaxBotix: No such file or directory","#,
                r#""last_error_mono_ns":6000000000}]}"#
            )
        );
    }

    #[test]
    fn devices_json_one_line_per_device() {
        let lines = device_lines(&two_devices());
        assert_eq!(lines.len(), 2);
        assert!(lines[0].starts_with(
            r#"{"topic":"devices","seq":45,"mono_ns":7000000000,"name":"gps","kind":"gps","#
        ));
        let v: Value = serde_json::from_str(&lines[1]).unwrap();
        assert_eq!(v["name"], "sonar-front");
        assert_eq!(v["reconnects"], 12);
        assert!(device_lines(&DeviceStatus::default()).is_empty());
    }

    #[test]
    fn devices_json_never_reads_past_count() {
        let mut status = two_devices();
        status.count = 99;
        let v: Value = serde_json::from_str(&devices(&status)).unwrap();
        assert_eq!(v["devices"].as_array().map(Vec::len), Some(16));
    }
    #[test]
    fn obstacles_json_has_every_field() {
        let json: Value = serde_json::from_str(&obstacles(&obstacle_scene())).unwrap();
        let expected = serde_json::json!({
            "topic": "obstacles", "seq": 12, "mono_ns": 5 * SEC, "cycle": 41,
            "flags": ["caution", "stop", "degraded"], "caution_m": 1.5, "stop_m": 0.5,
            "sectors": [
                {"sector": "left", "nearest_m": 1.2, "nearest_sensor": 0, "level": "caution",
                 "blind": false, "sensors": [0], "usable": [0]},
                {"sector": "centre", "nearest_m": 0.3, "nearest_sensor": 2, "level": "stop",
                 "blind": false, "sensors": [1, 2], "usable": [1, 2]},
                {"sector": "right", "nearest_m": null, "nearest_sensor": null, "level": "clear",
                 "blind": true, "sensors": [3], "usable": []},
            ],
            "nearest": {"sensor": 2, "sector": "centre", "range_m": 0.3, "bearing_deg": -3.2,
                        "x_m": 0.55, "y_m": -0.03},
            "sensors": [
                {"id": 0, "validity": "ok", "range_m": 1.2, "raw_value": 47,
                 "age_ns": 20_000_000, "fresh": true, "stuck": false},
                {"id": 1, "validity": "clear", "range_m": 6.45, "raw_value": 254,
                 "age_ns": 20_000_000, "fresh": true, "stuck": false},
                {"id": 2, "validity": "ok", "range_m": 0.3, "raw_value": 12,
                 "age_ns": 20_000_000, "fresh": true, "stuck": true},
                {"id": 3, "validity": "missing", "range_m": null, "raw_value": null,
                 "age_ns": null, "fresh": false, "stuck": false},
            ],
            "missing": [3], "out_of_order": [],
        });
        assert_eq!(json, expected);
        let keys: Vec<_> = json.as_object().unwrap().keys().cloned().collect();
        assert_eq!(
            keys,
            [
                "topic",
                "seq",
                "mono_ns",
                "cycle",
                "flags",
                "caution_m",
                "stop_m",
                "sectors",
                "nearest",
                "sensors",
                "missing",
                "out_of_order"
            ]
        );
        let nothing: Value = serde_json::from_str(&obstacles(&ObstacleState::default())).unwrap();
        assert_eq!(nothing["nearest"], Value::Null);
        assert_eq!(nothing["sensors"], serde_json::json!([]));
    }
    #[test]
    fn laser_json_has_every_field() {
        let json: Value = serde_json::from_str(&laser(&plane_scene())).unwrap();
        let spot = |i: u32, inlier: bool| {
            serde_json::json!({
                "laser": i, "u": 100.5 + f64::from(i), "v": 200.25,
                "point_mm": [10.0 * f64::from(i), -20.0, 2000.0], "residual_mm": 0.5,
                "inlier": inlier,
            })
        };
        assert_eq!(
            json,
            serde_json::json!({
                "topic": "laser", "seq": 12, "mono_ns": 5 * SEC, "frame_mono_ns": 5 * SEC,
                "processing_ns": 120_000, "camera_id": 0, "ok": true, "refusal": null,
                "refusal_laser": null, "distance_mm": 2000.24, "perpendicular_mm": 1900.5,
                "normal": [-0.25, -0.125, 0.96], "theta_x_deg": 10.2, "theta_y_deg": -14.91,
                "sigma_distance_mm": 0.46, "sigma_theta_x_deg": 0.02, "sigma_theta_y_deg": 0.03,
                "body_normal": [0.96, 0.25, 0.125], "body_perpendicular_mm": 2300.5,
                "spots": [spot(0, true), spot(1, true), spot(2, true), spot(3, true), spot(4, false)],
            })
        );
        let refused = PlaneObservation {
            refusal_reason: plane_refusal::GRAZING_INCIDENCE,
            refusal_laser: 1,
            ..PlaneObservation::default()
        };
        let json: Value = serde_json::from_str(&laser(&refused)).unwrap();
        assert_eq!(json["ok"], false);
        assert_eq!(json["refusal"], "grazing_incidence");
        assert_eq!(json["refusal_laser"], 1);
        assert_eq!(json["frame_mono_ns"], Value::Null);
        assert_eq!(json["distance_mm"], Value::Null);
        assert_eq!(json["normal"], serde_json::json!([null, null, null]));
        assert_eq!(json["body_normal"], serde_json::json!([null, null, null]));
        assert_eq!(json["body_perpendicular_mm"], Value::Null);
        assert_eq!(json["spots"], serde_json::json!([]));
    }

    #[test]
    fn view_json_has_every_field() {
        let json: Value = serde_json::from_str(&view(&view_scene())).unwrap();
        assert_eq!(
            json,
            serde_json::json!({
                "topic": "view", "seq": 12, "mono_ns": 5 * SEC, "frame_mono_ns": 5 * SEC,
                "subject_frame_mono_ns": 5 * SEC - 20_000_000, "processing_ns": 850_000,
                "camera_id": 1, "subject_camera_id": 0, "ok": true, "refusal": null,
                "prior": "mounts", "spots_used": 5, "spots_seen": 6,
                "position_mm": [412.3, -98.1, 35.0],
                "rotation_xyzw": [0.02, 0.122, -0.01, 0.99232],
                "covariance": [
                    30.0, 1.5, 0.0, 0.0, 0.0, 0.0,
                    1.5, 20.0, 0.0, 0.0, 0.0, 0.0,
                    0.0, 0.0, 17.24, 0.0, 0.0, 0.0,
                    0.0, 0.0, 0.0, 1e-4, 0.0, 0.0,
                    0.0, 0.0, 0.0, 0.0, 2e-4, 0.0,
                    0.0, 0.0, 0.0, 0.0, 0.0, 3e-4,
                ],
                "body_position_mm": [185.0, -412.3, 98.1],
                "body_rotation_xyzw": [0.5, -0.5, 0.5, 0.5],
                "rms_px": 0.42, "noise_px": 0.15,
            })
        );
        let keys: Vec<_> = json.as_object().unwrap().keys().cloned().collect();
        assert_eq!(
            keys,
            [
                "topic",
                "seq",
                "mono_ns",
                "frame_mono_ns",
                "subject_frame_mono_ns",
                "processing_ns",
                "camera_id",
                "subject_camera_id",
                "ok",
                "refusal",
                "prior",
                "spots_used",
                "spots_seen",
                "position_mm",
                "rotation_xyzw",
                "covariance",
                "body_position_mm",
                "body_rotation_xyzw",
                "rms_px",
                "noise_px"
            ]
        );
        let odd = ViewObservation {
            rms_px: f64::INFINITY,
            covariance: [f64::NEG_INFINITY; 36],
            prior: 99,
            ..view_scene()
        };
        let json: Value = serde_json::from_str(&view(&odd)).unwrap();
        assert_eq!(json["rms_px"], Value::Null);
        assert_eq!(json["covariance"], nulls(36));
        assert_eq!(json["prior"], "unknown");
    }

    #[test]
    fn view_json_of_a_refusal_names_it_and_has_no_pose() {
        let refused = ViewObservation {
            header: Header::new(13, 5 * SEC, UTC_UNKNOWN),
            frame_mono_ns: 5 * SEC,
            processing_ns: 700_000,
            camera_id: 1,
            subject_camera_id: 0,
            refusal_reason: view_refusal::NO_MATCH,
            spots_seen: 4,
            prior: view_prior::LAST_POSE,
            ..ViewObservation::default()
        };
        let json: Value = serde_json::from_str(&view(&refused)).unwrap();
        assert_eq!(
            json,
            serde_json::json!({
                "topic": "view", "seq": 13, "mono_ns": 5 * SEC, "frame_mono_ns": 5 * SEC,
                "subject_frame_mono_ns": null, "processing_ns": 700_000,
                "camera_id": 1, "subject_camera_id": 0, "ok": false, "refusal": "no_match",
                "prior": "last_pose", "spots_used": 0, "spots_seen": 4,
                "position_mm": nulls(3), "rotation_xyzw": nulls(4), "covariance": nulls(36),
                "body_position_mm": nulls(3), "body_rotation_xyzw": nulls(4),
                "rms_px": null, "noise_px": null,
            })
        );
        let nothing: Value = serde_json::from_str(&view(&ViewObservation::default())).unwrap();
        assert_eq!(nothing["frame_mono_ns"], Value::Null);
        assert_eq!(nothing["refusal"], Value::Null);
        assert_eq!(nothing["prior"], "none");
        let unknown = ViewObservation {
            refusal_reason: 999,
            ..refused
        };
        let json: Value = serde_json::from_str(&view(&unknown)).unwrap();
        assert_eq!(json["refusal"], "unknown");
    }

    fn on_the_way() -> Guidance {
        let mut g = Guidance {
            header: Header::new(12, 5 * SEC, UTC_UNKNOWN),
            turn_rate_dps: 4.5,
            speed_mps: 1.2,
            heading_error_deg: 2.1,
            heading_deg: 85.0,
            bearing_deg: 87.1,
            distance_m: 42.3,
            cross_track_m: -0.4,
            fix_mono_ns: 5 * SEC,
            waypoint_index: 2,
            waypoint_count: 5,
            command: guidance_command::RIGHT,
            heading_source: heading_source::HDG,
            reason: guidance_reason::NONE,
            ..Guidance::default()
        };
        set_fixed_str(&mut g.waypoint_name, "Gate");
        g
    }

    #[test]
    fn guidance_json_has_every_field_in_order() {
        assert_eq!(
            guidance(&on_the_way()),
            concat!(
                r#"{"topic":"guidance","seq":12,"mono_ns":5000000000,"command":"right","#,
                r#""turn_rate_dps":4.5,"speed_mps":1.2,"heading_error_deg":2.1,"heading_deg":85.0,"#,
                r#""heading_source":"hdg","bearing_deg":87.1,"distance_m":42.3,"cross_track_m":-0.4,"#,
                r#""waypoint_index":2,"waypoint_count":5,"waypoint_name":"Gate","reason":"none"}"#
            )
        );
    }

    #[test]
    fn guidance_json_says_null_for_everything_unknown() {
        assert_eq!(
            guidance(&Guidance::default()),
            concat!(
                r#"{"topic":"guidance","seq":0,"mono_ns":0,"command":"stop","turn_rate_dps":0.0,"#,
                r#""speed_mps":0.0,"heading_error_deg":null,"heading_deg":null,"#,
                r#""heading_source":"none","bearing_deg":null,"distance_m":null,"#,
                r#""cross_track_m":null,"waypoint_index":null,"waypoint_count":0,"#,
                r#""waypoint_name":null,"reason":"none"}"#
            )
        );
    }

    #[test]
    fn guidance_json_names_every_code() {
        let names = |code: u8| {
            let g = Guidance {
                command: code,
                heading_source: code,
                reason: code,
                ..on_the_way()
            };
            let v: Value = serde_json::from_str(&guidance(&g)).unwrap();
            (
                v["command"].as_str().unwrap().to_string(),
                v["heading_source"].as_str().unwrap().to_string(),
                v["reason"].as_str().unwrap().to_string(),
            )
        };
        let commands: Vec<String> = (0..=8).map(|c| names(c).0).collect();
        assert_eq!(
            commands,
            [
                "stop",
                "forward",
                "left",
                "right",
                "arrived",
                "avoid_left",
                "avoid_right",
                "paused",
                "no_route"
            ]
        );
        let sources: Vec<String> = (0..=3).map(|c| names(c).1).collect();
        assert_eq!(sources, ["none", "hdg", "cog", "fused"]);
        let reasons: Vec<String> = (0..=8).map(|c| names(c).2).collect();
        assert_eq!(
            reasons,
            [
                "none",
                "no_position",
                "stale_position",
                "no_heading",
                "obstacle_stop",
                "obstacle_caution",
                "sonar_blind",
                "paused",
                "route_done"
            ]
        );
        assert_eq!(
            names(200),
            ("unknown".into(), "unknown".into(), "unknown".into())
        );
        let g = Guidance {
            heading_deg: f64::INFINITY,
            waypoint_index: -7,
            ..on_the_way()
        };
        let v: Value = serde_json::from_str(&guidance(&g)).unwrap();
        assert_eq!(v["heading_deg"], Value::Null);
        assert_eq!(v["waypoint_index"], Value::Null);
        let mut g = on_the_way();
        set_fixed_str(&mut g.waypoint_name, "Tor \"Süd\"\n");
        let v: Value = serde_json::from_str(&guidance(&g)).unwrap();
        assert_eq!(v["waypoint_name"], "Tor \"Süd\"\n");
    }

    #[test]
    fn route_waypoint_json_has_every_field_in_order() {
        let mut w = RouteWaypoint {
            lat_deg: 48.11731234567,
            lon_deg: 11.5166667,
            radius_m: 2.5,
            index: 3,
            reached: 1,
            ..RouteWaypoint::default()
        };
        set_fixed_str(&mut w.name, "Gate");
        assert_eq!(
            route_waypoint(&w),
            r#"{"index":3,"name":"Gate","lat":48.11731234567,"lon":11.5166667,"radius_m":2.5,"reached":true}"#
        );
        assert_eq!(
            route_waypoint(&RouteWaypoint::default()),
            r#"{"index":0,"name":null,"lat":null,"lon":null,"radius_m":null,"reached":false}"#
        );
    }

    #[test]
    fn imu_keys_in_order_and_unmeasured_axes_null() {
        let i = Imu {
            header: Header::new(9, 3 * SEC, UTC_UNKNOWN),
            rate_x_dps: 0.25,
            rate_y_dps: -0.5,
            rate_z_dps: 12.0,
            accel_z_mps2: 9.80665,
            ..Imu::default()
        };
        assert_eq!(
            imu(&i),
            "{\"topic\":\"imu\",\"seq\":9,\"mono_ns\":3000000000,\"rate_x_dps\":0.25,\
             \"rate_y_dps\":-0.5,\"rate_z_dps\":12.0,\"accel_x_mps2\":null,\
             \"accel_y_mps2\":null,\"accel_z_mps2\":9.80665}"
        );
    }

    #[test]
    fn odometry_and_ground_truth_keys_and_nulls() {
        let o = Odometry {
            header: Header::new(7, 2 * SEC, UTC_UNKNOWN),
            left_m: 12.5,
            right_m: 12.25,
            speed_mps: 1.0,
            yaw_rate_dps: f64::NAN,
            track_width_m: 0.5,
        };
        assert_eq!(
            odometry(&o),
            "{\"topic\":\"odometry\",\"seq\":7,\"mono_ns\":2000000000,\"left_m\":12.5,\
             \"right_m\":12.25,\"speed_mps\":1.0,\"yaw_rate_dps\":null,\"track_width_m\":0.5}"
        );
        let t = SimTruth {
            header: Header::new(3, 5 * SEC, 1_594_507_065_000_000_000),
            sim_time_s: 1.5,
            lat_deg: 52.0,
            lon_deg: 4.0,
            alt_hae_m: 10.0,
            east_m: 1.0,
            north_m: 2.0,
            up_m: 0.0,
            heading_deg: 90.0,
            speed_mps: 0.5,
            turn_rate_dps: -2.0,
            clearance_m: f64::INFINITY,
            collisions: 0,
            zone: -1,
        };
        let v: Value = serde_json::from_str(&sim_truth(&t)).unwrap();
        let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
        assert_eq!(
            keys,
            [
                "topic",
                "seq",
                "mono_ns",
                "time",
                "sim_time_s",
                "lat",
                "lon",
                "alt_hae_m",
                "east_m",
                "north_m",
                "up_m",
                "heading_deg",
                "speed_mps",
                "turn_rate_dps",
                "clearance_m",
                "collisions",
                "zone"
            ]
        );
        assert_eq!(v["time"], "2020-07-11T22:37:45.000Z");
        assert!(v["clearance_m"].is_null() && v["zone"].is_null());
        assert_eq!(v["turn_rate_dps"], -2.0);
    }
}
