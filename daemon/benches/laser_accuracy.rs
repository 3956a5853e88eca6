//! Accuracy of the laser-visual plane solution on rendered scenes (synth: spots through the lens
//! model with laser speckle, read + shot noise, smooth + fine background texture, clutter
//! blobs), per distance bin 1–7 m with θx, θy uniform in ±30°, for the 5- and 3-beam example
//! rigs, with laser-off frames for the 5-beam rig, and for the 5-beam rig solved with a
//! miscalibrated copy of itself (what calibration error costs).
//!
//! Each frame's spots are detected once and solved three ways: as the rig says (the frame's
//! noise floor from the spots' offsets across their lines, `[solve] across_line_noise`), with
//! the detector's σ alone (`across_line_noise = false`: the solver before the floor), and the
//! reference: every detected spot that is a true spot (within 1.5 px of one), no outlier
//! rejection, weighted as the rig says. Prints, per bin: distance error RMS/max (mm, %) with
//! all beams, the reference's RMS and the ratio, the pull of the reported σ (RMS of error/σ,
//! 1 = honest) of the distance and of each spot along its line, good spots rejected as
//! outliers, the physical limit σ_z ≈ z²σ_u/(f·b) over all spots (1/σ² = Σ 1/σ_zi²) with the
//! measured centroid noise σ_u, attitude errors. A second table plants one stray spot per
//! frame (the beam on another surface, a reflection, clutter on the line, 10–40% off the
//! plane's depth) and counts the bad spots caught.
//!
//! `cargo bench -p umbrad --bench laser_accuracy` (release). `LASER_BENCH_POSES=N` sets the
//! poses per bin (default 100), `LASER_BENCH_SPECKLE=C` the speckle contrast (default 1; 0
//! renders the smooth spots of the earlier figures).

use std::path::Path;

use umbrad::laser::synth::{
    render, render_pair, render_with_strays, PlanePose, Rng, SceneSettings, Stray, StrayKind,
    TrueSpot,
};
use umbrad::laser::{solve, Detector, PlaneSolution, Rig, SpotObservation};

const PAPER: &str = "seed paper (Electronics 2020, 9(5):807): position max 2.8%, < 50 mm at 1-4 m, ~50 mm at 5-7 m; attitude 0.5° / 6.6° / 2.6°";
/// A detection this close to a true spot is that spot, pixels.
const HIT_PX: f64 = 1.5;

/// One way of solving, over a bin.
#[derive(Default)]
struct Way {
    dist_err: Vec<f64>,
    dist_pct: Vec<f64>,
    /// Distance error over the reported σ.
    dist_pull: Vec<f64>,
    rep_dist: Vec<f64>,
    tx_err: Vec<f64>,
    ty_err: Vec<f64>,
    /// Per spot: its error along the line over its reported σ.
    spot_pull: Vec<f64>,
    good: usize,
    good_rejected: usize,
    refused: Vec<&'static str>,
}

impl Way {
    fn add(
        &mut self,
        pose: &PlanePose,
        rig: &Rig,
        truth: &[TrueSpot],
        result: Result<PlaneSolution, &'static str>,
    ) {
        let sol = match result {
            Ok(s) => s,
            Err(r) => {
                self.refused.push(r);
                return;
            }
        };
        let e = sol.distance_mm - pose.distance_mm;
        self.dist_err.push(e);
        self.dist_pct.push(100.0 * e / pose.distance_mm);
        self.dist_pull.push(e / sol.sigma_distance_mm);
        self.rep_dist.push(sol.sigma_distance_mm);
        self.tx_err.push(sol.theta_x_deg - pose.theta_x_deg);
        self.ty_err.push(sol.theta_y_deg - pose.theta_y_deg);
        for s in &sol.spots {
            let Some(t) = truth.iter().find(|t| t.laser == s.laser) else {
                continue;
            };
            if (s.u - t.u).hypot(s.v - t.v) > HIT_PX {
                continue;
            }
            self.good += 1;
            self.good_rejected += usize::from(!s.inlier);
            if s.inlier {
                self.spot_pull
                    .push(along_error(rig, s.laser, s.u - t.u, s.v - t.v) / s.sigma_px);
            }
        }
    }
}

