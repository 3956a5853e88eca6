//! Accuracy of the laser-visual plane solution on rendered scenes (synth: spots through the lens
//! model, read + shot noise, smooth + fine background texture, clutter blobs), per distance bin
//! 1–7 m with θx, θy uniform in ±30°, for the 5- and 3-beam example rigs, with laser-off
//! frames for the 5-beam rig, and for the 5-beam rig solved with a miscalibrated copy of itself
//! (what calibration error costs). Prints, per bin: distance error RMS/max (mm, %), attitude error
//! RMS/max, the measured spread against the reported σ, the detector's measured centroid noise
//! σ_u along the line, and the physical limit σ_z ≈ z²σ_u/(f·b) for one spot and for all spots
//! together (1/σ² = Σ 1/σ_zi²), using that measured σ_u.
//!
//! `cargo bench -p umbrad --bench laser_accuracy` (release). `LASER_BENCH_POSES=N` sets the
//! poses per bin (default 100).

use std::path::Path;

use umbrad::laser::synth::{render, render_pair, PlanePose, Rng, SceneSettings};
use umbrad::laser::{Detector, Rig};

const PAPER: &str = "seed paper (Electronics 2020, 9(5):807): position max 2.8%, < 50 mm at 1-4 m, ~50 mm at 5-7 m; attitude 0.5° / 6.6° / 2.6°";

#[derive(Default)]
struct Bin {
    poses: usize,
    refused: Vec<&'static str>,
    dist_err: Vec<f64>,
    dist_pct: Vec<f64>,
    tx_err: Vec<f64>,
    ty_err: Vec<f64>,
    rep_dist: Vec<f64>,
    rep_tx: Vec<f64>,
    rep_ty: Vec<f64>,
    along_err: Vec<f64>,
    /// Per spot: its error along the line over the σ the detector reported for it.
    pull: Vec<f64>,
    /// Per solved pose, per spot: (depth mm, baseline mm).
    geometry: Vec<Vec<(f64, f64)>>,
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0_f64, |m, x| m.max(x.abs()))
}

fn std(v: &[f64]) -> f64 {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt()
}

