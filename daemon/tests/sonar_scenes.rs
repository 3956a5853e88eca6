//! Obstacle scenes end to end: a simulated world is read by the robot's four LV sensors, the
//! readings travel as pulse-width bridge lines (or MaxBotix serial bytes), and the frame the
//! obstacle model makes of them is checked value by value.
//!
//! The array is the robot's: outer sensors 20 cm apart yawed 45° outward, inner ones 10 cm
//! apart facing forward, all on the front edge (x = 0.3 m) of a 0.6 m x 0.4 m footprint.

use umbrad::body::Mount;
use umbrad::sonar::bridge::{encode_line, Line, MAX_LINE_LEN};
use umbrad::sonar::model::LV_MAXSONAR_EZ;
use umbrad::sonar::obstacle::{Level, ObstacleFlags, Sector};
use umbrad::sonar::{
    BridgeDecoder, BridgeMessage, ObstacleConfig, ObstacleFrame, ObstacleModel, SensorMask,
    SensorSpec, Sequencer, SequencingMode, SerialDecoder, Validity, MAX_SENSORS,
};

const MS: u64 = 1_000_000;
const INCH_M: f64 = 0.0254;

fn robot() -> Vec<SensorSpec> {
    let mount = |y_m: f64, yaw_deg: f64| Mount {
        x_m: 0.3,
        y_m,
        yaw_deg,
        ..Mount::default()
    };
    [
        mount(0.10, 45.0),
        mount(0.05, 0.0),
        mount(-0.05, 0.0),
        mount(-0.10, -45.0),
    ]
    .into_iter()
    .enumerate()
    .map(|(id, mount)| SensorSpec {
        id: id as u8,
        model: LV_MAXSONAR_EZ,
        mount,
        beam_width_deg: 30.0,
    })
    .collect()
}

/// What the world looks like to the sensors.
#[derive(Clone, Copy)]
enum World {
    /// Nothing within range.
    Empty,
    /// A wall across the path, `x_m` ahead of the body origin.
    Wall { x_m: f64 },
    /// A thin pole at (x, y), body frame.
    Pole { x_m: f64, y_m: f64 },
}

/// Range the sensor reads in this world, inches, as the LV reports it (6..=254).
fn sense(world: World, sensor: &SensorSpec) -> u32 {
    let mount = &sensor.mount;
    let yaw = mount.yaw_deg.to_radians();
    let range_m = match world {
        World::Empty => f64::INFINITY,
        World::Wall { x_m } => {
            let ahead = x_m - mount.x_m;
            if ahead > 0.0 && yaw.cos() > 0.2 {
                ahead / yaw.cos()
            } else {
                f64::INFINITY
            }
        }
        World::Pole { x_m, y_m } => {
            let (dx, dy) = (x_m - mount.x_m, y_m - mount.y_m);
            let off_axis = (dy.atan2(dx) - yaw).to_degrees().abs();
            if off_axis <= sensor.beam_width_deg / 2.0 {
                dx.hypot(dy)
            } else {
                f64::INFINITY
            }
        }
    };
    let inches = (range_m / INCH_M).round();
    if inches.is_finite() {
        inches.clamp(6.0, 254.0) as u32
    } else {
        254
    }
}

/// The robot's array, chained behind a bridge in commanded mode.
struct Chain {
    decoder: BridgeDecoder,
    seq: Sequencer,
    model: ObstacleModel,
    t_ms: u64,
    bridge_cycle: u32,
}

/// What one sensor does in one cycle.
#[derive(Clone, Copy)]
enum Says {
    Inches(u32),
    NoPulse,
    Silent,
}

impl Chain {
    fn new(config: &ObstacleConfig) -> Self {
        let specs = robot();
        let mut models = [None; MAX_SENSORS];
        for s in &specs {
            models[usize::from(s.id)] = Some(s.model);
        }
        Self {
            decoder: BridgeDecoder::new(models),
            seq: Sequencer::new(SequencingMode::Commanded, specs.len(), 250),
            model: ObstacleModel::new(&specs, config),
            t_ms: 0,
            bridge_cycle: 0,
        }
    }

