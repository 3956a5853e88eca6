//! MJPEG camera frames (`V4L2_PIX_FMT_MJPEG`) to 8-bit grayscale.
//!
//! UVC cameras send each frame as a baseline JPEG that usually has no DHT (Huffman table)
//! segment: the UVC MJPEG payload specification relies on the typical tables of ITU-T T.81
//! Annex K.3. The decoder ([`zune_jpeg`]) only falls back to those tables when the frame carries
//! an `AVI1` APP0 segment, which many cameras leave out, so [`MjpegDecoder`] adds the missing
//! tables itself: it walks the marker structure, and when a frame defines none (or only some) of
//! the four tables before its first scan, it copies the frame into a reusable buffer with a DHT
//! segment holding the missing ones placed before the SOS marker.
//!
//! The same walk finds where the frame ends (EOI), so the padding or stale bytes that V4L2's
//! `bytesused` may include after it are ignored, and a frame cut short (no EOI) is rejected as
//! [`MjpegError::Truncated`] instead of being decoded with a grey tail. The decoder runs in
//! strict mode, so corrupt entropy-coded data is an error too, and it decodes the luma
//! component only (no colour conversion, no chroma upsampling).

use thiserror::Error;
use zune_jpeg::zune_core::bytestream::ZCursor;
use zune_jpeg::zune_core::colorspace::ColorSpace;
use zune_jpeg::zune_core::options::DecoderOptions;
use zune_jpeg::JpegDecoder;

