//! `umbrad`: parses arguments, sets up logging, loads the configuration, wires SIGTERM and
//! SIGINT to one shutdown, and runs [`umbrad::run`].

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use tokio::signal::unix::{signal, SignalKind};
use tracing_subscriber::EnvFilter;
use umbrad::config::{Config, LogFormat};

/// sysexits.h EX_CONFIG: the configuration is invalid.
const EX_CONFIG: u8 = 78;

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
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// Solve laser-spot images offline: one JSON object per image on stdout (`image, ok,
    /// reason, distance_mm, perpendicular_mm, normal, theta_x_deg, theta_y_deg,
    /// sigma_distance_mm, sigma_theta_x_deg, sigma_theta_y_deg, spots`). Exit 0 when every
    /// image was read (solved or refused), 1 when one could not be read, 78 for a bad rig.
    LaserSolve {
        /// The rig file (camera intrinsics and laser beams; see config/rigs/).
        #[arg(long, value_name = "RIG.toml")]
        rig: PathBuf,
        /// PGM (P5, 8-bit) or PNG (8-bit gray or RGB) images.
        #[arg(required = true, value_name = "IMAGE")]
        images: Vec<PathBuf>,
    },
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Some(Command::LaserSolve { rig, images }) = &args.command {
        return laser_solve(rig, images);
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
    match serve(config) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!(error = format!("{e:#}"), "umbrad failed");
            eprintln!("umbrad: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn laser_solve(rig: &std::path::Path, images: &[PathBuf]) -> ExitCode {
    use std::io::Write as _;
    let rig = match umbrad::laser::Rig::load(rig) {
        Ok(rig) => rig,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(EX_CONFIG);
        }
    };
    let mut detector = umbrad::laser::Detector::new(&rig);
    let mut out = std::io::stdout().lock();
    let mut unreadable = false;
    for image in images {
        let report = umbrad::laser::image_file::solve_image_file_with(&mut detector, image);
        unreadable |= report.reason.as_deref() == Some("unreadable_image");
        let line = match serde_json::to_string(&report) {
            Ok(line) => line,
            Err(e) => {
                eprintln!("umbrad: {}: cannot encode the report: {e}", image.display());
                return ExitCode::FAILURE;
            }
        };
        if writeln!(out, "{line}").is_err() {
            // The reader went away: nothing left to tell.
            return ExitCode::SUCCESS;
        }
    }
    if unreadable {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}

fn init_logging(config: &Config) {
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

fn serve(config: Config) -> anyhow::Result<()> {
    // One thread: serial input is a few hundred bytes a second, and keeping the device tasks,
    // the core and the bus on one thread keeps every hop on the sentence-to-subscriber path a
    // same-thread wake-up. Blocking work (camera capture) gets threads of its own.
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    runtime.block_on(async {
        let mut term = signal(SignalKind::terminate()).context("cannot handle SIGTERM")?;
        let mut int = signal(SignalKind::interrupt()).context("cannot handle SIGINT")?;
        let shutdown = async move {
            tokio::select! {
                _ = term.recv() => tracing::info!("SIGTERM"),
                _ = int.recv() => tracing::info!("SIGINT"),
            }
        };
        umbrad::run(config, shutdown, || tracing::info!("ready"))
            .await
            .context("cannot run")
    })
}
