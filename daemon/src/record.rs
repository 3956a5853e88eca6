//! The input record: every event the core steps, written while the daemon runs
//! (`umbrad --record PATH`) and read back by `umbrad replay PATH`.
//!
//! The file is [MCAP](https://mcap.dev) (profile `umbra`), the container ROS 2 bags and
//! Foxglove use, so `mcap info`, `mcap cat` and Foxglove open it: a header, one metadata record
//! `umbra` (umbra's version, [`RECORD_SCHEMA`], the bus schema, the config file's path and
//! text), then one message per core event, on a channel per kind of event (`core/start`,
//! `core/tick`, `gps/port`, `sonar/port`, `laser/plane`, `laser/sight`, `devices/report`,
//! `core/control`, `fusion/odometry`, `fusion/imu`). A message is the event in
//! [postcard](https://docs.rs/postcard) encoding (`umbra.CoreEvent`), its `log_time`
//! the CLOCK_MONOTONIC ns when the core stepped it, its `publish_time` the event's own time.
//! Messages are written unchunked, so a file cut short (a crash, a power cut) is read up to
//! its last whole message.
//!
//! With `--record-frames` the camera threads also write every frame they solve, as it was
//! captured (channel `laser/frame`, [`FrameRecord`]); `umbrad replay --frames DIR` writes them
//! out as image files beside each camera's rig, for `umbrad laser-solve`. The rigs' texts are in
//! the metadata (`rig.<camera id>`) whether or not frames are recorded.
//!
//! The core thread only appends encoded events to a buffer (the camera threads to another, so
//! that a frame's copy never holds up the core); a writer thread of its own moves them to the
//! file every [`DRAIN`], flushes it to the kernel, and syncs it to the disk every [`SYNC`]: a
//! power cut loses at most the last second.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use thiserror::Error;

use crate::contract::CoreEvent;
use crate::laser::{Frame, Image, PixelFormat};

/// The version of the record's contents (the events' encoding). A record of another version
/// is refused, never misread. (2: a device report carries the port's latency settings. 3: the
/// GPS receiver's time moves only with its port's `Due` traffic, no longer with the core's
/// ticks.)
pub const RECORD_SCHEMA: u32 = 3;
/// The MCAP profile of an umbra record.
pub const PROFILE: &str = "umbra";
/// How often the writer thread moves events to the file and flushes it.
pub const DRAIN: Duration = Duration::from_millis(200);
/// How often the writer thread syncs the file to the disk.
pub const SYNC: Duration = Duration::from_secs(1);

/// The channels, in the order of [`channel_of`]'s codes.
const CHANNELS: [&str; 11] = [
    "core/start",
    "core/tick",
    "gps/port",
    "sonar/port",
    "laser/plane",
    "devices/report",
    "laser/frame",
    "core/control",
    "fusion/odometry",
    "laser/sight",
    "fusion/imu",
];
/// The frames' channel, an index into [`CHANNELS`].
const FRAME_CHANNEL: usize = 6;
/// The frames' encoding (see [`FrameRecord`]).
const FRAME_ENCODING: &str = "umbra-frame";

/// Which channel an event goes on (an index into [`CHANNELS`]).
fn channel_of(event: &CoreEvent) -> usize {
    match event {
        CoreEvent::Start { .. } => 0,
        CoreEvent::Tick { .. } => 1,
        CoreEvent::Gps(_) => 2,
        CoreEvent::Sonar(_) => 3,
        CoreEvent::Plane(_) => 4,
        CoreEvent::Device(_) => 5,
        CoreEvent::Control(_) => 7,
        CoreEvent::Odometry(_) => 8,
        CoreEvent::Sight(_) => 9,
        CoreEvent::Imu(_) => 10,
    }
}

/// What the record says about itself.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordHeader {
    /// The umbrad version that wrote it.
    pub umbra_version: String,
    /// [`RECORD_SCHEMA`] of the writer.
    pub record_schema: u32,
    /// The bus schema of the writer (`umbra/v<schema>/...`).
    pub bus_schema: u32,
    /// The config file the daemon ran with.
    pub config_path: PathBuf,
    /// Its text.
    pub config: String,
    /// Each camera's rig file text, by camera id.
    pub rigs: BTreeMap<u32, String>,
}