/// Why an MJPEG frame could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum MjpegError {
    /// The buffer does not start with the JPEG SOI marker (`FF D8`).
    #[error("not a JPEG frame: no SOI marker at the start")]
    NotJpeg,
    /// The frame ends before its EOI marker: cut short in the place named.
    #[error("JPEG frame truncated {0}")]
    Truncated(&'static str),
    /// The frame's marker structure is invalid.
    #[error("malformed JPEG frame: {0}")]
    Malformed(&'static str),
    /// The frame decodes to another size than the one the stream was configured for.
    #[error("JPEG frame is {got_width}x{got_height}, expected {expected_width}x{expected_height}")]
    SizeMismatch {
        /// Width in the frame's SOF header.
        got_width: u32,
        /// Height in the frame's SOF header.
        got_height: u32,
        /// Width the caller expected.
        expected_width: u32,
        /// Height the caller expected.
        expected_height: u32,
    },
    /// The JPEG decoder rejected the frame.
    #[error("JPEG decoder error: {0}")]
    Decoder(String),
}

// The typical Huffman tables of ITU-T T.81 Annex K.3 (Tables K.3 to K.6), each written as it
// appears in a DHT segment (B.2.4.2): the Tc/Th byte (table class 0 = DC, 1 = AC; destination
// 0 = luminance, 1 = chrominance), the 16 counts of codes of length 1..=16 (K.3.3's BITS lists)
// and the symbol values in order of increasing code length (HUFFVAL).

/// T.81 Table K.3: luminance DC coefficient differences.
const DHT_LUMA_DC: [u8; 1 + 16 + 12] = [
    0x00, //
    0x00, 0x01, 0x05, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x08, 0x09, 0x0A, 0x0B,
];

/// T.81 Table K.4: chrominance DC coefficient differences.
const DHT_CHROMA_DC: [u8; 1 + 16 + 12] = [
    0x01, //
    0x00, 0x03, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x08, 0x09, 0x0A, 0x0B,
];

/// T.81 Table K.5: luminance AC coefficients.
const DHT_LUMA_AC: [u8; 1 + 16 + 162] = [
    0x10, //
    0x00, 0x02, 0x01, 0x03, 0x03, 0x02, 0x04, 0x03, 0x05, 0x05, 0x04, 0x04, 0x00, 0x00, 0x01, 0x7D,
    0x01, 0x02, 0x03, 0x00, 0x04, 0x11, 0x05, 0x12, 0x21, 0x31, 0x41, 0x06, 0x13, 0x51, 0x61, 0x07,
    0x22, 0x71, 0x14, 0x32, 0x81, 0x91, 0xA1, 0x08, 0x23, 0x42, 0xB1, 0xC1, 0x15, 0x52, 0xD1, 0xF0,
    0x24, 0x33, 0x62, 0x72, 0x82, 0x09, 0x0A, 0x16, 0x17, 0x18, 0x19, 0x1A, 0x25, 0x26, 0x27, 0x28,
    0x29, 0x2A, 0x34, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3A, 0x43, 0x44, 0x45, 0x46, 0x47, 0x48, 0x49,
    0x4A, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5A, 0x63, 0x64, 0x65, 0x66, 0x67, 0x68, 0x69,
    0x6A, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7A, 0x83, 0x84, 0x85, 0x86, 0x87, 0x88, 0x89,
    0x8A, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99, 0x9A, 0xA2, 0xA3, 0xA4, 0xA5, 0xA6, 0xA7,
    0xA8, 0xA9, 0xAA, 0xB2, 0xB3, 0xB4, 0xB5, 0xB6, 0xB7, 0xB8, 0xB9, 0xBA, 0xC2, 0xC3, 0xC4, 0xC5,
    0xC6, 0xC7, 0xC8, 0xC9, 0xCA, 0xD2, 0xD3, 0xD4, 0xD5, 0xD6, 0xD7, 0xD8, 0xD9, 0xDA, 0xE1, 0xE2,
    0xE3, 0xE4, 0xE5, 0xE6, 0xE7, 0xE8, 0xE9, 0xEA, 0xF1, 0xF2, 0xF3, 0xF4, 0xF5, 0xF6, 0xF7, 0xF8,
    0xF9, 0xFA,
];

/// T.81 Table K.6: chrominance AC coefficients.
const DHT_CHROMA_AC: [u8; 1 + 16 + 162] = [
    0x11, //
    0x00, 0x02, 0x01, 0x02, 0x04, 0x04, 0x03, 0x04, 0x07, 0x05, 0x04, 0x04, 0x00, 0x01, 0x02, 0x77,
    0x00, 0x01, 0x02, 0x03, 0x11, 0x04, 0x05, 0x21, 0x31, 0x06, 0x12, 0x41, 0x51, 0x07, 0x61, 0x71,
    0x13, 0x22, 0x32, 0x81, 0x08, 0x14, 0x42, 0x91, 0xA1, 0xB1, 0xC1, 0x09, 0x23, 0x33, 0x52, 0xF0,
    0x15, 0x62, 0x72, 0xD1, 0x0A, 0x16, 0x24, 0x34, 0xE1, 0x25, 0xF1, 0x17, 0x18, 0x19, 0x1A, 0x26,
    0x27, 0x28, 0x29, 0x2A, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3A, 0x43, 0x44, 0x45, 0x46, 0x47, 0x48,
    0x49, 0x4A, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5A, 0x63, 0x64, 0x65, 0x66, 0x67, 0x68,
    0x69, 0x6A, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7A, 0x82, 0x83, 0x84, 0x85, 0x86, 0x87,
    0x88, 0x89, 0x8A, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99, 0x9A, 0xA2, 0xA3, 0xA4, 0xA5,
    0xA6, 0xA7, 0xA8, 0xA9, 0xAA, 0xB2, 0xB3, 0xB4, 0xB5, 0xB6, 0xB7, 0xB8, 0xB9, 0xBA, 0xC2, 0xC3,
    0xC4, 0xC5, 0xC6, 0xC7, 0xC8, 0xC9, 0xCA, 0xD2, 0xD3, 0xD4, 0xD5, 0xD6, 0xD7, 0xD8, 0xD9, 0xDA,
    0xE2, 0xE3, 0xE4, 0xE5, 0xE6, 0xE7, 0xE8, 0xE9, 0xEA, 0xF2, 0xF3, 0xF4, 0xF5, 0xF6, 0xF7, 0xF8,
    0xF9, 0xFA,
];

/// The four Annex K tables, each with the bit that stands for its (class, destination) in
/// [`table_bit`].
const DEFAULT_TABLES: [(u8, &[u8]); 4] = [
    (table_bit(0x00), &DHT_LUMA_DC),
    (table_bit(0x10), &DHT_LUMA_AC),
    (table_bit(0x01), &DHT_CHROMA_DC),
    (table_bit(0x11), &DHT_CHROMA_AC),
];

/// All four default tables defined.
const ALL_DEFAULT_TABLES: u8 =
    table_bit(0x00) | table_bit(0x10) | table_bit(0x01) | table_bit(0x11);

/// A bit for a DHT Tc/Th byte: bits 0..=3 DC destinations 0..=3, bits 4..=7 AC ones.
const fn table_bit(tc_th: u8) -> u8 {
    1 << (((tc_th >> 4) & 1) * 4 + (tc_th & 3))
}

/// Where the parts of one frame are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Layout {
    /// One past the EOI marker: the frame is `jpeg[..end]`, the rest is padding.
    end: usize,
    /// Offset of the `FF` of the first SOS marker.
    first_sos: usize,
    /// Huffman tables defined before the first scan, as [`table_bit`]s.
    tables: u8,
}

