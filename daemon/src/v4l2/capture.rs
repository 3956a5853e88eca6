//! Streaming capture from a V4L2 driver: format negotiation, memory-mapped buffers, and the
//! dequeue / requeue cycle that hands out one filled buffer at a time, in place.
//!
//! [`Capture::start`] asks the driver what it is (`VIDIOC_QUERYCAP`), which formats it offers
//! (`VIDIOC_ENUM_FMT`), sets the rig's frame size in the first wanted format that has it
//! (`VIDIOC_S_FMT`: a driver that cannot give that size in any is refused, since the rig's
//! intrinsics hold for it alone), asks for the frame rate (`VIDIOC_S_PARM`, where the driver allows it), maps the
//! buffers and starts streaming. [`Capture::next`] waits for a filled buffer and lends it out
//! until the next call, which queues it back: the frame is read where the driver wrote it.
//!
//! Each frame carries the driver's timestamp when the driver stamps buffers with
//! CLOCK_MONOTONIC (the clock of every timestamp on the bus; UVC and most drivers do), else
//! the time it was dequeued; and the frames the driver dropped before it, from the gap in its
//! sequence numbers.

use std::fmt;
use std::io;
use std::time::Duration;

use crate::clock::monotonic_ns;

use super::device::{Driver, Mapping, Request};
use super::raw;

/// The pixel formats frames are read in, in the order `auto` prefers them: uncompressed first
/// (MJPEG's 8×8 blocks and quantisation blur a spot's sub-pixel position).
pub const PREFERRED_FORMATS: [u32; 3] = [raw::PIX_FMT_GREY, raw::PIX_FMT_YUYV, raw::PIX_FMT_MJPEG];

/// Which pixel format to capture in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FormatChoice {
    /// The first of [`PREFERRED_FORMATS`] the device gives at the asked size.
    Auto,
    /// Exactly this fourcc (one of [`PREFERRED_FORMATS`]).
    Only(u32),
}

/// What to ask the driver for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Frame width, pixels (the rig's).
    pub width: u32,
    /// Frame height, pixels (the rig's).
    pub height: u32,
    /// Frames per second to ask for.
    pub fps: f64,
    /// Pixel format.
    pub format: FormatChoice,
    /// Buffers to map (the driver may grant more or fewer; fewer than 2 is refused).
    pub buffers: u32,
}

/// What the driver agreed to.
#[derive(Debug, Clone, PartialEq)]
pub struct Negotiated {
    /// The driver's name (`uvcvideo`, ...).
    pub driver: String,
    /// The device's name.
    pub card: String,
    /// The pixel format (fourcc).
    pub fourcc: u32,
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// Bytes from one row's start to the next's (uncompressed formats).
    pub bytes_per_line: u32,
    /// The largest frame, bytes.
    pub size_image: u32,
    /// The frame rate the driver set, when it lets the rate be set.
    pub fps: Option<f64>,
    /// Buffers mapped.
    pub buffers: u32,
    /// The formats the device offers, as fourcc names.
    pub offered: Vec<String>,
}

impl fmt::Display for Negotiated {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} ({}): {} {}x{}",
            self.card,
            self.driver,
            raw::fourcc_name(self.fourcc),
            self.width,
            self.height
        )?;
        match self.fps {
            Some(fps) => write!(f, " at {fps:.2} fps")?,
            None => write!(f, " at the device's own rate")?,
        }
        write!(f, ", {} buffers", self.buffers)
    }
}

/// Why a capture could not start or go on.
#[derive(Debug)]
pub enum CaptureError {
    /// A request failed.
    Io {
        /// The ioctl or step.
        what: &'static str,
        /// The system's error.
        source: io::Error,
    },
    /// The node is not a video capture device.
    NotCapture {
        /// The device's name.
        card: String,
    },
    /// The device cannot stream (memory-mapped buffers).
    NoStreaming {
        /// The device's name.
        card: String,
    },
    /// None of the formats the detector reads is offered.
    NoUsableFormat {
        /// What was asked for.
        wanted: Vec<String>,
        /// What the device offers.
        offered: Vec<String>,
    },
    /// The driver set another format or size than asked for.
    FormatRefused {
        /// Asked for: fourcc and size.
        wanted: String,
        /// Set by the driver.
        got: String,
    },
    /// The driver granted too few buffers.
    TooFewBuffers(u32),
    /// The driver handed back a buffer it does not have.
    BadBuffer(u32),
}

