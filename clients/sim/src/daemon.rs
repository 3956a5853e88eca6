//! The daemon under simulation: the configuration generated for it (its serial ports are the
//! simulator's ptys, its bus a domain of its own) and the process itself.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use toml::{Table, Value};
use umbrad::sim_api::config::{CameraSection, Datum};

/// One waypoint of the daemon's `[[route.waypoint]]`.
#[derive(Debug, Clone, PartialEq)]
pub struct RouteWaypoint {
    /// Its name (may be empty).
    pub name: String,
    /// Degrees.
    pub lat_deg: f64,
    /// Degrees.
    pub lon_deg: f64,
    /// Arrival radius, m; `None`: the daemon's default.
    pub radius_m: Option<f64>,
}

/// How well the generated structure map knows each surface, m: the world is built from the
/// same numbers, so only their rounding is unknown.
pub const MAP_SIGMA_M: f64 = 0.005;

/// The daemon's `[fusion]` frame and structure map.
#[derive(Debug, Clone, PartialEq)]
pub struct FusionMap {
    /// The datum.
    pub datum: Datum,
    /// Each surface: its name, corners (ENU m of the datum) and, for a one-sided face, the
    /// direction out of its front.
    pub surfaces: Vec<MapSurface>,
    /// The compass's noise, degrees (1 sigma), when the robot has one: the daemon's
    /// `compass_sigma_deg`, as a user sets it from the compass's datasheet.
    pub compass_sigma_deg: Option<f64>,
    /// The wheels' slip, m per √m rolled: the daemon's `odometry_slip_sigma`.
    pub odometry_slip_sigma: f64,
    /// The gyros' errors, when the robot has an IMU: the daemon's `gyro_noise_dps`,
    /// `gyro_bias_sigma_dps` and `gyro_bias_walk_dps`, as a user sets them from the IMU's
    /// datasheet.
    pub gyro: Option<crate::robot::ImuParams>,
}

/// The smallest compass noise the daemon is told, degrees: it takes no perfect compass.
const MIN_COMPASS_SIGMA_DEG: f64 = 0.1;
/// The smallest gyro noise the daemon is told, degrees/s: it takes no perfect gyro either.
const MIN_GYRO_NOISE_DPS: f64 = 0.01;

/// One surface of the daemon's structure map.
#[derive(Debug, Clone, PartialEq)]
pub struct MapSurface {
    /// Its name.
    pub name: String,
    /// Its corners, ENU m.
    pub corners: Vec<[f64; 3]>,
    /// Out of its front, for a one-sided face.
    pub facing: Option<[f64; 3]>,
}

/// What the generated configuration says.
#[derive(Debug, Clone)]
pub struct DaemonSetup {
    /// The bus domain.
    pub domain: String,
    /// iceoryx2's root directory.
    pub root: PathBuf,
    /// The GPS receiver's port (the link to its pty) and baud rate.
    pub gps: Option<(PathBuf, u32)>,
    /// The `[sonar]` section's text, when the robot has sonars.
    pub sonar_toml: Option<String>,
    /// The `[[camera]]` sections: the simulator's cameras, each publishing on `frames`.
    pub cameras: Vec<CameraSection>,
    /// The route.
    pub route: Vec<RouteWaypoint>,
    /// `[fusion]`: the local frame and the structure map.
    pub fusion: Option<FusionMap>,
    /// The scenario's own settings for the daemon, laid over the generated ones key by key.
    pub overrides: Table,
}

