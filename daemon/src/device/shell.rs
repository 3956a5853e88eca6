//! The device-thread shell: what every device thread that owns serial ports (the GPS
//! receiver's, the sonar ports') does the same way, written once. It starts the thread, runs a
//! current-thread tokio runtime of the device's own on it, opens and reopens the ports with
//! backoff ([`SerialPort`]), keeps the housekeeping beat (paths, silence, counter reports), and
//! is the fast path: bytes read are stepped on the thread's own copy of the domain (its
//! [`Lane`]), published on the lane's own publisher and notified in the same task, and only
//! then handed to the core as [`PortTraffic`]. In lockstep it only relays the traffic, on the
//! clock of its own that the core moves ([`super::ThreadClock`]). It is stopped and joined
//! when dropped.
//!
//! What differs between domains is the [`Work`]: how many ports, what to write when one opens
//! (the sonar bridge's status request), timers of its own (the bridge's trigger, a replayed
//! log's lines).

use std::sync::Arc;
use std::time::Duration;

use umbra_msg::BusConfig;

use super::serial::{PortRead, SerialPort};
use super::wait::{ClockSteps, Waiter, Wake, Woke};
use super::{PortInput, PortLink};
use crate::clock;

/// How often counters are reported, device paths checked and silence looked for.
const HOUSEKEEPING: Duration = Duration::from_millis(250);

/// Who publishes a device thread's samples.
#[derive(Debug, Clone)]
pub(crate) enum Role {
    /// The thread does, on `bus`, from the daemon's start at `start_ns` (the core's start
    /// time), connecting new subscribers every `refresh`.
    Publish {
        /// The bus.
        bus: BusConfig,
        /// The daemon's start, CLOCK_MONOTONIC ns.
        start_ns: u64,
        /// How often new subscribers are connected.
        refresh: Duration,
    },
    /// The core does (lockstep): the thread relays the traffic, on the clock of its own the
    /// core moves.
    Relay(ClockSteps),
}

impl Role {
    /// In lockstep, the thread's clock.
    pub(crate) fn steps(&self) -> Option<ClockSteps> {
        match self {
            Self::Relay(steps) => Some(steps.clone()),
            Self::Publish { .. } => None,
        }
    }
}

/// The thread's own copy of the domain the core steps on the same traffic, with the
/// publisher of its own it publishes on: everything between a read and the notify.
pub(crate) trait Lane {
    /// Bytes read on the domain's port `port` at `mono_ns`: whatever they complete is
    /// published now. True if anything was.
    fn read(&mut self, port: u8, bytes: &[u8], mono_ns: u64) -> bool;
    /// Any other input of port `port`.
    fn input(&mut self, port: u8, input: &PortInput);
    /// When the domain next has something to do with nothing read (daemon clock, ns).
    fn next_deadline_ns(&self) -> Option<u64>;
    /// The lane's publisher.
    fn out(&mut self) -> &mut dyn Publisher;
    /// When its next connection refresh is due (daemon clock, ns).
    fn refresh_at_ns(&self) -> u64;
}

/// A lane's publisher, as the shell keeps it between samples.
pub(crate) trait Publisher {
    /// A wake that published nothing: the next sample is loaned ahead.
    fn idle(&mut self, now_ns: u64);
    /// New subscribers are connected, when that is due.
    fn refresh(&mut self, now_ns: u64);
}

/// One port of a device thread: its link to the core, and the serial port behind it (none for
/// a replayed log, whose bytes the domain's [`Work`] feeds).
pub(crate) struct ThreadPort {
    /// The link.
    pub link: PortLink,
    /// The port.
    pub serial: Option<SerialPort>,
}

/// What the domain adds to the shell's loop. Each call gets the thread's [`Io`].
pub(crate) trait Work {
    /// The domain's lane.
    type Lane: Lane;
    /// Port `port` has just opened.
    fn opened(&mut self, _port: usize, _io: &mut Io<'_, Self::Lane>) {}
    /// The domain's own timers, at `now_ns`.
    fn due(&mut self, _now_ns: u64, _io: &mut Io<'_, Self::Lane>) {}
    /// When the next of them is (daemon clock, ns).
    fn next_ns(&self) -> Option<u64> {
        None
    }
}

/// The thread's lane (when it publishes) and ports, as the domain's [`Work`] acts on them.
pub(crate) struct Io<'a, L> {
    lane: &'a mut Option<L>,
    ports: &'a mut [ThreadPort],
}

impl<L: Lane> Io<'_, L> {
    /// Steps `input` of port `i` on the lane, then tells the core.
    pub fn forward(&mut self, i: usize, input: PortInput) {
        let link = &self.ports[i].link;
        if let Some(lane) = self.lane.as_mut() {
            lane.input(link.port(), &input);
        }
        link.send(input);
    }

