//! One simulated run: the daemon started on the simulator's ptys, the world stepped in real
//! time, the robot driven by the daemon's `guidance`, the sensors written through the real
//! device paths (the cameras' frames published on `frames`, each stamped with the daemon-clock
//! time of its simulated instant), and the run measured against the scenario's expectations.

use std::collections::VecDeque;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use umbra_msg::{
    guidance_command as cmd, position_source, BusConfig, Client, GpsFix, Guidance, Position,
    SimAck, SimClock, SimTruth,
};
use umbrad::sim_api::bus::TopicPublisher;
use umbrad::sim_api::config::Config;
use umbrad::sim_api::geo::{Enu, EnuFrame, Geodetic};

use crate::camera::{CameraFault, CameraSim};
use crate::daemon::{find_binary, Daemon, DaemonSetup};
use crate::frames::FrameThread;
use crate::gps::{GpsSim, Truth};
use crate::pty::SerialDevice;
use crate::report::{self, Published, RunInfo, Source, Track, TrackSample};
use crate::robot::{Command, Encoders, InertialUnit, Robot, State};
use crate::scenario::{FaultKind, Scenario};
use crate::setup::{self, UTC_START, UTC_START_UNIX_S};
use crate::sonar::{SonarFault, SonarParams, SonarSim};
use crate::world::{Footprint, Pose, World};

/// The world's step, s.
pub const STEP_S: f64 = 0.01;
/// How often the ground truth goes out on `sim_truth`, and the track is sampled, s.
pub const TRUTH_PERIOD_S: f64 = 0.1;
/// After the route is done, the run goes on this long (the robot comes to rest), s.
pub const AFTER_DONE_S: f64 = 2.0;
/// The simulation falling further behind the daemon's clock than this is reported, s.
const LAG_WARNING_S: f64 = 0.1;
/// How long the daemon has to create its topics, s.
const DAEMON_START_S: u64 = 10;
/// [`UTC_START_UNIX_S`] in ns: UTC at simulated time 0.
const UTC_START_NS: i64 = UTC_START_UNIX_S * 1_000_000_000;

/// What a run is asked to do.
#[derive(Debug, Clone)]
pub struct Options {
    /// The seed; `None`: the scenario's, else 1.
    pub seed: Option<u64>,
    /// The daemon binary; `None`: beside this program or on `PATH`.
    pub daemon: Option<PathBuf>,
    /// The bus domain; `None`: one of the run's own.
    pub domain: Option<String>,
    /// iceoryx2's root directory; `None`: iceoryx2's default.
    pub root: Option<PathBuf>,
    /// Show a live status line on stderr.
    pub status: bool,
    /// Simulated seconds per wall second (the daemon's clock runs as fast: `[clock] rate`).
    pub speed: f64,
    /// Lockstep: the daemon's clock is the simulator's, stepped as fast as the daemon answers
    /// (`[clock] lockstep`); `speed` does not apply.
    pub max: bool,
    /// The daemon records every input of its core here (`umbrad --record`), for `umbrad
    /// replay`.
    pub record: Option<PathBuf>,
}

/// What a run gives.
#[derive(Debug)]
pub struct Outcome {
    /// The summary.
    pub summary: report::Summary,
    /// The track, for the plot and the GPX file.
    pub track: Track,
}

/// A sonar of the robot and its port.
struct Sonar {
    sim: SonarSim,
    port: SerialDevice,
    next_s: f64,
}

/// A camera of the robot: when it takes its next frame, and its fault.
struct Camera {
    name: String,
    period_s: f64,
    next_s: f64,
    fault: Option<CameraFault>,
}

/// Set by SIGINT or SIGTERM: the run ends at the next step, with its summary so far.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    INTERRUPTED.store(true, Ordering::Relaxed);
}

/// Whether a signal ended the run early.
pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::Relaxed)
}

/// Makes SIGINT and SIGTERM end the run early instead of killing the simulator.
fn catch_signals() {
    let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
}

/// Why a run did not happen.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The scenario asks the daemon for something it refuses (`[daemon]` settings).
    #[error("{0}")]
    Scenario(String),
    /// Anything else: no daemon binary, a daemon that would not start or ended, the bus.
    #[error(transparent)]
    Run(#[from] anyhow::Error),
}

/// Runs `scenario` (read from `path`) to its end.
pub fn run(scenario: &Scenario, path: &Path, options: &Options) -> Result<Outcome, RunError> {
    let seed = options.seed.or(scenario.seed).unwrap_or(1);
    catch_signals();
    let dir = run_dir()?;
    let result = run_in(scenario, path, options, seed, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    if options.domain.is_none() {
        let mut bus = BusConfig::with_domain(&own_domain());
        if let Some(root) = &options.root {
            bus.root = root.clone();
        }
        // SAFETY: the domain is this process's own (named after its pid), its daemon has
        // exited and this process's nodes are dropped: nothing else uses it. (One given with
        // `--domain` may have other users and is left alone.)
        unsafe { umbra_msg::remove_domain(&bus) };
    }
    result
}

/// The bus domain of a run not given one: its own.
fn own_domain() -> String {
    format!("umbra-sim-{}", std::process::id())
}

/// The run's scratch directory (its ptys' links, the daemon's configuration and log), made
/// anew.
fn run_dir() -> Result<PathBuf> {
    let base = std::env::temp_dir();
    for n in 0..1000 {
        let dir = base.join(format!("umbra-sim-{}-{n}", std::process::id()));
        if std::fs::create_dir(&dir).is_ok() {
            return Ok(dir);
        }
    }
    anyhow::bail!("cannot make a run directory in {}", base.display())
}

/// The run in the scratch directory `dir`, step by step: the devices on their ptys, the daemon
/// started on them, the bus's topics, the world stepped to the end, the daemon stopped, the
/// summary.
fn run_in(
    scenario: &Scenario,
    path: &Path,
    options: &Options,
    seed: u64,
    dir: &Path,
) -> Result<Outcome, RunError> {
    let (devices, camera_sims) = Devices::open(scenario, path, seed, dir)?;
    let mut link = DaemonLink::start(scenario, path, options, dir, &devices)?;
    if options.status {
        let domain = &link.domain;
        eprintln!(
            "umbra-sim: {} (seed {seed}) on bus domain {domain}: `umbractl --domain {domain} watch` \
             shows the daemon's topics",
            scenario.name
        );
    }
    let world = setup::world(scenario);
    let topics = Topics::open(scenario, seed, &mut link, &devices, &world, camera_sims)?;
    let mut run = Run::new(scenario, options, seed, link, devices, topics, world);
    let ended = run.drive()?;
    let wall_time_s = run.shut_down(ended)?;
    Ok(run.outcome(seed, wall_time_s))
}

/// The simulated devices of a run: the GPS receiver and the sonars on their ptys, and the
/// cameras' frame times.
struct Devices {
    gps_port: SerialDevice,
    gps: GpsSim,
    /// The sonars' parameters, in the scenario's order.
    sonar_params: Vec<SonarParams>,
    /// The sonars by name, in the scenario's order.
    sonars: Vec<(String, Sonar)>,
    cameras: Vec<Camera>,
}

impl Devices {
    /// The scenario's devices, their ptys' links in `dir`; with the cameras' renderers, which
    /// go to the frame thread (see `frames`).
    fn open(
        scenario: &Scenario,
        path: &Path,
        seed: u64,
        dir: &Path,
    ) -> Result<(Self, Vec<CameraSim>), RunError> {
        let gps_port = SerialDevice::new(&dir.join("gps.tty"))?;
        let gps = GpsSim::new(scenario.gps, seed, UTC_START)
            .map_err(|e| RunError::Scenario(format!("{}: gps.{e}", path.display())))?;
        let sonar_params: Vec<SonarParams> = scenario.sonar.iter().map(setup::sonar).collect();
        let mut sonars: Vec<(String, Sonar)> = Vec::new();
        for (i, (s, p)) in scenario.sonar.iter().zip(&sonar_params).enumerate() {
            let port = SerialDevice::new(&dir.join(format!("sonar-{i}.tty")))?;
            sonars.push((
                s.name.clone(),
                Sonar {
                    sim: SonarSim::new(p.clone(), seed.wrapping_add(100 + i as u64)),
                    port,
                    next_s: 0.0,
                },
            ));
        }
        let camera_sims: Vec<CameraSim> = scenario
            .camera
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let rig = c
                    .loaded_rig
                    .as_ref()
                    .expect("a scenario read from its file has its rigs loaded");
                CameraSim::new(rig, &c.mount, c.pulsed, seed.wrapping_add(200 + i as u64))
            })
            .collect();
        let cameras: Vec<Camera> = scenario
            .camera
            .iter()
            .map(|c| Camera {
                name: c.name.clone(),
                period_s: 1.0 / c.fps,
                next_s: 0.0,
                fault: None,
            })
            .collect();
        let devices = Self {
            gps_port,
            gps,
            sonar_params,
            sonars,
            cameras,
        };
        Ok((devices, camera_sims))
    }
}

