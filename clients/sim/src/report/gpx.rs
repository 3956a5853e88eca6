//! The true track of a run as GPX 1.1, for map tools and for loading back as a route.

use std::fmt::Write as _;

use umbrad::sim_api::civil::civil_from_days;
use umbrad::sim_api::geo::{Enu, EnuFrame, Geodetic};

use super::{xml_escape, Track};

/// The least time between two points of the GPX track, s.
pub const GPX_MIN_INTERVAL_S: f64 = 0.5;

/// Slack on [`GPX_MIN_INTERVAL_S`] for sample times that are sums of float steps, s.
const INTERVAL_SLACK_S: f64 = 1e-6;

/// The true track of `track` as a GPX 1.1 document with one `<trk>` named `name` of one
/// `<trkseg>`: the first sample, then each sample at least [`GPX_MIN_INTERVAL_S`] after the
/// last one kept (samples with a time or position that is not finite are left out). Positions
/// are the ENU truth (on the ground plane, up 0) in the tangent frame at `datum`, as WGS84
/// latitude and longitude to 1e-9° (0.1 mm or better); each point's `<time>` is
/// `utc_start_unix_s` plus its sample time, UTC, to the millisecond. No elevation: the
/// truth is horizontal.
pub fn gpx(datum: Geodetic, track: &Track, name: &str, utc_start_unix_s: i64) -> String {
    let frame = EnuFrame::new(datum);
    let name = xml_escape(name);
    let start_ms = utc_start_unix_s.saturating_mul(1000);
    let mut out = String::new();
    out.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    out.push_str(
        "<gpx version=\"1.1\" creator=\"umbra-sim\" xmlns=\"http://www.topografix.com/GPX/1/1\">\n",
    );
    let _ = writeln!(
        out,
        "  <metadata><name>{name}</name><time>{}</time></metadata>",
        utc_iso8601_ms(start_ms)
    );
    let _ = writeln!(out, "  <trk>\n    <name>{name}</name>\n    <trkseg>");
    let mut last_t: Option<f64> = None;
    for s in &track.samples {
        if !(s.t_s.is_finite() && s.truth[0].is_finite() && s.truth[1].is_finite()) {
            continue;
        }
        if last_t.is_some_and(|t| s.t_s - t < GPX_MIN_INTERVAL_S - INTERVAL_SLACK_S) {
            continue;
        }
        last_t = Some(s.t_s);
        let p = frame.to_geodetic(Enu {
            e: s.truth[0],
            n: s.truth[1],
            u: 0.0,
        });
        let time_ms = start_ms.saturating_add((s.t_s * 1000.0).round() as i64);
        let _ = writeln!(
            out,
            "      <trkpt lat=\"{:.9}\" lon=\"{:.9}\"><time>{}</time></trkpt>",
            p.lat_deg,
            p.lon_deg,
            utc_iso8601_ms(time_ms)
        );
    }
    out.push_str("    </trkseg>\n  </trk>\n</gpx>\n");
    out
}

/// Milliseconds since the Unix epoch as ISO 8601 UTC, `1970-01-01T00:00:00.000Z` (proleptic
/// Gregorian calendar; years before 1 or after 9999 are written as they come).
pub(crate) fn utc_iso8601_ms(unix_ms: i64) -> String {
    let days = unix_ms.div_euclid(86_400_000);
    let ms_of_day = unix_ms.rem_euclid(86_400_000);
    let (year, month, day) = civil_from_days(days);
    let (h, m, s, ms) = (
        ms_of_day / 3_600_000,
        ms_of_day / 60_000 % 60,
        ms_of_day / 1000 % 60,
        ms_of_day % 1000,
    );
    format!("{year:04}-{month:02}-{day:02}T{h:02}:{m:02}:{s:02}.{ms:03}Z")
}
