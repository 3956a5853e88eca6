//! Civil dates: the proleptic Gregorian calendar's (year, month, day) and days since
//! 1970-01-01, both ways (Howard Hinnant's algorithms, exact for every `i64` day count a year
//! fits in; see <https://howardhinnant.github.io/date_algorithms.html>).
//!
//! Pure: no I/O, no clock; a leaf. The arithmetic lives in `umbra-msg`, which formats bus
//! times with it and which every part of umbra already depends on.

pub use umbra_msg::time::{civil_from_days, days_from_civil};
