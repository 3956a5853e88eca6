//! A simulated V4L2 capture driver that keeps the kernel's rules: buffers are queued before
//! they are filled, a queued buffer cannot be queued again, nothing is dequeued before
//! STREAMON, the list of formats ends with EINVAL, and the driver adjusts a format it cannot
//! do instead of failing.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::io;
use std::rc::Rc;
use std::time::Duration;

use crate::clock::monotonic_ns;

use super::device::{Driver, Mapping, Request};
use super::raw;

/// Default frame width.
pub(crate) const W: u32 = 64;
/// Default frame height.
pub(crate) const H: u32 = 48;

fn err(code: i32) -> io::Error {
    io::Error::from_raw_os_error(code)
}

/// A simulated capture driver.
pub(crate) struct Sim {
    pub(crate) card: &'static str,
    pub(crate) caps: u32,
    pub(crate) formats: Vec<u32>,
    /// The largest frame it can give; larger requests are cut down to it.
    pub(crate) max_size: (u32, u32),
    /// Formats with a smaller largest frame than `max_size`.
    pub(crate) format_max: Vec<(u32, (u32, u32))>,
    /// S_PARM fails with EINVAL although G_PARM claims TIMEPERFRAME.
    pub(crate) refuse_parm: bool,
    /// Bytes of padding at the end of every row.
    pub(crate) row_padding: u32,
    pub(crate) time_per_frame: bool,
    pub(crate) max_buffers: u32,
    pub(crate) timestamp_flags: u32,
    /// Sequence numbers it skips (frames it dropped).
    pub(crate) skip: Vec<u32>,
    /// The frame with this sequence number is flagged as damaged.
    pub(crate) damaged: Option<u32>,
    /// After this many frames the device is gone (ENODEV).
    pub(crate) gone_after: Option<u32>,
    /// Only this many frames are ever filled (the camera then stops delivering).
    pub(crate) frames: Option<u32>,
    /// The frames' bytes, in turn by sequence number (empty: a pattern of the number).
    pub(crate) contents: Vec<Vec<u8>>,

    pub(crate) format: raw::PixFormat,
    pub(crate) parm: raw::Fract,
    pub(crate) memory: Vec<(*mut u8, usize)>,
    pub(crate) queued: VecDeque<u32>,
    pub(crate) owned_by_driver: Vec<bool>,
    pub(crate) streaming: bool,
    pub(crate) sequence: u32,
    pub(crate) delivered: u32,
    pub(crate) log: Rc<RefCell<Vec<&'static str>>>,
}

impl Sim {
    pub(crate) fn new(formats: &[u32]) -> Self {
        Self {
            card: "Sim Cam",
            caps: raw::CAP_VIDEO_CAPTURE | raw::CAP_STREAMING,
            formats: formats.to_vec(),
            max_size: (W, H),
            format_max: Vec::new(),
            refuse_parm: false,
            row_padding: 0,
            time_per_frame: true,
            max_buffers: 8,
            timestamp_flags: raw::BUF_FLAG_TIMESTAMP_MONOTONIC,
            skip: Vec::new(),
            damaged: None,
            gone_after: None,
            frames: None,
            contents: Vec::new(),
            format: raw::PixFormat::default(),
            parm: raw::Fract {
                numerator: 1,
                denominator: 30,
            },
            memory: Vec::new(),
            queued: VecDeque::new(),
            owned_by_driver: Vec::new(),
            streaming: false,
            sequence: 0,
            delivered: 0,
            log: Rc::default(),
        }
    }

    fn gone(&self) -> bool {
        self.gone_after.is_some_and(|n| self.delivered >= n)
    }

    /// Writes frame `seq` into buffer `index`: byte (x, y) of row y is (x + y + seq) mod 251.
    fn fill(&mut self, index: u32, seq: u32) -> u32 {
        let (ptr, len) = self.memory[index as usize];
        if !self.contents.is_empty() {
            let content = &self.contents[seq as usize % self.contents.len()];
            let used = content.len().min(len);
            // SAFETY: `used <= len`, inside the allocation, which the capture does not read
            // while the driver owns the buffer.
            unsafe { std::ptr::copy_nonoverlapping(content.as_ptr(), ptr, used) };
            return used as u32;
        }
        let used = self.format.sizeimage as usize;
        assert!(used <= len);
        let stride = self.format.bytesperline as usize;
        for i in 0..used {
            let (y, x) = (i / stride.max(1), i % stride.max(1));
            // SAFETY: `i < used <= len`, inside the allocation; the capture does not read the
            // buffer while the driver owns it.
            unsafe { *ptr.add(i) = ((x + y + seq as usize) % 251) as u8 };
        }
        used as u32
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        for &(ptr, len) in &self.memory {
            // SAFETY: made by Box::into_raw of a boxed slice of `len` bytes, freed once.
            drop(unsafe { Box::from_raw(std::ptr::slice_from_raw_parts_mut(ptr, len)) });
        }
    }
}

