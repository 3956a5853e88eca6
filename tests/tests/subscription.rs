//! `umbra_msg::Subscription::next`, the wait every Rust client uses, against real iceoryx2
//! publishers: a sample published while it sleeps wakes it with that sample; queued samples come
//! one per call, in order; the wake-ups of samples already taken never end a wait without a
//! sample; with nothing published it returns `None` at its timeout.

use std::time::Duration;

use umbra_msg::{open_event, open_publish_subscribe, topic, Client, GpsFix};
use umbra_tests::Scratch;

/// A publisher of the `gps` topic on a node of its own (the samples it sent live in its memory:
/// it is kept until they have been read).
struct Publisher {
    publisher: iceoryx2::port::publisher::Publisher<iceoryx2::prelude::ipc::Service, GpsFix, ()>,
    notifier: iceoryx2::port::notifier::Notifier<iceoryx2::prelude::ipc::Service>,
    _node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
}

impl Publisher {
    fn new(bus: &umbra_msg::BusConfig, name: &str) -> Self {
        let node = umbra_msg::create_node(bus, name, false).unwrap();
        let service = open_publish_subscribe::<GpsFix>(&node, bus, true).unwrap();
        let events = open_event(&node, bus, topic::GPS, true).unwrap();
        Self {
            publisher: service.publisher_builder().create().unwrap(),
            notifier: events.notifier_builder().create().unwrap(),
            _node: node,
        }
    }

    /// One `GpsFix` with `seq`, and a wake-up for the listeners.
    fn publish(&self, seq: u64) {
        let mut fix = GpsFix::default();
        fix.header.seq = seq;
        self.publisher
            .loan_uninit()
            .unwrap()
            .write_payload(fix)
            .send()
            .unwrap();
        self.notifier.notify().unwrap();
    }
}

#[test]
fn next_wakes_with_each_sample_and_times_out_without_one() {
    let scratch = Scratch::new("subscription");
    let bus = scratch.bus();
    // The topic, as the daemon creates it, before anyone subscribes.
    let owner = umbra_msg::create_node(&bus, "owner", false).unwrap();
    let _service = open_publish_subscribe::<GpsFix>(&owner, &bus, true).unwrap();
    let _events = open_event(&owner, &bus, topic::GPS, true).unwrap();
    let client = Client::connect_without_signal_handlers(&bus, "subscriber").unwrap();
    let gps = client.subscribe::<GpsFix>().unwrap();

    // Nothing published: the timeout.
    assert_eq!(gps.next(Duration::from_millis(30)).unwrap(), None);

    // Three samples and three wake-ups queued: the samples one per call, in order, and then
    // the wake-ups (already read past) do not end the next wait early.
    let burst = Publisher::new(&bus, "burst");
    for seq in 1..=3 {
        burst.publish(seq);
    }
    let seqs: Vec<u64> = (0..3)
        .map(|_| {
            gps.next(Duration::from_secs(5))
                .unwrap()
                .unwrap()
                .header
                .seq
        })
        .collect();
    assert_eq!(seqs, [1, 2, 3]);
    assert_eq!(gps.next(Duration::from_millis(30)).unwrap(), None);
    drop(burst);

    // A sample published while the subscriber sleeps wakes it with that sample.
    let (read_tx, read_rx) = std::sync::mpsc::channel::<()>();
    let publisher_bus = bus.clone();
    let late = std::thread::spawn(move || {
        let late = Publisher::new(&publisher_bus, "late");
        std::thread::sleep(Duration::from_millis(100));
        late.publish(42);
        // Kept until the sample was read.
        let _ = read_rx.recv_timeout(Duration::from_secs(10));
    });
    let woken = gps.next(Duration::from_secs(10)).unwrap();
    read_tx.send(()).unwrap();
    late.join().unwrap();
    assert_eq!(woken.map(|f| f.header.seq), Some(42));
    assert_eq!(gps.next(Duration::from_millis(30)).unwrap(), None);
}
