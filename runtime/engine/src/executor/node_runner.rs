//! The life of one node on its own thread: take messages from its inputs (or poll its source),
//! call the operator, apply the node's error policy, and close its outputs when it ends.

use std::any::Any;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::time::{Duration, Instant};

use cellflow_api::{
    DynOperator, EmitError, Emitter, Input, LogLevel, MessageBuf, OperatorError, OperatorKind, OutputBuffer,
    OutputMemory, Outputs, PortSpec, SourceState,
};
use crossbeam_channel::Select;

use super::control::RunControl;
use super::edge::{EdgeReceiver, EdgeSendError, EdgeSender};
use super::events::{ErrorAction, Event, MessageSummary, NodeEnd, NodeErrorEvent, StopCause};
use super::outlet::{Outlet, OutletError, Tap};
use super::stats::NodeStats;
use crate::model::ErrorPolicy;
use crate::stop_signal::StopSignal;

/// One input of a node, as its runner sees it.
pub(crate) struct RunnerInput {
    pub name: String,
    pub receiver: EdgeReceiver,
    /// Timer inputs do not keep a node alive once its other inputs have closed.
    pub is_timer: bool,
}

/// Everything one node thread owns.
pub(crate) struct NodeRunner {
    pub id: String,
    pub op: String,
    pub kind: OperatorKind,
    pub operator: Box<dyn DynOperator>,
    pub output_ports: Vec<PortSpec>,
    pub inputs: Vec<RunnerInput>,
    pub emitter: NodeEmitter,
    pub on_error: ErrorPolicy,
    pub stats: Arc<NodeStats>,
    pub control: Arc<RunControl>,
    pub graph_started: Instant,
}

/// What one operator call ended in, once panics are caught.
enum CallOutcome<T> {
    Ok(T),
    /// A blocked send was interrupted: the graph is stopping, nothing to report.
    Stopping,
    Failed {
        error: String,
        panicked: bool,
    },
}

/// What the runner does after a failure, from the node's policy.
enum AfterError {
    Continue,
    End,
}

impl NodeRunner {
    pub fn run(mut self) -> NodeEnd {
        self.stats.mark_running(self.graph_started.elapsed());
        let (end, call_on_stop) = match self.kind {
            OperatorKind::Source => self.run_source(),
            OperatorKind::Transform | OperatorKind::Sink => self.run_inputs(),
        };
        if call_on_stop {
            self.stop_operator();
        }
        self.stats.mark_ended(end, self.graph_started.elapsed());
        // Dropping the runner drops this node's senders and receivers: downstream inputs close
        // (closure cascades), upstream producers learn that nobody listens here any more.
        // Edges to other processes close the same way unless this is a stop (or a panic, which
        // requests one before the node gets here): then their consumers see a gap, not an end.
        let NodeRunner { id, control, emitter, inputs, .. } = self;
        emitter.close(!control.stop.is_raised());
        drop(inputs);
        control.emit(&Event::NodeStopped { node: id, end });
        end
    }

    /// Returns how the node ended and whether `on_stop` should still be called (not after a panic).
    fn run_source(&mut self) -> (NodeEnd, bool) {
        let mut open: Vec<bool> = vec![true; self.inputs.len()];
        loop {
            if self.control.stop.is_raised() {
                return (NodeEnd::Stopped, true);
            }
            // A source may also have inputs (a trigger, a setting); take what is queued between polls.
            for (i, is_open) in open.iter_mut().enumerate() {
                while *is_open {
                    match self.inputs[i].receiver.try_recv() {
                        Ok(message) => {
                            if let Some(end) = self.deliver(i, &message) {
                                return end;
                            }
                        }
                        Err(super::edge::EdgeEmpty::Empty) => break,
                        Err(super::edge::EdgeEmpty::Closed) => *is_open = false,
                    }
                }
            }
            let started = Instant::now();
            let outcome = {
                let NodeRunner { operator, output_ports, emitter, .. } = self;
                guarded(|| operator.poll_source(&mut Outputs::new(output_ports, emitter)))
            };
            self.stats.record_busy(started.elapsed());
            match outcome {
                CallOutcome::Ok(SourceState::Continue) => {}
                // A source that sees the stop (e.g. its paced sleep was cut short) may answer Done.
                CallOutcome::Ok(SourceState::Done) if self.control.stop.is_raised() => return (NodeEnd::Stopped, true),
                CallOutcome::Ok(SourceState::Done) => return (NodeEnd::Finished, true),
                CallOutcome::Stopping => return (NodeEnd::Stopped, true),
                CallOutcome::Failed { error, panicked } => {
                    if let AfterError::End = self.report(None, None, error, panicked) {
                        return (NodeEnd::Failed, !panicked);
                    }
                }
            }
        }
    }

