//! The cameras as the core sees them: processed frames in, `laser` samples out, and which
//! cameras see a plane, for the status line.
//!
//! Pure: no I/O, no clock.

use umbra_msg::PlaneObservation;

use super::config::CameraSection;
use super::PlaneEvent;

/// Every configured camera's id, and whether its last frame gave a plane.
#[derive(Debug, Clone, Default)]
pub struct Cameras {
    seeing: Vec<(u32, bool)>,
}

impl Cameras {
    /// The configured cameras with lasers (observing cameras give `view` samples instead:
    /// [`super::views::Views`]).
    pub fn new(cameras: &[CameraSection]) -> Self {
        Self {
            seeing: cameras
                .iter()
                .filter(|c| c.observes.is_none())
                .map(|c| (c.id, false))
                .collect(),
        }
    }

    /// The sample of a processed frame; `None` for a camera that is not configured.
    pub fn plane(&mut self, event: &PlaneEvent) -> Option<PlaneObservation> {
        let slot = self
            .seeing
            .iter_mut()
            .find(|(id, _)| *id == event.camera_id)?;
        let wire = super::wire::plane_wire(event);
        slot.1 = wire.ok != 0;
        Some(wire)
    }

    /// This part of the status line: cameras whose last frame gave a plane, of those
    /// configured, e.g. `camera 1/2; `.
    pub fn status(&self, line: &mut String) {
        use std::fmt::Write as _;
        if self.seeing.is_empty() {
            return;
        }
        let seeing = self.seeing.iter().filter(|(_, ok)| *ok).count();
        let _ = write!(line, "camera {seeing}/{}; ", self.seeing.len());
    }
}
