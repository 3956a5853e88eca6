//! How samples are printed: one JSON object per line, or aligned text for people.
//!
//! The JSON encoding is [`umbra_msg::json`]'s, shared with the daemon; this module holds the
//! text format. Pure: values in, strings out. No I/O and no clock: the caller passes "now"
//! (CLOCK_MONOTONIC, ns) where an age is shown, so every output here is pinned by tests. Unknown
//! values (NaN floats, -1 counts) are `null` in JSON and `-` in text. Strings from the bus come
//! from another process: JSON escapes them, the text format shows control characters escaped so
//! that a device path or error message can never drive the terminal.

use umbra_msg::control::{ControlReply, RouteWaypoint};
use umbra_msg::{
    device_kind, device_state, fix_mode, fixed_str, guidance_command, guidance_reason,
    heading_source, json, low_latency, obstacle_flags, obstacle_level, plane_refusal,
    position_source, reason, sonar_validity, view_prior, view_refusal, DeviceStatus, GpsFix,
    Guidance, Imu, ObstacleState, Odometry, PlaneObservation, Position, SimTruth, ViewObservation,
};

/// Output format (`--format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Aligned text for people.
    Human,
    /// One JSON object per line, a sample's always with "topic".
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
            Format::Json => json::gps(self),
        }
    }
}

impl Render for Position {
    fn render(&self, format: Format, now_mono_ns: u64) -> String {
        match format {
            Format::Human => render_position_human(self, now_mono_ns),
            Format::Json => json::position(self),
        }
    }
}

impl Render for DeviceStatus {
    fn render(&self, format: Format, now_mono_ns: u64) -> String {
        match format {
            Format::Human => render_devices_human(self, now_mono_ns),
            Format::Json => json::devices(self),
        }
    }
}

impl Render for ObstacleState {
    fn render(&self, format: Format, now_mono_ns: u64) -> String {
        match format {
            Format::Human => render_obstacles_human(self, now_mono_ns),
            Format::Json => json::obstacles(self),
        }
    }
}

impl Render for PlaneObservation {
    fn render(&self, format: Format, now_mono_ns: u64) -> String {
        match format {
            Format::Human => render_laser_human(self, now_mono_ns),
            Format::Json => json::laser(self),
        }
    }
}

impl Render for ViewObservation {
    fn render(&self, format: Format, now_mono_ns: u64) -> String {
        match format {
            Format::Human => render_view_human(self, now_mono_ns),
            Format::Json => json::view(self),
        }
    }
}

impl Render for Odometry {
    fn render(&self, format: Format, now_mono_ns: u64) -> String {
        match format {
            Format::Human => render_odometry_human(self, now_mono_ns),
            Format::Json => json::odometry(self),
        }
    }
}

impl Render for Imu {
    fn render(&self, format: Format, now_mono_ns: u64) -> String {
        match format {
            Format::Human => render_imu_human(self, now_mono_ns),
            Format::Json => json::imu(self),
        }
    }
}

impl Render for SimTruth {
    fn render(&self, format: Format, now_mono_ns: u64) -> String {
        match format {
            Format::Human => render_sim_truth_human(self, now_mono_ns),
            Format::Json => json::sim_truth(self),
        }
    }
}

/// An `odometry` sample as one line of text, e.g.
/// `odometry  #40  left 12.345 m  right 12.301 m  1.02 m/s  yaw +3.1°/s  age 0.0 s`.
pub fn render_odometry_human(o: &Odometry, now_mono_ns: u64) -> String {
    format!(
        "odometry  #{}  left {:.3} m  right {:.3} m  {} m/s  yaw {}°/s  age {}",
        o.header.seq,
        o.left_m,
        o.right_m,
        fixed_or_dash(o.speed_mps, 2),
        signed_or_dash(o.yaw_rate_dps, 1),
        age(o.header.mono_ns, now_mono_ns)
    )
}

/// An `imu` sample as one line of text, e.g.
/// `imu  #9  rate x +0.25 y -0.50 z +12.00°/s  accel x - y - z +9.81 m/s²  age 0.0 s`
/// (body frame, rates anticlockwise positive; `-`: not measured).
pub fn render_imu_human(i: &Imu, now_mono_ns: u64) -> String {
    format!(
        "imu  #{}  rate x {} y {} z {}°/s  accel x {} y {} z {} m/s²  age {}",
        i.header.seq,
        signed(i.rate_x_dps, 2),
        signed(i.rate_y_dps, 2),
        signed(i.rate_z_dps, 2),
        signed(i.accel_x_mps2, 2),
        signed(i.accel_y_mps2, 2),
        signed(i.accel_z_mps2, 2),
        age(i.header.mono_ns, now_mono_ns)
    )
}

