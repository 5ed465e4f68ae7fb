//! [`Model`]: an ONNX Runtime session checked against its manifest, run on borrowed inputs.
//!
//! - [`SessionOptions`]: intra-op threads and execution providers. CUDA and TensorRT are
//!   registered with `error_on_failure`, so asking for a GPU where there is none (or where the
//!   library has no such provider, as the CPU wheel) is an error naming the provider, never a
//!   silent fall back to the CPU.
//! - [`Input`]: a tensor borrowed from the caller's memory (a message buffer) through
//!   `TensorRef::from_array_view`: ONNX Runtime reads the pixels where they are.
//!   [`Model::run`] checks that the tensor it hands over points at the caller's bytes
//!   ([`RunStats::borrowed_inputs`]).
//! - [`OutputTensor`]: an output copied out of ONNX Runtime with its shape, after a check that
//!   every value is finite (non-finite values are counted and reported as an error).

use std::path::Path;

use ort::ep;
use ort::session::Session;
use ort::value::{TensorRef, ValueType};

use crate::manifest::{DType, ModelManifest, TensorDecl, sha256_file};
use crate::{InferenceError, runtime};

/// Where a session runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExecutionProvider {
    Cpu,
    Cuda { device: i32 },
    TensorRt { device: i32 },
}

impl ExecutionProvider {
    /// `cpu`, `cuda`, `cuda:1`, `tensorrt`, `tensorrt:0`.
    pub fn parse(text: &str) -> Result<ExecutionProvider, String> {
        let (name, device) = match text.split_once(':') {
            Some((name, device)) => {
                (name, device.parse::<i32>().map_err(|_| format!("`{text}`: device `{device}` is not a number"))?)
            }
            None => (text, 0),
        };
        match name {
            "cpu" => Ok(ExecutionProvider::Cpu),
            "cuda" => Ok(ExecutionProvider::Cuda { device }),
            "tensorrt" => Ok(ExecutionProvider::TensorRt { device }),
            other => Err(format!("`{other}` is not an execution provider (cpu, cuda[:N], tensorrt[:N])")),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            ExecutionProvider::Cpu => "CPUExecutionProvider",
            ExecutionProvider::Cuda { .. } => "CUDAExecutionProvider",
            ExecutionProvider::TensorRt { .. } => "TensorrtExecutionProvider",
        }
    }
}

/// How a session is built.
#[derive(Clone, Debug, PartialEq)]
pub struct SessionOptions {
    /// Intra-op threads (ONNX Runtime's own pool); 0 = ONNX Runtime's default.
    pub threads: usize,
    /// Tried in order; each must register or the session is not built. Empty = CPU.
    pub providers: Vec<ExecutionProvider>,
    /// An explicit `libonnxruntime` path (see [`runtime::locate_library`]).
    pub library: Option<std::path::PathBuf>,
}

impl Default for SessionOptions {
    fn default() -> SessionOptions {
        SessionOptions { threads: 1, providers: vec![ExecutionProvider::Cpu], library: None }
    }
}

/// A borrowed input tensor.
pub enum Input<'a> {
    F32 { name: &'a str, shape: Vec<usize>, data: &'a [f32] },
    U8 { name: &'a str, shape: Vec<usize>, data: &'a [u8] },
    I64 { name: &'a str, shape: Vec<usize>, data: &'a [i64] },
}

impl Input<'_> {
    fn name(&self) -> &str {
        match self {
            Input::F32 { name, .. } | Input::U8 { name, .. } | Input::I64 { name, .. } => name,
        }
    }
    fn shape(&self) -> &[usize] {
        match self {
            Input::F32 { shape, .. } | Input::U8 { shape, .. } | Input::I64 { shape, .. } => shape,
        }
    }
    fn dtype(&self) -> DType {
        match self {
            Input::F32 { .. } => DType::F32,
            Input::U8 { .. } => DType::U8,
            Input::I64 { .. } => DType::I64,
        }
    }
    fn len(&self) -> usize {
        match self {
            Input::F32 { data, .. } => data.len(),
            Input::U8 { data, .. } => data.len(),
            Input::I64 { data, .. } => data.len(),
        }
    }
    fn address(&self) -> usize {
        match self {
            Input::F32 { data, .. } => data.as_ptr() as usize,
            Input::U8 { data, .. } => data.as_ptr() as usize,
            Input::I64 { data, .. } => data.as_ptr() as usize,
        }
    }
}

/// A finite f32 output with its shape.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputTensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl OutputTensor {
    /// The value at a multi-index (row-major).
    pub fn at(&self, index: &[usize]) -> f32 {
        let mut flat = 0;
        for (i, d) in index.iter().zip(&self.shape) {
            flat = flat * d + i;
        }
        self.data[flat]
    }
}

/// What one run did with its inputs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunStats {
    /// Inputs whose tensor ONNX Runtime read at the caller's address (no copy).
    pub borrowed_inputs: usize,
    /// Inputs ONNX Runtime got a copy of (0 with [`Input`], which always borrows).
    pub copied_inputs: usize,
}

