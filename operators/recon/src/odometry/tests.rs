//! Odometry against the exact ground truth of the procedural scene of `cellflow-camera`.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use super::*;
use crate::test_views::{DEPTH_SCALE, View, camera, render, render_noisy, sweep};

fn frame(view: &View) -> OdometryFrame {
    OdometryFrame::new(&view.observation(), &OdometryOptions::default()).expect("valid frame")
}

/// Translation (m) and rotation (degrees) of `a⁻¹ b`.
fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.translation.vector.norm(), d.rotation.angle().to_degrees())
}

#[test]
fn recovers_a_known_motion_within_a_millimetre_and_a_tenth_of_a_degree() {
    let k = camera(320, 240);
    let world_from_a = Isometry3::from_parts(Translation3::new(-0.05, 0.0, 0.0), UnitQuaternion::identity());
    // 3 cm sideways, 1 cm forward, 1.5° of yaw and 0.5° of pitch: a fast 30 Hz hand-held step.
    let world_from_b = Isometry3::from_parts(
        Translation3::new(-0.02, 0.005, 0.01),
        UnitQuaternion::from_euler_angles(0.5f64.to_radians(), 1.5f64.to_radians(), 0.0),
    );
    let (a, b) = (render(k, &world_from_a), render(k, &world_from_b));
    let truth = world_from_a.inverse() * world_from_b;
    let result = estimate_motion(&frame(&b), &frame(&a), &Isometry3::identity(), &OdometryOptions::default())
        .expect("same cameras");
    assert!(result.is_success(), "{result:?}");
    let (dt, dr) = pose_error(&truth, &result.target_from_source);
    eprintln!("known motion: {:.4} mm, {:.5} deg, {result:?}", dt * 1e3, dr);
    assert!(dt < 1e-3 && dr < 0.1, "error {:.3} mm, {:.4}°: {result:?}", dt * 1e3, dr);
    assert!(result.fitness > 0.8 && result.converged, "{result:?}");
    assert!(result.depth_rmse < 0.005, "{result:?}");
}

#[test]
fn a_noisy_sequence_stays_within_a_centimetre_of_ground_truth() {
    let k = camera(160, 120);
    let truth = sweep(10);
    let options = OdometryOptions::default();
    let mut world_from_camera = truth[0];
    let mut previous: Option<OdometryFrame> = None;
    let mut squared = 0.0;
    let mut worst_rotation: f64 = 0.0;
    for (i, pose) in truth.iter().enumerate() {
        let view = render_noisy(k, pose, 7, i as u64);
        let current = frame(&view);
        if let Some(target) = &previous {
            let result = estimate_motion(&current, target, &Isometry3::identity(), &options).expect("same cameras");
            assert!(result.is_success(), "{result:?}");
            world_from_camera *= result.target_from_source;
        }
        let (dt, dr) = pose_error(pose, &world_from_camera);
        squared += dt * dt;
        worst_rotation = worst_rotation.max(dr);
        previous = Some(current);
    }
    // ATE RMSE without alignment (the first estimate starts at the ground truth).
    let ate = (squared / truth.len() as f64).sqrt();
    eprintln!("noisy sweep: ATE {:.3} mm, worst rotation {worst_rotation:.4} deg", ate * 1e3);
    assert!(ate < 0.01 && worst_rotation < 0.5, "ATE {:.2} mm, worst rotation {worst_rotation:.3}°", ate * 1e3);
}

#[test]
fn a_blank_wall_is_reported_as_degenerate_not_as_a_motion() {
    let k = camera(160, 120);
    let n = (k.width * k.height) as usize;
    // A fronto-parallel, uniformly grey wall 2 m away: only z, pitch and yaw are observable.
    let wall = View { intrinsics: k, colour: vec![[128; 3]; n], depth: vec![(2.0 * DEPTH_SCALE) as u16; n] };
    let guess = Isometry3::translation(0.0, 0.0, 0.0);
    let result = estimate_motion(&frame(&wall), &frame(&wall), &guess, &OdometryOptions::default()).unwrap();
    eprintln!("blank wall: {result:?}");
    assert!(matches!(result.failure, Some(OdometryFailure::Degenerate { .. })), "{result:?}");
    assert_eq!(result.target_from_source, guess, "a failure returns the initial guess");
}

#[test]
fn an_all_zero_depth_frame_is_reported_as_no_depth() {
    let good = render(camera(160, 120), &Isometry3::identity());
    let mut empty = good.clone();
    empty.depth.iter_mut().for_each(|d| *d = 0);
    let options = OdometryOptions::default();
    let result = estimate_motion(&frame(&empty), &frame(&good), &Isometry3::identity(), &options).unwrap();
    assert_eq!(result.failure, Some(OdometryFailure::NoDepth { frame: "source" }));
    let result = estimate_motion(&frame(&good), &frame(&empty), &Isometry3::identity(), &options).unwrap();
    assert_eq!(result.failure, Some(OdometryFailure::NoDepth { frame: "target" }));
}

