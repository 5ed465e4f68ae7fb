//! The parameters every graph node that talks to a model declares (`endpoint`, `model`,
//! `api_key_env`, `mode`, `cassette`, sampling, limits), and the client built from them, so
//! `llm/chat` and the planners read them the same way. Graph files hold the *name* of the key's
//! environment variable, never the key.

use std::path::PathBuf;
use std::time::Duration;

use cellflow_api::{ParamError, ParamSpec, ParamType, Params};

use crate::{CassetteMode, ChatClient, ChatRequest, ImageDetail, ImageEncoding, LlmError, RetryPolicy};

/// The parameter specs, to append to an operator's spec.
pub fn param_specs() -> Vec<ParamSpec> {
    vec![
        ParamSpec::with_default(
            "endpoint",
            ParamType::String,
            "",
            "base URL of an OpenAI-compatible server (http://127.0.0.1:8000/v1, https://api.openai.com/v1); unused in replay",
        ),
        ParamSpec::with_default(
            "model",
            ParamType::String,
            "",
            "model name sent in each request (part of the cassette key)",
        ),
        ParamSpec::with_default(
            "api_key_env",
            ParamType::String,
            "",
            "name of the environment variable holding the API key (empty: no key); the key itself never goes in a graph",
        ),
        ParamSpec::with_default(
            "mode",
            ParamType::Choice(&["auto", "live", "record", "replay"]),
            "auto",
            "auto: live when `endpoint` is set, else replay when `cassette` is, else no model; live: call the endpoint; record: call it and append each exchange to `cassette`; replay: answer from `cassette`, no network",
        ),
        ParamSpec::with_default("cassette", ParamType::Path, "", "JSONL cassette for record and replay"),
        ParamSpec::with_default(
            "temperature",
            ParamType::Float { min: Some(0.0), max: Some(2.0) },
            0.1,
            "sampling temperature (the thesis uses about 0.1 to stabilise decoding)",
        ),
        ParamSpec::with_default(
            "seed",
            ParamType::Int { min: Some(-1), max: None },
            -1i64,
            "sampling seed sent to the server; -1 sends none",
        ),
        ParamSpec::with_default(
            "max_tokens",
            ParamType::Int { min: Some(1), max: Some(1_000_000) },
            1024i64,
            "most tokens in a reply",
        ),
        ParamSpec::with_default(
            "timeout_s",
            ParamType::Float { min: Some(0.001), max: Some(3600.0) },
            60.0,
            "time limit of one attempt, s",
        ),
        ParamSpec::with_default(
            "max_retries",
            ParamType::Int { min: Some(0), max: Some(10) },
            2i64,
            "retries after a timeout, a dropped connection, HTTP 429 or 5xx",
        ),
        ParamSpec::with_default(
            "max_concurrency",
            ParamType::Int { min: Some(1), max: Some(64) },
            4i64,
            "requests in flight to this endpoint from the whole process, at most",
        ),
        ParamSpec::with_default(
            "max_reply_bytes",
            ParamType::Int { min: Some(1024), max: Some(256 * 1024 * 1024) },
            2i64 * 1024 * 1024,
            "largest reply body read; a larger one is refused",
        ),
        ParamSpec::with_default(
            "image_format",
            ParamType::Choice(&["png", "jpeg"]),
            "png",
            "how images are sent: png (lossless, keeps marks sharp) or jpeg",
        ),
        ParamSpec::with_default(
            "jpeg_quality",
            ParamType::Int { min: Some(1), max: Some(100) },
            90i64,
            "JPEG quality when image_format is jpeg",
        ),
        ParamSpec::with_default(
            "image_detail",
            ParamType::Choice(&["auto", "low", "high"]),
            "auto",
            "OpenAI's image detail level",
        ),
        ParamSpec::with_default(
            "max_image_bytes",
            ParamType::Int { min: Some(1024), max: Some(64 * 1024 * 1024) },
            4i64 * 1024 * 1024,
            "largest encoded image sent; a larger one is an error",
        ),
    ]
}

/// The settings read from those parameters.
#[derive(Clone, Debug)]
pub struct NodeSettings {
    pub endpoint: String,
    pub model: String,
    pub api_key_env: String,
    /// `None`: no model to talk to (mode `auto` with neither an endpoint nor a cassette); a
    /// planner then falls back to its offline planner, `llm/chat` refuses to start.
    pub mode: Option<CassetteMode>,
    pub cassette: Option<PathBuf>,
    pub temperature: f64,
    pub seed: Option<i64>,
    pub max_tokens: u32,
    pub timeout: Duration,
    pub max_retries: u32,
    pub max_concurrency: usize,
    pub max_reply_bytes: u64,
    pub image_encoding: ImageEncoding,
    pub image_detail: ImageDetail,
    pub max_image_bytes: usize,
}

fn invalid(name: &str, reason: impl Into<String>) -> ParamError {
    ParamError::Invalid { name: name.into(), reason: reason.into() }
}

