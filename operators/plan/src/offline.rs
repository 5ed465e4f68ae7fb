//! The offline planner: a deterministic fallback over the mark inventory, so that a graph runs
//! with no model endpoint. It is **not** reasoning and does not claim to be. What it does:
//! - ROIs: the global marks whose class names a robot (a mobile robot → navigation, an arm →
//!   manipulation, by the class lists given) and that have a fine view;
//! - order: navigation before manipulation (material moves before assembly resumes), then by
//!   how well the robot's class matches the task words, then by mark id;
//! - target: in each fine view, the mark whose class best matches the task words (ties: the
//!   larger mark, then the lower id); a view where no class matches any task word is refused;
//! - skill: from fixed keyword rules on the task and the target class (dock, navigate,
//!   assemble, inspect, replenish, pick).
//!
//! What it cannot do: read the images, notice anything the classes do not name, weigh safety
//! or resources, resolve ambiguity beyond word overlap, or plan more than one step per robot.
//! Task words are matched to class names by [`ClassMatcher`]; the lexical matcher here is the
//! default, and a text-encoder matcher (embeddings of `vision/lseg`'s encoder) can replace it.

use std::collections::BTreeMap;

use cellflow_schemas::{Mark, MarkSet};

use crate::grounding::resolve_target;
use crate::plan::{Plan, PlanRefusal, PlanStatus, PlanStep, RobotRole, Skill, TaskMode};

/// How similar a task text is to a class name, in 0..=1.
pub trait ClassMatcher {
    fn similarity(&self, task: &str, class: &str) -> f32;
    /// How the matcher works, for the plan's `planner` field and logs.
    fn describe(&self) -> &'static str;
}

/// Word overlap: the share of the class name's words that occur in the task, a word counting
/// when one is a prefix of the other and the shorter has at least 4 letters (`gears` ~ `gear`,
/// `assembly` ~ `assemble` do not match; `tray` ~ `trays` do).
#[derive(Clone, Copy, Debug, Default)]
pub struct LexicalMatcher;

fn words(text: &str) -> Vec<String> {
    text.split(|c: char| !c.is_alphanumeric()).filter(|w| !w.is_empty()).map(str::to_lowercase).collect()
}

fn same_word(a: &str, b: &str) -> bool {
    let (short, long) = if a.len() <= b.len() { (a, b) } else { (b, a) };
    short == long || (short.len() >= 4 && long.starts_with(short))
}

impl ClassMatcher for LexicalMatcher {
    fn similarity(&self, task: &str, class: &str) -> f32 {
        let task_words = words(task);
        let class_words = words(class);
        if class_words.is_empty() {
            return 0.0;
        }
        let hits = class_words.iter().filter(|c| task_words.iter().any(|t| same_word(t, c))).count();
        hits as f32 / class_words.len() as f32
    }
    fn describe(&self) -> &'static str {
        "lexical word overlap of task and class names"
    }
}

/// Which classes name which kind of robot.
#[derive(Clone, Debug)]
pub struct RobotClasses {
    pub navigation: Vec<String>,
    pub manipulation: Vec<String>,
}

impl Default for RobotClasses {
    fn default() -> RobotClasses {
        RobotClasses {
            navigation: ["agv", "mobile robot", "amr", "forklift"].map(String::from).to_vec(),
            manipulation: ["robot arm", "arm", "manipulator", "cobot"].map(String::from).to_vec(),
        }
    }
}

impl RobotClasses {
    fn role(&self, class: &str) -> Option<RobotRole> {
        let class = class.to_lowercase();
        if self.navigation.contains(&class) {
            Some(RobotRole::Navigation)
        } else if self.manipulation.contains(&class) {
            Some(RobotRole::Manipulation)
        } else {
            None
        }
    }
}

fn has_word(task: &str, stems: &[&str]) -> bool {
    words(task).iter().any(|w| stems.iter().any(|s| w.starts_with(s)))
}

