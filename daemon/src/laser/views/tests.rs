use super::*;
use crate::body::Mount;
use crate::laser::config::CameraSource;
use crate::laser::solve::{solve, SpotObservation};
use crate::laser::synth::{exact_spots, PlanePose};
use crate::laser::view::SeenSpot;
use nalgebra::{UnitQuaternion, Vector3};
use std::path::PathBuf;
use umbra_msg::view_refusal;

const MS: u64 = 1_000_000;

use crate::laser::examples::{observer as observer_rig, rig5 as subject_rig};

fn camera(id: u32, observes: Option<u32>, mount: Mount, loaded: Rig) -> CameraSection {
    CameraSection {
        id,
        name: format!("cam{id}"),
        rig: PathBuf::from("r.toml"),
        source: CameraSource::Bus,
        files: Vec::new(),
        dir: None,
        device: None,
        pixel_format: None,
        fps: 10.0,
        pulsed: false,
        mount,
        observes,
        observe_window_ms: None,
        loaded_rig: Some(loaded),
    }
}

/// The subject camera looking forward 0.5 m up; the observer 0.4 m to its right (body −y),
/// turned 12° left toward the spots 2 m ahead.
fn mounts() -> (Mount, Mount) {
    let subject = Mount {
        x_m: 0.3,
        z_m: 0.5,
        ..Mount::default()
    };
    let observer = Mount {
        x_m: 0.3,
        y_m: -0.4,
        z_m: 0.5,
        yaw_deg: 12.0,
        ..Mount::default()
    };
    (subject, observer)
}

fn views() -> (Views, Pose) {
    let (s, o) = mounts();
    let cameras = [
        camera(0, None, s, subject_rig()),
        camera(1, Some(0), o, observer_rig()),
    ];
    let truth = mounted_pose(&BodyPose::from_mount(&s), &BodyPose::from_mount(&o));
    (Views::new(&cameras), truth)
}

fn plane_pose() -> PlanePose {
    PlanePose {
        distance_mm: 2000.0,
        theta_x_deg: 4.0,
        theta_y_deg: -6.0,
    }
}

fn plane_event(mono_ns: u64) -> PlaneEvent {
    let rig = subject_rig();
    let obs: Vec<SpotObservation> = exact_spots(&rig, &plane_pose())
        .into_iter()
        .map(|mut s| {
            s.sigma_px = 0.1;
            s
        })
        .collect();
    PlaneEvent {
        camera_id: 0,
        body_normal: [f64::NAN; 3],
        body_perpendicular_mm: f64::NAN,
        body_spots_mm: [f64::NAN; 3],
        frame_mono_ns: mono_ns,
        processing_ns: 1000,
        result: solve(&rig, &obs),
    }
}

fn sight_event(mono_ns: u64, truth: &Pose) -> SightEvent {
    let subject = subject_rig();
    let observer = observer_rig();
    let seen = subject
        .beams
        .iter()
        .filter_map(|b| {
            let p = plane_pose().intersect(b)?;
            let (u, v) = observer
                .camera
                .project(truth.to_observer(&Vector3::from(p)).into())?;
            Some(SeenSpot {
                u,
                v,
                sigma_px: 0.1,
                peak: 100.0,
            })
        })
        .collect();
    SightEvent {
        camera_id: 1,
        frame_mono_ns: mono_ns,
        processing_ns: 2000,
        result: Ok(seen),
    }
}

fn collect(
    views: &mut Views,
    plane: Option<PlaneEvent>,
    sight: Option<SightEvent>,
) -> Vec<ViewObservation> {
    let mut out = Vec::new();
    if let Some(p) = plane {
        views.plane(&p, &mut |v| out.push(v));
    }
    if let Some(s) = sight {
        views.sight(&s, &mut |v| out.push(v));
    }
    out
}

#[test]
fn an_observer_frame_pairs_with_the_nearest_frame_and_gives_the_pose() {
    let (mut views, truth) = views();
    assert!(collect(&mut views, Some(plane_event(100 * MS)), None).is_empty());
    // 20 ms after the subject's frame: within half the 50 ms window, published at once.
    let out = collect(&mut views, None, Some(sight_event(120 * MS, &truth)));
    assert_eq!(out.len(), 1);
    let v = &out[0];
    assert_eq!(v.ok, 1, "{}", view_refusal::name(v.refusal_reason));
    assert_eq!((v.camera_id, v.subject_camera_id), (1, 0));
    assert_eq!(
        (v.frame_mono_ns, v.subject_frame_mono_ns),
        (120 * MS, 100 * MS)
    );
    assert_eq!((v.spots_used, v.spots_seen), (5, 5));
    assert_eq!(v.prior, view_prior::MOUNTS);
    let at = Vector3::from(v.position_mm);
    assert!((at - truth.position_mm).norm() < 0.5, "{at}");
    // The observer's centre in the body frame is its mount's.
    let body = Vector3::from(v.body_position_mm);
    assert!(
        (body - Vector3::new(300.0, -400.0, 500.0)).norm() < 0.5,
        "{body}"
    );
    // Its optical axis in the body frame: turned 12° left of forward.
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        v.body_rotation_xyzw[3],
        v.body_rotation_xyzw[0],
        v.body_rotation_xyzw[1],
        v.body_rotation_xyzw[2],
    ));
    let axis = q * Vector3::z();
    let yaw = axis.y.atan2(axis.x).to_degrees();
    assert!((yaw - 12.0).abs() < 0.05, "{yaw}");
    assert!(v.covariance[0] > 0.0 && v.covariance[0].is_finite());
    // The next frame starts from the pose just found.
    collect(&mut views, Some(plane_event(200 * MS)), None);
    let out = collect(&mut views, None, Some(sight_event(210 * MS, &truth)));
    assert_eq!(out[0].prior, view_prior::LAST_POSE);
}

