//! Fuzz target: the MaxBotix serial codec on arbitrary bytes cut into arbitrary chunks.
//!
//! The first byte picks the model (LV inches or HRLV millimetres) and the chunk size. Checks,
//! besides "never panics": every reading is within its model's range and carries its sensor
//! id, every attempt lands in exactly one counter, every byte is counted, and the chunking
//! does not change what comes out.

#![no_main]

use libfuzzer_sys::fuzz_target;
use umbrad::sonar::maxbotix::{SerialDecoder, SerialError};
use umbrad::sonar::model::{HRLV_MAXSONAR_EZ, LV_MAXSONAR_EZ};
use umbrad::sonar::Reading;

fn decode(
    model: umbrad::sonar::ModelSpec,
    bytes: &[u8],
    chunk: usize,
) -> (Vec<Result<Option<u32>, SerialError>>, u64) {
    let Ok(mut d) = SerialDecoder::new(3, model) else {
        return (Vec::new(), 0);
    };
    let mut out = Vec::new();
    for (i, c) in bytes.chunks(chunk).enumerate() {
        d.push(c, i as u64, |r: Result<Reading, SerialError>| {
            if let Ok(r) = &r {
                assert_eq!(r.sensor, 3);
                let v = r.echo.value().map(f64::from).unwrap_or(-1.0);
                assert!((model.min_range..=model.max_reading()).contains(&v), "{v}");
                assert!(r.echo.range_m().is_some_and(f64::is_finite));
            }
            out.push(r.map(|r| r.echo.value()));
        });
    }
    if let Some(e) = d.finish() {
        out.push(Err(e));
    }
    let s = d.stats();
    assert_eq!(s.bytes, bytes.len() as u64);
    assert_eq!(
        s.readings_good + s.malformed + s.out_of_range + s.noise,
        out.len() as u64
    );
    (out, s.readings_good)
}

fuzz_target!(|data: &[u8]| {
    let Some((&selector, rest)) = data.split_first() else {
        return;
    };
    let model = if selector & 1 == 0 {
        LV_MAXSONAR_EZ
    } else {
        HRLV_MAXSONAR_EZ
    };
    let chunk = usize::from(selector >> 1) + 1;
    let whole = decode(model, rest, rest.len().max(1));
    let chunked = decode(model, rest, chunk);
    assert_eq!(whole, chunked);
});
