//! Pass 2: a shape-checked graph file against the operator registry.
//!
//! Per node: the operator exists; every parameter is declared, typed and in range, `--set`
//! overrides applied, defaults filled in, required ones present, relative paths resolved;
//! every input port is declared (or the operator takes variadic inputs) and every required
//! one is wired. Across nodes: every input reads from an existing node and output; the inputs
//! form no cycle, except through feedback inputs (`policy: latest`), which are left out of the
//! order; and, in topological order, every input receives the message type it declares
//! (`SameAs` outputs take the type wired to their input), feedback inputs last. A problem in one node does
//! not hide problems in others: what cannot be checked because of an earlier problem (the
//! ports of an unknown operator) is skipped, not reported twice.

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap, HashMap};
use std::path::{Path, PathBuf};
use std::time::Duration;

use cellflow_api::{OperatorSpec, ParamType, ParamValue, Params, PortSpec, PortType, QueuePolicy, Registry};
use cellflow_schemas::type_names;

use super::DiagnosticSink;
use super::document::{GraphDoc, InputDoc, NodeDoc, RecordDoc};
use super::input_source::SourceRef;
use super::nearest::{quoted_list, suggestion};
use super::param_value::{self, ParamProblem, ProblemKind};
use super::yaml_tree::{self, Position, YamlNode, YamlValue};
use crate::diagnostic::DiagnosticKind;
use crate::model::{Graph, InputSource, Node, NodeInput, NodeOutput, RecordSpec};
use crate::overrides::Override;

/// The message type name recorded for an output whose type cannot be known before running
/// (an `Any` output, or a `SameAs` output whose input is not wired).
const UNKNOWN_TYPE: &str = "any";

/// Queue depth and policy of a variadic input the graph file does not configure.
const VARIADIC_QUEUE: usize = 4;
const VARIADIC_POLICY: QueuePolicy = QueuePolicy::Block;

/// One node while it is being resolved.
struct NodeState<'a> {
    doc: &'a NodeDoc,
    spec: Option<&'a OperatorSpec>,
    params: Params,
    /// Indices of the upstream node of each input in `doc.inputs` (None for timers, malformed
    /// sources, unknown nodes and feedback inputs).
    upstream: Vec<Option<usize>>,
    /// The upstream node of each feedback input (`policy: latest`), kept out of the cycle check
    /// and the topological order.
    feedback_upstream: Vec<Option<usize>>,
    /// Resolved type of each input in `doc.inputs` (None: unknown because of another problem).
    input_types: Vec<Option<String>>,
    /// The node's output ports: the spec's, or those the file declares for an operator with
    /// variadic outputs.
    outputs: Vec<(String, PortType)>,
    /// Resolved type of each output in `outputs`.
    output_types: Vec<Option<String>>,
}

impl NodeState<'_> {
    fn output_index(&self, name: &str) -> Option<usize> {
        self.outputs.iter().position(|(n, _)| n == name)
    }
}

