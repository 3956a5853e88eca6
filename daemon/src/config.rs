//! The daemon's configuration: the TOML file, its `[bus]`, `[log]` and `[debug]` sections, and
//! errors that name the file, line, column and key.
//!
//! Each domain owns its section, its defaults and its validation (`gps/config.rs`,
//! `sonar/config.rs`, `laser/config.rs`); this file composes them, resolves their paths, and
//! locates the [`Invalid`] value any of them reports in the file's text.
//!
//! Strict by design: unknown keys are errors, every value is checked before the daemon starts,
//! and relative paths are resolved against the configuration file's directory, never against the
//! working directory. `config/umbrad.toml` is the reference file; a test keeps it equal to the
//! sections' defaults.

use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::sonar::config::SonarConfig;

pub mod invalid;
pub use invalid::Invalid;

// The domains' sections, also under the names they had before each domain owned its own
// (benches, tests and clients of the library use these).
pub use crate::clock::ClockSection;
pub use crate::gps::config::{GpsSection, GpsSource, DEFAULT_GPS_DEVICE};
pub use crate::laser::config::{CameraSection, CameraSource, PixelFormatChoice, MAX_CAMERAS};
pub use crate::nav::config::{GuidanceSection, RouteSection, SonarFallback, WaypointEntry};

/// The whole configuration file.
#[derive(Debug, Clone, PartialEq, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// `[bus]`: where the daemon publishes.
    #[serde(default)]
    pub bus: BusSection,
    /// `[log]`: what the daemon logs and how.
    #[serde(default)]
    pub log: LogSection,
    /// `[gps]`: the GPS receiver, or a replayed log. Absent: no GPS.
    #[serde(default)]
    pub gps: Option<GpsSection>,
    /// `[sonar]`: the sonar rangefinders and the obstacle model. Absent: no sonars.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sonar: Option<SonarConfig>,
    /// `[[camera]]`: cameras looking at laser spots (topic `laser`). Absent: no cameras.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub camera: Vec<CameraSection>,
    /// `[route]`: the route followed from the start, or the receiver's own. With `[guidance]`,
    /// it switches navigation on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub route: Option<RouteSection>,
    /// `[guidance]`: how the robot is steered along the route and around obstacles (topic
    /// `guidance`). Navigation is on when the file has `[route]` or `[guidance]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub guidance: Option<GuidanceSection>,
    /// `[fusion]`: the fused position (topic `position`), its local frame and structure map.
    /// On whenever a GPS receiver is configured; every key has a default.
    #[serde(default)]
    pub fusion: crate::fusion::config::FusionSection,
    /// `[clock]`: the daemon's time, faster than real time under a simulator.
    #[serde(default)]
    pub clock: ClockSection,
    /// `[debug]`: fault injection for testing the service supervision.
    #[serde(default)]
    pub debug: DebugSection,
}

impl Config {
    /// The navigation sections when navigation is on (either given: the other at its
    /// defaults).
    pub fn navigation(&self) -> Option<(RouteSection, GuidanceSection)> {
        if self.route.is_none() && self.guidance.is_none() {
            return None;
        }
        Some((
            self.route.clone().unwrap_or_default(),
            self.guidance.clone().unwrap_or_default(),
        ))
    }
}

/// `[debug]`: fault injection, for testing that the service watchdog restarts a stuck daemon.
/// Never set on a robot.
#[derive(Debug, Clone, PartialEq, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct DebugSection {
    /// When > 0, the core loop blocks its thread for good this many seconds after start.
    pub stall_core_after_s: f64,
}

/// `[bus]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct BusSection {
    /// The iceoryx2 domain (file prefix); clients must use the same one.
    pub domain: String,
    /// iceoryx2's root directory (management files; payloads live in /dev/shm).
    pub root: PathBuf,
    /// How often the daemon refreshes its publishers' connections, ms: a newly started
    /// subscriber gets the current state of every topic within this time.
    pub refresh_ms: u64,
    /// Subscribers each topic accepts (1 to 128): what a publish costs grows with the bound,
    /// taken or not.
    pub max_subscribers: usize,
}

impl Default for BusSection {
    fn default() -> Self {
        Self {
            domain: umbra_msg::DEFAULT_DOMAIN.to_string(),
            root: PathBuf::from(umbra_msg::DEFAULT_ROOT),
            refresh_ms: 25,
            max_subscribers: umbra_msg::DEFAULT_MAX_SUBSCRIBERS,
        }
    }
}

