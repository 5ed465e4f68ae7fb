//! Recording a run (`record:` in the graph, `cellflow run --record OUT.mcap [--topics ...]`):
//! the graph's record spec becomes a [`Recorder`] with one tap per recorded output, and the
//! file says how the run was made (graph text, every node's parameters, the overrides), with
//! secrets redacted.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use cellflow_api::{LogLevel, MessageBuf, ParamValue};
use cellflow_engine::executor::{Executor, Tap};
use cellflow_engine::loader::redact;
use cellflow_engine::model::{Graph, RecordSpec, record_choices};
use cellflow_engine::overrides::Override;
use cellflow_recording::{
    ChannelEncoding, Compression, ImageFormat, OverflowPolicy, RecordOptions, RecordTap, RecordedPort, Recorder,
    RecorderStats,
};

/// The recording options of `cellflow run` and `cellflow replay`.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct RecordArgs {
    /// Record the run to this MCAP file (replaces the graph's `record: path`).
    #[arg(long, value_name = "OUT.mcap")]
    pub record: Option<PathBuf>,
    /// The outputs to record, `NODE.OUTPUT` with `*` globs, comma-separated (default: the
    /// graph's `record: topics`, else all). `cellflow run` also takes it as `--topics`.
    #[arg(
        long = "record-topics",
        id = "record_topics",
        value_name = "TOPICS",
        value_delimiter = ',',
        requires = "record"
    )]
    pub topics: Vec<String>,
    /// Chunk compression: zstd, lz4 or none (default: the graph's, else zstd).
    #[arg(long, value_name = "zstd|lz4|none", requires = "record")]
    pub compression: Option<String>,
}

/// The record spec a run uses: the graph's `record:`, changed or created by the command line.
pub fn plan(graph: &Graph, args: &RecordArgs) -> Result<Option<RecordSpec>, String> {
    let Some(path) = &args.record else { return Ok(graph.record.clone()) };
    let mut spec = graph.record.clone().unwrap_or_else(|| RecordSpec {
        path: path.clone(),
        ports: Vec::new(),
        compression: record_choices::COMPRESSIONS[0].to_string(),
        policy: record_choices::POLICIES[0].to_string(),
        queue: record_choices::DEFAULT_QUEUE,
        images: record_choices::IMAGES[0].to_string(),
    });
    spec.path = path.clone();
    if !args.topics.is_empty() || graph.record.is_none() {
        let topics = if args.topics.is_empty() { vec!["all".to_string()] } else { args.topics.clone() };
        spec.ports =
            graph.select_outputs(&topics, record_choices::ENCODINGS[0], &[]).map_err(|e| format!("--topics: {e}"))?;
    }
    if let Some(compression) = &args.compression {
        if Compression::parse(compression).is_none() {
            return Err(format!("--compression: `{compression}` is not one of {}", Compression::NAMES.join(", ")));
        }
        spec.compression = compression.clone();
    }
    Ok(Some(spec))
}

/// A recorder tap as the executor sees it.
struct Tapped(RecordTap);

impl Tap for Tapped {
    fn offer(&self, message: &MessageBuf) {
        self.0.offer(message);
    }
}

/// Starts the recorder for `spec` and wires a tap per recorded output into `executor`.
pub fn start<'a>(
    spec: &RecordSpec,
    graph: &Graph,
    graph_file: &Path,
    graph_text: &str,
    overrides: &[Override],
    mut executor: Executor<'a>,
) -> anyhow::Result<(Recorder, Executor<'a>)> {
    if graph.is_multi_process() {
        anyhow::bail!(
            "recording a graph that runs in several processes is not supported yet: \
             remove the `process:` fields to record it in one process"
        );
    }
    // The loader and the command line checked every name against the same lists.
    let options = RecordOptions {
        compression: Compression::parse(&spec.compression).unwrap_or_default(),
        queue: spec.queue,
        policy: OverflowPolicy::parse(&spec.policy).unwrap_or_default(),
        images: ImageFormat::parse(&spec.images).unwrap_or_default(),
        ..RecordOptions::default()
    };
    let ports: Vec<RecordedPort> = spec
        .ports
        .iter()
        .map(|p| RecordedPort {
            port: p.port(),
            type_name: p.type_name.clone(),
            encoding: ChannelEncoding::parse(&p.encoding).unwrap_or_default(),
        })
        .collect();
    let recorder = Recorder::start(&spec.path, options, ports, metadata(graph, graph_file, graph_text, overrides))?;
    for (index, port) in spec.ports.iter().enumerate() {
        executor = executor.tap(&port.node, &port.output, Box::new(Tapped(recorder.tap(index))));
    }
    Ok((recorder, executor))
}

