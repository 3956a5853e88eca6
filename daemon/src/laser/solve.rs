//! From spots to a plane: triangulates each spot against its calibrated beam, fits the plane
//! seen by the camera weighted by each spot's depth variance, drops outliers, propagates the
//! uncertainty to distance and attitude, and refuses every degenerate geometry with a named,
//! stable reason code. Pure: no I/O.
//!
//! Triangulation takes the point ON THE BEAM whose image is closest to the observed pixel, not
//! the mid-point between pixel ray and beam. The beam is calibrated once and then fixed, while
//! the centroid is noisy: the spot physically lies on the beam, and the pixel only says where
//! along it. The mid-point would put half of the centroid noise across the line (and any
//! calibration residual) into the 3-D point; the beam point keeps the one coordinate the pixel
//! measures. In normalized image coordinates a beam's spot moves on the straight line
//! `vanishing + crossing·q` with `q = 1/z`, so the best `q` is a closed-form projection, its
//! variance is `σ_m²/|crossing|²`, and `σ_z = z²·σ_q`, which is `z²σ_u/(f·b)` with the baseline
//! `b = |crossing|`.
//!
//! The plane is written `ñ·X = 1` (`ñ = n/p`), linear in the spot points. A spot's error is
//! along its beam only, so its residual `ñ·X − 1` has variance `(σ_z·ñ·(d/d_z))²`; iterating
//! these weights gives the Gauss–Markov estimate, and the inverse normal matrix is the
//! covariance of `ñ`, pushed through the Jacobians of distance and angles.
//!
//! The detector's σ of a spot's centre knows the noise it can see in the window's border, not
//! what lies under the spot: laser speckle (multiplicative grain on the spot itself), texture,
//! a slightly wrong lens model. Each frame measures that for itself: a spot lies on its beam's
//! line, so its offset ACROSS the line is a sample of the same centroid noise as its error
//! along it (speckle and texture are isotropic), and cannot be moved by a wrong depth. The
//! solver finds the noise floor τ (pixels, ≥ 0) at which those offsets are as large as the
//! spots' σ says, `Σ a_i²/(σ_i² + τ²) = n`, and fits, gates and reports with `√(σ_i² + τ²)`
//! (`[solve] across_line_noise`). A spot is an outlier when its deletion residual is beyond
//! `outlier_sigma` of what the others predict, τ taken from the others' offsets alone: a bad
//! spot (another surface, a reflection, clutter on the line) cannot widen its own gate.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use serde::{Deserialize, Serialize};

use super::rig::Rig;

/// Scale of the points in the fit (mm per unit): keeps the normal equations well conditioned.
const FIT_SCALE_MM: f64 = 1000.0;
/// Spots whose smallest spread across their best line is below this fraction of their spread
/// along it are collinear.
const MIN_SPREAD_RATIO: f64 = 0.05;

/// A spot as the detector reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpotObservation {
    /// The beam's id.
    pub laser: u32,
    /// Centre, distorted pixel coordinates (pixel centres at integers).
    pub u: f64,
    /// Centre, distorted pixel coordinates.
    pub v: f64,
    /// 1σ of the centre along the beam's image line, pixels (0 when unknown: the rig's floor).
    pub sigma_px: f64,
}

/// A triangulated spot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spot {
    /// The beam's id.
    pub laser: u32,
    /// Centre, distorted pixels.
    pub u: f64,
    /// Centre, distorted pixels.
    pub v: f64,
    /// 1σ of the centre along the line, pixels, as used in the fit.
    pub sigma_px: f64,
    /// The spot on its beam, camera frame, mm.
    pub point_mm: [f64; 3],
    /// 1σ of the spot's depth, mm.
    pub sigma_depth_mm: f64,
    /// Signed distance from the fitted plane (n·X − p), mm; 0 when there is no plane.
    pub residual_mm: f64,
    /// Whether the fit used it (false: dropped as an outlier, or not reached).
    pub inlier: bool,
}