impl BusSection {
    /// The bus settings clients and the daemon share.
    pub fn bus_config(&self) -> umbra_msg::BusConfig {
        umbra_msg::BusConfig {
            domain: self.domain.clone(),
            root: self.root.clone(),
            max_subscribers: self.max_subscribers,
        }
    }
}

/// `[log]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogSection {
    /// A tracing filter: `error`, `warn`, `info`, `debug`, `trace`, or directives such as
    /// `info,umbrad::gps=debug`. The `RUST_LOG` environment variable overrides it.
    pub level: String,
    /// `text` (human, for a terminal or the journal) or `json` (one object per line).
    pub format: LogFormat,
}

impl Default for LogSection {
    fn default() -> Self {
        Self {
            level: "info".to_string(),
            format: LogFormat::Text,
        }
    }
}

/// Log line format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object per line.
    Json,
}

/// A configuration error, located in its file.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    /// The file.
    pub file: PathBuf,
    /// 1-based line and column, when the error has a place in the file.
    pub position: Option<(usize, usize)>,
    /// What is wrong, naming the key.
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.position {
            Some((line, col)) => {
                write!(f, "{}:{line}:{col}: {}", self.file.display(), self.message)
            }
            None => write!(f, "{}: {}", self.file.display(), self.message),
        }
    }
}

impl std::error::Error for ConfigError {}

impl Config {
    /// Reads, parses and validates a configuration file. What it gives is the daemon's plan:
    /// every value checked, every path resolved, every camera's rig loaded and the sonar's
    /// sensors resolved, so that nothing in it needs checking again when the daemon starts its
    /// devices.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let source = std::fs::read_to_string(path).map_err(|e| ConfigError {
            file: path.to_path_buf(),
            position: None,
            message: format!("cannot read: {e}"),
        })?;
        // Relative paths in the file are relative to the file, wherever the daemon was started.
        let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
        let base = absolute.parent().unwrap_or(Path::new("/"));
        Self::parse(&source, path, base)
    }

    /// Parses and validates configuration text into the same plan as [`Config::load`]; `file`
    /// names it in errors, and relative paths in it are resolved against `base`.
    pub fn parse(source: &str, file: &Path, base: &Path) -> Result<Config, ConfigError> {
        Self::parse_with(source, file, base, true)
    }

    /// Parses and validates the configuration text of a record (see [`crate::record`]): like
    /// [`Config::parse`], but the rigs are not loaded, since a replay takes the laser path's
    /// results from the record and the rig files may not be on this machine. Only a replay
    /// builds such a configuration, and a replay starts no camera: its cameras'
    /// [`CameraSection::rig`] is `None`, which is why the live camera start still checks it.
    pub fn parse_recorded(source: &str, file: &Path) -> Result<Config, ConfigError> {
        let base = file.parent().unwrap_or(Path::new("/"));
        Self::parse_with(source, file, base, false)
    }

    fn parse_with(
        source: &str,
        file: &Path,
        base: &Path,
        load_rigs: bool,
    ) -> Result<Config, ConfigError> {
        let mut config: Config = toml::from_str(source).map_err(|e| ConfigError {
            file: file.to_path_buf(),
            position: e.span().map(|span| line_col(source, span.start)),
            message: e.message().trim().to_string(),
        })?;
        // An invalid value, located at its key in the file.
        let located = |bad: Invalid| ConfigError {
            file: file.to_path_buf(),
            position: locate(source, &bad.key).map(|span| line_col(source, span.start)),
            message: bad.to_string(),
        };
        config.validate().map_err(located)?;
        config.resolve_paths(base);
        if load_rigs {
            crate::laser::config::load_rigs(&mut config.camera)
                .map_err(|e| located(e.within("camera")))?;
        }
        Ok(config)
    }

    fn resolve_paths(&mut self, base: &Path) {
        if let Some(gps) = &mut self.gps {
            for path in [&mut gps.device, &mut gps.replay].into_iter().flatten() {
                if path.is_relative() {
                    *path = base.join(&*path);
                }
            }
        }
        for camera in &mut self.camera {
            let paths = std::iter::once(&mut camera.rig)
                .chain(camera.dir.iter_mut())
                .chain(camera.device.iter_mut())
                .chain(camera.files.iter_mut());
            for path in paths {
                if path.is_relative() {
                    *path = base.join(&*path);
                }
            }
        }
        if let Some(sonar) = &mut self.sonar {
            let bridge = sonar.bridge.as_mut().map(|b| &mut b.port);
            let sensors = sonar.sensors.iter_mut().filter_map(|s| s.port.as_mut());
            for path in bridge.into_iter().chain(sensors) {
                if path.is_relative() {
                    *path = base.join(&*path);
                }
            }
        }
    }

    /// Checks every section (bus, log, gps, sonar, cameras, route, guidance, clock, debug: the first error found is
    /// the one reported), resolving what the sections resolve as they pass (the sonar's
    /// sensors). The error names the key by its full path.
    fn validate(&mut self) -> Result<(), Invalid> {
        self.bus.validate().map_err(|e| e.within("bus"))?;
        self.log.validate().map_err(|e| e.within("log"))?;
        if let Some(gps) = &self.gps {
            gps.validate().map_err(|e| e.within("gps"))?;
        }
        if let Some(sonar) = &mut self.sonar {
            sonar.validate().map_err(|e| e.within("sonar"))?;
        }
        crate::laser::config::validate(&self.camera).map_err(|e| e.within("camera"))?;
        if let Some(route) = &self.route {
            route.validate().map_err(|e| e.within("route"))?;
        }
        if let Some(guidance) = &self.guidance {
            guidance.validate().map_err(|e| e.within("guidance"))?;
        }
        self.fusion.validate().map_err(|e| e.within("fusion"))?;
        self.clock.validate().map_err(|e| e.within("clock"))?;
        self.debug.validate().map_err(|e| e.within("debug"))
    }
}