impl fmt::Display for CaptureError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CaptureError::Io { what, source } => write!(f, "{what}: {source}"),
            CaptureError::NotCapture { card } => {
                write!(f, "{card:?} is not a video capture device")
            }
            CaptureError::NoStreaming { card } => {
                write!(f, "{card:?} cannot stream memory-mapped frames")
            }
            CaptureError::NoUsableFormat { wanted, offered } => write!(
                f,
                "the device offers {} but none of {}",
                if offered.is_empty() {
                    "no formats".to_string()
                } else {
                    offered.join(", ")
                },
                wanted.join(", ")
            ),
            CaptureError::FormatRefused { wanted, got } => write!(
                f,
                "asked for {wanted}, the driver set {got} (the rig's intrinsics hold for its own \
                 frame size only)"
            ),
            CaptureError::TooFewBuffers(n) => write!(f, "the driver granted {n} buffers, 2 needed"),
            CaptureError::BadBuffer(i) => write!(f, "the driver returned unknown buffer {i}"),
        }
    }
}

impl std::error::Error for CaptureError {}

fn io_err(what: &'static str) -> impl FnOnce(io::Error) -> CaptureError {
    move |source| CaptureError::Io { what, source }
}

/// One filled buffer, lent until the next [`Capture::next`].
#[derive(Debug)]
pub struct CapturedFrame<'a> {
    /// The bytes the driver wrote.
    pub data: &'a [u8],
    /// The driver's frame counter.
    pub sequence: u32,
    /// CLOCK_MONOTONIC (ns) of the frame: the driver's stamp, or the dequeue time.
    pub mono_ns: u64,
    /// Whether `mono_ns` is the driver's own stamp.
    pub driver_timestamp: bool,
    /// Frames the driver dropped since the previous one (its sequence gap).
    pub dropped_before: u32,
    /// The driver flagged the buffer as damaged (`V4L2_BUF_FLAG_ERROR`).
    pub damaged: bool,
}

/// A streaming capture. Dropping it stops the stream and unmaps the buffers.
pub struct Capture<D: Driver> {
    // Declared before `driver`: the mappings go before the device is closed.
    buffers: Vec<Mapping>,
    driver: D,
    negotiated: Negotiated,
    /// The buffer lent out by the last `next`, queued again by the following one.
    lent: Option<u32>,
    last_sequence: Option<u32>,
}

impl<D: Driver> fmt::Debug for Capture<D> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Capture")
            .field("negotiated", &self.negotiated)
            .field("lent", &self.lent)
            .finish_non_exhaustive()
    }
}

fn capture_buffer(index: u32) -> raw::Buffer {
    raw::Buffer {
        index,
        type_: raw::BUF_TYPE_VIDEO_CAPTURE,
        memory: raw::MEMORY_MMAP,
        ..raw::Buffer::default()
    }
}

/// Bytes per pixel of an uncompressed format (0 for compressed ones).
fn bytes_per_pixel(fourcc: u32) -> u32 {
    match fourcc {
        raw::PIX_FMT_GREY => 1,
        raw::PIX_FMT_YUYV => 2,
        _ => 0,
    }
}

