//! `recon/tsdf` driven directly through the operator contract, without the engine.

use cellflow_api::harness::RecordingEmitter;
use cellflow_api::schemas::{Encoding, Image, MeshView, Pose, RgbdFrame};
use cellflow_api::{InitContext, Input, LogLevel, MessageBuf, Operator, Params, Registry};
use cellflow_recon::ops::tsdf::TsdfOperator;
use cellflow_test_support::orbit;
use cellflow_test_support::table_top::{SMALL_CAMERA, table_top};
use nalgebra::{Isometry3, Point3};

/// The table-top orbit's frames with labels inside, stamped `1000 + i`, carrying `pose(i, truth)`
/// as their own pose; and the true poses.
fn labelled_frames(
    count: usize,
    pose: impl Fn(usize, Isometry3<f64>) -> Option<Isometry3<f64>>,
) -> (Vec<MessageBuf>, Vec<Isometry3<f64>>) {
    let scene = table_top();
    let truth = orbit(Point3::new(1.2, 0.15, 0.15), 0.8, count);
    let messages = truth
        .iter()
        .enumerate()
        .map(|(i, world_from_camera)| {
            let f = scene.render(world_from_camera);
            RgbdFrame::new(SMALL_CAMERA, Encoding::Rgb8, Encoding::Depth32f, 1.0)
                .with_labels()
                .index(i as u64)
                .timestamp_ns(1000 + i as u64)
                .world_from_camera(pose(i, *world_from_camera))
                .build_from(
                    bytemuck::cast_slice(&f.colour),
                    bytemuck::cast_slice(&f.depth),
                    Some(bytemuck::cast_slice(&f.labels)),
                )
                .unwrap()
        })
        .collect();
    (messages, truth)
}

fn pose_message(stamp: u64, world_from_camera: Isometry3<f64>) -> MessageBuf {
    Pose {
        frame_from_child: world_from_camera,
        frame_id: "world".into(),
        child_frame_id: "camera".into(),
        timestamp_ns: stamp,
    }
    .build()
}

fn operator(inputs: &[&str]) -> TsdfOperator {
    let params = Params::new().with("voxel", 0.02).with("trunc", 0.06).with("depth_min", 0.1).with("depth_max", 2.0);
    let ctx = InitContext { node_id: "tsdf".into(), input_names: inputs.iter().map(|s| s.to_string()).collect() };
    TsdfOperator::new(&params, &ctx).unwrap()
}

/// How many frames the operator says it integrated and skipped (its closing log line).
fn counts(logs: &[(LogLevel, String)]) -> (usize, usize) {
    let line = logs.iter().map(|(_, l)| l).find(|l| l.contains("frames integrated")).expect("the closing line");
    let numbers: Vec<usize> = line.split(|c: char| !c.is_ascii_digit()).filter_map(|w| w.parse().ok()).collect();
    (numbers[0], numbers[1])
}

#[test]
fn frames_in_mesh_out_and_bad_frames_are_skipped_with_a_warning() {
    // Frame 2 has no pose: skipped, not fatal.
    let (messages, _) = labelled_frames(4, |i, truth| (i != 2).then_some(truth));
    let mut op = operator(&["frame"]);
    let spec = TsdfOperator::spec();
    let mut sink = RecordingEmitter::default();
    for message in &messages {
        op.on_input(Input { port: "frame", index: 0, message }, &mut sink.outputs(&spec)).unwrap();
    }
    op.on_stop(&mut sink.outputs(&spec)).unwrap();

    assert!(sink.logs.iter().any(|(l, t)| *l == LogLevel::Warn && t.contains("frame 2")), "{:?}", sink.logs);
    assert_eq!(counts(&sink.logs), (3, 1));
    assert_eq!(sink.sent.len(), 1, "the mesh");
    let sent = MeshView::parse(&sink.sent[0].1).unwrap();
    assert!(sent.xyz.len() > 1000 && sent.triangles.len() > 1000);
    assert!(sent.label.is_some() && sent.colour.is_some());
    assert_eq!(sent.frame_id, "world");

    let mut registry = Registry::new();
    cellflow_recon::register(&mut registry);
    assert!(registry.get("recon/tsdf").is_some());
}

