//! Pass 1: the shape of a graph file, checked without the registry.
//!
//! Reads the position-carrying YAML tree into [`GraphDoc`], reporting keys the format does not
//! define (with the nearest valid one), keys reserved for later versions, values of the wrong
//! YAML kind, malformed node ids and input sources, and repeated keys (a repeated node id is
//! a repeated key of `nodes:`). What is malformed is reported and left out; everything else
//! is kept so that pass 2 can still check it.

use cellflow_api::QueuePolicy;

use super::DiagnosticSink;
use super::deployment;
use super::input_source::{self, SourceRef};
use super::nearest;
use super::yaml_tree::{Located, Position, YamlNode, YamlValue};
use crate::diagnostic::DiagnosticKind;
use crate::model::bounds::{MAX_QUEUE_DEPTH, MAX_SPIN_US};
use crate::model::{Deployment, ErrorPolicy, RestartPolicy};

/// The graph file, shape-checked.
#[derive(Debug, Default)]
pub(super) struct GraphDoc {
    pub name: Option<Located<String>>,
    /// In file order, first occurrence of each id only.
    pub nodes: Vec<NodeDoc>,
    /// The `record:` block, shape-checked; its topics are matched in pass 2.
    pub record: Option<RecordDoc>,
}

/// `record: { path, topics, encoding, encodings, compression, policy, queue, images }`.
#[derive(Debug)]
pub(super) struct RecordDoc {
    pub pos: Position,
    pub path: Option<Located<String>>,
    /// `None`: every output (`all`).
    pub topics: Option<Located<Vec<String>>>,
    pub encoding: String,
    /// (pattern, encoding) in file order.
    pub encodings: Vec<(String, String)>,
    pub compression: String,
    pub policy: String,
    pub queue: usize,
    pub images: String,
}

#[derive(Debug)]
pub(super) struct NodeDoc {
    pub id: Located<String>,
    pub op: Option<Located<String>>,
    /// Parameter name and its YAML value, in file order, not yet typed.
    pub params: Vec<(Located<String>, YamlNode)>,
    pub inputs: Vec<InputDoc>,
    pub on_error: ErrorPolicy,
    pub process: Option<Located<String>>,
    pub restart: Option<Located<RestartPolicy>>,
    /// `process` and the policy of that process, filled in once every node is read.
    pub deploy: Deployment,
    /// `outputs:` (output name and message type), for operators that take any outputs.
    pub outputs: Vec<(Located<String>, Located<String>)>,
}

#[derive(Debug)]
pub(super) struct InputDoc {
    pub port: Located<String>,
    /// `None` when the source was malformed (already reported).
    pub source: Option<SourceDoc>,
    pub queue: Option<usize>,
    pub policy: Option<QueuePolicy>,
    /// `policy: latest`: a feedback edge (queue 1, drop-oldest, outside the cycle check).
    pub feedback: bool,
    /// Where `queue` was written, if it was.
    pub queue_pos: Option<Position>,
    /// `spin_us`: how long a receiver across processes polls before it sleeps.
    pub spin_us: Option<u64>,
}

/// The `policy` of a feedback input.
pub(super) const LATEST: &str = "latest";

#[derive(Debug)]
pub(super) struct SourceDoc {
    pub source: SourceRef,
    /// Where the source text starts (the node part of `NODE.OUTPUT`).
    pub pos: Position,
    /// Where the `OUTPUT` part starts (same as `pos` for timers).
    pub output_pos: Position,
}

const TOP_FIELDS: &[&str] = &["graph", "description", "nodes", "record"];
const TOP_RESERVED: &[&str] = &[];
const NODE_FIELDS: &[&str] = &["op", "params", "inputs", "outputs", "on_error", "process", "restart"];
const RECORD_FIELDS: &[&str] = &["path", "topics", "encoding", "encodings", "compression", "policy", "queue", "images"];
const NODE_RESERVED: &[&str] = &["machine"];
const INPUT_FIELDS: &[&str] = &["from", "queue", "policy", "spin_us"];

