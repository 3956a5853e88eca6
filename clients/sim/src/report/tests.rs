use serde_json::{json, Value};
use umbrad::sim_api::geo::{Enu, EnuFrame, Geodetic};
use umbrad::sim_api::nav::Route;
use xml::reader::{EventReader, XmlEvent};

use super::gpx::utc_iso8601_ms;
use super::*;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-12
}

fn sample(
    t_s: f64,
    truth: [f64; 2],
    published: Option<(f64, f64, Source)>,
    clearance_m: f64,
    collision: bool,
    zone: Option<usize>,
) -> TrackSample {
    TrackSample {
        t_s,
        truth,
        heading_deg: 90.0,
        published: published.map(|(e, n, source)| Published {
            e,
            n,
            source,
            cov_en_m2: [1.0, 0.0, 1.0],
        }),
        clearance_m,
        collision,
        zone,
    }
}

/// Ten samples a second apart along the east axis, errors and jumps (how far the published
/// position moved beyond what the truth moved) worked out by hand:
///
/// | t | truth | published | error | clearance | collision | zone |
/// | 0 | 0,0 | - | | 5 | | |
/// | 1 | 1,0 | gps 1,1 | 1 | 4 | | |
/// | 2 | 2,0 | gps 2,0.5 | 0.5 | 3 | yes | |
/// | 3 | 3,0 | gps 3,-4 | 4 | 2 | yes | 0 |
/// | 4 | 4,0 | laser 6,0 | 2 (jump √20) | 1.5 | | 0 |
/// | 5 | 5,0 | laser 5,1 | 1 | 1 | | 0 |
/// | 6 | 6,0 | - | | 0.5 | yes | 0 |
/// | 7 | 7,0 | dr 7,1 | 1 (jump 0) | 0.7 | | |
/// | 8 | 8,0 | none 8,0 | 0 (jump 1) | inf | | 1 |
/// | 9 | 9,0 | gps 9,0.25 | 0.25 (jump 0.25) | inf | | 1 |
fn hand_track() -> Track {
    use Source::{DeadReckoning, Gps, LaserVisual};
    let inf = f64::INFINITY;
    Track {
        samples: vec![
            sample(0.0, [0.0, 0.0], None, 5.0, false, None),
            sample(1.0, [1.0, 0.0], Some((1.0, 1.0, Gps)), 4.0, false, None),
            sample(2.0, [2.0, 0.0], Some((2.0, 0.5, Gps)), 3.0, true, None),
            sample(3.0, [3.0, 0.0], Some((3.0, -4.0, Gps)), 2.0, true, Some(0)),
            sample(
                4.0,
                [4.0, 0.0],
                Some((6.0, 0.0, LaserVisual)),
                1.5,
                false,
                Some(0),
            ),
            sample(
                5.0,
                [5.0, 0.0],
                Some((5.0, 1.0, LaserVisual)),
                1.0,
                false,
                Some(0),
            ),
            sample(6.0, [6.0, 0.0], None, 0.5, true, Some(0)),
            sample(
                7.0,
                [7.0, 0.0],
                Some((7.0, 1.0, DeadReckoning)),
                0.7,
                false,
                None,
            ),
            sample(
                8.0,
                [8.0, 0.0],
                Some((8.0, 0.0, Source::None)),
                inf,
                false,
                Some(1),
            ),
            sample(9.0, [9.0, 0.0], Some((9.0, 0.25, Gps)), inf, false, Some(1)),
        ],
    }
}

fn zones() -> Vec<Zone> {
    vec![
        Zone {
            name: "bridge".into(),
            polygon: vec![[2.5, -5.0], [6.5, -5.0], [6.5, 5.0], [2.5, 5.0]],
        },
        Zone {
            name: "yard".into(),
            polygon: vec![[7.5, -5.0], [9.5, -5.0], [9.5, 5.0]],
        },
        Zone {
            name: "never".into(),
            polygon: vec![[-20.0, -20.0], [-15.0, -20.0], [-15.0, -15.0]],
        },
    ]
}