impl RecordHeader {
    /// The header of a record written by this umbrad with `config` (from `config_path`).
    pub fn new(config_path: &Path, config: String) -> Self {
        Self {
            umbra_version: env!("CARGO_PKG_VERSION").to_string(),
            record_schema: RECORD_SCHEMA,
            bus_schema: umbra_msg::SCHEMA_VERSION,
            config_path: config_path.to_path_buf(),
            config,
            rigs: BTreeMap::new(),
        }
    }

    fn to_metadata(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("umbra_version".to_string(), self.umbra_version.clone()),
            ("record_schema".to_string(), self.record_schema.to_string()),
            ("bus_schema".to_string(), self.bus_schema.to_string()),
            (
                "config_path".to_string(),
                self.config_path.display().to_string(),
            ),
            ("config".to_string(), self.config.clone()),
        ])
        .into_iter()
        .chain(
            self.rigs
                .iter()
                .map(|(id, text)| (format!("rig.{id}"), text.clone())),
        )
        .collect()
    }

    fn from_metadata(m: &BTreeMap<String, String>) -> Result<Self, ReadError> {
        let field = |key: &str| {
            m.get(key)
                .cloned()
                .ok_or_else(|| ReadError::Invalid(format!("the umbra metadata has no {key}")))
        };
        let number = |key: &str| -> Result<u32, ReadError> {
            field(key)?.parse().map_err(|_| {
                ReadError::Invalid(format!("the umbra metadata's {key} is not a number"))
            })
        };
        Ok(Self {
            umbra_version: field("umbra_version")?,
            record_schema: number("record_schema")?,
            bus_schema: number("bus_schema")?,
            config_path: PathBuf::from(field("config_path")?),
            config: field("config")?,
            rigs: m
                .iter()
                .filter_map(|(k, v)| Some((k.strip_prefix("rig.")?.parse().ok()?, v.clone())))
                .collect(),
        })
    }
}

/// Why a record could not be written.
#[derive(Debug, Error)]
pub enum RecordError {
    /// The file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// The record's path.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("{path}: {detail}")]
    Mcap {
        /// The record's path.
        path: PathBuf,
        /// What the writer said.
        detail: String,
    },
}

impl RecordError {
    /// The writer's error; an I/O error keeps the system's words.
    fn from_mcap(path: &Path, e: mcap::McapError) -> Self {
        match e {
            mcap::McapError::Io(source) => RecordError::Io {
                path: path.to_path_buf(),
                source,
            },
            e => RecordError::Mcap {
                path: path.to_path_buf(),
                detail: e.to_string(),
            },
        }
    }
}

/// Events encoded on the core thread, waiting for the writer thread.
#[derive(Debug, Default)]
struct Pending {
    /// (channel, log_time, publish_time, end offset in `data`) per event.
    index: Vec<(usize, u64, u64, usize)>,
    data: Vec<u8>,
}

/// The writing side: [`Recorder::write`] on the core thread, the file on a thread of its own.
#[derive(Debug)]
pub struct Recorder {
    pending: Arc<Mutex<Pending>>,
    frames: Arc<Mutex<Pending>>,
    done: Arc<AtomicBool>,
    /// Set by the writer thread when the file could not be written: the recording stopped,
    /// and events are no longer kept.
    failed: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<u64, RecordError>>>,
    path: PathBuf,
    /// Whether the cameras' frames are recorded too.
    with_frames: bool,
}

type McapWriter = mcap::Writer<BufWriter<File>>;

