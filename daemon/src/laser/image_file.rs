//! Frames from image files, and the offline solve behind `umbrad laser-solve`: 8-bit binary PGM
//! (P5, own codec) and 8-bit gray or RGB PNG (the `png` crate), and a serializable report per
//! image. The codecs are pure (bytes in, [`Image`] out); only [`read_image`], [`write_image`]
//! and [`solve_image_file`] touch the file system.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use serde::Serialize;
use thiserror::Error;

use super::detect::Detector;
use super::frame::{Image, PixelFormat};
use super::rig::Rig;
use super::sight::Sighter;
use super::solve::{PlaneSolution, Refusal};
use super::view::{locate, Pose, SeenSpot, ViewRefusal, ViewSettings};

/// Why an image file gave no frame.
#[derive(Debug, Error)]
pub enum ImageError {
    /// The file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A malformed PGM.
    #[error("PGM: {0}")]
    Pgm(String),
    /// A malformed PNG, or one the png crate refused.
    #[error("PNG: {0}")]
    Png(String),
    /// A well-formed file of a kind the detector does not take.
    #[error("unsupported image: {0}")]
    Unsupported(String),
}

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

/// Decodes a PGM (P5, maxval ≤ 255) or PNG (8-bit gray or RGB; alpha is dropped) by its first
/// bytes.
pub fn decode_image(bytes: &[u8]) -> Result<Image, ImageError> {
    if bytes.starts_with(&PNG_SIGNATURE) {
        decode_png(bytes)
    } else if bytes.starts_with(b"P5") {
        decode_pgm(bytes)
    } else {
        Err(ImageError::Unsupported(
            "neither a binary PGM (P5) nor a PNG".into(),
        ))
    }
}

/// Reads an image file (PGM or PNG, by content).
pub fn read_image(path: &Path) -> Result<Image, ImageError> {
    let bytes = std::fs::read(path).map_err(|source| ImageError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    decode_image(&bytes)
}

/// Writes an image file: PNG if the name ends in `.png`, PGM otherwise.
pub fn write_image(path: &Path, image: &Image) -> Result<(), ImageError> {
    let png = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    let bytes = if png {
        encode_png(image)?
    } else {
        encode_pgm(image)?
    };
    std::fs::write(path, bytes).map_err(|source| ImageError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Decodes a binary PGM: `P5`, width, height, maxval (≤ 255) separated by whitespace and `#`
/// comments, one whitespace byte, then the rows. Values are taken as they are (maxval < 255 is
/// not rescaled: the detector works on counts).
pub fn decode_pgm(bytes: &[u8]) -> Result<Image, ImageError> {
    let err = |m: &str| ImageError::Pgm(m.to_string());
    if !bytes.starts_with(b"P5") {
        return Err(err("not a binary PGM (magic P5)"));
    }
    let mut pos = 2;
    let mut fields = [0u64; 3];
    for field in fields.iter_mut() {
        // Whitespace and comments before each number.
        loop {
            match bytes.get(pos) {
                Some(b) if b.is_ascii_whitespace() => pos += 1,
                Some(b'#') => {
                    while bytes.get(pos).is_some_and(|&b| b != b'\n') {
                        pos += 1;
                    }
                }
                Some(_) => break,
                None => return Err(err("header ends early")),
            }
        }
        let start = pos;
        while bytes.get(pos).is_some_and(u8::is_ascii_digit) {
            pos += 1;
        }
        if pos == start || pos - start > 9 {
            return Err(err("header field is not a number"));
        }
        *field = bytes[start..pos]
            .iter()
            .fold(0, |v, &d| v * 10 + (d - b'0') as u64);
    }
    match bytes.get(pos) {
        Some(b) if b.is_ascii_whitespace() => pos += 1,
        _ => return Err(err("no whitespace after maxval")),
    }
    let [width, height, maxval] = fields;
    if maxval == 0 || maxval > 255 {
        return Err(ImageError::Unsupported(format!(
            "PGM maxval {maxval}: only 8-bit (1..=255)"
        )));
    }
    if width == 0 || height == 0 || width > 32_768 || height > 32_768 {
        return Err(err("width and height must be 1..=32768"));
    }
    let n = (width * height) as usize;
    let data = bytes.get(pos..pos + n).ok_or_else(|| {
        ImageError::Pgm(format!("{} bytes of pixels, {n} needed", bytes.len() - pos))
    })?;
    Ok(Image {
        width: width as u32,
        height: height as u32,
        format: PixelFormat::Gray8,
        data: data.to_vec(),
    })
}

/// Encodes a Gray8 image as binary PGM.
pub fn encode_pgm(image: &Image) -> Result<Vec<u8>, ImageError> {
    if image.format != PixelFormat::Gray8 {
        return Err(ImageError::Unsupported("PGM holds Gray8 only".into()));
    }
    let mut out = format!("P5\n{} {}\n255\n", image.width, image.height).into_bytes();
    out.extend_from_slice(&image.data);
    Ok(out)
}

/// Decodes a PNG to Gray8 or Rgb8 (palette and low bit depths expanded, 16-bit reduced to 8,
/// alpha dropped).
pub fn decode_png(bytes: &[u8]) -> Result<Image, ImageError> {
    let perr = |e: png::DecodingError| ImageError::Png(e.to_string());
    let mut decoder = png::Decoder::new(Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().map_err(perr)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| ImageError::Png("image too large".into()))?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(perr)?;
    if info.bit_depth != png::BitDepth::Eight {
        return Err(ImageError::Unsupported(format!(
            "PNG bit depth {:?}",
            info.bit_depth
        )));
    }
    let (w, h) = (info.width as usize, info.height as usize);
    let channels = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        other => {
            return Err(ImageError::Unsupported(format!(
                "PNG colour type {other:?}"
            )))
        }
    };
    let keep = if channels <= 2 { 1 } else { 3 };
    let mut data = Vec::with_capacity(w * h * keep);
    for row in buf.chunks(info.line_size).take(h) {
        for px in row[..w * channels].chunks_exact(channels) {
            data.extend_from_slice(&px[..keep]);
        }
    }
    Ok(Image {
        width: info.width,
        height: info.height,
        format: if keep == 1 {
            PixelFormat::Gray8
        } else {
            PixelFormat::Rgb8
        },
        data,
    })
}

/// Encodes a Gray8 or Rgb8 image as PNG.
pub fn encode_png(image: &Image) -> Result<Vec<u8>, ImageError> {
    let color = match image.format {
        PixelFormat::Gray8 => png::ColorType::Grayscale,
        PixelFormat::Rgb8 => png::ColorType::Rgb,
        PixelFormat::Yuyv => return Err(ImageError::Unsupported("PNG cannot hold YUYV".into())),
    };
    let perr = |e: png::EncodingError| ImageError::Png(e.to_string());
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, image.width, image.height);
        enc.set_color(color);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::High);
        let mut writer = enc.write_header().map_err(perr)?;
        writer.write_image_data(&image.data).map_err(perr)?;
        writer.finish().map_err(perr)?;
    }
    Ok(out)
}

