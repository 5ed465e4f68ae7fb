//! The producing end of a shared-memory edge: loan a sample, build the message in it, send.

use std::any::Any;
use std::mem::MaybeUninit;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use cellflow_api::{LentMemory, MessageBuf, QueuePolicy};
use cellflow_schemas::MessageLayout;
use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::{BackpressureAction, BackpressureInfo, SendError};
use iceoryx2::prelude::{AllocationStrategy, EventId, PortFactory};
use iceoryx2::sample_mut_uninit::SampleMutUninit;

use super::counters::ShmEdgeCounters;
use super::domain::ShmParticipant;
use super::edge_services::{EdgeServices, SequenceHeader, ShmOpenError};
use super::loan_counters::{LoanCounters, SendPath};
use super::{EdgeSpec, ShmService, event_ids};
use crate::stop_signal::StopSignal;

/// Retries of a blocked send that only spin before the sender starts sleeping between tries.
const SPIN_RETRIES: u64 = 200;
/// Sleep between tries of a blocked send once spinning is over.
const BLOCKED_RETRY_SLEEP: Duration = Duration::from_micros(50);
/// How long one wait for the receiver's handshake answer lasts before the sender looks again.
const HANDSHAKE_POLL: Duration = Duration::from_millis(5);
/// How often a sender still waiting for an answer says hello again.
const HELLO_REPEAT: Duration = Duration::from_millis(100);
/// How long an ending sender waits for a receiver that has not connected yet.
const END_LINGER: Duration = Duration::from_secs(1);

/// Why a message was not sent.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ShmSendError {
    /// Under `block`, the consumer's queue stayed full (or no consumer was connected) until the
    /// interrupt signal was raised; the message was discarded.
    #[error("interrupted by a stop while waiting for queue space")]
    Interrupted,
    /// No sample could be loaned: every sample of the pool is queued or held by consumers, or
    /// the message is larger than shared memory can map.
    #[error("no shared-memory sample of {len} B available: {reason}")]
    Loan { len: usize, reason: String },
    #[error("iceoryx2 could not deliver the message: {0}")]
    Transport(String),
}

/// Tells the samples of one sender from those of another (see [`ShmSample::sender_id`]).
static NEXT_SENDER_ID: AtomicU64 = AtomicU64::new(0);

type UninitSample = SampleMutUninit<ShmService, [MaybeUninit<u8>], SequenceHeader>;

/// The producing end of one shared-memory edge. One sender per edge.
///
/// `Send + Sync` (the thread-safe service variant, see [`ShmService`]): the executor moves it
/// into the producing node's thread, and an [`ShmSample`] loaned from it may be held there.
pub struct ShmSender {
    id: u64,
    edge: String,
    publisher: Publisher<ShmService, [u8], SequenceHeader>,
    notifier: Notifier<ShmService>,
    /// Handshake: says hello on creation, hears the receiver's `CONNECTED`.
    hello: Notifier<ShmService>,
    answers: Listener<ShmService>,
    connected: AtomicBool,
    /// Whether dropping this sender ends the stream (see [`ShmSender::set_end_on_drop`]).
    end_on_drop: bool,
    services: EdgeServices,
    policy: QueuePolicy,
    next_sequence: AtomicU64,
    /// The interrupt of the send in progress, read by the back-pressure handler.
    interrupt: Arc<Mutex<Option<StopSignal>>>,
    counters: Arc<ShmEdgeCounters>,
    loans: Arc<LoanCounters>,
}

