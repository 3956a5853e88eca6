//! The structure map: planar surfaces in the local ENU frame, from the configuration or
//! registered from the robot's own pose, and the match of a plane observation to one of them.
//!
//! A surface is a convex or concave polygon on a plane `m·p = c` (unit normal `m`, ENU, m).
//! An observation is matched by the Mahalanobis distance of its innovation (see
//! [`super::filter`]), and only where the laser spots fall inside the surface's outline (with
//! a margin for the pose's uncertainty). Two surfaces that predict the same plane (the coplanar
//! faces of a row of piers) are one answer, not an ambiguity; two that predict different planes
//! and both fit are refused.
//!
//! Pure: no I/O, no clock.

use nalgebra::Vector3;

use crate::geo::{EnuFrame, Geodetic};

use super::config::SurfaceEntry;

/// Corners further than this from their plane make a polygon not planar, m.
const PLANARITY_M: f64 = 0.05;

/// One surface.
#[derive(Debug, Clone, PartialEq)]
pub struct Surface {
    /// Its name (registered ones: `registered N`).
    pub name: String,
    /// Unit normal, ENU.
    pub normal: Vector3<f64>,
    /// `normal · p` for every point `p` of the plane, m.
    pub offset_m: f64,
    /// Corners, ENU m; empty for a registered surface (a disc instead).
    pub corners: Vec<Vector3<f64>>,
    /// A registered surface: where it was seen, and how far from there it is matched.
    pub disc: Option<(Vector3<f64>, f64)>,
    /// 1σ of the plane along its normal, m.
    pub sigma_m: f64,
    /// A one-sided face: the unit normal pointing out of its front (`normal` or its
    /// opposite). `None`: seen from either side.
    pub front: Option<Vector3<f64>>,
    /// How near the surface its steel turns a magnetic compass, m (`None`: the configured
    /// default, `compass_structure_range_m`).
    pub magnetic_range_m: Option<f64>,
}

/// The best plane through `points` (least squares through the centroid), or why not.
pub fn plane_of(points: &[Vector3<f64>]) -> Result<(Vector3<f64>, f64), String> {
    if points.len() < 3 {
        return Err(format!("{} corners: a surface needs 3", points.len()));
    }
    let centroid = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    let mut scatter = nalgebra::Matrix3::zeros();
    for p in points {
        let d = p - centroid;
        scatter += d * d.transpose();
    }
    let eigen = scatter.symmetric_eigen();
    let (mut smallest, mut second) = (0, 1);
    for i in 0..3 {
        if eigen.eigenvalues[i] < eigen.eigenvalues[smallest] {
            smallest = i;
        }
    }
    for i in 0..3 {
        if i != smallest && (second == smallest || eigen.eigenvalues[i] < eigen.eigenvalues[second])
        {
            second = i;
        }
    }
    if eigen.eigenvalues[second] < 1e-6 {
        return Err("the corners are collinear or coincide: they span no plane".into());
    }
    let normal: Vector3<f64> = eigen.eigenvectors.column(smallest).into_owned().normalize();
    let offset = normal.dot(&centroid);
    if let Some(worst) = points
        .iter()
        .map(|p| (normal.dot(p) - offset).abs())
        .max_by(f64::total_cmp)
        .filter(|&w| w > PLANARITY_M)
    {
        return Err(format!(
            "the corners are not on one plane: one is {worst:.3} m off the best fit (at most \
             {PLANARITY_M} m)"
        ));
    }
    Ok((normal, offset))
}

impl Surface {
    /// A configured surface in `frame`.
    pub fn configured(entry: &SurfaceEntry, frame: &EnuFrame) -> Result<Self, String> {
        let corners: Vec<Vector3<f64>> = if entry.polygon.is_empty() {
            entry
                .geodetic
                .iter()
                .map(|g| {
                    let e = frame.to_enu(&Geodetic {
                        lat_deg: g[0],
                        lon_deg: g[1],
                        h_m: g[2],
                    });
                    Vector3::new(e.e, e.n, e.u)
                })
                .collect()
        } else {
            entry.polygon.iter().map(|p| Vector3::from(*p)).collect()
        };
        let (normal, offset_m) = plane_of(&corners)?;
        let front = match entry.facing {
            Some(f) => {
                let f = Vector3::from(f);
                let along = f.dot(&normal);
                if along.abs() < 0.1 * f.norm() {
                    return Err(
                        "`facing` lies in the surface's plane: it must point out of \
                                its front"
                            .into(),
                    );
                }
                Some(normal * along.signum())
            }
            None => None,
        };
        Ok(Self {
            name: entry.name.clone(),
            normal,
            offset_m,
            corners,
            disc: None,
            sigma_m: entry.sigma_m,
            front,
            magnetic_range_m: entry.magnetic_range_m,
        })
    }

    /// Whether `p` (ENU, on or near the plane) lies inside the outline, with `margin_m`.
    pub fn contains(&self, p: &Vector3<f64>, margin_m: f64) -> bool {
        if let Some((centre, radius)) = self.disc {
            let d = p - centre;
            let along = d - self.normal * self.normal.dot(&d);
            return along.norm() <= radius + margin_m;
        }
        // Project onto the plane's two in-plane axes, then an even-odd test on the polygon
        // and a distance test on its edges for the margin.
        // (Called for every surface several times a second: nothing allocated.)
        let (u, v) = in_plane_axes(&self.normal);
        let q = (u.dot(p), v.dot(p));
        let corner = |i: usize| {
            let c = &self.corners[i % self.corners.len()];
            (u.dot(c), v.dot(c))
        };
        let mut inside = false;
        let mut near_edge = false;
        for i in 0..self.corners.len() {
            let (a, b) = (corner(i), corner(i + 1));
            if (a.1 > q.1) != (b.1 > q.1) {
                let x = a.0 + (q.1 - a.1) / (b.1 - a.1) * (b.0 - a.0);
                if q.0 < x {
                    inside = !inside;
                }
            }
            near_edge = near_edge || segment_distance(q, a, b) <= margin_m;
        }
        inside || near_edge
    }
}

