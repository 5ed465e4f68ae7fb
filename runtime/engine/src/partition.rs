//! Splitting a graph into its `process:` groups.
//!
//! [`Partition::of`] finds the groups and the edges that cross between them;
//! [`Partition::share_of`] gives one group its own graph: its nodes, plus a `shm/receive`
//! source for every edge coming in ([`crate::shm::bridge`]). An edge going out is no node of
//! the share: the group process attaches it to the producer's output as an outlet
//! ([`Partition::outgoing`], [`crate::executor::Outlet`]), so the producer builds its messages
//! in the edge's shared memory. Edges inside a group stay in-process; a group process runs its
//! share with the ordinary executor.
//!
//! **Invariant:** a crossing edge keeps the queue depth and policy of the input it feeds; the
//! consumer's queue is the shared-memory subscriber's, and the in-process hop after the
//! receiving bridge has the same depth and policy.

use std::collections::BTreeMap;
use std::time::Duration;

use cellflow_api::{ParamValue, Params, QueuePolicy};

use crate::model::{Deployment, Graph, InputSource, Node, NodeOutput, RestartPolicy};
use crate::shm::bridge::RECEIVE_OP;
use crate::shm::{DEFAULT_MAX_MESSAGE_LEN, EdgeSpec, InstanceId};

/// One OS process of a graph.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ProcessGroup {
    pub name: String,
    /// Node ids, in the graph's order.
    pub nodes: Vec<String>,
    pub restart: RestartPolicy,
}

/// An edge whose producer and consumer are in different processes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Crossing {
    /// `FROM.OUTPUT-TO.INPUT`: unique in the graph, part of the service name.
    pub edge: String,
    pub from_node: String,
    pub from_output: String,
    pub from_process: String,
    pub to_node: String,
    pub to_input: String,
    pub to_process: String,
    pub type_name: String,
    pub depth: usize,
    pub policy: QueuePolicy,
    /// The consumer input's `spin_us` (only the receiving end uses it).
    pub spin: Duration,
}

impl Crossing {
    /// The shared-memory edge's spec, the same at both ends: the consumer input's depth and policy.
    pub fn edge_spec(&self) -> EdgeSpec {
        EdgeSpec::new(self.depth, self.policy).max_message_len(DEFAULT_MAX_MESSAGE_LEN).spin(self.spin)
    }
}

/// A graph's process groups and the edges between them.
#[derive(Clone, Debug)]
pub struct Partition {
    pub groups: Vec<ProcessGroup>,
    pub crossings: Vec<Crossing>,
}

/// Which run a group process belongs to: what its bridges need to find their services.
#[derive(Clone, Debug)]
pub struct RunBinding {
    pub prefix: String,
    pub instance: InstanceId,
}

/// Why a group's share could not be made.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PartitionError {
    #[error("graph `{graph}` has no process `{process}` (it has {known})")]
    UnknownProcess { graph: String, process: String, known: String },
}

impl Partition {
    pub fn of(graph: &Graph) -> Partition {
        let mut groups: Vec<ProcessGroup> = Vec::new();
        for node in &graph.nodes {
            let name = node.deploy.process_name();
            match groups.iter_mut().find(|g| g.name == name) {
                Some(group) => group.nodes.push(node.id.clone()),
                None => groups.push(ProcessGroup {
                    name: name.to_string(),
                    nodes: vec![node.id.clone()],
                    restart: node.deploy.restart,
                }),
            }
        }
        let mut crossings = Vec::new();
        for node in &graph.nodes {
            for input in &node.inputs {
                let InputSource::Node { node: from, output } = &input.source else { continue };
                let Some(producer) = graph.node(from) else { continue };
                let (from_process, to_process) = (producer.deploy.process_name(), node.deploy.process_name());
                if from_process != to_process {
                    crossings.push(Crossing {
                        edge: format!("{from}.{output}-{}.{}", node.id, input.name),
                        from_node: from.clone(),
                        from_output: output.clone(),
                        from_process: from_process.to_string(),
                        to_node: node.id.clone(),
                        to_input: input.name.clone(),
                        to_process: to_process.to_string(),
                        type_name: input.type_name.clone(),
                        depth: input.queue,
                        policy: input.policy,
                        spin: input.spin,
                    });
                }
            }
        }
        Partition { groups, crossings }
    }

    pub fn group(&self, name: &str) -> Option<&ProcessGroup> {
        self.groups.iter().find(|g| g.name == name)
    }

    /// The crossing edges whose producer is in process `process`, in the partition's order.
    pub fn outgoing<'a>(&'a self, process: &'a str) -> impl Iterator<Item = &'a Crossing> + 'a {
        self.crossings.iter().filter(move |c| c.from_process == process)
    }

    /// The graph that process `process` runs: its nodes, with every incoming crossing edge read
    /// from a `shm/receive` bridge node bound to the run's services (outgoing ones are outlets,
    /// see [`Partition::outgoing`]).
    pub fn share_of(&self, graph: &Graph, process: &str, binding: &RunBinding) -> Result<Graph, PartitionError> {
        let Some(group) = self.group(process) else {
            let known: Vec<String> = self.groups.iter().map(|g| format!("`{}`", g.name)).collect();
            return Err(PartitionError::UnknownProcess {
                graph: graph.name.clone(),
                process: process.to_string(),
                known: known.join(", "),
            });
        };
        let mut nodes: Vec<Node> = Vec::new();
        // Receivers first: the graph's order is topological, and they are sources.
        for (i, crossing) in self.crossings.iter().enumerate().filter(|(_, c)| c.to_process == process) {
            nodes.push(Node {
                id: format!("shm-in-{i}"),
                op: RECEIVE_OP.to_string(),
                params: bridge_params(binding, process, crossing),
                inputs: Vec::new(),
                outputs: vec![NodeOutput { name: "out".into(), type_name: crossing.type_name.clone() }],
                on_error: Default::default(),
                deploy: Deployment::default(),
            });
        }
        for node in graph.nodes.iter().filter(|n| group.nodes.contains(&n.id)) {
            let mut node = node.clone();
            for input in &mut node.inputs {
                let crossing = self.crossings.iter().position(|c| c.to_node == node.id && c.to_input == input.name);
                if let Some(i) = crossing {
                    input.source = InputSource::Node { node: format!("shm-in-{i}"), output: "out".into() };
                }
            }
            nodes.push(node);
        }
        Ok(Graph { name: format!("{}/{process}", graph.name), nodes, record: None })
    }
}

fn bridge_params(binding: &RunBinding, process: &str, crossing: &Crossing) -> Params {
    let mut params = Params::new();
    params
        .set("prefix", binding.prefix.as_str())
        .set("instance", binding.instance.as_str())
        .set("process", process)
        .set("edge", crossing.edge.as_str())
        .set("depth", ParamValue::Int(crossing.depth as i64))
        .set("policy", crossing.policy.name())
        .set("spin_us", ParamValue::Int(i64::try_from(crossing.spin.as_micros()).unwrap_or(i64::MAX)))
        .set("max_message_len", ParamValue::Int(crossing.edge_spec().max_message_len as i64));
    params
}

/// The groups, in order, as `name -> node ids` (for status views and tests).
pub fn group_map(partition: &Partition) -> BTreeMap<String, Vec<String>> {
    partition.groups.iter().map(|g| (g.name.clone(), g.nodes.clone())).collect()
}
