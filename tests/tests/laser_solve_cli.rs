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

/// `laser-solve` for an image pair: the observed camera's report, then the observer's pose,
/// matching expected.json's and, within its reported σ, the true pose; without a prior every
/// matching is tried and gives the same pose.
#[test]
fn laser_solve_locates_an_observer_from_an_image_pair() {
    let expected = json(&std::fs::read_to_string(data().join("expected.json")).unwrap());
    let view = &expected["view"];
    let truth = &view["truth"];
    let prior: Vec<String> = truth["position_mm"]
        .as_array()
        .unwrap()
        .iter()
        .chain(truth["rotation_xyzw"].as_array().unwrap())
        .map(|v| v.to_string())
        .collect();
    for with_prior in [true, false] {
        let mut cmd = Command::new(binary("umbrad"));
        cmd.arg("laser-solve")
            .arg("--rig")
            .arg(data().join("rig-640x360.toml"))
            .arg(data().join(view["observes"].as_str().unwrap()))
            .arg("--observer-rig")
            .arg(data().join(view["observer_rig"].as_str().unwrap()))
            .arg("--observer-image")
            .arg(data().join("view-observer.png"));
        if with_prior {
            cmd.arg("--observer-prior").arg(prior.join(","));
        }
        let out = cmd.output().unwrap();
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(json)
            .collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(lines[0]["ok"], true);
        let v = &lines[1];
        assert_eq!(v["ok"], true, "{v}");
        assert_eq!(v["matches"].as_array().map(Vec::len), Some(5), "{v}");
        for i in 0..3 {
            let got = v["position_mm"][i].as_f64().unwrap();
            let want = view["report"]["position_mm"][i].as_f64().unwrap();
            assert!(
                (got - want).abs() < 1e-6,
                "axis {i}: {got} vs recorded {want}"
            );
            let sigma = v["sigma_position_mm"][i].as_f64().unwrap();
            let true_mm = truth["position_mm"][i].as_f64().unwrap();
            assert!(
                (got - true_mm).abs() < 5.0 * sigma + 0.5,
                "axis {i}: {got} vs {true_mm}"
            );
        }
        assert_eq!(v["covariance"].as_array().map(Vec::len), Some(36));
    }
}

#[test]
fn laser_solve_refuses_a_bad_observer_prior_or_rig() {
    let view_args = |prior: &str| {
        let mut cmd = Command::new(binary("umbrad"));
        cmd.arg("laser-solve")
            .arg("--rig")
            .arg(data().join("rig-640x360.toml"))
            .arg(data().join("plane-2m.png"))
            .arg("--observer-rig")
            .arg(data().join("observer-640x360.toml"))
            .arg("--observer-image")
            .arg(data().join("view-observer.png"))
            .args(["--observer-prior", prior]);
        cmd.output().unwrap()
    };
    let out = view_args("1,2,3");
    assert_eq!(out.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--observer-prior"));
    let out = view_args("0,0,0,0,0,0,2");
    assert_eq!(out.status.code(), Some(64));
    // The observer's rig must have no lasers.
    let out = Command::new(binary("umbrad"))
        .arg("laser-solve")
        .arg("--rig")
        .arg(data().join("rig-640x360.toml"))
        .arg(data().join("plane-2m.png"))
        .arg("--observer-rig")
        .arg(data().join("rig-640x360.toml"))
        .arg("--observer-image")
        .arg(data().join("view-observer.png"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(78));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no lasers"));
}
