//! `text/encode`: each `cellflow/Text` message is a list of labels or prompts, one per line;
//! the operator answers with their L2-normalised embeddings as one `cellflow/Embeddings`
//! message (same time stamp). The encoder is MiniLM by default (the PyPI packages of
//! `models/minilm`), or any text model with a `[text]` manifest (a CLIP text encoder). Each
//! prompt is encoded once per run (the encoder's cache).

use cellflow_api::schemas::{EmbeddingsMsg, TextView, type_names};
use cellflow_api::{
    InitContext, Input, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError, ParamSpec, ParamType,
    Params, PortSpec, PortType,
};
use cellflow_inference::TextEncoder;
use cellflow_inference::operator_params::{inference_params, model_path, session_options};

pub struct Encode {
    encoder: TextEncoder,
    prompt: String,
    node: String,
}

impl Operator for Encode {
    fn spec() -> OperatorSpec {
        let mut spec = OperatorSpec::new(
            "text/encode",
            OperatorKind::Transform,
            "Labels or prompts (one per line) into L2-normalised text embeddings (MiniLM by default, or a CLIP text model)",
        )
        .input(PortSpec::new("text", PortType::Named(type_names::TEXT), "labels or prompts, one per line"))
        .output(PortSpec::new(
            "embeddings",
            PortType::Named(type_names::EMBEDDINGS),
            "one unit vector per line, in order, with the encoder's name",
        ))
        .param(ParamSpec::with_default(
            "model",
            ParamType::Path,
            "",
            "text model manifest (model.toml); empty = the bundled models/minilm",
        ))
        .param(ParamSpec::with_default(
            "prompt",
            ParamType::String,
            "{}",
            "template each label is put into before encoding; `{}` is the label",
        ));
        for p in inference_params() {
            spec = spec.param(p);
        }
        spec
    }

    fn new(params: &Params, ctx: &InitContext) -> Result<Encode, OperatorError> {
        let manifest = model_path(params, "model", "minilm")?;
        let options = session_options(params)?;
        let prompt = params.opt_str("prompt").unwrap_or("{}").to_string();
        if !prompt.contains("{}") {
            return Err(
                ParamError::Invalid { name: "prompt".into(), reason: format!("`{prompt}` has no `{{}}`") }.into()
            );
        }
        let encoder = TextEncoder::load(&manifest, &options).map_err(OperatorError::other)?;
        Ok(Encode { encoder, prompt, node: ctx.node_id.clone() })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let text = TextView::parse(input.message)?;
        let labels: Vec<String> =
            text.text.lines().map(str::trim).filter(|l| !l.is_empty()).map(|l| self.prompt.replace("{}", l)).collect();
        if labels.is_empty() {
            return Err(OperatorError::BadInput(format!("{}: a text message without labels", self.node)));
        }
        let vectors = self.encoder.embed_all(&labels).map_err(OperatorError::other)?;
        let message =
            EmbeddingsMsg { model: self.encoder.name().to_string(), dim: self.encoder.dim(), labels, vectors };
        out.send("embeddings", message.encode(text.timestamp_ns)?)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::Text;

    use super::*;

    #[test]
    fn labels_become_unit_embeddings_in_order() {
        let spec = Encode::spec();
        assert!(spec.source.ends_with("operators/text/src/ops/encode.rs"), "{}", spec.source);
        let params = spec.default_params();
        let mut op = Encode::new(&params, &InitContext::new("encode")).unwrap_or_else(|e| panic!("{e}"));
        let mut rec = RecordingEmitter::default();
        let msg = Text::build("table\n desk \n\ncupboard\n", 42);
        op.on_input(Input { port: "text", index: 0, message: &msg }, &mut rec.outputs(&spec)).unwrap();
        let sent: Vec<_> = rec.sent_on(0).collect();
        assert_eq!(sent.len(), 1);
        let embeddings = EmbeddingsMsg::decode(sent[0]).unwrap();
        assert_eq!(embeddings.labels, vec!["table", "desk", "cupboard"]);
        assert_eq!((embeddings.dim, embeddings.model.as_str()), (384, "all-MiniLM-L6-v2"));
        let dot = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>();
        assert!(dot(&embeddings.vectors[0], &embeddings.vectors[1]) > 0.4, "desk is near table");
        assert_eq!(op.encoder.runs, 3);
        let again = Text::build("desk", 43);
        op.on_input(Input { port: "text", index: 0, message: &again }, &mut rec.outputs(&spec)).unwrap();
        assert_eq!(op.encoder.runs, 3, "the cache answers a label seen before");
        let empty = Text::build("\n \n", 44);
        let err = op.on_input(Input { port: "text", index: 0, message: &empty }, &mut rec.outputs(&spec)).unwrap_err();
        assert!(err.to_string().contains("without labels"), "{err}");
    }

    #[test]
    fn a_bad_model_or_provider_is_an_error_at_start() {
        let spec = Encode::spec();
        let missing = spec.default_params().with("model", "/nonexistent/model.toml");
        let err = Encode::new(&missing, &InitContext::new("encode")).err().expect("no model").to_string();
        assert!(err.contains("/nonexistent/model.toml"), "{err}");
        let gpu = spec.default_params().with("providers", ["cuda"]);
        let err = Encode::new(&gpu, &InitContext::new("encode")).err().expect("no GPU here").to_string();
        assert!(err.contains("CPU fall-back") || err.contains("CUDA"), "{err}");
        let bad = spec.default_params().with("providers", ["gpu"]);
        assert!(Encode::new(&bad, &InitContext::new("encode")).is_err());
    }
}
