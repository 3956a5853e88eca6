//! The command line: flags, subcommands and the help text, which documents the bus selection,
//! the route requests, the exit codes and the JSON shapes. Parsing only; nothing here touches
//! the bus.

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

ROUTE REQUESTS (route load|show|skip|clear, pause, resume):
  Each is one request to the daemon's control service, answered within 5 s. route load sends
  the GPX file as it is, at most 2097152 bytes (MAX_REQUEST_BYTES); the daemon takes routes of
  at most 4096 waypoints (MAX_ROUTE_WAYPOINTS) and replaces the route whole or not at all (a
  refused file leaves the previous route active). Waypoint indexes count from 0. route show
  lists the waypoints, the active one marked with *, after a summary line; the others print
  one line of text, whatever --format says.

EXIT CODES:
  0   success (also: interrupted by SIGINT/SIGTERM, or stdout closed by its reader)
  1   any other error (also: the daemon refused a malformed request, or did not answer)
  2   no umbrad running in the selected bus domain
  64  usage error (bad arguments, unknown topic, invalid --domain or --root)
  65  route load: the file cannot be read, is too large, or is not a usable route (bad GPX,
      no waypoint, a coordinate out of range); the message names it as FILE:LINE: when known
  69  the daemon takes no route requests: navigation is switched off in its config, or the
      route is the receiver's own (route.follow_receiver)
  77  permission denied on the bus (run as the daemon's user)
  78  the config file cannot be read or its [bus] table is invalid

JSON OUTPUT (--format json): one object per line, a sample's always with \"topic\".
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
  position: {\"topic\":\"position\",\"seq\",\"mono_ns\",\"time\",\"source\",\"usable\",\"lat\",
       \"lon\",\"alt_hae_m\",\"east_m\",\"north_m\",\"up_m\",\"vel_east_mps\",\"vel_north_mps\",
       \"heading_deg\",\"roll_deg\",\"pitch_deg\",\"cov_en_m2\",\"var_up_m2\",
       \"var_heading_deg2\",\"age_gps_s\",\"age_laser_s\",\"age_odometry_s\",
       \"planes_matched\",\"transitions\",\"constrained_axes\"}
    The fused position. source: gps (the receiver, usable per the quality gate), laser_visual
    (GPS unusable; a plane that holds the horizontal position matched to a known surface
    within 0.5 s), dead_reckoning (the motion model and wheel odometry; also under a deck's
    underside alone), gps_degraded (the position was lost; fixes the gate refuses taken with
    their stated error), none. usable: true when the position may be steered by (source is
    not none). time: as for gps, null until a fix ties the
    clocks. east_m/north_m/up_m: m from the datum of the local ENU frame; vel_*_mps: m/s.
    heading_deg: degrees true; roll_deg right side down, pitch_deg nose up positive.
    cov_en_m2: the horizontal covariance [ee, en, nn], m^2; var_up_m2, var_heading_deg2: the
    variances of up_m and heading_deg. age_gps_s, age_laser_s, age_odometry_s: seconds since
    the estimate last took a fix, a plane, an odometry sample (null: none yet).
    planes_matched: plane observations taken; transitions: source changes; both since the
    daemon started. constrained_axes: how many horizontal directions (0, 1, 2) the planes
    taken in the last second hold. Unknown numbers are null.
  devices: {\"topic\":\"devices\",\"seq\",\"mono_ns\",\"devices\":[{\"name\",\"kind\",\"path\",
       \"state\",\"bytes\",\"sentences_good\",\"checksum_failures\",\"malformed\",\"ignored\",
       \"reconnects\",\"frames_dropped\",\"low_latency\",\"latency_timer_ms\",
       \"last_rx_mono_ns\",\"state_since_mono_ns\",\"last_error\",\"last_error_mono_ns\"},
       ...]}
    kind: gps, gps-replay, sonar, sonar-bridge, camera. state: absent, open, receiving,
    stale, error. frames_dropped: frames a camera's driver dropped (0 for other devices).
    low_latency: for a serial port, set (ASYNC_LOW_LATENCY), unsupported (the driver has no
    such setting: a pty, CP210x, PL2303) or refused; null otherwise. latency_timer_ms: the
    USB bridge's latency timer after opening (an FTDI's), null when it has none.
    last_error: null when none. last_rx_mono_ns, last_error_mono_ns: null when never.
  `umbractl devices --format json` prints one line per device instead:
    {\"topic\":\"devices\",\"seq\",\"mono_ns\",\"name\",\"kind\",...} (the device's fields follow
    the sample's topic, seq and mono_ns).
  guidance: {\"topic\":\"guidance\",\"seq\",\"mono_ns\",\"command\",\"turn_rate_dps\",
       \"speed_mps\",\"heading_error_deg\",\"heading_deg\",\"heading_source\",\"bearing_deg\",
       \"distance_m\",\"cross_track_m\",\"waypoint_index\",\"waypoint_count\",
       \"waypoint_name\",\"reason\"}
    command: forward, left, right, stop, arrived, avoid_left, avoid_right, paused, no_route.
    turn_rate_dps: degrees per second, positive = turn right (clockwise), 0 straight or
    stopped. speed_mps: m/s, 0 = stop. Angles are degrees true (clockwise from north):
    heading_deg, the heading steered by, from heading_source (hdg: the receiver's compass,
    cog: course over ground, fused, none); bearing_deg, from the robot to the active waypoint;
    heading_error_deg, from the heading to the course steered, in (-180, 180], positive = turn
    right. distance_m: to the active waypoint, m. cross_track_m: off the leg to the active
    waypoint, m, positive = the robot is right of the leg. waypoint_index: the active
    waypoint, from 0, null when none; waypoint_name: null when it has none. reason: none,
    no_position, stale_position, no_heading, obstacle_stop, obstacle_caution, sonar_blind,
    paused, route_done, degraded_position. Unknown numbers are null; a code this umbractl does not know is
    unknown.
  odometry (published by a motor controller or umbra-sim; watched when named):
       {\"topic\":\"odometry\",\"seq\",\"mono_ns\",\"left_m\",\"right_m\",\"speed_mps\",
       \"yaw_rate_dps\",\"track_width_m\"}
    left_m/right_m: each wheel's travel since the publisher started, m, forward positive.
    speed_mps, yaw_rate_dps (positive = right): over the last interval.
  imu (published by a motor controller or umbra-sim; watched when named):
       {\"topic\":\"imu\",\"seq\",\"mono_ns\",\"rate_x_dps\",\"rate_y_dps\",\"rate_z_dps\",
       \"accel_x_mps2\",\"accel_y_mps2\",\"accel_z_mps2\"}
    Body frame x forward, y left, z up. rate_*_dps: turn rates, degrees/s, anticlockwise
    positive (rate_z_dps > 0: turning left). accel_*_mps2: specific force, gravity included
    (about +9.81 on z at rest). null: not measured.
  sim_truth (published by umbra-sim; watched when named): {\"topic\":\"sim_truth\",\"seq\",
       \"mono_ns\",\"time\",\"sim_time_s\",\"lat\",\"lon\",\"alt_hae_m\",\"east_m\",
       \"north_m\",\"up_m\",\"heading_deg\",\"speed_mps\",\"turn_rate_dps\",
       \"clearance_m\",\"collisions\",\"zone\"}
    The simulated robot's true pose; east/north/up in the scenario's frame, m. clearance_m:
    null without obstacles. zone: the shadow zone's index, null in the open.
  `umbractl route show --format json` prints one line per waypoint, without \"topic\":
    {\"index\",\"name\",\"lat\",\"lon\",\"radius_m\",\"reached\"}
    index: from 0. name: null when it has none. lat/lon: degrees WGS84. radius_m: the arrival
    radius, m. reached: true once reached or skipped. An empty route prints nothing.";

/// Reads umbrad's bus (GPS fixes, the fused position, obstacles, laser planes, camera views,
/// guidance, device status) and steers its navigation (route, pause, resume).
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
    /// Load, show, skip or clear the daemon's route.
    #[command(subcommand)]
    Route(RouteCommand),
    /// Pause navigation: guidance says stop (paused) until resumed.
    ///
    /// Prints the outcome. Exits 2 without a daemon, 69 when the daemon has no navigation.
    Pause,
    /// Resume navigation from where the robot is.
    ///
    /// Exit codes as for pause.
    Resume,
}

/// `umbractl route` subcommands.
#[derive(Debug, Subcommand)]
pub enum RouteCommand {
    /// Replace the route with the waypoints of a GPX file, whole or not at all.
    ///
    /// The file is read and size-checked first (exit 65 when it cannot be read or is too
    /// large, whether or not a daemon runs), then sent to the daemon, which parses it: exit 65
    /// with FILE:LINE: and its message when it is not a usable route (the previous route stays
    /// active), 69 when the daemon takes no routes, 2 without a daemon.
    Load {
        /// The GPX file, sent to the daemon as it is.
        #[arg(value_name = "FILE")]
        file: PathBuf,
    },
    /// Print the route: a summary line, then its waypoints, the active one marked with *.
    ///
    /// With --format json: one object per waypoint, nothing else. Exits 2 without a daemon, 69
    /// when the daemon has no navigation.
    Show,
    /// Count the active waypoint as reached and go on to the next.
    ///
    /// Exit codes as for show.
    Skip,
    /// Drop the route: guidance says no_route until another is loaded.
    ///
    /// Exit codes as for show.
    Clear,
}

/// `umbractl watch` arguments.
#[derive(Debug, Args)]
pub struct WatchArgs {
    /// Topics to watch [default: all the daemon's; odometry, imu and sim_truth, which other
    /// processes publish, when named].
    #[arg(value_name = "TOPIC", value_parser = PossibleValuesParser::new(umbra_msg::topic::WATCHABLE.iter().copied()))]
    pub topics: Vec<String>,
    /// Exit 0 after N samples in total.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub count: Option<u64>,
}

impl WatchArgs {
    /// The chosen topics, each once, in the order of [`umbra_msg::topic::WATCHABLE`]; the
    /// daemon's ([`umbra_msg::topic::ALL`]) when none was named.
    pub fn topics(&self) -> Vec<&'static str> {
        if self.topics.is_empty() {
            return umbra_msg::topic::ALL.to_vec();
        }
        umbra_msg::topic::WATCHABLE
            .iter()
            .copied()
            .filter(|t| self.topics.iter().any(|n| n == t))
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
    fn other_processes_topics_are_watched_when_named() {
        let cli = parse(&["watch", "sim_truth", "imu", "gps", "odometry"]).unwrap();
        let Command::Watch(args) = cli.command else {
            panic!("not watch")
        };
        assert_eq!(args.topics(), ["gps", "odometry", "imu", "sim_truth"]);
        let cli = parse(&["watch"]).unwrap();
        let Command::Watch(args) = cli.command else {
            panic!("not watch")
        };
        assert_eq!(args.topics(), umbra_msg::topic::ALL);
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
    fn route_commands_parse() {
        let cli = parse(&["route", "load", "walk.gpx", "--domain", "d1"]).unwrap();
        assert_eq!(cli.bus.domain.as_deref(), Some("d1"));
        let Command::Route(RouteCommand::Load { file }) = cli.command else {
            panic!("not route load")
        };
        assert_eq!(file, PathBuf::from("walk.gpx"));
        let cli = parse(&["--format", "json", "route", "show"]).unwrap();
        assert!(matches!(cli.command, Command::Route(RouteCommand::Show)));
        assert_eq!(cli.format, Format::Json);
        let cli = parse(&["route", "show", "--format", "json"]).unwrap();
        assert_eq!(cli.format, Format::Json);
        assert!(matches!(
            parse(&["route", "skip"]).unwrap().command,
            Command::Route(RouteCommand::Skip)
        ));
        assert!(matches!(
            parse(&["route", "clear"]).unwrap().command,
            Command::Route(RouteCommand::Clear)
        ));
        assert!(matches!(parse(&["pause"]).unwrap().command, Command::Pause));
        assert!(matches!(
            parse(&["resume"]).unwrap().command,
            Command::Resume
        ));
    }

    #[test]
    fn route_commands_refuse_missing_and_extra_arguments() {
        assert_eq!(
            parse(&["route", "load"]).unwrap_err().kind(),
            ErrorKind::MissingRequiredArgument
        );
        assert!(parse(&["route", "load", "a.gpx", "b.gpx"]).is_err());
        assert!(parse(&["route", "show", "x"]).is_err());
        assert!(parse(&["route", "frobnicate"]).is_err());
        assert!(parse(&["pause", "now"]).is_err());
        // `route` alone is a usage error that lists its subcommands.
        let e = parse(&["route"]).unwrap_err();
        assert!(e.use_stderr());
        let message = e.to_string();
        for sub in ["load", "show", "skip", "clear"] {
            assert!(message.contains(sub), "{message}");
        }
    }

    #[test]
    fn help_states_the_request_bounds() {
        let help = Cli::command().render_long_help().to_string();
        use umbra_msg::control::{MAX_REQUEST_BYTES, MAX_ROUTE_WAYPOINTS};
        assert!(help.contains(&format!("{MAX_REQUEST_BYTES} bytes (MAX_REQUEST_BYTES)")));
        assert!(help.contains(&format!(
            "{MAX_ROUTE_WAYPOINTS} waypoints (MAX_ROUTE_WAYPOINTS)"
        )));
        assert!(help.contains(&format!(
            "answered within {} s",
            crate::control::REPLY_TIMEOUT.as_secs()
        )));
    }

    #[test]
    fn help_documents_exit_codes_and_every_reason_name() {
        let help = Cli::command().render_long_help().to_string();
        for code in ["0 ", "1 ", "2 ", "64", "65", "69", "77", "78"] {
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
            for name in [
                umbra_msg::guidance_command::name(code),
                umbra_msg::guidance_reason::name(code),
                umbra_msg::heading_source::name(code),
                umbra_msg::position_source::name(code),
            ] {
                assert!(
                    name == "unknown" || help.contains(name),
                    "guidance or position code {name}"
                );
            }
        }
    }

    #[test]
    fn help_lists_the_json_fields_in_the_encoders_order() {
        let help = Cli::command().render_long_help().to_string();
        // Every key of a sample, in order, as the help spells it ("key",), from where the
        // help starts its topic's shape ({"topic":"name"), if it has one.
        let in_order = |json: &str| {
            let sample: serde_json::Value = serde_json::from_str(json).unwrap();
            let keys: Vec<String> = sample
                .as_object()
                .unwrap()
                .keys()
                .map(|k| format!("\"{k}\""))
                .collect();
            let flat: String = help.split_whitespace().collect();
            let mut at = match sample["topic"].as_str() {
                Some(name) => flat
                    .find(&format!("{{\"topic\":\"{name}\""))
                    .unwrap_or_else(|| panic!("no shape for topic {name}")),
                None => 0,
            };
            for key in &keys {
                let found = flat[at..].find(key.as_str());
                assert!(found.is_some(), "{key} missing or out of order");
                at += found.unwrap() + key.len();
            }
        };
        in_order(&umbra_msg::json::gps(&umbra_msg::GpsFix::default()));
        in_order(&umbra_msg::json::position(&umbra_msg::Position::default()));
        in_order(&umbra_msg::json::guidance(&umbra_msg::Guidance::default()));
        in_order(&umbra_msg::json::route_waypoint(
            &umbra_msg::control::RouteWaypoint::default(),
        ));
    }
}