/// One spot in a report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReportSpot {
    /// The beam's id.
    pub laser: u32,
    /// Centre, distorted pixels.
    pub u: f64,
    /// Centre, distorted pixels.
    pub v: f64,
    /// The spot on its beam, camera frame, mm.
    pub point_mm: [f64; 3],
    /// Signed distance from the plane, mm (0 without a plane).
    pub residual_mm: f64,
    /// Whether the plane fit used it.
    pub inlier: bool,
}

/// What `laser-solve` prints for one image (one JSON object). Plane fields are null when the
/// frame was refused or the file unreadable.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImageReport {
    /// The image's path as given.
    pub image: String,
    /// Whether a plane was found.
    pub ok: bool,
    /// The refusal's [`RefusalReason::as_str`](super::RefusalReason::as_str),
    /// `"unreadable_image"` for a file that gave no frame, null when ok.
    pub reason: Option<String>,
    /// What went wrong in words, null when ok.
    pub error: Option<String>,
    /// See [`PlaneSolution`].
    pub distance_mm: Option<f64>,
    /// See [`PlaneSolution`].
    pub perpendicular_mm: Option<f64>,
    /// See [`PlaneSolution`].
    pub normal: Option<[f64; 3]>,
    /// See [`PlaneSolution`].
    pub theta_x_deg: Option<f64>,
    /// See [`PlaneSolution`].
    pub theta_y_deg: Option<f64>,
    /// See [`PlaneSolution`].
    pub sigma_distance_mm: Option<f64>,
    /// See [`PlaneSolution`].
    pub sigma_theta_x_deg: Option<f64>,
    /// See [`PlaneSolution`].
    pub sigma_theta_y_deg: Option<f64>,
    /// Every spot found.
    pub spots: Vec<ReportSpot>,
}

