//! Replay of recorded receiver logs against gpsd's decoding of the same logs.
//!
//! Pure: no I/O, no clock; the caller reads the files and passes their contents. Used by the
//! conformance test (which asserts the agreement and the exact list of known disagreements)
//! and by the `conformance` example (which prints the table).
//!
//! A log is decoded with [`Decoder`] and [`EpochAssembler`], using each sentence's position in
//! the stream as its arrival time. gpsd's TPV reports (NAME.expected.csv) name the sentence
//! that triggered them; the sentences gpsd echoed (NAME.log.chk) are matched to ours by their
//! text, so every TPV lands in one of our epochs. Each epoch is compared with the last TPV
//! gpsd emitted inside it: mode and time of day exactly (1 ms), latitude and longitude within
//! [`LATLON_TOL_DEG`], altitude within [`ALT_TOL_M`], speed within [`SPEED_TOL_MPS`] and track
//! within [`TRACK_TOL_DEG`] (gpsd prints 3 and 4 decimals). A field one side has and the other
//! lacks is a disagreement, except a speed or track gpsd computed itself from successive
//! positions in an epoch where no sentence carried one (gpsd's "derived" velocity): those are
//! counted as `derived_skipped`, not compared.

use std::fmt::Write as _;

use super::epoch::{EpochAssembler, Fix};
use super::nmea::{CodecStats, DecodeError, Decoder, Sentence};

/// Latitude/longitude tolerance, degrees (about 0.1 m).
pub const LATLON_TOL_DEG: f64 = 1e-6;
/// Altitude tolerance, metres.
pub const ALT_TOL_M: f64 = 1e-3;
/// Speed tolerance, m/s (gpsd prints 3 decimals).
pub const SPEED_TOL_MPS: f64 = 1e-3;
/// Track tolerance, degrees.
pub const TRACK_TOL_DEG: f64 = 1e-3;

/// One TPV row of NAME.expected.csv.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpectedTpv {
    /// Time of day from the ISO time, ms since midnight.
    pub time_of_day_ms: Option<u32>,
    /// TPV mode.
    pub mode: u8,
    /// Latitude, degrees.
    pub lat: Option<f64>,
    /// Longitude, degrees.
    pub lon: Option<f64>,
    /// Altitude MSL, metres.
    pub alt: Option<f64>,
    /// Speed, m/s.
    pub speed: Option<f64>,
    /// Track, degrees true.
    pub track: Option<f64>,
    /// 1-based index among the sentences echoed in the .chk.
    pub sentence_no: usize,
    /// That sentence's address.
    pub trigger: String,
}

/// A field on which an epoch and gpsd differ.
#[derive(Debug, Clone, PartialEq)]
pub struct Disagreement {
    /// Log name.
    pub log: String,
    /// The epoch: its time of day `hh:mm:ss.sss`, or `#n` (our sentence index) without time.
    pub epoch: String,
    /// `mode`, `time`, `lat`, `lon`, `alt`, `speed` or `track`.
    pub field: &'static str,
    /// Our value (`-` for none).
    pub ours: String,
    /// gpsd's value (`-` for none).
    pub gpsd: String,
}

/// A disagreement that is understood, with why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KnownDisagreement {
    /// Log name.
    pub log: &'static str,
    /// Epoch label as in [`Disagreement::epoch`].
    pub epoch: &'static str,
    /// Field.
    pub field: &'static str,
    /// Why we differ from gpsd.
    pub reason: &'static str,
}

/// Every disagreement with gpsd on the shipped corpus, and why. The conformance test fails if
/// the measured list differs, so a change in behaviour shows up here.
const PMGNST_BUG: &str = "gpsd bug: processPMGNST reads the fix mode from field 3 (the fix flag 'T', atoi gives 0) and the fix flag from field 4 (a battery figure), so every $PMGNST forces no fix and gpsd's last TPV of the epoch (at PMGNST) is mode 1 without position; the receiver's own PMGNST says mode 3 with flag T, and its GGA, RMC and GSA say 3D";
const MTK_LATE_RMC: &str = "gpsd emitted its last TPV of this epoch at the GGA (2D: 3 satellites used); the RMC that follows raises gpsd's mode to 3D because an altitude is known, as it raises ours, but gpsd reports that only in the next epoch";