impl BusSection {
    /// Checks the domain, the subscriber bound, the root and the refresh period. The error names the key within
    /// `[bus]`.
    fn validate(&self) -> Result<(), Invalid> {
        umbra_msg::validate_domain(&self.domain).map_err(|m| Invalid::new(&["domain"], m))?;
        if !(1..=umbra_msg::MAX_SUBSCRIBERS).contains(&self.max_subscribers) {
            return Err(Invalid::new(
                &["max_subscribers"],
                format!(
                    "must be 1 to {}, got {}",
                    umbra_msg::MAX_SUBSCRIBERS,
                    self.max_subscribers
                ),
            ));
        }
        self.bus_config()
            .validate()
            .map_err(|m| Invalid::new(&["root"], m))?;
        if !(1..=10_000).contains(&self.refresh_ms) {
            return Err(Invalid::new(
                &["refresh_ms"],
                "must be between 1 and 10000 ms",
            ));
        }
        Ok(())
    }
}

impl LogSection {
    /// Checks the filter. The error names the key within `[log]`.
    fn validate(&self) -> Result<(), Invalid> {
        if let Err(e) = tracing_subscriber::EnvFilter::try_new(&self.level) {
            return Err(Invalid::new(
                &["level"],
                format!("not a log filter ({e}); use error, warn, info, debug or trace"),
            ));
        }
        Ok(())
    }
}

impl DebugSection {
    /// Checks the fault injection. The error names the key within `[debug]`.
    fn validate(&self) -> Result<(), Invalid> {
        let stall = self.stall_core_after_s;
        if !(stall.is_finite() && (0.0..=86_400.0).contains(&stall)) {
            return Err(Invalid::new(
                &["stall_core_after_s"],
                "must be between 0 (off) and 86400 s",
            ));
        }
        Ok(())
    }
}

/// 1-based line and column (in characters) of a byte offset.
fn line_col(source: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(source.len());
    let before = &source[..offset];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let col = source[line_start..offset].chars().count() + 1;
    (line, col)
}

