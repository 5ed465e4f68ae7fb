//! Integration time per 640×480 frame, memory per voxel and mesh accuracy, on a synthetic room
//! or on any TUM-layout sequence (so Open3D can be timed on the very same frames).
//!
//! ```text
//! cargo run --release -p cellflow-recon --example tsdf_bench -- [OPTIONS]
//!   --threads N        rayon threads (default 1)
//!   --frames N         synthetic room frames (default 30)
//!   --voxel M          voxel edge in metres; repeatable (default 0.01 and 3/512)
//!   --no-labels        integrate without label images
//!   --write-tum DIR    write the synthetic room as a TUM sequence (depth16, 5000/m) and exit
//!   --tum DIR          integrate this TUM sequence (groundtruth.txt poses, intrinsics.json,
//!                      depth16 at 5000/m, labels/ when present) instead of the room
//!   --json             one JSON object per voxel size instead of the Markdown table
//! ```
//!
//! The room (4 × 4 × 2.6 m, with boxes and cylinders) is ray-cast by `camera::sim` (through
//! `cellflow-test-support`) from a camera turning on a circle at TUM intrinsics; depth, colour
//! and labels are exact (ground-truth poses, no noise). For the room, mesh accuracy /
//! completeness against the true surfaces is printed too.

#[path = "../tests/common/mod.rs"]
mod common;

use std::path::{Path, PathBuf};
use std::time::Instant;

use cellflow_formats::intrinsics::read_intrinsics_json;
use cellflow_formats::tum::{TumFrameData, TumOptions, TumSequence, TumWriter};
use cellflow_recon::{ColourPixels, DepthPixels, Observation, TsdfOptions, write_ply};
use cellflow_schemas::Intrinsics;
use cellflow_test_support::{Solid, TestScene, Texture, View, look_at};
use common::{VertexGrid, vertex};
use nalgebra::{Isometry3, Point3, Vector3};

/// TUM depth units per metre.
const TUM_DEPTH_SCALE: f64 = 5000.0;

fn room() -> TestScene {
    let slab = |min: [f64; 3], max: [f64; 3]| Solid::Box { min, max };
    let cylinder = |centre: [f64; 2], radius: f64, z: [f64; 2]| Solid::Cylinder { centre, radius, z };
    TestScene::new(Intrinsics::TUM_DEFAULT)
        .object("floor", 1, [150, 150, 150], Texture::Checker, &[slab([0.0, 0.0, -0.1], [4.0, 4.0, 0.0])])
        .object("ceiling", 2, [230, 230, 230], Texture::Noise, &[slab([0.0, 0.0, 2.6], [4.0, 4.0, 2.7])])
        .object(
            "walls x",
            3,
            [200, 180, 160],
            Texture::Stripes,
            &[slab([-0.1, 0.0, 0.0], [0.0, 4.0, 2.6]), slab([4.0, 0.0, 0.0], [4.1, 4.0, 2.6])],
        )
        .object(
            "walls y",
            3,
            [180, 200, 160],
            Texture::Stripes,
            &[slab([0.0, -0.1, 0.0], [4.0, 0.0, 2.6]), slab([0.0, 4.0, 0.0], [4.0, 4.1, 2.6])],
        )
        .object("low box", 10, [120, 60, 30], Texture::Noise, &[slab([0.3, 0.3, 0.0], [1.5, 1.0, 0.9])])
        .object("tall box", 11, [40, 90, 160], Texture::Noise, &[slab([3.2, 0.5, 0.0], [3.8, 2.5, 1.8])])
        .object("table", 12, [160, 120, 40], Texture::Noise, &[slab([1.0, 3.0, 0.0], [2.0, 3.6, 0.75])])
        .object("drum on the low box", 13, [200, 30, 30], Texture::Noise, &[cylinder([0.9, 0.65], 0.25, [0.9, 1.4])])
        .object("drum", 14, [30, 160, 60], Texture::Noise, &[cylinder([2.6, 3.2], 0.4, [0.0, 0.8])])
}

struct Args {
    threads: usize,
    frames: usize,
    voxels: Vec<f64>,
    labels: bool,
    write_tum: Option<PathBuf>,
    tum: Option<PathBuf>,
    json: bool,
}

