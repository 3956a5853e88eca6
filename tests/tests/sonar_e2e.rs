//! Sonar end to end: the real `umbrad` reading sonar streams from ptys behind symlinked device
//! paths, and a real subscriber in another process (`umbractl watch obstacles devices --format
//! json`). Four free-running MaxBotix sensors (`R` + 3 digits + CR, one pty each), and a
//! pulse-width bridge in commanded mode (the test answers each `T` trigger from the pty master
//! with the cycle's `$SBC` / `$SB` lines). Scripted scenes: nothing near, a wall ahead, an
//! obstacle on the left, a stuck sensor, an unplugged sensor, a silent bridge.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::{sleep, JoinHandle};
use std::time::Duration;

use serde_json::Value;
use umbra_tests::{json, run_ctl, start_ctl, start_daemon, Proc, Pty, Scratch};

const WAIT: Duration = Duration::from_secs(15);
/// An LV-MaxSonar's unit.
const INCH_M: f64 = 0.0254;
/// What an LV-MaxSonar reads when it sees nothing (its maximum range), in.
const CLEAR_IN: u32 = 254;

/// Four LVs across the front bumper: outer-left (yaw 45°), two facing forward, outer-right.
fn sensors_toml(ports: Option<&[PathBuf]>) -> String {
    let mounts = [(0.1, 45.0), (0.05, 0.0), (-0.05, 0.0), (-0.1, -45.0)];
    let mut text = String::new();
    for (id, (y, yaw)) in mounts.iter().enumerate() {
        text.push_str(&format!(
            "\n[[sonar.sensors]]\nid = {id}\nname = \"sonar-{id}\"\nmodel = \"lv_maxsonar_ez\"\n\
             mount = {{ x_m = 0.3, y_m = {y:?}, yaw_deg = {yaw:?}, beam_width_deg = 30.0 }}\n"
        ));
        if let Some(ports) = ports {
            text.push_str(&format!("port = \"{}\"\n", ports[id].display()));
        }
    }
    text
}

fn link_to(link: &Path, pty: &Pty) {
    let _ = std::fs::remove_file(link);
    std::os::unix::fs::symlink(&pty.path, link).expect("symlink to the pty");
}

/// What the scripted world looks like: each sensor's range in inches (None: says nothing),
/// whether it wobbles by an inch from one reading to the next (a real echo does), and whether
/// it has been unplugged.
#[derive(Debug, Clone, Copy)]
struct Scene {
    inches: [Option<u32>; 4],
    wobble: [bool; 4],
    unplugged: [bool; 4],
    /// Bridge only: the bridge stops answering.
    silent: bool,
    /// Bridge only: the body of its status line.
    status: &'static str,
}

impl Scene {
    fn nothing() -> Self {
        Scene {
            inches: [Some(CLEAR_IN); 4],
            wobble: [false; 4],
            unplugged: [false; 4],
            silent: false,
            status: "SBS,1,C,4",
        }
    }

    /// Sensor `id` sees something at `inches`, wobbling.
    fn with(mut self, id: usize, inches: u32) -> Self {
        self.inches[id] = Some(inches);
        self.wobble[id] = true;
        self
    }

    fn value(&self, id: usize, tick: u32) -> Option<u32> {
        self.inches[id].map(|v| if self.wobble[id] { v + tick % 2 } else { v })
    }
}

