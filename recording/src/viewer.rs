//! The viewer encoding: each cellflow message converted to Foxglove's well-known schemas
//! (protobuf, from the `foxglove` crate's generated types and their embedded descriptors), or
//! to JSON with a JSON schema where Foxglove has no equivalent.
//!
//! | cellflow type            | viewer channels (topic `/node/port`...)                          |
//! |--------------------------|-------------------------------------------------------------------|
//! | `Image`                  | `foxglove.RawImage` (or `CompressedImage` PNG when configured)     |
//! | `RgbdFrame`              | `/color`, `/depth`, `/labels` images, `/calibration`, and `/tf`    |
//! | `CameraInfo`             | `foxglove.CameraCalibration`                                       |
//! | `PointCloud`             | `foxglove.PointCloud` (x, y, z; red, green, blue; label)           |
//! | `Pose`                   | `foxglove.PoseInFrame`, and `foxglove.FrameTransform` on `/tf`     |
//! | `Trajectory`             | `foxglove.PosesInFrame`                                            |
//! | `Mesh`                   | `foxglove.SceneUpdate` with one triangle-list entity              |
//! | `Text`, engine log lines | `foxglove.Log`                                                     |
//! | `RobotState`             | JSON joint states with a JSON schema                               |
//! | anything else            | JSON with a JSON schema                                            |

use std::borrow::Cow;
use std::io::Cursor;

use bytes::Bytes;
use cellflow_schemas::{
    CameraInfoView, Encoding, ImageRef, ImageView, MeshView, MessageBuf, PointCloudView, PoseView, RgbdFrameView,
    RobotStateMsg, StructuredView, TextView, TickView, TrajectoryMsg, type_names,
};
use foxglove::Encode;
use foxglove::messages::{
    CameraCalibration, Color, CompressedImage, FrameTransform, Log, PackedElementField, Point3, PointCloud, Pose,
    PoseInFrame, PosesInFrame, Quaternion, RawImage, SceneEntity, SceneUpdate, Timestamp, TriangleListPrimitive,
    Vector3, log, packed_element_field::NumericType,
};
use serde_json::json;

/// The topic every pose and camera position is also published on, as `FrameTransform`s.
pub const TF_TOPIC: &str = "/tf";
/// The type name the engine gives a port whose type is known only at run time.
pub const ANY_TYPE: &str = "any";

/// The topic engine log lines go to.
pub const LOG_TOPIC: &str = "/log";

/// How images are written for viewers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ImageFormat {
    /// `foxglove.RawImage`: the pixels as they are (cheapest).
    #[default]
    Raw,
    /// `foxglove.CompressedImage` in PNG (lossless; 8-bit and 16-bit images, float depth stays raw).
    Png,
}

impl ImageFormat {
    pub const NAMES: [&'static str; 2] = ["raw", "png"];

    pub fn parse(name: &str) -> Option<ImageFormat> {
        match name {
            "raw" => Some(ImageFormat::Raw),
            "png" => Some(ImageFormat::Png),
            _ => None,
        }
    }
}

/// A schema as the file declares it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ViewerSchema {
    pub name: String,
    pub encoding: &'static str,
    pub data: Cow<'static, [u8]>,
    /// The channels' message encoding (`protobuf`, `json`).
    pub message_encoding: &'static str,
}

/// One converted message, for the channel `topic`.
#[derive(Debug)]
pub struct ViewerMessage {
    pub topic: String,
    pub schema: ViewerSchema,
    pub data: Vec<u8>,
}

/// The viewer topic of a port: `camera.rgbd` → `/camera/rgbd`.
pub fn topic_of(port: &str) -> String {
    format!("/{}", port.replacen('.', "/", 1))
}

fn schema_of<T: Encode>() -> ViewerSchema {
    let schema = T::get_schema().expect("every foxglove well-known type has a schema");
    ViewerSchema { name: schema.name, encoding: "protobuf", data: schema.data, message_encoding: "protobuf" }
}

fn proto<T: Encode + prost::Message>(topic: String, message: &T) -> ViewerMessage {
    ViewerMessage { topic, schema: schema_of::<T>(), data: message.encode_to_vec() }
}