fn parse_args() -> Result<Args, String> {
    let mut a =
        Args { threads: 1, frames: 30, voxels: Vec::new(), labels: true, write_tum: None, tum: None, json: false };
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut value = |name: &str| args.next().ok_or(format!("{name} needs a value"));
        match arg.as_str() {
            "--threads" => a.threads = value("--threads")?.parse().map_err(|e| format!("--threads: {e}"))?,
            "--frames" => a.frames = value("--frames")?.parse().map_err(|e| format!("--frames: {e}"))?,
            "--voxel" => a.voxels.push(value("--voxel")?.parse().map_err(|e| format!("--voxel: {e}"))?),
            "--no-labels" => a.labels = false,
            "--write-tum" => a.write_tum = Some(value("--write-tum")?.into()),
            "--tum" => a.tum = Some(value("--tum")?.into()),
            "--json" => a.json = true,
            other => return Err(format!("unknown argument {other}")),
        }
    }
    if a.voxels.is_empty() {
        a.voxels = vec![0.01, 3.0 / 512.0];
    }
    Ok(a)
}

/// Frames to integrate, owning their pixels, in the form the sequence gives them.
struct Frame {
    intrinsics: Intrinsics,
    world_from_camera: Isometry3<f64>,
    depth: Depth,
    colour: Vec<[u8; 3]>,
    labels: Option<Vec<u16>>,
}

enum Depth {
    Metres(Vec<f32>),
    Tum(Vec<u16>),
}

impl Frame {
    fn observation(&self, labels: bool) -> Observation<'_> {
        Observation {
            intrinsics: self.intrinsics,
            world_from_camera: self.world_from_camera,
            depth: match &self.depth {
                Depth::Metres(d) => DepthPixels::Metres(d),
                Depth::Tum(d) => DepthPixels::Units { pixels: d, units_per_metre: TUM_DEPTH_SCALE },
            },
            colour: Some(ColourPixels::Rgb8(&self.colour)),
            labels: if labels { self.labels.as_deref() } else { None },
        }
    }
}

fn room_poses(frames: usize) -> Vec<Isometry3<f64>> {
    let centre = Point3::new(2.0, 2.0, 1.3);
    (0..frames)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / frames as f64;
            let eye = centre + Vector3::new(0.4 * a.cos(), 0.4 * a.sin(), 0.1 * (3.0 * a).sin());
            look_at(eye, eye + Vector3::new(a.cos(), a.sin(), -0.35))
        })
        .collect()
}

fn write_tum(frames: &[View], dir: &Path) -> Result<(), String> {
    let mut writer = TumWriter::create(dir).map_err(|e| e.to_string())?;
    for (i, f) in frames.iter().enumerate() {
        let k = f.intrinsics;
        let depth: Vec<u16> =
            f.depth
                .iter()
                .map(|&d| {
                    if d > 0.0 && d.is_finite() { (d as f64 * TUM_DEPTH_SCALE).round().min(65535.0) as u16 } else { 0 }
                })
                .collect();
        let stamp = 1_000_000_000 + i as u64 * 33_333_333;
        writer
            .write_frame(&TumFrameData {
                rgb_stamp_ns: stamp,
                depth_stamp_ns: stamp,
                width: k.width,
                height: k.height,
                colour: bytemuck::cast_slice(&f.colour),
                depth: &depth,
                labels: Some(&f.labels),
                world_from_camera: Some(f.world_from_camera),
            })
            .map_err(|e| e.to_string())?;
        if i == 0 {
            writer.write_intrinsics(&k).map_err(|e| e.to_string())?;
        }
    }
    writer.finish().map_err(|e| e.to_string())?;
    Ok(())
}

