//! Fusion on inputs made from a known trajectory: a robot driving north along east = 0 at
//! 1.5 m/s, its receiver at 1 Hz with a slowly varying error, its wheels at 50 Hz, and a
//! camera looking left at a wall along the route (east = -5).

use super::config::{Datum, FusionSection, SurfaceEntry};
use super::*;
use crate::laser::solve::PlaneSolution;
use umbra_msg::{covariance_type, fix_mode};

const SPEED: f64 = 1.5;
const DATUM: Datum = Datum {
    lat: 51.4946,
    lon: -0.0985,
    alt_m: 55.0,
};

fn frame() -> EnuFrame {
    EnuFrame::new(Geodetic {
        lat_deg: DATUM.lat,
        lon_deg: DATUM.lon,
        h_m: DATUM.alt_m,
    })
}

fn ns(t_s: f64) -> u64 {
    (t_s * 1e9).round() as u64 + 1_000_000_000
}

fn wall(x: f64, name: &str) -> SurfaceEntry {
    SurfaceEntry {
        name: name.into(),
        polygon: vec![
            [x, -100.0, 0.0],
            [x, 400.0, 0.0],
            [x, 400.0, 5.0],
            [x, -100.0, 5.0],
        ],
        geodetic: Vec::new(),
        sigma_m: 0.02,
        facing: None,
        magnetic_range_m: None,
    }
}

fn config(surfaces: Vec<SurfaceEntry>) -> FusionSection {
    FusionSection {
        datum: Some(DATUM),
        surface: surfaces,
        ..FusionSection::default()
    }
}

/// Where the robot truly is at `t_s`: north along east = 0.
fn truth(t_s: f64) -> (f64, f64) {
    (0.0, SPEED * t_s)
}

/// A usable fix of the truth at `t_s`, off by `error` (east, north), with a 1σ of `sigma_m`.
fn fix(t_s: f64, error: (f64, f64), sigma_m: f64) -> (GpsFix, u64) {
    let (e, n) = truth(t_s);
    let g = frame().to_geodetic(Enu {
        e: e + error.0,
        n: n + error.1,
        u: 0.0,
    });
    let mut f = GpsFix {
        header: Header::new(
            0,
            ns(t_s) + 400_000_000,
            1_800_000_000_000_000_000 + ns(t_s) as i64,
        ),
        fix_mono_ns: ns(t_s) + 400_000_000,
        lat_deg: g.lat_deg,
        lon_deg: g.lon_deg,
        alt_hae_m: g.h_m,
        speed_mps: SPEED,
        track_deg: 0.0,
        heading_true_deg: 0.0,
        mode: fix_mode::FIX_3D,
        quality: 1,
        usable: 1,
        covariance_type: covariance_type::APPROXIMATED,
        ..GpsFix::default()
    };
    let var = sigma_m * sigma_m;
    f.position_covariance_m2 = [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, 4.0 * var];
    // The epoch's first sentence arrives 0.1 s after its time; its last 0.4 s.
    (f, ns(t_s) + 100_000_000)
}

/// The receiver without a fix at `t_s` (RMC V, GGA quality 0); its compass still works.
fn no_fix(t_s: f64) -> GpsFix {
    GpsFix {
        header: Header::new(0, ns(t_s) + 400_000_000, UTC_UNKNOWN),
        heading_true_deg: 0.0,
        mode: fix_mode::NO_FIX,
        quality: 0,
        usable: 0,
        unusable_reason: reason::NO_FIX,
        ..GpsFix::default()
    }
}

fn odometry(t_s: f64, scale: f64) -> OdometryInput {
    OdometryInput {
        mono_ns: ns(t_s),
        speed_mps: SPEED * scale,
        yaw_rate_dps: 0.0,
        track_width_m: 0.5,
    }
}

/// The left camera's plane of the wall `east = x` from the truth at `t_s`, `bias_m` further
/// than it is.
fn plane(t_s: f64, x: f64, bias_m: f64) -> PlaneEvent {
    let (e, _) = truth(t_s);
    let distance = (e - x) + bias_m;
    PlaneEvent {
        camera_id: 0,
        // Heading north, body y (left) points west: the wall's normal from the robot.
        body_normal: [0.0, 1.0, 0.0],
        body_perpendicular_mm: distance * 1000.0,
        body_spots_mm: [0.0, distance * 1000.0, 1000.0],
        frame_mono_ns: ns(t_s),
        processing_ns: 5_000_000,
        result: Ok(PlaneSolution {
            distance_mm: distance * 1000.0,
            perpendicular_mm: distance * 1000.0,
            normal: [0.0, 0.0, 1.0],
            theta_x_deg: 0.0,
            theta_y_deg: 0.0,
            sigma_distance_mm: 20.0,
            sigma_theta_x_deg: 0.5,
            sigma_theta_y_deg: 0.5,
            spots: Vec::new(),
        }),
    }
}

/// What a run publishes, with the truth at each sample.
struct Run {
    samples: Vec<(f64, Position)>,
}

impl Run {
    fn error_at(&self, p: &Position, t_s: f64) -> f64 {
        let (e, n) = truth(t_s);
        (p.east_m - e).hypot(p.north_m - n)
    }

    /// Largest horizontal error over `from..to` s.
    fn max_error(&self, from: f64, to: f64) -> f64 {
        self.samples
            .iter()
            .filter(|(t, _)| (from..to).contains(t))
            .map(|(t, p)| self.error_at(p, *t))
            .fold(0.0, f64::max)
    }

