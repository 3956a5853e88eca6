//! `umbra-sim pool SUMMARY.json...`: the figures of many runs of a scenario (one per seed) in
//! one table, as docs/fusion.md gives them. One run holds few independent draws of the slowly
//! varying errors (the receiver's offset, the wheels' scale, the error at a shadow's edge), so
//! a scenario's figures are for many seeds: per scenario, each zone's p95 error over the runs
//! (least, median, most) and its largest error; the largest step of the published position
//! and the largest jump at a source change; the share of samples inside their 95% ellipse
//! per source, pooled over the runs' samples; the error the robot entered its first shadow
//! with (at the first change from `gps`); the runs that reached every waypoint; and the
//! simulated time per wall time.
//!
//! It reads the summaries `umbra-sim run --summary-json` writes, as JSON values, so that a
//! summary of an older build (fewer keys) is still read for what it has.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde_json::Value;

/// The sources with a covariance, in the summary's order.
const SOURCES: [&str; 4] = ["gps", "laser_visual", "dead_reckoning", "gps_degraded"];

/// One scenario's pooled figures.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Pooled {
    /// The scenario's name.
    pub scenario: String,
    /// The runs' seeds, in the order read.
    pub seeds: Vec<u64>,
    /// Per zone, in the order first met: its name, each run's p95 error and the largest
    /// error of any run, m.
    pub zones: Vec<(String, Vec<f64>, f64)>,
    /// The largest `max_step_m` of any run, m.
    pub max_step_m: Option<f64>,
    /// The largest jump at a source change of any run, m.
    pub max_switch_jump_m: Option<f64>,
    /// Per source with samples: the samples and the share inside their 95% ellipse.
    pub ellipse_95: Vec<(String, u64, f64)>,
    /// Each run's error at its first change from `gps`, m (runs without one left out).
    pub entry_error_m: Vec<f64>,
    /// Runs that reached every waypoint.
    pub all_waypoints: usize,
    /// Each run's simulated seconds per wall second.
    pub rates: Vec<f64>,
}

/// A summary that cannot be pooled: which and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refused(pub String);

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Per source: the samples with a covariance, and how many of them were inside (summed
/// shares times samples).
type InsideBySource = BTreeMap<String, (u64, f64)>;

/// Pools `summaries` (each with the file it came from, for errors) by scenario, in the
/// order the scenarios are first met.
pub fn pool(summaries: &[(String, Value)]) -> Result<Vec<Pooled>, Refused> {
    let mut order: Vec<String> = Vec::new();
    let mut by: BTreeMap<String, (Pooled, InsideBySource)> = BTreeMap::new();
    for (file, s) in summaries {
        let name = s["scenario"]
            .as_str()
            .ok_or_else(|| Refused(format!("{file}: not a summary: no `scenario` name")))?;
        let seed = s["seed"]
            .as_u64()
            .ok_or_else(|| Refused(format!("{file}: no `seed`")))?;
        if !by.contains_key(name) {
            order.push(name.to_string());
        }
        let (p, ellipse) = by.entry(name.to_string()).or_default();
        p.scenario = name.to_string();
        p.seeds.push(seed);
        for z in s["zones"].as_array().into_iter().flatten() {
            let zone = z["name"].as_str().unwrap_or_default().to_string();
            let i = match p.zones.iter().position(|(n, ..)| *n == zone) {
                Some(i) => i,
                None => {
                    p.zones.push((zone, Vec::new(), f64::NAN));
                    p.zones.len() - 1
                }
            };
            if let Some(p95) = z["p95_error_m"].as_f64() {
                p.zones[i].1.push(p95);
            }
            if let Some(max) = z["max_error_m"].as_f64() {
                p.zones[i].2 = p.zones[i].2.max(max);
            }
        }
        if let Some(step) = s["max_step_m"].as_f64() {
            p.max_step_m = Some(p.max_step_m.map_or(step, |m| m.max(step)));
        }
        let transitions = s["transitions"]
            .as_array()
            .map(Vec::as_slice)
            .unwrap_or(&[]);
        for t in transitions {
            if let Some(j) = t["jump_m"].as_f64() {
                p.max_switch_jump_m = Some(p.max_switch_jump_m.map_or(j, |m| m.max(j)));
            }
        }
        let entry = transitions
            .iter()
            .find(|t| t["from"] == "gps")
            .and_then(|t| t["error_m"].as_f64());
        p.entry_error_m.extend(entry);
        for source in SOURCES {
            let e = &s["ellipse_95"][source];
            if let (Some(n), Some(inside)) = (e["samples"].as_u64(), e["inside"].as_f64()) {
                let pooled = ellipse.entry(source.to_string()).or_default();
                pooled.0 += n;
                pooled.1 += inside * n as f64;
            }
        }
        let reached = s["waypoints_reached"].as_u64();
        if reached.is_some() && reached == s["waypoints_total"].as_u64() {
            p.all_waypoints += 1;
        }
        if let (Some(sim), Some(wall)) = (s["sim_time_s"].as_f64(), s["wall_time_s"].as_f64()) {
            if wall > 0.0 {
                p.rates.push(sim / wall);
            }
        }
    }
    Ok(order
        .into_iter()
        .filter_map(|name| by.remove(&name))
        .map(|(mut p, ellipse)| {
            p.seeds.sort_unstable();
            p.ellipse_95 = SOURCES
                .iter()
                .filter_map(|&s| {
                    ellipse
                        .get(s)
                        .map(|&(n, inside)| (s.to_string(), n, inside))
                })
                .filter(|&(_, n, _)| n > 0)
                .map(|(s, n, inside)| (s, n, inside / n as f64))
                .collect();
            p
        })
        .collect())
}

/// The median of `values` (the mean of the middle two for an even count); `None` if empty.
pub fn median(values: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    })
}

