//! `recon/odometry`: frame-to-frame RGB-D odometry as an operator.
//!
//! Each `cellflow/RgbdFrame` is aligned to the previous usable one
//! ([`track_motion`] with the previous frame as target: from the last estimated motion —
//! constant velocity — and then from the identity) and sent on:
//!
//! - `frame`: the input frame itself, unchanged (the same buffer, no pixel copy);
//! - `pose`: the estimate, a `cellflow/Pose` `world` ← camera stamped like the frame (a
//!   consumer pairs the two by time stamp, as `recon/tsdf` does);
//! - `status`: a `cellflow/OdometryStatus` ([`OdometryStatus`]) per frame.
//!
//! The first frame defines the world frame (its pose is the identity), or with
//! `init_from_ground_truth` the ground-truth pose it carries, so trajectories compare directly
//! with ground truth. A failed estimate keeps the previous pose, says why in the status and a
//! warning, and the frame still goes on; a frame without any depth in range is not used as the
//! next target (the next frame is aligned to the last frame that had depth).

use cellflow_api::schemas::{Pose, RgbdFrameView, Structured, type_names};
use cellflow_api::{
    InitContext, Input, ListLen, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError,
    ParamSpec, ParamType, Params, PortSpec, PortType,
};
use nalgebra::Isometry3;

use crate::Observation;
use crate::odometry::{OdometryFrame, OdometryOptions, OdometryStatus, schema_names, track_motion};

pub struct OdometryOperator {
    options: OdometryOptions,
    init_from_ground_truth: bool,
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

/// Gauss–Newton iterations per level from the `iterations` list: whole numbers of at least 1.
fn iterations(params: &Params, default: &[usize]) -> Result<Vec<usize>, ParamError> {
    let values = match params.f64_list("iterations") {
        Err(ParamError::Missing(_)) => return Ok(default.to_vec()),
        other => other?,
    };
    values
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            if v.fract() == 0.0 && (1.0..=MAX_ITERATIONS).contains(&v) {
                Ok(v as usize)
            } else {
                Err(ParamError::Invalid {
                    name: "iterations".into(),
                    reason: format!("element {i} is {v}, not a whole number of iterations from 1 to {MAX_ITERATIONS}"),
                })
            }
        })
        .collect()
}

/// The most Gauss–Newton iterations one pyramid level may take.
const MAX_ITERATIONS: f64 = 1000.0;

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
            "the input frame, unchanged (the same buffer); its estimated pose is on `pose`",
        ))
        .output(PortSpec::new(
            "pose",
            PortType::Named(type_names::POSE),
            "world_from_camera estimate, stamped like the frame",
        ))
        .output(PortSpec::new(
            "status",
            PortType::Named(schema_names::ODOMETRY_STATUS),
            "per frame: fitness, residuals, convergence, failure reason",
        ))
        .param(ParamSpec::with_default(
            "iterations",
            ParamType::FloatList { len: ListLen::between(1, 8), min: Some(1.0), max: Some(MAX_ITERATIONS) },
            d.iterations.iter().map(|&n| n as f64).collect::<Vec<f64>>(),
            "Gauss-Newton iterations per pyramid level, coarsest first, whole numbers (the count of entries = levels), e.g. [20, 10, 5]",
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

    fn new(params: &Params, _ctx: &InitContext) -> Result<OdometryOperator, OperatorError> {
        let d = OdometryOptions::default();
        let iterations = iterations(params, &d.iterations)?;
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
                (pose, OdometryStatus::of(view.index, &result))
            }
            _ => {
                // The first frame (or the first with depth): it defines the world frame.
                let pose = match (self.last_pose, view.world_from_camera) {
                    (Some(last), _) => last,
                    (None, Some(truth)) if self.init_from_ground_truth => truth,
                    _ => Isometry3::identity(),
                };
                (pose, OdometryStatus::first(view.index, current.valid_depth_pixels() > 0))
            }
        };
        if let Some(reason) = &status.failure {
            self.failures += 1;
            out.log(
                LogLevel::Warn,
                format!(
                    "frame {} ({}): odometry failed, keeping the previous pose: {reason}",
                    view.index, view.frame_id
                ),
            );
        }
        self.last_pose = Some(pose);
        if current.valid_depth_pixels() > 0 {
            self.previous = Some((current, pose));
        }

        out.send("frame", input.message.clone())?;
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
            out.log(LogLevel::Warn, format!("odometry failed on {} frames", self.failures));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::{Encoding, MessageBuf, PoseView, RgbdFrame, StructuredView};
    use cellflow_test_support::room::{self, DEPTH_SCALE, sweep};

    use super::*;

    fn message(index: u64, pose: &Isometry3<f64>, blank_depth: bool) -> MessageBuf {
        let k = room::camera(160, 120);
        let view = room::scene(k).render(pose);
        let mut depth = view.depth16(DEPTH_SCALE);
        if blank_depth {
            depth.iter_mut().for_each(|d| *d = 0);
        }
        RgbdFrame::new(k, Encoding::Rgb8, Encoding::Depth16, DEPTH_SCALE)
            .world_from_camera(Some(*pose))
            .index(index)
            .frame_id(format!("f{index}"))
            .timestamp_ns(index * 33_000_000)
            .build_from(bytemuck::cast_slice(&view.colour), bytemuck::cast_slice(&depth), None)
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
        // The frames go on unchanged (the same buffers); the poses are stamped like them.
        let out: Vec<&MessageBuf> = rec.sent_on(0).collect();
        assert_eq!(out.len(), 4);
        for (sent, original) in out.iter().zip(&frames) {
            assert_eq!(sent.as_ptr(), original.as_ptr(), "no pixel copy");
        }
        let stamps: Vec<u64> = rec.sent_on(1).map(|m| PoseView::parse(m).unwrap().timestamp_ns).collect();
        assert_eq!(stamps, vec![0, 33_000_000, 66_000_000, 99_000_000]);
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
    fn iteration_lists_must_be_whole_numbers_and_give_the_levels() {
        for bad in [vec![20.0, 10.5, 5.0], vec![20.0, 0.0], vec![]] {
            let params = OdometryOperator::spec().default_params().with("iterations", bad.clone());
            let err = OdometryOperator::new(&params, &InitContext::new("odo")).err().expect("refused");
            assert!(err.to_string().contains("iterations"), "{bad:?}: {err}");
        }
        let params = OdometryOperator::spec().default_params().with("iterations", [8.0, 4.0]);
        let op = OdometryOperator::new(&params, &InitContext::new("odo")).unwrap();
        assert_eq!(op.options.iterations, vec![8, 4]);
        assert_eq!(
            OdometryOperator::new(&OdometryOperator::spec().default_params(), &InitContext::new("odo"))
                .unwrap()
                .options
                .iterations,
            vec![20, 10, 5],
            "the default is Open3D's"
        );
    }
}
