//! Laser end to end: the real `umbrad` with cameras, and a real subscriber in another process
//! (`umbractl watch laser --format json`). A files camera replays the shipped test images; a
//! bus camera gets the same images from another process on the `frames` topic
//! (`umbra-frame-pub`). Both must show the distances and angles of
//! `daemon/tests/data/laser/expected.json`, and the grazing image's refusal.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::Value;
use umbra_tests::{binary, json, run_ctl, start_ctl, start_daemon, Proc, Scratch};

const WAIT: Duration = Duration::from_secs(15);

fn laser_data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../daemon/tests/data/laser")
}

const IMAGES: [&str; 3] = ["plane-2m.png", "plane-4m.pgm", "grazing-rgb.png"];

/// expected.json's report of an image.
fn expected(image: &str) -> Value {
    let text = std::fs::read_to_string(laser_data().join("expected.json")).expect("expected.json");
    let all: Value = serde_json::from_str(&text).expect("expected.json is JSON");
    all["images"]
        .as_array()
        .expect("images")
        .iter()
        .find(|i| i["file"] == image)
        .map(|i| i["report"].clone())
        .expect("image in expected.json")
}

fn camera_toml(id: u32, name: &str, source: &str) -> String {
    let rig = laser_data().join("rig-640x360.toml");
    let mut text = format!(
        "\n[[camera]]\nid = {id}\nname = \"{name}\"\nrig = \"{}\"\nsource = \"{source}\"\n",
        rig.display()
    );
    if source == "files" {
        let files: Vec<String> = IMAGES
            .iter()
            .map(|i| format!("\"{}\"", laser_data().join(i).display()))
            .collect();
        text.push_str(&format!("files = [{}]\nfps = 20.0\n", files.join(", ")));
    }
    text
}

fn close(a: &Value, b: &Value, tolerance: f64) -> bool {
    match (a.as_f64(), b.as_f64()) {
        (Some(a), Some(b)) => (a - b).abs() <= tolerance,
        _ => false,
    }
}

/// Waits until `watch` has shown, for camera `id`, an observation matching every image: the
/// two planes within 0.5 mm and 0.05° of expected.json, and the grazing refusal.
fn sees_every_image(watch: &mut Proc, id: u32) {
    for image in IMAGES {
        let want = expected(image);
        let what = format!("camera {id}: {image}");
        let line = watch.wait_for(WAIT, &what, |l| {
            let v = json(l);
            if v["topic"] != "laser" || v["camera_id"] != id {
                return false;
            }
            if want["ok"] == true {
                v["ok"] == true
                    && close(&v["distance_mm"], &want["distance_mm"], 0.5)
                    && close(&v["theta_x_deg"], &want["theta_x_deg"], 0.05)
                    && close(&v["theta_y_deg"], &want["theta_y_deg"], 0.05)
            } else {
                v["ok"] == false && v["refusal"] == want["reason"]
            }
        });
        let v = json(&line);
        assert_eq!(
            v["spots"].as_array().map(Vec::len),
            want["spots"].as_array().map(Vec::len),
            "{line}"
        );
        if want["ok"] == true {
            assert!(v["processing_ns"].as_u64().is_some_and(|n| n > 0), "{line}");
            assert!(v["spots"][0]["point_mm"][2].as_f64().is_some(), "{line}");
            // No mount: the body frame is the camera's, axes renamed (z forward is x, ...).
            let n = |i: usize| v["normal"][i].as_f64().unwrap();
            let body = |i: usize| v["body_normal"][i].as_f64().unwrap();
            assert_eq!([body(0), body(1), body(2)], [n(2), -n(0), -n(1)], "{line}");
            assert_eq!(v["body_perpendicular_mm"], v["perpendicular_mm"], "{line}");
        } else {
            assert!(v["distance_mm"].is_null(), "{line}");
            assert!(v["body_perpendicular_mm"].is_null(), "{line}");
        }
    }
}

/// The camera's entry on `devices` once its counters show both planes (`sentences_good`) and
/// refusals (`ignored`): counters are reported at most once a second.
fn camera_device(config: &Path, name: &str) -> Value {
    let counted = |camera: &Value, key: &str| camera[key].as_u64().is_some_and(|n| n > 0);
    camera_device_when(config, name, |c| {
        counted(c, "sentences_good") && counted(c, "ignored")
    })
}