/// The daemon of a run, started on the devices' ports, and the simulator's side of its bus.
struct DaemonLink {
    domain: String,
    bus: BusConfig,
    client: Client,
    daemon: Daemon,
    /// With `--max`: the simulator's clock, which the daemon's follows.
    lockstep: Option<Lockstep>,
    /// The daemon's clock at simulated time 0, ns.
    origin_ns: u64,
    /// The wall time of simulated time 0 (at `speed`, not in lockstep).
    wall0: Instant,
}

impl DaemonLink {
    /// Writes the daemon's configuration for the scenario (once the daemon's own checks have
    /// passed it) and starts the daemon; in lockstep, waits until it answers the simulator's
    /// clock and has every port open.
    fn start(
        scenario: &Scenario,
        path: &Path,
        options: &Options,
        dir: &Path,
        devices: &Devices,
    ) -> Result<Self, RunError> {
        let domain = options.domain.clone().unwrap_or_else(own_domain);
        let mut bus = BusConfig::with_domain(&domain);
        if let Some(root) = &options.root {
            bus.root = root.clone();
        }
        // The daemon's clock and the simulation's agree from here: simulated time t is the
        // daemon's `origin + t`, reached at wall time `wall0 + t / speed`.
        let origin_ns = umbra_msg::mono_now_ns();
        let wall0 = Instant::now();
        let config_path = dir.join("umbrad.toml");
        let text = daemon_config(scenario, options, &domain, &bus, devices, origin_ns)?;
        // The daemon's own checks, before it starts: a bad `[daemon]` table is the scenario's.
        Config::parse(&text, &config_path, dir).map_err(|e| {
            let line = e
                .position
                .and_then(|(line, _)| text.lines().nth(line.saturating_sub(1)))
                .map(|l| format!(" (its line `{}`)", l.trim()))
                .unwrap_or_default();
            RunError::Scenario(format!(
                "{}: daemon: the daemon refuses the configuration generated for it: {}{line}",
                path.display(),
                e.message
            ))
        })?;
        std::fs::write(&config_path, text)
            .with_context(|| format!("writing {}", config_path.display()))?;
        let binary = find_binary(options.daemon.as_deref())?;
        let client = Client::connect(&bus, "umbra-sim").context("connecting to the bus")?;
        let mut lockstep = if options.max {
            Some(Lockstep::open(&client, &bus, origin_ns)?)
        } else {
            None
        };
        let mut daemon = Daemon::start(
            &binary,
            &config_path,
            &dir.join("umbrad.log"),
            options.record.as_deref(),
        )?;
        if let Some(l) = &mut lockstep {
            l.start(&client, &mut daemon)?;
            let ports = 1 + devices.sonars.len() + devices.cameras.len();
            l.wait_for_ports(&client, ports, &mut daemon)?;
        }
        Ok(Self {
            domain,
            bus,
            client,
            daemon,
            lockstep,
            origin_ns,
            wall0,
        })
    }
}

/// The daemon's configuration for the scenario on the devices' ports, with its clock set to
/// the run's: in lockstep the simulator's, else running at `speed` from `origin_ns`.
fn daemon_config(
    scenario: &Scenario,
    options: &Options,
    domain: &str,
    bus: &BusConfig,
    devices: &Devices,
    origin_ns: u64,
) -> Result<String> {
    let ports: Vec<&Path> = devices.sonars.iter().map(|(_, s)| s.port.link()).collect();
    let mut overrides = scenario.daemon.clone();
    if options.max {
        let mut clock = toml::Table::new();
        clock.insert("lockstep".into(), true.into());
        overrides.insert("clock".into(), clock.into());
    } else if options.speed != 1.0 {
        let mut clock = toml::Table::new();
        clock.insert("rate".into(), options.speed.into());
        clock.insert("origin_mono_ns".into(), (origin_ns as i64).into());
        overrides.insert("clock".into(), clock.into());
    }
    let daemon_setup = DaemonSetup {
        domain: domain.to_string(),
        root: bus.root.clone(),
        gps: Some((devices.gps_port.link().to_path_buf(), scenario.gps.baud)),
        sonar_toml: setup::daemon_sonar(scenario, &devices.sonar_params, &ports),
        cameras: setup::daemon_cameras(scenario),
        route: setup::route(scenario),
        fusion: setup::daemon_fusion(scenario),
        overrides,
    };
    daemon_setup.config_toml()
}

