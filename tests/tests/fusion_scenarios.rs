//! The shipped fusion scenarios, run whole in lockstep (`--max`) on the release binaries: the
//! simulator, the real daemon and the bus, with fixed seeds, and their summaries asserted.
//! `flyover.toml` (a deck on piers, GPS lost beneath it, two cameras) on two seeds, the same
//! run with both cameras dark (dead reckoning alone), the same deck turning the compass 10°
//! with a gyro on `imu` and without, `tunnel.toml`, `open_field.toml`, `oblique.toml` and
//! `canyon.toml`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::Value;
use umbra_tests::{release_sim_run, scenario_text_anywhere, sim_expectation, Scratch};

/// Longest a run may take in wall time (it takes 10 to 30 s on this kind of machine).
const RUN_LIMIT: Duration = Duration::from_secs(300);

fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config/scenarios")
        .join(name)
}

/// Runs `scenario` with `--max --seed seed`: its exit code and summary.
fn run(scratch: &Scratch, scenario: &Path, seed: u64) -> (Option<i32>, Value) {
    let summary = scratch.dir.join(format!("summary-{seed}.json"));
    let seed = seed.to_string();
    release_sim_run(scratch, scenario, &["--seed", &seed], &summary, RUN_LIMIT)
}

fn zone_p95(summary: &Value, zone: &str) -> f64 {
    summary["zones"]
        .as_array()
        .unwrap()
        .iter()
        .find(|z| z["name"] == zone)
        .and_then(|z| z["p95_error_m"].as_f64())
        .unwrap_or_else(|| panic!("no error figure for zone {zone}: {summary}"))
}

