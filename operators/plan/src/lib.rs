//! Task planners of cellflow (thesis chapter 3).
//!
//! - [`ops::coarse_to_fine::CoarseToFinePlanner`] is `plan/coarse-to-fine`: the vision-grounded
//!   coarse-to-fine CoT planner of §3.2.4 ([`coarse_to_fine`]), which asks a vision-language
//!   model about marked images and accepts only replies that pass the grounding contract
//!   ([`grounding`]); with no endpoint and no cassette it falls back to the offline planner.
//! - [`ops::offline::Offline`] is `plan/offline`: the deterministic offline planner
//!   ([`offline`]), a fallback that matches task words to mark classes and claims no reasoning.
//!
//! A key design decision: a plan is data with a status. Grounded plans and refused plans leave
//! on different ports, so a refused plan never reaches a robot operator, and every plan names
//! the planner that made it.

pub mod coarse_to_fine;
pub mod grounding;
pub mod offline;
pub mod ops;
pub mod plan;
pub mod prompts;
pub mod replies;
pub mod target_point;

use cellflow_api::Registry;

/// Registers this family's operators: `plan/coarse-to-fine`, `plan/offline`.
pub fn register(registry: &mut Registry) {
    registry.register::<ops::coarse_to_fine::CoarseToFinePlanner>();
    registry.register::<ops::offline::Offline>();
}
