//! The `frames` topic: camera frames published by a camera process or a simulator, subscribed
//! to by the daemon (the one topic it reads).
//!
//! A frame is large (up to [`MAX_FRAME_BYTES`]), so the service differs from the other topics
//! where memory demands it: few subscribers ([`FRAME_MAX_SUBSCRIBERS`]) with small buffers and
//! no history (a late subscriber has no use for an old frame). Overflow is safe as everywhere:
//! a daemon that falls behind loses its oldest frames, the camera never waits.

use core::mem::MaybeUninit;
use core::ptr::addr_of_mut;

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::{
    frame_format, service_name, topic, BusConfig, BusError, CameraFrame, Header, MAX_FRAME_BYTES,
    MAX_NODES, UTC_UNKNOWN,
};

/// Subscribers the `frames` topic accepts (the daemon, a recorder, a viewer).
pub const FRAME_MAX_SUBSCRIBERS: usize = 4;
/// Publishers (camera processes) the `frames` topic accepts.
pub const FRAME_MAX_PUBLISHERS: usize = 4;
/// Frames queued per subscriber before the oldest is dropped.
pub const FRAME_SUBSCRIBER_BUFFER: usize = 2;

/// Opens or creates the `frames` publish-subscribe service: whichever side starts first
/// creates it.
pub fn open_frames(
    node: &Node<ipc::Service>,
    bus: &BusConfig,
) -> Result<publish_subscribe::PortFactory<ipc::Service, CameraFrame, ()>, BusError> {
    let name = service_name(topic::FRAMES);
    let service_name = ServiceName::new(&name)
        .map_err(|e| BusError::Iceoryx(format!("service name {name:?}: {e:?}")))?;
    node.service_builder(&service_name)
        .publish_subscribe::<CameraFrame>()
        .history_size(0)
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(FRAME_SUBSCRIBER_BUFFER)
        .subscriber_max_borrowed_samples(1)
        .max_subscribers(FRAME_MAX_SUBSCRIBERS)
        .max_publishers(FRAME_MAX_PUBLISHERS)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| {
            BusError::Iceoryx(format!(
                "cannot open or create service {name:?} in domain {:?}: {e:?}",
                bus.domain
            ))
        })
}

/// Opens or creates the event service paired with `frames`.
pub fn open_frame_events(
    node: &Node<ipc::Service>,
    bus: &BusConfig,
) -> Result<event::PortFactory<ipc::Service>, BusError> {
    crate::open_event(node, bus, topic::FRAMES, true)
}

/// Why a frame was not published.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FrameError {
    /// Width, height, stride, format or byte count do not describe a frame that fits.
    Invalid(String),
    /// The bus refused the sample.
    Bus(String),
}

impl std::fmt::Display for FrameError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FrameError::Invalid(m) => write!(f, "invalid frame: {m}"),
            FrameError::Bus(m) => write!(f, "bus: {m}"),
        }
    }
}

impl std::error::Error for FrameError {}

/// A frame's description (everything but its pixels).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameInfo {
    /// The camera's configured id.
    pub camera_id: u32,
    /// CLOCK_MONOTONIC (ns) when the frame was taken.
    pub mono_ns: u64,
    /// Pixels per row.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Bytes per row in `data`.
    pub stride: u32,
    /// A [`frame_format`] code.
    pub format: u32,
    /// [`crate::frame_flags`] bits (0: an ordinary, laser-on frame).
    pub flags: u8,
}

impl FrameInfo {
    /// Checks that the frame is well formed and that `len` bytes are exactly `stride × height`
    /// and fit in a [`CameraFrame`].
    pub fn check(&self, len: usize) -> Result<(), String> {
        let bpp = frame_format::bytes_per_pixel(self.format)
            .ok_or_else(|| format!("unknown format code {}", self.format))?;
        if self.width == 0 || self.height == 0 {
            return Err("width and height must be > 0".to_string());
        }
        let row = self.width as usize * bpp;
        if (self.stride as usize) < row {
            return Err(format!(
                "stride {} is under one row ({row} bytes)",
                self.stride
            ));
        }
        let need = self.stride as usize * self.height as usize;
        if need > MAX_FRAME_BYTES {
            return Err(format!(
                "{need} bytes is more than a frame carries ({MAX_FRAME_BYTES})"
            ));
        }
        if len != need {
            return Err(format!("{len} bytes given, stride × height is {need}"));
        }
        Ok(())
    }
}

/// Publishes camera frames on `frames`, each written in place into a loaned sample.
pub struct FramePublisher {
    publisher: Publisher<ipc::Service, CameraFrame, ()>,
    notifier: Notifier<ipc::Service>,
    // The port factories keep the services open for as long as the ports live.
    service: publish_subscribe::PortFactory<ipc::Service, CameraFrame, ()>,
    _events: event::PortFactory<ipc::Service>,
    seq: u64,
}

impl std::fmt::Debug for FramePublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FramePublisher")
            .field("seq", &self.seq)
            .finish()
    }
}

