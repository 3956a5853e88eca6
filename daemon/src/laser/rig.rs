//! The rig: one calibrated camera and its laser beams, each a 3-D line in the camera frame, read
//! from a strict TOML rig file and checked for every geometry that cannot measure a plane.
//! Also the detection and solver settings (`[detect]`, `[solve]`), all with documented
//! defaults. Pure apart from [`Rig::load`], which reads the file.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::intrinsics::Intrinsics;

/// Most beams a rig may have (spots are kept in small fixed-size buffers per frame).
pub const MAX_BEAMS: usize = 16;
/// A beam must pass at least this far from the projection centre (its baseline), mm.
pub const MIN_BASELINE_MM: f64 = 10.0;
/// The beams' crossings of the z = 0 plane must spread at least this far across their best
/// line, mm, or every plane's spots are collinear.
pub const MIN_ORIGIN_SPREAD_MM: f64 = 10.0;
/// Largest angle between a beam and the optical axis ("roughly parallel"), degrees.
pub const MAX_BEAM_TILT_DEG: f64 = 45.0;

/// Which 8-bit channel of a colour frame the detector looks at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Channel {
    /// Rec. 601 luma (the Y plane of YUYV as it is; computed from RGB).
    #[default]
    Luma,
    /// Red (computed from YUV for YUYV frames).
    Red,
    /// Green.
    Green,
    /// Blue.
    Blue,
}

/// How a spot's centre is estimated inside its refinement window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Refine {
    /// Background-subtracted, thresholded intensity-weighted centroid.
    #[default]
    Centroid,
    /// Centroid, then a least-squares fit of a Gaussian to the unsaturated pixels.
    Gaussian,
}

/// Spot detection settings: the `[detect]` table. Every key is optional.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectSettings {
    /// Nearest spot depth searched and accepted (camera z), mm.
    pub near_mm: f64,
    /// Farthest spot depth searched and accepted (camera z), mm.
    pub far_mm: f64,
    /// Half-width of the band searched across each beam's image line, pixels.
    pub band_px: u32,
    /// Smallest side of the square window a spot is refined in, pixels (odd); the window grows
    /// with the spot (to 31 px) until its border is background.
    pub window_px: u32,
    /// Smallest spot area: 4-connected pixels at or above half the spot's peak.
    pub min_area_px: u32,
    /// Largest spot area (same measure); larger blobs are clutter (glints, lamps).
    pub max_area_px: u32,
    /// A spot whose brightest pixel is at least this far above the local background, 8-bit
    /// counts, is bright enough...
    pub min_peak_dn: u32,
    /// ... and so is a dimmer one whose peak, lightly smoothed (3×3), stands at least this many
    /// σ above it, σ the noise of the smoothed background around it (a far spot on a quiet or
    /// finely textured surface). Such a spot must lie within half `max_line_offset_px` of its
    /// line, and of several on a line the one standing highest is taken. 3 to 100.
    pub min_peak_sigma: f64,
    /// Largest distance of a spot's centre from its beam's image line, pixels.
    pub max_line_offset_px: f64,
    /// Channel of RGB and YUYV frames to detect in.
    pub channel: Channel,
    /// Around the previous frame's spot the line is searched first within this radius, pixels.
    pub track_radius_px: f64,
    /// Brightest peaks per line that are refined before the line is given up.
    pub max_candidates: u32,
    /// Centre estimator.
    pub refine: Refine,
    /// The camera's shot noise: variance (counts²) per count of signal, i.e. 1/K for a gain of
    /// K electrons per count (EMVA 1288 "system gain", or full well / 255 for 8 bits). It
    /// enters each spot's reported uncertainty, not the centre; 0 leaves it out.
    pub shot_noise_gain: f64,
}

impl Default for DetectSettings {
    fn default() -> Self {
        Self {
            near_mm: 500.0,
            far_mm: 8000.0,
            band_px: 3,
            window_px: 11,
            min_area_px: 3,
            max_area_px: 600,
            min_peak_dn: 20,
            min_peak_sigma: 5.0,
            max_line_offset_px: 2.0,
            channel: Channel::Luma,
            track_radius_px: 12.0,
            max_candidates: 4,
            refine: Refine::Centroid,
            shot_noise_gain: 0.0,
        }
    }
}

