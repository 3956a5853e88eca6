//! Epoch assembly: folds the sentences of one receiver epoch into one [`Fix`].
//!
//! Pure: no I/O, no clock, no heap allocation. Time comes in as arguments: the caller passes
//! each sentence's arrival time (CLOCK_MONOTONIC nanoseconds) with it.
//!
//! A receiver reports an epoch as several sentences sharing a UTC time of day. An epoch ends
//! when one of these happens:
//!
//! - a time-stamped sentence carries a different time of day (more than [`TIME_TOLERANCE_MS`]
//!   away, which absorbs the few-millisecond jitter some receivers put on GLL, see the
//!   eXplorist210 capture);
//! - a sentence that appears once per epoch (GGA, RMC, GLL, GNS, VTG, ZDA, GST, RMB, PGRME,
//!   PGRMZ, per talker) appears a second time: this closes epochs of receivers that send no
//!   time while they have no fix, and makes a frozen receiver that repeats its timestamp
//!   visible;
//! - the learned cycle ender arrives. Like gpsd, the assembler learns which sentence ends the
//!   receiver's cycle: when the same sentence (type and talker, seen once in the epoch) was the
//!   last of two epochs in a row, the next epochs are emitted as soon as it arrives instead of
//!   when the next epoch's first sentence does. A premature ender (a time-stamped sentence of
//!   the same epoch arrives after it) is forgotten, the epoch is reopened and emitted again
//!   with the late sentences merged in, and relearning then needs a longer streak.
//!
//! Sentences without a time (GSA, GSV, VTG, HDG, HDT, PGRME, PGRMZ, RMB) belong to the epoch
//! being assembled. Garmin handhelds send GLL one second after their GGA/RMC (garmin48
//! capture); that GLL carries a newer position and is its own epoch, as it is for gpsd.
//!
//! The fix mode follows gpsd's rules sentence by sentence (GGA quality, altitude and satellite
//! count; GSA mode; RMC, GLL and GNS status; PGRMZ), including gpsd's refusal to step a 3D fix
//! down to 2D while an altitude is known, so that [`Fix::mode`] means what gpsd's TPV `mode`
//! means.

use super::nmea::{
    wrap_360, Date, Gga, Gll, Gns, Gst, Gsv, Hdg, Hdt, Pgrme, Pgrmz, Rmb, Rmc, Sentence, Talker,
    Vtg, Zda, KNOTS_TO_MPS, NM_TO_M,
};
use crate::civil::days_from_civil;

/// Time-of-day differences up to this are the same epoch (gpsd uses the same 10 ms).
pub const TIME_TOLERANCE_MS: u32 = 10;

const DAY_MS: u32 = 86_400_000;

/// PGRME horizontal error (taken as CEP50, like gpsd) to DRMS: DRMS = sigma * sqrt(2) and
/// CEP50 = 1.1774 sigma for a circular normal distribution.
pub const CEP50_TO_DRMS: f64 = core::f64::consts::SQRT_2 / 1.1774;
/// PGRME vertical error (taken as a 50% bound) to one sigma: 50% of a normal lies within
/// 0.6745 sigma.
pub const VERTICAL50_TO_SIGMA: f64 = 1.0 / 0.6745;

/// Capacity of a waypoint ID copied from RMB; longer IDs are cut.
pub const WAYPOINT_ID_LEN: usize = 16;

/// A waypoint name from RMB, in a fixed array.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WaypointId {
    bytes: [u8; WAYPOINT_ID_LEN],
    len: u8,
}

impl WaypointId {
    /// Copies up to [`WAYPOINT_ID_LEN`] bytes.
    pub fn new(id: &[u8]) -> Self {
        let n = id.len().min(WAYPOINT_ID_LEN);
        let mut bytes = [0; WAYPOINT_ID_LEN];
        bytes[..n].copy_from_slice(&id[..n]);
        Self {
            bytes,
            len: n as u8,
        }
    }

    /// The ID bytes.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len).min(WAYPOINT_ID_LEN)]
    }

    /// The ID as text ("" if it is not UTF-8; NMEA is ASCII).
    pub fn as_str(&self) -> &str {
        core::str::from_utf8(self.as_bytes()).unwrap_or("")
    }

    /// True when no ID was sent.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// Navigation to the active waypoint, from RMB.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RouteStatus {
    /// RMB status `A` (data valid); `false` means the receiver flags the data as a warning.
    pub valid: bool,
    /// Cross-track error, metres.
    pub xte_m: Option<f64>,
    /// Direction to steer to get back on track: `b'L'` or `b'R'`.
    pub steer: Option<u8>,
    /// Origin waypoint.
    pub origin: WaypointId,
    /// Destination waypoint.
    pub destination: WaypointId,
    /// Destination latitude, degrees.
    pub dest_lat_deg: Option<f64>,
    /// Destination longitude, degrees.
    pub dest_lon_deg: Option<f64>,
    /// Range to the destination, metres.
    pub range_m: Option<f64>,
    /// Bearing to the destination, degrees true.
    pub bearing_true_deg: Option<f64>,
    /// Closing velocity towards the destination, metres per second.
    pub closing_mps: Option<f64>,
    /// Arrival flag: arrival circle entered or perpendicular through the waypoint passed.
    pub arrived: bool,
}