impl Recorder {
    /// Creates (or truncates) `path`, writes the header, and starts the writer thread.
    pub fn create(path: &Path, header: &RecordHeader) -> Result<Self, RecordError> {
        let io = |source| RecordError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mcap_err = |e| RecordError::from_mcap(path, e);
        let file = File::create(path).map_err(io)?;
        let sync = file.try_clone().map_err(io)?;
        let mut writer = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(format!("umbrad {}", env!("CARGO_PKG_VERSION")))
            .use_chunks(false)
            .disable_seeking(true)
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: PROFILE.to_string(),
                metadata: header.to_metadata(),
            })
            .map_err(mcap_err)?;
        let schema = writer
            .add_schema(
                "umbra.CoreEvent",
                "rust-postcard",
                b"umbrad::contract::CoreEvent, postcard 1 encoding; see daemon/src/contract.rs",
            )
            .map_err(mcap_err)?;
        let frame_schema = writer
            .add_schema(
                "umbra.FrameRecord",
                FRAME_ENCODING,
                b"little-endian camera_id u32, mono_ns u64, width u32, height u32, format u8 \
                  (0 Gray8, 1 Rgb8, 2 YUYV), laser_off u8 (0 on, 1 off, 2 not known), then the \
                  packed rows; see daemon/src/record.rs",
            )
            .map_err(mcap_err)?;
        let mut channels = [0u16; CHANNELS.len()];
        for (i, (id, topic)) in channels.iter_mut().zip(CHANNELS).enumerate() {
            let (schema, encoding) = if i == FRAME_CHANNEL {
                (frame_schema, FRAME_ENCODING)
            } else {
                (schema, "rust-postcard")
            };
            *id = writer
                .add_channel(schema, topic, encoding, &BTreeMap::new())
                .map_err(mcap_err)?;
        }
        writer.flush().map_err(mcap_err)?;
        let pending = Arc::new(Mutex::new(Pending::default()));
        let frames = Arc::new(Mutex::new(Pending::default()));
        let done = Arc::new(AtomicBool::new(false));
        let failed = Arc::new(AtomicBool::new(false));
        let thread = {
            let (pending, done, failed) = (pending.clone(), done.clone(), failed.clone());
            let frames = frames.clone();
            let path = path.to_path_buf();
            std::thread::Builder::new()
                .name("umbrad-record".to_string())
                .spawn(move || {
                    let sources = [&*pending, &*frames];
                    let result = write_loop(writer, sync, channels, sources, &done, &path);
                    if let Err(e) = &result {
                        // The daemon goes on without its record; say so at once.
                        tracing::error!(error = %e, "recording stopped");
                        failed.store(true, Ordering::Release);
                        for buffer in [&pending, &frames] {
                            if let Ok(mut p) = buffer.lock() {
                                *p = Pending::default();
                            }
                        }
                    }
                    result
                })
                .map_err(io)?
        };
        Ok(Self {
            pending,
            frames,
            done,
            failed,
            thread: Some(thread),
            path: path.to_path_buf(),
            with_frames: false,
        })
    }

    /// Records the cameras' frames too (`--record-frames`).
    pub fn with_frames(mut self) -> Self {
        self.with_frames = true;
        self
    }

    /// Appends `event`, stepped at `log_time` (CLOCK_MONOTONIC ns). Never blocks on the disk.
    pub fn write(&self, log_time: u64, event: &CoreEvent) {
        if self.failed.load(Ordering::Relaxed) {
            return;
        }
        let Ok(mut pending) = self.pending.lock() else {
            return;
        };
        let Pending { index, data } = &mut *pending;
        let start = data.len();
        match postcard::to_io(event, &mut *data) {
            Ok(_) => index.push((channel_of(event), log_time, event.mono_ns(), data.len())),
            Err(e) => {
                data.truncate(start);
                tracing::error!(error = %e, "an event could not be recorded");
            }
        }
    }

    /// A handle for the camera threads to record frames through, when frames are recorded.
    pub fn frame_sink(&self) -> Option<FrameSink> {
        self.with_frames.then(|| FrameSink {
            frames: self.frames.clone(),
            failed: self.failed.clone(),
            done: self.done.clone(),
        })
    }

    /// Writes what is left, closes the file (with MCAP's summary) and returns how many events
    /// were recorded.
    pub fn finish(mut self) -> Result<u64, RecordError> {
        self.done.store(true, Ordering::Release);
        let Some(thread) = self.thread.take() else {
            return Ok(0);
        };
        thread.thread().unpark();
        match thread.join() {
            Ok(result) => result,
            Err(_) => Err(RecordError::Mcap {
                path: self.path.clone(),
                detail: "the writer thread panicked".to_string(),
            }),
        }
    }
}

impl Drop for Recorder {
    /// Without [`Recorder::finish`] (a panic unwinding through the core loop), what was
    /// recorded is still written and the file closed, so that the event that led to the panic
    /// can be replayed.
    fn drop(&mut self) {
        self.done.store(true, Ordering::Release);
        if let Some(thread) = self.thread.take() {
            thread.thread().unpark();
            match thread.join() {
                Ok(Ok(events)) => tracing::info!(events, "record closed"),
                Ok(Err(e)) => tracing::error!(error = %e, "the record could not be closed"),
                Err(_) => tracing::error!("the record's writer thread panicked"),
            }
        }
    }
}

