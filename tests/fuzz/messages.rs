//! Every message view of `schemas`: a buffer (raw bytes, or a message built from `arbitrary`
//! fields and then corrupted at chosen offsets) parsed by every view, whatever its kind byte
//! says. A view that parses is read whole (every pixel, point and mark), and the messages whose
//! builders take what the view gives (text, images, clouds, meshes, mark sets, poses) are built
//! again from it and must parse to the same view.

use arbitrary::{Arbitrary, Unstructured};
use cellflow_schemas::{
    CameraInfo, CameraInfoView, Distortion, Encoding, Image, ImageRef, ImageView, Intrinsics, Mark, MarkSet,
    MarkSetView, Mesh, MeshView, MessageBuf, PointCloud, PointCloudView, Pose, PoseView, RawMessage, RgbdFrame,
    RgbdFrameView, Structured, StructuredView, Text, TextView, Tick, TickView, ViewTransform,
};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use super::Target;
use super::engine::kind_of;

pub static TARGET: Target = Target {
    name: "messages",
    about: "message buffers through every schemas view; views read whole and rebuilt",
    seeds,
    dictionary: &["cellflow/Plan", "cellflow/Trajectory", "camera", "world", "{}", "\u{0}\u{0}\u{0}\u{0}"],
    run,
};

const ENCODINGS: [Encoding; 5] =
    [Encoding::Rgb8, Encoding::Mono8, Encoding::Depth16, Encoding::Depth32f, Encoding::Label16];

/// A message built from arbitrary fields: valid as far as its builder checks, odd in every value
/// the builder lets through.
#[derive(Arbitrary, Debug)]
enum Built {
    Image { width: u8, height: u8, encoding: u8, frame_id: String, timestamp_ns: u64, depth_scale: f64, fill: u8 },
    Rgbd { width: u8, height: u8, colour: u8, depth: u8, labels: bool, pose: Option<[f64; 7]>, k: [f64; 4] },
    Cloud { points: Vec<[f32; 3]>, colour: bool, normal: bool, label: bool, frame_id: String },
    Mesh { points: Vec<[f32; 3]>, triangles: Vec<[u32; 3]>, colour: bool, label: bool },
    Marks { width: u32, height: u32, parent: Option<u32>, marks: Vec<ArbitraryMark>, offset: [f64; 2], scale: [f64; 2] },
    Text(String),
    Tick { count: u64, timestamp_ns: u64 },
    Pose { values: [f64; 7], frame_id: String, child: String },
    CameraInfo { k: [f64; 4], width: u16, height: u16, distortion: Option<[f64; 5]> },
    Structured { schema: String, json: String },
}

#[derive(Arbitrary, Debug)]
struct ArbitraryMark {
    id: u32,
    mask_index: u32,
    level: u32,
    area: u32,
    bbox: [u32; 4],
    centroid: [f32; 2],
    label_point: [u32; 2],
    class: Option<(String, f32)>,
}

fn isometry(v: [f64; 7]) -> Isometry3<f64> {
    let q = UnitQuaternion::from_quaternion(Quaternion::new(v[6], v[3], v[4], v[5]));
    Isometry3::from_parts(Translation3::new(v[0], v[1], v[2]), q)
}

fn intrinsics(width: u32, height: u32, k: [f64; 4]) -> Intrinsics {
    Intrinsics { width, height, fx: k[0], fy: k[1], cx: k[2], cy: k[3] }
}

