//! Navigation in a closed loop: a kinematic robot driven by the guidance [`Nav`] gives it,
//! seen by a simulated GPS receiver with a compass and by simulated sonars, on routes with and
//! without obstacles. Deterministic: simulated time only (no sleeps, no threads), and the only
//! randomness is seeded.
//!
//! # What is modelled
//!
//! - **World**: a local east-north plane (metres) at lat 52.0, lon 4.0; obstacles are circles.
//!   Positions go to the receiver as WGS84 through [`EnuFrame::to_geodetic`].
//! - **Robot**: a unicycle (east, north, heading true). Every 50 ms step it applies the latest
//!   guidance sample: the heading turns at `turn_rate_dps` (positive = clockwise), the speed
//!   follows `speed_mps` under a 1 m/s² acceleration limit, and it drives along its heading.
//!   `stop`, `arrived`, `paused` and `no_route` mean speed 0 and no turn (the robot still
//!   brakes at 1 m/s²). A scenario can give the turn rate a first-order lag, as a motor
//!   controller's wheel-speed loop has.
//! - **GPS**: a fix every 200 ms (5 Hz) or 1 s (1 Hz), usable, with the robot's position, speed
//!   and course, and its heading as a compass heading (`heading_true_deg`, optionally with
//!   seeded noise of up to ±1°). When the receiver goes silent the gate's stale republication
//!   is fed as the daemon sends it (the last fix, `usable` 0, reason `stale`, once more than
//!   `stale_timeout_s` has passed and again every second); when fixes come back the gate
//!   settles for `settle_s` (reason `settling`) before a fix is usable again.
//! - **Sonars**: three sensors at the robot's reference point, yawed +35° (left sector), 0°
//!   (centre) and −35° (right sector), each a 30° cone (sampled by rays 1° apart) out to 5 m.
//!   Every 100 ms a picture gives each sector its sensor's nearest range (NaN when nothing is
//!   in range) and its level against `stop_m` 0.35 and `caution_m` 1.0, the thresholds carried
//!   in the picture. A sector can be made blind for a while.
//!
//! The robot is a point at its sonars: "clearance" is the distance from that point to the
//! nearest obstacle surface.
//!
//! # What is asserted, per scenario
//!
//! - Every waypoint is reached in order (`waypoint_index` steps 0, 1, … one at a time) and the
//!   route ends with `arrived` / `route_done`, within a time budget derived from the route.
//! - Overshoot: at no time while a waypoint is active (and, for the last, after arriving) is
//!   the robot more than 1 m past the finish line through it (perpendicular to the nominal leg
//!   from the previous waypoint, or from the start for the first).
//! - The final position is inside the last waypoint's radius or past its line.
//! - Clearance never falls below the stop distance.
//! - Chatter: sign changes of `turn_rate_dps` between consecutive non-zero samples, and changes
//!   between a left (`left`, `avoid_left`) and a right (`right`, `avoid_right`) command, stay
//!   within a bound derived from the route: the direction changes its turns need, plus two per
//!   turn and four per obstacle.
//! - Cross-track error on each leg, once 6 m along it (and not from 4 m before an obstacle on
//!   it on), is under 0.5 m.
//!
//! Each scenario prints one summary line (`cargo test -p umbrad --test nav_harness --
//! --nocapture`): time to finish, least clearance, largest overshoot (negative: the robot
//! arrived inside the radius, short of the line), sign and side changes with their bound, and
//! the largest settled cross-track error. `NAV_HARNESS_TRACE=<scenario name>` (or `all`) also
//! prints every guidance sample with the robot's state.

use umbra_msg::{
    fix_mode, guidance_command as cmd, guidance_reason as why, obstacle_flags, obstacle_level,
    reason, sonar_validity, GpsFix, Guidance, ObstacleSector, ObstacleState, SonarEntry,
};
use umbrad::geo::{angle_diff_deg, wrap_360, Enu, EnuFrame, Geodetic};
use umbrad::nav::config::{GuidanceSection, RouteSection, SonarFallback, WaypointEntry};
use umbrad::nav::Nav;

// ------------------------------------------------------------------------------------------
// Time
// ------------------------------------------------------------------------------------------

const MS: u64 = 1_000_000;
const S: u64 = 1_000 * MS;
/// The simulation step.
const DT_NS: u64 = 50 * MS;
/// The first instant: monotonic time 0 means "never" in the messages.
const T0_NS: u64 = S;
/// How long the simulation goes on after `arrived`, to see the robot come to rest.
const AFTER_ARRIVAL_NS: u64 = 3 * S;

/// Seconds since the start of a run.
fn since_start_s(t_ns: u64) -> f64 {
    (t_ns - T0_NS) as f64 / 1e9
}

/// The instant `s` seconds into a run, on the step grid.
fn at_s(s: f64) -> u64 {
    T0_NS + ((s * 1e9 / DT_NS as f64).round() as u64) * DT_NS
}

// ------------------------------------------------------------------------------------------
// World: points in the local plane, circular obstacles, leg geometry
// ------------------------------------------------------------------------------------------

/// The plane's origin.
const ORIGIN: Geodetic = Geodetic {
    lat_deg: 52.0,
    lon_deg: 4.0,
    h_m: 0.0,
};

/// A point in the world's plane, m east and north of [`ORIGIN`].
#[derive(Debug, Clone, Copy, PartialEq)]
struct P {
    e: f64,
    n: f64,
}

const fn p(e: f64, n: f64) -> P {
    P { e, n }
}

fn dist(a: P, b: P) -> f64 {
    (b.e - a.e).hypot(b.n - a.n)
}

/// Bearing from `a` to `b`, degrees true.
fn bearing(a: P, b: P) -> f64 {
    wrap_360((b.e - a.e).atan2(b.n - a.n).to_degrees())
}

/// How far `q` is along the leg `a` → `b` (its projection), m.
fn along(a: P, b: P, q: P) -> f64 {
    let l = dist(a, b);
    ((b.e - a.e) * (q.e - a.e) + (b.n - a.n) * (q.n - a.n)) / l
}

