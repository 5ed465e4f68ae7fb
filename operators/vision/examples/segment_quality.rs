//! Quality of `vision/segment` per level against ground-truth instance (object) and part
//! masks: precision and recall of masks matched at IoU ≥ 0.5, summed over the views that
//! `camera`'s `sim_views` example writes, with depth (RGB-D) and without (RGB), plus the
//! time per level.
//!
//!   cargo run --release -p cellflow-camera --example sim_views -- graphs/scenes/cell_ch3.yaml /tmp/views --orbit 6
//!   cargo run --release -p cellflow-vision --example segment_quality -- /tmp/views

use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use cellflow_formats::intrinsics::read_intrinsics_json;
use cellflow_formats::png::{read_gray16, read_rgb8};
use cellflow_vision::segmentation::quality::{MatchQuality, match_partitions};
use cellflow_vision::segmentation::{LEVELS, PinholeIntrinsics, RgbdImage, SegmentParams, segment};

/// Ground truth smaller than this is not counted (a few pixels of a far wheel).
const MIN_TRUTH_PIXELS: u64 = 50;

struct View {
    name: String,
    width: usize,
    height: usize,
    rgb: Vec<[u8; 3]>,
    depth: Vec<f32>,
    intrinsics: PinholeIntrinsics,
    instances: Vec<u32>,
    parts: Vec<u32>,
}

fn load(dir: &Path, name: &str, depth_scale: f64) -> Result<View, String> {
    let d = dir.join(name);
    let e = |x: &dyn std::fmt::Display| format!("{}: {x}", d.display());
    let colour = read_rgb8(&d.join("colour.png")).map_err(|x| e(&x))?;
    let depth = read_gray16(&d.join("depth.png"), false).map_err(|x| e(&x))?;
    let instances = read_gray16(&d.join("instances.png"), false).map_err(|x| e(&x))?;
    let parts = read_gray16(&d.join("parts.png"), false).map_err(|x| e(&x))?;
    let k = read_intrinsics_json(&d.join("intrinsics.json")).map_err(|x| e(&x))?;
    Ok(View {
        name: name.to_string(),
        width: colour.width as usize,
        height: colour.height as usize,
        rgb: colour.pixels.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        depth: depth.pixels.iter().map(|&v| (v as f64 / depth_scale) as f32).collect(),
        intrinsics: PinholeIntrinsics { fx: k.fx, fy: k.fy, cx: k.cx, cy: k.cy },
        instances: instances.pixels.iter().map(|&v| v as u32).collect(),
        parts: parts.pixels.iter().map(|&v| v as u32).collect(),
    })
}

fn run(dir: &Path) -> Result<(), String> {
    let list = std::fs::read_to_string(dir.join("views.txt")).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut views = Vec::new();
    for line in list.lines().filter(|l| !l.trim().is_empty()) {
        let (name, scale) = line.split_once(' ').ok_or(format!("views.txt: `{line}`"))?;
        views.push(load(dir, name, scale.trim().parse().map_err(|_| format!("views.txt: `{line}`"))?)?);
    }
    let mut params = SegmentParams::default();
    // Tuning: SEGMENT_CUTS="c6,c5,c4,c3,c2,c1" overrides the level costs, SEGMENT_K the scale.
    if let Ok(cuts) = std::env::var("SEGMENT_CUTS") {
        for (cut, value) in params.cuts.iter_mut().zip(cuts.split(',')) {
            cut.max_cost = value.trim().parse().map_err(|_| format!("SEGMENT_CUTS: {value}"))?;
        }
    }
    if let Ok(k) = std::env::var("SEGMENT_K") {
        params.k = k.parse().map_err(|_| format!("SEGMENT_K: {k}"))?;
    }
    let levels: Vec<u8> = LEVELS.collect();
    for use_depth in [true, false] {
        let mut objects = vec![MatchQuality::default(); 6];
        let mut parts = vec![MatchQuality::default(); 6];
        let mut regions = [0usize; 6];
        let mut per_view = Vec::new();
        let mut seconds = 0.0;
        for v in &views {
            let image = RgbdImage {
                width: v.width,
                height: v.height,
                rgb: &v.rgb,
                depth_m: use_depth.then_some(&v.depth[..]),
                intrinsics: Some(v.intrinsics),
            };
            let started = Instant::now();
            let hierarchy = segment(&image, &params, &levels).map_err(|e| e.to_string())?;
            seconds += started.elapsed().as_secs_f64();
            let mut line = format!("  {:<10}", v.name);
            for level in &hierarchy.levels {
                let i = level.level as usize - 1;
                let o = match_partitions(&level.labels, &v.instances, MIN_TRUTH_PIXELS);
                let p = match_partitions(&level.labels, &v.parts, MIN_TRUTH_PIXELS);
                objects[i].add(&o);
                parts[i].add(&p);
                regions[i] += level.region_count();
                line += &format!(" L{}:{:>3}/{:.2}/{:.2}", level.level, level.region_count(), o.f1(), p.f1());
            }
            per_view.push(line);
        }
        println!(
            "{} ({} views of {}x{}; all six levels in {:.1} ms per view)",
            if use_depth { "RGB-D" } else { "RGB only" },
            views.len(),
            views[0].width,
            views[0].height,
            1e3 * seconds / views.len() as f64
        );
        println!("level  regions/view  objects P / R / F1     parts P / R / F1");
        for i in 0..6 {
            let (o, p) = (&objects[i], &parts[i]);
            println!(
                "  {}    {:>8.1}      {:.2} / {:.2} / {:.2}     {:.2} / {:.2} / {:.2}",
                i + 1,
                regions[i] as f64 / views.len() as f64,
                o.precision(),
                o.recall(),
                o.f1(),
                p.precision(),
                p.recall(),
                p.f1()
            );
        }
        let best = |q: &[MatchQuality]| (0..6).max_by(|&a, &b| q[a].f1().total_cmp(&q[b].f1())).unwrap() + 1;
        println!("best object level {} , best part level {}", best(&objects), best(&parts));
        println!("per view (regions/object F1/part F1):");
        for line in per_view {
            println!("{line}");
        }
        println!();
    }
    Ok(())
}

fn main() -> ExitCode {
    let Some(dir) = std::env::args().nth(1) else {
        eprintln!("usage: segment_quality VIEWS_DIR (from camera's sim_views example)");
        return ExitCode::from(2);
    };
    match run(Path::new(&dir)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
    }
}
