//! What a running graph tells its observer: errors, logs, progress, nodes that stopped.
//!
//! Events go to one callback ([`EventSink`]) called on the thread where they happen, so the
//! executor never buffers them; the CLI forwards them to its status view or prints JSON lines.

use std::sync::Arc;

use cellflow_api::{LogLevel, MessageBuf};
use cellflow_schemas::StructuredView;
use serde::Serialize;

/// The observer of a running graph. It must be quick: node threads call it inline.
pub type EventSink = Arc<dyn Fn(&Event) + Send + Sync>;

/// Something that happened while the graph ran.
#[derive(Clone, Debug, Serialize)]
#[serde(tag = "event", rename_all = "kebab-case")]
pub enum Event {
    /// An operator returned an error or panicked.
    NodeError(NodeErrorEvent),
    /// An operator logged a line.
    Log {
        node: String,
        #[serde(serialize_with = "serialize_level")]
        level: LogLevel,
        text: String,
    },
    /// A finite source reported how far it is.
    Progress { node: String, done: u64, total: Option<u64> },
    /// A long stage inside a node reported how far it is (`loop closures`, 12 of 45).
    StageProgress { node: String, stage: String, done: u64, total: Option<u64> },
    /// A node has ended; its outputs are closed.
    NodeStopped { node: String, end: NodeEnd },
    /// A stop was requested (signal, caller, or a `stop-graph` error).
    StopRequested { cause: StopCause },
    /// The grace period ran out; these nodes were still running and are being abandoned.
    GracePeriodOver { unfinished: Vec<String> },
}

/// An operator error or panic, with everything needed to find the message that caused it.
#[derive(Clone, Debug, Serialize)]
pub struct NodeErrorEvent {
    pub node: String,
    pub op: String,
    /// The input port the message came in on; `None` for a source's `poll_source` or `on_stop`.
    pub input: Option<String>,
    pub message: Option<MessageSummary>,
    pub error: String,
    pub panicked: bool,
    /// What the node's error policy did about it.
    pub action: ErrorAction,
}

/// What the engine did after an operator error.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ErrorAction {
    /// `continue`: the message was dropped and the node goes on.
    DroppedMessage,
    /// `stop-node`, or any panic: the node ended; downstream sees its outputs close.
    StoppedNode,
    /// `stop-graph`: the node ended and the whole graph is stopping.
    StoppedGraph,
}

/// Why a node ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum NodeEnd {
    /// A source returned `Done`, or every input closed and was drained.
    Finished,
    /// A source stopped because the graph was asked to stop.
    Stopped,
    /// An error or panic ended it under its error policy.
    Failed,
    /// The grace period ran out: remaining queued messages were abandoned.
    Abandoned,
}

/// Why the graph was asked to stop.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(tag = "by", rename_all = "kebab-case")]
pub enum StopCause {
    /// [`super::StopHandle::request_stop`]: Ctrl-C, SIGTERM, or the embedding program.
    Request,
    /// A node with `on_error: stop-graph` failed.
    NodeError { node: String },
}

/// A short description of a message, for error reports: never its payload.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct MessageSummary {
    /// The stable type name; for structured messages, the schema it carries.
    pub type_name: String,
    pub bytes: usize,
    /// `None` when the envelope itself is malformed.
    pub timestamp_ns: Option<u64>,
}

impl MessageSummary {
    pub fn of(message: &MessageBuf) -> MessageSummary {
        let bytes = message.len();
        match message.raw() {
            Ok(raw) => {
                let type_name = match StructuredView::parse(message) {
                    Ok(view) => view.schema.to_string(),
                    Err(_) => raw.kind_name().to_string(),
                };
                MessageSummary { type_name, bytes, timestamp_ns: Some(raw.timestamp_ns()) }
            }
            Err(_) => MessageSummary { type_name: "malformed message".to_string(), bytes, timestamp_ns: None },
        }
    }
}

impl std::fmt::Display for MessageSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}, {} B", self.type_name, self.bytes)?;
        if let Some(t) = self.timestamp_ns {
            write!(f, ", t={:.6} s", t as f64 * 1e-9)?;
        }
        Ok(())
    }
}

impl std::fmt::Display for NodeErrorEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "node `{}` ({})", self.node, self.op)?;
        if let Some(input) = &self.input {
            write!(f, ", input `{input}`")?;
        }
        if let Some(message) = &self.message {
            write!(f, ", message [{message}]")?;
        }
        let what = if self.panicked { "panicked" } else { "failed" };
        let action = match self.action {
            ErrorAction::DroppedMessage => "message dropped, node continues",
            ErrorAction::StoppedNode => "node stopped",
            ErrorAction::StoppedGraph => "graph stopping",
        };
        write!(f, " {what}: {} ({action})", self.error)
    }
}

pub fn level_name(level: LogLevel) -> &'static str {
    match level {
        LogLevel::Debug => "debug",
        LogLevel::Info => "info",
        LogLevel::Warn => "warn",
        LogLevel::Error => "error",
    }
}

fn serialize_level<S: serde::Serializer>(level: &LogLevel, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(level_name(*level))
}
