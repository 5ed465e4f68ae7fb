//! Voxel values against Open3D 0.19's legacy `UniformTSDFVolume` on the same frames.
//!
//! The fixture in `tests/fixtures/open3d_uniform/` is **Open3D's output**, written by
//! `tools/open3d_tsdf/make_uniform_fixture.py` (run it with the Open3D 0.19 venv to regenerate;
//! CI does not need Open3D): three 64 × 48 float-depth + RGB frames, their poses, and the
//! tsdf / weight / colour of every voxel of a 24³ volume (`extract_volume_tsdf`,
//! `extract_volume_color`). This test integrates the same frames with [`Tsdf`] in the same
//! convention (same origin, voxel, truncation, depth_max = Open3D's `depth_trunc`, no depth
//! minimum) and compares every voxel.
//!
//! A dense volume visits every voxel in every frame; the sparse one only visits allocated
//! blocks. To compare the whole cube, the test allocates every block of the cube first (by
//! writing an unobserved voxel) and integrates with `update_all_blocks`; a second volume,
//! allocated on demand as in production, must agree on every voxel it holds and hold every
//! voxel Open3D saw inside the truncation band.
//!
//! Result: the same observed voxels, equal weights, colours within one level (ours is `u8`),
//! and tsdf within 1e-5 except for 38 of 9 868 voxels (up to 1.35e-5). Those are Open3D's own
//! f32 rounding: `UniformTSDFVolume` transforms the first voxel of each z column in f32 and
//! then adds one f32 step per voxel, so its camera-frame z drifts by a few ulps along the
//! column; ours starts each 8³ block from an f64 transform. Against an f64 evaluation of the
//! same formula ours is within 2.3e-6 everywhere and Open3D's within 1.4e-5; the test accepts a
//! difference above 1e-5 only where that evaluation attributes it to Open3D (and at most 1 %).

use std::path::{Path, PathBuf};

use cellflow_recon::{ColourPixels, DepthPixels, Observation, Tsdf, TsdfOptions, Voxel};
use cellflow_schemas::Intrinsics;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};

struct Fixture {
    intrinsics: Intrinsics,
    resolution: usize,
    voxel: f64,
    truncation: f64,
    depth_max: f64,
    origin: [f64; 3],
    frames: Vec<(Vec<f32>, Vec<[u8; 3]>, Isometry3<f64>)>,
    /// Open3D's per-voxel values, index x·res² + y·res + z.
    tsdf: Vec<f32>,
    weight: Vec<f32>,
    colour: Vec<[f32; 3]>,
}

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/open3d_uniform")
}

fn f32s(name: &str) -> Vec<f32> {
    let bytes = std::fs::read(dir().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
}

fn load() -> Fixture {
    let text = std::fs::read_to_string(dir().join("fixture.json")).unwrap();
    let meta: serde_json::Value = serde_json::from_str(&text).unwrap();
    let num = |k: &str| meta[k].as_f64().unwrap_or_else(|| panic!("fixture.json: {k}"));
    let intrinsics = Intrinsics {
        width: num("width") as u32,
        height: num("height") as u32,
        fx: num("fx"),
        fy: num("fy"),
        cx: num("cx"),
        cy: num("cy"),
    };
    let origin: Vec<f64> = meta["origin"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let frames = meta["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let depth = f32s(f["depth"].as_str().unwrap());
            let colour = std::fs::read(dir().join(f["colour"].as_str().unwrap())).unwrap();
            let colour: Vec<[u8; 3]> = colour.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
            let m: Vec<f64> = f["world_from_camera"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            let rotation =
                Rotation3::from_matrix_unchecked(Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]));
            let pose = Isometry3::from_parts(
                Translation3::new(m[3], m[7], m[11]),
                UnitQuaternion::from_rotation_matrix(&rotation),
            );
            (depth, colour, pose)
        })
        .collect();
    let colour = f32s("colour.f32").chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    Fixture {
        intrinsics,
        resolution: num("resolution") as usize,
        voxel: num("voxel_length"),
        truncation: num("sdf_trunc"),
        depth_max: num("depth_trunc"),
        origin: [origin[0], origin[1], origin[2]],
        frames,
        tsdf: f32s("tsdf.f32"),
        weight: f32s("weight.f32"),
        colour,
    }
}

