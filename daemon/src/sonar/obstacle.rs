//! Obstacle model: turns cycles of the sensor array into ranges with a validity code, the left
//! / centre / right sectors, the nearest obstacle and the caution / stop flags
//! ([`ObstacleFrame`]).
//!
//! Pure: no I/O, no clock; a frame's time is its cycle's end. Fixed size throughout (at most
//! [`MAX_SENSORS`] sensors, three sectors), so a frame maps field by field onto the bus payload.
//!
//! Rules, in the order they apply to each sensor:
//!
//! - **validity**: `missing` when the sensor never reported; `stale` when its latest reading
//!   is older than `stale_ms`; `error` when the bridge saw no pulse from it; otherwise the
//!   filtered range is `too_close` at or under the model's minimum range (an LV reads 6 in for
//!   anything closer, so 6 in means "6 in or closer"), `clear` at or beyond its maximum range
//!   (nothing seen), else `ok`.
//! - **median filter**: the range is the median of the sensor's last `median_len` readings
//!   (each reading once, however many cycles it stays the latest), so one spike does not
//!   reach the sectors; with fewer readings, or an even count, the nearer middle value is
//!   taken. The window empties when the sensor goes stale or misses a pulse.
//! - **sectors** follow the mounts' yaws: a sensor whose |yaw| is at most
//!   `centre_half_width_deg` belongs to the centre, one yawed further left (positive yaw: the
//!   body frame is x forward, y left) to the left, further right to the right. A sector's
//!   nearest range comes from its `ok` and `too_close` sensors; a sector with sensors but none
//!   `ok`, `too_close` or `clear` is blind.
//! - **nearest** is the smallest such range overall (ties: the lower sensor id); its point is
//!   the mount position plus the range along the mount's yaw, its bearing is that point's
//!   direction from the body origin, degrees, left positive.
//! - **caution / stop**: a sector whose nearest range is under `caution_m` (`stop_m`) is at
//!   caution (stop); ranges are measured from the sensor face, not the body origin.
//! - **stuck sensor**: a sensor whose reading keeps exactly the same value (in its model's
//!   unit) for `stuck_cycles` cycles in which another sensor's reading changed is flagged
//!   stuck. Cycles in which nothing changes (robot parked) do not count, nor do `clear`
//!   readings: open space legitimately reads the maximum forever, so a sensor stuck at its
//!   maximum is indistinguishable from one facing nothing and is not detected. The flag warns
//!   and does not drop the range (a flat wall at a fixed offset legitimately holds one value).

use serde::{Deserialize, Serialize};

use super::sequence::Cycle;
use super::{Echo, SensorMask, SensorSpec, MAX_SENSORS};
use crate::body::Mount;
use crate::config::invalid::Invalid;

/// Longest median filter.
pub const MAX_MEDIAN_LEN: u8 = 9;

/// The point `range_m` along a sensor's axis, body frame (x, y), m. Sonars are mounted level
/// (their `mount` table has no height, roll or pitch), so the axis is the mount's yaw.
fn point_on_axis(mount: &Mount, range_m: f64) -> (f64, f64) {
    let yaw = mount.yaw_deg.to_radians();
    (
        mount.x_m + range_m * yaw.cos(),
        mount.y_m + range_m * yaw.sin(),
    )
}

/// Thresholds and filters of the obstacle model: `[sonar.obstacle]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObstacleConfig {
    /// Under this range a sector is at stop, m.
    pub stop_m: f64,
    /// Under this range a sector is at caution, m; more than `stop_m`.
    pub caution_m: f64,
    /// A sensor whose latest reading is older than this is stale, ms. Default 600: three
    /// cycles of a four-sensor LV chain (196 ms each), so one lost cycle is not a fault.
    pub stale_ms: u32,
    /// Readings in the median filter, odd, 1 (off) to 9. Default 3: removes a single spike at
    /// the cost of one reading of latency (~200 ms on a four-sensor chain).
    pub median_len: u8,
    /// Sensors with |yaw| up to this belong to the centre sector, degrees.
    pub centre_half_width_deg: f64,
    /// Cycles with an unchanged reading (while another sensor's changed) that flag a sensor
    /// stuck; 0 turns the check off. Default 50, 10 s on a four-sensor chain: real echoes
    /// wobble by an inch or more as the robot moves, so a value frozen to the unit that long
    /// while the others change is a fault; the flag only warns, so a rare false alarm (a flat
    /// wall followed at a fixed offset) costs nothing but a log line.
    pub stuck_cycles: u32,
}

