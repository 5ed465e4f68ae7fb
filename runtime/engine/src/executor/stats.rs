//! Live counters of a running graph, written by node threads with relaxed atomics and read by
//! any other thread (the CLI's status view) as a [`GraphSnapshot`].

use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use cellflow_api::OperatorKind;
use serde::Serialize;

use super::edge::EdgeCounters;
use super::events::NodeEnd;
use super::outlet::{OutletCounters, OutletCounts};

/// Counters of every node of one running graph, in the graph's (topological) order.
pub struct GraphStats {
    started: Instant,
    nodes: Vec<Arc<NodeStats>>,
}

impl GraphStats {
    pub(crate) fn new(started: Instant, nodes: Vec<Arc<NodeStats>>) -> GraphStats {
        GraphStats { started, nodes }
    }

    pub fn nodes(&self) -> &[Arc<NodeStats>] {
        &self.nodes
    }

    /// A consistent-enough copy of every counter (each counter is read once; counters of
    /// different nodes are not read at the same instant).
    pub fn snapshot(&self) -> GraphSnapshot {
        GraphSnapshot {
            elapsed: self.started.elapsed(),
            nodes: self.nodes.iter().map(|n| n.snapshot(self.started)).collect(),
        }
    }
}

/// The live counters of one node.
pub struct NodeStats {
    pub id: String,
    pub op: String,
    pub kind: OperatorKind,
    inputs: Vec<InputStats>,
    /// Edges to other processes fed by this node's outputs: (edge name, counters).
    outlets: Vec<(String, Arc<dyn OutletCounters>)>,
    messages_in: AtomicU64,
    messages_out: AtomicU64,
    errors: AtomicU64,
    last_error: Mutex<Option<String>>,
    progress_done: AtomicU64,
    progress_total: AtomicU64,
    /// The latest [`Outputs::stage_progress`](cellflow_api::Outputs::stage_progress) report.
    stage: Mutex<Option<StageProgress>>,
    state: AtomicU8,
    /// Nanoseconds since the graph started; `u64::MAX` while unset.
    started_ns: AtomicU64,
    ended_ns: AtomicU64,
    /// Time spent inside the operator's hooks (a paced source's sleeps included).
    busy_ns: AtomicU64,
}

struct InputStats {
    name: String,
    received: AtomicU64,
    edge: Arc<EdgeCounters>,
}

const UNSET: u64 = u64::MAX;

impl NodeStats {
    pub(crate) fn new(
        id: &str,
        op: &str,
        kind: OperatorKind,
        inputs: Vec<(String, Arc<EdgeCounters>)>,
        outlets: Vec<(String, Arc<dyn OutletCounters>)>,
    ) -> NodeStats {
        NodeStats {
            outlets,
            id: id.to_string(),
            op: op.to_string(),
            kind,
            inputs: inputs
                .into_iter()
                .map(|(name, edge)| InputStats { name, received: AtomicU64::new(0), edge })
                .collect(),
            messages_in: AtomicU64::new(0),
            messages_out: AtomicU64::new(0),
            errors: AtomicU64::new(0),
            last_error: Mutex::new(None),
            progress_done: AtomicU64::new(UNSET),
            progress_total: AtomicU64::new(UNSET),
            stage: Mutex::new(None),
            state: AtomicU8::new(NodeState::Starting as u8),
            started_ns: AtomicU64::new(UNSET),
            ended_ns: AtomicU64::new(UNSET),
            busy_ns: AtomicU64::new(0),
        }
    }

    pub(crate) fn record_input(&self, input: usize) {
        self.messages_in.fetch_add(1, Ordering::Relaxed);
        if let Some(stats) = self.inputs.get(input) {
            stats.received.fetch_add(1, Ordering::Relaxed);
        }
    }

    pub(crate) fn record_output(&self) {
        self.messages_out.fetch_add(1, Ordering::Relaxed);
    }

    pub(crate) fn record_busy(&self, spent: Duration) {
        self.busy_ns.fetch_add(spent.as_nanos().min(u64::MAX as u128) as u64, Ordering::Relaxed);
    }

