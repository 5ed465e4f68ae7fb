//! `llm/chat`: each prompt (`cellflow/Text`) goes to an OpenAI-compatible model, with the
//! latest image when the `image` input is wired, and the reply text comes out. With a
//! `response_schema` the reply must be JSON that validates against it (rejected replies are
//! fed back with the reason, at most `max_repairs` times). Live, record or replay, as
//! `mode` says; the API key comes only from the environment variable `api_key_env` names.

use std::collections::VecDeque;

use cellflow_api::schemas::{ImageView, Structured, Text, TextView, type_names};
use cellflow_api::{
    InitContext, Input, LogLevel, MessageBuf, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError,
    ParamSpec, ParamType, Params, PortSpec, PortType,
};
use cellflow_llm_client::node_params::{self, NodeSettings};
use cellflow_llm_client::{ChatClient, ChatMessage, StructuredFormat, image_part};
use serde_json::Value;

use crate::exchange::{LLM_EXCHANGE, LlmExchange};

/// Prompts held while waiting for the first image, at most.
const MAX_PENDING_PROMPTS: usize = 16;

pub struct Chat {
    settings: NodeSettings,
    client: ChatClient,
    system: Option<String>,
    schema: Option<StructuredFormat<Value>>,
    max_repairs: u32,
    image_wired: bool,
    image: Option<MessageBuf>,
    pending: VecDeque<MessageBuf>,
}

fn param_error(name: &str, reason: String) -> OperatorError {
    OperatorError::Param(ParamError::Invalid { name: name.into(), reason })
}

/// A schema name OpenAI accepts (`^[a-zA-Z0-9_-]{1,64}$`) from a file stem.
fn schema_name(path: &std::path::Path) -> String {
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("reply");
    let name: String = stem
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' })
        .take(64)
        .collect();
    if name.is_empty() { "reply".into() } else { name }
}

impl Chat {
    fn answer(&mut self, prompt: &MessageBuf, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let view = TextView::parse(prompt)?;
        let mut user = ChatMessage::user(view.text);
        if let Some(image) = &self.image {
            let image = ImageView::parse(image)?;
            let part = image_part::image_part(
                &image.image,
                self.settings.image_encoding,
                Some(self.settings.image_detail),
                self.settings.max_image_bytes,
            )
            .map_err(|e| OperatorError::BadInput(format!("input `image`: {e}")))?;
            user = ChatMessage::user_with_images(view.text, vec![part]);
        }
        let mut messages = Vec::new();
        let system = match (&self.system, &self.schema) {
            (Some(system), Some(schema)) => Some(format!("{system}\n{}", schema.instruction())),
            (None, Some(schema)) => Some(schema.instruction()),
            (system, None) => system.clone(),
        };
        messages.extend(system.map(ChatMessage::system));
        messages.push(user);
        let request = self.settings.request(messages);

        let (exchange, reply, rejections) = match &self.schema {
            Some(schema) => {
                let done = self
                    .client
                    .complete_structured(request, schema, self.max_repairs, |_| Ok(()))
                    .map_err(OperatorError::other)?;
                let exchange = done.exchanges.last().expect("an accepted reply has its exchange").clone();
                (exchange, done.json.to_string(), done.rejections)
            }
            None => {
                let exchange = self.client.complete(&request).map_err(OperatorError::other)?;
                let text = exchange.text(self.client.endpoint()).map_err(OperatorError::other)?;
                (exchange, text, vec![])
            }
        };
        out.log(
            LogLevel::Info,
            format!(
                "{} B reply ({}, {} failed attempts, {} rejected replies) from {}",
                reply.len(),
                exchange.source.name(),
                exchange.attempts.len(),
                rejections.len(),
                self.settings.describe()
            ),
        );
        let record = LlmExchange::new(&exchange, &self.settings.model, view.text, &reply, rejections);
        out.send("reply", Text::build(&reply, view.timestamp_ns))?;
        out.send("exchange", Structured::encode(LLM_EXCHANGE, &record, view.timestamp_ns)?)?;
        Ok(())
    }
}

