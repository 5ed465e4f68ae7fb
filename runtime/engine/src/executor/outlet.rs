//! Edges that leave the executor's process: an [`Outlet`] is attached to one node output
//! ([`crate::executor::Executor::outlet`]) and the producing node's own thread hands it every
//! message of that output, so there is no bridge thread and no in-process queue in between.
//!
//! Why in the producer's thread: the output allocation hook (`Outputs::loan`) must return the
//! outlet's own memory (a loaned shared-memory sample) for the operator to build the message
//! in, and sending it must publish that very sample. A bridge node behind an in-process queue
//! would only ever see a finished `MessageBuf` and would have to copy it. It also makes a
//! blocked send across the boundary part of the producer's send, so the executor's two-step
//! stop interrupts it exactly as it interrupts a blocked in-process send.
//!
//! The executor knows nothing of the transport: the shared-memory outlet lives in
//! [`crate::shm::bridge`].

use std::sync::Arc;

use cellflow_api::{LentMemory, MessageBuf};
use serde::Serialize;

use crate::stop_signal::StopSignal;

/// Why an outlet did not take a message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OutletError {
    /// A blocked send was cut off by the interrupt signal (the graph is stopping).
    #[error("interrupted by a stop while waiting for queue space")]
    Interrupted,
    /// The transport refused the message; the reason is the transport's.
    #[error("{0}")]
    Failed(String),
}

/// The producing end of one edge to another process, driven by the producing node's thread.
pub trait Outlet: Send {
    /// The edge's name (`FROM.OUTPUT-TO.INPUT`).
    fn edge(&self) -> &str;

    /// Memory of the transport for one message of exactly `len` bytes.
    fn loan(&self, len: usize) -> Result<Box<dyn LentMemory>, OutletError>;

    /// Sends a message built in `memory`: without a copy when this outlet lent it, as a copy
    /// of its bytes otherwise. Waits for queue space under `block` until `interrupt` is raised.
    fn send_lent(&self, memory: Box<dyn LentMemory>, interrupt: &StopSignal) -> Result<(), OutletError>;

    /// Sends a copy of a message that exists in process memory.
    fn send_copy(&self, bytes: &[u8], interrupt: &StopSignal) -> Result<(), OutletError>;

    /// Live counters, read by the status view from any thread.
    fn counters(&self) -> Arc<dyn OutletCounters>;

    /// The producing node has ended. `end_of_stream`: it finished (the consumer's input closes,
    /// as in-process); otherwise it was stopped or crashed, and the consumer sees a gap.
    fn close(self: Box<Self>, end_of_stream: bool);
}

/// An observer of one node output that sees every message it sends, on the producer's thread
/// (a recorder). It must not block for long: a slow tap slows the producer.
pub trait Tap: Send {
    fn offer(&self, message: &MessageBuf);
}

/// The counters of one outlet, readable from any thread.
pub trait OutletCounters: Send + Sync {
    fn counts(&self) -> OutletCounts;
}

/// What an outlet has done so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct OutletCounts {
    /// Messages handed to the transport.
    pub sent: u64,
    /// Messages no consumer received (sent while none was connected, or cut off by a stop).
    pub dropped: u64,
    /// Messages the operator built in the transport's memory: they crossed without a copy.
    pub loaned: u64,
    /// Messages copied into the transport's memory from process memory.
    pub copied: u64,
}
