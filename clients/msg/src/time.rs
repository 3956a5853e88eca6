//! Time formatting for bus times (no feature needed: text output shows times too), and the
//! civil-date arithmetic it rests on, which the daemon and the simulator use too.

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

/// Civil dates: the proleptic Gregorian calendar's (year, month, day) and days since
/// 1970-01-01, both ways (Howard Hinnant's algorithms, exact for every `i64` day count a year
/// fits in; see <https://howardhinnant.github.io/date_algorithms.html>).
/// Days since 1970-01-01 of the date `y`-`m`-`d` (month 1..=12, day from 1).
pub fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let (m, d) = (i64::from(m), i64::from(d));
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400; // year of era, [0, 399]
    let mp = (m + 9) % 12; // month from March, [0, 11]
    let doy = (153 * mp + 2) / 5 + d - 1; // day of year from March 1st, [0, 365]
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy; // day of era, [0, 146096]
    era * 146_097 + doe - 719_468
}

/// The date (year, month 1..=12, day from 1) of a day count since 1970-01-01: the inverse of
/// [`days_from_civil`].
pub fn civil_from_days(days: i64) -> (i64, u32, u32) {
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

    #[test]
    fn day_counts_of_known_dates() {
        assert_eq!(days_from_civil(1970, 1, 1), 0);
        assert_eq!(days_from_civil(2000, 3, 1), 11_017);
        assert_eq!(days_from_civil(1969, 12, 31), -1);
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(-1), (1969, 12, 31));
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
        assert_eq!(civil_from_days(2_932_896), (9999, 12, 31));
    }

    #[test]
    fn dates_and_day_counts_are_inverses() {
        for day in [-1, 0, 365, 10_957, 20_619, 36_524] {
            let (y, m, d) = civil_from_days(day);
            assert_eq!(days_from_civil(y, m, d), day);
        }
    }

    #[test]
    fn day_counts_match_a_day_by_day_walk() {
        let leap = |y: i64| (y % 4 == 0 && y % 100 != 0) || y % 400 == 0;
        let in_month = |y, m| match m {
            2 if leap(y) => 29,
            2 => 28,
            4 | 6 | 9 | 11 => 30,
            _ => 31,
        };
        let (mut y, mut m, mut d) = (1896, 1, 1);
        let mut days = days_from_civil(y, m, d);
        while y < 2104 {
            assert_eq!(civil_from_days(days), (y, m, d), "day {days}");
            assert_eq!(days_from_civil(y, m, d), days);
            days += 1;
            d += 1;
            if d > in_month(y, m) {
                (d, m) = (1, m + 1);
                if m > 12 {
                    (m, y) = (1, y + 1);
                }
            }
        }
    }
}
