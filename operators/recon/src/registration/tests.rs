//! Registration against known transforms.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::test_clouds::{room_cloud, view_cloud};
use super::*;

/// Translation (m) and rotation (degrees) of `a⁻¹ b`.
fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.translation.vector.norm(), d.rotation.angle().to_degrees())
}

fn small_motion() -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(0.03, -0.01, 0.02), UnitQuaternion::from_euler_angles(0.01, 0.03, -0.01))
}

#[test]
fn point_to_plane_icp_recovers_an_exact_copy() {
    let target = room_cloud(0.05);
    let truth = small_motion();
    // source = truth⁻¹ · target, so target_from_source = truth.
    let source = target.transformed(&truth.inverse());
    let result = point_to_plane_icp(&source, &target, &Isometry3::identity(), &IcpOptions::default()).unwrap();
    let (dt, dr) = pose_error(&truth, &result.target_from_source);
    assert!(dt < 1e-6 && dr < 1e-4, "{dt} m, {dr}°: {result:?}");
    assert!(result.fitness > 0.999 && result.inlier_rmse < 1e-6, "{result:?}");
}

#[test]
fn point_to_plane_icp_aligns_two_views() {
    let (world_from_a, world_from_b) = (Isometry3::identity(), small_motion());
    let (target, source) = (view_cloud(&world_from_a, 0.04), view_cloud(&world_from_b, 0.04));
    let truth = world_from_a.inverse() * world_from_b;
    let result = point_to_plane_icp(&source, &target, &Isometry3::identity(), &IcpOptions::default()).unwrap();
    let (dt, dr) = pose_error(&truth, &result.target_from_source);
    eprintln!("point-to-plane, two views: {:.2} mm, {:.3}°, {result:?}", dt * 1e3, dr);
    assert!(dt < 0.003 && dr < 0.2, "{dt} m, {dr}°: {result:?}");
    assert!(result.fitness > 0.8, "{result:?}");
}

/// A 1 m × 1 m textured plane at z = 2, 2 cm spacing, normals −z: geometry alone cannot see a
/// motion within the plane.
fn textured_plane() -> PointSet {
    let mut set = PointSet::default();
    for i in 0..50 {
        for j in 0..50 {
            let (x, y) = (-0.5 + 0.02 * i as f64, -0.5 + 0.02 * j as f64);
            set.points.push(Point3::new(x, y, 2.0));
            set.normals.push(-Vector3::z());
            let c = 0.5 + 0.25 * (x * 9.0).sin() + 0.2 * (y * 7.0 + x * 3.0).cos();
            set.colours.push([c as f32; 3]);
        }
    }
    set
}

#[test]
fn coloured_icp_recovers_a_slide_along_a_plane_that_geometry_cannot_see() {
    let target = textured_plane();
    let truth =
        Isometry3::from_parts(Translation3::new(0.02, -0.015, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, 0.02));
    let source = target.transformed(&truth.inverse());
    let options = ColouredIcpOptions { gradient_radius: 0.05, ..ColouredIcpOptions::default() };
    let coloured = coloured_icp(&source, &target, &Isometry3::identity(), &options).unwrap();
    let (dt, dr) = pose_error(&truth, &coloured.target_from_source);
    eprintln!("coloured ICP on a plane: {:.3} mm, {:.4}°", dt * 1e3, dr);
    assert!(dt < 1e-3 && dr < 0.1, "{dt} m, {dr}°: {coloured:?}");
    // Point-to-plane stays where it started in the plane (its system is singular there).
    let geometric = point_to_plane_icp(&source, &target, &Isometry3::identity(), &IcpOptions::default()).unwrap();
    assert!(pose_error(&truth, &geometric.target_from_source).0 > 0.015, "{geometric:?}");
}

#[test]
fn coloured_icp_aligns_two_views() {
    let (world_from_a, world_from_b) = (Isometry3::identity(), small_motion());
    let (target, source) = (view_cloud(&world_from_a, 0.04), view_cloud(&world_from_b, 0.04));
    let truth = world_from_a.inverse() * world_from_b;
    let options = ColouredIcpOptions { gradient_radius: 0.08, ..ColouredIcpOptions::default() };
    let result = coloured_icp(&source, &target, &Isometry3::identity(), &options).unwrap();
    let (dt, dr) = pose_error(&truth, &result.target_from_source);
    eprintln!("coloured ICP, two views: {:.2} mm, {:.3}°, {result:?}", dt * 1e3, dr);
    assert!(dt < 0.003 && dr < 0.2, "{dt} m, {dr}°: {result:?}");
}