fn read_tum(dir: &Path) -> Result<Vec<Frame>, String> {
    let sequence = TumSequence::open(dir, &TumOptions::default()).map_err(|e| e.to_string())?;
    let file = sequence.intrinsics_file().ok_or(format!("{}: no intrinsics.json", dir.display()))?;
    let intrinsics = read_intrinsics_json(&file).map_err(|e| e.to_string())?;
    let mut frames = Vec::new();
    for frame in sequence.frames() {
        let Some(pose) = frame.world_from_camera else {
            eprintln!("{}: no ground-truth pose, skipped", frame.rgb.display());
            continue;
        };
        let images =
            TumSequence::read_images(frame, Some((intrinsics.width, intrinsics.height))).map_err(|e| e.to_string())?;
        frames.push(Frame {
            intrinsics,
            world_from_camera: pose,
            depth: Depth::Tum(images.depth),
            colour: bytemuck::cast_slice(&images.colour).to_vec(),
            labels: images.labels,
        });
    }
    Ok(frames)
}

/// CPU seconds (user + system) this process has used: on a loaded machine a steadier measure
/// than wall time (10 ms resolution, so used over many frames).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let after = stat.rsplit_once(')').map_or("", |(_, rest)| rest);
    let fields: Vec<&str> = after.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

fn peak_rss_kb() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let line = status.lines().find(|l| l.starts_with("VmHWM")).unwrap_or("");
    line.split_whitespace().nth(1).and_then(|v| v.parse().ok()).unwrap_or(0)
}

