//! `umbractl watch`: prints every sample of the chosen topics as it arrives.
//!
//! Event driven: the process sleeps in `ppoll` on every subscription's event socket until the
//! daemon publishes. Woken, it prints the samples before it reads the wake-ups, so that a line
//! is not held back by them. Two timers exist only while they are needed: a slow one (every
//! [`MISSING_RETRY`]) while a topic does not exist yet (a daemon that is not running cannot
//! wake anyone), and a fast one (every [`FIRST_SAMPLE_RECHECK`], for at most
//! [`FIRST_SAMPLE_WAIT`]) while a new subscription waits for its current sample, which the
//! daemon hands over without a wake-up.
//!
//! A daemon restart needs nothing from us: our subscription keeps the topic's services open, so
//! the new daemon re-opens them and iceoryx2 connects our subscriber to its publisher. Nothing
//! here looks at the publisher count, so nothing gives up when it drops to 0.

use core::cell::Cell;
use core::time::Duration;
use std::io::Write;
use std::time::Instant;

use umbra_msg::{BusError, Client};

use crate::commands::{emit, unknown_topic};
use crate::failure::Failure;
use crate::render::Format;
use crate::topics::{
    subscribe, termination_requested, Feed, FIRST_SAMPLE_RECHECK, FIRST_SAMPLE_WAIT,
};

/// How often to look for topics that do not exist yet.
pub const MISSING_RETRY: Duration = Duration::from_millis(250);

/// How many times in a row opening a topic may fail for a reason other than "does not exist"
/// before watch gives up (5 s at [`MISSING_RETRY`]). Such failures are normal for a moment while
/// a daemon starts or stops (a service being created or torn down); a lasting one (another
/// schema version, say) is an error.
const TRANSIENT_FAILURES: u32 = 20;

