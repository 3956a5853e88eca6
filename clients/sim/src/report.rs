//! What a run leaves behind: its [`Summary`] (JSON for machines, [`human`] text for people),
//! a plot of the scene and the tracks ([`plot_svg`]) and the true track as GPX ([`gpx`]).
//!
//! # The inputs
//!
//! A [`Track`] is the run sampled in time: at each [`TrackSample`] the true position and
//! heading, the position the daemon published (if any) and which source it came from, the
//! clearance to the nearest obstacle, whether the robot is in collision and which shadow
//! [`Zone`] it is in. [`RunInfo`] is what the run knows about itself; [`Expectation`]s are the
//! scenario's checks, built with [`expect_at_most`], [`expect_at_least`] and [`expect_eq`].
//!
//! # The numbers of the summary
//!
//! - **Position error**: the horizontal distance between the published and the true position
//!   of each sample that has a published position, m, grouped by the source that published
//!   it. Each group's [`ErrorStats`] are its count, median, 95th percentile and maximum.
//! - **Percentiles** are nearest-rank ([`nearest_rank`]): the p-th percentile of n values is
//!   the ⌈p·n/100⌉-th smallest. It is always one of the values (no interpolation), the 100th
//!   is the maximum, and of 20 values the 95th is the 19th smallest.
//! - **Collisions** count entries into collision: a run of consecutive samples in collision
//!   is one collision, however long it lasts.
//! - **Minimum clearance** is the least clearance over the samples; `null` when there is no
//!   finite one (no obstacle in the world, or no sample).
//! - **Zones**: for each shadow zone, the time of the first sample in it (`entered_s`), the
//!   time of the first sample out of it after the last sample in it (`left_s`; `null` when the
//!   run ends inside it or never entered it), the number of samples in it, and the 95th
//!   percentile and maximum of the position error of those of them that have a published
//!   position (whatever its source).
//! - **Transitions**: each change of the published position's source, from one published
//!   sample to the next one that has a published position (samples with none in between are
//!   skipped), at the time of the later one; `jump_m` is how far the published position moved
//!   between the two beyond what the robot truly moved: the jump a consumer of the position
//!   sees at the switch; `error_m` is the later one's error (at a change from `gps`, what the
//!   robot enters the shadow with).

use serde::{Deserialize, Serialize};
use serde_json::Value;

mod gpx;
mod svg;

pub use gpx::{gpx, GPX_MIN_INTERVAL_S};
pub use svg::{plot_svg, PlotScene};

/// A run sampled in time, in time order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Track {
    /// The samples, `t_s` non-decreasing.
    pub samples: Vec<TrackSample>,
}

/// The robot and what the daemon said about it at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackSample {
    /// Simulated time since the start of the run, s.
    pub t_s: f64,
    /// The true position, ENU east and north of the world's datum, m.
    pub truth: [f64; 2],
    /// The true heading, degrees true.
    pub heading_deg: f64,
    /// The position the daemon last published, `None` before it published any.
    pub published: Option<Published>,
    /// The true distance to the nearest obstacle, m; `f64::INFINITY` without obstacles.
    pub clearance_m: f64,
    /// Whether the robot's body overlaps an obstacle.
    pub collision: bool,
    /// The shadow zone the robot is in, an index into the run's zones.
    pub zone: Option<usize>,
}

/// A position the daemon published, in the same ENU frame as the truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Published {
    /// East, m.
    pub e: f64,
    /// North, m.
    pub n: f64,
    /// What the position came from.
    pub source: Source,
    /// Its horizontal covariance `[ee, en, nn]`, m² (NaN when not published).
    pub cov_en_m2: [f64; 3],
}

