//! NMEA 0183 codec: turns the receiver's byte stream into typed sentences.
//!
//! Pure: no I/O, no clock, no heap allocation. [`Framer`] cuts arbitrary byte chunks into
//! candidate sentences inside a fixed buffer, [`parse`] verifies the checksum and decodes one
//! sentence into a [`Sentence`] that borrows from its input, and [`Decoder`] joins the two and
//! keeps the [`CodecStats`] counters that the device task reports.
//!
//! The rules follow gpsd, the reference decoder (see FACTS.md): a sentence whose checksum is
//! missing, malformed or wrong is dropped (no exemptions, lowercase hex is accepted); talker IDs
//! are interchangeable for the standard three-letter types while proprietary `$P...` sentences
//! are matched by their full name; a sentence with fewer fields than its type needs is
//! malformed; an empty field is `None`, never zero; DOPs outside 0.01..=89.99 are unknown.
//! Numbers are parsed strictly: a field that is present but not a number makes the whole
//! sentence malformed (gpsd's `atof` would silently read it as zero).

use thiserror::Error;

/// Longest candidate sentence kept, from `$` to the checksum digits, terminator excluded.
/// NMEA caps a sentence at 82 characters; real receivers exceed it and gpsd accepts up to 130.
pub const MAX_SENTENCE_LEN: usize = 160;

/// Knots to metres per second (1852 m per nautical mile).
pub const KNOTS_TO_MPS: f64 = 1852.0 / 3600.0;
/// Nautical miles to metres.
pub const NM_TO_M: f64 = 1852.0;
/// Feet to metres.
pub const FEET_TO_M: f64 = 0.3048;

/// Most fields looked at in one sentence; fields past it are counted but not kept.
const MAX_FIELDS: usize = 32;

// ---------------------------------------------------------------------------------------------
// Errors and counters
// ---------------------------------------------------------------------------------------------

/// Why the framer dropped bytes that had started a sentence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum FrameError {
    /// A new `$`/`!` (or the end of the stream) arrived before the sentence was complete.
    #[error("sentence cut short by the start of another one")]
    Truncated,
    /// The sentence grew past [`MAX_SENTENCE_LEN`] without a terminator.
    #[error("sentence longer than {MAX_SENTENCE_LEN} bytes")]
    Overlong,
    /// A byte outside printable ASCII (NUL, escape sequences, ...) inside the sentence.
    #[error("non-printable byte 0x{0:02x} inside a sentence")]
    NonPrintable(u8),
}

/// Why a framed sentence was rejected by [`parse`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ParseError {
    /// No `*` checksum delimiter.
    #[error("checksum missing")]
    ChecksumMissing,
    /// The `*` is not followed by exactly two hex digits.
    #[error("checksum is not two hex digits")]
    ChecksumBadHex,
    /// The checksum does not match the bytes.
    #[error("checksum mismatch: sentence says {stated:02X}, bytes give {computed:02X}")]
    ChecksumMismatch {
        /// Value written in the sentence.
        stated: u8,
        /// XOR of the bytes between the start character and `*`.
        computed: u8,
    },
    /// The address (talker + type) is empty or not alphanumeric, or no `$`/`!` start.
    #[error("bad sentence address")]
    BadAddress,
    /// Fewer data fields than the sentence type needs.
    #[error("{got} data fields, type needs {needed}")]
    TooFewFields {
        /// Minimum the type needs.
        needed: u8,
        /// Fields present.
        got: u8,
    },
    /// A field that should hold a number, a flag or a time holds something else.
    #[error("field {0} is malformed")]
    BadField(u8),
}

impl ParseError {
    /// True for the checksum failures, which [`CodecStats`] counts apart.
    pub fn is_checksum(&self) -> bool {
        matches!(
            self,
            Self::ChecksumMissing | Self::ChecksumBadHex | Self::ChecksumMismatch { .. }
        )
    }
}

/// Any reason a sentence did not come out of the [`Decoder`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// Rejected while framing.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// Rejected while parsing.
    #[error(transparent)]
    Parse(#[from] ParseError),
}

/// Counters of a [`Decoder`], monotonic since it was created.
///
/// Every framed sentence lands in exactly one of the other counters: `sentences_good`
/// (checksum valid and decoded into a known type), `ignored` (checksum valid, type not
/// decoded: [`Sentence::Other`]), `checksum_failures` (missing, malformed or wrong checksum),
/// `overlong` (longer than [`MAX_SENTENCE_LEN`]; some proprietary status sentences are, e.g.
/// MTK's `$PMTKCHN`) or `malformed` (truncated, non-printable bytes, too few fields, a bad field
/// or address).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CodecStats {
    /// Bytes pushed into the decoder.
    pub bytes: u64,
    /// Sentences decoded into one of the supported types.
    pub sentences_good: u64,
    /// Sentences dropped for their checksum.
    pub checksum_failures: u64,
    /// Sentences dropped as malformed.
    pub malformed: u64,
    /// Valid sentences of a type this codec does not decode.
    pub ignored: u64,
    /// Sentences dropped for being longer than [`MAX_SENTENCE_LEN`].
    pub overlong: u64,
}

// ---------------------------------------------------------------------------------------------
// Framer
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FrameState {
    /// Between sentences: everything but `$`/`!` is ignored.
    Hunt,
    /// Inside a sentence, collecting bytes.
    Body,
    /// A broken sentence is being discarded up to the next start character.
    Skip,
}

/// Cuts a byte stream into candidate sentences, in a fixed buffer.
///
/// A sentence starts at `$` or `!` and ends at CR or LF (CRLF, LFCR and bare CR or LF all
/// work). Bytes between sentences (garbage, NUL runs, stray terminators) are skipped. A start
/// character inside a sentence begins a new one; the cut-off first part is reported as
/// [`FrameError::Truncated`] unless it already ends in `*hh`. A sentence longer than
/// [`MAX_SENTENCE_LEN`] is reported as [`FrameError::Overlong`] and a non-printable byte inside
/// one as [`FrameError::NonPrintable`]; both are discarded up to the next start character.
#[derive(Debug, Clone)]
pub struct Framer {
    buf: [u8; MAX_SENTENCE_LEN],
    len: usize,
    state: FrameState,
}

impl Default for Framer {
    fn default() -> Self {
        Self::new()
    }
}

fn is_start(b: u8) -> bool {
    b == b'$' || b == b'!'
}

