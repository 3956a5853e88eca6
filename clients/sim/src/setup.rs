//! From a scenario to the simulation's parts: the world, the sensors' and the robot's
//! parameters, the shadow at a point, the daemon's route.

use std::path::Path;

use umbrad::sim_api::config::{CameraSection, CameraSource};

use crate::daemon::{FusionMap, MapSurface, RouteWaypoint};
use crate::gps::{Shadow, UtcTime};
use crate::report::{self, Expectation, PlotScene, Summary};
use crate::robot::{ImuParams, OdometryParams, RobotParams};
use crate::scenario::{self, Scenario, WaypointsReached};
use crate::sonar::{DaemonSensor, SonarParams};
use crate::world::{self, distance_to_polygon_edge, point_in_polygon, Footprint, World};

/// UTC at simulated time 0: a fixed instant, so that a seed gives the same bytes every run.
pub const UTC_START: UtcTime = UtcTime {
    year: 2026,
    month: 6,
    day: 1,
    seconds_of_day: 36_000.0,
};
/// [`UTC_START`] as Unix seconds (2026-06-01T10:00:00Z).
pub const UTC_START_UNIX_S: i64 = 1_780_308_000;

/// The world the scenario describes.
pub fn world(s: &Scenario) -> World {
    World {
        obstacles: s
            .obstacle
            .iter()
            .map(|o| match o {
                scenario::Obstacle::Box {
                    center,
                    size,
                    yaw_deg,
                    height_m,
                    ..
                } => world::Obstacle::Box {
                    center: *center,
                    size: *size,
                    yaw_deg: *yaw_deg,
                    height_m: *height_m,
                },
                scenario::Obstacle::Cylinder {
                    center,
                    radius_m,
                    height_m,
                    ..
                } => world::Obstacle::Cylinder {
                    center: *center,
                    radius_m: *radius_m,
                    height_m: *height_m,
                },
            })
            .collect(),
        surfaces: s
            .structure
            .iter()
            .map(|st| world::Surface {
                name: st.name.clone(),
                points: st.polygon.clone(),
            })
            .collect(),
    }
}

/// The robot's footprint.
pub fn footprint(s: &Scenario) -> Footprint {
    let f = s.robot.footprint;
    Footprint {
        front_m: f.front_m,
        rear_m: f.rear_m,
        half_width_m: f.half_width_m,
    }
}

/// The robot's motion limits.
pub fn robot(s: &Scenario) -> RobotParams {
    RobotParams {
        max_speed_mps: s.robot.max_speed_mps,
        max_accel_mps2: s.robot.max_accel_mps2,
        max_turn_rate_dps: s.robot.max_turn_rate_dps,
        track_width_m: s.robot.track_width_m,
    }
}

/// The wheel odometry's errors.
pub fn odometry(s: &Scenario) -> OdometryParams {
    let o = s.robot.odometry;
    OdometryParams {
        scale_error: o.scale_error,
        slip_sigma: o.slip_sigma,
        yaw_drift_dps: o.yaw_drift_dps,
    }
}

/// The IMU's gyro errors and its rate, Hz: none without `[robot.imu]` or at a rate of 0.
pub fn imu(s: &Scenario) -> Option<(ImuParams, f64)> {
    let i = s.robot.imu.filter(scenario::Imu::publishes)?;
    let params = ImuParams {
        gyro_noise_dps: i.gyro_noise_dps,
        gyro_bias_dps: i.gyro_bias_dps,
        gyro_bias_walk_dps: i.gyro_bias_walk_dps,
    };
    Some((params, i.rate_hz))
}

/// Sonar `i`'s parameters.
pub fn sonar(s: &scenario::Sonar) -> SonarParams {
    SonarParams {
        model: s
            .spec()
            .expect("a validated scenario names built-in serial models only"),
        mount: s.mount,
        sigma_m: s.sigma_m,
        beam_half_angle_deg: s.beam_half_angle_deg,
    }
}

/// The daemon's `[sonar]` section for the scenario's sonars on `ports`.
pub fn daemon_sonar(s: &Scenario, params: &[SonarParams], ports: &[&Path]) -> Option<String> {
    if s.sonar.is_empty() {
        return None;
    }
    let sensors: Vec<DaemonSensor<'_>> = s
        .sonar
        .iter()
        .zip(params)
        .zip(ports)
        .map(|((sonar, params), port)| DaemonSensor {
            name: &sonar.name,
            model_name: &sonar.model,
            params,
            port,
        })
        .collect();
    Some(crate::sonar::daemon_sonar_toml(&sensors, &footprint(s)))
}

