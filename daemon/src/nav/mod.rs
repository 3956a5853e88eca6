//! Navigation: the route ([`route`]), the heading ([`heading`]), the steering law
//! ([`steer`]) and obstacle avoidance ([`avoid`]), joined by [`Nav`] into one `guidance`
//! sample after every position, heading or obstacle update and every control request.
//!
//! Following a route: the leg runs from where it started (the previous waypoint, or where the
//! robot was when the route was loaded, resumed or re-planned) to the active waypoint. A
//! waypoint is reached inside its arrival radius or, with `finish_line`, once the robot is
//! past the line through the waypoint perpendicular to the leg (ArduPilot's and RMB's rule; a
//! radius alone makes a robot that misses it circle back). The robot steers toward a point
//! `lookahead_m` ahead of its projection on the leg, so it converges on the leg rather than
//! homing on the waypoint from wherever it drifted. Geometry is WGS84 through a local ENU
//! frame at the robot ([`crate::geo`]).
//!
//! Never steer on what is not known: no route, a pause, no usable or a stale position, no true
//! heading, an obstacle inside the stop distance, a blind sonar array set to stop: each gives
//! its command and reason, with speed 0. What goes stale with time alone (the position, the
//! heading, the obstacle picture) is noticed at the instant it does: [`Nav::next_deadline_ns`]
//! says when, and [`Nav::tick`] gives the guidance then, so a receiver that goes silent stops
//! the robot `max_fix_age_s` after its last fix even without a sonar cycle to notice it.
//!
//! Pure: no I/O, no clock; time comes from the updates.

pub mod avoid;
pub mod config;
pub mod heading;
pub mod route;
pub mod steer;

use umbra_msg::control::{command, status, ControlReply, RouteWaypoint};
use umbra_msg::{guidance_command as cmd, guidance_reason as why, reason, GpsFix, Guidance};
use umbra_msg::{heading_source, ObstacleState};

use crate::geo::{along_track_m, angle_diff_deg, bearing_deg, cross_track_m, distance_m};
use crate::geo::{EnuFrame, Geodetic};
use crate::gps::epoch::RouteStatus;
use avoid::{Action, Avoidance, ObstacleView, Side, Tuning};
use config::{GuidanceSection, RouteSection, SonarFallback};
use heading::{Heading, HeadingSelector};
use route::{Route, Waypoint};
use steer::Steer;

/// The fused heading steers only while its variance is under this, deg² (15° 1σ).
pub const MAX_FUSED_HEADING_VAR_DEG2: f64 = 225.0;

/// A route turning by more than this at a waypoint is approached at the approach speed,
/// degrees.
const SLOW_TURN_DEG: f64 = 30.0;
/// A horizontal 1σ (largest axis) times this is the radius that holds 95% of the error (the
/// chi-square quantile of 2 degrees of freedom, 5.99, square-rooted).
const SIGMA_TO_95_RADIUS: f64 = 2.4477;

/// The position guidance works from.
#[derive(Debug, Clone, Copy)]
struct Position {
    at: Geodetic,
    fix_mono_ns: u64,
    utc_ns: i64,
    /// From degraded fixes, within the corridor: steer by it slowly.
    degraded: bool,
}

/// The last GPS sample's say on the position.
#[derive(Debug, Clone, Copy)]
enum Fixed {
    /// Nothing heard yet.
    Nothing,
    /// The gate refuses the fix (or it has no position); `stale` when for silence.
    Unusable { stale: bool },
    /// A usable position.
    Usable(Position),
}

/// A route being followed.
#[derive(Debug, Clone)]
struct Active {
    waypoints: Vec<Waypoint>,
    reached: Vec<bool>,
    /// The active waypoint; `waypoints.len()` when done.
    index: usize,
    /// Where the leg to the active waypoint starts; `None` until a position is known.
    origin: Option<Geodetic>,
    /// The route is the receiver's (RMB).
    receiver: bool,
}

impl Active {
    fn new(route: &Route, receiver: bool) -> Self {
        Self {
            waypoints: route.waypoints().to_vec(),
            reached: vec![false; route.len()],
            index: 0,
            origin: None,
            receiver,
        }
    }

    fn done(&self) -> bool {
        self.index >= self.waypoints.len()
    }