impl RouteStatus {
    fn from_rmb(r: &Rmb<'_>) -> Self {
        Self {
            valid: r.status == Some(b'A'),
            xte_m: r.xte_nm.map(|v| v * NM_TO_M),
            steer: r.steer,
            origin: WaypointId::new(r.origin_id),
            destination: WaypointId::new(r.dest_id),
            dest_lat_deg: r.dest_lat_deg,
            dest_lon_deg: r.dest_lon_deg,
            range_m: r.range_nm.map(|v| v * NM_TO_M),
            bearing_true_deg: r.bearing_true_deg,
            closing_mps: r.closing_kn.map(|v| v * KNOTS_TO_MPS),
            arrived: r.arrival == Some(b'A'),
        }
    }
}

/// One receiver epoch, combined from its sentences. `None` means the epoch did not say.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Fix {
    /// CLOCK_MONOTONIC arrival time, ns, of the last sentence of the epoch: the cycle ender
    /// once learned, otherwise the last sentence before the next epoch began.
    pub mono_ns: u64,
    /// CLOCK_MONOTONIC arrival time, ns, of the epoch's first sentence: the closest the
    /// daemon sees to the moment the position is for (0 when not known).
    pub first_mono_ns: u64,
    /// UTC time, Unix nanoseconds (millisecond resolution). Only when a date is known: from
    /// this epoch's RMC or ZDA, or carried from an earlier one across midnight. Dates are as
    /// the receiver sends them (two-digit years resolved 80..=99 -> 19xx, 00..=79 -> 20xx);
    /// a receiver hit by GPS week rollover reports a date 1024 weeks early and nothing here
    /// can tell.
    pub utc_ns: Option<i64>,
    /// UTC time of day, milliseconds since midnight.
    pub time_of_day_ms: Option<u32>,
    /// gpsd TPV mode: 0 nothing seen, 1 no fix, 2 2D, 3 3D.
    pub mode: u8,
    /// GGA fix quality (0 invalid, 1 GPS, 2 DGPS, 3 PPS, 4 RTK fixed, 5 RTK float, 6 dead
    /// reckoning, 7 manual, 8 simulator).
    pub quality: Option<u8>,
    /// Latitude, degrees (WGS84), only with mode >= 2.
    pub lat_deg: Option<f64>,
    /// Longitude, degrees (WGS84), only with mode >= 2.
    pub lon_deg: Option<f64>,
    /// Altitude above mean sea level, metres (GGA, GNS or PGRMZ), only with mode >= 2.
    pub alt_msl_m: Option<f64>,
    /// Height above the WGS84 ellipsoid: MSL altitude + geoid separation, when both known.
    pub alt_hae_m: Option<f64>,
    /// Geoid separation, metres.
    pub geoid_sep_m: Option<f64>,
    /// Speed over ground, m/s (RMC, else VTG), only with mode >= 2.
    pub speed_mps: Option<f64>,
    /// Course over ground, degrees true (RMC, else VTG), only with mode >= 2. Meaningless at
    /// rest.
    pub track_deg: Option<f64>,
    /// Satellites used: the largest of GGA's and GNS's count and the PRNs listed by the
    /// epoch's GSAs.
    pub sats_used: Option<u8>,
    /// Satellites in view: sum over constellations of the latest GSV totals (a GSV group may
    /// span epochs; a constellation not refreshed for 10 epochs drops out).
    pub sats_visible: Option<u8>,
    /// Horizontal DOP (GSA, else GGA, else GNS).
    pub hdop: Option<f64>,
    /// Vertical DOP (GSA).
    pub vdop: Option<f64>,
    /// Position DOP (GSA).
    pub pdop: Option<f64>,
    /// Horizontal position error, metres, as DRMS (the radial error of one sigma per axis,
    /// the figure u-blox-style "horizontal accuracy" and ArduPilot's 5 m check use): from GST
    /// as sqrt(std_lat^2 + std_lon^2), else from PGRME taken as CEP50 (gpsd's assumption)
    /// times [`CEP50_TO_DRMS`].
    pub epe_h_m: Option<f64>,
    /// Vertical position error, metres, one sigma: GST std_alt, else PGRME vertical taken as
    /// a 50% bound times [`VERTICAL50_TO_SIGMA`].
    pub epe_v_m: Option<f64>,
    /// GST latitude error, metres, one sigma.
    pub std_lat_m: Option<f64>,
    /// GST longitude error, metres, one sigma.
    pub std_lon_m: Option<f64>,
    /// GST altitude error, metres, one sigma.
    pub std_alt_m: Option<f64>,
    /// True heading, degrees: HDT, else HDG's magnetic heading plus the variation (HDG's own,
    /// else RMC's).
    pub heading_true_deg: Option<f64>,
    /// Magnetic heading, degrees: HDG sensor heading plus deviation (east positive).
    pub heading_mag_deg: Option<f64>,
    /// Magnetic variation, degrees, east positive: this epoch's RMC, else the last one seen.
    pub magvar_deg: Option<f64>,
    /// RMC status: `Some(true)` for `A`, `Some(false)` for anything else, `None` without RMC.
    pub rmc_valid: Option<bool>,
    /// The GGA repeated the previous GGA's timestamp: a frozen receiver, mode forced to 1.
    pub frozen: bool,
    /// Active route, from RMB.
    pub route: Option<RouteStatus>,
}

