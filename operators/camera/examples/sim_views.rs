//! Writes still views of a simulated cell with their ground truth, for measuring segmenters
//! against it: per view `NAME/colour.png` (rgb8), `NAME/depth.png` (16-bit, the sensor's
//! `depth_scale` units per metre, 0 = no reading), `NAME/instances.png` and `NAME/parts.png`
//! (16-bit ids: object or solid index + 1, 0 = nothing) and `NAME/intrinsics.json`, plus
//! `views.txt` (one `NAME depth_scale` line per view).
//!
//! Views: every fixed viewpoint of the scene (`top-down` and the scene file's named ones), then
//! `--orbit N` frames spread along the scene's camera path.
//!
//!   cargo run --release -p cellflow-camera --example sim_views -- graphs/scenes/cell_ch3.yaml OUT --orbit 6

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use cellflow_camera::sim::{Scene, TOP_DOWN};
use cellflow_formats::intrinsics::write_intrinsics_json;
use cellflow_formats::png::{write_gray16, write_rgb8};
use nalgebra::Isometry3;

const USAGE: &str = "usage: sim_views SCENE.yaml OUT [--orbit N] [--clean]";

fn write_view(scene: &Scene, index: usize, name: &str, pose: &Isometry3<f64>, out: &Path) -> Result<(), String> {
    let dir = out.join(name);
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let frame = scene.frame(index, pose);
    let k = scene.intrinsics;
    let (w, h) = (k.width, k.height);
    let err = |e: &dyn std::fmt::Display| format!("{name}: {e}");
    write_rgb8(&dir.join("colour.png"), w, h, &frame.colour).map_err(|e| err(&e))?;
    write_gray16(&dir.join("depth.png"), w, h, &frame.depth).map_err(|e| err(&e))?;
    write_gray16(&dir.join("instances.png"), w, h, &frame.instances).map_err(|e| err(&e))?;
    write_gray16(&dir.join("parts.png"), w, h, &frame.parts).map_err(|e| err(&e))?;
    write_intrinsics_json(&dir.join("intrinsics.json"), &k).map_err(|e| err(&e))?;
    Ok(())
}

fn run() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let (mut positional, mut orbit, mut clean) = (Vec::new(), 0usize, false);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--orbit" => {
                let n = args.next().ok_or("--orbit needs a number")?;
                orbit = n.parse().map_err(|_| format!("--orbit {n}: not a number"))?;
            }
            "--clean" => clean = true,
            other if other.starts_with("--") => return Err(format!("unknown option {other}")),
            _ => positional.push(PathBuf::from(arg)),
        }
    }
    let [scene_path, out] = <[PathBuf; 2]>::try_from(positional).map_err(|_| "need SCENE.yaml and OUT".to_string())?;
    let mut scene = Scene::load(&scene_path).map_err(|e| e.to_string())?;
    if clean {
        scene.noise = scene.noise.clean();
    }
    let mut views: Vec<(String, Isometry3<f64>)> = Vec::new();
    let names: Vec<String> = std::iter::once(TOP_DOWN.to_string()).chain(scene.viewpoints.keys().cloned()).collect();
    for name in names {
        let pose = scene.viewpoint(&name).ok_or(format!("viewpoint {name}"))?;
        views.push((name, pose));
    }
    for (i, pose) in scene.path.poses(orbit).into_iter().enumerate() {
        views.push((format!("path_{i:02}"), pose));
    }
    let mut list = String::new();
    for (i, (name, pose)) in views.iter().enumerate() {
        write_view(&scene, i, name, pose, &out)?;
        list += &format!("{name} {}\n", scene.noise.depth_scale);
    }
    std::fs::write(out.join("views.txt"), list).map_err(|e| e.to_string())?;
    println!("{} views of `{}` in {}", views.len(), scene.name, out.display());
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{e}\n{USAGE}");
            ExitCode::FAILURE
        }
    }
}