impl ImageReport {
    /// The report of a solved or refused frame.
    pub fn new(image: &str, result: &Result<PlaneSolution, Refusal>) -> Self {
        let spot = |s: &super::solve::Spot| ReportSpot {
            laser: s.laser,
            u: s.u,
            v: s.v,
            point_mm: s.point_mm,
            residual_mm: s.residual_mm,
            inlier: s.inlier,
        };
        match result {
            Ok(p) => Self {
                image: image.to_string(),
                ok: true,
                reason: None,
                error: None,
                distance_mm: Some(p.distance_mm),
                perpendicular_mm: Some(p.perpendicular_mm),
                normal: Some(p.normal),
                theta_x_deg: Some(p.theta_x_deg),
                theta_y_deg: Some(p.theta_y_deg),
                sigma_distance_mm: Some(p.sigma_distance_mm),
                sigma_theta_x_deg: Some(p.sigma_theta_x_deg),
                sigma_theta_y_deg: Some(p.sigma_theta_y_deg),
                spots: p.spots.iter().map(spot).collect(),
            },
            Err(r) => Self {
                reason: Some(r.reason.as_str().to_string()),
                error: Some(format!("refused: {r}")),
                spots: r.spots.iter().map(spot).collect(),
                ..Self::failed(image)
            },
        }
    }

    /// The report of a file that gave no frame.
    pub fn unreadable(image: &str, error: &ImageError) -> Self {
        Self {
            reason: Some("unreadable_image".to_string()),
            error: Some(error.to_string()),
            ..Self::failed(image)
        }
    }

    fn failed(image: &str) -> Self {
        Self {
            image: image.to_string(),
            ok: false,
            reason: None,
            error: None,
            distance_mm: None,
            perpendicular_mm: None,
            normal: None,
            theta_x_deg: None,
            theta_y_deg: None,
            sigma_distance_mm: None,
            sigma_theta_x_deg: None,
            sigma_theta_y_deg: None,
            spots: Vec::new(),
        }
    }
}

/// Reads one image file and solves it with a fresh detector (no tracking between images).
pub fn solve_image_file(rig: &Rig, path: &Path) -> ImageReport {
    let mut detector = Detector::new(rig);
    solve_image_file_with(&mut detector, path)
}

/// [`solve_image_file`] reusing a detector across many files (its tracking is reset first).
pub fn solve_image_file_with(detector: &mut Detector, path: &Path) -> ImageReport {
    let name = path.display().to_string();
    match read_image(path) {
        Ok(image) => {
            detector.reset_tracking();
            ImageReport::new(&name, &detector.solve(&image.as_frame()))
        }
        Err(e) => ImageReport::unreadable(&name, &e),
    }
}

/// What `laser-solve --observer-rig` prints for the observer's image (one JSON object after
/// the observed image's): the observing camera's pose in the observed camera's frame (see
/// [`super::view`] for the convention). Pose fields are null when refused.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ViewReport {
    /// The observer's image path as given.
    pub image: String,
    /// The observed camera's image it was located from.
    pub observes: String,
    /// Whether a pose was found.
    pub ok: bool,
    /// The refusal's [`ViewRefusal::as_str`], `"unreadable_image"` for a file that gave no
    /// frame, null when ok.
    pub reason: Option<String>,
    /// What went wrong in words, null when ok.
    pub error: Option<String>,
    /// The observer's projection centre, observed camera's frame, mm.
    pub position_mm: Option<[f64; 3]>,
    /// Observer-to-observed rotation, unit quaternion `[x, y, z, w]`.
    pub rotation_xyzw: Option<[f64; 4]>,
    /// 1σ of `position_mm`, mm.
    pub sigma_position_mm: Option<[f64; 3]>,
    /// 1σ of the rotation about the observed camera's x, y, z axes, degrees.
    pub sigma_rotation_deg: Option<[f64; 3]>,
    /// Covariance over position (mm) and rotation (rad), row-major 6×6.
    pub covariance: Option<Vec<f64>>,
    /// RMS distance of the matched spots from where the pose puts them, pixels.
    pub rms_px: Option<f64>,
    /// Centroid noise measured on the residuals, pixels.
    pub noise_px: Option<f64>,
    /// Each matched beam's spot in the observer's image.
    pub matches: Vec<ViewMatch>,
    /// Every spot the observer saw.
    pub seen: Vec<SeenSpot>,
}

/// A beam matched to a spot the observer saw.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ViewMatch {
    /// The observed camera's beam.
    pub laser: u32,
    /// Centre in the observer's image, distorted pixels.
    pub u: f64,
    /// Centre in the observer's image, distorted pixels.
    pub v: f64,
}

