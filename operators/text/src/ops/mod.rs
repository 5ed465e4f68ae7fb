//! One file per operator: `op: text/NAME` is `ops/NAME.rs`.

pub mod encode;
