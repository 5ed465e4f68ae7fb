//! Ground-truth consistency of `camera/sim`: depth back-projected with the true pose lands on
//! the scene surface, labels name the object the ray hits, scene files fail with named fields.

use std::path::Path;

use nalgebra::{Point3, Vector3};

use super::*;
use cellflow_api::Operator;

use crate::ops::sim::SimCamera;

const SMALL: &str = r#"
name: two-chairs
classes: [floor, wall, chair]
room: { size: [4.0, 3.0], height: 2.5 }
objects:
  - name: chair_a
    class: chair
    colour: [200, 40, 40]
    parts:
      - box: { min: [1.0, 2.0, 0.0], max: [1.4, 2.4, 0.5] }
  - name: chair_b
    class: chair
    colour: [200, 40, 40]
    texture: checker
    parts:
      - cylinder: { centre: [3.0, 2.2], radius: 0.2, z: [0.0, 0.6] }
camera:
  width: 80
  height: 60
  frames: 4
  path:
    waypoints:
      - { position: [2.0, 0.3, 1.2], look_at: [1.2, 2.2, 0.3] }
      - { position: [2.2, 0.3, 1.2], look_at: [3.0, 2.2, 0.3] }
sensor: { noise_k: 0.0015, dropout: 0.01, edge_holes: 0.5, seed: 3 }
"#;

fn small() -> Scene {
    Scene::parse(SMALL, Path::new("small.yaml")).unwrap()
}

#[test]
fn depth_back_projects_onto_the_surface_and_labels_match_the_hit() {
    let scene = small();
    let k = scene.intrinsics;
    let poses = scene.trajectory();
    let chair = scene.classes.iter().position(|c| c == "chair").unwrap() as u16 + 1;
    let mut chairs_seen = 0;
    for pose in &poses {
        let exact = scene.render_exact(pose);
        for v in 0..k.height as usize {
            for u in 0..k.width as usize {
                let i = v * k.width as usize + u;
                let z = exact.depth[i];
                assert!(z > 0.0, "closed room: every ray hits");
                let cam = Vector3::new((u as f64 - k.cx) / k.fx * z, (v as f64 - k.cy) / k.fy * z, z);
                let world = pose * Point3::from(cam);
                assert!(scene.surface_distance(&world) < 1e-9, "pixel ({u}, {v}) lands off the surface");
                let object = &scene.objects[exact.objects[i] as usize];
                assert_eq!(exact.labels[i], object.label);
                let near_object = scene
                    .parts
                    .iter()
                    .filter(|p| std::ptr::eq(&scene.objects[p.object], object))
                    .any(|p| p.solid.surface_distance(&world) < 1e-9);
                assert!(near_object, "pixel ({u}, {v}) is labelled {} but lies on another object", object.name);
                chairs_seen += (exact.labels[i] == chair) as usize;
            }
        }
    }
    assert!(chairs_seen > 100, "the path looks at the chairs ({chairs_seen} px)");
}

#[test]
fn noisy_frames_stay_near_the_truth_and_are_reproducible() {
    let scene = small();
    let pose = scene.trajectory()[1];
    let exact = scene.render_exact(&pose);
    let frame = scene.frame(1, &pose);
    assert_eq!(frame, scene.frame(1, &pose), "seeded");
    let (mut holes, mut n) = (0, 0);
    for (i, &d) in frame.depth.iter().enumerate() {
        n += 1;
        if d == 0 {
            holes += 1;
            continue;
        }
        let z = exact.depth[i];
        let err = d as f64 / scene.noise.depth_scale - z;
        // 5 σ plus half a quantisation step.
        assert!(err.abs() < 5.0 * 0.0015 * z * z + 1e-4, "pixel {i}: {err} m at {z} m");
    }
    let rate = holes as f64 / n as f64;
    assert!((0.005..0.2).contains(&rate), "hole rate {rate}");
    assert_eq!(frame.labels, exact.labels);
}

#[test]
fn mesh_boxes_and_sequence_files() {
    let scene = small();
    let mesh = scene.mesh();
    assert_eq!(mesh.vertices.len(), mesh.labels.len());
    for v in &mesh.vertices {
        let p = Point3::new(v[0] as f64, v[1] as f64, v[2] as f64);
        assert!(scene.surface_distance(&p) < 1e-5);
    }
    let boxes = scene.object_boxes();
    let b = boxes.iter().find(|b| b.name == "chair_b").unwrap();
    assert_eq!(b.class, "chair");
    assert!((b.centre[0] - 3.0).abs() < 1e-12 && (b.centre[2] - 0.3).abs() < 1e-12);

    let dir = tempfile::tempdir().unwrap();
    let root = scene.write_sequence(dir.path()).unwrap();
    for file in ["rgb.txt", "depth.txt", "groundtruth.txt", "intrinsics.json", "scene_mesh.ply", "objects.json"] {
        assert!(root.join(file).is_file(), "{file}");
    }
    let sequence = cellflow_formats::tum::TumSequence::open(&root, &Default::default()).unwrap();
    assert_eq!(sequence.len(), 4);
    let images = cellflow_formats::tum::TumSequence::read_images(&sequence.frames()[2], Some((80, 60))).unwrap();
    assert_eq!(images.depth, scene.frame(2, &scene.trajectory()[2]).depth, "depth PNG holds the frame");
    let gt = sequence.frames()[2].world_from_camera.unwrap();
    assert!((gt.translation.vector - scene.trajectory()[2].translation.vector).norm() < 1e-6);
}

