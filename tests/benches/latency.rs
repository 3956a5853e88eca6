//! End-to-end GPS latency: an NMEA sentence written on a pty -> the `GpsFix` it completes,
//! received by a subscriber in another process. The same harness measures gpsd, when it is
//! installed, on the same kind of input, and prints the ratio.
//!
//! ```text
//! cargo build --release -p umbrad -p umbractl  # the benchmark runs target/release/umbrad
//! cargo bench -p umbra-tests --bench latency
//! cargo bench -p umbra-tests --bench latency -- --epochs N --period-ms MS --no-spin --no-gpsd
//!     --no-cli --umbrad PATH
//! ```
//!
//! For each peer the benchmark feeds a scripted receiver (GGA, GSA, RMC per epoch) into a fresh
//! pty. Per epoch it writes every sentence but the last, sleeps 1 ms so that the peer has taken
//! them in, reads CLOCK_MONOTONIC (t0), writes the epoch's last sentence, and waits for the
//! report of that epoch at a client process (`umbra-probe`), which stamps CLOCK_MONOTONIC (t1)
//! right after the report reaches it. The latency is t1 - t0. Epochs are identified by their
//! latitude, which moves north by 1e-5° per epoch. Epochs start every 5 ms of wall time; the
//! receiver's own clock says 1 s per epoch, which neither peer checks against the wall.
//!
//! - umbra: `umbrad` (release build, beside this benchmark) reading the pty, and the probe
//!   subscribed to the `gps` topic, woken by the topic's event service: the headline figure.
//!   The sample's own timestamp (when umbrad read the sentence) splits each latency into the
//!   pty's share and umbrad's plus the bus's. A second run with the probe busy-polling the
//!   topic shows the path without the subscriber's wake-up.
//! - `--umbrad PATH`: measure that daemon binary instead (a build of another commit, to run
//!   side by side with this one in alternating runs).
//! - `--subscribers N`: umbra again with N subscribers in all, one of which never reads. The
//!   event-woken probe is measured once joined after the others (notified last) and once
//!   before them (notified first); with busy-polling on, a busy-polling probe among them
//!   measures the daemon's publish latency (written -> sample in shared memory) in the crowd.
//! - gpsd: `gpsd -N -n -b -S PORT -F SOCK PTY` on 127.0.0.1 (its default; never `-G`), the probe
//!   connected to its JSON socket after `?WATCH={"enable":true,"json":true}`. gpsd may write
//!   several TPV reports per epoch; the one counted is the first report of the epoch's position
//!   that reaches the client after t0 (reports of it that arrive before t0, i.e. on an earlier
//!   sentence of the epoch, are counted and shown as "early").
//! - CLI: the command-line streams, one CLI hop each: `umbractl watch gps --format json` on
//!   umbrad's bus and `gpspipe -w` on gpsd's socket (when gpsd-clients is installed), each run
//!   by the probe (`umbra-probe cli`), which stamps the read that brought the line.
//! - pty floor: a thread of this process blocked on the pty's slave, for the part of every
//!   figure that is the kernel's pty alone.
//! - bus floor: this process publishing each epoch's `GpsFix` itself to the same event-woken
//!   probe, for the part that is the bus alone (no daemon, no pty); the loan + send and the
//!   notify (the system call that wakes the subscriber) are timed apart.
//!
//! Both peers first run warm-up epochs: umbrad and gpsd learn which sentence ends an epoch from
//! the first epochs they see, and report on it only then. A peer that never reports on the
//! ender within the warm-up is reported as such, not measured. Each peer gets at most 10 s of
//! warm-up and 20 s of measurement. Percentiles are nearest-rank on the sorted samples.
//! Nothing here asserts a time: the figures depend on the machine. On a virtual machine most
//! of each figure is the cost of waking an idle virtual CPU; `taskset -c 0 cargo bench ...`
//! (every process on one CPU) shows how much. The exit code is 1 when umbra could not be
//! measured.

use std::fs::File;
use std::io::Read;
use std::net::TcpListener;
use std::ops::{Deref, DerefMut};
use std::os::fd::AsRawFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant, SystemTime};

use umbra_msg::{mono_now_ns, topic, BusConfig, GpsFix, Header};
use umbra_tests::{Proc, Pty, Receiver, Scratch};

/// The bus's connection refresh period used for the run (the daemon's default).
const REFRESH_MS: u64 = 25;
/// Pause between an epoch's first sentences and its last one, so that they are consumed.
const HEAD_GAP: Duration = Duration::from_millis(1);
/// Warm-up epochs before measuring (more if the peer has not yet reported on the ender).
const WARMUP_EPOCHS: u32 = 20;
/// Warm-up ends once this many epochs in a row were reported on their last sentence.
const WARMUP_STREAK: u32 = 5;
/// Longest warm-up, for gpsd's device identification and the enders to be learned.
const WARMUP_MAX: Duration = Duration::from_secs(10);
/// How long an epoch's report is waited for while warming up.
const WARMUP_WAIT: Duration = Duration::from_millis(50);
/// How long an epoch's report is waited for while measuring; later, the epoch counts as missed.
const MEASURE_WAIT: Duration = Duration::from_millis(100);
/// A measured run stops after this many epochs in a row without a report...
const MAX_MISSED_IN_A_ROW: u32 = 20;
/// ... or after this long.
const MEASURE_MAX: Duration = Duration::from_secs(20);
/// How long a process may take to start (to publish or accept a connection).
const START_TIMEOUT: Duration = Duration::from_secs(20);

