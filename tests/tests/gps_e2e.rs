//! GPS end to end: the real `umbrad` reading a pty behind a symlinked device path, and a real
//! subscriber in another process (`umbractl watch --format json`).

use std::path::{Path, PathBuf};
use std::thread::sleep;
use std::time::Duration;

use umbra_tests::{json, run_ctl, start_ctl, start_daemon, Proc, Pty, Receiver, Scratch};

const WAIT: Duration = Duration::from_secs(15);

/// A config for a receiver behind `link`, with a short settle time and staleness timeout so
/// that the tests run in seconds.
fn config_with_stale_timeout(scratch: &Scratch, link: &Path, stale_timeout_s: f64) -> PathBuf {
    scratch.write(
        "umbrad.toml",
        &format!(
            "{}\n[gps]\ndevice = \"{}\"\nreconnect_min_s = 0.05\nreconnect_max_s = 0.2\n\n\
             [gps.gate]\nsettle_s = 0.3\nstale_timeout_s = {stale_timeout_s:?}\n",
            scratch.bus_toml(),
            link.display()
        ),
    )
}

/// A receiver on a fresh pty behind `<scratch>/gps` (the stable by-id style link the daemon is
/// configured with): the scratch dir, the pty, the link and the config file.
fn linked_receiver(test: &str, stale_timeout_s: f64) -> (Scratch, Pty, PathBuf, PathBuf) {
    let scratch = Scratch::new(test);
    let pty = Pty::open();
    let link = scratch.dir.join("gps");
    link_to(&link, &pty);
    let cfg = config_with_stale_timeout(&scratch, &link, stale_timeout_s);
    (scratch, pty, link, cfg)
}

fn link_to(link: &Path, pty: &Pty) {
    let _ = std::fs::remove_file(link);
    std::os::unix::fs::symlink(&pty.path, link).expect("symlink to the pty");
}

/// Sends epochs `range` 40 ms apart.
fn send_epochs(pty: &mut Pty, rx: &Receiver, range: std::ops::RangeInclusive<u32>) {
    for n in range {
        pty.send(rx.epoch(n).as_bytes());
        sleep(Duration::from_millis(40));
    }
}

/// Starts `umbractl watch ARGS` and waits until it shows its first gps sample (the topic's
/// current state, from its history), so that epochs sent afterwards are all seen.
fn start_watch(cfg: &Path, args: &[&str]) -> Proc {
    let mut watch = start_ctl(cfg, args);
    watch.wait_for(WAIT, "the watch's first gps sample", |l| {
        json(l)["topic"] == "gps"
    });
    watch
}

/// Waits for a gps sample of epoch `n` (by latitude) on a JSON watch.
fn wait_fix(watch: &mut Proc, n: u32) -> serde_json::Value {
    let lat = Receiver::lat_deg(n);
    let line = watch.wait_for(WAIT, &format!("the fix of epoch {n}"), |l| {
        let v = json(l);
        v["topic"] == "gps" && v["lat"].as_f64().is_some_and(|x| (x - lat).abs() < 1e-9)
    });
    json(&line)
}

fn wait_device_state(watch: &mut Proc, state: &str) -> serde_json::Value {
    let line = watch.wait_for(WAIT, &format!("device state {state}"), |l| {
        let v = json(l);
        v["topic"] == "devices" && v["devices"][0]["state"] == state
    });
    json(&line)
}