pub(super) fn read(tree: &YamlNode, sink: &mut DiagnosticSink) -> GraphDoc {
    let mut doc = GraphDoc::default();
    let Some(_) = tree.as_map() else {
        let message = match tree.value {
            YamlValue::Null => "the graph file is empty".to_string(),
            ref other => format!("a graph file is a mapping, found {}", other.kind_name()),
        };
        let hint = "start with `graph: NAME` and `nodes:`".to_string();
        sink.error(DiagnosticKind::InvalidValue, tree.pos, message, Some(hint));
        return doc;
    };
    let mut saw_nodes = false;
    for (key, value) in known_fields(tree, TOP_FIELDS, TOP_RESERVED, "the graph file", sink) {
        match key.value.as_str() {
            "graph" => {
                doc.name = string_value(value, "graph", sink).map(|name| Located { value: name, pos: value.pos })
            }
            "description" => {
                let _ = string_value(value, "description", sink);
            }
            "nodes" => {
                saw_nodes = true;
                doc.nodes = read_nodes(value, sink);
            }
            "record" => doc.record = read_record(value, sink),
            _ => {}
        }
    }
    if doc.name.is_none() && !has_key(tree, "graph") {
        let hint = "add `graph: NAME` at the top; the name appears in status views and drawings".to_string();
        sink.error(DiagnosticKind::MissingField, tree.pos, "missing field `graph`", Some(hint));
    }
    if !saw_nodes {
        let hint = "add `nodes:` with at least one node, e.g. `nodes: { cam: { op: camera/replay } }`".to_string();
        sink.error(DiagnosticKind::MissingField, tree.pos, "missing field `nodes`", Some(hint));
    }
    doc
}

fn read_nodes(value: &YamlNode, sink: &mut DiagnosticSink) -> Vec<NodeDoc> {
    let mut nodes = Vec::new();
    match &value.value {
        YamlValue::Map(entries) if !entries.is_empty() => {}
        YamlValue::Map(_) | YamlValue::Null => {
            let hint = "add at least one node: `NODE_ID: { op: OPERATOR }`".to_string();
            sink.error(DiagnosticKind::InvalidValue, value.pos, "`nodes` is empty", Some(hint));
            return nodes;
        }
        other => {
            let message = format!("`nodes` should be a mapping of node id to node, found {}", other.kind_name());
            let hint = "write `nodes:` followed by indented `NODE_ID:` entries".to_string();
            sink.error(DiagnosticKind::InvalidValue, value.pos, message, Some(hint));
            return nodes;
        }
    }
    for (id, body) in unique_entries(value, "node id", sink) {
        check_node_id(&id, sink);
        nodes.push(read_node(id, body, sink));
    }
    deployment::check_groups(&nodes, sink);
    let deploys: Vec<Deployment> = nodes
        .iter()
        .map(|node| {
            let process = node.process.as_ref().map(|p| p.value.clone());
            let restart = process.as_deref().map(|p| deployment::policy_of(&nodes, p)).unwrap_or_default();
            Deployment { process, restart }
        })
        .collect();
    for (node, deploy) in nodes.iter_mut().zip(deploys) {
        node.deploy = deploy;
    }
    nodes
}

/// Node ids are `[a-z0-9][a-z0-9_-]*`: no dot, because `NODE.OUTPUT` splits at the dot.
fn check_node_id(id: &Located<String>, sink: &mut DiagnosticSink) {
    let mut chars = id.value.chars();
    let first_ok = chars.next().is_some_and(|c| c.is_ascii_lowercase() || c.is_ascii_digit());
    let rest_ok = chars.all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-');
    if !(first_ok && rest_ok) {
        let hint = "node ids are lowercase letters, digits, `_` and `-`, starting with a letter or digit \
                    (no dots: inputs write `NODE.OUTPUT`)"
            .to_string();
        sink.error(DiagnosticKind::InvalidValue, id.pos, format!("invalid node id `{}`", id.value), Some(hint));
    }
}

