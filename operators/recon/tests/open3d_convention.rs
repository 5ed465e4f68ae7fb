//! The documented integration formula (Open3D legacy `UniformTSDFVolume`), re-implemented
//! densely and independently here, against the sparse volume voxel by voxel.

mod common;

use cellflow_recon::TsdfOptions;
use cellflow_test_support::look_at;
use cellflow_test_support::table_top::{SMALL_CAMERA, table_top};
use common::observation;
use nalgebra::{Point3, Vector3};

const VOXEL: f64 = 0.01;
const TRUNCATION: f64 = 0.04;
const N: usize = 32;
const ORIGIN: [f64; 3] = [1.0, -0.2, 0.0];

#[derive(Clone, Copy, Default)]
struct Reference {
    tsdf: f32,
    weight: f32,
}

#[test]
fn sparse_voxels_equal_a_dense_uniform_volume_with_the_same_convention() {
    let scene = table_top();
    let poses: Vec<_> = [(-0.5, -0.4, 0.7), (-0.6, 0.1, 0.6), (-0.3, 0.5, 0.8)]
        .iter()
        .map(|&(x, y, z)| look_at(Point3::new(1.2 + x, 0.0 + y, z), Point3::new(1.16, -0.04, 0.16)))
        .collect();
    let mut tsdf = TsdfOptions::new()
        .voxel_size(VOXEL)
        .truncation(TRUNCATION)
        .depth_range(0.0, 3.0)
        .origin(ORIGIN)
        .update_all_blocks(true)
        .build()
        .unwrap();
    let mut dense = vec![Reference::default(); N * N * N];
    let k = SMALL_CAMERA;
    for pose in &poses {
        let frame = scene.render(pose);
        tsdf.integrate(&observation(&frame, false)).unwrap();
        // The module docs' formulas, in f32 like Open3D, with the point computed in f64.
        let camera_from_world = pose.inverse();
        for (i, cell) in dense.iter_mut().enumerate() {
            let idx = [i % N, i / N % N, i / (N * N)];
            let centre = Point3::from(Vector3::from(ORIGIN) + Vector3::from(idx.map(|c| (c as f64 + 0.5) * VOXEL)));
            let p = (camera_from_world * centre).cast::<f32>();
            if p.z <= 0.0 {
                continue;
            }
            let u_f = p.x * k.fx as f32 / p.z + k.cx as f32 + 0.5;
            let v_f = p.y * k.fy as f32 / p.z + k.cy as f32 + 0.5;
            if !(u_f >= 0.0001 && u_f < k.width as f32 - 0.0001 && v_f >= 0.0001 && v_f < k.height as f32 - 0.0001) {
                continue;
            }
            let (u, v) = (u_f as usize, v_f as usize);
            let d = frame.depth[v * k.width as usize + u];
            if d <= 0.0 {
                continue;
            }
            let (x, y) = ((u as f32 - k.cx as f32) / k.fx as f32, (v as f32 - k.cy as f32) / k.fy as f32);
            let sdf = (d - p.z) * (x * x + y * y + 1.0).sqrt();
            if sdf > -(TRUNCATION as f32) {
                let t = (sdf / TRUNCATION as f32).min(1.0);
                cell.tsdf = (cell.tsdf * cell.weight + t) / (cell.weight + 1.0);
                cell.weight += 1.0;
            }
        }
    }
    let (mut compared, mut differ, mut missing_band) = (0, 0, 0);
    for (i, cell) in dense.iter().enumerate() {
        let idx = [i % N, i / N % N, i / (N * N)].map(|c| c as i32);
        match tsdf.voxel(idx) {
            Some(voxel) => {
                compared += 1;
                if voxel.weight as f32 != cell.weight || (voxel.tsdf - cell.tsdf).abs() > 1e-5 {
                    differ += 1;
                }
            }
            // Every voxel that was ever inside a truncation band must be allocated.
            None if cell.weight > 0.0 && cell.tsdf < 1.0 => missing_band += 1,
            None => {}
        }
    }
    eprintln!("compared {compared} voxels, {differ} differ, {missing_band} band voxels unallocated");
    assert!(compared > 5000, "only {compared} voxels allocated in the test cube");
    assert_eq!(missing_band, 0, "voxels of the truncation band were not allocated");
    // The camera-frame point is rounded differently here (f64, then f32) than in the volume
    // (f32 steps from a block corner); on this data no projection crosses a pixel border.
    assert_eq!(differ, 0, "{differ} of {compared} voxels differ by more than 1e-5");
}
