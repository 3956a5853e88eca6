//! Prints how our decoding of the recorded receiver logs agrees with gpsd's, per log.
//!
//! `cargo run -p umbrad --example conformance`

use std::path::Path;

use umbrad::gps::conformance::{format_disagreements, format_table, replay_log, LogReport, LOGS};

fn main() -> Result<(), String> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/gpsd-nmea");
    let read = |file: String| {
        std::fs::read(dir.join(&file)).map_err(|e| format!("{}: {e}", dir.join(&file).display()))
    };
    let text = |file: String| read(file).map(|b| String::from_utf8_lossy(&b).into_owned());
    let mut reports: Vec<LogReport> = Vec::new();
    for name in LOGS {
        let log = read(format!("{name}.log"))?;
        let csv = text(format!("{name}.expected.csv"))?;
        let chk = text(format!("{name}.log.chk"))?;
        reports.push(replay_log(name, &log, &csv, &chk)?);
    }
    print!("{}", format_table(&reports));
    println!();
    print!("{}", format_disagreements(&reports));
    Ok(())
}