    fn run_inputs(&mut self) -> (NodeEnd, bool) {
        let mut open: Vec<bool> = vec![true; self.inputs.len()];
        let has_node_inputs = self.inputs.iter().any(|i| !i.is_timer);
        loop {
            // A node ends when every non-timer input has closed and drained (crossbeam hands out
            // queued messages before it reports a disconnection); a node fed by timers alone
            // runs until its timers end at a stop.
            let any_open = if has_node_inputs {
                self.inputs.iter().zip(&open).any(|(input, &o)| o && !input.is_timer)
            } else {
                open.iter().any(|&o| o)
            };
            if !any_open {
                return (NodeEnd::Finished, true);
            }
            if self.control.abort.is_raised() {
                return (NodeEnd::Abandoned, true);
            }
            let (index, received) = {
                let mut select = Select::new();
                let mut slots = Vec::with_capacity(self.inputs.len());
                for (i, input) in self.inputs.iter().enumerate() {
                    if open[i] {
                        select.recv(input.receiver.channel());
                        slots.push(i);
                    }
                }
                let abort_slot = select.recv(self.control.abort.receiver());
                let operation = select.select();
                if operation.index() == abort_slot {
                    let _ = operation.recv(self.control.abort.receiver());
                    return (NodeEnd::Abandoned, true);
                }
                let index = slots[operation.index()];
                (index, operation.recv(self.inputs[index].receiver.channel()))
            };
            match received {
                Ok(message) => {
                    if let Some(end) = self.deliver(index, &message) {
                        return end;
                    }
                }
                Err(_) => open[index] = false,
            }
        }
    }

    /// Hands one message to the operator. `Some(end)` when the node must end now.
    fn deliver(&mut self, index: usize, message: &MessageBuf) -> Option<(NodeEnd, bool)> {
        self.stats.record_input(index);
        let started = Instant::now();
        let outcome = {
            let NodeRunner { operator, output_ports, emitter, inputs, .. } = self;
            let input = Input { port: &inputs[index].name, index, message };
            guarded(|| operator.on_input(input, &mut Outputs::new(output_ports, emitter)))
        };
        self.stats.record_busy(started.elapsed());
        match outcome {
            CallOutcome::Ok(()) => None,
            CallOutcome::Stopping => Some((NodeEnd::Abandoned, true)),
            CallOutcome::Failed { error, panicked } => {
                let port = self.inputs[index].name.clone();
                match self.report(Some(port), Some(MessageSummary::of(message)), error, panicked) {
                    AfterError::Continue => None,
                    AfterError::End => Some((NodeEnd::Failed, !panicked)),
                }
            }
        }
    }

    fn stop_operator(&mut self) {
        let started = Instant::now();
        let outcome = {
            let NodeRunner { operator, output_ports, emitter, .. } = self;
            guarded(|| operator.on_stop(&mut Outputs::new(output_ports, emitter)))
        };
        self.stats.record_busy(started.elapsed());
        if let CallOutcome::Failed { error, panicked } = outcome {
            let _ = self.report(None, None, format!("in on_stop: {error}"), panicked);
        }
    }

