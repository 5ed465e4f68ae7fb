//! `recon/tsdf`: the operator around [`Tsdf`]. Integrates every `cellflow/RgbdFrame` it gets
//! (with its pose and labels) and, when its inputs close, meshes the volume and emits the
//! mesh as a `cellflow/Mesh`. Clean-up, semantic colours and files are other nodes' work
//! (`recon/mesh`, `io/write-files`).
//!
//! **Poses.** Without the optional `pose` input, each frame is integrated with the pose it
//! carries (its ground truth; a frame without one is skipped with a warning). With `pose`
//! wired (`cellflow/Pose`, e.g. from `recon/fragments`), each frame waits for the pose with
//! the **same `timestamp_ns`** and is integrated with it; its own pose is not used. The frame
//! itself is kept as its message handle while it waits (a reference count, not a pixel copy),
//! so frames may arrive long before their poses — `recon/fragments` sends its poses when its
//! input ends. A pose may also come before its frame. When the inputs close, frames still
//! without a pose are skipped and poses no frame claimed are dropped, each with a warning.
//!
//! **Separate label images.** When the optional `labels` input is wired, semantic labels may
//! come as `cellflow/Image` messages (`label16`, e.g. from a segmentation node) instead of
//! inside the frames. Pairing rule: a label image belongs to the frame with the **same
//! `timestamp_ns`** (the segmentation node stamps its output with its input's stamp). Frames
//! are integrated in arrival order; a frame without labels of its own waits until its label
//! image arrives, or until `label_wait` further messages (on any input) have arrived
//! without it: then it is integrated without labels and a warning names it. A frame that
//! carries labels is integrated with them at once. A label image whose size differs from the
//! frame's depth, or that is not `label16`, is an error naming the stamp: that frame is
//! skipped. A label image no frame claims within `label_wait` messages is dropped with a
//! warning; one whose frame is here waiting for its pose waits with it, however long. When the inputs close, waiting frames are integrated without labels.

use std::collections::{HashMap, VecDeque};

use cellflow_api::schemas::{Encoding, ImageView, MessageBuf, PoseView, RgbdFrameView, type_names};
use cellflow_api::{
    InitContext, Input, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError, ParamSpec,
    ParamType, Params, PortSpec, PortType,
};
use nalgebra::Isometry3;

use crate::{Observation, Tsdf, TsdfOptions};

pub struct TsdfOperator {
    tsdf: Tsdf,
    integrated: u64,
    skipped: u64,
    last_timestamp_ns: u64,
    pairing: Pairing,
}

/// Frames waiting for their poses and label images, and poses and label images waiting for
/// their frames (the pairing rules of the module docs).
struct Pairing {
    /// The `pose` input is wired: every frame waits for its pose.
    poses_wired: bool,
    /// The `labels` input is wired: frames without labels of their own wait for one.
    labels_wired: bool,
    /// Messages (on any input) a frame waits for its label image.
    label_wait: u64,
    /// Messages received so far on any input.
    received: u64,
    frames: VecDeque<WaitingFrame>,
    labels: VecDeque<Arrived>,
    /// Poses that came before their frame, by stamp.
    poses: HashMap<u64, Isometry3<f64>>,
}

struct WaitingFrame {
    message: MessageBuf,
    timestamp_ns: u64,
    /// When (in [`Pairing::received`] counts) it arrived.
    at: u64,
    /// It has no labels of its own and the `labels` input is wired.
    needs_labels: bool,
    /// The pose from the `pose` input, once it came.
    pose: Option<Isometry3<f64>>,
}

/// A label image and when it arrived.
struct Arrived {
    message: MessageBuf,
    timestamp_ns: u64,
    at: u64,
}