/// Locates the observing camera of `observer` (a rig without lasers) from its image
/// `observer_image` and the plane the observed camera's image gave (`plane`, from `subject`'s
/// image `observes`; `None` when that image could not be read), starting from `prior` when
/// given, else trying every matching.
pub fn locate_image_pair(
    subject: &Rig,
    plane: Option<&Result<PlaneSolution, Refusal>>,
    observes: &str,
    observer: &Rig,
    observer_image: &Path,
    prior: Option<&Pose>,
) -> ViewReport {
    let mut report = ViewReport {
        image: observer_image.display().to_string(),
        observes: observes.to_string(),
        ok: false,
        reason: None,
        error: None,
        position_mm: None,
        rotation_xyzw: None,
        sigma_position_mm: None,
        sigma_rotation_deg: None,
        covariance: None,
        rms_px: None,
        noise_px: None,
        matches: Vec::new(),
        seen: Vec::new(),
    };
    let refuse = |mut r: ViewReport, reason: ViewRefusal, why: String| {
        r.reason = Some(reason.as_str().to_string());
        r.error = Some(why);
        r
    };
    let image = match read_image(observer_image) {
        Ok(image) => image,
        Err(e) => {
            report.reason = Some("unreadable_image".to_string());
            report.error = Some(e.to_string());
            return report;
        }
    };
    let seen = match Sighter::new(observer).sight(&image.as_frame(), None) {
        Ok(seen) => seen,
        Err(r) => return refuse(report, r, format!("refused: {r}")),
    };
    report.seen = seen.clone();
    let plane = match plane {
        Some(Ok(p)) => p,
        Some(Err(r)) => {
            let why = format!("refused: the observed image gave no plane ({r})");
            return refuse(report, ViewRefusal::SubjectRefused, why);
        }
        None => {
            let why = format!("refused: the observed image {observes} could not be read");
            return refuse(report, ViewRefusal::SubjectRefused, why);
        }
    };
    let settings = ViewSettings::from_rig(observer);
    match locate(subject, plane, &observer.camera, &seen, prior, &settings) {
        Ok(s) => {
            let c = &s.covariance;
            report.ok = true;
            report.position_mm = Some(s.pose.position_mm.into());
            report.rotation_xyzw = Some(s.pose.quaternion_xyzw());
            report.sigma_position_mm = Some([0, 1, 2].map(|k| c[(k, k)].sqrt()));
            report.sigma_rotation_deg = Some([3, 4, 5].map(|k| c[(k, k)].sqrt().to_degrees()));
            report.covariance = Some((0..36).map(|k| c[(k / 6, k % 6)]).collect());
            report.rms_px = Some(s.rms_px);
            report.noise_px = Some(s.noise_px);
            report.matches = s
                .matches
                .iter()
                .map(|&(laser, j)| ViewMatch {
                    laser,
                    u: seen[j].u,
                    v: seen[j].v,
                })
                .collect();
            report
        }
        Err(r) => refuse(report, r, format!("refused: {r}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pgm_round_trip_and_comments() {
        let img = Image {
            width: 3,
            height: 2,
            format: PixelFormat::Gray8,
            data: vec![0, 1, 2, 253, 254, 255],
        };
        let bytes = encode_pgm(&img).unwrap();
        assert_eq!(decode_image(&bytes).unwrap(), img);
        let commented = b"P5 # made by hand\n3 # width\n 2\n255\n\x00\x01\x02\xfd\xfe\xff";
        assert_eq!(decode_pgm(commented).unwrap(), img);
        assert!(matches!(
            decode_pgm(b"P5\n3 2\n65535\n"),
            Err(ImageError::Unsupported(_))
        ));
        assert!(matches!(
            decode_pgm(b"P5\n3 2\n255\n\x00"),
            Err(ImageError::Pgm(_))
        ));
        assert!(matches!(decode_pgm(b"P5\n3"), Err(ImageError::Pgm(_))));
        assert!(matches!(
            decode_image(b"P2\n3 2\n255\n"),
            Err(ImageError::Unsupported(_))
        ));
    }

    #[test]
    fn png_round_trip_gray_and_rgb() {
        for (format, n) in [(PixelFormat::Gray8, 12), (PixelFormat::Rgb8, 36)] {
            let img = Image {
                width: 4,
                height: 3,
                format,
                data: (0..n).map(|i| (i * 7) as u8).collect(),
            };
            let bytes = encode_png(&img).unwrap();
            assert_eq!(decode_image(&bytes).unwrap(), img);
        }
        assert!(matches!(
            decode_png(&PNG_SIGNATURE),
            Err(ImageError::Png(_))
        ));
    }
}
