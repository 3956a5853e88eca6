//! Every degenerate case is refused with its named reason, and the detector rejects what is not
//! a beam's spot (glints, hot pixels, blobs beside the line); with redundancy an outlier spot is
//! dropped and the plane is still right.

use std::path::Path;

use umbrad::laser::synth::{exact_spots, render, PlanePose, SceneSettings};
use umbrad::laser::{
    solve, BeamSpec, DetectSettings, Detector, Frame, Image, PixelFormat, RefusalReason, Rig,
    SolveSettings, SpotObservation,
};

fn rig5() -> Rig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rigs/example-5beam.toml");
    Rig::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn pose(d: f64, tx: f64, ty: f64) -> PlanePose {
    PlanePose {
        distance_mm: d,
        theta_x_deg: tx,
        theta_y_deg: ty,
    }
}

fn refused(rig: &Rig, spots: &[SpotObservation]) -> (RefusalReason, Option<u32>, usize) {
    match solve(rig, spots) {
        Ok(s) => panic!("expected a refusal, got {s:?}"),
        Err(r) => (r.reason, r.laser, r.spots.len()),
    }
}

#[test]
fn codes_are_stable() {
    let expected = [
        (1, "too_few_spots"),
        (2, "collinear_spots"),
        (3, "ray_parallel_to_beam"),
        (4, "plane_behind_camera"),
        (5, "grazing_incidence"),
        (6, "spot_out_of_range"),
        (7, "frame_size_mismatch"),
        (8, "invalid_spot"),
    ];
    assert_eq!(RefusalReason::ALL.len(), expected.len());
    for (r, (code, name)) in RefusalReason::ALL.iter().zip(expected) {
        assert_eq!((r.code(), r.as_str()), (code, name));
        assert_eq!(RefusalReason::from_code(code), Some(*r));
    }
    assert_eq!(RefusalReason::from_code(0), None);
}

#[test]
fn too_few_spots() {
    let rig = rig5();
    let spots = exact_spots(&rig, &pose(2000.0, 5.0, 5.0));
    assert_eq!(
        refused(&rig, &spots[..2]),
        (RefusalReason::TooFewSpots, None, 2)
    );
    assert_eq!(refused(&rig, &[]).0, RefusalReason::TooFewSpots);
}

#[test]
fn collinear_spots() {
    // Three beams on the line y = 100 mm (parallel to the axis) and one above: the rig is fine,
    // but a frame that sees only the three has collinear spots.
    let beam = |id, x, y| BeamSpec {
        id,
        origin_mm: [x, y, 0.0],
        direction: [0.0, 0.0, 1.0],
    };
    let rig = Rig::new(
        rig5().camera,
        &[
            beam(0, -150.0, 100.0),
            beam(1, 0.0, 100.0),
            beam(2, 150.0, 100.0),
            beam(3, 0.0, -150.0),
        ],
        DetectSettings::default(),
        SolveSettings::default(),
    )
    .unwrap();
    let spots = exact_spots(&rig, &pose(2000.0, 10.0, -20.0));
    assert_eq!(spots.len(), 4);
    assert!(solve(&rig, &spots).is_ok());
    assert_eq!(
        refused(&rig, &spots[..3]),
        (RefusalReason::CollinearSpots, None, 3)
    );
}

#[test]
fn ray_parallel_to_beam_and_behind_the_camera() {
    let rig = rig5();
    let mut spots = exact_spots(&rig, &pose(2000.0, 0.0, 0.0));
    let beam = rig.beam(spots[1].laser).unwrap();
    let [ax, ay] = beam.vanishing();
    // At the beam's vanishing point the pixel ray is the beam's direction: depth is infinite.
    let (u, v) = rig.camera.normalized_to_pixel(ax, ay);
    spots[1].u = u;
    spots[1].v = v;
    assert_eq!(
        refused(&rig, &spots),
        (RefusalReason::RayParallelToBeam, Some(beam.id), 4)
    );
    // Past the vanishing point the spot would be behind the camera.
    let [cx, cy] = beam.crossing_mm();
    let l = cx.hypot(cy);
    let (u, v) = rig
        .camera
        .normalized_to_pixel(ax - 0.02 * cx / l, ay - 0.02 * cy / l);
    spots[1].u = u;
    spots[1].v = v;
    assert_eq!(
        refused(&rig, &spots),
        (RefusalReason::PlaneBehindCamera, Some(beam.id), 4)
    );
}

#[test]
fn grazing_incidence() {
    let rig = rig5();
    let spots = exact_spots(&rig, &pose(2000.0, 80.0, 0.0));
    assert!(spots.len() >= 3);
    assert_eq!(refused(&rig, &spots).0, RefusalReason::GrazingIncidence);
    // Just inside the limit it solves.
    let ok = solve(&rig, &exact_spots(&rig, &pose(2000.0, 70.0, 0.0))).unwrap();
    assert!((ok.theta_x_deg - 70.0).abs() < 1e-6);
}

#[test]
fn spot_out_of_range() {
    let rig = rig5();
    let far = exact_spots(&rig, &pose(9000.0, 0.0, 0.0));
    assert_eq!(far.len(), 5);
    let (reason, laser, n) = refused(&rig, &far);
    assert_eq!((reason, n), (RefusalReason::SpotOutOfRange, 5));
    assert!(laser.is_some());
}

