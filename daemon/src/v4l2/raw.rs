//! The V4L2 kernel ABI, as far as single-planar MMAP capture needs it: the structures,
//! constants and ioctl request numbers of `<linux/videodev2.h>`, declared by hand.
//!
//! Names are the kernel's without the `V4L2_` prefix (`V4L2_CAP_STREAMING` is
//! [`CAP_STREAMING`], `struct v4l2_buffer` is [`Buffer`]); struct fields keep their C names, with
//! a trailing `_` where the C name is a Rust keyword (`type_`, `priv_`). Anonymous unions that
//! only alias one integer (`ycbcr_enc`/`hsv_enc`, `request_fd`/`reserved`) are declared as their
//! first member. Every layout here is checked against the system's header by
//! `tests/v4l2_abi.rs`, which compiles a C program against it.
//!
//! Only the memory layout of the ABI lives here; opening devices, calling `ioctl` and mapping
//! buffers is the caller's business.

use std::ffi::{c_int, c_ulong, c_void};
use std::mem::size_of;

use libc::Ioctl;

// The `_IOC` encoding below is asm-generic's (2 direction bits at the top, then 14 size bits,
// then 8 type bits and 8 number bits; `_IOC_WRITE` = 1, `_IOC_READ` = 2). powerpc, mips, sparc,
// alpha and parisc use their own direction values and field widths, so their numbers would be
// wrong: refuse to build there rather than issue wrong ioctls.
#[cfg(not(any(
    target_arch = "x86_64",
    target_arch = "x86",
    target_arch = "aarch64",
    target_arch = "arm",
    target_arch = "riscv64",
    target_arch = "riscv32",
    target_arch = "loongarch64",
)))]
compile_error!(
    "v4l2::raw encodes ioctl numbers with the asm-generic _IOC layout, which this target \
     architecture does not use"
);

// ---------------------------------------------------------------------------------------------
// Enumerations and flags
// ---------------------------------------------------------------------------------------------

/// `V4L2_BUF_TYPE_VIDEO_CAPTURE` (`enum v4l2_buf_type`): single-planar video capture.
pub const BUF_TYPE_VIDEO_CAPTURE: u32 = 1;

/// `V4L2_MEMORY_MMAP` (`enum v4l2_memory`): buffers allocated by the driver and `mmap`ed.
pub const MEMORY_MMAP: u32 = 1;

/// `V4L2_FIELD_ANY` (`enum v4l2_field`): the driver chooses the field order.
pub const FIELD_ANY: u32 = 0;
/// `V4L2_FIELD_NONE` (`enum v4l2_field`): progressive frames, no fields.
pub const FIELD_NONE: u32 = 1;

/// `V4L2_CAP_VIDEO_CAPTURE`: a single-planar video capture device ([`Capability`] bits).
pub const CAP_VIDEO_CAPTURE: u32 = 0x0000_0001;
/// `V4L2_CAP_READWRITE`: the device supports `read()`.
pub const CAP_READWRITE: u32 = 0x0100_0000;
/// `V4L2_CAP_STREAMING`: the device supports the streaming I/O ioctls (REQBUFS, QBUF, ...).
pub const CAP_STREAMING: u32 = 0x0400_0000;
/// `V4L2_CAP_DEVICE_CAPS`: [`Capability::device_caps`] is filled in; when set, it, not
/// [`Capability::capabilities`] (which covers the whole physical device), describes the node
/// that was opened.
pub const CAP_DEVICE_CAPS: u32 = 0x8000_0000;

