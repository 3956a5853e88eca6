//! What the simulator (`umbra-sim`) may use of this library, and why: the parts whose
//! agreement with the daemon is the point of a simulated run, re-exported from where they live.
//! The simulator drives the real daemon, a separate process, through its real device paths and
//! bus; it links the library only for these, and names them only through this module, so that
//! what it depends on is written down in one place and the daemon's modules can move (this
//! module follows them) without the simulator noticing.
//!
//! - [`geo`]: WGS84 and the local east-north-up frame. The world is laid out in the frame the
//!   daemon fuses in, and the receiver's geometry (course, cross-track error, bearing to its
//!   destination) is computed as the daemon computes it.
//! - [`civil`]: calendar dates, for the receiver's UTC fields and the GPX track's times.
//! - [`body`]: where a sensor sits ([`body::Mount`]), read from a scenario into the very type
//!   the daemon's configuration holds, in the daemon's file spellings ([`body::MountForm`]);
//!   a camera's [`body::BodyPose`] places the renderer's camera as the daemon places it.
//! - [`config`]: the daemon's configuration, which the simulator generates for each run and
//!   has the daemon's own parser check before the daemon starts (a refusal is the scenario's
//!   error, with its line); the camera and datum sections it fills in, and the camera limit.
//! - [`sonar`]: the built-in sonar models (units, digits, ranges, periods) that the simulated
//!   sensors write as, the obstacle thresholds and the limits of the daemon's `[sonar]`.
//! - [`laser`]: the rig file format, the image type and the synthetic renderer, so that the
//!   frames the simulator publishes are drawn by the model the daemon's detector and solver
//!   were measured against.
//! - [`bus`]: the typed publisher of the simulator's own topics (`sim_truth`, `sim_clock`, the
//!   robot's `odometry` and `imu`).
//! - [`clock`]: the fastest the daemon's clock runs, the bound of `umbra-sim run --speed`.
//! - [`pty`]: the pseudo-terminal each simulated serial device is.
//! - [`nav`], [`gps`], and some of [`sonar`] and [`laser`]: for the simulator's tests, which
//!   read back what it writes with the daemon's own readers (the NMEA decoder and epoch
//!   assembler, the sonar's serial decoder and configuration, the laser detector, the GPX
//!   route parser).

/// WGS84 and the local east-north-up frame, with the angles and distances navigation uses.
pub mod geo {
    pub use crate::geo::{
        angle_diff_deg, bearing_distance, cross_track_m, wrap_360, Enu, EnuFrame, Geodetic,
        WGS84_A, WGS84_E2,
    };
}

/// Calendar dates and day counts.
pub mod civil {
    pub use crate::civil::{civil_from_days, days_from_civil};
}

/// Where a sensor sits on the body.
pub mod body {
    pub use crate::body::{BodyPose, Mount, MountForm};
}

/// The daemon's configuration.
pub mod config {
    pub use crate::config::{CameraSection, CameraSource, Config, MAX_CAMERAS};
    pub use crate::fusion::config::Datum;
}

/// Sonar models and the `[sonar]` section's limits.
pub mod sonar {
    pub use crate::sonar::config::MAX_NAME_LEN;
    pub use crate::sonar::{ObstacleConfig, MAX_SENSORS};
    // The simulator's tests: its sonar section read back, its frames decoded.
    pub use crate::sonar::{SequencingMode, SerialDecoder, SerialError, SonarConfig};

    /// The models table.
    pub mod model {
        pub use crate::sonar::model::{
            builtin, ModelSpec, BUILTIN_MODELS, HC_SR04, HRLV_MAXSONAR_EZ, LV_MAXSONAR_EZ,
        };
    }
}

/// The laser-visual rig, images and the synthetic renderer.
pub mod laser {
    pub use crate::laser::synth::{PlanePose, Renderer, SceneSettings, TrueSpot};
    pub use crate::laser::{Image, PixelFormat, Rig};
    // The simulator's tests: its frames detected as the daemon detects them.
    pub use crate::laser::{Detector, RefusalReason, Spot};
}

/// The bus's typed publisher.
pub mod bus {
    pub use crate::bus::TopicPublisher;
}

/// The daemon's clock.
pub mod clock {
    pub use crate::clock::MAX_RATE;
}

/// Pseudo-terminals as serial devices.
pub mod pty {
    pub use crate::pty::Pty;
}

/// For the simulator's tests: the GPX route parser, which reads its track back.
pub mod nav {
    pub use crate::nav::route::Route;
}

/// For the simulator's tests: the NMEA decoder and epoch assembler, which read its receiver's
/// bytes back.
pub mod gps {
    pub use crate::gps::epoch::{EpochAssembler, Fix};
    pub use crate::gps::nmea::{DecodeError, Decoder};
}