#[test]
fn poses_on_the_pose_input_pair_with_frames_by_stamp_and_replace_their_own() {
    // The frames carry a wrong pose of their own (or none); the true ones come on `pose`:
    // some before their frame, most after every frame (as recon/fragments sends them).
    let wrong = Isometry3::translation(5.0, 0.0, 0.0);
    let (frames, truth) = labelled_frames(4, |i, _| (i % 2 == 0).then_some(wrong));
    let poses: Vec<MessageBuf> = truth.iter().enumerate().map(|(i, p)| pose_message(1000 + i as u64, *p)).collect();
    let order = [
        ("pose", &poses[1]),
        ("frame", &frames[0]),
        ("frame", &frames[1]),
        ("frame", &frames[2]),
        ("frame", &frames[3]),
        ("pose", &poses[3]),
        ("pose", &poses[0]),
        ("pose", &poses[2]),
    ];
    let spec = TsdfOperator::spec();
    let mut op = operator(&["frame", "pose"]);
    let mut sink = RecordingEmitter::default();
    for (port, message) in order {
        let index = if port == "frame" { 0 } else { 1 };
        op.on_input(Input { port, index, message }, &mut sink.outputs(&spec)).unwrap();
    }
    op.on_stop(&mut sink.outputs(&spec)).unwrap();
    assert_eq!(counts(&sink.logs), (4, 0), "{:?}", sink.logs);
    assert!(sink.logs.iter().all(|(level, _)| *level < LogLevel::Warn), "{:?}", sink.logs);

    // The same map as from the frames carrying their true poses.
    let (own, _) = labelled_frames(4, |_, truth| Some(truth));
    let mut reference = operator(&["frame"]);
    let mut expected = RecordingEmitter::default();
    for message in &own {
        reference.on_input(Input { port: "frame", index: 0, message }, &mut expected.outputs(&spec)).unwrap();
    }
    reference.on_stop(&mut expected.outputs(&spec)).unwrap();
    let (a, b) = (MeshView::parse(&sink.sent[0].1).unwrap(), MeshView::parse(&expected.sent[0].1).unwrap());
    assert_eq!((a.xyz, a.label, a.triangles), (b.xyz, b.label, b.triangles));
}

#[test]
fn a_frame_whose_pose_never_comes_is_skipped_and_a_pose_without_a_frame_is_dropped() {
    let (frames, truth) = labelled_frames(3, |_, _| None);
    let spec = TsdfOperator::spec();
    let mut op = operator(&["frame", "pose"]);
    let mut sink = RecordingEmitter::default();
    let mut feed = |port: &'static str, message: &MessageBuf| {
        let index = if port == "frame" { 0 } else { 1 };
        op.on_input(Input { port, index, message }, &mut sink.outputs(&spec)).unwrap();
    };
    for frame in &frames {
        feed("frame", frame);
    }
    // Frame 1's pose never comes; a pose for a stamp no frame has does.
    feed("pose", &pose_message(1000, truth[0]));
    feed("pose", &pose_message(1002, truth[2]));
    feed("pose", &pose_message(77, truth[2]));
    op.on_stop(&mut sink.outputs(&spec)).unwrap();
    assert_eq!(counts(&sink.logs), (2, 1), "{:?}", sink.logs);
    let warnings: Vec<&str> =
        sink.logs.iter().filter(|(level, _)| *level == LogLevel::Warn).map(|(_, l)| l.as_str()).collect();
    assert!(warnings.iter().any(|l| l.contains("no pose") && l.contains("1001")), "{warnings:?}");
    assert!(warnings.iter().any(|l| l.contains("matched no frame") && l.contains("77")), "{warnings:?}");
}

