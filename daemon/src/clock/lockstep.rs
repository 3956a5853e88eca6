//! The daemon's side of the lockstep with a simulator (`[clock] lockstep`): the thread that
//! follows the simulator's `sim_clock` into the daemon's clock ([`SimClockFollower`]), how the
//! core loop moves the device threads' clocks after its own deadlines ([`DeviceClocks`]), and
//! what it tells the simulator on `sim_ack` ([`Acks`]).
//!
//! Every timing decision a device thread makes (a housekeeping round, a reopen after backoff,
//! the sonar bridge's trigger) follows the thread's own clock ([`ThreadClock`]). When the
//! simulator's clock moves, the core steps its own deadlines to it, then moves each thread's
//! clock in turn, the first thread first: a thread with nothing due by then only has its clock
//! set; one whose next wake has come is woken, and the next thread waits until it answers. A
//! thread that the core has seen do something (bytes, a report) since its last answer is waited
//! for too. Only then does the core acknowledge the time. So what the threads do at one
//! simulated time reaches the core in the same order in every run, and the simulator, which
//! waits for the acknowledgement, never moves on before the daemon has done what the time
//! implies (a reopened port is open when the simulator's next bytes come).
//!
//! Nothing here reads a clock but the follower, which sets it.

use std::ops::Range;

use std::time::Duration;

use crate::bus::{Bus, BusThread};
use crate::clock;
use crate::contract::CoreEvent;
use crate::device::{ClockAnswer, PortInput, ThreadClock};
use umbra_msg::device_state;

/// What the core loop knows of one device thread.
#[derive(Debug)]
struct Thread {
    clock: ThreadClock,
    /// Its devices' places in the `devices` topic.
    devices: Range<usize>,
    state: State,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// It may be doing something: it answers when it waits again.
    Busy,
    /// It waits, with everything up to `at_ns` done, until `next_ns` or bytes.
    Waiting { at_ns: u64, next_ns: u64 },
    /// Woken to act on its clock at `at_ns`: it answers when done.
    Woken { at_ns: u64 },
}

/// The device threads' clocks, moved by the core loop (see the module's text).
#[derive(Debug, Default)]
pub(crate) struct DeviceClocks {
    threads: Vec<Thread>,
    /// The time being handed out, and to which thread next.
    round: Option<(u64, usize)>,
}

impl DeviceClocks {
    /// Adds the clock of the next thread (its number is the number of threads before it),
    /// which owns `devices`.
    pub fn add(&mut self, clock: ThreadClock, devices: Range<usize>) {
        self.threads.push(Thread {
            clock,
            devices,
            state: State::Busy,
        });
    }

    /// The number the next thread added gets.
    pub fn next_thread(&self) -> usize {
        self.threads.len()
    }

    /// The core steps `event`: the thread it came from is busy until it answers.
    pub fn saw(&mut self, event: &CoreEvent) {
        let device = match event {
            CoreEvent::Gps(t) | CoreEvent::Sonar(t) => t.device,
            CoreEvent::Device(r) => r.index,
            _ => return,
        };
        for t in &mut self.threads {
            if t.devices.contains(&device) && matches!(t.state, State::Waiting { .. }) {
                t.state = State::Busy;
            }
        }
    }

    /// A thread waits again. An answer from before the time it was woken for is an old one.
    pub fn answered(&mut self, answer: ClockAnswer) {
        let Some(t) = self.threads.get_mut(answer.thread) else {
            return;
        };
        if let State::Woken { at_ns } = t.state {
            if answer.at_ns < at_ns {
                return;
            }
        }
        t.state = State::Waiting {
            at_ns: answer.at_ns,
            next_ns: answer.next_ns,
        };
    }

    /// Whether a time is being handed out.
    pub fn moving(&self) -> bool {
        self.round.is_some()
    }

    /// Starts handing out `now_ns` (the core's own deadlines are stepped to it).
    pub fn start(&mut self, now_ns: u64) {
        self.round = Some((now_ns, 0));
    }

