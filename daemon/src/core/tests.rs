//! The core stepped on hand-made events: what each event publishes, with which sequence
//! numbers and times, and that the same events always give the same samples.

use std::path::Path;

use umbra_msg::{device_kind, device_state, fix_mode, fixed_str, reason, DeviceEntry};
use umbra_msg::{guidance_command, guidance_reason};

use super::*;
use crate::device::{DeviceReport, PortInput, PortTraffic};

const MS: u64 = 1_000_000;
const S: u64 = 1_000_000_000;

fn nmea(body: &str) -> String {
    let sum = body.bytes().fold(0u8, |acc, b| acc ^ b);
    format!("${body}*{sum:02X}\r\n")
}

/// One GGA + RMC epoch at 12:00:0`n` UTC, 9 satellites, HDOP 0.9.
fn epoch(n: u32) -> Vec<u8> {
    let gga = nmea(&format!(
        "GPGGA,12000{n}.00,4807.0380,N,01131.0000,E,1,09,0.9,545.4,M,46.9,M,,"
    ));
    let rmc = nmea(&format!(
        "GPRMC,12000{n}.00,A,4807.0380,N,01131.0000,E,0.0,84.4,050326,003.1,W"
    ));
    format!("{gga}{rmc}").into_bytes()
}

fn config(text: &str) -> Config {
    Config::parse(text, Path::new("test.toml"), Path::new("/")).expect("valid config")
}

fn gps_config() -> Config {
    config("[gps]\ndevice = \"/dev/ttyUSB0\"\n")
}

fn entry(name: &str, kind: u8, state: u8, since: u64) -> DeviceEntry {
    let mut e = DeviceEntry {
        kind,
        state,
        state_since_mono_ns: since,
        ..DeviceEntry::default()
    };
    umbra_msg::set_fixed_str(&mut e.name, name);
    umbra_msg::set_fixed_str(&mut e.path, "/dev/ttyUSB0");
    e
}

fn start(mono_ns: u64) -> CoreEvent {
    CoreEvent::Start {
        mono_ns,
        devices: vec![DeviceReport {
            index: 0,
            entry: entry("gps", device_kind::GPS, device_state::ABSENT, 0),
        }],
    }
}

fn read(mono_ns: u64, bytes: Vec<u8>) -> CoreEvent {
    CoreEvent::Gps(PortTraffic {
        device: 0,
        port: 0,
        input: PortInput::Read { mono_ns, bytes },
    })
}

fn gps(samples: &[Sample]) -> Vec<GpsFix> {
    samples
        .iter()
        .filter_map(|s| match s {
            Sample::Gps(g) => Some(**g),
            _ => None,
        })
        .collect()
}

fn devices(samples: &[Sample]) -> Vec<DeviceStatus> {
    samples
        .iter()
        .filter_map(|s| match s {
            Sample::Devices(d) => Some(**d),
            _ => None,
        })
        .collect()
}

#[test]
fn the_start_says_nothing_is_known_yet() {
    let mut core = Core::new(&gps_config());
    let mut out = Vec::new();
    core.step(&start(5 * MS), &mut out);
    let fixes = gps(&out);
    assert_eq!(fixes.len(), 1);
    assert_eq!((fixes[0].header.seq, fixes[0].header.mono_ns), (1, 5 * MS));
    assert_eq!(fixes[0].header.schema_version, umbra_msg::SCHEMA_VERSION);
    assert_eq!((fixes[0].mode, fixes[0].usable), (fix_mode::NOT_SEEN, 0));
    let table = devices(&out);
    assert_eq!(table.len(), 1);
    assert_eq!((table[0].header.seq, table[0].count), (1, 1));
    assert_eq!(fixed_str(&table[0].devices[0].name), "gps");
    assert!(!core.every_device_tried());
    assert_eq!(
        core.status_line(),
        "gps: no data; position: none; devices 0/1 receiving"
    );
    // The position says so too, and again at its steady 20 Hz.
    let positions: Vec<_> = out
        .iter()
        .filter_map(|s| match s {
            Sample::Position(p) => Some(**p),
            _ => None,
        })
        .collect();
    assert_eq!(positions.len(), 1);
    assert_eq!((positions[0].source, positions[0].usable), (0, 0));
    assert!(positions[0].lat_deg.is_nan());
    assert_eq!(core.next_deadline_ns(), Some(5 * MS + 50 * MS));
    // The fix turns stale the gate's 3 s after the start.
    let mut now = 5 * MS;
    while let Some(event) = core.next_timed_event(5 * MS + 3 * S + 1) {
        now = event.mono_ns();
        core.step(&event, &mut out);
    }
    assert_eq!(now, 5 * MS + 3 * S + 1);
    assert_eq!(gps(&out).len(), 2);
    assert_eq!(gps(&out)[1].header.mono_ns, 5 * MS + 3 * S + 1);
}