    /// Reports an operator failure and applies the node's error policy. A panic always ends the
    /// node: the operator's state after an unwind is not to be trusted.
    fn report(
        &mut self,
        input: Option<String>,
        message: Option<MessageSummary>,
        error: String,
        panicked: bool,
    ) -> AfterError {
        let action = match (self.on_error, panicked) {
            (ErrorPolicy::StopGraph, _) => ErrorAction::StoppedGraph,
            (ErrorPolicy::StopNode, _) | (ErrorPolicy::Continue, true) => ErrorAction::StoppedNode,
            (ErrorPolicy::Continue, false) => ErrorAction::DroppedMessage,
        };
        let event =
            NodeErrorEvent { node: self.id.clone(), op: self.op.clone(), input, message, error, panicked, action };
        self.stats.record_error(&event.to_string());
        self.control.emit(&Event::NodeError(event));
        match action {
            ErrorAction::DroppedMessage => AfterError::Continue,
            ErrorAction::StoppedNode => AfterError::End,
            ErrorAction::StoppedGraph => {
                self.control.request_stop(StopCause::NodeError { node: self.id.clone() });
                AfterError::End
            }
        }
    }
}

/// Runs one operator hook, turning a panic into a report instead of a dead process.
fn guarded<T>(call: impl FnOnce() -> Result<T, OperatorError>) -> CallOutcome<T> {
    match catch_unwind(AssertUnwindSafe(call)) {
        Ok(Ok(value)) => CallOutcome::Ok(value),
        Ok(Err(err)) if err.is_stopping() => CallOutcome::Stopping,
        Ok(Err(err)) => CallOutcome::Failed { error: err.to_string(), panicked: false },
        Err(payload) => CallOutcome::Failed { error: panic_text(payload.as_ref()), panicked: true },
    }
}

pub(crate) fn panic_text(payload: &(dyn Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic with a non-text payload".to_string()
    }
}

/// Where one output of a node goes: in-process edges, and edges to other processes.
pub(crate) struct OutputWiring {
    /// The output port's name (for errors).
    pub name: String,
    pub edges: Vec<EdgeSender>,
    /// Observers that see every message of the output (a recorder), before any edge.
    pub taps: Vec<Box<dyn Tap>>,
    /// In the partition's order; the first one lends the memory of a loan (see [`NodeEmitter`]).
    pub outlets: Vec<Box<dyn Outlet>>,
}

/// The executor's [`Emitter`] for one node: fans each message out to every edge wired to the
/// output, as clones of one `Arc`, and to every outlet (edge to another process) wired to it.
///
/// Loans (`Outputs::loan`): when every consumer of the output is in another process, the loan
/// is a sample of the output's first outlet and sending it publishes that sample (no copy);
/// any further outlet of the output gets a copy. When the output also feeds in-process
/// consumers, the loan is heap memory: they share it as usual and each outlet gets a copy.
pub(crate) struct NodeEmitter {
    pub node: String,
    /// Indexed like the operator spec's outputs.
    pub outputs: Vec<OutputWiring>,
    pub stats: Arc<NodeStats>,
    pub control: Arc<RunControl>,
    /// What ends a blocked send: the stop request for a source (it is stopping anyway), the
    /// abort for everything else (so that queues drain during the grace period). The same
    /// signal ends a blocked send on an outlet.
    pub interrupt: StopSignal,
}

/// How one message fared on the edges and outlets of an output.
#[derive(Default)]
struct Delivery {
    interrupted: bool,
    /// The first outlet that refused the message.
    failed: Option<EmitError>,
}

impl Delivery {
    fn local(&mut self, edges: &[EdgeSender], message: MessageBuf, interrupt: &StopSignal) {
        if let Some((last, others)) = edges.split_last() {
            for edge in others {
                self.interrupted |= edge.send(message.clone(), interrupt) == Err(EdgeSendError::Interrupted);
            }
            self.interrupted |= last.send(message, interrupt) == Err(EdgeSendError::Interrupted);
        }
    }

    fn outlet(&mut self, outlet: &dyn Outlet, sent: Result<(), OutletError>) {
        match sent {
            Ok(()) => {}
            Err(OutletError::Interrupted) => self.interrupted = true,
            Err(OutletError::Failed(reason)) => {
                self.failed.get_or_insert(EmitError::Edge { edge: outlet.edge().to_string(), reason });
            }
        }
    }
}

