//! `umbractl route load|show|skip|clear`, `pause` and `resume`: one request to the daemon's
//! control service ([`umbra_msg::control`]), its answer printed.
//!
//! [`control`] does the I/O (reads the route file, asks the daemon, prints); what is printed and
//! which [`Failure`] an answer or an error becomes are pure functions ([`outcome`],
//! [`request_failure`], [`read_route`]'s checks), pinned by the tests below.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use umbra_msg::control::{
    command, status, Answer, ControlClient, ControlError, ControlReply, MAX_REQUEST_BYTES,
};
use umbra_msg::{BusConfig, BusError};

use crate::cli::RouteCommand;
use crate::commands::{emit, foreign_bus};
use crate::failure::Failure;
use crate::render::{printable, render_route_table, route_summary, Format};

/// How long to wait for the daemon's reply. It answers within its poll interval
/// ([`umbra_msg::control::SERVER_POLL_MS`]) plus the time the request takes (parsing a large
/// GPX document): seconds mean it is not there.
pub const REPLY_TIMEOUT: Duration = Duration::from_secs(5);

/// A control request as the command line asks for it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Request {
    /// `route load FILE`: the path as typed.
    Load(PathBuf),
    /// `route show`.
    Show,
    /// `route skip`.
    Skip,
    /// `route clear`.
    Clear,
    /// `pause`.
    Pause,
    /// `resume`.
    Resume,
}

impl From<RouteCommand> for Request {
    fn from(route: RouteCommand) -> Self {
        match route {
            RouteCommand::Load { file } => Request::Load(file),
            RouteCommand::Show => Request::Show,
            RouteCommand::Skip => Request::Skip,
            RouteCommand::Clear => Request::Clear,
        }
    }
}

impl Request {
    /// Its [`command`] code.
    pub fn code(&self) -> u32 {
        match self {
            Request::Load(_) => command::ROUTE_LOAD,
            Request::Show => command::ROUTE_SHOW,
            Request::Skip => command::ROUTE_SKIP,
            Request::Clear => command::ROUTE_CLEAR,
            Request::Pause => command::PAUSE,
            Request::Resume => command::RESUME,
        }
    }
}

/// Sends `request` to the daemon on `bus` and prints the outcome. A route file is read and
/// checked before the bus is touched, so that a bad file is reported as such with or without a
/// daemon.
pub fn control(
    bus: &BusConfig,
    request: &Request,
    format: Format,
    out: &mut dyn Write,
) -> Result<(), Failure> {
    let payload = match request {
        Request::Load(file) => read_route(file)?,
        _ => Vec::new(),
    };
    let client = ControlClient::open(bus, "umbractl").map_err(|e| request_failure(e, bus))?;
    let answer = client
        .request(request.code(), &payload, REPLY_TIMEOUT)
        .map_err(|e| request_failure(e, bus))?;
    for line in outcome(request, &answer, format)? {
        emit(out, &line)?;
    }
    Ok(())
}

/// The contents of a route file, at most [`MAX_REQUEST_BYTES`]. [`Failure::DataError`] naming
/// the file as given when it cannot be read, is empty or is too large.
pub fn read_route(file: &Path) -> Result<Vec<u8>, Failure> {
    let name = file.display();
    let cannot_read = |e: std::io::Error| Failure::DataError(format!("{name}: cannot read: {e}"));
    let opened = std::fs::File::open(file).map_err(cannot_read)?;
    // A regular file's size is known before reading it; anything else (a pipe) is read up to
    // one byte past the bound.
    let known_len = opened
        .metadata()
        .ok()
        .filter(|m| m.is_file())
        .map(|m| m.len());
    if let Some(len) = known_len {
        check_size(file, len, false)?;
    }
    let mut payload = Vec::new();
    opened
        .take(MAX_REQUEST_BYTES as u64 + 1)
        .read_to_end(&mut payload)
        .map_err(cannot_read)?;
    check_size(file, payload.len() as u64, known_len.is_none())?;
    if payload.is_empty() {
        return Err(Failure::DataError(format!(
            "{name}: empty file, not a GPX document"
        )));
    }
    Ok(payload)
}

