//! Replay speed: how much faster than real time a field record goes through the core.
//!
//! Writes a 10-minute record of a robot with the daemon's own recorder: a 5 Hz GPS receiver
//! (GGA, GSA, RMC every epoch, four GSV every fifth, read one sentence per read as a tty
//! delivers them), a commanded bridge of 4 LV-MaxSonars (5 cycles a second, as fast as a chain of 4 ranges: the trigger
//! written, `$SBC` and four `$SB` lines read), 2 cameras at 30 fps (plane observations of a
//! rendered wall, the laser path's output) and the device reports every second. Then replays
//! it:
//!
//! - in this process: read the file, step every event through the core into a sink that
//!   keeps nothing (the core's own cost);
//! - `umbrad replay PATH --max` (release build): read, step, publish on a bus;
//! - `umbrad replay PATH --dump > /dev/null`: read, step, encode every sample as JSON.
//!
//! Prints the median and p99 wall time of each over several runs and the speed-up over real
//! time (goal: ≥ 200×).
//!
//! ```sh
//! cargo build --release -p umbrad
//! cargo bench -p umbra-tests --bench replay_speed -- [--runs N] [--minutes M]
//! ```

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use umbra_msg::{device_kind, device_state, set_fixed_str, DeviceEntry};
use umbra_tests::Scratch;
use umbrad::body::{BodyPose, Mount};
use umbrad::contract::{DeviceReport, PortInput, PortTraffic};
use umbrad::core::replay::replay_into;
use umbrad::core::{CoreEvent, Outputs, SampleRef};
use umbrad::laser::synth::{render, PlanePose, SceneSettings};
use umbrad::laser::{process::process, Detector, Rig};
use umbrad::record::{RecordHeader, Recorder};

const MS: u64 = 1_000_000;
const S: u64 = 1_000_000_000;

/// Counts samples and keeps nothing.
#[derive(Default)]
struct Count(u64);

impl Outputs for Count {
    fn publish(&mut self, sample: SampleRef<'_>) {
        std::hint::black_box(sample);
        self.0 += 1;
    }
}

fn nmea(body: &str) -> Vec<u8> {
    let sum = body.bytes().fold(0u8, |a, b| a ^ b);
    format!("${body}*{sum:02X}\r\n").into_bytes()
}

fn config_text(laser: &Path) -> String {
    let rig = laser.join("rig-640x360.toml");
    let mut text = String::from(
        "[bus]\ndomain = \"replay-bench\"\n\n[gps]\ndevice = \"/dev/umbra/gps\"\nbaud = 38400\n\n\
         [sonar]\nsequencing = \"commanded\"\ncycle_ms = 200\n\n\
         [sonar.bridge]\nport = \"/dev/umbra/sonar-bridge\"\n\n\
         [sonar.footprint]\nlength_m = 0.6\nwidth_m = 0.4\n",
    );
    for (id, yaw) in [(0, 45.0), (1, 0.0), (2, 0.0), (3, -45.0)] {
        text.push_str(&format!(
            "\n[[sonar.sensors]]\nid = {id}\nname = \"s{id}\"\nmodel = \"lv_maxsonar_ez\"\n\
             mount = {{ x_m = 0.3, y_m = 0.0, yaw_deg = {yaw:.1}, beam_width_deg = 30.0 }}\n"
        ));
    }
    for id in 0..2 {
        text.push_str(&format!(
            "\n[[camera]]\nid = {id}\nname = \"cam{id}\"\nrig = \"{}\"\nsource = \"v4l2\"\n\
             device = \"/dev/video{id}\"\nfps = 30.0\n",
            rig.display()
        ));
    }
    text
}

fn device(index: usize, name: &str, kind: u8, state: u8, now: u64) -> DeviceReport {
    let mut entry = DeviceEntry {
        kind,
        state,
        state_since_mono_ns: now,
        last_rx_mono_ns: now,
        ..DeviceEntry::default()
    };
    set_fixed_str(&mut entry.name, name);
    DeviceReport { index, entry }
}