fn read_node(id: Located<String>, body: &YamlNode, sink: &mut DiagnosticSink) -> NodeDoc {
    let mut node = NodeDoc {
        id,
        op: None,
        params: Vec::new(),
        inputs: Vec::new(),
        on_error: ErrorPolicy::default(),
        process: None,
        restart: None,
        deploy: Deployment::default(),
        outputs: Vec::new(),
    };
    if body.as_map().is_none() {
        let message =
            format!("node `{}` should be a mapping with `op:`, found {}", node.id.value, body.value.kind_name());
        let hint = "write the node as `NODE_ID: { op: OPERATOR, params: {...}, inputs: {...} }`".to_string();
        sink.error(DiagnosticKind::InvalidValue, body.pos, message, Some(hint));
        return node;
    }
    let context = format!("node `{}`", node.id.value);
    let mut saw_op = false;
    for (key, value) in known_fields(body, NODE_FIELDS, NODE_RESERVED, &context, sink) {
        match key.value.as_str() {
            "op" => {
                saw_op = true;
                node.op = string_value(value, "op", sink).map(|op| Located { value: op, pos: value.pos });
            }
            "params" => {
                if let Some(()) = optional_mapping(value, "params", "parameter name to value", sink) {
                    node.params = unique_entries(value, "parameter", sink)
                        .into_iter()
                        .map(|(name, value)| (name, value.clone()))
                        .collect();
                }
            }
            "inputs" => {
                if let Some(()) = optional_mapping(value, "inputs", "input port to source", sink) {
                    for (port, source) in unique_entries(value, "input", sink) {
                        node.inputs.push(read_input(port, source, sink));
                    }
                }
            }
            "outputs" => {
                if let Some(()) = optional_mapping(value, "outputs", "output name to message type", sink) {
                    for (name, ty) in unique_entries(value, "output", sink) {
                        check_output_name(&name, sink);
                        if let Some(text) = string_value(ty, "an output's type", sink) {
                            node.outputs.push((name, Located { value: text, pos: ty.pos }));
                        }
                    }
                }
            }
            "process" => node.process = deployment::read_process(value, sink),
            "restart" => node.restart = deployment::read_restart(value, sink),
            "on_error" => {
                if let Some(text) = string_value(value, "on_error", sink) {
                    match ErrorPolicy::parse(&text) {
                        Some(policy) => node.on_error = policy,
                        None => {
                            let hint = format!("`on_error` is one of {}", nearest::quoted_list(&ErrorPolicy::NAMES));
                            let message = format!("unknown error policy `{text}`");
                            sink.error(DiagnosticKind::InvalidValue, value.pos, message, Some(hint));
                        }
                    }
                }
            }
            _ => {}
        }
    }
    if !saw_op {
        let message = format!("node `{}` is missing field `op`", node.id.value);
        let hint = "add `op: OPERATOR`; `cellflow ops` lists the operators".to_string();
        sink.error(DiagnosticKind::MissingField, node.id.pos, message, Some(hint));
    }
    node
}

/// Declared output names may hold dots (`camera.rgbd`, a replayed topic): inputs read them as
/// `NODE.camera.rgbd`, split at the first dot.
fn check_output_name(name: &Located<String>, sink: &mut DiagnosticSink) {
    let ok = !name.value.is_empty()
        && name.value.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || "_-.".contains(c))
        && !name.value.starts_with('.')
        && !name.value.ends_with('.');
    if !ok {
        let hint = "output names are lowercase letters, digits, `_`, `-` and inner dots".to_string();
        sink.error(DiagnosticKind::InvalidValue, name.pos, format!("invalid output name `{}`", name.value), Some(hint));
    }
}

