//! A simulated MaxBotix sonar with serial output, as the daemon reads it on its port: every
//! reading is one `R` + digits + CR frame (9600 8N1; the bytes as they come out of the
//! sensor's RS-232 variant, or of a TTL one behind its inverter).
//!
//! The sensor reports the nearest echo inside its beam: [`SonarSim::true_range_m`] casts a
//! fan of rays through the beam's cone and keeps the nearest hit. A reading adds Gaussian
//! noise, rounds to the model's unit (inches for an LV, millimetres for an HRLV), reads
//! anything closer than the model's minimum range as the minimum range, and anything at or
//! beyond its maximum range, or nothing at all, as the model's no-target value
//! ([`ModelSpec::max_reading`]: 255 in for an LV, 5000 mm for an HRLV).
//!
//! Also [`daemon_sonar_toml`], the daemon's `[sonar]` section for a set of simulated sensors.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use umbrad::sim_api::body::Mount;
use umbrad::sim_api::sonar::model::{self, ModelSpec};
use umbrad::sim_api::sonar::ObstacleConfig;

use crate::world::{body_to_world, Footprint, Pose, World};

/// Rings of rays around the beam's axis, evenly spaced out to the beam's edge.
pub const CONE_RINGS: usize = 4;

/// Rays on ring `k` (1-based) are `CONE_RAYS_PER_RING * k`, evenly spaced around the axis from
/// the sensor's left, so that every ring has a ray to either side in the horizontal plane.
pub const CONE_RAYS_PER_RING: usize = 6;

/// One simulated sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SonarParams {
    /// The sensor model (units, serial digits, range limits, period), as the daemon knows it.
    pub model: ModelSpec,
    /// Where it sits: forward, left and up of the body origin (on the ground), m, and its yaw,
    /// degrees, left positive. A sonar looks level: its roll and pitch are not used.
    pub mount: Mount,
    /// Standard deviation of the range noise, m.
    pub sigma_m: f64,
    /// Half the beam's full width, degrees (the daemon's `beam_width_deg` is twice this).
    pub beam_half_angle_deg: f64,
}

/// A fault of the sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SonarFault {
    /// Every reading repeats one value: the last before the fault (or the first under it).
    Stuck,
    /// The sensor writes nothing.
    Silent,
}

/// One simulated MaxBotix sensor with serial output.
#[derive(Debug, Clone)]
pub struct SonarSim {
    params: SonarParams,
    /// The beam's rays in the sensor frame: forward, left, up (unit vectors).
    cone: Vec<[f64; 3]>,
    rng: ChaCha8Rng,
    noise: Normal<f64>,
    fault: Option<SonarFault>,
    /// The latest frame and the range it encodes.
    last: Option<(Vec<u8>, f64)>,
    /// The frame a stuck sensor repeats.
    stuck: Option<(Vec<u8>, f64)>,
}

impl SonarSim {
    /// A sensor with its noise drawn from `seed` (the same seed gives the same readings).
    ///
    /// # Panics
    ///
    /// When the model has no serial output (`serial_digits = 0`), when `sigma_m` is not a
    /// finite number >= 0, or when `beam_half_angle_deg` is not in 0..90 degrees.
    pub fn new(params: SonarParams, seed: u64) -> Self {
        assert!(
            params.model.has_serial(),
            "the sonar model has no serial output (serial_digits = 0)"
        );
        assert!(
            (0.0..90.0).contains(&params.beam_half_angle_deg),
            "beam_half_angle_deg must be 0 to under 90 degrees, got {}",
            params.beam_half_angle_deg
        );
        let noise = match Normal::new(0.0, params.sigma_m) {
            Ok(n) if params.sigma_m >= 0.0 => n,
            _ => panic!(
                "sigma_m must be a finite number >= 0, got {}",
                params.sigma_m
            ),
        };
        let half = params.beam_half_angle_deg.to_radians();
        let mut cone = vec![[1.0, 0.0, 0.0]];
        if half > 0.0 {
            for k in 1..=CONE_RINGS {
                let (sa, ca) = (half * k as f64 / CONE_RINGS as f64).sin_cos();
                let m = CONE_RAYS_PER_RING * k;
                for j in 0..m {
                    let (sp, cp) = (std::f64::consts::TAU * j as f64 / m as f64).sin_cos();
                    cone.push([ca, sa * cp, sa * sp]);
                }
            }
        }
        Self {
            params,
            cone,
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise,
            fault: None,
            last: None,
            stuck: None,
        }
    }

