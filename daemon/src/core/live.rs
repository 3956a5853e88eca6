//! The live daemon: opens the bus, has each domain start its device tasks, and runs the one
//! loop that steps the [`Core`] on their events and on the deadlines the core asks for,
//! publishing on the bus and, with `--record`, writing every event to the record first.
//!
//! Readiness is a flag of the loop: the daemon is ready once every device has been tried (its
//! task reported its first open attempt) or [`FIRST_ATTEMPT_GRACE`] passed, so that the first
//! STATUS line and `umbractl devices` say something true.

use std::future::Future;
use std::time::Duration;

use crate::clock;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinSet;

use super::{ControlEvent, Core, CoreEvent};
use crate::bus::{Bus, Offered};
use crate::clock::lockstep::{Acks, DeviceClocks, SimClockFollower};
use crate::config::Config;
use crate::device::{
    ClockAnswer, DeviceRegistry, DeviceReport, DeviceThread, Inbox, Role, ThreadClock, ThreadError,
};
use crate::fusion::follow::{imu_input, odometry_input, InputFollower};
use crate::laser::event::CameraEvent;
use crate::record::Recorder;
use crate::service::ServiceManager;
use crate::{gps, sonar, RunError};

/// How long stopping tasks may take before they are aborted.
const STOP_GRACE: Duration = Duration::from_millis(1500);
/// How long readiness waits for every device task's first open attempt.
const FIRST_ATTEMPT_GRACE: Duration = Duration::from_secs(5);
/// How often the status line (sd_notify `STATUS=`) is rebuilt and, when it changed, sent.
const STATUS_INTERVAL: Duration = Duration::from_secs(1);