impl<D: Driver> Capture<D> {
    /// Negotiates with the driver and starts streaming.
    pub fn start(mut driver: D, settings: &Settings) -> Result<Self, CaptureError> {
        let mut cap = raw::Capability::default();
        driver
            .ioctl(Request::QueryCap(&mut cap))
            .map_err(io_err("VIDIOC_QUERYCAP"))?;
        let card = raw::c_string(&cap.card);
        let caps = if cap.capabilities & raw::CAP_DEVICE_CAPS != 0 {
            cap.device_caps
        } else {
            cap.capabilities
        };
        if caps & raw::CAP_VIDEO_CAPTURE == 0 {
            return Err(CaptureError::NotCapture { card });
        }
        if caps & raw::CAP_STREAMING == 0 {
            return Err(CaptureError::NoStreaming { card });
        }

        let offered = offered_formats(&mut driver)?;
        let wanted: Vec<u32> = match settings.format {
            FormatChoice::Auto => PREFERRED_FORMATS.to_vec(),
            FormatChoice::Only(f) => vec![f],
        };
        let names = |fs: &[u32]| fs.iter().map(|&f| raw::fourcc_name(f)).collect::<Vec<_>>();
        let candidates: Vec<u32> = wanted
            .iter()
            .copied()
            .filter(|f| offered.contains(f))
            .collect();
        if candidates.is_empty() {
            return Err(CaptureError::NoUsableFormat {
                wanted: names(&wanted),
                offered: names(&offered),
            });
        }
        // The first format, in order of preference, that the driver gives at the rig's size
        // (cameras often offer the largest sizes in MJPEG only).
        let mut refused = None;
        let mut chosen = None;
        for fourcc in candidates {
            let mut format = raw::Format {
                type_: raw::BUF_TYPE_VIDEO_CAPTURE,
                ..raw::Format::default()
            };
            // `pix` is the union member for video capture, the type set above.
            format.fmt.pix.width = settings.width;
            format.fmt.pix.height = settings.height;
            format.fmt.pix.pixelformat = fourcc;
            format.fmt.pix.field = raw::FIELD_NONE;
            driver
                .ioctl(Request::SetFormat(&mut format))
                .map_err(io_err("VIDIOC_S_FMT"))?;
            // SAFETY: `pix` is the union member of the capture type set above, and the driver
            // filled it (a plain-integer struct: every bit pattern is a value).
            let pix = unsafe { format.fmt.pix };
            if pix.pixelformat == fourcc
                && pix.width == settings.width
                && pix.height == settings.height
            {
                chosen = Some((fourcc, pix));
                break;
            }
            refused.get_or_insert(CaptureError::FormatRefused {
                wanted: format!(
                    "{} {}x{}",
                    raw::fourcc_name(fourcc),
                    settings.width,
                    settings.height
                ),
                got: format!(
                    "{} {}x{}",
                    raw::fourcc_name(pix.pixelformat),
                    pix.width,
                    pix.height
                ),
            });
        }
        let Some((fourcc, pix)) = chosen else {
            return Err(refused.unwrap_or(CaptureError::NoUsableFormat {
                wanted: names(&wanted),
                offered: names(&offered),
            }));
        };
        let row = settings.width * bytes_per_pixel(fourcc);
        let bytes_per_line = pix.bytesperline.max(row);

        let fps = set_frame_rate(&mut driver, settings.fps)?;

        let mut req = raw::RequestBuffers {
            count: settings.buffers,
            type_: raw::BUF_TYPE_VIDEO_CAPTURE,
            memory: raw::MEMORY_MMAP,
            ..raw::RequestBuffers::default()
        };
        driver
            .ioctl(Request::RequestBuffers(&mut req))
            .map_err(io_err("VIDIOC_REQBUFS"))?;
        if req.count < 2 {
            return Err(CaptureError::TooFewBuffers(req.count));
        }
        let mut buffers = Vec::with_capacity(req.count as usize);
        for index in 0..req.count {
            let mut buf = capture_buffer(index);
            driver
                .ioctl(Request::QueryBuffer(&mut buf))
                .map_err(io_err("VIDIOC_QUERYBUF"))?;
            // SAFETY (union access): `offset` is the member for memory-mapped buffers.
            let offset = unsafe { buf.m.offset };
            buffers.push(driver.map(offset, buf.length).map_err(io_err("mmap"))?);
        }
        let negotiated = Negotiated {
            driver: raw::c_string(&cap.driver),
            card,
            fourcc,
            width: pix.width,
            height: pix.height,
            bytes_per_line,
            size_image: pix.sizeimage,
            fps,
            buffers: req.count,
            offered: names(&offered),
        };
        let mut capture = Self {
            buffers,
            driver,
            negotiated,
            lent: None,
            last_sequence: None,
        };
        for index in 0..req.count {
            capture.queue(index)?;
        }
        capture
            .driver
            .ioctl(Request::StreamOn)
            .map_err(io_err("VIDIOC_STREAMON"))?;
        Ok(capture)
    }

    /// What the driver agreed to.
    pub fn negotiated(&self) -> &Negotiated {
        &self.negotiated
    }

    fn queue(&mut self, index: u32) -> Result<(), CaptureError> {
        let mut buf = capture_buffer(index);
        self.driver
            .ioctl(Request::Queue(&mut buf))
            .map_err(io_err("VIDIOC_QBUF"))
    }

