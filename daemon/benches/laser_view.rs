//! Accuracy of the objective view (`laser::view`): an observing camera without lasers located
//! in the frame of the 5-beam example rig's camera from that rig's spots, on rendered image
//! pairs with known relative poses, per distance bin 1–4 m.
//!
//! Each pose: the plane at the bin's distance ±0.25 m with θx, θy uniform in ±20°; the observer
//! (`config/rigs/example-observer.toml`, another camera) 0.3–0.8 m to a side of the subject in
//! a random direction, ±0.2 m along its axis, pointed at the spots' centre to within 3° and
//! rolled by up to 15°. Both frames are rendered with laser speckle, textured backgrounds and
//! clutter (`synth::render_pair`, `synth::render_observer`); the subject's plane is detected
//! and solved as the daemon does (laser-off frame subtracted), the observer's spots are found
//! by `laser::sight` and the pose by `laser::view::locate`, three ways:
//!
//! - **search**: no prior pose: every matching of seen spots to beams is tried;
//! - **prior**: from a prior 2° and 30 mm off the truth (a mount as configured, or the last
//!   frame's pose), as the daemon runs;
//! - **no off frame**: the observer's laser-on frame alone (clutter is seen as spots too),
//!   with the prior.
//!
//! Prints per bin and way: frames solved, position error (norm of the observer's centre, mm)
//! median / p95 / RMS, angle error (deg) median / p95, the pull of the reported covariance
//! (RMS over the six components of error/σ; 1 = honest), and the refusals by reason.
//!
//! `cargo bench -p umbrad --bench laser_view` (release). `LASER_BENCH_POSES=N` sets the poses
//! per bin (default 100), `LASER_BENCH_SPECKLE=C` the speckle contrast (default 1, fully
//! developed; 0 renders smooth spots).

use std::path::Path;

use nalgebra::{Rotation3, Unit, Vector3};
use umbrad::laser::sight::Sighter;
use umbrad::laser::synth::{render_observer, render_pair, PlanePose, Rng, SceneSettings};
use umbrad::laser::view::{locate, rotation_vector, Pose, ViewSettings};
use umbrad::laser::{Detector, Rig};

#[derive(Default)]
struct Way {
    pos_err: Vec<f64>,
    angle_err: Vec<f64>,
    pull2: Vec<f64>,
    refused: Vec<&'static str>,
}

impl Way {
    fn add(&mut self, truth: &Pose, got: Result<umbrad::laser::view::ViewSolution, &'static str>) {
        let got = match got {
            Ok(g) => g,
            Err(r) => {
                self.refused.push(r);
                return;
            }
        };
        let d = got.pose.position_mm - truth.position_mm;
        let phi = rotation_vector(&(got.pose.rotation * truth.rotation.transpose()));
        self.pos_err.push(d.norm());
        self.angle_err.push(phi.norm().to_degrees());
        let e = [d.x, d.y, d.z, phi.x, phi.y, phi.z];
        for (k, v) in e.iter().enumerate() {
            self.pull2.push(v * v / got.covariance[(k, k)]);
        }
    }

    fn row(&self, bin: f64, name: &str, n: usize) {
        let q = |v: &[f64], p: f64| {
            let mut v = v.to_vec();
            v.sort_by(f64::total_cmp);
            if v.is_empty() {
                return f64::NAN;
            }
            v[((v.len() - 1) as f64 * p).round() as usize]
        };
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        let pull = (self.pull2.iter().sum::<f64>() / self.pull2.len() as f64).sqrt();
        let mut reasons: Vec<(&str, usize)> = Vec::new();
        for r in &self.refused {
            match reasons.iter_mut().find(|(k, _)| k == r) {
                Some((_, c)) => *c += 1,
                None => reasons.push((r, 1)),
            }
        }
        let reasons: Vec<String> = reasons.iter().map(|(r, c)| format!("{r} {c}")).collect();
        println!(
            "| {bin:.0} m | {name} | {:.1}% | {:.1} / {:.1} / {:.1} | {:.2} / {:.2} | {pull:.2} | {} |",
            100.0 * self.pos_err.len() as f64 / n as f64,
            q(&self.pos_err, 0.5),
            q(&self.pos_err, 0.95),
            rms(&self.pos_err),
            q(&self.angle_err, 0.5),
            q(&self.angle_err, 0.95),
            if reasons.is_empty() {
                "-".to_string()
            } else {
                reasons.join(", ")
            }
        );
    }
}

fn rig(name: &str) -> Rig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config/rigs")
        .join(name);
    Rig::load(&path).unwrap()
}