/// Writes the record; returns its path and the number of events.
fn write_record(scratch: &Scratch, minutes: u64) -> (PathBuf, u64) {
    let laser = Path::new(env!("CARGO_MANIFEST_DIR")).join("../daemon/tests/data/laser");
    let text = config_text(&laser);
    let config_path = scratch.write("robot.toml", &text);
    let path = scratch.dir.join("field.mcap");
    let recorder =
        Recorder::create(&path, &RecordHeader::new(&config_path, text)).expect("create record");
    // The laser path's output for a wall 2-3 m ahead, solved once per pose.
    let rig = Rig::load(&laser.join("rig-640x360.toml")).expect("rig");
    let mut detector = Detector::new(&rig);
    let body = BodyPose::from_mount(&Mount::default());
    let planes: Vec<_> = (0..8u32)
        .map(|i| {
            let pose = PlanePose {
                distance_mm: 2000.0 + 125.0 * f64::from(i),
                theta_x_deg: 5.0,
                theta_y_deg: -3.0,
            };
            let image = render(&rig, &pose, &SceneSettings::default(), u64::from(i)).image;
            process(&mut detector, 0, &body, &image.as_frame(), 0)
        })
        .collect();

    let names = [
        ("gps", device_kind::GPS),
        ("sonar-bridge", device_kind::SONAR_BRIDGE),
        ("cam0", device_kind::CAMERA),
        ("cam1", device_kind::CAMERA),
    ];
    let mut events = 0u64;
    // What recording costs the core thread: one `Recorder::write` per event.
    let mut costs: Vec<Duration> = Vec::new();
    let mut write = |t: u64, e: CoreEvent| {
        let started = Instant::now();
        recorder.write(t, &e);
        costs.push(started.elapsed());
        events += 1;
    };
    let t0 = 1000 * S;
    write(
        t0,
        CoreEvent::Start {
            mono_ns: t0,
            devices: names
                .iter()
                .enumerate()
                .map(|(i, (n, k))| device(i, n, *k, device_state::ABSENT, 0))
                .collect(),
        },
    );
    let end = t0 + minutes * 60 * S;
    let gps = |t: u64, bytes: Vec<u8>| {
        CoreEvent::Gps(PortTraffic {
            device: 0,
            port: 0,
            input: PortInput::Read { mono_ns: t, bytes },
        })
    };
    let sonar = |input: PortInput| {
        CoreEvent::Sonar(PortTraffic {
            device: 1,
            port: 0,
            input,
        })
    };
    let mut epoch = 0u64;
    let mut cycle = 0u32;
    let mut frame = 0u64;
    let mut t = t0;
    // A 1 ms grid: every source fires on its own period.
    while t < end {
        t += MS;
        let ms = (t - t0) / MS;
        if ms.is_multiple_of(200) {
            epoch += 1;
            let secs = 12 * 3600 + epoch / 5;
            let hms = format!(
                "{:02}{:02}{:02}.{:02}",
                secs / 3600,
                secs / 60 % 60,
                secs % 60,
                epoch % 5 * 20
            );
            let lat = 4807.038 + (epoch as f64) * 1e-4;
            let mut sentences = vec![
                nmea(&format!(
                    "GPGGA,{hms},{lat:.4},N,01131.0000,E,1,09,0.9,545.4,M,46.9,M,,"
                )),
                nmea("GPGSA,A,3,04,05,09,12,24,25,29,31,02,,,,1.8,0.9,1.1"),
            ];
            if epoch.is_multiple_of(5) {
                for n in 1..=4 {
                    sentences.push(nmea(&format!(
                        "GPGSV,4,{n},14,0{n},45,120,41,1{n},30,200,38,2{n},60,300,44,3{n},10,050,30"
                    )));
                }
            }
            sentences.push(nmea(&format!(
                "GPRMC,{hms},A,{lat:.4},N,01131.0000,E,1.944,84.4,050326,003.1,W"
            )));
            for (i, s) in sentences.into_iter().enumerate() {
                // A sentence of ~70 bytes takes ~18 ms at 38400 baud.
                let at = t + i as u64 * 18 * MS;
                write(at, gps(at, s));
            }
        }
        if ms.is_multiple_of(200) {
            cycle += 1;
            write(
                t,
                sonar(PortInput::Wrote {
                    mono_ns: t,
                    bytes: vec![b'T'],
                }),
            );
            let mut at = t + MS;
            let head = nmea(&format!("SBC,{cycle}"));
            write(
                at,
                sonar(PortInput::Read {
                    mono_ns: at,
                    bytes: head,
                }),
            );
            for id in 0..4u32 {
                // An LV-MaxSonar ranges for 49 ms before it fires the next.
                at += 49 * MS;
                let pulse = 147 * (40 + (cycle + id * 7) % 60);
                let line = nmea(&format!("SB,{cycle},{id},{pulse}"));
                write(
                    at,
                    sonar(PortInput::Read {
                        mono_ns: at,
                        bytes: line,
                    }),
                );
            }
        }
        if (ms * 30) % 1000 < 30 {
            for camera in 0..2u32 {
                frame += 1;
                let mut plane = planes[(frame % planes.len() as u64) as usize].clone();
                plane.camera_id = camera;
                plane.frame_mono_ns = t;
                write(t, CoreEvent::Plane(Box::new(plane)));
            }
        }
        if ms.is_multiple_of(1000) {
            for (i, (n, k)) in names.iter().enumerate() {
                let report = device(i, n, *k, device_state::RECEIVING, t);
                write(t, CoreEvent::Device(Box::new(report)));
            }
        }
    }
    recorder.finish().expect("finish record");
    costs.sort();
    println!(
        "Recorder::write on the core thread: p50 {:.2} µs, p99 {:.2} µs, max {:.1} µs over {} events",
        percentile(&costs, 0.5).as_secs_f64() * 1e6,
        percentile(&costs, 0.99).as_secs_f64() * 1e6,
        costs.last().copied().unwrap_or_default().as_secs_f64() * 1e6,
        costs.len()
    );
    (path, events)
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

fn report(name: &str, mut times: Vec<Duration>, record_s: f64) {
    times.sort();
    let p50 = percentile(&times, 0.5);
    let p99 = percentile(&times, 0.99);
    println!(
        "{name:<44} p50 {:>8.1} ms  p99 {:>8.1} ms  = {:>6.0}x real time (p50), {:>6.0}x (p99)",
        p50.as_secs_f64() * 1e3,
        p99.as_secs_f64() * 1e3,
        record_s / p50.as_secs_f64(),
        record_s / p99.as_secs_f64(),
    );
}

fn release_umbrad() -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let dir = exe.parent()?.parent()?;
    let path = dir.join("umbrad");
    path.exists().then_some(path)
}

