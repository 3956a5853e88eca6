//! umbrad, the umbra positioning daemon, as a library: `main.rs` parses arguments, sets up
//! logging and signals, and calls [`run`]; tests call it in-process too.
//!
//! Shape: device tasks own their devices and send [`CoreEvent`]s over one channel to the core
//! loop, which owns the fused state and the [`bus::Bus`] (iceoryx2 ports are not `Send`, so the
//! core runs on the thread that calls [`run`]). One shutdown signal reaches every task.
//!
//! The daemon publishes every topic but one: it subscribes to `frames`, camera frames from
//! another process, on a thread of its own (`laser::source::bus`).

pub mod body;
pub mod bus;
pub mod config;
mod core;
pub mod device;
pub mod gps;
pub mod laser;
pub mod service;
pub mod sonar;
pub mod v4l2;

use std::future::Future;

use thiserror::Error;

pub use crate::config::Config;

/// What device tasks tell the core.
#[derive(Debug, Clone)]
pub enum CoreEvent {
    /// A receiver epoch was assembled.
    GpsEpoch(gps::epoch::Fix),
    /// The receiver produced no epoch for the staleness timeout; `now_ns` is when that was seen.
    GpsSilent {
        /// CLOCK_MONOTONIC of the deadline.
        now_ns: u64,
    },
    /// The sonar array completed a cycle.
    Obstacles(sonar::ObstacleFrame),
    /// A camera frame was processed.
    Plane(Box<laser::PlaneEvent>),
    /// A device's state or counters changed.
    Device(device::DeviceReport),
}

/// Why the daemon could not run.
#[derive(Debug, Error)]
pub enum RunError {
    /// The bus could not be opened.
    #[error("bus: {0}")]
    Bus(#[from] bus::PublishError),
}

/// Runs the daemon until `shutdown` completes: opens the bus, starts every configured device
/// task, runs the core loop, then stops the tasks and closes the bus (no iceoryx2 node is left
/// behind). `ready` is called once the bus is up and every device task has started.
pub async fn run(
    config: Config,
    shutdown: impl Future<Output = ()>,
    ready: impl FnOnce(),
) -> Result<(), RunError> {
    core::run(config, shutdown, ready).await
}