impl Default for ObstacleConfig {
    fn default() -> Self {
        Self {
            stop_m: 0.35,
            caution_m: 1.0,
            stale_ms: 600,
            median_len: 3,
            centre_half_width_deg: 20.0,
            stuck_cycles: 50,
        }
    }
}

impl ObstacleConfig {
    /// Checks every value's range. The error names the key within `[sonar.obstacle]`.
    pub fn validate(&self) -> Result<(), Invalid> {
        if !(self.stop_m.is_finite() && self.stop_m > 0.0) {
            return Err(Invalid::new(
                &["stop_m"],
                format!("must be a finite number > 0, got {}", self.stop_m),
            ));
        }
        if !(self.caution_m.is_finite() && self.caution_m > self.stop_m && self.caution_m <= 100.0)
        {
            return Err(Invalid::new(
                &["caution_m"],
                format!(
                    "must be more than stop_m ({}) and at most 100 m, got {}",
                    self.stop_m, self.caution_m
                ),
            ));
        }
        if !(1..=60_000).contains(&self.stale_ms) {
            return Err(Invalid::new(
                &["stale_ms"],
                format!("must be 1 to 60000 ms, got {}", self.stale_ms),
            ));
        }
        if self.median_len == 0 || self.median_len > MAX_MEDIAN_LEN || self.median_len & 1 == 0 {
            return Err(Invalid::new(
                &["median_len"],
                format!(
                    "must be odd, 1 (off) to {MAX_MEDIAN_LEN}, got {}",
                    self.median_len
                ),
            ));
        }
        if !(self.centre_half_width_deg.is_finite()
            && (0.0..90.0).contains(&self.centre_half_width_deg))
        {
            return Err(Invalid::new(
                &["centre_half_width_deg"],
                format!(
                    "must be at least 0 and under 90 degrees, got {}",
                    self.centre_half_width_deg
                ),
            ));
        }
        if self.stuck_cycles == 1 || self.stuck_cycles > 1_000_000 {
            return Err(Invalid::new(
                &["stuck_cycles"],
                format!(
                    "must be 0 (off) or 2 to 1000000 cycles, got {}",
                    self.stuck_cycles
                ),
            ));
        }
        Ok(())
    }
}

/// A sensor's validity code. The numbers are stable (they go on the bus); 0 is `Missing`, so a
/// zeroed slot reads as "no sensor data".
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Validity {
    /// The sensor never reported.
    #[default]
    Missing = 0,
    /// A range within the model's limits.
    Ok = 1,
    /// At or under the model's minimum range: something is that close or closer.
    TooClose = 2,
    /// At or beyond the model's maximum range: nothing seen.
    Clear = 3,
    /// The latest reading is older than `stale_ms`.
    Stale = 4,
    /// The bridge saw no pulse from the sensor.
    Error = 5,
}

impl Validity {
    /// The code on the bus.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// True for a reading that says where the nearest echo is (`ok`, `too_close`).
    pub const fn is_obstacle(self) -> bool {
        matches!(self, Validity::Ok | Validity::TooClose)
    }

    /// True for a reading the sectors can use (`ok`, `too_close`, `clear`).
    pub const fn is_usable(self) -> bool {
        matches!(self, Validity::Ok | Validity::TooClose | Validity::Clear)
    }
}

/// One sensor in a frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorState {
    /// The sensor's id.
    pub id: u8,
    /// What its range means.
    pub validity: Validity,
    /// The filtered range, m: set for `ok`, `too_close` and `clear`.
    pub range_m: Option<f64>,
    /// The latest reading unfiltered, in the model's unit (what the stuck check compares).
    pub value: Option<u32>,
    /// Age of the latest reading at the frame's time, ns.
    pub age_ns: Option<u64>,
    /// Reported in this cycle.
    pub fresh: bool,
    /// Flagged by the stuck-sensor check.
    pub stuck: bool,
}

/// A sector of the view.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Sector {
    /// Yawed left of the centre sector.
    Left = 0,
    /// Facing forward.
    Centre = 1,
    /// Yawed right of the centre sector.
    Right = 2,
}

impl Sector {
    /// The three sectors, in frame order (their codes are their indices).
    pub const ALL: [Sector; 3] = [Sector::Left, Sector::Centre, Sector::Right];

