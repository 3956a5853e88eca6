//! Deterministic property tests of the sonar codecs, the sequencer and the obstacle model (and
//! the NMEA decoder), on inputs from a seeded PRNG: random bytes, and valid streams with random
//! damage (flipped, inserted, deleted bytes, cuts).
//!
//! The same properties as the cargo-fuzz targets in `daemon/fuzz`, so that every `cargo test`
//! checks them on a fixed sample: never a panic, every byte and every line counted once, values
//! within the model's range, and the same output however the stream is cut into reads.

use umbrad::body::Mount;
use umbrad::gps::{Decoder, EpochAssembler};
use umbrad::sonar::bridge::{encode_line, parse_line, BridgeMode, Line, MAX_LINE_LEN};
use umbrad::sonar::model::{HC_SR04, HRLV_MAXSONAR_EZ, LV_MAXSONAR_EZ};
use umbrad::sonar::obstacle::ObstacleFlags;
use umbrad::sonar::{
    BridgeDecoder, BridgeMessage, Echo, ModelSpec, ObstacleConfig, ObstacleModel, Reading,
    SensorSpec, Sequencer, SequencingMode, SerialDecoder, MAX_SENSORS,
};

/// xorshift64*: small, fast, and the same sequence on every machine.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
    fn byte(&mut self) -> u8 {
        self.next() as u8
    }
    fn bytes(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.byte()).collect()
    }
    /// Bytes from the protocol's own alphabet, so that damage stays near-valid.
    fn alphabet_byte(&mut self, alphabet: &[u8]) -> u8 {
        alphabet[self.below(alphabet.len() as u64) as usize]
    }
}

/// Flips, inserts, deletes and cuts a few bytes.
fn damage(rng: &mut Rng, mut v: Vec<u8>, alphabet: &[u8]) -> Vec<u8> {
    for _ in 0..rng.below(6) {
        if v.is_empty() {
            break;
        }
        let at = rng.below(v.len() as u64) as usize;
        match rng.below(4) {
            0 => v[at] = rng.alphabet_byte(alphabet),
            1 => v.insert(at, rng.alphabet_byte(alphabet)),
            2 => {
                v.remove(at);
            }
            _ => v[at] = rng.byte(),
        }
    }
    if rng.below(8) == 0 {
        let cut = rng.below(v.len() as u64 + 1) as usize;
        v.truncate(cut);
    }
    v
}

fn serial_decode(model: ModelSpec, bytes: &[u8], chunk: usize) -> Vec<String> {
    let mut d = SerialDecoder::new(1, model).unwrap();
    let mut out = Vec::new();
    for c in bytes.chunks(chunk.max(1)) {
        d.push(c, 0, |r| {
            if let Ok(r) = &r {
                let v = f64::from(r.echo.value().unwrap());
                assert!((model.min_range..=model.max_reading()).contains(&v));
            }
            out.push(format!("{r:?}"));
        });
    }
    if let Some(e) = d.finish() {
        out.push(format!("{e:?}"));
    }
    let s = d.stats();
    assert_eq!(s.bytes, bytes.len() as u64);
    assert_eq!(
        s.readings_good + s.malformed + s.out_of_range + s.noise,
        out.len() as u64
    );
    out
}

#[test]
fn serial_codec_properties() {
    let mut rng = Rng(0x5eed_0001);
    let alphabet = b"R0123456789\r\nX ";
    let mut good = 0;
    for case in 0..3000 {
        let model = if case % 2 == 0 {
            LV_MAXSONAR_EZ
        } else {
            HRLV_MAXSONAR_EZ
        };
        let bytes = if case % 3 == 0 {
            let n = rng.below(200) as usize;
            rng.bytes(n)
        } else {
            let mut s = Vec::new();
            for _ in 0..rng.below(12) {
                let digits = if rng.below(10) == 0 {
                    3 + 4 - usize::from(model.serial_digits)
                } else {
                    usize::from(model.serial_digits)
                };
                s.push(b'R');
                for _ in 0..digits {
                    s.push(b'0' + rng.below(10) as u8);
                }
                s.push(b'\r');
            }
            damage(&mut rng, s, alphabet)
        };
        let whole = serial_decode(model, &bytes, bytes.len());
        let chunk = 1 + rng.below(9) as usize;
        assert_eq!(whole, serial_decode(model, &bytes, chunk), "{bytes:?}");
        good += whole.iter().filter(|r| r.starts_with("Ok")).count();
    }
    // The generator does exercise the good path, not only rejections.
    assert!(good > 1000, "{good}");
}

