//! Fast global registration (Zhou, Park and Koltun 2016, "Fast Global Registration", ECCV; the
//! method behind Open3D's `registration_fgr_based_on_feature_matching`), written from the
//! paper's equations: one robust objective over fixed feature correspondences, optimised
//! without a single nearest-neighbour query in 3-D — the alternative to RANSAC that thesis
//! §4.2.1 names for aligning non-consecutive pairs.
//!
//! **Correspondences** (§3 of the paper, with one measured departure). `K_I`: every source
//! point with its nearest target point in feature space and every target point with its
//! nearest source point. The paper then keeps the reciprocal ones (`K_II`) and those of random
//! triples that pass the tuple test (`K_III`). On planar scenes that fails: every point of a
//! plane has the same histogram, nearest features are ties, and on two views of the test room
//! only 3 % of `K_I`, 9 % of `K_II` and 21 % of `K_III` lie within 10 cm of the truth. Here
//! instead (a) matches into a point that many points matched (a tie winner) are dropped, and
//! (b) the rest are ranked by spectral matching (Leordeanu and Hebert 2005) on the graph of
//! pairs that pass the tuple test's distance ratio τ, and accepted greedily while rigidly
//! consistent with all accepted before: 91 % within 10 cm on the same pair.
//!
//! **Objective** (eq. 3–6). With `r = T s − t` for a correspondence (s, t), the Geman–McClure
//! kernel `ρ(r) = μ‖r‖² / (μ + ‖r‖²)` is written with a line process `l ∈ [0, 1]`:
//!
//! `E(T, L) = Σ l ‖T s − t‖² + Σ μ (√l − 1)²`,
//!
//! minimised alternately: for fixed T, `∂E/∂l = 0` gives `l = (μ / (μ + ‖r‖²))²` (eq. 6); for
//! fixed L, one Gauss–Newton step on se(3), `T ← exp(ξ) T` with `J = [−[T s]ₓ | I]` and
//! `(Σ l JᵀJ) ξ = −Σ l Jᵀ r` (eq. 8–9).
//!
//! **Graduated non-convexity**: μ starts at D² (D = the diameter of the larger cloud), where the
//! objective is almost least squares and has one basin, and is divided by `division_factor`
//! (1.4) every 4 iterations down to δ² (δ = `max_correspondence_distance`), where only
//! correspondences within about δ still count; at least 64 iterations, more where the schedule
//! needs them to reach δ² (Open3D measures δ relative to the cloud's size instead).
//!
//! The answer is evaluated on the whole clouds as the other registrations are (fitness, inlier
//! RMSE at δ). A pair with too few consistent correspondences is not an error: it returns the
//! identity with its (low) fitness.

use std::collections::BTreeSet;

use nalgebra::{Isometry3, Matrix6, Point3, Vector6};
use rayon::prelude::*;

use super::{
    Fpfh, KdTree, PointSet, RegistrationError, RegistrationResult, SplitMix64, check_distance, check_nonempty,
    correspondences, gauss_newton_step, result_of,
};
use crate::se3::exp_twist;

/// Settings of [`fast_global_registration`]; defaults as Open3D's `FastGlobalRegistrationOption`
/// except the distance, which is the reconstruction system's 1.4 × the 0.05 m voxel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FgrOptions {
    /// δ: where graduated non-convexity stops, and the inlier distance of the result (m).
    pub max_correspondence_distance: f64,
    /// μ is divided by this every 4 iterations.
    pub division_factor: f64,
    /// Graduated non-convexity on (off: μ = δ² from the start, a local method).
    pub decrease_mu: bool,
    pub iterations: usize,
    /// τ of the tuple test: the shorter/longer ratio two correspondences' distances must keep
    /// to count as consistent.
    pub tuple_scale: f64,
    /// At most this many feature matches enter the consistency test (a seeded uniform subset
    /// of K_I beyond it): the test compares every pair.
    pub max_candidates: usize,
    /// A point matched from more than this many points of the other cloud is a tie artefact.
    pub max_match_multiplicity: usize,
    /// At most this many correspondences are kept for the optimisation.
    pub max_consistent: usize,
    pub seed: u64,
}

