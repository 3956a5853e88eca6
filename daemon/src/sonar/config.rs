//! The `[sonar]` configuration: the sensors, the models table, how the sensors are sequenced,
//! the bridge, the robot's footprint and the obstacle model's thresholds; its defaults and its
//! validation.
//!
//! Pure: no I/O, no clock. Paths are kept as written (the daemon's configuration resolves them
//! against the file's directory). [`SonarConfig::validate`] names the failing key by its path
//! within `[sonar]`, with array indices as numbers (`sensors.2.mount.x_m`); once it has passed,
//! the section also holds its sensors resolved ([`SonarConfig::sensor_specs`]), so that the array
//! built from it has nothing left to look up.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::de::DeserializeSeed;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::bridge::DEFAULT_BAUD;
use super::model::{self, ModelSpec};
use super::obstacle::ObstacleConfig;
use super::sequence::SequencingMode;
use super::{SensorSpec, MAX_SENSORS};
use crate::body::{Mount, MountForm};
use crate::config::invalid::Invalid;

/// Longest sensor name (the `devices` topic's fixed name field, NUL included).
pub const MAX_NAME_LEN: usize = 31;

/// Baud rates a serial port can be set to.
const BAUD_RATES: &[u32] = &[
    1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600,
];

/// Mounts may sit this far outside the footprint (a sensor face flush with the bumper), m.
const MOUNT_TOLERANCE_M: f64 = 0.005;

/// `[sonar]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SonarConfig {
    /// How the sensors are fired and read: `free_running`, `commanded` (chained, the daemon
    /// triggers each cycle through the bridge) or `constant_loop` (chained, self-firing).
    #[serde(default = "default_sequencing")]
    pub sequencing: SequencingMode,
    /// The longest a cycle may take, ms; in free-running mode, the cycle timer. Chained, it
    /// must be at least the sum of the sensors' model periods (4 x 49 ms for four LVs).
    #[serde(default = "default_cycle_ms")]
    pub cycle_ms: u32,
    /// First reconnect delay after a port fails or vanishes, s.
    #[serde(default = "default_reconnect_min_s")]
    pub reconnect_min_s: f64,
    /// Longest reconnect delay (the delay doubles up to this), s.
    #[serde(default = "default_reconnect_max_s")]
    pub reconnect_max_s: f64,
    /// `[sonar.bridge]`: the pulse-width bridge, needed by the chained modes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bridge: Option<BridgeConfig>,
    /// `[sonar.footprint]`: the robot's outline, which every mount must lie within.
    pub footprint: Footprint,
    /// `[sonar.models.<name>]`: models added to (or replacing) the built-in ones.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub models: BTreeMap<String, ModelSpec>,
    /// `[[sonar.sensors]]`: the sensors, 1 to 8.
    pub sensors: Vec<SensorConfig>,
    /// `[sonar.obstacle]`: thresholds and filters of the obstacle model.
    #[serde(default)]
    pub obstacle: ObstacleConfig,
    /// The sensors resolved, sorted by id: filled by [`SonarConfig::validate`] (not a key of
    /// the file).
    #[serde(skip)]
    specs: Vec<SensorSpec>,
}

fn default_sequencing() -> SequencingMode {
    SequencingMode::Commanded
}
fn default_cycle_ms() -> u32 {
    250
}
fn default_reconnect_min_s() -> f64 {
    0.25
}
fn default_reconnect_max_s() -> f64 {
    5.0
}
fn default_bridge_baud() -> u32 {
    DEFAULT_BAUD
}
fn default_bridge_name() -> String {
    "sonar-bridge".to_string()
}

/// `[sonar.bridge]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeConfig {
    /// Name shown on the `devices` topic.
    #[serde(default = "default_bridge_name")]
    pub name: String,
    /// Serial port of the bridge; prefer a stable path (`/dev/serial/by-id/...`).
    pub port: PathBuf,
    /// Baud rate of the port (8N1).
    #[serde(default = "default_bridge_baud")]
    pub baud: u32,
}