fn read_record(value: &YamlNode, sink: &mut DiagnosticSink) -> Option<RecordDoc> {
    use crate::model::record_choices as choices;
    if value.as_map().is_none() {
        let message = format!("`record` should be a mapping, found {}", value.value.kind_name());
        let hint = "write `record: { path: run.mcap, topics: [camera.rgbd] }`".to_string();
        sink.error(DiagnosticKind::InvalidValue, value.pos, message, Some(hint));
        return None;
    }
    let mut record = RecordDoc {
        pos: value.pos,
        path: None,
        topics: None,
        encoding: choices::ENCODINGS[0].to_string(),
        encodings: Vec::new(),
        compression: choices::COMPRESSIONS[0].to_string(),
        policy: choices::POLICIES[0].to_string(),
        queue: choices::DEFAULT_QUEUE,
        images: choices::IMAGES[0].to_string(),
    };
    let choice = |field: &YamlNode, name: &str, allowed: &[&str], sink: &mut DiagnosticSink| -> Option<String> {
        let text = string_value(field, name, sink)?;
        if allowed.contains(&text.as_str()) {
            return Some(text);
        }
        let hint = format!("`{name}` is one of {}", nearest::quoted_list(allowed));
        sink.error(DiagnosticKind::InvalidValue, field.pos, format!("unknown {name} `{text}`"), Some(hint));
        None
    };
    let mut saw_path = false;
    for (key, field) in known_fields(value, RECORD_FIELDS, &[], "`record`", sink) {
        match key.value.as_str() {
            "path" => {
                saw_path = true;
                record.path = string_value(field, "path", sink).map(|p| Located { value: p, pos: field.pos });
            }
            "topics" => match &field.value {
                YamlValue::String(s) if s == "all" => {}
                YamlValue::Seq(items) => {
                    let topics: Vec<String> =
                        items.iter().filter_map(|item| string_value(item, "a topic", sink)).collect();
                    record.topics = Some(Located { value: topics, pos: field.pos });
                }
                other => {
                    let message = format!("`topics` should be `all` or a list of outputs, found {}", other.kind_name());
                    let hint = "write `topics: [camera.rgbd, \"tsdf.*\"]` (NODE.OUTPUT, `*` globs) or `topics: all`";
                    sink.error(DiagnosticKind::InvalidValue, field.pos, message, Some(hint.into()));
                }
            },
            "encoding" => {
                record.encoding = choice(field, "encoding", &choices::ENCODINGS, sink).unwrap_or(record.encoding)
            }
            "encodings" => {
                if let Some(()) = optional_mapping(field, "encodings", "output pattern to encoding", sink) {
                    for (pattern, encoding) in unique_entries(field, "pattern", sink) {
                        if let Some(e) = choice(encoding, "encoding", &choices::ENCODINGS, sink) {
                            record.encodings.push((pattern.value, e));
                        }
                    }
                }
            }
            "compression" => {
                record.compression =
                    choice(field, "compression", &choices::COMPRESSIONS, sink).unwrap_or(record.compression)
            }
            "policy" => record.policy = choice(field, "policy", &choices::POLICIES, sink).unwrap_or(record.policy),
            "images" => record.images = choice(field, "images", &choices::IMAGES, sink).unwrap_or(record.images),
            "queue" => match field.value {
                YamlValue::Int(depth) if (1..=MAX_QUEUE_DEPTH as i64).contains(&depth) => {
                    record.queue = usize::try_from(depth).unwrap_or(record.queue)
                }
                _ => {
                    let message =
                        format!("`queue` should be an integer from 1 to {MAX_QUEUE_DEPTH}, found {}", field.shown());
                    let hint = "how many messages wait for the recorder before `policy` applies".to_string();
                    sink.error(DiagnosticKind::InvalidValue, field.pos, message, Some(hint));
                }
            },
            _ => {}
        }
    }
    if !saw_path {
        let hint = "add `path: FILE.mcap` (relative to the graph file)".to_string();
        sink.error(DiagnosticKind::MissingField, value.pos, "`record` is missing field `path`", Some(hint));
    }
    Some(record)
}

