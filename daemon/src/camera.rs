//! Cameras: where their frames come from and the one step every frame takes, [`process`]:
//! detect the laser spots, solve for the plane, time it, and hand the result to the core as a
//! [`PlaneEvent`].
//!
//! Three sources, by `[[camera]] source`:
//!
//! - **v4l2** ([`spawn_v4l2`]): a thread per camera captures from the device
//!   ([`crate::v4l2::capture`]), detects in the driver's buffer in place (MJPEG decoded to
//!   luma first), and reopens the device with backoff when it fails or goes.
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
//! than a `CameraFrame` carries, damaged or undecodable V4L2 buffers) `malformed`.
//!
//! Every plane is also given in the body frame, through the camera's mount ([`BodyPose`]).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use tokio::sync::watch;
use umbra_msg::{device_state, frame_flags, frame_format, mono_now_ns, BusConfig, CameraFrame};

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::config::{CameraMount, CameraSection, PixelFormatChoice};
use crate::device::{Backoff, DeviceTracker, Inbox};
use crate::laser::{
    read_image, Detector, Frame, Image, PixelFormat, PlaneSolution, Refusal, RefusalReason, Rig,
};
use crate::v4l2::capture::{Capture, CaptureError, FormatChoice, Negotiated, Settings};
use crate::v4l2::device::{Device, Driver};
use crate::v4l2::mjpeg::MjpegDecoder;
use crate::v4l2::raw;

/// Starts every configured camera, with its tracker from `registry`: a task per files
/// camera, a thread per V4L2 camera, one thread for every bus camera; a task joins each
/// thread once the daemon stops.
pub(crate) fn spawn(
    cameras: &[CameraSection],
    bus: &BusConfig,
    registry: &mut crate::device::DeviceRegistry,
    planes: Inbox<PlaneEvent>,
    stop: &watch::Receiver<bool>,
    tasks: &mut tokio::task::JoinSet<()>,
) {
    use crate::config::CameraSource;
    let mut bus_cameras = Vec::new();
    for camera in cameras {
        let Some(rig) = camera.rig() else {
            // Loading the configuration loads the rig; a config built by code may skip it.
            tracing::error!(camera = %camera.name, "camera without a loaded rig: not started");
            continue;
        };
        let path = match camera.source {
            CameraSource::Files => device_path(camera),
            CameraSource::Bus => camera.rig.clone(),
            CameraSource::V4l2 => camera.device.clone().unwrap_or_default(),
        };
        let tracker = registry.tracker(&camera.name, umbra_msg::device_kind::CAMERA, &path);
        match camera.source {
            CameraSource::Files => {
                tasks.spawn(run_files(
                    camera.clone(),
                    rig.clone(),
                    tracker,
                    planes.clone(),
                    stop.clone(),
                ));
            }
            CameraSource::Bus => bus_cameras.push(BusCamera {
                id: camera.id,
                detector: Detector::new(rig),
                body: BodyPose::from_mount(&camera.mount),
                pairs: PulsePairs::default(),
                tracker,
            }),
            CameraSource::V4l2 => {
                let v4l2 = V4l2Camera {
                    camera: camera.clone(),
                    rig: rig.clone(),
                    tracker,
                };
                match spawn_v4l2(v4l2, planes.clone(), stop.clone()) {
                    Ok(thread) => join_at_stop(tasks, stop, thread, "camera"),
                    Err(e) => {
                        tracing::error!(camera = %camera.name, error = %e, "cannot start the camera thread")
                    }
                }
            }
        }
    }
    if !bus_cameras.is_empty() {
        match spawn_bus(bus.clone(), bus_cameras, planes, stop.clone()) {
            Ok(thread) => join_at_stop(tasks, stop, thread, "frames"),
            Err(e) => tracing::error!(error = %e, "cannot start the frames thread"),
        }
    }
}

/// Has a task join a device thread once the daemon stops (the thread watches `stop` too).
fn join_at_stop(
    tasks: &mut tokio::task::JoinSet<()>,
    stop: &watch::Receiver<bool>,
    thread: std::thread::JoinHandle<()>,
    what: &'static str,
) {
    let mut stop = stop.clone();
    tasks.spawn(async move {
        let _ = stop.changed().await;
        if let Ok(Err(_)) = tokio::task::spawn_blocking(move || thread.join()).await {
            tracing::error!(thread = what, "a device thread panicked");
        }
    });
}

