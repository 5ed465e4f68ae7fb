//! Timings of `vision/lseg` and the text encoder on this machine (ONNX Runtime CPU):
//! LSeg ms/frame at 320x240 and 640x480 with 1 and 2 intra-op threads, text encoding ms per
//! label (cache misses), and the copies of a frame's pixels before the encoder.
//!
//!   cargo run --release -p cellflow-vision --example lseg_bench [-- --frames N]
//!
//! The frames are the bundled cell sequence (160x120) upscaled; timing does not depend on
//! what the pixels show. Report the machine's load with the numbers (`uptime`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use cellflow_formats::tum::{TumOptions, TumSequence};
use cellflow_inference::{SessionOptions, TextEncoder};
use cellflow_vision::lseg::{Fit, Segmenter, SegmenterConfig};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).ancestors().nth(2).unwrap().to_path_buf()
}

fn upscale(rgb: &[[u8; 3]], w: usize, h: usize, factor: usize) -> Vec<[u8; 3]> {
    let mut out = Vec::with_capacity(w * h * factor * factor);
    for y in 0..h * factor {
        for x in 0..w * factor {
            out.push(rgb[(y / factor) * w + x / factor]);
        }
    }
    out
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let frames: usize =
        args.iter().position(|a| a == "--frames").and_then(|i| args.get(i + 1)).map_or(Ok(10), |s| s.parse())?;
    let root = workspace();
    let sequence = TumSequence::open(&root.join("graphs/data/cell_small"), &TumOptions::default())?;
    let first = TumSequence::read_images(&sequence.frames()[0], None)?;
    let (w, h) = (first.width as usize, first.height as usize);
    let rgb: Vec<[u8; 3]> = first.colour.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let labels: Vec<String> =
        ["floor", "wall", "workstation", "shelf", "cabinet", "table", "chair", "automated guided vehicle"]
            .map(String::from)
            .to_vec();
    println!("LSeg ({} frames each, median ms/frame; model models/lseg_cell, 9 prompts)", frames);
    for threads in [1, 2] {
        let config = SegmenterConfig {
            image_model: root.join("models/lseg_cell/model.toml"),
            text_model: root.join("models/minilm/model.toml"),
            labels: labels.clone(),
            synonyms: vec![],
            background: vec!["background".into()],
            prompt: None,
            fit: Fit::Pad,
            options: SessionOptions { threads, ..SessionOptions::default() },
        };
        let mut segmenter = Segmenter::new(&config)?;
        for factor in [2, 4] {
            let image = upscale(&rgb, w, h, factor);
            let (iw, ih) = (w * factor, h * factor);
            segmenter.segment(&image, iw, ih)?; // warm-up
            let mut times = Vec::new();
            let mut stats = Default::default();
            for _ in 0..frames {
                let t = Instant::now();
                let (_, s) = segmenter.segment(&image, iw, ih)?;
                times.push(t.elapsed().as_secs_f64() * 1e3);
                stats = s;
            }
            println!(
                "  {iw}x{ih}, {threads} thread(s): {:.1} ms/frame (min {:.1}); pixel passes before the encoder {}, copies by ONNX Runtime {}",
                median(times.clone()),
                times.iter().copied().fold(f64::INFINITY, f64::min),
                stats.conversions,
                stats.runtime_copies
            );
        }
    }
    let words: Vec<String> = (0..40).map(|i| format!("object number {i} on the shop floor")).collect();
    let mut encoder = TextEncoder::load(&root.join("models/minilm/model.toml"), &SessionOptions::default())?;
    encoder.embed("warm up")?;
    let t = Instant::now();
    for word in &words {
        encoder.embed(word)?;
    }
    let miss = t.elapsed().as_secs_f64() * 1e3 / words.len() as f64;
    let t = Instant::now();
    for word in &words {
        encoder.embed(word)?;
    }
    let hit = t.elapsed().as_secs_f64() * 1e6 / words.len() as f64;
    println!(
        "text encoder (MiniLM int8, 1 thread): {miss:.2} ms per label (cache miss), {hit:.2} us per label (cache hit)"
    );
    Ok(())
}
