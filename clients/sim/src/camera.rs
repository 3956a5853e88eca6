//! The robot's laser-pointer cameras: where each beam of a camera's rig meets the world at the
//! robot's true pose, and the frame the camera takes of it, rendered by the daemon's own
//! renderer ([`umbrad::sim_api::laser::Renderer`]) so that the daemon's detector and solver see
//! what they would see on the robot.
//!
//! A frame shows one plane, as the renderer draws one: the surface most of the beams hit.
//! Each beam is a ray from its calibrated origin along its direction, turned into the world
//! through the camera's mount on the body and the body's pose; it stops at the nearest of the
//! ground, an obstacle or a structure ([`World::ray_with_ground`]) within the rig's far limit
//! (`[detect] far_mm`). Its spot is drawn when it lands on the chosen surface and the lens sees
//! the spot (nothing stands between them); a beam that hits nothing in range, lands on another
//! surface, or whose spot is hidden from the lens draws none. The chosen surface's plane is
//! handed to the renderer in the camera frame (its distance along the optical axis and its
//! attitude, [`PlanePose`]), so each spot lands where its beam hits.
//!
//! Frames:
//!
//! - camera: the daemon's, x right, y down, z forward, mm;
//! - its mount on the body: the daemon's convention ([`BodyPose`]: with no rotation it looks
//!   forward, yaw left positive, pitch looking down positive), the body frame x forward, y left,
//!   z up from the ground at the robot's reference point, m;
//! - the body on the world: [`crate::world`]'s ENU and heading.
//!
//! The renderer's background texture slides across the frame as the camera moves over the
//! surface (translation only: it does not turn or scale with the camera), so that the bias the
//! texture under a spot gives it varies as it would over a real surface.
//!
//! Deterministic: a camera's background is drawn once from its seed, each frame's sensor noise
//! from the seed and the frame's number. Pure: no I/O, no clock.

use umbrad::sim_api::body::{BodyPose, Mount};
use umbrad::sim_api::laser::{Image, PixelFormat, Rig};
use umbrad::sim_api::laser::{PlanePose, Renderer, SceneSettings, TrueSpot};

use crate::world::{body_to_world, Hit, HitWhat, Pose, World};

/// Hits on one surface lie on one plane: normals within this angle, degrees...
const SAME_PLANE_DEG: f64 = 1.0;
/// ... and offsets within this distance, m.
const SAME_PLANE_M: f64 = 0.01;
/// Something this much nearer the lens than a spot hides it, m.
const OCCLUSION_MARGIN_M: f64 = 0.01;
/// A plane seen this nearly edge-on (the cosine between its normal and the optical axis)
/// cannot be drawn: the optical axis does not meet it ahead.
const MIN_AXIS_COSINE: f64 = 0.02;

/// What goes wrong with a camera ([`CameraSim::set_fault`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraFault {
    /// Its frames are black: it sees nothing.
    Dark,
    /// Its frames show no laser spot.
    LasersOff,
}

/// Where a camera is in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Its projection centre, `[e, n, u]`, m.
    pub origin: [f64; 3],
    /// World-from-camera rotation: column `i` is camera axis `i` (x right, y down, z forward)
    /// in ENU, `axes[row][column]`.
    pub axes: [[f64; 3]; 3],
}

impl CameraPose {
    /// A camera-frame point, mm, in the world, m.
    pub fn to_world(&self, p_mm: [f64; 3]) -> [f64; 3] {
        let d = self.direction_to_world(p_mm);
        [
            self.origin[0] + d[0] / 1000.0,
            self.origin[1] + d[1] / 1000.0,
            self.origin[2] + d[2] / 1000.0,
        ]
    }

    /// A camera-frame direction in the world.
    pub fn direction_to_world(&self, d: [f64; 3]) -> [f64; 3] {
        let a = &self.axes;
        [0, 1, 2].map(|r| a[r][0] * d[0] + a[r][1] * d[1] + a[r][2] * d[2])
    }