pub(super) fn resolve(
    doc: &GraphDoc,
    registry: &Registry,
    overrides: &[Override],
    base_dir: &Path,
    sink: &mut DiagnosticSink,
) -> Option<Graph> {
    let index: HashMap<&str, usize> = doc.nodes.iter().enumerate().map(|(i, n)| (n.id.value.as_str(), i)).collect();
    let ids: Vec<&str> = doc.nodes.iter().map(|n| n.id.value.as_str()).collect();
    // Each override with its 1-based argument number, which diagnostics use as the line.
    let mut by_node: Vec<Vec<(usize, &Override)>> = vec![Vec::new(); doc.nodes.len()];
    for (number, o) in (1..).zip(overrides) {
        match index.get(o.node.as_str()) {
            Some(&i) => by_node[i].push((number, o)),
            None => {
                let hint = suggestion(&o.node, ids.iter().copied(), "nodes in this graph", "");
                let len = o.node.chars().count() as u32;
                let message = format!("`--set`: no node `{}` in this graph", o.node);
                sink.override_error(number, o.argument(), 1, len, message, Some(hint));
            }
        }
    }

    let mut states: Vec<NodeState> = doc
        .nodes
        .iter()
        .zip(&by_node)
        .map(|(node, node_overrides)| resolve_node(node, registry, node_overrides, base_dir, sink))
        .collect();

    link_upstream(&mut states, &index, &ids, sink);
    check_outputs_exist(&states, sink);
    let order = topological_order(&states, sink);
    resolve_types(&mut states, &order, registry, sink);

    let name = doc.name.as_ref()?.value.clone();
    if !sink.is_empty() || order.len() != states.len() {
        return None;
    }
    let nodes = order.iter().map(|&i| build_node(&states, i)).collect::<Option<Vec<Node>>>()?;
    let mut graph = Graph { name, nodes, record: None };
    if let Some(record) = &doc.record {
        graph.record = Some(resolve_record(&graph, record, base_dir, sink)?);
    }
    sink.is_empty().then_some(graph)
}

/// The `record:` block against the built graph: every topic pattern must name an output.
fn resolve_record(graph: &Graph, record: &RecordDoc, base_dir: &Path, sink: &mut DiagnosticSink) -> Option<RecordSpec> {
    let path = record.path.as_ref()?;
    let patterns = record.topics.as_ref().map_or_else(|| vec!["all".to_string()], |t| t.value.clone());
    match graph.select_outputs(&patterns, &record.encoding, &record.encodings) {
        Ok(ports) => Some(RecordSpec {
            path: PathBuf::from(resolve_file_path(base_dir, &path.value)),
            ports,
            compression: record.compression.clone(),
            policy: record.policy.clone(),
            queue: record.queue,
            images: record.images.clone(),
        }),
        Err(problem) => {
            let pos = record.topics.as_ref().map_or(record.pos, |t| t.pos);
            let hint = "topics are `NODE.OUTPUT`, with `*` and `?` globs, or `all`".to_string();
            sink.error(DiagnosticKind::UnknownOutput, pos, format!("`record`: {problem}"), Some(hint));
            None
        }
    }
}

fn resolve_node<'a>(
    doc: &'a NodeDoc,
    registry: &'a Registry,
    overrides: &[(usize, &Override)],
    base_dir: &Path,
    sink: &mut DiagnosticSink,
) -> NodeState<'a> {
    let spec = doc.op.as_ref().and_then(|op| match registry.get(&op.value) {
        Some(entry) => Some(&entry.spec),
        None => {
            let hint = super::operator_hint(registry, &op.value);
            sink.error(DiagnosticKind::UnknownOperator, op.pos, format!("unknown operator `{}`", op.value), Some(hint));
            None
        }
    });
    let mut state = NodeState {
        doc,
        spec,
        params: Params::new(),
        upstream: vec![None; doc.inputs.len()],
        feedback_upstream: vec![None; doc.inputs.len()],
        input_types: vec![None; doc.inputs.len()],
        outputs: Vec::new(),
        output_types: Vec::new(),
    };
    // Without an operator there is nothing to check parameters, ports or overrides against;
    // the unknown operator is reported already.
    let Some(spec) = spec else { return state };
    state.params = resolve_params(doc, spec, overrides, base_dir, sink);
    check_inputs(doc, spec, sink);
    state.outputs = declared_outputs(doc, spec, sink);
    state.output_types = vec![None; state.outputs.len()];
    state
}

