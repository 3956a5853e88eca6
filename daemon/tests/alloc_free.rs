//! The decode path allocates nothing: the whole corpus goes through `Decoder` and
//! `EpochAssembler` under a counting global allocator, after a warm-up pass.

use std::path::Path;

use umbrad::gps::conformance::LOGS;
use umbrad::gps::{Decoder, EpochAssembler, Fix};

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static GLOBAL: counting_alloc::Counting = counting_alloc::Counting;

/// Decodes `corpus` in 64-byte reads (as from a serial port); returns (sentences, fixes, a
/// value depending on every fix so nothing is optimised away).
fn decode(corpus: &[u8]) -> (u64, u64, f64) {
    let mut decoder = Decoder::new();
    let mut assembler = EpochAssembler::new();
    let (mut sentences, mut fixes, mut sum) = (0u64, 0u64, 0.0f64);
    let mut mono = 0u64;
    let mut on_fix = |f: Fix| {
        fixes += 1;
        sum += f.lat_deg.unwrap_or(0.0) + f64::from(f.mode);
    };
    for chunk in corpus.chunks(64) {
        decoder.push(chunk, |d| {
            mono += 1;
            if let Ok(s) = &d.result {
                sentences += 1;
                assembler.push(s, mono, &mut on_fix);
            }
        });
    }
    decoder.finish(|_| {});
    assembler.flush(&mut on_fix);
    (sentences, fixes, sum)
}

#[test]
fn decoding_the_corpus_allocates_nothing() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/gpsd-nmea");
    let mut corpus = Vec::new();
    for name in LOGS {
        let path = dir.join(format!("{name}.log"));
        match std::fs::read(&path) {
            Ok(b) => corpus.extend_from_slice(&b),
            Err(e) => panic!("{}: {e}", path.display()),
        }
    }
    let warm = decode(&corpus);

    let (measured, allocations) = counting_alloc::count(|| decode(&corpus));

    assert_eq!(warm, measured);
    assert!(measured.0 > 2500, "only {} sentences", measured.0);
    assert!(measured.1 > 200, "only {} fixes", measured.1);
    assert_eq!(allocations, 0, "allocations while decoding");

    // The counter works.
    let (v, counted) = counting_alloc::count(|| std::hint::black_box(vec![1u8; 16]));
    assert_eq!(v.len(), 16);
    assert!(counted >= 1);
}