    /// Counts the active waypoint as reached; the next leg starts at it.
    fn reach(&mut self) {
        if let Some(w) = self.waypoints.get(self.index) {
            self.reached[self.index] = true;
            self.origin = Some(geodetic(w));
            self.index += 1;
        }
    }

    /// Whether the robot must slow before waypoint `i`: the route ends or turns there.
    fn slow_at(&self, i: usize) -> bool {
        let (Some(w), Some(next)) = (self.waypoints.get(i), self.waypoints.get(i + 1)) else {
            return true;
        };
        let Some(from) = (if i == 0 {
            self.origin
        } else {
            self.waypoints.get(i - 1).map(geodetic)
        }) else {
            return false;
        };
        let (w, next) = (geodetic(w), geodetic(next));
        let frame = EnuFrame::new(w);
        let o = frame.to_enu(&w);
        let inbound = bearing_deg(frame.to_enu(&from), o);
        let outbound = bearing_deg(o, frame.to_enu(&next));
        angle_diff_deg(outbound, inbound).abs() > SLOW_TURN_DEG
    }
}

fn geodetic(w: &Waypoint) -> Geodetic {
    Geodetic {
        lat_deg: w.lat_deg,
        lon_deg: w.lon_deg,
        h_m: 0.0,
    }
}

/// The navigation state.
#[derive(Debug)]
pub struct Nav {
    config: GuidanceSection,
    follow_receiver: bool,
    /// Whether the robot has sonars: without, there is nothing to avoid with.
    sonar: bool,
    route: Option<Active>,
    paused: bool,
    fixed: Fixed,
    headings: HeadingSelector,
    heading: Option<Heading>,
    obstacles: Option<ObstacleState>,
    /// The measured interval between heading updates, s.
    heading_period_s: Option<f64>,
    steer: Steer,
    avoid: Avoidance,
    /// The last sample, for the status line and the deadlines.
    last: Option<Guidance>,
}

/// Where guidance stands before the steering law: what the robot should do and why, with what
/// is known of the geometry.
struct Decision {
    command: u8,
    reason: u8,
    turn_rate_dps: f64,
    speed_mps: f64,
    heading_error_deg: f64,
}

impl Decision {
    fn stop(command: u8, reason: u8) -> Self {
        Self {
            command,
            reason,
            turn_rate_dps: 0.0,
            speed_mps: 0.0,
            heading_error_deg: f64::NAN,
        }
    }
}

/// The geometry of the active leg from the robot.
#[derive(Debug, Clone, Copy)]
struct Leg {
    bearing_deg: f64,
    distance_m: f64,
    cross_track_m: f64,
    /// The course to steer: to the look-ahead point on the leg.
    course_deg: f64,
}

impl Nav {
    /// Navigation as configured; `sonar` says whether the robot has a sonar array.
    pub fn new(route: &RouteSection, guidance: &GuidanceSection, sonar: bool) -> Self {
        Self {
            config: guidance.clone(),
            follow_receiver: route.follow_receiver,
            sonar,
            route: route.route().map(|r| Active::new(&r, false)),
            paused: false,
            fixed: Fixed::Nothing,
            headings: HeadingSelector::new(
                guidance.declination_deg,
                guidance.cog_min_speed_mps,
                guidance.max_fix_age_s,
            ),
            heading: None,
            obstacles: None,
            heading_period_s: None,
            steer: Steer::default(),
            avoid: Avoidance::default(),
            last: None,
        }
    }

    /// This part of the status line, e.g. `nav: forward to 2/5 Gate, 41.8 m; `.
    pub fn status(&self, line: &mut String) {
        use std::fmt::Write as _;
        let Some(g) = &self.last else {
            return;
        };
        let _ = write!(line, "nav: {}", cmd::name(g.command));
        if g.waypoint_index >= 0 {
            let _ = write!(line, " to {}/{}", g.waypoint_index + 1, g.waypoint_count);
            let name = umbra_msg::fixed_str(&g.waypoint_name);
            if !name.is_empty() {
                let _ = write!(line, " {name}");
            }
            if g.distance_m.is_finite() {
                let _ = write!(line, ", {:.1} m", g.distance_m);
            }
        }
        if g.reason != why::NONE {
            let _ = write!(line, " ({})", why::name(g.reason));
        }
        line.push_str("; ");
    }