    /// One commanded cycle: trigger, the bridge's lines 49 ms apart, and the frame.
    fn cycle(&mut self, says: [Says; 4]) -> Option<ObstacleFrame> {
        let mut frames = Vec::new();
        let Self {
            decoder,
            seq,
            model,
            ..
        } = self;
        seq.trigger(self.t_ms * MS, |c| frames.push(model.update(c)));
        let cycle = self.bridge_cycle;
        let mut lines = vec![(1, Line::CycleStart { cycle })];
        for (id, s) in says.iter().enumerate() {
            let sensor = id as u8;
            let at = 49 * (id as u64 + 1);
            match *s {
                Says::Inches(v) => lines.push((
                    at,
                    Line::Pulse {
                        cycle,
                        sensor,
                        pulse_us: v * 147,
                    },
                )),
                Says::NoPulse => lines.push((at, Line::NoPulse { cycle, sensor })),
                Says::Silent => {}
            }
        }
        for (at, line) in lines {
            let mut buf = [0; MAX_LINE_LEN + 2];
            let n = encode_line(&line, &mut buf);
            decoder.push(&buf[..n], (self.t_ms + at) * MS, |m| match m {
                Ok(BridgeMessage::Reading(r)) => seq.reading(&r, |c| frames.push(model.update(c))),
                Ok(BridgeMessage::CycleStart { cycle, mono_ns }) => {
                    seq.cycle_start(cycle, mono_ns, |c| frames.push(model.update(c)))
                }
                other => panic!("unexpected {other:?}"),
            });
        }
        // The daemon's deadline for this cycle.
        let deadline = seq.next_deadline_ns();
        if let Some(d) = deadline {
            seq.poll(d, |c| frames.push(model.update(c)));
        }
        self.t_ms += 250;
        self.bridge_cycle += 1;
        assert!(frames.len() <= 1, "{} frames in one cycle", frames.len());
        frames.pop()
    }