/// `V4L2_BUF_FLAG_MAPPED`: the buffer is mapped into this process.
pub const BUF_FLAG_MAPPED: u32 = 0x0000_0001;
/// `V4L2_BUF_FLAG_QUEUED`: the buffer is in the driver's incoming queue.
pub const BUF_FLAG_QUEUED: u32 = 0x0000_0002;
/// `V4L2_BUF_FLAG_DONE`: the buffer is filled and in the driver's outgoing queue.
pub const BUF_FLAG_DONE: u32 = 0x0000_0004;
/// `V4L2_BUF_FLAG_ERROR`: the buffer was dequeued but its data may be corrupted.
pub const BUF_FLAG_ERROR: u32 = 0x0000_0040;
/// `V4L2_BUF_FLAG_TIMESTAMP_MASK`: the bits that say which clock [`Buffer::timestamp`] is on.
pub const BUF_FLAG_TIMESTAMP_MASK: u32 = 0x0000_e000;
/// `V4L2_BUF_FLAG_TIMESTAMP_UNKNOWN`: the timestamp's clock is unknown.
pub const BUF_FLAG_TIMESTAMP_UNKNOWN: u32 = 0x0000_0000;
/// `V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC`: the timestamp is CLOCK_MONOTONIC.
pub const BUF_FLAG_TIMESTAMP_MONOTONIC: u32 = 0x0000_2000;
/// `V4L2_BUF_FLAG_TIMESTAMP_COPY`: the timestamp was copied from an output buffer.
pub const BUF_FLAG_TIMESTAMP_COPY: u32 = 0x0000_4000;
/// `V4L2_BUF_FLAG_TSTAMP_SRC_MASK`: the bits that say which moment the timestamp marks.
pub const BUF_FLAG_TSTAMP_SRC_MASK: u32 = 0x0007_0000;
/// `V4L2_BUF_FLAG_TSTAMP_SRC_EOF`: the timestamp marks the end of the frame (the last pixel).
pub const BUF_FLAG_TSTAMP_SRC_EOF: u32 = 0x0000_0000;
/// `V4L2_BUF_FLAG_TSTAMP_SRC_SOE`: the timestamp marks the start of the exposure.
pub const BUF_FLAG_TSTAMP_SRC_SOE: u32 = 0x0001_0000;

/// `V4L2_CAP_TIMEPERFRAME`: [`CaptureParm::timeperframe`] is supported. A bit of
/// [`CaptureParm::capability`], not of [`Capability::capabilities`] (where 0x1000 means
/// something else).
pub const CAP_TIMEPERFRAME: u32 = 0x1000;

/// `V4L2_FMT_FLAG_COMPRESSED`: a compressed format ([`FmtDesc::flags`]).
pub const FMT_FLAG_COMPRESSED: u32 = 0x0001;

// ---------------------------------------------------------------------------------------------
// Pixel formats
// ---------------------------------------------------------------------------------------------

/// `v4l2_fourcc(a, b, c, d)`: a pixel format code, `a` in the lowest byte.
pub const fn fourcc(a: u8, b: u8, c: u8, d: u8) -> u32 {
    (a as u32) | ((b as u32) << 8) | ((c as u32) << 16) | ((d as u32) << 24)
}

/// `V4L2_PIX_FMT_GREY`: 8-bit greyscale.
pub const PIX_FMT_GREY: u32 = fourcc(b'G', b'R', b'E', b'Y');
/// `V4L2_PIX_FMT_YUYV`: YUV 4:2:2 packed, Y0 U Y1 V.
pub const PIX_FMT_YUYV: u32 = fourcc(b'Y', b'U', b'Y', b'V');
/// `V4L2_PIX_FMT_MJPEG`: Motion-JPEG, one JPEG image per buffer.
pub const PIX_FMT_MJPEG: u32 = fourcc(b'M', b'J', b'P', b'G');
/// `V4L2_PIX_FMT_JPEG`: JFIF JPEG.
pub const PIX_FMT_JPEG: u32 = fourcc(b'J', b'P', b'E', b'G');

/// A fourcc code as its four characters, lowest byte first (`"YUYV"`); bytes that are not
/// printable ASCII are shown as `?` (so the big-endian flag, bit 31, shows as a trailing `?`).
pub fn fourcc_name(code: u32) -> String {
    code.to_le_bytes()
        .iter()
        .map(|&b| {
            if b.is_ascii_graphic() || b == b' ' {
                char::from(b)
            } else {
                '?'
            }
        })
        .collect()
}