#[test]
fn an_epoch_is_published_when_its_bytes_arrive_and_counted_on_devices() {
    let mut core = Core::new(&gps_config());
    let mut out = Vec::new();
    core.step(&start(0), &mut out);
    out.clear();
    // The first epoch is published on the next one's first sentence (the ender is not
    // learned yet); the second on its own RMC.
    core.step(&read(1000 * MS, epoch(1)), &mut out);
    core.step(&read(2000 * MS, epoch(2)), &mut out);
    core.step(&read(3000 * MS, epoch(3)), &mut out);
    let fixes = gps(&out);
    assert!(fixes.len() >= 2, "{} fixes", fixes.len());
    let last = fixes.last().unwrap();
    assert_eq!(last.mode, fix_mode::FIX_3D);
    assert_eq!(last.sats_used, 9);
    assert!(
        (last.lat_deg - (48.0 + 7.038 / 60.0)).abs() < 1e-9,
        "{}",
        last.lat_deg
    );
    assert_eq!(last.unusable_reason, reason::SETTLING);
    let seqs: Vec<u64> = fixes.iter().map(|f| f.header.seq).collect();
    assert_eq!(seqs, (2..2 + fixes.len() as u64).collect::<Vec<_>>());
    // Decoding counters reach `devices` with the task's next report.
    let report = DeviceReport {
        index: 0,
        entry: entry("gps", device_kind::GPS, device_state::RECEIVING, 1000 * MS),
    };
    core.step(&CoreEvent::Device(Box::new(report)), &mut out);
    let table = devices(&out);
    let gps = table.last().unwrap().devices[0];
    assert_eq!(gps.state, device_state::RECEIVING);
    assert_eq!(gps.sentences_good, 6);
    assert_eq!(gps.bytes, (epoch(1).len() * 3) as u64);
    assert_eq!(table.last().unwrap().header.seq, 2);
    assert!(core.every_device_tried());
    assert!(core
        .status_line()
        .starts_with("gps: 3D fix, 9 sats, unusable (settling); "));
}

#[test]
fn a_silent_receiver_is_republished_stale_every_second() {
    let mut core = Core::new(&gps_config());
    let mut out = Vec::new();
    core.step(&start(0), &mut out);
    core.step(&read(1000 * MS, epoch(1)), &mut out);
    core.step(&read(2000 * MS, epoch(2)), &mut out);
    // The line goes quiet: epoch 2 goes out, within 100 ms.
    let before = gps(&out).len();
    while gps(&out).len() == before {
        let event = core.next_timed_event(u64::MAX).unwrap();
        assert!(event.mono_ns() < 2100 * MS, "{event:?}");
        core.step(&event, &mut out);
    }
    assert_eq!(gps(&out).last().map(|f| f.fix_mono_ns), Some(2000 * MS));
    out.clear();
    let due = 2000 * MS + 3 * S + 1;
    // Ticks before the deadline (the position's steady rate) publish no gps sample.
    while let Some(event) = core.next_timed_event((due) - 1) {
        core.step(&event, &mut out);
    }
    assert!(gps(&out).is_empty());
    assert_eq!(core.gps_deadline_ns(), Some(due));
    core.step(&core.gps_due(due).unwrap(), &mut out);
    let stale = gps(&out);
    assert_eq!(stale.len(), 1);
    assert_eq!(
        (stale[0].unusable_reason, stale[0].header.mono_ns),
        (reason::STALE, due)
    );
    // Still the last fix's position, said to be stale; again a second later.
    assert!(stale[0].lat_deg.is_finite());
    out.clear();
    while let Some(event) = core.next_timed_event(due + S) {
        core.step(&event, &mut out);
    }
    assert_eq!(gps(&out).len(), 1);
    assert_eq!(gps(&out)[0].header.mono_ns, due + S);
}

