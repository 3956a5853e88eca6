//! The `obstacles` topic's sample: an [`ObstacleFrame`] as [`ObstacleState`].
//!
//! Pure: no I/O, no clock.

use umbra_msg::{Header, ObstacleSector, ObstacleState, SonarEntry};

use super::{ObstacleConfig, ObstacleFrame};

/// The wire sample of an obstacle frame; `config` gives the thresholds it was judged by.
/// Absent values become NaN / -1, as everywhere on the bus.
pub fn obstacle_wire(frame: &ObstacleFrame, config: &ObstacleConfig) -> ObstacleState {
    let id = |s: Option<u8>| s.map_or(-1, |s| s.min(i8::MAX as u8) as i8);
    let mut wire = ObstacleState {
        header: Header::new(0, frame.mono_ns, umbra_msg::UTC_UNKNOWN),
        cycle: frame.cycle,
        caution_m: config.caution_m,
        stop_m: config.stop_m,
        flags: frame.flags.0,
        sensor_count: frame.sensor_count.min(umbra_msg::MAX_SONARS as u8),
        missing_mask: frame.missing.0,
        out_of_order_mask: frame.out_of_order.0,
        ..ObstacleState::default()
    };
    for (slot, s) in wire.sensors.iter_mut().zip(frame.sensors()) {
        *slot = SonarEntry {
            range_m: s.range_m.unwrap_or(f64::NAN),
            age_ns: s
                .age_ns
                .map_or(-1, |a| i64::try_from(a).unwrap_or(i64::MAX)),
            raw_value: s.value.map_or(-1, |v| i32::try_from(v).unwrap_or(i32::MAX)),
            id: s.id,
            validity: s.validity.code(),
            fresh: u8::from(s.fresh),
            stuck: u8::from(s.stuck),
        };
    }
    for (slot, s) in wire.sectors.iter_mut().zip(&frame.sectors) {
        *slot = ObstacleSector {
            nearest_m: s.nearest_m.unwrap_or(f64::NAN),
            nearest_sensor: id(s.nearest_sensor),
            level: s.level as u8,
            sensors_mask: s.sensors.0,
            usable_mask: s.usable.0,
            blind: u8::from(s.blind()),
            reserved: [0; 3],
        };
    }
    if let Some(n) = &frame.nearest {
        wire.nearest_range_m = n.range_m;
        wire.nearest_bearing_deg = n.bearing_deg;
        wire.nearest_x_m = n.x_m;
        wire.nearest_y_m = n.y_m;
        wire.nearest_sensor = id(Some(n.sensor));
        wire.nearest_sector = n.sector as i8;
    }
    wire
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::Mount;
    use crate::sonar::model::LV_MAXSONAR_EZ;
    use crate::sonar::{Echo, ObstacleModel, Reading, SensorSpec, Sequencer, SequencingMode};
    use umbra_msg::{obstacle_flags, obstacle_level, sector, sonar_validity};

    const MS: u64 = 1_000_000;

    /// Two LVs, one facing forward and one yawed 45° right; the forward one sees a wall at
    /// 12 in, the right one never reports.
    fn frame() -> (ObstacleFrame, ObstacleConfig) {
        let mount = |y_m, yaw_deg| Mount {
            x_m: 0.3,
            y_m,
            yaw_deg,
            ..Mount::default()
        };
        let specs = [
            SensorSpec {
                id: 0,
                model: LV_MAXSONAR_EZ,
                mount: mount(0.0, 0.0),
                beam_width_deg: 30.0,
            },
            SensorSpec {
                id: 1,
                model: LV_MAXSONAR_EZ,
                mount: mount(-0.1, -45.0),
                beam_width_deg: 30.0,
            },
        ];
        let config = ObstacleConfig {
            median_len: 1,
            ..ObstacleConfig::default()
        };
        let mut model = ObstacleModel::new(&specs, &config);
        let mut seq = Sequencer::new(SequencingMode::FreeRunning, 2, 100);
        let mut frames = Vec::new();
        seq.poll(0, |_| {});
        seq.reading(
            &Reading {
                sensor: 0,
                mono_ns: 40 * MS,
                cycle: None,
                echo: Echo::Range {
                    value: 12,
                    range_m: 12.0 * 0.0254,
                    pulse_us: None,
                },
            },
            |_| {},
        );
        seq.poll(100 * MS, |c| frames.push(model.update(c)));
        (frames.remove(0), config)
    }

    #[test]
    fn obstacle_frames_map_onto_the_wire_field_by_field() {
        let (frame, config) = frame();
        let wire = obstacle_wire(&frame, &config);
        assert_eq!(wire.header.mono_ns, 100 * MS);
        assert_eq!(wire.header.utc_ns, umbra_msg::UTC_UNKNOWN);
        assert_eq!(wire.cycle, frame.cycle);
        assert_eq!((wire.caution_m, wire.stop_m), (1.0, 0.35));
        assert_eq!(wire.sensor_count, 2);
        let s0 = wire.sensors[0];
        assert_eq!(
            (s0.id, s0.validity, s0.raw_value),
            (0, sonar_validity::OK, 12)
        );
        assert!((s0.range_m - 0.3048).abs() < 1e-12);
        assert_eq!((s0.age_ns, s0.fresh, s0.stuck), (60_000_000, 1, 0));
        let s1 = wire.sensors[1];
        assert_eq!(
            (s1.id, s1.validity, s1.raw_value),
            (1, sonar_validity::MISSING, -1)
        );
        assert!(s1.range_m.is_nan());
        assert_eq!((s1.age_ns, s1.fresh), (-1, 0));
        // Unused slots keep the "nothing known" defaults.
        let unused = wire.sensors[2];
        assert!(unused.range_m.is_nan());
        assert_eq!(
            (unused.age_ns, unused.raw_value, unused.validity),
            (-1, -1, 0)
        );

        let centre = wire.sectors[usize::from(sector::CENTRE)];
        assert_eq!(centre.level, obstacle_level::STOP);
        assert_eq!((centre.nearest_sensor, centre.sensors_mask), (0, 0b01));
        let right = wire.sectors[usize::from(sector::RIGHT)];
        assert_eq!(
            (right.blind, right.nearest_sensor, right.usable_mask),
            (1, -1, 0)
        );
        assert!(right.nearest_m.is_nan());
        let left = wire.sectors[usize::from(sector::LEFT)];
        assert_eq!((left.sensors_mask, left.blind), (0, 0));

        assert_eq!(wire.nearest_sensor, 0);
        assert_eq!(wire.nearest_sector, sector::CENTRE as i8);
        assert!((wire.nearest_x_m - (0.3 + 0.3048)).abs() < 1e-12);
        assert_eq!((wire.nearest_y_m, wire.nearest_bearing_deg), (0.0, 0.0));
        assert_eq!(wire.missing_mask, 0b10);
        for bit in [
            obstacle_flags::STOP,
            obstacle_flags::DEGRADED,
            obstacle_flags::BLIND,
            obstacle_flags::MISSING,
        ] {
            assert_ne!(wire.flags & bit, 0, "flag {bit}: {:#x}", wire.flags);
        }
        assert_eq!(wire.flags, frame.flags.0);
    }

    #[test]
    fn nothing_seen_is_nan_and_minus_one() {
        let (mut frame, config) = frame();
        frame.nearest = None;
        let wire = obstacle_wire(&frame, &config);
        assert!(wire.nearest_range_m.is_nan() && wire.nearest_x_m.is_nan());
        assert_eq!((wire.nearest_sensor, wire.nearest_sector), (-1, -1));
    }
}
