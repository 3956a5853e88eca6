use super::*;
use crate::laser::solve::{solve, SpotObservation};
use crate::laser::synth::{exact_spots, PlanePose, Rng};

use crate::laser::examples::rig5;

/// An observer `offset_mm` from the subject (subject frame), turned by `ypr_deg` (yaw about
/// y, pitch about x, roll about z of the subject's frame) toward the plane.
fn pose(offset_mm: [f64; 3], ypr_deg: [f64; 3]) -> Pose {
    let [yaw, pitch, roll] = ypr_deg.map(f64::to_radians);
    let r = Rotation3::from_axis_angle(&Vector3::y_axis(), yaw)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), pitch)
        * Rotation3::from_axis_angle(&Vector3::z_axis(), roll);
    Pose {
        rotation: *r.matrix(),
        position_mm: Vector3::from(offset_mm),
    }
}

/// The subject's plane from noisy spots, and the observer's view of the same spots with
/// centroid noise `noise_px`.
fn scene(
    rig: &Rig,
    plane: &PlanePose,
    observer: &Pose,
    noise_px: f64,
    rng: &mut Rng,
) -> (PlaneSolution, Vec<SeenSpot>) {
    scene_with(rig, plane, observer, 0.1, noise_px, rng)
}

/// [`scene`] with the subject's centroid noise `subject_px` too.
fn scene_with(
    rig: &Rig,
    plane: &PlanePose,
    observer: &Pose,
    subject_px: f64,
    noise_px: f64,
    rng: &mut Rng,
) -> (PlaneSolution, Vec<SeenSpot>) {
    let obs: Vec<SpotObservation> = exact_spots(rig, plane)
        .into_iter()
        .map(|mut s| {
            s.u += subject_px * rng.gaussian();
            s.v += subject_px * rng.gaussian();
            s.sigma_px = 0.1;
            s
        })
        .collect();
    let sol = solve(rig, &obs).unwrap();
    let seen = rig
        .beams
        .iter()
        .filter_map(|b| {
            let p = plane.intersect(b)?;
            let (u, v) = rig
                .camera
                .project(observer.to_observer(&Vector3::from(p)).into())?;
            Some(SeenSpot {
                u: u + noise_px * rng.gaussian(),
                v: v + noise_px * rng.gaussian(),
                sigma_px: noise_px,
                peak: 100.0,
            })
        })
        .collect();
    (sol, seen)
}

/// A plane 2 m ahead, square to the camera, seen by an observer 0.5 m to the right turned
/// toward it, with centroid noise `noise_px`.
fn head_on(noise_px: f64, rng: &mut Rng) -> (Rig, PlaneSolution, Vec<SeenSpot>) {
    let rig = rig5();
    let plane = PlanePose {
        distance_mm: 2000.0,
        theta_x_deg: 0.0,
        theta_y_deg: 0.0,
    };
    let truth = pose([500.0, 0.0, 0.0], [-14.0, 0.0, 0.0]);
    let (sol, seen) = scene(&rig, &plane, &truth, noise_px, rng);
    (rig, sol, seen)
}

fn settings() -> ViewSettings {
    ViewSettings {
        match_gate_px: 12.0,
        max_residual_px: 2.0,
        prior_deg: DEFAULT_PRIOR_DEG,
        prior_mm: DEFAULT_PRIOR_MM,
        min_sigma_px: 0.03,
    }
}

#[test]
fn an_observer_is_found_from_exact_spots_without_a_prior() {
    let rig = rig5();
    let plane = PlanePose {
        distance_mm: 2000.0,
        theta_x_deg: 10.0,
        theta_y_deg: -15.0,
    };
    let truth = pose([600.0, -100.0, 300.0], [-18.0, 3.0, 5.0]);
    let mut rng = Rng::new(1);
    let (sol, mut seen) = scene_with(&rig, &plane, &truth, 0.0, 0.0, &mut rng);
    // The observer's spots in another order, and one of them seen twice as bright as the
    // rest, as the detector may give them.
    seen.reverse();
    seen[2].peak = 200.0;
    let got = locate(&rig, &sol, &rig.camera, &seen, None, &settings()).unwrap();
    assert!(got.pose.distance_to(&truth) < 0.01, "{:?}", got.pose);
    assert!(got.pose.angle_to(&truth) < 1e-6);
    // Each beam matched to its own seen spot.
    for (laser, index) in &got.matches {
        assert_eq!(*index, 4 - *laser as usize);
    }
    assert_eq!(got.matches.len(), 5);
}