impl NodeSettings {
    pub fn from_params(params: &Params) -> Result<NodeSettings, ParamError> {
        let mode_word = params.str("mode")?;
        let endpoint = params.str("endpoint")?.trim().to_string();
        let cassette = params.opt_path("cassette");
        let mode = match mode_word {
            "auto" if !endpoint.is_empty() => Some(CassetteMode::Live),
            "auto" if cassette.is_some() => Some(CassetteMode::Replay),
            "auto" => None,
            word => Some(
                CassetteMode::parse(word)
                    .ok_or_else(|| invalid("mode", format!("`{word}` is not auto, live, record or replay")))?,
            ),
        };
        let model = params.str("model")?.trim().to_string();
        if mode.is_some() && model.is_empty() {
            return Err(invalid("model", "is empty; name the model (it is sent in every request)"));
        }
        if let Some(mode) = mode.filter(|m| *m != CassetteMode::Live)
            && cassette.is_none()
        {
            return Err(invalid("cassette", format!("mode `{}` needs a cassette file", mode.name())));
        }
        let image_encoding = match params.str("image_format")? {
            "jpeg" => ImageEncoding::Jpeg { quality: params.i64("jpeg_quality")?.clamp(1, 100) as u8 },
            _ => ImageEncoding::Png,
        };
        let detail_word = params.str("image_detail")?;
        let image_detail = ImageDetail::parse(detail_word)
            .ok_or_else(|| invalid("image_detail", format!("`{detail_word}` is not auto, low or high")))?;
        let seed = params.i64("seed")?;
        Ok(NodeSettings {
            endpoint,
            model,
            api_key_env: params.str("api_key_env")?.trim().to_string(),
            mode,
            cassette,
            temperature: params.f64("temperature")?,
            seed: (seed >= 0).then_some(seed),
            max_tokens: u32::try_from(params.i64("max_tokens")?).map_err(|_| invalid("max_tokens", "out of range"))?,
            timeout: Duration::from_secs_f64(params.f64("timeout_s")?),
            max_retries: u32::try_from(params.i64("max_retries")?)
                .map_err(|_| invalid("max_retries", "out of range"))?,
            max_concurrency: params.usize("max_concurrency")?,
            max_reply_bytes: params.i64("max_reply_bytes")?.max(0) as u64,
            image_encoding,
            image_detail,
            max_image_bytes: params.usize("max_image_bytes")?,
        })
    }

    /// The client these settings describe (reads the key in live and record modes).
    pub fn client(&self) -> Result<ChatClient, LlmError> {
        let Some(mode) = self.mode else {
            return Err(LlmError::Config(
                "no model to talk to: set `endpoint` (live) or `cassette` (replay), or choose a mode".into(),
            ));
        };
        ChatClient::builder(self.endpoint.clone())
            .api_key_env(self.api_key_env.clone())
            .timeout(self.timeout)
            .retry(RetryPolicy { max_retries: self.max_retries, ..RetryPolicy::default() })
            .max_concurrency(self.max_concurrency)
            .max_reply_bytes(self.max_reply_bytes)
            .cassette(mode, self.cassette.clone())
            .build()
    }

    /// A request with this node's model and sampling settings.
    pub fn request(&self, messages: Vec<crate::ChatMessage>) -> ChatRequest {
        let mut request = ChatRequest::new(self.model.clone(), messages);
        request.temperature = Some(self.temperature);
        request.seed = self.seed;
        request.max_tokens = Some(self.max_tokens);
        request
    }

    /// What to say in a log line about where replies come from (no key, no query string).
    pub fn describe(&self) -> String {
        match self.mode {
            None => "no model (no endpoint, no cassette)".into(),
            Some(CassetteMode::Replay) => format!(
                "replaying {} (model `{}`)",
                self.cassette.as_deref().map(|p| p.display().to_string()).unwrap_or_default(),
                self.model
            ),
            Some(mode) => {
                format!("{} `{}` at {}", mode.name(), self.model, crate::client::shown_endpoint(&self.endpoint))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::ParamValue;

    use super::*;

    fn defaults() -> Params {
        let mut params = Params::new();
        for spec in param_specs() {
            if let Some(default) = spec.default {
                params.set(spec.name, default);
            }
        }
        params
    }

    #[test]
    fn defaults_read_and_the_mode_rules_hold() {
        let params = defaults().with("model", "m").with("endpoint", "http://127.0.0.1:9/v1");
        let settings = NodeSettings::from_params(&params).unwrap();
        assert_eq!((settings.temperature, settings.seed, settings.mode), (0.1, None, Some(CassetteMode::Live)));
        let request = settings.request(vec![]);
        assert_eq!((request.temperature, request.max_tokens), (Some(0.1), Some(1024)));

        let nothing = NodeSettings::from_params(&defaults()).unwrap();
        assert_eq!(nothing.mode, None, "auto with no endpoint and no cassette: no model");
        assert!(nothing.client().unwrap_err().to_string().contains("no model"));
        let cassette = NodeSettings::from_params(&defaults().with("model", "m").with("cassette", "c.jsonl")).unwrap();
        assert_eq!(cassette.mode, Some(CassetteMode::Replay));
        let endpoint_no_model = defaults().with("endpoint", "http://127.0.0.1:9/v1");
        assert!(NodeSettings::from_params(&endpoint_no_model).unwrap_err().to_string().contains("model"));
        let replay = defaults().with("model", "m").with("mode", "replay");
        assert!(NodeSettings::from_params(&replay).unwrap_err().to_string().contains("cassette"));
        let seeded = defaults().with("model", "m").with("seed", ParamValue::Int(3));
        assert_eq!(NodeSettings::from_params(&seeded).unwrap().seed, Some(3));
    }
}
