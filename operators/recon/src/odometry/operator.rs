//! `recon/odometry`: frame-to-frame RGB-D odometry as an operator.
//!
//! Each `cellflow/RgbdFrame` is aligned to the previous usable one
//! ([`track_motion`] with the previous frame as target: from the last estimated motion —
//! constant velocity — and then from the identity) and sent on:
//!
//! - `frame`: the same frame with `world_from_camera` set to the estimate. The message format
//!   has no in-place pose update, so the pixels are copied once into the new message (about
//!   1.5 MB per 640×480 frame, well under a millisecond); the ground-truth pose the input
//!   carried is not in it (the camera's own output still has it).
//! - `pose`: `cellflow/Pose` `world` ← camera, stamped like the frame.
//! - `status`: a `cellflow/OdometryStatus` ([`OdometryStatus`]) per frame.
//!
//! The first frame defines the world frame (its pose is the identity), or with
//! `init_from_ground_truth` the ground-truth pose it carries, so trajectories compare directly
//! with ground truth. A failed estimate keeps the previous pose, says why in the status and a
//! warning, and the frame still goes on; a frame without any depth in range is not used as the
//! next target (the next frame is aligned to the last frame that had depth).

use cellflow_api::schemas::{Pose, RgbdFrame, RgbdFrameView, Structured, type_names};
use cellflow_api::{
    InitContext, Input, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError, ParamSpec,
    ParamType, Params, PortSpec, PortType,
};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use super::{OdometryFrame, OdometryOptions, OdometryResult, track_motion};
use crate::Observation;

/// Schema names of this module's structured messages.
pub mod schema_names {
    pub const ODOMETRY_STATUS: &str = "cellflow/OdometryStatus";
}

/// The JSON payload of `cellflow/OdometryStatus`: how the estimate of one frame went.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OdometryStatus {
    /// The frame's index in its sequence.
    pub frame: u64,
    /// False when the estimate failed and the previous pose was kept.
    pub ok: bool,
    /// Fraction of valid depth pixels with a correspondence (1 for the first frame).
    pub fitness: f64,
    /// RMS geometric residual (m) at the estimate.
    pub depth_rmse: f64,
    pub intensity_rmse: f64,
    pub converged: bool,
    pub iterations: usize,
    /// Why the estimate failed, in words; absent on success.
    pub failure: Option<String>,
}

pub struct OdometryOperator {
    options: OdometryOptions,
    init_from_ground_truth: bool,
    node: String,
    /// The last frame with depth, and its pose in the world.
    previous: Option<(OdometryFrame, Isometry3<f64>)>,
    /// The pose given to the last frame (kept by a failure).
    last_pose: Option<Isometry3<f64>>,
    /// The last successful `target_from_source` (the constant-velocity guess); None after a
    /// failure or a frame without depth.
    velocity: Option<Isometry3<f64>>,
    failures: u64,
}

fn float(min: f64) -> ParamType {
    ParamType::Float { min: Some(min), max: None }
}

/// A parameter's value, or `default` when the engine did not fill it in.
fn or_default<T>(value: Result<T, ParamError>, default: T) -> Result<T, ParamError> {
    match value {
        Err(ParamError::Missing(_)) => Ok(default),
        other => other,
    }
}

/// "20,10,5" → [20, 10, 5].
fn parse_iterations(text: &str) -> Result<Vec<usize>, ParamError> {
    text.split(',').map(|s| s.trim().parse::<usize>()).collect::<Result<Vec<_>, _>>().map_err(|e| ParamError::Invalid {
        name: "iterations".into(),
        reason: format!("`{text}` is not a comma-separated list of counts: {e}"),
    })
}

impl Operator for OdometryOperator {
    fn spec() -> OperatorSpec {
        let d = OdometryOptions::default();
        OperatorSpec::new(
            "recon/odometry",
            OperatorKind::Transform,
            "Frame-to-frame RGB-D odometry (hybrid photometric + geometric term, coarse-to-fine, Gauss-Newton on se(3))",
        )
        .input(PortSpec::new("frame", PortType::Named(type_names::RGBD_FRAME), "registered colour + depth"))
        .output(PortSpec::new(
            "frame",
            PortType::Named(type_names::RGBD_FRAME),
            "the input frame with world_from_camera = the estimated pose (pixels copied once)",
        ))
        .output(PortSpec::new("pose", PortType::Named(type_names::POSE), "world_from_camera estimate"))
        .output(PortSpec::new(
            "status",
            PortType::Named(schema_names::ODOMETRY_STATUS),
            "per frame: fitness, residuals, convergence, failure reason",
        ))
        .param(ParamSpec::with_default(
            "iterations",
            ParamType::String,
            "20,10,5",
            "Gauss-Newton iterations per pyramid level, coarsest first (the count of entries = levels)",
        ))
        .param(ParamSpec::with_default("depth_min", float(0.0), d.depth_min, "depth below this is ignored (m)"))
        .param(ParamSpec::with_default("depth_max", float(0.0), d.depth_max, "depth at or beyond this is ignored (m)"))
        .param(ParamSpec::with_default(
            "max_depth_diff",
            float(1e-6),
            d.max_depth_diff,
            "largest depth difference of a correspondence (m)",
        ))
        .param(ParamSpec::with_default(
            "min_fitness",
            ParamType::Float { min: Some(0.0), max: Some(1.0) },
            d.min_fitness,
            "below this fraction of pixels with a correspondence, the estimate fails",
        ))
        .param(ParamSpec::with_default(
            "init_from_ground_truth",
            ParamType::Bool,
            true,
            "start from the first frame's ground-truth pose when it has one (else the identity)",
        ))
    }