    /// Hands the time out as far as it goes now: the time, once every thread has it.
    pub fn go_on(&mut self) -> Option<u64> {
        let (now_ns, next) = self.round.as_mut()?;
        while let Some(t) = self.threads.get_mut(*next) {
            match t.state {
                State::Busy | State::Woken { .. } => return None,
                State::Waiting { at_ns, next_ns } => {
                    if at_ns < *now_ns {
                        t.clock.set(*now_ns);
                        if next_ns <= *now_ns {
                            t.clock.wake();
                            t.state = State::Woken { at_ns: *now_ns };
                            return None;
                        }
                    }
                    *next += 1;
                }
            }
        }
        self.round.take().map(|(now_ns, _)| now_ns)
    }
}

/// In lockstep, what the core has done, told to the simulator on `sim_ack` after every step.
#[derive(Debug, Default)]
pub(crate) struct Acks {
    /// The clock the core's deadlines and the device threads' clocks have been moved to.
    now_ns: u64,
    serial_bytes: u64,
    frames: u64,
    odometry: u64,
    imu: u64,
    ports_lost: u64,
    devices_open: u64,
    seq: u64,
}

impl Acks {
    /// Nothing done yet, the clock at `now_ns`.
    pub fn new(now_ns: u64) -> Self {
        Self {
            now_ns,
            ..Self::default()
        }
    }

    /// Counts what `event` brought in, and acknowledges.
    pub fn stepped(&mut self, event: &CoreEvent, bus: &mut Bus) {
        match event {
            CoreEvent::Gps(t) | CoreEvent::Sonar(t) => match &t.input {
                PortInput::Read { bytes, .. } => self.serial_bytes += bytes.len() as u64,
                PortInput::Broken { .. } => self.ports_lost += 1,
                _ => {}
            },
            CoreEvent::Plane(_) | CoreEvent::Sight(_) => self.frames += 1,
            CoreEvent::Odometry(_) => self.odometry += 1,
            CoreEvent::Imu(_) => self.imu += 1,
            CoreEvent::Start { devices, .. } => {
                for r in devices {
                    self.device(r.index, r.entry.state);
                }
            }
            CoreEvent::Device(r) => self.device(r.index, r.entry.state),
            _ => {}
        }
        self.publish(bus);
    }

    /// Device `index` is in `state` now.
    fn device(&mut self, index: usize, state: u8) {
        let Some(bit) = u32::try_from(index).ok().and_then(|i| 1u64.checked_shl(i)) else {
            return;
        };
        let open = matches!(
            state,
            device_state::OPEN | device_state::RECEIVING | device_state::STALE
        );
        if open {
            self.devices_open |= bit;
        } else {
            self.devices_open &= !bit;
        }
    }

    /// Everything up to `now_ns` is done: acknowledges.
    pub fn reached(&mut self, now_ns: u64, bus: &mut Bus) {
        self.now_ns = now_ns;
        self.publish(bus);
    }

    fn publish(&mut self, bus: &mut Bus) {
        let Some(ack) = &mut bus.sim_ack else {
            return;
        };
        self.seq += 1;
        ack.publish(&umbra_msg::SimAck {
            header: umbra_msg::Header::new(self.seq, self.now_ns, umbra_msg::UTC_UNKNOWN),
            now_ns: self.now_ns,
            serial_bytes: self.serial_bytes,
            frames: self.frames,
            odometry: self.odometry,
            ports_lost: self.ports_lost,
            devices_open: self.devices_open,
            imu: self.imu,
        });
    }
}

/// A thread that follows the simulator's `sim_clock` topic into the daemon's clock.
pub(crate) struct SimClockFollower;