/// What identifies a sentence for epoch boundaries and cycle-ender learning.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Gga,
    Rmc,
    Gsa,
    Gsv,
    GsvLast,
    Vtg,
    Gll,
    Gns,
    Zda,
    Gst,
    Rmb,
    Hdg,
    Hdt,
    Pgrme,
    Pgrmz,
}

impl Kind {
    /// Types a receiver sends once per epoch: a second one starts a new epoch.
    fn once_per_epoch(self) -> bool {
        matches!(
            self,
            Kind::Gga
                | Kind::Rmc
                | Kind::Vtg
                | Kind::Gll
                | Kind::Gns
                | Kind::Zda
                | Kind::Gst
                | Kind::Rmb
                | Kind::Pgrme
                | Kind::Pgrmz
        )
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Ident {
    kind: Kind,
    talker: Talker,
}

const MAX_IDENTS: usize = 24;

/// GSA sentences of one epoch, combined.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct GsaAgg {
    seen: bool,
    mode: Option<u8>,
    prn_count: u8,
    pdop: Option<f64>,
    hdop: Option<f64>,
    vdop: Option<f64>,
}

/// Sentences of the epoch being assembled.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Acc {
    has_data: bool,
    time_ms: Option<u32>,
    first_mono_ns: u64,
    last_mono_ns: u64,
    idents: [Option<(Ident, u8)>; MAX_IDENTS],
    last_ident: Option<Ident>,
    /// gpsd-style mode after the epoch's sentences so far.
    mode: u8,
    alt_seen: bool,
    frozen: bool,
    gga: Option<Gga>,
    rmc: Option<Rmc>,
    gll: Option<Gll>,
    gns: Option<Gns>,
    vtg: Option<Vtg>,
    zda: Option<Zda>,
    gst: Option<Gst>,
    hdg: Option<Hdg>,
    hdt: Option<Hdt>,
    pgrme: Option<Pgrme>,
    pgrmz: Option<Pgrmz>,
    rmb: Option<RouteStatus>,
    gsa: GsaAgg,
}

impl Acc {
    fn count(&self, id: Ident) -> u8 {
        self.idents
            .iter()
            .flatten()
            .find(|(i, _)| *i == id)
            .map_or(0, |(_, n)| *n)
    }

    fn note(&mut self, id: Ident) {
        for slot in self.idents.iter_mut() {
            match slot {
                Some((i, n)) if *i == id => {
                    *n = n.saturating_add(1);
                    return;
                }
                None => {
                    *slot = Some((id, 1));
                    return;
                }
                Some(_) => {}
            }
        }
    }

    /// Takes every part `newer` has over `self` (used when a premature epoch is reopened).
    fn absorb(&mut self, newer: &Acc) {
        fn take<T: Copy>(old: &mut Option<T>, new: Option<T>) {
            if new.is_some() {
                *old = new;
            }
        }
        take(&mut self.time_ms, newer.time_ms);
        take(&mut self.gga, newer.gga);
        take(&mut self.rmc, newer.rmc);
        take(&mut self.gll, newer.gll);
        take(&mut self.gns, newer.gns);
        take(&mut self.vtg, newer.vtg);
        take(&mut self.zda, newer.zda);
        take(&mut self.gst, newer.gst);
        take(&mut self.hdg, newer.hdg);
        take(&mut self.hdt, newer.hdt);
        take(&mut self.pgrme, newer.pgrme);
        take(&mut self.pgrmz, newer.pgrmz);
        take(&mut self.rmb, newer.rmb);
        if newer.gsa.seen {
            self.gsa = newer.gsa;
        }
        for (id, n) in newer.idents.iter().flatten() {
            for _ in 0..*n {
                self.note(*id);
            }
        }
        self.has_data |= newer.has_data;
        self.alt_seen |= newer.alt_seen;
        self.frozen |= newer.frozen;
        self.mode = newer.mode;
        self.last_ident = newer.last_ident.or(self.last_ident);
        self.last_mono_ns = newer.last_mono_ns.max(self.last_mono_ns);
    }
}