/// Runs the daemon until `shutdown` completes (see [`crate::run`]).
pub(crate) async fn run(
    config: Config,
    shutdown: impl Future<Output = ()>,
    ready: impl FnOnce(),
    recorder: Option<Recorder>,
) -> Result<(), RunError> {
    clock::init(&config.clock);
    if config.clock.rate != 1.0 {
        tracing::warn!(
            rate = config.clock.rate,
            "the daemon's clock runs faster than real time ([clock] rate): a simulator's setting"
        );
    }
    // The receiver's own thread publishes `gps`, and the sonar thread `obstacles`, except in
    // lockstep, where the core steps them on the simulator's time ([`gps::task`],
    // [`sonar::task`]).
    let threads_publish = !config.clock.lockstep;
    let offered = Offered::of(&config);
    let offered = Offered {
        gps: !(threads_publish && config.gps.is_some()),
        obstacles: offered.obstacles && !threads_publish,
        ..offered
    };
    let mut bus = Bus::open(&config.bus.bus_config(), offered)?;
    // In lockstep the daemon's time is the simulator's: follow it, and start once it ticks.
    let clock_follower = if config.clock.lockstep {
        let follower = SimClockFollower::start(config.bus.bus_config());
        if tokio::time::timeout(SIM_CLOCK_WAIT, clock::sleep_until(1))
            .await
            .is_err()
        {
            return Err(RunError::NoSimClock {
                domain: config.bus.domain.clone(),
            });
        }
        Some(follower)
    } else {
        None
    };
    let control = bus.control_server(&config.bus.bus_config())?;
    tracing::info!(
        domain = %config.bus.domain,
        root = %config.bus.root.display(),
        node = %bus.node_name(),
        "bus open"
    );

    let (events_tx, mut events) = mpsc::unbounded_channel();
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut tasks = JoinSet::new();
    let mut registry = DeviceRegistry::new(inbox(&events_tx, |r| CoreEvent::Device(Box::new(r))));
    // In lockstep the clock stands at the simulator's first time now.
    let start_ns = clock::now_ns();
    // In lockstep each device thread gets a clock of its own, which this loop moves.
    let mut device_clocks = DeviceClocks::default();
    let mut device_thread = |registry: &mut DeviceRegistry, spawn: &DeviceSpawn<'_>| {
        let (role, clock) = device_role(
            &config,
            threads_publish,
            start_ns,
            &events_tx,
            &device_clocks,
        )?;
        let first = registry.len();
        let thread = spawn(registry, role)?;
        if let Some(clock) = clock {
            device_clocks.add(clock, first..registry.len());
        }
        Ok::<_, RunError>(thread)
    };
    let gps_thread = config
        .gps
        .as_ref()
        .map(|gps| {
            device_thread(&mut registry, &|registry, role| {
                let traffic = inbox(&events_tx, CoreEvent::Gps);
                gps::task::spawn(gps, registry, traffic, role)
            })
        })
        .transpose()?;
    let sonar_thread = config
        .sonar
        .as_ref()
        .map(|sonar| {
            device_thread(&mut registry, &|registry, role| {
                let traffic = inbox(&events_tx, CoreEvent::Sonar);
                sonar::task::spawn(sonar, registry, traffic, role)
            })
        })
        .transpose()?;
    crate::laser::source::spawn(
        &config.camera,
        &config.bus.bus_config(),
        &mut registry,
        inbox(&events_tx, |e| match e {
            CameraEvent::Plane(p) => CoreEvent::Plane(Box::new(p)),
            CameraEvent::Sight(s) => CoreEvent::Sight(Box::new(s)),
        }),
        recorder.as_ref().and_then(Recorder::frame_sink),
        &stop_rx,
        &mut tasks,
    );
    // Wheel odometry and inertial samples from the motor controller (or a simulator), for
    // fusion.
    let inputs = config.gps.is_some().then(|| {
        [
            InputFollower::start(
                config.bus.bus_config(),
                inbox(&events_tx, CoreEvent::Odometry),
                odometry_input,
            ),
            InputFollower::start(
                config.bus.bus_config(),
                inbox(&events_tx, CoreEvent::Imu),
                imu_input,
            ),
        ]
    });
    let devices = registry
        .into_entries()
        .into_iter()
        .enumerate()
        .map(|(index, entry)| DeviceReport { index, entry })
        .collect();
    drop(events_tx);

    let mut service = ServiceManager::from_env();
    let mut core = Core::new(&config);
    let acks = std::cell::RefCell::new(Acks::new(start_ns));
    let step = |core: &mut Core, bus: &mut Bus, event: CoreEvent| {
        if let Some(recorder) = &recorder {
            recorder.write(clock::now_ns(), &event);
        }
        core.step(&event, bus);
        acks.borrow_mut().stepped(&event, bus);
    };
    step(
        &mut core,
        &mut bus,
        CoreEvent::Start {
            mono_ns: start_ns,
            devices,
        },
    );

    tokio::pin!(shutdown);
    let mut ready = Some(ready);
    let tried_by = tokio::time::Instant::now() + FIRST_ATTEMPT_GRACE;
    let mut status = String::new();
    let mut control_poll =
        tokio::time::interval(Duration::from_millis(umbra_msg::control::SERVER_POLL_MS));
    control_poll.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut refresh = tokio::time::interval(Duration::from_millis(config.bus.refresh_ms));
    refresh.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    // Pinged from this loop and nowhere else: if the loop stops, systemd sees it.
    let watchdog_period = service
        .watchdog_interval()
        .unwrap_or(Duration::from_secs(3600));
    let mut watchdog = tokio::time::interval(watchdog_period);
    // The status line for `systemctl status`, rebuilt on its own beat rather than after every
    // event: a fix's subscriber, woken on this CPU, would otherwise wait for the string.
    let mut status_tick = tokio::time::interval(STATUS_INTERVAL);
    status_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let stall_at = (config.debug.stall_core_after_s > 0.0).then(|| {
        tokio::time::Instant::now() + Duration::from_secs_f64(config.debug.stall_core_after_s)
    });
    let mut moves = clock::moves();
    loop {
        // In lockstep the deadlines are stepped as the simulator's clock reaches them.
        let deadline = core
            .next_deadline_ns()
            .filter(|_| moves.is_none())
            .map(clock::instant_at);
        tokio::select! {
            biased;
            _ = &mut shutdown => break,
            event = events.recv() => match event {
                Some(LoopEvent::Core(event)) => {
                    device_clocks.saw(&event);
                    step(&mut core, &mut bus, event);
                }
                Some(LoopEvent::Answer(answer)) => {
                    device_clocks.answered(answer);
                    if let Some(now) = device_clocks.go_on() {
                        acks.borrow_mut().reached(now, &mut bus);
                    }
                }
                // Every device task ended (they only end when told to): nothing left to do.
                None => break,
            },
            _ = sleep_until_opt(deadline) => {
                step(&mut core, &mut bus, CoreEvent::Tick { mono_ns: clock::now_ns() });
            }
            _ = clock_moved(&mut moves), if !device_clocks.moving() => {
                let now = clock::now_ns();
                loop {
                    // The receiver's and the array's time moves with the simulator's here, not
                    // on their threads.
                    let due = core.gps_due(now).or_else(|| core.sonar_due(now));
                    if let Some(due) = due.filter(|_| !threads_publish) {
                        step(&mut core, &mut bus, due);
                    } else if core.next_deadline_ns().is_some_and(|due| due <= now) {
                        step(&mut core, &mut bus, CoreEvent::Tick { mono_ns: now });
                    } else {
                        break;
                    }
                }
                // Then the device threads' clocks, one thread at a time.
                device_clocks.start(now);
                if let Some(now) = device_clocks.go_on() {
                    acks.borrow_mut().reached(now, &mut bus);
                }
            }
            _ = tokio::time::sleep_until(tried_by), if ready.is_some() => {
                tracing::warn!("not every device reported its first open attempt in time");
                if let Some(ready) = ready.take() {
                    become_ready(ready, &mut service);
                }
            }
            _ = refresh.tick() => bus.update_connections(),
            _ = control_poll.tick() => control.serve(|request| {
                let event = ControlEvent {
                    mono_ns: clock::now_ns(),
                    command: request.command,
                    payload: request.payload,
                };
                if let Some(recorder) = &recorder {
                    recorder.write(clock::now_ns(), &CoreEvent::Control(Box::new(event.clone())));
                }
                core.request(&event, &mut bus)
            }),
            _ = watchdog.tick(), if service.watchdog_interval().is_some() => service.watchdog(),
            _ = status_tick.tick(), if ready.is_none() => {
                let line = core.status_line();
                if line != status {
                    service.status(&line);
                    status = line;
                }
            }
            _ = sleep_until_opt(stall_at) => {
                tracing::error!("[debug] stall_core_after_s: blocking the core loop for good");
                loop {
                    std::thread::sleep(Duration::from_secs(3600));
                }
            }
        }
        if ready.is_some() && core.every_device_tried() {
            if let Some(ready) = ready.take() {
                become_ready(ready, &mut service);
            }
        }
    }
    service.stopping();
    tracing::info!("shutting down");
    stop(stop_tx, tasks).await;
    drop(gps_thread);
    drop(sonar_thread);
    // What the device threads and tasks sent before they stopped: a device thread publishes
    // before it tells the core, so its last samples may be out already. The core steps these
    // too, so that the record holds the event behind every sample published.
    while let Ok(event) = events.try_recv() {
        if let LoopEvent::Core(event) = event {
            step(&mut core, &mut bus, event);
        }
    }
    if let Some(recorder) = recorder {
        match recorder.finish() {
            Ok(events) => tracing::info!(events, "record closed"),
            Err(e) => tracing::error!(error = %e, "the record could not be closed"),
        }
    }
    drop(clock_follower);
    drop(inputs);
    // The bus is dropped here, which removes the daemon's iceoryx2 node.
    drop(control);
    drop(bus);
    Ok(())
}

