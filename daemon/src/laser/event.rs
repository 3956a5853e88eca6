//! The laser domain's events: what a camera's frame gives, as the core steps it and the record
//! holds it. A module of its own so that the core, the record and the camera sources share
//! them without importing one another.

use super::solve::{PlaneSolution, Refusal};
use super::view::{SeenSpot, ViewRefusal};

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

pub(crate) fn unknown_point() -> [f64; 3] {
    [f64::NAN; 3]
}
