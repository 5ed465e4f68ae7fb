//! The `camera/sim` source: renders a scene file's frames along its camera path and emits them
//! as `cellflow/RgbdFrame` (rgb8 + depth16 + label16 ground-truth labels + ground-truth pose).

use std::time::{Duration, Instant};

use cellflow_api::schemas::{Encoding, RgbdFrame, type_names};
use cellflow_api::{
    InitContext, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError, ParamSpec,
    ParamType, Params, PortSpec, PortType, SourceState,
};
use nalgebra::Isometry3;

use crate::sim::Scene;

pub struct SimCamera {
    scene: Scene,
    poses: Vec<Isometry3<f64>>,
    next: usize,
    period: Option<Duration>,
    started: Option<Instant>,
}

fn count(params: &Params, name: &str) -> Result<usize, ParamError> {
    match params.usize(name) {
        Err(ParamError::Missing(_)) => Ok(0),
        other => other,
    }
}

impl Operator for SimCamera {
    fn spec() -> OperatorSpec {
        let count = ParamType::Int { min: Some(0), max: Some(8192) };
        OperatorSpec::new(
            "camera/sim",
            OperatorKind::Source,
            "Procedural RGB-D camera over a cell described by a scene YAML, with sensor noise and ground truth",
        )
        .output(PortSpec::new(
            "rgbd",
            PortType::Named(type_names::RGBD_FRAME),
            "colour (rgb8) + noisy depth (depth16) + ground-truth labels (label16) and world_from_camera",
        ))
        .param(ParamSpec::required("scene", ParamType::Path, "scene YAML (see graphs/scenes/cell.yaml)"))
        .param(ParamSpec::with_default(
            "frames",
            ParamType::Int { min: Some(0), max: Some(1_000_000) },
            0i64,
            "frames to render; 0 = the scene's camera.frames",
        ))
        .param(ParamSpec::with_default("width", count.clone(), 0i64, "image width; 0 = the scene's"))
        .param(ParamSpec::with_default("height", count, 0i64, "image height; 0 = the scene's"))
        .param(ParamSpec::with_default(
            "fps",
            ParamType::Float { min: Some(0.0), max: None },
            0.0,
            "frames per second; 0 = as fast as the graph takes them",
        ))
        .param(ParamSpec::with_default("noise", ParamType::Bool, true, "apply the scene's sensor model"))
    }

    fn new(params: &Params, _ctx: &InitContext) -> Result<SimCamera, OperatorError> {
        let path = params.path("scene")?;
        let mut scene = Scene::load(&path).map_err(|e| OperatorError::BadInput(e.to_string()))?;
        let (w, h) = (count(params, "width")?, count(params, "height")?);
        if w > 0 || h > 0 {
            if w == 0 || h == 0 {
                return Err(OperatorError::BadInput("set both width and height, or neither".into()));
            }
            scene = scene.with_image_size(w as u32, h as u32);
        }
        if let n @ 1.. = count(params, "frames")? {
            scene.frames = n;
        }
        if matches!(params.bool("noise"), Ok(false)) {
            scene.noise = scene.noise.clean();
        }
        let period = params.rate_period("fps")?;
        Ok(SimCamera { poses: scene.trajectory(), scene, next: 0, period, started: None })
    }

    fn poll_source(&mut self, out: &mut Outputs<'_>) -> Result<SourceState, OperatorError> {
        if self.next >= self.poses.len() {
            return Ok(SourceState::Done);
        }
        let started = *self.started.get_or_insert_with(|| {
            let k = self.scene.intrinsics;
            out.log(
                LogLevel::Info,
                format!(
                    "simulating `{}`: {} frames at {}x{}, {} objects of {} classes",
                    self.scene.name,
                    self.poses.len(),
                    k.width,
                    k.height,
                    self.scene.objects.len(),
                    self.scene.classes.len()
                ),
            );
            Instant::now()
        });
        if let Some(period) = self.period {
            let due = started + period.mul_f64(self.next as f64);
            let now = Instant::now();
            if due > now && !out.sleep(due - now) {
                return Ok(SourceState::Done);
            }
        }
        let frame = self.scene.frame(self.next, &self.poses[self.next]);
        let message =
            RgbdFrame::new(self.scene.intrinsics, Encoding::Rgb8, Encoding::Depth16, self.scene.noise.depth_scale)
                .index(frame.index)
                .frame_id("camera")
                .timestamp_ns(frame.timestamp_ns)
                .world_from_camera(Some(frame.world_from_camera))
                .with_labels()
                .build_from(
                    &frame.colour,
                    bytemuck::cast_slice(&frame.depth),
                    Some(bytemuck::cast_slice(&frame.labels)),
                )?;
        out.send("rgbd", message)?;
        self.next += 1;
        out.progress(self.next as u64, Some(self.poses.len() as u64));
        Ok(if self.next >= self.poses.len() { SourceState::Done } else { SourceState::Continue })
    }
}
