//! [`TextEncoder`]: labels or prompts in, L2-normalised embeddings out.
//!
//! The tokenizer is a Hugging Face `tokenizer.json` read with the `tokenizers` crate (no hub
//! download); the model an ONNX graph described by a manifest with a `[text]` table. Two
//! contracts are covered:
//! - **sentence-transformers (MiniLM)**: inputs `input_ids`, `attention_mask`,
//!   `token_type_ids`, output `last_hidden_state` [1, seq, 384], masked mean pooling; prompts
//!   are not padded (the packaged tokenizer pads to 128: that is switched off);
//! - **CLIP text encoder**: 77 tokens padded, `input_ids` (and `attention_mask` when the graph
//!   has it), pooling at the end-of-text token (`eot`: the position of the largest token id,
//!   CLIP's convention) of the per-token output, or `output` when the graph already pools
//!   (`text_embeds` [1, 512]).
//!
//! Embeddings are cached per prompt string: a label list is encoded once per process.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::InferenceError;
use crate::manifest::TextConvention;
use crate::session::{Input, Model, SessionOptions};

/// How per-token states become one vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Pooling {
    /// Mean over the tokens the attention mask keeps.
    Mean,
    /// The state at the end-of-text token (the largest id in the sequence).
    Eot,
    /// The output is already one vector per prompt.
    Output,
}

/// The resolved `[text]` table of a manifest.
#[derive(Clone, Debug)]
pub struct TextEncoderConfig {
    pub convention: TextConvention,
    pub tokenizer_path: PathBuf,
}

/// A loaded text encoder with its cache.
pub struct TextEncoder {
    model: Model,
    tokenizer: tokenizers::Tokenizer,
    config: TextEncoderConfig,
    cache: HashMap<String, Vec<f32>>,
    /// Model runs so far (cache misses).
    pub runs: usize,
}

impl std::fmt::Debug for TextEncoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TextEncoder")
            .field("model", &self.model.manifest.name)
            .field("cached", &self.cache.len())
            .finish()
    }
}

impl TextEncoder {
    /// Loads the text model of `manifest` and its tokenizer.
    pub fn load(manifest: &Path, options: &SessionOptions) -> Result<TextEncoder, InferenceError> {
        let model = Model::load(manifest, options)?;
        let name = model.manifest.name.clone();
        let convention = model.manifest.text.clone().ok_or_else(|| InferenceError::Manifest {
            path: model.manifest.path.clone(),
            reason: "a text encoder needs a [text] table (tokenizer, pooling, max_tokens, dim, output)".into(),
        })?;
        let output = model.manifest.output(&convention.output).ok_or_else(|| InferenceError::Manifest {
            path: model.manifest.path.clone(),
            reason: format!("[text].output `{}` is not one of the declared outputs", convention.output),
        })?;
        if output.shape.last().is_some_and(|&d| d != -1 && d as usize != convention.dim) {
            return Err(InferenceError::Manifest {
                path: model.manifest.path.clone(),
                reason: format!(
                    "[text].dim {} differs from output `{}` {:?}",
                    convention.dim, output.name, output.shape
                ),
            });
        }
        if model.manifest.input("input_ids").is_none() {
            return Err(InferenceError::Manifest {
                path: model.manifest.path.clone(),
                reason: "a text encoder takes `input_ids`".into(),
            });
        }
        let tokenizer_path = model.manifest.resolve(&convention.tokenizer, convention.tokenizer_package.as_deref())?;
        let tokenizer_error =
            |reason: String| InferenceError::Tokenizer { model: name.clone(), path: tokenizer_path.clone(), reason };
        let mut tokenizer =
            tokenizers::Tokenizer::from_file(&tokenizer_path).map_err(|e| tokenizer_error(e.to_string()))?;
        // The packaged MiniLM tokenizer pads and truncates to 128: padding is the model's
        // business here (none for MiniLM, fixed for CLIP), truncation at max_tokens.
        let truncation = tokenizers::TruncationParams { max_length: convention.max_tokens, ..Default::default() };
        tokenizer.with_truncation(Some(truncation)).map_err(|e| tokenizer_error(e.to_string()))?;
        if convention.pad_to_max {
            let pad_token = ["<|endoftext|>", "[PAD]", "<pad>"]
                .into_iter()
                .find(|t| tokenizer.token_to_id(t).is_some())
                .ok_or_else(|| {
                    tokenizer_error("no padding token (<|endoftext|>, [PAD] or <pad>) in the vocabulary".into())
                })?;
            let padding = tokenizers::PaddingParams {
                strategy: tokenizers::PaddingStrategy::Fixed(convention.max_tokens),
                pad_id: tokenizer.token_to_id(pad_token).unwrap_or(0),
                pad_token: pad_token.to_string(),
                ..Default::default()
            };
            tokenizer.with_padding(Some(padding));
        } else {
            tokenizer.with_padding(None);
        }
        let config = TextEncoderConfig { convention, tokenizer_path };
        Ok(TextEncoder { model, tokenizer, config, cache: HashMap::new(), runs: 0 })
    }

