//! Time formatting for bus times (no feature needed: text output shows times too).

use crate::UTC_UNKNOWN;

/// `utc_ns` (ns since the Unix epoch) as ISO 8601 UTC with milliseconds,
/// e.g. `2020-07-11T22:37:45.000Z`; `None` for [`UTC_UNKNOWN`]. Sub-millisecond digits are cut,
/// not rounded, so a time never shows a second that has not begun yet.
pub fn iso8601_utc_ms(utc_ns: i64) -> Option<String> {
    if utc_ns == UTC_UNKNOWN {
        return None;
    }
    let secs = utc_ns.div_euclid(1_000_000_000);
    let ms = utc_ns.rem_euclid(1_000_000_000) / 1_000_000;
    let (year, month, day) = civil_from_days(secs.div_euclid(86_400));
    let second_of_day = secs.rem_euclid(86_400);
    Some(format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{ms:03}Z",
        second_of_day / 3600,
        second_of_day % 3600 / 60,
        second_of_day % 60
    ))
}

/// Howard Hinnant's `civil_from_days`: the proleptic Gregorian (year, month, day) of a day
/// count since 1970-01-01. Exact for every i64 nanosecond time (years 1677..=2262), and far
/// beyond; see <https://howardhinnant.github.io/date_algorithms.html#civil_from_days>.
fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097); // day of era, [0, 146096]
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365; // year of era, [0, 399]
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100); // day of year from March 1st, [0, 365]
    let mp = (5 * doy + 2) / 153; // month from March, [0, 11]
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32; // [1, 31]
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32; // [1, 12]
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month, day)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SEC: u64 = 1_000_000_000;

    #[test]
    fn iso_times() {
        assert_eq!(iso8601_utc_ms(UTC_UNKNOWN), None);
        assert_eq!(iso8601_utc_ms(0).unwrap(), "1970-01-01T00:00:00.000Z");
        assert_eq!(
            iso8601_utc_ms(1_594_507_065_123_999_999).unwrap(),
            "2020-07-11T22:37:45.123Z"
        );
        assert_eq!(iso8601_utc_ms(-1).unwrap(), "1969-12-31T23:59:59.999Z");
        // Leap days, centuries and the ends of the i64 range.
        assert_eq!(
            iso8601_utc_ms(951_782_400 * SEC as i64).unwrap(),
            "2000-02-29T00:00:00.000Z"
        );
        assert_eq!(
            iso8601_utc_ms(4_107_542_399 * SEC as i64).unwrap(),
            "2100-02-28T23:59:59.000Z"
        );
        assert_eq!(
            iso8601_utc_ms(4_107_542_400 * SEC as i64).unwrap(),
            "2100-03-01T00:00:00.000Z"
        );
        assert_eq!(
            iso8601_utc_ms(i64::MAX).unwrap(),
            "2262-04-11T23:47:16.854Z"
        );
        assert_eq!(
            iso8601_utc_ms(i64::MIN + 1).unwrap(),
            "1677-09-21T00:12:43.145Z"
        );
    }

    #[test]
    fn civil_from_days_matches_a_day_by_day_walk() {
        let days_in = |y: i64, m: u32| match m {
            2 if (y % 4 == 0 && y % 100 != 0) || y % 400 == 0 => 29,
            2 => 28,
            4 | 6 | 9 | 11 => 30,
            _ => 31,
        };
        let (mut y, mut m, mut d) = (1600, 1, 1);
        let start = -135_140; // 1600-01-01
        for days in start..start + 300_000 {
            assert_eq!(civil_from_days(days), (y, m, d), "day {days}");
            d += 1;
            if d > days_in(y, m) {
                d = 1;
                m += 1;
                if m > 12 {
                    m = 1;
                    y += 1;
                }
            }
        }
    }
}
