//! A one-way stop signal that wakes every waiter at once.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender};

/// A flag that is raised once and never lowered. Besides the flag, it holds the receiving end
/// of a channel whose only sender is dropped when the flag is raised: a disconnected channel is
/// always ready, so a thread blocked in a `select` over its queues and this receiver wakes up
/// immediately, with no polling interval to tune.
#[derive(Clone)]
pub struct StopSignal {
    inner: Arc<StopInner>,
    closed: Receiver<()>,
}

struct StopInner {
    raised: AtomicBool,
    trigger: Mutex<Option<Sender<()>>>,
}

impl StopSignal {
    pub fn new() -> StopSignal {
        let (trigger, closed) = crossbeam_channel::bounded(0);
        StopSignal {
            inner: Arc::new(StopInner { raised: AtomicBool::new(false), trigger: Mutex::new(Some(trigger)) }),
            closed,
        }
    }

    /// Raises the signal; returns `true` for the call that raised it, `false` if it was up already.
    pub fn raise(&self) -> bool {
        let first = !self.inner.raised.swap(true, Ordering::SeqCst);
        // A poisoned lock only means another raiser panicked mid-raise; the sender is still ours to drop.
        let mut trigger = self.inner.trigger.lock().unwrap_or_else(|p| p.into_inner());
        trigger.take();
        first
    }

    pub fn is_raised(&self) -> bool {
        self.inner.raised.load(Ordering::SeqCst)
    }

    /// Ready (disconnected) once the signal is raised; for `select`.
    pub fn receiver(&self) -> &Receiver<()> {
        &self.closed
    }

    /// Sleeps up to `duration`; returns `false` early when the signal is raised.
    pub fn sleep(&self, duration: Duration) -> bool {
        match Instant::now().checked_add(duration) {
            Some(deadline) => self.sleep_until(deadline),
            None => {
                let _ = self.closed.recv();
                false
            }
        }
    }

    /// Sleeps until `deadline`; returns `false` early when the signal is raised.
    pub fn sleep_until(&self, deadline: Instant) -> bool {
        if self.is_raised() {
            return false;
        }
        match self.closed.recv_deadline(deadline) {
            Err(RecvTimeoutError::Timeout) => true,
            // Nobody ever sends on this channel: any other outcome means the sender was dropped.
            _ => false,
        }
    }
}

impl Default for StopSignal {
    fn default() -> StopSignal {
        StopSignal::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raising_wakes_a_sleeper_and_only_the_first_raise_counts() {
        let signal = StopSignal::new();
        let sleeper = {
            let signal = signal.clone();
            std::thread::spawn(move || signal.sleep(Duration::from_secs(60)))
        };
        assert!(signal.raise());
        assert!(!signal.raise());
        assert!(!sleeper.join().expect("sleeper thread"), "a raised signal ends the sleep early");
        assert!(signal.is_raised());
        assert!(signal.receiver().try_recv().is_err());
    }

    #[test]
    fn an_unraised_signal_sleeps_the_full_time() {
        let signal = StopSignal::new();
        let start = Instant::now();
        assert!(signal.sleep(Duration::from_millis(5)));
        assert!(start.elapsed() >= Duration::from_millis(5));
    }
}
