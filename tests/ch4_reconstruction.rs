//! `graphs/ch4_reconstruction.yaml` end to end, through the real registry and graph files:
//!
//! - on the bundled noisy sequence (`graphs/data/cell_small`) with ESTIMATED poses
//!   (`recon/fragments`, first pose anchored to the ground truth): ATE RMSE of `trajectory.txt`
//!   against `groundtruth.txt` (no alignment: the anchor puts both in one frame) and Chamfer
//!   accuracy / completeness against the true scene (`scene_mesh.ply`'s surfaces, evaluated
//!   exactly from `graphs/scenes/cell.yaml`) within stated bounds — a prefix in the default
//!   (debug) run, the whole sequence at the graph's 3/512 m voxels under `--ignored`, against
//!   README.md's own figures (ATE, Chamfer, all objects found), also on the `cellflow` binary's
//!   output folder when `.ci/run` names it;
//! - with ground-truth poses (`tests/graphs/ok/ch4_ground_truth_poses.yaml`) on a small cell
//!   this test writes: every output file is there (no trajectory: the poses are the sequence's), the mesh lies within millimetres of the true
//!   surfaces, objects.json names the scene's objects inside their true boxes (the two chairs
//!   as two instances) and the obstacle map's free cells are free; and Chamfer <= 3 mm on clean
//!   frames at 3/512 m voxels (`--ignored`).

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use cellflow_camera::sim::{Scene, Solid};
use cellflow_cli::builtin_registry;
use cellflow_engine::executor::{Executor, Outcome, RunReport};
use cellflow_engine::loader::{GraphSource, load_graph};
use cellflow_engine::overrides::Override;
use cellflow_tests::repo_root;
use nalgebra::{Point3, Vector3};

/// Coarser than the graph's 3/512 m so the debug-build test takes seconds, not minutes.
const VOXEL: f64 = 0.015;

fn main_graph() -> std::path::PathBuf {
    repo_root().join("graphs/ch4_reconstruction.yaml")
}

fn ground_truth_graph() -> std::path::PathBuf {
    repo_root().join("tests/graphs/ok/ch4_ground_truth_poses.yaml")
}

/// The scene the bundled sequence was written from (its README.md has the command).
fn bundled_scene() -> Scene {
    let mut scene = Scene::load(&repo_root().join("graphs/scenes/cell.yaml")).unwrap().with_image_size(160, 120);
    scene.frames = 100;
    scene
}

/// TUM trajectory lines: (time stamp in ns, position).
fn read_positions(path: &Path) -> Vec<(u64, Vector3<f64>)> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let fields: Vec<&str> = l.split_whitespace().collect();
            assert_eq!(fields.len(), 8, "{}: not a TUM pose line: {l}", path.display());
            let stamp = cellflow_formats::tum::parse_stamp(fields[0]).expect("time stamp");
            let xyz: Vec<f64> = fields[1..4].iter().map(|v| v.parse().unwrap()).collect();
            (stamp, Vector3::new(xyz[0], xyz[1], xyz[2]))
        })
        .collect()
}

/// ATE RMSE (m) of `estimated` against `truth`, pairing time stamps within 1 ms, without
/// alignment; and how many poses were paired.
fn ate_rmse(estimated: &Path, truth: &Path) -> (f64, usize) {
    let truth = read_positions(truth);
    let mut squared = 0.0;
    let mut paired = 0;
    for (stamp, p) in read_positions(estimated) {
        let (_, q) = truth.iter().min_by_key(|(t, _)| t.abs_diff(stamp)).expect("ground truth");
        let nearest = truth.iter().map(|(t, _)| t.abs_diff(stamp)).min().unwrap();
        assert!(nearest < 1_000_000, "no ground truth within 1 ms of {stamp}");
        squared += (p - q).norm_squared();
        paired += 1;
    }
    ((squared / paired.max(1) as f64).sqrt(), paired)
}