pub const KNOWN_DISAGREEMENTS: &[KnownDisagreement] = &[
    KnownDisagreement {
        log: "eXplorist210",
        epoch: "20:06:20.300",
        field: "mode",
        reason: PMGNST_BUG,
    },
    KnownDisagreement {
        log: "eXplorist210",
        epoch: "20:06:20.300",
        field: "lat",
        reason: PMGNST_BUG,
    },
    KnownDisagreement {
        log: "eXplorist210",
        epoch: "20:06:20.300",
        field: "lon",
        reason: PMGNST_BUG,
    },
    KnownDisagreement {
        log: "eXplorist210",
        epoch: "20:06:20.300",
        field: "alt",
        reason: PMGNST_BUG,
    },
    KnownDisagreement {
        log: "eXplorist210",
        epoch: "20:06:20.300",
        field: "speed",
        reason: PMGNST_BUG,
    },
    KnownDisagreement {
        log: "eXplorist210",
        epoch: "20:06:20.300",
        field: "track",
        reason: PMGNST_BUG,
    },
    KnownDisagreement {
        log: "eXplorist210",
        epoch: "20:06:22.310",
        field: "mode",
        reason: PMGNST_BUG,
    },
    KnownDisagreement {
        log: "eXplorist210",
        epoch: "20:06:22.310",
        field: "lat",
        reason: PMGNST_BUG,
    },
    KnownDisagreement {
        log: "eXplorist210",
        epoch: "20:06:22.310",
        field: "lon",
        reason: PMGNST_BUG,
    },
    KnownDisagreement {
        log: "eXplorist210",
        epoch: "20:06:22.310",
        field: "alt",
        reason: PMGNST_BUG,
    },
    KnownDisagreement {
        log: "eXplorist210",
        epoch: "20:06:22.310",
        field: "speed",
        reason: PMGNST_BUG,
    },
    KnownDisagreement {
        log: "eXplorist210",
        epoch: "20:06:22.310",
        field: "track",
        reason: PMGNST_BUG,
    },
    KnownDisagreement {
        log: "mtk-3301",
        epoch: "08:14:36.000",
        field: "mode",
        reason: MTK_LATE_RMC,
    },
];

/// The result of replaying one log.
#[derive(Debug, Clone, Default)]
pub struct LogReport {
    /// Log name.
    pub name: String,
    /// Epochs we emitted.
    pub epochs: usize,
    /// Epochs that contain at least one gpsd TPV (the compared ones).
    pub compared: usize,
    /// Compared epochs on which every field agrees.
    pub agreeing: usize,
    /// Speed/track values gpsd derived from positions, not compared.
    pub derived_skipped: usize,
    /// Speed/track values only sentences after gpsd's last report of the epoch carry (so that
    /// report cannot show them), not compared.
    pub late_skipped: usize,
    /// Fields that differ.
    pub disagreements: Vec<Disagreement>,
    /// Codec counters after the log.
    pub stats: CodecStats,
    /// Sentences gpsd echoed in the .chk (the ones it accepted).
    pub gpsd_echoed: usize,
    /// Our fixes, in order.
    pub fixes: Vec<Fix>,
}

impl LogReport {
    /// Agreeing share of the compared epochs, percent.
    pub fn percent(&self) -> f64 {
        percent(self.agreeing, self.compared)
    }
}

fn percent(a: usize, n: usize) -> f64 {
    if n == 0 {
        100.0
    } else {
        100.0 * a as f64 / n as f64
    }
}

