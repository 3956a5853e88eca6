//! `umbra-sim run SCENARIO.toml`: drives the real daemon through a simulated world.
//! `umbra-sim pool SUMMARY.json...`: the figures of many runs, per scenario.
//!
//! Exit codes of `run`: 0 every expectation holds; 1 one fails (each failing one is named); 2
//! the scenario is bad (`FILE:LINE:COL: key: message`); 3 the run could not happen (no daemon
//! binary, a daemon that would not start or ended during the run). Of `pool`: 0, or 2 when a
//! file cannot be read or is not a summary (named).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use umbra_sim::report;
use umbra_sim::run::{self, Options};
use umbra_sim::scenario::Scenario;

#[derive(Debug, Parser)]
#[command(
    name = "umbra-sim",
    version,
    about = "umbra's simulated robot and world"
)]
struct Args {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Runs a scenario: starts the daemon on the simulator's ptys, drives the robot by its
    /// guidance in real time, prints the summary and checks the scenario's expectations.
    Run {
        /// The scenario file (see config/scenarios/README.md).
        #[arg(value_name = "SCENARIO.toml")]
        scenario: PathBuf,
        /// The seed of every random draw (noise, biases, odometry errors); default: the
        /// scenario's `seed`, else 1.
        #[arg(long, value_name = "N")]
        seed: Option<u64>,
        /// Write the summary as JSON.
        #[arg(long, value_name = "FILE")]
        summary_json: Option<PathBuf>,
        /// Draw the run as an SVG picture.
        #[arg(long, value_name = "FILE.svg")]
        plot: Option<PathBuf>,
        /// Export the driven (true) track as GPX.
        #[arg(long, value_name = "FILE.gpx")]
        gpx: Option<PathBuf>,
        /// The daemon binary (default: umbrad beside umbra-sim, else on PATH).
        #[arg(long, value_name = "PATH")]
        daemon: Option<PathBuf>,
        /// The bus domain of the run (default: umbra-sim-PID), for `umbractl --domain`.
        #[arg(long, value_name = "NAME")]
        domain: Option<String>,
        /// iceoryx2's root directory of the run's bus (default: iceoryx2's, /tmp/iceoryx2).
        #[arg(long, value_name = "DIR")]
        bus_root: Option<PathBuf>,
        /// Simulated seconds per wall second: the daemon's clock runs as fast ([clock] rate).
        #[arg(long, value_name = "X", default_value_t = 1.0, value_parser = parse_speed, conflicts_with = "max")]
        speed: f64,
        /// Step the world in lockstep with the daemon, as fast as it answers: the daemon's
        /// clock is the simulator's ([clock] lockstep), and a seed gives the same run twice.
        #[arg(long)]
        max: bool,
        /// No live status line.
        #[arg(long)]
        quiet: bool,
        /// The daemon records every input of its core to this file (`umbrad --record`): the
        /// run replays with `umbrad replay FILE`. An existing file is kept as FILE.1.
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
    },
    /// Pools the summaries of many runs (`run --summary-json`, one per seed) into each
    /// scenario's figures: zone p95 over the runs, largest step and switch jump, the share
    /// inside the 95% ellipse per source over all samples, the error entering the first
    /// shadow, the runs that reached every waypoint, the rate.
    Pool {
        /// The summaries.
        #[arg(value_name = "SUMMARY.json", required = true)]
        summaries: Vec<PathBuf>,
    },
}

/// `umbra-sim pool`: reads every summary, prints the pooled figures.
fn pool(files: &[PathBuf]) -> ExitCode {
    let mut summaries = Vec::new();
    for file in files {
        let name = file.display().to_string();
        let value = std::fs::read_to_string(file)
            .map_err(|e| format!("{name}: cannot read: {e}"))
            .and_then(|text| {
                serde_json::from_str(&text).map_err(|e| format!("{name}: not JSON: {e}"))
            });
        match value {
            Ok(v) => summaries.push((name, v)),
            Err(e) => {
                eprintln!("umbra-sim: {e}");
                return ExitCode::from(2);
            }
        }
    }
    match umbra_sim::pool::pool(&summaries) {
        Ok(pooled) => {
            print!("{}", umbra_sim::pool::human(&pooled));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("umbra-sim: {e}");
            ExitCode::from(2)
        }
    }
}

fn main() -> ExitCode {
    let command = Args::parse().command;
    if let Cmd::Pool { summaries } = &command {
        return pool(summaries);
    }
    let Cmd::Run {
        scenario: path,
        seed,
        summary_json,
        plot,
        gpx,
        daemon,
        domain,
        bus_root,
        speed,
        max,
        quiet,
        record,
    } = command
    else {
        unreachable!("`pool` has returned above")
    };
    let scenario = match Scenario::from_file(&path) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    let options = Options {
        seed,
        daemon,
        domain,
        root: bus_root,
        status: !quiet,
        speed,
        max,
        record,
    };
    let outcome = match run::run(&scenario, &path, &options) {
        Ok(o) => o,
        Err(run::RunError::Scenario(e)) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
        Err(run::RunError::Run(e)) => {
            eprintln!("umbra-sim: {e:#}");
            return ExitCode::from(3);
        }
    };
    let summary = &outcome.summary;
    print!("{}", report::human(summary));
    if run::interrupted() {
        eprintln!(
            "umbra-sim: interrupted at {:.1} s of simulated time: the summary is of the run so far",
            summary.sim_time_s
        );
    }
    let written = (|| -> anyhow::Result<()> {
        if let Some(file) = &summary_json {
            std::fs::write(file, summary.to_json())?;
        }
        if let Some(file) = &plot {
            std::fs::write(file, run::plot(&scenario, &outcome))?;
        }
        if let Some(file) = &gpx {
            std::fs::write(file, run::gpx(&scenario, &outcome))?;
        }
        Ok(())
    })();
    if let Err(e) = written {
        eprintln!("umbra-sim: {e:#}");
        return ExitCode::from(3);
    }
    if summary.all_hold() {
        ExitCode::SUCCESS
    } else {
        for e in summary.expectations.iter().filter(|e| !e.holds) {
            eprintln!(
                "umbra-sim: expectation {} fails: {} against {}",
                e.name, e.value, e.bound
            );
        }
        ExitCode::from(1)
    }
}

/// `--speed`: 1 (real time) to the daemon's fastest clock.
fn parse_speed(text: &str) -> Result<f64, String> {
    let max = umbrad::sim_api::clock::MAX_RATE;
    match text.parse::<f64>() {
        Ok(x) if x.is_finite() && (1.0..=max).contains(&x) => Ok(x),
        _ => Err(format!("must be a number from 1 to {max}, got {text:?}")),
    }
}