impl Driver for Sim {
    fn ioctl(&mut self, request: Request<'_>) -> io::Result<()> {
        self.log.borrow_mut().push(request.name());
        if self.gone() {
            return Err(err(libc::ENODEV));
        }
        match request {
            Request::QueryCap(c) => {
                c.driver[..3].copy_from_slice(b"sim");
                c.card[..self.card.len()].copy_from_slice(self.card.as_bytes());
                c.capabilities = self.caps | raw::CAP_DEVICE_CAPS;
                c.device_caps = self.caps;
            }
            Request::EnumFormat(d) => {
                assert_eq!(d.type_, raw::BUF_TYPE_VIDEO_CAPTURE);
                match self.formats.get(d.index as usize) {
                    Some(&f) => d.pixelformat = f,
                    None => return Err(err(libc::EINVAL)),
                }
            }
            Request::SetFormat(f) => {
                assert_eq!(f.type_, raw::BUF_TYPE_VIDEO_CAPTURE);
                if !self.queued.is_empty() || self.streaming {
                    return Err(err(libc::EBUSY));
                }
                // SAFETY: the capture member, for the capture type.
                let pix = unsafe { &mut f.fmt.pix };
                if !self.formats.contains(&pix.pixelformat) {
                    pix.pixelformat = self.formats[0];
                }
                let max = self
                    .format_max
                    .iter()
                    .find(|(f, _)| *f == pix.pixelformat)
                    .map_or(self.max_size, |&(_, m)| m);
                pix.width = pix.width.min(max.0);
                pix.height = pix.height.min(max.1);
                pix.field = raw::FIELD_NONE;
                let bpp = match pix.pixelformat {
                    raw::PIX_FMT_GREY => 1,
                    raw::PIX_FMT_YUYV => 2,
                    _ => 0,
                };
                pix.bytesperline = if bpp > 0 {
                    pix.width * bpp + self.row_padding
                } else {
                    0
                };
                pix.sizeimage = if bpp > 0 {
                    pix.bytesperline * pix.height
                } else {
                    // Compressed: room for the largest frame, as drivers size it.
                    pix.width * pix.height
                };
                self.format = *pix;
            }
            Request::GetParm(p) => {
                // SAFETY: the capture member, for the capture type.
                let c = unsafe { &mut p.parm.capture };
                c.capability = if self.time_per_frame {
                    raw::CAP_TIMEPERFRAME
                } else {
                    0
                };
                c.timeperframe = self.parm;
            }
            Request::SetParm(p) => {
                if !self.time_per_frame || self.refuse_parm {
                    return Err(err(libc::EINVAL));
                }
                // SAFETY: as above.
                let c = unsafe { &mut p.parm.capture };
                // The device has 15 and 30 fps; it picks the nearest.
                let asked =
                    f64::from(c.timeperframe.denominator) / f64::from(c.timeperframe.numerator);
                self.parm = raw::Fract {
                    numerator: 1,
                    denominator: if asked > 22.5 { 30 } else { 15 },
                };
                c.timeperframe = self.parm;
            }
            Request::RequestBuffers(r) => {
                assert_eq!(r.memory, raw::MEMORY_MMAP);
                r.count = r.count.min(self.max_buffers);
                let len = (self.format.sizeimage as usize).div_ceil(4096) * 4096;
                for _ in 0..r.count {
                    let b = vec![0u8; len].into_boxed_slice();
                    self.memory.push((Box::into_raw(b) as *mut u8, len));
                    self.owned_by_driver.push(false);
                }
            }
            Request::QueryBuffer(b) => {
                let Some(&(_, len)) = self.memory.get(b.index as usize) else {
                    return Err(err(libc::EINVAL));
                };
                b.m.offset = b.index * 0x1000_0000;
                b.length = len as u32;
            }
            Request::Queue(b) => {
                assert_eq!(b.memory, raw::MEMORY_MMAP);
                let i = b.index as usize;
                if i >= self.memory.len() || self.owned_by_driver[i] {
                    return Err(err(libc::EINVAL));
                }
                self.owned_by_driver[i] = true;
                self.queued.push_back(b.index);
            }
            Request::Dequeue(b) => {
                if !self.streaming {
                    return Err(err(libc::EINVAL));
                }
                let Some(index) = self.queued.pop_front() else {
                    return Err(err(libc::EAGAIN));
                };
                while self.skip.contains(&self.sequence) {
                    self.sequence += 1;
                }
                let seq = self.sequence;
                self.sequence += 1;
                self.delivered += 1;
                self.owned_by_driver[index as usize] = false;
                b.index = index;
                b.bytesused = self.fill(index, seq);
                b.sequence = seq;
                b.flags = self.timestamp_flags
                    | if self.damaged == Some(seq) {
                        raw::BUF_FLAG_ERROR
                    } else {
                        0
                    };
                // Stamped 2 ms before it is dequeued.
                let t = monotonic_ns() - 2_000_000;
                b.timestamp = libc::timeval {
                    tv_sec: (t / 1_000_000_000) as libc::time_t,
                    tv_usec: ((t % 1_000_000_000) / 1000) as libc::suseconds_t,
                };
            }
            Request::StreamOn => self.streaming = true,
            Request::StreamOff => {
                self.streaming = false;
                self.queued.clear();
                self.owned_by_driver.iter_mut().for_each(|o| *o = false);
            }
        }
        Ok(())
    }

    fn map(&mut self, offset: u32, length: u32) -> io::Result<Mapping> {
        let index = (offset / 0x1000_0000) as usize;
        match self.memory.get(index) {
            Some(&(ptr, len)) if len == length as usize => {
                // SAFETY: the allocation lives until the Sim is dropped, after the capture's
                // mappings (field order of `Capture`).
                Ok(unsafe { Mapping::borrowed(ptr, len) })
            }
            _ => Err(err(libc::EINVAL)),
        }
    }

    fn wait(&mut self, _timeout: Duration) -> io::Result<bool> {
        if self.gone() {
            return Err(io::Error::new(io::ErrorKind::BrokenPipe, "gone"));
        }
        let more = self.frames.is_none_or(|n| self.delivered < n);
        Ok(self.streaming && !self.queued.is_empty() && more)
    }
}
