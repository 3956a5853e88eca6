//! Writes the laser test images (rendered by `umbrad::laser::synth` for the rig in
//! tests/data/laser/rig-640x360.toml) and `expected.json`, what `solve_image_file` reports for
//! each, beside the pose it was rendered at; and `view-observer.png`, what the observing camera
//! of observer-640x360.toml sees of `plane-2m.png`'s spots from its mount (the objective view),
//! with both cameras' mounts and what `locate_image_pair` reports. Deterministic: rerunning
//! rewrites the same files.
//!
//! `cargo run -p umbrad --example laser_testdata -- daemon/tests/data/laser`

use std::path::PathBuf;

use anyhow::Context;
use umbrad::body::{BodyPose, Mount};
use umbrad::laser::image_file::locate_image_pair;
use umbrad::laser::image_file::write_image;
use umbrad::laser::synth::{gray_to_rgb, render, render_observer, PlanePose, SceneSettings};
use umbrad::laser::view::mounted_pose;
use umbrad::laser::{read_image, solve_image_file, Detector, Rig};

/// The mounts of the objective view's pair: the camera with lasers 0.5 m up, looking ahead;
/// the observer 0.35 m to its right, turned 10° left toward the spots.
const SUBJECT_MOUNT: Mount = Mount {
    x_m: 0.3,
    y_m: 0.0,
    z_m: 0.5,
    roll_deg: 0.0,
    pitch_deg: 0.0,
    yaw_deg: 0.0,
};
const OBSERVER_MOUNT: Mount = Mount {
    x_m: 0.3,
    y_m: -0.35,
    z_m: 0.5,
    roll_deg: 0.0,
    pitch_deg: 0.0,
    yaw_deg: 10.0,
};

/// (file, distance mm, θx°, θy°, seed, RGB)
const IMAGES: [(&str, f64, f64, f64, u64, bool); 3] = [
    ("plane-2m.png", 2000.0, 10.0, -15.0, 21, false),
    ("plane-4m.pgm", 4000.0, -20.0, 25.0, 22, false),
    ("grazing-rgb.png", 1500.0, 78.0, 0.0, 23, true),
];

fn main() -> anyhow::Result<()> {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .context("usage: laser_testdata DIR")?,
    );
    let rig = Rig::load(&dir.join("rig-640x360.toml"))?;
    let settings = SceneSettings {
        clutter_spots: 4,
        clutter_disks: 2,
        ..SceneSettings::default()
    };
    let mut entries = Vec::new();
    for (file, d, tx, ty, seed, rgb) in IMAGES {
        let pose = PlanePose {
            distance_mm: d,
            theta_x_deg: tx,
            theta_y_deg: ty,
        };
        let scene = render(&rig, &pose, &settings, seed);
        let image = if rgb {
            gray_to_rgb(&scene.image, 0)
        } else {
            scene.image
        };
        let path = dir.join(file);
        write_image(&path, &image)?;
        let mut report = serde_json::to_value(solve_image_file(&rig, &path))?;
        report["image"] = serde_json::Value::String(file.to_string());
        println!("{file}: {}", report);
        entries.push(serde_json::json!({
            "file": file,
            "truth": { "distance_mm": d, "theta_x_deg": tx, "theta_y_deg": ty },
            "report": report,
        }));
    }
    let view = view_pair(&dir, &rig, &settings)?;
    let json = serde_json::to_string_pretty(&serde_json::json!({
        "rig": "rig-640x360.toml",
        "images": entries,
        "view": view,
    }))?;
    std::fs::write(dir.join("expected.json"), json + "\n")?;
    Ok(())
}

/// Renders `view-observer.png` (what the observer sees of `plane-2m.png`'s spots) and returns
/// its entry of `expected.json`.
fn view_pair(
    dir: &std::path::Path,
    rig: &Rig,
    settings: &SceneSettings,
) -> anyhow::Result<serde_json::Value> {
    let (file, d, tx, ty, seed, _) = IMAGES[0];
    let observer = Rig::load(&dir.join("observer-640x360.toml"))?;
    let truth = mounted_pose(
        &BodyPose::from_mount(&SUBJECT_MOUNT),
        &BodyPose::from_mount(&OBSERVER_MOUNT),
    );
    let pose = PlanePose {
        distance_mm: d,
        theta_x_deg: tx,
        theta_y_deg: ty,
    };
    let (scene, _) = render_observer(rig, &pose, &observer.camera, &truth, settings, seed);
    let path = dir.join("view-observer.png");
    write_image(&path, &scene.image)?;
    let subject = read_image(&dir.join(file))?;
    let plane = Detector::new(rig).solve(&subject.as_frame());
    let mut report = serde_json::to_value(locate_image_pair(
        rig,
        Some(&plane),
        file,
        &observer,
        &path,
        Some(&truth),
    ))?;
    report["image"] = serde_json::Value::String("view-observer.png".to_string());
    println!("view-observer.png: {report}");
    Ok(serde_json::json!({
        "file": "view-observer.png",
        "observes": file,
        "observer_rig": "observer-640x360.toml",
        "subject_mount": SUBJECT_MOUNT,
        "observer_mount": OBSERVER_MOUNT,
        "truth": {
            "position_mm": <[f64; 3]>::from(truth.position_mm),
            "rotation_xyzw": truth.quaternion_xyzw(),
        },
        "report": report,
    }))
}
