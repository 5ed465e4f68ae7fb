//! `recon/fragments`: the fragment pipeline of §4.2.1 as a batch operator.
//!
//! **Stage 1** (per fragment): it buffers `frames_per_fragment` frames (the messages themselves:
//! buffering is a reference count, not a copy) and builds the fragment ([`build_fragment`]) as
//! soon as the buffer is full, or with the rest when the input ends.
//!
//! **Stage 2** (`register_fragments`, the default): final poses need every fragment, so the
//! frames stay buffered until the input ends (`on_stop`); then each fragment is fused into a
//! cloud in its own frame, the fragments are registered to each other and optimised twice
//! ([`register_fragments`]), and every frame is sent with `world_from_camera = world_from_fragment
//! ∘ fragment_from_camera`. With `register_fragments: false`, fragments are chained by odometry
//! from the last frame of one to the first of the next and each is sent as soon as it is built.
//!
//! Frames go out with their pixels copied once into the new message (as `recon/odometry`), plus
//! a `cellflow/Pose`. The first fragment starts at the first frame's ground-truth pose when it
//! has one and `init_from_ground_truth` is set, else at the identity. A frame that cannot be read
//! as RGB-D is skipped with a warning; a fragment whose registration fails is named in the log
//! (index and frame range) and chained by odometry.

use cellflow_api::schemas::{Pose, RgbdFrame, RgbdFrameView, type_names};
use cellflow_api::{
    InitContext, Input, LogLevel, MessageBuf, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError,
    ParamSpec, ParamType, Params, PortSpec, PortType,
};
use nalgebra::Isometry3;

use crate::Observation;
use crate::fragment_registration::{
    FragmentCloud, FragmentRegistrationOptions, GlobalRegistration, Stage, register_fragments,
};
use crate::fragments::{FRAGMENT_FRAMES, FragmentOptions, build_fragment};
use crate::odometry::{OdometryFrame, track_motion};

pub struct FragmentsOperator {
    options: FragmentOptions,
    registration: Option<FragmentRegistrationOptions>,
    frames_per_fragment: usize,
    init_from_ground_truth: bool,
    node: String,
    buffer: Vec<MessageBuf>,
    /// The last frame of the previous fragment, its pose (world or fragment frame) and the
    /// motion of its last odometry pair (the constant-velocity guess for the next one; None for
    /// a one-frame fragment).
    last: Option<(OdometryFrame, Isometry3<f64>, Option<Isometry3<f64>>)>,
    fragments: usize,
    frames_seen: u64,
    /// Stage 2: the fragments built so far, waiting for the end of the input.
    built: Vec<BuiltFragment>,
    /// Stage 2: `fragment_{s+1}_from_fragment_s` by odometry (None where it failed).
    odometry: Vec<Option<Isometry3<f64>>>,
    /// The pose of the first frame of the sequence.
    world_from_first: Option<Isometry3<f64>>,
}

/// One fragment's frames (message handles) and their poses in the fragment's frame.
struct BuiltFragment {
    messages: Vec<MessageBuf>,
    fragment_from_camera: Vec<Isometry3<f64>>,
    cloud: FragmentCloud,
    /// Frame indices of its first and last frames, for the log.
    frames: (u64, u64),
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
            "each frame with world_from_camera = its optimised pose (all at the end of the input when register_fragments is on, else per fragment)",
        ))
        .output(PortSpec::new("pose", PortType::Named(type_names::POSE), "optimised world_from_camera"))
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
            "second stage: register fragments to each other and optimise (frames are sent when the input ends); false chains fragments by odometry",
        ))
        .param(ParamSpec::with_default(
            "global_registration",
            ParamType::Choice(&["ransac", "fgr"]),
            "ransac",
            "how non-adjacent fragments are aligned before ICP: FPFH + RANSAC (Open3D's default) or fast global registration",
        ))
    }

    fn new(params: &Params, ctx: &InitContext) -> Result<FragmentsOperator, OperatorError> {
        let d = FragmentOptions::default();
        let voxel = or_default(params.f64("voxel"), d.voxel)?;
        let options = FragmentOptions {
            keyframe_interval: or_default(params.usize("keyframe_interval"), d.keyframe_interval)?.max(1),
            voxel,
            ..d
        };
        let method = or_default(params.str("global_registration").map(str::to_string), "ransac".to_string())?;
        let method = GlobalRegistration::parse(&method).ok_or_else(|| {
            OperatorError::BadInput(format!("global_registration `{method}` is not one of ransac, fgr"))
        })?;
        let registration = or_default(params.bool("register_fragments"), true)?.then(|| {
            FragmentRegistrationOptions::default()
                .voxel(voxel)
                .global_registration(method)
                .depth_range(options.odometry.depth_min, options.odometry.depth_max)
        });
        Ok(FragmentsOperator {
            options,
            registration,
            frames_per_fragment: or_default(params.usize("frames_per_fragment"), FRAGMENT_FRAMES)?.max(1),
            init_from_ground_truth: or_default(params.bool("init_from_ground_truth"), true)?,
            node: ctx.node_id.clone(),
            buffer: Vec::new(),
            last: None,
            fragments: 0,
            frames_seen: 0,
            built: Vec::new(),
            odometry: Vec::new(),
            world_from_first: None,
        })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        RgbdFrameView::parse(input.message)?;
        self.buffer.push(input.message.clone());
        self.frames_seen += 1;
        out.progress(self.frames_seen, None);
        if self.buffer.len() >= self.frames_per_fragment {
            self.flush(out)?;
        }
        Ok(())
    }

    fn on_stop(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        self.flush(out)?;
        if self.registration.is_some() {
            self.register_and_send(out)?;
        }
        Ok(())
    }
}

