//! `plan/coarse-to-fine`: the chapter 3 planner node (named `planner` in the graphs). It takes
//! the marked global image with its `MarkSet` and the marked fine views of candidate ROIs with
//! theirs, runs the coarse and fine stages against a model or a cassette
//! ([`crate::coarse_to_fine`]), and sends a grounded plan on `plan` or a refused one on
//! `refusal`, with the prompts and replies on `trace`.
//!
//! With mode `auto` (the default) and neither `endpoint` nor `cassette` set, it plans with the
//! offline planner ([`crate::offline`]) instead, and says so in the plan and the log.
//!
//! Fine images, fine mark sets and (when `fine_labels` is wired) fine label images are paired
//! in arrival order (one marks node makes them); each fine mark set names the global mark its
//! view was cut around. With label images, every target pixel is checked against the mask. The planner runs when
//! `fine_views` views have arrived, or when its inputs end.

use std::collections::{BTreeMap, VecDeque};

use cellflow_api::schemas::{ImageView, MarkSetView, MessageBuf, RgbdFrameView, Structured, type_names};
use cellflow_api::{
    InitContext, Input, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError, ParamSpec,
    ParamType, Params, PortSpec, PortType,
};
use cellflow_llm_client::ContentPart;
use cellflow_llm_client::image_part;
use cellflow_llm_client::node_params::{self, NodeSettings};

use crate::coarse_to_fine::{CoarseToFine, MarkedView, PlannerRun};
use crate::offline::OfflinePlanner;
use crate::plan::{PLAN, PLANNER_TRACE, PlanStatus, PlannerTrace};
use crate::target_point::GlobalDepth;

/// Who answers: the model (live, record, replay), or, with no endpoint and no cassette, the
/// offline planner, named as such in every plan and log line.
enum Planner {
    Model(Box<CoarseToFine>),
    Offline(OfflinePlanner),
}

pub struct CoarseToFinePlanner {
    planner: Planner,
    settings: NodeSettings,
    task: String,
    fine_views: usize,
    global_image: Option<ContentPart>,
    global_marks: Option<cellflow_api::schemas::MarkSet>,
    fine_images: VecDeque<(ContentPart, (u32, u32))>,
    fine_marks: VecDeque<cellflow_api::schemas::MarkSet>,
    /// Whether `fine_labels` is wired: then every fine view waits for its label image.
    labels_wired: bool,
    fine_labels: VecDeque<(Vec<u16>, (u32, u32))>,
    fine: BTreeMap<u32, MarkedView>,
    /// Depth and pose of the global view, when `global_depth` sent a frame with a pose.
    depth: Option<GlobalDepth>,
    stamp: u64,
}

impl CoarseToFinePlanner {
    fn encode(&self, message: &MessageBuf, port: &str) -> Result<(ContentPart, (u32, u32)), OperatorError> {
        let view = ImageView::parse(message)?;
        let part = image_part::image_part(
            &view.image,
            self.settings.image_encoding,
            Some(self.settings.image_detail),
            self.settings.max_image_bytes,
        )
        .map_err(|e| OperatorError::BadInput(format!("input `{port}`: {e}")))?;
        Ok((part, (view.image.width(), view.image.height())))
    }

    fn pair_fine_views(&mut self) -> Result<(), OperatorError> {
        while !self.fine_images.is_empty()
            && !self.fine_marks.is_empty()
            && (!self.labels_wired || !self.fine_labels.is_empty())
        {
            let (image, size) = self.fine_images.pop_front().expect("checked non-empty");
            let marks = self.fine_marks.pop_front().expect("checked non-empty");
            let labels = self.fine_labels.pop_front();
            let Some(parent) = marks.parent_mark_id else {
                return Err(OperatorError::BadInput(format!(
                    "input `fine_marks`: mark set of `{}` names no parent mark; fine views come from vision/roi-view",
                    marks.source_id
                )));
            };
            if size != (marks.image_width, marks.image_height) {
                return Err(OperatorError::BadInput(format!(
                    "fine view of mark {parent}: the image is {}x{} but its marks are of a {}x{} image",
                    size.0, size.1, marks.image_width, marks.image_height
                )));
            }
            if let Some((_, labels_size)) = &labels
                && *labels_size != size
            {
                return Err(OperatorError::BadInput(format!(
                    "fine view of mark {parent}: the label image is {}x{}, the view {}x{}",
                    labels_size.0, labels_size.1, size.0, size.1
                )));
            }
            self.fine.insert(parent, MarkedView { image, marks, labels: labels.map(|(ids, _)| ids) });
        }
        Ok(())
    }

