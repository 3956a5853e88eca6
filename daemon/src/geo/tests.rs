use super::*;

fn geodetic(lat_deg: f64, lon_deg: f64, h_m: f64) -> Geodetic {
    Geodetic {
        lat_deg,
        lon_deg,
        h_m,
    }
}

fn enu(e: f64, n: f64) -> Enu {
    Enu { e, n, u: 0.0 }
}

fn assert_close(what: &str, got: f64, want: f64, tolerance: f64) {
    assert!(
        (got - want).abs() <= tolerance,
        "{what}: got {got}, want {want} ± {tolerance} (off by {})",
        got - want
    );
}

fn assert_ecef(got: [f64; 3], want: [f64; 3], tolerance_m: f64) {
    for axis in 0..3 {
        assert_close(&format!("ECEF {axis}"), got[axis], want[axis], tolerance_m);
    }
}

/// Latitude and height within 1e-9° and 1e-6 m; longitude too, unless on the axis.
fn assert_geodetic(got: Geodetic, want: Geodetic) {
    assert_close("latitude", got.lat_deg, want.lat_deg, 1e-9);
    if want.lat_deg.abs() != 90.0 {
        assert_close(
            "longitude",
            angle_diff_deg(got.lon_deg, want.lon_deg),
            0.0,
            1e-9,
        );
    }
    assert_close("height", got.h_m, want.h_m, 1e-6);
}

/// Reference pairs: (lat1, lon1, lat2, lon2) in degrees, then the geodesic's length s12 (m)
/// and initial azimuth azi1 (degrees, wrapped to [0, 360)), computed with GeographicLib's
/// `Geodesic.WGS84.Inverse(lat1, lon1, lat2, lon2)` (Python geographiclib 2.1). Each second
/// point came from `Geodesic.WGS84.Direct` at a chosen azimuth and 100 m, 1 km, 5 km or 10 km,
/// rounded to 1e-9° (0.1 mm); s12 and azi1 are of the rounded points. The sixth pair crosses
/// the antimeridian due east (179.99 to -179.99 at 37°), the seventh crosses it at 10 km; the
/// fourth and fifth head just west and east of north.
const GEODESICS: [(f64, f64, f64, f64, f64, f64); 14] = [
    (
        0.0,
        0.0,
        0.000639486,
        0.000635205,
        100.00002988138071,
        44.99999829714319,
    ),
    (
        37.0,
        -122.0,
        36.995494188,
        -121.990271227,
        1000.0000119465258,
        119.99999661691574,
    ),
    (
        -45.0,
        170.0,
        -45.042276086,
        169.97829514,
        5000.000022202163,
        199.9999995202664,
    ),
    (
        60.0,
        10.0,
        60.088388828,
        9.968796995,
        9999.999949921492,
        349.99999983063947,
    ),
    (
        70.0,
        25.0,
        70.088268189,
        25.045666842,
        9999.999986820781,
        10.000000049528955,
    ),
    (
        37.0,
        179.99,
        37.0,
        -179.99,
        1780.2334312799892,
        89.99398184972934,
    ),
    (
        -45.0,
        179.95,
        -44.984306275,
        -179.925132667,
        9999.99999910804,
        80.00000019306813,
    ),
    (0.0, -60.0, 0.090436947, -60.0, 10000.000005433349, 0.0),
    (45.0, 7.0, 44.991001667, 7.0, 999.9999488889969, 180.0),
    (
        70.0,
        -150.0,
        69.999951878,
        -150.130935983,
        5000.00000506902,
        270.0000003249992,
    ),
    (
        -45.0,
        -70.0,
        -45.063592157,
        -69.910219572,
        9999.999975421699,
        135.00000013757136,
    ),
    (
        37.0,
        140.0,
        36.999946835,
        140.112344765,
        9999.99998405174,
        89.99999985307734,
    ),
    (
        60.0,
        -3.0,
        59.999844127,
        -2.99823512,
        100.00000105011755,
        100.00002081938615,
    ),
    (0.0, 30.0, 0.009043695, 30.0, 1000.0000254597663, 0.0),
];

#[test]
fn wgs84_derived_constants_are_the_published_ones() {
    assert_close("b", WGS84_B, 6_356_752.314_245, 1e-6);
    // Published to 14 decimals (NIMA TR8350.2: 6.69437999014e-3).
    assert_close("e²", WGS84_E2, 0.006_694_379_990_14, 5e-15);
}