#[test]
fn a_broken_stream_loses_the_sentence_in_flight() {
    let mut core = Core::new(&gps_config());
    let mut out = Vec::new();
    core.step(&start(0), &mut out);
    let bytes = epoch(1);
    let (head, tail) = bytes.split_at(20);
    core.step(&read(MS, head.to_vec()), &mut out);
    core.step(
        &CoreEvent::Gps(PortTraffic {
            device: 0,
            port: 0,
            input: PortInput::Broken { mono_ns: 2 * MS },
        }),
        &mut out,
    );
    core.step(&read(3 * MS, tail.to_vec()), &mut out);
    core.step(&read(4 * MS, epoch(2)), &mut out);
    let counters = core.gps.as_ref().unwrap().counters();
    // The GGA cut in two never decodes; the rest do.
    assert_eq!(counters.sentences_good, 3, "{counters:?}");
}

#[test]
fn a_bridge_that_runs_another_configuration_is_named_on_devices() {
    let text = "[sonar]\nsequencing = \"commanded\"\ncycle_ms = 100\n\
        [sonar.bridge]\nport = \"/dev/ttyACM0\"\n\
        [sonar.footprint]\nlength_m = 0.6\nwidth_m = 0.4\n\
        [[sonar.sensors]]\nid = 0\nname = \"a\"\nmodel = \"lv_maxsonar_ez\"\n\
        mount = { x_m = 0.3, y_m = 0.0, yaw_deg = 0.0, beam_width_deg = 30.0 }\n";
    let mut core = Core::new(&config(text));
    let mut out = Vec::new();
    core.step(
        &CoreEvent::Start {
            mono_ns: 0,
            devices: vec![DeviceReport {
                index: 0,
                entry: entry(
                    "sonar-bridge",
                    device_kind::SONAR_BRIDGE,
                    device_state::OPEN,
                    0,
                ),
            }],
        },
        &mut out,
    );
    out.clear();
    // A status line for a constant loop of 4 sensors.
    let status = nmea("SBS,1,L,4").into_bytes();
    core.step(
        &CoreEvent::Sonar(PortTraffic {
            device: 0,
            port: 0,
            input: PortInput::Read {
                mono_ns: 7 * MS,
                bytes: status,
            },
        }),
        &mut out,
    );
    let table = devices(&out);
    assert_eq!(table.len(), 1, "{out:?}");
    let bridge = table[0].devices[0];
    let error = fixed_str(&bridge.last_error);
    assert!(error.starts_with("/dev/ttyUSB0: "), "{error}");
    assert_eq!(bridge.last_error_mono_ns, 7 * MS);
    // Commanded: a trigger written starts a cycle, closed by the next one.
    out.clear();
    for t in [100, 200] {
        core.step(
            &CoreEvent::Sonar(PortTraffic {
                device: 0,
                port: 0,
                input: PortInput::Wrote {
                    mono_ns: t * MS,
                    bytes: vec![b'T'],
                },
            }),
            &mut out,
        );
    }
    let obstacles = out
        .iter()
        .filter(|s| matches!(s, Sample::Obstacles(_)))
        .count();
    assert_eq!(obstacles, 1, "{out:?}");
    assert_eq!(
        core.next_deadline_ns(),
        None,
        "commanded cycles close on triggers only"
    );
}

