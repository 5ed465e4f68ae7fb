//! Point cloud registration, the building blocks of the fragment pipeline of thesis §4.2.1
//! (Open3D's reconstruction system): voxel downsampling and normals ([`PointSet`]),
//! point-to-plane ICP ([`point_to_plane_icp`]), coloured ICP (Park, Zhou and Koltun 2017,
//! [`coloured_icp`]), FPFH features ([`fpfh`]), RANSAC global registration on feature
//! matches ([`ransac_global_registration`]) and fast global registration (Zhou, Park and Koltun
//! 2016, [`fast_global_registration`]).
//!
//! Every registration answers a [`RegistrationResult`] in Open3D's terms: `fitness` = inlier
//! correspondences / source points, `inlier_rmse` over the inliers, for the returned transform.
//! Transforms map **source into target** (`target_from_source`).

mod coloured_icp;
mod feature_match;
mod fgr;
mod fpfh;
mod icp;
mod kd_tree;
mod point_set;
mod ransac;

use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, Rotation3, Translation3, UnitQuaternion, Vector6};
use rayon::prelude::*;

pub use coloured_icp::{ColouredIcpOptions, coloured_icp};
pub use fgr::{FgrOptions, fast_global_registration, fgr_correspondences, fgr_optimise};
use fpfh::SplitMix64;
pub use fpfh::{FPFH_BINS, Fpfh, fpfh};
pub use icp::{IcpOptions, point_to_plane_icp};
pub use point_set::PointSet;
pub use ransac::{RansacOptions, ransac_global_registration};

pub(crate) use kd_tree::KdTree;

/// Open3D's system defaults: registration voxel and correspondence distance (m).
pub const DEFAULT_VOXEL: f64 = 0.05;
pub const DEFAULT_MAX_CORRESPONDENCE: f64 = 0.07;

/// The outcome of a registration (Open3D's `RegistrationResult`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RegistrationResult {
    pub target_from_source: Isometry3<f64>,
    /// Source points with a target point within the correspondence distance / source points.
    pub fitness: f64,
    /// RMS distance of those correspondences (m).
    pub inlier_rmse: f64,
    pub correspondences: usize,
    /// Iterations run (ICP) or hypotheses tried (RANSAC).
    pub iterations: usize,
}

impl RegistrationResult {
    /// Open3D's ICP convergence test: both fitness and inlier RMSE changed by less than the given
    /// relative amounts since `previous`.
    pub fn settled_since(&self, previous: &RegistrationResult, relative_fitness: f64, relative_rmse: f64) -> bool {
        (self.fitness - previous.fitness).abs() <= relative_fitness * previous.fitness.max(1e-12)
            && (self.inlier_rmse - previous.inlier_rmse).abs() <= relative_rmse * previous.inlier_rmse.max(1e-12)
    }
}

/// Why a registration could not run. (A registration that runs but fits badly is not an error:
/// look at its fitness.)
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RegistrationError {
    /// The source or target has no points.
    #[error("the {cloud} cloud is empty")]
    Empty { cloud: &'static str },
    /// A method needs per-point data the cloud lacks.
    #[error("the {cloud} cloud has no {what} (estimate them first)")]
    Missing { cloud: &'static str, what: &'static str },
    /// A setting out of range.
    #[error("registration option `{name}`: {reason}")]
    BadOption { name: &'static str, reason: String },
}

pub(crate) fn check_nonempty(source: &PointSet, target: &PointSet) -> Result<(), RegistrationError> {
    if source.is_empty() {
        return Err(RegistrationError::Empty { cloud: "source" });
    }
    if target.is_empty() {
        return Err(RegistrationError::Empty { cloud: "target" });
    }
    Ok(())
}

pub(crate) fn check_distance(name: &'static str, value: f64) -> Result<(), RegistrationError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(RegistrationError::BadOption { name, reason: format!("{value} is not a positive distance") })
    }
}

/// For each source point moved by `transform`, its nearest target point within
/// `max_distance`: (source index, target index, squared distance).
pub(crate) fn correspondences(
    source: &PointSet,
    tree: &KdTree<'_>,
    transform: &Isometry3<f64>,
    max_distance: f64,
) -> Vec<(usize, usize, f64)> {
    source
        .points
        .par_iter()
        .enumerate()
        .filter_map(|(i, p)| tree.nearest(&(transform * p), max_distance).map(|(d2, j)| (i, j as usize, d2)))
        .collect()
}

/// Fitness and inlier RMSE of `transform` (Open3D's `EvaluateRegistration`).
pub fn evaluate_registration(
    source: &PointSet,
    target: &PointSet,
    max_distance: f64,
    transform: &Isometry3<f64>,
) -> Result<RegistrationResult, RegistrationError> {
    check_nonempty(source, target)?;
    check_distance("max_distance", max_distance)?;
    let tree = KdTree::build(&target.points);
    Ok(result_of(source, &correspondences(source, &tree, transform, max_distance), *transform, 0))
}

pub(crate) fn result_of(
    source: &PointSet,
    pairs: &[(usize, usize, f64)],
    transform: Isometry3<f64>,
    iterations: usize,
) -> RegistrationResult {
    let n = pairs.len();
    let sq: f64 = pairs.iter().map(|c| c.2).sum();
    RegistrationResult {
        target_from_source: transform,
        fitness: n as f64 / source.len().max(1) as f64,
        inlier_rmse: if n > 0 { (sq / n as f64).sqrt() } else { 0.0 },
        correspondences: n,
        iterations,
    }
}

/// The 6×6 information matrix of a registration (Open3D's
/// `GetInformationMatrixFromPointClouds`): Σ GᵀG over the correspondences, with
/// `G = [−[q]ₓ | I]` at the target point q — the weight of the edge in a pose graph.
pub fn information_matrix(
    source: &PointSet,
    target: &PointSet,
    max_distance: f64,
    transform: &Isometry3<f64>,
) -> Result<Matrix6<f64>, RegistrationError> {
    check_nonempty(source, target)?;
    check_distance("max_distance", max_distance)?;
    let tree = KdTree::build(&target.points);
    let mut info = Matrix6::zeros();
    for (_, j, _) in correspondences(source, &tree, transform, max_distance) {
        let q = target.points[j].coords;
        let mut g = nalgebra::Matrix3x6::zeros();
        g.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-q.cross_matrix()));
        g.fixed_view_mut::<3, 3>(0, 3).copy_from(&Matrix3::identity());
        info += g.transpose() * g;
    }
    Ok(info)
}