/// What closed an epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Close {
    /// A time-stamped sentence of another time arrived.
    TimeChange,
    /// A once-per-epoch sentence arrived a second time.
    Repeat,
    /// The learned cycle ender arrived.
    Ender,
    /// End of stream.
    Flush,
    /// The line went quiet after the epoch's last sentence (the receiver's burst ended).
    Quiet,
}

/// Satellites in view per constellation (talker), for [`Fix::sats_visible`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct SkySlot {
    talker: Talker,
    in_view: u8,
    epoch_seq: u64,
}

const SKY_SLOTS: usize = 8;
const SKY_MAX_AGE_EPOCHS: u64 = 10;
/// Epochs in which the learned ender did not show up before it is forgotten.
const ENDER_MAX_MISSES: u8 = 3;
/// Longest streak relearning can ask for after repeated premature enders.
const ENDER_MAX_STREAK: u8 = 8;

/// Combines sentences into one [`Fix`] per receiver epoch.
#[derive(Debug, Clone)]
pub struct EpochAssembler {
    acc: Acc,
    /// The last epoch emitted at its cycle ender, kept until the next time-stamped sentence
    /// shows whether the ender was premature.
    emitted_at_ender: Option<Acc>,
    ender: Option<Ident>,
    ender_misses: u8,
    streak_needed: u8,
    prev_last: Option<Ident>,
    streak: u8,
    /// Mode at the end of the previous epoch (gpsd carries it across epochs).
    mode: u8,
    prev_alt_seen: bool,
    prev_sats_used: u8,
    last_gga: Option<(Talker, Option<u32>)>,
    date: Option<(Date, u32)>,
    magvar_deg: Option<f64>,
    sky: [SkySlot; SKY_SLOTS],
    epoch_seq: u64,
    last_time_of_day_ms: Option<u32>,
    /// The time of the epoch last emitted because the line went quiet: a sentence of that
    /// time arriving after it is late, and dropped, so that the epoch is published once.
    quiet_time_ms: Option<u32>,
    /// Late sentences dropped so.
    late: u64,
}

impl Default for EpochAssembler {
    fn default() -> Self {
        Self::new()
    }
}

fn tod_diff_ms(a: u32, b: u32) -> u32 {
    let d = (a + DAY_MS - b % DAY_MS) % DAY_MS;
    d.min(DAY_MS - d)
}

impl EpochAssembler {
    /// An assembler that has seen nothing.
    pub fn new() -> Self {
        Self {
            acc: Acc::default(),
            emitted_at_ender: None,
            ender: None,
            ender_misses: 0,
            streak_needed: 2,
            prev_last: None,
            streak: 0,
            mode: 0,
            prev_alt_seen: false,
            prev_sats_used: 0,
            last_gga: None,
            date: None,
            magvar_deg: None,
            sky: [SkySlot::default(); SKY_SLOTS],
            epoch_seq: 0,
            last_time_of_day_ms: None,
            quiet_time_ms: None,
            late: 0,
        }
    }

    /// Adds one sentence that arrived at `mono_ns`; calls `out` for each epoch it completes
    /// (zero, one, or at a reopened premature epoch two).
    pub fn push(&mut self, s: &Sentence<'_>, mono_ns: u64, out: &mut impl FnMut(Fix)) {
        let Some((id, time_ms)) = ident_of(s) else {
            // Unsupported types carry nothing, but they are part of the epoch under way.
            if self.acc.has_data {
                self.acc.last_mono_ns = mono_ns;
            }
            return;
        };

        if let (Some(t), Some(quiet)) = (time_ms, self.quiet_time_ms) {
            if tod_diff_ms(t, quiet) <= TIME_TOLERANCE_MS {
                self.late += 1;
                return;
            }
            self.quiet_time_ms = None;
        }

        if let (Some(t), Some(prev)) = (time_ms, self.emitted_at_ender.as_ref()) {
            let same_time = prev
                .time_ms
                .is_some_and(|pt| tod_diff_ms(t, pt) <= TIME_TOLERANCE_MS);
            let repeat = id.kind.once_per_epoch() && prev.count(id) > 0;
            if same_time && !repeat {
                // The ender was premature: this sentence belongs to the epoch already emitted.
                let mut reopened = *prev;
                reopened.absorb(&self.acc);
                self.acc = reopened;
                self.ender = None;
                self.streak = 0;
                self.streak_needed = (self.streak_needed + 1).min(ENDER_MAX_STREAK);
            }
            self.emitted_at_ender = None;
        }

        let time_changed = matches!((time_ms, self.acc.time_ms),
            (Some(t), Some(at)) if tod_diff_ms(t, at) > TIME_TOLERANCE_MS);
        let repeated = id.kind.once_per_epoch() && self.acc.count(id) > 0;
        if self.acc.has_data && (time_changed || repeated) {
            let why = if time_changed {
                Close::TimeChange
            } else {
                Close::Repeat
            };
            self.close(why, out);
        }

        if !self.acc.has_data {
            self.acc.first_mono_ns = mono_ns;
        }
        self.apply(s, id, time_ms);
        self.acc.last_mono_ns = mono_ns;

        if self.ender == Some(id) {
            self.close(Close::Ender, out);
        }
    }

