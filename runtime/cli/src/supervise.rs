//! Running a graph with `process:` groups: `cellflow run` becomes the
//! supervisor ([`run_supervised`]) and starts one child of this same binary per group, running
//! the hidden subcommand `cellflow process-group` ([`group_main`]).
//!
//! What the user sees: one line per change of a process (started, exited and why, restarting
//! after a back-off, given up), on stderr, or one JSON object per line on stdout with
//! `--log-format json`; at the end, every process with its restarts and last exit reason, and
//! every edge that crossed processes with what its sender counted (sent, dropped, and of the
//! sent how many were built in loaned shared memory or copied into it). Each group process
//! leaves those counters in the run's report folder when it ends (`run/crossing_report.rs`).
//! Ctrl-C or SIGTERM stops every child within the grace period, then kills what is left; a
//! child drains its own queues for half that grace period, so that its in-process stop (which
//! also ends blocked sends) comes before the supervisor's kill.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Context;
use cellflow_engine::executor::{Event, MAX_GRACE_PERIOD, StopHandle};
use cellflow_engine::group_process::{EXIT_START_FAILED, GroupProcess};
use cellflow_engine::model::Graph;
use cellflow_engine::overrides::Override;
use cellflow_engine::partition::{Partition, RunBinding};
use cellflow_engine::shm::{InstanceId, ShmDomain};
use cellflow_engine::supervisor::{ProcessSpec, ProcessState, ProcessStatus, Supervisor};

use crate::check::{DiagnosticFormat, load, write_failure};
use crate::run::LogLevelArg;
use crate::run::crossing_report::{self, GroupReport};
use crate::run::summary;

/// How often the supervisor's view looks for changes.
const REFRESH: Duration = Duration::from_millis(100);

/// The orders of one group process (`cellflow process-group`, started by `cellflow run`).
#[derive(clap::Args)]
pub struct GroupArgs {
    /// The graph file (the supervisor's, loaded again here).
    #[arg(value_name = "FILE")]
    file: PathBuf,
    /// The `process:` group this process runs.
    #[arg(long)]
    process: String,
    /// The run's shared-memory file prefix.
    #[arg(long)]
    prefix: String,
    /// The run's instance id.
    #[arg(long)]
    instance: String,
    #[arg(long = "set", value_name = "NODE.PARAM=VALUE")]
    overrides: Vec<Override>,
    /// The supervisor's grace period in milliseconds: this process drains for half of it.
    #[arg(long)]
    grace_period_ms: Option<u64>,
    /// The least severe operator logs this process prints.
    #[arg(long, value_enum, default_value_t = LogLevelArg::Info)]
    log_level: LogLevelArg,
    /// The run's report folder: this process leaves its crossing-edge counters there when it ends.
    #[arg(long)]
    report_dir: Option<PathBuf>,
}

/// `cellflow supervise` (hidden): what `cellflow run` does with a graph that has `process:`
/// groups, with a shared-memory prefix of the caller's choosing (tests use their own, so that
/// what they find in `/dev/shm` is theirs alone).
#[derive(clap::Args)]
pub struct SuperviseArgs {
    #[arg(value_name = "FILE")]
    file: PathBuf,
    #[arg(long = "set", value_name = "NODE.PARAM=VALUE")]
    overrides: Vec<Override>,
    /// How long children may take to stop after SIGTERM before they are killed, in milliseconds.
    #[arg(long, default_value_t = 2000)]
    grace_period_ms: u64,
    /// One JSON object per line on stdout instead of text on stderr.
    #[arg(long)]
    json: bool,
    /// File prefix of the run's shared memory (tests use their own).
    #[arg(long, default_value = cellflow_engine::shm::DEFAULT_PREFIX)]
    shm_prefix: String,
}

pub fn supervise_main(args: SuperviseArgs) -> anyhow::Result<ExitCode> {
    let registry = cellflow_cli::builtin_registry();
    let graph = match load(&args.file, &registry, &args.overrides) {
        Ok(graph) => graph,
        Err(failure) => {
            write_failure(&args.file, &failure, DiagnosticFormat::Human, &mut std::io::stderr().lock())?;
            return Ok(ExitCode::FAILURE);
        }
    };
    let domain = ShmDomain::new(&args.shm_prefix)?;
    let grace_period = Duration::from_millis(args.grace_period_ms).min(MAX_GRACE_PERIOD);
    let options = SupervisedRun { grace_period, json: args.json, log_level: LogLevelArg::Info };
    run_supervised(&args.file, &args.overrides, &graph, options, domain)
}