    /// A world point, m, in the camera frame, mm.
    pub fn to_camera(&self, p: [f64; 3]) -> [f64; 3] {
        let r = sub(p, self.origin);
        [0, 1, 2].map(|c| 1000.0 * self.direction_to_camera_axis(r, c))
    }

    /// A world direction in the camera frame.
    pub fn direction_to_camera(&self, d: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|c| self.direction_to_camera_axis(d, c))
    }

    fn direction_to_camera_axis(&self, d: [f64; 3], c: usize) -> f64 {
        let a = &self.axes;
        a[0][c] * d[0] + a[1][c] * d[1] + a[2][c] * d[2]
    }
}

/// What one beam meets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamView {
    /// The beam's id in the rig.
    pub laser: u32,
    /// Where it stops within the rig's range; `None`: nothing in range.
    pub hit: Option<Hit>,
    /// The lens sees the spot: nothing stands between them.
    pub in_sight: bool,
    /// Its spot is drawn: in sight, and on the frame's surface.
    pub drawn: bool,
}

/// What a camera sees at a pose: every beam, and the surface the frame shows.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    /// Every beam of the rig, in its order.
    pub beams: Vec<BeamView>,
    /// The surface whose plane the frame shows; `None`: no beam's spot is drawn.
    pub surface: Option<HitWhat>,
    /// That surface's plane in the camera frame.
    pub plane: Option<PlanePose>,
}

impl View {
    /// The beams whose spots are drawn.
    pub fn drawn(&self) -> Vec<u32> {
        self.beams
            .iter()
            .filter(|b| b.drawn)
            .map(|b| b.laser)
            .collect()
    }
}

/// One frame a camera took.
#[derive(Debug, Clone, PartialEq)]
pub struct Shot {
    /// The Gray8 frame, the rig's size.
    pub image: Image,
    /// Taken with the lasers off by their pulsing (the frame's `LASER_OFF` flag).
    pub laser_off: bool,
    /// The spots drawn, as the renderer placed them.
    pub spots: Vec<TrueSpot>,
    /// What the camera saw.
    pub view: View,
}

/// A simulated camera with its laser rig.
#[derive(Debug, Clone)]
pub struct CameraSim {
    renderer: Renderer,
    /// Body-from-camera rotation, `[row][column]`, from the daemon's own transform.
    to_body: [[f64; 3]; 3],
    /// The projection centre in the body frame, m.
    origin_m: [f64; 3],
    pulsed: bool,
    seed: u64,
    frames: u64,
    fault: Option<CameraFault>,
}