/// `len` bytes of `file` against [`MAX_REQUEST_BYTES`]; `cut` when the read stopped at the
/// bound, so that the size is only known to be larger.
fn check_size(file: &Path, len: u64, cut: bool) -> Result<(), Failure> {
    if len <= MAX_REQUEST_BYTES as u64 {
        return Ok(());
    }
    let size = if cut {
        format!("more than {MAX_REQUEST_BYTES}")
    } else {
        len.to_string()
    };
    Err(Failure::DataError(format!(
        "{}: {size} bytes, at most {MAX_REQUEST_BYTES}",
        file.display()
    )))
}

/// What a request that got no answer becomes.
pub fn request_failure(e: ControlError, bus: &BusConfig) -> Failure {
    match e {
        // The control service does not exist or has no server: said as `status` says it.
        ControlError::Bus(BusError::NoDaemon { .. }) => Failure::no_daemon(bus),
        ControlError::Bus(e) => crate::diagnose_connect(e, bus),
        // Never sent: read_route keeps to the bound.
        e @ ControlError::TooLarge(_) => Failure::DataError(e.to_string()),
        // A daemon of another user cannot open what this client created (iceoryx2 0.10 makes
        // every bus file private to its creator), so it never sees the request.
        e @ ControlError::Timeout(_) => foreign_bus(bus).unwrap_or_else(|| {
            Failure::Other(anyhow::anyhow!(
                "{e} (bus domain {:?}, root {}): is it stuck?",
                bus.domain,
                bus.root.display()
            ))
        }),
        ControlError::Interrupted => Failure::Interrupted,
        ControlError::Iceoryx(m) => Failure::Other(anyhow::Error::msg(m)),
    }
}

