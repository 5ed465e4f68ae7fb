//! The prompt library of §3.2.4: the system instruction S_sys, the coarse "global monitoring"
//! template q_c (eq. 3.20), the fine templates q_f^(r,t) for navigation and manipulation in
//! each task mode (eq. 3.21), and ψ(κ_c), the deterministic summary of the coarse reply that
//! conditions every fine prompt.
//!
//! Three prompting modes, the rows of the thesis's ablation (Table 3.7): the marked image with
//! chain-of-thought prompts (the method), the raw image with the same prompts, and the raw image
//! with decision-only prompts. The raw modes list the regions' numbers with their boxes in the
//! prompt, since no numbers are drawn on the image; every reply still has to name marks, so the
//! grounding contract applies to all three.

use cellflow_schemas::MarkSet;

use crate::plan::{RobotRole, TaskMode};
use crate::replies::{CoarseReply, Command};

/// S_sys: JSON only, and the numeric-mark convention.
pub const SYSTEM: &str = "You are the task planner of a manufacturing cell. Every image you see has its regions \
outlined and labelled with numbers (marks). Refer to regions only by the numbers drawn on the image you are \
given; never use a number that is not drawn there. Respond with JSON only.";

/// S_sys for the raw-image modes: the numbers are in the prompt, not on the image.
pub const SYSTEM_RAW: &str = "You are the task planner of a manufacturing cell. The regions of each image you see \
are numbered; the prompt lists every number with the region's box in pixels [x0, y0, x1, y1]. Refer to regions \
only by the numbers listed for the image you are given; never use a number that is not listed. Respond with JSON \
only.";

/// How the model is prompted: the three rows of the ablation of Table 3.7.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Prompting {
    /// Marked image + CoT + decision making (the method of §3.2.4).
    MarkedCot,
    /// Raw image + CoT + decision making.
    RawCot,
    /// Raw image + decision making.
    RawDecision,
}

impl Prompting {
    pub const NAMES: &'static [&'static str] = &["marked-cot", "raw-cot", "raw-decision"];

    pub fn parse(word: &str) -> Option<Prompting> {
        match word {
            "marked-cot" => Some(Prompting::MarkedCot),
            "raw-cot" => Some(Prompting::RawCot),
            "raw-decision" => Some(Prompting::RawDecision),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Prompting::MarkedCot => "marked-cot",
            Prompting::RawCot => "raw-cot",
            Prompting::RawDecision => "raw-decision",
        }
    }

    /// Whether the model sees the marked image (else the raw one).
    pub fn marked(self) -> bool {
        self == Prompting::MarkedCot
    }

    /// Whether the prompts ask for the reasoning fields (else the decision only).
    pub fn chain_of_thought(self) -> bool {
        self != Prompting::RawDecision
    }

    pub fn system(self) -> &'static str {
        if self.marked() { SYSTEM } else { SYSTEM_RAW }
    }
}

/// The sentence eq. 3.20 appends to the coarse task.
pub const USE_MARKS: &str = "Use numeric marks when referring to regions.";

/// The sentence eq. 3.21 appends to each fine task.
pub const RETURN_TARGET: &str = "Return 'target_mark_id'.";

/// The longest piece of free text of the coarse reply carried into ψ(κ_c).
const SUMMARY_TEXT_CHARS: usize = 300;

/// The marks of a view, listed for the model (id, and class where the inventory has one).
pub fn mark_list(marks: &MarkSet) -> String {
    let items: Vec<String> = marks
        .marks
        .iter()
        .map(|m| match &m.class {
            Some((class, _)) => format!("{} ({class})", m.id),
            None => m.id.to_string(),
        })
        .collect();
    format!("The marks drawn on this image are: {}.", items.join(", "))
}

/// The regions of a raw view, listed with their boxes (no numbers are drawn on a raw image).
pub fn region_list(marks: &MarkSet) -> String {
    let items: Vec<String> = marks
        .marks
        .iter()
        .map(|m| {
            let [x0, y0, x1, y1] = m.bbox;
            match &m.class {
                Some((class, _)) => format!("{} ({class}) [{x0}, {y0}, {x1}, {y1}]", m.id),
                None => format!("{} [{x0}, {y0}, {x1}, {y1}]", m.id),
            }
        })
        .collect();
    format!("The numbered regions of this image are: {}.", items.join("; "))
}

fn regions(marks: &MarkSet, prompting: Prompting) -> String {
    if prompting.marked() { mark_list(marks) } else { region_list(marks) }
}

