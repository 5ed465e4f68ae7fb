//! Global registration by RANSAC on FPFH matches (Open3D's
//! `registration_ransac_based_on_feature_matching` with point-to-point estimation and the
//! edge-length and distance checkers), for pairs with no usable initial guess.
//!
//! Each source point is matched to its nearest target point in feature space (optionally only
//! mutual nearest neighbours). A hypothesis is the Kabsch motion of `ransac_n` random matches
//! that pass the checkers (the sample's pairwise distances agree within `edge_length`, every
//! sample match lands within the distance); it scores the matches it brings within the
//! distance. The best is refitted to its inliers and evaluated on the whole clouds.
//! Sampling uses a seeded generator, so results are reproducible.

use nalgebra::{Isometry3, Point3};

use super::{
    Fpfh, KdTree, PointSet, RegistrationError, RegistrationResult, SplitMix64, check_distance, check_nonempty,
    correspondences, kabsch, result_of,
};

/// Settings of [`ransac_global_registration`]; defaults as Open3D's system
/// (distance 1.5 × the 0.05 m voxel).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RansacOptions {
    pub max_correspondence_distance: f64,
    /// Matches per hypothesis (≥ 3).
    pub ransac_n: usize,
    /// Pairwise-distance agreement of a sample, as the shorter/longer ratio (Open3D: 0.9).
    pub edge_length: f64,
    /// Keep only mutual nearest feature matches. Off by default, as in Open3D's system: on
    /// the planar test room it leaves too few correct matches and RANSAC locks onto a wrong
    /// alignment with fitness ~0.5.
    pub mutual_filter: bool,
    pub max_iterations: usize,
    /// Stop once a hypothesis this likely to be right has been found.
    pub confidence: f64,
    pub seed: u64,
}

impl Default for RansacOptions {
    fn default() -> RansacOptions {
        RansacOptions {
            max_correspondence_distance: 1.5 * super::DEFAULT_VOXEL,
            ransac_n: 3,
            edge_length: 0.9,
            mutual_filter: false,
            max_iterations: 100_000,
            confidence: 0.999,
            seed: 0x5EED,
        }
    }
}

/// How many of the best hypotheses are evaluated on the whole clouds.
const FINALISTS: usize = 16;