/// A NUL-terminated byte array of a kernel structure ([`Capability::driver`],
/// [`FmtDesc::description`], ...) as a string: up to the first NUL (or the whole array), with
/// invalid UTF-8 replaced.
pub fn c_string(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

/// A `struct timeval` in ns (negative fields count as 0). For a buffer flagged
/// [`BUF_FLAG_TIMESTAMP_MONOTONIC`] this is CLOCK_MONOTONIC, the time base of the bus.
pub fn timeval_ns(tv: &libc::timeval) -> u64 {
    let sec = u64::try_from(tv.tv_sec).unwrap_or(0);
    let usec = u64::try_from(tv.tv_usec).unwrap_or(0);
    sec.saturating_mul(1_000_000_000)
        .saturating_add(usec.saturating_mul(1_000))
}

// ---------------------------------------------------------------------------------------------
// Structures
// ---------------------------------------------------------------------------------------------

/// `Default` as all zeros, the way the kernel's structures are initialised before an ioctl.
macro_rules! zeroed_default {
    ($($ty:ty),+ $(,)?) => {
        $(
            impl Default for $ty {
                fn default() -> Self {
                    // SAFETY: the type is `repr(C)` and made of integers, integer arrays,
                    // `libc::timeval` (two integers), raw pointers and unions of those only: all
                    // zeros is a valid value of each (a null pointer for the pointers).
                    unsafe { std::mem::zeroed() }
                }
            }
        )+
    };
}

/// `struct v4l2_capability`: what `VIDIOC_QUERYCAP` reports about a device.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Capability {
    /// Name of the driver module, NUL-terminated (see [`c_string`]).
    pub driver: [u8; 16],
    /// Name of the card, NUL-terminated.
    pub card: [u8; 32],
    /// Location of the device in the system, NUL-terminated.
    pub bus_info: [u8; 32],
    /// Kernel version, `KERNEL_VERSION(major, minor, patch)`.
    pub version: u32,
    /// Capabilities of the whole physical device (`CAP_*`).
    pub capabilities: u32,
    /// Capabilities of the opened node, valid if [`CAP_DEVICE_CAPS`] is in `capabilities`.
    pub device_caps: u32,
    /// Reserved, zero.
    pub reserved: [u32; 3],
}

/// `struct v4l2_fmtdesc`: one entry of `VIDIOC_ENUM_FMT`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FmtDesc {
    /// Number of the format to enumerate, set by the caller (0, 1, ... until `EINVAL`).
    pub index: u32,
    /// Buffer type, set by the caller ([`BUF_TYPE_VIDEO_CAPTURE`]).
    pub type_: u32,
    /// `FMT_FLAG_*`.
    pub flags: u32,
    /// Human-readable description, NUL-terminated.
    pub description: [u8; 32],
    /// The format's fourcc (`PIX_FMT_*`).
    pub pixelformat: u32,
    /// Media bus code to restrict the enumeration to, for media-controller devices; zero.
    pub mbus_code: u32,
    /// Reserved, zero.
    pub reserved: [u32; 3],
}

/// `struct v4l2_pix_format`: a single-planar image format.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PixFormat {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Fourcc (`PIX_FMT_*`).
    pub pixelformat: u32,
    /// Field order (`FIELD_*`).
    pub field: u32,
    /// Bytes per line including padding, for uncompressed formats; 0 lets the driver choose.
    pub bytesperline: u32,
    /// Bytes a buffer needs for one image (for compressed formats, the largest image).
    pub sizeimage: u32,
    /// `enum v4l2_colorspace`.
    pub colorspace: u32,
    /// Private data, depends on `pixelformat`; the C field `priv`.
    pub priv_: u32,
    /// `V4L2_PIX_FMT_FLAG_*`.
    pub flags: u32,
    /// `enum v4l2_ycbcr_encoding`; in C a union with `hsv_enc` (`enum v4l2_hsv_encoding`).
    pub ycbcr_enc: u32,
    /// `enum v4l2_quantization`.
    pub quantization: u32,
    /// `enum v4l2_xfer_func`.
    pub xfer_func: u32,
}