/// The run's topics: what the daemon says, and what the simulator publishes into it.
struct Topics {
    guidance: umbra_msg::Subscription<Guidance>,
    fixes: umbra_msg::Subscription<GpsFix>,
    positions: umbra_msg::Subscription<Position>,
    /// In lockstep, what the daemon delivered before the world began (read first).
    early: (VecDeque<Guidance>, VecDeque<Position>),
    truth_out: TopicPublisher<SimTruth>,
    odometry: RobotTopic<umbra_msg::Odometry>,
    /// The IMU's topic and the simulated unit, when the robot has one.
    imu: Option<(RobotTopic<umbra_msg::Imu>, InertialUnit)>,
    /// The cameras' frames, rendered and published on a thread of their own (with cameras).
    frames_out: Option<FrameThread>,
}

impl Topics {
    /// Subscribes to the daemon's topics once it has started them (in lockstep, until they
    /// deliver) and opens the simulator's (in lockstep, each robot input joined by the daemon).
    fn open(
        scenario: &Scenario,
        seed: u64,
        link: &mut DaemonLink,
        devices: &Devices,
        world: &World,
        camera_sims: Vec<CameraSim>,
    ) -> Result<Self> {
        let DaemonLink {
            client,
            bus,
            daemon,
            lockstep,
            ..
        } = link;
        let guidance = client
            .subscribe_when_available::<Guidance>(Duration::from_secs(DAEMON_START_S))
            .with_context(|| {
                format!(
                    "the daemon did not start its guidance topic:\n{}",
                    daemon.log_tail(20)
                )
            })?;
        let fixes = client
            .subscribe_when_available::<GpsFix>(Duration::from_secs(DAEMON_START_S))
            .context("the daemon did not start its gps topic")?;
        let positions = client
            .subscribe_when_available::<Position>(Duration::from_secs(DAEMON_START_S))
            .context("the daemon did not start its position topic")?;
        // In lockstep, the world waits until the daemon delivers to these subscriptions (it
        // connects new subscribers every `[bus] refresh_ms` of wall time): what it publishes
        // from the first step on is then seen in every run alike.
        let mut early: (VecDeque<Guidance>, VecDeque<Position>) = Default::default();
        if let Some(l) = lockstep.as_mut() {
            l.wait_delivered(&guidance, &mut early.0, daemon)?;
            l.wait_delivered(&positions, &mut early.1, daemon)?;
        }
        let truth_out =
            TopicPublisher::<SimTruth>::open(client.node(), bus).context("opening sim_truth")?;
        let odometry = RobotTopic::<umbra_msg::Odometry>::open(
            client,
            bus,
            scenario.robot.odometry.rate_hz,
            lockstep.as_mut(),
            daemon,
        )?;
        let imu = match setup::imu(scenario) {
            Some((params, rate_hz)) => Some((
                RobotTopic::<umbra_msg::Imu>::open(
                    client,
                    bus,
                    rate_hz,
                    lockstep.as_mut(),
                    daemon,
                )?,
                InertialUnit::new(params, seed.wrapping_add(11)),
            )),
            None => None,
        };
        let frames_out = if devices.cameras.is_empty() {
            None
        } else {
            Some(FrameThread::start(
                bus,
                world.clone(),
                camera_sims,
                lockstep.is_some(),
            )?)
        };
        Ok(Self {
            guidance,
            fixes,
            positions,
            early,
            truth_out,
            odometry,
            imu,
            frames_out,
        })
    }
}

/// Where the robot is at a step, and what that means in the world.
struct Here {
    state: State,
    pose: Pose,
    clearance_m: f64,
    collision: bool,
    zone: Option<usize>,
}

/// What a run measures as it goes, for its summary and its status line.
struct Measured {
    track: Track,
    latency: SwitchLatency,
    /// The truth of the last seconds, by the daemon's clock, to set each position beside.
    recent_truth: VecDeque<(u64, [f64; 2])>,
    collisions: u32,
    colliding: bool,
    /// Waypoints reached.
    reached: usize,
    /// When the daemon said the route is done, s.
    done_at: Option<f64>,
    last_error_m: f64,
    last_source: Source,
    /// The furthest the simulation fell behind the daemon's clock, s (not in lockstep).
    max_lag_s: f64,
}

/// A run under way: the world stepped from `t_start` to its end, each step the daemon's
/// clock moved (or waited for), what the daemon said read, faults begun and ended, the
/// sensors written, the truth published and the robot moved by the daemon's guidance.
struct Run<'a> {
    scenario: &'a Scenario,
    options: &'a Options,
    link: DaemonLink,
    devices: Devices,
    topics: Topics,
    frame: EnuFrame,
    world: World,
    footprint: Footprint,
    robot: Robot,
    encoders: Encoders,
    command: Option<Command>,
    /// Simulated time, s.
    t: f64,
    /// The daemon's clock when the world began, ns.
    world_start_ns: u64,
    next_epoch_s: f64,
    next_truth_s: f64,
    truth_seq: u64,
    fault_active: Vec<bool>,
    measured: Measured,
    next_status: Instant,
    stderr_tty: bool,
}

impl<'a> Run<'a> {
    /// The robot at its start, every device's first time due at the world's first step.
    fn new(
        scenario: &'a Scenario,
        options: &'a Options,
        seed: u64,
        link: DaemonLink,
        mut devices: Devices,
        mut topics: Topics,
        world: World,
    ) -> Self {
        let start = &scenario.robot.start;
        let robot = Robot::new(
            setup::robot(scenario),
            start.east_m,
            start.north_m,
            start.heading_deg,
        );
        let encoders = Encoders::new(
            setup::odometry(scenario),
            scenario.robot.track_width_m,
            seed.wrapping_add(7),
        );
        // The daemon took a moment to start: the simulation begins where the clock is now, the
        // robot at rest until then.
        let t_start = if link.lockstep.is_some() {
            0.0
        } else {
            ((link.wall0.elapsed().as_secs_f64() * options.speed) / STEP_S).ceil() * STEP_S
        };
        let gps_period = devices.gps.period_s();
        let first_epoch_s = (t_start / gps_period).ceil() * gps_period;
        let world_start_ns = link.origin_ns + (t_start * 1e9).round() as u64;
        topics.odometry.next_s = t_start;
        if let Some((topic, _)) = &mut topics.imu {
            topic.next_s = t_start;
        }
        for (_, s) in &mut devices.sonars {
            s.next_s = t_start;
        }
        // Cameras with the same rate take their frames in turn, not in the same step.
        let n_cameras = devices.cameras.len().max(1) as f64;
        for (i, c) in devices.cameras.iter_mut().enumerate() {
            c.next_s = t_start + c.period_s * i as f64 / n_cameras;
        }
        Self {
            scenario,
            options,
            link,
            devices,
            topics,
            frame: scenario.frame(),
            world,
            footprint: setup::footprint(scenario),
            robot,
            encoders,
            command: None,
            t: t_start,
            world_start_ns,
            next_epoch_s: first_epoch_s,
            next_truth_s: t_start,
            truth_seq: 0,
            fault_active: vec![false; scenario.fault.len()],
            measured: Measured {
                track: Track {
                    samples: Vec::new(),
                },
                latency: SwitchLatency::default(),
                recent_truth: VecDeque::new(),
                collisions: 0,
                colliding: false,
                reached: 0,
                done_at: None,
                last_error_m: f64::NAN,
                last_source: Source::None,
                max_lag_s: 0.0,
            },
            next_status: Instant::now(),
            stderr_tty: std::io::stderr().is_terminal(),
        }
    }

