//! Navigation end to end: the real `umbrad` reading a GPS (with a compass) and a sonar from
//! ptys, navigating a route from its configuration or loaded at runtime with `umbractl route
//! load`, and a real subscriber in another process (`umbractl watch guidance --format json`).
//!
//! Expected bearings and distances are GeographicLib's (`Geodesic.WGS84.Inverse`, Python
//! geographiclib 2.1), not umbra's own geodesy.

use std::path::{Path, PathBuf};
use std::thread::sleep;
use std::time::{Duration, Instant};

use serde_json::Value;
use umbra_tests::{json, nmea, run_ctl, start_ctl, start_daemon, Proc, Pty, Scratch};

const WAIT: Duration = Duration::from_secs(15);

/// The robot: 48.1173 N, 11.516666... E (48°07.0380', 11°31.0000').
const ROBOT: (&str, &str) = ("4807.0380", "01131.0000");
/// GeographicLib from the robot to the first waypoint, "Gate" (48.1180 N, 11.5180 E): s12, m,
/// and azi1, degrees.
const GATE_DISTANCE_M: f64 = 126.149_092_742_074_17;
const GATE_BEARING_DEG: f64 = 51.901_632_415_313_58;

/// One receiver epoch at second `n` at the robot's position, with a compass: HDG sensor
/// heading 300.0, deviation 2.0 W, variation 3.0 E, so true heading 300 - 2 + 3 = 301.
fn epoch(n: u32) -> String {
    let secs = 12 * 3600 + n;
    let time = format!("{:02}{:02}{:02}.00", secs / 3600, secs / 60 % 60, secs % 60);
    let (lat, lon) = ROBOT;
    let gga = nmea(&format!(
        "GPGGA,{time},{lat},N,{lon},E,1,09,0.9,545.4,M,46.9,M,,"
    ));
    let gsa = nmea("GPGSA,A,3,04,05,09,12,24,25,29,31,02,,,,1.8,0.9,1.1");
    let rmc = nmea(&format!("GPRMC,{time},A,{lat},N,{lon},E,0.0,,050326,,"));
    let hdg = nmea("HCHDG,300.0,2.0,W,3.0,E");
    format!("{gga}{gsa}{rmc}{hdg}")
}

fn link_to(link: &Path, pty: &Pty) {
    let _ = std::fs::remove_file(link);
    std::os::unix::fs::symlink(&pty.path, link).expect("symlink to the pty");
}

/// A GPS on a pty behind `<scratch>/gps`, quick to settle and to go stale, and `extra`
/// configuration.
fn config(scratch: &Scratch, gps: &Pty, extra: &str) -> PathBuf {
    let link = scratch.dir.join("gps");
    link_to(&link, gps);
    scratch.write(
        "umbrad.toml",
        &format!(
            "{}\n[gps]\ndevice = \"{}\"\nreconnect_min_s = 0.05\nreconnect_max_s = 0.2\n\n\
             [gps.gate]\nsettle_s = 0.3\nstale_timeout_s = 0.8\n{extra}",
            scratch.bus_toml(),
            link.display()
        ),
    )
}

/// The route of the first test: the gate, then a second waypoint.
const ROUTE: &str = "\n[[route.waypoint]]\nname = \"Gate\"\nlat = 48.1180\nlon = 11.5180\n\
                     radius_m = 3.0\n\n[[route.waypoint]]\nname = \"Yard\"\nlat = 48.1190\n\
                     lon = 11.5180\n";

