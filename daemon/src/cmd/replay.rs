//! `umbrad replay PATH`: a record replayed onto the bus (at its own pace, faster, or as fast as
//! it goes), as JSON lines (`--dump`), or its recorded frames written out as images
//! (`--frames DIR`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;

use umbrad::config::Config;
use umbrad::core::replay::Pace;
use umbrad::record::ReadError;

use crate::{init_logging, runtime, shutdown_signal};

use super::{EX_CANTCREAT, EX_CONFIG, EX_DATAERR, EX_NOINPUT, EX_USAGE};

/// What `umbrad replay` was asked for (its arguments).
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// The record file.
    #[arg(value_name = "PATH")]
    pub path: PathBuf,
    /// Play at this multiple of the recorded speed.
    #[arg(long, value_name = "X", default_value_t = 1.0, conflicts_with = "max")]
    pub speed: f64,
    /// Play as fast as the CPU allows.
    #[arg(long)]
    pub max: bool,
    /// Print every output sample as one JSON line (the fields of `umbractl --format
    /// json`, with `topic`) instead of publishing on the bus; always as fast as possible.
    #[arg(long, conflicts_with_all = ["speed", "max"])]
    pub dump: bool,
    /// Write the recorded camera frames (`--record-frames`) to DIR instead of replaying:
    /// `cam<ID>-<N>-<mono_ns>.pgm` (gray; YUYV as its luma) or `.png` (RGB), and each
    /// camera's rig as `cam<ID>.rig.toml`, for `umbrad laser-solve --rig`.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["speed", "max", "dump"])]
    pub frames: Option<PathBuf>,
    /// Publish in this bus domain instead of the recorded configuration's.
    #[arg(long, value_name = "NAME")]
    pub domain: Option<String>,
    /// The iceoryx2 root directory of that bus instead of the recorded configuration's.
    #[arg(long, value_name = "DIR")]
    pub root: Option<PathBuf>,
}

/// Runs `umbrad replay`.
pub(crate) fn run(args: &Args) -> ExitCode {
    let Args {
        path,
        speed,
        max,
        dump,
        frames,
        domain,
        root,
    } = args;
    let (speed, max, dump) = (*speed, *max, *dump);
    if let Some(dir) = frames {
        return export_frames(path, dir);
    }
    if !(speed.is_finite() && speed > 0.0 && speed <= 1e6) {
        eprintln!("umbrad: replay: --speed must be above 0 and at most 1e6 (got {speed})");
        return ExitCode::from(EX_USAGE);
    }
    let pace = if max { Pace::Max } else { Pace::Speed(speed) };
    let target = if dump {
        ReplayTarget::Dump
    } else {
        ReplayTarget::Bus {
            domain: domain.clone(),
            root: root.clone(),
            pace,
        }
    };
    replay(path, target)
}

/// Where a replay's samples go.
enum ReplayTarget {
    /// JSON lines on stdout.
    Dump,
    /// The bus.
    Bus {
        domain: Option<String>,
        root: Option<PathBuf>,
        pace: Pace,
    },
}

/// Reads a record, or says why not (on stderr) and with which exit code. A record cut short
/// is read, with a warning.
fn open_record(path: &Path) -> Result<umbrad::record::Record, ExitCode> {
    let record = match umbrad::record::read(path) {
        Ok(record) => record,
        Err(ReadError::Io(e)) => {
            eprintln!("umbrad: {}: {e}", path.display());
            return Err(ExitCode::from(EX_NOINPUT));
        }
        Err(ReadError::Invalid(why)) => {
            eprintln!("umbrad: {}: {why}", path.display());
            return Err(ExitCode::from(EX_DATAERR));
        }
    };
    if let Some(why) = &record.truncated {
        eprintln!(
            "umbrad: warning: {}: {why}; replaying the {} whole events",
            path.display(),
            record.events.len()
        );
    }
    Ok(record)
}