    /// The sector of a sensor yawed `yaw_deg` (see the module's rules).
    pub fn of_yaw(yaw_deg: f64, centre_half_width_deg: f64) -> Sector {
        if yaw_deg > centre_half_width_deg {
            Sector::Left
        } else if yaw_deg < -centre_half_width_deg {
            Sector::Right
        } else {
            Sector::Centre
        }
    }
}

/// How close a sector's nearest obstacle is. Codes stable (bus).
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub enum Level {
    /// Nothing under `caution_m` (or no usable sensor: see `blind`).
    #[default]
    Clear = 0,
    /// Something under `caution_m`.
    Caution = 1,
    /// Something under `stop_m`.
    Stop = 2,
}

/// One sector in a frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SectorState {
    /// Sensors in the sector.
    pub sensors: SensorMask,
    /// Of those, the ones with a usable reading (`ok`, `too_close`, `clear`).
    pub usable: SensorMask,
    /// Nearest range in the sector, m.
    pub nearest_m: Option<f64>,
    /// The sensor that gave it.
    pub nearest_sensor: Option<u8>,
    /// Caution / stop.
    pub level: Level,
}

impl SectorState {
    /// The sector has sensors but none usable: nothing is known about it.
    pub fn blind(&self) -> bool {
        !self.sensors.is_empty() && self.usable.is_empty()
    }
}

/// The nearest obstacle of a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nearest {
    /// The sensor that saw it.
    pub sensor: u8,
    /// Its sector.
    pub sector: Sector,
    /// Range from the sensor face, m.
    pub range_m: f64,
    /// The point on the sensor's axis at that range, body frame, m.
    pub x_m: f64,
    /// The point's leftward coordinate, m.
    pub y_m: f64,
    /// Direction of the point from the body origin, degrees, left positive.
    pub bearing_deg: f64,
    /// Distance of the point from the body origin, m.
    pub distance_m: f64,
    /// The sensor's beam width: the echo came from somewhere within ± half of it, degrees.
    pub beam_width_deg: f64,
}

/// Bits of [`ObstacleFrame::flags`]: the bus's `umbra_msg::obstacle_flags`, one definition.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct ObstacleFlags(pub u16);

impl ObstacleFlags {
    /// Some sector is at caution (or stop).
    pub const CAUTION: u16 = umbra_msg::obstacle_flags::CAUTION;
    /// Some sector is at stop.
    pub const STOP: u16 = umbra_msg::obstacle_flags::STOP;
    /// Some sensor is `missing`, `stale` or `error`.
    pub const DEGRADED: u16 = umbra_msg::obstacle_flags::DEGRADED;
    /// Some sector that has sensors has no usable one.
    pub const BLIND: u16 = umbra_msg::obstacle_flags::BLIND;
    /// Some sensor is flagged stuck.
    pub const STUCK: u16 = umbra_msg::obstacle_flags::STUCK;
    /// Some sensor did not report in this cycle.
    pub const MISSING: u16 = umbra_msg::obstacle_flags::MISSING;
    /// Some sensor reported out of chain order in this cycle.
    pub const OUT_OF_ORDER: u16 = umbra_msg::obstacle_flags::OUT_OF_ORDER;
    /// The cycle overran its period.
    pub const OVERRUN: u16 = umbra_msg::obstacle_flags::OVERRUN;

    /// True when every bit of `bits` is set.
    pub const fn contains(self, bits: u16) -> bool {
        self.0 & bits == bits
    }

    fn set(&mut self, bits: u16, on: bool) {
        if on {
            self.0 |= bits;
        }
    }
}

/// The obstacle picture after one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleFrame {
    /// The cycle's number (frames so far, from 1).
    pub cycle: u64,
    /// The cycle's end, CLOCK_MONOTONIC ns: the frame's time of validity.
    pub mono_ns: u64,
    /// Sensors in the array (`sensors[..sensor_count]` are used).
    pub sensor_count: u8,
    /// Each sensor, by id.
    pub sensors: [SensorState; MAX_SENSORS],
    /// Left, centre, right (index = [`Sector`] code).
    pub sectors: [SectorState; 3],
    /// The nearest obstacle, if any sensor sees one.
    pub nearest: Option<Nearest>,
    /// [`ObstacleFlags`] bits.
    pub flags: ObstacleFlags,
    /// Sensors missing from this cycle (from the sequencer).
    pub missing: SensorMask,
    /// Sensors out of chain order in this cycle.
    pub out_of_order: SensorMask,
}