impl DaemonSetup {
    /// The configuration file's text.
    pub fn config_toml(&self) -> Result<String> {
        let mut root = Table::new();
        let mut bus = Table::new();
        bus.insert("domain".into(), self.domain.clone().into());
        bus.insert("root".into(), path_value(&self.root)?);
        root.insert("bus".into(), bus.into());
        let mut log = Table::new();
        log.insert("level".into(), "warn".into());
        root.insert("log".into(), log.into());
        if let Some((device, baud)) = &self.gps {
            let mut gps = Table::new();
            gps.insert("device".into(), path_value(device)?);
            gps.insert("baud".into(), i64::from(*baud).into());
            // A pulled-out receiver comes back within a quarter second of its replugging.
            gps.insert("reconnect_max_s".into(), 0.5.into());
            root.insert("gps".into(), gps.into());
        }
        if let Some(sonar) = &self.sonar_toml {
            let parsed: Table = toml::from_str(sonar).context("the generated [sonar] section")?;
            for (k, v) in parsed {
                root.insert(k, v);
            }
        }
        if !self.cameras.is_empty() {
            let cameras = self
                .cameras
                .iter()
                .map(Value::try_from)
                .collect::<Result<Vec<Value>, _>>()
                .context("the generated [[camera]] sections")?;
            root.insert("camera".into(), Value::Array(cameras));
        }
        let waypoints: Vec<Value> = self
            .route
            .iter()
            .map(|w| {
                let mut t = Table::new();
                if !w.name.is_empty() {
                    t.insert("name".into(), w.name.clone().into());
                }
                t.insert("lat".into(), w.lat_deg.into());
                t.insert("lon".into(), w.lon_deg.into());
                if let Some(r) = w.radius_m {
                    t.insert("radius_m".into(), r.into());
                }
                Value::Table(t)
            })
            .collect();
        let mut route = Table::new();
        route.insert("waypoint".into(), Value::Array(waypoints));
        root.insert("route".into(), route.into());
        root.entry("guidance")
            .or_insert_with(|| Table::new().into());
        if let Some(f) = &self.fusion {
            let mut fusion = Table::new();
            let datum = Value::try_from(f.datum).context("the generated [fusion] datum")?;
            fusion.insert("datum".into(), datum);
            // The sensors' specifications, as a user would give them.
            if let Some(sigma) = f.compass_sigma_deg {
                fusion.insert(
                    "compass_sigma_deg".into(),
                    sigma.max(MIN_COMPASS_SIGMA_DEG).into(),
                );
            }
            fusion.insert("odometry_slip_sigma".into(), f.odometry_slip_sigma.into());
            if let Some(g) = &f.gyro {
                fusion.insert(
                    "gyro_noise_dps".into(),
                    g.gyro_noise_dps.max(MIN_GYRO_NOISE_DPS).into(),
                );
                fusion.insert("gyro_bias_sigma_dps".into(), g.gyro_bias_dps.into());
                fusion.insert("gyro_bias_walk_dps".into(), g.gyro_bias_walk_dps.into());
            }
            let surfaces = &f.surfaces;
            let surfaces: Vec<Value> = surfaces
                .iter()
                .map(|s| {
                    let mut t = Table::new();
                    t.insert("name".into(), s.name.clone().into());
                    let point = |c: &[f64; 3]| Value::Array(c.iter().map(|&v| v.into()).collect());
                    let corners: Vec<Value> = s.corners.iter().map(point).collect();
                    t.insert("polygon".into(), Value::Array(corners));
                    // The scenario's geometry is the map: exact to its numbers.
                    t.insert("sigma_m".into(), MAP_SIGMA_M.into());
                    if let Some(f) = &s.facing {
                        t.insert("facing".into(), point(f));
                    }
                    Value::Table(t)
                })
                .collect();
            if !surfaces.is_empty() {
                fusion.insert("surface".into(), Value::Array(surfaces));
            }
            root.insert("fusion".into(), fusion.into());
        }
        merge(&mut root, &self.overrides);
        Ok(toml::to_string(&root)?)
    }
}

fn path_value(p: &Path) -> Result<Value> {
    match p.to_str() {
        Some(s) => Ok(s.into()),
        None => bail!("{} is not UTF-8", p.display()),
    }
}

