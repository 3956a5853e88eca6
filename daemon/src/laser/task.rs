//! What every camera source shares, and the one place that starts them.
//!
//! Each frame, whatever its source ([`super::source`]), takes one step, [`process`]: detect the
//! laser spots, solve for the plane, time it, and give the plane in the body frame too, through
//! the camera's mount ([`BodyPose`]). Pulsed lasers pair each laser-on frame with its laser-off
//! neighbour first ([`PulsePairs`]). [`deliver`] counts the result on the camera's device and
//! hands it to the core as a [`PlaneEvent`], the laser domain's output.
//!
//! [`spawn`] starts every configured camera: a tokio task per files camera, a thread per V4L2
//! camera, one thread for all the bus cameras, and a task that joins each thread at stop.

use std::time::Instant;

use nalgebra::{Matrix3, Rotation3, Vector3};
use tokio::sync::watch;
use tokio::task::JoinSet;
use umbra_msg::{device_kind, device_state, mono_now_ns};

use super::source::bus::{spawn_bus, BusCamera};
use super::source::files::{device_path, run_files};
use super::source::v4l2::{spawn_v4l2, V4l2Camera};
use super::{Detector, Frame, Image, PlaneSolution, Refusal, RefusalReason};
use crate::config::{CameraMount, CameraSection, CameraSource};
use crate::device::{DeviceTracker, Inbox};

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
#[derive(Debug, Clone)]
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
    pub(crate) fn alternate(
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
    pub(crate) fn flagged(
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

/// [`deliver`]s the event a frame gave; a frame held for its laser on/off partner only counts
/// its bytes.
pub(crate) fn deliver_or_hold(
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

/// Starts every configured camera, each with its place on `devices` from `registry` (in
/// configuration order): files cameras as tasks on `tasks`, a thread per V4L2 camera, and one
/// thread that reads `frames` for every bus camera; a task on `tasks` joins each thread once
/// `stop` turns true. A camera that cannot start is logged and left out; the others run.
pub(crate) fn spawn(
    cameras: &[CameraSection],
    bus: &umbra_msg::BusConfig,
    registry: &mut crate::device::DeviceRegistry,
    planes: crate::device::Inbox<PlaneEvent>,
    stop: &tokio::sync::watch::Receiver<bool>,
    tasks: &mut tokio::task::JoinSet<()>,
) {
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
        let tracker = registry.tracker(&camera.name, device_kind::CAMERA, &path);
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
