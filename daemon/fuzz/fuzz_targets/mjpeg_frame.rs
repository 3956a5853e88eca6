//! Fuzz target: MJPEG camera frames to luma, on arbitrary bytes.
//!
//! Checks, besides "never panics": a decoded frame is exactly width × height bytes; decoding
//! is a function of the frame alone (the decoder's reused buffers carry nothing over); bytes
//! after a decoded frame's end (V4L2 padding) change nothing.

#![no_main]

use libfuzzer_sys::fuzz_target;
use umbrad::v4l2::mjpeg::MjpegDecoder;

/// The seeds' size: the frame size a camera stream is configured for.
const W: u32 = 64;
const H: u32 = 48;

fuzz_target!(|data: &[u8]| {
    let mut decoder = MjpegDecoder::new();
    let first = decoder.decode_gray(data, W, H).map(<[u8]>::to_vec);
    if let Ok(luma) = &first {
        assert_eq!(luma.len(), (W * H) as usize);
    }
    // Something else in between, then the same frame again.
    let _ = decoder.decode_gray(&data[..data.len() / 2], W, H);
    let again = decoder.decode_gray(data, W, H).map(<[u8]>::to_vec);
    assert_eq!(first, again);
    if let Ok(luma) = &first {
        let mut padded = data.to_vec();
        padded.extend_from_slice(&[0u8; 64]);
        assert_eq!(decoder.decode_gray(&padded, W, H), Ok(luma.as_slice()));
    }
});
