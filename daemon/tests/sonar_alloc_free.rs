//! The sonar path allocates nothing per reading: serial bytes and bridge lines go through the
//! codecs, the sequencer and the obstacle model under a counting global allocator, after a
//! warm-up pass.

use umbrad::body::Mount;
use umbrad::sonar::bridge::{encode_line, Line, MAX_LINE_LEN};
use umbrad::sonar::model::{HRLV_MAXSONAR_EZ, LV_MAXSONAR_EZ};
use umbrad::sonar::{
    BridgeDecoder, BridgeMessage, ObstacleConfig, ObstacleModel, SensorSpec, Sequencer,
    SequencingMode, SerialDecoder, MAX_SENSORS,
};

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static GLOBAL: counting_alloc::Counting = counting_alloc::Counting;

const MS: u64 = 1_000_000;

fn specs() -> Vec<SensorSpec> {
    (0..4)
        .map(|id| SensorSpec {
            id,
            model: LV_MAXSONAR_EZ,
            mount: Mount {
                x_m: 0.3,
                y_m: 0.1 - 0.2 * f64::from(id) / 3.0,
                yaw_deg: 45.0 - 30.0 * f64::from(id),
                ..Mount::default()
            },
            beam_width_deg: 30.0,
        })
        .collect()
}

/// A bridge stream of `cycles` commanded cycles, with some damage.
fn bridge_stream(cycles: u32) -> Vec<u8> {
    let mut out = Vec::new();
    let mut buf = [0u8; MAX_LINE_LEN + 2];
    for c in 0..cycles {
        let n = encode_line(&Line::CycleStart { cycle: c }, &mut buf);
        out.extend_from_slice(&buf[..n]);
        for sensor in 0..4u8 {
            let line = if (c + u32::from(sensor)) % 17 == 0 {
                Line::NoPulse { cycle: c, sensor }
            } else {
                Line::Pulse {
                    cycle: c,
                    sensor,
                    pulse_us: 147 * (20 + (c * 7 + u32::from(sensor) * 13) % 230),
                }
            };
            let n = encode_line(&line, &mut buf);
            out.extend_from_slice(&buf[..n]);
        }
        if c % 23 == 0 {
            out.extend_from_slice(b"$SB,1,2,3*00\r\nnoise\r\n$SB,9");
        }
    }
    out
}

/// Runs the whole path; returns a value depending on every frame.
fn run(specs: &[SensorSpec], bridge_bytes: &[u8], serial_bytes: &[u8]) -> f64 {
    let mut models = [None; MAX_SENSORS];
    for s in specs {
        models[usize::from(s.id)] = Some(s.model);
    }
    let config = ObstacleConfig::default();
    let mut decoder = BridgeDecoder::new(models);
    let mut seq = Sequencer::new(SequencingMode::Commanded, 4, 250);
    let mut model = ObstacleModel::new(specs, &config);
    let mut sum = 0.0;
    let mut t = 0u64;
    for chunk in bridge_bytes.chunks(16) {
        t += MS;
        decoder.push(chunk, t, |m| match m {
            Ok(BridgeMessage::CycleStart { mono_ns, .. }) => {
                seq.trigger(mono_ns, |c| {
                    let f = model.update(c);
                    sum += f.nearest.map_or(0.0, |n| n.range_m) + f64::from(f.flags.0);
                });
            }
            Ok(BridgeMessage::Reading(r)) => seq.reading(&r, |c| {
                let f = model.update(c);
                sum += f.nearest.map_or(0.0, |n| n.range_m) + f64::from(f.flags.0);
            }),
            _ => sum += 1.0,
        });
    }
    let mut serial = SerialDecoder::new(0, HRLV_MAXSONAR_EZ).unwrap();
    let mut free = Sequencer::new(SequencingMode::FreeRunning, 1, 100);
    let mut one = ObstacleModel::new(&specs[..1], &config);
    for (k, chunk) in serial_bytes.chunks(7).enumerate() {
        let now = k as u64 * 10 * MS;
        serial.push(chunk, now, |r| {
            if let Ok(r) = r {
                free.reading(&r, |_| {});
            }
        });
        free.poll(now, |c| {
            sum += one.update(c).sensors[0].range_m.unwrap_or(0.0)
        });
    }
    sum + decoder.stats().readings_good as f64 + serial.stats().readings_good as f64
}

#[test]
fn the_sonar_path_allocates_nothing() {
    let bridge = bridge_stream(2000);
    let mut serial = Vec::new();
    for k in 0..5000u32 {
        serial.extend_from_slice(format!("R{:04}\r", 300 + (k * 37) % 4700).as_bytes());
        if k % 50 == 0 {
            serial.extend_from_slice(b"R12\r\xff\x00R99999\r");
        }
    }
    let specs = specs();
    let warm = run(&specs, &bridge, &serial);
    let (again, allocations) = counting_alloc::count(|| run(&specs, &bridge, &serial));
    assert_eq!(warm, again);
    assert_eq!(
        allocations,
        0,
        "allocations for {} bridge bytes and {} serial bytes",
        bridge.len(),
        serial.len()
    );
}
