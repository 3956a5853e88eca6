//! Speed of the laser-visual pipeline on one core: a 1280×720 frame from its bytes to the plane
//! solution (`Frame::packed` + `Detector::solve`), searching every beam's whole line (each frame
//! unrelated to the last) and tracking (the previous frame's spots searched around first), for
//! Gray8 and YUYV input and for a laser-on/laser-off pair; and the solver alone from spots.
//! Eight rendered scenes (1–7 m, tilted, clutter) are cycled.
//!
//! `cargo bench -p umbrad --bench laser_speed` (release). Prints median, p99 and mean per case.

use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

use umbrad::laser::synth::{exact_spots, gray_to_yuyv, render_pair, PlanePose, SceneSettings};
use umbrad::laser::{solve, Detector, Frame, Image, PixelFormat, Rig};

const WARMUP: usize = 300;
const RUNS: usize = 4000;

fn report(name: &str, mut times: Vec<Duration>) {
    times.sort();
    let us = |d: Duration| d.as_secs_f64() * 1e6;
    let median = times[times.len() / 2];
    let p99 = times[(times.len() * 99) / 100];
    let mean = times.iter().map(|&d| us(d)).sum::<f64>() / times.len() as f64;
    println!(
        "{name:<44} median {:>7.1} µs   p99 {:>7.1} µs   mean {:>7.1} µs",
        us(median),
        us(p99),
        mean
    );
}

/// `f(i)` timed for `runs` calls after `warmup` untimed ones, `i` counting from 0 through
/// both.
fn timed<R>(warmup: usize, runs: usize, mut f: impl FnMut(usize) -> R) -> Vec<Duration> {
    let mut times = Vec::with_capacity(runs);
    for i in 0..warmup + runs {
        let start = Instant::now();
        let r = f(i);
        let elapsed = start.elapsed();
        black_box(&r);
        if i >= warmup {
            times.push(elapsed);
        }
    }
    times
}

fn time_frames(
    name: &str,
    rig: &Rig,
    frames: &[(Image, Image)],
    format: PixelFormat,
    tracking: bool,
    laser_off: bool,
) {
    let mut detector = Detector::new(rig);
    let mut times = Vec::with_capacity(RUNS);
    let mut per_scene: Vec<Vec<Duration>> = vec![Vec::new(); frames.len()];
    let mut solved = 0usize;
    for i in 0..WARMUP + RUNS {
        // Tracking: the same scene for a stretch of frames, as a camera sees a slow robot.
        let k = if tracking {
            (i / 500) % frames.len()
        } else {
            i % frames.len()
        };
        let (on, off) = &frames[k];
        if !tracking {
            detector.reset_tracking();
        }
        let start = Instant::now();
        let frame = match Frame::packed(on.width, on.height, format, black_box(&on.data)) {
            Ok(f) => f,
            Err(e) => panic!("{e}"),
        };
        let result = if laser_off {
            match Frame::packed(off.width, off.height, format, black_box(&off.data)) {
                Ok(o) => detector.solve_with_laser_off(&frame, &o),
                Err(e) => panic!("{e}"),
            }
        } else {
            detector.solve(&frame)
        };
        let elapsed = start.elapsed();
        solved += usize::from(result.is_ok());
        black_box(&result);
        if i >= WARMUP {
            times.push(elapsed);
            per_scene[k].push(elapsed);
        }
    }
    assert!(
        solved > (WARMUP + RUNS) * 9 / 10,
        "{name}: only {solved} frames solved"
    );
    report(name, times);
    let medians: Vec<String> = per_scene
        .iter_mut()
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.sort();
            format!("{:.0}", t[t.len() / 2].as_secs_f64() * 1e6)
        })
        .collect();
    println!(
        "{:<44} per scene (1, 1.5, 2, 3, 4, 5, 6, 7 m) median µs: {}",
        "",
        medians.join(" ")
    );
}

