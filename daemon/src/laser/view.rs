//! The objective view: a camera without lasers (the observer) that sees the spots of another
//! camera's lasers (the subject) on the same surface is located relative to that camera.
//!
//! The subject's own frame gives every inlier spot as a 3-D point on its beam (the subject
//! view, [`super::solve()`]); the observer's frame gives where it sees bright spots
//! ([`super::sight`]). Which seen spot is which beam's is not known: [`locate`] matches them
//! and solves the perspective-n-point problem for the observer's pose in the subject's frame.
//!
//! - **Start.** The spots lie on the subject's plane, so the plane-to-image homography of any
//!   four matches (DLT, Hartley-normalized) gives a pose: its first two columns are two axes
//!   of the plane turned into the observer's frame, its third the plane's centre.
//! - **Matching.** From a prior pose (the last one found, or the two cameras' configured mounts)
//!   every spot is projected and taken by the nearest seen spot within `match_gate_px`. When
//!   that does not explain the spots, the pattern is shifted in the image: each seen spot
//!   within the prior's tolerance (`prior_deg`, `prior_mm`) of where the prior puts a beam's
//!   spot is taken for it in turn, and the others matched around their shifted places (a
//!   small error of the prior moves the whole pattern nearly without changing its shape). A
//!   pose turned more than twice the tolerance from the prior is not taken. Without a prior,
//!   every ordered choice of the brightest seen spots for four well-spread beams (the anchors)
//!   is tried, the rest matched to the pose it gives, and every beam's spot must be seen.
//! - **Refinement.** Gauss–Newton on the observer's centre and rotation, each spot weighted by
//!   the covariance of its reprojection: the observer's centroid noise plus the subject's depth
//!   uncertainty, which lies along the beam, projected into the observer's image. The inverse
//!   normal matrix is the pose's covariance.
//! - **The mirror pose.** A small pattern seen from afar has two poses that image it nearly
//!   alike, the plane tilted one way or the other about the line of sight. Both are refined;
//!   when both explain the spots, the one nearer the prior is taken if it is clearly nearer,
//!   else the frame is refused as ambiguous.
//! - **Refusals.** Fewer than 4 spots on either side, four spots of which three are on one line
//!   (or all on one line), no match whose residuals pass the χ² gate, a pose with the surface
//!   behind the observer, and two poses that explain the spots equally.
//!
//! Convention: the pose is `rotation` (observer frame to subject frame, `v_s = R·v_o`) and
//! `position_mm` (the observer's projection centre in the subject frame), so a point seen by
//! the observer at `p_o` is at `R·p_o + c` in the subject's frame. Its covariance is over
//! `(c_x, c_y, c_z, φ_x, φ_y, φ_z)`, mm and rad, `φ` a small rotation about the subject frame's
//! axes applied on the left (`R ← Exp(φ)·R`): the order and meaning of a ROS
//! `PoseWithCovariance`. Pure: no I/O.

use nalgebra::{Matrix2, Matrix3, Rotation3, SMatrix, SVector, SymmetricEigen, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::intrinsics::Intrinsics;
use super::rig::Rig;
use super::solve::PlaneSolution;

/// How far the truth may be from a prior pose by default: angle, degrees, and distance, mm.
pub const DEFAULT_PRIOR_DEG: f64 = 5.0;
/// See [`DEFAULT_PRIOR_DEG`].
pub const DEFAULT_PRIOR_MM: f64 = 200.0;
/// Fewest matched spots for a unique pose.
pub const MIN_VIEW_SPOTS: usize = 4;
/// Most seen spots the matching search considers (the brightest).
pub const MAX_SEARCH_SPOTS: usize = 7;
/// A layout is degenerate when no four spots have all their triangles at least this fraction
/// of the square of the layout's spread.
const MIN_TRIANGLE_RATIO: f64 = 0.02;
/// A matched spot farther than this many σ from where the pose puts it is a wrong match.
const OUTLIER_SIGMA: f64 = 4.0;
/// Levenberg–Marquardt iterations at most.
const MAX_ITERATIONS: usize = 30;
/// Two poses are one answer when they differ by less than this Mahalanobis distance in the
/// better one's covariance: both lie in one basin of the residuals, within the noise.
const SAME_POSE_SIGMA: f64 = 4.0;

/// A spot as the observer sees it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SeenSpot {
    /// Centre, distorted pixels.
    pub u: f64,
    /// Centre, distorted pixels.
    pub v: f64,
    /// 1σ of the centre in each direction, pixels.
    pub sigma_px: f64,
    /// Peak over the local background, counts.
    pub peak: f64,
}

/// The observer's pose in the subject's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Observer frame to subject frame.
    pub rotation: Matrix3<f64>,
    /// The observer's projection centre, subject frame, mm.
    pub position_mm: Vector3<f64>,
}

impl Pose {
    /// A point of the subject's frame in the observer's.
    pub fn to_observer(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation.transpose() * (p - self.position_mm)
    }

