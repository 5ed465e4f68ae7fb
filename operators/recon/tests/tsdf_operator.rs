//! `recon/tsdf` driven directly through the operator contract, without the engine.

mod common;

use cellflow_api::harness::RecordingEmitter;
use cellflow_api::schemas::{Encoding, Image, MeshView, RgbdFrame, TextView};
use cellflow_api::{InitContext, Input, LogLevel, MessageBuf, Operator, Params, Registry};
use cellflow_recon::{TsdfOperator, read_ply};
use common::{SMALL_CAMERA, orbit, table_top};
use nalgebra::Point3;

#[test]
fn frames_in_mesh_out_and_bad_frames_are_skipped_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let ply = dir.path().join("mesh.ply");
    let params = Params::new()
        .with("voxel", 0.02)
        .with("trunc", 0.06)
        .with("depth_min", 0.1)
        .with("depth_max", 2.0)
        .with("ply", ply.to_str().unwrap())
        .with("min_component", 10i64)
        .with("semantic_colours", true);
    let mut op = TsdfOperator::new(&params, &InitContext::new("tsdf")).unwrap();
    let spec = TsdfOperator::spec();
    let mut sink = RecordingEmitter::default();
    let scene = table_top();
    let mut messages = Vec::new();
    for (i, pose) in orbit(Point3::new(1.2, 0.15, 0.15), 0.8, 4).into_iter().enumerate() {
        let f = scene.render(SMALL_CAMERA, pose);
        let builder =
            RgbdFrame::new(SMALL_CAMERA, Encoding::Rgb8, Encoding::Depth32f, 1.0).with_labels().index(i as u64);
        // Frame 2 has no pose: skipped, not fatal.
        let builder = builder.world_from_camera((i != 2).then_some(pose));
        messages.push(
            builder
                .build_from(
                    bytemuck::cast_slice(&f.colour),
                    bytemuck::cast_slice(&f.depth),
                    Some(bytemuck::cast_slice(&f.labels)),
                )
                .unwrap(),
        );
    }
    for message in &messages {
        let mut out = sink.outputs(&spec);
        op.on_input(Input { port: "frame", index: 0, message }, &mut out).unwrap();
    }
    let mut out = sink.outputs(&spec);
    op.on_stop(&mut out).unwrap();

    assert!(sink.logs.iter().any(|(l, t)| *l == LogLevel::Warn && t.contains("frame 2")), "{:?}", sink.logs);
    assert_eq!(sink.sent.len(), 2, "mesh and trajectory");
    let sent = MeshView::parse(&sink.sent[0].1).unwrap();
    assert!(sent.xyz.len() > 1000);
    assert!(sent.label.is_some() && sent.colour.is_some());
    let mesh = read_ply(&ply).unwrap();
    assert_eq!(mesh.vertex_count(), sent.xyz.len());
    assert_eq!(mesh.triangles, sent.triangles);
    assert!(mesh.triangle_count() > 1000);
    // The trajectory has the three frames that had a pose, in TUM form.
    let trajectory = TextView::parse(&sink.sent[1].1).unwrap();
    let lines: Vec<&str> = trajectory.text.lines().collect();
    assert_eq!(lines.len(), 3, "{lines:?}");
    assert!(lines.iter().all(|l| l.split_whitespace().count() == 8));

    let mut registry = Registry::new();
    cellflow_recon::register(&mut registry);
    assert!(registry.get("recon/tsdf").is_some());
}

/// The frames of the table-top orbit without embedded labels, and their label images as
/// separate `label16` messages, both stamped `1000 + i`.
fn frames_and_label_images(count: usize) -> Vec<(MessageBuf, MessageBuf)> {
    let scene = table_top();
    orbit(Point3::new(1.2, 0.15, 0.15), 0.8, count)
        .into_iter()
        .enumerate()
        .map(|(i, pose)| {
            let f = scene.render(SMALL_CAMERA, pose);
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

/// Feeds `(port, message)` in order, stops, and returns (mesh message, trajectory lines, logs).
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
    let trajectory = TextView::parse(&sink.sent[1].1).unwrap().text.lines().count();
    (sink.sent[0].1.clone(), trajectory, sink.logs)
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
    let scene = table_top();
    let mut embedded = labelled_operator(8);
    let messages: Vec<MessageBuf> = orbit(Point3::new(1.2, 0.15, 0.15), 0.8, 4)
        .into_iter()
        .enumerate()
        .map(|(i, pose)| {
            let f = scene.render(SMALL_CAMERA, pose);
            RgbdFrame::new(SMALL_CAMERA, Encoding::Rgb8, Encoding::Depth32f, 1.0)
                .with_labels()
                .index(i as u64)
                .timestamp_ns(1000 + i as u64)
                .world_from_camera(Some(pose))
                .build_from(
                    bytemuck::cast_slice(&f.colour),
                    bytemuck::cast_slice(&f.depth),
                    Some(bytemuck::cast_slice(&f.labels)),
                )
                .unwrap()
        })
        .collect();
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
fn a_label_image_of_the_wrong_size_skips_its_frame_with_an_error_naming_node_and_stamp() {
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
    assert!(errors[0].1.starts_with("tsdf:") && errors[0].1.contains("stamp 1001"), "{errors:?}");
}