fn main() -> std::process::ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("tsdf_bench: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(args.threads).build().expect("a thread pool");
    let threads = pool.current_num_threads();

    let scene = room();
    let (frames, rendered) = match &args.tum {
        Some(dir) => match read_tum(dir) {
            Ok(frames) => (frames, Vec::new()),
            Err(e) => {
                eprintln!("tsdf_bench: {e}");
                return std::process::ExitCode::FAILURE;
            }
        },
        None => {
            let t = Instant::now();
            let rendered: Vec<View> = room_poses(args.frames).iter().map(|p| scene.render(p)).collect();
            eprintln!("rendered {} frames of 640x480 in {:.1} s", args.frames, t.elapsed().as_secs_f64());
            if let Some(dir) = &args.write_tum {
                if let Err(e) = write_tum(&rendered, dir) {
                    eprintln!("tsdf_bench: {e}");
                    return std::process::ExitCode::FAILURE;
                }
                eprintln!("wrote {}", dir.display());
                return std::process::ExitCode::SUCCESS;
            }
            let frames = rendered
                .iter()
                .map(|f| Frame {
                    intrinsics: f.intrinsics,
                    world_from_camera: f.world_from_camera,
                    depth: Depth::Metres(f.depth.clone()),
                    colour: f.colour.clone(),
                    labels: Some(f.labels.clone()),
                })
                .collect();
            (frames, rendered)
        }
    };
    let surface: Vec<Point3<f64>> = rendered.iter().flat_map(|f| f.surface_points(7, 10, 2.9)).collect();
    let rss_before_kb = peak_rss_kb();

    let source = args.tum.as_ref().map_or("synthetic room".to_string(), |d| d.display().to_string());
    if !args.json {
        println!(
            "{source}: threads {threads}, frames {}, truncation 0.04 m, depth 0.3-3 m, labels {}",
            frames.len(),
            args.labels
        );
        println!(
            "| voxel (m) | integrate ms/frame (mean) | median | max | blocks | voxels | B/voxel | heap MB | mesh s | triangles | accuracy mm (mean / p99) | completeness mm (mean) |"
        );
        println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    }
    for &voxel in &args.voxels {
        let mut tsdf =
            TsdfOptions::new().voxel_size(voxel).truncation(0.04).depth_range(0.3, 3.0).build().expect("options");
        let (mut times, mut blocks_touched) = (Vec::new(), 0);
        let cpu_before = cpu_seconds();
        pool.install(|| {
            for frame in &frames {
                let t = Instant::now();
                match tsdf.integrate(&frame.observation(args.labels)) {
                    Ok(stats) => blocks_touched += stats.blocks_touched,
                    Err(e) => eprintln!("frame skipped: {e}"),
                }
                times.push(t.elapsed().as_secs_f64() * 1000.0);
            }
        });
        let cpu_ms = (cpu_seconds() - cpu_before) * 1000.0 / times.len().max(1) as f64;
        let mean = times.iter().sum::<f64>() / times.len().max(1) as f64;
        let max = times.iter().cloned().fold(0.0, f64::max);
        let mut sorted = times.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted.get(sorted.len() / 2).copied().unwrap_or(f64::NAN);
        // Open3D's `extract_voxel_point_cloud` criterion, so the counts compare.
        let near_surface = tsdf.voxels().filter(|(_, v)| v.weight > 0 && v.tsdf.abs() < 0.98).count();
        // Voxels visited by the kernel, and of those the updates made (the sum of weights).
        let visits = blocks_touched * cellflow_recon::BLOCK_VOXELS;
        let updates: u64 = tsdf.voxels().map(|(_, v)| v.weight as u64).sum();
        // Order-independent digest of every voxel's bits, to check that a kernel change leaves
        // the volume bit-identical.
        let digest = tsdf.voxels().fold(0u64, |acc, (index, v)| {
            let label = v.label().map_or(u32::MAX, u32::from);
            let words = [index[0] as u32, index[1] as u32, index[2] as u32, v.tsdf.to_bits(), v.weight as u32, label];
            let mut h = 0xcbf2_9ce4_8422_2325u64;
            for b in words.iter().flat_map(|w| w.to_le_bytes()).chain(v.colour) {
                h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
            }
            acc.wrapping_add(h)
        });
        if args.json {
            println!(
                "{{\"tool\": \"cellflow\", \"voxel\": {voxel}, \"threads\": {threads}, \"frames\": {}, \"ms_per_frame\": {mean:.3}, \"cpu_ms_per_frame\": {cpu_ms:.1}, \"ms_median\": {median:.3}, \"ms_max\": {max:.3}, \"blocks\": {}, \"voxels\": {}, \"near_surface_voxels\": {near_surface}, \"voxel_visits\": {visits}, \"voxel_updates\": {updates}, \"digest\": \"{digest:016x}\", \"heap_bytes\": {}, \"bytes_per_voxel\": {:.3}, \"peak_rss_kb\": {}, \"rss_before_kb\": {rss_before_kb}}}",
                frames.len(),
                tsdf.block_count(),
                tsdf.voxel_count(),
                tsdf.memory_bytes(),
                tsdf.bytes_per_voxel(),
                peak_rss_kb(),
            );
            continue;
        }
        let t = Instant::now();
        let mesh = pool.install(|| tsdf.extract_mesh());
        let mesh_s = t.elapsed().as_secs_f64();
        let (mut accuracy, mut p99, mut completeness) = (f64::NAN, f64::NAN, f64::NAN);
        if !rendered.is_empty() {
            let mut errors: Vec<f64> =
                mesh.vertices.iter().map(|v| scene.signed_distance(&vertex(v)).abs() * 1000.0).collect();
            errors.sort_by(f64::total_cmp);
            accuracy = errors.iter().sum::<f64>() / errors.len().max(1) as f64;
            p99 = errors.get(errors.len() * 99 / 100).copied().unwrap_or(f64::NAN);
            let grid = VertexGrid::new(&mesh, voxel);
            completeness =
                surface.iter().map(|p| grid.distance(p).min(voxel) * 1000.0).sum::<f64>() / surface.len().max(1) as f64;
        }
        println!(
            "| {voxel:.5} | {mean:.1} | {median:.1} | {max:.1} | {} | {} | {:.2} | {:.0} | {mesh_s:.2} | {} | {accuracy:.2} / {p99:.2} | {completeness:.2} |",
            tsdf.block_count(),
            tsdf.voxel_count(),
            tsdf.bytes_per_voxel(),
            tsdf.memory_bytes() as f64 / 1e6,
            mesh.triangle_count(),
        );
        if let Ok(dir) = std::env::var("TSDF_BENCH_PLY_DIR") {
            let path = std::path::Path::new(&dir).join(format!("room_{:.0}mm.ply", voxel * 1000.0));
            if let Err(e) = write_ply(&mesh, &path) {
                eprintln!("{e}");
            }
        }
    }
    if !args.json {
        println!("peak RSS {} kB (before integrating: {rss_before_kb} kB)", peak_rss_kb());
    }
    std::process::ExitCode::SUCCESS
}