/// A `sim_truth` sample as one line of text, e.g.
/// `sim_truth  #12  t 1.2 s  52.0000100 4.0000200  e 1.36 n 1.11 m  heading 45.0°  1.00 m/s  clearance 3.20 m  zone -  age 0.0 s`.
pub fn render_sim_truth_human(t: &SimTruth, now_mono_ns: u64) -> String {
    format!(
        "sim_truth  #{}  t {:.1} s  {:.7} {:.7}  e {:.2} n {:.2} m  heading {:.1}°  {:.2} m/s  \
         clearance {} m  zone {}  age {}",
        t.header.seq,
        t.sim_time_s,
        t.lat_deg,
        t.lon_deg,
        t.east_m,
        t.north_m,
        t.heading_deg,
        t.speed_mps,
        fixed_or_dash(t.clearance_m, 2),
        count_text(t.zone),
        age(t.header.mono_ns, now_mono_ns)
    )
}

/// `v` with `digits` decimals, `-` when not finite.
fn fixed_or_dash(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "-".to_string()
    }
}

/// `v` signed with `digits` decimals, `-` when not finite.
fn signed_or_dash(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:+.digits$}")
    } else {
        "-".to_string()
    }
}

impl Render for Guidance {
    fn render(&self, format: Format, now_mono_ns: u64) -> String {
        match format {
            Format::Human => render_guidance_human(self, now_mono_ns),
            Format::Json => json::guidance(self),
        }
    }
}

/// A `guidance` sample as one line of text, e.g.
/// `guidance  #12  right  turn +4.5°/s  1.20 m/s  wp 2/5 "Gate"  bearing 87.1°  dist 42.3 m  xtrack -0.4 m  heading 85.0° (hdg)  err +2.1°  age 0.1 s`.
/// The reason follows the command in parentheses when there is one (`stop (obstacle_stop)`),
/// unless it only repeats it (`paused`). `wp K/N`: the active waypoint's index (from 0, `-`
/// when none) of the route's N, then its name when it has one.
pub fn render_guidance_human(g: &Guidance, now_mono_ns: u64) -> String {
    let command = guidance_command::name(g.command);
    let repeats = g.command == guidance_command::PAUSED && g.reason == guidance_reason::PAUSED;
    let action = if g.reason == guidance_reason::NONE || repeats {
        command.to_string()
    } else {
        format!("{command} ({})", guidance_reason::name(g.reason))
    };
    let name = fixed_str(&g.waypoint_name);
    let waypoint = if name.is_empty() {
        String::new()
    } else {
        format!(" \"{}\"", printable(&name))
    };
    format!(
        "guidance  #{seq}  {action}  turn {turn}°/s  {speed} m/s  wp {index}/{count}{waypoint}  \
         bearing {bearing}°  dist {dist} m  xtrack {xtrack} m  heading {heading}° ({source})  \
         err {err}°  age {age}",
        seq = g.header.seq,
        turn = signed(g.turn_rate_dps, 1),
        speed = fixed(g.speed_mps, 2),
        index = count_text(g.waypoint_index),
        count = g.waypoint_count,
        bearing = fixed(g.bearing_deg, 1),
        dist = fixed(g.distance_m, 1),
        xtrack = signed(g.cross_track_m, 1),
        heading = fixed(g.heading_deg, 1),
        source = heading_source::name(g.heading_source),
        err = signed(g.heading_error_deg, 1),
        age = age(g.header.mono_ns, now_mono_ns),
    )
}

