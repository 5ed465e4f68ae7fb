//! `recon/fragments`: the fragment pipeline of §4.2.1 ([`FragmentPipeline`]) as a node.
//!
//! Each frame goes straight on to `frame`, unchanged: the same buffer, not a copy. The node
//! keeps a handle on the frames of the fragment it is collecting (a reference count, not a
//! copy) and builds the fragment when `frames_per_fragment` have arrived, or with the rest when
//! the input ends. The poses come on `pose`, one `cellflow/Pose` per frame stamped like the
//! frame: with `register_fragments` (the default) all of them when the input ends, after the
//! second stage; without, each fragment's as soon as it is built. When the input ends, the
//! node also sends every pose as a TUM trajectory (`trajectory`) and what it did as a
//! `cellflow/FragmentsReport` (`report`: per fragment its odometry failures, loop closures,
//! pruned edges and pose-graph costs, then the second stage's edges), which `io/write-files`
//! writes as JSON.
//!
//! A message that cannot be read as RGB-D is an error naming why; a frame whose pixels cannot be
//! used for odometry is skipped with a warning. Neither is forwarded (it would never get a pose). Every long stage reports its
//! progress (`fragment 2: loop closures`, `fragment pairs`, ...); the log has one sentence per
//! fragment and one for the second stage, details at debug level and in the report.

use cellflow_api::schemas::{Pose, RgbdFrameView, Structured, Text, type_names};
use cellflow_api::{
    InitContext, Input, LogLevel, MessageBuf, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError,
    ParamSpec, ParamType, Params, PortSpec, PortType,
};
use cellflow_formats::tum::pose_line;
use nalgebra::Isometry3;

use crate::Observation;
use crate::fragments::{
    FRAGMENT_FRAMES, FragmentOptions, FragmentPipeline, FragmentRegistrationOptions, FrameTag, GlobalRegistration,
    PipelineOptions, PipelineProgress, PosedFrame,
};

/// Schema name of the `report` output's payload ([`crate::fragments::FragmentsReport`]).
pub const FRAGMENTS_REPORT_SCHEMA: &str = "cellflow/FragmentsReport";

pub struct FragmentsOperator {
    pipeline: FragmentPipeline,
    /// The frames of the fragment being collected (message handles).
    buffer: Vec<MessageBuf>,
    frames_seen: u64,
    /// Every pose sent, in input order, for the trajectory.
    posed: Vec<PosedFrame>,
}

fn or_default<T>(value: Result<T, ParamError>, default: T) -> Result<T, ParamError> {
    match value {
        Err(ParamError::Missing(_)) => Ok(default),
        other => other,
    }
}

impl Operator for FragmentsOperator {
    fn spec() -> OperatorSpec {
        let d = FragmentOptions::default();
        OperatorSpec::new(
            "recon/fragments",
            OperatorKind::Transform,
            "Fragments of RGB-D frames (odometry + keyframe loop closures + multiway pose graph), then fragments registered to each other and optimised twice (thesis 4.2.1)",
        )
        .input(PortSpec::new("frame", PortType::Named(type_names::RGBD_FRAME), "registered colour + depth"))
        .output(PortSpec::new(
            "frame",
            PortType::Named(type_names::RGBD_FRAME),
            "each usable input frame, forwarded unchanged as it arrives (the same buffer); its pose comes on `pose`",
        ))
        .output(PortSpec::new(
            "pose",
            PortType::Named(type_names::POSE),
            "each frame's optimised world_from_camera, stamped like the frame (all when the input ends with register_fragments, else per fragment)",
        ))
        .output(PortSpec::new(
            "trajectory",
            PortType::Named(type_names::TEXT),
            "when the input ends: every frame's pose as a TUM trajectory (t tx ty tz qx qy qz qw, camera-to-world)",
        ))
        .output(PortSpec::new(
            "report",
            PortType::Named(FRAGMENTS_REPORT_SCHEMA),
            "when the input ends: per fragment its odometry failures, loop closures, pruned edges and costs; the second stage's edges",
        ))
        .param(ParamSpec::with_default(
            "frames_per_fragment",
            ParamType::Int { min: Some(1), max: None },
            FRAGMENT_FRAMES as i64,
            "frames per fragment (L)",
        ))
        .param(ParamSpec::with_default(
            "keyframe_interval",
            ParamType::Int { min: Some(1), max: None },
            d.keyframe_interval as i64,
            "every n-th frame of a fragment is a keyframe for loop closures",
        ))
        .param(ParamSpec::with_default(
            "voxel",
            ParamType::Float { min: Some(1e-4), max: None },
            d.voxel,
            "registration voxel (m)",
        ))
        .param(ParamSpec::with_default(
            "init_from_ground_truth",
            ParamType::Bool,
            true,
            "start from the first frame's ground-truth pose when it has one",
        ))
        .param(ParamSpec::with_default(
            "register_fragments",
            ParamType::Bool,
            true,
            "second stage: register fragments to each other and optimise (poses are sent when the input ends); false chains fragments by odometry",
        ))
        .param(ParamSpec::with_default(
            "global_registration",
            ParamType::Choice(&["ransac", "fgr"]),
            "ransac",
            "how non-adjacent fragments are aligned before ICP: FPFH + RANSAC (Open3D's default) or fast global registration",
        ))
    }

