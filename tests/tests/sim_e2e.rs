//! The simulator end to end: the real `umbra-sim` running the real `umbrad` on its ptys, in a
//! bus domain of the test's own, with a real subscriber in the test process watching the
//! daemon's topics while the simulated robot drives: one run in real time, the others at
//! four times real time (`--speed 4`, the daemon's clock running as fast).
//!
//! The scenarios are short (tens of metres) so that a run takes well under a minute of wall
//! time; the shipped scenarios in `config/scenarios/` are checked to parse by the simulator's
//! own tests. The camera test uses the half-resolution rig of the daemon's laser test data, so
//! that a debug build renders its frames in time.

use std::path::Path;
use std::time::{Duration, Instant};

use serde_json::Value;
use umbra_msg::{
    device_kind, device_state, fixed_str, guidance_command as cmd, guidance_reason as why,
    plane_refusal, position_source, Client, DeviceStatus, Guidance, ObstacleState,
    PlaneObservation, Position, SimTruth,
};
use umbra_tests::{binary, sim_expectation, sim_summary, Proc, Scratch};

/// The longest a run may take, wall time.
const RUN_LIMIT: Duration = Duration::from_secs(120);

/// The runs at four times real time take turns: side by side on a 2-core machine they starve
/// each other's loops, and what they measure (the least clearance of the obstacle run, the
/// unplug run's times) follows the loop's timing.
static FAST_RUNS: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// This test's turn among the fast runs (a run that failed does not take the others' turns).
fn fast_run_turn() -> std::sync::MutexGuard<'static, ()> {
    FAST_RUNS.lock().unwrap_or_else(|e| e.into_inner())
}

/// Common to every test scenario: a datum, a robot with three front sonars, a quick gate.
const BASE: &str = r#"
[datum]
lat = 47.3980
lon = 8.5460
alt_m = 410.0

[robot]
start = { east_m = 0.0, north_m = 0.0, heading_deg = 0.0 }

[[sonar]]
name = "left"
model = "lv_maxsonar_ez"
mount = { x_m = 0.33, y_m = 0.15, z_m = 0.3, yaw_deg = 30.0 }

[[sonar]]
name = "front"
model = "lv_maxsonar_ez"
mount = { x_m = 0.35, y_m = 0.0, z_m = 0.3, yaw_deg = 0.0 }

[[sonar]]
name = "right"
model = "lv_maxsonar_ez"
mount = { x_m = 0.33, y_m = -0.15, z_m = 0.3, yaw_deg = -30.0 }

[daemon.gps.gate]
settle_s = 1.0

[daemon.guidance]
cruise_speed_mps = 1.5
"#;

