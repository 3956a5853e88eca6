//! umbractl: the command-line client of umbrad's bus. It subscribes to the topics and never
//! publishes; the daemon's state changes only through its control service, by the route,
//! pause and resume requests ([`control`]).
//!
//! [`run`] is the whole program after argument parsing: pick the bus ([`config`]), join it,
//! run the subcommand ([`commands`], [`watch`], [`control`]) and print through [`render`].
//! Every failure is a [`Failure`] that knows its exit code.

pub mod cli;
pub mod commands;
pub mod config;
pub mod control;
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
    let format = cli.format;
    match cli.command {
        Command::Status => commands::status(&connect(&bus)?, format, out),
        Command::Devices => commands::devices(&connect(&bus)?, format, out),
        Command::Watch(args) => {
            watch::watch(&connect(&bus)?, &args.topics(), format, args.count, out)
        }
        // A request opens the control service on a node of its own.
        Command::Route(route) => control::control(&bus, &route.into(), format, out),
        Command::Pause => control::control(&bus, &control::Request::Pause, format, out),
        Command::Resume => control::control(&bus, &control::Request::Resume, format, out),
    }
}

/// Joins the bus for the commands that read topics.
fn connect(bus: &BusConfig) -> Result<Client, Failure> {
    let client = Client::connect(bus, NODE_NAME).map_err(|e| diagnose_connect(e, bus))?;
    // Installs iceoryx2's SIGINT/SIGTERM handlers now, so that from here on both signals end
    // every command cleanly.
    if topics::termination_requested(&client) {
        return Err(Failure::Interrupted);
    }
    Ok(client)
}

/// iceoryx2 reports a bus directory that this user may not enter as an internal error rather
/// than as a permission problem; say what it is, so that the user learns how to fix it.
pub(crate) fn diagnose_connect(e: BusError, bus: &BusConfig) -> Failure {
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