fn parse_iso_time_of_day(s: &str) -> Result<Option<u32>, String> {
    if s.is_empty() {
        return Ok(None);
    }
    // 2009-12-05T13:56:51.997Z
    let t = s
        .split_once('T')
        .map(|(_, t)| t.trim_end_matches('Z'))
        .ok_or_else(|| format!("bad time {s:?}"))?;
    let mut parts = t.split(':');
    let (h, m, sec) = (parts.next(), parts.next(), parts.next());
    let (Some(h), Some(m), Some(sec)) = (h, m, sec) else {
        return Err(format!("bad time {s:?}"));
    };
    let h: u32 = h.parse().map_err(|_| format!("bad hour in {s:?}"))?;
    let m: u32 = m.parse().map_err(|_| format!("bad minute in {s:?}"))?;
    let sec: f64 = sec.parse().map_err(|_| format!("bad second in {s:?}"))?;
    Ok(Some(
        (h * 3600 + m * 60) * 1000 + (sec * 1000.0).round() as u32,
    ))
}

fn opt_f64(s: &str) -> Result<Option<f64>, String> {
    if s.is_empty() {
        Ok(None)
    } else {
        s.parse().map(Some).map_err(|_| format!("bad number {s:?}"))
    }
}

/// Parses NAME.expected.csv.
pub fn parse_expected(csv: &str) -> Result<Vec<ExpectedTpv>, String> {
    let mut rows = Vec::new();
    for (n, line) in csv.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let c: Vec<&str> = line.split(',').collect();
        if c.len() < 11 {
            return Err(format!("line {}: {} columns, want 11", n + 1, c.len()));
        }
        let ctx = |e: String| format!("line {}: {e}", n + 1);
        rows.push(ExpectedTpv {
            time_of_day_ms: parse_iso_time_of_day(c[0]).map_err(ctx)?,
            mode: c[1]
                .parse()
                .map_err(|_| ctx(format!("bad mode {:?}", c[1])))?,
            lat: opt_f64(c[2]).map_err(ctx)?,
            lon: opt_f64(c[3]).map_err(ctx)?,
            alt: opt_f64(c[4]).map_err(ctx)?,
            speed: opt_f64(c[5]).map_err(ctx)?,
            track: opt_f64(c[6]).map_err(ctx)?,
            sentence_no: c[9]
                .parse()
                .map_err(|_| ctx(format!("bad sentence_no {:?}", c[9])))?,
            trigger: c[10].to_string(),
        });
    }
    Ok(rows)
}

/// Formats a time of day as `hh:mm:ss.sss`.
pub fn format_time_of_day(ms: u32) -> String {
    format!(
        "{:02}:{:02}:{:02}.{:03}",
        ms / 3_600_000,
        ms / 60_000 % 60,
        ms / 1000 % 60,
        ms % 1000
    )
}

fn show(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_string(), |v| format!("{v:.9}"))
}

/// What one of our accepted sentences offers the comparison.
struct Frame {
    text: Vec<u8>,
    other: bool,
    speed: bool,
    track: bool,
}