#[test]
fn the_reported_covariance_matches_the_scatter() {
    let rig = rig5();
    let plane = PlanePose {
        distance_mm: 2500.0,
        theta_x_deg: -5.0,
        theta_y_deg: 20.0,
    };
    let truth = pose([-700.0, 50.0, 200.0], [15.0, -2.0, 0.0]);
    let mut rng = Rng::new(7);
    let n = 400;
    let mut pulls = [0.0f64; 6];
    let (mut solved, mut chi2) = (0, 0.0);
    for _ in 0..n {
        let (sol, seen) = scene(&rig, &plane, &truth, 0.25, &mut rng);
        // The χ² gate is at 99.9%: about one frame in a thousand is refused.
        let Ok(got) = locate(&rig, &sol, &rig.camera, &seen, Some(&truth), &settings()) else {
            continue;
        };
        solved += 1;
        chi2 += got.chi2;
        let d = got.pose.position_mm - truth.position_mm;
        let phi = rotation_vector(&(got.pose.rotation * truth.rotation.transpose()));
        let e = [d.x, d.y, d.z, phi.x, phi.y, phi.z];
        for k in 0..6 {
            pulls[k] += e[k] * e[k] / got.covariance[(k, k)];
        }
    }
    assert!(solved >= n - 4, "{solved} of {n} solved");
    // 5 spots: 4 degrees of freedom.
    let mean_chi2 = chi2 / solved as f64;
    assert!((2.0..5.0).contains(&mean_chi2), "{mean_chi2}");
    for (k, p) in pulls.iter().enumerate() {
        let rms = (p / solved as f64).sqrt();
        assert!((0.8..1.25).contains(&rms), "component {k}: pull {rms:.2}");
    }
}

#[test]
fn four_spots_of_which_three_are_on_one_line_are_refused() {
    let (rig, mut sol, seen) = head_on(0.0, &mut Rng::new(3));
    // Keep four spots and put the fourth on the line through two others.
    sol.spots.retain(|s| s.laser != 4);
    let (a, b) = (sol.spots[0].point_mm, sol.spots[1].point_mm);
    let on_line = [2.0 * b[0] - a[0], 2.0 * b[1] - a[1], 2.0 * b[2] - a[2]];
    sol.spots[3].point_mm = on_line;
    assert_eq!(
        locate(&rig, &sol, &rig.camera, &seen, None, &settings()),
        Err(ViewRefusal::DegenerateLayout)
    );
}

#[test]
fn fewer_than_four_spots_are_refused() {
    let (rig, sol, seen) = head_on(0.0, &mut Rng::new(3));
    assert_eq!(
        locate(&rig, &sol, &rig.camera, &seen[..3], None, &settings()),
        Err(ViewRefusal::TooFewSpots)
    );
    let mut three = sol.clone();
    three.spots.truncate(3);
    assert_eq!(
        locate(&rig, &three, &rig.camera, &seen, None, &settings()),
        Err(ViewRefusal::TooFewSpots)
    );
}

#[test]
fn a_stray_bright_spot_does_not_take_a_beams_place() {
    let rig = rig5();
    let plane = PlanePose {
        distance_mm: 1500.0,
        theta_x_deg: 5.0,
        theta_y_deg: 5.0,
    };
    let truth = pose([400.0, 200.0, 100.0], [-15.0, 8.0, 30.0]);
    let mut rng = Rng::new(5);
    let (sol, mut seen) = scene(&rig, &plane, &truth, 0.2, &mut rng);
    seen.insert(
        1,
        SeenSpot {
            u: seen[0].u + 60.0,
            v: seen[0].v - 40.0,
            sigma_px: 0.2,
            peak: 250.0,
        },
    );
    let got = locate(&rig, &sol, &rig.camera, &seen, None, &settings()).unwrap();
    assert!(
        got.matches.iter().all(|&(_, j)| j != 1),
        "{:?}",
        got.matches
    );
    assert!(got.pose.distance_to(&truth) < 20.0);
}

#[test]
fn spots_no_pose_explains_are_refused() {
    let mut rng = Rng::new(9);
    let (rig, sol, mut seen) = head_on(0.1, &mut rng);
    // Every seen spot moved at random by tens of pixels: no rigid pose fits them.
    for s in &mut seen {
        s.u += rng.range(-40.0, 40.0);
        s.v += rng.range(-40.0, 40.0);
    }
    assert_eq!(
        locate(&rig, &sol, &rig.camera, &seen, None, &settings()),
        Err(ViewRefusal::NoMatch)
    );
}

