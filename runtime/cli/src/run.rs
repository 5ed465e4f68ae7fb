//! `cellflow run FILE [--set NODE.PARAM=VALUE ...] [--log-format text|json] [--grace-period 2s]`:
//! checks a graph like `cellflow check`, runs it in-process, and shows what happens. A graph
//! with `process:` groups runs under the supervisor instead, one OS process per group
//! (`supervise.rs`).
//!
//! Where output goes. Text: operator log lines (what `debug/print` says) on stdout; the live
//! status view (only when stderr is a terminal), errors, stop notices and the final summary on
//! stderr. JSON: one object per line on stdout, every event and then a `summary`, nothing fancy.
//! Exit code 0 when the graph ends by itself or is stopped by Ctrl-C / SIGTERM, 1 when it cannot
//! be loaded or started or a `stop-graph` node fails.

pub(crate) mod crossing_report;
mod json_log;
mod status_view;
pub(crate) mod summary;

use std::io::{self, IsTerminal};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use anyhow::Context;
use cellflow_api::LogLevel;
use cellflow_api::Registry;
use cellflow_engine::executor::{Event, Executor, GraphSnapshot, MAX_GRACE_PERIOD, Outcome, RunReport};
use cellflow_engine::model::{Graph, RecordSpec};
use cellflow_engine::overrides::Override;
use cellflow_recording::RecorderStats;

use crate::check::{DiagnosticFormat, LoadFailure, load, write_failure};

/// How often the status view redraws.
const REFRESH: Duration = Duration::from_millis(200);

#[derive(clap::Args)]
pub struct RunArgs {
    /// The graph file to run.
    #[arg(value_name = "FILE")]
    file: PathBuf,
    /// Override a parameter without editing the file (repeatable).
    #[arg(long = "set", value_name = "NODE.PARAM=VALUE")]
    overrides: Vec<Override>,
    /// `text`: for people (live view on a terminal); `json`: one JSON object per line on stdout.
    #[arg(long, value_enum, default_value_t = LogFormat::Text)]
    log_format: LogFormat,
    /// The least severe operator logs shown: `debug` adds the details operators keep out of
    /// `info`.
    #[arg(long, value_enum, default_value_t = LogLevelArg::Info)]
    log_level: LogLevelArg,
    /// How long queues may drain after Ctrl-C or SIGTERM before they are abandoned (`2s`, `500ms`).
    #[arg(long, default_value = "2s", value_parser = parse_grace_period)]
    grace_period: Duration,
    #[command(flatten)]
    record: crate::record::RecordArgs,
    /// The outputs `--record` records, `NODE.OUTPUT` with `*` globs, comma-separated.
    #[arg(long, value_name = "TOPICS", value_delimiter = ',', requires = "record")]
    topics: Vec<String>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    Text,
    Json,
}

/// `--log-level`, as the command line spells it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LogLevelArg {
    Debug,
    Info,
    Warn,
    Error,
}

impl LogLevelArg {
    pub fn level(self) -> LogLevel {
        match self {
            LogLevelArg::Debug => LogLevel::Debug,
            LogLevelArg::Info => LogLevel::Info,
            LogLevelArg::Warn => LogLevel::Warn,
            LogLevelArg::Error => LogLevel::Error,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            LogLevelArg::Debug => "debug",
            LogLevelArg::Info => "info",
            LogLevelArg::Warn => "warn",
            LogLevelArg::Error => "error",
        }
    }
}

/// What watches a running graph: the text view or the JSON log.
trait RunObserver {
    fn event(&mut self, event: &Event);
    /// Called every [`REFRESH`] with fresh counters.
    fn refresh(&mut self, snapshot: &GraphSnapshot);
    fn finish(&mut self, report: &RunReport);
    /// The recorder's counters: live (every refresh), then once more after the file is closed.
    fn recording(&mut self, stats: &RecorderStats, closed: bool);
}