impl NodeEmitter {
    fn wiring(&self, output: usize) -> Result<&OutputWiring, EmitError> {
        self.outputs.get(output).ok_or_else(|| EmitError::UnknownOutput(format!("#{output}")))
    }

    /// A consumer that has ended is not an error of this node: its edge counts the drop.
    /// A send cut off by a stop is not counted as out, so that after a drained stop every
    /// message counted out of a node was counted into its consumers.
    fn settle(&self, delivery: Delivery) -> Result<(), EmitError> {
        if delivery.interrupted {
            return Err(EmitError::Stopping);
        }
        self.stats.record_output();
        delivery.failed.map_or(Ok(()), Err)
    }

    /// Closes every outlet (see [`Outlet::close`]); in-process edges close when dropped.
    pub fn close(self, end_of_stream: bool) {
        for wiring in self.outputs {
            for outlet in wiring.outlets {
                outlet.close(end_of_stream);
            }
        }
    }
}

impl Emitter for NodeEmitter {
    fn emit(&mut self, output: usize, message: MessageBuf) -> Result<(), EmitError> {
        let wiring = self.wiring(output)?;
        let mut delivery = Delivery::default();
        for tap in &wiring.taps {
            tap.offer(&message);
        }
        for outlet in &wiring.outlets {
            delivery.outlet(outlet.as_ref(), outlet.send_copy(message.bytes(), &self.interrupt));
        }
        delivery.local(&wiring.edges, message, &self.interrupt);
        self.settle(delivery)
    }

    fn loan(&mut self, output: usize, len: usize) -> Result<OutputBuffer, EmitError> {
        let wiring = self.wiring(output)?;
        match wiring.outlets.first() {
            Some(outlet) if wiring.edges.is_empty() => outlet.loan(len).map(OutputBuffer::lent).map_err(|e| {
                EmitError::Loan { output: wiring.name.clone(), len, reason: format!("edge `{}`: {e}", outlet.edge()) }
            }),
            _ => Ok(OutputBuffer::heap(len)),
        }
    }

    fn emit_loan(&mut self, output: usize, buffer: OutputBuffer) -> Result<(), EmitError> {
        let memory = match buffer.into_memory() {
            OutputMemory::Heap(heap) => return self.emit(output, heap.into_message()),
            OutputMemory::Lent(memory) => memory,
        };
        let wiring = self.wiring(output)?;
        let mut delivery = Delivery::default();
        // Copies first: once published, the sample belongs to its consumer.
        if !wiring.edges.is_empty() || !wiring.taps.is_empty() {
            let copy = MessageBuf::copy_from_slice(memory.bytes());
            for tap in &wiring.taps {
                tap.offer(&copy);
            }
            delivery.local(&wiring.edges, copy, &self.interrupt);
        }
        if let Some((first, others)) = wiring.outlets.split_first() {
            for outlet in others {
                delivery.outlet(outlet.as_ref(), outlet.send_copy(memory.bytes(), &self.interrupt));
            }
            delivery.outlet(first.as_ref(), first.send_lent(memory, &self.interrupt));
        }
        self.settle(delivery)
    }

    /// The observer shows the node id before every line, so a line that starts with it
    /// already (`fragments: ...` from node `fragments`) loses that copy.
    fn log(&mut self, level: LogLevel, text: String) {
        let text = match text.strip_prefix(self.node.as_str()).and_then(|rest| rest.strip_prefix(": ")) {
            Some(rest) => rest.to_string(),
            None => text,
        };
        self.control.emit(&Event::Log { node: self.node.clone(), level, text });
    }

    fn progress(&mut self, done: u64, total: Option<u64>) {
        self.stats.record_progress(done, total);
        self.control.emit(&Event::Progress { node: self.node.clone(), done, total });
    }

    fn stage_progress(&mut self, stage: &str, done: u64, total: Option<u64>) {
        self.stats.record_stage(stage, done, total);
        self.control.emit(&Event::StageProgress { node: self.node.clone(), stage: stage.to_string(), done, total });
    }

    fn stop_requested(&self) -> bool {
        self.control.stop.is_raised()
    }

    fn sleep(&mut self, duration: Duration) -> bool {
        self.control.stop.sleep(duration)
    }
}
