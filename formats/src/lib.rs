//! The file formats cellflow reads and writes, as plain functions over borrowed data: no
//! operators and no runtime, so every family and every tool uses the same reader and writer.
//!
//! - [`png`]: 8-bit colour, 8-bit grey and 16-bit depth/label PNGs, values unchanged.
//! - [`ply`]: binary PLY point clouds and triangle meshes (one writer, one reader for both).
//! - [`tum`]: the TUM RGB-D sequence layout and its `t tx ty tz qx qy qz qw` pose lines.
//! - [`intrinsics`]: Open3D's `PinholeCameraIntrinsic` JSON.
//! - [`ros_map`]: ROS map_server `PGM` + `YAML` occupancy grids.
//!
//! **Invariant:** a malformed file is a typed error that names what is wrong (the path where
//! the function is given one), never a panic.

pub mod intrinsics;
pub mod ply;
pub mod png;
pub mod ros_map;
pub mod tum;