impl Published {
    /// Whether the truth lies inside the published 95% ellipse; `None` without a position or
    /// a covariance.
    pub fn inside_95(&self, truth: [f64; 2]) -> Option<bool> {
        let [a, b, c] = self.cov_en_m2;
        let det = a * c - b * b;
        if !(self.e.is_finite() && self.n.is_finite() && det.is_finite() && det > 0.0) {
            return None;
        }
        let (dx, dy) = (self.e - truth[0], self.n - truth[1]);
        let d2 = (c * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / det;
        // The chi-square quantile of 2 degrees of freedom at 95%.
        Some(d2 <= 5.991)
    }
}

/// Per source, of the samples with a position and a covariance: how many, and how many had
/// the truth inside their 95% ellipse.
pub fn ellipse_95(track: &Track) -> [(usize, usize); SOURCES] {
    let mut out = [(0, 0); SOURCES];
    for s in &track.samples {
        let Some(p) = &s.published else { continue };
        if let Some(inside) = p.inside_95(s.truth) {
            let slot = &mut out[p.source as usize];
            slot.0 += 1;
            slot.1 += usize::from(inside);
        }
    }
    out
}

/// Per source, how many samples were published from it (with a position or without).
pub fn source_samples(track: &Track) -> [usize; SOURCES] {
    let mut out = [0; SOURCES];
    for p in track.samples.iter().filter_map(|s| s.published.as_ref()) {
        out[p.source as usize] += 1;
    }
    out
}

/// How many sources there are.
pub const SOURCES: usize = 5;

/// What a published position came from. Serialized (and [named](Source::name)) `gps`,
/// `laser_visual`, `dead_reckoning`, `none`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// A GPS fix.
    Gps,
    /// Laser-visual odometry.
    LaserVisual,
    /// Dead reckoning from the last good position.
    DeadReckoning,
    /// Fixes the quality gate refuses, taken with their stated error once the position was
    /// lost.
    GpsDegraded,
    /// No source: the daemon has no position it stands behind.
    None,
}

impl Source {
    /// Every source, in the order the summary lists them.
    pub const ALL: [Source; SOURCES] = [
        Source::Gps,
        Source::LaserVisual,
        Source::DeadReckoning,
        Source::GpsDegraded,
        Source::None,
    ];

    /// `gps`, `laser_visual`, `dead_reckoning`, `gps_degraded` or `none`.
    pub fn name(self) -> &'static str {
        match self {
            Source::Gps => "gps",
            Source::LaserVisual => "laser_visual",
            Source::DeadReckoning => "dead_reckoning",
            Source::GpsDegraded => "gps_degraded",
            Source::None => "none",
        }
    }

    /// The source named `name`.
    pub fn named(name: &str) -> Option<Source> {
        Source::ALL.into_iter().find(|s| s.name() == name)
    }
}

/// A shadow zone: a named area of the ground (ENU east, north, m) where a source degrades.
#[derive(Debug, Clone, PartialEq)]
pub struct Zone {
    /// Its name.
    pub name: String,
    /// Its outline, ENU east and north, m; closed implicitly.
    pub polygon: Vec<[f64; 2]>,
}

/// A check of the scenario on the run: what was measured, the bound it was held to, and
/// whether it holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Expectation {
    /// What is checked.
    pub name: String,
    /// Whether it holds.
    pub holds: bool,
    /// What the run measured (`null` when it measured nothing).
    pub value: Value,
    /// What it is held to. The helpers write `{"at_most": b}`, `{"at_least": b}` or
    /// `{"eq": b}`.
    pub bound: Value,
}

/// What the run knows about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    /// The scenario's name.
    pub scenario: String,
    /// The seed of the run's randomness.
    pub seed: u64,
    /// Simulated time the run covered, s.
    pub sim_time_s: f64,
    /// Wall-clock time the run took, s.
    pub wall_time_s: f64,
    /// Waypoints in the route.
    pub waypoints_total: usize,
    /// Waypoints reached.
    pub waypoints_reached: usize,
    /// Whether guidance finished the route.
    pub route_done: bool,
}

/// Count, median, 95th percentile and maximum of a set of distances, m (nearest-rank; see the
/// [module](self)); the statistics are `None` (`null`) when there are no samples.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ErrorStats {
    /// How many values.
    pub samples: usize,
    /// The 50th percentile, m.
    pub p50: Option<f64>,
    /// The 95th percentile, m.
    pub p95: Option<f64>,
    /// The largest, m.
    pub max: Option<f64>,
}

impl ErrorStats {
    /// The statistics of `values` (in any order).
    pub fn of(mut values: Vec<f64>) -> ErrorStats {
        values.sort_by(f64::total_cmp);
        ErrorStats {
            samples: values.len(),
            p50: nearest_rank(&values, 50),
            p95: nearest_rank(&values, 95),
            max: nearest_rank(&values, 100),
        }
    }
}

/// The `percent`-th percentile of `sorted` (ascending) by nearest rank: the ⌈percent·n/100⌉-th
/// smallest of its n values (the smallest for `percent` 0). `None` when `sorted` is empty;
/// `percent` above 100 is taken as 100.
pub fn nearest_rank(sorted: &[f64], percent: u32) -> Option<f64> {
    let n = sorted.len();
    let percent = percent.min(100) as usize;
    // ⌈p·n/100⌉ in integers, so that 95 % of 20 is exactly the 19th.
    let rank = (percent * n).div_ceil(100).max(1);
    sorted.get(rank - 1).copied()
}