/// The union `fmt` of `struct v4l2_format`. Only the single-planar member is declared; the
/// others (multi-planar, overlay window, VBI, SDR, metadata) fit in `raw_data`.
#[repr(C)]
#[derive(Clone, Copy)]
pub union FormatUnion {
    /// For [`BUF_TYPE_VIDEO_CAPTURE`].
    pub pix: PixFormat,
    /// The whole union as bytes.
    pub raw_data: [u8; 200],
    /// Gives the union the alignment of the C one, whose overlay member holds pointers
    /// (`unsigned long` is pointer-aligned on every Linux ABI; unlike a pointer it keeps the
    /// type `Send`). Private, so that every union built outside this module has `pix` or
    /// `raw_data` written.
    _align: [c_ulong; 0],
}

/// `struct v4l2_format`: the argument of `VIDIOC_G_FMT` and `VIDIOC_S_FMT`.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct Format {
    /// Buffer type ([`BUF_TYPE_VIDEO_CAPTURE`]), which selects the member of `fmt`.
    pub type_: u32,
    /// The format; `fmt.pix` for [`BUF_TYPE_VIDEO_CAPTURE`].
    pub fmt: FormatUnion,
}

impl std::fmt::Debug for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut d = f.debug_struct("Format");
        d.field("type_", &self.type_);
        if self.type_ == BUF_TYPE_VIDEO_CAPTURE {
            // SAFETY: every member of the union starts at offset 0 and `pix` is 48 bytes of
            // `u32`s, which any bit pattern is. Each way of building a `Format` initialises
            // them: `Default` zeroes all 200 bytes, the kernel writes all of them, and the two
            // members that can be written outside this module, `pix` and `raw_data`, both
            // cover the first 48.
            d.field("pix", unsafe { &self.fmt.pix });
        }
        d.finish_non_exhaustive()
    }
}

/// `struct v4l2_requestbuffers`: the argument of `VIDIOC_REQBUFS`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RequestBuffers {
    /// Number of buffers wanted; the driver writes back how many it allocated (0 frees them).
    pub count: u32,
    /// Buffer type ([`BUF_TYPE_VIDEO_CAPTURE`]).
    pub type_: u32,
    /// Memory kind ([`MEMORY_MMAP`]).
    pub memory: u32,
    /// `V4L2_BUF_CAP_*`, written by the driver.
    pub capabilities: u32,
    /// `V4L2_MEMORY_FLAG_*`.
    pub flags: u8,
    /// Reserved, zero.
    pub reserved: [u8; 3],
}

/// `struct v4l2_timecode`: an SMPTE timecode of a buffer.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TimeCode {
    /// `V4L2_TC_TYPE_*`.
    pub type_: u32,
    /// `V4L2_TC_FLAG_*`.
    pub flags: u32,
    /// Frames, 0 to 23/24/29/49/59 by frame rate.
    pub frames: u8,
    /// Seconds, 0 to 59.
    pub seconds: u8,
    /// Minutes, 0 to 59.
    pub minutes: u8,
    /// Hours, 0 to 29.
    pub hours: u8,
    /// User bits, by `V4L2_TC_USERBITS_*`.
    pub userbits: [u8; 4],
}

/// The union `m` of `struct v4l2_buffer`: where the buffer's memory is, by
/// [`Buffer::memory`].
#[repr(C)]
#[derive(Clone, Copy)]
pub union BufferM {
    /// For [`MEMORY_MMAP`]: the offset to pass to `mmap`.
    pub offset: u32,
    /// For `V4L2_MEMORY_USERPTR`: the buffer's address.
    pub userptr: c_ulong,
    /// For multi-planar buffer types: the array of `struct v4l2_plane`.
    pub planes: *mut c_void,
    /// For `V4L2_MEMORY_DMABUF`: the DMA-BUF file descriptor.
    pub fd: i32,
}