    /// UTC time of day of the last fix emitted, ms since midnight.
    pub fn last_time_of_day_ms(&self) -> Option<u32> {
        self.last_time_of_day_ms
    }

    /// End of stream: emits the epoch under way, if any.
    pub fn flush(&mut self, out: &mut impl FnMut(Fix)) {
        if self.acc.has_data {
            self.close(Close::Flush, out);
        }
        self.emitted_at_ender = None;
    }

    /// CLOCK_MONOTONIC arrival time of the last sentence of the epoch under way, when one is
    /// under way (some sentence arrived and the epoch was not emitted yet).
    pub fn pending_since_ns(&self) -> Option<u64> {
        self.acc.has_data.then_some(self.acc.last_mono_ns)
    }

    /// The line went quiet after the epoch under way: emits it now instead of when the next
    /// epoch begins. Silence marks the end of a receiver's burst as a time change does, so the
    /// cycle ender is learned from it too. A sentence of the same time that still arrives is
    /// late: it is dropped and counted ([`EpochAssembler::late_sentences`]), never published
    /// as a second epoch.
    pub fn flush_quiet(&mut self, out: &mut impl FnMut(Fix)) {
        if !self.acc.has_data {
            return;
        }
        let time_ms = self.acc.time_ms;
        self.close(Close::Quiet, out);
        self.quiet_time_ms = time_ms;
        self.emitted_at_ender = None;
    }

    /// Sentences dropped because they came after their epoch had been emitted on silence.
    pub fn late_sentences(&self) -> u64 {
        self.late
    }

    fn apply(&mut self, s: &Sentence<'_>, id: Ident, time_ms: Option<u32>) {
        let acc = &mut self.acc;
        if !acc.has_data {
            acc.has_data = true;
            acc.mode = self.mode;
        }
        if acc.time_ms.is_none() {
            acc.time_ms = time_ms;
        }
        acc.note(id);
        acc.last_ident = match s {
            Sentence::Gsv(g) if !g.is_last() => None,
            _ => Some(id),
        };
        let alt_known = acc.alt_seen || self.prev_alt_seen;
        // Each arm proposes a mode as gpsd's sentence handler would (None: leaves it).
        let proposed: Option<u8> = match s {
            Sentence::Gga(g) => {
                let frozen = self
                    .last_gga
                    .is_some_and(|(t, tm)| t == g.talker && tm.is_some() && tm == g.time_ms);
                self.last_gga = Some((g.talker, g.time_ms));
                if g.alt_msl_m.is_some() && g.lat_deg.is_some() {
                    acc.alt_seen = true;
                }
                keep_positioned(&mut acc.gga, *g, |x| x.lat_deg.is_some());
                let sats = g.sats_used.unwrap_or(0);
                if frozen {
                    acc.frozen = true;
                    Some(1)
                } else if g.lat_deg.is_none() || g.quality == Some(0) || sats < 3 {
                    Some(1)
                } else if g.alt_msl_m.is_some() && sats >= 4 {
                    Some(3)
                } else {
                    Some(2)
                }
            }
            Sentence::Rmc(r) => {
                if r.magvar_deg.is_some() {
                    self.magvar_deg = r.magvar_deg;
                }
                if let Some(d) = r.date {
                    if let Some(t) = r.time_ms {
                        self.date = Some((d, t));
                    }
                }
                keep_positioned(&mut acc.rmc, *r, Rmc::is_valid);
                if !r.is_valid() || r.lat_deg.is_none() {
                    Some(1)
                } else if self.prev_sats_used > 3 || acc.gsa.prn_count > 3 || alt_known {
                    // gpsd: "4 sats used means 3D", and a known altitude means 3D.
                    Some(3)
                } else {
                    Some(acc.mode.clamp(2, 3))
                }
            }
            Sentence::Gsa(g) => {
                let agg = &mut acc.gsa;
                agg.seen = true;
                agg.prn_count = agg.prn_count.saturating_add(g.prn_count);
                if agg.pdop.is_none() && agg.hdop.is_none() && agg.vdop.is_none() {
                    (agg.pdop, agg.hdop, agg.vdop) = (g.pdop, g.hdop, g.vdop);
                }
                let m = g.mode.filter(|m| (1..=3).contains(m));
                agg.mode = agg.mode.max(m);
                if acc.frozen {
                    None
                } else {
                    agg.mode
                }
            }
            Sentence::Gsv(g) => {
                note_sky(&mut self.sky, self.epoch_seq, g);
                None
            }
            Sentence::Vtg(v) => {
                acc.vtg = Some(*v);
                None
            }
            Sentence::Gll(g) => {
                keep_positioned(&mut acc.gll, *g, |x| x.status == Some(b'A'));
                let valid =
                    g.status == Some(b'A') && g.faa_mode != Some(b'N') && g.lat_deg.is_some();
                if !valid {
                    Some(1)
                } else if alt_known || self.prev_sats_used > 3 || acc.gsa.prn_count > 3 {
                    Some(3)
                } else {
                    Some(2)
                }
            }
            Sentence::Gns(g) => {
                if g.alt_msl_m.is_some() && g.lat_deg.is_some() {
                    acc.alt_seen = true;
                }
                keep_positioned(&mut acc.gns, *g, Gns::is_valid);
                if g.mode().first().is_none_or(|&m| m == b'N') {
                    Some(1)
                } else if matches!(g.nav_status, Some(b'U') | Some(b'V')) {
                    None
                } else if g.lat_deg.is_none() {
                    Some(1)
                } else if g.alt_msl_m.is_some() && g.sats_used.unwrap_or(0) > 3 {
                    Some(3)
                } else {
                    Some(2)
                }
            }
            Sentence::Zda(z) => {
                if let (Some(d), Some(t)) = (z.date, z.time_ms) {
                    self.date = Some((d, t));
                }
                acc.zda = Some(*z);
                None
            }
            Sentence::Gst(g) => {
                acc.gst = Some(*g);
                None
            }
            Sentence::Rmb(r) => {
                acc.rmb = Some(RouteStatus::from_rmb(r));
                None
            }
            Sentence::Hdg(h) => {
                acc.hdg = Some(*h);
                None
            }
            Sentence::Hdt(h) => {
                acc.hdt = Some(*h);
                None
            }
            Sentence::Pgrme(p) => {
                acc.pgrme = Some(*p);
                None
            }
            Sentence::Pgrmz(p) => {
                if p.alt_m.is_some() {
                    acc.alt_seen = true;
                }
                acc.pgrmz = Some(*p);
                p.fix_dim
            }
            Sentence::Other(_) => None,
        };
        if let Some(m) = proposed {
            // gpsd does not step a 3D fix down to 2D while an altitude is known.
            let hold_3d = acc.mode == 3 && m == 2 && (acc.alt_seen || self.prev_alt_seen);
            if !hold_3d {
                acc.mode = m;
            }
        }
    }

