use umbra_msg::control::{command, status};
use umbra_msg::{guidance_command as cmd, guidance_reason as why, heading_source};
use umbra_msg::{obstacle_flags, obstacle_level, reason, GpsFix, ObstacleSector, ObstacleState};

use super::config::{GuidanceSection, RouteSection, SonarFallback, WaypointEntry};
use super::*;
use crate::geo::{Enu, EnuFrame, Geodetic};
use crate::gps::epoch::WaypointId;

const S: u64 = 1_000_000_000;

fn origin() -> Geodetic {
    Geodetic {
        lat_deg: 52.0,
        lon_deg: 4.0,
        h_m: 0.0,
    }
}

/// The point `e` m east and `n` m north of [`origin`].
fn at(e: f64, n: f64) -> Geodetic {
    EnuFrame::new(origin()).to_geodetic(Enu { e, n, u: 0.0 })
}

fn waypoint(name: &str, p: Geodetic, radius_m: Option<f64>) -> WaypointEntry {
    WaypointEntry {
        lat: p.lat_deg,
        lon: p.lon_deg,
        name: name.to_string(),
        radius_m,
    }
}

fn nav(waypoints: Vec<WaypointEntry>, sonar: bool) -> Nav {
    nav_with(waypoints, sonar, GuidanceSection::default())
}

fn nav_with(waypoints: Vec<WaypointEntry>, sonar: bool, guidance: GuidanceSection) -> Nav {
    let route = RouteSection {
        follow_receiver: false,
        waypoint: waypoints,
    };
    route.validate().unwrap();
    Nav::new(&route, &guidance, sonar)
}

/// A usable fix at `p` at time `t` with true heading `heading` (NaN: none).
fn fix(t: u64, p: Geodetic, heading: f64) -> GpsFix {
    let mut f = GpsFix::default();
    f.header.mono_ns = t;
    f.fix_mono_ns = t;
    f.usable = 1;
    f.unusable_reason = reason::NONE;
    f.mode = umbra_msg::fix_mode::FIX_3D;
    f.lat_deg = p.lat_deg;
    f.lon_deg = p.lon_deg;
    f.heading_true_deg = heading;
    f
}