#[test]
fn the_same_events_give_the_same_samples() {
    let events = [
        start(0),
        read(1000 * MS, epoch(1)),
        read(2000 * MS, epoch(2)),
        CoreEvent::Tick { mono_ns: 6 * S },
        CoreEvent::Gps(PortTraffic {
            device: 0,
            port: 0,
            input: PortInput::Due { mono_ns: 6 * S },
        }),
        read(7 * S, epoch(3)),
    ];
    let run = || {
        let mut core = Core::new(&gps_config());
        let mut out = Vec::new();
        for e in &events {
            core.step(e, &mut out);
        }
        out
    };
    let (a, b) = (run(), run());
    assert!(a.len() >= 5, "{a:?}");
    // Bit for bit: NaN fields compare equal only through their bytes.
    assert_eq!(format!("{a:?}"), format!("{b:?}"));
}

/// Steps `event`, then ticks at every deadline up to `until_ns`; returns the GPS samples.
fn step_and_tick(core: &mut Core, event: CoreEvent, until_ns: u64) -> Vec<GpsFix> {
    let mut out = Vec::new();
    core.step(&event, &mut out);
    while let Some(event) = core.next_timed_event(until_ns) {
        core.step(&event, &mut out);
    }
    gps(&out)
}

#[test]
fn an_epoch_without_its_usual_last_sentence_goes_out_on_silence_not_with_the_next() {
    let mut core = Core::new(&gps_config());
    let mut out = Vec::new();
    core.step(&start(0), &mut out);
    // GGA + RMC each second; the receiver pauses between its two sentences for 5 ms.
    let sentence = |n: u32, which: usize| {
        let bytes = epoch(n);
        let text = String::from_utf8(bytes).unwrap();
        let line = text.split_inclusive('\n').nth(which).unwrap().to_string();
        line.into_bytes()
    };
    let quiet = crate::gps::receiver::QuietRule::FLOOR_NS;
    let mut published = Vec::new();
    for n in 1..=4u32 {
        let t = u64::from(n) * S;
        published.extend(step_and_tick(&mut core, read(t, sentence(n, 0)), t));
        published.extend(step_and_tick(
            &mut core,
            read(t + 5 * MS, sentence(n, 1)),
            t + 900 * MS,
        ));
    }
    // Every epoch went out within the second it was sent in, on silence or on its RMC.
    let times: Vec<i64> = published.iter().map(|f| f.header.utc_ns).collect();
    assert_eq!(times.len(), 4, "{published:?}");
    assert!(
        times.windows(2).all(|w| w[1] - w[0] == 1_000_000_000),
        "{times:?}"
    );
    // The RMC is the learned ender now: epoch 4 went out on it, at once.
    let last = published.last().unwrap();
    assert_eq!(last.header.mono_ns, 4 * S + 5 * MS);
    // Epoch 5 loses its RMC: it goes out once the line is quiet, not with epoch 6.
    let t5 = 5 * S;
    let fives = step_and_tick(&mut core, read(t5, sentence(5, 0)), t5 + 900 * MS);
    assert_eq!(fives.len(), 1, "{fives:?}");
    let five = fives[0];
    assert_eq!(five.fix_mono_ns, t5);
    let waited = five.header.mono_ns - t5;
    let rule = core.gps.as_ref().unwrap().quiet_rule().quiet_ns();
    assert!(
        waited >= quiet && waited == rule,
        "waited {waited} ns, rule {rule} ns"
    );
    assert!(
        rule >= 3 * 5 * MS,
        "the 5 ms pause inside a burst counts: {rule}"
    );
    assert_eq!(five.header.utc_ns - last.header.utc_ns, 1_000_000_000);
    // Epoch 6 publishes itself only.
    let sixes = step_and_tick(&mut core, read(6 * S, epoch(6)), 6 * S + 900 * MS);
    assert_eq!(sixes.len(), 1);
    assert_eq!(sixes[0].header.utc_ns - five.header.utc_ns, 1_000_000_000);
}

fn guidance(samples: &[Sample]) -> Vec<Guidance> {
    samples
        .iter()
        .filter_map(|s| match s {
            Sample::Guidance(g) => Some(**g),
            _ => None,
        })
        .collect()
}

