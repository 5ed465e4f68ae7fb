//! `llm/chat` with a key from the environment: the server gets it as a bearer header; the
//! node's logs, outputs, errors and cassette never hold it. (Its own binary: it sets a variable.)

use cellflow_api::harness::RecordingEmitter;
use cellflow_api::schemas::Text;
use cellflow_api::{InitContext, Input, Operator};
use cellflow_llm::ops::chat::Chat;
use cellflow_llm_test_server::{Scripted, ScriptedServer};
use serde_json::json;

const VAR: &str = "CELLFLOW_LLM_CHAT_SECRET_TEST_KEY";
const KEY: &str = "sk-cellflow-chat-secret-0b7d22c1";

#[test]
fn the_key_never_appears_in_logs_outputs_errors_or_the_cassette() {
    // SAFETY: the only test in this binary; no other thread reads the environment yet.
    unsafe { std::env::set_var(VAR, KEY) };
    let dir = tempfile::tempdir().unwrap();
    let cassette = dir.path().join("chat.jsonl");
    let server = ScriptedServer::start(vec![
        Scripted::content("fine"),
        Scripted::json(401, json!({"error": {"message": format!("Incorrect API key provided: {KEY}")}})),
    ]);
    let params = Chat::spec()
        .default_params()
        .with("endpoint", server.url().as_str())
        .with("model", "m")
        .with("api_key_env", VAR)
        .with("mode", "record")
        .with("cassette", cassette.to_str().unwrap())
        .with("max_retries", 0i64);
    let mut op = Chat::new(&params, &InitContext::new("planner")).map_err(|e| e.to_string()).unwrap();
    let spec = Chat::spec();
    let mut rec = RecordingEmitter::default();
    let prompt = Text::build("hello", 0);
    op.on_input(Input { port: "prompt", index: 0, message: &prompt }, &mut rec.outputs(&spec)).unwrap();
    let err = op.on_input(Input { port: "prompt", index: 0, message: &prompt }, &mut rec.outputs(&spec)).unwrap_err();

    assert_eq!(server.requests()[0].header("authorization"), Some(format!("Bearer {KEY}").as_str()));
    let mut outputs: Vec<String> = rec.log_lines().iter().map(|l| l.to_string()).collect();
    outputs.extend(rec.sent.iter().map(|(_, m)| String::from_utf8_lossy(m.bytes()).into_owned()));
    outputs.push(std::fs::read_to_string(&cassette).unwrap());
    outputs.push(err.to_string());
    outputs.push(format!("{err:?}"));
    for (i, text) in outputs.iter().enumerate() {
        assert!(!text.contains(KEY), "output {i} leaks the key: {text}");
    }
    assert!(err.to_string().contains("HTTP 401"), "{err}");
}