    /// Largest step between consecutive samples, beyond what the robot drove.
    /// Largest step at a source switch, and after the first 10 s anywhere outside
    /// `except` (a window where a new absolute measurement corrects a known error).
    fn max_jump(&self) -> f64 {
        let switches: Vec<f64> = self
            .samples
            .windows(2)
            .filter(|w| w[0].1.source != w[1].1.source)
            .map(|w| w[1].0)
            .collect();
        self.jumps()
            .into_iter()
            .filter(|(t, _)| *t > 10.0 || switches.contains(t))
            .map(|(_, j)| j)
            .fold(0.0, f64::max)
    }

    /// Each step between consecutive samples beyond what the robot drove, with its time.
    fn jumps(&self) -> Vec<(f64, f64)> {
        self.samples
            .windows(2)
            .map(|w| {
                let dt = w[1].0 - w[0].0;
                let d = (w[1].1.east_m - w[0].1.east_m).hypot(w[1].1.north_m - w[0].1.north_m);
                (w[1].0, (d - SPEED * dt).abs())
            })
            .collect()
    }

    /// The largest step and when, for failure messages.
    fn worst_jump(&self) -> String {
        let worst = self
            .jumps()
            .into_iter()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or_default();
        format!("{:.3} m at {:.2} s", worst.1, worst.0)
    }

    fn sources(&self, from: f64, to: f64) -> Vec<u8> {
        let mut seen: Vec<u8> = Vec::new();
        for (t, p) in &self.samples {
            if (from..to).contains(t) && seen.last() != Some(&p.source) {
                seen.push(p.source);
            }
        }
        seen
    }
}

/// Drives `seconds` s: fixes each second unless `gps(t)` says none (`None`: no fix; `Some`:
/// its error), odometry at 50 Hz with `scale`, the wall at 10 Hz where `wall(t)` says so.
fn drive(
    fusion: &mut Fusion,
    seconds: f64,
    gps: impl Fn(f64) -> Option<(f64, f64)>,
    scale: f64,
    wall_bias: impl Fn(f64) -> Option<f64>,
) -> Run {
    drive_with(fusion, seconds, gps, 1.5, scale, wall_bias)
}

/// [`drive`] with a receiver whose 1σ is `sigma_m`.
fn drive_with(
    fusion: &mut Fusion,
    seconds: f64,
    gps: impl Fn(f64) -> Option<(f64, f64)>,
    sigma_m: f64,
    scale: f64,
    wall_bias: impl Fn(f64) -> Option<f64>,
) -> Run {
    drive_inputs(
        fusion,
        seconds,
        scale,
        |epoch| match gps(epoch) {
            Some(err) => fix(epoch, err, sigma_m),
            None => (no_fix(epoch), 0),
        },
        |t| {
            wall_bias(t)
                .map(|bias| plane(t, -5.0, bias))
                .into_iter()
                .collect()
        },
    )
}

/// Drives `seconds` s: the receiver's sample for each second's epoch from `gps` (the fix and
/// its first sentence's arrival), odometry at 50 Hz with `scale`, the planes `planes(t)` at
/// 10 Hz.
fn drive_inputs(
    fusion: &mut Fusion,
    seconds: f64,
    scale: f64,
    gps: impl Fn(f64) -> (GpsFix, u64),
    planes: impl Fn(f64) -> Vec<PlaneEvent>,
) -> Run {
    let mut samples = Vec::new();
    let steps = (seconds * 50.0) as usize;
    for i in 0..=steps {
        let t = i as f64 / 50.0;
        if i > 0 {
            if let Some(p) = fusion.odometry(&odometry(t, scale)) {
                samples.push((t, p));
            }
        }
        if i % 5 == 0 {
            for event in planes(t) {
                if let Some(p) = fusion.plane(&event) {
                    samples.push((t, p));
                }
            }
        }
        if i % 50 == 20 {
            // The fix for the second before arrives now, 0.4 s after its time.
            let (f, first) = gps(t - 0.4);
            samples.push((t, fusion.gps(&f, first)));
        }
    }
    Run { samples }
}

/// A slowly varying receiver error: ±1 m over a minute.
fn wander(t: f64) -> (f64, f64) {
    ((t / 20.0).sin(), (t / 27.0).cos() - 0.5)
}

#[test]
fn gps_alone_follows_the_route_with_a_covariance_that_owns_the_receivers_error() {
    let mut fusion = Fusion::new(&config(Vec::new()), None);
    let run = drive(&mut fusion, 120.0, |t| Some(wander(t)), 1.0, |_| None);
    let last = run.samples.last().unwrap().1;
    assert_eq!(last.source, source::GPS);
    assert_eq!(last.usable, 1);
    assert_eq!(last.transitions, 1, "none -> gps once");
    // Within what the receiver's own error allows.
    assert!(
        run.max_error(10.0, 120.0) < 2.0,
        "{}",
        run.max_error(10.0, 120.0)
    );
    // The covariance keeps the receiver's slowly varying part: it never claims the error
    // averaged away (σ ≥ 1 m of the receiver's 1.5 m).
    assert!(
        last.cov_en_m2[0] > 1.0 && last.cov_en_m2[2] > 1.0,
        "{:?}",
        last.cov_en_m2
    );
    assert!((last.heading_deg - 0.0).abs() < 2.0 || (last.heading_deg - 360.0).abs() < 2.0);
    assert!(
        (last.vel_north_mps - SPEED).abs() < 0.1,
        "{}",
        last.vel_north_mps
    );
    assert!(
        last.age_odometry_s < 0.05 && last.age_gps_s < 1.5,
        "{last:?}"
    );
    assert_eq!(last.datum_lat_deg, DATUM.lat);
}

