//! The inference layer on the real ONNX Runtime (the pinned PyPI wheel in the project venv, or
//! ORT_DYLIB_PATH) and the real MiniLM text model from its PyPI package. Nothing is mocked: a
//! machine without the runtime fails these tests with the error that names where it looked
//! (`.ci/install-inference.sh` installs it).

use std::path::{Path, PathBuf};

use cellflow_inference::{ExecutionProvider, InferenceError, Input, Model, SessionOptions, TextEncoder, runtime};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn minilm() -> PathBuf {
    workspace().join("models/minilm/model.toml")
}

fn cpu() -> SessionOptions {
    SessionOptions { threads: 1, ..SessionOptions::default() }
}

fn cosine(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[test]
fn the_runtime_library_is_found() {
    let path = runtime::locate_library(None).unwrap_or_else(|e| panic!("{e}"));
    assert!(path.file_name().unwrap().to_string_lossy().contains("onnxruntime"), "{}", path.display());
    runtime::load(None).unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn a_missing_library_names_all_three_places() {
    let dir = tempfile::tempdir().unwrap();
    let err = runtime::locate_from(Some(&dir.path().join("nope.so")), None, &[dir.path().to_path_buf()]).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, InferenceError::LibraryMissing { .. }));
    for needle in ["ort_library", "nope.so", "ORT_DYLIB_PATH is not set", ".venv", "install-inference.sh"] {
        assert!(text.contains(needle), "`{needle}` missing from: {text}");
    }
    let env = dir.path().join("also-missing.so");
    let text = runtime::locate_from(None, Some(&env), &[]).unwrap_err().to_string();
    assert!(text.contains("ORT_DYLIB_PATH=") && text.contains("also-missing.so"), "{text}");
}

#[test]
fn minilm_embeds_unit_vectors_with_a_per_label_cache() {
    let mut encoder = TextEncoder::load(&minilm(), &cpu()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(encoder.dim(), 384);
    let table = encoder.embed("table").unwrap().to_vec();
    let norm: f32 = table.iter().map(|v| v * v).sum::<f32>().sqrt();
    assert!((norm - 1.0).abs() < 1e-5, "L2-normalised: {norm}");
    let runs = encoder.runs;
    assert_eq!(encoder.embed("table").unwrap(), &table[..], "cached value");
    assert_eq!(encoder.runs, runs, "the second call is served from the cache");
    let desk = encoder.embed("desk").unwrap().to_vec();
    let vehicle = encoder.embed("automated guided vehicle").unwrap().to_vec();
    assert!(cosine(&desk, &table) > cosine(&desk, &vehicle) + 0.2, "a desk is nearer a table than a vehicle");
    assert_eq!(encoder.runs, runs + 2);
}

#[test]
fn minilm_matches_the_embeddings_training_used() {
    // tools/train_lseg computed these with the Python tokenizers + onnxruntime packages.
    let path = workspace().join("models/lseg_cell/label_embeddings.json");
    let saved: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let prompt = saved["prompt"].as_str().unwrap();
    let mut encoder = TextEncoder::load(&minilm(), &cpu()).unwrap();
    for (label, expected) in saved["labels"].as_array().unwrap().iter().zip(saved["embeddings"].as_array().unwrap()) {
        let text = prompt.replace("{}", label.as_str().unwrap());
        let ours = encoder.embed(&text).unwrap();
        let worst = ours
            .iter()
            .zip(expected.as_array().unwrap())
            .map(|(a, b)| (a - b.as_f64().unwrap() as f32).abs())
            .fold(0f32, f32::max);
        assert!(worst < 1e-4, "{text}: largest difference {worst}");
    }
}

#[test]
fn inputs_are_borrowed_not_copied() {
    let mut model = Model::load(&minilm(), &cpu()).unwrap();
    let ids: Vec<i64> = vec![101, 2795, 102];
    let ones = vec![1i64; 3];
    let zeros = vec![0i64; 3];
    let inputs = [
        Input::I64 { name: "input_ids", shape: vec![1, 3], data: &ids },
        Input::I64 { name: "attention_mask", shape: vec![1, 3], data: &ones },
        Input::I64 { name: "token_type_ids", shape: vec![1, 3], data: &zeros },
    ];
    let (outputs, stats) = model.run(&inputs).unwrap();
    assert_eq!((stats.borrowed_inputs, stats.copied_inputs), (3, 0), "ONNX Runtime reads the caller's buffers");
    assert_eq!(outputs[0].shape, vec![1, 3, 384]);
}

#[test]
fn bad_inputs_name_the_model_and_the_tensor() {
    let mut model = Model::load(&minilm(), &cpu()).unwrap();
    let ids = vec![101i64, 102];
    let short = vec![1i64];
    let err = model
        .run(&[
            Input::I64 { name: "input_ids", shape: vec![1, 2], data: &ids },
            Input::I64 { name: "attention_mask", shape: vec![1, 2], data: &short },
            Input::I64 { name: "token_type_ids", shape: vec![1, 2], data: &ids },
        ])
        .unwrap_err()
        .to_string();
    assert!(err.contains("`minilm`") && err.contains("attention_mask") && err.contains("needs 2 values"), "{err}");
    let err = model.run(&[Input::I64 { name: "input_ids", shape: vec![1, 2], data: &ids }]).unwrap_err().to_string();
    assert!(err.contains("attention_mask") && err.contains("not given"), "{err}");
    let pixels = vec![0u8; 2];
    let err = model
        .run(&[
            Input::U8 { name: "input_ids", shape: vec![1, 2], data: &pixels },
            Input::I64 { name: "attention_mask", shape: vec![1, 2], data: &ids },
            Input::I64 { name: "token_type_ids", shape: vec![1, 2], data: &ids },
        ])
        .unwrap_err()
        .to_string();
    assert!(err.contains("input_ids") && err.contains("u8 given") && err.contains("i64"), "{err}");
}

/// A copy of the MiniLM manifest with `edit` applied, in a temporary folder.
fn edited_manifest(edit: impl Fn(String) -> String) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.toml");
    std::fs::write(&path, edit(std::fs::read_to_string(minilm()).unwrap())).unwrap();
    (dir, path)
}

