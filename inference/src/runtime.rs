//! Where `libonnxruntime` comes from, and the process-wide ONNX Runtime environment.
//!
//! `ort` is built with `load-dynamic`: nothing is downloaded or linked at build time; the shared
//! library that the pinned PyPI wheel `onnxruntime` ships (`onnxruntime/capi/libonnxruntime.so.1.*`)
//! is opened at run time. The search order is
//! 1. an explicit path (an operator's `ort_library` parameter),
//! 2. the `ORT_DYLIB_PATH` environment variable,
//! 3. the project venv `.venv/lib/python3.*/site-packages/onnxruntime/capi/` of the current
//!    folder or any folder above it, of the executable's folder or any above it, or of this
//!    workspace (what `.ci/install-inference.sh` creates).
//!
//! A miss is one error naming all three. ONNX Runtime allows one environment per process, so the
//! first successful load wins; asking later for another library is an error, not a silent reuse.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use ort::environment::Environment;

use crate::InferenceError;

/// The loaded library and its environment.
pub struct OrtLibrary {
    pub path: PathBuf,
    pub environment: Environment,
}

static LOADED: OnceLock<OrtLibrary> = OnceLock::new();
static LOADING: Mutex<()> = Mutex::new(());

/// The library file to load: `explicit`, else `ORT_DYLIB_PATH`, else the project venv.
pub fn locate_library(explicit: Option<&Path>) -> Result<PathBuf, InferenceError> {
    let env = std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from);
    locate_from(explicit, env.as_deref(), &venv_roots())
}

/// [`locate_library`] with its inputs given: the parameter, the environment variable's value
/// and the folders whose `.venv` is searched.
pub fn locate_from(explicit: Option<&Path>, env: Option<&Path>, roots: &[PathBuf]) -> Result<PathBuf, InferenceError> {
    let mut tried = Vec::new();
    match explicit {
        Some(path) if path.is_file() => return Ok(path.to_path_buf()),
        Some(path) => tried.push(format!("parameter `ort_library` = {} (no such file)", path.display())),
        None => tried.push("no `ort_library` parameter".to_string()),
    }
    match env {
        Some(path) if path.is_file() => return Ok(path.to_path_buf()),
        Some(path) => tried.push(format!("ORT_DYLIB_PATH={} (no such file)", path.display())),
        None => tried.push("ORT_DYLIB_PATH is not set".to_string()),
    }
    for root in roots {
        if let Some(found) = library_in_venv(&root.join(".venv")) {
            return Ok(found);
        }
    }
    let shown: Vec<String> = roots.iter().map(|r| r.join(".venv").display().to_string()).collect();
    tried.push(format!("no onnxruntime wheel in a project venv ({})", shown.join(", ")));
    Err(InferenceError::LibraryMissing { tried: tried.join("; ") })
}

/// Folders whose `.venv` may hold the wheel: the current folder and those above it, the
/// executable's and those above it, and this workspace.
pub(crate) fn venv_roots_public() -> Vec<PathBuf> {
    venv_roots()
}

fn venv_roots() -> Vec<PathBuf> {
    let mut roots: Vec<PathBuf> = Vec::new();
    let mut add_with_ancestors = |start: &Path| {
        for dir in start.ancestors() {
            if !roots.iter().any(|r| r == dir) {
                roots.push(dir.to_path_buf());
            }
        }
    };
    if let Ok(cwd) = std::env::current_dir() {
        add_with_ancestors(&cwd);
    }
    if let Some(dir) = std::env::current_exe().ok().as_deref().and_then(Path::parent) {
        add_with_ancestors(dir);
    }
    add_with_ancestors(Path::new(env!("CARGO_MANIFEST_DIR")));
    roots
}

/// `VENV/lib/python3.*/site-packages/onnxruntime/capi/libonnxruntime.so*` (the newest name).
pub fn library_in_venv(venv: &Path) -> Option<PathBuf> {
    let lib = std::fs::read_dir(venv.join("lib")).ok()?;
    let mut found: Vec<PathBuf> = Vec::new();
    for python in lib.flatten() {
        let capi = python.path().join("site-packages/onnxruntime/capi");
        let Ok(entries) = std::fs::read_dir(&capi) else { continue };
        for entry in entries.flatten() {
            let name = entry.file_name();
            let name = name.to_string_lossy();
            if name.starts_with("libonnxruntime.so") || name == "libonnxruntime.dylib" || name == "onnxruntime.dll" {
                found.push(entry.path());
            }
        }
    }
    found.sort();
    found.pop()
}

/// The process's ONNX Runtime: loaded from [`locate_library`] on first use.
pub fn load(explicit: Option<&Path>) -> Result<&'static OrtLibrary, InferenceError> {
    let _guard = LOADING.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(loaded) = LOADED.get() {
        if let Some(path) = explicit
            && !same_file(path, &loaded.path)
        {
            return Err(InferenceError::LibraryLoad {
                path: path.to_path_buf(),
                reason: format!(
                    "this process already runs ONNX Runtime from {} (one library per process)",
                    loaded.path.display()
                ),
            });
        }
        return Ok(loaded);
    }
    let path = locate_library(explicit)?;
    let failed = |reason: String| InferenceError::LibraryLoad { path: path.clone(), reason };
    let builder = ort::init_from(&path).map_err(|e| failed(e.to_string()))?;
    let environment = builder.with_name("cellflow").with_telemetry(false).build().map_err(|e| failed(e.to_string()))?;
    Ok(LOADED.get_or_init(|| OrtLibrary { path, environment }))
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    }
}