impl ShmParticipant {
    /// Opens (or creates) edge `edge` and its producing end.
    pub fn sender(&self, edge: &str, spec: EdgeSpec) -> Result<ShmSender, ShmOpenError> {
        let services = EdgeServices::open(self, edge, &spec)?;
        let interrupt: Arc<Mutex<Option<StopSignal>>> = Arc::default();
        let mut builder = services
            .data
            .publisher_builder()
            .initial_max_slice_len(spec.max_message_len)
            // A fixed segment, see `EdgeSpec::max_message_len` for why.
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(2);
        builder = match spec.policy {
            QueuePolicy::DropOldest => builder.backpressure_strategy(BackpressureStrategy::DiscardData),
            QueuePolicy::Block => {
                let interrupt = interrupt.clone();
                builder
                    .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
                    .set_backpressure_handler(move |info: &BackpressureInfo| blocked_send_step(&interrupt, info))
            }
        };
        let port_error = |what, e: String| ShmOpenError::Port { edge: edge.to_string(), what, reason: e };
        let publisher = builder.create().map_err(|e| port_error("publisher", e.to_string()))?;
        let notifier = services.wake.notifier_builder().create().map_err(|e| port_error("notifier", e.to_string()))?;
        let answers = services
            .handshake
            .listener_builder()
            .create()
            .map_err(|e| port_error("handshake listener", e.to_string()))?;
        let hello = services
            .handshake
            .notifier_builder()
            .create()
            .map_err(|e| port_error("handshake notifier", e.to_string()))?;
        // The publisher exists now, so a receiver that hears this can connect to it.
        let _ = hello.notify_with_custom_event_id(EventId::new(event_ids::HELLO));
        Ok(ShmSender {
            id: NEXT_SENDER_ID.fetch_add(1, Ordering::Relaxed),
            edge: edge.to_string(),
            publisher,
            notifier,
            hello,
            answers,
            connected: AtomicBool::new(false),
            end_on_drop: true,
            services,
            policy: spec.policy,
            next_sequence: AtomicU64::new(0),
            interrupt,
            counters: Arc::default(),
            loans: Arc::default(),
        })
    }
}

/// One round of a blocked delivery (policy `block`, the consumer's queue is full): give up once
/// the interrupt is raised, otherwise spin a little, then sleep between tries.
fn blocked_send_step(interrupt: &Mutex<Option<StopSignal>>, info: &BackpressureInfo) -> BackpressureAction {
    let raised = interrupt.lock().map(|slot| slot.as_ref().is_some_and(StopSignal::is_raised)).unwrap_or(true);
    if raised {
        return BackpressureAction::DiscardDataAndFail;
    }
    if info.retries < SPIN_RETRIES {
        std::thread::yield_now();
    } else {
        std::thread::sleep(BLOCKED_RETRY_SLEEP);
    }
    BackpressureAction::Retry
}

impl ShmSender {
    pub fn edge(&self) -> &str {
        &self.edge
    }

    pub fn policy(&self) -> QueuePolicy {
        self.policy
    }

    pub fn counters(&self) -> &Arc<ShmEdgeCounters> {
        &self.counters
    }

    /// How many sends were built in a loaned sample and how many were copies.
    pub fn loan_counters(&self) -> &Arc<LoanCounters> {
        &self.loans
    }

    /// Whether dropping this sender tells the receiver that the stream has ended (the default)
    /// or nothing at all. A process that goes down to be restarted should say nothing: its
    /// consumer then sees a gap, and messages again from the next life.
    pub fn set_end_on_drop(&mut self, end: bool) {
        self.end_on_drop = end;
    }

    /// Ends the stream: the receiver hands out what is queued, then reports that nothing more comes.
    pub fn finish(mut self) {
        self.end_on_drop = true;
    }

    /// Consumers connected now (a dead one counts until its node is cleaned up).
    pub fn consumers(&self) -> usize {
        self.services.data.dynamic_config().number_of_subscribers()
    }

