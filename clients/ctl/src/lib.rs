//! umbractl: the command-line client of umbrad's bus. It only subscribes: it never publishes
//! and never changes the daemon's state.
//!
//! [`run`] is the whole program after argument parsing: pick the bus ([`config`]), join it,
//! run the subcommand ([`commands`], [`watch`]) and print through [`render`]. Every failure is
//! a [`Failure`] that knows its exit code.

pub mod cli;
pub mod commands;
pub mod config;
pub mod failure;
pub mod render;
pub mod topics;
pub mod watch;

use std::io::Write;
use std::path::Path;

use umbra_msg::{BusConfig, BusError, Client};

pub use cli::{Cli, Command};
pub use failure::{exit, Failure};

/// The iceoryx2 node name umbractl appears under in `iox2 node list`.
const NODE_NAME: &str = "umbractl";

/// Runs a parsed command line, printing to `out`. `default_config` is the daemon config file
/// read when neither `--domain` nor `--config` is given (normally
/// [`config::DEFAULT_CONFIG_PATH`]).
pub fn run(cli: Cli, default_config: &Path, out: &mut dyn Write) -> Result<(), Failure> {
    let bus = config::select_bus(&cli.bus, default_config)?;
    let client = Client::connect(&bus, NODE_NAME).map_err(|e| diagnose_connect(e, &bus))?;
    // Installs iceoryx2's SIGINT/SIGTERM handlers now, so that from here on both signals end
    // every command cleanly.
    if topics::termination_requested(&client) {
        return Err(Failure::Interrupted);
    }
    match cli.command {
        Command::Status => commands::status(&client, cli.format, out),
        Command::Devices => commands::devices(&client, cli.format, out),
        Command::Watch(args) => watch::watch(&client, &args.topics(), cli.format, args.count, out),
    }
}

/// iceoryx2 reports a bus directory that this user may not enter as an internal error rather
/// than as a permission problem; say what it is, so that the user learns how to fix it.
fn diagnose_connect(e: BusError, bus: &BusConfig) -> Failure {
    let denied = |dir: &Path| {
        std::fs::read_dir(dir).is_err_and(|e| e.kind() == std::io::ErrorKind::PermissionDenied)
    };
    let locked_out = matches!(e, BusError::Iceoryx(_))
        && (denied(&bus.root)
            || std::fs::read_dir(&bus.root).is_ok_and(|entries| {
                entries
                    .flatten()
                    .any(|entry| entry.path().is_dir() && denied(&entry.path()))
            }));
    if locked_out {
        BusError::Permission {
            domain: bus.domain.clone(),
            root: bus.root.clone(),
        }
        .into()
    } else {
        e.into()
    }
}