    /// Bytes read on port `i` at `mono_ns`: published first, then to the core.
    pub fn received(&mut self, i: usize, bytes: &[u8], mono_ns: u64) {
        let link = &mut self.ports[i].link;
        let published = self
            .lane
            .as_mut()
            .is_some_and(|lane| lane.read(link.port(), bytes, mono_ns));
        link.received(bytes, mono_ns);
        if !published {
            if let Some(lane) = self.lane.as_mut() {
                lane.out().idle(mono_ns);
            }
        }
    }

    /// Writes `command` to port `i` and reports it whether or not the write went through (a
    /// sonar trigger starts its cycle either way).
    pub fn command(&mut self, i: usize, command: &[u8]) {
        let ThreadPort { link, serial } = &mut self.ports[i];
        if let Some(serial) = serial {
            serial.write(command, &mut link.tracker);
        }
        self.forward(
            i,
            PortInput::Wrote {
                mono_ns: clock::now_ns(),
                bytes: command.to_vec(),
            },
        );
    }
}

/// A device thread's state: the lane, the ports, the domain's work.
pub(crate) struct Shell<W: Work> {
    lane: Option<W::Lane>,
    ports: Vec<ThreadPort>,
    work: W,
    housekeeping_at_ns: u64,
}

impl<W: Work> Shell<W> {
    /// A thread that publishes on `lane` (none: it relays), on `ports`.
    pub fn new(lane: Option<W::Lane>, ports: Vec<ThreadPort>, work: W) -> Self {
        Self {
            lane,
            ports,
            work,
            housekeeping_at_ns: 0,
        }
    }

    fn io(&mut self) -> (Io<'_, W::Lane>, &mut W) {
        let io = Io {
            lane: &mut self.lane,
            ports: &mut self.ports,
        };
        (io, &mut self.work)
    }

    /// Runs until `stop` is raised.
    async fn run(mut self, mut waiter: Waiter) {
        let mut buf = [0u8; 1024];
        loop {
            let now_ns = clock::now_ns();
            self.due(now_ns);
            let (mut io, work) = self.io();
            work.due(now_ns, &mut io);
            if let Some(lane) = &mut self.lane {
                lane.out().refresh(now_ns);
            }
            self.housekeeping(now_ns);
            for i in 0..self.ports.len() {
                let ThreadPort { link, serial } = &mut self.ports[i];
                if serial
                    .as_mut()
                    .is_some_and(|s| s.reopen_if_due(&mut link.tracker))
                {
                    let (mut io, work) = self.io();
                    work.opened(i, &mut io);
                }
            }
            let until_ns = self.wake_at_ns();
            let ports = &mut self.ports;
            let woke = waiter
                .wait(
                    |cx| {
                        for (i, ThreadPort { link, serial }) in ports.iter_mut().enumerate() {
                            let Some(serial) = serial else { continue };
                            if let std::task::Poll::Ready(read) =
                                serial.poll_read(cx, &mut buf, &mut link.tracker)
                            {
                                return std::task::Poll::Ready((i, read));
                            }
                        }
                        std::task::Poll::Pending
                    },
                    until_ns,
                )
                .await;
            match woke {
                Woke::Stop => return,
                Woke::Timeout => {}
                Woke::Read {
                    port,
                    read: PortRead::Bytes { n, mono_ns },
                } => self.io().0.received(port, &buf[..n], mono_ns),
                Woke::Read {
                    port,
                    read: PortRead::Lost,
                } => self.io().0.forward(
                    port,
                    PortInput::Broken {
                        mono_ns: clock::now_ns(),
                    },
                ),
            }
        }
    }

    /// The lane's deadline (the receiver's quiet line or stale fix, a sonar cycle to close),
    /// when it has passed: a step of the first port's traffic.
    fn due(&mut self, now_ns: u64) {
        let due = self
            .lane
            .as_ref()
            .and_then(Lane::next_deadline_ns)
            .is_some_and(|due| due <= now_ns);
        if due && !self.ports.is_empty() {
            self.io().0.forward(0, PortInput::Due { mono_ns: now_ns });
        }
    }