fn info() -> RunInfo {
    RunInfo {
        scenario: "under_bridge".into(),
        seed: 42,
        sim_time_s: 9.0,
        wall_time_s: 1.5,
        waypoints_total: 3,
        waypoints_reached: 2,
        route_done: false,
    }
}

#[test]
fn nearest_rank_percentiles_by_hand() {
    let twenty: Vec<f64> = (1..=20).map(f64::from).collect();
    // ⌈50·20/100⌉ = 10th, ⌈95·20/100⌉ = 19th, ⌈100·20/100⌉ = 20th, 0 → the smallest.
    assert_eq!(nearest_rank(&twenty, 50), Some(10.0));
    assert_eq!(nearest_rank(&twenty, 95), Some(19.0));
    assert_eq!(nearest_rank(&twenty, 100), Some(20.0));
    assert_eq!(nearest_rank(&twenty, 0), Some(1.0));
    assert_eq!(nearest_rank(&twenty, 150), Some(20.0));
    // Seven values: p50 is the ⌈3.5⌉ = 4th, p95 the ⌈6.65⌉ = 7th, p10 the ⌈0.7⌉ = 1st.
    let seven = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7];
    assert_eq!(nearest_rank(&seven, 50), Some(0.4));
    assert_eq!(nearest_rank(&seven, 95), Some(0.7));
    assert_eq!(nearest_rank(&seven, 10), Some(0.1));
    assert_eq!(nearest_rank(&seven, 15), Some(0.2)); // ⌈1.05⌉ = 2nd
    assert_eq!(nearest_rank(&[3.0], 50), Some(3.0));
    assert_eq!(nearest_rank(&[], 50), None);

    // Unsorted input is sorted first.
    let stats = ErrorStats::of(vec![4.0, 0.25, 1.0, 0.5]);
    assert_eq!(
        stats,
        ErrorStats {
            samples: 4,
            p50: Some(0.5),
            p95: Some(4.0),
            max: Some(4.0)
        }
    );
    assert_eq!(
        ErrorStats::of(Vec::new()),
        ErrorStats {
            samples: 0,
            p50: None,
            p95: None,
            max: None
        }
    );
}

#[test]
fn summary_of_the_hand_track() {
    let s = summarize(&info(), &hand_track(), &zones(), Vec::new());
    assert_eq!(s.scenario, "under_bridge");
    assert_eq!(s.seed, 42);
    assert_eq!(s.min_clearance_m, Some(0.5));
    assert_eq!(s.collisions, 2);

    let e = &s.position_error_m;
    assert_eq!(
        (e.gps.samples, e.gps.p50, e.gps.p95, e.gps.max),
        (4, Some(0.5), Some(4.0), Some(4.0))
    );
    assert_eq!(
        (
            e.laser_visual.samples,
            e.laser_visual.p50,
            e.laser_visual.p95,
            e.laser_visual.max
        ),
        (2, Some(1.0), Some(2.0), Some(2.0))
    );
    assert_eq!(
        (e.dead_reckoning.samples, e.dead_reckoning.max),
        (1, Some(1.0))
    );
    assert_eq!((e.none.samples, e.none.p50), (1, Some(0.0)));
    assert_eq!(e.get(Source::LaserVisual), &e.laser_visual);
    // The largest step of the published position beyond the truth's: from 2 s to 3 s it went
    // 4.5 m south while the robot went 1 m east.
    assert!(close(s.max_step_m.unwrap(), 4.5), "{:?}", s.max_step_m);
    assert_eq!(
        source_samples(&hand_track()),
        [4, 2, 1, 0, 1],
        "gps, laser_visual, dead_reckoning, gps_degraded, none"
    );

    assert_eq!(
        s.zones,
        vec![
            ZoneSummary {
                name: "bridge".into(),
                entered_s: Some(3.0),
                left_s: Some(7.0),
                samples: 4,
                // Errors 4, 2, 1 (t = 6 published nothing): ⌈2.85⌉ = 3rd.
                p95_error_m: Some(4.0),
                max_error_m: Some(4.0),
            },
            ZoneSummary {
                name: "yard".into(),
                entered_s: Some(8.0),
                left_s: None,
                samples: 2,
                p95_error_m: Some(0.25),
                max_error_m: Some(0.25),
            },
            ZoneSummary {
                name: "never".into(),
                entered_s: None,
                left_s: None,
                samples: 0,
                p95_error_m: None,
                max_error_m: None,
            },
        ]
    );

    let t: Vec<(f64, Source, Source)> = s
        .transitions
        .iter()
        .map(|t| (t.t_s, t.from, t.to))
        .collect();
    assert_eq!(
        t,
        vec![
            (4.0, Source::Gps, Source::LaserVisual),
            (7.0, Source::LaserVisual, Source::DeadReckoning),
            (8.0, Source::DeadReckoning, Source::None),
            (9.0, Source::None, Source::Gps),
        ]
    );
    let jumps: Vec<f64> = s.transitions.iter().map(|t| t.jump_m).collect();
    assert!(close(jumps[0], 20f64.sqrt()), "{jumps:?}");
    assert!(close(jumps[1], 0.0), "{jumps:?}");
    assert!(close(jumps[2], 1.0), "{jumps:?}");
    assert!(close(jumps[3], 0.25), "{jumps:?}");
}