/// The route as a control reply states it, in one line: `5 waypoints, active 2 (Gate)`, or
/// `5 waypoints, done` once no waypoint is active, or `no route`; then `, following the
/// receiver` and `, paused` when they apply. The active waypoint's name is looked up in
/// `waypoints` (a `route show` answer; other answers carry none, and the name is left out).
pub fn route_summary(reply: &ControlReply, waypoints: &[RouteWaypoint]) -> String {
    let n = reply.waypoint_count;
    let mut text = if n == 0 {
        "no route".to_string()
    } else {
        let plural = if n == 1 { "" } else { "s" };
        let active = match u32::try_from(reply.active_index) {
            Ok(index) => {
                let name = waypoints
                    .iter()
                    .find(|w| w.index == index)
                    .map(|w| fixed_str(&w.name))
                    .filter(|name| !name.is_empty())
                    .map(|name| format!(" ({})", printable(&name)))
                    .unwrap_or_default();
                format!("active {index}{name}")
            }
            Err(_) => "done".to_string(),
        };
        format!("{n} waypoint{plural}, {active}")
    };
    if reply.follow_receiver != 0 {
        text.push_str(", following the receiver");
    }
    if reply.paused != 0 {
        text.push_str(", paused");
    }
    text
}

/// The waypoint table of `route show`: a header row, then one row per waypoint, the active one
/// (index `active_index`) marked with `*` in the first column. Unknown numbers and empty names
/// are `-`.
pub fn render_route_table(waypoints: &[RouteWaypoint], active_index: i32) -> String {
    const HEAD: [&str; 6] = ["INDEX", "NAME", "LAT", "LON", "RADIUS", "REACHED"];
    // Numbers (right aligned) are columns 0, 2, 3 and 4.
    let right_aligned = |column: usize| matches!(column, 0 | 2 | 3 | 4);
    let mut rows = vec![HEAD.map(String::from)];
    let mut marks = vec!["  "];
    for w in waypoints {
        let name = fixed_str(&w.name);
        let active = i64::from(w.index) == i64::from(active_index);
        marks.push(if active { "* " } else { "  " });
        rows.push([
            w.index.to_string(),
            if name.is_empty() {
                "-".to_string()
            } else {
                printable(&name)
            },
            fixed(w.lat_deg, 7),
            fixed(w.lon_deg, 7),
            format!("{} m", fixed(w.radius_m, 1)),
            if w.reached != 0 { "yes" } else { "no" }.to_string(),
        ]);
    }
    marks
        .iter()
        .zip(table(&rows, right_aligned))
        .map(|(mark, line)| format!("{mark}{line}\n"))
        .collect()
}

/// Lays `rows` out in columns two spaces apart, each as wide as its widest cell: the columns
/// `right_aligned` says padded on the left, the others on the right. One line per row, without
/// trailing spaces.
fn table<const N: usize>(
    rows: &[[String; N]],
    right_aligned: impl Fn(usize) -> bool,
) -> Vec<String> {
    let mut widths = [0usize; N];
    for row in rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(cell.chars().count());
        }
    }
    rows.iter()
        .map(|row| {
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
            line.trim_end().to_string()
        })
        .collect()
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

/// A `view` sample as one line of text, e.g.
/// `view  #12  cam 1 sees cam 0  at (412.3, -98.1, 35.0) mm ±8.2  turned 14.21°  5 of 6 spots  prior mounts  age 0.1 s`,
/// or for a refused frame `view  #13  cam 1 sees cam 0  REFUSED (no_match)  4 seen  age 0.1 s`.
/// `at`: the observer's projection centre in the subject camera's frame, mm; `±`: the square
/// root of the trace of the covariance's position block, mm; `turned`: the angle of the
/// observer-to-subject rotation, `2·acos(w)`.
pub fn render_view_human(obs: &ViewObservation, now_mono_ns: u64) -> String {
    let seen = obs.spots_seen;
    let pose = if obs.ok != 0 {
        let [x, y, z] = obs.position_mm;
        let cov = &obs.covariance;
        format!(
            "at ({}, {}, {}) mm ±{}  turned {}°  {} of {seen} spot{}  prior {}",
            fixed(x, 1),
            fixed(y, 1),
            fixed(z, 1),
            fixed((cov[0] + cov[7] + cov[14]).sqrt(), 1),
            fixed(rotation_angle_deg(obs.rotation_xyzw), 2),
            obs.spots_used,
            if seen == 1 { "" } else { "s" },
            view_prior::name(obs.prior),
        )
    } else {
        format!(
            "REFUSED ({})  {seen} seen",
            view_refusal::name(obs.refusal_reason)
        )
    };
    format!(
        "view  #{seq}  cam {cam} sees cam {subject}  {pose}  age {age}",
        seq = obs.header.seq,
        cam = obs.camera_id,
        subject = obs.subject_camera_id,
        age = age(obs.header.mono_ns, now_mono_ns),
    )
}