fn json_message(
    topic: String,
    schema_name: &str,
    schema: serde_json::Value,
    value: &serde_json::Value,
) -> ViewerMessage {
    ViewerMessage {
        topic,
        schema: ViewerSchema {
            name: schema_name.to_string(),
            encoding: "jsonschema",
            data: Cow::Owned(schema.to_string().into_bytes()),
            message_encoding: "json",
        },
        data: value.to_string().into_bytes(),
    }
}

/// Foxglove time from a stamp in nanoseconds (saturating past the year 2106).
pub fn timestamp(ns: u64) -> Timestamp {
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (ns % 1_000_000_000) as u32)
}

/// Bytes that borrow the message's buffer instead of copying the pixels.
fn shared_bytes(message: &MessageBuf, part: &[u8]) -> Bytes {
    let base = message.as_ptr() as usize;
    let start = part.as_ptr() as usize - base;
    let whole = Bytes::from_owner(OwnedMessage(message.clone()));
    whole.slice(start..start + part.len())
}

struct OwnedMessage(MessageBuf);

impl AsRef<[u8]> for OwnedMessage {
    fn as_ref(&self) -> &[u8] {
        self.0.bytes()
    }
}

fn frame_or<'a>(frame_id: &'a str, fallback: &'a str) -> &'a str {
    if frame_id.is_empty() { fallback } else { frame_id }
}