impl Default for FgrOptions {
    fn default() -> FgrOptions {
        FgrOptions {
            max_correspondence_distance: 1.4 * super::DEFAULT_VOXEL,
            division_factor: 1.4,
            decrease_mu: true,
            iterations: 64,
            tuple_scale: 0.95,
            max_candidates: 8000,
            max_match_multiplicity: 20,
            max_consistent: 1000,
            seed: 0xF62,
        }
    }
}

impl FgrOptions {
    fn validate(&self) -> Result<(), RegistrationError> {
        check_distance("max_correspondence_distance", self.max_correspondence_distance)?;
        let bad = |name, reason: &str| Err(RegistrationError::BadOption { name, reason: reason.to_string() });
        if !(self.division_factor.is_finite() && self.division_factor > 1.0) {
            return bad("division_factor", "must be greater than 1");
        }
        if !(self.tuple_scale > 0.0 && self.tuple_scale < 1.0) {
            return bad("tuple_scale", "must be in (0, 1)");
        }
        if self.max_candidates == 0 {
            return bad("max_candidates", "must be at least 1");
        }
        if self.max_match_multiplicity == 0 {
            return bad("max_match_multiplicity", "must be at least 1");
        }
        if self.max_consistent < 3 {
            return bad("max_consistent", "must be at least 3 (a rigid motion needs three correspondences)");
        }
        Ok(())
    }
}

/// The consistent correspondences (source index, target index), sorted, that the optimisation
/// runs on (see the module documentation for how they differ from the paper's `K_III`).
pub fn fgr_correspondences(
    source: &PointSet,
    target: &PointSet,
    source_features: &Fpfh,
    target_features: &Fpfh,
    options: &FgrOptions,
) -> Result<Vec<(usize, usize)>, RegistrationError> {
    check_nonempty(source, target)?;
    options.validate()?;
    if source_features.histograms.len() != source.len() || target_features.histograms.len() != target.len() {
        return Err(RegistrationError::BadOption {
            name: "features",
            reason: "need one histogram per point of each cloud".into(),
        });
    }
    let forward = source_features.nearest_in(target_features);
    let backward = target_features.nearest_in(source_features);
    // K_I: both directions of the nearest-feature matching (a reciprocal pair once).
    let mut candidates: Vec<(usize, usize)> =
        forward.iter().copied().enumerate().chain(backward.iter().enumerate().map(|(j, &i)| (i, j))).collect();
    candidates.sort_unstable();
    candidates.dedup();
    // Drop hubs: on a plane every point has the same histogram, the nearest feature is then a
    // tie, and whichever point wins the tie is matched from many points at once — such
    // matches carry no information about where the point is.
    let (mut source_hits, mut target_hits) = (vec![0usize; source.len()], vec![0usize; target.len()]);
    for &(i, j) in &candidates {
        source_hits[i] += 1;
        target_hits[j] += 1;
    }
    candidates.retain(|&(i, j)| {
        source_hits[i] <= options.max_match_multiplicity && target_hits[j] <= options.max_match_multiplicity
    });
    let mut sampler = SplitMix64(options.seed);
    if candidates.len() > options.max_candidates {
        // A seeded partial shuffle keeps a uniform subset: the inlier ratio stays what it was.
        for k in 0..options.max_candidates {
            let pick = k + sampler.below(candidates.len() - k);
            candidates.swap(k, pick);
        }
        candidates.truncate(options.max_candidates);
        candidates.sort_unstable();
    }
    Ok(consistent_subset(source, target, &candidates, options))
}

/// The distance between the source points of two correspondences, and between their target points.
fn pair_distances(source: &PointSet, target: &PointSet, a: (usize, usize), b: (usize, usize)) -> (f64, f64) {
    ((source.points[a.0] - source.points[b.0]).norm(), (target.points[a.1] - target.points[b.1]).norm())
}

/// Whether two correspondences can both be right: a rigid motion keeps the distance between
/// their source points and between their target points. `None` when both distances are below
/// `min_edge`: a short pair agrees under any motion and says nothing.
fn compatible(
    source: &PointSet,
    target: &PointSet,
    a: (usize, usize),
    b: (usize, usize),
    options: &FgrOptions,
) -> Option<bool> {
    let (ds, dt) = pair_distances(source, target, a, b);
    let longer = ds.max(dt);
    if longer < 2.0 * options.max_correspondence_distance {
        return None;
    }
    // The tuple test's ratio τ (a rigid motion keeps distances; 0.95 as Open3D).
    Some(ds.min(dt) > options.tuple_scale * longer)
}