    fn new(params: &Params, _ctx: &InitContext) -> Result<FragmentsOperator, OperatorError> {
        let d = FragmentOptions::default();
        let voxel = or_default(params.f64("voxel"), d.voxel)?;
        let fragment = FragmentOptions {
            keyframe_interval: or_default(params.usize("keyframe_interval"), d.keyframe_interval)?.max(1),
            voxel,
            ..d
        };
        let method = or_default(params.str("global_registration").map(str::to_string), "ransac".to_string())?;
        let method = GlobalRegistration::parse(&method).ok_or_else(|| ParamError::Invalid {
            name: "global_registration".into(),
            reason: format!("`{method}` is not one of ransac, fgr"),
        })?;
        let registration = or_default(params.bool("register_fragments"), true)?.then(|| {
            FragmentRegistrationOptions::default()
                .voxel(voxel)
                .global_registration(method)
                .depth_range(fragment.odometry.depth_min, fragment.odometry.depth_max)
        });
        let pipeline = FragmentPipeline::new(PipelineOptions {
            fragment,
            registration,
            frames_per_fragment: or_default(params.usize("frames_per_fragment"), FRAGMENT_FRAMES)?.max(1),
            init_from_ground_truth: or_default(params.bool("init_from_ground_truth"), true)?,
        });
        Ok(FragmentsOperator { pipeline, buffer: Vec::new(), frames_seen: 0, posed: Vec::new() })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let view = RgbdFrameView::parse(input.message)?;
        if let Err(e) = Observation::from_frame(&view, Some(Isometry3::identity())).and_then(|o| o.validate()) {
            out.log(LogLevel::Warn, format!("frame {} ({}) skipped: {e}", view.index, view.frame_id));
            return Ok(());
        }
        out.send("frame", input.message.clone())?;
        self.buffer.push(input.message.clone());
        self.frames_seen += 1;
        let per_fragment = self.pipeline.options().frames_per_fragment;
        let fragment = self.pipeline.fragments();
        out.stage_progress(
            &format!("fragment {fragment}: collecting frames"),
            self.buffer.len() as u64,
            Some(per_fragment as u64),
        );
        if self.buffer.len() >= per_fragment {
            self.build_fragment(out)?;
        }
        Ok(())
    }

    fn on_stop(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        self.build_fragment(out)?;
        if self.pipeline.options().registration.is_some() && self.pipeline.fragments() > 0 {
            self.register_fragments(out)?;
        }
        let last_stamp = self.posed.iter().map(|p| p.tag.timestamp_ns).max().unwrap_or(0);
        let mut trajectory = String::new();
        for p in &self.posed {
            trajectory.push_str(&pose_line(p.tag.timestamp_ns, &p.world_from_camera));
            trajectory.push('\n');
        }
        out.send("trajectory", Text::build(&trajectory, last_stamp))?;
        out.send("report", Structured::encode(FRAGMENTS_REPORT_SCHEMA, self.pipeline.report(), last_stamp)?)?;
        Ok(())
    }
}

/// Reports a pipeline stage to the status view: `fragment 2: odometry`, `fragment pairs`.
fn report_stage(out: &mut Outputs<'_>, progress: PipelineProgress) {
    let stage = match progress.fragment {
        Some(k) => format!("fragment {k}: {}", progress.stage.stage),
        None => progress.stage.stage.to_string(),
    };
    out.stage_progress(&stage, progress.stage.done as u64, Some(progress.stage.total as u64));
}

