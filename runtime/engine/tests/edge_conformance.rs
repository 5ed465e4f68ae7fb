//! One suite, two transports: every test here runs against the in-process edge
//! (`executor::edge`) and against the shared-memory edge (`shm`), so both keep the same queue
//! depth and policy semantics (drop-oldest keeps the newest, block loses nothing and gives up
//! only when interrupted, a receiver drains before it reports the end).

use std::time::Duration;

use cellflow_api::{MessageBuf, QueuePolicy};
use cellflow_engine::executor::edge::EdgeEmpty;
use cellflow_engine::executor::{EdgeReceiver, EdgeSendError, EdgeSender, edge};
use cellflow_engine::shm::{EdgeSpec, InstanceId, ShmDomain, ShmReceiver, ShmRecvError, ShmSendError, ShmSender};
use cellflow_engine::stop_signal::StopSignal;
use cellflow_schemas::{Encoding, Image, ImageView, Tick};

/// Generous: only reached when a test is about to fail anyway.
const PATIENCE: Duration = Duration::from_secs(10);

#[derive(Debug, PartialEq, Eq)]
enum Sent {
    Ok,
    Interrupted,
    Refused(String),
}

#[derive(Debug)]
enum Received {
    Message(MessageBuf),
    Empty,
    Closed,
}

trait TestSender: Send {
    fn send(&self, message: MessageBuf, interrupt: &StopSignal) -> Sent;
}

trait TestReceiver: Send {
    fn recv(&mut self, timeout: Duration) -> Received;
    /// Messages this end knows were lost.
    fn dropped(&self) -> u64;
}

/// A transport under test: makes one connected pair of ends.
trait Transport {
    fn pair(&self, depth: usize, policy: QueuePolicy) -> (Box<dyn TestSender>, Box<dyn TestReceiver>);
}

struct InProcess;

impl TestSender for EdgeSender {
    fn send(&self, message: MessageBuf, interrupt: &StopSignal) -> Sent {
        match EdgeSender::send(self, message, interrupt) {
            Ok(()) => Sent::Ok,
            Err(EdgeSendError::Interrupted) => Sent::Interrupted,
            Err(e) => Sent::Refused(e.to_string()),
        }
    }
}

impl TestReceiver for EdgeReceiver {
    fn recv(&mut self, timeout: Duration) -> Received {
        match self.channel_recv_timeout(timeout) {
            Ok(message) => Received::Message(message),
            Err(EdgeEmpty::Empty) => Received::Empty,
            Err(EdgeEmpty::Closed) => Received::Closed,
        }
    }
    fn dropped(&self) -> u64 {
        self.counters().dropped()
    }
}

/// The in-process receiver has `recv` (blocking) and `try_recv`; a bounded wait is built from them.
trait RecvTimeout {
    fn channel_recv_timeout(&self, timeout: Duration) -> Result<MessageBuf, EdgeEmpty>;
}

impl RecvTimeout for EdgeReceiver {
    fn channel_recv_timeout(&self, timeout: Duration) -> Result<MessageBuf, EdgeEmpty> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            match self.try_recv() {
                Err(EdgeEmpty::Empty) if std::time::Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_micros(200))
                }
                other => return other,
            }
        }
    }
}

impl Transport for InProcess {
    fn pair(&self, depth: usize, policy: QueuePolicy) -> (Box<dyn TestSender>, Box<dyn TestReceiver>) {
        let (tx, rx) = edge(depth, policy);
        (Box::new(tx), Box::new(rx))
    }
}

/// Both ends in this process, through iceoryx2 all the same (a fresh instance per pair).
struct SharedMemory;

struct ShmPair<T> {
    end: T,
    // Keeps the iceoryx2 node alive as long as the end.
    _participant: std::sync::Arc<cellflow_engine::shm::ShmParticipant>,
}

impl TestSender for ShmPair<ShmSender> {
    fn send(&self, message: MessageBuf, interrupt: &StopSignal) -> Sent {
        match self.end.send_copy(&message, interrupt) {
            Ok(()) => Sent::Ok,
            Err(ShmSendError::Interrupted) => Sent::Interrupted,
            Err(e) => Sent::Refused(e.to_string()),
        }
    }
}

impl TestReceiver for ShmPair<ShmReceiver> {
    fn recv(&mut self, timeout: Duration) -> Received {
        match self.end.recv_timeout(timeout) {
            Ok(message) => Received::Message(message),
            Err(ShmRecvError::Empty) => Received::Empty,
            Err(ShmRecvError::Closed) => Received::Closed,
            Err(e) => panic!("shared-memory receive failed: {e}"),
        }
    }
    fn dropped(&self) -> u64 {
        self.end.counters().dropped()
    }
}

impl Transport for SharedMemory {
    fn pair(&self, depth: usize, policy: QueuePolicy) -> (Box<dyn TestSender>, Box<dyn TestReceiver>) {
        let domain = ShmDomain::new("cftest_conf_").expect("prefix");
        let participant =
            std::sync::Arc::new(domain.join(&InstanceId::generate("conformance"), "both").expect("an iceoryx2 node"));
        let spec = EdgeSpec::new(depth, policy);
        // The consumer first, as the supervisor arranges it: a `block` sender waits for one anyway.
        let rx = participant.receiver("a.out-b.in", spec).expect("receiver");
        let tx = participant.sender("a.out-b.in", spec).expect("sender");
        (
            Box::new(ShmPair { end: tx, _participant: participant.clone() }),
            Box::new(ShmPair { end: rx, _participant: participant }),
        )
    }
}

