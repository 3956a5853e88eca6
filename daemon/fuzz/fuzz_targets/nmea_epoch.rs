//! Fuzz target: the NMEA decoder and the epoch assembler on arbitrary bytes cut into arbitrary
//! chunks.
//!
//! The first byte picks the chunk size. Checks, besides "never panics": every byte is counted,
//! every sentence or rejection lands in exactly one counter, the chunking does not change what
//! comes out, and every fix has a fix mode of 0..=3 and a position on the globe.

#![no_main]

use libfuzzer_sys::fuzz_target;
use umbrad::gps::{Decoder, EpochAssembler, Fix};

fn run(bytes: &[u8], chunk: usize) -> (Vec<String>, usize) {
    let mut decoder = Decoder::new();
    let mut assembler = EpochAssembler::new();
    let mut out = Vec::new();
    let mut fixes = 0usize;
    let mut on_fix = |f: Fix| {
        assert!(f.mode <= 3, "mode {}", f.mode);
        if let Some(lat) = f.lat_deg {
            assert!((-90.0..=90.0).contains(&lat), "lat {lat}");
        }
        if let Some(lon) = f.lon_deg {
            assert!((-180.0..=180.0).contains(&lon), "lon {lon}");
        }
        fixes += 1;
    };
    let mut mono = 0u64;
    for c in bytes.chunks(chunk) {
        decoder.push(c, |d| {
            mono += 1_000_000;
            out.push(format!("{:?} {:?}", d.raw, d.result));
            if let Ok(s) = &d.result {
                assembler.push(s, mono, &mut on_fix);
            }
        });
    }
    decoder.finish(|d| out.push(format!("{:?} {:?}", d.raw, d.result)));
    assembler.flush(&mut on_fix);
    let s = decoder.stats();
    assert_eq!(s.bytes, bytes.len() as u64);
    let counted = s.sentences_good + s.checksum_failures + s.malformed + s.ignored + s.overlong;
    assert_eq!(counted, out.len() as u64);
    (out, fixes)
}

fuzz_target!(|data: &[u8]| {
    let Some((&selector, rest)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(selector) + 1;
    assert_eq!(run(rest, rest.len().max(1)), run(rest, chunk));
});