    /// Angle of the rotation between two poses, rad.
    pub fn angle_to(&self, other: &Pose) -> f64 {
        rotation_vector(&(self.rotation.transpose() * other.rotation)).norm()
    }

    /// Distance between the two centres, mm.
    pub fn distance_to(&self, other: &Pose) -> f64 {
        (self.position_mm - other.position_mm).norm()
    }

    /// The rotation as a unit quaternion `[x, y, z, w]`, `w ≥ 0`.
    pub fn quaternion_xyzw(&self) -> [f64; 4] {
        let q = nalgebra::UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
            self.rotation,
        ));
        let q = if q.w < 0.0 {
            -q.into_inner()
        } else {
            q.into_inner()
        };
        [q.i, q.j, q.k, q.w]
    }
}

/// What [`locate`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewSolution {
    /// The pose.
    pub pose: Pose,
    /// Its covariance over `(c, φ)`, mm and rad (see the module's convention).
    pub covariance: SMatrix<f64, 6, 6>,
    /// Per matched beam: its id and the index of the seen spot it was matched to.
    pub matches: Vec<(u32, usize)>,
    /// RMS reprojection residual, pixels.
    pub rms_px: f64,
    /// The centroid noise the seen spots' own σ missed, measured on this frame's residuals
    /// (speckle, texture under the spots), pixels: added to every spot's σ in the fit and in
    /// `covariance`.
    pub noise_px: f64,
    /// χ² of the residuals with the detector's σ alone (`2·matches − 6` degrees of freedom).
    pub chi2: f64,
}

impl ViewSolution {
    /// Whether `other` is this answer within its uncertainty.
    fn same_as(&self, other: &Pose) -> bool {
        let d = other.position_mm - self.pose.position_mm;
        let phi = rotation_vector(&(other.rotation * self.pose.rotation.transpose()));
        let e = SVector::<f64, 6>::new(d.x, d.y, d.z, phi.x, phi.y, phi.z);
        match self.covariance.try_inverse() {
            Some(info) => (e.transpose() * info * e)[(0, 0)] < SAME_POSE_SIGMA * SAME_POSE_SIGMA,
            None => false,
        }
    }
}

/// Why no pose was found. Codes are stable (they travel on the bus); 0 means "no refusal".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u16)]
pub enum ViewRefusal {
    /// The subject's frame gave fewer than 4 inlier spots, or the observer saw fewer than 4.
    TooFewSpots = 1,
    /// The subject's spots have no four of which no three lie on one line.
    DegenerateLayout = 2,
    /// No matching of seen spots to beams explains them within the gate.
    NoMatch = 3,
    /// Two different poses explain the seen spots equally well.
    Ambiguous = 4,
    /// The subject's frame was refused (no plane, so no 3-D spots).
    SubjectRefused = 5,
    /// No frame of the subject's was taken close enough in time to the observer's.
    NoSubjectFrame = 6,
    /// The observer's frame is not its rig camera's size.
    FrameSizeMismatch = 7,
}

impl ViewRefusal {
    /// Every reason, in code order.
    pub const ALL: [ViewRefusal; 7] = [
        ViewRefusal::TooFewSpots,
        ViewRefusal::DegenerateLayout,
        ViewRefusal::NoMatch,
        ViewRefusal::Ambiguous,
        ViewRefusal::SubjectRefused,
        ViewRefusal::NoSubjectFrame,
        ViewRefusal::FrameSizeMismatch,
    ];

    /// The stable code.
    pub fn code(self) -> u16 {
        self as u16
    }

    /// Stable snake_case name (logs, JSON).
    pub fn as_str(self) -> &'static str {
        match self {
            ViewRefusal::TooFewSpots => "too_few_spots",
            ViewRefusal::DegenerateLayout => "degenerate_layout",
            ViewRefusal::NoMatch => "no_match",
            ViewRefusal::Ambiguous => "ambiguous",
            ViewRefusal::SubjectRefused => "subject_refused",
            ViewRefusal::NoSubjectFrame => "no_subject_frame",
            ViewRefusal::FrameSizeMismatch => "frame_size_mismatch",
        }
    }
}

impl std::fmt::Display for ViewRefusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::error::Error for ViewRefusal {}

/// How [`locate`] matches and gates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewSettings {
    /// A projected spot takes the nearest seen spot within this distance, pixels.
    pub match_gate_px: f64,
    /// Largest distance of a matched spot from where the pose puts it, pixels.
    pub max_residual_px: f64,
    /// Floor of a seen spot's centre 1σ, pixels.
    pub min_sigma_px: f64,
    /// How far the truth may be from the prior pose: angle, degrees...
    pub prior_deg: f64,
    /// ... and distance, mm.
    pub prior_mm: f64,
}

