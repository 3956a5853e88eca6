//! How samples are printed: one JSON object per line, or aligned text for people.
//!
//! Pure: values in, strings out. No I/O and no clock: the caller passes "now" (CLOCK_MONOTONIC,
//! ns) where an age is shown, so every output here is pinned by tests. Unknown values (NaN
//! floats, -1 counts) are `null` in JSON and `-` in text. Strings from the bus come from another
//! process: JSON escapes them, the text format shows control characters escaped so that a device
//! path or error message can never drive the terminal.

use serde_json::{Map, Value};
use umbra_msg::{
    device_kind, device_state, fix_mode, fixed_str, obstacle_flags, obstacle_level, plane_refusal,
    reason, sector, sonar_validity, topic, DeviceEntry, DeviceStatus, GpsFix, ObstacleState,
    PlaneObservation, UTC_UNKNOWN,
};

/// Output format (`--format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Aligned text for people.
    Human,
    /// One JSON object per line, always with "topic".
    Json,
}

/// A payload that can be printed in either format.
pub trait Render {
    /// The payload as one line of JSON, or as text (which may span several lines).
    fn render(&self, format: Format, now_mono_ns: u64) -> String;
}

impl Render for GpsFix {
    fn render(&self, format: Format, now_mono_ns: u64) -> String {
        match format {
            Format::Human => render_gps_human(self, now_mono_ns),
            Format::Json => render_gps_json(self),
        }
    }
}

impl Render for DeviceStatus {
    fn render(&self, format: Format, now_mono_ns: u64) -> String {
        match format {
            Format::Human => render_devices_human(self, now_mono_ns),
            Format::Json => render_devices_json(self),
        }
    }
}

impl Render for ObstacleState {
    fn render(&self, format: Format, now_mono_ns: u64) -> String {
        match format {
            Format::Human => render_obstacles_human(self, now_mono_ns),
            Format::Json => render_obstacles_json(self),
        }
    }
}

impl Render for PlaneObservation {
    fn render(&self, format: Format, now_mono_ns: u64) -> String {
        match format {
            Format::Human => render_laser_human(self, now_mono_ns),
            Format::Json => render_laser_json(self),
        }
    }
}

/// A `laser` sample as one JSON object: `topic, seq, mono_ns, frame_mono_ns, processing_ns,
/// camera_id, ok`, `refusal` (its name, null when ok) and `refusal_laser`, the plane
/// (`distance_mm, perpendicular_mm, normal, theta_x_deg, theta_y_deg` and their sigmas, then
/// `body_normal, body_perpendicular_mm`; null when refused) and `spots` (`laser, u, v, point_mm, residual_mm, inlier`).
pub fn render_laser_json(obs: &PlaneObservation) -> String {
    let mut o = Map::new();
    o.insert("topic".into(), topic::LASER.into());
    o.insert("seq".into(), obs.header.seq.into());
    o.insert("mono_ns".into(), obs.header.mono_ns.into());
    o.insert("frame_mono_ns".into(), mono_or_never(obs.frame_mono_ns));
    o.insert("processing_ns".into(), obs.processing_ns.into());
    o.insert("camera_id".into(), obs.camera_id.into());
    o.insert("ok".into(), (obs.ok != 0).into());
    o.insert(
        "refusal".into(),
        if obs.refusal_reason == plane_refusal::NONE {
            Value::Null
        } else {
            plane_refusal::name(obs.refusal_reason).into()
        },
    );
    o.insert("refusal_laser".into(), count(obs.refusal_laser));
    o.insert("distance_mm".into(), number(obs.distance_mm));
    o.insert("perpendicular_mm".into(), number(obs.perpendicular_mm));
    o.insert("normal".into(), numbers(&obs.normal));
    o.insert("theta_x_deg".into(), number(obs.theta_x_deg));
    o.insert("theta_y_deg".into(), number(obs.theta_y_deg));
    o.insert("sigma_distance_mm".into(), number(obs.sigma_distance_mm));
    o.insert("sigma_theta_x_deg".into(), number(obs.sigma_theta_x_deg));
    o.insert("sigma_theta_y_deg".into(), number(obs.sigma_theta_y_deg));
    o.insert("body_normal".into(), numbers(&obs.body_normal));
    o.insert(
        "body_perpendicular_mm".into(),
        number(obs.body_perpendicular_mm),
    );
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
    o.insert("spots".into(), spots.into());
    Value::Object(o).to_string()
}

