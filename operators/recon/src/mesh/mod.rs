//! Triangle meshes from the TSDF and what is done to them.
//!
//! - [`Mesh`] (`triangle_mesh.rs`): vertices, colours, optional class labels, triangles;
//!   small-piece removal; conversion to and from `cellflow/Mesh` messages (`message.rs`);
//! - `marching_cubes.rs`: [`crate::Tsdf::extract_mesh`], marching cubes across block
//!   boundaries into one indexed mesh with shared vertices;
//! - `cube_cases.rs`: the case table, generated from a rule, not copied;
//! - [`LabelPalette`] (`palette.rs`): eq. 4.9's class colours;
//! - `ply.rs`: a [`Mesh`] as PLY, through the one PLY reader and writer of `cellflow-formats`.

mod cube_cases;
mod marching_cubes;
mod message;
mod palette;
mod ply;
mod triangle_mesh;

pub use palette::LabelPalette;
pub use ply::{PlyReadError, read_ply, write_ply};
pub use triangle_mesh::Mesh;
#[cfg(test)]
pub(crate) use triangle_mesh::two_islands;