/// Bytes that end a run of ordinary sentence bytes.
fn is_special(b: u8) -> bool {
    SPECIAL[usize::from(b)]
}

impl Framer {
    /// An empty framer, hunting for the first start character.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_SENTENCE_LEN],
            len: 0,
            state: FrameState::Hunt,
        }
    }

    /// Feeds `bytes`; calls `on_frame` once per candidate sentence (from the start character up
    /// to, not including, the terminator) or framing error, in stream order. A sentence that
    /// lies whole inside `bytes` is handed out from `bytes` itself; only one split across
    /// calls is gathered in the internal buffer.
    pub fn push(&mut self, bytes: &[u8], mut on_frame: impl FnMut(Result<&[u8], FrameError>)) {
        let mut i = 0;
        // Start, inside `bytes`, of the sentence being collected when none of it is buffered.
        let mut inline: Option<usize> = None;
        while i < bytes.len() {
            match self.state {
                FrameState::Hunt | FrameState::Skip => {
                    match bytes[i..].iter().position(|&b| is_start(b)) {
                        Some(p) => {
                            i += p;
                            inline = Some(i);
                            self.len = 0;
                            self.state = FrameState::Body;
                            i += 1;
                        }
                        None => return,
                    }
                }
                FrameState::Body => {
                    let rest = &bytes[i..];
                    let run = rest
                        .iter()
                        .position(|&b| is_special(b))
                        .unwrap_or(rest.len());
                    let so_far = inline.map_or(self.len, |s| i - s);
                    if so_far + run > MAX_SENTENCE_LEN {
                        inline = None;
                        self.len = 0;
                        self.state = FrameState::Skip;
                        on_frame(Err(FrameError::Overlong));
                        i += run;
                        continue;
                    }
                    if inline.is_none() {
                        self.buf[self.len..self.len + run].copy_from_slice(&rest[..run]);
                        self.len += run;
                    }
                    i += run;
                    let Some(&b) = bytes.get(i) else {
                        // The chunk ends inside the sentence: keep what we have.
                        if let Some(s) = inline {
                            let part = &bytes[s..i];
                            self.buf[..part.len()].copy_from_slice(part);
                            self.len = part.len();
                        }
                        return;
                    };
                    let sentence: &[u8] = match inline {
                        Some(s) => &bytes[s..i],
                        None => &self.buf[..self.len],
                    };
                    i += 1;
                    if b == b'\r' || b == b'\n' {
                        on_frame(Ok(sentence));
                        self.state = FrameState::Hunt;
                        inline = None;
                    } else if is_start(b) {
                        if looks_complete(sentence) {
                            on_frame(Ok(sentence));
                        } else {
                            on_frame(Err(FrameError::Truncated));
                        }
                        // A new sentence starts at the start character.
                        inline = Some(i - 1);
                    } else {
                        on_frame(Err(FrameError::NonPrintable(b)));
                        self.state = FrameState::Skip;
                        inline = None;
                    }
                    self.len = 0;
                }
            }
        }
        // The chunk ended right after a start character.
        if let (Some(s), FrameState::Body) = (inline, self.state) {
            let part = &bytes[s..];
            self.buf[..part.len()].copy_from_slice(part);
            self.len = part.len();
        }
    }

    /// End of stream: a sentence still being collected is reported as truncated.
    pub fn finish(&mut self) -> Option<FrameError> {
        let was_body = self.state == FrameState::Body;
        self.len = 0;
        self.state = FrameState::Hunt;
        was_body.then_some(FrameError::Truncated)
    }
}

/// A sentence that already ends in `*hh` is complete even without its terminator.
fn looks_complete(s: &[u8]) -> bool {
    s.len() >= 4 && s[s.len() - 3] == b'*'
}

// ---------------------------------------------------------------------------------------------
// Sentence types
// ---------------------------------------------------------------------------------------------

/// The two-character talker ID of a standard sentence (`GP`, `GN`, `GL`, `BD`, `HC`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Talker(pub [u8; 2]);

impl Talker {
    /// The talker for proprietary sentences, which have none.
    pub const PROPRIETARY: Talker = Talker([b'P', b' ']);

    /// The ID as text (`"GP"`).
    pub fn as_str(&self) -> &str {
        core::str::from_utf8(&self.0).unwrap_or("??")
    }
}

/// A calendar date in UTC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Date {
    /// Four-digit year.
    pub year: u16,
    /// 1..=12.
    pub month: u8,
    /// 1..=31.
    pub day: u8,
}

/// GGA: fix data.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Gga {
    /// Talker ID.
    pub talker: Talker,
    /// UTC time of day of the fix, milliseconds since midnight.
    pub time_ms: Option<u32>,
    /// Latitude, degrees, north positive.
    pub lat_deg: Option<f64>,
    /// Longitude, degrees, east positive.
    pub lon_deg: Option<f64>,
    /// Fix quality: 0 invalid, 1 GPS, 2 DGPS, 3 PPS, 4 RTK fixed, 5 RTK float, 6 dead
    /// reckoning, 7 manual, 8 simulator.
    pub quality: Option<u8>,
    /// Satellites used in the solution.
    pub sats_used: Option<u8>,
    /// Horizontal dilution of precision (None outside 0.01..=89.99).
    pub hdop: Option<f64>,
    /// Altitude above mean sea level, metres.
    pub alt_msl_m: Option<f64>,
    /// Geoid separation (ellipsoid height minus MSL height), metres.
    pub geoid_sep_m: Option<f64>,
    /// Age of the differential corrections, seconds.
    pub dgps_age_s: Option<f64>,
    /// Differential reference station.
    pub dgps_station: Option<u16>,
}

/// RMC: recommended minimum data.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Rmc {
    /// Talker ID.
    pub talker: Talker,
    /// UTC time of day, milliseconds since midnight.
    pub time_ms: Option<u32>,
    /// Status character: `A` valid, `V` warning (anything but `A`/`D` means no fix).
    pub status: Option<u8>,
    /// Latitude, degrees, north positive.
    pub lat_deg: Option<f64>,
    /// Longitude, degrees, east positive.
    pub lon_deg: Option<f64>,
    /// Speed over ground, knots.
    pub speed_kn: Option<f64>,
    /// Course over ground, degrees true.
    pub course_true_deg: Option<f64>,
    /// UTC date (two-digit years: 80..=99 are 19xx, 00..=79 are 20xx).
    pub date: Option<Date>,
    /// Magnetic variation, degrees, east positive.
    pub magvar_deg: Option<f64>,
    /// FAA mode indicator (NMEA 2.3+): `A`, `D`, `E`, `N`, `S`, ...
    pub faa_mode: Option<u8>,
    /// Navigation status (NMEA 4.1+).
    pub nav_status: Option<u8>,
}