impl Operator for Chat {
    fn spec() -> OperatorSpec {
        let mut spec = OperatorSpec::new(
            "llm/chat",
            OperatorKind::Transform,
            "Sends each prompt (with the latest image) to an OpenAI-compatible model or a cassette; emits the reply",
        )
        .input(PortSpec::new("prompt", PortType::Named(type_names::TEXT), "the user prompt"))
        .input(
            PortSpec::new("image", PortType::Named(type_names::IMAGE), "rgb8 or mono8 image sent with each prompt")
                .optional(),
        )
        .output(PortSpec::new(
            "reply",
            PortType::Named(type_names::TEXT),
            "the reply text (JSON with a response_schema)",
        ))
        .output(PortSpec::new(
            "exchange",
            PortType::Named(LLM_EXCHANGE),
            "the exchange for the record: key, source, texts, usage, failed attempts, rejected replies",
        ))
        .param(ParamSpec::with_default("system", ParamType::String, "", "system instruction (empty: none)"))
        .param(ParamSpec::with_default(
            "response_schema",
            ParamType::Path,
            "",
            "JSON schema file the reply must follow (made strict; validated here whatever the server does)",
        ))
        .param(ParamSpec::with_default(
            "max_repairs",
            ParamType::Int { min: Some(0), max: Some(5) },
            2i64,
            "times a reply that fails the schema is sent back with the reason before the prompt is refused",
        ));
        for param in node_params::param_specs() {
            spec = spec.param(param);
        }
        spec
    }

    fn new(params: &Params, ctx: &InitContext) -> Result<Chat, OperatorError> {
        let settings = NodeSettings::from_params(params)?;
        let schema = match params.opt_path("response_schema") {
            Some(path) => {
                let text = std::fs::read_to_string(&path)
                    .map_err(|e| OperatorError::io(format!("response_schema {}", path.display()), e))?;
                let value: Value = serde_json::from_str(&text)
                    .map_err(|e| param_error("response_schema", format!("{} is not JSON: {e}", path.display())))?;
                Some(
                    StructuredFormat::from_schema(&schema_name(&path), value)
                        .map_err(|e| param_error("response_schema", format!("{}: {e}", path.display())))?,
                )
            }
            None => None,
        };
        let client = settings.client().map_err(OperatorError::other)?;
        Ok(Chat {
            client,
            system: params.opt_str("system").map(str::to_string),
            schema,
            max_repairs: params.usize("max_repairs")? as u32,
            image_wired: ctx.input_names.iter().any(|n| n == "image"),
            image: None,
            pending: VecDeque::new(),
            settings,
        })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        match input.port {
            "image" => {
                ImageView::parse(input.message)?;
                self.image = Some(input.message.clone());
                while let Some(prompt) = self.pending.pop_front() {
                    self.answer(&prompt, out)?;
                }
                Ok(())
            }
            _ if self.image_wired && self.image.is_none() => {
                if self.pending.len() >= MAX_PENDING_PROMPTS {
                    return Err(OperatorError::BadInput(format!(
                        "{MAX_PENDING_PROMPTS} prompts are waiting for the first image on `image`; is its producer running?"
                    )));
                }
                TextView::parse(input.message)?;
                self.pending.push_back(input.message.clone());
                Ok(())
            }
            _ => self.answer(input.message, out),
        }
    }

