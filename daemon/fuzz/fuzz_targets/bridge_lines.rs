//! Fuzz target: the pulse-width bridge codec on arbitrary bytes cut into arbitrary chunks, and
//! the line parser against its encoder.
//!
//! The first byte picks the chunk size. Checks, besides "never panics": readings come only
//! from configured sensors and lie within their model's range, every framed line lands in
//! exactly one counter, every byte is counted, the chunking does not change what comes out,
//! and any line the parser accepts encodes back to a line that parses the same.

#![no_main]

use libfuzzer_sys::fuzz_target;
use umbrad::sonar::bridge::{encode_line, parse_line, BridgeDecoder, MAX_LINE_LEN};
use umbrad::sonar::model::{HC_SR04, LV_MAXSONAR_EZ};
use umbrad::sonar::{BridgeMessage, Echo, MAX_SENSORS};

fn decode(bytes: &[u8], chunk: usize) -> Vec<String> {
    let mut models = [None; MAX_SENSORS];
    models[0] = Some(LV_MAXSONAR_EZ);
    models[1] = Some(LV_MAXSONAR_EZ);
    models[2] = Some(HC_SR04);
    models[3] = Some(LV_MAXSONAR_EZ);
    let mut d = BridgeDecoder::new(models);
    let mut out = Vec::new();
    let mut lines = 0u64;
    for c in bytes.chunks(chunk) {
        d.push(c, 0, |m| {
            if let Ok(BridgeMessage::Reading(r)) = &m {
                let model = models[usize::from(r.sensor)].unwrap_or(LV_MAXSONAR_EZ);
                assert!(r.sensor < 4 && r.cycle.is_some());
                if let Echo::Range { range_m, .. } = r.echo {
                    assert!(range_m.is_finite());
                    assert!(range_m >= 0.5 * model.min_range_m());
                    assert!(range_m <= 1.5 * model.max_reading() * model.unit.metres());
                }
            }
            lines += 1;
            out.push(format!("{m:?}"));
        });
    }
    if let Some(e) = d.finish() {
        lines += 1;
        out.push(format!("{e:?}"));
    }
    let s = d.stats();
    assert_eq!(s.bytes, bytes.len() as u64);
    let counted = s.readings_good
        + s.no_pulse
        + s.cycle_starts
        + s.status_lines
        + s.checksum_failures
        + s.malformed
        + s.overlong
        + s.unknown_sensor
        + s.out_of_range
        + s.noise;
    assert_eq!(counted, lines);
    out
}

fuzz_target!(|data: &[u8]| {
    if let Ok(line) = parse_line(data) {
        let mut buf = [0u8; MAX_LINE_LEN + 2];
        let n = encode_line(&line, &mut buf);
        assert!(n >= 2 && buf[n - 2..n] == *b"\r\n");
        assert_eq!(parse_line(&buf[..n - 2]), Ok(line));
    }
    let Some((&selector, rest)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(selector) + 1;
    assert_eq!(decode(rest, rest.len().max(1)), decode(rest, chunk));
});
