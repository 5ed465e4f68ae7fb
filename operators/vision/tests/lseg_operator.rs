//! `vision/lseg` on the real ONNX Runtime with the committed small model (models/lseg_cell) and
//! the MiniLM text encoder from its PyPI package: frames of the bundled cell sequence (never
//! trained on) against their ground-truth labels, the zero-copy input, the contract checks.

use std::path::{Path, PathBuf};

use cellflow_api::harness::RecordingEmitter;
use cellflow_api::schemas::{Encoding, ImageView, Intrinsics, RgbdFrame};
use cellflow_api::{InitContext, Input, Operator, Params};
use cellflow_formats::tum::{TumOptions, TumSequence};
use cellflow_inference::{InferenceError, Input as TensorInput, Model, SessionOptions};
use cellflow_vision::lseg::{Fit, Segmenter, SegmenterConfig};
use cellflow_vision::ops::lseg::Lseg;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).ancestors().nth(2).unwrap().to_path_buf()
}

/// The ch4 cell's classes in id order (graphs/data/cell_small/classes.txt), as LSeg labels.
fn labels() -> Vec<String> {
    ["floor", "wall", "workstation", "shelf", "cabinet", "table", "chair", "automated guided vehicle"]
        .map(String::from)
        .to_vec()
}

fn config(fit: Fit) -> SegmenterConfig {
    SegmenterConfig {
        image_model: workspace().join("models/lseg_cell/model.toml"),
        text_model: workspace().join("models/minilm/model.toml"),
        labels: labels(),
        synonyms: vec![],
        background: vec!["background".into()],
        prompt: None,
        fit,
        options: SessionOptions { threads: 1, ..SessionOptions::default() },
    }
}

/// Every 10th frame of the bundled 160x120 cell sequence: (rgb, ground-truth labels).
fn cell_frames() -> Vec<(Vec<[u8; 3]>, Vec<u16>, usize, usize)> {
    let sequence = TumSequence::open(&workspace().join("graphs/data/cell_small"), &TumOptions::default()).unwrap();
    sequence
        .frames()
        .iter()
        .step_by(10)
        .map(|frame| {
            let images = TumSequence::read_images(frame, None).unwrap();
            let rgb = images.colour.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
            (rgb, images.labels.unwrap(), images.width as usize, images.height as usize)
        })
        .collect()
}

#[test]
fn the_bundled_cell_is_segmented_from_rgb_alone() {
    for fit in [Fit::Pad, Fit::Resize] {
        let mut segmenter = Segmenter::new(&config(fit)).unwrap_or_else(|e| panic!("{e}"));
        let (mut right, mut total) = (0usize, 0usize);
        for (rgb, truth, w, h) in cell_frames() {
            let (seg, stats) = segmenter.segment(&rgb, w, h).unwrap();
            assert_eq!((seg.width, seg.height, seg.labels.len()), (w, h, w * h));
            assert_eq!(stats.runtime_copies, 0, "ONNX Runtime reads the normalised tensor in place");
            assert_eq!(stats.conversions, 1);
            for (p, t) in seg.labels.iter().zip(&truth) {
                if *t != 0 {
                    total += 1;
                    right += (p == t) as usize;
                }
            }
        }
        let accuracy = right as f64 / total as f64;
        // The committed model passes this with pad and resize (metrics.json: 76 % at 320x240 on
        // this cell); chance is 1/9.
        assert!(accuracy > 0.75, "{fit:?}: pixel accuracy {accuracy:.3} on the bundled cell");
    }
}