impl CameraSim {
    /// A camera with `rig` at `mount` on the body, its lasers pulsed on every other frame when
    /// `pulsed`, its frames drawn from `seed`. Its background is drawn here, once.
    pub fn new(rig: &Rig, mount: &Mount, pulsed: bool, seed: u64) -> Self {
        let body = BodyPose::from_mount(mount);
        // BodyPose turns a plane's normal into the body frame: the camera's unit axes turned
        // that way are the columns of its rotation.
        let columns = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]].map(|axis| {
            let (n, _) = body.plane(axis, 0.0);
            n
        });
        let to_body = [0, 1, 2].map(|r| [0, 1, 2].map(|c| columns[c][r]));
        Self {
            renderer: Renderer::new(rig, &SceneSettings::default(), seed),
            to_body,
            origin_m: [mount.x_m, mount.y_m, mount.z_m],
            pulsed,
            seed,
            frames: 0,
            fault: None,
        }
    }

    /// Its rig.
    pub fn rig(&self) -> &Rig {
        self.renderer.rig()
    }

    /// Sets or clears its fault.
    pub fn set_fault(&mut self, fault: Option<CameraFault>) {
        self.fault = fault;
    }

    /// Where it is when the robot is at `robot`.
    pub fn pose(&self, robot: &Pose) -> CameraPose {
        let [x, y, z] = self.origin_m;
        let [e, n] = body_to_world(robot, x, y);
        let (s, c) = robot.heading_deg.to_radians().sin_cos();
        // Body axes in ENU: x at the heading's bearing, y to its left, z up.
        let body = [[s, -c, 0.0], [c, s, 0.0], [0.0, 0.0, 1.0]];
        let b = &self.to_body;
        let axes = [0, 1, 2]
            .map(|r| [0, 1, 2].map(|col| (0..3).map(|k| body[r][k] * b[k][col]).sum::<f64>()));
        CameraPose {
            origin: [e, n, z],
            axes,
        }
    }

    /// What it sees with the robot at `robot` in `world`.
    pub fn view(&self, world: &World, robot: &Pose) -> View {
        let rig = self.rig();
        let camera = self.pose(robot);
        let range_m = rig.detect.far_mm / 1000.0;
        let mut beams: Vec<BeamView> = rig
            .beams
            .iter()
            .map(|b| {
                let from = camera.to_world(b.origin_mm);
                let dir = camera.direction_to_world(b.direction);
                let hit = world.ray_with_ground(from, dir, range_m);
                let in_sight = hit.is_some_and(|h| sees(world, camera.origin, h.point));
                BeamView {
                    laser: b.id,
                    hit,
                    in_sight,
                    drawn: false,
                }
            })
            .collect();

        // The surfaces the spots in sight land on, each a plane: the one with the most spots
        // (the nearest among equals) is the frame's.
        let mut groups: Vec<Group> = Vec::new();
        for (i, beam) in beams.iter().enumerate() {
            let Some(hit) = beam.hit.filter(|_| beam.in_sight) else {
                continue;
            };
            let offset = dot(hit.normal, hit.point);
            let cos = SAME_PLANE_DEG.to_radians().cos();
            match groups.iter_mut().find(|g| {
                g.what == hit.what
                    && dot(g.normal, hit.normal) > cos
                    && (g.offset - offset).abs() < SAME_PLANE_M
            }) {
                Some(g) => {
                    g.beams.push(i);
                    g.total_m += hit.distance_m;
                }
                None => groups.push(Group {
                    what: hit.what,
                    normal: hit.normal,
                    offset,
                    point: hit.point,
                    beams: vec![i],
                    total_m: hit.distance_m,
                }),
            }
        }
        let best = groups.into_iter().max_by(|a, b| {
            a.beams.len().cmp(&b.beams.len()).then(
                (b.total_m / b.beams.len() as f64).total_cmp(&(a.total_m / a.beams.len() as f64)),
            )
        });
        let Some(group) = best else {
            return View {
                beams,
                surface: None,
                plane: None,
            };
        };
        let Some(plane) = plane_pose(&camera, group.normal, group.point) else {
            return View {
                beams,
                surface: None,
                plane: None,
            };
        };
        for &i in &group.beams {
            beams[i].drawn = true;
        }
        View {
            beams,
            surface: Some(group.what),
            plane: Some(plane),
        }
    }

    /// Takes its next frame with the robot at `robot` in `world`.
    pub fn shot(&mut self, world: &World, robot: &Pose) -> Shot {
        self.shot_reusing(world, robot, Vec::new())
    }

    /// [`CameraSim::shot`], its pixels written into `spare` (the memory of an earlier frame,
    /// say), so that a run of frames allocates none.
    pub fn shot_reusing(&mut self, world: &World, robot: &Pose, spare: Vec<u8>) -> Shot {
        let index = self.frames;
        self.frames += 1;
        // Pulsed lasers: off first, then on, so that each laser-on frame follows its partner.
        let laser_off = self.pulsed && index & 1 == 0;
        let view = self.view(world, robot);
        let shift = self.texture_shift(robot, view.plane.as_ref());
        let frame_seed = self.seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let rig = self.rig();
        let (w, h) = (rig.camera.width, rig.camera.height);
        let mut data = spare;
        data.resize(w as usize * h as usize, 0);
        let spots = match self.fault {
            Some(CameraFault::Dark) => {
                data.fill(0);
                Vec::new()
            }
            Some(CameraFault::LasersOff) => {
                self.renderer
                    .render_into(None, &[], shift, frame_seed, &mut data)
            }
            None if laser_off => self
                .renderer
                .render_into(None, &[], shift, frame_seed, &mut data),
            None => self.renderer.render_into(
                view.plane.as_ref(),
                &view.drawn(),
                shift,
                frame_seed,
                &mut data,
            ),
        };
        Shot {
            image: Image {
                width: w,
                height: h,
                format: PixelFormat::Gray8,
                data,
            },
            laser_off,
            spots,
            view,
        }
    }
}

