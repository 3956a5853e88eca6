//! `umbractl`: parses the command line and maps the outcome to an exit code; the work is
//! [`umbractl::run`].

use std::io;
use std::path::Path;
use std::process::ExitCode;

use clap::Parser;
use umbractl::{exit, Cli, Failure};

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            // Help and version go to stdout with 0; usage errors are EX_USAGE, not clap's 2
            // (2 means "no daemon" here).
            let code = if e.use_stderr() {
                exit::USAGE
            } else {
                exit::OK
            };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    let stdout = io::stdout();
    let mut out = stdout.lock();
    let default_config = Path::new(umbractl::config::DEFAULT_CONFIG_PATH);
    match umbractl::run(cli, default_config, &mut out) {
        Ok(()) | Err(Failure::Interrupted | Failure::StdoutClosed) => ExitCode::SUCCESS,
        // A config error starts with the file's name, as umbrad's own do.
        Err(failure @ Failure::Config(_)) => {
            eprintln!("{failure}");
            ExitCode::from(failure.exit_code())
        }
        Err(failure) => {
            eprintln!("umbractl: {failure}");
            ExitCode::from(failure.exit_code())
        }
    }
}
