//! Cameras: where their frames come from and the one step every frame takes, [`process`]:
//! detect the laser spots, solve for the plane, time it, and hand the result to the core as a
//! [`PlaneEvent`].
//!
//! Two sources, by `[[camera]] source`:
//!
//! - **files** ([`run_files`]): a tokio task loads the images once and replays them in a loop
//!   at `fps`. Detection runs inline on the task: it takes about 0.1 ms per frame (README,
//!   "Laser-visual positioning"), less than handing the frame to a blocking thread would.
//! - **bus** ([`spawn_bus`]): one dedicated thread for every bus camera subscribes to the
//!   `frames` topic, the one topic the daemon reads. iceoryx2 waits block, so they never run on
//!   a tokio worker; the thread sleeps on the topic's listener, runs the detector on each
//!   sample in place in shared memory (nothing is copied) and sends the result to the core.
//!
//! Counters on `devices`: frames that gave a plane are `sentences_good`, refused frames
//! `ignored`, frames that could not be read or do not fit (unknown format, wrong size, larger
//! than a `CameraFrame` carries) `malformed`.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use tokio::sync::{mpsc, watch};
use umbra_msg::{device_state, frame_format, mono_now_ns, BusConfig, CameraFrame};

use crate::config::CameraSection;
use crate::device::DeviceTracker;
use crate::laser::{
    read_image, Detector, Frame, Image, PixelFormat, PlaneSolution, Refusal, RefusalReason, Rig,
};
use crate::CoreEvent;

/// One processed frame of one camera.
#[derive(Debug, Clone)]
pub struct PlaneEvent {
    /// The camera's configured id.
    pub camera_id: u32,
    /// CLOCK_MONOTONIC (ns) when the frame was taken or arrived.
    pub frame_mono_ns: u64,
    /// Time spent detecting and solving, ns.
    pub processing_ns: u64,
    /// The plane, or why there is none.
    pub result: Result<PlaneSolution, Refusal>,
}

/// Detects and solves one frame.
pub fn process(
    detector: &mut Detector,
    camera_id: u32,
    frame: &Frame<'_>,
    frame_mono_ns: u64,
) -> PlaneEvent {
    let start = Instant::now();
    let result = detector.solve(frame);
    let processing_ns = u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX);
    PlaneEvent {
        camera_id,
        frame_mono_ns,
        processing_ns,
        result,
    }
}

/// Counts a processed frame on its device and sends it to the core.
fn deliver(
    tracker: &mut DeviceTracker,
    events: &mpsc::UnboundedSender<CoreEvent>,
    event: PlaneEvent,
    bytes: usize,
) {
    let now = mono_now_ns();
    let counters = tracker.counters();
    counters.bytes += bytes as u64;
    counters.last_rx_mono_ns = now;
    match &event.result {
        Ok(_) => counters.sentences_good += 1,
        Err(r) if r.reason == RefusalReason::FrameSizeMismatch => counters.malformed += 1,
        Err(_) => counters.ignored += 1,
    }
    tracker.set_state(device_state::RECEIVING, now);
    tracker.report_if_due(now);
    // The core only goes away at shutdown.
    let _ = events.send(CoreEvent::Plane(Box::new(event)));
}

/// The device path shown for a camera: its image directory (files), or its rig (bus).
pub(crate) fn device_path(camera: &CameraSection) -> PathBuf {
    match (&camera.dir, camera.files.first()) {
        (Some(dir), _) => dir.clone(),
        (None, Some(file)) => file.parent().unwrap_or(Path::new("/")).to_path_buf(),
        (None, None) => camera.rig.clone(),
    }
}

/// The images of a files camera: `files` in order, or `dir`'s `.pgm` and `.png` files in name
/// order.
fn image_paths(camera: &CameraSection) -> Result<Vec<PathBuf>, String> {
    let Some(dir) = &camera.dir else {
        return Ok(camera.files.clone());
    };
    let entries = std::fs::read_dir(dir).map_err(|e| format!("read dir {}: {e}", dir.display()))?;
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| e.eq_ignore_ascii_case("pgm") || e.eq_ignore_ascii_case("png"))
        })
        .collect();
    paths.sort();
    Ok(paths)
}