impl Rmc {
    /// Status `A` (or `D`, differential, sent by a few receivers).
    pub fn is_valid(&self) -> bool {
        matches!(self.status, Some(b'A') | Some(b'D'))
    }
}

/// Most satellite IDs one GSA lists.
pub const GSA_MAX_PRNS: usize = 12;

/// GSA: DOP and active satellites.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Gsa {
    /// Talker ID.
    pub talker: Talker,
    /// `A` automatic or `M` manual 2D/3D selection.
    pub selection: Option<u8>,
    /// Fix mode: 1 none, 2 2D, 3 3D.
    pub mode: Option<u8>,
    /// IDs of the satellites used; the first `prn_count` are valid.
    pub prns: [u16; GSA_MAX_PRNS],
    /// Number of valid entries in `prns`.
    pub prn_count: u8,
    /// Position DOP (None outside 0.01..=89.99).
    pub pdop: Option<f64>,
    /// Horizontal DOP (None outside 0.01..=89.99).
    pub hdop: Option<f64>,
    /// Vertical DOP (None outside 0.01..=89.99).
    pub vdop: Option<f64>,
    /// NMEA 4.1 GNSS system ID, when present and an integer.
    pub system_id: Option<u8>,
}

impl Gsa {
    /// The satellites used.
    pub fn prns(&self) -> &[u16] {
        &self.prns[..usize::from(self.prn_count).min(GSA_MAX_PRNS)]
    }
}

/// One satellite of a GSV sentence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GsvSatellite {
    /// Satellite ID as sent.
    pub prn: u16,
    /// Elevation, degrees.
    pub elevation_deg: Option<i16>,
    /// Azimuth, degrees true.
    pub azimuth_deg: Option<u16>,
    /// Signal to noise ratio, dB-Hz.
    pub snr_dbhz: Option<u8>,
}

/// GSV: satellites in view (one part of a group).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Gsv {
    /// Talker ID.
    pub talker: Talker,
    /// Number of sentences in the group.
    pub total_msgs: u8,
    /// This sentence's number in the group, from 1.
    pub msg_num: u8,
    /// Satellites in view for this talker (and signal).
    pub sats_in_view: Option<u8>,
    /// Satellites listed here; the first `sat_count` are valid.
    pub sats: [GsvSatellite; 4],
    /// Number of valid entries in `sats`.
    pub sat_count: u8,
    /// NMEA 4.1 signal ID.
    pub signal_id: Option<u8>,
}

impl Gsv {
    /// The satellites listed in this part.
    pub fn satellites(&self) -> &[GsvSatellite] {
        &self.sats[..usize::from(self.sat_count).min(4)]
    }

    /// True for the last part of its group.
    pub fn is_last(&self) -> bool {
        self.msg_num >= self.total_msgs
    }
}

/// VTG: course and speed over ground.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vtg {
    /// Talker ID.
    pub talker: Talker,
    /// Course, degrees true.
    pub course_true_deg: Option<f64>,
    /// Course, degrees magnetic.
    pub course_mag_deg: Option<f64>,
    /// Speed, knots.
    pub speed_kn: Option<f64>,
    /// Speed, km/h.
    pub speed_kmh: Option<f64>,
    /// FAA mode indicator; `N` means the data are not valid.
    pub faa_mode: Option<u8>,
}

/// GLL: geographic position.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Gll {
    /// Talker ID.
    pub talker: Talker,
    /// Latitude, degrees, north positive.
    pub lat_deg: Option<f64>,
    /// Longitude, degrees, east positive.
    pub lon_deg: Option<f64>,
    /// UTC time of day, milliseconds since midnight.
    pub time_ms: Option<u32>,
    /// Status: `A` valid, `V` invalid.
    pub status: Option<u8>,
    /// FAA mode indicator (NMEA 2.3+).
    pub faa_mode: Option<u8>,
}

/// GNS: multi-constellation fix data.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Gns {
    /// Talker ID.
    pub talker: Talker,
    /// UTC time of day, milliseconds since midnight.
    pub time_ms: Option<u32>,
    /// Latitude, degrees, north positive.
    pub lat_deg: Option<f64>,
    /// Longitude, degrees, east positive.
    pub lon_deg: Option<f64>,
    /// Mode indicator, one character per constellation; the first `mode_len` are valid.
    pub mode: [u8; 8],
    /// Number of valid entries in `mode`.
    pub mode_len: u8,
    /// Satellites used.
    pub sats_used: Option<u8>,
    /// Horizontal DOP (None outside 0.01..=89.99).
    pub hdop: Option<f64>,
    /// Altitude above mean sea level, metres.
    pub alt_msl_m: Option<f64>,
    /// Geoid separation, metres.
    pub geoid_sep_m: Option<f64>,
    /// Navigation status (NMEA 4.1+): `S` safe, `C` caution, `U` unsafe, `V` not valid.
    pub nav_status: Option<u8>,
}

impl Gns {
    /// The mode characters.
    pub fn mode(&self) -> &[u8] {
        &self.mode[..usize::from(self.mode_len).min(8)]
    }

    /// True when the first constellation's mode says the fix is usable (not `N`, not empty).
    pub fn is_valid(&self) -> bool {
        matches!(self.mode().first(), Some(&m) if m != b'N')
            && !matches!(self.nav_status, Some(b'U') | Some(b'V'))
    }
}

/// ZDA: time and date.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Zda {
    /// Talker ID.
    pub talker: Talker,
    /// UTC time of day, milliseconds since midnight.
    pub time_ms: Option<u32>,
    /// UTC date, when day, month and year are all present and valid.
    pub date: Option<Date>,
    /// Local zone hours.
    pub zone_hours: Option<i8>,
    /// Local zone minutes.
    pub zone_minutes: Option<u8>,
}