/// The spec's outputs, or, for an operator with variadic outputs, the file's `outputs:`.
fn declared_outputs(doc: &NodeDoc, spec: &OperatorSpec, sink: &mut DiagnosticSink) -> Vec<(String, PortType)> {
    if !spec.variadic_outputs {
        if let Some((name, _)) = doc.outputs.first() {
            let message = format!("`{}` has fixed outputs; `outputs:` is only for operators that take any", spec.name);
            let names: Vec<&str> = spec.outputs.iter().map(|p| p.name).collect();
            let hint = format!("its outputs are {}; remove `outputs:`", quoted_list(&names));
            sink.error(DiagnosticKind::UnknownField, name.pos, message, Some(hint));
        }
        return spec.outputs.iter().map(|p| (p.name.to_string(), p.ty.clone())).collect();
    }
    let mut outputs = Vec::new();
    for (name, ty) in &doc.outputs {
        let port = if ty.value == UNKNOWN_TYPE {
            PortType::Any
        } else if ty.value.contains('/') && !ty.value.starts_with('/') && !ty.value.ends_with('/') {
            PortType::Named(crate::model::intern(&ty.value))
        } else {
            let message = format!("`{}` is not a message type name", ty.value);
            let hint = "message types are written `cellflow/Image`, `cellflow/RgbdFrame`, ...".to_string();
            sink.error(DiagnosticKind::InvalidValue, ty.pos, message, Some(hint));
            continue;
        };
        outputs.push((name.value.clone(), port));
    }
    if outputs.is_empty() && doc.outputs.is_empty() {
        let message = format!("node `{}` (`{}`) declares no outputs", doc.id.value, spec.name);
        let hint = "add `outputs: { NAME: TYPE }`, e.g. `outputs: { camera.rgbd: cellflow/RgbdFrame }`".to_string();
        sink.error(DiagnosticKind::MissingField, doc.id.pos, message, Some(hint));
    }
    outputs
}

fn resolve_params(
    doc: &NodeDoc,
    spec: &OperatorSpec,
    overrides: &[(usize, &Override)],
    base_dir: &Path,
    sink: &mut DiagnosticSink,
) -> Params {
    let node = &doc.id.value;
    let mut values: BTreeMap<&str, ParamValue> = BTreeMap::new();
    // Parameters the user wrote (valid or not): a bad value is reported once, not also as missing.
    let mut written: Vec<&str> = Vec::new();
    let param_names = || spec.params.iter().map(|p| p.name);

    for (name, value) in &doc.params {
        let Some(param) = spec.find_param(&name.value) else {
            let message = format!("unknown parameter `{}` for `{}`", name.value, spec.name);
            let hint = suggestion(&name.value, param_names(), &format!("`{}` has parameters", spec.name), "");
            sink.error(DiagnosticKind::UnknownParam, name.pos, message, Some(hint));
            continue;
        };
        written.push(param.name);
        match param_value::typed(param, value) {
            Ok(typed) => {
                let typed = match (&param.ty, typed) {
                    (ParamType::Path, ParamValue::String(path)) => {
                        ParamValue::String(resolve_file_path(base_dir, &path))
                    }
                    (_, typed) => typed,
                };
                values.insert(param.name, typed);
            }
            Err(problem) => report_param_problem(sink, node, param.name, value.pos, problem),
        }
    }

    for &(number, o) in overrides {
        let argument = o.argument();
        let Some(param) = spec.find_param(&o.param) else {
            let message = format!("`--set`: node `{node}` (`{}`) has no parameter `{}`", spec.name, o.param);
            let hint = suggestion(&o.param, param_names(), &format!("`{}` has parameters", spec.name), "");
            sink.override_error(
                number,
                argument,
                o.param_column(),
                o.param.chars().count() as u32,
                message,
                Some(hint),
            );
            continue;
        };
        written.push(param.name);
        let value_len = o.value.chars().count() as u32;
        let value = match override_value(&o.value) {
            Ok(value) => value,
            Err(reason) => {
                let message = format!("`--set`: value for `{node}.{}` {reason}", param.name);
                let hint = param_value::describe(param);
                sink.override_error(number, argument, o.value_column(), value_len, message, Some(hint));
                continue;
            }
        };
        match param_value::typed(param, &value) {
            // A relative path given on the command line is relative to the current directory,
            // so it is kept as written (see docs/decisions.md).
            Ok(typed) => {
                values.insert(param.name, typed);
            }
            Err(problem) => {
                // An element's position is within the value text, which starts at `value_column`.
                let (column, len) = match problem.at {
                    Some(at) if at.line == 1 => (o.value_column() + at.column.saturating_sub(1), at.len.max(1)),
                    _ => (o.value_column(), value_len),
                };
                let (message, hint) = param_problem_text(node, param.name, problem);
                sink.override_error(number, argument, column, len, format!("`--set`: {message}"), Some(hint));
            }
        }
    }

    let mut params = Params::new();
    for param in &spec.params {
        match (values.remove(param.name), &param.default) {
            (Some(value), _) => {
                params.set(param.name, value);
            }
            (None, Some(default)) => {
                params.set(param.name, default.clone());
            }
            (None, None) if written.contains(&param.name) => {}
            (None, None) => {
                let message = format!("node `{node}` is missing required parameter `{}`", param.name);
                let hint = format!("add it under `params:`; {}", param_value::describe(param));
                sink.error(DiagnosticKind::MissingParam, doc.id.pos, message, Some(hint));
            }
        }
    }
    params
}