    fn sats_visible(&self) -> Option<u8> {
        let now = self.epoch_seq + 1;
        let mut total: Option<u8> = None;
        for s in &self.sky {
            if s.epoch_seq > 0 && now - s.epoch_seq <= SKY_MAX_AGE_EPOCHS {
                total = Some(total.unwrap_or(0).saturating_add(s.in_view));
            }
        }
        total
    }

    fn close(&mut self, why: Close, out: &mut impl FnMut(Fix)) {
        let acc = core::mem::take(&mut self.acc);
        let fix = self.build(&acc);
        let by_ender = why == Close::Ender;

        // Cycle-ender learning, only from epochs that a time change closed: without a time
        // (a receiver without fix) the true cycle boundary is unknown.
        let last = acc
            .last_ident
            .filter(|id| acc.count(*id) == 1 && matches!(why, Close::TimeChange | Close::Quiet));
        if !by_ender {
            match self.ender {
                Some(e) if acc.count(e) == 0 => {
                    self.ender_misses += 1;
                    if self.ender_misses >= ENDER_MAX_MISSES {
                        self.ender = None;
                        self.streak = 0;
                    }
                }
                _ => self.ender_misses = 0,
            }
            if self.ender.is_none() {
                if last.is_some() && last == self.prev_last {
                    self.streak = self.streak.saturating_add(1);
                } else {
                    self.streak = u8::from(last.is_some());
                }
                if self.streak >= self.streak_needed {
                    self.ender = last;
                    self.ender_misses = 0;
                }
            }
        } else {
            self.ender_misses = 0;
        }
        self.prev_last = last;

        self.mode = acc.mode;
        self.prev_alt_seen = acc.alt_seen;
        let used = fix.sats_used.unwrap_or(0);
        self.prev_sats_used = if acc.gsa.seen {
            acc.gsa.prn_count
        } else {
            used
        };
        self.epoch_seq += 1;
        self.emitted_at_ender = by_ender.then_some(acc);
        if fix.time_of_day_ms.is_some() {
            self.last_time_of_day_ms = fix.time_of_day_ms;
        }
        out(fix);
    }

