//! Geodesy for navigation: WGS84 geodetic coordinates and ECEF, the local east-north-up (ENU)
//! tangent plane at an origin, and the horizontal geometry navigation computes in that plane
//! (bearing, distance, cross-track and along-track distance of a leg), with the angle helpers
//! that go with it.
//!
//! Why a tangent plane on WGS84 and not a sphere: the Earth's radius of curvature runs from
//! 6335 km (north-south at the equator) to 6400 km (at the poles), so a spherical formula
//! such as the haversine with R = 6371 km errs against the WGS84 geodesic by up to 0.56 %,
//! 5.6 m at 1 km. The ENU plane through ECEF carries the ellipsoid exactly; what it leaves out
//! is the curvature over the distance itself. A point on the surface at arc length s = R·θ
//! from the origin lies at horizontal distance R·sin θ in the plane, short of the arc by about
//! s³/(6R²): 4 µm at 1 km, 0.5 mm at 5 km, 4.1 mm at 10 km (4.07 to 4.15 mm, by the
//! direction's radius of curvature). Its bearing is the azimuth of the normal section (the
//! plane through the origin's vertical and the point), which differs from the geodesic's
//! initial azimuth by at most e′²·(s/N)²/12 rad, e′² = e²/(1 − e²): 8e-8° at 10 km. Over a
//! robot's legs both are far below what a GPS fix resolves.
//!
//! Angles at the API are degrees, distances and heights metres, all `f64`. Bearings are
//! degrees true, clockwise from north, in [0, 360).
//!
//! Pure: no I/O, no clock; a leaf (it imports nothing of the daemon).

/// WGS84 semi-major axis (equatorial radius), m: a defining constant of the ellipsoid.
pub const WGS84_A: f64 = 6_378_137.0;

/// WGS84 flattening f = (a − b)/a = 1/298.257223563: a defining constant of the ellipsoid.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;

/// WGS84 semi-minor axis (polar radius) b = a·(1 − f), m: 6356752.314245….
pub const WGS84_B: f64 = WGS84_A * (1.0 - WGS84_F);

/// WGS84 first eccentricity squared e² = f·(2 − f) = (a² − b²)/a²: 0.00669437999014….
pub const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// A position on WGS84: geodetic latitude and longitude, degrees, and height above the
/// ellipsoid (not above the geoid or mean sea level), m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geodetic {
    /// Geodetic latitude, degrees, north positive, in [-90, 90].
    pub lat_deg: f64,
    /// Longitude, degrees, east positive.
    pub lon_deg: f64,
    /// Height above the ellipsoid, m.
    pub h_m: f64,
}

/// A position in a local tangent plane ([`EnuFrame`]): east, north and up of its origin, m.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Enu {
    /// East of the origin, m.
    pub e: f64,
    /// North of the origin, m.
    pub n: f64,
    /// Up from the origin, along its ellipsoid normal, m.
    pub u: f64,
}

/// Earth-centred, Earth-fixed (ECEF) coordinates of a geodetic position, m: x towards
/// latitude 0, longitude 0; z towards the north pole; y completing a right-handed frame.
pub fn to_ecef(p: &Geodetic) -> [f64; 3] {
    let (sin_lat, cos_lat) = p.lat_deg.to_radians().sin_cos();
    let (sin_lon, cos_lon) = p.lon_deg.to_radians().sin_cos();
    // Radius of curvature in the prime vertical.
    let n = WGS84_A / (1.0 - WGS84_E2 * sin_lat * sin_lat).sqrt();
    let r = (n + p.h_m) * cos_lat;
    [
        r * cos_lon,
        r * sin_lon,
        (n * (1.0 - WGS84_E2) + p.h_m) * sin_lat,
    ]
}