impl FragmentsOperator {
    /// Stage 1 on the collected frames; when chaining, sends their poses.
    fn build_fragment(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let buffer = std::mem::take(&mut self.buffer);
        if buffer.is_empty() {
            return Ok(());
        }
        let views = buffer.iter().map(RgbdFrameView::parse).collect::<Result<Vec<_>, _>>()?;
        let observations = views
            .iter()
            .map(|v| Observation::from_frame(v, Some(Isometry3::identity())))
            .collect::<Result<Vec<_>, _>>()
            .map_err(OperatorError::other)?;
        let tags: Vec<FrameTag> = views
            .iter()
            .map(|v| FrameTag { index: v.index, timestamp_ns: v.timestamp_ns, frame_id: v.frame_id.to_string() })
            .collect();
        let summary = self
            .pipeline
            .add_fragment(&observations, tags, views[0].world_from_camera, &mut |p| report_stage(out, p))
            .map_err(|e| OperatorError::BadInput(e.to_string()))?;
        let name = format!("fragment {} (frames {}-{})", summary.fragment, summary.first, summary.last);
        if let Some(reason) = &summary.junction_failure {
            out.log(
                LogLevel::Warn,
                format!("{name}: odometry from the previous fragment failed ({reason}); its first frame keeps the previous pose"),
            );
        }
        out.log(
            LogLevel::Info,
            format!(
                "{name} built: {} odometry failures, {} loop closures, {} pruned",
                summary.odometry_failures, summary.loop_closures, summary.pruned
            ),
        );
        if let Some(report) = self.pipeline.report().fragments.last() {
            out.log(
                LogLevel::Debug,
                format!(
                    "{name}: pose-graph cost {:.3e} -> {:.3e} in {} iterations",
                    report.pose_graph.initial, report.pose_graph.r#final, report.pose_graph.iterations
                ),
            );
        }
        self.send_poses(summary.posed, out)
    }

    /// Stage 2 on every fragment, then sends every frame's pose.
    fn register_fragments(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let fragments = self.pipeline.fragments();
        let method = self.pipeline.options().registration.as_ref().map_or("", |r| r.global_registration.name());
        if fragments > 1 {
            out.log(
                LogLevel::Info,
                format!(
                    "registering {fragments} fragments to each other ({} pairs, {method} for the non-adjacent ones)",
                    fragments * (fragments - 1) / 2
                ),
            );
        }
        let Some(summary) = self.pipeline.finish(&mut |p| report_stage(out, p)) else { return Ok(()) };
        match &summary.error {
            Some(e) => out.log(
                LogLevel::Warn,
                format!("fragment registration failed ({e}); every fragment is chained by odometry"),
            ),
            None if fragments == 1 => {
                out.log(LogLevel::Info, format!("poses for {} frames from one fragment", summary.frames))
            }
            None => {
                for k in &summary.failed {
                    out.log(
                        LogLevel::Warn,
                        format!("fragment {k}: registration to fragment {} failed; chained by odometry", k - 1),
                    );
                }
                out.log(
                    LogLevel::Info,
                    format!(
                        "fragments registered: {} of {} loop closures kept; poses for {} frames",
                        summary.loop_pairs_kept, summary.loop_pairs_tried, summary.frames
                    ),
                );
            }
        }
        self.send_poses(summary.posed, out)
    }

