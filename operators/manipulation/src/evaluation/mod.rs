//! A sensor-like evaluation set for the chapter 5 back end (`manipulation/geometry` →
//! `manipulation/contact-pose` → `manipulation/trajectory`) with the true affordance labels.
//!
//! Each sample is one of the four tasks of thesis Table 5.4 ([`Task`]): a tool and a part with
//! randomised shapes and poses (parts tilted up to 15°), seen by a simulated depth camera from
//! one viewpoint ([`ViewKind::Partial`]) or two ([`ViewKind::Full`]): ray-cast depth with
//! noise σ from 0.5 to 2 mm along each ray, flying-pixel outliers, normals estimated per view by
//! k-NN PCA and turned towards the camera, at most 3000 points per object. The ground truth of
//! the functional points, directions, axes and tangents comes from the analytic shapes.
//! [`evaluate`] runs the back end on a sample exactly as the operators chain it (elements
//! through their wire form) and scores the grasp, contact and operate stages with 5 mm / 5°
//! tolerances ([`scoring`]).
//!
//! The set is deterministic: a seed and an index give the same cloud on every machine. The
//! `ch5_eval` example prints the per-task table; a test runs a bounded set.

pub mod random;
pub mod scoring;
pub mod sensor;
pub mod solids;
pub mod tasks;

use std::collections::BTreeMap;
use std::fmt::Write as _;

pub use scoring::{StageError, Tolerance};
pub use tasks::{Sample, SceneOptions, Task, ViewKind, generate};

use crate::geometry::GeometryOptions;
use crate::geometry::labelled_cloud::{LabelledCloudOptions, LabelledPoints, tool_and_part_elements};
use crate::geometry::message::SceneElements;
use crate::task::{TaskParams, plan_from_contact, solve_contact};
use cellflow_api::schemas::{GeometricElementsMsg, PoseMsg};

/// The back end's result on one sample, stage by stage.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    pub grasp: Option<StageError>,
    pub contact: Option<StageError>,
    pub operate: Option<StageError>,
    /// The first refusal: which stage refused and its message.
    pub refusal: Option<(&'static str, String)>,
}

impl Outcome {
    pub fn passed(&self, tolerance: &Tolerance) -> [bool; 3] {
        [self.grasp, self.contact, self.operate].map(|e| e.is_some_and(|e| e.passes(tolerance)))
    }
}

/// Runs `manipulation/geometry`, `manipulation/contact-pose` and `manipulation/trajectory` on
/// `sample` (their library calls, with the elements through their wire form as the graph sends
/// them) and measures each stage against the truth.
pub fn evaluate(sample: &Sample) -> Outcome {
    let function = sample.task.function();
    let points = LabelledPoints { xyz: &sample.xyz, normal: Some(&sample.normal), label: Some(&sample.label) };
    let options = LabelledCloudOptions { geometry: GeometryOptions::new(function), normal_k: 10 };
    let refused =
        |stage, message: String| Outcome { grasp: None, contact: None, operate: None, refusal: Some((stage, message)) };
    let (tool, part) = match tool_and_part_elements(&points, &options) {
        Ok(elements) => elements,
        Err(e) => return refused("geometry", e.to_string()),
    };
    let msg = GeometricElementsMsg {
        function,
        tool: tool.to_msg(),
        part: part.to_msg(),
        world_from_tcp_observed: PoseMsg::from_isometry(&sample.world_from_tcp_observed),
        contact: None,
    };
    let wire: GeometricElementsMsg = match serde_json::to_string(&msg).and_then(|s| serde_json::from_str(&s)) {
        Ok(m) => m,
        Err(e) => return refused("geometry", format!("elements do not survive their wire form: {e}")),
    };
    let elements = match SceneElements::from_msg(&wire) {
        Ok(e) => e,
        Err(e) => return refused("geometry", format!("geometric elements: {e}")),
    };
    let mut outcome =
        Outcome { grasp: scoring::grasp_error(sample, &elements.tool), contact: None, operate: None, refusal: None };
    let params = TaskParams { screw_mode: sample.task.screw_mode(), ..TaskParams::default() };
    let contact = match solve_contact(function, &elements.tool, &elements.part, &params) {
        Ok(c) => c,
        Err(e) => {
            outcome.refusal = Some(("contact-pose", e.to_string()));
            return outcome;
        }
    };
    outcome.contact = Some(scoring::contact_error(sample, &elements.tool, &contact));
    match plan_from_contact(
        function,
        &elements.tool,
        &elements.part,
        contact,
        &elements.world_from_tcp_observed,
        &params,
    ) {
        Ok(motion) => outcome.operate = Some(scoring::operate_error(sample, &elements.tool, &motion)),
        Err(e) => outcome.refusal = Some(("trajectory", e.to_string())),
    }
    outcome
}

