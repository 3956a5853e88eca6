//! How a device thread waits: on its ports, its stop flag, a deadline on the daemon's clock
//! (a `timerfd`, so that a deadline is kept to the microsecond, where tokio's own timer rounds
//! to the millisecond), and in lockstep the clock of its own that the core moves
//! ([`ThreadClock`]). All of it is registered with the thread's current-thread tokio runtime: a
//! wait is one `epoll_wait`.

use std::future::poll_fn;
use std::io;
use std::os::fd::{FromRawFd, OwnedFd, RawFd};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::task::{ready, Context, Poll};
use std::time::Duration;

use tokio::io::unix::AsyncFd;
use tokio::io::Interest;

use super::serial::PortRead;
use super::Inbox;
use crate::clock;

/// A flag another thread raises to wake a device thread in [`Waiter::wait`] (an eventfd):
/// raised, it stays raised (a stop flag for good; a [`ThreadClock`]'s until the thread has seen
/// it).
#[derive(Debug)]
pub struct Wake {
    fd: std::os::fd::OwnedFd,
}

impl Wake {
    /// A lowered flag.
    pub fn new() -> io::Result<Self> {
        use std::os::fd::FromRawFd;
        // SAFETY: eventfd takes no pointers; a non-negative result is a new fd we own.
        let fd = unsafe { libc::eventfd(0, libc::EFD_CLOEXEC | libc::EFD_NONBLOCK) };
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: `fd` was just created and is owned by nothing else.
        Ok(Self {
            fd: unsafe { std::os::fd::OwnedFd::from_raw_fd(fd) },
        })
    }

    /// Raises the flag.
    pub fn raise(&self) {
        use std::os::fd::AsRawFd;
        let one: u64 = 1;
        // SAFETY: writes 8 bytes from a u64 we own to our eventfd. A full counter (EAGAIN)
        // means it is raised already.
        unsafe {
            libc::write(
                self.fd.as_raw_fd(),
                (&one as *const u64).cast(),
                std::mem::size_of::<u64>(),
            )
        };
    }

    /// Lowers the flag.
    fn lower(&self) {
        use std::os::fd::AsRawFd;
        let mut count: u64 = 0;
        // SAFETY: reads 8 bytes into a u64 we own from our non-blocking eventfd; a lowered
        // flag gives EAGAIN.
        unsafe {
            libc::read(
                self.fd.as_raw_fd(),
                (&mut count as *mut u64).cast(),
                std::mem::size_of::<u64>(),
            )
        };
    }

    fn raw(&self) -> RawFd {
        use std::os::fd::AsRawFd;
        self.fd.as_raw_fd()
    }
}

/// In lockstep, the clock of one device thread, as the core loop holds it: the core moves it
/// to the simulator's time after its own deadlines, and wakes the thread when one of the
/// thread's own times (housekeeping, a reopen, a trigger) has come; the thread answers
/// ([`ClockAnswer`]) when it has done everything that time asks and waits again.
///
/// Without it a thread would look at the simulator's clock whenever it happened to wake, and
/// its timers would fire at a simulated time that depends on the machine: a reopen after an
/// unplug some tens of steps late in one run and not in the next.
#[derive(Debug)]
pub struct ThreadClock {
    time: Arc<AtomicU64>,
    wake: Arc<Wake>,
}

/// The thread's side of its [`ThreadClock`]: the time it reads ([`clock::now_ns`] on the
/// thread), the flag that wakes it when the time has moved, and where it answers.
#[derive(Debug, Clone)]
pub struct ClockSteps {
    thread: usize,
    time: Arc<AtomicU64>,
    wake: Arc<Wake>,
    answers: Inbox<ClockAnswer>,
    /// The clock when the thread's loop last went round (from a wait), ns.
    went_round_at_ns: std::cell::Cell<u64>,
}

/// A device thread waits again, with everything up to `at_ns` of its clock done.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClockAnswer {
    /// The thread's number (its [`ThreadClock`]'s, as the core loop made them).
    pub thread: usize,
    /// Its clock, ns.
    pub at_ns: u64,
    /// When it next has something to do with nothing read, ns.
    pub next_ns: u64,
}