#[test]
fn nothing_is_published_as_known_before_the_first_fix() {
    let mut fusion = Fusion::new(&config(Vec::new()), None);
    let p = fusion.start(ns(0.0));
    assert_eq!((p.source, p.usable), (source::NONE, 0));
    assert!(p.lat_deg.is_nan() && p.east_m.is_nan() && p.cov_en_m2[0].is_nan());
    assert!(fusion.odometry(&odometry(0.1, 1.0)).is_none());
    let p = fusion.gps(&no_fix(1.0), 0);
    assert_eq!(p.source, source::NONE);
}

/// GPS gone for `seconds` from 60 s; with planes, the wall is seen while it is gone and for
/// 5 s after (the structure's exit).
fn dropout(seconds: f64, with_planes: bool) -> (Run, Fusion) {
    let mut fusion = Fusion::new(&config(vec![wall(-5.0, "wall")]), None);
    let (from, to) = (60.0, 60.0 + seconds);
    let gone = move |t: f64| (from..to).contains(&t);
    let seen = move |t: f64| (from..to + 5.0).contains(&t);
    // The wheels read 2% long: the filter learns it while GPS is there.
    let run = drive(
        &mut fusion,
        to + 60.0,
        |t| (!gone(t)).then(|| wander(t)),
        1.02,
        |t| (with_planes && seen(t)).then_some(0.0),
    );
    (run, fusion)
}

#[test]
fn a_short_dropout_is_dead_reckoned_and_gps_comes_back_without_a_jump() {
    let (run, _) = dropout(5.0, false);
    assert_eq!(
        run.sources(55.0, 130.0),
        [source::GPS, source::DEAD_RECKONING, source::GPS]
    );
    assert!(
        run.max_error(60.0, 65.0) < 2.5,
        "{}",
        run.max_error(60.0, 65.0)
    );
    assert!(run.max_jump() < 0.2, "{}", run.worst_jump());
}

#[test]
fn a_long_dropout_without_planes_ends_in_none_and_with_planes_stays_laser_visual() {
    let (run, fusion) = dropout(120.0, false);
    let sources = run.sources(55.0, 250.0);
    assert_eq!(
        sources,
        [
            source::GPS,
            source::DEAD_RECKONING,
            source::NONE,
            source::GPS
        ],
        "{sources:?}"
    );
    assert!(run.max_jump() < 0.2, "{}", run.worst_jump());
    assert_eq!(fusion.counters().planes_matched, 0);

    let (run, fusion) = dropout(120.0, true);
    assert_eq!(
        run.sources(55.0, 250.0),
        [source::GPS, source::LASER_VISUAL, source::GPS]
    );
    assert!(fusion.counters().planes_matched > 1000);
    // The wall holds the cross-track error; along the route the odometry (its scale learnt)
    // carries it.
    let cross = run
        .samples
        .iter()
        .filter(|(t, _)| (70.0..180.0).contains(t))
        .map(|(_, p)| p.east_m.abs())
        .fold(0.0, f64::max);
    assert!(cross < 0.3, "{cross}");
    // The first plane corrects the receiver's cross-track error at once (a correction, not
    // a switch); every other step, the switches included, stays small.
    let worst = run
        .jumps()
        .into_iter()
        .filter(|(t, _)| *t > 60.1)
        .map(|(_, j)| j)
        .fold(0.0, f64::max);
    assert!(worst < 0.2, "{}", run.worst_jump());
}

#[test]
fn thirty_seconds_with_planes_beat_thirty_seconds_without() {
    let (without, _) = dropout(30.0, false);
    let (with, _) = dropout(30.0, true);
    let (a, b) = (without.max_error(60.0, 90.0), with.max_error(60.0, 90.0));
    assert!(b < a, "with planes {b} m, without {a} m");
}

#[test]
fn a_wild_fix_on_reacquisition_is_refused_and_counted() {
    let mut fusion = Fusion::new(&config(Vec::new()), None);
    // GPS goes at 60 s, returns at 70 s with a 25 m jump for one epoch.
    let run = drive(
        &mut fusion,
        120.0,
        |t| match t {
            t if (60.0..70.0).contains(&t) => None,
            70.0 => Some((25.0, 0.0)),
            t => Some(wander(t)),
        },
        1.0,
        |_| None,
    );
    assert!(fusion.counters().gps_rejected >= 1);
    assert!(
        run.max_error(60.0, 120.0) < 3.0,
        "{}",
        run.max_error(60.0, 120.0)
    );
    assert!(run.max_jump() < 0.2, "{}", run.worst_jump());
}

#[test]
fn a_plane_matched_to_the_wrong_surface_is_refused() {
    // What the camera sees is 15 m beyond the wall the map has there (a surface behind it,
    // seen through a gap): no surface fits, however uncertain dead reckoning grows.
    let mut fusion = Fusion::new(&config(vec![wall(-5.0, "wall")]), None);
    let run = drive(
        &mut fusion,
        90.0,
        |t| (t < 60.0).then(|| wander(t)),
        1.0,
        |t| (t >= 60.0).then_some(15.0),
    );
    let c = fusion.counters();
    assert_eq!(c.planes_matched, 0);
    assert!(c.planes_rejected > 100, "{c:?}");
    assert_eq!(
        fusion.map().registered,
        0,
        "the outline is the map's: nothing new"
    );
    // Dead reckoning, not laser-visual.
    assert_eq!(run.samples.last().unwrap().1.source, source::DEAD_RECKONING);
}