/// Stage success counts of one task and view.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TaskScore {
    pub samples: usize,
    /// Grasp, contact, operate.
    pub passed: [usize; 3],
    /// All three stages.
    pub overall: usize,
    /// Refusals by stage, with the first message of each.
    pub refusals: BTreeMap<&'static str, (usize, String)>,
    /// The sum of each stage's distance and angle errors over the samples that produced them
    /// (for medians and means in reports).
    pub errors: [Vec<StageError>; 3],
}

impl TaskScore {
    pub fn add(&mut self, outcome: &Outcome, tolerance: &Tolerance) {
        self.samples += 1;
        let passed = outcome.passed(tolerance);
        for (k, p) in passed.iter().enumerate() {
            self.passed[k] += usize::from(*p);
        }
        self.overall += usize::from(passed.iter().all(|p| *p));
        for (k, e) in [outcome.grasp, outcome.contact, outcome.operate].iter().enumerate() {
            if let Some(e) = e {
                self.errors[k].push(*e);
            }
        }
        if let Some((stage, message)) = &outcome.refusal {
            let entry = self.refusals.entry(stage).or_insert((0, message.clone()));
            entry.0 += 1;
        }
    }

    /// The mean of the three stage success rates.
    pub fn stage_average(&self) -> f64 {
        if self.samples == 0 {
            return 0.0;
        }
        self.passed.iter().sum::<usize>() as f64 / (3 * self.samples) as f64
    }
}

/// The scores of a set: per view, per task.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SetScore {
    pub scores: BTreeMap<(u8, u8), (ViewKind, Task, TaskScore)>,
}

impl SetScore {
    fn key(view: ViewKind, task: Task) -> (u8, u8) {
        let v = ViewKind::ALL.iter().position(|k| *k == view).unwrap_or(0) as u8;
        let t = Task::ALL.iter().position(|k| *k == task).unwrap_or(0) as u8;
        (v, t)
    }

    pub fn add(&mut self, view: ViewKind, task: Task, outcome: &Outcome, tolerance: &Tolerance) {
        let entry = self.scores.entry(SetScore::key(view, task)).or_insert((view, task, TaskScore::default()));
        entry.2.add(outcome, tolerance);
    }

    pub fn task(&self, view: ViewKind, task: Task) -> Option<&TaskScore> {
        self.scores.get(&SetScore::key(view, task)).map(|(_, _, s)| s)
    }

    /// The average stage success of a view over its tasks (Table 5.4's "Average").
    pub fn stage_average(&self, view: ViewKind) -> f64 {
        let tasks: Vec<&TaskScore> = self.scores.values().filter(|(v, _, _)| *v == view).map(|(_, _, s)| s).collect();
        if tasks.is_empty() {
            return 0.0;
        }
        tasks.iter().map(|s| s.stage_average()).sum::<f64>() / tasks.len() as f64
    }

    /// The table: one row per task and view, stage successes, overall and refusals.
    pub fn table(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "{:<8} {:<36} {:>7} {:>7} {:>7} {:>7} {:>8} {:>8}",
            "view", "task", "grasp", "contact", "operate", "overall", "average", "refused"
        );
        for view in ViewKind::ALL {
            for task in Task::ALL {
                let Some(s) = self.task(view, task) else { continue };
                let frac = |k: usize| format!("{k}/{}", s.samples);
                let refused: usize = s.refusals.values().map(|(n, _)| n).sum();
                let _ = writeln!(
                    out,
                    "{:<8} {:<36} {:>7} {:>7} {:>7} {:>7} {:>7.1}% {:>8}",
                    view.name(),
                    task.name(),
                    frac(s.passed[0]),
                    frac(s.passed[1]),
                    frac(s.passed[2]),
                    frac(s.overall),
                    100.0 * s.stage_average(),
                    refused
                );
            }
            if self.scores.values().any(|(v, _, _)| *v == view) {
                let _ = writeln!(
                    out,
                    "{:<8} {:<36} average stage success {:.1}%",
                    view.name(),
                    "all tasks",
                    100.0 * self.stage_average(view)
                );
            }
        }
        out
    }

    /// Each refusal kind with its count and first message.
    pub fn refusal_summary(&self) -> String {
        let mut out = String::new();
        for (view, task, s) in self.scores.values() {
            for (stage, (n, message)) in &s.refusals {
                let _ = writeln!(out, "{} / {}: {stage} refused {n}×, first: {message}", view.name(), task.name());
            }
        }
        out
    }
}

