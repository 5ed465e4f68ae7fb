//! `recon/tsdf`: the operator around [`Tsdf`]. Integrates every `cellflow/RgbdFrame` it gets
//! (with the frame's own pose and labels) and, when its inputs close, meshes the volume, emits
//! it as a `cellflow/Mesh` (and writes it as PLY when `ply` is set), and emits the poses it
//! integrated with as a TUM trajectory (`cellflow/Text`, camera-to-world, one line a frame).
//!
//! **Separate label images.** When the optional `labels` input is wired, semantic labels may
//! come as `cellflow/Image` messages (`label16`, e.g. from a segmentation node) instead of
//! inside the frames. Pairing rule: a label image belongs to the frame with the **same
//! `timestamp_ns`** (the segmentation node stamps its output with its input's stamp). Frames
//! are integrated in arrival order; a frame without labels of its own waits until its label
//! image arrives, or until `label_wait` further messages (on either input) have arrived
//! without it: then it is integrated without labels and a warning names it. A frame that
//! carries labels is integrated with them at once. A label image whose size differs from the
//! frame's depth, or that is not `label16`, is an error naming the node and the stamp: that
//! frame is skipped. A label image no frame claims within `label_wait` messages is dropped
//! with a warning. When the inputs close, waiting frames are integrated without labels.

use std::collections::VecDeque;
use std::path::PathBuf;

use cellflow_api::schemas::{Encoding, ImageView, MessageBuf, RgbdFrameView, Text, type_names};
use cellflow_api::{
    InitContext, Input, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError, ParamSpec,
    ParamType, Params, PortSpec, PortType,
};

use crate::{LabelPalette, Observation, Tsdf, TsdfOptions, write_ply};

pub struct TsdfOperator {
    tsdf: Tsdf,
    node: String,
    ply: Option<PathBuf>,
    min_component: usize,
    palette: bool,
    integrated: u64,
    skipped: u64,
    /// TUM lines of the integrated frames' poses.
    trajectory: String,
    last_timestamp_ns: u64,
    pairing: LabelPairing,
}

/// Frames waiting for their label images, and label images waiting for their frames
/// (the pairing rule of the module docs).
struct LabelPairing {
    /// The `labels` input is wired: frames without labels of their own wait for one.
    wired: bool,
    /// Messages (on either input) a frame waits for its label image.
    wait: u64,
    /// Messages received so far on either input.
    received: u64,
    frames: VecDeque<Arrived>,
    labels: VecDeque<Arrived>,
}

/// A message and when (in [`LabelPairing::received`] counts) it arrived.
struct Arrived {
    message: MessageBuf,
    timestamp_ns: u64,
    at: u64,
    /// For frames: it has no labels of its own and the `labels` input is wired.
    needs_labels: bool,
}

/// Default of the `label_wait` parameter.
const DEFAULT_LABEL_WAIT: i64 = 8;

/// One TUM trajectory line `t tx ty tz qx qy qz qw` (camera-to-world).
fn tum_line(timestamp_ns: u64, pose: &nalgebra::Isometry3<f64>) -> String {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion().coords;
    format!(
        "{}.{:09} {} {} {} {} {} {} {}\n",
        timestamp_ns / 1_000_000_000,
        timestamp_ns % 1_000_000_000,
        t.x,
        t.y,
        t.z,
        q.x,
        q.y,
        q.z,
        q.w
    )
}

fn float(min: f64) -> ParamType {
    ParamType::Float { min: Some(min), max: None }
}

/// A parameter's value, or the spec default when the engine did not fill it in.
fn number(params: &Params, name: &str, default: f64) -> Result<f64, ParamError> {
    match params.f64(name) {
        Err(ParamError::Missing(_)) => Ok(default),
        other => other,
    }
}