    /// Housekeeping, when it is due: every port's path (a changed one breaks its stream), its
    /// silence, a counter report; the next sample loaned ahead.
    fn housekeeping(&mut self, now_ns: u64) {
        if now_ns < self.housekeeping_at_ns {
            return;
        }
        self.housekeeping_at_ns = now_ns + HOUSEKEEPING.as_nanos() as u64;
        for i in 0..self.ports.len() {
            let ThreadPort { link, serial } = &mut self.ports[i];
            if serial
                .as_mut()
                .is_some_and(|s| s.check_path(&mut link.tracker))
            {
                self.io()
                    .0
                    .forward(i, PortInput::Broken { mono_ns: now_ns });
            }
            self.ports[i].link.housekeeping();
        }
        if let Some(lane) = &mut self.lane {
            lane.out().idle(now_ns);
        }
    }

    /// When the thread must next wake with nothing read: housekeeping, the lane's deadline and
    /// refresh, the domain's timers, a port's reopening.
    fn wake_at_ns(&self) -> u64 {
        let lane = self.lane.as_ref();
        let deadline = lane.and_then(Lane::next_deadline_ns);
        let refresh = lane.map(Lane::refresh_at_ns);
        let retries = self
            .ports
            .iter()
            .filter_map(|p| p.serial.as_ref().and_then(SerialPort::retry_at_ns));
        [
            Some(self.housekeeping_at_ns),
            deadline,
            refresh,
            self.work.next_ns(),
        ]
        .into_iter()
        .flatten()
        .chain(retries)
        .min()
        .unwrap_or(self.housekeeping_at_ns)
    }
}

/// Why a device thread did not start.
#[derive(Debug, thiserror::Error)]
#[error("cannot start the {what} thread: {detail}")]
pub struct ThreadError {
    /// `gps`, `sonar`, `device clock`.
    pub what: &'static str,
    /// Why.
    pub detail: String,
}

/// A device's thread: stopped through its [`Wake`] and joined when dropped.
pub struct DeviceThread {
    what: &'static str,
    wake: Arc<Wake>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl DeviceThread {
    /// Starts the thread `umbrad-<what>`: on it, `make` makes what the thread owns (ports and
    /// publishers are not `Send`, so they are made there), then the [`Shell`] runs on a
    /// current-thread tokio runtime of its own until the thread is dropped. In lockstep,
    /// `steps` is the thread's clock: it reads its time there and answers every time it waits.
    /// Returns once `make` has succeeded, or with its error.
    pub(crate) fn spawn<W: Work, E: std::fmt::Display>(
        what: &'static str,
        steps: Option<ClockSteps>,
        make: impl FnOnce() -> Result<Shell<W>, E> + Send + 'static,
    ) -> Result<Self, ThreadError> {
        let failed = |detail: String| ThreadError { what, detail };
        let wake = Arc::new(Wake::new().map_err(|e| failed(format!("eventfd: {e}")))?);
        let (up_tx, up) = std::sync::mpsc::channel();
        let stop = Arc::clone(&wake);
        let thread = std::thread::Builder::new()
            .name(format!("umbrad-{what}"))
            .spawn(move || {
                if let Some(steps) = &steps {
                    clock::follow(steps.time());
                }
                let started = tokio::runtime::Builder::new_current_thread()
                    .enable_io()
                    .build()
                    .map_err(|e| format!("tokio runtime: {e}"))
                    .and_then(|runtime| {
                        let shell = make().map_err(|e| e.to_string())?;
                        let waiter = {
                            let _entered = runtime.enter();
                            Waiter::new(Arc::clone(&stop), steps)
                                .map_err(|e| format!("waiter: {e}"))?
                        };
                        Ok((runtime, shell, waiter))
                    });
                match started {
                    Ok((runtime, shell, waiter)) => {
                        let _ = up_tx.send(Ok(()));
                        runtime.block_on(shell.run(waiter));
                    }
                    Err(e) => {
                        let _ = up_tx.send(Err(e));
                    }
                }
            })
            .map_err(|e| failed(format!("spawn: {e}")))?;
        let running = Self {
            what,
            wake,
            thread: Some(thread),
        };
        match up.recv() {
            Ok(Ok(())) => Ok(running),
            Ok(Err(e)) => Err(failed(e)),
            Err(_) => Err(failed("it ended at its start".into())),
        }
    }
}

impl Drop for DeviceThread {
    fn drop(&mut self) {
        self.wake.raise();
        if let Some(thread) = self.thread.take() {
            if thread.join().is_err() {
                tracing::error!("the {} thread panicked", self.what);
            }
        }
    }
}
