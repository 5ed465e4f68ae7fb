//! `io/write-files`: a sink that writes every message it receives to a file, in the format
//! each message type has outside cellflow:
//!
//! | message | file |
//! |---|---|
//! | `Image` rgb8 / mono8 | 8-bit PNG |
//! | `Image` depth16 / label16 | 16-bit PNG, raw values |
//! | `Image` depth32f | 16-bit PNG in millimetres |
//! | `RgbdFrame` | `colour/`, `depth/` (16-bit, raw), `labels/` PNGs; pose appended to `poses.txt` (TUM line) |
//! | `PointCloud` | binary little-endian PLY |
//! | `Mesh` | binary little-endian PLY with faces |
//! | `Structured` `cellflow/OccupancyGrid` | ROS map_server `.pgm` + `.yaml` |
//! | `Structured` (other schemas) | pretty JSON of the payload |
//! | `Text` | UTF-8 `.txt` |
//! | `Pose` | TUM line appended to `poses.txt` |
//! | `CameraInfo` | JSON in Open3D's intrinsics form, plus the distortion |
//!
//! Layout `sequence` writes `DIR/<input>/<counter:06>.<ext>` (one file per message);
//! `latest` overwrites `DIR/<input>.<ext>` (final artefacts like a mesh), through a temporary
//! file and a rename so a reader never sees half a file; `jsonl` appends every message of an
//! input as one line of `DIR/<input>.jsonl` (a log of a run, such as an arm's states), each line
//! `{"timestamp_ns": …, "schema": …, "data": …}` with the structured payload as `data` (a text
//! as a string, a pose as translation and rotation), started afresh by each run; binary
//! messages (images, clouds, meshes) have no line form and are an error in this layout.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use cellflow_api::schemas::{
    CameraInfoView, Encoding, ImageRef, ImageView, MeshView, MessageKind, PointCloudView, PoseView, RgbdFrameView,
    StructuredView, TextView,
};
use cellflow_api::{
    InitContext, Input, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamSpec, ParamType,
    Params, PortType,
};
use nalgebra::Isometry3;

use cellflow_api::schemas::{OccupancyGridMsg, type_names::OCCUPANCY_GRID};
use cellflow_formats::ply::{PlyWriteError, write_cloud, write_mesh};
use cellflow_formats::png::{write_gray16, write_mono8, write_rgb8};
use cellflow_formats::ros_map;
use cellflow_formats::tum::pose_line;

/// The comment line of every PLY this operator writes.
const PLY_COMMENT: &str = "written by cellflow io/write-files";

/// Where files go.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// `DIR/<input>/<counter:06>.<ext>`: one file per message.
    Sequence,
    /// `DIR/<input>.<ext>`, overwritten by each message.
    Latest,
    /// `DIR/<input>.jsonl`, one line per message.
    JsonLines,
}

impl Layout {
    const NAMES: &'static [&'static str] = &["sequence", "latest", "jsonl"];

    fn parse(name: &str) -> Option<Layout> {
        match name {
            "sequence" => Some(Layout::Sequence),
            "latest" => Some(Layout::Latest),
            "jsonl" => Some(Layout::JsonLines),
            _ => None,
        }
    }
}

/// Per input: how many messages it wrote, whether its `poses.txt` was started this run, and its
/// open JSON Lines file.
#[derive(Debug, Default)]
struct InputState {
    count: u64,
    poses_started: bool,
    lines: Option<BufWriter<File>>,
}

pub struct WriteFiles {
    dir: PathBuf,
    layout: Layout,
    inputs: Vec<InputState>,
    files_written: u64,
}

fn io_error(path: &Path, source: std::io::Error) -> OperatorError {
    OperatorError::io(path.display().to_string(), source)
}

/// Input names become file and folder names: refuse ones that would leave `dir` or hide.
fn check_file_name(name: &str) -> Result<(), OperatorError> {
    if name.is_empty() || name.contains(['/', '\\']) || name.starts_with('.') {
        return Err(OperatorError::BadInput(format!("input `{name}` cannot be used as a file name")));
    }
    Ok(())
}

fn create_dir(path: &Path) -> Result<(), OperatorError> {
    std::fs::create_dir_all(path).map_err(|e| io_error(path, e))
}