    fn new(params: &Params, ctx: &InitContext) -> Result<OdometryOperator, OperatorError> {
        let d = OdometryOptions::default();
        let iterations = match params.str("iterations") {
            Err(ParamError::Missing(_)) => d.iterations.clone(),
            other => parse_iterations(other?)?,
        };
        let options = OdometryOptions {
            iterations,
            depth_min: or_default(params.f64("depth_min"), d.depth_min)?,
            depth_max: or_default(params.f64("depth_max"), d.depth_max)?,
            max_depth_diff: or_default(params.f64("max_depth_diff"), d.max_depth_diff)?,
            min_fitness: or_default(params.f64("min_fitness"), d.min_fitness)?,
            ..d
        };
        options.validate().map_err(|e| ParamError::Invalid { name: e.name.to_string(), reason: e.reason.clone() })?;
        Ok(OdometryOperator {
            options,
            init_from_ground_truth: or_default(params.bool("init_from_ground_truth"), true)?,
            node: ctx.node_id.clone(),
            previous: None,
            last_pose: None,
            velocity: None,
            failures: 0,
        })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let view = RgbdFrameView::parse(input.message)?;
        let observation = Observation::from_frame(&view, Some(Isometry3::identity()))
            .map_err(|e| OperatorError::BadInput(format!("frame {} ({}): {e}", view.index, view.frame_id)))?;
        let current = OdometryFrame::new(&observation, &self.options)
            .map_err(|e| OperatorError::BadInput(format!("frame {} ({}): {e}", view.index, view.frame_id)))?;

        let (pose, status) = match (&self.previous, self.last_pose) {
            (Some((target, world_from_target)), Some(last_pose)) => {
                let result = track_motion(&current, target, self.velocity.as_ref(), &self.options)
                    .map_err(|e| OperatorError::BadInput(format!("frame {} ({}): {e}", view.index, view.frame_id)))?;
                self.velocity = result.is_success().then_some(result.target_from_source);
                let pose = if result.is_success() { world_from_target * result.target_from_source } else { last_pose };
                (pose, status_of(view.index, &result))
            }
            _ => {
                // The first frame (or the first with depth): it defines the world frame.
                let pose = match (self.last_pose, view.world_from_camera) {
                    (Some(last), _) => last,
                    (None, Some(truth)) if self.init_from_ground_truth => truth,
                    _ => Isometry3::identity(),
                };
                let status = OdometryStatus {
                    frame: view.index,
                    ok: current.valid_depth_pixels() > 0,
                    fitness: 1.0,
                    depth_rmse: 0.0,
                    intensity_rmse: 0.0,
                    converged: true,
                    iterations: 0,
                    failure: (current.valid_depth_pixels() == 0).then(|| "the frame has no depth in range".to_string()),
                };
                (pose, status)
            }
        };
        if let Some(reason) = &status.failure {
            self.failures += 1;
            out.log(
                LogLevel::Warn,
                format!(
                    "{}: frame {} ({}): odometry failed, keeping the previous pose: {reason}",
                    self.node, view.index, view.frame_id
                ),
            );
        }
        self.last_pose = Some(pose);
        if current.valid_depth_pixels() > 0 {
            self.previous = Some((current, pose));
        }

        let mut builder =
            RgbdFrame::new(view.intrinsics, view.colour.encoding(), view.depth.encoding(), view.depth.depth_scale())
                .world_from_camera(Some(pose))
                .index(view.index)
                .frame_id(view.frame_id)
                .timestamp_ns(view.timestamp_ns);
        if view.labels.is_some() {
            builder = builder.with_labels();
        }
        let rebuilt = builder.build_from(view.colour.bytes(), view.depth.bytes(), view.labels.map(|l| l.bytes()))?;
        out.send("frame", rebuilt)?;
        let pose_message = Pose {
            frame_from_child: pose,
            frame_id: "world".into(),
            child_frame_id: view.frame_id.to_string(),
            timestamp_ns: view.timestamp_ns,
        };
        out.send("pose", pose_message.build())?;
        out.send("status", Structured::encode(schema_names::ODOMETRY_STATUS, &status, view.timestamp_ns)?)?;
        Ok(())
    }

