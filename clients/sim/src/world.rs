//! The simulated world: obstacles standing on the ground and free planar surfaces (walls, piers,
//! decks), a ray caster for the sensors and the robot's clearance for collisions.
//!
//! Pure: no I/O, no clock, no randomness.
//!
//! Frames and angles:
//!
//! - the world is local ENU, metres: `e` east, `n` north, `u` up; the ground is the plane
//!   `u = 0`. Points are `[e, n]` or `[e, n, u]`.
//! - the robot's body frame is x forward, y left, z up, centred on its [`Pose`].
//! - headings and bearings are degrees true, clockwise from north: the body x axis points at
//!   bearing `heading_deg`, and a body yaw of +θ (to the left) points at bearing
//!   `heading_deg − θ`.
//! - a box's `yaw_deg` is the bearing of its length axis, the same convention as a heading:
//!   `yaw_deg = 0` lays the length along north, `90` along east.

use serde::{Deserialize, Serialize};

/// Surfaces closer to the ground than this (m) are the ground itself, not obstacles to the
/// robot's footprint (a polygon drawn on the ground, a floor at `u = 0`).
pub const GROUND_CLEARANCE_M: f64 = 1e-3;

/// Vertices of the polygon [`World::outline`] gives for a cylinder.
pub const CYLINDER_OUTLINE_SIDES: usize = 32;

/// Something standing on the ground, from `u = 0` up to its height.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Obstacle {
    /// A box: a rectangle on the ground extruded up to `height_m`.
    Box {
        /// Centre of the rectangle, `[e, n]`, m.
        center: [f64; 2],
        /// `[length, width]`, m: the length along the bearing `yaw_deg`, the width across it.
        size: [f64; 2],
        /// Bearing of the length axis, degrees clockwise from north.
        yaw_deg: f64,
        /// Height of the top face above the ground, m.
        height_m: f64,
    },
    /// A vertical cylinder (a post, a pile), from the ground up to `height_m`.
    Cylinder {
        /// Centre of its base, `[e, n]`, m.
        center: [f64; 2],
        /// Radius, m.
        radius_m: f64,
        /// Height of the top face above the ground, m.
        height_m: f64,
    },
}

/// A planar polygon anywhere in space (a wall, a pier's face, a deck): `points` are its
/// vertices in order, `[e, n, u]`, m. It has no thickness: rays hit it from either side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Surface {
    /// A name for plots and logs.
    pub name: String,
    /// The vertices, coplanar, in order around the polygon (at least 3).
    pub points: Vec<[f64; 3]>,
}

/// Where the robot is: the body origin on the ground and its heading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// East, m.
    pub e: f64,
    /// North, m.
    pub n: f64,
    /// Heading, degrees true, clockwise from north (where the body x axis points).
    pub heading_deg: f64,
}

/// The robot's outline on the ground: a rectangle in the body frame from `x = -rear_m` to
/// `x = front_m` and from `y = -half_width_m` to `y = half_width_m`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Footprint {
    /// Forward extent from the body origin, m.
    pub front_m: f64,
    /// Backward extent from the body origin, m.
    pub rear_m: f64,
    /// Half the width, m.
    pub half_width_m: f64,
}

/// Where a ray met the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance from the ray's origin, m (0 when the origin is inside a solid).
    pub distance_m: f64,
    /// The point hit, `[e, n, u]`.
    pub point: [f64; 3],
    /// Unit normal of the surface there, facing the ray (against its direction).
    pub normal: [f64; 3],
    /// What was hit.
    pub what: HitWhat,
}

/// What a ray hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum HitWhat {
    /// `World::obstacles[i]`.
    Obstacle(usize),
    /// `World::surfaces[i]`.
    Surface(usize),
    /// The ground plane `u = 0`.
    Ground,
}

/// The world: obstacles on the ground and free surfaces.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct World {
    /// Boxes and cylinders standing on the ground.
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    /// Planar polygons.
    #[serde(default)]
    pub surfaces: Vec<Surface>,
}

impl World {
    /// The nearest obstacle or surface along the ray from `origin` in direction `dir` (any
    /// length but zero), within `max_m`; the ground does not count (see
    /// [`World::ray_with_ground`]).
    ///
    /// Solids are closed: a ray grazing a box face or tangent to a cylinder hits it. A ray
    /// starting inside a box or cylinder hits it at distance 0, at its origin, with the normal
    /// against its direction. A ray in the plane of a surface does not hit it.
    pub fn ray(&self, origin: [f64; 3], dir: [f64; 3], max_m: f64) -> Option<Hit> {
        self.cast(origin, dir, max_m, false)
    }

    /// [`World::ray`], the ground plane `u = 0` included.
    pub fn ray_with_ground(&self, origin: [f64; 3], dir: [f64; 3], max_m: f64) -> Option<Hit> {
        self.cast(origin, dir, max_m, true)
    }

    fn cast(&self, origin: [f64; 3], dir: [f64; 3], max_m: f64, ground: bool) -> Option<Hit> {
        let len = norm(dir);
        if !(len > 0.0 && len.is_finite()) || max_m.is_nan() || max_m < 0.0 {
            return None;
        }
        let d = scale(dir, 1.0 / len);
        let mut best: Option<(f64, [f64; 3], HitWhat)> = None;
        let mut offer = |t: f64, normal: [f64; 3], what: HitWhat| {
            if t >= 0.0 && t <= max_m && best.is_none_or(|(bt, _, _)| t < bt) {
                best = Some((t, normal, what));
            }
        };
        for (i, o) in self.obstacles.iter().enumerate() {
            let hit = match o {
                Obstacle::Box {
                    center,
                    size,
                    yaw_deg,
                    height_m,
                } => ray_box(origin, d, *center, *size, *yaw_deg, *height_m),
                Obstacle::Cylinder {
                    center,
                    radius_m,
                    height_m,
                } => ray_cylinder(origin, d, *center, *radius_m, *height_m),
            };
            if let Some((t, n)) = hit {
                offer(t, n, HitWhat::Obstacle(i));
            }
        }
        for (i, s) in self.surfaces.iter().enumerate() {
            if let Some((t, n)) = ray_polygon(origin, d, &s.points) {
                offer(t, n, HitWhat::Surface(i));
            }
        }
        if ground && d[2] != 0.0 {
            let t = -origin[2] / d[2];
            offer(t, [0.0, 0.0, -d[2].signum()], HitWhat::Ground);
        }
        best.map(|(t, normal, what)| Hit {
            distance_m: t,
            point: add(origin, scale(d, t)),
            normal,
            what,
        })
    }

