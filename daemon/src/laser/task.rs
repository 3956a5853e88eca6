//! What every camera source shares, and the one place that starts them.
//!
//! Each frame, whatever its source (`laser/source/`), takes one step, [`process`]: detect the
//! laser spots, solve for the plane, time it, and give the plane in the body frame too, through
//! the camera's mount ([`BodyPose`]). Pulsed lasers pair each laser-on frame with its laser-off
//! neighbour first (`PulsePairs`). `deliver` counts the result on the camera's device and
//! hands it to the core as a [`PlaneEvent`], the laser domain's output.
//!
//! `spawn` starts every configured camera: a tokio task per files camera, a thread per V4L2
//! camera, one thread for all the bus cameras, and a task that joins each thread at stop.

use std::time::Instant;

use crate::clock;
use tokio::sync::watch;
use tokio::task::JoinSet;
use umbra_msg::{device_kind, device_state};

use super::config::{CameraSection, CameraSource};
use super::sight::Sighter;
use super::source::bus::{spawn_bus, BusCamera};
use super::source::files::{device_path, run_files};
use super::source::v4l2::{spawn_v4l2, V4l2Camera};
use super::view::{SeenSpot, ViewRefusal};
use super::{Detector, Frame, Image, PlaneSolution, Refusal, RefusalReason};
use crate::body::BodyPose;
use crate::device::{DeviceTracker, Inbox};

/// One processed frame of one camera: the laser path's output, and what the core records.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlaneEvent {
    /// The camera's configured id.
    pub camera_id: u32,
    /// The plane's normal in the body frame (NaN when refused).
    pub body_normal: [f64; 3],
    /// The plane's distance from the body origin, mm (NaN when refused).
    pub body_perpendicular_mm: f64,
    /// The centre of the spots the fit used, body frame, mm (NaN when refused): where on
    /// the surface the plane was seen.
    #[serde(default = "unknown_point")]
    pub body_spots_mm: [f64; 3],
    /// CLOCK_MONOTONIC (ns) when the frame was taken or arrived.
    pub frame_mono_ns: u64,
    /// Time spent detecting and solving, ns.
    pub processing_ns: u64,
    /// The plane, or why there is none.
    pub result: Result<PlaneSolution, Refusal>,
}

/// One processed frame of an observing camera (`[[camera]] observes`): the spots it saw, which
/// the core pairs with the observed camera's frame (`laser::views`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SightEvent {
    /// The observing camera's configured id.
    pub camera_id: u32,
    /// CLOCK_MONOTONIC (ns) when the frame was taken or arrived.
    pub frame_mono_ns: u64,
    /// Time spent finding the spots, ns.
    pub processing_ns: u64,
    /// The spots, brightest first, or why the frame gave none.
    pub result: Result<Vec<SeenSpot>, ViewRefusal>,
}

/// What a camera's frame gave: a plane (a camera with lasers) or the spots an observing camera
/// saw.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraEvent {
    /// A camera with lasers.
    Plane(PlaneEvent),
    /// An observing camera.
    Sight(SightEvent),
}

/// What a camera does with its frames: detect its own lasers' spots and solve for the plane,
/// or (an observing camera) find every spot it sees.
#[derive(Debug, Clone)]
pub enum Processor {
    /// A camera with lasers.
    Plane(Detector),
    /// An observing camera.
    Sight(Sighter),
}

impl Processor {
    /// The processor of `camera` with its loaded `rig`.
    pub fn new(camera: &CameraSection, rig: &super::Rig) -> Self {
        match camera.observes {
            Some(_) => Processor::Sight(Sighter::new(rig)),
            None => Processor::Plane(Detector::new(rig)),
        }
    }

    /// Of two frames of a camera whose lasers are pulsed, whether `a` is the one with the
    /// lasers on; `None` when the frames are not the rig's size.
    fn laser_on_in_first(&self, a: &Frame<'_>, b: &Frame<'_>) -> Option<bool> {
        match self {
            Processor::Plane(d) => d.laser_on_in_first(a, b),
            Processor::Sight(s) => s.laser_on_in_first(a, b),
        }
    }
}

