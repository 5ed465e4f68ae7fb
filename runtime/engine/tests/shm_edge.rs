//! What only the shared-memory edge has: messages built in loaned samples, a limit on held
//! messages, isolation of instances, and other processes that crash (kill -9) and come back.
//!
//! Child processes are this test binary again, running the ignored test `child_sender` with its
//! orders in the environment.

use std::process::{Child, Command};
use std::time::{Duration, Instant};

use cellflow_api::QueuePolicy;
use cellflow_engine::shm::{EdgeSpec, InstanceId, ShmDomain, ShmRecvError, ShmSendError};
use cellflow_engine::stop_signal::StopSignal;
use cellflow_schemas::{Encoding, Image, ImageView, MessageBuf, Tick};

mod process_support;
use process_support::*;

/// A 2048 x 1024 RGB frame: 6 MiB, the size class of the thesis's RGB-D frames.
const FRAME_WIDTH: u32 = 2048;
const FRAME_HEIGHT: u32 = 1024;

fn frame(sequence: u64) -> Image {
    Image::new(FRAME_WIDTH, FRAME_HEIGHT, Encoding::Rgb8).frame_id(format!("frame{sequence}")).timestamp_ns(sequence)
}

fn pixel(sequence: u64, k: usize) -> u8 {
    (k as u64).wrapping_mul(31).wrapping_add(sequence) as u8
}

/// Checks every byte of a frame; returns its sequence number.
fn check_frame(message: &MessageBuf) -> u64 {
    let view = ImageView::parse(message).expect("a valid image");
    let sequence = view.timestamp_ns;
    assert_eq!(view.frame_id, format!("frame{sequence}"));
    assert_eq!((view.image.width(), view.image.height()), (FRAME_WIDTH, FRAME_HEIGHT));
    let bytes = view.image.bytes();
    assert_eq!(bytes.len(), FRAME_WIDTH as usize * FRAME_HEIGHT as usize * 3);
    assert!(bytes.iter().enumerate().all(|(k, &b)| b == pixel(sequence, k)), "pixels of frame {sequence}");
    sequence
}

#[test]
fn a_frame_built_in_a_loaned_sample_arrives_intact() {
    let domain = unique_domain("built");
    let participant = domain.join(&InstanceId::generate("built"), "p").expect("node");
    let spec = EdgeSpec::new(2, QueuePolicy::Block).max_message_len(8 << 20);
    let mut rx = participant.receiver("cam.rgb-sink.in", spec).expect("receiver");
    let tx = participant.sender("cam.rgb-sink.in", spec).expect("sender");
    let stop = StopSignal::new();
    for sequence in 0..3 {
        let image = frame(sequence);
        let mut loan = tx.loan(image.layout().expect("layout").total_len()).expect("a sample");
        image
            .build_in(loan.bytes_mut(), |pixels| {
                pixels.iter_mut().enumerate().for_each(|(k, p)| *p = pixel(sequence, k))
            })
            .expect("fits");
        loan.send(&stop).expect("sent");
        let message = rx.recv_timeout(PATIENCE).expect("a frame");
        assert_eq!(check_frame(&message), sequence);
        assert_eq!(message.as_ptr() as usize % 8, 0, "views need 8-aligned messages");
    }
    assert_eq!(rx.counters().received(), 3);
    drop((tx, rx, participant));
    assert_eq!(leftover_files(&domain), Vec::<String>::new());
}