#[test]
fn ecef_of_points_on_the_axes() {
    assert_ecef(to_ecef(&geodetic(0.0, 0.0, 0.0)), [WGS84_A, 0.0, 0.0], 1e-9);
    assert_ecef(
        to_ecef(&geodetic(0.0, 90.0, 0.0)),
        [0.0, WGS84_A, 0.0],
        1e-9,
    );
    assert_ecef(
        to_ecef(&geodetic(0.0, 180.0, 10.0)),
        [-WGS84_A - 10.0, 0.0, 0.0],
        1e-9,
    );
    assert_ecef(
        to_ecef(&geodetic(0.0, -90.0, -100.0)),
        [0.0, -WGS84_A + 100.0, 0.0],
        1e-9,
    );
    assert_ecef(
        to_ecef(&geodetic(90.0, 0.0, 0.0)),
        [0.0, 0.0, 6_356_752.314_245],
        1e-6,
    );
    assert_ecef(
        to_ecef(&geodetic(-90.0, 33.0, 100.0)),
        [0.0, 0.0, -6_356_752.314_245 - 100.0],
        1e-6,
    );
}

#[test]
fn ecef_of_a_surface_point_lies_on_the_ellipse_with_its_normal_at_the_latitude() {
    // Independent of the formula: the meridian ellipse x²/a² + z²/b² = 1, and its normal
    // (x/a², z/b²) is inclined at the geodetic latitude.
    for lat_deg in [1.0, 37.0, 45.0, -60.0, 89.0] {
        let [x, y, z] = to_ecef(&geodetic(lat_deg, 0.0, 0.0));
        assert_eq!(y, 0.0);
        let on_ellipse = (x / WGS84_A).powi(2) + (z / WGS84_B).powi(2);
        assert_close("on the ellipse", on_ellipse, 1.0, 1e-15);
        let normal = (z / (WGS84_B * WGS84_B))
            .atan2(x / (WGS84_A * WGS84_A))
            .to_degrees();
        assert_close("normal", normal, lat_deg, 1e-12);
    }
}

#[test]
fn ecef_round_trips() {
    for lat_deg in [
        0.0, 45.0, -45.0, 37.5, 60.0, -70.0, 89.9999, -89.9999, 90.0, -90.0,
    ] {
        for lon_deg in [0.0, 10.0, -122.4, 179.99, -179.99, 180.0 - 1e-12] {
            for h_m in [-100.0, 0.0, 10_000.0] {
                let p = geodetic(lat_deg, lon_deg, h_m);
                assert_geodetic(from_ecef(to_ecef(&p)), p);
            }
        }
    }
}

#[test]
fn from_ecef_on_the_axes_and_deep_inside() {
    assert_geodetic(
        from_ecef([WGS84_A + 3.0, 0.0, 0.0]),
        geodetic(0.0, 0.0, 3.0),
    );
    assert_geodetic(from_ecef([0.0, -WGS84_A, 0.0]), geodetic(0.0, -90.0, 0.0));
    assert_geodetic(
        from_ecef([0.0, 0.0, WGS84_B + 5.0]),
        geodetic(90.0, 0.0, 5.0),
    );
    assert_geodetic(from_ecef([0.0, 0.0, -WGS84_B]), geodetic(-90.0, 0.0, 0.0));
    // The centre is b below either pole (the nearest surface points), the north one chosen.
    assert_geodetic(from_ecef([0.0, 0.0, 0.0]), geodetic(90.0, 0.0, -WGS84_B));
    // Inside the evolute (within a·e² ≈ 42.7 km of the centre) and around it, on the
    // equatorial plane and off it: each answer is a surface normal through the point.
    for x in [
        [20_000.0, 0.0, 0.0],
        [0.0, -42_000.0, -0.0],
        [30_000.0, 30_000.0, 0.0],
        [10_000.0, 0.0, 10_000.0],
        [0.0, 0.0, 30_000.0],
        [50_000.0, 0.0, 1.0],
        [1e6, -2e6, 3e6],
    ] {
        let p = from_ecef(x);
        assert!(p.h_m < 0.0, "{p:?}");
        assert_ecef(to_ecef(&p), x, 1e-6);
    }
}