#[test]
fn invalid_spots() {
    let rig = rig5();
    let mut spots = exact_spots(&rig, &pose(2000.0, 0.0, 0.0));
    spots[0].laser = 99;
    assert_eq!(refused(&rig, &spots).0, RefusalReason::InvalidSpot);
    let mut spots = exact_spots(&rig, &pose(2000.0, 0.0, 0.0));
    spots[1].laser = spots[0].laser;
    assert_eq!(refused(&rig, &spots).0, RefusalReason::InvalidSpot);
    let mut spots = exact_spots(&rig, &pose(2000.0, 0.0, 0.0));
    spots[2].u = f64::NAN;
    assert_eq!(refused(&rig, &spots).0, RefusalReason::InvalidSpot);
}

#[test]
fn frame_size_mismatch() {
    let rig = rig5();
    let data = vec![0u8; 640 * 480];
    let frame = Frame::packed(640, 480, PixelFormat::Gray8, &data).unwrap();
    let r = Detector::new(&rig).solve(&frame).unwrap_err();
    assert_eq!(r.reason, RefusalReason::FrameSizeMismatch);
}

#[test]
fn an_outlier_is_dropped() {
    let rig = rig5();
    let p = pose(3000.0, 12.0, -7.0);
    let mut spots = exact_spots(&rig, &p);
    for s in &mut spots {
        s.sigma_px = 0.05;
    }
    // Move one spot 2 px along its line (tens of mm in depth at 3 m).
    let beam = rig.beam(spots[2].laser).unwrap();
    let [cx, cy] = beam.crossing_mm();
    let l = cx.hypot(cy);
    spots[2].u += 2.0 * cx / l;
    spots[2].v += 2.0 * cy / l;
    let sol = solve(&rig, &spots).unwrap();
    assert!((sol.distance_mm - 3000.0).abs() < 1e-6, "{sol:?}");
    assert!((sol.theta_x_deg - 12.0).abs() < 1e-6 && (sol.theta_y_deg + 7.0).abs() < 1e-6);
    let flags: Vec<bool> = sol.spots.iter().map(|s| s.inlier).collect();
    assert_eq!(flags, [true, true, false, true, true]);
    assert!(sol.spots[2].residual_mm.abs() > 10.0);
    // Without the outlier, nothing more is dropped.
    spots.remove(2);
    assert!(solve(&rig, &spots).unwrap().spots.iter().all(|s| s.inlier));
}

/// A clean rendered frame (no clutter, no texture) of a frontal plane at 2 m.
fn clean_scene(rig: &Rig) -> (Image, Vec<(u32, f64, f64)>) {
    let settings = SceneSettings {
        clutter_spots: 0,
        clutter_disks: 0,
        smooth_texture: 0.0,
        fine_texture: 0.0,
        ..SceneSettings::default()
    };
    let scene = render(rig, &pose(2000.0, 0.0, 0.0), &settings, 9);
    let spots = scene.spots.iter().map(|s| (s.laser, s.u, s.v)).collect();
    (scene.image, spots)
}

fn paint(image: &mut Image, u: f64, v: f64, radius: f64, value: u8) {
    for y in 0..image.height as usize {
        for x in 0..image.width as usize {
            if (x as f64 - u).hypot(y as f64 - v) <= radius {
                image.data[y * image.width as usize + x] = value;
            }
        }
    }
}

fn found(rig: &Rig, image: &Image) -> Vec<u32> {
    let mut d = Detector::new(rig);
    d.detect(&image.as_frame(), None)
        .unwrap()
        .iter()
        .map(|s| s.laser)
        .collect()
}

#[test]
fn the_detector_rejects_what_is_not_a_spot() {
    let rig = rig5();
    let (image, spots) = clean_scene(&rig);
    assert_eq!(found(&rig, &image), [0, 1, 2, 3, 4]);

    // A glint much larger than a spot over laser 0's spot.
    let mut glint = image.clone();
    paint(&mut glint, spots[0].1, spots[0].2, 20.0, 230);
    assert_eq!(found(&rig, &glint), [1, 2, 3, 4]);

    // Laser 1's spot gone; a hot pixel on its line instead.
    let mut hot = image.clone();
    paint(&mut hot, spots[1].1, spots[1].2, 8.0, 40);
    let (u, v) = rig
        .camera
        .project(rig.beams[1].point_at_depth(3000.0))
        .unwrap();
    paint(&mut hot, u.round(), v.round(), 0.4, 255);
    assert_eq!(found(&rig, &hot), [0, 2, 3, 4]);

    // Laser 2's spot gone; a spot-like blob 4 px beside its line.
    let mut beside = image.clone();
    paint(&mut beside, spots[2].1, spots[2].2, 8.0, 40);
    let [cx, cy] = rig.beams[2].crossing_mm();
    let l = cx.hypot(cy);
    let (u, v) = rig
        .camera
        .project(rig.beams[2].point_at_depth(2500.0))
        .unwrap();
    paint(&mut beside, u - 4.0 * cy / l, v + 4.0 * cx / l, 2.0, 200);
    assert_eq!(found(&rig, &beside), [0, 1, 3, 4]);

    // With all three problems, the remaining two spots are too few.
    let mut all = glint.clone();
    paint(&mut all, spots[1].1, spots[1].2, 8.0, 40);
    paint(&mut all, spots[2].1, spots[2].2, 8.0, 40);
    let r = Detector::new(&rig).solve(&all.as_frame()).unwrap_err();
    assert_eq!((r.reason, r.spots.len()), (RefusalReason::TooFewSpots, 2));
}

#[test]
fn a_dark_frame_has_no_spots() {
    let rig = rig5();
    let data = vec![30u8; 1280 * 720];
    let frame = Frame::packed(1280, 720, PixelFormat::Gray8, &data).unwrap();
    let mut d = Detector::new(&rig);
    assert!(d.detect(&frame, None).unwrap().is_empty());
    assert_eq!(
        d.solve(&frame).unwrap_err().reason,
        RefusalReason::TooFewSpots
    );
}