/// Sends one frame with its final pose on `frame` and `pose`.
fn send_frame(view: &RgbdFrameView<'_>, pose: &Isometry3<f64>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
    let mut builder =
        RgbdFrame::new(view.intrinsics, view.colour.encoding(), view.depth.encoding(), view.depth.depth_scale())
            .world_from_camera(Some(*pose))
            .index(view.index)
            .frame_id(view.frame_id)
            .timestamp_ns(view.timestamp_ns);
    if view.labels.is_some() {
        builder = builder.with_labels();
    }
    out.send("frame", builder.build_from(view.colour.bytes(), view.depth.bytes(), view.labels.map(|l| l.bytes()))?)?;
    let message = Pose {
        frame_from_child: *pose,
        frame_id: "world".into(),
        child_frame_id: view.frame_id.to_string(),
        timestamp_ns: view.timestamp_ns,
    };
    out.send("pose", message.build())?;
    Ok(())
}

impl FragmentsOperator {
    /// Stage 1 on the buffered frames: builds the fragment, then sends it (chaining) or keeps it
    /// for stage 2.
    fn flush(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let buffer = std::mem::take(&mut self.buffer);
        let mut views = Vec::with_capacity(buffer.len());
        let mut messages = Vec::with_capacity(buffer.len());
        let mut observations = Vec::with_capacity(buffer.len());
        for message in &buffer {
            let view = RgbdFrameView::parse(message)?;
            match Observation::from_frame(&view, Some(Isometry3::identity())).and_then(|o| o.validate().map(|_| o)) {
                Ok(o) => {
                    observations.push(o);
                    views.push(view);
                    messages.push(message.clone());
                }
                Err(e) => out.log(
                    LogLevel::Warn,
                    format!("{}: frame {} ({}) skipped: {e}", self.node, view.index, view.frame_id),
                ),
            }
        }
        if observations.is_empty() {
            return Ok(());
        }
        let k = self.fragments;
        let frames = (views[0].index, views[views.len() - 1].index);
        let fail = |e: &dyn std::fmt::Display| {
            OperatorError::BadInput(format!("fragment {k} (frames {}-{}): {e}", frames.0, frames.1))
        };
        if self.world_from_first.is_none() {
            self.world_from_first = Some(match views[0].world_from_camera {
                Some(truth) if self.init_from_ground_truth => truth,
                _ => Isometry3::identity(),
            });
        }
        // The odometry from the previous fragment's last frame to this one's first.
        let first = OdometryFrame::new(&observations[0], &self.options.odometry).map_err(|e| fail(&e))?;
        let from_previous = match &self.last {
            Some((previous, _, last_motion)) => {
                // As inside a fragment: the previous pair's motion first, then the identity.
                let r = track_motion(&first, previous, last_motion.as_ref(), &self.options.odometry)
                    .map_err(|e| fail(&e))?;
                if let Some(reason) = &r.failure {
                    out.log(
                        LogLevel::Warn,
                        format!(
                            "{}: fragment {k} (frames {}-{}): odometry from the previous fragment failed ({reason}); keeping its last pose",
                            self.node, frames.0, frames.1
                        ),
                    );
                }
                // last_from_first; the identity when it failed.
                Some((r.is_success().then_some(r.target_from_source), r.target_from_source))
            }
            None => None,
        };
        // Chaining places the fragment in the world; stage 2 builds it in its own frame.
        let start = match (&self.registration, &self.last, &from_previous) {
            (None, Some((_, pose, _)), Some((_, motion))) => pose * motion,
            (None, _, _) => self.world_from_first.unwrap_or_else(Isometry3::identity),
            (Some(_), _, _) => Isometry3::identity(),
        };
        let fragment = build_fragment(&observations, start, &self.options).map_err(|e| fail(&e))?;
        out.log(
            LogLevel::Info,
            format!(
                "{}: fragment {k} (frames {}-{}): {} frames, {} odometry failures, {} loop closures ({} by global registration), {} pruned; pose-graph cost {:.3e} -> {:.3e}; closures (from, to, fitness) {:?}, pruned (from, to, weight) {:?}",
                self.node,
                frames.0,
                frames.1,
                views.len(),
                fragment.odometry_failures.len(),
                fragment.loop_closures.len(),
                fragment.global_registrations,
                fragment.report.pruned.len(),
                fragment.report.initial_cost,
                fragment.report.final_cost,
                fragment.loop_closures,
                fragment.report.pruned,
            ),
        );
        let poses = &fragment.world_from_camera;
        let last_pose = *poses.last().expect("non-empty fragment");
        // target_from_source of the last pair (source = the newer frame), as odometry reports it.
        let last_motion = match poses.len() {
            n if n >= 2 => Some(poses[n - 2].inverse() * poses[n - 1]),
            _ => None,
        };
        let last = OdometryFrame::new(observations.last().expect("non-empty"), &self.options.odometry)
            .map_err(|e| fail(&e))?;
        self.last = Some((last, last_pose, last_motion));
        self.fragments += 1;
        match &self.registration {
            None => {
                for (view, pose) in views.iter().zip(&fragment.world_from_camera) {
                    send_frame(view, pose, out)?;
                }
            }
            Some(registration) => {
                let cloud = FragmentCloud::fuse(
                    &observations,
                    &fragment.world_from_camera,
                    registration.voxel / 4.0,
                    registration.depth_min,
                    registration.depth_max,
                )
                .map_err(|e| fail(&e))?;
                if let (Some(previous), Some((motion, _))) = (self.built.last(), from_previous) {
                    // fragment_{k}_from_fragment_{k-1} = (fragment_{k-1}_from_last · last_from_first)⁻¹.
                    let previous_last = *previous.fragment_from_camera.last().expect("non-empty fragment");
                    self.odometry.push(motion.map(|m| (previous_last * m).inverse()));
                }
                self.built.push(BuiltFragment {
                    messages,
                    fragment_from_camera: fragment.world_from_camera,
                    cloud,
                    frames,
                });
            }
        }
        Ok(())
    }