/// One TUM trajectory line `t tx ty tz qx qy qz qw`, newline-terminated.
fn tum_pose_line(timestamp_ns: u64, pose: &Isometry3<f64>) -> String {
    pose_line(timestamp_ns, pose) + "\n"
}

fn ply_io(e: PlyWriteError) -> std::io::Error {
    match e {
        PlyWriteError::Io(e) => e,
        other => std::io::Error::new(std::io::ErrorKind::InvalidData, other.to_string()),
    }
}

/// Writes one image as PNG: 8-bit for rgb8 and mono8, 16-bit raw for depth16 and label16,
/// 16-bit millimetres for depth32f (no reading, NaN or <= 0 → 0; beyond 65.535 m saturates).
fn write_image_png(path: &Path, image: &ImageRef<'_>) -> Result<(), OperatorError> {
    let (w, h) = (image.width(), image.height());
    let result = match image.encoding() {
        Encoding::Rgb8 => write_rgb8(path, w, h, image.bytes()),
        Encoding::Mono8 => write_mono8(path, w, h, image.bytes()),
        Encoding::Depth16 => write_gray16(path, w, h, image.depth16()?),
        Encoding::Label16 => write_gray16(path, w, h, image.label16()?),
        Encoding::Depth32f => {
            let mm: Vec<u16> = image
                .depth32f()?
                .iter()
                .map(|&m| if m.is_finite() && m > 0.0 { (m * 1000.0).round().min(65535.0) as u16 } else { 0 })
                .collect();
            write_gray16(path, w, h, &mm)
        }
    };
    result.map_err(OperatorError::other)
}

impl WriteFiles {
    /// The path of this message's file with extension `ext` (`sequence`: a numbered file in
    /// the input's folder; `latest`: next to the folder, named after the input).
    fn target(&self, input: &str, count: u64, ext: &str) -> Result<PathBuf, OperatorError> {
        Ok(match self.layout {
            Layout::Sequence => {
                let dir = self.dir.join(input);
                create_dir(&dir)?;
                dir.join(format!("{count:06}.{ext}"))
            }
            Layout::Latest | Layout::JsonLines => self.dir.join(format!("{input}.{ext}")),
        })
    }

    /// Appends one line to the input's `.jsonl` file (created, or emptied, by its first line).
    fn write_line(&mut self, input: &str, index: usize, line: &serde_json::Value) -> Result<(), OperatorError> {
        let path = self.dir.join(format!("{input}.jsonl"));
        if self.inputs[index].lines.is_none() {
            let file = File::create(&path).map_err(|e| io_error(&path, e))?;
            self.inputs[index].lines = Some(BufWriter::new(file));
            self.files_written += 1;
        }
        let Some(out) = self.inputs[index].lines.as_mut() else { return Ok(()) };
        // Flushed per line, so a reader during the run sees whole lines.
        serde_json::to_writer(&mut *out, line)
            .map_err(std::io::Error::from)
            .and_then(|()| out.write_all(b"\n"))
            .and_then(|()| out.flush())
            .map_err(|e| io_error(&path, e))
    }

    /// The line of one message in the `jsonl` layout.
    fn json_line(name: &str, msg: &cellflow_api::MessageBuf) -> Result<serde_json::Value, OperatorError> {
        let (timestamp_ns, schema, data) = match msg.raw()?.kind() {
            MessageKind::Structured => {
                let view = StructuredView::parse(msg)?;
                let value: serde_json::Value = serde_json::from_slice(view.json).map_err(|e| {
                    OperatorError::BadInput(format!("structured message `{}` does not hold JSON: {e}", view.schema))
                })?;
                (view.timestamp_ns, view.schema.to_string(), value)
            }
            MessageKind::Text => {
                let view = TextView::parse(msg)?;
                (msg.raw()?.timestamp_ns(), MessageKind::Text.type_name().to_string(), serde_json::json!(view.text))
            }
            MessageKind::Pose => {
                let view = PoseView::parse(msg)?;
                let pose = &view.frame_from_child;
                let q = pose.rotation.coords;
                let data = serde_json::json!({
                    "frame_id": view.frame_id,
                    "child_frame_id": view.child_frame_id,
                    "translation": [pose.translation.x, pose.translation.y, pose.translation.z],
                    "rotation_xyzw": [q.x, q.y, q.z, q.w],
                });
                (view.timestamp_ns, MessageKind::Pose.type_name().to_string(), data)
            }
            other => {
                return Err(OperatorError::BadInput(format!(
                    "layout `jsonl` writes structured, text and pose messages; input `{name}` carries {}",
                    other.type_name()
                )));
            }
        };
        Ok(serde_json::json!({ "timestamp_ns": timestamp_ns, "schema": schema, "data": data }))
    }

