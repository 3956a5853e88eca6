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
    /// 1σ of depth / FIT_SCALE_MM.
    sigma_z: f64,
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
    let mut fit = match fit_plane(&tri, &active, None) {
        Some(f) => f,
        None => return Err(refuse(RefusalReason::CollinearSpots, None, &tri)),
    };
    // With redundancy, drop the spot whose deletion residual is worst, while it is an outlier.
    while active.iter().filter(|&&a| a).count() >= 4 {
        let mut worst: Option<(usize, f64)> = None;
        for i in 0..tri.len() {
            if !active[i] {
                continue;
            }
            active[i] = false;
            if let Some(f) = fit_plane(&tri, &active, Some(&fit.n_tilde)) {
                let t = &tri[i];
                let r = t.point.dot(&f.n_tilde) - 1.0;
                let var = (t.sigma_z * f.n_tilde.dot(&t.along)).powi(2)
                    + (t.point.transpose() * f.cov * t.point)[(0, 0)];
                let score = r.abs() / var.sqrt();
                if worst.is_none_or(|(_, s)| score > s) {
                    worst = Some((i, score));
                }
            }
            active[i] = true;
        }
        match worst {
            Some((i, score)) if score > rig.solve.outlier_sigma => {
                active[i] = false;
                fit = match fit_plane(&tri, &active, None) {
                    Some(f) => f,
                    None => return Err(refuse(RefusalReason::CollinearSpots, None, &tri)),
                };
            }
            _ => break,
        }
    }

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
    })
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
