//! Camera frames as the detector sees them: a borrowed view of 8-bit pixels in one of the
//! formats the cameras deliver (Gray8, RGB8, YUYV 4:2:2), and the single 8-bit channel the
//! detector reads from it, sampled in place (no copy for any format). An owned [`Image`] holds
//! frames read from files. Pure: no I/O.

use std::borrow::Cow;

use thiserror::Error;

use super::rig::Channel;

/// Pixel layout of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    /// One byte per pixel.
    Gray8,
    /// Three bytes per pixel: R, G, B.
    Rgb8,
    /// YUYV 4:2:2 (V4L2 `YUYV`): Y0 U Y1 V for each pair of pixels; width must be even.
    Yuyv,
}

impl PixelFormat {
    /// Bytes per pixel (YUYV: 2 on average).
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Gray8 => 1,
            PixelFormat::Rgb8 => 3,
            PixelFormat::Yuyv => 2,
        }
    }
}

/// Why bytes do not make a frame.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum FrameError {
    /// Zero or oversized dimensions.
    #[error("frame size {width}x{height} is not usable")]
    BadSize {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// The stride is shorter than one row.
    #[error("stride {stride} is shorter than a row of {row} bytes")]
    BadStride {
        /// Given stride.
        stride: usize,
        /// Bytes in one row.
        row: usize,
    },
    /// Too few bytes for the size and stride.
    #[error("{len} bytes are too few for the frame ({needed} needed)")]
    TooShort {
        /// Bytes given.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
    /// YUYV with an odd width.
    #[error("YUYV frames need an even width, got {0}")]
    OddYuyvWidth(u32),
}

/// A borrowed camera frame.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Pixel layout.
    pub format: PixelFormat,
    /// The pixel bytes, row after row.
    pub data: &'a [u8],
    /// Bytes from one row's start to the next's.
    pub stride: usize,
}

impl<'a> Frame<'a> {
    /// Checks that `data` holds a `width`×`height` frame of `format` with rows `stride` bytes
    /// apart.
    pub fn new(
        width: u32,
        height: u32,
        format: PixelFormat,
        data: &'a [u8],
        stride: usize,
    ) -> Result<Self, FrameError> {
        if width == 0 || height == 0 || width > 32_768 || height > 32_768 {
            return Err(FrameError::BadSize { width, height });
        }
        if format == PixelFormat::Yuyv && width & 1 == 1 {
            return Err(FrameError::OddYuyvWidth(width));
        }
        let row = width as usize * format.bytes_per_pixel();
        if stride < row {
            return Err(FrameError::BadStride { stride, row });
        }
        let needed = stride * (height as usize - 1) + row;
        if data.len() < needed {
            return Err(FrameError::TooShort {
                len: data.len(),
                needed,
            });
        }
        Ok(Self {
            width,
            height,
            format,
            data,
            stride,
        })
    }

    /// Whether the fields describe a frame its bytes fill (always, for frames made by
    /// [`Frame::new`]; the fields are public, so a frame built by hand is checked again before
    /// the detector reads it).
    pub fn is_consistent(&self) -> bool {
        Self::new(self.width, self.height, self.format, self.data, self.stride).is_ok()
    }

    /// Whether this is a consistent frame of `camera`'s size: the only frames its rig's
    /// detection reads.
    pub fn fits(&self, camera: &super::Intrinsics) -> bool {
        self.width == camera.width && self.height == camera.height && self.is_consistent()
    }

    /// A tightly packed frame (stride = one row).
    pub fn packed(
        width: u32,
        height: u32,
        format: PixelFormat,
        data: &'a [u8],
    ) -> Result<Self, FrameError> {
        Self::new(
            width,
            height,
            format,
            data,
            width as usize * format.bytes_per_pixel(),
        )
    }

    /// The 8-bit channel the detector reads, sampled in place.
    pub fn channel(&self, channel: Channel) -> ChannelView<'a> {
        ChannelView {
            frame: *self,
            channel,
        }
    }

    /// The channel as a packed Gray8 buffer: borrowed without copying when the frame is already
    /// packed Gray8, converted otherwise.
    pub fn to_gray8(&self, channel: Channel) -> Cow<'a, [u8]> {
        let (w, h) = (self.width as usize, self.height as usize);
        if self.format == PixelFormat::Gray8 && self.stride == w {
            return Cow::Borrowed(&self.data[..w * h]);
        }
        let view = self.channel(channel);
        let mut out = Vec::with_capacity(w * h);
        for y in 0..h as u32 {
            for x in 0..w as u32 {
                out.push(view.get(x, y));
            }
        }
        Cow::Owned(out)
    }
}

/// One 8-bit channel of a frame, read pixel by pixel without conversion of the whole frame (the
/// detector reads a few thousand pixels of a million).
#[derive(Debug, Clone, Copy)]
pub struct ChannelView<'a> {
    frame: Frame<'a>,
    channel: Channel,
}