fn chain_models() -> [Option<ModelSpec>; MAX_SENSORS] {
    let mut models = [None; MAX_SENSORS];
    models[0] = Some(LV_MAXSONAR_EZ);
    models[1] = Some(LV_MAXSONAR_EZ);
    models[2] = Some(HC_SR04);
    models[3] = Some(HRLV_MAXSONAR_EZ);
    models
}

fn bridge_decode(bytes: &[u8], chunk: usize) -> Vec<String> {
    let models = chain_models();
    let mut d = BridgeDecoder::new(models);
    let mut out = Vec::new();
    for c in bytes.chunks(chunk.max(1)) {
        d.push(c, 0, |m| {
            if let Ok(BridgeMessage::Reading(r)) = &m {
                let model = models[usize::from(r.sensor)].unwrap();
                if let Echo::Range { range_m, .. } = r.echo {
                    assert!(range_m.is_finite() && range_m > 0.5 * model.min_range_m());
                    assert!(range_m < 1.5 * model.max_reading() * model.unit.metres());
                }
            }
            out.push(format!("{m:?}"));
        });
    }
    if let Some(e) = d.finish() {
        out.push(format!("{e:?}"));
    }
    let s = d.stats();
    assert_eq!(s.bytes, bytes.len() as u64);
    let counted = s.readings_good
        + s.no_pulse
        + s.cycle_starts
        + s.status_lines
        + s.checksum_failures
        + s.malformed
        + s.overlong
        + s.unknown_sensor
        + s.out_of_range
        + s.noise;
    assert_eq!(counted, out.len() as u64);
    out
}

fn random_line(rng: &mut Rng) -> Line {
    let cycle = if rng.below(4) == 0 {
        rng.next() as u32
    } else {
        rng.below(100) as u32
    };
    let sensor = rng.below(8) as u8;
    match rng.below(6) {
        0 => Line::Status {
            version: rng.below(3) as u8,
            mode: if rng.below(2) == 0 {
                BridgeMode::Commanded
            } else {
                BridgeMode::ConstantLoop
            },
            sensors: 1 + rng.below(8) as u8,
        },
        1 => Line::CycleStart { cycle },
        2 => Line::NoPulse { cycle, sensor },
        _ => Line::Pulse {
            cycle,
            sensor,
            pulse_us: if rng.below(4) == 0 {
                rng.below(1_000_000) as u32
            } else {
                800 + rng.below(37_000) as u32
            },
        },
    }
}

#[test]
fn bridge_codec_properties() {
    let mut rng = Rng(0x5eed_0002);
    let alphabet = b"$SBCT,*0123456789ABCDEF\r\n";
    let mut buf = [0u8; MAX_LINE_LEN + 2];
    let mut good = 0;
    for case in 0..3000 {
        let bytes = if case % 4 == 0 {
            let n = rng.below(200) as usize;
            rng.bytes(n)
        } else {
            let mut s = Vec::new();
            for _ in 0..rng.below(10) {
                let line = random_line(&mut rng);
                let n = encode_line(&line, &mut buf);
                assert_eq!(parse_line(&buf[..n - 2]), Ok(line));
                s.extend_from_slice(&buf[..n]);
            }
            damage(&mut rng, s, alphabet)
        };
        let whole = bridge_decode(&bytes, bytes.len());
        let chunk = 1 + rng.below(30) as usize;
        assert_eq!(whole, bridge_decode(&bytes, chunk), "{bytes:?}");
        good += whole.iter().filter(|r| r.starts_with("Ok")).count();
        // Whatever the parser accepts encodes back to itself.
        if let Ok(line) = parse_line(&bytes) {
            let n = encode_line(&line, &mut buf);
            assert_eq!(parse_line(&buf[..n - 2]), Ok(line));
        }
    }
    assert!(good > 3000, "{good}");
}

