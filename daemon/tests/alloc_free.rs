//! The decode path allocates nothing: the whole corpus goes through `Decoder` and
//! `EpochAssembler` under a counting global allocator, after a warm-up pass.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use umbrad::gps::conformance::LOGS;
use umbrad::gps::{Decoder, EpochAssembler, Fix};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    // Only this test's thread counts: the test harness allocates on its own threads.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn note() {
    if COUNTING.with(Cell::get) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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

    ALLOCATIONS.store(0, Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    let measured = decode(&corpus);
    COUNTING.with(|c| c.set(false));
    let allocations = ALLOCATIONS.load(Ordering::Relaxed);

    assert_eq!(warm, measured);
    assert!(measured.0 > 2500, "only {} sentences", measured.0);
    assert!(measured.1 > 200, "only {} fixes", measured.1);
    assert_eq!(allocations, 0, "allocations while decoding");

    // The counter works.
    COUNTING.with(|c| c.set(true));
    let v = std::hint::black_box(vec![1u8; 16]);
    COUNTING.with(|c| c.set(false));
    assert_eq!(v.len(), 16);
    assert!(ALLOCATIONS.load(Ordering::Relaxed) >= 1);
}