/// The daemon's `[fusion]` frame, map and sensor specifications: the scenario's datum, its
/// mapped structures, its compass's noise, its wheels' slip and its gyros' errors.
pub fn daemon_fusion(s: &Scenario) -> Option<FusionMap> {
    let surfaces = s
        .structure
        .iter()
        .filter(|st| st.mapped)
        .map(|st| MapSurface {
            name: st.name.clone(),
            corners: st.polygon.clone(),
            facing: st.facing,
        })
        .collect();
    Some(FusionMap {
        datum: s.datum,
        surfaces,
        compass_sigma_deg: s.gps.heading.then_some(s.gps.heading_sigma_deg),
        odometry_slip_sigma: s.robot.odometry.slip_sigma,
        gyro: imu(s).map(|(params, _)| params),
    })
}

/// The daemon's `[[camera]]` sections for the scenario's cameras: each a bus camera (the
/// simulator publishes its frames) with the scenario's rig, mount and rate; its id is its index
/// in the scenario. Laser-off frames are flagged on the bus, so `pulsed` is not the daemon's.
pub fn daemon_cameras(s: &Scenario) -> Vec<CameraSection> {
    s.camera
        .iter()
        .enumerate()
        .map(|(i, c)| CameraSection {
            id: i as u32,
            name: c.name.clone(),
            rig: c.rig_path.clone(),
            source: CameraSource::Bus,
            files: Vec::new(),
            dir: None,
            device: None,
            pixel_format: None,
            fps: c.fps,
            pulsed: false,
            mount: c.mount,
            observes: None,
            observe_window_ms: None,
            loaded_rig: None,
        })
        .collect()
}

/// The daemon's route.
pub fn route(s: &Scenario) -> Vec<RouteWaypoint> {
    s.waypoints_geodetic()
        .into_iter()
        .map(|(name, g, radius_m)| RouteWaypoint {
            name,
            lat_deg: g.lat_deg,
            lon_deg: g.lon_deg,
            radius_m,
        })
        .collect()
}

/// The shadow zone holding `p` (the first in the file), if any.
pub fn zone_at(s: &Scenario, p: [f64; 2]) -> Option<usize> {
    s.zone.iter().position(|z| point_in_polygon(p, &z.polygon))
}

/// The GPS shadow at `p`: the deepest zone's profile there (of equally deep ones, the first
/// in the file), its depth ramping from 0 at the zone's edge to 1 at `edge_m` inside.
pub fn shadow_at(s: &Scenario, p: [f64; 2]) -> Option<Shadow> {
    s.zone
        .iter()
        .filter(|z| point_in_polygon(p, &z.polygon))
        .map(|z| {
            let inside = distance_to_polygon_edge(p, &z.polygon);
            let depth = if z.edge_m > 0.0 {
                (inside / z.edge_m).clamp(0.0, 1.0)
            } else {
                1.0
            };
            Shadow {
                depth,
                sats: z.sats,
                hdop: z.hdop,
                error_m: z.error_m,
                multipath_bias_m: z.multipath_bias_m,
                bias_m: z.bias_m,
                reported_error_scale: z.reported_error_scale,
                compass_deviation_deg: z.compass_deviation_deg,
                loss_after_s: z.loss_after_s,
                recovery_s: z.recovery_s,
            }
        })
        // The deepest; of equally deep ones the first in the file (`max_by` keeps the last).
        .fold(None, |best: Option<Shadow>, z| match best {
            Some(b) if b.depth >= z.depth => Some(b),
            _ => Some(z),
        })
}

/// The scenario's zones, for the report.
pub fn zones(s: &Scenario) -> Vec<report::Zone> {
    s.zone
        .iter()
        .map(|z| report::Zone {
            name: z.name.clone(),
            polygon: z.polygon.clone(),
        })
        .collect()
}