/// The skill and task mode the fixed rules give a role, a task and a target class.
fn skill_for(role: RobotRole, task: &str, class: &str) -> (Skill, TaskMode) {
    match role {
        RobotRole::Navigation if has_word(class, &["dock", "station", "charg"]) => (Skill::Dock, TaskMode::Docking),
        RobotRole::Navigation if has_word(task, &["empty", "replenish", "refill", "shortage", "missing"]) => {
            (Skill::Replenish, TaskMode::Docking)
        }
        RobotRole::Navigation => (Skill::Navigate, TaskMode::Zone),
        RobotRole::Manipulation if has_word(task, &["assembl", "resume"]) => (Skill::Assemble, TaskMode::Assembly),
        RobotRole::Manipulation if has_word(task, &["inspect", "check"]) => (Skill::Inspect, TaskMode::Tool),
        RobotRole::Manipulation => (Skill::Pick, TaskMode::Picking),
    }
}

/// The offline planner.
pub struct OfflinePlanner<M: ClassMatcher = LexicalMatcher> {
    pub matcher: M,
    pub robots: RobotClasses,
}

impl<M: ClassMatcher> OfflinePlanner<M> {
    pub fn name(&self) -> String {
        format!("offline ({}; deterministic, no reasoning)", self.matcher.describe())
    }

    /// Plans `task` over the global inventory and the fine views' inventories.
    pub fn plan(&self, task: &str, global: &MarkSet, fine: &BTreeMap<u32, MarkSet>) -> Plan {
        self.plan_with_labels(task, global, fine, &BTreeMap::new())
    }

    /// [`OfflinePlanner::plan`], with label images of some fine views (keyed like `fine`) to
    /// check the targets against.
    pub fn plan_with_labels(
        &self,
        task: &str,
        global: &MarkSet,
        fine: &BTreeMap<u32, MarkSet>,
        labels: &BTreeMap<u32, Vec<u16>>,
    ) -> Plan {
        let name = self.name();
        let refuse = |stage: &str, reason: String| {
            Plan::refused(
                &name,
                &global.source_id,
                task,
                vec![PlanRefusal { stage: stage.into(), reasons: vec![reason] }],
            )
        };
        let mut rois: Vec<(RobotRole, f32, &Mark)> = global
            .marks
            .iter()
            .filter(|m| fine.contains_key(&m.id))
            .filter_map(|m| {
                let class = &m.class.as_ref()?.0;
                Some((self.robots.role(class)?, self.matcher.similarity(task, class), m))
            })
            .collect();
        if rois.is_empty() {
            return refuse(
                "coarse",
                "no global mark with a fine view is classed as a robot (navigation or manipulation classes)".into(),
            );
        }
        rois.sort_by(|a, b| {
            let rank = |r: RobotRole| if r == RobotRole::Navigation { 0 } else { 1 };
            rank(a.0).cmp(&rank(b.0)).then(b.1.total_cmp(&a.1)).then(a.2.id.cmp(&b.2.id))
        });

        let mut steps = Vec::new();
        for (role, _, robot) in &rois {
            let view = &fine[&robot.id];
            let stage = format!("fine (mark {})", robot.id);
            let best = view
                .marks
                .iter()
                .filter_map(|m| Some((self.matcher.similarity(task, &m.class.as_ref()?.0), m)))
                .filter(|(score, _)| *score > 0.0)
                .max_by(|a, b| a.0.total_cmp(&b.0).then(a.1.area.cmp(&b.1.area)).then(b.1.id.cmp(&a.1.id)));
            let Some((_, target_mark)) = best else {
                return refuse(
                    &stage,
                    format!("no class of the close-up view of mark {} matches a word of the task", robot.id),
                );
            };
            let class = target_mark.class.as_ref().map(|(c, _)| c.as_str()).unwrap_or_default();
            let (skill, mode) = skill_for(*role, task, class);
            let view_labels = labels.get(&robot.id).map(|ids| crate::grounding::MarkLabels {
                width: view.image_width,
                height: view.image_height,
                ids,
            });
            let target = match resolve_target(view, target_mark.id, view_labels) {
                Ok(target) => target,
                Err(reason) => return refuse(&stage, reason),
            };
            let robot_class = robot.class.as_ref().map(|(c, _)| c.as_str()).unwrap_or_default();
            steps.push(PlanStep {
                order: steps.len() as u32 + 1,
                skill,
                robot: *role,
                task: mode,
                target,
                resources: vec![format!("{robot_class} (mark {})", robot.id)],
                destination: None,
                instruction: format!("{} the {class} (offline rule)", skill.name()),
            });
        }
        Plan {
            status: PlanStatus::Grounded,
            planner: name.clone(),
            source_id: global.source_id.clone(),
            task: task.into(),
            roi_ids: rois.iter().map(|(_, _, m)| m.id).collect(),
            steps,
            refusals: vec![],
        }
    }
}

