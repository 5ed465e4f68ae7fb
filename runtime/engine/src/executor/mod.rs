//! The in-process executor: runs a checked [`Graph`] with one thread per node and bounded
//! crossbeam channels of shared buffers ([`edge`](mod@edge)) between them.
//!
//! ```text
//! Executor::new(&graph, &registry).grace_period(d).on_event(f).start()?  -> RunningGraph
//! RunningGraph::{stats(), stop_handle(), request_stop(), wait() -> RunReport}
//! ```
//!
//! An output may also feed edges that leave the process: [`Executor::outlet`] attaches an
//! [`Outlet`] to it, driven by the producing node's thread ([`outlet`]).
//!
//! Key design decisions:
//! - every operator is built before any thread starts, so a missing file is reported naming
//!   its node and nothing runs ([`StartError`]);
//! - a message is an `Arc`: an edge moves the pointer, fan-out clones it, nobody copies bytes;
//! - stopping is two-step ([`StopHandle`]): a stop ends sources and timers and lets the
//!   resulting closure cascade, draining every queue; if that takes longer than the grace
//!   period, an abort makes every node abandon its queue;
//! - termination needs no coordinator: a node ends when its non-timer inputs have closed and
//!   drained, and ending drops its senders, which closes the inputs downstream.

pub mod edge;
pub mod events;
pub mod outlet;
pub mod stats;

mod control;
mod node_runner;
mod timer;

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use cellflow_api::{InitContext, OperatorError, OperatorKind, PortSpec, PortType, Registry};
use crossbeam_channel::{Receiver, RecvTimeoutError};
use serde::Serialize;

pub use control::StopHandle;
pub use edge::{EdgeReceiver, EdgeSendError, EdgeSender, edge};
pub use events::{ErrorAction, Event, EventSink, MessageSummary, NodeEnd, NodeErrorEvent, StopCause};
pub use outlet::{Outlet, OutletCounters, OutletCounts, OutletError, Tap};
pub use stats::{
    GraphSnapshot, GraphStats, InputSnapshot, NodeSnapshot, NodeState, NodeStats, OutletSnapshot, Progress,
    StageProgress,
};

use crate::model::{Graph, InputSource};
use control::RunControl;
use node_runner::{NodeEmitter, NodeRunner, OutputWiring, RunnerInput};

/// How long queues may drain after a stop request before they are abandoned.
pub const DEFAULT_GRACE_PERIOD: Duration = Duration::from_secs(2);

/// The longest grace period a run takes (`cellflow run --grace-period` refuses more); longer
/// ones are cut to this, so that a deadline computed from one always exists.
pub const MAX_GRACE_PERIOD: Duration = Duration::from_secs(3_600);

/// How long [`RunningGraph::wait`] still waits, after abandoning queues, for nodes stuck inside
/// an operator call before it gives up on them (their threads are left to die with the process).
const ABANDON_WAIT: Duration = Duration::from_millis(500);

/// Builds and starts a running graph.
pub struct Executor<'a> {
    graph: &'a Graph,
    registry: &'a Registry,
    grace_period: Duration,
    events: EventSink,
    /// (node, output, outlet), in the order they were attached.
    outlets: Vec<(String, String, Box<dyn Outlet>)>,
    /// (node, output, tap).
    taps: Vec<(String, String, Box<dyn Tap>)>,
}