/// A `--set` value read as one YAML value, so `30` is an integer, `true` a boolean and
/// `[0, 1.5, 3]` a sequence, exactly as in the file; positions in it are columns of the value
/// text. An empty value is the empty string (which path parameters read as "unset").
fn override_value(text: &str) -> Result<YamlNode, String> {
    if text.trim().is_empty() {
        return Ok(YamlNode { value: YamlValue::String(String::new()), pos: Position { line: 1, column: 1, len: 0 } });
    }
    match yaml_tree::parse(text) {
        Ok(node) => match node.value {
            YamlValue::Map(_) => {
                Err(format!("is {}; `--set` takes a single value or a sequence `[a, b, c]`", node.value.kind_name()))
            }
            _ => Ok(node),
        },
        Err(err) => Err(format!("is not a valid YAML value ({})", err.message)),
    }
}

/// A relative path written in the graph file is relative to the file's folder, so a graph and
/// its data can move together.
fn resolve_file_path(base_dir: &Path, path: &str) -> String {
    if path.is_empty() || Path::new(path).is_absolute() {
        return path.to_string();
    }
    lexically_normal(&base_dir.join(path)).display().to_string()
}

/// Folds `.` and `dir/..` without touching the file system, so `graphs/../out` is shown and used
/// as `out`. (A symlinked `dir` would make `dir/..` point elsewhere; graph folders are not
/// expected to be symlinks, and a path that starts with `..` is kept as written.)
fn lexically_normal(path: &Path) -> PathBuf {
    use std::path::Component;
    let mut out: Vec<Component<'_>> = Vec::new();
    for component in path.components() {
        match component {
            Component::CurDir => {}
            Component::ParentDir if matches!(out.last(), Some(Component::Normal(_))) => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    if out.is_empty() { PathBuf::from(".") } else { out.iter().collect() }
}

fn param_problem_text(node: &str, param: &str, problem: ParamProblem) -> (String, String) {
    (format!("parameter `{param}` of node `{node}` {}", problem.what), problem.hint)
}

/// Reports a parameter's problem at the element it is in, or at the whole value.
fn report_param_problem(sink: &mut DiagnosticSink, node: &str, param: &str, pos: Position, problem: ParamProblem) {
    let kind = match problem.kind {
        ProblemKind::WrongType => DiagnosticKind::ParamType,
        ProblemKind::OutOfRange => DiagnosticKind::ParamRange,
    };
    let pos = problem.at.unwrap_or(pos);
    let (message, hint) = param_problem_text(node, param, problem);
    sink.error(kind, pos, message, Some(hint));
}

/// The declared port an input of this name connects to, or the variadic port type.
fn input_port<'s>(spec: &'s OperatorSpec, name: &str) -> Option<InputPort<'s>> {
    match (spec.find_input(name), &spec.variadic_inputs) {
        (Some(port), _) => Some(InputPort::Declared(port)),
        (None, Some(ty)) => Some(InputPort::Variadic(ty)),
        (None, None) => None,
    }
}