/// The least-squares rigid motion taking `from[i]` to `to[i]` (Kabsch / Umeyama without
/// scale), or None for fewer than 3 pairs or a degenerate (collinear) set.
pub(crate) fn kabsch(from: &[Point3<f64>], to: &[Point3<f64>]) -> Option<Isometry3<f64>> {
    if from.len() < 3 || from.len() != to.len() {
        return None;
    }
    let n = from.len() as f64;
    let cf = from.iter().map(|p| p.coords).sum::<nalgebra::Vector3<f64>>() / n;
    let ct = to.iter().map(|p| p.coords).sum::<nalgebra::Vector3<f64>>() / n;
    let mut h = Matrix3::zeros();
    for (a, b) in from.iter().zip(to) {
        h += (a.coords - cf) * (b.coords - ct).transpose();
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (v_t.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = v_t.transpose() * d * u.transpose();
    let sv = svd.singular_values;
    if sv[1] < 1e-12 * sv[0].max(1e-300) {
        return None;
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = ct - rotation * cf;
    Some(Isometry3::from_parts(Translation3::from(t), rotation))
}

/// Solves `JᵀJ δ = −Jᵀr`; None when the system is singular.
pub(crate) fn gauss_newton_step(jtj: &Matrix6<f64>, jtr: &Vector6<f64>) -> Option<Vector6<f64>> {
    let step = jtj.cholesky()?.solve(&-jtr);
    step.iter().all(|x| x.is_finite()).then_some(step)
}

/// Scales a Gauss–Newton step down so that it moves the cloud by at most `max_distance` (a
/// rotation of θ moves points ~1 m away by θ m): correspondences are only searched that far,
/// so a longer step is an extrapolation of a direction the data barely constrains.
pub(crate) fn limit_step(step: Vector6<f64>, max_distance: f64) -> Vector6<f64> {
    let reach = step.fixed_rows::<3>(0).norm() + step.fixed_rows::<3>(3).norm();
    if reach > max_distance { step * (max_distance / reach) } else { step }
}

#[cfg(test)]
pub(crate) mod test_clouds;

#[cfg(test)]
mod tests;

/// When the Gauss–Newton loop of an ICP variant stops.
pub(crate) struct IcpStopping {
    pub max_correspondence_distance: f64,
    pub max_iterations: usize,
    pub relative_fitness: f64,
    pub relative_rmse: f64,
}

/// The loop point-to-plane and coloured ICP share: correspondences under the current transform,
/// normal equations from `normal_equations(transform, pairs)`, one limited Gauss–Newton step on
/// se(3), until fitness and RMSE settle or the iterations run out.
pub(crate) fn iterate_icp(
    source: &PointSet,
    tree: &KdTree<'_>,
    initial: &Isometry3<f64>,
    stopping: &IcpStopping,
    mut normal_equations: impl FnMut(&Isometry3<f64>, &[(usize, usize, f64)]) -> (Matrix6<f64>, Vector6<f64>),
) -> RegistrationResult {
    let distance = stopping.max_correspondence_distance;
    let mut transform = *initial;
    let mut pairs = correspondences(source, tree, &transform, distance);
    let mut result = result_of(source, &pairs, transform, 0);
    for iteration in 1..=stopping.max_iterations {
        let (jtj, jtr) = normal_equations(&transform, &pairs);
        let Some(step) = gauss_newton_step(&jtj, &jtr) else { break };
        transform = crate::se3::exp_twist(&limit_step(step, distance)) * transform;
        pairs = correspondences(source, tree, &transform, distance);
        let next = result_of(source, &pairs, transform, iteration);
        let settled = next.settled_since(&result, stopping.relative_fitness, stopping.relative_rmse);
        result = next;
        if settled {
            break;
        }
    }
    result
}
