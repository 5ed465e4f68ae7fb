//! The chat client: one blocking HTTP exchange per request (ureq), bounded retries with
//! back-off, a per-endpoint concurrency limit, and the cassette in front of it all.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::cassette::{Cassette, CassetteEntry, CassetteMode, request_key};
use crate::wire::error_message;
use crate::{ApiKey, ChatReply, ChatRequest, ConcurrencyLimit, LlmError};

/// How often and how long to retry a request that failed in a way a retry can cure: a
/// timeout, a dropped connection, HTTP 429 or 5xx. Other 4xx are never retried.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RetryPolicy {
    /// Retries after the first attempt (so `max_retries + 1` attempts at most).
    pub max_retries: u32,
    /// The wait after the first failure; doubled after each further one.
    pub initial_backoff: Duration,
    /// The longest back-off between attempts.
    pub max_backoff: Duration,
    /// The longest `Retry-After` honoured; a server that asks for more gets an error at once
    /// rather than a node that hangs.
    pub max_retry_after: Duration,
}

impl Default for RetryPolicy {
    fn default() -> RetryPolicy {
        RetryPolicy {
            max_retries: 2,
            initial_backoff: Duration::from_millis(500),
            max_backoff: Duration::from_secs(8),
            max_retry_after: Duration::from_secs(60),
        }
    }
}

impl RetryPolicy {
    /// Exponential back-off after failed attempt number `attempt` (0-based).
    fn backoff(&self, attempt: u32) -> Duration {
        let factor = 1u32.checked_shl(attempt).unwrap_or(u32::MAX);
        self.initial_backoff.saturating_mul(factor).min(self.max_backoff)
    }
}

/// What happened on one attempt that did not succeed, and how long the client waited after it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Attempt {
    /// The HTTP status, when there was a response.
    pub status: Option<u16>,
    /// `HTTP 429: slow down`, `timeout`, `connection refused`, ... (key scrubbed).
    pub outcome: String,
    /// The wait before the next attempt (`None` when this was the last).
    pub waited_ms: Option<u64>,
    /// Whether the wait was the server's `Retry-After`.
    pub retry_after: bool,
}

/// Where a reply came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ExchangeSource {
    Live,
    Recorded,
    Replayed,
}

impl ExchangeSource {
    pub fn name(self) -> &'static str {
        match self {
            ExchangeSource::Live => "live",
            ExchangeSource::Recorded => "recorded",
            ExchangeSource::Replayed => "replayed",
        }
    }
}

/// One request and its reply.
#[derive(Clone, Debug)]
pub struct Exchange {
    /// [`request_key`] of `request`.
    pub key: String,
    /// The request body as sent (no headers: no key).
    pub request: Value,
    /// The reply body as received.
    pub reply_body: Value,
    pub reply: ChatReply,
    /// The failed attempts before the one that answered.
    pub attempts: Vec<Attempt>,
    pub source: ExchangeSource,
}

impl Exchange {
    /// The reply text, or why there is none (no choices, null content, a refusal).
    pub fn text(&self, endpoint: &str) -> Result<String, LlmError> {
        if let Some(refusal) = self.reply.refusal() {
            return Err(LlmError::EmptyReply {
                endpoint: endpoint.into(),
                reason: format!("the model refused: {refusal}"),
            });
        }
        match self.reply.text() {
            Some(text) => Ok(text),
            None if self.reply.choices.is_empty() => {
                Err(LlmError::EmptyReply { endpoint: endpoint.into(), reason: "no choices".into() })
            }
            None => {
                Err(LlmError::EmptyReply { endpoint: endpoint.into(), reason: "the first choice has no text".into() })
            }
        }
    }
}

/// Builder of a [`ChatClient`]; ends in [`ChatClientBuilder::build`].
#[derive(Clone, Debug)]
pub struct ChatClientBuilder {
    endpoint: String,
    api_key_env: String,
    timeout: Duration,
    retry: RetryPolicy,
    max_concurrency: usize,
    max_reply_bytes: u64,
    mode: CassetteMode,
    cassette: Option<PathBuf>,
}

