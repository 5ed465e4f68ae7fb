//! `cellflow replay FILE.mcap [GRAPH] [--topics ...] [--rate 1.0|max] [--start S] [--end S]`:
//! the downstream half of a recorded run, re-run offline on the recorded bytes.
//!
//! The graph (by default the one the file says it was recorded from) is loaded and checked as
//! usual; then the nodes that produced the replayed topics, and everything upstream of them, are
//! replaced by one `io/mcap-replay` node whose outputs are those topics, and every input that
//! read a replayed topic reads it from the replay node instead. An input that read something
//! the recording does not have is an error naming it.

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::process::ExitCode;

use cellflow_api::{ParamValue, Registry};
use cellflow_engine::loader::{GraphSource, load_graph};
use cellflow_engine::model::{Deployment, ErrorPolicy, Graph, InputSource, Node, NodeOutput};
use cellflow_engine::overrides::Override;
use cellflow_recording::{META_GRAPH, META_OVERRIDES, REDACTED, ReadMode, RecordingFile, native};

use crate::run::{LogFormat, LogLevelArg, RunSettings};

/// The id of the node that replays the file.
const REPLAY_NODE: &str = "replay";

#[derive(clap::Args)]
pub struct ReplayArgs {
    /// The recording.
    #[arg(value_name = "FILE.mcap")]
    file: PathBuf,
    /// The graph to replay into (default: the graph the file was recorded from).
    #[arg(value_name = "GRAPH")]
    graph: Option<PathBuf>,
    /// Topics to replay, comma-separated (default: every native topic in the file).
    #[arg(long, value_delimiter = ',')]
    topics: Vec<String>,
    /// Speed as a multiple of the recorded one, or `max` (as fast as the graph takes it).
    #[arg(long, default_value = "1.0")]
    rate: String,
    /// Skip the first S seconds of the recording.
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    start: f64,
    /// Stop S seconds after the recording's first message (default: the end).
    #[arg(long, value_name = "S")]
    end: Option<f64>,
    /// Override a parameter of the graph (repeatable).
    #[arg(long = "set", value_name = "NODE.PARAM=VALUE")]
    overrides: Vec<Override>,
    #[arg(long, value_enum, default_value_t = LogFormat::Text)]
    log_format: LogFormat,
    #[arg(long, value_enum, default_value_t = LogLevelArg::Info)]
    log_level: LogLevelArg,
    #[command(flatten)]
    record: crate::record::RecordArgs,
}

pub fn main(args: ReplayArgs) -> anyhow::Result<ExitCode> {
    let registry = cellflow_cli::builtin_registry();
    match prepare(&args, &registry) {
        Ok((graph, source)) => {
            let record = match crate::record::plan(&graph, &args.record) {
                Ok(record) => record,
                Err(problem) => {
                    eprintln!("error: {problem}");
                    return Ok(ExitCode::FAILURE);
                }
            };
            let settings = RunSettings {
                file: &source.path,
                text: source.text.clone(),
                overrides: &args.overrides,
                log_format: args.log_format,
                log_level: args.log_level,
                grace_period: std::time::Duration::from_secs(2),
                record,
            };
            crate::run::execute(&graph, &registry, settings)
        }
        Err(problem) => {
            eprintln!("error: {problem}");
            Ok(ExitCode::FAILURE)
        }
    }
}

