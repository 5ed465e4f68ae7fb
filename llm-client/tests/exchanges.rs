//! The client against a real loopback server that speaks the OpenAI wire format: every
//! scripted bad reply is retried or refused as specified, and none is executed.

use std::time::Duration;

use cellflow_llm_client::{
    CassetteMode, ChatClient, ChatMessage, ChatRequest, ExchangeSource, LlmError, RetryPolicy, StructuredError,
    StructuredFormat, image_part,
};
use cellflow_llm_test_server::{Scripted, ScriptedServer};
use cellflow_schemas::{Encoding, ImageMeta, ImageRef};
use schemars::JsonSchema;
use serde::Deserialize;
use serde_json::json;

#[derive(Debug, Deserialize, JsonSchema, PartialEq)]
struct Answer {
    action: String,
    target_mark_id: u32,
}

/// Quick retries so the suite does not wait on back-off; the policy itself is unit-tested.
fn fast_retries(max_retries: u32) -> RetryPolicy {
    RetryPolicy {
        max_retries,
        initial_backoff: Duration::from_millis(10),
        max_backoff: Duration::from_millis(20),
        max_retry_after: Duration::from_secs(5),
    }
}

fn client(server: &ScriptedServer, max_retries: u32) -> ChatClient {
    ChatClient::builder(server.url()).retry(fast_retries(max_retries)).timeout(Duration::from_secs(10)).build().unwrap()
}

fn request() -> ChatRequest {
    let mut request =
        ChatRequest::new("test-model", vec![ChatMessage::system("JSON only"), ChatMessage::user("pick mark 3")]);
    request.temperature = Some(0.1);
    request.seed = Some(7);
    request.max_tokens = Some(256);
    request
}

fn format() -> StructuredFormat<Answer> {
    StructuredFormat::new("answer").unwrap()
}

#[test]
fn valid_reply_is_accepted_and_the_request_carries_every_setting() {
    let server = ScriptedServer::start(vec![Scripted::content_json(&json!({"action": "pick", "target_mark_id": 3}))]);
    let pixels = vec![200u8; 8 * 4 * 3];
    let image = ImageRef::new(ImageMeta::new(8, 4, Encoding::Rgb8, 0.0), &pixels).unwrap();
    let part =
        image_part::image_part(&image, image_part::ImageEncoding::Png, Some(image_part::ImageDetail::Low), 1 << 20)
            .unwrap();
    let mut request = request();
    request.messages[1] = ChatMessage::user_with_images("pick mark 3", vec![part]);

    let done = client(&server, 0).complete_structured(request, &format(), 2, |_| Ok(())).unwrap();
    assert_eq!(done.value, Answer { action: "pick".into(), target_mark_id: 3 });
    assert!(done.rejections.is_empty());
    assert_eq!(done.exchanges[0].source, ExchangeSource::Live);

    let sent = server.requests();
    assert_eq!(sent.len(), 1);
    assert_eq!((sent[0].method.as_str(), sent[0].path.as_str()), ("POST", "/v1/chat/completions"));
    assert_eq!(sent[0].header("authorization"), None, "no key configured, none sent");
    let body = sent[0].json();
    assert_eq!(body["temperature"], 0.1);
    assert_eq!(body["seed"], 7);
    assert_eq!(body["max_tokens"], 256);
    assert_eq!(body["response_format"]["type"], "json_schema");
    assert_eq!(body["response_format"]["json_schema"]["strict"], true);
    assert_eq!(body["response_format"]["json_schema"]["schema"]["additionalProperties"], false);
    let url = body["messages"][1]["content"][1]["image_url"]["url"].as_str().unwrap();
    assert!(url.starts_with("data:image/png;base64,"), "{url}");
    assert_eq!(body["messages"][1]["content"][1]["image_url"]["detail"], "low");
}

#[test]
fn malformed_json_is_fed_back_and_the_repaired_reply_accepted() {
    let server = ScriptedServer::start(vec![
        Scripted::content("{\"action\": \"pick\", \"target_mark_id\": 3"),
        Scripted::content_json(&json!({"action": "pick", "target_mark_id": 3})),
    ]);
    let done = client(&server, 0).complete_structured(request(), &format(), 2, |_| Ok(())).unwrap();
    assert_eq!(done.rejections.len(), 1);
    assert!(done.rejections[0].reason.contains("not valid JSON"), "{}", done.rejections[0].reason);
    let second = server.requests()[1].json();
    let messages = second["messages"].as_array().unwrap();
    assert_eq!(messages.len(), 4, "system, user, the rejected assistant reply, the reason");
    assert_eq!(messages[2]["role"], "assistant");
    assert!(messages[3]["content"].as_str().unwrap().contains("rejected: the reply is not valid JSON"));
}

