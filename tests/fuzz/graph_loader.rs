//! The graph loader (`runtime/engine/src/loader/`): YAML text, with `--set` overrides, checked
//! against the real registry by `load_graph`, as `cellflow check` and `cellflow run` do. The text
//! is either raw bytes (the shipped graphs and the golden fixtures, mutated) or a graph document
//! that `arbitrary` builds from the registry's own operators, ports and parameters, with values
//! of every YAML kind (so that the checks past the syntax are reached).
//!
//! Checked besides "no panic": a refused graph has diagnostics that render (short and human
//! forms) and point at a line of the file; an accepted graph has queues and spins within
//! `model::bounds`, draws as Mermaid and dot, and partitions into process groups.

use std::cell::RefCell;

use arbitrary::{Arbitrary, Unstructured};
use cellflow_api::Registry;
use cellflow_engine::diagnostic::OVERRIDE_FILE;
use cellflow_engine::loader::{GraphSource, load_graph};
use cellflow_engine::model::bounds;
use cellflow_engine::overrides::Override;
use cellflow_engine::partition::Partition;
use cellflow_engine::render;

use super::Target;

pub static TARGET: Target = Target {
    name: "graph_loader",
    about: "graph YAML (+ --set overrides) through load_graph; diagnostics rendered, graphs drawn",
    seeds,
    dictionary: &[
        "graph: ",
        "nodes:\n",
        "    op: ",
        "    params: ",
        "    inputs:\n",
        "    process: ",
        "    restart: ",
        "    on_error: ",
        "      from: ",
        "      queue: ",
        "      policy: ",
        "      spin_us: ",
        "timer/5us",
        "timer/hz/1e-300",
        "drop-oldest",
        "block",
        "latest",
        "on-failure",
        "&anchor ",
        "*anchor",
        "<<: ",
        "!!str ",
        "? ",
        "- ",
        "[",
        "]",
        "{",
        "}",
        ": ",
        "\n  ",
        "'",
        "\"",
        "|\n",
        ".nan",
        "-.inf",
        "1e999",
        "0x7fffffffffffffff",
        "~",
    ],
    run,
};

thread_local! {
    static REGISTRY: RefCell<Option<Registry>> = const { RefCell::new(None) };
}

fn with_registry<T>(f: impl FnOnce(&Registry) -> T) -> T {
    REGISTRY.with(|r| {
        let mut r = r.borrow_mut();
        f(r.get_or_insert_with(cellflow_cli::builtin_registry))
    })
}

/// A YAML value of any kind, written in flow style.
#[derive(Arbitrary, Debug)]
enum Yaml {
    Null,
    Bool(bool),
    Int(i64),
    Float(f64),
    Quoted(String),
    Plain(u8),
    Special(u8),
    Seq(Vec<Yaml>),
    Map(Vec<(u8, Yaml)>),
}

/// Plain scalars a graph file could hold (paths, names, policies).
const PLAIN: [&str; 16] = [
    "data/cell_small",
    "out",
    "camera.rgbd",
    "world",
    "ransac",
    "fgr",
    "drop-oldest",
    "block",
    "latest",
    "on-failure",
    "never",
    "always",
    "stop-graph",
    "hammer",
    "ur5",
    "x",
];

/// YAML's odd corners.
const SPECIAL: [&str; 16] = [
    "~",
    ".inf",
    "-.inf",
    ".nan",
    "1e999",
    "-0",
    "0x1F",
    "0o17",
    "1_000",
    "!!str 5",
    "!!int x",
    "''",
    "\"\\u0000\"",
    "[]",
    "{}",
    "*missing",
];

impl Yaml {
    fn flow(&self, depth: usize, out: &mut String) {
        if depth > 12 {
            out.push('0');
            return;
        }
        match self {
            Yaml::Null => out.push_str("null"),
            Yaml::Bool(b) => out.push_str(if *b { "true" } else { "false" }),
            Yaml::Int(i) => out.push_str(&i.to_string()),
            Yaml::Float(f) if f.is_finite() => out.push_str(&format!("{f:e}")),
            Yaml::Float(_) => out.push_str(".nan"),
            Yaml::Quoted(s) => out.push_str(&serde_json::to_string(s).expect("a string serialises")),
            Yaml::Plain(i) => out.push_str(PLAIN[usize::from(*i) % PLAIN.len()]),
            Yaml::Special(i) => out.push_str(SPECIAL[usize::from(*i) % SPECIAL.len()]),
            Yaml::Seq(items) => {
                out.push('[');
                for (i, item) in items.iter().enumerate() {
                    if i > 0 {
                        out.push_str(", ");
                    }
                    item.flow(depth + 1, out);
                }
                out.push(']');
            }
            Yaml::Map(entries) => {
                out.push('{');
                for (i, (k, v)) in entries.iter().enumerate() {
                    if i > 0 {
                        out.push_str(", ");
                    }
                    out.push_str(FIELDS[usize::from(*k) % FIELDS.len()]);
                    out.push_str(": ");
                    v.flow(depth + 1, out);
                }
                out.push('}');
            }
        }
    }
}