#[test]
fn a_camera_stepping_onto_a_surface_before_the_mapped_one_is_refused_there() {
    // The wall all along, then for 10 s a fence 0.5 m before it (not in the map), then the
    // wall again; GPS and its compass gone from 60 s, so that the heading, and with it the
    // position across, loosen on the wheels alone until the gate would pass the fence as the
    // wall. The camera's distance stepped by 0.5 m from one frame to the next, more than the
    // robot moved: the fence is not the wall.
    let seen = |t: f64| match t {
        t if t < 40.0 => None,
        t if (70.0..80.0).contains(&t) => Some(-0.5),
        _ => Some(0.0),
    };
    for rule in [true, false] {
        let mut fusion = Fusion::new(&config(vec![wall(-5.0, "wall")]), None);
        let mut last = None;
        let mut matched_at_70 = 0;
        for i in 1..=(90 * 50) {
            let t = i as f64 / 50.0;
            // Wheels that slip as the default says, so that the heading loosens.
            let p = fusion.odometry(&odometry(t, 1.0));
            if i % 5 == 0 {
                if let Some(bias) = seen(t) {
                    fusion.plane(&plane(t, -5.0, bias));
                }
                if !rule {
                    // Without the rule: no memory of the camera's last plane.
                    fusion.last_planes.clear();
                }
            }
            if i % 50 == 20 && t < 60.0 {
                let (f, first) = fix(t - 0.4, (0.0, 0.0), 1.0);
                fusion.gps(&f, first);
            }
            if (t - 70.0).abs() < 1e-9 {
                matched_at_70 = fusion.counters().planes_matched;
            }
            if (t - 79.9).abs() < 1e-9 {
                last = p;
            }
        }
        let at_80 = last.unwrap();
        let taken = at_80.planes_matched > matched_at_70;
        if rule {
            assert!(!taken, "the fence was taken: {at_80:?}");
            assert_eq!(at_80.source, source::DEAD_RECKONING);
            // Not pulled across to the fence: the truth is east = 0.
            assert!(at_80.east_m.abs() < 0.3, "{at_80:?}");
        } else {
            // The test's own check: without the rule the gate lets the fence in.
            assert!(taken, "{at_80:?}");
        }
    }
}

#[test]
fn two_different_surfaces_that_both_fit_are_an_ambiguity() {
    // Two walls 0.3 m apart, both within the gate of a pose that knows only GPS.
    let mut fusion = Fusion::new(&config(vec![wall(-5.0, "near"), wall(-5.3, "far")]), None);
    drive(
        &mut fusion,
        30.0,
        |t| Some(wander(t)),
        1.0,
        |t| (t >= 20.0).then_some(0.15),
    );
    let c = fusion.counters();
    assert!(c.planes_ambiguous > 0, "{c:?}");
    assert_eq!(c.planes_matched, 0, "{c:?}");
}

#[test]
fn a_surface_seen_with_a_good_pose_is_registered_and_then_used() {
    // No map; a survey-grade receiver (σ 0.1 m, taken as the 0.3 m floor).
    let mut fusion = Fusion::new(&config(Vec::new()), None);
    let run = drive_with(
        &mut fusion,
        100.0,
        |t| (t < 60.0).then_some((0.0, 0.0)),
        0.1,
        1.0,
        |t| (t >= 55.0).then_some(0.0),
    );
    // One surface: once matched, its extent grows with what is seen of it.
    assert_eq!(fusion.map().registered, 1);
    assert!(fusion.counters().planes_matched > 300);
    assert_eq!(run.samples.last().unwrap().1.source, source::LASER_VISUAL);
}

#[test]
fn the_same_inputs_give_the_same_positions() {
    let (a, _) = dropout(30.0, true);
    let (b, _) = dropout(30.0, true);
    assert_eq!(a.samples.len(), b.samples.len());
    for ((ta, pa), (tb, pb)) in a.samples.iter().zip(&b.samples) {
        assert_eq!(ta, tb);
        assert_eq!(pa.east_m.to_bits(), pb.east_m.to_bits());
        assert_eq!(pa.cov_en_m2[0].to_bits(), pb.cov_en_m2[0].to_bits());
        assert_eq!(pa.source, pb.source);
    }
}

#[test]
fn the_first_unusable_epoch_switches_the_source_at_once() {
    let mut fusion = Fusion::new(&config(Vec::new()), None);
    drive(&mut fusion, 30.0, |t| Some(wander(t)), 1.0, |_| None);
    assert_eq!(fusion.source(), source::GPS);
    let p = fusion.gps(&no_fix(31.0), 0);
    assert_eq!(p.source, source::DEAD_RECKONING);
}

#[test]
fn the_steady_rate_fills_the_gaps() {
    let mut fusion = Fusion::new(&config(Vec::new()), None);
    fusion.start(ns(0.0));
    let due = fusion.next_deadline_ns().unwrap();
    assert_eq!(due, ns(0.0) + 50_000_000);
    assert!(fusion.tick(due - 1).is_none());
    let p = fusion.tick(due).unwrap();
    assert_eq!(p.header.mono_ns, due);
}

/// Normal draws from a fixed seed (xorshift64 and Box-Muller): the same noise every run.
struct Draws(u64);