fn volume(f: &Fixture, whole_cube: bool) -> Tsdf {
    let mut tsdf = TsdfOptions::new()
        .voxel_size(f.voxel)
        .truncation(f.truncation)
        .depth_range(0.0, f.depth_max)
        .origin(f.origin)
        .update_all_blocks(whole_cube)
        .build()
        .unwrap();
    if whole_cube {
        let unobserved = Voxel { tsdf: 0.0, weight: 0, colour: [0; 3], votes: cellflow_recon::LabelVotes::EMPTY };
        for x in (0..f.resolution).step_by(8) {
            for y in (0..f.resolution).step_by(8) {
                for z in (0..f.resolution).step_by(8) {
                    tsdf.write_voxel([x as i32, y as i32, z as i32], unobserved).unwrap();
                }
            }
        }
    }
    for (depth, colour, pose) in &f.frames {
        let observation = Observation {
            intrinsics: f.intrinsics,
            world_from_camera: *pose,
            depth: DepthPixels::Metres(depth),
            colour: Some(ColourPixels::Rgb8(colour)),
            labels: None,
        };
        tsdf.integrate(&observation).unwrap();
    }
    tsdf
}

/// Largest |tsdf| difference from Open3D (normalised tsdf; × 0.04 m truncation = 0.4 µm).
const TOLERANCE: f32 = 1e-5;

