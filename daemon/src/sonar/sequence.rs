//! Sequencing: turns the sensors' readings into cycles of the whole array, and says what went
//! wrong in each (a sensor missing, a sensor out of chain order, a cycle over its period).
//!
//! Pure: no I/O, no clock. Every input carries its `mono_ns`; deadlines are checked when the
//! caller says the time ([`Sequencer::poll`]) and [`Sequencer::next_deadline_ns`] tells it when
//! to. Three modes ([`SequencingMode`]):
//!
//! - **free-running**: each sensor on its own serial port, readings arrive independently. The
//!   caller's timer closes a cycle every `cycle_ms` ([`Sequencer::poll`]); a sensor that sent
//!   nothing since the previous cycle is missing.
//! - **commanded** (chained, commanded loop): the daemon sends the bridge a trigger and calls
//!   [`Sequencer::trigger`]; readings must come in chain order 0, 1, ... n-1. The cycle is
//!   emitted as soon as the last sensor reports; a new trigger or the deadline (`cycle_ms`
//!   after the trigger) closes an incomplete one, with the sensors that never came missing.
//! - **constant loop** (chained, the last TX wired back to the first RX): the chain runs by
//!   itself; a cycle starts at the bridge's cycle-start line (or the first reading carrying a
//!   new bridge cycle number) and ends with the last sensor. Only order and cycle time are
//!   checked; a chain that goes silent for `cycle_ms` yields an empty cycle, so that the
//!   obstacle model sees every sensor age.
//!
//! A sensor whose reading comes after a later sensor of the chain (or twice in one cycle) is
//! out of order: its reading is kept (it is a real measurement with its own time) and flagged.
//! A cycle whose last reading comes more than `cycle_ms` after its start, or that the deadline
//! closes, has overrun. Each [`Cycle`] holds every sensor's latest reading, fresh or not, with
//! its time: the obstacle model decides what is too old.

use serde::{Deserialize, Serialize};

use super::{Echo, Reading, SensorMask, MAX_SENSORS};

/// How the sensors are fired and read: `sequencing` in the configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SequencingMode {
    /// Each sensor free-runs on its own serial port (sensors near each other interfere).
    FreeRunning,
    /// Chained, commanded loop: the daemon triggers every cycle through the bridge.
    Commanded,
    /// Chained, constant loop: the chain fires itself; the bridge reports it.
    ConstantLoop,
}

impl SequencingMode {
    /// True for the chained modes, which read the sensors through a bridge.
    pub fn is_chained(self) -> bool {
        !matches!(self, SequencingMode::FreeRunning)
    }
}

/// The last thing one sensor said, and when.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// CLOCK_MONOTONIC of the reading, ns.
    pub mono_ns: u64,
    /// The reading.
    pub echo: Echo,
}

/// One sensor in a [`Cycle`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Slot {
    /// The sensor's latest reading, from this cycle or an earlier one; None if it never sent
    /// one.
    pub latest: Option<Sample>,
    /// True when the sensor reported in this cycle.
    pub fresh: bool,
}

/// One cycle of the sensor array.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cycle {
    /// Cycles emitted so far, this one included (from 1).
    pub number: u64,
    /// The bridge's cycle number, when a bridge reported one.
    pub bridge_cycle: Option<u32>,
    /// When the cycle started (trigger, cycle-start line, first reading or previous cycle
    /// end), CLOCK_MONOTONIC ns.
    pub start_ns: u64,
    /// When it was closed: the last sensor's reading, or the time it was closed otherwise.
    pub end_ns: u64,
    /// Sensors in the array (`slots[..sensor_count]` are used).
    pub sensor_count: u8,
    /// Each sensor, by id.
    pub slots: [Slot; MAX_SENSORS],
    /// Sensors that did not report in this cycle.
    pub missing: SensorMask,
    /// Sensors that reported out of chain order (after a later sensor, or twice).
    pub out_of_order: SensorMask,
    /// The cycle took longer than its period, or the deadline closed it.
    pub overrun: bool,
    /// Closed by the last sensor of the chain (chained modes), not by a deadline or trigger.
    pub complete: bool,
}