/// Bounds = measured plus margin (2026-12-13, release build; ATE and accuracy also checked with
/// Open3D against scene_mesh.ply). Prefix (5 frames, 1.5 cm voxels, odometry chain): ATE
/// 0.46 mm, accuracy 4.1 mm, completeness 6.4 mm. Whole sequence (100 frames, 3/512 m voxels,
/// loop closures): ATE 4.1 mm, accuracy 3.0 mm, completeness 3.1 mm, with odometry on all 99
/// pairs (before the constant-velocity guess and the reverse-direction rescue 4 pairs failed
/// and the loop closures bridged them: ATE 4.3 mm, max 7.3 mm, accuracy 3.1 mm, completeness
/// 3.2 mm — the closures already did most of the work, hence the small gain).
const PREFIX_BOUNDS: EstimateBounds = EstimateBounds { frames: 5, ate: 0.003, accuracy: 0.007, completeness: 0.010 };
const FULL_BOUNDS: EstimateBounds = EstimateBounds { frames: 100, ate: 0.008, accuracy: 0.005, completeness: 0.006 };

fn run(graph: &Path, overrides: &[String]) -> RunReport {
    let registry = builtin_registry();
    let overrides: Vec<Override> = overrides.iter().map(|o| Override::parse(o).unwrap()).collect();
    let graph = load_graph(&GraphSource::read(graph).unwrap(), &registry, &overrides)
        .unwrap_or_else(|d| panic!("graph does not check: {d:?}"));
    let report = Executor::new(&graph, &registry).start().expect("graph starts").wait();
    assert!(matches!(report.outcome, Outcome::Completed), "{:?}", report.outcome);
    report
}

/// Vertices hashed into cubes of `cell` m, for nearest-neighbour queries within one cell.
struct PointGrid {
    cell: f64,
    cells: HashMap<[i64; 3], Vec<Point3<f64>>>,
}

impl PointGrid {
    fn new(points: &[Point3<f64>], cell: f64) -> PointGrid {
        let mut cells: HashMap<[i64; 3], Vec<Point3<f64>>> = HashMap::new();
        for p in points {
            cells.entry(Self::key(p, cell)).or_default().push(*p);
        }
        PointGrid { cell, cells }
    }

    fn key(p: &Point3<f64>, cell: f64) -> [i64; 3] {
        [p.x, p.y, p.z].map(|c| (c / cell).floor() as i64)
    }

    /// Distance to the nearest point, capped at `cell`.
    fn nearest(&self, p: &Point3<f64>) -> f64 {
        let k = Self::key(p, self.cell);
        let mut best = self.cell;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(points) = self.cells.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                        for q in points {
                            best = best.min((p - q).norm());
                        }
                    }
                }
            }
        }
        best
    }
}

/// The mesh's vertices, its mean accuracy (every `stride`-th vertex's distance to the exact
/// scene) and mean completeness (the true surface each of the first `frames` frames sees nearer
/// than `depth_max`, every 4th pixel, against the nearest mesh vertex, capped at 5 cm), in metres.
fn chamfer_terms(
    scene: &Scene,
    frames: usize,
    out: &Path,
    stride: usize,
    depth_max: f64,
) -> (Vec<Point3<f64>>, f64, f64) {
    // Accuracy: every mesh vertex against the exact scene.
    let ply = std::fs::File::open(out.join("mesh.ply")).unwrap();
    let mesh = cellflow_formats::ply::read_ply(std::io::BufReader::new(ply)).unwrap();
    let vertices: Vec<Point3<f64>> =
        mesh.xyz.iter().map(|v| Point3::new(v[0] as f64, v[1] as f64, v[2] as f64)).collect();
    assert!(vertices.len() > 10_000, "{} vertices", vertices.len());
    assert!(mesh.label.is_some(), "the mesh carries class labels");
    let accuracy: Vec<f64> = vertices.iter().step_by(stride).map(|p| scene.surface_distance(p)).collect();
    let mean_accuracy = accuracy.iter().sum::<f64>() / accuracy.len() as f64;

    let grid = PointGrid::new(&vertices, 0.05);
    let k = scene.intrinsics;
    let mut completeness = Vec::new();
    for pose in scene.trajectory().into_iter().take(frames) {
        let exact = scene.render_exact(&pose);
        for v in (0..k.height as usize).step_by(4) {
            for u in (0..k.width as usize).step_by(4) {
                let z = exact.depth[v * k.width as usize + u];
                if !(0.3..depth_max).contains(&z) {
                    continue;
                }
                let cam = Vector3::new((u as f64 - k.cx) / k.fx * z, (v as f64 - k.cy) / k.fy * z, z);
                completeness.push(grid.nearest(&(pose * Point3::from(cam))));
            }
        }
    }
    let mean_completeness = completeness.iter().sum::<f64>() / completeness.len() as f64;
    (vertices, mean_accuracy, mean_completeness)
}

