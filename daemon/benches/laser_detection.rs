//! Spot detection rate on rendered scenes (spot flux falling as 1/z² and with the cosine of the
//! incidence, smooth + fine background texture, clutter blobs, read + shot noise), for the synth
//! defaults, for a dim laser on a bright surface (60% of the flux, background 100, fine
//! texture ±8), and for the same with laser speckle (fully developed, f/4), per distance bin
//! 1–7 m with θx, θy uniform in ±30°, for the 5- and 3-beam example rigs, each frame searched
//! whole (no tracking). Prints, per bin:
//! - `vis`: the fraction of rendered spots that are *visible*: the rendered spot's peak pixel
//!   signal (the pixel-integrated Gaussian at its centre pixel) is at least `K_VISIBLE`× the
//!   local background σ, measured on the same scene's laser-off frame (fine texture and sensor
//!   noise together) as the residual RMS about a plane fitted to the 15×15 pixels around the
//!   true centre;
//! - `det/vis`: the fraction of visible spots detected within `HIT_PX` of their true centre
//!   (the detection of the same beam), and `det/all` the same over all rendered spots;
//! - `few`: the fraction of frames the solver refuses `too_few_spots`, and `ref` all refusals;
//! - false spots: detections farther than `FALSE_PX` from every true spot, per frame and as a
//!   fraction of all detections (a detection between `HIT_PX` and `FALSE_PX` is `off`).
//!
//! `cargo bench -p umbrad --bench laser_detection` (release). `LASER_BENCH_POSES=N` sets the
//! poses per bin (default 100).

use std::path::Path;

use umbrad::laser::synth::{erf, render_pair, PlanePose, Rng, SceneSettings, TrueSpot};
use umbrad::laser::{solve, Detector, Image, RefusalReason, Rig};

/// A spot is visible when its peak is at least this many local σ above the background.
const K_VISIBLE: f64 = 4.0;
/// A detection this close to its beam's true centre is a hit, pixels.
const HIT_PX: f64 = 1.5;
/// A detection farther than this from every true spot is a false spot, pixels.
const FALSE_PX: f64 = 3.0;

#[derive(Default)]
struct Bin {
    frames: usize,
    spots: usize,
    visible: usize,
    hit_visible: usize,
    hit_all: usize,
    detections: usize,
    off: usize,
    false_spots: usize,
    too_few: usize,
    refused: usize,
    /// Of the missed visible spots: their peak over σ (the weakest first).
    missed_snr: Vec<f64>,
}

/// Peak pixel signal of a rendered spot: its flux times the pixel-integrated Gaussian at the
/// pixel holding the centre.
fn peak_signal(t: &TrueSpot) -> f64 {
    let k = 1.0 / (std::f64::consts::SQRT_2 * t.sigma_px);
    let w = |c: f64| {
        let i = c.round();
        0.5 * (erf((i + 0.5 - c) * k) - erf((i - 0.5 - c) * k))
    };
    t.flux * w(t.u) * w(t.v)
}