impl ObstacleFrame {
    /// The sensors in use.
    pub fn sensors(&self) -> &[SensorState] {
        &self.sensors[..usize::from(self.sensor_count).min(MAX_SENSORS)]
    }

    /// One sector.
    pub fn sector(&self, sector: Sector) -> &SectorState {
        &self.sectors[sector as usize]
    }
}

/// Per-sensor state kept between cycles.
#[derive(Debug, Clone, Copy, Default)]
struct Track {
    /// Ring of the last readings (range m, value in model units).
    window: [(f64, u32); MAX_MEDIAN_LEN as usize],
    len: u8,
    pos: u8,
    /// Time of the latest reading put into the window.
    pushed_ns: Option<u64>,
    /// The previous fresh value, for the stuck check.
    prev_value: Option<u32>,
    /// Cycles the value stayed the same while another sensor's changed.
    same_cycles: u32,
}

impl Track {
    fn clear_window(&mut self) {
        self.len = 0;
        self.pos = 0;
        self.pushed_ns = None;
    }

    fn push(&mut self, cap: u8, sample: (f64, u32)) {
        let cap = cap.clamp(1, MAX_MEDIAN_LEN);
        self.window[usize::from(self.pos)] = sample;
        self.pos = (self.pos + 1) % cap;
        self.len = (self.len + 1).min(cap);
    }

    /// The median of the window; the nearer middle value for an even count.
    fn median(&self) -> Option<(f64, u32)> {
        let n = usize::from(self.len);
        if n == 0 {
            return None;
        }
        let mut sorted = self.window;
        let part = &mut sorted[..n];
        part.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        Some(part[(n - 1) / 2])
    }
}

/// The obstacle model of one sensor array.
#[derive(Debug, Clone)]
pub struct ObstacleModel {
    config: ObstacleConfig,
    specs: [Option<SensorSpec>; MAX_SENSORS],
    sector_of: [Sector; MAX_SENSORS],
    tracks: [Track; MAX_SENSORS],
    sensor_count: u8,
}

impl ObstacleModel {
    /// A model of `sensors` (by id; ids past 7 are ignored) with `config`'s thresholds.
    pub fn new(sensors: &[SensorSpec], config: &ObstacleConfig) -> Self {
        let mut specs = [None; MAX_SENSORS];
        let mut sector_of = [Sector::Centre; MAX_SENSORS];
        let mut count = 0;
        for s in sensors {
            let i = usize::from(s.id);
            if i < MAX_SENSORS {
                specs[i] = Some(*s);
                sector_of[i] = Sector::of_yaw(s.mount.yaw_deg, config.centre_half_width_deg);
                count = count.max(i + 1);
            }
        }
        Self {
            config: config.clone(),
            specs,
            sector_of,
            tracks: [Track::default(); MAX_SENSORS],
            sensor_count: count as u8,
        }
    }

    /// The sector sensor `id` belongs to.
    pub fn sector_of(&self, id: u8) -> Option<Sector> {
        let i = usize::from(id);
        self.specs.get(i)?.as_ref()?;
        Some(self.sector_of[i])
    }