/// Why no plane was reported. Codes are stable (they travel on the bus); 0 means "no refusal".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u16)]
pub enum RefusalReason {
    /// Fewer than 3 usable spots.
    TooFewSpots = 1,
    /// The spots lie on one line: the plane turns freely about it.
    CollinearSpots = 2,
    /// A spot's pixel ray is nearly parallel to its beam: its depth is ill-posed.
    RayParallelToBeam = 3,
    /// A spot triangulates at or behind the camera.
    PlaneBehindCamera = 4,
    /// The plane is seen at more than the allowed incidence (or the optical axis misses it).
    GrazingIncidence = 5,
    /// A spot lies outside the configured depth range.
    SpotOutOfRange = 6,
    /// The frame's size is not the rig camera's (or its bytes do not fill it).
    FrameSizeMismatch = 7,
    /// A spot names no beam of the rig, repeats a beam, or is not a valid pixel.
    InvalidSpot = 8,
}

impl RefusalReason {
    /// Every reason, in code order.
    pub const ALL: [RefusalReason; 8] = [
        RefusalReason::TooFewSpots,
        RefusalReason::CollinearSpots,
        RefusalReason::RayParallelToBeam,
        RefusalReason::PlaneBehindCamera,
        RefusalReason::GrazingIncidence,
        RefusalReason::SpotOutOfRange,
        RefusalReason::FrameSizeMismatch,
        RefusalReason::InvalidSpot,
    ];

    /// The stable code.
    pub fn code(self) -> u16 {
        self as u16
    }

    /// The reason with this code.
    pub fn from_code(code: u16) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.code() == code)
    }

    /// Stable snake_case name (logs, JSON).
    pub fn as_str(self) -> &'static str {
        match self {
            RefusalReason::TooFewSpots => "too_few_spots",
            RefusalReason::CollinearSpots => "collinear_spots",
            RefusalReason::RayParallelToBeam => "ray_parallel_to_beam",
            RefusalReason::PlaneBehindCamera => "plane_behind_camera",
            RefusalReason::GrazingIncidence => "grazing_incidence",
            RefusalReason::SpotOutOfRange => "spot_out_of_range",
            RefusalReason::FrameSizeMismatch => "frame_size_mismatch",
            RefusalReason::InvalidSpot => "invalid_spot",
        }
    }
}

impl std::fmt::Display for RefusalReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A refused frame: why, which beam's spot caused it (where one did), and the spots found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Refusal {
    /// Why.
    pub reason: RefusalReason,
    /// The beam whose spot caused it, where one did.
    pub laser: Option<u32>,
    /// The spots found (triangulated where that was possible; `inlier` false for all).
    pub spots: Vec<Spot>,
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.laser {
            Some(l) => write!(f, "{} (laser {l})", self.reason),
            None => write!(f, "{}", self.reason),
        }
    }
}

impl std::error::Error for Refusal {}

/// The plane the camera sees.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlaneSolution {
    /// Where the optical axis meets the plane (its z), mm.
    pub distance_mm: f64,
    /// Perpendicular distance from the projection centre to the plane (n·X), mm.
    pub perpendicular_mm: f64,
    /// Unit normal, camera frame, `n_z > 0`.
    pub normal: [f64; 3],
    /// Attitude: `n = Rx(θx)·Ry(θy)·(0,0,1)`, `θx = atan2(−n_y, n_z)`, degrees.
    pub theta_x_deg: f64,
    /// `θy = asin(n_x)`, degrees.
    pub theta_y_deg: f64,
    /// 1σ of `distance_mm`, propagated from the spots' centroid noise.
    pub sigma_distance_mm: f64,
    /// 1σ of `theta_x_deg`.
    pub sigma_theta_x_deg: f64,
    /// 1σ of `theta_y_deg`.
    pub sigma_theta_y_deg: f64,
    /// Every spot found, inliers and dropped outliers.
    pub spots: Vec<Spot>,
}

/// Per-spot quantities of the fit.
struct Triangulated {
    spot: Spot,
    /// Point / FIT_SCALE_MM.
    point: Vector3<f64>,
    /// The beam's direction scaled to unit z: `(vanishing, 1)`.
    along: Vector3<f64>,
    /// 1σ of depth / FIT_SCALE_MM, as fitted (the frame's noise floor included).
    sigma_z: f64,
    /// 1σ of depth per pixel of centre error along the line / FIT_SCALE_MM.
    depth_per_px: f64,
    /// The detector's 1σ of the centre, pixels (the rig's floor applied).
    sigma_px: f64,
    /// Signed offset of the centre across the beam's image line, pixels.
    across_px: f64,
}

