//! Timer inputs (`timer/100ms`, `timer/hz/30`): a thread per timer input that puts a
//! `cellflow/Tick` into the input's edge once per period.

use std::io;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use cellflow_schemas::{Tick, monotonic_ns};

use super::edge::EdgeSender;
use crate::model::bounds::MIN_TIMER_PERIOD;
use crate::stop_signal::StopSignal;

/// The shortest period a timer keeps (the loader refuses shorter ones; a graph built in code
/// gets this instead): shorter ones would only spin.
const MIN_PERIOD: Duration = MIN_TIMER_PERIOD;

/// Starts a timer feeding `sender` every `period` until `stop` is raised or the consumer ends.
///
/// Deadlines are absolute (`start + k·period`), so sleep overshoot does not accumulate into
/// drift. A timer that falls more than one period behind (a loaded machine, a suspended
/// process) skips the missed ticks instead of sending a burst; `Tick::count` is the schedule
/// index `k`, so a consumer can see the gap.
pub(crate) fn spawn_timer(
    name: String,
    period: Duration,
    sender: EdgeSender,
    stop: StopSignal,
) -> io::Result<JoinHandle<()>> {
    let period = period.max(MIN_PERIOD);
    std::thread::Builder::new().name(name).spawn(move || {
        let start = Instant::now();
        let mut k: u64 = 0;
        loop {
            let Some(deadline) = schedule(start, period, k) else { return };
            if !stop.sleep_until(deadline) || sender.consumer_gone() {
                return;
            }
            if sender.send(Tick::build(k, monotonic_ns()), &stop).is_err() {
                return;
            }
            let behind = start.elapsed().as_nanos() / period.as_nanos();
            k = (k + 1).max(u64::try_from(behind).unwrap_or(u64::MAX));
        }
    })
}

fn schedule(start: Instant, period: Duration, k: u64) -> Option<Instant> {
    let offset_ns = u64::try_from(period.as_nanos().checked_mul(u128::from(k))?).ok()?;
    start.checked_add(Duration::from_nanos(offset_ns))
}