/// GST: pseudorange noise statistics (all 1-sigma).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Gst {
    /// Talker ID.
    pub talker: Talker,
    /// UTC time of day of the associated fix, milliseconds since midnight.
    pub time_ms: Option<u32>,
    /// RMS of the range residuals, metres.
    pub rms_m: Option<f64>,
    /// Semi-major axis of the error ellipse, metres.
    pub semi_major_m: Option<f64>,
    /// Semi-minor axis of the error ellipse, metres.
    pub semi_minor_m: Option<f64>,
    /// Orientation of the semi-major axis, degrees true.
    pub orientation_deg: Option<f64>,
    /// Latitude error, metres.
    pub std_lat_m: Option<f64>,
    /// Longitude error, metres.
    pub std_lon_m: Option<f64>,
    /// Altitude error, metres.
    pub std_alt_m: Option<f64>,
}

/// RMB: navigation to the active waypoint.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Rmb<'a> {
    /// Talker ID.
    pub talker: Talker,
    /// `A` data valid, `V` warning.
    pub status: Option<u8>,
    /// Cross-track error, nautical miles.
    pub xte_nm: Option<f64>,
    /// Direction to steer: `L` or `R`.
    pub steer: Option<u8>,
    /// Origin waypoint ID, as sent.
    pub origin_id: &'a [u8],
    /// Destination waypoint ID, as sent.
    pub dest_id: &'a [u8],
    /// Destination latitude, degrees, north positive.
    pub dest_lat_deg: Option<f64>,
    /// Destination longitude, degrees, east positive.
    pub dest_lon_deg: Option<f64>,
    /// Range to destination, nautical miles.
    pub range_nm: Option<f64>,
    /// Bearing to destination, degrees true.
    pub bearing_true_deg: Option<f64>,
    /// Closing velocity towards the destination, knots.
    pub closing_kn: Option<f64>,
    /// Arrival flag: `A` arrival circle entered or perpendicular passed.
    pub arrival: Option<u8>,
    /// FAA mode indicator (NMEA 2.3+).
    pub faa_mode: Option<u8>,
}

/// HDG: heading, deviation and variation (compass).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Hdg {
    /// Talker ID (`HC` for a magnetic compass).
    pub talker: Talker,
    /// Magnetic sensor heading, degrees.
    pub sensor_deg: Option<f64>,
    /// Magnetic deviation, degrees, east positive.
    pub deviation_deg: Option<f64>,
    /// Magnetic variation, degrees, east positive.
    pub variation_deg: Option<f64>,
}

impl Hdg {
    /// Magnetic heading: sensor + deviation (east positive); deviation 0 when unknown.
    pub fn magnetic_deg(&self) -> Option<f64> {
        self.sensor_deg
            .map(|h| wrap_360(h + self.deviation_deg.unwrap_or(0.0)))
    }
}

/// HDT: true heading.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Hdt {
    /// Talker ID.
    pub talker: Talker,
    /// Heading, degrees true.
    pub heading_true_deg: Option<f64>,
}

/// Garmin PGRME: estimated position error, metres (Garmin does not say which statistic).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pgrme {
    /// Horizontal estimated error, metres.
    pub horizontal_m: Option<f64>,
    /// Vertical estimated error, metres.
    pub vertical_m: Option<f64>,
    /// Spherical estimated error, metres.
    pub spherical_m: Option<f64>,
}

/// Garmin PGRMZ: altitude.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pgrmz {
    /// Altitude, metres (sent in feet; gpsd's regressions show it is MSL).
    pub alt_m: Option<f64>,
    /// Fix dimension: 1 no fix, 2 2D, 3 3D.
    pub fix_dim: Option<u8>,
}

/// A sentence of a type this codec does not decode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Other<'a> {
    /// The address, e.g. `GPBOD` or `PMGNST`.
    pub address: &'a [u8],
}

/// One decoded sentence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sentence<'a> {
    /// Fix data.
    Gga(Gga),
    /// Recommended minimum data.
    Rmc(Rmc),
    /// DOP and active satellites.
    Gsa(Gsa),
    /// Satellites in view.
    Gsv(Gsv),
    /// Course and speed.
    Vtg(Vtg),
    /// Geographic position.
    Gll(Gll),
    /// Multi-constellation fix data.
    Gns(Gns),
    /// Time and date.
    Zda(Zda),
    /// Pseudorange noise statistics.
    Gst(Gst),
    /// Navigation to the active waypoint.
    Rmb(Rmb<'a>),
    /// Compass heading.
    Hdg(Hdg),
    /// True heading.
    Hdt(Hdt),
    /// Garmin estimated position error.
    Pgrme(Pgrme),
    /// Garmin altitude.
    Pgrmz(Pgrmz),
    /// Any other type (valid checksum, not decoded).
    Other(Other<'a>),
}

impl Sentence<'_> {
    /// True for [`Sentence::Other`].
    pub fn is_other(&self) -> bool {
        matches!(self, Sentence::Other(_))
    }
}

// ---------------------------------------------------------------------------------------------
// Parser
// ---------------------------------------------------------------------------------------------

/// The data fields of a sentence, after the address and before the `*`: the body and the
/// end offset of each field (found in the same pass as the checksum).
struct Fields<'a> {
    body: &'a [u8],
    ends: [u16; MAX_FIELDS],
    n: usize,
}