/// The lines to print for the daemon's answer to `request`, or the failure its status means.
/// The daemon's message, when it has one, is the failure's text (after `FILE:LINE:` for a
/// route file it refuses) or follows a success's line after ` — `.
pub fn outcome(request: &Request, answer: &Answer, format: Format) -> Result<Vec<String>, Failure> {
    let reply = &answer.reply;
    let message = printable(&reply.message());
    let or = |fallback: &str| {
        if message.is_empty() {
            fallback.to_string()
        } else {
            message.clone()
        }
    };
    match reply.status {
        status::OK => {}
        status::DATA_ERROR => {
            let what = or("not a usable route");
            return Err(Failure::DataError(match request {
                Request::Load(file) if reply.line > 0 => {
                    format!("{}:{}: {what}", file.display(), reply.line)
                }
                Request::Load(file) => format!("{}: {what}", file.display()),
                _ => what,
            }));
        }
        status::UNAVAILABLE => {
            return Err(Failure::Unavailable(or(
                "the daemon takes no route requests: navigation is switched off, or the route \
                 is the receiver's",
            )))
        }
        status::BAD_REQUEST => {
            return Err(Failure::Other(anyhow::Error::msg(or(&format!(
                "the daemon refused the {} request as malformed",
                command::name(request.code())
            )))))
        }
        other => {
            return Err(Failure::Other(anyhow::anyhow!(
                "the daemon answered the {} request with status {other}, which this umbractl \
                 does not know{}",
                command::name(request.code()),
                if message.is_empty() {
                    String::new()
                } else {
                    format!(": {message}")
                }
            )))
        }
    }
    let with_message = |line: String| {
        if message.is_empty() {
            line
        } else {
            format!("{line} — {message}")
        }
    };
    let summary = |reply: &ControlReply| route_summary(reply, &answer.waypoints);
    Ok(match request {
        Request::Show => match format {
            Format::Json => answer
                .waypoints
                .iter()
                .map(umbra_msg::json::route_waypoint)
                .collect(),
            Format::Human => {
                let mut lines = vec![with_message(format!("route: {}", summary(reply)))];
                if !answer.waypoints.is_empty() {
                    lines.extend(
                        render_route_table(&answer.waypoints, reply.active_index)
                            .lines()
                            .map(String::from),
                    );
                }
                lines
            }
        },
        Request::Load(_) => vec![with_message(format!("route loaded: {}", summary(reply)))],
        Request::Skip => vec![with_message(format!(
            "waypoint skipped: {}",
            summary(reply)
        ))],
        Request::Clear if reply.waypoint_count == 0 && reply.paused == 0 => {
            vec![with_message("route cleared".to_string())]
        }
        Request::Clear => vec![with_message(format!(
            "route cleared, route: {}",
            summary(reply)
        ))],
        // "paused" is what the line says already.
        Request::Pause => vec![with_message(format!(
            "navigation paused, route: {}",
            summary(&ControlReply {
                paused: 0,
                ..*reply
            })
        ))],
        Request::Resume => vec![with_message(format!(
            "navigation resumed, route: {}",
            summary(reply)
        ))],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::failure::exit;
    use umbra_msg::control::RouteWaypoint;
    use umbra_msg::set_fixed_str;

    fn reply(status: u32, message: &str) -> ControlReply {
        let mut reply = ControlReply {
            status,
            ..ControlReply::default()
        };
        set_fixed_str(&mut reply.message, message);
        reply
    }

    fn answer(reply: ControlReply) -> Answer {
        Answer {
            reply,
            waypoints: Vec::new(),
        }
    }

    fn waypoint(index: u32, name: &str, lat: f64, lon: f64, reached: bool) -> RouteWaypoint {
        let mut w = RouteWaypoint {
            lat_deg: lat,
            lon_deg: lon,
            radius_m: 2.0,
            index,
            reached: u8::from(reached),
            ..RouteWaypoint::default()
        };
        set_fixed_str(&mut w.name, name);
        w
    }

    /// Three waypoints, the first reached, the second (Gate) active.
    fn three() -> Answer {
        Answer {
            reply: ControlReply {
                waypoint_count: 3,
                active_index: 1,
                ..ControlReply::default()
            },
            waypoints: vec![
                waypoint(0, "Start", 48.1173, 11.5166667, true),
                waypoint(1, "Gate", 48.11801234, 11.51801, false),
                waypoint(2, "", -33.8688, -151.2093, false),
            ],
        }
    }

    fn failure(request: &Request, reply: ControlReply) -> Failure {
        outcome(request, &answer(reply), Format::Human).unwrap_err()
    }

    fn load(file: &str) -> Request {
        Request::Load(PathBuf::from(file))
    }

    #[test]
    fn requests_carry_their_command_codes() {
        assert_eq!(
            Request::from(RouteCommand::Load {
                file: "a.gpx".into()
            }),
            load("a.gpx")
        );
        assert_eq!(Request::from(RouteCommand::Show), Request::Show);
        assert_eq!(Request::from(RouteCommand::Skip), Request::Skip);
        assert_eq!(Request::from(RouteCommand::Clear), Request::Clear);
        let codes: Vec<u32> = [
            load("a.gpx"),
            Request::Show,
            Request::Skip,
            Request::Clear,
            Request::Pause,
            Request::Resume,
        ]
        .iter()
        .map(Request::code)
        .collect();
        assert_eq!(
            codes,
            [
                command::ROUTE_LOAD,
                command::ROUTE_SHOW,
                command::ROUTE_SKIP,
                command::ROUTE_CLEAR,
                command::PAUSE,
                command::RESUME
            ]
        );
    }

    #[test]
    fn route_show_prints_a_summary_and_the_table_marking_the_active_waypoint() {
        let lines = outcome(&Request::Show, &three(), Format::Human).unwrap();
        assert_eq!(
            lines,
            [
                "route: 3 waypoints, active 1 (Gate)",
                "  INDEX  NAME           LAT           LON  RADIUS  REACHED",
                "      0  Start   48.1173000    11.5166667   2.0 m  yes",
                "*     1  Gate    48.1180123    11.5180100   2.0 m  no",
                "      2  -      -33.8688000  -151.2093000   2.0 m  no",
            ]
        );
    }

    #[test]
    fn route_show_json_is_one_object_per_waypoint() {
        let lines = outcome(&Request::Show, &three(), Format::Json).unwrap();
        assert_eq!(
            lines,
            [
                r#"{"index":0,"name":"Start","lat":48.1173,"lon":11.5166667,"radius_m":2.0,"reached":true}"#,
                r#"{"index":1,"name":"Gate","lat":48.11801234,"lon":11.51801,"radius_m":2.0,"reached":false}"#,
                r#"{"index":2,"name":null,"lat":-33.8688,"lon":-151.2093,"radius_m":2.0,"reached":false}"#,
            ]
        );
        let empty = outcome(&Request::Show, &answer(reply(status::OK, "")), Format::Json);
        assert_eq!(empty.unwrap(), Vec::<String>::new());
    }

    #[test]
    fn route_show_summary_says_done_paused_and_following_the_receiver() {
        let mut done = three();
        done.reply.active_index = -1;
        done.reply.paused = 1;
        done.reply.follow_receiver = 1;
        let lines = outcome(&Request::Show, &done, Format::Human).unwrap();
        assert_eq!(
            lines[0],
            "route: 3 waypoints, done, following the receiver, paused"
        );
        assert!(lines[1..].iter().all(|l| !l.starts_with('*')));
        let mut nameless = three();
        nameless.reply.active_index = 2;
        nameless.reply.waypoint_count = 1;
        let lines = outcome(&Request::Show, &nameless, Format::Human).unwrap();
        assert_eq!(lines[0], "route: 1 waypoint, active 2");
        assert!(lines[4].starts_with("*     2  -"), "{}", lines[4]);
        let none = outcome(
            &Request::Show,
            &answer(reply(status::OK, "")),
            Format::Human,
        );
        assert_eq!(none.unwrap(), ["route: no route"]);
    }

    #[test]
    fn successes_print_one_line_from_the_reply() {
        let line = |request: &Request, reply: ControlReply| {
            let lines = outcome(request, &answer(reply), Format::Human).unwrap();
            assert_eq!(lines.len(), 1);
            lines[0].clone()
        };
        let route = |count, active, paused| ControlReply {
            waypoint_count: count,
            active_index: active,
            paused,
            ..ControlReply::default()
        };
        assert_eq!(
            line(&load("walk.gpx"), route(5, 0, 0)),
            "route loaded: 5 waypoints, active 0"
        );
        let mut with_message = route(5, 0, 0);
        set_fixed_str(
            &mut with_message.message,
            "5 route points\nfrom rte \"walk\"",
        );
        assert_eq!(
            line(&load("walk.gpx"), with_message),
            "route loaded: 5 waypoints, active 0 — 5 route points\\nfrom rte \"walk\""
        );
        // The JSON format changes only route show.
        assert_eq!(
            outcome(&load("walk.gpx"), &answer(route(5, 0, 0)), Format::Json).unwrap(),
            ["route loaded: 5 waypoints, active 0"]
        );
        assert_eq!(
            line(&Request::Skip, route(5, 3, 0)),
            "waypoint skipped: 5 waypoints, active 3"
        );
        assert_eq!(
            line(&Request::Skip, route(5, -1, 0)),
            "waypoint skipped: 5 waypoints, done"
        );
        assert_eq!(line(&Request::Clear, route(0, -1, 0)), "route cleared");
        assert_eq!(
            line(&Request::Clear, route(0, -1, 1)),
            "route cleared, route: no route, paused"
        );
        assert_eq!(
            line(&Request::Pause, route(5, 2, 1)),
            "navigation paused, route: 5 waypoints, active 2"
        );
        assert_eq!(
            line(&Request::Pause, route(0, -1, 1)),
            "navigation paused, route: no route"
        );
        assert_eq!(
            line(&Request::Resume, route(5, 2, 0)),
            "navigation resumed, route: 5 waypoints, active 2"
        );
    }

    #[test]
    fn a_refused_route_file_exits_65_naming_the_file_and_line() {
        let mut bad = reply(status::DATA_ERROR, "<rtept> without lat");
        bad.line = 12;
        let f = failure(&load("../walk.gpx"), bad);
        assert_eq!(f.exit_code(), exit::DATA_ERROR);
        assert_eq!(f.to_string(), "../walk.gpx:12: <rtept> without lat");
        let f = failure(&load("walk.gpx"), reply(status::DATA_ERROR, "no waypoint"));
        assert_eq!(f.exit_code(), 65);
        assert_eq!(f.to_string(), "walk.gpx: no waypoint");
        let f = failure(&load("walk.gpx"), reply(status::DATA_ERROR, ""));
        assert_eq!(f.to_string(), "walk.gpx: not a usable route");
        let f = failure(&Request::Skip, reply(status::DATA_ERROR, "odd"));
        assert_eq!((f.exit_code(), f.to_string()), (65, "odd".to_string()));
    }

    #[test]
    fn every_status_maps_to_its_exit_code() {
        let all = [
            load("walk.gpx"),
            Request::Show,
            Request::Skip,
            Request::Clear,
            Request::Pause,
            Request::Resume,
        ];
        for request in &all {
            assert!(outcome(request, &answer(reply(status::OK, "")), Format::Human).is_ok());
            let unavailable = failure(request, reply(status::UNAVAILABLE, "navigation is off"));
            assert_eq!(unavailable.exit_code(), exit::UNAVAILABLE, "{request:?}");
            assert_eq!(unavailable.to_string(), "navigation is off");
            let bad = failure(request, reply(status::BAD_REQUEST, "schema 1, expected 2"));
            assert_eq!(bad.exit_code(), exit::ERROR, "{request:?}");
            assert_eq!(bad.to_string(), "schema 1, expected 2");
            let unknown = failure(request, reply(99, "what"));
            assert_eq!(unknown.exit_code(), exit::ERROR, "{request:?}");
            assert!(unknown.to_string().contains("status 99"), "{unknown}");
            assert!(unknown.to_string().ends_with(": what"), "{unknown}");
            assert_eq!(
                failure(request, reply(status::DATA_ERROR, "x")).exit_code(),
                exit::DATA_ERROR
            );
        }
        assert!(failure(&Request::Pause, reply(status::UNAVAILABLE, ""))
            .to_string()
            .contains("navigation is switched off"));
        assert_eq!(
            failure(&Request::Skip, reply(status::BAD_REQUEST, "")).to_string(),
            "the daemon refused the route_skip request as malformed"
        );
    }

    #[test]
    fn every_control_error_maps_to_its_exit_code() {
        let bus = BusConfig::with_domain("robot7");
        let no_daemon = request_failure(
            ControlError::Bus(BusError::NoDaemon {
                domain: "robot7".into(),
                topic: umbra_msg::control::CONTROL,
            }),
            &bus,
        );
        assert_eq!(no_daemon.exit_code(), exit::NO_DAEMON);
        assert_eq!(
            no_daemon.to_string(),
            "no umbrad running in bus domain \"robot7\" (root /tmp/iceoryx2)"
        );
        let permission = request_failure(
            ControlError::Bus(BusError::Permission {
                domain: "robot7".into(),
                root: bus.root.clone(),
            }),
            &bus,
        );
        assert_eq!(permission.exit_code(), exit::NO_PERMISSION);
        let config = request_failure(ControlError::Bus(BusError::Config("x".into())), &bus);
        assert_eq!(config.exit_code(), exit::USAGE);
        let iceoryx = request_failure(ControlError::Bus(BusError::Iceoryx("x".into())), &bus);
        assert_eq!(iceoryx.exit_code(), exit::ERROR);
        let too_large = request_failure(ControlError::TooLarge(MAX_REQUEST_BYTES + 1), &bus);
        assert_eq!(too_large.exit_code(), exit::DATA_ERROR);
        let timeout = request_failure(ControlError::Timeout(REPLY_TIMEOUT), &bus);
        assert_eq!(timeout.exit_code(), exit::ERROR);
        assert!(
            timeout
                .to_string()
                .starts_with("the daemon did not answer within 5.0 s (bus domain \"robot7\""),
            "{timeout}"
        );
        let send = request_failure(ControlError::Iceoryx("cannot send".into()), &bus);
        assert_eq!(
            (send.exit_code(), send.to_string()),
            (exit::ERROR, "cannot send".to_string())
        );
    }

    /// A scratch file, removed when dropped.
    struct Scratch(PathBuf);

    impl Scratch {
        fn new(name: &str, contents: &[u8]) -> Self {
            let path =
                std::env::temp_dir().join(format!("umbractl-route-{}-{name}", std::process::id()));
            std::fs::write(&path, contents).unwrap();
            Self(path)
        }
    }

    impl Drop for Scratch {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }

    #[test]
    fn route_files_are_read_whole_up_to_the_bound() {
        let gpx = Scratch::new("ok.gpx", b"<gpx/>");
        assert_eq!(read_route(&gpx.0).unwrap(), b"<gpx/>");
        let exact = Scratch::new("exact.gpx", &vec![b' '; MAX_REQUEST_BYTES]);
        assert_eq!(read_route(&exact.0).unwrap().len(), MAX_REQUEST_BYTES);
    }

    #[test]
    fn bad_route_files_exit_65_naming_the_file() {
        let missing = read_route(Path::new("/nonexistent/walk.gpx")).unwrap_err();
        assert_eq!(missing.exit_code(), exit::DATA_ERROR);
        assert_eq!(
            missing.to_string(),
            "/nonexistent/walk.gpx: cannot read: No such file or directory (os error 2)"
        );
        let dir = read_route(&std::env::temp_dir()).unwrap_err();
        assert_eq!(dir.exit_code(), exit::DATA_ERROR);
        assert!(dir.to_string().contains(": cannot read: "), "{dir}");
        let big = Scratch::new("big.gpx", &vec![b' '; MAX_REQUEST_BYTES + 1]);
        let too_large = read_route(&big.0).unwrap_err();
        assert_eq!(too_large.exit_code(), exit::DATA_ERROR);
        assert_eq!(
            too_large.to_string(),
            format!(
                "{}: {} bytes, at most {MAX_REQUEST_BYTES}",
                big.0.display(),
                MAX_REQUEST_BYTES + 1
            )
        );
        let empty = Scratch::new("empty.gpx", b"");
        let e = read_route(&empty.0).unwrap_err();
        assert_eq!(e.exit_code(), exit::DATA_ERROR);
        assert!(
            e.to_string().ends_with(": empty file, not a GPX document"),
            "{e}"
        );
    }

    #[test]
    fn a_stream_is_cut_at_the_bound() {
        let e =
            check_size(Path::new("/dev/stdin"), MAX_REQUEST_BYTES as u64 + 1, true).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("/dev/stdin: more than {MAX_REQUEST_BYTES} bytes, at most {MAX_REQUEST_BYTES}")
        );
        assert!(check_size(Path::new("x"), MAX_REQUEST_BYTES as u64, true).is_ok());
    }
}
