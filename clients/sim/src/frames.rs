//! The cameras' thread: it renders each camera's frames ([`CameraSim::shot`]) and publishes
//! them on the daemon's `frames` topic, so that the world's steps never wait for a render. The
//! run hands it one job per frame, in order, with the robot's true pose, the daemon-clock time
//! the frame is taken at and the camera's fault then; what a frame shows depends on those alone
//! (and the seed), not on when the thread gets to it.
//!
//! iceoryx2 ports are not `Send`: the thread opens its own node and publisher on the run's bus.

use std::sync::mpsc::{self, Receiver, SyncSender};
use std::thread::JoinHandle;
use std::time::Instant;

use anyhow::{anyhow, Context, Result};
use umbra_msg::{frame_flags, frame_format, BusConfig, FrameInfo, FramePublisher};

use crate::camera::{CameraFault, CameraSim};
use crate::world::{Pose, World};

/// Jobs queued before the run waits for the thread (one or two frames of each camera).
const QUEUE: usize = 8;

/// One frame to take.
#[derive(Debug, Clone, Copy)]
struct Job {
    /// Index of the camera (its daemon id).
    camera: usize,
    /// The robot's true pose.
    pose: Pose,
    /// The daemon's clock at the frame's simulated time, ns.
    mono_ns: u64,
    /// The camera's fault then.
    fault: Option<CameraFault>,
}

/// What the thread did.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct FrameReport {
    /// Wall time each frame took to render and publish, s, in order.
    pub times_s: Vec<f64>,
    /// Frames the bus refused.
    pub errors: u64,
    /// Why it refused the first.
    pub first_error: Option<String>,
}

impl FrameReport {
    /// `N camera frames ..., each in X ms median, Y ms p95, Z ms max`; `None` without frames.
    pub fn summary(&self) -> Option<String> {
        let mut t = self.times_s.clone();
        if t.is_empty() {
            return None;
        }
        t.sort_by(f64::total_cmp);
        let rank = |p: f64| t[((p * t.len() as f64).ceil() as usize).clamp(1, t.len()) - 1];
        let mut line = format!(
            "{} camera frames rendered and published, each in {:.2} ms median, {:.2} ms p95, \
             {:.2} ms max",
            t.len(),
            rank(0.5) * 1e3,
            rank(0.95) * 1e3,
            t[t.len() - 1] * 1e3
        );
        if let Some(e) = &self.first_error {
            line.push_str(&format!("; {} not published ({e})", self.errors));
        }
        Some(line)
    }
}

/// The cameras' thread.
pub struct FrameThread {
    jobs: Option<SyncSender<Job>>,
    handle: Option<JoinHandle<FrameReport>>,
}

impl FrameThread {
    /// Starts the thread for `cameras` (in daemon id order) in `world`, publishing on `bus`;
    /// returns once its publisher is open.
    pub fn start(bus: &BusConfig, world: World, cameras: Vec<CameraSim>) -> Result<Self> {
        let (jobs, queue) = mpsc::sync_channel::<Job>(QUEUE);
        let (ready_tx, ready) = mpsc::channel::<Result<(), String>>();
        let bus = bus.clone();
        let handle = std::thread::Builder::new()
            .name("umbra-sim-frames".into())
            .spawn(move || work(&bus, &world, cameras, &queue, &ready_tx))
            .context("starting the cameras' thread")?;
        match ready.recv() {
            Ok(Ok(())) => Ok(Self {
                jobs: Some(jobs),
                handle: Some(handle),
            }),
            Ok(Err(e)) => Err(anyhow!("{e}")),
            Err(_) => Err(anyhow!("the cameras' thread ended before it started")),
        }
    }

    /// Queues camera `camera`'s next frame: the robot at `pose`, taken at `mono_ns` on the
    /// daemon's clock, with `fault`. Waits only when the thread is [`QUEUE`] frames behind.
    pub fn take(&self, camera: usize, pose: Pose, mono_ns: u64, fault: Option<CameraFault>) {
        if let Some(jobs) = &self.jobs {
            // A thread that has ended has reported why; nothing to add here.
            let _ = jobs.send(Job {
                camera,
                pose,
                mono_ns,
                fault,
            });
        }
    }

    /// Lets the queued frames go out and ends the thread: what it did.
    pub fn finish(mut self) -> FrameReport {
        self.stop()
    }

    fn stop(&mut self) -> FrameReport {
        self.jobs = None;
        self.handle
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default()
    }
}

impl Drop for FrameThread {
    fn drop(&mut self) {
        self.stop();
    }
}