/// Decodes MJPEG frames to 8-bit luma, keeping its buffers from one frame to the next.
#[derive(Debug, Default)]
pub struct MjpegDecoder {
    /// The frame with the default Huffman tables added, when it needs them.
    patched: Vec<u8>,
    /// The decoded luma plane, `width * height` bytes.
    pixels: Vec<u8>,
}

impl MjpegDecoder {
    /// A decoder with empty buffers; they grow to the frame size on the first decode.
    pub fn new() -> Self {
        Self::default()
    }

    /// Decodes one frame to its luma plane: `expect_width * expect_height` bytes, row after row
    /// (stride = width), valid until the next call.
    ///
    /// `jpeg` may go on past the frame's EOI marker (V4L2 buffers may be padded); those bytes
    /// are ignored. A frame without Huffman tables is decoded with the T.81 Annex K ones.
    ///
    /// # Errors
    /// [`MjpegError::NotJpeg`] without an SOI marker, [`MjpegError::Truncated`] when the frame
    /// ends before its EOI, [`MjpegError::Malformed`] for a broken marker structure,
    /// [`MjpegError::SizeMismatch`] when the frame is not `expect_width x expect_height`, and
    /// [`MjpegError::Decoder`] when the decoder rejects the frame (corrupt data, unsupported
    /// coding).
    pub fn decode_gray(
        &mut self,
        jpeg: &[u8],
        expect_width: u32,
        expect_height: u32,
    ) -> Result<&[u8], MjpegError> {
        let layout = scan_layout(jpeg)?;
        let frame = jpeg
            .get(..layout.end)
            .ok_or(MjpegError::Truncated("at EOI"))?;
        let missing = ALL_DEFAULT_TABLES & !layout.tables;
        let input: &[u8] = if missing == 0 {
            frame
        } else {
            insert_default_tables(&mut self.patched, frame, layout.first_sos, missing)?;
            &self.patched
        };

        let options = DecoderOptions::default()
            .jpeg_set_out_colorspace(ColorSpace::Luma)
            .set_strict_mode(true);
        let mut decoder = JpegDecoder::new_with_options(ZCursor::new(input), options);
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| decoder.decode_headers()))
            .map_err(|_| {
                MjpegError::Decoder("the decoder failed on the headers (panicked)".into())
            })?
            .map_err(decoder_error)?;
        let (width, height) = decoder
            .dimensions()
            .ok_or_else(|| MjpegError::Decoder("no frame dimensions after the headers".into()))?;
        let (got_width, got_height) = (
            u32::try_from(width).unwrap_or(u32::MAX),
            u32::try_from(height).unwrap_or(u32::MAX),
        );
        if (got_width, got_height) != (expect_width, expect_height) {
            return Err(MjpegError::SizeMismatch {
                got_width,
                got_height,
                expected_width: expect_width,
                expected_height: expect_height,
            });
        }
        let len = width
            .checked_mul(height)
            .ok_or_else(|| MjpegError::Decoder("frame size overflows".into()))?;
        if decoder.output_buffer_size() != Some(len) {
            return Err(MjpegError::Decoder(format!(
                "decoder wants {:?} output bytes for a {width}x{height} luma plane",
                decoder.output_buffer_size()
            )));
        }
        self.pixels.resize(len, 0);
        // A decoder bug must not take the camera's thread down with it: a panic is one more
        // undecodable frame. The buffers are overwritten whole by the next frame.
        let pixels = &mut self.pixels;
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| decoder.decode_into(pixels)))
            .map_err(|_| MjpegError::Decoder("the decoder failed on this frame (panicked)".into()))?
            .map_err(decoder_error)?;
        Ok(&self.pixels)
    }
}

