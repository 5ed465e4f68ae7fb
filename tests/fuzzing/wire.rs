//! Targets for the message decoders of `cellflow-schemas`: every wire kind's view, parsed from
//! bytes, then read through (every accessor a consumer would call), and the structured
//! schemas' decode and checks.

use arbitrary::{Arbitrary, Unstructured};
use cellflow_schemas::{
    AffordanceLabel, CameraInfo, CameraInfoView, CheckedLimits, CheckedStart, CheckedTrajectoryMsg, Distortion,
    EncodedImage, EncodedImageView, Encoding, FaceMsg, GeometricElementsMsg, Image, ImageFormat, ImageRef, ImageView,
    Intrinsics, JointSample, Mark, MarkSet, MarkSetView, MaskProps, MaskSetBuilder, MaskSetView, Mesh, MeshView,
    MessageBuf, MessageKind, ObjectElementsMsg, OccupancyGridMsg, PointCloud, PointCloudView, Pose, PoseMsg, PoseView,
    RawMessage, RgbdFrame, RgbdFrameView, RobotStateMsg, SemanticMap, SemanticObject, StartSource, Structured,
    StructuredView, Text, TextView, Tick, TickView, Trajectory, TrajectoryMsg, ViewSource, ViewTransform, Waypoint,
    type_names,
};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// Reads every pixel accessor an operator may call; each must agree with the encoding.
fn read_image(image: &ImageRef<'_>) -> Result<(), String> {
    let (w, h) = (image.width(), image.height());
    let _ = image.bytes().len();
    let _ = match image.encoding() {
        Encoding::Rgb8 => image.rgb8().map(<[_]>::len),
        Encoding::Mono8 => image.mono8().map(<[_]>::len),
        Encoding::Depth16 => image.depth16().map(<[_]>::len),
        Encoding::Depth32f => image.depth32f().map(<[_]>::len),
        Encoding::Label16 => image.label16().map(<[_]>::len),
    }
    .map_err(err)?;
    for (u, v) in [(0, 0), (w.saturating_sub(1), h.saturating_sub(1)), (w, h), (u32::MAX, 0)] {
        let _ = image.depth_m(u, v);
    }
    Ok(())
}

fn decode_structured(view: &StructuredView<'_>) -> Result<(), String> {
    let _ = std::str::from_utf8(view.json);
    match view.schema {
        type_names::TRAJECTORY => {
            view.decode::<TrajectoryMsg>(view.schema).map_err(err)?.to_trajectory().map_err(err)?;
        }
        type_names::CHECKED_TRAJECTORY => {
            let checked = view.decode::<CheckedTrajectoryMsg>(view.schema).map_err(err)?.to_checked().map_err(err)?;
            let end = checked.duration();
            for t in [-1.0, 0.0, end * 0.5, end, end + 1.0, f64::NAN, f64::INFINITY] {
                let _ = checked.joints_at(t);
                let _ = checked.sample_at(t);
            }
        }
        type_names::ROBOT_STATE => {
            view.decode::<RobotStateMsg>(view.schema).map_err(err)?;
        }
        type_names::GEOMETRIC_ELEMENTS => {
            view.decode::<GeometricElementsMsg>(view.schema).map_err(err)?;
        }
        type_names::SEMANTIC_MAP => {
            view.decode::<SemanticMap>(view.schema).map_err(err)?;
        }
        type_names::OCCUPANCY_GRID => {
            view.decode::<OccupancyGridMsg>(view.schema).map_err(err)?.validate().map_err(err)?;
        }
        other => {
            view.decode::<serde_json::Value>(other).map_err(err)?;
        }
    }
    Ok(())
}

/// Parses `msg` with the view of the kind its envelope names and reads the view through.
pub fn decode_message(msg: &MessageBuf) -> Result<(), String> {
    let raw = RawMessage::parse(msg.bytes()).map_err(err)?;
    decode_as(msg, raw.kind())
}