/// One free-running LV-MaxSonar facing forward, on a pty behind `<scratch>/sonar`.
fn sonar_toml(scratch: &Scratch, sonar: &Pty) -> String {
    let link = scratch.dir.join("sonar");
    link_to(&link, sonar);
    format!(
        "\n[sonar]\nsequencing = \"free_running\"\ncycle_ms = 100\nreconnect_min_s = 0.05\n\
         reconnect_max_s = 0.2\nfootprint = {{ length_m = 0.6, width_m = 0.4 }}\n\
         obstacle = {{ median_len = 1 }}\n\n[[sonar.sensors]]\nid = 0\n\
         name = \"front\"\nmodel = \"lv_maxsonar_ez\"\nport = \"{}\"\n\
         mount = {{ x_m = 0.3, y_m = 0.0, yaw_deg = 0.0, beam_width_deg = 30.0 }}\n",
        link.display()
    )
}

/// Feeds the GPS an epoch and the sonar a few readings of `inches` every 100 ms until `done`
/// accepts a guidance sample from `watch`, which it returns.
fn feed_until(
    gps: &mut Pty,
    sonar: &mut Pty,
    inches: u32,
    n: &mut u32,
    watch: &mut Proc,
    what: &str,
    done: impl Fn(&Value) -> bool,
) -> Value {
    let until = Instant::now() + WAIT;
    while Instant::now() < until {
        gps.send(epoch(*n).as_bytes());
        *n += 1;
        for _ in 0..2 {
            sonar.send(format!("R{inches:03}\r").as_bytes());
            sleep(Duration::from_millis(50));
        }
        while let Some(line) = watch.next_line(Duration::from_millis(1)) {
            let v = json(&line);
            if v["topic"] == "guidance" && done(&v) {
                return v;
            }
        }
    }
    panic!("no guidance sample with {what} within {WAIT:?}");
}

fn close(v: &Value, want: f64, tol: f64) -> bool {
    v.as_f64().is_some_and(|x| (x - want).abs() <= tol)
}

#[test]
fn a_configured_route_gives_the_command_bearing_and_distance_and_stops_when_stale() {
    let scratch = Scratch::new("nav-route");
    let (mut gps, mut sonar) = (Pty::open(), Pty::open());
    let extra = format!("{ROUTE}{}", sonar_toml(&scratch, &sonar));
    let cfg = config(&scratch, &gps, &extra);
    let _daemon = start_daemon(&cfg);
    let mut watch = start_ctl(&cfg, &["watch", "guidance", "--format", "json"]);
    let first = json(&watch.wait_for(WAIT, "the first guidance sample", |l| {
        json(l)["topic"] == "guidance"
    }));
    // Before any fix: stopped, and saying why.
    assert_eq!(first["command"], "stop", "{first}");
    assert!(
        first["reason"] == "no_position" || first["reason"] == "sonar_blind",
        "{first}"
    );

    let mut n = 0;
    let g = feed_until(
        &mut gps,
        &mut sonar,
        200,
        &mut n,
        &mut watch,
        "a turn",
        |v| v["reason"] == "none",
    );
    let fields: Vec<&str> = g.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(
        fields,
        [
            "topic",
            "seq",
            "mono_ns",
            "command",
            "turn_rate_dps",
            "speed_mps",
            "heading_error_deg",
            "heading_deg",
            "heading_source",
            "bearing_deg",
            "distance_m",
            "cross_track_m",
            "waypoint_index",
            "waypoint_count",
            "waypoint_name",
            "reason"
        ]
    );
    // Heading 301 true (the compass, through the fused position), the gate at 51.9: the
    // short way is right, by 110.9 degrees.
    assert_eq!(g["command"], "right", "{g}");
    assert!(close(&g["bearing_deg"], GATE_BEARING_DEG, 0.01), "{g}");
    assert!(close(&g["distance_m"], GATE_DISTANCE_M, 0.05), "{g}");
    assert!(close(&g["heading_deg"], 301.0, 0.5), "{g}");
    assert_eq!(g["heading_source"], "fused");
    assert!(
        close(
            &g["heading_error_deg"],
            GATE_BEARING_DEG - 301.0 + 360.0,
            0.5
        ),
        "{g}"
    );
    assert!(close(&g["turn_rate_dps"], 45.0, 1e-9), "limited: {g}");
    assert!(
        close(&g["speed_mps"], 0.0, 1e-9),
        "over 90 degrees off: turn on the spot"
    );
    assert!(close(&g["cross_track_m"], 0.0, 1e-6), "{g}");
    assert_eq!(g["waypoint_index"], 0);
    assert_eq!(g["waypoint_count"], 2);
    assert_eq!(g["waypoint_name"], "Gate");

    // Something 10 inches ahead (0.25 m, under the 0.35 m stop distance): stop.
    let g = feed_until(
        &mut gps,
        &mut sonar,
        10,
        &mut n,
        &mut watch,
        "an obstacle stop",
        |v| v["command"] == "stop",
    );
    assert_eq!(g["reason"], "obstacle_stop", "{g}");
    assert!(close(&g["speed_mps"], 0.0, 0.0));

    // The receiver falls silent (the sonar goes on): dead reckoning on the motion model
    // alone (no wheels here) soon knows too little, and guidance stops for no position.
    let until = Instant::now() + WAIT;
    let stale = loop {
        assert!(Instant::now() < until, "no no_position stop");
        sonar.send(b"R200\r");
        sleep(Duration::from_millis(50));
        if let Some(line) = watch.next_line(Duration::from_millis(1)) {
            let v = json(&line);
            if v["topic"] == "guidance" && v["reason"] == "no_position" {
                break v;
            }
        }
    };
    assert_eq!(stale["command"], "stop");
    assert!(close(&stale["speed_mps"], 0.0, 0.0));
    assert!(
        stale["bearing_deg"].is_null(),
        "no position, no bearing: {stale}"
    );
    let (code, out, _) = run_ctl(&cfg, &["status"]);
    assert_eq!(code, Some(0));
    assert!(out.contains("guidance"), "{out}");
}