/// The decoder's error as ours.
fn decoder_error(err: zune_jpeg::errors::DecodeErrors) -> MjpegError {
    MjpegError::Decoder(err.to_string())
}

/// Reads the big-endian `u16` at `pos`.
fn be_u16(jpeg: &[u8], pos: usize) -> Option<usize> {
    let bytes = jpeg.get(pos..pos.checked_add(2)?)?;
    Some(usize::from(u16::from_be_bytes([bytes[0], bytes[1]])))
}

/// Walks the frame's markers from SOI to EOI, skipping entropy-coded data, and notes the first
/// SOS and the Huffman tables defined before it.
fn scan_layout(jpeg: &[u8]) -> Result<Layout, MjpegError> {
    if jpeg.get(..2) != Some(&[0xFF, 0xD8]) {
        return Err(MjpegError::NotJpeg);
    }
    let mut pos = 2;
    let mut first_sos = None;
    let mut tables = 0u8;
    loop {
        match jpeg.get(pos) {
            None => return Err(MjpegError::Truncated("before EOI (between segments)")),
            Some(0xFF) => {}
            Some(_) => return Err(MjpegError::Malformed("expected a marker")),
        }
        // Any number of 0xFF fill bytes may precede a marker (B.1.1.2).
        while jpeg.get(pos) == Some(&0xFF) {
            pos += 1;
        }
        let marker_start = pos - 1;
        let marker = *jpeg.get(pos).ok_or(MjpegError::Truncated("in a marker"))?;
        pos += 1;
        match marker {
            0xD9 => {
                let first_sos = first_sos.ok_or(MjpegError::Malformed("EOI before any scan"))?;
                return Ok(Layout {
                    end: pos,
                    first_sos,
                    tables,
                });
            }
            0xD8 => return Err(MjpegError::Malformed("second SOI")),
            0x00 => return Err(MjpegError::Malformed("stuffed zero outside a scan")),
            // TEM and RSTm stand alone, without a length.
            0x01 | 0xD0..=0xD7 => {}
            _ => {
                let len = be_u16(jpeg, pos).ok_or(MjpegError::Truncated("in a segment length"))?;
                if len < 2 {
                    return Err(MjpegError::Malformed("segment length below 2"));
                }
                let body = jpeg
                    .get(pos + 2..pos + len)
                    .ok_or(MjpegError::Truncated("in a marker segment"))?;
                pos += len;
                if marker == 0xC4 && first_sos.is_none() {
                    tables |= dht_tables(body)?;
                }
                if marker == 0xDA {
                    first_sos.get_or_insert(marker_start);
                    pos = skip_entropy_coded(jpeg, pos)?;
                }
            }
        }
    }
}