/// Prints every sample of `topics` until a signal, a closed stdout, or `count` samples.
pub fn watch(
    client: &Client,
    topics: &[&'static str],
    format: Format,
    count: Option<u64>,
    out: &mut dyn Write,
) -> Result<(), Failure> {
    let mut printer = Printer {
        out,
        format,
        printed: 0,
        limit: count,
    };
    let mut missing: Vec<Missing> = topics
        .iter()
        .map(|&name| Missing { name, failures: 0 })
        .collect();
    let mut watched: Vec<Watched> = Vec::new();
    let mut new = subscribe_missing(client, &mut missing)?;
    note_waiting(client, &new, &missing);
    let mut next_retry = Instant::now() + MISSING_RETRY;
    loop {
        for w in &new {
            printer.drain(w)?;
            if printer.done() {
                return Ok(());
            }
        }
        watched.append(&mut new);

        // The next timer: the slow retry while a topic is missing, the fast recheck while a
        // subscription waits for its current sample, and in any case a look at the signals.
        let now = Instant::now();
        let recheck = watched.iter().any(Watched::awaiting_first_sample);
        let mut timeout = SIGNAL_CHECK;
        if !missing.is_empty() {
            timeout = timeout.min(next_retry.saturating_duration_since(now));
        }
        if recheck {
            timeout = timeout.min(FIRST_SAMPLE_RECHECK);
        }
        let woken = wait_readable(&watched, timeout)?;
        if termination_requested(client) {
            return Ok(());
        }
        for (i, w) in watched.iter().enumerate() {
            let woke = woken & (1 << i.min(63)) != 0;
            if woke || (recheck && w.awaiting_first_sample()) {
                // The samples first; the wake-ups after, then whatever came meanwhile (it may
                // have come without a wake-up of its own, already cleared).
                printer.drain(w)?;
                if printer.done() {
                    return Ok(());
                }
            }
            if woke {
                w.feed.clear_events()?;
                printer.drain(w)?;
                if printer.done() {
                    return Ok(());
                }
            }
        }
        if !missing.is_empty() && Instant::now() >= next_retry {
            next_retry = Instant::now() + MISSING_RETRY;
            new = subscribe_missing(client, &mut missing)?;
        }
    }
}

/// How often watch looks at SIGINT and SIGTERM while nothing comes (a signal also ends the
/// wait at once).
const SIGNAL_CHECK: Duration = Duration::from_millis(500);

/// Sleeps in `ppoll` on every watched topic's event socket until one has a wake-up or
/// `timeout` passed: a bit set for each readable one (by its place in `watched`). A signal ends
/// it early with none set.
fn wait_readable(watched: &[Watched], timeout: Duration) -> Result<u64, Failure> {
    let mut fds: Vec<libc::pollfd> = watched
        .iter()
        .map(|w| libc::pollfd {
            fd: w.feed.fd(),
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
    };
    // SAFETY: `fds` is a slice of pollfds we own (each listener owns its descriptor while
    // `watched` lives, and it is only polled here), `ts` lives across the call, no signal mask.
    let rc = unsafe {
        libc::ppoll(
            fds.as_mut_ptr(),
            fds.len() as libc::nfds_t,
            &ts,
            std::ptr::null(),
        )
    };
    if rc < 0 {
        let e = std::io::Error::last_os_error();
        if e.kind() == std::io::ErrorKind::Interrupted {
            return Ok(0);
        }
        return Err(anyhow::anyhow!("waiting for samples failed: {e}").into());
    }
    Ok(fds
        .iter()
        .take(64)
        .enumerate()
        .filter(|(_, p)| p.revents != 0)
        .fold(0, |bits, (i, _)| bits | 1 << i))
}

/// Says once, on stderr, that watch is waiting: for the daemon when no watched topic has a
/// publisher (none exists yet, or the daemon stopped while others held them open), else for
/// the topics that do not exist yet.
fn note_waiting(client: &Client, subscribed: &[Watched], missing: &[Missing]) {
    let bus = client.bus();
    if subscribed.iter().all(|w| w.feed.publishers() == 0) {
        eprintln!(
            "umbractl: waiting for umbrad in domain {:?} (root {})",
            bus.domain,
            bus.root.display()
        );
    } else if !missing.is_empty() {
        // The daemon publishes a topic only for what it is configured with (no [sonar], no
        // obstacles; no observing camera, no view; no navigation, no guidance): say so, without
        // sounding like something is wrong.
        let names: Vec<&str> = missing.iter().map(|m| m.name).collect();
        eprintln!(
            "umbractl: topic {} not published in domain {:?} (root {}): the daemon is not \
             configured for it (no such device, no observing camera, or no navigation), or \
             has not started it yet; watching the others",
            names.join(", "),
            bus.domain,
            bus.root.display()
        );
    }
}

/// A topic not subscribed yet.
struct Missing {
    name: &'static str,
    /// Consecutive failures other than "does not exist".
    failures: u32,
}

/// A subscription being watched.
struct Watched {
    feed: Box<dyn Feed>,
    /// Until when to look for the current sample that the daemon hands over without a
    /// wake-up; `None` once it came (or the time is up).
    first_sample_until: Cell<Option<Instant>>,
}

impl Watched {
    fn awaiting_first_sample(&self) -> bool {
        match self.first_sample_until.get() {
            Some(until) if Instant::now() < until => true,
            Some(_) => {
                self.first_sample_until.set(None);
                false
            }
            None => false,
        }
    }
}

/// Tries to subscribe to every missing topic; returns the new subscriptions and leaves the
/// rest in `missing`.
fn subscribe_missing(client: &Client, missing: &mut Vec<Missing>) -> Result<Vec<Watched>, Failure> {
    let mut new = Vec::new();
    let mut still_missing = Vec::new();
    for mut m in missing.drain(..) {
        match subscribe(client, m.name) {
            None => return Err(unknown_topic(m.name)),
            Some(Ok(feed)) => new.push(Watched {
                feed,
                first_sample_until: Cell::new(Some(Instant::now() + FIRST_SAMPLE_WAIT)),
            }),
            Some(Err(BusError::NoDaemon { .. })) => {
                m.failures = 0;
                still_missing.push(m);
            }
            Some(Err(e @ (BusError::Permission { .. } | BusError::Config(_)))) => {
                return Err(e.into())
            }
            Some(Err(e)) => {
                m.failures += 1;
                if m.failures >= TRANSIENT_FAILURES {
                    return Err(e.into());
                }
                still_missing.push(m);
            }
        }
    }
    *missing = still_missing;
    Ok(new)
}

/// Prints samples and counts them against `--count`.
struct Printer<'a> {
    out: &'a mut dyn Write,
    format: Format,
    printed: u64,
    limit: Option<u64>,
}

impl Printer<'_> {
    /// Prints every queued sample of `w` (stopping early at the limit).
    fn drain(&mut self, w: &Watched) -> Result<(), Failure> {
        while !self.done() {
            let Some(sample) = w.feed.try_next()? else {
                break;
            };
            w.first_sample_until.set(None);
            emit(
                self.out,
                &sample.render(self.format, umbra_msg::mono_now_ns()),
            )?;
            self.printed += 1;
        }
        Ok(())
    }

    fn done(&self) -> bool {
        self.limit.is_some_and(|n| self.printed >= n)
    }
}