/// Converts `message` (of port type `type_name`, recorded from port `port`) for viewers.
pub fn encode(
    port: &str,
    type_name: &str,
    message: &MessageBuf,
    images: ImageFormat,
    out: &mut Vec<ViewerMessage>,
) -> Result<(), String> {
    let topic = topic_of(port);
    let node = port.split('.').next().unwrap_or(port);
    // A port typed `any` (a pass-through of unknown type): the message says what it is.
    let actual;
    let type_name = if type_name == ANY_TYPE {
        let raw = message.raw().map_err(|e| e.to_string())?;
        actual = match raw.kind() {
            cellflow_schemas::MessageKind::Structured => {
                StructuredView::parse(message).map_err(|e| e.to_string())?.schema.to_string()
            }
            kind => kind.type_name().to_string(),
        };
        actual.as_str()
    } else {
        type_name
    };
    match type_name {
        type_names::IMAGE => {
            let view = ImageView::parse(message).map_err(|e| e.to_string())?;
            let frame = frame_or(view.frame_id, node);
            out.push(image(topic, frame, view.timestamp_ns, &view.image, message, images)?);
        }
        type_names::RGBD_FRAME => {
            let view = RgbdFrameView::parse(message).map_err(|e| e.to_string())?;
            let frame = frame_or(view.frame_id, node);
            let t = view.timestamp_ns;
            out.push(image(format!("{topic}/color"), frame, t, &view.colour, message, images)?);
            out.push(image(format!("{topic}/depth"), frame, t, &view.depth, message, images)?);
            if let Some(labels) = &view.labels {
                out.push(image(format!("{topic}/labels"), frame, t, labels, message, images)?);
            }
            let k = view.intrinsics;
            out.push(proto(
                format!("{topic}/calibration"),
                &calibration(frame, t, k.width, k.height, [k.fx, k.fy, k.cx, k.cy], None),
            ));
            if let Some(pose) = view.world_from_camera {
                let transform = FrameTransform {
                    timestamp: Some(timestamp(t)),
                    parent_frame_id: "world".to_string(),
                    child_frame_id: frame.to_string(),
                    translation: Some(vector(pose.translation.vector.as_slice())),
                    rotation: Some(quaternion(pose.rotation.coords.as_slice())),
                };
                out.push(proto(TF_TOPIC.to_string(), &transform));
            }
        }
        type_names::CAMERA_INFO => {
            let view = CameraInfoView::parse(message).map_err(|e| e.to_string())?;
            let k = view.intrinsics;
            let d = (view.distortion.model == 1).then_some(view.distortion.coeffs);
            let frame = frame_or(view.frame_id, node);
            out.push(proto(
                topic,
                &calibration(frame, view.timestamp_ns, k.width, k.height, [k.fx, k.fy, k.cx, k.cy], d),
            ));
        }
        type_names::POSE => {
            let view = PoseView::parse(message).map_err(|e| e.to_string())?;
            let p = view.frame_from_child;
            let pose = Pose {
                position: Some(vector(p.translation.vector.as_slice())),
                orientation: Some(quaternion(p.rotation.coords.as_slice())),
            };
            let frame = frame_or(view.frame_id, "world");
            let stamp = Some(timestamp(view.timestamp_ns));
            out.push(proto(topic, &PoseInFrame { timestamp: stamp, frame_id: frame.to_string(), pose: Some(pose) }));
            let transform = FrameTransform {
                timestamp: stamp,
                parent_frame_id: frame.to_string(),
                child_frame_id: frame_or(view.child_frame_id, node).to_string(),
                translation: Some(vector(p.translation.vector.as_slice())),
                rotation: Some(quaternion(p.rotation.coords.as_slice())),
            };
            out.push(proto(TF_TOPIC.to_string(), &transform));
        }
        type_names::POINT_CLOUD => {
            let view = PointCloudView::parse(message).map_err(|e| e.to_string())?;
            out.push(proto(topic, &point_cloud(&view, node)));
        }
        type_names::MESH => {
            let view = MeshView::parse(message).map_err(|e| e.to_string())?;
            out.push(proto(topic.clone(), &scene_update(&view, &topic, node)));
        }
        type_names::TEXT => {
            let view = TextView::parse(message).map_err(|e| e.to_string())?;
            out.push(proto(topic, &log_line(view.timestamp_ns, log::Level::Info, port, view.text)));
        }
        type_names::TICK => {
            let view = TickView::parse(message).map_err(|e| e.to_string())?;
            let schema = object_schema(type_name, json!({ "count": { "type": "integer", "minimum": 0 } }));
            out.push(json_message(topic, type_name, schema, &json!({ "count": view.count })));
        }
        type_names::TRAJECTORY => {
            let view = StructuredView::parse(message).map_err(|e| e.to_string())?;
            let trajectory: TrajectoryMsg = view.decode(type_names::TRAJECTORY).map_err(|e| e.to_string())?;
            let poses = trajectory
                .waypoints
                .iter()
                .map(|w| Pose {
                    position: Some(vector(&w.position)),
                    orientation: Some(quaternion(&w.orientation_xyzw)),
                })
                .collect();
            let frame = frame_or(&trajectory.frame_id, "world").to_string();
            out.push(proto(
                topic,
                &PosesInFrame { timestamp: Some(timestamp(view.timestamp_ns)), frame_id: frame, poses },
            ));
        }
        type_names::ROBOT_STATE => {
            let view = StructuredView::parse(message).map_err(|e| e.to_string())?;
            let state: RobotStateMsg = view.decode(type_names::ROBOT_STATE).map_err(|e| e.to_string())?;
            let value = joint_states(&state, view.timestamp_ns);
            out.push(json_message(topic, "cellflow.JointStates", joint_states_schema(), &value));
        }
        _ if cellflow_schemas::MessageKind::from_type_name(type_name)
            .is_none_or(|kind| kind == cellflow_schemas::MessageKind::Structured) =>
        {
            // A structured payload (its schema name travels inside): the JSON as it is.
            let view = StructuredView::parse(message).map_err(|e| e.to_string())?;
            let value: serde_json::Value = serde_json::from_slice(view.json).map_err(|e| e.to_string())?;
            let schema = json!({
                "$schema": "https://json-schema.org/draft/2020-12/schema",
                "title": view.schema,
                "description": format!("{}: a cellflow structured payload, as its producer wrote it", view.schema),
            });
            out.push(json_message(topic, view.schema, schema, &value));
        }
        // A typed message without a viewer form (none today): the native channel has it.
        _ => {}
    }
    Ok(())
}

fn vector(v: &[f64]) -> Vector3 {
    Vector3 { x: v[0], y: v[1], z: v[2] }
}

/// From `[x, y, z, w]` (nalgebra's coordinate order and the wire's).
fn quaternion(q: &[f64]) -> Quaternion {
    Quaternion { x: q[0], y: q[1], z: q[2], w: q[3] }
}