    /// The first sample, at the daemon's start.
    pub fn start(&mut self, mono_ns: u64) -> Guidance {
        self.guide(mono_ns)
    }

    /// A `gps` sample was published (with the receiver's route at that epoch, from RMB).
    pub fn gps(&mut self, fix: &GpsFix, receiver: Option<&RouteStatus>) -> Guidance {
        let now = fix.header.mono_ns;
        self.fixed = if fix.usable == 1 && fix.lat_deg.is_finite() && fix.lon_deg.is_finite() {
            Fixed::Usable(Position {
                at: Geodetic {
                    lat_deg: fix.lat_deg,
                    lon_deg: fix.lon_deg,
                    h_m: 0.0,
                },
                fix_mono_ns: fix.fix_mono_ns,
                utc_ns: fix.header.utc_ns,
                degraded: false,
            })
        } else {
            Fixed::Unusable {
                stale: fix.unusable_reason == reason::STALE,
            }
        };
        // A stale republication carries the old epoch's values: they say nothing new.
        if fix.unusable_reason != reason::STALE {
            let heading = self.headings.update(fix);
            self.measure_heading_period(heading);
            self.heading = heading;
            if self.follow_receiver {
                self.follow(receiver);
            }
        }
        self.guide(now)
    }

    /// The receiver's route at a `gps` sample, when guidance steers by the fused position:
    /// with `follow_receiver`, a new destination or an arrival flag moves the route on.
    pub fn receiver(&mut self, fix: &GpsFix, receiver: Option<&RouteStatus>) {
        if self.follow_receiver && fix.unusable_reason != reason::STALE {
            self.follow(receiver);
        }
    }

    /// A `position` sample was published: guidance steers by it and by its heading (source
    /// `fused`) while its heading variance is under [`MAX_FUSED_HEADING_VAR_DEG2`].
    pub fn position(&mut self, p: &umbra_msg::Position) -> Guidance {
        let now = p.header.mono_ns;
        // A degraded position is steered by only while its 95% error fits the corridor.
        let degraded = p.source == umbra_msg::position_source::GPS_DEGRADED;
        let fits = !degraded
            || (crate::fusion::horizontal_sigma_of(&p.cov_en_m2) * SIGMA_TO_95_RADIUS
                <= self.config.corridor_m);
        self.fixed = if p.usable == 1 && fits && p.lat_deg.is_finite() && p.lon_deg.is_finite() {
            Fixed::Usable(Position {
                at: Geodetic {
                    lat_deg: p.lat_deg,
                    lon_deg: p.lon_deg,
                    h_m: 0.0,
                },
                fix_mono_ns: now,
                utc_ns: p.header.utc_ns,
                degraded,
            })
        } else {
            Fixed::Unusable { stale: false }
        };
        let known = p.heading_deg.is_finite()
            && p.var_heading_deg2.is_finite()
            && p.var_heading_deg2 <= MAX_FUSED_HEADING_VAR_DEG2;
        let heading = known.then_some(Heading {
            deg: p.heading_deg,
            source: heading_source::FUSED,
            mono_ns: now,
        });
        self.measure_heading_period(heading);
        if heading.is_some()
            || self
                .heading
                .is_some_and(|h| h.source == heading_source::FUSED)
        {
            self.heading = heading;
        }
        self.guide(now)
    }

    /// Measures the interval between headings from `heading` and the one before it.
    fn measure_heading_period(&mut self, heading: Option<Heading>) {
        if let (Some(new), Some(old)) = (heading, self.heading) {
            let gap_ns = new.mono_ns.saturating_sub(old.mono_ns);
            if gap_ns > 0 && gap_ns <= self.max_fix_age_ns() {
                self.heading_period_s = Some(gap_ns as f64 / 1e9);
            }
        }
    }

    /// An `obstacles` sample was published.
    pub fn obstacles(&mut self, state: &ObstacleState) -> Guidance {
        self.obstacles = Some(*state);
        self.guide(state.header.mono_ns)
    }

