//! The coarse-to-fine vision-grounded CoT planner of §3.2.4:
//! 1. coarse: κ_c = f_c(q_c, Ω_c) on the marked global image (eqs. 3.7, 3.20);
//! 2. R = Sel(roi_ids) (eq. 3.8), the ROIs in the order the commands first name them;
//! 3. fine: for each command, h = f_f(q_f^(r,t), Ω_f(g), ψ(κ_c), m(g)) on the marked fine view
//!    of its ROI (eqs. 3.11, 3.21, 3.22);
//! 4. P: one step per accepted h, in command order (the precedence (𝒯, ≺)), its target bound
//!    to a mark and a pixel inside it (eq. 3.23).
//!
//! Every reply passes the grounding contract ([`crate::grounding`]) or goes back to the model
//! with the reason, at most `max_repairs` times; a stage still failing refuses the whole plan
//! (a partial plan would break the precedence the commands set).
//!
//! The fine views are made upstream for every candidate ROI (the graph is acyclic: roi-view
//! cannot wait for this node's choice), and Sel picks among them; a selection without a view
//! is a grounding violation fed back to the model.

use std::collections::BTreeMap;

use cellflow_llm_client::node_params::NodeSettings;
use cellflow_llm_client::{ChatClient, ChatMessage, ContentPart, StructuredError, StructuredFormat, Validated};
use cellflow_schemas::MarkSet;

use crate::grounding::{MarkLabels, check_coarse, check_fine, resolve_target};
use crate::plan::{Plan, PlanRefusal, PlanStatus, PlanStep, PlannerTrace, StageTrace};
use crate::prompts::{self, SYSTEM};
use crate::replies::{CoarseReply, FineReply};

/// One marked view: the encoded marked image (Ω), its inventory (ℳ), and optionally its label
/// image (per pixel the id of the mark covering it, row-major), against which targets are
/// checked to lie inside their masks.
#[derive(Clone, Debug)]
pub struct MarkedView {
    pub image: ContentPart,
    pub marks: MarkSet,
    pub labels: Option<Vec<u16>>,
}

impl MarkedView {
    /// The label image as the grounding check takes it.
    pub fn mark_labels(&self) -> Option<MarkLabels<'_>> {
        self.labels.as_deref().map(|ids| MarkLabels {
            width: self.marks.image_width,
            height: self.marks.image_height,
            ids,
        })
    }
}

/// What a planner run produced: the plan (grounded or refused) and the trace of every stage.
#[derive(Clone, Debug)]
pub struct PlannerRun {
    pub plan: Plan,
    pub trace: PlannerTrace,
}

/// The coarse-to-fine planner: a client, the node's request settings, the reply formats.
pub struct CoarseToFine {
    client: ChatClient,
    settings: NodeSettings,
    max_repairs: u32,
    coarse_format: StructuredFormat<CoarseReply>,
    fine_format: StructuredFormat<FineReply>,
}

/// The planner name written into plans and logs.
pub fn planner_name(settings: &NodeSettings) -> String {
    format!("coarse-to-fine ({})", settings.describe())
}

impl CoarseToFine {
    pub fn new(client: ChatClient, settings: NodeSettings, max_repairs: u32) -> CoarseToFine {
        CoarseToFine {
            client,
            settings,
            max_repairs,
            coarse_format: StructuredFormat::new("coarse_reply").expect("the coarse reply type has a schema"),
            fine_format: StructuredFormat::new("fine_reply").expect("the fine reply type has a schema"),
        }
    }

    fn system(&self, instruction: String) -> String {
        format!("{SYSTEM}\n{instruction}")
    }

