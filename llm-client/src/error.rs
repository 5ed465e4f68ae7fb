use std::path::PathBuf;

/// Why an exchange with a model server (or a cassette) failed. Every message names the
/// endpoint or file involved; none contains the API key (server text is scrubbed of it).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LlmError {
    /// A client setting is unusable (an empty endpoint in live mode, a zero timeout).
    #[error("language-model client: {0}")]
    Config(String),
    /// The graph names an environment variable for the key that is not set.
    #[error("the API key variable `{var}` is not set in the environment (the graph names it in `api_key_env`)")]
    MissingKey { var: String },
    #[error("{endpoint}: no reply within {timeout_s} s after {attempts} attempts")]
    Timeout { endpoint: String, timeout_s: f64, attempts: u32 },
    #[error("{endpoint}: cannot connect or transfer after {attempts} attempts: {reason}")]
    Transport { endpoint: String, attempts: u32, reason: String },
    /// An HTTP error status that is not retried (4xx other than 429), or the last retryable one.
    #[error("{endpoint}: HTTP {status} after {attempts} attempts: {message}")]
    Status { endpoint: String, status: u16, attempts: u32, message: String },
    /// The server asked to wait longer than the client is allowed to.
    #[error(
        "{endpoint}: rate limited, the server asks to wait {retry_after_s} s (more than the allowed {max_wait_s} s)"
    )]
    RateLimited { endpoint: String, retry_after_s: f64, max_wait_s: f64 },
    #[error("{endpoint}: the reply is larger than the {limit} B allowed; refused unread")]
    ReplyTooLarge { endpoint: String, limit: u64 },
    /// The reply body is not a chat-completions JSON object at all.
    #[error("{endpoint}: the reply is not a chat-completions JSON body: {reason}")]
    MalformedReply { endpoint: String, reason: String },
    /// The reply has no text to use (no choices, null content, a refusal).
    #[error("{endpoint}: the reply has no usable text: {reason}")]
    EmptyReply { endpoint: String, reason: String },
    /// Replay mode found no recorded exchange for this request.
    #[error(
        "cassette {path}: no recorded exchange for request {key} ({summary}); record it with mode `record` against a live endpoint"
    )]
    CassetteMiss { path: PathBuf, key: String, summary: String },
    #[error("cassette {path} line {line}: {reason}")]
    CassetteFormat { path: PathBuf, line: usize, reason: String },
    #[error("cassette {path}: {source}")]
    CassetteIo { path: PathBuf, source: std::io::Error },
}

impl LlmError {
    /// Whether this is the kind a retry can cure (a timeout, a dropped connection, a 5xx or 429).
    pub fn is_transient(&self) -> bool {
        match self {
            LlmError::Timeout { .. } | LlmError::Transport { .. } | LlmError::RateLimited { .. } => true,
            LlmError::Status { status, .. } => *status == 429 || *status >= 500,
            _ => false,
        }
    }
}