/// Parses `msg` as a `kind` message (whatever its envelope says) and reads the view through.
pub fn decode_as(msg: &MessageBuf, kind: MessageKind) -> Result<(), String> {
    match kind {
        MessageKind::Image => {
            let view = ImageView::parse(msg).map_err(err)?;
            read_image(&view.image)?;
        }
        MessageKind::CameraInfo => {
            let view = CameraInfoView::parse(msg).map_err(err)?;
            let _ = view.frame_id.len();
        }
        MessageKind::RgbdFrame => {
            let view = RgbdFrameView::parse(msg).map_err(err)?;
            read_image(&view.colour)?;
            read_image(&view.depth)?;
            if let Some(labels) = &view.labels {
                read_image(labels)?;
            }
        }
        MessageKind::Pose => {
            let view = PoseView::parse(msg).map_err(err)?;
            let _ = view.frame_from_child.to_homogeneous();
        }
        MessageKind::PointCloud => {
            let view = PointCloudView::parse(msg).map_err(err)?;
            let n = view.len();
            for (what, len) in [
                ("colour", view.colour.map(<[_]>::len)),
                ("normal", view.normal.map(<[_]>::len)),
                ("label", view.label.map(<[_]>::len)),
            ] {
                if len.is_some_and(|l| l != n) {
                    panic!("point cloud view: {what} has {len:?} entries for {n} points");
                }
            }
        }
        MessageKind::Text => {
            let _ = TextView::parse(msg).map_err(err)?.text.chars().count();
        }
        MessageKind::Tick => {
            let _ = TickView::parse(msg).map_err(err)?.count;
        }
        MessageKind::Structured => {
            decode_structured(&StructuredView::parse(msg).map_err(err)?)?;
        }
        MessageKind::Mesh => {
            let view = MeshView::parse(msg).map_err(err)?;
            // The view promises every index names a vertex.
            for t in view.triangles {
                for &i in t {
                    let _ = view.xyz[i as usize];
                }
            }
        }
        MessageKind::MarkSet => {
            let view = MarkSetView::parse(msg).map_err(err)?;
            for mark in view.marks {
                let _ = view.class_of(mark);
                let _ = view.mark(mark.id);
                let _ = view.parent_from_view.to_parent(mark.label_point[0], mark.label_point[1]);
            }
        }
        MessageKind::MaskSet => {
            let view = MaskSetView::parse(msg).map_err(err)?;
            for index in 0..view.len() {
                let _ = view.contains(index, 0, 0);
                let _ = view.runs_of(index).len();
                let mut pixels = 0u64;
                view.for_each_span(index, |_, _, len| pixels += u64::from(len));
            }
        }
        MessageKind::EncodedImage => {
            let view = EncodedImageView::parse(msg).map_err(err)?;
            let _ = (view.frame_id.len(), view.data.len(), view.format.name());
        }
        _ => return Err(format!("kind {kind:?} has no decoder in the fuzz target")),
    }
    Ok(())
}

