//! One file per operator: `op: camera/NAME` is `ops/NAME.rs`.

pub mod replay;
pub mod sim;