#[test]
fn a_collision_run_counts_once_and_a_run_at_the_start_counts() {
    let mut track = hand_track();
    for s in &mut track.samples {
        s.collision = true;
    }
    assert_eq!(summarize(&info(), &track, &[], Vec::new()).collisions, 1);
    for s in &mut track.samples {
        s.collision = s.t_s as i64 % 2 == 0; // 0, 2, 4, 6, 8: five entries.
    }
    assert_eq!(summarize(&info(), &track, &[], Vec::new()).collisions, 5);
}

#[test]
fn summary_json_has_the_keys_in_order_and_nulls_for_nothing() {
    let empty = summarize(&info(), &Track::default(), &zones()[2..], Vec::new());
    let v: Value = serde_json::from_str(&empty.to_json()).unwrap();
    let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(
        keys,
        [
            "scenario",
            "seed",
            "sim_time_s",
            "wall_time_s",
            "waypoints_total",
            "waypoints_reached",
            "route_done",
            "min_clearance_m",
            "collisions",
            "position_error_m",
            "zones",
            "transitions",
            "max_step_m",
            "ellipse_95",
            "expectations",
        ]
    );
    let errors = v["position_error_m"].as_object().unwrap();
    let sources: Vec<&str> = errors.keys().map(String::as_str).collect();
    assert_eq!(
        sources,
        [
            "gps",
            "laser_visual",
            "dead_reckoning",
            "gps_degraded",
            "none"
        ]
    );
    assert_eq!(v["max_step_m"], Value::Null);
    assert_eq!(
        v["ellipse_95"],
        json!({
            "gps": {"samples": 0, "inside": null},
            "laser_visual": {"samples": 0, "inside": null},
            "dead_reckoning": {"samples": 0, "inside": null},
            "gps_degraded": {"samples": 0, "inside": null},
        })
    );
    for stats in errors.values() {
        let keys: Vec<&str> = stats
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        assert_eq!(keys, ["samples", "p50", "p95", "max"]);
        assert_eq!(
            stats,
            &json!({"samples": 0, "p50": null, "p95": null, "max": null})
        );
    }
    assert_eq!(v["min_clearance_m"], Value::Null);
    assert_eq!(v["collisions"], json!(0));
    let zone = v["zones"][0].as_object().unwrap();
    let zone_keys: Vec<&str> = zone.keys().map(String::as_str).collect();
    assert_eq!(
        zone_keys,
        [
            "name",
            "entered_s",
            "left_s",
            "samples",
            "p95_error_m",
            "max_error_m"
        ]
    );
    assert_eq!(
        v["zones"][0],
        json!({"name": "never", "entered_s": null, "left_s": null, "samples": 0,
               "p95_error_m": null, "max_error_m": null})
    );
    assert_eq!(v["transitions"], json!([]));

    // Without obstacles every clearance is infinite: null, not a number.
    let mut track = hand_track();
    for s in &mut track.samples {
        s.clearance_m = f64::INFINITY;
    }
    assert_eq!(
        summarize(&info(), &track, &[], Vec::new()).min_clearance_m,
        None
    );
}