/// What the run measured beyond the summary's own keys, for the expectations.
#[derive(Debug, Clone, Default)]
pub struct Checks {
    /// Per source (`report::Source` order): samples with a covariance, and how many had
    /// the truth inside their 95% ellipse.
    pub ellipse_95: [(usize, usize); report::SOURCES],
    /// Per source, the published samples, with a position or not.
    pub source_samples: [usize; report::SOURCES],
    /// From each loss of GPS to the published source change, s.
    pub switch_latencies_s: Vec<f64>,
}

/// The scenario's expectations, checked against `summary` (which holds none yet) and what
/// else the run measured.
pub fn expectations(s: &Scenario, summary: &Summary, checks: &Checks) -> Vec<Expectation> {
    let e = &s.expect;
    let mut out = Vec::new();
    match e.waypoints_reached {
        Some(WaypointsReached::All) => out.push(report::expect_eq(
            "waypoints_reached",
            summary.waypoints_reached,
            summary.waypoints_total,
        )),
        Some(WaypointsReached::Count(n)) => out.push(report::expect_at_least(
            "waypoints_reached",
            summary.waypoints_reached as f64,
            f64::from(n),
        )),
        None => {}
    }
    if let Some(done) = e.route_done {
        out.push(report::expect_eq("route_done", summary.route_done, done));
    }
    if let Some(bound) = e.min_clearance_m {
        out.push(report::expect_at_least(
            "min_clearance_m",
            summary.min_clearance_m.unwrap_or(f64::INFINITY),
            bound,
        ));
    }
    if let Some(bound) = e.max_collisions {
        out.push(report::expect_at_most(
            "collisions",
            summary.collisions as f64,
            f64::from(bound),
        ));
    }
    if let Some(bound) = e.gps_error_p95_m {
        out.push(report::expect_at_most(
            "gps_error_p95_m",
            summary.position_error_m.gps.p95,
            bound,
        ));
    }
    if let Some(bound) = e.max_switch_jump_m {
        let worst = summary
            .transitions
            .iter()
            .map(|t| t.jump_m)
            .filter(|j| j.is_finite())
            .fold(0.0, f64::max);
        out.push(report::expect_at_most("max_switch_jump_m", worst, bound));
    }
    if let Some(bound) = e.max_switch_latency_s {
        // A run that never lost GPS has shown nothing: it does not hold.
        let worst = checks.switch_latencies_s.iter().copied().reduce(f64::max);
        out.push(report::expect_at_most("max_switch_latency_s", worst, bound));
    }
    if let Some(bound) = e.max_step_m {
        out.push(report::expect_at_most(
            "max_step_m",
            summary.max_step_m,
            bound,
        ));
    }
    for name in &e.absent_sources {
        if let Some(source) = report::Source::named(name) {
            out.push(report::expect_eq(
                format!("absent_sources.{name}"),
                checks.source_samples[source as usize],
                0,
            ));
        }
    }
    for source in report::Source::ALL {
        if let Some(&[lo, hi]) = e.ellipse_95.get(source.name()) {
            let (n, inside) = checks.ellipse_95[source as usize];
            if n >= crate::scenario::ELLIPSE_MIN_SAMPLES {
                out.push(report::expect_within(
                    format!("ellipse_95.{}", source.name()),
                    inside as f64 / n as f64,
                    lo,
                    hi,
                ));
            }
        }
    }
    for z in &e.zone {
        let found = summary.zones.iter().find(|x| x.name == z.name);
        if let Some(bound) = z.p95_error_m {
            out.push(report::expect_at_most(
                format!("zone.{}.p95_error_m", z.name),
                found.and_then(|x| x.p95_error_m),
                bound,
            ));
        }
        if let Some(bound) = z.max_error_m {
            out.push(report::expect_at_most(
                format!("zone.{}.max_error_m", z.name),
                found.and_then(|x| x.max_error_m),
                bound,
            ));
        }
    }
    out
}

/// What the plot draws of the scenario.
pub fn plot_scene(s: &Scenario) -> PlotScene {
    let w = world(s);
    PlotScene {
        title: s.name.clone(),
        zones: zones(s),
        obstacles: (0..w.obstacles.len()).map(|i| w.outline(i)).collect(),
        structures: (0..w.surfaces.len())
            .map(|i| w.surface_outline(i))
            .collect(),
        waypoints: s
            .waypoints_enu()
            .into_iter()
            .map(|(name, p, radius)| (name, p, radius.unwrap_or(DEFAULT_RADIUS_M)))
            .collect(),
    }
}

