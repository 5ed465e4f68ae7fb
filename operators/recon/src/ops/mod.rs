//! The operators of the `recon` family, one file each, named after the part of `op:` after the
//! slash (`-` → `_`). Each holds the spec, the parameter reading and the message plumbing; the
//! algorithms are in the library modules.

pub mod fragments;
pub mod mesh;
pub mod objects;
pub mod obstacle_map;
pub mod odometry;
pub mod tsdf;