#[test]
fn enu_axes_point_east_north_and_up() {
    let frame = EnuFrame::new(geodetic(37.0, -122.0, 20.0));
    assert_eq!(frame.origin(), geodetic(37.0, -122.0, 20.0));
    let at_origin = frame.to_enu(&geodetic(37.0, -122.0, 20.0));
    assert_eq!(at_origin, Enu::default());
    let above = frame.to_enu(&geodetic(37.0, -122.0, 120.0));
    assert_close("above e", above.e, 0.0, 1e-8);
    assert_close("above n", above.n, 0.0, 1e-8);
    assert_close("above u", above.u, 100.0, 1e-9);
    let north = frame.to_enu(&geodetic(37.001, -122.0, 20.0));
    assert!(north.n > 100.0 && north.e.abs() < 1e-8, "{north:?}");
    let east = frame.to_enu(&geodetic(37.0, -121.999, 20.0));
    assert!(east.e > 80.0 && east.n > 0.0 && east.n < 1e-3, "{east:?}");
    // Both drop below the plane by about d²/(2R).
    assert!(north.u < 0.0 && east.u < 0.0);
}

#[test]
fn enu_round_trips() {
    for origin in [
        geodetic(0.0, 0.0, 0.0),
        geodetic(37.0, -122.0, 20.0),
        geodetic(-45.0, 179.99, -100.0),
        geodetic(89.9999, 45.0, 10_000.0),
    ] {
        let frame = EnuFrame::new(origin);
        for (de, dn, h_m) in [
            (0.0, 0.0, 0.0),
            (0.001, 0.00005, 3.0),
            (-0.05, -0.05, -100.0),
            (0.09, -0.02, 10_000.0),
        ] {
            let p = geodetic(origin.lat_deg + dn, origin.lon_deg + de, h_m);
            let back = frame.to_geodetic(frame.to_enu(&p));
            assert_geodetic(back, geodetic(p.lat_deg, p.lon_deg, h_m));
        }
        let q = Enu {
            e: 1234.5,
            n: -678.9,
            u: 10.0,
        };
        let there = frame.to_enu(&frame.to_geodetic(q));
        assert_close("e", there.e, q.e, 1e-6);
        assert_close("n", there.n, q.n, 1e-6);
        assert_close("u", there.u, q.u, 1e-6);
    }
}

/// Radius of curvature of the ellipsoid's normal section at `lat_deg` in azimuth `azi_deg`
/// (Euler: 1/R = cos²α/M + sin²α/N), m.
fn radius_of_curvature(lat_deg: f64, azi_deg: f64) -> f64 {
    let w2 = 1.0 - WGS84_E2 * lat_deg.to_radians().sin().powi(2);
    let n = WGS84_A / w2.sqrt();
    let m = WGS84_A * (1.0 - WGS84_E2) / (w2 * w2.sqrt());
    let (sin_azi, cos_azi) = azi_deg.to_radians().sin_cos();
    1.0 / (cos_azi * cos_azi / m + sin_azi * sin_azi / n)
}

#[test]
fn enu_bearing_and_distance_match_geographiclib() {
    let (mut worst_distance_m, mut worst_bearing_deg) = (0.0_f64, 0.0_f64);
    for (lat1, lon1, lat2, lon2, s12, azi1) in GEODESICS {
        let (bearing, distance) =
            bearing_distance(&geodetic(lat1, lon1, 0.0), &geodetic(lat2, lon2, 0.0));
        let what = format!("({lat1}, {lon1}) to ({lat2}, {lon2})");
        // The plane's horizontal distance is the chord's, short of the arc by s³/(6R²) (4.1
        // mm at 10 km) for R the radius of curvature along the way: within 1 cm, and within
        // 1 µm of that theory (the terms it leaves out are of order e²·s/R of it: 0.04 µm at
        // 10 km).
        let short = s12 - distance;
        assert!(short.abs() < 0.01, "{what}: {distance} m, s12 {s12} m");
        let theory = s12.powi(3) / (6.0 * radius_of_curvature(lat1, azi1).powi(2));
        assert_close(&format!("{what}: short of s12"), short, theory, 1e-6);
        worst_distance_m = worst_distance_m.max(short.abs());
        // The plane's bearing is the azimuth of the normal section through the second point,
        // not the geodesic's, which leaves the origin at most e′²·(s/N)²/12 rad away (for
        // e′² = e²/(1 − e²): 7.9e-8° at 10 km, 8e-12° at 100 m). Tolerance: that bound at
        // the pair's length, plus 10 nm of rounding across it (ECEF coordinates of 6.4e6 m
        // carry about 1 nm each; at 100 m that is what dominates, some 1e-9°).
        let e2_prime = WGS84_E2 / (1.0 - WGS84_E2);
        let bound_deg = (e2_prime * (s12 / WGS84_A).powi(2) / 12.0 + 1e-8 / s12).to_degrees();
        let off = angle_diff_deg(bearing, azi1);
        assert!(
            off.abs() <= bound_deg,
            "{what}: bearing {bearing}, azi1 {azi1}, off {off} > {bound_deg}"
        );
        assert!((0.0..360.0).contains(&bearing), "{what}: {bearing}");
        worst_bearing_deg = worst_bearing_deg.max(off.abs());
    }
    // At 10 km the distance is short by a few mm (the bound above is 1 cm), the bearing
    // off by under 1e-7°.
    assert!(
        worst_distance_m > 0.004 && worst_distance_m < 0.0045,
        "{worst_distance_m}"
    );
    assert!(worst_bearing_deg < 1e-7, "{worst_bearing_deg}");
}

