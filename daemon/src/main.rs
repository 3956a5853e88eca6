//! `umbrad`: parses arguments, sets up logging, loads the configuration, wires SIGTERM and
//! SIGINT to one shutdown, and runs [`umbrad::run`] (with `--record`, writing every input to
//! a record). Its other commands, `umbrad replay` and `umbrad laser-solve`, are in [`cmd`].

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use tokio::signal::unix::{signal, SignalKind};
use tracing_subscriber::EnvFilter;
use umbrad::config::{Config, LogFormat};
use umbrad::record::Recorder;

mod cmd;

use cmd::EX_CONFIG;

/// umbra's positioning daemon: GPS, sonar and laser-visual positioning for ground robots,
/// published on an iceoryx2 shared-memory bus.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    #[command(subcommand)]
    command: Option<Command>,
    /// The configuration file (TOML; see config/umbrad.toml for every key).
    #[arg(
        long,
        short,
        value_name = "FILE",
        default_value = "/etc/umbra/umbrad.toml"
    )]
    config: PathBuf,
    /// Validate the configuration and exit: 0 when valid, 78 with `FILE:LINE:COL: message`
    /// when not.
    #[arg(long)]
    check: bool,
    /// Also write every input of the core (device bytes as read, commands written, camera
    /// results, device states, the passing of time) to this record file (MCAP), for
    /// `umbrad replay`. Flushed every 0.2 s and synced to the disk every second. An existing
    /// file is kept, renamed PATH.1 (or .2, ...); a directory gets a new file named by the
    /// start time, `umbra-<UTC>.mcap`.
    #[arg(long, value_name = "PATH")]
    record: Option<PathBuf>,
    /// With --record: also record every camera frame as captured (large: a 640x360 gray camera
    /// at 30 fps writes about 7 MB/s), for `umbrad replay --frames`.
    #[arg(long, requires = "record")]
    record_frames: bool,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// Solve laser-spot images offline: one JSON object per image on stdout (`image, ok,
    /// reason, distance_mm, perpendicular_mm, normal, theta_x_deg, theta_y_deg,
    /// sigma_distance_mm, sigma_theta_x_deg, sigma_theta_y_deg, spots`). With
    /// `--observer-rig` and `--observer-image`, a pair: the one IMAGE of the camera with
    /// lasers, then the observing camera located from its spots (the objective view), a second
    /// object (`image, observes, ok, reason, error, position_mm, rotation_xyzw,
    /// sigma_position_mm, sigma_rotation_deg, covariance, rms_px, noise_px, matches, seen`).
    /// Exit 0 when every image was read (solved or refused), 1 when one could not be read, 78
    /// for a bad rig, 64 for a bad --observer-prior or several IMAGEs with an observer.
    LaserSolve(cmd::laser_solve::Args),
    /// Replay a record (`--record`) through the same core, with time taken only from the
    /// record: on the bus as the live daemon published it (for `umbractl watch` and any
    /// client), or as JSON lines (`--dump`). Exit 0 when replayed (also when the record was cut
    /// short: a warning says where), 65 when the file is not an umbra record of this version,
    /// 66 when it cannot be read, 78 when its configuration is invalid, 64 for a bad --speed,
    /// --domain or --root, 1 when the bus cannot be opened.
    Replay(cmd::replay::Args),
}

fn main() -> ExitCode {
    let args = Args::parse();
    match &args.command {
        Some(Command::LaserSolve(args)) => return cmd::laser_solve::run(args),
        Some(Command::Replay(args)) => return cmd::replay::run(args),
        None => {}
    }
    let config = match Config::load(&args.config) {
        Ok(config) => config,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(EX_CONFIG);
        }
    };
    if args.check {
        println!("{}: ok", args.config.display());
        return ExitCode::SUCCESS;
    }
    init_logging(&config);
    let recorder = match &args.record {
        None => None,
        Some(path) => match cmd::record::start(path, &args.config, &config, args.record_frames) {
            Ok(recorder) => Some(recorder),
            Err(code) => return code,
        },
    };
    match serve(config, recorder) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!(error = format!("{e:#}"), "umbrad failed");
            eprintln!("umbrad: {e:#}");
            ExitCode::FAILURE
        }
    }
}

pub(crate) fn init_logging(config: &Config) {
    // RUST_LOG, when set, overrides the configured filter.
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(&config.log.level));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    match config.log.format {
        LogFormat::Text => builder.init(),
        LogFormat::Json => builder.json().init(),
    }
}

/// One thread: see [`serve`].
pub(crate) fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}

/// SIGTERM or SIGINT, whichever comes first.
pub(crate) fn shutdown_signal() -> anyhow::Result<impl std::future::Future<Output = ()>> {
    let mut term = signal(SignalKind::terminate()).context("cannot handle SIGTERM")?;
    let mut int = signal(SignalKind::interrupt()).context("cannot handle SIGINT")?;
    Ok(async move {
        tokio::select! {
            _ = term.recv() => tracing::info!("SIGTERM"),
            _ = int.recv() => tracing::info!("SIGINT"),
        }
    })
}

fn serve(config: Config, recorder: Option<Recorder>) -> anyhow::Result<()> {
    // One thread: serial input is a few hundred bytes a second, and keeping the device tasks,
    // the core and the bus on one thread keeps every hop on the sentence-to-subscriber path a
    // same-thread wake-up. Blocking work (camera capture) gets threads of its own.
    runtime()?.block_on(async {
        let shutdown = shutdown_signal()?;
        umbrad::run(config, shutdown, || tracing::info!("ready"), recorder)
            .await
            .context("cannot run")
    })
}