/// The error `(du, dv)` of a spot of beam `laser` along its image line (the only direction that
/// moves the depth): the line runs along the beam's crossing direction, up to distortion.
fn along_error(rig: &Rig, laser: u32, du: f64, dv: f64) -> f64 {
    let c = rig.beam(laser).map_or([1.0, 0.0], |b| b.crossing_mm());
    (du * c[0] + dv * c[1]) / c[0].hypot(c[1])
}

#[derive(Default)]
struct Bin {
    poses: usize,
    /// As the rig says.
    rig: Way,
    /// The detector's σ alone.
    plain: Way,
    /// Every true spot, no rejection.
    all: Way,
    /// Measured centroid error along the line of every true spot detected, pixels.
    along_err: Vec<f64>,
    /// Per solved pose, per spot: (depth mm, baseline mm).
    geometry: Vec<Vec<(f64, f64)>>,
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0_f64, |m, x| m.max(x.abs()))
}

fn pct(a: usize, b: usize) -> f64 {
    100.0 * a as f64 / b.max(1) as f64
}

/// The rig without the frame's noise floor, and the rig that rejects nothing.
fn variants(rig: &Rig) -> (Rig, Rig) {
    let mut plain = rig.clone();
    plain.solve.across_line_noise = false;
    let mut keep = rig.clone();
    keep.solve.outlier_sigma = f64::INFINITY;
    (plain, keep)
}

fn pose_in(rng: &mut Rng, centre: f64) -> PlanePose {
    PlanePose {
        distance_mm: centre * rng.range(0.98, 1.02),
        theta_x_deg: rng.range(-30.0, 30.0),
        theta_y_deg: rng.range(-30.0, 30.0),
    }
}

/// The detections that are true spots.
fn true_detections(found: &[SpotObservation], truth: &[TrueSpot]) -> Vec<SpotObservation> {
    found
        .iter()
        .filter(|s| {
            truth
                .iter()
                .any(|t| t.laser == s.laser && (s.u - t.u).hypot(s.v - t.v) <= HIT_PX)
        })
        .copied()
        .collect()
}

/// Renders with `rig` (the truth) and solves with `calibrated` (the rig as calibrated).
fn run(
    rig: &Rig,
    calibrated: &Rig,
    settings: &SceneSettings,
    laser_off: bool,
    poses: usize,
    seed: u64,
) -> Vec<(f64, Bin)> {
    let mut detector = Detector::new(calibrated);
    let (plain, keep) = variants(calibrated);
    let mut rng = Rng::new(seed);
    (1..=7)
        .map(|m| {
            let centre = m as f64 * 1000.0;
            let mut bin = Bin::default();
            for i in 0..poses {
                let pose = pose_in(&mut rng, centre);
                let scene_seed = seed ^ ((m as u64) << 32) ^ i as u64;
                detector.reset_tracking();
                let (scene, found) = if laser_off {
                    let (scene, off) = render_pair(rig, &pose, settings, scene_seed);
                    let found = detector.detect(&scene.image.as_frame(), Some(&off.as_frame()));
                    let found = found.map(|f| f.to_vec()).unwrap_or_default();
                    (scene, found)
                } else {
                    let scene = render(rig, &pose, settings, scene_seed);
                    let found = detector.detect(&scene.image.as_frame(), None);
                    let found = found.map(|f| f.to_vec()).unwrap_or_default();
                    (scene, found)
                };
                bin.poses += 1;
                let truth = &scene.spots;
                let reason = |r: umbrad::laser::Refusal| r.reason.as_str();
                bin.rig
                    .add(&pose, rig, truth, solve(calibrated, &found).map_err(reason));
                bin.plain
                    .add(&pose, rig, truth, solve(&plain, &found).map_err(reason));
                let good = true_detections(&found, truth);
                bin.all
                    .add(&pose, rig, truth, solve(&keep, &good).map_err(reason));
                let mut geometry = Vec::new();
                for s in &good {
                    let (Some(t), Some(beam)) =
                        (truth.iter().find(|t| t.laser == s.laser), rig.beam(s.laser))
                    else {
                        continue;
                    };
                    bin.along_err
                        .push(along_error(rig, s.laser, s.u - t.u, s.v - t.v));
                    geometry.push((t.point_mm[2], beam.baseline_mm()));
                }
                bin.geometry.push(geometry);
            }
            (centre, bin)
        })
        .collect()
}