    fn on_stop(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        if !self.pending.is_empty() {
            out.log(LogLevel::Warn, format!("{} prompts never got an image and were not sent", self.pending.len()));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::{Encoding, Image, StructuredView};
    use cellflow_llm_test_server::{Scripted, ScriptedServer};
    use serde_json::json;

    use super::*;

    fn params(server_url: &str) -> Params {
        Chat::spec().default_params().with("endpoint", server_url).with("model", "test-model").with("max_retries", 0i64)
    }

    fn feed(op: &mut Chat, rec: &mut RecordingEmitter, port: &str, message: &MessageBuf) -> Result<(), OperatorError> {
        let spec = Chat::spec();
        op.on_input(Input { port, index: 0, message }, &mut rec.outputs(&spec))
    }

    #[test]
    fn prompt_waits_for_the_image_and_goes_out_with_it() {
        let server = ScriptedServer::start(vec![Scripted::content("two marks")]);
        let ctx = InitContext { node_id: "chat".into(), input_names: vec!["prompt".into(), "image".into()] };
        let mut op = Chat::new(&params(&server.url()).with("system", "Be brief."), &ctx).unwrap();
        let mut rec = RecordingEmitter::default();
        feed(&mut op, &mut rec, "prompt", &Text::build("how many marks?", 5)).unwrap();
        assert!(rec.sent.is_empty() && server.requests().is_empty(), "held until an image arrives");
        let image = Image::new(4, 2, Encoding::Rgb8).build_from(&[90; 24]).unwrap();
        feed(&mut op, &mut rec, "image", &image).unwrap();

        let reply: Vec<_> = rec.sent_on(0).collect();
        assert_eq!(TextView::parse(reply[0]).unwrap().text, "two marks");
        assert_eq!(TextView::parse(reply[0]).unwrap().timestamp_ns, 5);
        let record: LlmExchange =
            StructuredView::parse(rec.sent_on(1).next().unwrap()).unwrap().decode(LLM_EXCHANGE).unwrap();
        assert_eq!((record.source.as_str(), record.prompt.as_str()), ("live", "how many marks?"));
        let body = server.requests()[0].json();
        assert_eq!(body["messages"][0]["content"], "Be brief.");
        assert_eq!(body["messages"][1]["content"][1]["type"], "image_url");
        assert_eq!(body["temperature"], 0.1);
    }

    #[test]
    fn a_response_schema_file_is_enforced_with_repairs() {
        let dir = tempfile::tempdir().unwrap();
        let schema = dir.path().join("count.schema.json");
        std::fs::write(&schema, r#"{"type":"object","properties":{"count":{"type":"integer","minimum":0}}}"#).unwrap();
        let server = ScriptedServer::start(vec![
            Scripted::content("{\"count\": -2}"),
            Scripted::content("sure! {\"count\": 2}"),
        ]);
        let params = params(&server.url()).with("response_schema", schema.to_str().unwrap());
        let mut op = Chat::new(&params, &InitContext::new("chat")).unwrap();
        let mut rec = RecordingEmitter::default();
        feed(&mut op, &mut rec, "prompt", &Text::build("count", 0)).unwrap();
        let reply = TextView::parse(rec.sent_on(0).next().unwrap()).unwrap().text.to_string();
        assert_eq!(serde_json::from_str::<Value>(&reply).unwrap(), json!({"count": 2}));
        let body = server.requests()[0].json();
        assert_eq!(body["response_format"]["json_schema"]["name"], "count_schema");
        assert_eq!(body["response_format"]["json_schema"]["schema"]["required"], json!(["count"]));
        let record: LlmExchange =
            StructuredView::parse(rec.sent_on(1).next().unwrap()).unwrap().decode(LLM_EXCHANGE).unwrap();
        assert_eq!(record.rejections.len(), 1);
        assert!(record.rejections[0].reason.contains("/count"), "{}", record.rejections[0].reason);
    }

    #[test]
    fn replay_runs_with_no_endpoint_and_a_miss_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let cassette = dir.path().join("chat.jsonl");
        let server = ScriptedServer::start(vec![Scripted::content("recorded answer")]);
        let record = params(&server.url()).with("mode", "record").with("cassette", cassette.to_str().unwrap());
        let mut op = Chat::new(&record, &InitContext::new("chat")).unwrap();
        feed(&mut op, &mut RecordingEmitter::default(), "prompt", &Text::build("question", 0)).unwrap();
        drop(server);

        let replay = params("").with("mode", "replay").with("cassette", cassette.to_str().unwrap());
        let mut op = Chat::new(&replay, &InitContext::new("chat")).unwrap();
        let mut rec = RecordingEmitter::default();
        feed(&mut op, &mut rec, "prompt", &Text::build("question", 0)).unwrap();
        assert_eq!(TextView::parse(rec.sent_on(0).next().unwrap()).unwrap().text, "recorded answer");
        assert!(rec.log_lines()[0].contains("replayed"), "{:?}", rec.log_lines());
        let miss = feed(&mut op, &mut rec, "prompt", &Text::build("another question", 0)).unwrap_err();
        assert!(miss.to_string().contains("no recorded exchange"), "{miss}");
        assert!(miss.to_string().contains("another question"), "{miss}");
    }

    #[test]
    fn bad_settings_are_refused_when_the_node_is_built() {
        let no_model = Chat::spec().default_params().with("endpoint", "http://127.0.0.1:9/v1");
        assert!(Chat::new(&no_model, &InitContext::new("chat")).err().expect("refused").to_string().contains("model"));
        let no_url = Chat::spec().default_params().with("model", "m");
        let err = Chat::new(&no_url, &InitContext::new("chat")).err().expect("refused").to_string();
        assert!(err.contains("no model to talk to") && err.contains("endpoint"), "{err}");
        let bad_url = no_url.with("mode", "live").with("endpoint", "ftp://x");
        let err = Chat::new(&bad_url, &InitContext::new("chat")).err().expect("refused").to_string();
        assert!(err.contains("endpoint URL"), "{err}");
        let depth = Image::new(2, 2, Encoding::Depth16).build_from(&[0; 8]).unwrap();
        let server = ScriptedServer::start(vec![]);
        let mut op = Chat::new(
            &params(&server.url()),
            &InitContext { node_id: "chat".into(), input_names: vec!["prompt".into(), "image".into()] },
        )
        .unwrap();
        let mut rec = RecordingEmitter::default();
        feed(&mut op, &mut rec, "image", &depth).unwrap();
        let err = feed(&mut op, &mut rec, "prompt", &Text::build("q", 0)).unwrap_err();
        assert!(err.to_string().contains("depth16"), "{err}");
        assert!(server.requests().is_empty(), "nothing sent for an image that cannot be encoded");
    }
}