/// Result of one weighted fit.
struct Fit {
    /// ñ·FIT_SCALE_MM.
    n_tilde: Vector3<f64>,
    /// Its covariance.
    cov: Matrix3<f64>,
}

/// Solves for the plane from detected spots (any order, at most one per beam).
pub fn solve(rig: &Rig, observations: &[SpotObservation]) -> Result<PlaneSolution, Refusal> {
    let mut tri: Vec<Triangulated> = Vec::with_capacity(observations.len());
    let mut first_problem: Option<(RefusalReason, u32)> = None;
    let note = |r: RefusalReason, laser: u32, first: &mut Option<(RefusalReason, u32)>| {
        if first.is_none() {
            *first = Some((r, laser));
        }
    };
    for (i, obs) in observations.iter().enumerate() {
        let duplicate = observations[..i].iter().any(|o| o.laser == obs.laser);
        match triangulate(rig, obs) {
            Ok(t) if !duplicate => {
                let z = t.spot.point_mm[2];
                if z < rig.detect.near_mm || z > rig.detect.far_mm {
                    note(RefusalReason::SpotOutOfRange, obs.laser, &mut first_problem);
                }
                tri.push(t);
            }
            Ok(_) => note(RefusalReason::InvalidSpot, obs.laser, &mut first_problem),
            Err(r) => note(r, obs.laser, &mut first_problem),
        }
    }
    let refuse = |reason, laser, tri: &[Triangulated]| Refusal {
        reason,
        laser,
        spots: tri.iter().map(|t| t.spot).collect(),
    };
    if let Some((reason, laser)) = first_problem {
        return Err(refuse(reason, Some(laser), &tri));
    }
    if tri.len() < 3 {
        return Err(refuse(RefusalReason::TooFewSpots, None, &tri));
    }
    let mut active: Vec<bool> = vec![true; tri.len()];
    let floor = rig.solve.across_line_noise;
    let Some(mut fit) = fit_with_floor(&mut tri, &active, None, floor, Floor::Gate) else {
        return Err(refuse(RefusalReason::CollinearSpots, None, &tri));
    };
    // With redundancy, take the spot whose deletion residual is worst (every spot with the
    // same noise floor, from all the offsets across the lines, so that the scores compare),
    // and drop it while it is an outlier against the plane and the noise floor of the others.
    while active.iter().filter(|&&a| a).count() >= 4 {
        let tau = if floor {
            let n = active.iter().filter(|&&a| a).count();
            noise_floor_px(&across_terms(&tri, &active), n, Floor::Gate)
        } else {
            0.0
        };
        set_noise_floor(&mut tri, tau);
        let mut worst: Option<(usize, f64)> = None;
        for i in 0..tri.len() {
            if !active[i] {
                continue;
            }
            active[i] = false;
            if let Some(f) = fit_plane(&tri, &active, Some(&fit.n_tilde)) {
                let score = deletion_score(&tri[i], &f);
                if worst.is_none_or(|(_, s)| score > s) {
                    worst = Some((i, score));
                }
            }
            active[i] = true;
        }
        let Some((i, _)) = worst else {
            break;
        };
        active[i] = false;
        let outlier = fit_with_floor(&mut tri, &active, Some(&fit.n_tilde), floor, Floor::Gate)
            .is_some_and(|f| deletion_score(&tri[i], &f) > rig.solve.outlier_sigma);
        active[i] = !outlier;
        let Some(f) = fit_with_floor(&mut tri, &active, Some(&fit.n_tilde), floor, Floor::Gate)
        else {
            return Err(refuse(RefusalReason::CollinearSpots, None, &tri));
        };
        fit = f;
        if !outlier {
            break;
        }
    }
    let Some(fit) = fit_with_floor(&mut tri, &active, Some(&fit.n_tilde), floor, Floor::Report)
    else {
        return Err(refuse(RefusalReason::CollinearSpots, None, &tri));
    };

    let nt = fit.n_tilde / FIT_SCALE_MM; // ñ in 1/mm
    let cov = fit.cov / (FIT_SCALE_MM * FIT_SCALE_MM);
    let len = nt.norm();
    if !(len.is_finite() && len > 0.0) {
        return Err(refuse(RefusalReason::CollinearSpots, None, &tri));
    }
    let n = nt / len;
    let incidence = n.z.clamp(-1.0, 1.0).acos().to_degrees();
    if n.z <= 0.0 || incidence > rig.solve.max_incidence_deg {
        return Err(refuse(RefusalReason::GrazingIncidence, None, &tri));
    }
    let perpendicular = 1.0 / len;
    let distance = 1.0 / nt.z;

    // Jacobians: distance = 1/ñz; n = ñ/|ñ|; θy = asin(nx); θx = atan2(−ny, nz).
    let j_dist = Vector3::new(0.0, 0.0, -1.0 / (nt.z * nt.z));
    let j_n = (Matrix3::identity() - n * n.transpose()) / len;
    let j_ty_n = Vector3::new(1.0 / (1.0 - n.x * n.x).max(1e-12).sqrt(), 0.0, 0.0);
    let yz = (n.y * n.y + n.z * n.z).max(1e-12);
    let j_tx_n = Vector3::new(0.0, -n.z / yz, n.y / yz);
    let j_ty = j_n.transpose() * j_ty_n;
    let j_tx = j_n.transpose() * j_tx_n;
    let var = |j: &Vector3<f64>| (j.transpose() * cov * j)[(0, 0)].max(0.0).sqrt();

    let spots = tri
        .iter()
        .zip(&active)
        .map(|(t, &a)| {
            let p = Vector3::from(t.spot.point_mm);
            Spot {
                residual_mm: n.dot(&p) - perpendicular,
                inlier: a,
                ..t.spot
            }
        })
        .collect();
    Ok(PlaneSolution {
        distance_mm: distance,
        perpendicular_mm: perpendicular,
        normal: [n.x, n.y, n.z],
        theta_x_deg: (-n.y).atan2(n.z).to_degrees(),
        theta_y_deg: n.x.clamp(-1.0, 1.0).asin().to_degrees(),
        sigma_distance_mm: var(&j_dist),
        sigma_theta_x_deg: var(&j_tx).to_degrees(),
        sigma_theta_y_deg: var(&j_ty).to_degrees(),
        spots,
    })
}