/// Prints a table; returns the goals it misses (`goals`: the 5-beam goals apply).
fn print(title: &str, rig: &Rig, bins: &[(f64, Bin)], goals: bool) -> Vec<String> {
    let f = rig.camera.fx.max(rig.camera.fy);
    println!("\n{title}");
    println!(
        "{:>2} {:>7} | {:>6} {:>6} {:>6} | {:>6} {:>5} | {:>6} {:>5} | {:>5} {:>5} {:>5} | {:>5} {:>5} | {:>5} {:>6} {:>5} | {:>6} {:>6}",
        "m", "ok/n", "d_rms", "d_max", "max%", "all", "ratio", "d_old", "r_old", "pull", "p_spt", "p_old",
        "rej%", "r_old%", "σ_u", "lim_N", "/lim", "θx_rms", "θy_rms"
    );
    let mut misses = Vec::new();
    for (centre, b) in bins {
        let sigma_u = rms(&b.along_err);
        let lim_n = (b
            .geometry
            .iter()
            .filter(|g| !g.is_empty())
            .map(|g| {
                1.0 / g
                    .iter()
                    .map(|&(z, bl)| (f * bl / (z * z * sigma_u)).powi(2))
                    .sum::<f64>()
            })
            .sum::<f64>()
            / b.geometry.len().max(1) as f64)
            .sqrt();
        let (w, p, a) = (&b.rig, &b.plain, &b.all);
        let d_rms = rms(&w.dist_err);
        let ratio = d_rms / rms(&a.dist_err);
        let pull = rms(&w.dist_pull);
        let spot_pull = rms(&w.spot_pull);
        let rejected = pct(w.good_rejected, w.good);
        println!(
            "{:>2} {:>3}/{:<3} | {:>6.2} {:>6.2} {:>6.3} | {:>6.2} {:>5.2} | {:>6.2} {:>5.2} | {:>5.2} {:>5.2} {:>5.2} | {:>5.2} {:>6.2} | {:>5.3} {:>6.2} {:>5.2} | {:>6.3} {:>6.3}",
            centre / 1000.0,
            w.dist_err.len(),
            b.poses,
            d_rms,
            max_abs(&w.dist_err),
            max_abs(&w.dist_pct),
            rms(&a.dist_err),
            ratio,
            rms(&p.dist_err),
            rms(&p.dist_err) / rms(&a.dist_err),
            pull,
            spot_pull,
            rms(&p.dist_pull),
            rejected,
            pct(p.good_rejected, p.good),
            sigma_u,
            lim_n,
            d_rms / lim_n,
            rms(&w.tx_err),
            rms(&w.ty_err),
        );
        if !w.refused.is_empty() {
            let mut r = w.refused.clone();
            r.sort();
            r.dedup();
            println!("      refused: {} ({})", w.refused.len(), r.join(", "));
        }
        if !goals {
            continue;
        }
        let m = (centre / 1000.0).round() as u32;
        let max_pct = max_abs(&w.dist_pct);
        let goal_pct = if m <= 4 { 0.5 } else { 1.0 };
        if max_pct > goal_pct {
            misses.push(format!(
                "{title}: {m} m: distance max {max_pct:.3}% > {goal_pct}%"
            ));
        }
        if ratio > 1.1 {
            misses.push(format!(
                "{title}: {m} m: distance RMS {ratio:.2}× the fit of every true spot (> 1.1×)"
            ));
        }
        for (what, v) in [("distance", pull), ("spot", spot_pull)] {
            if !(0.8..=1.25).contains(&v) {
                misses.push(format!(
                    "{title}: {m} m: {what} pull {v:.2} outside 0.8-1.25"
                ));
            }
        }
        if rejected >= 2.0 {
            misses.push(format!(
                "{title}: {m} m: {rejected:.1}% of good spots rejected (≥ 2%)"
            ));
        }
        if w.dist_err.len() < b.poses {
            misses.push(format!(
                "{title}: {m} m: {} of {} frames refused",
                b.poses - w.dist_err.len(),
                b.poses
            ));
        }
    }
    misses
}

