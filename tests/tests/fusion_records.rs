//! Records of fused runs, replayed: `config/scenarios/street.toml` (a street beside a wall, the
//! receiver pulled out for 5, 30 and 120 s) driven in lockstep by the simulator on the release
//! binaries with the daemon recording (`umbra-sim run --record`), then replayed with `umbrad
//! replay --dump`: twice alike, to the source changes the live run published, and with every
//! dropout positioned as it should be, with the camera seeing the wall and without it.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use serde_json::Value;
use umbra_tests::{release_binary, release_sim_run, scenario_text_anywhere, Scratch};

/// Longest a run may take in wall time (10 to 30 s on this kind of machine).
const RUN_LIMIT: Duration = Duration::from_secs(300);
/// The scenario's dropouts: from, for how long, s.
const DROPOUTS: [(f64, f64); 3] = [(20.0, 5.0), (50.0, 30.0), (110.0, 120.0)];
/// From the receiver's last byte to the published source change at most, s: the gate's
/// staleness timeout (2 s) and an epoch.
const LOSS_LATENCY_S: f64 = 3.0;
/// From the receiver's replugging to `gps` at most, s: its reopening, the gate's settling and
/// the fixes that must agree.
const RETURN_LATENCY_S: f64 = 15.0;

fn street() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios/street.toml")
}

/// Runs `scenario` in lockstep, recording to `record`: the exit code and the summary.
fn run(scratch: &Scratch, scenario: &Path, record: &Path) -> (Option<i32>, Value) {
    let record = record.display().to_string();
    let summary = scratch.dir.join("summary.json");
    release_sim_run(
        scratch,
        scenario,
        &["--record", &record],
        &summary,
        RUN_LIMIT,
    )
}