fn calibration(frame: &str, t: u64, width: u32, height: u32, k: [f64; 4], d: Option<[f64; 5]>) -> CameraCalibration {
    let [fx, fy, cx, cy] = k;
    CameraCalibration {
        timestamp: Some(timestamp(t)),
        frame_id: frame.to_string(),
        width,
        height,
        distortion_model: if d.is_some() { "plumb_bob" } else { "" }.to_string(),
        d: d.map(|d| d.to_vec()).unwrap_or_default(),
        k: vec![fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    }
}

/// The Foxglove name of a pixel encoding (ROS names for depth).
fn raw_encoding(encoding: Encoding) -> &'static str {
    match encoding {
        Encoding::Rgb8 => "rgb8",
        Encoding::Mono8 => "mono8",
        Encoding::Depth16 => "16UC1",
        Encoding::Depth32f => "32FC1",
        Encoding::Label16 => "mono16",
    }
}

fn image(
    topic: String,
    frame: &str,
    t: u64,
    image: &ImageRef<'_>,
    message: &MessageBuf,
    format: ImageFormat,
) -> Result<ViewerMessage, String> {
    let encoding = image.encoding();
    if format == ImageFormat::Png && encoding != Encoding::Depth32f {
        let data = png_bytes(image).map_err(|e| format!("{topic}: PNG: {e}"))?;
        let compressed = CompressedImage {
            timestamp: Some(timestamp(t)),
            frame_id: frame.to_string(),
            data: Bytes::from(data),
            format: "png".to_string(),
        };
        return Ok(proto(topic, &compressed));
    }
    let raw = RawImage {
        timestamp: Some(timestamp(t)),
        frame_id: frame.to_string(),
        width: image.width(),
        height: image.height(),
        encoding: raw_encoding(encoding).to_string(),
        step: image.width() * encoding.bytes_per_pixel() as u32,
        data: shared_bytes(message, image.bytes()),
    };
    Ok(proto(topic, &raw))
}

fn png_bytes(image: &ImageRef<'_>) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    let (colour, depth, samples): (png::ColorType, png::BitDepth, Cow<[u8]>) = match image.encoding() {
        Encoding::Rgb8 => (png::ColorType::Rgb, png::BitDepth::Eight, Cow::Borrowed(image.bytes())),
        Encoding::Mono8 => (png::ColorType::Grayscale, png::BitDepth::Eight, Cow::Borrowed(image.bytes())),
        // PNG stores 16-bit samples big-endian.
        Encoding::Depth16 | Encoding::Label16 => (
            png::ColorType::Grayscale,
            png::BitDepth::Sixteen,
            Cow::Owned(image.bytes().chunks_exact(2).flat_map(|p| [p[1], p[0]]).collect()),
        ),
        Encoding::Depth32f => unreachable!("float depth is written raw"),
    };
    {
        let mut encoder = png::Encoder::new(Cursor::new(&mut out), image.width(), image.height());
        encoder.set_color(colour);
        encoder.set_depth(depth);
        encoder.set_compression(png::Compression::Fast);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(&samples)?;
    }
    Ok(out)
}

fn point_cloud(view: &PointCloudView<'_>, node: &str) -> PointCloud {
    let field = |name: &str, offset: u32, ty: NumericType| PackedElementField {
        name: name.to_string(),
        offset,
        r#type: ty as i32,
    };
    let mut fields = vec![
        field("x", 0, NumericType::Float32),
        field("y", 4, NumericType::Float32),
        field("z", 8, NumericType::Float32),
    ];
    let mut stride = 12u32;
    if view.colour.is_some() {
        fields.push(field("red", 12, NumericType::Uint8));
        fields.push(field("green", 13, NumericType::Uint8));
        fields.push(field("blue", 14, NumericType::Uint8));
        stride = 16;
    }
    let label_at = stride;
    if view.label.is_some() {
        fields.push(field("label", label_at, NumericType::Uint16));
        stride += 4;
    }
    let mut data = vec![0u8; view.xyz.len() * stride as usize];
    for (i, point) in data.chunks_exact_mut(stride as usize).enumerate() {
        for (axis, value) in view.xyz[i].iter().enumerate() {
            point[axis * 4..axis * 4 + 4].copy_from_slice(&value.to_le_bytes());
        }
        if let Some(colour) = view.colour {
            point[12..15].copy_from_slice(&colour[i]);
        }
        if let Some(label) = view.label {
            let at = label_at as usize;
            point[at..at + 2].copy_from_slice(&label[i].to_le_bytes());
        }
    }
    PointCloud {
        timestamp: Some(timestamp(view.timestamp_ns)),
        frame_id: frame_or(view.frame_id, node).to_string(),
        pose: Some(identity()),
        point_stride: stride,
        fields,
        data: Bytes::from(data),
    }
}