fn main() {
    let mut runs = 7usize;
    let mut minutes = 10u64;
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--bench" => {}
            "--runs" => runs = args.next().and_then(|v| v.parse().ok()).unwrap_or(runs),
            "--minutes" => minutes = args.next().and_then(|v| v.parse().ok()).unwrap_or(minutes),
            other => {
                eprintln!(
                    "replay_speed: unknown argument {other:?}; options: --runs N, --minutes M"
                );
                std::process::exit(2);
            }
        }
    }
    let scratch = Scratch::new("replay-speed");
    let started = Instant::now();
    let (path, events) = write_record(&scratch, minutes);
    let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    let record_s = (minutes * 60) as f64;
    println!(
        "record: {minutes} min of a robot (5 Hz GPS, 4 chained sonars at 5 Hz, 2 cameras at 30 fps): \
         {events} events, {:.1} MB, written in {:.1} s",
        size as f64 / 1e6,
        started.elapsed().as_secs_f64()
    );

    let mut in_process = Vec::new();
    let mut samples = 0;
    for _ in 0..runs {
        let t = Instant::now();
        let record = umbrad::record::read(&path).expect("read record");
        let config =
            umbrad::Config::parse_recorded(&record.header.config, &record.header.config_path)
                .expect("recorded config");
        let mut count = Count::default();
        replay_into(&record, &config, &mut count);
        in_process.push(t.elapsed());
        samples = count.0;
    }
    println!("{samples} samples per replay, {runs} runs each");
    report("in process: read + core, no output", in_process, record_s);

    let Some(umbrad) = release_umbrad() else {
        println!(
            "umbrad: no release build beside this benchmark (cargo build --release -p umbrad)"
        );
        return;
    };
    let iox = scratch.dir.join("iox");
    let time = |args: &[&str]| -> Vec<Duration> {
        (0..runs)
            .map(|_| {
                let t = Instant::now();
                let status = Command::new(&umbrad)
                    .args(args)
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .status()
                    .expect("run umbrad");
                assert!(status.success(), "umbrad {args:?}: {status}");
                t.elapsed()
            })
            .collect()
    };
    let record = path.to_string_lossy().into_owned();
    let root = iox.to_string_lossy().into_owned();
    let domain = scratch.other_domain("b");
    report(
        "umbrad replay --max (on a bus)",
        time(&[
            "replay", &record, "--max", "--domain", &domain, "--root", &root,
        ]),
        record_s,
    );
    report(
        "umbrad replay --dump > /dev/null (JSON)",
        time(&["replay", &record, "--dump"]),
        record_s,
    );
    println!(
        "goal: >= 200x real time. note: a shared, noisy 2-CPU virtual machine; whole \
         processes, start-up included"
    );
}