/// `struct v4l2_buffer`: the argument of `VIDIOC_QUERYBUF`, `VIDIOC_QBUF` and `VIDIOC_DQBUF`.
///
/// On 32-bit targets `timestamp` has the C library's default `time_t`, as `libc::timeval` does;
/// the kernel accepts both the 32- and the 64-bit-`time_t` layouts (they have different sizes,
/// hence different ioctl numbers).
#[repr(C)]
#[derive(Clone, Copy)]
pub struct Buffer {
    /// Number of the buffer, 0 to [`RequestBuffers::count`] - 1.
    pub index: u32,
    /// Buffer type ([`BUF_TYPE_VIDEO_CAPTURE`]).
    pub type_: u32,
    /// Bytes of data in the buffer (for compressed formats, this image's size).
    pub bytesused: u32,
    /// `BUF_FLAG_*`.
    pub flags: u32,
    /// Field order of the image (`FIELD_*`).
    pub field: u32,
    /// When the frame was taken: the clock is given by `flags & BUF_FLAG_TIMESTAMP_MASK`, the
    /// moment by `flags & BUF_FLAG_TSTAMP_SRC_MASK` (see [`timeval_ns`]).
    pub timestamp: libc::timeval,
    /// SMPTE timecode, valid if `V4L2_BUF_FLAG_TIMECODE` is set.
    pub timecode: TimeCode,
    /// Frame counter set by the driver; gaps mean dropped frames.
    pub sequence: u32,
    /// Memory kind ([`MEMORY_MMAP`]), which selects the member of `m`.
    pub memory: u32,
    /// Where the buffer's memory is; `m.offset` for [`MEMORY_MMAP`].
    pub m: BufferM,
    /// Size of the buffer in bytes (not of its data: see `bytesused`).
    pub length: u32,
    /// Reserved, zero.
    pub reserved2: u32,
    /// Request file descriptor, with `V4L2_BUF_FLAG_REQUEST_FD`; in C a union with `reserved`.
    pub request_fd: i32,
}

impl std::fmt::Debug for Buffer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // SAFETY: every member of `m` starts at offset 0 and is at least 4 bytes long, so
        // whichever was written, the first 4 bytes are initialised; any bit pattern is a `u32`.
        let offset = unsafe { self.m.offset };
        f.debug_struct("Buffer")
            .field("index", &self.index)
            .field("type_", &self.type_)
            .field("bytesused", &self.bytesused)
            .field("flags", &format_args!("{:#x}", self.flags))
            .field("field", &self.field)
            .field("timestamp_ns", &timeval_ns(&self.timestamp))
            .field("timecode", &self.timecode)
            .field("sequence", &self.sequence)
            .field("memory", &self.memory)
            .field("m.offset", &offset)
            .field("length", &self.length)
            .field("request_fd", &self.request_fd)
            .finish_non_exhaustive()
    }
}

/// `struct v4l2_fract`: a fraction, `numerator / denominator`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Fract {
    /// Numerator.
    pub numerator: u32,
    /// Denominator.
    pub denominator: u32,
}

/// `struct v4l2_captureparm`: streaming parameters of a capture device.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CaptureParm {
    /// Supported modes ([`CAP_TIMEPERFRAME`]).
    pub capability: u32,
    /// Current mode (`V4L2_MODE_HIGHQUALITY`).
    pub capturemode: u32,
    /// Time per frame in seconds: the inverse of the frame rate, `1/30` for 30 fps.
    pub timeperframe: Fract,
    /// Driver-specific extensions, zero.
    pub extendedmode: u32,
    /// Number of buffers for `read()`.
    pub readbuffers: u32,
    /// Reserved, zero.
    pub reserved: [u32; 4],
}