/// What objects.json says of the scene's objects.
struct ObjectsFound {
    /// True objects with an instance of their class whose centre is inside their box.
    found: usize,
    /// Instances whose centre is inside no true box of their class (wrong labels).
    spurious: usize,
    /// Instances listed.
    listed: usize,
}

/// The scene's objects with the class each is labelled with.
const SCENE_OBJECTS: [(&str, &[&str]); 6] = [
    ("workstation", &["workstation"]),
    ("shelf", &["shelf"]),
    ("cabinet", &["cabinet"]),
    ("table", &["table"]),
    ("agv", &["agv"]),
    ("chair", &["chair_1", "chair_2"]),
];

/// Reads objects.json against the scene: every true object must have an instance of its class
/// with its centre inside its true box (5 cm margin in x and y), the two chairs two instances
/// (one in each chair's box), and nothing of the floor or walls. With `exact` (ground-truth
/// labels) there is nothing else: one instance per object.
fn check_objects(scene: &Scene, out: &Path, exact: bool) -> ObjectsFound {
    let objects: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("objects.json")).unwrap()).unwrap();
    let objects = objects["objects"].as_array().unwrap();
    let inside = |o: &serde_json::Value, name: &str| {
        let truth = scene.objects.iter().find(|t| t.name == name).unwrap();
        let c = &o["centre"];
        (0..2).all(|i| {
            let x = c[i].as_f64().unwrap();
            x > truth.min[i] - 0.05 && x < truth.max[i] + 0.05
        })
    };
    let mut found = 0;
    for (class, names) in SCENE_OBJECTS {
        let of_class: Vec<&serde_json::Value> = objects.iter().filter(|o| o["class"] == class).collect();
        if exact {
            assert_eq!(of_class.len(), names.len(), "{class}: {of_class:?}");
        }
        for name in names {
            assert!(
                of_class.iter().any(|o| inside(o, name)),
                "{name}: no {class} instance inside its box: {of_class:?}"
            );
            found += 1;
        }
    }
    assert!(objects.iter().all(|o| o["class"] != "floor" && o["class"] != "wall"));
    let spurious = objects
        .iter()
        .filter(|o| {
            !SCENE_OBJECTS.iter().any(|(class, names)| o["class"] == *class && names.iter().any(|name| inside(o, name)))
        })
        .count();
    ObjectsFound { found, spurious, listed: objects.len() }
}

