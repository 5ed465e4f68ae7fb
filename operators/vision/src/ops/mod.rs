//! One file per operator: `op: vision/NAME` is `ops/NAME.rs` (`-` as `_`).

pub mod lseg;
pub mod marks;
pub mod roi_view;
pub mod segment;
