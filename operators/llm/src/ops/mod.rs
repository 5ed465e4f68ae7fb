//! One file per operator: `op: llm/NAME` is `ops/NAME.rs`.

pub mod chat;