#[test]
fn ch4_with_ground_truth_poses_maps_a_simulated_cell() {
    let scene = Scene::load(&repo_root().join("graphs/scenes/cell.yaml")).unwrap().with_image_size(160, 120);
    let mut scene = scene;
    scene.frames = 8;
    let data = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    scene.write_sequence(data.path()).unwrap();

    let started = Instant::now();
    run(
        &ground_truth_graph(),
        &[
            format!("camera.path={}", data.path().display()),
            format!("save.dir={}", out.path().display()),
            format!("tsdf.voxel={VOXEL}"),
            "tsdf.depth_max=2.5".into(),
        ],
    );
    let seconds = started.elapsed().as_secs_f64();
    for file in ["mesh.ply", "objects.json", "obstacle_map.pgm", "obstacle_map.yaml"] {
        assert!(out.path().join(file).is_file(), "{file} missing");
    }

    let (vertices, mean_accuracy, mean_completeness) = chamfer_terms(&scene, 8, out.path(), 7, 2.4);
    let chamfer = 0.5 * (mean_accuracy + mean_completeness);
    eprintln!(
        "ch4 at {VOXEL} m voxels, {} vertices, {seconds:.1} s: accuracy {:.2} mm, completeness {:.2} mm, Chamfer {:.2} mm",
        vertices.len(),
        mean_accuracy * 1e3,
        mean_completeness * 1e3,
        chamfer * 1e3
    );
    assert!(mean_accuracy < 0.006, "accuracy {mean_accuracy} m");
    assert!(mean_completeness < 0.011, "completeness {mean_completeness} m");

    check_objects(&scene, out.path(), true);

    // The obstacle map: map_server files, the cabinet's footprint occupied, and every free
    // cell a place where the robot (0.6 m, the graph's default) fits in the true scene.
    let yaml = std::fs::read_to_string(out.path().join("obstacle_map.yaml")).unwrap();
    assert!(yaml.contains("image: obstacle_map.pgm") && yaml.contains("resolution: 0.05"), "{yaml}");
    let pgm = std::fs::read(out.path().join("obstacle_map.pgm")).unwrap();
    let header: Vec<&[u8]> = pgm.splitn(5, |&b| b == b'\n').collect();
    let size = std::str::from_utf8(header[2]).unwrap();
    let (w, h): (usize, usize) = {
        let mut it = size.split(' ').map(|s| s.parse().unwrap());
        (it.next().unwrap(), it.next().unwrap())
    };
    let pixels = &pgm[pgm.len() - w * h..];
    let origin: Vec<f64> = yaml
        .lines()
        .find_map(|l| l.strip_prefix("origin: ["))
        .unwrap()
        .trim_end_matches(']')
        .split(',')
        .map(|s| s.trim().parse().unwrap())
        .collect();
    let at = |x: f64, y: f64| {
        let (col, row) = (((x - origin[0]) / 0.05) as usize, ((y - origin[1]) / 0.05) as usize);
        pixels[(h - 1 - row) * w + col]
    };
    assert_eq!(at(4.8, 4.6), 0, "cabinet occupied");
    let floor = scene.classes.iter().position(|c| c == "floor").unwrap() as u16 + 1;
    let clearance = |x: f64, y: f64| {
        scene
            .parts
            .iter()
            .filter(|part| scene.objects[part.object].label != floor)
            .filter(|part| {
                let (lo, hi) = part.solid.bounds();
                hi[2] >= 0.05 && lo[2] <= 1.5
            })
            .map(|part| match part.solid {
                Solid::Box { min, max } => {
                    let dx = (min[0] - x).max(x - max[0]).max(0.0);
                    let dy = (min[1] - y).max(y - max[1]).max(0.0);
                    (dx * dx + dy * dy).sqrt()
                }
                Solid::Cylinder { centre, radius, .. } => {
                    (((x - centre[0]).powi(2) + (y - centre[1]).powi(2)).sqrt() - radius).max(0.0)
                }
            })
            .fold(f64::INFINITY, f64::min)
    };
    let mut free = 0;
    for row in 0..h {
        for col in 0..w {
            if pixels[(h - 1 - row) * w + col] != 254 {
                continue;
            }
            free += 1;
            let (x, y) = (origin[0] + (col as f64 + 0.5) * 0.05, origin[1] + (row as f64 + 0.5) * 0.05);
            // Radius less a cell and a half (discretisation of the grid and of the mesh).
            assert!(
                clearance(x, y) > 0.3 - 0.075,
                "free cell at ({x:.2}, {y:.2}) is {:.2} m from an obstacle",
                clearance(x, y)
            );
        }
    }
    assert!(free > 200, "only {free} free cells");
}

/// Estimated poses on the bundled noisy sequence, measured; bounds = what was measured plus
/// margin (see `main_job_meets_the_readme_numbers`).
struct EstimateBounds {
    frames: usize,
    ate: f64,
    accuracy: f64,
    completeness: f64,
}

