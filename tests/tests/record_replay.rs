//! Record and replay end to end: the real `umbrad --record` on a GPS (the demo capture,
//! replayed by the daemon itself), a free-running sonar on a pty and a files camera, watched
//! by a real `umbractl watch --format json` in another process; then `umbrad replay`. Every
//! sample the live subscriber saw must come out of the replay of the record with the same
//! seq, values and mono_ns; two replays of one record must be byte-identical; a record cut
//! short replays up to its last whole event; another record schema is refused with 65.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use umbra_tests::{binary, json, start_ctl, start_daemon_with, Proc, Pty, Scratch};

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

/// GPS from the demo capture at 4× speed, one LV-MaxSonar on `sonar`, a files camera, and an
/// observing camera that sees the first camera's spots.
fn config_toml(scratch: &Scratch, sonar: &Path) -> String {
    let laser = repo("daemon/tests/data/laser");
    format!(
        "{bus}
[gps]
replay = \"{gps}\"
replay_speed = 4.0

[sonar]
sequencing = \"free_running\"
cycle_ms = 100

[sonar.footprint]
length_m = 0.6
width_m = 0.4

[[sonar.sensors]]
id = 0
name = \"front\"
model = \"lv_maxsonar_ez\"
port = \"{sonar}\"
mount = {{ x_m = 0.3, y_m = 0.0, yaw_deg = 0.0, beam_width_deg = 30.0 }}

[[camera]]
id = 0
name = \"cam\"
rig = \"{rig}\"
source = \"files\"
files = [\"{a}\", \"{b}\", \"{c}\"]
fps = 20.0

[[camera]]
id = 1
name = \"observer\"
rig = \"{observer_rig}\"
source = \"files\"
files = [\"{observer}\"]
fps = 10.0
observes = 0
mount = {{ y_m = -0.35, yaw_deg = 10.0 }}
",
        bus = scratch.bus_toml(),
        gps = repo("config/replay/ublox-neo-m9n-nmea.log").display(),
        sonar = sonar.display(),
        rig = laser.join("rig-640x360.toml").display(),
        a = laser.join("plane-2m.png").display(),
        b = laser.join("plane-4m.pgm").display(),
        c = laser.join("grazing-rgb.png").display(),
        observer_rig = laser.join("observer-640x360.toml").display(),
        observer = laser.join("view-observer.png").display(),
    )
}

/// `umbrad ARGS...` to completion, killed (and the test failed) after 60 s: (exit code,
/// stdout, stderr).
fn umbrad(args: &[&str]) -> (Option<i32>, String, String) {
    use std::io::Read;
    let mut child = Command::new(binary("umbrad"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run umbrad");
    let drain = |mut pipe: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut text = Vec::new();
            let _ = pipe.read_to_end(&mut text);
            String::from_utf8_lossy(&text).into_owned()
        })
    };
    let out = drain(Box::new(child.stdout.take().expect("stdout")));
    let err = drain(Box::new(child.stderr.take().expect("stderr")));
    let until = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait umbrad") {
            break status;
        }
        if Instant::now() > until {
            let _ = child.kill();
            let _ = child.wait();
            panic!("umbrad {args:?} did not finish within 60 s");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    (
        status.code(),
        out.join().expect("stdout reader"),
        err.join().expect("stderr reader"),
    )
}

/// `umbrad replay PATH --dump`: exit code 0 and the JSON lines.
fn dump(record: &Path) -> (String, String) {
    let (code, out, err) = umbrad(&["replay", &record.to_string_lossy(), "--dump"]);
    assert_eq!(code, Some(0), "replay --dump failed: {err}");
    (out, err)
}

/// What a live run must show of each topic, at least: the frames and planes come at the
/// pace the machine can process them, so a loaded machine takes longer to show them.
const AT_LEAST: [(&str, usize); 5] = [
    ("gps", 5),
    ("obstacles", 20),
    ("laser", 40),
    ("view", 15),
    ("devices", 2),
];

/// Every line `watch` printed in at least `at_least`, and on until each topic of
/// [`AT_LEAST`] has its count or `at_most` has passed.
fn collect(watch: &mut Proc, at_least: Duration, at_most: Duration) -> Vec<String> {
    let start = Instant::now();
    let mut lines = Vec::new();
    let mut counts = std::collections::HashMap::<String, usize>::new();
    let enough = |counts: &std::collections::HashMap<String, usize>| {
        AT_LEAST
            .iter()
            .all(|(topic, n)| counts.get(*topic).copied().unwrap_or(0) >= *n)
    };
    while let Some(left) = (start + at_most).checked_duration_since(Instant::now()) {
        if start.elapsed() >= at_least && enough(&counts) {
            break;
        }
        if let Some(line) = watch.next_line(left.min(Duration::from_millis(200))) {
            *counts.entry(topic_and_seq(&line).0).or_default() += 1;
            lines.push(line);
        }
    }
    lines
}

/// Runs the daemon with `--record` for a few seconds under a live subscriber; returns the
/// record's path and what the subscriber saw.
fn record_a_run(scratch: &Scratch) -> (PathBuf, Vec<String>) {
    let mut sonar = Pty::open();
    let config = scratch.write("umbrad.toml", &config_toml(scratch, &sonar.path));
    let record = scratch.dir.join("run.mcap");
    let mut daemon = start_daemon_with(&config, &["--record", &record.to_string_lossy()]);
    let mut watch = start_ctl(&config, &["watch", "--format", "json"]);
    // The sensor ranges 12 in, then 40 in, ten times a second.
    let feeder = std::thread::spawn(move || {
        for i in 0..40 {
            let inches = if i < 20 { 12 } else { 40 };
            sonar.send(format!("R{inches:03}\r").as_bytes());
            std::thread::sleep(Duration::from_millis(100));
        }
        sonar
    });
    let seen = collect(&mut watch, Duration::from_secs(5), Duration::from_secs(40));
    let _sonar = feeder.join().expect("sonar feeder");
    daemon.signal(libc::SIGTERM);
    assert_eq!(
        daemon.wait_exit(Duration::from_secs(5)),
        Some(0),
        "umbrad exit"
    );
    (record, seen)
}

fn topic_and_seq(line: &str) -> (String, u64) {
    let v = json(line);
    (
        v["topic"].as_str().unwrap_or_default().to_string(),
        v["seq"].as_u64().unwrap_or(0),
    )
}

#[test]
fn a_live_run_replays_to_the_samples_it_published_and_replays_repeat_bit_for_bit() {
    let scratch = Scratch::new("record-replay");
    let (record, seen) = record_a_run(&scratch);
    let (first, err) = dump(&record);
    assert!(!err.contains("warning"), "a clean record warns: {err}");
    let (second, _) = dump(&record);
    assert_eq!(first, second, "two replays of one record differ");

    let replayed: std::collections::HashMap<(String, u64), &str> =
        first.lines().map(|l| (topic_and_seq(l), l)).collect();
    let mut matched = std::collections::BTreeMap::<String, usize>::new();
    for line in &seen {
        let key = topic_and_seq(line);
        let Some(replay) = replayed.get(&key) else {
            panic!("live sample {key:?} is not in the replay:\n{line}");
        };
        // Same fields, same values, same seq and mono_ns: the same JSON text.
        assert_eq!(json(line), json(replay), "{key:?}");
        *matched.entry(key.0).or_default() += 1;
    }
    for (topic, at_least) in AT_LEAST {
        let n = matched.get(topic).copied().unwrap_or(0);
        assert!(
            n >= at_least,
            "{topic}: {n} live samples matched: {matched:?}"
        );
    }
    // The replay carries the whole run: sonar ranges of both phases, fixes, planes.
    let ranges: Vec<f64> = first
        .lines()
        .map(json)
        .filter(|v| v["topic"] == "obstacles")
        .filter_map(|v| v["sensors"][0]["range_m"].as_f64())
        .collect();
    assert!(
        ranges.iter().any(|r| (r - 0.3048).abs() < 1e-9),
        "{ranges:?}"
    );
    assert!(
        ranges.iter().any(|r| (r - 1.016).abs() < 1e-9),
        "{ranges:?}"
    );
    assert!(first
        .lines()
        .map(json)
        .any(|v| v["topic"] == "gps" && v["lat"].is_number()));
}

#[test]
fn a_record_cut_short_replays_to_its_last_whole_event_with_a_warning() {
    let scratch = Scratch::new("record-cut");
    let (record, _) = record_a_run(&scratch);
    let (full, _) = dump(&record);
    let bytes = std::fs::read(&record).expect("read record");
    let cut = scratch.dir.join("cut.mcap");
    // Cut in the middle of the data: as a power cut would leave it.
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3 + 7]).expect("write cut record");
    let (partial, err) = dump(&cut);
    assert!(
        err.contains("warning") && err.contains("cut short"),
        "{err}"
    );
    let partial: Vec<&str> = partial.lines().collect();
    let full: Vec<&str> = full.lines().collect();
    assert!(
        partial.len() > 10 && partial.len() < full.len(),
        "{} of {}",
        partial.len(),
        full.len()
    );
    assert_eq!(
        partial[..],
        full[..partial.len()],
        "a cut record replays a prefix"
    );
}

