//! What every camera source shares: the step each frame takes.
//!
//! Each frame, whatever its source (`laser/source/`), takes one step, [`process`]: detect the
//! laser spots, solve for the plane, time it, and give the plane in the body frame too, through
//! the camera's mount ([`BodyPose`]). Pulsed lasers pair each laser-on frame with its laser-off
//! neighbour first (`PulsePairs`). `deliver` counts the result on the camera's device and
//! hands it to the core as a [`PlaneEvent`], the laser domain's output.
//! The sources themselves, and the one place that starts them, are in [`super::source`].

use std::time::Instant;

use crate::clock;
use umbra_msg::device_state;

use super::config::CameraSection;
use super::event::{unknown_point, CameraEvent, PlaneEvent, SightEvent};
use super::sight::Sighter;
use super::view::ViewRefusal;
use super::{Detector, Frame, Image, RefusalReason};
use crate::body::BodyPose;
use crate::device::{DeviceTracker, Inbox};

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
