//! Fuzz target: the sequencer and the obstacle model driven by an arbitrary stream of
//! triggers, cycle starts, readings and clock ticks.
//!
//! The first byte picks the sequencing mode and the number of sensors; every further
//! three-byte group is one event (kind and sensor, time step, value). Checks, besides "never
//! panics" (no overflow in the time arithmetic): cycles are numbered 1, 2, 3, ...; every
//! frame's ranges are finite and belong to usable sensors; the nearest obstacle is the
//! nearest of the sectors'; stop implies caution.

#![no_main]

use libfuzzer_sys::fuzz_target;
use umbrad::sonar::model::LV_MAXSONAR_EZ;
use umbrad::body::Mount;
use umbrad::sonar::obstacle::{ObstacleFlags, ObstacleFrame};
use umbrad::sonar::{
    Cycle, Echo, ObstacleConfig, ObstacleModel, Reading, SensorSpec, Sequencer, SequencingMode,
};

fn check(frame: &ObstacleFrame, expected_cycle: u64) {
    assert_eq!(frame.cycle, expected_cycle);
    for s in frame.sensors() {
        if let Some(r) = s.range_m {
            assert!(r.is_finite() && s.validity.is_usable());
        }
    }
    let sector_min = frame
        .sectors
        .iter()
        .filter_map(|s| s.nearest_m)
        .fold(None, |m: Option<f64>, r| Some(m.map_or(r, |m| m.min(r))));
    assert_eq!(frame.nearest.map(|n| n.range_m), sector_min);
    if frame.flags.contains(ObstacleFlags::STOP) {
        assert!(frame.flags.contains(ObstacleFlags::CAUTION));
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&selector, rest)) = data.split_first() else {
        return;
    };
    let mode = match selector % 3 {
        0 => SequencingMode::FreeRunning,
        1 => SequencingMode::Commanded,
        _ => SequencingMode::ConstantLoop,
    };
    let count = usize::from((selector >> 2) % 8) + 1;
    let specs: Vec<SensorSpec> = (0..count)
        .map(|i| SensorSpec {
            id: i as u8,
            model: LV_MAXSONAR_EZ,
            mount: Mount {
                x_m: 0.3,
                y_m: 0.0,
                yaw_deg: (i as f64) * 30.0 - 90.0,
                ..Mount::default()
            },
            beam_width_deg: 30.0,
        })
        .collect();
    let config = ObstacleConfig {
        stuck_cycles: 3,
        ..ObstacleConfig::default()
    };
    let mut seq = Sequencer::new(mode, count, 200);
    let mut model = ObstacleModel::new(&specs, &config);
    let mut cycles = 0u64;
    let mut on_cycle = |c: &Cycle| {
        cycles += 1;
        assert_eq!(c.number, cycles);
        assert!(c.end_ns >= c.start_ns || !c.complete);
        check(&model.update(c), cycles);
    };
    let mut now: u64 = 0;
    for ev in rest.chunks_exact(3) {
        // Steps of up to ~65 s in 1 ms units, with an occasional jump to the far future.
        let step = u64::from(ev[1]) * 1_000_000 * if ev[0] & 0x80 != 0 { 256 } else { 1 };
        now = now.saturating_add(step);
        if ev[0] == 0xff {
            now = u64::MAX - u64::from(ev[2]);
        }
        let sensor = (ev[0] >> 2) & 0x0f;
        match ev[0] & 3 {
            0 => seq.trigger(now, &mut on_cycle),
            1 => seq.cycle_start(u32::from(ev[2] >> 4), now, &mut on_cycle),
            2 => {
                let echo = if ev[2] == 0 {
                    Echo::NoPulse
                } else {
                    let value = u32::from(ev[2]);
                    Echo::Range {
                        value,
                        range_m: f64::from(value) * 0.0254,
                        pulse_us: None,
                    }
                };
                let r = Reading {
                    sensor,
                    mono_ns: now,
                    cycle: Some(u32::from(ev[2] >> 6)),
                    echo,
                };
                seq.reading(&r, &mut on_cycle);
            }
            _ => {
                seq.poll(now, &mut on_cycle);
                if let Some(d) = seq.next_deadline_ns() {
                    seq.poll(d, &mut on_cycle);
                }
            }
        }
    }
});
