//! Rig files: the shipped examples load (and show the defaults), and every rig that cannot work
//! is refused with a message naming the key.

use std::path::Path;

use umbrad::laser::{DetectSettings, Rig, RigError, SolveSettings};

const GOOD: &str = r#"
[camera]
width = 1280
height = 720
fx = 1400.0
fy = 1400.0
cx = 646.3
cy = 355.8
distortion = [-0.20, 0.08, 0.0005, -0.0003, 0.0]

[[laser]]
id = 0
origin_mm = [0.3, -150.4, -12.0]
direction = [0.0012, -0.0008, 1.0]

[[laser]]
id = 1
origin_mm = [-130.2, 74.6, -11.7]
direction = [-0.0009, 0.0015, 1.0]

[[laser]]
id = 2
origin_mm = [129.7, 75.3, -12.2]
direction = [0.0014, -0.0011, 1.0]
"#;

fn rigs_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rigs")
}

#[test]
fn example_rigs_load() {
    let five = Rig::load(&rigs_dir().join("example-5beam.toml")).unwrap();
    assert_eq!(five.beams.len(), 5);
    let three = Rig::load(&rigs_dir().join("example-3beam.toml")).unwrap();
    assert_eq!(three.beams.len(), 3);
    for b in five.beams.iter().chain(&three.beams) {
        let n: f64 = b.direction.iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-12);
        assert!(
            b.baseline_mm() > 140.0 && b.baseline_mm() < 160.0,
            "{}",
            b.baseline_mm()
        );
    }
    assert_eq!(
        five.beam(3).map(|b| b.origin_mm),
        Some([88.5, 121.2, -12.1])
    );
}

#[test]
fn example_5beam_spells_out_the_defaults() {
    // docs/laser.md points at this file for the [detect] and [solve] keys: keep it equal to them.
    let five = Rig::load(&rigs_dir().join("example-5beam.toml")).unwrap();
    assert_eq!(five.detect, DetectSettings::default());
    assert_eq!(five.solve, SolveSettings::default());
    let text = std::fs::read_to_string(rigs_dir().join("example-5beam.toml")).unwrap();
    let detect = toml::to_string(&DetectSettings::default()).unwrap();
    for line in detect.lines() {
        let key = line.split('=').next().unwrap().trim();
        assert!(
            text.contains(&format!("\n{key} = ")),
            "example-5beam.toml lacks detect.{key}"
        );
    }
}

fn with(edit: impl Fn(String) -> String) -> Result<Rig, RigError> {
    Rig::parse(&edit(GOOD.to_string()), "test.toml")
}

fn invalid(edit: impl Fn(String) -> String, key: &str, words: &str) {
    match with(edit) {
        Err(e @ RigError::Invalid { .. }) => {
            assert_eq!(e.key(), Some(key), "{e}");
            let text = e.to_string();
            assert!(text.contains(words), "{text}");
            assert!(text.starts_with("test.toml"), "{text}");
        }
        other => panic!("expected an invalid {key}, got {other:?}"),
    }
}

