//! 3D reconstruction for chapter 4 of the thesis: camera poses from RGB-D frames, a sparse
//! semantic TSDF, its mesh, and what the robot needs from the mesh.
//!
//! The folders follow algorithm families, as Open3D's `pipelines/` do:
//!
//! - [`integration`]: the sparse semantic TSDF ([`Tsdf`], eqs. 4.4–4.9, **Open3D's legacy
//!   convention**), its 8³-voxel blocks, label votes ([`LabelVotes`]) and the
//!   [`Observation`] a frame is integrated from;
//! - [`mesh`]: the indexed [`Mesh`], marching cubes across block boundaries (its case table
//!   generated from a rule), eq. 4.9's [`LabelPalette`], PLY through `cellflow-formats`;
//! - [`odometry`]: frame-to-frame RGB-D odometry (hybrid photometric + geometric term,
//!   coarse-to-fine Gauss–Newton);
//! - [`registration`]: voxel downsampling, normals, point-to-plane and coloured ICP, FPFH,
//!   RANSAC and fast global registration;
//! - [`fragments`]: the fragment pipeline of §4.2.1 — the first stage (odometry + loop
//!   closures + multiway), fragment registration (the second stage), the pose graph, and
//!   [`fragments::FragmentPipeline`], which runs both over a stream of frames;
//! - [`objects`] (§4.2.2's object centres, split into instances) and [`obstacle_map`]
//!   (§4.2.1's robot-sized occupancy grid), both reading a borrowed mesh view.
//!
//! The operators are thin wrappers in [`ops`], one file each: `op: recon/tsdf` is
//! `ops/tsdf.rs`, `recon/obstacle-map` is `ops/obstacle_map.rs`.
//!
//! A key design decision: the per-voxel state is 15 B (tsdf `f32`, weight `u16`, colour
//! `[u8; 3]`, two label candidates with `u8` votes), against Open3D legacy's 48 B; the tsdf
//! stays `f32` so that values can be compared with Open3D's to 1e-5.
//!
//! The algorithms are plain types and functions, usable without the runtime.

pub mod fragments;
pub mod integration;
pub mod mesh;
pub mod objects;
pub mod obstacle_map;
pub mod odometry;
pub mod ops;
pub mod registration;
mod se3;
#[cfg(test)]
mod test_views;

use cellflow_api::Registry;

pub use cellflow_formats::ply::PlyWriteError;
pub use integration::{
    BLOCK_SIDE, BLOCK_VOXELS, ColourPixels, DepthPixels, IntegrateError, IntegrationStats, LabelVotes, NO_LABEL,
    Observation, ObservationError, Tsdf, TsdfOptions, TsdfOptionsError, Voxel,
};
pub use mesh::{LabelPalette, Mesh, PlyReadError, read_ply, write_ply};

/// Registers this family's operators: `recon/odometry`, `recon/fragments`, `recon/tsdf`,
/// `recon/mesh`, `recon/obstacle-map`, `recon/objects`.
pub fn register(registry: &mut Registry) {
    registry.register::<ops::tsdf::TsdfOperator>();
    registry.register::<ops::mesh::MeshOperator>();
    registry.register::<ops::obstacle_map::ObstacleMapOperator>();
    registry.register::<ops::objects::ObjectsOperator>();
    registry.register::<ops::odometry::OdometryOperator>();
    registry.register::<ops::fragments::FragmentsOperator>();
}
