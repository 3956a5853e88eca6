//! `umbrad`: parses arguments, sets up logging, loads the configuration, wires SIGTERM and
//! SIGINT to one shutdown, and runs [`umbrad::run`] (with `--record`, writing every input to
//! a record) or replays a record (`umbrad replay`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use tokio::signal::unix::{signal, SignalKind};
use tracing_subscriber::EnvFilter;
use umbrad::config::{Config, LogFormat};
use umbrad::core::replay::Pace;
use umbrad::record::{ReadError, RecordHeader, Recorder};

/// sysexits.h EX_CONFIG: the configuration is invalid.
const EX_CONFIG: u8 = 78;
/// sysexits.h EX_DATAERR: the record is not one this umbrad can replay.
const EX_DATAERR: u8 = 65;
/// sysexits.h EX_USAGE: a bad option value.
const EX_USAGE: u8 = 64;
/// sysexits.h EX_NOINPUT: the record cannot be read.
const EX_NOINPUT: u8 = 66;
/// sysexits.h EX_CANTCREAT: the record cannot be created.
const EX_CANTCREAT: u8 = 73;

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
    LaserSolve {
        /// The rig file (camera intrinsics and laser beams; see config/rigs/).
        #[arg(long, value_name = "RIG.toml")]
        rig: PathBuf,
        /// PGM (P5, 8-bit) or PNG (8-bit gray or RGB) images.
        #[arg(required = true, value_name = "IMAGE")]
        images: Vec<PathBuf>,
        /// The observing camera's rig (a camera without lasers; see
        /// config/rigs/example-observer.toml).
        #[arg(long, value_name = "RIG.toml", requires = "observer_image")]
        observer_rig: Option<PathBuf>,
        /// The observing camera's image of the same spots, taken with IMAGE.
        #[arg(long, value_name = "IMAGE", requires = "observer_rig")]
        observer_image: Option<PathBuf>,
        /// Where the observer is expected, in the observed camera's frame: position (mm) and
        /// rotation (unit quaternion), `X,Y,Z,QX,QY,QZ,QW`. Without it every matching of spots
        /// to beams is tried (a regular pattern of beams may then be ambiguous).
        #[arg(long, value_name = "X,Y,Z,QX,QY,QZ,QW", requires = "observer_rig")]
        observer_prior: Option<String>,
    },
    /// Replay a record (`--record`) through the same core, with time taken only from the
    /// record: on the bus as the live daemon published it (for `umbractl watch` and any
    /// client), or as JSON lines (`--dump`). Exit 0 when replayed (also when the record was cut
    /// short: a warning says where), 65 when the file is not an umbra record of this version,
    /// 66 when it cannot be read, 78 when its configuration is invalid, 64 for a bad --speed,
    /// --domain or --root, 1 when the bus cannot be opened.
    Replay {
        /// The record file.
        #[arg(value_name = "PATH")]
        path: PathBuf,
        /// Play at this multiple of the recorded speed.
        #[arg(long, value_name = "X", default_value_t = 1.0, conflicts_with = "max")]
        speed: f64,
        /// Play as fast as the CPU allows.
        #[arg(long)]
        max: bool,
        /// Print every output sample as one JSON line (the fields of `umbractl --format
        /// json`, with `topic`) instead of publishing on the bus; always as fast as possible.
        #[arg(long, conflicts_with_all = ["speed", "max"])]
        dump: bool,
        /// Write the recorded camera frames (`--record-frames`) to DIR instead of replaying:
        /// `cam<ID>-<N>-<mono_ns>.pgm` (gray; YUYV as its luma) or `.png` (RGB), and each
        /// camera's rig as `cam<ID>.rig.toml`, for `umbrad laser-solve --rig`.
        #[arg(long, value_name = "DIR", conflicts_with_all = ["speed", "max", "dump"])]
        frames: Option<PathBuf>,
        /// Publish in this bus domain instead of the recorded configuration's.
        #[arg(long, value_name = "NAME")]
        domain: Option<String>,
        /// The iceoryx2 root directory of that bus instead of the recorded configuration's.
        #[arg(long, value_name = "DIR")]
        root: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let args = Args::parse();
    match &args.command {
        Some(Command::LaserSolve {
            rig,
            images,
            observer_rig,
            observer_image,
            observer_prior,
        }) => {
            return match (observer_rig, observer_image) {
                (Some(o), Some(i)) => {
                    laser_solve_pair(rig, images, o, i, observer_prior.as_deref())
                }
                _ => laser_solve(rig, images),
            }
        }
        Some(Command::Replay {
            path,
            speed,
            max,
            dump,
            frames,
            domain,
            root,
        }) => {
            if let Some(dir) = frames {
                return export_frames(path, dir);
            }
            if !(speed.is_finite() && *speed > 0.0 && *speed <= 1e6) {
                eprintln!("umbrad: replay: --speed must be above 0 and at most 1e6 (got {speed})");
                return ExitCode::from(EX_USAGE);
            }
            let pace = if *max { Pace::Max } else { Pace::Speed(*speed) };
            let target = if *dump {
                ReplayTarget::Dump
            } else {
                ReplayTarget::Bus {
                    domain: domain.clone(),
                    root: root.clone(),
                    pace,
                }
            };
            return replay(path, target);
        }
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
        Some(path) => {
            let text = match std::fs::read_to_string(&args.config) {
                Ok(text) => text,
                Err(e) => {
                    eprintln!("umbrad: {}: {e}", args.config.display());
                    return ExitCode::from(EX_CONFIG);
                }
            };
            let config_path = std::path::absolute(&args.config).unwrap_or(args.config.clone());
            let mut header = RecordHeader::new(&config_path, text);
            for camera in &config.camera {
                // Loading the configuration read each rig: it is there.
                if let Ok(rig) = std::fs::read_to_string(&camera.rig) {
                    header.rigs.insert(camera.id, rig);
                }
            }
            let path = &match record_path(path) {
                Ok(path) => path,
                Err(e) => {
                    eprintln!("umbrad: cannot record: {}: {e}", path.display());
                    return ExitCode::from(EX_CANTCREAT);
                }
            };
            let created = Recorder::create(path, &header).map(|r| {
                if args.record_frames {
                    r.with_frames()
                } else {
                    r
                }
            });
            match created {
                Ok(recorder) => {
                    tracing::info!(record = %path.display(), "recording");
                    Some(recorder)
                }
                Err(e) => {
                    eprintln!("umbrad: cannot record: {e}");
                    return ExitCode::from(EX_CANTCREAT);
                }
            }
        }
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

/// `laser-solve` for an image pair: the observed camera's image, then the observer's.
fn laser_solve_pair(
    rig: &std::path::Path,
    images: &[PathBuf],
    observer_rig: &std::path::Path,
    observer_image: &std::path::Path,
    prior: Option<&str>,
) -> ExitCode {
    let [image] = images else {
        eprintln!(
            "umbrad: laser-solve with an observer takes one IMAGE of the observed camera, not {}",
            images.len()
        );
        return ExitCode::from(EX_USAGE);
    };
    let prior = match prior.map(parse_pose).transpose() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("umbrad: --observer-prior: {e}");
            return ExitCode::from(EX_USAGE);
        }
    };
    let load = |path: &std::path::Path| {
        umbrad::laser::Rig::load(path).map_err(|e| {
            eprintln!("{e}");
            ExitCode::from(EX_CONFIG)
        })
    };
    let (subject, observer) = match (load(rig), load(observer_rig)) {
        (Ok(s), Ok(o)) => (s, o),
        (Err(code), _) | (_, Err(code)) => return code,
    };
    if subject.beams.len() < umbrad::laser::view::MIN_VIEW_SPOTS {
        eprintln!(
            "{}: locating an observer needs at least {} beams, the rig has {}",
            rig.display(),
            umbrad::laser::view::MIN_VIEW_SPOTS,
            subject.beams.len()
        );
        return ExitCode::from(EX_CONFIG);
    }
    if !observer.beams.is_empty() {
        eprintln!(
            "{}: an observing camera's rig has no lasers, this one has {}",
            observer_rig.display(),
            observer.beams.len()
        );
        return ExitCode::from(EX_CONFIG);
    }
    let name = image.display().to_string();
    let (report, plane) = match umbrad::laser::read_image(image) {
        Ok(frame) => {
            let result = umbrad::laser::Detector::new(&subject).solve(&frame.as_frame());
            (
                umbrad::laser::ImageReport::new(&name, &result),
                Some(result),
            )
        }
        Err(e) => (umbrad::laser::ImageReport::unreadable(&name, &e), None),
    };
    let view = umbrad::laser::image_file::locate_image_pair(
        &subject,
        plane.as_ref(),
        &name,
        &observer,
        observer_image,
        prior.as_ref(),
    );
    let unreadable = plane.is_none() || view.reason.as_deref() == Some("unreadable_image");
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    let lines = [serde_json::to_string(&report), serde_json::to_string(&view)];
    for line in lines {
        match line {
            Ok(line) => {
                if writeln!(out, "{line}").is_err() {
                    return ExitCode::SUCCESS;
                }
            }
            Err(e) => {
                eprintln!("umbrad: cannot encode the report: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    if unreadable {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}

/// `X,Y,Z,QX,QY,QZ,QW`: a position (mm) and a unit quaternion.
fn parse_pose(text: &str) -> Result<umbrad::laser::view::Pose, String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .map_err(|_| format!("{v:?} is not a number"))
        })
        .collect::<Result<_, _>>()?;
    let [x, y, z, qx, qy, qz, qw] = values[..] else {
        return Err(format!(
            "wants 7 numbers X,Y,Z,QX,QY,QZ,QW, got {}",
            values.len()
        ));
    };
    if values.iter().any(|v| !v.is_finite()) {
        return Err("every number must be finite".to_string());
    }
    let q = nalgebra::Quaternion::new(qw, qx, qy, qz);
    if (q.norm() - 1.0).abs() > 1e-3 {
        return Err(format!("the quaternion's norm is {:.4}, not 1", q.norm()));
    }
    let rotation = nalgebra::UnitQuaternion::from_quaternion(q).to_rotation_matrix();
    Ok(umbrad::laser::view::Pose {
        rotation: *rotation.matrix(),
        position_mm: nalgebra::Vector3::new(x, y, z),
    })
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

/// The file `--record PATH` writes: a new file in PATH when it is a directory, named by the
/// start time; PATH itself otherwise, after an existing regular file there is renamed out of
/// the way (a service restarted after a crash must not overwrite the record of that crash).
fn record_path(path: &std::path::Path) -> std::io::Result<PathBuf> {
    if path.is_dir() {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
            .unwrap_or(0);
        let stamp = umbra_msg::iso8601_utc_ms(now)
            .unwrap_or_else(|| now.to_string())
            .replace(':', "-");
        return Ok(free_name(&path.join(format!("umbra-{stamp}.mcap"))));
    }
    // Only a regular file is moved aside: a device or a pipe given as PATH is written to.
    if std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_file()) {
        let kept = free_name(&PathBuf::from(format!("{}.1", path.display())));
        std::fs::rename(path, &kept)?;
        eprintln!(
            "umbrad: {} exists: kept as {}",
            path.display(),
            kept.display()
        );
    }
    Ok(path.to_path_buf())
}

/// `path`, or the first of `path` with its last number counted up that does not exist.
fn free_name(path: &std::path::Path) -> PathBuf {
    let mut candidate = path.to_path_buf();
    let text = path.display().to_string();
    let (stem, mut n) = match text.rsplit_once('.') {
        Some((stem, n)) if n.parse::<u32>().is_ok() => (stem.to_string(), n.parse().unwrap_or(1)),
        _ => (text.clone(), 0),
    };
    while candidate.exists() {
        n += 1;
        candidate = PathBuf::from(format!("{stem}.{n}"));
    }
    candidate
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
fn open_record(path: &std::path::Path) -> Result<umbrad::record::Record, ExitCode> {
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

fn replay(path: &std::path::Path, target: ReplayTarget) -> ExitCode {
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
fn export_frames(path: &std::path::Path, dir: &std::path::Path) -> ExitCode {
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

/// One thread: see [`serve`].
fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}

/// SIGTERM or SIGINT, whichever comes first.
fn shutdown_signal() -> anyhow::Result<impl std::future::Future<Output = ()>> {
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
