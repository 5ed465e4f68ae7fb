//! The checked graph: what the loader produces after validation and what the executor, the
//! graph renderers and (later) the supervisor consume. Every name in it has been resolved
//! against the registry, every parameter is typed and in range, every edge type-checks.

use std::time::Duration;

use cellflow_api::{Params, QueuePolicy};

use crate::supervisor::RestartPolicy;

/// A graph that passed validation.
#[derive(Clone, Debug)]
pub struct Graph {
    /// The `graph:` name from the file.
    pub name: String,
    /// Nodes in a topological order (every node after the nodes it reads from).
    pub nodes: Vec<Node>,
}

impl Graph {
    pub fn node(&self, id: &str) -> Option<&Node> {
        self.nodes.iter().find(|n| n.id == id)
    }

    pub fn node_index(&self, id: &str) -> Option<usize> {
        self.nodes.iter().position(|n| n.id == id)
    }

    /// True when some node names a `process:`: the graph runs under the supervisor.
    pub fn is_multi_process(&self) -> bool {
        self.nodes.iter().any(|n| n.deploy.process.is_some())
    }
}

/// What the engine does when a node's operator returns an error or panics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ErrorPolicy {
    /// Report the error, drop that message, keep the node running (a panic still stops the node).
    #[default]
    Continue,
    /// Report the error and stop this node; downstream nodes see their input close.
    StopNode,
    /// Report the error and stop the whole graph (exit code 1).
    StopGraph,
}

impl ErrorPolicy {
    pub const NAMES: [&'static str; 3] = ["continue", "stop-node", "stop-graph"];

    pub fn parse(s: &str) -> Option<ErrorPolicy> {
        match s {
            "continue" => Some(ErrorPolicy::Continue),
            "stop-node" => Some(ErrorPolicy::StopNode),
            "stop-graph" => Some(ErrorPolicy::StopGraph),
            _ => None,
        }
    }
}

#[derive(Clone, Debug)]
pub struct Node {
    pub id: String,
    /// Registered operator name, e.g. `camera/replay`.
    pub op: String,
    /// Every declared parameter, defaults filled in, overrides (`--set`) applied, paths resolved.
    pub params: Params,
    /// Inputs in the order the operator sees them as [`cellflow_api::Input::index`].
    pub inputs: Vec<NodeInput>,
    /// Output port names with the message type each carries (`SameAs` resolved).
    pub outputs: Vec<NodeOutput>,
    pub on_error: ErrorPolicy,
    /// Which OS process runs the node and what happens when that process dies.
    pub deploy: Deployment,
}

/// Where a node runs (DESIGN.md §6): nodes with the same `process` name share one OS process,
/// started and watched by the supervisor; edges between processes go through shared memory.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Deployment {
    /// The `process:` group; `None` runs the node in the supervisor's default group
    /// ([`Deployment::DEFAULT_PROCESS`]), or in-process when no node of the graph names one.
    pub process: Option<String>,
    /// The `restart:` policy of the node's process (every node of a group agrees on it).
    pub restart: RestartPolicy,
}

impl Deployment {
    /// The group of nodes that name no process, when some others do.
    pub const DEFAULT_PROCESS: &'static str = "main";

    pub fn process_name(&self) -> &str {
        self.process.as_deref().unwrap_or(Deployment::DEFAULT_PROCESS)
    }
}

#[derive(Clone, Debug)]
pub struct NodeInput {
    /// The input port name.
    pub name: String,
    pub source: InputSource,
    /// Resolved message type name of what arrives (for `timer/...`, `cellflow/Tick`).
    pub type_name: String,
    /// Queue depth (>= 1) and what a full queue does.
    pub queue: usize,
    pub policy: QueuePolicy,
    /// Only for an input fed across processes: how long its receiver polls the shared-memory
    /// queue before it sleeps on the wake-up event (zero: it sleeps at once, the default). Polling
    /// spends a core to skip the wake-up of an idle CPU (see docs/benchmarks.md).
    pub spin: Duration,
}

#[derive(Clone, Debug, PartialEq)]
pub enum InputSource {
    /// Output `output` of node `node`.
    Node { node: String, output: String },
    /// A timer: `timer/100ms`, `timer/hz/30`.
    Timer(Duration),
}

#[derive(Clone, Debug)]
pub struct NodeOutput {
    pub name: String,
    pub type_name: String,
}