#[test]
#[cfg_attr(debug_assertions, ignore = "100 000 RANSAC draws take ~30 s unoptimised; run with --release")]
fn fpfh_ransac_finds_a_large_motion_between_two_views_and_icp_finishes_it() {
    let voxel = DEFAULT_VOXEL;
    let world_from_a = Isometry3::identity();
    let world_from_b =
        Isometry3::from_parts(Translation3::new(0.15, 0.0, 0.05), UnitQuaternion::from_euler_angles(0.0, 0.15, 0.0));
    // The second view, then thrown far away: no initial guess is any good.
    let far =
        Isometry3::from_parts(Translation3::new(0.5, -0.3, 0.4), UnitQuaternion::from_euler_angles(0.2, 0.6, -0.3));
    let target = view_cloud(&world_from_a, voxel);
    let source = view_cloud(&world_from_b, voxel).transformed(&far);
    let truth = world_from_a.inverse() * world_from_b * far.inverse();
    let (fs, ft) = (fpfh(&source, 5.0 * voxel, 100).unwrap(), fpfh(&target, 5.0 * voxel, 100).unwrap());
    let coarse = ransac_global_registration(&source, &target, &fs, &ft, &RansacOptions::default()).unwrap();
    let (dt, dr) = pose_error(&truth, &coarse.target_from_source);
    eprintln!(
        "RANSAC: {:.1} mm, {:.2}°, {} hypotheses, fitness {:.3}",
        dt * 1e3,
        dr,
        coarse.iterations,
        coarse.fitness
    );
    // Coarse: within two voxels; ICP does the rest.
    assert!(dt < 2.0 * voxel && dr < 3.0, "{dt} m, {dr}°: {coarse:?}");
    let fine = point_to_plane_icp(&source, &target, &coarse.target_from_source, &IcpOptions::default()).unwrap();
    let (dt, dr) = pose_error(&truth, &fine.target_from_source);
    eprintln!("RANSAC + ICP: {:.2} mm, {:.3}°, fitness {:.3}", dt * 1e3, dr, fine.fitness);
    assert!(dt < 0.01 && dr < 0.5, "{dt} m, {dr}°: {fine:?}");
}

#[test]
fn information_matrix_is_symmetric_and_full_rank_for_a_room() {
    let cloud = room_cloud(0.05);
    let info = information_matrix(&cloud, &cloud, 0.07, &Isometry3::identity()).unwrap();
    assert!((info - info.transpose()).norm() < 1e-9);
    assert_eq!(info[(3, 3)], cloud.len() as f64, "every point its own correspondence");
    assert!(info.symmetric_eigenvalues().min() > 1.0);
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let cloud = room_cloud(0.05);
    let empty = PointSet::default();
    let id = Isometry3::identity();
    assert_eq!(
        point_to_plane_icp(&empty, &cloud, &id, &IcpOptions::default()),
        Err(RegistrationError::Empty { cloud: "source" })
    );
    let bare = PointSet { points: cloud.points.clone(), ..PointSet::default() };
    assert_eq!(
        point_to_plane_icp(&cloud, &bare, &id, &IcpOptions::default()),
        Err(RegistrationError::Missing { cloud: "target", what: "normals" })
    );
    assert!(matches!(
        coloured_icp(&bare, &cloud, &id, &ColouredIcpOptions::default()),
        Err(RegistrationError::Missing { cloud: "source", what: "colours" })
    ));
    let options = IcpOptions { max_correspondence_distance: -1.0, ..IcpOptions::default() };
    assert!(matches!(point_to_plane_icp(&cloud, &cloud, &id, &options), Err(RegistrationError::BadOption { .. })));
    let f = fpfh(&cloud, 0.12, 20).unwrap();
    let wrong = Fpfh { histograms: f.histograms[..3].to_vec() };
    assert!(matches!(
        ransac_global_registration(&cloud, &cloud, &wrong, &f, &RansacOptions::default()),
        Err(RegistrationError::BadOption { name: "features", .. })
    ));
}

/// Run with `cargo test --release -p cellflow-recon registration_timing -- --ignored --nocapture`.
#[test]
#[ignore = "timing, for docs/benchmarks.md"]
fn registration_timing_640x480_at_5cm() {
    use crate::test_views::{camera, render};
    let cloud_of = |pose: &Isometry3<f64>| {
        let view = render(camera(640, 480), pose);
        let start = std::time::Instant::now();
        let full = PointSet::from_observation(&view.observation(), 0.3, 3.0).unwrap();
        let mut cloud = full.voxel_down_sample(DEFAULT_VOXEL);
        cloud.estimate_normals(2.0 * DEFAULT_VOXEL, 30, &Point3::origin());
        (cloud, start.elapsed(), full.len())
    };
    let (target, prep, full) = cloud_of(&Isometry3::identity());
    let (source, _, _) = cloud_of(&small_motion());
    let time = |f: &mut dyn FnMut()| {
        let start = std::time::Instant::now();
        f();
        start.elapsed()
    };
    let id = Isometry3::identity();
    let p2p = time(&mut || {
        std::hint::black_box(point_to_plane_icp(&source, &target, &id, &IcpOptions::default()).unwrap());
    });
    let col = time(&mut || {
        std::hint::black_box(coloured_icp(&source, &target, &id, &ColouredIcpOptions::default()).unwrap());
    });
    let mut features = None;
    let feat = time(&mut || features = Some((fpfh(&source, 0.25, 100).unwrap(), fpfh(&target, 0.25, 100).unwrap())));
    let (fs, ft) = features.unwrap();
    let ran = time(&mut || {
        std::hint::black_box(
            ransac_global_registration(&source, &target, &fs, &ft, &RansacOptions::default()).unwrap(),
        );
    });
    eprintln!(
        "{full} points -> {} at 5 cm: prepare {prep:?}; p2p ICP {p2p:?}; coloured ICP {col:?}; FPFH x2 {feat:?}; RANSAC {ran:?}",
        target.len()
    );
}
