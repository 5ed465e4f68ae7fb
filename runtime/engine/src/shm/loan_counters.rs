//! How the messages a shared-memory sender sent got into shared memory: built in a loaned
//! sample (no copy) or copied from process memory. Kept apart from [`super::ShmEdgeCounters`]
//! (what was sent, dropped, received): this is about the producer's side only.

use std::sync::atomic::{AtomicU64, Ordering};

/// Which way one message went into its sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum SendPath {
    /// The producer built the message in the loaned sample.
    Loaned,
    /// The message existed in process memory and was copied into the sample.
    Copied,
}

/// Loaned and copied sends of one shared-memory sender, readable from any thread.
#[derive(Debug, Default)]
pub struct LoanCounters {
    loaned: AtomicU64,
    copied: AtomicU64,
}

impl LoanCounters {
    /// Messages built directly in a loaned sample: they crossed without a copy.
    pub fn loaned(&self) -> u64 {
        self.loaned.load(Ordering::Relaxed)
    }

    /// Messages copied into a sample from process memory (one copy each).
    pub fn copied(&self) -> u64 {
        self.copied.load(Ordering::Relaxed)
    }

    pub(super) fn count(&self, path: SendPath) {
        let counter = match path {
            SendPath::Loaned => &self.loaned,
            SendPath::Copied => &self.copied,
        };
        counter.fetch_add(1, Ordering::Relaxed);
    }
}
