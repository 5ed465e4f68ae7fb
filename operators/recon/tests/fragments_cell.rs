//! ATE of `recon/fragments` on a TUM-layout sequence with ground truth, with the second stage
//! (fragments registered to each other) against chaining fragments by odometry. A measurement
//! for docs/benchmarks.md, not a unit test:
//!
//!   cargo run --release -p cellflow-camera --example sim_to_tum -- graphs/scenes/cell.yaml /tmp/cell300 --size 320x240
//!   CELLFLOW_TUM=/tmp/cell300 cargo test --release -p cellflow-recon --test fragments_cell -- --ignored --nocapture
//!
//! Without `CELLFLOW_TUM` it reads the bundled `graphs/data/cell_small`. Optional
//! `CELLFLOW_FRAMES_PER_FRAGMENT` (default 100) and `CELLFLOW_GLOBAL` (ransac | fgr).

use std::path::PathBuf;
use std::time::Instant;

use cellflow_api::harness::RecordingEmitter;
use cellflow_api::schemas::{Encoding, PoseView, RgbdFrame};
use cellflow_api::{InitContext, Input, MessageBuf, Operator};
use cellflow_formats::tum::{TumOptions, TumSequence};
use cellflow_recon::ops::fragments::FragmentsOperator;
use nalgebra::Isometry3;

fn sequence_root() -> PathBuf {
    std::env::var_os("CELLFLOW_TUM")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../graphs/data/cell_small"))
}

/// The sequence as RGB-D messages, with its ground truth.
fn messages() -> (Vec<MessageBuf>, Vec<Isometry3<f64>>) {
    let root = sequence_root();
    let sequence = TumSequence::open(&root, &TumOptions::default()).expect("sequence opens");
    let k = cellflow_formats::intrinsics::read_intrinsics_json(&root.join("intrinsics.json")).expect("intrinsics");
    let mut out = (Vec::new(), Vec::new());
    for (i, f) in sequence.frames().iter().enumerate() {
        let images = TumSequence::read_images(f, None).expect("images decode");
        let truth = f.world_from_camera.expect("ground truth");
        let message = RgbdFrame::new(k, Encoding::Rgb8, Encoding::Depth16, 5000.0)
            .world_from_camera(Some(truth))
            .index(i as u64)
            .frame_id(format!("f{i}"))
            .timestamp_ns(f.rgb_stamp_ns)
            .build_from(&images.colour, bytemuck::cast_slice(&images.depth), None)
            .expect("frame builds");
        out.0.push(message);
        out.1.push(truth);
    }
    (out.0, out.1)
}

/// Runs the operator; returns the ATE RMSE (m, translation, no alignment: the first pose is
/// the ground truth's) and the seconds it took.
fn run(messages: &[MessageBuf], truth: &[Isometry3<f64>], register: bool) -> (f64, f64) {
    let spec = FragmentsOperator::spec();
    let frames: i64 = std::env::var("CELLFLOW_FRAMES_PER_FRAGMENT").ok().and_then(|v| v.parse().ok()).unwrap_or(100);
    let global = std::env::var("CELLFLOW_GLOBAL").unwrap_or_else(|_| "ransac".into());
    let params = spec
        .default_params()
        .with("frames_per_fragment", frames)
        .with("register_fragments", register)
        .with("global_registration", global.as_str());
    let mut op = FragmentsOperator::new(&params, &InitContext::new("fragments")).expect("operator");
    let mut rec = RecordingEmitter::default();
    let start = Instant::now();
    for m in messages {
        op.on_input(Input { port: "frame", index: 0, message: m }, &mut rec.outputs(&spec)).expect("input");
    }
    op.on_stop(&mut rec.outputs(&spec)).expect("stop");
    let seconds = start.elapsed().as_secs_f64();
    for line in rec.log_lines() {
        eprintln!("  {line}");
    }
    let poses: Vec<Isometry3<f64>> = rec.sent_on(1).map(|m| PoseView::parse(m).unwrap().frame_from_child).collect();
    assert_eq!(poses.len(), truth.len());
    let sq: f64 =
        poses.iter().zip(truth).map(|(p, t)| (p.translation.vector - t.translation.vector).norm_squared()).sum();
    ((sq / poses.len() as f64).sqrt(), seconds)
}

