//! The first stage of thesis §4.2.1 (Open3D's `make_fragments`): a run of frames becomes one
//! fragment with consistent poses.
//!
//! 1. **Odometry edges** between consecutive frames (estimated newer → older, then inverted,
//!    from the previous pair's motion — constant velocity — then from the identity)
//!    ([`crate::odometry::track_motion`]),
//!    weighted by the information matrix of their point clouds at the registration voxel. A
//!    failed odometry becomes an identity edge of negligible information, so the graph stays
//!    connected and the loop closures decide.
//! 2. **Loop-closure edges** between keyframes (every `keyframe_interval`-th frame): coloured ICP
//!    from the odometry chain's guess; when that does not reach `min_loop_fitness`, global
//!    registration (FPFH + RANSAC) and coloured ICP from its answer. Accepted closures are
//!    uncertain edges. (Open3D's system tries a feature-based guess for every keyframe pair; trying
//!    the chain first avoids a RANSAC per pair when odometry is good, which is the common case.)
//! 3. **Multiway registration**: the pose graph with the line process prunes the wrong closures
//!    ([`super::PoseGraph`]).

use nalgebra::{Isometry3, Matrix6, Point3};

use super::StageProgress;
use super::pose_graph::{PoseGraph, PoseGraphEdge, PoseGraphError, PoseGraphOptions, PoseGraphReport};
use crate::odometry::{OdometryError, OdometryFrame, OdometryOptions, track_motion};
use crate::registration::{
    ColouredIcpOptions, PointSet, RansacOptions, RegistrationError, coloured_icp, fpfh, information_matrix,
    ransac_global_registration,
};
use crate::{Observation, ObservationError};

/// Odometry edges are weighed by the information of clouds this many times finer than the
/// registration voxel: dense odometry uses every pixel (Open3D takes its information from the
/// RGB-D pair), and weighing it like a 5 cm-voxel ICP let the coarser loop closures pull the
/// trajectory off.
const DENSE_FACTOR: f64 = 5.0;

/// Open3D's system: 100 frames per fragment.
pub const FRAGMENT_FRAMES: usize = 100;

/// Settings of [`build_fragment`]; defaults are Open3D's system configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct FragmentOptions {
    pub keyframe_interval: usize,
    /// Registration voxel (m).
    pub voxel: f64,
    pub max_correspondence_distance: f64,
    /// A loop closure below this fitness is not added.
    pub min_loop_fitness: f64,
    pub odometry: OdometryOptions,
    pub ransac: RansacOptions,
    pub pose_graph: PoseGraphOptions,
}

impl Default for FragmentOptions {
    fn default() -> FragmentOptions {
        FragmentOptions {
            keyframe_interval: 5,
            voxel: crate::registration::DEFAULT_VOXEL,
            max_correspondence_distance: crate::registration::DEFAULT_MAX_CORRESPONDENCE,
            min_loop_fitness: 0.3,
            odometry: OdometryOptions::default(),
            ransac: RansacOptions::default(),
            pose_graph: PoseGraphOptions::default(),
        }
    }
}

/// A fragment that could not be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FragmentError {
    #[error("a fragment needs at least one frame")]
    NoFrames,
    #[error("keyframe_interval must be at least 1")]
    BadKeyframeInterval,
    #[error("frame {frame} of the fragment: {source}")]
    Frame { frame: usize, source: ObservationError },
    #[error("frame {frame} of the fragment: {source}")]
    Odometry { frame: usize, source: OdometryError },
    #[error("registering frames {from} and {to}: {source}")]
    Registration { from: usize, to: usize, source: RegistrationError },
    #[error(transparent)]
    PoseGraph(#[from] PoseGraphError),
}

/// The optimised fragment.
#[derive(Clone, Debug, PartialEq)]
pub struct Fragment {
    /// Optimised `world_from_camera` of every frame (frame 0 keeps the pose it was given).
    pub world_from_camera: Vec<Isometry3<f64>>,
    /// The chained odometry before optimisation.
    pub odometry_poses: Vec<Isometry3<f64>>,
    /// Frames whose odometry to the previous frame failed.
    pub odometry_failures: Vec<usize>,
    /// Accepted loop closures (from, to, fitness) and how they were found.
    pub loop_closures: Vec<(usize, usize, f64)>,
    pub global_registrations: usize,
    pub report: PoseGraphReport,
}