impl Cycle {
    /// The slots in use.
    pub fn slots(&self) -> &[Slot] {
        &self.slots[..usize::from(self.sensor_count).min(MAX_SENSORS)]
    }
}

/// Counters of a [`Sequencer`], monotonic since it was created.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SequenceStats {
    /// Cycles emitted.
    pub cycles: u64,
    /// Cycles closed by the last sensor of the chain.
    pub complete: u64,
    /// Sensor-cycles in which the sensor did not report.
    pub missing: u64,
    /// Readings out of chain order.
    pub out_of_order: u64,
    /// Cycles that overran their period.
    pub overruns: u64,
    /// Commanded mode: cycles the bridge started without a trigger.
    pub unsolicited: u64,
    /// Readings of sensors outside the array, or a trigger in a mode that has none.
    pub ignored: u64,
}

#[derive(Debug, Clone, Copy)]
struct Open {
    start_ns: u64,
    bridge_cycle: Option<u32>,
    /// The sensor expected next on the chain.
    next: u8,
    fresh: SensorMask,
    out_of_order: SensorMask,
}

impl Open {
    fn new(start_ns: u64, bridge_cycle: Option<u32>) -> Self {
        Self {
            start_ns,
            bridge_cycle,
            next: 0,
            fresh: SensorMask::EMPTY,
            out_of_order: SensorMask::EMPTY,
        }
    }
}

/// The sequencing state machine (one per sensor array).
#[derive(Debug, Clone)]
pub struct Sequencer {
    mode: SequencingMode,
    sensor_count: u8,
    cycle_ns: u64,
    latest: [Option<Sample>; MAX_SENSORS],
    open: Option<Open>,
    number: u64,
    /// Free-running: when the next cycle closes. Constant loop: when silence yields an
    /// empty cycle.
    next_tick_ns: Option<u64>,
    stats: SequenceStats,
}

impl Sequencer {
    /// A sequencer for `sensor_count` sensors (ids `0..sensor_count`, clamped to 1..=8) whose
    /// cycle should last at most `cycle_ms`.
    pub fn new(mode: SequencingMode, sensor_count: usize, cycle_ms: u32) -> Self {
        Self {
            mode,
            sensor_count: sensor_count.clamp(1, MAX_SENSORS) as u8,
            cycle_ns: u64::from(cycle_ms.max(1)) * 1_000_000,
            latest: [None; MAX_SENSORS],
            open: None,
            number: 0,
            next_tick_ns: None,
            stats: SequenceStats::default(),
        }
    }

    /// The mode.
    pub fn mode(&self) -> SequencingMode {
        self.mode
    }

    /// The counters so far.
    pub fn stats(&self) -> SequenceStats {
        self.stats
    }

    /// Commanded mode: the daemon sent the bridge a trigger at `now_ns`. An incomplete cycle
    /// still open is closed (its missing sensors reported) and a new one starts. Ignored (and
    /// counted) in the other modes.
    pub fn trigger(&mut self, now_ns: u64, mut out: impl FnMut(&Cycle)) {
        if self.mode != SequencingMode::Commanded {
            self.stats.ignored += 1;
            return;
        }
        self.close(now_ns, false, false, &mut out);
        self.open = Some(Open::new(now_ns, None));
    }

    /// The bridge started chain cycle `cycle` (its `$SBC` line) at `mono_ns`.
    pub fn cycle_start(&mut self, cycle: u32, mono_ns: u64, mut out: impl FnMut(&Cycle)) {
        match self.mode {
            SequencingMode::FreeRunning => self.stats.ignored += 1,
            SequencingMode::Commanded => match &mut self.open {
                // The bridge's answer to our trigger: the cycle gets its number.
                Some(open) if open.bridge_cycle.is_none() && open.fresh.is_empty() => {
                    open.bridge_cycle = Some(cycle);
                }
                Some(open) if open.bridge_cycle == Some(cycle) => {}
                _ => {
                    self.stats.unsolicited += 1;
                    self.close(mono_ns, false, false, &mut out);
                    self.open = Some(Open::new(mono_ns, Some(cycle)));
                }
            },
            SequencingMode::ConstantLoop => {
                self.close(mono_ns, false, false, &mut out);
                self.open = Some(Open::new(mono_ns, Some(cycle)));
                self.next_tick_ns = Some(mono_ns.saturating_add(self.cycle_ns));
            }
        }
    }