/// The geodetic position of ECEF coordinates, m (the inverse of [`to_ecef`]); longitude in
/// (-180, 180], 0 on the polar axis.
///
/// Method: the closed form of H. Vermeille, "Direct transformation from geocentric coordinates
/// to geodetic coordinates", Journal of Geodesy 76 (2002) 451–454, exact up to rounding (no
/// iteration, no series), with each of its subtractions arranged to lose no precision and
/// extended inside the evolute (the region within about 43 km of the centre, where the
/// nearest surface point is not unique). Near the surface, poles and equator included, it is
/// good to a few nanometres and about 1e-14°.
pub fn from_ecef(x: [f64; 3]) -> Geodetic {
    let [x, y, z] = x;
    let e2 = WGS84_E2;
    let e4 = e2 * e2;
    let axis = x.hypot(y); // Distance from the polar axis.
    let lon_deg = y.atan2(x).to_degrees();
    let p = (axis / WGS84_A).powi(2);
    let q = (1.0 - e2) * (z / WGS84_A).powi(2);
    let r = (p + q - e4) / 6.0;
    let (lat, h_m) = if q == 0.0 && p <= e4 {
        // In the equatorial plane, inside the evolute: the surface normals through this point
        // come from the two latitudes ±φ with axis = N(φ)·e²·cos φ, i.e.
        // tan²φ = (e⁴ − p)/((1 − e²)·p), and the point lies N(φ)·(1 − e²) below both. The
        // sign of z (of a zero) chooses the hemisphere.
        let lat = ((e4 - p) / (1.0 - e2)).sqrt().atan2(p.sqrt()).copysign(z);
        let n = WGS84_A / (1.0 - e2 * lat.sin().powi(2)).sqrt();
        (lat, -n * (1.0 - e2))
    } else {
        // Vermeille's u is the real root of a cubic, by Cardano: u = r + T + r²/T with
        // T³ = r³ + s ± √(s·(2r³ + s)), where s = e⁴pq/4 (his s times r³, so r = 0 divides
        // nothing). The sign of the root is the one that adds magnitude: the two signs give
        // the same u, one of them through cancellation.
        let s = e4 * p * q / 4.0;
        let r3 = r * r * r;
        let disc = s * (2.0 * r3 + s);
        let u = if disc >= 0.0 {
            let t3 = s + r3;
            let t = (t3 + disc.sqrt().copysign(t3)).cbrt();
            r + t + if t == 0.0 { 0.0 } else { r * r / t }
        } else {
            // Three real roots (only inside the evolute, where r < 0): the trigonometric
            // form, taking the root that does not cancel against r.
            let angle = (-disc).sqrt().atan2(-(s + r3));
            r + 2.0 * r * (angle / 3.0).cos()
        };
        let v = (u * u + e4 * q).sqrt();
        // u + v, which is positive; for u < 0 as e⁴q/(v − u), the same without cancellation.
        let uv = if u < 0.0 { e4 * q / (v - u) } else { u + v };
        // Vermeille's w, kept from going below 0 by rounding in uv − q.
        let w = (e2 * (uv - q) / (2.0 * v)).max(0.0);
        // k = √(uv + w²) − w, without the subtraction.
        let k = uv / ((uv + w * w).sqrt() + w);
        let d = k * axis / (k + e2);
        let lat = z.atan2(d);
        (lat, (k + e2 - 1.0) / k * d.hypot(z))
    };
    Geodetic {
        lat_deg: lat.to_degrees(),
        lon_deg,
        h_m,
    }
}

/// A local tangent plane: the east-north-up frame at an origin, its axes along the origin's
/// east, north and ellipsoid normal, reached through ECEF (so exact on WGS84 at any distance;
/// see the module for what the plane's horizontal geometry leaves out).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnuFrame {
    /// The origin.
    origin: Geodetic,
    /// The origin in ECEF, m.
    origin_ecef: [f64; 3],
    /// Rows: the east, north and up unit vectors in ECEF (ENU-from-ECEF rotation).
    rotation: [[f64; 3]; 3],
}

impl EnuFrame {
    /// The frame at `origin`.
    pub fn new(origin: Geodetic) -> Self {
        let (sin_lat, cos_lat) = origin.lat_deg.to_radians().sin_cos();
        let (sin_lon, cos_lon) = origin.lon_deg.to_radians().sin_cos();
        Self {
            origin,
            origin_ecef: to_ecef(&origin),
            rotation: [
                [-sin_lon, cos_lon, 0.0],
                [-sin_lat * cos_lon, -sin_lat * sin_lon, cos_lat],
                [cos_lat * cos_lon, cos_lat * sin_lon, sin_lat],
            ],
        }
    }

    /// The frame's origin.
    pub fn origin(&self) -> Geodetic {
        self.origin
    }