    /// When guidance next changes with time alone, CLOCK_MONOTONIC ns: the position, the
    /// heading or the obstacle picture goes stale, or a stop at an obstacle has been waited
    /// out. `None` while nothing is steered (no route, paused, arrived, stopped but for an
    /// obstacle being waited out).
    pub fn next_deadline_ns(&self) -> Option<u64> {
        let last = self.last.as_ref()?;
        let route = self.route.as_ref()?;
        if self.paused || route.done() {
            return None;
        }
        let escape = if self.sonar {
            self.avoid.escape_due_ns(self.tuning())
        } else {
            None
        };
        // Stopped, time alone can only keep the robot stopped, but for a stop at an obstacle
        // that is waited out.
        if matches!(last.command, cmd::STOP) {
            return escape.filter(|&due| due > last.header.mono_ns && due < u64::MAX);
        }
        let fix_age = self.max_fix_age_ns();
        let position = match self.fixed {
            Fixed::Usable(p) => Some(p.fix_mono_ns.saturating_add(fix_age + 1)),
            _ => None,
        };
        let heading = self.heading.map(|h| h.mono_ns.saturating_add(fix_age + 1));
        let obstacles = if self.sonar {
            let max_age = self.max_obstacle_age_ns();
            self.obstacles
                .map(|o| o.header.mono_ns.saturating_add(max_age + 1))
        } else {
            None
        };
        [position, heading, obstacles, escape]
            .into_iter()
            .flatten()
            .filter(|&due| due > last.header.mono_ns && due < u64::MAX)
            .min()
    }

    /// The guidance at `now_ns`, when [`Nav::next_deadline_ns`] has come.
    pub fn tick(&mut self, now_ns: u64) -> Guidance {
        self.guide(now_ns)
    }

    fn max_fix_age_ns(&self) -> u64 {
        (self.config.max_fix_age_s * 1e9).round() as u64
    }

    fn max_obstacle_age_ns(&self) -> u64 {
        (self.config.max_obstacle_age_s * 1e9).round() as u64
    }

    fn tuning(&self) -> Tuning {
        Tuning {
            clear_m: self.config.avoid_clear_m,
            // Saturates: `inf` waits for good.
            wait_ns: (self.config.obstacle_wait_s * 1e9) as u64,
        }
    }

    /// Takes the receiver's route: a new destination becomes the active waypoint (the one
    /// before it reached); the receiver's arrival flag reaches it.
    fn follow(&mut self, receiver: Option<&RouteStatus>) {
        let Some(r) = receiver.filter(|r| r.valid) else {
            return;
        };
        let finite = |v: Option<f64>| v.filter(|v| v.is_finite());
        let (Some(lat_deg), Some(lon_deg)) = (finite(r.dest_lat_deg), finite(r.dest_lon_deg))
        else {
            return;
        };
        let waypoint = Waypoint {
            name: r.destination.as_str().to_string(),
            lat_deg,
            lon_deg,
            radius_m: None,
        };
        let active = self.route.get_or_insert_with(|| Active {
            waypoints: Vec::new(),
            reached: Vec::new(),
            index: 0,
            origin: None,
            receiver: true,
        });
        let current = active
            .waypoints
            .last()
            .filter(|w| w.name == waypoint.name && w.lat_deg == lat_deg && w.lon_deg == lon_deg);
        if current.is_none() {
            if let Some(last) = active.reached.last_mut() {
                *last = true;
            }
            if active.waypoints.len() == umbra_msg::control::MAX_ROUTE_WAYPOINTS {
                active.waypoints.remove(0);
                active.reached.remove(0);
            }
            active.waypoints.push(waypoint);
            active.reached.push(false);
            active.index = active.waypoints.len() - 1;
            // The leg starts where the robot is when the receiver names the destination.
            active.origin = None;
            self.steer.reset();
        }
        if r.arrived && !active.done() {
            active.reach();
        }
    }