    /// A sensor's reading. Emits the cycle when it was the chain's last sensor.
    pub fn reading(&mut self, r: &Reading, mut out: impl FnMut(&Cycle)) {
        let s = r.sensor;
        if s >= self.sensor_count {
            self.stats.ignored += 1;
            return;
        }
        self.latest[usize::from(s)] = Some(Sample {
            mono_ns: r.mono_ns,
            echo: r.echo,
        });
        if self.mode == SequencingMode::FreeRunning {
            self.open
                .get_or_insert_with(|| Open::new(r.mono_ns, None))
                .fresh
                .insert(s);
            return;
        }
        // A reading of another bridge cycle than the open one: that cycle is over.
        if let (Some(open), Some(c)) = (&self.open, r.cycle) {
            if open.bridge_cycle.is_some_and(|b| b != c) {
                self.close(r.mono_ns, false, false, &mut out);
            }
        }
        let open = match &mut self.open {
            Some(open) => open,
            None => {
                if self.mode == SequencingMode::Commanded {
                    self.stats.unsolicited += 1;
                }
                self.open.insert(Open::new(r.mono_ns, r.cycle))
            }
        };
        if open.bridge_cycle.is_none() {
            open.bridge_cycle = r.cycle;
        }
        if s < open.next {
            open.out_of_order.insert(s);
            self.stats.out_of_order += 1;
        } else {
            open.next = s + 1;
        }
        open.fresh.insert(s);
        if s + 1 == self.sensor_count {
            self.close(r.mono_ns, true, false, &mut out);
            if self.mode == SequencingMode::ConstantLoop {
                self.next_tick_ns = Some(r.mono_ns.saturating_add(self.cycle_ns));
            }
        }
    }

    /// The time is `now_ns`: closes what is due. Free-running: the cycle, every `cycle_ms`.
    /// Chained: a cycle open for longer than `cycle_ms` (overrun, missing its tail); in
    /// constant loop, `cycle_ms` of silence yields an empty, overrun cycle.
    pub fn poll(&mut self, now_ns: u64, mut out: impl FnMut(&Cycle)) {
        match self.mode {
            SequencingMode::FreeRunning => {
                let Some(due) = self.next_tick_ns else {
                    self.next_tick_ns = Some(now_ns.saturating_add(self.cycle_ns));
                    self.open.get_or_insert_with(|| Open::new(now_ns, None));
                    return;
                };
                if now_ns < due {
                    return;
                }
                // A tick later than a whole period: the caller stalled.
                let late = now_ns - due >= self.cycle_ns;
                self.open.get_or_insert_with(|| Open::new(due, None));
                self.close(now_ns, false, late, &mut out);
                self.open = Some(Open::new(now_ns, None));
                let next = due.saturating_add(self.cycle_ns);
                self.next_tick_ns = Some(if next <= now_ns {
                    now_ns.saturating_add(self.cycle_ns)
                } else {
                    next
                });
            }
            SequencingMode::Commanded | SequencingMode::ConstantLoop => {
                if let Some(open) = &self.open {
                    if now_ns >= open.start_ns.saturating_add(self.cycle_ns) {
                        self.close(now_ns, false, true, &mut out);
                        if self.mode == SequencingMode::ConstantLoop {
                            self.next_tick_ns = Some(now_ns.saturating_add(self.cycle_ns));
                        }
                    }
                    return;
                }
                if self.mode != SequencingMode::ConstantLoop {
                    return;
                }
                match self.next_tick_ns {
                    None => self.next_tick_ns = Some(now_ns.saturating_add(self.cycle_ns)),
                    Some(due) if now_ns >= due => {
                        self.open = Some(Open::new(due.saturating_sub(self.cycle_ns), None));
                        self.close(now_ns, false, true, &mut out);
                        self.next_tick_ns = Some(now_ns.saturating_add(self.cycle_ns));
                    }
                    Some(_) => {}
                }
            }
        }
    }