#[test]
fn scene_errors_name_the_file_and_the_field() {
    let cases = [
        (
            SMALL.replace(
                "class: chair\n    colour: [200, 40, 40]\n    texture",
                "class: stool\n    colour: [200, 40, 40]\n    texture",
            ),
            "objects[1] (chair_b).class",
        ),
        (SMALL.replace("radius: 0.2", "radius: -1"), "objects[1] (chair_b).parts[0].cylinder"),
        (SMALL.replace("min: [1.0, 2.0, 0.0]", "min: [1.5, 2.0, 0.0]"), "objects[0] (chair_a).parts[0].box"),
        (SMALL.replace("dropout: 0.01", "dropout: 2"), "sensor.dropout"),
        (SMALL.replace("frames: 4", "frames: 0"), "camera.frames"),
        (SMALL.replace("look_at: [1.2, 2.2, 0.3]", "look_at: [2.0, 0.3, 1.2]"), "camera.path.waypoints[0]"),
        (SMALL.replace("height: 2.5", "height: 2.5, colour: 3"), "colour"),
    ];
    for (text, field) in cases {
        let err = Scene::parse(&text, Path::new("cells/bad.yaml")).unwrap_err();
        let message = err.to_string();
        assert!(message.contains("cells/bad.yaml") && message.contains(field), "{field}: {message}");
    }
    let missing = Scene::load(Path::new("/nonexistent/scene.yaml")).unwrap_err();
    assert!(matches!(missing, SceneError::Io { .. }) && missing.to_string().contains("/nonexistent/scene.yaml"));
}

#[test]
fn the_bundled_cell_loads_and_names_its_objects() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../graphs/scenes/cell.yaml");
    let scene = Scene::load(&path).unwrap();
    let names: Vec<&str> = scene.objects.iter().map(|o| o.name.as_str()).collect();
    for name in ["workstation", "shelf", "cabinet", "table", "chair_1", "chair_2", "agv"] {
        assert!(names.contains(&name), "{name} in {names:?}");
    }
    // A small render sees several classes.
    let scene = scene.with_image_size(64, 48);
    let view = scene.render_exact(&scene.trajectory()[0]);
    let mut classes: Vec<u16> = view.labels.clone();
    classes.sort();
    classes.dedup();
    assert!(classes.len() >= 3 && !classes.contains(&0), "{classes:?}");
}

#[test]
fn the_operator_emits_every_frame_with_pose_and_labels() {
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::RgbdFrameView;
    use cellflow_api::{InitContext, Operator, Params, SourceState};

    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("small.yaml");
    std::fs::write(&file, SMALL).unwrap();
    let spec = SimCamera::spec();
    let params: Params = spec.default_params().with("scene", file.to_str().unwrap()).with("frames", 3i64);
    let mut camera = SimCamera::new(&params, &InitContext::new("camera")).unwrap();
    let mut rec = RecordingEmitter::default();
    let mut polls = 0;
    while camera.poll_source(&mut rec.outputs(&spec)).unwrap() == SourceState::Continue {
        polls += 1;
        assert!(polls < 10);
    }
    assert_eq!(rec.sent.len(), 3);
    let scene = small();
    let poses = scene.path.poses(3);
    for (i, (_, msg)) in rec.sent.iter().enumerate() {
        let frame = RgbdFrameView::parse(msg).unwrap();
        assert_eq!((frame.index, frame.intrinsics.width), (i as u64, 80));
        let pose = frame.world_from_camera.unwrap();
        assert!((pose.translation.vector - poses[i].translation.vector).norm() < 1e-9);
        assert!(frame.labels.unwrap().label16().unwrap().iter().all(|&l| l > 0));
    }
    // A scene that does not parse is refused when the graph is built, naming the file.
    std::fs::write(&file, "classes: [a]\ncamera: {}\n").unwrap();
    let err = SimCamera::new(&params, &InitContext::new("camera")).err().unwrap();
    assert!(err.to_string().contains("small.yaml"), "{err}");
}