/// A thread that plays a [`Scene`] until dropped.
struct World {
    scene: Arc<Mutex<Scene>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl World {
    fn set(&self, scene: Scene) {
        *self.scene.lock().expect("scene lock") = scene;
    }

    fn scene(&self) -> Scene {
        *self.scene.lock().expect("scene lock")
    }
}

impl Drop for World {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Four free-running sensors, each writing its reading every 40 ms to its own pty (and an
/// unplugged one losing its pty and its link).
fn free_running_world(mut ptys: Vec<Pty>, links: Vec<PathBuf>) -> World {
    let scene = Arc::new(Mutex::new(Scene::nothing()));
    let stop = Arc::new(AtomicBool::new(false));
    let (s, st) = (scene.clone(), stop.clone());
    let thread = std::thread::spawn(move || {
        let mut ptys: Vec<Option<Pty>> = ptys.drain(..).map(Some).collect();
        let mut tick = 0u32;
        while !st.load(Ordering::Relaxed) {
            tick += 1;
            let scene = *s.lock().expect("scene lock");
            for (id, pty) in ptys.iter_mut().enumerate() {
                if scene.unplugged[id] {
                    if pty.take().is_some() {
                        let _ = std::fs::remove_file(&links[id]);
                    }
                    continue;
                }
                if let (Some(pty), Some(v)) = (pty.as_mut(), scene.value(id, tick)) {
                    pty.try_send(format!("R{v:03}\r").as_bytes());
                }
            }
            sleep(Duration::from_millis(40));
        }
    });
    World {
        scene,
        stop,
        thread: Some(thread),
    }
}

/// A bridge line with its checksum and CR LF.
fn bridge_line(body: &str) -> String {
    let sum = body.bytes().fold(0u8, |a, b| a ^ b);
    format!("${body}*{sum:02X}\r\n")
}

/// The bridge in commanded mode: answers `?` with its status and every `T` with one chain
/// cycle of the scene (an LV's pulse is 147 µs per inch; `None` is a timeout). Counts the
/// triggers it saw.
fn bridge_world(mut pty: Pty, triggers: Arc<Mutex<u32>>, scene: Scene) -> World {
    let scene = Arc::new(Mutex::new(scene));
    let stop = Arc::new(AtomicBool::new(false));
    let (s, st) = (scene.clone(), stop.clone());
    let thread = std::thread::spawn(move || {
        let mut cycle = 0u32;
        while !st.load(Ordering::Relaxed) {
            for byte in pty.read_some(Duration::from_millis(50)) {
                let scene = *s.lock().expect("scene lock");
                if byte == b'T' {
                    *triggers.lock().expect("trigger count") += 1;
                }
                if scene.silent {
                    continue;
                }
                match byte {
                    b'?' => pty.send(bridge_line(scene.status).as_bytes()),
                    b'T' => {
                        cycle += 1;
                        let mut out = bridge_line(&format!("SBC,{cycle}"));
                        for id in 0..4 {
                            out.push_str(&match scene.value(id, cycle) {
                                Some(v) => bridge_line(&format!("SB,{cycle},{id},{}", v * 147)),
                                None => bridge_line(&format!("SB,{cycle},{id},T")),
                            });
                        }
                        pty.send(out.as_bytes());
                    }
                    _ => {}
                }
            }
        }
    });
    World {
        scene,
        stop,
        thread: Some(thread),
    }
}

/// Waits for an `obstacles` sample that satisfies `pred`.
fn wait_obstacles(watch: &mut Proc, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
    watch.mark();
    let line = watch.wait_for(WAIT, what, |l| {
        let v = json(l);
        v["topic"] == "obstacles" && pred(&v)
    });
    json(&line)
}

/// The sample's flags, without `overrun`: the daemon runs on one thread, and a debug build
/// stalls it for longer than a 100 ms cycle while it sets up a new subscriber's connection,
/// which the array honestly reports. The scenes' own flags are the ones asserted.
fn flags(v: &Value) -> Vec<String> {
    v["flags"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|f| f.as_str().map(String::from))
                .filter(|f| f != "overrun")
                .collect()
        })
        .unwrap_or_default()
}

fn close(a: &Value, b: f64) -> bool {
    a.as_f64().is_some_and(|a| (a - b).abs() < 1e-6)
}

fn levels(v: &Value) -> Vec<&str> {
    (0..3)
        .map(|i| v["sectors"][i]["level"].as_str().unwrap_or("?"))
        .collect()
}

/// Nothing near: every sensor clear at its maximum range, every sector clear, no nearest.
fn assert_nothing_near(watch: &mut Proc) {
    // (The first cycle may overrun while the daemon starts up: the flags are part of the wait.)
    let v = wait_obstacles(watch, "nothing near", |v| {
        v["sensors"]
            .as_array()
            .is_some_and(|s| s.len() == 4 && s.iter().all(|s| s["validity"] == "clear"))
            && flags(v).is_empty()
    });
    assert_eq!(levels(&v), ["clear", "clear", "clear"], "{v}");
    assert_eq!(v["nearest"], Value::Null, "{v}");
    assert_eq!(flags(&v), Vec::<String>::new(), "{v}");
    assert!(close(&v["sensors"][0]["range_m"], 254.0 * INCH_M), "{v}");
    assert_eq!(v["sensors"][0]["raw_value"], 254, "{v}");
    assert!(
        close(&v["caution_m"], 1.0) && close(&v["stop_m"], 0.35),
        "{v}"
    );
    assert_eq!(v["sectors"][1]["sensors"], serde_json::json!([1, 2]), "{v}");
}

/// A wall 12-13 in ahead of both forward sensors: centre at stop, nearest from sensor 1.
fn assert_wall_ahead(watch: &mut Proc) {
    let v = wait_obstacles(watch, "a wall ahead", |v| {
        v["sectors"][1]["level"] == "stop"
    });
    assert_eq!(levels(&v), ["clear", "stop", "clear"], "{v}");
    assert!(flags(&v).contains(&"stop".to_string()), "{v}");
    let range = v["nearest"]["range_m"].as_f64().unwrap_or(f64::NAN);
    assert!(
        close(&v["nearest"]["range_m"], 12.0 * INCH_M)
            || close(&v["nearest"]["range_m"], 13.0 * INCH_M),
        "{v}"
    );
    // Both forward sensors read the same: the lower id is the nearest.
    assert_eq!(v["nearest"]["sensor"], 1, "{v}");
    assert_eq!(v["nearest"]["sector"], "centre", "{v}");
    assert!(close(&v["nearest"]["x_m"], 0.3 + range), "{v}");
    assert!(close(&v["nearest"]["y_m"], 0.05), "{v}");
    let bearing = 0.05f64.atan2(0.3 + range).to_degrees();
    assert!(close(&v["nearest"]["bearing_deg"], bearing), "{v}");
    assert_eq!(v["sectors"][1]["nearest_sensor"], 1, "{v}");
}

/// Something 30-31 in off the outer-left sensor: left at caution, nothing at stop.
fn assert_obstacle_left(watch: &mut Proc) {
    let v = wait_obstacles(watch, "an obstacle on the left", |v| {
        v["sectors"][0]["level"] == "caution" && v["sectors"][1]["level"] == "clear"
    });
    assert_eq!(levels(&v), ["caution", "clear", "clear"], "{v}");
    assert_eq!(flags(&v), ["caution"], "{v}");
    let left = v["sectors"][0]["nearest_m"].as_f64().unwrap_or(f64::NAN);
    assert!(
        (30.0 * INCH_M - 1e-9..=31.0 * INCH_M + 1e-9).contains(&left),
        "{v}"
    );
    assert_eq!(v["nearest"]["sensor"], 0, "{v}");
    assert_eq!(v["nearest"]["sector"], "left", "{v}");
    assert!(
        v["nearest"]["bearing_deg"].as_f64() > Some(0.0),
        "left is positive: {v}"
    );
}

fn free_running_config(scratch: &Scratch, links: &[PathBuf]) -> PathBuf {
    scratch.write(
        "umbrad.toml",
        &format!(
            "{}\n[sonar]\nsequencing = \"free_running\"\ncycle_ms = 100\n\
             reconnect_min_s = 0.05\nreconnect_max_s = 0.2\n\
             footprint = {{ length_m = 0.6, width_m = 0.4 }}\n\
             obstacle = {{ stale_ms = 300, median_len = 1, stuck_cycles = 5 }}\n{}",
            scratch.bus_toml(),
            sensors_toml(Some(links))
        ),
    )
}

#[test]
fn free_running_sensors_make_the_obstacle_picture() {
    let scratch = Scratch::new("sonar-free");
    let ptys: Vec<Pty> = (0..4).map(|_| Pty::open()).collect();
    let links: Vec<PathBuf> = (0..4)
        .map(|i| scratch.dir.join(format!("sonar-{i}")))
        .collect();
    for (link, pty) in links.iter().zip(&ptys) {
        link_to(link, pty);
    }
    let cfg = free_running_config(&scratch, &links);
    let _daemon = start_daemon(&cfg);
    let mut watch = start_ctl(&cfg, &["watch", "obstacles", "devices", "--format", "json"]);
    let world = free_running_world(ptys, links.clone());

    assert_nothing_near(&mut watch);
    let dev = json(&watch.wait_for(WAIT, "four receiving sonars", |l| {
        let v = json(l);
        v["topic"] == "devices"
            && v["devices"]
                .as_array()
                .is_some_and(|d| d.len() == 4 && d.iter().all(|d| d["state"] == "receiving"))
    }));
    assert_eq!(dev["devices"][2]["kind"], "sonar", "{dev}");
    assert_eq!(dev["devices"][2]["name"], "sonar-2", "{dev}");
    assert_eq!(
        dev["devices"][2]["path"],
        links[2].to_str().unwrap(),
        "{dev}"
    );

    world.set(Scene::nothing().with(1, 12).with(2, 12));
    assert_wall_ahead(&mut watch);
    // `umbractl status` draws the same picture for people.
    let (code, out, err) = run_ctl(&cfg, &["status"]);
    assert_eq!(code, Some(0), "{err}");
    let mut lines = out.lines().skip_while(|l| !l.starts_with("obstacles  #"));
    let picture = lines.next().unwrap_or_default();
    assert!(
        picture.contains("  [L clear] [C 0.30 m STOP] [R clear]  nearest 0.30 m @ 5° (s1)")
            || picture.contains("  [L clear] [C 0.33 m STOP] [R clear]  nearest 0.33 m @ 5° (s1)"),
        "{out}"
    );
    let sensors = lines.next().unwrap_or_default();
    assert!(sensors.starts_with("  s0 clear 6.45 m  s1 ok 0.3"), "{out}");
    assert!(sensors.ends_with("s3 clear 6.45 m"), "{out}");

    world.set(Scene::nothing().with(0, 30));
    assert_obstacle_left(&mut watch);

    // Sensor 0 freezes at 40 in while sensor 1's echo keeps moving.
    let mut stuck = Scene::nothing().with(1, 60);
    stuck.inches[0] = Some(40);
    world.set(stuck);
    let v = wait_obstacles(&mut watch, "a stuck sensor", |v| {
        v["sensors"][0]["stuck"] == true
    });
    assert!(flags(&v).contains(&"stuck".to_string()), "{v}");
    assert_eq!(v["sensors"][0]["raw_value"], 40, "{v}");
    assert_eq!(v["sensors"][1]["stuck"], false, "{v}");
    // The flag warns; the range still counts.
    assert!(close(&v["sensors"][0]["range_m"], 40.0 * INCH_M), "{v}");

    // Sensor 3 is unplugged: its device goes absent, its reading stale, the picture degraded.
    let mut unplugged = Scene::nothing();
    unplugged.unplugged[3] = true;
    world.set(unplugged);
    let v = wait_obstacles(&mut watch, "an unplugged sensor", |v| {
        v["sensors"][3]["validity"] == "stale"
    });
    assert!(flags(&v).contains(&"degraded".to_string()), "{v}");
    assert_eq!(v["sensors"][3]["range_m"], Value::Null, "{v}");
    assert_eq!(v["sensors"][0]["validity"], "clear", "{v}");
    watch.wait_for(WAIT, "the unplugged sonar absent", |l| {
        let v = json(l);
        v["topic"] == "devices" && v["devices"][3]["state"] == "absent"
    });
    drop(world);
}

fn bridge_config(scratch: &Scratch, link: &Path) -> PathBuf {
    scratch.write(
        "umbrad.toml",
        &format!(
            "{}\n[sonar]\nsequencing = \"commanded\"\ncycle_ms = 250\n\
             bridge = {{ port = \"{}\" }}\n\
             footprint = {{ length_m = 0.6, width_m = 0.4 }}\n\
             obstacle = {{ median_len = 1 }}\n{}",
            scratch.bus_toml(),
            link.display(),
            sensors_toml(None)
        ),
    )
}

#[test]
fn a_commanded_bridge_chain_makes_the_obstacle_picture() {
    let scratch = Scratch::new("sonar-bridge");
    let pty = Pty::open();
    let link = scratch.dir.join("sonar-bridge");
    link_to(&link, &pty);
    let cfg = bridge_config(&scratch, &link);
    let _daemon = start_daemon(&cfg);
    let mut watch = start_ctl(&cfg, &["watch", "obstacles", "devices", "--format", "json"]);
    let triggers = Arc::new(Mutex::new(0u32));
    let world = bridge_world(pty, triggers.clone(), Scene::nothing());

    assert_nothing_near(&mut watch);
    let dev = json(&watch.wait_for(WAIT, "the bridge receiving", |l| {
        let v = json(l);
        v["topic"] == "devices"
            && v["devices"][0]["state"] == "receiving"
            && v["devices"][0]["sentences_good"].as_u64() > Some(5)
    }));
    assert_eq!(dev["devices"].as_array().map(Vec::len), Some(1), "{dev}");
    assert_eq!(dev["devices"][0]["kind"], "sonar-bridge", "{dev}");
    assert_eq!(dev["devices"][0]["name"], "sonar-bridge", "{dev}");
    assert_eq!(dev["devices"][0]["checksum_failures"], 0, "{dev}");
    // The status line agreed with the configuration: no error recorded.
    assert_eq!(dev["devices"][0]["last_error"], Value::Null, "{dev}");

    world.set(Scene::nothing().with(1, 12).with(2, 12));
    assert_wall_ahead(&mut watch);

    world.set(Scene::nothing().with(0, 30));
    assert_obstacle_left(&mut watch);

    // Sensor 2 gives no pulse: the bridge reports a timeout, the sensor is in error.
    let mut no_pulse = Scene::nothing();
    no_pulse.inches[2] = None;
    world.set(no_pulse);
    let v = wait_obstacles(&mut watch, "a sensor without a pulse", |v| {
        v["sensors"][2]["validity"] == "error"
    });
    assert!(flags(&v).contains(&"degraded".to_string()), "{v}");
    assert_eq!(
        levels(&v),
        ["clear", "clear", "clear"],
        "sensor 1 still sees the centre: {v}"
    );

    // The bridge goes silent: frames keep coming, one per trigger, and the sensors go stale.
    world.set(Scene {
        silent: true,
        ..world.scene()
    });
    let first = wait_obstacles(&mut watch, "a silent bridge", |v| {
        v["sensors"]
            .as_array()
            .is_some_and(|s| s.iter().all(|s| s["validity"] == "stale"))
    });
    assert!(flags(&first).contains(&"missing".to_string()), "{first}");
    assert!(flags(&first).contains(&"degraded".to_string()), "{first}");
    assert_eq!(first["missing"], serde_json::json!([0, 1, 2, 3]), "{first}");
    let cycle = first["cycle"].as_u64().unwrap_or(0);
    let later = wait_obstacles(&mut watch, "frames while silent", |v| {
        v["cycle"].as_u64() >= Some(cycle + 2)
    });
    assert!(later["sensors"][0]["age_ns"].as_u64() > first["sensors"][0]["age_ns"].as_u64());
    drop(world);
    // One trigger per cycle: at least one for every frame seen.
    assert!(u64::from(*triggers.lock().unwrap()) >= cycle, "triggers");
}

#[test]
fn a_bridge_that_disagrees_with_the_config_is_named_on_devices() {
    let scratch = Scratch::new("sonar-bridge-mode");
    let pty = Pty::open();
    let link = scratch.dir.join("sonar-bridge");
    link_to(&link, &pty);
    let cfg = bridge_config(&scratch, &link);
    let _daemon = start_daemon(&cfg);
    let mut watch = start_ctl(&cfg, &["watch", "devices", "--format", "json"]);
    // The firmware runs a constant loop of three sensors; the configuration commands four.
    let scene = Scene {
        status: "SBS,1,L,3",
        ..Scene::nothing()
    };
    let _world = bridge_world(pty, Arc::new(Mutex::new(0)), scene);
    let dev = json(&watch.wait_for(WAIT, "the bridge's status refused", |l| {
        json(l)["devices"][0]["last_error"]
            .as_str()
            .is_some_and(|e| e.contains("mode"))
    }));
    let error = dev["devices"][0]["last_error"].as_str().unwrap_or_default();
    assert!(error.starts_with(link.to_str().unwrap()), "{dev}");
    assert!(
        error.contains("ConstantLoop") && error.contains("Commanded"),
        "{dev}"
    );
}
