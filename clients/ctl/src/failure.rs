//! Why a command ended badly, and the exit code each reason maps to (sysexits.h where one fits).
//! `main` prints the message as `umbractl: <message>` and exits with [`Failure::exit_code`].

use core::fmt;

use umbra_msg::{BusConfig, BusError};

/// Exit codes, as documented in `umbractl --help`.
pub mod exit {
    /// Success.
    pub const OK: u8 = 0;
    /// Any other error.
    pub const ERROR: u8 = 1;
    /// No daemon publishes in the selected bus domain.
    pub const NO_DAEMON: u8 = 2;
    /// EX_USAGE: bad arguments (unknown topic, invalid --domain or --root).
    pub const USAGE: u8 = 64;
    /// EX_DATAERR: a route file that cannot be read, is too large, or that the daemon refuses
    /// (not a usable route).
    pub const DATA_ERROR: u8 = 65;
    /// EX_UNAVAILABLE: the daemon refuses the request because navigation is switched off, or
    /// because the route is the receiver's own.
    pub const UNAVAILABLE: u8 = 69;
    /// EX_NOPERM: the bus belongs to another user.
    pub const NO_PERMISSION: u8 = 77;
    /// EX_CONFIG: the config file cannot be read or its `[bus]` table is invalid.
    pub const CONFIG: u8 = 78;
}

/// A command's failure.
#[derive(Debug)]
pub enum Failure {
    /// Bad arguments.
    Usage(String),
    /// A broken config file: the message starts with the file's path.
    Config(String),
    /// No daemon to talk to.
    NoDaemon(String),
    /// Bad input data (a route file): the message starts with the file's path.
    DataError(String),
    /// The daemon cannot do what was asked in its configuration.
    Unavailable(String),
    /// The bus exists but this user may not open it; the message says what to do.
    Permission(String),
    /// SIGINT or SIGTERM ended the command: a clean end, not an error.
    Interrupted,
    /// Whoever read our stdout went away (EPIPE): not an error, there is just no one left to
    /// tell anything.
    StdoutClosed,
    /// Anything else, with context.
    Other(anyhow::Error),
}

impl Failure {
    /// The process exit code for this failure.
    pub fn exit_code(&self) -> u8 {
        match self {
            Failure::Usage(_) => exit::USAGE,
            Failure::Config(_) => exit::CONFIG,
            Failure::NoDaemon(_) => exit::NO_DAEMON,
            Failure::DataError(_) => exit::DATA_ERROR,
            Failure::Unavailable(_) => exit::UNAVAILABLE,
            Failure::Permission(_) => exit::NO_PERMISSION,
            Failure::Interrupted | Failure::StdoutClosed => exit::OK,
            Failure::Other(_) => exit::ERROR,
        }
    }

    /// "No umbrad running" for a bus.
    pub fn no_daemon(bus: &BusConfig) -> Self {
        Failure::NoDaemon(format!(
            "no umbrad running in bus domain {:?} (root {})",
            bus.domain,
            bus.root.display()
        ))
    }
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Failure::Usage(m)
            | Failure::Config(m)
            | Failure::NoDaemon(m)
            | Failure::DataError(m)
            | Failure::Unavailable(m)
            | Failure::Permission(m) => f.write_str(m),
            Failure::Interrupted => f.write_str("interrupted"),
            Failure::StdoutClosed => f.write_str("stdout closed"),
            Failure::Other(e) => write!(f, "{e:#}"),
        }
    }
}

impl From<BusError> for Failure {
    fn from(e: BusError) -> Self {
        match e {
            BusError::Permission { .. } => Failure::Permission(e.to_string()),
            BusError::NoDaemon { .. } => Failure::NoDaemon(e.to_string()),
            BusError::Config(_) => Failure::Usage(e.to_string()),
            BusError::Iceoryx(m) => Failure::Other(anyhow::Error::msg(m)),
        }
    }
}

impl From<anyhow::Error> for Failure {
    fn from(e: anyhow::Error) -> Self {
        Failure::Other(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bus_errors_map_to_their_exit_codes() {
        let bus = BusConfig::with_domain("robot7");
        let permission = Failure::from(BusError::Permission {
            domain: bus.domain.clone(),
            root: bus.root.clone(),
        });
        assert_eq!(permission.exit_code(), 77);
        assert!(permission.to_string().contains("sudo -u umbra"));
        assert_eq!(Failure::from(BusError::Iceoryx("x".into())).exit_code(), 1);
        assert_eq!(
            Failure::no_daemon(&bus).to_string(),
            "no umbrad running in bus domain \"robot7\" (root /tmp/iceoryx2)"
        );
        assert_eq!(Failure::no_daemon(&bus).exit_code(), 2);
        assert_eq!(Failure::DataError("f: bad".into()).exit_code(), 65);
        assert_eq!(Failure::Unavailable("off".into()).exit_code(), 69);
        assert_eq!(Failure::StdoutClosed.exit_code(), 0);
        assert_eq!(Failure::Interrupted.exit_code(), 0);
    }
}
