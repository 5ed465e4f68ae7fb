//! The OpenAI chat-completions wire format: requests as the specification writes them, replies
//! read leniently.
//!
//! Servers that claim this format differ in the details (checked against their documentation):
//! - OpenAI sends `finish_reason` `stop`/`length`/`content_filter`/`tool_calls`, `usage`, and
//!   `refusal` (null or a string) on the message; newer replies add `service_tier`,
//!   `system_fingerprint` and `annotations`.
//! - vLLM adds `stop_reason`, `prompt_logprobs`, `kv_transfer_params` and may send
//!   `reasoning_content`; it honours `response_format: json_schema`.
//! - The llama.cpp server adds `timings` and `system_fingerprint`, turns a JSON schema into a
//!   grammar and ignores `strict`.
//! - Ollama's `/v1` sends `system_fingerprint: "fp_ollama"`, takes images only as base64 data
//!   URLs, and answers errors as `{"error": {"message": ...}}`.
//! - Proxies and small servers send `finish_reason: ""` or `null`, leave `usage` out, send
//!   `choices[].index` as null, or content as a list of text parts.
//!
//! So every reply field is optional, unknown fields are ignored, null counts as absent and an
//! empty string `finish_reason` as none. What a caller needs (the text) is checked afterwards.

use serde::{Deserialize, Deserializer, Serialize};
use serde_json::Value;

/// Who wrote a message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    System,
    User,
    Assistant,
}

/// An image attached to a message: a `data:` URL (base64), never a remote URL, since Ollama
/// takes no URLs and a cassette must hold everything the model saw.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImageUrl {
    pub url: String,
    /// `low`, `high` or `auto` (OpenAI's detail level; other servers ignore it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detail: Option<crate::ImageDetail>,
}

/// One part of a multi-part message.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ContentPart {
    Text { text: String },
    ImageUrl { image_url: ImageUrl },
}

/// A message's content: a plain string, or parts (text and images).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum MessageContent {
    Text(String),
    Parts(Vec<ContentPart>),
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChatMessage {
    pub role: Role,
    pub content: MessageContent,
}

impl ChatMessage {
    pub fn system(text: impl Into<String>) -> ChatMessage {
        ChatMessage { role: Role::System, content: MessageContent::Text(text.into()) }
    }
    pub fn user(text: impl Into<String>) -> ChatMessage {
        ChatMessage { role: Role::User, content: MessageContent::Text(text.into()) }
    }
    pub fn assistant(text: impl Into<String>) -> ChatMessage {
        ChatMessage { role: Role::Assistant, content: MessageContent::Text(text.into()) }
    }
    /// A user message of text followed by images (already encoded parts).
    pub fn user_with_images(text: impl Into<String>, images: Vec<ContentPart>) -> ChatMessage {
        let mut parts = vec![ContentPart::Text { text: text.into() }];
        parts.extend(images);
        ChatMessage { role: Role::User, content: MessageContent::Parts(parts) }
    }

    /// The text parts joined by newlines (images left out): for summaries and logs.
    pub fn text(&self) -> String {
        match &self.content {
            MessageContent::Text(text) => text.clone(),
            MessageContent::Parts(parts) => parts
                .iter()
                .filter_map(|p| match p {
                    ContentPart::Text { text } => Some(text.as_str()),
                    ContentPart::ImageUrl { .. } => None,
                })
                .collect::<Vec<_>>()
                .join("\n"),
        }
    }
}

/// `response_format.json_schema`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JsonSchemaSpec {
    pub name: String,
    pub strict: bool,
    pub schema: Value,
}

/// `response_format`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ResponseFormat {
    Text,
    JsonObject,
    JsonSchema { json_schema: JsonSchemaSpec },
}

/// A chat-completions request body. `max_tokens` rather than `max_completion_tokens`: vLLM,
/// llama.cpp and Ollama read only the former, and OpenAI still accepts it for chat models.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChatRequest {
    pub model: String,
    pub messages: Vec<ChatMessage>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<i64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_tokens: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub response_format: Option<ResponseFormat>,
}

impl ChatRequest {
    pub fn new(model: impl Into<String>, messages: Vec<ChatMessage>) -> ChatRequest {
        ChatRequest {
            model: model.into(),
            messages,
            temperature: None,
            seed: None,
            max_tokens: None,
            response_format: None,
        }
    }

    /// Model, message count and the start of the last user text: enough to name a request in
    /// an error (a cassette miss) without dumping images.
    pub fn summary(&self) -> String {
        let last_user = self.messages.iter().rev().find(|m| m.role == Role::User).map(ChatMessage::text);
        let mut text: String = last_user.unwrap_or_default().chars().take(80).collect();
        if text.len() >= 80 {
            text.push('…');
        }
        format!("model `{}`, {} messages, last user text {:?}", self.model, self.messages.len(), text)
    }
}

/// Token counts, when the server sends them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Usage {
    #[serde(default)]
    pub prompt_tokens: Option<u64>,
    #[serde(default)]
    pub completion_tokens: Option<u64>,
    #[serde(default)]
    pub total_tokens: Option<u64>,
}