/// Plane solver settings: the `[solve]` table. Every key is optional.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolveSettings {
    /// With 4 or more spots, a spot whose deletion residual exceeds this many sigmas is dropped
    /// and the plane refitted.
    pub outlier_sigma: f64,
    /// Largest angle between the plane's normal and the optical axis, degrees (grazing beyond).
    pub max_incidence_deg: f64,
    /// Smallest angle between a spot's pixel ray and its beam, degrees (depth is ill-posed
    /// below).
    pub min_ray_beam_angle_deg: f64,
    /// Floor of a spot's centre uncertainty (pixel quantisation, calibration), pixels 1σ.
    pub min_centroid_sigma_px: f64,
    /// Each frame, measure the centroid noise the detector's σ misses (laser speckle, texture
    /// under the spot, lens-model error) from the spots' offsets across their image lines,
    /// and add it to every spot's σ: in the fit, the outlier gate and the reported σ. Off: the
    /// detector's σ alone.
    pub across_line_noise: bool,
}

impl Default for SolveSettings {
    fn default() -> Self {
        Self {
            outlier_sigma: 4.0,
            max_incidence_deg: 75.0,
            min_ray_beam_angle_deg: 0.1,
            min_centroid_sigma_px: 0.03,
            across_line_noise: true,
        }
    }
}

/// One calibrated laser beam: the line `origin_mm + s·direction` in the camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Beam {
    /// The beam's id in the rig file (spots are reported with it).
    pub id: u32,
    /// A point of the beam, camera frame, mm.
    pub origin_mm: [f64; 3],
    /// Unit direction, `z > 0`.
    pub direction: [f64; 3],
    /// Vanishing point of the beam in normalized image coordinates: `(dx/dz, dy/dz)`.
    vanishing: [f64; 2],
    /// Where the beam crosses the plane z = 0, mm. A spot at depth z images at the normalized
    /// point `vanishing + crossing / z`: affine in inverse depth.
    crossing_mm: [f64; 2],
}

impl Beam {
    fn new(id: u32, origin_mm: [f64; 3], direction: [f64; 3]) -> Self {
        let n = norm3(direction);
        let d = [direction[0] / n, direction[1] / n, direction[2] / n];
        let vanishing = [d[0] / d[2], d[1] / d[2]];
        let crossing_mm = [
            origin_mm[0] - origin_mm[2] * vanishing[0],
            origin_mm[1] - origin_mm[2] * vanishing[1],
        ];
        Self {
            id,
            origin_mm,
            direction: d,
            vanishing,
            crossing_mm,
        }
    }

    /// Distance of the beam from the projection centre, measured in the z = 0 plane, mm: the
    /// triangulation baseline `b` of `σ_z ≈ z²σ_u/(f·b)`.
    pub fn baseline_mm(&self) -> f64 {
        self.crossing_mm[0].hypot(self.crossing_mm[1])
    }

    /// The beam's vanishing point, normalized image coordinates.
    pub fn vanishing(&self) -> [f64; 2] {
        self.vanishing
    }

    /// The beam's crossing of the z = 0 plane, mm.
    pub fn crossing_mm(&self) -> [f64; 2] {
        self.crossing_mm
    }

    /// The point of the beam at depth `z_mm` (camera z).
    pub fn point_at_depth(&self, z_mm: f64) -> [f64; 3] {
        [
            self.crossing_mm[0] + z_mm * self.vanishing[0],
            self.crossing_mm[1] + z_mm * self.vanishing[1],
            z_mm,
        ]
    }

    /// Normalized image point of the beam's spot at inverse depth `q = 1/z` (1/mm).
    pub fn normalized_at_inverse_depth(&self, q: f64) -> (f64, f64) {
        (
            self.vanishing[0] + q * self.crossing_mm[0],
            self.vanishing[1] + q * self.crossing_mm[1],
        )
    }
}

