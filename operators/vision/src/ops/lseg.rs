//! `vision/lseg`: open-vocabulary semantic segmentation (thesis §4.2.2) on the LSeg contract.
//! Each colour image (an `image` message, or the colour of a `frame`) becomes a `label16`
//! image of class ids (`labels[i]` is id i + 1, 0 = background), a `mono8` confidence (the
//! class's softmax probability × 255) and a `mono8` top-2 margin, stamped with the input's
//! time stamp so `recon/tsdf` pairs them with their frame. The label list is a parameter;
//! synonym rows give a class more words (`[table, desk, workbench]`).

use cellflow_api::schemas::{Encoding, Image, ImageRef, ImageView, RgbdFrameView, type_names};
use cellflow_api::{
    InitContext, Input, ListLen, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError,
    ParamSpec, ParamType, ParamValue, Params, PortSpec, PortType,
};
use cellflow_inference::operator_params::{inference_params, model_path, session_options};

use crate::lseg::{Fit, Segmenter, SegmenterConfig};

pub struct Lseg {
    segmenter: Segmenter,
    node: String,
    frames: u64,
}

impl Operator for Lseg {
    fn spec() -> OperatorSpec {
        let mut spec = OperatorSpec::new(
            "vision/lseg",
            OperatorKind::Transform,
            "Open-vocabulary segmentation (LSeg contract): colour images to label16 class ids, confidence and margin",
        )
        .input(
            PortSpec::new("frame", PortType::Named(type_names::RGBD_FRAME), "RGB-D frames (their colour is used)")
                .optional(),
        )
        .input(PortSpec::new("image", PortType::Named(type_names::IMAGE), "rgb8 images").optional())
        .output(PortSpec::new(
            "labels",
            PortType::Named(type_names::IMAGE),
            "label16: labels[i] is i + 1, 0 = background; the input's time stamp",
        ))
        .output(PortSpec::new(
            "confidence",
            PortType::Named(type_names::IMAGE),
            "mono8: probability of the class x 255",
        ))
        .output(PortSpec::new(
            "margin",
            PortType::Named(type_names::IMAGE),
            "mono8: its lead over the second class x 255",
        ))
        .param(ParamSpec::required(
            "labels",
            ParamType::StringList { len: ListLen { min: 1, max: Some(1000) } },
            "the classes, in id order; each is also a prompt",
        ))
        .param(ParamSpec::with_default(
            "synonyms",
            ParamType::StringRows { rows: ListLen::any(), columns: ListLen { min: 2, max: None } },
            ParamValue::List(vec![]),
            "rows [label, word, word, ...]: more words for a label (`[table, desk, workbench]`)",
        ))
        .param(ParamSpec::with_default(
            "background",
            ParamType::StringList { len: ListLen::any() },
            ParamValue::from(["background"]),
            "prompts whose pixels get id 0 (no class)",
        ))
        .param(ParamSpec::with_default(
            "model",
            ParamType::Path,
            "",
            "image encoder manifest (model.toml with [lseg]); empty = the bundled models/lseg_cell",
        ))
        .param(ParamSpec::with_default(
            "text_model",
            ParamType::Path,
            "",
            "text encoder manifest; empty = the bundled models/minilm (must match the image model's space)",
        ))
        .param(ParamSpec::with_default(
            "prompt",
            ParamType::String,
            "",
            "template a word is put into (`{}` = the word); empty = the image model's own",
        ))
        .param(ParamSpec::with_default(
            "fit",
            ParamType::Choice(Fit::NAMES),
            "pad",
            "how sides become multiples of 32: pad (right and bottom) or resize",
        ));
        for p in inference_params() {
            spec = spec.param(p);
        }
        spec
    }

    fn new(params: &Params, ctx: &InitContext) -> Result<Lseg, OperatorError> {
        let list = |name: &str, default: Vec<String>| match params.str_list(name) {
            Err(ParamError::Missing(_)) => Ok(default),
            other => other,
        };
        let synonyms = match params.str_rows("synonyms") {
            Err(ParamError::Missing(_)) => Vec::new(),
            other => other?,
        };
        let prompt = params.opt_str("prompt").filter(|p| !p.is_empty()).map(str::to_string);
        if let Some(p) = &prompt
            && !p.contains("{}")
        {
            return Err(ParamError::Invalid { name: "prompt".into(), reason: format!("`{p}` has no `{{}}`") }.into());
        }
        let fit = Fit::parse(params.opt_str("fit").unwrap_or("pad"))
            .ok_or_else(|| ParamError::Invalid { name: "fit".into(), reason: "pad or resize".into() })?;
        let config = SegmenterConfig {
            image_model: model_path(params, "model", "lseg_cell")?,
            text_model: model_path(params, "text_model", "minilm")?,
            labels: params.str_list("labels")?,
            synonyms,
            background: list("background", vec!["background".into()])?,
            prompt,
            fit,
            options: session_options(params)?,
        };
        let segmenter =
            Segmenter::new(&config).map_err(|e| OperatorError::BadInput(format!("{}: {e}", ctx.node_id)))?;
        Ok(Lseg { segmenter, node: ctx.node_id.clone(), frames: 0 })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let (colour, timestamp_ns, frame_id): (ImageRef<'_>, u64, String) = if input.port == "frame" {
            let view = RgbdFrameView::parse(input.message)?;
            (view.colour, view.timestamp_ns, view.frame_id.to_string())
        } else {
            let view = ImageView::parse(input.message)?;
            (view.image, view.timestamp_ns, view.frame_id.to_string())
        };
        let rgb = colour.rgb8().map_err(|_| {
            OperatorError::BadInput(format!(
                "{}: {} image on `{}`, vision/lseg takes rgb8",
                self.node,
                colour.encoding().name(),
                input.port
            ))
        })?;
        let (w, h) = (colour.width() as usize, colour.height() as usize);
        let (seg, _stats) =
            self.segmenter.segment(rgb, w, h).map_err(|e| OperatorError::BadInput(format!("{}: {e}", self.node)))?;
        if self.frames == 0 {
            out.log(
                LogLevel::Info,
                format!(
                    "{}: model `{}` with `{}`, {} prompts for {} classes, {w}x{h}",
                    self.node,
                    self.segmenter.model_name(),
                    self.segmenter.text_model,
                    self.segmenter.prompts.len(),
                    self.segmenter.labels.classes.len()
                ),
            );
        }
        self.frames += 1;
        let image =
            |encoding| Image::new(w as u32, h as u32, encoding).frame_id(frame_id.clone()).timestamp_ns(timestamp_ns);
        let labels = image(Encoding::Label16).build_from(&bytemuck_u16(&seg.labels))?;
        out.send("labels", labels)?;
        out.send("confidence", image(Encoding::Mono8).build_from(&seg.confidence)?)?;
        out.send("margin", image(Encoding::Mono8).build_from(&seg.margin)?)?;
        Ok(())
    }
}

/// The bytes of a u16 slice in the wire's little-endian order.
fn bytemuck_u16(values: &[u16]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}
