//! A counting limit on requests in flight to one endpoint, shared by every client of that
//! endpoint in the process (each graph node builds its own client; the server sees them all).

use std::collections::HashMap;
use std::sync::{Arc, Condvar, Mutex, OnceLock};

#[derive(Debug)]
struct State {
    in_flight: usize,
    max: usize,
}

/// At most `max` holders of a [`Permit`] at once; others wait.
#[derive(Clone, Debug)]
pub struct ConcurrencyLimit {
    inner: Arc<(Mutex<State>, Condvar)>,
}

/// Held while one request is in flight; dropping it lets the next one go.
pub struct Permit {
    inner: Arc<(Mutex<State>, Condvar)>,
}

impl ConcurrencyLimit {
    /// A limit of its own (`max` is at least 1).
    pub fn new(max: usize) -> ConcurrencyLimit {
        ConcurrencyLimit { inner: Arc::new((Mutex::new(State { in_flight: 0, max: max.max(1) }), Condvar::new())) }
    }

    /// The process-wide limit of `endpoint`. When clients ask for different limits the
    /// smallest holds, so no node can raise what another promised the server.
    pub fn shared(endpoint: &str, max: usize) -> ConcurrencyLimit {
        static LIMITS: OnceLock<Mutex<HashMap<String, ConcurrencyLimit>>> = OnceLock::new();
        let mut limits = LIMITS.get_or_init(Default::default).lock().unwrap_or_else(|p| p.into_inner());
        let limit = limits.entry(endpoint.to_string()).or_insert_with(|| ConcurrencyLimit::new(max)).clone();
        {
            let mut state = limit.inner.0.lock().unwrap_or_else(|p| p.into_inner());
            state.max = state.max.min(max.max(1));
        }
        limit
    }

    pub fn max(&self) -> usize {
        self.inner.0.lock().unwrap_or_else(|p| p.into_inner()).max
    }

    /// Waits for a free slot.
    pub fn acquire(&self) -> Permit {
        let (lock, freed) = &*self.inner;
        let mut state = lock.lock().unwrap_or_else(|p| p.into_inner());
        while state.in_flight >= state.max {
            state = freed.wait(state).unwrap_or_else(|p| p.into_inner());
        }
        state.in_flight += 1;
        Permit { inner: self.inner.clone() }
    }
}

impl Drop for Permit {
    fn drop(&mut self) {
        let (lock, freed) = &*self.inner;
        let mut state = lock.lock().unwrap_or_else(|p| p.into_inner());
        state.in_flight -= 1;
        freed.notify_one();
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::{AtomicUsize, Ordering};

    use super::*;

    #[test]
    fn never_more_than_max_holders() {
        let limit = ConcurrencyLimit::new(2);
        let (now, peak) = (Arc::new(AtomicUsize::new(0)), Arc::new(AtomicUsize::new(0)));
        let threads: Vec<_> = (0..6)
            .map(|_| {
                let (limit, now, peak) = (limit.clone(), now.clone(), peak.clone());
                std::thread::spawn(move || {
                    for _ in 0..50 {
                        let _permit = limit.acquire();
                        let n = now.fetch_add(1, Ordering::SeqCst) + 1;
                        peak.fetch_max(n, Ordering::SeqCst);
                        std::thread::yield_now();
                        now.fetch_sub(1, Ordering::SeqCst);
                    }
                })
            })
            .collect();
        for t in threads {
            t.join().unwrap();
        }
        assert!(peak.load(Ordering::SeqCst) <= 2);
        assert_eq!(now.load(Ordering::SeqCst), 0);
    }

    #[test]
    fn shared_limit_takes_the_smallest_request() {
        let a = ConcurrencyLimit::shared("http://unit-test-endpoint", 4);
        let b = ConcurrencyLimit::shared("http://unit-test-endpoint", 2);
        assert_eq!((a.max(), b.max()), (2, 2));
    }
}