    fn world(&mut self, world: World) -> ObstacleFrame {
        let specs = robot();
        let says = [0, 1, 2, 3].map(|i| Says::Inches(sense(world, &specs[i])));
        self.cycle(says).expect("a complete cycle makes a frame")
    }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn wall_ahead_is_caution_in_the_centre() {
    let mut chain = Chain::new(&ObstacleConfig::default());
    let wall = World::Wall { x_m: 0.3 + 0.8 };
    let mut frame = chain.world(wall);
    for _ in 0..3 {
        frame = chain.world(wall);
    }
    assert_eq!(frame.cycle, 4);
    let s = frame.sensors();
    assert_eq!(s[1].validity, Validity::Ok);
    assert!(close(s[1].range_m.unwrap(), 31.0 * INCH_M, 1e-9));
    assert_eq!(s[1].value, Some(31));
    // The outer sensors see the same wall at 0.8 / cos 45° = 1.13 m.
    assert_eq!(s[0].value, Some(45));
    let centre = frame.sector(Sector::Centre);
    assert_eq!(centre.sensors, SensorMask(0b0110));
    assert_eq!(centre.level, Level::Caution);
    assert_eq!(centre.nearest_sensor, Some(1));
    assert_eq!(frame.sector(Sector::Left).level, Level::Clear);
    assert_eq!(frame.sector(Sector::Right).nearest_sensor, Some(3));
    let n = frame.nearest.unwrap();
    assert_eq!((n.sensor, n.sector), (1, Sector::Centre));
    assert!(close(n.x_m, 0.3 + 31.0 * INCH_M, 1e-9) && close(n.y_m, 0.05, 1e-9));
    assert!(close(
        n.bearing_deg,
        0.05f64.atan2(n.x_m).to_degrees(),
        1e-9
    ));
    assert!(n.bearing_deg > 0.0 && n.bearing_deg < 3.0);
    assert_eq!(
        frame.flags,
        ObstacleFlags(ObstacleFlags::CAUTION),
        "{:#x}",
        frame.flags.0
    );
    // Closer than stop: the centre says stop.
    let mut frame = chain.world(World::Wall { x_m: 0.3 + 0.25 });
    for _ in 0..2 {
        frame = chain.world(World::Wall { x_m: 0.3 + 0.25 });
    }
    assert_eq!(frame.sector(Sector::Centre).level, Level::Stop);
    assert!(frame
        .flags
        .contains(ObstacleFlags::STOP | ObstacleFlags::CAUTION));
}

#[test]
fn obstacle_on_the_left_is_seen_by_the_left_sensor_only() {
    let mut chain = Chain::new(&ObstacleConfig::default());
    let pole = World::Pole { x_m: 0.6, y_m: 0.4 };
    let specs = robot();
    assert_eq!(sense(pole, &specs[0]), 17);
    let mut frame = chain.world(pole);
    for _ in 0..2 {
        frame = chain.world(pole);
    }
    let left = frame.sector(Sector::Left);
    assert_eq!(left.level, Level::Caution);
    assert_eq!(left.nearest_sensor, Some(0));
    assert_eq!(frame.sector(Sector::Centre).level, Level::Clear);
    assert_eq!(frame.sector(Sector::Centre).nearest_m, None);
    for s in &frame.sensors()[1..] {
        assert_eq!(s.validity, Validity::Clear);
    }
    let n = frame.nearest.unwrap();
    assert_eq!(n.sensor, 0);
    // The echo point is back at the pole, give or take the inch of resolution.
    assert!(close(n.x_m, 0.6, 0.02) && close(n.y_m, 0.4, 0.02), "{n:?}");
    assert!(close(n.bearing_deg, 0.4f64.atan2(0.6).to_degrees(), 1.5));
    assert_eq!(n.beam_width_deg, 30.0);
}

#[test]
fn nothing_around_is_clear_everywhere() {
    let mut chain = Chain::new(&ObstacleConfig::default());
    let frame = chain.world(World::Empty);
    assert!(frame
        .sensors()
        .iter()
        .all(|s| s.validity == Validity::Clear));
    assert!(frame.sensors().iter().all(|s| s.fresh && !s.stuck));
    assert_eq!(frame.nearest, None);
    assert_eq!(frame.flags, ObstacleFlags(0));
    for sector in Sector::ALL {
        let s = frame.sector(sector);
        assert!(!s.blind() && s.level == Level::Clear && s.nearest_m.is_none());
    }
}

#[test]
fn something_under_six_inches_is_too_close_and_stops() {
    let mut chain = Chain::new(&ObstacleConfig::default());
    let says = [
        Says::Inches(254),
        Says::Inches(6),
        Says::Inches(6),
        Says::Inches(254),
    ];
    chain.cycle(says);
    let frame = chain.cycle(says).unwrap();
    assert_eq!(frame.sensors()[1].validity, Validity::TooClose);
    assert!(close(
        frame.sensors()[1].range_m.unwrap(),
        6.0 * INCH_M,
        1e-9
    ));
    assert_eq!(frame.sector(Sector::Centre).level, Level::Stop);
}

#[test]
fn a_single_spike_does_not_stop_the_robot() {
    let mut chain = Chain::new(&ObstacleConfig::default());
    let wall = World::Wall { x_m: 2.0 };
    chain.world(wall);
    chain.world(wall);
    let says = [
        Says::Inches(sense(wall, &robot()[0])),
        Says::Inches(8),
        Says::Inches(67),
        Says::Inches(sense(wall, &robot()[3])),
    ];
    let frame = chain.cycle(says).unwrap();
    assert_eq!(frame.sensors()[1].value, Some(8));
    assert!(!frame.flags.contains(ObstacleFlags::CAUTION));
    assert_eq!(frame.sector(Sector::Centre).level, Level::Clear);
}

#[test]
fn unplugged_sensor_breaks_the_chain_and_is_reported() {
    let mut chain = Chain::new(&ObstacleConfig::default());
    chain.world(World::Empty);
    // Sensor 2 unplugged: its TX no longer fires sensor 3, so the bridge times out on both.
    let says = [
        Says::Inches(254),
        Says::Inches(254),
        Says::NoPulse,
        Says::NoPulse,
    ];
    let frame = chain.cycle(says).unwrap();
    let s = frame.sensors();
    assert_eq!(
        [s[0].validity, s[1].validity, s[2].validity, s[3].validity],
        [
            Validity::Clear,
            Validity::Clear,
            Validity::Error,
            Validity::Error
        ]
    );
    assert!(frame.sector(Sector::Right).blind());
    assert!(!frame.sector(Sector::Centre).blind());
    assert!(frame
        .flags
        .contains(ObstacleFlags::DEGRADED | ObstacleFlags::BLIND));
    assert!(!frame.flags.contains(ObstacleFlags::MISSING));

    // A bridge that says nothing about them (lines lost): missing from the cycle; their last
    // readings still count until they are older than stale_ms, then they are stale.
    let mut chain = Chain::new(&ObstacleConfig::default());
    chain.world(World::Wall { x_m: 1.5 });
    let silent = [
        Says::Inches(47),
        Says::Inches(47),
        Says::Silent,
        Says::Silent,
    ];
    let frame = chain.cycle(silent).unwrap();
    assert_eq!(frame.missing, SensorMask(0b1100));
    assert!(frame
        .flags
        .contains(ObstacleFlags::MISSING | ObstacleFlags::OVERRUN));
    assert_eq!(frame.sensors()[3].validity, Validity::Ok);
    assert!(!frame.sensors()[3].fresh);
    let mut frame = frame;
    for _ in 0..2 {
        frame = chain.cycle(silent).unwrap();
    }
    let s = frame.sensors()[3];
    assert_eq!(s.validity, Validity::Stale);
    assert_eq!(s.range_m, None);
    assert!(s.age_ns.unwrap() > 600 * MS);
    assert!(frame.sector(Sector::Right).blind());
    assert!(frame.flags.contains(ObstacleFlags::DEGRADED));
}

#[test]
fn a_sensor_that_never_reports_is_missing() {
    // Free-running: sensors 0 and 1 on their own ports, sensor 1's port never delivers.
    let specs = &robot()[..2];
    let mut model = ObstacleModel::new(specs, &ObstacleConfig::default());
    let mut seq = Sequencer::new(SequencingMode::FreeRunning, 2, 100);
    let mut port0 = SerialDecoder::new(0, LV_MAXSONAR_EZ).unwrap();
    let mut frames = Vec::new();
    seq.poll(0, |_| {});
    for k in 0..10u64 {
        let t = k * 50 * MS;
        port0.push(b"R039\r", t, |r| {
            seq.reading(&r.unwrap(), |c| frames.push(model.update(c)))
        });
        seq.poll(t, |c| frames.push(model.update(c)));
    }
    let frame = frames.last().unwrap();
    assert_eq!(frame.sensors()[0].validity, Validity::Ok);
    assert_eq!(frame.sensors()[0].value, Some(39));
    assert_eq!(frame.sensors()[1].validity, Validity::Missing);
    assert_eq!(frame.sensors()[1].age_ns, None);
    assert_eq!(frame.missing, SensorMask(0b10));
    assert!(frame
        .flags
        .contains(ObstacleFlags::DEGRADED | ObstacleFlags::MISSING));
    assert_eq!(port0.stats().readings_good, 10);
}

#[test]
fn a_stuck_sensor_is_flagged_while_the_others_see_the_robot_move() {
    let config = ObstacleConfig {
        stuck_cycles: 10,
        ..ObstacleConfig::default()
    };
    let mut chain = Chain::new(&config);
    let specs = robot();
    let mut flagged_at = None;
    // Driving towards a wall from 3 m: sensor 2 keeps saying 40 in.
    for k in 0..30 {
        let wall = World::Wall {
            x_m: 3.3 - 0.05 * f64::from(k),
        };
        let mut says = [0, 1, 2, 3].map(|i| Says::Inches(sense(wall, &specs[i])));
        says[2] = Says::Inches(40);
        let frame = chain.cycle(says).unwrap();
        assert!(!frame.sensors()[1].stuck && !frame.sensors()[0].stuck);
        if frame.sensors()[2].stuck && flagged_at.is_none() {
            flagged_at = Some(k);
            assert!(frame.flags.contains(ObstacleFlags::STUCK));
            // Flagged, not dropped: the range still counts.
            assert_eq!(frame.sensors()[2].validity, Validity::Ok);
        }
    }
    // The first cycle sets the reference value; ten unchanged cycles later it is flagged.
    assert_eq!(flagged_at, Some(10));

    // Parked in front of the same wall, nothing changes anywhere: never flagged.
    let mut chain = Chain::new(&config);
    for _ in 0..30 {
        let frame = chain.world(World::Wall { x_m: 1.3 });
        assert!(!frame.flags.contains(ObstacleFlags::STUCK));
    }
    // Open space on the right while the rest approaches a wall: clear is not stuck.
    let mut chain = Chain::new(&config);
    for k in 0..30 {
        let wall = World::Wall {
            x_m: 3.3 - 0.05 * f64::from(k),
        };
        let mut says = [0, 1, 2, 3].map(|i| Says::Inches(sense(wall, &specs[i])));
        says[3] = Says::Inches(254);
        let frame = chain.cycle(says).unwrap();
        assert!(!frame.flags.contains(ObstacleFlags::STUCK));
    }
}

#[test]
fn stuck_check_off_never_flags() {
    let config = ObstacleConfig {
        stuck_cycles: 0,
        ..ObstacleConfig::default()
    };
    let mut chain = Chain::new(&config);
    let specs = robot();
    for k in 0..80 {
        let wall = World::Wall {
            x_m: 6.0 - 0.05 * f64::from(k),
        };
        let mut says = [0, 1, 2, 3].map(|i| Says::Inches(sense(wall, &specs[i])));
        says[2] = Says::Inches(40);
        let frame = chain.cycle(says).unwrap();
        assert!(!frame.flags.contains(ObstacleFlags::STUCK));
    }
}
