//! Structured replies with a bounded repair loop: the reply text is parsed as JSON (data,
//! never code), validated against the schema, decoded, then checked by the caller (the
//! planner's grounding contract). A rejected reply is sent back with the reason, at most
//! `max_repairs` times; then the request is refused with every reason.

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::{ChatClient, ChatMessage, ChatRequest, Exchange, LlmError, StructuredFormat};

/// The longest piece of a rejected reply kept in a rejection or fed back to the model.
const MAX_ECHO_CHARS: usize = 2000;

/// One reply that was not accepted, and why.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rejection {
    /// The start of the reply text (data: shown, never run).
    pub reply_text: String,
    pub reason: String,
}

/// A reply that passed the schema and the caller's check.
#[derive(Clone, Debug)]
pub struct Validated<T> {
    pub value: T,
    pub json: Value,
    /// Every exchange, the rejected ones first.
    pub exchanges: Vec<Exchange>,
    pub rejections: Vec<Rejection>,
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StructuredError {
    #[error(transparent)]
    Llm(#[from] LlmError),
    /// Every reply was rejected: the last reason first, then how many there were.
    #[error("schema `{format}`: refused after {} replies; last reason: {}", rejections.len(), rejections.last().map(|r| r.reason.as_str()).unwrap_or("none"))]
    Refused { format: String, rejections: Vec<Rejection>, exchanges: Vec<Exchange> },
}

fn truncate(text: &str) -> String {
    let mut short: String = text.chars().take(MAX_ECHO_CHARS).collect();
    if short.len() < text.len() {
        short.push('…');
    }
    short
}

/// The JSON object in a reply text. A server that ignores `response_format` may wrap it in a
/// Markdown fence or a sentence, so a fenced block, then the span from the first `{` to the
/// last `}`, are tried after the whole text.
pub fn extract_json(text: &str) -> Result<Value, String> {
    let trimmed = text.trim();
    let direct = serde_json::from_str::<Value>(trimmed);
    let first_error = match direct {
        Ok(value) => return Ok(value),
        Err(e) => e.to_string(),
    };
    let fenced = trimmed
        .strip_prefix("```json")
        .or_else(|| trimmed.strip_prefix("```"))
        .and_then(|rest| rest.trim_end().strip_suffix("```"));
    let braces = match (trimmed.find('{'), trimmed.rfind('}')) {
        (Some(a), Some(b)) if a < b => Some(&trimmed[a..=b]),
        _ => None,
    };
    for candidate in [fenced, braces].into_iter().flatten() {
        if let Ok(value) = serde_json::from_str::<Value>(candidate.trim()) {
            return Ok(value);
        }
    }
    Err(format!("the reply is not valid JSON ({first_error})"))
}

impl ChatClient {
    /// Sends `request` with `format`'s `response_format`, and accepts the first reply that
    /// parses, validates and passes `check`; a rejected reply goes back to the model with the
    /// reason (as the assistant turn and a user turn), at most `max_repairs` times.
    /// Transport errors end the loop at once (the client already retried them).
    pub fn complete_structured<T, F>(
        &self,
        mut request: ChatRequest,
        format: &StructuredFormat<T>,
        max_repairs: u32,
        mut check: F,
    ) -> Result<Validated<T>, StructuredError>
    where
        T: serde::de::DeserializeOwned,
        F: FnMut(&T) -> Result<(), String>,
    {
        request.response_format = Some(format.response_format());
        let mut exchanges = Vec::new();
        let mut rejections = Vec::new();
        for _ in 0..=max_repairs {
            let exchange = self.complete(&request)?;
            let outcome = exchange.text(self.endpoint()).map_err(|e| (String::new(), e.to_string())).and_then(|text| {
                let cut = exchange.reply.finish_reason() == Some("length");
                let value = extract_json(&text).map_err(|reason| {
                    let reason = if cut { format!("{reason}; the reply was cut at max_tokens") } else { reason };
                    (text.clone(), reason)
                })?;
                let decoded = format.decode(&value).map_err(|reason| (text.clone(), reason))?;
                check(&decoded).map_err(|reason| (text.clone(), reason))?;
                Ok((value, decoded))
            });
            exchanges.push(exchange);
            match outcome {
                Ok((json, value)) => return Ok(Validated { value, json, exchanges, rejections }),
                Err((text, reason)) => {
                    let rejection = Rejection { reply_text: truncate(&text), reason: reason.clone() };
                    request.messages.push(ChatMessage::assistant(rejection.reply_text.clone()));
                    request.messages.push(ChatMessage::user(format!(
                        "That reply was rejected: {reason}. Reply again with one corrected JSON object only."
                    )));
                    rejections.push(rejection);
                }
            }
        }
        Err(StructuredError::Refused { format: format.name().to_string(), rejections, exchanges })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_is_found_in_fences_and_prose_but_never_invented() {
        assert_eq!(extract_json(" {\"a\": 1} ").unwrap()["a"], 1);
        assert_eq!(extract_json("```json\n{\"a\": 2}\n```").unwrap()["a"], 2);
        assert_eq!(extract_json("Here you go: {\"a\": 3}. Done.").unwrap()["a"], 3);
        assert!(extract_json("{\"a\": 1,").unwrap_err().contains("not valid JSON"));
        assert!(extract_json("rm -rf / && echo ok").is_err());
    }
}
