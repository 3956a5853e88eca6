//! Replays the gpsd regression captures (tests/data/gpsd-nmea) through the decoder and the
//! epoch assembler and compares every epoch with gpsd's last TPV report of it.

use std::path::Path;

use umbrad::gps::conformance::{
    format_disagreements, format_table, replay_log, LogReport, KNOWN_DISAGREEMENTS, LOGS,
};

fn replay_all() -> Vec<LogReport> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/gpsd-nmea");
    let read = |file: String| match std::fs::read(dir.join(&file)) {
        Ok(b) => b,
        Err(e) => panic!("{}: {e}", dir.join(&file).display()),
    };
    let text = |file: String| String::from_utf8_lossy(&read(file)).into_owned();
    LOGS.iter()
        .map(|name| {
            let log = read(format!("{name}.log"));
            let csv = text(format!("{name}.expected.csv"));
            let chk = text(format!("{name}.log.chk"));
            match replay_log(name, &log, &csv, &chk) {
                Ok(r) => r,
                Err(e) => panic!("{name}: {e}"),
            }
        })
        .collect()
}

#[test]
fn agreement_with_gpsd_is_at_least_98_percent_overall() {
    let reports = replay_all();
    let compared: usize = reports.iter().map(|r| r.compared).sum();
    let agreeing: usize = reports.iter().map(|r| r.agreeing).sum();
    let pct = 100.0 * agreeing as f64 / compared as f64;
    assert!(
        compared >= 230,
        "only {compared} epochs compared\n{}",
        format_table(&reports)
    );
    assert!(
        pct >= 98.0,
        "{pct:.2}% agreement\n{}",
        format_table(&reports)
    );
}

/// Per log, 98% unless the log's disagreements are all known. Two logs cannot reach it, for
/// reasons on gpsd's side (see `KNOWN_DISAGREEMENTS`): eXplorist210 (2 of 4 epochs: gpsd's
/// $PMGNST bug) and mtk-3301 (1 of 11: gpsd's last report of the epoch precedes its RMC).
#[test]
fn agreement_per_log() {
    let reports = replay_all();
    for r in &reports {
        let explained = r.disagreements.iter().all(|d| {
            KNOWN_DISAGREEMENTS
                .iter()
                .any(|k| k.log == d.log && k.epoch == d.epoch && k.field == d.field)
        });
        assert!(
            r.percent() >= 98.0 || explained,
            "{}: {:.2}%\n{}",
            r.name,
            r.percent(),
            format_disagreements(&reports)
        );
        assert!(r.compared > 0, "{}: nothing compared", r.name);
    }
    let below: Vec<&str> = reports
        .iter()
        .filter(|r| r.percent() < 98.0)
        .map(|r| r.name.as_str())
        .collect();
    assert_eq!(below, ["eXplorist210", "mtk-3301"]);
}

#[test]
fn disagreements_are_exactly_the_known_ones() {
    let reports = replay_all();
    let measured: Vec<(String, String, &str)> = reports
        .iter()
        .flat_map(|r| &r.disagreements)
        .map(|d| (d.log.clone(), d.epoch.clone(), d.field))
        .collect();
    let known: Vec<(String, String, &str)> = KNOWN_DISAGREEMENTS
        .iter()
        .map(|k| (k.log.to_string(), k.epoch.to_string(), k.field))
        .collect();
    assert_eq!(measured, known, "\n{}", format_disagreements(&reports));
}

#[test]
fn codec_counters_match_the_corpus() {
    let reports = replay_all();
    let get = |name: &str| match reports.iter().find(|r| r.name == name) {
        Some(r) => r.stats,
        None => panic!("no report for {name}"),
    };
    // The ANSI escape bytes spliced into one GSA.
    assert_eq!(get("et-332").malformed, 1);
    // $POLYN has no checksum; $PMTKCHN channel status exceeds the sentence limit.
    assert_eq!(get("mtk-3301").checksum_failures, 3);
    assert_eq!(get("mtk-3301").overlong, 11);
    // One truncated checksum.
    assert_eq!(get("garmin48").checksum_failures, 1);
    // We accept exactly the sentences gpsd accepted, except the overlong ones gpsd takes.
    for r in &reports {
        let s = r.stats;
        assert_eq!(
            (s.sentences_good + s.ignored + s.overlong) as usize,
            r.gpsd_echoed,
            "{}",
            r.name
        );
    }
}

#[test]
fn fixes_carry_utc_when_the_date_is_known() {
    let reports = replay_all();
    let Some(et) = reports.iter().find(|r| r.name == "et-332") else {
        panic!("et-332 missing")
    };
    let Some(first) = et.fixes.first() else {
        panic!("no fixes")
    };
    // 2010-04-23T15:33:47Z (ZDA and RMC)
    assert_eq!(first.utc_ns, Some(1_272_036_827_000_000_000));
    assert_eq!(first.mode, 3);
    assert_eq!(first.sats_used, Some(9));
}