#[test]
fn summary_json_of_the_hand_track_reads_back() {
    let expectations = vec![expect_at_most("gps p95", Some(4.0), 3.0)];
    let s = summarize(&info(), &hand_track(), &zones(), expectations);
    let text = s.to_json();
    let v: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        v["transitions"][0],
        json!({"t_s": 4.0, "from": "gps", "to": "laser_visual", "jump_m": 20f64.sqrt(), "error_m": 2.0})
    );
    let t = v["transitions"][0].as_object().unwrap();
    let keys: Vec<&str> = t.keys().map(String::as_str).collect();
    assert_eq!(keys, ["t_s", "from", "to", "jump_m", "error_m"]);
    assert_eq!(
        v["expectations"][0],
        json!({"name": "gps p95", "holds": false, "value": 4.0, "bound": {"at_most": 3.0}})
    );
    let x = v["expectations"][0].as_object().unwrap();
    let keys: Vec<&str> = x.keys().map(String::as_str).collect();
    assert_eq!(keys, ["name", "holds", "value", "bound"]);
    assert_eq!(v["position_error_m"]["gps"]["p95"], json!(4.0));
    assert_eq!(v["zones"][1]["left_s"], Value::Null);
    assert!(text.contains("\n  \"seed\": 42,\n"), "{text}");
    // Every number round-trips.
    let back: Summary = serde_json::from_str(&text).unwrap();
    assert_eq!(back, s);
}

#[test]
fn expectation_helpers() {
    let x = expect_at_most("p95", 2.0, 3.0);
    assert_eq!(
        (x.name.as_str(), x.holds, &x.value, &x.bound),
        ("p95", true, &json!(2.0), &json!({"at_most": 3.0}))
    );
    assert!(expect_at_most("equal", 3.0, 3.0).holds);
    assert!(!expect_at_most("over", 3.5, 3.0).holds);
    let missing = expect_at_most("none", None, 3.0);
    assert!(!missing.holds);
    assert_eq!(missing.value, Value::Null);
    assert!(!expect_at_most("nan", f64::NAN, 3.0).holds);

    let x = expect_at_least("clearance", 0.4, 0.5);
    assert!(!x.holds);
    assert_eq!(x.bound, json!({"at_least": 0.5}));
    assert!(expect_at_least("clearance", 0.5, 0.5).holds);
    let unlimited = expect_at_least("no obstacles", f64::INFINITY, 0.5);
    assert!(unlimited.holds);
    assert_eq!(unlimited.value, Value::Null);
    assert!(!expect_at_least("nothing", None, 0.5).holds);

    let x = expect_eq("reached", 2usize, 3usize);
    assert!(!x.holds);
    assert_eq!((x.value, x.bound), (json!(2), json!({"eq": 3})));
    let x = expect_eq("done", true, true);
    assert!(x.holds);
    assert_eq!((x.value, x.bound), (json!(true), json!({"eq": true})));

    let mut s = summarize(&info(), &hand_track(), &[], vec![expect_eq("a", 1, 1)]);
    assert!(s.all_hold());
    s.expectations.push(expect_eq("b", 1, 2));
    assert!(!s.all_hold());
}

