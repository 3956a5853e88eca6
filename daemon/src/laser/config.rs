//! The `[[camera]]` configuration: each camera, where its frames come from, where it sits on the
//! body and the rig calibrated with it; the defaults, the validation of the array, and the
//! loading of the rigs.
//!
//! Validation is pure. Loading the rigs (`load_rigs`) is this file's one I/O: it reads the rig
//! files, after the daemon's configuration has resolved their paths against its own directory.
//! Errors name the failing key within the `camera` array (`2.fps`).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::Rig;
use crate::body::Mount;
use crate::config::invalid::Invalid;

/// Most cameras one daemon runs.
pub const MAX_CAMERAS: usize = 4;

/// One `[[camera]]`: a camera and the laser rig calibrated with it.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSection {
    /// The camera's id on the `laser` topic (`camera_id`), unique.
    pub id: u32,
    /// Name shown on the `devices` topic.
    pub name: String,
    /// The rig file (camera intrinsics and beams), resolved against the config file's directory.
    pub rig: PathBuf,
    /// Where frames come from.
    pub source: CameraSource,
    /// `source = "files"`: the image files (PGM or PNG) to replay in a loop, in this order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub files: Vec<PathBuf>,
    /// `source = "files"`: a directory whose `.pgm` and `.png` files are replayed, in name
    /// order (instead of `files`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dir: Option<PathBuf>,
    /// `source = "v4l2"`: the video device node (`/dev/video0`, or a stable name such as
    /// `/dev/v4l/by-id/...-video-index0`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device: Option<PathBuf>,
    /// `source = "v4l2"`: the pixel format to capture in (default: the first of GREY, YUYV,
    /// MJPG the device gives at the rig's size).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pixel_format: Option<PixelFormatChoice>,
    /// `source = "files"`: frames per second of the replay; `source = "v4l2"`: the rate asked
    /// of the device.
    #[serde(default = "default_camera_fps")]
    pub fps: f64,
    /// `source = "v4l2"` or `"files"`: the lasers are pulsed, on in every other frame; each
    /// laser-on frame is solved with its laser-off neighbour subtracted (bus frames say which
    /// are laser-off with their own flag).
    #[serde(default)]
    pub pulsed: bool,
    /// Where the camera sits on the body. With all angles 0 it looks forward, its image's
    /// right to body −y, down to body −z.
    #[serde(default)]
    pub mount: Mount,
    /// The id of the camera whose laser spots this one sees (the objective view): this camera
    /// has no lasers (its rig has no `[[laser]]`), and each of its frames gives its pose
    /// relative to that camera on topic `view`, from that camera's frame taken nearest in
    /// time. The mounts of both give the pose it starts from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observes: Option<u32>,
    /// `observes`: the longest time between this camera's frame and the observed camera's
    /// frame it is paired with, ms (default: half the observed camera's frame period).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observe_window_ms: Option<f64>,
    /// The rig, loaded and validated with the configuration (not a key of the file). `None`
    /// only in a configuration read from a record, which a replay uses without cameras (see
    /// [`crate::config::Config::parse_recorded`]).
    #[serde(skip)]
    pub loaded_rig: Option<Rig>,
}

pub(crate) fn default_camera_fps() -> f64 {
    10.0
}

/// Where a camera's frames come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraSource {
    /// Image files replayed in a loop at `fps`.
    Files,
    /// Frames another process publishes on the `frames` topic with this camera's id.
    Bus,
    /// A V4L2 video device.
    V4l2,
}

/// `pixel_format` of a V4L2 camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
pub enum PixelFormatChoice {
    /// The first of GREY, YUYV, MJPG the device gives at the rig's size.
    #[serde(rename = "auto")]
    Auto,
    /// 8-bit grayscale.
    #[serde(rename = "GREY")]
    Grey,
    /// YUYV 4:2:2; the detector reads its luma (or the rig's channel).
    #[serde(rename = "YUYV")]
    Yuyv,
    /// Motion JPEG, decoded to luma.
    #[serde(rename = "MJPG")]
    Mjpg,
}

/// How far from the body origin a camera may be mounted, m.
const MAX_MOUNT_OFFSET_M: f64 = 100.0;

