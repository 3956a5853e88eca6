//! The V4L2 cameras: a thread per camera opens its video device, negotiates the rig's frame
//! size at the configured rate and pixel format ([`crate::v4l2::capture`]), reads each buffer
//! in place (GREY, YUYV) or decoded to luma (MJPEG), and hands it to [`process`] (or, with
//! pulsed lasers, to [`PulsePairs::alternate`]). A device that fails, goes or is missing is
//! reopened with a growing delay; a camera that delivers nothing turns stale. The device is
//! behind the [`Driver`] seam, so the tests run the thread against a simulated driver.

use std::path::Path;
use std::time::{Duration, Instant};

use tokio::sync::watch;
use umbra_msg::device_state;

use super::{stopped, STOP_POLL};
use crate::body::BodyPose;
use crate::device::{Backoff, DeviceTracker, Inbox};
use crate::laser::config::{CameraSection, PixelFormatChoice};
use crate::laser::event::CameraEvent;
use crate::laser::process::{deliver_or_hold, process_one, Processor, PulsePairs};
use crate::laser::{Frame, PixelFormat, Rig};
use crate::record::FrameSink;
use crate::v4l2::capture::{Capture, CaptureError, FormatChoice, Negotiated, Settings};
use crate::v4l2::device::{Device, Driver};
use crate::v4l2::mjpeg::MjpegDecoder;
use crate::v4l2::raw;

/// A V4L2 camera: what its thread needs.
pub(crate) struct V4l2Camera {
    /// Its configuration (`device` is set: validation requires it).
    pub camera: CameraSection,
    /// Its rig.
    pub rig: Rig,
    /// Its entry on `devices`.
    pub tracker: DeviceTracker,
    /// Where its frames are recorded (`--record-frames`).
    pub frames: Option<FrameSink>,
}

/// Buffers asked of the driver: one being read, one being filled, two for jitter.
const V4L2_BUFFERS: u32 = 4;
/// First and longest wait before a V4L2 device is opened again.
const V4L2_BACKOFF: (Duration, Duration) = (Duration::from_millis(250), Duration::from_secs(5));

/// Starts the thread of one V4L2 camera; it ends when `stop` turns true or its sender goes.
pub(crate) fn spawn_v4l2(
    camera: V4l2Camera,
    planes: Inbox<CameraEvent>,
    stop: watch::Receiver<bool>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name(format!("umbrad-cam{}", camera.camera.id))
        .spawn(move || {
            let path = camera.camera.device.clone().unwrap_or_default();
            run_v4l2(camera, || Device::open(&path), &planes, &stop);
        })
}

/// Capture settings of a V4L2 camera: the rig's frame size, the configured rate and format.
fn v4l2_settings(camera: &CameraSection, rig: &Rig) -> Settings {
    Settings {
        width: rig.camera.width,
        height: rig.camera.height,
        fps: camera.fps,
        format: match camera.pixel_format.unwrap_or(PixelFormatChoice::Auto) {
            PixelFormatChoice::Auto => FormatChoice::Auto,
            PixelFormatChoice::Grey => FormatChoice::Only(raw::PIX_FMT_GREY),
            PixelFormatChoice::Yuyv => FormatChoice::Only(raw::PIX_FMT_YUYV),
            PixelFormatChoice::Mjpg => FormatChoice::Only(raw::PIX_FMT_MJPEG),
        },
        buffers: V4L2_BUFFERS,
    }
}

/// The device state an error leaves a camera in: gone (unplugged, not there) or failing.
fn v4l2_state(e: &std::io::Error) -> u8 {
    match e.raw_os_error() {
        Some(libc::ENOENT | libc::ENODEV | libc::ENXIO) => device_state::ABSENT,
        _ => device_state::ERROR,
    }
}

/// The state after a capture that ran and failed: absent when its node has gone with it
/// (unplugged), else by the error.
fn v4l2_failed_state(e: &CaptureError, device: &Path) -> u8 {
    match e {
        _ if !device.exists() => device_state::ABSENT,
        CaptureError::Io { source, .. } => v4l2_state(source),
        _ => device_state::ERROR,
    }
}

