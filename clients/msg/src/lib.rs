//! umbra's wire contract: what travels on the bus between `umbrad` and its clients.
//!
//! Every topic is one iceoryx2 publish-subscribe service named `umbra/v2/<topic>` with a paired
//! event service of the same name, inside the iceoryx2 domain (file prefix) chosen by
//! `[bus] domain`. Payloads are `#[repr(C)]`, fixed size and pointer free, with an explicit
//! iceoryx2 type name so that any process (Rust, C, Python through ctypes) that lays out the same
//! struct can read them. Enumerations travel as integer codes with named constants: a wrong
//! discriminant read from shared memory must never be undefined behaviour. Unknown numbers are
//! NaN (floats) or -1 (small signed integers); unknown times are [`UTC_UNKNOWN`] or 0 for
//! monotonic times.
//!
//! This crate holds the data shapes and the client side ([`Client`], [`Subscription`]); the
//! publishing side lives in the daemon. With the cargo feature `json` (off by default),
//! `json` holds the JSON encoding of the payloads that `umbractl --format json` prints.

mod bus;
pub mod control;
mod frames;
#[cfg(feature = "json")]
pub mod json;
mod payload;
pub mod time;

pub use bus::{
    create_node, open_event, open_publish_subscribe, remove_domain, validate_domain, BusConfig,
    BusError, Client, Subscription, Topic, DEFAULT_DOMAIN, DEFAULT_MAX_SUBSCRIBERS, DEFAULT_ROOT,
    MAX_NODES, MAX_SUBSCRIBERS,
};
pub use frames::{
    open_frame_events, open_frames, FrameError, FrameInfo, FramePublisher, FRAME_MAX_PUBLISHERS,
    FRAME_MAX_SUBSCRIBERS, FRAME_SUBSCRIBER_BUFFER,
};
pub use payload::*;
pub use time::iso8601_utc_ms;

/// Version of the payload layouts below. Bumped on any layout change; it is also part of every
/// service name (`umbra/v2/...`) and type name (`umbra::v2::...`), so two incompatible versions
/// never open each other's services.
pub const SCHEMA_VERSION: u32 = 2;

/// `utc_ns` value meaning "UTC time not known".
pub const UTC_UNKNOWN: i64 = i64::MIN;

/// Topic names (the last part of the service name).
pub mod topic {
    /// [`crate::GpsFix`]: every assembled receiver epoch, and a stale fix when the receiver is silent.
    pub const GPS: &str = "gps";
    /// [`crate::ObstacleState`]: the sonar array's obstacle picture after every cycle.
    pub const OBSTACLES: &str = "obstacles";
    /// [`crate::PlaneObservation`]: the plane each configured camera's laser spots show, per
    /// processed frame.
    pub const LASER: &str = "laser";
    /// [`crate::ViewObservation`]: where each observing camera is relative to the camera whose
    /// spots it sees, per processed frame of the observer.
    pub const VIEW: &str = "view";
    /// [`crate::DeviceStatus`]: every configured device, its state and counters.
    pub const DEVICES: &str = "devices";
    /// [`crate::Guidance`]: what the robot should do next, after every position, heading or
    /// obstacle update.
    pub const GUIDANCE: &str = "guidance";
    /// [`crate::Position`]: the fused position, after every update and at a steady rate in
    /// between.
    pub const POSITION: &str = "position";
    /// [`crate::CameraFrame`]: camera frames another process publishes for the daemon, the one
    /// topic the daemon subscribes to (see [`crate::FramePublisher`]). Not in [`ALL`].
    pub const FRAMES: &str = "frames";
    /// [`crate::Odometry`]: wheel odometry from the motor controller or the simulator, an
    /// input topic the daemon subscribes to. Not in [`ALL`].
    pub const ODOMETRY: &str = "odometry";
    /// [`crate::Imu`]: inertial samples (turn rates, specific force) from the motor controller
    /// or the simulator, an input topic the daemon subscribes to. Not in [`ALL`].
    pub const IMU: &str = "imu";
    /// [`crate::SimTruth`]: the simulated robot's true pose, published by `umbra-sim` only.
    /// Not in [`ALL`].
    pub const SIM_TRUTH: &str = "sim_truth";
    /// [`crate::SimClock`]: a simulator's clock, which a lockstep daemon follows. Not in
    /// [`ALL`].
    pub const SIM_CLOCK: &str = "sim_clock";
    /// [`crate::SimAck`]: a lockstep daemon's answer to the simulator's clock. Not in [`ALL`].
    pub const SIM_ACK: &str = "sim_ack";
    /// Every topic the daemon publishes, in the order `umbractl status` shows them.
    pub const ALL: &[&str] = &[GPS, POSITION, OBSTACLES, LASER, VIEW, GUIDANCE, DEVICES];
    /// Every topic `umbractl watch` can follow: the daemon's, then those other processes
    /// publish (a motor controller's odometry and IMU, a simulator's ground truth).
    pub const WATCHABLE: &[&str] = &[
        GPS, POSITION, OBSTACLES, LASER, VIEW, GUIDANCE, DEVICES, ODOMETRY, IMU, SIM_TRUTH,
    ];
}

/// The iceoryx2 service name of a topic: `umbra/v2/<topic>`.
pub fn service_name(topic: &str) -> String {
    format!("umbra/v{SCHEMA_VERSION}/{topic}")
}

/// CLOCK_MONOTONIC now, in ns: the time base of every `mono_ns` field on the bus (the same clock
/// in every process of the machine).
pub fn mono_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists on
    // Linux, so the call cannot fail with valid arguments.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Writes `s` into a fixed byte field: truncated at a character boundary so it stays valid
/// UTF-8, the rest zeroed (unused bytes in shared memory are always zero).
pub fn set_fixed_str(dst: &mut [u8], s: &str) {
    let mut end = s.len().min(dst.len());
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    dst[..end].copy_from_slice(&s.as_bytes()[..end]);
    dst[end..].fill(0);
}

/// Reads a fixed byte field written by [`set_fixed_str`]: up to the first NUL, invalid UTF-8
/// replaced (the field comes from another process and is not trusted).
pub fn fixed_str(src: &[u8]) -> std::borrow::Cow<'_, str> {
    let end = src.iter().position(|&b| b == 0).unwrap_or(src.len());
    String::from_utf8_lossy(&src[..end])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_strings_truncate_on_char_boundaries_and_zero_the_rest() {
        let mut field = [0xffu8; 6];
        set_fixed_str(&mut field, "aé€x");
        // "a" (1) + "é" (2) + "€" (3) = 6 bytes fit exactly; "x" is dropped.
        assert_eq!(fixed_str(&field), "aé€");
        set_fixed_str(&mut field, "ab€");
        // "€" would end at byte 5, fits; one zero byte follows.
        assert_eq!(&field[5..], &[0]);
        assert_eq!(fixed_str(&field), "ab€");
        set_fixed_str(&mut field, "abcde€");
        assert_eq!(fixed_str(&field), "abcde");
        assert_eq!(field[5], 0);
    }

    #[test]
    fn monotonic_clock_moves_forward() {
        let a = mono_now_ns();
        let b = mono_now_ns();
        assert!(a > 0 && b >= a);
    }

    #[test]
    fn service_names_carry_the_schema_version() {
        assert_eq!(service_name(topic::GPS), "umbra/v2/gps");
        assert_eq!(service_name(topic::DEVICES), "umbra/v2/devices");
        assert_eq!(service_name(topic::OBSTACLES), "umbra/v2/obstacles");
        assert_eq!(service_name(topic::LASER), "umbra/v2/laser");
    }
}