impl ChatClientBuilder {
    /// The name of the environment variable that holds the key (empty: send no key).
    pub fn api_key_env(mut self, var: impl Into<String>) -> Self {
        self.api_key_env = var.into();
        self
    }
    /// The whole-request time limit of one attempt (connect, send, wait, read).
    pub fn timeout(mut self, timeout: Duration) -> Self {
        self.timeout = timeout;
        self
    }
    pub fn retry(mut self, retry: RetryPolicy) -> Self {
        self.retry = retry;
        self
    }
    /// Requests in flight to this endpoint from the whole process, at most.
    pub fn max_concurrency(mut self, n: usize) -> Self {
        self.max_concurrency = n;
        self
    }
    /// The largest reply body read; a larger one is refused unread.
    pub fn max_reply_bytes(mut self, n: u64) -> Self {
        self.max_reply_bytes = n;
        self
    }
    /// Live (no cassette), record to `path`, or replay from `path`.
    pub fn cassette(mut self, mode: CassetteMode, path: Option<PathBuf>) -> Self {
        self.mode = mode;
        self.cassette = path;
        self
    }

    /// Checks the settings, reads the key (live and record only) and opens the cassette.
    pub fn build(self) -> Result<ChatClient, LlmError> {
        if self.timeout.is_zero() {
            return Err(LlmError::Config("the request timeout must be more than 0 s".into()));
        }
        let network = self.mode != CassetteMode::Replay;
        let endpoint = self.endpoint.trim().trim_end_matches('/').to_string();
        if network && !(endpoint.starts_with("http://") || endpoint.starts_with("https://")) {
            return Err(LlmError::Config(format!(
                "mode `{}` needs an endpoint URL starting with http:// or https:// (e.g. http://127.0.0.1:8000/v1), got {:?}",
                self.mode.name(),
                shown_endpoint(&endpoint)
            )));
        }
        let cassette = match (self.mode, &self.cassette) {
            (CassetteMode::Live, _) => None,
            (mode, None) => return Err(LlmError::Config(format!("mode `{}` needs a cassette file", mode.name()))),
            (CassetteMode::Replay, Some(path)) => Some(Cassette::open(path)?),
            (CassetteMode::Record, Some(path)) => Some(Cassette::record_to(path)?),
        };
        let key = if network { ApiKey::from_env(&self.api_key_env)? } else { None };
        let url = completions_url(&endpoint);
        let agent = network.then(|| {
            // ring, not aws-lc-rs: a pure build with no cmake. rustls 0.23.48 deprecates it for
            // lacking post-quantum key exchange; classic X25519 is what model APIs need today
            // (docs/decisions.md, "The language-model client").
            #[allow(deprecated)]
            let provider = rustls::crypto::ring::default_provider();
            let tls = ureq::tls::TlsConfig::builder()
                .provider(ureq::tls::TlsProvider::Rustls)
                .unversioned_rustls_crypto_provider(Arc::new(provider))
                .build();
            ureq::Agent::config_builder()
                .http_status_as_error(false)
                .timeout_global(Some(self.timeout))
                .tls_config(tls)
                .build()
                .new_agent()
        });
        let limit = ConcurrencyLimit::shared(&url, self.max_concurrency);
        Ok(ChatClient {
            inner: Arc::new(Inner {
                url,
                endpoint: shown_endpoint(&endpoint),
                key,
                agent,
                limit,
                cassette,
                mode: self.mode,
                retry: self.retry,
                timeout: self.timeout,
                max_reply_bytes: self.max_reply_bytes,
            }),
        })
    }
}

struct Inner {
    url: String,
    endpoint: String,
    key: Option<ApiKey>,
    agent: Option<ureq::Agent>,
    limit: ConcurrencyLimit,
    cassette: Option<Cassette>,
    mode: CassetteMode,
    retry: RetryPolicy,
    timeout: Duration,
    max_reply_bytes: u64,
}

/// A client of one OpenAI-compatible endpoint (or one cassette). Cheap to clone; clones share
/// the connection pool, the cassette and the concurrency limit.
#[derive(Clone)]
pub struct ChatClient {
    inner: Arc<Inner>,
}

