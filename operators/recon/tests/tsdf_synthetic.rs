//! The TSDF and mesher against scenes of known geometry, rendered by `camera::sim` from known poses.

mod common;

use std::sync::LazyLock;

use cellflow_recon::{LabelPalette, Mesh, NO_LABEL, Tsdf, TsdfOptions};
use cellflow_test_support::table_top::{self, CYLINDER, SMALL_CAMERA, table_top};
use cellflow_test_support::{Solid, TestScene, Texture, look_at, orbit};
use common::{VertexGrid, observation, vertex};
use nalgebra::{Isometry3, Point3, Vector3};

/// Voxel edge and truncation of these tests (m): coarse enough for debug-build tests, fine
/// enough against the 200×150 test camera's pixel footprint (≈ 6 mm at 1 m).
const VOXEL: f64 = 0.015;
const TRUNCATION: f64 = 0.045;
const DEPTH_MAX: f64 = 1.6;

fn volume() -> Tsdf {
    TsdfOptions::new().voxel_size(VOXEL).truncation(TRUNCATION).depth_range(0.1, DEPTH_MAX).build().unwrap()
}

/// The table-top scene seen from 12 cameras on a circle, integrated with labels once for all tests.
struct Fixture {
    scene: TestScene,
    poses: Vec<Isometry3<f64>>,
    tsdf: Tsdf,
    mesh: Mesh,
}

static TABLE_TOP: LazyLock<Fixture> = LazyLock::new(|| {
    let scene = table_top();
    let poses = orbit(Point3::new(1.2, 0.15, 0.15), 0.8, 12);
    let mut tsdf = volume();
    integrate_all(&mut tsdf, &scene, &poses, true);
    let mesh = tsdf.extract_mesh();
    Fixture { scene, poses, tsdf, mesh }
});

fn integrate_all(tsdf: &mut Tsdf, scene: &TestScene, poses: &[Isometry3<f64>], labels: bool) {
    for pose in poses {
        let frame = scene.render(pose);
        tsdf.integrate(&observation(&frame, labels)).unwrap();
    }
}

fn floor() -> TestScene {
    table_top::floor(SMALL_CAMERA)
}

fn floor_poses() -> Vec<Isometry3<f64>> {
    [(0.0, 0.0), (0.15, 0.05), (-0.1, 0.1), (0.05, -0.15)]
        .iter()
        .map(|&(dx, dy)| look_at(Point3::new(dx - 0.3, dy, 1.0), Point3::new(dx, dy + 0.01, 0.0)))
        .collect()
}

#[test]
fn voxel_values_near_a_plane_match_its_signed_distance() {
    let scene = floor();
    let mut tsdf = volume();
    integrate_all(&mut tsdf, &scene, &floor_poses(), false);
    let mut checked = 0;
    let mut worst: f64 = 0.0;
    for (index, voxel) in tsdf.voxels() {
        let centre = tsdf.voxel_centre(index);
        let truth = scene.signed_distance(&centre);
        if voxel.weight >= 2 && truth.abs() <= VOXEL {
            let measured = voxel.tsdf as f64 * TRUNCATION;
            worst = worst.max((measured - truth).abs());
            checked += 1;
        }
    }
    eprintln!("plane: worst |tsdf·τ − sd| = {:.2} mm over {checked} voxels", worst * 1000.0);
    assert!(checked > 1000, "only {checked} voxels near the plane");
    // The SDF is measured along rays up to ~40° off the normal, so it overestimates by
    // 1/cos θ − 1 ≤ 0.3 of the distance; plus half a pixel of depth slope.
    assert!(worst <= 0.5 * VOXEL, "worst |tsdf·τ − sd| = {worst} m over {checked} voxels");
}

#[test]
fn voxel_values_at_a_curved_surface_match_its_signed_distance() {
    // The cylinder alone, from three cameras within 20° of each other, level with its middle.
    let Solid::Cylinder { centre: [cx, cy], z: [z0, z1], .. } = CYLINDER else { unreachable!() };
    let axis_centre = Point3::new(cx, cy, (z0 + z1) / 2.0);
    let scene = TestScene::new(SMALL_CAMERA).object("cylinder", 10, [200, 40, 40], Texture::Noise, &[CYLINDER]);
    let poses: Vec<Isometry3<f64>> = [-20f64, 0.0, 20.0]
        .iter()
        .map(|a| {
            let a = a.to_radians() + std::f64::consts::PI;
            let eye = axis_centre + Vector3::new(0.8 * a.cos(), 0.8 * a.sin(), 0.15);
            look_at(eye, axis_centre)
        })
        .collect();
    let mut tsdf = volume();
    integrate_all(&mut tsdf, &scene, &poses, false);
    let (mut checked, mut worst) = (0, 0.0f64);
    for (index, voxel) in tsdf.voxels() {
        let centre = tsdf.voxel_centre(index);
        let truth = scene.signed_distance(&centre);
        // The curved side only, clear of the caps' edges by the truncation band.
        if voxel.weight < 3 || truth.abs() > 0.5 * VOXEL || centre.z < z0 + TRUNCATION || centre.z > z1 - TRUNCATION {
            continue;
        }
        // The SDF is measured along rays: only where every camera that sees the voxel looks at
        // the surface within 50° of its normal is it close to the Euclidean distance. Cameras
        // behind the cylinder (cos < −0.5) see its front more than τ before the voxel.
        let normal = Vector3::new(centre.x - cx, centre.y - cy, 0.0).normalize();
        let frontal = poses.iter().all(|pose| {
            let to_camera = (Point3::from(pose.translation.vector) - centre).normalize();
            let in_view = {
                let p = pose.inverse() * centre;
                let (u, v) =
                    (p.x / p.z * SMALL_CAMERA.fx + SMALL_CAMERA.cx, p.y / p.z * SMALL_CAMERA.fy + SMALL_CAMERA.cy);
                p.z > 0.0 && u > -1.0 && v > -1.0 && u < SMALL_CAMERA.width as f64 && v < SMALL_CAMERA.height as f64
            };
            let cos = to_camera.dot(&normal);
            !in_view || cos > 50f64.to_radians().cos() || cos < -0.5
        });
        if frontal {
            worst = worst.max((voxel.tsdf as f64 * TRUNCATION - truth).abs());
            checked += 1;
        }
    }
    eprintln!("cylinder: worst |tsdf·τ − sd| = {:.2} mm over {checked} voxels", worst * 1000.0);
    assert!(checked > 50, "only {checked} voxels at the cylinder");
    assert!(worst <= 0.5 * VOXEL, "worst |tsdf·τ − sd| = {worst} m over {checked} voxels");
}

