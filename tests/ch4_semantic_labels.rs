//! The chapter 4 map's semantic labels from RGB (`vision/lseg`, the main job) against the same
//! map with the simulator's ground-truth labels (`tests/graphs/ok/ch4_ground_truth_labels.yaml`):
//! per-vertex label accuracy of each mesh against the true scene (the class of the nearest
//! true surface, vertices within 2 cm of one), and every object of the bundled cell found with
//! its centre inside its true box. Real ONNX Runtime and the committed model; a missing runtime
//! fails (`.ci/install-inference.sh`).
//!
//! Both are `--ignored` (a 10-frame prefix at 1.5 cm voxels, about 8 minutes in a debug build;
//! the whole sequence at the graph's 3/512 m voxels): `cargo test --release -p cellflow-tests
//! --test ch4_semantic_labels -- --ignored --nocapture` prints both accuracies. CI runs the
//! LSeg main job itself in release.

use std::path::Path;
use std::time::Instant;

use cellflow_camera::sim::Scene;
use cellflow_cli::builtin_registry;
use cellflow_engine::executor::{Executor, Outcome};
use cellflow_engine::loader::{GraphSource, load_graph};
use cellflow_engine::overrides::Override;
use cellflow_tests::repo_root;
use nalgebra::Point3;

fn run(graph: &Path, overrides: &[String]) -> f64 {
    let registry = builtin_registry();
    let overrides: Vec<Override> = overrides.iter().map(|o| Override::parse(o).unwrap()).collect();
    let graph = load_graph(&GraphSource::read(graph).unwrap(), &registry, &overrides)
        .unwrap_or_else(|d| panic!("graph does not check: {d:?}"));
    let started = Instant::now();
    let report = Executor::new(&graph, &registry).start().expect("graph starts").wait();
    assert!(matches!(report.outcome, Outcome::Completed), "{:?}", report.outcome);
    started.elapsed().as_secs_f64()
}

/// (per-vertex accuracy over vertices within 2 cm of a true surface, vertices counted, share of
/// labelled vertices).
fn vertex_accuracy(scene: &Scene, out: &Path) -> (f64, usize, f64) {
    let ply = std::fs::File::open(out.join("mesh.ply")).unwrap();
    let mesh = cellflow_formats::ply::read_ply(std::io::BufReader::new(ply)).unwrap();
    let labels = mesh.label.expect("the mesh carries class labels");
    let (mut right, mut counted, mut labelled) = (0usize, 0usize, 0usize);
    for (v, &label) in mesh.xyz.iter().zip(&labels).step_by(3) {
        let p = Point3::new(v[0] as f64, v[1] as f64, v[2] as f64);
        let nearest = scene
            .parts
            .iter()
            .map(|part| (part.solid.surface_distance(&p), scene.objects[part.object].label))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .unwrap();
        if nearest.0 > 0.02 {
            continue;
        }
        counted += 1;
        labelled += (label != 0) as usize;
        right += (label == nearest.1) as usize;
    }
    (right as f64 / counted as f64, counted, labelled as f64 / counted as f64)
}

/// Every object of the cell found, its centre inside its true box (5 cm margin in x, y).
fn objects_found(scene: &Scene, out: &Path) -> Result<(), String> {
    let objects: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("objects.json")).unwrap()).unwrap();
    let objects = objects["objects"].as_array().unwrap();
    let inside = |o: &serde_json::Value, name: &str| {
        let truth = scene.objects.iter().find(|t| t.name == name).unwrap();
        (0..2).all(|i| {
            let x = o["centre"][i].as_f64().unwrap();
            x > truth.min[i] - 0.05 && x < truth.max[i] + 0.05
        })
    };
    for (class, names) in [
        ("workstation", &["workstation"][..]),
        ("shelf", &["shelf"]),
        ("cabinet", &["cabinet"]),
        ("table", &["table"]),
        ("agv", &["agv"]),
        ("chair", &["chair_1", "chair_2"]),
    ] {
        let found: Vec<&serde_json::Value> = objects.iter().filter(|o| o["class"] == class).collect();
        for name in names {
            if !found.iter().any(|o| inside(o, name)) {
                return Err(format!("{name}: no {class} inside its box among {found:?}"));
            }
        }
    }
    Ok(())
}

fn compare(frames: usize, voxel: f64) -> [(f64, usize, f64, f64, Result<(), String>); 2] {
    let scene = Scene::load(&repo_root().join("graphs/scenes/cell.yaml")).unwrap().with_image_size(160, 120);
    let graphs = [
        repo_root().join("graphs/ch4_reconstruction.yaml"),
        repo_root().join("tests/graphs/ok/ch4_ground_truth_labels.yaml"),
    ];
    graphs.map(|graph| {
        let out = tempfile::tempdir().unwrap();
        let overrides = vec![
            format!("camera.max_frames={frames}"),
            format!("tsdf.voxel={voxel}"),
            format!("save.dir={}", out.path().display()),
        ];
        let seconds = run(&graph, &overrides);
        let (accuracy, counted, labelled) = vertex_accuracy(&scene, out.path());
        eprintln!(
            "{}: {frames} frames, voxel {voxel} m, {seconds:.1} s: per-vertex label accuracy {:.4} over {counted} vertices ({:.1} % labelled)",
            graph.file_name().unwrap().to_string_lossy(),
            accuracy,
            labelled * 100.0
        );
        (accuracy, counted, labelled, seconds, objects_found(&scene, out.path()))
    })
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "about 8 minutes in a debug build: run in release (the main job in CI runs LSeg end to end)"
)]
fn lseg_labels_the_map_of_a_prefix_nearly_as_well_as_the_ground_truth() {
    let [lseg, truth] = compare(10, 0.015);
    assert!(truth.0 > 0.95, "ground-truth labels: {:.4}", truth.0);
    assert!(lseg.0 > 0.80, "LSeg labels: per-vertex accuracy {:.4} (ground truth {:.4})", lseg.0, truth.0);
}

#[test]
#[cfg_attr(debug_assertions, ignore = "the whole sequence at 3/512 m voxels: run in release")]
fn lseg_labels_the_whole_map_and_every_object_is_found() {
    let [lseg, truth] = compare(100, 0.005859375);
    eprintln!("end to end: LSeg {:.1} s, ground-truth labels {:.1} s", lseg.3, truth.3);
    truth.4.clone().unwrap();
    lseg.4.clone().unwrap_or_else(|e| panic!("with LSeg labels: {e}"));
    assert!(lseg.0 > 0.85, "LSeg labels: per-vertex accuracy {:.4} (ground truth {:.4})", lseg.0, truth.0);
}