/// How far `q` is right of the leg `a` → `b`, m (negative: left).
fn cross(a: P, b: P, q: P) -> f64 {
    let l = dist(a, b);
    ((b.n - a.n) * (q.e - a.e) - (b.e - a.e) * (q.n - a.n)) / l
}

/// A circular obstacle.
#[derive(Debug, Clone, Copy)]
struct Circle {
    c: P,
    r: f64,
}

const fn circle(e: f64, n: f64, r: f64) -> Circle {
    Circle { c: p(e, n), r }
}

/// A row of touching circles of radius `r` from `a` to `b` (a wall).
fn wall(a: P, b: P, r: f64) -> Vec<Circle> {
    let count = (dist(a, b) / (1.6 * r)).ceil() as usize;
    (0..=count)
        .map(|i| {
            let s = i as f64 / count as f64;
            Circle {
                c: p(a.e + (b.e - a.e) * s, a.n + (b.n - a.n) * s),
                r,
            }
        })
        .collect()
}

/// Distance from `q` to the nearest obstacle surface, m (infinite without obstacles).
fn clearance(q: P, world: &[Circle]) -> f64 {
    world
        .iter()
        .map(|o| dist(q, o.c) - o.r)
        .fold(f64::INFINITY, f64::min)
}

fn geodetic(q: P) -> Geodetic {
    EnuFrame::new(ORIGIN).to_geodetic(Enu {
        e: q.e,
        n: q.n,
        u: 0.0,
    })
}

// ------------------------------------------------------------------------------------------
// Robot: a unicycle with an acceleration limit
// ------------------------------------------------------------------------------------------

/// The largest change of speed, m/s² (unless a scenario says otherwise).
const ACCEL_MPS2: f64 = 1.0;

#[derive(Debug, Clone, Copy)]
struct Robot {
    at: P,
    /// Degrees true.
    heading_deg: f64,
    speed_mps: f64,
    /// The turn rate the wheels give, deg/s.
    turn_rate_dps: f64,
}

/// Whether the motor controller drives on `command` (else: speed 0, no turn).
fn drives(command: u8) -> bool {
    !matches!(
        command,
        cmd::STOP | cmd::ARRIVED | cmd::PAUSED | cmd::NO_ROUTE
    )
}

impl Robot {
    /// One step of `dt_s` under guidance `g`, changing speed by at most `accel_mps2` and
    /// following the commanded turn rate with time constant `lag_s` (0: at once).
    fn drive(&mut self, g: &Guidance, dt_s: f64, accel_mps2: f64, lag_s: f64) {
        let (rate, speed) = if drives(g.command) {
            (g.turn_rate_dps, g.speed_mps.max(0.0))
        } else {
            (0.0, 0.0)
        };
        self.turn_rate_dps = if lag_s > 0.0 {
            self.turn_rate_dps + (rate - self.turn_rate_dps) * (1.0 - (-dt_s / lag_s).exp())
        } else {
            rate
        };
        self.heading_deg = wrap_360(self.heading_deg + self.turn_rate_dps * dt_s);
        let dv = (speed - self.speed_mps).clamp(-accel_mps2 * dt_s, accel_mps2 * dt_s);
        self.speed_mps += dv;
        let (s, c) = self.heading_deg.to_radians().sin_cos();
        self.at.e += self.speed_mps * dt_s * s;
        self.at.n += self.speed_mps * dt_s * c;
    }
}

// ------------------------------------------------------------------------------------------
// Sonars
// ------------------------------------------------------------------------------------------

/// The sensors' yaw in the body frame, degrees, left positive: left, centre and right sector.
const SONAR_YAW_DEG: [f64; 3] = [35.0, 0.0, -35.0];
const BEAM_HALF_WIDTH_DEG: f64 = 15.0;
const MAX_RANGE_M: f64 = 5.0;
const STOP_M: f64 = 0.35;
const CAUTION_M: f64 = 1.0;
/// The sonar cycle.
const SONAR_PERIOD_NS: u64 = 100 * MS;

/// The distance along the ray from `from` at `bearing_deg` to the first circle it meets
/// (infinite when none).
fn ray(from: P, bearing_deg: f64, world: &[Circle]) -> f64 {
    let (de, dn) = {
        let (s, c) = bearing_deg.to_radians().sin_cos();
        (s, c)
    };
    world
        .iter()
        .filter_map(|o| {
            let (fe, f_n) = (from.e - o.c.e, from.n - o.c.n);
            let b = fe * de + f_n * dn;
            let c = fe * fe + f_n * f_n - o.r * o.r;
            if c <= 0.0 {
                return Some(0.0); // Inside.
            }
            let disc = b * b - c;
            if disc < 0.0 {
                return None;
            }
            let t = -b - disc.sqrt();
            (t >= 0.0).then_some(t)
        })
        .fold(f64::INFINITY, f64::min)
}

/// The nearest echo of the sensor yawed `yaw_deg` (left positive), m; NaN beyond range.
fn sonar_range(robot: &Robot, yaw_deg: f64, world: &[Circle]) -> f64 {
    let axis = robot.heading_deg - yaw_deg;
    let rays = (2.0 * BEAM_HALF_WIDTH_DEG) as i32;
    let nearest = (0..=rays)
        .map(|k| ray(robot.at, axis - BEAM_HALF_WIDTH_DEG + k as f64, world))
        .fold(f64::INFINITY, f64::min);
    if nearest <= MAX_RANGE_M {
        nearest
    } else {
        f64::NAN
    }
}