/// `[sonar.footprint]`: the robot's outline, a rectangle centred on the body origin.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Footprint {
    /// Length along x (forward), m.
    pub length_m: f64,
    /// Width along y (left), m.
    pub width_m: f64,
}

/// One `[[sonar.sensors]]` entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "SensorTable", into = "SensorTable")]
pub struct SensorConfig {
    /// 0..=7, unique; the ids of all sensors are 0..n. On a chain, the sensor's position
    /// (0 is strobed first) and the id the bridge reports it under.
    pub id: u8,
    /// Name shown on the `devices` topic and in logs.
    pub name: String,
    /// A model of the models table (`lv_maxsonar_ez`, `hrlv_maxsonar_ez`, `hc_sr04`, or one
    /// of `[sonar.models]`).
    pub model: String,
    /// Free-running: the sensor's own serial port (9600 8N1). Chained: not set.
    pub port: Option<PathBuf>,
    /// Where the sensor sits: the `mount` table's `x_m`, `y_m` and `yaw_deg` (a sonar is
    /// mounted level: the table has no height, roll or pitch).
    pub mount: Mount,
    /// Full width of the sensor's beam, degrees (depends on the model variant: an LV EZ0 is
    /// the widest, an EZ4 the narrowest). A property of the sensor, not of where it sits; the
    /// file writes it in the `mount` table all the same (`mount.beam_width_deg`).
    pub beam_width_deg: f64,
}

/// A `[[sonar.sensors]]` entry as the file spells it: [`SensorConfig`] with the beam width
/// inside the `mount` table ([`SENSOR_MOUNT`]).
#[derive(Serialize, Deserialize)]
// The names the errors give are those of the types the file was read into before.
#[serde(deny_unknown_fields, expecting = "struct SensorConfig")]
struct SensorTable {
    id: u8,
    name: String,
    model: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    port: Option<PathBuf>,
    #[serde(
        deserialize_with = "read_sensor_mount",
        serialize_with = "write_sensor_mount"
    )]
    mount: (Mount, Vec<f64>),
}

/// A sensor's `mount` table: a sonar is mounted level (no height, roll or pitch), every key
/// required, its beam width beside them.
const SENSOR_MOUNT: MountForm = MountForm {
    expecting: "struct Mount",
    keys: &["x_m", "y_m", "yaw_deg", "beam_width_deg"],
};

fn read_sensor_mount<'de, D: Deserializer<'de>>(d: D) -> Result<(Mount, Vec<f64>), D::Error> {
    SENSOR_MOUNT.deserialize(d)
}

fn write_sensor_mount<S: Serializer>(mount: &(Mount, Vec<f64>), s: S) -> Result<S::Ok, S::Error> {
    SENSOR_MOUNT.serialize(&mount.0, &mount.1, s)
}

impl From<SensorTable> for SensorConfig {
    fn from(s: SensorTable) -> Self {
        let (mount, beside) = s.mount;
        Self {
            id: s.id,
            name: s.name,
            model: s.model,
            port: s.port,
            mount,
            // The form has one key that is not the mount's.
            beam_width_deg: beside[0],
        }
    }
}

impl From<SensorConfig> for SensorTable {
    fn from(s: SensorConfig) -> Self {
        Self {
            id: s.id,
            name: s.name,
            model: s.model,
            port: s.port,
            mount: (s.mount, vec![s.beam_width_deg]),
        }
    }
}

fn invalid(key: &str, message: impl Into<String>) -> Invalid {
    Invalid::new(&[key], message)
}

impl SonarConfig {
    /// The model called `name`: the configuration's own table first, then the built-ins.
    pub fn model(&self, name: &str) -> Option<ModelSpec> {
        self.models
            .get(name)
            .copied()
            .or_else(|| model::builtin(name))
    }

    /// The sensors resolved (their models looked up), sorted by id. Filled by
    /// [`SonarConfig::validate`]: empty in a section that has not passed it.
    pub fn sensor_specs(&self) -> &[SensorSpec] {
        &self.specs
    }

