//! The supervisor: starts each process group of a graph as a child OS process, watches it,
//! applies its restart policy, and stops them all together.
//!
//! ```text
//! Supervisor::new().grace_period(d).shm_domain(domain).process(ProcessSpec { .. }).start()
//!     -> RunningSupervisor::{status(), stop_signal(), request_stop(), wait() -> SupervisorReport}
//! ```
//!
//! Key design decisions:
//! - one watcher thread owns every child: it polls their exits (a few ms apart), so there is no
//!   SIGCHLD handler to share with the rest of the program, and it is the thread that spawned
//!   them, which matters for the backstop below;
//! - a crash is local: the other children keep running; the crashed one's shared-memory
//!   resources are removed (iceoryx2 dead-node cleanup) before it is started again, so its
//!   successor opens clean services and its peers see a gap in the stream, not an error;
//! - stopping is two-step, as in-process: SIGTERM to every child, then, after the grace period,
//!   SIGKILL to what is left, then the stale-resource cleanup;
//! - no orphans: every child asks the kernel for SIGKILL when the watcher thread goes away
//!   (`prctl(PR_SET_PDEATHSIG)`), so even a SIGKILLed supervisor leaves no process behind.

mod restart;

use std::os::unix::process::CommandExt;
use std::process::{Child, Command};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub use restart::{Decision, ExitReason, RestartTracker};

use crate::model::RestartPolicy;

use crate::shm::ShmDomain;
use crate::stop_signal::StopSignal;

/// How often the watcher looks at its children.
const POLL: Duration = Duration::from_millis(5);
/// How long a stop waits for children after SIGKILL before it reports them (it never happens
/// unless a child is stuck in the kernel).
const KILL_WAIT: Duration = Duration::from_secs(2);
/// How long the cleanup at the end of a run keeps trying to remove dead nodes that it could not
/// remove at the first try. iceoryx2 lets only one thread of a process remove a dead node at a
/// time (a process-wide flag in `DeadNodeView::remove_stale_resources`), and a waiting thread
/// gives up after the domain's short wait, so a program that cleans several domains at once
/// (several supervisors in one process: the engine's tests) can lose that race under load.
const FINAL_CLEANUP_WAIT: Duration = Duration::from_secs(10);

/// One supervised process: a name, how to make its command line, and its restart policy.
pub struct ProcessSpec {
    pub name: String,
    /// Called for each start (restarts included).
    pub command: Box<dyn Fn() -> Command + Send>,
    pub restart: RestartPolicy,
}

/// Where one supervised process is in its life.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "state", rename_all = "kebab-case")]
pub enum ProcessState {
    Running {
        pid: u32,
    },
    /// Ended; restarts after the back-off delay.
    BackingOff {
        delay_ms: u64,
    },
    /// Ended for good (`why`: its policy said so, or the supervisor stopped it).
    Ended {
        why: String,
    },
}

/// What the status view shows of one process.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ProcessStatus {
    pub name: String,
    pub restart_policy: &'static str,
    #[serde(flatten)]
    pub state: ProcessState,
    pub restarts: u32,
    pub last_exit: Option<ExitReason>,
    /// A start that failed (the binary is missing, no more processes allowed).
    pub last_start_error: Option<String>,
}

/// How a supervised run ended.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SupervisorReport {
    /// True when a stop request ended the run; false when every process ended for good.
    pub stopped: bool,
    /// Children that needed SIGKILL after the grace period.
    pub killed_after_grace: Vec<String>,
    pub processes: Vec<ProcessStatus>,
}

/// Builds and starts a supervisor.
pub struct Supervisor {
    processes: Vec<ProcessSpec>,
    grace_period: Duration,
    domain: Option<ShmDomain>,
}

impl Default for Supervisor {
    fn default() -> Supervisor {
        Supervisor::new()
    }
}

impl Supervisor {
    pub fn new() -> Supervisor {
        Supervisor { processes: Vec::new(), grace_period: crate::executor::DEFAULT_GRACE_PERIOD, domain: None }
    }

    pub fn process(mut self, spec: ProcessSpec) -> Supervisor {
        self.processes.push(spec);
        self
    }

    /// How long children may take to end after SIGTERM before they get SIGKILL (at most
    /// [`crate::executor::MAX_GRACE_PERIOD`]).
    pub fn grace_period(mut self, grace_period: Duration) -> Supervisor {
        self.grace_period = grace_period.min(crate::executor::MAX_GRACE_PERIOD);
        self
    }

    /// The shared-memory domain the children use: its dead nodes are cleaned before the first
    /// start, after every crash and after the stop.
    pub fn shm_domain(mut self, domain: ShmDomain) -> Supervisor {
        self.domain = Some(domain);
        self
    }