#[test]
fn a_record_of_another_schema_or_no_record_is_refused_with_65() {
    let scratch = Scratch::new("record-schema");
    let path = scratch.dir.join("future.mcap");
    let mut header =
        umbrad::record::RecordHeader::new(Path::new("/etc/umbra/umbrad.toml"), String::new());
    header.record_schema = umbrad::record::RECORD_SCHEMA + 1;
    let recorder = umbrad::record::Recorder::create(&path, &header).expect("create record");
    recorder.finish().expect("finish record");
    let (code, out, err) = umbrad(&["replay", &path.to_string_lossy(), "--dump"]);
    assert_eq!(code, Some(65), "{err}");
    assert!(out.is_empty(), "{out}");
    assert!(
        err.contains("future.mcap")
            && err.contains(&format!("schema {}", umbrad::record::RECORD_SCHEMA + 1)),
        "{err}"
    );

    let text = scratch.write("not-a-record.mcap", "$GPGGA,hello\r\n");
    let (code, _, err) = umbrad(&["replay", &text.to_string_lossy(), "--dump"]);
    assert_eq!(code, Some(65), "{err}");
    assert!(err.contains("not an MCAP file"), "{err}");

    let (code, _, err) = umbrad(&["replay", "/nonexistent/umbra.mcap", "--dump"]);
    assert_eq!(code, Some(66), "{err}");
    assert!(err.contains("/nonexistent/umbra.mcap"), "{err}");

    // A directory, or a FIFO (which would block an open for ever), is not read at all.
    let (code, _, err) = umbrad(&["replay", &scratch.dir.to_string_lossy(), "--dump"]);
    assert_eq!(code, Some(66), "{err}");
    assert!(err.contains("a directory, not a record"), "{err}");
    let fifo = scratch.dir.join("fifo.mcap");
    let c_path = std::ffi::CString::new(fifo.to_string_lossy().as_bytes()).unwrap();
    // SAFETY: mkfifo reads the NUL-terminated path we own.
    assert_eq!(unsafe { libc::mkfifo(c_path.as_ptr(), 0o600) }, 0);
    let (code, _, err) = umbrad(&["replay", &fifo.to_string_lossy(), "--dump"]);
    assert_eq!(code, Some(66), "{err}");
    assert!(
        err.contains("not a regular file") && err.contains("fifo.mcap"),
        "{err}"
    );

    let (code, _, err) = umbrad(&["replay", &path.to_string_lossy(), "--speed", "0"]);
    assert_eq!(code, Some(64), "{err}");
    assert!(err.contains("--speed"), "{err}");
}