/// A validated rig.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    /// The camera's intrinsics.
    pub camera: Intrinsics,
    /// The beams, in file order.
    pub beams: Vec<Beam>,
    /// Detection settings.
    pub detect: DetectSettings,
    /// Solver settings.
    pub solve: SolveSettings,
}

/// Why a rig file was refused. Every message names where (file, and line where known) and the
/// key.
#[derive(Debug, Error)]
pub enum RigError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The rig file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not TOML, or not this schema (unknown key, missing key, wrong type): the TOML library's
    /// message, which gives line, column and the key.
    #[error("{origin}: {message}")]
    Parse {
        /// The file, or `<rig>` for text.
        origin: String,
        /// What the parser said.
        message: String,
    },
    /// A value that cannot work.
    #[error("{origin}{}: `{key}`: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Invalid {
        /// The file, or `<rig>` for text.
        origin: String,
        /// 1-based line of the table holding the key, where known.
        line: Option<usize>,
        /// The key, e.g. `laser[2].direction` or `camera.fx`.
        key: String,
        /// What is wrong with it.
        message: String,
    },
}

impl RigError {
    /// The key an [`RigError::Invalid`] names.
    pub fn key(&self) -> Option<&str> {
        match self {
            RigError::Invalid { key, .. } => Some(key),
            _ => None,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RigFile {
    camera: toml::Spanned<CameraFile>,
    #[serde(default)]
    laser: Vec<toml::Spanned<LaserFile>>,
    #[serde(default)]
    detect: DetectSettings,
    #[serde(default)]
    solve: SolveSettings,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraFile {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    distortion: [f64; 5],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LaserFile {
    id: u32,
    origin_mm: [f64; 3],
    direction: [f64; 3],
}

/// One beam as a calibration gives it (direction need not be normalized).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamSpec {
    /// Id.
    pub id: u32,
    /// A point of the beam, camera frame, mm.
    pub origin_mm: [f64; 3],
    /// Direction (any length, forward).
    pub direction: [f64; 3],
}

struct Checker<'a> {
    origin: &'a str,
    lines: Vec<Option<usize>>,
    camera_line: Option<usize>,
}

impl Checker<'_> {
    fn err(
        &self,
        line: Option<usize>,
        key: impl Into<String>,
        message: impl Into<String>,
    ) -> RigError {
        RigError::Invalid {
            origin: self.origin.to_string(),
            line,
            key: key.into(),
            message: message.into(),
        }
    }
    fn laser(&self, i: usize, field: &str, message: impl Into<String>) -> RigError {
        let key = if field.is_empty() {
            format!("laser[{i}]")
        } else {
            format!("laser[{i}].{field}")
        };
        self.err(self.lines.get(i).copied().flatten(), key, message)
    }
    fn camera(&self, field: &str, message: impl Into<String>) -> RigError {
        self.err(self.camera_line, format!("camera.{field}"), message)
    }
}

impl Rig {
    /// Reads and validates a rig file.
    pub fn load(path: &Path) -> Result<Rig, RigError> {
        let text = std::fs::read_to_string(path).map_err(|source| RigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses and validates rig text; `origin` names it in errors (a path, or `<rig>`).
    pub fn parse(text: &str, origin: &str) -> Result<Rig, RigError> {
        let file: RigFile = toml::from_str(text).map_err(|e| RigError::Parse {
            origin: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        let line_of = |span: std::ops::Range<usize>| {
            Some(
                text.as_bytes()[..span.start.min(text.len())]
                    .iter()
                    .filter(|&&b| b == b'\n')
                    .count()
                    + 1,
            )
        };
        let checker = Checker {
            origin,
            lines: file.laser.iter().map(|l| line_of(l.span())).collect(),
            camera_line: line_of(file.camera.span()),
        };
        let c = file.camera.into_inner();
        let camera = Intrinsics {
            width: c.width,
            height: c.height,
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            distortion: c.distortion,
        };
        let beams: Vec<BeamSpec> = file
            .laser
            .into_iter()
            .map(|l| {
                let l = l.into_inner();
                BeamSpec {
                    id: l.id,
                    origin_mm: l.origin_mm,
                    direction: l.direction,
                }
            })
            .collect();
        Self::build(camera, &beams, file.detect, file.solve, &checker)
    }

    /// Builds and validates a rig from values (calibration tools, tests, simulators).
    pub fn new(
        camera: Intrinsics,
        beams: &[BeamSpec],
        detect: DetectSettings,
        solve: SolveSettings,
    ) -> Result<Rig, RigError> {
        let checker = Checker {
            origin: "<rig>",
            lines: Vec::new(),
            camera_line: None,
        };
        Self::build(camera, beams, detect, solve, &checker)
    }

    /// The beam with this id.
    pub fn beam(&self, id: u32) -> Option<&Beam> {
        self.beams.iter().find(|b| b.id == id)
    }

    fn build(
        camera: Intrinsics,
        specs: &[BeamSpec],
        detect: DetectSettings,
        solve: SolveSettings,
        ck: &Checker<'_>,
    ) -> Result<Rig, RigError> {
        check_camera(&camera, ck)?;
        check_detect(&detect, ck)?;
        check_solve(&solve, ck)?;
        // No beams at all: an observing camera's rig (`[[camera]] observes`), which sees
        // another camera's spots.
        if (1..3).contains(&specs.len()) {
            return Err(ck.err(
                None,
                "laser",
                format!(
                    "a plane needs at least 3 beams, the rig has {} (a camera that only \
                     observes another's spots has none)",
                    specs.len()
                ),
            ));
        }
        if specs.len() > MAX_BEAMS {
            return Err(ck.err(
                None,
                "laser",
                format!(
                    "at most {MAX_BEAMS} beams are supported, the rig has {}",
                    specs.len()
                ),
            ));
        }
        let mut beams = Vec::with_capacity(specs.len());
        for (i, s) in specs.iter().enumerate() {
            if let Some(j) = specs[..i].iter().position(|o| o.id == s.id) {
                return Err(ck.laser(i, "id", format!("id {} is also laser[{j}]'s", s.id)));
            }
            if s.origin_mm
                .iter()
                .any(|v| !v.is_finite() || v.abs() > 10_000.0)
            {
                return Err(ck.laser(
                    i,
                    "origin_mm",
                    "must be finite and within 10 m of the camera",
                ));
            }
            let n = norm3(s.direction);
            if !n.is_finite() || n < 1e-9 {
                return Err(ck.laser(i, "direction", "is zero (or not finite)"));
            }
            if s.direction[2] <= 0.0 {
                return Err(ck.laser(
                    i,
                    "direction",
                    "does not point forward (z <= 0): the spot could never be in front of the camera",
                ));
            }
            let beam = Beam::new(s.id, s.origin_mm, s.direction);
            let tilt = beam.direction[2].clamp(-1.0, 1.0).acos().to_degrees();
            if tilt > MAX_BEAM_TILT_DEG {
                return Err(ck.laser(
                    i,
                    "direction",
                    format!("is {tilt:.1}° from the optical axis (at most {MAX_BEAM_TILT_DEG}°)"),
                ));
            }
            let b = beam.baseline_mm();
            if b < MIN_BASELINE_MM {
                return Err(ck.laser(
                    i,
                    "origin_mm",
                    format!(
                        "the beam passes {b:.1} mm from the projection centre (at least \
                         {MIN_BASELINE_MM} mm): its image line degenerates to a point and its \
                         spot gives no depth"
                    ),
                ));
            }
            let far = beam.point_at_depth(detect.far_mm);
            match camera.project(far) {
                Some((u, v)) if camera.contains(u, v) => {}
                _ => {
                    return Err(ck.laser(
                        i,
                        "",
                        format!(
                            "the beam's spot at the far range ({} mm) is outside the image",
                            detect.far_mm
                        ),
                    ))
                }
            }
            beams.push(beam);
        }
        if !beams.is_empty() {
            check_spread(&beams, ck)?;
        }
        let rig = Rig {
            camera,
            beams,
            detect,
            solve,
        };
        check_lines_apart(&rig, ck)?;
        Ok(rig)
    }

    /// The beam's image line: distorted pixel positions at inverse depths spaced so that
    /// neighbours are about `step_px` apart, from the near to the far range, with their inverse
    /// depth. Positions outside the image are included (callers clip).
    pub fn image_line(&self, beam: &Beam, step_px: f64) -> Vec<(f64, f64, f64)> {
        let q_near = 1.0 / self.detect.near_mm;
        let q_far = 1.0 / self.detect.far_mm;
        let f = self.camera.fx.max(self.camera.fy);
        let len_px = f * beam.baseline_mm() * (q_near - q_far);
        // Distortion stretches the line by at most a few tens of percent: oversample a little.
        let n = ((len_px * 1.3 / step_px).ceil() as usize).clamp(2, 100_000);
        (0..=n)
            .map(|k| {
                let q = q_near + (q_far - q_near) * k as f64 / n as f64;
                let (x, y) = beam.normalized_at_inverse_depth(q);
                let (u, v) = self.camera.normalized_to_pixel(x, y);
                (u, v, q)
            })
            .collect()
    }
}

fn norm3(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn check_camera(c: &Intrinsics, ck: &Checker<'_>) -> Result<(), RigError> {
    if c.width == 0 || c.width > 32_768 {
        return Err(ck.camera("width", "must be 1..=32768 pixels"));
    }
    if c.height == 0 || c.height > 32_768 {
        return Err(ck.camera("height", "must be 1..=32768 pixels"));
    }
    for (key, f) in [("fx", c.fx), ("fy", c.fy)] {
        if !(10.0..=1e6).contains(&f) {
            return Err(ck.camera(
                key,
                format!("focal length {f} px is not plausible (10..1e6)"),
            ));
        }
    }
    let aspect = c.fx / c.fy;
    if !(0.5..=2.0).contains(&aspect) {
        return Err(ck.camera(
            "fy",
            format!("fx/fy = {aspect:.3}: pixels that far from square are a calibration error"),
        ));
    }
    if !c.cx.is_finite() || c.cx < 0.0 || c.cx > c.width as f64 {
        return Err(ck.camera(
            "cx",
            format!("principal point {} is outside the image width", c.cx),
        ));
    }
    if !c.cy.is_finite() || c.cy < 0.0 || c.cy > c.height as f64 {
        return Err(ck.camera(
            "cy",
            format!("principal point {} is outside the image height", c.cy),
        ));
    }
    if c.distortion
        .iter()
        .any(|k| !k.is_finite() || k.abs() > 100.0)
    {
        return Err(ck.camera("distortion", "coefficients must be finite (|k| <= 100)"));
    }
    // The radial model must be invertible out to the image corners: r·(1 + k1 r² + k2 r⁴ +
    // k3 r⁶) increasing until it reaches the corners' distorted radius.
    let corner = [
        (0.0, 0.0),
        (c.width as f64, 0.0),
        (0.0, c.height as f64),
        (c.width as f64, c.height as f64),
    ]
    .iter()
    .map(|&(u, v)| ((u - c.cx) / c.fx).hypot((v - c.cy) / c.fy))
    .fold(0.0_f64, f64::max);
    let [k1, k2, _, _, k3] = c.distortion;
    let rd = |r: f64| {
        let r2 = r * r;
        r * (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3)))
    };
    let mut r = 0.0;
    let mut last = 0.0;
    while last < corner * 1.05 {
        r += 0.001;
        let now = rd(r);
        if now <= last || r > 20.0 {
            return Err(ck.camera(
                "distortion",
                format!(
                    "the radial distortion folds back at normalized radius {r:.3}, inside the \
                     image (corner radius {corner:.3}): it cannot be inverted"
                ),
            ));
        }
        last = now;
    }
    Ok(())
}

fn check_detect(d: &DetectSettings, ck: &Checker<'_>) -> Result<(), RigError> {
    let e = |key: &str, m: String| ck.err(None, format!("detect.{key}"), m);
    if !d.near_mm.is_finite() || d.near_mm < 10.0 {
        return Err(e(
            "near_mm",
            format!("{} mm: must be at least 10 mm", d.near_mm),
        ));
    }
    if !d.far_mm.is_finite() || d.far_mm <= d.near_mm || d.far_mm > 1e6 {
        return Err(e(
            "far_mm",
            format!(
                "{} mm: must exceed near_mm ({}) and be at most 1 km",
                d.far_mm, d.near_mm
            ),
        ));
    }
    if !(1..=8).contains(&d.band_px) {
        return Err(e("band_px", format!("{}: must be 1..=8 pixels", d.band_px)));
    }
    if d.window_px & 1 == 0 || !(5..=31).contains(&d.window_px) {
        return Err(e(
            "window_px",
            format!("{}: must be odd, 5..=31 pixels", d.window_px),
        ));
    }
    if d.min_area_px == 0 || d.max_area_px <= d.min_area_px || d.max_area_px > 100_000 {
        return Err(e(
            "max_area_px",
            format!(
                "min_area_px {} and max_area_px {}: need 1 <= min < max <= 100000",
                d.min_area_px, d.max_area_px
            ),
        ));
    }
    if !(1..=254).contains(&d.min_peak_dn) {
        return Err(e(
            "min_peak_dn",
            format!("{}: must be 1..=254", d.min_peak_dn),
        ));
    }
    if !(d.min_peak_sigma.is_finite() && (3.0..=100.0).contains(&d.min_peak_sigma)) {
        return Err(e(
            "min_peak_sigma",
            format!(
                "{}: must be 3..=100 (below 3σ the background's own bumps pass for spots)",
                d.min_peak_sigma
            ),
        ));
    }
    if !(d.shot_noise_gain.is_finite() && (0.0..=100.0).contains(&d.shot_noise_gain)) {
        return Err(e(
            "shot_noise_gain",
            format!("{}: must be 0..=100 counts per count", d.shot_noise_gain),
        ));
    }
    let half_window = (d.window_px / 2) as f64;
    if !d.max_line_offset_px.is_finite()
        || d.max_line_offset_px <= 0.0
        || d.max_line_offset_px > half_window
    {
        return Err(e(
            "max_line_offset_px",
            format!(
                "{}: must be > 0 and at most half the window ({half_window})",
                d.max_line_offset_px
            ),
        ));
    }
    if !d.track_radius_px.is_finite() || d.track_radius_px < 2.0 {
        return Err(e(
            "track_radius_px",
            format!("{}: must be at least 2 pixels", d.track_radius_px),
        ));
    }
    if !(1..=16).contains(&d.max_candidates) {
        return Err(e(
            "max_candidates",
            format!("{}: must be 1..=16", d.max_candidates),
        ));
    }
    Ok(())
}

fn check_solve(s: &SolveSettings, ck: &Checker<'_>) -> Result<(), RigError> {
    let e = |key: &str, m: String| ck.err(None, format!("solve.{key}"), m);
    if !s.outlier_sigma.is_finite() || s.outlier_sigma < 1.0 {
        return Err(e(
            "outlier_sigma",
            format!("{}: must be at least 1", s.outlier_sigma),
        ));
    }
    if !(s.max_incidence_deg > 0.0 && s.max_incidence_deg < 90.0) {
        return Err(e(
            "max_incidence_deg",
            format!("{}: must be in (0, 90)", s.max_incidence_deg),
        ));
    }
    if !(s.min_ray_beam_angle_deg >= 0.0 && s.min_ray_beam_angle_deg < 10.0) {
        return Err(e(
            "min_ray_beam_angle_deg",
            format!("{}: must be in [0, 10)", s.min_ray_beam_angle_deg),
        ));
    }
    if !(s.min_centroid_sigma_px > 0.0 && s.min_centroid_sigma_px < 10.0) {
        return Err(e(
            "min_centroid_sigma_px",
            format!("{}: must be in (0, 10)", s.min_centroid_sigma_px),
        ));
    }
    Ok(())
}

/// The beams' crossings of z = 0 must not lie on one line: then every plane's spots would.
fn check_spread(beams: &[Beam], ck: &Checker<'_>) -> Result<(), RigError> {
    let n = beams.len() as f64;
    let (mx, my) = beams.iter().fold((0.0, 0.0), |(x, y), b| {
        (x + b.crossing_mm[0] / n, y + b.crossing_mm[1] / n)
    });
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for b in beams {
        let (dx, dy) = (b.crossing_mm[0] - mx, b.crossing_mm[1] - my);
        sxx += dx * dx / n;
        sxy += dx * dy / n;
        syy += dy * dy / n;
    }
    let tr = sxx + syy;
    let det = sxx * syy - sxy * sxy;
    let minor = (tr / 2.0 - ((tr * tr / 4.0 - det).max(0.0)).sqrt())
        .max(0.0)
        .sqrt();
    if minor < MIN_ORIGIN_SPREAD_MM / 2.0 {
        return Err(ck.err(
            None,
            "laser",
            format!(
                "the beam origins are collinear seen along the optical axis (RMS spread across \
                 their line {minor:.1} mm): every plane's spots would be collinear"
            ),
        ));
    }
    Ok(())
}

/// Two beams whose image lines come close could take each other's spots.
fn check_lines_apart(rig: &Rig, ck: &Checker<'_>) -> Result<(), RigError> {
    let min_gap = 2.0 * rig.detect.band_px as f64 + 2.0;
    let lines: Vec<Vec<(f64, f64)>> = rig
        .beams
        .iter()
        .map(|b| {
            rig.image_line(b, 2.0)
                .into_iter()
                .filter(|&(u, v, _)| rig.camera.contains(u, v))
                .map(|(u, v, _)| (u, v))
                .collect()
        })
        .collect();
    for (i, li) in lines.iter().enumerate() {
        if li.is_empty() {
            return Err(ck.laser(
                i,
                "",
                "the beam's image line lies outside the image over the whole range",
            ));
        }
        for (j, lj) in lines.iter().enumerate().skip(i + 1) {
            let gap = li
                .iter()
                .flat_map(|a| lj.iter().map(move |b| (a.0 - b.0).hypot(a.1 - b.1)))
                .fold(f64::INFINITY, f64::min);
            if gap < min_gap {
                return Err(ck.laser(
                    j,
                    "origin_mm",
                    format!(
                        "its image line comes within {gap:.1} px of laser[{i}]'s (at least \
                         {min_gap} px with band_px = {}): their spots could be confused",
                        rig.detect.band_px
                    ),
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const RIG: &str = include_str!("../../../config/rigs/example-5beam.toml");

    #[test]
    fn the_noise_keys_are_read_and_checked() {
        let rig = Rig::parse(RIG, "rig.toml").unwrap();
        assert_eq!(rig.detect.min_peak_sigma, 5.0);
        assert!(rig.solve.across_line_noise);
        let off = RIG.replace("across_line_noise = true", "across_line_noise = false");
        assert!(
            !Rig::parse(&off, "rig.toml")
                .unwrap()
                .solve
                .across_line_noise
        );
        for bad in ["2.5", "101.0", "nan"] {
            let text = RIG.replace("min_peak_sigma = 5.0", &format!("min_peak_sigma = {bad}"));
            let err = Rig::parse(&text, "rig.toml").unwrap_err();
            assert_eq!(err.key(), Some("detect.min_peak_sigma"), "{bad}: {err}");
            assert!(err.to_string().contains("must be 3..=100"), "{err}");
        }
        let text = RIG.replace("across_line_noise = true", "across_line_noise = 1");
        let err = Rig::parse(&text, "rig.toml").unwrap_err().to_string();
        assert!(err.contains("across_line_noise"), "{err}");
    }
}