#[test]
fn frames_of_different_sizes_are_an_error() {
    let a = render(camera(160, 120), &Isometry3::identity());
    let b = render(camera(320, 240), &Isometry3::identity());
    let err = estimate_motion(&frame(&a), &frame(&b), &Isometry3::identity(), &OdometryOptions::default());
    assert!(matches!(err, Err(OdometryError::Mismatch { .. })), "{err:?}");
}

#[test]
fn bad_options_name_the_option() {
    let options = OdometryOptions { iterations: vec![], ..OdometryOptions::default() };
    assert_eq!(options.validate().unwrap_err().name, "iterations");
    let options = OdometryOptions { depth_max: 0.1, ..OdometryOptions::default() };
    assert_eq!(options.validate().unwrap_err().name, "depth_min/depth_max");
}

#[test]
fn a_tilted_textureless_plane_is_degenerate_too() {
    let k = camera(160, 120);
    let n = (k.width * k.height) as usize;
    // z = 2 + 0.3 x: one plane only pins three degrees of freedom, however it is tilted.
    let depth = (0..n)
        .map(|i| {
            let x = (i % k.width as usize) as f64 - k.cx;
            let z = 2.0 / (1.0 - 0.3 * x / k.fx);
            (z * DEPTH_SCALE).round() as u16
        })
        .collect();
    let plane = View { intrinsics: k, colour: vec![[90; 3]; n], depth };
    let result = estimate_motion(&frame(&plane), &frame(&plane), &Isometry3::identity(), &OdometryOptions::default());
    let result = result.unwrap();
    eprintln!("tilted plane: {result:?}");
    assert!(matches!(result.failure, Some(OdometryFailure::Degenerate { .. })), "{result:?}");
}

/// Run with `cargo test --release -p cellflow-recon odometry_timing -- --ignored --nocapture`.
#[test]
#[ignore = "timing, for docs/benchmarks.md"]
fn odometry_timing_640x480() {
    let k = camera(640, 480);
    let poses = sweep(11);
    let views: Vec<View> = poses.iter().map(|p| render(k, p)).collect();
    let options = OdometryOptions::default();
    let start = std::time::Instant::now();
    let frames: Vec<OdometryFrame> = views.iter().map(frame).collect();
    let prepare = start.elapsed() / frames.len() as u32;
    let start = std::time::Instant::now();
    let mut iterations = 0;
    for pair in frames.windows(2) {
        let result = estimate_motion(&pair[1], &pair[0], &Isometry3::identity(), &options).unwrap();
        assert!(result.is_success(), "{result:?}");
        iterations += result.iterations;
    }
    let per_pair = start.elapsed() / (frames.len() - 1) as u32;
    eprintln!("640x480: prepare {prepare:?}/frame, estimate {per_pair:?}/pair, {} iterations/pair", iterations / 10);
}

#[test]
fn both_directions_of_a_large_step_agree() {
    // 6.7 cm and 1.1° per frame, as the bundled 10-frame sample; 160×120.
    let k = camera(160, 120);
    let a =
        Isometry3::from_parts(Translation3::new(-0.3, 0.0, 0.0), UnitQuaternion::from_euler_angles(0.0, -0.087, 0.0));
    let b =
        Isometry3::from_parts(Translation3::new(-0.233, 0.0, 0.0), UnitQuaternion::from_euler_angles(0.0, -0.068, 0.0));
    let (fa, fb) = (frame(&render(k, &a)), frame(&render(k, &b)));
    let options = OdometryOptions::default();
    let b_to_a = estimate_motion(&fb, &fa, &Isometry3::identity(), &options).unwrap();
    let a_to_b = estimate_motion(&fa, &fb, &Isometry3::identity(), &options).unwrap();
    let truth = a.inverse() * b;
    let e1 = pose_error(&truth, &b_to_a.target_from_source);
    let e2 = pose_error(&truth, &a_to_b.target_from_source.inverse());
    eprintln!("newer->older {e1:?}, older->newer {e2:?}");
    assert!(e1.0 < 0.003 && e2.0 < 0.003, "{e1:?} {e2:?}");
}

/// The frames of a TUM-layout sequence: images, intrinsics and ground truth.
struct RecordedFrame {
    intrinsics: cellflow_schemas::Intrinsics,
    colour: Vec<[u8; 3]>,
    depth: Vec<u16>,
    world_from_camera: Isometry3<f64>,
}