    /// The distance on the ground from the robot's footprint at `pose` to the nearest
    /// obstacle, m; 0 when they touch or overlap; infinite when nothing is in the way.
    ///
    /// Every obstacle counts (they all stand on the ground). A surface counts by its part
    /// between [`GROUND_CLEARANCE_M`] and `robot_height_m`, seen from above: a wall or a pier's
    /// face does, a deck above the robot does not, nor does a polygon lying on the ground.
    pub fn clearance_m(&self, pose: &Pose, fp: &Footprint, robot_height_m: f64) -> f64 {
        let rect = footprint_polygon(pose, fp);
        let mut best = f64::INFINITY;
        for (i, o) in self.obstacles.iter().enumerate() {
            let d = match o {
                Obstacle::Box { .. } => polygon_distance(&rect, &self.outline(i)),
                Obstacle::Cylinder {
                    center, radius_m, ..
                } => (point_polygon_distance(*center, &rect) - radius_m).max(0.0),
            };
            best = best.min(d);
        }
        for s in &self.surfaces {
            let band = clip_band(&s.points, GROUND_CLEARANCE_M, robot_height_m);
            if band.is_empty() {
                continue;
            }
            let shadow: Vec<[f64; 2]> = band.iter().map(|p| [p[0], p[1]]).collect();
            best = best.min(polygon_distance(&rect, &shadow));
        }
        best
    }

    /// True when the footprint at `pose` touches or overlaps an obstacle
    /// ([`World::clearance_m`] is 0).
    pub fn collides(&self, pose: &Pose, fp: &Footprint, robot_height_m: f64) -> bool {
        self.clearance_m(pose, fp, robot_height_m) == 0.0
    }

    /// The ground outline of obstacle `i`, `[e, n]` in order around it: a box's four corners,
    /// a cylinder as a [`CYLINDER_OUTLINE_SIDES`]-gon through its circle. Empty when there is
    /// no obstacle `i`.
    pub fn outline(&self, i: usize) -> Vec<[f64; 2]> {
        match self.obstacles.get(i) {
            Some(Obstacle::Box {
                center,
                size,
                yaw_deg,
                ..
            }) => {
                let (l, w) = box_axes(*yaw_deg);
                let (hl, hw) = (size[0] / 2.0, size[1] / 2.0);
                [(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)]
                    .iter()
                    .map(|&(a, b)| {
                        [
                            center[0] + a * l[0] + b * w[0],
                            center[1] + a * l[1] + b * w[1],
                        ]
                    })
                    .collect()
            }
            Some(Obstacle::Cylinder {
                center, radius_m, ..
            }) => (0..CYLINDER_OUTLINE_SIDES)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / CYLINDER_OUTLINE_SIDES as f64;
                    [
                        center[0] + radius_m * a.cos(),
                        center[1] + radius_m * a.sin(),
                    ]
                })
                .collect(),
            None => Vec::new(),
        }
    }

    /// Surface `i` seen from above, `[e, n]` (a vertical wall flattens to a line). Empty when
    /// there is no surface `i`.
    pub fn surface_outline(&self, i: usize) -> Vec<[f64; 2]> {
        self.surfaces
            .get(i)
            .map(|s| s.points.iter().map(|p| [p[0], p[1]]).collect())
            .unwrap_or_default()
    }

    /// Every outline for a plot: the obstacles' ([`World::outline`]), then the surfaces'
    /// ([`World::surface_outline`]).
    pub fn outlines(&self) -> Vec<(HitWhat, Vec<[f64; 2]>)> {
        let obstacles = (0..self.obstacles.len()).map(|i| (HitWhat::Obstacle(i), self.outline(i)));
        let surfaces =
            (0..self.surfaces.len()).map(|i| (HitWhat::Surface(i), self.surface_outline(i)));
        obstacles.chain(surfaces).collect()
    }
}

/// The footprint's corners at `pose`, `[e, n]`, counter-clockwise seen from above.
pub fn footprint_polygon(pose: &Pose, fp: &Footprint) -> Vec<[f64; 2]> {
    [
        (fp.front_m, fp.half_width_m),
        (-fp.rear_m, fp.half_width_m),
        (-fp.rear_m, -fp.half_width_m),
        (fp.front_m, -fp.half_width_m),
    ]
    .iter()
    .map(|&(x, y)| body_to_world(pose, x, y))
    .collect()
}

/// The body-frame point (`x` forward, `y` left) at `pose`, `[e, n]`.
pub fn body_to_world(pose: &Pose, x: f64, y: f64) -> [f64; 2] {
    let (s, c) = pose.heading_deg.to_radians().sin_cos();
    // x points at bearing h: (sin h, cos h); y (left) at bearing h - 90: (-cos h, sin h).
    [pose.e + x * s - y * c, pose.n + x * c + y * s]
}

/// The horizontal unit vector `[e, n, 0]` pointing at `bearing_deg` (clockwise from north).
pub fn bearing_vector(bearing_deg: f64) -> [f64; 3] {
    let (s, c) = bearing_deg.to_radians().sin_cos();
    [s, c, 0.0]
}

