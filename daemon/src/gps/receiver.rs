//! The receiver as the core sees it: its port's traffic in, `gps` samples out. Decodes the
//! bytes ([`Decoder`]), assembles epochs ([`EpochAssembler`]), judges each one ([`Gate`]), and
//! republishes the last fix as stale once a second while the receiver is silent.
//!
//! An epoch is published on its learned cycle ender, and otherwise when the line goes quiet
//! after it ([`QuietRule`]): a receiver's last epoch before it stops, or an epoch whose usual
//! last sentence was dropped, is published within the quiet time instead of never or one epoch
//! late. The quiet time follows the line's speed and the receiver's own pauses inside a burst.
//!
//! Pure: no I/O, no clock. Time comes only from the inputs' `mono_ns` and the core's ticks,
//! so a recorded input replays to the same samples.

use umbra_msg::GpsFix;

use super::config::GpsSection;
use super::epoch::{EpochAssembler, Fix, RouteStatus};
use super::gate::Gate;
use super::nmea::{CodecStats, Decoder};
use super::wire::gps_wire;
use crate::device::{DecodeCounters, PortInput};

/// While silent, the stale fix is republished this often so that its age is visible, ns.
const STALE_REPEAT_NS: u64 = 1_000_000_000;

/// When the line counts as quiet after an epoch's last sentence: the longest of
/// [`QuietRule::MIN_CHARS`] character times at the port's speed, [`QuietRule::GAP_FACTOR`] times
/// the longest pause seen between two reads inside one epoch, and [`QuietRule::FLOOR_NS`]; at
/// most [`QuietRule::CEILING_NS`]. gpsd waits for the next epoch's first sentence instead.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuietRule {
    /// One character (10 bits, 8N1) at the port's speed, ns.
    char_ns: u64,
    /// The longest pause seen between two reads inside one epoch, ns.
    longest_gap_ns: u64,
}

impl QuietRule {
    /// Character times of silence that end a burst, whatever the receiver does.
    pub const MIN_CHARS: u64 = 32;
    /// How much longer than its longest pause inside a burst a receiver must stay silent.
    pub const GAP_FACTOR: u64 = 3;
    /// The shortest quiet time: reads through USB and a loaded scheduler pause for a few ms.
    pub const FLOOR_NS: u64 = 20_000_000;
    /// The longest: well below the gate's staleness timeout.
    pub const CEILING_NS: u64 = 1_000_000_000;

    /// The rule for a port at `baud` that has shown no pause yet.
    pub fn new(baud: u32) -> Self {
        Self {
            char_ns: 10_000_000_000 / u64::from(baud.max(1)),
            longest_gap_ns: 0,
        }
    }

    /// A pause of `gap_ns` between two reads of one epoch.
    pub fn saw_pause(&mut self, gap_ns: u64) {
        self.longest_gap_ns = self.longest_gap_ns.max(gap_ns);
    }

    /// The quiet time now, ns.
    pub fn quiet_ns(&self) -> u64 {
        (Self::MIN_CHARS * self.char_ns)
            .max(Self::GAP_FACTOR.saturating_mul(self.longest_gap_ns))
            .clamp(Self::FLOOR_NS, Self::CEILING_NS)
    }
}

/// The GPS receiver's decoding and judging state.
#[derive(Debug)]
pub struct Receiver {
    decoder: Decoder,
    assembler: EpochAssembler,
    verdicts: Verdicts,
    quiet: QuietRule,
    /// The last sentence's time of the epoch last emitted on silence, to measure how late a
    /// late sentence was.
    quiet_flushed_ns: Option<u64>,
}

/// The gate and what it last said: every epoch goes through [`Verdicts::judge`].
#[derive(Debug)]
struct Verdicts {
    gate: Gate,
    /// The gate's staleness timeout, ns.
    stale_timeout_ns: u64,
    /// When the fix turns (or is next republished) stale; `None` before the start.
    stale_at_ns: Option<u64>,
    last_fix: Option<Fix>,
    /// The last published sample, for the status line.
    last_wire: Option<GpsFix>,
}