/// The daemon's default arrival radius (`[guidance] default_radius_m`), m.
const DEFAULT_RADIUS_M: f64 = 2.0;

#[cfg(test)]
mod tests {
    use umbrad::sim_api::config::Config;

    use super::*;

    fn shipped(name: &str) -> Scenario {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../config/scenarios")
            .join(name);
        Scenario::from_file(&path).unwrap()
    }

    #[test]
    fn every_shipped_scenario_gives_a_world_sensors_and_a_daemon_config() {
        for name in [
            "plain.toml",
            "obstacles.toml",
            "faults.toml",
            "flyover.toml",
        ] {
            let s = shipped(name);
            let w = world(&s);
            assert_eq!(w.obstacles.len(), s.obstacle.len(), "{name}");
            assert_eq!(w.surfaces.len(), s.structure.len(), "{name}");
            s.gps.validate().unwrap();
            let params: Vec<SonarParams> = s.sonar.iter().map(sonar).collect();
            let ports: Vec<std::path::PathBuf> = (0..params.len())
                .map(|i| std::path::PathBuf::from(format!("/tmp/sonar-{i}")))
                .collect();
            let port_refs: Vec<&Path> = ports.iter().map(|p| p.as_path()).collect();
            let setup = crate::daemon::DaemonSetup {
                domain: "umbra-sim-setup".into(),
                root: "/tmp/iceoryx2".into(),
                gps: Some(("/tmp/gps".into(), s.gps.baud)),
                sonar_toml: daemon_sonar(&s, &params, &port_refs),
                cameras: daemon_cameras(&s),
                route: route(&s),
                fusion: daemon_fusion(&s),
                overrides: s.daemon.clone(),
            };
            let text = setup.config_toml().unwrap();
            let config = Config::parse(&text, Path::new("/tmp/x.toml"), Path::new("/tmp"))
                .unwrap_or_else(|e| panic!("{name}: {e}\n{text}"));
            let (r, _) = config.navigation().unwrap();
            assert_eq!(r.waypoint.len(), s.route.waypoint.len(), "{name}");
            assert_eq!(
                config.sonar.as_ref().map_or(0, |x| x.sensors.len()),
                s.sonar.len(),
                "{name}"
            );
            // Each camera a bus camera with its index as its id, its rig loaded by the daemon.
            assert_eq!(config.camera.len(), s.camera.len(), "{name}");
            for (i, (c, sc)) in config.camera.iter().zip(&s.camera).enumerate() {
                assert_eq!((c.id, c.name.as_str()), (i as u32, sc.name.as_str()));
                assert_eq!(c.source, CameraSource::Bus);
                assert_eq!((c.mount, c.fps, c.pulsed), (sc.mount, sc.fps, false));
                assert_eq!(c.rig(), sc.loaded_rig.as_ref());
            }
        }
    }

    #[test]
    fn the_shadow_deepens_from_the_edge_inwards() {
        let s = shipped("flyover.toml");
        let z = &s.zone[0];
        // A point well inside the zone is at full depth; outside there is none.
        let inside = s
            .zone
            .iter()
            .flat_map(|z| z.polygon.iter())
            .fold([0.0, 0.0], |a, p| [a[0] + p[0], a[1] + p[1]]);
        let n = s.zone.iter().map(|z| z.polygon.len()).sum::<usize>() as f64;
        let centre = [inside[0] / n, inside[1] / n];
        let deep = shadow_at(&s, centre).unwrap();
        assert_eq!(deep.depth, 1.0);
        assert_eq!((deep.sats, deep.hdop), (z.sats, z.hdop));
        assert!(shadow_at(&s, [1e4, 1e4]).is_none());
        // Half the edge inside the first edge: half depth.
        let a = z.polygon[0];
        let b = z.polygon[1];
        let mid = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
        let inward = [centre[0] - mid[0], centre[1] - mid[1]];
        let len = inward[0].hypot(inward[1]);
        let p = [
            mid[0] + inward[0] / len * z.edge_m / 2.0,
            mid[1] + inward[1] / len * z.edge_m / 2.0,
        ];
        let half = shadow_at(&s, p).unwrap();
        assert!((half.depth - 0.5).abs() < 0.05, "{}", half.depth);
    }
}
