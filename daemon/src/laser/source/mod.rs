//! Where a camera's frames come from, by `[[camera]] source`. Each source owns its camera and
//! hands every frame to the step they share ([`super::task`]), which detects, solves and
//! delivers it:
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

pub(crate) mod bus;
pub(crate) mod files;
pub(crate) mod v4l2;

/// How long a camera thread (frames, V4L2) sleeps at most before looking at the stop flag.
const STOP_POLL: Duration = Duration::from_millis(100);

/// Whether a camera thread is to end: the daemon stops, or its stop sender has gone.
fn stopped(stop: &watch::Receiver<bool>) -> bool {
    *stop.borrow() || stop.has_changed().is_err()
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