impl RecordedFrame {
    fn odometry_frame(&self) -> OdometryFrame {
        let observation = crate::Observation {
            intrinsics: self.intrinsics,
            world_from_camera: Isometry3::identity(),
            depth: crate::DepthPixels::Units { pixels: &self.depth, units_per_metre: DEPTH_SCALE },
            colour: Some(crate::ColourPixels::Rgb8(&self.colour)),
            labels: None,
        };
        OdometryFrame::new(&observation, &OdometryOptions::default()).expect("valid frame")
    }
}

fn recorded_sequence(root: &std::path::Path) -> Vec<RecordedFrame> {
    recorded_frames(root, usize::MAX)
}

/// The first `count` frames of a TUM-layout sequence.
fn recorded_frames(root: &std::path::Path, count: usize) -> Vec<RecordedFrame> {
    use cellflow_formats::tum::{TumOptions, TumSequence};
    let sequence = TumSequence::open(root, &TumOptions::default()).expect("sequence opens");
    let intrinsics = cellflow_formats::intrinsics::read_intrinsics_json(&root.join("intrinsics.json")).unwrap();
    sequence
        .frames()
        .iter()
        .take(count)
        .map(|f| {
            let images = TumSequence::read_images(f, None).expect("images decode");
            RecordedFrame {
                intrinsics,
                colour: images.colour.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
                depth: images.depth,
                world_from_camera: f.world_from_camera.expect("ground truth"),
            }
        })
        .collect()
}

/// The ten-frame sliding-camera sequence (160×120, exact depth) that was the bundled sample
/// before the sample was rendered by `camera/sim`; kept because it reproduces the one-way
/// local minimum below.
fn repo_data(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../graphs/data").join(name)
}

fn slide_sequence() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/slide_sequence")
}

/// `older_from_newer` estimated both ways round: newer as source, and older as source inverted.
fn both_ways(older: &OdometryFrame, newer: &OdometryFrame, options: &OdometryOptions) -> [OdometryResult; 2] {
    let newer_to_older = estimate_motion(newer, older, &Isometry3::identity(), options).expect("same cameras");
    let older_to_newer = estimate_motion(older, newer, &Isometry3::identity(), options).expect("same cameras");
    [newer_to_older, older_to_newer]
}

#[test]
fn both_directions_agree_on_every_pair_of_the_slide_sequence() {
    let frames = recorded_sequence(&slide_sequence());
    let prepared: Vec<OdometryFrame> = frames.iter().map(RecordedFrame::odometry_frame).collect();
    let options = OdometryOptions::default();
    for i in 0..frames.len() - 1 {
        let truth = frames[i].world_from_camera.inverse() * frames[i + 1].world_from_camera;
        let [a, b] = both_ways(&prepared[i], &prepared[i + 1], &options);
        assert!(a.is_success() && b.is_success(), "pair {i}: {a:?} {b:?}");
        let (e1, e2) = (pose_error(&truth, &a.target_from_source), pose_error(&truth, &b.target_from_source.inverse()));
        let between = pose_error(&a.target_from_source, &b.target_from_source.inverse());
        eprintln!("slide pair {i}: newer->older {e1:?}, older->newer {e2:?}, between {between:?}");
        // 6.7 cm and 1.1° a frame on noisy 160×120 depth.
        assert!(e1.0 < 0.005 && e1.1 < 0.3 && e2.0 < 0.005 && e2.1 < 0.3, "pair {i}: {e1:?} {e2:?}");
        assert!(between.0 < 0.005 && between.1 < 0.5, "pair {i}: the directions disagree by {between:?}");
    }
}

/// The recorded failure: on the slide sequence's first pair, one-way Gauss–Newton from the older frame
/// converges to a wrong motion that passes the fitness check; the inverse check finds it.
#[test]
fn the_inverse_check_catches_the_one_way_local_minimum_of_the_slide_sequence() {
    let frames = recorded_sequence(&slide_sequence());
    let (older, newer) = (frames[0].odometry_frame(), frames[1].odometry_frame());
    let truth = frames[0].world_from_camera.inverse() * frames[1].world_from_camera;
    let one_way = OdometryOptions { check_inverse: false, ..OdometryOptions::default() };
    let wrong = estimate_motion(&older, &newer, &Isometry3::identity(), &one_way).unwrap();
    let wrong_error = pose_error(&truth, &wrong.target_from_source.inverse());
    eprintln!("one way: {wrong_error:?} {wrong:?}");
    assert!(wrong.is_success() && wrong_error.0 > 0.05, "the local minimum is no longer reached: {wrong:?}");
    let checked = estimate_motion(&older, &newer, &Isometry3::identity(), &OdometryOptions::default()).unwrap();
    let error = pose_error(&truth, &checked.target_from_source.inverse());
    let (t, r) = checked.inverse_disagreement.expect("both directions were estimated");
    eprintln!("checked: {error:?} {checked:?}");
    assert!(t > 0.05 && r > 5.0, "the two directions disagreed: {checked:?}");
    assert!(checked.is_success() && error.0 < 0.005, "{error:?} {checked:?}");
    assert!(checked.cost < 0.8 * wrong.cost, "the kept motion fits clearly better: {checked:?} {wrong:?}");
}