#[test]
fn a_replay_on_the_bus_is_watched_like_a_live_daemon() {
    let scratch = Scratch::new("replay-bus");
    let (record, _) = record_a_run(&scratch);
    let (dumped, _) = dump(&record);
    let replay_domain = scratch.other_domain("r");
    let config = scratch.write(
        "replay-bus.toml",
        &format!(
            "[bus]\ndomain = \"{replay_domain}\"\nroot = \"{}\"\n",
            scratch.dir.join("iox").display()
        ),
    );
    let mut watch = start_ctl(&config, &["watch", "gps", "--format", "json"]);
    let mut replay = Proc::spawn(
        &binary("umbrad"),
        &[
            "replay",
            &record.to_string_lossy(),
            "--speed",
            "2",
            "--domain",
            &replay_domain,
            "--root",
            &scratch.dir.join("iox").to_string_lossy(),
        ],
        false,
    );
    let gps: std::collections::HashMap<u64, serde_json::Value> = dumped
        .lines()
        .map(json)
        .filter(|v| v["topic"] == "gps")
        .map(|v| (v["seq"].as_u64().unwrap_or(0), v))
        .collect();
    let mut matched = 0;
    let until = Instant::now() + Duration::from_secs(10);
    while matched < 3 && Instant::now() < until {
        let Some(line) = watch.next_line(Duration::from_millis(500)) else {
            continue;
        };
        let v = json(&line);
        let seq = v["seq"].as_u64().unwrap_or(0);
        assert_eq!(
            Some(&v),
            gps.get(&seq),
            "bus sample {seq} differs from the dump"
        );
        matched += 1;
    }
    assert!(
        matched >= 3,
        "only {matched} gps samples from the replay on the bus"
    );
    assert_eq!(
        replay.wait_exit(Duration::from_secs(20)),
        Some(0),
        "replay exit"
    );

    // Into the domain of a running daemon: refused, so that no client sees both.
    let live = scratch.write(
        "live.toml",
        &format!("{}[gps]\ndevice = \"/dev/null\"\n", scratch.bus_toml()),
    );
    let _daemon = start_daemon_with(&live, &[]);
    let (code, _, err) = umbrad(&["replay", &record.to_string_lossy(), "--max"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("another umbrad") && err.contains(&scratch.domain),
        "{err}"
    );
}

#[test]
fn a_record_that_cannot_be_written_is_refused_at_the_start_with_73() {
    let scratch = Scratch::new("record-refused");
    let config = scratch.write(
        "umbrad.toml",
        &format!("{}[gps]\ndevice = \"/dev/null\"\n", scratch.bus_toml()),
    );
    for (path, why) in [
        ("/nonexistent/dir/run.mcap", "No such file or directory"),
        ("/dev/full", "No space left on device"),
    ] {
        let (code, _, err) = umbrad(&["--config", &config.to_string_lossy(), "--record", path]);
        assert_eq!(code, Some(73), "{path}: {err}");
        assert!(err.contains(path) && err.contains(why), "{path}: {err}");
    }
    // A device given as PATH is written to, never moved aside like an old record.
    use std::os::unix::fs::FileTypeExt;
    let full = std::fs::metadata("/dev/full").expect("/dev/full");
    assert!(full.file_type().is_char_device(), "/dev/full was replaced");
}

#[test]
fn recorded_frames_come_back_as_images_that_laser_solve_reads() {
    let scratch = Scratch::new("record-frames");
    let laser = repo("daemon/tests/data/laser");
    let config = scratch.write(
        "umbrad.toml",
        &format!(
            "{}\n[[camera]]\nid = 3\nname = \"cam\"\nrig = \"{}\"\nsource = \"files\"\n\
             files = [\"{}\", \"{}\"]\nfps = 20.0\n",
            scratch.bus_toml(),
            laser.join("rig-640x360.toml").display(),
            laser.join("plane-2m.png").display(),
            laser.join("grazing-rgb.png").display(),
        ),
    );
    let record = scratch.dir.join("frames.mcap");
    let mut daemon = start_daemon_with(
        &config,
        &["--record", &record.to_string_lossy(), "--record-frames"],
    );
    std::thread::sleep(Duration::from_millis(1500));
    daemon.signal(libc::SIGTERM);
    assert_eq!(daemon.wait_exit(Duration::from_secs(5)), Some(0));

    let out_dir = scratch.dir.join("frames");
    let (code, out, err) = umbrad(&[
        "replay",
        &record.to_string_lossy(),
        "--frames",
        &out_dir.to_string_lossy(),
    ]);
    assert_eq!(code, Some(0), "{err}");
    let mut images: Vec<PathBuf> = std::fs::read_dir(&out_dir)
        .expect("frames dir")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "pgm" || e == "png"))
        .collect();
    images.sort();
    assert!(images.len() >= 10, "{} frames: {out}", images.len());
    assert!(
        out.contains(&format!("camera 3: {} frames", images.len())),
        "{out}"
    );
    // Each frame's time is its `laser` sample's frame_mono_ns.
    let (dumped, _) = dump(&record);
    let planes: std::collections::HashMap<u64, serde_json::Value> = dumped
        .lines()
        .map(json)
        .filter(|v| v["topic"] == "laser")
        .map(|v| (v["frame_mono_ns"].as_u64().unwrap_or(0), v))
        .collect();
    let rig = out_dir.join("cam3.rig.toml");
    let mut args = vec![
        "laser-solve".to_string(),
        "--rig".to_string(),
        rig.display().to_string(),
    ];
    args.extend(images.iter().map(|p| p.display().to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, solved, err) = umbrad(&args);
    assert_eq!(code, Some(0), "{err}");
    let mut checked = 0;
    for (image, line) in images.iter().zip(solved.lines()) {
        let mono: u64 = image
            .file_stem()
            .and_then(|s| s.to_str())
            .and_then(|s| s.rsplit('-').next())
            .and_then(|s| s.parse().ok())
            .expect("cam<ID>-<N>-<mono_ns>");
        let Some(live) = planes.get(&mono) else {
            continue;
        };
        let offline = json(line);
        assert_eq!(offline["ok"], live["ok"], "{}: {line}", image.display());
        if live["ok"] == true {
            let (a, b) = (
                offline["distance_mm"].as_f64(),
                live["distance_mm"].as_f64(),
            );
            assert!(
                (a.unwrap() - b.unwrap()).abs() < 0.5,
                "{}: {a:?} vs {b:?}",
                image.display()
            );
        } else {
            assert_eq!(offline["reason"], live["refusal"], "{}", image.display());
        }
        checked += 1;
    }
    assert!(
        checked >= 10,
        "only {checked} frames matched a laser sample"
    );
}