impl Built {
    fn build(self) -> Option<MessageBuf> {
        match self {
            Built::Image { width, height, encoding, frame_id, timestamp_ns, depth_scale, fill } => {
                let encoding = ENCODINGS[usize::from(encoding) % ENCODINGS.len()];
                let n = usize::from(width) * usize::from(height) * encoding.bytes_per_pixel();
                Image::new(width.into(), height.into(), encoding)
                    .frame_id(frame_id)
                    .timestamp_ns(timestamp_ns)
                    .depth_scale(depth_scale)
                    .build_from(&vec![fill; n])
                    .ok()
            }
            Built::Rgbd { width, height, colour, depth, labels, pose, k } => {
                let (colour, depth) =
                    (ENCODINGS[usize::from(colour) % ENCODINGS.len()], ENCODINGS[usize::from(depth) % ENCODINGS.len()]);
                let pixels = usize::from(width) * usize::from(height);
                let mut b = RgbdFrame::new(intrinsics(width.into(), height.into(), k), colour, depth, 5000.0)
                    .world_from_camera(pose.map(isometry));
                if labels {
                    b = b.with_labels();
                }
                let label_bytes = vec![1u8; pixels * 2];
                b.build_from(
                    &vec![7u8; pixels * colour.bytes_per_pixel()],
                    &vec![0u8; pixels * depth.bytes_per_pixel()],
                    labels.then_some(&label_bytes[..]),
                )
                .ok()
            }
            Built::Cloud { points, colour, normal, label, frame_id } => {
                let n = points.len();
                let colours = vec![[1u8, 2, 3]; n];
                let normals = vec![[0.0f32, 0.0, 1.0]; n];
                let labels = vec![3u16; n];
                PointCloud::from_slices(
                    &frame_id,
                    1,
                    &points,
                    colour.then_some(&colours[..]),
                    normal.then_some(&normals[..]),
                    label.then_some(&labels[..]),
                )
                .ok()
            }
            Built::Mesh { points, triangles, colour, label } => {
                let n = points.len();
                let colours = vec![[1u8, 2, 3]; n];
                let labels = vec![3u16; n];
                Mesh::from_slices(
                    "map",
                    2,
                    &points,
                    colour.then_some(&colours[..]),
                    label.then_some(&labels[..]),
                    &triangles,
                )
                .ok()
            }
            Built::Marks { width, height, parent, marks, offset, scale } => MarkSet {
                source_id: "global".into(),
                timestamp_ns: 3,
                image_width: width,
                image_height: height,
                parent_mark_id: parent,
                parent_from_view: ViewTransform { offset, scale },
                marks: marks
                    .into_iter()
                    .map(|m| Mark {
                        id: m.id,
                        mask_index: m.mask_index,
                        level: m.level,
                        area: m.area,
                        bbox: m.bbox,
                        centroid: m.centroid,
                        label_point: m.label_point,
                        class: m.class,
                    })
                    .collect(),
            }
            .build()
            .ok(),
            Built::Text(text) => Some(Text::build(&text, 4)),
            Built::Tick { count, timestamp_ns } => Some(Tick::build(count, timestamp_ns)),
            Built::Pose { values, frame_id, child } => Some(
                Pose { frame_from_child: isometry(values), frame_id, child_frame_id: child, timestamp_ns: 5 }.build(),
            ),
            Built::CameraInfo { k, width, height, distortion } => Some(
                CameraInfo {
                    intrinsics: intrinsics(width.into(), height.into(), k),
                    distortion: distortion.map_or_else(Distortion::none, Distortion::plumb_bob),
                    frame_id: "camera".into(),
                    timestamp_ns: 6,
                }
                .build(),
            ),
            Built::Structured { schema, json } => Structured::encode(&schema, &json, 7).ok(),
        }
    }
}

/// Builds the message the input describes. The first byte picks how: even, the rest is the
/// buffer itself (the seeds); odd, `arbitrary` builds a message from the rest and then writes
/// the corruptions it also reads (offset, byte) over it.
fn message_of(data: &[u8]) -> Option<MessageBuf> {
    let (&mode, rest) = data.split_first()?;
    if mode & 1 == 0 {
        return Some(MessageBuf::copy_from_slice(rest));
    }
    let mut u = Unstructured::new(rest);
    let built = Built::arbitrary(&mut u).ok()?;
    let corruptions: Vec<(u16, u8)> = u.arbitrary().unwrap_or_default();
    let message = built.build()?;
    let mut bytes = message.bytes().to_vec();
    for (at, value) in corruptions {
        if let Some(b) = bytes.get_mut(usize::from(at)) {
            *b = value;
        }
    }
    Some(MessageBuf::copy_from_slice(&bytes))
}

/// Reads every pixel an image view offers through its typed accessor.
fn read_image(image: &ImageRef<'_>) -> u64 {
    let mut sum = image.bytes().iter().map(|&b| u64::from(b)).sum::<u64>();
    let _ = (image.width(), image.height(), image.depth_scale(), image.meta());
    match image.encoding() {
        Encoding::Rgb8 => sum += image.rgb8().expect("an rgb8 image reads as rgb8").len() as u64,
        Encoding::Mono8 => sum += image.mono8().expect("mono8").len() as u64,
        Encoding::Depth16 => sum += image.depth16().expect("depth16").len() as u64,
        Encoding::Depth32f => sum += image.depth32f().expect("depth32f").len() as u64,
        Encoding::Label16 => sum += image.label16().expect("label16").len() as u64,
    }
    for (u, v) in [(0, 0), (image.width().saturating_sub(1), image.height().saturating_sub(1)), (image.width(), 0)] {
        let _ = image.depth_m(u, v);
    }
    sum
}