impl Operator for TsdfOperator {
    fn spec() -> OperatorSpec {
        let d = TsdfOptions::default();
        OperatorSpec::new(
            "recon/tsdf",
            OperatorKind::Transform,
            "Sparse semantic TSDF (eqs. 4.4-4.9, Open3D legacy convention); meshes it when the input ends",
        )
        .input(PortSpec::new(
            "frame",
            PortType::Named(type_names::RGBD_FRAME),
            "registered colour + depth (+ label16 labels) with a world_from_camera pose; frames without one are skipped",
        ))
        .input(
            PortSpec::new(
                "labels",
                PortType::Named(type_names::IMAGE),
                "optional label16 images, each paired with the frame of the same timestamp_ns",
            )
            .optional(),
        )
        .output(PortSpec::new(
            "mesh",
            PortType::Named(type_names::MESH),
            "on stop: the mesh (world frame) with colours and, when frames had labels, class labels",
        ))
        .output(PortSpec::new(
            "trajectory",
            PortType::Named(type_names::TEXT),
            "on stop: the integrated frames' world_from_camera poses, TUM format (t tx ty tz qx qy qz qw)",
        ))
        .param(ParamSpec::with_default("voxel", float(1e-4), d.voxel_size, "voxel edge (m); 3/512 = Open3D's system"))
        .param(ParamSpec::with_default("trunc", float(1e-6), d.truncation, "truncation distance (m), eq. 4.7"))
        .param(ParamSpec::with_default("depth_min", float(0.0), d.depth_min, "depth below this is no data (m)"))
        .param(ParamSpec::with_default("depth_max", float(0.0), d.depth_max, "depth at or beyond this is no data (m)"))
        .param(ParamSpec::with_default("ply", ParamType::Path, "", "write the mesh here as binary PLY; empty = don't"))
        .param(ParamSpec::with_default(
            "min_component",
            ParamType::Int { min: Some(0), max: None },
            0i64,
            "drop connected mesh pieces with fewer triangles than this (0 = keep all)",
        ))
        .param(ParamSpec::with_default(
            "label_wait",
            ParamType::Int { min: Some(0), max: None },
            DEFAULT_LABEL_WAIT,
            "with `labels` wired: messages a frame waits for its label image before it is integrated without",
        ))
        .param(ParamSpec::with_default(
            "semantic_colours",
            ParamType::Bool,
            false,
            "colour labelled vertices by class (eq. 4.9) instead of by RGB",
        ))
    }

    fn new(params: &Params, ctx: &InitContext) -> Result<TsdfOperator, OperatorError> {
        let d = TsdfOptions::default();
        let options = TsdfOptions::new()
            .voxel_size(number(params, "voxel", d.voxel_size)?)
            .truncation(number(params, "trunc", d.truncation)?)
            .depth_range(number(params, "depth_min", d.depth_min)?, number(params, "depth_max", d.depth_max)?);
        let tsdf =
            options.build().map_err(|e| ParamError::Invalid { name: e.name.to_string(), reason: e.to_string() })?;
        let min_component = match params.usize("min_component") {
            Err(ParamError::Missing(_)) => 0,
            other => other?,
        };
        let palette = match params.bool("semantic_colours") {
            Err(ParamError::Missing(_)) => false,
            other => other?,
        };
        let wait = match params.usize("label_wait") {
            Err(ParamError::Missing(_)) => DEFAULT_LABEL_WAIT as usize,
            other => other?,
        };
        let pairing = LabelPairing {
            wired: ctx.input_names.iter().any(|name| name == "labels"),
            wait: wait as u64,
            received: 0,
            frames: VecDeque::new(),
            labels: VecDeque::new(),
        };
        Ok(TsdfOperator {
            pairing,
            tsdf,
            node: ctx.node_id.clone(),
            ply: params.opt_path("ply"),
            min_component,
            palette,
            integrated: 0,
            skipped: 0,
            trajectory: String::new(),
            last_timestamp_ns: 0,
        })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        self.pairing.received += 1;
        let at = self.pairing.received;
        if input.port == "labels" {
            match ImageView::parse(input.message) {
                Ok(view) => self.pairing.labels.push_back(Arrived {
                    message: input.message.clone(),
                    timestamp_ns: view.timestamp_ns,
                    at,
                    needs_labels: false,
                }),
                Err(e) => {
                    out.log(LogLevel::Warn, format!("{}: a `labels` message is not an image ({e}); dropped", self.node))
                }
            }
        } else {
            let frame = RgbdFrameView::parse(input.message)?;
            let needs_labels = self.pairing.wired && frame.labels.is_none();
            self.pairing.frames.push_back(Arrived {
                message: input.message.clone(),
                timestamp_ns: frame.timestamp_ns,
                at,
                needs_labels,
            });
        }
        self.release(out, false);
        Ok(())
    }

    fn on_stop(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        self.release(out, true);
        let mut mesh = self.tsdf.extract_mesh();
        if self.min_component > 0 {
            mesh.remove_small_components(self.min_component);
        }
        if self.palette {
            mesh.apply_palette(&LabelPalette::generated());
        }
        out.log(
            LogLevel::Info,
            format!(
                "{}: {} frames integrated, {} skipped; {} blocks, {:.1} B/voxel; mesh {} vertices, {} triangles",
                self.node,
                self.integrated,
                self.skipped,
                self.tsdf.block_count(),
                self.tsdf.bytes_per_voxel(),
                mesh.vertex_count(),
                mesh.triangle_count()
            ),
        );
        if let Some(path) = &self.ply {
            write_ply(&mesh, path).map_err(OperatorError::other)?;
        }
        out.send("mesh", mesh.to_message("world", self.last_timestamp_ns)?)?;
        out.send("trajectory", Text::build(&self.trajectory, self.last_timestamp_ns))?;
        Ok(())
    }
}

