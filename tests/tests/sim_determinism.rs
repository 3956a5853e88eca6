//! Lockstep is exact with every fault: the real `umbra-sim --max` driving the real `umbrad`
//! (release builds) through a run that pulls the receiver out twice, sticks one sonar and
//! silences another, darkens one camera and switches the other's lasers off, twice with one
//! seed while two threads of the test keep both CPUs busy. The two summaries are the same to
//! the last digit, the wall time aside: every timing decision the daemon makes (a reopen after
//! backoff, a housekeeping round, what a replugged receiver's first bytes meet) follows the
//! simulator's clock, not the machine.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde_json::Value;
use umbra_tests::{release_sim_run, Scratch};

/// The longest a run may take, wall time (a run takes a few seconds; under the load, some
/// more).
const RUN_LIMIT: Duration = Duration::from_secs(120);

/// The scenario: 32 m under a deck and on beside a hedge, with every kind of fault, each while
/// it matters (the receiver out while the robot drives, the right sonar stuck on the hedge, the
/// front one silent, each camera's fault while the other one still sees the deck).
fn scenario(rig: &Path) -> String {
    format!(
        r#"description = "every fault, for lockstep's repeatability"
duration_s = 60.0
seed = 9

[datum]
lat = 47.3980
lon = 8.5460
alt_m = 410.0

[robot]
start = {{ east_m = 0.0, north_m = 0.0, heading_deg = 0.0 }}

[[sonar]]
name = "left"
model = "lv_maxsonar_ez"
mount = {{ x_m = 0.33, y_m = 0.15, z_m = 0.3, yaw_deg = 30.0 }}

[[sonar]]
name = "front"
model = "lv_maxsonar_ez"
mount = {{ x_m = 0.35, y_m = 0.0, z_m = 0.3, yaw_deg = 0.0 }}

[[sonar]]
name = "right"
model = "lv_maxsonar_ez"
mount = {{ x_m = 0.33, y_m = -0.15, z_m = 0.3, yaw_deg = -30.0 }}

[daemon.gps.gate]
settle_s = 1.0

[daemon.guidance]
cruise_speed_mps = 1.5

[[route.waypoint]]
name = "north"
east_m = 0.0
north_m = 24.0

[[route.waypoint]]
name = "east"
east_m = 8.0
north_m = 24.0

[[obstacle]]
name = "hedge"
kind = "box"
center = [1.6, 12.0]
size = [0.5, 10.0]

[[structure]]
name = "deck"
polygon = [[-4.0, -3.0, 2.5], [4.0, -3.0, 2.5], [4.0, 18.0, 2.5], [-4.0, 18.0, 2.5]]

[[camera]]
name = "pulsed"
rig = "{rig}"
pulsed = true
mount = {{ x_m = 0.1, z_m = 0.4, pitch_deg = -90.0 }}
fps = 10.0

[[camera]]
name = "plain"
rig = "{rig}"
mount = {{ x_m = -0.1, z_m = 0.4, pitch_deg = -90.0 }}
fps = 5.0

[[fault]]
kind = "gps_unplugged"
at_s = 4.0
duration_s = 5.0

[[fault]]
kind = "camera_dark"
device = "plain"
at_s = 5.0
duration_s = 2.0

[[fault]]
kind = "lasers_off"
device = "pulsed"
at_s = 6.0
duration_s = 2.0

[[fault]]
kind = "sonar_stuck"
device = "right"
at_s = 7.0
duration_s = 3.0

# Out and back within the daemon's reconnect backoff.
[[fault]]
kind = "gps_unplugged"
at_s = 12.0
duration_s = 0.3

[[fault]]
kind = "sonar_silent"
device = "front"
at_s = 14.0
duration_s = 2.0

[expect]
route_done = true
max_collisions = 0
"#,
        rig = rig.display()
    )
}

/// Threads that keep the CPUs busy until dropped, and stop by themselves after `limit`.
struct CpuLoad {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl CpuLoad {
    fn start(threads: usize, limit: Duration) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let threads = (0..threads)
            .map(|_| {
                let stop = Arc::clone(&stop);
                std::thread::spawn(move || {
                    let until = Instant::now() + limit;
                    let mut x = 0u64;
                    while !stop.load(Ordering::Relaxed) && Instant::now() < until {
                        for _ in 0..10_000 {
                            x = std::hint::black_box(x.wrapping_mul(6364136223846793005) + 1);
                        }
                    }
                })
            })
            .collect();
        Self { stop, threads }
    }
}

impl Drop for CpuLoad {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

#[test]
fn in_lockstep_a_seed_gives_the_same_run_twice_with_every_fault_on_a_busy_machine() {
    let rig = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../daemon/tests/data/laser/rig-640x360.toml")
        .canonicalize()
        .expect("the laser test rig");
    let scenario = scenario(&rig);
    let run = |n: u32| -> Value {
        let scratch = Scratch::new(&format!("sim-determinism-{n}"));
        let path = scratch.write("every-fault.toml", &scenario);
        let summary = scratch.dir.join("summary.json");
        let load = CpuLoad::start(2, RUN_LIMIT);
        let (code, mut summary) = release_sim_run(&scratch, &path, &[], &summary, RUN_LIMIT);
        drop(load);
        assert_eq!(code, Some(0), "{summary}");
        // Everything but the wall time.
        summary.as_object_mut().unwrap().remove("wall_time_s");
        summary
    };
    let first = run(1);
    // The faults made the run what it is: the receiver's loss dead reckoned through (the
    // deck's underside holds the height, no horizontal direction), until the receiver was
    // back, inside its stated 95% ellipse.
    assert_eq!(first["route_done"], true, "{first}");
    let samples = |source: &str| first["position_error_m"][source]["samples"].as_u64();
    assert!(samples("dead_reckoning") > Some(0), "{first}");
    assert_eq!(samples("laser_visual"), Some(0), "{first}");
    assert_eq!(
        first["ellipse_95"]["dead_reckoning"]["inside"], 1.0,
        "{first}"
    );
    let transitions = first["transitions"].as_array().expect("transitions");
    let back_to_gps = transitions
        .iter()
        .filter(|t| t["to"] == "gps" && t["from"] != "none")
        .count();
    assert!(back_to_gps >= 1, "{first}");
    let second = run(2);
    assert_eq!(second, first);
}