    fn on_stop(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        if self.failures > 0 {
            out.log(LogLevel::Warn, format!("{}: odometry failed on {} frames", self.node, self.failures));
        }
        Ok(())
    }
}

fn status_of(frame: u64, result: &OdometryResult) -> OdometryStatus {
    OdometryStatus {
        frame,
        ok: result.is_success(),
        fitness: result.fitness,
        depth_rmse: result.depth_rmse,
        intensity_rmse: result.intensity_rmse,
        converged: result.converged,
        iterations: result.iterations,
        failure: result.failure.as_ref().map(|f| f.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::{Encoding, MessageBuf, PoseView, StructuredView};

    use super::*;
    use crate::test_scene::{DEPTH_SCALE, camera, render, sweep};

    fn message(index: u64, pose: &Isometry3<f64>, blank_depth: bool) -> MessageBuf {
        let k = camera(160, 120);
        let mut view = render(k, pose);
        if blank_depth {
            view.depth.iter_mut().for_each(|d| *d = 0);
        }
        RgbdFrame::new(k, Encoding::Rgb8, Encoding::Depth16, DEPTH_SCALE)
            .world_from_camera(Some(*pose))
            .index(index)
            .frame_id(format!("f{index}"))
            .timestamp_ns(index * 33_000_000)
            .build_from(bytemuck::cast_slice(&view.colour), bytemuck::cast_slice(&view.depth), None)
            .unwrap()
    }

    fn run(params: Params, frames: &[MessageBuf]) -> RecordingEmitter {
        let spec = OdometryOperator::spec();
        let mut op = OdometryOperator::new(&params, &InitContext::new("odo")).unwrap();
        let mut rec = RecordingEmitter::default();
        for m in frames {
            op.on_input(Input { port: "frame", index: 0, message: m }, &mut rec.outputs(&spec)).unwrap();
        }
        op.on_stop(&mut rec.outputs(&spec)).unwrap();
        rec
    }

    fn statuses(rec: &RecordingEmitter) -> Vec<OdometryStatus> {
        rec.sent_on(2)
            .map(|m| StructuredView::parse(m).unwrap().decode(schema_names::ODOMETRY_STATUS).unwrap())
            .collect()
    }

    #[test]
    fn tracks_a_sequence_and_a_lost_frame_keeps_the_previous_pose() {
        let truth = sweep(10);
        // Frame 2 has lost its depth: it keeps frame 1's pose, and frame 3 is aligned to frame 1.
        let frames: Vec<MessageBuf> = (0..4).map(|i| message(i as u64, &truth[i], i == 2)).collect();
        let rec = run(OdometryOperator::spec().default_params(), &frames);
        let poses: Vec<Isometry3<f64>> = rec.sent_on(1).map(|m| PoseView::parse(m).unwrap().frame_from_child).collect();
        assert_eq!(poses.len(), 4);
        assert!((poses[0].translation.vector - truth[0].translation.vector).norm() < 1e-9, "starts at ground truth");
        assert_eq!(poses[2], poses[1], "a failure keeps the previous pose");
        for i in [1, 3] {
            let error = (truth[i].inverse() * poses[i]).translation.vector.norm();
            assert!(error < 0.003, "frame {i}: {error} m off");
        }
        let status = statuses(&rec);
        assert!(status[0].ok && status[1].ok && status[3].ok, "{status:?}");
        assert!(!status[2].ok && status[2].failure.as_deref().unwrap().contains("no depth"), "{status:?}");
        assert!(rec.log_lines().iter().any(|l| l.contains("frame 2 (f2)") && l.contains("keeping the previous pose")));
        // The frames carry the estimate.
        let out: Vec<RgbdFrameView> = rec.sent_on(0).map(|m| RgbdFrameView::parse(m).unwrap()).collect();
        assert_eq!(out.len(), 4);
        assert_eq!(out[3].world_from_camera, Some(poses[3]));
        assert_eq!(out[3].depth.bytes(), RgbdFrameView::parse(&frames[3]).unwrap().depth.bytes());
        assert_eq!((out[3].index, out[3].frame_id, out[3].timestamp_ns), (3, "f3", 99_000_000));
    }

    #[test]
    fn without_ground_truth_initialisation_the_first_frame_is_the_world() {
        let truth = sweep(10);
        let frames = [message(0, &truth[0], false)];
        let rec = run(OdometryOperator::spec().default_params().with("init_from_ground_truth", false), &frames);
        let pose = PoseView::parse(rec.sent_on(1).next().unwrap()).unwrap().frame_from_child;
        assert_eq!(pose, Isometry3::identity());
    }

    #[test]
    fn bad_iteration_lists_are_parameter_errors() {
        for text in ["20,ten,5", ""] {
            let params = OdometryOperator::spec().default_params().with("iterations", text);
            let err = OdometryOperator::new(&params, &InitContext::new("odo")).err().expect("refused");
            assert!(err.to_string().contains("iterations"), "{err}");
        }
    }
}