/// Processes one frame (with its laser-off partner subtracted when there is one); the
/// processing time counts from `start`.
fn process_frame(
    processor: &mut Processor,
    camera_id: u32,
    body: &BodyPose,
    frame: &Frame<'_>,
    laser_off: Option<&Frame<'_>>,
    frame_mono_ns: u64,
    start: Instant,
) -> CameraEvent {
    match processor {
        Processor::Plane(detector) => CameraEvent::Plane(process_pair(
            detector,
            camera_id,
            body,
            frame,
            laser_off,
            frame_mono_ns,
            start,
        )),
        Processor::Sight(sighter) => {
            let result = sighter.sight(frame, laser_off);
            CameraEvent::Sight(SightEvent {
                camera_id,
                frame_mono_ns,
                processing_ns: u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX),
                result,
            })
        }
    }
}

/// Processes one frame of the camera at `body` on its own.
pub(crate) fn process_one(
    processor: &mut Processor,
    camera_id: u32,
    body: &BodyPose,
    frame: &Frame<'_>,
    frame_mono_ns: u64,
) -> CameraEvent {
    process_frame(
        processor,
        camera_id,
        body,
        frame,
        None,
        frame_mono_ns,
        Instant::now(),
    )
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
    let body_spots_mm = match &result {
        Ok(plane) => {
            let inliers: Vec<_> = plane.spots.iter().filter(|s| s.inlier).collect();
            let mut sum = [0.0; 3];
            for s in &inliers {
                for (a, b) in sum.iter_mut().zip(s.point_mm) {
                    *a += b;
                }
            }
            let n = inliers.len().max(1) as f64;
            body.point(sum.map(|v| v / n))
        }
        Err(_) => unknown_point(),
    };
    let processing_ns = u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX);
    PlaneEvent {
        camera_id,
        body_normal,
        body_perpendicular_mm,
        body_spots_mm,
        frame_mono_ns,
        processing_ns,
        result,
    }
}