enum InputPort<'s> {
    Declared(&'s PortSpec),
    Variadic(&'s PortType),
}

impl InputPort<'_> {
    fn ty(&self) -> &PortType {
        match self {
            InputPort::Declared(port) => &port.ty,
            InputPort::Variadic(ty) => ty,
        }
    }
}

fn check_inputs(doc: &NodeDoc, spec: &OperatorSpec, sink: &mut DiagnosticSink) {
    for input in &doc.inputs {
        if input_port(spec, &input.port.value).is_none() {
            let message = format!("unknown input `{}` for `{}`", input.port.value, spec.name);
            let names = spec.inputs.iter().map(|p| p.name);
            let hint = suggestion(&input.port.value, names, &format!("`{}` has inputs", spec.name), "");
            sink.error(DiagnosticKind::UnknownInput, input.port.pos, message, Some(hint));
        }
    }
    for port in spec.inputs.iter().filter(|p| p.required) {
        if !doc.inputs.iter().any(|i| i.port.value == port.name) {
            let message = format!("node `{}` is missing required input `{}`", doc.id.value, port.name);
            let hint =
                format!("wire it under `inputs:`, e.g. `{}: NODE.OUTPUT`; it takes {}", port.name, port.ty.describe());
            sink.error(DiagnosticKind::MissingInput, doc.id.pos, message, Some(hint));
        }
    }
}

/// Finds the upstream node of every node-sourced input, reporting sources that name no node.
fn link_upstream(states: &mut [NodeState], index: &HashMap<&str, usize>, ids: &[&str], sink: &mut DiagnosticSink) {
    for state in states.iter_mut() {
        for (k, input) in state.doc.inputs.iter().enumerate() {
            let Some(source) = &input.source else { continue };
            match &source.source {
                SourceRef::Node { node, .. } => match index.get(node.as_str()) {
                    Some(&j) if input.feedback => state.feedback_upstream[k] = Some(j),
                    Some(&j) => state.upstream[k] = Some(j),
                    None => {
                        let message = format!(
                            "input `{}` of node `{}` reads from unknown node `{node}`",
                            input.port.value, state.doc.id.value
                        );
                        let hint = suggestion(node, ids.iter().copied(), "nodes in this graph", "");
                        sink.error(DiagnosticKind::UnknownSourceNode, source.pos, message, Some(hint));
                    }
                },
                SourceRef::Timer(_) => state.input_types[k] = Some(type_names::TICK.to_string()),
            }
        }
    }
}

fn check_outputs_exist(states: &[NodeState], sink: &mut DiagnosticSink) {
    for state in states {
        for (k, input) in state.doc.inputs.iter().enumerate() {
            let (Some(j), Some(source)) = (state.upstream[k].or(state.feedback_upstream[k]), &input.source) else {
                continue;
            };
            let SourceRef::Node { node, output } = &source.source else { continue };
            let Some(upstream_spec) = states[j].spec else { continue };
            if states[j].output_index(output).is_none() {
                let message = format!("node `{node}` (`{}`) has no output `{output}`", upstream_spec.name);
                let names = states[j].outputs.iter().map(|(n, _)| n.as_str());
                let hint = suggestion(output, names, &format!("`{}` has outputs", upstream_spec.name), "");
                sink.error(DiagnosticKind::UnknownOutput, source.output_pos, message, Some(hint));
            }
        }
    }
}

