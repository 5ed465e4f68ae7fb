//! The language-model client of cellflow: the only crate that speaks HTTP to model servers.
//!
//! It sends OpenAI chat-completions requests ([`ChatRequest`]) to any server that speaks that
//! wire format (OpenAI, vLLM, the llama.cpp server, Ollama's `/v1`), with images as base64
//! data URLs ([`image_part`]), replies constrained by a JSON schema generated from a Rust type
//! ([`StructuredFormat`]), bounded retries, a per-endpoint concurrency limit and cassettes
//! ([`Cassette`]) that record every exchange and replay it without a network.
//!
//! Key design decisions:
//! - **Lenient in, strict out.** Requests follow the OpenAI schema exactly; replies are read
//!   with every field optional ([`ChatReply`]), because servers differ (an empty
//!   `finish_reason`, no `usage`, extra fields, content as parts). Whether a reply is usable is
//!   decided afterwards, by our own schema validation, never by the server's claim to honour
//!   `strict`.
//! - **Model text is data.** A reply is parsed as JSON and validated; nothing in this crate
//!   (or any caller) evaluates or executes it.
//! - **The key never leaves the request header.** [`ApiKey`] is read from the environment
//!   variable a graph names, has no `Display`, prints as `<redacted>` and is scrubbed from
//!   any server text that ends up in an error.

mod cassette;
mod client;
mod concurrency;
mod error;
pub mod image_part;
pub mod node_params;
mod schema_format;
mod secret;
mod structured;
mod wire;

pub use cassette::{Cassette, CassetteEntry, CassetteMode, request_key};
pub use client::{Attempt, ChatClient, ChatClientBuilder, Exchange, ExchangeSource, RetryPolicy};
pub use concurrency::ConcurrencyLimit;
pub use error::LlmError;
pub use image_part::{ImageDetail, ImageEncoding, ImageError};
pub use schema_format::{SchemaError, StructuredFormat, strict_schema, strict_violations};
pub use secret::ApiKey;
pub use structured::{Rejection, StructuredError, Validated, extract_json};
pub use wire::{
    ChatMessage, ChatReply, ChatRequest, ContentPart, ImageUrl, JsonSchemaSpec, MessageContent, ReplyChoice,
    ReplyMessage, ResponseFormat, Role, Usage,
};