impl TsdfOperator {
    /// Integrates the waiting frames that may go now, in arrival order (the pairing rule of
    /// the module docs); with `closing`, all of them. Drops label images nobody claimed in time.
    fn release(&mut self, out: &mut Outputs<'_>, closing: bool) {
        while let Some(front) = self.pairing.frames.front() {
            let matched = if front.needs_labels {
                self.pairing.labels.iter().position(|l| l.timestamp_ns == front.timestamp_ns)
            } else {
                None
            };
            let timed_out = self.pairing.received - front.at >= self.pairing.wait;
            if front.needs_labels && matched.is_none() && !timed_out && !closing {
                break;
            }
            let frame = self.pairing.frames.pop_front().expect("front exists");
            let labels = matched.and_then(|i| self.pairing.labels.remove(i));
            if frame.needs_labels && labels.is_none() {
                out.log(
                    LogLevel::Warn,
                    format!(
                        "{}: no label image with stamp {} arrived within {} messages; frame integrated without labels",
                        self.node, frame.timestamp_ns, self.pairing.wait
                    ),
                );
            }
            self.integrate(&frame.message, labels.as_ref().map(|l| &l.message), out);
        }
        while let Some(front) = self.pairing.labels.front() {
            if !closing && self.pairing.received - front.at < self.pairing.wait {
                break;
            }
            let stale = self.pairing.labels.pop_front().expect("front exists");
            out.log(
                LogLevel::Warn,
                format!("{}: label image with stamp {} matched no frame; dropped", self.node, stale.timestamp_ns),
            );
        }
    }

    /// Integrates one frame, with `labels` (a `label16` image) replacing its own when given.
    /// A bad frame is skipped with a message naming it; it never stops the map.
    fn integrate(&mut self, message: &MessageBuf, labels: Option<&MessageBuf>, out: &mut Outputs<'_>) {
        let frame = match RgbdFrameView::parse(message) {
            Ok(frame) => frame,
            Err(e) => {
                self.skipped += 1;
                out.log(LogLevel::Warn, format!("{}: a frame could not be read ({e}); skipped", self.node));
                return;
            }
        };
        let label_view = match labels.map(ImageView::parse).transpose() {
            Ok(view) => view,
            Err(e) => {
                self.skipped += 1;
                out.log(
                    LogLevel::Error,
                    format!(
                        "{}: label image at stamp {} unreadable ({e}); frame skipped",
                        self.node, frame.timestamp_ns
                    ),
                );
                return;
            }
        };
        let mut observation = match Observation::from_frame(&frame, None) {
            Ok(observation) => observation,
            Err(e) => {
                self.skipped += 1;
                out.log(LogLevel::Warn, format!("frame {} ({}) skipped: {e}", frame.index, frame.frame_id));
                return;
            }
        };
        if let Some(view) = &label_view {
            let image = &view.image;
            let (w, h) = (frame.depth.width(), frame.depth.height());
            let pixels = match image.label16() {
                Ok(pixels) if image.width() == w && image.height() == h => pixels,
                Ok(_) => {
                    self.skipped += 1;
                    out.log(
                        LogLevel::Error,
                        format!(
                            "{}: label image at stamp {} is {}x{} but the depth is {w}x{h}; frame skipped",
                            self.node,
                            frame.timestamp_ns,
                            image.width(),
                            image.height()
                        ),
                    );
                    return;
                }
                Err(_) => {
                    self.skipped += 1;
                    out.log(
                        LogLevel::Error,
                        format!(
                            "{}: label image at stamp {} is {}, not {}; frame skipped",
                            self.node,
                            frame.timestamp_ns,
                            image.encoding().name(),
                            Encoding::Label16.name()
                        ),
                    );
                    return;
                }
            };
            observation.labels = Some(pixels);
        }
        match self.tsdf.integrate(&observation) {
            Ok(_) => {
                self.integrated += 1;
                self.trajectory.push_str(&tum_line(frame.timestamp_ns, &observation.world_from_camera));
                self.last_timestamp_ns = self.last_timestamp_ns.max(frame.timestamp_ns);
            }
            Err(e) => {
                self.skipped += 1;
                out.log(LogLevel::Warn, format!("frame {} ({}) skipped: {e}", frame.index, frame.frame_id));
            }
        }
    }
}