/// The array's picture at `t_ns`; `blind`: the sector whose sensor is not usable.
fn picture(
    t_ns: u64,
    cycle: u64,
    robot: &Robot,
    world: &[Circle],
    blind: Option<usize>,
) -> ObstacleState {
    let mut s = ObstacleState::default();
    s.header.mono_ns = t_ns;
    s.cycle = cycle;
    s.caution_m = CAUTION_M;
    s.stop_m = STOP_M;
    s.sensor_count = 3;
    for (i, yaw) in SONAR_YAW_DEG.into_iter().enumerate() {
        let id = i as u8;
        if blind == Some(i) {
            s.sectors[i] = ObstacleSector {
                sensors_mask: 1 << id,
                usable_mask: 0,
                blind: 1,
                ..ObstacleSector::default()
            };
            s.sensors[i] = SonarEntry {
                id,
                validity: sonar_validity::ERROR,
                fresh: 1,
                age_ns: 0,
                ..SonarEntry::default()
            };
            s.flags |= obstacle_flags::BLIND | obstacle_flags::DEGRADED;
            continue;
        }
        let r = sonar_range(robot, yaw, world);
        let level = if r < STOP_M {
            obstacle_level::STOP
        } else if r < CAUTION_M {
            obstacle_level::CAUTION
        } else {
            obstacle_level::CLEAR
        };
        s.sectors[i] = ObstacleSector {
            nearest_m: r,
            nearest_sensor: if r.is_finite() { id as i8 } else { -1 },
            level,
            sensors_mask: 1 << id,
            usable_mask: 1 << id,
            blind: 0,
            ..ObstacleSector::default()
        };
        s.sensors[i] = SonarEntry {
            range_m: if r.is_finite() { r } else { MAX_RANGE_M },
            age_ns: 0,
            raw_value: -1,
            id,
            validity: if r.is_finite() {
                sonar_validity::OK
            } else {
                sonar_validity::CLEAR
            },
            fresh: 1,
            stuck: 0,
        };
        if level >= obstacle_level::CAUTION {
            s.flags |= obstacle_flags::CAUTION;
        }
        if level == obstacle_level::STOP {
            s.flags |= obstacle_flags::STOP;
        }
        if r.is_finite() && (s.nearest_range_m.is_nan() || r < s.nearest_range_m) {
            s.nearest_range_m = r;
            s.nearest_sensor = id as i8;
            s.nearest_sector = i as i8;
        }
    }
    s
}

// ------------------------------------------------------------------------------------------
// GPS: the receiver, its gate's staleness and settling, seeded noise
// ------------------------------------------------------------------------------------------

/// The gate's `stale_timeout_s` (its default).
const STALE_TIMEOUT_NS: u64 = 3 * S;
/// How often the gate repeats a stale fix.
const STALE_REPEAT_NS: u64 = S;

/// SplitMix64: a small seeded generator for the compass noise.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [-a, a].
    fn symmetric(&mut self, a: f64) -> f64 {
        let unit = (self.next() >> 11) as f64 / (1u64 << 53) as f64;
        a * (2.0 * unit - 1.0)
    }
}

/// A usable fix of `robot` at `t_ns`.
fn fix(t_ns: u64, robot: &Robot, compass_noise_deg: f64) -> GpsFix {
    let at = geodetic(robot.at);
    let mut f = GpsFix::default();
    f.header.mono_ns = t_ns;
    f.fix_mono_ns = t_ns;
    f.usable = 1;
    f.unusable_reason = reason::NONE;
    f.mode = fix_mode::FIX_3D;
    f.quality = 1;
    f.sats_used = 10;
    f.hdop = 0.8;
    f.lat_deg = at.lat_deg;
    f.lon_deg = at.lon_deg;
    f.speed_mps = robot.speed_mps;
    f.track_deg = robot.heading_deg;
    f.heading_true_deg = wrap_360(robot.heading_deg + compass_noise_deg);
    f
}

/// The gate's republication of `last` at `t_ns` once the receiver is silent.
fn stale(last: &GpsFix, t_ns: u64) -> GpsFix {
    let mut f = *last;
    f.header.mono_ns = t_ns;
    f.usable = 0;
    f.unusable_reason = reason::STALE;
    f
}

/// The receiver and its gate, as the daemon publishes their samples: a fix every period,
/// nothing while silent but the gate's stale republication, then settling fixes until the
/// gate passes them again.
struct Receiver {
    period_ns: u64,
    silent_ns: Option<(u64, u64)>,
    settle_ns: u64,
    compass_noise_deg: f64,
    last: Option<GpsFix>,
    stale_due_ns: Option<u64>,
    /// Fixes are usable from here on.
    usable_from_ns: u64,
    /// The gate called the position stale: the next fix starts settling over.
    reset: bool,
    next_fix_ns: u64,
}

impl Receiver {
    fn new(s: &Scenario) -> Self {
        Self {
            period_ns: s.gps_period_ns,
            silent_ns: s.gps_silent_s.map(|(a, b)| (at_s(a), at_s(b))),
            settle_ns: (s.settle_s * 1e9) as u64,
            compass_noise_deg: s.compass_noise_deg,
            last: None,
            stale_due_ns: None,
            usable_from_ns: 0,
            reset: false,
            next_fix_ns: T0_NS,
        }
    }

    /// The `gps` sample published at `t_ns`, if any.
    fn sample(&mut self, t_ns: u64, robot: &Robot, rng: &mut Rng) -> Option<GpsFix> {
        if self.silent_ns.is_some_and(|(a, b)| t_ns >= a && t_ns < b) {
            let (last, due) = (self.last?, self.stale_due_ns?);
            if t_ns < due {
                return None;
            }
            self.reset = true;
            self.stale_due_ns = Some(t_ns + STALE_REPEAT_NS);
            return Some(stale(&last, t_ns));
        }
        if t_ns < self.next_fix_ns {
            return None;
        }
        self.next_fix_ns = t_ns + self.period_ns;
        if self.reset {
            self.reset = false;
            self.usable_from_ns = t_ns + self.settle_ns;
        }
        let mut f = fix(t_ns, robot, rng.symmetric(self.compass_noise_deg));
        if t_ns < self.usable_from_ns {
            f.usable = 0;
            f.unusable_reason = reason::SETTLING;
        }
        self.last = Some(f);
        // The gate calls a fix stale once strictly more than the timeout has passed; the
        // republication goes out on the next simulation step.
        self.stale_due_ns = Some(t_ns + STALE_TIMEOUT_NS + 1);
        Some(f)
    }
}

// ------------------------------------------------------------------------------------------
// Scenarios and their run
// ------------------------------------------------------------------------------------------