/// The position error of each source.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PositionErrors {
    /// Of positions published from GPS.
    pub gps: ErrorStats,
    /// Of positions published from laser-visual odometry.
    pub laser_visual: ErrorStats,
    /// Of positions published from dead reckoning.
    pub dead_reckoning: ErrorStats,
    /// Of positions published from degraded fixes.
    pub gps_degraded: ErrorStats,
    /// Of positions published with no source.
    pub none: ErrorStats,
}

impl PositionErrors {
    /// The statistics of `source`.
    pub fn get(&self, source: Source) -> &ErrorStats {
        match source {
            Source::Gps => &self.gps,
            Source::LaserVisual => &self.laser_visual,
            Source::DeadReckoning => &self.dead_reckoning,
            Source::GpsDegraded => &self.gps_degraded,
            Source::None => &self.none,
        }
    }
}

/// Of one source's samples with a covariance: how many, and the share with the truth inside
/// their published 95% ellipse (`None` without samples).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EllipseShare {
    /// Samples with a position and a covariance.
    pub samples: usize,
    /// The share of them with the truth inside the ellipse, 0 to 1.
    pub inside: Option<f64>,
}

/// [`EllipseShare`] per source with a covariance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EllipseShares {
    /// GPS.
    pub gps: EllipseShare,
    /// Laser-visual.
    pub laser_visual: EllipseShare,
    /// Dead reckoning.
    pub dead_reckoning: EllipseShare,
    /// Degraded fixes.
    pub gps_degraded: EllipseShare,
}

impl EllipseShares {
    /// The share of `source`; `None` for `none`, which has no covariance.
    pub fn get(&self, source: Source) -> Option<&EllipseShare> {
        match source {
            Source::Gps => Some(&self.gps),
            Source::LaserVisual => Some(&self.laser_visual),
            Source::DeadReckoning => Some(&self.dead_reckoning),
            Source::GpsDegraded => Some(&self.gps_degraded),
            Source::None => None,
        }
    }
}

/// What the run did in one shadow zone (see the [module](self)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ZoneSummary {
    /// The zone's name.
    pub name: String,
    /// When the robot first entered it, s; `None` if it never did.
    pub entered_s: Option<f64>,
    /// When it last left it, s; `None` if it never entered, or ended the run inside.
    pub left_s: Option<f64>,
    /// Samples inside it.
    pub samples: usize,
    /// 95th percentile of the position error inside it, m.
    pub p95_error_m: Option<f64>,
    /// Largest position error inside it, m.
    pub max_error_m: Option<f64>,
}

/// A change of the published position's source.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Transition {
    /// When the new source's first position was published, s.
    pub t_s: f64,
    /// The source before.
    pub from: Source,
    /// The source after.
    pub to: Source,
    /// The horizontal distance between the last position before and the first after, m.
    pub jump_m: f64,
    /// The horizontal error of the first position after (against the truth then), m: at a
    /// change from `gps`, the error the robot goes into the shadow with.
    pub error_m: f64,
}

/// The summary of a run. Its JSON ([`Summary::to_json`]) has the fields in this order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The scenario's name.
    pub scenario: String,
    /// The seed of the run's randomness.
    pub seed: u64,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Wall-clock time, s.
    pub wall_time_s: f64,
    /// Waypoints in the route.
    pub waypoints_total: usize,
    /// Waypoints reached.
    pub waypoints_reached: usize,
    /// Whether the route was finished.
    pub route_done: bool,
    /// The least clearance to an obstacle, m; `None` without a finite one.
    pub min_clearance_m: Option<f64>,
    /// Entries into collision.
    pub collisions: usize,
    /// Position error by source, m.
    pub position_error_m: PositionErrors,
    /// Each shadow zone, in the order given.
    pub zones: Vec<ZoneSummary>,
    /// Each change of source, in time order.
    pub transitions: Vec<Transition>,
    /// The largest change of the published position between two consecutive samples beyond
    /// what the robot truly moved between them, m (`None` with fewer than two).
    pub max_step_m: Option<f64>,
    /// Per source, the share of its samples with the truth inside their published 95%
    /// ellipse.
    pub ellipse_95: EllipseShares,
    /// The scenario's checks, in the order given.
    pub expectations: Vec<Expectation>,
}

