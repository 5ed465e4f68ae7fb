//! A graph run end to end: `camera/replay` on a TUM RGB-D sequence this test writes, through
//! `debug/print`, to `io/write-files`; what lands on disk is compared with what was written
//! (pixel-equal colour, depth and labels; equal poses and time stamps).

use std::path::Path;
use std::sync::{Arc, Mutex};

use cellflow_camera::sim::Scene;
use cellflow_cli::builtin_registry;
use cellflow_engine::executor::{Event, Executor, Outcome, RunReport};
use cellflow_engine::loader::{GraphSource, load_graph};
use cellflow_engine::overrides::Override;
use cellflow_formats::png::{read_gray16, read_rgb8};
use cellflow_formats::tum::{TumFrameData, TumOptions, TumSequence, TumWriter, parse_stamp};
use cellflow_tests::repo_root;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

/// Loads and runs a graph to its end, collecting the log lines of every node.
fn run_graph(source: &GraphSource, overrides: &[Override]) -> (RunReport, Vec<(String, String)>) {
    let registry = builtin_registry();
    let graph = load_graph(source, &registry, overrides).unwrap_or_else(|d| panic!("graph does not check: {d:?}"));
    let logs = Arc::new(Mutex::new(Vec::new()));
    let sink = logs.clone();
    let running = Executor::new(&graph, &registry)
        .on_event(move |event| {
            if let Event::Log { node, text, .. } = event {
                sink.lock().unwrap().push((node.clone(), text.clone()));
            }
        })
        .start()
        .expect("graph starts");
    let report = running.wait();
    let logs = logs.lock().unwrap().clone();
    (report, logs)
}

/// Parses `poses.txt` lines written by `io/write-files`: `t tx ty tz qx qy qz qw`.
fn read_trajectory(path: &Path) -> Vec<(u64, Isometry3<f64>)> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .map(|line| {
            let fields: Vec<&str> = line.split_whitespace().collect();
            assert_eq!(fields.len(), 8, "{line}");
            let v: Vec<f64> = fields[1..].iter().map(|f| f.parse().unwrap()).collect();
            let rotation = UnitQuaternion::from_quaternion(Quaternion::new(v[6], v[3], v[4], v[5]));
            (parse_stamp(fields[0]).unwrap(), Isometry3::from_parts(Translation3::new(v[0], v[1], v[2]), rotation))
        })
        .collect()
}

/// Checks that `out` (a `sequence`-layout folder of RgbdFrames) holds exactly `sequence`.
fn assert_written_equals(out: &Path, sequence: &TumSequence) {
    let frames = sequence.frames();
    for (i, frame) in frames.iter().enumerate() {
        let input = TumSequence::read_images(frame, None).unwrap();
        let name = format!("{i:06}.png");
        let colour = read_rgb8(&out.join("colour").join(&name)).unwrap();
        assert_eq!((colour.width, colour.height), (input.width, input.height));
        assert!(colour.pixels == input.colour, "frame {i}: colour differs");
        let depth = read_gray16(&out.join("depth").join(&name), false).unwrap();
        assert!(depth.pixels == input.depth, "frame {i}: depth differs");
        let labels = read_gray16(&out.join("labels").join(&name), false).unwrap();
        assert!(Some(labels.pixels) == input.labels, "frame {i}: labels differ");
    }
    assert!(!out.join("colour").join(format!("{:06}.png", frames.len())).exists(), "no extra frames");

    let trajectory = read_trajectory(&out.join("poses.txt"));
    assert_eq!(trajectory.len(), frames.len());
    for ((stamp, pose), frame) in trajectory.iter().zip(frames) {
        assert_eq!(*stamp, frame.rgb_stamp_ns, "a frame's time stamp is its colour image's");
        let truth = frame.world_from_camera.expect("the sequence has ground truth");
        assert!((pose.translation.vector - truth.translation.vector).norm() < 1e-12);
        assert!(pose.rotation.angle_to(&truth.rotation) < 1e-9);
    }
}

