//! `umbrad laser-solve`: the laser planes of image files, as JSON lines, with the rig the
//! daemon would use; with an observer camera's image, the objective view's plane.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use super::{EX_CONFIG, EX_USAGE};

/// What `umbrad laser-solve` was asked for (its arguments).
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// The rig file (camera intrinsics and laser beams; see config/rigs/).
    #[arg(long, value_name = "RIG.toml")]
    pub rig: PathBuf,
    /// PGM (P5, 8-bit) or PNG (8-bit gray or RGB) images.
    #[arg(required = true, value_name = "IMAGE")]
    pub images: Vec<PathBuf>,
    /// The observing camera's rig (a camera without lasers; see
    /// config/rigs/example-observer.toml).
    #[arg(long, value_name = "RIG.toml", requires = "observer_image")]
    pub observer_rig: Option<PathBuf>,
    /// The observing camera's image of the same spots, taken with IMAGE.
    #[arg(long, value_name = "IMAGE", requires = "observer_rig")]
    pub observer_image: Option<PathBuf>,
    /// Where the observer is expected, in the observed camera's frame: position (mm) and
    /// rotation (unit quaternion), `X,Y,Z,QX,QY,QZ,QW`. Without it every matching of spots
    /// to beams is tried (a regular pattern of beams may then be ambiguous).
    #[arg(long, value_name = "X,Y,Z,QX,QY,QZ,QW", requires = "observer_rig")]
    pub observer_prior: Option<String>,
}

/// Runs `umbrad laser-solve`: one camera's images, or an image pair with an observer.
pub(crate) fn run(args: &Args) -> ExitCode {
    match (&args.observer_rig, &args.observer_image) {
        (Some(o), Some(i)) => pair(
            &args.rig,
            &args.images,
            o,
            i,
            args.observer_prior.as_deref(),
        ),
        _ => solve(&args.rig, &args.images),
    }
}

/// `umbrad laser-solve RIG IMAGE...`: one JSON object per image, its plane or why none.
fn solve(rig: &Path, images: &[PathBuf]) -> ExitCode {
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
/// `umbrad laser-solve RIG IMAGE --observer-rig R --observer-image I [--observer-prior P]`:
/// the plane seen by the camera and its observer together.
fn pair(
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
