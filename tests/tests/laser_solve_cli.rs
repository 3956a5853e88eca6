//! `umbrad laser-solve`: the real binary on the shipped images, checked against the recorded
//! reports in daemon/tests/data/laser/expected.json.

use std::path::PathBuf;
use std::process::Command;

use umbra_tests::{binary, json};

fn data() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../daemon/tests/data/laser")
}

#[test]
fn laser_solve_prints_one_report_per_image_matching_the_recorded_ones() {
    let expected = json(&std::fs::read_to_string(data().join("expected.json")).unwrap());
    let rig = data().join(expected["rig"].as_str().unwrap());
    let cases = expected["images"].as_array().unwrap();
    let files: Vec<PathBuf> = cases
        .iter()
        .map(|c| data().join(c["file"].as_str().unwrap()))
        .collect();
    let out = Command::new(binary("umbrad"))
        .arg("laser-solve")
        .arg("--rig")
        .arg(&rig)
        .args(&files)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(json)
        .collect();
    assert_eq!(lines.len(), cases.len());
    for ((line, case), file) in lines.iter().zip(cases).zip(&files) {
        let want = &case["report"];
        assert_eq!(line["image"], file.display().to_string());
        assert_eq!(line["ok"], want["ok"], "{file:?}");
        assert_eq!(line["reason"], want["reason"], "{file:?}");
        for key in [
            "distance_mm",
            "perpendicular_mm",
            "theta_x_deg",
            "theta_y_deg",
        ] {
            match (line[key].as_f64(), want[key].as_f64()) {
                (Some(got), Some(w)) => {
                    assert!((got - w).abs() < 1e-6, "{file:?} {key}: {got} vs {w}")
                }
                (got, w) => assert_eq!(got, w, "{file:?} {key}"),
            }
        }
        let keys: Vec<&str> = line
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        for key in [
            "image",
            "ok",
            "reason",
            "distance_mm",
            "perpendicular_mm",
            "normal",
            "theta_x_deg",
            "theta_y_deg",
            "sigma_distance_mm",
            "sigma_theta_x_deg",
            "sigma_theta_y_deg",
            "spots",
        ] {
            assert!(keys.contains(&key), "{key} missing from {line}");
        }
        if want["ok"] == true {
            let spot = &line["spots"][0];
            assert!(spot["laser"].is_u64() && spot["u"].is_f64() && spot["point_mm"].is_array());
        }
    }
}

#[test]
fn laser_solve_reports_unreadable_images_and_bad_rigs() {
    let scratch = umbra_tests::Scratch::new("lasercli");
    let garbage = scratch.write("garbage.png", "not an image");
    let rig = data().join("rig-640x360.toml");
    let out = Command::new(binary("umbrad"))
        .args(["laser-solve", "--rig"])
        .arg(&rig)
        .arg(&garbage)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let line = json(String::from_utf8_lossy(&out.stdout).trim());
    assert_eq!(line["ok"], false);
    assert_eq!(line["reason"], "unreadable_image");

    let bad_rig = scratch.write("rig.toml", "[camera]\nwidth = 640\n");
    let out = Command::new(binary("umbrad"))
        .args(["laser-solve", "--rig"])
        .arg(&bad_rig)
        .arg(&garbage)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(78));
    assert!(String::from_utf8_lossy(&out.stderr).contains("rig.toml"));
}