    /// The daemon's clock at simulated time `t`, rounded, ns.
    fn clock_ns(&self, t: f64) -> u64 {
        self.link.origin_ns + (t * 1e9).round() as u64
    }

    /// Steps the world to its end: the scenario's duration, the route done (and
    /// [`AFTER_DONE_S`] after), a signal, or the daemon ending (its exit status).
    fn drive(&mut self) -> Result<Option<std::process::ExitStatus>> {
        while self.t < self.scenario.duration_s {
            self.wait_for_step()?;
            if INTERRUPTED.load(Ordering::Relaxed) {
                break;
            }
            if let Some(status) = self.link.daemon.exited() {
                return Ok(Some(status));
            }
            self.read_guidance()?;
            let here = self.here();
            self.read_positions(&here)?;
            self.apply_faults()?;
            self.write_sensors(&here)?;
            self.publish_truth(&here);
            self.show_status(here.clearance_m);
            self.robot
                .step(self.command.as_ref(), self.t + STEP_S, STEP_S);
            self.t += STEP_S;
            if self
                .measured
                .done_at
                .is_some_and(|d| self.t >= d + AFTER_DONE_S)
            {
                break;
            }
        }
        Ok(None)
    }

    /// Brings the daemon to the step at `t`: in lockstep its clock moves to `t` and its
    /// deadlines up to it are stepped; else the step waits for its wall time, `wall0 + t /
    /// speed` (how late it is noted).
    fn wait_for_step(&mut self) -> Result<()> {
        let t = self.t;
        let now_ns = self.clock_ns(t);
        if let Some(l) = &mut self.link.lockstep {
            l.advance(now_ns, &mut self.link.daemon)?;
        } else {
            let speed = self.options.speed;
            let due = self.link.wall0 + Duration::from_secs_f64(t / speed);
            match due.checked_duration_since(Instant::now()) {
                Some(wait) => std::thread::sleep(wait),
                None => {
                    self.measured.max_lag_s = self
                        .measured
                        .max_lag_s
                        .max(Instant::now().duration_since(due).as_secs_f64() * speed)
                }
            }
        }
        Ok(())
    }

    /// What the daemon said to do: the latest guidance becomes the robot's command, and the
    /// waypoints reached are counted.
    fn read_guidance(&mut self) -> Result<()> {
        let total = self.scenario.route.waypoint.len();
        let m = &mut self.measured;
        while let Some(g) = match self.topics.early.0.pop_front() {
            Some(g) => Some(g),
            None => self
                .topics
                .guidance
                .try_next()
                .context("reading guidance")?,
        } {
            if g.command == cmd::ARRIVED {
                m.reached = total;
                m.done_at.get_or_insert(self.t);
            } else if g.waypoint_index >= 0 {
                m.reached = m.reached.max(g.waypoint_index as usize);
            }
            self.command = Some(Command {
                guidance: g,
                at_s: self.t,
            });
        }
        Ok(())
    }

    /// The robot where it is now: its clearance, whether it hits something (a new collision
    /// counted), its zone; its truth kept to set the daemon's positions beside.
    fn here(&mut self) -> Here {
        let state = self.robot.state();
        let pose = Pose {
            e: state.e,
            n: state.n,
            heading_deg: state.heading_deg,
        };
        let height_m = self.scenario.robot.height_m;
        let clearance_m = self.world.clearance_m(&pose, &self.footprint, height_m);
        let collision = self.world.collides(&pose, &self.footprint, height_m);
        let m = &mut self.measured;
        if collision && !m.colliding {
            m.collisions += 1;
        }
        m.colliding = collision;
        let zone = setup::zone_at(self.scenario, [state.e, state.n]);
        let now_ns = self.clock_ns(self.t);
        let m = &mut self.measured;
        m.recent_truth.push_back((now_ns, [state.e, state.n]));
        while m.recent_truth.len() > TRUTH_HISTORY {
            m.recent_truth.pop_front();
        }
        Here {
            state,
            pose,
            clearance_m,
            collision,
            zone,
        }
    }

    /// The daemon's fixes (for the switch latency) and positions: each position since the
    /// world began goes on the track beside the truth at its time.
    fn read_positions(&mut self, here: &Here) -> Result<()> {
        let m = &mut self.measured;
        while let Some(f) = self.topics.fixes.try_next().context("reading gps")? {
            m.latency.gps(&f);
        }
        while let Some(p) = match self.topics.early.1.pop_front() {
            Some(p) => Some(p),
            None => self
                .topics
                .positions
                .try_next()
                .context("reading position")?,
        } {
            m.latency.position(&p);
            // What the daemon said before the world began (its start, which a subscriber sees
            // or not depending on when it connected) is not part of the run.
            if p.header.mono_ns <= self.world_start_ns {
                continue;
            }
            let Some(truth) = truth_at(&m.recent_truth, p.header.mono_ns) else {
                continue;
            };
            let (e, n) = if p.lat_deg.is_finite() && p.lon_deg.is_finite() {
                let enu = self.frame.to_enu(&Geodetic {
                    lat_deg: p.lat_deg,
                    lon_deg: p.lon_deg,
                    h_m: self.scenario.datum.alt_m,
                });
                (enu.e, enu.n)
            } else {
                (f64::NAN, f64::NAN)
            };
            let published = Published {
                e,
                n,
                source: source_of(p.source),
                cov_en_m2: p.cov_en_m2,
            };
            if p.usable == 1 {
                m.last_error_m = (e - truth[0]).hypot(n - truth[1]);
            }
            m.last_source = published.source;
            m.track.samples.push(TrackSample {
                t_s: self.t,
                truth,
                heading_deg: here.state.heading_deg,
                published: Some(published),
                clearance_m: here.clearance_m,
                collision: here.collision,
                zone: setup::zone_at(self.scenario, truth),
            });
        }
        Ok(())
    }