/// A `laser` sample as one line of text, e.g.
/// `laser  #12  cam 0  2000.2 mm ±0.5  θx 10.20° θy -14.91°  5 spots  age 0.1 s`, or for a
/// refused frame `laser  #13  cam 0  REFUSED (grazing_incidence)  3 spots  age 0.1 s`.
pub fn render_laser_human(obs: &PlaneObservation, now_mono_ns: u64) -> String {
    let plane = if obs.ok != 0 {
        format!(
            "{} mm ±{}  θx {}° θy {}°",
            fixed(obs.distance_mm, 1),
            fixed(obs.sigma_distance_mm, 1),
            fixed(obs.theta_x_deg, 2),
            fixed(obs.theta_y_deg, 2),
        )
    } else if obs.refusal_laser >= 0 {
        format!(
            "REFUSED ({}, laser {})",
            plane_refusal::name(obs.refusal_reason),
            obs.refusal_laser
        )
    } else {
        format!("REFUSED ({})", plane_refusal::name(obs.refusal_reason))
    };
    let spots = obs.entries().len();
    format!(
        "laser  #{seq}  cam {cam}  {plane}  {spots} spot{plural}  age {age}",
        seq = obs.header.seq,
        cam = obs.camera_id,
        plural = if spots == 1 { "" } else { "s" },
        age = age(obs.header.mono_ns, now_mono_ns),
    )
}

/// An `obstacles` sample as one JSON object: `topic, seq, mono_ns, cycle, flags` (names),
/// `caution_m, stop_m`, `sectors` (left, centre, right), `nearest` (null when nothing is seen),
/// `sensors`, and the `missing` and `out_of_order` sensor ids of the cycle.
pub fn render_obstacles_json(state: &ObstacleState) -> String {
    let mut o = Map::new();
    o.insert("topic".into(), topic::OBSTACLES.into());
    o.insert("seq".into(), state.header.seq.into());
    o.insert("mono_ns".into(), state.header.mono_ns.into());
    o.insert("cycle".into(), state.cycle.into());
    o.insert(
        "flags".into(),
        obstacle_flags::names(state.flags)
            .map(Value::from)
            .collect::<Vec<_>>()
            .into(),
    );
    o.insert("caution_m".into(), number(state.caution_m));
    o.insert("stop_m".into(), number(state.stop_m));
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
    o.insert("sectors".into(), sectors.into());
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
    o.insert("nearest".into(), nearest);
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
    o.insert("sensors".into(), sensors.into());
    o.insert("missing".into(), mask_ids(state.missing_mask));
    o.insert("out_of_order".into(), mask_ids(state.out_of_order_mask));
    Value::Object(o).to_string()
}

/// An `obstacles` sample as text: the left / centre / right picture and the nearest obstacle,
/// then one line with every sensor, e.g.
/// `obstacles  #12  cycle 41  [L 1.20 m caution] [C 0.30 m STOP] [R clear]  nearest 0.30 m @ -3° (s2)  age 0.1 s`
/// and `  s0 ok 1.20 m  s1 stale  s2 ok 0.30 m stuck`. Flags other than caution and stop follow
/// the age.
pub fn render_obstacles_human(state: &ObstacleState, now_mono_ns: u64) -> String {
    let sectors: Vec<String> = state
        .sectors
        .iter()
        .zip(["L", "C", "R"])
        .map(|(s, letter)| {
            if s.blind != 0 {
                return format!("[{letter} blind]");
            }
            let range = if s.nearest_m.is_finite() {
                format!(" {:.2} m", s.nearest_m)
            } else {
                String::new()
            };
            match s.level {
                obstacle_level::STOP => format!("[{letter}{range} STOP]"),
                obstacle_level::CAUTION => format!("[{letter}{range} caution]"),
                _ if range.is_empty() => format!("[{letter} clear]"),
                _ => format!("[{letter}{range}]"),
            }
        })
        .collect();
    let nearest = if state.nearest_sensor < 0 {
        "nothing near".to_string()
    } else {
        format!(
            "nearest {} m @ {}° (s{})",
            fixed(state.nearest_range_m, 2),
            fixed(state.nearest_bearing_deg, 0),
            state.nearest_sensor
        )
    };
    let others: Vec<&str> =
        obstacle_flags::names(state.flags & !(obstacle_flags::CAUTION | obstacle_flags::STOP))
            .collect();
    let mut text = format!(
        "obstacles  #{seq}  cycle {cycle}  {sectors}  {nearest}  age {age}",
        seq = state.header.seq,
        cycle = state.cycle,
        sectors = sectors.join(" "),
        age = age(state.header.mono_ns, now_mono_ns),
    );
    if !others.is_empty() {
        text.push_str("  ");
        text.push_str(&others.join(","));
    }
    if !state.entries().is_empty() {
        let sensors: Vec<String> = state
            .entries()
            .iter()
            .map(|e| {
                let mut s = format!("s{} {}", e.id, sonar_validity::name(e.validity));
                if e.range_m.is_finite() {
                    s.push_str(&format!(" {:.2} m", e.range_m));
                }
                if e.stuck != 0 {
                    s.push_str(" stuck");
                }
                s
            })
            .collect();
        text.push_str("\n  ");
        text.push_str(&sensors.join("  "));
    }
    text
}