/// Where a camera sits on the body: the rigid transform from camera coordinates (x right, y
/// down, z forward) to body coordinates (x forward, y left, z up), from its `mount`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyPose {
    /// Body-from-camera rotation.
    rotation: Matrix3<f64>,
    /// The camera's projection centre in the body frame, mm.
    origin_mm: Vector3<f64>,
}

impl BodyPose {
    /// The pose of a camera mounted at `mount`: with no rotation it looks forward (its z along
    /// body x), its x to the right (body −y), its y down (body −z); the mount's rotation is
    /// `Rz(yaw)·Ry(pitch)·Rx(roll)` on top (yaw left positive, pitch positive looking down).
    pub fn from_mount(mount: &CameraMount) -> Self {
        #[rustfmt::skip]
        let level = Matrix3::new(
            0.0, 0.0, 1.0,
            -1.0, 0.0, 0.0,
            0.0, -1.0, 0.0,
        );
        let turn = Rotation3::from_euler_angles(
            mount.roll_deg.to_radians(),
            mount.pitch_deg.to_radians(),
            mount.yaw_deg.to_radians(),
        );
        Self {
            rotation: turn.matrix() * level,
            origin_mm: Vector3::new(mount.x_m, mount.y_m, mount.z_m) * 1000.0,
        }
    }

    /// A plane `n·p = d` of the camera frame (`normal`, `perpendicular_mm`) in the body frame:
    /// its normal and its distance from the body origin along that normal, mm.
    pub fn plane(&self, normal: [f64; 3], perpendicular_mm: f64) -> ([f64; 3], f64) {
        let n = self.rotation * Vector3::from(normal);
        (n.into(), perpendicular_mm + n.dot(&self.origin_mm))
    }
}

/// One processed frame of one camera.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlaneEvent {
    /// The camera's configured id.
    pub camera_id: u32,
    /// The plane's normal in the body frame (NaN when refused).
    pub body_normal: [f64; 3],
    /// The plane's distance from the body origin, mm (NaN when refused).
    pub body_perpendicular_mm: f64,
    /// CLOCK_MONOTONIC (ns) when the frame was taken or arrived.
    pub frame_mono_ns: u64,
    /// Time spent detecting and solving, ns.
    pub processing_ns: u64,
    /// The plane, or why there is none.
    pub result: Result<PlaneSolution, Refusal>,
}

/// Detects and solves one frame of the camera at `body`.
pub fn process(
    detector: &mut Detector,
    camera_id: u32,
    body: &BodyPose,
    frame: &Frame<'_>,
    frame_mono_ns: u64,
) -> PlaneEvent {
    process_pair(
        detector,
        camera_id,
        body,
        frame,
        None,
        frame_mono_ns,
        Instant::now(),
    )
}

/// Detects and solves a laser-on frame, with its laser-off partner subtracted when there is
/// one; the processing time counts from `start`.
fn process_pair(
    detector: &mut Detector,
    camera_id: u32,
    body: &BodyPose,
    frame: &Frame<'_>,
    laser_off: Option<&Frame<'_>>,
    frame_mono_ns: u64,
    start: Instant,
) -> PlaneEvent {
    let result = match laser_off {
        Some(off) => detector.solve_with_laser_off(frame, off),
        None => detector.solve(frame),
    };
    let (body_normal, body_perpendicular_mm) = match &result {
        Ok(plane) => body.plane(plane.normal, plane.perpendicular_mm),
        Err(_) => ([f64::NAN; 3], f64::NAN),
    };
    let processing_ns = u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX);
    PlaneEvent {
        camera_id,
        body_normal,
        body_perpendicular_mm,
        frame_mono_ns,
        processing_ns,
        result,
    }
}

/// The longest a held frame waits for its partner of a laser on/off pair, ns.
const PULSE_PARTNER_MAX_NS: u64 = 1_000_000_000;

/// The first frame of a laser on/off pair, copied (its source reuses the memory), until its
/// partner comes.
#[derive(Debug, Default)]
pub(crate) struct PulsePairs {
    held: Option<(Image, u64)>,
    /// The last pair's buffer, for the next copy.
    spare: Vec<u8>,
}