impl<'a> Executor<'a> {
    pub fn new(graph: &'a Graph, registry: &'a Registry) -> Executor<'a> {
        Executor {
            graph,
            registry,
            grace_period: DEFAULT_GRACE_PERIOD,
            events: Arc::new(|_: &Event| {}),
            outlets: Vec::new(),
            taps: Vec::new(),
        }
    }

    /// Wires output `output` of node `node` to an edge that leaves this process, besides any
    /// in-process edges. The first outlet attached to an output lends the memory of its loans.
    pub fn outlet(mut self, node: &str, output: &str, outlet: Box<dyn Outlet>) -> Executor<'a> {
        self.outlets.push((node.to_string(), output.to_string(), outlet));
        self
    }

    /// Hands every message output `output` of node `node` sends to `tap` as well (a recorder).
    pub fn tap(mut self, node: &str, output: &str, tap: Box<dyn Tap>) -> Executor<'a> {
        self.taps.push((node.to_string(), output.to_string(), tap));
        self
    }

    /// How long queues may drain after a stop request (default [`DEFAULT_GRACE_PERIOD`], at
    /// most [`MAX_GRACE_PERIOD`]).
    pub fn grace_period(mut self, grace_period: Duration) -> Executor<'a> {
        self.grace_period = grace_period.min(MAX_GRACE_PERIOD);
        self
    }

    /// Where events go. The callback runs on node threads, inline: keep it quick (forward to
    /// a channel, print a line).
    pub fn on_event(mut self, sink: impl Fn(&Event) + Send + Sync + 'static) -> Executor<'a> {
        self.events = Arc::new(sink);
        self
    }

    /// Builds every operator, wires every edge, then starts one thread per node and per timer.
    /// Nothing runs unless every node could be built.
    pub fn start(mut self) -> Result<RunningGraph, StartError> {
        let started = Instant::now();
        let control = Arc::new(RunControl::new(self.events.clone()));
        let outlets = std::mem::take(&mut self.outlets);
        let taps = std::mem::take(&mut self.taps);
        let mut plan = self.plan(&control, started, outlets, taps)?;

        let (done_tx, done_rx) = crossbeam_channel::unbounded::<usize>();
        let mut timer_threads = Vec::new();
        for (name, period, sender) in plan.timers.drain(..) {
            match timer::spawn_timer(name.clone(), period, sender, control.stop.clone()) {
                Ok(handle) => timer_threads.push(handle),
                Err(source) => return Err(abandon_start(&control, name, source)),
            }
        }
        let mut node_threads = Vec::with_capacity(plan.runners.len());
        let mut runners = plan.runners.into_iter().enumerate();
        while let Some((index, runner)) = runners.next() {
            let done_tx = done_tx.clone();
            let id = runner.id.clone();
            let spawned = std::thread::Builder::new().name(format!("cf:{id}")).spawn(move || {
                // Sends on drop, so the supervisor hears of the end even if the runner itself panics.
                let _done = DoneGuard { index, done_tx };
                runner.run();
            });
            match spawned {
                Ok(handle) => node_threads.push(Some(handle)),
                Err(source) => {
                    // The runners not yet started are dropped here, closing their edges.
                    drop(runners);
                    return Err(abandon_start(&control, id, source));
                }
            }
        }
        Ok(RunningGraph {
            graph_name: self.graph.name.clone(),
            stats: Arc::new(GraphStats::new(started, plan.stats)),
            control,
            done_rx,
            node_threads,
            timer_threads,
            grace_period: self.grace_period,
            started,
        })
    }

    /// Builds operators and edges; reports every node that cannot be started at once.
    fn plan(
        &self,
        control: &Arc<RunControl>,
        started: Instant,
        outlets: Vec<(String, String, Box<dyn Outlet>)>,
        taps: Vec<(String, String, Box<dyn Tap>)>,
    ) -> Result<Plan, StartError> {
        let graph = self.graph;
        let mut failures = Vec::new();

        // Operators first: construction errors (a missing file, a device that is absent) are
        // what a user most needs to hear about before anything moves.
        let mut built = Vec::with_capacity(graph.nodes.len());
        for node in &graph.nodes {
            let Some(entry) = self.registry.get(&node.op) else {
                failures.push(NodeStartError::UnknownOperator { node: node.id.clone(), op: node.op.clone() });
                built.push(None);
                continue;
            };
            let ctx = InitContext {
                node_id: node.id.clone(),
                input_names: node.inputs.iter().map(|i| i.name.clone()).collect(),
            };
            // A constructor is operator code like `on_input`: a panic in it is reported with the
            // node, and the graph does not start, instead of taking the process down.
            match catch_unwind(AssertUnwindSafe(|| entry.build(&node.params, &ctx))) {
                Ok(Ok(operator)) => {
                    let outputs = if entry.spec.variadic_outputs {
                        // Outputs the graph file declared: their names and types become ports.
                        node.outputs
                            .iter()
                            .map(|o| {
                                let ty = PortType::Named(crate::model::intern(&o.type_name));
                                PortSpec::new(crate::model::intern(&o.name), ty, "declared in the graph file")
                            })
                            .collect()
                    } else {
                        entry.spec.outputs.clone()
                    };
                    built.push(Some((operator, entry.spec.kind, outputs)))
                }
                Ok(Err(error)) => {
                    failures.push(NodeStartError::Build { node: node.id.clone(), op: node.op.clone(), error });
                    built.push(None);
                }
                Err(payload) => {
                    let panic = node_runner::panic_text(payload.as_ref());
                    failures.push(NodeStartError::BuildPanicked { node: node.id.clone(), op: node.op.clone(), panic });
                    built.push(None);
                }
            }
        }

        // Then edges: one per (output, input) pair; fan-out means several edges per output.
        let mut senders: Vec<Vec<Vec<EdgeSender>>> = built
            .iter()
            .map(|b| (0..b.as_ref().map_or(0, |(_, _, outputs)| outputs.len())).map(|_| Vec::new()).collect())
            .collect();
        let mut receivers: Vec<Vec<RunnerInput>> = Vec::with_capacity(graph.nodes.len());
        let mut timers = Vec::new();
        for node in &graph.nodes {
            let mut inputs = Vec::with_capacity(node.inputs.len());
            for input in &node.inputs {
                let (tx, rx) = edge(input.queue, input.policy);
                let is_timer = match &input.source {
                    InputSource::Timer(period) => {
                        timers.push((format!("cf:{}.{}:timer", node.id, input.name), *period, tx));
                        true
                    }
                    InputSource::Node { node: from, output } => {
                        let slot = graph.node_index(from).and_then(|p| {
                            let (_, _, ports) = built[p].as_ref()?;
                            let o = ports.iter().position(|port| port.name == output)?;
                            Some((p, o))
                        });
                        match slot {
                            Some((p, o)) => senders[p][o].push(tx),
                            None if graph.node_index(from).is_some_and(|p| built[p].is_none()) => {
                                // The producer failed to build; that failure is already reported.
                            }
                            None => failures.push(NodeStartError::MissingSource {
                                node: node.id.clone(),
                                input: input.name.clone(),
                                from: format!("{from}.{output}"),
                            }),
                        }
                        false
                    }
                };
                inputs.push(RunnerInput { name: input.name.clone(), receiver: rx, is_timer });
            }
            receivers.push(inputs);
        }
        let mut wired_outlets: Vec<Vec<Vec<Box<dyn Outlet>>>> =
            senders.iter().map(|outputs| outputs.iter().map(|_| Vec::new()).collect()).collect();
        for (node, output, outlet) in outlets {
            let slot = graph.node_index(&node).and_then(|p| {
                let (_, _, ports) = built[p].as_ref()?;
                Some((p, ports.iter().position(|port| port.name == output)?))
            });
            match slot {
                Some((p, o)) => wired_outlets[p][o].push(outlet),
                None if graph.node_index(&node).is_some_and(|p| built[p].is_none()) => {}
                None => failures.push(NodeStartError::UnknownOutlet { node, output, edge: outlet.edge().to_string() }),
            }
        }
        let mut wired_taps: Vec<Vec<Vec<Box<dyn Tap>>>> =
            senders.iter().map(|outputs| outputs.iter().map(|_| Vec::new()).collect()).collect();
        for (node, output, tap) in taps {
            let slot = graph.node_index(&node).and_then(|p| {
                let (_, _, ports) = built[p].as_ref()?;
                Some((p, ports.iter().position(|port| port.name == output)?))
            });
            match slot {
                Some((p, o)) => wired_taps[p][o].push(tap),
                None if graph.node_index(&node).is_some_and(|p| built[p].is_none()) => {}
                None => failures.push(NodeStartError::UnknownOutlet { node, output, edge: "record".to_string() }),
            }
        }
        if !failures.is_empty() {
            return Err(StartError::Nodes(failures));
        }

        let mut runners = Vec::with_capacity(graph.nodes.len());
        let mut stats = Vec::with_capacity(graph.nodes.len());
        let wired = senders.into_iter().zip(wired_outlets).zip(wired_taps);
        let parts = graph.nodes.iter().zip(built).zip(wired).zip(receivers);
        for (((node, built), ((edges, outlets), taps)), inputs) in parts {
            // Every node was built: plan() returned above with the failures otherwise.
            let Some((operator, kind, output_ports)) = built else { continue };
            let outputs: Vec<OutputWiring> = output_ports
                .iter()
                .zip(edges.into_iter().zip(outlets).zip(taps))
                .map(|(port, ((edges, outlets), taps))| OutputWiring {
                    name: port.name.to_string(),
                    edges,
                    taps,
                    outlets,
                })
                .collect();
            let node_stats = Arc::new(NodeStats::new(
                &node.id,
                &node.op,
                kind,
                inputs.iter().map(|i| (i.name.clone(), i.receiver.counters().clone())).collect(),
                outputs
                    .iter()
                    .flat_map(|o| o.outlets.iter().map(|outlet| (outlet.edge().to_string(), outlet.counters())))
                    .collect(),
            ));
            let interrupt = match kind {
                OperatorKind::Source => control.stop.clone(),
                OperatorKind::Transform | OperatorKind::Sink => control.abort.clone(),
            };
            runners.push(NodeRunner {
                id: node.id.clone(),
                op: node.op.clone(),
                kind,
                operator,
                output_ports,
                inputs,
                emitter: NodeEmitter {
                    node: node.id.clone(),
                    outputs,
                    stats: node_stats.clone(),
                    control: control.clone(),
                    interrupt,
                },
                on_error: node.on_error,
                stats: node_stats.clone(),
                control: control.clone(),
                graph_started: started,
            });
            stats.push(node_stats);
        }
        Ok(Plan { runners, stats, timers })
    }
}

