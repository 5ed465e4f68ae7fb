//! The parameters every model-running operator shares (`threads`, `providers`,
//! `ort_library`), read into [`SessionOptions`], and where the bundled models are: one
//! definition for the `text` and `vision` families.

use std::path::{Path, PathBuf};

use crate::{ExecutionProvider, SessionOptions};
use cellflow_api::{ListLen, ParamError, ParamSpec, ParamType, ParamValue, Params};

/// The spec entries of the shared inference parameters.
pub fn inference_params() -> Vec<ParamSpec> {
    vec![
        ParamSpec::with_default(
            "threads",
            ParamType::Int { min: Some(0), max: Some(256) },
            1i64,
            "ONNX Runtime intra-op threads (0 = its default)",
        ),
        ParamSpec::with_default(
            "providers",
            ParamType::StringList { len: ListLen::between(1, 4) },
            ParamValue::from(["cpu"]),
            "execution providers in order: cpu, cuda[:N], tensorrt[:N]; one that cannot register is an error",
        ),
        ParamSpec::with_default(
            "ort_library",
            ParamType::Path,
            "",
            "libonnxruntime to load; empty = ORT_DYLIB_PATH, then the project venv",
        ),
    ]
}

/// Reads the shared inference parameters.
pub fn session_options(params: &Params) -> Result<SessionOptions, ParamError> {
    let threads = match params.usize("threads") {
        Err(ParamError::Missing(_)) => 1,
        other => other?,
    };
    let providers = match params.str_list("providers") {
        Err(ParamError::Missing(_)) => vec!["cpu".to_string()],
        other => other?,
    };
    let providers = providers
        .iter()
        .map(|p| ExecutionProvider::parse(p))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|reason| ParamError::Invalid { name: "providers".into(), reason })?;
    let library = params.opt_path("ort_library").filter(|p| !p.as_os_str().is_empty());
    Ok(SessionOptions { threads, providers, library })
}

/// A model manifest given as a parameter, or the bundled one at `models/<bundled>/model.toml`
/// (searched from the current folder upwards, then in this workspace) when it is empty.
pub fn model_path(params: &Params, name: &str, bundled: &str) -> Result<PathBuf, ParamError> {
    if let Some(path) = params.opt_path(name).filter(|p| !p.as_os_str().is_empty()) {
        return Ok(path);
    }
    let relative = Path::new("models").join(bundled).join("model.toml");
    let mut roots: Vec<PathBuf> =
        std::env::current_dir().map(|d| d.ancestors().map(Path::to_path_buf).collect()).unwrap_or_default();
    roots.extend(Path::new(env!("CARGO_MANIFEST_DIR")).ancestors().map(Path::to_path_buf));
    roots.into_iter().map(|r| r.join(&relative)).find(|p| p.is_file()).ok_or_else(|| ParamError::Invalid {
        name: name.to_string(),
        reason: format!("empty, and no bundled {} was found", relative.display()),
    })
}