/// The source each of the summary's transitions went to, in order.
fn sources_to(summary: &Value) -> Vec<&str> {
    summary["transitions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["to"].as_str().unwrap())
        .collect()
}

#[test]
fn under_the_flyover_the_position_holds_on_two_seeds() {
    for seed in [4, 5] {
        let scratch = Scratch::new(&format!("fly-{seed}"));
        let (code, s) = run(&scratch, &shipped("flyover.toml"), seed);
        assert_eq!(code, Some(0), "seed {seed}: {s}");
        for e in s["expectations"].as_array().unwrap() {
            assert_eq!(e["holds"], true, "seed {seed}: {e}");
        }
        // The figures behind the expectations, asserted as numbers.
        let under = zone_p95(&s, "under the deck");
        assert!(under <= 0.5, "seed {seed}: {under}");
        let jump = sim_expectation(&s, "max_switch_jump_m")["value"]
            .as_f64()
            .unwrap();
        assert!(jump <= 0.2, "seed {seed}: {jump}");
        let latency = sim_expectation(&s, "max_switch_latency_s")["value"]
            .as_f64()
            .unwrap();
        assert!(latency <= 1.1, "seed {seed}: {latency}");
        // GPS is lost under the deck: laser-visual takes over, and GPS comes back after it.
        let sources: Vec<(&str, &str)> = s["transitions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| (t["from"].as_str().unwrap(), t["to"].as_str().unwrap()))
            .collect();
        // The deck's underside alone holds no horizontal direction: under it the position is
        // dead reckoned, and laser-visual while a pier's face or a cap's is in view.
        assert_eq!(sources[1], ("gps", "dead_reckoning"), "{sources:?}");
        assert!(
            sources.contains(&("dead_reckoning", "laser_visual")),
            "{sources:?}"
        );
        assert_eq!(sources.last().map(|t| t.1), Some("gps"), "{sources:?}");
        assert!(s["position_error_m"]["laser_visual"]["samples"].as_u64() > Some(500));
        // No sample steps, whatever the source.
        let step = s["max_step_m"].as_f64().unwrap();
        assert!(step <= 0.2, "seed {seed}: {step}");
        assert_eq!(s["waypoints_reached"], 3);
    }
}

#[test]
fn without_its_cameras_the_robot_is_dead_reckoned_into_none_under_the_deck() {
    let scratch = Scratch::new("fly-dark");
    let scenario = scenario_text_anywhere(&shipped("flyover.toml"));
    // It stops under the deck well before 260 s: the rest would be waiting.
    let dark = format!(
        "{}\n[[fault]]\nkind = \"camera_dark\"\ndevice = \"up\"\nat_s = 0.5\nduration_s = 259.0\n\n\
         [[fault]]\nkind = \"camera_dark\"\ndevice = \"left\"\nat_s = 0.5\nduration_s = 259.0\n",
        scenario.replace("duration_s = 500.0", "duration_s = 260.0")
    );
    let path = scratch.write("flyover-dark.toml", &dark);
    let (code, without) = run(&scratch, &path, 4);
    let (_, with) = run(&scratch, &shipped("flyover.toml"), 4);
    // Without planes: dead reckoning from the deck's edge, `none` once its 60 s are up, and
    // guidance stops the robot under the deck; no waypoint reached.
    assert_eq!(code, Some(1), "{without}");
    assert_eq!(without["position_error_m"]["laser_visual"]["samples"], 0);
    assert_eq!(
        sources_to(&without),
        ["gps", "dead_reckoning", "none"],
        "{without}"
    );
    assert_eq!(without["waypoints_reached"], 0);
    // With them the deck is crossed, and the position under it is at least 5 times better
    // than the dead reckoning's, which carries the receiver's error at the deck's edge and
    // the compass the deck's steel turns.
    assert_eq!(with["waypoints_reached"], 3);
    let (a, b) = (
        zone_p95(&without, "under the deck"),
        zone_p95(&with, "under the deck"),
    );
    assert!(
        a >= 5.0 * b,
        "dead reckoning {a} m against laser-visual {b} m"
    );
}

#[test]
fn through_the_tunnel_the_walls_hold_it_across_and_the_wheels_along() {
    let scratch = Scratch::new("tunnel");
    let (code, s) = run(&scratch, &shipped("tunnel.toml"), 7);
    assert_eq!(code, Some(0), "{s}");
    assert!(zone_p95(&s, "tunnel") <= 2.5, "{s}");
    let jump = sim_expectation(&s, "max_switch_jump_m")["value"]
        .as_f64()
        .unwrap();
    assert!(jump <= 0.2, "{jump}");
    assert_eq!(s["route_done"], true);
}

#[test]
fn after_an_outage_in_an_open_field_refused_fixes_move_the_robot_on_instead_of_a_deadlock() {
    let scratch = Scratch::new("open-field");
    let (code, s) = run(&scratch, &shipped("open_field.toml"), 21);
    assert_eq!(code, Some(0), "{s}");
    // Dead reckoning through the outage, lost when its 60 s are up, then the fixes the gate
    // refuses for their HDOP taken with their stated error, and GPS once the sky opens.
    assert_eq!(
        sources_to(&s),
        ["gps", "dead_reckoning", "none", "gps_degraded", "gps"],
        "{s}"
    );
    assert_eq!(s["route_done"], true);
    assert!(s["position_error_m"]["gps_degraded"]["samples"].as_u64() > Some(1000));
    let inside = s["ellipse_95"]["gps_degraded"]["inside"].as_f64().unwrap();
    assert!(inside >= 0.85, "{inside}");
    let step = s["max_step_m"].as_f64().unwrap();
    assert!(step <= 0.2, "{step}");
}

/// The flyover with its compass turned `deviation_deg` at full depth under the deck and, with
/// `gyro`, an IMU on `imu` at 50 Hz; run on `seed` in its own scratch.
fn flyover_with(name: &str, deviation_deg: f64, gyro: bool, seed: u64) -> (Option<i32>, Value) {
    let scratch = Scratch::new(name);
    let scenario = scenario_text_anywhere(&shipped("flyover.toml"));
    let start = "start = { east_m = 0.0, north_m = 0.0, heading_deg = 0.0 }\n";
    assert!(scenario.contains(start) && scenario.contains("compass_deviation_deg = 2.0\n"));
    let mut text = scenario.replace(
        "compass_deviation_deg = 2.0\n",
        &format!("compass_deviation_deg = {deviation_deg:.1}\n"),
    );
    if gyro {
        text = text.replace(start, &format!("{start}imu = {{ rate_hz = 50.0 }}\n"));
    }
    let path = scratch.write("flyover.toml", &text);
    run(&scratch, &path, seed)
}

#[test]
fn a_gyro_carries_the_heading_under_a_deck_that_turns_the_compass_ten_degrees() {
    let (code, straight) = flyover_with("gyro-0", 0.0, true, 4);
    assert_eq!(code, Some(0), "{straight}");
    let (code, bent) = flyover_with("gyro-10", 10.0, true, 4);
    // The compass refused while it departs, the gyro holds the heading: every expectation
    // holds and the deck's p95 is within 1.2 times the one under a compass the deck leaves be.
    assert_eq!(code, Some(0), "{bent}");
    let (a, b) = (
        zone_p95(&straight, "under the deck"),
        zone_p95(&bent, "under the deck"),
    );
    assert!(
        b <= 0.5 && b <= 1.2 * a,
        "10 degrees {b} m against 0 degrees {a} m"
    );
    assert_eq!(bent["waypoints_reached"], 3);
    // Without the gyro the wheels alone carry the heading past the refused compass.
    let (_, wheels) = flyover_with("wheels-10", 10.0, false, 4);
    let c = zone_p95(&wheels, "under the deck");
    assert!(c >= 3.0 * b, "wheels alone {c} m against the gyro's {b} m");
}

/// The error of the first position after the first change from `gps`: what the robot enters
/// the shadow with.
fn entry_error(summary: &Value) -> f64 {
    summary["transitions"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["from"] == "gps")
        .and_then(|t| t["error_m"].as_f64())
        .unwrap_or_else(|| panic!("no change from gps: {summary}"))
}

#[test]
fn under_a_viaduct_crossed_obliquely_its_late_faces_hold_what_the_robot_entered_with() {
    let scratch = Scratch::new("oblique");
    let (code, s) = run(&scratch, &shipped("oblique.toml"), 3);
    assert_eq!(code, Some(0), "{s}");
    // Dead reckoning into the shadow, laser-visual once the blades come into view, GPS after.
    let to = sources_to(&s);
    assert_eq!(to[..2], ["gps", "dead_reckoning"], "{s}");
    assert!(to.contains(&"laser_visual"), "{s}");
    assert_eq!(to.last(), Some(&"gps"), "{s}");
    // Faces seen obliquely, one direction at a time: no worse than the error at the edge
    // plus 0.3 m, and no step.
    let (p95, entry) = (zone_p95(&s, "under the viaduct"), entry_error(&s));
    assert!(p95 <= entry + 0.3, "p95 {p95} m, entered with {entry} m");
    assert!(s["max_step_m"].as_f64().unwrap() <= 0.2, "{s}");
    assert_eq!(s["route_done"], true);
}

#[test]
fn in_a_street_canyon_the_walls_carry_the_bend_and_the_robot_gets_round_the_skip() {
    let scratch = Scratch::new("canyon");
    let (code, s) = run(&scratch, &shipped("canyon.toml"), 2);
    assert_eq!(code, Some(0), "{s}");
    // The over-confident fix passes the gate in the canyon; the walls take over around the
    // bend, where it is lost, and the receiver back after it.
    let to = sources_to(&s);
    assert_eq!(to[..2], ["gps", "laser_visual"], "{s}");
    assert_eq!(to.last(), Some(&"gps"), "{s}");
    let (p95, entry) = (zone_p95(&s, "around the bend"), entry_error(&s));
    assert!(p95 <= entry + 0.3, "p95 {p95} m, entered with {entry} m");
    // Round the skip on the sonars, without GPS.
    assert_eq!(s["collisions"], 0);
    assert!(s["min_clearance_m"].as_f64().unwrap() > 0.3, "{s}");
    assert!(s["max_step_m"].as_f64().unwrap() <= 0.2, "{s}");
    assert_eq!(s["waypoints_reached"], 2);
}