impl std::fmt::Debug for ChatClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ChatClient")
            .field("url", &self.inner.url)
            .field("mode", &self.inner.mode)
            .field("key", &self.inner.key)
            .field("cassette", &self.inner.cassette.as_ref().map(Cassette::path))
            .field("timeout", &self.inner.timeout)
            .finish()
    }
}

/// What one HTTP attempt gave.
enum Sent {
    Body(Vec<u8>),
    Status { status: u16, retry_after: Option<Duration>, body: Vec<u8> },
    Timeout,
    Transport(String),
    TooLarge,
}

/// The chat-completions URL of a base URL (a query string, such as Azure's `api-version`, stays
/// at the end).
fn completions_url(endpoint: &str) -> String {
    let (base, query) = endpoint.split_once('?').map_or((endpoint, None), |(b, q)| (b, Some(q)));
    let base = base.trim_end_matches('/');
    let path = if base.ends_with("/chat/completions") { base.to_string() } else { format!("{base}/chat/completions") };
    match query {
        Some(query) => format!("{path}?{query}"),
        None => path,
    }
}

/// `endpoint` as it may appear in messages: without user information (`user:secret@`) or a
/// query string (`?key=...`), where a careless URL could carry a credential.
pub(crate) fn shown_endpoint(endpoint: &str) -> String {
    let without_query = endpoint.split(['?', '#']).next().unwrap_or_default();
    match without_query.split_once("://") {
        Some((scheme, rest)) => {
            let (authority, path) = rest.split_once('/').map_or((rest, ""), |(a, p)| (a, p));
            let host = authority.rsplit_once('@').map_or(authority, |(_, host)| host);
            if path.is_empty() { format!("{scheme}://{host}") } else { format!("{scheme}://{host}/{path}") }
        }
        None => without_query.to_string(),
    }
}

/// `Retry-After` in seconds (an HTTP date is not honoured; the back-off applies instead).
fn parse_retry_after(value: &str) -> Option<Duration> {
    let seconds: f64 = value.trim().parse().ok()?;
    (seconds.is_finite() && seconds >= 0.0).then(|| Duration::from_secs_f64(seconds))
}

impl ChatClient {
    /// A builder for `endpoint`: the server's base URL (`http://127.0.0.1:8000/v1`,
    /// `https://api.openai.com/v1`) or its full `/chat/completions` URL. Defaults: no key,
    /// 60 s timeout, [`RetryPolicy::default`], 4 in flight, 2 MiB replies, live.
    pub fn builder(endpoint: impl Into<String>) -> ChatClientBuilder {
        ChatClientBuilder {
            endpoint: endpoint.into(),
            api_key_env: String::new(),
            timeout: Duration::from_secs(60),
            retry: RetryPolicy::default(),
            max_concurrency: 4,
            max_reply_bytes: 2 * 1024 * 1024,
            mode: CassetteMode::Live,
            cassette: None,
        }
    }

    /// The endpoint as configured (for messages).
    pub fn endpoint(&self) -> &str {
        if self.inner.mode == CassetteMode::Replay {
            self.inner.cassette.as_ref().and_then(|c| c.path().to_str()).unwrap_or("cassette")
        } else {
            &self.inner.endpoint
        }
    }

    pub fn mode(&self) -> CassetteMode {
        self.inner.mode
    }

    /// Text from the server with the key scrubbed out.
    fn scrub(&self, text: &str) -> String {
        match &self.inner.key {
            Some(key) => key.scrub(text),
            None => text.to_string(),
        }
    }