impl ViewSettings {
    /// The observer rig's settings.
    pub fn from_rig(observer: &Rig) -> Self {
        Self {
            match_gate_px: observer.detect.track_radius_px.max(4.0),
            max_residual_px: observer.detect.max_line_offset_px,
            min_sigma_px: observer.solve.min_centroid_sigma_px,
            prior_deg: DEFAULT_PRIOR_DEG,
            prior_mm: DEFAULT_PRIOR_MM,
        }
    }
}

/// One subject spot, ready for the fit.
#[derive(Debug, Clone, Copy)]
struct Point {
    laser: u32,
    /// Subject frame, mm.
    at: Vector3<f64>,
    /// Its covariance: along the beam only.
    cov: Matrix3<f64>,
}

/// One seen spot, in the observer's normalized coordinates.
#[derive(Debug, Clone, Copy)]
struct Seen {
    x: Vector2<f64>,
    /// Covariance of `x` from the detector's σ.
    cov: Matrix2<f64>,
    /// Covariance of `x` per px² of isotropic centroid noise.
    unit_cov: Matrix2<f64>,
    /// Pixels.
    u: f64,
    v: f64,
    /// Its index in the frame's seen spots.
    index: usize,
    peak: f64,
}

/// Locates the observer from the subject's `plane` (of the subject's `rig`) and the spots it
/// `seen` through its `camera`; `prior` is where it is expected (the last pose, or the mounts').
pub fn locate(
    rig: &Rig,
    plane: &PlaneSolution,
    camera: &Intrinsics,
    seen: &[SeenSpot],
    prior: Option<&Pose>,
    settings: &ViewSettings,
) -> Result<ViewSolution, ViewRefusal> {
    let points: Vec<Point> = plane
        .spots
        .iter()
        .filter(|s| s.inlier)
        .filter_map(|s| {
            let beam = rig.beam(s.laser)?;
            let d = Vector3::from(beam.direction);
            // The depth's 1σ along z is the beam's along its direction over d_z.
            let along = s.sigma_depth_mm / d.z;
            Some(Point {
                laser: s.laser,
                at: Vector3::from(s.point_mm),
                cov: d * d.transpose() * (along * along),
            })
        })
        .collect();
    if points.len() < MIN_VIEW_SPOTS || seen.len() < MIN_VIEW_SPOTS {
        return Err(ViewRefusal::TooFewSpots);
    }
    let plane_frame = PlaneFrame::new(&points, Vector3::from(plane.normal));
    let Some(anchors) = plane_frame.anchors() else {
        return Err(ViewRefusal::DegenerateLayout);
    };
    // The brightest first: the search tries those (a laser spot outshines most else).
    let mut seen: Vec<Seen> = seen
        .iter()
        .enumerate()
        .filter_map(|(index, s)| normalized(camera, s, index, settings.min_sigma_px))
        .collect();
    seen.sort_by(|a, b| b.peak.total_cmp(&a.peak));
    if seen.len() < MIN_VIEW_SPOTS {
        return Err(ViewRefusal::TooFewSpots);
    }
    let problem = Problem {
        points: &points,
        seen: &seen,
        camera,
        gate_px: settings.match_gate_px,
        max_residual_px: settings.max_residual_px,
    };
    let mut found: Vec<ViewSolution> = Vec::new();
    if let Some(prior) = prior {
        if let Some(matches) = problem.match_all(prior) {
            problem.refine_both(prior, &matches, &mut found);
        }
    }
    if found.is_empty() {
        match prior {
            Some(prior) => problem.search_near(prior, settings, &mut found),
            None => problem.search(&plane_frame, anchors, &mut found),
        }
    }
    if let Some(prior) = prior {
        // A pose turned beyond twice the prior's tolerance is not the one the prior means (a
        // regular pattern of beams images alike turned by its symmetry, and tilted the other
        // way). Not its distance: far away, the pose's own uncertainty along the pattern's
        // surface is larger than any tolerance.
        found.retain(|s| s.pose.angle_to(prior) <= 2.0 * settings.prior_deg.to_radians());
    }
    problem.choose(found, prior)
}

