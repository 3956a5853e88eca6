//! The last epoch before a receiver goes silent is published. Every shared capture is written
//! to a pty the real daemon reads, as one stream, and then the line goes quiet: the daemon must
//! publish the capture's last epoch (as the epoch assembler sees it offline) within its quiet
//! rule, not keep the previous epoch's fix until the staleness timeout.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use umbra_msg::{BusConfig, Client, GpsFix};
use umbra_tests::{start_daemon, Pty, Scratch};
use umbrad::gps::nmea::Decoder;
use umbrad::gps::receiver::QuietRule;
use umbrad::gps::{EpochAssembler, Fix};

fn captures() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../daemon/tests/data/gpsd-nmea");
    let mut logs: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("captures")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "log"))
        .collect();
    logs.sort();
    logs
}

/// The capture's bytes without its `#` comment lines.
fn stream(log: &Path) -> Vec<u8> {
    let text = std::fs::read(log).expect("read capture");
    text.split_inclusive(|&b| b == b'\n')
        .filter(|l| !l.starts_with(b"#"))
        .flatten()
        .copied()
        .collect()
}

/// The capture's last epoch, as the assembler sees the whole stream at once.
fn last_epoch(bytes: &[u8]) -> Fix {
    let mut decoder = Decoder::new();
    let mut assembler = EpochAssembler::new();
    let mut last = None;
    decoder.push_sentences(bytes, |s| assembler.push(s, 0, &mut |f| last = Some(f)));
    assembler.flush(&mut |f| last = Some(f));
    last.expect("the capture has an epoch")
}

fn same(a: f64, b: Option<f64>) -> bool {
    match b {
        Some(b) => (a - b).abs() < 1e-9,
        None => a.is_nan(),
    }
}

/// Writes `log` to a pty read by a daemon and returns (the last sample the daemon published,
/// the expected last epoch).
fn run(log: &Path) -> (GpsFix, Fix) {
    let name = log.file_stem().unwrap().to_string_lossy().into_owned();
    let scratch = Scratch::new(&format!("quiet-{name}"));
    let mut pty = Pty::open();
    let config = scratch.write(
        "umbrad.toml",
        &format!(
            "{}[gps]\ndevice = \"{}\"\nbaud = 4800\n",
            scratch.bus_toml(),
            pty.path.display()
        ),
    );
    let _daemon = start_daemon(&config);
    let bus = BusConfig {
        domain: scratch.domain.clone(),
        root: scratch.dir.join("iox"),
        ..BusConfig::default()
    };
    let client = Client::connect(&bus, "quiet-test").expect("connect");
    let gps = client
        .subscribe_when_available::<GpsFix>(Duration::from_secs(10))
        .expect("subscribe");
    // Until the daemon has the port open, bytes would go nowhere.
    let until = Instant::now() + Duration::from_secs(10);
    while gps.latest().ok().flatten().is_none() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    let bytes = stream(log);
    let expected = last_epoch(&bytes);
    pty.send(&bytes);
    let sent = umbra_msg::mono_now_ns();
    // The newest sample once the line has been quiet for longer than any quiet rule.
    let mut newest = None;
    let until = Instant::now() + Duration::from_millis(1500);
    while Instant::now() < until {
        if let Ok(Some(fix)) = gps.next(Duration::from_millis(100)) {
            if fix.fix_mono_ns >= sent.saturating_sub(10_000_000_000) && fix.mode != 0 {
                newest = Some(fix);
            }
        }
    }
    (
        newest.unwrap_or_else(|| panic!("{name}: no fix published")),
        expected,
    )
}

#[test]
fn the_last_epoch_of_every_capture_is_published_when_the_line_goes_quiet() {
    let logs = captures();
    assert!(logs.len() >= 10, "{} captures", logs.len());
    let results: Vec<(String, GpsFix, Fix)> = std::thread::scope(|s| {
        let handles: Vec<_> = logs
            .chunks(logs.len().div_ceil(3))
            .map(|chunk| {
                s.spawn(move || {
                    chunk
                        .iter()
                        .map(|log| {
                            let (got, want) = run(log);
                            let name = log.file_stem().unwrap().to_string_lossy().into_owned();
                            (name, got, want)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("capture thread"))
            .collect()
    });
    for (name, got, want) in &results {
        let waited = got.header.mono_ns.saturating_sub(got.fix_mono_ns);
        eprintln!(
            "{name}: published {:.1} ms after the last byte arrived",
            waited as f64 / 1e6
        );
        assert_eq!(got.mode, want.mode, "{name}: mode");
        assert!(
            same(got.lat_deg, want.lat_deg),
            "{name}: lat {} vs {:?}",
            got.lat_deg,
            want.lat_deg
        );
        assert!(
            same(got.lon_deg, want.lon_deg),
            "{name}: lon {} vs {:?}",
            got.lon_deg,
            want.lon_deg
        );
        assert_eq!(
            got.header.utc_ns,
            want.utc_ns.unwrap_or(umbra_msg::UTC_UNKNOWN),
            "{name}: time"
        );
        // On its ender at once, or on silence: never past the quiet rule's ceiling, and never
        // as the stale republication of an older fix.
        assert!(waited <= QuietRule::CEILING_NS, "{name}: {waited} ns");
        assert_ne!(got.unusable_reason, umbra_msg::reason::STALE, "{name}");
    }
}