    /// `p` in this frame.
    pub fn to_enu(&self, p: &Geodetic) -> Enu {
        let x = to_ecef(p);
        let d = [
            x[0] - self.origin_ecef[0],
            x[1] - self.origin_ecef[1],
            x[2] - self.origin_ecef[2],
        ];
        let [e, n, u] = self
            .rotation
            .map(|row| row[0] * d[0] + row[1] * d[1] + row[2] * d[2]);
        Enu { e, n, u }
    }

    /// The geodetic position of `p` in this frame (the inverse of [`EnuFrame::to_enu`]).
    pub fn to_geodetic(&self, p: Enu) -> Geodetic {
        let [east, north, up] = self.rotation;
        let x: [f64; 3] = std::array::from_fn(|i| {
            self.origin_ecef[i] + east[i] * p.e + north[i] * p.n + up[i] * p.u
        });
        from_ecef(x)
    }
}

/// Bearing from `from` to `to` in their ENU plane, degrees true (clockwise from north) in
/// [0, 360); 0 when they coincide horizontally.
pub fn bearing_deg(from: Enu, to: Enu) -> f64 {
    wrap_360((to.e - from.e).atan2(to.n - from.n).to_degrees())
}

/// Horizontal distance from `from` to `to` in their ENU plane, m (up is ignored).
pub fn distance_m(from: Enu, to: Enu) -> f64 {
    (to.e - from.e).hypot(to.n - from.n)
}

/// Signed horizontal distance of `p` from the line through `start` and `end`, m: positive when
/// `p` is to the right of the direction of travel (start to end), negative to the left, 0 on
/// it. 0 for a leg of zero horizontal length, which has no direction.
pub fn cross_track_m(start: Enu, end: Enu, p: Enu) -> f64 {
    let (de, dn) = (end.e - start.e, end.n - start.n);
    let length = de.hypot(dn);
    if length == 0.0 {
        return 0.0;
    }
    // The 2-D cross product leg × (p − start) is positive to the left (east = x, north = y).
    (dn * (p.e - start.e) - de * (p.n - start.n)) / length
}

/// Signed horizontal distance of `p` along the leg from `start` to `end`, m: the projection of
/// `p − start` on the leg's direction; negative before `start`, more than the leg's length past
/// `end`. 0 for a leg of zero horizontal length, which has no direction.
pub fn along_track_m(start: Enu, end: Enu, p: Enu) -> f64 {
    let (de, dn) = (end.e - start.e, end.n - start.n);
    let length = de.hypot(dn);
    if length == 0.0 {
        return 0.0;
    }
    (de * (p.e - start.e) + dn * (p.n - start.n)) / length
}

/// Bearing (degrees true, [0, 360)) and horizontal distance (m) of `to` in the ENU frame at
/// `from`: [`bearing_deg`] and [`distance_m`] from its origin.
pub fn bearing_distance(from: &Geodetic, to: &Geodetic) -> (f64, f64) {
    let to = EnuFrame::new(*from).to_enu(to);
    let origin = Enu::default();
    (bearing_deg(origin, to), distance_m(origin, to))
}

/// `deg` wrapped into [0, 360) (−0 to 0, and never 360 from rounding); NaN for NaN or an
/// infinity.
pub fn wrap_360(deg: f64) -> f64 {
    let wrapped = deg.rem_euclid(360.0);
    // A tiny negative angle rounds up to 360; adding 0 turns −0 into 0.
    if wrapped >= 360.0 {
        0.0
    } else {
        wrapped + 0.0
    }
}

/// The signed smallest turn from `current_deg` to `target_deg`, degrees in (-180, 180]:
/// positive = turn right (clockwise seen from above), 180 for opposite headings. Any finite
/// inputs (negative, beyond 360); NaN when either is NaN or infinite.
///
/// This is ((target − current + 540) mod 360) − 180 with −180 taken as 180, computed without
/// adding 540 (which would round small differences).
pub fn angle_diff_deg(target_deg: f64, current_deg: f64) -> f64 {
    let turn = wrap_360(target_deg - current_deg);
    // Exact: turn and 360 are within a factor of 2 of each other.
    if turn > 180.0 {
        turn - 360.0
    } else {
        turn
    }
}

#[cfg(test)]
mod tests;
