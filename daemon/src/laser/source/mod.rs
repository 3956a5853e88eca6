//! Where a camera's frames come from, by `[[camera]] source`. Each source owns its camera and
//! hands every frame to the step they share ([`super::process`]), which detects, solves and
//! delivers it. [`spawn`] starts them all:
//!
//! - **v4l2** ([`v4l2`]): a thread per camera captures from the device
//!   ([`crate::v4l2::capture`]), detects in the driver's buffer in place (MJPEG decoded to
//!   luma first), and reopens the device with backoff when it fails or goes.
//! - **files** ([`files`]): a tokio task loads the images once and replays them in a loop
//!   at `fps`. Detection runs inline on the task: it takes about 0.1 ms per frame
//!   (docs/laser.md), less than handing the frame to a blocking thread would.
//! - **bus** ([`bus`]): one dedicated thread for every bus camera subscribes to the
//!   `frames` topic, the one topic the daemon reads. iceoryx2 waits block, so they never run on
//!   a tokio worker; the thread sleeps on the topic's listener, runs the detector on each
//!   sample in place in shared memory (nothing is copied) and sends the result to the core.
//!
//! Counters on `devices`: frames that gave a plane are `sentences_good`, refused frames
//! `ignored`, frames that could not be read or do not fit (unknown format, wrong size, larger
//! than a `CameraFrame` carries, damaged or undecodable V4L2 buffers) `malformed`.

use std::time::Duration;

use tokio::sync::watch;
use tokio::task::JoinSet;
use umbra_msg::device_kind;

use super::config::{CameraSection, CameraSource};
use super::event::CameraEvent;
use super::process::{Processor, PulsePairs};
use crate::body::BodyPose;
use crate::device::{DeviceRegistry, Inbox};
use crate::record::FrameSink;
use bus::{spawn_bus, BusCamera};
use files::{device_path, run_files};
use v4l2::{spawn_v4l2, V4l2Camera};

pub(crate) mod bus;
pub(crate) mod files;
pub(crate) mod v4l2;

/// How long a camera thread (frames, V4L2) sleeps at most before looking at the stop flag.
const STOP_POLL: Duration = Duration::from_millis(100);

/// Whether a camera thread is to end: the daemon stops, or its stop sender has gone.
fn stopped(stop: &watch::Receiver<bool>) -> bool {
    *stop.borrow() || stop.has_changed().is_err()
}

/// Starts every configured camera, each with its place on `devices` from `registry` (in
/// configuration order): files cameras as tasks on `tasks`, a thread per V4L2 camera, and one
/// thread that reads `frames` for every bus camera; a task on `tasks` joins each thread once
/// `stop` turns true. A camera that cannot start is logged and left out; the others run.
pub(crate) fn spawn(
    cameras: &[CameraSection],
    bus: &umbra_msg::BusConfig,
    registry: &mut DeviceRegistry,
    planes: Inbox<CameraEvent>,
    frames: Option<FrameSink>,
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

/// A camera section with every optional key unset (a files camera of `files` or `dir`).
#[cfg(test)]
fn section(files: &[&str], dir: Option<&str>) -> crate::laser::config::CameraSection {
    use std::path::PathBuf;
    crate::laser::config::CameraSection {
        id: 0,
        name: "c".to_string(),
        rig: PathBuf::from("/etc/umbra/rigs/r.toml"),
        source: crate::laser::config::CameraSource::Files,
        files: files.iter().map(PathBuf::from).collect(),
        dir: dir.map(PathBuf::from),
        device: None,
        pixel_format: None,
        pulsed: false,
        fps: 10.0,
        mount: Default::default(),
        observes: None,
        observe_window_ms: None,
        loaded_rig: None,
    }
}