impl CameraSection {
    /// Checks every value. The error names the key within the camera's table.
    fn validate(&self) -> Result<(), Invalid> {
        let bad = |k: &str, message: String| Invalid::new(&[k], message);
        if self.name.is_empty() || self.name.len() >= umbra_msg::DEVICE_NAME_LEN {
            return Err(bad(
                "name",
                format!("must be 1 to {} bytes", umbra_msg::DEVICE_NAME_LEN - 1),
            ));
        }
        let paths = std::iter::once(("rig", &self.rig))
            .chain(self.dir.iter().map(|d| ("dir", d)))
            .chain(self.files.iter().map(|f| ("files", f)));
        for (k, path) in paths {
            if path.as_os_str().is_empty() {
                return Err(bad(k, "must not be empty".to_string()));
            }
        }
        let elsewhere = |k: &str, source: &str| {
            Err(bad(
                k,
                format!(
                    "only for source {source:?} (this camera's source is {:?})",
                    self.source_name()
                ),
            ))
        };
        if self.source != CameraSource::V4l2 {
            if self.device.is_some() {
                return elsewhere("device", "v4l2");
            }
            if self.pixel_format.is_some() {
                return elsewhere("pixel_format", "v4l2");
            }
        }
        if self.source != CameraSource::Files {
            if !self.files.is_empty() {
                return elsewhere("files", "files");
            }
            if self.dir.is_some() {
                return elsewhere("dir", "files");
            }
        }
        if !(self.fps > 0.0 && self.fps <= 1000.0) {
            return Err(bad("fps", "must be > 0 and at most 1000".to_string()));
        }
        if self.pulsed && self.source == CameraSource::Bus {
            return Err(bad(
                "pulsed",
                "not for source \"bus\": bus frames mark laser-off frames with their own flag \
                 (frame_flags::LASER_OFF)"
                    .to_string(),
            ));
        }
        match self.source {
            CameraSource::Files => match (self.files.is_empty(), &self.dir) {
                (true, None) => {
                    return Err(Invalid::new(
                        &[],
                        "source \"files\" needs `files` (a list of images) or `dir`",
                    ))
                }
                (false, Some(_)) => {
                    return Err(bad(
                        "dir",
                        "`files` and `dir` exclude each other: set one".to_string(),
                    ))
                }
                _ => {}
            },
            CameraSource::Bus => {}
            CameraSource::V4l2 => match &self.device {
                None => {
                    return Err(Invalid::new(
                        &[],
                        "source \"v4l2\" needs `device` (e.g. \"/dev/video0\")",
                    ))
                }
                Some(d) if d.as_os_str().is_empty() => {
                    return Err(bad("device", "must not be empty".to_string()))
                }
                Some(_) => {}
            },
        }
        match (self.observes, self.observe_window_ms) {
            (Some(id), _) if id == self.id => {
                return Err(bad(
                    "observes",
                    "a camera cannot observe itself".to_string(),
                ))
            }
            (None, Some(_)) => {
                return Err(bad(
                    "observe_window_ms",
                    "only for a camera that `observes` another".to_string(),
                ))
            }
            (_, Some(ms)) if !(ms > 0.0 && ms <= 10_000.0) => {
                return Err(bad(
                    "observe_window_ms",
                    "must be > 0 and at most 10000 ms".to_string(),
                ))
            }
            _ => {}
        }
        let m = &self.mount;
        for (k, v) in [("x_m", m.x_m), ("y_m", m.y_m), ("z_m", m.z_m)] {
            if !(v.is_finite() && v.abs() <= MAX_MOUNT_OFFSET_M) {
                return Err(Invalid::new(
                    &["mount", k],
                    format!("must be between -{MAX_MOUNT_OFFSET_M} and {MAX_MOUNT_OFFSET_M} m"),
                ));
            }
        }
        for (k, v) in [
            ("roll_deg", m.roll_deg),
            ("pitch_deg", m.pitch_deg),
            ("yaw_deg", m.yaw_deg),
        ] {
            if !(v.is_finite() && v.abs() <= 180.0) {
                return Err(Invalid::new(
                    &["mount", k],
                    "must be between -180 and 180 degrees",
                ));
            }
        }
        Ok(())
    }

