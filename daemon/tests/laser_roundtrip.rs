//! Pose round trips through the laser pipeline: exact spot centres projected analytically give
//! the pose back to 1e-6, and rendered frames (noise, texture, clutter, distortion) give it back
//! within a few sigmas of the reported uncertainty, in every input format.

use std::path::Path;

use umbrad::laser::synth::{
    exact_spots, gray_to_rgb, gray_to_yuyv, render, render_pair, PlanePose, SceneSettings,
};
use umbrad::laser::{solve, Channel, Detector, Rig};

fn rig(name: &str) -> Rig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config/rigs")
        .join(name);
    Rig::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn poses() -> Vec<PlanePose> {
    let mut out = Vec::new();
    for &d in &[600.0, 1000.0, 2500.0, 4000.0, 7000.0] {
        for &(tx, ty) in &[
            (0.0, 0.0),
            (30.0, 0.0),
            (0.0, -30.0),
            (-25.0, 20.0),
            (15.0, 28.0),
        ] {
            out.push(PlanePose {
                distance_mm: d,
                theta_x_deg: tx,
                theta_y_deg: ty,
            });
        }
    }
    out
}

#[test]
fn exact_spots_recover_the_pose() {
    for name in ["example-5beam.toml", "example-3beam.toml"] {
        let rig = rig(name);
        for pose in poses() {
            let spots = exact_spots(&rig, &pose);
            if spots.len() < 3 {
                continue;
            }
            let sol = solve(&rig, &spots).unwrap_or_else(|r| panic!("{name} {pose:?}: {r}"));
            let n = pose.normal();
            assert!(
                (sol.distance_mm - pose.distance_mm).abs() < 1e-6,
                "{name} {pose:?}: {sol:?}"
            );
            assert!((sol.perpendicular_mm - pose.perpendicular_mm()).abs() < 1e-6);
            assert!(
                (sol.theta_x_deg - pose.theta_x_deg).abs() < 1e-6,
                "{name} {pose:?}: {sol:?}"
            );
            assert!((sol.theta_y_deg - pose.theta_y_deg).abs() < 1e-6);
            for (got, want) in sol.normal.iter().zip(n) {
                assert!((got - want).abs() < 1e-9);
            }
            assert!(sol
                .spots
                .iter()
                .all(|s| s.inlier && s.residual_mm.abs() < 1e-6));
            assert!(sol.sigma_distance_mm > 0.0 && sol.sigma_theta_x_deg > 0.0);
        }
    }
}

#[test]
fn exact_spots_cover_every_beam_at_working_range() {
    let rig = rig("example-5beam.toml");
    for pose in poses().into_iter().filter(|p| p.distance_mm >= 1000.0) {
        assert_eq!(exact_spots(&rig, &pose).len(), 5, "{pose:?}");
    }
}

fn check(rig: &Rig, pose: &PlanePose, sol: &umbrad::laser::PlaneSolution, what: &str) {
    // Generous: 6σ of the reported uncertainty plus a small floor.
    let dz = (sol.distance_mm - pose.distance_mm).abs();
    assert!(
        dz < 6.0 * sol.sigma_distance_mm + 0.5,
        "{what} {pose:?}: distance off by {dz:.2} mm (σ {:.2})",
        sol.sigma_distance_mm
    );
    let dtx = (sol.theta_x_deg - pose.theta_x_deg).abs();
    let dty = (sol.theta_y_deg - pose.theta_y_deg).abs();
    assert!(
        dtx < 6.0 * sol.sigma_theta_x_deg + 0.05,
        "{what} {pose:?}: θx off by {dtx:.3}° (σ {:.3})",
        sol.sigma_theta_x_deg
    );
    assert!(
        dty < 6.0 * sol.sigma_theta_y_deg + 0.05,
        "{what} {pose:?}: θy off by {dty:.3}° (σ {:.3})",
        sol.sigma_theta_y_deg
    );
    assert_eq!(sol.spots.len(), rig.beams.len(), "{what}");
}