    /// Loans a sample of exactly `len` bytes for one message.
    pub fn loan(&self, len: usize) -> Result<ShmLoan<'_>, ShmSendError> {
        Ok(ShmLoan { sender: self, sample: self.loan_uninit(len)? })
    }

    /// Loans a sample of exactly `len` bytes that does not borrow the sender, so that it can
    /// travel as an operator's [`cellflow_api::OutputBuffer`]; send it with [`ShmSender::send_sample`].
    pub fn loan_sample(&self, len: usize) -> Result<ShmSample, ShmSendError> {
        Ok(ShmSample::new(self.id, self.loan_uninit(len)?))
    }

    /// Sends a sample loaned from this sender, without a copy. A sample of another sender
    /// (another edge) cannot be published here: its bytes are copied into a sample of this one.
    pub fn send_sample(&self, sample: ShmSample, interrupt: &StopSignal) -> Result<(), ShmSendError> {
        if sample.sender_id != self.id {
            return self.send_copy_of(sample.bytes(), interrupt);
        }
        self.deliver(sample.sample, interrupt, SendPath::Loaned)
    }

    fn loan_uninit(&self, len: usize) -> Result<UninitSample, ShmSendError> {
        self.publisher.loan_slice_uninit(len).map_err(|e| ShmSendError::Loan { len, reason: e.to_string() })
    }

    /// Builds a message of `layout` in a loaned sample (see [`MessageLayout::build_in`]) and sends it.
    pub fn send_built(
        &self,
        layout: &MessageLayout,
        meta: &[u8],
        timestamp_ns: u64,
        fill: impl FnOnce(&MessageLayout, &mut [u8]),
        interrupt: &StopSignal,
    ) -> Result<(), ShmSendError> {
        let mut loan = self.loan(layout.total_len())?;
        layout.build_in(loan.bytes_mut(), meta, timestamp_ns, fill);
        loan.send(interrupt)
    }

    /// Sends a message that already exists in process memory: one copy into the sample. (A
    /// message built for this edge should use [`ShmSender::loan`] or [`ShmSender::send_built`].)
    pub fn send_copy(&self, message: &MessageBuf, interrupt: &StopSignal) -> Result<(), ShmSendError> {
        self.send_copy_of(message.bytes(), interrupt)
    }

    /// [`ShmSender::send_copy`] of a message's bytes.
    pub fn send_copy_of(&self, bytes: &[u8], interrupt: &StopSignal) -> Result<(), ShmSendError> {
        let mut loan = self.loan(bytes.len())?;
        loan.bytes_mut().copy_from_slice(bytes);
        self.deliver(loan.sample, interrupt, SendPath::Copied)
    }

    /// True once a receiver has said it is connected to this sender.
    pub fn is_connected(&self) -> bool {
        if !self.connected.load(Ordering::Acquire) {
            self.hear_answers(Duration::ZERO);
        }
        self.connected.load(Ordering::Acquire)
    }

    /// Waits until a receiver is connected to this sender; `false` if `keep_waiting` said stop
    /// first. Says hello again now and then, in case the receiver started after the first one.
    fn wait_until_connected(&self, mut keep_waiting: impl FnMut() -> bool) -> bool {
        let mut since_hello = Duration::ZERO;
        while !self.is_connected() {
            if !keep_waiting() {
                return false;
            }
            self.hear_answers(HANDSHAKE_POLL);
            since_hello += HANDSHAKE_POLL;
            if since_hello >= HELLO_REPEAT {
                let _ = self.hello.notify_with_custom_event_id(EventId::new(event_ids::HELLO));
                since_hello = Duration::ZERO;
            }
        }
        true
    }

    fn hear_answers(&self, timeout: Duration) {
        let mut connected = false;
        let on_event = |activation: iceoryx2::prelude::EventActivation| {
            connected |= activation.id.as_value() == event_ids::CONNECTED
        };
        let _ = if timeout.is_zero() {
            self.answers.try_wait(on_event)
        } else {
            self.answers.timed_wait(on_event, timeout)
        };
        if connected {
            self.connected.store(true, Ordering::Release);
        }
    }

    fn deliver(&self, sample: UninitSample, interrupt: &StopSignal, path: SendPath) -> Result<(), ShmSendError> {
        // `block` promises that nothing is lost: a message for a receiver not yet connected would be.
        if self.policy == QueuePolicy::Block && !self.wait_until_connected(|| !interrupt.is_raised()) {
            return Err(ShmSendError::Interrupted);
        }
        let mut sample = sample;
        *sample.user_header_mut() = self.next_sequence.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the bytes were written by `ShmLoan::bytes_mut`'s user; see the note there on
        // why shared memory is always initialised.
        let sample = unsafe { sample.assume_init() };
        if let Ok(mut slot) = self.interrupt.lock() {
            *slot = Some(interrupt.clone());
        }
        let delivered = sample.send();
        ShmEdgeCounters::add(&self.counters.sent, 1);
        self.loans.count(path);
        match delivered {
            Ok(0) => ShmEdgeCounters::add(&self.counters.dropped, 1),
            Ok(_) => {}
            Err(SendError::UnableToDeliver) if interrupt.is_raised() => {
                ShmEdgeCounters::add(&self.counters.dropped, 1);
                return Err(ShmSendError::Interrupted);
            }
            Err(e) => return Err(ShmSendError::Transport(e.to_string())),
        }
        // A failed wake-up is not a lost message: the consumer also looks at its queue whenever
        // its wait times out.
        let _ = self.notifier.notify_with_custom_event_id(EventId::new(event_ids::DATA));
        Ok(())
    }
}

