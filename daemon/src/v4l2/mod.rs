//! V4L2 cameras: the kernel's capture interface, spoken directly.
//!
//! - [`raw`]: the structures and ioctl numbers of `<linux/videodev2.h>` (checked against the
//!   system's header by `tests/v4l2_abi.rs`).
//! - [`device`]: the [`Driver`](device::Driver) seam and the real device node behind it.
//! - [`capture`]: format negotiation and streaming through memory-mapped buffers.
//! - [`mjpeg`]: MJPEG frames to 8-bit luma.
//!
//! No V4L2 crate is used: `v4l` generates its bindings with bindgen (libclang at build time)
//! and `linuxvideo` does not hand out the buffers' timestamps or sequence numbers, which the
//! bus needs.

pub mod capture;
pub mod device;
pub mod mjpeg;
pub mod raw;

#[cfg(test)]
pub(crate) mod sim;