/// Kahn's algorithm, taking the earliest node in file order whenever several are ready, so the
/// order is stable. Nodes on or behind a cycle are left out; each cycle is reported once.
fn topological_order(states: &[NodeState], sink: &mut DiagnosticSink) -> Vec<usize> {
    let n = states.len();
    let mut indegree = vec![0usize; n];
    let mut downstream: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (i, state) in states.iter().enumerate() {
        for &j in state.upstream.iter().flatten() {
            indegree[i] += 1;
            downstream[j].push(i);
        }
    }
    let mut ready: BinaryHeap<Reverse<usize>> = (0..n).filter(|&i| indegree[i] == 0).map(Reverse).collect();
    let mut order = Vec::with_capacity(n);
    while let Some(Reverse(i)) = ready.pop() {
        order.push(i);
        for &d in &downstream[i] {
            indegree[d] -= 1;
            if indegree[d] == 0 {
                ready.push(Reverse(d));
            }
        }
    }
    if order.len() < n {
        report_cycles(states, &indegree, sink);
    }
    order
}

/// Reports each cycle among the nodes Kahn's algorithm could not order, once, at the input
/// that closes it, with the path in data-flow order.
fn report_cycles(states: &[NodeState], indegree: &[usize], sink: &mut DiagnosticSink) {
    let mut reported = vec![false; states.len()];
    for start in 0..states.len() {
        if indegree[start] == 0 || reported[start] {
            continue;
        }
        // Walk upstream from `start` through unordered nodes until a node repeats: that is a
        // cycle (every unordered node has an unordered upstream, so the walk cannot end).
        let mut path = vec![start];
        let cycle_start = loop {
            let current = *path.last().unwrap_or(&start);
            let Some(j) = states[current].upstream.iter().flatten().copied().find(|&j| indegree[j] > 0) else {
                break None;
            };
            if let Some(pos) = path.iter().position(|&p| p == j) {
                break Some(pos);
            }
            path.push(j);
        };
        let Some(cycle_start) = cycle_start else { continue };
        let cycle = &path[cycle_start..];
        if cycle.iter().any(|&c| reported[c]) {
            continue;
        }
        for &c in cycle {
            reported[c] = true;
        }
        // `cycle` runs upstream; show it the way data flows, starting at its earliest node in
        // the file, and point at that node's input that closes the cycle.
        let mut flow: Vec<usize> = cycle.iter().rev().copied().collect();
        let earliest = flow.iter().enumerate().min_by_key(|(_, c)| **c).map_or(0, |(t, _)| t);
        flow.rotate_left(earliest);
        let first = flow[0];
        let last = flow[flow.len() - 1];
        let mut names: Vec<&str> = flow.iter().map(|&c| states[c].doc.id.value.as_str()).collect();
        names.push(names[0]);
        let closing =
            states[first].upstream.iter().position(|u| *u == Some(last)).map(|k| &states[first].doc.inputs[k]);
        let pos =
            closing.map_or(states[first].doc.id.pos, |input| input.source.as_ref().map_or(input.port.pos, |s| s.pos));
        let message = if flow.len() == 1 {
            format!("node `{}` reads its own output (cycle: {})", names[0], names.join(" -> "))
        } else {
            format!("the inputs form a cycle: {}", names.join(" -> "))
        };
        let hint = "a cycle needs a feedback edge: mark one of these inputs `{ from: NODE.OUTPUT, policy: latest }` (it holds only the newest message and never blocks), or remove it".to_string();
        sink.error(DiagnosticKind::Cycle, pos, message, Some(hint));
    }
}