impl Verdicts {
    /// The sample of epoch `fix`, judged by the gate; `decided_ns` is when (the epoch's last
    /// sentence, or the moment the line was found quiet).
    fn judge(&mut self, fix: Fix, decided_ns: u64) -> GpsFix {
        let verdict = self.gate.assess(&fix);
        let wire = gps_wire(Some(&fix), verdict, decided_ns);
        // The gate calls a fix stale once strictly more than the timeout has passed.
        self.stale_at_ns = Some(fix.mono_ns.saturating_add(self.stale_timeout_ns + 1));
        self.last_fix = Some(fix);
        self.last_wire = Some(wire);
        wire
    }

    /// Past the staleness deadline at `now_ns`: the last fix, said to be stale (again every
    /// second).
    fn stale(&mut self, now_ns: u64) -> Option<GpsFix> {
        if now_ns < self.stale_at_ns? {
            return None;
        }
        let verdict = self.gate.stale(now_ns);
        let wire = gps_wire(self.last_fix.as_ref(), verdict, now_ns);
        self.last_wire = Some(wire);
        self.stale_at_ns = Some(now_ns.saturating_add(STALE_REPEAT_NS));
        Some(wire)
    }
}

impl Receiver {
    /// A receiver judged by `config`'s gate.
    pub fn new(config: &GpsSection) -> Self {
        Self {
            decoder: Decoder::new(),
            assembler: EpochAssembler::new(),
            verdicts: Verdicts {
                gate: Gate::new(config.gate.clone()),
                stale_timeout_ns: (config.gate.stale_timeout_s * 1e9) as u64,
                stale_at_ns: None,
                last_fix: None,
                last_wire: None,
            },
            quiet: QuietRule::new(config.baud),
            quiet_flushed_ns: None,
        }
    }

    /// The daemon started at `mono_ns`: the first sample says that nothing was heard yet, so
    /// that a client sees "no data" rather than nothing.
    pub fn start(&mut self, mono_ns: u64) -> GpsFix {
        let v = &mut self.verdicts;
        v.stale_at_ns = Some(mono_ns.saturating_add(v.stale_timeout_ns + 1));
        let mut wire = GpsFix::default();
        wire.header.mono_ns = mono_ns;
        wire
    }

    /// Takes what happened on the receiver's port; every epoch it completes is judged and
    /// handed to `out`, with the arrival of its first sentence (CLOCK_MONOTONIC ns). A
    /// [`PortInput::Due`] steps [`Receiver::tick`].
    pub fn input(&mut self, input: &PortInput, out: &mut impl FnMut(GpsFix, u64)) {
        match input {
            PortInput::Read { mono_ns, bytes } => self.read(bytes, *mono_ns, out),
            // Whatever half-sentence was in flight belongs to a stream that no longer exists.
            PortInput::Broken { .. } => self.decoder.reset(),
            PortInput::Ended { .. } => {
                self.decoder.reset();
                let verdicts = &mut self.verdicts;
                self.assembler.flush(&mut |fix: Fix| {
                    out(verdicts.judge(fix, fix.mono_ns), fix.first_mono_ns)
                });
            }
            PortInput::Wrote { .. } => {}
            PortInput::Due { mono_ns } => self.tick(*mono_ns, out),
        }
    }