struct Plan {
    runners: Vec<NodeRunner>,
    stats: Vec<Arc<NodeStats>>,
    timers: Vec<(String, Duration, EdgeSender)>,
}

struct DoneGuard {
    index: usize,
    done_tx: crossbeam_channel::Sender<usize>,
}

impl Drop for DoneGuard {
    fn drop(&mut self) {
        let _ = self.done_tx.send(self.index);
    }
}

fn abandon_start(control: &RunControl, thread: String, source: std::io::Error) -> StartError {
    control.stop.raise();
    control.abort.raise();
    StartError::Spawn { thread, source }
}

/// A graph whose threads are running.
pub struct RunningGraph {
    graph_name: String,
    stats: Arc<GraphStats>,
    control: Arc<RunControl>,
    done_rx: Receiver<usize>,
    node_threads: Vec<Option<JoinHandle<()>>>,
    timer_threads: Vec<JoinHandle<()>>,
    grace_period: Duration,
    started: Instant,
}

impl RunningGraph {
    /// Live counters; cheap to clone and read from any thread.
    pub fn stats(&self) -> Arc<GraphStats> {
        self.stats.clone()
    }

    pub fn stop_handle(&self) -> StopHandle {
        StopHandle { control: self.control.clone() }
    }

    /// Same as [`StopHandle::request_stop`].
    pub fn request_stop(&self) {
        self.stop_handle().request_stop();
    }