    fn source_name(&self) -> &'static str {
        match self.source {
            CameraSource::Files => "files",
            CameraSource::Bus => "bus",
            CameraSource::V4l2 => "v4l2",
        }
    }

    /// The longest time between an observer's frame and the observed camera's frame it is
    /// paired with, ns: `observe_window_ms`, or half the observed camera's frame period.
    pub fn observe_window_ns(&self, observed: &CameraSection) -> u64 {
        let ms = self
            .observe_window_ms
            .unwrap_or(500.0 / observed.fps.max(1e-3));
        (ms * 1e6).round() as u64
    }

    /// The rig, loaded at configuration load; `None` only in a configuration read from a
    /// record (see [`CameraSection::loaded_rig`]).
    pub fn rig(&self) -> Option<&Rig> {
        self.loaded_rig.as_ref()
    }
}

/// Checks the `[[camera]]` array: its length, every camera, and that ids are unique. The error
/// names the key within the array (`["2", "fps"]`; empty for the array itself).
pub(crate) fn validate(cameras: &[CameraSection]) -> Result<(), Invalid> {
    if cameras.len() > MAX_CAMERAS {
        return Err(Invalid::new(&[], format!("at most {MAX_CAMERAS} cameras")));
    }
    for (i, camera) in cameras.iter().enumerate() {
        camera.validate().map_err(|e| e.at_index(i))?;
        if cameras[..i].iter().any(|c| c.id == camera.id) {
            return Err(
                Invalid::new(&["id"], format!("id {} is already used", camera.id)).at_index(i),
            );
        }
    }
    for (i, camera) in cameras.iter().enumerate() {
        let Some(id) = camera.observes else {
            continue;
        };
        let observes = |m: String| Err(Invalid::new(&["observes"], m).at_index(i));
        match cameras.iter().find(|c| c.id == id) {
            None => return observes(format!("no camera has id {id}")),
            Some(c) if c.observes.is_some() => {
                return observes(format!(
                    "camera {id} observes another itself: it has no lasers to see"
                ))
            }
            Some(_) => {}
        }
    }
    Ok(())
}

/// Loads and validates every camera's rig (after the paths are resolved). The error names the
/// key within the array (`["0", "rig"]`).
pub(crate) fn load_rigs(cameras: &mut [CameraSection]) -> Result<(), Invalid> {
    for (i, camera) in cameras.iter_mut().enumerate() {
        let rig = Rig::load(&camera.rig)
            .map_err(|e| Invalid::new(&["rig"], e.to_string()).at_index(i))?;
        camera.loaded_rig = Some(rig);
    }
    for (i, camera) in cameras.iter().enumerate() {
        let beams = camera.rig().map_or(0, |r| r.beams.len());
        let bad = |m: String| Err(Invalid::new(&["rig"], m).at_index(i));
        match camera.observes {
            Some(id) if beams > 0 => {
                return bad(format!(
                    "{}: an observing camera's rig has no lasers (it sees camera {id}'s), this \
                     one has {beams}",
                    camera.rig.display()
                ))
            }
            None if beams == 0 => {
                return bad(format!(
                    "{}: the rig has no lasers: set `observes` to the id of the camera whose \
                     spots this camera sees",
                    camera.rig.display()
                ))
            }
            _ => {}
        }
        let observer = cameras.iter().find(|c| c.observes == Some(camera.id));
        if let Some(observer) = observer {
            if beams < crate::laser::view::MIN_VIEW_SPOTS {
                return bad(format!(
                    "{}: camera {} observes this camera, and locating it needs at least {} \
                     beams; the rig has {beams}",
                    camera.rig.display(),
                    observer.id,
                    crate::laser::view::MIN_VIEW_SPOTS
                ));
            }
        }
    }
    Ok(())
}

/// Gives each camera of a recorded configuration the rig recorded with it (`rigs`, by camera
/// id: the record's `rig.<id>` texts), so that a replay works out what needs a rig (the
/// observing cameras' poses) as the live daemon did. A camera whose rig was not recorded keeps
/// none. The error names the camera whose recorded rig does not parse.
pub fn rigs_from_record(
    cameras: &mut [CameraSection],
    rigs: &std::collections::BTreeMap<u32, String>,
) -> Result<(), String> {
    for camera in cameras {
        let Some(text) = rigs.get(&camera.id) else {
            continue;
        };
        let origin = format!("the recorded rig of camera {}", camera.id);
        let rig = Rig::parse(text, &origin).map_err(|e| e.to_string())?;
        camera.loaded_rig = Some(rig);
    }
    Ok(())
}