impl<'a> Fields<'a> {
    /// Field `i` (0 = first data field); empty when absent.
    fn get(&self, i: usize) -> &'a [u8] {
        if i >= self.n.min(MAX_FIELDS) {
            return &[];
        }
        let start = if i == 0 {
            0
        } else {
            usize::from(self.ends[i - 1]) + 1
        };
        self.body
            .get(start..usize::from(self.ends[i]))
            .unwrap_or(&[])
    }

    fn need(&self, needed: u8) -> Result<(), ParseError> {
        if self.n < usize::from(needed) {
            Err(ParseError::TooFewFields {
                needed,
                got: u8::try_from(self.n).unwrap_or(u8::MAX),
            })
        } else {
            Ok(())
        }
    }

    // Typed accessors. Each maps a failure to BadField(i + 1), the 1-based NMEA field number.

    fn f64(&self, i: usize) -> Result<Option<f64>, ParseError> {
        let s = self.get(i);
        if s.is_empty() {
            return Ok(None);
        }
        parse_decimal(s).map(Some).ok_or(bad(i))
    }

    fn dop(&self, i: usize) -> Result<Option<f64>, ParseError> {
        Ok(self.f64(i)?.filter(|d| (0.01..=89.99).contains(d)))
    }

    fn uint<T: TryFrom<u64>>(&self, i: usize) -> Result<Option<T>, ParseError> {
        let s = self.get(i);
        if s.is_empty() {
            return Ok(None);
        }
        parse_u64(s)
            .and_then(|v| T::try_from(v).ok())
            .map(Some)
            .ok_or(bad(i))
    }

    fn char(&self, i: usize) -> Result<Option<u8>, ParseError> {
        match self.get(i) {
            [] => Ok(None),
            [c] => Ok(Some(*c)),
            _ => Err(bad(i)),
        }
    }

    fn time(&self, i: usize) -> Result<Option<u32>, ParseError> {
        let s = self.get(i);
        if s.is_empty() {
            return Ok(None);
        }
        parse_time_ms(s).map(Some).ok_or(bad(i))
    }

    /// A latitude/longitude pair starting at field `i` (lat, N/S, lon, E/W). Both are `None`
    /// unless all four fields are present.
    fn lat_lon(&self, i: usize) -> Result<(Option<f64>, Option<f64>), ParseError> {
        let (lat, ns, lon, ew) = (
            self.get(i),
            self.get(i + 1),
            self.get(i + 2),
            self.get(i + 3),
        );
        if lat.is_empty() || ns.is_empty() || lon.is_empty() || ew.is_empty() {
            return Ok((None, None));
        }
        let lat_v = parse_ddmm(lat).filter(|v| *v <= 90.0).ok_or(bad(i))?;
        let lon_v = parse_ddmm(lon).filter(|v| *v <= 180.0).ok_or(bad(i + 2))?;
        let lat_v = match ns {
            b"N" => lat_v,
            b"S" => -lat_v,
            _ => return Err(bad(i + 1)),
        };
        let lon_v = match ew {
            b"E" => lon_v,
            b"W" => -lon_v,
            _ => return Err(bad(i + 3)),
        };
        Ok((Some(lat_v), Some(lon_v)))
    }

    /// A signed angle: value at `i`, direction (`E` positive, `W` negative) at `i + 1`. A
    /// missing or unknown direction makes the angle unknown rather than the sentence malformed:
    /// receivers put odd things there (motorola-t805 sends `0,N`), and the sign cannot be
    /// guessed.
    fn east_west(&self, i: usize) -> Result<Option<f64>, ParseError> {
        let Some(v) = self.f64(i)? else {
            return Ok(None);
        };
        Ok(match self.get(i + 1) {
            b"E" => Some(v),
            b"W" => Some(-v),
            _ => None,
        })
    }
}

fn bad(i: usize) -> ParseError {
    ParseError::BadField(u8::try_from(i + 1).unwrap_or(u8::MAX))
}

/// Wraps an angle into 0..360 degrees.
pub fn wrap_360(deg: f64) -> f64 {
    let r = deg.rem_euclid(360.0);
    if r >= 360.0 {
        0.0
    } else {
        r
    }
}

fn hex_val(b: u8) -> Option<u8> {
    match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'A'..=b'F' => Some(b - b'A' + 10),
        b'a'..=b'f' => Some(b - b'a' + 10),
        _ => None,
    }
}

fn parse_u64(s: &[u8]) -> Option<u64> {
    if s.is_empty() || s.len() > 19 {
        return None;
    }
    let mut v: u64 = 0;
    for &b in s {
        if !b.is_ascii_digit() {
            return None;
        }
        v = v * 10 + u64::from(b - b'0');
    }
    Some(v)
}

const POW10: [f64; 19] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18,
];

/// Digits of a plain decimal number (`[+-]ddd[.ddd]`): (negative, mantissa, fraction digits).
fn parse_decimal_parts(s: &[u8]) -> Option<(bool, u64, usize)> {
    let (neg, digits) = match s.first()? {
        b'-' => (true, &s[1..]),
        b'+' => (false, &s[1..]),
        _ => (false, s),
    };
    let mut mantissa: u64 = 0;
    let mut n_digits = 0usize;
    let mut frac_digits = 0usize;
    let mut seen_point = false;
    for &b in digits {
        match b {
            b'0'..=b'9' => {
                if n_digits >= 18 {
                    return None;
                }
                mantissa = mantissa * 10 + u64::from(b - b'0');
                n_digits += 1;
                if seen_point {
                    frac_digits += 1;
                }
            }
            b'.' if !seen_point => seen_point = true,
            _ => return None,
        }
    }
    (n_digits > 0).then_some((neg, mantissa, frac_digits))
}

/// A plain decimal number. With at most 18 digits the mantissa and the power of ten are exact
/// in f64, so the one division rounds correctly: the same value `str::parse` would give.
fn parse_decimal(s: &[u8]) -> Option<f64> {
    let (neg, m, k) = parse_decimal_parts(s)?;
    let v = m as f64 / POW10[k];
    Some(if neg { -v } else { v })
}

/// NMEA `[d]ddmm.mmmm` to degrees, with the degree/minute split done on integers.
fn parse_ddmm(s: &[u8]) -> Option<f64> {
    let (neg, m, k) = parse_decimal_parts(s)?;
    if neg {
        return None;
    }
    let scale = 10u64.pow(u32::try_from(k).ok()?);
    let per_degree = scale.checked_mul(100)?;
    let degrees = m / per_degree;
    let minutes_scaled = m - degrees * per_degree;
    // Minutes of exactly 60 occur (MTK cold start sends 8960.000000 for the pole); the caller
    // checks the degree range.
    let minutes = minutes_scaled as f64 / POW10[k];
    if minutes > 60.0 {
        return None;
    }
    Some(degrees as f64 + minutes / 60.0)
}

/// `hhmmss[.s...]` to milliseconds since midnight (fraction truncated to the millisecond).
fn parse_time_ms(s: &[u8]) -> Option<u32> {
    if s.len() < 6 || !s[..6].iter().all(u8::is_ascii_digit) {
        return None;
    }
    let dd = |i: usize| u32::from(s[i] - b'0') * 10 + u32::from(s[i + 1] - b'0');
    let (h, m, sec) = (dd(0), dd(2), dd(4));
    if h > 23 || m > 59 || sec > 60 {
        return None;
    }
    let mut ms = 0u32;
    match &s[6..] {
        [] => {}
        [b'.', frac @ ..] => {
            if !frac.iter().all(u8::is_ascii_digit) {
                return None;
            }
            for (i, &d) in frac.iter().take(3).enumerate() {
                ms += u32::from(d - b'0') * [100, 10, 1][i];
            }
        }
        _ => return None,
    }
    Some(((h * 60 + m) * 60 + sec) * 1000 + ms)
}