fn replay(path: &Path, target: ReplayTarget) -> ExitCode {
    let record = match open_record(path) {
        Ok(record) => record,
        Err(code) => return code,
    };
    let mut config = match Config::parse_recorded(&record.header.config, &record.header.config_path)
    {
        Ok(config) => config,
        Err(e) => {
            eprintln!(
                "umbrad: {}: the recorded configuration: {e}",
                path.display()
            );
            return ExitCode::from(EX_CONFIG);
        }
    };
    // The observing cameras' poses are worked out again from the spots recorded: with the
    // rigs recorded with them, not those on this machine now.
    if let Err(e) = umbrad::laser::config::rigs_from_record(&mut config.camera, &record.header.rigs)
    {
        eprintln!("umbrad: {}: {e}", path.display());
        return ExitCode::from(EX_DATAERR);
    }
    let (domain, root, pace) = match target {
        ReplayTarget::Dump => {
            let mut out = umbrad::core::replay::JsonLines::new(std::io::stdout().lock());
            umbrad::core::replay::replay_into(&record, &config, &mut out);
            return match out.finish() {
                Ok(()) => ExitCode::SUCCESS,
                // The reader went away: nothing left to tell.
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("umbrad: stdout: {e}");
                    ExitCode::FAILURE
                }
            };
        }
        ReplayTarget::Bus { domain, root, pace } => (domain, root, pace),
    };
    if let Some(domain) = domain {
        config.bus.domain = domain;
    }
    if let Some(root) = root {
        config.bus.root = root;
    }
    let bus = config.bus.bus_config();
    if let Err(e) = umbra_msg::validate_domain(&bus.domain).and_then(|()| bus.validate()) {
        eprintln!("umbrad: replay bus: {e}");
        return ExitCode::from(EX_USAGE);
    }
    init_logging(&config);
    let played = runtime().and_then(|runtime| {
        runtime.block_on(async {
            let shutdown = shutdown_signal()?;
            let stats =
                umbrad::core::replay::replay_on_bus(&record, &config, &bus, pace, shutdown, || {
                    tracing::info!("replaying")
                })
                .await
                .context("cannot replay")?;
            anyhow::Ok(stats)
        })
    });
    match played {
        Ok(stats) => {
            tracing::info!(events = stats.events, "replay finished");
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!(error = format!("{e:#}"), "replay failed");
            eprintln!("umbrad: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// `umbrad replay PATH --frames DIR`: the recorded frames as image files, each camera's rig
/// beside them.
fn export_frames(path: &Path, dir: &Path) -> ExitCode {
    use umbrad::laser::{write_image, Image, PixelFormat};
    let record = match open_record(path) {
        Ok(record) => record,
        Err(code) => return code,
    };
    if record.frame_count() == 0 {
        eprintln!(
            "umbrad: {}: no frames in this record (record with --record-frames)",
            path.display()
        );
        return ExitCode::from(EX_DATAERR);
    }
    if let Err(e) = std::fs::create_dir_all(dir) {
        eprintln!("umbrad: {}: {e}", dir.display());
        return ExitCode::from(EX_CANTCREAT);
    }
    for (id, rig) in &record.header.rigs {
        let file = dir.join(format!("cam{id}.rig.toml"));
        if let Err(e) = std::fs::write(&file, rig) {
            eprintln!("umbrad: {}: {e}", file.display());
            return ExitCode::from(EX_CANTCREAT);
        }
    }
    let mut counts = std::collections::BTreeMap::<u32, u64>::new();
    for frame in record.frames() {
        let frame = match frame {
            Ok(frame) => frame,
            Err(why) => {
                eprintln!("umbrad: {}: {why}", path.display());
                return ExitCode::from(EX_DATAERR);
            }
        };
        let f = &frame.image;
        let (format, data, ext) = match f.format {
            PixelFormat::Gray8 => (PixelFormat::Gray8, f.data.clone(), "pgm"),
            PixelFormat::Rgb8 => (PixelFormat::Rgb8, f.data.clone(), "png"),
            // What the detector reads of a YUYV frame: its luma.
            PixelFormat::Yuyv => (
                PixelFormat::Gray8,
                f.data.iter().step_by(2).copied().collect(),
                "pgm",
            ),
        };
        let n = counts.entry(frame.camera_id).or_default();
        *n += 1;
        let suffix = match frame.laser_off {
            Some(true) => "-off",
            _ => "",
        };
        let file = dir.join(format!(
            "cam{}-{:06}-{}{suffix}.{ext}",
            frame.camera_id, n, frame.mono_ns
        ));
        let image = Image {
            width: f.width,
            height: f.height,
            format,
            data,
        };
        if let Err(e) = write_image(&file, &image) {
            eprintln!("umbrad: {e}");
            return ExitCode::from(EX_CANTCREAT);
        }
    }
    for (id, n) in counts {
        println!("camera {id}: {n} frames");
    }
    ExitCode::SUCCESS
}