/// What reaches the core loop from the daemon's threads and tasks.
enum LoopEvent {
    /// An event for the core.
    Core(CoreEvent),
    /// In lockstep, a device thread waits again (see [`DeviceClocks`]).
    Answer(ClockAnswer),
}

/// An inbox whose messages reach the core loop as `wrap(message)`.
fn inbox<T: 'static>(
    events: &mpsc::UnboundedSender<LoopEvent>,
    wrap: fn(T) -> CoreEvent,
) -> Inbox<T> {
    let events = events.clone();
    Inbox::new(move |message| {
        // The core only goes away at shutdown, when a lost message does not matter.
        let _ = events.send(LoopEvent::Core(wrap(message)));
    })
}

/// Starts a device thread, its trackers from the registry, in a role.
type DeviceSpawn<'a> = dyn Fn(&mut DeviceRegistry, Role) -> Result<DeviceThread, ThreadError> + 'a;

/// What a device thread does with its samples: publishes them, or in lockstep relays them on
/// a clock of its own, whose other side (the next of `clocks`) is returned for the loop.
fn device_role(
    config: &Config,
    threads_publish: bool,
    start_ns: u64,
    events: &mpsc::UnboundedSender<LoopEvent>,
    clocks: &DeviceClocks,
) -> Result<(Role, Option<ThreadClock>), RunError> {
    if threads_publish {
        let role = Role::Publish {
            bus: config.bus.bus_config(),
            start_ns,
            refresh: Duration::from_millis(config.bus.refresh_ms),
        };
        return Ok((role, None));
    }
    let events = events.clone();
    let answers = Inbox::new(move |a: ClockAnswer| {
        // The core only goes away at shutdown, when a lost answer does not matter.
        let _ = events.send(LoopEvent::Answer(a));
    });
    let (clock, steps) =
        ThreadClock::new(clocks.next_thread(), start_ns, answers).map_err(|e| ThreadError {
            what: "device clock",
            detail: format!("eventfd: {e}"),
        })?;
    Ok((Role::Relay(steps), Some(clock)))
}

fn become_ready(ready: impl FnOnce(), service: &mut ServiceManager) {
    ready();
    service.ready();
}

/// How long a lockstep daemon waits for the simulator's first clock.
const SIM_CLOCK_WAIT: Duration = Duration::from_secs(30);

/// In lockstep, waits for the simulator's clock to move; otherwise forever.
async fn clock_moved(moves: &mut Option<watch::Receiver<u64>>) {
    match moves {
        Some(rx) => {
            if rx.changed().await.is_err() {
                std::future::pending::<()>().await;
            }
        }
        None => std::future::pending().await,
    }
}

/// Sleeps until `at`, or forever when `None`.
async fn sleep_until_opt(at: Option<tokio::time::Instant>) {
    match at {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}

/// Stops the device tasks, aborting those that take longer than [`STOP_GRACE`].
async fn stop(stop_tx: watch::Sender<bool>, mut tasks: JoinSet<()>) {
    let _ = stop_tx.send(true);
    let stopped = tokio::time::timeout(STOP_GRACE, async {
        while let Some(result) = tasks.join_next().await {
            if let Err(e) = result {
                tracing::error!(error = %e, "device task failed");
            }
        }
    })
    .await;
    if stopped.is_err() {
        tracing::warn!("device tasks did not stop in time; aborting them");
        tasks.abort_all();
    }
}
