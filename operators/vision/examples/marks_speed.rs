//! Speed of the Set-of-Mark renderer and of the weight-free segmenter (a benchmark that prints
//! numbers, not a timed test):
//! - marks: 100 masks (seeded ellipses, overlapping, so run-coded) on a 1920×1080 image, eq. 3.18
//!   (edges and labels) and with a 50 % fill under them (what supervision's MaskAnnotator adds);
//! - segmentation: each level alone on a 640×480 view, and all six in one pass.
//!
//! `--write PARAMS.json` writes the masks' ellipses and the timings, so that
//! `tools/supervision_anchor/bench.py` draws the same masks with supervision and prints both
//! side by side; `tools/supervision_anchor/run.sh` does both.
//!
//!   cargo run --release -p cellflow-vision --example marks_speed -- [--views DIR] [--write PARAMS.json]
//!
//! DIR is a `sim_views` folder (its `top-down` view is segmented); without it a synthetic
//! 640×480 scene of boxes is.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use cellflow_schemas::{MaskProps, MaskSetBuilder, MaskSetView};
use cellflow_vision::marks::{MarkRenderer, RenderOptions};
use cellflow_vision::segmentation::{LEVELS, RgbdImage, SegmentParams, segment};

const MASKS: usize = 100;
const WIDTH: usize = 1920;
const HEIGHT: usize = 1080;
const RENDER_RUNS: usize = 50;
const SEGMENT_RUNS: usize = 5;

/// A small deterministic generator (SplitMix64), so Python can be handed the same ellipses.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// `[cx, cy, rx, ry]` of each mask; a pixel (x, y) is inside when
/// `((x - cx) / rx)² + ((y - cy) / ry)² <= 1`.
fn ellipses() -> Vec<[f64; 4]> {
    let mut rng = SplitMix(2024);
    (0..MASKS)
        .map(|_| {
            let (rx, ry) = (15.0 + 160.0 * rng.next(), 15.0 + 160.0 * rng.next());
            [rng.next() * WIDTH as f64, rng.next() * HEIGHT as f64, rx, ry]
        })
        .map(|e| e.map(|v| (v * 100.0).round() / 100.0))
        .collect()
}

/// The test picture: a gradient (also made by the Python side, pixel for pixel).
fn picture() -> Vec<[u8; 3]> {
    (0..WIDTH * HEIGHT)
        .map(|i| {
            let (x, y) = (i % WIDTH, i / WIDTH);
            [(x * 255 / WIDTH) as u8, (y * 255 / HEIGHT) as u8, ((x + y) % 256) as u8]
        })
        .collect()
}

fn ellipse_runs(e: [f64; 4]) -> Vec<[u32; 2]> {
    let [cx, cy, rx, ry] = e;
    let mut runs = Vec::new();
    for y in 0..HEIGHT {
        let dy = (y as f64 - cy) / ry;
        if dy.abs() > 1.0 {
            continue;
        }
        let half = rx * (1.0 - dy * dy).sqrt();
        let x0 = (cx - half).ceil().max(0.0) as usize;
        let x1 = ((cx + half).floor() as i64).min(WIDTH as i64 - 1);
        if x1 < x0 as i64 {
            continue;
        }
        // Exactly the pixels the inequality admits (the ceil/floor bounds can be off by one).
        let inside = |x: usize| ((x as f64 - cx) / rx).powi(2) + dy * dy <= 1.0;
        let (mut a, mut b) = (x0, x1 as usize);
        while a <= b && !inside(a) {
            a += 1;
        }
        while b > a && !inside(b) {
            b -= 1;
        }
        if a <= b && inside(a) {
            runs.push([(y * WIDTH + a) as u32, (b - a + 1) as u32]);
        }
    }
    runs
}

