//! One file per operator: `op: vision/NAME` is `ops/NAME.rs`.

pub mod lseg;