    fn write_rgbd(&mut self, input: &str, index: usize, frame: &RgbdFrameView<'_>) -> Result<(), OperatorError> {
        let count = self.inputs[index].count;
        let root = self.dir.join(input);
        let layout = self.layout;
        let name = |part: &str| match layout {
            Layout::Sequence => PathBuf::from(part).join(format!("{count:06}.png")),
            Layout::Latest | Layout::JsonLines => PathBuf::from(format!("{part}.png")),
        };
        let mut images = vec![("colour", frame.colour), ("depth", frame.depth)];
        if let Some(labels) = frame.labels {
            images.push(("labels", labels));
        }
        for (part, image) in images {
            let path = root.join(name(part));
            create_dir(path.parent().unwrap_or(&root))?;
            self.finish_file(&path, |path| write_image_png(path, &image))?;
        }
        if let Some(pose) = frame.world_from_camera {
            self.write_pose(&root, index, frame.timestamp_ns, &pose)?;
        }
        Ok(())
    }

    /// Appends (`sequence`) or overwrites (`latest`) `poses.txt` in `dir` with one TUM line.
    fn write_pose(
        &mut self,
        dir: &Path,
        index: usize,
        timestamp_ns: u64,
        pose: &Isometry3<f64>,
    ) -> Result<(), OperatorError> {
        create_dir(dir)?;
        let path = dir.join("poses.txt");
        let line = tum_pose_line(timestamp_ns, pose);
        if self.layout == Layout::Latest {
            return self.write_bytes(&path, |out| out.write_all(line.as_bytes()));
        }
        // The first pose of a run truncates the file, so two runs into one folder do not mix.
        let state = &mut self.inputs[index];
        let mut options = OpenOptions::new();
        if state.poses_started {
            options.append(true);
        } else {
            options.write(true).truncate(true).create(true);
            state.poses_started = true;
            self.files_written += 1;
        }
        let mut file = options.open(&path).map_err(|e| io_error(&path, e))?;
        file.write_all(line.as_bytes()).map_err(|e| io_error(&path, e))?;
        Ok(())
    }

    /// Writes one file: directly for `sequence`; for `latest` through `NAME.tmp` and a rename,
    /// so a reader of the file sees the old version or the new one, never a part.
    fn finish_file(
        &mut self,
        path: &Path,
        write: impl FnOnce(&Path) -> Result<(), OperatorError>,
    ) -> Result<(), OperatorError> {
        match self.layout {
            Layout::Sequence => write(path)?,
            Layout::Latest | Layout::JsonLines => {
                let mut tmp = path.as_os_str().to_owned();
                tmp.push(".tmp");
                let tmp = PathBuf::from(tmp);
                write(&tmp)?;
                std::fs::rename(&tmp, path).map_err(|e| io_error(path, e))?;
            }
        }
        self.files_written += 1;
        Ok(())
    }

    fn write_bytes(
        &mut self,
        path: &Path,
        write: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
    ) -> Result<(), OperatorError> {
        self.finish_file(path, |path| {
            let file = File::create(path).map_err(|e| io_error(path, e))?;
            let mut out = BufWriter::new(file);
            write(&mut out).and_then(|()| out.flush()).map_err(|e| io_error(path, e))
        })
    }
}

impl Operator for WriteFiles {
    fn spec() -> OperatorSpec {
        OperatorSpec::new(
            "io/write-files",
            OperatorKind::Sink,
            "Writes messages to files: PNG for images and RGB-D frames, PLY for clouds, JSON, text",
        )
        .variadic_inputs(PortType::Any)
        .param(ParamSpec::required("dir", ParamType::Path, "output folder (created if missing)"))
        .param(ParamSpec::with_default(
            "layout",
            ParamType::Choice(Layout::NAMES),
            "sequence",
            "`sequence`: DIR/<input>/<NNNNNN>.<ext> per message; `latest`: DIR/<input>.<ext>, overwritten; `jsonl`: one line per message in DIR/<input>.jsonl",
        ))
    }

