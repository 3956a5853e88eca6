//! `solve_image_file` on the shipped images (tests/data/laser, rendered by
//! `examples/laser_testdata.rs`) gives the recorded reports, which agree with the poses the
//! images were rendered at; unreadable files are reported, not fatal.

use std::path::{Path, PathBuf};

use serde_json::Value;
use umbrad::laser::image_file::{decode_image, encode_pgm};
use umbrad::laser::{read_image, solve_image_file, PixelFormat, Rig};

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/laser")
}

fn expected() -> Value {
    let text = std::fs::read_to_string(dir().join("expected.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn close(a: &Value, b: &Value, path: &str) {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (x - y).abs() <= 1e-6 * (1.0 + y.abs()),
                "{path}: {x} != {y}"
            );
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{path}");
            for (i, (x, y)) in x.iter().zip(y).enumerate() {
                close(x, y, &format!("{path}[{i}]"));
            }
        }
        (Value::Object(x), Value::Object(y)) => {
            assert_eq!(
                x.keys().collect::<Vec<_>>(),
                y.keys().collect::<Vec<_>>(),
                "{path}"
            );
            for (k, v) in x {
                close(v, &y[k], &format!("{path}.{k}"));
            }
        }
        _ => assert_eq!(a, b, "{path}"),
    }
}

#[test]
fn shipped_images_give_the_recorded_reports() {
    let exp = expected();
    let rig = Rig::load(&dir().join(exp["rig"].as_str().unwrap())).unwrap();
    let images = exp["images"].as_array().unwrap();
    assert_eq!(images.len(), 3);
    for entry in images {
        let file = entry["file"].as_str().unwrap();
        let path = dir().join(file);
        let mut report = serde_json::to_value(solve_image_file(&rig, &path)).unwrap();
        assert_eq!(report["image"], Value::String(path.display().to_string()));
        report["image"] = Value::String(file.to_string());
        close(&report, &entry["report"], file);

        // And the recorded answers are right: within 5σ of the rendered pose.
        let truth = &entry["truth"];
        if report["ok"] == Value::Bool(true) {
            for (key, sigma) in [
                ("distance_mm", "sigma_distance_mm"),
                ("theta_x_deg", "sigma_theta_x_deg"),
                ("theta_y_deg", "sigma_theta_y_deg"),
            ] {
                let got = report[key].as_f64().unwrap();
                let want = truth[key].as_f64().unwrap();
                let s = report[sigma].as_f64().unwrap();
                assert!(
                    (got - want).abs() < 5.0 * s,
                    "{file}: {key} {got} vs {want} (σ {s})"
                );
            }
            assert_eq!(report["spots"].as_array().unwrap().len(), 5);
        }
    }
}

#[test]
fn shipped_images_cover_pgm_png_gray_and_rgb() {
    let pgm = read_image(&dir().join("plane-4m.pgm")).unwrap();
    assert_eq!(
        (pgm.width, pgm.height, pgm.format),
        (640, 360, PixelFormat::Gray8)
    );
    let gray = read_image(&dir().join("plane-2m.png")).unwrap();
    assert_eq!(gray.format, PixelFormat::Gray8);
    let rgb = read_image(&dir().join("grazing-rgb.png")).unwrap();
    assert_eq!(
        (rgb.format, rgb.data.len()),
        (PixelFormat::Rgb8, 640 * 360 * 3)
    );
    // PGM written back reads the same.
    assert_eq!(decode_image(&encode_pgm(&pgm).unwrap()).unwrap(), pgm);
}

#[test]
fn a_refused_image_names_its_reason() {
    let exp = expected();
    let rig = Rig::load(&dir().join("rig-640x360.toml")).unwrap();
    let r = solve_image_file(&rig, &dir().join("grazing-rgb.png"));
    assert!(!r.ok);
    assert_eq!(r.reason.as_deref(), Some("grazing_incidence"));
    assert!(r.distance_mm.is_none() && r.normal.is_none());
    assert_eq!(r.spots.len(), 5);
    assert!(exp["images"][2]["report"]["distance_mm"].is_null());
}

#[test]
fn unreadable_files_are_reported() {
    let rig = Rig::load(&dir().join("rig-640x360.toml")).unwrap();
    let missing = solve_image_file(&rig, &dir().join("no-such-image.png"));
    assert!(!missing.ok);
    assert_eq!(missing.reason.as_deref(), Some("unreadable_image"));
    assert!(missing.error.unwrap().contains("no-such-image.png"));
    // A rig file is no image.
    let not_image = solve_image_file(&rig, &dir().join("rig-640x360.toml"));
    assert_eq!(not_image.reason.as_deref(), Some("unreadable_image"));
    // An image of another size than the rig's camera is refused as such.
    let other =
        Rig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rigs/example-5beam.toml"))
            .unwrap();
    let r = solve_image_file(&other, &dir().join("plane-2m.png"));
    assert_eq!(r.reason.as_deref(), Some("frame_size_mismatch"));
}