#[test]
fn sequencer_and_obstacle_model_properties() {
    let mut rng = Rng(0x5eed_0003);
    for case in 0..600 {
        let mode = [
            SequencingMode::FreeRunning,
            SequencingMode::Commanded,
            SequencingMode::ConstantLoop,
        ][case % 3];
        let count = 1 + rng.below(8) as usize;
        let specs: Vec<SensorSpec> = (0..count)
            .map(|i| SensorSpec {
                id: i as u8,
                model: LV_MAXSONAR_EZ,
                mount: Mount {
                    x_m: 0.3,
                    y_m: 0.0,
                    yaw_deg: rng.below(181) as f64 - 90.0,
                    ..Mount::default()
                },
                beam_width_deg: 30.0,
            })
            .collect();
        let config = ObstacleConfig {
            stuck_cycles: 2 + rng.below(5) as u32,
            median_len: [1, 3, 5, 9][rng.below(4) as usize],
            ..ObstacleConfig::default()
        };
        let mut seq = Sequencer::new(mode, count, 200);
        let mut model = ObstacleModel::new(&specs, &config);
        let mut cycles = 0u64;
        let mut on_cycle = |c: &umbrad::sonar::Cycle| {
            cycles += 1;
            assert_eq!(c.number, cycles);
            assert_eq!(usize::from(c.sensor_count), count);
            assert_eq!(c.missing.0 & c.out_of_order.0, 0);
            let f = model.update(c);
            assert_eq!(f.cycle, cycles);
            for s in f.sensors() {
                if let Some(r) = s.range_m {
                    assert!(r.is_finite() && s.validity.is_usable());
                }
                assert_eq!(s.fresh, !c.missing.contains(s.id));
            }
            let sector_min = f
                .sectors
                .iter()
                .filter_map(|s| s.nearest_m)
                .fold(None, |m: Option<f64>, r| Some(m.map_or(r, |m| m.min(r))));
            assert_eq!(f.nearest.map(|n| n.range_m), sector_min);
            if f.flags.contains(ObstacleFlags::STOP) {
                assert!(f.flags.contains(ObstacleFlags::CAUTION));
            }
        };
        let mut now = 0u64;
        for _ in 0..200 {
            now += rng.below(120) * 1_000_000;
            let sensor = rng.below(count as u64 + 1) as u8;
            match rng.below(8) {
                0 => seq.trigger(now, &mut on_cycle),
                1 => seq.cycle_start(rng.below(4) as u32, now, &mut on_cycle),
                2 => seq.poll(now, &mut on_cycle),
                _ => {
                    let echo = if rng.below(20) == 0 {
                        Echo::NoPulse
                    } else {
                        let value = 6 + rng.below(249) as u32;
                        Echo::Range {
                            value,
                            range_m: f64::from(value) * 0.0254,
                            pulse_us: None,
                        }
                    };
                    let r = Reading {
                        sensor,
                        mono_ns: now,
                        cycle: Some(rng.below(4) as u32),
                        echo,
                    };
                    seq.reading(&r, &mut on_cycle);
                }
            }
        }
        let st = seq.stats();
        assert_eq!(st.cycles, cycles);
    }
}

fn nmea_decode(bytes: &[u8], chunk: usize) -> (Vec<String>, usize) {
    let mut decoder = Decoder::new();
    let mut assembler = EpochAssembler::new();
    let mut out = Vec::new();
    let mut fixes = 0;
    let mut mono = 0u64;
    for c in bytes.chunks(chunk.max(1)) {
        decoder.push(c, |d| {
            mono += 1_000_000;
            out.push(format!("{:?} {:?}", d.raw, d.result));
            if let Ok(s) = &d.result {
                assembler.push(s, mono, &mut |f| {
                    assert!(f.mode <= 3);
                    fixes += 1;
                });
            }
        });
    }
    decoder.finish(|d| out.push(format!("{:?} {:?}", d.raw, d.result)));
    assembler.flush(&mut |_| fixes += 1);
    let s = decoder.stats();
    assert_eq!(s.bytes, bytes.len() as u64);
    assert_eq!(
        s.sentences_good + s.checksum_failures + s.malformed + s.ignored + s.overlong,
        out.len() as u64
    );
    (out, fixes)
}

#[test]
fn nmea_decoder_properties() {
    let mut rng = Rng(0x5eed_0004);
    let sentences: [&[u8]; 4] = [
        b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n",
        b"$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A\r\n",
        b"$GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1*39\r\n",
        b"$PGRME,15.0,M,45.0,M,25.0,M*1C\r\n",
    ];
    let alphabet = b"$GPRMCA,.*0123456789NEW\r\n";
    for _ in 0..1500 {
        let mut s = Vec::new();
        for _ in 0..rng.below(8) {
            s.extend_from_slice(sentences[rng.below(4) as usize]);
        }
        let bytes = damage(&mut rng, s, alphabet);
        let whole = nmea_decode(&bytes, bytes.len());
        let chunk = 1 + rng.below(40) as usize;
        assert_eq!(whole, nmea_decode(&bytes, chunk), "{bytes:?}");
    }
}
