//! The consuming end of a shared-memory edge: received samples become [`MessageBuf`]s that
//! point into shared memory.

use std::sync::Arc;
use std::time::{Duration, Instant};

use cellflow_api::MessageBuf;
use cellflow_schemas::Storage;
use std::sync::atomic::{AtomicBool, Ordering};

use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::ReceiveError;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::{EventId, FileDescriptorBased, PortFactory};
use iceoryx2::sample::Sample;

use super::counters::ShmEdgeCounters;
use super::domain::ShmParticipant;
use super::edge_services::{EdgeServices, SequenceHeader, ShmOpenError};
use super::{EdgeSpec, HELD_SLACK, ShmService, event_ids};

/// Why [`ShmReceiver::recv_timeout`] returned no message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ShmRecvError {
    /// Nothing arrived within the timeout.
    #[error("no message within the timeout")]
    Empty,
    /// The sender ended cleanly and everything it sent has been taken: nothing more comes.
    #[error("the sender of this edge has ended")]
    Closed,
    /// The consumer holds as many messages of this edge as it may (queue depth plus
    /// [`HELD_SLACK`]); the next one is taken once it drops one of them.
    #[error("{held} messages of this edge are still held; drop one to receive the next")]
    TooManyHeld { held: usize },
    #[error("iceoryx2 could not receive: {0}")]
    Transport(String),
}

/// A received sample as the storage of a [`MessageBuf`]: the bytes stay in shared memory and
/// the sample goes back to the sender's pool when the last clone of the message is dropped.
///
/// The payload's address and length are read once, on arrival: iceoryx2's slice accessor takes
/// the subscriber's lock on every call, and views call `bytes()` often.
struct SampleStorage {
    payload: *const u8,
    len: usize,
    /// Owns the chunk `payload` points into; only its `Drop` (which needs `&mut`) touches it.
    _sample: Sample<ShmService, [u8], SequenceHeader>,
}

impl SampleStorage {
    fn new(sample: Sample<ShmService, [u8], SequenceHeader>) -> SampleStorage {
        let payload = sample.payload();
        SampleStorage { payload: payload.as_ptr(), len: payload.len(), _sample: sample }
    }
}

// SAFETY: the sample of the thread-safe service variant is `Send` (iceoryx2 implements it, its
// shared state is mutex-protected). Sharing `&SampleStorage` only shares `bytes()`, a read of a
// chunk that no one writes while it is received: the sender loans a chunk again only after every
// receiver has released it, which happens when `_sample` is dropped.
unsafe impl Send for SampleStorage {}
unsafe impl Sync for SampleStorage {}

impl Storage for SampleStorage {
    fn bytes(&self) -> &[u8] {
        // SAFETY: `payload..payload+len` is the chunk `_sample` keeps alive (see above).
        unsafe { std::slice::from_raw_parts(self.payload, self.len) }
    }
}

/// The consuming end of one shared-memory edge. One receiver per edge.
pub struct ShmReceiver {
    edge: String,
    subscriber: Arc<Subscriber<ShmService, [u8], SequenceHeader>>,
    listener: Listener<ShmService>,
    /// The listener's socket, polled to sleep until a wake-up (see `sleep_until_woken`).
    wake_fd: i32,
    services: EdgeServices,
    keeper: Option<ConnectionKeeper>,
    /// The sender of the last message, and that message's sequence number.
    last: Option<(UniquePublisherId, u64)>,
    sender_ended: bool,
    spin: Duration,
    counters: Arc<ShmEdgeCounters>,
}