    /// The bridge's model table: `[id] = model` for every sensor (for
    /// [`super::BridgeDecoder::new`]). Like [`SonarConfig::sensor_specs`], filled once the
    /// section has passed [`SonarConfig::validate`].
    pub fn chain_models(&self) -> [Option<ModelSpec>; MAX_SENSORS] {
        let mut models = [None; MAX_SENSORS];
        for s in &self.specs {
            if let Some(slot) = models.get_mut(usize::from(s.id)) {
                *slot = Some(s.model);
            }
        }
        models
    }

    /// Checks every value and, when all pass, resolves the sensors
    /// ([`SonarConfig::sensor_specs`]). The error names the key by its path within `[sonar]`.
    pub fn validate(&mut self) -> Result<(), Invalid> {
        for (name, m) in &self.models {
            m.validate().map_err(|e| e.within(name).within("models"))?;
        }
        if !(1..=10_000).contains(&self.cycle_ms) {
            return Err(invalid("cycle_ms", "must be 1 to 10000 ms"));
        }
        if !(self.reconnect_min_s.is_finite()
            && self.reconnect_min_s > 0.0
            && self.reconnect_min_s <= 60.0)
        {
            return Err(invalid("reconnect_min_s", "must be > 0 and at most 60 s"));
        }
        if !(self.reconnect_max_s >= self.reconnect_min_s && self.reconnect_max_s <= 600.0) {
            return Err(invalid(
                "reconnect_max_s",
                "must be at least reconnect_min_s and at most 600 s",
            ));
        }
        let fp = self.footprint;
        for (key, v) in [("length_m", fp.length_m), ("width_m", fp.width_m)] {
            if !(v.is_finite() && v > 0.0 && v <= 20.0) {
                return Err(
                    invalid(key, format!("must be > 0 and at most 20 m, got {v}"))
                        .within("footprint"),
                );
            }
        }
        self.obstacle.validate().map_err(|e| e.within("obstacle"))?;
        if self.obstacle.stale_ms < self.cycle_ms {
            return Err(Invalid::new(
                &["obstacle", "stale_ms"],
                format!(
                    "must be at least cycle_ms ({} ms): every sensor would go stale between cycles",
                    self.cycle_ms
                ),
            ));
        }
        let specs = self.validate_sensors()?;
        self.validate_sequencing(&specs)?;
        self.specs = specs;
        Ok(())
    }

    /// Checks the sensors; gives them resolved, sorted by id.
    fn validate_sensors(&self) -> Result<Vec<SensorSpec>, Invalid> {
        let n = self.sensors.len();
        if n == 0 || n > MAX_SENSORS {
            return Err(invalid(
                "sensors",
                format!("must list 1 to {MAX_SENSORS} sensors, got {n}"),
            ));
        }
        let mut seen = [None::<usize>; MAX_SENSORS];
        let mut specs = Vec::with_capacity(n);
        for (i, s) in self.sensors.iter().enumerate() {
            let spec = self
                .validate_sensor(i, s, &mut seen)
                .map_err(|e| e.at_index(i).within("sensors"))?;
            specs.push(spec);
        }
        specs.sort_by_key(|s| s.id);
        Ok(specs)
    }