/// A files camera: loads its images, then replays them in a loop at `fps` until stopped.
pub(crate) async fn run_files(
    camera: CameraSection,
    rig: Rig,
    mut tracker: DeviceTracker,
    events: mpsc::UnboundedSender<CoreEvent>,
    mut stop: watch::Receiver<bool>,
) {
    let mut images: Vec<Image> = Vec::new();
    let mut last_error = None;
    match image_paths(&camera) {
        Ok(paths) => {
            for path in paths {
                match read_image(&path) {
                    Ok(image) => images.push(image),
                    Err(e) => {
                        tracker.counters().malformed += 1;
                        tracing::warn!(camera = %camera.name, image = %path.display(), error = %e, "image not readable");
                        last_error = Some(format!("{}: {e}", path.display()));
                    }
                }
            }
        }
        Err(e) => last_error = Some(e),
    }
    let now = mono_now_ns();
    if images.is_empty() {
        let error = last_error.unwrap_or_else(|| "no images to replay".to_string());
        tracing::error!(camera = %camera.name, %error, "camera has nothing to replay");
        tracker.fail(device_state::ERROR, &error, now);
        let _ = stop.changed().await;
        return;
    }
    match last_error {
        Some(error) => tracker.fail(device_state::OPEN, &error, now),
        None => tracker.set_state(device_state::OPEN, now),
    }
    let mut detector = Detector::new(&rig);
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / camera.fps));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    for image in images.iter().cycle() {
        tokio::select! {
            biased;
            _ = stop.changed() => return,
            _ = tick.tick() => {}
        }
        let event = process(&mut detector, camera.id, &image.as_frame(), mono_now_ns());
        deliver(&mut tracker, &events, event, image.data.len());
    }
}

/// A camera whose frames come over the bus.
pub(crate) struct BusCamera {
    /// Its configured id.
    pub id: u32,
    /// Its detector (rig and tracking state).
    pub detector: Detector,
    /// Its entry on `devices`.
    pub tracker: DeviceTracker,
}

/// How long the frames thread sleeps at most before looking at the stop flag.
const STOP_POLL: Duration = Duration::from_millis(100);

/// Starts the thread that reads `frames` for every bus camera; it ends when `stop` turns true
/// or its sender goes.
pub(crate) fn spawn_bus(
    bus: BusConfig,
    cameras: Vec<BusCamera>,
    events: mpsc::UnboundedSender<CoreEvent>,
    stop: watch::Receiver<bool>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("umbrad-frames".to_string())
        .spawn(move || run_bus(&bus, cameras, &events, &stop))
}

fn stopped(stop: &watch::Receiver<bool>) -> bool {
    *stop.borrow() || stop.has_changed().is_err()
}

fn run_bus(
    bus: &BusConfig,
    mut cameras: Vec<BusCamera>,
    events: &mpsc::UnboundedSender<CoreEvent>,
    stop: &watch::Receiver<bool>,
) {
    let fail_all = |cameras: &mut Vec<BusCamera>, error: &str| {
        tracing::error!(%error, "cannot read the frames topic");
        for camera in cameras.iter_mut() {
            camera
                .tracker
                .fail(device_state::ERROR, error, mono_now_ns());
        }
    };
    // iceoryx2 ports are not Send: everything is made on this thread.
    let opened = umbra_msg::create_node(bus, "umbrad-frames", false).and_then(|node| {
        let service = umbra_msg::open_frames(&node, bus)?;
        let events = umbra_msg::open_frame_events(&node, bus)?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| umbra_msg::BusError::Iceoryx(format!("frames subscriber: {e:?}")))?;
        let listener = events
            .listener_builder()
            .create()
            .map_err(|e| umbra_msg::BusError::Iceoryx(format!("frames listener: {e:?}")))?;
        Ok((node, service, events, subscriber, listener))
    });
    let (_node, _service, _events, subscriber, listener) = match opened {
        Ok(ports) => ports,
        Err(e) => {
            fail_all(&mut cameras, &e.to_string());
            while !stopped(stop) {
                std::thread::sleep(STOP_POLL);
            }
            return;
        }
    };
    let now = mono_now_ns();
    for camera in &mut cameras {
        camera.tracker.set_state(device_state::OPEN, now);
    }
    let mut unknown_cameras = 0u64;
    while !stopped(stop) {
        if let Err(e) = listener.timed_wait(|_| {}, STOP_POLL) {
            tracing::debug!(error = ?e, "frames wait interrupted");
        }
        loop {
            match subscriber.receive() {
                Ok(Some(sample)) => {
                    let frame: &CameraFrame = sample.payload();
                    match cameras.iter_mut().find(|c| c.id == frame.camera_id) {
                        Some(camera) => handle_frame(camera, frame, events),
                        None => {
                            unknown_cameras += 1;
                            if unknown_cameras.is_power_of_two() {
                                tracing::warn!(
                                    camera_id = frame.camera_id,
                                    count = unknown_cameras,
                                    "frame of an unconfigured camera ignored"
                                );
                            }
                        }
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(error = ?e, "frames receive failed");
                    break;
                }
            }
        }
        let now = mono_now_ns();
        for camera in &mut cameras {
            camera.tracker.report_if_due(now);
        }
    }
}