impl Draws {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    fn normal(&mut self) -> f64 {
        let (a, b) = (self.uniform().max(1e-12), self.uniform());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }
}

#[test]
fn the_wheels_slip_does_not_push_the_position_along() {
    // Wheels that slip 0.02 m per √m (the default), no scale error: each 50 Hz sample's
    // speed is off by 0.12 m/s at 1.5 m/s, zero on average. A minute of GPS, then two
    // minutes of wheels alone: the position drifts about as the wheels' own sum does, and
    // on average neither ahead nor behind it. (When the scale was learnt from the wheels'
    // product and linearised at the noisy speed, it ran 17 m ahead on the first seed, the
    // scale 8% off.)
    let seeds = [1u64, 2, 3, 4, 5, 6, 7, 8];
    let mut beyond_sum = 0.0;
    for seed in seeds {
        let mut noise = Draws(0x9E37_79B9_7F4A_7C15 ^ seed);
        let mut fusion = Fusion::new(&config(Vec::new()), None);
        let slip = 0.02 * (SPEED / 50.0).sqrt() / std::f64::consts::SQRT_2 * 50.0;
        let (mut travel, mut last, mut at_loss) = (0.0, None, 0.0);
        for i in 1..=(180 * 50) {
            let t = i as f64 / 50.0;
            let o = OdometryInput {
                mono_ns: ns(t),
                speed_mps: SPEED + slip * noise.normal(),
                yaw_rate_dps: 0.0,
                track_width_m: 0.5,
            };
            if t > 60.0 {
                travel += o.speed_mps / 50.0;
            }
            if let Some(p) = fusion.odometry(&o) {
                if t <= 60.0 {
                    at_loss = p.north_m - truth(t).1;
                }
                last = Some(p);
            }
            if i % 50 == 20 && t < 60.0 {
                let (f, first) = fix(t - 0.4, (0.0, 0.0), 1.0);
                fusion.gps(&f, first);
            }
        }
        let p = last.unwrap();
        let (_, n) = truth(180.0);
        let error = p.north_m - n;
        // Over the two minutes: what the position drifted, and what the wheels' sum did.
        let own = travel - SPEED * (180.0 - 60.0 - 1.0 / 50.0);
        let beyond = error - at_loss - own;
        assert!(
            beyond.abs() < 1.0,
            "seed {seed}: {:+.3} m along in two minutes, the wheels' own sum {own:+.3} m",
            error - at_loss
        );
        beyond_sum += beyond;
        let s = fusion.filter.as_ref().unwrap().x[super::filter::S];
        assert!(s.abs() < 0.01, "seed {seed}: scale {s:+.4}");
        assert!(
            error.abs() < 2.0 * p.cov_en_m2[2].sqrt(),
            "seed {seed}: {p:?}"
        );
    }
    // On average no push either way.
    let mean = beyond_sum / seeds.len() as f64;
    assert!(mean.abs() < 0.5, "{mean:+.3} m on average");
}

/// Four minutes north beside the wall `east = -5`, seen by the camera for 1 s in every 10
/// (a pier face every 15 m), GPS gone from 60 s on, and from then the compass turned by the
/// structure's steel: `deviation_deg`, ramped in over 3 s.
fn under_steel(config: FusionSection, deviation_deg: f64) -> Run {
    under_steel_with(config, deviation_deg, None).0
}

/// [`under_steel`], with a gyro at 50 Hz beside the wheels when `gyro_bias_dps` gives its
/// bias (its noise 0.1°/s, drawn from a fixed seed); the fusion after the run too.
fn under_steel_with(
    config: FusionSection,
    deviation_deg: f64,
    gyro_bias_dps: Option<f64>,
) -> (Run, Fusion) {
    let mut fusion = Fusion::new(&config, None);
    let compass = |t: f64| deviation_deg * ((t - 60.0) / 3.0).clamp(0.0, 1.0);
    let mut samples = Vec::new();
    let mut noise = Draws(7);
    for i in 1..=(150 * 50) {
        let t = i as f64 / 50.0;
        if let Some(p) = fusion.odometry(&odometry(t, 1.0)) {
            samples.push((t, p));
        }
        if let Some(bias) = gyro_bias_dps {
            let imu = ImuInput {
                mono_ns: ns(t),
                rate_dps: [f64::NAN, f64::NAN, bias + 0.1 * noise.normal()],
            };
            if let Some(p) = fusion.imu(&imu) {
                samples.push((t, p));
            }
        }
        if i % 5 == 0 && t % 10.0 < 1.0 {
            if let Some(p) = fusion.plane(&plane(t, -5.0, 0.0)) {
                samples.push((t, p));
            }
        }
        if i % 50 == 20 {
            let epoch = t - 0.4;
            let p = if epoch < 60.0 {
                let (mut f, first) = fix(epoch, wander(epoch), 1.5);
                f.heading_true_deg = compass(epoch);
                fusion.gps(&f, first)
            } else {
                let mut f = no_fix(epoch);
                f.heading_true_deg = compass(epoch);
                fusion.gps(&f, 0)
            };
            samples.push((t, p));
        }
    }
    (Run { samples }, fusion)
}