    /// Stage 2 on every built fragment, then sends all frames with their final poses.
    fn register_and_send(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let built = std::mem::take(&mut self.built);
        let odometry = std::mem::take(&mut self.odometry);
        let Some(options) = self.registration.clone() else { return Ok(()) };
        if built.is_empty() {
            return Ok(());
        }
        let world_from_first = self.world_from_first.unwrap_or_else(Isometry3::identity);
        let node = self.node.clone();
        let frames: usize = built.iter().map(|f| f.messages.len()).sum();
        out.log(
            LogLevel::Info,
            format!(
                "{node}: fragments built: {} fragments, {frames} frames; registering {} pairs ({} for non-adjacent pairs)",
                built.len(),
                built.len() * built.len().saturating_sub(1) / 2,
                options.global_registration.name()
            ),
        );
        let clouds: Vec<FragmentCloud> = built.iter().map(|f| f.cloud.clone()).collect();
        let name = |k: usize| {
            let (a, b) = built[k].frames;
            format!("fragment {k} (frames {a}-{b})")
        };
        let mut on_stage = |stage: Stage| {
            if let Stage::Pairs { done, total } = stage {
                out.progress(done as u64, Some(total as u64));
            } else {
                out.log(LogLevel::Info, format!("{node}: stage 2: {stage:?}"));
            }
        };
        let world_from_fragment = match register_fragments(
            &clouds,
            &odometry,
            world_from_first,
            &options,
            &mut on_stage,
        ) {
            Ok(result) => {
                for &k in &result.failed {
                    out.log(
                        LogLevel::Warn,
                        format!("{node}: {}: registration to fragment {} failed; chained by odometry", name(k), k - 1),
                    );
                }
                let edges: Vec<(usize, usize, String)> = result
                    .edges
                    .iter()
                    .map(|e| (e.source, e.target, format!("{:?} overlap {:.2}", e.kind, e.overlap)))
                    .collect();
                out.log(
                    LogLevel::Info,
                    format!(
                        "{node}: pairs registered: {} loop closures kept of {} tried; edges pruned by the line process (source, target, weight) {:?}; pose-graph cost {:.3e} -> {:.3e}, refined {:.3e} -> {:.3e}; final edges {edges:?}",
                        result.loop_pairs_kept,
                        result.loop_pairs_tried,
                        result.pruned,
                        result.reports[0].initial_cost,
                        result.reports[0].final_cost,
                        result.reports[1].initial_cost,
                        result.reports[1].final_cost,
                    ),
                );
                result.world_from_fragment
            }
            Err(e) => {
                out.log(
                    LogLevel::Warn,
                    format!("{node}: fragment registration failed ({e}); every fragment is chained by odometry"),
                );
                let mut chained = vec![world_from_first];
                for s in 0..built.len() - 1 {
                    let motion = odometry.get(s).copied().flatten().unwrap_or_else(Isometry3::identity);
                    chained.push(chained[s] * motion.inverse());
                }
                chained
            }
        };
        let mut sent = 0;
        for (fragment, world_from_fragment) in built.iter().zip(&world_from_fragment) {
            for (message, pose) in fragment.messages.iter().zip(&fragment.fragment_from_camera) {
                let view = RgbdFrameView::parse(message)?;
                send_frame(&view, &(world_from_fragment * pose), out)?;
                sent += 1;
                out.progress(sent, Some(frames as u64));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::{Encoding, PoseView};

    use super::*;
    use crate::test_scene::{DEPTH_SCALE, camera, render, sweep};

    /// Feeds a rendered sweep of `frames` frames; after each frame, `check(i, recorder)`.
    fn run(
        params: &Params,
        frames: usize,
        mut check: impl FnMut(usize, &RecordingEmitter),
    ) -> (RecordingEmitter, Vec<Isometry3<f64>>) {
        let truth = sweep(frames);
        let k = camera(160, 120);
        let spec = FragmentsOperator::spec();
        let mut op = FragmentsOperator::new(params, &InitContext::new("frag")).unwrap();
        let mut rec = RecordingEmitter::default();
        for (i, pose) in truth.iter().enumerate() {
            let view = render(k, pose);
            let message = RgbdFrame::new(k, Encoding::Rgb8, Encoding::Depth16, DEPTH_SCALE)
                .world_from_camera(Some(*pose))
                .index(i as u64)
                .frame_id(format!("f{i}"))
                .build_from(bytemuck::cast_slice(&view.colour), bytemuck::cast_slice(&view.depth), None)
                .unwrap();
            op.on_input(Input { port: "frame", index: 0, message: &message }, &mut rec.outputs(&spec)).unwrap();
            check(i, &rec);
        }
        op.on_stop(&mut rec.outputs(&spec)).unwrap();
        (rec, truth)
    }

    fn assert_near(rec: &RecordingEmitter, truth: &[Isometry3<f64>], tolerance: f64) {
        let poses: Vec<Isometry3<f64>> = rec.sent_on(1).map(|m| PoseView::parse(m).unwrap().frame_from_child).collect();
        assert_eq!(poses.len(), truth.len());
        for (i, (p, t)) in poses.iter().zip(truth).enumerate() {
            let error = (p.translation.vector - t.translation.vector).norm();
            assert!(error < tolerance, "frame {i}: {error} m");
        }
    }

    #[test]
    #[cfg_attr(debug_assertions, ignore = "tens of seconds unoptimised; run with --release")]
    fn chained_fragments_are_sent_as_soon_as_each_is_built() {
        let params = FragmentsOperator::spec()
            .default_params()
            .with("frames_per_fragment", 6i64)
            .with("keyframe_interval", 5i64)
            .with("register_fragments", false);
        let (rec, truth) = run(&params, 12, |i, rec| assert_eq!(rec.sent_on(1).count(), (i + 1) / 6 * 6));
        assert_near(&rec, &truth, 0.005);
        assert_eq!(rec.log_lines().iter().filter(|l| l.contains("fragment")).count(), 2);
    }

    #[test]
    #[cfg_attr(debug_assertions, ignore = "a minute unoptimised; run with --release")]
    fn registered_fragments_are_sent_when_the_input_ends() {
        let params = FragmentsOperator::spec()
            .default_params()
            .with("frames_per_fragment", 6i64)
            .with("keyframe_interval", 5i64);
        let (rec, truth) = run(&params, 18, |_, rec| assert_eq!(rec.sent_on(1).count(), 0, "nothing before the end"));
        assert_near(&rec, &truth, 0.005);
        let logs = rec.log_lines();
        for line in &logs {
            eprintln!("{line}");
        }
        assert!(logs.iter().any(|l| l.contains("fragments built: 3 fragments, 18 frames")), "{logs:?}");
        assert!(logs.iter().any(|l| l.contains("pairs registered")), "{logs:?}");
        assert!(!logs.iter().any(|l| l.contains("failed")), "{logs:?}");
    }

    #[test]
    fn an_unknown_global_registration_is_refused() {
        let params = FragmentsOperator::spec().default_params().with("global_registration", "icp");
        assert!(FragmentsOperator::new(&params, &InitContext::new("frag")).is_err());
    }
}
