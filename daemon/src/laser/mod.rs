//! Laser-visual positioning: where GPS fails under a structure, the spots of three or more laser
//! pointers fixed beside a camera give the distance and attitude of the surface it looks at.
//!
//! - [`config`]: the `[[camera]]` section: each camera, its source and mount, its loaded rig.
//! - [`rig`]: the camera and its calibrated beams, from a strict TOML rig file.
//! - [`intrinsics`]: the camera's pinhole + Brown–Conrady projection and its inverse.
//! - [`frame`]: borrowed camera frames (Gray8, RGB8, YUYV) and the channel read from them.
//! - [`detect`]: the [`Detector`], which finds each beam's spot on its image line.
//! - [`mod@solve`]: triangulation, plane fit, uncertainty, refusals ([`solve()`]).
//! - [`image_file`]: PGM/PNG files and the offline `laser-solve` report.
//! - [`synth`]: rendered test scenes with known truth (tests, benchmarks, simulators).
//! - `source`: where a camera's frames come from: `source/v4l2.rs` (a capture thread per
//!   camera), `source/files.rs` (images replayed on a task), `source/bus.rs` (the `frames`
//!   subscriber thread).
//! - [`sight`]: the spots an observing camera (one without lasers) sees, anywhere in its frame.
//! - [`view`]: the objective view: an observing camera without lasers located from another
//!   camera's spots (perspective-n-point).
//! - [`views`]: the core's side of the objective view: each observer frame paired with the
//!   observed camera's nearest frame, located, and published on `view`.
//! - [`task`]: what every source shares (each frame's [`task::process`] step, laser on/off pairs,
//!   delivery as a [`PlaneEvent`]) and `spawn`, which starts every configured camera.
//! - `wire`: a [`PlaneEvent`] as the `laser` topic's payload.
//!
//! Conventions (FACTS, "Laser-visual positioning"): camera frame x right, y down, z forward,
//! millimetres; the plane's normal has `n_z > 0`; `n = Rx(θx)·Ry(θy)·(0,0,1)`.

pub mod cameras;
pub mod config;
pub mod detect;
pub mod event;
pub mod frame;
pub mod image_file;
pub mod intrinsics;
pub mod process;
pub mod rig;
pub mod sight;
pub mod solve;
pub(crate) mod source;
pub mod synth;
pub mod view;
pub mod views;
pub mod wire;

pub use cameras::Cameras;
pub use config::CameraSection;
pub use detect::Detector;
pub use event::PlaneEvent;
pub use frame::{Frame, FrameError, Image, PixelFormat};
pub use image_file::{read_image, solve_image_file, write_image, ImageError, ImageReport};
pub use intrinsics::Intrinsics;
pub use rig::{BeamSpec, Channel, DetectSettings, Refine, Rig, RigError, SolveSettings};
pub use solve::{solve, PlaneSolution, Refusal, RefusalReason, Spot, SpotObservation};

/// The shipped example rigs, parsed once per test that asks.
#[cfg(test)]
pub(crate) mod examples {
    use super::Rig;

    /// `config/rigs/example-5beam.toml`: five beams, the rig of the benches.
    pub(crate) fn rig5() -> Rig {
        Rig::parse(
            include_str!("../../../config/rigs/example-5beam.toml"),
            "example-5beam.toml",
        )
        .unwrap()
    }

    /// `config/rigs/example-observer.toml`: an observing camera without lasers.
    pub(crate) fn observer() -> Rig {
        Rig::parse(
            include_str!("../../../config/rigs/example-observer.toml"),
            "example-observer.toml",
        )
        .unwrap()
    }
}