/// The looser test of the greedy acceptance: the two distances may differ by the ratio τ or by
/// twice δ, whichever is more (each end of a right correspondence may be off by about δ).
fn roughly_rigid(
    source: &PointSet,
    target: &PointSet,
    a: (usize, usize),
    b: (usize, usize),
    options: &FgrOptions,
) -> bool {
    let (ds, dt) = pair_distances(source, target, a, b);
    (ds - dt).abs() <= ((1.0 - options.tuple_scale) * ds.max(dt)).max(2.0 * options.max_correspondence_distance)
}

/// The largest mutually consistent group of `candidates`: spectral matching (Leordeanu and
/// Hebert 2005) on the graph whose edges join compatible correspondences. Its leading
/// eigenvector scores each correspondence by how strongly it sits in one consistent cluster;
/// the correspondences are then accepted greedily, best first, while compatible with every
/// one accepted before and one-to-one.
fn consistent_subset(
    source: &PointSet,
    target: &PointSet,
    candidates: &[(usize, usize)],
    options: &FgrOptions,
) -> Vec<(usize, usize)> {
    let n = candidates.len();
    let graph: Vec<Vec<u32>> = (0..n)
        .into_par_iter()
        .map(|a| {
            (0..n)
                .filter(|&b| b != a && compatible(source, target, candidates[a], candidates[b], options) == Some(true))
                .map(|b| b as u32)
                .collect()
        })
        .collect();
    // Power iteration from the all-ones vector (the graph is non-negative, so the iterate
    // stays non-negative and converges to the Perron vector).
    let mut score = vec![1.0f64; n];
    for _ in 0..POWER_ITERATIONS {
        let mut next: Vec<f64> = graph.par_iter().map(|row| row.iter().map(|&b| score[b as usize]).sum()).collect();
        let norm = next.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm == 0.0 {
            return Vec::new();
        }
        next.iter_mut().for_each(|x| *x /= norm);
        score = next;
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| score[b].total_cmp(&score[a]).then(a.cmp(&b)));
    let (mut used_source, mut used_target) = (BTreeSet::new(), BTreeSet::new());
    let mut accepted: Vec<(usize, usize)> = Vec::new();
    for c in order {
        if score[c] <= 0.0 || accepted.len() >= options.max_consistent {
            break;
        }
        let pair = candidates[c];
        if used_source.contains(&pair.0) || used_target.contains(&pair.1) {
            continue;
        }
        if accepted.iter().all(|&other| roughly_rigid(source, target, pair, other, options)) {
            used_source.insert(pair.0);
            used_target.insert(pair.1);
            accepted.push(pair);
        }
    }
    accepted.sort_unstable();
    accepted
}

/// Iterations at μ = δ² after the graduated non-convexity has got there.
const SETTLE_ITERATIONS: usize = 16;

/// Enough power iterations for the scores' order to settle on graphs of a few thousand nodes.
const POWER_ITERATIONS: usize = 30;

/// The diameter of a point set, bounded by its bounding-box diagonal.
fn diameter(points: &[Point3<f64>]) -> f64 {
    let (mut lo, mut hi) = (Point3::from([f64::INFINITY; 3]), Point3::from([f64::NEG_INFINITY; 3]));
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    (hi - lo).norm()
}

