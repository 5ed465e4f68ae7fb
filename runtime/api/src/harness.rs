//! A test harness for operators: run one without a graph, an engine or threads.
//!
//! ```ignore
//! let mut rec = RecordingEmitter::default();
//! let spec = MyOp::spec();
//! let mut op = MyOp::new(&spec.default_params().with("path", dir), &InitContext::new("n"))?;
//! op.on_input(Input { port: "in", index: 0, message: &msg }, &mut rec.outputs(&spec))?;
//! assert_eq!(rec.sent.len(), 1);
//! ```

use std::time::Duration;

use crate::{EmitError, Emitter, LogLevel, MessageBuf, OperatorSpec, OutputBuffer, Outputs};

/// An [`Emitter`] that records everything an operator does. Sleeping only adds up the requested
/// time, so paced sources run instantly in tests; set `stop` to make the operator see a stop.
#[derive(Default)]
pub struct RecordingEmitter {
    /// (output index, message), in emission order; messages built in a loan included.
    pub sent: Vec<(usize, MessageBuf)>,
    /// How many of `sent` were built in a buffer from [`Outputs::loan`] (the engine's output
    /// allocation hook) and sent with [`Outputs::send_loan`].
    pub sent_loaned: usize,
    pub logs: Vec<(LogLevel, String)>,
    pub progress: Vec<(u64, Option<u64>)>,
    /// (stage, done, total) of every [`Outputs::stage_progress`] call; the counts are also
    /// recorded in `progress`, as an engine without stages would see them.
    pub stages: Vec<(String, u64, Option<u64>)>,
    pub slept: Duration,
    /// What `stop_requested` answers, and whether `sleep` reports an interruption.
    pub stop: bool,
}

impl RecordingEmitter {
    /// [`Outputs`] for an operator with this spec, recording into `self`.
    pub fn outputs<'a>(&'a mut self, spec: &'a OperatorSpec) -> Outputs<'a> {
        Outputs::new(&spec.outputs, self)
    }

    /// The messages sent on output `index`.
    pub fn sent_on(&self, index: usize) -> impl Iterator<Item = &MessageBuf> {
        self.sent.iter().filter(move |(i, _)| *i == index).map(|(_, m)| m)
    }

    /// The logged lines, without their levels.
    pub fn log_lines(&self) -> Vec<&str> {
        self.logs.iter().map(|(_, l)| l.as_str()).collect()
    }
}

impl Emitter for RecordingEmitter {
    fn emit(&mut self, output: usize, message: MessageBuf) -> Result<(), EmitError> {
        self.sent.push((output, message));
        Ok(())
    }
    fn emit_loan(&mut self, output: usize, buffer: OutputBuffer) -> Result<(), EmitError> {
        self.sent_loaned += 1;
        self.emit(output, buffer.into_message())
    }
    fn log(&mut self, level: LogLevel, text: String) {
        self.logs.push((level, text));
    }
    fn progress(&mut self, done: u64, total: Option<u64>) {
        self.progress.push((done, total));
    }
    fn stage_progress(&mut self, stage: &str, done: u64, total: Option<u64>) {
        self.stages.push((stage.to_string(), done, total));
        self.progress(done, total);
    }
    fn stop_requested(&self) -> bool {
        self.stop
    }
    fn sleep(&mut self, duration: Duration) -> bool {
        self.slept += duration;
        !self.stop
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{OperatorKind, PortSpec, PortType};

    #[test]
    fn a_message_built_in_a_loan_is_recorded_as_sent_and_as_loaned() {
        let spec = OperatorSpec::new("test/loan", OperatorKind::Source, "loans")
            .output(PortSpec::new("a", PortType::Any, "first"))
            .output(PortSpec::new("b", PortType::Any, "second"));
        let mut rec = RecordingEmitter::default();
        let mut out = rec.outputs(&spec);
        let mut buffer = out.loan("b", 16).expect("a heap loan");
        buffer.bytes_mut()[0] = 42;
        let at = buffer.bytes().as_ptr();
        out.send_loan("b", buffer).expect("sent");
        out.send("a", MessageBuf::copy_from_slice(&[0; 8])).expect("sent");
        assert_eq!(out.loan("c", 8).err(), Some(EmitError::UnknownOutput("c".into())));
        assert_eq!((rec.sent.len(), rec.sent_loaned), (2, 1));
        let loaned = rec.sent_on(1).next().expect("on b");
        assert_eq!((loaned.as_ptr(), loaned.bytes()[0]), (at, 42), "the loaned memory itself, no copy");
    }
}