    /// Sends `request` (or answers it from the cassette in replay mode) and returns the
    /// exchange. The reply is parsed leniently; whether it holds usable text is
    /// [`Exchange::text`]'s business.
    pub fn complete(&self, request: &ChatRequest) -> Result<Exchange, LlmError> {
        let body = serde_json::to_value(request).expect("a request always serialises");
        let key = request_key(&body);
        if self.inner.mode == CassetteMode::Replay {
            let cassette = self.inner.cassette.as_ref().expect("replay mode has a cassette");
            let entry = cassette.lookup(&key).ok_or_else(|| LlmError::CassetteMiss {
                path: cassette.path().to_path_buf(),
                key: key.clone(),
                summary: request.summary(),
            })?;
            let reply = self.parse_reply(&entry.reply)?;
            return Ok(Exchange {
                key,
                request: body,
                reply_body: entry.reply.clone(),
                reply,
                attempts: vec![],
                source: ExchangeSource::Replayed,
            });
        }

        let text = serde_json::to_string(&body).expect("a Value always serialises");
        let _permit = self.inner.limit.acquire();
        let (reply_body, attempts) = self.send_with_retries(&text)?;
        drop(_permit);
        let reply = self.parse_reply(&reply_body)?;
        let source = match &self.inner.cassette {
            Some(cassette) if self.inner.mode == CassetteMode::Record => {
                cassette.append(&CassetteEntry {
                    key: key.clone(),
                    request: body.clone(),
                    reply: reply_body.clone(),
                    note: Some(format!(
                        "recorded live from model {:?}",
                        reply.model.as_deref().unwrap_or(&request.model)
                    )),
                })?;
                ExchangeSource::Recorded
            }
            _ => ExchangeSource::Live,
        };
        Ok(Exchange { key, request: body, reply_body, reply, attempts, source })
    }

    fn parse_reply(&self, body: &Value) -> Result<ChatReply, LlmError> {
        if !body.is_object() {
            return Err(LlmError::MalformedReply {
                endpoint: self.endpoint().to_string(),
                reason: "the body is JSON but not an object".into(),
            });
        }
        serde_json::from_value(body.clone()).map_err(|e| LlmError::MalformedReply {
            endpoint: self.endpoint().to_string(),
            reason: self.scrub(&e.to_string()),
        })
    }

    fn send_once(&self, body: &str) -> Sent {
        let agent = self.inner.agent.as_ref().expect("network modes have an agent");
        let mut request = agent.post(&self.inner.url).header("Content-Type", "application/json");
        if let Some(key) = &self.inner.key {
            request = request.header("Authorization", key.authorization());
        }
        let mut response = match request.send(body) {
            Ok(response) => response,
            Err(ureq::Error::Timeout(_)) => return Sent::Timeout,
            Err(e) => return Sent::Transport(self.scrub(&e.to_string())),
        };
        let status = response.status().as_u16();
        let retry_after =
            response.headers().get("retry-after").and_then(|v| v.to_str().ok()).and_then(parse_retry_after);
        let read = response.body_mut().with_config().limit(self.inner.max_reply_bytes).read_to_vec();
        match read {
            Ok(bytes) if (200..300).contains(&status) => Sent::Body(bytes),
            Ok(bytes) => Sent::Status { status, retry_after, body: bytes },
            Err(ureq::Error::BodyExceedsLimit(_)) => Sent::TooLarge,
            Err(ureq::Error::Timeout(_)) => Sent::Timeout,
            Err(e) => Sent::Transport(self.scrub(&e.to_string())),
        }
    }