/// The span of the value at `key` in the document, or of the deepest table on the way that
/// exists (so that "missing key" errors point at the table that lacks it). A numeric part
/// after an array of tables (`sonar.sensors.2.id`) steps into that element.
fn locate(source: &str, key: &[String]) -> Option<Range<usize>> {
    use toml::de::{DeTable, DeValue};
    let doc = DeTable::parse(source).ok()?;
    let mut table = doc.get_ref();
    let mut found: Option<Range<usize>> = None;
    let mut parts = key.iter().peekable();
    while let Some(part) = parts.next() {
        let Some((k, v)) = table.iter().find(|(k, _)| k.get_ref().as_ref() == part) else {
            break;
        };
        let mut value = v;
        // `[[sonar.sensors]]`: the next part is the element's index.
        if let DeValue::Array(items) = value.get_ref() {
            let element = parts
                .peek()
                .and_then(|p| p.parse::<usize>().ok())
                .and_then(|i| items.get(i));
            if let Some(element) = element {
                parts.next();
                value = element;
            }
        }
        let last = parts.peek().is_none();
        // A key's position is more useful than its value's for tables (`[gps]` header); an
        // element of an array of tables has no key of its own, so its value's span stands in.
        found = Some(if last || !std::ptr::eq(value, v) {
            value.span()
        } else {
            k.span()
        });
        match value.get_ref() {
            DeValue::Table(t) => table = t,
            _ => break,
        }
    }
    found
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::Mount;
    use crate::laser::config::default_camera_fps;

    fn parse(src: &str) -> Result<Config, ConfigError> {
        Config::parse(src, Path::new("t.toml"), Path::new("/etc/umbra"))
    }

    #[test]
    fn empty_file_is_all_defaults() {
        assert_eq!(parse("").unwrap(), Config::default());
    }

    #[test]
    fn unknown_key_is_located() {
        let e = parse("[bus]\ndomain = \"x\"\ndomian = \"y\"\n").unwrap_err();
        assert_eq!(e.position, Some((3, 1)), "{e}");
        assert!(e.message.contains("unknown field `domian`"), "{e}");
        assert!(e.to_string().starts_with("t.toml:3:1: "), "{e}");
    }

    #[test]
    fn wrong_type_is_located() {
        let e = parse("[gps]\ndevice = \"/dev/ttyUSB0\"\nbaud = \"fast\"\n").unwrap_err();
        assert_eq!(e.position, Some((3, 8)), "{e}");
        assert!(e.message.contains("invalid type"), "{e}");
    }

    #[test]
    fn missing_device_points_at_the_gps_table() {
        let e = parse("[bus]\n\n[gps]\nbaud = 9600\n").unwrap_err();
        assert_eq!(e.position, Some((3, 1)), "{e}");
        assert!(e.message.starts_with("gps: missing key `device`"), "{e}");
    }

    #[test]
    fn invalid_values_are_located_by_key() {
        let e = parse("[gps]\ndevice = \"/dev/x\"\nbaud = 4801\n").unwrap_err();
        assert_eq!(e.position, Some((3, 8)), "{e}");
        assert!(e.message.starts_with("gps.baud: 4801 is not"), "{e}");

        let e = parse("[bus]\ndomain = \"a/b\"\n").unwrap_err();
        assert!(e.message.contains("contains '/'"), "{e}");

        // A 49-byte root + "/umbra-demo_" + 39 digits + ".event" = 106 bytes fits; 108 do not.
        let fits = format!("/{}", "r".repeat(48));
        let root = |r: &str| format!("[bus]\ndomain = \"umbra-demo\"\nroot = \"{r}\"\n");
        assert!(parse(&root(&fits)).is_ok());
        let e = parse(&root(&format!("{fits}rr"))).unwrap_err();
        assert!(e.message.contains("by 1 bytes"), "{e}");
        assert!(e.message.starts_with("bus.root:"), "{e}");
        assert_eq!(e.position, Some((3, 8)), "{e}");

        let e = parse("[log]\nlevel = \"info,,=x[\"\n").unwrap_err();
        assert!(e.message.starts_with("log.level:"), "{e}");
        assert_eq!(e.position, Some((2, 9)), "{e}");

        let e = parse("[gps]\ndevice = \"/dev/x\"\nreplay = \"a.log\"\n").unwrap_err();
        assert!(e.message.contains("exclude each other"), "{e}");
        assert_eq!(e.position, Some((3, 10)), "{e}");
    }

    #[test]
    fn relative_paths_resolve_against_the_config_directory() {
        let c = parse("[gps]\nreplay = \"logs/a.log\"\n").unwrap();
        let gps = c.gps.unwrap();
        assert_eq!(gps.replay, Some(PathBuf::from("/etc/umbra/logs/a.log")));
        assert_eq!(gps.device, None);
        assert_eq!(gps.baud, 4800);
    }

    const SONAR: &str = r#"
[sonar]
sequencing = "free_running"
cycle_ms = 100
footprint = { length_m = 0.6, width_m = 0.4 }

[[sonar.sensors]]
id = 0
name = "left"
model = "lv_maxsonar_ez"
port = "dev/sonar-left"
mount = { x_m = 0.3, y_m = 0.1, yaw_deg = 45, beam_width_deg = 30 }

[[sonar.sensors]]
id = 1
name = "right"
model = "lv_maxsonar_ez"
port = "/dev/sonar-right"
mount = { x_m = 0.3, y_m = -0.1, yaw_deg = -45, beam_width_deg = 30 }
"#;

    #[test]
    fn sonar_section_parses_and_resolves_ports() {
        let c = parse(SONAR).unwrap();
        let sonar = c.sonar.unwrap();
        assert_eq!(sonar.cycle_ms, 100);
        // Part of the plan: the sensors come resolved.
        let ids: Vec<u8> = sonar.sensor_specs().iter().map(|s| s.id).collect();
        assert_eq!(ids, [0, 1]);
        let ports: Vec<_> = sonar.sensors.iter().map(|s| s.port.clone()).collect();
        assert_eq!(
            ports,
            [
                Some(PathBuf::from("/etc/umbra/dev/sonar-left")),
                Some(PathBuf::from("/dev/sonar-right"))
            ]
        );
        let chained = SONAR
            .replace(
                "\"free_running\"",
                "\"commanded\"\nbridge = { port = \"bridge\" }",
            )
            .replace("port = \"dev/sonar-left\"\n", "")
            .replace("port = \"/dev/sonar-right\"\n", "")
            .replace("cycle_ms = 100", "cycle_ms = 250");
        let bridge = parse(&chained).unwrap().sonar.unwrap().bridge.unwrap();
        assert_eq!(bridge.port, PathBuf::from("/etc/umbra/bridge"));
    }

    #[test]
    fn sonar_errors_are_located_inside_arrays_of_tables() {
        // The second sensor (`id` on line 15) repeats id 0.
        let e = parse(&SONAR.replace("id = 1", "id = 0")).unwrap_err();
        assert!(
            e.message
                .starts_with("sonar.sensors.1.id: id 0 is already used"),
            "{e}"
        );
        assert_eq!(e.position, Some((15, 6)), "{e}");
        // A mount value inside an inline table of the first sensor.
        let e = parse(&SONAR.replace("x_m = 0.3, y_m = 0.1", "x_m = 3.0, y_m = 0.1")).unwrap_err();
        assert!(e.message.starts_with("sonar.sensors.0.mount.x_m:"), "{e}");
        assert_eq!(e.position, Some((12, 17)), "{e}");
        // A key of the section itself.
        let e = parse(&SONAR.replace("cycle_ms = 100", "cycle_ms = 0")).unwrap_err();
        assert!(e.message.starts_with("sonar.cycle_ms:"), "{e}");
        assert_eq!(e.position, Some((4, 12)), "{e}");
    }

    #[test]
    fn reference_file_equals_the_defaults() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
        let c = Config::load(&dir.join("umbrad.toml")).unwrap();
        assert_eq!(c.bus, BusSection::default());
        assert_eq!(c.log, LogSection::default());
        assert_eq!(c.debug, DebugSection::default());
        assert_eq!(c.gps, Some(GpsSection::with_device(DEFAULT_GPS_DEVICE)));
        // Every key of every section is spelled out in the file (none left to a default).
        let text = std::fs::read_to_string(dir.join("umbrad.toml")).unwrap();
        assert_eq!(c.route, Some(RouteSection::default()));
        assert_eq!(c.guidance, Some(GuidanceSection::default()));
        let defaults = Config {
            gps: Some(GpsSection::with_device(DEFAULT_GPS_DEVICE)),
            route: Some(RouteSection::default()),
            guidance: Some(GuidanceSection::default()),
            ..Config::default()
        };
        let table = toml::Table::try_from(&defaults).unwrap();
        for (section, value) in &table {
            let keys = keys_of(value, section);
            for key in keys {
                let leaf = key.rsplit('.').next().unwrap();
                assert!(
                    text.lines()
                        .any(|l| l.trim_start().starts_with(&format!("{leaf} = "))),
                    "config/umbrad.toml does not document {key}"
                );
            }
        }
    }

    /// A commented-out example block of the reference config, uncommented.
    fn uncommented(block: &str) -> String {
        block
            .lines()
            .map(|l| {
                l.strip_prefix("# ")
                    .unwrap_or(if l == "#" { "" } else { l })
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    #[test]
    fn reference_sonar_example_is_valid_and_spells_out_the_defaults() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
        let text = std::fs::read_to_string(dir.join("umbrad.toml")).unwrap();
        let start = text.find("# [sonar]\n").expect("commented [sonar] example");
        let end = text.find("\n[route]").unwrap();
        let example = uncommented(&text[start..end]);
        let sonar = parse(&example).unwrap().sonar.expect("[sonar]");
        assert_eq!(sonar.obstacle, crate::sonar::ObstacleConfig::default());
        assert_eq!(sonar.cycle_ms, 250);
        assert_eq!((sonar.reconnect_min_s, sonar.reconnect_max_s), (0.25, 5.0));
        let bridge = sonar.bridge.as_ref().unwrap();
        assert_eq!(
            (bridge.name.as_str(), bridge.baud),
            ("sonar-bridge", 115_200)
        );
        assert_eq!(sonar.sensors.len(), 4);
        // Every key of the section appears, none left to a default.
        let table = toml::Table::try_from(&sonar).unwrap();
        for (section, value) in &table {
            for key in keys_of(value, section) {
                let leaf = key.rsplit('.').next().unwrap();
                assert!(
                    example.contains(&format!("{leaf} = ")),
                    "the [sonar] example does not show {key}"
                );
            }
        }
    }

    fn keys_of(value: &toml::Value, prefix: &str) -> Vec<String> {
        match value {
            toml::Value::Table(t) => t
                .iter()
                .flat_map(|(k, v)| keys_of(v, &format!("{prefix}.{k}")))
                .collect(),
            // An array of tables (`[[sonar.sensors]]`): the keys of its elements.
            toml::Value::Array(items)
                if !items.is_empty() && items.iter().all(|v| v.is_table()) =>
            {
                items.iter().flat_map(|v| keys_of(v, prefix)).collect()
            }
            _ => vec![prefix.to_string()],
        }
    }

    fn laser_data() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/laser")
    }

    fn parse_in_laser_data(src: &str) -> Result<Config, ConfigError> {
        Config::parse(src, Path::new("t.toml"), &laser_data())
    }

    const CAMERAS: &str = r#"
[[camera]]
id = 0
name = "front"
rig = "rig-640x360.toml"
source = "files"
files = ["plane-2m.png", "plane-4m.pgm"]
fps = 5.0
mount = { x_m = 0.4, z_m = 0.3, pitch_deg = -10.0 }

[[camera]]
id = 7
name = "up"
rig = "rig-640x360.toml"
source = "bus"
"#;

    #[test]
    fn cameras_parse_resolve_and_load_their_rigs() {
        let c = parse_in_laser_data(CAMERAS).unwrap();
        assert_eq!(c.camera.len(), 2);
        let front = &c.camera[0];
        assert_eq!(front.source, CameraSource::Files);
        assert_eq!(front.rig, laser_data().join("rig-640x360.toml"));
        assert_eq!(
            front.files,
            [
                laser_data().join("plane-2m.png"),
                laser_data().join("plane-4m.pgm")
            ]
        );
        assert_eq!(front.fps, 5.0);
        assert_eq!(
            front.mount,
            Mount {
                x_m: 0.4,
                z_m: 0.3,
                pitch_deg: -10.0,
                ..Mount::default()
            }
        );
        let rig = front.rig().expect("rig loaded");
        assert_eq!((rig.camera.width, rig.camera.height), (640, 360));
        let up = &c.camera[1];
        assert_eq!((up.id, up.source, up.fps), (7, CameraSource::Bus, 10.0));
        assert!(up.files.is_empty() && up.dir.is_none() && up.rig().is_some());
    }

    #[test]
    fn a_recorded_config_is_validated_but_loads_no_rig() {
        let file = laser_data().join("recorded.toml");
        let c = Config::parse_recorded(&format!("{CAMERAS}{SONAR}"), &file).unwrap();
        assert_eq!(c.camera[0].rig, laser_data().join("rig-640x360.toml"));
        assert!(c.camera.iter().all(|camera| camera.rig().is_none()));
        assert_eq!(c.sonar.unwrap().sensor_specs().len(), 2);
        let e = Config::parse_recorded(&CAMERAS.replace("fps = 5.0", "fps = 0.0"), &file);
        assert_eq!(e.unwrap_err().position, Some((8, 7)));
    }

    #[test]
    fn camera_errors_are_located_by_key() {
        let e = parse_in_laser_data(&CAMERAS.replace("id = 7", "id = 0")).unwrap_err();
        assert_eq!(e.position, Some((12, 6)), "{e}");
        assert!(
            e.message.starts_with("camera.1.id: id 0 is already used"),
            "{e}"
        );

        let e = parse_in_laser_data(&CAMERAS.replace("fps = 5.0", "fps = 0.0")).unwrap_err();
        assert_eq!(e.position, Some((8, 7)), "{e}");
        assert!(e.message.starts_with("camera.0.fps:"), "{e}");

        let e = parse_in_laser_data(&CAMERAS.replace("pitch_deg = -10.0", "pitch_deg = 200.0"))
            .unwrap_err();
        assert!(e.message.starts_with("camera.0.mount.pitch_deg:"), "{e}");

        let e = parse_in_laser_data(&CAMERAS.replace("source = \"bus\"", "source = \"usb\""))
            .unwrap_err();
        assert_eq!(e.position, Some((15, 10)), "{e}");

        let only_files = CAMERAS.replace("files = [\"plane-2m.png\", \"plane-4m.pgm\"]\n", "");
        let e = parse_in_laser_data(&only_files).unwrap_err();
        assert_eq!(e.position, Some((2, 1)), "{e}");
        assert!(e.message.contains("needs `files`"), "{e}");

        let both = CAMERAS.replace("fps = 5.0", "fps = 5.0\ndir = \".\"");
        let e = parse_in_laser_data(&both).unwrap_err();
        assert!(e.message.contains("exclude each other"), "{e}");

        let bus_files = format!("{CAMERAS}files = [\"a.png\"]\n");
        let e = parse_in_laser_data(&bus_files).unwrap_err();
        assert!(e.message.starts_with("camera.1.files: only for"), "{e}");

        let bus_pulsed = format!("{CAMERAS}pulsed = true\n");
        let e = parse_in_laser_data(&bus_pulsed).unwrap_err();
        assert!(
            e.message
                .starts_with("camera.1.pulsed: not for source \"bus\""),
            "{e}"
        );

        let bus_device = format!("{CAMERAS}device = \"/dev/video0\"\n");
        let e = parse_in_laser_data(&bus_device).unwrap_err();
        assert_eq!(
            e.message,
            "camera.1.device: only for source \"v4l2\" (this camera's source is \"bus\")"
        );
        assert_eq!(e.position, Some((16, 10)), "{e}");
    }

    const OBSERVER: &str = r#"
[[camera]]
id = 3
name = "observer"
rig = "observer-640x360.toml"
source = "bus"
observes = 0
"#;

    #[test]
    fn an_observing_camera_names_the_camera_it_sees() {
        let c = parse_in_laser_data(&format!("{CAMERAS}{OBSERVER}")).unwrap();
        let observer = &c.camera[2];
        assert_eq!(observer.observes, Some(0));
        assert!(observer.rig().unwrap().beams.is_empty());
        // Half the observed camera's frame period (5 fps) by default.
        assert_eq!(observer.observe_window_ns(&c.camera[0]), 100_000_000);
        let set = format!("{CAMERAS}{OBSERVER}observe_window_ms = 30.0\n");
        let c = parse_in_laser_data(&set).unwrap();
        assert_eq!(c.camera[2].observe_window_ns(&c.camera[0]), 30_000_000);
    }

    #[test]
    fn observing_camera_errors_name_the_key() {
        let bad = |text: String| parse_in_laser_data(&text).unwrap_err().message;
        let e = bad(format!(
            "{CAMERAS}{}",
            OBSERVER.replace("observes = 0", "observes = 3")
        ));
        assert_eq!(e, "camera.2.observes: a camera cannot observe itself");
        let e = bad(format!(
            "{CAMERAS}{}",
            OBSERVER.replace("observes = 0", "observes = 9")
        ));
        assert_eq!(e, "camera.2.observes: no camera has id 9");
        let chained = OBSERVER
            .replace("id = 3", "id = 4")
            .replace("\"observer\"", "\"second\"")
            .replace("observes = 0", "observes = 3");
        let e = bad(format!("{CAMERAS}{OBSERVER}{chained}"));
        assert_eq!(
            e,
            "camera.3.observes: camera 3 observes another itself: it has no lasers to see"
        );
        let e = bad(format!("{CAMERAS}observe_window_ms = 10.0\n"));
        assert_eq!(
            e,
            "camera.1.observe_window_ms: only for a camera that `observes` another"
        );
        let e = bad(format!("{CAMERAS}{OBSERVER}observe_window_ms = 0.0\n"));
        assert!(
            e.starts_with("camera.2.observe_window_ms: must be > 0"),
            "{e}"
        );
        // An observer's rig has no lasers; a camera without `observes` needs them.
        let e = bad(format!(
            "{CAMERAS}{}",
            OBSERVER.replace("observer-640x360.toml", "rig-640x360.toml")
        ));
        assert!(e.starts_with("camera.2.rig: "), "{e}");
        assert!(e.contains("an observing camera's rig has no lasers"), "{e}");
        let e = bad(CAMERAS.replace(
            "rig = \"rig-640x360.toml\"\nsource = \"bus\"",
            "rig = \"observer-640x360.toml\"\nsource = \"bus\"",
        ));
        assert!(e.starts_with("camera.1.rig: "), "{e}");
        assert!(e.contains("set `observes`"), "{e}");
    }

    #[test]
    fn v4l2_cameras_need_a_device_and_take_a_pixel_format() {
        let v4l2 = CAMERAS.replace("source = \"bus\"", "source = \"v4l2\"");
        let e = parse_in_laser_data(&v4l2).unwrap_err();
        assert!(
            e.message
                .starts_with("camera.1: source \"v4l2\" needs `device`"),
            "{e}"
        );
        let c = parse_in_laser_data(&format!(
            "{v4l2}device = \"/dev/v4l/by-id/cam-video-index0\"\npixel_format = \"YUYV\"\n"
        ))
        .unwrap();
        let up = &c.camera[1];
        assert_eq!(up.source, CameraSource::V4l2);
        assert_eq!(
            up.device.as_deref(),
            Some(Path::new("/dev/v4l/by-id/cam-video-index0"))
        );
        assert_eq!(up.pixel_format, Some(PixelFormatChoice::Yuyv));
        assert_eq!(up.fps, 10.0);
        let e = parse_in_laser_data(&format!(
            "{v4l2}device = \"/dev/video0\"\npixel_format = \"RGB3\"\n"
        ))
        .unwrap_err();
        assert_eq!(e.position, Some((17, 16)), "{e}");
        assert!(e.message.contains("auto"), "{e}");
        let e = parse_in_laser_data(&format!(
            "{v4l2}device = \"/dev/video0\"\nfiles = [\"a.png\"]\n"
        ))
        .unwrap_err();
        assert!(
            e.message
                .starts_with("camera.1.files: only for source \"files\""),
            "{e}"
        );
    }

    #[test]
    fn a_broken_rig_is_reported_at_the_rig_key_with_its_own_error() {
        let e = parse_in_laser_data(&CAMERAS.replace(
            "rig = \"rig-640x360.toml\"\nsource = \"bus\"",
            "rig = \"no-such-rig.toml\"\nsource = \"bus\"",
        ))
        .unwrap_err();
        assert_eq!(e.position, Some((14, 7)), "{e}");
        assert!(e.message.starts_with("camera.1.rig: "), "{e}");
        assert!(e.message.contains("no-such-rig.toml"), "{e}");

        let dir = std::env::temp_dir().join(format!("umbrad-rig-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = std::fs::read_to_string(laser_data().join("rig-640x360.toml")).unwrap();
        std::fs::write(
            dir.join("bad.toml"),
            good.replace("fx = 700.0", "fx = -1.0"),
        )
        .unwrap();
        let src = "[[camera]]\nid = 1\nname = \"c\"\nrig = \"bad.toml\"\nsource = \"bus\"\n";
        let e = Config::parse(src, Path::new("t.toml"), &dir).unwrap_err();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(e.position, Some((4, 7)), "{e}");
        assert!(e.message.starts_with("camera.0.rig: "), "{e}");
        assert!(e.message.contains("fx"), "{e}");
    }

    #[test]
    fn reference_camera_example_is_valid_and_spells_out_the_defaults() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
        let text = std::fs::read_to_string(dir.join("umbrad.toml")).unwrap();
        let start = text
            .find("# [[camera]]\n")
            .expect("commented [[camera]] example");
        let end = start + text[start..].find("\n# [sonar]:").unwrap();
        let example = uncommented(&text[start..end]);
        let c = Config::parse(&example, Path::new("umbrad.toml"), &dir).unwrap();
        assert_eq!(c.camera.len(), 4);
        assert_eq!(c.camera[3].observes, Some(0));
        assert_eq!(c.camera[0].fps, default_camera_fps());
        assert_eq!(c.camera[0].source, CameraSource::V4l2);
        assert_eq!(c.camera[0].pixel_format, Some(PixelFormatChoice::Auto));
        assert_eq!(c.camera[1].mount, Mount::default());
        assert_eq!(c.camera[2].source, CameraSource::Files);
        for camera in &c.camera {
            let table = toml::Table::try_from(camera).unwrap();
            for key in keys_of(&toml::Value::Table(table), "camera") {
                let leaf = key.rsplit('.').next().unwrap();
                assert!(
                    example.contains(&format!("{leaf} = ")),
                    "the [[camera]] example does not show {key}"
                );
            }
        }
        for key in [
            "files",
            "dir",
            "observes",
            "observe_window_ms",
            "x_m",
            "y_m",
            "z_m",
            "roll_deg",
            "pitch_deg",
            "yaw_deg",
        ] {
            assert!(example.contains(&format!("{key} = ")), "{key}");
        }
    }

    #[test]
    fn demo_config_replays_a_shipped_log() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
        let c = Config::load(&dir.join("demo.toml")).unwrap();
        let GpsSource::Replay(file) = c.gps.unwrap().source() else {
            panic!("demo must replay");
        };
        assert!(file.is_file(), "{} missing", file.display());
        assert_eq!(c.bus.domain, "umbra-demo");
    }

    #[test]
    fn line_col_counts_characters() {
        let src = "a\néé = 1\n";
        assert_eq!(line_col(src, 0), (1, 1));
        assert_eq!(line_col(src, 2), (2, 1));
        assert_eq!(line_col(src, 6), (2, 3));
    }
}