#[test]
fn human_summary_lines() {
    let expectations = vec![
        expect_at_most("gps p95 error", Some(4.0), 3.0),
        expect_eq("waypoints reached", 2, 3),
        expect_at_least("clearance", 0.5, 0.25),
    ];
    let s = summarize(&info(), &hand_track(), &zones(), expectations);
    let text = human(&s);
    let lines: Vec<&str> = text.lines().collect();
    let expected = [
        "scenario        under_bridge (seed 42)",
        "time            9.0 s simulated in 1.5 s, 6.0x real time",
        "waypoints       2/3 reached, route not done",
        "min clearance   0.50 m",
        "collisions      2",
        "",
        "position error     samples        p50        p95        max   in 95%",
        "  gps                    4     0.50 m     4.00 m     4.00 m    75.0%",
        "  laser_visual           2     1.00 m     2.00 m     2.00 m   100.0%",
        "  dead_reckoning         1     1.00 m     1.00 m     1.00 m   100.0%",
        "  gps_degraded           0          -          -          -        -",
        "  none                   1     0.00 m     0.00 m     0.00 m        -",
        "  largest step    4.50 m",
        "",
        "zones  name      entered       left   samples    p95 err    max err",
        "       bridge      3.0 s      7.0 s         4     4.00 m     4.00 m",
        "       yard        8.0 s          -         2     0.25 m     0.25 m",
        "       never           -          -         0          -          -",
        "",
        "transitions",
        "      4.0 s  gps -> laser_visual                jump 4.47 m  error 2.00 m",
        "      7.0 s  laser_visual -> dead_reckoning     jump 0.00 m  error 1.00 m",
        "      8.0 s  dead_reckoning -> none             jump 1.00 m  error 0.00 m",
        "      9.0 s  none -> gps                        jump 0.25 m  error 0.25 m",
        "",
        "expectations",
        "  FAIL  gps p95 error      4 (<= 3)",
        "  FAIL  waypoints reached  2 (== 3)",
        "  ok    clearance          0.5 (>= 0.25)",
        "result          1/3 expectations hold",
    ];
    assert_eq!(lines, expected, "\n{text}");

    let empty = summarize(&info(), &Track::default(), &[], Vec::new());
    let text = human(&empty);
    assert!(
        text.contains("min clearance   - (no obstacles)\n"),
        "{text}"
    );
    assert!(text.contains("  gps                    0          -          -          -        -\n"));
    assert!(text.contains("  largest step    -\n"));
    assert!(text.contains("transitions     none\n"));
    assert!(!text.contains("expectations"));
}

/// An element of a parsed document: its local name, attributes and text.
#[derive(Debug)]
struct Element {
    name: String,
    namespace: Option<String>,
    attributes: Vec<(String, String)>,
    text: String,
}

impl Element {
    fn attr(&self, name: &str) -> Option<&str> {
        self.attributes
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }

    fn num(&self, name: &str) -> f64 {
        self.attr(name).unwrap().parse().unwrap()
    }
}

/// Every element of `document` in document order, with its own text; panics on bad XML.
fn parse(document: &str) -> Vec<Element> {
    let mut elements = Vec::new();
    let mut open: Vec<usize> = Vec::new();
    for event in EventReader::new(document.as_bytes()) {
        match event.expect("well-formed XML") {
            XmlEvent::StartElement {
                name, attributes, ..
            } => {
                open.push(elements.len());
                elements.push(Element {
                    name: name.local_name,
                    namespace: name.namespace,
                    attributes: attributes
                        .into_iter()
                        .map(|a| (a.name.local_name, a.value))
                        .collect(),
                    text: String::new(),
                });
            }
            XmlEvent::EndElement { .. } => {
                open.pop();
            }
            XmlEvent::Characters(text) => {
                if let Some(&i) = open.last() {
                    elements[i].text.push_str(&text);
                }
            }
            _ => {}
        }
    }
    elements
}

const NASTY: &str = "a<b & \"c\" 'd'";

fn scene() -> PlotScene {
    let mut zones = zones();
    zones[1].name = NASTY.into();
    PlotScene {
        title: format!("run {NASTY}"),
        zones,
        obstacles: vec![
            vec![[4.0, 2.0], [5.0, 2.0], [5.0, 3.0], [4.0, 3.0]],
            vec![[0.0, -3.0], [8.0, -3.0]],
        ],
        structures: vec![vec![[2.0, -1.0], [7.0, -1.0], [7.0, 1.0], [2.0, 1.0]]],
        waypoints: vec![
            ("start".into(), [0.0, 0.0], 2.0),
            (NASTY.into(), [10.0, 0.0], 1.0),
            ("north".into(), [0.0, 10.0], 1.5),
        ],
    }
}