/// The observer 0.3–0.8 m to a side of the subject, pointed at `target` within 3°, rolled.
fn observer_pose(target: Vector3<f64>, rng: &mut Rng) -> Pose {
    let side = rng.range(300.0, 800.0);
    let a = rng.range(0.0, std::f64::consts::TAU);
    let c = Vector3::new(side * a.cos(), side * a.sin(), rng.range(-200.0, 200.0));
    let z = (target - c).normalize();
    let tilt = Rotation3::from_axis_angle(
        &Unit::new_normalize(Vector3::new(rng.gaussian(), rng.gaussian(), 0.0)),
        rng.range(0.0, 3.0).to_radians(),
    );
    let z = tilt * z;
    let x = Vector3::y().cross(&z).normalize();
    let y = z.cross(&x);
    let roll =
        Rotation3::from_axis_angle(&Unit::new_normalize(z), rng.range(-15.0, 15.0).to_radians());
    let r = roll.matrix() * nalgebra::Matrix3::from_columns(&[x, y, z]);
    Pose {
        rotation: r,
        position_mm: c,
    }
}

/// `truth` moved 30 mm and turned 2° in random directions.
fn prior(truth: &Pose, rng: &mut Rng) -> Pose {
    let dir =
        |rng: &mut Rng| Vector3::new(rng.gaussian(), rng.gaussian(), rng.gaussian()).normalize();
    let turn = Rotation3::from_scaled_axis(dir(rng) * 2f64.to_radians());
    Pose {
        rotation: turn.matrix() * truth.rotation,
        position_mm: truth.position_mm + dir(rng) * 30.0,
    }
}

fn main() {
    let poses: usize = std::env::var("LASER_BENCH_POSES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100);
    let subject = rig("example-5beam.toml");
    let observer = rig("example-observer.toml");
    let settings = SceneSettings {
        speckle_contrast: std::env::var("LASER_BENCH_SPECKLE")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1.0),
        ..SceneSettings::default()
    };
    let view = ViewSettings::from_rig(&observer);
    println!(
        "objective view, {poses} poses per bin, speckle contrast {}: 5-beam subject, \
         example-observer camera",
        settings.speckle_contrast
    );
    println!(
        "| bin | way | solved | position err mm p50 / p95 / RMS | angle err ° p50 / p95 | pull | refused |"
    );
    println!("|---|---|---|---|---|---|---|");
    let mut rng = Rng::new(20261217);
    let mut detector = Detector::new(&subject);
    let mut sighter = Sighter::new(&observer);
    for bin in [1.0, 2.0, 3.0, 4.0] {
        let (mut search, mut with_prior, mut no_off) =
            (Way::default(), Way::default(), Way::default());
        for k in 0..poses {
            let plane = PlanePose {
                distance_mm: 1000.0 * (bin + rng.range(-0.25, 0.25)),
                theta_x_deg: rng.range(-20.0, 20.0),
                theta_y_deg: rng.range(-20.0, 20.0),
            };
            let seed = (bin as u64) << 32 | k as u64;
            let (scene, off) = render_pair(&subject, &plane, &settings, seed);
            detector.reset_tracking();
            let sol = detector.solve_with_laser_off(&scene.image.as_frame(), &off.as_frame());
            let target = Vector3::new(0.0, 0.0, plane.distance_mm);
            let truth = observer_pose(target, &mut rng);
            let start = prior(&truth, &mut rng);
            let Ok(sol) = sol else {
                for w in [&mut search, &mut with_prior, &mut no_off] {
                    w.refused.push("subject_refused");
                }
                continue;
            };
            let (seen_scene, seen_off) =
                render_observer(&subject, &plane, &observer.camera, &truth, &settings, seed);
            let run = |seen: Result<Vec<_>, _>, prior: Option<&Pose>| match seen {
                Ok(seen) => locate(&subject, &sol, &observer.camera, &seen, prior, &view)
                    .map_err(|e| e.as_str()),
                Err(e) => Err(umbrad::laser::view::ViewRefusal::as_str(e)),
            };
            let seen = sighter.sight(&seen_scene.image.as_frame(), Some(&seen_off.as_frame()));
            search.add(&truth, run(seen.clone(), None));
            with_prior.add(&truth, run(seen, Some(&start)));
            let alone = sighter.sight(&seen_scene.image.as_frame(), None);
            no_off.add(&truth, run(alone, Some(&start)));
        }
        search.row(bin, "search", poses);
        with_prior.row(bin, "prior", poses);
        no_off.row(bin, "no off frame", poses);
    }
}