/// The largest cross-track error under the structure, and the share of samples whose 95%
/// interval across holds the truth.
fn across(run: &Run) -> (f64, f64) {
    let under: Vec<_> = run.samples.iter().filter(|(t, _)| *t > 61.0).collect();
    let worst = under
        .iter()
        .map(|(_, p)| p.east_m.abs())
        .fold(0.0, f64::max);
    let inside = under
        .iter()
        .filter(|(_, p)| p.east_m.abs() <= 1.96 * p.cov_en_m2[0].sqrt())
        .count();
    (worst, inside as f64 / under.len() as f64)
}

#[test]
fn a_compass_turned_by_the_structure_is_put_right_by_its_faces() {
    let walls = || config(vec![wall(-5.0, "piers")]);
    // The compass's deviation drags the position across the route (along it the wheels
    // carry it, whatever the compass says).
    // Near the mapped structure the deviation may wander: the faces hold the heading, and
    // the covariance owns what they cannot (a 5° deviation is 2.5σ of the default 2°).
    let (worst, inside) = across(&under_steel(walls(), 3.0));
    assert!(
        worst < 0.8 && inside > 0.95,
        "{worst:.3} m, {inside:.3} inside"
    );
    let (worst, inside) = across(&under_steel(walls(), 5.0));
    assert!(
        worst < 1.5 && inside > 0.9,
        "{worst:.3} m, {inside:.3} inside"
    );
    let (worst, inside) = across(&under_steel(walls(), 0.0));
    assert!(
        worst < 0.3 && inside > 0.95,
        "{worst:.3} m, {inside:.3} inside"
    );
    // Taken as calibrated, the compass claims a heading it does not have: at 3° the truth
    // is mostly outside the interval, at 5° the faces that would put it right are refused
    // and the position goes metres off the route.
    let calibrated = || FusionSection {
        compass_structure_sigma_deg: 0.0,
        ..walls()
    };
    let (_, inside) = across(&under_steel(calibrated(), 3.0));
    assert!(inside < 0.6, "{inside:.3} inside");
    let (worst, inside) = across(&under_steel(calibrated(), 5.0));
    assert!(
        worst > 5.0 && inside < 0.2,
        "{worst:.3} m, {inside:.3} inside"
    );
}

#[test]
fn a_gyro_finds_the_compass_departing_and_carries_the_heading_through_it() {
    let walls = || config(vec![wall(-5.0, "piers")]);
    // The gyro's bias is learnt while GPS and the compass hold the heading; under the
    // structure a compass turned by 10° departs from the heading the gyro carries and is
    // refused, and the position stays where the undeviated run puts it.
    let (plain, quiet) = under_steel_with(walls(), 0.0, Some(0.3));
    let (bent, refused) = under_steel_with(walls(), 10.0, Some(0.3));
    let (plain_worst, plain_inside) = across(&plain);
    let (bent_worst, bent_inside) = across(&bent);
    assert!(
        plain_worst < 0.05 && plain_inside > 0.95,
        "{plain_worst:.3} m, {plain_inside:.3} inside"
    );
    assert!(
        bent_worst < 1.2 * plain_worst.max(0.02) && bent_inside > 0.95,
        "{bent_worst:.3} m against {plain_worst:.3} m, {bent_inside:.3} inside"
    );
    // Under the structure 90 headings come at 1 Hz: nearly all of the bent ones are
    // refused, hardly any of the others.
    assert!(
        refused.counters().compass_rejected >= 80,
        "{:?}",
        refused.counters()
    );
    assert!(
        quiet.counters().compass_rejected <= 3,
        "{:?}",
        quiet.counters()
    );
    // Without the gyro the wheels' slip leaves the heading too loose to tell: the same 10°
    // drags the position metres across.
    let (wheels, _) = under_steel_with(walls(), 10.0, None);
    assert!(across(&wheels).0 > 2.0, "{:?}", across(&wheels));
}

#[test]
fn a_wall_seen_while_gps_is_good_learns_the_receivers_offset_across_it() {
    // A receiver 1.5 m east and 1.0 m north of the truth for the whole minute, the wall
    // `east = -5` in view all along: across the wall the fused position is the wall's,
    // along it (where the wall can tell nothing) the receiver's. Then GPS is lost: the robot
    // goes into the shadow with the offset across the wall known, along it not.
    let mut fusion = Fusion::new(&config(vec![wall(-5.0, "wall")]), None);
    let run = drive(
        &mut fusion,
        70.0,
        |t| (t < 60.0).then_some((1.5, 1.0)),
        1.0,
        |_| Some(0.0),
    );
    let at = |t_s: f64| {
        let (_, p) = run
            .samples
            .iter()
            .rev()
            .find(|(t, _)| *t <= t_s)
            .expect("a sample");
        let (e, n) = truth(t_s);
        (p.east_m - e, p.north_m - n)
    };
    let (east, north) = at(60.0);
    assert!(east.abs() < 0.2, "{east:+.3} m east at the loss");
    assert!((north - 1.0).abs() < 0.3, "{north:+.3} m north at the loss");
    let (east, _) = at(70.0);
    assert!(east.abs() < 0.2, "{east:+.3} m east 10 s into the shadow");
    // Without the wall the whole offset goes into the shadow.
    let mut open = Fusion::new(&config(Vec::new()), None);
    let run = drive(&mut open, 60.0, |_| Some((1.5, 1.0)), 1.0, |_| None);
    let (_, p) = run.samples.last().expect("a sample");
    assert!(p.east_m - truth(60.0).0 > 1.2, "{:+.3} m east", p.east_m);
}