    /// Bytes read at `mono_ns` ([`PortInput::Read`] without the copy: the receiver's own
    /// thread steps it on its read buffer). Allocates nothing.
    pub fn read(&mut self, bytes: &[u8], mono_ns: u64, out: &mut impl FnMut(GpsFix, u64)) {
        let Self {
            decoder,
            assembler,
            verdicts,
            quiet,
            quiet_flushed_ns,
        } = self;
        let pending_since = assembler.pending_since_ns();
        let late_before = assembler.late_sentences();
        let mut closed_before_this_read = false;
        decoder.push_sentences(bytes, |sentence| {
            assembler.push(sentence, mono_ns, &mut |fix: Fix| {
                closed_before_this_read |= fix.mono_ns < mono_ns;
                out(verdicts.judge(fix, fix.mono_ns), fix.first_mono_ns);
            })
        });
        // A pause inside one epoch: the read continued the epoch under way.
        if let Some(since) = pending_since {
            if !closed_before_this_read {
                quiet.saw_pause(mono_ns.saturating_sub(since));
            }
        }
        // The epoch went out on silence too early: wait longer from now on.
        if assembler.late_sentences() > late_before {
            if let Some(flushed) = *quiet_flushed_ns {
                quiet.saw_pause(mono_ns.saturating_sub(flushed));
            }
        }
    }

    /// Time passed to `now_ns`: past the staleness deadline, the last fix is republished as
    /// stale (and again every second). Each sample goes to `out` with the arrival of its
    /// epoch's first sentence (0 for a stale republication).
    pub fn tick(&mut self, now_ns: u64, out: &mut impl FnMut(GpsFix, u64)) {
        if let Some(due) = self.quiet_deadline_ns() {
            if now_ns >= due {
                self.quiet_flushed_ns = self.assembler.pending_since_ns();
                let (assembler, verdicts) = (&mut self.assembler, &mut self.verdicts);
                assembler.flush_quiet(&mut |fix: Fix| {
                    out(verdicts.judge(fix, now_ns), fix.first_mono_ns)
                });
            }
        }
        if let Some(wire) = self.verdicts.stale(now_ns) {
            out(wire, 0);
        }
    }

    /// When [`Receiver::tick`] next has something to do.
    pub fn next_deadline_ns(&self) -> Option<u64> {
        match (self.verdicts.stale_at_ns, self.quiet_deadline_ns()) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// When the epoch under way goes out on silence, if one is under way.
    fn quiet_deadline_ns(&self) -> Option<u64> {
        let since = self.assembler.pending_since_ns()?;
        Some(since.saturating_add(self.quiet.quiet_ns()))
    }

    /// The receiver's active route (RMB) as of the last epoch published.
    pub fn route(&self) -> Option<RouteStatus> {
        self.verdicts.last_fix.as_ref().and_then(|f| f.route)
    }

    /// The quiet rule as it stands (for logs and tests).
    pub fn quiet_rule(&self) -> QuietRule {
        self.quiet
    }

    /// The port's decoding counters, as `devices` shows them.
    pub fn counters(&self) -> DecodeCounters {
        let stats: CodecStats = self.decoder.stats();
        DecodeCounters {
            bytes: stats.bytes,
            sentences_good: stats.sentences_good,
            checksum_failures: stats.checksum_failures,
            // The bus has no separate counter for lines over the length limit: they are
            // malformed.
            malformed: stats.malformed + stats.overlong,
            ignored: stats.ignored,
        }
    }

    /// This part of the status line, e.g. `gps: 3D fix, 9 sats, usable; `.
    pub fn status(&self, line: &mut String) {
        use std::fmt::Write as _;
        let Some(gps) = &self.verdicts.last_wire else {
            line.push_str("gps: no data; ");
            return;
        };
        let _ = write!(line, "gps: {}", umbra_msg::fix_mode::name(gps.mode));
        if gps.mode >= umbra_msg::fix_mode::FIX_2D {
            line.push_str(" fix");
        }
        if gps.sats_used >= 0 {
            let _ = write!(line, ", {} sats", gps.sats_used);
        }
        if gps.usable == 1 {
            line.push_str(", usable");
        } else {
            let _ = write!(
                line,
                ", unusable ({})",
                umbra_msg::reason::name(gps.unusable_reason)
            );
        }
        line.push_str("; ");
    }
}