/// Renders with `rig` (the truth) and solves with `calibrated` (the rig as calibrated).
fn run(rig: &Rig, calibrated: &Rig, laser_off: bool, poses: usize, seed: u64) -> Vec<(f64, Bin)> {
    let settings = SceneSettings::default();
    let mut detector = Detector::new(calibrated);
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
                detector.reset_tracking();
                let (scene, result) = if laser_off {
                    let (scene, off) = render_pair(rig, &pose, &settings, scene_seed);
                    let r = detector.solve_with_laser_off(&scene.image.as_frame(), &off.as_frame());
                    (scene, r)
                } else {
                    let scene = render(rig, &pose, &settings, scene_seed);
                    let r = detector.solve(&scene.image.as_frame());
                    (scene, r)
                };
                bin.poses += 1;
                let sol = match result {
                    Ok(s) => s,
                    Err(r) => {
                        bin.refused.push(r.reason.as_str());
                        continue;
                    }
                };
                let e = sol.distance_mm - pose.distance_mm;
                bin.dist_err.push(e);
                bin.dist_pct.push(100.0 * e / pose.distance_mm);
                bin.tx_err.push(sol.theta_x_deg - pose.theta_x_deg);
                bin.ty_err.push(sol.theta_y_deg - pose.theta_y_deg);
                bin.rep_dist.push(sol.sigma_distance_mm);
                bin.rep_tx.push(sol.sigma_theta_x_deg);
                bin.rep_ty.push(sol.sigma_theta_y_deg);
                let mut geometry = Vec::new();
                for t in &scene.spots {
                    let Some(beam) = rig.beam(t.laser) else {
                        continue;
                    };
                    let Some(s) = sol.spots.iter().find(|s| s.laser == t.laser) else {
                        continue;
                    };
                    // Error along the image line (the only one that moves the depth): the line
                    // runs along the beam's crossing direction, up to distortion.
                    let c = beam.crossing_mm();
                    let l = c[0].hypot(c[1]);
                    let along = ((s.u - t.u) * c[0] + (s.v - t.v) * c[1]) / l;
                    bin.along_err.push(along);
                    bin.pull.push(along / s.sigma_px);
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
    let mean_b = rig.beams.iter().map(|b| b.baseline_mm()).sum::<f64>() / rig.beams.len() as f64;
    println!("\n{title}");
    println!(
        "{:>4} {:>8} | {:>7} {:>7} {:>6} {:>6} | {:>7} {:>7} | {:>6} {:>5} {:>7} {:>7} {:>5} | {:>6} {:>6} {:>6} {:>6} | {:>6} {:>6} {:>6} {:>6}",
        "m", "ok/n", "d_rms", "d_max", "rms%", "max%", "σd_meas", "σd_rep", "σ_u", "pull", "lim_1", "lim_N", "ratio",
        "θx_rms", "θx_max", "θy_rms", "θy_max", "σθx_ms", "σθx_rp", "σθy_ms", "σθy_rp"
    );
    let mut misses = Vec::new();
    for (centre, b) in bins {
        let sigma_u = rms(&b.along_err);
        let z = centre;
        let lim_1 = z * z * sigma_u / (f * mean_b);
        // All spots together, per pose, then RMS over the poses.
        let lim_n = (b
            .geometry
            .iter()
            .map(|g| {
                1.0 / g
                    .iter()
                    .map(|&(z, bl)| (f * bl / (z * z * sigma_u)).powi(2))
                    .sum::<f64>()
            })
            .sum::<f64>()
            / b.geometry.len().max(1) as f64)
            .sqrt();
        let d_rms = rms(&b.dist_err);
        let ratio = d_rms / lim_n;
        println!(
            "{:>4} {:>4}/{:<3} | {:>7.2} {:>7.2} {:>6.3} {:>6.3} | {:>7.2} {:>7.2} | {:>6.3} {:>5.2} {:>7.2} {:>7.2} {:>5.2} | {:>6.3} {:>6.3} {:>6.3} {:>6.3} | {:>6.3} {:>6.3} {:>6.3} {:>6.3}",
            centre / 1000.0,
            b.dist_err.len(),
            b.poses,
            d_rms,
            max_abs(&b.dist_err),
            rms(&b.dist_pct),
            max_abs(&b.dist_pct),
            std(&b.dist_err),
            rms(&b.rep_dist),
            sigma_u,
            rms(&b.pull),
            lim_1,
            lim_n,
            ratio,
            rms(&b.tx_err),
            max_abs(&b.tx_err),
            rms(&b.ty_err),
            max_abs(&b.ty_err),
            std(&b.tx_err),
            rms(&b.rep_tx),
            std(&b.ty_err),
            rms(&b.rep_ty),
        );
        if !b.refused.is_empty() {
            let mut r = b.refused.clone();
            r.sort();
            r.dedup();
            println!("      refused: {} ({})", b.refused.len(), r.join(", "));
        }
        if !goals {
            continue;
        }
        let m = (centre / 1000.0).round() as u32;
        let max_pct = max_abs(&b.dist_pct);
        let goal_pct = if m <= 4 { 0.5 } else { 1.0 };
        if max_pct > goal_pct {
            misses.push(format!(
                "{title}: {m} m: distance max {max_pct:.3}% > {goal_pct}%"
            ));
        }
        if ratio > 1.5 {
            misses.push(format!(
                "{title}: {m} m: distance RMS {ratio:.2}× the physical limit (> 1.5×)"
            ));
        }
        let att = rms(&b.tx_err).max(rms(&b.ty_err));
        if (m == 1 && att > 0.3) || (m == 2 && att > 1.0) {
            misses.push(format!(
                "{title}: {m} m: attitude RMS {att:.3}° over the goal"
            ));
        }
        if b.dist_err.len() < b.poses {
            misses.push(format!(
                "{title}: {m} m: {} of {} frames refused",
                b.poses - b.dist_err.len(),
                b.poses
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
    let s = SceneSettings::default();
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
         background {} ± {} smooth ± {} fine; read noise {} counts, shot variance {}·signal; \
         {} spot-like + {} disk clutter blobs",
        s.spot_flux_at_1m, s.beam_sigma_mm, s.divergence_mrad, s.psf_sigma_px, s.background, s.smooth_texture,
        s.fine_texture, s.read_noise, s.shot_noise_gain, s.clutter_spots, s.clutter_disks
    );
    println!("columns: d = distance error (mm, %), σd_meas = spread of the error, σd_rep = RMS of the reported σ,");
    println!("  σ_u = measured centroid error along the line (px, RMS), pull = RMS of each spot's error over its reported σ (1 = honest),");
    println!("  lim_1 = z²σ_u/(f·b) for one spot (mean b),");
    println!("  lim_N = all spots together, ratio = d_rms / lim_N; θ errors in degrees, σθ measured vs reported");
    println!("{PAPER}");
    let mut misses = Vec::new();
    misses.extend(print(
        "5-beam rig (example-5beam.toml)",
        &rig5,
        &run(&rig5, &rig5, false, poses, 1),
        true,
    ));
    misses.extend(print(
        "3-beam rig (example-3beam.toml), no goals",
        &rig3,
        &run(&rig3, &rig3, false, poses, 2),
        false,
    ));
    misses.extend(print(
        "5-beam rig, laser-off frame subtracted",
        &rig5,
        &run(&rig5, &rig5, true, poses, 3),
        true,
    ));
    // Not a goal: what calibration error costs, beside the first table.
    print(
        "5-beam rig solved with beams miscalibrated by 0.1 mrad / 0.1 mm (1σ), no goals",
        &rig5,
        &run(&rig5, &miscalibrated, false, poses, 1),
        false,
    );
    println!("\ngoals (5-beam): distance max ≤ 0.5% at 1-4 m, ≤ 1% at 5-7 m; attitude RMS ≤ 0.3° at 1 m, ≤ 1° at 2 m; RMS ≤ 1.5× limit");
    if misses.is_empty() {
        println!("all goals met");
    }
    for m in misses {
        println!("missed: {m}");
    }
}