/// Two-digit NMEA year: 80..=99 are 1980..=1999 (GPS began in 1980), 00..=79 are 2000..=2079.
pub fn year_from_two_digits(yy: u8) -> u16 {
    if yy >= 80 {
        1900 + u16::from(yy)
    } else {
        2000 + u16::from(yy)
    }
}

fn parse_ddmmyy(s: &[u8]) -> Option<Date> {
    if s.len() != 6 || !s.iter().all(u8::is_ascii_digit) {
        return None;
    }
    let dd = |i: usize| (s[i] - b'0') * 10 + (s[i + 1] - b'0');
    date_checked(year_from_two_digits(dd(4)), dd(2), dd(0))
}

fn date_checked(year: u16, month: u8, day: u8) -> Option<Date> {
    ((1..=12).contains(&month) && (1..=31).contains(&day)).then_some(Date { year, month, day })
}

/// Bytes that can start a sentence, stop a run in the framer, or neither.
const SPECIAL: [bool; 256] = {
    let mut t = [false; 256];
    let mut i = 0;
    while i < 256 {
        t[i] = !(i >= 0x20 && i <= 0x7e) || i == b'$' as usize || i == b'!' as usize;
        i += 1;
    }
    t
};

/// Splits a framed sentence into (address, data fields), verifying the checksum, in one pass.
fn verify(sentence: &[u8]) -> Result<(&[u8], Fields<'_>), ParseError> {
    let (&start, rest) = sentence.split_first().ok_or(ParseError::BadAddress)?;
    if !is_start(start) {
        return Err(ParseError::BadAddress);
    }
    let star = rest
        .iter()
        .rposition(|&b| b == b'*')
        .ok_or(ParseError::ChecksumMissing)?;
    let (payload, tail) = (&rest[..star], &rest[star + 1..]);
    let stated = match tail {
        [h, l] => match (hex_val(*h), hex_val(*l)) {
            (Some(h), Some(l)) => (h << 4) | l,
            _ => return Err(ParseError::ChecksumBadHex),
        },
        _ => return Err(ParseError::ChecksumBadHex),
    };
    let mut computed = 0u8;
    let mut address_end: Option<usize> = None;
    let mut ends = [0u16; MAX_FIELDS];
    let mut n = 0usize;
    let mut comma_at = |i: usize| match address_end {
        None => address_end = Some(i),
        Some(a) => {
            if n < MAX_FIELDS {
                ends[n] = u16::try_from(i - a - 1).unwrap_or(u16::MAX);
            }
            n += 1;
        }
    };
    // Eight bytes at a time: XOR the words, and find the commas with an exact zero-byte test
    // on `word ^ ",,,,,,,,"`.
    const LOW7: u64 = 0x7f7f_7f7f_7f7f_7f7f;
    const COMMAS: u64 = 0x2c2c_2c2c_2c2c_2c2c;
    let words = payload.chunks_exact(8);
    let tail_bytes = words.remainder();
    let mut xor64 = 0u64;
    for (k, word) in words.enumerate() {
        let w = <[u8; 8]>::try_from(word).map_or(0, u64::from_le_bytes);
        xor64 ^= w;
        let x = w ^ COMMAS;
        let mut zero_bytes = !(((x & LOW7) + LOW7) | x | LOW7);
        while zero_bytes != 0 {
            comma_at(k * 8 + (zero_bytes.trailing_zeros() / 8) as usize);
            zero_bytes &= zero_bytes - 1;
        }
    }
    for b in xor64.to_le_bytes() {
        computed ^= b;
    }
    let base = payload.len() - tail_bytes.len();
    for (j, &b) in tail_bytes.iter().enumerate() {
        computed ^= b;
        if b == b',' {
            comma_at(base + j);
        }
    }
    if computed != stated {
        return Err(ParseError::ChecksumMismatch { stated, computed });
    }
    let (address, body) = match address_end {
        Some(a) => (&payload[..a], &payload[a + 1..]),
        None => (payload, &payload[payload.len()..]),
    };
    // The last field ends at the `*`.
    if n < MAX_FIELDS {
        ends[n] = u16::try_from(body.len()).unwrap_or(u16::MAX);
    }
    n += 1;
    if address.is_empty() || !address.iter().all(u8::is_ascii_alphanumeric) {
        return Err(ParseError::BadAddress);
    }
    Ok((address, Fields { body, ends, n }))
}

/// Verifies the checksum of one framed sentence (`$...*hh`, no terminator) and decodes it.
pub fn parse(sentence: &[u8]) -> Result<Sentence<'_>, ParseError> {
    let (address, fields) = verify(sentence)?;
    if address[0] == b'P' {
        return match address {
            b"PGRME" => parse_pgrme(&fields).map(Sentence::Pgrme),
            b"PGRMZ" => parse_pgrmz(&fields).map(Sentence::Pgrmz),
            _ => Ok(Sentence::Other(Other { address })),
        };
    }
    let [t0, t1, k0, k1, k2] = *address else {
        return Ok(Sentence::Other(Other { address }));
    };
    let talker = Talker([t0, t1]);
    Ok(match &[k0, k1, k2] {
        b"GGA" => Sentence::Gga(parse_gga(talker, &fields)?),
        b"RMC" => Sentence::Rmc(parse_rmc(talker, &fields)?),
        b"GSA" => Sentence::Gsa(parse_gsa(talker, &fields)?),
        b"GSV" => Sentence::Gsv(parse_gsv(talker, &fields)?),
        b"VTG" => Sentence::Vtg(parse_vtg(talker, &fields)?),
        b"GLL" => Sentence::Gll(parse_gll(talker, &fields)?),
        b"GNS" => Sentence::Gns(parse_gns(talker, &fields)?),
        b"ZDA" => Sentence::Zda(parse_zda(talker, &fields)?),
        b"GST" => Sentence::Gst(parse_gst(talker, &fields)?),
        b"RMB" => Sentence::Rmb(parse_rmb(talker, &fields)?),
        b"HDG" => Sentence::Hdg(parse_hdg(talker, &fields)?),
        b"HDT" => Sentence::Hdt(parse_hdt(talker, &fields)?),
        _ => Sentence::Other(Other { address }),
    })
}

// Minimum data fields per type. Where gpsd has a minimum (its `nf` counts the address too) we
// use the same; where gpsd does not decode the type, the standard's field list.