impl Default for OfflinePlanner<LexicalMatcher> {
    fn default() -> Self {
        OfflinePlanner { matcher: LexicalMatcher, robots: RobotClasses::default() }
    }
}

#[cfg(test)]
mod tests {
    use cellflow_schemas::ViewTransform;

    use super::*;

    fn view(parent: Option<u32>, classes: &[Option<&str>]) -> MarkSet {
        MarkSet {
            source_id: "v".into(),
            timestamp_ns: 0,
            image_width: 10 * classes.len() as u32,
            image_height: 10,
            parent_mark_id: parent,
            parent_from_view: ViewTransform::IDENTITY,
            marks: classes
                .iter()
                .enumerate()
                .map(|(i, class)| {
                    let i = i as u32;
                    Mark {
                        id: i + 1,
                        mask_index: i,
                        level: 5,
                        area: 100 - i,
                        bbox: [10 * i, 0, 10 * i + 10, 10],
                        centroid: [10.0 * i as f32 + 4.5, 4.5],
                        label_point: [10 * i + 4, 4],
                        class: class.map(|c| (c.to_string(), 0.9)),
                    }
                })
                .collect(),
        }
    }

    #[test]
    fn gear_shortage_sends_the_agv_first_then_the_arm_assembles() {
        let global = view(None, &[Some("robot arm"), Some("agv"), Some("gear tray"), None]);
        let fine = BTreeMap::from([
            (1, view(Some(1), &[Some("table"), Some("gear"), Some("shaft")])),
            (2, view(Some(2), &[Some("floor"), Some("gear tray")])),
        ]);
        let task = "The gear tray at the assembly station is empty; resume the assembly of the pump.";
        let plan = OfflinePlanner::default().plan(task, &global, &fine);
        assert_eq!(plan.status, PlanStatus::Grounded, "{:?}", plan.refusals);
        assert_eq!(plan.roi_ids, vec![2, 1], "navigation before manipulation");
        let summary: Vec<(Skill, u32, Option<u32>)> =
            plan.steps.iter().map(|s| (s.skill, s.target.mark_id, s.target.view_of_mark)).collect();
        assert_eq!(summary, vec![(Skill::Replenish, 2, Some(2)), (Skill::Assemble, 2, Some(1))]);
        assert!(plan.planner.starts_with("offline") && plan.planner.contains("no reasoning"));
        // Deterministic: the same inputs give the same plan.
        assert_eq!(OfflinePlanner::default().plan(task, &global, &fine), plan);
    }

    #[test]
    fn it_refuses_what_it_cannot_match() {
        let global = view(None, &[Some("robot arm")]);
        let fine = BTreeMap::from([(1, view(Some(1), &[Some("bolt"), None]))]);
        let plan = OfflinePlanner::default().plan("pick the gear", &global, &fine);
        assert_eq!(plan.status, PlanStatus::Refused);
        assert!(plan.refusals[0].reasons[0].contains("no class"), "{:?}", plan.refusals);
        let no_robot = OfflinePlanner::default().plan("pick the gear", &view(None, &[Some("gear")]), &BTreeMap::new());
        assert_eq!(no_robot.status, PlanStatus::Refused);
    }

    #[test]
    fn lexical_matching_counts_class_words_found_in_the_task() {
        let m = LexicalMatcher;
        assert_eq!(m.similarity("bring the gears", "gear"), 1.0);
        assert_eq!(m.similarity("bring the gears", "gear tray"), 0.5);
        assert_eq!(m.similarity("bring the gears", "arm"), 0.0);
        assert_eq!(m.similarity("x", ""), 0.0);
    }
}
