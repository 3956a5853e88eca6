//! The inputs fusion takes from other processes: the wheels' `odometry` and the gyro's `imu`,
//! each followed on a thread and a bus node of its own (`umbrad-odometry`, `umbrad-imu`)
//! whenever a publisher offers the topic, and handed to the core as events.

use std::time::Duration;

use crate::bus::BusThread;
use crate::clock;
use crate::contract::{ImuInput, Inbox, OdometryInput};

/// How often an input follower looks for its topic's publisher while there is none.
const INPUT_RETRY: Duration = Duration::from_millis(500);

/// A thread that takes an input topic other processes publish (`odometry`, `imu`) to the
/// core, whenever a publisher offers it, on a node of its own (`umbrad-<topic>`).
pub(crate) struct InputFollower;

impl InputFollower {
    /// Follows topic `T`, each new sample turned by `input` (with the time it is taken at)
    /// into what the core steps on.
    pub(crate) fn start<T: umbra_msg::Topic, I: Send + 'static>(
        bus: umbra_msg::BusConfig,
        inbox: Inbox<I>,
        input: fn(&T, u64) -> I,
    ) -> BusThread {
        use std::sync::atomic::Ordering;
        let name = format!("umbrad-{}", T::NAME);
        let (joined_tx, joined) = std::sync::mpsc::channel();
        let thread = BusThread::spawn(&name.clone(), move |stopped| {
            let client = umbra_msg::Client::connect_without_signal_handlers(&bus, &name);
            let _ = joined_tx.send(());
            let client = match client {
                Ok(c) => c,
                Err(e) => {
                    tracing::error!(error = %e, topic = T::NAME, "cannot join the bus");
                    return;
                }
            };
            let mut subscription = None;
            let mut last_seq = 0;
            while !stopped.load(Ordering::Relaxed) {
                let Some(sub) = &subscription else {
                    // One look for a publisher every INPUT_RETRY: a robot without an IMU
                    // (or before its motor controller starts) costs next to nothing, where
                    // looking every 50 ms cost a quarter of a per cent of a core.
                    subscription = client.subscribe::<T>().ok();
                    if subscription.is_some() {
                        tracing::info!(topic = T::NAME, "subscribed");
                    } else {
                        let until = std::time::Instant::now() + INPUT_RETRY;
                        while !stopped.load(Ordering::Relaxed) && std::time::Instant::now() < until
                        {
                            std::thread::sleep(Duration::from_millis(50));
                        }
                    }
                    continue;
                };
                match sub.next(Duration::from_millis(100)) {
                    Ok(Some(sample)) => {
                        let mut take = |sample: T| {
                            // History replays the last sample to a new subscriber; a
                            // restarted publisher starts its count again.
                            let header = sample.header();
                            if header.seq == last_seq {
                                return;
                            }
                            last_seq = header.seq;
                            // The publisher stamps its sensor's time on the same
                            // CLOCK_MONOTONIC; one that does not is taken at arrival.
                            let now = clock::now_ns();
                            let mono_ns = if header.mono_ns > 0 && header.mono_ns <= now {
                                header.mono_ns
                            } else {
                                now
                            };
                            inbox.send(input(&sample, mono_ns));
                        };
                        take(sample);
                        while let Ok(Some(sample)) = sub.try_next() {
                            take(sample);
                        }
                    }
                    Ok(None) => {}
                    Err(e) => {
                        tracing::error!(error = %e, topic = T::NAME, "reading the topic");
                        std::thread::sleep(Duration::from_millis(100));
                    }
                }
            }
        });
        // Its node exists by the time the daemon is up, as the daemon's own does.
        let _ = joined.recv_timeout(Duration::from_secs(2));
        thread
    }
}

/// An `odometry` sample as fusion takes it, at `mono_ns`.
pub(crate) fn odometry_input(o: &umbra_msg::Odometry, mono_ns: u64) -> OdometryInput {
    OdometryInput {
        mono_ns,
        speed_mps: o.speed_mps,
        yaw_rate_dps: o.yaw_rate_dps,
        track_width_m: o.track_width_m,
    }
}

/// An `imu` sample as fusion takes it, at `mono_ns`: its turn rates (the accelerations are
/// carried on the topic for other clients; fusion's model has no state they measure).
pub(crate) fn imu_input(i: &umbra_msg::Imu, mono_ns: u64) -> ImuInput {
    ImuInput {
        mono_ns,
        rate_dps: [i.rate_x_dps, i.rate_y_dps, i.rate_z_dps],
    }
}