/// Background σ around `(u, v)` on the laser-off frame: residual RMS about a least-squares plane
/// over the 15×15 pixels around it.
fn local_sigma(off: &Image, u: f64, v: f64) -> f64 {
    let (w, h) = (off.width as i64, off.height as i64);
    let (cx, cy) = (u.round() as i64, v.round() as i64);
    let mut pts = Vec::new();
    for y in (cy - 7).max(0)..=(cy + 7).min(h - 1) {
        for x in (cx - 7).max(0)..=(cx + 7).min(w - 1) {
            let val = off.data[(y * w + x) as usize] as f64;
            pts.push(((x - cx) as f64, (y - cy) as f64, val));
        }
    }
    let n = pts.len() as f64;
    let mean = |f: &dyn Fn(&(f64, f64, f64)) -> f64| pts.iter().map(f).sum::<f64>() / n;
    let (mx, my, mz) = (mean(&|p| p.0), mean(&|p| p.1), mean(&|p| p.2));
    let (mut sxx, mut syy, mut sxy, mut sxz, mut syz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(x, y, z) in &pts {
        let (dx, dy, dz) = (x - mx, y - my, z - mz);
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
        sxz += dx * dz;
        syz += dy * dz;
    }
    let det = sxx * syy - sxy * sxy;
    let (a, b) = if det.abs() > 1e-9 {
        ((sxz * syy - syz * sxy) / det, (syz * sxx - sxz * sxy) / det)
    } else {
        (0.0, 0.0)
    };
    let ss: f64 = pts
        .iter()
        .map(|&(x, y, z)| (z - mz - a * (x - mx) - b * (y - my)).powi(2))
        .sum();
    (ss / (n - 3.0).max(1.0)).sqrt()
}

fn run(rig: &Rig, settings: &SceneSettings, poses: usize, seed: u64) -> Vec<(u32, Bin)> {
    let mut detector = Detector::new(rig);
    let mut rng = Rng::new(seed);
    (1..=7)
        .map(|m| {
            let centre = m as f64 * 1000.0;
            let mut bin = Bin::default();
            for i in 0..poses {
                let pose = PlanePose {
                    distance_mm: centre * rng.range(0.98, 1.02),
                    theta_x_deg: rng.range(-30.0, 30.0),
                    theta_y_deg: rng.range(-30.0, 30.0),
                };
                let scene_seed = seed ^ ((m as u64) << 32) ^ i as u64;
                let (scene, off) = render_pair(rig, &pose, settings, scene_seed);
                detector.reset_tracking();
                let found = match detector.detect(&scene.image.as_frame(), None) {
                    Ok(f) => f.to_vec(),
                    Err(e) => panic!("{e}"),
                };
                bin.frames += 1;
                if let Err(r) = solve(rig, &found) {
                    bin.refused += 1;
                    if r.reason == RefusalReason::TooFewSpots {
                        bin.too_few += 1;
                    }
                }
                for t in &scene.spots {
                    let snr = peak_signal(t) / local_sigma(&off, t.u, t.v).max(1e-6);
                    let visible = snr >= K_VISIBLE;
                    let hit = found
                        .iter()
                        .any(|s| s.laser == t.laser && (s.u - t.u).hypot(s.v - t.v) <= HIT_PX);
                    bin.spots += 1;
                    bin.hit_all += hit as usize;
                    if visible {
                        bin.visible += 1;
                        bin.hit_visible += hit as usize;
                        if !hit {
                            bin.missed_snr.push(snr);
                        }
                    }
                }
                for s in &found {
                    bin.detections += 1;
                    let nearest = scene
                        .spots
                        .iter()
                        .map(|t| (s.u - t.u).hypot(s.v - t.v))
                        .fold(f64::INFINITY, f64::min);
                    if nearest > FALSE_PX {
                        bin.false_spots += 1;
                    } else if !scene
                        .spots
                        .iter()
                        .any(|t| t.laser == s.laser && (s.u - t.u).hypot(s.v - t.v) <= HIT_PX)
                    {
                        bin.off += 1;
                    }
                }
            }
            (m, bin)
        })
        .collect()
}

fn pct(a: usize, b: usize) -> f64 {
    100.0 * a as f64 / b.max(1) as f64
}

fn print(title: &str, bins: &mut [(u32, Bin)]) {
    println!("\n{title}");
    println!(
        "{:>3} {:>6} | {:>6} {:>8} {:>8} | {:>6} {:>6} | {:>5} {:>7} {:>7} {:>5} | missed visible (peak/σ)",
        "m", "spots", "vis%", "det/vis%", "det/all%", "few%", "ref%", "false", "/frame", "/det%", "off"
    );
    let mut total = Bin::default();
    for (m, b) in bins.iter_mut() {
        b.missed_snr.sort_by(f64::total_cmp);
        let missed: Vec<String> = b
            .missed_snr
            .iter()
            .take(6)
            .map(|s| format!("{s:.1}"))
            .collect();
        println!(
            "{:>3} {:>6} | {:>6.1} {:>8.2} {:>8.2} | {:>6.1} {:>6.1} | {:>5} {:>7.3} {:>7.3} {:>5} | {}",
            m,
            b.spots,
            pct(b.visible, b.spots),
            pct(b.hit_visible, b.visible),
            pct(b.hit_all, b.spots),
            pct(b.too_few, b.frames),
            pct(b.refused, b.frames),
            b.false_spots,
            b.false_spots as f64 / b.frames.max(1) as f64,
            pct(b.false_spots, b.detections),
            b.off,
            missed.join(" ")
        );
        total.frames += b.frames;
        total.detections += b.detections;
        total.false_spots += b.false_spots;
        total.visible += b.visible;
        total.hit_visible += b.hit_visible;
    }
    println!(
        "all: {:.2}% of visible spots detected, {} false spots in {} detections ({:.3}%)",
        pct(total.hit_visible, total.visible),
        total.false_spots,
        total.detections,
        pct(total.false_spots, total.detections)
    );
}

fn main() {
    let poses = std::env::var("LASER_BENCH_POSES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100);
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rigs");
    let load = |name: &str| Rig::load(&dir.join(name)).unwrap_or_else(|e| panic!("{e}"));
    println!(
        "laser detection: {poses} poses per bin, distance ±2% around the bin, θx, θy uniform in ±30°"
    );
    println!(
        "visible: peak ≥ {K_VISIBLE}σ of the laser-off background (15×15 px about a plane); hit: ≤ {HIT_PX} px; false: > {FALSE_PX} px from every true spot"
    );
    // The defaults, and a dim laser on a bright, coarser-textured surface (a dark or oblique
    // target, daylight): spots near the range limit a few σ above the background.
    let dim = SceneSettings {
        spot_flux_at_1m: 12_000.0,
        background: 100.0,
        fine_texture: 8.0,
        ..SceneSettings::default()
    };
    let speckled = SceneSettings {
        speckle_contrast: 1.0,
        ..dim.clone()
    };
    let scenes = [
        ("synth defaults", SceneSettings::default()),
        ("dim on bright", dim),
        ("dim on bright, speckle", speckled),
    ];
    for (scene, settings) in &scenes {
        println!(
            "\nscene {scene}: spot flux {} counts·px at 1 m, background {} ± {} smooth ± {} fine, speckle contrast {}",
            settings.spot_flux_at_1m,
            settings.background,
            settings.smooth_texture,
            settings.fine_texture,
            settings.speckle_contrast
        );
        for (name, seed) in [("example-5beam.toml", 11), ("example-3beam.toml", 12)] {
            let rig = load(name);
            let mut bins = run(&rig, settings, poses, seed);
            print(&format!("{name}, {scene}"), &mut bins);
        }
    }
    println!("\ngoal: at least 99% of visible spots found in every bin to 7 m, false spots under 0.1% of detections");
}