fn parse_gga(talker: Talker, f: &Fields<'_>) -> Result<Gga, ParseError> {
    f.need(12)?;
    let (lat_deg, lon_deg) = f.lat_lon(1)?;
    Ok(Gga {
        talker,
        time_ms: f.time(0)?,
        lat_deg,
        lon_deg,
        quality: f.uint(5)?,
        sats_used: f.uint(6)?,
        hdop: f.dop(7)?,
        alt_msl_m: f.f64(8)?,
        geoid_sep_m: f.f64(10)?,
        dgps_age_s: f.f64(12)?,
        dgps_station: f.uint(13)?,
    })
}

fn parse_rmc(talker: Talker, f: &Fields<'_>) -> Result<Rmc, ParseError> {
    f.need(7)?;
    let (lat_deg, lon_deg) = f.lat_lon(2)?;
    let date = match f.get(8) {
        [] => None,
        s => Some(parse_ddmmyy(s).ok_or(bad(8))?),
    };
    Ok(Rmc {
        talker,
        time_ms: f.time(0)?,
        status: f.char(1)?,
        lat_deg,
        lon_deg,
        speed_kn: f.f64(6)?,
        course_true_deg: f.f64(7)?,
        date,
        magvar_deg: f.east_west(9)?,
        faa_mode: f.char(11)?,
        nav_status: f.char(12)?,
    })
}

fn parse_gsa(talker: Talker, f: &Fields<'_>) -> Result<Gsa, ParseError> {
    f.need(17)?;
    let mut gsa = Gsa {
        talker,
        selection: f.char(0)?,
        mode: f.uint(1)?,
        pdop: f.dop(14)?,
        hdop: f.dop(15)?,
        vdop: f.dop(16)?,
        // Some receivers put a float here (beidou-bd log): not an ID, so unknown.
        system_id: parse_u64(f.get(17)).and_then(|v| u8::try_from(v).ok()),
        ..Gsa::default()
    };
    for i in 2..2 + GSA_MAX_PRNS {
        if let Some(prn) = f.uint::<u16>(i)?.filter(|&p| p > 0) {
            gsa.prns[usize::from(gsa.prn_count)] = prn;
            gsa.prn_count += 1;
        }
    }
    Ok(gsa)
}

fn parse_gsv(talker: Talker, f: &Fields<'_>) -> Result<Gsv, ParseError> {
    f.need(3)?;
    let total_msgs = f.uint::<u8>(0)?.filter(|&n| n > 0).ok_or(bad(0))?;
    let msg_num = f.uint::<u8>(1)?.filter(|&n| n > 0).ok_or(bad(1))?;
    let mut gsv = Gsv {
        talker,
        total_msgs,
        msg_num,
        sats_in_view: f.uint(2)?,
        ..Gsv::default()
    };
    let blocks = (f.n - 3) / 4;
    if (f.n - 3) % 4 == 1 {
        gsv.signal_id = f.uint(f.n - 1)?;
    }
    for b in 0..blocks.min(4) {
        let i = 3 + 4 * b;
        let Some(prn) = f.uint::<u16>(i)?.filter(|&p| p > 0) else {
            continue;
        };
        gsv.sats[usize::from(gsv.sat_count)] = GsvSatellite {
            prn,
            elevation_deg: signed_i16(f.get(i + 1)).map_err(|()| bad(i + 1))?,
            azimuth_deg: f.uint(i + 2)?,
            snr_dbhz: f.uint(i + 3)?,
        };
        gsv.sat_count += 1;
    }
    Ok(gsv)
}

fn signed_i16(s: &[u8]) -> Result<Option<i16>, ()> {
    match s {
        [] => Ok(None),
        [b'-', rest @ ..] => parse_u64(rest)
            .and_then(|v| i16::try_from(v).ok())
            .map(|v| Some(-v))
            .ok_or(()),
        _ => parse_u64(s)
            .and_then(|v| i16::try_from(v).ok())
            .map(Some)
            .ok_or(()),
    }
}

fn parse_vtg(talker: Talker, f: &Fields<'_>) -> Result<Vtg, ParseError> {
    f.need(8)?;
    Ok(Vtg {
        talker,
        course_true_deg: f.f64(0)?,
        course_mag_deg: f.f64(2)?,
        speed_kn: f.f64(4)?,
        speed_kmh: f.f64(6)?,
        faa_mode: f.char(8)?,
    })
}

fn parse_gll(talker: Talker, f: &Fields<'_>) -> Result<Gll, ParseError> {
    f.need(6)?;
    let (lat_deg, lon_deg) = f.lat_lon(0)?;
    Ok(Gll {
        talker,
        lat_deg,
        lon_deg,
        time_ms: f.time(4)?,
        status: f.char(5)?,
        faa_mode: f.char(6)?,
    })
}

fn parse_gns(talker: Talker, f: &Fields<'_>) -> Result<Gns, ParseError> {
    f.need(12)?;
    let (lat_deg, lon_deg) = f.lat_lon(1)?;
    let mode_field = f.get(5);
    if mode_field.len() > 8 || !mode_field.iter().all(u8::is_ascii_uppercase) {
        return Err(bad(5));
    }
    let mut mode = [0u8; 8];
    mode[..mode_field.len()].copy_from_slice(mode_field);
    Ok(Gns {
        talker,
        time_ms: f.time(0)?,
        lat_deg,
        lon_deg,
        mode,
        mode_len: u8::try_from(mode_field.len()).unwrap_or(0),
        sats_used: f.uint(6)?,
        hdop: f.dop(7)?,
        alt_msl_m: f.f64(8)?,
        geoid_sep_m: f.f64(9)?,
        nav_status: f.char(12)?,
    })
}

fn parse_zda(talker: Talker, f: &Fields<'_>) -> Result<Zda, ParseError> {
    f.need(4)?;
    let day = f.uint::<u8>(1)?;
    let month = f.uint::<u8>(2)?;
    let year = f.uint::<u16>(3)?;
    let date = match (year, month, day) {
        (Some(y), Some(m), Some(d)) => Some(date_checked(y, m, d).ok_or(bad(1))?),
        _ => None,
    };
    let zone_hours = match f.get(4) {
        [] => None,
        [b'-', rest @ ..] => Some(
            -parse_u64(rest)
                .and_then(|v| i8::try_from(v).ok())
                .ok_or(bad(4))?,
        ),
        [b'+', rest @ ..] | rest => Some(
            parse_u64(rest)
                .and_then(|v| i8::try_from(v).ok())
                .ok_or(bad(4))?,
        ),
    };
    Ok(Zda {
        talker,
        time_ms: f.time(0)?,
        date,
        zone_hours,
        zone_minutes: f.uint(5)?,
    })
}