fn prepare(args: &ReplayArgs, registry: &Registry) -> Result<(Graph, GraphSource), String> {
    let file = RecordingFile::open(&args.file).map_err(|e| e.to_string())?;
    let info = file.info(ReadMode::UpToTruncation).map_err(|e| e.to_string())?;
    // The recorded run's own `--set` overrides come first, so that the replay rebuilds the graph
    // the run had; the replay's overrides apply on top. Redacted (secret) values are not replayed.
    let mut overrides = Vec::new();
    let source = match &args.graph {
        Some(path) => GraphSource::read(path).map_err(|e| format!("{}: {e}", path.display()))?,
        None => {
            let meta = info.metadata(META_GRAPH).ok_or_else(|| {
                format!("{}: the file does not say which graph it was recorded from; name one", args.file.display())
            })?;
            for (_, argument) in info.metadata(META_OVERRIDES).into_iter().flatten() {
                if argument.ends_with(REDACTED) {
                    continue;
                }
                let recorded = Override::parse(argument)
                    .map_err(|e| format!("{}: recorded override `{argument}`: {e}", args.file.display()))?;
                overrides.push(recorded);
            }
            GraphSource {
                path: PathBuf::from(meta.get("path").cloned().unwrap_or_default()),
                text: meta.get("text").cloned().unwrap_or_default(),
            }
        }
    };
    overrides.extend(args.overrides.iter().cloned());
    let mut graph = load_graph(&source, registry, &overrides)
        .map_err(|d| format!("the graph does not load:\n{}", d.render_short()))?;
    // Recording the replay is asked for on the command line, not by the graph's own `record:`.
    graph.record = None;
    let natives: Vec<(String, String)> = info
        .channels
        .iter()
        .filter(|(c, _)| native::is_native(&c.message_encoding))
        .map(|(c, _)| (c.topic.clone(), c.schema_name.clone()))
        .collect();
    let topics: Vec<(String, String)> = if args.topics.is_empty() {
        natives.clone()
    } else {
        let mut chosen = Vec::new();
        for topic in &args.topics {
            let found = natives.iter().find(|(t, _)| t == topic).ok_or_else(|| {
                let have: Vec<&str> = natives.iter().map(|(t, _)| t.as_str()).collect();
                format!(
                    "--topics: `{topic}` is not a native channel of {} (it has: {})",
                    args.file.display(),
                    have.join(", ")
                )
            })?;
            chosen.push(found.clone());
        }
        chosen
    };
    let rate =
        match args.rate.as_str() {
            "max" => 0.0,
            text => text.parse::<f64>().ok().filter(|r| *r > 0.0 && *r <= 1000.0).ok_or_else(|| {
                format!("--rate: `{text}` is not `max` or a speed from 0 to 1000 (1.0 is as recorded)")
            })?,
        };
    let spec = &registry.get("io/mcap-replay").ok_or("this build has no io/mcap-replay")?.spec;
    let mut params = spec.default_params();
    params.set("path", ParamValue::String(args.file.display().to_string()));
    params.set("topics", ParamValue::List(topics.iter().map(|(t, _)| ParamValue::String(t.clone())).collect()));
    params.set("rate", ParamValue::Float(rate));
    params.set("start_s", ParamValue::Float(args.start.max(0.0)));
    params.set("end_s", ParamValue::Float(args.end.unwrap_or(0.0).max(0.0)));
    for (name, value) in params.iter() {
        if let Some(param) = spec.find_param(name) {
            param.ty.check_range(value).map_err(|e| format!("replay `{name}`: {e}"))?;
        }
    }
    let replay = Node {
        id: REPLAY_NODE.to_string(),
        op: spec.name.to_string(),
        params,
        inputs: vec![],
        outputs: topics.iter().map(|(t, ty)| NodeOutput { name: t.clone(), type_name: ty.clone() }).collect(),
        on_error: ErrorPolicy::StopGraph,
        deploy: Deployment::default(),
    };
    Ok((splice(graph, replay, &topics)?, source))
}

/// `graph` with the producers of `topics` and everything upstream of them replaced by `replay`.
fn splice(graph: Graph, replay: Node, topics: &[(String, String)]) -> Result<Graph, String> {
    if graph.is_multi_process() {
        return Err("replaying into a graph with `process:` groups is not supported yet".into());
    }
    if graph.node(REPLAY_NODE).is_some() {
        return Err(format!("the graph already has a node `{REPLAY_NODE}`; rename it to replay into this graph"));
    }
    let replayed: BTreeSet<&str> = topics.iter().map(|(t, _)| t.as_str()).collect();
    // Producers first, then every node upstream of a removed one.
    let mut removed: BTreeSet<String> =
        topics.iter().filter_map(|(t, _)| t.split_once('.').map(|(n, _)| n.to_string())).collect();
    for node in graph.nodes.iter().rev() {
        if removed.contains(&node.id) {
            for input in &node.inputs {
                if let InputSource::Node { node: from, .. } = &input.source {
                    removed.insert(from.clone());
                }
            }
        }
    }
    let mut nodes = vec![replay];
    for mut node in graph.nodes.into_iter().filter(|n| !removed.contains(&n.id)) {
        for input in &mut node.inputs {
            let InputSource::Node { node: from, output } = &input.source else { continue };
            if !removed.contains(from) {
                continue;
            }
            let topic = format!("{from}.{output}");
            if !replayed.contains(topic.as_str()) {
                let have: Vec<&str> = replayed.iter().copied().collect();
                return Err(format!(
                    "node `{}` reads `{topic}`, which the replay does not have (replayed: {}); record it or replay a smaller part",
                    node.id,
                    have.join(", ")
                ));
            }
            input.source = InputSource::Node { node: REPLAY_NODE.to_string(), output: topic };
        }
        nodes.push(node);
    }
    Ok(Graph { name: format!("{} (replay)", graph.name), nodes, record: None })
}