    /// Runs one stage: the request, the repairs, the trace entry.
    fn stage<T, F>(
        &self,
        stage: String,
        format: &StructuredFormat<T>,
        prompt: String,
        image: &ContentPart,
        check: F,
        trace: &mut PlannerTrace,
    ) -> Result<Validated<T>, PlanRefusal>
    where
        T: serde::de::DeserializeOwned,
        F: FnMut(&T) -> Result<(), String>,
    {
        let system = self.system(format.instruction());
        let request = self.settings.request(vec![
            ChatMessage::system(system.clone()),
            ChatMessage::user_with_images(prompt.clone(), vec![image.clone()]),
        ]);
        let result = self.client.complete_structured(request, format, self.max_repairs, check);
        let (reply, rejections, keys, outcome) = match result {
            Ok(done) => {
                let keys = done.exchanges.iter().map(|e| e.key.clone()).collect();
                (done.json.to_string(), done.rejections.clone(), keys, Ok(done))
            }
            Err(StructuredError::Refused { rejections, exchanges, .. }) => {
                let reasons = rejections.iter().map(|r| r.reason.clone()).collect();
                let keys = exchanges.iter().map(|e| e.key.clone()).collect();
                (String::new(), rejections, keys, Err(PlanRefusal { stage: stage.clone(), reasons }))
            }
            Err(other) => (
                String::new(),
                vec![],
                vec![],
                Err(PlanRefusal { stage: stage.clone(), reasons: vec![format!("no reply from the model: {other}")] }),
            ),
        };
        trace.stages.push(StageTrace { stage, system, prompt, reply, rejections, exchange_keys: keys });
        outcome
    }

    /// Plans `task` on the marked global view and the fine views of candidate ROIs (keyed by
    /// the global mark each was cut around).
    pub fn plan(&self, task: &str, global: &MarkedView, fine: &BTreeMap<u32, MarkedView>) -> PlannerRun {
        let name = planner_name(&self.settings);
        let source = global.marks.source_id.clone();
        let refuse = |refusal: PlanRefusal, trace: PlannerTrace| PlannerRun {
            plan: Plan::refused(&name, &source, task, vec![refusal]),
            trace,
        };
        let mut trace = PlannerTrace::default();

        let views: Vec<u32> = fine.keys().copied().collect();
        let coarse = match self.stage(
            "coarse".into(),
            &self.coarse_format,
            prompts::coarse_prompt(task, &global.marks),
            &global.image,
            |reply: &CoarseReply| check_coarse(reply, &global.marks, Some(&views)),
            &mut trace,
        ) {
            Ok(done) => done.value,
            Err(refusal) => return refuse(refusal, trace),
        };

        // Sel(roi_ids) (eq. 3.8): each ROI once, in the order the model listed them.
        let mut roi_ids: Vec<u32> = Vec::new();
        for &id in &coarse.roi_ids {
            if !roi_ids.contains(&id) {
                roi_ids.push(id);
            }
        }
        let summary = prompts::coarse_summary(&coarse);
        let mut steps = Vec::new();
        for command in &coarse.commands {
            let stage = format!("fine (mark {})", command.roi_id);
            let Some(view) = fine.get(&command.roi_id) else {
                let reason = format!("no close-up view of mark {}", command.roi_id);
                return refuse(PlanRefusal { stage, reasons: vec![reason] }, trace);
            };
            let prompt = prompts::fine_prompt(&summary, command, command.roi_id, &view.marks);
            let fine_reply = match self.stage(
                stage.clone(),
                &self.fine_format,
                prompt,
                &view.image,
                |reply: &FineReply| check_fine(reply, &view.marks),
                &mut trace,
            ) {
                Ok(done) => done.value,
                Err(refusal) => return refuse(refusal, trace),
            };
            let target = resolve_target(&view.marks, fine_reply.target_mark_id, view.mark_labels());
            let destination = fine_reply
                .parameters
                .destination_mark_id
                .map(|id| resolve_target(&view.marks, id, view.mark_labels()))
                .transpose();
            let (target, destination) = match (target, destination) {
                (Ok(t), Ok(d)) => (t, d),
                (Err(reason), _) | (_, Err(reason)) => {
                    return refuse(PlanRefusal { stage, reasons: vec![reason] }, trace);
                }
            };
            steps.push(PlanStep {
                order: steps.len() as u32 + 1,
                skill: fine_reply.action,
                robot: command.robot,
                task: command.task,
                target,
                resources: fine_reply.parameters.resources.clone(),
                destination,
                instruction: command.instruction.clone(),
            });
        }
        if steps.is_empty() {
            return refuse(
                PlanRefusal {
                    stage: "coarse".into(),
                    reasons: vec!["the coarse reply gives no command to plan".into()],
                },
                trace,
            );
        }
        PlannerRun {
            plan: Plan {
                status: PlanStatus::Grounded,
                planner: name.clone(),
                source_id: source.clone(),
                task: task.into(),
                roi_ids,
                steps,
                refusals: vec![],
            },
            trace,
        }
    }
}