/// Where the camera threads record frames (`--record-frames`); cheap to clone.
#[derive(Debug, Clone)]
pub struct FrameSink {
    frames: Arc<Mutex<Pending>>,
    failed: Arc<AtomicBool>,
    done: Arc<AtomicBool>,
}

/// Size of a [`FrameRecord`]'s header.
const FRAME_HEADER_LEN: usize = 22;

impl FrameSink {
    /// Records `frame` of camera `camera_id`, taken at `mono_ns`; `laser_off` says whether its
    /// lasers were off, when the source knows. The rows are packed (stride dropped).
    pub fn write(&self, camera_id: u32, mono_ns: u64, laser_off: Option<bool>, frame: &Frame<'_>) {
        if self.failed.load(Ordering::Relaxed) || self.done.load(Ordering::Relaxed) {
            return;
        }
        let row = frame.width as usize * frame.format.bytes_per_pixel();
        let log_time = crate::clock::monotonic_ns();
        let Ok(mut pending) = self.frames.lock() else {
            return;
        };
        let Pending { index, data } = &mut *pending;
        data.reserve(FRAME_HEADER_LEN + row * frame.height as usize);
        data.extend_from_slice(&camera_id.to_le_bytes());
        data.extend_from_slice(&mono_ns.to_le_bytes());
        data.extend_from_slice(&frame.width.to_le_bytes());
        data.extend_from_slice(&frame.height.to_le_bytes());
        data.push(match frame.format {
            PixelFormat::Gray8 => 0,
            PixelFormat::Rgb8 => 1,
            PixelFormat::Yuyv => 2,
        });
        data.push(match laser_off {
            Some(false) => 0,
            Some(true) => 1,
            None => 2,
        });
        for r in 0..frame.height as usize {
            let start = r * frame.stride;
            data.extend_from_slice(&frame.data[start..start + row]);
        }
        index.push((FRAME_CHANNEL, log_time, mono_ns, data.len()));
    }
}

/// A recorded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRecord {
    /// When the camera thread recorded it, CLOCK_MONOTONIC ns.
    pub log_time: u64,
    /// The camera's configured id.
    pub camera_id: u32,
    /// When the frame was taken, CLOCK_MONOTONIC ns (the `laser` sample's `frame_mono_ns`).
    pub mono_ns: u64,
    /// Whether its lasers were off (pulsed cameras), when the source knew.
    pub laser_off: Option<bool>,
    /// The frame, rows packed.
    pub image: Image,
}

impl FrameRecord {
    fn decode(log_time: u64, bytes: &[u8]) -> Result<Self, String> {
        let (head, data) = bytes
            .split_at_checked(FRAME_HEADER_LEN)
            .ok_or("a frame record shorter than its header")?;
        let u32_at =
            |i: usize| u32::from_le_bytes([head[i], head[i + 1], head[i + 2], head[i + 3]]);
        let mut mono = [0u8; 8];
        mono.copy_from_slice(&head[4..12]);
        let (width, height) = (u32_at(12), u32_at(16));
        let format = match head[20] {
            0 => PixelFormat::Gray8,
            1 => PixelFormat::Rgb8,
            2 => PixelFormat::Yuyv,
            other => return Err(format!("a frame of unknown format {other}")),
        };
        let laser_off = match head[21] {
            0 => Some(false),
            1 => Some(true),
            _ => None,
        };
        let stride = width as usize * format.bytes_per_pixel();
        Frame::new(width, height, format, data, stride)
            .map_err(|e| format!("a frame of camera {}: {e}", u32_at(0)))?;
        if data.len() != stride * height as usize {
            return Err(format!(
                "a frame of camera {} with trailing bytes",
                u32_at(0)
            ));
        }
        Ok(Self {
            log_time,
            camera_id: u32_at(0),
            mono_ns: u64::from_le_bytes(mono),
            laser_off,
            image: Image {
                width,
                height,
                format,
                data: data.to_vec(),
            },
        })
    }
}