/// Lays `over` onto `base`: tables merge key by key, anything else replaces.
pub fn merge(base: &mut Table, over: &Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(Value::Table(b)), Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// The running daemon.
pub struct Daemon {
    child: Child,
    log: PathBuf,
}

impl Daemon {
    /// Starts `binary --config CONFIG` (with `--record RECORD`: recording its inputs there),
    /// its log going to `log`.
    pub fn start(binary: &Path, config: &Path, log: &Path, record: Option<&Path>) -> Result<Self> {
        let out = File::create(log).with_context(|| format!("creating {}", log.display()))?;
        use std::os::unix::process::CommandExt;
        let mut command = Command::new(binary);
        // Its own process group: a Ctrl-C at the terminal reaches the simulator, which ends
        // the run and stops the daemon itself.
        command.process_group(0).arg("--config").arg(config);
        if let Some(record) = record {
            command.arg("--record").arg(record);
        }
        let child = command
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(out)
            .spawn()
            .with_context(|| format!("starting {}", binary.display()))?;
        Ok(Self {
            child,
            log: log.to_path_buf(),
        })
    }

    /// Whether it still runs; its exit status when it has ended.
    pub fn exited(&mut self) -> Option<std::process::ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// The last `lines` lines of its log.
    pub fn log_tail(&self, lines: usize) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let all: Vec<&str> = text.lines().collect();
        all[all.len().saturating_sub(lines)..].join("\n")
    }

    /// Stops it as systemd would (SIGTERM, then SIGKILL after `grace`); its exit status.
    pub fn stop(&mut self, grace: Duration) -> Option<std::process::ExitStatus> {
        if let Some(status) = self.exited() {
            return Some(status);
        }
        if let Ok(pid) = libc::pid_t::try_from(self.child.id()) {
            // SAFETY: kill with a signal number on our own child's pid.
            unsafe { libc::kill(pid, libc::SIGTERM) };
        }
        let until = Instant::now() + grace;
        while Instant::now() < until {
            if let Some(status) = self.exited() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        self.child.wait().ok()
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        self.stop(Duration::from_secs(3));
    }
}

/// The daemon binary to run: `explicit`, else `umbrad` beside this program, else on `PATH`.
pub fn find_binary(explicit: Option<&Path>) -> Result<PathBuf> {
    if let Some(p) = explicit {
        if p.is_file() {
            return Ok(p.to_path_buf());
        }
        bail!("--daemon {}: no such file", p.display());
    }
    if let Ok(me) = std::env::current_exe() {
        if let Some(dir) = me.parent() {
            for candidate in [dir.join("umbrad"), dir.join("../umbrad")] {
                if candidate.is_file() {
                    return Ok(candidate);
                }
            }
        }
    }
    if let Some(paths) = std::env::var_os("PATH") {
        for dir in std::env::split_paths(&paths) {
            let candidate = dir.join("umbrad");
            if candidate.is_file() {
                return Ok(candidate);
            }
        }
    }
    bail!("no umbrad beside umbra-sim or on PATH: build it (cargo build -p umbrad) or pass --daemon PATH")
}

#[cfg(test)]
mod tests {
    use umbrad::sim_api::body::Mount;
    use umbrad::sim_api::config::{CameraSource, Config};

    use super::*;

    #[test]
    fn the_generated_config_is_one_the_daemon_accepts() {
        let mut overrides = Table::new();
        let mut guidance = Table::new();
        guidance.insert("cruise_speed_mps".into(), 1.2.into());
        overrides.insert("guidance".into(), guidance.into());
        let mut gate = Table::new();
        gate.insert("settle_s".into(), 2.0.into());
        let mut gps = Table::new();
        gps.insert("gate".into(), gate.into());
        overrides.insert("gps".into(), gps.into());
        let setup = DaemonSetup {
            domain: "umbra-sim-test".into(),
            root: PathBuf::from("/tmp/iceoryx2"),
            gps: Some((PathBuf::from("/tmp/umbra-sim/gps.tty"), 38400)),
            sonar_toml: None,
            fusion: Some(FusionMap {
                datum: Datum {
                    lat: 51.5,
                    lon: -0.1,
                    alt_m: 40.0,
                },
                surfaces: vec![MapSurface {
                    name: "deck".into(),
                    corners: vec![[-6.0, 100.0, 5.5], [6.0, 100.0, 5.5], [6.0, 160.0, 5.5]],
                    facing: Some([0.0, 0.0, -1.0]),
                }],
                // A perfect compass is told as the daemon's floor.
                compass_sigma_deg: Some(0.0),
                odometry_slip_sigma: 0.03,
                // A perfect gyro likewise.
                gyro: Some(crate::robot::ImuParams {
                    gyro_noise_dps: 0.0,
                    gyro_bias_dps: 0.3,
                    gyro_bias_walk_dps: 0.004,
                }),
            }),
            cameras: vec![CameraSection {
                id: 0,
                name: "up".into(),
                rig: Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("../../config/rigs/example-5beam.toml"),
                source: CameraSource::Bus,
                files: Vec::new(),
                dir: None,
                device: None,
                pixel_format: None,
                fps: 10.0,
                pulsed: false,
                mount: Mount {
                    z_m: 0.4,
                    pitch_deg: -90.0,
                    ..Default::default()
                },
                observes: None,
                observe_window_ms: None,
                loaded_rig: None,
            }],
            route: vec![
                RouteWaypoint {
                    name: "A".into(),
                    lat_deg: 52.0,
                    lon_deg: 4.0,
                    radius_m: Some(3.0),
                },
                RouteWaypoint {
                    name: String::new(),
                    lat_deg: 52.001,
                    lon_deg: 4.0,
                    radius_m: None,
                },
            ],
            overrides,
        };
        let text = setup.config_toml().unwrap();
        let config = Config::parse(&text, Path::new("/tmp/sim.toml"), Path::new("/tmp"))
            .unwrap_or_else(|e| panic!("{e}\n{text}"));
        let gps = config.gps.as_ref().unwrap();
        assert_eq!(gps.baud, 38400);
        assert_eq!(gps.gate.settle_s, 2.0);
        assert_eq!(gps.reconnect_max_s, 0.5);
        assert_eq!(config.fusion.surface.len(), 1);
        assert_eq!(config.fusion.surface[0].polygon[2], [6.0, 160.0, 5.5]);
        assert_eq!(config.fusion.surface[0].facing, Some([0.0, 0.0, -1.0]));
        assert_eq!(config.fusion.datum.map(|d| d.alt_m), Some(40.0));
        assert_eq!(config.fusion.compass_sigma_deg, 0.1);
        assert_eq!(config.fusion.odometry_slip_sigma, 0.03);
        assert_eq!(config.fusion.gyro_noise_dps, 0.01);
        assert_eq!(config.fusion.gyro_bias_sigma_dps, 0.3);
        assert_eq!(config.fusion.gyro_bias_walk_dps, 0.004);
        let (route, guidance) = config.navigation().unwrap();
        assert_eq!(route.waypoint.len(), 2);
        assert_eq!(route.waypoint[0].radius_m, Some(3.0));
        assert_eq!(guidance.cruise_speed_mps, 1.2);
        assert_eq!(config.bus.domain, "umbra-sim-test");
        let camera = &config.camera[0];
        assert_eq!((camera.id, camera.name.as_str()), (0, "up"));
        assert_eq!(camera.source, CameraSource::Bus);
        assert_eq!((camera.mount.z_m, camera.mount.pitch_deg), (0.4, -90.0));
        assert_eq!(camera.rig().map(|r| r.beams.len()), Some(5));
    }

    #[test]
    fn overrides_merge_tables_and_replace_values() {
        let mut base: Table = toml::from_str("[a]\nx = 1\ny = 2\n[b]\nz = [1]\n").unwrap();
        let over: Table = toml::from_str("[a]\ny = 3\n[b]\nz = [2, 3]\n[c]\nw = true\n").unwrap();
        merge(&mut base, &over);
        assert_eq!(
            toml::to_string(&base).unwrap(),
            "[a]\nx = 1\ny = 3\n\n[b]\nz = [2, 3]\n\n[c]\nw = true\n"
        );
    }
}