#[test]
fn the_bundled_sequence_is_what_the_generator_writes() {
    // graphs/data/cell_small = `sim_to_tum graphs/scenes/cell.yaml … --frames 100 --size 160x120`
    // (the command is in its README.md).
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../graphs");
    let mut scene = Scene::load(&root.join("scenes/cell.yaml")).unwrap().with_image_size(160, 120);
    scene.frames = 100;
    let sequence =
        cellflow_formats::tum::TumSequence::open(&root.join("data/cell_small"), &Default::default()).unwrap();
    assert_eq!(sequence.len(), 100);
    let poses = scene.trajectory();
    for i in [0, 57, 99] {
        let frame = scene.frame(i, &poses[i]);
        let images = cellflow_formats::tum::TumSequence::read_images(&sequence.frames()[i], Some((160, 120))).unwrap();
        assert!(images.depth == frame.depth, "frame {i}: depth differs; regenerate graphs/data/cell_small");
        assert!(images.colour == frame.colour, "frame {i}: colour differs");
        assert_eq!(images.labels.as_deref(), Some(&frame.labels[..]), "frame {i}: labels differ");
    }
}

#[test]
fn instances_and_parts_name_the_hit_and_default_off() {
    let scene = small();
    let pose = scene.trajectory()[0];
    let exact = scene.render_exact(&pose);
    let frame = scene.frame(0, &pose);
    for i in 0..frame.instances.len() {
        assert_eq!(frame.instances[i] as u32, exact.objects[i] + 1);
        let part = frame.parts[i] as usize - 1;
        assert_eq!(scene.parts[part].object as u32, exact.objects[i], "pixel {i}: the part is of the object");
    }
    // The operator emits them only when asked.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("small.yaml");
    std::fs::write(&path, SMALL).unwrap();
    let spec = SimCamera::spec();
    for (instances, outputs) in [(false, 1), (true, 4)] {
        let params = spec.default_params().with("scene", path.to_str().unwrap()).with("ground_truth", instances);
        let mut op = SimCamera::new(&params, &cellflow_api::InitContext::new("cam")).unwrap();
        let mut rec = cellflow_api::harness::RecordingEmitter::default();
        op.poll_source(&mut rec.outputs(&spec)).unwrap();
        assert_eq!(rec.sent.len(), outputs);
        if instances {
            // `classes` carries the class per pixel, as the RGB-D frame's labels do.
            let classes = spec.outputs.iter().position(|p| p.name == "classes").unwrap();
            let (_, msg) = rec.sent.iter().find(|(port, _)| *port == classes).expect("classes sent");
            let view = cellflow_api::schemas::ImageView::parse(msg).unwrap();
            assert_eq!(view.image.label16().unwrap(), frame.labels.as_slice());
        }
    }
}

#[test]
fn the_top_down_view_sees_the_whole_floor_and_named_viewpoints_are_checked() {
    let scene = small();
    let pose = scene.viewpoint(TOP_DOWN).unwrap();
    // Straight down, image up = world +y.
    assert!((pose.rotation * Vector3::z() + Vector3::z()).norm() < 1e-12);
    assert!((pose.rotation * Vector3::y() + Vector3::y()).norm() < 1e-12);
    let exact = scene.render_exact(&pose);
    let k = scene.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let floor = scene.objects.iter().position(|o| o.name == "floor").unwrap() as u32;
    // The image corners are floor or walls; the chairs are seen from above.
    let centre_depth = exact.depth[(h / 2) * w + w / 2];
    assert!((centre_depth - pose.translation.vector.z).abs() < 1e-9, "the centre sees the floor at z = 0");
    assert!(exact.objects.contains(&floor));
    for name in ["chair_a", "chair_b"] {
        let o = scene.objects.iter().position(|o| o.name == name).unwrap() as u32;
        assert!(exact.objects.contains(&o), "{name} is in the top-down view");
    }
    assert!(scene.viewpoint("nowhere").is_none());
    let with_view = SMALL.replace(
        "  frames: 4\n",
        "  frames: 4\n  viewpoints:\n    arm: { position: [1.2, 1.4, 1.0], look_at: [1.2, 2.2, 0.25] }\n",
    );
    let scene = Scene::parse(&with_view, Path::new("v.yaml")).unwrap();
    let arm = scene.viewpoint("arm").unwrap();
    assert!((arm.translation.vector - Vector3::new(1.2, 1.4, 1.0)).norm() < 1e-12);
    let vertical = SMALL.replace(
        "  frames: 4\n",
        "  frames: 4\n  viewpoints:\n    down: { position: [1.0, 1.0, 2.0], look_at: [1.0, 1.0, 0.0] }\n",
    );
    let err = Scene::parse(&vertical, Path::new("v.yaml")).unwrap_err().to_string();
    assert!(err.contains("camera.viewpoints.down"), "{err}");
    let fixed = vertical.replace("look_at: [1.0, 1.0, 0.0] }", "look_at: [1.0, 1.0, 0.0], up: [0.0, 1.0, 0.0] }");
    assert!(Scene::parse(&fixed, Path::new("v.yaml")).unwrap().viewpoint("down").is_some());
}
