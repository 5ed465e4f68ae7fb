//! Integration of RGB-D frames into a sparse semantic TSDF (thesis §4.2.2, eqs. 4.4–4.9).
//!
//! - [`Tsdf`] (`tsdf.rs`): hashed 8³-voxel blocks allocated on demand, integrating depth,
//!   colour and per-pixel class labels with **Open3D's legacy convention** (voxel centres,
//!   nearest pixel with +0.5 rounding, SDF measured along the ray), in parallel over blocks;
//! - `voxel_block.rs`: the block layout (geometry and label halves);
//! - [`LabelVotes`] (`label_votes.rs`): label evidence as votes, not as averaged colours;
//! - [`Observation`] (`observation.rs`): one frame's pixels, intrinsics and pose, borrowed
//!   from a message or from plain buffers.

mod label_votes;
mod observation;
mod tsdf;
mod voxel_block;

pub use label_votes::{LabelVotes, NO_LABEL};
pub use observation::{ColourPixels, DepthPixels, Observation, ObservationError};
pub use tsdf::{IntegrateError, IntegrationStats, Tsdf, TsdfOptions, TsdfOptionsError, Voxel};
pub(crate) use voxel_block::local_index;
pub use voxel_block::{BLOCK_SIDE, BLOCK_VOXELS};