/// Default of the `label_wait` parameter.
const DEFAULT_LABEL_WAIT: i64 = 8;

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
            "registered colour + depth (+ label16 labels); its own world_from_camera is used unless `pose` is wired",
        ))
        .input(
            PortSpec::new(
                "pose",
                PortType::Named(type_names::POSE),
                "optional world_from_camera per frame, paired with the frame of the same timestamp_ns",
            )
            .optional(),
        )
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
        .param(ParamSpec::with_default("voxel", float(1e-4), d.voxel_size, "voxel edge (m); 3/512 = Open3D's system"))
        .param(ParamSpec::with_default("trunc", float(1e-6), d.truncation, "truncation distance (m), eq. 4.7"))
        .param(ParamSpec::with_default("depth_min", float(0.0), d.depth_min, "depth below this is no data (m)"))
        .param(ParamSpec::with_default("depth_max", float(0.0), d.depth_max, "depth at or beyond this is no data (m)"))
        .param(ParamSpec::with_default(
            "label_wait",
            ParamType::Int { min: Some(0), max: None },
            DEFAULT_LABEL_WAIT,
            "with `labels` wired: messages a frame waits for its label image before it is integrated without",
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
        let label_wait = match params.usize("label_wait") {
            Err(ParamError::Missing(_)) => DEFAULT_LABEL_WAIT as usize,
            other => other?,
        };
        let wired = |name: &str| ctx.input_names.iter().any(|n| n == name);
        let pairing = Pairing {
            poses_wired: wired("pose"),
            labels_wired: wired("labels"),
            label_wait: label_wait as u64,
            received: 0,
            frames: VecDeque::new(),
            labels: VecDeque::new(),
            poses: HashMap::new(),
        };
        Ok(TsdfOperator { tsdf, integrated: 0, skipped: 0, last_timestamp_ns: 0, pairing })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        self.pairing.received += 1;
        let at = self.pairing.received;
        match input.port {
            "labels" => match ImageView::parse(input.message) {
                Ok(view) => self.pairing.labels.push_back(Arrived {
                    message: input.message.clone(),
                    timestamp_ns: view.timestamp_ns,
                    at,
                }),
                Err(e) => out.log(LogLevel::Warn, format!("a `labels` message is not an image ({e}); dropped")),
            },
            "pose" => {
                let pose = PoseView::parse(input.message)?;
                let waiting =
                    self.pairing.frames.iter_mut().find(|f| f.pose.is_none() && f.timestamp_ns == pose.timestamp_ns);
                match waiting {
                    Some(frame) => frame.pose = Some(pose.frame_from_child),
                    None => {
                        self.pairing.poses.insert(pose.timestamp_ns, pose.frame_from_child);
                    }
                }
            }
            _ => {
                let frame = RgbdFrameView::parse(input.message)?;
                let needs_labels = self.pairing.labels_wired && frame.labels.is_none();
                let pose = self.pairing.poses.remove(&frame.timestamp_ns);
                self.pairing.frames.push_back(WaitingFrame {
                    message: input.message.clone(),
                    timestamp_ns: frame.timestamp_ns,
                    at,
                    needs_labels,
                    pose,
                });
            }
        }
        self.release(out, false);
        Ok(())
    }

    fn on_stop(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        self.release(out, true);
        let mut stamps: Vec<u64> = self.pairing.poses.drain().map(|(stamp, _)| stamp).collect();
        stamps.sort_unstable();
        if !stamps.is_empty() {
            out.log(
                LogLevel::Warn,
                format!("{} poses matched no frame (first stamp {}); dropped", stamps.len(), stamps[0]),
            );
        }
        out.stage_progress("marching cubes", 0, Some(1));
        let mesh = self.tsdf.extract_mesh();
        out.stage_progress("marching cubes", 1, Some(1));
        out.log(
            LogLevel::Info,
            format!(
                "{} frames integrated, {} skipped; {} blocks at {:.1} B per voxel; mesh of {} vertices and {} triangles",
                self.integrated,
                self.skipped,
                self.tsdf.block_count(),
                self.tsdf.bytes_per_voxel(),
                mesh.vertex_count(),
                mesh.triangle_count()
            ),
        );
        out.send("mesh", mesh.to_message("world", self.last_timestamp_ns)?)?;
        Ok(())
    }
}