/// The union `parm` of `struct v4l2_streamparm`. The output member is not declared; it fits in
/// `raw_data`.
#[repr(C)]
#[derive(Clone, Copy)]
pub union StreamParmUnion {
    /// For [`BUF_TYPE_VIDEO_CAPTURE`].
    pub capture: CaptureParm,
    /// The whole union as bytes.
    pub raw_data: [u8; 200],
}

/// `struct v4l2_streamparm`: the argument of `VIDIOC_G_PARM` and `VIDIOC_S_PARM`.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct StreamParm {
    /// Buffer type ([`BUF_TYPE_VIDEO_CAPTURE`]), which selects the member of `parm`.
    pub type_: u32,
    /// The parameters; `parm.capture` for [`BUF_TYPE_VIDEO_CAPTURE`].
    pub parm: StreamParmUnion,
}

impl std::fmt::Debug for StreamParm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut d = f.debug_struct("StreamParm");
        d.field("type_", &self.type_);
        if self.type_ == BUF_TYPE_VIDEO_CAPTURE {
            // SAFETY: both members start at offset 0 and `capture` is 40 bytes of `u32`s, which
            // any bit pattern is; `Default` zeroes all 200 bytes, the kernel writes all of
            // them, and both members cover the first 40.
            d.field("capture", unsafe { &self.parm.capture });
        }
        d.finish_non_exhaustive()
    }
}

/// `Debug` for a union: which member is valid depends on the enclosing structure, so none is
/// shown (the structures' `Debug` shows the valid one).
macro_rules! opaque_debug {
    ($($ty:ident),+ $(,)?) => {
        $(
            impl std::fmt::Debug for $ty {
                fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                    f.debug_struct(stringify!($ty)).finish_non_exhaustive()
                }
            }
        )+
    };
}

opaque_debug!(FormatUnion, BufferM, StreamParmUnion);

zeroed_default!(
    FormatUnion,
    Format,
    BufferM,
    Buffer,
    StreamParmUnion,
    StreamParm
);

// ---------------------------------------------------------------------------------------------
// ioctl request numbers
// ---------------------------------------------------------------------------------------------

/// `_IOC_WRITE`: user space writes the argument.
const IOC_WRITE: u32 = 1;
/// `_IOC_READ`: the kernel writes the argument.
const IOC_READ: u32 = 2;
/// `_IOC_SIZEBITS`.
const IOC_SIZEBITS: u32 = 14;

/// `_IOC(dir, type, nr, size)`, asm-generic layout.
const fn ioc(dir: u32, ty: u8, nr: u8, size: usize) -> Ioctl {
    assert!(size < 1 << IOC_SIZEBITS, "ioctl argument too large");
    // The value fits in 32 bits; `Ioctl` is `c_ulong` on glibc and `c_int` on musl, whose
    // `ioctl` takes the same bits as an `int`.
    ((dir << 30) | ((size as u32) << 16) | ((ty as u32) << 8) | nr as u32) as Ioctl
}

/// `_IOR(type, nr, T)`.
const fn ior<T>(ty: u8, nr: u8) -> Ioctl {
    ioc(IOC_READ, ty, nr, size_of::<T>())
}

/// `_IOW(type, nr, T)`.
const fn iow<T>(ty: u8, nr: u8) -> Ioctl {
    ioc(IOC_WRITE, ty, nr, size_of::<T>())
}

/// `_IOWR(type, nr, T)`.
const fn iowr<T>(ty: u8, nr: u8) -> Ioctl {
    ioc(IOC_READ | IOC_WRITE, ty, nr, size_of::<T>())
}