    /// The sensor's parameters.
    pub fn params(&self) -> &SonarParams {
        &self.params
    }

    /// Where the sensor is at `pose`, `[e, n, u]`, and the bearing its axis points at.
    pub fn origin(&self, pose: &Pose) -> ([f64; 3], f64) {
        let m = &self.params.mount;
        let [e, n] = body_to_world(pose, m.x_m, m.y_m);
        ([e, n, m.z_m], pose.heading_deg - m.yaw_deg)
    }

    /// The range the sensor would measure at `pose` without noise: the nearest echo inside
    /// its beam (the nearest hit of the beam's rays), m; None when nothing is nearer than the
    /// model's maximum range. The ground is not seen.
    pub fn true_range_m(&self, world: &World, pose: &Pose) -> Option<f64> {
        let (origin, bearing) = self.origin(pose);
        let (s, c) = bearing.to_radians().sin_cos();
        let (fwd, left) = ([s, c], [-c, s]);
        let max_m = self.params.model.max_range_m();
        self.cone
            .iter()
            .filter_map(|r| {
                let dir = [
                    r[0] * fwd[0] + r[1] * left[0],
                    r[0] * fwd[1] + r[1] * left[1],
                    r[2],
                ];
                world.ray(origin, dir, max_m).map(|h| h.distance_m)
            })
            .reduce(f64::min)
            .filter(|&d| d < max_m)
    }

    /// One reading at `pose`: the frame the sensor writes (`R`, the model's digits, CR) and the
    /// range it encodes, m (the no-target value when nothing is in range); nothing and None
    /// when the sensor is silent.
    pub fn reading(&mut self, world: &World, pose: &Pose) -> (Vec<u8>, Option<f64>) {
        // Drawn whatever the fault, so that a fault does not shift the noise that follows.
        let noise = self.noise.sample(&mut self.rng);
        match self.fault {
            Some(SonarFault::Silent) => return (Vec::new(), None),
            Some(SonarFault::Stuck) => {
                if let Some((bytes, range_m)) = &self.stuck {
                    return (bytes.clone(), Some(*range_m));
                }
            }
            None => {}
        }
        let m = &self.params.model;
        let unit_m = m.unit.metres();
        let value = match self.true_range_m(world, pose) {
            Some(r) => ((r + noise) / unit_m)
                .round()
                .clamp(m.min_range.ceil(), m.max_range.floor()),
            None => m.max_reading().floor(),
        };
        // Within the model's validated limits: a few digits.
        let value = value as u32;
        let frame = format!("R{value:0width$}\r", width = usize::from(m.serial_digits));
        let out = (frame.into_bytes(), f64::from(value) * unit_m);
        self.last = Some(out.clone());
        if self.fault == Some(SonarFault::Stuck) {
            self.stuck = Some(out.clone());
        }
        (out.0, Some(out.1))
    }

    /// Sets or clears the sensor's fault. A sensor put stuck repeats its latest reading.
    pub fn set_fault(&mut self, fault: Option<SonarFault>) {
        if fault == Some(SonarFault::Stuck) {
            if self.fault != Some(SonarFault::Stuck) {
                self.stuck = self.last.clone();
            }
        } else {
            self.stuck = None;
        }
        self.fault = fault;
    }

    /// The fault in effect.
    pub fn fault(&self) -> Option<SonarFault> {
        self.fault
    }

    /// Time between readings, s (the model's period).
    pub fn period_s(&self) -> f64 {
        f64::from(self.params.model.period_ms) / 1000.0
    }
}