    fn new(params: &Params, ctx: &InitContext) -> Result<WriteFiles, OperatorError> {
        let dir = params.path("dir")?;
        let layout_name = params.str("layout")?;
        let layout = Layout::parse(layout_name).ok_or_else(|| {
            OperatorError::BadInput(format!("layout `{layout_name}` is not one of {}", Layout::NAMES.join(", ")))
        })?;
        for name in &ctx.input_names {
            check_file_name(name)?;
        }
        create_dir(&dir)?;
        let inputs = ctx.input_names.iter().map(|_| InputState::default()).collect();
        Ok(WriteFiles { dir, layout, inputs, files_written: 0 })
    }

    fn on_input(&mut self, input: Input<'_>, _out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        check_file_name(input.port)?;
        if input.index >= self.inputs.len() {
            self.inputs.resize_with(input.index + 1, InputState::default);
        }
        let (name, index, msg) = (input.port, input.index, input.message);
        let count = self.inputs[index].count;
        if self.layout == Layout::JsonLines {
            let line = WriteFiles::json_line(name, msg)?;
            self.write_line(name, index, &line)?;
            self.inputs[index].count += 1;
            return Ok(());
        }
        match msg.raw()?.kind() {
            MessageKind::Image => {
                let view = ImageView::parse(msg)?;
                let path = self.target(name, count, "png")?;
                self.finish_file(&path, |path| write_image_png(path, &view.image))?;
            }
            MessageKind::RgbdFrame => {
                let frame = RgbdFrameView::parse(msg)?;
                self.write_rgbd(name, index, &frame)?;
            }
            MessageKind::PointCloud => {
                let cloud = PointCloudView::parse(msg)?;
                let path = self.target(name, count, "ply")?;
                self.write_bytes(&path, |out| write_cloud(out, PLY_COMMENT, &cloud).map_err(ply_io))?;
            }
            MessageKind::Mesh => {
                let mesh = MeshView::parse(msg)?;
                let path = self.target(name, count, "ply")?;
                self.write_bytes(&path, |out| write_mesh(out, PLY_COMMENT, &mesh).map_err(ply_io))?;
            }
            MessageKind::Structured if StructuredView::parse(msg)?.schema == OCCUPANCY_GRID => {
                let grid: OccupancyGridMsg = StructuredView::parse(msg)?
                    .decode(OCCUPANCY_GRID)
                    .and_then(|grid: OccupancyGridMsg| grid.validate().map(|()| grid))
                    .map_err(|e| OperatorError::BadInput(format!("input `{name}`: {e}")))?;
                let pgm = self.target(name, count, "pgm")?;
                let yaml = pgm.with_extension("yaml");
                let image = pgm.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                self.write_bytes(&pgm, |out| out.write_all(&ros_map::pgm(&grid)))?;
                self.write_bytes(&yaml, |out| out.write_all(ros_map::yaml(&grid, &image).as_bytes()))?;
            }
            MessageKind::Structured => {
                let view = StructuredView::parse(msg)?;
                let value: serde_json::Value = serde_json::from_slice(view.json).map_err(|e| {
                    OperatorError::BadInput(format!("structured message `{}` does not hold JSON: {e}", view.schema))
                })?;
                let path = self.target(name, count, "json")?;
                self.write_bytes(&path, |out| {
                    serde_json::to_writer_pretty(&mut *out, &value)?;
                    out.write_all(b"\n")
                })?;
            }
            MessageKind::Text => {
                let view = TextView::parse(msg)?;
                let path = self.target(name, count, "txt")?;
                self.write_bytes(&path, |out| out.write_all(view.text.as_bytes()))?;
            }
            MessageKind::Pose => {
                let view = PoseView::parse(msg)?;
                match self.layout {
                    Layout::Sequence => {
                        let dir = self.dir.join(name);
                        self.write_pose(&dir, index, view.timestamp_ns, &view.frame_from_child)?;
                    }
                    Layout::Latest | Layout::JsonLines => {
                        let path = self.dir.join(format!("{name}.txt"));
                        let line = tum_pose_line(view.timestamp_ns, &view.frame_from_child);
                        self.write_bytes(&path, |out| out.write_all(line.as_bytes()))?;
                    }
                }
            }
            MessageKind::CameraInfo => {
                let view = CameraInfoView::parse(msg)?;
                let k = view.intrinsics;
                let json = serde_json::json!({
                    "width": k.width,
                    "height": k.height,
                    "intrinsic_matrix": [k.fx, 0.0, 0.0, 0.0, k.fy, 0.0, k.cx, k.cy, 1.0],
                    "distortion_model": if view.distortion.model == 1 { "plumb_bob" } else { "none" },
                    "distortion_coeffs": view.distortion.coeffs,
                    "frame_id": view.frame_id,
                });
                let path = self.target(name, count, "json")?;
                self.write_bytes(&path, |out| {
                    serde_json::to_writer_pretty(&mut *out, &json)?;
                    out.write_all(b"\n")
                })?;
            }
            other => {
                return Err(OperatorError::BadInput(format!(
                    "io/write-files has no file format for {} (input `{name}`)",
                    other.type_name()
                )));
            }
        }
        self.inputs[index].count += 1;
        Ok(())
    }