/// One valid message of every kind and every structured schema, written by the schemas' own
/// encoders.
pub fn seed_messages() -> Vec<MessageBuf> {
    let intrinsics = Intrinsics { width: 4, height: 3, fx: 5.0, fy: 5.0, cx: 2.0, cy: 1.5 };
    let pose =
        Isometry3::from_parts(Translation3::new(0.1, 0.2, 0.3), UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3));
    let rgb: Vec<u8> = (0..4 * 3 * 3).map(|i| i as u8).collect();
    let depth: Vec<u8> = (0..4 * 3u16).flat_map(|i| (1000 + i).to_le_bytes()).collect();
    let labels: Vec<u8> = (0..4 * 3u16).flat_map(|i| (i % 3).to_le_bytes()).collect();
    let xyz = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let colour = [[255u8, 0, 0], [0, 255, 0], [0, 0, 255], [9, 9, 9]];
    let normals = [[0.0f32, 0.0, 1.0]; 4];
    let label = [1u16, 1, 2, 2];
    let mut out = vec![
        Image::new(4, 3, Encoding::Rgb8).frame_id("camera").timestamp_ns(5).build_from(&rgb).unwrap(),
        Image::new(4, 3, Encoding::Depth16).depth_scale(5000.0).build_from(&depth).unwrap(),
        Image::new(4, 3, Encoding::Label16).build_from(&labels).unwrap(),
        Image::new(4, 3, Encoding::Mono8).build_from(&rgb[..12]).unwrap(),
        Image::new(2, 3, Encoding::Depth32f).build_from(&[0u8; 24]).unwrap(),
        CameraInfo {
            intrinsics,
            distortion: Distortion::plumb_bob([0.1, 0.0, 0.0, 0.0, 0.0]),
            frame_id: "camera".into(),
            timestamp_ns: 7,
        }
        .build(),
        RgbdFrame::new(intrinsics, Encoding::Rgb8, Encoding::Depth16, 5000.0)
            .with_labels()
            .world_from_camera(Some(pose))
            .index(3)
            .frame_id("camera")
            .build_from(&rgb, &depth, Some(&labels))
            .unwrap(),
        RgbdFrame::new(intrinsics, Encoding::Rgb8, Encoding::Depth16, 1000.0).build_from(&rgb, &depth, None).unwrap(),
        Pose { frame_id: "world".into(), child_frame_id: "camera".into(), frame_from_child: pose, timestamp_ns: 9 }
            .build(),
        PointCloud::from_slices("world", 1, &xyz, Some(&colour), Some(&normals), Some(&label)).unwrap(),
        PointCloud::from_slices("world", 1, &xyz, None, None, None).unwrap(),
        Mesh::from_slices("world", 2, &xyz, Some(&colour), Some(&label), &[[0, 1, 2], [0, 2, 3]]).unwrap(),
        Text::build("pick up the red cup", 3),
        Tick::build(42, 4),
        MarkSet {
            source_id: "camera".into(),
            timestamp_ns: 11,
            image_width: 8,
            image_height: 6,
            parent_mark_id: Some(1),
            parent_from_view: ViewTransform::IDENTITY,
            view_source: ViewSource::Crop,
            marks: vec![
                Mark {
                    id: 1,
                    mask_index: 0,
                    level: 1,
                    area: 4,
                    bbox: [0, 0, 2, 2],
                    centroid: [1.0, 1.0],
                    label_point: [1, 1],
                    class: Some(("cup".into(), 0.9)),
                },
                Mark {
                    id: 2,
                    mask_index: 1,
                    level: 1,
                    area: 6,
                    bbox: [2, 2, 5, 4],
                    centroid: [3.0, 3.0],
                    label_point: [3, 3],
                    class: None,
                },
            ],
        }
        .build()
        .unwrap(),
    ];
    let mut masks = MaskSetBuilder::new(4, 3).frame_id("camera").timestamp_ns(12);
    masks.push_bitmap(&[1, 1, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0], MaskProps::default()).unwrap();
    masks
        .push_bitmap(&[0, 0, 0, 1, 0, 0, 0, 1, 1, 1, 1, 1], MaskProps { score: 0.5, stability: 0.8, level: 2 })
        .unwrap();
    out.push(masks.build().unwrap());
    // A PNG file's signature and header chunk: the decoder checks the signature, not the file.
    let png = [137u8, 80, 78, 71, 13, 10, 26, 10, 0, 0, 0, 13, 73, 72, 68, 82, 0, 0, 0, 4, 0, 0, 0, 3, 8, 2, 0, 0, 0];
    out.push(EncodedImage::build(ImageFormat::Png, 4, 3, &png, "camera", 13).unwrap());
    let trajectory = Trajectory {
        waypoints: vec![
            Waypoint { position: Point3::new(0.4, 0.0, 0.3), orientation: UnitQuaternion::identity(), speed: 0.1 },
            Waypoint { position: Point3::new(0.4, 0.1, 0.3), orientation: UnitQuaternion::identity(), speed: 0.1 },
        ],
    };
    let start = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0];
    let mut next = start;
    next[0] = 0.01;
    let checked = CheckedTrajectoryMsg {
        id: "t1".into(),
        arm_model: "ur5e".into(),
        tcp_offset: [0.0; 6],
        frame_id: "base".into(),
        source_frame_id: "world".into(),
        base_from_source: [0.0; 6],
        start: CheckedStart {
            joints: start,
            tolerance: 0.01,
            source: StartSource::Measured,
            controller_time: Some(1.0),
        },
        limits: CheckedLimits {
            max_tcp_speed: 0.25,
            max_tcp_acceleration: 1.0,
            max_joint_speed: [1.0; 6],
            max_joint_acceleration: 2.0,
            max_joint_step: 0.01,
            workspace: [-1.0, -1.0, 0.0, 1.0, 1.0, 1.0],
            collision_margin: Some(0.02),
        },
        waypoint_count: 2,
        path: vec![JointSample { time: 0.0, joints: start }, JointSample { time: 0.1, joints: next }],
    };
    let semantic = SemanticMap {
        frame_id: "world".into(),
        objects: vec![SemanticObject {
            label: 1,
            class: "cup".into(),
            instance: 1,
            centre: [0.1, 0.2, 0.3],
            min: [0.0; 3],
            max: [0.2, 0.4, 0.6],
            vertex_count: 10,
        }],
    };
    let grid = OccupancyGridMsg {
        width: 3,
        height: 2,
        resolution: 0.05,
        origin: [0.0; 3],
        negate: 0,
        occupied_thresh: 0.65,
        free_thresh: 0.196,
        floor_height: 0.0,
        robot_diameter: 0.3,
        pixels: vec![0, 254, 205, 0, 0, 254],
    };
    out.push(
        Structured::encode(type_names::TRAJECTORY, &TrajectoryMsg::from_trajectory("world", &trajectory), 1).unwrap(),
    );
    out.push(Structured::encode(type_names::CHECKED_TRAJECTORY, &checked, 2).unwrap());
    out.push(Structured::encode(type_names::ROBOT_STATE, &RobotStateMsg::default(), 3).unwrap());
    out.push(Structured::encode(type_names::SEMANTIC_MAP, &semantic, 4).unwrap());
    out.push(Structured::encode(type_names::OCCUPANCY_GRID, &grid, 5).unwrap());
    let object = ObjectElementsMsg {
        centroid: [0.1, 0.0, 0.2],
        grasp_centroid: Some([0.1, 0.0, 0.25]),
        axis: [0.0, 0.0, 1.0],
        faces: vec![FaceMsg { centroid: [0.1, 0.0, 0.3], normal: [0.0, 0.0, 1.0], point_count: 40, confidence: None }],
        contact_centre: [0.1, 0.0, 0.3],
        tangent: Some([1.0, 0.0, 0.0]),
        tip: None,
        half_width: Some(0.01),
        shape: None,
        confidence: None,
    };
    let elements = GeometricElementsMsg {
        function: AffordanceLabel::Hammer,
        tool: object.clone(),
        part: object,
        world_from_tcp_observed: PoseMsg::from_isometry(&pose),
        contact: None,
    };
    out.push(Structured::encode(type_names::GEOMETRIC_ELEMENTS, &elements, 6).unwrap());
    out
}