/// The writer thread: drains, flushes and syncs until `done`, then finishes the file.
fn write_loop(
    mut writer: McapWriter,
    sync: File,
    channels: [u16; CHANNELS.len()],
    sources: [&Mutex<Pending>; 2],
    done: &AtomicBool,
    path: &Path,
) -> Result<u64, RecordError> {
    let mcap_err = |e| RecordError::from_mcap(path, e);
    let mut taken = Pending::default();
    let mut written = 0u64;
    let mut sequence = [0u32; CHANNELS.len()];
    let mut synced_at = Instant::now();
    loop {
        let finishing = done.load(Ordering::Acquire);
        for source in sources {
            if let Ok(mut p) = source.lock() {
                std::mem::swap(&mut *p, &mut taken);
            }
            let mut start = 0;
            for &(channel, log_time, publish_time, end) in &taken.index {
                sequence[channel] = sequence[channel].wrapping_add(1);
                let header = mcap::records::MessageHeader {
                    channel_id: channels[channel],
                    sequence: sequence[channel],
                    log_time,
                    publish_time,
                };
                writer
                    .write_to_known_channel(&header, &taken.data[start..end])
                    .map_err(mcap_err)?;
                start = end;
                written += 1;
            }
            taken.index.clear();
            taken.data.clear();
        }
        writer.flush().map_err(mcap_err)?;
        if finishing {
            writer.finish().map_err(mcap_err)?;
            drop(writer);
            sync.sync_data().map_err(|source| RecordError::Io {
                path: path.to_path_buf(),
                source,
            })?;
            return Ok(written);
        }
        if synced_at.elapsed() >= SYNC {
            if let Err(e) = sync.sync_data() {
                tracing::warn!(record = %path.display(), error = %e, "cannot sync the record");
            }
            synced_at = Instant::now();
        }
        std::thread::park_timeout(DRAIN);
    }
}

/// Why a record could not be read.
#[derive(Debug, Error)]
pub enum ReadError {
    /// The file could not be read.
    #[error("{0}")]
    Io(std::io::Error),
    /// Not an umbra record, or one this umbrad cannot read.
    #[error("{0}")]
    Invalid(String),
}

/// A record read back.
#[derive(Debug)]
pub struct Record {
    /// What it says about itself.
    pub header: RecordHeader,
    /// Every whole event, in the order the core stepped them, with its `log_time`.
    pub events: Vec<(u64, CoreEvent)>,
    /// Why reading stopped before the end of the file, when it did (a file cut short).
    pub truncated: Option<String>,
    /// How many frames the record holds.
    frames: usize,
    /// The channels the frames are on.
    frame_channels: std::collections::BTreeSet<u16>,
    bytes: Bytes,
}

/// The record's bytes: the file mapped (frames are read from it on demand, never all at
/// once), or a copy in memory.
#[derive(Debug)]
enum Bytes {
    Mapped(memmap2::Mmap),
    Owned(Vec<u8>),
}

impl Bytes {
    fn as_slice(&self) -> &[u8] {
        match self {
            Bytes::Mapped(m) => m,
            Bytes::Owned(v) => v,
        }
    }
}

impl Record {
    /// How many frames the record holds (`--record-frames`).
    pub fn frame_count(&self) -> usize {
        self.frames
    }

    /// The recorded frames, in the order they were written, read from the file one at a time
    /// (a long record's frames do not fit in memory); one that does not decode says why.
    pub fn frames(&self) -> impl Iterator<Item = Result<FrameRecord, String>> + '_ {
        let reader = mcap::read::LinearReader::new_with_options(
            self.bytes.as_slice(),
            mcap::read::Options::IgnoreEndMagic.into(),
        )
        .ok();
        reader
            .into_iter()
            .flatten()
            // The end of what could be read was reported by `read` already.
            .map_while(Result::ok)
            .filter_map(|record| match record {
                mcap::records::Record::Message { header, data }
                    if self.frame_channels.contains(&header.channel_id) =>
                {
                    Some(FrameRecord::decode(header.log_time, &data))
                }
                _ => None,
            })
    }
}