/// The task's named rule categories (`safety_clearance`, ...), as the prompt states them.
fn constraint_line(constraints: &[String]) -> String {
    if constraints.is_empty() {
        return String::new();
    }
    let names: Vec<String> = constraints.iter().map(|c| c.replace('_', " ")).collect();
    format!("Task constraints: {}; say in your answer how each is met.\n", names.join(", "))
}

/// q_c ⊕ "Use numeric marks when referring to regions." (eq. 3.20), with the guardrails of
/// §3.2.4: safety and traffic rules, tool and workstation availability, abnormal states.
pub fn coarse_prompt(task: &str, marks: &MarkSet) -> String {
    coarse_prompt_for(task, &[], marks, Prompting::MarkedCot)
}

/// [`coarse_prompt`] with the task's constraints, in a prompting mode.
pub fn coarse_prompt_for(task: &str, constraints: &[String], marks: &MarkSet, prompting: Prompting) -> String {
    let ask = if prompting.chain_of_thought() {
        "List the marks you see in mark_inventory, assess priorities, give the resource distribution, then the \
         commands for the robots in the order they must run, each with the mark of the region it concerns as \
         roi_id, and list those marks in roi_ids."
    } else {
        "Decide directly, without explanation: give only the commands for the robots in the order they must run, \
         each with the mark of the region it concerns as roi_id, and list those marks in roi_ids; leave \
         mark_inventory and resource_distribution empty and priority_assessment a few words."
    };
    format!(
        "Global monitoring of the cell. Task: {task}\n\
         Constraints: (i) prioritise human safety and traffic rules for mobile robots; (ii) respect tool and \
         workstation availability for robot arms; (iii) report any abnormal workstation state in \
         priority_assessment.\n{}{ask}\n{}\n{USE_MARKS}",
        constraint_line(constraints),
        regions(marks, prompting)
    )
}

/// q_f^(r,t): the fine task template for a robot role and a task mode.
pub fn fine_template(robot: RobotRole, task: TaskMode) -> &'static str {
    match (robot, task) {
        (RobotRole::Navigation, TaskMode::Intersection) => {
            "Navigation at an intersection: choose where the mobile robot goes next; yield to people and crossing \
             traffic, keep to the marked lanes."
        }
        (RobotRole::Navigation, TaskMode::Docking) => {
            "Navigation, docking: choose the docking station or loading point the mobile robot docks at; approach \
             only if it is free of people and obstacles."
        }
        (RobotRole::Navigation, TaskMode::Zone) => {
            "Navigation to a zone: choose the free area of the zone the mobile robot drives to; keep clear of \
             people and of the robot arms' workspaces."
        }
        (RobotRole::Manipulation, TaskMode::Assembly) => {
            "Manipulation, assembly: choose the part the robot arm handles next to continue the assembly; use \
             only parts and fixtures that are present and free."
        }
        (RobotRole::Manipulation, TaskMode::Picking) => {
            "Manipulation, picking: choose the object the robot arm picks; only an object that is reachable and \
             not held by a person."
        }
        (RobotRole::Manipulation, TaskMode::Tool) => {
            "Manipulation with a tool: choose the tool the robot arm takes, or the part it applies the tool to; \
             respect which tools are available."
        }
        // A navigation mode given to an arm, or the reverse: keep the role's stance.
        (RobotRole::Navigation, _) => {
            "Navigation: choose the region the mobile robot goes to next; yield to people and keep to lanes."
        }
        (RobotRole::Manipulation, _) => {
            "Manipulation: choose the object or part the robot arm handles next; respect tool availability."
        }
    }
}

fn clip(text: &str) -> String {
    let mut out: String = text.chars().take(SUMMARY_TEXT_CHARS).collect();
    if out.len() < text.len() {
        out.push('…');
    }
    out
}

/// ψ(κ_c): the coarse reply compressed into a fixed-form summary (same reply, same text).
pub fn coarse_summary(reply: &CoarseReply) -> String {
    let resources: Vec<String> = reply
        .resource_distribution
        .iter()
        .map(|r| format!("{} at mark {} ({})", clip(&r.resource), r.mark_id, clip(&r.status)))
        .collect();
    let commands: Vec<String> = reply
        .commands
        .iter()
        .enumerate()
        .map(|(i, c)| format!("{}. [{:?}/{:?}] {} (mark {})", i + 1, c.robot, c.task, clip(&c.instruction), c.roi_id))
        .collect();
    format!(
        "Coarse summary. Priority: {}. Resources: {}. Commands: {}.",
        clip(&reply.priority_assessment),
        if resources.is_empty() { "none".into() } else { resources.join("; ") },
        if commands.is_empty() { "none".into() } else { commands.join(" ") }
    )
}

