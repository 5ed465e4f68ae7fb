//! `plan/offline`: the offline planner as a node of its own ([`crate::offline`]): mark
//! inventories in, a plan in the same `cellflow/Plan` schema out, with no model and no network.
//! It matches task words to mark classes; it does not read images and does not reason, and
//! every plan and log line it makes says "offline".

use std::collections::{BTreeMap, VecDeque};

use cellflow_api::schemas::{MarkSet, MarkSetView, Structured, type_names};
use cellflow_api::{
    InitContext, Input, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError, ParamSpec,
    ParamType, Params, PortSpec, PortType,
};

use crate::offline::{LexicalMatcher, OfflinePlanner, RobotClasses};
use crate::plan::{PLAN, PlanStatus};

pub struct Offline {
    planner: OfflinePlanner,
    task: String,
    fine_views: usize,
    global: Option<MarkSet>,
    pending: VecDeque<MarkSet>,
    fine: BTreeMap<u32, MarkSet>,
}

impl Offline {
    fn run(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let Some(global) = self.global.take() else { return Ok(()) };
        let fine = std::mem::take(&mut self.fine);
        let plan = self.planner.plan(&self.task, &global, &fine);
        let stamp = global.timestamp_ns;
        match plan.status {
            PlanStatus::Grounded => {
                out.log(LogLevel::Info, format!("offline planner: {} steps (no model consulted)", plan.steps.len()));
                out.send("plan", Structured::encode(PLAN, &plan, stamp)?)?;
            }
            PlanStatus::Refused => {
                let reasons: Vec<String> = plan.refusals.iter().flat_map(|r| r.reasons.clone()).collect();
                out.log(LogLevel::Warn, format!("offline planner refused: {}", reasons.join("; ")));
                out.send("refusal", Structured::encode(PLAN, &plan, stamp)?)?;
            }
        }
        Ok(())
    }
}

impl Operator for Offline {
    fn spec() -> OperatorSpec {
        OperatorSpec::new(
            "plan/offline",
            OperatorKind::Transform,
            "Offline planner: matches task words to mark classes, deterministic, no model (a fallback, not reasoning)",
        )
        .input(PortSpec::new(
            "global_marks",
            PortType::Named(type_names::MARK_SET),
            "the global view's marks, with classes",
        ))
        .input(PortSpec::new(
            "fine_marks",
            PortType::Named(type_names::MARK_SET),
            "the fine views' marks, with classes, each naming its parent mark",
        ))
        .output(PortSpec::new("plan", PortType::Named(PLAN), "a grounded plan"))
        .output(PortSpec::new("refusal", PortType::Named(PLAN), "a refused plan with its reason, and no steps"))
        .param(ParamSpec::required("task", ParamType::String, "the task in words; its words are matched to classes"))
        .param(ParamSpec::with_default(
            "fine_views",
            ParamType::Int { min: Some(0), max: Some(1000) },
            0i64,
            "plan once this many fine views arrived; 0: plan when the inputs end",
        ))
        .param(ParamSpec::with_default(
            "navigation_classes",
            ParamType::StringList { len: cellflow_api::ListLen::any() },
            ["agv", "mobile robot", "amr", "forklift"],
            "classes that are mobile robots",
        ))
        .param(ParamSpec::with_default(
            "manipulation_classes",
            ParamType::StringList { len: cellflow_api::ListLen::any() },
            ["robot arm", "arm", "manipulator", "cobot"],
            "classes that are robot arms",
        ))
    }

    fn new(params: &Params, _ctx: &InitContext) -> Result<Offline, OperatorError> {
        let task = params.str("task")?.trim().to_string();
        if task.is_empty() {
            return Err(ParamError::Invalid { name: "task".into(), reason: "is empty".into() }.into());
        }
        let lower = |list: Vec<String>| list.into_iter().map(|c| c.to_lowercase()).collect();
        let robots = RobotClasses {
            navigation: lower(params.str_list("navigation_classes")?),
            manipulation: lower(params.str_list("manipulation_classes")?),
        };
        Ok(Offline {
            planner: OfflinePlanner { matcher: LexicalMatcher, robots },
            task,
            fine_views: params.usize("fine_views")?,
            global: None,
            pending: VecDeque::new(),
            fine: BTreeMap::new(),
        })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let marks = MarkSetView::parse(input.message)?.to_owned();
        match input.port {
            "global_marks" => self.global = Some(marks),
            _ => self.pending.push_back(marks),
        }
        while let Some(view) = self.pending.pop_front() {
            let Some(parent) = view.parent_mark_id else {
                return Err(OperatorError::BadInput(format!(
                    "input `fine_marks`: mark set of `{}` names no parent mark",
                    view.source_id
                )));
            };
            self.fine.insert(parent, view);
        }
        if self.global.is_some() && self.fine_views > 0 && self.fine.len() >= self.fine_views {
            self.run(out)?;
        }
        Ok(())
    }

    fn on_stop(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        self.run(out)
    }
}