    /// Starts every process and the watcher thread.
    pub fn start(self) -> std::io::Result<RunningSupervisor> {
        if let Some(domain) = &self.domain {
            domain.cleanup_stale();
        }
        let stop = StopSignal::new();
        let status = Arc::new(Mutex::new(Vec::new()));
        let watcher = {
            let stop = stop.clone();
            let status = status.clone();
            std::thread::Builder::new()
                .name("cf:supervisor".into())
                .spawn(move || Watcher::new(self, stop, status).run())?
        };
        // The first status is there once the watcher has started everything once.
        while status.lock().map(|s| s.is_empty()).unwrap_or(false) && !watcher.is_finished() {
            std::thread::sleep(POLL);
        }
        Ok(RunningSupervisor { stop, status, watcher: Some(watcher) })
    }
}

/// A supervisor whose children are running.
pub struct RunningSupervisor {
    stop: StopSignal,
    status: Arc<Mutex<Vec<ProcessStatus>>>,
    /// `None` once `wait` has taken it.
    watcher: Option<JoinHandle<SupervisorReport>>,
}

impl RunningSupervisor {
    /// Every process's state, restarts and last exit reason, now.
    pub fn status(&self) -> Vec<ProcessStatus> {
        self.status.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Raise it to stop everything (from a signal handler thread, a Ctrl-C handler, a test).
    pub fn stop_signal(&self) -> StopSignal {
        self.stop.clone()
    }

    pub fn request_stop(&self) {
        self.stop.raise();
    }

    /// True once every process has ended for good (or the stop is complete): `wait` returns at once.
    pub fn is_finished(&self) -> bool {
        self.watcher.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// Waits until every process has ended for good, or a stop request has ended them.
    pub fn wait(mut self) -> SupervisorReport {
        match self.watcher.take().map(JoinHandle::join) {
            Some(Ok(report)) => report,
            _ => SupervisorReport {
                stopped: true,
                killed_after_grace: Vec::new(),
                processes: self.status.lock().map(|s| s.clone()).unwrap_or_default(),
            },
        }
    }
}

/// A supervisor dropped without [`RunningSupervisor::wait`] (an early return, a panic) still
/// stops its children the proper way, instead of leaving them to the kernel's backstop.
impl Drop for RunningSupervisor {
    fn drop(&mut self) {
        if let Some(watcher) = self.watcher.take() {
            self.stop.raise();
            let _ = watcher.join();
        }
    }
}

struct Supervised {
    spec: ProcessSpec,
    tracker: RestartTracker,
    child: Option<(Child, Instant)>,
    restart_at: Option<Instant>,
    status: ProcessStatus,
}

struct Watcher {
    processes: Vec<Supervised>,
    grace_period: Duration,
    domain: Option<ShmDomain>,
    stop: StopSignal,
    shared: Arc<Mutex<Vec<ProcessStatus>>>,
}

impl Watcher {
    fn new(supervisor: Supervisor, stop: StopSignal, shared: Arc<Mutex<Vec<ProcessStatus>>>) -> Watcher {
        let processes = supervisor
            .processes
            .into_iter()
            .map(|spec| Supervised {
                tracker: RestartTracker::new(spec.restart),
                status: ProcessStatus {
                    name: spec.name.clone(),
                    restart_policy: spec.restart.name(),
                    state: ProcessState::BackingOff { delay_ms: 0 },
                    restarts: 0,
                    last_exit: None,
                    last_start_error: None,
                },
                spec,
                child: None,
                restart_at: Some(Instant::now()),
            })
            .collect();
        Watcher { processes, grace_period: supervisor.grace_period, domain: supervisor.domain, stop, shared }
    }

    fn run(mut self) -> SupervisorReport {
        loop {
            if self.stop.is_raised() {
                return self.shut_down();
            }
            let now = Instant::now();
            let mut crashed = false;
            for process in &mut self.processes {
                crashed |= process.reap(now);
                process.start_if_due(now);
            }
            if crashed && let Some(domain) = &self.domain {
                domain.cleanup_stale();
            }
            self.publish();
            if self.processes.iter().all(|p| p.child.is_none() && p.restart_at.is_none()) {
                self.cleanup();
                return SupervisorReport { stopped: false, killed_after_grace: Vec::new(), processes: self.statuses() };
            }
            self.stop.sleep(POLL);
        }
    }

    /// SIGTERM to all, SIGKILL after the grace period to what is left, reap, clean up.
    fn shut_down(mut self) -> SupervisorReport {
        for process in &mut self.processes {
            process.restart_at = None;
            if let Some((child, _)) = &process.child {
                signal(child, libc::SIGTERM);
            }
        }
        let deadline = Instant::now() + self.grace_period;
        while Instant::now() < deadline && self.processes.iter().any(|p| p.child.is_some()) {
            let now = Instant::now();
            for process in &mut self.processes {
                process.reap(now);
            }
            std::thread::sleep(POLL);
        }
        let mut killed_after_grace = Vec::new();
        for process in &mut self.processes {
            if let Some((child, _)) = &process.child {
                signal(child, libc::SIGKILL);
                killed_after_grace.push(process.spec.name.clone());
            }
        }
        let kill_deadline = Instant::now() + KILL_WAIT;
        while Instant::now() < kill_deadline && self.processes.iter().any(|p| p.child.is_some()) {
            let now = Instant::now();
            for process in &mut self.processes {
                process.reap(now);
            }
            std::thread::sleep(POLL);
        }
        for process in &mut self.processes {
            if !matches!(process.status.state, ProcessState::Running { .. }) {
                process.status.state = ProcessState::Ended { why: "stopped by the supervisor".into() };
            }
        }
        self.cleanup();
        self.publish();
        SupervisorReport { stopped: true, killed_after_grace, processes: self.statuses() }
    }

    /// Removes what the ended children left in shared memory: passes over the domain's dead
    /// nodes until one finds nothing left to remove (or [`FINAL_CLEANUP_WAIT`] is over), so that
    /// a node another cleaner held during one pass is removed by the next.
    fn cleanup(&self) {
        let Some(domain) = &self.domain else { return };
        let deadline = Instant::now() + FINAL_CLEANUP_WAIT;
        loop {
            let pass = domain.cleanup_stale();
            if (pass.removed == 0 && pass.failed == 0) || Instant::now() >= deadline {
                return;
            }
            if pass.failed > 0 {
                std::thread::sleep(POLL);
            }
        }
    }

    fn statuses(&self) -> Vec<ProcessStatus> {
        self.processes.iter().map(|p| p.status.clone()).collect()
    }

    fn publish(&self) {
        if let Ok(mut shared) = self.shared.lock() {
            *shared = self.statuses();
        }
    }
}

impl Supervised {
    /// Notices an exit and applies the policy; `true` if the process died.
    fn reap(&mut self, now: Instant) -> bool {
        let Some((child, started)) = &mut self.child else { return false };
        let status = match child.try_wait() {
            Ok(Some(status)) => status,
            Ok(None) => return false,
            Err(_) => return false,
        };
        let ran_for = now.duration_since(*started);
        self.child = None;
        let reason = ExitReason::from_status(status);
        let decision = self.tracker.on_exit(&reason, ran_for, now);
        self.status.last_exit = Some(reason);
        self.status.restarts = self.tracker.restarts();
        match decision {
            Decision::RestartAfter(delay) => {
                self.restart_at = Some(restart_time(now, delay));
                self.status.state = ProcessState::BackingOff { delay_ms: delay.as_millis() as u64 };
            }
            Decision::Stay(why) => {
                self.restart_at = None;
                self.status.state = ProcessState::Ended { why: why.to_string() };
            }
        }
        true
    }

    fn start_if_due(&mut self, now: Instant) {
        if self.child.is_some() || self.restart_at.is_none_or(|at| now < at) {
            return;
        }
        self.restart_at = None;
        match spawn_guarded((self.spec.command)()) {
            Ok(child) => {
                self.status.state = ProcessState::Running { pid: child.id() };
                self.status.last_start_error = None;
                self.child = Some((child, now));
            }
            Err(e) => {
                // A start that fails counts as a failed run under the policy.
                self.status.last_start_error = Some(e.to_string());
                let reason = ExitReason::Exited { code: 127 };
                match self.tracker.on_exit(&reason, Duration::ZERO, now) {
                    Decision::RestartAfter(delay) => {
                        self.restart_at = Some(restart_time(now, delay));
                        self.status.state = ProcessState::BackingOff { delay_ms: delay.as_millis() as u64 };
                    }
                    Decision::Stay(why) => {
                        self.status.state = ProcessState::Ended { why: format!("cannot start: {why}") }
                    }
                }
                self.status.restarts = self.tracker.restarts();
            }
        }
    }
}

/// Spawns `command` so that the kernel kills it when the spawning thread ends (the backstop
/// against orphans if the supervisor itself is killed).
fn spawn_guarded(mut command: Command) -> std::io::Result<Child> {
    // SAFETY: getpid is async-signal-safe and is read before the fork.
    let parent = unsafe { libc::getpid() };
    // SAFETY: the closure runs between fork and exec and calls only async-signal-safe functions
    // (prctl, getppid); it allocates nothing.
    unsafe {
        command.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong, 0, 0, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The parent may have died before prctl took effect: then nobody would kill us.
            if libc::getppid() != parent {
                return Err(std::io::Error::other("the supervisor ended while this process started"));
            }
            Ok(())
        });
    }
    command.spawn()
}

fn signal(child: &Child, signal: libc::c_int) {
    // SAFETY: kill(2) on the pid of a child not yet reaped (so the pid cannot have been reused).
    unsafe { libc::kill(child.id() as libc::pid_t, signal) };
}

/// When a restart `delay` after `now` is due. A policy from a graph file has its back-off
/// bounded ([`crate::model::bounds::MAX_BACKOFF`]); one built in code might not, and a delay
/// beyond what an `Instant` holds waits the longest bounded back-off instead of panicking.
fn restart_time(now: Instant, delay: Duration) -> Instant {
    now.checked_add(delay).unwrap_or_else(|| now + crate::model::bounds::MAX_BACKOFF)
}