    /// When [`Sequencer::poll`] has something to do next, if anything.
    pub fn next_deadline_ns(&self) -> Option<u64> {
        match (self.mode, &self.open) {
            (SequencingMode::FreeRunning, _) => self.next_tick_ns,
            (_, Some(open)) => Some(open.start_ns.saturating_add(self.cycle_ns)),
            (SequencingMode::ConstantLoop, None) => self.next_tick_ns,
            (SequencingMode::Commanded, None) => None,
        }
    }

    /// Forgets every sensor's latest reading and the open cycle (the port was reopened). The
    /// counters keep running.
    pub fn reset(&mut self) {
        self.latest = [None; MAX_SENSORS];
        self.open = None;
        self.next_tick_ns = None;
    }

    fn close(&mut self, end_ns: u64, complete: bool, overrun: bool, out: &mut impl FnMut(&Cycle)) {
        let Some(open) = self.open.take() else {
            return;
        };
        let count = usize::from(self.sensor_count);
        let mut slots = [Slot::default(); MAX_SENSORS];
        for (s, slot) in slots.iter_mut().enumerate().take(count) {
            *slot = Slot {
                latest: self.latest[s],
                fresh: open.fresh.contains(s as u8),
            };
        }
        let missing = SensorMask(SensorMask::first(count).0 & !open.fresh.0);
        let overrun = overrun || end_ns.saturating_sub(open.start_ns) > self.cycle_ns;
        self.number += 1;
        let st = &mut self.stats;
        st.cycles += 1;
        st.complete += u64::from(complete);
        st.missing += u64::from(missing.len());
        st.overruns += u64::from(overrun);
        out(&Cycle {
            number: self.number,
            bridge_cycle: open.bridge_cycle,
            start_ns: open.start_ns,
            end_ns,
            sensor_count: self.sensor_count,
            slots,
            missing,
            out_of_order: open.out_of_order,
            overrun,
            complete,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn reading(sensor: u8, ms: u64, cycle: Option<u32>) -> Reading {
        Reading {
            sensor,
            mono_ns: ms * MS,
            cycle,
            echo: Echo::Range {
                value: 40 + u32::from(sensor),
                range_m: 1.0,
                pulse_us: None,
            },
        }
    }

    fn run(seq: &mut Sequencer, steps: &[Step]) -> Vec<Cycle> {
        let mut out = Vec::new();
        for step in steps {
            let mut push = |c: &Cycle| out.push(*c);
            match *step {
                Step::Trigger(ms) => seq.trigger(ms * MS, &mut push),
                Step::Start(c, ms) => seq.cycle_start(c, ms * MS, &mut push),
                Step::Read(s, ms, c) => seq.reading(&reading(s, ms, c), &mut push),
                Step::Poll(ms) => seq.poll(ms * MS, &mut push),
            }
        }
        out
    }

    #[derive(Clone, Copy)]
    enum Step {
        Trigger(u64),
        Start(u32, u64),
        Read(u8, u64, Option<u32>),
        Poll(u64),
    }
    use Step::*;

    #[test]
    fn commanded_cycle_is_emitted_at_the_last_sensor() {
        let mut seq = Sequencer::new(SequencingMode::Commanded, 4, 250);
        let out = run(
            &mut seq,
            &[
                Trigger(1000),
                Start(7, 1001),
                Read(0, 1050, Some(7)),
                Read(1, 1099, Some(7)),
                Read(2, 1148, Some(7)),
            ],
        );
        assert!(out.is_empty());
        assert_eq!(seq.next_deadline_ns(), Some(1250 * MS));
        let out = run(&mut seq, &[Read(3, 1197, Some(7))]);
        assert_eq!(out.len(), 1);
        let c = out[0];
        assert_eq!(
            (c.number, c.bridge_cycle, c.start_ns, c.end_ns),
            (1, Some(7), 1000 * MS, 1197 * MS)
        );
        assert!(c.complete && !c.overrun);
        assert!(c.missing.is_empty() && c.out_of_order.is_empty());
        assert!(c.slots().iter().all(|s| s.fresh && s.latest.is_some()));
        assert_eq!(c.slots[3].latest.map(|s| s.mono_ns), Some(1197 * MS));
        assert_eq!(seq.next_deadline_ns(), None);
    }

    #[test]
    fn commanded_missing_sensor_is_reported_by_the_next_trigger_or_the_deadline() {
        let mut seq = Sequencer::new(SequencingMode::Commanded, 4, 250);
        // Sensor 2's line was lost; the last sensor still closes the cycle.
        let out = run(
            &mut seq,
            &[
                Trigger(0),
                Read(0, 49, Some(1)),
                Read(1, 98, Some(1)),
                Read(3, 196, Some(1)),
            ],
        );
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].missing, SensorMask(0b0100));
        assert!(!out[0].slots[2].fresh && out[0].slots[2].latest.is_none());
        assert!(out[0].complete);
        // The tail never comes: the next trigger closes the cycle with 2 and 3 missing.
        let out = run(
            &mut seq,
            &[
                Trigger(300),
                Read(0, 349, Some(2)),
                Read(1, 398, Some(2)),
                Trigger(500),
            ],
        );
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].missing, SensorMask(0b1100));
        assert!(!out[0].complete && !out[0].overrun);
        // Sensor 3's latest is still the one of the first cycle, with its time.
        assert_eq!(out[0].slots[3].latest.map(|s| s.mono_ns), Some(196 * MS));
        // Nothing at all: the deadline closes the cycle as overrun, everything missing.
        assert!(run(&mut seq, &[Poll(749)]).is_empty());
        let out = run(&mut seq, &[Poll(750)]);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].missing, SensorMask(0b1111));
        assert!(out[0].overrun);
        let st = seq.stats();
        assert_eq!(
            (st.cycles, st.complete, st.missing, st.overruns),
            (3, 1, 7, 1)
        );
    }

    #[test]
    fn out_of_order_sensor_is_flagged_and_kept() {
        let mut seq = Sequencer::new(SequencingMode::Commanded, 4, 250);
        let out = run(
            &mut seq,
            &[
                Trigger(0),
                Read(0, 49, Some(1)),
                Read(2, 98, Some(1)),
                Read(1, 147, Some(1)),
                Read(3, 196, Some(1)),
            ],
        );
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].out_of_order, SensorMask(0b0010));
        assert!(out[0].missing.is_empty());
        assert_eq!(out[0].slots[1].latest.map(|s| s.mono_ns), Some(147 * MS));
        // A duplicate is out of order too.
        let out = run(
            &mut seq,
            &[
                Trigger(300),
                Read(0, 349, Some(2)),
                Read(0, 350, Some(2)),
                Read(1, 398, Some(2)),
                Read(2, 447, Some(2)),
                Read(3, 496, Some(2)),
            ],
        );
        assert_eq!(out[0].out_of_order, SensorMask(0b0001));
        assert_eq!(seq.stats().out_of_order, 2);
    }

    #[test]
    fn overrun_is_flagged_on_a_slow_complete_cycle() {
        let mut seq = Sequencer::new(SequencingMode::Commanded, 2, 100);
        let out = run(
            &mut seq,
            &[Trigger(0), Read(0, 60, Some(1)), Read(1, 120, Some(1))],
        );
        // Nobody polled at the deadline: the last reading closes the cycle, 20 ms late.
        assert_eq!(out.len(), 1);
        assert!(out[0].overrun && out[0].complete);
        let out = run(
            &mut seq,
            &[Trigger(200), Read(0, 250, Some(2)), Read(1, 300, Some(2))],
        );
        assert!(!out[0].overrun);
    }

    #[test]
    fn commanded_readings_without_trigger_are_unsolicited() {
        let mut seq = Sequencer::new(SequencingMode::Commanded, 2, 250);
        let out = run(
            &mut seq,
            &[Start(5, 0), Read(0, 49, Some(5)), Read(1, 98, Some(5))],
        );
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].bridge_cycle, Some(5));
        assert_eq!(seq.stats().unsolicited, 1);
    }

    #[test]
    fn constant_loop_follows_the_bridge_cycles() {
        let mut seq = Sequencer::new(SequencingMode::ConstantLoop, 3, 200);
        let out = run(
            &mut seq,
            &[
                Start(10, 0),
                Read(0, 49, Some(10)),
                Read(1, 98, Some(10)),
                Read(2, 147, Some(10)),
                Start(11, 150),
                Read(0, 199, Some(11)),
                // The rest of cycle 11 and the start line of 12 are lost.
                Read(0, 349, Some(12)),
                Read(1, 398, Some(12)),
                Read(2, 447, Some(12)),
            ],
        );
        assert_eq!(out.len(), 3);
        assert_eq!(out[0].bridge_cycle, Some(10));
        assert!(out[0].complete && out[0].missing.is_empty());
        assert_eq!(out[1].bridge_cycle, Some(11));
        assert_eq!(out[1].missing, SensorMask(0b110));
        assert!(!out[1].complete);
        assert_eq!(out[2].bridge_cycle, Some(12));
        assert_eq!(out[2].start_ns, 349 * MS);
        assert!(out[2].complete);
        // Then the chain goes silent: empty cycles every period so the sensors age.
        assert_eq!(seq.next_deadline_ns(), Some(647 * MS));
        let out = run(&mut seq, &[Poll(600), Poll(647), Poll(700), Poll(847)]);
        assert_eq!(out.len(), 2);
        assert!(out
            .iter()
            .all(|c| c.missing == SensorMask(0b111) && c.overrun));
        assert_eq!(out[0].slots[2].latest.map(|s| s.mono_ns), Some(447 * MS));
    }

    #[test]
    fn constant_loop_cycle_longer_than_its_period_overruns() {
        let mut seq = Sequencer::new(SequencingMode::ConstantLoop, 2, 100);
        let out = run(&mut seq, &[Start(1, 0), Read(0, 49, Some(1)), Poll(100)]);
        assert_eq!(out.len(), 1);
        assert!(out[0].overrun);
        assert_eq!(out[0].missing, SensorMask(0b10));
    }

    #[test]
    fn free_running_closes_on_the_callers_timer() {
        let mut seq = Sequencer::new(SequencingMode::FreeRunning, 3, 100);
        let out = run(
            &mut seq,
            &[
                Poll(0),
                Read(0, 10, None),
                Read(1, 20, None),
                Read(0, 59, None),
                Poll(99),
            ],
        );
        assert!(out.is_empty());
        assert_eq!(seq.next_deadline_ns(), Some(100 * MS));
        let out = run(&mut seq, &[Poll(100)]);
        assert_eq!(out.len(), 1);
        let c = out[0];
        assert_eq!((c.start_ns, c.end_ns), (0, 100 * MS));
        assert_eq!(c.missing, SensorMask(0b100));
        assert_eq!(c.slots[0].latest.map(|s| s.mono_ns), Some(59 * MS));
        assert!(!c.overrun && !c.complete);
        // Sensor 0 keeps its old reading in the next cycle, not fresh.
        let out = run(
            &mut seq,
            &[Read(1, 120, None), Read(2, 130, None), Poll(200)],
        );
        assert_eq!(out[0].missing, SensorMask(0b001));
        assert!(!out[0].slots[0].fresh && out[0].slots[0].latest.is_some());
        // A tick a whole period late is an overrun; the timer catches up.
        let out = run(&mut seq, &[Poll(450)]);
        assert!(out[0].overrun);
        assert_eq!(seq.next_deadline_ns(), Some(550 * MS));
    }

    #[test]
    fn readings_outside_the_array_are_ignored() {
        let mut seq = Sequencer::new(SequencingMode::Commanded, 2, 250);
        let out = run(&mut seq, &[Trigger(0), Read(5, 10, Some(1))]);
        assert!(out.is_empty());
        assert_eq!(seq.stats().ignored, 1);
        let mut fr = Sequencer::new(SequencingMode::FreeRunning, 2, 250);
        fr.trigger(0, |_| {});
        assert_eq!(fr.stats().ignored, 1);
    }
}
