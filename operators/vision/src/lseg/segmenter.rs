//! [`Segmenter`]: an LSeg image encoder, a text encoder and a label set together. The label
//! prompts are embedded once when it is built; each frame is then one pass to the planar
//! normalised tensor, one encoder run that reads that tensor in place, and the scoring.

use std::path::PathBuf;

use cellflow_inference::manifest::LsegConvention;
use cellflow_inference::{DType, InferenceError, Input, Model, SessionOptions, TextEncoder};

use super::labels::LabelSet;
use super::preprocess::{Fit, InputGeometry, normalise_into};
use super::scoring::{Segmentation, classify, feature_logits};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LsegError {
    #[error(transparent)]
    Inference(#[from] InferenceError),
    /// The image model's manifest does not describe an LSeg image encoder, or does not fit the
    /// text encoder.
    #[error("model `{model}`: {reason}")]
    Contract { model: String, reason: String },
    #[error("{0}")]
    Labels(String),
    #[error("image {width}x{height}: {reason}")]
    Image { width: usize, height: usize, reason: String },
}

/// What a segmenter is built from.
#[derive(Clone, Debug)]
pub struct SegmenterConfig {
    pub image_model: PathBuf,
    pub text_model: PathBuf,
    pub labels: Vec<String>,
    pub synonyms: Vec<Vec<String>>,
    pub background: Vec<String>,
    /// Overrides the manifest's prompt template when set.
    pub prompt: Option<String>,
    pub fit: Fit,
    pub options: SessionOptions,
}

/// What one frame cost.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameStats {
    /// Passes over the pixels before the encoder: the u8 → normalised planar f32 conversion
    /// (with the pad or resize folded in). ONNX Runtime reads its result in place.
    pub conversions: usize,
    /// Input tensors ONNX Runtime had to copy (0: they are borrowed).
    pub runtime_copies: usize,
}

pub struct Segmenter {
    model: Model,
    convention: LsegConvention,
    mean: [f32; 3],
    std: [f32; 3],
    input: String,
    output: String,
    pub labels: LabelSet,
    /// One unit vector per prompt (`labels.words`).
    pub embeddings: Vec<Vec<f32>>,
    pub prompts: Vec<String>,
    fit: Fit,
    tensor: Vec<f32>,
    pub text_model: String,
}

impl std::fmt::Debug for Segmenter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Segmenter").field("model", &self.model.manifest.name).field("prompts", &self.prompts).finish()
    }
}

impl Segmenter {
    pub fn new(config: &SegmenterConfig) -> Result<Segmenter, LsegError> {
        let model = Model::load(&config.image_model, &config.options)?;
        let name = model.manifest.name.clone();
        let contract = |reason: String| LsegError::Contract { model: name.clone(), reason };
        let convention =
            model.manifest.lseg.clone().ok_or_else(|| contract("the manifest has no [lseg] table".into()))?;
        let norm = model
            .manifest
            .normalisation
            .clone()
            .ok_or_else(|| contract("the manifest has no [normalisation] table (LSeg: mean = std = 0.5)".into()))?;
        let [input] = model.manifest.inputs.as_slice() else {
            return Err(contract("an LSeg image encoder has one input".into()));
        };
        if input.dtype != DType::F32 || input.shape.len() != 4 || input.shape[1] != 3 {
            return Err(contract(format!("input `{}` is {}, not f32 [1, 3, H, W]", input.name, input.describe())));
        }
        let [output] = model.manifest.outputs.as_slice() else {
            return Err(contract("an LSeg image encoder has one output".into()));
        };
        if output.shape.len() != 4 || (output.shape[1] != -1 && output.shape[1] as usize != convention.embedding_dim) {
            return Err(contract(format!(
                "output `{}` is {}, not [1, {}, H/{}, W/{}]",
                output.name,
                output.describe(),
                convention.embedding_dim,
                convention.stride,
                convention.stride
            )));
        }
        if convention.stride == 0 || convention.side_multiple == 0 || convention.side_multiple % convention.stride != 0
        {
            return Err(contract(format!(
                "stride {} and side_multiple {} do not fit",
                convention.stride, convention.side_multiple
            )));
        }
        let mut text = TextEncoder::load(&config.text_model, &config.options)?;
        if text.name() != convention.text_model || text.dim() != convention.embedding_dim {
            return Err(contract(format!(
                "its features live in the space of `{}` ({}-d); the text model {} is `{}` ({}-d)",
                convention.text_model,
                convention.embedding_dim,
                config.text_model.display(),
                text.name(),
                text.dim()
            )));
        }
        let labels = LabelSet::new(&config.labels, &config.synonyms, &config.background).map_err(LsegError::Labels)?;
        let template = config.prompt.clone().unwrap_or_else(|| convention.prompt.clone());
        let prompts = labels.prompts(&template);
        let embeddings = text.embed_all(&prompts)?;
        Ok(Segmenter {
            input: input.name.clone(),
            output: output.name.clone(),
            mean: norm.mean,
            std: norm.std,
            model,
            convention,
            labels,
            embeddings,
            prompts,
            fit: config.fit,
            tensor: Vec::new(),
            text_model: text.name().to_string(),
        })
    }

    pub fn model_name(&self) -> &str {
        &self.model.manifest.name
    }

    /// Segments one packed-RGB image.
    pub fn segment(
        &mut self,
        rgb: &[[u8; 3]],
        width: usize,
        height: usize,
    ) -> Result<(Segmentation, FrameStats), LsegError> {
        if width == 0 || height == 0 || rgb.len() != width * height {
            return Err(LsegError::Image { width, height, reason: format!("{} pixels given", rgb.len()) });
        }
        let c = &self.convention;
        let geometry = InputGeometry::new(width, height, c.side_multiple as usize, self.fit);
        normalise_into(rgb, &geometry, self.mean, self.std, self.fit, &mut self.tensor);
        let shape = vec![1, 3, geometry.input_height, geometry.input_width];
        let (outputs, run) = self.model.run(&[Input::F32 { name: &self.input, shape, data: &self.tensor }])?;
        let features = outputs.into_iter().find(|o| o.name == self.output).expect("the manifest's output is returned");
        let stride = c.stride as usize;
        let expected = [1, c.embedding_dim, geometry.input_height / stride, geometry.input_width / stride];
        if features.shape != expected {
            return Err(LsegError::Contract {
                model: self.model.manifest.name.clone(),
                reason: format!(
                    "output `{}` is {:?} for a {}x{} input; the LSeg contract says {expected:?}",
                    self.output, features.shape, geometry.input_width, geometry.input_height
                ),
            });
        }
        let logits = feature_logits(&features.data, c.embedding_dim, &self.embeddings, c.temperature);
        let segmentation = classify(&logits, expected[3], expected[2], stride, &geometry, &self.labels);
        Ok((segmentation, FrameStats { conversions: 1, runtime_copies: run.copied_inputs }))
    }
}