fn stats(mut ms: Vec<f64>) -> (f64, f64, f64) {
    ms.sort_by(f64::total_cmp);
    let q = |p: f64| ms[((ms.len() - 1) as f64 * p).round() as usize];
    (q(0.5), q(0.1), q(0.9))
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

/// Width, height, colour and depth (m) of the view to segment.
type View = (usize, usize, Vec<[u8; 3]>, Option<Vec<f32>>);

fn segmentation_view(views: Option<&PathBuf>) -> Result<View, String> {
    if let Some(dir) = views {
        let colour = cellflow_formats::png::read_rgb8(&dir.join("top-down/colour.png")).map_err(|e| e.to_string())?;
        let depth =
            cellflow_formats::png::read_gray16(&dir.join("top-down/depth.png"), false).map_err(|e| e.to_string())?;
        let rgb = colour.pixels.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let depth = depth.pixels.iter().map(|&d| d as f32 / 5000.0).collect();
        return Ok((colour.width as usize, colour.height as usize, rgb, Some(depth)));
    }
    let (w, h) = (640, 480);
    let mut rgb = vec![[150u8, 150, 140]; w * h];
    let mut depth = vec![3.0f32; w * h];
    let mut rng = SplitMix(7);
    for _ in 0..30 {
        let (x0, y0) = ((rng.next() * 600.0) as usize, (rng.next() * 440.0) as usize);
        let (bw, bh) = (10 + (rng.next() * 120.0) as usize, 10 + (rng.next() * 120.0) as usize);
        let c = [(rng.next() * 255.0) as u8, (rng.next() * 255.0) as u8, (rng.next() * 255.0) as u8];
        let z = 1.5 + rng.next() as f32;
        for y in y0..(y0 + bh).min(h) {
            for x in x0..(x0 + bw).min(w) {
                rgb[y * w + x] = c;
                depth[y * w + x] = z;
            }
        }
    }
    for (i, p) in rgb.iter_mut().enumerate() {
        let n = ((i * 2654435761) >> 13) % 21;
        *p = p.map(|c| c.saturating_add(n as u8).saturating_sub(10));
    }
    Ok((w, h, rgb, Some(depth)))
}

fn run() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let (mut views, mut write) = (None, None);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--views" => views = Some(PathBuf::from(args.next().ok_or("--views DIR")?)),
            "--write" => write = Some(PathBuf::from(args.next().ok_or("--write FILE")?)),
            other => return Err(format!("unknown argument {other}")),
        }
    }
    let load_before = load_average();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    // Marks.
    let shapes = ellipses();
    let mut builder = MaskSetBuilder::new(WIDTH as u32, HEIGHT as u32);
    for e in &shapes {
        builder.push_runs(ellipse_runs(*e), MaskProps::default());
    }
    let msg = builder.build().map_err(|e| e.to_string())?;
    let view = MaskSetView::parse(&msg).map_err(|e| e.to_string())?;
    let base = picture();
    let mut renderer = MarkRenderer::new();
    let mut timings = Vec::new();
    for (name, options) in [
        ("edges + labels (eq. 3.18)", RenderOptions::default()),
        ("fill 0.5 + edges + labels", RenderOptions { fill_opacity: 0.5, ..RenderOptions::default() }),
    ] {
        let mut ms = Vec::with_capacity(RENDER_RUNS);
        for run in 0..RENDER_RUNS + 3 {
            let mut image = base.clone();
            let started = Instant::now();
            let rendered =
                renderer.render(&mut image, WIDTH, HEIGHT, &view, &[], &options).map_err(|e| e.to_string())?;
            let t = started.elapsed().as_secs_f64() * 1e3;
            assert_eq!(rendered.marks.len(), MASKS);
            if run >= 3 {
                ms.push(t);
            }
        }
        let (median, p10, p90) = stats(ms);
        println!(
            "marks  {MASKS} masks on {WIDTH}x{HEIGHT}, {name}: median {median:.2} ms (p10 {p10:.2}, p90 {p90:.2}), {RENDER_RUNS} runs"
        );
        timings.push((name, median));
    }
    // Segmentation.
    let (w, h, rgb, depth) = segmentation_view(views.as_ref())?;
    let image = RgbdImage { width: w, height: h, rgb: &rgb, depth_m: depth.as_deref(), intrinsics: None };
    let params = SegmentParams::default();
    let mut level_ms = Vec::new();
    for level in LEVELS {
        let mut ms = Vec::new();
        let mut regions = 0;
        for _ in 0..SEGMENT_RUNS {
            let started = Instant::now();
            let hierarchy = segment(&image, &params, &[level]).map_err(|e| e.to_string())?;
            ms.push(started.elapsed().as_secs_f64() * 1e3);
            regions = hierarchy.levels[0].region_count();
        }
        let (median, p10, p90) = stats(ms);
        println!(
            "segment {w}x{h} level {level} alone: median {median:.1} ms (p10 {p10:.1}, p90 {p90:.1}), {regions} regions"
        );
        level_ms.push(median);
    }
    let all: Vec<u8> = LEVELS.collect();
    let mut ms = Vec::new();
    for _ in 0..SEGMENT_RUNS {
        let started = Instant::now();
        segment(&image, &params, &all).map_err(|e| e.to_string())?;
        ms.push(started.elapsed().as_secs_f64() * 1e3);
    }
    let (median, _, _) = stats(ms);
    println!("segment {w}x{h} all six levels in one pass: median {median:.1} ms ({:.1} ms per level)", median / 6.0);
    // One frame as the ch3 graphs process it: segment at level 4, then mark that level (masks
    // from the label image, eqs. 3.15-3.18 on the 640x480 view).
    let mut ms = Vec::new();
    let mut marks = 0;
    for _ in 0..SEGMENT_RUNS {
        let started = Instant::now();
        let hierarchy = segment(&image, &params, &[4]).map_err(|e| e.to_string())?;
        let mut builder = MaskSetBuilder::new(w as u32, h as u32);
        cellflow_vision::segmentation::postprocess::level_masks(&hierarchy.levels[0], &mut builder)
            .map_err(|e| e.to_string())?;
        let msg = builder.build().map_err(|e| e.to_string())?;
        let masks = MaskSetView::parse(&msg).map_err(|e| e.to_string())?;
        let mut pixels = rgb.clone();
        let rendered =
            renderer.render(&mut pixels, w, h, &masks, &[], &RenderOptions::default()).map_err(|e| e.to_string())?;
        ms.push(started.elapsed().as_secs_f64() * 1e3);
        marks = rendered.marks.len();
    }
    let (median, p10, p90) = stats(ms);
    println!(
        "one frame {w}x{h}, segment level 4 + marks: median {median:.1} ms (p10 {p10:.1}, p90 {p90:.1}), {marks} marks"
    );
    let load_after = load_average();
    println!("load average (1, 5, 15 min) before {load_before}, after {load_after}; {cores} cores");
    if let Some(path) = write {
        let json = serde_json::json!({
            "width": WIDTH,
            "height": HEIGHT,
            "ellipses": shapes,
            "runs": RENDER_RUNS,
            "cellflow_ms": { "edges_labels": timings[0].1, "fill_edges_labels": timings[1].1 },
            "load_before": load_before,
            "load_after": load_after,
        });
        std::fs::write(&path, serde_json::to_string_pretty(&json).expect("plain data")).map_err(|e| e.to_string())?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
    }
}