/// Planted bad spots over a bin.
#[derive(Default)]
struct StrayBin {
    planted: usize,
    /// Bad spots the detector took for their beam's spot, per kind.
    detected: [usize; 3],
    /// ... and the solver dropped.
    caught: [usize; 3],
    /// The same without the frame's noise floor.
    caught_plain: [usize; 3],
    good: usize,
    good_rejected: usize,
    dist_err: Vec<f64>,
}

const KINDS: [StrayKind; 3] = [
    StrayKind::OtherSurface,
    StrayKind::Reflection,
    StrayKind::Clutter,
];

fn run_strays(
    rig: &Rig,
    settings: &SceneSettings,
    poses: usize,
    seed: u64,
) -> Vec<(f64, StrayBin)> {
    let mut detector = Detector::new(rig);
    let (plain, _) = variants(rig);
    let mut rng = Rng::new(seed);
    (1..=7)
        .map(|m| {
            let centre = m as f64 * 1000.0;
            let mut bin = StrayBin::default();
            for i in 0..poses {
                let pose = pose_in(&mut rng, centre);
                let beam = &rig.beams[rng.range(0.0, rig.beams.len() as f64) as usize];
                let kind = i % 3;
                let z = pose.intersect(beam).map_or(centre, |p| p[2]);
                let off = rng.range(0.1, 0.4) * if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
                let depth =
                    (z * (1.0 + off)).clamp(rig.detect.near_mm * 1.05, rig.detect.far_mm * 0.97);
                let stray = Stray {
                    laser: beam.id,
                    depth_mm: depth,
                    kind: KINDS[kind],
                };
                let scene_seed = seed ^ ((m as u64) << 32) ^ i as u64;
                let (scene, strays) =
                    render_with_strays(rig, &pose, settings, scene_seed, &[stray]);
                let Some(bad) = strays.first() else {
                    continue;
                };
                bin.planted += 1;
                detector.reset_tracking();
                let found = detector
                    .detect(&scene.image.as_frame(), None)
                    .map(|f| f.to_vec())
                    .unwrap_or_default();
                let is_bad = |s: &SpotObservation| {
                    s.laser == bad.laser && (s.u - bad.u).hypot(s.v - bad.v) <= HIT_PX
                };
                let planted_found = found.iter().any(is_bad);
                bin.detected[kind] += usize::from(planted_found);
                let dropped = |sol: &Result<PlaneSolution, _>| {
                    sol.as_ref()
                        .map(|s: &PlaneSolution| {
                            s.spots.iter().any(|s| s.laser == bad.laser && !s.inlier)
                        })
                        .unwrap_or(false)
                };
                let sol = solve(rig, &found);
                if planted_found {
                    bin.caught[kind] += usize::from(dropped(&sol));
                    bin.caught_plain[kind] += usize::from(dropped(&solve(&plain, &found)));
                }
                if let Ok(sol) = &sol {
                    bin.dist_err.push(sol.distance_mm - pose.distance_mm);
                    for s in &sol.spots {
                        let good = scene
                            .spots
                            .iter()
                            .any(|t| t.laser == s.laser && (s.u - t.u).hypot(s.v - t.v) <= HIT_PX);
                        if good {
                            bin.good += 1;
                            bin.good_rejected += usize::from(!s.inlier);
                        }
                    }
                }
            }
            (centre, bin)
        })
        .collect()
}