fn clear_view(t: u64) -> ObstacleState {
    let mut s = ObstacleState::default();
    s.header.mono_ns = t;
    for sector in &mut s.sectors {
        *sector = ObstacleSector {
            sensors_mask: 1,
            usable_mask: 1,
            ..ObstacleSector::default()
        };
    }
    s
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn no_route_and_a_first_sample_that_says_so() {
    let mut n = nav(vec![], false);
    let g = n.start(5);
    assert_eq!(
        (g.command, g.reason, g.speed_mps),
        (cmd::NO_ROUTE, why::NONE, 0.0)
    );
    assert_eq!((g.waypoint_index, g.waypoint_count), (-1, 0));
    assert_eq!(g.header.mono_ns, 5);
}

#[test]
fn across_north_the_turn_is_the_short_way() {
    // Waypoint 1 km away at a bearing of 10 degrees; heading 350: turn right by 20.
    let (s, c) = 10f64.to_radians().sin_cos();
    let target = at(1000.0 * s, 1000.0 * c);
    let mut n = nav(vec![waypoint("north", target, None)], false);
    let g = n.gps(&fix(S, origin(), 350.0), None);
    assert_eq!(g.command, cmd::RIGHT, "{g:?}");
    assert!(close(g.bearing_deg, 10.0, 1e-6), "{}", g.bearing_deg);
    assert!(close(g.distance_m, 1000.0, 1e-3), "{}", g.distance_m);
    assert!(
        close(g.heading_error_deg, 20.0, 1e-6),
        "{}",
        g.heading_error_deg
    );
    assert!(close(g.turn_rate_dps, 30.0, 1e-6));
    assert_eq!(
        (g.heading_deg, g.heading_source),
        (350.0, heading_source::HDG)
    );
    assert_eq!(g.reason, why::NONE);
    assert_eq!(fixed_name(&g), "north");

    // Heading 10 toward a waypoint at 350: left by 20.
    let (s, c) = 350f64.to_radians().sin_cos();
    let mut n = nav(vec![waypoint("", at(1000.0 * s, 1000.0 * c), None)], false);
    let g = n.gps(&fix(S, origin(), 10.0), None);
    assert_eq!(g.command, cmd::LEFT);
    assert!(close(g.heading_error_deg, -20.0, 1e-6));
    assert!(close(g.turn_rate_dps, -30.0, 1e-6));
}

fn fixed_name(g: &Guidance) -> String {
    umbra_msg::fixed_str(&g.waypoint_name).into_owned()
}

#[test]
fn small_errors_inside_the_dead_band_drive_forward() {
    let mut n = nav(vec![waypoint("a", at(0.0, 500.0), None)], false);
    let g = n.gps(&fix(S, origin(), 356.0), None);
    assert_eq!((g.command, g.turn_rate_dps), (cmd::FORWARD, 0.0));
    assert!(close(g.speed_mps, 4f64.to_radians().cos(), 1e-9));
}

#[test]
fn arrival_inside_the_radius_advances_and_the_last_is_arrived() {
    let mut n = nav(
        vec![
            waypoint("a", at(0.0, 10.0), Some(1.0)),
            waypoint("b", at(10.0, 10.0), Some(1.0)),
        ],
        false,
    );
    let g = n.gps(&fix(S, origin(), 0.0), None);
    assert_eq!((g.waypoint_index, g.waypoint_count), (0, 2));
    let g = n.gps(&fix(2 * S, at(0.2, 9.3), 0.0), None);
    assert_eq!(g.waypoint_index, 1, "inside a's radius: on to b");
    assert_eq!(fixed_name(&g), "b");
    assert!(
        close(g.bearing_deg, 9.8f64.atan2(0.7).to_degrees(), 1e-3),
        "{}",
        g.bearing_deg
    );
    let g = n.gps(&fix(3 * S, at(9.5, 10.0), 90.0), None);
    assert_eq!((g.command, g.reason), (cmd::ARRIVED, why::ROUTE_DONE));
    assert_eq!((g.speed_mps, g.turn_rate_dps), (0.0, 0.0));
    assert_eq!(g.waypoint_index, -1);
}

#[test]
fn passing_the_finish_line_reaches_a_waypoint_the_radius_missed() {
    let route = vec![
        waypoint("a", at(0.0, 20.0), Some(1.0)),
        waypoint("b", at(0.0, 40.0), Some(1.0)),
    ];
    let mut n = nav(route.clone(), false);
    n.gps(&fix(S, origin(), 0.0), None);
    // 3 m to the side of a, 0.5 m past its line.
    let g = n.gps(&fix(2 * S, at(3.0, 20.5), 0.0), None);
    assert_eq!(g.waypoint_index, 1, "{g:?}");
    // Without the finish line, the robot must go back to a.
    let mut n = nav_with(
        route,
        false,
        GuidanceSection {
            finish_line: false,
            ..GuidanceSection::default()
        },
    );
    n.gps(&fix(S, origin(), 0.0), None);
    let g = n.gps(&fix(2 * S, at(3.0, 20.5), 0.0), None);
    assert_eq!(g.waypoint_index, 0);
    assert!(g.bearing_deg > 180.0, "behind: {}", g.bearing_deg);
}

#[test]
fn cross_track_is_positive_right_of_the_leg_and_steering_converges_on_it() {
    let mut n = nav(vec![waypoint("a", at(0.0, 100.0), None)], false);
    n.gps(&fix(S, origin(), 0.0), None);
    // 2 m right (east) of the leg, heading along it: turn left toward the leg.
    let g = n.gps(&fix(2 * S, at(2.0, 10.0), 0.0), None);
    assert!(close(g.cross_track_m, 2.0, 1e-3), "{}", g.cross_track_m);
    assert_eq!(g.command, cmd::LEFT);
    // The course aims 3 m ahead on the leg: atan(2/3), not the waypoint's bearing.
    assert!(close(
        g.heading_error_deg,
        -(2f64.atan2(3.0).to_degrees()),
        0.05
    ));
    assert!(g.bearing_deg > 358.0, "{}", g.bearing_deg);
}

#[test]
fn never_steers_on_a_stale_or_unusable_position() {
    let mut n = nav(vec![waypoint("a", at(0.0, 100.0), None)], false);
    let mut nofix = GpsFix::default();
    nofix.header.mono_ns = S;
    let g = n.gps(&nofix, None);
    assert_eq!((g.command, g.reason), (cmd::STOP, why::NO_POSITION));
    assert_eq!(g.waypoint_index, 0);
    assert!(g.bearing_deg.is_nan() && g.distance_m.is_nan());
    let g = n.gps(&fix(2 * S, origin(), 0.0), None);
    assert_eq!(g.command, cmd::FORWARD);
    // The gate's stale republication.
    let mut stale = fix(2 * S, origin(), 0.0);
    stale.header.mono_ns = 5 * S;
    stale.usable = 0;
    stale.unusable_reason = reason::STALE;
    let g = n.gps(&stale, None);
    assert_eq!(
        (g.command, g.reason, g.speed_mps),
        (cmd::STOP, why::STALE_POSITION, 0.0)
    );
    assert_eq!(g.fix_mono_ns, 0);
    // Fresh again, then an obstacle update later than max_fix_age_s after it.
    let mut n = nav(vec![waypoint("a", at(0.0, 100.0), None)], true);
    n.gps(&fix(S, origin(), 0.0), None);
    let g = n.obstacles(&clear_view(2 * S));
    assert_eq!(g.command, cmd::FORWARD);
    let g = n.obstacles(&clear_view(3 * S + 1));
    assert_eq!((g.command, g.reason), (cmd::STOP, why::STALE_POSITION));
    assert_eq!(g.fix_mono_ns, S, "the position's time is still said");
}

#[test]
fn no_true_heading_is_a_stop() {
    let mut n = nav(vec![waypoint("a", at(0.0, 100.0), None)], false);
    let g = n.gps(&fix(S, origin(), f64::NAN), None);
    assert_eq!((g.command, g.reason), (cmd::STOP, why::NO_HEADING));
    assert_eq!(g.heading_source, heading_source::NONE);
    assert!(close(g.distance_m, 100.0, 1e-3), "geometry is still said");
    // Moving fast enough: course over ground.
    let mut f = fix(2 * S, origin(), f64::NAN);
    f.speed_mps = 1.0;
    f.track_deg = 10.0;
    let g = n.gps(&f, None);
    assert_eq!(
        (g.command, g.heading_source),
        (cmd::LEFT, heading_source::COG)
    );
    // A magnetic heading with a configured declination (west: subtract).
    let mut n = nav_with(
        vec![waypoint("a", at(0.0, 100.0), None)],
        false,
        GuidanceSection {
            declination_deg: Some(-2.0),
            ..GuidanceSection::default()
        },
    );
    let mut f = fix(S, origin(), f64::NAN);
    f.heading_mag_deg = 12.0;
    let g = n.gps(&f, None);
    assert_eq!(
        (g.heading_deg, g.heading_source),
        (10.0, heading_source::HDG)
    );
}

#[test]
fn obstacles_stop_and_avoid_and_a_blind_array_is_never_clear() {
    let route = vec![waypoint("a", at(0.0, 100.0), None)];
    let mut n = nav(route.clone(), true);
    let g = n.gps(&fix(S, origin(), 0.0), None);
    assert_eq!(
        (g.command, g.reason),
        (cmd::STOP, why::SONAR_BLIND),
        "no picture yet"
    );
    let g = n.obstacles(&clear_view(S));
    assert_eq!(g.command, cmd::FORWARD);
    let mut near = clear_view(S + 1);
    near.sectors[1].nearest_m = 0.3;
    near.sectors[1].level = obstacle_level::STOP;
    let g = n.obstacles(&near);
    assert_eq!(
        (g.command, g.reason, g.speed_mps),
        (cmd::STOP, why::OBSTACLE_STOP, 0.0)
    );
    let mut caution = clear_view(S + 2);
    caution.sectors[0].nearest_m = 0.8;
    caution.sectors[0].level = obstacle_level::CAUTION;
    let g = n.obstacles(&caution);
    assert_eq!(
        (g.command, g.reason),
        (cmd::AVOID_RIGHT, why::OBSTACLE_CAUTION)
    );
    assert!(g.turn_rate_dps > 0.0);
    // Blind: stop (default) or slow.
    let mut blind = clear_view(S + 3);
    blind.sectors[2].blind = 1;
    blind.flags = obstacle_flags::BLIND;
    let mut n = nav(route.clone(), true);
    n.gps(&fix(S, origin(), 0.0), None);
    let g = n.obstacles(&blind);
    assert_eq!((g.command, g.reason), (cmd::STOP, why::SONAR_BLIND));
    let mut n = nav_with(
        route,
        true,
        GuidanceSection {
            sonar_blind: SonarFallback::Slow,
            ..GuidanceSection::default()
        },
    );
    n.gps(&fix(S, origin(), 0.0), None);
    let g = n.obstacles(&blind);
    assert_eq!((g.command, g.reason), (cmd::FORWARD, why::SONAR_BLIND));
    assert_eq!(g.speed_mps, GuidanceSection::default().slow_speed_mps);
    // A picture that stops coming is blind.
    let g = n.gps(&fix(S + 2 * S, origin(), 0.0), None);
    assert_eq!(g.reason, why::SONAR_BLIND);
}

#[test]
fn what_goes_stale_is_noticed_at_its_deadline() {
    // Without sonars only fixes would re-evaluate: the deadline makes the stop come at
    // max_fix_age_s, not at the gate's stale republication.
    let mut n = nav(vec![waypoint("a", at(0.0, 100.0), None)], false);
    assert_eq!(
        n.next_deadline_ns(),
        None,
        "nothing known, nothing to go stale"
    );
    n.start(S / 2);
    let g = n.gps(&fix(S, origin(), 0.0), None);
    assert_eq!(g.command, cmd::FORWARD);
    // The position and the heading both go stale 2 s (max_fix_age_s) after the fix.
    assert_eq!(n.next_deadline_ns(), Some(3 * S + 1));
    let g = n.tick(3 * S + 1);
    assert_eq!(
        (g.command, g.reason, g.speed_mps),
        (cmd::STOP, why::STALE_POSITION, 0.0)
    );
    assert_eq!(n.next_deadline_ns(), None, "past every deadline");
    // With sonars the picture's own age counts too.
    let mut n = nav(vec![waypoint("a", at(0.0, 100.0), None)], true);
    n.gps(&fix(S, origin(), 0.0), None);
    n.obstacles(&clear_view(S + S / 10));
    assert_eq!(n.next_deadline_ns(), Some(2 * S + S / 10 + 1));
    let g = n.tick(2 * S + S / 10 + 1);
    assert_eq!((g.command, g.reason), (cmd::STOP, why::SONAR_BLIND));
    // Paused, nothing is steered: no deadline.
    n.request(command::PAUSE, &[], 2 * S + S / 5);
    assert_eq!(n.next_deadline_ns(), None);
}

#[test]
fn an_obstacle_that_stays_in_the_way_is_turned_from_on_the_spot() {
    let mut n = nav(vec![waypoint("a", at(0.0, 100.0), None)], true);
    n.gps(&fix(S, origin(), 0.0), None);
    let blocked = |t: u64| {
        let mut v = clear_view(t);
        v.stop_m = 0.35;
        v.caution_m = 1.0;
        v.sectors[1].nearest_m = 0.3;
        v.sectors[1].level = obstacle_level::STOP;
        v.sectors[2].nearest_m = 0.5;
        v.sectors[2].level = obstacle_level::CAUTION;
        v
    };
    let g = n.obstacles(&blocked(S));
    assert_eq!((g.command, g.reason), (cmd::STOP, why::OBSTACLE_STOP));
    // The wait (obstacle_wait_s, 3 s) ends at a deadline of its own; fresh fixes and
    // pictures keep everything else current.
    n.gps(&fix(2 * S, origin(), 0.0), None);
    n.obstacles(&blocked(2 * S));
    n.gps(&fix(3 * S + S / 2, origin(), 0.0), None);
    n.obstacles(&blocked(3 * S + S / 2));
    assert_eq!(n.next_deadline_ns(), Some(4 * S));
    let g = n.tick(4 * S);
    // Away from the nearer right, on the spot.
    assert_eq!(
        (g.command, g.reason, g.speed_mps),
        (cmd::AVOID_LEFT, why::OBSTACLE_STOP, 0.0)
    );
    assert_eq!(
        g.turn_rate_dps,
        -GuidanceSection::default().avoid_turn_rate_dps
    );
    // Out of the stop distance: turning away slowly, slower the nearer the obstacle.
    let mut v = blocked(4 * S + S / 10);
    v.sectors[1].nearest_m = 0.675;
    v.sectors[1].level = obstacle_level::CAUTION;
    v.sectors[2].nearest_m = 2.0;
    v.sectors[2].level = obstacle_level::CLEAR;
    let g = n.obstacles(&v);
    assert_eq!(
        (g.command, g.reason),
        (cmd::AVOID_LEFT, why::OBSTACLE_CAUTION)
    );
    assert!(close(g.speed_mps, 0.15, 1e-12), "{}", g.speed_mps);
}

#[test]
fn a_slow_heading_lowers_the_turn_rate() {
    // A heading every second: the 1.5 deg/s per degree gain would turn 30° for a 20° error
    // before the next heading comes; capped at 0.75 of the error per period.
    let mut n = nav(vec![waypoint("a", at(0.0, 100.0), None)], false);
    let g = n.gps(&fix(S, origin(), 340.0), None);
    assert!(
        close(g.turn_rate_dps, 30.0, 1e-9),
        "no period measured yet: the configured gain, not {}",
        g.turn_rate_dps
    );
    let g = n.gps(&fix(2 * S, origin(), 340.0), None);
    assert!(close(g.turn_rate_dps, 15.0, 1e-9), "{}", g.turn_rate_dps);
}

#[test]
fn the_receivers_route_is_followed_through_rmb() {
    let route = RouteSection {
        follow_receiver: true,
        waypoint: vec![],
    };
    let mut n = Nav::new(&route, &GuidanceSection::default(), false);
    let dest = at(0.0, 50.0);
    let rmb = |name: &str, p: Geodetic, arrived: bool| RouteStatus {
        valid: true,
        destination: WaypointId::new(name.as_bytes()),
        dest_lat_deg: Some(p.lat_deg),
        dest_lon_deg: Some(p.lon_deg),
        arrived,
        ..RouteStatus::default()
    };
    let g = n.gps(&fix(S, origin(), 0.0), None);
    assert_eq!(g.command, cmd::NO_ROUTE);
    let g = n.gps(&fix(2 * S, origin(), 0.0), Some(&rmb("WP1", dest, false)));
    assert_eq!(
        (g.command, g.waypoint_index, g.waypoint_count),
        (cmd::FORWARD, 0, 1)
    );
    assert_eq!(fixed_name(&g), "WP1");
    assert!(close(g.distance_m, 50.0, 1e-3));
    // Inside our radius, but only the receiver's flag counts.
    let g = n.gps(
        &fix(3 * S, at(0.0, 49.0), 0.0),
        Some(&rmb("WP1", dest, false)),
    );
    assert_eq!(g.waypoint_index, 0);
    let g = n.gps(
        &fix(4 * S, at(0.0, 49.5), 0.0),
        Some(&rmb("WP1", dest, true)),
    );
    assert_eq!((g.command, g.reason), (cmd::ARRIVED, why::ROUTE_DONE));
    // The receiver goes on to the next destination.
    let g = n.gps(
        &fix(5 * S, at(0.0, 49.5), 0.0),
        Some(&rmb("WP2", at(50.0, 50.0), false)),
    );
    assert_eq!(
        (g.command, g.waypoint_index, g.waypoint_count),
        (cmd::RIGHT, 1, 2)
    );
    // Loading or clearing a route is the receiver's business.
    let (reply, _, _) = n.request(command::ROUTE_LOAD, b"<gpx/>", 6 * S);
    assert_eq!(reply.status, status::UNAVAILABLE);
    let (reply, waypoints, _) = n.request(command::ROUTE_SHOW, &[], 6 * S);
    assert_eq!(
        (reply.status, reply.follow_receiver, waypoints.len()),
        (status::OK, 1, 2)
    );
    assert_eq!(waypoints[0].reached, 1);
}

const GPX: &[u8] = br#"<?xml version="1.0" encoding="UTF-8"?>
<gpx version="1.1" creator="test" xmlns="http://www.topografix.com/GPX/1/1">
  <rte><name>R</name>
    <rtept lat="52.0001" lon="4.0"><name>one</name></rtept>
    <rtept lat="52.0002" lon="4.0"><name>two</name></rtept>
  </rte>
</gpx>
"#;

#[test]
fn control_requests_load_skip_pause_and_clear() {
    let mut n = nav(vec![waypoint("cfg", at(0.0, 100.0), None)], false);
    n.gps(&fix(S, origin(), 0.0), None);
    let (reply, _, g) = n.request(command::ROUTE_LOAD, GPX, 2 * S);
    assert_eq!(
        (reply.status, reply.waypoint_count, reply.active_index),
        (status::OK, 2, 0)
    );
    let g = g.expect("a load changes guidance");
    assert_eq!((g.waypoint_count, fixed_name(&g).as_str()), (2, "one"));
    // A bad document changes nothing.
    let (reply, _, g) = n.request(command::ROUTE_LOAD, b"<gpx version=\"1.1\"></gpx>", 3 * S);
    assert_eq!(reply.status, status::DATA_ERROR);
    assert!(reply.line >= 1 && g.is_none());
    let (_, waypoints, _) = n.request(command::ROUTE_SHOW, &[], 3 * S);
    assert_eq!(waypoints.len(), 2);
    assert_eq!(umbra_msg::fixed_str(&waypoints[1].name), "two");
    assert_eq!(
        waypoints[1].radius_m,
        GuidanceSection::default().default_radius_m
    );
    let (reply, _, g) = n.request(command::ROUTE_SKIP, &[], 4 * S);
    assert_eq!(reply.active_index, 1);
    assert_eq!(g.unwrap().waypoint_index, 1);
    let (reply, _, g) = n.request(command::PAUSE, &[], 5 * S);
    assert_eq!(reply.paused, 1);
    assert_eq!(g.unwrap().command, cmd::PAUSED);
    let g = n.gps(&fix(6 * S, origin(), 0.0), None);
    assert_eq!(
        (g.command, g.reason, g.speed_mps),
        (cmd::PAUSED, why::PAUSED, 0.0)
    );
    let (_, _, g) = n.request(command::RESUME, &[], 6 * S);
    assert_eq!(g.unwrap().command, cmd::FORWARD);
    let (reply, waypoints, _) = n.request(command::ROUTE_SHOW, &[], 7 * S);
    assert_eq!((reply.active_index, waypoints[0].reached), (1, 1));
    let (reply, _, g) = n.request(command::ROUTE_CLEAR, &[], 8 * S);
    assert_eq!((reply.waypoint_count, reply.active_index), (0, -1));
    assert_eq!(g.unwrap().command, cmd::NO_ROUTE);
    let (reply, _, g) = n.request(99, &[], 9 * S);
    assert_eq!(reply.status, status::BAD_REQUEST);
    assert!(g.is_none());
}

/// A fused position at `p` at time `t`, heading north, from `source` with a horizontal 1σ of
/// `sigma_m` per axis.
fn fused(t: u64, p: Geodetic, source: u8, sigma_m: f64) -> umbra_msg::Position {
    umbra_msg::Position {
        header: umbra_msg::Header::new(0, t, umbra_msg::UTC_UNKNOWN),
        lat_deg: p.lat_deg,
        lon_deg: p.lon_deg,
        heading_deg: 0.0,
        var_heading_deg2: 4.0,
        cov_en_m2: [sigma_m * sigma_m, 0.0, sigma_m * sigma_m],
        source,
        usable: u8::from(source != umbra_msg::position_source::NONE),
        ..umbra_msg::Position::default()
    }
}

#[test]
fn a_degraded_position_is_steered_by_slowly_only_while_it_fits_the_corridor() {
    use umbra_msg::position_source as source;
    let guidance = GuidanceSection {
        corridor_m: 5.0,
        ..GuidanceSection::default()
    };
    let mut nav = nav_with(vec![waypoint("A", at(0.0, 100.0), None)], false, guidance);
    // 95% within 2.4477 × 1.5 = 3.7 m: it fits, the robot moves on, slowly, and says why.
    let g = nav.position(&fused(S, at(0.0, 0.0), source::GPS_DEGRADED, 1.5));
    assert_eq!(
        (g.command, g.reason),
        (cmd::FORWARD, why::DEGRADED_POSITION)
    );
    assert_eq!(g.speed_mps, GuidanceSection::default().slow_speed_mps);
    // 95% within 2.4477 × 2.5 = 6.1 m: it does not; the robot waits.
    let g = nav.position(&fused(2 * S, at(0.0, 0.5), source::GPS_DEGRADED, 2.5));
    assert_eq!((g.command, g.reason), (cmd::STOP, why::NO_POSITION));
    // The same σ from dead reckoning is steered by at cruise speed: its bound is the
    // daemon's own (`dead_reckoning_max_sigma_m`).
    let g = nav.position(&fused(3 * S, at(0.0, 1.0), source::DEAD_RECKONING, 2.5));
    assert_eq!((g.command, g.reason), (cmd::FORWARD, why::NONE));
    assert_eq!(g.speed_mps, GuidanceSection::default().cruise_speed_mps);
}
