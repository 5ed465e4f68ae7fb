//! File operators of cellflow: `io/write-files` writes messages out in the formats other tools
//! read (PNG, PLY, JSON, text, TUM poses, ROS map_server PGM + YAML), `io/read-ply` reads a PLY
//! point cloud back in. The formats themselves are `cellflow-formats`; these are thin wrappers
//! that map message types to them.

pub mod ops;

use cellflow_api::Registry;

/// Registers this family's operators: `io/write-files`, `io/read-ply`.
pub fn register(registry: &mut Registry) {
    registry.register::<ops::mcap_replay::McapReplay>();
    registry.register::<ops::read_ply::ReadPly>();
    registry.register::<ops::write_files::WriteFiles>();
}