/// Two consecutive frames of the bundled cell's path (graphs/data/cell_small: 100 frames a
/// turn, 3.6° a frame, sensor noise on), rendered by camera/sim.
#[test]
fn both_directions_agree_on_simulated_cell_pairs() {
    use cellflow_test_support::TestScene;
    let scene = TestScene::load(&repo_data("../scenes/cell.yaml")).unwrap().with_image_size(160, 120);
    let poses = scene.trajectory(100);
    let options = OdometryOptions::default();
    for i in [0, 73] {
        let [older, newer] = [i, i + 1].map(|j| {
            let f = scene.render_noisy(j as u64, &poses[j]);
            RecordedFrame {
                intrinsics: scene.intrinsics(),
                depth: f.depth16(DEPTH_SCALE),
                colour: f.colour,
                world_from_camera: f.world_from_camera,
            }
            .odometry_frame()
        });
        let truth = poses[i].inverse() * poses[i + 1];
        let [a, b] = both_ways(&older, &newer, &options);
        assert!(a.is_success() && b.is_success(), "pair {i}: {a:?} {b:?}");
        let (e1, e2) = (pose_error(&truth, &a.target_from_source), pose_error(&truth, &b.target_from_source.inverse()));
        eprintln!("cell pair {i}: newer->older {e1:?}, older->newer {e2:?}");
        assert!(e1.0 < 0.01 && e1.1 < 0.5 && e2.0 < 0.01 && e2.1 < 0.5, "pair {i}: {e1:?} {e2:?}");
    }
}

/// The pairs of graphs/data/cell_small (3.6° a frame, 160×120, noisy) that failed from the
/// identity, newer → older. 15→16: Gauss–Newton slides off (fitness 0.18) while older → newer
/// finds the motion, so the reverse estimate is kept. 88→89: both directions slide off from
/// the identity; from the previous pair's motion (constant velocity) the newer → older one
/// lands on it.
#[test]
fn the_failing_pairs_of_the_bundled_cell_are_tracked() {
    let frames = recorded_frames(&repo_data("cell_small"), 90);
    let options = OdometryOptions::default();
    let older_from_newer = |i: usize| frames[i].world_from_camera.inverse() * frames[i + 1].world_from_camera;

    let (older, newer) = (frames[15].odometry_frame(), frames[16].odometry_frame());
    let rescued = estimate_motion(&newer, &older, &Isometry3::identity(), &options).unwrap();
    let error = pose_error(&older_from_newer(15), &rescued.target_from_source);
    eprintln!("15->16 from the identity: {error:?} {rescued:?}");
    assert!(rescued.is_success() && error.0 < 0.002 && error.1 < 0.1, "{error:?} {rescued:?}");
    assert!(
        matches!(rescued.forward_failure, Some(OdometryFailure::TooFewCorrespondences { .. })),
        "the forward estimate failed and the reverse one was kept: {rescued:?}"
    );

    let [previous, older, newer] = [87, 88, 89].map(|i| frames[i].odometry_frame());
    let from_identity = estimate_motion(&newer, &older, &Isometry3::identity(), &options).unwrap();
    assert!(!from_identity.is_success(), "88->89 no longer fails from the identity: {from_identity:?}");
    let velocity = estimate_motion(&older, &previous, &Isometry3::identity(), &options).unwrap();
    assert!(velocity.is_success(), "87->88: {velocity:?}");
    let guesses = [velocity.target_from_source, Isometry3::identity()];
    let tracked = estimate_motion_from_guesses(&newer, &older, &guesses, &options).unwrap();
    let error = pose_error(&older_from_newer(88), &tracked.target_from_source);
    eprintln!("88->89 from the previous motion: {error:?} {tracked:?}");
    assert!(tracked.is_success() && error.0 < 0.002 && error.1 < 0.1, "{error:?} {tracked:?}");
}

#[test]
fn a_frame_without_depth_fails_from_every_guess() {
    let k = camera(160, 120);
    let pose = sweep(2);
    let good = frame(&render(k, &pose[0]));
    let mut blank = render(k, &pose[1]);
    blank.depth.iter_mut().for_each(|d| *d = 0);
    let guesses = [pose[0].inverse() * pose[1], Isometry3::identity()];
    let r = estimate_motion_from_guesses(&frame(&blank), &good, &guesses, &OdometryOptions::default()).unwrap();
    assert!(matches!(r.failure, Some(OdometryFailure::NoDepth { frame: "source" })), "{r:?}");
    assert_eq!(r.target_from_source, Isometry3::identity(), "a failure returns its (last) initial guess");
}