impl ThreadClock {
    /// The clock of device thread number `thread`, at `now_ns`, answering to `answers`.
    pub fn new(
        thread: usize,
        now_ns: u64,
        answers: Inbox<ClockAnswer>,
    ) -> io::Result<(Self, ClockSteps)> {
        let time = Arc::new(AtomicU64::new(now_ns));
        let wake = Arc::new(Wake::new()?);
        let steps = ClockSteps {
            thread,
            time: Arc::clone(&time),
            wake: Arc::clone(&wake),
            answers,
            // Not yet: its first wait sends it round first.
            went_round_at_ns: std::cell::Cell::new(u64::MAX),
        };
        Ok((Self { time, wake }, steps))
    }

    /// Moves the thread's clock to `now_ns` (while it waits: it reads the time only when it
    /// wakes).
    pub fn set(&self, now_ns: u64) {
        self.time.store(now_ns, Ordering::Release);
    }

    /// Wakes the thread to do what its clock asks now; it answers when done.
    pub fn wake(&self) {
        self.wake.raise();
    }
}

impl ClockSteps {
    /// The time the thread reads ([`clock::follow`]).
    pub(super) fn time(&self) -> Arc<AtomicU64> {
        Arc::clone(&self.time)
    }

    /// The thread's time, ns.
    #[cfg(test)]
    pub(crate) fn time_ns(&self) -> u64 {
        self.time.load(Ordering::Acquire)
    }
}

/// How long a thread waiting for a time on the simulator's clock without a clock of its own
/// ([`ClockSteps`]: every device thread the daemon runs has one) sleeps before it looks again.
const LOCKSTEP_POLL: Duration = Duration::from_millis(5);

/// What [`Waiter::wait`] saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Woke {
    /// Port number `port` was read.
    Read {
        /// Which of the thread's ports.
        port: usize,
        /// What came of it.
        read: PortRead,
    },
    /// The time came (in lockstep: the thread's clock moved), or nothing was there to read.
    Timeout,
    /// The stop flag was raised.
    Stop,
}

/// A `timerfd` on `CLOCK_MONOTONIC`, armed at absolute times, registered with the runtime.
struct Timer {
    fd: AsyncFd<OwnedFd>,
    /// The time it is armed for, CLOCK_MONOTONIC ns.
    armed_ns: Option<u64>,
}

impl Timer {
    fn new() -> io::Result<Self> {
        // SAFETY: timerfd_create takes no pointers; a non-negative result is a new fd we own.
        let fd = unsafe {
            libc::timerfd_create(
                libc::CLOCK_MONOTONIC,
                libc::TFD_NONBLOCK | libc::TFD_CLOEXEC,
            )
        };
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: `fd` was just created and is owned by nothing else.
        let fd = unsafe { OwnedFd::from_raw_fd(fd) };
        // SAFETY: the AsyncFd owns the timerfd, which stays open, and the same, as long as it.
        let fd = unsafe { AsyncFd::register_with_interest(fd, Interest::READABLE)? };
        Ok(Self { fd, armed_ns: None })
    }

    /// Fires at `mono_ns` (at once when that has passed). Re-armed only when the time moved.
    fn arm(&mut self, mono_ns: u64) {
        use std::os::fd::AsRawFd;
        // An absolute time of 0 would disarm it.
        let mono_ns = mono_ns.max(1);
        if self.armed_ns == Some(mono_ns) {
            return;
        }
        let at = libc::itimerspec {
            it_interval: libc::timespec {
                tv_sec: 0,
                tv_nsec: 0,
            },
            it_value: libc::timespec {
                tv_sec: (mono_ns / 1_000_000_000) as libc::time_t,
                tv_nsec: (mono_ns % 1_000_000_000) as libc::c_long,
            },
        };
        // SAFETY: the fd is our timerfd; `at` lives across the call; the old value may be null.
        let rc = unsafe {
            libc::timerfd_settime(
                self.fd.get_ref().as_raw_fd(),
                libc::TFD_TIMER_ABSTIME,
                &at,
                std::ptr::null_mut(),
            )
        };
        self.armed_ns = (rc == 0).then_some(mono_ns);
        if rc != 0 {
            tracing::error!(error = %io::Error::last_os_error(), "timerfd_settime");
        }
    }