    /// Checks sensor `i`, `s`, given where the ids before it were `seen`; gives it resolved.
    /// The error names the key within the sensor's table.
    fn validate_sensor(
        &self,
        i: usize,
        s: &SensorConfig,
        seen: &mut [Option<usize>; MAX_SENSORS],
    ) -> Result<SensorSpec, Invalid> {
        let n = self.sensors.len();
        let id = usize::from(s.id);
        if id >= n {
            return Err(invalid(
                "id",
                format!("ids must be 0 to {} (one per sensor), got {}", n - 1, s.id),
            ));
        }
        if let Some(first) = seen[id] {
            return Err(invalid(
                "id",
                format!("id {} is already used by sensors.{first}", s.id),
            ));
        }
        seen[id] = Some(i);
        if s.name.is_empty() || s.name.len() > MAX_NAME_LEN {
            return Err(invalid(
                "name",
                format!("must be 1 to {MAX_NAME_LEN} bytes"),
            ));
        }
        if let Some(j) = self.sensors[..i].iter().position(|o| o.name == s.name) {
            return Err(invalid(
                "name",
                format!("`{}` is already the name of sensors.{j}", s.name),
            ));
        }
        let model = self
            .model(&s.model)
            .ok_or_else(|| unknown_model(&s.model))?;
        if let Some(p) = &s.port {
            if p.as_os_str().is_empty() {
                return Err(invalid("port", "must not be empty"));
            }
        }
        self.validate_mount(&s.mount, s.beam_width_deg)
            .map_err(|e| e.within("mount"))?;
        if self.sequencing.is_chained() {
            if s.port.is_some() {
                return Err(invalid(
                    "port",
                    "chained sensors are read through the bridge: remove `port`",
                ));
            }
            if !model.has_pulse() {
                return Err(invalid(
                    "model",
                    format!(
                        "`{}` has no pulse-width output (pulse_us_per_unit = 0): it cannot be chained",
                        s.model
                    ),
                ));
            }
        } else {
            if s.port.is_none() {
                return Err(invalid(
                    "port",
                    "missing key `port`: a free-running sensor needs its own serial port",
                ));
            }
            if !model.has_serial() {
                return Err(invalid(
                    "model",
                    format!(
                        "`{}` has no serial output (serial_digits = 0): it cannot free-run on a serial port",
                        s.model
                    ),
                ));
            }
        }
        Ok(SensorSpec {
            id: s.id,
            model,
            mount: s.mount,
            beam_width_deg: s.beam_width_deg,
        })
    }

    /// A sensor's `mount` table. The error names the key within it.
    fn validate_mount(&self, m: &Mount, beam_width_deg: f64) -> Result<(), Invalid> {
        let half_l = self.footprint.length_m / 2.0 + MOUNT_TOLERANCE_M;
        let half_w = self.footprint.width_m / 2.0 + MOUNT_TOLERANCE_M;
        if !(m.x_m.is_finite() && m.x_m.abs() <= half_l) {
            return Err(invalid(
                "x_m",
                format!(
                    "{} m is outside the robot (footprint length {} m, centred on the body origin)",
                    m.x_m, self.footprint.length_m
                ),
            ));
        }
        if !(m.y_m.is_finite() && m.y_m.abs() <= half_w) {
            return Err(invalid(
                "y_m",
                format!(
                    "{} m is outside the robot (footprint width {} m, centred on the body origin)",
                    m.y_m, self.footprint.width_m
                ),
            ));
        }
        if !(m.yaw_deg.is_finite() && (-180.0..=180.0).contains(&m.yaw_deg)) {
            return Err(invalid(
                "yaw_deg",
                format!("must be -180 to 180 degrees, got {}", m.yaw_deg),
            ));
        }
        if !(beam_width_deg.is_finite() && beam_width_deg > 0.0 && beam_width_deg < 180.0) {
            return Err(invalid(
                "beam_width_deg",
                format!("must be more than 0 and under 180 degrees, got {beam_width_deg}"),
            ));
        }
        Ok(())
    }

    /// Checks the sequencing and the bridge against the sensors, `specs` resolved.
    fn validate_sequencing(&self, specs: &[SensorSpec]) -> Result<(), Invalid> {
        if !self.sequencing.is_chained() {
            if self.bridge.is_some() {
                return Err(invalid(
                    "bridge",
                    "free-running sensors are read on their own ports: remove [sonar.bridge] or chain them",
                ));
            }
            return Ok(());
        }
        let Some(bridge) = &self.bridge else {
            return Err(invalid(
                "sequencing",
                "chained sequencing needs a [sonar.bridge] (its `port`): chained LV sensors cannot be read on serial",
            ));
        };
        bridge.validate().map_err(|e| e.within("bridge"))?;
        let chain_ms: u32 = specs.iter().map(|s| s.model.period_ms).sum();
        if self.cycle_ms < chain_ms {
            return Err(invalid(
                "cycle_ms",
                format!(
                    "{} ms is shorter than one chain cycle ({chain_ms} ms, the sum of the sensors' periods): every cycle would overrun",
                    self.cycle_ms
                ),
            ));
        }
        Ok(())
    }
}