    fn on_stop(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        out.log(LogLevel::Info, format!("wrote {} files to {}", self.files_written, self.dir.display()));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    fn decode(path: &std::path::Path) -> (ColorType, BitDepth, Vec<u8>) {
        let raw = read_raw(path).unwrap();
        (raw.colour_type, raw.bit_depth, raw.samples)
    }
    use cellflow_formats::png::{BitDepth, ColorType, read_raw};

    use cellflow_api::MessageBuf;
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::{Image, Intrinsics, PointCloud, Pose, RgbdFrame, Structured, Text, Tick};
    use nalgebra::{Translation3, UnitQuaternion};

    use super::*;

    fn writer(dir: &Path, layout: &str, inputs: &[&str]) -> WriteFiles {
        let params = Params::new().with("dir", dir.to_str().unwrap()).with("layout", layout);
        let ctx = InitContext { node_id: "save".into(), input_names: inputs.iter().map(|s| s.to_string()).collect() };
        WriteFiles::new(&params, &ctx).unwrap()
    }

    fn feed(op: &mut WriteFiles, port: &str, index: usize, message: &MessageBuf) -> Result<(), OperatorError> {
        let mut recorder = RecordingEmitter::default();
        let mut out = Outputs::new(&[], &mut recorder);
        op.on_input(Input { port, index, message }, &mut out)
    }

    fn be16(values: &[u16]) -> Vec<u8> {
        values.iter().flat_map(|v| v.to_be_bytes()).collect()
    }

    fn frame(i: u64, k: Intrinsics) -> (MessageBuf, Vec<u8>, Vec<u16>, Isometry3<f64>) {
        let n = (k.width * k.height) as usize;
        let colour: Vec<u8> = (0..n * 3).map(|p| (p as u64 * 3 + i) as u8).collect();
        let depth: Vec<u16> = (0..n).map(|p| 1000 + p as u16 * 7 + i as u16).collect();
        let labels: Vec<u16> = (0..n).map(|p| (p % 4) as u16).collect();
        let pose = Isometry3::from_parts(
            Translation3::new(0.1 * i as f64, 1.0 / 3.0, -2.0),
            UnitQuaternion::from_euler_angles(0.1, 0.2 * i as f64, 0.3),
        );
        let msg = RgbdFrame::new(k, Encoding::Rgb8, Encoding::Depth16, 5000.0)
            .with_labels()
            .index(i)
            .timestamp_ns(1_305_031_102_175_304_000 + i * 33_333_333)
            .world_from_camera(Some(pose))
            .build_from(&colour, bytemuck_u16(&depth), Some(bytemuck_u16(&labels)))
            .unwrap();
        (msg, colour, depth, pose)
    }

    fn bytemuck_u16(v: &[u16]) -> &[u8] {
        bytemuck::cast_slice(v)
    }

    #[test]
    fn rgbd_frames_become_png_sequences_and_a_tum_trajectory() {
        let dir = tempfile::tempdir().unwrap();
        let mut op = writer(dir.path(), "sequence", &["rgbd"]);
        let k = Intrinsics { width: 5, height: 3, ..Intrinsics::TUM_DEFAULT };
        let frames: Vec<_> = (0..3).map(|i| frame(i, k)).collect();
        for (msg, ..) in &frames {
            feed(&mut op, "rgbd", 0, msg).unwrap();
        }
        let root = dir.path().join("rgbd");
        let poses = std::fs::read_to_string(root.join("poses.txt")).unwrap();
        assert_eq!(poses.lines().count(), 3);
        for (i, ((_, colour, depth, pose), line)) in frames.iter().zip(poses.lines()).enumerate() {
            let colour_png = decode(&root.join(format!("colour/{i:06}.png")));
            assert_eq!(colour_png, (ColorType::Rgb, BitDepth::Eight, colour.clone()));
            let depth_png = decode(&root.join(format!("depth/{i:06}.png")));
            assert_eq!(depth_png, (ColorType::Grayscale, BitDepth::Sixteen, be16(depth)));
            assert!(root.join(format!("labels/{i:06}.png")).is_file());
            let (stamp, numbers) = line.split_once(' ').unwrap();
            let ns = 1_305_031_102_175_304_000 + i as u64 * 33_333_333;
            assert_eq!(cellflow_formats::tum::parse_stamp(stamp), Some(ns), "stamps are written exactly");
            let v: Vec<f64> = numbers.split(' ').map(|f| f.parse().unwrap()).collect();
            let q = pose.rotation.quaternion().coords;
            let t = pose.translation.vector;
            assert_eq!(v, [t.x, t.y, t.z, q.x, q.y, q.z, q.w], "poses are written exactly");
        }

        // A second run into the same folder starts the trajectory afresh.
        let mut op = writer(dir.path(), "sequence", &["rgbd"]);
        feed(&mut op, "rgbd", 0, &frames[0].0).unwrap();
        assert_eq!(std::fs::read_to_string(root.join("poses.txt")).unwrap().lines().count(), 1);
    }

    #[test]
    fn images_are_written_in_their_own_bit_depth() {
        let dir = tempfile::tempdir().unwrap();
        let mut op = writer(dir.path(), "sequence", &["rgb", "mono", "depth", "labels", "metres"]);
        let rgb = Image::new(2, 1, Encoding::Rgb8).build_from(&[1, 2, 3, 4, 5, 6]).unwrap();
        let mono = Image::new(2, 1, Encoding::Mono8).build_from(&[7, 8]).unwrap();
        let depth = Image::new(2, 1, Encoding::Depth16).build_from(bytemuck_u16(&[5000, 65535])).unwrap();
        let labels = Image::new(2, 1, Encoding::Label16).build_from(bytemuck_u16(&[3, 300])).unwrap();
        let metres: Vec<u8> = [1.2345f32, f32::NAN].iter().flat_map(|v| v.to_ne_bytes()).collect();
        let metres = Image::new(2, 1, Encoding::Depth32f).build_from(&metres).unwrap();
        for (i, (name, msg)) in
            [("rgb", &rgb), ("mono", &mono), ("depth", &depth), ("labels", &labels), ("metres", &metres)]
                .into_iter()
                .enumerate()
        {
            feed(&mut op, name, i, msg).unwrap();
        }
        let read = |name: &str| decode(&dir.path().join(name).join("000000.png"));
        assert_eq!(read("rgb"), (ColorType::Rgb, BitDepth::Eight, vec![1, 2, 3, 4, 5, 6]));
        assert_eq!(read("mono"), (ColorType::Grayscale, BitDepth::Eight, vec![7, 8]));
        assert_eq!(read("depth").2, be16(&[5000, 65535]));
        assert_eq!(read("labels").2, be16(&[3, 300]));
        assert_eq!(read("metres"), (ColorType::Grayscale, BitDepth::Sixteen, be16(&[1235, 0])));
    }

    #[test]
    fn text_json_clouds_and_poses_and_the_latest_layout() {
        let dir = tempfile::tempdir().unwrap();
        let mut op = writer(dir.path(), "latest", &["note", "plan", "cloud", "pose"]);
        feed(&mut op, "note", 0, &Text::build("first", 0)).unwrap();
        feed(&mut op, "note", 0, &Text::build("second ✓", 1)).unwrap();
        assert_eq!(std::fs::read_to_string(dir.path().join("note.txt")).unwrap(), "second ✓");
        assert!(!dir.path().join("note.txt.tmp").exists());

        let plan = serde_json::json!({"tasks": [{"action": "pick", "target": 3}]});
        feed(&mut op, "plan", 1, &Structured::encode("cellflow/Plan", &plan, 0).unwrap()).unwrap();
        let text = std::fs::read_to_string(dir.path().join("plan.json")).unwrap();
        assert!(text.contains("\n  \"tasks\""), "pretty-printed: {text}");
        assert_eq!(serde_json::from_str::<serde_json::Value>(&text).unwrap(), plan);

        let cloud = PointCloud::from_slices("map", 0, &[[1.0, 2.0, 3.0]], None, None, None).unwrap();
        feed(&mut op, "cloud", 2, &cloud).unwrap();
        let ply = std::fs::read(dir.path().join("cloud.ply")).unwrap();
        assert!(ply.starts_with(b"ply\nformat binary_little_endian 1.0\n"));

        let pose = Pose {
            frame_from_child: Isometry3::translation(1.0, 2.0, 3.0),
            frame_id: "world".into(),
            child_frame_id: "tool".into(),
            timestamp_ns: 2_500_000_000,
        };
        feed(&mut op, "pose", 3, &pose.build()).unwrap();
        assert_eq!(std::fs::read_to_string(dir.path().join("pose.txt")).unwrap(), "2.500000 1 2 3 0 0 0 1\n");
    }

    #[test]
    fn the_jsonl_layout_writes_one_line_per_message_into_one_file_per_input() {
        let dir = tempfile::tempdir().unwrap();
        // An older run's file is replaced, not appended to.
        std::fs::write(dir.path().join("state.jsonl"), "old\n").unwrap();
        let mut op = writer(dir.path(), "jsonl", &["state", "note", "pose"]);
        for k in 0..3u64 {
            let state = serde_json::json!({"joints": [0.1 * k as f64, 0, 0, 0, 0, 0], "connected": true});
            let msg = Structured::encode("cellflow/RobotState", &state, 1000 + k).unwrap();
            feed(&mut op, "state", 0, &msg).unwrap();
        }
        feed(&mut op, "note", 1, &Text::build("done", 7)).unwrap();
        let pose = Pose {
            frame_from_child: Isometry3::translation(1.0, 2.0, 3.0),
            frame_id: "world".into(),
            child_frame_id: "tool".into(),
            timestamp_ns: 9,
        };
        feed(&mut op, "pose", 2, &pose.build()).unwrap();
        let text = std::fs::read_to_string(dir.path().join("state.jsonl")).unwrap();
        let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        assert_eq!(lines.len(), 3, "{text}");
        assert_eq!(lines[2]["timestamp_ns"], 1002);
        assert_eq!(lines[2]["schema"], "cellflow/RobotState");
        assert_eq!(lines[1]["data"]["joints"][0], 0.1);
        let note: serde_json::Value =
            serde_json::from_str(std::fs::read_to_string(dir.path().join("note.jsonl")).unwrap().trim()).unwrap();
        assert_eq!((note["data"].as_str(), note["timestamp_ns"].as_u64()), (Some("done"), Some(7)));
        let pose: serde_json::Value =
            serde_json::from_str(std::fs::read_to_string(dir.path().join("pose.jsonl")).unwrap().trim()).unwrap();
        assert_eq!(pose["data"]["translation"], serde_json::json!([1.0, 2.0, 3.0]));
        // No line form for a cloud.
        let cloud = PointCloud::from_slices("map", 0, &[[1.0, 2.0, 3.0]], None, None, None).unwrap();
        let err = feed(&mut op, "note", 1, &cloud).unwrap_err().to_string();
        assert!(err.contains("layout `jsonl` writes structured, text and pose messages"), "{err}");
        let mut rec = RecordingEmitter::default();
        op.on_stop(&mut Outputs::new(&[], &mut rec)).unwrap();
        assert!(rec.log_lines()[0].starts_with("wrote 3 files"), "{:?}", rec.log_lines());
    }

    #[test]
    fn unwritable_types_and_malformed_messages_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let mut op = writer(dir.path(), "sequence", &["ticks"]);
        let err = feed(&mut op, "ticks", 0, &Tick::build(0, 0)).unwrap_err();
        assert!(err.to_string().contains("cellflow/Tick") && err.to_string().contains("`ticks`"), "{err}");
        let text = Text::build("hello", 0);
        let truncated = MessageBuf::copy_from_slice(&text.bytes()[..text.len() - 8]);
        assert!(matches!(feed(&mut op, "ticks", 0, &truncated), Err(OperatorError::Message(_))));
        let bad_json = Structured::encode("x", &"ok", 0).unwrap();
        let mut bytes = bad_json.bytes().to_vec();
        let last = bytes.iter().rposition(|&b| b == b'"').unwrap();
        bytes[last] = b'!';
        let err = feed(&mut op, "ticks", 0, &MessageBuf::copy_from_slice(&bytes)).unwrap_err();
        assert!(err.to_string().contains("does not hold JSON"), "{err}");
    }