#[test]
fn fixes_reach_a_subscriber_process_with_their_values_and_gate() {
    let (_scratch, mut pty, _link, cfg) = linked_receiver("fixes", 0.8);
    let _daemon = start_daemon(&cfg);
    let mut watch = start_ctl(&cfg, &["watch", "gps", "--format", "json"]);

    // The current state arrives at once through the topic's history: nothing heard yet.
    let first = json(&watch.wait_for(WAIT, "the history sample", |l| json(l)["topic"] == "gps"));
    assert_eq!(first["mode"], 0);
    assert_eq!(first["usable"], false);
    assert_eq!(first["unusable_reason"], "no_data");
    assert_eq!(first["lat"], serde_json::Value::Null);

    let rx = Receiver::default();
    send_epochs(&mut pty, &rx, 1..=20);
    let fix = wait_fix(&mut watch, 2);
    let keys: Vec<&str> = fix
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    assert_eq!(
        keys,
        [
            "topic",
            "seq",
            "mono_ns",
            "time",
            "mode",
            "quality",
            "lat",
            "lon",
            "alt_msl_m",
            "alt_hae_m",
            "speed_mps",
            "track_deg",
            "sats_used",
            "sats_visible",
            "hdop",
            "vdop",
            "pdop",
            "epe_h_m",
            "heading_true_deg",
            "usable",
            "unusable_reason"
        ]
    );
    assert_eq!(fix["time"], "2026-03-05T12:00:02.000Z");
    assert_eq!(fix["mode"], 3);
    assert_eq!(fix["quality"], 1);
    assert!((fix["lon"].as_f64().unwrap() - Receiver::LON_DEG).abs() < 1e-9);
    assert_eq!(fix["alt_msl_m"], 545.4);
    assert!((fix["alt_hae_m"].as_f64().unwrap() - 592.3).abs() < 1e-9);
    assert!((fix["speed_mps"].as_f64().unwrap() - 1.944 * 1852.0 / 3600.0).abs() < 1e-9);
    assert_eq!(fix["track_deg"], 84.4);
    assert_eq!(fix["sats_used"], 9);
    assert_eq!(fix["hdop"], 0.9);
    assert_eq!(fix["pdop"], 1.8);
    assert_eq!(fix["vdop"], 1.1);
    assert_eq!(fix["epe_h_m"], serde_json::Value::Null);
    assert_eq!(fix["heading_true_deg"], serde_json::Value::Null);
    // Not usable until the checks have passed for settle_s.
    assert_eq!(fix["usable"], false);
    assert_eq!(fix["unusable_reason"], "settling");

    // 40 ms apart, epoch 20 is 0.7 s after epoch 2: past the 0.3 s settle time.
    let last = wait_fix(&mut watch, 20);
    assert_eq!(last["usable"], true, "{last}");
    assert_eq!(last["unusable_reason"], serde_json::Value::Null);
    assert!(last["seq"].as_u64() > fix["seq"].as_u64());
    assert!(last["mono_ns"].as_u64() > fix["mono_ns"].as_u64());

    // The first failing check makes it unusable at once.
    let bad = Receiver {
        hdop: 4.0,
        ..Receiver::default()
    };
    send_epochs(&mut pty, &bad, 21..=22);
    let fix = wait_fix(&mut watch, 21);
    assert_eq!(fix["usable"], false);
    assert_eq!(fix["unusable_reason"], "hdop_high");
}

#[test]
fn a_silent_receiver_turns_stale_and_says_how_old_its_fix_is() {
    let (_scratch, mut pty, _link, cfg) = linked_receiver("stale", 0.8);
    let _daemon = start_daemon(&cfg);
    let mut watch = start_watch(&cfg, &["watch", "--format", "json"]);
    send_epochs(&mut pty, &Receiver::default(), 1..=5);
    let fix = wait_fix(&mut watch, 5);
    let stale = json(&watch.wait_for(WAIT, "a stale fix", |l| {
        json(l)["unusable_reason"] == "stale"
    }));
    assert_eq!(stale["usable"], false);
    // The stale sample keeps the last known values, and its mono_ns is the staleness
    // deadline: at least stale_timeout_s after the last epoch.
    assert_eq!(stale["lat"], fix["lat"]);
    let age = stale["mono_ns"].as_u64().unwrap() - fix["mono_ns"].as_u64().unwrap();
    assert!(age >= 800_000_000, "stale after {age} ns");
    let dev = wait_device_state(&mut watch, "stale");
    assert_eq!(dev["devices"][0]["name"], "gps");
    // Epochs again: fresh fixes, device receiving.
    watch.mark();
    send_epochs(&mut pty, &Receiver::default(), 6..=8);
    wait_device_state(&mut watch, "receiving");
    let fix = wait_fix(&mut watch, 8);
    assert_ne!(fix["unusable_reason"], "stale");
}