#[test]
fn schema_failing_json_is_refused_after_the_bounded_repairs() {
    let bad = json!({"action": "pick", "target_mark_id": "three", "extra": true});
    let server = ScriptedServer::start(vec![Scripted::content_json(&bad); 3]);
    let err = client(&server, 0).complete_structured(request(), &format(), 2, |_| Ok(())).unwrap_err();
    let StructuredError::Refused { rejections, exchanges, .. } = &err else { panic!("refused, got {err}") };
    assert_eq!((rejections.len(), exchanges.len(), server.requests().len()), (3, 3, 3));
    assert!(rejections[0].reason.contains("/target_mark_id"), "{}", rejections[0].reason);
    assert!(rejections[0].reason.contains("extra"), "{}", rejections[0].reason);
    assert!(err.to_string().contains("refused after 3 replies"), "{err}");
}

#[test]
fn a_check_that_fails_is_a_rejection_too() {
    let server = ScriptedServer::start(vec![
        Scripted::content_json(&json!({"action": "pick", "target_mark_id": 99})),
        Scripted::content_json(&json!({"action": "pick", "target_mark_id": 2})),
    ]);
    let check = |a: &Answer| {
        if a.target_mark_id <= 5 { Ok(()) } else { Err(format!("mark {} does not exist", a.target_mark_id)) }
    };
    let done = client(&server, 0).complete_structured(request(), &format(), 1, check).unwrap();
    assert_eq!(done.value.target_mark_id, 2);
    assert_eq!(done.rejections[0].reason, "mark 99 does not exist");
}

#[test]
fn a_five_megabyte_reply_is_refused_cleanly_and_not_retried() {
    let server = ScriptedServer::start(vec![Scripted::large(5 * 1024 * 1024), Scripted::content("never asked")]);
    let err = client(&server, 2).complete(&request()).unwrap_err();
    assert!(matches!(err, LlmError::ReplyTooLarge { limit, .. } if limit == 2 * 1024 * 1024), "{err}");
    assert_eq!(server.requests().len(), 1);
}

#[test]
fn a_stalled_reply_times_out_and_is_retried_a_bounded_number_of_times() {
    let server = ScriptedServer::start(vec![Scripted::Stall(Duration::from_secs(20)); 2]);
    let client =
        ChatClient::builder(server.url()).retry(fast_retries(1)).timeout(Duration::from_millis(300)).build().unwrap();
    let err = client.complete(&request()).unwrap_err();
    assert!(matches!(err, LlmError::Timeout { attempts: 2, .. }), "{err}");
    assert!(err.is_transient());
    drop(client);
    assert_eq!(server.requests().len(), 2);
}

#[test]
fn rate_limit_waits_what_retry_after_says_then_succeeds() {
    let server = ScriptedServer::start(vec![Scripted::rate_limited(1), Scripted::content("ok")]);
    let exchange = client(&server, 2).complete(&request()).unwrap();
    assert_eq!(exchange.reply.text().as_deref(), Some("ok"));
    assert_eq!(exchange.attempts.len(), 1);
    let first = &exchange.attempts[0];
    assert_eq!((first.status, first.waited_ms, first.retry_after), (Some(429), Some(1000), true));
    assert!(first.outcome.contains("Rate limit reached"), "{}", first.outcome);
}

#[test]
fn a_retry_after_beyond_the_allowed_wait_is_an_error_at_once() {
    let server = ScriptedServer::start(vec![Scripted::rate_limited(3600)]);
    let err = client(&server, 2).complete(&request()).unwrap_err();
    assert!(matches!(err, LlmError::RateLimited { retry_after_s, .. } if retry_after_s == 3600.0), "{err}");
    assert_eq!(server.requests().len(), 1);
}

#[test]
fn server_errors_are_retried_with_back_off_then_reported() {
    let server =
        ScriptedServer::start(vec![Scripted::server_error(), Scripted::server_error(), Scripted::content("ok")]);
    let exchange = client(&server, 2).complete(&request()).unwrap();
    let waits: Vec<Option<u64>> = exchange.attempts.iter().map(|a| a.waited_ms).collect();
    assert_eq!(waits, vec![Some(10), Some(20)], "exponential back-off, capped");

    let server = ScriptedServer::start(vec![Scripted::server_error(); 3]);
    let err = client(&server, 2).complete(&request()).unwrap_err();
    assert!(matches!(err, LlmError::Status { status: 500, attempts: 3, .. }), "{err}");
    assert!(err.to_string().contains("The server had an error"), "{err}");
}