fn read_input(port: Located<String>, value: &YamlNode, sink: &mut DiagnosticSink) -> InputDoc {
    let mut input =
        InputDoc { port, source: None, queue: None, policy: None, feedback: false, queue_pos: None, spin_us: None };
    match &value.value {
        YamlValue::String(text) => input.source = source(value, text, sink),
        YamlValue::Map(_) => {
            let context = format!("input `{}`", input.port.value);
            let mut saw_from = false;
            for (key, field) in known_fields(value, INPUT_FIELDS, &[], &context, sink) {
                match key.value.as_str() {
                    "from" => {
                        saw_from = true;
                        if let Some(text) = string_value(field, "from", sink) {
                            input.source = source(field, &text, sink);
                        }
                    }
                    "queue" => match field.value {
                        YamlValue::Int(depth) if (1..=MAX_QUEUE_DEPTH as i64).contains(&depth) => {
                            input.queue = usize::try_from(depth).ok();
                            input.queue_pos = Some(field.pos);
                        }
                        _ => {
                            let message = format!(
                                "`queue` should be an integer from 1 to {MAX_QUEUE_DEPTH}, found {}",
                                field.shown()
                            );
                            let hint = "the queue depth is how many messages wait for this input".to_string();
                            sink.error(DiagnosticKind::InvalidValue, field.pos, message, Some(hint));
                        }
                    },
                    "spin_us" => match field.value {
                        YamlValue::Int(us) if (0..=MAX_SPIN_US as i64).contains(&us) => {
                            input.spin_us = u64::try_from(us).ok()
                        }
                        _ => {
                            let message = format!(
                                "`spin_us` should be an integer from 0 to {MAX_SPIN_US}, found {}",
                                field.shown()
                            );
                            let hint =
                                "microseconds a receiver in another process polls before it sleeps (0: sleep at once)";
                            sink.error(DiagnosticKind::InvalidValue, field.pos, message, Some(hint.to_string()));
                        }
                    },
                    "policy" => {
                        if let Some(text) = string_value(field, "policy", sink) {
                            match QueuePolicy::parse(&text) {
                                Some(policy) => input.policy = Some(policy),
                                None if text == LATEST => {
                                    input.policy = Some(QueuePolicy::DropOldest);
                                    input.feedback = true;
                                }
                                None => {
                                    let message = format!("unknown queue policy `{text}`");
                                    let hint = "`policy` is `drop-oldest` (sensor streams), `block` (commands) or `latest` (a feedback edge that holds only the newest message)";
                                    sink.error(DiagnosticKind::InvalidValue, field.pos, message, Some(hint.into()));
                                }
                            }
                        }
                    }
                    _ => {}
                }
            }
            if let (true, Some(depth), Some(pos)) = (input.feedback, input.queue, input.queue_pos)
                && depth != 1
            {
                let message = format!("input `{}` has `policy: latest` and `queue: {depth}`", input.port.value);
                let hint = "a `latest` input holds exactly one message: leave `queue` out or write `queue: 1`";
                sink.error(DiagnosticKind::InvalidValue, pos, message, Some(hint.into()));
            }
            if !saw_from {
                let message = format!("input `{}` is missing field `from`", input.port.value);
                let hint = "write `{ from: NODE.OUTPUT, queue: N, policy: drop-oldest }`".to_string();
                sink.error(DiagnosticKind::MissingField, input.port.pos, message, Some(hint));
            }
        }
        other => {
            let message = format!("input `{}` should name a source, found {}", input.port.value, other.kind_name());
            let hint = "write `NODE.OUTPUT`, `timer/100ms`, or `{ from: NODE.OUTPUT, queue: N, policy: P }`";
            sink.error(DiagnosticKind::InvalidValue, value.pos, message, Some(hint.into()));
        }
    }
    input
}

fn source(node: &YamlNode, text: &str, sink: &mut DiagnosticSink) -> Option<SourceDoc> {
    match input_source::parse(text) {
        Ok(source) => {
            let output_pos = match &source {
                SourceRef::Node { node: id, output } => {
                    inner_position(node, text, id.chars().count() + 1, output.chars().count())
                }
                SourceRef::Timer(_) => node.pos,
            };
            let pos = match &source {
                SourceRef::Node { node: id, .. } => inner_position(node, text, 0, id.chars().count()),
                SourceRef::Timer(_) => node.pos,
            };
            Some(SourceDoc { source, pos, output_pos })
        }
        Err(err) => {
            sink.error(DiagnosticKind::InvalidValue, node.pos, err.message, Some(err.hint));
            None
        }
    }
}