impl CameraSim {
    /// How far the surface in view has slid past the camera, in pixels: where the optical axis
    /// meets it (with none, a point at the rig's far limit along the axis), in the camera's x
    /// and y directions, scaled to pixels at that distance. The renderer's texture is shown
    /// shifted by it, so that it moves across the frame as the camera moves over the surface.
    fn texture_shift(&self, robot: &Pose, plane: Option<&PlanePose>) -> [i64; 2] {
        let rig = self.rig();
        let camera = self.pose(robot);
        let distance_m = plane.map_or(rig.detect.far_mm, |p| p.distance_mm) / 1000.0;
        let axis = camera.direction_to_world([0.0, 0.0, 1.0]);
        let p = [0, 1, 2].map(|i| camera.origin[i] + axis[i] * distance_m);
        let along = |d: [f64; 3], f: f64| {
            (dot(p, camera.direction_to_world(d)) * f / distance_m).round() as i64
        };
        [
            along([1.0, 0.0, 0.0], rig.camera.fx),
            along([0.0, 1.0, 0.0], rig.camera.fy),
        ]
    }
}

/// Spots in sight on one plane.
struct Group {
    what: HitWhat,
    /// The surface's unit normal, facing the camera.
    normal: [f64; 3],
    /// `normal · p` of its points, m.
    offset: f64,
    /// One of its points.
    point: [f64; 3],
    /// Indices of its beams.
    beams: Vec<usize>,
    /// Their distances summed, m.
    total_m: f64,
}

/// Whether the lens at `eye` sees the point `p`: nothing lies between them.
fn sees(world: &World, eye: [f64; 3], p: [f64; 3]) -> bool {
    let d = sub(p, eye);
    let len = dot(d, d).sqrt();
    if len <= OCCLUSION_MARGIN_M {
        return true;
    }
    world
        .ray_with_ground(eye, d, len - OCCLUSION_MARGIN_M)
        .is_none()
}

