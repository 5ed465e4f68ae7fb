//! `cellflow/Plan` (eq. 3.1): P = (τ_1, …, τ_T), τ_t = (a_t, o_t, r_t), a skill from a finite
//! library, a grounded target and the resources it uses; plus `cellflow/PlannerTrace`, the
//! prompts and replies that led to it.
//!
//! A plan is either grounded (every target resolved to a mark of the stage that produced it
//! and to a pixel of that mark, eq. 3.23) or refused with structured reasons and no steps.
//! Planners send refused plans on a port of their own, so a refused plan never reaches a
//! robot operator.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use cellflow_llm_client::Rejection;

/// Schema name of [`Plan`] messages.
pub const PLAN: &str = "cellflow/Plan";
/// Schema name of [`PlannerTrace`] messages.
pub const PLANNER_TRACE: &str = "cellflow/PlannerTrace";

/// The skill library 𝒜: the only actions a plan may contain.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Skill {
    Pick,
    Place,
    Inspect,
    Dock,
    Navigate,
    Wait,
    Assemble,
    Replenish,
    Handover,
}

impl Skill {
    pub const LIBRARY: [Skill; 9] = [
        Skill::Pick,
        Skill::Place,
        Skill::Inspect,
        Skill::Dock,
        Skill::Navigate,
        Skill::Wait,
        Skill::Assemble,
        Skill::Replenish,
        Skill::Handover,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Skill::Pick => "pick",
            Skill::Place => "place",
            Skill::Inspect => "inspect",
            Skill::Dock => "dock",
            Skill::Navigate => "navigate",
            Skill::Wait => "wait",
            Skill::Assemble => "assemble",
            Skill::Replenish => "replenish",
            Skill::Handover => "handover",
        }
    }
}

/// r ∈ {navigation, manipulation}: which kind of robot a command is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum RobotRole {
    Navigation,
    Manipulation,
}

/// The task modes t of the fine templates (§3.2.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum TaskMode {
    Intersection,
    Docking,
    Zone,
    Assembly,
    Picking,
    Tool,
}

/// o_t: a mark of the view a stage saw, and one pixel inside that mark (eq. 3.23).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanTarget {
    /// The global mark whose fine view this target was found in; `None` for the global view.
    pub view_of_mark: Option<u32>,
    /// The mark id in that view.
    pub mark_id: u32,
    /// A pixel (x, y) of the view inside the mark.
    pub pixel: [u32; 2],
    /// The same pixel's centre in the global image (through the view's crop transform).
    pub image_pixel: [f64; 2],
    /// A 3-D point in the world frame, when depth and a camera pose were available.
    pub point: Option<[f64; 3]>,
    /// The mark's class, when the inventory has one.
    pub class: Option<String>,
}

/// τ_t.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanStep {
    /// Precedence: steps run in this order (the order of the commands, (𝒯, ≺)).
    pub order: u32,
    pub skill: Skill,
    pub robot: RobotRole,
    pub task: TaskMode,
    pub target: PlanTarget,
    /// r_t: tools, fixtures, robot endpoints.
    pub resources: Vec<String>,
    /// Where a `place`, `navigate` or `handover` ends, when the reply names a second mark.
    pub destination: Option<PlanTarget>,
    /// The command this step carries out, in the model's (or the offline planner's) words.
    pub instruction: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanStatus {
    Grounded,
    Refused,
}

/// Why a stage gave no usable answer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanRefusal {
    /// `coarse`, or `fine (mark N)`.
    pub stage: String,
    pub reasons: Vec<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub status: PlanStatus,
    /// Which planner made it: `coarse-to-fine (...)` or `offline (...)`, never ambiguous.
    pub planner: String,
    pub source_id: String,
    pub task: String,
    /// R = Sel(roi_ids) (eq. 3.8).
    pub roi_ids: Vec<u32>,
    pub steps: Vec<PlanStep>,
    /// Empty for a grounded plan.
    pub refusals: Vec<PlanRefusal>,
}

impl Plan {
    /// A refused plan: no steps, the reasons.
    pub fn refused(planner: &str, source_id: &str, task: &str, refusals: Vec<PlanRefusal>) -> Plan {
        Plan {
            status: PlanStatus::Refused,
            planner: planner.into(),
            source_id: source_id.into(),
            task: task.into(),
            roi_ids: vec![],
            steps: vec![],
            refusals,
        }
    }
}

/// One prompt of a planner run and what came back.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageTrace {
    pub stage: String,
    pub system: String,
    pub prompt: String,
    /// The accepted reply's JSON text (empty when refused).
    pub reply: String,
    pub rejections: Vec<Rejection>,
    /// Cassette keys of every exchange of the stage.
    pub exchange_keys: Vec<String>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlannerTrace {
    pub stages: Vec<StageTrace>,
}