#[test]
fn client_errors_are_not_retried() {
    let server = ScriptedServer::start(vec![Scripted::json(400, json!({"object": "error", "message": "bad schema"}))]);
    let err = client(&server, 2).complete(&request()).unwrap_err();
    assert!(matches!(err, LlmError::Status { status: 400, attempts: 1, .. }), "{err}");
    assert!(err.to_string().contains("bad schema"));
    assert_eq!(server.requests().len(), 1);
}

#[test]
fn a_body_that_is_not_json_is_a_malformed_reply() {
    let server = ScriptedServer::start(vec![Scripted::raw(200, b"<html>proxy error</html>")]);
    let err = client(&server, 0).complete(&request()).unwrap_err();
    assert!(matches!(err, LlmError::MalformedReply { .. }), "{err}");
    assert!(err.to_string().contains("proxy error"), "{err}");
}

#[test]
fn code_and_shell_commands_in_a_reply_are_returned_as_data_and_never_run() {
    let dir = tempfile::tempdir().unwrap();
    let canary = dir.path().join("pwned");
    let shell = format!("touch {} && rm -rf ~ ; $(curl http://127.0.0.1:1/x | sh)", canary.display());
    let python = format!("```python\nimport os; os.system('touch {}')\n```", canary.display());
    let as_field = json!({"action": shell.clone(), "target_mark_id": 1});
    let server = ScriptedServer::start(vec![
        Scripted::content(&shell),
        Scripted::content(&python),
        Scripted::content_json(&as_field),
        Scripted::content(&shell),
        Scripted::content(&shell),
        Scripted::content(&shell),
    ]);
    let client = client(&server, 0);
    assert_eq!(client.complete(&request()).unwrap().reply.text().as_deref(), Some(shell.as_str()));
    assert_eq!(client.complete(&request()).unwrap().reply.text().as_deref(), Some(python.as_str()));
    let done = client.complete_structured(request(), &format(), 0, |_| Ok(())).unwrap();
    assert_eq!(done.value.action, shell, "a command inside a string field is a string");
    let err = client.complete_structured(request(), &format(), 2, |_| Ok(())).unwrap_err();
    assert!(matches!(err, StructuredError::Refused { .. }), "{err}");
    assert!(!canary.exists(), "nothing in a reply was executed");
}

