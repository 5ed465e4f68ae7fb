//! The API key reaches the server's `Authorization` header and nowhere else: not the
//! cassette, not an error, not `Debug`, not the exchange. (One test in its own binary, since
//! it sets an environment variable.)

use std::time::Duration;

use cellflow_llm_client::{CassetteMode, ChatClient, ChatMessage, ChatRequest, RetryPolicy};
use cellflow_llm_test_server::{Scripted, ScriptedServer};
use serde_json::json;

const VAR: &str = "CELLFLOW_LLM_CLIENT_SECRET_TEST_KEY";
const KEY: &str = "sk-cellflow-secret-test-4f1c9a7e";

#[test]
fn the_key_is_sent_as_a_bearer_header_and_appears_nowhere_else() {
    // SAFETY: the only test in this binary; no other thread reads the environment yet.
    unsafe { std::env::set_var(VAR, KEY) };
    let dir = tempfile::tempdir().unwrap();
    let cassette = dir.path().join("c.jsonl");
    let server = ScriptedServer::start(vec![
        Scripted::content("fine"),
        // A server that echoes the key in its error, as some do on a bad key.
        Scripted::json(401, json!({"error": {"message": format!("Incorrect API key provided: {KEY}")}})),
        Scripted::json(500, json!({"error": {"message": format!("upstream rejected {KEY}")}})),
    ]);
    let client = ChatClient::builder(server.url())
        .api_key_env(VAR)
        .retry(RetryPolicy { max_retries: 0, ..RetryPolicy::default() })
        .timeout(Duration::from_secs(10))
        .cassette(CassetteMode::Record, Some(cassette.clone()))
        .build()
        .unwrap();
    let request = ChatRequest::new("m", vec![ChatMessage::user("hello")]);
    let exchange = client.complete(&request).unwrap();
    let unauthorised = client.complete(&request).unwrap_err();
    let server_error = client.complete(&request).unwrap_err();

    let received = server.requests();
    assert_eq!(received[0].header("authorization"), Some(format!("Bearer {KEY}").as_str()));

    let mut outputs = vec![
        std::fs::read_to_string(&cassette).unwrap(),
        format!("{client:?}"),
        format!("{exchange:?}"),
        unauthorised.to_string(),
        format!("{unauthorised:?}"),
        server_error.to_string(),
        format!("{server_error:?}"),
        serde_json::to_string(&exchange.attempts).unwrap(),
    ];
    outputs.extend(received.iter().map(|r| String::from_utf8_lossy(&r.body).into_owned()));
    for (i, text) in outputs.iter().enumerate() {
        assert!(!text.contains(KEY), "output {i} leaks the key: {text}");
    }
    assert!(unauthorised.to_string().contains("<redacted>"), "{unauthorised}");
    assert!(format!("{client:?}").contains("ApiKey(<redacted>)"));
}