#[test]
fn a_consumer_holding_too_many_messages_is_told_and_recovers() {
    let domain = unique_domain("held");
    let participant = domain.join(&InstanceId::generate("held"), "p").expect("node");
    let spec = EdgeSpec::new(2, QueuePolicy::DropOldest);
    let mut rx = participant.receiver("a.out-b.in", spec).expect("receiver");
    let tx = participant.sender("a.out-b.in", spec).expect("sender");
    let stop = StopSignal::new();
    let limit = spec.depth + cellflow_engine::shm::HELD_SLACK;
    let mut held = Vec::new();
    for i in 0..limit as u64 {
        tx.send_copy(&Tick::build(i, i), &stop).expect("sent");
        held.push(rx.recv_timeout(PATIENCE).expect("received"));
    }
    tx.send_copy(&Tick::build(99, 99), &stop).expect("drop-oldest never refuses");
    assert_eq!(rx.recv_timeout(PATIENCE).err(), Some(ShmRecvError::TooManyHeld { held: limit }));
    held.clear();
    let next = rx.recv_timeout(PATIENCE).expect("received once the held ones are gone");
    assert_eq!(next.raw().expect("tick").timestamp_ns(), 99);
}

#[test]
fn a_message_larger_than_the_edge_maximum_is_refused() {
    let domain = unique_domain("large");
    let participant = domain.join(&InstanceId::generate("large"), "p").expect("node");
    let spec = EdgeSpec::new(1, QueuePolicy::DropOldest).max_message_len(4096);
    let _rx = participant.receiver("a.out-b.in", spec).expect("receiver");
    let tx = participant.sender("a.out-b.in", spec).expect("sender");
    assert!(matches!(tx.loan(8192), Err(ShmSendError::Loan { len: 8192, .. })));
}

#[test]
fn two_instances_of_one_graph_never_see_each_other() {
    let domain = unique_domain("iso");
    let first = domain.join(&InstanceId::generate("same-graph"), "p").expect("node");
    let second = domain.join(&InstanceId::generate("same-graph"), "p").expect("node");
    assert_ne!(first.instance(), second.instance());
    let spec = EdgeSpec::new(4, QueuePolicy::DropOldest);
    let mut first_rx = first.receiver("a.out-b.in", spec).expect("receiver");
    let mut second_rx = second.receiver("a.out-b.in", spec).expect("receiver");
    let first_tx = first.sender("a.out-b.in", spec).expect("sender");
    first_tx.send_copy(&Tick::build(7, 7), &StopSignal::new()).expect("sent");
    assert_eq!(first_rx.recv_timeout(PATIENCE).expect("own message").raw().expect("tick").timestamp_ns(), 7);
    assert_eq!(second_rx.recv_timeout(Duration::from_millis(100)).err(), Some(ShmRecvError::Empty));
}

#[test]
fn a_polling_receiver_gets_what_a_sleeping_one_gets() {
    let domain = unique_domain("spin");
    let participant = domain.join(&InstanceId::generate("spin"), "p").expect("node");
    let spec = EdgeSpec::new(2, QueuePolicy::Block).spin(Duration::from_millis(2));
    let mut rx = participant.receiver("a.out-b.in", spec).expect("receiver");
    let tx = participant.sender("a.out-b.in", spec).expect("sender");
    let producer = std::thread::spawn(move || {
        for i in 0..20 {
            std::thread::sleep(Duration::from_millis(if i % 2 == 0 { 0 } else { 5 }));
            tx.send_copy(&Tick::build(i, i), &StopSignal::new()).expect("sent");
        }
    });
    let got: Vec<u64> =
        (0..20).map(|_| rx.recv_timeout(PATIENCE).expect("a tick").raw().expect("tick").timestamp_ns()).collect();
    producer.join().expect("producer");
    assert_eq!(got, (0..20).collect::<Vec<u64>>());
    assert_eq!(rx.recv_timeout(PATIENCE).err(), Some(ShmRecvError::Closed));
}

#[test]
fn instance_ids_from_the_command_line_are_checked() {
    assert!(InstanceId::parse("ch4.1234.abc").is_ok());
    assert!(InstanceId::parse("").is_err());
    assert!(InstanceId::parse("a/b").is_err());
    assert!(InstanceId::parse(&"x".repeat(65)).is_err());
}

/// Orders for a child process, passed in the environment.
const CHILD_PREFIX: &str = "CELLFLOW_TEST_SHM_PREFIX";
const CHILD_INSTANCE: &str = "CELLFLOW_TEST_SHM_INSTANCE";
const CHILD_FIRST: &str = "CELLFLOW_TEST_SHM_FIRST";

