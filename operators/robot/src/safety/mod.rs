//! The safety gate every trajectory passes before it reaches an arm: reach, limits, branch
//! continuity, timing ([`gate`]) and collision of the arm and its held tool with the known scene
//! ([`collision`]).

pub mod collision;
pub mod gate;

pub use gate::{
    CheckedTrajectory, EmptyWorkspace, Refusal, RefusalReason, STOP_CORNER_DEG, SafetyGate, SafetyLimits, WorkspaceBox,
};