/// Command-line options (after `cargo bench ... --`).
struct Options {
    /// Measured epochs per peer.
    epochs: u32,
    /// Wall time between the starts of two epochs.
    period: Duration,
    /// Also measure umbra with a busy-polling subscriber.
    spin: bool,
    /// Also measure gpsd, if installed.
    gpsd: bool,
    /// Also measure umbra with this many subscribers in all (one of them never reading).
    subscribers: Option<u32>,
    /// Also measure umbra recording every input (`umbrad --record`).
    record: bool,
    /// Also measure the command-line streams: `umbractl watch gps --format json` and, with
    /// gpsd, `gpspipe -w`.
    cli: bool,
    /// `[bus] max_subscribers` of the daemon and of the bus-only publisher (raised to fit
    /// `--subscribers`).
    max_subscribers: usize,
    /// The daemon to measure, where not `target/release/umbrad` (a build of another commit,
    /// run side by side with this one).
    umbrad: Option<PathBuf>,
}

impl Options {
    fn parse() -> Result<Self, String> {
        let mut o = Options {
            epochs: 2000,
            period: Duration::from_millis(5),
            spin: true,
            gpsd: true,
            subscribers: None,
            record: false,
            cli: true,
            max_subscribers: umbra_msg::DEFAULT_MAX_SUBSCRIBERS,
            umbrad: None,
        };
        let mut args = std::env::args().skip(1);
        while let Some(arg) = args.next() {
            match arg.as_str() {
                // cargo bench passes --bench to every benchmark.
                "--bench" => {}
                "--epochs" => {
                    o.epochs = args
                        .next()
                        .and_then(|v| v.parse().ok())
                        .filter(|&n| n > 0)
                        .ok_or("--epochs needs a positive count")?;
                }
                "--period-ms" => {
                    let ms: f64 = args
                        .next()
                        .and_then(|v| v.parse().ok())
                        .filter(|&ms: &f64| (2.0..=1000.0).contains(&ms))
                        .ok_or("--period-ms needs a value from 2 to 1000")?;
                    o.period = Duration::from_secs_f64(ms / 1000.0);
                }
                "--subscribers" => {
                    o.subscribers = Some(
                        args.next()
                            .and_then(|v| v.parse().ok())
                            .filter(|&n: &u32| (2..=120).contains(&n))
                            .ok_or("--subscribers needs a count from 2 to 120")?,
                    );
                }
                "--max-subscribers" => {
                    o.max_subscribers = args
                        .next()
                        .and_then(|v| v.parse().ok())
                        .filter(|&n: &usize| (2..=umbra_msg::MAX_SUBSCRIBERS).contains(&n))
                        .ok_or("--max-subscribers needs a count from 2 to 128")?;
                }
                "--no-spin" => o.spin = false,
                "--no-gpsd" => o.gpsd = false,
                "--record" => o.record = true,
                "--no-cli" => o.cli = false,
                "--umbrad" => {
                    let path = PathBuf::from(args.next().ok_or("--umbrad needs a path")?);
                    if !path.is_file() {
                        return Err(format!("--umbrad {}: no such file", path.display()));
                    }
                    o.umbrad = Some(path);
                }
                other => {
                    return Err(format!(
                        "unknown argument {other:?}; options: --epochs N, --period-ms MS, \
                         --subscribers N, --max-subscribers N, --no-spin, --no-gpsd, --no-cli, \
                         --record, --umbrad PATH"
                    ))
                }
            }
        }
        if let Some(n) = o.subscribers {
            // Every subscriber, and the daemon's own places to spare.
            o.max_subscribers = o.max_subscribers.max(n as usize + 4);
        }
        Ok(o)
    }
}