    /// The guidance at `now_ns`, from everything known.
    fn guide(&mut self, now_ns: u64) -> Guidance {
        let mut g = Guidance::default();
        g.header.mono_ns = now_ns;
        if let Some(h) = self.heading {
            g.heading_deg = h.deg;
            g.heading_source = h.source;
        }
        let position = match self.fixed {
            Fixed::Usable(p) => {
                g.fix_mono_ns = p.fix_mono_ns;
                g.header.utc_ns = p.utc_ns;
                (now_ns.saturating_sub(p.fix_mono_ns) <= self.max_fix_age_ns()).then_some(p)
            }
            _ => None,
        };
        let mut decision = self.decide(now_ns, position, &mut g);
        let stopped = matches!(
            decision.command,
            cmd::STOP | cmd::PAUSED | cmd::NO_ROUTE | cmd::ARRIVED
        );
        if position.is_some_and(|p| p.degraded) && !stopped {
            decision.speed_mps = decision.speed_mps.min(self.config.slow_speed_mps);
            if decision.reason == why::NONE {
                decision.reason = why::DEGRADED_POSITION;
            }
        }
        g.command = decision.command;
        g.reason = decision.reason;
        g.turn_rate_dps = decision.turn_rate_dps;
        g.speed_mps = decision.speed_mps;
        g.heading_error_deg = decision.heading_error_deg;
        if stopped {
            self.steer.reset();
        }
        self.last = Some(g);
        g
    }

    fn decide(&mut self, now_ns: u64, position: Option<Position>, g: &mut Guidance) -> Decision {
        let config = self.config.clone();
        let (fix_age, obstacle_age, tuning) = (
            self.max_fix_age_ns(),
            self.max_obstacle_age_ns(),
            self.tuning(),
        );
        let Some(route) = &mut self.route else {
            return Decision::stop(cmd::NO_ROUTE, why::NONE);
        };
        g.waypoint_count = route.waypoints.len() as u32;
        if self.paused {
            describe(route, g);
            return Decision::stop(cmd::PAUSED, why::PAUSED);
        }
        if route.done() {
            return Decision::stop(cmd::ARRIVED, why::ROUTE_DONE);
        }
        let Some(position) = position else {
            describe(route, g);
            let stale = matches!(
                self.fixed,
                Fixed::Usable(_) | Fixed::Unusable { stale: true }
            );
            let reason = if stale {
                why::STALE_POSITION
            } else {
                why::NO_POSITION
            };
            return Decision::stop(cmd::STOP, reason);
        };
        let here = position.at;
        let origin = *route.origin.get_or_insert(here);
        let mut leg = leg(
            here,
            origin,
            &route.waypoints[route.index],
            config.lookahead_m,
        );
        // Reach every waypoint the robot is at or past (a fast robot or a slow receiver can
        // pass more than one between two fixes).
        while !route.receiver && !route.done() {
            let w = &route.waypoints[route.index];
            let radius = w.radius_m.unwrap_or(config.default_radius_m);
            let origin = route.origin.unwrap_or(here);
            let past = config.finish_line && {
                let frame = EnuFrame::new(here);
                let (o, t) = (frame.to_enu(&origin), frame.to_enu(&geodetic(w)));
                let length = distance_m(o, t);
                length > 0.0 && along_track_m(o, t, frame.to_enu(&here)) >= length
            };
            if leg.distance_m > radius && !past {
                break;
            }
            route.reach();
            self.steer.reset();
            if let Some(next) = route.waypoints.get(route.index) {
                leg = self::leg(here, route.origin.unwrap_or(here), next, config.lookahead_m);
            }
        }
        describe(route, g);
        if route.done() {
            return Decision::stop(cmd::ARRIVED, why::ROUTE_DONE);
        }
        g.bearing_deg = leg.bearing_deg;
        g.distance_m = leg.distance_m;
        g.cross_track_m = leg.cross_track_m;
        let Some(heading) = self
            .heading
            .filter(|h| now_ns.saturating_sub(h.mono_ns) <= fix_age)
        else {
            g.heading_deg = f64::NAN;
            g.heading_source = heading_source::NONE;
            return Decision::stop(cmd::STOP, why::NO_HEADING);
        };
        let error = angle_diff_deg(leg.course_deg, heading.deg);
        let slow_here = route.slow_at(route.index);

        // Obstacles: only with a sonar array; a blind or silent one is never clear.
        let mut limit = (f64::INFINITY, why::NONE);
        if self.sonar {
            let view = self.obstacles.map_or_else(ObstacleView::blind, |s| {
                ObstacleView::of(&s, now_ns, obstacle_age)
            });
            let fallback = if view.blind {
                Some(config.sonar_blind)
            } else if view.degraded {
                Some(config.sonar_degraded)
            } else {
                None
            };
            match fallback {
                Some(SonarFallback::Stop) => {
                    return Decision {
                        heading_error_deg: error,
                        ..Decision::stop(cmd::STOP, why::SONAR_BLIND)
                    }
                }
                Some(SonarFallback::Slow) => limit = (config.slow_speed_mps, why::SONAR_BLIND),
                None => {}
            }
            // Slower as obstacles come nearer, whatever the state of the avoidance.
            limit.0 = limit.0.min(avoid::speed_limit(
                &view,
                config.avoid_speed_mps,
                config.obstacle_decel_mps2,
            ));
            let toward = if error > 0.0 { Side::Right } else { Side::Left };
            match self.avoid.step(&view, here, toward, now_ns, tuning) {
                Action::Stop => {
                    return Decision {
                        heading_error_deg: error,
                        ..Decision::stop(cmd::STOP, why::OBSTACLE_STOP)
                    }
                }
                Action::Escape(side) => {
                    // Waited out: turn away on the spot.
                    let (command, rate) = turn_away(side, config.avoid_turn_rate_dps);
                    self.steer.reset();
                    return Decision {
                        command,
                        reason: why::OBSTACLE_STOP,
                        turn_rate_dps: rate,
                        speed_mps: 0.0,
                        heading_error_deg: error,
                    };
                }
                action @ (Action::Turn(side) | Action::Hold(side)) => {
                    // Turning away while something is inside the caution distance; holding
                    // the turned course while the path ahead proves clear.
                    let rate = if matches!(action, Action::Turn(_)) {
                        config.avoid_turn_rate_dps
                    } else {
                        0.0
                    };
                    let (command, rate) = turn_away(side, rate);
                    self.steer.reset();
                    return Decision {
                        command,
                        reason: why::OBSTACLE_CAUTION,
                        turn_rate_dps: rate,
                        speed_mps: config.avoid_speed_mps.min(limit.0),
                        heading_error_deg: error,
                    };
                }
                Action::Replan => {
                    route.origin = Some(here);
                    leg = self::leg(
                        here,
                        here,
                        &route.waypoints[route.index],
                        config.lookahead_m,
                    );
                    g.cross_track_m = leg.cross_track_m;
                }
                Action::Steer => {}
            }
        }
        let error = angle_diff_deg(leg.course_deg, heading.deg);
        let steering = self.steer.steer(error, self.heading_period_s, &config);
        let speed = steer::speed(&config, error, leg.distance_m, slow_here);
        Decision {
            command: steering.command,
            reason: limit.1,
            turn_rate_dps: steering.turn_rate_dps,
            speed_mps: speed.min(limit.0),
            heading_error_deg: error,
        }
    }