/// The module-doc formula of `tsdf.rs` (Open3D's) evaluated in f64 on the fixture's f32 depth:
/// the value both implementations approximate in f32.
fn exact_tsdf(f: &Fixture, tsdf: &Tsdf, index: [usize; 3]) -> f64 {
    let k = f.intrinsics;
    let centre = tsdf.voxel_centre(index.map(|i| i as i32));
    let (mut sum, mut weight) = (0.0, 0.0);
    for (depth, _, pose) in &f.frames {
        let p = pose.inverse() * centre;
        if p.z <= 0.0 {
            continue;
        }
        let (u_f, v_f) = (p.x * k.fx / p.z + k.cx + 0.5, p.y * k.fy / p.z + k.cy + 0.5);
        if !(u_f >= 1e-4 && u_f < k.width as f64 - 1e-4 && v_f >= 1e-4 && v_f < k.height as f64 - 1e-4) {
            continue;
        }
        let (u, v) = (u_f as usize, v_f as usize);
        let d = depth[v * k.width as usize + u] as f64;
        if d <= 0.0 || d >= f.depth_max {
            continue;
        }
        let (x, y) = ((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy);
        let sdf = (d - p.z) * (x * x + y * y + 1.0).sqrt();
        if sdf > -f.truncation {
            sum += (sdf / f.truncation).min(1.0);
            weight += 1.0;
        }
    }
    sum / weight
}

/// Open3D's voxel (x, y, z) as (tsdf, weight, colour).
fn open3d_voxel(f: &Fixture, [x, y, z]: [usize; 3]) -> (f32, f32, [f32; 3]) {
    let i = (x * f.resolution + y) * f.resolution + z;
    (f.tsdf[i], f.weight[i], f.colour[i])
}

#[test]
fn every_voxel_equals_open3d_uniform_tsdf_volume() {
    let f = load();
    assert_eq!(f.tsdf.len(), f.resolution.pow(3));
    let tsdf = volume(&f, true);
    let n = f.resolution;
    let (mut observed, mut tsdf_differ, mut weight_differ, mut colour_differ) = (0, 0, 0, 0);
    let mut open3d_rounding = 0;
    let mut worst = 0.0f32;
    for x in 0..n {
        for y in 0..n {
            for z in 0..n {
                let (t, w, c) = open3d_voxel(&f, [x, y, z]);
                let ours = tsdf.voxel([x as i32, y as i32, z as i32]).expect("the whole cube is allocated");
                if w > 0.0 {
                    observed += 1;
                }
                if ours.weight as f32 != w {
                    weight_differ += 1;
                    continue;
                }
                if w == 0.0 {
                    continue;
                }
                let error = (ours.tsdf - t).abs();
                worst = worst.max(error);
                if error > TOLERANCE {
                    // Open3D's own f32 rounding: its point accumulates one f32 step per voxel
                    // along a 24-voxel column. Accepted only where an f64 evaluation of the
                    // same formula puts ours within half the tolerance and Open3D's beyond it.
                    let exact = exact_tsdf(&f, &tsdf, [x, y, z]);
                    let explained = (ours.tsdf as f64 - exact).abs() <= TOLERANCE as f64 / 2.0
                        && (t as f64 - exact).abs() > TOLERANCE as f64 / 2.0
                        && error <= 3.0 * TOLERANCE;
                    if explained { open3d_rounding += 1 } else { tsdf_differ += 1 }
                }
                // Open3D keeps colour as f32; ours is rounded to u8 after every update, so
                // the running average may drift by up to one level from Open3D's.
                if (0..3).any(|i| (ours.colour[i] as f32 - c[i]).abs() > 1.0) {
                    colour_differ += 1;
                }
            }
        }
    }
    eprintln!(
        "{observed} voxels observed by Open3D; {weight_differ} weights differ, {tsdf_differ} tsdf differ by > 1e-5 \
         and {open3d_rounding} more by Open3D's f32 rounding (largest difference {worst:e}), {colour_differ} colours \
         differ by > 1"
    );
    assert!(observed > 5000, "the fixture observes only {observed} voxels");
    assert_eq!(weight_differ, 0, "weights (and so the set of observed voxels) differ from Open3D's");
    assert_eq!(tsdf_differ, 0, "tsdf differs from Open3D's by more than 1e-5");
    assert!(open3d_rounding * 100 <= observed, "{open3d_rounding} voxels off by Open3D's rounding: more than 1 %");
    assert_eq!(colour_differ, 0, "colour differs from Open3D's by more than one level");
}

#[test]
fn on_demand_blocks_hold_every_band_voxel_with_open3d_values() {
    let f = load();
    let tsdf = volume(&f, false);
    let n = f.resolution;
    let (mut band, mut compared) = (0, 0);
    for x in 0..n {
        for y in 0..n {
            for z in 0..n {
                let (t, w, _) = open3d_voxel(&f, [x, y, z]);
                let ours = tsdf.voxel([x as i32, y as i32, z as i32]);
                if w > 0.0 && t < 1.0 {
                    band += 1;
                    assert!(ours.is_some(), "band voxel {:?} (Open3D tsdf {t}) not allocated", [x, y, z]);
                }
                // A block allocated late misses the frames before it (free-space updates,
                // tsdf = 1), so only voxels that saw the same observations compare exactly:
                // ours are a subset of Open3D's, so those with equal weight.
                if let Some(ours) = ours
                    && ours.weight > 0
                    && ours.weight as f32 == w
                {
                    compared += 1;
                    let exact = exact_tsdf(&f, &tsdf, [x, y, z]);
                    assert!(
                        (ours.tsdf - t).abs() <= TOLERANCE
                            || (ours.tsdf as f64 - exact).abs() <= TOLERANCE as f64 / 2.0,
                        "voxel {:?}: ours {} Open3D {t}",
                        [x, y, z],
                        ours.tsdf
                    );
                }
            }
        }
    }
    eprintln!("{band} band voxels, {compared} voxels compared");
    assert!(band > 1000);
}