/// Reads a record. A file cut short is read up to its last whole event (`truncated` says
/// so); a file that is not an umbra record of [`RECORD_SCHEMA`] is refused. The file is
/// mapped, not read whole: it must not be shortened while it is replayed (a record still
/// being written only grows, which is fine).
pub fn read(path: &Path) -> Result<Record, ReadError> {
    // Looked at before it is opened: opening a FIFO would wait for a writer.
    let kind = std::fs::metadata(path).map_err(ReadError::Io)?.file_type();
    if !kind.is_file() {
        let what = if kind.is_dir() {
            "a directory"
        } else {
            "not a regular file (a FIFO, a socket or a device)"
        };
        return Err(ReadError::Io(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{what}, not a record"),
        )));
    }
    let file = File::open(path).map_err(ReadError::Io)?;
    if file.metadata().map_err(ReadError::Io)?.len() == 0 {
        return Err(ReadError::Invalid("an empty file".to_string()));
    }
    // SAFETY: the map is only read, and only through slices that live no longer than the
    // `Record` that owns it. Records are append-only files: the one way to invalidate the
    // mapping is to truncate the file while it is replayed, which the doc above rules out.
    let map = unsafe { memmap2::Mmap::map(&file) }.map_err(ReadError::Io)?;
    parse_bytes(Bytes::Mapped(map))
}

/// [`read`] on bytes in memory.
pub fn parse(bytes: Vec<u8>) -> Result<Record, ReadError> {
    parse_bytes(Bytes::Owned(bytes))
}

fn parse_bytes(source: Bytes) -> Result<Record, ReadError> {
    let (header, events, truncated, frames, frame_channels) = scan(source.as_slice())?;
    Ok(Record {
        header,
        events,
        truncated,
        frames,
        frame_channels,
        bytes: source,
    })
}

type Scanned = (
    RecordHeader,
    Vec<(u64, CoreEvent)>,
    Option<String>,
    usize,
    std::collections::BTreeSet<u16>,
);