    fn run(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let (Some(image), Some(marks)) = (self.global_image.take(), self.global_marks.take()) else {
            return Ok(());
        };
        let unpaired = self.fine_images.len() + self.fine_marks.len() + self.fine_labels.len();
        if unpaired > 0 {
            out.log(
                LogLevel::Warn,
                format!(
                    "{} fine images, {} fine mark sets and {} label images had no partner and are left out",
                    self.fine_images.len(),
                    self.fine_marks.len(),
                    self.fine_labels.len()
                ),
            );
        }
        let global = MarkedView { image, marks, labels: None };
        let name = match &self.planner {
            Planner::Model(_) => crate::coarse_to_fine::planner_name(&self.settings),
            Planner::Offline(offline) => format!("{} (no endpoint and no cassette)", offline.name()),
        };
        out.log(
            LogLevel::Info,
            format!(
                "planning `{}` over {} global marks and {} fine views with {name}",
                self.task,
                global.marks.marks.len(),
                self.fine.len(),
            ),
        );
        let size = (global.marks.image_width, global.marks.image_height);
        let mut run = match &self.planner {
            Planner::Model(model) => model.plan(&self.task, &global, &self.fine),
            Planner::Offline(offline) => {
                let fine = self.fine.iter().map(|(id, view)| (*id, view.marks.clone())).collect();
                let labels = self.fine.iter().filter_map(|(id, view)| Some((*id, view.labels.clone()?))).collect();
                let plan = offline.plan_with_labels(&self.task, &global.marks, &fine, &labels);
                PlannerRun { plan, trace: PlannerTrace::default() }
            }
        };
        self.fine.clear();
        if let Some(depth) = &self.depth {
            let filled = depth.attach(&mut run.plan, size);
            out.log(LogLevel::Info, format!("{filled} plan targets got a 3-D point from the global depth"));
        }
        out.send("trace", Structured::encode(PLANNER_TRACE, &run.trace, self.stamp)?)?;
        match run.plan.status {
            PlanStatus::Grounded => {
                out.log(LogLevel::Info, format!("grounded plan of {} steps", run.plan.steps.len()));
                out.send("plan", Structured::encode(PLAN, &run.plan, self.stamp)?)?;
            }
            PlanStatus::Refused => {
                let reasons: Vec<String> =
                    run.plan.refusals.iter().map(|r| format!("{}: {}", r.stage, r.reasons.join("; "))).collect();
                out.log(LogLevel::Warn, format!("plan refused ({})", reasons.join(" | ")));
                out.send("refusal", Structured::encode(PLAN, &run.plan, self.stamp)?)?;
            }
        }
        Ok(())
    }

    fn ready(&self) -> bool {
        self.global_image.is_some()
            && self.global_marks.is_some()
            && self.fine_views > 0
            && self.fine.len() >= self.fine_views
    }
}