    /// The scenario's faults, as they begin and end.
    fn apply_faults(&mut self) -> Result<()> {
        let t = self.t;
        let link = &mut self.link;
        let devices = &mut self.devices;
        for (f, was) in self.scenario.fault.iter().zip(&mut self.fault_active) {
            let active = t >= f.at_s && t < f.end_s();
            if active == *was {
                continue;
            }
            *was = active;
            match f.kind {
                FaultKind::GpsUnplugged if active => match &mut link.lockstep {
                    Some(l) => l.unplug(&mut devices.gps_port, &mut link.daemon)?,
                    None => devices.gps_port.unplug(),
                },
                // The daemon reopens it after its backoff (in lockstep, when its clock says).
                FaultKind::GpsUnplugged => devices.gps_port.plug()?,
                FaultKind::SonarStuck | FaultKind::SonarSilent => {
                    let Some((_, s)) = devices
                        .sonars
                        .iter_mut()
                        .find(|(name, _)| Some(name.as_str()) == f.device.as_deref())
                    else {
                        continue;
                    };
                    let fault = match f.kind {
                        FaultKind::SonarStuck => SonarFault::Stuck,
                        _ => SonarFault::Silent,
                    };
                    s.sim.set_fault(active.then_some(fault));
                }
                FaultKind::CameraDark | FaultKind::LasersOff => {
                    let Some(c) = devices
                        .cameras
                        .iter_mut()
                        .find(|c| Some(c.name.as_str()) == f.device.as_deref())
                    else {
                        continue;
                    };
                    let fault = match f.kind {
                        FaultKind::CameraDark => CameraFault::Dark,
                        _ => CameraFault::LasersOff,
                    };
                    c.fault = active.then_some(fault);
                }
            }
        }
        Ok(())
    }

    /// The sensors due at this step, in a fixed order: the receiver's epoch, the sonars'
    /// readings, the cameras' frames, the odometry, the IMU. In lockstep the daemon steps each
    /// before the next is written.
    fn write_sensors(&mut self, here: &Here) -> Result<()> {
        let t = self.t;
        let state = &here.state;
        let link = &mut self.link;
        let devices = &mut self.devices;
        let topics = &mut self.topics;
        if t >= self.next_epoch_s - 1e-9 {
            let g = self.frame.to_geodetic(Enu {
                e: state.e,
                n: state.n,
                u: 0.0,
            });
            let truth = Truth {
                lat_deg: g.lat_deg,
                lon_deg: g.lon_deg,
                alt_m: g.h_m,
                speed_mps: state.speed_mps,
                course_deg: state.heading_deg,
                heading_deg: state.heading_deg,
            };
            let shadow = setup::shadow_at(self.scenario, [state.e, state.n]);
            let epoch = devices
                .gps
                .epoch(self.next_epoch_s, &truth, shadow.as_ref(), None);
            self.next_epoch_s += devices.gps.period_s();
            // One device at a time in lockstep: the daemon steps what each sends in the order
            // it was sent, the same in every run.
            match &mut link.lockstep {
                Some(l) => {
                    l.send(&mut devices.gps_port, &epoch.bytes);
                    l.settle(&devices.gps_port, &devices.sonars, &mut link.daemon)?;
                }
                None => devices.gps_port.send(&epoch.bytes),
            }
        }
        for i in 0..devices.sonars.len() {
            let s = &mut devices.sonars[i].1;
            if t >= s.next_s - 1e-9 {
                let (bytes, _) = s.sim.reading(&self.world, &here.pose);
                s.next_s += s.sim.period_s();
                match &mut link.lockstep {
                    Some(l) => {
                        l.send(&mut s.port, &bytes);
                        l.settle(&devices.gps_port, &devices.sonars, &mut link.daemon)?;
                    }
                    None => s.port.send(&bytes),
                }
            }
        }
        let mono_ns = link.origin_ns + (t * 1e9) as u64;
        if let Some(out) = &topics.frames_out {
            for (i, c) in devices.cameras.iter_mut().enumerate() {
                if t >= c.next_s - 1e-9 {
                    out.take(i, here.pose, mono_ns, c.fault);
                    c.next_s += c.period_s;
                    // In lockstep the daemon solves it before anything else happens.
                    if let Some(l) = &mut link.lockstep {
                        l.planes(out.published(), &mut link.daemon)?;
                    }
                }
            }
        }
        if topics.odometry.due(t) {
            let o = self.encoders.read(self.robot.wheels_m(), t);
            topics
                .odometry
                .publish(o, mono_ns, link.lockstep.as_mut(), &mut link.daemon)?;
        }
        if let Some((topic, unit)) = &mut topics.imu {
            if topic.due(t) {
                let i = unit.read(state, t);
                topic.publish(i, mono_ns, link.lockstep.as_mut(), &mut link.daemon)?;
            }
        }
        Ok(())
    }

    /// The ground truth on `sim_truth`, and on the track, every [`TRUTH_PERIOD_S`].
    fn publish_truth(&mut self, here: &Here) {
        let t = self.t;
        if t < self.next_truth_s - 1e-9 {
            return;
        }
        let state = &here.state;
        let mono_ns = self.link.origin_ns + (t * 1e9) as u64;
        let g = self.frame.to_geodetic(Enu {
            e: state.e,
            n: state.n,
            u: 0.0,
        });
        self.truth_seq += 1;
        let truth = SimTruth {
            header: umbra_msg::Header::new(
                self.truth_seq,
                mono_ns,
                UTC_START_NS + (t * 1e9).round() as i64,
            ),
            sim_time_s: t,
            lat_deg: g.lat_deg,
            lon_deg: g.lon_deg,
            alt_hae_m: g.h_m,
            east_m: state.e,
            north_m: state.n,
            up_m: 0.0,
            heading_deg: state.heading_deg,
            speed_mps: state.speed_mps,
            turn_rate_dps: state.turn_rate_dps,
            clearance_m: here.clearance_m,
            collisions: self.measured.collisions,
            zone: here.zone.map_or(-1, |z| z as i32),
        };
        self.topics.truth_out.publish(&truth);
        self.measured.track.samples.push(TrackSample {
            t_s: t,
            truth: [state.e, state.n],
            heading_deg: state.heading_deg,
            published: None,
            clearance_m: here.clearance_m,
            collision: here.collision,
            zone: here.zone,
        });
        self.next_truth_s += TRUTH_PERIOD_S;
    }

