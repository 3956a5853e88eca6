//! The built `umbractl status` against a stand-in for the daemon's publishers: a thread in this
//! process that publishes one sample on each topic the test names, on a bus domain and root of
//! the test's own (removed afterwards). The camera topics exist only when the daemon is
//! configured for them (`laser`: a camera with lasers; `view`: an observing camera); status
//! shows those that exist and passes over the others without a word.

use std::process::{Command, Output};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::Duration;

use iceoryx2::prelude::*;
use umbra_msg::{
    mono_now_ns, plane_refusal, view_prior, view_refusal, BusConfig, Header, PlaneObservation,
    Topic, ViewObservation, UTC_UNKNOWN,
};

/// What the stand-in publishes.
#[derive(Clone, Copy)]
struct Samples {
    laser: Option<PlaneObservation>,
    view: Option<ViewObservation>,
}

/// A bus of the test's own with publishers on it; removed when dropped.
struct StandIn {
    bus: BusConfig,
    stop: Arc<AtomicBool>,
    publisher: Option<JoinHandle<()>>,
}

/// One topic's ports, as the daemon holds them: the services stay open while they live.
struct Publishing<T: Topic> {
    _service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    _events: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
}

/// Opens topic `T` as the daemon does and publishes `sample` on it.
fn publish<T: Topic>(node: &Node<ipc::Service>, bus: &BusConfig, sample: T) -> Publishing<T> {
    let service = umbra_msg::open_publish_subscribe::<T>(node, bus, true).expect("topic");
    let events = umbra_msg::open_event(node, bus, T::NAME, true).expect("event service");
    let publisher = service.publisher_builder().create().expect("publisher");
    publisher.send_copy(sample).expect("publish");
    Publishing {
        _service: service,
        _events: events,
        publisher,
    }
}

impl StandIn {
    fn start(samples: Samples) -> Self {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let domain = format!("st{}-{n}", std::process::id());
        let bus = BusConfig {
            root: std::env::temp_dir().join(format!("umbractl-{domain}")),
            domain,
            ..BusConfig::default()
        };
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready) = mpsc::channel();
        let publisher = {
            let (bus, stop) = (bus.clone(), stop.clone());
            std::thread::spawn(move || {
                use iceoryx2::port::update_connections::UpdateConnections;
                let node = umbra_msg::create_node(&bus, "standin", false).expect("node");
                let laser = samples.laser.map(|s| publish(&node, &bus, s));
                let view = samples.view.map(|s| publish(&node, &bus, s));
                ready_tx.send(()).expect("test waits");
                // The current sample reaches a new subscriber when the publisher next updates
                // its connections, as the daemon's do every [bus] refresh_ms.
                while !stop.load(Ordering::Relaxed) {
                    if let Some(p) = &laser {
                        let _ = p.publisher.update_connections();
                    }
                    if let Some(p) = &view {
                        let _ = p.publisher.update_connections();
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
            })
        };
        ready
            .recv_timeout(Duration::from_secs(10))
            .expect("the stand-in publisher starts");
        Self {
            bus,
            stop,
            publisher: Some(publisher),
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
        if let Some(publisher) = self.publisher.take() {
            let _ = publisher.join();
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

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn refused_plane() -> PlaneObservation {
    let now = mono_now_ns();
    PlaneObservation {
        header: Header::new(7, now, UTC_UNKNOWN),
        frame_mono_ns: now,
        refusal_reason: plane_refusal::TOO_FEW_SPOTS,
        ..PlaneObservation::default()
    }
}

fn seen_view() -> ViewObservation {
    let now = mono_now_ns();
    let mut covariance = [0.0; 36];
    for i in 0..6 {
        covariance[i * 7] = 4.0;
    }
    ViewObservation {
        header: Header::new(12, now, UTC_UNKNOWN),
        frame_mono_ns: now,
        subject_frame_mono_ns: now - 20_000_000,
        position_mm: [412.3, -98.1, 35.0],
        rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
        covariance,
        body_position_mm: [185.0, -412.3, 98.1],
        body_rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
        rms_px: 0.4,
        noise_px: 0.1,
        camera_id: 1,
        subject_camera_id: 0,
        refusal_reason: view_refusal::NONE,
        ok: 1,
        spots_used: 5,
        spots_seen: 6,
        prior: view_prior::MOUNTS,
        ..ViewObservation::default()
    }
}

#[test]
fn status_shows_the_view_after_the_laser() {
    let stand_in = StandIn::start(Samples {
        laser: Some(refused_plane()),
        view: Some(seen_view()),
    });
    let out = stand_in.umbractl(&["status"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert_eq!(text(&out.stderr), "");
    let stdout = text(&out.stdout);
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 2, "{stdout}");
    assert!(
        lines[0].starts_with("laser  #7  cam 0  REFUSED (too_few_spots)"),
        "{stdout}"
    );
    assert!(
        lines[1].starts_with(
            "view  #12  cam 1 sees cam 0  at (412.3, -98.1, 35.0) mm ±3.5  turned 0.00°  \
             5 of 6 spots  prior mounts  age "
        ),
        "{stdout}"
    );

    let out = stand_in.umbractl(&["status", "--format", "json"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let samples: Vec<serde_json::Value> = text(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("one JSON object per line"))
        .collect();
    let topics: Vec<&str> = samples.iter().filter_map(|v| v["topic"].as_str()).collect();
    assert_eq!(topics, ["laser", "view"]);
    assert_eq!(samples[1]["ok"], true);
    assert_eq!(samples[1]["subject_camera_id"], 0);
    assert_eq!(
        samples[1]["position_mm"],
        serde_json::json!([412.3, -98.1, 35.0])
    );
}

#[test]
fn status_passes_over_a_view_topic_that_does_not_exist() {
    let stand_in = StandIn::start(Samples {
        laser: Some(refused_plane()),
        view: None,
    });
    let out = stand_in.umbractl(&["status"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert_eq!(text(&out.stderr), "");
    let stdout = text(&out.stdout);
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    assert!(stdout.starts_with("laser  #7  "), "{stdout}");
}

#[test]
fn status_shows_a_view_without_a_laser() {
    let refused = ViewObservation {
        refusal_reason: view_refusal::NO_SUBJECT_FRAME,
        ok: 0,
        spots_used: 0,
        spots_seen: 4,
        ..ViewObservation::default()
    };
    let stand_in = StandIn::start(Samples {
        laser: None,
        view: Some(ViewObservation {
            header: Header::new(13, mono_now_ns(), UTC_UNKNOWN),
            camera_id: 1,
            ..refused
        }),
    });
    let out = stand_in.umbractl(&["status"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert_eq!(text(&out.stderr), "");
    let stdout = text(&out.stdout);
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    assert!(
        stdout.starts_with("view  #13  cam 1 sees cam 0  REFUSED (no_subject_frame)  4 seen  age "),
        "{stdout}"
    );
}