impl Problem<'_> {
    /// Of the poses that explain the spots, the one to report: of those that match the most
    /// spots, the best fit, and any other that fits as well at its noise level; the prior
    /// decides between two, or the frame is ambiguous.
    fn choose(
        &self,
        mut found: Vec<ViewSolution>,
        prior: Option<&Pose>,
    ) -> Result<ViewSolution, ViewRefusal> {
        let most = found.iter().map(|s| s.matches.len()).max().unwrap_or(0);
        found.retain(|s| s.matches.len() == most);
        found.sort_by(|a, b| a.rms_px.total_cmp(&b.rms_px));
        if let Some(best) = found.first() {
            let tau = best.noise_px;
            let gate = chi2_gate(2 * most - 6);
            let best_pose = best.pose;
            found.retain(|s| {
                s.pose == best_pose
                    || self
                        .chi2_of(&s.pose, &self.indices(&s.matches), tau)
                        .is_some_and(|c| c <= gate)
            });
        }
        let mut distinct: Vec<ViewSolution> = Vec::new();
        for s in found {
            let same = distinct.iter().any(|d| d.same_as(&s.pose));
            if !same {
                distinct.push(s);
            }
        }
        match distinct.len() {
            0 => Err(ViewRefusal::NoMatch),
            1 => Ok(distinct.swap_remove(0)),
            _ => {
                let Some(prior) = prior else {
                    return Err(ViewRefusal::Ambiguous);
                };
                let far = |s: &ViewSolution| s.pose.angle_to(prior);
                distinct.sort_by(|a, b| far(a).total_cmp(&far(b)));
                // Clearly nearer: at most half as far in angle as the next.
                if far(&distinct[0]) * 2.0 <= far(&distinct[1]) {
                    Ok(distinct.swap_remove(0))
                } else {
                    Err(ViewRefusal::Ambiguous)
                }
            }
        }
    }

    /// A solution's matches as (point, seen) indices.
    fn indices(&self, matches: &[(u32, usize)]) -> Vec<(usize, usize)> {
        matches
            .iter()
            .filter_map(|&(laser, index)| {
                let i = self.points.iter().position(|p| p.laser == laser)?;
                let j = self.seen.iter().position(|s| s.index == index)?;
                Some((i, j))
            })
            .collect()
    }

    /// χ² of `matches` at `pose` with `tau_px` of centroid noise added.
    fn chi2_of(&self, pose: &Pose, matches: &[(usize, usize)], tau_px: f64) -> Option<f64> {
        self.normal_equations(pose, matches, tau_px)
            .map(|(_, _, c)| c)
    }
}

/// The seen spot in normalized coordinates with its covariance (`None` off the lens model).
fn normalized(camera: &Intrinsics, s: &SeenSpot, index: usize, floor_px: f64) -> Option<Seen> {
    let (x, y) = camera.pixel_to_normalized(s.u, s.v)?;
    let j = camera.pixel_jacobian(x, y);
    let j = Matrix2::new(j[0][0], j[0][1], j[1][0], j[1][1]);
    let ji = j.try_inverse()?;
    let sigma = s.sigma_px.max(floor_px);
    let unit_cov = ji * ji.transpose();
    Some(Seen {
        x: Vector2::new(x, y),
        cov: unit_cov * (sigma * sigma),
        unit_cov,
        u: s.u,
        v: s.v,
        index,
        peak: s.peak,
    })
}

/// The subject's plane with axes of its own: points as 2-D coordinates on it.
struct PlaneFrame {
    origin: Vector3<f64>,
    /// `[e1 e2 n]`, columns.
    axes: Matrix3<f64>,
    /// Each point's `(a, b)`.
    coords: Vec<Vector2<f64>>,
}

impl PlaneFrame {
    fn new(points: &[Point], normal: Vector3<f64>) -> Self {
        let n = normal.normalize();
        let centroid = points.iter().map(|p| p.at).sum::<Vector3<f64>>() / points.len() as f64;
        // Any direction in the plane: the axis least aligned with the normal, made orthogonal.
        let pick = if n.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let e1 = (pick - n * n.dot(&pick)).normalize();
        let e2 = n.cross(&e1);
        let coords = points
            .iter()
            .map(|p| {
                let d = p.at - centroid;
                Vector2::new(d.dot(&e1), d.dot(&e2))
            })
            .collect();
        Self {
            origin: centroid,
            axes: Matrix3::from_columns(&[e1, e2, n]),
            coords,
        }
    }

    /// Four points of which no three are on one line, as spread as any four (their smallest
    /// triangle the largest); `None` when there are none.
    fn anchors(&self) -> Option<[usize; 4]> {
        let c = &self.coords;
        let spread = c.iter().map(|p| p.norm_squared()).sum::<f64>() / c.len() as f64;
        let area = |a: usize, b: usize, d: usize| {
            let (u, v) = (c[b] - c[a], c[d] - c[a]);
            (u.x * v.y - u.y * v.x).abs() / 2.0
        };
        let mut best: Option<([usize; 4], f64)> = None;
        let n = c.len();
        for i in 0..n {
            for j in i + 1..n {
                for k in j + 1..n {
                    for l in k + 1..n {
                        let smallest = area(i, j, k)
                            .min(area(i, j, l))
                            .min(area(i, k, l))
                            .min(area(j, k, l));
                        if best.is_none_or(|(_, s)| smallest > s) {
                            best = Some(([i, j, k, l], smallest));
                        }
                    }
                }
            }
        }
        let (set, smallest) = best?;
        (smallest >= MIN_TRIANGLE_RATIO * spread).then_some(set)
    }