/// Everything `cellflow run` needs besides the checked graph (`cellflow replay` builds its own).
pub struct RunSettings<'a> {
    pub file: &'a Path,
    /// The graph file's text, for the recording's metadata.
    pub text: String,
    pub overrides: &'a [Override],
    pub log_format: LogFormat,
    pub log_level: LogLevelArg,
    pub grace_period: Duration,
    pub record: Option<RecordSpec>,
}

pub fn main(args: RunArgs) -> anyhow::Result<ExitCode> {
    let registry = cellflow_cli::builtin_registry();
    let json = args.log_format == LogFormat::Json;
    let graph = match load(&args.file, &registry, &args.overrides) {
        Ok(graph) => graph,
        Err(failure) => {
            write_failure(&args.file, &failure, DiagnosticFormat::Human, &mut io::stderr().lock())?;
            if json {
                json_log::load_failed(&args.file, &failure);
            }
            return Ok(ExitCode::FAILURE);
        }
    };
    let mut record_args = args.record.clone();
    record_args.topics.extend(args.topics.iter().cloned());
    let record = match crate::record::plan(&graph, &record_args) {
        Ok(record) => record,
        Err(problem) => {
            eprintln!("error: {problem}");
            return Ok(ExitCode::FAILURE);
        }
    };
    // `process:` groups: this process becomes their supervisor.
    if graph.is_multi_process() && record.is_none() {
        let domain = cellflow_engine::shm::ShmDomain::default();
        let options =
            crate::supervise::SupervisedRun { grace_period: args.grace_period, json, log_level: args.log_level };
        return crate::supervise::run_supervised(&args.file, &args.overrides, &graph, options, domain);
    }
    let settings = RunSettings {
        file: &args.file,
        text: std::fs::read_to_string(&args.file).unwrap_or_default(),
        overrides: &args.overrides,
        log_format: args.log_format,
        log_level: args.log_level,
        grace_period: args.grace_period,
        record,
    };
    execute(&graph, &registry, settings)
}

/// Runs a checked graph in this process and watches it; records it when `settings.record` says.
pub fn execute(graph: &Graph, registry: &Registry, settings: RunSettings<'_>) -> anyhow::Result<ExitCode> {
    let json = settings.log_format == LogFormat::Json;
    let (event_tx, event_rx) = crossbeam_channel::unbounded::<Event>();
    let mut executor = Executor::new(graph, registry).grace_period(settings.grace_period).on_event(move |event| {
        let _ = event_tx.send(event.clone());
    });
    let mut recorder = None;
    if let Some(spec) = &settings.record {
        let (started, wired) =
            crate::record::start(spec, graph, settings.file, &settings.text, settings.overrides, executor)?;
        recorder = Some(started);
        executor = wired;
    }
    let running = match executor.start() {
        Ok(running) => running,
        Err(err) => {
            eprintln!("error: graph `{}` ({}) cannot start:\n{err}", graph.name, settings.file.display());
            if json {
                json_log::start_failed(&graph.name, &err);
            }
            return Ok(ExitCode::FAILURE);
        }
    };

    // First Ctrl-C / SIGTERM: stop and drain (bounded by the grace period); second: abandon now.
    let stop = running.stop_handle();
    let signals = AtomicUsize::new(0);
    if let Err(err) =
        ctrlc::set_handler(
            move || {
                if signals.fetch_add(1, Ordering::SeqCst) == 0 { stop.request_stop() } else { stop.abort() }
            },
        )
    {
        eprintln!("warning: cannot install the Ctrl-C handler ({err}); stop the graph with SIGKILL");
    }

    let stats = running.stats();
    let (done_tx, done_rx) = crossbeam_channel::bounded::<()>(1);
    let waiter = std::thread::Builder::new()
        .name("cf:wait".into())
        .spawn(move || {
            let report = running.wait();
            let _ = done_tx.send(());
            report
        })
        .context("cannot start the thread that waits for the graph")?;

    let level = settings.log_level.level();
    let mut observer: Box<dyn RunObserver> = if json {
        Box::new(json_log::JsonLog::new(level))
    } else {
        Box::new(status_view::StatusView::new(&stats.snapshot(), io::stderr().is_terminal(), level))
    };
    let seen = |observer: &mut Box<dyn RunObserver>, event: &Event| {
        if let (Some(recorder), Event::Log { node, level, text }) = (&recorder, event) {
            recorder.log(node, crate::record::log_level(*level), text);
        }
        observer.event(event);
    };
    loop {
        crossbeam_channel::select! {
            recv(event_rx) -> event => if let Ok(event) = event { seen(&mut observer, &event) },
            recv(done_rx) -> _ => break,
            default(REFRESH) => {
                observer.refresh(&stats.snapshot());
                if let Some(recorder) = &recorder {
                    observer.recording(&recorder.stats(), false);
                }
            }
        }
    }
    let report = waiter.join().map_err(|_| anyhow::anyhow!("the graph's supervisor thread panicked"))?;
    while let Ok(event) = event_rx.try_recv() {
        seen(&mut observer, &event);
    }
    let recorded = recorder.map(|recorder| recorder.finish());
    observer.finish(&report);
    if let Some(recorded) = recorded {
        match recorded {
            Ok(stats) => observer.recording(&stats, true),
            Err(err) => {
                eprintln!("error: the recording is incomplete: {err}");
                return Ok(ExitCode::FAILURE);
            }
        }
    }
    Ok(match report.outcome {
        Outcome::Completed | Outcome::Stopped => ExitCode::SUCCESS,
        Outcome::Failed { .. } => ExitCode::FAILURE,
    })
}

