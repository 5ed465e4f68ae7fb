//! One edge of a running graph: a bounded queue of [`MessageBuf`] from one output to one input,
//! with the input's [`QueuePolicy`].
//!
//! An edge moves the `Arc` of a message, never its bytes; fan-out gives every downstream edge its
//! own clone of the `Arc`. The benchmark (`cellflow bench`) drives exactly this type, so its
//! numbers are the executor's numbers.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use cellflow_api::{MessageBuf, QueuePolicy};
use crossbeam_channel::{Receiver, Select, Sender, TryRecvError, TrySendError};

use crate::stop_signal::StopSignal;

/// Creates an edge holding at most `depth` messages (at least 1).
pub fn edge(depth: usize, policy: QueuePolicy) -> (EdgeSender, EdgeReceiver) {
    let (tx, rx) = crossbeam_channel::bounded(depth.max(1));
    let counters = Arc::new(EdgeCounters::default());
    // drop-oldest: the producer keeps a receiving handle of its own so that it can take the
    // oldest message out of a full queue itself, without waiting for the consumer.
    let oldest = match policy {
        QueuePolicy::DropOldest => Some(rx.clone()),
        QueuePolicy::Block => None,
    };
    (EdgeSender { tx, oldest, policy, counters: counters.clone() }, EdgeReceiver { rx, counters })
}

/// Counters shared by both ends of an edge; the executor's stats read them live.
#[derive(Debug, Default)]
pub struct EdgeCounters {
    sent: AtomicU64,
    dropped: AtomicU64,
    consumer_gone: AtomicBool,
}

impl EdgeCounters {
    /// Messages the producer put into the queue (dropped ones included).
    pub fn sent(&self) -> u64 {
        self.sent.load(Ordering::Relaxed)
    }

    /// Messages discarded by `drop-oldest`, plus messages offered after the consumer had stopped.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// Why [`EdgeSender::send`] did not queue a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EdgeSendError {
    /// The consuming node has ended; the message was discarded (and counted as dropped).
    #[error("the consumer of this edge has stopped")]
    ConsumerGone,
    /// The queue was full under `block` and the interrupt signal was raised while waiting.
    #[error("interrupted by a stop while waiting for queue space")]
    Interrupted,
}

/// The producing end of an edge.
pub struct EdgeSender {
    tx: Sender<MessageBuf>,
    oldest: Option<Receiver<MessageBuf>>,
    policy: QueuePolicy,
    counters: Arc<EdgeCounters>,
}

impl EdgeSender {
    /// Queues `message`. Under `drop-oldest` this never waits: a full queue loses its oldest
    /// message. Under `block` it waits for space, and gives up when `interrupt` is raised.
    pub fn send(&self, message: MessageBuf, interrupt: &StopSignal) -> Result<(), EdgeSendError> {
        if self.counters.consumer_gone.load(Ordering::Acquire) {
            return Err(self.discard_for_gone_consumer());
        }
        let mut message = match self.tx.try_send(message) {
            Ok(()) => return self.count_sent(),
            Err(TrySendError::Disconnected(_)) => return Err(self.discard_for_gone_consumer()),
            Err(TrySendError::Full(message)) => message,
        };
        match &self.oldest {
            Some(oldest) => loop {
                // One producer per edge, so after taking one message out there is room, unless
                // the consumer raced us to it, in which case there is room anyway.
                if oldest.try_recv().is_ok() {
                    self.counters.dropped.fetch_add(1, Ordering::Relaxed);
                }
                match self.tx.try_send(message) {
                    Ok(()) => return self.count_sent(),
                    Err(TrySendError::Disconnected(_)) => return Err(self.discard_for_gone_consumer()),
                    Err(TrySendError::Full(back)) => message = back,
                }
            },
            None => {
                let mut select = Select::new();
                let send_index = select.send(&self.tx);
                select.recv(interrupt.receiver());
                let operation = select.select();
                if operation.index() == send_index {
                    match operation.send(&self.tx, message) {
                        Ok(()) => self.count_sent(),
                        Err(_) => Err(self.discard_for_gone_consumer()),
                    }
                } else {
                    let _ = operation.recv(interrupt.receiver());
                    Err(EdgeSendError::Interrupted)
                }
            }
        }
    }

    pub fn policy(&self) -> QueuePolicy {
        self.policy
    }

    pub fn counters(&self) -> &Arc<EdgeCounters> {
        &self.counters
    }