/// One closed-loop run's set-up.
#[derive(Clone)]
struct Scenario {
    name: &'static str,
    start: P,
    start_heading_deg: f64,
    waypoints: Vec<P>,
    /// Every waypoint's radius; `None`: `[guidance] default_radius_m`.
    radius_m: Option<f64>,
    world: Vec<Circle>,
    /// Separate obstacles (a wall counts once), for the chatter bound.
    obstacle_count: usize,
    gps_period_ns: u64,
    /// The robot has its sonars (else `Nav` is built without).
    sonar: bool,
    compass_noise_deg: f64,
    seed: u64,
    guidance: GuidanceSection,
    /// The receiver is silent from .0 to .1 s into the run.
    gps_silent_s: Option<(f64, f64)>,
    /// The gate's `settle_s` after a silence.
    settle_s: f64,
    /// Sector .2 is blind from .0 to .1 s into the run.
    blind: Option<(f64, f64, usize)>,
    /// Time allowed beyond the route's own estimate, s (stops the scenario imposes).
    extra_budget_s: f64,
    /// The robot's acceleration limit, m/s².
    accel_mps2: f64,
    /// The time constant of the robot's turn rate, s.
    turn_lag_s: f64,
}

impl Scenario {
    fn new(name: &'static str, waypoints: Vec<P>) -> Self {
        Self {
            name,
            start: p(0.0, 0.0),
            start_heading_deg: 0.0,
            waypoints,
            radius_m: None,
            world: Vec::new(),
            obstacle_count: 0,
            gps_period_ns: 200 * MS,
            sonar: true,
            compass_noise_deg: 0.0,
            seed: 1,
            guidance: GuidanceSection::default(),
            gps_silent_s: None,
            settle_s: 10.0,
            blind: None,
            extra_budget_s: 0.0,
            accel_mps2: ACCEL_MPS2,
            turn_lag_s: 0.0,
        }
    }

    fn radius(&self) -> f64 {
        self.radius_m.unwrap_or(self.guidance.default_radius_m)
    }

    /// Leg `i`: from the previous waypoint (the start for the first) to waypoint `i`.
    fn leg(&self, i: usize) -> (P, P) {
        let from = if i == 0 {
            self.start
        } else {
            self.waypoints[i - 1]
        };
        (from, self.waypoints[i])
    }

    /// The turns the route asks for, degrees (positive: right): the first from the start
    /// heading onto the first leg, then one at each waypoint but the last.
    fn turns(&self) -> Vec<f64> {
        let mut turns = Vec::new();
        let mut heading = self.start_heading_deg;
        for i in 0..self.waypoints.len() {
            let (a, b) = self.leg(i);
            let course = bearing(a, b);
            turns.push(angle_diff_deg(course, heading));
            heading = course;
        }
        turns.retain(|t| t.abs() > self.guidance.dead_band_deg);
        turns
    }

    /// The chatter bound: the direction changes the turns need, plus two per turn and four
    /// per obstacle.
    fn chatter_bound(&self) -> usize {
        let turns = self.turns();
        let needed = turns
            .windows(2)
            .filter(|w| w[0].signum() != w[1].signum())
            .count();
        needed + 2 * turns.len() + 4 * self.obstacle_count
    }

    /// The time budget: the route at the approach speed where it slows, at cruise elsewhere,
    /// 2 s per 45° of turning (at most 45°/s), 25 s per obstacle, 1.3 times over, plus the
    /// scenario's own stops.
    fn budget_s(&self) -> f64 {
        let g = &self.guidance;
        let length: f64 = (0..self.waypoints.len())
            .map(|i| {
                let (a, b) = self.leg(i);
                dist(a, b)
            })
            .sum();
        let slow = g.approach_distance_m * self.waypoints.len() as f64;
        let drive = (length - slow).max(0.0) / g.cruise_speed_mps + slow / g.approach_speed_mps;
        let turning: f64 = self.turns().iter().map(|t| t.abs() / 45.0 * 2.0).sum();
        1.3 * (drive + turning + 25.0 * self.obstacle_count as f64) + self.extra_budget_s
    }

    fn nav(&self) -> Nav {
        let route = RouteSection {
            follow_receiver: false,
            waypoint: self
                .waypoints
                .iter()
                .enumerate()
                .map(|(i, &w)| {
                    let at = geodetic(w);
                    WaypointEntry {
                        lat: at.lat_deg,
                        lon: at.lon_deg,
                        name: format!("wp{i}"),
                        radius_m: self.radius_m,
                    }
                })
                .collect(),
        };
        Nav::new(&route, &self.guidance, self.sonar)
    }
}

/// A guidance sample with the robot's state when it was given.
#[derive(Debug, Clone, Copy)]
struct Sample {
    t_ns: u64,
    g: Guidance,
    robot: Robot,
    /// From `nav.gps` (else `nav.obstacles`, `nav.tick` or `nav.start`).
    from_gps: bool,
}

/// The robot at the end of one step.
#[derive(Debug, Clone, Copy)]
struct Step {
    t_ns: u64,
    robot: Robot,
}

/// What a run measured.
#[derive(Debug)]
struct Outcome {
    samples: Vec<Sample>,
    steps: Vec<Step>,
    /// When `arrived` came, s into the run.
    finished_s: Option<f64>,
    /// The waypoint indices in the order guidance named them (-1: none, at the end).
    index_sequence: Vec<i32>,
    /// Per waypoint: how far past its finish line the robot ever was while it was active (for
    /// the last, also after arriving), m (negative: never reached the line).
    overshoot_m: Vec<f64>,
    min_clearance_m: f64,
    /// Where and when (s into the run) the clearance was least.
    min_clearance_at: (P, f64),
    rate_sign_changes: usize,
    side_changes: usize,
    /// The largest settled cross-track error, m (NaN: no leg long enough to settle).
    settled_cross_track_m: f64,
    final_robot: Robot,
}

/// From here on, a leg's cross-track error counts, m along it.
const SETTLE_M: f64 = 6.0;
/// The cross-track error stops counting this far before an obstacle on the leg, m.
const OBSTACLE_MARGIN_M: f64 = 4.0;