/// ψ(κ_c) ⊕ q_f^(r,t) ⊕ "Return 'target_mark_id'." (eq. 3.21), for `command` on the fine view
/// of global mark `roi`, whose marks are `marks`.
pub fn fine_prompt(summary: &str, command: &Command, roi: u32, marks: &MarkSet) -> String {
    fine_prompt_for(summary, command, roi, &[], marks, Prompting::MarkedCot)
}

/// [`fine_prompt`] with the task's constraints, in a prompting mode.
pub fn fine_prompt_for(
    summary: &str,
    command: &Command,
    roi: u32,
    constraints: &[String],
    marks: &MarkSet,
    prompting: Prompting,
) -> String {
    let ask = if prompting.chain_of_thought() {
        "Reason step by step in parameters.note (what the view shows, which constraints apply, why the target), \
         then choose the action from the skill library and the mark it applies to."
    } else {
        "Decide directly, without explanation: choose the action from the skill library and the mark it applies \
         to; leave parameters.note empty."
    };
    format!(
        "{summary}\nThis close-up view shows global mark {roi}; its marks are numbered anew.\n{}\nCommand: {}\n{}{}\n\
         {ask} {RETURN_TARGET}",
        fine_template(command.robot, command.task),
        command.instruction,
        constraint_line(constraints),
        regions(marks, prompting)
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replies::ResourceNote;

    #[test]
    fn summary_is_deterministic_and_carries_order_and_marks() {
        let reply = CoarseReply {
            mark_inventory: vec![],
            priority_assessment: "gear tray at station 3 is empty".into(),
            resource_distribution: vec![ResourceNote { resource: "AGV".into(), mark_id: 5, status: "idle".into() }],
            commands: vec![
                Command {
                    robot: RobotRole::Navigation,
                    task: TaskMode::Docking,
                    instruction: "bring gears".into(),
                    roi_id: 5,
                },
                Command {
                    robot: RobotRole::Manipulation,
                    task: TaskMode::Assembly,
                    instruction: "resume".into(),
                    roi_id: 3,
                },
            ],
            roi_ids: vec![5, 3],
        };
        let summary = coarse_summary(&reply);
        assert_eq!(summary, coarse_summary(&reply.clone()));
        assert!(summary.contains("AGV at mark 5 (idle)"), "{summary}");
        let first = summary.find("1. [Navigation/Docking] bring gears (mark 5)").expect("first command");
        let second = summary.find("2. [Manipulation/Assembly] resume (mark 3)").expect("second command");
        assert!(first < second);
        let long = CoarseReply { priority_assessment: "x".repeat(5000), ..reply };
        assert!(coarse_summary(&long).len() < 1000, "free text is clipped");
    }

    #[test]
    fn coarse_prompt_ends_with_the_mark_sentence() {
        let marks = MarkSet {
            source_id: "g".into(),
            timestamp_ns: 0,
            image_width: 10,
            image_height: 10,
            parent_mark_id: None,
            parent_from_view: cellflow_schemas::ViewTransform::IDENTITY,
            view_source: cellflow_schemas::ViewSource::Whole,
            marks: vec![],
        };
        let prompt = coarse_prompt("the gear pump line stopped", &marks);
        assert!(prompt.ends_with(USE_MARKS));
        assert!(prompt.contains("the gear pump line stopped"));
    }

    #[test]
    fn raw_modes_list_boxes_and_decision_mode_asks_for_no_reasoning() {
        let marks = crate::grounding::tests::squares(2, None);
        let constraints = vec!["safety_clearance".to_string()];
        let marked = coarse_prompt_for("t", &constraints, &marks, Prompting::MarkedCot);
        assert!(marked.contains("The marks drawn on this image are: 1, 2.") && marked.contains("safety clearance"));
        let raw = coarse_prompt_for("t", &constraints, &marks, Prompting::RawCot);
        assert!(raw.contains("1 [0, 0, 10, 10]; 2 [10, 0, 20, 10]"), "{raw}");
        assert!(raw.contains("mark_inventory, assess priorities"));
        let decision = coarse_prompt_for("t", &constraints, &marks, Prompting::RawDecision);
        assert!(decision.contains("without explanation") && !decision.contains("assess priorities"));
        assert_eq!(Prompting::RawDecision.system(), SYSTEM_RAW);
        for name in Prompting::NAMES {
            assert_eq!(Prompting::parse(name).unwrap().name(), *name);
        }
    }
}
