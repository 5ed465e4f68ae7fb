//! Renders many scene files into raw arrays for training a segmenter (`tools/train_lseg`): per
//! scene `STEM.rgb` (frames × height × width × 3 bytes), `STEM.labels` (frames × height × width
//! little-endian u16 class ids, 0 = nothing) and `STEM.json` (size, frame count, classes). Raw
//! arrays instead of PNG files: numpy reads them without a decoder and the renders are thrown
//! away after training.
//!
//!   cargo run --release -p cellflow-camera --example sim_dataset -- OUT SCENE.yaml [SCENE.yaml ...]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use cellflow_camera::sim::Scene;

fn render(scene_path: &Path, out: &Path) -> Result<usize, String> {
    let scene = Scene::load(scene_path).map_err(|e| e.to_string())?;
    let stem = scene_path.file_stem().and_then(|s| s.to_str()).ok_or("scene file without a name")?;
    let open = |ext: &str| {
        let path = out.join(format!("{stem}.{ext}"));
        std::fs::File::create(&path).map(std::io::BufWriter::new).map_err(|e| format!("{}: {e}", path.display()))
    };
    let (mut rgb, mut labels) = (open("rgb")?, open("labels")?);
    let poses = scene.trajectory();
    for (i, pose) in poses.iter().enumerate() {
        let frame = scene.frame(i, pose);
        rgb.write_all(&frame.colour).map_err(|e| e.to_string())?;
        let bytes: Vec<u8> = frame.labels.iter().flat_map(|l| l.to_le_bytes()).collect();
        labels.write_all(&bytes).map_err(|e| e.to_string())?;
    }
    rgb.flush().map_err(|e| e.to_string())?;
    labels.flush().map_err(|e| e.to_string())?;
    let meta = serde_json::json!({
        "width": scene.intrinsics.width,
        "height": scene.intrinsics.height,
        "frames": poses.len(),
        "classes": scene.classes,
    });
    let json = out.join(format!("{stem}.json"));
    std::fs::write(&json, meta.to_string() + "\n").map_err(|e| format!("{}: {e}", json.display()))?;
    Ok(poses.len())
}

fn main() -> ExitCode {
    let args: Vec<PathBuf> = std::env::args().skip(1).map(PathBuf::from).collect();
    let Some((out, scenes)) = args.split_first().filter(|(_, scenes)| !scenes.is_empty()) else {
        eprintln!("usage: sim_dataset OUT SCENE.yaml [SCENE.yaml ...]");
        return ExitCode::from(2);
    };
    if let Err(e) = std::fs::create_dir_all(out) {
        eprintln!("{}: {e}", out.display());
        return ExitCode::FAILURE;
    }
    let mut frames = 0;
    for scene in scenes {
        match render(scene, out) {
            Ok(n) => frames += n,
            Err(e) => {
                eprintln!("{}: {e}", scene.display());
                return ExitCode::FAILURE;
            }
        }
    }
    println!("{} scenes, {frames} frames in {}", scenes.len(), out.display());
    ExitCode::SUCCESS
}