fn sequence(received: Received) -> u64 {
    match received {
        Received::Message(m) => m.raw().expect("a tick").timestamp_ns(),
        other => panic!("expected a message, got {other:?}"),
    }
}

fn delivers_in_order_and_intact(transport: &dyn Transport) {
    let (tx, mut rx) = transport.pair(4, QueuePolicy::Block);
    let producer = std::thread::spawn(move || {
        let stop = StopSignal::new();
        for i in 0..40u32 {
            let image = Image::new(1000 + i, 1, Encoding::Mono8).frame_id(format!("f{i}")).timestamp_ns(i as u64);
            let message =
                image.build_with(|pixels| pixels.iter_mut().enumerate().for_each(|(k, p)| *p = (k as u32 ^ i) as u8));
            assert_eq!(tx.send(message.expect("an image"), &stop), Sent::Ok);
        }
    });
    for i in 0..40u32 {
        let Received::Message(message) = rx.recv(PATIENCE) else { panic!("message {i} did not arrive") };
        let view = ImageView::parse(&message).expect("a valid image");
        assert_eq!(
            (view.frame_id, view.timestamp_ns, view.image.width()),
            (format!("f{i}").as_str(), i as u64, 1000 + i)
        );
        let pixels = view.image.mono8().expect("mono8");
        assert!(pixels.iter().enumerate().all(|(k, &p)| p == (k as u32 ^ i) as u8), "pixels of message {i}");
    }
    producer.join().expect("producer");
    assert_eq!(rx.dropped(), 0);
}

fn drop_oldest_keeps_the_newest_and_counts_the_rest(transport: &dyn Transport) {
    let (tx, mut rx) = transport.pair(3, QueuePolicy::DropOldest);
    let never = StopSignal::new();
    for i in 0..10 {
        assert_eq!(tx.send(Tick::build(i, i), &never), Sent::Ok, "drop-oldest never refuses");
    }
    let kept: Vec<u64> = (0..3).map(|_| sequence(rx.recv(PATIENCE))).collect();
    assert_eq!(kept, [7, 8, 9]);
    assert!(matches!(rx.recv(Duration::from_millis(20)), Received::Empty));
    assert_eq!(rx.dropped(), 7);
}

fn a_blocked_send_gives_up_when_interrupted_and_loses_nothing_queued(transport: &dyn Transport) {
    let (tx, mut rx) = transport.pair(1, QueuePolicy::Block);
    let stop = StopSignal::new();
    assert_eq!(tx.send(Tick::build(0, 0), &stop), Sent::Ok, "room for one");
    let stopper = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(30));
            stop.raise();
        })
    };
    assert_eq!(tx.send(Tick::build(1, 1), &stop), Sent::Interrupted);
    stopper.join().expect("stopper");
    assert_eq!(sequence(rx.recv(PATIENCE)), 0);
    assert!(matches!(rx.recv(Duration::from_millis(20)), Received::Empty));
}

fn block_loses_nothing_to_a_slow_consumer(transport: &dyn Transport) {
    let (tx, mut rx) = transport.pair(2, QueuePolicy::Block);
    let producer = std::thread::spawn(move || {
        let stop = StopSignal::new();
        for i in 0..30 {
            assert_eq!(tx.send(Tick::build(i, i), &stop), Sent::Ok);
        }
    });
    let mut got = Vec::new();
    for _ in 0..30 {
        std::thread::sleep(Duration::from_millis(2));
        got.push(sequence(rx.recv(PATIENCE)));
    }
    producer.join().expect("producer");
    assert_eq!(got, (0..30).collect::<Vec<u64>>());
    assert_eq!(rx.dropped(), 0);
}

fn the_receiver_drains_before_it_reports_closed(transport: &dyn Transport) {
    let (tx, mut rx) = transport.pair(4, QueuePolicy::Block);
    let stop = StopSignal::new();
    assert_eq!(tx.send(Tick::build(0, 0), &stop), Sent::Ok);
    assert_eq!(tx.send(Tick::build(1, 1), &stop), Sent::Ok);
    drop(tx);
    assert_eq!(sequence(rx.recv(PATIENCE)), 0);
    assert_eq!(sequence(rx.recv(PATIENCE)), 1);
    assert!(matches!(rx.recv(PATIENCE), Received::Closed));
}

macro_rules! conformance_suite {
    ($module:ident, $transport:expr) => {
        mod $module {
            use super::*;
            #[test]
            fn delivers_in_order_and_intact() {
                super::delivers_in_order_and_intact(&$transport)
            }
            #[test]
            fn drop_oldest_keeps_the_newest_and_counts_the_rest() {
                super::drop_oldest_keeps_the_newest_and_counts_the_rest(&$transport)
            }
            #[test]
            fn a_blocked_send_gives_up_when_interrupted_and_loses_nothing_queued() {
                super::a_blocked_send_gives_up_when_interrupted_and_loses_nothing_queued(&$transport)
            }
            #[test]
            fn block_loses_nothing_to_a_slow_consumer() {
                super::block_loses_nothing_to_a_slow_consumer(&$transport)
            }
            #[test]
            fn the_receiver_drains_before_it_reports_closed() {
                super::the_receiver_drains_before_it_reports_closed(&$transport)
            }
        }
    };
}

conformance_suite!(in_process, InProcess);
conformance_suite!(shared_memory, SharedMemory);
