//! The files camera: images (PGM or PNG) loaded once, from a list or a directory, and replayed
//! in a loop at `fps` on a tokio task, as if a camera took them; each frame is processed like
//! any other, on tokio's blocking pool (an observing camera's whole-frame search takes
//! milliseconds). The images stand in for a camera in demos and tests.

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::clock;
use tokio::sync::watch;
use umbra_msg::device_state;

use crate::body::BodyPose;
use crate::device::{DeviceTracker, Inbox};
use crate::laser::config::CameraSection;
use crate::laser::event::CameraEvent;
use crate::laser::process::{deliver_or_hold, process_one, Processor, PulsePairs};
use crate::laser::{read_image, Image, Rig};
use crate::record::FrameSink;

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
    planes: Inbox<CameraEvent>,
    frames: Option<FrameSink>,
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
    let now = clock::now_ns();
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
    let body = BodyPose::from_mount(&camera.mount);
    // The processor and the pulse pairs go to the blocking pool with each frame and come back:
    // an observing camera's whole-frame search takes milliseconds, which the runtime's one
    // thread (the core's too) must not wait for.
    let mut state = Some((Processor::new(&camera, &rig), PulsePairs::default()));
    let images = std::sync::Arc::new(images);
    let mut tick = clock::Ticker::new(Duration::from_secs_f64(1.0 / camera.fps));
    for index in (0..images.len()).cycle() {
        tokio::select! {
            biased;
            _ = stop.changed() => return,
            _ = tick.tick() => {}
        }
        let now = clock::now_ns();
        if let Some(frames) = &frames {
            frames.write(camera.id, now, None, &images[index].as_frame());
        }
        let Some((mut processor, mut pairs)) = state.take() else {
            return;
        };
        let (id, pulsed, shared) = (camera.id, camera.pulsed, std::sync::Arc::clone(&images));
        let processed = tokio::task::spawn_blocking(move || {
            let frame = shared[index].as_frame();
            let event = if pulsed {
                pairs.alternate(&mut processor, id, &body, &frame, now)
            } else {
                Some(process_one(&mut processor, id, &body, &frame, now))
            };
            (processor, pairs, event)
        })
        .await;
        let Ok((processor, pairs, event)) = processed else {
            tracing::error!(camera = %camera.name, "processing a frame panicked: camera stopped");
            tracker.fail(device_state::ERROR, "processing a frame panicked", now);
            return;
        };
        state = Some((processor, pairs));
        deliver_or_hold(&mut tracker, &planes, event, images[index].data.len());
    }
}

#[cfg(test)]
mod tests {
    use super::super::section;
    use super::*;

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
