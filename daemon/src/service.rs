//! Telling the service manager what the daemon is doing (sd_notify): `READY=1` once it serves,
//! `STATUS=` lines, `WATCHDOG=1` pings from the core loop, `STOPPING=1` on shutdown.
//!
//! Outside systemd (`NOTIFY_SOCKET` unset) every call does nothing. The watchdog is pinged by
//! the core loop itself, never by a timer of its own: a stuck core stops the pings and systemd
//! restarts the daemon.

use std::time::Duration;

use sd_notify::NotifyState;

/// The daemon's side of the sd_notify protocol.
#[derive(Debug)]
pub struct ServiceManager {
    watchdog: Option<Duration>,
    status: String,
    failed: bool,
}

impl ServiceManager {
    /// Reads `NOTIFY_SOCKET`, `WATCHDOG_USEC` and `WATCHDOG_PID` from the environment.
    pub fn from_env() -> Self {
        Self {
            watchdog: sd_notify::watchdog_enabled(),
            status: String::new(),
            failed: false,
        }
    }

    /// How often to ping: half the watchdog timeout, as sd_watchdog_enabled(3) advises; `None`
    /// when no watchdog is set.
    pub fn watchdog_interval(&self) -> Option<Duration> {
        self.watchdog.map(|t| t / 2)
    }

    /// The daemon serves: config valid, bus up, every device tried.
    pub fn ready(&mut self) {
        self.send(&[NotifyState::Ready]);
    }

    /// A one-line description of the daemon's state; sent only when it changed.
    pub fn status(&mut self, line: &str) {
        if line != self.status {
            self.status.clear();
            self.status.push_str(line);
            self.send(&[NotifyState::Status(line)]);
        }
    }

    /// The core loop is alive.
    pub fn watchdog(&mut self) {
        self.send(&[NotifyState::Watchdog]);
    }

    /// Shutdown has begun.
    pub fn stopping(&mut self) {
        self.send(&[NotifyState::Stopping, NotifyState::Status("stopping")]);
    }

    fn send(&mut self, state: &[NotifyState<'_>]) {
        if let Err(e) = sd_notify::notify(state) {
            // Said once: a service manager that went away will not come back.
            if !self.failed {
                tracing::warn!(error = %e, "cannot notify the service manager");
                self.failed = true;
            }
        }
    }
}