/// `VIDIOC_QUERYCAP`: fill a [`Capability`].
pub const VIDIOC_QUERYCAP: Ioctl = ior::<Capability>(b'V', 0);
/// `VIDIOC_ENUM_FMT`: fill the [`FmtDesc`] whose `index` and `type_` are set.
pub const VIDIOC_ENUM_FMT: Ioctl = iowr::<FmtDesc>(b'V', 2);
/// `VIDIOC_G_FMT`: read the current [`Format`] of `type_`.
pub const VIDIOC_G_FMT: Ioctl = iowr::<Format>(b'V', 4);
/// `VIDIOC_S_FMT`: set a [`Format`]; the driver adjusts it to what it can do and writes back.
pub const VIDIOC_S_FMT: Ioctl = iowr::<Format>(b'V', 5);
/// `VIDIOC_REQBUFS`: allocate (or, with count 0, free) buffers ([`RequestBuffers`]).
pub const VIDIOC_REQBUFS: Ioctl = iowr::<RequestBuffers>(b'V', 8);
/// `VIDIOC_QUERYBUF`: fill the [`Buffer`] of `index` (its `m.offset` and `length` for `mmap`).
pub const VIDIOC_QUERYBUF: Ioctl = iowr::<Buffer>(b'V', 9);
/// `VIDIOC_QBUF`: give a [`Buffer`] to the driver to fill.
pub const VIDIOC_QBUF: Ioctl = iowr::<Buffer>(b'V', 15);
/// `VIDIOC_DQBUF`: take a filled [`Buffer`] back (blocks unless the fd is non-blocking).
pub const VIDIOC_DQBUF: Ioctl = iowr::<Buffer>(b'V', 17);
/// `VIDIOC_STREAMON`: start streaming; the argument is a `c_int` buffer type.
pub const VIDIOC_STREAMON: Ioctl = iow::<c_int>(b'V', 18);
/// `VIDIOC_STREAMOFF`: stop streaming and dequeue every buffer; the argument is a `c_int` buffer
/// type.
pub const VIDIOC_STREAMOFF: Ioctl = iow::<c_int>(b'V', 19);
/// `VIDIOC_G_PARM`: read the streaming parameters ([`StreamParm`]).
pub const VIDIOC_G_PARM: Ioctl = iowr::<StreamParm>(b'V', 21);
/// `VIDIOC_S_PARM`: set the streaming parameters ([`StreamParm`]), e.g. the frame interval; the
/// driver writes back what it chose.
pub const VIDIOC_S_PARM: Ioctl = iowr::<StreamParm>(b'V', 22);

#[cfg(test)]
mod tests {
    use std::mem::{align_of, offset_of};

    use super::*;

    #[test]
    #[cfg(target_pointer_width = "64")]
    fn sizes_on_64_bit() {
        assert_eq!(size_of::<Capability>(), 104);
        assert_eq!(size_of::<FmtDesc>(), 64);
        assert_eq!(size_of::<PixFormat>(), 48);
        assert_eq!(size_of::<FormatUnion>(), 200);
        assert_eq!(align_of::<FormatUnion>(), 8);
        assert_eq!(offset_of!(Format, fmt), 8);
        assert_eq!(size_of::<Format>(), 208);
        assert_eq!(size_of::<RequestBuffers>(), 20);
        assert_eq!(size_of::<TimeCode>(), 16);
        assert_eq!(offset_of!(Buffer, timestamp), 24);
        assert_eq!(offset_of!(Buffer, m), 64);
        assert_eq!(offset_of!(Buffer, request_fd), 80);
        assert_eq!(size_of::<Buffer>(), 88);
        assert_eq!(size_of::<Fract>(), 8);
        assert_eq!(size_of::<CaptureParm>(), 40);
        assert_eq!(size_of::<StreamParm>(), 204);
    }