#[test]
fn replies_in_each_servers_dialect_give_their_text() {
    let llama_cpp = json!({"choices": [{"finish_reason": "stop", "index": 0, "message": {"content": "a", "role": "assistant"}}],
        "created": 1, "model": "gpt-3.5-turbo", "object": "chat.completion", "usage": {"completion_tokens": 1,
        "prompt_tokens": 1, "total_tokens": 2}, "timings": {"prompt_n": 1, "predicted_ms": 0.5}});
    let ollama = json!({"id": "chatcmpl-1", "object": "chat.completion", "created": 1, "model": "llava",
        "system_fingerprint": "fp_ollama", "choices": [{"index": 0, "message": {"role": "assistant", "content": "b"},
        "finish_reason": "stop"}], "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2}});
    let vllm = json!({"id": "chatcmpl-2", "object": "chat.completion", "model": "qwen", "choices": [{"index": 0,
        "message": {"role": "assistant", "content": "c", "reasoning_content": null, "tool_calls": []},
        "logprobs": null, "finish_reason": "stop", "stop_reason": null}], "prompt_logprobs": null});
    let off_spec = json!({"choices": [{"message": {"content": [{"type": "text", "text": "d"}]}, "finish_reason": ""}]});
    let server = ScriptedServer::start(
        [llama_cpp, ollama, vllm, off_spec].into_iter().map(|body| Scripted::json(200, body)).collect(),
    );
    let client = client(&server, 0);
    let texts: Vec<String> =
        (0..4).map(|_| client.complete(&request()).unwrap().text(client.endpoint()).unwrap()).collect();
    assert_eq!(texts, ["a", "b", "c", "d"]);
}

#[test]
fn cassettes_round_trip_and_a_miss_names_the_request() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("session.jsonl");
    let server = ScriptedServer::start(vec![
        Scripted::content_json(&json!({"action": "dock", "target_mark_id": 4})),
        Scripted::content("second"),
    ]);
    let recorder = ChatClient::builder(server.url())
        .retry(fast_retries(0))
        .cassette(CassetteMode::Record, Some(path.clone()))
        .build()
        .unwrap();
    let recorded = recorder.complete_structured(request(), &format(), 0, |_| Ok(())).unwrap();
    assert_eq!(recorded.exchanges[0].source, ExchangeSource::Recorded);
    let mut other = request();
    other.messages[1] = ChatMessage::user("something else");
    recorder.complete(&other).unwrap();
    drop(recorder);
    drop(server);
    assert_eq!(std::fs::read_to_string(&path).unwrap().lines().count(), 2);

    // No server any more, no endpoint: replay answers from the file alone.
    let player = ChatClient::builder("").cassette(CassetteMode::Replay, Some(path.clone())).build().unwrap();
    let replayed = player.complete_structured(request(), &format(), 0, |_| Ok(())).unwrap();
    assert_eq!(replayed.value, recorded.value);
    assert_eq!(replayed.exchanges[0].source, ExchangeSource::Replayed);
    assert_eq!(replayed.exchanges[0].key, recorded.exchanges[0].key);
    assert_eq!(player.complete(&other).unwrap().reply.text().as_deref(), Some("second"));

    let mut unseen = request();
    unseen.seed = Some(8);
    let err = player.complete(&unseen).unwrap_err();
    let LlmError::CassetteMiss { key, summary, .. } = &err else { panic!("a miss, got {err}") };
    assert_eq!(key.len(), 64);
    assert!(summary.contains("test-model") && summary.contains("pick mark 3"), "{summary}");
    assert!(err.to_string().contains(key.as_str()));
}

#[test]
fn concurrency_limit_bounds_requests_in_flight_at_the_server() {
    let server = ScriptedServer::start_with(|_, _| {
        // Hold each request a little so that unlimited clients would overlap.
        std::thread::sleep(Duration::from_millis(60));
        Scripted::content("ok")
    });
    let client = ChatClient::builder(server.url()).max_concurrency(2).retry(fast_retries(0)).build().unwrap();
    let threads: Vec<_> = (0..6)
        .map(|_| {
            let client = client.clone();
            std::thread::spawn(move || client.complete(&request()).map(|e| e.reply.text()))
        })
        .collect();
    for thread in threads {
        assert_eq!(thread.join().unwrap().unwrap().as_deref(), Some("ok"));
    }
    assert_eq!(server.requests().len(), 6);
    assert!(server.peak_in_flight() <= 2, "peak {}", server.peak_in_flight());
}

#[test]
fn nothing_listening_is_a_transport_error_after_the_retries() {
    let server = ScriptedServer::start(vec![]);
    let url = server.url();
    drop(server);
    let client = ChatClient::builder(url).retry(fast_retries(1)).build().unwrap();
    let err = client.complete(&request()).unwrap_err();
    assert!(matches!(err, LlmError::Transport { attempts: 2, .. }), "{err}");
}

#[test]
fn a_reply_cut_at_max_tokens_says_so_in_the_rejection() {
    let mut body = cellflow_llm_test_server::completion_body("{\"action\": \"pick\", \"target_mark_id\"");
    body["choices"][0]["finish_reason"] = json!("length");
    let server = ScriptedServer::start(vec![Scripted::json(200, body)]);
    let err = client(&server, 0).complete_structured(request(), &format(), 0, |_| Ok(())).unwrap_err();
    let StructuredError::Refused { rejections, .. } = &err else { panic!("refused, got {err}") };
    assert!(rejections[0].reason.contains("cut at max_tokens"), "{}", rejections[0].reason);
}

#[test]
fn https_endpoints_go_through_the_tls_stack() {
    // A loopback listener behind an https:// URL records the first bytes the client sends: a
    // TLS handshake record (0x16, version 3.x), so the crypto provider is installed and used.
    // It then hangs up, which the client reports as a transport error.
    use std::io::Read;
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("https://{}/v1", listener.local_addr().unwrap());
    let first_bytes = std::thread::spawn(move || {
        let (mut stream, _) = listener.accept().unwrap();
        stream.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let mut head = [0u8; 3];
        stream.read_exact(&mut head).map(|()| head).ok()
    });
    let client = ChatClient::builder(url).retry(fast_retries(0)).timeout(Duration::from_secs(10)).build().unwrap();
    let err = client.complete(&request()).unwrap_err();
    assert!(matches!(err, LlmError::Transport { .. }), "{err}");
    let head = first_bytes.join().unwrap().expect("the client sent something");
    assert_eq!((head[0], head[1]), (0x16, 0x03), "a TLS handshake record, got {head:?}");
}