/// Opens, captures, and reopens after any failure with a growing delay, until stopped. The
/// device comes from `open`: the real node, or a simulated driver in tests.
fn run_v4l2<D: Driver>(
    camera: V4l2Camera,
    mut open: impl FnMut() -> std::io::Result<D>,
    planes: &Inbox<CameraEvent>,
    stop: &watch::Receiver<bool>,
) {
    let V4l2Camera {
        camera,
        rig,
        mut tracker,
        frames,
    } = camera;
    let device = camera.device.clone().unwrap_or_default();
    let settings = v4l2_settings(&camera, &rig);
    let mut detector = Processor::new(&camera, &rig);
    let mut mjpeg = MjpegDecoder::new();
    let mut backoff = Backoff::new(V4L2_BACKOFF.0, V4L2_BACKOFF.1);
    let mut opened_before = false;
    let mut last_error = String::new();
    // Frames a second apart are stale at the configured rate's 5 frame times, at least 1 s.
    let stale_after = Duration::from_secs_f64((5.0 / camera.fps).max(1.0));
    while !stopped(stop) {
        let started = open()
            .map_err(|e| (v4l2_state(&e), format!("open {}: {e}", device.display())))
            .and_then(|driver| {
                Capture::start(driver, &settings).map_err(|e| {
                    let state = match &e {
                        CaptureError::Io { source, .. } => v4l2_state(source),
                        _ => device_state::ERROR,
                    };
                    (state, format!("{}: {e}", device.display()))
                })
            });
        let failure = match started {
            Err(failure) => failure,
            Ok(mut capture) => {
                if opened_before {
                    tracker.count_reconnect();
                }
                opened_before = true;
                last_error.clear();
                tracing::info!(camera = %camera.name, device = %device.display(), format = %capture.negotiated(), "camera streaming");
                if let Some(fps) = capture.negotiated().fps.filter(|&f| f < 0.9 * camera.fps) {
                    tracing::warn!(camera = %camera.name, asked = camera.fps, got = fps, "the camera runs slower than asked in this format (another pixel_format may be faster)");
                }
                tracker.set_state(device_state::OPEN, crate::clock::now_ns());
                match stream(
                    &camera,
                    &mut capture,
                    &mut detector,
                    &mut mjpeg,
                    &mut tracker,
                    planes,
                    frames.as_ref(),
                    stop,
                    stale_after,
                    &mut backoff,
                ) {
                    None => return,
                    Some(e) => (
                        v4l2_failed_state(&e, &device),
                        format!("{}: {e}", device.display()),
                    ),
                }
            }
        };
        let (state, error) = failure;
        if error != last_error {
            tracing::warn!(camera = %camera.name, %error, "camera not capturing; retrying");
            last_error = error.clone();
        }
        tracker.fail(state, &error, crate::clock::now_ns());
        let until = Instant::now() + backoff.next_delay();
        while !stopped(stop) && Instant::now() < until {
            std::thread::sleep(STOP_POLL.min(until.saturating_duration_since(Instant::now())));
        }
    }
}