    /// The live status line, when asked for and due: rewritten in place on a terminal every
    /// 200 ms, else a line every 5 s.
    fn show_status(&mut self, clearance_m: f64) {
        if !(self.options.status && Instant::now() >= self.next_status) {
            return;
        }
        let m = &self.measured;
        let line = status_line(
            self.t,
            m.reached,
            self.scenario.route.waypoint.len(),
            self.command.as_ref(),
            m.last_source,
            m.last_error_m,
            clearance_m,
        );
        let mut err = std::io::stderr();
        if self.stderr_tty {
            let _ = write!(err, "\r{line}\x1b[K");
        } else {
            let _ = writeln!(err, "{line}");
        }
        self.next_status =
            Instant::now() + Duration::from_millis(if self.stderr_tty { 200 } else { 5000 });
    }

    /// Ends the run: the status line closed, the frame thread's report and the lag warning
    /// given, the daemon stopped; an error when it had ended (`ended`) during the run. The
    /// run's wall time, s.
    fn shut_down(&mut self, ended: Option<std::process::ExitStatus>) -> Result<f64, RunError> {
        if self.options.status && self.stderr_tty {
            let _ = writeln!(std::io::stderr());
        }
        let wall = self.link.wall0.elapsed().as_secs_f64();
        let frames = self
            .topics
            .frames_out
            .take()
            .map(FrameThread::finish)
            .unwrap_or_default();
        if self.options.status {
            if let Some(line) = frames.summary() {
                eprintln!("umbra-sim: {line}");
            }
        } else if let Some(e) = &frames.first_error {
            eprintln!(
                "umbra-sim: {} camera frames not published: {e}",
                frames.errors
            );
        }
        let max_lag_s = self.measured.max_lag_s;
        if max_lag_s > LAG_WARNING_S {
            eprintln!(
                "umbra-sim: the simulation fell up to {max_lag_s:.2} s of simulated time behind \
                 the daemon's clock: the machine could not keep up with --speed {}",
                self.options.speed
            );
        }
        self.link.daemon.stop(Duration::from_secs(5));
        if let Some(status) = ended {
            return Err(anyhow::anyhow!(
                "the daemon ended during the run ({status}):\n{}",
                self.link.daemon.log_tail(20)
            )
            .into());
        }
        Ok(wall)
    }

    /// The run's summary, checked against the scenario's expectations, and its track.
    fn outcome(self, seed: u64, wall_time_s: f64) -> Outcome {
        let scenario = self.scenario;
        let m = self.measured;
        let info = RunInfo {
            scenario: scenario.name.clone(),
            seed,
            sim_time_s: self.t,
            wall_time_s,
            waypoints_total: scenario.route.waypoint.len(),
            waypoints_reached: m.reached,
            route_done: m.done_at.is_some(),
        };
        let zones = setup::zones(scenario);
        let mut summary = report::summarize(&info, &m.track, &zones, Vec::new());
        let checks = setup::Checks {
            ellipse_95: report::ellipse_95(&m.track),
            source_samples: report::source_samples(&m.track),
            switch_latencies_s: m.latency.done,
        };
        summary.expectations = setup::expectations(scenario, &summary, &checks);
        Outcome {
            summary,
            track: m.track,
        }
    }
}

/// The run drawn as SVG.
pub fn plot(scenario: &Scenario, outcome: &Outcome) -> String {
    report::plot_svg(&setup::plot_scene(scenario), &outcome.track)
}

/// The driven (true) track as GPX.
pub fn gpx(scenario: &Scenario, outcome: &Outcome) -> String {
    let d = scenario.datum;
    report::gpx(
        Geodetic {
            lat_deg: d.lat,
            lon_deg: d.lon,
            h_m: d.alt_m,
        },
        &outcome.track,
        &scenario.name,
        UTC_START_UNIX_S,
    )
}

/// How many 10 ms steps of truth are kept to set positions beside: 10 s.
const TRUTH_HISTORY: usize = 1000;

/// The truth at `mono_ns`, interpolated between the steps around it.
fn truth_at(recent: &VecDeque<(u64, [f64; 2])>, mono_ns: u64) -> Option<[f64; 2]> {
    let after = recent.iter().position(|(t, _)| *t >= mono_ns)?;
    let (t1, b) = recent[after];
    if t1 == mono_ns || after == 0 {
        return (t1 == mono_ns).then_some(b);
    }
    let (t0, a) = recent[after - 1];
    let k = (mono_ns - t0) as f64 / (t1 - t0) as f64;
    Some([a[0] + (b[0] - a[0]) * k, a[1] + (b[1] - a[1]) * k])
}

fn source_of(code: u8) -> Source {
    match code {
        position_source::GPS => Source::Gps,
        position_source::LASER_VISUAL => Source::LaserVisual,
        position_source::DEAD_RECKONING => Source::DeadReckoning,
        position_source::GPS_DEGRADED => Source::GpsDegraded,
        _ => Source::None,
    }
}

/// From each loss of GPS (the first unusable `gps` sample after a usable one) to the first
/// `position` sample that no longer says `gps`, s.
#[derive(Debug, Default)]
struct SwitchLatency {
    usable: bool,
    lost_at_ns: Option<u64>,
    done: Vec<f64>,
}

impl SwitchLatency {
    fn gps(&mut self, f: &GpsFix) {
        let usable = f.usable == 1;
        if self.usable && !usable && self.lost_at_ns.is_none() {
            self.lost_at_ns = Some(f.header.mono_ns);
        }
        if usable {
            self.lost_at_ns = None;
        }
        self.usable = usable;
    }

    fn position(&mut self, p: &Position) {
        if let Some(lost) = self.lost_at_ns {
            if p.source != position_source::GPS && p.header.mono_ns >= lost {
                self.done.push((p.header.mono_ns - lost) as f64 / 1e9);
                self.lost_at_ns = None;
            }
        }
    }
}

/// The live status line.
fn status_line(
    t: f64,
    reached: usize,
    total: usize,
    command: Option<&Command>,
    source: Source,
    error_m: f64,
    clearance_m: f64,
) -> String {
    let what = command.map_or("-", |c| cmd::name(c.guidance.command));
    let error = if error_m.is_finite() {
        format!("{error_m:.1} m")
    } else {
        "-".into()
    };
    let clearance = if clearance_m.is_finite() {
        format!("{clearance_m:.1} m")
    } else {
        "-".into()
    };
    format!(
        "sim {t:7.1} s  waypoint {}/{total}  {what:11}  source {:14}  error {error}  clearance {clearance}",
        (reached + 1).min(total),
        source.name()
    )
}

/// How long a lockstep daemon may take to answer one step.
const LOCKSTEP_ANSWER: Duration = Duration::from_secs(10);

