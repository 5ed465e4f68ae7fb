//! One file per operator: `op: io/NAME` is `ops/NAME.rs` (`-` as `_`).

pub mod mcap_replay;
pub mod read_ply;
pub mod write_files;
