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
use umbrad::bus::TopicPublisher;
use umbrad::geo::{EnuFrame, Geodetic};

use crate::camera::{CameraFault, CameraSim};
use crate::daemon::{find_binary, Daemon, DaemonSetup};
use crate::frames::FrameThread;
use crate::gps::{GpsSim, Truth};
use crate::pty::SerialDevice;
use crate::report::{self, Published, RunInfo, Source, Track, TrackSample};
use crate::robot::{Command, Encoders, InertialUnit, Robot};
use crate::scenario::{FaultKind, Scenario};
use crate::setup::{self, UTC_START, UTC_START_UNIX_S};
use crate::sonar::{SonarFault, SonarParams, SonarSim};
use crate::world::Pose;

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

fn run_in(
    scenario: &Scenario,
    path: &Path,
    options: &Options,
    seed: u64,
    dir: &Path,
) -> Result<Outcome, RunError> {
    let frame: EnuFrame = scenario.frame();
    let datum_h_m = scenario.datum.alt_m;
    let world = setup::world(scenario);
    let footprint = setup::footprint(scenario);
    let height_m = scenario.robot.height_m;

    // The devices.
    let mut gps_port = SerialDevice::new(&dir.join("gps.tty"))?;
    let mut gps = GpsSim::new(scenario.gps, seed, UTC_START)
        .map_err(|e| RunError::Scenario(format!("{}: gps.{e}", path.display())))?;
    let params: Vec<SonarParams> = scenario.sonar.iter().map(setup::sonar).collect();
    let mut sonars: Vec<(String, Sonar)> = Vec::new();
    for (i, (s, p)) in scenario.sonar.iter().zip(&params).enumerate() {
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

    // The cameras: their frames are rendered on a thread of their own (see `frames`).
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
    let mut cameras: Vec<Camera> = scenario
        .camera
        .iter()
        .map(|c| Camera {
            name: c.name.clone(),
            period_s: 1.0 / c.fps,
            next_s: 0.0,
            fault: None,
        })
        .collect();

    // The daemon.
    let domain = options.domain.clone().unwrap_or_else(own_domain);
    let mut bus = BusConfig::with_domain(&domain);
    if let Some(root) = &options.root {
        bus.root = root.clone();
    }
    let ports: Vec<&Path> = sonars.iter().map(|(_, s)| s.port.link()).collect();
    let daemon_setup = DaemonSetup {
        domain: domain.clone(),
        root: bus.root.clone(),
        gps: Some((gps_port.link().to_path_buf(), scenario.gps.baud)),
        sonar_toml: setup::daemon_sonar(scenario, &params, &ports),
        cameras: setup::daemon_cameras(scenario),
        route: setup::route(scenario),
        fusion: setup::daemon_fusion(scenario),
        overrides: scenario.daemon.clone(),
    };
    // The daemon's clock and the simulation's agree from here: simulated time t is the
    // daemon's `origin + t`, reached at wall time `wall0 + t / speed`.
    let speed = options.speed;
    let origin_ns = umbra_msg::mono_now_ns();
    let wall0 = Instant::now();
    let mut overrides = daemon_setup.overrides.clone();
    if options.max {
        let mut clock = toml::Table::new();
        clock.insert("lockstep".into(), true.into());
        overrides.insert("clock".into(), clock.into());
    } else if speed != 1.0 {
        let mut clock = toml::Table::new();
        clock.insert("rate".into(), speed.into());
        clock.insert("origin_mono_ns".into(), (origin_ns as i64).into());
        overrides.insert("clock".into(), clock.into());
    }
    let daemon_setup = DaemonSetup {
        overrides,
        ..daemon_setup
    };
    let config_path = dir.join("umbrad.toml");
    let text = daemon_setup.config_toml()?;
    // The daemon's own checks, before it starts: a bad `[daemon]` table is the scenario's.
    umbrad::config::Config::parse(&text, &config_path, dir).map_err(|e| {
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
        l.wait_for_ports(&client, 1 + sonars.len() + cameras.len(), &mut daemon)?;
    }

    if options.status {
        eprintln!(
            "umbra-sim: {} (seed {seed}) on bus domain {domain}: `umbractl --domain {domain} watch` \
             shows the daemon's topics",
            scenario.name
        );
    }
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
    // connects new subscribers every `[bus] refresh_ms` of wall time): what it publishes from
    // the first step on is then seen in every run alike.
    let mut early: (VecDeque<Guidance>, VecDeque<Position>) = Default::default();
    if let Some(l) = &mut lockstep {
        l.wait_delivered(&guidance, &mut early.0, &mut daemon)?;
        l.wait_delivered(&positions, &mut early.1, &mut daemon)?;
    }
    let mut truth_out =
        TopicPublisher::<SimTruth>::open(client.node(), &bus).context("opening sim_truth")?;
    let mut odometry = RobotTopic::<umbra_msg::Odometry>::open(
        &client,
        &bus,
        scenario.robot.odometry.rate_hz,
        lockstep.as_mut(),
        &mut daemon,
    )?;
    let mut imu = match setup::imu(scenario) {
        Some((params, rate_hz)) => Some((
            RobotTopic::<umbra_msg::Imu>::open(
                &client,
                &bus,
                rate_hz,
                lockstep.as_mut(),
                &mut daemon,
            )?,
            InertialUnit::new(params, seed.wrapping_add(11)),
        )),
        None => None,
    };
    let frames_out = if cameras.is_empty() {
        None
    } else {
        Some(FrameThread::start(
            &bus,
            world.clone(),
            camera_sims,
            lockstep.is_some(),
        )?)
    };

    let start = &scenario.robot.start;
    let mut robot = Robot::new(
        setup::robot(scenario),
        start.east_m,
        start.north_m,
        start.heading_deg,
    );
    let mut encoders = Encoders::new(
        setup::odometry(scenario),
        scenario.robot.track_width_m,
        seed.wrapping_add(7),
    );

    // The daemon took a moment to start: the simulation begins where the clock is now, the
    // robot at rest until then.
    let t_start = if lockstep.is_some() {
        0.0
    } else {
        ((wall0.elapsed().as_secs_f64() * speed) / STEP_S).ceil() * STEP_S
    };
    let gps_period = gps.period_s();
    let first_epoch_s = (t_start / gps_period).ceil() * gps_period;
    let utc0_ns = UTC_START_UNIX_S * 1_000_000_000;
    let mut command: Option<Command> = None;
    let world_start_ns = origin_ns + (t_start * 1e9).round() as u64;
    // The truth of the last seconds, by the daemon's clock, to set each position beside.
    let mut recent_truth: VecDeque<(u64, [f64; 2])> = VecDeque::new();
    let mut latency = SwitchLatency::default();
    let mut track = Track {
        samples: Vec::new(),
    };
    let mut collisions = 0u32;
    let mut colliding = false;
    let (mut next_epoch_s, mut next_truth_s) = (first_epoch_s, t_start);
    odometry.next_s = t_start;
    if let Some((topic, _)) = &mut imu {
        topic.next_s = t_start;
    }
    for (_, s) in &mut sonars {
        s.next_s = t_start;
    }
    // Cameras with the same rate take their frames in turn, not in the same step.
    let n_cameras = cameras.len().max(1) as f64;
    for (i, c) in cameras.iter_mut().enumerate() {
        c.next_s = t_start + c.period_s * i as f64 / n_cameras;
    }
    let mut max_lag_s = 0.0f64;
    let mut reached = 0usize;
    let mut done_at: Option<f64> = None;
    let mut last_error_m = f64::NAN;
    let mut last_source = Source::None;
    let mut next_status = Instant::now();
    let mut truth_seq = 0u64;
    let total = scenario.route.waypoint.len();
    let stderr_tty = std::io::stderr().is_terminal();
    let mut t = t_start;
    let mut fault_active = vec![false; scenario.fault.len()];
    let mut ended = None;
    while t < scenario.duration_s {
        if let Some(l) = &mut lockstep {
            // The daemon's clock moves to t, and its deadlines up to t are stepped.
            l.advance(origin_ns + (t * 1e9).round() as u64, &mut daemon)?;
        } else {
            // The step at t happens at wall0 + t / speed.
            let due = wall0 + Duration::from_secs_f64(t / speed);
            match due.checked_duration_since(Instant::now()) {
                Some(wait) => std::thread::sleep(wait),
                None => {
                    max_lag_s =
                        max_lag_s.max(Instant::now().duration_since(due).as_secs_f64() * speed)
                }
            }
        }
        if INTERRUPTED.load(Ordering::Relaxed) {
            break;
        }
        if let Some(status) = daemon.exited() {
            ended = Some(status);
            break;
        }
        // What the daemon said.
        while let Some(g) = match early.0.pop_front() {
            Some(g) => Some(g),
            None => guidance.try_next().context("reading guidance")?,
        } {
            if g.command == cmd::ARRIVED {
                reached = total;
                done_at.get_or_insert(t);
            } else if g.waypoint_index >= 0 {
                reached = reached.max(g.waypoint_index as usize);
            }
            command = Some(Command {
                guidance: g,
                at_s: t,
            });
        }
        let state = robot.state();
        let pose = Pose {
            e: state.e,
            n: state.n,
            heading_deg: state.heading_deg,
        };
        let clearance = world.clearance_m(&pose, &footprint, height_m);
        let collision = world.collides(&pose, &footprint, height_m);
        if collision && !colliding {
            collisions += 1;
        }
        colliding = collision;
        let zone = setup::zone_at(scenario, [state.e, state.n]);
        let now_ns = origin_ns + (t * 1e9).round() as u64;
        recent_truth.push_back((now_ns, [state.e, state.n]));
        while recent_truth.len() > TRUTH_HISTORY {
            recent_truth.pop_front();
        }
        while let Some(f) = fixes.try_next().context("reading gps")? {
            latency.gps(&f);
        }
        while let Some(p) = match early.1.pop_front() {
            Some(p) => Some(p),
            None => positions.try_next().context("reading position")?,
        } {
            latency.position(&p);
            // What the daemon said before the world began (its start, which a subscriber sees
            // or not depending on when it connected) is not part of the run.
            if p.header.mono_ns <= world_start_ns {
                continue;
            }
            let Some(truth) = truth_at(&recent_truth, p.header.mono_ns) else {
                continue;
            };
            let (e, n) = if p.lat_deg.is_finite() && p.lon_deg.is_finite() {
                let enu = frame.to_enu(&Geodetic {
                    lat_deg: p.lat_deg,
                    lon_deg: p.lon_deg,
                    h_m: datum_h_m,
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
                last_error_m = (e - truth[0]).hypot(n - truth[1]);
            }
            last_source = published.source;
            track.samples.push(TrackSample {
                t_s: t,
                truth,
                heading_deg: state.heading_deg,
                published: Some(published),
                clearance_m: clearance,
                collision,
                zone: setup::zone_at(scenario, truth),
            });
        }

        // Faults, as they begin and end.
        for (f, was) in scenario.fault.iter().zip(&mut fault_active) {
            let active = t >= f.at_s && t < f.end_s();
            if active == *was {
                continue;
            }
            *was = active;
            match f.kind {
                FaultKind::GpsUnplugged if active => match &mut lockstep {
                    Some(l) => l.unplug(&mut gps_port, &mut daemon)?,
                    None => gps_port.unplug(),
                },
                // The daemon reopens it after its backoff (in lockstep, when its clock says).
                FaultKind::GpsUnplugged => gps_port.plug()?,
                FaultKind::SonarStuck | FaultKind::SonarSilent => {
                    let Some((_, s)) = sonars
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
                    let Some(c) = cameras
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

        // The sensors.
        if t >= next_epoch_s - 1e-9 {
            let g = frame.to_geodetic(umbrad::geo::Enu {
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
            let shadow = setup::shadow_at(scenario, [state.e, state.n]);
            let epoch = gps.epoch(next_epoch_s, &truth, shadow.as_ref(), None);
            next_epoch_s += gps.period_s();
            // One device at a time in lockstep: the daemon steps what each sends in the order
            // it was sent, the same in every run.
            match &mut lockstep {
                Some(l) => {
                    l.send(&mut gps_port, &epoch.bytes);
                    l.settle(&gps_port, &sonars, &mut daemon)?;
                }
                None => gps_port.send(&epoch.bytes),
            }
        }
        for i in 0..sonars.len() {
            let s = &mut sonars[i].1;
            if t >= s.next_s - 1e-9 {
                let (bytes, _) = s.sim.reading(&world, &pose);
                s.next_s += s.sim.period_s();
                match &mut lockstep {
                    Some(l) => {
                        l.send(&mut s.port, &bytes);
                        l.settle(&gps_port, &sonars, &mut daemon)?;
                    }
                    None => s.port.send(&bytes),
                }
            }
        }
        let mono_ns = origin_ns + (t * 1e9) as u64;
        if let Some(out) = &frames_out {
            for (i, c) in cameras.iter_mut().enumerate() {
                if t >= c.next_s - 1e-9 {
                    out.take(i, pose, mono_ns, c.fault);
                    c.next_s += c.period_s;
                    // In lockstep the daemon solves it before anything else happens.
                    if let Some(l) = &mut lockstep {
                        l.planes(out.published(), &mut daemon)?;
                    }
                }
            }
        }
        if odometry.due(t) {
            let o = encoders.read(robot.wheels_m(), t);
            odometry.publish(o, mono_ns, lockstep.as_mut(), &mut daemon)?;
        }
        if let Some((topic, unit)) = &mut imu {
            if topic.due(t) {
                let i = unit.read(&state, t);
                topic.publish(i, mono_ns, lockstep.as_mut(), &mut daemon)?;
            }
        }
        if t >= next_truth_s - 1e-9 {
            let g = frame.to_geodetic(umbrad::geo::Enu {
                e: state.e,
                n: state.n,
                u: 0.0,
            });
            truth_seq += 1;
            let truth = SimTruth {
                header: umbra_msg::Header::new(
                    truth_seq,
                    mono_ns,
                    utc0_ns + (t * 1e9).round() as i64,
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
                clearance_m: clearance,
                collisions,
                zone: zone.map_or(-1, |z| z as i32),
            };
            truth_out.publish(&truth);
            track.samples.push(TrackSample {
                t_s: t,
                truth: [state.e, state.n],
                heading_deg: state.heading_deg,
                published: None,
                clearance_m: clearance,
                collision,
                zone,
            });
            next_truth_s += TRUTH_PERIOD_S;
        }
        if options.status && Instant::now() >= next_status {
            let line = status_line(
                t,
                reached,
                total,
                command.as_ref(),
                last_source,
                last_error_m,
                clearance,
            );
            let mut err = std::io::stderr();
            if stderr_tty {
                let _ = write!(err, "\r{line}\x1b[K");
            } else {
                let _ = writeln!(err, "{line}");
            }
            next_status =
                Instant::now() + Duration::from_millis(if stderr_tty { 200 } else { 5000 });
        }

        robot.step(command.as_ref(), t + STEP_S, STEP_S);
        t += STEP_S;
        if done_at.is_some_and(|d| t >= d + AFTER_DONE_S) {
            break;
        }
    }
    if options.status && stderr_tty {
        let _ = writeln!(std::io::stderr());
    }
    let wall = wall0.elapsed().as_secs_f64();
    let frames = frames_out.map(FrameThread::finish).unwrap_or_default();
    if options.status {
        if let Some(line) = frames.summary() {
            eprintln!("umbra-sim: {line}");
        }
    } else if let Some(e) = &frames.first_error {
        eprintln!(
            "umbra-sim: {} camera frames not published: {e}",
            frames.errors
        );
    }
    if max_lag_s > LAG_WARNING_S {
        eprintln!(
            "umbra-sim: the simulation fell up to {max_lag_s:.2} s of simulated time behind the \
             daemon's clock: the machine could not keep up with --speed {speed}"
        );
    }
    daemon.stop(Duration::from_secs(5));
    if let Some(status) = ended {
        return Err(anyhow::anyhow!(
            "the daemon ended during the run ({status}):\n{}",
            daemon.log_tail(20)
        )
        .into());
    }

    let info = RunInfo {
        scenario: scenario.name.clone(),
        seed,
        sim_time_s: t,
        wall_time_s: wall,
        waypoints_total: total,
        waypoints_reached: reached,
        route_done: done_at.is_some(),
    };
    let zones = setup::zones(scenario);
    let mut summary = report::summarize(&info, &track, &zones, Vec::new());
    let checks = setup::Checks {
        ellipse_95: report::ellipse_95(&track),
        source_samples: report::source_samples(&track),
        switch_latencies_s: latency.done,
    };
    summary.expectations = setup::expectations(scenario, &summary, &checks);
    Ok(Outcome { summary, track })
}

/// The run drawn as SVG.
pub fn plot(scenario: &Scenario, outcome: &Outcome) -> String {
    report::plot_svg(&setup::plot_scene(scenario), &outcome.track)
}

/// The driven (true) track as GPX.
pub fn gpx(scenario: &Scenario, outcome: &Outcome) -> String {
    let d = scenario.datum;
    report::gpx(
        umbrad::geo::Geodetic {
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