/// Keys of graph files and of their nested maps.
const FIELDS: [&str; 14] = [
    "from",
    "queue",
    "policy",
    "spin_us",
    "feedback",
    "max_restarts",
    "window_s",
    "backoff_ms",
    "max_backoff_ms",
    "op",
    "params",
    "inputs",
    "process",
    "bogus",
];

#[derive(Arbitrary, Debug)]
struct GraphDoc {
    name: Option<Yaml>,
    nodes: Vec<NodeDoc>,
    extra: Option<(u8, Yaml)>,
    overrides: Vec<OverrideDoc>,
}

#[derive(Arbitrary, Debug)]
struct NodeDoc {
    /// An index into the registry's operators, or (past its end) a made-up name.
    op: u16,
    params: Vec<(u8, Yaml)>,
    inputs: Vec<(u8, InputDoc)>,
    process: Option<u8>,
    restart: Option<Yaml>,
    on_error: Option<Yaml>,
    extra: Option<(u8, Yaml)>,
}

#[derive(Arbitrary, Debug)]
enum InputDoc {
    /// `NODE.PORT` of another node (by index) and one of its outputs (by index).
    Edge {
        node: u8,
        port: u8,
    },
    Timer(u8),
    Map {
        node: u8,
        port: u8,
        rest: Vec<(u8, Yaml)>,
    },
    Value(Yaml),
}

#[derive(Arbitrary, Debug)]
struct OverrideDoc {
    node: u8,
    param: u8,
    value: Yaml,
    raw: Option<String>,
}

const TIMERS: [&str; 6] = ["timer/5us", "timer/1s", "timer/hz/30", "timer/hz/1e-300", "timer/0s", "timer/99999999999h"];

impl GraphDoc {
    /// The document as block-style YAML, and its `--set` arguments.
    fn text(&self, registry: &Registry) -> (String, Vec<String>) {
        let ops: Vec<&cellflow_api::OperatorSpec> = registry.iter().map(|e| &e.spec).collect();
        let spec_of = |op: u16| ops.get(usize::from(op));
        let id = |i: usize| format!("n{i}");
        let mut out = String::new();
        if let Some(name) = &self.name {
            out.push_str("graph: ");
            name.flow(0, &mut out);
            out.push('\n');
        }
        if let Some((k, v)) = &self.extra {
            out.push_str(FIELDS[usize::from(*k) % FIELDS.len()]);
            out.push_str(": ");
            v.flow(0, &mut out);
            out.push('\n');
        }
        out.push_str("nodes:\n");
        let count = self.nodes.len().max(1);
        for (i, node) in self.nodes.iter().enumerate() {
            out.push_str(&format!("  {}:\n", id(i)));
            match spec_of(node.op) {
                Some(spec) => out.push_str(&format!("    op: {}\n", spec.name)),
                None => out.push_str(&format!("    op: fam/op{}\n", node.op)),
            }
            let spec = spec_of(node.op);
            if !node.params.is_empty() {
                out.push_str("    params:\n");
                for (k, v) in &node.params {
                    let name = spec
                        .filter(|s| !s.params.is_empty())
                        .map(|s| s.params[usize::from(*k) % s.params.len()].name.to_string())
                        .unwrap_or_else(|| format!("p{k}"));
                    out.push_str(&format!("      {name}: "));
                    v.flow(0, &mut out);
                    out.push('\n');
                }
            }
            if !node.inputs.is_empty() {
                out.push_str("    inputs:\n");
                for (k, input) in &node.inputs {
                    let name = spec
                        .filter(|s| !s.inputs.is_empty())
                        .map(|s| s.inputs[usize::from(*k) % s.inputs.len()].name.to_string())
                        .unwrap_or_else(|| format!("in{k}"));
                    let source = |n: u8, p: u8| {
                        let from = usize::from(n) % count;
                        let port = self
                            .nodes
                            .get(from)
                            .and_then(|d| spec_of(d.op))
                            .filter(|s| !s.outputs.is_empty())
                            .map(|s| s.outputs[usize::from(p) % s.outputs.len()].name.to_string())
                            .unwrap_or_else(|| format!("out{p}"));
                        format!("{}.{port}", id(from))
                    };
                    out.push_str(&format!("      {name}: "));
                    match input {
                        InputDoc::Edge { node, port } => out.push_str(&source(*node, *port)),
                        InputDoc::Timer(t) => out.push_str(TIMERS[usize::from(*t) % TIMERS.len()]),
                        InputDoc::Map { node, port, rest } => {
                            out.push_str(&format!("{{ from: {}", source(*node, *port)));
                            for (k, v) in rest {
                                out.push_str(&format!(", {}: ", FIELDS[usize::from(*k) % 5]));
                                v.flow(0, &mut out);
                            }
                            out.push_str(" }");
                        }
                        InputDoc::Value(v) => v.flow(0, &mut out),
                    }
                    out.push('\n');
                }
            }
            if let Some(p) = node.process {
                out.push_str(&format!("    process: g{}\n", p % 3));
            }
            for (key, value) in [("restart", &node.restart), ("on_error", &node.on_error)] {
                if let Some(v) = value {
                    out.push_str(&format!("    {key}: "));
                    v.flow(0, &mut out);
                    out.push('\n');
                }
            }
            if let Some((k, v)) = &node.extra {
                out.push_str(&format!("    {}: ", FIELDS[usize::from(*k) % FIELDS.len()]));
                v.flow(0, &mut out);
                out.push('\n');
            }
        }
        let overrides = self
            .overrides
            .iter()
            .map(|o| match &o.raw {
                Some(raw) => raw.clone(),
                None => {
                    let from = usize::from(o.node) % count;
                    let param = self
                        .nodes
                        .get(from)
                        .and_then(|d| spec_of(d.op))
                        .filter(|s| !s.params.is_empty())
                        .map(|s| s.params[usize::from(o.param) % s.params.len()].name.to_string())
                        .unwrap_or_else(|| "p".into());
                    let mut value = String::new();
                    o.value.flow(0, &mut value);
                    format!("{}.{param}={value}", id(from))
                }
            })
            .collect();
        (out, overrides)
    }
}

