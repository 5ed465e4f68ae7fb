//! The reply schemas of the two prompt families (eq. 3.19), as Rust types from which the
//! strict JSON schemas sent in `response_format` are generated.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::plan::{RobotRole, Skill, TaskMode};

/// One mark the model looked at.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct MarkNote {
    pub mark_id: u32,
    /// What the model takes the region to be.
    pub description: String,
}

/// Where a resource (robot, tool, material) is and its state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ResourceNote {
    pub resource: String,
    pub mark_id: u32,
    /// `available`, `busy`, `abnormal`, ... in the model's words.
    pub status: String,
}

/// One macro-subtask of the coarse plan; precedence is the order of the list.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Command {
    pub robot: RobotRole,
    pub task: TaskMode,
    pub instruction: String,
    /// The mark of the region this command concerns; one of `roi_ids`.
    pub roi_id: u32,
}

/// κ_c: the coarse reply (eq. 3.7, 3.19).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CoarseReply {
    pub mark_inventory: Vec<MarkNote>,
    pub priority_assessment: String,
    pub resource_distribution: Vec<ResourceNote>,
    pub commands: Vec<Command>,
    pub roi_ids: Vec<u32>,
}

/// The parameters of a fine hypothesis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FineParameters {
    /// r: tools, fixtures, robot endpoints the action uses.
    pub resources: Vec<String>,
    /// A second mark of the same view where the action ends (place, navigate, handover).
    pub destination_mark_id: Option<u32>,
    pub note: String,
}

/// h: the fine reply (eq. 3.11, 3.19).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FineReply {
    pub action: Skill,
    pub target_mark_id: u32,
    pub parameters: FineParameters,
}
