//! Camera sources of cellflow.
//!
//! `camera/replay` ([`ops::replay::Replay`]) plays a recorded RGB-D sequence in the TUM layout
//! (read by `cellflow-formats`); `camera/sim` ([`ops::sim::SimCamera`]) renders a procedural
//! manufacturing cell with exact ground truth. The simulator itself ([`sim`]: scene file, ray
//! casting, sensor noise, camera paths, ground truth) is plain library code, usable without
//! the runtime; it is the project's one scene ray-caster.

pub mod ops;
pub mod sim;

use cellflow_api::Registry;

/// Registers this family's operators: `camera/replay`, `camera/sim`.
pub fn register(registry: &mut Registry) {
    registry.register::<ops::replay::Replay>();
    registry.register::<ops::sim::SimCamera>();
}
