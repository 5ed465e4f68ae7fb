//! `cellflow/Embeddings`: text embeddings of labels or prompts (published by `text/encode`),
//! a JSON payload of `cellflow/Structured`. A label list is a handful of vectors sent once per
//! list, so the payload stays small; pixel-sized arrays do not come this way.
//!
//! Wire invariants, checked by [`EmbeddingsMsg::check`] on encode and on decode:
//! - `dim` ≥ 1 and every vector has `dim` values, one vector per label;
//! - labels are non-empty strings;
//! - every value is finite and every vector has unit L2 norm (within [`UNIT_NORM_TOLERANCE`]):
//!   readers score by dot products and may rely on them being cosines.

use serde::{Deserialize, Serialize};

use crate::{MessageBuf, Structured, StructuredView, WireError, type_names};

/// How far from 1 a vector's norm may be (f32 rounding of 512 terms is far below this).
pub const UNIT_NORM_TOLERANCE: f32 = 1e-3;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmbeddingsMsg {
    /// The text encoder (its manifest name convention, e.g. `all-MiniLM-L6-v2`): embeddings of
    /// different encoders live in different spaces and must not be mixed.
    pub model: String,
    pub dim: usize,
    /// What was embedded, in order (the prompt, after any template).
    pub labels: Vec<String>,
    pub vectors: Vec<Vec<f32>>,
}

impl EmbeddingsMsg {
    /// Checks the wire invariants; the error names the label at fault.
    pub fn check(&self) -> Result<(), WireError> {
        let invalid = |what: String| WireError::Invalid { kind: "embeddings", what };
        if self.model.trim().is_empty() {
            return Err(invalid("model is empty".into()));
        }
        if self.dim == 0 {
            return Err(invalid("dim is 0".into()));
        }
        if self.labels.len() != self.vectors.len() {
            return Err(invalid(format!("{} labels but {} vectors", self.labels.len(), self.vectors.len())));
        }
        for (label, vector) in self.labels.iter().zip(&self.vectors) {
            if label.trim().is_empty() {
                return Err(invalid("an empty label".into()));
            }
            if vector.len() != self.dim {
                return Err(invalid(format!("label {label:?}: {} values, dim is {}", vector.len(), self.dim)));
            }
            if let Some(v) = vector.iter().find(|v| !v.is_finite()) {
                return Err(invalid(format!("label {label:?}: value {v} is not finite")));
            }
            let norm = vector.iter().map(|v| v * v).sum::<f32>().sqrt();
            if (norm - 1.0).abs() > UNIT_NORM_TOLERANCE {
                return Err(invalid(format!("label {label:?}: norm {norm}, not 1")));
            }
        }
        Ok(())
    }

    pub fn encode(&self, timestamp_ns: u64) -> Result<MessageBuf, WireError> {
        self.check()?;
        Structured::encode(type_names::EMBEDDINGS, self, timestamp_ns)
    }

    /// Parses and checks a `cellflow/Embeddings` message.
    pub fn decode(msg: &MessageBuf) -> Result<EmbeddingsMsg, WireError> {
        let value: EmbeddingsMsg = StructuredView::parse(msg)?.decode(type_names::EMBEDDINGS)?;
        value.check()?;
        Ok(value)
    }

    /// The vector of `label`, if present.
    pub fn vector(&self, label: &str) -> Option<&[f32]> {
        self.labels.iter().position(|l| l == label).map(|i| self.vectors[i].as_slice())
    }
}
