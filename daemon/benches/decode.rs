//! Decoding throughput: our `Decoder` (framing, checksum, typed parse) and, in the same run,
//! the `nmea` crate's `parse_bytes` on each line, over the capture corpus repeated to 10 MB.
//!
//! `cargo bench -p umbrad --bench decode` (release). Prints medians and p99 over the runs.

use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

use umbrad::gps::conformance::LOGS;
use umbrad::gps::{Decoder, EpochAssembler};

const TARGET_BYTES: usize = 10 << 20;
const RUNS: usize = 15;
const READ_SIZE: usize = 4096;

fn corpus() -> Vec<u8> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/gpsd-nmea");
    let mut once = Vec::new();
    for name in LOGS {
        let path = dir.join(format!("{name}.log"));
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        for line in bytes.split_inclusive(|&b| b == b'\n') {
            if !line.starts_with(b"#") {
                once.extend_from_slice(line);
            }
        }
        if !once.ends_with(b"\n") {
            once.extend_from_slice(b"\r\n");
        }
    }
    let mut all = Vec::with_capacity(TARGET_BYTES + once.len());
    while all.len() < TARGET_BYTES {
        all.extend_from_slice(&once);
    }
    all
}

/// Ours: the bytes in serial-port-sized reads; returns sentences decoded OK.
fn ours(corpus: &[u8]) -> u64 {
    let mut d = Decoder::new();
    let mut n = 0u64;
    for chunk in corpus.chunks(READ_SIZE) {
        d.push(chunk, |s| {
            if let Ok(s) = s.result {
                n += 1;
                black_box(&s);
            }
        });
    }
    n
}

/// Ours plus epoch assembly.
fn ours_with_epochs(corpus: &[u8]) -> u64 {
    let mut d = Decoder::new();
    let mut a = EpochAssembler::new();
    let (mut n, mut mono) = (0u64, 0u64);
    for chunk in corpus.chunks(READ_SIZE) {
        d.push(chunk, |s| {
            mono += 1;
            if let Ok(s) = &s.result {
                n += 1;
                a.push(s, mono, &mut |f| {
                    black_box(f);
                });
            }
        });
    }
    n
}

/// The `nmea` crate: split lines, then `nmea::parse_bytes` each.
fn nmea_crate(corpus: &[u8]) -> u64 {
    let mut n = 0u64;
    for line in corpus.split(|&b| b == b'\n') {
        let line = line.strip_suffix(b"\r").unwrap_or(line);
        if line.is_empty() {
            continue;
        }
        if let Ok(r) = nmea::parse_bytes(line) {
            n += 1;
            black_box(&r);
        }
    }
    n
}

/// A contender: its name and the function decoding the corpus.
type Bench = (&'static str, fn(&[u8]) -> u64);

struct Figures {
    name: &'static str,
    sentences: u64,
    times: Vec<Duration>,
}

impl Figures {
    fn quantile(&self, q: f64) -> Duration {
        let mut t = self.times.clone();
        t.sort();
        let i = ((t.len() - 1) as f64 * q).round() as usize;
        t[i]
    }
}

fn main() {
    let corpus = corpus();
    let mb = corpus.len() as f64 / 1e6;
    println!(
        "corpus: {:.2} MB ({} lines), {RUNS} runs each, interleaved",
        mb,
        corpus.iter().filter(|&&b| b == b'\n').count()
    );
    let benches: [Bench; 3] = [
        ("umbrad Decoder", ours),
        ("umbrad Decoder+EpochAssembler", ours_with_epochs),
        ("nmea 0.8 parse_bytes", nmea_crate),
    ];
    let mut figures: Vec<Figures> = benches
        .iter()
        .map(|(name, _)| Figures {
            name,
            sentences: 0,
            times: Vec::new(),
        })
        .collect();
    // Warm-up, then interleave the contenders so machine noise hits them alike.
    for (_, f) in &benches {
        black_box(f(&corpus));
    }
    for _ in 0..RUNS {
        for ((_, f), fig) in benches.iter().zip(figures.iter_mut()) {
            let t0 = Instant::now();
            fig.sentences = black_box(f(black_box(&corpus)));
            fig.times.push(t0.elapsed());
        }
    }
    println!(
        "{:<32} {:>10} {:>12} {:>12} {:>14} {:>12}",
        "decoder", "sentences", "median MB/s", "p99 MB/s", "median sent/s", "median ms"
    );
    for f in &figures {
        let med = f.quantile(0.5).as_secs_f64();
        let p99 = f.quantile(0.99).as_secs_f64(); // slowest runs: lowest throughput
        println!(
            "{:<32} {:>10} {:>12.1} {:>12.1} {:>14.0} {:>12.2}",
            f.name,
            f.sentences,
            mb / med,
            mb / p99,
            f.sentences as f64 / med,
            med * 1e3
        );
    }
    let ratio = figures[2].quantile(0.5).as_secs_f64() / figures[0].quantile(0.5).as_secs_f64();
    println!("ratio (median time nmea / umbrad Decoder): {ratio:.2}x");
}