    /// Ready once the time it was armed for has come.
    fn poll_fired(&mut self, cx: &mut Context<'_>) -> Poll<()> {
        use std::os::fd::AsRawFd;
        loop {
            let Ok(mut guard) = ready!(self.fd.poll_read_ready(cx)) else {
                // The runtime is going away: nothing is waited for any more.
                return Poll::Ready(());
            };
            let mut expirations: u64 = 0;
            // SAFETY: reads 8 bytes into a u64 we own from our non-blocking timerfd.
            let n = unsafe {
                libc::read(
                    guard.get_inner().as_raw_fd(),
                    (&mut expirations as *mut u64).cast(),
                    std::mem::size_of::<u64>(),
                )
            };
            // Fired, or not yet (re-armed since it last fired): either way the next expiry is
            // a new edge, so the readiness is cleared now rather than by a read that fails.
            guard.clear_ready();
            if n == std::mem::size_of::<u64>() as isize {
                self.armed_ns = None;
                return Poll::Ready(());
            }
        }
    }
}

/// What a device thread waits on besides its ports: its stop flag, a deadline, and in
/// lockstep its own clock. Made on the thread's runtime.
pub struct Waiter {
    stop: AsyncFd<Raised>,
    timer: Timer,
    steps: Option<(ClockSteps, AsyncFd<Raised>)>,
}

/// A [`Wake`] as the runtime watches it: held, so that its eventfd stays open while watched.
struct Raised(Arc<Wake>);

impl std::os::fd::AsRawFd for Raised {
    fn as_raw_fd(&self) -> RawFd {
        self.0.raw()
    }
}

/// Watches `wake` on the calling thread's runtime.
fn watch(wake: Arc<Wake>) -> io::Result<AsyncFd<Raised>> {
    // SAFETY: `Raised` holds the Wake, whose eventfd stays open, and the same, as long as the
    // AsyncFd that owns it.
    Ok(unsafe { AsyncFd::register_with_interest(Raised(wake), Interest::READABLE)? })
}

impl Waiter {
    /// Waits on `stop` and, in lockstep, on `steps`. On the thread's runtime.
    pub fn new(stop: Arc<Wake>, steps: Option<ClockSteps>) -> io::Result<Self> {
        let steps = match steps {
            Some(steps) => {
                let wake = watch(Arc::clone(&steps.wake))?;
                Some((steps, wake))
            }
            None => None,
        };
        Ok(Self {
            stop: watch(stop)?,
            timer: Timer::new()?,
            steps,
        })
    }