    fn build(&mut self, acc: &Acc) -> Fix {
        // An explicit "invalid" from RMC or GLL wins over the rest of the epoch (simulator
        // mode sends RMC V and GLL V next to a GGA of quality 8 and a GSA of 3D).
        let said_invalid = acc.rmc.is_some_and(|r| !r.is_valid())
            || acc.gll.is_some_and(|g| g.status != Some(b'A'));
        let mode = if said_invalid {
            acc.mode.min(1)
        } else {
            acc.mode
        };
        let has_fix = mode >= 2;

        let gga = acc.gga.filter(|g| g.quality != Some(0));
        let gns = acc.gns.filter(Gns::is_valid);
        let rmc_ok = acc.rmc.filter(Rmc::is_valid);
        let gll = acc.gll.filter(|g| g.status == Some(b'A'));
        let position = gga
            .and_then(|g| g.lat_deg.zip(g.lon_deg))
            .or_else(|| gns.and_then(|g| g.lat_deg.zip(g.lon_deg)))
            .or_else(|| rmc_ok.and_then(|r| r.lat_deg.zip(r.lon_deg)))
            .or_else(|| gll.and_then(|g| g.lat_deg.zip(g.lon_deg)))
            .filter(|_| has_fix);

        let alt_msl_m = gga
            .and_then(|g| g.alt_msl_m)
            .or_else(|| gns.and_then(|g| g.alt_msl_m))
            .or_else(|| acc.pgrmz.and_then(|p| p.alt_m))
            .filter(|_| has_fix);
        let geoid_sep_m = acc
            .gga
            .and_then(|g| g.geoid_sep_m)
            .or_else(|| acc.gns.and_then(|g| g.geoid_sep_m));

        let vtg = acc.vtg.filter(|v| v.faa_mode != Some(b'N'));
        let speed_mps = rmc_ok
            .and_then(|r| r.speed_kn)
            .or_else(|| vtg.and_then(|v| v.speed_kn))
            .map(|kn| kn * KNOTS_TO_MPS)
            .or_else(|| vtg.and_then(|v| v.speed_kmh).map(|k| k / 3.6))
            .filter(|_| has_fix);
        let track_deg = rmc_ok
            .and_then(|r| r.course_true_deg)
            .or_else(|| vtg.and_then(|v| v.course_true_deg))
            .filter(|_| has_fix);

        let sats_used = [
            acc.gga.and_then(|g| g.sats_used),
            acc.gns.and_then(|g| g.sats_used),
            acc.gsa.seen.then_some(acc.gsa.prn_count),
        ]
        .into_iter()
        .flatten()
        .max();

        let hdop = acc
            .gsa
            .hdop
            .or_else(|| acc.gga.and_then(|g| g.hdop))
            .or_else(|| acc.gns.and_then(|g| g.hdop));

        let gst = acc.gst;
        let std_lat_m = gst.and_then(|g| g.std_lat_m);
        let std_lon_m = gst.and_then(|g| g.std_lon_m);
        let std_alt_m = gst.and_then(|g| g.std_alt_m);
        let epe_h_m = std_lat_m
            .zip(std_lon_m)
            .map(|(a, b)| a.hypot(b))
            .or_else(|| {
                acc.pgrme
                    .and_then(|p| p.horizontal_m)
                    .map(|h| h * CEP50_TO_DRMS)
            });
        let epe_v_m = std_alt_m.or_else(|| {
            acc.pgrme
                .and_then(|p| p.vertical_m)
                .map(|v| v * VERTICAL50_TO_SIGMA)
        });

        let magvar_deg = acc.rmc.and_then(|r| r.magvar_deg).or(self.magvar_deg);
        let heading_mag_deg = acc.hdg.and_then(|h| h.magnetic_deg());
        let heading_true_deg = acc.hdt.and_then(|h| h.heading_true_deg).or_else(|| {
            let variation = acc.hdg.and_then(|h| h.variation_deg).or(magvar_deg)?;
            heading_mag_deg.map(|m| wrap_360(m + variation))
        });

        // RMC and GGA carry the epoch's time; GLL's may jitter by a few milliseconds.
        let time_of_day_ms = acc
            .rmc
            .and_then(|r| r.time_ms)
            .or_else(|| acc.gga.and_then(|g| g.time_ms))
            .or_else(|| acc.gns.and_then(|g| g.time_ms))
            .or(acc.time_ms);
        let utc_ns = time_of_day_ms.and_then(|t| self.utc_ns(acc, t));

        Fix {
            mono_ns: acc.last_mono_ns,
            first_mono_ns: acc.first_mono_ns,
            utc_ns,
            time_of_day_ms,
            mode,
            quality: acc.gga.and_then(|g| g.quality),
            lat_deg: position.map(|p| p.0),
            lon_deg: position.map(|p| p.1),
            alt_msl_m,
            alt_hae_m: alt_msl_m.zip(geoid_sep_m).map(|(a, s)| a + s),
            geoid_sep_m,
            speed_mps,
            track_deg,
            sats_used,
            sats_visible: self.sats_visible(),
            hdop,
            vdop: acc.gsa.vdop,
            pdop: acc.gsa.pdop,
            epe_h_m,
            epe_v_m,
            std_lat_m,
            std_lon_m,
            std_alt_m,
            heading_true_deg,
            heading_mag_deg,
            magvar_deg,
            rmc_valid: acc.rmc.map(|r| r.is_valid()),
            frozen: acc.frozen,
            route: acc.rmb,
        }
    }