fn main() {
    let options = match Options::parse() {
        Ok(o) => o,
        Err(e) => {
            eprintln!("latency: {e}");
            std::process::exit(2);
        }
    };
    let umbrad = match options.umbrad.clone().map_or_else(release_umbrad, Ok) {
        Ok(path) => path,
        Err(e) => {
            eprintln!("latency: {e}");
            std::process::exit(1);
        }
    };
    // The command-line client beside it, if built.
    let umbractl = Some(umbrad.with_file_name("umbractl")).filter(|p| p.is_file());
    if options.cli && umbractl.is_none() {
        eprintln!(
            "latency: no umbractl beside umbrad: build it with `cargo build --release -p \
             umbractl` for the command-line rows"
        );
    }
    let cli = Cli {
        umbractl: umbractl.filter(|_| options.cli),
        gpspipe: find_program("gpspipe", &[]).filter(|_| options.cli),
    };
    let probe = PathBuf::from(env!("CARGO_BIN_EXE_umbra-probe"));
    catch_interrupts();

    println!("GPS latency: sentence written on a pty -> report received by a client process");
    print_machine("before");
    let idle_check = CpuTimes::now();
    std::thread::sleep(Duration::from_millis(500));
    let cpu_before = CpuTimes::now();
    if let Some(line) = CpuTimes::usage(idle_check.as_ref(), cpu_before.as_ref()) {
        println!("  CPU time in the 0.5 s before the run: {line}");
    }
    println!(
        "  {} epochs per peer after warm-up, one every {:?}; {:?} between an epoch's first \
         sentences and its last; topics accept {} subscribers",
        options.epochs, options.period, HEAD_GAP, options.max_subscribers
    );
    println!();

    let mut results: Vec<Series> = Vec::new();
    results.push(pty_floor(&options));
    match bus_floor(&options, &probe, 0) {
        Ok(series) => results.push(series),
        Err(e) => println!("bus only: {e}"),
    }
    if let Some(n) = options.subscribers {
        match bus_floor(&options, &probe, n - 1) {
            Ok(series) => results.push(series),
            Err(e) => println!("bus only, {n} subscribers: {e}"),
        }
    }
    let mut umbra_failed = false;
    let recording: &[bool] = if options.record {
        &[false, true]
    } else {
        &[false]
    };
    for &record in recording {
        match measure_umbra(&options, &umbrad, &probe, record, &cli) {
            Ok(mut series) => results.append(&mut series),
            Err(e) => {
                println!("umbra: {e}");
                umbra_failed = true;
            }
        }
    }
    if options.gpsd && !interrupted() {
        match find_gpsd() {
            None => println!("gpsd: not installed (apt-get install gpsd), skipped"),
            Some(gpsd) => match measure_gpsd(&options, &gpsd, &probe, None) {
                Ok(series) => results.push(series),
                Err(e) => println!("gpsd: {e}"),
            },
        }
        match (&cli.gpspipe, find_gpsd()) {
            (Some(gpspipe), Some(gpsd)) if !interrupted() => {
                match measure_gpsd(&options, &gpsd, &probe, Some(gpspipe)) {
                    Ok(series) => results.push(series),
                    Err(e) => println!("gpspipe: {e}"),
                }
            }
            (None, Some(_)) if options.cli => {
                println!("gpspipe: not installed (apt-get install gpsd-clients), skipped")
            }
            _ => {}
        }
    }

    println!();
    print_table(&results);
    println!(
        "goal for umbra (event-woken) on a 2-CPU machine: p50 <= 50 µs, p99 <= 250 µs \
         (a reference, not a check)"
    );
    print_machine("after");
    if let Some(line) = CpuTimes::usage(cpu_before.as_ref(), CpuTimes::now().as_ref()) {
        println!("  CPU time during the run (the benchmark's own processes included): {line}");
    }
    println!(
        "  note: this machine is shared and noisy (other builds and tests run beside the \
         benchmark, and it is a virtual machine whose CPUs are woken by the host); compare \
         runs, not single figures"
    );
    if interrupted() {
        std::process::exit(130);
    }
    if umbra_failed {
        std::process::exit(1);
    }
}

// ---------------------------------------------------------------------------------------------
// The peers

/// The command-line clients to measure, where found.
struct Cli {
    /// umbra's, beside the release umbrad.
    umbractl: Option<PathBuf>,
    /// gpsd's (`gpspipe -w`).
    gpspipe: Option<PathBuf>,
}