/// The assistant message of one choice.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReplyMessage {
    #[serde(default)]
    pub role: Option<String>,
    /// A string, or a list of parts (`[{"type": "text", "text": ...}]`), or null.
    #[serde(default)]
    pub content: Option<Value>,
    /// OpenAI's refusal text (the model declined).
    #[serde(default)]
    pub refusal: Option<String>,
    /// vLLM / DeepSeek-style reasoning text, kept for the record, never used as the answer.
    #[serde(default)]
    pub reasoning_content: Option<String>,
}

impl ReplyMessage {
    /// The reply text: the string, or the text parts joined; `None` when there is none.
    pub fn text(&self) -> Option<String> {
        match self.content.as_ref()? {
            Value::String(s) => Some(s.clone()),
            Value::Array(parts) => {
                let texts: Vec<&str> = parts
                    .iter()
                    .filter_map(|p| match p {
                        Value::String(s) => Some(s.as_str()),
                        Value::Object(o) => o.get("text").and_then(Value::as_str),
                        _ => None,
                    })
                    .collect();
                (!texts.is_empty()).then(|| texts.join(""))
            }
            _ => None,
        }
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReplyChoice {
    #[serde(default)]
    pub index: Option<u32>,
    #[serde(default)]
    pub message: Option<ReplyMessage>,
    /// `None` when absent, null or empty.
    #[serde(default, deserialize_with = "empty_as_none")]
    pub finish_reason: Option<String>,
}

/// A chat-completions reply, every field optional.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ChatReply {
    #[serde(default)]
    pub id: Option<String>,
    #[serde(default)]
    pub model: Option<String>,
    #[serde(default, deserialize_with = "null_as_empty")]
    pub choices: Vec<ReplyChoice>,
    #[serde(default)]
    pub usage: Option<Usage>,
}

impl ChatReply {
    /// The first choice, if any.
    pub fn first(&self) -> Option<&ReplyChoice> {
        self.choices.iter().min_by_key(|c| c.index.unwrap_or(0))
    }

    /// The first choice's text.
    pub fn text(&self) -> Option<String> {
        self.first()?.message.as_ref()?.text()
    }

    /// The first choice's finish reason (`stop`, `length`, ...), if the server said.
    pub fn finish_reason(&self) -> Option<&str> {
        self.first()?.finish_reason.as_deref()
    }

    /// The first choice's refusal text, if the model declined.
    pub fn refusal(&self) -> Option<&str> {
        self.first()?.message.as_ref()?.refusal.as_deref().filter(|r| !r.is_empty())
    }
}

fn empty_as_none<'de, D: Deserializer<'de>>(d: D) -> Result<Option<String>, D::Error> {
    let value: Option<String> = Option::deserialize(d)?;
    Ok(value.filter(|s| !s.trim().is_empty()))
}

fn null_as_empty<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<ReplyChoice>, D::Error> {
    let value: Option<Vec<ReplyChoice>> = Option::deserialize(d)?;
    Ok(value.unwrap_or_default())
}

/// The message of an error body, whatever shape the server used: OpenAI and Ollama
/// `{"error": {"message": ...}}`, `{"error": "..."}`, vLLM's `{"object": "error", "message": ...}`,
/// FastAPI's `{"detail": ...}`; else the start of the body as text.
pub(crate) fn error_message(body: &[u8]) -> String {
    const MAX: usize = 300;
    let text = match serde_json::from_slice::<Value>(body) {
        Ok(value) => {
            let pick = value
                .get("error")
                .and_then(|e| e.get("message").or(Some(e)))
                .or_else(|| value.get("message"))
                .or_else(|| value.get("detail"));
            match pick {
                Some(Value::String(s)) => s.clone(),
                Some(other) => other.to_string(),
                None => value.to_string(),
            }
        }
        Err(_) => String::from_utf8_lossy(body).into_owned(),
    };
    let mut short: String = text.chars().take(MAX).collect();
    if short.len() < text.len() {
        short.push('…');
    }
    short
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(body: &str) -> ChatReply {
        serde_json::from_str(body).expect("lenient parse")
    }

    #[test]
    fn openai_reply_with_refusal_field_usage_and_extras() {
        let reply = parse(
            r#"{"id":"chatcmpl-1","object":"chat.completion","created":1,"model":"gpt-4o-2024-08-06",
            "choices":[{"index":0,"message":{"role":"assistant","content":"{\"a\":1}","refusal":null,
            "annotations":[]},"logprobs":null,"finish_reason":"stop"}],
            "usage":{"prompt_tokens":10,"completion_tokens":3,"total_tokens":13,
            "prompt_tokens_details":{"cached_tokens":0}},"service_tier":"default","system_fingerprint":"fp_1"}"#,
        );
        assert_eq!(reply.text().as_deref(), Some("{\"a\":1}"));
        assert_eq!(reply.finish_reason(), Some("stop"));
        assert_eq!(reply.usage.as_ref().unwrap().total_tokens, Some(13));
        assert_eq!(reply.refusal(), None);
    }