/// The sensor ids set in a one-bit-per-id mask, as a JSON array.
fn mask_ids(mask: u8) -> Value {
    (0..8u8)
        .filter(|id| mask & (1 << id) != 0)
        .map(Value::from)
        .collect::<Vec<_>>()
        .into()
}

/// A `gps` sample as one JSON object; keys in the documented order.
pub fn render_gps_json(fix: &GpsFix) -> String {
    let mut o = Map::new();
    o.insert("topic".into(), topic::GPS.into());
    o.insert("seq".into(), fix.header.seq.into());
    o.insert("mono_ns".into(), fix.header.mono_ns.into());
    o.insert(
        "time".into(),
        iso8601_utc_ms(fix.header.utc_ns).map_or(Value::Null, Value::String),
    );
    o.insert("mode".into(), fix.mode.into());
    o.insert("quality".into(), count(fix.quality.into()));
    o.insert("lat".into(), number(fix.lat_deg));
    o.insert("lon".into(), number(fix.lon_deg));
    o.insert("alt_msl_m".into(), number(fix.alt_msl_m));
    o.insert("alt_hae_m".into(), number(fix.alt_hae_m));
    o.insert("speed_mps".into(), number(fix.speed_mps));
    o.insert("track_deg".into(), number(fix.track_deg));
    o.insert("sats_used".into(), count(fix.sats_used.into()));
    o.insert("sats_visible".into(), count(fix.sats_visible.into()));
    o.insert("hdop".into(), number(fix.hdop));
    o.insert("vdop".into(), number(fix.vdop));
    o.insert("pdop".into(), number(fix.pdop));
    o.insert("epe_h_m".into(), number(fix.epe_h_m));
    o.insert("heading_true_deg".into(), number(fix.heading_true_deg));
    o.insert("usable".into(), (fix.usable != 0).into());
    o.insert(
        "unusable_reason".into(),
        match fix.unusable_reason {
            reason::NONE => Value::Null,
            code => reason::name(code).into(),
        },
    );
    Value::Object(o).to_string()
}

/// A `gps` sample as one line of text, e.g.
/// `gps  #123  3D fix (q1)  usable   38.1104940 -122.6268970  alt 83.1 m  0.02 m/s 0.0°  sats 12/26  hdop 0.54  epe 2.6 m  age 0.3 s`.
/// The age is `now_mono_ns - header.mono_ns`: how long ago the sample was decided.
pub fn render_gps_human(fix: &GpsFix, now_mono_ns: u64) -> String {
    let mode = match fix.mode {
        fix_mode::FIX_2D | fix_mode::FIX_3D => format!("{} fix", fix_mode::name(fix.mode)),
        other => fix_mode::name(other).to_string(),
    };
    let quality = if fix.quality >= 0 {
        format!(" (q{})", fix.quality)
    } else {
        String::new()
    };
    let verdict = if fix.usable != 0 {
        "usable".to_string()
    } else {
        format!("UNUSABLE ({})", reason::name(fix.unusable_reason))
    };
    let lat = fixed(fix.lat_deg, 7);
    let lon = fixed(fix.lon_deg, 7);
    format!(
        "gps  #{seq}  {mode}{quality}  {verdict}  {lat:>11} {lon:>12}  alt {alt} m  {speed} m/s {track}°  \
         sats {used}/{visible}  hdop {hdop}  epe {epe} m  age {age}",
        seq = fix.header.seq,
        alt = fixed(fix.alt_msl_m, 1),
        speed = fixed(fix.speed_mps, 2),
        track = fixed(fix.track_deg, 1),
        used = count_text(fix.sats_used.into()),
        visible = count_text(fix.sats_visible.into()),
        hdop = fixed(fix.hdop, 2),
        epe = fixed(fix.epe_h_m, 1),
        age = age(fix.header.mono_ns, now_mono_ns),
    )
}