/// The spot's point on its beam and the 1σ of its depth.
fn triangulate(rig: &Rig, obs: &SpotObservation) -> Result<Triangulated, RefusalReason> {
    let beam = rig.beam(obs.laser).ok_or(RefusalReason::InvalidSpot)?;
    if !(obs.u.is_finite() && obs.v.is_finite() && obs.sigma_px.is_finite()) {
        return Err(RefusalReason::InvalidSpot);
    }
    let (x, y) = rig
        .camera
        .pixel_to_normalized(obs.u, obs.v)
        .ok_or(RefusalReason::InvalidSpot)?;
    let d = Vector3::from(beam.direction);
    let ray = Vector3::new(x, y, 1.0);
    let sin_angle = ray.cross(&d).norm() / ray.norm();
    if sin_angle < rig.solve.min_ray_beam_angle_deg.to_radians().sin() {
        return Err(RefusalReason::RayParallelToBeam);
    }
    let [ax, ay] = beam.vanishing();
    let [cx, cy] = beam.crossing_mm();
    let c2 = cx * cx + cy * cy;
    let q = (cx * (x - ax) + cy * (y - ay)) / c2;
    if q <= 0.0 {
        return Err(RefusalReason::PlaneBehindCamera);
    }
    let z = 1.0 / q;
    // Centroid noise along the line, taken to the normalized plane through the inverse of the
    // local pixel Jacobian: var(ĉ·m) = σ²·|J⁻ᵀ ĉ|².
    let sigma_px = obs.sigma_px.max(rig.solve.min_centroid_sigma_px);
    let j = rig.camera.pixel_jacobian(x, y);
    let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
    if !(det.is_finite() && det.abs() > 1e-12) {
        return Err(RefusalReason::InvalidSpot);
    }
    let (chx, chy) = (cx / c2.sqrt(), cy / c2.sqrt());
    // J⁻ᵀ ĉ with J⁻¹ = [[j11, −j01], [−j10, j00]]/det.
    let gx = (j[1][1] * chx - j[1][0] * chy) / det;
    let gy = (-j[0][1] * chx + j[0][0] * chy) / det;
    let sigma_q = sigma_px * gx.hypot(gy) / c2.sqrt();
    let sigma_z = z * z * sigma_q;
    let point = beam.point_at_depth(z);
    let [vx, vy] = beam.vanishing();
    // Offset across the line, in pixels: the normalized offset from the line's nearest point
    // taken through the pixel Jacobian, its component normal to the line's image.
    let (ex, ey) = (x - ax - q * cx, y - ay - q * cy);
    let (dpx, dpy) = (j[0][0] * ex + j[0][1] * ey, j[1][0] * ex + j[1][1] * ey);
    let (tx, ty) = (j[0][0] * chx + j[0][1] * chy, j[1][0] * chx + j[1][1] * chy);
    let across_px = (tx * dpy - ty * dpx) / tx.hypot(ty).max(1e-300);
    Ok(Triangulated {
        spot: Spot {
            laser: obs.laser,
            u: obs.u,
            v: obs.v,
            sigma_px,
            point_mm: point,
            sigma_depth_mm: sigma_z,
            residual_mm: 0.0,
            inlier: false,
        },
        point: Vector3::from(point) / FIT_SCALE_MM,
        along: Vector3::new(vx, vy, 1.0),
        sigma_z: sigma_z / FIT_SCALE_MM,
        depth_per_px: sigma_z / sigma_px / FIT_SCALE_MM,
        sigma_px,
        across_px,
    })
}

