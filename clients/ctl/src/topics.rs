//! The one place that maps a topic name to its payload type, and [`Feed`], a subscription with
//! its payload type erased so that commands can hold subscriptions to different topics in one
//! list. A topic added to `umbra_msg::topic::ALL` needs one arm in [`visit_topic`] and a
//! [`Render`] impl; a test fails until it has them.

use core::time::Duration;
use std::time::Instant;

use umbra_msg::{
    topic, BusError, Client, DeviceStatus, GpsFix, Guidance, Imu, ObstacleState, Odometry,
    PlaneObservation, Position, SimTruth, Subscription, Topic, ViewObservation,
};

use crate::failure::Failure;
use crate::render::Render;

/// Something done with a topic's payload type, chosen by name in [`visit_topic`].
pub trait TopicVisitor {
    /// What the visit gives back.
    type Output;
    /// Does it with payload type `T`.
    fn visit<T: Topic + Render>(self) -> Self::Output;
}

/// Runs `visitor` with the payload type of topic `name`; `None` for a topic this umbractl does
/// not know.
pub fn visit_topic<V: TopicVisitor>(name: &str, visitor: V) -> Option<V::Output> {
    match name {
        topic::GPS => Some(visitor.visit::<GpsFix>()),
        topic::POSITION => Some(visitor.visit::<Position>()),
        topic::OBSTACLES => Some(visitor.visit::<ObstacleState>()),
        topic::LASER => Some(visitor.visit::<PlaneObservation>()),
        topic::VIEW => Some(visitor.visit::<ViewObservation>()),
        topic::GUIDANCE => Some(visitor.visit::<Guidance>()),
        topic::DEVICES => Some(visitor.visit::<DeviceStatus>()),
        topic::ODOMETRY => Some(visitor.visit::<Odometry>()),
        topic::IMU => Some(visitor.visit::<Imu>()),
        topic::SIM_TRUTH => Some(visitor.visit::<SimTruth>()),
        _ => None,
    }
}

/// How long a new subscriber waits for a topic's current sample. The daemon hands it over
/// from its side when it next refreshes its connections (every `[bus] refresh_ms`, 25 ms by
/// default) and does not wake the subscriber for it.
pub const FIRST_SAMPLE_WAIT: Duration = Duration::from_secs(1);

/// While waiting for that current sample, how often to look for it: the sample arrives without
/// a wake-up, so the event alone could leave it unseen until the daemon next publishes.
pub const FIRST_SAMPLE_RECHECK: Duration = Duration::from_millis(25);

/// A subscription to one topic, whatever its payload type.
pub trait Feed {
    /// The topic name.
    fn topic(&self) -> &'static str;
    /// Publishers (daemons) attached to the topic now.
    fn publishers(&self) -> usize;
    /// The event socket that is readable when the daemon has published, to wait on. It
    /// stays the listener's: never read or closed by the caller.
    fn fd(&self) -> std::os::fd::RawFd;
    /// Consumes pending wake-ups, so that the next wait sleeps until a new sample.
    fn clear_events(&self) -> Result<(), BusError>;
    /// The next queued sample, without waiting.
    fn try_next(&self) -> Result<Option<Box<dyn Render>>, BusError>;
    /// The newest sample, waiting until `deadline` for the first one (see
    /// [`first_sample`]).
    fn first_sample(
        &self,
        client: &Client,
        deadline: Instant,
    ) -> Result<Option<Box<dyn Render>>, Failure>;
}

impl<T: Topic + Render> Feed for Subscription<T> {
    fn topic(&self) -> &'static str {
        T::NAME
    }

    fn publishers(&self) -> usize {
        Subscription::publishers(self)
    }

    fn fd(&self) -> std::os::fd::RawFd {
        use iceoryx2::prelude::FileDescriptorBased;
        // SAFETY: the listener owns the descriptor for as long as the subscription lives; the
        // caller only polls it.
        unsafe {
            Subscription::listener(self)
                .file_descriptor()
                .native_handle()
        }
    }

    fn clear_events(&self) -> Result<(), BusError> {
        Subscription::clear_events(self)
    }

    fn try_next(&self) -> Result<Option<Box<dyn Render>>, BusError> {
        Ok(Subscription::try_next(self)?.map(|v| Box::new(v) as Box<dyn Render>))
    }

    fn first_sample(
        &self,
        client: &Client,
        deadline: Instant,
    ) -> Result<Option<Box<dyn Render>>, Failure> {
        Ok(first_sample(client, self, deadline)?.map(|v| Box::new(v) as Box<dyn Render>))
    }
}

/// The newest sample of a new subscription: waits until `deadline` for the first one (sleeping
/// on the topic's event, but looking again every [`FIRST_SAMPLE_RECHECK`]), then takes whatever
/// queued behind it. `None` if nothing came; [`Failure::Interrupted`] on SIGINT or SIGTERM.
pub fn first_sample<T: Topic>(
    client: &Client,
    subscription: &Subscription<T>,
    deadline: Instant,
) -> Result<Option<T>, Failure> {
    loop {
        if termination_requested(client) {
            return Err(Failure::Interrupted);
        }
        let left = deadline.saturating_duration_since(Instant::now());
        match subscription.next(left.min(FIRST_SAMPLE_RECHECK)) {
            Ok(Some(first)) => return Ok(Some(subscription.latest()?.unwrap_or(first))),
            Ok(None) if left.is_zero() => return Ok(None),
            Ok(None) => {}
            // A signal can break the wait itself.
            Err(_) if termination_requested(client) => return Err(Failure::Interrupted),
            Err(e) => return Err(e.into()),
        }
    }
}

/// Whether SIGINT or SIGTERM arrived. iceoryx2 owns the handlers (a client keeps them, see
/// [`Client::connect`]); the first call makes sure they are installed, so that both signals
/// end a command the same way instead of depending on which iceoryx2 call came first.
pub fn termination_requested(client: &Client) -> bool {
    client.node().wait(Duration::ZERO).is_err()
}

/// Subscribes to topic `name`. `None` for a topic this umbractl does not know.
pub fn subscribe(client: &Client, name: &str) -> Option<Result<Box<dyn Feed>, BusError>> {
    struct Subscribe<'a>(&'a Client);

    impl TopicVisitor for Subscribe<'_> {
        type Output = Result<Box<dyn Feed>, BusError>;
        fn visit<T: Topic + Render>(self) -> Self::Output {
            Ok(Box::new(self.0.subscribe::<T>()?))
        }
    }

    visit_topic(name, Subscribe(client))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_published_topic_has_its_payload_type() {
        struct NameOf;
        impl TopicVisitor for NameOf {
            type Output = &'static str;
            fn visit<T: Topic + Render>(self) -> &'static str {
                T::NAME
            }
        }
        for name in topic::WATCHABLE {
            assert_eq!(visit_topic(name, NameOf), Some(*name), "topic {name}");
        }
        assert_eq!(visit_topic("no-such-topic", NameOf), None);
    }
}