fn print_strays(title: &str, bins: &[(f64, StrayBin)]) -> Vec<String> {
    println!("\n{title}");
    println!(
        "{:>2} {:>7} | {:>6} {:>6} {:>6} {:>6} | {:>6} | {:>6} | {:>6}",
        "m", "planted", "found", "caught", "c_old", "/kind", "", "rej%", "d_rms"
    );
    let mut misses = Vec::new();
    let sum = |a: &[usize; 3]| a.iter().sum::<usize>();
    for (centre, b) in bins {
        let caught = pct(sum(&b.caught), sum(&b.detected));
        let kinds: Vec<String> = (0..3)
            .map(|k| format!("{:.0}", pct(b.caught[k], b.detected[k])))
            .collect();
        let rejected = pct(b.good_rejected, b.good);
        println!(
            "{:>2} {:>7} | {:>6} {:>5.1}% {:>5.1}% {:>10} | {:>5.2}% | {:>6.2}",
            centre / 1000.0,
            b.planted,
            sum(&b.detected),
            caught,
            pct(sum(&b.caught_plain), sum(&b.detected)),
            kinds.join("/"),
            rejected,
            rms(&b.dist_err),
        );
        let m = (centre / 1000.0).round() as u32;
        if caught <= 98.0 {
            misses.push(format!(
                "{title}: {m} m: {caught:.1}% of planted bad spots caught (≤ 98%)"
            ));
        }
        if rejected >= 2.0 {
            misses.push(format!(
                "{title}: {m} m: {rejected:.1}% of good spots rejected (≥ 2%)"
            ));
        }
    }
    misses
}

/// `text` (a rig file) with every `[[laser]]` direction's x and y moved by `dir_sigma` and
/// every origin coordinate by `origin_sigma_mm` (Gaussian, 1σ).
fn perturb_beams(text: &str, rng: &mut Rng, dir_sigma: f64, origin_sigma_mm: f64) -> String {
    let mut out = String::new();
    for line in text.lines() {
        let key = ["direction", "origin_mm"]
            .into_iter()
            .find(|k| line.starts_with(&format!("{k} = [")));
        let Some(key) = key else {
            out.push_str(line);
            out.push('\n');
            continue;
        };
        let inside = &line[line.find('[').unwrap() + 1..line.find(']').unwrap()];
        let mut v: Vec<f64> = inside
            .split(',')
            .map(|x| x.trim().parse().unwrap())
            .collect();
        let n = if key == "direction" { 2 } else { 3 };
        let sigma = if key == "direction" {
            dir_sigma
        } else {
            origin_sigma_mm
        };
        for x in v.iter_mut().take(n) {
            *x += sigma * rng.gaussian();
        }
        out.push_str(&format!("{key} = [{}, {}, {}]\n", v[0], v[1], v[2]));
    }
    out
}