#[test]
fn the_operator_emits_stamped_label_confidence_and_margin_images() {
    let spec = Lseg::spec();
    assert!(spec.source.ends_with("operators/vision/src/ops/lseg.rs"), "{}", spec.source);
    let params = spec
        .default_params()
        .with("labels", ["floor", "wall", "workstation", "shelf", "cabinet", "table", "chair", "agv"])
        .with("synonyms", vec![vec!["agv", "automated guided vehicle"], vec!["table", "desk"]]);
    let mut op = Lseg::new(&params, &InitContext::new("lseg")).unwrap_or_else(|e| panic!("{e}"));
    let (rgb, _, w, h) = cell_frames().remove(3);
    let k = Intrinsics { width: w as u32, height: h as u32, ..Intrinsics::TUM_DEFAULT };
    let depth = vec![5000u16; w * h];
    let frame = RgbdFrame::new(k, Encoding::Rgb8, Encoding::Depth16, 5000.0)
        .timestamp_ns(777)
        .frame_id("camera")
        .build_from(rgb.as_flattened(), bytemuck_bytes(&depth), None)
        .unwrap();
    let mut rec = RecordingEmitter::default();
    op.on_input(Input { port: "frame", index: 0, message: &frame }, &mut rec.outputs(&spec)).unwrap();
    let labels = ImageView::parse(rec.sent_on(0).next().unwrap()).unwrap();
    assert_eq!((labels.timestamp_ns, labels.frame_id), (777, "camera"));
    assert_eq!(labels.image.encoding(), Encoding::Label16);
    assert!(labels.image.label16().unwrap().iter().all(|&l| l <= 8));
    let confidence = ImageView::parse(rec.sent_on(1).next().unwrap()).unwrap();
    let margin = ImageView::parse(rec.sent_on(2).next().unwrap()).unwrap();
    let (c, m) = (confidence.image.mono8().unwrap(), margin.image.mono8().unwrap());
    assert!(c.iter().zip(m).all(|(c, m)| m <= c), "the margin never exceeds the probability");
    assert!(rec.log_lines()[0].contains("11 prompts for 8 classes"), "{:?}", rec.log_lines());
    let depth_only = cellflow_api::schemas::Image::new(4, 4, Encoding::Mono8).build_from(&[0u8; 16]).unwrap();
    let err =
        op.on_input(Input { port: "image", index: 1, message: &depth_only }, &mut rec.outputs(&spec)).unwrap_err();
    assert!(err.to_string().contains("mono8") && err.to_string().contains("rgb8"), "{err}");
}

fn bytemuck_bytes(values: &[u16]) -> &[u8] {
    bytemuck::cast_slice(values)
}

#[test]
fn bad_vocabularies_and_mismatched_models_are_refused_by_name() {
    let spec = Lseg::spec();
    let unknown = spec.default_params().with("labels", ["floor"]).with("synonyms", vec![vec!["table", "desk"]]);
    let err = Lseg::new(&unknown, &InitContext::new("seg")).err().unwrap().to_string();
    assert!(err.contains("seg") && err.contains("`table` is not one of the labels"), "{err}");
    let missing: Params = spec.default_params();
    assert!(Lseg::new(&missing, &InitContext::new("seg")).is_err(), "labels are required");

    // An image model whose features live in another text space.
    let dir = tempfile_dir();
    let manifest = std::fs::read_to_string(workspace().join("models/lseg_cell/model.toml")).unwrap();
    let model_file = workspace().join("models/lseg_cell/model.onnx");
    std::fs::write(
        dir.join("model.toml"),
        manifest
            .replace("text_model = \"all-MiniLM-L6-v2\"", "text_model = \"clip-vit-b32\"")
            .replace("file = \"model.onnx\"", &format!("file = {:?}", model_file.display().to_string())),
    )
    .unwrap();
    let mut cfg = config(Fit::Pad);
    cfg.image_model = dir.join("model.toml");
    let err = Segmenter::new(&cfg).unwrap_err().to_string();
    assert!(err.contains("clip-vit-b32") && err.contains("all-MiniLM-L6-v2"), "{err}");
    std::fs::remove_dir_all(dir).ok();
}

fn tempfile_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("cellflow-lseg-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn non_finite_features_are_counted_and_refused() {
    let mut model = Model::load(&workspace().join("models/lseg_cell/model.toml"), &SessionOptions::default()).unwrap();
    let mut data = vec![0.1f32; 3 * 32 * 32];
    data[5] = f32::NAN;
    let err = model.run(&[TensorInput::F32 { name: "image", shape: vec![1, 3, 32, 32], data: &data }]).unwrap_err();
    match &err {
        InferenceError::NonFinite { model, tensor, count, total } => {
            assert_eq!((model.as_str(), tensor.as_str()), ("lseg_cell", "features"));
            assert!(*count > 0 && count <= total, "{count} of {total}");
        }
        other => panic!("expected NonFinite, got {other}"),
    }
    let err = model.run(&[TensorInput::F32 { name: "image", shape: vec![1, 4, 32, 32], data: &data }]).unwrap_err();
    assert!(err.to_string().contains("image") && err.to_string().contains("does not fit"), "{err}");
}