impl PulsePairs {
    /// Keeps a packed copy of `frame`, taken at `mono_ns`.
    fn hold(&mut self, frame: &Frame<'_>, mono_ns: u64) {
        let mut data = match self.held.take() {
            Some((image, _)) => image.data,
            None => std::mem::take(&mut self.spare),
        };
        let row = frame.width as usize * frame.format.bytes_per_pixel();
        data.clear();
        for r in 0..frame.height as usize {
            data.extend_from_slice(&frame.data[r * frame.stride..r * frame.stride + row]);
        }
        let image = Image {
            width: frame.width,
            height: frame.height,
            format: frame.format,
            data,
        };
        self.held = Some((image, mono_ns));
    }

    /// The held frame, if it can pair with `frame` taken at `mono_ns`: same size and format,
    /// and recent.
    fn partner(&mut self, frame: &Frame<'_>, mono_ns: u64) -> Option<(Image, u64)> {
        let (image, held_ns) = self.held.take()?;
        let fits = (image.width, image.height, image.format)
            == (frame.width, frame.height, frame.format)
            && mono_ns.saturating_sub(held_ns) <= PULSE_PARTNER_MAX_NS;
        if fits {
            Some((image, held_ns))
        } else {
            self.spare = image.data;
            None
        }
    }

    /// Frames that alternate lasers on and off: the first of a pair is held, the second
    /// completes it, and whichever has the lasers on is solved with the other subtracted. One
    /// event per pair.
    fn alternate(
        &mut self,
        detector: &mut Detector,
        camera_id: u32,
        body: &BodyPose,
        frame: &Frame<'_>,
        mono_ns: u64,
    ) -> Option<PlaneEvent> {
        let start = Instant::now();
        let Some((held, held_ns)) = self.partner(frame, mono_ns) else {
            self.hold(frame, mono_ns);
            return None;
        };
        let other = held.as_frame();
        let event = match detector.laser_on_in_first(frame, &other) {
            Some(true) => process_pair(
                detector,
                camera_id,
                body,
                frame,
                Some(&other),
                mono_ns,
                start,
            ),
            Some(false) => process_pair(
                detector,
                camera_id,
                body,
                &other,
                Some(frame),
                held_ns,
                start,
            ),
            // Not the rig's size: solved alone, which refuses it by name.
            None => process_pair(detector, camera_id, body, frame, None, mono_ns, start),
        };
        self.spare = held.data;
        Some(event)
    }

    /// Frames that say whether they are laser-off (bus frames): a laser-off frame is held; a
    /// laser-on frame is solved with the held one subtracted when it fits, alone otherwise.
    fn flagged(
        &mut self,
        detector: &mut Detector,
        camera_id: u32,
        body: &BodyPose,
        frame: &Frame<'_>,
        laser_off: bool,
        mono_ns: u64,
    ) -> Option<PlaneEvent> {
        if laser_off {
            self.hold(frame, mono_ns);
            return None;
        }
        let start = Instant::now();
        let partner = self.partner(frame, mono_ns);
        let off = partner.as_ref().map(|(image, _)| image.as_frame());
        let event = process_pair(
            detector,
            camera_id,
            body,
            frame,
            off.as_ref(),
            mono_ns,
            start,
        );
        if let Some((image, _)) = partner {
            self.spare = image.data;
        }
        Some(event)
    }
}

/// Counts a processed frame on its device and sends it to the core.
fn deliver(
    tracker: &mut DeviceTracker,
    planes: &Inbox<PlaneEvent>,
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
    planes.send(event);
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
    planes: Inbox<PlaneEvent>,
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
    let body = BodyPose::from_mount(&camera.mount);
    let mut pairs = PulsePairs::default();
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / camera.fps));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    for image in images.iter().cycle() {
        tokio::select! {
            biased;
            _ = stop.changed() => return,
            _ = tick.tick() => {}
        }
        let frame = image.as_frame();
        let now = mono_now_ns();
        let event = if camera.pulsed {
            pairs.alternate(&mut detector, camera.id, &body, &frame, now)
        } else {
            Some(process(&mut detector, camera.id, &body, &frame, now))
        };
        deliver_or_hold(&mut tracker, &planes, event, image.data.len());
    }
}

