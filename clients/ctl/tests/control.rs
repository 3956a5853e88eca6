//! The built `umbractl` binary against a stand-in for the daemon's control service: a server
//! in this process that answers every request as the test says, on a bus domain and root of
//! the test's own (removed afterwards). What the binary sends, prints and exits with.

use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::Duration;

use iceoryx2::prelude::*;
use umbra_msg::control::{
    command, open_control, status, ControlReply, ControlRequest, RouteWaypoint,
};
use umbra_msg::{set_fixed_str, BusConfig};

/// What the stand-in answers: the reply and the waypoints, from the request's header and
/// payload. `None`: no answer at all.
type Respond =
    Box<dyn Fn(&ControlRequest, &[u8]) -> Option<(ControlReply, Vec<RouteWaypoint>)> + Send>;

/// A bus of the test's own with a control server on it; removed when dropped.
struct StandIn {
    bus: BusConfig,
    stop: Arc<AtomicBool>,
    server: Option<JoinHandle<()>>,
    /// The requests it saw: command code and payload.
    seen: mpsc::Receiver<(u32, Vec<u8>)>,
}

impl StandIn {
    fn start(answer: Respond) -> Self {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let domain = format!("ctl{}-{n}", std::process::id());
        let bus = BusConfig {
            root: std::env::temp_dir().join(format!("umbractl-{domain}")),
            domain,
            ..BusConfig::default()
        };
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready) = mpsc::channel();
        let (seen_tx, seen) = mpsc::channel();
        let server = {
            let (bus, stop) = (bus.clone(), stop.clone());
            std::thread::spawn(move || {
                let node = umbra_msg::create_node(&bus, "standin", false).expect("node");
                let service = open_control(&node, &bus, true).expect("control service");
                let server = service
                    .server_builder()
                    .initial_max_slice_len(16)
                    .allocation_strategy(AllocationStrategy::PowerOfTwo)
                    .create()
                    .expect("server");
                ready_tx.send(()).expect("test waits");
                // Requests not answered are held until the end, as a hung daemon would.
                let mut unanswered = Vec::new();
                while !stop.load(Ordering::Relaxed) {
                    while let Some(request) = server.receive().expect("receive") {
                        let header = *request.user_header();
                        let payload = request.payload().to_vec();
                        let _ = seen_tx.send((header.command, payload.clone()));
                        let Some((reply, waypoints)) = answer(&header, &payload) else {
                            unanswered.push(request);
                            continue;
                        };
                        let mut response = request
                            .loan_slice_uninit(waypoints.len())
                            .expect("loan response");
                        *response.user_header_mut() = reply;
                        response
                            .write_from_slice(&waypoints)
                            .send()
                            .expect("send response");
                    }
                    std::thread::sleep(Duration::from_millis(1));
                }
            })
        };
        ready
            .recv_timeout(Duration::from_secs(10))
            .expect("the stand-in server starts");
        Self {
            bus,
            stop,
            server: Some(server),
            seen,
        }
    }

    /// Runs `umbractl --domain D --root R ARGS...`.
    fn umbractl(&self, args: &[&str]) -> Output {
        Command::new(env!("CARGO_BIN_EXE_umbractl"))
            .arg("--domain")
            .arg(&self.bus.domain)
            .arg("--root")
            .arg(&self.bus.root)
            .args(args)
            .output()
            .expect("umbractl runs")
    }
}

impl Drop for StandIn {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(server) = self.server.take() {
            let _ = server.join();
        }
        // What iceoryx2 keeps for the domain's lifetime: dead nodes' resources, the node
        // counter. Only this test uses the domain, and its processes are gone.
        if let Ok(config) = self.bus.iceoryx_config() {
            let _ = Node::<ipc::Service>::list(&config, |state| {
                if let NodeState::Dead(dead) = state {
                    let _ = dead.try_remove_stale_resources();
                }
                CallbackProgression::Continue
            });
            // SAFETY: see above; nothing of the domain is in use any more.
            let _ =
                unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&config) };
        }
        let _ = std::fs::remove_dir_all(&self.bus.root);
    }
}

fn reply(status: u32, message: &str) -> ControlReply {
    let mut reply = ControlReply {
        status,
        ..ControlReply::default()
    };
    set_fixed_str(&mut reply.message, message);
    reply
}