impl ShmParticipant {
    /// Opens (or creates) edge `edge` and its consuming end, with a queue of `spec.depth`.
    pub fn receiver(&self, edge: &str, spec: EdgeSpec) -> Result<ShmReceiver, ShmOpenError> {
        let services = EdgeServices::open(self, edge, &spec)?;
        let port_error = |what, e: String| ShmOpenError::Port { edge: edge.to_string(), what, reason: e };
        let subscriber = Arc::new(
            services
                .data
                .subscriber_builder()
                .buffer_size(spec.depth)
                .create()
                .map_err(|e| port_error("subscriber", e.to_string()))?,
        );
        let listener = services.wake.listener_builder().create().map_err(|e| port_error("listener", e.to_string()))?;
        // SAFETY: only polled, never closed here; the descriptor lives as long as the listener.
        let wake_fd = unsafe { listener.file_descriptor().native_handle() };
        let hellos = services
            .handshake
            .listener_builder()
            .create()
            .map_err(|e| port_error("handshake listener", e.to_string()))?;
        let answers = services
            .handshake
            .notifier_builder()
            .create()
            .map_err(|e| port_error("handshake notifier", e.to_string()))?;
        let keeper = ConnectionKeeper::spawn(edge, subscriber.clone(), hellos, answers)
            .map_err(|e| port_error("connection keeper thread", e.to_string()))?;
        Ok(ShmReceiver {
            edge: edge.to_string(),
            subscriber,
            listener,
            wake_fd,
            services,
            keeper: Some(keeper),
            last: None,
            sender_ended: false,
            spin: spec.spin,
            counters: Arc::default(),
        })
    }
}

impl ShmReceiver {
    pub fn edge(&self) -> &str {
        &self.edge
    }

    pub fn counters(&self) -> &Arc<ShmEdgeCounters> {
        &self.counters
    }

    /// Senders connected now (a dead one counts until its node is cleaned up).
    pub fn senders(&self) -> usize {
        self.services.data.dynamic_config().number_of_publishers()
    }

    /// Takes the next queued message without waiting.
    pub fn try_recv(&mut self) -> Result<MessageBuf, ShmRecvError> {
        self.drain_events()?;
        match self.take()? {
            Some(message) => Ok(message),
            None if self.sender_ended => Err(ShmRecvError::Closed),
            None => Err(ShmRecvError::Empty),
        }
    }

    /// Waits up to `timeout` for the next message. Queued messages are always handed out
    /// before [`ShmRecvError::Closed`] is reported.
    pub fn recv_timeout(&mut self, timeout: Duration) -> Result<MessageBuf, ShmRecvError> {
        let deadline = Instant::now() + timeout;
        loop {
            // Woken (or called) with a message queued: hand it out at once. The wake-up events
            // that announced it are drained on the next call, off the message's way in: after a
            // large payload was written every system call costs several microseconds, and
            // draining them first took three (docs/benchmarks.md, cross-process edges).
            if let Some(message) = self.take()? {
                return Ok(message);
            }
            // Drain, look again, then sleep: a message sent after the drain raises a new
            // wake-up; one sent before it is found by the second look.
            self.drain_events()?;
            if let Some(message) = self.take()? {
                return Ok(message);
            }
            if self.sender_ended {
                // The end event overtakes nothing: it is raised after the last message was
                // queued, and the queue was looked at after the event was drained.
                return Err(ShmRecvError::Closed);
            }
            let remaining = deadline.saturating_duration_since(Instant::now());
            if remaining.is_zero() {
                return Err(ShmRecvError::Empty);
            }
            if !self.spin.is_zero() && self.poll_until(Instant::now() + self.spin.min(remaining)) {
                continue;
            }
            self.sleep_until_woken(remaining)?;
        }
    }

    /// Sleeps until the wake-up socket is readable or `timeout` has passed, without reading it
    /// (one `poll(2)`; iceoryx2's own timed wait adds `fcntl` and `setsockopt` calls around its
    /// receive and reads the socket empty before it returns).
    fn sleep_until_woken(&self, timeout: Duration) -> Result<(), ShmRecvError> {
        let millis = i32::try_from(timeout.as_nanos().div_ceil(1_000_000)).unwrap_or(i32::MAX);
        let mut socket = libc::pollfd { fd: self.wake_fd, events: libc::POLLIN, revents: 0 };
        // SAFETY: one valid `pollfd`; `wake_fd` stays open as long as `self.listener` lives.
        let polled = unsafe { libc::poll(&mut socket, 1, millis) };
        if polled < 0 {
            let error = std::io::Error::last_os_error();
            if error.kind() != std::io::ErrorKind::Interrupted {
                return Err(ShmRecvError::Transport(format!("waiting on the wake-up event: {error}")));
            }
        }
        Ok(())
    }