/// The camera's entry on `devices` once `ready` holds for it.
fn camera_device_when(config: &Path, name: &str, ready: impl Fn(&Value) -> bool) -> Value {
    let deadline = std::time::Instant::now() + WAIT;
    loop {
        let (code, out, err) = run_ctl(config, &["devices", "--format", "json"]);
        assert_eq!(code, Some(0), "{err}");
        let camera = out
            .lines()
            .map(json)
            .find(|d| d["name"] == name)
            .unwrap_or_else(|| panic!("{name} not on devices: {out}"));
        if ready(&camera) {
            return camera;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "counters never moved: {camera}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn a_files_camera_publishes_every_image_plane_and_refusal() {
    let scratch = Scratch::new("laser-files");
    let config = scratch.write(
        "umbrad.toml",
        &format!("{}{}", scratch.bus_toml(), camera_toml(0, "front", "files")),
    );
    let _daemon = start_daemon(&config);
    let mut watch = start_ctl(&config, &["watch", "laser", "--format", "json"]);
    sees_every_image(&mut watch, 0);

    let camera = camera_device(&config, "front");
    assert_eq!(camera["kind"], "camera", "{camera}");
    assert_eq!(camera["state"], "receiving", "{camera}");
    assert_eq!(
        camera["path"],
        laser_data().display().to_string(),
        "{camera}"
    );
    assert_eq!(camera["malformed"], 0, "{camera}");

    let (code, out, err) = run_ctl(&config, &["status"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        out.lines()
            .any(|l| l.starts_with("laser  #") && l.contains("cam 0")),
        "{out}"
    );
}

#[test]
fn a_bus_camera_reads_frames_another_process_publishes() {
    let scratch = Scratch::new("laser-bus");
    let config = scratch.write(
        "umbrad.toml",
        &format!("{}{}", scratch.bus_toml(), camera_toml(5, "up", "bus")),
    );
    let _daemon = start_daemon(&config);
    let mut watch = start_ctl(&config, &["watch", "laser", "--format", "json"]);
    let images: Vec<String> = IMAGES
        .iter()
        .map(|i| laser_data().join(i).display().to_string())
        .collect();
    let mut args = vec![
        "--config".to_string(),
        config.display().to_string(),
        "--camera".to_string(),
        "5".to_string(),
        "--fps".to_string(),
        "20".to_string(),
    ];
    args.extend(images);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let _publisher = Proc::spawn(&binary("umbra-frame-pub"), &args, false);
    sees_every_image(&mut watch, 5);

    let camera = camera_device(&config, "up");
    assert_eq!(camera["kind"], "camera", "{camera}");
    assert_eq!(camera["state"], "receiving", "{camera}");
    assert_eq!(
        camera["path"],
        laser_data().join("rig-640x360.toml").display().to_string(),
        "{camera}"
    );
    assert_eq!(camera["malformed"], 0, "{camera}");
}

/// A camera process that pulses its lasers flags its laser-off frames; the daemon subtracts
/// each from the laser-on frame after it, and publishes one plane per pair.
#[test]
fn a_bus_cameras_laser_off_frames_are_subtracted() {
    use umbrad::laser::synth::{render_pair, PlanePose, SceneSettings};
    use umbrad::laser::{write_image, Detector, Rig};
    let scratch = Scratch::new("laser-pulsed");
    let rig = Rig::load(&laser_data().join("rig-640x360.toml")).unwrap();
    let pose = PlanePose {
        distance_mm: 5000.0,
        theta_x_deg: 6.0,
        theta_y_deg: -4.0,
    };
    let (on, off) = render_pair(&rig, &pose, &SceneSettings::default(), 21);
    let (on_path, off_path) = (scratch.dir.join("on.png"), scratch.dir.join("off.png"));
    write_image(&on_path, &on.image).unwrap();
    write_image(&off_path, &off).unwrap();
    let paired = Detector::new(&rig)
        .solve_with_laser_off(&on.image.as_frame(), &off.as_frame())
        .unwrap();
    let alone = Detector::new(&rig).solve(&on.image.as_frame()).unwrap();
    assert!((paired.distance_mm - alone.distance_mm).abs() > 1e-3);

    let config = scratch.write(
        "umbrad.toml",
        &format!("{}{}", scratch.bus_toml(), camera_toml(4, "pulsed", "bus")),
    );
    let _daemon = start_daemon(&config);
    let mut watch = start_ctl(&config, &["watch", "laser", "--format", "json"]);
    let args = [
        "--config".to_string(),
        config.display().to_string(),
        "--camera".to_string(),
        "4".to_string(),
        "--fps".to_string(),
        "20".to_string(),
        format!("off:{}", off_path.display()),
        on_path.display().to_string(),
    ];
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let _publisher = Proc::spawn(&binary("umbra-frame-pub"), &args, false);
    // The first laser-on frame may arrive before the publisher has reached the daemon with a
    // laser-off one, and then is solved alone; from the first pair on, every plane is a pair's.
    let is_paired = |v: &Value| {
        v["ok"] == true
            && v["distance_mm"]
                .as_f64()
                .is_some_and(|d| (d - paired.distance_mm).abs() < 1e-6)
    };
    watch.wait_for(WAIT, "a plane from a laser on/off pair", |l| {
        let v = json(l);
        v["topic"] == "laser" && v["camera_id"] == 4 && is_paired(&v)
    });
    for _ in 0..2 {
        watch.mark();
        let line = watch.wait_for(WAIT, "the next plane of camera 4", |l| {
            let v = json(l);
            v["topic"] == "laser" && v["camera_id"] == 4
        });
        assert!(is_paired(&json(&line)), "{line} vs {}", paired.distance_mm);
    }
    // The laser-off frames gave no plane and none was refused.
    let camera = camera_device_when(&config, "pulsed", |c| {
        c["sentences_good"].as_u64() > Some(0)
    });
    assert_eq!(camera["ignored"], 0, "{camera}");
    assert_eq!(camera["malformed"], 0, "{camera}");
}

/// V4L2 cameras that cannot capture — a device that is not there, a node that is no video
/// device — say so on `devices`, and the camera beside them goes on publishing planes.
#[test]
fn v4l2_cameras_that_cannot_capture_say_why_and_others_go_on() {
    let scratch = Scratch::new("laser-v4l2");
    let v4l2 = |id: u32, name: &str, device: &str| {
        format!("{}device = \"{device}\"\n", camera_toml(id, name, "v4l2"))
    };
    let missing = format!("/dev/umbra-test-{}-video0", std::process::id());
    let config = scratch.write(
        "umbrad.toml",
        &format!(
            "{}{}{}{}",
            scratch.bus_toml(),
            v4l2(1, "gone", &missing),
            v4l2(2, "notvideo", "/dev/null"),
            camera_toml(0, "front", "files")
        ),
    );
    let _daemon = start_daemon(&config);
    let mut watch = start_ctl(&config, &["watch", "laser", "--format", "json"]);
    sees_every_image(&mut watch, 0);

    let (code, out, err) = run_ctl(&config, &["devices", "--format", "json"]);
    assert_eq!(code, Some(0), "{err}");
    let devices: Vec<Value> = out.lines().map(json).collect();
    let entry = |name: &str| {
        devices
            .iter()
            .find(|d| d["name"] == name)
            .unwrap_or_else(|| panic!("{name} not on devices: {out}"))
            .clone()
    };
    let gone = entry("gone");
    assert_eq!(gone["kind"], "camera", "{gone}");
    assert_eq!(gone["state"], "absent", "{gone}");
    assert_eq!(gone["path"], missing, "{gone}");
    assert_eq!(
        gone["last_error"],
        format!("open {missing}: No such file or directory (os error 2)"),
        "{gone}"
    );
    let notvideo = entry("notvideo");
    assert_eq!(notvideo["state"], "error", "{notvideo}");
    assert_eq!(
        notvideo["last_error"],
        "/dev/null: VIDIOC_QUERYCAP: Inappropriate ioctl for device (os error 25)",
        "{notvideo}"
    );
    assert_eq!(entry("front")["state"], "receiving");
}

/// expected.json's objective-view entry: the observer's image of plane-2m.png's spots, the
/// two mounts it was rendered from, and the true pose.
fn expected_view() -> Value {
    let text = std::fs::read_to_string(laser_data().join("expected.json")).expect("expected.json");
    let all: Value = serde_json::from_str(&text).expect("expected.json is JSON");
    all["view"].clone()
}

fn mount_toml(m: &Value) -> String {
    let keys = ["x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg"];
    let fields: Vec<String> = keys.iter().map(|k| format!("{k} = {}", m[k])).collect();
    format!("mount = {{ {} }}\n", fields.join(", "))
}

/// The objective view end to end: a files camera with lasers replays plane-2m.png, an observing
/// camera without lasers (`observes = 0`) replays what it sees of those spots; `umbractl watch
/// view` in another process shows the observer's pose relative to the first camera, within
/// its reported covariance of the true one, and in the body frame its mount's; `devices` and
/// `umbractl status` show the observer too.
#[test]
fn an_observing_camera_is_located_from_the_other_cameras_spots() {
    let view = expected_view();
    let scratch = Scratch::new("laser-view");
    let subject = format!(
        "\n[[camera]]\nid = 0\nname = \"lasers\"\nrig = \"{}\"\nsource = \"files\"\nfiles = [\"{}\"]\nfps = 20.0\n{}",
        laser_data().join("rig-640x360.toml").display(),
        laser_data().join("plane-2m.png").display(),
        mount_toml(&view["subject_mount"]),
    );
    let observer = format!(
        "\n[[camera]]\nid = 1\nname = \"observer\"\nrig = \"{}\"\nsource = \"files\"\nfiles = [\"{}\"]\nfps = 20.0\nobserves = 0\n{}",
        laser_data().join(view["observer_rig"].as_str().unwrap()).display(),
        laser_data().join("view-observer.png").display(),
        mount_toml(&view["observer_mount"]),
    );
    let config = scratch.write(
        "umbrad.toml",
        &format!("{}{subject}{observer}", scratch.bus_toml()),
    );
    let _daemon = start_daemon(&config);
    let mut watch = start_ctl(&config, &["watch", "view", "--format", "json"]);
    let truth = |i: usize| view["truth"]["position_mm"][i].as_f64().unwrap();
    // The first frames start from the mounts; those after, from the last pose.
    for prior in ["mounts", "last_pose"] {
        let line = watch.wait_for(WAIT, &format!("a view from {prior}"), |l| {
            let v = json(l);
            v["topic"] == "view" && v["ok"] == true && v["prior"] == prior
        });
        let v = json(&line);
        assert_eq!(
            (v["camera_id"].as_u64(), v["subject_camera_id"].as_u64()),
            (Some(1), Some(0))
        );
        assert_eq!(v["spots_used"], 5, "{line}");
        assert!(v["subject_frame_mono_ns"].as_u64().is_some(), "{line}");
        let cov = |k: usize| v["covariance"][k].as_f64().unwrap();
        for i in 0..3 {
            let got = v["position_mm"][i].as_f64().unwrap();
            let sigma = cov(7 * i).sqrt();
            assert!(
                (got - truth(i)).abs() < 5.0 * sigma + 0.5,
                "axis {i}: {got} vs {} (σ {sigma}): {line}",
                truth(i)
            );
        }
        // In the body frame, the observer is where its mount says (mm).
        let mount = &view["observer_mount"];
        let body = ["x_m", "y_m", "z_m"].map(|k| 1000.0 * mount[k].as_f64().unwrap());
        for (i, want) in body.iter().enumerate() {
            let got = v["body_position_mm"][i].as_f64().unwrap();
            assert!(
                (got - want).abs() < 60.0,
                "body axis {i}: {got} vs {want}: {line}"
            );
        }
    }
    let camera = camera_device_when(&config, "observer", |c| {
        c["sentences_good"].as_u64().is_some_and(|n| n > 0)
    });
    assert_eq!(camera["kind"], "camera", "{camera}");
    assert_eq!(camera["malformed"], 0, "{camera}");
    let (code, out, err) = run_ctl(&config, &["status"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        out.lines()
            .any(|l| l.starts_with("view  #") && l.contains("cam 1 sees cam 0")),
        "{out}"
    );
}