/// Lockstep: the simulator's clock on `sim_clock`, the daemon's answers on `sim_ack`.
struct Lockstep {
    clock: TopicPublisher<SimClock>,
    acks: Option<umbra_msg::Subscription<SimAck>>,
    last: SimAck,
    seq: u64,
    now_ns: u64,
    /// The daemon's devices' paths, in the order of its `devices` topic (and of
    /// [`SimAck::devices_open`]).
    device_paths: Vec<PathBuf>,
}

impl Lockstep {
    fn open(client: &Client, bus: &BusConfig, origin_ns: u64) -> Result<Self> {
        let clock =
            TopicPublisher::<SimClock>::open(client.node(), bus).context("opening sim_clock")?;
        Ok(Self {
            clock,
            acks: None,
            last: SimAck::default(),
            seq: 0,
            now_ns: origin_ns,
            device_paths: Vec::new(),
        })
    }

    fn publish(&mut self) {
        self.seq += 1;
        self.clock.publish(&SimClock {
            header: umbra_msg::Header::new(self.seq, self.now_ns, umbra_msg::UTC_UNKNOWN),
            now_ns: self.now_ns,
        });
    }

    /// Gives the starting daemon its first time until it answers.
    fn start(&mut self, client: &Client, daemon: &mut Daemon) -> Result<()> {
        let until = Instant::now() + Duration::from_secs(DAEMON_START_S);
        while Instant::now() < until {
            self.publish();
            if self.acks.is_none() {
                self.acks = client.subscribe::<SimAck>().ok();
            }
            match &self.acks {
                Some(acks) => {
                    if let Some(a) = acks
                        .next(Duration::from_millis(20))
                        .context("reading sim_ack")?
                    {
                        self.last = a;
                        return Ok(());
                    }
                }
                None => std::thread::sleep(Duration::from_millis(20)),
            }
            if daemon.exited().is_some() {
                break;
            }
        }
        anyhow::bail!(
            "the daemon did not answer the simulator's clock (lockstep):\n{}",
            daemon.log_tail(20)
        )
    }

    /// Waits until the daemon has every one of its `count` devices open: a port it opens
    /// while the world already moves would read the bytes waiting there at a time that
    /// depends on the machine, and a camera frame published before it subscribes is lost.
    fn wait_for_ports(&mut self, client: &Client, count: usize, daemon: &mut Daemon) -> Result<()> {
        use umbra_msg::{device_state, DeviceStatus};
        let devices = client
            .subscribe_when_available::<DeviceStatus>(Duration::from_secs(DAEMON_START_S))
            .context("the daemon did not start its devices topic")?;
        let until = Instant::now() + Duration::from_secs(DAEMON_START_S);
        while Instant::now() < until && daemon.exited().is_none() {
            if let Some(d) = devices.latest().context("reading devices")? {
                let open = d
                    .entries()
                    .iter()
                    .filter(|e| matches!(e.state, device_state::OPEN | device_state::RECEIVING))
                    .count();
                if open >= count {
                    self.device_paths = d
                        .entries()
                        .iter()
                        .map(|e| PathBuf::from(umbra_msg::fixed_str(&e.path).as_ref()))
                        .collect();
                    return Ok(());
                }
            }
            // The daemon's device tasks open their ports in wall time, its clock standing.
            self.publish();
            std::thread::sleep(Duration::from_millis(20));
        }
        anyhow::bail!(
            "the daemon did not open its {count} ports (lockstep):\n{}",
            daemon.log_tail(20)
        )
    }

    /// Waits for an answer that satisfies `done`.
    fn wait(
        &mut self,
        daemon: &mut Daemon,
        what: &str,
        done: impl Fn(&SimAck) -> bool,
    ) -> Result<()> {
        if self.wait_within(LOCKSTEP_ANSWER, daemon, done)? {
            return Ok(());
        }
        anyhow::bail!(
            "the daemon stopped answering the simulator's clock at {} ns (lockstep), waiting \
             for {what} (its last answer: {:?}):\n{}",
            self.now_ns,
            self.last,
            daemon.log_tail(20)
        )
    }

    /// Waits up to `within` for an answer that satisfies `done`: whether one came (false
    /// also when the daemon ended).
    fn wait_within(
        &mut self,
        within: Duration,
        daemon: &mut Daemon,
        done: impl Fn(&SimAck) -> bool,
    ) -> Result<bool> {
        let until = Instant::now() + within;
        let Some(acks) = &self.acks else {
            anyhow::bail!("lockstep: not started");
        };
        loop {
            while let Some(a) = acks.try_next().context("reading sim_ack")? {
                self.last = a;
            }
            if done(&self.last) {
                return Ok(true);
            }
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() || daemon.exited().is_some() {
                return Ok(false);
            }
            if let Some(a) = acks
                .next(left.min(Duration::from_millis(50)))
                .context("reading sim_ack")?
            {
                self.last = a;
            }
        }
    }

    /// Moves the daemon's clock to `now_ns` and waits until its deadlines are stepped there.
    fn advance(&mut self, now_ns: u64, daemon: &mut Daemon) -> Result<()> {
        self.now_ns = now_ns;
        self.publish();
        self.wait(daemon, "its deadlines stepped to the clock", |a| {
            a.now_ns >= now_ns
        })
    }

    /// Waits until the daemon has stepped `count` planes in all: one for each camera frame
    /// published with the lasers on (a laser-off frame goes with its partner's plane).
    fn planes(&mut self, count: u64, daemon: &mut Daemon) -> Result<()> {
        self.wait(daemon, "the camera frames solved", |a| a.frames >= count)
    }

    /// Whether the daemon has the port behind `link` open, as it last said (a path it does not
    /// know: yes).
    fn port_open(&self, link: &Path) -> bool {
        match self.device_paths.iter().position(|p| p == link) {
            Some(i) => u32::try_from(i)
                .ok()
                .and_then(|i| 1u64.checked_shl(i))
                .is_none_or(|bit| self.last.devices_open & bit != 0),
            None => true,
        }
    }

    /// The device behind `port` sends `bytes`: onto the pty when the daemon has the port open,
    /// else lost, as on a line nobody listens to. (Written to a port the daemon opens later, some
    /// would be flushed by its opening and some not, as the machine's timing has it.)
    fn send(&mut self, port: &mut SerialDevice, bytes: &[u8]) {
        if self.port_open(port.link()) {
            port.send(bytes);
        } else {
            port.discard(bytes);
        }
    }