#[test]
#[ignore = "a measurement on a whole sequence (minutes); see the module documentation for the command"]
fn second_stage_ate_against_chaining() {
    let (messages, truth) = messages();
    let (chained, t1) = run(&messages, &truth, false);
    let (registered, t2) = run(&messages, &truth, true);
    eprintln!(
        "{} frames of {}: ATE chained {:.1} mm ({t1:.1} s), registered {:.1} mm ({t2:.1} s)",
        truth.len(),
        sequence_root().display(),
        chained * 1e3,
        registered * 1e3
    );
    assert!(registered.is_finite() && chained.is_finite());
}

/// Frame-to-frame odometry as `build_fragment` runs it (newer → older, the previous pair's
/// motion as the initial guess, then the identity) on every consecutive pair of the bundled
/// cell: 99 of 99 succeed, each within 2 mm and 0.1° of the true motion. Before the
/// constant-velocity guess and the reverse-direction rescue, pairs 15→16, 56→57, 88→89 and
/// 90→91 failed (too few correspondences after Gauss–Newton slid off from the identity).
#[test]
#[cfg_attr(debug_assertions, ignore = "99 pairs both ways round: seconds optimised, a minute unoptimised")]
fn odometry_tracks_every_pair_of_the_bundled_cell() {
    use cellflow_recon::Observation;
    use cellflow_recon::odometry::{OdometryFrame, OdometryOptions, estimate_motion_from_guesses};
    if std::env::var_os("CELLFLOW_TUM").is_some() {
        eprintln!("CELLFLOW_TUM set: this test is about the bundled cell; skipped");
        return;
    }
    let (messages, truth) = messages();
    let options = OdometryOptions::default();
    let frames: Vec<OdometryFrame> = messages
        .iter()
        .map(|m| {
            let view = cellflow_api::schemas::RgbdFrameView::parse(m).expect("an RGB-D frame");
            let o = Observation::from_frame(&view, Some(Isometry3::identity())).expect("a usable frame");
            OdometryFrame::new(&o, &options).expect("a usable frame")
        })
        .collect();
    let mut velocity: Option<Isometry3<f64>> = None;
    let mut failed = Vec::new();
    let mut worst = (0.0f64, 0.0f64);
    for i in 0..frames.len() - 1 {
        let older_from_newer = truth[i].inverse() * truth[i + 1];
        let guesses: Vec<Isometry3<f64>> = velocity.into_iter().chain([Isometry3::identity()]).collect();
        let r = estimate_motion_from_guesses(&frames[i + 1], &frames[i], &guesses, &options).expect("same cameras");
        if !r.is_success() {
            eprintln!("pair {i}->{}: {r:?}", i + 1);
            failed.push(i + 1);
            velocity = None;
            continue;
        }
        velocity = Some(r.target_from_source);
        let d = older_from_newer.inverse() * r.target_from_source;
        let error = (d.translation.vector.norm(), d.rotation.angle().to_degrees());
        if r.forward_failure.is_some() {
            eprintln!("pair {i}->{}: kept the reverse estimate ({:?}); error {error:?}", i + 1, r.forward_failure);
        }
        worst = (worst.0.max(error.0), worst.1.max(error.1));
    }
    eprintln!("{} pairs, failed {failed:?}, worst error {:.2} mm {:.3}°", frames.len() - 1, worst.0 * 1e3, worst.1);
    assert!(failed.is_empty(), "odometry failed on frames {failed:?}");
    assert!(worst.0 < 0.002 && worst.1 < 0.1, "worst pair error {worst:?}");
}