#[test]
fn mesh_lies_on_the_surface_and_covers_what_the_cameras_saw() {
    let Fixture { scene, poses, mesh, .. } = &*TABLE_TOP;
    assert!(mesh.triangle_count() > 10_000, "{} triangles", mesh.triangle_count());

    // Accuracy: mesh → analytic surface.
    let mut errors: Vec<f64> = mesh.vertices.iter().map(|v| scene.signed_distance(&vertex(v)).abs()).collect();
    errors.sort_by(f64::total_cmp);
    let accuracy_mm = 1000.0 * errors.iter().sum::<f64>() / errors.len() as f64;
    let p99_mm = 1000.0 * errors[errors.len() * 99 / 100];
    let worst_mm = 1000.0 * errors[errors.len() - 1];

    // Completeness: observed surface points (off the image borders) → nearest mesh vertex.
    let grid = VertexGrid::new(mesh, VOXEL);
    let points: Vec<Point3<f64>> =
        poses.iter().flat_map(|p| scene.render(p).surface_points(3, 6, DEPTH_MAX - TRUNCATION)).collect();
    let gaps: Vec<f64> = points.iter().map(|p| grid.distance(p)).collect();
    let covered = gaps.iter().filter(|&&d| d <= VOXEL).count() as f64 / gaps.len() as f64;
    let completeness_mm = 1000.0 * gaps.iter().map(|d| d.min(VOXEL)).sum::<f64>() / gaps.len() as f64;
    eprintln!(
        "voxel {} mm: accuracy mean {accuracy_mm:.2} mm, p99 {p99_mm:.2}, worst {worst_mm:.2}; \
         completeness mean {completeness_mm:.2} mm, {:.2}% within a voxel",
        VOXEL * 1000.0,
        100.0 * covered
    );
    let voxel_mm = VOXEL * 1000.0;
    assert!(accuracy_mm < 0.1 * voxel_mm, "mean vertex error {accuracy_mm} mm");
    // The cylinder's two rims and the cube's edges are rounded by the TSDF: measured 7.50 mm
    // (half a voxel; 5.55 mm when the curved object was a sphere, which has no rim).
    assert!(p99_mm < 0.6 * voxel_mm, "99th percentile vertex error {p99_mm} mm");
    // Sharp box edges are rounded by up to a voxel, as in any TSDF.
    assert!(worst_mm < voxel_mm, "worst vertex error {worst_mm} mm");
    assert!(covered > 0.99, "{:.2}% of observed points within a voxel of the mesh", 100.0 * covered);
    assert!(completeness_mm < 0.5 * voxel_mm, "mean gap {completeness_mm} mm");
}

#[test]
fn labels_are_voted_not_blended() {
    let Fixture { scene, mesh, .. } = &*TABLE_TOP;
    let labels = mesh.labels.as_ref().expect("a labelled volume gives a labelled mesh");
    let classes: Vec<u16> = scene.objects().iter().map(|o| o.label).collect();
    let (mut checked, mut wrong) = (0, 0);
    for (v, &label) in mesh.vertices.iter().zip(labels) {
        assert!(classes.contains(&label), "vertex label {label} is no class of the scene");
        let p = vertex(v);
        let (nearest, d) = scene.nearest_object(&p);
        let others_far = (0..classes.len()).all(|i| i == nearest || scene.object_distance(i, &p).abs() > 2.0 * VOXEL);
        if d < 0.5 * VOXEL && others_far {
            checked += 1;
            wrong += (label != scene.objects()[nearest].label) as usize;
        }
    }
    assert!(checked > 1000, "only {checked} vertices clear of object contacts");
    assert_eq!(wrong, 0, "{wrong} of {checked} vertices have another object's label");

    // Eq. 4.9: palette colours per winning class, never a mix.
    let palette = LabelPalette::from_colours(scene.objects().iter().map(|o| (o.label, o.colour)));
    let mut coloured = (*mesh).clone();
    coloured.apply_palette(&palette);
    for (colour, &label) in coloured.colours.iter().zip(labels) {
        assert_ne!(label, NO_LABEL);
        assert_eq!(*colour, palette.colour(label));
    }
}

#[test]
fn a_labelled_volume_stays_within_16_bytes_per_voxel() {
    let tsdf = &TABLE_TOP.tsdf;
    let bytes = tsdf.bytes_per_voxel();
    assert!(tsdf.block_count() > 100);
    // 9 B of geometry and colour per voxel, 6 B of votes in blocks that saw labels, headers.
    assert!(bytes > 9.0 && bytes <= 16.0, "{bytes} B per voxel");
}