/// The tables a DHT segment's body defines, as [`table_bit`]s.
fn dht_tables(mut body: &[u8]) -> Result<u8, MjpegError> {
    let mut tables = 0;
    while let Some((&tc_th, rest)) = body.split_first() {
        let counts = rest
            .get(..16)
            .ok_or(MjpegError::Malformed("short DHT table"))?;
        let symbols: usize = counts.iter().map(|&c| usize::from(c)).sum();
        body = rest
            .get(16 + symbols..)
            .ok_or(MjpegError::Malformed("short DHT table"))?;
        tables |= table_bit(tc_th);
    }
    Ok(tables)
}

/// From the start of entropy-coded data, the offset of the `FF` of the marker that ends it.
/// Stuffed zeros (`FF 00`), restart markers and fill bytes are part of the data.
fn skip_entropy_coded(jpeg: &[u8], mut pos: usize) -> Result<usize, MjpegError> {
    const CUT: MjpegError = MjpegError::Truncated("in entropy-coded data (no EOI)");
    loop {
        let rest = jpeg.get(pos..).ok_or(CUT)?;
        let ff = rest.iter().position(|&b| b == 0xFF).ok_or(CUT)?;
        pos += ff + 1;
        match jpeg.get(pos) {
            None => return Err(CUT),
            Some(0x00 | 0xD0..=0xD7) => pos += 1,
            // A fill byte: the next round looks at it again.
            Some(0xFF) => {}
            Some(_) => return Ok(pos - 1),
        }
    }
}

