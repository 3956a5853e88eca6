//! The running service under abuse: SIGTERM during a flood of input, SIGKILL of the daemon and
//! of a subscriber. Real `umbrad`, real `umbractl` subscribers in other processes, a pty.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use umbra_tests::{json, run_ctl, start_ctl, start_daemon, Proc, Pty, Receiver, Scratch};

const WAIT: Duration = Duration::from_secs(15);

fn config(scratch: &Scratch, device: &Path) -> PathBuf {
    scratch.write(
        "umbrad.toml",
        &format!(
            "{}\n[gps]\ndevice = \"{}\"\n[gps.gate]\nsettle_s = 0.0\n",
            scratch.bus_toml(),
            device.display()
        ),
    )
}

/// iceoryx2 nodes alive or dead: one directory each under `<root>/nodes`.
fn nodes(scratch: &Scratch) -> usize {
    std::fs::read_dir(scratch.dir.join("iox").join("nodes")).map_or(0, |d| {
        d.filter_map(Result::ok)
            .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
            .count()
    })
}

/// Waits for a gps sample whose epoch is `n` or later.
fn wait_epoch_at_least(watch: &mut Proc, n: u32) -> serde_json::Value {
    let lat = Receiver::lat_deg(n);
    json(
        &watch.wait_for(WAIT, &format!("a fix of epoch {n} or later"), |l| {
            let v = json(l);
            v["topic"] == "gps" && v["lat"].as_f64().is_some_and(|x| x >= lat - 1e-9)
        }),
    )
}