fn identity() -> Pose {
    Pose {
        position: Some(Vector3 { x: 0.0, y: 0.0, z: 0.0 }),
        orientation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }),
    }
}

fn scene_update(view: &MeshView<'_>, topic: &str, node: &str) -> SceneUpdate {
    let points = view.xyz.iter().map(|p| Point3 { x: p[0] as f64, y: p[1] as f64, z: p[2] as f64 }).collect();
    let colors = view
        .colour
        .map(|c| {
            c.iter()
                .map(|c| Color { r: c[0] as f64 / 255.0, g: c[1] as f64 / 255.0, b: c[2] as f64 / 255.0, a: 1.0 })
                .collect()
        })
        .unwrap_or_default();
    let triangles = TriangleListPrimitive {
        pose: Some(identity()),
        points,
        color: Some(Color { r: 0.7, g: 0.7, b: 0.7, a: 1.0 }),
        colors,
        indices: view.triangles.iter().flatten().copied().collect(),
    };
    SceneUpdate {
        deletions: vec![],
        entities: vec![SceneEntity {
            timestamp: Some(timestamp(view.timestamp_ns)),
            frame_id: frame_or(view.frame_id, node).to_string(),
            id: topic.to_string(),
            triangles: vec![triangles],
            ..Default::default()
        }],
    }
}

/// A `foxglove.Log` line.
pub fn log_line(t: u64, level: log::Level, name: &str, text: &str) -> Log {
    Log {
        timestamp: Some(timestamp(t)),
        level: level as i32,
        message: text.to_string(),
        name: name.to_string(),
        file: String::new(),
        line: 0,
    }
}

/// The schema of engine log lines.
pub fn log_schema() -> ViewerSchema {
    schema_of::<Log>()
}

fn object_schema(title: &str, properties: serde_json::Value) -> serde_json::Value {
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": properties,
    })
}

const JOINT_NAMES: [&str; 6] = ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"];

fn joint_states(state: &RobotStateMsg, t: u64) -> serde_json::Value {
    json!({
        "timestamp": { "sec": t / 1_000_000_000, "nsec": t % 1_000_000_000 },
        "name": JOINT_NAMES,
        "position": state.joints,
        "velocity": state.joint_speeds,
        "tcp_pose": state.tcp_pose,
        "connected": state.connected,
        "program_running": state.program_running,
        "protective_stop": state.protective_stop,
        "emergency_stop": state.emergency_stop,
        "motion": serde_json::to_value(&state.motion).unwrap_or(serde_json::Value::Null),
        "controller_time": state.controller_time,
    })
}

fn joint_states_schema() -> serde_json::Value {
    let six = |description: &str| json!({ "type": "array", "items": { "type": "number" }, "minItems": 6, "maxItems": 6, "description": description });
    let mut schema = object_schema(
        "cellflow.JointStates",
        json!({
            "timestamp": { "type": "object", "properties": { "sec": { "type": "integer" }, "nsec": { "type": "integer" } } },
            "name": { "type": "array", "items": { "type": "string" }, "description": "joint names, base to wrist 3" },
            "position": six("joint angles, rad"),
            "velocity": six("joint speeds, rad/s"),
            "tcp_pose": six("tool centre point [x, y, z, rx, ry, rz], m and rotation vector in rad"),
            "connected": { "type": "boolean" },
            "program_running": { "type": "boolean" },
            "protective_stop": { "type": "boolean" },
            "emergency_stop": { "type": "boolean" },
            "motion": { "description": "what the arm is doing" },
            "controller_time": { "type": "number", "description": "controller clock, s" },
        }),
    );
    schema["required"] = json!(["name", "position", "velocity"]);
    schema
}

/// Foxglove's log levels, for callers that record log lines.
pub mod log_level {
    pub use foxglove::messages::log::Level;
}
