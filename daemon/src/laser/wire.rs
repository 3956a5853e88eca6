//! The `laser` topic's wire encoding: a processed camera frame ([`PlaneEvent`]) as the
//! [`PlaneObservation`] the bus carries, field by field, with NaN and -1 for what is not known.
//!
//! Pure: no I/O, no clock (the sample's time is the frame's).

use umbra_msg::{Header, PlaneObservation, PlaneSpot};

use super::PlaneEvent;

/// The wire sample of a processed camera frame: the plane, or the refusal with NaN for every
/// plane value; the spots found either way (at most [`umbra_msg::MAX_PLANE_SPOTS`]).
pub fn plane_wire(event: &PlaneEvent) -> PlaneObservation {
    let mut wire = PlaneObservation {
        header: Header::new(0, event.frame_mono_ns, umbra_msg::UTC_UNKNOWN),
        frame_mono_ns: event.frame_mono_ns,
        processing_ns: event.processing_ns,
        camera_id: event.camera_id,
        ..PlaneObservation::default()
    };
    let spots = match &event.result {
        Ok(plane) => {
            wire.ok = 1;
            wire.distance_mm = plane.distance_mm;
            wire.perpendicular_mm = plane.perpendicular_mm;
            wire.normal = plane.normal;
            wire.theta_x_deg = plane.theta_x_deg;
            wire.theta_y_deg = plane.theta_y_deg;
            wire.sigma_distance_mm = plane.sigma_distance_mm;
            wire.sigma_theta_x_deg = plane.sigma_theta_x_deg;
            wire.sigma_theta_y_deg = plane.sigma_theta_y_deg;
            wire.body_normal = event.body_normal;
            wire.body_perpendicular_mm = event.body_perpendicular_mm;
            &plane.spots
        }
        Err(refusal) => {
            wire.refusal_reason = refusal.reason.code();
            wire.refusal_laser = refusal
                .laser
                .and_then(|l| i32::try_from(l).ok())
                .unwrap_or(-1);
            &refusal.spots
        }
    };
    for (slot, spot) in wire.spots.iter_mut().zip(spots) {
        *slot = PlaneSpot {
            point_mm: spot.point_mm,
            u: spot.u,
            v: spot.v,
            // A refused frame has no plane to measure from.
            residual_mm: if wire.ok == 1 {
                spot.residual_mm
            } else {
                f64::NAN
            },
            laser: spot.laser,
            inlier: u8::from(spot.inlier),
            reserved: [0; 3],
        };
    }
    wire.spot_count = spots.len().min(umbra_msg::MAX_PLANE_SPOTS) as u8;
    wire
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn wire_refusal_codes_are_the_solver_codes() {
        use crate::laser::RefusalReason;
        for reason in RefusalReason::ALL {
            assert_eq!(
                umbra_msg::plane_refusal::name(reason.code()),
                reason.as_str()
            );
        }
        assert_eq!(
            umbra_msg::plane_refusal::name(umbra_msg::plane_refusal::NONE),
            "none"
        );
        assert_eq!(
            umbra_msg::plane_refusal::name(RefusalReason::ALL.len() as u16 + 1),
            "unknown"
        );
    }

    fn laser_data(name: &str) -> std::path::PathBuf {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/laser")
            .join(name)
    }

    fn processed(image: &str) -> PlaneEvent {
        let rig = crate::laser::Rig::load(&laser_data("rig-640x360.toml")).unwrap();
        let mut detector = crate::laser::Detector::new(&rig);
        let image = crate::laser::read_image(&laser_data(image)).unwrap();
        let body = crate::body::BodyPose::from_mount(&crate::body::Mount {
            x_m: 0.5,
            z_m: 0.2,
            ..Default::default()
        });
        crate::laser::process::process(&mut detector, 3, &body, &image.as_frame(), 77 * MS)
    }

    #[test]
    fn a_plane_goes_on_the_wire_with_its_spots() {
        let event = processed("plane-2m.png");
        let plane = event.result.clone().unwrap();
        let wire = plane_wire(&event);
        assert_eq!((wire.ok, wire.camera_id), (1, 3));
        assert_eq!(wire.refusal_reason, umbra_msg::plane_refusal::NONE);
        assert_eq!(wire.refusal_laser, -1);
        assert_eq!(
            (wire.header.mono_ns, wire.frame_mono_ns),
            (77 * MS, 77 * MS)
        );
        assert_eq!(wire.header.utc_ns, umbra_msg::UTC_UNKNOWN);
        assert_eq!(wire.processing_ns, event.processing_ns);
        assert!(event.processing_ns > 0);
        assert!((wire.distance_mm - 2000.2252971857233).abs() < 1e-6);
        assert!((wire.theta_x_deg - 10.212245184492643).abs() < 1e-6);
        assert_eq!(wire.normal, plane.normal);
        assert_eq!(wire.sigma_theta_y_deg, plane.sigma_theta_y_deg);
        // The mount is level, 0.5 m forward and 0.2 m up: the camera's axes, renamed.
        let n = plane.normal;
        let body_normal = [n[2], -n[0], -n[1]];
        for (w, b) in wire.body_normal.iter().zip(body_normal) {
            assert!((w - b).abs() < 1e-12, "{:?}", wire.body_normal);
        }
        let body_perpendicular = plane.perpendicular_mm + 500.0 * n[2] - 200.0 * n[1];
        assert!((wire.body_perpendicular_mm - body_perpendicular).abs() < 1e-9);
        assert_eq!(wire.entries().len(), 5);
        for (w, s) in wire.entries().iter().zip(&plane.spots) {
            assert_eq!(
                (w.laser, w.u, w.v, w.point_mm),
                (s.laser, s.u, s.v, s.point_mm)
            );
            assert_eq!((w.residual_mm, w.inlier), (s.residual_mm, 1));
            assert_eq!(w.reserved, [0; 3]);
        }
        assert!(wire.spots[5..].iter().all(|s| s.u.is_nan()));
    }

    #[test]
    fn a_refusal_goes_on_the_wire_named_with_nan_plane() {
        let event = processed("grazing-rgb.png");
        let wire = plane_wire(&event);
        assert_eq!(wire.ok, 0);
        assert_eq!(
            umbra_msg::plane_refusal::name(wire.refusal_reason),
            "grazing_incidence"
        );
        assert!(wire.distance_mm.is_nan() && wire.theta_x_deg.is_nan());
        assert!(wire.normal.iter().all(|v| v.is_nan()));
        assert!(wire.body_normal.iter().all(|v| v.is_nan()) && wire.body_perpendicular_mm.is_nan());
        assert_eq!(wire.entries().len(), 5);
        assert!(wire
            .entries()
            .iter()
            .all(|s| s.inlier == 0 && s.residual_mm.is_nan()));
    }

    #[test]
    fn more_spots_than_the_wire_carries_are_cut() {
        let mut event = processed("plane-2m.png");
        if let Ok(plane) = &mut event.result {
            let spot = plane.spots[0];
            plane.spots = vec![spot; 12];
        }
        let wire = plane_wire(&event);
        assert_eq!(usize::from(wire.spot_count), umbra_msg::MAX_PLANE_SPOTS);
    }
}
