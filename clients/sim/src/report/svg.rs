//! The plan view of a run as SVG ([`plot_svg`]).

use std::fmt::Write as _;

use super::{xml_escape, Source, Track, Zone};

/// What a plot draws besides the tracks, in ENU east and north, m.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlotScene {
    /// The plot's title.
    pub title: String,
    /// Shadow zones, with their names.
    pub zones: Vec<Zone>,
    /// Obstacle outlines, each a polygon (closed implicitly) or, with two points, a wall.
    pub obstacles: Vec<Vec<[f64; 2]>>,
    /// Ground footprints of planar surfaces (decks, ramps, roofs), whatever their height.
    pub structures: Vec<Vec<[f64; 2]>>,
    /// Waypoints: name, position, arrival radius (m).
    pub waypoints: Vec<(String, [f64; 2], f64)>,
}

/// The colour of each source's published positions.
pub(crate) fn source_colour(source: Source) -> &'static str {
    match source {
        Source::Gps => "#2ca02c",
        Source::LaserVisual => "#1f77b4",
        Source::DeadReckoning => "#ff7f0e",
        Source::GpsDegraded => "#9467bd",
        Source::None => "#d62728",
    }
}

const TRUTH_COLOUR: &str = "#222222";
const ZONE_FILL: &str = "#9e9e9e";
const STRUCTURE_COLOUR: &str = "#8d6e63";
const OBSTACLE_FILL: &str = "#5d4037";
const WAYPOINT_COLOUR: &str = "#7b1fa2";

/// The largest the plot area gets, px.
const PLOT_MAX_PX: f64 = 800.0;
/// Left margin (north axis labels), top (title), bottom (east axis labels), px.
const LEFT_PX: f64 = 70.0;
const TOP_PX: f64 = 50.0;
const BOTTOM_PX: f64 = 55.0;
/// Gap between the plot and the legend, and the legend's width, px.
const GAP_PX: f64 = 20.0;
const LEGEND_PX: f64 = 230.0;
/// The legend's height, px (its entries and the scale bar).
const LEGEND_HEIGHT_PX: f64 = 290.0;
/// The least spacing of axis ticks, px.
const TICK_MIN_PX: f64 = 60.0;
/// The longest the scale bar gets, px.
const SCALE_BAR_MAX_PX: f64 = 160.0;

/// `x` px as SVG text: two decimals, never `-0.00`.
fn px(x: f64) -> String {
    format!("{:.2}", (x * 100.0).round() / 100.0 + 0.0)
}

/// The smallest of 1, 2, 5 times a power of ten that is at least `x` (> 0).
fn nice_at_least(x: f64) -> f64 {
    let magnitude = 10f64.powf(x.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * magnitude)
        .find(|&step| step >= x * (1.0 - 1e-12))
        .unwrap_or(10.0 * magnitude)
}

/// The largest of 1, 2, 5 times a power of ten that is at most `x` (> 0).
fn nice_at_most(x: f64) -> f64 {
    let magnitude = 10f64.powf(x.log10().floor());
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|m| m * magnitude)
        .find(|&length| length <= x * (1.0 + 1e-12))
        .unwrap_or(magnitude)
}

/// A multiple of `step` (1, 2 or 5 times a power of ten) with the decimals the step needs.
fn tick_label(value: f64, step: f64) -> String {
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    format!("{:.decimals$}", value + 0.0)
}

/// A length for the scale bar: `20 m`, `0.5 m`, `2 km`.
fn length_label(m: f64) -> String {
    if m >= 1000.0 {
        format!("{} km", super::short(m / 1000.0, 3))
    } else {
        format!("{} m", super::short(m, 3))
    }
}

/// The map from ENU metres to the SVG's pixels.
struct View {
    e_min: f64,
    n_max: f64,
    /// px per m, the same on both axes.
    scale: f64,
}

impl View {
    fn x(&self, e: f64) -> f64 {
        LEFT_PX + (e - self.e_min) * self.scale
    }

    fn y(&self, n: f64) -> f64 {
        TOP_PX + (self.n_max - n) * self.scale
    }