/// The least, median and most of `values`, `least–most (median m)`, or `-`.
fn spread(values: &[f64]) -> String {
    let least = values.iter().copied().fold(f64::INFINITY, f64::min);
    let most = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    match median(values) {
        Some(m) => format!("{least:.2}–{most:.2} m (median {m:.2})"),
        None => "-".into(),
    }
}

/// The pooled figures as text, one block per scenario.
pub fn human(pooled: &[Pooled]) -> String {
    let mut out = String::new();
    for p in pooled {
        let seeds: Vec<String> = p.seeds.iter().map(u64::to_string).collect();
        let _ = writeln!(
            out,
            "scenario        {} ({} runs, seeds {})",
            p.scenario,
            p.seeds.len(),
            seeds.join(" ")
        );
        for (name, p95, max) in &p.zones {
            let max = if max.is_finite() {
                format!("{max:.2} m")
            } else {
                "-".into()
            };
            let _ = writeln!(
                out,
                "  zone          {name}: p95 {}, max {max}",
                spread(p95)
            );
        }
        let metres = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.3} m"));
        let _ = writeln!(
            out,
            "  largest step  {}   largest switch jump {}",
            metres(p.max_step_m),
            metres(p.max_switch_jump_m)
        );
        let shares: Vec<String> = p
            .ellipse_95
            .iter()
            .map(|(s, n, inside)| format!("{s} {:.1}% of {n}", inside * 100.0))
            .collect();
        let shares = if shares.is_empty() {
            "-".to_string()
        } else {
            shares.join(", ")
        };
        let _ = writeln!(out, "  in 95%        {shares}");
        let _ = writeln!(out, "  entry error   {}", spread(&p.entry_error_m));
        let rate = median(&p.rates).map_or("-".into(), |r| format!("{r:.1}x"));
        let _ = writeln!(
            out,
            "  waypoints     every one on {} of {} runs   rate median {rate}",
            p.all_waypoints,
            p.seeds.len()
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn run(seed: u64, p95: f64, entry: f64, inside: f64, reached: u64) -> (String, Value) {
        let summary = json!({
            "scenario": "deck", "seed": seed, "sim_time_s": 100.0, "wall_time_s": 5.0 * seed as f64,
            "waypoints_total": 3, "waypoints_reached": reached,
            "zones": [{"name": "under", "p95_error_m": p95, "max_error_m": p95 + 0.1},
                      {"name": "never", "p95_error_m": null, "max_error_m": null}],
            "transitions": [
                {"t_s": 1.0, "from": "none", "to": "gps", "jump_m": null, "error_m": 0.5},
                {"t_s": 9.0, "from": "gps", "to": "dead_reckoning", "jump_m": 0.01 * seed as f64, "error_m": entry},
                {"t_s": 19.0, "from": "dead_reckoning", "to": "gps", "jump_m": 0.0, "error_m": 0.2}],
            "max_step_m": 0.05,
            "ellipse_95": {"gps": {"samples": 100, "inside": 1.0},
                           "laser_visual": {"samples": 0, "inside": null},
                           "dead_reckoning": {"samples": 10 * seed, "inside": inside},
                           "gps_degraded": {"samples": 0, "inside": null}},
        });
        (format!("s{seed}.json"), summary)
    }

    #[test]
    fn runs_of_a_scenario_pool_to_its_figures() {
        let runs = vec![
            run(1, 0.3, 1.0, 1.0, 3),
            run(2, 0.5, 2.0, 0.5, 3),
            run(3, 0.4, 1.5, 0.9, 2),
            (
                "other.json".into(),
                json!({"scenario": "open", "seed": 7, "zones": [], "transitions": []}),
            ),
        ];
        let pooled = pool(&runs).unwrap();
        assert_eq!(pooled.len(), 2);
        let p = &pooled[0];
        assert_eq!(
            (p.scenario.as_str(), p.seeds.clone()),
            ("deck", vec![1, 2, 3])
        );
        assert_eq!(p.zones[0].0, "under");
        assert_eq!(p.zones[0].1, [0.3, 0.5, 0.4]);
        assert!((p.zones[0].2 - 0.6).abs() < 1e-12);
        // A zone never entered has no figure.
        assert!(p.zones[1].1.is_empty() && p.zones[1].2.is_nan());
        assert_eq!(p.max_step_m, Some(0.05));
        assert_eq!(p.max_switch_jump_m, Some(0.03));
        // Pooled over the samples: (10·1.0 + 20·0.5 + 30·0.9) / 60.
        assert_eq!(p.ellipse_95[0], ("gps".to_string(), 300, 1.0));
        let (source, n, inside) = &p.ellipse_95[1];
        assert_eq!((source.as_str(), *n), ("dead_reckoning", 60));
        assert!((inside - 47.0 / 60.0).abs() < 1e-12, "{inside}");
        // Only the first change from gps counts, and not the first fix.
        assert_eq!(p.entry_error_m, [1.0, 2.0, 1.5]);
        assert_eq!(p.all_waypoints, 2);
        assert_eq!(p.rates, [20.0, 10.0, 100.0 / 15.0]);
        assert_eq!(pooled[1].seeds, [7]);
        assert!(pooled[1].ellipse_95.is_empty() && pooled[1].max_step_m.is_none());

        let text = human(&pooled);
        assert!(
            text.contains("  zone          under: p95 0.30–0.50 m (median 0.40), max 0.60 m\n"),
            "{text}"
        );
        assert!(
            text.contains("  in 95%        gps 100.0% of 300, dead_reckoning 78.3% of 60\n"),
            "{text}"
        );
        assert!(
            text.contains("  entry error   1.00–2.00 m (median 1.50)\n"),
            "{text}"
        );
        assert!(
            text.contains("every one on 2 of 3 runs   rate median 10.0x\n"),
            "{text}"
        );
        assert!(
            text.contains("scenario        open (1 runs, seeds 7)\n  largest step  -"),
            "{text}"
        );
    }

    #[test]
    fn what_is_not_a_summary_is_named() {
        let bad = vec![("x.json".to_string(), json!({"seed": 1}))];
        assert_eq!(
            pool(&bad).unwrap_err().to_string(),
            "x.json: not a summary: no `scenario` name"
        );
        let bad = vec![("y.json".to_string(), json!({"scenario": "a", "seed": -1}))];
        assert_eq!(pool(&bad).unwrap_err().to_string(), "y.json: no `seed`");
    }

    #[test]
    fn medians_of_odd_and_even_counts() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&[f64::NAN]), None);
        assert_eq!(median(&[]), None);
    }
}