/// A parsed pose must be a rigid transform: finite, with a unit quaternion (a view that hands on
/// a NaN or a zero rotation has let a bad buffer through).
fn rigid(pose: &Isometry3<f64>, what: &str) {
    let q = pose.rotation.coords;
    assert!(pose.translation.vector.iter().chain(q.iter()).all(|c| c.is_finite()), "{what}: {pose:?}");
    assert!((q.norm() - 1.0).abs() < 1e-9, "{what}: rotation {q:?} is not of unit length");
}

fn debug_eq<T: std::fmt::Debug>(a: &T, b: &T, what: &str) {
    assert_eq!(format!("{a:?}"), format!("{b:?}"), "{what}: rebuilt message reads differently");
}

fn run(data: &[u8]) -> String {
    let Some(msg) = message_of(data) else { return "not built".into() };
    let mut outcome = String::new();
    let mut note = |name: &str, r: Result<(), String>| {
        outcome.push_str(name);
        outcome.push_str(match r {
            Ok(()) => "+ ",
            Err(_) => "- ",
        });
    };

    note("raw", RawMessage::parse(msg.bytes()).map(drop).map_err(|e| kind_of(&e)));
    if let Ok(v) = ImageView::parse(&msg) {
        read_image(&v.image);
        let rebuilt = Image::new(v.image.width(), v.image.height(), v.image.encoding())
            .frame_id(v.frame_id)
            .timestamp_ns(v.timestamp_ns)
            .depth_scale(v.image.depth_scale())
            .build_from(v.image.bytes())
            .expect("a parsed image builds again");
        let again = ImageView::parse(&rebuilt).expect("a rebuilt image parses");
        debug_eq(&v, &again, "image");
        note("image", Ok(()));
    }
    if let Ok(v) = RgbdFrameView::parse(&msg) {
        if let Some(pose) = &v.world_from_camera {
            rigid(pose, "rgbd world_from_camera");
        }
        read_image(&v.colour);
        read_image(&v.depth);
        if let Some(labels) = &v.labels {
            read_image(labels);
        }
        note("rgbd", Ok(()));
    }
    if let Ok(v) = CameraInfoView::parse(&msg) {
        let _ = format!("{v:?}");
        note("camera-info", Ok(()));
    }
    if let Ok(v) = PoseView::parse(&msg) {
        rigid(&v.frame_from_child, "pose");
        let rebuilt = Pose {
            frame_from_child: v.frame_from_child,
            frame_id: v.frame_id.into(),
            child_frame_id: v.child_frame_id.into(),
            timestamp_ns: v.timestamp_ns,
        }
        .build();
        let again = PoseView::parse(&rebuilt).expect("a rebuilt pose parses");
        assert_eq!(
            (again.frame_id, again.child_frame_id, again.timestamp_ns),
            (v.frame_id, v.child_frame_id, v.timestamp_ns)
        );
        assert_eq!(again.frame_from_child.translation, v.frame_from_child.translation, "pose round trip");
        // Renormalising a unit quaternion may move its last bit.
        assert!(again.frame_from_child.rotation.angle_to(&v.frame_from_child.rotation) < 1e-9, "pose round trip");
        note("pose", Ok(()));
    }
    if let Ok(v) = PointCloudView::parse(&msg) {
        let n = v.xyz.len();
        assert!(v.colour.is_none_or(|c| c.len() == n) && v.normal.is_none_or(|c| c.len() == n));
        assert!(v.label.is_none_or(|c| c.len() == n), "a cloud's fields have one entry per point");
        let rebuilt = PointCloud::from_slices(v.frame_id, v.timestamp_ns, v.xyz, v.colour, v.normal, v.label)
            .expect("a parsed cloud builds again");
        debug_eq(&v, &PointCloudView::parse(&rebuilt).expect("a rebuilt cloud parses"), "cloud");
        note("cloud", Ok(()));
    }
    if let Ok(v) = MeshView::parse(&msg) {
        let n = v.xyz.len();
        assert!(v.triangles.iter().flatten().all(|&i| (i as usize) < n), "a mesh's triangles index its vertices");
        let rebuilt = Mesh::from_slices(v.frame_id, v.timestamp_ns, v.xyz, v.colour, v.label, v.triangles)
            .expect("a parsed mesh builds again");
        debug_eq(&v, &MeshView::parse(&rebuilt).expect("a rebuilt mesh parses"), "mesh");
        note("mesh", Ok(()));
    }
    if let Ok(v) = TextView::parse(&msg) {
        let rebuilt = Text::build(v.text, v.timestamp_ns);
        debug_eq(&v, &TextView::parse(&rebuilt).expect("a rebuilt text parses"), "text");
        note("text", Ok(()));
    }
    if let Ok(v) = TickView::parse(&msg) {
        let rebuilt = Tick::build(v.count, v.timestamp_ns);
        debug_eq(&v, &TickView::parse(&rebuilt).expect("a rebuilt tick parses"), "tick");
        note("tick", Ok(()));
    }
    if let Ok(v) = MarkSetView::parse(&msg) {
        for m in v.marks {
            let _ = (v.mark(m.id), v.class_of(m), m.bbox_contains(m.label_point[0], m.label_point[1]));
            let _ = v.parent_from_view.to_parent(m.label_point[0], m.label_point[1]);
        }
        let owned = v.to_owned();
        let rebuilt = owned.build().expect("a parsed mark set builds again");
        debug_eq(&owned, &MarkSetView::parse(&rebuilt).expect("a rebuilt mark set parses").to_owned(), "mark set");
        note("marks", Ok(()));
    }
    if let Ok(v) = StructuredView::parse(&msg) {
        let _ = v.decode::<serde_json::Value>(v.schema);
        note("structured", Ok(()));
    }
    outcome
}