/// Reads frames until the capture fails (its error) or the daemon stops (`None`).
#[allow(clippy::too_many_arguments)]
fn stream<D: Driver>(
    camera: &CameraSection,
    capture: &mut Capture<D>,
    detector: &mut Processor,
    mjpeg: &mut MjpegDecoder,
    tracker: &mut DeviceTracker,
    planes: &Inbox<CameraEvent>,
    frames: Option<&FrameSink>,
    stop: &watch::Receiver<bool>,
    stale_after: Duration,
    backoff: &mut Backoff,
) -> Option<CaptureError> {
    let negotiated = capture.negotiated().clone();
    let body = BodyPose::from_mount(&camera.mount);
    // A new capture starts new pairs.
    let mut pairs = PulsePairs::default();
    let mut last_frame = Instant::now();
    let mut dropped = 0u64;
    while !stopped(stop) {
        let frame = match capture.next(STOP_POLL) {
            Err(e) => return Some(e),
            Ok(None) => {
                let now = crate::clock::now_ns();
                if last_frame.elapsed() >= stale_after && tracker.state() != device_state::STALE {
                    tracing::warn!(camera = %camera.name, silent_s = last_frame.elapsed().as_secs_f64(), "camera delivers no frames");
                    tracker.set_state(device_state::STALE, now);
                }
                tracker.report_if_due(now);
                continue;
            }
            Ok(Some(frame)) => frame,
        };
        last_frame = Instant::now();
        backoff.reset();
        if frame.dropped_before > 0 {
            let before = dropped;
            dropped += u64::from(frame.dropped_before);
            let counters = tracker.counters();
            counters.frames_dropped = counters.frames_dropped.saturating_add(frame.dropped_before);
            // Logged when the total crosses a power of two: a steady loss does not flood.
            if (before + 1).next_power_of_two() <= dropped {
                tracing::warn!(camera = %camera.name, dropped_total = dropped, "the driver dropped frames (the daemon did not keep up, or the bus is saturated)");
            }
        }
        if frame.damaged {
            let counters = tracker.counters();
            counters.malformed += 1;
            counters.bytes += frame.data.len() as u64;
            tracker.report_if_due(crate::clock::now_ns());
            continue;
        }
        match v4l2_frame(&negotiated, frame.data, mjpeg) {
            Ok(view) => {
                if let Some(frames) = frames {
                    frames.write(camera.id, frame.mono_ns, None, &view);
                }
                let event = if camera.pulsed {
                    pairs.alternate(detector, camera.id, &body, &view, frame.mono_ns)
                } else {
                    Some(process_one(
                        detector,
                        camera.id,
                        &body,
                        &view,
                        frame.mono_ns,
                    ))
                };
                deliver_or_hold(tracker, planes, event, frame.data.len());
            }
            Err(e) => {
                let now = crate::clock::now_ns();
                let counters = tracker.counters();
                counters.malformed += 1;
                counters.bytes += frame.data.len() as u64;
                if counters.malformed.is_power_of_two() {
                    tracing::warn!(camera = %camera.name, error = %e, count = counters.malformed, "camera frame not readable");
                }
                tracker.report_if_due(now);
            }
        }
    }
    None
}

