//! The table `cellflow run` prints when a graph has ended.

use std::fmt::Write;

use cellflow_engine::executor::{Outcome, RunReport};

use super::crossing_report::CrossingEdge;

/// ```text
/// summary: graph `sample-replay` completed in 0.71 s
///   node    op              state      in   out  drops  errors  wall s  msg/s
///   camera  camera/replay   finished    0    10      0       0    0.69   14.5
/// ```
pub fn table(report: &RunReport) -> String {
    let mut text = String::new();
    let how = match &report.outcome {
        Outcome::Completed => "completed".to_string(),
        Outcome::Stopped => "was stopped".to_string(),
        Outcome::Failed { node, .. } => format!("failed (node `{node}`)"),
    };
    let _ = writeln!(text, "summary: graph `{}` {how} in {:.2} s", report.graph, report.wall_s);
    let id_w = report.nodes.iter().map(|n| n.id.len()).chain([4]).max().unwrap_or(4);
    let op_w = report.nodes.iter().map(|n| n.op.len()).chain([2]).max().unwrap_or(2);
    let _ = writeln!(
        text,
        "  {:<id_w$}  {:<op_w$}  {:<9}  {:>8}  {:>8}  {:>6}  {:>6}  {:>7}  {:>9}",
        "node", "op", "state", "in", "out", "drops", "errors", "wall s", "msg/s"
    );
    for node in &report.nodes {
        let _ = writeln!(
            text,
            "  {:<id_w$}  {:<op_w$}  {:<9}  {:>8}  {:>8}  {:>6}  {:>6}  {:>7.2}  {:>9.1}",
            node.id,
            node.op,
            node.state.name(),
            node.messages_in,
            node.messages_out,
            node.dropped(),
            node.errors,
            node.wall_s,
            node.mean_rate()
        );
    }
    let failed_node = match &report.outcome {
        Outcome::Failed { node, error } => {
            let _ = writeln!(text, "  failure: {error}");
            Some(node.as_str())
        }
        Outcome::Completed | Outcome::Stopped => None,
    };
    for node in report.nodes.iter().filter(|n| Some(n.id.as_str()) != failed_node) {
        if let (Some(error), true) = (&node.last_error, node.errors > 0) {
            let _ = writeln!(text, "  last error of `{}`: {error}", node.id);
        }
    }
    // A stage left half done says where a stopped or failed node was; finished stages say nothing.
    for node in &report.nodes {
        if let Some(stage) = node.stage.as_ref().filter(|s| s.total != Some(s.done)) {
            let _ = writeln!(text, "  `{}` ended {} in stage {stage}", node.id, node.state.name());
        }
    }
    if !report.unresponsive.is_empty() {
        let _ =
            writeln!(text, "  still inside an operator call when the run ended: {}", report.unresponsive.join(", "));
    }
    text
}

/// The edges of a supervised run that crossed processes, as their senders counted them:
///
/// ```text
///   edge                    from -> to          sent  dropped  loaned  copied  reports
///   camera.rgbd-print.in    camera -> viewer      10        0      10       0        1
/// ```
///
/// `reports` is how many lives of the sending process left counters (a restarted process has
/// one per life; a killed one none, and its sends are missing from the sums).
pub fn crossing_table(edges: &[CrossingEdge]) -> String {
    let mut text = String::new();
    if edges.is_empty() {
        return text;
    }
    let _ = writeln!(text, "edges across processes (as the sending process counted them):");
    let route = |e: &CrossingEdge| format!("{} -> {}", e.from_process, e.to_process);
    let edge_w = edges.iter().map(|e| e.edge.len()).chain([4]).max().unwrap_or(4);
    let route_w = edges.iter().map(|e| route(e).len()).chain([10]).max().unwrap_or(10);
    let _ = writeln!(
        text,
        "  {:<edge_w$}  {:<route_w$}  {:>8}  {:>7}  {:>8}  {:>8}  {:>7}",
        "edge", "from -> to", "sent", "dropped", "loaned", "copied", "reports"
    );
    for edge in edges {
        let _ = writeln!(
            text,
            "  {:<edge_w$}  {:<route_w$}  {:>8}  {:>7}  {:>8}  {:>8}  {:>7}",
            edge.edge,
            route(edge),
            edge.sent,
            edge.dropped,
            edge.loaned,
            edge.copied,
            edge.lives_reported
        );
    }
    if edges.iter().any(|e| e.lives_reported == 0) {
        let _ = writeln!(text, "  (reports 0: the sending process never ended on its own, its counts are unknown)");
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use cellflow_api::OperatorKind;
    use cellflow_engine::executor::{NodeSnapshot, NodeState, StageProgress};

    #[test]
    fn a_node_that_ended_inside_a_stage_says_where() {
        let node = |id: &str, state, done| NodeSnapshot {
            id: id.into(),
            op: "recon/fragments".into(),
            kind: OperatorKind::Transform,
            state,
            messages_in: 10,
            messages_out: 0,
            inputs: Vec::new(),
            outlets: Vec::new(),
            errors: 0,
            last_error: None,
            progress: None,
            stage: Some(StageProgress { stage: "loop closures".into(), done, total: Some(45) }),
            wall_s: 1.0,
            busy_s: 1.0,
        };
        let report = RunReport {
            graph: "g".into(),
            outcome: Outcome::Stopped,
            wall_s: 1.0,
            nodes: vec![node("a", NodeState::Stopped, 12), node("b", NodeState::Finished, 45)],
            unresponsive: Vec::new(),
        };
        let text = table(&report);
        assert!(text.contains("  `a` ended stopped in stage loop closures 12/45\n"), "{text}");
        assert!(!text.contains("`b` ended"), "{text}");
    }

    #[test]
    fn the_crossing_table_has_a_row_per_edge_and_flags_edges_without_a_report() {
        let edge = |name: &str, lives_reported, sent, loaned| CrossingEdge {
            edge: name.into(),
            from_process: "camera".into(),
            to_process: "viewer".into(),
            lives_reported,
            sent,
            dropped: 0,
            loaned,
            copied: sent - loaned,
        };
        let text = crossing_table(&[edge("camera.rgbd-print.in", 1, 10, 10), edge("print.out-save.rgbd", 0, 0, 0)]);
        let rows: Vec<Vec<&str>> = text.lines().skip(2).take(2).map(|l| l.split_whitespace().collect()).collect();
        assert_eq!(rows[0], ["camera.rgbd-print.in", "camera", "->", "viewer", "10", "0", "10", "0", "1"]);
        assert_eq!(rows[1][0], "print.out-save.rgbd");
        assert!(text.contains("counts are unknown"), "{text}");
        assert_eq!(crossing_table(&[]), "");
    }
}