/// Starts `umbra-sim run` on `scenario` (text) in `scratch`'s domain, with the summary, plot
/// and GPX written there.
fn start_sim(scratch: &Scratch, name: &str, scenario: &str, extra: &[&str]) -> Proc {
    let path = scratch.write(&format!("{name}.toml"), scenario);
    let dir = &scratch.dir;
    let daemon = binary("umbrad");
    let root = dir.join("iox");
    let summary = dir.join("summary.json");
    let plot = dir.join("run.svg");
    let gpx = dir.join("run.gpx");
    let mut args: Vec<String> = vec![
        "run".into(),
        path.display().to_string(),
        "--daemon".into(),
        daemon.display().to_string(),
        "--domain".into(),
        scratch.domain.clone(),
        "--bus-root".into(),
        root.display().to_string(),
        "--summary-json".into(),
        summary.display().to_string(),
        "--plot".into(),
        plot.display().to_string(),
        "--gpx".into(),
        gpx.display().to_string(),
        "--quiet".into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    Proc::spawn(&binary("umbra-sim"), &args, true)
}

/// Waits for the run to end: its exit code and its summary.
fn finish(scratch: &Scratch, sim: &mut Proc) -> (Option<i32>, Value) {
    sim_summary(sim, &scratch.dir.join("summary.json"), RUN_LIMIT)
}

#[test]
fn a_short_route_is_driven_to_its_end_with_every_output_written() {
    let scratch = Scratch::new("sim-route");
    let scenario = format!(
        "description = \"two legs\"\nduration_s = 90.0\nseed = 4\n{BASE}\n\
         [[route.waypoint]]\nname = \"north\"\neast_m = 0.0\nnorth_m = 20.0\n\n\
         [[route.waypoint]]\nname = \"east\"\neast_m = 15.0\nnorth_m = 20.0\n\n\
         [expect]\nwaypoints_reached = \"all\"\nroute_done = true\ngps_error_p95_m = 3.0\n"
    );
    let mut sim = start_sim(&scratch, "route", &scenario, &[]);
    // While it runs: the ground truth is on the bus beside the daemon's topics.
    let client = Client::connect(&scratch.bus(), "sim-e2e").unwrap();
    let truth = client
        .subscribe_when_available::<SimTruth>(Duration::from_secs(20))
        .expect("sim_truth");
    let first = truth
        .next(Duration::from_secs(20))
        .unwrap()
        .expect("a truth sample");
    assert!((first.lat_deg - 47.398).abs() < 1e-4 && (first.lon_deg - 8.546).abs() < 1e-4);
    assert!(first.east_m.abs() < 1.0 && first.north_m.abs() < 1.0);

    let (code, summary) = finish(&scratch, &mut sim);
    assert_eq!(code, Some(0), "{summary}");
    let keys: Vec<&str> = summary
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    assert_eq!(
        keys,
        [
            "scenario",
            "seed",
            "sim_time_s",
            "wall_time_s",
            "waypoints_total",
            "waypoints_reached",
            "route_done",
            "min_clearance_m",
            "collisions",
            "position_error_m",
            "zones",
            "transitions",
            "max_step_m",
            "ellipse_95",
            "expectations"
        ]
    );
    assert_eq!(summary["scenario"], "route");
    assert_eq!(summary["seed"], 4);
    assert_eq!(
        (&summary["waypoints_total"], &summary["waypoints_reached"]),
        (&Value::from(2), &Value::from(2))
    );
    assert_eq!(summary["route_done"], true);
    let gps = &summary["position_error_m"]["gps"];
    assert!(gps["samples"].as_u64().unwrap() > 50, "{gps}");
    assert!(gps["p95"].as_f64().unwrap() < 3.0, "{gps}");
    for source in ["laser_visual", "dead_reckoning", "gps_degraded", "none"] {
        assert_eq!(summary["position_error_m"][source]["samples"], 0);
    }
    assert_eq!(sim_expectation(&summary, "route_done")["holds"], true);
    // Two legs of 20 m and 15 m at 1.5 m/s after the gate's 1 s: well under a minute.
    let sim_s = summary["sim_time_s"].as_f64().unwrap();
    assert!((20.0..60.0).contains(&sim_s), "{sim_s}");
    let wall_s = summary["wall_time_s"].as_f64().unwrap();
    assert!(
        sim_s > 20.0 && (wall_s - sim_s).abs() < 2.0,
        "{sim_s} {wall_s}"
    );

    // The driven track as GPX, read back by the daemon's own reader: it ends near the last
    // waypoint (inside its 2 m radius or past its line as the daemon saw it, with the GPS
    // error on top).
    let gpx = std::fs::read(scratch.dir.join("run.gpx")).unwrap();
    let route = umbrad::nav::route::Route::from_gpx(&gpx).expect("the GPX reads back");
    let last = route.waypoints().last().unwrap();
    let frame = umbrad::geo::EnuFrame::new(umbrad::geo::Geodetic {
        lat_deg: 47.398,
        lon_deg: 8.546,
        h_m: 410.0,
    });
    let end = frame.to_enu(&umbrad::geo::Geodetic {
        lat_deg: last.lat_deg,
        lon_deg: last.lon_deg,
        h_m: 410.0,
    });
    assert!(end.e > 9.0 && (end.n - 20.0).abs() < 5.0, "{end:?}");
    let svg = std::fs::read_to_string(scratch.dir.join("run.svg")).unwrap();
    assert!(svg.starts_with("<?xml") || svg.starts_with("<svg"));
    assert!(svg.contains("class=\"truth\"") && svg.contains("class=\"waypoint\""));
}

#[test]
fn the_shipped_300_m_route_is_driven_round_at_eight_times_real_time() {
    let scratch = Scratch::new("sim-plain");
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios/plain.toml");
    let text = std::fs::read_to_string(&shipped).unwrap();
    let mut sim = start_sim(&scratch, "plain", &text, &["--speed", "8"]);
    let (code, summary) = finish(&scratch, &mut sim);
    assert_eq!(code, Some(0), "{summary}");
    assert_eq!(
        (&summary["waypoints_total"], &summary["waypoints_reached"]),
        (&Value::from(4), &Value::from(4))
    );
    assert_eq!(summary["route_done"], true);
    // Four 75 m legs at 1.5 m/s, the turns and the gate's 10 s settling: about 220 s.
    let sim_s = summary["sim_time_s"].as_f64().unwrap();
    assert!((200.0..300.0).contains(&sim_s), "{sim_s}");
    let gps = &summary["position_error_m"]["gps"];
    assert!(gps["p95"].as_f64().unwrap() < 3.0, "{gps}");
    assert_eq!(summary["collisions"], 0);
}

#[test]
fn in_lockstep_the_daemon_follows_the_simulators_clock() {
    let scratch = Scratch::new("sim-max");
    let scenario = format!(
        "duration_s = 60.0\nseed = 9\n{BASE}\n\
         [[route.waypoint]]\nname = \"far\"\neast_m = 10.0\nnorth_m = 20.0\n\n\
         [expect]\nroute_done = true\ngps_error_p95_m = 3.0\n"
    );
    let mut sim = start_sim(&scratch, "lockstep", &scenario, &["--max"]);
    // The daemon's samples are stamped with the simulator's time: the ground truth and the
    // guidance share one clock.
    let client = Client::connect(&scratch.bus(), "sim-e2e").unwrap();
    let truth = client
        .subscribe_when_available::<SimTruth>(Duration::from_secs(20))
        .expect("sim_truth");
    let guidance = client
        .subscribe_when_available::<Guidance>(Duration::from_secs(20))
        .expect("guidance");
    let mut pairs = Vec::new();
    let until = Instant::now() + RUN_LIMIT;
    while Instant::now() < until && sim.child.try_wait().unwrap().is_none() && pairs.len() < 20 {
        if let (Some(t), Some(g)) = (truth.latest().unwrap(), guidance.latest().unwrap()) {
            pairs.push((t, g));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(!pairs.is_empty(), "no samples seen while the run went on");
    for (t, g) in &pairs {
        // Guidance is stamped on the simulator's clock: it is never from the machine's own
        // (far from the simulated time), and never ahead of the latest truth by more than the
        // truth's period (0.1 s) and a step.
        assert!(
            g.header.mono_ns <= t.header.mono_ns + 110_000_000
                && t.header.mono_ns.saturating_sub(g.header.mono_ns) < 2_000_000_000,
            "{g:?} {t:?}"
        );
    }
    let (code, summary) = finish(&scratch, &mut sim);
    assert_eq!(code, Some(0), "{summary}");
    assert_eq!(summary["route_done"], true);
}

#[test]
fn in_lockstep_a_seed_gives_the_same_summary_twice() {
    let scenario = format!(
        "duration_s = 60.0\nseed = 5\n{BASE}\n\
         [[route.waypoint]]\nname = \"a\"\neast_m = 0.0\nnorth_m = 15.0\n\n\
         [[route.waypoint]]\nname = \"b\"\neast_m = 12.0\nnorth_m = 15.0\n\n\
         [[obstacle]]\nname = \"box\"\nkind = \"box\"\ncenter = [0.0, 8.0]\n\
         size = [0.4, 2.0]\nheight_m = 1.0\n"
    );
    let run = |n: u32| {
        let scratch = Scratch::new(&format!("sim-repeat-{n}"));
        let mut sim = start_sim(&scratch, "repeat", &scenario, &["--max"]);
        let (code, mut summary) = finish(&scratch, &mut sim);
        assert_eq!(code, Some(0), "{summary}");
        // Everything but the wall time.
        summary.as_object_mut().unwrap().remove("wall_time_s");
        summary
    };
    let first = run(1);
    assert_eq!(first["route_done"], true);
    assert!(
        first["position_error_m"]["gps"]["samples"]
            .as_u64()
            .unwrap()
            > 50
    );
    assert_eq!(run(2), first);
}

#[test]
fn an_obstacle_on_the_leg_is_gone_round_without_touching_it() {
    let _turn = fast_run_turn();
    let scratch = Scratch::new("sim-obstacle");
    // Sonars on both sides too, so that the fence's end is seen as it goes by, not only
    // ahead: the clearance the daemon keeps is the clearance its sonars see.
    let sides = "[[sonar]]\nname = \"left_side\"\nmodel = \"lv_maxsonar_ez\"\n\
                 mount = { x_m = 0.0, y_m = 0.3, z_m = 0.3, yaw_deg = 90.0 }\n\n\
                 [[sonar]]\nname = \"right_side\"\nmodel = \"lv_maxsonar_ez\"\n\
                 mount = { x_m = 0.0, y_m = -0.3, z_m = 0.3, yaw_deg = -90.0 }\n";
    let scenario = format!(
        "duration_s = 100.0\n{BASE}\n{sides}\n\
         [[route.waypoint]]\nname = \"far\"\neast_m = 0.0\nnorth_m = 26.0\n\n\
         [[obstacle]]\nname = \"fence\"\nkind = \"box\"\ncenter = [0.0, 13.0]\n\
         size = [0.4, 3.0]\nheight_m = 1.2\n\n\
         [expect]\nroute_done = true\nmin_clearance_m = 0.3\nmax_collisions = 0\n"
    );
    let mut sim = start_sim(&scratch, "obstacle", &scenario, &[]);
    let client = Client::connect(&scratch.bus(), "sim-e2e").unwrap();
    let guidance = client
        .subscribe_when_available::<Guidance>(Duration::from_secs(20))
        .expect("guidance");
    let obstacles = client
        .subscribe_when_available::<ObstacleState>(Duration::from_secs(20))
        .expect("obstacles");
    // The sonars see the fence across the leg, and guidance turns away from it.
    let (mut avoided, mut seen) = (false, false);
    let until = Instant::now() + RUN_LIMIT;
    while Instant::now() < until && sim.child.try_wait().unwrap().is_none() {
        while let Some(g) = guidance.try_next().unwrap() {
            avoided |= matches!(g.command, cmd::AVOID_LEFT | cmd::AVOID_RIGHT);
        }
        while let Some(o) = obstacles.try_next().unwrap() {
            seen |= o.nearest_range_m < 3.0;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(seen, "the sonars never saw the fence");
    assert!(avoided, "guidance never avoided the fence");
    let (code, summary) = finish(&scratch, &mut sim);
    assert_eq!(code, Some(0), "{summary}");
    assert_eq!(summary["collisions"], 0);

    assert!(
        summary["min_clearance_m"].as_f64().unwrap() >= 0.3,
        "{summary}"
    );
}

#[test]
fn an_unplugged_receiver_is_dead_reckoned_through_and_a_silent_sonar_stops_the_robot() {
    let _turn = fast_run_turn();
    let scratch = Scratch::new("sim-unplug");
    let scenario = format!(
        "duration_s = 100.0\n{BASE}\n\
         [[route.waypoint]]\nname = \"far\"\neast_m = 0.0\nnorth_m = 30.0\n\n\
         [[fault]]\nkind = \"gps_unplugged\"\nat_s = 8.0\nduration_s = 8.0\n\n\
         [[fault]]\nkind = \"sonar_silent\"\ndevice = \"front\"\nat_s = 22.0\nduration_s = 3.0\n\n\
         [expect]\nroute_done = true\n"
    );
    let mut sim = start_sim(&scratch, "unplug", &scenario, &["--speed", "4"]);
    let client = Client::connect(&scratch.bus(), "sim-e2e").unwrap();
    let devices = client
        .subscribe_when_available::<DeviceStatus>(Duration::from_secs(20))
        .expect("devices");
    let guidance = client
        .subscribe_when_available::<Guidance>(Duration::from_secs(20))
        .expect("guidance");
    let truth = client
        .subscribe_when_available::<SimTruth>(Duration::from_secs(20))
        .expect("sim_truth");
    let positions = client
        .subscribe_when_available::<Position>(Duration::from_secs(20))
        .expect("position");
    let (mut absent_at, mut back_at, mut blind_at) = (None, None, None);
    // The receiver's entry starts `absent` until the port opens: the unplug is the first
    // `absent` after it was receiving.
    let mut received = false;
    let (mut reckoned, mut position_stop) = (0u32, None);
    let mut sim_s = 0.0;
    let until = Instant::now() + RUN_LIMIT;
    while Instant::now() < until && sim.child.try_wait().unwrap().is_none() {
        if let Some(t) = truth.latest().unwrap() {
            sim_s = t.sim_time_s;
        }
        while let Some(d) = devices.try_next().unwrap() {
            let gps = d.entries().iter().find(|e| fixed_str(&e.name) == "gps");
            let Some(gps) = gps else { continue };
            received |= gps.state == device_state::RECEIVING;
            if gps.state == device_state::ABSENT && absent_at.is_none() && received {
                absent_at = Some(sim_s);
            }
            if absent_at.is_some() && gps.state == device_state::RECEIVING && back_at.is_none() {
                back_at = Some(sim_s);
            }
        }
        let out = absent_at.is_some() && back_at.is_none();
        while let Some(p) = positions.try_next().unwrap() {
            if out && p.source == position_source::DEAD_RECKONING && p.usable == 1 {
                reckoned += 1;
            }
        }
        while let Some(g) = guidance.try_next().unwrap() {
            if out && matches!(g.reason, why::STALE_POSITION | why::NO_POSITION) {
                position_stop.get_or_insert((sim_s, g));
            }
            if g.reason == why::SONAR_BLIND && sim_s > 20.0 && blind_at.is_none() {
                assert_eq!(g.command, cmd::STOP, "{g:?}");
                blind_at = Some(sim_s);
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let (code, summary) = finish(&scratch, &mut sim);
    let absent = absent_at.expect("devices never showed the receiver absent");
    // The fault begins at 8 s; the test's clock is the latest truth it read, up to a truth
    // period (0.1 s) behind.
    assert!((7.9..9.5).contains(&absent), "absent at {absent} s");
    // While the receiver is out the wheels carry the position: `dead_reckoning`, usable, and
    // the robot drives on (8 s is well inside `dead_reckoning_max_s`).
    assert!(
        reckoned > 20,
        "{reckoned} dead-reckoned positions while out"
    );
    assert!(
        position_stop.is_none(),
        "stopped for its position: {position_stop:?}"
    );
    let back = back_at.expect("the receiver never came back");
    assert!((16.0..18.0).contains(&back), "back at {back} s");
    // The silent sonar leaves its sector blind: the robot stops (`sonar_blind = "stop"`).
    let blind = blind_at.expect("guidance never said the silent sonar left it blind");
    assert!((22.0..24.0).contains(&blind), "blind at {blind} s");
    assert_eq!(code, Some(0), "{summary}");
    assert_eq!(summary["route_done"], true);
}

/// One camera looking straight up from 0.4 m, under a deck 2.5 m up that covers the whole
/// route: the daemon measures the deck 2.1 m above the camera from the frames the simulator
/// renders and publishes on `frames`, each at its simulated time; while the camera is dark
/// (5 to 8 s) the daemon refuses its frames, as it refuses a real camera's that show no spot.
#[test]
fn a_camera_under_a_deck_measures_its_height_and_a_dark_camera_is_refused() {
    let _turn = fast_run_turn();
    let scratch = Scratch::new("sim-camera");
    let rig = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../daemon/tests/data/laser/rig-640x360.toml");
    let scenario = format!(
        "duration_s = 60.0\n{BASE}\n\
         [[route.waypoint]]\nname = \"far\"\neast_m = 0.0\nnorth_m = 15.0\n\n\
         [[structure]]\nname = \"deck\"\n\
         polygon = [[-4.0, -3.0, 2.5], [4.0, -3.0, 2.5], [4.0, 20.0, 2.5], [-4.0, 20.0, 2.5]]\n\n\
         [[camera]]\nname = \"up\"\nrig = \"{}\"\n\
         mount = {{ x_m = 0.1, z_m = 0.4, pitch_deg = -90.0 }}\nfps = 10.0\n\n\
         [[fault]]\nkind = \"camera_dark\"\ndevice = \"up\"\nat_s = 5.0\nduration_s = 3.0\n\n\
         [expect]\nroute_done = true\nmax_collisions = 0\n",
        rig.display()
    );
    let mut sim = start_sim(&scratch, "camera", &scenario, &["--speed", "4"]);
    let client = Client::connect(&scratch.bus(), "sim-e2e").unwrap();
    let planes = client
        .subscribe_when_available::<PlaneObservation>(Duration::from_secs(20))
        .expect("laser");
    let truth = client
        .subscribe_when_available::<SimTruth>(Duration::from_secs(20))
        .expect("sim_truth");
    let devices = client
        .subscribe_when_available::<DeviceStatus>(Duration::from_secs(20))
        .expect("devices");
    // Each plane at the simulated time of its frame: the frame's time is the daemon's clock
    // at that simulated time, as every truth sample's is.
    let mut clock: Option<(f64, u64)> = None;
    let mut seen: Vec<(u64, PlaneObservation)> = Vec::new();
    let mut camera = None;
    let until = Instant::now() + RUN_LIMIT;
    while Instant::now() < until && sim.child.try_wait().unwrap().is_none() {
        if let Some(t) = truth.latest().unwrap() {
            clock.get_or_insert((t.sim_time_s, t.header.mono_ns));
        }
        while let Some(p) = planes.try_next().unwrap() {
            seen.push((p.frame_mono_ns, p));
        }
        while let Some(d) = devices.try_next().unwrap() {
            if let Some(e) = d.entries().iter().find(|e| fixed_str(&e.name) == "up") {
                camera = Some(*e);
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let (code, summary) = finish(&scratch, &mut sim);
    assert_eq!(code, Some(0), "{summary}");
    let (t0, mono0) = clock.expect("no truth sample");
    let at = |mono_ns: u64| t0 + (mono_ns as f64 - mono0 as f64) / 1e9;
    let times: Vec<f64> = seen.iter().map(|(m, _)| at(*m)).collect();
    // Frames every 0.1 s of simulated time, each plane stamped with its frame's time.
    let mut gaps: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    gaps.sort_by(f64::total_cmp);
    assert!(gaps.len() > 50, "{} planes", seen.len());
    assert!((gaps[gaps.len() / 2] - 0.1).abs() < 1e-6, "{gaps:?}");

    let dark = |t: f64| (4.95..8.05).contains(&t);
    let (mut lit, mut refused) = (Vec::new(), 0);
    for (&t, (_, p)) in times.iter().zip(&seen) {
        assert_eq!(p.camera_id, 0);
        if dark(t) {
            if (5.05..7.95).contains(&t) {
                assert_eq!(p.ok, 0, "a dark frame at {t:.2} s gave a plane: {p:?}");
                assert_eq!(p.refusal_reason, plane_refusal::TOO_FEW_SPOTS, "{p:?}");
                assert_eq!(p.spot_count, 0, "{p:?}");
                refused += 1;
            }
            continue;
        }
        assert_eq!(p.ok, 1, "no plane at {t:.2} s: {p:?}");
        assert_eq!(p.spot_count, 5, "{p:?}");
        lit.push(p.distance_mm);
        // The deck in the body frame, through the daemon's mount: 2.5 m up, facing down.
        assert!(
            (p.body_perpendicular_mm - 2500.0).abs() < 50.0 && p.body_normal[2] > 0.99,
            "{p:?}"
        );
    }
    assert!(refused >= 25, "{refused} dark frames refused");
    assert!(lit.len() >= 50, "{} planes", lit.len());
    // 2.1 m from the camera, within a few centimetres every frame, a few millimetres typically.
    let worst = lit.iter().map(|d| (d - 2100.0).abs()).fold(0.0, f64::max);
    lit.sort_by(f64::total_cmp);
    let median = lit[lit.len() / 2];
    assert!(worst < 40.0, "{worst:.1} mm off at worst");
    assert!((median - 2100.0).abs() < 10.0, "median {median:.1} mm");

    // On `devices`: a camera, the rig as its path, its planes and refusals counted.
    let camera = camera.expect("the camera never showed on devices");
    assert_eq!(camera.kind, device_kind::CAMERA);
    assert_eq!(
        fixed_str(&camera.path),
        std::fs::canonicalize(&rig).unwrap().display().to_string()
    );
    assert!(
        camera.sentences_good > 0 && camera.ignored > 0,
        "{camera:?}"
    );
    assert_eq!(camera.malformed, 0, "{camera:?}");
}

/// In lockstep the daemon solves each camera frame before the simulator's clock moves on:
/// two cameras under a deck, the first with pulsed lasers (its laser-off frames go out with
/// their partners), in a run as fast as the daemon answers. Every frame with the lasers on
/// gives a plane of the deck, none is lost, and the run ends as it should.
#[test]
fn in_lockstep_every_camera_frame_is_solved_before_the_clock_moves_on() {
    let _turn = fast_run_turn();
    let scratch = Scratch::new("sim-max-camera");
    let rig = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../daemon/tests/data/laser/rig-640x360.toml");
    let scenario = format!(
        "duration_s = 40.0\nseed = 3\n{BASE}\n\
         [[route.waypoint]]\nname = \"far\"\neast_m = 0.0\nnorth_m = 12.0\n\n\
         [[structure]]\nname = \"deck\"\n\
         polygon = [[-4.0, -3.0, 2.5], [4.0, -3.0, 2.5], [4.0, 20.0, 2.5], [-4.0, 20.0, 2.5]]\n\n\
         [[camera]]\nname = \"pulsed\"\nrig = \"{rig}\"\npulsed = true\n\
         mount = {{ x_m = 0.1, z_m = 0.4, pitch_deg = -90.0 }}\nfps = 10.0\n\n\
         [[camera]]\nname = \"plain\"\nrig = \"{rig}\"\n\
         mount = {{ x_m = -0.1, z_m = 0.4, pitch_deg = -90.0 }}\nfps = 5.0\n\n\
         [expect]\nroute_done = true\nmax_collisions = 0\n",
        rig = rig.display()
    );
    let mut sim = start_sim(&scratch, "max-camera", &scenario, &["--max"]);
    let client = Client::connect(&scratch.bus(), "sim-e2e").unwrap();
    let planes = client
        .subscribe_when_available::<PlaneObservation>(Duration::from_secs(20))
        .expect("laser");
    let mut seen: Vec<PlaneObservation> = Vec::new();
    let until = Instant::now() + RUN_LIMIT;
    while Instant::now() < until && sim.child.try_wait().unwrap().is_none() {
        while let Some(p) = planes.try_next().unwrap() {
            seen.push(p);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    while let Some(p) = planes.try_next().unwrap() {
        seen.push(p);
    }
    let (code, summary) = finish(&scratch, &mut sim);
    assert_eq!(code, Some(0), "{summary}");
    let sim_s = summary["sim_time_s"].as_f64().unwrap();
    for (camera, period_s) in [(0, 0.2), (1, 0.2)] {
        let mine: Vec<&PlaneObservation> = seen.iter().filter(|p| p.camera_id == camera).collect();
        // A plane for (nearly) every pair of the pulsed camera's frames, every frame of the
        // other one: the few the test's own subscriber may miss aside.
        let frames = (sim_s / period_s) as usize;
        assert!(
            mine.len() + 5 >= frames,
            "camera {camera}: {} planes of {frames}",
            mine.len()
        );
        for p in &mine {
            assert_eq!(p.ok, 1, "camera {camera}: {p:?}");
            assert_eq!(p.spot_count, 5, "{p:?}");
            assert!((p.distance_mm - 2100.0).abs() < 40.0, "{p:?}");
        }
        // Each at its frame's time: one plane every period.
        let mut gaps: Vec<u64> = mine
            .windows(2)
            .map(|w| w[1].frame_mono_ns - w[0].frame_mono_ns)
            .collect();
        gaps.sort();
        let median = gaps[gaps.len() / 2] as f64 / 1e9;
        assert!(
            (median - period_s).abs() < 1e-6,
            "camera {camera}: {gaps:?}"
        );
    }
}

#[test]
fn a_bad_scenario_exits_2_naming_the_place() {
    let scratch = Scratch::new("sim-bad");
    let scenario = format!(
        "duration_s = 10.0\n{BASE}\n[[route.waypoint]]\neast_m = 0.0\nnorth_m = 5.0\n\n\
         [[zone]]\nname = \"thin\"\npolygon = [[0.0, 0.0], [1.0, 1.0]]\n"
    );
    let path = scratch.write("bad.toml", &scenario);
    let out = std::process::Command::new(binary("umbra-sim"))
        .args(["run", path.to_str().unwrap(), "--quiet"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    let line = scenario
        .lines()
        .position(|l| l.starts_with("polygon"))
        .unwrap()
        + 1;
    let want = format!("{}:{line}:11: zone.0.polygon: ", path.display());
    assert!(
        stderr.starts_with(&want),
        "{stderr:?} does not start with {want:?}"
    );
    // A [daemon] setting the daemon refuses is the scenario's error too.
    let scenario = format!(
        "duration_s = 10.0\n{BASE}\n[[route.waypoint]]\neast_m = 0.0\nnorth_m = 5.0\n\n\
         [daemon.bus]\nrefresh_ms = -3\n"
    );
    let path = scratch.write("bad-daemon.toml", &scenario);
    let out = std::process::Command::new(binary("umbra-sim"))
        .args(["run", path.to_str().unwrap(), "--quiet"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.starts_with(&format!("{}: daemon: ", path.display()))
            && stderr.contains("refresh_ms"),
        "{stderr}"
    );
}

#[test]
fn a_run_in_its_own_domain_leaves_nothing_in_shared_memory() {
    let scratch = Scratch::new("sim-own-domain");
    let scenario = format!(
        "duration_s = 20.0\nseed = 3\n{BASE}\n\
         [[route.waypoint]]\nname = \"a\"\neast_m = 0.0\nnorth_m = 10.0\n"
    );
    let path = scratch.write("own.toml", &scenario);
    let daemon = binary("umbrad");
    let root = scratch.dir.join("iox");
    // No --domain: the run makes its own (umbra-sim-PID), and removes it when it is done.
    let mut sim = Proc::spawn(
        &binary("umbra-sim"),
        &[
            "run",
            path.to_str().unwrap(),
            "--daemon",
            daemon.to_str().unwrap(),
            "--bus-root",
            root.to_str().unwrap(),
            "--max",
            "--quiet",
        ],
        false,
    );
    let pid = sim.child.id();
    assert_eq!(sim.wait_exit(RUN_LIMIT), Some(0));
    let prefix = format!("umbra-sim-{pid}_");
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|name| name.starts_with(&prefix))
        .collect();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
}
