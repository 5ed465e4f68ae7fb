//! The life of one group process (a child of the supervisor): run its share of the graph
//! ([`crate::partition::Partition::share_of`]) with the in-process executor, and end the
//! process the way the supervisor's restart policy needs to hear it.
//!
//! Key design decision: **a panic ends the process.** In one process a panicking node stops
//! alone and the others go on; in a group process the panic means this process's state is
//! suspect, so the group stops and the process exits with [`EXIT_NODE_PANICKED`]: that is a
//! failure, and `restart: on-failure` brings the whole group back with fresh operators. The
//! other processes see a gap on their shared-memory inputs, not an error.
//!
//! Edges going out of the process are outlets of their producers' outputs
//! ([`crate::shm::bridge::ShmOutlet`]), opened before anything runs; a blocked send on one is
//! ended by the executor's two-step stop like any blocked send. So that this happens before
//! the supervisor's SIGKILL, a group process drains for at most [`GROUP_GRACE_PERIOD`], half
//! the supervisor's default grace period.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use cellflow_api::Registry;

use crate::executor::{DEFAULT_GRACE_PERIOD, Event, Executor, Outcome, RunReport, StartError, StopHandle};
use crate::model::Graph;
use crate::partition::{Partition, PartitionError, RunBinding};
use crate::shm::ShmDomain;
use crate::shm::bridge::{ShmOutlet, ShmOutletError};

/// How long a group process lets its queues drain after a stop before it abandons them (and
/// interrupts blocked sends of transforms and sinks): well inside the supervisor's default
/// grace period, so that the process ends on its own before it would be killed.
pub const GROUP_GRACE_PERIOD: Duration = Duration::from_millis(DEFAULT_GRACE_PERIOD.as_millis() as u64 / 2);

/// Exit status of a group process whose node panicked (EX_SOFTWARE).
pub const EXIT_NODE_PANICKED: i32 = 70;
/// Exit status of a group process whose graph failed under `on_error: stop-graph`.
pub const EXIT_GRAPH_FAILED: i32 = 1;
/// Exit status of a group process that could not start its share.
pub const EXIT_START_FAILED: i32 = 2;

/// Why a group process could not run.
#[derive(Debug, thiserror::Error)]
pub enum GroupRunError {
    #[error(transparent)]
    Partition(#[from] PartitionError),
    #[error("cannot start process `{process}`: {source}")]
    Start { process: String, source: StartError },
    #[error("process `{process}` cannot open its end of edge `{edge}`: {source}")]
    Outlet { process: String, edge: String, source: ShmOutletError },
}

/// How a group process ended, and the status it should exit with.
pub struct GroupOutcome {
    pub report: RunReport,
    /// A node panicked (the process stopped because of it).
    pub panicked: Option<String>,
}

impl GroupOutcome {
    pub fn exit_code(&self) -> i32 {
        if self.panicked.is_some() {
            EXIT_NODE_PANICKED
        } else if matches!(self.report.outcome, Outcome::Failed { .. }) {
            EXIT_GRAPH_FAILED
        } else {
            0
        }
    }
}

/// A group process about to run: its share of the graph, a registry with the bridges, and the
/// producing ends of its outgoing edges.
pub struct GroupProcess {
    share: Graph,
    registry: Registry,
    /// (producer node, output, outlet), in the partition's order.
    outlets: Vec<(String, String, ShmOutlet)>,
    grace_period: Duration,
}

impl GroupProcess {
    /// `registry` is the binary's own; the shared-memory bridge operators are added to it.
    pub fn new(
        graph: &Graph,
        process: &str,
        binding: &RunBinding,
        mut registry: Registry,
    ) -> Result<GroupProcess, GroupRunError> {
        let partition = Partition::of(graph);
        let share = partition.share_of(graph, process, binding)?;
        crate::shm::bridge::register(&mut registry);
        let mut outlets = Vec::new();
        for crossing in partition.outgoing(process) {
            let outlet_error =
                |source| GroupRunError::Outlet { process: process.to_string(), edge: crossing.edge.clone(), source };
            let domain = ShmDomain::new(&binding.prefix).map_err(|e| outlet_error(e.into()))?;
            let outlet = ShmOutlet::open(&domain, &binding.instance, process, &crossing.edge, crossing.edge_spec())
                .map_err(outlet_error)?;
            outlets.push((crossing.from_node.clone(), crossing.from_output.clone(), outlet));
        }
        Ok(GroupProcess { share, registry, outlets, grace_period: GROUP_GRACE_PERIOD })
    }

    /// How long queues may drain after a stop (default [`GROUP_GRACE_PERIOD`]); keep it shorter
    /// than the supervisor's grace period.
    pub fn grace_period(mut self, grace_period: Duration) -> GroupProcess {
        self.grace_period = grace_period;
        self
    }

    pub fn share(&self) -> &Graph {
        &self.share
    }

    /// Runs the share until it ends, a node panics, or `on_started` is handed a stop handle
    /// that someone uses (a SIGTERM handler). `on_event` sees every executor event.
    pub fn run(
        self,
        on_started: impl FnOnce(StopHandle),
        on_event: impl Fn(&Event) + Send + Sync + 'static,
    ) -> Result<GroupOutcome, GroupRunError> {
        let panicked: Arc<std::sync::Mutex<Option<String>>> = Arc::default();
        let stop_now = Arc::new(AtomicBool::new(false));
        // The stop is requested from the panicking node's own thread, inside the event, before
        // that node closes its outputs: so the bridges downstream of it see a stop, not the end
        // of a stream, and say nothing to the other processes (a gap).
        let handle_cell: Arc<OnceLock<StopHandle>> = Arc::default();
        let (panic_tx, panic_rx) = crossbeam_channel::bounded::<()>(1);
        let running = {
            let panicked = panicked.clone();
            let stop_now = stop_now.clone();
            let handle_cell = handle_cell.clone();
            let mut executor = Executor::new(&self.share, &self.registry).grace_period(self.grace_period);
            for (node, output, outlet) in self.outlets {
                executor = executor.outlet(&node, &output, Box::new(outlet));
            }
            executor
                .on_event(move |event| {
                    if let Event::NodeError(error) = event
                        && error.panicked
                        && !stop_now.swap(true, Ordering::AcqRel)
                    {
                        if let Ok(mut slot) = panicked.lock() {
                            *slot = Some(format!("node `{}` panicked: {}", error.node, error.error));
                        }
                        match handle_cell.get() {
                            Some(handle) => handle.request_stop(),
                            // A panic before `start` returned: the watcher below makes the request.
                            None => {
                                let _ = panic_tx.try_send(());
                            }
                        }
                    }
                    on_event(event);
                })
                .start()
                .map_err(|source| GroupRunError::Start { process: self.share.name.clone(), source })?
        };
        let _ = handle_cell.set(running.stop_handle());
        let handle = running.stop_handle();
        on_started(running.stop_handle());
        let watcher = std::thread::spawn(move || {
            if panic_rx.recv().is_ok() {
                handle.request_stop();
            }
        });
        let report = running.wait();
        drop(watcher);
        let panicked = panicked.lock().ok().and_then(|p| p.clone());
        Ok(GroupOutcome { report, panicked })
    }
}