fn parse_error(edit: impl Fn(String) -> String, words: &[&str]) {
    match with(edit) {
        Err(e @ RigError::Parse { .. }) => {
            let text = e.to_string();
            for w in words {
                assert!(text.contains(w), "{text}");
            }
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn the_good_rig_is_good() {
    let rig = with(|s| s).unwrap();
    assert_eq!(rig.detect, DetectSettings::default());
}

#[test]
fn unknown_and_missing_keys_are_named() {
    parse_error(
        |s| s.replace("fx = 1400.0", "fx = 1400.0\nfocal = 3.0"),
        &["focal", "line"],
    );
    parse_error(|s| s.replace("fx = 1400.0\n", ""), &["fx"]);
    parse_error(
        |s| s.replace("id = 1\n", "id = 1\ncolour = \"red\"\n"),
        &["colour"],
    );
    parse_error(|s| s + "\n[detect]\nband = 3\n", &["band"]);
    parse_error(|s| s + "\n[solve]\nsigma = 3\n", &["sigma"]);
    parse_error(
        |s| s + "\n[detect]\nchannel = \"infrared\"\n",
        &["infrared"],
    );
    parse_error(|s| s + "\n[extra]\n", &["extra"]);
    parse_error(
        |s| {
            s.replace(
                "distortion = [-0.20, 0.08, 0.0005, -0.0003, 0.0]",
                "distortion = [-0.20, 0.08]",
            )
        },
        &["distortion"],
    );
}

#[test]
fn beam_problems_are_refused() {
    let drop_last = |s: String| s[..s.rfind("[[laser]]").unwrap()].to_string();
    invalid(drop_last, "laser", "at least 3 beams");
    invalid(
        |s| s.replace("id = 2", "id = 0"),
        "laser[2].id",
        "also laser[0]'s",
    );
    invalid(
        |s| s.replace("[0.3, -150.4, -12.0]", "[0.3, 0.5, -12.0]"),
        "laser[0].origin_mm",
        "projection centre",
    );
    invalid(
        |s| s.replace("[0.0012, -0.0008, 1.0]", "[0.0, 0.0, 0.0]"),
        "laser[0].direction",
        "zero",
    );
    invalid(
        |s| s.replace("[0.0012, -0.0008, 1.0]", "[0.0, 0.1, -1.0]"),
        "laser[0].direction",
        "forward",
    );
    invalid(
        |s| s.replace("[0.0012, -0.0008, 1.0]", "[0.0, 0.0, -1.0]"),
        "laser[0].direction",
        "forward",
    );
    invalid(
        |s| s.replace("[0.0012, -0.0008, 1.0]", "[1.0, 0.0, 0.5]"),
        "laser[0].direction",
        "optical axis",
    );
    // Collinear seen along the axis: every origin on the line y = 75 mm.
    invalid(
        |s| {
            s.replace("[0.3, -150.4, -12.0]", "[0.3, 75.0, -12.0]")
                .replace("[-130.2, 74.6, -11.7]", "[-130.2, 75.0, -11.7]")
                .replace("[129.7, 75.3, -12.2]", "[129.7, 75.0, -12.2]")
        },
        "laser",
        "collinear",
    );
    // Two beams on one image line: same direction from the lens at 150 and 75 mm.
    invalid(
        |s| {
            s.replace("[-130.2, 74.6, -11.7]", "[0.2, -75.0, -11.7]")
                .replace("[-0.0009, 0.0015, 1.0]", "[0.0012, -0.0008, 1.0]")
        },
        "laser[1].origin_mm",
        "confused",
    );
    // A beam whose far spot leaves the image.
    invalid(
        |s| s.replace("[0.0012, -0.0008, 1.0]", "[0.0, -0.5, 1.0]"),
        "laser[0]",
        "outside the image",
    );
}

#[test]
fn laser_errors_carry_the_line() {
    let e = with(|s| s.replace("id = 2", "id = 0")).unwrap_err();
    let line = GOOD.lines().position(|l| l.contains("[129.7")).unwrap();
    // The table of laser[2] starts a couple of lines above its origin.
    let text = e.to_string();
    let shown: usize = text.split(':').nth(1).unwrap().parse().unwrap();
    assert!(
        shown + 3 >= line && shown <= line + 1,
        "{text} (origin on line {})",
        line + 1
    );
}

#[test]
fn camera_problems_are_refused() {
    invalid(
        |s| s.replace("fx = 1400.0", "fx = -5.0"),
        "camera.fx",
        "focal length",
    );
    invalid(
        |s| s.replace("fy = 1400.0", "fy = 400.0"),
        "camera.fy",
        "square",
    );
    invalid(
        |s| s.replace("cx = 646.3", "cx = 2000.0"),
        "camera.cx",
        "outside",
    );
    invalid(
        |s| s.replace("cy = 355.8", "cy = -1.0"),
        "camera.cy",
        "outside",
    );
    invalid(
        |s| s.replace("width = 1280", "width = 0"),
        "camera.width",
        "1..=32768",
    );
    invalid(
        |s| {
            s.replace(
                "[-0.20, 0.08, 0.0005, -0.0003, 0.0]",
                "[-2.0, 0.0, 0.0, 0.0, 0.0]",
            )
        },
        "camera.distortion",
        "folds back",
    );
    invalid(
        |s| {
            s.replace(
                "[-0.20, 0.08, 0.0005, -0.0003, 0.0]",
                "[-0.20, 0.08, 0.0005, -0.0003, nan]",
            )
        },
        "camera.distortion",
        "finite",
    );
}

#[test]
fn settings_problems_are_refused() {
    invalid(
        |s| s + "[detect]\nwindow_px = 10\n",
        "detect.window_px",
        "odd",
    );
    invalid(
        |s| s + "[detect]\nnear_mm = 3000.0\nfar_mm = 2000.0\n",
        "detect.far_mm",
        "exceed",
    );
    invalid(|s| s + "[detect]\nband_px = 0\n", "detect.band_px", "1..=8");
    invalid(
        |s| s + "[detect]\nmin_area_px = 50\nmax_area_px = 40\n",
        "detect.max_area_px",
        "min < max",
    );
    invalid(
        |s| s + "[detect]\nmin_peak_dn = 0\n",
        "detect.min_peak_dn",
        "1..=254",
    );
    invalid(
        |s| s + "[detect]\nshot_noise_gain = -0.1\n",
        "detect.shot_noise_gain",
        "0..=100",
    );
    invalid(
        |s| s + "[detect]\nmax_line_offset_px = 9.0\n",
        "detect.max_line_offset_px",
        "half the window",
    );
    invalid(
        |s| s + "[solve]\nmax_incidence_deg = 90.0\n",
        "solve.max_incidence_deg",
        "(0, 90)",
    );
    invalid(
        |s| s + "[solve]\noutlier_sigma = 0.5\n",
        "solve.outlier_sigma",
        "at least 1",
    );
}

#[test]
fn missing_file_is_named() {
    let e = Rig::load(Path::new("/nonexistent/rig.toml")).unwrap_err();
    assert!(matches!(e, RigError::Io { .. }));
    assert!(e.to_string().contains("/nonexistent/rig.toml"));
}