/// A receiver with a compass at 48°07.038' N 11°31.000' E, and a route north of it; the gate
/// settles at once.
fn nav_config(route: &str) -> Config {
    config(&format!(
        "[gps]\ndevice = \"/dev/ttyUSB0\"\n[gps.gate]\nsettle_s = 0.0\n{route}\n[guidance]\n"
    ))
}

/// Epoch `n` with a true heading (HDT) of `heading` degrees, and `extra` sentences.
fn compass_epoch(n: u32, heading: f64, extra: &str) -> Vec<u8> {
    let mut e = epoch(n);
    e.extend(nmea(&format!("HEHDT,{heading:.1},T")).into_bytes());
    e.extend(extra.as_bytes());
    e
}

#[test]
fn every_fix_is_followed_by_its_guidance_with_sequence_numbers_of_its_own() {
    let mut core = Core::new(&nav_config(
        "[[route.waypoint]]\nname = \"N\"\nlat = 48.2\nlon = 11.516666666666667\n",
    ));
    assert!(core.navigates());
    let mut out = Vec::new();
    core.step(&start(0), &mut out);
    let first = guidance(&out);
    assert_eq!(first.len(), 1);
    assert_eq!(
        (first[0].header.seq, first[0].command),
        (1, guidance_command::STOP)
    );
    assert_eq!(first[0].reason, guidance_reason::NO_POSITION);
    out.clear();
    for n in 1..=3 {
        core.step(
            &read(u64::from(n) * S, compass_epoch(n, 350.0, "")),
            &mut out,
        );
    }
    // Each gps sample comes first, its guidance right after it.
    let order: Vec<&str> = out
        .iter()
        .filter_map(|s| match s {
            Sample::Gps(_) => Some("gps"),
            Sample::Guidance(_) => Some("guidance"),
            _ => None,
        })
        .collect();
    assert!(
        order.len() >= 4 && order.chunks(2).all(|p| p == ["gps", "guidance"]),
        "{order:?}"
    );
    // With fusion, the position comes between the two.
    let fused: Vec<&str> = out
        .iter()
        .filter_map(|s| match s {
            Sample::Gps(_) => Some("gps"),
            Sample::Position(_) => Some("position"),
            Sample::Guidance(_) => Some("guidance"),
            _ => None,
        })
        .collect();
    assert!(
        fused
            .chunks(3)
            .all(|p| p == ["gps", "position", "guidance"]),
        "{fused:?}"
    );
    let g = *guidance(&out).last().unwrap();
    assert_eq!(g.header.seq, 1 + (order.len() / 2) as u64);
    // Due north from 350 (the fused heading, from the compass): right by 10 degrees.
    assert_eq!(g.command, guidance_command::RIGHT);
    assert_eq!(g.heading_source, umbra_msg::heading_source::FUSED);
    assert!(
        (g.heading_error_deg - 10.0).abs() < 1e-3,
        "{}",
        g.heading_error_deg
    );
    assert!((g.bearing_deg - 0.0).abs() < 1e-6 || (g.bearing_deg - 360.0).abs() < 1e-6);
    assert!(
        core.status_line().contains("nav: right to 1/1 N"),
        "{}",
        core.status_line()
    );
}