fn run(s: &Scenario) -> Outcome {
    let mut nav = s.nav();
    let mut rng = Rng(s.seed);
    let mut robot = Robot {
        at: s.start,
        heading_deg: s.start_heading_deg,
        speed_mps: 0.0,
        turn_rate_dps: 0.0,
    };
    let deadline_ns = at_s(s.budget_s());
    let dt_s = DT_NS as f64 / 1e9;

    let mut samples = Vec::new();
    let mut steps = Vec::new();
    let first = nav.start(T0_NS);
    samples.push(Sample {
        t_ns: T0_NS,
        g: first,
        robot,
        from_gps: false,
    });
    let mut command = first;

    let mut receiver = Receiver::new(s);
    let mut cycle = 0;
    let mut next_picture_ns = T0_NS;

    let mut finished_ns = None;
    let mut t = T0_NS;
    while t <= deadline_ns && finished_ns.is_none_or(|f| t < f + AFTER_ARRIVAL_NS) {
        let mut updates: Vec<(Guidance, bool)> = Vec::new();
        // The daemon's core steps navigation at the deadlines it asks for; here they come at
        // the next step.
        if nav.next_deadline_ns().is_some_and(|due| due <= t) {
            updates.push((nav.tick(t), false));
        }
        if s.sonar && t >= next_picture_ns {
            next_picture_ns = t + SONAR_PERIOD_NS;
            let rel = since_start_s(t);
            let blind = s
                .blind
                .filter(|&(a, b, _)| rel >= a && rel < b)
                .map(|(_, _, sector)| sector);
            cycle += 1;
            let state = picture(t, cycle, &robot, &s.world, blind);
            updates.push((nav.obstacles(&state), false));
        }
        if let Some(f) = receiver.sample(t, &robot, &mut rng) {
            updates.push((nav.gps(&f, None), true));
        }
        for (g, from_gps) in updates {
            samples.push(Sample {
                t_ns: t,
                g,
                robot,
                from_gps,
            });
            if finished_ns.is_none() && g.command == cmd::ARRIVED {
                finished_ns = Some(t);
            }
            command = g;
        }
        robot.drive(&command, dt_s, s.accel_mps2, s.turn_lag_s);
        t += DT_NS;
        steps.push(Step { t_ns: t, robot });
    }
    measure(s, samples, steps, finished_ns, robot)
}

/// The figures of a run.
fn measure(
    s: &Scenario,
    samples: Vec<Sample>,
    steps: Vec<Step>,
    finished_ns: Option<u64>,
    final_robot: Robot,
) -> Outcome {
    let count = s.waypoints.len();
    let mut index_sequence: Vec<i32> = Vec::new();
    for x in &samples {
        if index_sequence.last() != Some(&x.g.waypoint_index) {
            index_sequence.push(x.g.waypoint_index);
        }
    }

    // The active waypoint at each step: the one the latest sample named (the last after
    // arriving).
    let mut overshoot_m = vec![f64::NEG_INFINITY; count];
    let mut settled_cross_track_m = f64::NAN;
    let mut min_clearance_m = clearance(s.start, &s.world);
    let mut min_clearance_at = (s.start, 0.0);
    let mut next_sample = 0;
    let mut active: i32 = 0;
    for step in &steps {
        while next_sample < samples.len() && samples[next_sample].t_ns < step.t_ns {
            active = samples[next_sample].g.waypoint_index;
            next_sample += 1;
        }
        let c = clearance(step.robot.at, &s.world);
        if c < min_clearance_m {
            min_clearance_m = c;
            min_clearance_at = (step.robot.at, since_start_s(step.t_ns));
        }
        let i = if active < 0 {
            count - 1
        } else {
            active as usize
        };
        let (a, b) = s.leg(i);
        let length = dist(a, b);
        let past = along(a, b, step.robot.at) - length;
        overshoot_m[i] = overshoot_m[i].max(past);
        if active < 0 {
            continue;
        }
        let here = along(a, b, step.robot.at);
        let blocked_from = s
            .world
            .iter()
            .filter(|o| cross(a, b, o.c).abs() < o.r + 3.0)
            .map(|o| along(a, b, o.c) - OBSTACLE_MARGIN_M)
            .fold(f64::INFINITY, f64::min);
        if here >= SETTLE_M && here <= length && here < blocked_from {
            let xt = cross(a, b, step.robot.at).abs();
            settled_cross_track_m = if settled_cross_track_m.is_nan() {
                xt
            } else {
                settled_cross_track_m.max(xt)
            };
        }
    }

    // Chatter, up to the arrival.
    let until = finished_ns.unwrap_or(u64::MAX);
    let mut rate_sign_changes = 0;
    let mut side_changes = 0;
    let mut last_rate = 0.0f64;
    let mut last_side = 0;
    for x in samples.iter().filter(|x| x.t_ns <= until) {
        let r = x.g.turn_rate_dps;
        if r != 0.0 {
            if last_rate != 0.0 && r.signum() != last_rate.signum() {
                rate_sign_changes += 1;
            }
            last_rate = r;
        }
        let side = match x.g.command {
            cmd::LEFT | cmd::AVOID_LEFT => -1,
            cmd::RIGHT | cmd::AVOID_RIGHT => 1,
            _ => 0,
        };
        if side != 0 {
            if last_side != 0 && side != last_side {
                side_changes += 1;
            }
            last_side = side;
        }
    }

    Outcome {
        samples,
        steps,
        finished_s: finished_ns.map(since_start_s),
        index_sequence,
        overshoot_m,
        min_clearance_m,
        min_clearance_at,
        rate_sign_changes,
        side_changes,
        settled_cross_track_m,
        final_robot,
    }
}

/// The largest overshoot allowed past a finish line, m.
const MAX_OVERSHOOT_M: f64 = 1.0;
/// The largest settled cross-track error allowed, m.
const MAX_CROSS_TRACK_M: f64 = 0.5;