fn unknown_point() -> [f64; 3] {
    [f64::NAN; 3]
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
    pub(crate) fn alternate(
        &mut self,
        processor: &mut Processor,
        camera_id: u32,
        body: &BodyPose,
        frame: &Frame<'_>,
        mono_ns: u64,
    ) -> Option<CameraEvent> {
        let start = Instant::now();
        let Some((held, held_ns)) = self.partner(frame, mono_ns) else {
            self.hold(frame, mono_ns);
            return None;
        };
        let other = held.as_frame();
        let event = match processor.laser_on_in_first(frame, &other) {
            Some(true) => process_frame(
                processor,
                camera_id,
                body,
                frame,
                Some(&other),
                mono_ns,
                start,
            ),
            Some(false) => process_frame(
                processor,
                camera_id,
                body,
                &other,
                Some(frame),
                held_ns,
                start,
            ),
            // Not the rig's size: processed alone, which refuses it by name.
            None => process_frame(processor, camera_id, body, frame, None, mono_ns, start),
        };
        self.spare = held.data;
        Some(event)
    }

    /// Frames that say whether they are laser-off (bus frames): a laser-off frame is held; a
    /// laser-on frame is processed with the held one subtracted when it fits, alone otherwise.
    pub(crate) fn flagged(
        &mut self,
        processor: &mut Processor,
        camera_id: u32,
        body: &BodyPose,
        frame: &Frame<'_>,
        laser_off: bool,
        mono_ns: u64,
    ) -> Option<CameraEvent> {
        if laser_off {
            self.hold(frame, mono_ns);
            return None;
        }
        let start = Instant::now();
        let partner = self.partner(frame, mono_ns);
        let off = partner.as_ref().map(|(image, _)| image.as_frame());
        let event = process_frame(
            processor,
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
    cameras: &Inbox<CameraEvent>,
    event: CameraEvent,
    bytes: usize,
) {
    let now = clock::now_ns();
    let counters = tracker.counters();
    counters.bytes += bytes as u64;
    counters.last_rx_mono_ns = now;
    let (good, malformed) = match &event {
        CameraEvent::Plane(p) => match &p.result {
            Ok(_) => (true, false),
            Err(r) => (false, r.reason == RefusalReason::FrameSizeMismatch),
        },
        CameraEvent::Sight(s) => match &s.result {
            Ok(_) => (true, false),
            Err(r) => (false, *r == ViewRefusal::FrameSizeMismatch),
        },
    };
    match (good, malformed) {
        (true, _) => counters.sentences_good += 1,
        (false, true) => counters.malformed += 1,
        (false, false) => counters.ignored += 1,
    }
    tracker.set_state(device_state::RECEIVING, now);
    tracker.report_if_due(now);
    // The core only goes away at shutdown.
    cameras.send(event);
}

/// [`deliver`]s the event a frame gave; a frame held for its laser on/off partner only counts
/// its bytes.
pub(crate) fn deliver_or_hold(
    tracker: &mut DeviceTracker,
    cameras: &Inbox<CameraEvent>,
    event: Option<CameraEvent>,
    bytes: usize,
) {
    match event {
        Some(event) => deliver(tracker, cameras, event, bytes),
        None => {
            let now = clock::now_ns();
            let counters = tracker.counters();
            counters.bytes += bytes as u64;
            counters.last_rx_mono_ns = now;
            tracker.report_if_due(now);
        }
    }
}

/// Starts every configured camera, each with its place on `devices` from `registry` (in
/// configuration order): files cameras as tasks on `tasks`, a thread per V4L2 camera, and one
/// thread that reads `frames` for every bus camera; a task on `tasks` joins each thread once
/// `stop` turns true. A camera that cannot start is logged and left out; the others run.
pub(crate) fn spawn(
    cameras: &[CameraSection],
    bus: &umbra_msg::BusConfig,
    registry: &mut crate::device::DeviceRegistry,
    planes: crate::device::Inbox<CameraEvent>,
    frames: Option<crate::record::FrameSink>,
    stop: &tokio::sync::watch::Receiver<bool>,
    tasks: &mut tokio::task::JoinSet<()>,
) {
    let mut bus_cameras = Vec::new();
    for camera in cameras {
        let Some(rig) = camera.rig() else {
            // `Config::load` loads every rig. Only a replay's configuration
            // (`Config::parse_recorded`) has none, and a replay starts no camera: this guards
            // a configuration handed here by mistake (or built by code), never a file's.
            tracing::error!(camera = %camera.name, "camera without a loaded rig: not started");
            continue;
        };
        let path = match camera.source {
            CameraSource::Files => device_path(camera),
            CameraSource::Bus => camera.rig.clone(),
            CameraSource::V4l2 => camera.device.clone().unwrap_or_default(),
        };
        let tracker = registry.tracker(&camera.name, device_kind::CAMERA, &path);
        match camera.source {
            CameraSource::Files => {
                tasks.spawn(run_files(
                    camera.clone(),
                    rig.clone(),
                    tracker,
                    planes.clone(),
                    frames.clone(),
                    stop.clone(),
                ));
            }
            CameraSource::Bus => bus_cameras.push(BusCamera {
                id: camera.id,
                processor: Processor::new(camera, rig),
                body: BodyPose::from_mount(&camera.mount),
                pairs: PulsePairs::default(),
                tracker,
                frames: frames.clone(),
            }),
            CameraSource::V4l2 => {
                let v4l2 = V4l2Camera {
                    camera: camera.clone(),
                    rig: rig.clone(),
                    tracker,
                    frames: frames.clone(),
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
        match spawn_bus(bus.clone(), bus_cameras, planes.clone(), stop.clone()) {
            Ok(thread) => join_at_stop(tasks, stop, thread, "frames"),
            Err(e) => tracing::error!(error = %e, "cannot start the frames thread"),
        }
    }
}

/// Has a task join a device thread once the daemon stops (the thread watches `stop` too).
fn join_at_stop(
    tasks: &mut JoinSet<()>,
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