/// What the estimate in `out` measures against the bundled sequence: (ATE RMSE, accuracy,
/// completeness) in metres, checked against `bounds`.
fn check_estimate_in(out: &Path, bounds: &EstimateBounds, stride: usize, what: &str) -> (f64, f64, f64) {
    let scene = bundled_scene();
    let data = repo_root().join("graphs/data/cell_small");
    let (ate, paired) = ate_rmse(&out.join("trajectory.txt"), &data.join("groundtruth.txt"));
    assert_eq!(paired, bounds.frames, "trajectory.txt has a pose per frame");
    let (vertices, accuracy, completeness) = chamfer_terms(&scene, bounds.frames, out, stride, 2.9);
    eprintln!(
        "{what}, {} frames, {} vertices: ATE RMSE {:.2} mm, accuracy {:.2} mm, completeness {:.2} mm, Chamfer {:.2} mm",
        bounds.frames,
        vertices.len(),
        ate * 1e3,
        accuracy * 1e3,
        completeness * 1e3,
        0.5 * (accuracy + completeness) * 1e3
    );
    assert!(ate <= bounds.ate, "ATE RMSE {:.2} mm above {:.1} mm", ate * 1e3, bounds.ate * 1e3);
    assert!(accuracy <= bounds.accuracy, "accuracy {:.2} mm above {:.1} mm", accuracy * 1e3, bounds.accuracy * 1e3);
    assert!(
        completeness <= bounds.completeness,
        "completeness {:.2} mm above {:.1} mm",
        completeness * 1e3,
        bounds.completeness * 1e3
    );
    (ate, accuracy, completeness)
}

fn check_estimated_poses(overrides: &[String], bounds: &EstimateBounds, stride: usize) {
    let out = tempfile::tempdir().unwrap();
    let mut all = vec![format!("save.dir={}", out.path().display())];
    all.extend_from_slice(overrides);
    let started = Instant::now();
    run(&main_graph(), &all);
    let what = format!("estimated poses ({:.1} s)", started.elapsed().as_secs_f64());
    check_estimate_in(out.path(), bounds, stride, &what);
}

/// What README.md says of the main job on the bundled cell ("ATE 4.1 mm, Chamfer ≈ 3.0 mm, all
/// 7 objects found"), read from README.md itself so that the claim and its test cannot drift.
struct ReadmeClaims {
    ate_mm: f64,
    chamfer_mm: f64,
    objects: usize,
    /// Instances with wrong labels the README owns up to (LSeg's, in the main job).
    spurious: usize,
}

fn readme_claims() -> ReadmeClaims {
    let text = std::fs::read_to_string(repo_root().join("README.md")).unwrap();
    let text = text.split_whitespace().collect::<Vec<_>>().join(" ");
    let claim = text.split("On the bundled cell: ").nth(1).expect("README.md states the main job's numbers");
    let number_after = |prefix: &str, suffix: &str| -> f64 {
        let rest = claim.split(prefix).nth(1).unwrap_or_else(|| panic!("README.md: no `{prefix}` in `{claim}`"));
        let value = rest.split(suffix).next().unwrap();
        value.trim().parse().unwrap_or_else(|e| panic!("README.md: `{prefix}{value}{suffix}`: {e}"))
    };
    ReadmeClaims {
        ate_mm: number_after("ATE ", " mm"),
        chamfer_mm: number_after("Chamfer ≈ ", " mm"),
        objects: number_after("all ", " objects found") as usize,
        spurious: number_after("plus ", " spurious") as usize,
    }
}

/// How far a measurement may lie from README's figure (it rounds to 0.1 mm; the runs differ a
/// little between machines: rayon's reductions sum in another order). Two-sided: a README figure
/// that the code no longer reaches, or beats by far, is out of date either way.
const README_TOLERANCE_MM: f64 = 0.5;