/// Copies `frame` into `out` with a DHT segment holding the `missing` default tables placed
/// right before the first SOS marker.
fn insert_default_tables(
    out: &mut Vec<u8>,
    frame: &[u8],
    first_sos: usize,
    missing: u8,
) -> Result<(), MjpegError> {
    let (head, tail) = frame
        .split_at_checked(first_sos)
        .ok_or(MjpegError::Malformed("SOS past the end of the frame"))?;
    let body_len: usize = DEFAULT_TABLES
        .iter()
        .filter(|(bit, _)| missing & bit != 0)
        .map(|(_, table)| table.len())
        .sum();
    // At most 4 * 179 + 2 bytes: always fits the 16-bit segment length.
    let seg_len = u16::try_from(body_len + 2)
        .map_err(|_| MjpegError::Malformed("default DHT segment too long"))?;
    out.clear();
    out.reserve(frame.len() + 4 + body_len);
    out.extend_from_slice(head);
    out.extend_from_slice(&[0xFF, 0xC4]);
    out.extend_from_slice(&seg_len.to_be_bytes());
    for (bit, table) in DEFAULT_TABLES {
        if missing & bit != 0 {
            out.extend_from_slice(table);
        }
    }
    out.extend_from_slice(tail);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use jpeg_encoder::{ColorType, Encoder, SamplingFactor};

    const W: usize = 160;
    const H: usize = 120;
    /// Centre and standard deviation (px) of the bright spot.
    const SPOT: (f64, f64, f64) = (83.37, 51.71, 2.5);

    /// A horizontal-plus-vertical gradient (40..=140) with a Gaussian spot peaking near 250.
    fn test_luma() -> Vec<u8> {
        let mut out = Vec::with_capacity(W * H);
        for y in 0..H {
            for x in 0..W {
                let base = 40.0 + 60.0 * x as f64 / W as f64 + 40.0 * y as f64 / H as f64;
                let (dx, dy) = (x as f64 - SPOT.0, y as f64 - SPOT.1);
                let spot = 150.0 * (-(dx * dx + dy * dy) / (2.0 * SPOT.2 * SPOT.2)).exp();
                out.push((base + spot).round().clamp(0.0, 255.0) as u8);
            }
        }
        out
    }

    /// Encodes `luma` at `quality`: grayscale for `None`, else YCbCr with that subsampling and
    /// smoothly varying chroma.
    fn encode(luma: &[u8], sampling: Option<SamplingFactor>, quality: u8) -> Vec<u8> {
        let mut out = Vec::new();
        let mut encoder = Encoder::new(&mut out, quality);
        match sampling {
            None => encoder
                .encode(luma, W as u16, H as u16, ColorType::Luma)
                .unwrap(),
            Some(sampling) => {
                encoder.set_sampling_factor(sampling);
                let ycbcr: Vec<u8> = luma
                    .iter()
                    .enumerate()
                    .flat_map(|(i, &y)| {
                        let (x, r) = (i % W, i / W);
                        [y, (100 + x / 4) as u8, (150 - r / 4) as u8]
                    })
                    .collect();
                encoder
                    .encode(&ycbcr, W as u16, H as u16, ColorType::Ycbcr)
                    .unwrap();
            }
        }
        out
    }

    fn all_encodings(quality: u8) -> Vec<(&'static str, Vec<u8>)> {
        let luma = test_luma();
        vec![
            ("gray", encode(&luma, None, quality)),
            (
                "4:2:2",
                encode(&luma, Some(SamplingFactor::R_4_2_2), quality),
            ),
            (
                "4:2:0",
                encode(&luma, Some(SamplingFactor::R_4_2_0), quality),
            ),
        ]
    }

    /// The same file without its DHT segments, and their bodies.
    fn strip_dht(jpeg: &[u8]) -> (Vec<u8>, Vec<u8>) {
        let layout = scan_layout(jpeg).unwrap();
        let mut out = jpeg[..2].to_vec();
        let mut tables = Vec::new();
        let mut pos = 2;
        while pos < layout.first_sos {
            assert_eq!(jpeg[pos], 0xFF);
            let len = be_u16(jpeg, pos + 2).unwrap();
            if jpeg[pos + 1] == 0xC4 {
                tables.extend_from_slice(&jpeg[pos + 4..pos + 2 + len]);
            } else {
                out.extend_from_slice(&jpeg[pos..pos + 2 + len]);
            }
            pos += 2 + len;
        }
        assert_eq!(pos, layout.first_sos);
        out.extend_from_slice(&jpeg[pos..]);
        (out, tables)
    }

    /// Intensity-weighted centroid, over the gradient background, of the pixels within `radius`
    /// of `SPOT`.
    fn spot_centroid(luma: &[u8], radius: f64) -> (f64, f64) {
        let (mut sx, mut sy, mut s) = (0.0, 0.0, 0.0);
        for y in 0..H {
            for x in 0..W {
                let (dx, dy) = (x as f64 - SPOT.0, y as f64 - SPOT.1);
                if dx * dx + dy * dy > radius * radius {
                    continue;
                }
                // Subtract the gradient background, known analytically.
                let base = 40.0 + 60.0 * x as f64 / W as f64 + 40.0 * y as f64 / H as f64;
                let v = (f64::from(luma[y * W + x]) - base).max(0.0);
                sx += v * x as f64;
                sy += v * y as f64;
                s += v;
            }
        }
        (sx / s, sy / s)
    }

    fn error_stats(a: &[u8], b: &[u8]) -> (u8, f64) {
        let max = a.iter().zip(b).map(|(&p, &q)| p.abs_diff(q)).max().unwrap();
        let rms = (a
            .iter()
            .zip(b)
            .map(|(&p, &q)| (f64::from(p) - f64::from(q)).powi(2))
            .sum::<f64>()
            / a.len() as f64)
            .sqrt();
        (max, rms)
    }

    #[test]
    fn default_tables_match_the_encoders_annex_k_tables() {
        for (name, jpeg) in all_encodings(95) {
            let (_, tables) = strip_dht(&jpeg);
            let mut expected: Vec<u8> = Vec::new();
            let mut rest = tables.as_slice();
            // The encoder writes each table once; compare every one with ours.
            while let Some(&tc_th) = rest.first() {
                let (_, table) = DEFAULT_TABLES
                    .iter()
                    .find(|(_, t)| t[0] == tc_th)
                    .unwrap_or_else(|| panic!("{name}: table {tc_th:#04x} not an Annex K one"));
                assert_eq!(&rest[..table.len()], *table, "{name}: table {tc_th:#04x}");
                expected.extend_from_slice(table);
                rest = &rest[table.len()..];
            }
            assert_eq!(tables, expected);
            assert!(!tables.is_empty(), "{name}: no DHT segment");
        }
        // The counts add up to the number of symbols in each table.
        for (_, table) in DEFAULT_TABLES {
            let n: usize = table[1..17].iter().map(|&c| usize::from(c)).sum();
            assert_eq!(n, table.len() - 17);
        }
    }

    #[test]
    fn decodes_luma_and_the_spot_centroid() {
        let luma = test_luma();
        let mut decoder = MjpegDecoder::new();
        for (name, jpeg) in all_encodings(95) {
            let decoded = decoder.decode_gray(&jpeg, W as u32, H as u32).unwrap();
            assert_eq!(decoded.len(), W * H);
            let (max, rms) = error_stats(decoded, &luma);
            println!("{name}: max |error| {max}, rms {rms:.3}");
            // Quality 95 quantizes luma with the T.81 Table K.1 steps scaled by 0.1 (1 to 12,
            // 1 or 2 for the low frequencies that carry this smooth image). Measured on this
            // image: max 2, rms 0.20, the same for all three encodings, which code the luma
            // plane identically. The bounds leave room for another IDCT's rounding, and are
            // well below what would move the spot (see the centroid check).
            assert!(max <= 3, "{name}: max error {max}");
            assert!(rms < 0.35, "{name}: rms error {rms}");

            let truth = spot_centroid(&luma, 10.0);
            let got = spot_centroid(decoded, 10.0);
            let (ex, ey) = (got.0 - truth.0, got.1 - truth.1);
            println!("{name}: centroid error ({ex:+.4}, {ey:+.4}) px");
            assert!(ex.abs() < 0.05 && ey.abs() < 0.05, "{name}: ({ex}, {ey})");
            // The source's centroid itself is where the spot was drawn.
            assert!((truth.0 - SPOT.0).abs() < 0.05 && (truth.1 - SPOT.1).abs() < 0.05);
        }
    }

    #[test]
    fn frames_without_huffman_tables_decode_identically() {
        let mut decoder = MjpegDecoder::new();
        for (name, jpeg) in all_encodings(95) {
            let (stripped, tables) = strip_dht(&jpeg);
            assert!(!tables.is_empty());
            assert_eq!(scan_layout(&stripped).unwrap().tables, 0, "{name}");
            // The decoder alone does not know the default tables without an AVI1 segment.
            let plain = JpegDecoder::new_with_options(
                ZCursor::new(&stripped),
                DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::Luma),
            )
            .decode();
            assert!(plain.is_err(), "{name}: decoded without tables");

            let full = decoder
                .decode_gray(&jpeg, W as u32, H as u32)
                .unwrap()
                .to_vec();
            let bare = decoder.decode_gray(&stripped, W as u32, H as u32).unwrap();
            assert_eq!(bare, full.as_slice(), "{name}");
        }
    }

    #[test]
    fn partial_tables_are_completed() {
        // Keep only the luma tables: the chroma ones come from the defaults.
        let jpeg = encode(&test_luma(), Some(SamplingFactor::R_4_2_2), 95);
        let (stripped, _) = strip_dht(&jpeg);
        let sos = scan_layout(&stripped).unwrap().first_sos;
        let mut partial = stripped[..sos].to_vec();
        let body_len = DHT_LUMA_DC.len() + DHT_LUMA_AC.len() + 2;
        partial.extend_from_slice(&[0xFF, 0xC4, (body_len >> 8) as u8, body_len as u8]);
        partial.extend_from_slice(&DHT_LUMA_DC);
        partial.extend_from_slice(&DHT_LUMA_AC);
        partial.extend_from_slice(&stripped[sos..]);
        let layout = scan_layout(&partial).unwrap();
        assert_eq!(layout.tables, table_bit(0x00) | table_bit(0x10));

        let mut decoder = MjpegDecoder::new();
        let full = decoder
            .decode_gray(&jpeg, W as u32, H as u32)
            .unwrap()
            .to_vec();
        let got = decoder.decode_gray(&partial, W as u32, H as u32).unwrap();
        assert_eq!(got, full.as_slice());
    }

    #[test]
    fn errors() {
        let mut decoder = MjpegDecoder::new();
        let (w, h) = (W as u32, H as u32);
        assert_eq!(decoder.decode_gray(&[], w, h), Err(MjpegError::NotJpeg));
        assert_eq!(decoder.decode_gray(&[0xFF], w, h), Err(MjpegError::NotJpeg));

        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let random: Vec<u8> = (0..4096)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                state as u8
            })
            .collect();
        assert_eq!(decoder.decode_gray(&random, w, h), Err(MjpegError::NotJpeg));
        let mut random_after_soi = vec![0xFF, 0xD8];
        random_after_soi.extend_from_slice(&random);
        assert!(decoder.decode_gray(&random_after_soi, w, h).is_err());

        let (_, jpeg) = all_encodings(95).remove(1);
        let (stripped, _) = strip_dht(&jpeg);
        for frame in [&jpeg, &stripped] {
            let sos = scan_layout(frame).unwrap().first_sos;
            for cut in [
                2,
                3,
                4,
                20,
                sos,
                sos + 5,
                sos + 20,
                frame.len() / 2,
                frame.len() - 1,
            ] {
                let got = decoder.decode_gray(&frame[..cut], w, h);
                assert!(
                    matches!(got, Err(MjpegError::Truncated(_))),
                    "cut at {cut}: {got:?}"
                );
                // Cut short and then padded with zeros (stale buffer tail): still no EOI.
                let mut padded = frame[..cut].to_vec();
                padded.resize(frame.len() + 64, 0);
                let got = decoder.decode_gray(&padded, w, h);
                assert!(got.is_err(), "cut at {cut} then padded: {got:?}");
            }

            assert_eq!(
                decoder.decode_gray(frame, w + 16, h),
                Err(MjpegError::SizeMismatch {
                    got_width: w,
                    got_height: h,
                    expected_width: w + 16,
                    expected_height: h,
                })
            );
            let msg = decoder
                .decode_gray(frame, 640, 480)
                .unwrap_err()
                .to_string();
            assert_eq!(msg, "JPEG frame is 160x120, expected 640x480");

            let good = decoder.decode_gray(frame, w, h).unwrap().to_vec();
            let mut padded = frame.to_vec();
            padded.resize(frame.len() + 4096, 0);
            assert_eq!(decoder.decode_gray(&padded, w, h).unwrap(), good.as_slice());
            let mut garbage = frame.to_vec();
            garbage.extend_from_slice(&random[..500]);
            assert_eq!(
                decoder.decode_gray(&garbage, w, h).unwrap(),
                good.as_slice()
            );
        }
    }

    #[test]
    fn no_panic_on_prefixes_and_corruptions() {
        let mut decoder = MjpegDecoder::new();
        let (w, h) = (W as u32, H as u32);
        for (_, jpeg) in all_encodings(90) {
            let (stripped, _) = strip_dht(&jpeg);
            for frame in [&jpeg, &stripped] {
                for len in (0..frame.len()).step_by(7) {
                    assert!(decoder.decode_gray(&frame[..len], w, h).is_err());
                }
                let mut corrupt = frame.clone();
                for pos in (0..frame.len()).step_by(13) {
                    for value in [0x00, 0xFF, frame[pos] ^ 0x5A, frame[pos].wrapping_add(1)] {
                        corrupt[pos] = value;
                        // Ok or Err are both fine; a panic fails the test.
                        let _ = decoder.decode_gray(&corrupt, w, h);
                    }
                    corrupt[pos] = frame[pos];
                }
            }
        }
    }
}