/// The plane through `point` with the (world) `normal` facing the camera, as the renderer
/// takes it: `None` when the optical axis does not meet it ahead.
fn plane_pose(camera: &CameraPose, normal: [f64; 3], point: [f64; 3]) -> Option<PlanePose> {
    // The renderer's normal points away from the camera.
    let n = camera.direction_to_camera(normal).map(|c| -c);
    let p = camera.to_camera(point);
    let perpendicular_mm = dot(n, p);
    if n[2] < MIN_AXIS_COSINE || perpendicular_mm <= 0.0 {
        return None;
    }
    Some(PlanePose {
        distance_mm: perpendicular_mm / n[2],
        theta_x_deg: (-n[1]).atan2(n[2]).to_degrees(),
        theta_y_deg: n[0].clamp(-1.0, 1.0).asin().to_degrees(),
    })
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::Surface;
    use umbrad::sim_api::laser::{Detector, RefusalReason};

    fn rig() -> Rig {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../config/rigs/example-5beam.toml");
        Rig::load(&path).unwrap()
    }

    /// A horizontal deck `height_m` up over `e0..e1`, `n0..n1`.
    fn deck(name: &str, height_m: f64, e: [f64; 2], n: [f64; 2]) -> Surface {
        Surface {
            name: name.into(),
            points: vec![
                [e[0], n[0], height_m],
                [e[1], n[0], height_m],
                [e[1], n[1], height_m],
                [e[0], n[1], height_m],
            ],
        }
    }

    fn world(surfaces: Vec<Surface>) -> World {
        World {
            obstacles: Vec::new(),
            surfaces,
        }
    }

    /// Looking straight up from 0.4 m above the reference point.
    const UP: Mount = Mount {
        x_m: 0.1,
        y_m: 0.0,
        z_m: 0.4,
        roll_deg: 0.0,
        pitch_deg: -90.0,
        yaw_deg: 0.0,
    };

    const AT_ORIGIN: Pose = Pose {
        e: 0.0,
        n: 0.0,
        heading_deg: 0.0,
    };

    fn ids(spots: &[umbrad::sim_api::laser::Spot]) -> Vec<u32> {
        spots.iter().map(|s| s.laser).collect()
    }

    #[test]
    fn the_daemons_solver_measures_the_height_of_a_deck_above_the_camera() {
        let w = world(vec![deck("deck", 5.5, [-10.0, 10.0], [-10.0, 10.0])]);
        let mut camera = CameraSim::new(&rig(), &UP, false, 1);
        let shot = camera.shot(&w, &AT_ORIGIN);
        assert!(!shot.laser_off);
        assert_eq!(shot.view.surface, Some(HitWhat::Surface(0)));
        assert_eq!(shot.view.drawn(), [0, 1, 2, 3, 4]);
        let plane = shot.view.plane.unwrap();
        assert!((plane.distance_mm - 5100.0).abs() < 1e-6, "{plane:?}");
        assert!(plane.theta_x_deg.abs() < 1e-9 && plane.theta_y_deg.abs() < 1e-9);
        assert_eq!(shot.spots.len(), 5);

        let mut detector = Detector::new(camera.rig());
        let sol = detector.solve(&shot.image.as_frame()).unwrap();
        assert_eq!(ids(&sol.spots), [0, 1, 2, 3, 4]);
        // The method's accuracy at 5 m: an RMS of about 5 mm, at most about 12 mm.
        let error = sol.distance_mm - 5100.0;
        assert!(
            error.abs() < 25.0 && error.abs() < 6.0 * sol.sigma_distance_mm + 0.5,
            "{error:.1} mm off (σ {:.1})",
            sol.sigma_distance_mm
        );
        // Through the daemon's mount: the deck is 5.5 m above the body origin, facing down.
        let (n, d) = BodyPose::from_mount(&UP).plane(sol.normal, sol.perpendicular_mm);
        assert!((d - 5500.0).abs() < 25.0, "{d}");
        // Attitude at 5 m is the method's weak side: up to about 7° off.
        assert!(n[2] > 0.99, "{n:?}");
    }

    #[test]
    fn every_spot_lands_where_its_beam_hits() {
        // A tilted camera on a turned robot under a sloping ceiling.
        let slope = Surface {
            name: "ramp".into(),
            points: vec![
                [-20.0, -20.0, 3.0],
                [20.0, -20.0, 3.0],
                [20.0, 20.0, 7.0],
                [-20.0, 20.0, 7.0],
            ],
        };
        let w = world(vec![slope]);
        let mount = Mount {
            x_m: 0.2,
            y_m: -0.1,
            z_m: 0.5,
            roll_deg: 5.0,
            pitch_deg: -55.0,
            yaw_deg: 20.0,
        };
        let robot = Pose {
            e: 1.0,
            n: 2.0,
            heading_deg: 37.0,
        };
        let camera = CameraSim::new(&rig(), &mount, false, 2);
        let pose = camera.pose(&robot);
        // The optical axis in the world: pitched up 55° from the heading turned 20° left.
        let axis = pose.direction_to_world([0.0, 0.0, 1.0]);
        assert!(
            (axis[2] - 55f64.to_radians().sin()).abs() < 1e-12,
            "{axis:?}"
        );
        let bearing = axis[0].atan2(axis[1]).to_degrees();
        assert!((bearing - 17.0).abs() < 1e-9, "{bearing}");
        // The mount's position: 0.2 m ahead and 0.1 m right of the reference point.
        let at = body_to_world(&robot, 0.2, -0.1);
        assert_eq!(pose.origin, [at[0], at[1], 0.5]);

        let view = camera.view(&w, &robot);
        assert_eq!(view.drawn().len(), 5);
        let scene = camera
            .renderer
            .render(view.plane.as_ref(), &view.drawn(), [0, 0], 1);
        assert_eq!(scene.spots.len(), 5);
        for (spot, beam) in scene.spots.iter().zip(&view.beams) {
            assert_eq!(spot.laser, beam.laser);
            let hit = beam.hit.unwrap().point;
            let drawn = pose.to_world(spot.point_mm);
            let off = sub(drawn, hit);
            assert!(dot(off, off).sqrt() < 1e-9, "{drawn:?} vs {hit:?}");
        }
    }

    #[test]
    fn a_beam_that_misses_the_surface_draws_no_spot() {
        let rig = rig();
        let camera = CameraSim::new(&rig, &UP, false, 3);
        let pose = camera.pose(&AT_ORIGIN);
        // Where each beam crosses 5.5 m up: the deck's edge runs between them, north of the
        // southernmost one or two.
        let mut norths: Vec<(f64, u32)> = rig
            .beams
            .iter()
            .map(|b| {
                let o = pose.to_world(b.origin_mm);
                let d = pose.direction_to_world(b.direction);
                (o[1] + d[1] * (5.5 - o[2]) / d[2], b.id)
            })
            .collect();
        norths.sort_by(|a, b| a.0.total_cmp(&b.0));
        // The widest gap that leaves at least three beams on the deck, so that no beam
        // crosses the edge on its way up.
        let k = (1..=2)
            .max_by(|&a, &b| {
                (norths[a].0 - norths[a - 1].0).total_cmp(&(norths[b].0 - norths[b - 1].0))
            })
            .unwrap();
        assert!(norths[k].0 - norths[k - 1].0 > 0.05, "{norths:?}");
        let edge = (norths[k - 1].0 + norths[k].0) / 2.0;
        let missing: Vec<u32> = norths[..k].iter().map(|&(_, id)| id).collect();
        let mut on_deck: Vec<u32> = norths[k..].iter().map(|&(_, id)| id).collect();
        on_deck.sort();

        // Nothing beyond the edge: those beams hit nothing in range.
        let open = world(vec![deck("deck", 5.5, [-10.0, 10.0], [edge, 10.0])]);
        // A higher deck beyond it: those beams land on another surface.
        let higher = world(vec![
            deck("deck", 5.5, [-10.0, 10.0], [edge, 10.0]),
            deck("upper", 7.0, [-10.0, 10.0], [-10.0, edge]),
        ]);
        for (w, what) in [(&open, "nothing"), (&higher, "the upper deck")] {
            let mut camera = CameraSim::new(&rig, &UP, false, 3);
            let shot = camera.shot(w, &AT_ORIGIN);
            assert_eq!(shot.view.drawn(), on_deck, "{what}");
            for b in &shot.view.beams {
                assert_eq!(
                    b.hit.is_some(),
                    what != "nothing" || on_deck.contains(&b.laser),
                    "{what}: {b:?}"
                );
            }
            let drawn: Vec<u32> = shot.spots.iter().map(|s| s.laser).collect();
            assert_eq!(drawn, on_deck, "{what}");
            // The detector finds the spots drawn and none where the others would be.
            let sol = Detector::new(&rig)
                .solve(&shot.image.as_frame())
                .unwrap_or_else(|r| panic!("{what}: {r}"));
            assert_eq!(ids(&sol.spots), on_deck, "{what}");
            assert!((sol.distance_mm - 5100.0).abs() < 40.0, "{what}: {sol:?}");
            assert!(missing.iter().all(|m| !drawn.contains(m)));
        }

        // A deck beyond the rig's far limit (8 m): no spot at all.
        let far = world(vec![deck("deck", 9.0, [-10.0, 10.0], [-10.0, 10.0])]);
        let mut camera = CameraSim::new(&rig, &UP, false, 3);
        let shot = camera.shot(&far, &AT_ORIGIN);
        assert!(shot.view.beams.iter().all(|b| b.hit.is_none()));
        assert_eq!((shot.view.surface, shot.spots.len()), (None, 0));
        let refusal = Detector::new(&rig)
            .solve(&shot.image.as_frame())
            .unwrap_err();
        assert_eq!(refusal.reason, RefusalReason::TooFewSpots);
    }

    #[test]
    fn a_spot_hidden_from_the_lens_is_not_drawn() {
        let rig = rig();
        // A thin bar just under the deck, across the line from the lens to one spot but clear
        // of its beam: the beam is 150 mm from the lens, the bar between them.
        let camera = CameraSim::new(&rig, &UP, false, 4);
        let pose = camera.pose(&AT_ORIGIN);
        let w = world(vec![deck("deck", 5.5, [-10.0, 10.0], [-10.0, 10.0])]);
        let view = camera.view(&w, &AT_ORIGIN);
        let target = view.beams[0];
        let spot = target.hit.unwrap().point;
        let beam_origin = pose.to_world(rig.beams[0].origin_mm);
        // 1 m below the spot, on the line of sight: the beam passes about 27 mm from it.
        let t = 4.1 / 5.1;
        let on_sight = [
            pose.origin[0] + t * (spot[0] - pose.origin[0]),
            pose.origin[1] + t * (spot[1] - pose.origin[1]),
            pose.origin[2] + t * (spot[2] - pose.origin[2]),
        ];
        let along_beam = [
            beam_origin[0] + t * (spot[0] - beam_origin[0]),
            beam_origin[1] + t * (spot[1] - beam_origin[1]),
        ];
        let gap = (on_sight[0] - along_beam[0]).hypot(on_sight[1] - along_beam[1]);
        assert!(gap > 0.02, "{gap}");
        let r = gap / 3.0;
        let bar = Surface {
            name: "bar".into(),
            points: vec![
                [on_sight[0] - r, on_sight[1] - r, on_sight[2]],
                [on_sight[0] + r, on_sight[1] - r, on_sight[2]],
                [on_sight[0] + r, on_sight[1] + r, on_sight[2]],
                [on_sight[0] - r, on_sight[1] + r, on_sight[2]],
            ],
        };
        let w = world(vec![deck("deck", 5.5, [-10.0, 10.0], [-10.0, 10.0]), bar]);
        let view = camera.view(&w, &AT_ORIGIN);
        let first = view.beams[0];
        assert_eq!(first.hit.map(|h| h.what), Some(HitWhat::Surface(0)));
        assert!(!first.in_sight && !first.drawn, "{first:?}");
        assert_eq!(view.drawn(), [1, 2, 3, 4]);
    }

    #[test]
    fn a_dark_camera_gives_a_black_frame() {
        let w = world(vec![deck("deck", 5.5, [-10.0, 10.0], [-10.0, 10.0])]);
        let mut camera = CameraSim::new(&rig(), &UP, false, 5);
        camera.set_fault(Some(CameraFault::Dark));
        let shot = camera.shot(&w, &AT_ORIGIN);
        assert_eq!((shot.image.width, shot.image.height), (1280, 720));
        assert_eq!(shot.image.data.len(), 1280 * 720);
        assert!(shot.image.data.iter().all(|&p| p == 0));
        assert!(shot.spots.is_empty());
        let refusal = Detector::new(camera.rig())
            .solve(&shot.image.as_frame())
            .unwrap_err();
        assert_eq!(refusal.reason, RefusalReason::TooFewSpots);
        // Over: the spots are back.
        camera.set_fault(None);
        assert_eq!(camera.shot(&w, &AT_ORIGIN).spots.len(), 5);
    }

    #[test]
    fn lasers_off_give_frames_without_spots() {
        let w = world(vec![deck("deck", 5.5, [-10.0, 10.0], [-10.0, 10.0])]);
        let mut camera = CameraSim::new(&rig(), &UP, false, 6);
        let lit = camera.shot(&w, &AT_ORIGIN);
        camera.set_fault(Some(CameraFault::LasersOff));
        let shot = camera.shot(&w, &AT_ORIGIN);
        assert!(
            !shot.laser_off,
            "a fault, not a pulse: the frame is not flagged"
        );
        assert!(shot.spots.is_empty());
        // Where the spots were, the background alone.
        let at = |image: &Image, u: f64, v: f64| {
            image.data[v.round() as usize * image.width as usize + u.round() as usize]
        };
        for spot in &lit.spots {
            let (on, off) = (
                at(&lit.image, spot.u, spot.v),
                at(&shot.image, spot.u, spot.v),
            );
            assert!(on > off + 20, "beam {}: {on} lit, {off} off", spot.laser);
        }
        let refusal = Detector::new(camera.rig())
            .solve(&shot.image.as_frame())
            .unwrap_err();
        assert_eq!(refusal.reason, RefusalReason::TooFewSpots);
    }

    #[test]
    fn pulsed_lasers_alternate_and_each_pair_solves() {
        let w = world(vec![deck("deck", 5.5, [-10.0, 10.0], [-10.0, 10.0])]);
        let mut camera = CameraSim::new(&rig(), &UP, true, 7);
        let shots: Vec<Shot> = (0..4).map(|_| camera.shot(&w, &AT_ORIGIN)).collect();
        let flags: Vec<bool> = shots.iter().map(|s| s.laser_off).collect();
        assert_eq!(flags, [true, false, true, false]);
        assert!(shots[0].spots.is_empty() && shots[2].spots.is_empty());
        assert_eq!(shots[1].spots.len(), 5);
        let sol = Detector::new(camera.rig())
            .solve_with_laser_off(&shots[1].image.as_frame(), &shots[0].image.as_frame())
            .unwrap();
        assert!((sol.distance_mm - 5100.0).abs() < 25.0, "{sol:?}");
    }

    #[test]
    fn the_texture_slides_as_the_camera_moves_over_the_deck() {
        let w = world(vec![deck("deck", 5.5, [-10.0, 10.0], [-10.0, 10.0])]);
        let camera = CameraSim::new(&rig(), &UP, false, 10);
        let at = |e: f64, n: f64| {
            let robot = Pose {
                e,
                n,
                heading_deg: 0.0,
            };
            let view = camera.view(&w, &robot);
            camera.texture_shift(&robot, view.plane.as_ref())
        };
        let base = at(0.0, 0.0);
        // Looking up with the robot facing north, the image's right is east and its down is
        // north: 0.5 m at 5.1 m is 137 px at f = 1400 px.
        let moved = |to: [i64; 2]| [to[0] - base[0], to[1] - base[1]];
        let near = |got: [i64; 2], want: [i64; 2]| (0..2).all(|i| (got[i] - want[i]).abs() <= 1);
        let (east, north) = (moved(at(0.5, 0.0)), moved(at(0.0, 0.5)));
        assert!(near(east, [137, 0]), "{east:?}");
        assert!(near(north, [0, 137]), "{north:?}");
        assert_eq!(at(0.0, 0.0), base);
    }

    #[test]
    fn a_seed_gives_the_same_frames() {
        let w = world(vec![deck("deck", 5.5, [-10.0, 10.0], [-10.0, 10.0])]);
        let mut a = CameraSim::new(&rig(), &UP, false, 8);
        let mut b = CameraSim::new(&rig(), &UP, false, 8);
        let mut c = CameraSim::new(&rig(), &UP, false, 9);
        let (a1, a2) = (a.shot(&w, &AT_ORIGIN), a.shot(&w, &AT_ORIGIN));
        assert_eq!(a1, b.shot(&w, &AT_ORIGIN));
        assert_eq!(a2, b.shot(&w, &AT_ORIGIN));
        // Each frame has noise of its own, another seed another background.
        assert_ne!(a1.image, a2.image);
        assert_ne!(a1.image, c.shot(&w, &AT_ORIGIN).image);
    }
}