    #[test]
    fn a_folder_that_cannot_be_created_is_reported_by_new() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("a-file");
        std::fs::write(&file, "").unwrap();
        let params = Params::new().with("dir", file.join("sub").to_str().unwrap()).with("layout", "sequence");
        let err = WriteFiles::new(&params, &InitContext::new("save")).err().unwrap();
        assert!(err.to_string().contains("a-file"), "{err}");
    }

    #[test]
    fn on_stop_reports_what_was_written() {
        let dir = tempfile::tempdir().unwrap();
        let mut op = writer(dir.path(), "sequence", &["note"]);
        feed(&mut op, "note", 0, &Text::build("a", 0)).unwrap();
        let mut recorder = RecordingEmitter::default();
        op.on_stop(&mut Outputs::new(&[], &mut recorder)).unwrap();
        assert_eq!(recorder.logs.len(), 1);
        assert!(recorder.log_lines()[0].starts_with("wrote 1 files"), "{:?}", recorder.logs);
    }
    #[test]
    fn meshes_become_ply_with_faces_and_occupancy_grids_map_server_files() {
        let dir = tempfile::tempdir().unwrap();
        let mut op = writer(dir.path(), "latest", &["mesh", "obstacle_map"]);
        let xyz = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let mesh =
            cellflow_api::schemas::Mesh::from_slices("world", 0, &xyz, None, Some(&[1, 2, 3]), &[[0, 1, 2]]).unwrap();
        feed(&mut op, "mesh", 0, &mesh).unwrap();
        let ply = std::fs::read(dir.path().join("mesh.ply")).unwrap();
        assert!(ply.windows(14).any(|w| w == b"element face 1"));
        let grid = serde_json::json!({
            "width": 2, "height": 2, "resolution": 0.05, "origin": [1.0, 2.0, 0.0], "negate": 0,
            "occupied_thresh": 0.65, "free_thresh": 0.196, "pixels": [0, 254, 205, 254], "floor_height": 0.0,
        });
        feed(&mut op, "obstacle_map", 1, &Structured::encode("cellflow/OccupancyGrid", &grid, 0).unwrap()).unwrap();
        let pgm = std::fs::read(dir.path().join("obstacle_map.pgm")).unwrap();
        assert!(pgm.starts_with(b"P5\n") && pgm.ends_with(&[0, 254, 205, 254]));
        let yaml = std::fs::read_to_string(dir.path().join("obstacle_map.yaml")).unwrap();
        assert!(yaml.contains("image: obstacle_map.pgm\n") && yaml.contains("resolution: 0.05\n"), "{yaml}");
        let short = serde_json::json!({
            "width": 3, "height": 2, "resolution": 0.05, "origin": [0.0, 0.0, 0.0], "negate": 0,
            "occupied_thresh": 0.65, "free_thresh": 0.196, "pixels": [0],
        });
        let err = feed(&mut op, "obstacle_map", 1, &Structured::encode("cellflow/OccupancyGrid", &short, 0).unwrap())
            .unwrap_err();
        assert!(
            err.to_string().contains("1 pixels for a 3x2 grid") && err.to_string().contains("obstacle_map"),
            "{err}"
        );
    }
}