#[test]
fn a_silent_receiver_is_dead_reckoned_then_guidance_stops_when_the_position_is_not_usable() {
    let mut core = Core::new(&nav_config(
        "[[route.waypoint]]\nname = \"N\"\nlat = 48.2\nlon = 11.516666666666667\n",
    ));
    let mut out = Vec::new();
    core.step(&start(0), &mut out);
    core.step(&read(S, compass_epoch(1, 350.0, "")), &mut out);
    // Then nothing: the core's deadlines, as the live loop steps them, for 70 s.
    while let Some(event) = core.next_timed_event(71 * S) {
        core.step(&event, &mut out);
    }
    let positions: Vec<Position> = out
        .iter()
        .filter_map(|s| match s {
            Sample::Position(p) => Some(**p),
            _ => None,
        })
        .collect();
    // gps, then dead reckoning (no wheels: the motion model alone), then none once its
    // covariance passes the bound.
    let mut sources: Vec<u8> = positions.iter().map(|p| p.source).collect();
    sources.dedup();
    use umbra_msg::position_source as src;
    assert_eq!(
        sources,
        [src::NONE, src::GPS, src::DEAD_RECKONING, src::NONE]
    );
    let fixed = positions.iter().position(|p| p.source == src::GPS).unwrap();
    let lost = positions[fixed..].iter().find(|p| p.source == src::NONE);
    let lost = lost.expect("the position becomes unusable");
    let sigma = crate::fusion::horizontal_sigma_of(&lost.cov_en_m2);
    assert!(sigma > 3.0, "{sigma}");
    // Guidance steers on the fix; without wheels or compass the fused heading soon becomes
    // too uncertain to steer by; and at the instant the position goes, guidance says so.
    let g = guidance(&out);
    let stop = g
        .iter()
        .find(|g| g.header.mono_ns == lost.header.mono_ns)
        .expect("guidance at the loss");
    assert_eq!(
        (stop.command, stop.reason),
        (guidance_command::STOP, guidance_reason::NO_POSITION)
    );
    assert!(g.iter().any(|g| g.command == guidance_command::RIGHT));
    let blind = g
        .iter()
        .find(|g| g.reason == guidance_reason::NO_HEADING)
        .expect("the heading goes first");
    assert!(blind.header.mono_ns < lost.header.mono_ns);
}

#[test]
fn control_events_step_like_requests_and_replay_to_the_same_samples() {
    let gpx = br#"<gpx version="1.1" xmlns="http://www.topografix.com/GPX/1/1"><rte>
<rtept lat="48.2" lon="11.5"><name>far</name></rtept></rte></gpx>"#;
    let events = vec![
        start(0),
        read(S, compass_epoch(1, 90.0, "")),
        read(2 * S, compass_epoch(2, 90.0, "")),
        CoreEvent::Control(Box::new(ControlEvent {
            mono_ns: 2 * S + 1,
            command: umbra_msg::control::command::ROUTE_LOAD,
            payload: gpx.to_vec(),
        })),
        read(3 * S, compass_epoch(3, 90.0, "")),
    ];
    let run = || {
        let mut core = Core::new(&nav_config(""));
        let mut out = Vec::new();
        for e in &events {
            core.step(e, &mut out);
        }
        out
    };
    let out = run();
    let g = guidance(&out);
    assert_eq!(g[0].command, guidance_command::NO_ROUTE);
    let loaded = g
        .iter()
        .find(|g| g.header.mono_ns == 2 * S + 1)
        .expect("the load's guidance");
    assert_eq!(fixed_str(&loaded.waypoint_name), "far");
    assert_eq!(g.last().unwrap().waypoint_count, 1);
    // A record of the same events replays to the same samples (NaN fields compare through
    // their formatting).
    assert!(format!("{out:?}") == format!("{:?}", run()));
}

#[test]
fn the_receivers_route_comes_from_rmb_in_its_epochs() {
    let mut core = Core::new(&nav_config("[route]\nfollow_receiver = true\n"));
    let mut out = Vec::new();
    core.step(&start(0), &mut out);
    // Destination "DOCK" at 48°08.000' N 11°31.000' E, steer right, not arrived.
    let rmb = nmea("GPRMB,A,0.01,R,HOME,DOCK,4808.000,N,01131.000,E,0.53,0.0,1.9,V,A");
    for n in 1..=3 {
        core.step(
            &read(u64::from(n) * S, compass_epoch(n, 0.0, &rmb)),
            &mut out,
        );
    }
    let g = *guidance(&out).last().unwrap();
    assert_eq!(fixed_str(&g.waypoint_name), "DOCK");
    assert_eq!((g.waypoint_index, g.waypoint_count), (0, 1));
    // 0.962 arc minutes of latitude north: about 1.78 km, due north.
    assert!((g.distance_m - 1784.0).abs() < 5.0, "{}", g.distance_m);
    assert_eq!(g.command, guidance_command::FORWARD);
    let arrived = nmea("GPRMB,A,0.00,R,HOME,DOCK,4808.000,N,01131.000,E,0.00,0.0,0.0,A,A");
    core.step(&read(4 * S, compass_epoch(4, 0.0, &arrived)), &mut out);
    core.step(&read(5 * S, compass_epoch(5, 0.0, &arrived)), &mut out);
    let g = *guidance(&out).last().unwrap();
    assert_eq!(
        (g.command, g.reason),
        (guidance_command::ARRIVED, guidance_reason::ROUTE_DONE)
    );
}