    /// Pulls the device behind `port` out, and waits until the daemon has seen its port break
    /// (when it had it open): it sees the end at this simulated time, not at the next steps'.
    fn unplug(&mut self, port: &mut SerialDevice, daemon: &mut Daemon) -> Result<()> {
        // Its latest answer, to count from.
        self.wait(daemon, "its answers", |_| true)?;
        let (open, lost) = (self.port_open(port.link()), self.last.ports_lost);
        port.unplug();
        if open {
            self.wait(daemon, "the unplugged port seen broken", |a| {
                a.ports_lost > lost
            })?;
        }
        Ok(())
    }

    /// Waits until the daemon has read and stepped everything written to the receiver's and
    /// the sonars' ports. Every byte written is on a port the daemon has open ([`Self::send`]):
    /// it reads every one, however long it takes. (Not what FIONREAD says is left: bytes still
    /// in the pty's flip buffer are not counted there yet, and a wait on it ends before the
    /// daemon has them.)
    fn settle(
        &mut self,
        gps: &SerialDevice,
        sonars: &[(String, Sonar)],
        daemon: &mut Daemon,
    ) -> Result<()> {
        let sonar_written: u64 = sonars.iter().map(|(_, s)| s.port.counts().0).sum();
        let written = sonar_written + gps.counts().0;
        self.wait(daemon, "the serial bytes read", |a| {
            a.serial_bytes >= written
        })
    }

    /// Publishes a first sample of a robot input (at rest) until the daemon has stepped it,
    /// so that every later one is waited for: a sample published before the daemon
    /// subscribed would otherwise be one it never sees, or sees at a time that depends on the
    /// machine.
    fn join<T: RobotInput>(
        &mut self,
        out: &mut TopicPublisher<T>,
        daemon: &mut Daemon,
    ) -> Result<()> {
        let mut first = T::at_rest();
        *first.header_mut() = umbra_msg::Header::new(1, self.now_ns, umbra_msg::UTC_UNKNOWN);
        let until = Instant::now() + Duration::from_secs(DAEMON_START_S);
        while Instant::now() < until && daemon.exited().is_none() {
            out.publish(&first);
            self.publish();
            if self.wait_within(Duration::from_millis(20), daemon, |a| T::stepped(a) >= 1)? {
                return Ok(());
            }
        }
        anyhow::bail!(
            "the daemon did not take the simulator's {} (lockstep):\n{}",
            T::NAME,
            daemon.log_tail(20)
        )
    }

    /// Waits until `sub` delivers a sample (keeping what it delivers in `kept`).
    fn wait_delivered<T: umbra_msg::Topic>(
        &mut self,
        sub: &umbra_msg::Subscription<T>,
        kept: &mut VecDeque<T>,
        daemon: &mut Daemon,
    ) -> Result<()> {
        let until = Instant::now() + Duration::from_secs(DAEMON_START_S);
        while Instant::now() < until && daemon.exited().is_none() {
            while let Some(s) = sub.try_next().context("reading the daemon's topics")? {
                kept.push_back(s);
            }
            if !kept.is_empty() {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        anyhow::bail!(
            "the daemon did not deliver its {} topic (lockstep):\n{}",
            T::NAME,
            daemon.log_tail(20)
        )
    }

    /// Waits until the daemon has stepped sample `count` of a robot input (counted from the
    /// first).
    fn taken<T: RobotInput>(&mut self, count: u64, daemon: &mut Daemon) -> Result<()> {
        let what = format!("the {} stepped", T::NAME);
        self.wait(daemon, &what, |a| T::stepped(a) >= count)
    }
}

/// A topic the simulated robot publishes into the daemon, as a motor controller would
/// (`odometry`, `imu`).
trait RobotInput: umbra_msg::Topic {
    /// Samples of it the daemon has stepped, as its answer says.
    fn stepped(ack: &SimAck) -> u64;
    /// A sample of the robot at rest, unstamped: the one the daemon joins on in lockstep.
    fn at_rest() -> Self;
}

impl RobotInput for umbra_msg::Odometry {
    fn stepped(ack: &SimAck) -> u64 {
        ack.odometry
    }

    fn at_rest() -> Self {
        umbra_msg::Odometry {
            speed_mps: 0.0,
            yaw_rate_dps: 0.0,
            ..umbra_msg::Odometry::default()
        }
    }
}

impl RobotInput for umbra_msg::Imu {
    fn stepped(ack: &SimAck) -> u64 {
        ack.imu
    }

    fn at_rest() -> Self {
        umbra_msg::Imu {
            rate_x_dps: 0.0,
            rate_y_dps: 0.0,
            rate_z_dps: 0.0,
            accel_x_mps2: 0.0,
            accel_y_mps2: 0.0,
            accel_z_mps2: crate::robot::GRAVITY_MPS2,
            ..umbra_msg::Imu::default()
        }
    }
}

/// A robot input on its publisher at its rate: in lockstep the daemon joins it before the
/// world moves ([`Lockstep::join`]) and steps each sample before the world goes on.
struct RobotTopic<T: RobotInput> {
    out: TopicPublisher<T>,
    period_s: f64,
    /// When the next sample is due, sim seconds.
    next_s: f64,
    /// The last sample's number: sample 1 is the one the daemon joined on (in lockstep).
    seq: u64,
}

impl<T: RobotInput> RobotTopic<T> {
    /// Opens the topic at `rate_hz` and, in lockstep, has the daemon join it.
    fn open(
        client: &Client,
        bus: &BusConfig,
        rate_hz: f64,
        lockstep: Option<&mut Lockstep>,
        daemon: &mut Daemon,
    ) -> Result<Self> {
        let mut out = TopicPublisher::<T>::open(client.node(), bus)
            .with_context(|| format!("opening {}", T::NAME))?;
        if let Some(l) = lockstep {
            l.join(&mut out, daemon)?;
        }
        Ok(Self {
            out,
            period_s: 1.0 / rate_hz,
            next_s: 0.0,
            seq: 1,
        })
    }

    /// Whether a sample is due at `t`, sim seconds.
    fn due(&self, t: f64) -> bool {
        t >= self.next_s - 1e-9
    }

    /// Publishes `sample` as of `mono_ns`; in lockstep, once the daemon has stepped it.
    fn publish(
        &mut self,
        mut sample: T,
        mono_ns: u64,
        lockstep: Option<&mut Lockstep>,
        daemon: &mut Daemon,
    ) -> Result<()> {
        self.seq += 1;
        *sample.header_mut() = umbra_msg::Header::new(self.seq, mono_ns, umbra_msg::UTC_UNKNOWN);
        self.out.publish(&sample);
        self.next_s += self.period_s;
        match lockstep {
            Some(l) => l.taken::<T>(self.seq, daemon),
            None => Ok(()),
        }
    }
}