/// A `devices` sample as one JSON object with every device in a `"devices"` array.
pub fn render_devices_json(status: &DeviceStatus) -> String {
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
pub fn render_device_lines_json(status: &DeviceStatus) -> Vec<String> {
    status
        .entries()
        .iter()
        .map(|e| Value::Object(device_fields(e, devices_head(status))).to_string())
        .collect()
}

/// A `devices` sample as text: a summary line, then the device table indented by two spaces.
pub fn render_devices_human(status: &DeviceStatus, now_mono_ns: u64) -> String {
    let n = status.entries().len();
    let mut text = format!(
        "devices  #{}  {n} device{}  age {}",
        status.header.seq,
        if n == 1 { "" } else { "s" },
        age(status.header.mono_ns, now_mono_ns)
    );
    for line in render_devices_table(status).lines() {
        text.push_str("\n  ");
        text.push_str(line);
    }
    text
}

/// The device table: a header row, then one row per device. Text columns are left aligned,
/// counters right aligned; an empty last error is `-`.
pub fn render_devices_table(status: &DeviceStatus) -> String {
    const HEAD: [&str; 11] = [
        "NAME",
        "KIND",
        "STATE",
        "PATH",
        "BYTES",
        "GOOD",
        "CKSUM",
        "MALFORMED",
        "IGNORED",
        "RECONNECTS",
        "LAST-ERROR",
    ];
    // Counters (right aligned) are columns 4..=9.
    let right_aligned = |column: usize| (4..=9).contains(&column);
    let mut rows = vec![HEAD.map(String::from)];
    for e in status.entries() {
        let error = fixed_str(&e.last_error);
        rows.push([
            printable(&fixed_str(&e.name)),
            device_kind::name(e.kind).to_string(),
            device_state::name(e.state).to_string(),
            printable(&fixed_str(&e.path)),
            e.bytes.to_string(),
            e.sentences_good.to_string(),
            e.checksum_failures.to_string(),
            e.malformed.to_string(),
            e.ignored.to_string(),
            e.reconnects.to_string(),
            if error.is_empty() {
                "-".to_string()
            } else {
                printable(&error)
            },
        ]);
    }
    let mut widths = [0usize; 11];
    for row in &rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(cell.chars().count());
        }
    }
    let mut text = String::new();
    for row in &rows {
        let mut line = String::new();
        for (column, (cell, width)) in row.iter().zip(widths).enumerate() {
            if column > 0 {
                line.push_str("  ");
            }
            let pad = " ".repeat(width - cell.chars().count());
            if right_aligned(column) {
                line.push_str(&pad);
                line.push_str(cell);
            } else {
                line.push_str(cell);
                line.push_str(&pad);
            }
        }
        text.push_str(line.trim_end());
        text.push('\n');
    }
    text
}

/// `utc_ns` (ns since the Unix epoch) as ISO 8601 UTC with milliseconds,
/// e.g. `2020-07-11T22:37:45.000Z`; `None` for [`UTC_UNKNOWN`]. Sub-millisecond digits are cut,
/// not rounded, so a time never shows a second that has not begun yet.
pub fn iso8601_utc_ms(utc_ns: i64) -> Option<String> {
    if utc_ns == UTC_UNKNOWN {
        return None;
    }
    let secs = utc_ns.div_euclid(1_000_000_000);
    let ms = utc_ns.rem_euclid(1_000_000_000) / 1_000_000;
    let (year, month, day) = civil_from_days(secs.div_euclid(86_400));
    let second_of_day = secs.rem_euclid(86_400);
    Some(format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{ms:03}Z",
        second_of_day / 3600,
        second_of_day % 3600 / 60,
        second_of_day % 60
    ))
}

