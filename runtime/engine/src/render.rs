//! Drawing a checked graph: Mermaid (renders in GitHub and most Markdown viewers) and
//! Graphviz dot. Each node shows its id and operator; each edge is labelled with the message
//! type it carries; each timer period appears once, as its own round node feeding the inputs
//! that tick on it.

use std::fmt::Write as _;
use std::time::Duration;

use crate::loader::timer_name;
use crate::model::{Graph, InputSource};

/// Timer periods in order of first use, so drawings are stable.
fn timers(graph: &Graph) -> Vec<Duration> {
    let mut periods = Vec::new();
    for input in graph.nodes.iter().flat_map(|n| &n.inputs) {
        if let InputSource::Timer(period) = input.source
            && !periods.contains(&period)
        {
            periods.push(period);
        }
    }
    periods
}

/// A Mermaid `flowchart LR`. Mermaid ids are `n0`, `n1`, ... (node ids may hold `-`, which
/// Mermaid reads as part of an arrow) and `t0`, ... for timers.
pub fn mermaid(graph: &Graph) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "%% graph `{}`", graph.name);
    out.push_str("flowchart LR\n");
    let periods = timers(graph);
    for (t, period) in periods.iter().enumerate() {
        let _ = writeln!(out, "    t{t}((\"{}\"))", mermaid_text(&timer_name(*period)));
    }
    for (i, node) in graph.nodes.iter().enumerate() {
        let _ = writeln!(out, "    n{i}[\"{}<br/>{}\"]", mermaid_text(&node.id), mermaid_text(&node.op));
    }
    for (i, node) in graph.nodes.iter().enumerate() {
        for input in &node.inputs {
            let from = match &input.source {
                InputSource::Node { node, .. } => graph.node_index(node).map(|j| format!("n{j}")),
                InputSource::Timer(period) => periods.iter().position(|p| p == period).map(|t| format!("t{t}")),
            };
            // A feedback edge (`policy: latest`) is dotted.
            let arrow = if input.feedback { "-.->" } else { "-->" };
            if let Some(from) = from {
                let _ = writeln!(out, "    {from} {arrow}|\"{}\"| n{i}", mermaid_text(&input.type_name));
            }
        }
    }
    out
}

/// Mermaid's quoted labels end at `"`; it spells it as an entity.
fn mermaid_text(text: &str) -> String {
    text.replace('"', "#quot;")
}

/// A Graphviz `digraph`, left to right, nodes as boxes, timers as ellipses.
pub fn dot(graph: &Graph) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "digraph {} {{", dot_id(&graph.name));
    out.push_str("    rankdir=LR;\n    node [shape=box];\n");
    for period in timers(graph) {
        let name = timer_name(period);
        let _ = writeln!(out, "    {} [shape=ellipse, label={}];", dot_id(&name), dot_id(&name));
    }
    for node in &graph.nodes {
        let _ = writeln!(out, "    {} [label={}];", dot_id(&node.id), dot_id(&format!("{}\n{}", node.id, node.op)));
    }
    for node in &graph.nodes {
        for input in &node.inputs {
            let from = match &input.source {
                InputSource::Node { node, .. } => node.clone(),
                InputSource::Timer(period) => timer_name(*period),
            };
            let style = if input.feedback { ", style=dashed" } else { "" };
            let _ = writeln!(
                out,
                "    {} -> {} [label={}{style}];",
                dot_id(&from),
                dot_id(&node.id),
                dot_id(&input.type_name)
            );
        }
    }
    out.push_str("}\n");
    out
}

/// A double-quoted dot id, escaping `"` and `\` and writing newlines as `\n`.
fn dot_id(text: &str) -> String {
    let escaped = text.replace('\\', "\\\\").replace('"', "\\\"").replace('\n', "\\n");
    format!("\"{escaped}\"")
}

#[cfg(test)]
mod tests {
    use cellflow_api::{Params, QueuePolicy};

    use super::*;
    use crate::model::{ErrorPolicy, Node, NodeInput, NodeOutput};

    fn node(id: &str, op: &str, inputs: Vec<NodeInput>, outputs: Vec<(&str, &str)>) -> Node {
        Node {
            id: id.into(),
            op: op.into(),
            params: Params::new(),
            inputs,
            outputs: outputs.into_iter().map(|(n, t)| NodeOutput { name: n.into(), type_name: t.into() }).collect(),
            on_error: ErrorPolicy::Continue,
            deploy: Default::default(),
        }
    }

    fn input(name: &str, source: InputSource, ty: &str) -> NodeInput {
        NodeInput {
            name: name.into(),
            source,
            type_name: ty.into(),
            queue: 1,
            policy: QueuePolicy::Block,
            feedback: false,
            spin: Duration::ZERO,
        }
    }

    fn sample() -> Graph {
        let from_cam = InputSource::Node { node: "cam".into(), output: "rgbd".into() };
        let tick = InputSource::Timer(Duration::from_millis(100));
        Graph {
            name: "demo".into(),
            nodes: vec![
                node("cam", "camera/replay", vec![], vec![("rgbd", "cellflow/RgbdFrame")]),
                node(
                    "print-it",
                    "debug/print",
                    vec![input("in", from_cam, "cellflow/RgbdFrame"), input("tick", tick, "cellflow/Tick")],
                    vec![],
                ),
            ],
            record: None,
        }
    }

    #[test]
    fn mermaid_draws_nodes_timers_and_typed_edges() {
        let expected = concat!(
            "%% graph `demo`\n",
            "flowchart LR\n",
            "    t0((\"timer/100ms\"))\n",
            "    n0[\"cam<br/>camera/replay\"]\n",
            "    n1[\"print-it<br/>debug/print\"]\n",
            "    n0 -->|\"cellflow/RgbdFrame\"| n1\n",
            "    t0 -->|\"cellflow/Tick\"| n1\n",
        );
        assert_eq!(mermaid(&sample()), expected);
    }

    #[test]
    fn dot_draws_nodes_timers_and_typed_edges() {
        let expected = concat!(
            "digraph \"demo\" {\n",
            "    rankdir=LR;\n",
            "    node [shape=box];\n",
            "    \"timer/100ms\" [shape=ellipse, label=\"timer/100ms\"];\n",
            "    \"cam\" [label=\"cam\\ncamera/replay\"];\n",
            "    \"print-it\" [label=\"print-it\\ndebug/print\"];\n",
            "    \"cam\" -> \"print-it\" [label=\"cellflow/RgbdFrame\"];\n",
            "    \"timer/100ms\" -> \"print-it\" [label=\"cellflow/Tick\"];\n",
            "}\n",
        );
        assert_eq!(dot(&sample()), expected);
    }

    #[test]
    fn dot_escapes_quotes() {
        assert_eq!(dot_id("a\"b\\c"), "\"a\\\"b\\\\c\"");
    }
}