    fn send_with_retries(&self, body: &str) -> Result<(Value, Vec<Attempt>), LlmError> {
        let policy = self.inner.retry;
        let endpoint = self.inner.endpoint.clone();
        let mut attempts: Vec<Attempt> = Vec::new();
        for attempt in 0..=policy.max_retries {
            let last = attempt == policy.max_retries;
            let tries = attempt + 1;
            let (status, outcome, server_wait, failure) = match self.send_once(body) {
                Sent::Body(bytes) => {
                    let value: Value = serde_json::from_slice(&bytes).map_err(|e| LlmError::MalformedReply {
                        endpoint: endpoint.clone(),
                        reason: format!("{e} (the body starts {:?})", self.scrub(&error_message(&bytes))),
                    })?;
                    return Ok((value, attempts));
                }
                Sent::TooLarge => {
                    return Err(LlmError::ReplyTooLarge { endpoint, limit: self.inner.max_reply_bytes });
                }
                Sent::Status { status, retry_after, body } => {
                    let message = self.scrub(&error_message(&body));
                    let error = LlmError::Status {
                        endpoint: endpoint.clone(),
                        status,
                        attempts: tries,
                        message: message.clone(),
                    };
                    if !error.is_transient() {
                        return Err(error);
                    }
                    if let Some(wait) = retry_after.filter(|w| *w > policy.max_retry_after) {
                        return Err(LlmError::RateLimited {
                            endpoint,
                            retry_after_s: wait.as_secs_f64(),
                            max_wait_s: policy.max_retry_after.as_secs_f64(),
                        });
                    }
                    (Some(status), format!("HTTP {status}: {message}"), retry_after, error)
                }
                Sent::Timeout => (
                    None,
                    "timeout".to_string(),
                    None,
                    LlmError::Timeout {
                        endpoint: endpoint.clone(),
                        timeout_s: self.inner.timeout.as_secs_f64(),
                        attempts: tries,
                    },
                ),
                Sent::Transport(reason) => (
                    None,
                    reason.clone(),
                    None,
                    LlmError::Transport { endpoint: endpoint.clone(), attempts: tries, reason },
                ),
            };
            if last {
                attempts.push(Attempt { status, outcome, waited_ms: None, retry_after: false });
                return Err(failure);
            }
            let wait = server_wait.unwrap_or_else(|| policy.backoff(attempt));
            attempts.push(Attempt {
                status,
                outcome,
                waited_ms: Some(wait.as_millis() as u64),
                retry_after: server_wait.is_some(),
            });
            std::thread::sleep(wait);
        }
        unreachable!("the last attempt returns")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_up_to_the_cap() {
        let policy = RetryPolicy {
            initial_backoff: Duration::from_millis(100),
            max_backoff: Duration::from_millis(350),
            ..RetryPolicy::default()
        };
        let waits: Vec<u128> = (0..4).map(|a| policy.backoff(a).as_millis()).collect();
        assert_eq!(waits, vec![100, 200, 350, 350]);
        assert_eq!(policy.backoff(40), Duration::from_millis(350));
    }

    #[test]
    fn completions_urls_keep_the_query_at_the_end() {
        assert_eq!(completions_url("http://h/v1"), "http://h/v1/chat/completions");
        assert_eq!(completions_url("http://h/v1/chat/completions"), "http://h/v1/chat/completions");
        assert_eq!(
            completions_url("https://h/openai/deployments/d?api-version=2024-06-01"),
            "https://h/openai/deployments/d/chat/completions?api-version=2024-06-01"
        );
    }

    #[test]
    fn shown_endpoints_drop_credentials_and_queries() {
        assert_eq!(shown_endpoint("https://user:sk-1@api.example/v1?key=sk-2"), "https://api.example/v1");
        assert_eq!(shown_endpoint("http://127.0.0.1:8000/v1"), "http://127.0.0.1:8000/v1");
        assert_eq!(shown_endpoint("http://host"), "http://host");
    }

    #[test]
    fn retry_after_seconds_parse_and_dates_do_not() {
        assert_eq!(parse_retry_after(" 2 "), Some(Duration::from_secs(2)));
        assert_eq!(parse_retry_after("0.5"), Some(Duration::from_millis(500)));
        assert_eq!(parse_retry_after("Wed, 21 Oct 2015 07:28:00 GMT"), None);
        assert_eq!(parse_retry_after("-1"), None);
    }

    #[test]
    fn settings_are_checked_before_anything_is_sent() {
        let no_url = ChatClient::builder("").build().unwrap_err().to_string();
        assert!(no_url.contains("endpoint URL"), "{no_url}");
        let no_cassette = ChatClient::builder("").cassette(CassetteMode::Replay, None).build().unwrap_err();
        assert!(no_cassette.to_string().contains("needs a cassette"), "{no_cassette}");
        let zero = ChatClient::builder("http://127.0.0.1:1").timeout(Duration::ZERO).build().unwrap_err();
        assert!(matches!(zero, LlmError::Config(_)));
        let missing = ChatClient::builder("http://127.0.0.1:1")
            .api_key_env("CELLFLOW_LLM_CLIENT_TEST_NO_SUCH_VARIABLE")
            .build()
            .unwrap_err();
        assert!(matches!(missing, LlmError::MissingKey { .. }));
    }
}