#[test]
fn a_sphere_errs_by_metres_where_the_ellipsoid_does_not() {
    // 1 km due north at the equator, where the meridian's radius of curvature (6335 km) is
    // furthest from a sphere's 6371 km.
    let (lat1, lon1, lat2, lon2, s12, _) = GEODESICS[13];
    let haversine = |lat1: f64, lon1: f64, lat2: f64, lon2: f64| {
        let (phi1, phi2) = (lat1.to_radians(), lat2.to_radians());
        let dphi = phi2 - phi1;
        let dlambda = (lon2 - lon1).to_radians();
        let h =
            (dphi / 2.0).sin().powi(2) + phi1.cos() * phi2.cos() * (dlambda / 2.0).sin().powi(2);
        2.0 * 6_371_000.0 * h.sqrt().asin()
    };
    let sphere = haversine(lat1, lon1, lat2, lon2);
    assert!(sphere - s12 > 5.0, "haversine {sphere} m, s12 {s12} m");
    let (_, ours) = bearing_distance(&geodetic(lat1, lon1, 0.0), &geodetic(lat2, lon2, 0.0));
    assert!((ours - s12).abs() < 0.01, "ENU {ours} m, s12 {s12} m");
}

#[test]
fn bearing_and_distance_in_the_plane() {
    let o = enu(10.0, -20.0);
    assert_eq!(bearing_deg(o, enu(10.0, 0.0)), 0.0);
    assert_eq!(bearing_deg(o, enu(30.0, -20.0)), 90.0);
    assert_eq!(bearing_deg(o, enu(10.0, -40.0)), 180.0);
    assert_eq!(bearing_deg(o, enu(-10.0, -20.0)), 270.0);
    assert_close("north-west", bearing_deg(o, enu(0.0, -10.0)), 315.0, 1e-12);
    assert_eq!(bearing_deg(o, o), 0.0);
    // Just west of north: below 360, never 360.
    let b = bearing_deg(enu(0.0, 0.0), enu(-1e-300, 1.0));
    assert!((0.0..360.0).contains(&b), "{b}");
    // Horizontal: up is ignored.
    let high = Enu {
        e: 13.0,
        n: -16.0,
        u: 500.0,
    };
    assert_eq!(distance_m(o, high), 5.0);
    assert_eq!(distance_m(high, o), 5.0);
    assert_eq!(distance_m(o, o), 0.0);
}