fn with_class<'a>(elements: &'a [Element], tag: &str, class: &str) -> Vec<&'a Element> {
    elements
        .iter()
        .filter(|e| e.name == tag && e.attr("class") == Some(class))
        .collect()
}

#[test]
fn svg_parses_and_draws_everything() {
    let svg = plot_svg(&scene(), &hand_track());
    let elements = parse(&svg);
    let root = &elements[0];
    assert_eq!(root.name, "svg");
    assert_eq!(
        root.namespace.as_deref(),
        Some("http://www.w3.org/2000/svg")
    );
    let (width, height) = (root.num("width"), root.num("height"));
    assert_eq!(
        root.attr("viewBox"),
        Some(format!("0 0 {width:.2} {height:.2}").as_str())
    );

    assert_eq!(with_class(&elements, "polygon", "zone").len(), 3);
    assert_eq!(with_class(&elements, "text", "zone-name").len(), 3);
    assert_eq!(with_class(&elements, "polygon", "structure").len(), 1);
    assert_eq!(with_class(&elements, "polygon", "obstacle").len(), 2);
    assert_eq!(with_class(&elements, "circle", "waypoint").len(), 3);
    assert_eq!(with_class(&elements, "text", "waypoint-name").len(), 3);

    let truth = with_class(&elements, "polyline", "truth");
    assert_eq!(truth.len(), 1);
    assert_eq!(truth[0].attr("points").unwrap().split(' ').count(), 10);
    // Runs: gps t 1..3 (a line), laser t 4..5 (a line), nothing at 6, then lone samples of
    // dead reckoning, none and gps (dots).
    let gps_lines = with_class(&elements, "polyline", "published gps");
    assert_eq!(gps_lines.len(), 1);
    assert_eq!(gps_lines[0].attr("points").unwrap().split(' ').count(), 3);
    assert_eq!(gps_lines[0].attr("stroke"), Some("#2ca02c"));
    let laser = with_class(&elements, "polyline", "published laser_visual");
    assert_eq!(laser.len(), 1);
    assert_eq!(laser[0].attr("stroke"), Some("#1f77b4"));
    assert_eq!(laser[0].attr("points").unwrap().split(' ').count(), 2);
    let dr = with_class(&elements, "circle", "published dead_reckoning");
    assert_eq!(dr.len(), 1);
    assert_eq!(dr[0].attr("fill"), Some("#ff7f0e"));
    let none = with_class(&elements, "circle", "published none");
    assert_eq!(none.len(), 1);
    assert_eq!(none[0].attr("fill"), Some("#d62728"));
    assert_eq!(with_class(&elements, "circle", "published gps").len(), 1);

    // The names come back as written, and the raw text has them escaped.
    let titles: Vec<&str> = elements
        .iter()
        .filter(|e| e.name == "title")
        .map(|e| e.text.as_str())
        .collect();
    assert_eq!(titles[0], format!("run {NASTY}"));
    assert_eq!(titles.iter().filter(|t| **t == NASTY).count(), 2); // Zone and waypoint.
    let names: Vec<&str> = with_class(&elements, "text", "waypoint-name")
        .iter()
        .map(|e| e.text.as_str())
        .collect();
    assert_eq!(names, ["start", NASTY, "north"]);
    assert!(svg.contains("a&lt;b &amp; &quot;c&quot; &apos;d&apos;"));
    assert!(!svg.contains(NASTY));

    // The legend lists all four sources.
    for source in ["gps", "laser_visual", "dead_reckoning", "none"] {
        let label = format!("published: {source}");
        assert!(
            elements.iter().any(|e| e.name == "text" && e.text == label),
            "{label}"
        );
    }
}