#[test]
fn the_mounts_give_the_relative_pose() {
    use crate::body::{BodyPose, Mount};
    let subject = BodyPose::from_mount(&Mount {
        x_m: 0.2,
        y_m: 0.0,
        z_m: 0.5,
        roll_deg: 0.0,
        pitch_deg: 0.0,
        yaw_deg: 0.0,
    });
    let observer = BodyPose::from_mount(&Mount {
        x_m: 0.2,
        y_m: -0.4,
        z_m: 0.5,
        roll_deg: 0.0,
        pitch_deg: 0.0,
        yaw_deg: 10.0,
    });
    let p = mounted_pose(&subject, &observer);
    // Body −y is the subject camera's +x; a yaw to the left turns the observer's optical axis
    // toward the subject's −x, about the subject's −y axis (its "up").
    assert!((p.position_mm - Vector3::new(400.0, 0.0, 0.0)).norm() < 1e-9);
    let axis = p.rotation * Vector3::z();
    assert!((axis.x + 10f64.to_radians().sin()).abs() < 1e-12, "{axis}");
}

/// Rendered image pairs with known relative poses, 1–4 m: the subject's plane from its frame,
/// the observer's spots from its own (another camera, speckle, texture, clutter, both with
/// their laser-off frames), and the pose from a prior 2° and 30 mm off. Every pose is found,
/// within the reported covariance, and within what the geometry allows at its range.
#[test]
fn rendered_pairs_give_the_observers_pose() {
    use crate::laser::sight::Sighter;
    use crate::laser::synth::{render_observer, render_pair, SceneSettings};
    use crate::laser::Detector;
    let rig = rig5();
    let observer = crate::laser::examples::observer();
    let settings = SceneSettings {
        speckle_contrast: 1.0,
        ..SceneSettings::default()
    };
    let view = ViewSettings::from_rig(&observer);
    let mut detector = Detector::new(&rig);
    let mut sighter = Sighter::new(&observer);
    // (distance, tilt θx, θy, observer offset, its yaw and pitch toward the spots, largest
    // position error allowed, mm)
    let cases = [
        (
            1000.0,
            10.0,
            -5.0,
            [450.0, 100.0, 50.0],
            [-24.0, 5.0, 8.0],
            40.0,
        ),
        (
            2000.0,
            -8.0,
            12.0,
            [-500.0, 200.0, -100.0],
            [14.0, 5.0, -10.0],
            200.0,
        ),
        (
            3000.0,
            5.0,
            15.0,
            [600.0, -300.0, 150.0],
            [-11.0, -6.0, 3.0],
            450.0,
        ),
        (
            4000.0,
            -12.0,
            -10.0,
            [-700.0, -100.0, 0.0],
            [10.0, -1.0, 12.0],
            800.0,
        ),
    ];
    for (k, (distance, tx, ty, offset, ypr, limit)) in cases.into_iter().enumerate() {
        let plane = PlanePose {
            distance_mm: distance,
            theta_x_deg: tx,
            theta_y_deg: ty,
        };
        let truth = pose(offset, ypr);
        let prior = Pose {
            rotation: *Rotation3::from_axis_angle(&Vector3::x_axis(), 2f64.to_radians()).matrix()
                * truth.rotation,
            position_mm: truth.position_mm + Vector3::new(20.0, -20.0, 10.0),
        };
        let seed = 100 + k as u64;
        let (scene, off) = render_pair(&rig, &plane, &settings, seed);
        detector.reset_tracking();
        let plane_sol = detector
            .solve_with_laser_off(&scene.image.as_frame(), &off.as_frame())
            .unwrap();
        let (seen_scene, seen_off) =
            render_observer(&rig, &plane, &observer.camera, &truth, &settings, seed);
        assert_eq!(
            seen_scene.spots.len(),
            5,
            "case {k}: the observer sees every spot"
        );
        let seen = sighter
            .sight(&seen_scene.image.as_frame(), Some(&seen_off.as_frame()))
            .unwrap();
        let got = locate(
            &rig,
            &plane_sol,
            &observer.camera,
            &seen,
            Some(&prior),
            &view,
        )
        .unwrap_or_else(|e| panic!("case {k}: {e}"));
        let d = got.pose.position_mm - truth.position_mm;
        let phi = rotation_vector(&(got.pose.rotation * truth.rotation.transpose()));
        let e = SVector::<f64, 6>::new(d.x, d.y, d.z, phi.x, phi.y, phi.z);
        let mahalanobis = (e.transpose() * got.covariance.try_inverse().unwrap() * e)[(0, 0)];
        // χ² of 6 degrees of freedom, 99.9%: 22.5.
        assert!(mahalanobis < 22.5, "case {k}: {mahalanobis:.1}");
        assert!(d.norm() < limit, "case {k}: {:.1} mm", d.norm());
        assert!(phi.norm().to_degrees() < 8.0, "case {k}");
        assert_eq!(got.matches.len(), 5);
    }
}