#[test]
fn a_changed_file_or_graph_is_refused_by_name() {
    let (_dir, path) = edited_manifest(|t| t.replace("8199be6f", "0199be6f"));
    let err = Model::load(&path, &cpu()).unwrap_err().to_string();
    assert!(err.contains("`minilm`") && err.contains("sha256") && err.contains("differs"), "{err}");

    let (_dir, path) = edited_manifest(|t| t.replacen("dtype = \"i64\"", "dtype = \"f32\"", 1));
    let err = Model::load(&path, &cpu()).unwrap_err().to_string();
    assert!(err.contains("input_ids") && err.contains("graph declares i64") && err.contains("manifest f32"), "{err}");

    let (_dir, path) = edited_manifest(|t| t.replace("shape = [-1, -1, 384]", "shape = [-1, -1, 512]"));
    let err = Model::load(&path, &cpu()).unwrap_err().to_string();
    assert!(err.contains("last_hidden_state") && err.contains("512"), "{err}");

    let (_dir, path) = edited_manifest(|t| t.replace("name = \"token_type_ids\"", "name = \"segment_ids\""));
    let err = Model::load(&path, &cpu()).unwrap_err().to_string();
    assert!(err.contains("token_type_ids") || err.contains("segment_ids"), "{err}");

    let dir = tempfile::tempdir().unwrap();
    let err = Model::load(&dir.path().join("model.toml"), &cpu()).unwrap_err().to_string();
    assert!(err.contains("model.toml"), "{err}");
}

#[test]
fn a_requested_gpu_is_never_replaced_by_the_cpu() {
    // The CPU wheel has neither provider, and this machine no GPU: both must fail loudly.
    for provider in [ExecutionProvider::Cuda { device: 0 }, ExecutionProvider::TensorRt { device: 0 }] {
        let options = SessionOptions { providers: vec![provider], ..cpu() };
        let err = Model::load(&minilm(), &options).expect_err("no silent CPU fall-back");
        let text = err.to_string();
        assert!(text.contains("no silent CPU fall-back") || text.contains(provider.name()), "{provider:?}: {text}");
    }
    assert_eq!(ExecutionProvider::parse("cuda:1"), Ok(ExecutionProvider::Cuda { device: 1 }));
    assert_eq!(ExecutionProvider::parse("tensorrt"), Ok(ExecutionProvider::TensorRt { device: 0 }));
    assert!(ExecutionProvider::parse("gpu").is_err());
}
