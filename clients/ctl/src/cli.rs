//! The command line: flags, subcommands and the help text, which documents the bus selection,
//! the exit codes and the JSON shapes. Parsing only; nothing here touches the bus.

use std::path::PathBuf;

use clap::builder::PossibleValuesParser;
use clap::{Args, Parser, Subcommand};

use crate::render::Format;

const AFTER_HELP: &str = "\
BUS SELECTION:
  --domain NAME (with --root DIR, default /tmp/iceoryx2) wins. Otherwise the [bus] table
  (keys domain and root; the rest of the file is ignored) of --config FILE is read, else of
  /etc/umbra/umbrad.toml when it exists; --root overrides the file's root. Otherwise the
  defaults: domain \"umbra\", root /tmp/iceoryx2.

EXIT CODES:
  0   success (also: interrupted by SIGINT/SIGTERM, or stdout closed by its reader)
  1   any other error
  2   no umbrad running in the selected bus domain
  64  usage error (bad arguments, unknown topic, invalid --domain or --root)
  77  permission denied on the bus (run as the daemon's user)
  78  the config file cannot be read or its [bus] table is invalid

JSON OUTPUT (--format json): one object per line, always with \"topic\".
  gps: {\"topic\":\"gps\",\"seq\",\"mono_ns\",\"time\",\"mode\",\"quality\",\"lat\",\"lon\",
       \"alt_msl_m\",\"alt_hae_m\",\"speed_mps\",\"track_deg\",\"sats_used\",\"sats_visible\",
       \"hdop\",\"vdop\",\"pdop\",\"epe_h_m\",\"heading_true_deg\",\"usable\",\"unusable_reason\"}
    time: UTC time of validity, e.g. \"2020-07-11T22:37:45.000Z\", or null.
    mode: gpsd TPV mode: 0 not seen, 1 no fix, 2 2D, 3 3D. quality: GGA quality 0-8.
    Unknown numbers are null. usable: true or false. unusable_reason: null when usable, else
    one of no_data, no_fix, rmc_invalid, quality, too_few_sats, hdop_high, epe_high, stale,
    frozen, settling (unknown for a code this umbractl does not know).
    lat/lon: degrees WGS84, full precision; altitudes above mean sea level (msl) and the
    ellipsoid (hae). mono_ns: CLOCK_MONOTONIC (ns) when the daemon decided the sample.
  devices: {\"topic\":\"devices\",\"seq\",\"mono_ns\",\"devices\":[{\"name\",\"kind\",\"path\",
       \"state\",\"bytes\",\"sentences_good\",\"checksum_failures\",\"malformed\",\"ignored\",
       \"reconnects\",\"frames_dropped\",\"last_rx_mono_ns\",\"state_since_mono_ns\",
       \"last_error\",\"last_error_mono_ns\"}, ...]}
    kind: gps, gps-replay, sonar, sonar-bridge, camera. state: absent, open, receiving,
    stale, error. frames_dropped: frames a camera's driver dropped (0 for other devices).
    last_error: null when none. last_rx_mono_ns, last_error_mono_ns: null when never.
  `umbractl devices --format json` prints one line per device instead:
    {\"topic\":\"devices\",\"seq\",\"mono_ns\",\"name\",\"kind\",...} (the device's fields follow
    the sample's topic, seq and mono_ns).";

/// Reads umbrad's bus: GPS fixes and device status.
#[derive(Debug, Parser)]
#[command(name = "umbractl", version, after_help = AFTER_HELP)]
pub struct Cli {
    /// Where the daemon's bus is.
    #[command(flatten)]
    pub bus: BusFlags,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Human, global = true)]
    pub format: Format,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Bus selection flags (see BUS SELECTION in `--help`).
#[derive(Debug, Clone, Default, Args)]
pub struct BusFlags {
    /// Bus domain of the daemon (its [bus] domain); wins over --config.
    #[arg(long, value_name = "NAME", global = true)]
    pub domain: Option<String>,
    /// iceoryx2 root directory of the bus [default: the config file's, else /tmp/iceoryx2].
    #[arg(long, value_name = "DIR", global = true)]
    pub root: Option<PathBuf>,
    /// Take the bus domain and root from the [bus] table of this umbrad config file
    /// [default: /etc/umbra/umbrad.toml if it exists].
    #[arg(long, value_name = "FILE", global = true)]
    pub config: Option<PathBuf>,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print the current sample of every topic and exit.
    ///
    /// Waits up to 1 s for each topic's current sample. Exits 2 when no daemon publishes in
    /// the bus domain.
    Status,
    /// Print every sample as it arrives, until interrupted (SIGINT/SIGTERM exit 0).
    ///
    /// Starts with each topic's current sample. When the daemon is not running, waits for it
    /// (saying so once on stderr); keeps going across daemon restarts. stdout is flushed after
    /// every sample.
    Watch(WatchArgs),
    /// Print the device table (with --format json: one object per device) and exit.
    ///
    /// Exit codes as for status.
    Devices,
}

/// `umbractl watch` arguments.
#[derive(Debug, Args)]
pub struct WatchArgs {
    /// Topics to watch [default: all].
    #[arg(value_name = "TOPIC", value_parser = PossibleValuesParser::new(umbra_msg::topic::ALL.iter().copied()))]
    pub topics: Vec<String>,
    /// Exit 0 after N samples in total.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub count: Option<u64>,
}

impl WatchArgs {
    /// The chosen topics, each once, in the order of [`umbra_msg::topic::ALL`]; all when none
    /// was named.
    pub fn topics(&self) -> Vec<&'static str> {
        umbra_msg::topic::ALL
            .iter()
            .copied()
            .filter(|t| self.topics.is_empty() || self.topics.iter().any(|n| n == t))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::error::ErrorKind;
    use clap::CommandFactory;

    fn parse(args: &[&str]) -> Result<Cli, clap::Error> {
        Cli::try_parse_from(std::iter::once("umbractl").chain(args.iter().copied()))
    }

    #[test]
    fn the_command_line_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn flags_go_before_or_after_the_subcommand() {
        let cli = parse(&["--domain", "d1", "status", "--format", "json"]).unwrap();
        assert_eq!(cli.bus.domain.as_deref(), Some("d1"));
        assert_eq!(cli.format, Format::Json);
        let cli = parse(&["devices", "--root", "/r", "--config", "/c.toml"]).unwrap();
        assert_eq!(cli.bus.root, Some(PathBuf::from("/r")));
        assert_eq!(cli.bus.config, Some(PathBuf::from("/c.toml")));
        assert_eq!(cli.format, Format::Human);
    }

    #[test]
    fn watch_topics_default_to_all_and_are_deduplicated() {
        let Command::Watch(args) = parse(&["watch"]).unwrap().command else {
            panic!("not watch")
        };
        assert_eq!(args.topics(), umbra_msg::topic::ALL);
        assert_eq!(args.count, None);
        let Command::Watch(args) = parse(&["watch", "devices", "gps", "devices", "--count", "3"])
            .unwrap()
            .command
        else {
            panic!("not watch")
        };
        assert_eq!(args.topics(), ["gps", "devices"]);
        assert_eq!(args.count, Some(3));
    }

    #[test]
    fn unknown_topics_list_the_valid_ones() {
        let e = parse(&["watch", "gps", "sonar"]).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::InvalidValue);
        let message = e.to_string();
        for t in umbra_msg::topic::ALL {
            assert!(message.contains(t), "{message}");
        }
        assert!(parse(&["watch", "--count", "0"]).is_err());
        assert!(parse(&["status", "--format", "yaml"]).is_err());
    }

    #[test]
    fn help_documents_exit_codes_and_every_reason_name() {
        let help = Cli::command().render_long_help().to_string();
        for code in ["0 ", "1 ", "2 ", "64", "77", "78"] {
            assert!(help.contains(&format!("\n  {code}")), "exit code {code}");
        }
        for code in 1u16.. {
            let name = umbra_msg::reason::name(code);
            if name == "unknown" {
                break;
            }
            assert!(help.contains(name), "reason {name}");
        }
        for code in 0u8..=u8::MAX {
            let state = umbra_msg::device_state::name(code);
            let kind = umbra_msg::device_kind::name(code);
            assert!(state == "unknown" || help.contains(state), "state {state}");
            assert!(kind == "unknown" || help.contains(kind), "kind {kind}");
        }
    }
}
