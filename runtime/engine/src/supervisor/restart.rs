//! The bookkeeping that applies a process's restart policy ([`RestartPolicy`], declared in the
//! model): when a process ends, should it be started again, and after how long.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use crate::model::RestartPolicy;

/// How a process ended.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum ExitReason {
    /// It exited with this status.
    Exited { code: i32 },
    /// A signal ended it (`SIGKILL` is 9, `SIGABRT` 6, `SIGSEGV` 11).
    Signaled { signal: i32 },
}

impl ExitReason {
    pub fn from_status(status: std::process::ExitStatus) -> ExitReason {
        use std::os::unix::process::ExitStatusExt;
        match (status.code(), status.signal()) {
            (Some(code), _) => ExitReason::Exited { code },
            (None, Some(signal)) => ExitReason::Signaled { signal },
            (None, None) => ExitReason::Exited { code: -1 },
        }
    }

    pub fn is_failure(&self) -> bool {
        !matches!(self, ExitReason::Exited { code: 0 })
    }
}

impl std::fmt::Display for ExitReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ExitReason::Exited { code } => write!(f, "exited with status {code}"),
            ExitReason::Signaled { signal } => write!(f, "killed by signal {signal}"),
        }
    }
}

/// What to do after a process ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Decision {
    /// Start it again once this delay has passed.
    RestartAfter(Duration),
    /// Leave it ended; the text says why.
    Stay(&'static str),
}

/// The restart history of one process under its policy.
#[derive(Clone, Debug)]
pub struct RestartTracker {
    policy: RestartPolicy,
    /// Start times of the restarts inside the current window (on-failure).
    recent: VecDeque<Instant>,
    /// Restarts in a row without a run that lasted longer than the back-off cap; sets the delay.
    streak: u32,
    restarts: u32,
}

impl RestartTracker {
    pub fn new(policy: RestartPolicy) -> RestartTracker {
        RestartTracker { policy, recent: VecDeque::new(), streak: 0, restarts: 0 }
    }

    pub fn policy(&self) -> RestartPolicy {
        self.policy
    }

    /// Restarts so far.
    pub fn restarts(&self) -> u32 {
        self.restarts
    }

    /// Decides what follows an exit at `now` of a run that lasted `ran_for`.
    pub fn on_exit(&mut self, reason: &ExitReason, ran_for: Duration, now: Instant) -> Decision {
        let backoff = match self.policy {
            RestartPolicy::Never => return Decision::Stay("restart policy is never"),
            RestartPolicy::OnFailure { .. } if !reason.is_failure() => {
                return Decision::Stay("exited cleanly under on-failure");
            }
            RestartPolicy::OnFailure { max_restarts, window, backoff } => {
                while self.recent.front().is_some_and(|&t| now.duration_since(t) > window) {
                    self.recent.pop_front();
                }
                if self.recent.len() as u32 >= max_restarts {
                    return Decision::Stay("too many restarts within the window");
                }
                backoff
            }
            RestartPolicy::Always { backoff } => backoff,
        };
        // A run that lasted longer than the longest delay was healthy: start the back-off over.
        if ran_for > backoff.max {
            self.streak = 0;
        }
        let delay = backoff.delay(self.streak);
        self.streak = self.streak.saturating_add(1);
        self.restarts += 1;
        self.recent.push_back(now);
        Decision::RestartAfter(delay)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Backoff;

    const FAILED: ExitReason = ExitReason::Exited { code: 1 };
    const CLEAN: ExitReason = ExitReason::Exited { code: 0 };
    const SHORT: Duration = Duration::from_millis(1);

    fn fast_backoff() -> Backoff {
        Backoff { initial: Duration::from_millis(10), max: Duration::from_millis(50) }
    }

    #[test]
    fn backoff_doubles_up_to_its_cap() {
        let delays: Vec<u64> = (0..5).map(|a| fast_backoff().delay(a).as_millis() as u64).collect();
        assert_eq!(delays, [10, 20, 40, 50, 50]);
        assert_eq!(fast_backoff().delay(200), Duration::from_millis(50));
    }

    #[test]
    fn never_stays_down() {
        let mut tracker = RestartTracker::new(RestartPolicy::Never);
        assert!(matches!(tracker.on_exit(&FAILED, SHORT, Instant::now()), Decision::Stay(_)));
        assert_eq!(tracker.restarts(), 0);
    }

    #[test]
    fn on_failure_restarts_failures_up_to_the_limit_per_window_and_not_clean_exits() {
        let policy =
            RestartPolicy::OnFailure { max_restarts: 3, window: Duration::from_secs(10), backoff: fast_backoff() };
        let mut tracker = RestartTracker::new(policy);
        let t0 = Instant::now();
        let signaled = ExitReason::Signaled { signal: 6 };
        let decisions: Vec<Decision> = (0..4).map(|i| tracker.on_exit(&signaled, SHORT, t0 + SHORT * i)).collect();
        assert_eq!(decisions[..3], [10, 20, 40].map(|ms| Decision::RestartAfter(Duration::from_millis(ms))));
        assert_eq!(decisions[3], Decision::Stay("too many restarts within the window"));
        assert_eq!(tracker.restarts(), 3);
        // Once the window has passed, restarts are allowed again.
        assert!(matches!(tracker.on_exit(&FAILED, SHORT, t0 + Duration::from_secs(11)), Decision::RestartAfter(_)));
        assert!(matches!(tracker.on_exit(&CLEAN, SHORT, t0 + Duration::from_secs(12)), Decision::Stay(_)));
    }

    #[test]
    fn always_restarts_clean_exits_too_and_a_healthy_run_resets_the_backoff() {
        let mut tracker = RestartTracker::new(RestartPolicy::Always { backoff: fast_backoff() });
        let now = Instant::now();
        assert_eq!(tracker.on_exit(&CLEAN, SHORT, now), Decision::RestartAfter(Duration::from_millis(10)));
        assert_eq!(tracker.on_exit(&CLEAN, SHORT, now), Decision::RestartAfter(Duration::from_millis(20)));
        assert_eq!(
            tracker.on_exit(&FAILED, Duration::from_secs(1), now),
            Decision::RestartAfter(Duration::from_millis(10))
        );
        assert_eq!(tracker.restarts(), 3);
    }

    #[test]
    fn policies_parse_by_name() {
        for name in RestartPolicy::NAMES {
            assert_eq!(RestartPolicy::parse(name).map(|p| p.name()), Some(name));
        }
        assert_eq!(RestartPolicy::parse("sometimes"), None);
    }
}