#[test]
fn replay_through_print_to_files_reproduces_the_sequence() {
    let dir = tempfile::tempdir().unwrap();
    // No associations.txt: the replay must pair colour and depth (3 ms apart) by time stamp.
    write_unassociated_sequence(&dir.path().join("seq"), 6);
    assert!(!dir.path().join("seq/associations.txt").exists());

    let graph = dir.path().join("graph.yaml");
    std::fs::write(
        &graph,
        "graph: replay-to-files\n\
         nodes:\n\
         \x20 camera:\n\
         \x20   op: camera/replay\n\
         \x20   params: { path: seq }\n\
         \x20 print:\n\
         \x20   op: debug/print\n\
         \x20   inputs: { in: camera.rgbd }\n\
         \x20 save:\n\
         \x20   op: io/write-files\n\
         \x20   inputs: { frames: print.out }\n\
         \x20   params: { dir: out }\n",
    )
    .unwrap();
    let (report, logs) = run_graph(&GraphSource::read(&graph).unwrap(), &[]);
    assert_eq!(report.outcome, Outcome::Completed, "{report:?}");
    for node in ["camera", "print", "save"] {
        assert_eq!(report.node(node).unwrap().errors, 0, "{node}: {report:?}");
    }
    assert_eq!(report.node("camera").unwrap().messages_out, 6);
    assert_eq!(report.node("save").unwrap().messages_in, 6);

    let printed: Vec<&String> = logs.iter().filter(|(node, _)| node == "print").map(|(_, text)| text).collect();
    assert_eq!(printed.len(), 6, "{logs:?}");
    assert!(printed[0].contains("cellflow/RgbdFrame") && printed[0].contains("frame #0"), "{}", printed[0]);

    // Relative paths in the graph were resolved against the graph file's folder.
    let sequence = TumSequence::open(&dir.path().join("seq"), &TumOptions::default()).unwrap();
    assert_eq!(sequence.len(), 6);
    assert_written_equals(&dir.path().join("out/frames"), &sequence);
}

#[test]
fn bundled_sample_graph_replays_the_bundled_sequence() {
    let out = tempfile::tempdir().unwrap();
    let source = GraphSource::read(repo_root().join("graphs/sample_replay.yaml")).unwrap();
    let overrides = [
        Override::parse("camera.fps=0").unwrap(),
        Override::parse(&format!("save.dir={}", out.path().display())).unwrap(),
    ];
    let (report, _) = run_graph(&source, &overrides);
    assert_eq!(report.outcome, Outcome::Completed, "{report:?}");
    let sequence = TumSequence::open(&repo_root().join("graphs/data/tum_tiny"), &TumOptions::default()).unwrap();
    assert_eq!(sequence.len(), 10);
    assert_written_equals(&out.path().join("rgbd"), &sequence);
}

/// `frames` views of the bundled tiny scene at 64×48, written without `associations.txt` and
/// with each depth image 3 ms after its colour image, as a real RGB-D camera stamps them.
fn write_unassociated_sequence(root: &Path, frames: usize) {
    let scene = Scene::load(&repo_root().join("graphs/scenes/tiny.yaml")).unwrap().with_image_size(64, 48);
    let mut writer = TumWriter::create(root).unwrap().without_associations();
    writer.write_intrinsics(&scene.intrinsics).unwrap();
    for (i, pose) in scene.trajectory().iter().take(frames).enumerate() {
        let frame = scene.frame(i, pose);
        writer
            .write_frame(&TumFrameData {
                rgb_stamp_ns: frame.timestamp_ns,
                depth_stamp_ns: frame.timestamp_ns + 3_000_000,
                width: 64,
                height: 48,
                colour: &frame.colour,
                depth: &frame.depth,
                labels: Some(&frame.labels),
                world_from_camera: Some(frame.world_from_camera),
            })
            .unwrap();
    }
    writer.finish().unwrap();
}

/// The committed sample is what `sim_to_tum graphs/scenes/tiny.yaml OUT --clean` writes:
/// regenerating it gives the same files, byte for byte.
#[test]
fn bundled_sample_is_what_its_generator_writes() {
    let dir = tempfile::tempdir().unwrap();
    let mut scene = Scene::load(&repo_root().join("graphs/scenes/tiny.yaml")).unwrap();
    scene.noise = scene.noise.clean();
    scene.write_sequence(dir.path()).unwrap();
    let bundled = repo_root().join("graphs/data/tum_tiny");
    let mut compared = 0;
    for sub in ["", "rgb", "depth", "labels"] {
        for entry in std::fs::read_dir(dir.path().join(sub)).unwrap() {
            let path = entry.unwrap().path();
            if path.is_file() {
                let relative = path.strip_prefix(dir.path()).unwrap();
                let committed = std::fs::read(bundled.join(relative))
                    .unwrap_or_else(|e| panic!("{}: {e}", bundled.join(relative).display()));
                assert!(committed == std::fs::read(&path).unwrap(), "{} differs", relative.display());
                compared += 1;
            }
        }
    }
    assert_eq!(compared, 8 + 3 * 10, "4 lists, intrinsics, classes, objects and mesh; 10 frames of 3 images");
}
