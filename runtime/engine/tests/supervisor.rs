//! The supervisor with plain shell children: restart policies, isolation of crashes, the
//! two-step stop, and no orphans even when the supervisor itself is SIGKILLed.

use std::process::Command;
use std::time::{Duration, Instant};

use cellflow_engine::model::{Backoff, RestartPolicy};
use cellflow_engine::supervisor::{
    ExitReason, ProcessSpec, ProcessState, ProcessStatus, RunningSupervisor, Supervisor,
};

mod process_support;
use process_support::*;

fn shell(name: &str, script: &'static str, restart: RestartPolicy) -> ProcessSpec {
    ProcessSpec {
        name: name.to_string(),
        command: Box::new(move || {
            let mut command = Command::new("sh");
            command.args(["-c", script]);
            command
        }),
        restart,
    }
}

fn fast() -> Backoff {
    Backoff { initial: Duration::from_millis(10), max: Duration::from_millis(40) }
}

fn wait_for(supervisor: &RunningSupervisor, what: &str, done: impl Fn(&[ProcessStatus]) -> bool) {
    let deadline = Instant::now() + PATIENCE;
    while !done(&supervisor.status()) {
        assert!(Instant::now() < deadline, "timed out waiting for {what}: {:?}", supervisor.status());
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn a_crashing_process_is_restarted_under_on_failure_and_the_others_keep_running() {
    let policy = RestartPolicy::OnFailure { max_restarts: 3, window: Duration::from_secs(60), backoff: fast() };
    let supervisor = Supervisor::new()
        .grace_period(Duration::from_secs(2))
        .process(shell("steady", "exec sleep 30", RestartPolicy::Never))
        .process(shell("crashy", "sleep 0.05; exit 3", policy))
        .start()
        .expect("started");
    let steady_pid = pid(&status_of(&supervisor, "steady"));
    wait_for(&supervisor, "crashy to give up", |s| {
        s.iter().any(|p| p.name == "crashy" && matches!(p.state, ProcessState::Ended { .. }))
    });
    let crashy = status_of(&supervisor, "crashy");
    assert_eq!(crashy.restarts, 3);
    assert_eq!(crashy.last_exit, Some(ExitReason::Exited { code: 3 }));
    assert_eq!(pid(&status_of(&supervisor, "steady")), steady_pid, "the crashes did not touch steady");
    assert!(alive(steady_pid));

    supervisor.request_stop();
    let report = supervisor.wait();
    assert!(report.stopped);
    assert!(report.killed_after_grace.is_empty(), "sleep ends on SIGTERM");
    assert!(!alive(steady_pid));
}

#[test]
fn always_restarts_clean_exits_and_never_lets_a_run_end_by_itself() {
    let supervisor = Supervisor::new()
        .process(shell("again", "exit 0", RestartPolicy::Always { backoff: fast() }))
        .start()
        .expect("started");
    wait_for(&supervisor, "three restarts", |s| s[0].restarts >= 3);
    assert_eq!(status_of(&supervisor, "again").last_exit, Some(ExitReason::Exited { code: 0 }));
    supervisor.request_stop();
    assert!(supervisor.wait().stopped);

    let finite = Supervisor::new()
        .process(shell("once", "exit 0", RestartPolicy::Never))
        .process(shell("fails", "exit 2", RestartPolicy::Never))
        .start()
        .expect("started");
    let report = finite.wait();
    assert!(!report.stopped, "every process ended for good: the run ends");
    assert_eq!(report.processes[1].last_exit, Some(ExitReason::Exited { code: 2 }));
    assert_eq!(report.processes[1].restarts, 0);
}

#[test]
fn a_child_ignoring_sigterm_is_killed_after_the_grace_period() {
    let supervisor = Supervisor::new()
        .grace_period(Duration::from_millis(200))
        .process(shell("stubborn", "trap '' TERM; exec sleep 30", RestartPolicy::Never))
        .start()
        .expect("started");
    let pid = pid(&status_of(&supervisor, "stubborn"));
    // The shell ignores SIGTERM only once it has run `trap`; after `exec` the ignored disposition
    // carries over to `sleep`, so wait until the process *is* `sleep` before asking it to stop
    // (otherwise a quick stop races the trap and the shell dies of the SIGTERM itself).
    let deadline = Instant::now() + PATIENCE;
    while std::fs::read_to_string(format!("/proc/{pid}/comm")).map_or(true, |comm| comm.trim() != "sleep") {
        assert!(Instant::now() < deadline, "the child never reached `sleep`");
        std::thread::sleep(Duration::from_millis(5));
    }
    let asked = Instant::now();
    supervisor.request_stop();
    let report = supervisor.wait();
    assert!(asked.elapsed() >= Duration::from_millis(200), "SIGKILL only after the grace period");
    assert_eq!(report.killed_after_grace, ["stubborn"]);
    assert_eq!(report.processes[0].last_exit, Some(ExitReason::Signaled { signal: libc::SIGKILL }));
    assert!(!alive(pid));
}

#[test]
fn a_missing_binary_is_reported_and_counts_as_a_failed_start() {
    let spec = ProcessSpec {
        name: "ghost".into(),
        command: Box::new(|| Command::new("/nonexistent/cellflow-child")),
        restart: RestartPolicy::OnFailure { max_restarts: 2, window: Duration::from_secs(60), backoff: fast() },
    };
    let report = Supervisor::new().process(spec).start().expect("started").wait();
    let ghost = &report.processes[0];
    assert_eq!(ghost.restarts, 2);
    assert!(ghost.last_start_error.as_deref().is_some_and(|e| e.contains("No such file")), "{ghost:?}");
    assert!(matches!(ghost.state, ProcessState::Ended { .. }));
}

const ORPHAN_PID_FILE: &str = "CELLFLOW_TEST_ORPHAN_PID_FILE";

/// Not a test: a supervisor in a process of its own, which the test below SIGKILLs.
#[test]
#[ignore = "runs only as a child process of no_orphans_when_the_supervisor_is_killed"]
fn child_supervisor() {
    let Ok(pid_file) = std::env::var(ORPHAN_PID_FILE) else { return };
    let supervisor =
        Supervisor::new().process(shell("sleeper", "exec sleep 60", RestartPolicy::Never)).start().expect("started");
    let pid = pid(&status_of(&supervisor, "sleeper"));
    std::fs::write(&pid_file, pid.to_string()).expect("pid file");
    std::thread::sleep(Duration::from_secs(60));
}

#[test]
fn no_orphans_when_the_supervisor_is_killed() {
    let dir = tempfile::tempdir().expect("temp dir");
    let pid_file = dir.path().join("sleeper.pid");
    let mut supervisor = Command::new(std::env::current_exe().expect("test binary"))
        .args(["--exact", "child_supervisor", "--ignored", "--test-threads=1"])
        .env(ORPHAN_PID_FILE, &pid_file)
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("the supervisor process");
    let deadline = Instant::now() + PATIENCE;
    let sleeper: u32 = loop {
        if let Some(pid) = std::fs::read_to_string(&pid_file).ok().and_then(|t| t.trim().parse().ok()) {
            break pid;
        }
        assert!(Instant::now() < deadline, "the supervisor never started its child");
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(alive(sleeper));
    supervisor.kill().expect("SIGKILL the supervisor");
    supervisor.wait().expect("reaped");
    while alive(sleeper) {
        assert!(Instant::now() < deadline, "the supervisor's child outlived it");
        std::thread::sleep(Duration::from_millis(10));
    }
}