#[test]
fn svg_has_equal_scale_north_up_and_a_true_scale_bar() {
    let svg = plot_svg(&scene(), &hand_track());
    let elements = parse(&svg);
    let wp = with_class(&elements, "circle", "waypoint");
    let (start, east, north) = (wp[0], wp[1], wp[2]);
    // 10 m east and 10 m north are the same number of pixels; north is up.
    let scale = (east.num("cx") - start.num("cx")) / 10.0;
    assert!(scale > 0.0);
    assert!((start.num("cy") - north.num("cy") - 10.0 * scale).abs() < 0.02);
    assert!((north.num("cx") - start.num("cx")).abs() < 0.01);
    assert!((east.num("cy") - start.num("cy")).abs() < 0.01);
    // Radii are metres at the same scale.
    assert!((start.num("r") - 2.0 * scale).abs() < 0.01);
    assert!((east.num("r") - 1.0 * scale).abs() < 0.01);

    // The scene spans -20 to 11 m east and -20 to 11.5 m north (the zone "never" and the
    // waypoints' circles); with 5 % margins the larger side, 31.5 m, is 800 px.
    assert!((scale - 800.0 / (31.5 * 1.1)).abs() < 0.01, "{scale}");

    // The scale bar: a 1-2-5 length, drawn at the plot's scale.
    let bar = elements
        .iter()
        .position(|e| e.attr("class") == Some("scale-bar"))
        .unwrap();
    let line = &elements[bar + 1];
    let label = &elements[bar + 4];
    assert_eq!(label.name, "text");
    assert_eq!(label.text, "5 m");
    assert!((line.num("x2") - line.num("x1") - 5.0 * scale).abs() < 0.02);

    // Ticks every 5 m (the least round step at least 60 px apart at 23.1 px/m), then the
    // axis's name.
    let ticks: Vec<&str> = elements
        .iter()
        .filter(|e| e.name == "text" && e.attr("text-anchor") == Some("middle"))
        .map(|e| e.text.as_str())
        .collect();
    assert!(
        ticks.starts_with(&["-20", "-15", "-10", "-5", "0", "5", "10", "east (m)"]),
        "{ticks:?}"
    );

    // The same inputs, the same bytes.
    assert_eq!(svg, plot_svg(&scene(), &hand_track()));
}

#[test]
fn svg_of_nothing_is_still_a_plot() {
    let svg = plot_svg(&PlotScene::default(), &Track::default());
    let elements = parse(&svg);
    assert_eq!(elements[0].name, "svg");
    assert_eq!(with_class(&elements, "polyline", "truth").len(), 1);
    assert!(!svg.contains("NaN") && !svg.contains("inf"));
    // A point that is not finite is left out.
    let mut track = hand_track();
    track.samples[0].truth = [f64::NAN, 0.0];
    let svg = plot_svg(&PlotScene::default(), &track);
    let elements = parse(&svg);
    let truth = with_class(&elements, "polyline", "truth");
    assert_eq!(truth[0].attr("points").unwrap().split(' ').count(), 9);
    assert!(!svg.contains("NaN"));
}

#[test]
fn utc_times() {
    assert_eq!(utc_iso8601_ms(0), "1970-01-01T00:00:00.000Z");
    assert_eq!(utc_iso8601_ms(-1), "1969-12-31T23:59:59.999Z");
    assert_eq!(utc_iso8601_ms(951_782_400_000), "2000-02-29T00:00:00.000Z");
    assert_eq!(
        utc_iso8601_ms(1_709_210_096_789),
        "2024-02-29T12:34:56.789Z"
    );
    assert_eq!(
        utc_iso8601_ms(253_402_300_799_999),
        "9999-12-31T23:59:59.999Z"
    );
}

fn datum() -> Geodetic {
    Geodetic {
        lat_deg: 47.376_887,
        lon_deg: 8.541_694,
        h_m: 408.0,
    }
}

/// 30 s at 10 Hz around a circle 50 m in radius, 200 m east and 100 m south of the datum.
fn circle_track() -> Track {
    Track {
        samples: (0..=300)
            .map(|i| {
                let t = i as f64 * 0.1;
                let a = t * 0.2;
                sample(
                    t,
                    [200.0 + 50.0 * a.cos(), -100.0 + 50.0 * a.sin()],
                    None,
                    f64::INFINITY,
                    false,
                    None,
                )
            })
            .collect(),
    }
}