    /// Serves one control request (`payload`: the GPX document of a load) at `mono_ns`. The
    /// reply, and the waypoints it lists; `Some` guidance when the request changed it.
    pub fn request(
        &mut self,
        code: u32,
        payload: &[u8],
        mono_ns: u64,
    ) -> (ControlReply, Vec<RouteWaypoint>, Option<Guidance>) {
        let mut reply = ControlReply::default();
        let mut changed = true;
        let refuse_receiver = |reply: &mut ControlReply| {
            reply.status = status::UNAVAILABLE;
            umbra_msg::set_fixed_str(
                &mut reply.message,
                "the route is the receiver's (route.follow_receiver = true): change it on the \
                 receiver",
            );
        };
        match code {
            command::ROUTE_LOAD if self.follow_receiver => {
                refuse_receiver(&mut reply);
                changed = false;
            }
            command::ROUTE_LOAD => match Route::from_gpx(payload) {
                Ok(route) => {
                    self.route = Some(Active::new(&route, false));
                    self.avoid.reset();
                    self.steer.reset();
                }
                Err(e) => {
                    reply.status = status::DATA_ERROR;
                    reply.line = e.line.unwrap_or(0);
                    umbra_msg::set_fixed_str(&mut reply.message, &e.message);
                    changed = false;
                }
            },
            command::ROUTE_SHOW => changed = false,
            command::ROUTE_SKIP => match &mut self.route {
                Some(route) if !route.done() && !route.receiver => {
                    route.reach();
                    // The robot did not get there: the next leg starts where it is.
                    route.origin = None;
                    self.avoid.reset();
                }
                Some(route) if route.receiver => {
                    refuse_receiver(&mut reply);
                    changed = false;
                }
                _ => {
                    umbra_msg::set_fixed_str(&mut reply.message, "no waypoint to skip");
                    changed = false;
                }
            },
            command::ROUTE_CLEAR if self.follow_receiver => {
                refuse_receiver(&mut reply);
                changed = false;
            }
            command::ROUTE_CLEAR => {
                self.route = None;
                self.avoid.reset();
            }
            command::PAUSE => self.paused = true,
            command::RESUME => {
                if self.paused {
                    self.paused = false;
                    // Go on from where the robot is, not from where the leg once started.
                    if let Some(route) = &mut self.route {
                        route.origin = None;
                    }
                    self.avoid.reset();
                } else {
                    changed = false;
                }
            }
            other => {
                reply.status = status::BAD_REQUEST;
                umbra_msg::set_fixed_str(
                    &mut reply.message,
                    &format!("unknown control command {other}"),
                );
                changed = false;
            }
        }
        reply.paused = u8::from(self.paused);
        reply.follow_receiver = u8::from(self.follow_receiver);
        let mut waypoints = Vec::new();
        if let Some(route) = &self.route {
            reply.waypoint_count = route.waypoints.len() as u32;
            reply.active_index = if route.done() { -1 } else { route.index as i32 };
            if code == command::ROUTE_SHOW {
                waypoints = route
                    .waypoints
                    .iter()
                    .zip(&route.reached)
                    .enumerate()
                    .map(|(i, (w, &reached))| {
                        let mut wire = RouteWaypoint {
                            lat_deg: w.lat_deg,
                            lon_deg: w.lon_deg,
                            radius_m: w.radius_m.unwrap_or(self.config.default_radius_m),
                            index: i as u32,
                            reached: u8::from(reached),
                            ..RouteWaypoint::default()
                        };
                        umbra_msg::set_fixed_str(&mut wire.name, &w.name);
                        wire
                    })
                    .collect();
            }
        }
        let guidance = changed.then(|| self.guide(mono_ns));
        (reply, waypoints, guidance)
    }
}