/// Builds one fragment from consecutive frames; the first frame is placed at `world_from_first`.
/// `progress` hears each stage's steps: `odometry` (frame pairs), `loop closures` (keyframe
/// pairs), `pose graph` (optimiser iterations).
pub fn build_fragment(
    frames: &[Observation<'_>],
    world_from_first: Isometry3<f64>,
    options: &FragmentOptions,
    progress: &mut dyn FnMut(StageProgress),
) -> Result<Fragment, FragmentError> {
    if frames.is_empty() {
        return Err(FragmentError::NoFrames);
    }
    if options.keyframe_interval == 0 {
        return Err(FragmentError::BadKeyframeInterval);
    }
    let o = &options.odometry;
    let d = options.max_correspondence_distance;
    let registration = |from, to| move |source| FragmentError::Registration { from, to, source };
    let is_keyframe = |i: usize| i % options.keyframe_interval == 0;

    // What one frame contributes: its odometry pyramid and dense cloud (needed only for the
    // pairs it is part of, so at most two frames' worth are alive at a time: at 640×480 the
    // pyramids alone are ~10 MB a frame, 1 GB for a fragment kept whole) and, for keyframes,
    // the registration-voxel cloud with normals the loop closures use.
    struct Prepared {
        odometry: OdometryFrame,
        dense: PointSet,
        has_points: bool,
    }
    // The keyframes' clouds, in keyframe order (frame `k * keyframe_interval` is `clouds[k]`).
    let mut clouds: Vec<PointSet> = Vec::with_capacity(frames.len().div_ceil(options.keyframe_interval));
    let mut prepare = |i: usize| -> Result<Prepared, FragmentError> {
        let f = &frames[i];
        let odometry = OdometryFrame::new(f, o).map_err(|source| FragmentError::Odometry { frame: i, source })?;
        let full = PointSet::from_observation(f, o.depth_min, o.depth_max)
            .map_err(|source| FragmentError::Frame { frame: i, source })?;
        if is_keyframe(i) {
            let mut cloud = full.voxel_down_sample(options.voxel);
            cloud.estimate_normals(2.0 * options.voxel, 30, &Point3::origin());
            clouds.push(cloud);
        }
        Ok(Prepared {
            odometry,
            dense: full.voxel_down_sample(options.voxel / DENSE_FACTOR),
            has_points: !full.is_empty(),
        })
    };

    // 1. Odometry edges (source i, target i + 1), over a sliding window of two prepared frames.
    let mut graph = PoseGraph { nodes: vec![world_from_first], edges: Vec::new() };
    let mut failures = Vec::new();
    let mut older = prepare(0)?;
    // The last successful pair's `older_from_newer`: the constant-velocity initial guess.
    let mut velocity: Option<Isometry3<f64>> = None;
    let pairs = frames.len() - 1;
    progress(StageProgress::new("odometry", 0, pairs));
    for i in 0..pairs {
        let newer = prepare(i + 1)?;
        // The newer frame is the source, as in `recon/odometry` (the direction its tests cover).
        let result = track_motion(&newer.odometry, &older.odometry, velocity.as_ref(), o)
            .map_err(|source| FragmentError::Odometry { frame: i + 1, source })?;
        let (motion, info) = if result.is_success() && older.has_points && newer.has_points {
            velocity = Some(result.target_from_source);
            let t = result.target_from_source.inverse();
            (t, information_matrix(&older.dense, &newer.dense, d, &t).map_err(registration(i, i + 1))?)
        } else {
            // A bad frame: the next pair starts from the identity again.
            velocity = None;
            failures.push(i + 1);
            (Isometry3::identity(), Matrix6::identity() * 1e-6)
        };
        let next = graph.nodes[i] * motion.inverse();
        graph.nodes.push(next);
        graph.edges.push(PoseGraphEdge::new(i, i + 1, motion, info, false));
        older = newer;
        progress(StageProgress::new("odometry", i + 1, pairs));
    }
    drop(older);
    let odometry_poses = graph.nodes.clone();

    // 2. Loop closures between keyframes.
    let keyframes: Vec<usize> = (0..frames.len()).step_by(options.keyframe_interval).collect();
    let icp = ColouredIcpOptions {
        max_correspondence_distance: d,
        gradient_radius: 2.0 * options.voxel,
        ..Default::default()
    };
    let mut features = vec![None; keyframes.len()];
    let mut loop_closures = Vec::new();
    let mut global_registrations = 0;
    let candidates = |a: usize, b: usize| b != a + 1;
    let total: usize = keyframes
        .iter()
        .enumerate()
        .map(|(ka, &a)| keyframes[ka + 1..].iter().filter(|&&b| candidates(a, b)).count())
        .sum();
    let mut done = 0;
    progress(StageProgress::new("loop closures", 0, total));
    for (ka, &a) in keyframes.iter().enumerate() {
        for (kb, &b) in keyframes.iter().enumerate().skip(ka + 1) {
            if !candidates(a, b) {
                continue;
            }
            progress(StageProgress::new("loop closures", done, total));
            done += 1;
            let (cloud_a, cloud_b) = (&clouds[ka], &clouds[kb]);
            if cloud_a.is_empty() || cloud_b.is_empty() {
                continue;
            }
            let guess = graph.nodes[b].inverse() * graph.nodes[a];
            let mut best = coloured_icp(cloud_a, cloud_b, &guess, &icp).map_err(registration(a, b))?;
            if best.fitness < options.min_loop_fitness {
                global_registrations += 1;
                for k in [ka, kb] {
                    if features[k].is_none() {
                        features[k] = Some(fpfh(&clouds[k], 5.0 * options.voxel, 100).map_err(registration(a, b))?);
                    }
                }
                let (fa, fb) = (features[ka].as_ref().expect("computed"), features[kb].as_ref().expect("computed"));
                let coarse = ransac_global_registration(cloud_a, cloud_b, fa, fb, &options.ransac)
                    .map_err(registration(a, b))?;
                let refined =
                    coloured_icp(cloud_a, cloud_b, &coarse.target_from_source, &icp).map_err(registration(a, b))?;
                if refined.fitness > best.fitness {
                    best = refined;
                }
            }
            if best.fitness >= options.min_loop_fitness {
                let t = best.target_from_source;
                let info = information_matrix(cloud_a, cloud_b, d, &t).map_err(registration(a, b))?;
                graph.edges.push(PoseGraphEdge::new(a, b, t, info, true));
                loop_closures.push((a, b, best.fitness));
            }
        }
    }

    progress(StageProgress::new("loop closures", total, total));

    // 3. Multiway registration.
    let report = graph.optimise_with_progress(&options.pose_graph, &mut |done, total| {
        progress(StageProgress::new("pose graph", done, total))
    })?;
    Ok(Fragment {
        world_from_camera: graph.nodes,
        odometry_poses,
        odometry_failures: failures,
        loop_closures,
        global_registrations,
        report,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_views::{View, camera, render_noisy, sweep};

    fn ate(poses: &[Isometry3<f64>], truth: &[Isometry3<f64>]) -> f64 {
        let sq: f64 =
            poses.iter().zip(truth).map(|(a, b)| (a.translation.vector - b.translation.vector).norm_squared()).sum();
        (sq / poses.len() as f64).sqrt()
    }

    fn noisy_views(truth: &[Isometry3<f64>]) -> Vec<View> {
        truth.iter().enumerate().map(|(i, p)| render_noisy(camera(160, 120), p, 11, i as u64)).collect()
    }

    #[test]
    #[cfg_attr(debug_assertions, ignore = "about a minute unoptimised; run with --release")]
    fn a_noisy_fragment_finds_its_loop_closures_and_stays_within_a_centimetre() {
        let truth = sweep(11);
        let views = noisy_views(&truth);
        let frames: Vec<Observation> = views.iter().map(View::observation).collect();
        let fragment = build_fragment(&frames, truth[0], &FragmentOptions::default(), &mut |_| {}).unwrap();
        let (before, after) = (ate(&fragment.odometry_poses, &truth), ate(&fragment.world_from_camera, &truth));
        eprintln!(
            "fragment: ATE odometry {:.2} mm -> optimised {:.2} mm; {:?}",
            before * 1e3,
            after * 1e3,
            fragment.loop_closures
        );
        assert_eq!(fragment.loop_closures.len(), 3, "keyframes 0, 5, 10 pairwise: {fragment:?}");
        assert!(fragment.odometry_failures.is_empty());
        // On 11 frames the dense odometry drifts only ~3 mm, less than the 5 cm-voxel loop
        // closures can resolve: the optimisation costs ~0.5 mm here (measured 3.1 -> 3.5 mm). It
        // pays off where drift exceeds the closures' error (the lost-frame test).
        assert!(after < 0.01, "{before} -> {after}");
        assert_eq!(fragment.world_from_camera[0], truth[0]);
    }

    #[test]
    #[cfg_attr(debug_assertions, ignore = "about a minute unoptimised; run with --release")]
    fn a_lost_frame_is_bridged_by_the_loop_closures() {
        let truth = sweep(11);
        let mut views = noisy_views(&truth);
        views[3].depth.iter_mut().for_each(|d| *d = 0);
        let frames: Vec<Observation> = views.iter().map(View::observation).collect();
        let fragment = build_fragment(&frames, truth[0], &FragmentOptions::default(), &mut |_| {}).unwrap();
        let (before, after) = (ate(&fragment.odometry_poses, &truth), ate(&fragment.world_from_camera, &truth));
        eprintln!("lost frame: ATE odometry {:.2} mm -> optimised {:.2} mm", before * 1e3, after * 1e3);
        assert!(after < before / 3.0, "{before} -> {after}");
        assert_eq!(fragment.odometry_failures, vec![3, 4], "{fragment:?}");
        // Frames after the gap are placed by the closure 0 -> 5 and 0 -> 10, not left 1.5 frames behind.
        let error = (fragment.world_from_camera[10].translation.vector - truth[10].translation.vector).norm();
        assert!(error < 0.02, "frame 10 is {error} m off");
    }

    #[test]
    fn no_frames_is_an_error() {
        assert!(matches!(
            build_fragment(&[], Isometry3::identity(), &FragmentOptions::default(), &mut |_| {}),
            Err(FragmentError::NoFrames)
        ));
    }
}