    /// `p` as `x,y`.
    fn point(&self, p: [f64; 2]) -> String {
        format!("{},{}", px(self.x(p[0])), px(self.y(p[1])))
    }

    /// The finite points of `points` as an SVG `points` list.
    fn points<'a>(&self, points: impl IntoIterator<Item = &'a [f64; 2]>) -> String {
        let mut out = String::new();
        for p in points.into_iter().filter(|p| finite(p)) {
            if !out.is_empty() {
                out.push(' ');
            }
            out.push_str(&self.point(*p));
        }
        out
    }
}

fn finite(p: &[f64; 2]) -> bool {
    p[0].is_finite() && p[1].is_finite()
}

/// The least box (`[e_min, n_min, e_max, n_max]`) around everything the plot draws.
fn extent(scene: &PlotScene, track: &Track) -> Option<[f64; 4]> {
    let mut bounds: Option<[f64; 4]> = None;
    let mut add = |p: [f64; 2], r: f64| {
        if !finite(&p) || !r.is_finite() {
            return;
        }
        let b = bounds.get_or_insert([p[0], p[1], p[0], p[1]]);
        b[0] = b[0].min(p[0] - r);
        b[1] = b[1].min(p[1] - r);
        b[2] = b[2].max(p[0] + r);
        b[3] = b[3].max(p[1] + r);
    };
    for zone in &scene.zones {
        zone.polygon.iter().for_each(|&p| add(p, 0.0));
    }
    for outline in scene.obstacles.iter().chain(&scene.structures) {
        outline.iter().for_each(|&p| add(p, 0.0));
    }
    for (_, p, r) in &scene.waypoints {
        add(*p, r.max(0.0));
    }
    for s in &track.samples {
        add(s.truth, 0.0);
        if let Some(p) = &s.published {
            add([p.e, p.n], 0.0);
        }
    }
    bounds
}