/// Two unit axes spanning the plane with unit normal `n`, square to each other.
pub fn in_plane_axes(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let a = n.cross(&helper).normalize();
    (a, n.cross(&a))
}

fn segment_distance(q: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((q.0 - a.0) * dx + (q.1 - a.1) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (q.0 - a.0 - t * dx).hypot(q.1 - a.1 - t * dy)
}

/// The map: configured surfaces, then registered ones.
#[derive(Debug, Clone, Default)]
pub struct Map {
    /// Every surface.
    pub surfaces: Vec<Surface>,
    /// How many of them were registered.
    pub registered: u32,
}

impl Map {
    /// Whether two surfaces predict the same plane: normals within 2° (either sign) and
    /// offsets within 0.1 m.
    pub fn same_plane(a: &Surface, b: &Surface) -> bool {
        let dot = a.normal.dot(&b.normal);
        let (offset_a, offset_b) = if dot < 0.0 {
            (-a.offset_m, b.offset_m)
        } else {
            (a.offset_m, b.offset_m)
        };
        dot.abs() >= 2f64.to_radians().cos() && (offset_a - offset_b).abs() <= 0.1
    }

    /// Whether `p` (ENU) is within a surface's magnetic range (its own, else `default_m`):
    /// off its plane by no more, and inside its outline with that margin.
    pub fn magnetic_near(&self, p: &Vector3<f64>, default_m: f64) -> bool {
        self.surfaces.iter().any(|s| {
            let range = s.magnetic_range_m.unwrap_or(default_m);
            range > 0.0 && (s.normal.dot(p) - s.offset_m).abs() <= range && s.contains(p, range)
        })
    }

    /// Adds a surface seen at `at` (ENU) on the plane `normal·p = offset`; its index.
    pub fn register(
        &mut self,
        normal: Vector3<f64>,
        offset_m: f64,
        at: Vector3<f64>,
        radius_m: f64,
        sigma_m: f64,
    ) -> Option<usize> {
        if self.surfaces.len() >= super::config::MAX_SURFACES {
            return None;
        }
        self.registered += 1;
        self.surfaces.push(Surface {
            name: format!("registered {}", self.registered),
            normal,
            offset_m,
            corners: Vec::new(),
            disc: Some((at, radius_m)),
            sigma_m,
            front: None,
            magnetic_range_m: None,
        });
        Some(self.surfaces.len() - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(z: f64) -> Vec<Vector3<f64>> {
        vec![
            Vector3::new(0.0, 0.0, z),
            Vector3::new(4.0, 0.0, z),
            Vector3::new(4.0, 2.0, z),
            Vector3::new(0.0, 2.0, z),
        ]
    }

    #[test]
    fn a_polygon_gives_its_plane_and_refuses_what_is_not_one() {
        let (n, c) = plane_of(&square(5.5)).unwrap();
        assert!((n.z.abs() - 1.0).abs() < 1e-12);
        assert!((c * n.z.signum() - 5.5).abs() < 1e-12);
        let mut bent = square(5.5);
        bent[2].z = 5.8;
        assert!(plane_of(&bent).unwrap_err().contains("not on one plane"));
        let line = vec![Vector3::zeros(), Vector3::x(), Vector3::x() * 2.0];
        assert!(plane_of(&line).unwrap_err().contains("collinear"));
    }

    #[test]
    fn containment_follows_the_outline_and_its_margin() {
        let (normal, offset_m) = plane_of(&square(5.5)).unwrap();
        let s = Surface {
            name: "deck".into(),
            normal,
            offset_m,
            corners: square(5.5),
            disc: None,
            sigma_m: 0.02,
            front: None,
            magnetic_range_m: None,
        };
        assert!(s.contains(&Vector3::new(2.0, 1.0, 5.5), 0.0));
        assert!(!s.contains(&Vector3::new(4.3, 1.0, 5.5), 0.0));
        assert!(s.contains(&Vector3::new(4.3, 1.0, 5.5), 0.5));
        assert!(!s.contains(&Vector3::new(-1.0, -1.0, 5.5), 0.5));
    }

    #[test]
    fn coplanar_faces_are_one_plane_and_opposite_normals_too() {
        let wall = |x: f64, sign: f64| Surface {
            name: String::new(),
            normal: Vector3::new(sign, 0.0, 0.0),
            offset_m: sign * x,
            corners: Vec::new(),
            disc: None,
            sigma_m: 0.02,
            front: None,
            magnetic_range_m: None,
        };
        assert!(Map::same_plane(&wall(-5.0, 1.0), &wall(-5.0, -1.0)));
        assert!(Map::same_plane(&wall(-5.0, 1.0), &wall(-5.05, 1.0)));
        assert!(!Map::same_plane(&wall(-5.0, 1.0), &wall(5.0, 1.0)));
    }
}