/// A duration of at most [`MAX_GRACE_PERIOD`] (one hour).
fn parse_grace_period(text: &str) -> Result<Duration, String> {
    let grace = parse_duration(text)?;
    if grace > MAX_GRACE_PERIOD {
        return Err(format!("`{text}` is longer than the longest grace period, {} s", MAX_GRACE_PERIOD.as_secs()));
    }
    Ok(grace)
}

/// Parses `2s`, `500ms`, `250us`, `1.5s`, or a bare number of seconds.
fn parse_duration(text: &str) -> Result<Duration, String> {
    let text = text.trim();
    let split = text.find(|c: char| !(c.is_ascii_digit() || c == '.')).unwrap_or(text.len());
    let (number, unit) = text.split_at(split);
    let value: f64 = number.parse().map_err(|_| format!("`{text}` is not a duration like 2s or 500ms"))?;
    let seconds = match unit {
        "" | "s" => value,
        "ms" => value * 1e-3,
        "us" | "µs" => value * 1e-6,
        "m" | "min" => value * 60.0,
        other => return Err(format!("unknown unit `{other}` in `{text}` (use s, ms or us)")),
    };
    Duration::try_from_secs_f64(seconds).map_err(|_| format!("`{text}` is not a usable duration"))
}

/// `LoadFailure` for the JSON log, as short one-line problems.
fn load_failure_lines(failure: &LoadFailure) -> Vec<String> {
    match failure {
        LoadFailure::Read(err) => vec![format!("cannot read the file: {err}")],
        LoadFailure::Invalid { diagnostics, .. } => diagnostics.render_short().lines().map(str::to_string).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_parse_with_units_and_bad_ones_are_refused() {
        assert_eq!(parse_duration("2s"), Ok(Duration::from_secs(2)));
        assert_eq!(parse_duration("500ms"), Ok(Duration::from_millis(500)));
        assert_eq!(parse_duration("1.5"), Ok(Duration::from_millis(1500)));
        assert_eq!(parse_duration("250us"), Ok(Duration::from_micros(250)));
        assert!(parse_duration("soon").is_err());
        assert!(parse_duration("3 fortnights").is_err());
        assert!(parse_duration("99999999999999999999999").is_err(), "beyond what a Duration holds");
        assert_eq!(parse_grace_period("1h").ok(), None);
        assert_eq!(parse_grace_period("3600s"), Ok(MAX_GRACE_PERIOD));
        assert!(parse_grace_period("3601").is_err());
    }
}
