use std::time::Duration;

use crate::{EmitError, MessageBuf, OperatorError, OperatorSpec, OutputBuffer, Params, PortSpec};

/// Severity of a message an operator logs; the CLI decides how it is shown.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum LogLevel {
    Debug,
    Info,
    Warn,
    Error,
}

/// What a source says after one [`Operator::poll_source`] call.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SourceState {
    /// Call again.
    Continue,
    /// The source is exhausted (a finite replay reached its end).
    Done,
}

/// What a node knows when it is built.
#[derive(Clone, Debug)]
pub struct InitContext {
    /// The node id in the graph file.
    pub node_id: String,
    /// The names of the inputs wired to this node, in the order [`Input::index`] uses.
    pub input_names: Vec<String>,
}

impl InitContext {
    pub fn new(node_id: impl Into<String>) -> InitContext {
        InitContext { node_id: node_id.into(), input_names: vec![] }
    }
}

/// One message arriving on one input port.
#[derive(Clone, Copy, Debug)]
pub struct Input<'a> {
    /// The input's name (for variadic operators, the name the graph file gave it).
    pub port: &'a str,
    /// Index into [`InitContext::input_names`].
    pub index: usize,
    pub message: &'a MessageBuf,
}

/// The engine's side of [`Outputs`]: where emitted messages, logs and progress go.
/// Implemented by the in-process executor, by a process-boundary transport, and by test harnesses.
pub trait Emitter {
    fn emit(&mut self, output: usize, message: MessageBuf) -> Result<(), EmitError>;
    /// Memory for a message of `len` bytes to be sent on `output` with [`Emitter::emit_loan`].
    /// The default is a zeroed heap buffer; an engine whose output leaves the process lends
    /// its transport's memory instead (see [`OutputBuffer`]).
    fn loan(&mut self, output: usize, len: usize) -> Result<OutputBuffer, EmitError> {
        let _ = output;
        Ok(OutputBuffer::heap(len))
    }
    /// Sends a message built in a buffer from [`Emitter::loan`]. The default seals it into a
    /// [`MessageBuf`] (no copy for a heap buffer) and hands it to [`Emitter::emit`].
    fn emit_loan(&mut self, output: usize, buffer: OutputBuffer) -> Result<(), EmitError> {
        self.emit(output, buffer.into_message())
    }
    fn log(&mut self, level: LogLevel, text: String);
    /// Progress of a finite source: `done` items out of `total` (when known).
    fn progress(&mut self, done: u64, total: Option<u64>);
    /// Progress of a long stage inside a node (`loop closures`, 12 of 45 pairs), shown by the
    /// status view beside the node. The default forgets the stage name and reports the counts.
    fn stage_progress(&mut self, stage: &str, done: u64, total: Option<u64>) {
        let _ = stage;
        self.progress(done, total);
    }
    fn stop_requested(&self) -> bool;
    /// Sleeps up to `duration`; returns early with `false` when a stop is requested.
    fn sleep(&mut self, duration: Duration) -> bool;
}

/// How an operator emits messages, logs and reports progress.
pub struct Outputs<'a> {
    ports: &'a [PortSpec],
    emitter: &'a mut dyn Emitter,
}

impl<'a> Outputs<'a> {
    pub fn new(ports: &'a [PortSpec], emitter: &'a mut dyn Emitter) -> Outputs<'a> {
        Outputs { ports, emitter }
    }

    /// Sends `message` on output `port` to every input wired to it (no copy: edges share the buffer).
    pub fn send(&mut self, port: &str, message: MessageBuf) -> Result<(), EmitError> {
        let index = self.index(port)?;
        self.emitter.emit(index, message)
    }

    /// Memory for one message of exactly `len` bytes to be sent on output `port`: build the
    /// message in it (`Image::build_in`, `RgbdFrame::build_in`), then [`Outputs::send_loan`].
    /// When every consumer of the port is in another process, this is a shared-memory sample of
    /// the edge and the message crosses without a copy; otherwise it is heap memory that
    /// becomes the message without a copy. Up to two loans of one port may be held at once.
    pub fn loan(&mut self, port: &str, len: usize) -> Result<OutputBuffer, EmitError> {
        let index = self.index(port)?;
        self.emitter.loan(index, len)
    }

    /// Sends a message built in a buffer from [`Outputs::loan`] on output `port`, to every
    /// input wired to it. (A buffer loaned for another port is sent too, as a copy.)
    pub fn send_loan(&mut self, port: &str, buffer: OutputBuffer) -> Result<(), EmitError> {
        let index = self.index(port)?;
        self.emitter.emit_loan(index, buffer)
    }

    fn index(&self, port: &str) -> Result<usize, EmitError> {
        self.ports.iter().position(|p| p.name == port).ok_or_else(|| EmitError::UnknownOutput(port.to_string()))
    }

    pub fn log(&mut self, level: LogLevel, text: impl Into<String>) {
        self.emitter.log(level, text.into());
    }

    pub fn progress(&mut self, done: u64, total: Option<u64>) {
        self.emitter.progress(done, total);
    }

    /// Reports where a long stage inside this node is: `stage` in words (`loop closures`),
    /// `done` of `total` steps. Call it at least at each stage's start and end.
    pub fn stage_progress(&mut self, stage: &str, done: u64, total: Option<u64>) {
        self.emitter.stage_progress(stage, done, total);
    }

    pub fn stop_requested(&self) -> bool {
        self.emitter.stop_requested()
    }

    /// Sleeps up to `duration`, waking early (returning `false`) when the graph stops.
    pub fn sleep(&mut self, duration: Duration) -> bool {
        self.emitter.sleep(duration)
    }
}

/// The operator contract. Sources override [`Operator::poll_source`]; transforms and sinks
/// override [`Operator::on_input`]. Every hook has a no-op default.
pub trait Operator: Send + 'static {
    /// Name, ports with their message types, parameters with defaults and docs.
    fn spec() -> OperatorSpec
    where
        Self: Sized;

    /// Builds the operator from checked parameters. Open files and devices here, so that a
    /// missing file is reported before the graph starts.
    fn new(params: &Params, ctx: &InitContext) -> Result<Self, OperatorError>
    where
        Self: Sized;

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let _ = (input, out);
        Ok(())
    }

    /// Sources only: produce the next message(s). The engine calls this in a loop until it
    /// returns [`SourceState::Done`] or the graph stops; pace with [`Outputs::sleep`].
    fn poll_source(&mut self, out: &mut Outputs<'_>) -> Result<SourceState, OperatorError> {
        let _ = out;
        Ok(SourceState::Done)
    }

    /// Called once when the node's inputs are all closed, or the graph stops.
    fn on_stop(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let _ = out;
        Ok(())
    }
}

/// The object-safe face of [`Operator`] that the engine holds.
pub trait DynOperator: Send {
    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError>;
    fn poll_source(&mut self, out: &mut Outputs<'_>) -> Result<SourceState, OperatorError>;
    fn on_stop(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError>;
}

impl<T: Operator> DynOperator for T {
    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        Operator::on_input(self, input, out)
    }
    fn poll_source(&mut self, out: &mut Outputs<'_>) -> Result<SourceState, OperatorError> {
        Operator::poll_source(self, out)
    }
    fn on_stop(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        Operator::on_stop(self, out)
    }
}
