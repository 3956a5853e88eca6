//! Writes the laser test images (rendered by `umbrad::laser::synth` for the rig in
//! tests/data/laser/rig-640x360.toml) and `expected.json`, what `solve_image_file` reports for
//! each, beside the pose it was rendered at. Deterministic: rerunning rewrites the same files.
//!
//! `cargo run -p umbrad --example laser_testdata -- daemon/tests/data/laser`

use std::path::PathBuf;

use anyhow::Context;
use umbrad::laser::image_file::write_image;
use umbrad::laser::synth::{gray_to_rgb, render, PlanePose, SceneSettings};
use umbrad::laser::{solve_image_file, Rig};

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
    let json = serde_json::to_string_pretty(
        &serde_json::json!({ "rig": "rig-640x360.toml", "images": entries }),
    )?;
    std::fs::write(dir.join("expected.json"), json + "\n")?;
    Ok(())
}