fn spawn_sender(domain: &ShmDomain, instance: &InstanceId, first: u64) -> Child {
    Command::new(std::env::current_exe().expect("test binary"))
        .args(["--exact", "child_sender", "--ignored", "--nocapture", "--test-threads=1"])
        .env(CHILD_PREFIX, domain.prefix())
        .env(CHILD_INSTANCE, instance.as_str())
        .env(CHILD_FIRST, first.to_string())
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("a child process")
}

fn frame_spec() -> EdgeSpec {
    EdgeSpec::new(2, QueuePolicy::DropOldest).max_message_len(8 << 20)
}

/// Not a test: the body of a child process that sends 6 MiB frames until it is killed (or for
/// 60 s, so that a child whose parent died does not live on).
#[test]
#[ignore = "runs only as a child process of the cross-process tests"]
fn child_sender() {
    let (Ok(prefix), Ok(instance), Ok(first)) =
        (std::env::var(CHILD_PREFIX), std::env::var(CHILD_INSTANCE), std::env::var(CHILD_FIRST))
    else {
        return;
    };
    let domain = ShmDomain::new(&prefix).expect("prefix");
    let participant = domain.join(&InstanceId::parse(&instance).expect("instance"), "camera").expect("node");
    let tx = participant.sender("camera.rgb-viewer.rgb", frame_spec()).expect("sender");
    let stop = StopSignal::new();
    let started = Instant::now();
    let mut sequence: u64 = first.parse().expect("a number");
    while started.elapsed() < Duration::from_secs(60) {
        let image = frame(sequence);
        let mut loan = tx.loan(image.layout().expect("layout").total_len()).expect("a sample");
        image
            .build_in(loan.bytes_mut(), |pixels| {
                pixels.iter_mut().enumerate().for_each(|(k, p)| *p = pixel(sequence, k))
            })
            .expect("fits");
        loan.send(&stop).expect("sent");
        sequence += 1;
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn receive_frames(rx: &mut cellflow_engine::shm::ShmReceiver, count: usize) -> Vec<u64> {
    (0..count).map(|_| check_frame(&rx.recv_timeout(PATIENCE).expect("a frame from the child"))).collect()
}

#[test]
fn a_sender_killed_with_sigkill_is_cleaned_up_and_a_fresh_one_works() {
    let domain = unique_domain("kill");
    let instance = InstanceId::generate("kill9");
    let participant = domain.join(&instance, "viewer").expect("node");
    let mut rx = participant.receiver("camera.rgb-viewer.rgb", frame_spec()).expect("receiver");

    let mut child = spawn_sender(&domain, &instance, 0);
    let first = receive_frames(&mut rx, 5);
    assert!(first.windows(2).all(|w| w[0] < w[1]), "in order: {first:?}");
    child.kill().expect("SIGKILL");
    child.wait().expect("reaped");
    // Messages already queued may still come; then nothing, and no error either: a gap.
    let quiet_since = loop {
        match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(message) => {
                check_frame(&message);
            }
            Err(ShmRecvError::Empty) => break Instant::now(),
            Err(e) => panic!("a crashed sender must look like a gap, got {e}"),
        }
    };
    assert!(quiet_since.elapsed() < PATIENCE);
    let cleanup = domain.cleanup_stale();
    assert!(cleanup.removed >= 1, "the killed child's node is dead and removed: {cleanup:?}");

    let mut fresh = spawn_sender(&domain, &instance, 1000);
    let again = receive_frames(&mut rx, 3);
    assert!(again.iter().all(|&s| s >= 1000), "frames of the fresh sender: {again:?}");
    assert_eq!(rx.counters().producer_restarts(), 1);
    fresh.kill().expect("SIGKILL");
    fresh.wait().expect("reaped");

    drop(rx);
    drop(participant);
    domain.cleanup_stale();
    assert_eq!(leftover_files(&domain), Vec::<String>::new(), "nothing of the run is left in /dev/shm");
}
