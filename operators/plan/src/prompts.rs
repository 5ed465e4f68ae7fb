//! The prompt library of §3.2.4: the system instruction S_sys, the coarse "global monitoring"
//! template q_c (eq. 3.20), the fine templates q_f^(r,t) for navigation and manipulation in
//! each task mode (eq. 3.21), and ψ(κ_c), the deterministic summary of the coarse reply that
//! conditions every fine prompt.

use cellflow_schemas::MarkSet;

use crate::plan::{RobotRole, TaskMode};
use crate::replies::{CoarseReply, Command};

/// S_sys: JSON only, and the numeric-mark convention.
pub const SYSTEM: &str = "You are the task planner of a manufacturing cell. Every image you see has its regions \
outlined and labelled with numbers (marks). Refer to regions only by the numbers drawn on the image you are \
given; never use a number that is not drawn there. Respond with JSON only.";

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

/// q_c ⊕ "Use numeric marks when referring to regions." (eq. 3.20), with the guardrails of
/// §3.2.4: safety and traffic rules, tool and workstation availability, abnormal states.
pub fn coarse_prompt(task: &str, marks: &MarkSet) -> String {
    format!(
        "Global monitoring of the cell. Task: {task}\n\
         Constraints: (i) prioritise human safety and traffic rules for mobile robots; (ii) respect tool and \
         workstation availability for robot arms; (iii) report any abnormal workstation state in \
         priority_assessment.\n\
         List the marks you see in mark_inventory, assess priorities, give the resource distribution, then the \
         commands for the robots in the order they must run, each with the mark of the region it concerns as \
         roi_id, and list those marks in roi_ids.\n{}\n{USE_MARKS}",
        mark_list(marks)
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
    format!(
        "{summary}\nThis close-up view shows global mark {roi}; its marks are numbered anew.\n{}\nCommand: {}\n{}\n\
         Choose the action from the skill library and the mark it applies to. {RETURN_TARGET}",
        fine_template(command.robot, command.task),
        command.instruction,
        mark_list(marks)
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
            marks: vec![],
        };
        let prompt = coarse_prompt("the gear pump line stopped", &marks);
        assert!(prompt.ends_with(USE_MARKS));
        assert!(prompt.contains("the gear pump line stopped"));
    }
}