impl Drop for ShmSender {
    fn drop(&mut self) {
        if !self.end_on_drop {
            return;
        }
        // Messages sent to a receiver that never connected die with this publisher: give a
        // receiver that exists a moment to connect (it does so on hearing hello), no more.
        if self.counters.sent() > 0 && self.consumers() > 0 {
            let deadline = std::time::Instant::now() + END_LINGER;
            self.wait_until_connected(|| std::time::Instant::now() < deadline);
        }
        let _ = self.notifier.notify_with_custom_event_id(EventId::new(event_ids::END));
    }
}

/// A loaned sample about to become one message. Dropping it unsent returns it to the pool.
pub struct ShmLoan<'a> {
    sender: &'a ShmSender,
    sample: UninitSample,
}

/// The bytes of a loaned sample, to write a message into.
fn sample_bytes_mut(sample: &mut UninitSample) -> &mut [u8] {
    let payload = sample.payload_mut();
    // SAFETY: the payload lies in a shared-memory segment that iceoryx2 mapped from a tmpfs
    // file: the kernel hands out zeroed pages and a reused sample holds the bytes of an
    // earlier message, so every byte is initialised memory, and `MaybeUninit<u8>` has the
    // layout of `u8`. The slice borrows the sample mutably, so nobody else writes it.
    unsafe { std::slice::from_raw_parts_mut(payload.as_mut_ptr().cast::<u8>(), payload.len()) }
}

fn sample_bytes(sample: &UninitSample) -> &[u8] {
    let payload = sample.payload();
    // SAFETY: as in `sample_bytes_mut`; a shared borrow of the sample, so nobody writes it.
    unsafe { std::slice::from_raw_parts(payload.as_ptr().cast::<u8>(), payload.len()) }
}

impl ShmLoan<'_> {
    /// The sample's bytes, to write the message into (8-aligned, exactly the loaned length).
    pub fn bytes_mut(&mut self) -> &mut [u8] {
        sample_bytes_mut(&mut self.sample)
    }

    /// Sends the message. Under `drop-oldest` this never waits; under `block` it waits for queue
    /// space, and for a consumer to be connected at all, until `interrupt` is raised.
    pub fn send(self, interrupt: &StopSignal) -> Result<(), ShmSendError> {
        self.sender.deliver(self.sample, interrupt, SendPath::Loaned)
    }
}

/// A loaned sample that does not borrow its sender ([`ShmSender::loan_sample`]): the memory an
/// operator builds a crossing message in, as [`LentMemory`] inside an
/// [`cellflow_api::OutputBuffer`]. Dropping it unsent returns it to the pool.
pub struct ShmSample {
    /// The sender it was loaned from: only that one may send it.
    sender_id: u64,
    sample: UninitSample,
}

impl ShmSample {
    fn new(sender_id: u64, sample: UninitSample) -> ShmSample {
        ShmSample { sender_id, sample }
    }
}

impl LentMemory for ShmSample {
    fn bytes(&self) -> &[u8] {
        sample_bytes(&self.sample)
    }
    fn bytes_mut(&mut self) -> &mut [u8] {
        sample_bytes_mut(&mut self.sample)
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn into_any(self: Box<Self>) -> Box<dyn Any + Send> {
        self
    }
}