impl Outcome {
    fn max_overshoot_m(&self) -> f64 {
        self.overshoot_m
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The scenario's summary line.
    fn summary(&self, s: &Scenario) -> String {
        let finished = self
            .finished_s
            .map_or("not finished".to_string(), |t| format!("{t:.1} s"));
        let clearance = if self.min_clearance_m.is_finite() {
            format!("{:.2} m", self.min_clearance_m)
        } else {
            "-".to_string()
        };
        format!(
            "{}: finished {finished} (budget {:.0} s), min clearance {clearance}, max overshoot \
             {:.2} m, turn-rate sign changes {} / side changes {} (bound {}), max settled \
             cross-track {:.2} m, final {:.2} m from the last waypoint",
            s.name,
            s.budget_s(),
            self.max_overshoot_m(),
            self.rate_sign_changes,
            self.side_changes,
            s.chatter_bound(),
            self.settled_cross_track_m,
            dist(self.final_robot.at, *s.waypoints.last().unwrap()),
        )
    }

    /// With `NAV_HARNESS_TRACE` set to the scenario's name (or `all`), every guidance sample,
    /// one a line.
    fn trace(&self, s: &Scenario) {
        let wanted = std::env::var("NAV_HARNESS_TRACE").unwrap_or_default();
        if wanted != s.name && wanted != "all" {
            return;
        }
        for x in &self.samples {
            let g = &x.g;
            println!(
                "{} {:7.2} s {} e {:6.2} n {:6.2} hdg {:6.1} v {:4.2} | {:11} {:16} wp {:2} \
                 rate {:6.1} speed {:4.2} err {:6.1} xt {:6.2} dist {:6.2} clear {:5.2}",
                s.name,
                since_start_s(x.t_ns),
                if x.from_gps { "gps" } else { "son" },
                x.robot.at.e,
                x.robot.at.n,
                x.robot.heading_deg,
                x.robot.speed_mps,
                cmd::name(g.command),
                why::name(g.reason),
                g.waypoint_index,
                g.turn_rate_dps,
                g.speed_mps,
                g.heading_error_deg,
                g.cross_track_m,
                g.distance_m,
                clearance(x.robot.at, &s.world),
            );
        }
    }

    /// The avoidance commands given, in order, each once per run of equal ones.
    fn avoidance(&self) -> Vec<u8> {
        let mut sides: Vec<u8> = Vec::new();
        for x in &self.samples {
            let c = x.g.command;
            if matches!(c, cmd::AVOID_LEFT | cmd::AVOID_RIGHT) && sides.last() != Some(&c) {
                sides.push(c);
            }
        }
        sides
    }

    /// For a receiver silent from `silent_from_s`: the time of the last fix before, and the
    /// first stop after it.
    fn silence(&self, silent_from_s: f64) -> (u64, &Sample) {
        let last_fix_ns = self
            .samples
            .iter()
            .filter(|x| x.from_gps && x.t_ns < at_s(silent_from_s))
            .map(|x| x.t_ns)
            .max()
            .expect("a fix before the silence");
        let stopped = self
            .samples
            .iter()
            .find(|x| x.t_ns > last_fix_ns && x.g.command == cmd::STOP)
            .expect("a stop after the last fix");
        (last_fix_ns, stopped)
    }

    /// The first sample at or after `t_ns`.
    fn sample_from(&self, t_ns: u64) -> &Sample {
        self.samples
            .iter()
            .find(|x| x.t_ns >= t_ns)
            .expect("a sample after that time")
    }

    /// The samples from `a_ns` (inclusive) to `b_ns` (exclusive).
    fn samples_between(&self, a_ns: u64, b_ns: u64) -> impl Iterator<Item = &Sample> {
        self.samples
            .iter()
            .filter(move |x| x.t_ns >= a_ns && x.t_ns < b_ns)
    }

    /// The robot at the end of the step that ends at `t_ns`.
    fn robot_at(&self, t_ns: u64) -> Robot {
        self.steps
            .iter()
            .find(|x| x.t_ns >= t_ns)
            .expect("a step at that time")
            .robot
    }
}

/// Runs `s`, prints its summary and checks everything common to all scenarios.
fn run_and_check(s: &Scenario) -> Outcome {
    let o = run(s);
    o.trace(s);
    println!("{}", o.summary(s));
    check(s, &o);
    o
}

fn check(s: &Scenario, o: &Outcome) {
    let name = s.name;
    let budget = s.budget_s();
    let last = o.samples.last().unwrap();
    let finished = o.finished_s.unwrap_or_else(|| {
        let held = o
            .samples
            .iter()
            .rev()
            .take_while(|x| (x.g.command, x.g.reason) == (last.g.command, last.g.reason))
            .last()
            .unwrap();
        panic!(
            "{name}: not arrived within {budget:.0} s: {} ({}) at {:?} since {:.1} s",
            cmd::name(last.g.command),
            why::name(last.g.reason),
            last.robot.at,
            since_start_s(held.t_ns)
        )
    });
    assert!(finished <= budget, "{name}: {finished} s > {budget} s");
    // In order, one at a time, then done.
    let count = s.waypoints.len() as i32;
    let expected: Vec<i32> = (0..count).chain([-1]).collect();
    assert_eq!(
        o.index_sequence, expected,
        "{name}: waypoints reached out of order or not all"
    );
    let last = o.samples.last().unwrap();
    assert_eq!(
        (last.g.command, last.g.reason),
        (cmd::ARRIVED, why::ROUTE_DONE),
        "{name}: the route ends arrived"
    );
    assert_eq!(o.final_robot.speed_mps, 0.0, "{name}: at rest at the end");

    for (i, &over) in o.overshoot_m.iter().enumerate() {
        assert!(
            over <= MAX_OVERSHOOT_M,
            "{name}: {over:.2} m past waypoint {i}'s finish line"
        );
    }
    let (a, b) = s.leg(s.waypoints.len() - 1);
    let end = o.final_robot.at;
    assert!(
        dist(end, b) <= s.radius() || along(a, b, end) >= dist(a, b),
        "{name}: the robot ends at {end:?}, short of the last waypoint {b:?}"
    );
    let (where_, when) = o.min_clearance_at;
    assert!(
        o.min_clearance_m >= STOP_M,
        "{name}: {:.2} m from an obstacle, at {where_:?}, {when:.2} s",
        o.min_clearance_m
    );
    let bound = s.chatter_bound();
    assert!(
        o.rate_sign_changes <= bound,
        "{name}: {} turn-rate sign changes > {bound}",
        o.rate_sign_changes
    );
    assert!(
        o.side_changes <= bound,
        "{name}: {} left/right changes > {bound}",
        o.side_changes
    );
    assert!(
        o.settled_cross_track_m.is_nan() || o.settled_cross_track_m <= MAX_CROSS_TRACK_M,
        "{name}: settled cross-track error {:.2} m",
        o.settled_cross_track_m
    );
}

// ------------------------------------------------------------------------------------------
// Routes
// ------------------------------------------------------------------------------------------

fn straight() -> Vec<P> {
    vec![p(0.0, 30.0)]
}

fn ell() -> Vec<P> {
    vec![p(0.0, 20.0), p(20.0, 20.0)]
}

/// Clockwise, back to the start.
fn square() -> Vec<P> {
    vec![p(0.0, 20.0), p(20.0, 20.0), p(20.0, 0.0), p(0.0, 0.0)]
}

/// Turns of 156°, −132° and 132°.
fn zig_zag() -> Vec<P> {
    vec![p(0.0, 20.0), p(8.0, 2.0), p(16.0, 20.0), p(24.0, 2.0)]
}

// ------------------------------------------------------------------------------------------
// Scenarios without obstacles
// ------------------------------------------------------------------------------------------

#[test]
fn straight_leg() {
    let o = run_and_check(&Scenario::new("straight_leg", straight()));
    assert_eq!(o.rate_sign_changes, 0, "nothing to turn for");
}

#[test]
fn straight_leg_without_sonars() {
    run_and_check(&Scenario {
        sonar: false,
        ..Scenario::new("straight_leg_without_sonars", straight())
    });
}

#[test]
fn l_shaped_route_turns_right_once() {
    run_and_check(&Scenario::new("l_shaped_route", ell()));
}

#[test]
fn square_returns_to_the_start() {
    let s = Scenario {
        compass_noise_deg: 1.0,
        seed: 7,
        ..Scenario::new("square_5hz", square())
    };
    let o = run_and_check(&s);
    assert!(dist(o.final_robot.at, s.start) <= s.radius());
}

#[test]
fn square_at_1_hz_gps() {
    let s = Scenario {
        gps_period_ns: S,
        compass_noise_deg: 1.0,
        seed: 7,
        ..Scenario::new("square_1hz", square())
    };
    let o = run_and_check(&s);
    assert!(dist(o.final_robot.at, s.start) <= s.radius());
}

#[test]
fn square_at_1_hz_gps_with_a_lagging_turn_rate() {
    run_and_check(&Scenario {
        gps_period_ns: S,
        compass_noise_deg: 1.0,
        seed: 11,
        turn_lag_s: 0.3,
        ..Scenario::new("square_1hz_lag", square())
    });
}

#[test]
fn square_at_5_hz_gps_with_a_lagging_turn_rate() {
    run_and_check(&Scenario {
        compass_noise_deg: 1.0,
        seed: 5,
        turn_lag_s: 0.3,
        ..Scenario::new("square_5hz_lag", square())
    });
}

#[test]
fn square_with_small_radii_relies_on_the_finish_line() {
    run_and_check(&Scenario {
        radius_m: Some(0.5),
        ..Scenario::new("square_radius_0.5", square())
    });
}

#[test]
fn zig_zag_with_sharp_turns() {
    run_and_check(&Scenario::new("zig_zag_5hz", zig_zag()));
}

#[test]
fn zig_zag_at_1_hz_gps() {
    run_and_check(&Scenario {
        gps_period_ns: S,
        ..Scenario::new("zig_zag_1hz", zig_zag())
    });
}

#[test]
fn l_shaped_route_with_a_fix_every_2_s() {
    run_and_check(&Scenario {
        gps_period_ns: 2 * S,
        ..Scenario::new("l_shaped_route_0.5hz", ell())
    });
}

#[test]
fn starting_facing_away_turns_round_on_the_spot() {
    let s = Scenario {
        start_heading_deg: 180.0,
        compass_noise_deg: 1.0,
        seed: 3,
        ..Scenario::new("facing_away", ell())
    };
    let o = run_and_check(&s);
    // While more than 90° off its course the robot turns on the spot: it drives off only once
    // the error is under 90°, and never backwards along the leg.
    let off = o
        .samples
        .iter()
        .find(|x| x.from_gps && x.g.heading_error_deg.abs() < 90.0)
        .expect("the robot turns toward the first leg");
    assert!(
        dist(off.robot.at, s.start) < 0.05,
        "{:?} when the error is under 90°",
        off.robot.at
    );
    let (a, b) = s.leg(0);
    let back = o
        .steps
        .iter()
        .map(|x| along(a, b, x.robot.at))
        .fold(f64::INFINITY, f64::min);
    assert!(back > -0.05, "{back:.2} m behind the start");
}

// ------------------------------------------------------------------------------------------
// Scenarios with obstacles
// ------------------------------------------------------------------------------------------

#[test]
fn obstacle_exactly_on_the_leg() {
    let o = run_and_check(&Scenario {
        world: vec![circle(0.0, 12.0, 0.5)],
        obstacle_count: 1,
        ..Scenario::new("obstacle_on_leg", straight())
    });
    // Symmetric: one side chosen and kept.
    assert_eq!(o.avoidance().len(), 1, "{:?}", o.avoidance());
}

#[test]
fn obstacle_offset_to_one_side_of_the_leg() {
    let o = run_and_check(&Scenario {
        world: vec![circle(0.6, 12.0, 0.5)],
        obstacle_count: 1,
        ..Scenario::new("obstacle_offset", straight())
    });
    // Right of the leg: avoided to the left, and only to the left.
    assert_eq!(o.avoidance(), vec![cmd::AVOID_LEFT]);
}

#[test]
fn two_obstacles_in_a_row() {
    let o = run_and_check(&Scenario {
        world: vec![circle(0.0, 10.0, 0.5), circle(0.0, 17.0, 0.5)],
        obstacle_count: 2,
        ..Scenario::new("two_obstacles", straight())
    });
    // Each passed on one side: at most one change of side between the two.
    assert!(o.avoidance().len() <= 2, "{:?}", o.avoidance());
}

#[test]
fn a_wall_across_part_of_the_leg_is_gone_round() {
    let o = run_and_check(&Scenario {
        world: wall(p(-1.0, 12.0), p(3.0, 12.0), 0.25),
        obstacle_count: 1,
        ..Scenario::new("wall", straight())
    });
    assert_eq!(o.avoidance().len(), 1, "{:?}", o.avoidance());
}

// ------------------------------------------------------------------------------------------
// Failures of the inputs
// ------------------------------------------------------------------------------------------

#[test]
fn gps_silence_stops_the_robot_and_navigation_resumes() {
    let (silent_from, silent_to) = (10.0, 16.0);
    let s = Scenario {
        gps_silent_s: Some((silent_from, silent_to)),
        extra_budget_s: (silent_to - silent_from) + 10.0,
        ..Scenario::new("gps_silence", vec![p(0.0, 40.0)])
    };
    let o = run_and_check(&s);
    let config = &s.guidance;
    let (last_fix_ns, stopped) = o.silence(silent_from);
    assert_eq!(stopped.g.reason, why::STALE_POSITION, "{:?}", stopped.g);
    assert!(
        stopped.t_ns - last_fix_ns <= (config.max_fix_age_s * 1e9) as u64 + SONAR_PERIOD_NS,
        "stopped {} s after the last fix",
        (stopped.t_ns - last_fix_ns) as f64 / 1e9
    );
    // The gate's republications say stale and stop.
    let republished: Vec<&Sample> = o
        .samples_between(at_s(silent_from), at_s(silent_to))
        .filter(|x| x.from_gps)
        .collect();
    assert!(!republished.is_empty());
    for x in &republished {
        assert_eq!(
            (x.g.command, x.g.reason, x.g.speed_mps),
            (cmd::STOP, why::STALE_POSITION, 0.0)
        );
    }
    // Stopped within a braking distance and at rest until fixes are usable again.
    let braked_ns = stopped.t_ns + S;
    let rest = o.robot_at(braked_ns);
    assert_eq!(rest.speed_mps, 0.0);
    let usable_again_ns = at_s(silent_to + s.settle_s);
    for x in o.samples_between(stopped.t_ns, usable_again_ns) {
        assert_eq!(x.g.command, cmd::STOP, "{:?}", x.g);
    }
    let before_resume = o.robot_at(usable_again_ns - DT_NS);
    assert!(
        dist(rest.at, before_resume.at) < 1e-9,
        "moved while stopped"
    );
    // Settling fixes are no position yet; then the route goes on.
    let settling = o.sample_from(at_s(silent_to + 1.0));
    assert_eq!(settling.g.reason, why::NO_POSITION, "{:?}", settling.g);
    let resumed = o.sample_from(usable_again_ns + S);
    assert!(drives(resumed.g.command), "{:?}", resumed.g);
    let driven_blind = dist(o.robot_at(last_fix_ns).at, rest.at);
    println!(
        "gps_silence: stopped {:.2} s after the last fix, {driven_blind:.2} m driven on it",
        (stopped.t_ns - last_fix_ns) as f64 / 1e9
    );
}

#[test]
fn gps_silence_without_sonars_stops_within_max_fix_age() {
    let (silent_from, silent_to) = (10.0, 16.0);
    let s = Scenario {
        sonar: false,
        gps_silent_s: Some((silent_from, silent_to)),
        extra_budget_s: (silent_to - silent_from) + 10.0,
        ..Scenario::new("gps_silence_without_sonars", vec![p(0.0, 40.0)])
    };
    let o = run(&s);
    println!("{}", o.summary(&s));
    let (last_fix_ns, stopped) = o.silence(silent_from);
    let after_s = (stopped.t_ns - last_fix_ns) as f64 / 1e9;
    let driven_blind = dist(o.robot_at(last_fix_ns).at, o.robot_at(stopped.t_ns + S).at);
    println!(
        "gps_silence_without_sonars: stopped {after_s:.2} s after the last fix \
         ({}), {driven_blind:.2} m driven on it",
        why::name(stopped.g.reason)
    );
    check(&s, &o);
    assert!(
        after_s <= s.guidance.max_fix_age_s + 0.2,
        "the stop came {after_s:.2} s after the last fix, the position was stale after {} s",
        s.guidance.max_fix_age_s
    );
}

#[test]
fn a_blind_sonar_sector_stops_the_robot() {
    let (blind_from, blind_to) = (8.0, 12.0);
    let s = Scenario {
        blind: Some((blind_from, blind_to, 2)),
        extra_budget_s: blind_to - blind_from,
        ..Scenario::new("sonar_blind_stop", straight())
    };
    let o = run_and_check(&s);
    let first = o.sample_from(at_s(blind_from));
    assert_eq!(
        (first.g.command, first.g.reason, first.g.speed_mps),
        (cmd::STOP, why::SONAR_BLIND, 0.0)
    );
    for x in o.samples_between(at_s(blind_from), at_s(blind_to)) {
        assert_eq!((x.g.command, x.g.reason), (cmd::STOP, why::SONAR_BLIND));
    }
    let rest = o.robot_at(at_s(blind_from + 1.0));
    assert_eq!(rest.speed_mps, 0.0, "braked within a second");
    let before = o.robot_at(at_s(blind_to));
    assert!(dist(rest.at, before.at) < 1e-9, "moved while blind");
    assert!(drives(o.sample_from(at_s(blind_to)).g.command));
}

#[test]
fn a_blind_sonar_sector_set_to_slow_goes_on_slowly() {
    let (blind_from, blind_to) = (8.0, 14.0);
    let s = Scenario {
        blind: Some((blind_from, blind_to, 0)),
        guidance: GuidanceSection {
            sonar_blind: SonarFallback::Slow,
            ..GuidanceSection::default()
        },
        ..Scenario::new("sonar_blind_slow", straight())
    };
    let o = run_and_check(&s);
    let slow = s.guidance.slow_speed_mps;
    for x in o.samples_between(at_s(blind_from), at_s(blind_to)) {
        assert_eq!(x.g.reason, why::SONAR_BLIND, "{:?}", x.g);
        assert!(drives(x.g.command) && x.g.speed_mps <= slow, "{:?}", x.g);
    }
    let robot = o.robot_at(at_s(blind_to));
    assert!((robot.speed_mps - slow).abs() < 1e-9, "{robot:?}");
}
