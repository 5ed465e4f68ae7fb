//! `cellflow/LlmExchange`: what one `llm/chat` exchange was, for the record (files, status):
//! the request's key, where the reply came from, the texts, usage and the failed attempts.
//! Images are left out (the cassette holds them); the key is never in it.

use cellflow_llm_client::{Attempt, Exchange, Rejection, Usage};
use serde::{Deserialize, Serialize};

/// The schema name of [`LlmExchange`] messages.
pub const LLM_EXCHANGE: &str = "cellflow/LlmExchange";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LlmExchange {
    /// The cassette key of the accepted request.
    pub key: String,
    /// `live`, `recorded` or `replayed`.
    pub source: String,
    pub model: String,
    /// The prompt text (the last user message).
    pub prompt: String,
    /// The accepted reply text.
    pub reply: String,
    pub finish_reason: Option<String>,
    pub usage: Option<Usage>,
    /// Failed HTTP attempts before the answer (status, outcome, wait).
    pub attempts: Vec<Attempt>,
    /// Replies rejected by the schema before the accepted one.
    pub rejections: Vec<Rejection>,
}

impl LlmExchange {
    pub fn new(exchange: &Exchange, model: &str, prompt: &str, reply: &str, rejections: Vec<Rejection>) -> LlmExchange {
        let source = exchange.source.name();
        LlmExchange {
            key: exchange.key.clone(),
            source: source.into(),
            model: model.into(),
            prompt: prompt.into(),
            reply: reply.into(),
            finish_reason: exchange.reply.finish_reason().map(str::to_string),
            usage: exchange.reply.usage.clone(),
            attempts: exchange.attempts.clone(),
            rejections,
        }
    }
}
