//! The bus cameras: one thread subscribes to the `frames` topic (the one topic the daemon
//! reads) for every camera whose `source` is `bus`, sleeps on the topic's listener, views each
//! sample's pixels in place in shared memory (nothing is copied), and hands the frame of a
//! configured camera to [`PulsePairs::flagged`], which solves it alone or with its laser-off
//! partner subtracted. iceoryx2 ports are not `Send` and its waits block: everything bus-side
//! lives on this thread, never on a tokio worker.

use crate::clock;
use tokio::sync::watch;
use umbra_msg::{device_state, frame_flags, frame_format, BusConfig, CameraFrame};

use super::{stopped, STOP_POLL};
use crate::body::BodyPose;
use crate::device::{DeviceTracker, Inbox};
use crate::laser::event::CameraEvent;
use crate::laser::process::{deliver_or_hold, Processor, PulsePairs};
use crate::laser::{Frame, PixelFormat};
use crate::record::FrameSink;

/// A camera whose frames come over the bus.
pub(crate) struct BusCamera {
    /// Its configured id.
    pub id: u32,
    /// Its processor (rig and tracking state).
    pub processor: Processor,
    /// Where it sits on the body.
    pub body: BodyPose,
    /// Its last laser-off frame, for the next laser-on one.
    pub pairs: PulsePairs,
    /// Its entry on `devices`.
    pub tracker: DeviceTracker,
    /// Where its frames are recorded (`--record-frames`).
    pub frames: Option<FrameSink>,
}

/// Starts the thread that reads `frames` for every bus camera; it ends when `stop` turns true
/// or its sender goes.
pub(crate) fn spawn_bus(
    bus: BusConfig,
    cameras: Vec<BusCamera>,
    planes: Inbox<CameraEvent>,
    stop: watch::Receiver<bool>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("umbrad-frames".to_string())
        .spawn(move || run_bus(&bus, cameras, &planes, &stop))
}

fn run_bus(
    bus: &BusConfig,
    mut cameras: Vec<BusCamera>,
    planes: &Inbox<CameraEvent>,
    stop: &watch::Receiver<bool>,
) {
    let fail_all = |cameras: &mut Vec<BusCamera>, error: &str| {
        tracing::error!(%error, "cannot read the frames topic");
        for camera in cameras.iter_mut() {
            camera
                .tracker
                .fail(device_state::ERROR, error, clock::now_ns());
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
    let now = clock::now_ns();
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
        // The counters of a camera gone quiet go out on this thread's own beat, in wall time.
        // In lockstep that would put the report anywhere among the simulator's steps: there
        // each camera's counters go out with its frames alone, which the simulator waits for.
        if !clock::lockstep() {
            let now = clock::now_ns();
            for camera in &mut cameras {
                camera.tracker.report_if_due(now);
            }
        }
    }
}

/// Checks a frame from the bus and, when it is one, processes it in place.
fn handle_frame(camera: &mut BusCamera, frame: &CameraFrame, planes: &Inbox<CameraEvent>) {
    let arrived = clock::now_ns();
    match frame_view(frame) {
        Ok(view) => {
            let taken = if frame.header.mono_ns != 0 {
                frame.header.mono_ns
            } else {
                arrived
            };
            let laser_off = frame.flags & frame_flags::LASER_OFF != 0;
            if let Some(frames) = &camera.frames {
                frames.write(camera.id, taken, Some(laser_off), &view);
            }
            let event = camera.pairs.flagged(
                &mut camera.processor,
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
}