fn main() {
    let poses = std::env::var("LASER_BENCH_POSES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100);
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rigs");
    let load = |name: &str| Rig::load(&dir.join(name)).unwrap_or_else(|e| panic!("{e}"));
    // Fully developed speckle (a rough surface under a polarized laser) through an f/4 lens.
    let speckle = std::env::var("LASER_BENCH_SPECKLE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1.0);
    let s = SceneSettings {
        speckle_contrast: speckle,
        ..SceneSettings::default()
    };
    // The detector is told the rendered camera's shot noise, as a rig file tells it a real
    // camera's (`[detect] shot_noise_gain`).
    let with_gain = |mut rig: Rig| {
        rig.detect.shot_noise_gain = s.shot_noise_gain;
        rig
    };
    let rig5 = with_gain(load("example-5beam.toml"));
    let rig3 = with_gain(load("example-3beam.toml"));
    // A calibration error: each beam's direction off by 0.1 mrad and its origin by 0.1 mm
    // (1σ per axis), the solver not knowing it.
    let miscalibrated = {
        let text = std::fs::read_to_string(dir.join("example-5beam.toml")).unwrap();
        let mut rng = Rng::new(77);
        let perturbed = perturb_beams(&text, &mut rng, 1e-4, 0.1);
        with_gain(Rig::parse(&perturbed, "miscalibrated").unwrap_or_else(|e| panic!("{e}")))
    };
    println!("laser accuracy: {poses} poses per bin, distance ±2% around the bin, θx, θy uniform in ±30°");
    println!(
        "scene: spot flux {} counts·px at 1 m (1/z², cos incidence), beam σ {} mm + {} mrad, blur {} px; \
         speckle contrast {}, f/{} at {} nm on {} µm pixels (grain {:.2} px); \
         background {} ± {} smooth ± {} fine; read noise {} counts, shot variance {}·signal; \
         {} spot-like + {} disk clutter blobs",
        s.spot_flux_at_1m, s.beam_sigma_mm, s.divergence_mrad, s.psf_sigma_px, s.speckle_contrast,
        s.f_number, s.wavelength_nm, s.pixel_pitch_um, s.speckle_grain_px(), s.background,
        s.smooth_texture, s.fine_texture, s.read_noise, s.shot_noise_gain, s.clutter_spots,
        s.clutter_disks
    );
    println!("columns: d = distance error with all beams as the rig solves (mm, %); all = RMS of the fit of every true spot");
    println!("  (no rejection), ratio = d_rms / all; d_old, r_old = the same without the frame's noise floor (detector σ alone);");
    println!("  pull = RMS of distance error / reported σ, p_spt = per spot along its line (inliers), p_old = distance pull without the floor;");
    println!("  rej% = good spots rejected as outliers (r_old% without the floor); σ_u = measured centroid error along the line (px RMS);");
    println!("  lim_N = physical limit z²σ_u/(f·b) over all spots, /lim = d_rms / lim_N; θ RMS in degrees");
    println!("{PAPER}");
    let mut misses = Vec::new();
    misses.extend(print(
        "5-beam rig (example-5beam.toml)",
        &rig5,
        &run(&rig5, &rig5, &s, false, poses, 1),
        true,
    ));
    misses.extend(print_strays(
        "5-beam rig, one stray spot per frame (other surface / reflection / clutter on the line, 10-40% off in depth): found = taken for the beam's spot, caught = dropped (c_old without the floor; /kind in that order, %)",
        &run_strays(&rig5, &s, poses, 4),
    ));
    print(
        "3-beam rig (example-3beam.toml), no goals",
        &rig3,
        &run(&rig3, &rig3, &s, false, poses, 2),
        false,
    );
    print(
        "5-beam rig, laser-off frame subtracted, no goals",
        &rig5,
        &run(&rig5, &rig5, &s, true, poses, 3),
        false,
    );
    // Not a goal: what calibration error costs, beside the first table.
    print(
        "5-beam rig, solved with beams miscalibrated by 0.1 mrad / 0.1 mm (1σ), no goals",
        &rig5,
        &run(&rig5, &miscalibrated, &s, false, poses, 1),
        false,
    );
    println!("\ngoals (5-beam, laser-on): distance max ≤ 0.5% at 1-4 m, ≤ 1% at 5-7 m; RMS ≤ 1.1× the fit of every true spot;");
    println!("  pull 0.8-1.25; good spots rejected < 2%; planted bad spots caught > 98%");
    if misses.is_empty() {
        println!("all goals met");
    }
    for m in misses {
        println!("missed: {m}");
    }
}