fn scan(bytes: &[u8]) -> Result<Scanned, ReadError> {
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(ReadError::Invalid(
            "not an MCAP file (an umbra record starts with MCAP's magic bytes)".to_string(),
        ));
    }
    let reader = mcap::read::LinearReader::new_with_options(
        bytes,
        mcap::read::Options::IgnoreEndMagic.into(),
    )
    .map_err(|e| ReadError::Invalid(format!("not a readable MCAP file: {e}")))?;
    let mut header = None;
    let mut profile_seen = false;
    let mut events = Vec::new();
    let mut truncated = None;
    let mut ended = false;
    let mut frame_channels = std::collections::BTreeSet::new();
    let mut frames = 0;
    for record in reader {
        let record = match record {
            Ok(record) => record,
            Err(e) => {
                truncated = Some(format!("cut short after {} events: {e}", events.len()));
                break;
            }
        };
        match record {
            mcap::records::Record::Header(h) => {
                if h.profile != PROFILE {
                    return Err(ReadError::Invalid(format!(
                        "an MCAP file of profile {:?}, not an umbra record",
                        h.profile
                    )));
                }
                profile_seen = true;
            }
            mcap::records::Record::Metadata(m) if m.name == PROFILE => {
                let h = RecordHeader::from_metadata(&m.metadata)?;
                if h.record_schema != RECORD_SCHEMA {
                    return Err(ReadError::Invalid(format!(
                        "a record of schema {} (umbrad {}); this umbrad {} reads schema {RECORD_SCHEMA}",
                        h.record_schema,
                        h.umbra_version,
                        env!("CARGO_PKG_VERSION")
                    )));
                }
                header = Some(h);
            }
            mcap::records::Record::Channel(c) if c.topic == CHANNELS[FRAME_CHANNEL] => {
                frame_channels.insert(c.id);
            }
            mcap::records::Record::Message { header: m, .. }
                if frame_channels.contains(&m.channel_id) =>
            {
                frames += 1;
            }
            mcap::records::Record::Message { header: m, data } => {
                if header.is_none() {
                    return Err(ReadError::Invalid(
                        "a message before the umbra metadata".to_string(),
                    ));
                }
                match postcard::from_bytes::<CoreEvent>(&data) {
                    Ok(event) => events.push((m.log_time, event)),
                    Err(e) => {
                        return Err(ReadError::Invalid(format!(
                            "event {} (log time {} ns) does not decode: {e}",
                            events.len(),
                            m.log_time
                        )))
                    }
                }
            }
            mcap::records::Record::DataEnd(_) | mcap::records::Record::Footer(_) => ended = true,
            // The summary, and what a newer writer may add.
            _ => {}
        }
    }
    if truncated.is_none() && !ended {
        truncated = Some(format!(
            "no end after {} events (the daemon did not stop cleanly)",
            events.len()
        ));
    }
    if !profile_seen {
        return Err(ReadError::Invalid(
            "the MCAP file has no header".to_string(),
        ));
    }
    let Some(header) = header else {
        return Err(ReadError::Invalid(
            "no umbra metadata (version, schema, config)".to_string(),
        ));
    };
    Ok((header, events, truncated, frames, frame_channels))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::device::{DeviceReport, PortInput, PortTraffic};
    use crate::fusion::{ImuInput, OdometryInput};

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("umbra-record-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join("r.mcap")
    }

    fn events() -> Vec<(u64, CoreEvent)> {
        let mut entry = umbra_msg::DeviceEntry::default();
        umbra_msg::set_fixed_str(&mut entry.name, "gps");
        umbra_msg::set_fixed_str(&mut entry.last_error, "open /dev/x: gone");
        entry.bytes = 12;
        let mut events = vec![(
            10,
            CoreEvent::Start {
                mono_ns: 10,
                devices: vec![DeviceReport { index: 0, entry }],
            },
        )];
        for i in 0..200u64 {
            events.push((
                100 + i,
                CoreEvent::Gps(PortTraffic {
                    device: 0,
                    port: 0,
                    input: PortInput::Read {
                        mono_ns: 99 + i,
                        bytes: format!("$GPGGA,{i}*00\r\n").into_bytes(),
                    },
                }),
            ));
        }
        events.push((400, CoreEvent::Tick { mono_ns: 400 }));
        events.push((
            400,
            CoreEvent::Odometry(OdometryInput {
                mono_ns: 398,
                speed_mps: 0.5,
                yaw_rate_dps: -3.0,
                track_width_m: 0.42,
            }),
        ));
        events.push((
            400,
            CoreEvent::Imu(ImuInput {
                mono_ns: 399,
                rate_dps: [0.0, 0.25, 3.0],
            }),
        ));
        events.push((
            401,
            CoreEvent::Device(Box::new(DeviceReport { index: 0, entry })),
        ));
        events
    }

    fn write(path: &Path, events: &[(u64, CoreEvent)]) -> RecordHeader {
        let header = RecordHeader::new(Path::new("/etc/umbra/umbrad.toml"), "[gps]\n".to_string());
        let recorder = Recorder::create(path, &header).unwrap();
        for (t, e) in events {
            recorder.write(*t, e);
        }
        assert_eq!(recorder.finish().unwrap(), events.len() as u64);
        header
    }

    #[test]
    fn a_record_reads_back_every_event_and_its_header() {
        let path = scratch("roundtrip");
        let events = events();
        let header = write(&path, &events);
        let record = read(&path).unwrap();
        assert_eq!(record.header, header);
        assert_eq!(record.truncated, None);
        assert_eq!(record.events, events);
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    #[test]
    fn a_cut_record_reads_to_its_last_whole_event() {
        let path = scratch("cut");
        let events = events();
        write(&path, &events);
        let bytes = std::fs::read(&path).unwrap();
        let whole = parse(bytes.clone()).unwrap();
        // Every cut point in the data section: a prefix of the events, never an error.
        let mut seen = std::collections::BTreeSet::new();
        for cut in (bytes.len() / 4..bytes.len() - 1).step_by(37) {
            let record = parse(bytes[..cut].to_vec()).unwrap();
            // A cut in the summary after the data loses nothing; one that loses events says so.
            let lost = record.events.len() < whole.events.len();
            assert!(
                !lost || record.truncated.is_some(),
                "cut at {cut} not flagged"
            );
            assert_eq!(record.events[..], whole.events[..record.events.len()]);
            seen.insert(record.events.len());
        }
        assert!(seen.len() > 10, "{seen:?}");
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    #[test]
    fn events_reach_the_disk_while_the_daemon_runs() {
        let path = scratch("live");
        let header = RecordHeader::new(Path::new("/x.toml"), String::new());
        let recorder = Recorder::create(&path, &header).unwrap();
        for (t, e) in events() {
            recorder.write(t, &e);
        }
        // Within a few drain periods the file holds them all, before any finish.
        let deadline = Instant::now() + Duration::from_secs(5);
        let record = loop {
            let record = read(&path).unwrap();
            if record.events.len() == events().len() || Instant::now() > deadline {
                break record;
            }
            std::thread::sleep(DRAIN / 2);
        };
        assert_eq!(record.events.len(), events().len());
        assert!(record
            .truncated
            .as_deref()
            .is_some_and(|t| t.contains("no end")));
        recorder.finish().unwrap();
        assert_eq!(read(&path).unwrap().truncated, None);
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    #[test]
    fn events_keep_the_codes_older_records_of_this_schema_were_written_with() {
        // postcard numbers an enum's variants by place: a new kind of event goes last and
        // on a channel of its own, so that a record written before it still reads.
        let code = |e: &CoreEvent| postcard::to_allocvec(e).unwrap()[0];
        let (_, odometry) = &events()[202];
        let (_, imu) = &events()[203];
        assert_eq!(code(&CoreEvent::Tick { mono_ns: 1 }), 1);
        assert_eq!(code(odometry), 6);
        let control = CoreEvent::Control(Box::new(crate::contract::ControlEvent {
            mono_ns: 1,
            command: 0,
            payload: Vec::new(),
        }));
        assert_eq!(code(&control), 8);
        assert_eq!(code(imu), 9);
        assert_eq!(CHANNELS[channel_of(odometry)], "fusion/odometry");
        assert_eq!(CHANNELS[channel_of(imu)], "fusion/imu");
    }

    #[test]
    fn other_files_and_other_schemas_are_refused_by_name() {
        let path = scratch("refuse");
        std::fs::write(&path, b"$GPGGA\r\n").unwrap();
        let Err(ReadError::Invalid(why)) = read(&path) else {
            panic!("accepted a text file");
        };
        assert!(why.contains("not an MCAP file"), "{why}");
        let mut header = RecordHeader::new(Path::new("/x.toml"), String::new());
        header.record_schema = RECORD_SCHEMA + 1;
        Recorder::create(&path, &header).unwrap().finish().unwrap();
        let Err(ReadError::Invalid(why)) = read(&path) else {
            panic!("accepted another schema");
        };
        assert!(
            why.contains(&format!("schema {}", RECORD_SCHEMA + 1)),
            "{why}"
        );
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }
}

#[cfg(test)]
mod frame_tests {
    use super::*;

    #[test]
    fn recorded_frames_read_back_packed_with_their_times() {
        let dir = std::env::temp_dir().join(format!("umbra-record-frames-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("f.mcap");
        let mut header = RecordHeader::new(Path::new("/x.toml"), String::new());
        header.rigs.insert(3, "[camera]\n".to_string());
        let recorder = Recorder::create(&path, &header).unwrap().with_frames();
        let sink = recorder.frame_sink().expect("frames on");
        // A 4x2 gray frame in rows of 6 bytes (stride 6): the padding is not recorded.
        let data: Vec<u8> = (0..12).collect();
        let frame = Frame::new(4, 2, PixelFormat::Gray8, &data, 6).unwrap();
        sink.write(3, 77, Some(true), &frame);
        recorder.write(80, &CoreEvent::Tick { mono_ns: 80 });
        recorder.finish().unwrap();
        let record = read(&path).unwrap();
        assert_eq!(
            record.header.rigs.get(&3).map(String::as_str),
            Some("[camera]\n")
        );
        assert_eq!(record.events.len(), 1);
        assert_eq!(record.frame_count(), 1);
        let f = record.frames().next().unwrap().unwrap();
        assert_eq!((f.camera_id, f.mono_ns, f.laser_off), (3, 77, Some(true)));
        assert_eq!((f.image.width, f.image.height), (4, 2));
        assert_eq!(f.image.data, [0, 1, 2, 3, 6, 7, 8, 9]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn without_frames_there_is_no_frame_sink() {
        let dir =
            std::env::temp_dir().join(format!("umbra-record-noframes-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("f.mcap");
        let recorder = Recorder::create(&path, &RecordHeader::new(&path, String::new())).unwrap();
        assert!(recorder.frame_sink().is_none());
        recorder.finish().unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