fn work(
    bus: &BusConfig,
    world: &World,
    mut cameras: Vec<CameraSim>,
    queue: &Receiver<Job>,
    ready: &mpsc::Sender<Result<(), String>>,
) -> FrameReport {
    let opened = umbra_msg::create_node(bus, "umbra-sim-frames", false)
        .map_err(|e| format!("the cameras' bus node: {e}"))
        .and_then(|node| {
            let publisher =
                FramePublisher::new(&node, bus).map_err(|e| format!("opening frames: {e}"))?;
            Ok((node, publisher))
        });
    let (_node, mut publisher) = match opened {
        Ok(ports) => {
            let _ = ready.send(Ok(()));
            ports
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            return FrameReport::default();
        }
    };
    let mut report = FrameReport::default();
    // The memory of the last frame gone out, for the next one.
    let mut spare = Vec::new();
    while let Ok(job) = queue.recv() {
        let Some(camera) = cameras.get_mut(job.camera) else {
            continue;
        };
        let started = Instant::now();
        camera.set_fault(job.fault);
        let shot = camera.shot_reusing(world, &job.pose, std::mem::take(&mut spare));
        let info = FrameInfo {
            camera_id: job.camera as u32,
            mono_ns: job.mono_ns,
            width: shot.image.width,
            height: shot.image.height,
            stride: shot.image.width,
            format: frame_format::GRAY8,
            flags: if shot.laser_off {
                frame_flags::LASER_OFF
            } else {
                0
            },
        };
        if let Err(e) = publisher.publish(&info, &shot.image.data) {
            report.errors += 1;
            report.first_error.get_or_insert_with(|| e.to_string());
        }
        spare = shot.image.data;
        report.times_s.push(started.elapsed().as_secs_f64());
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::Surface;
    use iceoryx2::prelude::*;
    use umbra_msg::CameraFrame;
    use umbrad::body::Mount;
    use umbrad::laser::Rig;

    #[test]
    fn frames_go_out_with_their_time_camera_flag_and_pixels() {
        let domain = format!("umbra-sim-frames-test-{}", std::process::id());
        let bus = BusConfig::with_domain(&domain);
        let node = umbra_msg::create_node(&bus, "frames-test", false).unwrap();
        let subscriber = umbra_msg::open_frames(&node, &bus)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let rig = Rig::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../config/rigs/example-3beam.toml"),
        )
        .unwrap();
        let up = Mount {
            z_m: 0.4,
            pitch_deg: -90.0,
            ..Mount::default()
        };
        let world = World {
            obstacles: Vec::new(),
            surfaces: vec![Surface {
                name: "deck".into(),
                points: vec![
                    [-5.0, -5.0, 3.0],
                    [5.0, -5.0, 3.0],
                    [5.0, 5.0, 3.0],
                    [-5.0, 5.0, 3.0],
                ],
            }],
        };
        let cameras = || {
            vec![
                CameraSim::new(&rig, &up, true, 1),
                CameraSim::new(&rig, &up, false, 2),
            ]
        };
        let thread = FrameThread::start(&bus, world.clone(), cameras()).unwrap();
        let pose = Pose {
            e: 0.5,
            n: 1.0,
            heading_deg: 30.0,
        };
        thread.take(0, pose, 1_000, None);
        thread.take(1, pose, 2_000, Some(CameraFault::Dark));

        // What the thread publishes is what the cameras take, in order. (A publisher's samples
        // go with it: they are read before the thread ends, one at a time, as the topic lets a
        // subscriber hold one.)
        let mut expected = cameras();
        let want = [
            (
                0,
                1_000,
                frame_flags::LASER_OFF,
                expected[0].shot(&world, &pose),
            ),
            (1, 2_000, 0, {
                expected[1].set_fault(Some(CameraFault::Dark));
                expected[1].shot(&world, &pose)
            }),
        ];
        let until = Instant::now() + std::time::Duration::from_secs(10);
        for (id, mono_ns, flags, shot) in want {
            let sample = loop {
                if let Some(sample) = subscriber.receive().unwrap() {
                    break sample;
                }
                assert!(Instant::now() < until, "frame {id} never came");
                std::thread::sleep(std::time::Duration::from_millis(5));
            };
            let got: &CameraFrame = sample.payload();
            assert_eq!(
                (got.camera_id, got.header.mono_ns, got.flags),
                (id, mono_ns, flags)
            );
            assert_eq!((got.width, got.height, got.stride), (1280, 720, 1280));
            assert_eq!(got.format, frame_format::GRAY8);
            assert_eq!(got.bytes(), &shot.image.data[..]);
        }
        assert!(subscriber.receive().unwrap().is_none());
        let report = thread.finish();
        assert_eq!((report.times_s.len(), report.errors), (2, 0));
        assert!(report.summary().unwrap().starts_with("2 camera frames"));

        drop((subscriber, node));
        let config = bus.iceoryx_config().unwrap();
        // SAFETY: the domain is this test process's own, and its nodes are gone.
        unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&config) }.unwrap();
    }
}
