//! The capture against the simulated driver of [`crate::v4l2::sim`].

use super::*;
use crate::v4l2::sim::{Sim, H, W};

fn settings(format: FormatChoice) -> Settings {
    Settings {
        width: W,
        height: H,
        fps: 30.0,
        format,
        buffers: 4,
    }
}

#[test]
fn auto_prefers_uncompressed_formats_in_order() {
    use raw::{PIX_FMT_GREY as GREY, PIX_FMT_MJPEG as MJPG, PIX_FMT_YUYV as YUYV};
    for (offered, chosen) in [
        (vec![MJPG, YUYV, GREY], GREY),
        (vec![MJPG, YUYV], YUYV),
        (vec![MJPG], MJPG),
    ] {
        let c = Capture::start(Sim::new(&offered), &settings(FormatChoice::Auto)).unwrap();
        assert_eq!(c.negotiated().fourcc, chosen);
    }
    let c = Capture::start(Sim::new(&[YUYV, MJPG]), &settings(FormatChoice::Only(MJPG))).unwrap();
    assert_eq!(c.negotiated().fourcc, MJPG);
    assert_eq!(c.negotiated().offered, ["YUYV", "MJPG"]);
}

#[test]
fn auto_falls_back_to_a_format_that_has_the_rigs_size() {
    use raw::{PIX_FMT_GREY as GREY, PIX_FMT_MJPEG as MJPG, PIX_FMT_YUYV as YUYV};
    let mut sim = Sim::new(&[GREY, YUYV, MJPG]);
    sim.format_max = vec![(GREY, (32, 24)), (YUYV, (32, 24))];
    let c = Capture::start(sim, &settings(FormatChoice::Auto)).unwrap();
    assert_eq!(c.negotiated().fourcc, MJPG);
    assert_eq!((c.negotiated().width, c.negotiated().height), (W, H));

    // None has it: the refusal of the preferred one is reported.
    let mut sim = Sim::new(&[YUYV, MJPG]);
    sim.format_max = vec![(YUYV, (32, 24)), (MJPG, (16, 12))];
    let e = Capture::start(sim, &settings(FormatChoice::Auto)).unwrap_err();
    assert_eq!(
        e.to_string(),
        "asked for YUYV 64x48, the driver set YUYV 32x24 (the rig's intrinsics hold for its own frame size only)"
    );
}

#[test]
fn negotiation_reports_what_the_driver_set() {
    let mut sim = Sim::new(&[raw::PIX_FMT_YUYV]);
    sim.row_padding = 32;
    let c = Capture::start(sim, &settings(FormatChoice::Auto)).unwrap();
    let n = c.negotiated();
    assert_eq!((n.width, n.height), (W, H));
    assert_eq!(n.bytes_per_line, W * 2 + 32);
    assert_eq!(n.size_image, (W * 2 + 32) * H);
    assert_eq!(n.fps, Some(30.0));
    assert_eq!(n.buffers, 4);
    assert_eq!(
        n.to_string(),
        "Sim Cam (sim): YUYV 64x48 at 30.00 fps, 4 buffers"
    );

    let mut s = settings(FormatChoice::Auto);
    s.fps = 10.0;
    let c = Capture::start(Sim::new(&[raw::PIX_FMT_GREY]), &s).unwrap();
    assert_eq!(c.negotiated().fps, Some(15.0));

    let mut sim = Sim::new(&[raw::PIX_FMT_GREY]);
    sim.time_per_frame = false;
    let c = Capture::start(sim, &settings(FormatChoice::Auto)).unwrap();
    assert_eq!(c.negotiated().fps, None);

    // Claims the capability, then refuses the interval: it runs at its own rate.
    let mut sim = Sim::new(&[raw::PIX_FMT_GREY]);
    sim.refuse_parm = true;
    let mut c = Capture::start(sim, &settings(FormatChoice::Auto)).unwrap();
    assert_eq!(c.negotiated().fps, None);
    assert!(c.next(Duration::ZERO).unwrap().is_some());
}