    /// True once the consuming node has ended.
    pub fn consumer_gone(&self) -> bool {
        self.counters.consumer_gone.load(Ordering::Acquire)
    }

    fn count_sent(&self) -> Result<(), EdgeSendError> {
        self.counters.sent.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    fn discard_for_gone_consumer(&self) -> EdgeSendError {
        self.counters.dropped.fetch_add(1, Ordering::Relaxed);
        // Free what the stopped consumer left behind instead of holding it until we end.
        if let Some(oldest) = &self.oldest {
            while oldest.try_recv().is_ok() {}
        }
        EdgeSendError::ConsumerGone
    }
}

/// Why [`EdgeReceiver::try_recv`] returned no message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EdgeEmpty {
    /// Nothing queued right now.
    Empty,
    /// Nothing queued and the producer has ended: nothing will ever come.
    Closed,
}

/// The consuming end of an edge. Dropping it tells the producer that nobody listens any more.
pub struct EdgeReceiver {
    rx: Receiver<MessageBuf>,
    counters: Arc<EdgeCounters>,
}

impl EdgeReceiver {
    /// Waits for the next message; `None` once the producer has ended and the queue is drained.
    pub fn recv(&self) -> Option<MessageBuf> {
        self.rx.recv().ok()
    }

    pub fn try_recv(&self) -> Result<MessageBuf, EdgeEmpty> {
        self.rx.try_recv().map_err(|e| match e {
            TryRecvError::Empty => EdgeEmpty::Empty,
            TryRecvError::Disconnected => EdgeEmpty::Closed,
        })
    }

    /// Messages waiting in the queue.
    pub fn len(&self) -> usize {
        self.rx.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rx.is_empty()
    }

    pub fn counters(&self) -> &Arc<EdgeCounters> {
        &self.counters
    }

    /// The channel itself, for a node runner's `select` over all of its inputs.
    pub(crate) fn channel(&self) -> &Receiver<MessageBuf> {
        &self.rx
    }
}

impl Drop for EdgeReceiver {
    fn drop(&mut self) {
        self.counters.consumer_gone.store(true, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use cellflow_schemas::Tick;

    use super::*;

    fn seq(message: &MessageBuf) -> u64 {
        message.raw().expect("a tick").timestamp_ns()
    }

    #[test]
    fn drop_oldest_keeps_the_newest_and_counts_the_rest() {
        let (tx, rx) = edge(3, QueuePolicy::DropOldest);
        let never = StopSignal::new();
        for i in 0..10 {
            tx.send(Tick::build(i, i), &never).expect("drop-oldest never refuses");
        }
        let kept: Vec<u64> = std::iter::from_fn(|| rx.try_recv().ok()).map(|m| seq(&m)).collect();
        assert_eq!(kept, [7, 8, 9]);
        assert_eq!(rx.counters().dropped(), 7);
        assert_eq!(rx.counters().sent(), 10);
    }

    #[test]
    fn a_blocked_send_gives_up_when_interrupted_and_loses_nothing_queued() {
        let (tx, rx) = edge(1, QueuePolicy::Block);
        let stop = StopSignal::new();
        tx.send(Tick::build(0, 0), &stop).expect("room for one");
        let stopper = {
            let stop = stop.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(20));
                stop.raise();
            })
        };
        assert_eq!(tx.send(Tick::build(1, 1), &stop), Err(EdgeSendError::Interrupted));
        stopper.join().expect("stopper");
        assert_eq!(rx.try_recv().map(|m| seq(&m)), Ok(0));
        assert_eq!(rx.counters().dropped(), 0);
    }

    #[test]
    fn sending_to_a_stopped_consumer_is_refused_and_counted() {
        for policy in [QueuePolicy::Block, QueuePolicy::DropOldest] {
            let (tx, rx) = edge(2, policy);
            drop(rx);
            assert!(tx.consumer_gone());
            assert_eq!(tx.send(Tick::build(0, 0), &StopSignal::new()), Err(EdgeSendError::ConsumerGone));
            assert_eq!(tx.counters().dropped(), 1, "{policy:?}");
        }
    }

    #[test]
    fn the_receiver_drains_before_it_reports_closed() {
        let (tx, rx) = edge(4, QueuePolicy::Block);
        tx.send(Tick::build(0, 0), &StopSignal::new()).expect("room");
        drop(tx);
        assert_eq!(rx.recv().map(|m| seq(&m)), Some(0));
        assert!(rx.recv().is_none());
        assert_eq!(rx.try_recv().err(), Some(EdgeEmpty::Closed));
    }
}