    /// Waits up to `timeout` for the next frame; `None` when none came. The frame before is
    /// given back to the driver first.
    pub fn next(&mut self, timeout: Duration) -> Result<Option<CapturedFrame<'_>>, CaptureError> {
        if let Some(index) = self.lent.take() {
            self.queue(index)?;
        }
        if !self.driver.wait(timeout).map_err(io_err("poll"))? {
            return Ok(None);
        }
        let mut buf = capture_buffer(0);
        match self.driver.ioctl(Request::Dequeue(&mut buf)) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(None),
            Err(source) => {
                return Err(CaptureError::Io {
                    what: "VIDIOC_DQBUF",
                    source,
                })
            }
        }
        let now = monotonic_ns();
        let Some(mapping) = self.buffers.get(buf.index as usize) else {
            return Err(CaptureError::BadBuffer(buf.index));
        };
        self.lent = Some(buf.index);
        let stamped = raw::timeval_ns(&buf.timestamp);
        let driver_timestamp = buf.flags & raw::BUF_FLAG_TIMESTAMP_MASK
            == raw::BUF_FLAG_TIMESTAMP_MONOTONIC
            && stamped > 0
            && stamped <= now;
        let dropped_before = match self.last_sequence {
            Some(last) => {
                let gap = buf.sequence.wrapping_sub(last).wrapping_sub(1);
                // A driver that restarts its count (or never counts) is no evidence of loss.
                if gap < 1 << 16 {
                    gap
                } else {
                    0
                }
            }
            None => 0,
        };
        self.last_sequence = Some(buf.sequence);
        Ok(Some(CapturedFrame {
            data: mapping.bytes(buf.bytesused as usize),
            sequence: buf.sequence,
            mono_ns: if driver_timestamp { stamped } else { now },
            driver_timestamp,
            dropped_before,
            damaged: buf.flags & raw::BUF_FLAG_ERROR != 0,
        }))
    }
}

impl<D: Driver> Drop for Capture<D> {
    fn drop(&mut self) {
        // Dequeues every buffer; a device already gone fails here, which changes nothing.
        let _ = self.driver.ioctl(Request::StreamOff);
    }
}

fn offered_formats<D: Driver>(driver: &mut D) -> Result<Vec<u32>, CaptureError> {
    let mut offered = Vec::new();
    // The driver ends the list with EINVAL; 64 formats is far more than any device has.
    for index in 0..64 {
        let mut desc = raw::FmtDesc {
            index,
            type_: raw::BUF_TYPE_VIDEO_CAPTURE,
            ..raw::FmtDesc::default()
        };
        match driver.ioctl(Request::EnumFormat(&mut desc)) {
            Ok(()) => offered.push(desc.pixelformat),
            Err(e) if e.raw_os_error() == Some(libc::EINVAL) => break,
            Err(source) => {
                return Err(CaptureError::Io {
                    what: "VIDIOC_ENUM_FMT",
                    source,
                })
            }
        }
    }
    Ok(offered)
}

/// Asks for `fps` where the driver lets the frame interval be set; the rate it set, or
/// `None` when it keeps its own.
fn set_frame_rate<D: Driver>(driver: &mut D, fps: f64) -> Result<Option<f64>, CaptureError> {
    let mut parm = raw::StreamParm {
        type_: raw::BUF_TYPE_VIDEO_CAPTURE,
        ..raw::StreamParm::default()
    };
    match driver.ioctl(Request::GetParm(&mut parm)) {
        Ok(()) => {}
        // Not every driver implements it; the device then runs at its own rate.
        Err(e)
            if e.raw_os_error() == Some(libc::ENOTTY) || e.raw_os_error() == Some(libc::EINVAL) =>
        {
            return Ok(None)
        }
        Err(source) => {
            return Err(CaptureError::Io {
                what: "VIDIOC_G_PARM",
                source,
            })
        }
    }
    // SAFETY (union access): `capture` is the member for the capture type.
    if unsafe { parm.parm.capture.capability } & raw::CAP_TIMEPERFRAME == 0 {
        return Ok(None);
    }
    // 1/fps as a fraction with a millisecond-of-a-frame resolution: 30 -> 1000/30000.
    let denominator = (fps * 1000.0).round().clamp(1.0, f64::from(u32::MAX)) as u32;
    parm.parm.capture.timeperframe = raw::Fract {
        numerator: 1000,
        denominator,
    };
    match driver.ioctl(Request::SetParm(&mut parm)) {
        Ok(()) => {}
        // A driver that claims the capability and then refuses the interval keeps its own rate;
        // the frames are no worse for it.
        Err(e)
            if e.raw_os_error() == Some(libc::EINVAL) || e.raw_os_error() == Some(libc::ENOTTY) =>
        {
            return Ok(None)
        }
        Err(source) => {
            return Err(CaptureError::Io {
                what: "VIDIOC_S_PARM",
                source,
            })
        }
    }
    // SAFETY: as above; the driver wrote back the interval it set.
    let set = unsafe { parm.parm.capture.timeperframe };
    Ok((set.numerator > 0 && set.denominator > 0)
        .then(|| f64::from(set.denominator) / f64::from(set.numerator)))
}

#[cfg(test)]
mod tests;
