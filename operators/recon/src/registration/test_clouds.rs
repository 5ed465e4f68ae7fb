//! Point sets of the ray-cast test scene, for the registration tests.

use nalgebra::{Isometry3, Point3};

use super::PointSet;
use crate::test_views::{camera, render};

/// The cloud seen by a 160×120 camera at `world_from_camera`, in that camera's frame,
/// downsampled to `voxel`, with normals (radius 2 × voxel, 30 neighbours, facing the camera).
pub(crate) fn view_cloud(world_from_camera: &Isometry3<f64>, voxel: f64) -> PointSet {
    let view = render(camera(160, 120), world_from_camera);
    let full = PointSet::from_observation(&view.observation(), 0.3, 3.0).expect("valid view");
    let mut cloud = full.voxel_down_sample(voxel);
    cloud.estimate_normals(2.0 * voxel, 30, &Point3::origin());
    cloud
}

/// The view from the world origin.
pub(crate) fn room_cloud(voxel: f64) -> PointSet {
    view_cloud(&Isometry3::identity(), voxel)
}
