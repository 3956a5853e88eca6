//! The shipped fusion scenarios, run whole in lockstep (`--max`) on the release binaries: the
//! simulator, the real daemon and the bus, with fixed seeds, and their summaries asserted.
//! `flyover.toml` (a deck on piers, GPS lost beneath it, two cameras) on two seeds, the same
//! run with both cameras dark (dead reckoning alone), and `tunnel.toml`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::Value;
use umbra_tests::{release_sim_run, sim_expectation, Scratch};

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
    let scenario = std::fs::read_to_string(shipped("flyover.toml")).unwrap();
    let rigs = shipped("../rigs");
    // It stops under the deck well before 260 s: the rest would be waiting.
    let dark = format!(
        "{}\n[[fault]]\nkind = \"camera_dark\"\ndevice = \"up\"\nat_s = 0.5\nduration_s = 259.0\n\n\
         [[fault]]\nkind = \"camera_dark\"\ndevice = \"left\"\nat_s = 0.5\nduration_s = 259.0\n",
        scenario
            .replace("\"../rigs/", &format!("\"{}/", rigs.display()))
            .replace("duration_s = 500.0", "duration_s = 260.0")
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