    /// The pose whose image of the plane is the homography `h` (plane `(a, b, 1)` to observer
    /// normalized homogeneous), `None` when it puts the plane behind the observer.
    fn pose_of_homography(&self, h: &Matrix3<f64>) -> Option<Pose> {
        let (h1, h2, h3) = (h.column(0), h.column(1), h.column(2));
        let mut scale = (h1.norm() + h2.norm()) / 2.0;
        if scale < 1e-12 || !scale.is_finite() {
            return None;
        }
        if h3.z < 0.0 {
            scale = -scale;
        }
        let r1 = h1 / scale;
        let r2 = h2 / scale;
        let r3 = r1.cross(&r2);
        // Observer-from-subject rotation, made a rotation.
        let a = Matrix3::from_columns(&[r1, r2, r3]) * self.axes.transpose();
        let r_os = nearest_rotation(&a)?;
        let centre_o = h3 / scale;
        if centre_o.z <= 0.0 {
            return None;
        }
        let t_os = centre_o - r_os * self.origin;
        let rotation = r_os.transpose();
        Some(Pose {
            rotation,
            position_mm: -(rotation * t_os),
        })
    }
}

/// The rotation nearest `a` (Frobenius), `None` when `a` is degenerate.
fn nearest_rotation(a: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let svd = a.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * vt;
    r.iter().all(|v| v.is_finite()).then_some(r)
}

/// The homography taking plane coordinates `from` to normalized image points `to` (DLT on
/// Hartley-normalized points), `None` when degenerate.
fn homography(from: &[Vector2<f64>], to: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    let conditioner = |pts: &[Vector2<f64>]| {
        let c = pts.iter().sum::<Vector2<f64>>() / pts.len() as f64;
        let spread = pts.iter().map(|p| (p - c).norm()).sum::<f64>() / pts.len() as f64;
        if spread < 1e-12 {
            return None;
        }
        let s = std::f64::consts::SQRT_2 / spread;
        Some(Matrix3::new(
            s,
            0.0,
            -s * c.x,
            0.0,
            s,
            -s * c.y,
            0.0,
            0.0,
            1.0,
        ))
    };
    let (ta, tb) = (conditioner(from)?, conditioner(to)?);
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for (p, q) in from.iter().zip(to) {
        let a = ta * Vector3::new(p.x, p.y, 1.0);
        let b = tb * Vector3::new(q.x, q.y, 1.0);
        let (x, y) = (b.x / b.z, b.y / b.z);
        let rows = [
            SVector::<f64, 9>::from_row_slice(&[
                -a.x,
                -a.y,
                -a.z,
                0.0,
                0.0,
                0.0,
                x * a.x,
                x * a.y,
                x * a.z,
            ]),
            SVector::<f64, 9>::from_row_slice(&[
                0.0,
                0.0,
                0.0,
                -a.x,
                -a.y,
                -a.z,
                y * a.x,
                y * a.y,
                y * a.z,
            ]),
        ];
        for r in rows {
            ata += r * r.transpose();
        }
    }
    let eigen = SymmetricEigen::new(ata);
    let (k, _) = eigen
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let h = eigen.eigenvectors.column(k);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let h = tb.try_inverse()? * hn * ta;
    h.iter().all(|v| v.is_finite()).then_some(h)
}

/// The matching and fitting of one frame.
struct Problem<'a> {
    points: &'a [Point],
    seen: &'a [Seen],
    camera: &'a Intrinsics,
    gate_px: f64,
    max_residual_px: f64,
}

/// The χ² a fit of `dof` degrees of freedom passes under (99.9%, Wilson–Hilferty).
fn chi2_gate(dof: usize) -> f64 {
    let k = dof.max(1) as f64;
    let z = 3.09;
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3)
}

/// The rotation vector (axis times angle, rad) of a rotation matrix; exact to the last bits
/// near the identity, where `acos` of the trace is not.
pub fn rotation_vector(r: &Matrix3<f64>) -> Vector3<f64> {
    let w = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) / 2.0;
    let s = w.norm();
    let c = (r.trace() - 1.0) / 2.0;
    let angle = s.atan2(c);
    if s < 1e-12 {
        return w;
    }
    w * (angle / s)
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