#[test]
fn gpx_reads_back_through_the_daemons_reader() {
    let track = circle_track();
    let start = 1_709_210_096;
    let text = gpx(datum(), &track, NASTY, start);
    let route = Route::from_gpx(text.as_bytes()).expect("the daemon reads it");
    // One point every 0.5 s: samples 0, 5, 10, ..., 300.
    let kept: Vec<&TrackSample> = track.samples.iter().step_by(5).collect();
    assert_eq!(route.len(), 61);
    let frame = EnuFrame::new(datum());
    for (w, s) in route.waypoints().iter().zip(&kept) {
        let p = frame.to_enu(&Geodetic {
            lat_deg: w.lat_deg,
            lon_deg: w.lon_deg,
            h_m: datum().h_m,
        });
        let error = (p.e - s.truth[0]).hypot(p.n - s.truth[1]);
        assert!(error < 1e-3, "t {}: {error} m", s.t_s);
    }

    let elements = parse(&text);
    assert_eq!(elements[0].name, "gpx");
    assert_eq!(elements[0].attr("version"), Some("1.1"));
    assert_eq!(
        elements[0].namespace.as_deref(),
        Some("http://www.topografix.com/GPX/1/1")
    );
    assert_eq!(elements.iter().filter(|e| e.name == "trk").count(), 1);
    assert_eq!(elements.iter().filter(|e| e.name == "trkpt").count(), 61);
    let names: Vec<&str> = elements
        .iter()
        .filter(|e| e.name == "name")
        .map(|e| e.text.as_str())
        .collect();
    assert_eq!(names, [NASTY, NASTY]);
    let times: Vec<&str> = elements
        .iter()
        .filter(|e| e.name == "time")
        .map(|e| e.text.as_str())
        .collect();
    assert_eq!(times.len(), 62); // The metadata's and each point's.
    assert_eq!(times[0], "2024-02-29T12:34:56.000Z");
    assert_eq!(times[1], "2024-02-29T12:34:56.000Z");
    assert_eq!(times[2], "2024-02-29T12:34:56.500Z");
    assert_eq!(times[3], "2024-02-29T12:34:57.000Z");
    assert_eq!(times[61], "2024-02-29T12:35:26.000Z");
}

#[test]
fn gpx_keeps_at_most_one_point_per_half_second() {
    let times = [0.0, 0.3, 0.6, 0.7, 1.1, 1.2, 1.61, 2.1, 2.2];
    let track = Track {
        samples: times
            .iter()
            .enumerate()
            .map(|(i, &t)| sample(t, [i as f64, 0.0], None, 1.0, false, None))
            .collect(),
    };
    let text = gpx(datum(), &track, "x", 0);
    let kept: Vec<String> = parse(&text)
        .iter()
        .filter(|e| e.name == "time")
        .skip(1)
        .map(|e| e.text.clone())
        .collect();
    // 0, 0.6, 1.1 (0.5 after, within float slack), 1.61, 2.2 (2.1 is 0.49 after 1.61).
    assert_eq!(
        kept,
        [
            "1970-01-01T00:00:00.000Z",
            "1970-01-01T00:00:00.600Z",
            "1970-01-01T00:00:01.100Z",
            "1970-01-01T00:00:01.610Z",
            "1970-01-01T00:00:02.200Z",
        ]
    );
    // Kept positions are those samples' (east 0, 2, 4, 6, 8 m).
    let route = Route::from_gpx(text.as_bytes()).unwrap();
    let frame = EnuFrame::new(datum());
    let east: Vec<f64> = route
        .waypoints()
        .iter()
        .map(|w| {
            let Enu { e, .. } = frame.to_enu(&Geodetic {
                lat_deg: w.lat_deg,
                lon_deg: w.lon_deg,
                h_m: datum().h_m,
            });
            (e * 1000.0).round() / 1000.0
        })
        .collect();
    assert_eq!(east, [0.0, 2.0, 4.0, 6.0, 8.0]);

    // An empty track is an empty segment of a valid document.
    let empty = gpx(datum(), &Track::default(), "empty", 0);
    let elements = parse(&empty);
    assert_eq!(elements.iter().filter(|e| e.name == "trkseg").count(), 1);
    assert_eq!(elements.iter().filter(|e| e.name == "trkpt").count(), 0);
}