/// [`deliver`]s the event a frame gave; a frame held for its laser on/off partner only counts
/// its bytes.
fn deliver_or_hold(
    tracker: &mut DeviceTracker,
    planes: &Inbox<PlaneEvent>,
    event: Option<PlaneEvent>,
    bytes: usize,
) {
    match event {
        Some(event) => deliver(tracker, planes, event, bytes),
        None => {
            let now = mono_now_ns();
            let counters = tracker.counters();
            counters.bytes += bytes as u64;
            counters.last_rx_mono_ns = now;
            tracker.report_if_due(now);
        }
    }
}

/// A camera whose frames come over the bus.
pub(crate) struct BusCamera {
    /// Its configured id.
    pub id: u32,
    /// Its detector (rig and tracking state).
    pub detector: Detector,
    /// Where it sits on the body.
    pub body: BodyPose,
    /// Its last laser-off frame, for the next laser-on one.
    pub pairs: PulsePairs,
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
    planes: Inbox<PlaneEvent>,
    stop: watch::Receiver<bool>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("umbrad-frames".to_string())
        .spawn(move || run_bus(&bus, cameras, &planes, &stop))
}

fn stopped(stop: &watch::Receiver<bool>) -> bool {
    *stop.borrow() || stop.has_changed().is_err()
}