/// The first byte picks the mode: even, the rest is the graph text as it is, with no overrides
/// (the seeds); odd, `arbitrary` builds a graph document and its overrides from the rest.
fn source_of(data: &[u8], registry: &Registry) -> (String, Vec<String>) {
    let Some((&mode, rest)) = data.split_first() else { return (String::new(), Vec::new()) };
    if mode & 1 == 0 {
        return (String::from_utf8_lossy(rest).into_owned(), Vec::new());
    }
    match GraphDoc::arbitrary_take_rest(Unstructured::new(rest)) {
        Ok(doc) => doc.text(registry),
        Err(_) => (String::new(), Vec::new()),
    }
}

fn run(data: &[u8]) -> String {
    with_registry(|registry| {
        let (text, arguments) = source_of(data, registry);
        let mut overrides = Vec::new();
        for argument in &arguments {
            match Override::parse(argument) {
                Ok(o) => overrides.push(o),
                Err(e) => assert!(!e.to_string().is_empty()),
            }
        }
        // A path inside graphs/, so that relative paths resolve as a shipped graph's would.
        let source = GraphSource { path: crate::repo_root().join("graphs/fuzz.yaml"), text };
        let lines = source.text.lines().count().max(1) as u32;
        match load_graph(&source, registry, &overrides) {
            Ok(graph) => {
                for node in &graph.nodes {
                    for input in &node.inputs {
                        assert!(
                            (1..=bounds::MAX_QUEUE_DEPTH).contains(&input.queue),
                            "{}: queue {}",
                            node.id,
                            input.queue
                        );
                        assert!(input.spin.as_micros() <= u128::from(bounds::MAX_SPIN_US), "{}: spin", node.id);
                    }
                }
                let (mermaid, dot) = (render::mermaid(&graph), render::dot(&graph));
                assert!(!mermaid.is_empty() && !dot.is_empty());
                let partition = Partition::of(&graph);
                assert!(!partition.groups.is_empty() || graph.nodes.is_empty());
                "ok".into()
            }
            Err(diagnostics) => {
                assert!(!diagnostics.is_empty(), "a refused graph says why");
                let short = diagnostics.render_short();
                let human = diagnostics.render_human(&source.text);
                assert!(!short.is_empty() && !human.is_empty());
                let mut kinds: Vec<String> = Vec::new();
                for d in diagnostics.iter() {
                    assert!(d.line >= 1 && d.column >= 1, "{d:?}");
                    if d.file != OVERRIDE_FILE {
                        assert!(d.line <= lines + 1, "line {} of a {lines}-line file: {d:?}", d.line);
                    }
                    kinds.push(format!("{:?}", d.kind));
                }
                kinds.sort();
                kinds.dedup();
                kinds.join(",")
            }
        }
    })
}

fn seeds() -> Vec<Vec<u8>> {
    let root = crate::repo_root();
    let mut files = Vec::new();
    for dir in ["graphs", "tests/graphs/ok", "tests/graphs/bad"] {
        let mut entries: Vec<_> = std::fs::read_dir(root.join(dir))
            .unwrap_or_else(|e| panic!("{dir}: {e}"))
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
            .collect();
        entries.sort();
        files.extend(entries);
    }
    files.into_iter().map(|p| [vec![0u8], std::fs::read(&p).expect("a graph file")].concat()).collect()
}