/// True when `p` lies inside `poly` (crossing-number rule; a point exactly on an edge may fall
/// either way). A polygon of fewer than 3 vertices contains nothing.
pub fn point_in_polygon(p: [f64; 2], poly: &[[f64; 2]]) -> bool {
    if poly.len() < 3 {
        return false;
    }
    let mut inside = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let e = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < e {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// The distance from `p` to the nearest edge of the closed polygon `poly` (the last vertex
/// joins the first), inside or outside; infinite for an empty polygon.
pub fn distance_to_polygon_edge(p: [f64; 2], poly: &[[f64; 2]]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| point_segment_distance(p, poly[i], poly[(i + 1) % n]))
        .fold(f64::INFINITY, f64::min)
}

/// The distance from `p` to the area of `poly`: 0 inside, else to its nearest edge.
fn point_polygon_distance(p: [f64; 2], poly: &[[f64; 2]]) -> f64 {
    if point_in_polygon(p, poly) {
        0.0
    } else {
        distance_to_polygon_edge(p, poly)
    }
}

/// The distance between the areas of two polygons (either may be degenerate: a segment, a
/// point): 0 when they touch or overlap.
fn polygon_distance(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    if a.is_empty() || b.is_empty() {
        return f64::INFINITY;
    }
    if a.iter().any(|&p| point_in_polygon(p, b)) || b.iter().any(|&p| point_in_polygon(p, a)) {
        return 0.0;
    }
    let edges = |poly: &[[f64; 2]]| {
        let n = poly.len();
        (0..n)
            .map(|i| (poly[i], poly[(i + 1) % n]))
            .collect::<Vec<_>>()
    };
    let (ea, eb) = (edges(a), edges(b));
    let mut best = f64::INFINITY;
    for &(p, q) in &ea {
        for &(r, s) in &eb {
            if segments_intersect(p, q, r, s) {
                return 0.0;
            }
            best = best
                .min(point_segment_distance(p, r, s))
                .min(point_segment_distance(q, r, s))
                .min(point_segment_distance(r, p, q))
                .min(point_segment_distance(s, p, q));
        }
    }
    best
}

fn point_segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let ap = [p[0] - a[0], p[1] - a[1]];
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if len2 > 0.0 {
        ((ap[0] * ab[0] + ap[1] * ab[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (ap[0] - t * ab[0]).hypot(ap[1] - t * ab[1])
}

/// True when the closed segments `pq` and `rs` share a point.
fn segments_intersect(p: [f64; 2], q: [f64; 2], r: [f64; 2], s: [f64; 2]) -> bool {
    let orient = |a: [f64; 2], b: [f64; 2], c: [f64; 2]| {
        let v = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        i8::from(v > 0.0) - i8::from(v < 0.0)
    };
    // c, collinear with ab, lies within its bounding box.
    let on = |a: [f64; 2], b: [f64; 2], c: [f64; 2]| {
        (a[0].min(b[0])..=a[0].max(b[0])).contains(&c[0])
            && (a[1].min(b[1])..=a[1].max(b[1])).contains(&c[1])
    };
    let (o1, o2) = (orient(p, q, r), orient(p, q, s));
    let (o3, o4) = (orient(r, s, p), orient(r, s, q));
    (o1 != o2 && o3 != o4)
        || (o1 == 0 && on(p, q, r))
        || (o2 == 0 && on(p, q, s))
        || (o3 == 0 && on(r, s, p))
        || (o4 == 0 && on(r, s, q))
}

/// The part of the planar polygon `points` with `lo <= u <= hi` (Sutherland–Hodgman).
fn clip_band(points: &[[f64; 3]], lo: f64, hi: f64) -> Vec<[f64; 3]> {
    if hi.is_nan() || lo.is_nan() || hi < lo {
        return Vec::new();
    }
    let clip = |poly: Vec<[f64; 3]>, keep: &dyn Fn(f64) -> f64| -> Vec<[f64; 3]> {
        // keep(u) >= 0 inside.
        let n = poly.len();
        let mut out = Vec::with_capacity(n + 2);
        for i in 0..n {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            let (fa, fb) = (keep(a[2]), keep(b[2]));
            if fa >= 0.0 {
                out.push(a);
            }
            if (fa >= 0.0) != (fb >= 0.0) {
                let t = fa / (fa - fb);
                out.push(add(a, scale(sub(b, a), t)));
            }
        }
        out
    };
    let below = clip(points.to_vec(), &|u| hi - u);
    clip(below, &|u| u - lo)
}

/// The box's unit axes `[e, n]`: along its length (bearing `yaw_deg`) and across it (to the
/// left of the length axis).
fn box_axes(yaw_deg: f64) -> ([f64; 2], [f64; 2]) {
    let (s, c) = yaw_deg.to_radians().sin_cos();
    ([s, c], [-c, s])
}

/// Ray (unit `d`) against a box; the distance and the normal facing the ray.
fn ray_box(
    o: [f64; 3],
    d: [f64; 3],
    center: [f64; 2],
    size: [f64; 2],
    yaw_deg: f64,
    height_m: f64,
) -> Option<(f64, [f64; 3])> {
    let (l, w) = box_axes(yaw_deg);
    let rel = [o[0] - center[0], o[1] - center[1]];
    let axes = [[l[0], l[1], 0.0], [w[0], w[1], 0.0], [0.0, 0.0, 1.0]];
    let lo_ = [
        [rel[0] * l[0] + rel[1] * l[1], d[0] * l[0] + d[1] * l[1]],
        [rel[0] * w[0] + rel[1] * w[1], d[0] * w[0] + d[1] * w[1]],
        [o[2], d[2]],
    ];
    let bounds = [
        (-size[0] / 2.0, size[0] / 2.0),
        (-size[1] / 2.0, size[1] / 2.0),
        (0.0, height_m),
    ];
    let (mut t_near, mut t_far) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut near_axis = None;
    for k in 0..3 {
        let [ok, dk] = lo_[k];
        let (lo, hi) = bounds[k];
        if dk == 0.0 {
            if ok < lo || ok > hi {
                return None;
            }
            continue;
        }
        let (mut t1, mut t2) = ((lo - ok) / dk, (hi - ok) / dk);
        if t1 > t2 {
            std::mem::swap(&mut t1, &mut t2);
        }
        if t1 > t_near {
            t_near = t1;
            near_axis = Some((k, dk));
        }
        t_far = t_far.min(t2);
        if t_near > t_far {
            return None;
        }
    }
    if t_near < 0.0 {
        // Behind, or the origin inside.
        return (t_far > 0.0).then(|| (0.0, scale(d, -1.0)));
    }
    let (k, dk) = near_axis?;
    Some((t_near, scale(axes[k], -dk.signum())))
}

/// Ray (unit `d`) against a vertical cylinder standing on the ground.
fn ray_cylinder(
    o: [f64; 3],
    d: [f64; 3],
    center: [f64; 2],
    r: f64,
    h: f64,
) -> Option<(f64, [f64; 3])> {
    let (x, y) = (o[0] - center[0], o[1] - center[1]);
    let c = x * x + y * y - r * r;
    if c < 0.0 && o[2] > 0.0 && o[2] < h {
        return Some((0.0, scale(d, -1.0)));
    }
    let mut best: Option<(f64, [f64; 3])> = None;
    let mut offer = |t: f64, n: [f64; 3]| {
        if t >= 0.0 && best.is_none_or(|(bt, _)| t < bt) {
            best = Some((t, n));
        }
    };
    // The side, entering (from outside the infinite cylinder).
    let a = d[0] * d[0] + d[1] * d[1];
    if a > 0.0 && c >= 0.0 {
        let b = x * d[0] + y * d[1];
        let disc = b * b - a * c;
        if disc >= 0.0 {
            let t = (-b - disc.sqrt()) / a;
            let u = o[2] + t * d[2];
            if (0.0..=h).contains(&u) {
                let (px, py) = (x + t * d[0], y + t * d[1]);
                offer(t, [px / r, py / r, 0.0]);
            }
        }
    }
    // The caps, entering: the top going down, the bottom going up.
    for (plane, entering) in [(h, d[2] < 0.0), (0.0, d[2] > 0.0)] {
        if entering {
            let t = (plane - o[2]) / d[2];
            let (px, py) = (x + t * d[0], y + t * d[1]);
            if px * px + py * py <= r * r {
                offer(t, [0.0, 0.0, -d[2].signum()]);
            }
        }
    }
    best
}

/// Ray (unit `d`) against a planar polygon.
fn ray_polygon(o: [f64; 3], d: [f64; 3], points: &[[f64; 3]]) -> Option<(f64, [f64; 3])> {
    if points.len() < 3 {
        return None;
    }
    // Newell's normal: robust for any planar polygon, convex or not.
    let mut nrm = [0.0; 3];
    for i in 0..points.len() {
        let (a, b) = (points[i], points[(i + 1) % points.len()]);
        nrm[0] += (a[1] - b[1]) * (a[2] + b[2]);
        nrm[1] += (a[2] - b[2]) * (a[0] + b[0]);
        nrm[2] += (a[0] - b[0]) * (a[1] + b[1]);
    }
    let len = norm(nrm);
    if len.is_nan() || len <= 1e-12 {
        return None;
    }
    let nrm = scale(nrm, 1.0 / len);
    let denom = dot(nrm, d);
    if denom.abs() < 1e-12 {
        return None;
    }
    let t = dot(nrm, sub(points[0], o)) / denom;
    if t.is_nan() || t < 0.0 {
        return None;
    }
    let p = add(o, scale(d, t));
    // Test in the coordinate plane the polygon is least foreshortened in.
    let k = (0..3)
        .max_by(|&i, &j| nrm[i].abs().total_cmp(&nrm[j].abs()))
        .unwrap_or(2);
    let (i, j) = ((k + 1) % 3, (k + 2) % 3);
    let flat: Vec<[f64; 2]> = points.iter().map(|q| [q[i], q[j]]).collect();
    if !point_in_polygon([p[i], p[j]], &flat) {
        return None;
    }
    Some((t, if denom > 0.0 { scale(nrm, -1.0) } else { nrm }))
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPS: f64 = 1e-9;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= EPS
    }

    fn close3(a: [f64; 3], b: [f64; 3]) -> bool {
        (0..3).all(|k| close(a[k], b[k]))
    }

    fn one(o: Obstacle) -> World {
        World {
            obstacles: vec![o],
            surfaces: vec![],
        }
    }

    fn wall(name: &str, points: &[[f64; 3]]) -> Surface {
        Surface {
            name: name.into(),
            points: points.to_vec(),
        }
    }

    /// A 2 x 2 m box at (5, 0), 1 m high.
    fn box_at_5(yaw_deg: f64, size: [f64; 2]) -> World {
        one(Obstacle::Box {
            center: [5.0, 0.0],
            size,
            yaw_deg,
            height_m: 1.0,
        })
    }

    #[test]
    fn body_frame_follows_the_heading() {
        let p = |h| Pose {
            e: 10.0,
            n: 20.0,
            heading_deg: h,
        };
        let at = |h, x, y| body_to_world(&p(h), x, y);
        let near = |a: [f64; 2], b: [f64; 2]| close(a[0], b[0]) && close(a[1], b[1]);
        // Facing north: forward is north, left is west.
        assert!(near(at(0.0, 1.0, 0.0), [10.0, 21.0]));
        assert!(near(at(0.0, 0.0, 1.0), [9.0, 20.0]));
        // Facing east: forward is east, left is north.
        assert!(near(at(90.0, 1.0, 0.0), [11.0, 20.0]));
        assert!(near(at(90.0, 0.0, 1.0), [10.0, 21.0]));
        // Facing south-west.
        let s = 0.5f64.sqrt();
        assert!(near(at(225.0, 1.0, 0.0), [10.0 - s, 20.0 - s]));
        let b = bearing_vector(90.0);
        assert!(close3(b, [1.0, 0.0, 0.0]));
    }

    #[test]
    fn ray_hits_a_box_face_with_its_normal() {
        let w = box_at_5(0.0, [2.0, 2.0]);
        let h = w.ray([0.0, 0.0, 0.5], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert!(close(h.distance_m, 4.0), "{h:?}");
        assert!(close3(h.point, [4.0, 0.0, 0.5]));
        assert!(close3(h.normal, [-1.0, 0.0, 0.0]));
        assert_eq!(h.what, HitWhat::Obstacle(0));
        // The direction need not be a unit vector.
        let h = w.ray([0.0, 0.0, 0.5], [3.0, 0.0, 0.0], 100.0).unwrap();
        assert!(close(h.distance_m, 4.0));
        // From above onto the top face.
        let h = w.ray([5.5, 0.2, 3.0], [0.0, 0.0, -1.0], 100.0).unwrap();
        assert!(close(h.distance_m, 2.0));
        assert!(close3(h.normal, [0.0, 0.0, 1.0]));
        // From the north side, going south.
        let h = w.ray([5.0, 4.0, 0.5], [0.0, -1.0, 0.0], 100.0).unwrap();
        assert!(close(h.distance_m, 3.0));
        assert!(close3(h.normal, [0.0, 1.0, 0.0]));
        // Over it, away from it, beyond max_m, a zero direction.
        assert_eq!(w.ray([0.0, 0.0, 1.5], [1.0, 0.0, 0.0], 100.0), None);
        assert_eq!(w.ray([0.0, 0.0, 0.5], [-1.0, 0.0, 0.0], 100.0), None);
        assert_eq!(w.ray([0.0, 0.0, 0.5], [1.0, 0.0, 0.0], 3.9), None);
        assert!(w.ray([0.0, 0.0, 0.5], [1.0, 0.0, 0.0], 4.0).is_some());
        assert_eq!(w.ray([0.0, 0.0, 0.5], [0.0, 0.0, 0.0], 100.0), None);
        // Diagonally onto the top: enters at u = 1 where e = 4.5.
        let h = w.ray([4.0, 0.0, 1.5], [1.0, 0.0, -1.0], 100.0).unwrap();
        assert!(close(h.distance_m, 0.5 * 2f64.sqrt()));
        assert!(close3(h.point, [4.5, 0.0, 1.0]));
        assert!(close3(h.normal, [0.0, 0.0, 1.0]));
    }

    #[test]
    fn ray_hits_a_rotated_box() {
        // Length 4 along bearing 90 (east), width 1: e 3..7, n -0.5..0.5.
        let w = box_at_5(90.0, [4.0, 1.0]);
        let h = w.ray([0.0, 0.0, 0.5], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert!(close(h.distance_m, 3.0), "{h:?}");
        assert!(close3(h.normal, [-1.0, 0.0, 0.0]), "{h:?}");
        let h = w.ray([6.0, -3.0, 0.5], [0.0, 1.0, 0.0], 100.0).unwrap();
        assert!(close(h.distance_m, 2.5));
        assert!(close3(h.normal, [0.0, -1.0, 0.0]));
        assert_eq!(w.ray([7.2, -3.0, 0.5], [0.0, 1.0, 0.0], 100.0), None);
        // Yaw 45: a diamond with its west corner at e = 5 - sqrt 2; its north-west face is
        // the line e - n = 5 - sqrt 2.
        let w = box_at_5(45.0, [2.0, 2.0]);
        let h = w.ray([0.0, 0.5, 0.5], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert!(close(h.distance_m, 5.5 - 2f64.sqrt()), "{h:?}");
        let s = 0.5f64.sqrt();
        assert!(close3(h.normal, [-s, s, 0.0]), "{h:?}");
        let outline = w.outline(0);
        assert_eq!(outline.len(), 4);
        assert!(outline
            .iter()
            .any(|p| close(p[0], 5.0 - 2f64.sqrt()) && close(p[1], 0.0)));
    }

    #[test]
    fn ray_grazing_or_inside_a_box() {
        let w = box_at_5(0.0, [2.0, 2.0]);
        // Along the plane of the north face (n = 1): touches it (the box is closed).
        let h = w.ray([0.0, 1.0, 0.5], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert!(close(h.distance_m, 4.0));
        assert!(close3(h.normal, [-1.0, 0.0, 0.0]));
        // A hair beyond it: a miss.
        assert_eq!(w.ray([0.0, 1.0 + 1e-9, 0.5], [1.0, 0.0, 0.0], 100.0), None);
        // Along the top face.
        assert!(w.ray([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], 100.0).is_some());
        // From inside: distance 0 at the origin, the normal against the ray.
        let h = w.ray([5.2, 0.3, 0.5], [0.0, 1.0, 0.0], 100.0).unwrap();
        assert_eq!(h.distance_m, 0.0);
        assert!(close3(h.point, [5.2, 0.3, 0.5]));
        assert!(close3(h.normal, [0.0, -1.0, 0.0]));
        // From a face outwards: nothing; from a face inwards: 0.
        assert_eq!(w.ray([6.0, 0.0, 0.5], [1.0, 0.0, 0.0], 100.0), None);
        let h = w.ray([4.0, 0.0, 0.5], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert_eq!(h.distance_m, 0.0);
        assert!(close3(h.normal, [-1.0, 0.0, 0.0]));
    }

    #[test]
    fn ray_hits_a_cylinder() {
        let w = one(Obstacle::Cylinder {
            center: [5.0, 0.0],
            radius_m: 1.0,
            height_m: 2.0,
        });
        let h = w.ray([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert!(close(h.distance_m, 4.0));
        assert!(close3(h.normal, [-1.0, 0.0, 0.0]));
        // Off centre: enters where e = 5 - sqrt(1 - 0.6^2) = 4.2.
        let h = w.ray([0.0, 0.6, 1.0], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert!(close(h.distance_m, 4.2), "{h:?}");
        assert!(close3(h.normal, [-0.8, 0.6, 0.0]), "{h:?}");
        // Tangent: touches at (5, 1).
        let h = w.ray([0.0, 1.0, 1.0], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert!(close(h.distance_m, 5.0));
        assert!(close3(h.point, [5.0, 1.0, 1.0]));
        assert!(close3(h.normal, [0.0, 1.0, 0.0]));
        assert_eq!(w.ray([0.0, 1.0 + 1e-6, 1.0], [1.0, 0.0, 0.0], 100.0), None);
        // Finite: over the top misses, down onto the top hits the cap.
        assert_eq!(w.ray([0.0, 0.0, 2.5], [1.0, 0.0, 0.0], 100.0), None);
        let h = w.ray([5.5, 0.0, 4.0], [0.0, 0.0, -1.0], 100.0).unwrap();
        assert!(close(h.distance_m, 2.0));
        assert!(close3(h.normal, [0.0, 0.0, 1.0]));
        // Diagonally down onto the cap: from (3, 0, 4) towards (5, 0, 2).
        let h = w.ray([3.0, 0.0, 4.0], [1.0, 0.0, -1.0], 100.0).unwrap();
        assert!(close(h.distance_m, 2.0 * 2f64.sqrt()), "{h:?}");
        assert!(close3(h.normal, [0.0, 0.0, 1.0]));
        // Diagonally down past the cap's edge onto the side: enters the side at e = 4,
        // u = 1.5 (the cap's edge is at e = 4, u = 2; this ray is there at u = 2.5).
        let h = w.ray([3.0, 0.0, 2.0], [2.0, 0.0, -1.0], 100.0).unwrap();
        assert!(close3(h.point, [4.0, 0.0, 1.5]), "{h:?}");
        assert!(close3(h.normal, [-1.0, 0.0, 0.0]));
        // Inside, and leaving the side outwards.
        let h = w.ray([5.1, 0.2, 0.3], [0.0, 1.0, 0.0], 100.0).unwrap();
        assert_eq!(h.distance_m, 0.0);
        assert!(close3(h.normal, [0.0, -1.0, 0.0]));
        assert_eq!(w.ray([6.0, 0.0, 1.0], [1.0, 0.0, 0.0], 100.0), None);
        assert_eq!(w.ray([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], 3.5), None);
        assert_eq!(w.outline(0).len(), CYLINDER_OUTLINE_SIDES);
        assert!(w
            .outline(0)
            .iter()
            .all(|p| close((p[0] - 5.0).hypot(p[1]), 1.0)));
    }

    #[test]
    fn ray_hits_planar_polygons() {
        // A wall along n = 3, e -2..2, 2 m high.
        let mut w = World::default();
        w.surfaces.push(wall(
            "wall",
            &[
                [-2.0, 3.0, 0.0],
                [2.0, 3.0, 0.0],
                [2.0, 3.0, 2.0],
                [-2.0, 3.0, 2.0],
            ],
        ));
        let h = w.ray([0.0, 0.0, 1.0], [0.0, 1.0, 0.0], 100.0).unwrap();
        assert!(close(h.distance_m, 3.0));
        assert!(close3(h.normal, [0.0, -1.0, 0.0]));
        assert_eq!(h.what, HitWhat::Surface(0));
        // From the other side, the normal turns round.
        let h = w.ray([1.0, 5.0, 1.0], [0.0, -1.0, 0.0], 100.0).unwrap();
        assert!(close(h.distance_m, 2.0));
        assert!(close3(h.normal, [0.0, 1.0, 0.0]));
        // Obliquely: 45 degrees from the north-east.
        let h = w.ray([1.0, 2.0, 1.0], [-1.0, 1.0, 0.0], 100.0).unwrap();
        assert!(close(h.distance_m, 2f64.sqrt()));
        assert!(close3(h.point, [0.0, 3.0, 1.0]));
        // Past its end, over it, along its plane.
        assert_eq!(w.ray([2.5, 0.0, 1.0], [0.0, 1.0, 0.0], 100.0), None);
        assert_eq!(w.ray([0.0, 0.0, 2.5], [0.0, 1.0, 0.0], 100.0), None);
        assert_eq!(w.ray([-5.0, 3.0, 1.0], [1.0, 0.0, 0.0], 100.0), None);
        // A ramp rising 1:1 northwards from n = 2: u = n - 2.
        w.surfaces.push(wall(
            "ramp",
            &[
                [-1.0, 2.0, 0.0],
                [1.0, 2.0, 0.0],
                [1.0, 4.0, 2.0],
                [-1.0, 4.0, 2.0],
            ],
        ));
        let h = w.ray([0.0, 0.0, 0.5], [0.0, 1.0, 0.0], 100.0).unwrap();
        assert!(close(h.distance_m, 2.5), "{h:?}");
        let s = 0.5f64.sqrt();
        assert!(close3(h.normal, [0.0, -s, s]), "{h:?}");
        assert_eq!(h.what, HitWhat::Surface(1));
        // An L-shaped deck at 5.5 m: hit from below in the L, missed in its notch.
        w.surfaces.push(wall(
            "deck",
            &[
                [10.0, 0.0, 5.5],
                [14.0, 0.0, 5.5],
                [14.0, 2.0, 5.5],
                [12.0, 2.0, 5.5],
                [12.0, 4.0, 5.5],
                [10.0, 4.0, 5.5],
            ],
        ));
        let h = w.ray([11.0, 3.0, 0.0], [0.0, 0.0, 1.0], 100.0).unwrap();
        assert!(close(h.distance_m, 5.5));
        assert!(close3(h.normal, [0.0, 0.0, -1.0]));
        assert_eq!(w.ray([13.0, 3.0, 0.0], [0.0, 0.0, 1.0], 100.0), None);
        // Degenerate polygons are never hit.
        let w = World {
            obstacles: vec![],
            surfaces: vec![
                wall("two", &[[0.0, 3.0, 0.0], [1.0, 3.0, 1.0]]),
                wall("line", &[[0.0, 3.0, 0.0], [1.0, 3.0, 1.0], [2.0, 3.0, 2.0]]),
            ],
        };
        assert_eq!(w.ray([0.5, 0.0, 0.5], [0.0, 1.0, 0.0], 100.0), None);
    }

    #[test]
    fn the_nearest_hit_wins_and_the_ground_is_optional() {
        let mut w = box_at_5(0.0, [2.0, 2.0]);
        w.surfaces.push(wall(
            "wall",
            &[
                [3.0, -5.0, 0.0],
                [3.0, 5.0, 0.0],
                [3.0, 5.0, 3.0],
                [3.0, -5.0, 3.0],
            ],
        ));
        let h = w.ray([0.0, 0.0, 0.5], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert_eq!(h.what, HitWhat::Surface(0));
        assert!(close(h.distance_m, 3.0));
        // Behind the wall, the box.
        let h = w.ray([3.5, 0.0, 0.5], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert_eq!(h.what, HitWhat::Obstacle(0));
        assert!(close(h.distance_m, 0.5));
        // Looking down: only with the ground.
        let (o, d) = ([0.0, 0.0, 1.0], [1.0, 0.0, -1.0]);
        assert_eq!(w.ray(o, d, 100.0), None);
        let h = w.ray_with_ground(o, d, 100.0).unwrap();
        assert_eq!(h.what, HitWhat::Ground);
        assert!(close(h.distance_m, 2f64.sqrt()));
        assert!(close3(h.point, [1.0, 0.0, 0.0]));
        assert!(close3(h.normal, [0.0, 0.0, 1.0]));
        assert_eq!(w.ray_with_ground(o, d, 1.4), None);
        assert_eq!(w.ray_with_ground(o, [0.0, 1.0, 0.5], 100.0), None);
        // Level: the wall, not the ground.
        let h = w.ray_with_ground([0.0, 0.0, 0.5], [1.0, 0.0, 0.0], 100.0);
        assert_eq!(h.map(|h| h.what), Some(HitWhat::Surface(0)));
    }

    #[test]
    fn points_in_polygons() {
        let square = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]];
        assert!(point_in_polygon([1.0, 1.0], &square));
        assert!(point_in_polygon([1.999, 0.001], &square));
        assert!(!point_in_polygon([2.001, 1.0], &square));
        assert!(!point_in_polygon([-1.0, 1.0], &square));
        assert!(!point_in_polygon([1.0, 3.0], &square));
        // Clockwise order is the same polygon.
        let mut cw = square;
        cw.reverse();
        assert!(point_in_polygon([1.0, 1.0], &cw));
        // Concave: an L without its upper-right quarter.
        let l = [
            [0.0, 0.0],
            [2.0, 0.0],
            [2.0, 1.0],
            [1.0, 1.0],
            [1.0, 2.0],
            [0.0, 2.0],
        ];
        assert!(point_in_polygon([0.5, 1.5], &l));
        assert!(point_in_polygon([1.5, 0.5], &l));
        assert!(!point_in_polygon([1.5, 1.5], &l));
        // Fewer than three vertices contain nothing.
        assert!(!point_in_polygon([0.0, 0.0], &[[0.0, 0.0], [1.0, 0.0]]));
        assert!(!point_in_polygon([0.0, 0.0], &[]));
        // Edge distances, inside and out; the closing edge counts.
        assert!(close(distance_to_polygon_edge([1.0, 1.0], &square), 1.0));
        assert!(close(distance_to_polygon_edge([1.0, 0.25], &square), 0.25));
        assert!(close(distance_to_polygon_edge([-0.5, 1.0], &square), 0.5));
        assert!(close(
            distance_to_polygon_edge([3.0, 3.0], &square),
            2f64.sqrt()
        ));
        assert!(close(distance_to_polygon_edge([1.5, 1.5], &l), 0.5));
        assert_eq!(distance_to_polygon_edge([0.0, 0.0], &[]), f64::INFINITY);
    }

    /// The robot: 0.4 m ahead of its origin, 0.2 m behind, 0.5 m wide.
    const FP: Footprint = Footprint {
        front_m: 0.4,
        rear_m: 0.2,
        half_width_m: 0.25,
    };

    fn at(e: f64, n: f64, heading_deg: f64) -> Pose {
        Pose { e, n, heading_deg }
    }

    #[test]
    fn clearance_to_boxes() {
        // Length 1 along north at n 1.5..2.5: 1.1 m ahead of the bumper.
        let w = one(Obstacle::Box {
            center: [0.0, 2.0],
            size: [1.0, 2.0],
            yaw_deg: 0.0,
            height_m: 0.1,
        });
        assert!(close(w.clearance_m(&at(0.0, 0.0, 0.0), &FP, 0.5), 1.1));
        // Turned to the east, the robot's side faces it: 1.5 - 0.25.
        assert!(close(w.clearance_m(&at(0.0, 0.0, 90.0), &FP, 0.5), 1.25));
        // Backing towards it (heading south): the rear, 0.2 m.
        assert!(close(w.clearance_m(&at(0.0, 0.0, 180.0), &FP, 0.5), 1.3));
        assert!(!w.collides(&at(0.0, 1.0, 0.0), &FP, 0.5));
        assert!(close(w.clearance_m(&at(0.0, 1.1, 0.0), &FP, 0.5), 0.0));
        assert!(w.collides(&at(0.0, 1.1, 0.0), &FP, 0.5));
        assert!(w.collides(&at(0.0, 2.0, 33.0), &FP, 0.5));
        // A unit box turned 45 degrees at (0, 3): its south corner at n = 3 - sqrt 0.5.
        let w = one(Obstacle::Box {
            center: [0.0, 3.0],
            size: [1.0, 1.0],
            yaw_deg: 45.0,
            height_m: 1.0,
        });
        let d = w.clearance_m(&at(0.0, 0.0, 0.0), &FP, 0.5);
        assert!(close(d, 3.0 - 0.5f64.sqrt() - 0.4), "{d}");
        // The robot turned 45 degrees too: its front-left corner, body (0.4, 0.25), is at
        // 0.15 and 0.65 times sqrt 0.5; the box's south corner is the nearest.
        let s = 0.5f64.sqrt();
        let d = w.clearance_m(&at(0.0, 0.0, 45.0), &FP, 0.5);
        assert!(close(d, (0.15 * s).hypot(3.0 - s - 0.65 * s)), "{d}");
        // Moved onto the robot's axis, 3 m ahead: face to face, 3 - 0.5 - 0.4.
        let ahead = one(Obstacle::Box {
            center: [3.0 * s, 3.0 * s],
            size: [1.0, 1.0],
            yaw_deg: 45.0,
            height_m: 1.0,
        });
        let d = ahead.clearance_m(&at(0.0, 0.0, 45.0), &FP, 0.5);
        assert!(close(d, 2.1), "{d}");
        // A robot's corner inside the box, no vertex of the box inside the robot.
        let d = w.clearance_m(&at(0.0, 3.0 - 0.5f64.sqrt() - 0.35, 0.0), &FP, 0.5);
        assert_eq!(d, 0.0);
        // Nothing at all: infinitely clear.
        assert_eq!(
            World::default().clearance_m(&at(0.0, 0.0, 0.0), &FP, 0.5),
            f64::INFINITY
        );
    }

    #[test]
    fn clearance_to_cylinders() {
        let w = one(Obstacle::Cylinder {
            center: [1.0, 0.0],
            radius_m: 0.3,
            height_m: 1.0,
        });
        // Beside the robot: 1.0 - 0.25 - 0.3.
        assert!(close(w.clearance_m(&at(0.0, 0.0, 0.0), &FP, 0.5), 0.45));
        // Off a corner: from (0.25, 0.4) to (1, 1).
        let w = one(Obstacle::Cylinder {
            center: [1.0, 1.0],
            radius_m: 0.2,
            height_m: 1.0,
        });
        let d = w.clearance_m(&at(0.0, 0.0, 0.0), &FP, 0.5);
        assert!(close(d, 0.75f64.hypot(0.6) - 0.2), "{d}");
        // Straddling the bumper; wholly under the robot.
        let w = one(Obstacle::Cylinder {
            center: [0.0, 0.45],
            radius_m: 0.1,
            height_m: 1.0,
        });
        assert!(w.collides(&at(0.0, 0.0, 0.0), &FP, 0.5));
        let w = one(Obstacle::Cylinder {
            center: [0.0, 0.0],
            radius_m: 0.05,
            height_m: 1.0,
        });
        assert_eq!(w.clearance_m(&at(0.0, 0.0, 0.0), &FP, 0.5), 0.0);
    }

    #[test]
    fn clearance_to_surfaces_below_the_robots_height() {
        // A pier: its face a wall along n = 1 from below the ground up to a deck at 5.5 m,
        // which reaches out over the robot.
        let face = wall(
            "face",
            &[
                [-5.0, 1.0, -1.0],
                [5.0, 1.0, -1.0],
                [5.0, 1.0, 5.5],
                [-5.0, 1.0, 5.5],
            ],
        );
        let deck = wall(
            "deck",
            &[
                [-5.0, -4.0, 5.5],
                [5.0, -4.0, 5.5],
                [5.0, 1.0, 5.5],
                [-5.0, 1.0, 5.5],
            ],
        );
        let pose = at(0.0, 0.0, 0.0);
        let deck_only = World {
            obstacles: vec![],
            surfaces: vec![deck.clone()],
        };
        assert_eq!(deck_only.clearance_m(&pose, &FP, 0.5), f64::INFINITY);
        assert!(!deck_only.collides(&pose, &FP, 0.5));
        let pier = World {
            obstacles: vec![],
            surfaces: vec![deck.clone(), face],
        };
        assert!(close(pier.clearance_m(&pose, &FP, 0.5), 0.6));
        assert!(close(pier.clearance_m(&at(0.0, 0.0, 90.0), &FP, 0.5), 0.75));
        assert!(pier.collides(&at(0.0, 0.7, 0.0), &FP, 0.5));
        // A beam across at 0.3..0.4 m: in the way of a 0.5 m robot, not of a 0.25 m one.
        let beam = World {
            obstacles: vec![],
            surfaces: vec![wall(
                "beam",
                &[
                    [-5.0, 2.0, 0.3],
                    [5.0, 2.0, 0.3],
                    [5.0, 2.0, 0.4],
                    [-5.0, 2.0, 0.4],
                ],
            )],
        };
        assert!(close(beam.clearance_m(&pose, &FP, 0.5), 1.6));
        assert_eq!(beam.clearance_m(&pose, &FP, 0.25), f64::INFINITY);
        // A low shelf over the robot: it is under it.
        let shelf = World {
            obstacles: vec![],
            surfaces: vec![wall(
                "shelf",
                &[
                    [-3.0, -3.0, 0.3],
                    [3.0, -3.0, 0.3],
                    [3.0, 3.0, 0.3],
                    [-3.0, 3.0, 0.3],
                ],
            )],
        };
        assert!(shelf.collides(&pose, &FP, 0.5));
        assert!(!shelf.collides(&pose, &FP, 0.25));
        // A polygon on the ground is ground: a painted area.
        let paint = World {
            obstacles: vec![],
            surfaces: vec![wall(
                "paint",
                &[
                    [-3.0, -3.0, 0.0],
                    [3.0, -3.0, 0.0],
                    [3.0, 3.0, 0.0],
                    [-3.0, 3.0, 0.0],
                ],
            )],
        };
        assert_eq!(paint.clearance_m(&pose, &FP, 0.5), f64::INFINITY);
        // A wall slanting over the robot: only its part below 0.5 m counts. From (-5, 2, 0)
        // it leans south, 1 m per metre of height: at 0.5 m it is at n = 1.5.
        let lean = World {
            obstacles: vec![],
            surfaces: vec![wall(
                "lean",
                &[
                    [-5.0, 2.0, 0.0],
                    [5.0, 2.0, 0.0],
                    [5.0, -1.0, 3.0],
                    [-5.0, -1.0, 3.0],
                ],
            )],
        };
        let d = lean.clearance_m(&pose, &FP, 0.5);
        assert!(close(d, 1.1), "{d}");
        // Outlines seen from above.
        assert_eq!(pier.surface_outline(1).len(), 4);
        assert!(pier.surface_outline(1).iter().all(|p| close(p[1], 1.0)));
        assert!(pier.surface_outline(2).is_empty());
        assert!(pier.outline(0).is_empty());
        let all = pier.outlines();
        assert_eq!(
            all.iter().map(|(w, _)| *w).collect::<Vec<_>>(),
            [HitWhat::Surface(0), HitWhat::Surface(1)]
        );
    }

    #[test]
    fn worlds_read_from_toml() {
        let w: World = toml::from_str(
            r#"
            [[obstacles]]
            kind = "box"
            center = [5.0, 0.0]
            size = [2.0, 1.0]
            yaw_deg = 30.0
            height_m = 1.0

            [[obstacles]]
            kind = "cylinder"
            center = [0.0, 4.0]
            radius_m = 0.2
            height_m = 3.0

            [[surfaces]]
            name = "quay"
            points = [[0, 10, -2], [20, 10, -2], [20, 10, 1], [0, 10, 1]]
            "#,
        )
        .unwrap();
        assert_eq!(w.obstacles.len(), 2);
        assert_eq!(
            w.obstacles[1],
            Obstacle::Cylinder {
                center: [0.0, 4.0],
                radius_m: 0.2,
                height_m: 3.0
            }
        );
        assert_eq!(w.surfaces[0].points[1], [20.0, 10.0, -2.0]);
    }
}