fn waypoint(index: u32, name: &str, lat: f64, lon: f64, reached: bool) -> RouteWaypoint {
    let mut w = RouteWaypoint {
        lat_deg: lat,
        lon_deg: lon,
        radius_m: 3.0,
        index,
        reached: u8::from(reached),
        ..RouteWaypoint::default()
    };
    set_fixed_str(&mut w.name, name);
    w
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// A GPX file for `route load`, removed when dropped.
struct File(PathBuf);

impl File {
    fn new(contents: &str) -> Self {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let path =
            std::env::temp_dir().join(format!("umbractl-route-{}-{n}.gpx", std::process::id()));
        std::fs::write(&path, contents).expect("temp file");
        Self(path)
    }

    fn arg(&self) -> String {
        self.0.to_string_lossy().into_owned()
    }
}

impl Drop for File {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

const GPX: &str = "<gpx>\n<rte>\n<rtept lat=\"48.1\" lon=\"11.5\"/>\n</rte>\n</gpx>\n";

#[test]
fn route_load_sends_the_file_and_prints_the_outcome() {
    let daemon = StandIn::start(Box::new(|request, payload| {
        let mut r = reply(status::OK, "");
        if request.command == command::ROUTE_LOAD && payload == GPX.as_bytes() {
            r.waypoint_count = 5;
            r.active_index = 0;
        } else {
            r.status = status::BAD_REQUEST;
        }
        Some((r, Vec::new()))
    }));
    let file = File::new(GPX);
    let out = daemon.umbractl(&["route", "load", &file.arg()]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert_eq!(text(&out.stdout), "route loaded: 5 waypoints, active 0\n");
    assert!(out.stderr.is_empty(), "{}", text(&out.stderr));
    let (code, payload) = daemon.seen.try_recv().expect("one request");
    assert_eq!(
        (code, payload.as_slice()),
        (command::ROUTE_LOAD, GPX.as_bytes())
    );
}

#[test]
fn a_route_the_daemon_refuses_exits_65_with_file_and_line() {
    let daemon = StandIn::start(Box::new(|_, _| {
        let mut r = reply(status::DATA_ERROR, "<rtept> without lon");
        r.line = 3;
        Some((r, Vec::new()))
    }));
    let file = File::new(GPX);
    let out = daemon.umbractl(&["route", "load", &file.arg()]);
    assert_eq!(out.status.code(), Some(65), "{}", text(&out.stderr));
    assert_eq!(
        text(&out.stderr),
        format!("umbractl: {}:3: <rtept> without lon\n", file.arg())
    );
    assert!(out.stdout.is_empty());
}

#[test]
fn route_show_prints_the_table_or_one_object_per_waypoint() {
    let daemon = StandIn::start(Box::new(|request, _| {
        assert_eq!(request.command, command::ROUTE_SHOW);
        let r = ControlReply {
            waypoint_count: 2,
            active_index: 1,
            paused: 1,
            ..reply(status::OK, "")
        };
        Some((
            r,
            vec![
                waypoint(0, "Start", 48.1, 11.5, true),
                waypoint(1, "Gate", 48.1001, 11.5002, false),
            ],
        ))
    }));
    let out = daemon.umbractl(&["route", "show"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert_eq!(
        text(&out.stdout),
        "route: 2 waypoints, active 1 (Gate), paused\n\
         \x20 INDEX  NAME          LAT         LON  RADIUS  REACHED\n\
         \x20     0  Start  48.1000000  11.5000000   3.0 m  yes\n\
         *     1  Gate   48.1001000  11.5002000   3.0 m  no\n"
    );
    let out = daemon.umbractl(&["route", "show", "--format", "json"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert_eq!(
        text(&out.stdout),
        "{\"index\":0,\"name\":\"Start\",\"lat\":48.1,\"lon\":11.5,\"radius_m\":3.0,\"reached\":true}\n\
         {\"index\":1,\"name\":\"Gate\",\"lat\":48.1001,\"lon\":11.5002,\"radius_m\":3.0,\"reached\":false}\n"
    );
}

#[test]
fn refusals_exit_69_and_1_with_the_daemons_message() {
    let daemon = StandIn::start(Box::new(|request, _| {
        Some(match request.command {
            command::PAUSE => (
                reply(status::UNAVAILABLE, "navigation is switched off"),
                vec![],
            ),
            _ => (reply(status::BAD_REQUEST, "unknown command"), vec![]),
        })
    }));
    let out = daemon.umbractl(&["pause"]);
    assert_eq!(out.status.code(), Some(69), "{}", text(&out.stderr));
    assert_eq!(text(&out.stderr), "umbractl: navigation is switched off\n");
    let out = daemon.umbractl(&["route", "skip"]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert_eq!(text(&out.stderr), "umbractl: unknown command\n");
}

#[test]
fn a_daemon_that_does_not_answer_is_given_5_s() {
    let daemon = StandIn::start(Box::new(|_, _| None));
    let started = std::time::Instant::now();
    let out = daemon.umbractl(&["resume"]);
    let took = started.elapsed();
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).starts_with("umbractl: the daemon did not answer within 5.0 s"),
        "{}",
        text(&out.stderr)
    );
    assert!(
        took >= Duration::from_secs(5) && took < Duration::from_secs(10),
        "{took:?}"
    );
}