/// Minimises the line-process objective over given correspondences (source index, target
/// index), from the identity; returns `target_from_source` and the iterations run.
pub fn fgr_optimise(
    source: &PointSet,
    target: &PointSet,
    pairs: &[(usize, usize)],
    options: &FgrOptions,
) -> Result<(Isometry3<f64>, usize), RegistrationError> {
    check_nonempty(source, target)?;
    options.validate()?;
    if let Some(&(i, j)) = pairs.iter().find(|&&(i, j)| i >= source.len() || j >= target.len()) {
        return Err(RegistrationError::BadOption {
            name: "correspondences",
            reason: format!("pair ({i}, {j}) is outside the clouds ({} and {} points)", source.len(), target.len()),
        });
    }
    let mut transform = Isometry3::identity();
    if pairs.len() < 3 {
        return Ok((transform, 0));
    }
    let floor = options.max_correspondence_distance.powi(2);
    let mut mu = if options.decrease_mu {
        diameter(&source.points).max(diameter(&target.points)).powi(2).max(floor)
    } else {
        floor
    };
    // Enough iterations for μ to reach δ² and settle there: with Open3D's 64 at a diameter of a
    // few metres μ stops near 0.1 m² (an inlier distance of ~0.3 m), too loose to place
    // the cloud within a voxel.
    let divisions =
        if options.decrease_mu { ((mu / floor).ln() / options.division_factor.ln()).ceil() as usize } else { 0 };
    let total = options.iterations.max(4 * divisions + SETTLE_ITERATIONS);
    let mut iterations = 0;
    for iteration in 0..total {
        if options.decrease_mu && iteration > 0 && iteration % 4 == 0 {
            mu = (mu / options.division_factor).max(floor);
        }
        iterations += 1;
        let (mut jtj, mut jtr) = (Matrix6::zeros(), Vector6::zeros());
        for &(i, j) in pairs {
            let s = transform * source.points[i];
            let r = s - target.points[j];
            // eq. 6: the optimal line process for this T.
            let l = (mu / (mu + r.norm_squared())).powi(2);
            // The three rows of J = [−[s]ₓ | I]: row k is (e_k × s, e_k) with e_k × s = −[s]ₓ e_k.
            for k in 0..3 {
                let mut e = nalgebra::Vector3::zeros();
                e[k] = 1.0;
                let rot = s.coords.cross(&e);
                let row = Vector6::new(rot.x, rot.y, rot.z, e.x, e.y, e.z);
                jtj += row * row.transpose() * l;
                jtr += row * (r[k] * l);
            }
        }
        let Some(step) = gauss_newton_step(&jtj, &jtr) else { break };
        transform = exp_twist(&step) * transform;
        // Once μ is at its floor, a step that no longer moves anything ends the iteration.
        if mu <= floor && step.norm() < 1e-10 {
            break;
        }
    }
    Ok((transform, iterations))
}

/// Aligns `source` to `target` without an initial guess, from FPFH features (one histogram per
/// point of each cloud).
pub fn fast_global_registration(
    source: &PointSet,
    target: &PointSet,
    source_features: &Fpfh,
    target_features: &Fpfh,
    options: &FgrOptions,
) -> Result<RegistrationResult, RegistrationError> {
    let pairs = fgr_correspondences(source, target, source_features, target_features, options)?;
    let (transform, iterations) = fgr_optimise(source, target, &pairs, options)?;
    let tree = KdTree::build(&target.points);
    let found = correspondences(source, &tree, &transform, options.max_correspondence_distance);
    Ok(result_of(source, &found, transform, iterations))
}

#[cfg(test)]
mod tests {
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    use super::*;
    use crate::registration::test_clouds::{room_cloud, view_cloud};
    use crate::registration::{DEFAULT_VOXEL, RansacOptions, fpfh, ransac_global_registration};
    use cellflow_test_support::Rng as Noise;