#[test]
fn an_observer_frame_waits_for_a_nearer_frame_of_the_observed_camera() {
    let (mut views, truth) = views();
    collect(&mut views, Some(plane_event(100 * MS)), None);
    // 45 ms after: within the window but past its half, so it waits.
    assert!(collect(&mut views, None, Some(sight_event(145 * MS, &truth))).is_empty());
    // The next subject frame is 5 ms after it: that one is taken.
    let out = collect(&mut views, Some(plane_event(150 * MS)), None);
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].subject_frame_mono_ns, 150 * MS);
    assert_eq!(out[0].ok, 1);
    // Published once only.
    assert!(collect(&mut views, Some(plane_event(250 * MS)), None).is_empty());
}

#[test]
fn without_a_frame_of_the_observed_camera_in_time_the_frame_is_refused() {
    let (mut views, truth) = views();
    collect(&mut views, Some(plane_event(100 * MS)), None);
    assert!(collect(&mut views, None, Some(sight_event(400 * MS, &truth))).is_empty());
    // The observer's next frame comes first: the waiting one had no partner.
    let out = collect(&mut views, None, Some(sight_event(500 * MS, &truth)));
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].frame_mono_ns, 400 * MS);
    assert_eq!(out[0].ok, 0);
    assert_eq!(out[0].refusal_reason, view_refusal::NO_SUBJECT_FRAME);
    assert_eq!(out[0].subject_frame_mono_ns, 0);
    assert!(out[0].position_mm[0].is_nan());
}

#[test]
fn a_refused_subject_frame_or_observer_frame_is_named() {
    let (mut views, truth) = views();
    let mut refused = plane_event(100 * MS);
    refused.result = Err(crate::laser::Refusal {
        reason: crate::laser::RefusalReason::GrazingIncidence,
        laser: None,
        spots: Vec::new(),
    });
    collect(&mut views, Some(refused), None);
    let out = collect(&mut views, None, Some(sight_event(110 * MS, &truth)));
    assert_eq!(out[0].refusal_reason, view_refusal::SUBJECT_REFUSED);
    assert_eq!(out[0].subject_frame_mono_ns, 100 * MS);
    collect(&mut views, Some(plane_event(200 * MS)), None);
    let mut wrong = sight_event(210 * MS, &truth);
    wrong.result = Err(ViewRefusal::FrameSizeMismatch);
    let out = collect(&mut views, None, Some(wrong));
    assert_eq!(out[0].refusal_reason, view_refusal::FRAME_SIZE_MISMATCH);
    let mut few = sight_event(220 * MS, &truth);
    if let Ok(seen) = &mut few.result {
        seen.truncate(3);
    }
    let out = collect(&mut views, None, Some(few));
    assert_eq!(out[0].refusal_reason, view_refusal::TOO_FEW_SPOTS);
    assert_eq!(out[0].spots_seen, 3);
    let mut line = String::new();
    views.status(&mut line);
    assert_eq!(line, "view 0/1; ");
}

#[test]
fn a_mount_far_off_still_finds_the_pose_by_trying_every_matching() {
    let (s, o) = mounts();
    let truth = mounted_pose(&BodyPose::from_mount(&s), &BodyPose::from_mount(&o));
    let run = |yaw_deg: f64| {
        let configured = Mount { yaw_deg, ..o };
        let cameras = [
            camera(0, None, s, subject_rig()),
            camera(1, Some(0), configured, observer_rig()),
        ];
        let mut views = Views::new(&cameras);
        collect(&mut views, Some(plane_event(100 * MS)), None);
        collect(&mut views, None, Some(sight_event(110 * MS, &truth))).remove(0)
    };
    // Configured 20° off (the truth is 12°): beyond what the mounts' prior takes, so every
    // matching is tried, and the pose found is within 30° of the mounts.
    let v = run(32.0);
    assert_eq!(v.refusal_reason, view_refusal::NONE);
    assert_eq!(v.prior, view_prior::NONE);
    assert!((Vector3::from(v.position_mm) - truth.position_mm).norm() < 0.5);
    // 40° off: a pose that far from the mounts is not trusted.
    let v = run(52.0);
    assert_eq!(v.refusal_reason, view_refusal::NO_MATCH);
}