impl SimClockFollower {
    /// Starts it, on a node of its own (`umbrad-clock`).
    pub(crate) fn start(bus: umbra_msg::BusConfig) -> BusThread {
        use std::sync::atomic::Ordering;
        BusThread::spawn("umbrad-sim-clock", move |stopped| {
            let client =
                match umbra_msg::Client::connect_without_signal_handlers(&bus, "umbrad-clock") {
                    Ok(c) => c,
                    Err(e) => {
                        tracing::error!(error = %e, "lockstep: cannot join the bus");
                        return;
                    }
                };
            let mut clock = None;
            while !stopped.load(Ordering::Relaxed) {
                let Some(sub) = &clock else {
                    clock = client
                        .subscribe_when_available::<umbra_msg::SimClock>(Duration::from_millis(200))
                        .ok();
                    continue;
                };
                match sub.next(Duration::from_millis(100)) {
                    Ok(Some(c)) => {
                        // Every queued move, the latest last.
                        let mut latest = c.now_ns;
                        while let Ok(Some(c)) = sub.try_next() {
                            latest = latest.max(c.now_ns);
                        }
                        clock::drive(latest);
                    }
                    Ok(None) => {}
                    Err(e) => {
                        tracing::error!(error = %e, "lockstep: sim_clock");
                        std::thread::sleep(Duration::from_millis(100));
                    }
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::device::{DeviceReport, Inbox, PortTraffic};

    /// Two threads' clocks (devices 0 and 1..3), and what their threads were told.
    fn clocks() -> (DeviceClocks, Vec<crate::device::ClockSteps>) {
        let mut clocks = DeviceClocks::default();
        let answers = Inbox::new(|_: ClockAnswer| {});
        let mut steps = Vec::new();
        for devices in [0..1, 1..3] {
            let (clock, s) = ThreadClock::new(clocks.next_thread(), 0, answers.clone()).unwrap();
            clocks.add(clock, devices);
            steps.push(s);
        }
        (clocks, steps)
    }

    fn answer(thread: usize, at_ns: u64, next_ns: u64) -> ClockAnswer {
        ClockAnswer {
            thread,
            at_ns,
            next_ns,
        }
    }

    #[test]
    fn a_time_is_handed_out_once_every_thread_has_answered_and_done_what_is_due() {
        let (mut clocks, steps) = clocks();
        // Until a thread has answered once, nothing is known of it.
        clocks.start(10);
        assert_eq!(clocks.go_on(), None);
        clocks.answered(answer(0, 0, 100));
        assert_eq!(clocks.go_on(), None, "the second thread has not answered");
        clocks.answered(answer(1, 0, 15));
        assert_eq!(clocks.go_on(), Some(10));
        assert!(!clocks.moving());
        assert_eq!((steps[0].time_ns(), steps[1].time_ns()), (10, 10));
        // At 20 the second thread's time has come: the round waits for it. The first only has
        // its clock set.
        clocks.start(20);
        assert_eq!(clocks.go_on(), None);
        assert_eq!((steps[0].time_ns(), steps[1].time_ns()), (20, 20));
        // An answer from before it was woken is an old one.
        clocks.answered(answer(1, 10, 15));
        assert_eq!(clocks.go_on(), None);
        clocks.answered(answer(1, 20, 250));
        assert_eq!(clocks.go_on(), Some(20));
    }

    #[test]
    fn a_thread_seen_at_work_is_waited_for() {
        let (mut clocks, _steps) = clocks();
        clocks.answered(answer(0, 0, 100));
        clocks.answered(answer(1, 0, 100));
        let lost = CoreEvent::Gps(PortTraffic {
            device: 0,
            port: 0,
            input: PortInput::Broken { mono_ns: 5 },
        });
        clocks.saw(&lost);
        // A camera's report (no thread's device) changes nothing.
        clocks.saw(&CoreEvent::Device(Box::new(DeviceReport {
            index: 7,
            entry: umbra_msg::DeviceEntry::default(),
        })));
        clocks.start(10);
        assert_eq!(clocks.go_on(), None);
        clocks.answered(answer(0, 5, 50));
        assert_eq!(clocks.go_on(), Some(10));
    }
}