/// Checks a frame from the bus and, when it is one, processes it in place.
fn handle_frame(
    camera: &mut BusCamera,
    frame: &CameraFrame,
    events: &mpsc::UnboundedSender<CoreEvent>,
) {
    let arrived = mono_now_ns();
    match frame_view(frame) {
        Ok(view) => {
            let taken = if frame.header.mono_ns != 0 {
                frame.header.mono_ns
            } else {
                arrived
            };
            let event = process(&mut camera.detector, camera.id, &view, taken);
            deliver(&mut camera.tracker, events, event, view.data.len());
        }
        Err(error) => {
            camera.tracker.counters().malformed += 1;
            camera.tracker.fail(camera.tracker.state(), &error, arrived);
        }
    }
}

/// The frame's pixels as a [`Frame`], borrowed from the sample; why not, for a frame that
/// does not describe itself consistently.
fn frame_view(frame: &CameraFrame) -> Result<Frame<'_>, String> {
    let format = match frame.format {
        frame_format::GRAY8 => PixelFormat::Gray8,
        frame_format::YUYV => PixelFormat::Yuyv,
        frame_format::RGB8 => PixelFormat::Rgb8,
        other => return Err(format!("frame format code {other} unknown")),
    };
    let len = usize::try_from(frame.byte_len).unwrap_or(usize::MAX);
    if len > umbra_msg::MAX_FRAME_BYTES {
        return Err(format!(
            "frame of {len} bytes is larger than a frame carries ({})",
            umbra_msg::MAX_FRAME_BYTES
        ));
    }
    let stride = usize::try_from(frame.stride).unwrap_or(usize::MAX);
    Frame::new(frame.width, frame.height, format, frame.bytes(), stride)
        .map_err(|e| format!("bad frame: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn zeroed_frame() -> Box<CameraFrame> {
        // SAFETY: CameraFrame is integers and byte arrays only: all zeros is a valid value.
        // (Too big for the stack of a test thread.)
        unsafe { Box::<CameraFrame>::new_zeroed().assume_init() }
    }

    fn gray_frame(width: u32, height: u32) -> Box<CameraFrame> {
        let mut frame = zeroed_frame();
        frame.width = width;
        frame.height = height;
        frame.stride = width;
        frame.byte_len = width * height;
        frame.format = frame_format::GRAY8;
        frame
    }

    #[test]
    fn bus_frames_are_viewed_in_place() {
        let mut frame = gray_frame(8, 4);
        frame.data[9] = 200;
        let view = frame_view(&frame).unwrap();
        assert_eq!((view.width, view.height, view.stride), (8, 4, 8));
        assert_eq!(view.format, PixelFormat::Gray8);
        assert_eq!(view.data.len(), 32);
        assert_eq!(view.data.as_ptr(), frame.data.as_ptr());
        frame.format = frame_format::YUYV;
        frame.stride = 16;
        frame.byte_len = 64;
        assert_eq!(frame_view(&frame).unwrap().format, PixelFormat::Yuyv);
    }

    #[test]
    fn inconsistent_bus_frames_are_refused() {
        let mut frame = gray_frame(8, 4);
        frame.format = 9;
        assert!(frame_view(&frame).unwrap_err().contains("format code 9"));

        let mut frame = gray_frame(8, 4);
        frame.byte_len = umbra_msg::MAX_FRAME_BYTES as u32 + 1;
        assert!(frame_view(&frame).unwrap_err().contains("larger than"));

        let mut frame = gray_frame(8, 4);
        frame.byte_len = 31;
        assert!(frame_view(&frame).unwrap_err().starts_with("bad frame"));

        let mut frame = gray_frame(8, 4);
        frame.stride = 7;
        assert!(frame_view(&frame).is_err());

        let frame = gray_frame(0, 4);
        assert!(frame_view(&frame).is_err());
    }

    fn section(files: &[&str], dir: Option<&str>) -> CameraSection {
        CameraSection {
            id: 0,
            name: "c".to_string(),
            rig: PathBuf::from("/etc/umbra/rigs/r.toml"),
            source: crate::config::CameraSource::Files,
            files: files.iter().map(PathBuf::from).collect(),
            dir: dir.map(PathBuf::from),
            fps: 10.0,
            mount: Default::default(),
            loaded_rig: None,
        }
    }

    #[test]
    fn a_files_camera_is_shown_by_its_image_directory() {
        assert_eq!(
            device_path(&section(&["/data/a/1.png", "/data/b/2.png"], None)),
            PathBuf::from("/data/a")
        );
        assert_eq!(
            device_path(&section(&[], Some("/data/frames"))),
            PathBuf::from("/data/frames")
        );
    }

    #[test]
    fn a_directory_replays_its_images_in_name_order() {
        let dir = std::env::temp_dir().join(format!("umbrad-camera-dir-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for name in ["b.PNG", "a.pgm", "notes.txt", "c.png"] {
            std::fs::write(dir.join(name), b"").unwrap();
        }
        let paths = image_paths(&section(&[], dir.to_str())).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        let names: Vec<_> = paths
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["a.pgm", "b.PNG", "c.png"]);
        assert!(image_paths(&section(&[], Some("/no/such/dir")))
            .unwrap_err()
            .contains("/no/such/dir"));
    }
}