impl FramePublisher {
    /// Opens (or creates) `frames` and its event service and a publisher on them.
    pub fn new(node: &Node<ipc::Service>, bus: &BusConfig) -> Result<Self, BusError> {
        let service = open_frames(node, bus)?;
        let events = open_frame_events(node, bus)?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| BusError::Iceoryx(format!("frames publisher: {e:?}")))?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(|e| BusError::Iceoryx(format!("frames notifier: {e:?}")))?;
        Ok(Self {
            publisher,
            notifier,
            service,
            _events: events,
            seq: 0,
        })
    }

    /// Subscribers attached now.
    pub fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Publishes one frame: checks `info` against `data`, loans a sample, writes the frame
    /// into it (the bytes past `data` zeroed), sends it and wakes the subscribers. Returns the
    /// frame's sequence number.
    pub fn publish(&mut self, info: &FrameInfo, data: &[u8]) -> Result<u64, FrameError> {
        info.check(data.len()).map_err(FrameError::Invalid)?;
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| FrameError::Bus(format!("loan: {e:?}")))?;
        self.seq += 1;
        let slot: &mut MaybeUninit<CameraFrame> = sample.payload_mut();
        let p = slot.as_mut_ptr();
        // SAFETY: `p` points to one properly aligned, writable CameraFrame in the loaned
        // sample. Every field is written below through raw field pointers (no reference to
        // uninitialised memory is made): the scalars and flags, the reserved bytes, `data.len()` bytes of
        // pixels (checked to fit) and zeros for the rest of `data`. After that the whole
        // payload is initialised and `assume_init` is sound.
        let sample = unsafe {
            addr_of_mut!((*p).header).write(Header::new(self.seq, info.mono_ns, UTC_UNKNOWN));
            addr_of_mut!((*p).camera_id).write(info.camera_id);
            addr_of_mut!((*p).width).write(info.width);
            addr_of_mut!((*p).height).write(info.height);
            addr_of_mut!((*p).stride).write(info.stride);
            addr_of_mut!((*p).byte_len).write(data.len() as u32);
            addr_of_mut!((*p).format).write(info.format);
            addr_of_mut!((*p).flags).write(info.flags);
            addr_of_mut!((*p).reserved).write([0; 7]);
            let pixels = addr_of_mut!((*p).data).cast::<u8>();
            core::ptr::copy_nonoverlapping(data.as_ptr(), pixels, data.len());
            core::ptr::write_bytes(pixels.add(data.len()), 0, MAX_FRAME_BYTES - data.len());
            sample.assume_init()
        };
        sample
            .send()
            .map_err(|e| FrameError::Bus(format!("send: {e:?}")))?;
        self.notifier
            .notify()
            .map_err(|e| FrameError::Bus(format!("notify: {e:?}")))?;
        Ok(self.seq)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(width: u32, height: u32, stride: u32, format: u32) -> FrameInfo {
        FrameInfo {
            camera_id: 0,
            mono_ns: 1,
            width,
            height,
            stride,
            format,
            flags: 0,
        }
    }

    #[test]
    fn frame_descriptions_are_checked() {
        assert_eq!(info(4, 2, 4, frame_format::GRAY8).check(8), Ok(()));
        assert_eq!(info(4, 2, 10, frame_format::YUYV).check(20), Ok(()));
        assert!(info(4, 2, 4, 9).check(8).unwrap_err().contains("format"));
        assert!(info(4, 2, 7, frame_format::YUYV)
            .check(14)
            .unwrap_err()
            .contains("stride"));
        assert!(info(4, 2, 4, frame_format::GRAY8)
            .check(7)
            .unwrap_err()
            .contains("7 bytes"));
        assert!(info(1920, 1080, 5760, frame_format::RGB8)
            .check(5760 * 1080)
            .unwrap_err()
            .contains("more than"));
        assert!(info(0, 2, 4, frame_format::GRAY8).check(0).is_err());
    }

    #[test]
    fn a_published_frame_arrives_whole_in_a_subscriber() {
        let domain = format!("umbra-frames-test-{}", std::process::id());
        let bus = BusConfig::with_domain(&domain);
        let node = crate::create_node(&bus, "frames-test", false).unwrap();
        let subscriber = open_frames(&node, &bus)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let mut publisher = FramePublisher::new(&node, &bus).unwrap();
        assert_eq!(publisher.subscribers(), 1);
        let pixels: Vec<u8> = (0..6 * 3).map(|i| i as u8 + 1).collect();
        let frame = FrameInfo {
            camera_id: 7,
            mono_ns: 42,
            flags: crate::frame_flags::LASER_OFF,
            ..info(6, 3, 6, frame_format::GRAY8)
        };
        assert_eq!(publisher.publish(&frame, &pixels), Ok(1));
        assert!(matches!(
            publisher.publish(&frame, &pixels[1..]),
            Err(FrameError::Invalid(_))
        ));
        let sample = subscriber.receive().unwrap().expect("a frame");
        let got: &CameraFrame = sample.payload();
        assert_eq!((got.camera_id, got.width, got.height), (7, 6, 3));
        assert_eq!((got.stride, got.format), (6, frame_format::GRAY8));
        assert_eq!(
            (got.flags, got.reserved),
            (crate::frame_flags::LASER_OFF, [0; 7])
        );
        assert_eq!((got.header.seq, got.header.mono_ns), (1, 42));
        assert_eq!(got.bytes(), &pixels[..]);
        assert!(got.data[pixels.len()..].iter().all(|&b| b == 0));
        assert!(subscriber.receive().unwrap().is_none());
        // Leave nothing of the test's domain in /dev/shm: the ports and node first, then the
        // node counter iceoryx2 keeps per domain.
        drop((sample, subscriber, publisher, node));
        let config = bus.iceoryx_config().unwrap();
        // SAFETY: the domain is this test process's own, and its node is gone.
        unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&config) }.unwrap();
    }
}