/// Seeds of one wire kind's target: its own messages first, then the others (a decoder must
/// also refuse a message of another kind).
pub fn seeds_of(kind: MessageKind) -> Vec<Vec<u8>> {
    let all = seed_messages();
    let (mut own, other): (Vec<_>, Vec<_>) =
        all.into_iter().partition(|m| RawMessage::parse(m.bytes()).is_ok_and(|r| r.kind() == kind));
    own.extend(other.into_iter().step_by(3));
    own.into_iter().map(|m| m.bytes().to_vec()).collect()
}

/// Copies `bytes` into an aligned message buffer (as a shared-memory sample or a recording
/// would hand it over) and decodes it as `kind`.
pub fn run_kind(kind: MessageKind, bytes: &[u8]) -> Result<(), String> {
    decode_as(&MessageBuf::copy_from_slice(bytes), kind)
}

/// An edit of one header field of a valid message: the lies a producer or a corrupted sample
/// can tell about lengths, counts and offsets.
#[derive(Arbitrary, Debug)]
enum HeaderEdit {
    /// Overwrite the u32 at `offset` (modulo the message length, 4-aligned).
    Word { offset: u16, value: u32 },
    /// Overwrite the u64 at `offset` (8-aligned): section offsets and lengths, total length.
    Long { offset: u16, value: u64 },
    /// Add to the u64 at `offset` (a length off by a little).
    Nudge { offset: u16, delta: i8 },
    /// Cut the message and fix its total length so the envelope still agrees.
    Cut { keep: u16 },
    /// Append bytes and fix the total length.
    Grow { bytes: Vec<u8> },
}

const TOTAL_LEN_AT: usize = 8;

thread_local! {
    /// The seed messages, built once per thread (they are cheap to clone: shared buffers).
    static SEEDS: Vec<MessageBuf> = seed_messages();
}

fn fix_total(bytes: &mut [u8]) {
    if bytes.len() >= TOTAL_LEN_AT + 8 {
        let len = bytes.len() as u64;
        bytes[TOTAL_LEN_AT..TOTAL_LEN_AT + 8].copy_from_slice(&len.to_le_bytes());
    }
}

/// Structured target: a seed message chosen by the input, edited by a list of
/// [`HeaderEdit`]s drawn with `arbitrary`, then decoded by the view of its kind.
pub fn run_header_edits(input: &[u8]) -> Result<(), String> {
    let mut u = Unstructured::new(input);
    let seeds = SEEDS.with(|s| s.clone());
    let pick = u.choose_index(seeds.len()).map_err(err)?;
    let edits: Vec<HeaderEdit> = u.arbitrary().map_err(err)?;
    let mut bytes = seeds[pick].bytes().to_vec();
    for edit in edits.iter().take(16) {
        let len = bytes.len();
        match *edit {
            HeaderEdit::Word { offset, value } if len >= 4 => {
                let at = (usize::from(offset) % (len - 3)) & !3;
                bytes[at..at + 4].copy_from_slice(&value.to_le_bytes());
            }
            HeaderEdit::Long { offset, value } if len >= 8 => {
                let at = (usize::from(offset) % (len - 7)) & !7;
                bytes[at..at + 8].copy_from_slice(&value.to_le_bytes());
            }
            HeaderEdit::Nudge { offset, delta } if len >= 8 => {
                let at = (usize::from(offset) % (len - 7)) & !7;
                let v = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
                bytes[at..at + 8].copy_from_slice(&v.wrapping_add_signed(i64::from(delta)).to_le_bytes());
            }
            HeaderEdit::Cut { keep } => {
                bytes.truncate(usize::from(keep) % (len + 1));
                fix_total(&mut bytes);
            }
            HeaderEdit::Grow { bytes: ref extra } => {
                bytes.extend(extra.iter().take(256));
                fix_total(&mut bytes);
            }
            _ => {}
        }
    }
    let msg = MessageBuf::copy_from_slice(&bytes);
    match RawMessage::parse(msg.bytes()) {
        Ok(raw) => decode_as(&msg, raw.kind()),
        Err(e) => Err(err(e)),
    }
}