/// Howard Hinnant's `civil_from_days`: the proleptic Gregorian (year, month, day) of a day
/// count since 1970-01-01. Exact for every i64 nanosecond time (years 1677..=2262), and far
/// beyond; see <https://howardhinnant.github.io/date_algorithms.html#civil_from_days>.
fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097); // day of era, [0, 146096]
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365; // year of era, [0, 399]
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100); // day of year from March 1st, [0, 365]
    let mp = (5 * doy + 2) / 153; // month from March, [0, 11]
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32; // [1, 31]
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32; // [1, 12]
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month, day)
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

fn mono_or_never(ns: u64) -> Value {
    if ns == 0 {
        Value::Null
    } else {
        ns.into()
    }
}

/// A float with `decimals` digits, `-` when unknown.
fn fixed(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else {
        "-".to_string()
    }
}

fn count_text(v: i32) -> String {
    if v < 0 {
        "-".to_string()
    } else {
        v.to_string()
    }
}

/// `now - then` in seconds with one decimal, `-` when `then` is unknown (0).
fn age(then_mono_ns: u64, now_mono_ns: u64) -> String {
    if then_mono_ns == 0 {
        return "-".to_string();
    }
    let tenths = now_mono_ns.saturating_sub(then_mono_ns) / 100_000_000;
    format!("{}.{} s", tenths / 10, tenths % 10)
}