    /// Waits until every node has ended: on its own, or after a stop request plus at most the
    /// grace period (then queues are abandoned).
    pub fn wait(mut self) -> RunReport {
        let mut running = self.node_threads.len();
        let mut ended = vec![false; self.node_threads.len()];
        let mut on_ended = |index: usize, running: &mut usize| {
            if let Some(flag) = ended.get_mut(index).filter(|f| !**f) {
                *flag = true;
                *running -= 1;
            }
        };

        // Phase 1: until everything ends, or a stop request's grace period runs out.
        let mut grace_over = false;
        while running > 0 {
            let deadline = self.control.cause().map(|(_, at)| at + self.grace_period);
            match deadline {
                None => {
                    crossbeam_channel::select! {
                        recv(self.done_rx) -> index => if let Ok(index) = index { on_ended(index, &mut running) },
                        recv(self.control.stop.receiver()) -> _ => {
                            // A stop without a recorded cause is the cleanup raise; wait for that too.
                            if self.control.cause().is_none()
                                && let Ok(index) = self.done_rx.recv()
                            {
                                on_ended(index, &mut running)
                            }
                        }
                    }
                }
                Some(deadline) => match self.done_rx.recv_deadline(deadline) {
                    Ok(index) => on_ended(index, &mut running),
                    Err(RecvTimeoutError::Timeout) => {
                        grace_over = true;
                        break;
                    }
                    Err(RecvTimeoutError::Disconnected) => break,
                },
            }
        }

        // Phase 2: the grace period is over; abandon queues and wait a little for the rest.
        let mut unresponsive = Vec::new();
        if grace_over {
            let snapshot = self.stats.snapshot();
            let unfinished: Vec<String> =
                snapshot.nodes.iter().filter(|n| !n.state.has_ended()).map(|n| n.id.clone()).collect();
            self.control.emit(&Event::GracePeriodOver { unfinished });
            self.control.abort.raise();
            let deadline = Instant::now() + ABANDON_WAIT;
            while running > 0 {
                match self.done_rx.recv_deadline(deadline) {
                    Ok(index) => on_ended(index, &mut running),
                    Err(_) => break,
                }
            }
            for (index, stat) in self.stats.nodes().iter().enumerate() {
                if !ended[index] {
                    unresponsive.push(stat.id.clone());
                }
            }
        }

        // Every node is done: wake timers still sleeping out a long period, then join.
        self.control.stop.raise();
        for (index, handle) in self.node_threads.iter_mut().enumerate() {
            if ended[index]
                && let Some(handle) = handle.take()
            {
                let _ = handle.join();
            }
        }
        for handle in self.timer_threads.drain(..) {
            let _ = handle.join();
        }

        let outcome = match self.control.cause() {
            None => Outcome::Completed,
            Some((StopCause::Request, _)) => Outcome::Stopped,
            Some((StopCause::NodeError { node }, _)) => {
                let error = self.stats.nodes().iter().find(|n| n.id == node).and_then(|n| n.last_error());
                Outcome::Failed { node, error: error.unwrap_or_default() }
            }
        };
        let snapshot = self.stats.snapshot();
        RunReport {
            graph: self.graph_name.clone(),
            outcome,
            wall_s: self.started.elapsed().as_secs_f64(),
            nodes: snapshot.nodes,
            unresponsive,
        }
    }
}