/// A V4L2 buffer as a frame the detector reads: GREY and YUYV in place, MJPEG decoded to luma.
fn v4l2_frame<'a>(
    negotiated: &Negotiated,
    data: &'a [u8],
    mjpeg: &'a mut MjpegDecoder,
) -> Result<Frame<'a>, String> {
    let (w, h) = (negotiated.width, negotiated.height);
    let stride = negotiated.bytes_per_line as usize;
    let frame = match negotiated.fourcc {
        raw::PIX_FMT_GREY => Frame::new(w, h, PixelFormat::Gray8, data, stride),
        raw::PIX_FMT_YUYV => Frame::new(w, h, PixelFormat::Yuyv, data, stride),
        raw::PIX_FMT_MJPEG => {
            let luma = mjpeg
                .decode_gray(data, w, h)
                .map_err(|e| format!("MJPEG frame: {e}"))?;
            Frame::packed(w, h, PixelFormat::Gray8, luma)
        }
        other => return Err(format!("format {} not readable", raw::fourcc_name(other))),
    };
    frame.map_err(|e| format!("{} frame: {e}", raw::fourcc_name(negotiated.fourcc)))
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::super::section;
    use super::*;
    use crate::laser::event::PlaneEvent;
    use crate::laser::synth::{gray_to_yuyv, render, PlanePose, SceneSettings};
    use crate::laser::{Detector, Image, RefusalReason};
    use crate::v4l2::sim::Sim;
    use umbra_msg::{device_kind, fixed_str, DeviceEntry};

    fn rig() -> Rig {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/laser/rig-640x360.toml");
        Rig::load(&path).unwrap()
    }

    fn scene(rig: &Rig) -> Image {
        let pose = PlanePose {
            distance_mm: 2000.0,
            theta_x_deg: 5.0,
            theta_y_deg: -8.0,
        };
        render(rig, &pose, &SceneSettings::default(), 3).image
    }

    fn v4l2_section(format: Option<PixelFormatChoice>) -> CameraSection {
        CameraSection {
            source: crate::laser::config::CameraSource::V4l2,
            device: Some(PathBuf::from("/dev/video9")),
            pixel_format: format,
            fps: 30.0,
            ..section(&[], None)
        }
    }

    /// Runs a camera thread on `open` until `until` says the events seen are enough (or
    /// 10 s pass), then stops it and returns every device entry and plane it sent.
    fn run<D: Driver>(
        camera: CameraSection,
        open: impl FnMut() -> std::io::Result<D> + Send + 'static,
        until: impl Fn(&[DeviceEntry], &[PlaneEvent]) -> bool,
    ) -> (Vec<DeviceEntry>, Vec<PlaneEvent>) {
        enum Seen {
            Device(Box<DeviceEntry>),
            Plane(Box<PlaneEvent>),
        }
        let rig = rig();
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
        let reports = {
            let tx = tx.clone();
            Inbox::new(move |r: crate::device::DeviceReport| {
                let _ = tx.send(Seen::Device(Box::new(r.entry)));
            })
        };
        let planes_inbox = Inbox::new(move |e| {
            if let CameraEvent::Plane(p) = e {
                let _ = tx.send(Seen::Plane(Box::new(p)));
            }
        });
        let (stop_tx, stop_rx) = watch::channel(false);
        let tracker = DeviceTracker::new(
            0,
            "cam",
            device_kind::CAMERA,
            Path::new("/dev/video9"),
            reports,
        );
        let thread = std::thread::spawn(move || {
            let camera = V4l2Camera {
                camera,
                rig,
                tracker,
                frames: None,
            };
            run_v4l2(camera, open, &planes_inbox, &stop_rx);
        });
        let (mut devices, mut planes) = (Vec::new(), Vec::new());
        let deadline = Instant::now() + Duration::from_secs(10);
        while !until(&devices, &planes) && Instant::now() < deadline {
            match rx.try_recv() {
                Ok(Seen::Device(entry)) => devices.push(*entry),
                Ok(Seen::Plane(p)) => planes.push(*p),
                Err(_) => std::thread::sleep(Duration::from_millis(5)),
            }
        }
        stop_tx.send(true).unwrap();
        thread.join().unwrap();
        while let Ok(event) = rx.try_recv() {
            if let Seen::Device(entry) = event {
                devices.push(*entry);
            }
        }
        (devices, planes)
    }

    fn sim(formats: &[u32], content: Vec<u8>) -> Sim {
        let mut sim = Sim::new(formats);
        sim.max_size = (640, 360);
        sim.contents = vec![content];
        sim
    }

    fn assert_planes(planes: &[PlaneEvent]) {
        assert!(planes.len() >= 3, "{} planes", planes.len());
        for p in planes {
            let plane = p.result.as_ref().expect("a plane");
            assert!(
                (plane.distance_mm - 2000.0).abs() < 20.0,
                "{}",
                plane.distance_mm
            );
            assert_eq!(p.camera_id, 0);
            // The driver's stamp (the simulated driver stamps 2 ms before the dequeue).
            assert!(
                p.frame_mono_ns > 0 && p.frame_mono_ns < crate::clock::monotonic_ns() - 2_000_000
            );
        }
    }

    #[test]
    fn grey_and_yuyv_frames_are_solved_in_place() {
        let rig = rig();
        let image = scene(&rig);
        let gray = image.data.clone();
        let (devices, planes) = run(
            v4l2_section(None),
            move || Ok(sim(&[raw::PIX_FMT_MJPEG, raw::PIX_FMT_GREY], gray.clone())),
            |_, p| p.len() >= 3,
        );
        assert_planes(&planes);
        // Counter reports go out at most once a second; the state change at once.
        let last = devices.last().unwrap();
        assert_eq!(last.state, device_state::RECEIVING);
        assert!(
            last.sentences_good >= 1 && last.bytes >= 640 * 360,
            "{last:?}"
        );
        assert_eq!(last.reconnects, 0);

        let yuyv = gray_to_yuyv(&image).data;
        let (_, planes) = run(
            v4l2_section(Some(PixelFormatChoice::Yuyv)),
            move || Ok(sim(&[raw::PIX_FMT_GREY, raw::PIX_FMT_YUYV], yuyv.clone())),
            |_, p| p.len() >= 3,
        );
        assert_planes(&planes);
    }

    #[test]
    fn frames_the_driver_drops_are_counted_on_devices() {
        let rig = rig();
        let gray = scene(&rig).data;
        // The driver skips sequence numbers 3, 4 and 9: three frames lost.
        let (devices, _) = run(
            v4l2_section(None),
            move || {
                let mut sim = sim(&[raw::PIX_FMT_GREY], gray.clone());
                sim.skip = vec![3, 4, 9];
                Ok(sim)
            },
            |d, _| d.iter().any(|e| e.frames_dropped >= 3),
        );
        let dropped = devices.iter().map(|e| e.frames_dropped).max();
        assert_eq!(dropped, Some(3), "{devices:?}");
    }

    #[test]
    fn mjpeg_frames_are_decoded_and_solved() {
        let rig = rig();
        let image = scene(&rig);
        let mut jpeg = Vec::new();
        jpeg_encoder::Encoder::new(&mut jpeg, 92)
            .encode(&image.data, 640, 360, jpeg_encoder::ColorType::Luma)
            .unwrap();
        let (_, planes) = run(
            v4l2_section(Some(PixelFormatChoice::Mjpg)),
            move || Ok(sim(&[raw::PIX_FMT_GREY, raw::PIX_FMT_MJPEG], jpeg.clone())),
            |_, p| p.len() >= 3,
        );
        assert_planes(&planes);
    }

    #[test]
    fn pulsed_lasers_give_one_plane_per_on_off_pair_whatever_the_phase() {
        let rig = rig();
        let pose = PlanePose {
            distance_mm: 5000.0,
            theta_x_deg: 5.0,
            theta_y_deg: -8.0,
        };
        let (on, off) = crate::laser::synth::render_pair(&rig, &pose, &SceneSettings::default(), 8);
        let mut truth = Detector::new(&rig);
        let want = truth
            .solve_with_laser_off(&on.image.as_frame(), &off.as_frame())
            .unwrap();
        for first_on in [true, false] {
            let (a, b) = if first_on {
                (on.image.data.clone(), off.data.clone())
            } else {
                (off.data.clone(), on.image.data.clone())
            };
            let camera = CameraSection {
                pulsed: true,
                ..v4l2_section(None)
            };
            let (devices, planes) = run(
                camera,
                move || {
                    let mut s = sim(&[raw::PIX_FMT_GREY], Vec::new());
                    s.contents = vec![a.clone(), b.clone()];
                    s.frames = Some(8);
                    Ok(s)
                },
                |d, _| d.last().is_some_and(|e| e.state == device_state::STALE),
            );
            // 8 frames, 4 pairs; each the laser-on frame solved with the other subtracted.
            assert_eq!(planes.len(), 4, "first frame on: {first_on}");
            for p in &planes {
                let got = p.result.as_ref().unwrap();
                assert_eq!(
                    got.distance_mm, want.distance_mm,
                    "first frame on: {first_on}"
                );
            }
            let last = devices.last().unwrap();
            assert_eq!(last.bytes, 8 * 640 * 360, "{last:?}");
        }
    }

    #[test]
    fn a_pair_without_a_laser_off_frame_is_refused_not_solved_wrong() {
        // The pulses stopped: both frames of every pair have the lasers on, and their
        // difference holds no spots.
        let rig = rig();
        let on = scene(&rig).data;
        let camera = CameraSection {
            pulsed: true,
            ..v4l2_section(None)
        };
        let (_, planes) = run(
            camera,
            move || {
                let mut s = sim(&[raw::PIX_FMT_GREY], on.clone());
                s.frames = Some(4);
                Ok(s)
            },
            |_, p| p.len() >= 2,
        );
        assert_eq!(planes.len(), 2);
        for p in &planes {
            let refusal = p.result.as_ref().unwrap_err();
            assert_eq!(refusal.reason, RefusalReason::TooFewSpots);
        }
    }

    #[test]
    fn a_camera_that_is_missing_or_unplugged_is_reopened() {
        let rig = rig();
        let gray = scene(&rig).data;
        let mut opens = 0;
        let (devices, planes) = run(
            v4l2_section(None),
            move || {
                opens += 1;
                match opens {
                    1 => Err(std::io::Error::from_raw_os_error(libc::ENOENT)),
                    2 => {
                        let mut s = sim(&[raw::PIX_FMT_GREY], gray.clone());
                        s.gone_after = Some(2);
                        Ok(s)
                    }
                    _ => Ok(sim(&[raw::PIX_FMT_GREY], gray.clone())),
                }
            },
            |d, p| p.len() >= 4 && d.last().is_some_and(|e| e.reconnects == 1),
        );
        assert!(planes.len() >= 4);
        let states: Vec<(u8, String)> = devices
            .iter()
            .map(|e| (e.state, fixed_str(&e.last_error).to_string()))
            .collect();
        let absent: Vec<&String> = states
            .iter()
            .filter(|(s, _)| *s == device_state::ABSENT)
            .map(|(_, e)| e)
            .collect();
        assert_eq!(absent.len(), 2, "{states:?}");
        assert_eq!(
            absent[0],
            "open /dev/video9: No such file or directory (os error 2)"
        );
        assert!(
            absent[1].starts_with("/dev/video9: VIDIOC_QBUF: No such device"),
            "{}",
            absent[1]
        );
        assert_eq!(devices.last().unwrap().reconnects, 1);
        assert_eq!(
            devices
                .iter()
                .filter(|e| e.state == device_state::OPEN)
                .count(),
            2,
            "{states:?}"
        );
    }

    #[test]
    fn a_device_that_cannot_give_the_rigs_frame_is_an_error_not_a_wrong_plane() {
        let (devices, planes) = run(
            v4l2_section(None),
            || {
                let mut s = Sim::new(&[raw::PIX_FMT_GREY]);
                s.max_size = (320, 180);
                Ok(s)
            },
            |d, _| !d.is_empty(),
        );
        assert!(planes.is_empty());
        let e = &devices[0];
        assert_eq!(e.state, device_state::ERROR);
        assert_eq!(
            fixed_str(&e.last_error),
            "/dev/video9: asked for GREY 640x360, the driver set GREY 320x180 (the rig's \
             intrinsics hold for its own frame size only)"
        );
    }

    #[test]
    fn damaged_and_unreadable_frames_are_counted_as_malformed() {
        let (devices, planes) = run(
            v4l2_section(None),
            || {
                let mut s = sim(&[raw::PIX_FMT_MJPEG], vec![0x42; 1000]);
                s.damaged = Some(1);
                Ok(s)
            },
            |d, _| d.last().is_some_and(|e| e.malformed >= 5),
        );
        assert!(planes.is_empty());
        let last = devices.last().unwrap();
        assert!(last.malformed >= 5 && last.sentences_good == 0, "{last:?}");
    }

    #[test]
    fn a_silent_camera_turns_stale() {
        let rig = rig();
        let gray = scene(&rig).data;
        let (devices, planes) = run(
            v4l2_section(None),
            move || {
                let mut s = sim(&[raw::PIX_FMT_GREY], gray.clone());
                s.frames = Some(2);
                Ok(s)
            },
            |d, _| d.last().is_some_and(|e| e.state == device_state::STALE),
        );
        assert_eq!(planes.len(), 2);
        assert_eq!(devices.last().unwrap().state, device_state::STALE);
    }
}