    pub fn name(&self) -> &str {
        &self.config.convention.model
    }

    pub fn dim(&self) -> usize {
        self.config.convention.dim
    }

    pub fn manifest(&self) -> &crate::ModelManifest {
        &self.model.manifest
    }

    /// The unit embedding of `prompt` (from the cache after the first time).
    pub fn embed(&mut self, prompt: &str) -> Result<&[f32], InferenceError> {
        if !self.cache.contains_key(prompt) {
            let embedding = self.compute(prompt)?;
            self.cache.insert(prompt.to_string(), embedding);
        }
        Ok(&self.cache[prompt])
    }

    /// Unit embeddings of several prompts, in order.
    pub fn embed_all(&mut self, prompts: &[String]) -> Result<Vec<Vec<f32>>, InferenceError> {
        prompts.iter().map(|p| self.embed(p).map(<[f32]>::to_vec)).collect()
    }

    fn compute(&mut self, prompt: &str) -> Result<Vec<f32>, InferenceError> {
        let model = self.model.manifest.name.clone();
        let text_error =
            |reason: String| InferenceError::Text { model: model.clone(), label: prompt.to_string(), reason };
        if prompt.trim().is_empty() {
            return Err(text_error("an empty label".into()));
        }
        let encoding = self.tokenizer.encode(prompt, true).map_err(|e| text_error(e.to_string()))?;
        let ids: Vec<i64> = encoding.get_ids().iter().map(|&id| id as i64).collect();
        let mask: Vec<i64> = encoding.get_attention_mask().iter().map(|&m| m as i64).collect();
        let types = vec![0i64; ids.len()];
        let shape = vec![1, ids.len()];
        let mut inputs = vec![Input::I64 { name: "input_ids", shape: shape.clone(), data: &ids }];
        if self.model.manifest.input("attention_mask").is_some() {
            inputs.push(Input::I64 { name: "attention_mask", shape: shape.clone(), data: &mask });
        }
        if self.model.manifest.input("token_type_ids").is_some() {
            inputs.push(Input::I64 { name: "token_type_ids", shape, data: &types });
        }
        let (outputs, _) = self.model.run(&inputs)?;
        self.runs += 1;
        let c = &self.config.convention;
        let output = outputs
            .iter()
            .find(|o| o.name == c.output)
            .ok_or_else(|| text_error(format!("no output `{}`", c.output)))?;
        let dim = c.dim;
        if output.shape.last() != Some(&dim) {
            return Err(text_error(format!("output `{}` has shape {:?}, not [.., {dim}]", output.name, output.shape)));
        }
        let mut pooled = vec![0f32; dim];
        match c.pooling {
            Pooling::Output => pooled.copy_from_slice(&output.data[..dim]),
            Pooling::Mean | Pooling::Eot => {
                let tokens = output.data.len() / dim;
                if output.shape.len() != 3 || tokens != ids.len() {
                    return Err(text_error(format!(
                        "{:?} is not one state per token ({} tokens)",
                        output.shape,
                        ids.len()
                    )));
                }
                if c.pooling == Pooling::Mean {
                    let kept = mask.iter().filter(|&&m| m != 0).count().max(1) as f32;
                    for (t, state) in output.data.chunks_exact(dim).enumerate() {
                        if mask[t] != 0 {
                            pooled.iter_mut().zip(state).for_each(|(p, s)| *p += s);
                        }
                    }
                    pooled.iter_mut().for_each(|p| *p /= kept);
                } else {
                    // CLIP: the end-of-text token has the largest id; the first such position.
                    let eot = (0..ids.len()).fold(0, |best, t| if ids[t] > ids[best] { t } else { best });
                    pooled.copy_from_slice(&output.data[eot * dim..(eot + 1) * dim]);
                }
            }
        }
        let norm = pooled.iter().map(|v| v * v).sum::<f32>().sqrt();
        if !(norm.is_finite() && norm > 0.0) {
            return Err(text_error(format!("the pooled embedding has norm {norm}")));
        }
        pooled.iter_mut().for_each(|v| *v /= norm);
        Ok(pooled)
    }
}