/// In topological order: the type each input receives, checked against its port, and the
/// type each output carries; then the feedback inputs, whose upstream may come later in that
/// order (a pass-through output of a feedback input is typed `any`).
fn resolve_types(states: &mut [NodeState], order: &[usize], registry: &Registry, sink: &mut DiagnosticSink) {
    for &i in order {
        for k in 0..states[i].doc.inputs.len() {
            if states[i].feedback_upstream[k].is_some() {
                states[i].input_types[k] = Some(UNKNOWN_TYPE.to_string());
            }
        }
        let Some(spec) = states[i].spec else { continue };
        let doc = states[i].doc;
        for (k, input) in doc.inputs.iter().enumerate() {
            let (Some(j), Some(source)) = (states[i].upstream[k], &input.source) else { continue };
            let SourceRef::Node { output, .. } = &source.source else { continue };
            let received =
                states[j].output_index(output).and_then(|o| states[j].output_types.get(o).cloned().flatten());
            states[i].input_types[k] = received;
        }
        let state = &states[i];
        for (k, input) in state.doc.inputs.iter().enumerate() {
            let (Some(port), Some(received)) = (input_port(spec, &input.port.value), &state.input_types[k]) else {
                continue;
            };
            check_type(states, i, input, port.ty(), received, registry, sink);
        }
        let outputs: Vec<Option<String>> = state
            .outputs
            .iter()
            .map(|(_, ty)| match ty {
                PortType::Named(name) => Some((*name).to_string()),
                PortType::Any => Some(UNKNOWN_TYPE.to_string()),
                PortType::SameAs(input) => match state.doc.inputs.iter().position(|x| x.port.value == *input) {
                    Some(k) => state.input_types[k].clone(),
                    None => Some(UNKNOWN_TYPE.to_string()),
                },
            })
            .collect();
        states[i].output_types = outputs;
    }
    for &i in order {
        let Some(spec) = states[i].spec else { continue };
        let doc = states[i].doc;
        for (k, input) in doc.inputs.iter().enumerate() {
            let (Some(j), Some(source)) = (states[i].feedback_upstream[k], &input.source) else { continue };
            let SourceRef::Node { output, .. } = &source.source else { continue };
            let received = states[j]
                .spec
                .and_then(|s| s.output_index(output))
                .and_then(|o| states[j].output_types.get(o).cloned().flatten());
            states[i].input_types[k] = received.clone();
            if let (Some(port), Some(received)) = (input_port(spec, &input.port.value), received) {
                check_type(states, i, input, port.ty(), &received, registry, sink);
            }
        }
    }
}

fn check_type(
    states: &[NodeState],
    i: usize,
    input: &InputDoc,
    expected: &PortType,
    received: &str,
    registry: &Registry,
    sink: &mut DiagnosticSink,
) {
    let PortType::Named(expected) = expected else { return };
    if received == *expected || received == UNKNOWN_TYPE {
        return;
    }
    let Some(source) = &input.source else { return };
    let from = match &source.source {
        SourceRef::Node { node, output } => format!("`{node}.{output}`"),
        SourceRef::Timer(_) => "a timer".to_string(),
    };
    let message = format!(
        "input `{}` of node `{}` expects {expected}, but {from} carries {received}",
        input.port.value, states[i].doc.id.value
    );
    // Suggest outputs of the same upstream node that do carry the expected type.
    let alternatives: Vec<&str> = match &source.source {
        SourceRef::Node { node, .. } => states
            .iter()
            .find(|s| s.doc.id.value == *node)
            .map(|s| {
                s.outputs
                    .iter()
                    .zip(&s.output_types)
                    .filter(|(_, ty)| ty.as_deref() == Some(*expected))
                    .map(|((name, _), _)| name.as_str())
                    .collect()
            })
            .unwrap_or_default(),
        SourceRef::Timer(_) => Vec::new(),
    };
    let hint = if !alternatives.is_empty() {
        format!("outputs of that node with type {expected}: {}", quoted_list(&alternatives))
    } else {
        producer_hint(registry, received, expected)
    };
    sink.error(DiagnosticKind::TypeMismatch, source.pos, message, Some(hint));
}

