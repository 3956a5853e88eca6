//! Sonar latency: from the last byte of a chain cycle on the bridge's serial port to the
//! `ObstacleState` held by a subscriber in another process than the daemon.
//!
//! The real release `umbrad` reads a pty standing in for a pulse-width bridge in commanded mode
//! (four LV-MaxSonars, `cycle_ms = 200`). This program is the bridge and the subscriber: for
//! every `T` trigger it writes the cycle's `$SBC` line and the first three sensors' `$SB`
//! lines, waits 1 ms, takes t0 and writes the last sensor's line (the one that completes the
//! cycle, so the daemon publishes at once), then sleeps on the `obstacles` topic's event until
//! the state of that cycle arrives (told by the last sensor's raw value). Prints p50 / p99 / max
//! in µs of the whole path and of its two parts: written -> umbrad read it (`header.mono_ns`, the
//! pty's share), and umbrad read -> subscriber holds it (the daemon's and the bus's share).
//!
//! ```sh
//! cargo build --release -p umbrad
//! cargo bench -p umbra-tests --bench sonar_latency -- [--cycles N] [--umbrad PATH]
//! ```

use std::time::{Duration, Instant};

use umbra_msg::{mono_now_ns, BusConfig, Client, ObstacleState};
use umbra_tests::{start_daemon, start_daemon_binary, Pty, Scratch};

/// Gap between the head of a cycle and its last line, so that t0 marks one write only.
const HEAD_GAP: Duration = Duration::from_millis(1);
/// Cycles answered before measuring (connections, caches).
const WARMUP: u32 = 10;
/// How long one cycle's state may take before it counts as missed.
const STATE_WAIT: Duration = Duration::from_millis(500);

fn line(body: &str) -> String {
    let sum = body.bytes().fold(0u8, |a, b| a ^ b);
    format!("${body}*{sum:02X}\r\n")
}

fn percentile_us(sorted_ns: &[u64], p: f64) -> f64 {
    if sorted_ns.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted_ns.len() - 1) as f64 * p).round() as usize;
    sorted_ns[i.min(sorted_ns.len() - 1)] as f64 / 1000.0
}

fn print_row(name: &str, mut samples: Vec<u64>) {
    samples.sort_unstable();
    println!(
        "| {name} | {:.0} | {:.0} | {:.0} | {} |",
        percentile_us(&samples, 0.5),
        percentile_us(&samples, 0.99),
        percentile_us(&samples, 1.0),
        samples.len()
    );
}

fn main() {
    let mut cycles = 250u32;
    let mut umbrad = None;
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--cycles" => match args.next().and_then(|n| n.parse().ok()) {
                Some(n) => cycles = n,
                None => {
                    eprintln!("sonar_latency: --cycles needs a number");
                    std::process::exit(64);
                }
            },
            // Another build of the daemon, to run side by side with this one.
            "--umbrad" => match args.next().map(std::path::PathBuf::from) {
                Some(path) if path.is_file() => umbrad = Some(path),
                _ => {
                    eprintln!("sonar_latency: --umbrad needs the path of a daemon binary");
                    std::process::exit(64);
                }
            },
            // cargo bench passes --bench.
            "--bench" => {}
            other => {
                eprintln!(
                    "sonar_latency: unknown argument {other:?}; usage: [--cycles N] [--umbrad PATH]"
                );
                std::process::exit(64);
            }
        }
    }

    let scratch = Scratch::new("sonar-latency");
    let mut pty = Pty::open();
    let link = scratch.dir.join("sonar-bridge");
    std::os::unix::fs::symlink(&pty.path, &link).expect("symlink to the pty");
    let mut sensors = String::new();
    for (id, yaw) in [45.0, 0.0, 0.0, -45.0].iter().enumerate() {
        sensors.push_str(&format!(
            "\n[[sonar.sensors]]\nid = {id}\nname = \"sonar-{id}\"\nmodel = \"lv_maxsonar_ez\"\n\
             mount = {{ x_m = 0.3, y_m = 0.0, yaw_deg = {yaw:?}, beam_width_deg = 30.0 }}\n"
        ));
    }
    let cfg = scratch.write(
        "umbrad.toml",
        &format!(
            "{}\n[sonar]\nsequencing = \"commanded\"\ncycle_ms = 200\n\
             bridge = {{ port = \"{}\" }}\n\
             footprint = {{ length_m = 0.6, width_m = 0.4 }}\n{sensors}",
            scratch.bus_toml(),
            link.display()
        ),
    );
    let _daemon = match &umbrad {
        Some(umbrad) => start_daemon_binary(umbrad, &cfg, &[]),
        None => start_daemon(&cfg),
    };
    let bus = BusConfig {
        domain: scratch.domain.clone(),
        root: scratch.dir.join("iox"),
        ..BusConfig::default()
    };
    let client = Client::connect(&bus, "sonar-latency").expect("join the bus");
    let states = client
        .subscribe_when_available::<ObstacleState>(Duration::from_secs(10))
        .expect("subscribe to obstacles");

    let (mut total, mut pty_part, mut daemon_part) = (Vec::new(), Vec::new(), Vec::new());
    let mut missed = 0u32;
    let started = Instant::now();
    let mut n = 0u32;
    while n < cycles + WARMUP && started.elapsed() < Duration::from_secs(600) {
        let commands = pty.read_some(Duration::from_millis(500));
        if !commands.contains(&b'T') {
            if commands.contains(&b'?') {
                pty.send(line("SBS,1,C,4").as_bytes());
            }
            continue;
        }
        n += 1;
        // The last sensor's range tells this cycle's state from the others.
        let last_in = 20 + n % 200;
        let mut head = line(&format!("SBC,{n}"));
        for id in 0..3 {
            head.push_str(&line(&format!("SB,{n},{id},{}", 100 * 147)));
        }
        pty.send(head.as_bytes());
        std::thread::sleep(HEAD_GAP);
        let tail = line(&format!("SB,{n},3,{}", last_in * 147));
        let t0 = mono_now_ns();
        pty.send(tail.as_bytes());
        let deadline = Instant::now() + STATE_WAIT;
        let got = loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match states.next(left) {
                Ok(Some(s)) if s.sensors[3].raw_value == last_in as i32 => {
                    break Some((mono_now_ns(), s.header.mono_ns));
                }
                Ok(Some(_)) => continue,
                Ok(None) | Err(_) => break None,
            }
        };
        match got {
            Some((t1, read_ns)) if n > WARMUP => {
                total.push(t1.saturating_sub(t0));
                pty_part.push(read_ns.saturating_sub(t0));
                daemon_part.push(t1.saturating_sub(read_ns));
            }
            Some(_) => {}
            None => missed += 1,
        }
    }
    println!("sonar: last byte of a bridge cycle -> ObstacleState at a subscriber (µs)");
    println!("| path | p50 | p99 | max | cycles |");
    println!("|---|---|---|---|---|");
    print_row("written -> subscriber holds it", total);
    print_row("written -> umbrad read it", pty_part);
    print_row("umbrad read -> subscriber holds it", daemon_part);
    println!("missed: {missed}");
}