/// The plan view of `scene` and `track` as a standalone SVG document: the scene (shadow
/// zones, structures, obstacles, waypoints) and the true and published tracks, in ENU metres
/// at equal scale on both axes, north up, with axes, a scale bar and a legend.
///
/// Layers, bottom to top: zones (grey, translucent), structures (the ground footprint of each
/// planar surface, hatched and translucent, so that a deck the route passes under shows and
/// the track under it stays visible), obstacles, waypoints (circles of their arrival radius,
/// dashed, with their names), the true track (one dark line), and the published track: one
/// line per run of consecutive samples from the same source, coloured by source, a lone
/// sample as a dot. A sample without a published position ends a run.
///
/// Every element drawn from the scene or the tracks has a class (`zone`, `structure`,
/// `obstacle`, `waypoint`, `truth`, `published <source>`) and, for named ones, a `<title>`.
/// Colours of the published track: gps green, laser_visual blue, dead_reckoning orange, none
/// red. The same inputs give the same bytes; points that are not finite are left out.
pub fn plot_svg(scene: &PlotScene, track: &Track) -> String {
    // The extent, at least 2 m each way, with a margin of 5 % of the larger side.
    let [mut e_min, mut n_min, mut e_max, mut n_max] =
        extent(scene, track).unwrap_or([-10.0, -10.0, 10.0, 10.0]);
    for (lo, hi) in [(&mut e_min, &mut e_max), (&mut n_min, &mut n_max)] {
        let short_by = 2.0 - (*hi - *lo);
        if short_by > 0.0 {
            *lo -= short_by / 2.0;
            *hi += short_by / 2.0;
        }
    }
    let margin = 0.05 * (e_max - e_min).max(n_max - n_min);
    let (e_min, n_min, e_max, n_max) = (
        e_min - margin,
        n_min - margin,
        e_max + margin,
        n_max + margin,
    );
    let scale = PLOT_MAX_PX / (e_max - e_min).max(n_max - n_min);
    let view = View {
        e_min,
        n_max,
        scale,
    };
    let plot_w = (e_max - e_min) * scale;
    let plot_h = (n_max - n_min) * scale;
    let legend_x = LEFT_PX + plot_w + GAP_PX;
    let width = (legend_x + LEGEND_PX).ceil();
    let height = (TOP_PX + plot_h.max(LEGEND_HEIGHT_PX) + BOTTOM_PX).ceil();

    let mut svg = String::new();
    let _ = writeln!(svg, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#,
        w = px(width),
        h = px(height)
    );
    let title = xml_escape(&scene.title);
    let _ = writeln!(svg, "<title>{title}</title>");
    let _ = writeln!(
        svg,
        r#"<defs><pattern id="hatch" patternUnits="userSpaceOnUse" width="8" height="8" patternTransform="rotate(45)"><line x1="0" y1="0" x2="0" y2="8" stroke="{STRUCTURE_COLOUR}" stroke-width="2"/></pattern></defs>"#
    );
    let _ = writeln!(
        svg,
        r##"<rect x="0" y="0" width="{}" height="{}" fill="#ffffff"/>"##,
        px(width),
        px(height)
    );
    let _ = writeln!(
        svg,
        r#"<text x="{}" y="30" font-size="16" font-weight="bold">{title}</text>"#,
        px(LEFT_PX)
    );

    // Axes: a frame, a grid and labels at a round step at least TICK_MIN_PX apart.
    let step = nice_at_least(TICK_MIN_PX / scale);
    let (left, right, top, bottom) = (view.x(e_min), view.x(e_max), view.y(n_max), view.y(n_min));
    let _ = writeln!(
        svg,
        r##"<g class="axes" stroke="#dddddd" stroke-width="1">"##
    );
    let first_e = (e_min / step).ceil() as i64;
    let last_e = (e_max / step).floor() as i64;
    for k in first_e..=last_e {
        let x = px(view.x(k as f64 * step));
        let _ = writeln!(
            svg,
            r#"<line x1="{x}" y1="{}" x2="{x}" y2="{}"/>"#,
            px(top),
            px(bottom)
        );
    }
    let first_n = (n_min / step).ceil() as i64;
    let last_n = (n_max / step).floor() as i64;
    for k in first_n..=last_n {
        let y = px(view.y(k as f64 * step));
        let _ = writeln!(
            svg,
            r#"<line x1="{}" y1="{y}" x2="{}" y2="{y}"/>"#,
            px(left),
            px(right)
        );
    }
    let _ = writeln!(
        svg,
        r##"<rect x="{}" y="{}" width="{}" height="{}" fill="none" stroke="#888888"/>"##,
        px(left),
        px(top),
        px(plot_w),
        px(plot_h)
    );
    let _ = writeln!(svg, "</g>");
    let _ = writeln!(svg, r##"<g class="ticks" fill="#444444" font-size="11">"##);
    for k in first_e..=last_e {
        let _ = writeln!(
            svg,
            r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
            px(view.x(k as f64 * step)),
            px(bottom + 16.0),
            tick_label(k as f64 * step, step)
        );
    }
    for k in first_n..=last_n {
        let _ = writeln!(
            svg,
            r#"<text x="{}" y="{}" text-anchor="end">{}</text>"#,
            px(left - 6.0),
            px(view.y(k as f64 * step) + 4.0),
            tick_label(k as f64 * step, step)
        );
    }
    let _ = writeln!(
        svg,
        r#"<text x="{}" y="{}" text-anchor="middle">east (m)</text>"#,
        px((left + right) / 2.0),
        px(bottom + 36.0)
    );
    let (label_x, label_y) = (px(left - 50.0), px((top + bottom) / 2.0));
    let _ = writeln!(
        svg,
        r#"<text x="{label_x}" y="{label_y}" text-anchor="middle" transform="rotate(-90 {label_x} {label_y})">north (m)</text>"#
    );
    let _ = writeln!(svg, "</g>");

    // The scene.
    let _ = writeln!(
        svg,
        r#"<g class="zones" fill="{ZONE_FILL}" fill-opacity="0.35" stroke="{ZONE_FILL}">"#
    );
    for zone in &scene.zones {
        let name = xml_escape(&zone.name);
        let _ = writeln!(
            svg,
            r#"<polygon class="zone" points="{}"><title>{name}</title></polygon>"#,
            view.points(&zone.polygon)
        );
        let corners: Vec<&[f64; 2]> = zone.polygon.iter().filter(|p| finite(p)).collect();
        if !corners.is_empty() {
            let count = corners.len() as f64;
            let e = corners.iter().map(|p| p[0]).sum::<f64>() / count;
            let n = corners.iter().map(|p| p[1]).sum::<f64>() / count;
            let _ = writeln!(
                svg,
                r##"<text class="zone-name" x="{}" y="{}" text-anchor="middle" fill="#555555" fill-opacity="1" stroke="none">{name}</text>"##,
                px(view.x(e)),
                px(view.y(n))
            );
        }
    }
    let _ = writeln!(svg, "</g>");
    let _ = writeln!(
        svg,
        r#"<g class="structures" fill="url(#hatch)" fill-opacity="0.6" stroke="{STRUCTURE_COLOUR}" stroke-dasharray="4 2">"#
    );
    for outline in &scene.structures {
        let _ = writeln!(
            svg,
            r#"<polygon class="structure" points="{}"/>"#,
            view.points(outline)
        );
    }
    let _ = writeln!(svg, "</g>");
    let _ = writeln!(
        svg,
        r#"<g class="obstacles" fill="{OBSTACLE_FILL}" fill-opacity="0.6" stroke="{OBSTACLE_FILL}" stroke-width="2">"#
    );
    for outline in &scene.obstacles {
        let _ = writeln!(
            svg,
            r#"<polygon class="obstacle" points="{}"/>"#,
            view.points(outline)
        );
    }
    let _ = writeln!(svg, "</g>");
    let _ = writeln!(
        svg,
        r#"<g class="waypoints" stroke="{WAYPOINT_COLOUR}" fill="{WAYPOINT_COLOUR}">"#
    );
    for (name, p, radius) in &scene.waypoints {
        if !finite(p) {
            continue;
        }
        let name = xml_escape(name);
        let (x, y) = (view.x(p[0]), view.y(p[1]));
        let r = if radius.is_finite() {
            radius.max(0.0) * scale
        } else {
            0.0
        };
        let _ = writeln!(
            svg,
            r#"<circle class="waypoint" cx="{}" cy="{}" r="{}" fill="none" stroke-dasharray="3 2"><title>{name}</title></circle>"#,
            px(x),
            px(y),
            px(r)
        );
        let _ = writeln!(
            svg,
            r#"<circle class="waypoint-centre" cx="{}" cy="{}" r="1.5" stroke="none"/>"#,
            px(x),
            px(y)
        );
        let _ = writeln!(
            svg,
            r#"<text class="waypoint-name" x="{}" y="{}" stroke="none">{name}</text>"#,
            px(x + r.max(3.0) * std::f64::consts::FRAC_1_SQRT_2 + 2.0),
            px(y - r.max(3.0) * std::f64::consts::FRAC_1_SQRT_2 - 2.0)
        );
    }
    let _ = writeln!(svg, "</g>");

    // The tracks.
    let truth: Vec<&[f64; 2]> = track.samples.iter().map(|s| &s.truth).collect();
    let _ = writeln!(
        svg,
        r#"<polyline class="truth" points="{}" fill="none" stroke="{TRUTH_COLOUR}" stroke-width="2" stroke-linejoin="round"/>"#,
        view.points(truth)
    );
    let _ = writeln!(
        svg,
        r#"<g class="published" fill="none" stroke-width="1.5" stroke-linejoin="round" stroke-linecap="round">"#
    );
    for (source, run) in published_runs(track) {
        let colour = source_colour(source);
        let name = source.name();
        if let [p] = run.as_slice() {
            let _ = writeln!(
                svg,
                r#"<circle class="published {name}" cx="{}" cy="{}" r="2" fill="{colour}" stroke="none"/>"#,
                px(view.x(p[0])),
                px(view.y(p[1]))
            );
        } else {
            let _ = writeln!(
                svg,
                r#"<polyline class="published {name}" points="{}" stroke="{colour}"/>"#,
                view.points(&run)
            );
        }
    }
    let _ = writeln!(svg, "</g>");

    legend(&mut svg, legend_x, TOP_PX, scale);
    svg.push_str("</svg>\n");
    svg
}

/// The runs of consecutive published samples from one source, with finite positions.
fn published_runs(track: &Track) -> Vec<(Source, Vec<[f64; 2]>)> {
    let mut runs: Vec<(Source, Vec<[f64; 2]>)> = Vec::new();
    let mut open = false;
    for s in &track.samples {
        let Some(p) = s.published.filter(|p| finite(&[p.e, p.n])) else {
            open = false;
            continue;
        };
        match runs.last_mut() {
            Some((source, points)) if open && *source == p.source => points.push([p.e, p.n]),
            _ => runs.push((p.source, vec![[p.e, p.n]])),
        }
        open = true;
    }
    runs
}

/// The legend and the scale bar, from (`x`, `y`).
fn legend(svg: &mut String, x: f64, y: f64, scale: f64) {
    let _ = writeln!(svg, r#"<g class="legend">"#);
    let _ = writeln!(
        svg,
        r#"<text x="{}" y="{}" font-weight="bold">legend</text>"#,
        px(x),
        px(y + 4.0)
    );
    let mut row = y + 24.0;
    let swatch_end = x + 24.0;
    let text_x = px(x + 32.0);
    let line = |svg: &mut String, row: f64, colour: &str, width: f64, label: &str| {
        let _ = writeln!(
            svg,
            r#"<line x1="{}" y1="{y}" x2="{}" y2="{y}" stroke="{colour}" stroke-width="{width}"/><text x="{text_x}" y="{}">{label}</text>"#,
            px(x),
            px(swatch_end),
            px(row + 4.0),
            y = px(row)
        );
    };
    line(svg, row, TRUTH_COLOUR, 2.0, "true track");
    for source in Source::ALL {
        row += 20.0;
        let label = format!("published: {}", source.name());
        line(svg, row, source_colour(source), 1.5, &label);
    }
    let swatches = [
        (
            format!(r#"fill="{ZONE_FILL}" fill-opacity="0.35" stroke="{ZONE_FILL}""#),
            "shadow zone",
        ),
        (
            format!(
                r#"fill="url(#hatch)" fill-opacity="0.6" stroke="{STRUCTURE_COLOUR}" stroke-dasharray="4 2""#
            ),
            "structure",
        ),
        (
            format!(
                r#"fill="{OBSTACLE_FILL}" fill-opacity="0.6" stroke="{OBSTACLE_FILL}" stroke-width="2""#
            ),
            "obstacle",
        ),
    ];
    for (style, label) in swatches {
        row += 20.0;
        let _ = writeln!(
            svg,
            r#"<rect x="{}" y="{}" width="24" height="12" {style}/><text x="{text_x}" y="{}">{label}</text>"#,
            px(x),
            px(row - 6.0),
            px(row + 4.0)
        );
    }
    row += 20.0;
    let _ = writeln!(
        svg,
        r#"<circle cx="{}" cy="{}" r="7" fill="none" stroke="{WAYPOINT_COLOUR}" stroke-dasharray="3 2"/><text x="{text_x}" y="{}">waypoint (arrival radius)</text>"#,
        px(x + 12.0),
        px(row),
        px(row + 4.0)
    );

    // The scale bar: a round length no longer than SCALE_BAR_MAX_PX.
    row += 40.0;
    let length_m = nice_at_most(SCALE_BAR_MAX_PX / scale);
    let end = x + length_m * scale;
    let _ = writeln!(
        svg,
        r##"<g class="scale-bar" stroke="#000000" stroke-width="2"><line x1="{x0}" y1="{y}" x2="{x1}" y2="{y}"/><line x1="{x0}" y1="{t}" x2="{x0}" y2="{b}"/><line x1="{x1}" y1="{t}" x2="{x1}" y2="{b}"/><text x="{mid}" y="{label}" text-anchor="middle" stroke="none">{text}</text></g>"##,
        x0 = px(x),
        x1 = px(end),
        y = px(row),
        t = px(row - 5.0),
        b = px(row + 5.0),
        mid = px((x + end) / 2.0),
        label = px(row - 9.0),
        text = length_label(length_m)
    );
    let _ = writeln!(svg, "</g>");
}