/// A loaded, checked model.
pub struct Model {
    pub manifest: ModelManifest,
    session: Session,
    provider: ExecutionProvider,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model").field("name", &self.manifest.name).field("provider", &self.provider).finish()
    }
}

impl Model {
    /// Loads the manifest at `manifest` (a `model.toml` or its folder), checks the file's
    /// sha256, builds the session and checks the graph's inputs and outputs against the
    /// manifest.
    pub fn load(manifest: &Path, options: &SessionOptions) -> Result<Model, InferenceError> {
        let manifest = ModelManifest::load(manifest)?;
        let file = manifest.model_file()?;
        let model = manifest.name.clone();
        let file_error =
            |reason: String| InferenceError::ModelFile { model: model.clone(), path: file.clone(), reason };
        let digest = sha256_file(&file).map_err(|e| file_error(e.to_string()))?;
        if digest != manifest.sha256.to_ascii_lowercase() {
            return Err(file_error(format!(
                "sha256 {digest} differs from the manifest's {} (a different or damaged file)",
                manifest.sha256
            )));
        }
        let library = runtime::load(options.library.as_deref())?;
        let session_error = |reason: String| InferenceError::Session { model: model.clone(), reason };
        let mut builder = Session::builder(&library.environment).map_err(|e| session_error(e.to_string()))?;
        if options.threads > 0 {
            builder = builder.with_intra_threads(options.threads).map_err(|e| session_error(e.to_string()))?;
        }
        let mut dispatch = Vec::new();
        let mut provider = ExecutionProvider::Cpu;
        for p in &options.providers {
            match *p {
                ExecutionProvider::Cpu => dispatch.push(ep::CPU::default().build().error_on_failure()),
                ExecutionProvider::Cuda { device } => {
                    dispatch.push(ep::CUDA::default().with_device_id(device).build().error_on_failure())
                }
                ExecutionProvider::TensorRt { device } => {
                    dispatch.push(ep::TensorRT::default().with_device_id(device).build().error_on_failure())
                }
            }
            if provider == ExecutionProvider::Cpu {
                provider = *p;
            }
        }
        if !dispatch.is_empty() {
            builder = builder.with_execution_providers(dispatch).map_err(|e| {
                session_error(format!(
                    "execution provider {:?} could not be registered (no silent CPU fall-back): {e}",
                    options.providers
                ))
            })?;
        }
        let session = builder.commit_from_file(&file).map_err(|e| file_error(format!("ONNX Runtime: {e}")))?;
        let loaded = Model { manifest, session, provider };
        loaded.check_graph()?;
        Ok(loaded)
    }

    /// The provider the session asked for first.
    pub fn provider(&self) -> ExecutionProvider {
        self.provider
    }

    fn check_graph(&self) -> Result<(), InferenceError> {
        let graph_inputs: Vec<(String, ValueType)> =
            self.session.inputs().iter().map(|o| (o.name().to_string(), o.dtype().clone())).collect();
        let graph_outputs: Vec<(String, ValueType)> =
            self.session.outputs().iter().map(|o| (o.name().to_string(), o.dtype().clone())).collect();
        for (declared, graph, kind) in
            [(&self.manifest.inputs, &graph_inputs, "input"), (&self.manifest.outputs, &graph_outputs, "output")]
        {
            for (name, _) in graph {
                if !declared.iter().any(|d| &d.name == name) {
                    return Err(self.mismatch(name, format!("an {kind} the manifest does not list"), "nothing".into()));
                }
            }
            for decl in declared {
                let Some((_, ty)) = graph.iter().find(|(n, _)| n == &decl.name) else {
                    let names: Vec<&str> = graph.iter().map(|(n, _)| n.as_str()).collect();
                    return Err(self.mismatch(
                        &decl.name,
                        format!("no {kind} of that name ({kind}s: {})", names.join(", ")),
                        decl.describe(),
                    ));
                };
                let ValueType::Tensor { ty, shape, .. } = ty else {
                    return Err(self.mismatch(&decl.name, format!("a non-tensor {ty:?}"), decl.describe()));
                };
                let dims: Vec<i64> = shape.iter().copied().collect();
                let dtype = DType::of(*ty);
                let dims_agree = dims.len() == decl.shape.len()
                    && dims.iter().zip(&decl.shape).all(|(g, m)| g == m || (*g == -1 && *m == -1));
                if dtype != Some(decl.dtype) || !dims_agree {
                    let graph_text =
                        format!("{} {dims:?}", dtype.map_or_else(|| format!("{ty:?}"), |d| d.name().to_string()));
                    return Err(self.mismatch(&decl.name, graph_text, decl.describe()));
                }
            }
        }
        Ok(())
    }