#[test]
fn a_wall_the_camera_was_kept_off_is_taken_again_under_gps_and_never_registered_twice() {
    // At 20 s the wall's planes move 0.4 m in one frame and stay there (a camera bumped on
    // its mount, or a turn the motion model had wrong): the camera is taken to have stepped
    // off the wall, and its next frames go on from there. Under GPS the gate judges them
    // again at the next fix taken; the wall is never registered a second time beside itself.
    let mut fusion = Fusion::new(&config(vec![wall(-5.0, "wall")]), None);
    let mut matched_at_21 = 0;
    let run = drive_inputs(
        &mut fusion,
        40.0,
        1.0,
        |epoch| fix(epoch, (0.0, 0.0), 1.5),
        |t| vec![plane(t, -5.0, if t < 20.0 { 0.0 } else { 0.4 })],
    );
    for (t, p) in &run.samples {
        if *t <= 21.0 {
            matched_at_21 = p.planes_matched;
        }
    }
    let last = run.samples.last().unwrap().1;
    assert_eq!(
        fusion.map().surfaces.len(),
        1,
        "{:?}",
        fusion.map().surfaces
    );
    // 10 planes a second from 21 s to 40 s, all but a few of them taken.
    assert!(
        last.planes_matched >= matched_at_21 + 170,
        "{} then {}",
        matched_at_21,
        last.planes_matched
    );
}

#[test]
fn a_face_that_ends_dead_reckoning_is_smoothed_in_not_jumped() {
    let walls = || config(vec![wall(-5.0, "piers")]);
    // Each face puts right what the wheels and the compass let drift between the faces.
    let worst = |run: &Run| {
        run.jumps()
            .into_iter()
            .filter(|(t, _)| *t > 61.0)
            .map(|(_, j)| j)
            .fold(0.0, f64::max)
    };
    let run = under_steel(walls(), 5.0);
    assert!(worst(&run) < 0.03, "{}", run.worst_jump());
    let at_once = FusionSection {
        output_smoothing_s: 0.0,
        ..walls()
    };
    let run = under_steel(at_once, 5.0);
    assert!(worst(&run) > 0.1, "{}", run.worst_jump());
}

/// A deck's underside 5 m up over the whole route: horizontal, seen from below.
fn deck() -> SurfaceEntry {
    SurfaceEntry {
        name: "deck".into(),
        polygon: vec![
            [-20.0, -100.0, 5.0],
            [20.0, -100.0, 5.0],
            [20.0, 400.0, 5.0],
            [-20.0, 400.0, 5.0],
        ],
        geodetic: Vec::new(),
        sigma_m: 0.02,
        facing: None,
        magnetic_range_m: None,
    }
}

/// The up camera's plane of the deck from the truth at `t_s`: straight up, 5 m.
fn underside(t_s: f64) -> PlaneEvent {
    PlaneEvent {
        camera_id: 1,
        body_normal: [0.0, 0.0, 1.0],
        body_perpendicular_mm: 5000.0,
        body_spots_mm: [1000.0, 0.0, 5000.0],
        ..plane(t_s, -5.0, 0.0)
    }
}

#[test]
fn an_underside_alone_is_dead_reckoning_and_a_wall_is_laser_visual() {
    let mut fusion = Fusion::new(&config(vec![deck(), wall(-5.0, "wall")]), None);
    let samples = drive_inputs(
        &mut fusion,
        120.0,
        1.0,
        |epoch| {
            if epoch < 30.0 {
                fix(epoch, wander(epoch), 1.5)
            } else {
                (no_fix(epoch), 0)
            }
        },
        // The deck from 40 s, the wall too from 80 s.
        |t| match t {
            t if t < 40.0 => Vec::new(),
            t if t < 80.0 => vec![underside(t)],
            t => vec![underside(t), plane(t, -5.0, 0.0)],
        },
    )
    .samples;
    let between = |from: f64, to: f64| {
        samples
            .iter()
            .filter(move |(t, _)| (from..to).contains(t))
            .map(|(_, p)| p)
    };
    // Under the deck alone: its planes are taken (height, attitude), the horizontal position
    // is dead reckoned and says so.
    assert!(
        between(41.0, 79.0).all(|p| p.source == source::DEAD_RECKONING && p.constrained_axes == 0)
    );
    let last = between(79.0, 80.0).next_back().unwrap();
    let matched = last.planes_matched;
    assert!(matched >= 350, "{matched}");
    // The wall holds one horizontal direction: laser-visual.
    assert!(
        between(81.0, 120.0).all(|p| p.source == source::LASER_VISUAL && p.constrained_axes == 1)
    );
}

#[test]
fn constrained_axes_count_the_directions_the_last_seconds_planes_hold() {
    let mut fusion = Fusion::new(&config(Vec::new()), None);
    let at = |t: f64| (t * 1e9) as u64;
    assert_eq!(fusion.constrained_axes(at(1.0)), 0);
    for i in 0..10 {
        fusion
            .recent_normals
            .push_back((at(1.0 + f64::from(i) * 0.05), [0.0, -0.9]));
    }
    assert_eq!(fusion.constrained_axes(at(1.5)), 1);
    // A face 10° off the wall's is nearly parallel: still one.
    let (s, c) = 10f64.to_radians().sin_cos();
    fusion.recent_normals.push_back((at(1.5), [s, -c]));
    assert_eq!(fusion.constrained_axes(at(1.5)), 1);
    // One frame of a face square to it is enough for both.
    fusion.recent_normals.push_back((at(1.6), [0.7, 0.0]));
    assert_eq!(fusion.constrained_axes(at(1.6)), 2);
    // A second later only that frame is left; two seconds later nothing.
    assert_eq!(fusion.constrained_axes(at(2.55)), 1);
    assert_eq!(fusion.constrained_axes(at(3.7)), 0);
}

