//! What the integration tests share: the scenes of `cellflow-test-support` (rendered by
//! `camera::sim`) as [`Observation`]s, and a nearest-vertex lookup for mesh checks.
#![allow(dead_code)]

use cellflow_recon::{ColourPixels, DepthPixels, Mesh, Observation};
use cellflow_test_support::View;
use nalgebra::Point3;

/// The view as a TSDF observation (depth in metres, exact), with or without its labels.
pub fn observation(view: &View, with_labels: bool) -> Observation<'_> {
    Observation {
        intrinsics: view.intrinsics,
        world_from_camera: view.world_from_camera,
        depth: DepthPixels::Metres(&view.depth),
        colour: Some(ColourPixels::Rgb8(&view.colour)),
        labels: with_labels.then_some(&view.labels[..]),
    }
}

/// Nearest-vertex lookup on a uniform hash grid of cell `cell` metres.
pub struct VertexGrid {
    cell: f64,
    cells: std::collections::HashMap<[i64; 3], Vec<Point3<f64>>>,
}

impl VertexGrid {
    pub fn new(mesh: &Mesh, cell: f64) -> VertexGrid {
        let mut cells: std::collections::HashMap<[i64; 3], Vec<Point3<f64>>> = Default::default();
        for v in &mesh.vertices {
            let p = vertex(v);
            cells.entry(key(&p, cell)).or_default().push(p);
        }
        VertexGrid { cell, cells }
    }

    /// Distance to the nearest vertex, searched within one cell around `p` (∞ beyond).
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        let k = key(p, self.cell);
        let mut best = f64::INFINITY;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(points) = self.cells.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                        for q in points {
                            best = best.min((q - p).norm());
                        }
                    }
                }
            }
        }
        best
    }
}

fn key(p: &Point3<f64>, cell: f64) -> [i64; 3] {
    [(p.x / cell).floor() as i64, (p.y / cell).floor() as i64, (p.z / cell).floor() as i64]
}

pub fn vertex(v: &[f32; 3]) -> Point3<f64> {
    Point3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}