/// How the run was made, secrets redacted: the graph file, every node's parameters (defaults
/// and overrides applied), and the overrides as given.
pub fn metadata(
    graph: &Graph,
    graph_file: &Path,
    graph_text: &str,
    overrides: &[Override],
) -> Vec<(String, BTreeMap<String, String>)> {
    let graph_meta = BTreeMap::from([
        ("name".to_string(), graph.name.clone()),
        ("path".to_string(), graph_file.display().to_string()),
        ("text".to_string(), redact::redact_graph_text(graph_text)),
        ("cellflow".to_string(), env!("CARGO_PKG_VERSION").to_string()),
    ]);
    let mut params = BTreeMap::new();
    for node in &graph.nodes {
        params.insert(format!("{}.op", node.id), node.op.clone());
        for (name, value) in node.params.iter() {
            params.insert(format!("{}.{name}", node.id), shown(name, value));
        }
    }
    let overrides_meta = overrides
        .iter()
        .enumerate()
        .map(|(i, o)| {
            let text = o.argument();
            let redacted = match text.split_once('=') {
                Some((target, value)) if redact::is_secret_name(&o.param) || redact::is_from_env(value) => {
                    format!("{target}={}", cellflow_recording::REDACTED)
                }
                _ => text,
            };
            (format!("{i:03}"), redacted)
        })
        .collect();
    vec![
        (cellflow_recording::META_GRAPH.to_string(), graph_meta),
        (cellflow_recording::META_PARAMETERS.to_string(), params),
        (cellflow_recording::META_OVERRIDES.to_string(), overrides_meta),
    ]
}

fn shown(name: &str, value: &ParamValue) -> String {
    let text = value.to_string();
    if redact::is_secret_name(name) || redact::is_from_env(&text) {
        cellflow_recording::REDACTED.to_string()
    } else {
        text
    }
}

/// The Foxglove log level of an operator log line.
pub fn log_level(level: LogLevel) -> foxglove_level::Level {
    match level {
        LogLevel::Debug => foxglove_level::Level::Debug,
        LogLevel::Info => foxglove_level::Level::Info,
        LogLevel::Warn => foxglove_level::Level::Warning,
        LogLevel::Error => foxglove_level::Level::Error,
    }
}

pub use cellflow_recording::viewer::log_level as foxglove_level;

/// `recorded run.mcap: 1200 messages (56.1 MB) from 3 outputs, 0 dropped`.
pub fn summary_line(stats: &RecorderStats) -> String {
    let mut line = format!(
        "recorded {}: {} messages ({:.1} MB) from {} outputs, {} dropped",
        stats.path.display(),
        stats.written(),
        stats.bytes as f64 / 1e6,
        stats.ports.len(),
        stats.dropped()
    );
    let dropped: Vec<String> =
        stats.ports.iter().filter(|p| p.dropped > 0).map(|p| format!("{} {}", p.port, p.dropped)).collect();
    if !dropped.is_empty() {
        line.push_str(&format!(" ({}; the recorder queue was full)", dropped.join(", ")));
    }
    if stats.viewer_errors > 0 {
        line.push_str(&format!(", {} not convertible for viewers", stats.viewer_errors));
    }
    if let Some(failure) = &stats.failure {
        line.push_str(&format!("; the recorder stopped: {failure}"));
    }
    line
}

/// The recorder's counters as a JSON object (the JSON log's `recording` event).
pub fn stats_json(stats: &RecorderStats) -> serde_json::Value {
    serde_json::json!({
        "event": "recording",
        "path": stats.path.display().to_string(),
        "messages": stats.written(),
        "bytes": stats.bytes,
        "dropped": stats.dropped(),
        "viewer_errors": stats.viewer_errors,
        "failure": stats.failure,
        "ports": stats.ports.iter().map(|p| serde_json::json!({
            "port": p.port, "offered": p.offered, "written": p.written, "dropped": p.dropped,
        })).collect::<Vec<_>>(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_engine_and_the_recorder_take_the_same_words() {
        assert_eq!(record_choices::COMPRESSIONS, Compression::NAMES);
        assert_eq!(record_choices::ENCODINGS, ChannelEncoding::NAMES);
        assert_eq!(record_choices::POLICIES, OverflowPolicy::NAMES);
        assert_eq!(record_choices::IMAGES, ImageFormat::NAMES);
    }
}