#[test]
fn a_wall_that_corrects_a_dead_reckoned_drift_never_steps_the_published_position() {
    // The receiver is 2.5 m east of the truth for its last minute, and the wall then puts
    // that right across the route at once in the filter.
    let run = |config: FusionSection| {
        let mut fusion = Fusion::new(&config, None);
        drive(
            &mut fusion,
            130.0,
            |t| (t < 60.0).then_some((2.5, 0.0)),
            1.0,
            |t| (t >= 90.0).then_some(0.0),
        )
    };
    let steps = |run: &Run| {
        run.jumps()
            .into_iter()
            .filter(|(t, _)| *t > 61.0)
            .map(|(_, j)| j)
            .fold(0.0, f64::max)
    };
    let smoothed = run(config(vec![wall(-5.0, "wall")]));
    let at_once = run(FusionSection {
        output_smoothing_s: 0.0,
        ..config(vec![wall(-5.0, "wall")])
    });
    assert!(steps(&at_once) > 1.0, "{}", at_once.worst_jump());
    assert!(steps(&smoothed) <= 0.06, "{}", smoothed.worst_jump());
    // It converges on the filter within seconds, and the covariance holds what is still
    // to come meanwhile.
    assert!(
        smoothed.max_error(100.0, 130.0) < 0.2,
        "{}",
        smoothed.max_error(100.0, 130.0)
    );
    for (t, p) in smoothed
        .samples
        .iter()
        .filter(|(t, _)| (90.0..100.0).contains(t))
    {
        let (e, n) = truth(*t);
        let d2 = (p.east_m - e).powi(2) / p.cov_en_m2[0] + (p.north_m - n).powi(2) / p.cov_en_m2[2];
        assert!(d2 < 16.0, "at {t}: {p:?}");
    }
}

/// A fix the gate refuses for its HDOP, with a stated error (PGRME) or only HDOP's.
fn degraded(t_s: f64, error: (f64, f64), stated: bool) -> (GpsFix, u64) {
    let (mut f, first) = fix(t_s, error, 1.5);
    f.usable = 0;
    f.unusable_reason = reason::HDOP_HIGH;
    f.hdop = 3.2;
    if stated {
        f.epe_h_m = 1.5 * std::f64::consts::SQRT_2;
    } else {
        f.epe_h_m = f64::NAN;
    }
    (f, first)
}

/// GPS lost from 60 s to 140 s, then back only as fixes the gate refuses for their HDOP.
fn lost_then_degraded(stated: bool) -> Run {
    let mut fusion = Fusion::new(&config(Vec::new()), None);
    drive_inputs(
        &mut fusion,
        200.0,
        1.02,
        |epoch| {
            if epoch < 60.0 {
                fix(epoch, wander(epoch), 1.5)
            } else if epoch < 140.0 {
                (no_fix(epoch), 0)
            } else {
                degraded(epoch, wander(epoch), stated)
            }
        },
        |_| Vec::new(),
    )
}

#[test]
fn a_lost_position_takes_the_fixes_the_gate_refuses_with_their_stated_error() {
    let run = lost_then_degraded(true);
    assert_eq!(
        run.sources(0.0, 200.0),
        [
            source::GPS,
            source::DEAD_RECKONING,
            source::NONE,
            source::GPS_DEGRADED
        ]
    );
    let last = run.samples.last().unwrap().1;
    assert_eq!(last.usable, 1);
    // Good to what the fixes state, and the covariance says so.
    let sigma = horizontal_sigma_of(&last.cov_en_m2);
    assert!((0.8..3.0).contains(&sigma), "{sigma}");
    assert!(
        run.max_error(150.0, 200.0) < 3.0 * sigma,
        "{}",
        run.max_error(150.0, 200.0)
    );
    // Fixes whose error is only HDOP's guess are not taken: the position stays lost.
    let hdop_only = lost_then_degraded(false);
    assert_eq!(
        hdop_only.sources(0.0, 200.0),
        [source::GPS, source::DEAD_RECKONING, source::NONE]
    );
}

#[test]
fn without_odometry_the_motion_model_alone_carries_the_position_only_briefly() {
    let mut fusion = Fusion::new(&config(Vec::new()), None);
    let mut samples = Vec::new();
    for i in 0..=(90 * 10) {
        let t = f64::from(i) / 10.0;
        if i % 10 == 4 {
            let epoch = t - 0.4;
            let p = if epoch < 60.0 {
                let (f, first) = fix(epoch, wander(epoch), 1.5);
                fusion.gps(&f, first)
            } else {
                fusion.gps(&no_fix(epoch), 0)
            };
            samples.push((t, p));
        }
        samples.extend(fusion.tick(ns(t)).map(|p| (t, p)));
    }
    let run = Run { samples };
    assert_eq!(
        run.sources(0.0, 90.0),
        [source::GPS, source::DEAD_RECKONING, source::NONE]
    );
    // `dead_reckoning_unaided_s` (5 s) after the last fix, not 60 s.
    let none_at = run
        .samples
        .iter()
        .find(|(_, p)| p.source == source::NONE && p.age_gps_s > 1.0)
        .unwrap()
        .1
        .age_gps_s;
    assert!((5.0..5.2).contains(&none_at), "{none_at}");
}