#[test]
fn a_restarted_daemon_keeps_the_previous_record_and_a_directory_gets_a_new_file() {
    let scratch = Scratch::new("record-keep");
    let config = scratch.write(
        "umbrad.toml",
        &format!(
            "{}[gps]\nreplay = \"{}\"\n",
            scratch.bus_toml(),
            repo("config/replay/ublox-neo-m9n-nmea.log").display()
        ),
    );
    let record = scratch.dir.join("run.mcap");
    let runs = scratch.dir.join("runs");
    std::fs::create_dir_all(&runs).expect("runs dir");
    for target in [&record, &record, &runs] {
        let mut daemon = start_daemon_with(&config, &["--record", &target.to_string_lossy()]);
        daemon.signal(libc::SIGTERM);
        assert_eq!(daemon.wait_exit(Duration::from_secs(5)), Some(0));
    }
    // The first run's record was renamed, not overwritten; both replay.
    for path in [scratch.dir.join("run.mcap.1"), record.clone()] {
        let (dumped, _) = dump(&path);
        assert!(
            dumped.lines().any(|l| l.contains("\"topic\":\"devices\"")),
            "{}",
            path.display()
        );
    }
    let in_dir: Vec<_> = std::fs::read_dir(&runs)
        .expect("runs")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(in_dir.len(), 1, "{in_dir:?}");
    assert!(
        in_dir[0].starts_with("umbra-20") && in_dir[0].ends_with(".mcap"),
        "{in_dir:?}"
    );
}
