//! The point clouds registration works on: points with optional normals and colours, made
//! from an RGB-D observation, voxel-downsampled, with normals estimated by local PCA.

use std::collections::HashMap;

use nalgebra::{Isometry3, Matrix3, Point3, SymmetricEigen, Vector3};
use rayon::prelude::*;

use super::kd_tree::KdTree;
use crate::Observation;

/// Points with, optionally, one unit normal and one RGB colour (in [0, 1]) per point.
/// `normals` and `colours` are either empty or as long as `points`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointSet {
    pub points: Vec<Point3<f64>>,
    pub normals: Vec<Vector3<f64>>,
    pub colours: Vec<[f32; 3]>,
}

impl PointSet {
    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    pub fn has_normals(&self) -> bool {
        !self.points.is_empty() && self.normals.len() == self.points.len()
    }

    pub fn has_colours(&self) -> bool {
        !self.points.is_empty() && self.colours.len() == self.points.len()
    }

    /// The back-projected depth pixels with depth in `[depth_min, depth_max)`, in the camera
    /// frame (apply the observation's pose with [`PointSet::transformed`]), coloured when the
    /// observation has colour. Only checks that are not per pixel can fail.
    pub fn from_observation(
        observation: &Observation<'_>,
        depth_min: f64,
        depth_max: f64,
    ) -> Result<PointSet, crate::ObservationError> {
        observation.validate()?;
        let k = observation.intrinsics;
        let mut depth = Vec::new();
        observation.depth_metres(depth_min as f32, depth_max as f32, &mut depth);
        let mut set = PointSet::default();
        for (i, &d) in depth.iter().enumerate().filter(|(_, d)| **d > 0.0) {
            let (u, v) = ((i % k.width as usize) as f64, (i / k.width as usize) as f64);
            let d = d as f64;
            set.points.push(Point3::new((u - k.cx) / k.fx * d, (v - k.cy) / k.fy * d, d));
            if let Some(colour) = &observation.colour {
                set.colours.push(colour.at(i).map(|c| c as f32 / 255.0));
            }
        }
        Ok(set)
    }

    /// The set moved by `transform` (normals rotated).
    pub fn transformed(&self, transform: &Isometry3<f64>) -> PointSet {
        PointSet {
            points: self.points.iter().map(|p| transform * p).collect(),
            normals: self.normals.iter().map(|n| transform.rotation * n).collect(),
            colours: self.colours.clone(),
        }
    }

    /// One point per occupied voxel of edge `voxel`: the mean of its points (and of their
    /// colours and normals), as Open3D's `VoxelDownSample`. Voxels are keyed by their integer
    /// coordinates; the output is in order of first appearance, so it is deterministic.
    pub fn voxel_down_sample(&self, voxel: f64) -> PointSet {
        if !(voxel.is_finite() && voxel > 0.0) {
            return self.clone();
        }
        let mut index: HashMap<[i64; 3], usize> = HashMap::new();
        // Per voxel: Σ points, Σ normals, Σ colours, count.
        type VoxelSum = (Vector3<f64>, Vector3<f64>, [f64; 3], usize);
        let mut sums: Vec<VoxelSum> = Vec::new();
        for (i, p) in self.points.iter().enumerate() {
            let key = [0, 1, 2].map(|k| (p[k] / voxel).floor() as i64);
            let slot = *index.entry(key).or_insert_with(|| {
                sums.push((Vector3::zeros(), Vector3::zeros(), [0.0; 3], 0));
                sums.len() - 1
            });
            let s = &mut sums[slot];
            s.0 += p.coords;
            if self.has_normals() {
                s.1 += self.normals[i];
            }
            if self.has_colours() {
                for c in 0..3 {
                    s.2[c] += self.colours[i][c] as f64;
                }
            }
            s.3 += 1;
        }
        let mut out = PointSet::default();
        for (p, n, c, count) in sums {
            let count = count as f64;
            out.points.push(Point3::from(p / count));
            if self.has_normals() {
                out.normals.push(n.try_normalize(1e-12).unwrap_or(Vector3::z()));
            }
            if self.has_colours() {
                out.colours.push(c.map(|v| (v / count) as f32));
            }
        }
        out
    }

    /// Normals by PCA of the `max_nn` nearest points within `radius` (Open3D's
    /// `KDTreeSearchParamHybrid`): the eigenvector of the smallest covariance eigenvalue,
    /// turned to face `viewpoint` (the camera centre for a cloud from one view). A point with
    /// fewer than 3 neighbours gets the direction to the viewpoint.
    pub fn estimate_normals(&mut self, radius: f64, max_nn: usize, viewpoint: &Point3<f64>) {
        let tree = KdTree::build(&self.points);
        let points = &self.points;
        self.normals = points
            .par_iter()
            .map_init(Vec::new, |neighbours, p| {
                tree.knn_into(p, max_nn.max(3), radius, neighbours);
                let towards = (viewpoint - p).try_normalize(1e-12).unwrap_or(Vector3::z());
                if neighbours.len() < 3 {
                    return towards;
                }
                let mean = neighbours.iter().map(|&(_, j)| points[j as usize].coords).sum::<Vector3<f64>>()
                    / neighbours.len() as f64;
                let mut cov = Matrix3::zeros();
                for &(_, j) in neighbours.iter() {
                    let d = points[j as usize].coords - mean;
                    cov += d * d.transpose();
                }
                let eig = SymmetricEigen::new(cov);
                let smallest = eig.eigenvalues.imin();
                let n: Vector3<f64> = eig.eigenvectors.column(smallest).into();
                if n.dot(&towards) < 0.0 { -n } else { n }
            })
            .collect();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_views::{camera, render};

    #[test]
    fn floor_normals_point_up_towards_the_camera_and_downsampling_thins() {
        let view = render(camera(160, 120), &Isometry3::identity());
        let cloud = PointSet::from_observation(&view.observation(), 0.3, 3.0).unwrap();
        assert!(cloud.has_colours() && cloud.len() > 15_000);
        let mut sparse = cloud.voxel_down_sample(0.05);
        assert!(sparse.len() < cloud.len() / 4 && sparse.len() > 300, "{}", sparse.len());
        sparse.estimate_normals(0.1, 30, &Point3::origin());
        // Floor points (y ≈ 1; the floor is in view beyond z ≈ 2.2 m) have normal −y (y is
        // down), except at the feet of the boxes and the walls.
        let floor: Vec<&Vector3<f64>> =
            sparse.points.iter().zip(&sparse.normals).filter(|(p, _)| p.y > 0.98).map(|(_, n)| n).collect();
        let up = floor.iter().filter(|n| (**n - Vector3::new(0.0, -1.0, 0.0)).norm() < 0.05).count();
        assert!(floor.len() > 50 && up as f64 > 0.8 * floor.len() as f64, "{up} of {} up", floor.len());
    }

    #[test]
    fn voxel_means_are_exact() {
        let set = PointSet {
            points: vec![Point3::new(0.01, 0.0, 0.0), Point3::new(0.03, 0.0, 0.0), Point3::new(0.07, 0.0, 0.0)],
            normals: vec![],
            colours: vec![[0.0; 3], [1.0; 3], [0.5; 3]],
        };
        let down = set.voxel_down_sample(0.05);
        assert_eq!(down.points, vec![Point3::new(0.02, 0.0, 0.0), Point3::new(0.07, 0.0, 0.0)]);
        assert_eq!(down.colours, vec![[0.5; 3], [0.5; 3]]);
    }
}