const GOOD_GPX: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<gpx version="1.1" creator="Garmin BaseCamp" xmlns="http://www.topografix.com/GPX/1/1">
  <rte>
    <name>Bridge survey</name>
    <rtept lat="48.118000" lon="11.518000"><name>Gate</name></rtept>
    <rtept lat="48.119000" lon="11.518000"><name>Pier 1</name></rtept>
    <rtept lat="48.119500" lon="11.517000"><name>Pier 2</name></rtept>
  </rte>
</gpx>
"#;

/// Line 5 has a latitude out of range.
const BAD_GPX: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<gpx version="1.1" creator="test" xmlns="http://www.topografix.com/GPX/1/1">
  <rte>
    <rtept lat="48.118000" lon="11.518000"><name>Gate</name></rtept>
    <rtept lat="98.119000" lon="11.518000"><name>Pier 1</name></rtept>
  </rte>
</gpx>
"#;

#[test]
fn routes_load_at_runtime_whole_or_not_at_all() {
    let scratch = Scratch::new("nav-load");
    let (mut gps, mut sonar) = (Pty::open(), Pty::open());
    let extra = format!("\n[guidance]\n{}", sonar_toml(&scratch, &sonar));
    let cfg = config(&scratch, &gps, &extra);
    let _daemon = start_daemon(&cfg);
    let mut watch = start_ctl(&cfg, &["watch", "guidance", "--format", "json"]);
    watch.wait_for(WAIT, "no route yet", |l| json(l)["command"] == "no_route");

    let good = scratch.write("survey.gpx", GOOD_GPX);
    let (code, out, err) = run_ctl(&cfg, &["route", "load", good.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{out}{err}");
    assert!(out.contains("3 waypoints"), "{out}");
    let mut n = 0;
    let g = feed_until(
        &mut gps,
        &mut sonar,
        200,
        &mut n,
        &mut watch,
        "the route",
        |v| v["waypoint_count"] == 3 && v["reason"] == "none",
    );
    assert_eq!(g["waypoint_name"], "Gate");
    assert!(close(&g["bearing_deg"], GATE_BEARING_DEG, 1e-6), "{g}");

    // A bad file: 65, FILE:LINE: message, and the previous route still active.
    let bad = scratch.write("bad.gpx", BAD_GPX);
    let (code, _, err) = run_ctl(&cfg, &["route", "load", bad.to_str().unwrap()]);
    assert_eq!(code, Some(65), "{err}");
    let located = format!("{}:5: ", bad.display());
    assert!(err.contains(&located), "{err}");
    assert!(err.contains("latitude"), "{err}");
    let empty = scratch.write("empty.gpx", "<gpx version=\"1.1\"></gpx>\n");
    let (code, _, err) = run_ctl(&cfg, &["route", "load", empty.to_str().unwrap()]);
    assert_eq!(code, Some(65), "{err}");
    assert!(err.contains(&format!("{}:1: ", empty.display())), "{err}");

    let (code, out, err) = run_ctl(&cfg, &["route", "show", "--format", "json"]);
    assert_eq!(code, Some(0), "{err}");
    let rows: Vec<Value> = out.lines().map(json).collect();
    assert_eq!(rows.len(), 3, "{out}");
    let keys: Vec<&str> = rows[1]
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    assert_eq!(keys, ["index", "name", "lat", "lon", "radius_m", "reached"]);
    assert_eq!(rows[1]["index"], 1);
    assert_eq!(rows[1]["name"], "Pier 1");
    assert!(close(&rows[1]["lat"], 48.119, 1e-12) && close(&rows[1]["lon"], 11.518, 1e-12));
    assert!(
        close(&rows[1]["radius_m"], 2.0, 0.0),
        "the default radius: {out}"
    );
    assert_eq!(rows[0]["reached"], false);

    // Skip the gate: the next waypoint is Pier 1; pause, resume, clear.
    watch.mark();
    let (code, _, err) = run_ctl(&cfg, &["route", "skip"]);
    assert_eq!(code, Some(0), "{err}");
    watch.wait_for(WAIT, "Pier 1 active", |l| {
        json(l)["waypoint_name"] == "Pier 1"
    });
    watch.mark();
    let (code, _, err) = run_ctl(&cfg, &["pause"]);
    assert_eq!(code, Some(0), "{err}");
    let p = json(&watch.wait_for(WAIT, "paused", |l| json(l)["command"] == "paused"));
    assert_eq!(
        (p["reason"].as_str(), p["speed_mps"].as_f64()),
        (Some("paused"), Some(0.0))
    );
    let (code, _, err) = run_ctl(&cfg, &["resume"]);
    assert_eq!(code, Some(0), "{err}");
    feed_until(
        &mut gps,
        &mut sonar,
        200,
        &mut n,
        &mut watch,
        "resumed",
        |v| v["command"] != "paused" && v["waypoint_name"] == "Pier 1",
    );
    let (code, out, _) = run_ctl(&cfg, &["route", "show", "--format", "json"]);
    assert_eq!(code, Some(0));
    assert_eq!(json(out.lines().next().unwrap())["reached"], true, "{out}");
    watch.mark();
    let (code, _, err) = run_ctl(&cfg, &["route", "clear"]);
    assert_eq!(code, Some(0), "{err}");
    watch.wait_for(WAIT, "no route after clear", |l| {
        json(l)["command"] == "no_route"
    });
}

#[test]
fn a_daemon_without_navigation_refuses_route_requests_with_69() {
    let scratch = Scratch::new("nav-off");
    let gps = Pty::open();
    let cfg = config(&scratch, &gps, "");
    let _daemon = start_daemon(&cfg);
    let good = scratch.write("survey.gpx", GOOD_GPX);
    let (code, _, err) = run_ctl(&cfg, &["route", "load", good.to_str().unwrap()]);
    assert_eq!(code, Some(69), "{err}");
    assert!(err.contains("navigation is switched off"), "{err}");
    let (code, _, _) = run_ctl(&cfg, &["pause"]);
    assert_eq!(code, Some(69));
}