fn parse_gst(talker: Talker, f: &Fields<'_>) -> Result<Gst, ParseError> {
    f.need(7)?;
    Ok(Gst {
        talker,
        time_ms: f.time(0)?,
        rms_m: f.f64(1)?,
        semi_major_m: f.f64(2)?,
        semi_minor_m: f.f64(3)?,
        orientation_deg: f.f64(4)?,
        std_lat_m: f.f64(5)?,
        std_lon_m: f.f64(6)?,
        std_alt_m: f.f64(7)?,
    })
}

fn parse_rmb<'a>(talker: Talker, f: &Fields<'a>) -> Result<Rmb<'a>, ParseError> {
    f.need(13)?;
    let (dest_lat_deg, dest_lon_deg) = f.lat_lon(5)?;
    Ok(Rmb {
        talker,
        status: f.char(0)?,
        xte_nm: f.f64(1)?,
        steer: f.char(2)?,
        origin_id: f.get(3),
        dest_id: f.get(4),
        dest_lat_deg,
        dest_lon_deg,
        range_nm: f.f64(9)?,
        bearing_true_deg: f.f64(10)?,
        closing_kn: f.f64(11)?,
        arrival: f.char(12)?,
        faa_mode: f.char(13)?,
    })
}

fn parse_hdg(talker: Talker, f: &Fields<'_>) -> Result<Hdg, ParseError> {
    f.need(5)?;
    Ok(Hdg {
        talker,
        sensor_deg: f.f64(0)?,
        deviation_deg: f.east_west(1)?,
        variation_deg: f.east_west(3)?,
    })
}

fn parse_hdt(talker: Talker, f: &Fields<'_>) -> Result<Hdt, ParseError> {
    f.need(1)?;
    match f.get(1) {
        [] | b"T" => {}
        _ => return Err(bad(1)),
    }
    Ok(Hdt {
        talker,
        heading_true_deg: f.f64(0)?,
    })
}

fn metres(f: &Fields<'_>, i: usize) -> Result<Option<f64>, ParseError> {
    match f.get(i + 1) {
        [] | b"M" => f.f64(i),
        _ => Err(bad(i + 1)),
    }
}

fn parse_pgrme(f: &Fields<'_>) -> Result<Pgrme, ParseError> {
    f.need(6)?;
    Ok(Pgrme {
        horizontal_m: metres(f, 0)?,
        vertical_m: metres(f, 2)?,
        spherical_m: metres(f, 4)?,
    })
}

fn parse_pgrmz(f: &Fields<'_>) -> Result<Pgrmz, ParseError> {
    f.need(2)?;
    let alt_m = match f.get(1) {
        b"f" | b"F" => f.f64(0)?.map(|ft| ft * FEET_TO_M),
        b"m" | b"M" => f.f64(0)?,
        [] if f.get(0).is_empty() => None,
        _ => return Err(bad(1)),
    };
    Ok(Pgrmz {
        alt_m,
        fix_dim: f.uint::<u8>(2)?.filter(|d| (1..=3).contains(d)),
    })
}

// ---------------------------------------------------------------------------------------------
// Decoder
// ---------------------------------------------------------------------------------------------

/// One framed sentence as it came out of the [`Decoder`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decoded<'a> {
    /// The sentence bytes from the start character to the checksum, no terminator. Empty when
    /// the framer dropped the bytes before the sentence was complete.
    pub raw: &'a [u8],
    /// The decoded sentence or why it was rejected.
    pub result: Result<Sentence<'a>, DecodeError>,
}

/// Framer + parser + counters: what the device task feeds with the bytes it reads.
#[derive(Debug, Clone, Default)]
pub struct Decoder {
    framer: Framer,
    stats: CodecStats,
}

impl Decoder {
    /// A decoder with zeroed counters.
    pub const fn new() -> Self {
        Self {
            framer: Framer::new(),
            stats: CodecStats {
                bytes: 0,
                sentences_good: 0,
                checksum_failures: 0,
                malformed: 0,
                ignored: 0,
                overlong: 0,
            },
        }
    }

    /// Feeds `bytes`; calls `on_sentence` for every sentence or rejection, in stream order.
    pub fn push(&mut self, bytes: &[u8], mut on_sentence: impl FnMut(Decoded<'_>)) {
        let Self { framer, stats } = self;
        stats.bytes += bytes.len() as u64;
        framer.push(bytes, |frame| {
            let decoded = match frame {
                Ok(raw) => Decoded {
                    raw,
                    result: parse(raw).map_err(DecodeError::Parse),
                },
                Err(e) => Decoded {
                    raw: &[],
                    result: Err(DecodeError::Frame(e)),
                },
            };
            count(stats, &decoded.result);
            on_sentence(decoded);
        });
    }

    /// Like [`Decoder::push`], but hands out only the sentences that decoded (rejections are
    /// still counted).
    pub fn push_sentences(&mut self, bytes: &[u8], mut on_sentence: impl FnMut(&Sentence<'_>)) {
        self.push(bytes, |d| {
            if let Ok(s) = &d.result {
                on_sentence(s);
            }
        });
    }

    /// Forgets a sentence in flight (the port was closed: its rest will never come). Not
    /// counted; the counters keep running.
    pub fn reset(&mut self) {
        self.framer.finish();
    }

    /// End of stream: counts a sentence left incomplete as malformed and reports it.
    pub fn finish(&mut self, mut on_sentence: impl FnMut(Decoded<'_>)) {
        if let Some(e) = self.framer.finish() {
            let result = Err(DecodeError::Frame(e));
            count(&mut self.stats, &result);
            on_sentence(Decoded { raw: &[], result });
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> CodecStats {
        self.stats
    }
}

fn count(stats: &mut CodecStats, result: &Result<Sentence<'_>, DecodeError>) {
    match result {
        Ok(s) if s.is_other() => stats.ignored += 1,
        Ok(_) => stats.sentences_good += 1,
        Err(DecodeError::Parse(p)) if p.is_checksum() => stats.checksum_failures += 1,
        Err(DecodeError::Frame(FrameError::Overlong)) => stats.overlong += 1,
        Err(_) => stats.malformed += 1,
    }
}

#[cfg(test)]
mod tests;