    /// UTC of the epoch: its own date when it has one, else the last date seen, advanced by a
    /// day when the time of day went back by more than twelve hours (midnight passed).
    fn utc_ns(&mut self, acc: &Acc, t: u32) -> Option<i64> {
        let own = acc
            .rmc
            .and_then(|r| r.date)
            .or_else(|| acc.zda.and_then(|z| z.date));
        let date = match own {
            Some(d) => d,
            None => {
                let (mut d, seen_at) = self.date?;
                if t + DAY_MS / 2 < seen_at {
                    d = next_day(d);
                }
                d
            }
        };
        self.date = Some((date, t));
        let days = days_from_civil(
            i64::from(date.year),
            u32::from(date.month),
            u32::from(date.day),
        );
        Some((days * i64::from(DAY_MS) + i64::from(t)) * 1_000_000)
    }
}

/// Records a GSV's satellites-in-view count for its constellation (talker).
fn note_sky(sky: &mut [SkySlot; SKY_SLOTS], seq: u64, g: &Gsv) {
    let Some(n) = g.sats_in_view else { return };
    let slot_index = sky
        .iter()
        .position(|s| s.epoch_seq > 0 && s.talker == g.talker)
        .or_else(|| sky.iter().position(|s| s.epoch_seq == 0))
        .or_else(|| {
            // All slots used: replace the oldest.
            sky.iter()
                .enumerate()
                .min_by_key(|(_, s)| s.epoch_seq)
                .map(|(i, _)| i)
        });
    let Some(i) = slot_index else { return };
    let slot = &mut sky[i];
    // Several signal sets of one constellation in one epoch list the same satellites.
    let in_view = if slot.epoch_seq == seq + 1 && slot.talker == g.talker {
        slot.in_view.max(n)
    } else {
        n
    };
    *slot = SkySlot {
        talker: g.talker,
        in_view,
        epoch_seq: seq + 1,
    };
}

/// Keeps the first sentence of a kind in the epoch unless a later one of another talker is
/// better (has what `good` asks for while the kept one does not).
fn keep_positioned<T: Copy>(slot: &mut Option<T>, new: T, good: impl Fn(&T) -> bool) {
    match slot {
        Some(old) if good(old) || !good(&new) => {}
        _ => *slot = Some(new),
    }
}

fn ident_of(s: &Sentence<'_>) -> Option<(Ident, Option<u32>)> {
    let (kind, talker, time) = match s {
        Sentence::Gga(g) => (Kind::Gga, g.talker, g.time_ms),
        Sentence::Rmc(r) => (Kind::Rmc, r.talker, r.time_ms),
        Sentence::Gsa(g) => (Kind::Gsa, g.talker, None),
        Sentence::Gsv(g) if g.is_last() => (Kind::GsvLast, g.talker, None),
        Sentence::Gsv(g) => (Kind::Gsv, g.talker, None),
        Sentence::Vtg(v) => (Kind::Vtg, v.talker, None),
        Sentence::Gll(g) => (Kind::Gll, g.talker, g.time_ms),
        Sentence::Gns(g) => (Kind::Gns, g.talker, g.time_ms),
        Sentence::Zda(z) => (Kind::Zda, z.talker, z.time_ms),
        Sentence::Gst(g) => (Kind::Gst, g.talker, g.time_ms),
        Sentence::Rmb(r) => (Kind::Rmb, r.talker, None),
        Sentence::Hdg(h) => (Kind::Hdg, h.talker, None),
        Sentence::Hdt(h) => (Kind::Hdt, h.talker, None),
        Sentence::Pgrme(_) => (Kind::Pgrme, Talker::PROPRIETARY, None),
        Sentence::Pgrmz(_) => (Kind::Pgrmz, Talker::PROPRIETARY, None),
        Sentence::Other(_) => return None,
    };
    Some((Ident { kind, talker }, time))
}

fn is_leap(y: u16) -> bool {
    (y.is_multiple_of(4) && !y.is_multiple_of(100)) || y.is_multiple_of(400)
}

fn next_day(d: Date) -> Date {
    let days_in_month = match d.month {
        2 if is_leap(d.year) => 29,
        2 => 28,
        4 | 6 | 9 | 11 => 30,
        _ => 31,
    };
    if d.day < days_in_month {
        Date {
            day: d.day + 1,
            ..d
        }
    } else if d.month < 12 {
        Date {
            month: d.month + 1,
            day: 1,
            ..d
        }
    } else {
        Date {
            year: d.year + 1,
            month: 1,
            day: 1,
        }
    }
}

#[cfg(test)]
mod tests;