/// Replays one log (its bytes, its .expected.csv and .log.chk texts).
pub fn replay_log(
    name: &str,
    log: &[u8],
    expected_csv: &str,
    chk: &str,
) -> Result<LogReport, String> {
    let expected = parse_expected(expected_csv)?;
    // gpsd's test harness drops comment lines; so do we.
    let mut input = Vec::with_capacity(log.len());
    for line in log.split_inclusive(|&b| b == b'\n') {
        if !line.starts_with(b"#") {
            input.extend_from_slice(line);
        }
    }

    let mut decoder = Decoder::new();
    let mut assembler = EpochAssembler::new();
    let mut frames: Vec<Frame> = Vec::new();
    let mut fixes: Vec<Fix> = Vec::new();
    decoder.push(&input, |d| {
        let accepted = match &d.result {
            Ok(_) => true,
            Err(DecodeError::Parse(p)) => !p.is_checksum(),
            Err(DecodeError::Frame(_)) => false,
        };
        if !accepted {
            return;
        }
        let (speed, track) = match &d.result {
            Ok(Sentence::Rmc(r)) => (r.speed_kn.is_some(), r.course_true_deg.is_some()),
            Ok(Sentence::Vtg(v)) => (
                v.speed_kn.is_some() || v.speed_kmh.is_some(),
                v.course_true_deg.is_some(),
            ),
            _ => (false, false),
        };
        frames.push(Frame {
            text: d.raw.to_vec(),
            other: matches!(&d.result, Ok(s) if s.is_other()),
            speed,
            track,
        });
        let mono = frames.len() as u64; // 1-based position in the stream
        if let Ok(s) = &d.result {
            assembler.push(s, mono, &mut |f| fixes.push(f));
        }
    });
    decoder.finish(|_| {});
    assembler.flush(&mut |f| fixes.push(f));

    // Match gpsd's echoed sentences to ours: gpsd sentence n -> our 1-based frame index.
    let echoed: Vec<&str> = chk
        .lines()
        .filter(|l| l.starts_with('$') || l.starts_with('!'))
        .map(|l| l.trim_end_matches('\r'))
        .collect();
    let mut gpsd_to_ours: Vec<Option<usize>> = vec![None; echoed.len() + 1];
    let mut next = 0usize;
    for (j, e) in echoed.iter().enumerate() {
        let window = frames.iter().enumerate().skip(next).take(8);
        if let Some((i, _)) = window.into_iter().find(|(_, f)| f.text == e.as_bytes()) {
            gpsd_to_ours[j + 1] = Some(i + 1);
            next = i + 1;
        }
    }

    let mut report = LogReport {
        name: name.to_string(),
        epochs: fixes.len(),
        stats: decoder.stats(),
        gpsd_echoed: echoed.len(),
        ..LogReport::default()
    };
    // Epoch spans in our frame indices: (start, end]. An epoch also owns the unsupported
    // sentences right after its last sentence (they carry nothing, but gpsd reports on them),
    // and a reopened epoch (same time again) supersedes the fix emitted at its premature ender.
    let mut spans: Vec<(u64, u64, Fix)> = Vec::new();
    for fix in &fixes {
        let mut end = fix.mono_ns;
        while frames.get(end as usize).is_some_and(|f| f.other) {
            end += 1;
        }
        match spans.last_mut() {
            Some(last)
                if !fix.frozen
                    && fix.time_of_day_ms.is_some()
                    && fix.time_of_day_ms == last.2.time_of_day_ms =>
            {
                last.1 = end.max(last.1);
                last.2 = *fix;
            }
            _ => {
                let start = spans.last().map_or(0, |s| s.1);
                spans.push((start, end.max(start), *fix));
            }
        }
    }
    for (start, end, fix) in &spans {
        let (start, end, fix) = (*start, *end, fix);
        let in_epoch = |row: &&ExpectedTpv| {
            gpsd_to_ours
                .get(row.sentence_no)
                .copied()
                .flatten()
                .is_some_and(|i| (i as u64) > start && (i as u64) <= end)
        };
        let Some(row) = expected.iter().rev().find(in_epoch) else {
            continue;
        };
        report.compared += 1;
        let epoch = fix
            .time_of_day_ms
            .map_or_else(|| format!("#{}", start + 1), format_time_of_day);
        let frames_in = &frames[start as usize..end as usize];
        let mut diffs: Vec<Disagreement> = Vec::new();
        let mut diff = |field: &'static str, ours: String, gpsd: String| {
            diffs.push(Disagreement {
                log: name.to_string(),
                epoch: epoch.clone(),
                field,
                ours,
                gpsd,
            });
        };

        if fix.mode != row.mode {
            diff("mode", fix.mode.to_string(), row.mode.to_string());
        }
        if let (Some(a), Some(b)) = (fix.time_of_day_ms, row.time_of_day_ms) {
            if a.abs_diff(b) > 1 {
                diff("time", format_time_of_day(a), format_time_of_day(b));
            }
        }
        let mut cmp =
            |field: &'static str, ours: Option<f64>, gpsd: Option<f64>, tol: f64| -> bool {
                let same = match (ours, gpsd) {
                    (Some(a), Some(b)) => (a - b).abs() <= tol,
                    (None, None) => true,
                    _ => false,
                };
                if !same {
                    diff(field, show(ours), show(gpsd));
                }
                same
            };
        cmp("lat", fix.lat_deg, row.lat, LATLON_TOL_DEG);
        cmp("lon", fix.lon_deg, row.lon, LATLON_TOL_DEG);
        cmp("alt", fix.alt_msl_m, row.alt, ALT_TOL_M);
        // Our frame index of gpsd's last report in this epoch.
        let row_at = gpsd_to_ours[row.sentence_no].unwrap_or(0) as u64;
        let reported_by = |want: fn(&Frame) -> bool| {
            frames_in.iter().any(want).then(|| {
                frames_in
                    .iter()
                    .enumerate()
                    .any(|(k, f)| want(f) && start + 1 + k as u64 <= row_at)
            })
        };
        for (field, ours, gpsd, tol, want) in [
            (
                "speed",
                fix.speed_mps,
                row.speed,
                SPEED_TOL_MPS,
                (|f: &Frame| f.speed) as fn(&Frame) -> bool,
            ),
            (
                "track",
                fix.track_deg,
                row.track,
                TRACK_TOL_DEG,
                |f: &Frame| f.track,
            ),
        ] {
            match reported_by(want) {
                // No sentence of the epoch carries it: gpsd computed it from positions.
                None if ours.is_none() && gpsd.is_some() => report.derived_skipped += 1,
                // Only sentences after gpsd's last report of the epoch carry it.
                Some(false) if gpsd.is_none() => report.late_skipped += 1,
                _ => {
                    cmp(field, ours, gpsd, tol);
                }
            }
        }
        if diffs.is_empty() {
            report.agreeing += 1;
        }
        report.disagreements.extend(diffs);
    }
    report.fixes = fixes;
    Ok(report)
}