    pub(crate) fn record_error(&self, text: &str) {
        self.errors.fetch_add(1, Ordering::Relaxed);
        *self.last_error.lock().unwrap_or_else(|p| p.into_inner()) = Some(text.to_string());
    }

    pub(crate) fn record_progress(&self, done: u64, total: Option<u64>) {
        self.progress_done.store(done, Ordering::Relaxed);
        self.progress_total.store(total.unwrap_or(UNSET), Ordering::Relaxed);
    }

    pub(crate) fn record_stage(&self, stage: &str, done: u64, total: Option<u64>) {
        let mut slot = self.stage.lock().unwrap_or_else(|p| p.into_inner());
        match slot.as_mut() {
            // The same stage again: no new allocation for its name.
            Some(current) if current.stage == stage => {
                current.done = done;
                current.total = total;
            }
            _ => *slot = Some(StageProgress { stage: stage.to_string(), done, total }),
        }
    }

    pub(crate) fn mark_running(&self, since_graph_start: Duration) {
        self.started_ns.store(nanos(since_graph_start), Ordering::Relaxed);
        self.state.store(NodeState::Running as u8, Ordering::Release);
    }

    pub(crate) fn mark_ended(&self, end: NodeEnd, since_graph_start: Duration) {
        self.ended_ns.store(nanos(since_graph_start), Ordering::Relaxed);
        self.state.store(NodeState::from(end) as u8, Ordering::Release);
    }

    pub fn last_error(&self) -> Option<String> {
        self.last_error.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    pub fn state(&self) -> NodeState {
        NodeState::from_u8(self.state.load(Ordering::Acquire))
    }

    fn snapshot(&self, graph_started: Instant) -> NodeSnapshot {
        let started = self.started_ns.load(Ordering::Relaxed);
        let ended = self.ended_ns.load(Ordering::Relaxed);
        let wall = match (started, ended) {
            (UNSET, _) => Duration::ZERO,
            (s, UNSET) => graph_started.elapsed().saturating_sub(Duration::from_nanos(s)),
            (s, e) => Duration::from_nanos(e.saturating_sub(s)),
        };
        let done = self.progress_done.load(Ordering::Relaxed);
        let total = self.progress_total.load(Ordering::Relaxed);
        NodeSnapshot {
            id: self.id.clone(),
            op: self.op.clone(),
            kind: self.kind,
            state: self.state(),
            messages_in: self.messages_in.load(Ordering::Relaxed),
            messages_out: self.messages_out.load(Ordering::Relaxed),
            inputs: self
                .inputs
                .iter()
                .map(|i| InputSnapshot {
                    name: i.name.clone(),
                    received: i.received.load(Ordering::Relaxed),
                    dropped: i.edge.dropped(),
                })
                .collect(),
            outlets: self
                .outlets
                .iter()
                .map(|(edge, counters)| OutletSnapshot { edge: edge.clone(), counts: counters.counts() })
                .collect(),
            errors: self.errors.load(Ordering::Relaxed),
            last_error: self.last_error(),
            progress: (done != UNSET).then(|| Progress { done, total: (total != UNSET).then_some(total) }),
            stage: self.stage.lock().unwrap_or_else(|p| p.into_inner()).clone(),
            wall_s: wall.as_secs_f64(),
            busy_s: self.busy_ns.load(Ordering::Relaxed) as f64 * 1e-9,
        }
    }
}

fn nanos(d: Duration) -> u64 {
    d.as_nanos().min((UNSET - 1) as u128) as u64
}

/// Where a node is in its life.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
#[repr(u8)]
pub enum NodeState {
    Starting = 0,
    Running = 1,
    Finished = 2,
    Stopped = 3,
    Failed = 4,
    Abandoned = 5,
}

impl NodeState {
    fn from_u8(v: u8) -> NodeState {
        match v {
            1 => NodeState::Running,
            2 => NodeState::Finished,
            3 => NodeState::Stopped,
            4 => NodeState::Failed,
            5 => NodeState::Abandoned,
            _ => NodeState::Starting,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            NodeState::Starting => "starting",
            NodeState::Running => "running",
            NodeState::Finished => "finished",
            NodeState::Stopped => "stopped",
            NodeState::Failed => "failed",
            NodeState::Abandoned => "abandoned",
        }
    }

