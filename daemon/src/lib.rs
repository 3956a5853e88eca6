//! umbrad, the umbra positioning daemon, as a library: `main.rs` parses arguments, sets up
//! logging and signals, and calls [`run`] or [`core::replay`]; tests call them in-process too.
//!
//! Shape: device threads and tasks own their devices and send what happens on them over one
//! channel to the core loop ([`core`]), a dispatcher that hands each [`CoreEvent`] to its
//! domain ([`gps`], [`sonar`], [`laser`], [`fusion`], [`nav`]) and publishes what they produce
//! on the [`bus::Bus`] (iceoryx2 ports are not `Send`, so the core runs on the thread that
//! calls [`run`]). What the core steps on and hands out is the [`contract`], at the bottom of
//! the imports. The serial devices (the GPS receiver, the sonar ports) each run on a thread
//! with a tokio runtime of its own ([`device`]'s shell), which also publishes their samples
//! the moment they complete. Every event can be written to a [`record`] and replayed through
//! the same core. One shutdown signal reaches every task.
//!
//! The daemon subscribes to three topics other processes publish: `frames` (camera frames,
//! `laser::source::bus`), `odometry` and `imu` ([`fusion`]'s followers), each on a thread of
//! its own; in lockstep also the simulator's `sim_clock` ([`clock`]).
//!
//! Position geometry is [`geo`]'s: WGS84, ECEF and the local east-north-up plane, with the
//! bearings, distances and leg offsets that navigation computes in it.
//!
//! The simulator (`umbra-sim`) uses this library only through [`sim_api`], which lists what
//! it may use and why.

pub mod body;
pub mod bus;
pub mod civil;
pub mod clock;
pub mod config;
pub mod contract;
pub mod core;
pub mod device;
pub mod fusion;
pub mod geo;
pub mod gps;
pub mod laser;
pub mod nav;
pub mod pty;
pub mod record;
pub mod service;
pub mod sim_api;
pub mod sonar;
pub mod v4l2;

use std::future::Future;

use thiserror::Error;

pub use crate::config::Config;
pub use crate::contract::CoreEvent;

/// Why the daemon could not run.
#[derive(Debug, Error)]
pub enum RunError {
    /// The bus could not be opened.
    #[error("bus: {0}")]
    Bus(#[from] bus::PublishError),
    /// A device thread could not be started.
    #[error(transparent)]
    Thread(#[from] device::ThreadError),
    /// A replay would publish beside another daemon on the same bus.
    #[error(
        "another umbrad (a live daemon or a replay) publishes in bus domain {domain:?}: replay \
         into a domain of its own with --domain NAME"
    )]
    DomainTaken {
        /// The domain.
        domain: String,
    },
    /// In lockstep (`[clock] lockstep`), no simulator's clock came.
    #[error(
        "[clock] lockstep: no simulator publishes sim_clock in bus domain {domain:?} (waited 30 s)"
    )]
    NoSimClock {
        /// The domain.
        domain: String,
    },
}

/// Runs the daemon until `shutdown` completes: opens the bus, starts every configured device
/// task, runs the core loop, then stops the tasks and closes the bus (no iceoryx2 node is left
/// behind). `ready` is called once the bus is up and every device task has started. With a
/// `recorder`, every event the core steps is written to it first.
pub async fn run(
    config: Config,
    shutdown: impl Future<Output = ()>,
    ready: impl FnOnce(),
    recorder: Option<record::Recorder>,
) -> Result<(), RunError> {
    core::live::run(config, shutdown, ready, recorder).await
}