impl Operator for CoarseToFinePlanner {
    fn spec() -> OperatorSpec {
        let mut spec = OperatorSpec::new(
            "plan/coarse-to-fine",
            OperatorKind::Transform,
            "The chapter 3 coarse-to-fine vision-grounded planner: marked views in, a grounded (or refused) plan out",
        )
        .input(PortSpec::new("global_image", PortType::Named(type_names::IMAGE), "the marked global image Ω_c"))
        .input(PortSpec::new("global_marks", PortType::Named(type_names::MARK_SET), "the global view's marks"))
        .input(PortSpec::new("fine_image", PortType::Named(type_names::IMAGE), "marked fine views Ω_f(g), one per ROI"))
        .input(PortSpec::new(
            "fine_marks",
            PortType::Named(type_names::MARK_SET),
            "the fine views' marks, each naming its parent mark",
        ))
        .input(
            PortSpec::new(
                "fine_labels",
                PortType::Named(type_names::IMAGE),
                "label16 images of the fine views (pixel = mark id, 0 = none), one per view: targets are checked inside their masks",
            )
            .optional(),
        )
        .input(
            PortSpec::new(
                "global_depth",
                PortType::Named(type_names::RGBD_FRAME),
                "the global view as RGB-D with a camera pose: targets get a 3-D point in the world frame",
            )
            .optional(),
        )
        .output(PortSpec::new("plan", PortType::Named(PLAN), "a grounded plan (the only kind a robot may receive)"))
        .output(PortSpec::new("refusal", PortType::Named(PLAN), "a refused plan with its reasons, and no steps"))
        .output(PortSpec::new("trace", PortType::Named(PLANNER_TRACE), "every stage's prompt, reply and rejections"))
        .param(ParamSpec::required("task", ParamType::String, "the task q in words (what went wrong, what to achieve)"))
        .param(ParamSpec::with_default(
            "fine_views",
            ParamType::Int { min: Some(0), max: Some(1000) },
            0i64,
            "plan once this many fine views arrived; 0: plan when the inputs end",
        ))
        .param(ParamSpec::with_default(
            "max_repairs",
            ParamType::Int { min: Some(0), max: Some(5) },
            2i64,
            "times a reply that breaks the schema or the grounding contract is sent back before the stage is refused",
        ));
        for param in node_params::param_specs() {
            spec = spec.param(param);
        }
        spec
    }

    fn new(params: &Params, ctx: &InitContext) -> Result<CoarseToFinePlanner, OperatorError> {
        let settings = NodeSettings::from_params(params)?;
        let task = params.str("task")?.trim().to_string();
        if task.is_empty() {
            return Err(ParamError::Invalid { name: "task".into(), reason: "is empty".into() }.into());
        }
        let max_repairs = params.usize("max_repairs")? as u32;
        let planner = match settings.mode {
            Some(_) => Planner::Model(Box::new(CoarseToFine::new(
                settings.client().map_err(OperatorError::other)?,
                settings.clone(),
                max_repairs,
            ))),
            None => Planner::Offline(OfflinePlanner::default()),
        };
        Ok(CoarseToFinePlanner {
            planner,
            settings,
            task,
            fine_views: params.usize("fine_views")?,
            global_image: None,
            global_marks: None,
            fine_images: VecDeque::new(),
            fine_marks: VecDeque::new(),
            labels_wired: ctx.input_names.iter().any(|n| n == "fine_labels"),
            fine_labels: VecDeque::new(),
            fine: BTreeMap::new(),
            depth: None,
            stamp: 0,
        })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        match input.port {
            "global_image" => self.global_image = Some(self.encode(input.message, "global_image")?.0),
            "global_marks" => {
                let view = MarkSetView::parse(input.message)?;
                self.stamp = view.timestamp_ns;
                self.global_marks = Some(view.to_owned());
            }
            "fine_image" => {
                let encoded = self.encode(input.message, "fine_image")?;
                self.fine_images.push_back(encoded);
                self.pair_fine_views()?;
            }
            "fine_marks" => {
                self.fine_marks.push_back(MarkSetView::parse(input.message)?.to_owned());
                self.pair_fine_views()?;
            }
            "global_depth" => {
                let frame = RgbdFrameView::parse(input.message)?;
                self.depth = GlobalDepth::from_rgbd(&frame)
                    .map_err(|e| OperatorError::BadInput(format!("input `global_depth`: {e}")))?;
                if self.depth.is_none() {
                    out.log(LogLevel::Warn, "global_depth has no camera pose: targets get no 3-D point");
                }
            }
            "fine_labels" => {
                let view = ImageView::parse(input.message)?;
                let ids =
                    view.image.label16().map_err(|e| OperatorError::BadInput(format!("input `fine_labels`: {e}")))?;
                self.fine_labels.push_back((ids.to_vec(), (view.image.width(), view.image.height())));
                self.pair_fine_views()?;
            }
            other => return Err(OperatorError::BadInput(format!("no input `{other}`"))),
        }
        if self.ready() { self.run(out) } else { Ok(()) }
    }

    fn on_stop(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        if self.global_marks.is_none() && self.global_image.is_none() {
            return Ok(());
        }
        if self.global_marks.is_none() || self.global_image.is_none() {
            out.log(LogLevel::Warn, "the inputs ended with a global image or mark set missing: nothing planned");
            return Ok(());
        }
        self.run(out)
    }
}
