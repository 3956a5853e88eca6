//! The record `umbrad --record PATH` writes: its header (the configuration and every rig, as
//! loaded), and where the file goes.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use umbrad::config::Config;
use umbrad::record::{RecordHeader, Recorder};

use super::{EX_CANTCREAT, EX_CONFIG};

/// Starts recording into `path` (a file, or a directory for a new file) the inputs of the
/// daemon that runs `config`, loaded from `config_file`; with `frames`, every camera frame
/// too. On failure it says why on stderr and gives the exit code.
pub(crate) fn start(
    path: &Path,
    config_file: &Path,
    config: &Config,
    frames: bool,
) -> Result<Recorder, ExitCode> {
    let text = match std::fs::read_to_string(config_file) {
        Ok(text) => text,
        Err(e) => {
            eprintln!("umbrad: {}: {e}", config_file.display());
            return Err(ExitCode::from(EX_CONFIG));
        }
    };
    let config_path = std::path::absolute(config_file).unwrap_or(config_file.to_path_buf());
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
            return Err(ExitCode::from(EX_CANTCREAT));
        }
    };
    let created = Recorder::create(path, &header).map(|r| if frames { r.with_frames() } else { r });
    match created {
        Ok(recorder) => {
            tracing::info!(record = %path.display(), "recording");
            Ok(recorder)
        }
        Err(e) => {
            eprintln!("umbrad: cannot record: {e}");
            Err(ExitCode::from(EX_CANTCREAT))
        }
    }
}

/// The file `--record PATH` writes: a new file in PATH when it is a directory, named by the
/// start time; PATH itself otherwise, after an existing regular file there is renamed out of
/// the way (a service restarted after a crash must not overwrite the record of that crash).
fn record_path(path: &Path) -> std::io::Result<PathBuf> {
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
fn free_name(path: &Path) -> PathBuf {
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