/// `s` with control characters escaped (`\n`, `\u{1b}`), for the terminal.
fn printable(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use umbra_msg::{set_fixed_str, Header};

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
        use umbra_msg::{ObstacleSector, SonarEntry};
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
        use umbra_msg::PlaneSpot;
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

    #[test]
    fn laser_text_shows_the_plane_or_the_refusal() {
        assert_eq!(
            render_laser_human(&plane_scene(), 5 * SEC + 100_000_000),
            "laser  #12  cam 0  2000.2 mm ±0.5  θx 10.20° θy -14.91°  5 spots  age 0.1 s"
        );
        let refused = PlaneObservation {
            header: Header::new(13, 5 * SEC, UTC_UNKNOWN),
            camera_id: 3,
            refusal_reason: plane_refusal::GRAZING_INCIDENCE,
            spot_count: 3,
            ..PlaneObservation::default()
        };
        assert_eq!(
            render_laser_human(&refused, 5 * SEC + 100_000_000),
            "laser  #13  cam 3  REFUSED (grazing_incidence)  3 spots  age 0.1 s"
        );
        let one = PlaneObservation {
            refusal_reason: plane_refusal::SPOT_OUT_OF_RANGE,
            refusal_laser: 2,
            spot_count: 1,
            ..PlaneObservation::default()
        };
        assert_eq!(
            render_laser_human(&one, 0),
            "laser  #0  cam 0  REFUSED (spot_out_of_range, laser 2)  1 spot  age -"
        );
    }

    #[test]
    fn laser_json_has_every_field() {
        let json: Value = serde_json::from_str(&render_laser_json(&plane_scene())).unwrap();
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
        let json: Value = serde_json::from_str(&render_laser_json(&refused)).unwrap();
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
    fn obstacles_text_draws_the_sectors_and_every_sensor() {
        assert_eq!(
            render_obstacles_human(&obstacle_scene(), 5 * SEC + 100_000_000),
            "obstacles  #12  cycle 41  [L 1.20 m caution] [C 0.30 m STOP] [R blind]  \
             nearest 0.30 m @ -3° (s2)  age 0.1 s  degraded\n  \
             s0 ok 1.20 m  s1 clear 6.45 m  s2 ok 0.30 m stuck  s3 missing"
        );
        let nothing = ObstacleState::default();
        assert_eq!(
            render_obstacles_human(&nothing, 0),
            "obstacles  #0  cycle 0  [L clear] [C clear] [R clear]  nothing near  age -"
        );
    }

    #[test]
    fn obstacles_json_has_every_field() {
        let json: Value = serde_json::from_str(&render_obstacles_json(&obstacle_scene())).unwrap();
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
        let nothing: Value =
            serde_json::from_str(&render_obstacles_json(&ObstacleState::default())).unwrap();
        assert_eq!(nothing["nearest"], Value::Null);
        assert_eq!(nothing["sensors"], serde_json::json!([]));
    }

    #[test]
    fn gps_json_has_every_field_in_order() {
        assert_eq!(
            render_gps_json(&good_fix()),
            r#"{"topic":"gps","seq":123,"mono_ns":5000000000,"time":"2020-07-11T22:37:45.000Z","mode":3,"quality":1,"lat":38.110494,"lon":-122.626897,"alt_msl_m":83.1,"alt_hae_m":51.2,"speed_mps":0.02,"track_deg":0.0,"sats_used":12,"sats_visible":26,"hdop":0.54,"vdop":0.9,"pdop":1.05,"epe_h_m":2.6,"heading_true_deg":null,"usable":true,"unusable_reason":null}"#
        );
    }

    #[test]
    fn gps_json_says_null_for_everything_unknown() {
        assert_eq!(
            render_gps_json(&GpsFix::default()),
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
        let v: Value = serde_json::from_str(&render_gps_json(&fix)).unwrap();
        assert_eq!(v["lat"].as_f64(), Some(38.11049412345678));
        assert_eq!(v["lon"], Value::Null);
        assert_eq!(v["usable"], Value::Bool(false));
        assert_eq!(v["unusable_reason"], "hdop_high");
        let unknown = GpsFix {
            unusable_reason: 999,
            ..fix
        };
        let v: Value = serde_json::from_str(&render_gps_json(&unknown)).unwrap();
        assert_eq!(v["unusable_reason"], "unknown");
    }

    #[test]
    fn gps_text_for_a_usable_fix() {
        assert_eq!(
            render_gps_human(&good_fix(), 5 * SEC + 300_000_000),
            "gps  #123  3D fix (q1)  usable   38.1104940 -122.6268970  alt 83.1 m  0.02 m/s 0.0°  \
             sats 12/26  hdop 0.54  epe 2.6 m  age 0.3 s"
        );
    }

    #[test]
    fn gps_text_for_a_stale_fix_and_for_nothing_known() {
        let stale = GpsFix {
            header: Header::new(124, 8 * SEC, UTC_UNKNOWN),
            usable: 0,
            unusable_reason: reason::STALE,
            ..good_fix()
        };
        assert_eq!(
            render_gps_human(&stale, 10 * SEC + 50_000_000),
            "gps  #124  3D fix (q1)  UNUSABLE (stale)   38.1104940 -122.6268970  alt 83.1 m  \
             0.02 m/s 0.0°  sats 12/26  hdop 0.54  epe 2.6 m  age 2.0 s"
        );
        assert_eq!(
            render_gps_human(&GpsFix::default(), 10 * SEC),
            "gps  #0  not seen  UNUSABLE (no_data)            -            -  alt - m  - m/s -°  \
             sats -/-  hdop -  epe - m  age -"
        );
    }

    #[test]
    fn gps_text_age_never_goes_negative() {
        assert!(render_gps_human(&good_fix(), SEC).ends_with("age 0.0 s"));
    }

    #[test]
    fn iso_times() {
        assert_eq!(iso8601_utc_ms(UTC_UNKNOWN), None);
        assert_eq!(iso8601_utc_ms(0).unwrap(), "1970-01-01T00:00:00.000Z");
        assert_eq!(
            iso8601_utc_ms(1_594_507_065_123_999_999).unwrap(),
            "2020-07-11T22:37:45.123Z"
        );
        assert_eq!(iso8601_utc_ms(-1).unwrap(), "1969-12-31T23:59:59.999Z");
        // Leap days, centuries and the ends of the i64 range.
        assert_eq!(
            iso8601_utc_ms(951_782_400 * SEC as i64).unwrap(),
            "2000-02-29T00:00:00.000Z"
        );
        assert_eq!(
            iso8601_utc_ms(4_107_542_399 * SEC as i64).unwrap(),
            "2100-02-28T23:59:59.000Z"
        );
        assert_eq!(
            iso8601_utc_ms(4_107_542_400 * SEC as i64).unwrap(),
            "2100-03-01T00:00:00.000Z"
        );
        assert_eq!(
            iso8601_utc_ms(i64::MAX).unwrap(),
            "2262-04-11T23:47:16.854Z"
        );
        assert_eq!(
            iso8601_utc_ms(i64::MIN + 1).unwrap(),
            "1677-09-21T00:12:43.145Z"
        );
    }

    #[test]
    fn civil_from_days_matches_a_day_by_day_walk() {
        let days_in = |y: i64, m: u32| match m {
            2 if (y % 4 == 0 && y % 100 != 0) || y % 400 == 0 => 29,
            2 => 28,
            4 | 6 | 9 | 11 => 30,
            _ => 31,
        };
        let (mut y, mut m, mut d) = (1600, 1, 1);
        let start = -135_140; // 1600-01-01
        for days in start..start + 300_000 {
            assert_eq!(civil_from_days(days), (y, m, d), "day {days}");
            d += 1;
            if d > days_in(y, m) {
                d = 1;
                m += 1;
                if m > 12 {
                    m = 1;
                    y += 1;
                }
            }
        }
    }

    #[test]
    fn devices_json_with_all_devices_in_one_object() {
        assert_eq!(
            render_devices_json(&two_devices()),
            concat!(
                r#"{"topic":"devices","seq":45,"mono_ns":7000000000,"devices":["#,
                r#"{"name":"gps","kind":"gps","path":"/dev/ttyUSB0","state":"receiving","bytes":123456,"#,
                r#""sentences_good":2000,"checksum_failures":3,"malformed":1,"ignored":250,"reconnects":0,"#,
                r#""last_rx_mono_ns":6999999000,"state_since_mono_ns":2000000000,"last_error":null,"#,
                r#""last_error_mono_ns":null},"#,
                r#"{"name":"sonar-front","kind":"sonar","path":"/dev/serial/by-id/usb-MaxBotix","#,
                r#""state":"absent","bytes":0,"sentences_good":0,"checksum_failures":0,"malformed":0,"#,
                r#""ignored":0,"reconnects":12,"last_rx_mono_ns":null,"state_since_mono_ns":6000000000,"#,
                r#""last_error":"open /dev/serial/by-id/usb-MaxBotix: No such file or directory","#,
                r#""last_error_mono_ns":6000000000}]}"#
            )
        );
    }

    #[test]
    fn devices_json_one_line_per_device() {
        let lines = render_device_lines_json(&two_devices());
        assert_eq!(lines.len(), 2);
        assert!(lines[0].starts_with(
            r#"{"topic":"devices","seq":45,"mono_ns":7000000000,"name":"gps","kind":"gps","#
        ));
        let v: Value = serde_json::from_str(&lines[1]).unwrap();
        assert_eq!(v["name"], "sonar-front");
        assert_eq!(v["reconnects"], 12);
        assert!(render_device_lines_json(&DeviceStatus::default()).is_empty());
    }

    #[test]
    fn devices_json_never_reads_past_count() {
        let mut status = two_devices();
        status.count = 99;
        let v: Value = serde_json::from_str(&render_devices_json(&status)).unwrap();
        assert_eq!(v["devices"].as_array().map(Vec::len), Some(16));
    }

    #[test]
    fn device_table() {
        assert_eq!(
            render_devices_table(&two_devices()),
            "NAME         KIND   STATE      PATH                             BYTES  GOOD  CKSUM  MALFORMED  IGNORED  RECONNECTS  LAST-ERROR\n\
             gps          gps    receiving  /dev/ttyUSB0                    123456  2000      3          1      250           0  -\n\
             sonar-front  sonar  absent     /dev/serial/by-id/usb-MaxBotix       0     0      0          0        0          12  open /dev/serial/by-id/usb-MaxBotix: No such file or directory\n"
        );
    }

    #[test]
    fn devices_text_has_a_summary_line_and_the_indented_table() {
        let text = render_devices_human(&two_devices(), 7 * SEC + 250_000_000);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "devices  #45  2 devices  age 0.2 s");
        assert!(lines[1].starts_with("  NAME         KIND"));
        assert!(lines[3].starts_with("  sonar-front  sonar  absent"));
        assert_eq!(lines.len(), 4);
    }

    #[test]
    fn text_escapes_control_characters_from_the_bus() {
        let mut status = DeviceStatus {
            count: 1,
            ..DeviceStatus::default()
        };
        status.devices[0] = entry("evil\u{1b}[2J", 0, 42, "/dev/x\n", "bad\tthing");
        let table = render_devices_table(&status);
        assert!(!table.contains('\u{1b}') && !table.contains('\t'));
        assert!(table.contains(r"evil\u{1b}[2J  unknown  unknown  /dev/x\n"));
        assert!(table.contains(r"bad\tthing"));
        assert_eq!(table.lines().count(), 2);
    }
}