fn main() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rigs/example-5beam.toml");
    let rig = Rig::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let poses: Vec<PlanePose> = [
        (1000.0, 10.0, -5.0),
        (1500.0, -20.0, 15.0),
        (2000.0, 0.0, 0.0),
        (3000.0, 25.0, 10.0),
        (4000.0, -10.0, -25.0),
        (5000.0, 5.0, 20.0),
        (6000.0, -15.0, 0.0),
        (7000.0, 20.0, -20.0),
    ]
    .iter()
    .map(|&(d, tx, ty)| PlanePose {
        distance_mm: d,
        theta_x_deg: tx,
        theta_y_deg: ty,
    })
    .collect();
    let settings = SceneSettings::default();
    let gray: Vec<(Image, Image)> = poses
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let (scene, off) = render_pair(&rig, p, &settings, 1000 + i as u64);
            (scene.image, off)
        })
        .collect();
    let yuyv: Vec<(Image, Image)> = gray
        .iter()
        .map(|(a, b)| (gray_to_yuyv(a), gray_to_yuyv(b)))
        .collect();
    println!(
        "laser speed: {}x{} frames, {} beams, {RUNS} frames per case after {WARMUP} warm-up, one thread",
        rig.camera.width,
        rig.camera.height,
        rig.beams.len()
    );
    time_frames(
        "Gray8, bytes -> solution, full line search",
        &rig,
        &gray,
        PixelFormat::Gray8,
        false,
        false,
    );
    time_frames(
        "Gray8, bytes -> solution, tracking",
        &rig,
        &gray,
        PixelFormat::Gray8,
        true,
        false,
    );
    time_frames(
        "YUYV, bytes -> solution, full line search",
        &rig,
        &yuyv,
        PixelFormat::Yuyv,
        false,
        false,
    );
    time_frames(
        "YUYV, bytes -> solution, tracking",
        &rig,
        &yuyv,
        PixelFormat::Yuyv,
        true,
        false,
    );
    time_frames(
        "Gray8 on/off pair -> solution, full search",
        &rig,
        &gray,
        PixelFormat::Gray8,
        false,
        true,
    );

    let spots: Vec<_> = poses.iter().map(|p| exact_spots(&rig, p)).collect();
    let times = timed(WARMUP, RUNS, |i| {
        solve(&rig, black_box(&spots[i % spots.len()]))
    });
    report("solver alone (5 spots -> plane)", times);
    observer(&rig, &poses);
}

/// The objective view: an observing camera's frame (example-observer.toml, 1280×800) from its
/// bytes to its seen spots (`Sighter::sight`, laser-off frame subtracted, and alone), and the
/// pose from the spots (`view::locate` with the prior a daemon has), on the same planes seen
/// from 0.5 m to the side.
fn observer(rig: &Rig, poses: &[PlanePose]) {
    use umbrad::laser::sight::Sighter;
    use umbrad::laser::synth::render_observer;
    use umbrad::laser::view::{locate, Pose, ViewSettings};
    let observer = Rig::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rigs/example-observer.toml"),
    )
    .unwrap();
    let settings = SceneSettings::default();
    let mut detector = Detector::new(rig);
    let cases: Vec<_> = poses
        .iter()
        .enumerate()
        .filter_map(|(i, p)| {
            let target = nalgebra::Vector3::new(0.0, 0.0, p.distance_mm);
            let at = nalgebra::Vector3::new(500.0, 0.0, 0.0);
            let z = (target - at).normalize();
            let x = nalgebra::Vector3::y().cross(&z).normalize();
            let pose = Pose {
                rotation: nalgebra::Matrix3::from_columns(&[x, z.cross(&x), z]),
                position_mm: at,
            };
            let (scene, off) = render_pair(rig, p, &settings, 2000 + i as u64);
            let plane = detector
                .solve_with_laser_off(&scene.image.as_frame(), &off.as_frame())
                .ok()?;
            let (seen, seen_off) =
                render_observer(rig, p, &observer.camera, &pose, &settings, 2000 + i as u64);
            Some((plane, seen.image, seen_off, pose))
        })
        .collect();
    let mut sighter = Sighter::new(&observer);
    let view = ViewSettings::from_rig(&observer);
    for (name, with_off) in [
        ("observer frame -> seen spots, laser-off subtracted", true),
        ("observer frame -> seen spots, alone", false),
    ] {
        let times = timed(WARMUP / 20, RUNS / 20, |i| {
            let (_, on, off, _) = &cases[i % cases.len()];
            let off = off.as_frame();
            sighter.sight(black_box(&on.as_frame()), with_off.then_some(&off))
        });
        report(name, times);
    }
    let seen: Vec<_> = cases
        .iter()
        .map(|(_, on, off, _)| {
            sighter
                .sight(&on.as_frame(), Some(&off.as_frame()))
                .unwrap()
        })
        .collect();
    let pose_of = |i: usize, prior: bool| {
        let (plane, _, _, pose) = &cases[i % cases.len()];
        let spots = black_box(&seen[i % cases.len()]);
        locate(
            rig,
            plane,
            &observer.camera,
            spots,
            prior.then_some(pose),
            &view,
        )
    };
    report(
        "observer pose from its spots (prior)",
        timed(WARMUP, RUNS, |i| pose_of(i, true)),
    );
    let times = timed(WARMUP / 20, RUNS / 20, |i| pose_of(i, false));
    report("observer pose from its spots (no prior)", times);
}