/// The avoidance command for `side` and its turn rate (`rate_dps` ≥ 0, signed right-positive).
fn turn_away(side: Side, rate_dps: f64) -> (u8, f64) {
    match side {
        Side::Left => (cmd::AVOID_LEFT, -rate_dps),
        Side::Right => (cmd::AVOID_RIGHT, rate_dps),
    }
}

/// The active waypoint's index, count and name in `g`.
fn describe(route: &Active, g: &mut Guidance) {
    g.waypoint_count = route.waypoints.len() as u32;
    if let Some(w) = route.waypoints.get(route.index) {
        g.waypoint_index = route.index as i32;
        umbra_msg::set_fixed_str(&mut g.waypoint_name, &w.name);
    }
}

/// The leg from `origin` to `target` seen from `here`.
fn leg(here: Geodetic, origin: Geodetic, target: &Waypoint, lookahead_m: f64) -> Leg {
    let frame = EnuFrame::new(here);
    let p = frame.to_enu(&here);
    let o = frame.to_enu(&origin);
    let t = frame.to_enu(&geodetic(target));
    let length = distance_m(o, t);
    let bearing = bearing_deg(p, t);
    let distance = distance_m(p, t);
    let (cross, course) = if length > 1e-6 {
        let along = along_track_m(o, t, p).clamp(0.0, length);
        let s = ((along + lookahead_m) / length).min(1.0);
        let aim = crate::geo::Enu {
            e: o.e + (t.e - o.e) * s,
            n: o.n + (t.n - o.n) * s,
            u: 0.0,
        };
        let course = if distance_m(p, aim) > 1e-6 {
            bearing_deg(p, aim)
        } else {
            bearing
        };
        (cross_track_m(o, t, p), course)
    } else {
        (0.0, bearing)
    };
    Leg {
        bearing_deg: bearing,
        distance_m: distance,
        cross_track_m: cross,
        course_deg: course,
    }
}

#[cfg(test)]
mod tests;