/// One free-running sensor of the daemon's configuration.
#[derive(Debug, Clone, Copy)]
pub struct DaemonSensor<'a> {
    /// Its name on the `devices` topic (1 to 31 bytes, unique).
    pub name: &'a str,
    /// Its model's name: a built-in one (`lv_maxsonar_ez`, `hrlv_maxsonar_ez`), or any other,
    /// which is then written to `[sonar.models]` from `params.model`.
    pub model_name: &'a str,
    /// The simulated sensor: its mount, beam and model.
    pub params: &'a SonarParams,
    /// The serial port the daemon reads it on.
    pub port: &'a Path,
}

/// The daemon's `[sonar]` section for `sensors`, free-running, each on its own port, ids in
/// the order given.
///
/// The daemon's footprint is a rectangle centred on the body origin: it is given the
/// smallest one that holds `footprint` (twice the longer of `front_m` and `rear_m`), so that
/// every mount on the robot lies within it. The cycle is twice the slowest sensor's period,
/// and at least 100 ms, so that every sensor reports in every cycle (and `stale_ms` of the
/// obstacle model is raised to three cycles when its default is shorter). A built-in model name
/// whose spec differs from the sensor's is written to `[sonar.models]` and overrides it.
pub fn daemon_sonar_toml(sensors: &[DaemonSensor<'_>], footprint: &Footprint) -> String {
    let float = |v: f64| toml::Value::Float(v).to_string();
    let string = |s: &str| toml::Value::String(s.to_string()).to_string();
    let slowest = sensors
        .iter()
        .map(|s| s.params.model.period_ms)
        .max()
        .unwrap_or(0);
    let cycle_ms = (2 * slowest).max(100);
    let mut out = String::new();
    // Writing to a String cannot fail.
    let _ = writeln!(out, "[sonar]");
    let _ = writeln!(out, "sequencing = \"free_running\"");
    let _ = writeln!(out, "cycle_ms = {cycle_ms}");
    let _ = writeln!(out);
    let _ = writeln!(out, "[sonar.footprint]");
    let length = 2.0 * footprint.front_m.max(footprint.rear_m);
    let _ = writeln!(out, "length_m = {}", float(length));
    let _ = writeln!(out, "width_m = {}", float(2.0 * footprint.half_width_m));
    let stale_ms = ObstacleConfig::default().stale_ms;
    if cycle_ms > stale_ms {
        // Readings would go stale between cycles.
        let _ = writeln!(out);
        let _ = writeln!(out, "[sonar.obstacle]");
        let _ = writeln!(out, "stale_ms = {}", 3 * cycle_ms);
    }
    let models: BTreeMap<&str, ModelSpec> = sensors
        .iter()
        .filter(|s| model::builtin(s.model_name) != Some(s.params.model))
        .map(|s| (s.model_name, s.params.model))
        .collect();
    for (name, spec) in &models {
        let _ = writeln!(out);
        let _ = writeln!(out, "[sonar.models.{}]", string(name));
        let _ = writeln!(out, "unit = {}", string(spec.unit.symbol()));
        let _ = writeln!(out, "serial_digits = {}", spec.serial_digits);
        let _ = writeln!(out, "pulse_us_per_unit = {}", float(spec.pulse_us_per_unit));
        let _ = writeln!(out, "min_range = {}", float(spec.min_range));
        let _ = writeln!(out, "max_range = {}", float(spec.max_range));
        let _ = writeln!(out, "max_reading = {}", float(spec.max_reading()));
        let _ = writeln!(out, "period_ms = {}", spec.period_ms);
    }
    for (id, s) in sensors.iter().enumerate() {
        let m = &s.params.mount;
        let _ = writeln!(out);
        let _ = writeln!(out, "[[sonar.sensors]]");
        let _ = writeln!(out, "id = {id}");
        let _ = writeln!(out, "name = {}", string(s.name));
        let _ = writeln!(out, "model = {}", string(s.model_name));
        let _ = writeln!(out, "port = {}", string(&s.port.to_string_lossy()));
        let _ = writeln!(
            out,
            "mount = {{ x_m = {}, y_m = {}, yaw_deg = {}, beam_width_deg = {} }}",
            float(m.x_m),
            float(m.y_m),
            float(m.yaw_deg),
            float(2.0 * s.params.beam_half_angle_deg)
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use umbrad::sim_api::sonar::model::{HRLV_MAXSONAR_EZ, LV_MAXSONAR_EZ};
    use umbrad::sim_api::sonar::{SequencingMode, SonarConfig};
    use umbrad::sim_api::sonar::{SerialDecoder, SerialError};

    use super::*;
    use crate::world::{Obstacle, Surface};

    const INCH: f64 = 0.0254;

    /// A sensor 0.3 m forward of the body origin, 0.2 m up, looking `yaw_deg` left.
    fn params(model: ModelSpec, yaw_deg: f64, half_deg: f64, sigma_m: f64) -> SonarParams {
        SonarParams {
            model,
            mount: Mount {
                x_m: 0.3,
                z_m: 0.2,
                yaw_deg,
                ..Mount::default()
            },
            sigma_m,
            beam_half_angle_deg: half_deg,
        }
    }

    /// A wall across the north, `n` north of the origin, 20 m wide and 3 m high.
    fn wall_north(n: f64) -> Surface {
        Surface {
            name: "wall".into(),
            points: vec![
                [-10.0, n, 0.0],
                [10.0, n, 0.0],
                [10.0, n, 3.0],
                [-10.0, n, 3.0],
            ],
        }
    }

    fn world(surfaces: Vec<Surface>, obstacles: Vec<Obstacle>) -> World {
        World {
            obstacles,
            surfaces,
        }
    }

    const NORTH: Pose = Pose {
        e: 0.0,
        n: 0.0,
        heading_deg: 0.0,
    };

    /// Everything the daemon decodes from `bytes`.
    fn decode(model: ModelSpec, bytes: &[u8]) -> Vec<Result<(u32, f64), SerialError>> {
        let mut d = SerialDecoder::new(0, model).unwrap();
        let mut out = Vec::new();
        d.push(bytes, 0, |r| {
            out.push(r.map(|r| (r.echo.value().unwrap(), r.echo.range_m().unwrap())))
        });
        out
    }

    #[test]
    fn a_wall_at_two_metres_reads_two_metres() {
        // The sensor is at n = 0.3: the wall at 2.3 is 2.0 m from it.
        let w = world(vec![wall_north(2.3)], vec![]);
        let mut s = SonarSim::new(params(LV_MAXSONAR_EZ, 0.0, 15.0, 0.0), 1);
        let r = s.true_range_m(&w, &NORTH).unwrap();
        assert!((r - 2.0).abs() < 1e-12, "{r}");
        let (bytes, range) = s.reading(&w, &NORTH);
        // 2.0 m is 78.74 in.
        assert_eq!(bytes, b"R079\r");
        assert!((range.unwrap() - 79.0 * INCH).abs() < 1e-12);
        assert!((range.unwrap() - 2.0).abs() <= INCH / 2.0);
        let decoded = decode(LV_MAXSONAR_EZ, &bytes);
        assert_eq!(decoded.len(), 1);
        assert_eq!(decoded[0].unwrap().0, 79);
        assert!((decoded[0].unwrap().1 - range.unwrap()).abs() < 1e-12);
        // An HRLV in millimetres.
        let mut s = SonarSim::new(params(HRLV_MAXSONAR_EZ, 0.0, 15.0, 0.0), 1);
        let (bytes, range) = s.reading(&w, &NORTH);
        assert_eq!(bytes, b"R2000\r");
        assert!((range.unwrap() - 2.0).abs() < 1e-12);
        // The robot turned round: nothing behind it.
        let south = Pose {
            heading_deg: 180.0,
            ..NORTH
        };
        assert_eq!(s.true_range_m(&w, &south), None);
    }

    #[test]
    fn the_nearest_echo_in_the_cone_wins() {
        // Facing east, a wall along e = 2.3; the sensor at (0.3, 0) looks 30 degrees left.
        let w = world(
            vec![Surface {
                name: "east".into(),
                points: vec![
                    [2.3, -10.0, 0.0],
                    [2.3, 10.0, 0.0],
                    [2.3, 10.0, 3.0],
                    [2.3, -10.0, 3.0],
                ],
            }],
            vec![],
        );
        let east = Pose {
            heading_deg: 90.0,
            ..NORTH
        };
        // A 40-degree half-angle cone holds the wall's perpendicular, 30 degrees off its axis:
        // the nearest echo is the perpendicular distance, not the 2 / cos 30 on the axis.
        let s = SonarSim::new(params(LV_MAXSONAR_EZ, 30.0, 40.0, 0.0), 1);
        let r = s.true_range_m(&w, &east).unwrap();
        assert!((r - 2.0).abs() < 1e-9, "{r}");
        // A 15-degree half-angle does not: the nearest echo is at the cone's edge.
        let s = SonarSim::new(params(LV_MAXSONAR_EZ, 30.0, 15.0, 0.0), 1);
        let r = s.true_range_m(&w, &east).unwrap();
        assert!((r - 2.0 / 15f64.to_radians().cos()).abs() < 1e-9, "{r}");
        // A single ray along the axis would have seen 2 / cos 30.
        let s = SonarSim::new(params(LV_MAXSONAR_EZ, 30.0, 0.0, 0.0), 1);
        let r = s.true_range_m(&w, &east).unwrap();
        assert!((r - 2.0 / 30f64.to_radians().cos()).abs() < 1e-9, "{r}");

        // Facing north, a wall 3 m ahead and a post 30 degrees right of the axis, 1.5 m from
        // the sensor (its near side 1.4 m away).
        let (sin, cos) = 30f64.to_radians().sin_cos();
        let post = Obstacle::Cylinder {
            center: [1.5 * sin, 0.3 + 1.5 * cos],
            radius_m: 0.1,
            height_m: 1.0,
        };
        let w = world(vec![wall_north(3.3)], vec![post]);
        let mut s = SonarSim::new(params(LV_MAXSONAR_EZ, 0.0, 40.0, 0.0), 1);
        let r = s.true_range_m(&w, &NORTH).unwrap();
        assert!((r - 1.4).abs() < 1e-9, "{r}");
        let (bytes, _) = s.reading(&w, &NORTH);
        // 1.4 m is 55.1 in.
        assert_eq!(bytes, b"R055\r");
        // Outside a 15-degree cone the post is not seen: the wall is.
        let s = SonarSim::new(params(LV_MAXSONAR_EZ, 0.0, 15.0, 0.0), 1);
        let r = s.true_range_m(&w, &NORTH).unwrap();
        assert!((r - 3.0).abs() < 1e-9, "{r}");
    }

    #[test]
    fn closer_than_the_minimum_range_reads_the_minimum() {
        for n in [0.35, 0.4, 0.3] {
            // 5 cm, 10 cm, 0 from the sensor face.
            let w = world(vec![wall_north(n)], vec![]);
            let mut s = SonarSim::new(params(LV_MAXSONAR_EZ, 0.0, 15.0, 0.0), 1);
            let (bytes, range) = s.reading(&w, &NORTH);
            assert_eq!(bytes, b"R006\r", "{n}");
            assert!((range.unwrap() - 6.0 * INCH).abs() < 1e-12);
            let mut s = SonarSim::new(params(HRLV_MAXSONAR_EZ, 0.0, 15.0, 0.0), 1);
            assert_eq!(s.reading(&w, &NORTH).0, b"R0300\r");
        }
        // Inside a box (the sensor pushed into it): the minimum too.
        let w = world(
            vec![],
            vec![Obstacle::Box {
                center: [0.0, 0.5],
                size: [1.0, 1.0],
                yaw_deg: 0.0,
                height_m: 1.0,
            }],
        );
        let mut s = SonarSim::new(params(LV_MAXSONAR_EZ, 0.0, 15.0, 0.0), 1);
        assert_eq!(s.true_range_m(&w, &NORTH), Some(0.0));
        assert_eq!(s.reading(&w, &NORTH).0, b"R006\r");
    }

    #[test]
    fn no_target_reads_the_models_no_target_value() {
        let empty = World::default();
        let mut lv = SonarSim::new(params(LV_MAXSONAR_EZ, 0.0, 15.0, 0.05), 1);
        let mut hrlv = SonarSim::new(params(HRLV_MAXSONAR_EZ, 0.0, 15.0, 0.05), 1);
        assert_eq!(lv.true_range_m(&empty, &NORTH), None);
        let (bytes, range) = lv.reading(&empty, &NORTH);
        assert_eq!(bytes, b"R255\r");
        assert!((range.unwrap() - 255.0 * INCH).abs() < 1e-12);
        assert_eq!(hrlv.reading(&empty, &NORTH).0, b"R5000\r");
        // A wall beyond the maximum range (254 in = 6.45 m; 5 m) is not seen either.
        let far = world(vec![wall_north(7.0)], vec![]);
        assert_eq!(lv.true_range_m(&far, &NORTH), None);
        assert_eq!(lv.reading(&far, &NORTH).0, b"R255\r");
        let far = world(vec![wall_north(5.4)], vec![]);
        assert_eq!(hrlv.reading(&far, &NORTH).0, b"R5000\r");
        // The no-target values decode, and read as at least the maximum range.
        for (model, bytes) in [
            (LV_MAXSONAR_EZ, &b"R255\r"[..]),
            (HRLV_MAXSONAR_EZ, &b"R5000\r"[..]),
        ] {
            let (_, m) = decode(model, bytes)[0].unwrap();
            assert!(m >= model.max_range_m());
        }
        // A target just inside the maximum range never reads past it, whatever the noise.
        let edge = world(vec![wall_north(0.3 + 253.8 * INCH)], vec![]);
        let mut noisy = SonarSim::new(params(LV_MAXSONAR_EZ, 0.0, 15.0, 0.2), 5);
        for _ in 0..200 {
            let (bytes, range) = noisy.reading(&edge, &NORTH);
            assert!(range.unwrap() <= 254.0 * INCH + 1e-12, "{bytes:?}");
        }
    }

    #[test]
    fn every_frame_decodes_to_the_value_encoded() {
        let w = world(
            vec![wall_north(4.0)],
            vec![
                Obstacle::Cylinder {
                    center: [1.0, 2.0],
                    radius_m: 0.3,
                    height_m: 1.0,
                },
                Obstacle::Box {
                    center: [-2.0, 1.0],
                    size: [1.0, 0.5],
                    yaw_deg: 20.0,
                    height_m: 0.5,
                },
            ],
        );
        for model in [LV_MAXSONAR_EZ, HRLV_MAXSONAR_EZ] {
            let mut s = SonarSim::new(params(model, 10.0, 15.0, 0.03), 42);
            let mut stream = Vec::new();
            let mut encoded = Vec::new();
            for k in 0..400 {
                // Driving round in a circle through everything, wall and all.
                let pose = Pose {
                    e: (k as f64 * 0.05).cos() * 2.5,
                    n: (k as f64 * 0.05).sin() * 3.0,
                    heading_deg: k as f64 * 7.0,
                };
                let (bytes, range) = s.reading(&w, &pose);
                stream.extend_from_slice(&bytes);
                encoded.push(range.unwrap());
            }
            let decoded = decode(model, &stream);
            assert_eq!(decoded.len(), encoded.len());
            for (d, e) in decoded.iter().zip(&encoded) {
                let (_, m) = d.unwrap();
                assert!((m - e).abs() < 1e-12, "{m} {e}");
            }
            let min = encoded.iter().copied().fold(f64::INFINITY, f64::min);
            let max = encoded.iter().copied().fold(0.0, f64::max);
            assert!(min < 1.0 && max >= model.max_range_m(), "{min} {max}");
        }
    }

    #[test]
    fn noise_has_the_spread_asked_for() {
        let w = world(vec![wall_north(2.3)], vec![]);
        let mut s = SonarSim::new(params(HRLV_MAXSONAR_EZ, 0.0, 15.0, 0.05), 9);
        let n = 4000;
        let xs: Vec<f64> = (0..n).map(|_| s.reading(&w, &NORTH).1.unwrap()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        assert!((mean - 2.0).abs() < 0.005, "{mean}");
        assert!((var.sqrt() - 0.05).abs() < 0.004, "{}", var.sqrt());
    }

    #[test]
    fn stuck_repeats_and_silent_writes_nothing() {
        let near = world(vec![wall_north(1.3)], vec![]);
        let far = world(vec![wall_north(2.3)], vec![]);
        let mut s = SonarSim::new(params(LV_MAXSONAR_EZ, 0.0, 15.0, 0.0), 1);
        assert_eq!(s.reading(&near, &NORTH).0, b"R039\r");
        s.set_fault(Some(SonarFault::Stuck));
        assert_eq!(s.fault(), Some(SonarFault::Stuck));
        for _ in 0..5 {
            let (bytes, range) = s.reading(&far, &NORTH);
            assert_eq!(bytes, b"R039\r");
            assert!((range.unwrap() - 39.0 * INCH).abs() < 1e-12);
        }
        // Setting it again keeps the value it is stuck at.
        s.set_fault(Some(SonarFault::Stuck));
        assert_eq!(s.reading(&far, &NORTH).0, b"R039\r");
        s.set_fault(Some(SonarFault::Silent));
        assert_eq!(s.reading(&far, &NORTH), (Vec::new(), None));
        s.set_fault(None);
        assert_eq!(s.reading(&far, &NORTH).0, b"R079\r");
        // Stuck now: at the latest reading, 79 in.
        s.set_fault(Some(SonarFault::Stuck));
        assert_eq!(s.reading(&near, &NORTH).0, b"R079\r");
        // Stuck from the start: at the first reading.
        let mut s = SonarSim::new(params(LV_MAXSONAR_EZ, 0.0, 15.0, 0.0), 1);
        s.set_fault(Some(SonarFault::Stuck));
        assert_eq!(s.reading(&far, &NORTH).0, b"R079\r");
        assert_eq!(s.reading(&near, &NORTH).0, b"R079\r");
        assert_eq!(s.period_s(), 0.049);
        let s = SonarSim::new(params(HRLV_MAXSONAR_EZ, 0.0, 15.0, 0.0), 1);
        assert_eq!(s.period_s(), 0.1);
    }

    #[test]
    fn the_same_seed_gives_the_same_readings() {
        let w = world(vec![wall_north(2.3)], vec![]);
        let run = |seed: u64, fault_at: Option<usize>| {
            let mut s = SonarSim::new(params(HRLV_MAXSONAR_EZ, 0.0, 15.0, 0.05), seed);
            (0..50)
                .map(|k| {
                    if fault_at == Some(k) {
                        s.set_fault(Some(SonarFault::Silent));
                    }
                    if fault_at.map(|f| f + 3) == Some(k) {
                        s.set_fault(None);
                    }
                    s.reading(&w, &NORTH).0
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(7, None), run(7, None));
        assert_ne!(run(7, None), run(8, None));
        // A fault does not shift the noise of the readings after it.
        let (clean, faulty) = (run(7, None), run(7, Some(10)));
        assert_eq!(clean[..10], faulty[..10]);
        assert!(faulty[10..13].iter().all(Vec::is_empty));
        assert_eq!(clean[13..], faulty[13..]);
    }

    #[test]
    #[should_panic(expected = "no serial output")]
    fn models_without_serial_are_refused() {
        let _ = SonarSim::new(params(model::HC_SR04, 0.0, 15.0, 0.0), 1);
    }

    fn sonar_section(text: &str) -> SonarConfig {
        let table: toml::Table = toml::from_str(text).unwrap();
        table["sonar"].clone().try_into().unwrap()
    }

    #[test]
    fn the_daemon_config_is_the_daemons_own() {
        let fp = Footprint {
            front_m: 0.3,
            rear_m: 0.3,
            half_width_m: 0.2,
        };
        let mut left = params(LV_MAXSONAR_EZ, 45.0, 15.0, 0.01);
        left.mount.y_m = 0.1;
        let centre = params(LV_MAXSONAR_EZ, 0.0, 15.0, 0.01);
        let mut right = params(HRLV_MAXSONAR_EZ, -45.0, 10.0, 0.01);
        right.mount.y_m = -0.1;
        let ports: Vec<PathBuf> = (0..3)
            .map(|i| PathBuf::from(format!("/tmp/sim run/sonar-{i}")))
            .collect();
        let sensors = [
            DaemonSensor {
                name: "left",
                model_name: "lv_maxsonar_ez",
                params: &left,
                port: &ports[0],
            },
            DaemonSensor {
                name: "centre \"c\"",
                model_name: "lv_maxsonar_ez",
                params: &centre,
                port: &ports[1],
            },
            DaemonSensor {
                name: "right",
                model_name: "hrlv_maxsonar_ez",
                params: &right,
                port: &ports[2],
            },
        ];
        let text = daemon_sonar_toml(&sensors, &fp);
        let mut c = sonar_section(&text);
        assert_eq!(c.validate(), Ok(()), "{text}");
        assert_eq!(c.sequencing, SequencingMode::FreeRunning);
        // Twice the HRLV's 100 ms.
        assert_eq!(c.cycle_ms, 200);
        assert_eq!((c.footprint.length_m, c.footprint.width_m), (0.6, 0.4));
        assert!(c.models.is_empty());
        assert_eq!(c.sensors.len(), 3);
        let s = &c.sensors[1];
        assert_eq!((s.id, s.name.as_str()), (1, "centre \"c\""));
        assert_eq!(s.port.as_deref(), Some(ports[1].as_path()));
        assert_eq!(c.sensors[0].mount.yaw_deg, 45.0);
        assert_eq!(c.sensors[0].mount.x_m, 0.3);
        assert_eq!(c.sensors[0].mount.y_m, 0.1);
        assert_eq!(c.sensors[2].beam_width_deg, 20.0);
        let specs = c.sensor_specs();
        assert_eq!(specs[0].model, LV_MAXSONAR_EZ);
        assert_eq!(specs[2].model, HRLV_MAXSONAR_EZ);

        // A model of its own, and a footprint longer in front than behind: the daemon's
        // centred rectangle holds the front bumper.
        let mut slow = LV_MAXSONAR_EZ;
        slow.period_ms = 70;
        let mut p = params(slow, 0.0, 15.0, 0.0);
        p.mount.x_m = 0.5;
        let fp = Footprint {
            front_m: 0.5,
            rear_m: 0.2,
            half_width_m: 0.2,
        };
        let one = [DaemonSensor {
            name: "bow",
            model_name: "lv slow",
            params: &p,
            port: &ports[0],
        }];
        let text = daemon_sonar_toml(&one, &fp);
        let mut c = sonar_section(&text);
        assert_eq!(c.validate(), Ok(()), "{text}");
        assert_eq!(c.footprint.length_m, 1.0);
        assert_eq!(c.models.get("lv slow"), Some(&slow));
        assert_eq!(c.sensor_specs()[0].model, slow);
        assert_eq!(c.cycle_ms, 140);
        // A built-in name with another spec overrides the built-in.
        let one = [DaemonSensor {
            model_name: "lv_maxsonar_ez",
            ..one[0]
        }];
        let mut c = sonar_section(&daemon_sonar_toml(&one, &fp));
        assert_eq!(c.validate(), Ok(()));
        assert_eq!(c.sensor_specs()[0].model, slow);
        assert_eq!(c.obstacle, ObstacleConfig::default());
        // A slow model: the obstacle model's readings last three cycles.
        slow.period_ms = 400;
        let p = params(slow, 0.0, 15.0, 0.0);
        let one = [DaemonSensor {
            params: &p,
            ..one[0]
        }];
        let mut c = sonar_section(&daemon_sonar_toml(&one, &fp));
        assert_eq!(c.validate(), Ok(()));
        assert_eq!((c.cycle_ms, c.obstacle.stale_ms), (800, 2400));
    }
}