    /// Folds one cycle in and returns the picture at its end.
    pub fn update(&mut self, cycle: &Cycle) -> ObstacleFrame {
        let now = cycle.end_ns;
        let stale_ns = u64::from(self.config.stale_ms) * 1_000_000;
        let count = usize::from(self.sensor_count.max(cycle.sensor_count)).min(MAX_SENSORS);
        let mut sensors = [SensorState::default(); MAX_SENSORS];
        // Fresh values of this cycle and whether each changed, for the stuck check.
        let mut fresh_value: [Option<u32>; MAX_SENSORS] = [None; MAX_SENSORS];
        let mut changed = [false; MAX_SENSORS];

        for i in 0..count {
            let state = &mut sensors[i];
            state.id = i as u8;
            let track = &mut self.tracks[i];
            let (Some(spec), Some(slot)) = (self.specs[i], cycle.slots.get(i)) else {
                // A sensor the model does not know (not configured): never usable.
                continue;
            };
            state.fresh = slot.fresh;
            let Some(latest) = slot.latest else {
                track.clear_window();
                track.same_cycles = 0;
                continue;
            };
            let age = now.saturating_sub(latest.mono_ns);
            state.age_ns = Some(age);
            state.value = latest.echo.value();
            if age > stale_ns {
                state.validity = Validity::Stale;
                track.clear_window();
                track.same_cycles = 0;
                continue;
            }
            let Echo::Range { value, range_m, .. } = latest.echo else {
                state.validity = Validity::Error;
                track.clear_window();
                track.same_cycles = 0;
                continue;
            };
            if track.pushed_ns != Some(latest.mono_ns) {
                track.push(self.config.median_len, (range_m, value));
                track.pushed_ns = Some(latest.mono_ns);
                fresh_value[i] = Some(value);
                changed[i] = track.prev_value != Some(value);
            }
            let Some((filtered_m, filtered_value)) = track.median() else {
                continue;
            };
            let v = f64::from(filtered_value);
            state.validity = if v <= spec.model.min_range {
                Validity::TooClose
            } else if v >= spec.model.max_range {
                Validity::Clear
            } else {
                Validity::Ok
            };
            state.range_m = Some(filtered_m);
        }

        // Stuck check, on this cycle's new readings.
        for i in 0..count {
            let Some(v) = fresh_value[i] else {
                continue;
            };
            let others_changed = (0..count).any(|j| j != i && changed[j]);
            let Some(spec) = self.specs[i] else {
                continue;
            };
            let track = &mut self.tracks[i];
            if changed[i] || f64::from(v) >= spec.model.max_range {
                track.same_cycles = 0;
            } else if others_changed {
                track.same_cycles = track.same_cycles.saturating_add(1);
            }
            track.prev_value = Some(v);
        }
        let stuck_after = self.config.stuck_cycles;
        for (state, track) in sensors.iter_mut().zip(&self.tracks).take(count) {
            state.stuck = stuck_after > 0 && track.same_cycles >= stuck_after;
        }

        // Sectors and the nearest obstacle.
        let mut sectors = [SectorState::default(); 3];
        let mut nearest: Option<Nearest> = None;
        for (i, state) in sensors.iter().enumerate().take(count) {
            let Some(spec) = self.specs[i] else {
                continue;
            };
            let sector = self.sector_of[i];
            let sec = &mut sectors[sector as usize];
            sec.sensors.insert(i as u8);
            if state.validity.is_usable() {
                sec.usable.insert(i as u8);
            }
            let (true, Some(r)) = (state.validity.is_obstacle(), state.range_m) else {
                continue;
            };
            if sec.nearest_m.is_none_or(|n| r < n) {
                sec.nearest_m = Some(r);
                sec.nearest_sensor = Some(i as u8);
            }
            if nearest.is_none_or(|n| r < n.range_m) {
                let (x_m, y_m) = point_on_axis(&spec.mount, r);
                nearest = Some(Nearest {
                    sensor: i as u8,
                    sector,
                    range_m: r,
                    x_m,
                    y_m,
                    bearing_deg: y_m.atan2(x_m).to_degrees(),
                    distance_m: x_m.hypot(y_m),
                    beam_width_deg: spec.beam_width_deg,
                });
            }
        }
        let mut flags = ObstacleFlags::default();
        for sec in &mut sectors {
            sec.level = match sec.nearest_m {
                Some(r) if r < self.config.stop_m => Level::Stop,
                Some(r) if r < self.config.caution_m => Level::Caution,
                _ => Level::Clear,
            };
            flags.set(ObstacleFlags::CAUTION, sec.level >= Level::Caution);
            flags.set(ObstacleFlags::STOP, sec.level == Level::Stop);
            flags.set(ObstacleFlags::BLIND, sec.blind());
        }
        let configured = |s: &&SensorState| self.specs[usize::from(s.id)].is_some();
        let used = &sensors[..count];
        flags.set(
            ObstacleFlags::DEGRADED,
            used.iter()
                .filter(configured)
                .any(|s| !s.validity.is_usable()),
        );
        flags.set(ObstacleFlags::STUCK, used.iter().any(|s| s.stuck));
        flags.set(ObstacleFlags::MISSING, !cycle.missing.is_empty());
        flags.set(ObstacleFlags::OUT_OF_ORDER, !cycle.out_of_order.is_empty());
        flags.set(ObstacleFlags::OVERRUN, cycle.overrun);

        ObstacleFrame {
            cycle: cycle.number,
            mono_ns: now,
            sensor_count: count as u8,
            sensors,
            sectors,
            nearest,
            flags,
            missing: cycle.missing,
            out_of_order: cycle.out_of_order,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sonar::model::LV_MAXSONAR_EZ;
    use crate::sonar::sequence::{Sample, Slot};

    fn spec(id: u8, yaw_deg: f64) -> SensorSpec {
        SensorSpec {
            id,
            model: LV_MAXSONAR_EZ,
            mount: Mount {
                x_m: 0.3,
                y_m: 0.0,
                yaw_deg,
                ..Mount::default()
            },
            beam_width_deg: 30.0,
        }
    }

    fn cycle(n: u64, end_ms: u64, inches: &[Option<u32>]) -> Cycle {
        let mut slots = [Slot::default(); MAX_SENSORS];
        for (i, v) in inches.iter().enumerate() {
            slots[i] = Slot {
                latest: v.map(|v| Sample {
                    mono_ns: end_ms * 1_000_000,
                    echo: Echo::Range {
                        value: v,
                        range_m: f64::from(v) * 0.0254,
                        pulse_us: None,
                    },
                }),
                fresh: v.is_some(),
            };
        }
        Cycle {
            number: n,
            bridge_cycle: None,
            start_ns: 0,
            end_ns: end_ms * 1_000_000,
            sensor_count: inches.len() as u8,
            slots,
            missing: SensorMask::EMPTY,
            out_of_order: SensorMask::EMPTY,
            overrun: false,
            complete: true,
        }
    }

    #[test]
    fn median_removes_a_single_spike() {
        let mut m = ObstacleModel::new(&[spec(0, 0.0)], &ObstacleConfig::default());
        let ranges: Vec<Option<u32>> = [100, 100, 20, 100, 101]
            .iter()
            .enumerate()
            .map(|(k, &v)| {
                m.update(&cycle(k as u64, 200 * k as u64, &[Some(v)]))
                    .sensors[0]
                    .value
            })
            .collect();
        assert_eq!(
            ranges,
            vec![Some(100), Some(100), Some(20), Some(100), Some(101)]
        );
        let mut m = ObstacleModel::new(&[spec(0, 0.0)], &ObstacleConfig::default());
        let filtered: Vec<f64> = [100, 100, 20, 100, 101]
            .iter()
            .enumerate()
            .map(|(k, &v)| {
                m.update(&cycle(k as u64, 200 * k as u64, &[Some(v)]))
                    .sensors[0]
                    .range_m
                    .unwrap_or(f64::NAN)
            })
            .collect();
        let inches: Vec<f64> = filtered.iter().map(|r| (r / 0.0254).round()).collect();
        assert_eq!(inches, vec![100.0, 100.0, 100.0, 100.0, 100.0]);
    }

    #[test]
    fn a_reading_repeated_across_cycles_enters_the_filter_once() {
        let mut t = Track::default();
        t.push(3, (1.0, 1));
        t.push(3, (3.0, 3));
        assert_eq!(t.median(), Some((1.0, 1)));
        t.push(3, (2.0, 2));
        assert_eq!(t.median(), Some((2.0, 2)));
        t.push(3, (9.0, 9));
        assert_eq!(t.median(), Some((3.0, 3)));
    }

    #[test]
    fn sectors_follow_the_yaw_rule() {
        assert_eq!(Sector::of_yaw(45.0, 20.0), Sector::Left);
        assert_eq!(Sector::of_yaw(20.0, 20.0), Sector::Centre);
        assert_eq!(Sector::of_yaw(-20.0, 20.0), Sector::Centre);
        assert_eq!(Sector::of_yaw(-20.1, 20.0), Sector::Right);
    }

    #[test]
    fn config_defaults_are_valid_and_errors_name_the_key() {
        assert_eq!(ObstacleConfig::default().validate(), Ok(()));
        let bad = |f: fn(&mut ObstacleConfig)| {
            let mut c = ObstacleConfig::default();
            f(&mut c);
            c.validate().map_err(|e| e.key_path())
        };
        assert_eq!(bad(|c| c.stop_m = 0.0), Err("stop_m".into()));
        assert_eq!(bad(|c| c.caution_m = 0.2), Err("caution_m".into()));
        assert_eq!(bad(|c| c.stale_ms = 0), Err("stale_ms".into()));
        assert_eq!(bad(|c| c.median_len = 4), Err("median_len".into()));
        assert_eq!(bad(|c| c.median_len = 11), Err("median_len".into()));
        assert_eq!(
            bad(|c| c.centre_half_width_deg = 90.0),
            Err("centre_half_width_deg".into())
        );
        assert_eq!(bad(|c| c.stuck_cycles = 1), Err("stuck_cycles".into()));
        assert_eq!(bad(|c| c.stuck_cycles = 0), Ok(()));
    }
}