fn run_bus(
    bus: &BusConfig,
    mut cameras: Vec<BusCamera>,
    planes: &Inbox<PlaneEvent>,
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
                        Some(camera) => handle_frame(camera, frame, planes),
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
fn handle_frame(camera: &mut BusCamera, frame: &CameraFrame, planes: &Inbox<PlaneEvent>) {
    let arrived = mono_now_ns();
    match frame_view(frame) {
        Ok(view) => {
            let taken = if frame.header.mono_ns != 0 {
                frame.header.mono_ns
            } else {
                arrived
            };
            let laser_off = frame.flags & frame_flags::LASER_OFF != 0;
            let event = camera.pairs.flagged(
                &mut camera.detector,
                camera.id,
                &camera.body,
                &view,
                laser_off,
                taken,
            );
            deliver_or_hold(&mut camera.tracker, planes, event, view.data.len());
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

/// A V4L2 camera: what its thread needs.
pub(crate) struct V4l2Camera {
    /// Its configuration (`device` is set: validation requires it).
    pub camera: CameraSection,
    /// Its rig.
    pub rig: Rig,
    /// Its entry on `devices`.
    pub tracker: DeviceTracker,
}

/// Buffers asked of the driver: one being read, one being filled, two for jitter.
const V4L2_BUFFERS: u32 = 4;
/// First and longest wait before a V4L2 device is opened again.
const V4L2_BACKOFF: (Duration, Duration) = (Duration::from_millis(250), Duration::from_secs(5));

/// Starts the thread of one V4L2 camera; it ends when `stop` turns true or its sender goes.
pub(crate) fn spawn_v4l2(
    camera: V4l2Camera,
    planes: Inbox<PlaneEvent>,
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
    planes: &Inbox<PlaneEvent>,
    stop: &watch::Receiver<bool>,
) {
    let V4l2Camera {
        camera,
        rig,
        mut tracker,
    } = camera;
    let device = camera.device.clone().unwrap_or_default();
    let settings = v4l2_settings(&camera, &rig);
    let mut detector = Detector::new(&rig);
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
                tracker.set_state(device_state::OPEN, mono_now_ns());
                match stream(
                    &camera,
                    &mut capture,
                    &mut detector,
                    &mut mjpeg,
                    &mut tracker,
                    planes,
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
        tracker.fail(state, &error, mono_now_ns());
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
    detector: &mut Detector,
    mjpeg: &mut MjpegDecoder,
    tracker: &mut DeviceTracker,
    planes: &Inbox<PlaneEvent>,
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
                let now = mono_now_ns();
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
            // Logged when the total crosses a power of two: a steady loss does not flood.
            if (before + 1).next_power_of_two() <= dropped {
                tracing::warn!(camera = %camera.name, dropped_total = dropped, "the driver dropped frames (the daemon did not keep up, or the bus is saturated)");
            }
        }
        if frame.damaged {
            let counters = tracker.counters();
            counters.malformed += 1;
            counters.bytes += frame.data.len() as u64;
            tracker.report_if_due(mono_now_ns());
            continue;
        }
        match v4l2_frame(&negotiated, frame.data, mjpeg) {
            Ok(view) => {
                let event = if camera.pulsed {
                    pairs.alternate(detector, camera.id, &body, &view, frame.mono_ns)
                } else {
                    Some(process(detector, camera.id, &body, &view, frame.mono_ns))
                };
                deliver_or_hold(tracker, planes, event, frame.data.len());
            }
            Err(e) => {
                let now = mono_now_ns();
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

    #[test]
    fn planes_turn_into_the_body_frame_by_the_mount() {
        let close = |a: ([f64; 3], f64), b: ([f64; 3], f64)| {
            a.0.iter().zip(&b.0).all(|(x, y)| (x - y).abs() < 1e-12) && (a.1 - b.1).abs() < 1e-9
        };
        let mount = |x_m, z_m, roll_deg, pitch_deg, yaw_deg| {
            BodyPose::from_mount(&CameraMount {
                x_m,
                y_m: 0.0,
                z_m,
                roll_deg,
                pitch_deg,
                yaw_deg,
            })
        };
        // A wall straight ahead of a level camera 0.4 m forward of the origin: 2 m from the
        // camera, 2.4 m from the origin, its normal along body x.
        let level = mount(0.4, 0.3, 0.0, 0.0, 0.0);
        assert!(close(
            level.plane([0.0, 0.0, 1.0], 2000.0),
            ([1.0, 0.0, 0.0], 2400.0)
        ));
        // Camera axes: its x (right) is body -y, its y (down) is body -z.
        assert!(close(
            level.plane([1.0, 0.0, 0.0], 100.0),
            ([0.0, -1.0, 0.0], 100.0)
        ));
        assert!(close(
            level.plane([0.0, 1.0, 0.0], 100.0),
            ([0.0, 0.0, -1.0], 100.0 - 300.0)
        ));
        // Pitched down 90°: it looks at the ground, 0.3 m + 1.2 m below the origin.
        let down = mount(0.0, 0.3, 0.0, 90.0, 0.0);
        assert!(close(
            down.plane([0.0, 0.0, 1.0], 1500.0),
            ([0.0, 0.0, -1.0], 1200.0)
        ));
        // Yawed 90° left: it looks along body y.
        let left = mount(0.0, 0.0, 0.0, 0.0, 90.0);
        assert!(close(
            left.plane([0.0, 0.0, 1.0], 800.0),
            ([0.0, 1.0, 0.0], 800.0)
        ));
        // Rolled 90° (about its axis, which is body x): its right points down.
        let rolled = mount(0.0, 0.0, 90.0, 0.0, 0.0);
        assert!(close(
            rolled.plane([1.0, 0.0, 0.0], 50.0),
            ([0.0, 0.0, -1.0], 50.0)
        ));
    }

    mod v4l2_thread {
        use super::*;
        use crate::laser::synth::{gray_to_yuyv, render, PlanePose, SceneSettings};
        use crate::v4l2::sim::Sim;
        use umbra_msg::{device_kind, fixed_str, DeviceEntry};

        fn rig() -> Rig {
            let path =
                Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/laser/rig-640x360.toml");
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
                source: crate::config::CameraSource::V4l2,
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
            let planes_inbox = Inbox::new(move |p| {
                let _ = tx.send(Seen::Plane(Box::new(p)));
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
                assert!(p.frame_mono_ns > 0 && p.frame_mono_ns < mono_now_ns() - 2_000_000);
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
            let (on, off) =
                crate::laser::synth::render_pair(&rig, &pose, &SceneSettings::default(), 8);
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

    fn section(files: &[&str], dir: Option<&str>) -> CameraSection {
        CameraSection {
            id: 0,
            name: "c".to_string(),
            rig: PathBuf::from("/etc/umbra/rigs/r.toml"),
            source: crate::config::CameraSource::Files,
            files: files.iter().map(PathBuf::from).collect(),
            dir: dir.map(PathBuf::from),
            device: None,
            pixel_format: None,
            pulsed: false,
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