impl BridgeConfig {
    /// Checks the port, name and baud rate. The error names the key within `[sonar.bridge]`.
    fn validate(&self) -> Result<(), Invalid> {
        if self.port.as_os_str().is_empty() {
            return Err(invalid("port", "must not be empty"));
        }
        if self.name.is_empty() || self.name.len() > MAX_NAME_LEN {
            return Err(invalid(
                "name",
                format!("must be 1 to {MAX_NAME_LEN} bytes"),
            ));
        }
        if !BAUD_RATES.contains(&self.baud) {
            return Err(invalid(
                "baud",
                format!(
                    "{} is not a serial baud rate; use one of {BAUD_RATES:?}",
                    self.baud
                ),
            ));
        }
        Ok(())
    }
}

/// A sensor's `model` names no model. The error names the key within the sensor's table.
fn unknown_model(name: &str) -> Invalid {
    let builtin: Vec<&str> = model::BUILTIN_MODELS.iter().map(|(n, _)| *n).collect();
    invalid(
        "model",
        format!(
            "unknown model `{name}`; built-in models are {builtin:?}, others go in [sonar.models.<name>]"
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The robot of the reference configuration: four LVs on a bridge.
    const ROBOT: &str = include_str!("../../tests/data/sonar/bumper.toml");

    #[test]
    fn the_reference_robot_is_valid_with_defaults() {
        let mut c: SonarConfig = toml::from_str(ROBOT).unwrap();
        // Nothing is resolved before validation...
        assert!(c.sensor_specs().is_empty());
        assert_eq!(c.chain_models()[0], None);
        assert_eq!(c.validate(), Ok(()));
        assert_eq!(c.cycle_ms, 250);
        assert_eq!(c.obstacle, ObstacleConfig::default());
        assert_eq!(c.bridge.as_ref().map(|b| b.baud), Some(115_200));
        // ...and everything after.
        let specs = c.sensor_specs();
        assert_eq!(specs.iter().map(|s| s.id).collect::<Vec<_>>(), [0, 1, 2, 3]);
        assert_eq!(c.chain_models()[3], Some(model::LV_MAXSONAR_EZ));
        assert_eq!(c.chain_models()[4], None);
    }

    #[test]
    fn unknown_keys_are_refused() {
        let text = format!("{ROBOT}\n[obstacle]\nstop_distance = 1.0\n");
        assert!(toml::from_str::<SonarConfig>(&text).is_err());
        let text = ROBOT.replace(
            "beam_width_deg = 30.0 }",
            "beam_width_deg = 30.0, pitch_deg = 0 }",
        );
        assert_ne!(text, ROBOT, "the fixture changed shape");
        assert!(toml::from_str::<SonarConfig>(&text).is_err());
    }

    #[test]
    fn configured_models_extend_the_builtins() {
        let text = format!(
            "{ROBOT}\n[models.mb1010_at_3v3]\nunit = \"in\"\nserial_digits = 3\npulse_us_per_unit = 149.0\nmin_range = 6\nmax_range = 254\nmax_reading = 255\nperiod_ms = 49\n"
        );
        let text = text.replacen("model = \"lv_maxsonar_ez\"", "model = \"mb1010_at_3v3\"", 1);
        let mut c: SonarConfig = toml::from_str(&text).unwrap();
        assert_eq!(c.validate(), Ok(()));
        assert_eq!(c.sensor_specs()[0].model.pulse_us_per_unit, 149.0);
    }
}