/// The angle a unit quaternion `[x, y, z, w]` turns by, degrees in [0, 180]: `2·acos(|w|)`,
/// `w` clamped so that rounding cannot push it out of acos's domain. NaN when `w` is unknown.
fn rotation_angle_deg([_, _, _, w]: [f64; 4]) -> f64 {
    2.0 * w.abs().clamp(0.0, 1.0).acos().to_degrees()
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

/// A `position` sample as one line of text, e.g.
/// `position  #12  gps  52.0000100 4.0000200  e 1.36 n 1.11 m  σ 0.80 m  heading 45.0° ±2.0°  planes 3  age 0.1 s`.
/// σ: the horizontal standard deviation along the worst direction, the square root of the
/// covariance's largest eigenvalue; ±: the heading's standard deviation. A position that may
/// not be steered by says `UNUSABLE` after its source. `planes`: plane observations taken since
/// the daemon started.
pub fn render_position_human(p: &Position, now_mono_ns: u64) -> String {
    let source = position_source::name(p.source);
    let verdict = if p.usable != 0 {
        source.to_string()
    } else {
        format!("{source}  UNUSABLE")
    };
    format!(
        "position  #{seq}  {verdict}  {lat} {lon}  e {east} n {north} m  σ {sigma} m  \
         heading {heading}° ±{heading_sigma}°  planes {planes}  age {age}",
        seq = p.header.seq,
        lat = fixed(p.lat_deg, 7),
        lon = fixed(p.lon_deg, 7),
        east = fixed(p.east_m, 2),
        north = fixed(p.north_m, 2),
        sigma = fixed(horizontal_sigma_m(p.cov_en_m2), 2),
        heading = fixed(p.heading_deg, 1),
        heading_sigma = fixed(p.var_heading_deg2.sqrt(), 1),
        planes = p.planes_matched,
        age = age(p.header.mono_ns, now_mono_ns),
    )
}

/// The square root of the largest eigenvalue of the horizontal covariance `[ee, en, nn]`, m:
/// the standard deviation along the direction the position is least sure of. NaN when any
/// element is unknown.
fn horizontal_sigma_m([ee, en, nn]: [f64; 3]) -> f64 {
    let mean = (ee + nn) / 2.0;
    let half_diff = (ee - nn) / 2.0;
    (mean + half_diff.hypot(en)).sqrt()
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
    const HEAD: [&str; 13] = [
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
        "DROPPED",
        "LATENCY",
        "LAST-ERROR",
    ];
    // Counters (right aligned) are columns 4..=10.
    let right_aligned = |column: usize| (4..=10).contains(&column);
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
            // Frames the driver dropped: cameras only.
            if e.kind == device_kind::CAMERA {
                e.frames_dropped.to_string()
            } else {
                "-".to_string()
            },
            // A serial port's low-latency setting and its USB bridge's timer.
            match (low_latency::name(e.low_latency), e.latency_timer_ms) {
                (None, 0) => "-".to_string(),
                (Some(set), 0) => set.to_string(),
                (Some(set), ms) => format!("{set}/{ms}ms"),
                (None, ms) => format!("{ms}ms"),
            },
            if error.is_empty() {
                "-".to_string()
            } else {
                printable(&error)
            },
        ]);
    }
    table(&rows, right_aligned)
        .iter()
        .map(|line| format!("{line}\n"))
        .collect()
}

/// A float with `decimals` digits, `-` when unknown.
fn fixed(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else {
        "-".to_string()
    }
}

