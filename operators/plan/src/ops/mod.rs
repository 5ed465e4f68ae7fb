//! One file per operator: `op: plan/NAME` is `ops/NAME.rs` (`-` → `_`).

pub mod coarse_to_fine;
pub mod offline;