#[test]
fn unplug_and_replug_through_a_symlinked_path() {
    let (_scratch, mut pty, link, cfg) = linked_receiver("replug", 0.8);
    let _daemon = start_daemon(&cfg);
    let mut watch = start_watch(&cfg, &["watch", "--format", "json"]);
    send_epochs(&mut pty, &Receiver::default(), 1..=3);
    let dev = wait_device_state(&mut watch, "receiving");
    assert_eq!(dev["devices"][0]["path"], link.to_str().unwrap());
    assert_eq!(dev["devices"][0]["kind"], "gps");
    assert!(dev["devices"][0]["bytes"].as_u64() > Some(0), "{dev}");
    // A pty has no low-latency setting and no USB bridge's timer: said so, and opened anyway.
    assert_eq!(dev["devices"][0]["low_latency"], "unsupported", "{dev}");
    assert_eq!(
        dev["devices"][0]["latency_timer_ms"],
        serde_json::Value::Null,
        "{dev}"
    );
    wait_fix(&mut watch, 2);

    // Unplug: the tty goes away and the by-id style link with it.
    watch.mark();
    drop(pty);
    std::fs::remove_file(&link).unwrap();
    let dev = wait_device_state(&mut watch, "absent");
    let error = dev["devices"][0]["last_error"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(!error.is_empty(), "an unplug names its error: {dev}");
    watch.wait_for(WAIT, "a stale fix", |l| {
        json(l)["unusable_reason"] == "stale"
    });

    // Replug: a new tty behind the same link.
    watch.mark();
    let mut pty = Pty::open();
    link_to(&link, &pty);
    let dev = wait_device_state(&mut watch, "open");
    assert_eq!(dev["devices"][0]["reconnects"], 1);
    send_epochs(&mut pty, &Receiver::default(), 10..=13);
    let fix = wait_fix(&mut watch, 12);
    assert_eq!(fix["mode"], 3);
}

#[test]
fn a_link_repointed_to_another_tty_is_followed() {
    let (_scratch, mut first, link, cfg) = linked_receiver("repoint", 0.8);
    let _daemon = start_daemon(&cfg);
    let mut watch = start_watch(&cfg, &["watch", "--format", "json"]);
    send_epochs(&mut first, &Receiver::default(), 1..=3);
    wait_fix(&mut watch, 2);
    // The old tty stays open (no read error), but the link now names a new one.
    watch.mark();
    let mut second = Pty::open();
    link_to(&link, &second);
    let dev = watch.wait_for(WAIT, "a reconnect", |l| {
        let v = json(l);
        v["topic"] == "devices" && v["devices"][0]["reconnects"] == 1
    });
    assert!(json(&dev)["devices"][0]["last_error"]
        .as_str()
        .is_some_and(|e| e.contains("another device")));
    send_epochs(&mut second, &Receiver::default(), 5..=7);
    wait_fix(&mut watch, 6);
}

#[test]
fn a_subscriber_keeps_receiving_across_a_daemon_restart() {
    let (_scratch, mut pty, _link, cfg) = linked_receiver("restart", 0.8);
    let mut daemon = start_daemon(&cfg);
    let mut watch = start_watch(&cfg, &["watch", "gps", "--format", "json"]);
    send_epochs(&mut pty, &Receiver::default(), 1..=3);
    let before = wait_fix(&mut watch, 3);

    watch.mark();
    daemon.signal(libc::SIGTERM);
    assert_eq!(
        daemon.wait_exit(Duration::from_secs(5)),
        Some(0),
        "SIGTERM exits 0"
    );
    drop(daemon);
    let _daemon = start_daemon(&cfg);
    // The running subscriber is handed the new daemon's first sample (its sequence numbers
    // start again at 1), then its fixes.
    let first = json(&watch.wait_for(WAIT, "the new daemon's first sample", |l| {
        json(l)["seq"] == 1
    }));
    assert_eq!(first["unusable_reason"], "no_data");
    send_epochs(&mut pty, &Receiver::default(), 4..=7);
    let after = wait_fix(&mut watch, 6);
    assert!(after["mono_ns"].as_u64() > before["mono_ns"].as_u64());
}

#[test]
fn sigterm_exits_zero_and_leaves_no_node_behind() {
    let (scratch, _pty, _link, cfg) = linked_receiver("sigterm", 0.8);
    let nodes = scratch.dir.join("iox").join("nodes");
    let mut daemon = start_daemon(&cfg);
    // Its publishing node, the receiver thread's (which publishes `gps`), and the two that
    // follow the odometry and imu topics for fusion.
    assert_eq!(
        count_entries(&nodes),
        4,
        "the daemon's nodes exist while it runs"
    );
    daemon.signal(libc::SIGTERM);
    assert_eq!(daemon.wait_exit(Duration::from_secs(5)), Some(0));
    assert_eq!(
        count_entries(&nodes),
        0,
        "no node left in {}",
        nodes.display()
    );

    let mut daemon = start_daemon(&cfg);
    daemon.signal(libc::SIGINT);
    assert_eq!(
        daemon.wait_exit(Duration::from_secs(5)),
        Some(0),
        "SIGINT exits 0"
    );
    assert_eq!(count_entries(&nodes), 0);
}

/// iceoryx2 nodes: one directory each under `<root>/nodes`.
fn count_entries(dir: &Path) -> usize {
    std::fs::read_dir(dir).map_or(0, |d| {
        d.filter_map(Result::ok)
            .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
            .count()
    })
}

#[test]
fn status_without_a_daemon_exits_2() {
    let scratch = Scratch::new("nodaemon");
    let cfg = scratch.write("umbrad.toml", &scratch.bus_toml());
    let (code, stdout, stderr) = run_ctl(&cfg, &["status"]);
    assert_eq!(code, Some(2), "stdout: {stdout} stderr: {stderr}");
    assert!(stderr.contains("no umbrad running"), "{stderr}");
    assert!(stderr.contains(&scratch.domain), "{stderr}");
}

#[test]
fn status_shows_every_topic_at_once() {
    // Long enough that the receiver is not yet stale when status runs.
    let (_scratch, mut pty, _link, cfg) = linked_receiver("status", 30.0);
    let _daemon = start_daemon(&cfg);
    let mut watch = start_watch(&cfg, &["watch", "--format", "json"]);
    send_epochs(&mut pty, &Receiver::default(), 1..=4);
    wait_fix(&mut watch, 3);
    // Counters are republished once a second: wait until they cover the epochs sent.
    watch.wait_for(WAIT, "device counters", |l| {
        json(l)["devices"][0]["sentences_good"].as_u64() >= Some(12)
    });
    let (code, stdout, stderr) = run_ctl(&cfg, &["status", "--format", "json"]);
    assert_eq!(code, Some(0), "{stderr}");
    let lines: Vec<serde_json::Value> = stdout.lines().map(json).collect();
    let topics: Vec<&str> = lines.iter().filter_map(|v| v["topic"].as_str()).collect();
    assert_eq!(topics, ["gps", "position", "devices"], "{stdout}");
    assert!((lines[0]["lat"].as_f64().unwrap() - Receiver::lat_deg(4)).abs() < 1e-9);
    // The gate is still settling: the fused position says it knows nothing yet.
    assert_eq!(lines[0]["unusable_reason"], "settling");
    assert_eq!(
        (&lines[1]["source"], &lines[1]["usable"]),
        (&"none".into(), &false.into())
    );
    assert!(lines[1]["lat"].is_null());
    assert_eq!(lines[2]["devices"][0]["state"], "receiving");
    assert_eq!(lines[2]["devices"][0]["sentences_good"], 12);

    let (code, human, _) = run_ctl(&cfg, &["status"]);
    assert_eq!(code, Some(0));
    assert!(human.contains("3D"), "{human}");
    assert!(human.contains("receiving"), "{human}");
    assert!(human.contains("position"), "{human}");
}

#[test]
fn bad_config_files_name_their_place_and_exit_78() {
    let scratch = Scratch::new("badcfg");
    let cases = [
        // (file contents, expected "LINE:COL: " prefix, expected words)
        ("[gps]\nbaud = 9600\n", "1:1:", "missing key `device`"),
        (
            "[gps]\ndevice = \"/dev/x\"\nbaud = \"fast\"\n",
            "3:8:",
            "invalid type",
        ),
        (
            "[gps]\ndevice = \"/dev/x\"\nbuad = 4800\n",
            "3:1:",
            "unknown field `buad`",
        ),
        ("[bus]\ndomain = 7\n", "2:10:", "invalid type"),
        (
            "[gps]\ndevice = \"/dev/x\"\n[gps.gate]\nmax_hdop = -1.0\n",
            "4:12:",
            "gps.gate.max_hdop",
        ),
        ("[gps\ndevice = 1\n", "1:5:", "unclosed table"),
        ("[wheels]\ncount = 4\n", "1:2:", "unknown field `wheels`"),
    ];
    for (i, (contents, place, words)) in cases.iter().enumerate() {
        let path = scratch.write(&format!("bad{i}.toml"), contents);
        let out = std::process::Command::new(umbra_tests::binary("umbrad"))
            .arg("--config")
            .arg(&path)
            .arg("--check")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(78), "case {i}: {stderr}");
        let prefix = format!("{}:{place}", path.display());
        assert!(
            stderr.starts_with(&prefix),
            "case {i}: want {prefix}, got {stderr}"
        );
        assert!(
            stderr.contains(words),
            "case {i}: want {words:?} in {stderr}"
        );
    }
    let missing = scratch.dir.join("nonexistent.toml");
    let out = std::process::Command::new(umbra_tests::binary("umbrad"))
        .arg("--config")
        .arg(&missing)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(78));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read"));

    let good = scratch.write("good.toml", "[gps]\ndevice = \"/dev/ttyUSB0\"\n");
    let out = std::process::Command::new(umbra_tests::binary("umbrad"))
        .args(["--check", "--config"])
        .arg(&good)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