fn seeds() -> Vec<Vec<u8>> {
    let k = Intrinsics { width: 3, height: 2, fx: 50.0, fy: 51.0, cx: 1.0, cy: 0.5 };
    let pose = isometry([0.5, -1.25, 2.0, 0.1, -0.2, 0.3, 0.9]);
    let mut messages = vec![
        Image::new(3, 2, Encoding::Rgb8).frame_id("camera").timestamp_ns(42).build_from(&[9; 18]).unwrap(),
        Image::new(2, 2, Encoding::Depth32f).build_from(&[0; 16]).unwrap(),
        RgbdFrame::new(k, Encoding::Rgb8, Encoding::Depth16, 5000.0)
            .with_labels()
            .world_from_camera(Some(pose))
            .index(7)
            .frame_id("camera")
            .build_from(&[3; 18], &[1; 12], Some(&[2; 12]))
            .unwrap(),
        CameraInfo {
            intrinsics: k,
            distortion: Distortion::plumb_bob([0.1, -0.2, 0.001, 0.002, 0.05]),
            frame_id: "camera".into(),
            timestamp_ns: 5,
        }
        .build(),
        Pose { frame_from_child: pose, frame_id: "world".into(), child_frame_id: "camera".into(), timestamp_ns: 6 }
            .build(),
        PointCloud::from_slices(
            "map",
            9,
            &[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]],
            Some(&[[1, 2, 3], [4, 5, 6]]),
            Some(&[[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]),
            Some(&[7, 8]),
        )
        .unwrap(),
        Mesh::from_slices(
            "map",
            4,
            &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            Some(&[[9, 8, 7]; 3]),
            Some(&[1, 1, 2]),
            &[[0, 2, 1]],
        )
        .unwrap(),
        Text::build("héllo, cell", 3),
        Tick::build(3, 4),
        Structured::encode("cellflow/Plan", &serde_json::json!({"tasks": [{"action": "pick"}]}), 11).unwrap(),
    ];
    messages.push(
        MarkSet {
            source_id: "global".into(),
            timestamp_ns: 21,
            image_width: 8,
            image_height: 6,
            parent_mark_id: Some(2),
            parent_from_view: ViewTransform { offset: [4.0, 2.0], scale: [0.5, 0.5] },
            marks: vec![Mark {
                id: 1,
                mask_index: 0,
                level: 6,
                area: 12,
                bbox: [0, 0, 4, 3],
                centroid: [2.0, 1.5],
                label_point: [2, 1],
                class: Some(("agv".into(), 0.9)),
            }],
        }
        .build()
        .unwrap(),
    );
    messages.into_iter().map(|m| [&[0u8][..], m.bytes()].concat()).collect()
}
