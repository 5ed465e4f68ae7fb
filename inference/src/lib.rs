//! The shared inference layer of cellflow (no operators): ONNX Runtime loaded at run time,
//! checked model manifests, borrowed inputs and typed outputs, and the text encoders.
//!
//! - [`runtime`]: locating `libonnxruntime` (a parameter, then `ORT_DYLIB_PATH`, then the
//!   project venv) and the one process-wide ONNX Runtime environment;
//! - [`manifest`]: `models/<name>/model.toml` — file, sha256, declared tensors, conventions;
//! - [`session`]: [`Model`] — a session built with [`SessionOptions`] (threads, execution
//!   providers that fail loudly), checked against its manifest, run on borrowed inputs
//!   ([`Input`]) with typed, finite-checked outputs ([`OutputTensor`]);
//! - [`operator_params`]: the operator parameters that fill [`SessionOptions`];
//! - [`text`]: [`TextEncoder`] — tokenizer + ONNX text model + pooling into L2-normalised
//!   embeddings, for MiniLM-style (mean pooling) and CLIP-style (EOT pooling) contracts, with a
//!   per-label cache.

pub mod manifest;
pub mod operator_params;
pub mod runtime;
pub mod session;
pub mod text;

mod error;

pub use error::InferenceError;
pub use manifest::{DType, ModelManifest, TensorDecl};
pub use runtime::{OrtLibrary, locate_library};
pub use session::{ExecutionProvider, Input, Model, OutputTensor, SessionOptions};
pub use text::{Pooling, TextEncoder, TextEncoderConfig};