/// What a noise floor is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Floor {
    /// Testing spots against each other: τ² as the samples' mean says (a τ made larger on
    /// purpose would hide outliers).
    Gate,
    /// The fit and σ reported: τ² with the margin that its scatter needs.
    Report,
}

/// How far spot `t` lies off the plane `f` fitted without it, in σ of that prediction.
fn deletion_score(t: &Triangulated, f: &Fit) -> f64 {
    let r = t.point.dot(&f.n_tilde) - 1.0;
    let var = (t.sigma_z * f.n_tilde.dot(&t.along)).powi(2)
        + (t.point.transpose() * f.cov * t.point)[(0, 0)];
    r.abs() / var.sqrt()
}

/// Fits the `used` spots with the frame's noise floor (when `floor`): first from their offsets
/// across the lines alone, then from those and the fit's own residuals together (more samples
/// of the same noise). Leaves every spot's σ at that floor.
fn fit_with_floor(
    tri: &mut [Triangulated],
    used: &[bool],
    start: Option<&Vector3<f64>>,
    floor: bool,
    purpose: Floor,
) -> Option<Fit> {
    let n = used.iter().filter(|&&u| u).count();
    let tau = if floor {
        noise_floor_px(&across_terms(tri, used), n, purpose)
    } else {
        0.0
    };
    set_noise_floor(tri, tau);
    let mut fit = fit_plane(tri, used, start)?;
    if floor && n > 3 {
        for _ in 0..2 {
            let mut terms = across_terms(tri, used);
            terms.extend(residual_terms(tri, used, &fit));
            set_noise_floor(tri, noise_floor_px(&terms, 2 * n - 3, purpose));
            fit = fit_plane(tri, used, Some(&fit.n_tilde))?;
        }
    }
    Some(fit)
}

/// Each used spot's squared offset across its line and the detector's variance of it, px².
fn across_terms(tri: &[Triangulated], used: &[bool]) -> Vec<(f64, f64)> {
    tri.iter()
        .zip(used)
        .filter(|(_, &u)| u)
        .map(|(t, _)| (t.across_px * t.across_px, t.sigma_px * t.sigma_px))
        .collect()
}

