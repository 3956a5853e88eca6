//! The cameras' thread: it renders each camera's frames ([`CameraSim::shot`]) and publishes
//! them on the daemon's `frames` topic, so that in real time the world's steps never wait for
//! a render. The run hands it one job per frame, in order, with the robot's true pose, the
//! daemon-clock time the frame is taken at and the camera's fault then; what a frame shows
//! depends on those alone (and the seed), not on when the thread gets to it.
//!
//! In lockstep the run waits, after each frame, until the daemon has solved it
//! ([`FrameThread::published`] says how many planes to wait for), so that the daemon steps each
//! plane at the same point of the run every time. There a pulsed camera's laser-off frame is
//! held back and goes out just before its laser-on partner: the daemon only keeps it for the
//! partner, and the pair then arrives together, inside one wait (the daemon's two frame
//! buffers could otherwise fill with the laser-off frames of several cameras, and drop one).
//!
//! iceoryx2 ports are not `Send`: the thread opens its own node and publisher on the run's bus.

use std::cell::Cell;
use std::sync::mpsc::{self, Receiver, SyncSender};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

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

/// How far the thread has got.
#[derive(Debug, Default)]
struct Progress {
    /// Jobs done.
    done: u64,
    /// Frames published with the lasers on, in all: each gives the daemon a plane to solve.
    lit: u64,
}

/// [`Progress`], told from the thread to the run.
#[derive(Debug, Default)]
struct Shared {
    progress: Mutex<Progress>,
    changed: Condvar,
}

impl Shared {
    fn update(&self, f: impl FnOnce(&mut Progress)) {
        let mut p = self.progress.lock().unwrap_or_else(|e| e.into_inner());
        f(&mut p);
        self.changed.notify_all();
    }
}

/// Ends every wait for the thread when it ends, however it ends.
struct Ended<'a>(&'a Shared);

impl Drop for Ended<'_> {
    fn drop(&mut self) {
        self.0.update(|p| p.done = u64::MAX);
    }
}

/// The cameras' thread.
pub struct FrameThread {
    jobs: Option<SyncSender<Job>>,
    handle: Option<JoinHandle<FrameReport>>,
    /// Jobs queued.
    queued: Cell<u64>,
    shared: Arc<Shared>,
}

