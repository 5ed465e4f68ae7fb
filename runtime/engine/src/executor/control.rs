//! The state every thread of one running graph shares: the two stop signals, why the graph is
//! stopping, and where events go.

use std::sync::{Arc, Mutex};
use std::time::Instant;

use super::events::{Event, EventSink, StopCause};
use crate::stop_signal::StopSignal;

/// Stopping happens in two steps. `stop` asks sources and timers to end, so that closure cascades
/// down the graph and every queue drains; `abort` is raised when the grace period runs out and
/// makes every node give up its queue at once.
pub(crate) struct RunControl {
    pub stop: StopSignal,
    pub abort: StopSignal,
    cause: Mutex<Option<(StopCause, Instant)>>,
    events: EventSink,
}

impl RunControl {
    pub fn new(events: EventSink) -> RunControl {
        RunControl { stop: StopSignal::new(), abort: StopSignal::new(), cause: Mutex::new(None), events }
    }

    /// Asks the graph to stop. The first cause wins; later calls change nothing.
    pub fn request_stop(&self, cause: StopCause) {
        {
            let mut first = self.cause.lock().unwrap_or_else(|p| p.into_inner());
            if first.is_some() {
                return;
            }
            *first = Some((cause.clone(), Instant::now()));
        }
        self.stop.raise();
        self.emit(&Event::StopRequested { cause });
    }

    /// Why and when a stop was requested, if one was.
    pub fn cause(&self) -> Option<(StopCause, Instant)> {
        self.cause.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    pub fn emit(&self, event: &Event) {
        (self.events)(event);
    }
}

/// A handle that stops a running graph from any thread (a signal handler, a UI, a test).
#[derive(Clone)]
pub struct StopHandle {
    pub(crate) control: Arc<RunControl>,
}

impl StopHandle {
    /// Asks sources and timers to end; queues drain for at most the grace period.
    pub fn request_stop(&self) {
        self.control.request_stop(StopCause::Request);
    }

    /// Gives up now: every node abandons its queue (a second Ctrl-C).
    pub fn abort(&self) {
        self.control.request_stop(StopCause::Request);
        self.control.abort.raise();
    }

    pub fn is_stop_requested(&self) -> bool {
        self.control.stop.is_raised()
    }
}