/// The agreement table: one line per log and a total.
pub fn format_table(reports: &[LogReport]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<20} {:>6} {:>8} {:>8} {:>7} {:>7} {:>5} {:>5} {:>7} {:>5} {:>5} {:>8}",
        "log",
        "epochs",
        "compared",
        "agreeing",
        "%",
        "derived",
        "late",
        "good",
        "ignored",
        "cksum",
        "malf",
        "overlong"
    );
    let (mut e, mut c, mut a, mut d, mut l) = (0, 0, 0, 0, 0);
    for r in reports {
        let _ = writeln!(
            s,
            "{:<20} {:>6} {:>8} {:>8} {:>7.2} {:>7} {:>5} {:>5} {:>7} {:>5} {:>5} {:>8}",
            r.name,
            r.epochs,
            r.compared,
            r.agreeing,
            r.percent(),
            r.derived_skipped,
            r.late_skipped,
            r.stats.sentences_good,
            r.stats.ignored,
            r.stats.checksum_failures,
            r.stats.malformed,
            r.stats.overlong
        );
        e += r.epochs;
        c += r.compared;
        a += r.agreeing;
        d += r.derived_skipped;
        l += r.late_skipped;
    }
    let _ = writeln!(
        s,
        "{:<20} {:>6} {:>8} {:>8} {:>7.2} {:>7} {:>5}",
        "TOTAL",
        e,
        c,
        a,
        percent(a, c),
        d,
        l
    );
    s
}

/// The disagreements, one per line, with the reason when known.
pub fn format_disagreements(reports: &[LogReport]) -> String {
    let mut s = String::new();
    for d in reports.iter().flat_map(|r| &r.disagreements) {
        let reason = KNOWN_DISAGREEMENTS
            .iter()
            .find(|k| k.log == d.log && k.epoch == d.epoch && k.field == d.field)
            .map_or("UNEXPLAINED", |k| k.reason);
        let _ = writeln!(
            s,
            "{} {} {}: ours {} gpsd {} -- {}",
            d.log, d.epoch, d.field, d.ours, d.gpsd, reason
        );
    }
    s
}

/// Names of the logs in the corpus.
pub const LOGS: &[&str] = &[
    "GPSmap-76S",
    "beidou-bd",
    "ch-4711",
    "eXplorist210",
    "et-332",
    "foretrex-201",
    "garmin-geko201",
    "garmin25lp",
    "garmin48",
    "holux-gm-210",
    "motorola-t805",
    "mtk-3301",
    "telit-pls83-w",
    "ublox-neo-m9n-nmea",
];