    /// Waits until `ports` (polled in turn: the first port read wins) read something, the stop
    /// flag is raised, or the daemon's clock reaches `until_ns`.
    ///
    /// In lockstep, with a clock of its own ([`ClockSteps`]), the time is up when the core has
    /// moved that clock, and the thread tells the core before it waits that it has done
    /// everything up to its clock's time and next wants to wake at `until_ns`. It tells only
    /// when its clock has not moved since it last went round its loop: then everything that
    /// time asks has been done (a clock moved between its loop's look at the time and this
    /// wait sends it round again first, after a look at its ports).
    pub async fn wait(
        &mut self,
        mut ports: impl FnMut(&mut Context<'_>) -> Poll<(usize, PortRead)>,
        until_ns: u64,
    ) -> Woke {
        let now_ns = clock::now_ns();
        let Some((steps, _)) = &self.steps else {
            let at_mono_ns = if clock::lockstep() {
                let wait = Duration::from_nanos(until_ns.saturating_sub(now_ns));
                clock::monotonic_ns() + wait.min(LOCKSTEP_POLL).as_nanos() as u64
            } else {
                clock::mono_at(until_ns)
            };
            self.timer.arm(at_mono_ns);
            return poll_fn(|cx| self.poll(cx, &mut ports, Until::Timer)).await;
        };
        let woke = if until_ns <= now_ns || steps.went_round_at_ns.get() != now_ns {
            poll_fn(|cx| match self.poll(cx, &mut ports, Until::Clock) {
                Poll::Pending => Poll::Ready(Woke::Timeout),
                woke => woke,
            })
            .await
        } else {
            steps.answers.send(ClockAnswer {
                thread: steps.thread,
                at_ns: now_ns,
                next_ns: until_ns,
            });
            poll_fn(|cx| self.poll(cx, &mut ports, Until::Clock)).await
        };
        if let Some((steps, _)) = &self.steps {
            // What the caller's loop sees when it goes round now.
            steps
                .went_round_at_ns
                .set(steps.time.load(Ordering::Acquire));
        }
        woke
    }

    /// One look at everything waited on, in order: the stop flag, the ports, the time.
    fn poll(
        &mut self,
        cx: &mut Context<'_>,
        ports: &mut impl FnMut(&mut Context<'_>) -> Poll<(usize, PortRead)>,
        until: Until,
    ) -> Poll<Woke> {
        if self.stop.poll_read_ready(cx).is_ready() {
            return Poll::Ready(Woke::Stop);
        }
        if let Poll::Ready((port, read)) = ports(cx) {
            return Poll::Ready(Woke::Read { port, read });
        }
        match until {
            Until::Timer => self.timer.poll_fired(cx).map(|()| Woke::Timeout),
            Until::Clock => {
                let Some((steps, wake)) = &self.steps else {
                    return Poll::Pending;
                };
                match wake.poll_read_ready(cx) {
                    Poll::Ready(Ok(mut guard)) => {
                        steps.wake.lower();
                        guard.clear_ready();
                        Poll::Ready(Woke::Timeout)
                    }
                    Poll::Ready(Err(_)) => Poll::Ready(Woke::Timeout),
                    Poll::Pending => Poll::Pending,
                }
            }
        }
    }
}

/// What ends a wait besides the ports and the stop flag.
#[derive(Clone, Copy)]
enum Until {
    /// The timer.
    Timer,
    /// The thread's own clock moving (lockstep).
    Clock,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::device::{Backoff, DeviceTracker, SerialPort};
    use umbra_msg::device_state;

    #[test]
    fn a_wait_returns_the_bytes_read_the_deadline_the_stop_and_a_lost_port() {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_io()
            .build()
            .unwrap();
        let pty = crate::pty::Pty::open().unwrap();
        let path = pty.path().to_path_buf();
        // The tracker's own state is what is looked at here, not its reports.
        let inbox = Inbox::new(|_: crate::device::DeviceReport| {});
        let mut tracker = DeviceTracker::new(0, "gps", 1, &path, inbox);
        let backoff = Backoff::new(Duration::from_millis(50), Duration::from_millis(100));
        let mut port = SerialPort::new(&path, 9600, "gps", backoff);
        let stop = Arc::new(Wake::new().unwrap());
        runtime.block_on(async {
            let mut waiter = Waiter::new(Arc::clone(&stop), None).unwrap();
            assert!(port.reopen_if_due(&mut tracker));
            assert_eq!(tracker.state(), device_state::OPEN);
            let mut buf = [0u8; 64];
            // Nothing to read: the wait ends at its deadline, not before.
            let until_ns = clock::now_ns() + 20_000_000;
            let woke = one_wait(&mut waiter, &mut port, &mut tracker, &mut buf, until_ns).await;
            assert_eq!(woke, Woke::Timeout);
            assert!(clock::now_ns() >= until_ns);
            // Bytes end it with the bytes.
            std::io::Write::write_all(&mut pty.master(), b"$GPGGA").unwrap();
            let far_ns = clock::now_ns() + 10_000_000_000;
            let woke = one_wait(&mut waiter, &mut port, &mut tracker, &mut buf, far_ns).await;
            let Woke::Read {
                port: 0,
                read: PortRead::Bytes { n, .. },
            } = woke
            else {
                panic!("{woke:?}");
            };
            assert_eq!(&buf[..n], b"$GPGGA");
            // A raised stop flag ends it, and stays raised.
            stop.raise();
            for _ in 0..2 {
                let woke = one_wait(&mut waiter, &mut port, &mut tracker, &mut buf, far_ns).await;
                assert_eq!(woke, Woke::Stop);
            }
        });
        // The other side hangs up: the port is lost, and says why.
        let stop = Arc::new(Wake::new().unwrap());
        runtime.block_on(async {
            let mut waiter = Waiter::new(stop, None).unwrap();
            drop(pty);
            let mut buf = [0u8; 64];
            let far_ns = clock::now_ns() + 10_000_000_000;
            let woke = one_wait(&mut waiter, &mut port, &mut tracker, &mut buf, far_ns).await;
            assert_eq!(
                woke,
                Woke::Read {
                    port: 0,
                    read: PortRead::Lost
                }
            );
        });
        assert_eq!(tracker.state(), device_state::ABSENT);
        assert!(!port.is_open());
        let error = umbra_msg::fixed_str(&tracker.entry().last_error).to_string();
        assert!(error.contains(&path.display().to_string()), "{error}");
    }

    /// One wait on one port.
    async fn one_wait(
        waiter: &mut Waiter,
        port: &mut SerialPort,
        tracker: &mut DeviceTracker,
        buf: &mut [u8],
        until_ns: u64,
    ) -> Woke {
        waiter
            .wait(
                |cx| port.poll_read(cx, buf, tracker).map(|read| (0, read)),
                until_ns,
            )
            .await
    }
}