/// How `cellflow run` wants a supervised graph run.
pub struct SupervisedRun {
    pub grace_period: Duration,
    /// One JSON object per line on stdout instead of text on stderr.
    pub json: bool,
    /// Passed on to every group process.
    pub log_level: LogLevelArg,
}

/// Supervises the groups of `graph` until they all end for good, or Ctrl-C / SIGTERM.
pub fn run_supervised(
    file: &Path,
    overrides: &[Override],
    graph: &Graph,
    options: SupervisedRun,
    domain: ShmDomain,
) -> anyhow::Result<ExitCode> {
    let SupervisedRun { grace_period, json, log_level } = options;
    let instance = InstanceId::generate(&graph.name);
    let exe = std::env::current_exe().context("cannot find this binary to start the group processes")?;
    let partition = Partition::of(graph);
    let reports = ReportFolder::create(&instance)?;
    let grace_ms = grace_period.as_millis().to_string();
    let mut supervisor = Supervisor::new().grace_period(grace_period).shm_domain(domain.clone());
    for group in &partition.groups {
        let (exe, file, name, prefix, instance) =
            (exe.clone(), file.to_path_buf(), group.name.clone(), domain.prefix(), instance.clone());
        let (grace_ms, report_dir) = (grace_ms.clone(), reports.path.clone());
        let sets: Vec<String> = overrides.iter().map(|o| format!("{}.{}={}", o.node, o.param, o.value)).collect();
        supervisor = supervisor.process(ProcessSpec {
            name: group.name.clone(),
            command: Box::new(move || {
                let mut command = Command::new(&exe);
                command
                    .arg("process-group")
                    .arg(&file)
                    .args(["--process", &name, "--prefix", &prefix, "--instance", instance.as_str()])
                    .args(["--grace-period-ms", &grace_ms])
                    .args(["--log-level", log_level.name()])
                    .arg("--report-dir")
                    .arg(&report_dir)
                    .stdin(Stdio::null());
                for set in &sets {
                    command.args(["--set", set]);
                }
                command
            }),
            restart: group.restart,
        });
    }
    let running = supervisor.start().context("cannot start the supervisor")?;
    if !json {
        eprintln!(
            "supervising graph `{}` in {} processes (instance {instance}); {} edges cross processes",
            graph.name,
            partition.groups.len(),
            partition.crossings.len()
        );
    }
    let stop = running.stop_signal();
    if let Err(err) = ctrlc::set_handler(move || {
        stop.raise();
    }) {
        eprintln!("warning: cannot install the Ctrl-C handler ({err}); stop the graph with SIGKILL");
    }
    let mut last: Vec<ProcessStatus> = Vec::new();
    while !running.is_finished() {
        let now = running.status();
        report_changes(&last, &now, json);
        last = now;
        std::thread::sleep(REFRESH);
    }
    let report = running.wait();
    report_changes(&last, &report.processes, json);
    let crossing_edges = crossing_report::collect(&reports.path, &partition);
    if json {
        let mut summary = serde_json::to_value(&report)?;
        summary["crossing_edges"] = serde_json::to_value(&crossing_edges)?;
        println!("{}", serde_json::json!({ "summary": summary }));
    } else {
        eprintln!("{}", if report.stopped { "stopped" } else { "every process has ended" });
        for process in &report.processes {
            let exit = process.last_exit.as_ref().map_or("-".to_string(), |e| e.to_string());
            eprintln!(
                "  {:<16} restart {:<10} restarts {:>3}  last exit: {exit}",
                process.name, process.restart_policy, process.restarts
            );
        }
        if !report.killed_after_grace.is_empty() {
            eprintln!("killed after the grace period: {}", report.killed_after_grace.join(", "));
        }
        eprint!("{}", summary::crossing_table(&crossing_edges));
    }
    let failed = report.processes.iter().any(|p| p.last_exit.as_ref().is_some_and(|e| e.is_failure()));
    Ok(if failed && !report.stopped { ExitCode::FAILURE } else { ExitCode::SUCCESS })
}