/// The main job as README.md gives it (`graphs/ch4_reconstruction.yaml` as shipped, whole
/// sequence, 3/512 m voxels) meets README's numbers: ATE, Chamfer and the object count. With
/// `CELLFLOW_MAIN_JOB_OUT=DIR` it checks the folder the `cellflow` binary wrote (what `.ci/run`
/// does after running the main job); otherwise it runs the graph here:
/// `cargo test --release -p cellflow-tests --test ch4_reconstruction -- --ignored --nocapture`.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "the whole sequence at 3/512 m voxels: minutes in a debug build; CI runs it optimised (--include-ignored)"
)]
fn main_job_meets_the_readme_numbers() {
    let claims = readme_claims();
    let here = tempfile::tempdir().unwrap();
    let (out, what) = match std::env::var_os("CELLFLOW_MAIN_JOB_OUT") {
        Some(dir) => (std::path::PathBuf::from(dir), "the main job's output (CELLFLOW_MAIN_JOB_OUT)".to_string()),
        None => {
            let started = Instant::now();
            run(&main_graph(), &[format!("save.dir={}", here.path().display())]);
            (here.path().to_path_buf(), format!("the main job, run here ({:.1} s)", started.elapsed().as_secs_f64()))
        }
    };
    let (ate, accuracy, completeness) = check_estimate_in(&out, &FULL_BOUNDS, 1, &what);
    let (ate_mm, chamfer_mm) = (ate * 1e3, 0.5 * (accuracy + completeness) * 1e3);
    assert!(
        (ate_mm - claims.ate_mm).abs() <= README_TOLERANCE_MM,
        "ATE {ate_mm:.2} mm; README.md says {} mm",
        claims.ate_mm
    );
    assert!(
        (chamfer_mm - claims.chamfer_mm).abs() <= README_TOLERANCE_MM,
        "Chamfer {chamfer_mm:.2} mm; README.md says {} mm",
        claims.chamfer_mm
    );
    let objects = check_objects(&bundled_scene(), &out, false);
    assert_eq!(
        objects.found, claims.objects,
        "objects.json finds {}; README.md says all {} found",
        objects.found, claims.objects
    );
    assert!(
        objects.spurious <= claims.spurious,
        "objects.json lists {} instances, {} of them spurious; README.md says {}",
        objects.listed,
        objects.spurious,
        claims.spurious
    );
}

/// The shipped graph on the first frames of the bundled sequence, sized for a debug build:
/// coarse voxels and no keyframe loop closures (their FPFH + RANSAC fallback takes minutes
/// unoptimised), so the poses are the fragments' odometry chain through the pose graph.
#[test]
fn estimated_poses_on_a_prefix_of_the_bundled_cell() {
    let frames = PREFIX_BOUNDS.frames;
    check_estimated_poses(
        &[
            format!("camera.max_frames={frames}"),
            "fragments.keyframe_interval=1000".into(),
            format!("tsdf.voxel={VOXEL}"),
        ],
        &PREFIX_BOUNDS,
        7,
    );
}

/// The cell without sensor noise (the clean-sequence check: ground-truth poses,
/// 3/512 m voxels, 20 frames at 320x240 this test writes): `--ignored` as above.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "full-resolution run: minutes in a debug build; CI runs it optimised (--include-ignored)"
)]
fn clean_cell_at_open3d_voxels() {
    let mut scene = Scene::load(&repo_root().join("graphs/scenes/cell.yaml")).unwrap().with_image_size(320, 240);
    scene.frames = 20;
    scene.noise = scene.noise.clean();
    let (data, out) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    scene.write_sequence(data.path()).unwrap();
    run(
        &ground_truth_graph(),
        &[format!("camera.path={}", data.path().display()), format!("save.dir={}", out.path().display())],
    );
    let (vertices, accuracy, completeness) = chamfer_terms(&scene, 20, out.path(), 1, 2.9);
    eprintln!(
        "clean cell at 3/512 m: {} vertices: accuracy {:.2} mm, completeness {:.2} mm, Chamfer {:.2} mm",
        vertices.len(),
        accuracy * 1e3,
        completeness * 1e3,
        0.5 * (accuracy + completeness) * 1e3
    );
    assert!(0.5 * (accuracy + completeness) < 0.003);
}