    fn mismatch(&self, tensor: &str, graph: String, manifest: String) -> InferenceError {
        InferenceError::GraphMismatch { model: self.manifest.name.clone(), tensor: tensor.to_string(), graph, manifest }
    }

    fn bad_input(&self, tensor: &str, reason: String) -> InferenceError {
        InferenceError::BadInput { model: self.manifest.name.clone(), tensor: tensor.to_string(), reason }
    }

    /// Checks an input against its declaration: dtype, rank, fixed dimensions, data length.
    fn check_input(&self, input: &Input<'_>) -> Result<&TensorDecl, InferenceError> {
        let name = input.name();
        let decl = self.manifest.input(name).ok_or_else(|| {
            let names: Vec<&str> = self.manifest.inputs.iter().map(|t| t.name.as_str()).collect();
            self.bad_input(name, format!("the model has no such input ({})", names.join(", ")))
        })?;
        if decl.dtype != input.dtype() {
            return Err(
                self.bad_input(name, format!("{} given, the model takes {}", input.dtype().name(), decl.dtype.name()))
            );
        }
        let shape = input.shape();
        let fits =
            shape.len() == decl.shape.len() && shape.iter().zip(&decl.shape).all(|(s, d)| *d == -1 || *s as i64 == *d);
        if !fits || shape.contains(&0) {
            return Err(self.bad_input(name, format!("shape {shape:?} does not fit {:?}", decl.shape)));
        }
        let elements: usize = shape.iter().product();
        if elements != input.len() {
            return Err(self.bad_input(name, format!("shape {shape:?} needs {elements} values, {} given", input.len())));
        }
        Ok(decl)
    }

    /// Runs the model on borrowed inputs and returns the f32 outputs named in the manifest,
    /// each checked for non-finite values.
    pub fn run(&mut self, inputs: &[Input<'_>]) -> Result<(Vec<OutputTensor>, RunStats), InferenceError> {
        for decl in &self.manifest.inputs {
            if !inputs.iter().any(|i| i.name() == decl.name) {
                return Err(self.bad_input(&decl.name, "not given".into()));
            }
        }
        let mut values = Vec::with_capacity(inputs.len());
        let mut stats = RunStats::default();
        for input in inputs {
            self.check_input(input)?;
            let ort_error = |e: ort::Error| self.bad_input(input.name(), e.to_string());
            // The address ONNX Runtime will read from: the caller's bytes when borrowed.
            let (value, address): (ort::session::SessionInputValue<'_>, usize) = match input {
                Input::F32 { shape, data, .. } => {
                    let t = TensorRef::from_array_view((shape.clone(), *data)).map_err(ort_error)?;
                    let a = t.data_ptr() as usize;
                    (t.into(), a)
                }
                Input::U8 { shape, data, .. } => {
                    let t = TensorRef::from_array_view((shape.clone(), *data)).map_err(ort_error)?;
                    let a = t.data_ptr() as usize;
                    (t.into(), a)
                }
                Input::I64 { shape, data, .. } => {
                    let t = TensorRef::from_array_view((shape.clone(), *data)).map_err(ort_error)?;
                    let a = t.data_ptr() as usize;
                    (t.into(), a)
                }
            };
            if address == input.address() {
                stats.borrowed_inputs += 1;
            } else {
                stats.copied_inputs += 1;
            }
            values.push((std::borrow::Cow::Owned(input.name().to_string()), value));
        }
        let model = self.manifest.name.clone();
        let output_decls = self.manifest.outputs.clone();
        let outputs = self
            .session
            .run(values)
            .map_err(|e| InferenceError::Session { model: model.clone(), reason: format!("run: {e}") })?;
        let mut result = Vec::with_capacity(output_decls.len());
        for decl in &output_decls {
            let bad =
                |reason: String| InferenceError::BadOutput { model: model.clone(), tensor: decl.name.clone(), reason };
            let value = outputs.get(&decl.name).ok_or_else(|| bad("missing from the run's outputs".into()))?;
            if decl.dtype != DType::F32 {
                return Err(bad(format!("only f32 outputs are read, the manifest says {}", decl.dtype.name())));
            }
            let (shape, data) = value.try_extract_tensor::<f32>().map_err(|e| bad(e.to_string()))?;
            let shape: Vec<usize> = shape.iter().map(|&d| d as usize).collect();
            let fits = shape.len() == decl.shape.len()
                && shape.iter().zip(&decl.shape).all(|(s, d)| *d == -1 || *s as i64 == *d);
            if !fits {
                return Err(bad(format!("shape {shape:?} differs from the manifest's {:?}", decl.shape)));
            }
            let count = data.iter().filter(|v| !v.is_finite()).count();
            if count > 0 {
                return Err(InferenceError::NonFinite {
                    model: model.clone(),
                    tensor: decl.name.clone(),
                    count,
                    total: data.len(),
                });
            }
            result.push(OutputTensor { name: decl.name.clone(), shape, data: data.to_vec() });
        }
        Ok((result, stats))
    }
}
