//! Segments and marks the views that `camera`'s `sim_views` example writes, at one level, and
//! writes `NAME_L<level>.png` to OUT: for looking at what the planner would see.
//!
//!   cargo run --release -p cellflow-vision --example mark_views -- /tmp/views OUT 4 [fill_opacity]

use std::path::Path;
use std::process::ExitCode;

use cellflow_formats::png::{read_gray16, read_rgb8, write_rgb8};
use cellflow_schemas::{MaskSetBuilder, MaskSetView};
use cellflow_vision::marks::{MarkRenderer, RenderOptions};
use cellflow_vision::segmentation::postprocess::level_masks;
use cellflow_vision::segmentation::{RgbdImage, SegmentParams, segment};

fn run(dir: &Path, out: &Path, level: u8, fill: f32) -> Result<(), String> {
    std::fs::create_dir_all(out).map_err(|e| e.to_string())?;
    let list = std::fs::read_to_string(dir.join("views.txt")).map_err(|e| e.to_string())?;
    for line in list.lines().filter(|l| !l.is_empty()) {
        let (name, scale) = line.split_once(' ').ok_or("views.txt")?;
        let scale: f64 = scale.parse().map_err(|_| "views.txt")?;
        let colour = read_rgb8(&dir.join(name).join("colour.png")).map_err(|e| e.to_string())?;
        let depth = read_gray16(&dir.join(name).join("depth.png"), false).map_err(|e| e.to_string())?;
        let (w, h) = (colour.width as usize, colour.height as usize);
        let mut rgb: Vec<[u8; 3]> = colour.pixels.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let depth: Vec<f32> = depth.pixels.iter().map(|&d| (d as f64 / scale) as f32).collect();
        let image = RgbdImage { width: w, height: h, rgb: &rgb, depth_m: Some(&depth), intrinsics: None };
        let hierarchy = segment(&image, &SegmentParams::default(), &[level]).map_err(|e| e.to_string())?;
        let mut builder = MaskSetBuilder::new(w as u32, h as u32);
        level_masks(&hierarchy.levels[0], &mut builder).map_err(|e| e.to_string())?;
        let msg = builder.build().map_err(|e| e.to_string())?;
        let view = MaskSetView::parse(&msg).map_err(|e| e.to_string())?;
        let options = RenderOptions { fill_opacity: fill, ..RenderOptions::default() };
        let rendered = MarkRenderer::new().render(&mut rgb, w, h, &view, &[], &options).map_err(|e| e.to_string())?;
        let path = out.join(format!("{name}_L{level}.png"));
        write_rgb8(&path, w as u32, h as u32, rgb.as_flattened()).map_err(|e| e.to_string())?;
        println!("{}: {} marks", path.display(), rendered.marks.len());
    }
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(dir), Some(out), Some(level)) = (args.first(), args.get(1), args.get(2).and_then(|l| l.parse().ok()))
    else {
        eprintln!("usage: mark_views VIEWS_DIR OUT LEVEL [FILL_OPACITY]");
        return ExitCode::from(2);
    };
    let fill = args.get(3).and_then(|f| f.parse().ok()).unwrap_or(0.0);
    match run(Path::new(dir), Path::new(out), level, fill) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
    }
}
