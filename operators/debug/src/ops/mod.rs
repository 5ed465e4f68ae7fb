//! One file per operator: `op: debug/NAME` is `ops/NAME.rs`.

pub mod print;
