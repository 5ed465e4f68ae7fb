//! The errors of the inference layer: each names the model (its manifest) and, where one is
//! involved, the tensor.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum InferenceError {
    /// No ONNX Runtime library was found; names every place that was looked at.
    #[error(
        "no ONNX Runtime library: {tried}; install it with `.ci/install-inference.sh` (a venv with the pinned \
         onnxruntime wheel) or set ORT_DYLIB_PATH to libonnxruntime.so"
    )]
    LibraryMissing { tried: String },
    /// The library was found but could not be loaded or initialised.
    #[error("ONNX Runtime library {}: {reason}", path.display())]
    LibraryLoad { path: PathBuf, reason: String },
    #[error("model manifest {}: {reason}", path.display())]
    Manifest { path: PathBuf, reason: String },
    /// The model file is missing, unreadable or its hash differs from the manifest's.
    #[error("model `{model}`: {}: {reason}", path.display())]
    ModelFile { model: String, path: PathBuf, reason: String },
    /// ONNX Runtime refused the file, the options or an execution provider.
    #[error("model `{model}`: {reason}")]
    Session { model: String, reason: String },
    /// The graph's declared inputs or outputs differ from the manifest's.
    #[error("model `{model}`: tensor `{tensor}`: the ONNX graph declares {graph}, the manifest {manifest}")]
    GraphMismatch { model: String, tensor: String, graph: String, manifest: String },
    /// An input given at run time does not fit the declaration.
    #[error("model `{model}`: input `{tensor}`: {reason}")]
    BadInput { model: String, tensor: String, reason: String },
    #[error("model `{model}`: output `{tensor}`: {reason}")]
    BadOutput { model: String, tensor: String, reason: String },
    /// NaN or infinite values in an output: counted, never passed on.
    #[error("model `{model}`: output `{tensor}`: {count} of {total} values are not finite (NaN or infinite)")]
    NonFinite { model: String, tensor: String, count: usize, total: usize },
    #[error("text encoder `{model}`: tokenizer {}: {reason}", path.display())]
    Tokenizer { model: String, path: PathBuf, reason: String },
    #[error("text encoder `{model}`: label {label:?}: {reason}")]
    Text { model: String, label: String, reason: String },
}