#[test]
fn cross_track_is_positive_right_of_the_leg() {
    // Northward leg: east is right.
    let (start, end) = (enu(0.0, 0.0), enu(0.0, 100.0));
    assert_eq!(cross_track_m(start, end, enu(5.0, 50.0)), 5.0);
    assert_eq!(cross_track_m(start, end, enu(-5.0, 50.0)), -5.0);
    assert_eq!(cross_track_m(start, end, enu(0.0, 30.0)), 0.0);
    assert_eq!(cross_track_m(start, end, enu(3.0, 150.0)), 3.0);
    // Westward leg: north is right.
    let west = enu(-100.0, 0.0);
    assert_eq!(cross_track_m(start, west, enu(-50.0, 10.0)), 10.0);
    assert_eq!(cross_track_m(start, west, enu(-50.0, -10.0)), -10.0);
    // North-east leg: a point south-east of it is right, north-west left.
    let (ne_start, ne_end) = (enu(10.0, 10.0), enu(20.0, 20.0));
    let half_diagonal = 50.0_f64.sqrt();
    assert_close(
        "right",
        cross_track_m(ne_start, ne_end, enu(20.0, 10.0)),
        half_diagonal,
        1e-12,
    );
    assert_close(
        "left",
        cross_track_m(ne_start, ne_end, enu(10.0, 20.0)),
        -half_diagonal,
        1e-12,
    );
    // Up is ignored.
    let above = Enu {
        e: 5.0,
        n: 50.0,
        u: 40.0,
    };
    assert_eq!(cross_track_m(start, end, above), 5.0);
    // A leg of no length has no side.
    assert_eq!(cross_track_m(start, start, enu(5.0, 50.0)), 0.0);
    let point_leg = Enu {
        e: 0.0,
        n: 0.0,
        u: 7.0,
    };
    assert_eq!(cross_track_m(start, point_leg, enu(5.0, 5.0)), 0.0);
}

#[test]
fn along_track_projects_on_the_leg() {
    let (start, end) = (enu(0.0, 0.0), enu(0.0, 100.0));
    assert_eq!(along_track_m(start, end, enu(5.0, 50.0)), 50.0);
    assert_eq!(along_track_m(start, end, enu(-5.0, 0.0)), 0.0);
    assert_eq!(along_track_m(start, end, enu(0.0, -20.0)), -20.0);
    let past = along_track_m(start, end, enu(2.0, 150.0));
    assert!(past > distance_m(start, end), "{past}");
    assert_eq!(past, 150.0);
    let (ne_start, ne_end) = (enu(10.0, 10.0), enu(20.0, 20.0));
    assert_close(
        "diagonal",
        along_track_m(ne_start, ne_end, enu(20.0, 10.0)),
        50.0_f64.sqrt(),
        1e-12,
    );
    assert_eq!(along_track_m(start, start, enu(5.0, 50.0)), 0.0);
}

#[test]
fn wrap_360_into_0_to_360() {
    assert_eq!(wrap_360(0.0), 0.0);
    assert_eq!(wrap_360(359.5), 359.5);
    assert_eq!(wrap_360(360.0), 0.0);
    assert_eq!(wrap_360(-10.0), 350.0);
    assert_eq!(wrap_360(370.0), 10.0);
    assert_eq!(wrap_360(720.0), 0.0);
    assert_eq!(wrap_360(-725.0), 355.0);
    // −0 is 0, and a tiny negative angle is 0 rather than the 360 it rounds to.
    assert!(wrap_360(-0.0).is_sign_positive());
    assert_eq!(wrap_360(-1e-20), 0.0);
    assert!(wrap_360(f64::NAN).is_nan());
    assert!(wrap_360(f64::INFINITY).is_nan());
}

#[test]
fn angle_diff_takes_the_smallest_turn_right_positive() {
    assert_eq!(angle_diff_deg(10.0, 350.0), 20.0);
    assert_eq!(angle_diff_deg(350.0, 10.0), -20.0);
    assert_eq!(angle_diff_deg(90.0, 90.0), 0.0);
    assert_eq!(angle_diff_deg(90.0, 0.0), 90.0);
    assert_eq!(angle_diff_deg(0.0, 90.0), -90.0);
    // Opposite headings: 180 either way, never -180.
    assert_eq!(angle_diff_deg(180.0, 0.0), 180.0);
    assert_eq!(angle_diff_deg(0.0, 180.0), 180.0);
    assert_eq!(angle_diff_deg(-90.0, 90.0), 180.0);
    // Inputs outside [0, 360).
    assert_eq!(angle_diff_deg(-10.0, 10.0), -20.0);
    assert_eq!(angle_diff_deg(370.0, -10.0), 20.0);
    assert_eq!(angle_diff_deg(-10.0, 370.0), -20.0);
    assert_eq!(angle_diff_deg(720.0, 0.0), 0.0);
    assert_eq!(angle_diff_deg(0.0, 720.0), 0.0);
    assert_eq!(angle_diff_deg(725.0, -725.0), 10.0);
    assert_close("small", angle_diff_deg(1e-9, 0.0), 1e-9, 1e-20);
    assert!(angle_diff_deg(f64::NAN, 0.0).is_nan());
    assert!(angle_diff_deg(0.0, f64::NAN).is_nan());
}
