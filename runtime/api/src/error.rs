use cellflow_schemas::WireError;

/// A parameter that is missing or does not have the type the operator asked for.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ParamError {
    #[error("parameter `{0}` is required but not set")]
    Missing(String),
    #[error("parameter `{name}` should be {expected}, found {found}")]
    WrongType { name: String, expected: &'static str, found: String },
    #[error("parameter `{name}`: {reason}")]
    Invalid { name: String, reason: String },
}

/// Why a message could not be sent.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EmitError {
    #[error("output `{0}` is not declared by this operator")]
    UnknownOutput(String),
    #[error("the graph is stopping")]
    Stopping,
    /// No buffer could be lent for output `output` (the transport's pool is in use by
    /// consumers, or the message is larger than the edge carries).
    #[error("no {len} B buffer for output `{output}`: {reason}")]
    Loan { output: String, len: usize, reason: String },
    /// An edge that leaves this process could not take the message; every other consumer of
    /// the output got it.
    #[error("edge `{edge}`: {reason}")]
    Edge { edge: String, reason: String },
}

/// What an operator returns when it cannot do its job. The engine adds the node id, the input
/// port and the message to the report; the operator says what went wrong.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OperatorError {
    #[error(transparent)]
    Param(#[from] ParamError),
    #[error("malformed message: {0}")]
    Message(#[from] WireError),
    #[error(transparent)]
    Emit(#[from] EmitError),
    #[error("{context}: {source}")]
    Io { context: String, source: std::io::Error },
    /// Input that is well-formed but not acceptable (e.g. a frame of the wrong size).
    #[error("{0}")]
    BadInput(String),
    #[error(transparent)]
    Other(Box<dyn std::error::Error + Send + Sync>),
}

impl OperatorError {
    pub fn io(context: impl Into<String>, source: std::io::Error) -> OperatorError {
        OperatorError::Io { context: context.into(), source }
    }

    pub fn other(err: impl std::error::Error + Send + Sync + 'static) -> OperatorError {
        OperatorError::Other(Box::new(err))
    }

    /// True when the error only means the graph is shutting down (not a failure to report).
    pub fn is_stopping(&self) -> bool {
        matches!(self, OperatorError::Emit(EmitError::Stopping))
    }
}