/// A float with `decimals` digits and its sign always shown (`+2.1`, `-0.4`), `-` when unknown.
fn signed(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:+.decimals$}")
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
pub(crate) fn printable(s: &str) -> String {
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
    use umbra_msg::{sector, set_fixed_str, DeviceEntry, Header, UTC_UNKNOWN};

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
            low_latency: low_latency::SET,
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

    fn view_scene() -> ViewObservation {
        let mut covariance = [0.0; 36];
        // Position variances summing to 67.24 mm²: ±8.2 mm.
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
            // 2·acos(0.99232) = 14.211°.
            rotation_xyzw: [0.02, 0.122, -0.01, 0.99232],
            covariance,
            body_position_mm: [185.0, -412.3, 98.1],
            body_rotation_xyzw: [0.5, -0.5, 0.5, 0.5],
            rms_px: 0.42,
            noise_px: 0.15,
            camera_id: 1,
            subject_camera_id: 0,
            ok: 1,
            spots_used: 5,
            spots_seen: 6,
            prior: view_prior::MOUNTS,
            ..ViewObservation::default()
        }
    }

    fn on_the_way() -> Guidance {
        let mut g = Guidance {
            header: Header::new(12, 5 * SEC, UTC_UNKNOWN),
            turn_rate_dps: 0.0,
            speed_mps: 1.2,
            heading_error_deg: 2.1,
            heading_deg: 85.0,
            bearing_deg: 87.1,
            distance_m: 42.3,
            cross_track_m: -0.4,
            fix_mono_ns: 5 * SEC,
            waypoint_index: 2,
            waypoint_count: 5,
            command: guidance_command::FORWARD,
            heading_source: heading_source::HDG,
            ..Guidance::default()
        };
        set_fixed_str(&mut g.waypoint_name, "Gate");
        g
    }

    #[test]
    fn imu_line() {
        let i = Imu {
            header: umbra_msg::Header::new(9, 10_000_000_000, umbra_msg::UTC_UNKNOWN),
            rate_x_dps: 0.25,
            rate_y_dps: -0.5,
            rate_z_dps: 12.0,
            accel_z_mps2: 9.80665,
            ..Imu::default()
        };
        assert_eq!(
            render_imu_human(&i, 10_000_000_000),
            "imu  #9  rate x +0.25 y -0.50 z +12.00°/s  accel x - y - z +9.81 m/s²  age 0.0 s"
        );
        assert_eq!(
            i.render(Format::Json, 0),
            "{\"topic\":\"imu\",\"seq\":9,\"mono_ns\":10000000000,\"rate_x_dps\":0.25,\
             \"rate_y_dps\":-0.5,\"rate_z_dps\":12.0,\"accel_x_mps2\":null,\
             \"accel_y_mps2\":null,\"accel_z_mps2\":9.80665}"
        );
    }

    #[test]
    fn odometry_and_ground_truth_lines() {
        let o = Odometry {
            header: umbra_msg::Header::new(40, 10_000_000_000, umbra_msg::UTC_UNKNOWN),
            left_m: 12.345,
            right_m: 12.301,
            speed_mps: 1.02,
            yaw_rate_dps: 3.08,
            track_width_m: 0.5,
        };
        assert_eq!(
            render_odometry_human(&o, 10_000_000_000),
            "odometry  #40  left 12.345 m  right 12.301 m  1.02 m/s  yaw +3.1°/s  age 0.0 s"
        );
        let t = SimTruth {
            header: umbra_msg::Header::new(12, 10_000_000_000, umbra_msg::UTC_UNKNOWN),
            sim_time_s: 1.2,
            lat_deg: 52.00001,
            lon_deg: 4.00002,
            east_m: 1.36,
            north_m: 1.11,
            heading_deg: 45.0,
            speed_mps: 1.0,
            clearance_m: 3.2,
            zone: -1,
            ..SimTruth::default()
        };
        assert_eq!(
            render_sim_truth_human(&t, 10_300_000_000),
            "sim_truth  #12  t 1.2 s  52.0000100 4.0000200  e 1.36 n 1.11 m  heading 45.0°  \
             1.00 m/s  clearance 3.20 m  zone -  age 0.3 s"
        );
    }

    #[test]
    fn guidance_text_is_one_line() {
        assert_eq!(
            render_guidance_human(&on_the_way(), 5 * SEC + 100_000_000),
            "guidance  #12  forward  turn +0.0°/s  1.20 m/s  wp 2/5 \"Gate\"  bearing 87.1°  \
             dist 42.3 m  xtrack -0.4 m  heading 85.0° (hdg)  err +2.1°  age 0.1 s"
        );
        let avoiding = Guidance {
            command: guidance_command::AVOID_LEFT,
            reason: guidance_reason::OBSTACLE_CAUTION,
            turn_rate_dps: -12.04,
            speed_mps: 0.5,
            heading_error_deg: -30.0,
            cross_track_m: 1.25,
            heading_source: heading_source::COG,
            ..on_the_way()
        };
        assert_eq!(
            render_guidance_human(&avoiding, 5 * SEC + 100_000_000),
            "guidance  #12  avoid_left (obstacle_caution)  turn -12.0°/s  0.50 m/s  wp 2/5 \"Gate\"  \
             bearing 87.1°  dist 42.3 m  xtrack +1.2 m  heading 85.0° (cog)  err -30.0°  age 0.1 s"
        );
    }

    #[test]
    fn guidance_text_for_nothing_known_and_for_a_pause() {
        assert_eq!(
            render_guidance_human(&Guidance::default(), 0),
            "guidance  #0  stop  turn +0.0°/s  0.00 m/s  wp -/0  bearing -°  dist - m  xtrack - m  \
             heading -° (none)  err -°  age -"
        );
        let stale = Guidance {
            command: guidance_command::STOP,
            reason: guidance_reason::STALE_POSITION,
            speed_mps: 0.0,
            ..on_the_way()
        };
        assert!(
            render_guidance_human(&stale, 0).starts_with("guidance  #12  stop (stale_position)  ")
        );
        // A reason that only repeats the command is not said twice.
        let paused = Guidance {
            command: guidance_command::PAUSED,
            reason: guidance_reason::PAUSED,
            ..on_the_way()
        };
        assert!(render_guidance_human(&paused, 0).starts_with("guidance  #12  paused  turn"));
        let mut odd = Guidance {
            command: 99,
            reason: 98,
            heading_source: 97,
            ..on_the_way()
        };
        set_fixed_str(&mut odd.waypoint_name, "a\u{1b}[2J");
        let text = render_guidance_human(&odd, 0);
        assert!(text.contains("#12  unknown (unknown)  "), "{text}");
        assert!(text.contains(r#"wp 2/5 "a\u{1b}[2J""#), "{text}");
        assert!(text.contains("(unknown)  err"), "{text}");
        let unnamed = Guidance {
            waypoint_name: [0; umbra_msg::WAYPOINT_NAME_BYTES],
            ..on_the_way()
        };
        assert!(render_guidance_human(&unnamed, 0).contains("wp 2/5  bearing"));
    }

    #[test]
    fn guidance_renders_as_its_json_too() {
        let g = on_the_way();
        assert_eq!(g.render(Format::Json, 0), json::guidance(&g));
        assert_eq!(g.render(Format::Human, 0), render_guidance_human(&g, 0));
    }

    fn fused() -> Position {
        Position {
            header: Header::new(12, 5 * SEC, UTC_UNKNOWN),
            lat_deg: 52.00001,
            lon_deg: 4.00002,
            east_m: 1.36,
            north_m: 1.11,
            heading_deg: 45.0,
            // Eigenvalues 0.64 and 0.36: σ 0.80 m, more than either diagonal's 0.71 m.
            cov_en_m2: [0.5, 0.14, 0.5],
            var_heading_deg2: 4.0,
            planes_matched: 3,
            source: position_source::GPS,
            usable: 1,
            ..Position::default()
        }
    }

    #[test]
    fn position_text_is_one_line() {
        assert_eq!(
            render_position_human(&fused(), 5 * SEC + 100_000_000),
            "position  #12  gps  52.0000100 4.0000200  e 1.36 n 1.11 m  σ 0.80 m  \
             heading 45.0° ±2.0°  planes 3  age 0.1 s"
        );
        let reckoning = Position {
            cov_en_m2: [0.25, 0.0, 2.25],
            source: position_source::DEAD_RECKONING,
            ..fused()
        };
        assert_eq!(
            render_position_human(&reckoning, 5 * SEC),
            "position  #12  dead_reckoning  52.0000100 4.0000200  e 1.36 n 1.11 m  σ 1.50 m  \
             heading 45.0° ±2.0°  planes 3  age 0.0 s"
        );
    }

    #[test]
    fn position_text_says_when_it_may_not_be_steered_by() {
        assert_eq!(
            render_position_human(&Position::default(), 0),
            "position  #0  none  UNUSABLE  - -  e - n - m  σ - m  heading -° ±-°  planes 0  age -"
        );
        let lost = Position {
            source: position_source::NONE,
            usable: 0,
            cov_en_m2: [0.5, f64::NAN, 0.5],
            ..fused()
        };
        assert_eq!(
            render_position_human(&lost, 5 * SEC + 100_000_000),
            "position  #12  none  UNUSABLE  52.0000100 4.0000200  e 1.36 n 1.11 m  σ - m  \
             heading 45.0° ±2.0°  planes 3  age 0.1 s"
        );
        let odd = Position {
            source: 99,
            ..fused()
        };
        assert!(render_position_human(&odd, 0).starts_with("position  #12  unknown  52."));
    }

    #[test]
    fn position_renders_as_its_json_too() {
        let p = fused();
        assert_eq!(p.render(Format::Json, 0), json::position(&p));
        assert_eq!(p.render(Format::Human, 0), render_position_human(&p, 0));
    }

    #[test]
    fn route_table_marks_the_active_waypoint_and_escapes_names() {
        let mut w = RouteWaypoint {
            lat_deg: 1.0,
            lon_deg: 2.0,
            index: 0,
            ..RouteWaypoint::default()
        };
        set_fixed_str(&mut w.name, "x\ty");
        assert_eq!(
            render_route_table(&[w], 0),
            "  INDEX  NAME        LAT        LON  RADIUS  REACHED\n\
             *     0  x\\ty  1.0000000  2.0000000     - m  no\n"
        );
        assert_eq!(
            render_route_table(&[], -1),
            "  INDEX  NAME  LAT  LON  RADIUS  REACHED\n"
        );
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
    fn view_text_shows_the_pose_or_the_refusal() {
        assert_eq!(
            render_view_human(&view_scene(), 5 * SEC + 100_000_000),
            "view  #12  cam 1 sees cam 0  at (412.3, -98.1, 35.0) mm ±8.2  turned 14.21°  \
             5 of 6 spots  prior mounts  age 0.1 s"
        );
        let refused = ViewObservation {
            header: Header::new(13, 5 * SEC, UTC_UNKNOWN),
            camera_id: 1,
            subject_camera_id: 0,
            refusal_reason: view_refusal::NO_MATCH,
            spots_seen: 4,
            ..ViewObservation::default()
        };
        assert_eq!(
            render_view_human(&refused, 5 * SEC + 100_000_000),
            "view  #13  cam 1 sees cam 0  REFUSED (no_match)  4 seen  age 0.1 s"
        );
        let still = ViewObservation {
            rotation_xyzw: [0.0, 0.0, 0.0, 1.0 + 1e-12],
            covariance: [f64::NAN; 36],
            spots_used: 1,
            spots_seen: 1,
            prior: 77,
            ..view_scene()
        };
        assert_eq!(
            render_view_human(&still, 0),
            "view  #12  cam 1 sees cam 0  at (412.3, -98.1, 35.0) mm ±-  turned 0.00°  \
             1 of 1 spot  prior unknown  age 0.0 s"
        );
        assert_eq!(
            render_view_human(&ViewObservation::default(), 0),
            "view  #0  cam 0 sees cam 0  REFUSED (none)  0 seen  age -"
        );
    }

    #[test]
    fn view_renders_as_its_json_too() {
        let v = view_scene();
        assert_eq!(v.render(Format::Json, 0), json::view(&v));
        assert_eq!(v.render(Format::Human, 0), render_view_human(&v, 0));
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
    fn device_table() {
        assert_eq!(
            render_devices_table(&two_devices()),
            "NAME         KIND   STATE      PATH                             BYTES  GOOD  CKSUM  MALFORMED  IGNORED  RECONNECTS  DROPPED  LATENCY  LAST-ERROR\n\
             gps          gps    receiving  /dev/ttyUSB0                    123456  2000      3          1      250           0        -  set/1ms  -\n\
             sonar-front  sonar  absent     /dev/serial/by-id/usb-MaxBotix       0     0      0          0        0          12        -  -        open /dev/serial/by-id/usb-MaxBotix: No such file or directory\n"
        );
    }

    #[test]
    fn device_table_shows_a_cameras_dropped_frames() {
        let mut status = two_devices();
        status.devices[2] = DeviceEntry {
            frames_dropped: 17,
            ..entry(
                "front",
                device_kind::CAMERA,
                device_state::RECEIVING,
                "/dev/video0",
                "",
            )
        };
        status.count = 3;
        let table = render_devices_table(&status);
        let camera = table.lines().nth(3).unwrap();
        let cells: Vec<&str> = camera.split_whitespace().collect();
        assert_eq!(cells[0], "front");
        assert_eq!(cells[10], "17", "{camera}");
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