/// The frames of the table-top orbit without embedded labels, and their label images as
/// separate `label16` messages, both stamped `1000 + i`.
fn frames_and_label_images(count: usize) -> Vec<(MessageBuf, MessageBuf)> {
    let scene = table_top();
    orbit(Point3::new(1.2, 0.15, 0.15), 0.8, count)
        .into_iter()
        .enumerate()
        .map(|(i, pose)| {
            let f = scene.render(&pose);
            let stamp = 1000 + i as u64;
            let frame = RgbdFrame::new(SMALL_CAMERA, Encoding::Rgb8, Encoding::Depth32f, 1.0)
                .index(i as u64)
                .timestamp_ns(stamp)
                .world_from_camera(Some(pose))
                .build_from(bytemuck::cast_slice(&f.colour), bytemuck::cast_slice(&f.depth), None)
                .unwrap();
            let labels = Image::new(SMALL_CAMERA.width, SMALL_CAMERA.height, Encoding::Label16)
                .timestamp_ns(stamp)
                .build_from(bytemuck::cast_slice(&f.labels))
                .unwrap();
            (frame, labels)
        })
        .collect()
}

fn labelled_operator(label_wait: i64) -> TsdfOperator {
    let params = Params::new()
        .with("voxel", 0.02)
        .with("trunc", 0.06)
        .with("depth_min", 0.1)
        .with("depth_max", 2.0)
        .with("label_wait", label_wait);
    let ctx = InitContext { node_id: "tsdf".into(), input_names: vec!["frame".into(), "labels".into()] };
    TsdfOperator::new(&params, &ctx).unwrap()
}

/// Feeds `(port, message)` in order, stops, and returns (mesh message, frames integrated, logs).
fn run(op: &mut TsdfOperator, messages: &[(&str, &MessageBuf)]) -> (MessageBuf, usize, Vec<(LogLevel, String)>) {
    let spec = TsdfOperator::spec();
    let mut sink = RecordingEmitter::default();
    for (port, message) in messages {
        let mut out = sink.outputs(&spec);
        let index = if *port == "frame" { 0 } else { 1 };
        op.on_input(Input { port, index, message }, &mut out).unwrap();
    }
    let mut out = sink.outputs(&spec);
    op.on_stop(&mut out).unwrap();
    let (integrated, _) = counts(&sink.logs);
    (sink.sent[0].1.clone(), integrated, sink.logs)
}

#[test]
fn label_images_on_the_labels_input_pair_with_frames_of_the_same_stamp_in_either_order() {
    let pairs = frames_and_label_images(4);
    // Labels after their frame, before it, and two frames queued before both label images.
    let (f, l): (Vec<_>, Vec<_>) = pairs.iter().map(|(f, l)| (f, l)).unzip();
    let order =
        [("frame", f[0]), ("labels", l[0]), ("labels", l[1]), ("frame", f[1]), ("frame", f[2]), ("frame", f[3])];
    let order = [&order[..], &[("labels", l[2]), ("labels", l[3])]].concat();
    let mut op = labelled_operator(8);
    let (mesh, integrated, logs) = run(&mut op, &order);
    let mesh = MeshView::parse(&mesh).unwrap();
    assert_eq!(integrated, 4);
    assert!(logs.iter().all(|(level, _)| *level < LogLevel::Warn), "{logs:?}");
    let labels = mesh.label.expect("labels came on the labels input");
    let labelled = labels.iter().filter(|&&l| l != cellflow_recon::NO_LABEL).count();
    assert!(labelled * 10 > labels.len() * 9, "{labelled} of {} vertices labelled", labels.len());

    // The same frames with the labels inside them give the same labels.
    let mut embedded = labelled_operator(8);
    let (messages, _) = labelled_frames(4, |_, truth| Some(truth));
    let inputs: Vec<(&str, &MessageBuf)> = messages.iter().map(|m| ("frame", m)).collect();
    let (mesh_embedded, integrated, logs) = run(&mut embedded, &inputs);
    let mesh_embedded = MeshView::parse(&mesh_embedded).unwrap();
    assert_eq!(integrated, 4);
    assert!(logs.iter().all(|(level, _)| *level < LogLevel::Warn), "{logs:?}");
    assert_eq!(mesh_embedded.label, Some(labels), "separate and embedded labels give one map");
}