/// umbrad with an event-woken probe, then (optionally) with a busy-polling one; with `record`,
/// umbrad also writes every input to a record (`--record`), and the crowded runs are left out.
fn measure_umbra(
    options: &Options,
    umbrad: &Path,
    probe: &Path,
    record: bool,
    cli: &Cli,
) -> Result<Vec<Series>, String> {
    let scratch = Scratch::new("latency");
    // Declared before the processes, so dropped after them: the pty outlives its readers.
    let mut feed = Feed::new(Pty::open());
    let iox_root = scratch.dir.join("iox");
    // No settling time: the gate never holds a sample back, but a settled gate (usable
    // fixes) is the state a robot drives in.
    let config = format!(
        "[bus]\ndomain = \"{}\"\nroot = \"{}\"\nrefresh_ms = {REFRESH_MS}\nmax_subscribers = {}\n\n\
         [gps]\ndevice = \"{}\"\n\n[gps.gate]\nsettle_s = 0.0\n",
        scratch.domain,
        iox_root.display(),
        options.max_subscribers,
        feed.pty.path.display()
    );
    let config_path = scratch.write("umbrad.toml", &config);
    let config_arg = config_path.to_string_lossy().into_owned();
    let record_path = scratch
        .dir
        .join("latency.mcap")
        .to_string_lossy()
        .into_owned();
    let mut daemon_args = vec!["--config", &config_arg];
    if record {
        daemon_args.extend(["--record", &record_path]);
    }
    let mut daemon = Stopping(Proc::spawn(umbrad, &daemon_args, false));

    let mut results = Vec::new();
    // With --subscribers: the crowded runs, once with the measured subscriber joining after the
    // others (last to be notified) and once before them (first).
    let crowd_names = options.subscribers.filter(|_| !record).map(|n| {
        [
            format!("umbra (event-woken, {n} subscribers, 1 never reading, measured joins last)"),
            format!("umbra (event-woken, {n} subscribers, 1 never reading, measured joins first)"),
            format!("umbra (busy-poll, {n} subscribers, 1 never reading)"),
        ]
    });
    // (name, busy-poll, crowd: None, or Some(measured joins first))
    let (woken, polling) = if record {
        (
            "umbra (event-woken, --record)",
            "umbra (busy-poll, --record)",
        )
    } else {
        ("umbra (event-woken)", "umbra (busy-poll)")
    };
    let mut modes: Vec<(&str, bool, Option<bool>)> = vec![(woken, false, None)];
    if let Some([last, first, _]) = &crowd_names {
        modes.push((last, false, Some(false)));
        modes.push((first, false, Some(true)));
    }
    if options.spin {
        modes.push((polling, true, None));
        // The daemon's publish latency itself: written -> the sample is in shared memory, seen
        // by a subscriber that does not wait for its turn in the notification fan-out.
        if let Some([_, _, spin]) = &crowd_names {
            modes.push((spin, true, Some(false)));
        }
    }
    let probe_args = |extra: &[&str]| -> Vec<String> {
        let mut args = vec![
            "bus".to_string(),
            "--domain".to_string(),
            scratch.domain.clone(),
            "--root".to_string(),
            iox_root.to_string_lossy().into_owned(),
            "--max-s".to_string(),
            "120".to_string(),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        args
    };
    // The other subscribers of a crowded run: alive only during that run.
    let spawn_crowd = |crowd: &mut Vec<Stopping>| -> Result<(), String> {
        let others = options.subscribers.unwrap_or(1) - 1;
        for i in 0..others {
            let extra: &[&str] = if i == 0 { &["--never-read"] } else { &[] };
            let args = probe_args(extra);
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            let mut other = Stopping(Proc::spawn(probe, &args, true));
            if other.next_line(START_TIMEOUT).is_none() {
                return Err(format!("subscriber {i} of the crowd did not start"));
            }
            crowd.push(other);
        }
        Ok(())
    };
    let mut crowd: Vec<Stopping> = Vec::new();
    for &(name, spin, crowded) in &modes {
        if interrupted() {
            break;
        }
        crowd.clear();
        if crowded == Some(false) {
            spawn_crowd(&mut crowd)?;
        }
        let args = probe_args(if spin { &["--spin"] } else { &[] });
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let mut client = Stopping(Proc::spawn(probe, &args, true));
        // The daemon publishes "nothing heard yet" before it is ready, and the topic's history
        // hands it to every new subscriber: the first line says the whole path is up.
        if client.next_line(START_TIMEOUT).is_none() {
            drain(&mut daemon);
            return Err(format!(
                "no sample from umbrad within {START_TIMEOUT:?}; its log:\n{}",
                daemon.seen.join("\n")
            ));
        }
        if crowded == Some(true) {
            spawn_crowd(&mut crowd)?;
        }
        if crowded.is_some() {
            eprintln!("{name}: {} other subscribers up", crowd.len());
        }
        eprintln!("{name}: warming up");
        let series = feed.run(name, &mut client, options)?;
        eprintln!("{name}: {} samples", series.samples_ns.len());
        results.push(series);
    }
    drop(crowd);
    // The command-line stream: `umbractl watch`'s JSON lines, read by the probe.
    if let Some(umbractl) = cli.umbractl.as_ref().filter(|_| !record && !interrupted()) {
        let name = "umbractl watch gps --format json (CLI)";
        let umbractl = umbractl.to_string_lossy().into_owned();
        let root = iox_root.to_string_lossy().into_owned();
        let args = [
            "cli",
            "--max-s",
            "120",
            "--",
            &umbractl,
            "--domain",
            &scratch.domain,
            "--root",
            &root,
            "watch",
            "gps",
            "--format",
            "json",
        ];
        let mut client = Stopping(Proc::spawn(probe, &args, true));
        if client.next_line(START_TIMEOUT).is_none() {
            return Err(format!(
                "no line from umbractl watch within {START_TIMEOUT:?}"
            ));
        }
        eprintln!("{name}: warming up");
        let series = feed.run(name, &mut client, options)?;
        eprintln!("{name}: {} samples", series.samples_ns.len());
        results.push(series);
    }
    drain(&mut daemon);
    if let Some(line) = daemon
        .seen
        .iter()
        .find(|l| l.contains("WARN") || l.contains("ERROR"))
    {
        println!("umbrad logged: {line}");
    }
    Ok(results)
}

/// gpsd on its own pty, the probe on its JSON socket, or with `gpspipe`, the probe reading
/// `gpspipe -w`'s lines.
fn measure_gpsd(
    options: &Options,
    gpsd: &Path,
    probe: &Path,
    gpspipe: Option<&PathBuf>,
) -> Result<Series, String> {
    let version = Command::new(gpsd)
        .arg("-V")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    let scratch = Scratch::new("latency-gpsd");
    let mut feed = Feed::new(Pty::open());
    let port = free_loopback_port()?;
    let port_arg = port.to_string();
    let socket = scratch.dir.join("gpsd.sock");
    // -N foreground, -n open the device at once, -b never write to it, -S the JSON port; no -G,
    // so gpsd listens on loopback only.
    let mut server = Stopping(Proc::spawn(
        gpsd,
        &[
            "-N",
            "-n",
            "-b",
            "-S",
            &port_arg,
            "-F",
            &socket.to_string_lossy(),
            &feed.pty.path.to_string_lossy(),
        ],
        false,
    ));
    let server_arg = format!("127.0.0.1:{port}");
    let mut client = match gpspipe {
        None => Stopping(Proc::spawn(
            probe,
            &["gpsd", "--port", &port_arg, "--max-s", "120"],
            true,
        )),
        Some(gpspipe) => Stopping(Proc::spawn(
            probe,
            &[
                "cli",
                "--max-s",
                "120",
                "--",
                &gpspipe.to_string_lossy(),
                "-w",
                &server_arg,
            ],
            true,
        )),
    };
    let mut name = format!("gpsd {}", version.split_whitespace().nth(1).unwrap_or(""));
    if gpspipe.is_some() {
        name.push_str(", gpspipe -w (CLI)");
    }
    let name = name.trim_end();
    eprintln!("{name}: warming up (device identification takes a few seconds)");
    let result = feed.run(name, &mut client, options);
    drain(&mut server);
    match result {
        Ok(series) => {
            eprintln!("{name}: {} samples", series.samples_ns.len());
            Ok(series)
        }
        Err(e) => Err(format!("{e}; gpsd said:\n{}", server.seen.join("\n"))),
    }
}

/// The bus's share: this process publishes each epoch's `GpsFix` itself (no daemon, no pty) to
/// the same event-woken probe; t0 is taken just before the sample is loaned. With `crowd`
/// other subscribers (the first never reading) joined before the probe, the loan + send and
/// notify times are the daemon's publishing work in that crowd.
fn bus_floor(options: &Options, probe: &Path, crowd: u32) -> Result<Series, String> {
    let scratch = Scratch::new("latency-bus");
    let bus = BusConfig {
        domain: scratch.domain.clone(),
        root: scratch.dir.join("iox"),
        max_subscribers: options.max_subscribers,
    };
    let err = |what: &str, e: &dyn std::fmt::Debug| format!("{what}: {e:?}");
    let node = umbra_msg::create_node(&bus, "latency-bench", false).map_err(|e| e.to_string())?;
    let service = umbra_msg::open_publish_subscribe::<GpsFix>(&node, &bus, true)
        .map_err(|e| e.to_string())?;
    let events = umbra_msg::open_event(&node, &bus, topic::GPS, true).map_err(|e| e.to_string())?;
    let publisher = service
        .publisher_builder()
        .create()
        .map_err(|e| err("publisher", &e))?;
    let notifier = events
        .notifier_builder()
        .create()
        .map_err(|e| err("notifier", &e))?;
    // Returns how long loan + send and notify took.
    let publish = |lat_deg: f64| -> Result<(u64, u64), String> {
        let fix = GpsFix {
            header: Header::new(0, mono_now_ns(), umbra_msg::UTC_UNKNOWN),
            lat_deg,
            ..GpsFix::default()
        };
        let start = mono_now_ns();
        let sample = publisher.loan_uninit().map_err(|e| err("loan", &e))?;
        sample
            .write_payload(fix)
            .send()
            .map_err(|e| err("send", &e))?;
        let sent = mono_now_ns();
        notifier.notify().map_err(|e| err("notify", &e))?;
        Ok((sent - start, mono_now_ns() - sent))
    };

    let root = bus.root.to_string_lossy().into_owned();
    let args = [
        "bus",
        "--domain",
        &scratch.domain,
        "--root",
        &root,
        "--max-s",
        "60",
    ];
    let mut others = Vec::new();
    for i in 0..crowd {
        let mut with = args.to_vec();
        if i == 0 {
            with.push("--never-read");
        }
        others.push(Stopping(Proc::spawn(probe, &with, true)));
    }
    let mut client = Stopping(Proc::spawn(probe, &args, true));
    // Every send connects subscribers that appeared since the last one; each says so with
    // its first line (the never-reading one when it has subscribed).
    let connect_by = Instant::now() + START_TIMEOUT;
    let mut up = vec![false; others.len()];
    loop {
        publish(f64::NAN)?;
        for (other, up) in others.iter_mut().zip(up.iter_mut()) {
            while other.next_line(Duration::ZERO).is_some() {
                *up = true;
            }
        }
        if up.iter().all(|&u| u) && client.next_line(Duration::from_millis(20)).is_some() {
            break;
        }
        if Instant::now() > connect_by {
            return Err(format!(
                "the probe or {} of the crowd did not subscribe within {START_TIMEOUT:?}",
                up.iter().filter(|&&u| !u).count()
            ));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    if crowd > 0 {
        eprintln!("bus only: {crowd} other subscribers up");
    }
    let name = if crowd == 0 {
        "bus only (event-woken)".to_string()
    } else {
        format!(
            "bus only ({} subscribers, 1 never reading, measured joins last)",
            crowd + 1
        )
    };
    let mut series = Series::new(&name);
    let started = Instant::now();
    for n in 1..=options.epochs + WARMUP_EPOCHS {
        if let Some(why) = stop_reason(started) {
            series.note = Some(why);
            break;
        }
        let epoch_start = Instant::now();
        let t0 = mono_now_ns();
        let (send_ns, notify_ns) = publish(Receiver::lat_deg(n))?;
        let deadline = Instant::now() + MEASURE_WAIT;
        let latency = loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(line) = client.next_line(left) else {
                break None;
            };
            match parse_report(&line) {
                Some(r) if r.epoch == n => break Some(r.recv_ns.saturating_sub(t0)),
                _ => continue,
            }
        };
        if n > WARMUP_EPOCHS {
            match latency {
                Some(ns) => {
                    series.samples_ns.push(ns);
                    series.stage("loan + send", send_ns);
                    series.stage("notify (wakes the client)", notify_ns);
                }
                None => series.missed += 1,
            }
        }
        sleep_until(epoch_start + options.period);
    }
    series.warmup = WARMUP_EPOCHS;
    Ok(series)
}

/// The kernel's share: a thread blocked reading the pty's slave, woken by the last sentence.
fn pty_floor(options: &Options) -> Series {
    let pty = Pty::open();
    let (tx, rx) = mpsc::channel::<u64>();
    let stop = Arc::new(AtomicBool::new(false));
    let reader = match File::options()
        .read(true)
        .custom_flags(libc::O_NOCTTY)
        .open(&pty.path)
    {
        Ok(f) => f,
        Err(e) => {
            let mut s = Series::new("pty only (floor)");
            s.note = Some(format!("cannot open {}: {e}", pty.path.display()));
            return s;
        }
    };
    let stop_reader = Arc::clone(&stop);
    let thread = std::thread::spawn(move || line_stamper(reader, &tx, &stop_reader));

    let mut feed = Feed::new(pty);
    let mut series = Series::new("pty only (floor)");
    let started = Instant::now();
    for _ in 0..options.epochs {
        if let Some(why) = stop_reason(started) {
            series.note = Some(why);
            break;
        }
        let epoch_start = Instant::now();
        let (head, ender) = feed.next_epoch();
        feed.pty.send(head.as_bytes());
        std::thread::sleep(HEAD_GAP);
        while rx.try_recv().is_ok() {}
        let t0 = mono_now_ns();
        feed.pty.send(ender.as_bytes());
        match rx.recv_timeout(MEASURE_WAIT) {
            Ok(t1) => series.samples_ns.push(t1.saturating_sub(t0)),
            Err(_) => series.missed += 1,
        }
        sleep_until(epoch_start + options.period);
    }
    stop.store(true, Ordering::Relaxed);
    let _ = thread.join();
    series
}

/// Reads lines from the pty slave; sends the CLOCK_MONOTONIC of each completed line.
fn line_stamper(mut slave: File, tx: &mpsc::Sender<u64>, stop: &AtomicBool) {
    let mut buf = [0u8; 1024];
    while !stop.load(Ordering::Relaxed) {
        let mut poll = libc::pollfd {
            fd: slave.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd for the duration of the call.
        let ready = unsafe { libc::poll(&mut poll, 1, 100) };
        if ready <= 0 {
            continue;
        }
        match slave.read(&mut buf) {
            Ok(0) | Err(_) => return,
            Ok(n) => {
                let now = mono_now_ns();
                for _ in buf[..n].iter().filter(|&&b| b == b'\n') {
                    let _ = tx.send(now);
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Feeding epochs and matching reports

/// The scripted receiver on a pty, and the number of the next epoch it sends.
struct Feed {
    pty: Pty,
    receiver: Receiver,
    next: u32,
}

/// What became of one epoch.
enum Outcome {
    /// Its report reached the client this long after its last sentence was written; `read_ns`
    /// is when the peer says it read that sentence, if it says.
    Reported {
        latency_ns: u64,
        read_ns: Option<u64>,
        early: bool,
    },
    /// No report of it in time.
    Missed,
}

impl Feed {
    fn new(pty: Pty) -> Self {
        Self {
            pty,
            receiver: Receiver::default(),
            next: 1,
        }
    }

    /// The next epoch's sentences split into (all but the last, the last).
    fn next_epoch(&mut self) -> (String, String) {
        let text = self.receiver.epoch(self.next);
        self.next += 1;
        let split = text.rfind('$').unwrap_or(0);
        let (head, ender) = text.split_at(split);
        (head.to_string(), ender.to_string())
    }

    /// Sends one epoch and waits up to `wait` for the client's report of it.
    fn epoch(&mut self, client: &mut Proc, wait: Duration) -> Outcome {
        let n = self.next;
        let (head, ender) = self.next_epoch();
        self.pty.send(head.as_bytes());
        std::thread::sleep(HEAD_GAP);
        let t0 = mono_now_ns();
        self.pty.send(ender.as_bytes());
        let deadline = Instant::now() + wait;
        let mut early = false;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(line) = client.next_line(left) else {
                return Outcome::Missed;
            };
            let Some(report) = parse_report(&line) else {
                continue;
            };
            let (epoch, recv_ns) = (report.epoch, report.recv_ns);
            if epoch < n {
                // A late report of an earlier epoch, a repeat, or a stale republish.
                continue;
            }
            if epoch > n {
                return Outcome::Missed;
            }
            if recv_ns < t0 {
                early = true;
                continue;
            }
            return Outcome::Reported {
                latency_ns: recv_ns - t0,
                read_ns: report.read_ns.map(|r| r.saturating_sub(t0)),
                early,
            };
        }
    }

    /// Warm-up, then `options.epochs` measured epochs.
    fn run(&mut self, name: &str, client: &mut Proc, options: &Options) -> Result<Series, String> {
        let started = Instant::now();
        let mut warmup = 0u32;
        let mut streak = 0u32;
        while warmup < WARMUP_EPOCHS || streak < WARMUP_STREAK {
            if interrupted() {
                return Err("interrupted".into());
            }
            if started.elapsed() > WARMUP_MAX {
                return Err(format!(
                    "never reported an epoch on its last sentence within {WARMUP_MAX:?} \
                     ({warmup} warm-up epochs; the epoch ender was not learned, or nothing \
                     was published)"
                ));
            }
            let epoch_start = Instant::now();
            match self.epoch(client, WARMUP_WAIT) {
                Outcome::Reported { .. } => streak += 1,
                Outcome::Missed => streak = 0,
            }
            warmup += 1;
            sleep_until(epoch_start + options.period);
        }

        let mut series = Series::new(name);
        series.warmup = warmup;
        let started = Instant::now();
        let mut missed_in_a_row = 0;
        for _ in 0..options.epochs {
            if let Some(why) = stop_reason(started) {
                series.note = Some(why);
                break;
            }
            let epoch_start = Instant::now();
            match self.epoch(client, MEASURE_WAIT) {
                Outcome::Reported {
                    latency_ns,
                    read_ns,
                    early,
                } => {
                    series.samples_ns.push(latency_ns);
                    if let Some(read_ns) = read_ns {
                        series.stage("written -> umbrad read it", read_ns);
                        series.stage("read -> client", latency_ns.saturating_sub(read_ns));
                    }
                    series.early += u32::from(early);
                    missed_in_a_row = 0;
                }
                Outcome::Missed => {
                    series.missed += 1;
                    missed_in_a_row += 1;
                    if missed_in_a_row >= MAX_MISSED_IN_A_ROW {
                        series.note = Some(format!(
                            "stopped after {MAX_MISSED_IN_A_ROW} epochs in a row without a report"
                        ));
                        break;
                    }
                }
            }
            sleep_until(epoch_start + options.period);
        }
        Ok(series)
    }
}

/// One line of the probe.
struct Report {
    /// The epoch whose position it carries.
    epoch: u32,
    /// When it reached the probe.
    recv_ns: u64,
    /// When the peer read the epoch's last sentence (umbra's `header.mono_ns`).
    read_ns: Option<u64>,
}

/// A probe line `seq mono_recv_ns lat_deg [header_mono_ns | time]`; None for a report without a
/// position.
fn parse_report(line: &str) -> Option<Report> {
    let mut fields = line.split_whitespace();
    let _seq = fields.next()?;
    let recv_ns: u64 = fields.next()?.parse().ok()?;
    let lat: f64 = fields.next()?.parse().ok()?;
    let read_ns = fields.next().and_then(|f| f.parse().ok());
    Some(Report {
        epoch: epoch_of(lat)?,
        recv_ns,
        read_ns,
    })
}

/// The epoch whose latitude this is (see [`Receiver::lat_deg`]).
fn epoch_of(lat_deg: f64) -> Option<u32> {
    let n = ((lat_deg - Receiver::lat_deg(0)) / 1e-5).round();
    (n.is_finite() && n >= 0.0 && n <= f64::from(u32::MAX)).then_some(n as u32)
}

/// Set by SIGINT/SIGTERM: every loop stops, so that the children are stopped by their guards
/// instead of being left running.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_interrupt(_signal: libc::c_int) {
    INTERRUPTED.store(true, Ordering::Relaxed);
}

fn catch_interrupts() {
    let handler = on_interrupt as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
}

fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::Relaxed)
}

/// Why a measured run that began at `started` must stop now, if it must.
fn stop_reason(started: Instant) -> Option<String> {
    if interrupted() {
        Some("interrupted".into())
    } else if started.elapsed() > MEASURE_MAX {
        Some(format!("stopped at the {MEASURE_MAX:?} limit"))
    } else {
        None
    }
}

fn sleep_until(t: Instant) {
    let left = t.saturating_duration_since(Instant::now());
    if !left.is_zero() {
        std::thread::sleep(left);
    }
}

// ---------------------------------------------------------------------------------------------
// Results

/// One peer's measured latencies.
struct Series {
    name: String,
    samples_ns: Vec<u64>,
    /// Parts of each sample, where the peer tells them apart: (what, one duration per sample).
    stages: Vec<(&'static str, Vec<u64>)>,
    warmup: u32,
    missed: u32,
    /// Epochs whose position was reported before their last sentence was written.
    early: u32,
    note: Option<String>,
}

impl Series {
    fn new(name: &str) -> Self {
        Self {
            name: name.to_string(),
            samples_ns: Vec::new(),
            stages: Vec::new(),
            warmup: 0,
            missed: 0,
            early: 0,
            note: None,
        }
    }

    /// Nearest-rank percentiles (p in 0..=100) of the samples, µs.
    fn percentiles_us(&self, ps: &[f64]) -> Option<Vec<f64>> {
        percentiles_us(&self.samples_ns, ps)
    }

    /// Records one sample's duration of the part `what`.
    fn stage(&mut self, what: &'static str, ns: u64) {
        match self.stages.iter_mut().find(|(w, _)| *w == what) {
            Some((_, v)) => v.push(ns),
            None => self.stages.push((what, vec![ns])),
        }
    }
}

/// Nearest-rank percentiles (p in 0..=100) of `samples_ns`, µs.
fn percentiles_us(samples_ns: &[u64], ps: &[f64]) -> Option<Vec<f64>> {
    let mut sorted = samples_ns.to_vec();
    sorted.sort_unstable();
    let n = sorted.len();
    if n == 0 {
        return None;
    }
    Some(
        ps.iter()
            .map(|&p| {
                let rank = ((p / 100.0) * n as f64).ceil() as usize;
                sorted[rank.clamp(1, n) - 1] as f64 / 1000.0
            })
            .collect(),
    )
}

fn print_table(results: &[Series]) {
    const PS: [f64; 4] = [50.0, 90.0, 99.0, 100.0];
    println!(
        "{:<22} {:>7} {:>7} {:>6} {:>9} {:>9} {:>9} {:>9}",
        "peer", "epochs", "missed", "early", "p50 µs", "p90 µs", "p99 µs", "max µs"
    );
    for s in results {
        match s.percentiles_us(&PS) {
            Some(p) => println!(
                "{:<22} {:>7} {:>7} {:>6} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
                s.name,
                s.samples_ns.len(),
                s.missed,
                s.early,
                p[0],
                p[1],
                p[2],
                p[3]
            ),
            None => println!("{:<22} no samples", s.name),
        }
        if let Some(note) = &s.note {
            println!("  {}: {note}", s.name);
        }
    }
    let event = results.iter().find(|s| s.name == "umbra (event-woken)");
    let gpsd = results.iter().find(|s| s.name.starts_with("gpsd"));
    if let (Some(u), Some(g)) = (event, gpsd) {
        if let (Some(u), Some(g)) = (
            u.percentiles_us(&[50.0, 99.0]),
            g.percentiles_us(&[50.0, 99.0]),
        ) {
            println!(
                "ratio gpsd / umbra (event-woken): p50 {:.1}x, p99 {:.1}x",
                g[0] / u[0],
                g[1] / u[1]
            );
        }
    }
    for s in results {
        let parts: Vec<String> = s
            .stages
            .iter()
            .filter_map(|(what, ns)| {
                let p = percentiles_us(ns, &[50.0, 99.0])?;
                Some(format!("{what} p50 {:.1} p99 {:.1}", p[0], p[1]))
            })
            .collect();
        if !parts.is_empty() {
            println!("  {}: {} µs", s.name, parts.join("; "));
        }
    }
    let warmups: Vec<String> = results
        .iter()
        .filter(|s| s.warmup > 0)
        .map(|s| format!("{} {}", s.name, s.warmup))
        .collect();
    if !warmups.is_empty() {
        println!("warm-up epochs: {}", warmups.join(", "));
    }
}

/// The machine's CPU time counters (/proc/stat, all CPUs, clock ticks).
struct CpuTimes {
    total: u64,
    busy: u64,
    steal: u64,
}

impl CpuTimes {
    fn now() -> Option<Self> {
        let stat = std::fs::read_to_string("/proc/stat").ok()?;
        let line = stat.lines().find(|l| l.starts_with("cpu "))?;
        // user nice system idle iowait irq softirq steal guest guest_nice
        let v: Vec<u64> = line
            .split_whitespace()
            .skip(1)
            .filter_map(|f| f.parse().ok())
            .collect();
        if v.len() < 8 {
            return None;
        }
        let total: u64 = v[..8].iter().sum();
        Some(Self {
            total,
            busy: total - v[3] - v[4],
            steal: v[7],
        })
    }

    /// "X% busy, Y% stolen by the hypervisor" between two readings.
    fn usage(before: Option<&Self>, after: Option<&Self>) -> Option<String> {
        let (before, after) = (before?, after?);
        let total = after.total.saturating_sub(before.total).max(1) as f64;
        Some(format!(
            "{:.0}% busy, {:.1}% stolen by the hypervisor",
            100.0 * after.busy.saturating_sub(before.busy) as f64 / total,
            100.0 * after.steal.saturating_sub(before.steal) as f64 / total
        ))
    }
}

fn print_machine(when: &str) {
    let nproc = std::thread::available_parallelism().map_or(0, |n| n.get());
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let load: Vec<&str> = load.split_whitespace().take(3).collect();
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease").unwrap_or_default();
    println!(
        "machine ({when}): {nproc} CPUs ({cpu}), Linux {}, load average {}",
        kernel.trim(),
        load.join(" ")
    );
}

// ---------------------------------------------------------------------------------------------
// Processes and paths

/// A child that is asked to stop (SIGTERM, so that it leaves the bus cleanly) when dropped,
/// and killed by [`Proc`]'s own drop if it has not exited within 3 s.
struct Stopping(Proc);

impl Deref for Stopping {
    type Target = Proc;
    fn deref(&self) -> &Proc {
        &self.0
    }
}

impl DerefMut for Stopping {
    fn deref_mut(&mut self) -> &mut Proc {
        &mut self.0
    }
}

impl Drop for Stopping {
    fn drop(&mut self) {
        if !matches!(self.0.child.try_wait(), Ok(None)) {
            return;
        }
        self.0.signal(libc::SIGTERM);
        let deadline = Instant::now() + Duration::from_secs(3);
        while Instant::now() < deadline {
            if !matches!(self.0.child.try_wait(), Ok(None)) {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// Collects the lines a child has written so far into `seen`.
fn drain(p: &mut Proc) {
    while p.next_line(Duration::ZERO).is_some() {}
}

/// `target/release/umbrad`, beside this benchmark's own profile directory.
fn release_umbrad() -> Result<PathBuf, String> {
    let exe = std::env::current_exe().map_err(|e| format!("own path: {e}"))?;
    // target/release/deps/latency-<hash> -> target/release/umbrad
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .ok_or("the benchmark does not live in target/<profile>/deps")?;
    let umbrad = dir.join("umbrad");
    let modified = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    let Some(built) = modified(&umbrad) else {
        return Err(format!(
            "{} is missing: build the daemon first with `cargo build --release -p umbrad`",
            umbrad.display()
        ));
    };
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let newest = ["daemon/src", "clients/msg/src"]
        .iter()
        .filter_map(|d| newest_file(&workspace.join(d)))
        .max();
    if newest.is_some_and(|n| n > built) {
        eprintln!(
            "latency: warning: {} is older than the daemon's sources; \
             run `cargo build --release -p umbrad` to measure the current code",
            umbrad.display()
        );
    }
    Ok(umbrad)
}

/// The newest modification time of the files under `dir`.
fn newest_file(dir: &Path) -> Option<SystemTime> {
    let mut newest = None;
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for entry in entries.flatten() {
            let Ok(meta) = entry.metadata() else { continue };
            if meta.is_dir() {
                stack.push(entry.path());
            } else if let Ok(t) = meta.modified() {
                newest = newest.max(Some(t));
            }
        }
    }
    newest
}

fn find_gpsd() -> Option<PathBuf> {
    find_program("gpsd", &["/usr/sbin", "/sbin", "/usr/local/sbin"])
}

/// `name` on the PATH or in one of `extra` directories.
fn find_program(name: &str, extra: &[&str]) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain(extra.iter().map(PathBuf::from))
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// A TCP port on 127.0.0.1 that nothing listens on now.
fn free_loopback_port() -> Result<u16, String> {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(|e| format!("no free loopback port: {e}"))
}