#[test]
fn without_navigation_route_requests_are_unavailable_and_nothing_is_published() {
    let mut core = Core::new(&gps_config());
    assert!(!core.navigates());
    let mut out = Vec::new();
    let (reply, waypoints) = core.request(
        &ControlEvent {
            mono_ns: 1,
            command: umbra_msg::control::command::ROUTE_SHOW,
            payload: Vec::new(),
        },
        &mut out,
    );
    assert_eq!(reply.status, umbra_msg::control::status::UNAVAILABLE);
    assert!(reply.message().contains("navigation is switched off"));
    assert!(waypoints.is_empty() && out.is_empty());
}

#[test]
fn an_imu_sample_is_fused_and_its_position_followed_by_guidance_as_odometrys_is() {
    let mut core = Core::new(&nav_config(
        "[[route.waypoint]]\nname = \"N\"\nlat = 48.2\nlon = 11.516666666666667\n",
    ));
    let mut out = Vec::new();
    core.step(&start(0), &mut out);
    // Before the first fix fusion has nothing to move: no position.
    let early = crate::fusion::ImuInput {
        mono_ns: S / 2,
        rate_dps: [0.0, 0.0, -10.0],
    };
    out.clear();
    core.step(&CoreEvent::Imu(early), &mut out);
    assert!(out.is_empty(), "{out:?}");
    // Fusion starts on the receiver's first epochs with a heading.
    for n in 1..=3 {
        core.step(
            &read(u64::from(n) * S, compass_epoch(n, 350.0, "")),
            &mut out,
        );
    }
    let heading_at_fix = positions(&out).last().unwrap().heading_deg;
    assert!((heading_at_fix - 350.0).abs() < 0.5, "{heading_at_fix}");
    // A right turn at 10°/s (clockwise: negative about up), 50 samples a second for 1 s.
    out.clear();
    for k in 1..=50u64 {
        let imu = crate::fusion::ImuInput {
            mono_ns: 3 * S + k * 20 * MS,
            rate_dps: [0.0, 0.0, -10.0],
        };
        core.step(&CoreEvent::Imu(imu), &mut out);
    }
    let kinds: Vec<&str> = out
        .iter()
        .map(|s| match s {
            Sample::Position(_) => "position",
            Sample::Guidance(_) => "guidance",
            _ => "other",
        })
        .collect();
    assert_eq!(kinds, ["position", "guidance"].repeat(50));
    let last = *positions(&out).last().unwrap();
    assert_eq!(last.header.mono_ns, 4 * S);
    // The heading turned clockwise, from 350° towards north.
    let turned = (last.heading_deg - heading_at_fix).rem_euclid(360.0);
    assert!((4.0..=11.0).contains(&turned), "turned {turned}°");
    // A sample without a yaw rate says nothing.
    out.clear();
    let unmeasured = crate::fusion::ImuInput {
        mono_ns: 4 * S + 20 * MS,
        rate_dps: [0.0, 0.0, f64::NAN],
    };
    core.step(&CoreEvent::Imu(unmeasured), &mut out);
    assert!(out.is_empty(), "{out:?}");
}

fn positions(samples: &[Sample]) -> Vec<Position> {
    samples
        .iter()
        .filter_map(|s| match s {
            Sample::Position(p) => Some(**p),
            _ => None,
        })
        .collect()
}