impl TsdfOperator {
    /// Integrates the waiting frames that may go now, in arrival order (the pairing rules of
    /// the module docs); with `closing`, all of them. Drops label images nobody claimed in time.
    fn release(&mut self, out: &mut Outputs<'_>, closing: bool) {
        while let Some(front) = self.pairing.frames.front() {
            let matched = if front.needs_labels {
                self.pairing.labels.iter().position(|l| l.timestamp_ns == front.timestamp_ns)
            } else {
                None
            };
            let timed_out = self.pairing.received - front.at >= self.pairing.label_wait;
            let waits_for_labels = front.needs_labels && matched.is_none() && !timed_out;
            let waits_for_pose = self.pairing.poses_wired && front.pose.is_none();
            if (waits_for_labels || waits_for_pose) && !closing {
                break;
            }
            let frame = self.pairing.frames.pop_front().expect("front exists");
            let labels = matched.and_then(|i| self.pairing.labels.remove(i));
            if self.pairing.poses_wired && frame.pose.is_none() {
                self.skipped += 1;
                out.log(
                    LogLevel::Warn,
                    format!("no pose arrived for the frame with stamp {}; skipped", frame.timestamp_ns),
                );
                continue;
            }
            if frame.needs_labels && labels.is_none() {
                out.log(
                    LogLevel::Warn,
                    format!(
                        "no label image with stamp {} arrived within {} messages; frame integrated without labels",
                        frame.timestamp_ns, self.pairing.label_wait
                    ),
                );
            }
            self.integrate(&frame.message, frame.pose, labels.as_ref().map(|l| &l.message), out);
            let done = self.integrated + self.skipped;
            out.stage_progress("integration", done, Some(done + self.pairing.frames.len() as u64));
        }
        while let Some(front) = self.pairing.labels.front() {
            // A label image whose frame is here, waiting for its pose, is claimed: it waits with
            // the frame however long the pose takes (poses may come only when the sequence ends).
            let claimed = self.pairing.frames.iter().any(|f| f.needs_labels && f.timestamp_ns == front.timestamp_ns);
            if !closing && (claimed || self.pairing.received - front.at < self.pairing.label_wait) {
                break;
            }
            let stale = self.pairing.labels.pop_front().expect("front exists");
            out.log(LogLevel::Warn, format!("label image with stamp {} matched no frame; dropped", stale.timestamp_ns));
        }
    }

    /// Integrates one frame with `pose` (else its own) and `labels` (a `label16` image,
    /// replacing its own) when given. A bad frame is skipped with a message naming it; it
    /// never stops the map.
    fn integrate(
        &mut self,
        message: &MessageBuf,
        pose: Option<Isometry3<f64>>,
        labels: Option<&MessageBuf>,
        out: &mut Outputs<'_>,
    ) {
        let frame = match RgbdFrameView::parse(message) {
            Ok(frame) => frame,
            Err(e) => {
                self.skipped += 1;
                out.log(LogLevel::Warn, format!("a frame could not be read ({e}); skipped"));
                return;
            }
        };
        let label_view = match labels.map(ImageView::parse).transpose() {
            Ok(view) => view,
            Err(e) => {
                self.skipped += 1;
                out.log(
                    LogLevel::Error,
                    format!("label image at stamp {} unreadable ({e}); frame skipped", frame.timestamp_ns),
                );
                return;
            }
        };
        let mut observation = match Observation::from_frame(&frame, pose) {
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
                            "label image at stamp {} is {}x{} but the depth is {w}x{h}; frame skipped",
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
                            "label image at stamp {} is {}, not {}; frame skipped",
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
                self.last_timestamp_ns = self.last_timestamp_ns.max(frame.timestamp_ns);
            }
            Err(e) => {
                self.skipped += 1;
                out.log(LogLevel::Warn, format!("frame {} ({}) skipped: {e}", frame.index, frame.frame_id));
            }
        }
    }
}