/// Aligns `source` to `target` without an initial guess. The features must belong to the
/// clouds (one histogram per point).
pub fn ransac_global_registration(
    source: &PointSet,
    target: &PointSet,
    source_features: &Fpfh,
    target_features: &Fpfh,
    options: &RansacOptions,
) -> Result<RegistrationResult, RegistrationError> {
    check_nonempty(source, target)?;
    check_distance("max_correspondence_distance", options.max_correspondence_distance)?;
    let bad = |name, reason: &str| Err(RegistrationError::BadOption { name, reason: reason.to_string() });
    if source_features.histograms.len() != source.len() || target_features.histograms.len() != target.len() {
        return bad("features", "need one histogram per point of each cloud");
    }
    if options.ransac_n < 3 {
        return bad("ransac_n", "needs at least 3 matches per hypothesis");
    }
    if !(options.edge_length > 0.0 && options.edge_length <= 1.0) {
        return bad("edge_length", "must be in (0, 1]");
    }
    if !(options.confidence > 0.0 && options.confidence < 1.0) {
        return bad("confidence", "must be in (0, 1)");
    }

    let forward = source_features.nearest_in(target_features);
    let matches: Vec<(usize, usize)> = if options.mutual_filter {
        let backward = target_features.nearest_in(source_features);
        forward.iter().enumerate().filter(|&(i, &j)| backward[j] == i).map(|(i, &j)| (i, j)).collect()
    } else {
        forward.iter().copied().enumerate().collect()
    };
    let identity_result = || {
        let tree = KdTree::build(&target.points);
        let pairs = correspondences(source, &tree, &Isometry3::identity(), options.max_correspondence_distance);
        result_of(source, &pairs, Isometry3::identity(), 0)
    };
    if matches.len() < options.ransac_n {
        return Ok(identity_result());
    }

    let threshold2 = options.max_correspondence_distance.powi(2);
    let inliers_of = |t: &Isometry3<f64>| -> Vec<usize> {
        (0..matches.len())
            .filter(|&k| (t * source.points[matches[k].0] - target.points[matches[k].1]).norm_squared() <= threshold2)
            .collect()
    };
    let mut sampler = SplitMix64(options.seed);
    // The best hypotheses by matched inliers. Scoring on the matches alone is cheap but can
    // favour a wrong alignment of repeated planar structure, so the finalists are refitted and
    // ranked by their fitness on the whole clouds.
    let mut finalists: Vec<(usize, Isometry3<f64>)> = Vec::new();
    let mut budget = options.max_iterations;
    let mut tried = 0;
    let mut sample = Vec::with_capacity(options.ransac_n);
    while tried < budget {
        tried += 1;
        sample.clear();
        while sample.len() < options.ransac_n {
            let k = sampler.below(matches.len());
            if !sample.contains(&k) {
                sample.push(k);
            }
        }
        let from: Vec<Point3<f64>> = sample.iter().map(|&k| source.points[matches[k].0]).collect();
        let to: Vec<Point3<f64>> = sample.iter().map(|&k| target.points[matches[k].1]).collect();
        // Edge-length checker: a rigid motion keeps the sample's pairwise distances.
        let consistent = (0..from.len()).all(|a| {
            (a + 1..from.len()).all(|b| {
                let (ds, dt) = ((from[a] - from[b]).norm(), (to[a] - to[b]).norm());
                ds.min(dt) >= options.edge_length * ds.max(dt)
            })
        });
        if !consistent {
            continue;
        }
        let Some(t) = kabsch(&from, &to) else { continue };
        // Distance checker: every sample match must land within the distance.
        if from.iter().zip(&to).any(|(a, b)| (t * a - b).norm_squared() > threshold2) {
            continue;
        }
        let count = (0..matches.len())
            .filter(|&k| (t * source.points[matches[k].0] - target.points[matches[k].1]).norm_squared() <= threshold2)
            .count();
        let worst_finalist = if finalists.len() < FINALISTS { 0 } else { finalists[FINALISTS - 1].0 };
        if count > worst_finalist {
            let at = finalists.partition_point(|f| f.0 >= count);
            finalists.insert(at, (count, t));
            finalists.truncate(FINALISTS);
            if at == 0 {
                // Open3D's adaptive stop: enough draws for `confidence` at this inlier ratio.
                let p_good = (count as f64 / matches.len() as f64).powi(options.ransac_n as i32);
                if p_good >= 1.0 {
                    budget = tried;
                } else if p_good > 0.0 {
                    let needed = ((1.0 - options.confidence).ln() / (1.0 - p_good).ln()).ceil();
                    budget = budget.min(needed.max(1.0) as usize);
                }
            }
        }
    }
    if finalists.is_empty() {
        let mut r = identity_result();
        r.iterations = tried;
        return Ok(r);
    }
    let tree = KdTree::build(&target.points);
    let mut best: Option<RegistrationResult> = None;
    for (_, hypothesis) in finalists {
        let mut transform = hypothesis;
        // Refit to all matched inliers (twice: the refit can gain a few).
        for _ in 0..2 {
            let inliers = inliers_of(&transform);
            let from: Vec<Point3<f64>> = inliers.iter().map(|&k| source.points[matches[k].0]).collect();
            let to: Vec<Point3<f64>> = inliers.iter().map(|&k| target.points[matches[k].1]).collect();
            if let Some(t) = kabsch(&from, &to) {
                transform = t;
            }
        }
        let pairs = correspondences(source, &tree, &transform, options.max_correspondence_distance);
        let result = result_of(source, &pairs, transform, tried);
        let better = best.is_none_or(|b| {
            result.fitness > b.fitness || (result.fitness == b.fitness && result.inlier_rmse < b.inlier_rmse)
        });
        if better {
            best = Some(result);
        }
    }
    Ok(best.expect("at least one finalist"))
}