impl Problem<'_> {
    /// Each point matched to a distinct seen spot within the gate of its projection from
    /// `pose`, nearest first (a point the observer does not see goes without); `None` when
    /// fewer than [`MIN_VIEW_SPOTS`] are matched or a point is behind the observer.
    fn match_all(&self, pose: &Pose) -> Option<Vec<(usize, usize)>> {
        self.match_shifted(pose, (0.0, 0.0))
    }

    /// [`Problem::match_all`] with every projection moved by `shift` pixels.
    fn match_shifted(&self, pose: &Pose, shift: (f64, f64)) -> Option<Vec<(usize, usize)>> {
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (i, p) in self.points.iter().enumerate() {
            let (u, v) = self.camera.project(pose.to_observer(&p.at).into())?;
            let (u, v) = (u + shift.0, v + shift.1);
            for (j, s) in self.seen.iter().enumerate() {
                let d = (s.u - u).hypot(s.v - v);
                if d <= self.gate_px {
                    pairs.push((d, i, j));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut point_taken = vec![None; self.points.len()];
        let mut seen_taken = vec![false; self.seen.len()];
        for (_, i, j) in pairs {
            if point_taken[i].is_none() && !seen_taken[j] {
                point_taken[i] = Some(j);
                seen_taken[j] = true;
            }
        }
        let matches: Vec<(usize, usize)> = point_taken
            .iter()
            .enumerate()
            .filter_map(|(i, j)| j.map(|j| (i, j)))
            .collect();
        (matches.len() >= MIN_VIEW_SPOTS).then_some(matches)
    }

    /// Refines `start` and its mirror pose on `matches`, and keeps each that passes the gate.
    fn refine_both(&self, start: &Pose, matches: &[(usize, usize)], out: &mut Vec<ViewSolution>) {
        let Some(first) = self.refine(start, matches) else {
            return;
        };
        let mirror = self.mirror(&first.pose, matches);
        let keep = |s: Option<ViewSolution>, out: &mut Vec<ViewSolution>| {
            if let Some(s) = s {
                out.push(s);
            }
        };
        keep(Some(first), out);
        keep(mirror.and_then(|m| self.refine(&m, matches)), out);
    }

    /// Near a prior whose projection misses the seen spots by more than the gate: a small
    /// error of the prior moves the whole pattern in the image, nearly without changing its
    /// shape. Each seen spot within the prior's tolerance (`prior_deg`, `prior_mm`) of where
    /// the prior puts a beam's spot is taken for that spot in turn, the pattern shifted so, and
    /// every other spot matched within the gate of its shifted place; each matching found is
    /// refined from the prior.
    fn search_near(&self, prior: &Pose, settings: &ViewSettings, out: &mut Vec<ViewSolution>) {
        let f = self.camera.fx.max(self.camera.fy);
        let mut tried: Vec<Vec<(usize, usize)>> = Vec::new();
        for p in self.points {
            let at = prior.to_observer(&p.at);
            let Some((u, v)) = self.camera.project(at.into()) else {
                return;
            };
            let radius =
                self.gate_px + f * (settings.prior_deg.to_radians() + settings.prior_mm / at.z);
            for s in self.seen {
                if (s.u - u).hypot(s.v - v) > radius {
                    continue;
                }
                let Some(mut matches) = self.match_shifted(prior, (s.u - u, s.v - v)) else {
                    continue;
                };
                matches.sort_unstable();
                if tried.contains(&matches) {
                    continue;
                }
                self.refine_both(prior, &matches, out);
                tried.push(matches);
            }
        }
    }

    /// Tries every ordered choice of the brightest [`MAX_SEARCH_SPOTS`] seen spots for the four
    /// anchors, and refines each pose that matches every point (four anchors always match
    /// themselves, and only the others tell a right choice from the many wrong ones, which is
    /// also what keeps this search cheap).
    fn search(&self, plane: &PlaneFrame, anchors: [usize; 4], out: &mut Vec<ViewSolution>) {
        // `seen` is brightest first.
        let m = self.seen.len().min(MAX_SEARCH_SPOTS);
        let candidates: Vec<Vec<usize>> = vec![(0..m).collect(); 4];
        let from: Vec<Vector2<f64>> = anchors.iter().map(|&i| plane.coords[i]).collect();
        let mut tried: Vec<Vec<(usize, usize)>> = Vec::new();
        let mut each = |pick: &[usize; 4]| {
            let to: Vec<Vector2<f64>> = pick.iter().map(|&j| self.seen[j].x).collect();
            let Some(h) = homography(&from, &to) else {
                return;
            };
            let Some(pose) = plane.pose_of_homography(&h) else {
                return;
            };
            let Some(mut matches) = self.match_all(&pose) else {
                return;
            };
            if matches.len() < self.points.len() {
                return;
            }
            matches.sort_unstable();
            if tried.contains(&matches) {
                return;
            }
            self.refine_both(&pose, &matches, out);
            tried.push(matches);
        };
        choices(&candidates, &mut [0usize; 4], 0, &mut each);
    }

    /// The pose that images the plane nearly as `pose` does, the plane tilted the other way
    /// about the line of sight to its centre.
    fn mirror(&self, pose: &Pose, matches: &[(usize, usize)]) -> Option<Pose> {
        let centre = matches
            .iter()
            .map(|&(i, _)| self.points[i].at)
            .sum::<Vector3<f64>>()
            / matches.len() as f64;
        // Plane normal and line of sight in the observer's frame.
        let pts: Vec<Vector3<f64>> = matches.iter().map(|&(i, _)| self.points[i].at).collect();
        let normal_s = fit_normal(&pts)?;
        let normal = pose.rotation.transpose() * normal_s;
        let sight = pose.to_observer(&centre).normalize();
        let flipped = sight * (2.0 * normal.dot(&sight)) - normal;
        let turn = Rotation3::rotation_between(&normal, &flipped)?;
        // Observer-from-subject rotation turned about the plane's centre, in the observer's
        // frame: the centre stays where it is seen.
        let r_os = turn.matrix() * pose.rotation.transpose();
        let centre_o = pose.to_observer(&centre);
        let t_os = centre_o - r_os * centre;
        let rotation = r_os.transpose();
        Some(Pose {
            rotation,
            position_mm: -(rotation * t_os),
        })
    }

    /// Gauss–Newton from `start` on `matches` (point index, seen index); the frame's noise
    /// floor τ measured on the residuals (`Σ rᵀ(S + τ²P)⁻¹r` = the degrees of freedom), and
    /// the fit repeated with it. `None` when it does not converge or a spot lies farther than
    /// `max_residual_px` from where the pose puts it.
    fn refine(&self, start: &Pose, matches: &[(usize, usize)]) -> Option<ViewSolution> {
        if matches.len() < MIN_VIEW_SPOTS {
            return None;
        }
        let dof = (2 * matches.len() - 6) as f64;
        let mut pose = self.gauss_newton(start, matches, 0.0)?;
        if !self.on_lit_side(&pose, matches) {
            return None;
        }
        let chi2 = self.chi2_of(&pose, matches, 0.0)?;
        let mut tau = 0.0;
        for _ in 0..2 {
            tau = self.noise_floor(&pose, matches, dof)?;
            if tau == 0.0 {
                break;
            }
            pose = self.gauss_newton(&pose, matches, tau)?;
        }
        // The reported covariance takes τ at `dof − 2` (at least 1): τ² from a few residuals
        // scatters, and `E[ν/X] = ν/(ν − 2)` for χ² keeps the error over the reported σ at 1
        // in RMS (as the plane solver's report does); the fit and the gate take the plain mean.
        let tau_report = self.noise_floor(&pose, matches, (dof - 2.0).max(1.0))?;
        let (h, _, _) = self.normal_equations(&pose, matches, tau_report)?;
        let covariance = h.try_inverse()?;
        // Every spot where the pose puts it, within its own uncertainty (the observer's noise
        // floor capped: a wrong match must not widen its own gate).
        let tau_gate = tau.min(self.max_residual_px / 2.0);
        for &m in matches {
            let (_, _, c) = self.normal_equations(&pose, &[m], tau_gate)?;
            if c > OUTLIER_SIGMA * OUTLIER_SIGMA {
                return None;
            }
        }
        let mut sq = 0.0;
        for &(i, j) in matches {
            let (u, v) = self
                .camera
                .project(pose.to_observer(&self.points[i].at).into())?;
            sq += (u - self.seen[j].u).powi(2) + (v - self.seen[j].v).powi(2);
        }
        Some(ViewSolution {
            pose,
            covariance,
            matches: matches
                .iter()
                .map(|&(i, j)| (self.points[i].laser, self.seen[j].index))
                .collect(),
            rms_px: (sq / matches.len() as f64).sqrt(),
            noise_px: tau_report,
            chi2,
        })
    }

    /// Whether the observer is on the side of the spots' surface the subject lights (the
    /// subject's own side): from behind, the spots would image alike in mirror but cannot be
    /// seen.
    fn on_lit_side(&self, pose: &Pose, matches: &[(usize, usize)]) -> bool {
        let pts: Vec<Vector3<f64>> = matches.iter().map(|&(i, _)| self.points[i].at).collect();
        let Some(n) = fit_normal(&pts) else {
            return false;
        };
        let centre = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
        // The subject sits at its own origin.
        let subject_side = n.dot(&(Vector3::zeros() - centre));
        let observer_side = n.dot(&(pose.position_mm - centre));
        subject_side * observer_side > 0.0
    }

    /// The pose Levenberg–Marquardt settles on from `start`, every spot's σ widened by
    /// `tau_px`: Gauss–Newton steps, damped (on the normal matrix's diagonal) while a step
    /// would not lower the χ² or would put a spot behind the observer.
    fn gauss_newton(&self, start: &Pose, matches: &[(usize, usize)], tau_px: f64) -> Option<Pose> {
        let mut pose = *start;
        let (mut h, mut g, mut chi2) = self.normal_equations(&pose, matches, tau_px)?;
        let mut lambda = 1e-6;
        for _ in 0..MAX_ITERATIONS {
            let mut damped = h;
            for k in 0..6 {
                damped[(k, k)] += lambda * h[(k, k)].max(1e-300);
            }
            let Some(step) = damped.cholesky().map(|c| c.solve(&(-g))) else {
                lambda *= 10.0;
                if lambda > 1e8 {
                    break;
                }
                continue;
            };
            let next = Pose {
                rotation: Rotation3::new(Vector3::new(step[3], step[4], step[5])).matrix()
                    * pose.rotation,
                position_mm: pose.position_mm + Vector3::new(step[0], step[1], step[2]),
            };
            match self.normal_equations(&next, matches, tau_px) {
                Some((h2, g2, chi2_next)) if chi2_next <= chi2 => {
                    let settled = chi2 - chi2_next <= 1e-10 * chi2.max(1e-12)
                        || (step.fixed_rows::<3>(0).norm() < 1e-6
                            && step.fixed_rows::<3>(3).norm() < 1e-10);
                    (pose, h, g, chi2) = (next, h2, g2, chi2_next);
                    lambda = (lambda / 10.0).max(1e-9);
                    if settled {
                        break;
                    }
                }
                _ => {
                    lambda *= 10.0;
                    if lambda > 1e8 {
                        break;
                    }
                }
            }
        }
        // Orthonormal again after the steps.
        pose.rotation = nearest_rotation(&pose.rotation)?;
        Some(pose)
    }

    /// The τ ≥ 0 (pixels) at which the residuals' χ² is `dof`: 0 when the spots' own σ
    /// already explains them.
    fn noise_floor(&self, pose: &Pose, matches: &[(usize, usize)], dof: f64) -> Option<f64> {
        let at = |tau: f64| self.chi2_of(pose, matches, tau);
        if at(0.0)? <= dof {
            return Some(0.0);
        }
        let (mut lo, mut hi) = (0.0, 1.0);
        while at(hi)? > dof {
            hi *= 2.0;
            if hi > 1e3 {
                return Some(hi);
            }
        }
        for _ in 0..40 {
            let mid = (lo + hi) / 2.0;
            if at(mid)? > dof {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Some(hi)
    }

    /// `H = Σ JᵀS⁻¹J`, `g = Σ JᵀS⁻¹r` and `χ² = Σ rᵀS⁻¹r` at `pose`, each seen spot's σ
    /// widened by `tau_px`; `None` when a point is at or behind the observer.
    #[allow(clippy::type_complexity)]
    fn normal_equations(
        &self,
        pose: &Pose,
        matches: &[(usize, usize)],
        tau_px: f64,
    ) -> Option<(SMatrix<f64, 6, 6>, SVector<f64, 6>, f64)> {
        let rt = pose.rotation.transpose();
        let mut h = SMatrix::<f64, 6, 6>::zeros();
        let mut g = SVector::<f64, 6>::zeros();
        let mut chi2 = 0.0;
        for &(i, j) in matches {
            let point = &self.points[i];
            let seen = &self.seen[j];
            let rel = point.at - pose.position_mm;
            let p = rt * rel;
            if p.z <= 1e-6 {
                return None;
            }
            let jp = SMatrix::<f64, 2, 3>::new(
                1.0 / p.z,
                0.0,
                -p.x / (p.z * p.z),
                0.0,
                1.0 / p.z,
                -p.y / (p.z * p.z),
            );
            let r = Vector2::new(p.x / p.z, p.y / p.z) - seen.x;
            let jx = jp * rt;
            let mut jac = SMatrix::<f64, 2, 6>::zeros();
            jac.fixed_columns_mut::<3>(0).copy_from(&(-jx));
            jac.fixed_columns_mut::<3>(3).copy_from(&(jx * skew(&rel)));
            let s = seen.cov + seen.unit_cov * (tau_px * tau_px) + jx * point.cov * jx.transpose();
            let si = s.try_inverse()?;
            h += jac.transpose() * si * jac;
            g += jac.transpose() * si * r;
            chi2 += (r.transpose() * si * r)[(0, 0)];
        }
        Some((h, g, chi2))
    }
}

/// The unit normal of the best plane through `pts`.
fn fit_normal(pts: &[Vector3<f64>]) -> Option<Vector3<f64>> {
    let c = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
    let mut m = Matrix3::zeros();
    for p in pts {
        let d = p - c;
        m += d * d.transpose();
    }
    let e = SymmetricEigen::new(m);
    let (k, _) = e
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    Some(e.eigenvectors.column(k).into_owned())
}

/// Calls `each` with every choice of one index from each of the 4 `lists`, all distinct.
fn choices(
    lists: &[Vec<usize>],
    pick: &mut [usize; 4],
    depth: usize,
    each: &mut impl FnMut(&[usize; 4]),
) {
    if depth == 4 {
        each(pick);
        return;
    }
    for &j in &lists[depth] {
        if pick[..depth].contains(&j) {
            continue;
        }
        pick[depth] = j;
        choices(lists, pick, depth + 1, each);
    }
}

/// The observer's pose in the subject's frame that the two cameras' mounts give: both
/// body-from-camera rotations `r_bs`, `r_bo` and centres (body frame, mm).
pub fn mounted_pose(subject: &crate::body::BodyPose, observer: &crate::body::BodyPose) -> Pose {
    let rs = subject.rotation();
    Pose {
        rotation: rs.transpose() * observer.rotation(),
        position_mm: rs.transpose() * (observer.origin_mm() - subject.origin_mm()),
    }
}

#[cfg(test)]
mod tests;