    #[test]
    fn openai_refusal_is_reported_not_taken_as_text() {
        let reply = parse(
            r#"{"choices":[{"index":0,"message":{"role":"assistant","content":null,
            "refusal":"I can't help with that."},"finish_reason":"stop"}]}"#,
        );
        assert_eq!(reply.text(), None);
        assert_eq!(reply.refusal(), Some("I can't help with that."));
    }

    #[test]
    fn vllm_reply_with_stop_reason_reasoning_and_prompt_logprobs() {
        let reply = parse(
            r#"{"id":"chatcmpl-abc","object":"chat.completion","created":1,"model":"Qwen/Qwen2.5-VL-7B-Instruct",
            "choices":[{"index":0,"message":{"role":"assistant","reasoning_content":"think","content":"ok",
            "tool_calls":[]},"logprobs":null,"finish_reason":"stop","stop_reason":null}],
            "usage":{"prompt_tokens":5,"total_tokens":6,"completion_tokens":1,"prompt_tokens_details":null},
            "prompt_logprobs":null,"kv_transfer_params":null}"#,
        );
        assert_eq!(reply.text().as_deref(), Some("ok"));
        assert_eq!(reply.first().unwrap().message.as_ref().unwrap().reasoning_content.as_deref(), Some("think"));
    }

    #[test]
    fn llama_cpp_reply_with_timings_and_no_id() {
        let reply = parse(
            r#"{"choices":[{"finish_reason":"stop","index":0,"message":{"content":"hi","role":"assistant"}}],
            "created":1,"model":"gpt-3.5-turbo","system_fingerprint":"b4000","object":"chat.completion",
            "usage":{"completion_tokens":1,"prompt_tokens":2,"total_tokens":3},
            "timings":{"prompt_n":2,"prompt_ms":1.5,"predicted_n":1,"predicted_ms":0.4}}"#,
        );
        assert_eq!(reply.id, None);
        assert_eq!(reply.text().as_deref(), Some("hi"));
    }

    #[test]
    fn ollama_v1_reply() {
        let reply = parse(
            r#"{"id":"chatcmpl-123","object":"chat.completion","created":1,"model":"llava:7b",
            "system_fingerprint":"fp_ollama","choices":[{"index":0,"message":{"role":"assistant",
            "content":"a cat"},"finish_reason":"stop"}],"usage":{"prompt_tokens":1,"completion_tokens":2,
            "total_tokens":3}}"#,
        );
        assert_eq!(reply.text().as_deref(), Some("a cat"));
    }

    #[test]
    fn off_spec_reply_empty_finish_reason_no_usage_null_index_content_parts() {
        let reply = parse(
            r#"{"choices":[{"index":null,"finish_reason":"","message":{"content":
            [{"type":"text","text":"{\"x\":"},{"type":"text","text":"2}"}]}}],"extra":{"anything":true}}"#,
        );
        assert_eq!(reply.finish_reason(), None);
        assert_eq!(reply.usage, None);
        assert_eq!(reply.text().as_deref(), Some("{\"x\":2}"));
        assert_eq!(parse(r#"{"choices":null}"#).choices.len(), 0);
        assert_eq!(parse(r#"{}"#).text(), None);
    }

    #[test]
    fn error_bodies_of_each_server_give_their_message() {
        assert_eq!(error_message(br#"{"error":{"message":"Rate limit","type":"requests"}}"#), "Rate limit");
        assert_eq!(error_message(br#"{"error":"model not found"}"#), "model not found");
        assert_eq!(error_message(br#"{"object":"error","message":"bad","type":"BadRequestError","code":400}"#), "bad");
        assert_eq!(error_message(br#"{"detail":"Not Found"}"#), "Not Found");
        assert_eq!(error_message(b"<html>502</html>"), "<html>502</html>");
        assert!(error_message(&vec![b'x'; 5000]).chars().count() <= 301);
    }

    #[test]
    fn request_serialises_as_the_specification_writes_it() {
        let mut request = ChatRequest::new(
            "m",
            vec![
                ChatMessage::system("json only"),
                ChatMessage::user_with_images(
                    "what is this",
                    vec![ContentPart::ImageUrl {
                        image_url: ImageUrl {
                            url: "data:image/png;base64,AA==".into(),
                            detail: Some(crate::ImageDetail::Low),
                        },
                    }],
                ),
            ],
        );
        request.temperature = Some(0.1);
        request.response_format = Some(ResponseFormat::JsonSchema {
            json_schema: JsonSchemaSpec {
                name: "x".into(),
                strict: true,
                schema: serde_json::json!({"type": "object"}),
            },
        });
        let value = serde_json::to_value(&request).unwrap();
        assert_eq!(value["messages"][1]["content"][1]["type"], "image_url");
        assert_eq!(value["messages"][1]["content"][1]["image_url"]["detail"], "low");
        assert_eq!(value["response_format"]["type"], "json_schema");
        assert_eq!(value["response_format"]["json_schema"]["strict"], true);
        assert!(value.get("seed").is_none(), "unset options are left out, not sent as null");
        let back: ChatRequest = serde_json::from_value(value).unwrap();
        assert_eq!(back, request);
    }
}