    #[test]
    #[cfg(target_pointer_width = "64")]
    fn ioctl_numbers_on_64_bit() {
        // From the kernel headers, as `printf("%#lx", VIDIOC_...)` shows them on x86_64 (and
        // aarch64). Compared as `u32`: `Ioctl` is `c_int` on musl.
        assert_eq!(VIDIOC_QUERYCAP as u32, 0x8068_5600);
        assert_eq!(VIDIOC_ENUM_FMT as u32, 0xc040_5602);
        assert_eq!(VIDIOC_G_FMT as u32, 0xc0d0_5604);
        assert_eq!(VIDIOC_S_FMT as u32, 0xc0d0_5605);
        assert_eq!(VIDIOC_REQBUFS as u32, 0xc014_5608);
        assert_eq!(VIDIOC_QUERYBUF as u32, 0xc058_5609);
        assert_eq!(VIDIOC_QBUF as u32, 0xc058_560f);
        assert_eq!(VIDIOC_DQBUF as u32, 0xc058_5611);
        assert_eq!(VIDIOC_G_PARM as u32, 0xc0cc_5615);
        assert_eq!(VIDIOC_S_PARM as u32, 0xc0cc_5616);
    }

    #[test]
    fn stream_ioctls_do_not_depend_on_the_word_size() {
        assert_eq!(VIDIOC_STREAMON as u32, 0x4004_5612);
        assert_eq!(VIDIOC_STREAMOFF as u32, 0x4004_5613);
    }

    #[test]
    fn fourcc_codes_and_names() {
        assert_eq!(PIX_FMT_YUYV, 0x5659_5559);
        assert_eq!(PIX_FMT_MJPEG, u32::from_le_bytes(*b"MJPG"));
        assert_eq!(fourcc_name(PIX_FMT_YUYV), "YUYV");
        assert_eq!(fourcc_name(PIX_FMT_GREY), "GREY");
        assert_eq!(fourcc_name(PIX_FMT_MJPEG), "MJPG");
        assert_eq!(fourcc_name(PIX_FMT_JPEG), "JPEG");
        assert_eq!(fourcc_name(fourcc(b'Y', b'1', b'6', b' ')), "Y16 ");
        assert_eq!(fourcc_name(PIX_FMT_YUYV | 1 << 31), "YUY?");
        assert_eq!(fourcc_name(0), "????");
    }

    #[test]
    fn c_strings() {
        let mut driver = [0u8; 16];
        driver[..8].copy_from_slice(b"uvcvideo");
        assert_eq!(c_string(&driver), "uvcvideo");
        assert_eq!(c_string(b"full"), "full");
        assert_eq!(c_string(&[0xff, b'a', 0, b'b']), "\u{fffd}a");
    }

    #[test]
    fn timevals_in_ns() {
        let tv = libc::timeval {
            tv_sec: 12,
            tv_usec: 345_678,
        };
        assert_eq!(timeval_ns(&tv), 12_345_678_000);
        let negative = libc::timeval {
            tv_sec: -1,
            tv_usec: 5,
        };
        assert_eq!(timeval_ns(&negative), 5_000);
    }

    #[test]
    fn defaults_are_zero_and_debug_reads_the_right_member() {
        let mut format = Format {
            type_: BUF_TYPE_VIDEO_CAPTURE,
            ..Format::default()
        };
        // SAFETY: `Default` zeroed the whole union, so `pix` is initialised.
        assert_eq!(unsafe { format.fmt.pix.width }, 0);
        format.fmt.pix = PixFormat {
            width: 640,
            height: 480,
            pixelformat: PIX_FMT_YUYV,
            ..PixFormat::default()
        };
        let text = format!("{format:?}");
        assert!(text.contains("width: 640"), "{text}");

        let mut buffer = Buffer::default();
        buffer.m.offset = 4096;
        buffer.flags = BUF_FLAG_TIMESTAMP_MONOTONIC;
        let text = format!("{buffer:?}");
        assert!(text.contains("m.offset: 4096"), "{text}");
        assert!(text.contains("flags: 0x2000"), "{text}");
        // SAFETY: `Default` zeroed the whole union; `planes` is a raw pointer, all zeros is null.
        assert!(unsafe { Buffer::default().m.planes }.is_null());

        let parm = StreamParm {
            type_: BUF_TYPE_VIDEO_CAPTURE,
            ..StreamParm::default()
        };
        assert!(format!("{parm:?}").contains("timeperframe"));
    }
}