/// Writes epochs to the pty as fast as it takes them until stopped; returns the count of
/// whole epochs written. Never blocks for long: the daemon may be gone.
fn flood(mut pty: Pty, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<u32> {
    std::thread::spawn(move || {
        let rx = Receiver::default();
        let mut n = 0;
        while !stop.load(Ordering::Relaxed) {
            n += 1;
            let epoch = rx.epoch(n % 80_000);
            let mut rest = epoch.as_bytes();
            while !rest.is_empty() && !stop.load(Ordering::Relaxed) {
                let taken = pty.try_send(rest);
                rest = &rest[taken..];
                if taken == 0 {
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
        }
        n
    })
}

#[test]
fn sigterm_under_heavy_input_exits_0_within_2_s_and_leaves_no_node() {
    let scratch = Scratch::new("flood");
    let pty = Pty::open();
    let cfg = config(&scratch, &pty.path);
    let mut daemon = start_daemon(&cfg);
    let mut watch = start_ctl(&cfg, &["watch", "gps", "--format", "json"]);
    let stop = Arc::new(AtomicBool::new(false));
    let writer = flood(pty, stop.clone());
    wait_epoch_at_least(&mut watch, 200);
    // The daemon's four (publishing, the receiver's thread, following odometry and imu) and
    // the subscriber's.
    assert_eq!(nodes(&scratch), 5, "daemon and subscriber");

    daemon.signal(libc::SIGTERM);
    assert_eq!(daemon.wait_exit(Duration::from_secs(2)), Some(0));
    stop.store(true, Ordering::Relaxed);
    let written = writer.join().unwrap();
    assert!(written > 200);
    assert_eq!(nodes(&scratch), 1, "only the subscriber's node is left");
}

#[test]
fn after_sigkill_a_restarted_daemon_cleans_up_and_subscribers_resume() {
    let scratch = Scratch::new("sigkill");
    let mut pty = Pty::open();
    let cfg = config(&scratch, &pty.path);
    let mut daemon = start_daemon(&cfg);
    let mut watch = start_ctl(&cfg, &["watch", "gps", "--format", "json"]);
    let rx = Receiver::default();
    for n in 1..=4 {
        pty.send(rx.epoch(n).as_bytes());
        std::thread::sleep(Duration::from_millis(30));
    }
    wait_epoch_at_least(&mut watch, 3);

    watch.mark();
    daemon.signal(libc::SIGKILL);
    assert_eq!(
        daemon.wait_exit(Duration::from_secs(5)),
        None,
        "killed by the signal"
    );
    drop(daemon);
    assert_eq!(
        nodes(&scratch),
        5,
        "the dead daemon's nodes are still there"
    );

    let _daemon = start_daemon(&cfg);
    assert_eq!(nodes(&scratch), 5, "the new daemon removed the dead nodes");
    for n in 10..=14 {
        pty.send(rx.epoch(n).as_bytes());
        std::thread::sleep(Duration::from_millis(30));
    }
    let fix = wait_epoch_at_least(&mut watch, 12);
    assert_eq!(fix["mode"], 3);
}

#[test]
fn a_subscriber_killed_with_sigkill_leaves_the_daemon_unaffected() {
    let scratch = Scratch::new("subkill");
    let mut pty = Pty::open();
    let cfg = config(&scratch, &pty.path);
    let mut daemon = start_daemon(&cfg);
    let mut victim = start_ctl(&cfg, &["watch", "gps", "--format", "json"]);
    let mut other = start_ctl(&cfg, &["watch", "gps", "--format", "json"]);
    let rx = Receiver::default();
    for n in 1..=3 {
        pty.send(rx.epoch(n).as_bytes());
        std::thread::sleep(Duration::from_millis(30));
    }
    wait_epoch_at_least(&mut victim, 2);
    wait_epoch_at_least(&mut other, 2);

    other.mark();
    victim.signal(libc::SIGKILL);
    assert_eq!(victim.wait_exit(Duration::from_secs(5)), None);
    for n in 4..=40 {
        pty.send(rx.epoch(n).as_bytes());
        std::thread::sleep(Duration::from_millis(10));
    }
    let fix = wait_epoch_at_least(&mut other, 39);
    assert_eq!(fix["mode"], 3);
    assert_eq!(daemon.child.try_wait().unwrap(), None, "the daemon runs on");
    // A new client is served too.
    let (code, stdout, stderr) = run_ctl(&cfg, &["status", "--format", "json"]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.lines().any(|l| json(l)["mode"] == 3), "{stdout}");
    daemon.signal(libc::SIGTERM);
    assert_eq!(daemon.wait_exit(Duration::from_secs(5)), Some(0));
}

/// CPU time (user + system) of process `pid` so far, in clock ticks.
fn cpu_ticks(pid: u32) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // The fields after the command name's closing parenthesis: utime is the 12th, stime the 13th.
    let after = stat.rsplit_once(')').map_or("", |(_, rest)| rest);
    let fields: Vec<&str> = after.split_whitespace().collect();
    let field = |i: usize| {
        fields
            .get(i)
            .and_then(|f| f.parse::<u64>().ok())
            .unwrap_or(0)
    };
    field(11) + field(12)
}

#[test]
fn an_idle_daemon_sleeps_between_its_devices_deadlines() {
    // A GPS receiver and a free-running sonar on ptys that say nothing: each device thread has
    // only its deadlines (housekeeping, connection refresh, staleness, cycles) to wake for.
    let scratch = Scratch::new("idle");
    let gps = Pty::open();
    let sonar = Pty::open();
    let cfg = scratch.write(
        "umbrad.toml",
        &format!(
            "{}\n[gps]\ndevice = \"{}\"\n\n[sonar]\nsequencing = \"free_running\"\ncycle_ms = 100\n\n\
             [sonar.footprint]\nlength_m = 0.6\nwidth_m = 0.4\n\n[[sonar.sensors]]\nid = 0\nname = \"front\"\nmodel = \"lv_maxsonar_ez\"\nport = \"{}\"\n\
             mount = {{ x_m = 0.3, y_m = 0.0, yaw_deg = 0.0, beam_width_deg = 30.0 }}\n",
            scratch.bus_toml(),
            gps.path.display(),
            sonar.path.display()
        ),
    );
    let daemon = start_daemon(&cfg);
    std::thread::sleep(Duration::from_millis(500));
    let before = cpu_ticks(daemon.child.id());
    std::thread::sleep(Duration::from_secs(2));
    let used = cpu_ticks(daemon.child.id()) - before;
    // A thread that spins instead of sleeping uses most of a CPU: some 100 ticks a second.
    // Sleeping, the daemon uses about 1.
    assert!(used < 40, "the idle daemon used {used} ticks of CPU in 2 s");
}