/// The position of the characters `offset..offset + len` of the string scalar `node`, whose
/// value is `text`. A quoted scalar's span is longer than its value by the quotes.
fn inner_position(node: &YamlNode, text: &str, offset: usize, len: usize) -> Position {
    let quoted = node.pos.len as usize > text.chars().count();
    let shift = offset + usize::from(quoted);
    Position {
        line: node.pos.line,
        column: node.pos.column.saturating_add(u32::try_from(shift).unwrap_or(0)),
        len: u32::try_from(len).unwrap_or(0),
    }
}

/// The entries of a mapping with string keys, each key once: a repeated key is reported with
/// where it was first written, and its later value is left out.
fn unique_entries<'t>(
    map: &'t YamlNode,
    what: &str,
    sink: &mut DiagnosticSink,
) -> Vec<(Located<String>, &'t YamlNode)> {
    let mut out: Vec<(Located<String>, &'t YamlNode)> = Vec::new();
    for (key, value) in map.as_map().unwrap_or_default() {
        let Some(text) = key.key_text() else {
            let message = format!("expected a {what} as key, found {}", key.value.kind_name());
            sink.error(DiagnosticKind::InvalidValue, key.pos, message, None);
            continue;
        };
        if let Some((first, _)) = out.iter().find(|(k, _)| k.value == text) {
            let message = format!("duplicate {what} `{text}`");
            let hint = format!(
                "`{text}` is first written at line {}, column {}; each {what} may appear once",
                first.pos.line, first.pos.column
            );
            sink.error(DiagnosticKind::DuplicateKey, key.pos, message, Some(hint));
            continue;
        }
        out.push((Located { value: text, pos: key.pos }, value));
    }
    out
}

/// The entries of `map` whose keys are in `fields`; unknown and reserved keys are reported.
fn known_fields<'t>(
    map: &'t YamlNode,
    fields: &[&str],
    reserved: &[&str],
    context: &str,
    sink: &mut DiagnosticSink,
) -> Vec<(Located<String>, &'t YamlNode)> {
    let mut out = Vec::new();
    for (key, value) in unique_entries(map, "key", sink) {
        if fields.contains(&key.value.as_str()) {
            out.push((key, value));
        } else if reserved.contains(&key.value.as_str()) {
            let message = format!("field `{}` is not supported yet", key.value);
            sink.error(DiagnosticKind::UnsupportedField, key.pos, message, Some(reserved_hint(&key.value)));
        } else {
            let message = format!("unknown field `{}` in {context}", key.value);
            let hint = nearest::suggestion(&key.value, fields.iter().copied(), "valid fields", "");
            sink.error(DiagnosticKind::UnknownField, key.pos, message, Some(hint));
        }
    }
    out
}

fn reserved_hint(key: &str) -> String {
    let what = match key {
        "machine" => "placing nodes on other hosts",
        _ => "this field",
    };
    format!("{what} is planned but not implemented; remove `{key}:` for now")
}

fn has_key(map: &YamlNode, name: &str) -> bool {
    map.as_map().unwrap_or_default().iter().any(|(k, _)| k.as_str() == Some(name))
}

/// A string value, or a reported problem.
fn string_value(value: &YamlNode, field: &str, sink: &mut DiagnosticSink) -> Option<String> {
    match &value.value {
        YamlValue::String(s) => Some(s.clone()),
        other => {
            let message = format!("`{field}` should be a string, found {}", other.kind_name());
            sink.error(DiagnosticKind::InvalidValue, value.pos, message, Some("quote the value".into()));
            None
        }
    }
}

/// `Some(())` when `value` is a mapping; null counts as an empty mapping and gives `None`
/// without a problem.
fn optional_mapping(value: &YamlNode, field: &str, of: &str, sink: &mut DiagnosticSink) -> Option<()> {
    match &value.value {
        YamlValue::Map(_) => Some(()),
        YamlValue::Null => None,
        other => {
            let message = format!("`{field}` should be a mapping of {of}, found {}", other.kind_name());
            let hint = format!("write `{field}: {{ NAME: VALUE, ... }}` or indented `NAME: VALUE` lines");
            sink.error(DiagnosticKind::InvalidValue, value.pos, message, Some(hint));
            None
        }
    }
}