/// The run's report folder in the temporary directory, one per run (named by the instance id),
/// removed when the supervisor is done with it.
struct ReportFolder {
    path: PathBuf,
}

impl ReportFolder {
    fn create(instance: &InstanceId) -> anyhow::Result<ReportFolder> {
        let path = std::env::temp_dir().join(format!("cellflow-run-{instance}"));
        std::fs::create_dir_all(&path)
            .with_context(|| format!("cannot create the run's report folder {}", path.display()))?;
        Ok(ReportFolder { path })
    }
}

impl Drop for ReportFolder {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

/// One line (or JSON object) per process whose state, restart count or last exit changed.
fn report_changes(before: &[ProcessStatus], now: &[ProcessStatus], json: bool) {
    for process in now {
        let previous = before.iter().find(|p| p.name == process.name);
        let changed = previous.is_none_or(|p| {
            p.state != process.state || p.restarts != process.restarts || p.last_exit != process.last_exit
        });
        if !changed {
            continue;
        }
        if json {
            println!("{}", serde_json::json!({ "process": process }));
            continue;
        }
        let exit = process.last_exit.as_ref().map(|e| format!(" (last exit: {e})")).unwrap_or_default();
        let line = match &process.state {
            ProcessState::Running { pid } => format!("running, pid {pid}"),
            ProcessState::BackingOff { delay_ms } => format!("restarting in {delay_ms} ms"),
            ProcessState::Ended { why } => format!("ended: {why}"),
        };
        eprintln!("process {}: {line}; restarts {}{exit}", process.name, process.restarts);
    }
}

/// `cellflow process-group`: one group of a supervised graph, in this process.
pub fn group_main(args: GroupArgs) -> anyhow::Result<ExitCode> {
    let registry = cellflow_cli::builtin_registry();
    let graph = match load(&args.file, &registry, &args.overrides) {
        Ok(graph) => graph,
        Err(failure) => {
            write_failure(&args.file, &failure, DiagnosticFormat::Human, &mut std::io::stderr().lock())?;
            return Ok(ExitCode::from(EXIT_START_FAILED as u8));
        }
    };
    let binding = RunBinding { prefix: args.prefix, instance: InstanceId::parse(&args.instance)? };
    let mut group = GroupProcess::new(&graph, &args.process, &binding, registry)?;
    if let Some(grace_ms) = args.grace_period_ms {
        // Half the supervisor's grace: the abort that ends blocked sends comes before its SIGKILL.
        group = group.grace_period(Duration::from_millis(grace_ms / 2));
    }
    // SIGTERM from the supervisor (or Ctrl-C reaching the whole process group) stops this share.
    let stopping = Arc::new(AtomicBool::new(false));
    let handle: Arc<Mutex<Option<StopHandle>>> = Arc::default();
    {
        let (stopping, handle) = (stopping.clone(), handle.clone());
        let _ = ctrlc::set_handler(move || {
            stopping.store(true, Ordering::SeqCst);
            if let Ok(Some(handle)) = handle.lock().as_deref().cloned() {
                handle.request_stop();
            }
        });
    }
    let min_level = args.log_level.level();
    let outcome = group.run(
        |stop| {
            if stopping.load(Ordering::SeqCst) {
                stop.request_stop();
            }
            if let Ok(mut slot) = handle.lock() {
                *slot = Some(stop);
            }
        },
        move |event| match event {
            Event::NodeError(error) => eprintln!("{error}"),
            Event::Log { node, level, text } if *level >= min_level => {
                for line in text.lines() {
                    println!("{node}: {line}");
                }
            }
            _ => {}
        },
    )?;
    if let Some(why) = &outcome.panicked {
        eprintln!("process {}: {why}; ending with status {}", args.process, outcome.exit_code());
    }
    if let Some(dir) = &args.report_dir
        && let Err(err) = GroupReport::of(&args.process, &outcome.report).write(dir)
    {
        eprintln!("process {}: cannot leave its counters in {}: {err}", args.process, dir.display());
    }
    Ok(ExitCode::from(outcome.exit_code() as u8))
}