impl Drop for RunningGraph {
    /// A graph dropped without [`RunningGraph::wait`] is aborted; its threads end on their own.
    fn drop(&mut self) {
        if self.node_threads.iter().any(Option::is_some) {
            self.control.stop.raise();
            self.control.abort.raise();
        }
    }
}

/// How a run ended, and every node's final counters.
#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    pub graph: String,
    pub outcome: Outcome,
    pub wall_s: f64,
    pub nodes: Vec<NodeSnapshot>,
    /// Nodes still inside an operator call after the grace period and the abort; their threads
    /// were left running.
    pub unresponsive: Vec<String>,
}

impl RunReport {
    pub fn node(&self, id: &str) -> Option<&NodeSnapshot> {
        self.nodes.iter().find(|n| n.id == id)
    }
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Outcome {
    /// Every source finished and every queue drained.
    Completed,
    /// Stopped on request (Ctrl-C, SIGTERM, the embedding program).
    Stopped,
    /// A node with `on_error: stop-graph` failed.
    Failed { node: String, error: String },
}

/// Why a graph could not be started. Nothing runs when this is returned.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StartError {
    /// Some nodes could not be built or wired; every one of them is listed.
    #[error("{}", list_failures(.0))]
    Nodes(Vec<NodeStartError>),
    /// The operating system refused a thread.
    #[error("cannot start thread `{thread}`: {source}")]
    Spawn { thread: String, source: std::io::Error },
}

fn list_failures(failures: &[NodeStartError]) -> String {
    let lines: Vec<String> = failures.iter().map(|f| f.to_string()).collect();
    lines.join("\n")
}

/// Why one node could not be started.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NodeStartError {
    #[error("node `{node}`: operator `{op}` is not registered in this build")]
    UnknownOperator { node: String, op: String },
    /// The operator's constructor failed (a file that does not exist, a bad parameter combination).
    #[error("node `{node}` ({op}): {error}")]
    Build { node: String, op: String, error: OperatorError },
    /// The operator's constructor panicked: a bug in the operator, caught and reported.
    #[error("node `{node}` ({op}) panicked while it was built: {panic}")]
    BuildPanicked { node: String, op: String, panic: String },
    #[error("node `{node}`: input `{input}` reads `{from}`, which no node provides")]
    MissingSource { node: String, input: String, from: String },
    /// An edge to another process was attached to an output that does not exist.
    #[error("edge `{edge}` leaves from `{node}.{output}`, which no node provides")]
    UnknownOutlet { node: String, output: String, edge: String },
}

impl NodeStartError {
    pub fn node(&self) -> &str {
        match self {
            NodeStartError::UnknownOperator { node, .. }
            | NodeStartError::Build { node, .. }
            | NodeStartError::BuildPanicked { node, .. }
            | NodeStartError::MissingSource { node, .. }
            | NodeStartError::UnknownOutlet { node, .. } => node,
        }
    }
}