/// Copies the first `frames` frames of the bundled sequence (lists, images, ground truth,
/// intrinsics) into `dir`; returns their colour and depth files.
fn copy_bundled_prefix(dir: &Path, frames: usize) -> Vec<(std::path::PathBuf, std::path::PathBuf)> {
    let from = repo_root().join("graphs/data/cell_small");
    for file in ["groundtruth.txt", "intrinsics.json", "classes.txt"] {
        std::fs::copy(from.join(file), dir.join(file)).unwrap();
    }
    let mut pairs = Vec::new();
    let mut associations = String::new();
    for folder in ["rgb", "depth", "labels"] {
        std::fs::create_dir_all(dir.join(folder)).unwrap();
    }
    let text = std::fs::read_to_string(from.join("associations.txt")).unwrap();
    for line in text.lines().filter(|l| !l.starts_with('#')).take(frames) {
        let fields: Vec<&str> = line.split_whitespace().collect();
        let (rgb, depth) = (fields[1], fields[3]);
        for file in [rgb, depth, &rgb.replacen("rgb/", "labels/", 1)] {
            std::fs::copy(from.join(file), dir.join(file)).unwrap();
        }
        associations.push_str(line);
        associations.push('\n');
        pairs.push((dir.join(rgb), dir.join(depth)));
    }
    std::fs::write(dir.join("associations.txt"), &associations).unwrap();
    let list = |column: usize| -> String {
        associations
            .lines()
            .map(|l| {
                let f: Vec<&str> = l.split_whitespace().collect();
                format!("{} {}\n", f[column], f[column + 1])
            })
            .collect()
    };
    std::fs::write(dir.join("rgb.txt"), list(0)).unwrap();
    std::fs::write(dir.join("depth.txt"), list(2)).unwrap();
    pairs
}

/// Bad input through the shipped graph (estimated poses): a corrupt colour file, a depth PNG of
/// 8 bits, an all-zero depth frame. Each unreadable frame is reported by the camera naming its
/// file and skipped; the all-zero frame reaches the fragments, whose odometry fails on it
/// (reported in fragments_report.json; it keeps the previous pose, so trajectory.txt has a pose
/// for each of the four frames), and the TSDF, which integrates nothing from it; the run
/// completes with a map.
#[test]
fn bad_frames_are_skipped_or_marked_never_a_panic() {
    use cellflow_formats::png as png_codec;
    let (data, out) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let files = copy_bundled_prefix(data.path(), 6);
    std::fs::write(&files[1].0, b"not a PNG at all").unwrap();
    png_codec::write_mono8(&files[3].1, 160, 120, &[100; 160 * 120]).unwrap();
    png_codec::write_gray16(&files[4].1, 160, 120, &[0; 160 * 120]).unwrap();
    let report = run(
        &main_graph(),
        &[
            format!("camera.path={}", data.path().display()),
            format!("save.dir={}", out.path().display()),
            format!("tsdf.voxel={VOXEL}"),
            // No loop closures: this is about the frames, and RANSAC is slow unoptimised.
            "fragments.keyframe_interval=1000".into(),
        ],
    );
    let camera = report.node("camera").unwrap();
    assert_eq!(camera.errors, 2, "{camera:?}");
    assert_eq!(camera.messages_out, 4, "{camera:?}");
    let last = camera.last_error.as_deref().unwrap();
    assert!(last.contains("frame 3 skipped") && last.contains(&files[3].1.display().to_string()), "{last}");
    let tsdf = report.node("tsdf").unwrap();
    assert_eq!((tsdf.errors, tsdf.messages_in), (0, 12), "four frames, their poses and label images: {tsdf:?}");
    let trajectory = std::fs::read_to_string(out.path().join("trajectory.txt")).unwrap();
    assert_eq!(trajectory.lines().filter(|l| !l.starts_with('#')).count(), 4, "{trajectory}");
    let fragments: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("fragments_report.json")).unwrap()).unwrap();
    let failures = &fragments["fragments"][0]["odometry_failures"];
    assert!(failures.as_array().unwrap().contains(&serde_json::json!(4)), "frame 4 has no depth: {fragments}");
    assert!(out.path().join("mesh.ply").is_file());
    // A frame file that is missing altogether: the sequence is refused before anything is
    // replayed, naming the file.
    std::fs::remove_file(&files[2].0).unwrap();
    let registry = builtin_registry();
    let overrides = [Override::parse(&format!("camera.path={}", data.path().display())).unwrap()];
    let graph = load_graph(&GraphSource::read(&main_graph()).unwrap(), &registry, &overrides).unwrap();
    let err = Executor::new(&graph, &registry).start().err().expect("a missing frame file is refused").to_string();
    assert!(err.contains(&files[2].0.file_name().unwrap().to_string_lossy().to_string()), "{err}");
}