    /// Polls the queue until `until`; `true` as soon as something is there (see [`EdgeSpec::spin`]).
    fn poll_until(&self, until: Instant) -> bool {
        loop {
            if self.subscriber.has_samples().unwrap_or(false) {
                return true;
            }
            if Instant::now() >= until {
                return false;
            }
            std::hint::spin_loop();
        }
    }

    /// Takes the wake-up events that have arrived, without waiting, and notes an end of stream.
    fn drain_events(&mut self) -> Result<(), ShmRecvError> {
        let mut ended = false;
        let mut data = false;
        let on_event = |activation: iceoryx2::prelude::EventActivation| match activation.id.as_value() {
            event_ids::END => ended = true,
            event_ids::DATA => data = true,
            _ => {}
        };
        self.listener
            .try_wait(on_event)
            .map_err(|e| ShmRecvError::Transport(format!("waiting on the wake-up event: {e:?}")))?;
        if data {
            // A new sender (a restarted process) after an end: the stream goes on.
            self.sender_ended = false;
        }
        if ended {
            self.sender_ended = true;
        }
        Ok(())
    }

    fn take(&mut self) -> Result<Option<MessageBuf>, ShmRecvError> {
        let sample = match self.subscriber.receive() {
            Ok(Some(sample)) => sample,
            Ok(None) => return Ok(None),
            Err(ReceiveError::ExceedsMaxBorrows) => {
                return Err(ShmRecvError::TooManyHeld { held: self.subscriber.buffer_size() + HELD_SLACK });
            }
            Err(e) => return Err(ShmRecvError::Transport(e.to_string())),
        };
        let origin = sample.origin();
        let sequence = *sample.user_header();
        // Gaps in the sequence are messages that never arrived: overwritten under drop-oldest,
        // or sent while this end was not connected. A new origin is a new sender process,
        // whose numbering starts at 0 again.
        let missed = match self.last {
            Some((last_origin, last_sequence)) if last_origin == origin => sequence.saturating_sub(last_sequence + 1),
            Some(_) => {
                ShmEdgeCounters::add(&self.counters.producer_restarts, 1);
                // A new sender process: an end heard from its predecessor no longer holds.
                self.sender_ended = false;
                sequence
            }
            None => sequence,
        };
        ShmEdgeCounters::add(&self.counters.dropped, missed);
        ShmEdgeCounters::add(&self.counters.received, 1);
        self.last = Some((origin, sequence));
        Ok(Some(MessageBuf::from_storage(Arc::new(SampleStorage::new(sample)))))
    }
}

impl Drop for ShmReceiver {
    fn drop(&mut self) {
        if let Some(keeper) = self.keeper.take() {
            keeper.stop();
        }
    }
}

/// How often the connection keeper looks at its stop flag while no sender says hello.
const KEEPER_POLL: Duration = Duration::from_millis(50);

/// A thread that connects the subscriber to every new sender as soon as it says hello, and
/// answers `CONNECTED`, whatever the consumer is busy with (see `edge_services` for why).
struct ConnectionKeeper {
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<()>,
}

impl ConnectionKeeper {
    fn spawn(
        edge: &str,
        subscriber: Arc<Subscriber<ShmService, [u8], SequenceHeader>>,
        hellos: Listener<ShmService>,
        answers: Notifier<ShmService>,
    ) -> std::io::Result<ConnectionKeeper> {
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let stop = stop.clone();
            std::thread::Builder::new().name(format!("cf:shm:{edge}")).spawn(move || {
                // A sender created before this receiver said hello to nobody: connect and answer now.
                let mut hello = true;
                while !stop.load(Ordering::Acquire) {
                    if hello {
                        // A failed update is retried at the next hello or receive.
                        let _ = subscriber.update_connections();
                        let _ = answers.notify_with_custom_event_id(EventId::new(event_ids::CONNECTED));
                    }
                    hello = false;
                    let waited = hellos
                        .timed_wait(|activation| hello |= activation.id.as_value() == event_ids::HELLO, KEEPER_POLL);
                    if waited.is_err() {
                        std::thread::sleep(KEEPER_POLL);
                    }
                }
            })?
        };
        Ok(ConnectionKeeper { stop, thread })
    }

    fn stop(self) {
        self.stop.store(true, Ordering::Release);
        let _ = self.thread.join();
    }
}