/// Where `expected` can come from, from the registry: the operators that turn `received` into
/// it (a node to put in between), else every operator with an output of that type.
fn producer_hint(registry: &Registry, received: &str, expected: &str) -> String {
    let is = |ty: &PortType, name: &str| matches!(ty, PortType::Named(n) if *n == name);
    let mut converters = Vec::new();
    let mut producers = Vec::new();
    for entry in registry.iter() {
        let spec = &entry.spec;
        for output in spec.outputs.iter().filter(|p| is(&p.ty, expected)) {
            let text = format!("`{}` (output `{}`)", spec.name, output.name);
            if spec.inputs.iter().any(|p| is(&p.ty, received) || p.ty == PortType::Any) {
                converters.push(text);
            } else {
                producers.push(text);
            }
        }
    }
    match (converters.as_slice(), producers.as_slice()) {
        ([one], _) => format!("put {one} in between: it takes {received} and produces {expected}"),
        ([_, ..], _) => {
            format!("put one of {} in between: they take {received} and produce {expected}", converters.join(", "))
        }
        ([], [_, ..]) => format!("wire an output of type {expected}: {} produce it", producers.join(", ")),
        ([], []) => format!("wire an output of type {expected}, or convert the message in a node in between"),
    }
}

fn build_node(states: &[NodeState], i: usize) -> Option<Node> {
    let state = &states[i];
    let spec = state.spec?;
    // Declared inputs in the operator's order, then variadic ones in file order.
    let mut wired: Vec<usize> = Vec::new();
    for port in &spec.inputs {
        wired.extend(state.doc.inputs.iter().position(|x| x.port.value == port.name));
    }
    wired.extend((0..state.doc.inputs.len()).filter(|&k| spec.find_input(&state.doc.inputs[k].port.value).is_none()));
    let inputs = wired
        .into_iter()
        .map(|k| {
            let input = &state.doc.inputs[k];
            let (default_queue, default_policy) = match input_port(spec, &input.port.value)? {
                InputPort::Declared(port) => (port.default_queue, port.default_policy),
                InputPort::Variadic(_) => (VARIADIC_QUEUE, VARIADIC_POLICY),
            };
            let source = match &input.source.as_ref()?.source {
                SourceRef::Node { node, output } => InputSource::Node { node: node.clone(), output: output.clone() },
                SourceRef::Timer(period) => InputSource::Timer(*period),
            };
            Some(NodeInput {
                name: input.port.value.clone(),
                source,
                type_name: state.input_types[k].clone().unwrap_or_else(|| UNKNOWN_TYPE.to_string()),
                queue: if input.feedback { 1 } else { input.queue.unwrap_or(default_queue).max(1) },
                policy: input.policy.unwrap_or(default_policy),
                feedback: input.feedback,
                spin: Duration::from_micros(input.spin_us.unwrap_or(0)),
            })
        })
        .collect::<Option<Vec<NodeInput>>>()?;
    let outputs = state
        .outputs
        .iter()
        .zip(&state.output_types)
        .map(|((name, _), ty)| NodeOutput {
            name: name.clone(),
            type_name: ty.clone().unwrap_or_else(|| UNKNOWN_TYPE.to_string()),
        })
        .collect();
    Some(Node {
        id: state.doc.id.value.clone(),
        op: spec.name.to_string(),
        params: state.params.clone(),
        inputs,
        outputs,
        on_error: state.doc.on_error,
        deploy: state.doc.deploy.clone(),
    })
}

#[cfg(test)]
mod path_tests {
    use super::*;

    #[test]
    fn graph_relative_paths_are_folded_lexically() {
        assert_eq!(resolve_file_path(Path::new("graphs"), "../out/x"), "out/x");
        assert_eq!(resolve_file_path(Path::new("graphs"), "./data/a"), "graphs/data/a");
        assert_eq!(resolve_file_path(Path::new("graphs"), ".."), ".");
        assert_eq!(resolve_file_path(Path::new("."), "../up"), "../up");
        assert_eq!(resolve_file_path(Path::new("/srv/g"), "../../../d"), "/../d");
        assert_eq!(resolve_file_path(Path::new("graphs"), "/abs/p"), "/abs/p");
    }
}