/// Generates and evaluates `samples` samples of every task in every view.
pub fn run_set(options: &SceneOptions, samples: usize, tolerance: &Tolerance) -> SetScore {
    let mut score = SetScore::default();
    for view in ViewKind::ALL {
        for task in Task::ALL {
            for index in 0..samples {
                let sample = generate(task, view, index, options);
                score.add(view, task, &evaluate(&sample), tolerance);
            }
        }
    }
    score
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_seed_and_an_index_give_the_same_cloud() {
        let options = SceneOptions::default();
        let a = generate(Task::SpannerBolt, ViewKind::Partial, 3, &options);
        let b = generate(Task::SpannerBolt, ViewKind::Partial, 3, &options);
        assert_eq!(a.xyz, b.xyz);
        assert_eq!(a.label, b.label);
        assert_eq!(a.part.contact, b.part.contact);
        let c = generate(Task::SpannerBolt, ViewKind::Partial, 4, &options);
        assert_ne!(a.xyz, c.xyz);
        // The full view adds a second camera to the same scene.
        let full = generate(Task::SpannerBolt, ViewKind::Full, 3, &options);
        assert_eq!(full.part, a.part);
        assert!(full.xyz.len() > a.xyz.len());
    }

    #[test]
    fn every_sample_has_both_objects_labelled_and_its_noise_in_range() {
        let options = SceneOptions::default();
        for task in Task::ALL {
            let s = generate(task, ViewKind::Full, 0, &options);
            assert!((0.0005..0.002).contains(&s.depth_sigma));
            assert!(s.part.tilt_deg <= 15.0);
            let labels = |role: u16| s.label.iter().filter(|l| **l / 100 == role).count();
            assert!(labels(0) > 500 && labels(1) > 100, "{task:?}: {} tool, {} part", labels(0), labels(1));
            assert!(labels(0) <= options.max_points_per_object && labels(1) <= options.max_points_per_object);
            let function = |role: u16| s.label.iter().filter(|l| **l == role * 100 + task.function().index()).count();
            assert!(
                function(0) >= 10 && function(1) >= 10,
                "{task:?}: {} and {} functional points",
                function(0),
                function(1)
            );
        }
    }

    #[test]
    fn noise_free_hammering_scores_every_stage() {
        // Without noise and outliers the elements of a hammer and a nail are exact enough for
        // all three stages: the truth and the scoring agree with each other.
        let mut options = SceneOptions::default();
        options.depth_sigma = (0.0, 0.0);
        options.outlier_fraction = (0.0, 0.0);
        let tolerance = Tolerance::default();
        for index in 0..3 {
            let sample = generate(Task::HammerNail, ViewKind::Partial, index, &options);
            let outcome = evaluate(&sample);
            assert_eq!(outcome.passed(&tolerance), [true; 3], "#{index}: {outcome:?}");
        }
    }

    #[test]
    fn a_partial_view_of_a_hexagon_head_is_fitted_as_a_prism() {
        // One camera sees one to three flats of a bolt head, and the top plane's points pull the
        // region's centroid towards the seen side: the flats still face outwards from it, so the
        // head is fitted as a regular polygon whose centre lies on the bolt's axis (it was once
        // taken for a thin region, its centre on the seen flats, 5–10 mm off).
        let options = SceneOptions::default();
        for index in [0, 4, 5, 8] {
            let s = generate(Task::SpannerBolt, ViewKind::Partial, index, &options);
            let points = LabelledPoints { xyz: &s.xyz, normal: Some(&s.normal), label: Some(&s.label) };
            let options = LabelledCloudOptions { geometry: GeometryOptions::new(s.task.function()), normal_k: 10 };
            let (_, part) = tool_and_part_elements(&points, &options).expect("elements");
            assert_eq!(part.shape, crate::geometry::ContactShape::Prism, "#{index}");
            assert!(part.half_width.is_some(), "#{index}: no half width");
            let off = (part.contact_centre - s.part.contact).norm();
            assert!(off < 0.002, "#{index}: centre {:.1} mm off the bolt's", off * 1000.0);
        }
    }

    #[test]
    fn a_bounded_set_meets_the_stage_success_bars() {
        // A small slice of the `ch5_eval` set (its full size is the example's): average stage
        // success with true labels at least 90 % on full views and 80 % on partial ones.
        let score = run_set(&SceneOptions::default(), 4, &Tolerance::default());
        let (full, partial) = (score.stage_average(ViewKind::Full), score.stage_average(ViewKind::Partial));
        assert!(full >= 0.90 && partial >= 0.80, "full {full:.3}, partial {partial:.3}\n{}", score.table());
    }
}