#[test]
fn a_frame_whose_labels_never_come_is_integrated_without_them_after_label_wait_messages() {
    let pairs = frames_and_label_images(4);
    let mut op = labelled_operator(2);
    // Frame 0's label image never comes; the others follow their frames.
    let order = [
        ("frame", &pairs[0].0),
        ("frame", &pairs[1].0),
        ("labels", &pairs[1].1),
        ("frame", &pairs[2].0),
        ("labels", &pairs[2].1),
        ("frame", &pairs[3].0),
        ("labels", &pairs[3].1),
    ];
    let (_, integrated, logs) = run(&mut op, &order);
    assert_eq!(integrated, 4);
    let warnings: Vec<_> = logs.iter().filter(|(level, _)| *level == LogLevel::Warn).collect();
    assert_eq!(warnings.len(), 1, "{logs:?}");
    assert!(warnings[0].1.contains("stamp 1000") && warnings[0].1.contains("without labels"), "{warnings:?}");
}

#[test]
fn label_images_wait_with_their_frames_for_poses_that_come_after_label_wait_messages() {
    // The main job's order: every frame and its label image first, the poses only when the
    // sequence ends, long after `label_wait` messages.
    let pairs = frames_and_label_images(4);
    let poses: Vec<MessageBuf> = orbit(Point3::new(1.2, 0.15, 0.15), 0.8, 4)
        .into_iter()
        .enumerate()
        .map(|(i, pose)| pose_message(1000 + i as u64, pose))
        .collect();
    let params = Params::new()
        .with("voxel", 0.02)
        .with("trunc", 0.06)
        .with("depth_min", 0.1)
        .with("depth_max", 2.0)
        .with("label_wait", 2i64);
    let ctx = InitContext { node_id: "tsdf".into(), input_names: vec!["frame".into(), "pose".into(), "labels".into()] };
    let mut op = TsdfOperator::new(&params, &ctx).unwrap();
    let mut order: Vec<(&str, &MessageBuf)> = pairs.iter().flat_map(|(f, l)| [("frame", f), ("labels", l)]).collect();
    order.extend(poses.iter().map(|p| ("pose", p)));
    let spec = TsdfOperator::spec();
    let mut sink = RecordingEmitter::default();
    for (port, message) in &order {
        let mut out = sink.outputs(&spec);
        let index = ["frame", "pose", "labels"].iter().position(|p| p == port).unwrap();
        op.on_input(Input { port, index, message }, &mut out).unwrap();
    }
    let mut out = sink.outputs(&spec);
    op.on_stop(&mut out).unwrap();
    assert_eq!(counts(&sink.logs), (4, 0));
    assert!(sink.logs.iter().all(|(level, _)| *level < LogLevel::Warn), "{:?}", sink.logs);
    let mesh = MeshView::parse(&sink.sent[0].1).unwrap();
    let labels = mesh.label.expect("labels came on the labels input");
    let labelled = labels.iter().filter(|&&l| l != cellflow_recon::NO_LABEL).count();
    assert!(labelled * 10 > labels.len() * 9, "{labelled} of {} vertices labelled", labels.len());
}

#[test]
fn a_label_image_of_the_wrong_size_skips_its_frame_with_an_error_naming_its_stamp() {
    let pairs = frames_and_label_images(2);
    let wrong = Image::new(SMALL_CAMERA.width / 2, SMALL_CAMERA.height, Encoding::Label16)
        .timestamp_ns(1001)
        .build_from(&vec![0u8; (SMALL_CAMERA.width / 2 * SMALL_CAMERA.height * 2) as usize])
        .unwrap();
    let mut op = labelled_operator(8);
    let order = [("frame", &pairs[0].0), ("labels", &pairs[0].1), ("frame", &pairs[1].0), ("labels", &wrong)];
    let (_, integrated, logs) = run(&mut op, &order);
    assert_eq!(integrated, 1, "the frame with the wrong-size label image is skipped");
    let errors: Vec<_> = logs.iter().filter(|(level, _)| *level == LogLevel::Error).collect();
    assert_eq!(errors.len(), 1, "{logs:?}");
    assert!(errors[0].1.contains("stamp 1001"), "{errors:?}");
}
