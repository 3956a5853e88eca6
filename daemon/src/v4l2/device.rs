//! The system calls behind a capture: a [`Driver`] takes typed V4L2 requests, maps buffers and
//! waits for a filled one. [`Device`] is the real one, a `/dev/video*` node; tests put a
//! simulated driver behind the same trait, so that everything above the `ioctl` call itself is
//! exercised without a camera.

use std::fs::{File, OpenOptions};
use std::io;
use std::os::fd::AsRawFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;
use std::time::Duration;

use super::raw;

/// One V4L2 request and the structure it reads and fills.
#[derive(Debug)]
pub enum Request<'a> {
    /// `VIDIOC_QUERYCAP`.
    QueryCap(&'a mut raw::Capability),
    /// `VIDIOC_ENUM_FMT`.
    EnumFormat(&'a mut raw::FmtDesc),
    /// `VIDIOC_S_FMT`: the driver adjusts the format to what it can do.
    SetFormat(&'a mut raw::Format),
    /// `VIDIOC_G_PARM`.
    GetParm(&'a mut raw::StreamParm),
    /// `VIDIOC_S_PARM`: the frame interval.
    SetParm(&'a mut raw::StreamParm),
    /// `VIDIOC_REQBUFS`.
    RequestBuffers(&'a mut raw::RequestBuffers),
    /// `VIDIOC_QUERYBUF`.
    QueryBuffer(&'a mut raw::Buffer),
    /// `VIDIOC_QBUF`.
    Queue(&'a mut raw::Buffer),
    /// `VIDIOC_DQBUF`.
    Dequeue(&'a mut raw::Buffer),
    /// `VIDIOC_STREAMON` for video capture.
    StreamOn,
    /// `VIDIOC_STREAMOFF` for video capture.
    StreamOff,
}

impl Request<'_> {
    /// The ioctl's name, for error messages.
    pub fn name(&self) -> &'static str {
        match self {
            Request::QueryCap(_) => "VIDIOC_QUERYCAP",
            Request::EnumFormat(_) => "VIDIOC_ENUM_FMT",
            Request::SetFormat(_) => "VIDIOC_S_FMT",
            Request::GetParm(_) => "VIDIOC_G_PARM",
            Request::SetParm(_) => "VIDIOC_S_PARM",
            Request::RequestBuffers(_) => "VIDIOC_REQBUFS",
            Request::QueryBuffer(_) => "VIDIOC_QUERYBUF",
            Request::Queue(_) => "VIDIOC_QBUF",
            Request::Dequeue(_) => "VIDIOC_DQBUF",
            Request::StreamOn => "VIDIOC_STREAMON",
            Request::StreamOff => "VIDIOC_STREAMOFF",
        }
    }
}

/// Buffer memory shared with the driver, readable while the mapping lives.
#[derive(Debug)]
pub struct Mapping {
    ptr: *const u8,
    len: usize,
    /// Whether dropping it unmaps it (a real mapping; a simulated driver owns its memory).
    unmap: bool,
}

// SAFETY: the mapping is plain memory; it is only read, and only by the thread that owns the
// capture, between a dequeue and the next queue of its buffer.
unsafe impl Send for Mapping {}

impl Mapping {
    /// Memory a simulated driver owns and keeps alive for as long as the mapping is used.
    ///
    /// # Safety
    /// `ptr` must point to `len` readable bytes that stay valid until the mapping is dropped.
    pub unsafe fn borrowed(ptr: *const u8, len: usize) -> Self {
        Self {
            ptr,
            len,
            unmap: false,
        }
    }

    /// Its first `len` bytes (all of it if `len` is larger).
    pub fn bytes(&self, len: usize) -> &[u8] {
        // SAFETY: `ptr` points to `self.len` readable bytes for the mapping's life (mmap's
        // contract, or `borrowed`'s).
        unsafe { std::slice::from_raw_parts(self.ptr, len.min(self.len)) }
    }

    /// Its length, bytes.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether it is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl Drop for Mapping {
    fn drop(&mut self) {
        if self.unmap {
            // SAFETY: `ptr`/`len` are exactly what mmap returned, unmapped once, here.
            unsafe { libc::munmap(self.ptr as *mut libc::c_void, self.len) };
        }
    }
}

/// What a capture needs from a V4L2 driver.
pub trait Driver {
    /// Carries out one request.
    fn ioctl(&mut self, request: Request<'_>) -> io::Result<()>;
    /// Maps `length` bytes of buffer memory at the driver's `offset`.
    fn map(&mut self, offset: u32, length: u32) -> io::Result<Mapping>;
    /// Waits up to `timeout` for a filled buffer: `true` when one can be dequeued.
    fn wait(&mut self, timeout: Duration) -> io::Result<bool>;
}

/// A V4L2 device node, opened non-blocking.
#[derive(Debug)]
pub struct Device {
    file: File,
}

impl Device {
    /// Opens `path` for capture.
    pub fn open(path: &Path) -> io::Result<Self> {
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NONBLOCK | libc::O_CLOEXEC)
            .open(path)?;
        Ok(Self { file })
    }

    fn call<T>(&self, number: libc::Ioctl, arg: *mut T) -> io::Result<()> {
        loop {
            // SAFETY: `number` is the request whose argument type is `T` (see `ioctl`), and
            // `arg` points to a live, exclusively borrowed `T`.
            let rc = unsafe { libc::ioctl(self.file.as_raw_fd(), number, arg) };
            if rc != -1 {
                return Ok(());
            }
            let e = io::Error::last_os_error();
            if e.kind() != io::ErrorKind::Interrupted {
                return Err(e);
            }
        }
    }
}

impl Driver for Device {
    fn ioctl(&mut self, request: Request<'_>) -> io::Result<()> {
        let mut buf_type: libc::c_int = raw::BUF_TYPE_VIDEO_CAPTURE as libc::c_int;
        match request {
            Request::QueryCap(c) => self.call(raw::VIDIOC_QUERYCAP, c),
            Request::EnumFormat(f) => self.call(raw::VIDIOC_ENUM_FMT, f),
            Request::SetFormat(f) => self.call(raw::VIDIOC_S_FMT, f),
            Request::GetParm(p) => self.call(raw::VIDIOC_G_PARM, p),
            Request::SetParm(p) => self.call(raw::VIDIOC_S_PARM, p),
            Request::RequestBuffers(r) => self.call(raw::VIDIOC_REQBUFS, r),
            Request::QueryBuffer(b) => self.call(raw::VIDIOC_QUERYBUF, b),
            Request::Queue(b) => self.call(raw::VIDIOC_QBUF, b),
            Request::Dequeue(b) => self.call(raw::VIDIOC_DQBUF, b),
            Request::StreamOn => self.call(raw::VIDIOC_STREAMON, &mut buf_type),
            Request::StreamOff => self.call(raw::VIDIOC_STREAMOFF, &mut buf_type),
        }
    }

    fn map(&mut self, offset: u32, length: u32) -> io::Result<Mapping> {
        // SAFETY: a fresh shared, read-only mapping of the device's buffer; nothing else in
        // this address space is touched.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                length as usize,
                libc::PROT_READ,
                libc::MAP_SHARED,
                self.file.as_raw_fd(),
                // The driver's cookie for the buffer, passed through as the kernel wants it.
                offset as libc::off_t,
            )
        };
        if ptr == libc::MAP_FAILED {
            return Err(io::Error::last_os_error());
        }
        Ok(Mapping {
            ptr: ptr as *const u8,
            len: length as usize,
            unmap: true,
        })
    }

    fn wait(&mut self, timeout: Duration) -> io::Result<bool> {
        let mut pfd = libc::pollfd {
            fd: self.file.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ms = libc::c_int::try_from(timeout.as_millis()).unwrap_or(libc::c_int::MAX);
        // SAFETY: one pollfd we own.
        let n = unsafe { libc::poll(&mut pfd, 1, ms) };
        if n == -1 {
            let e = io::Error::last_os_error();
            return if e.kind() == io::ErrorKind::Interrupted {
                Ok(false)
            } else {
                Err(e)
            };
        }
        if n == 0 {
            return Ok(false);
        }
        if pfd.revents & (libc::POLLERR | libc::POLLHUP | libc::POLLNVAL) != 0
            && pfd.revents & libc::POLLIN == 0
        {
            // An unregistered device (an unplugged USB camera) polls as EPOLLERR | EPOLLHUP
            // (v4l2-dev.c, v4l2_poll); so does a queue in a streaming error.
            return Err(io::Error::other(
                "the device reports an error (unplugged, or a streaming error)",
            ));
        }
        Ok(true)
    }
}
