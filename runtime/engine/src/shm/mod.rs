//! Shared-memory edges between OS processes, on iceoryx2 (0.10) publish-subscribe services
//! with `[u8]` slice payloads.
//!
//! ```text
//! ShmDomain::new(prefix)?.join(&instance, "process")?   -> ShmParticipant (one iceoryx2 node)
//! participant.sender(edge, spec)?   -> ShmSender    loan(len) -> ShmLoan -> bytes_mut() -> send()
//!                                                    loan_sample(len) -> ShmSample (owned) -> send_sample()
//! participant.receiver(edge, spec)? -> ShmReceiver  recv_timeout() -> MessageBuf (in place)
//! ```
//!
//! A key design decision: a message crosses a process boundary **without a copy**. The producer
//! builds it directly in a loaned sample ([`ShmSender::send_built`] writes the envelope, the section
//! table and the sections where [`cellflow_schemas::MessageLayout`] puts them); the consumer
//! wraps the received sample as a [`cellflow_schemas::Storage`], so it becomes a
//! [`MessageBuf`](cellflow_schemas::MessageBuf) and operators read the same borrowed views as
//! in-process. The sample goes back to the producer's pool when the last clone of that
//! `MessageBuf` is dropped. This needs a `Send + Sync` sample: the edges use iceoryx2's
//! thread-safe IPC service variant ([`ShmService`]). In a graph, the producer's operator builds
//! the message in such a sample through the output allocation hook (`Outputs::loan`): the
//! sender is an outlet of the producer's output ([`bridge::ShmOutlet`]) and lives in the
//! producing node's thread, which the thread-safe variant allows (plain `ipc` ports are
//! neither `Send` nor `Sync`). Each sender counts its loaned and copied sends ([`LoanCounters`]).
//!
//! Queue semantics match the in-process edge ([`crate::executor::edge`](mod@crate::executor::edge)), see [`EdgeSpec`]:
//!
//! - **drop-oldest** ↔ a subscriber buffer of `depth` samples with iceoryx2's *safe overflow*:
//!   a slow subscriber keeps the `depth` newest messages, the publisher never waits, and the
//!   overwritten samples return to the pool. The receiver sees the loss as a gap in the
//!   per-edge sequence number (carried in the iceoryx2 user header) and counts it as dropped.
//! - **block** ↔ no overflow and a *retry until delivered* back-pressure: a publisher facing a
//!   full subscriber buffer retries (spinning briefly, then sleeping 50 µs between tries) until
//!   the subscriber takes a message or the interrupt signal passed to `send` is raised.
//!
//! Instances are isolated by name: every service is called `cellflow/<instance>/<edge>`, where
//! the [`InstanceId`] is made fresh for each run of a graph, so two graphs, or two runs of one,
//! never open each other's services. Files go under a configurable prefix ([`ShmDomain`]); on
//! [`ShmDomain::join`] the resources of dead iceoryx2 nodes (a SIGKILLed process) in that
//! domain are removed first.
//!
//! Waking: the publisher notifies a companion iceoryx2 event service after each send; a
//! receiver with nothing queued sleeps on that event's listener (a Unix datagram socket), so an
//! idle edge costs no CPU. A sender that goes away cleanly sends an end-of-stream event; a
//! crashed one does not, so its consumer sees a gap and, after a restart, messages again.

pub mod bridge;
mod counters;
mod domain;
mod edge_services;
mod loan_counters;
mod receiver;
mod sender;

pub use counters::ShmEdgeCounters;
pub use domain::{
    DEFAULT_PREFIX, InstanceId, InstanceIdError, ShmDomain, ShmDomainError, ShmJoinError, ShmParticipant, StaleCleanup,
};
pub use edge_services::ShmOpenError;
pub use loan_counters::LoanCounters;
pub use receiver::{ShmReceiver, ShmRecvError};
pub use sender::{ShmLoan, ShmSample, ShmSendError, ShmSender};

use cellflow_api::QueuePolicy;

/// The iceoryx2 service variant of every edge: IPC, with thread-safe ports and samples, so a
/// received sample can live inside a `MessageBuf` that any thread may hold, and a sender (with
/// the samples it lends) can move into the producing node's thread.
pub type ShmService = iceoryx2::service::ipc_threadsafe::Service;

/// How many messages a consumer may hold on to beyond its queue depth (an operator keeping the
/// latest frame, a message being processed while the next one is taken). A receiver that holds
/// more gets [`ShmRecvError::TooManyHeld`] until it lets some go.
pub const HELD_SLACK: usize = 4;

/// The largest message an edge carries unless told otherwise: a 4K RGB-D frame fits.
pub const DEFAULT_MAX_MESSAGE_LEN: usize = 64 << 20;

/// Queue depth and policy of one edge, exactly as the in-process edge reads them from the
/// input port, plus the largest message the edge carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EdgeSpec {
    /// Messages the consumer's queue holds (at least 1).
    pub depth: usize,
    pub policy: QueuePolicy,
    /// Largest message in bytes; a larger one is refused with [`ShmSendError::Loan`].
    ///
    /// Why a fixed bound: with iceoryx2's growing segments a receiver maps a new segment only
    /// when it first reads from it, so messages in a segment of a sender that ends before that
    /// are lost. A fixed segment is mapped when the receiver connects. It costs address space,
    /// not memory: the segment is a sparse tmpfs file, and only the samples in use are touched.
    pub max_message_len: usize,
    /// How long a receiver with nothing queued polls before it sleeps on the wake-up event
    /// (default zero: it sleeps at once). Polling trades one core for the wake-up of a parked
    /// thread on an idle CPU, tens of microseconds on a virtual machine; see docs/benchmarks.md.
    pub spin: std::time::Duration,
}

impl EdgeSpec {
    pub fn new(depth: usize, policy: QueuePolicy) -> EdgeSpec {
        EdgeSpec {
            depth: depth.max(1),
            policy,
            max_message_len: DEFAULT_MAX_MESSAGE_LEN,
            spin: std::time::Duration::ZERO,
        }
    }

    pub fn spin(mut self, spin: std::time::Duration) -> EdgeSpec {
        self.spin = spin;
        self
    }

    pub fn max_message_len(mut self, bytes: usize) -> EdgeSpec {
        self.max_message_len = bytes.max(64);
        self
    }
}

/// Event ids on an edge's companion event service.
mod event_ids {
    /// A message was sent.
    pub const DATA: usize = 1;
    /// The sender ended cleanly; nothing more comes unless it is started again.
    pub const END: usize = 2;
    /// iceoryx2 found the sender's node dead (raised by dead-node cleanup).
    pub const SENDER_DEAD: usize = 3;
    /// Handshake: a sender has been created and wants to be connected.
    pub const HELLO: usize = 4;
    /// Handshake: the receiver has connected to every sender there is.
    pub const CONNECTED: usize = 5;
    pub const MAX: usize = 5;
}
