//! The safety gate every trajectory passes before it reaches an arm: reach, limits, branch
//! continuity, timing ([`gate`]), collision of the arm and its held tool with the known scene
//! ([`collision`]), and the timed joint path the arm plays back ([`timing`]).

pub mod collision;
pub mod gate;
pub mod timing;

pub use gate::{
    EmptyWorkspace, JointPath, Refusal, RefusalReason, SAMPLE_PERIOD, STOP_CORNER_DEG, SafetyGate, SafetyLimits,
    WorkspaceBox,
};