impl ChannelView<'_> {
    /// Width, pixels.
    pub fn width(&self) -> u32 {
        self.frame.width
    }

    /// Height, pixels.
    pub fn height(&self) -> u32 {
        self.frame.height
    }

    /// The channel's value at pixel `(x, y)`, which must be inside the frame (checked by the
    /// slice index; the detector only asks for pixels it has clipped to the image).
    #[inline]
    pub fn get(&self, x: u32, y: u32) -> u8 {
        let f = &self.frame;
        let row = y as usize * f.stride;
        match f.format {
            PixelFormat::Gray8 => f.data[row + x as usize],
            PixelFormat::Rgb8 => {
                let p = row + 3 * x as usize;
                let (r, g, b) = (f.data[p], f.data[p + 1], f.data[p + 2]);
                match self.channel {
                    Channel::Luma => luma(r, g, b),
                    Channel::Red => r,
                    Channel::Green => g,
                    Channel::Blue => b,
                }
            }
            PixelFormat::Yuyv => {
                let pair = row + 4 * (x as usize / 2);
                let yv = f.data[pair + 2 * (x as usize & 1)];
                match self.channel {
                    Channel::Luma => yv,
                    c => {
                        let (u, v) = (f.data[pair + 1], f.data[pair + 3]);
                        yuv_channel(yv, u, v, c)
                    }
                }
            }
        }
    }
}

/// Rec. 601 luma from RGB, integer arithmetic.
#[inline]
fn luma(r: u8, g: u8, b: u8) -> u8 {
    ((77 * r as u32 + 150 * g as u32 + 29 * b as u32 + 128) >> 8) as u8
}

/// One RGB channel from BT.601 limited-range YUV (as V4L2 YUYV cameras send it).
#[inline]
fn yuv_channel(y: u8, u: u8, v: u8, channel: Channel) -> u8 {
    let c = 298 * (y as i32 - 16);
    let d = u as i32 - 128;
    let e = v as i32 - 128;
    let value = match channel {
        Channel::Red => (c + 409 * e + 128) >> 8,
        Channel::Green => (c - 100 * d - 208 * e + 128) >> 8,
        Channel::Blue => (c + 516 * d + 128) >> 8,
        Channel::Luma => return y,
    };
    value.clamp(0, 255) as u8
}

/// An owned frame (read from a file, or rendered).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Pixel layout.
    pub format: PixelFormat,
    /// Packed pixel bytes.
    pub data: Vec<u8>,
}

impl Image {
    /// Borrows it as a frame.
    pub fn as_frame(&self) -> Frame<'_> {
        Frame {
            width: self.width,
            height: self.height,
            format: self.format,
            data: &self.data,
            stride: self.width as usize * self.format.bytes_per_pixel(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gray_is_borrowed_and_others_are_sampled() {
        let gray = [1u8, 2, 3, 4, 5, 6];
        let f = Frame::packed(3, 2, PixelFormat::Gray8, &gray).unwrap();
        assert!(matches!(f.to_gray8(Channel::Luma), Cow::Borrowed(_)));
        assert_eq!(f.channel(Channel::Red).get(2, 1), 6);

        let rgb = [10u8, 20, 30, 200, 100, 50];
        let f = Frame::packed(2, 1, PixelFormat::Rgb8, &rgb).unwrap();
        assert_eq!(f.channel(Channel::Red).get(1, 0), 200);
        assert_eq!(f.channel(Channel::Blue).get(0, 0), 30);
        assert_eq!(f.channel(Channel::Luma).get(1, 0), luma(200, 100, 50));

        let yuyv = [16u8, 128, 235, 128];
        let f = Frame::packed(2, 1, PixelFormat::Yuyv, &yuyv).unwrap();
        let luma_view = f.channel(Channel::Luma);
        assert_eq!((luma_view.get(0, 0), luma_view.get(1, 0)), (16, 235));
        assert_eq!(f.channel(Channel::Red).get(0, 0), 0);
        assert_eq!(f.channel(Channel::Red).get(1, 0), 255);
        assert_eq!(f.to_gray8(Channel::Luma).as_ref(), &[16, 235]);
    }

    #[test]
    fn sizes_are_checked() {
        let b = [0u8; 10];
        assert!(matches!(
            Frame::packed(4, 3, PixelFormat::Gray8, &b),
            Err(FrameError::TooShort { .. })
        ));
        assert!(matches!(
            Frame::new(4, 2, PixelFormat::Gray8, &b, 3),
            Err(FrameError::BadStride { .. })
        ));
        assert!(matches!(
            Frame::packed(3, 1, PixelFormat::Yuyv, &b),
            Err(FrameError::OddYuyvWidth(3))
        ));
        assert!(Frame::new(4, 2, PixelFormat::Gray8, &b, 6).is_ok());
    }
}
