//! 3D reconstruction for chapter 4 of the thesis: a sparse semantic TSDF and its mesh.
//!
//! - [`Tsdf`] (`tsdf.rs`): hashed 8³-voxel blocks allocated on demand, integrating depth,
//!   colour and per-pixel class labels (eqs. 4.4–4.9) with **Open3D's legacy convention**
//!   (voxel centres, nearest pixel with +0.5 rounding, SDF measured along the ray), in parallel
//!   over blocks. Label evidence is kept as votes ([`LabelVotes`]), not as averaged colours.
//! - [`Tsdf::extract_mesh`] (`marching_cubes.rs`): marching cubes across block boundaries into
//!   one indexed [`Mesh`] with shared vertices, interpolated colour and snapped labels; the case
//!   table is generated from a rule (`cube_cases.rs`), not copied.
//! - [`write_ply`] (`ply.rs`), [`LabelPalette`] (eq. 4.9's class colours).
//! - [`odometry`]: frame-to-frame RGB-D odometry (hybrid photometric + geometric term,
//!   coarse-to-fine Gauss–Newton) and its operator `recon/odometry`.
//! - [`registration`]: voxel downsampling, normals, point-to-plane and coloured ICP, FPFH,
//!   RANSAC global registration.
//! - [`pose_graph`]: multiway registration, Levenberg–Marquardt with a line process (faer).
//! - [`fragments`]: the fragment stage of §4.2.1 (odometry + loop-closure edges, multiway).
//! - [`fragment_registration`]: the second stage (fragments registered to each other: global
//!   registration, point-to-plane ICP, multiway, twice).
//! - The operator `recon/tsdf` ([`TsdfOperator`], `tsdf_operator.rs`), a thin wrapper; it emits
//!   a `cellflow/Mesh` (`mesh_message.rs` converts) and the TUM trajectory it integrated with.
//! - [`obstacle_map`] (§4.2.1's robot-sized obstacle map, ROS map_server grid) and its operator
//!   `recon/obstacle-map`; [`objects`] (§4.2.2's object centres, split into instances) and
//!   `recon/objects`; `recon/mesh` (`mesh_operator.rs`: small-piece removal as a node).
//!
//! A key design decision: the per-voxel state is 15 B (tsdf `f32`, weight `u16`, colour
//! `[u8; 3]`, two label candidates with `u8` votes), against Open3D legacy's 48 B; the tsdf
//! stays `f32` so that values can be compared with Open3D's to 1e-5.
//!
//! The algorithms are plain types and functions, usable without the runtime.

mod cube_cases;
pub mod fragment_registration;
pub mod fragments;
mod fragments_operator;
mod label_votes;
mod marching_cubes;
mod mesh;
mod mesh_message;
mod mesh_operator;
pub mod objects;
mod objects_operator;
mod observation;
pub mod obstacle_map;
mod obstacle_map_operator;
pub mod odometry;
mod palette;
mod ply;
pub mod pose_graph;
pub mod registration;
mod se3;
#[cfg(test)]
mod test_scene;
mod tsdf;
mod tsdf_operator;
mod voxel_block;

use cellflow_api::Registry;

pub use cellflow_formats::ply::PlyWriteError;
pub use fragments_operator::FragmentsOperator;
pub use label_votes::{LabelVotes, NO_LABEL};
pub use mesh::Mesh;
pub use mesh_operator::MeshOperator;
pub use objects_operator::ObjectsOperator;
pub use observation::{ColourPixels, DepthPixels, Observation, ObservationError};
pub use obstacle_map_operator::ObstacleMapOperator;
pub use palette::LabelPalette;
pub use ply::{PlyReadError, read_ply, write_ply};
pub use tsdf::{IntegrateError, IntegrationStats, Tsdf, TsdfOptions, TsdfOptionsError, Voxel};
pub use tsdf_operator::TsdfOperator;
pub use voxel_block::{BLOCK_SIDE, BLOCK_VOXELS};

/// Registers this family's operators: `recon/odometry`, `recon/fragments`, `recon/tsdf`,
/// `recon/mesh`, `recon/obstacle-map`, `recon/objects`.
pub fn register(registry: &mut Registry) {
    registry.register::<TsdfOperator>();
    registry.register::<MeshOperator>();
    registry.register::<ObstacleMapOperator>();
    registry.register::<ObjectsOperator>();
    registry.register::<odometry::OdometryOperator>();
    registry.register::<fragments_operator::FragmentsOperator>();
}