    /// Translation (m) and rotation (degrees) between two transforms.
    fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
        let d = a.inverse() * b;
        (d.translation.vector.norm(), d.rotation.angle().to_degrees())
    }

    fn large_motion() -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(0.8, -0.5, 1.2), UnitQuaternion::from_euler_angles(0.6, -1.1, 0.9))
    }

    #[test]
    fn recovers_a_large_motion_through_thirty_percent_wrong_correspondences_and_noise() {
        let target = room_cloud(0.1);
        let truth = large_motion();
        let mut noise = Noise(7);
        let mut source = target.transformed(&truth.inverse());
        for p in &mut source.points {
            *p += Vector3::new(noise.normal(), noise.normal(), noise.normal()) * 0.003;
        }
        // Every source point matched to its own target point, except 30 % matched at random.
        let n = target.len();
        let pairs: Vec<(usize, usize)> = (0..n)
            .map(|i| if noise.uniform() < 0.3 { (i, (noise.uniform() * n as f64) as usize % n) } else { (i, i) })
            .collect();
        let wrong = pairs.iter().filter(|(i, j)| i != j).count();
        assert!(wrong as f64 > 0.25 * n as f64, "{wrong} of {n} wrong");
        let options = FgrOptions::default();
        let (found, iterations) = fgr_optimise(&source, &target, &pairs, &options).unwrap();
        let (dt, dr) = pose_error(&truth, &found);
        eprintln!("FGR, {n} pairs, {wrong} wrong: {:.2} mm, {dr:.3}° after {iterations} iterations", dt * 1e3);
        assert!(dt < 0.003 && dr < 0.2, "{dt} m, {dr}°");
        // Plain least squares over the same pairs (every l = 1) is pulled off by the wrong ones.
        let (from, to): (Vec<_>, Vec<_>) = pairs.iter().map(|&(i, j)| (source.points[i], target.points[j])).unzip();
        let least_squares = crate::registration::kabsch(&from, &to).unwrap();
        let (lt, lr) = pose_error(&truth, &least_squares);
        eprintln!("least squares over the same pairs: {:.0} mm, {lr:.1}°", lt * 1e3);
        assert!(lt > 10.0 * dt.max(0.001), "least squares {lt} m vs FGR {dt} m");
    }

    /// Two views of the test room 15 cm / 8.6° apart at the registration voxel, the source
    /// thrown by [`large_motion`]: (source, target, target_from_source truth, their features).
    fn two_views_with_a_large_motion() -> (PointSet, PointSet, Isometry3<f64>, Fpfh, Fpfh) {
        let voxel = DEFAULT_VOXEL;
        let world_from_b = Isometry3::from_parts(
            Translation3::new(0.15, 0.0, 0.05),
            UnitQuaternion::from_euler_angles(0.0, 0.15, 0.0),
        );
        let far = large_motion();
        let target = view_cloud(&Isometry3::identity(), voxel);
        let source = view_cloud(&world_from_b, voxel).transformed(&far);
        let truth = world_from_b * far.inverse();
        let (fs, ft) = (fpfh(&source, 5.0 * voxel, 100).unwrap(), fpfh(&target, 5.0 * voxel, 100).unwrap());
        (source, target, truth, fs, ft)
    }

    /// Before the consistency stage (the paper's reciprocity and tuple tests) this pair ended
    /// 2 m / 56° off: see [`correspondence_stages_on_two_views_with_a_large_motion`].
    #[test]
    #[cfg_attr(debug_assertions, ignore = "seconds of brute-force feature matching unoptimised; run with --release")]
    fn agrees_with_ransac_on_two_views_with_a_large_motion() {
        let voxel = DEFAULT_VOXEL;
        let (source, target, truth, fs, ft) = two_views_with_a_large_motion();
        let clock = std::time::Instant::now();
        let fgr = fast_global_registration(&source, &target, &fs, &ft, &FgrOptions::default()).unwrap();
        let fgr_time = clock.elapsed();
        let ransac = ransac_global_registration(&source, &target, &fs, &ft, &RansacOptions::default()).unwrap();
        let ransac_time = clock.elapsed() - fgr_time;
        let (et, er) = pose_error(&truth, &ransac.target_from_source);
        eprintln!(
            "{} / {} points: FGR {fgr_time:.2?}, RANSAC {ransac_time:.2?} ({:.1} mm, {er:.2}° from truth)",
            source.len(),
            target.len(),
            et * 1e3
        );
        let (dt, dr) = pose_error(&truth, &fgr.target_from_source);
        let (rt, rr) = pose_error(&ransac.target_from_source, &fgr.target_from_source);
        eprintln!(
            "FGR: {:.1} mm, {dr:.2}° from truth, {:.1} mm, {rr:.2}° from RANSAC; fitness {:.3} vs RANSAC {:.3}",
            dt * 1e3,
            rt * 1e3,
            fgr.fitness,
            ransac.fitness
        );
        assert!(dt < 2.0 * voxel && dr < 3.0, "{dt} m, {dr}°: {fgr:?}");
        assert!(rt < 2.0 * voxel && rr < 3.0, "FGR and RANSAC disagree by {rt} m, {rr}°");
        assert!(fgr.fitness > 0.5, "{fgr:?}");
    }

    #[test]
    fn an_unrelated_pair_gets_a_low_fitness() {
        // A coarse voxel keeps the brute-force feature matching quick in a debug build.
        let voxel = 0.1;
        let target = room_cloud(voxel);
        // A noise blob of the same size: nothing in it matches the room.
        let mut noise = Noise(21);
        let mut blob = PointSet {
            points: (0..target.len())
                .map(|_| Point3::new(noise.uniform(), noise.uniform(), noise.uniform()) * 2.0)
                .collect(),
            ..PointSet::default()
        };
        blob.estimate_normals(2.0 * voxel, 30, &Point3::new(1.0, 1.0, -3.0));
        let (fs, ft) = (fpfh(&blob, 5.0 * voxel, 100).unwrap(), fpfh(&target, 5.0 * voxel, 100).unwrap());
        let result = fast_global_registration(&blob, &target, &fs, &ft, &FgrOptions::default()).unwrap();
        eprintln!("FGR on an unrelated pair: {result:?}");
        assert!(result.fitness < 0.3, "{result:?}");
        assert!(result.target_from_source.translation.vector.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn bad_inputs_are_errors() {
        let cloud = room_cloud(0.1);
        let f = fpfh(&cloud, 0.3, 30).unwrap();
        let short = Fpfh { histograms: f.histograms[..2].to_vec() };
        let options = FgrOptions::default();
        assert!(matches!(
            fast_global_registration(&cloud, &cloud, &short, &f, &options),
            Err(RegistrationError::BadOption { name: "features", .. })
        ));
        assert!(matches!(
            fgr_optimise(&cloud, &cloud, &[(0, cloud.len())], &options),
            Err(RegistrationError::BadOption { name: "correspondences", .. })
        ));
        let bad = FgrOptions { division_factor: 1.0, ..options };
        assert!(matches!(
            fast_global_registration(&cloud, &cloud, &f, &f, &bad),
            Err(RegistrationError::BadOption { name: "division_factor", .. })
        ));
        assert_eq!(
            fast_global_registration(&PointSet::default(), &cloud, &f, &f, &options),
            Err(RegistrationError::Empty { cloud: "source" })
        );
        // Too few correspondences: the identity, not an error.
        let (t, _) = fgr_optimise(&cloud, &cloud, &[(0, 1)], &options).unwrap();
        assert_eq!(t, Isometry3::identity());
    }

    /// The measurement behind the correspondence stage: sizes and inlier ratios (within 10 cm
    /// of the truth) of K_I, the paper's K_II (reciprocal), and the consistent subset kept here.
    /// `cargo test --release -p cellflow-recon correspondence_stages -- --ignored --nocapture`
    #[test]
    #[ignore = "measurement: prints the correspondence stages"]
    fn correspondence_stages_on_two_views_with_a_large_motion() {
        let (source, target, truth, fs, ft) = two_views_with_a_large_motion();
        let good = |&(i, j): &(usize, usize), d: f64| (truth * source.points[i] - target.points[j]).norm() < d;
        let report = |name: &str, v: &[(usize, usize)]| {
            let g10 = v.iter().filter(|p| good(p, 0.1)).count();
            let g07 = v.iter().filter(|p| good(p, 0.07)).count();
            eprintln!(
                "{name}: {} pairs, {g10} within 10 cm ({:.1} %), {g07} within 7 cm",
                v.len(),
                100.0 * g10 as f64 / v.len().max(1) as f64
            );
        };
        eprintln!("source {} target {} points", source.len(), target.len());
        let forward = fs.nearest_in(&ft);
        let backward = ft.nearest_in(&fs);
        let k1: Vec<_> = forward
            .iter()
            .enumerate()
            .map(|(i, &j)| (i, j))
            .chain(backward.iter().enumerate().map(|(j, &i)| (i, j)))
            .collect();
        report("K_I", &k1);
        let k2: Vec<_> = forward.iter().enumerate().filter(|&(i, &j)| backward[j] == i).map(|(i, &j)| (i, j)).collect();
        report("K_II", &k2);
        let k3 = fgr_correspondences(&source, &target, &fs, &ft, &FgrOptions::default()).unwrap();
        report("kept", &k3);
        assert!(k3.iter().filter(|p| good(p, 0.1)).count() * 4 > k3.len() * 3, "under 75 % inliers");
        // best achievable: the true nearest target point of each source point
        let tree = KdTree::build(&target.points);
        let overlap = correspondences(&source, &tree, &truth, 0.07);
        eprintln!("overlap at truth: {} of {}", overlap.len(), source.len());
        let (t, it) = fgr_optimise(&source, &target, &k3, &FgrOptions::default()).unwrap();
        let (dt, dr) = pose_error(&truth, &t);
        eprintln!("optimised over the kept: {:.1} mm, {dr:.2}° ({it} iterations)", dt * 1e3);
    }
}