#[test]
fn devices_that_cannot_serve_the_rig_are_refused_by_name() {
    let mut sim = Sim::new(&[raw::PIX_FMT_GREY]);
    sim.caps = raw::CAP_VIDEO_CAPTURE;
    let e = Capture::start(sim, &settings(FormatChoice::Auto)).unwrap_err();
    assert_eq!(
        e.to_string(),
        "\"Sim Cam\" cannot stream memory-mapped frames"
    );

    let mut sim = Sim::new(&[raw::PIX_FMT_GREY]);
    sim.caps = raw::CAP_STREAMING;
    let e = Capture::start(sim, &settings(FormatChoice::Auto)).unwrap_err();
    assert_eq!(e.to_string(), "\"Sim Cam\" is not a video capture device");

    let rgb = raw::fourcc(b'R', b'G', b'B', b'3');
    let e = Capture::start(Sim::new(&[rgb]), &settings(FormatChoice::Auto)).unwrap_err();
    assert_eq!(
        e.to_string(),
        "the device offers RGB3 but none of GREY, YUYV, MJPG"
    );
    let e = Capture::start(
        Sim::new(&[raw::PIX_FMT_YUYV]),
        &settings(FormatChoice::Only(raw::PIX_FMT_GREY)),
    )
    .unwrap_err();
    assert_eq!(e.to_string(), "the device offers YUYV but none of GREY");

    let mut sim = Sim::new(&[raw::PIX_FMT_GREY]);
    sim.max_size = (32, 24);
    let e = Capture::start(sim, &settings(FormatChoice::Auto)).unwrap_err();
    assert_eq!(
        e.to_string(),
        "asked for GREY 64x48, the driver set GREY 32x24 (the rig's intrinsics hold for its own frame size only)"
    );

    let mut sim = Sim::new(&[raw::PIX_FMT_GREY]);
    sim.max_buffers = 1;
    let e = Capture::start(sim, &settings(FormatChoice::Auto)).unwrap_err();
    assert_eq!(e.to_string(), "the driver granted 1 buffers, 2 needed");
}

#[test]
fn frames_cycle_through_the_buffers_in_place() {
    let mut sim = Sim::new(&[raw::PIX_FMT_GREY]);
    sim.row_padding = 16;
    let log = sim.log.clone();
    let mut c = Capture::start(sim, &settings(FormatChoice::Auto)).unwrap();
    let stride = (W + 16) as usize;
    // Far more frames than buffers: each one must have been queued again.
    for seq in 0..40u32 {
        let f = c.next(Duration::ZERO).unwrap().expect("a frame");
        assert_eq!(f.sequence, seq);
        assert_eq!(f.data.len(), stride * H as usize);
        assert_eq!(f.data[0], (seq % 251) as u8);
        assert_eq!(f.data[stride * 3 + 5], ((5 + 3 + seq) % 251) as u8);
        assert_eq!(f.dropped_before, 0);
        assert!(!f.damaged);
        assert!(f.driver_timestamp);
        let age = monotonic_ns() - f.mono_ns;
        assert!((2_000_000..1_000_000_000).contains(&age), "{age}");
    }
    drop(c);
    let log = log.borrow();
    assert_eq!(log.iter().filter(|&&n| n == "VIDIOC_QBUF").count(), 4 + 39);
    assert_eq!(log.last(), Some(&"VIDIOC_STREAMOFF"));
}

#[test]
fn dropped_damaged_and_unstamped_frames_are_told() {
    let mut sim = Sim::new(&[raw::PIX_FMT_GREY]);
    sim.skip = vec![2, 3, 4, 7];
    sim.damaged = Some(8);
    sim.timestamp_flags = raw::BUF_FLAG_TIMESTAMP_COPY;
    let mut c = Capture::start(sim, &settings(FormatChoice::Auto)).unwrap();
    let mut seen = Vec::new();
    for _ in 0..6 {
        let before = monotonic_ns();
        let f = c.next(Duration::ZERO).unwrap().unwrap();
        // A copied timestamp is not CLOCK_MONOTONIC: the dequeue time stands in.
        assert!(!f.driver_timestamp);
        assert!(f.mono_ns >= before && f.mono_ns <= monotonic_ns());
        seen.push((f.sequence, f.dropped_before, f.damaged));
    }
    assert_eq!(
        seen,
        [
            (0, 0, false),
            (1, 0, false),
            (5, 3, false),
            (6, 0, false),
            (8, 1, true),
            (9, 0, false)
        ]
    );
}

#[test]
fn a_vanished_device_ends_the_capture_with_the_failing_step() {
    let mut sim = Sim::new(&[raw::PIX_FMT_GREY]);
    sim.gone_after = Some(3);
    let mut c = Capture::start(sim, &settings(FormatChoice::Auto)).unwrap();
    for _ in 0..3 {
        assert!(c.next(Duration::ZERO).unwrap().is_some());
    }
    let e = c.next(Duration::ZERO).unwrap_err();
    assert!(e.to_string().starts_with("VIDIOC_QBUF: "), "{e}");
    assert!(e.to_string().contains("os error 19"), "{e}");
}

#[test]
fn no_frame_within_the_timeout_is_none_not_an_error() {
    let mut sim = Sim::new(&[raw::PIX_FMT_GREY]);
    sim.frames = Some(2);
    let mut c = Capture::start(sim, &settings(FormatChoice::Auto)).unwrap();
    assert_eq!(c.next(Duration::ZERO).unwrap().map(|f| f.sequence), Some(0));
    assert_eq!(c.next(Duration::ZERO).unwrap().map(|f| f.sequence), Some(1));
    assert!(c.next(Duration::ZERO).unwrap().is_none());
    assert!(c.next(Duration::ZERO).unwrap().is_none());
}