impl Summary {
    /// The summary as pretty-printed JSON (no trailing newline).
    pub fn to_json(&self) -> String {
        // Structs, strings, numbers and `Value`s: nothing here can fail to serialize.
        serde_json::to_string_pretty(self).expect("a summary always serializes")
    }

    /// Whether every expectation holds (true when there are none).
    pub fn all_hold(&self) -> bool {
        self.expectations.iter().all(|x| x.holds)
    }
}

/// The horizontal distance between a published position and the truth, m.
fn error_m(published: &Published, truth: [f64; 2]) -> f64 {
    (published.e - truth[0]).hypot(published.n - truth[1])
}

/// Summarises a run (see the [module](self) for what each number is). Samples whose zone
/// index is not one of `zones` count for no zone.
pub fn summarize(
    info: &RunInfo,
    track: &Track,
    zones: &[Zone],
    expectations: Vec<Expectation>,
) -> Summary {
    let samples = &track.samples;

    let min_clearance_m = samples
        .iter()
        .map(|s| s.clearance_m)
        .filter(|c| c.is_finite())
        .min_by(f64::total_cmp);

    let mut collisions = 0;
    let mut in_collision = false;
    for s in samples {
        if s.collision && !in_collision {
            collisions += 1;
        }
        in_collision = s.collision;
    }

    let mut errors: [Vec<f64>; SOURCES] = Default::default();
    for s in samples {
        if let Some(p) = &s.published {
            let e = error_m(p, s.truth);
            if e.is_finite() {
                errors[p.source as usize].push(e);
            }
        }
    }
    let [gps, laser_visual, dead_reckoning, gps_degraded, none] = errors.map(ErrorStats::of);
    let position_error_m = PositionErrors {
        gps,
        laser_visual,
        dead_reckoning,
        gps_degraded,
        none,
    };

    let zones = zones
        .iter()
        .enumerate()
        .map(|(i, zone)| zone_summary(i, &zone.name, samples))
        .collect();

    let mut transitions = Vec::new();
    let mut max_step_m: Option<f64> = None;
    let mut last: Option<&Published> = None;
    let mut before_truth = [0.0; 2];
    for s in samples {
        let Some(p) = &s.published else { continue };
        if let Some(before) = last {
            // What the published position moved that the robot did not.
            let moved = [s.truth[0] - before_truth[0], s.truth[1] - before_truth[1]];
            let jump_m = (p.e - before.e - moved[0]).hypot(p.n - before.n - moved[1]);
            if jump_m.is_finite() {
                max_step_m = Some(max_step_m.map_or(jump_m, |m| m.max(jump_m)));
            }
            if before.source != p.source {
                transitions.push(Transition {
                    t_s: s.t_s,
                    from: before.source,
                    to: p.source,
                    jump_m,
                    error_m: error_m(p, s.truth),
                });
            }
        }
        last = Some(p);
        before_truth = s.truth;
    }
    let ellipse = ellipse_95(track);
    let share = |source: Source| {
        let (n, inside) = ellipse[source as usize];
        EllipseShare {
            samples: n,
            inside: (n > 0).then(|| inside as f64 / n as f64),
        }
    };

    Summary {
        scenario: info.scenario.clone(),
        seed: info.seed,
        sim_time_s: info.sim_time_s,
        wall_time_s: info.wall_time_s,
        waypoints_total: info.waypoints_total,
        waypoints_reached: info.waypoints_reached,
        route_done: info.route_done,
        min_clearance_m,
        collisions,
        position_error_m,
        zones,
        transitions,
        max_step_m,
        ellipse_95: EllipseShares {
            gps: share(Source::Gps),
            laser_visual: share(Source::LaserVisual),
            dead_reckoning: share(Source::DeadReckoning),
            gps_degraded: share(Source::GpsDegraded),
        },
        expectations,
    }
}

/// The summary of zone `index` over `samples`.
fn zone_summary(index: usize, name: &str, samples: &[TrackSample]) -> ZoneSummary {
    let inside = |s: &TrackSample| s.zone == Some(index);
    let entered_s = samples.iter().find(|s| inside(s)).map(|s| s.t_s);
    let left_s = samples
        .iter()
        .rposition(inside)
        .and_then(|last| samples.get(last + 1))
        .map(|s| s.t_s);
    let count = samples.iter().filter(|s| inside(s)).count();
    let errors = samples
        .iter()
        .filter(|s| inside(s))
        .filter_map(|s| s.published.as_ref().map(|p| error_m(p, s.truth)))
        .filter(|e| e.is_finite())
        .collect();
    let stats = ErrorStats::of(errors);
    ZoneSummary {
        name: name.to_owned(),
        entered_s,
        left_s,
        samples: count,
        p95_error_m: stats.p95,
        max_error_m: stats.max,
    }
}