/// Each used spot's squared residual from the fit `f`, in pixels along its line and divided by
/// `1 − h` (h its leverage: the fit takes up part of its noise), and the detector's variance.
fn residual_terms(tri: &[Triangulated], used: &[bool], f: &Fit) -> Vec<(f64, f64)> {
    tri.iter()
        .zip(used)
        .filter(|(_, &u)| u)
        .map(|(t, _)| {
            let slope = t.depth_per_px * f.n_tilde.dot(&t.along).abs();
            let r_px = (t.point.dot(&f.n_tilde) - 1.0) / slope.max(1e-300);
            let w = 1.0 / (t.sigma_z * f.n_tilde.dot(&t.along)).powi(2).max(1e-30);
            let h = w * (t.point.transpose() * f.cov * t.point)[(0, 0)];
            (r_px * r_px / (1.0 - h).max(0.05), t.sigma_px * t.sigma_px)
        })
        .collect()
}

/// The frame's centroid noise floor τ, pixels, from `dof` samples `(a², σ²)` of the centroid
/// noise (offsets across the lines, fit residuals): the τ ≥ 0 at which `Σ a²/(σ² + τ²)` is
/// `dof` for the gate, `dof − 2` (at least 1) for the report; 0 when the samples are no larger
/// than that already. `dof − 2` for the report: τ² from few samples scatters, and `E[1/τ̂²] =
/// 1/τ²` takes that target (χ²: `E[ν/X] = ν/(ν − 2)`), which keeps the error over the reported
/// σ at 1 in RMS; the gate takes the plain mean, since a τ made larger hides outliers.
fn noise_floor_px(terms: &[(f64, f64)], dof: usize, purpose: Floor) -> f64 {
    let target = match purpose {
        Floor::Gate => dof as f64,
        Floor::Report => (dof as f64 - 2.0).max(1.0),
    };
    let excess = |tau2: f64| terms.iter().map(|&(a2, s2)| a2 / (s2 + tau2)).sum::<f64>() - target;
    if terms.is_empty() || excess(0.0) <= 0.0 {
        return 0.0;
    }
    // `excess` falls with τ²; at Σa²/target every term is at most a²/τ², so it is ≤ 0 there.
    let (mut lo, mut hi) = (0.0, terms.iter().map(|t| t.0).sum::<f64>() / target);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if excess(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (0.5 * (lo + hi)).sqrt()
}

/// Sets every spot's fitted depth σ and reported centre σ to include the noise floor `tau_px`.
fn set_noise_floor(tri: &mut [Triangulated], tau_px: f64) {
    for t in tri {
        let sigma = t.sigma_px.hypot(tau_px);
        t.sigma_z = t.depth_per_px * sigma;
        t.spot.sigma_px = sigma;
        t.spot.sigma_depth_mm = t.sigma_z * FIT_SCALE_MM;
    }
}

/// Weighted least squares of `ñ·X = 1` over the active spots; `None` when they are collinear.
fn fit_plane(tri: &[Triangulated], active: &[bool], start: Option<&Vector3<f64>>) -> Option<Fit> {
    let used = || tri.iter().zip(active).filter(|(_, &a)| a).map(|(t, _)| t);
    let count = used().count();
    if count < 3 {
        return None;
    }
    // Collinearity: the scatter of the points across their best line.
    let mean = used().fold(Vector3::zeros(), |m, t| m + t.point) / count as f64;
    let scatter = used().fold(Matrix3::zeros(), |s, t| {
        let d = t.point - mean;
        s + d * d.transpose()
    });
    let mut eig = SymmetricEigen::new(scatter).eigenvalues;
    eig.as_mut_slice().sort_by(|a, b| b.total_cmp(a));
    if eig[0].is_nan() || eig[0] <= 0.0 || eig[1].max(0.0).sqrt() < MIN_SPREAD_RATIO * eig[0].sqrt()
    {
        return None;
    }
    let mut n_tilde = start.copied();
    let mut result = None;
    for _ in 0..3 {
        let mut normal = Matrix3::zeros();
        let mut rhs = Vector3::zeros();
        for t in used() {
            // Residual variance (σ_z·ñ·(d/d_z))², or (σ_z/z)² before ñ is known.
            let scale = match &n_tilde {
                Some(n) => n.dot(&t.along),
                None => 1.0 / t.point.z,
            };
            let w = 1.0 / (t.sigma_z * scale).powi(2).max(1e-30);
            normal += t.point * t.point.transpose() * w;
            rhs += t.point * w;
        }
        let cov = normal.try_inverse()?;
        let n = cov * rhs;
        if !n.iter().all(|v| v.is_finite()) {
            return None;
        }
        n_tilde = Some(n);
        result = Some(Fit { n_tilde: n, cov });
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::laser::synth::{
        exact_spots, render, render_with_strays, PlanePose, Rng, SceneSettings, Stray, StrayKind,
    };
    use crate::laser::Detector;

    fn rig5() -> Rig {
        let mut rig = crate::laser::examples::rig5();
        rig.detect.shot_noise_gain = 0.05;
        rig
    }

    fn pose(distance_mm: f64, theta_x_deg: f64, theta_y_deg: f64) -> PlanePose {
        PlanePose {
            distance_mm,
            theta_x_deg,
            theta_y_deg,
        }
    }

    /// Moves each spot `offsets_px[k]` pixels across its beam's image line (not along it: the
    /// depth stays).
    fn shifted_across(rig: &Rig, spots: &mut [SpotObservation], offsets_px: &[f64]) {
        for (s, &d) in spots.iter_mut().zip(offsets_px) {
            let [cx, cy] = rig.beam(s.laser).unwrap().crossing_mm();
            let l = cx.hypot(cy);
            s.u -= d * cy / l;
            s.v += d * cx / l;
        }
    }

    #[test]
    fn the_noise_floor_is_what_the_offsets_across_the_lines_say() {
        let rig = rig5();
        let p = pose(3000.0, 10.0, -5.0);
        let mut spots = exact_spots(&rig, &p);
        for s in &mut spots {
            s.sigma_px = 0.05;
        }
        // On their lines: the detector's σ stands.
        let sol = solve(&rig, &spots).unwrap();
        assert!(sol.spots.iter().all(|s| (s.sigma_px - 0.05).abs() < 1e-9));
        // 0.5 px off their lines, alternately: σ becomes √(0.05² + τ²) with 5·0.25/(0.05² +
        // τ²) = 2·5 − 3 − 2 samples, i.e. 0.5 px; the plane does not move (the depths stay).
        shifted_across(&rig, &mut spots, &[0.5, -0.5, 0.5, -0.5, 0.5]);
        let sol = solve(&rig, &spots).unwrap();
        for s in &sol.spots {
            assert!((s.sigma_px - 0.5).abs() < 2e-3, "{s:?}");
            assert!(s.inlier);
        }
        assert!(
            (sol.distance_mm - 3000.0).abs() < 0.05,
            "{}",
            sol.distance_mm
        );
        let wide = sol.sigma_distance_mm;
        // Without the floor: the detector's σ, ten times smaller.
        let mut plain = rig.clone();
        plain.solve.across_line_noise = false;
        let sol = solve(&plain, &spots).unwrap();
        assert!(sol.spots.iter().all(|s| (s.sigma_px - 0.05).abs() < 1e-9));
        assert!(
            wide > 8.0 * sol.sigma_distance_mm,
            "{wide} {}",
            sol.sigma_distance_mm
        );
    }

    #[test]
    fn a_spot_off_its_line_does_not_widen_its_own_gate() {
        let rig = rig5();
        let p = pose(3000.0, 12.0, -7.0);
        let mut spots = exact_spots(&rig, &p);
        for s in &mut spots {
            s.sigma_px = 0.05;
        }
        // Spot 2: 1.5 px off its line and 2 px along it (tens of mm of depth at 3 m).
        shifted_across(&rig, &mut spots, &[0.0, 0.0, 1.5, 0.0, 0.0]);
        let [cx, cy] = rig.beam(spots[2].laser).unwrap().crossing_mm();
        let l = cx.hypot(cy);
        spots[2].u += 2.0 * cx / l;
        spots[2].v += 2.0 * cy / l;
        let sol = solve(&rig, &spots).unwrap();
        let flags: Vec<bool> = sol.spots.iter().map(|s| s.inlier).collect();
        assert_eq!(flags, [true, true, false, true, true]);
        assert!(
            (sol.distance_mm - 3000.0).abs() < 1e-6,
            "{}",
            sol.distance_mm
        );
        // The others lie on their lines: no floor.
        assert!(sol.spots.iter().all(|s| (s.sigma_px - 0.05).abs() < 1e-9));
    }

    fn speckled() -> SceneSettings {
        SceneSettings {
            speckle_contrast: 1.0,
            ..SceneSettings::default()
        }
    }

    /// Speckle moves every centre by tenths of a pixel, which the detector's σ does not see;
    /// gated with that σ, good spots are thrown away. With the frame's noise floor the good
    /// spots are kept (but for speckle's rare large excursion), and the reported σ covers the
    /// errors.
    #[test]
    fn a_speckled_frame_keeps_every_good_spot() {
        let rig = rig5();
        let mut plain = rig.clone();
        plain.solve.across_line_noise = false;
        let mut detector = Detector::new(&rig);
        let mut rng = Rng::new(31);
        let (mut frames, mut dropped, mut dropped_plain, mut pulls) = (0, 0, 0, Vec::new());
        for i in 0..16 {
            let p = pose(
                rng.range(1500.0, 5000.0),
                rng.range(-25.0, 25.0),
                rng.range(-25.0, 25.0),
            );
            let scene = render(&rig, &p, &speckled(), 700 + i);
            detector.reset_tracking();
            let found = detector
                .detect(&scene.image.as_frame(), None)
                .unwrap()
                .to_vec();
            assert_eq!(found.len(), 5, "{p:?}");
            let sol = solve(&rig, &found).unwrap();
            dropped += sol.spots.iter().filter(|s| !s.inlier).count();
            pulls.push((sol.distance_mm - p.distance_mm) / sol.sigma_distance_mm);
            let old = solve(&plain, &found).unwrap();
            dropped_plain += old.spots.iter().filter(|s| !s.inlier).count();
            frames += 1;
        }
        assert_eq!(frames, 16);
        assert!(dropped <= 1, "{dropped} of 80 good spots dropped");
        assert!(
            dropped_plain >= 5,
            "{dropped_plain} of 80 good spots dropped without the floor"
        );
        let rms = (pulls.iter().map(|x| x * x).sum::<f64>() / pulls.len() as f64).sqrt();
        assert!(
            (0.5..1.5).contains(&rms),
            "distance pull {rms:.2}: {pulls:?}"
        );
    }

    #[test]
    fn a_planted_bad_spot_is_dropped() {
        let rig = rig5();
        let mut detector = Detector::new(&rig);
        for (i, kind) in [
            StrayKind::OtherSurface,
            StrayKind::Reflection,
            StrayKind::Clutter,
        ]
        .into_iter()
        .enumerate()
        {
            for (j, &(d, factor)) in [(2000.0, 0.8), (4000.0, 1.25), (5500.0, 0.75)]
                .iter()
                .enumerate()
            {
                let p = pose(d, 15.0 - 10.0 * j as f64, -10.0 + 8.0 * i as f64);
                let laser = rig.beams[(i + j) % 5].id;
                let z = p.intersect(rig.beam(laser).unwrap()).unwrap()[2];
                let stray = Stray {
                    laser,
                    depth_mm: z * factor,
                    kind,
                };
                let seed = 900 + 10 * i as u64 + j as u64;
                let (scene, strays) = render_with_strays(&rig, &p, &speckled(), seed, &[stray]);
                let bad = strays[0];
                detector.reset_tracking();
                let found = detector
                    .detect(&scene.image.as_frame(), None)
                    .unwrap()
                    .to_vec();
                let taken = found
                    .iter()
                    .any(|s| s.laser == laser && (s.u - bad.u).hypot(s.v - bad.v) < 1.5);
                assert!(taken, "{kind:?} {p:?}: the detector took the plane's spot");
                let sol = solve(&rig, &found).unwrap();
                for s in &sol.spots {
                    assert_eq!(s.inlier, s.laser != laser, "{kind:?} {p:?}: {s:?}");
                }
                let err = (sol.distance_mm - d).abs();
                assert!(
                    err < 4.0 * sol.sigma_distance_mm,
                    "{kind:?} {p:?}: {err:.1} mm"
                );
            }
        }
    }
}