impl FrameThread {
    /// Starts the thread for `cameras` (in daemon id order) in `world`, publishing on `bus`,
    /// holding laser-off frames back for their partners in `lockstep` (see the module);
    /// returns once its publisher is open.
    pub fn start(
        bus: &BusConfig,
        world: World,
        cameras: Vec<CameraSim>,
        lockstep: bool,
    ) -> Result<Self> {
        let (jobs, queue) = mpsc::sync_channel::<Job>(QUEUE);
        let (ready_tx, ready) = mpsc::channel::<Result<(), String>>();
        let bus = bus.clone();
        let shared = Arc::new(Shared::default());
        let progress = shared.clone();
        let handle = std::thread::Builder::new()
            .name("umbra-sim-frames".into())
            .spawn(move || {
                let _ended = Ended(&progress);
                work(
                    &bus, &world, cameras, lockstep, &queue, &ready_tx, &progress,
                )
            })
            .context("starting the cameras' thread")?;
        match ready.recv() {
            Ok(Ok(())) => Ok(Self {
                jobs: Some(jobs),
                handle: Some(handle),
                queued: Cell::new(0),
                shared,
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
            if jobs
                .send(Job {
                    camera,
                    pose,
                    mono_ns,
                    fault,
                })
                .is_ok()
            {
                self.queued.set(self.queued.get() + 1);
            }
        }
    }

    /// Waits until every frame queued is done (published, or held back for its partner):
    /// how many frames with the lasers on have been published, in all. A thread that has
    /// ended stops the wait.
    pub fn published(&self) -> u64 {
        let queued = self.queued.get();
        let mut p = self
            .shared
            .progress
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        while p.done < queued {
            p = match self
                .shared
                .changed
                .wait_timeout(p, Duration::from_millis(100))
            {
                Ok((p, _)) => p,
                Err(e) => e.into_inner().0,
            };
        }
        p.lit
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
    lockstep: bool,
    queue: &Receiver<Job>,
    ready: &mpsc::Sender<Result<(), String>>,
    progress: &Shared,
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
    // Each camera's laser-off frame held back for its partner (lockstep).
    let mut held: Vec<Option<(FrameInfo, Vec<u8>)>> = vec![None; cameras.len()];
    // The memory of frames gone out, for the next ones.
    let (mut spare, mut spares) = (Vec::new(), Vec::new());
    let mut publish = |info: &FrameInfo, data: &[u8], report: &mut FrameReport| {
        let sent = publisher.publish(info, data);
        if let Err(e) = &sent {
            report.errors += 1;
            report.first_error.get_or_insert_with(|| e.to_string());
        }
        sent.is_ok()
    };
    while let Ok(job) = queue.recv() {
        let Some(camera) = cameras.get_mut(job.camera) else {
            progress.update(|p| p.done += 1);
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
        let mut lit = false;
        if lockstep && shot.laser_off {
            held[job.camera] = Some((info, shot.image.data));
        } else {
            if let Some((off, data)) = held[job.camera].take() {
                publish(&off, &data, &mut report);
                spares.push(data);
            }
            lit = publish(&info, &shot.image.data, &mut report) && !shot.laser_off;
            spares.push(shot.image.data);
        }
        spare = spares.pop().unwrap_or_default();
        report.times_s.push(started.elapsed().as_secs_f64());
        progress.update(|p| {
            p.done += 1;
            p.lit += u64::from(lit);
        });
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::Surface;
    use iceoryx2::prelude::*;
    use umbra_msg::CameraFrame;
    use umbrad::sim_api::body::Mount;
    use umbrad::sim_api::laser::Rig;

    type FrameSubscriber = iceoryx2::port::subscriber::Subscriber<ipc::Service, CameraFrame, ()>;

    fn subscribe(bus: &BusConfig) -> (Node<ipc::Service>, FrameSubscriber) {
        let node = umbra_msg::create_node(bus, "frames-test", false).unwrap();
        let subscriber = umbra_msg::open_frames(&node, bus)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        (node, subscriber)
    }

    /// A deck 3 m up, and two cameras looking up at it: camera 0 pulsed, camera 1 not.
    fn deck_and_cameras() -> (World, impl Fn() -> Vec<CameraSim>) {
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
        let cameras = move || {
            vec![
                CameraSim::new(&rig, &up, true, 1),
                CameraSim::new(&rig, &up, false, 2),
            ]
        };
        (world, cameras)
    }

    const POSE: Pose = Pose {
        e: 0.5,
        n: 1.0,
        heading_deg: 30.0,
    };

    /// The next frame on `subscriber`: its camera, time and flags, and its pixels.
    fn next_frame(subscriber: &FrameSubscriber) -> ((u32, u64, u8), Vec<u8>) {
        let until = Instant::now() + Duration::from_secs(10);
        let sample = loop {
            if let Some(sample) = subscriber.receive().unwrap() {
                break sample;
            }
            assert!(Instant::now() < until, "no frame came");
            std::thread::sleep(Duration::from_millis(5));
        };
        let got: &CameraFrame = sample.payload();
        assert_eq!((got.width, got.height, got.stride), (1280, 720, 1280));
        assert_eq!(got.format, frame_format::GRAY8);
        (
            (got.camera_id, got.header.mono_ns, got.flags),
            got.bytes().to_vec(),
        )
    }

    /// Removes what is left of the test's bus domain once its ports and nodes are gone.
    fn clean_up(bus: &BusConfig) {
        let config = bus.iceoryx_config().unwrap();
        // SAFETY: the domain is this test's own, and its nodes are gone.
        unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&config) }.unwrap();
    }

    #[test]
    fn frames_go_out_with_their_time_camera_flag_and_pixels() {
        let domain = format!("umbra-sim-frames-test-{}", std::process::id());
        let bus = BusConfig::with_domain(&domain);
        let (node, subscriber) = subscribe(&bus);
        let (world, cameras) = deck_and_cameras();
        let thread = FrameThread::start(&bus, world.clone(), cameras(), false).unwrap();
        let pose = POSE;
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
        for (id, mono_ns, flags, shot) in want {
            let (what, pixels) = next_frame(&subscriber);
            assert_eq!(what, (id, mono_ns, flags));
            assert!(pixels == shot.image.data, "frame of camera {id}");
        }
        assert!(subscriber.receive().unwrap().is_none());
        // Both out at once, the laser-off frame too; only the other one gives a plane.
        assert_eq!(thread.published(), 1);
        let report = thread.finish();
        assert_eq!((report.times_s.len(), report.errors), (2, 0));
        assert!(report.summary().unwrap().starts_with("2 camera frames"));

        drop((subscriber, node));
        clean_up(&bus);
    }

    #[test]
    fn in_lockstep_a_laser_off_frame_goes_out_just_before_its_partner() {
        let domain = format!("umbra-sim-frames-lockstep-test-{}", std::process::id());
        let bus = BusConfig::with_domain(&domain);
        let (node, subscriber) = subscribe(&bus);
        let (world, cameras) = deck_and_cameras();
        let thread = FrameThread::start(&bus, world.clone(), cameras(), true).unwrap();
        let mut expected = cameras();
        let off = expected[0].shot(&world, &POSE);
        let plain = expected[1].shot(&world, &POSE);
        let on = expected[0].shot(&world, &POSE);
        assert!(off.laser_off && !plain.laser_off && !on.laser_off);

        // The pulsed camera's laser-off frame is held back: nothing out, no plane to wait for.
        thread.take(0, POSE, 1_000, None);
        assert_eq!(thread.published(), 0);
        std::thread::sleep(Duration::from_millis(50));
        assert!(subscriber.receive().unwrap().is_none());
        // The other camera's frame goes out as it is taken.
        thread.take(1, POSE, 2_000, None);
        assert_eq!(thread.published(), 1);
        let (what, pixels) = next_frame(&subscriber);
        assert_eq!(what, (1, 2_000, 0));
        assert!(pixels == plain.image.data);
        // Its laser-on frame: the held one goes first, at its own time and flagged.
        thread.take(0, POSE, 3_000, None);
        assert_eq!(thread.published(), 2);
        for (want, shot) in [
            ((0, 1_000, frame_flags::LASER_OFF), &off),
            ((0, 3_000, 0), &on),
        ] {
            let (what, pixels) = next_frame(&subscriber);
            assert_eq!(what, want);
            assert!(pixels == shot.image.data, "{want:?}");
        }
        assert!(subscriber.receive().unwrap().is_none());
        let report = thread.finish();
        assert_eq!((report.times_s.len(), report.errors), (3, 0));

        drop((subscriber, node));
        clean_up(&bus);
    }
}