/// `value` as JSON: `null` for `None` and for what is not finite.
fn number(value: Option<f64>) -> Value {
    value
        .and_then(serde_json::Number::from_f64)
        .map_or(Value::Null, Value::Number)
}

/// The expectation that `value` lies in `lo..=hi`; the bound is `{"at_least": lo,
/// "at_most": hi}`. A missing or NaN value does not hold.
pub fn expect_within(
    name: impl Into<String>,
    value: impl Into<Option<f64>>,
    lo: f64,
    hi: f64,
) -> Expectation {
    let value = value.into();
    Expectation {
        name: name.into(),
        holds: value.is_some_and(|v| v >= lo && v <= hi),
        value: number(value),
        bound: serde_json::json!({ "at_least": lo, "at_most": hi }),
    }
}

/// The expectation that `value` is at most `bound`. A missing or NaN value does not hold
/// (a run that measured nothing has not shown the bound); the bound is `{"at_most": bound}`.
pub fn expect_at_most(
    name: impl Into<String>,
    value: impl Into<Option<f64>>,
    bound: f64,
) -> Expectation {
    let value = value.into();
    Expectation {
        name: name.into(),
        holds: value.is_some_and(|v| v <= bound),
        value: number(value),
        bound: serde_json::json!({ "at_most": number(Some(bound)) }),
    }
}

/// The expectation that `value` is at least `bound`. A missing or NaN value does not hold;
/// pass `f64::INFINITY` for "no limit at all" (a clearance without obstacles): it holds and
/// shows as `null`. The bound is `{"at_least": bound}`.
pub fn expect_at_least(
    name: impl Into<String>,
    value: impl Into<Option<f64>>,
    bound: f64,
) -> Expectation {
    let value = value.into();
    Expectation {
        name: name.into(),
        holds: value.is_some_and(|v| v >= bound),
        value: number(value),
        bound: serde_json::json!({ "at_least": number(Some(bound)) }),
    }
}

/// The expectation that `value` equals `expected` (counts, flags, names). The bound is
/// `{"eq": expected}`.
pub fn expect_eq<T: PartialEq + Serialize>(
    name: impl Into<String>,
    value: T,
    expected: T,
) -> Expectation {
    let json = |x: &T| serde_json::to_value(x).unwrap_or(Value::Null);
    Expectation {
        name: name.into(),
        holds: value == expected,
        value: json(&value),
        bound: serde_json::json!({ "eq": json(&expected) }),
    }
}

/// `x` with up to `decimals` decimals, trailing zeros dropped (`1.5`, `2`, `0.125`).
fn short(x: f64, decimals: usize) -> String {
    let s = format!("{x:.decimals$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    } else {
        s
    };
    if s == "-0" {
        "0".to_owned()
    } else {
        s
    }
}

/// A distance for people: `1.23 m`, `-` for none.
fn metres(x: Option<f64>) -> String {
    x.map_or_else(|| "-".to_owned(), |x| format!("{x:.2} m"))
}

/// A time for people: `12.3 s`, `-` for none.
fn seconds(x: Option<f64>) -> String {
    x.map_or_else(|| "-".to_owned(), |x| format!("{x:.1} s"))
}

/// A JSON value for people: numbers to 3 decimals, other values as JSON.
fn shown(value: &Value) -> String {
    match value {
        Value::Number(n) if n.is_f64() => short(n.as_f64().unwrap_or(f64::NAN), 3),
        Value::Null => "none".to_owned(),
        other => other.to_string(),
    }
}

/// A bound for people: `<= 3`, `>= 0.5`, `== 5`, or its JSON.
fn shown_bound(bound: &Value) -> String {
    if let Value::Object(map) = bound {
        if map.len() == 1 {
            for (key, relation) in [("at_most", "<="), ("at_least", ">="), ("eq", "==")] {
                if let Some(b) = map.get(key) {
                    return format!("{relation} {}", shown(b));
                }
            }
        }
    }
    bound.to_string()
}