    pub fn has_ended(self) -> bool {
        !matches!(self, NodeState::Starting | NodeState::Running)
    }
}

impl From<NodeEnd> for NodeState {
    fn from(end: NodeEnd) -> NodeState {
        match end {
            NodeEnd::Finished => NodeState::Finished,
            NodeEnd::Stopped => NodeState::Stopped,
            NodeEnd::Failed => NodeState::Failed,
            NodeEnd::Abandoned => NodeState::Abandoned,
        }
    }
}

/// All counters of a graph at one moment.
#[derive(Clone, Debug, Serialize)]
pub struct GraphSnapshot {
    #[serde(serialize_with = "serialize_secs", rename = "elapsed_s")]
    pub elapsed: Duration,
    pub nodes: Vec<NodeSnapshot>,
}

impl GraphSnapshot {
    /// Messages per second of each node between `earlier` and `self` (see [`NodeSnapshot::throughput`]).
    pub fn rates_since(&self, earlier: &GraphSnapshot) -> Vec<f64> {
        let dt = self.elapsed.saturating_sub(earlier.elapsed).as_secs_f64();
        self.nodes
            .iter()
            .zip(&earlier.nodes)
            .map(
                |(now, then)| {
                    if dt <= 0.0 { 0.0 } else { now.throughput().saturating_sub(then.throughput()) as f64 / dt }
                },
            )
            .collect()
    }
}

/// The counters of one node at one moment.
#[derive(Clone, Debug, Serialize)]
pub struct NodeSnapshot {
    pub id: String,
    pub op: String,
    pub kind: OperatorKind,
    pub state: NodeState,
    /// Messages handed to the operator, over all inputs.
    pub messages_in: u64,
    /// Messages the operator emitted, except sends cut off by a stop.
    pub messages_out: u64,
    pub inputs: Vec<InputSnapshot>,
    /// Edges from this node to other processes (none in a single-process run).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub outlets: Vec<OutletSnapshot>,
    pub errors: u64,
    pub last_error: Option<String>,
    pub progress: Option<Progress>,
    /// The last stage the node reported being in, with its progress.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stage: Option<StageProgress>,
    /// From the node's start to its end (or to now, while it runs).
    pub wall_s: f64,
    /// Time spent inside the operator's hooks (a paced source's sleeps included).
    pub busy_s: f64,
}

impl NodeSnapshot {
    /// The count a rate is made of: messages taken in by sinks, messages put out by the rest.
    pub fn throughput(&self) -> u64 {
        match self.kind {
            OperatorKind::Sink => self.messages_in,
            OperatorKind::Source | OperatorKind::Transform => self.messages_out,
        }
    }

    /// Drops summed over this node's inputs.
    pub fn dropped(&self) -> u64 {
        self.inputs.iter().map(|i| i.dropped).sum()
    }

    /// Average rate over the node's wall time.
    pub fn mean_rate(&self) -> f64 {
        if self.wall_s > 0.0 { self.throughput() as f64 / self.wall_s } else { 0.0 }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct InputSnapshot {
    pub name: String,
    pub received: u64,
    /// Dropped on this input's edge (`drop-oldest`, or offered after this node ended).
    pub dropped: u64,
}

/// The counters of one edge from a node to another process, on the producing side.
#[derive(Clone, Debug, Serialize)]
pub struct OutletSnapshot {
    /// `FROM.OUTPUT-TO.INPUT`.
    pub edge: String,
    /// Sent, dropped, and how many of the sent were built in loaned memory or copied.
    #[serde(flatten)]
    pub counts: OutletCounts,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Progress {
    pub done: u64,
    pub total: Option<u64>,
}

/// Where a long stage inside a node is: `loop closures`, 12 of 45.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct StageProgress {
    pub stage: String,
    pub done: u64,
    pub total: Option<u64>,
}

impl std::fmt::Display for StageProgress {
    /// `loop closures 12/45`, or `integration 120` when the total is unknown.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.total {
            Some(total) => write!(f, "{} {}/{total}", self.stage, self.done),
            None => write!(f, "{} {}", self.stage, self.done),
        }
    }
}

fn serialize_secs<S: serde::Serializer>(d: &Duration, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f64(d.as_secs_f64())
}