    fn send_poses(&mut self, posed: Vec<PosedFrame>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        for p in posed {
            let message = Pose {
                frame_from_child: p.world_from_camera,
                frame_id: "world".into(),
                child_frame_id: p.tag.frame_id.clone(),
                timestamp_ns: p.tag.timestamp_ns,
            };
            out.send("pose", message.build())?;
            self.posed.push(p);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::{Encoding, PoseView, RgbdFrame, TextView};
    use cellflow_test_support::room;

    use super::*;

    /// A rendered sweep of `frames` frames as messages, with the true poses.
    fn sweep_messages(frames: usize) -> (Vec<MessageBuf>, Vec<Isometry3<f64>>) {
        let truth = room::sweep(frames);
        let scene = room::scene(room::camera(160, 120));
        let messages = truth
            .iter()
            .enumerate()
            .map(|(i, pose)| {
                let view = scene.render(pose);
                RgbdFrame::new(view.intrinsics, Encoding::Rgb8, Encoding::Depth16, room::DEPTH_SCALE)
                    .world_from_camera(Some(*pose))
                    .index(i as u64)
                    .frame_id(format!("f{i}"))
                    .timestamp_ns(1_000 + i as u64)
                    .build_from(
                        bytemuck::cast_slice(&view.colour),
                        bytemuck::cast_slice(&view.depth16(room::DEPTH_SCALE)),
                        None,
                    )
                    .unwrap()
            })
            .collect();
        (messages, truth)
    }

    /// Feeds `messages`; after each one, `check(i, recorder)`.
    fn run(
        params: &Params,
        messages: &[MessageBuf],
        mut check: impl FnMut(usize, &RecordingEmitter),
    ) -> RecordingEmitter {
        let spec = FragmentsOperator::spec();
        let mut op = FragmentsOperator::new(params, &InitContext::new("frag")).unwrap();
        let mut rec = RecordingEmitter::default();
        for (i, message) in messages.iter().enumerate() {
            op.on_input(Input { port: "frame", index: 0, message }, &mut rec.outputs(&spec)).unwrap();
            check(i, &rec);
        }
        op.on_stop(&mut rec.outputs(&spec)).unwrap();
        rec
    }

    fn assert_near(rec: &RecordingEmitter, truth: &[Isometry3<f64>], tolerance: f64) {
        let poses: Vec<Isometry3<f64>> = rec.sent_on(1).map(|m| PoseView::parse(m).unwrap().frame_from_child).collect();
        assert_eq!(poses.len(), truth.len());
        for (i, (p, t)) in poses.iter().zip(truth).enumerate() {
            let error = (p.translation.vector - t.translation.vector).norm();
            assert!(error < tolerance, "frame {i}: {error} m");
        }
    }

    /// The frames go on unchanged as they arrive (the same buffers), the poses come stamped
    /// like their frames, and the trajectory lists them in TUM form.
    fn assert_forwarded_and_stamped(rec: &RecordingEmitter, messages: &[MessageBuf]) {
        let forwarded: Vec<&MessageBuf> = rec.sent_on(0).collect();
        assert_eq!(forwarded.len(), messages.len());
        for (sent, original) in forwarded.iter().zip(messages) {
            assert_eq!(sent.as_ptr(), original.as_ptr(), "the frame's own buffer, not a copy");
        }
        let stamps: Vec<u64> = rec.sent_on(1).map(|m| PoseView::parse(m).unwrap().timestamp_ns).collect();
        let expected: Vec<u64> = messages.iter().map(|m| RgbdFrameView::parse(m).unwrap().timestamp_ns).collect();
        assert_eq!(stamps, expected);
        let trajectory: Vec<&MessageBuf> = rec.sent_on(2).collect();
        assert_eq!(trajectory.len(), 1);
        let text = TextView::parse(trajectory[0]).unwrap().text.to_string();
        assert_eq!(text.lines().count(), messages.len());
        assert!(text.lines().all(|l| l.split_whitespace().count() == 8), "{text}");
        assert_eq!(rec.sent_on(3).count(), 1, "one report");
    }

    #[test]
    #[cfg_attr(debug_assertions, ignore = "tens of seconds unoptimised; run with --release")]
    fn chained_fragments_are_sent_as_soon_as_each_is_built() {
        let params = FragmentsOperator::spec()
            .default_params()
            .with("frames_per_fragment", 6i64)
            .with("keyframe_interval", 5i64)
            .with("register_fragments", false);
        let (messages, truth) = sweep_messages(12);
        let rec = run(&params, &messages, |i, rec| {
            assert_eq!(rec.sent_on(0).count(), i + 1, "frames go on as they arrive");
            assert_eq!(rec.sent_on(1).count(), (i + 1) / 6 * 6, "poses per fragment");
        });
        assert_near(&rec, &truth, 0.005);
        assert_forwarded_and_stamped(&rec, &messages);
        assert_eq!(rec.log_lines().iter().filter(|l| l.contains("built:")).count(), 2);
    }

    #[test]
    #[cfg_attr(debug_assertions, ignore = "a minute unoptimised; run with --release")]
    fn registered_fragments_are_sent_when_the_input_ends() {
        let params = FragmentsOperator::spec()
            .default_params()
            .with("frames_per_fragment", 6i64)
            .with("keyframe_interval", 5i64);
        let (messages, truth) = sweep_messages(18);
        let rec = run(&params, &messages, |_, rec| assert_eq!(rec.sent_on(1).count(), 0, "no pose before the end"));
        assert_near(&rec, &truth, 0.005);
        assert_forwarded_and_stamped(&rec, &messages);
        let logs = rec.log_lines();
        for line in &logs {
            eprintln!("{line}");
        }
        assert!(logs.iter().any(|l| l.contains("registering 3 fragments")), "{logs:?}");
        assert!(logs.iter().any(|l| l.contains("fragments registered")), "{logs:?}");
        assert!(!logs.iter().any(|l| l.contains("failed")), "{logs:?}");
        assert!(logs.iter().all(|l| l.len() < 200 && !l.contains("frag:")), "short lines, no node prefix: {logs:?}");
    }

    /// Records what [`RecordingEmitter`] does and, apart, every stage's progress by name.
    #[derive(Default)]
    struct StageRecorder {
        inner: RecordingEmitter,
        stages: Vec<(String, u64, Option<u64>)>,
    }

    impl cellflow_api::Emitter for StageRecorder {
        fn emit(&mut self, output: usize, message: MessageBuf) -> Result<(), cellflow_api::EmitError> {
            self.inner.emit(output, message)
        }
        fn log(&mut self, level: LogLevel, text: String) {
            self.inner.log(level, text)
        }
        fn progress(&mut self, done: u64, total: Option<u64>) {
            self.inner.progress(done, total)
        }
        fn stage_progress(&mut self, stage: &str, done: u64, total: Option<u64>) {
            self.stages.push((stage.to_string(), done, total));
        }
        fn stop_requested(&self) -> bool {
            false
        }
        fn sleep(&mut self, _: std::time::Duration) -> bool {
            true
        }
    }

    /// Small enough for a debug build: 80×60 frames, two fragments of two frames each.
    #[test]
    fn frames_go_on_unchanged_a_bad_one_is_dropped_and_every_stage_reports_progress() {
        let (mut messages, _) = sweep_messages(4);
        let shrink = |m: &MessageBuf| {
            let v = RgbdFrameView::parse(m).unwrap();
            let k = room::camera(80, 60);
            let view = room::scene(k).render(&v.world_from_camera.unwrap());
            RgbdFrame::new(k, Encoding::Rgb8, Encoding::Depth16, room::DEPTH_SCALE)
                .world_from_camera(v.world_from_camera)
                .index(v.index)
                .frame_id(v.frame_id)
                .timestamp_ns(v.timestamp_ns)
                .build_from(bytemuck::cast_slice(&view.colour), bytemuck::cast_slice(&view.depth16(5000.0)), None)
                .unwrap()
        };
        messages = messages.iter().map(shrink).collect();
        // A message that is not an RGB-D frame: an error, and it goes nowhere.
        let bad = cellflow_api::schemas::Text::build("not a frame", 9);
        let params = FragmentsOperator::spec()
            .default_params()
            .with("frames_per_fragment", 2i64)
            .with("keyframe_interval", 1i64);
        let spec = FragmentsOperator::spec();
        let mut op = FragmentsOperator::new(&params, &InitContext::new("frag")).unwrap();
        let mut rec = StageRecorder::default();
        let inputs = [&messages[0], &bad, &messages[1], &messages[2], &messages[3]];
        for message in inputs {
            let result =
                op.on_input(Input { port: "frame", index: 0, message }, &mut Outputs::new(&spec.outputs, &mut rec));
            assert_eq!(result.is_err(), message.as_ptr() == bad.as_ptr(), "only the text is refused");
        }
        op.on_stop(&mut Outputs::new(&spec.outputs, &mut rec)).unwrap();
        assert_forwarded_and_stamped(&rec.inner, &messages);
        for stage in [
            "fragment 0: collecting frames",
            "fragment 0: odometry",
            "fragment 1: loop closures",
            "fragment 1: pose graph",
            "fragment pairs",
            "fragment pose graph",
            "refining fragment pairs",
            "refined fragment pose graph",
        ] {
            let reports: Vec<_> = rec.stages.iter().filter(|(s, _, _)| s == stage).collect();
            assert!(!reports.is_empty(), "no progress for `{stage}`: {:?}", rec.stages);
            let (_, done, total) = reports.last().unwrap();
            assert_eq!(Some(*done), *total, "`{stage}` ends done: {reports:?}");
        }
        let report: serde_json::Value = serde_json::from_slice(
            cellflow_api::schemas::StructuredView::parse(rec.inner.sent_on(3).next().unwrap()).unwrap().json,
        )
        .unwrap();
        assert_eq!(report["fragments"].as_array().unwrap().len(), 2, "{report}");
        assert_eq!(report["fragments"][1]["first_frame"], 2, "{report}");
        assert_eq!(report["second_stage"]["fragments"], 2, "{report}");
    }

    #[test]
    fn an_unknown_global_registration_is_refused() {
        let params = FragmentsOperator::spec().default_params().with("global_registration", "icp");
        let err = FragmentsOperator::new(&params, &InitContext::new("frag")).err().expect("refused");
        assert!(err.to_string().contains("global_registration"), "{err}");
    }
}