/// The summary as a terminal user reads it: one fact a line, labels aligned, with units.
pub fn human(summary: &Summary) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let speed = if summary.wall_time_s > 0.0 {
        format!(
            ", {:.1}x real time",
            summary.sim_time_s / summary.wall_time_s
        )
    } else {
        String::new()
    };
    let route = if summary.route_done {
        "route done"
    } else {
        "route not done"
    };
    let clearance = summary
        .min_clearance_m
        .map_or_else(|| "- (no obstacles)".to_owned(), |c| format!("{c:.2} m"));
    let _ = writeln!(
        out,
        "scenario        {} (seed {})",
        summary.scenario, summary.seed
    );
    let _ = writeln!(
        out,
        "time            {:.1} s simulated in {:.1} s{speed}",
        summary.sim_time_s, summary.wall_time_s
    );
    let _ = writeln!(
        out,
        "waypoints       {}/{} reached, {route}",
        summary.waypoints_reached, summary.waypoints_total
    );
    let _ = writeln!(out, "min clearance   {clearance}");
    let _ = writeln!(out, "collisions      {}", summary.collisions);

    let _ = writeln!(out);
    let _ = writeln!(
        out,
        "position error    {:>8}  {:>9}  {:>9}  {:>9}  {:>7}",
        "samples", "p50", "p95", "max", "in 95%"
    );
    for source in Source::ALL {
        let stats = summary.position_error_m.get(source);
        let inside = summary
            .ellipse_95
            .get(source)
            .and_then(|e| e.inside)
            .map_or_else(|| "-".to_owned(), |x| format!("{:.1}%", 100.0 * x));
        let _ = writeln!(
            out,
            "  {:<16}{:>8}  {:>9}  {:>9}  {:>9}  {:>7}",
            source.name(),
            stats.samples,
            metres(stats.p50),
            metres(stats.p95),
            metres(stats.max),
            inside
        );
    }
    let _ = writeln!(out, "  largest step    {}", metres(summary.max_step_m));

    if !summary.zones.is_empty() {
        let width = summary
            .zones
            .iter()
            .map(|z| z.name.chars().count())
            .max()
            .unwrap_or(0)
            .max(4);
        let _ = writeln!(out);
        let _ = writeln!(
            out,
            "zones  {:<width$}  {:>9}  {:>9}  {:>8}  {:>9}  {:>9}",
            "name", "entered", "left", "samples", "p95 err", "max err"
        );
        for z in &summary.zones {
            let _ = writeln!(
                out,
                "       {:<width$}  {:>9}  {:>9}  {:>8}  {:>9}  {:>9}",
                z.name,
                seconds(z.entered_s),
                seconds(z.left_s),
                z.samples,
                metres(z.p95_error_m),
                metres(z.max_error_m)
            );
        }
    }

    let _ = writeln!(out);
    if summary.transitions.is_empty() {
        let _ = writeln!(out, "transitions     none");
    } else {
        let _ = writeln!(out, "transitions");
        for t in &summary.transitions {
            let change = format!("{} -> {}", t.from.name(), t.to.name());
            let _ = writeln!(
                out,
                "  {:>9}  {change:<33}  jump {}  error {}",
                seconds(Some(t.t_s)),
                metres(Some(t.jump_m)),
                metres(Some(t.error_m))
            );
        }
    }

    if !summary.expectations.is_empty() {
        let width = summary
            .expectations
            .iter()
            .map(|x| x.name.chars().count())
            .max()
            .unwrap_or(0);
        let _ = writeln!(out);
        let _ = writeln!(out, "expectations");
        for x in &summary.expectations {
            let _ = writeln!(
                out,
                "  {}  {:<width$}  {} ({})",
                if x.holds { "ok  " } else { "FAIL" },
                x.name,
                shown(&x.value),
                shown_bound(&x.bound)
            );
        }
        let held = summary.expectations.iter().filter(|x| x.holds).count();
        let _ = writeln!(
            out,
            "result          {held}/{} expectations hold",
            summary.expectations.len()
        );
    }
    out
}

/// `text` for XML character data and attribute values: `& < > " '` as entities, and the
/// characters XML 1.0 does not allow (control characters other than tab, line feed and
/// carriage return) as U+FFFD.
pub(crate) fn xml_escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            '\t' | '\n' | '\r' => out.push(c),
            c if (c as u32) < 0x20 || c == '\u{FFFE}' || c == '\u{FFFF}' => out.push('\u{FFFD}'),
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests;
