//! MJPEG-to-luma decoding speed: a 1280x720 YCbCr 4:2:2 frame at quality 90 of a camera-like
//! scene (gradient, sensor noise, a few bright spots), decoded as sent with its DHT segments
//! and as most UVC cameras send it, without them.
//!
//! `cargo bench -p umbrad --bench mjpeg`

use std::hint::black_box;
use std::time::{Duration, Instant};

use jpeg_encoder::{ColorType, Encoder, SamplingFactor};
use umbrad::v4l2::mjpeg::MjpegDecoder;

const W: usize = 1280;
const H: usize = 720;
const RUNS: usize = 300;
const WARMUP: usize = 20;

/// A small xorshift generator: the same scene on every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }

    /// Roughly normal, unit variance (sum of 4 uniforms).
    fn normal(&mut self) -> f64 {
        let sum: f64 = (0..4)
            .map(|_| (self.next() >> 11) as f64 / (1u64 << 53) as f64)
            .sum();
        (sum - 2.0) * 3f64.sqrt()
    }
}

/// Interleaved YCbCr pixels of the scene.
fn scene() -> Vec<u8> {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let spots = [
        (212.3, 140.8, 3.0),
        (640.6, 360.2, 2.2),
        (1001.1, 555.7, 4.0),
    ];
    let mut out = Vec::with_capacity(W * H * 3);
    for y in 0..H {
        for x in 0..W {
            let (fx, fy) = (x as f64 / W as f64, y as f64 / H as f64);
            let mut luma = 30.0 + 90.0 * fx + 50.0 * fy + 20.0 * (12.0 * fx).sin() * fy;
            for (sx, sy, sigma) in spots {
                let d2 = (x as f64 - sx).powi(2) + (y as f64 - sy).powi(2);
                luma += 180.0 * (-d2 / (2.0 * sigma * sigma)).exp();
            }
            luma += 3.0 * rng.normal();
            let cb = 128.0 + 20.0 * (fx - 0.5) + 1.5 * rng.normal();
            let cr = 128.0 - 15.0 * (fy - 0.5) + 1.5 * rng.normal();
            for v in [luma, cb, cr] {
                out.push(v.round().clamp(0.0, 255.0) as u8);
            }
        }
    }
    out
}

/// The frame without its DHT segments (all before the first SOS in this encoder's output).
fn strip_dht(jpeg: &[u8]) -> Vec<u8> {
    let mut out = jpeg[..2].to_vec();
    let mut pos = 2;
    while jpeg[pos + 1] != 0xDA {
        let len = usize::from(u16::from_be_bytes([jpeg[pos + 2], jpeg[pos + 3]]));
        if jpeg[pos + 1] != 0xC4 {
            out.extend_from_slice(&jpeg[pos..pos + 2 + len]);
        }
        pos += 2 + len;
    }
    out.extend_from_slice(&jpeg[pos..]);
    out
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

fn bench(name: &str, jpeg: &[u8]) {
    let mut decoder = MjpegDecoder::new();
    for _ in 0..WARMUP {
        decoder
            .decode_gray(jpeg, W as u32, H as u32)
            .expect("frame decodes");
    }
    let mut times = Vec::with_capacity(RUNS);
    for _ in 0..RUNS {
        let start = Instant::now();
        let luma = decoder
            .decode_gray(black_box(jpeg), W as u32, H as u32)
            .expect("frame decodes");
        black_box(luma);
        times.push(start.elapsed());
    }
    times.sort();
    let median = percentile(&times, 0.5);
    let p99 = percentile(&times, 0.99);
    let mb = jpeg.len() as f64 / 1e6;
    let mpx = (W * H) as f64 / 1e6;
    println!(
        "{name:<22} {:>7} bytes  median {:>6.3} ms ({:>6.1} MB/s in, {:>6.1} Mpx/s out)  \
         p99 {:>6.3} ms ({:>6.1} MB/s)  over {RUNS} runs",
        jpeg.len(),
        median.as_secs_f64() * 1e3,
        mb / median.as_secs_f64(),
        mpx / median.as_secs_f64(),
        p99.as_secs_f64() * 1e3,
        mb / p99.as_secs_f64(),
    );
}

fn main() {
    let pixels = scene();
    let mut jpeg = Vec::new();
    let mut encoder = Encoder::new(&mut jpeg, 90);
    encoder.set_sampling_factor(SamplingFactor::R_4_2_2);
    encoder
        .encode(&pixels, W as u16, H as u16, ColorType::Ycbcr)
        .expect("scene encodes");
    let bare = strip_dht(&jpeg);

    println!("MJPEG to luma, {W}x{H} YCbCr 4:2:2, quality 90");
    bench("with DHT", &jpeg);
    bench("without DHT (UVC)", &bare);
}