#[test]
fn rendered_frames_recover_the_pose() {
    let rig = rig("example-5beam.toml");
    let settings = SceneSettings::default();
    let mut detector = Detector::new(&rig);
    for (i, pose) in poses()
        .into_iter()
        .filter(|p| p.distance_mm >= 1000.0)
        .enumerate()
    {
        let scene = render(&rig, &pose, &settings, 100 + i as u64);
        detector.reset_tracking();
        let sol = detector
            .solve(&scene.image.as_frame())
            .unwrap_or_else(|r| panic!("{pose:?}: {r}"));
        check(&rig, &pose, &sol, "gray");
        // The same frame again: tracking finds the same spots.
        let again = detector
            .solve(&scene.image.as_frame())
            .unwrap_or_else(|r| panic!("{pose:?}: {r}"));
        assert_eq!(again.distance_mm, sol.distance_mm);
    }
}

#[test]
fn yuyv_rgb_and_laser_off_frames_agree_with_gray() {
    let rig5 = rig("example-5beam.toml");
    let pose = PlanePose {
        distance_mm: 3000.0,
        theta_x_deg: 12.0,
        theta_y_deg: -8.0,
    };
    let (scene, off) = render_pair(&rig5, &pose, &SceneSettings::default(), 5);
    let mut detector = Detector::new(&rig5);
    let gray = detector.solve(&scene.image.as_frame()).unwrap();
    let yuyv_image = gray_to_yuyv(&scene.image);
    detector.reset_tracking();
    let yuyv = detector.solve(&yuyv_image.as_frame()).unwrap();
    assert_eq!(yuyv, gray);

    let mut red_rig = rig5.clone();
    red_rig.detect.channel = Channel::Red;
    let rgb_image = gray_to_rgb(&scene.image, 0);
    let rgb = Detector::new(&red_rig)
        .solve(&rgb_image.as_frame())
        .unwrap();
    assert_eq!(rgb, gray);

    let paired = Detector::new(&rig5)
        .solve_with_laser_off(&scene.image.as_frame(), &off.as_frame())
        .unwrap();
    check(&rig5, &pose, &paired, "laser-off");
}

/// The camera's shot noise widens each spot's reported σ and moves no centre (the plane moves
/// a little: the fit's weights change). Nearer spots sit on the rig's σ floor,
/// `min_centroid_sigma_px`, either way. The detector's σ is what is tested: without the frame's
/// noise floor from the offsets across the lines, which would take up what the model leaves.
#[test]
fn shot_noise_widens_the_reported_sigma_only() {
    let mut quiet = rig("example-5beam.toml");
    quiet.solve.across_line_noise = false;
    let mut noisy = quiet.clone();
    noisy.detect.shot_noise_gain = 0.05;
    let settings = SceneSettings::default();
    for (i, &d) in [2000.0, 4000.0].iter().enumerate() {
        let pose = PlanePose {
            distance_mm: d,
            theta_x_deg: 10.0,
            theta_y_deg: -5.0,
        };
        let scene = render(&quiet, &pose, &settings, 40 + i as u64);
        let a = Detector::new(&quiet)
            .solve(&scene.image.as_frame())
            .unwrap();
        let b = Detector::new(&noisy)
            .solve(&scene.image.as_frame())
            .unwrap();
        assert!((a.distance_mm - b.distance_mm).abs() < 0.2 * a.sigma_distance_mm);
        // At 2 m every spot is on the floor: the σ does not move there.
        if d == 4000.0 {
            assert!(b.sigma_distance_mm > a.sigma_distance_mm, "{d}");
        } else {
            assert!(b.sigma_distance_mm >= a.sigma_distance_mm, "{d}");
        }
        for (sa, sb) in a.spots.iter().zip(&b.spots) {
            assert_eq!((sa.laser, sa.u, sa.v), (sb.laser, sb.u, sb.v));
            let ratio = sb.sigma_px / sa.sigma_px;
            // Off the floor (all of them at 4 m) the signal's variance adds a few percent to
            // the background's at these spot brightnesses.
            let low = if d == 4000.0 { 1.01 } else { 1.0 };
            assert!((low..1.2).contains(&ratio), "{d} mm, {sa:?} -> {sb:?}");
        }
    }
}