/// `umbrad replay RECORD --dump`: its JSON lines.
fn dump(record: &Path) -> String {
    let out = Command::new(release_binary("umbrad"))
        .args(["replay", &record.display().to_string(), "--dump"])
        .output()
        .expect("run umbrad replay");
    assert!(
        out.status.success(),
        "replay failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("UTF-8 dump")
}

/// One `position` sample of a dump, its time from the record's start.
#[derive(Debug, Clone)]
struct Sample {
    t_s: f64,
    source: String,
    east_m: f64,
    north_m: f64,
    vel: [f64; 2],
    cov: [f64; 3],
    planes_matched: u64,
}

/// The `position` samples, and the `guidance` samples' (time, speed) of a dump.
fn positions(dump: &str) -> (Vec<Sample>, Vec<(f64, f64)>) {
    let mut start = None;
    let (mut positions, mut guidance) = (Vec::new(), Vec::new());
    let num = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    for line in dump.lines() {
        let v: Value = serde_json::from_str(line).expect("a JSON line");
        let Some(mono) = v["mono_ns"].as_u64() else {
            continue;
        };
        // From the daemon's start, the first sample.
        let t_s = (mono as f64 - *start.get_or_insert(mono) as f64) / 1e9;
        match v["topic"].as_str() {
            Some("position") => {
                let cov = v["cov_en_m2"]
                    .as_array()
                    .map(|c| c.iter().map(num).collect());
                let cov: Vec<f64> = cov.unwrap_or_else(|| vec![f64::NAN; 3]);
                positions.push(Sample {
                    t_s,
                    source: v["source"].as_str().unwrap().to_string(),
                    east_m: num(&v["east_m"]),
                    north_m: num(&v["north_m"]),
                    vel: [num(&v["vel_east_mps"]), num(&v["vel_north_mps"])],
                    cov: [cov[0], cov[1], cov[2]],
                    planes_matched: v["planes_matched"].as_u64().unwrap_or(0),
                });
            }
            Some("guidance") => guidance.push((t_s, num(&v["speed_mps"]))),
            _ => {}
        }
    }
    (positions, guidance)
}

/// The source changes: (time, from, to).
fn changes(samples: &[Sample]) -> Vec<(f64, String, String)> {
    samples
        .windows(2)
        .filter(|w| w[0].source != w[1].source)
        .map(|w| (w[1].t_s, w[0].source.clone(), w[1].source.clone()))
        .collect()
}

/// The sources seen in `[from, to)`, each once, in order.
fn sources_in(samples: &[Sample], from: f64, to: f64) -> Vec<String> {
    let mut seen: Vec<String> = Vec::new();
    for s in samples.iter().filter(|s| (from..to).contains(&s.t_s)) {
        if seen.last() != Some(&s.source) {
            seen.push(s.source.clone());
        }
    }
    seen
}

/// The largest move of the published position at a source change beyond what its own
/// velocity explains, m.
fn max_switch_jump(samples: &[Sample]) -> f64 {
    samples
        .windows(2)
        .filter(|w| {
            w[0].source != w[1].source && w[0].east_m.is_finite() && w[1].east_m.is_finite()
        })
        .map(|w| {
            let dt = w[1].t_s - w[0].t_s;
            let de = w[1].east_m - w[0].east_m - w[0].vel[0] * dt;
            let dn = w[1].north_m - w[0].north_m - w[0].vel[1] * dt;
            de.hypot(dn)
        })
        .fold(0.0, f64::max)
}

/// The street with `extra` appended (faults, structures).
fn street_with(scratch: &Scratch, name: &str, extra: &str) -> PathBuf {
    let text = scenario_text_anywhere(&street());
    scratch.write(name, &format!("{text}\n{extra}"))
}

/// Records the street with `extra` appended (`dark`: its camera dark for the whole run;
/// `strict`: every expectation of the street must hold), replays the record twice and checks
/// the replays against each other and against the live run's summary: the replay's samples.
fn record_and_replay(
    name: &str,
    extra: &str,
    dark: bool,
    strict: bool,
) -> (Vec<Sample>, Vec<(f64, f64)>) {
    let scratch = Scratch::new(name);
    let dark_fault = "[[fault]]\nkind = \"camera_dark\"\ndevice = \"left\"\nat_s = 0.5\n\
                      duration_s = 499.0\n";
    let extra = format!("{extra}\n{}", if dark { dark_fault } else { "" });
    let scenario = street_with(&scratch, &format!("{name}.toml"), &extra);
    let record = scratch.dir.join("run.mcap");
    let (code, summary) = run(&scratch, &scenario, &record);
    // The dark run's long dropout ends in `none` and the robot waits, and the fence's leaves
    // a drift to put right when the wall is back: their own bounds are checked by the tests.
    assert!(code == Some(0) || !strict, "{summary}");
    assert_eq!(summary["route_done"], true, "{summary}");
    let first = dump(&record);
    assert!(!first.is_empty());
    assert_eq!(dump(&record), first, "{name}: two replays differ");
    let (samples, guidance) = positions(&first);
    // The replay says what the live run said: the same source changes, at the same times
    // (the summary's times are the simulator's steps, 10 ms).
    let live: Vec<(f64, String, String)> = summary["transitions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["t_s"].as_f64().unwrap(),
                t["from"].as_str().unwrap().to_string(),
                t["to"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    let replayed = changes(&samples);
    assert_eq!(replayed.len(), live.len(), "{replayed:?}\n{live:?}");
    for (r, l) in replayed.iter().zip(&live) {
        assert_eq!((&r.1, &r.2), (&l.1, &l.2), "{replayed:?}\n{live:?}");
        assert!((r.0 - l.0).abs() <= 0.011, "{replayed:?}\n{live:?}");
    }
    (samples, guidance)
}

#[test]
fn dropouts_beside_a_wall_replay_alike_and_are_held_by_the_wall() {
    let (samples, _) = record_and_replay("street", "", false, true);
    for (at, length) in DROPOUTS {
        let end = at + length;
        // Laser-visual from shortly after the receiver goes to its return, nothing else.
        assert_eq!(
            sources_in(&samples, at + LOSS_LATENCY_S, end),
            ["laser_visual"],
            "dropout at {at} s: {:?}",
            changes(&samples)
        );
        assert!(
            sources_in(&samples, end, end + RETURN_LATENCY_S).contains(&"gps".to_string()),
            "dropout at {at} s: {:?}",
            changes(&samples)
        );
        // The wall holds the position across the street (east); along it only the wheels
        // carry it, and its uncertainty grows with the distance driven, never shrinks.
        let inside: Vec<&Sample> = samples
            .iter()
            .filter(|s| (at + LOSS_LATENCY_S..end).contains(&s.t_s))
            .collect();
        let (first, last) = (inside[0], inside[inside.len() - 1]);
        assert!(
            inside.iter().all(|s| s.cov[0].sqrt() < 0.05),
            "dropout at {at} s: east sigma above 5 cm"
        );
        assert!(
            last.cov[2] > first.cov[2],
            "dropout at {at} s: {first:?} {last:?}"
        );
    }
    let jump = max_switch_jump(&samples);
    assert!(jump <= 0.2, "{jump} m");
    assert_eq!(samples.last().unwrap().source, "gps");
}

#[test]
fn dropouts_without_planes_are_dead_reckoned_and_the_long_one_ends_in_none() {
    let (samples, guidance) = record_and_replay("street-dark", "", true, false);
    // 5 and 30 s: dead reckoning throughout.
    for (at, length) in &DROPOUTS[..2] {
        assert_eq!(
            sources_in(&samples, at + LOSS_LATENCY_S, at + length),
            ["dead_reckoning"],
            "dropout at {at} s: {:?}",
            changes(&samples)
        );
    }
    // 120 s: dead reckoning for its bound (60 s after the last fix), then none until the
    // receiver is back; guidance stops the robot meanwhile.
    let (at, length) = DROPOUTS[2];
    assert_eq!(
        sources_in(&samples, at + LOSS_LATENCY_S, at + length),
        ["dead_reckoning", "none"],
        "{:?}",
        changes(&samples)
    );
    let none_at = samples
        .iter()
        .find(|s| s.t_s > at && s.source == "none")
        .unwrap()
        .t_s;
    assert!(
        (at + 58.0..=at + 63.0).contains(&none_at),
        "none at {none_at} s"
    );
    let moving: Vec<&(f64, f64)> = guidance
        .iter()
        .filter(|(t, speed)| (none_at + 0.1..at + length).contains(t) && *speed > 0.0)
        .collect();
    assert!(
        moving.is_empty(),
        "guidance moved without a position: {moving:?}"
    );
    assert!(
        sources_in(&samples, at + length, at + length + RETURN_LATENCY_S)
            .contains(&"gps".to_string()),
        "{:?}",
        changes(&samples)
    );
    // While it was known, the dead-reckoned position only grew less certain (the compass
    // trims a little off now and then, never much).
    let trace = |s: &Sample| s.cov[0] + s.cov[2];
    let dr: Vec<&Sample> = samples
        .iter()
        .filter(|s| (at + LOSS_LATENCY_S..none_at).contains(&s.t_s))
        .collect();
    let mut most = 0.0f64;
    for s in &dr {
        assert!(trace(s) >= 0.99 * most, "{s:?} after {most} m²");
        most = most.max(trace(s));
    }
    assert!(
        trace(dr[dr.len() - 1]) > 2.0 * trace(dr[0]),
        "{:?} {:?}",
        dr[0],
        dr[dr.len() - 1]
    );
    let jump = max_switch_jump(&samples);
    assert!(jump <= 0.2, "{jump} m");
}

#[test]
fn a_fence_in_front_of_the_mapped_wall_is_refused_not_taken_for_it() {
    // 6 m of fence 0.5 m in front of the wall, not in the map, in the middle of the 120 s
    // dropout (the receiver, and with it the compass, out): the camera sees a plane 0.5 m
    // nearer than the wall it would match. Within a few seconds of dead reckoning the pose is
    // loose enough for the gate to let it pass as the wall; it is refused because the
    // camera's distance stepped from the wall's to it from one frame to the next.
    let fence = "[[structure]]\nname = \"fence\"\nmapped = false\n\
                 polygon = [[-3.0, 150.0, 0.0], [-3.0, 156.0, 0.0], [-3.0, 156.0, 2.0], \
                 [-3.0, 150.0, 2.0]]\nfacing = [1.0, 0.0, 0.0]\n";
    let (samples, _) = record_and_replay("street-fence", fence, false, false);
    let (at, length) = DROPOUTS[2];
    let inside: Vec<&Sample> = samples
        .iter()
        .filter(|s| (at + LOSS_LATENCY_S..at + length).contains(&s.t_s) && s.east_m.is_finite())
        .collect();
    // Beside the fence no plane is taken: dead reckoning, then the wall again. (Well inside
    // the fence's 150 to 156 m: the published north is off by up to a metre or so here.)
    let by_fence: Vec<&&Sample> = inside
        .iter()
        .filter(|s| (152.5..155.5).contains(&s.north_m))
        .collect();
    assert!(!by_fence.is_empty());
    let (first, last) = (by_fence[0], by_fence[by_fence.len() - 1]);
    assert_eq!(
        first.planes_matched,
        last.planes_matched,
        "a fence plane was taken: {:?}",
        changes(&samples)
    );
    assert!(by_fence.iter().all(|s| s.source == "dead_reckoning"));
    // The wall before the fence, dead reckoning by it, the wall after it; nothing else (the
    // first faces after the fence may come and go once while the pose is still loose).
    let sources = sources_in(&samples, at + LOSS_LATENCY_S, at + length);
    assert_eq!(
        (
            sources.first().map(String::as_str),
            sources.last().map(String::as_str)
        ),
        (Some("laser_visual"), Some("laser_visual")),
        "{:?}",
        changes(&samples)
    );
    assert!(
        sources.len() >= 3
            && sources
                .iter()
                .all(|s| s == "laser_visual" || s == "dead_reckoning"),
        "{:?}",
        changes(&samples)
    );
    // The wall back within a few metres of the fence's end, and what the position moved
    // then (the dead reckoning's drift over the fence, put right) under half a metre.
    let back = inside
        .iter()
        .find(|s| s.north_m > 156.0 && s.source == "laser_visual")
        .unwrap();
    assert!(back.north_m < 162.0, "{back:?}");
    let jump = max_switch_jump(&samples);
    assert!(jump <= 0.5, "{jump} m");
}
