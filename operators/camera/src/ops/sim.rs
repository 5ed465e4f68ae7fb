//! The `camera/sim` source: renders a scene file's frames along its camera path (or from one of
//! its fixed viewpoints) and emits them as `cellflow/RgbdFrame` (rgb8 + depth16 + label16
//! ground-truth labels + ground-truth pose). With `ground_truth: true` it also emits the
//! ground-truth instance and part ids of each frame as label16 images.

use std::time::{Duration, Instant};

use cellflow_api::schemas::{Encoding, Image, RgbdFrame, type_names};
use cellflow_api::{
    InitContext, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError, ParamSpec,
    ParamType, Params, PortSpec, PortType, SourceState,
};
use nalgebra::Isometry3;

use crate::sim::{Scene, TOP_DOWN};

pub struct SimCamera {
    scene: Scene,
    poses: Vec<Isometry3<f64>>,
    instances: bool,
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
        .output(PortSpec::new(
            "instances",
            PortType::Named(type_names::IMAGE),
            "ground-truth instance per pixel (label16: object index + 1, 0 = nothing), with `ground_truth: true`",
        ))
        .output(PortSpec::new(
            "parts",
            PortType::Named(type_names::IMAGE),
            "ground-truth part (solid) per pixel (label16: part index + 1), with `ground_truth: true`",
        ))
        .output(PortSpec::new(
            "classes",
            PortType::Named(type_names::IMAGE),
            "ground-truth class per pixel (label16: class index + 1, as the rgbd labels), with `ground_truth: true`",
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
        .param(ParamSpec::with_default(
            "viewpoint",
            ParamType::String,
            "",
            "a fixed view instead of the path: `top-down` or a name from the scene's camera.viewpoints \
             (frames default to 1)",
        ))
        .param(ParamSpec::with_default(
            "ground_truth",
            ParamType::Bool,
            false,
            "also emit ground-truth instance, part and class images on `instances`, `parts` and `classes`",
        ))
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
        let poses = match params.opt_str("viewpoint") {
            None => scene.trajectory(),
            Some(name) => {
                let pose = scene.viewpoint(name).ok_or_else(|| {
                    let mut names: Vec<&str> = scene.viewpoints.keys().map(String::as_str).collect();
                    names.push(TOP_DOWN);
                    OperatorError::BadInput(format!(
                        "viewpoint `{name}` is not in {} (it has {})",
                        path.display(),
                        names.join(", ")
                    ))
                })?;
                let frames = if count(params, "frames")? > 0 { scene.frames } else { 1 };
                scene.frames = frames;
                vec![pose; frames]
            }
        };
        let period = params.rate_period("fps")?;
        Ok(SimCamera {
            poses,
            instances: matches!(params.bool("ground_truth"), Ok(true)),
            scene,
            next: 0,
            period,
            started: None,
        })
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
        if self.instances {
            let (w, h) = (self.scene.intrinsics.width, self.scene.intrinsics.height);
            for (port, ids) in [("instances", &frame.instances), ("parts", &frame.parts), ("classes", &frame.labels)] {
                let image = Image::new(w, h, Encoding::Label16)
                    .frame_id("camera")
                    .timestamp_ns(frame.timestamp_ns)
                    .build_from(bytemuck::cast_slice(ids))?;
                out.send(port, image)?;
            }
        }
        self.next += 1;
        out.progress(self.next as u64, Some(self.poses.len() as u64));
        Ok(if self.next >= self.poses.len() { SourceState::Done } else { SourceState::Continue })
    }
}
