//! Point-to-plane ICP (Chen and Medioni 1992; Open3D's
//! `TransformationEstimationPointToPlane`): minimise Σ ((T s − q)·n_q)² over nearest-neighbour
//! correspondences, one linearised Gauss–Newton step per iteration, `T ← exp(ξ) T`.

use nalgebra::{Isometry3, Matrix6, Vector6};

use super::{
    IcpStopping, KdTree, PointSet, RegistrationError, RegistrationResult, check_distance, check_nonempty, iterate_icp,
};

/// Settings of [`point_to_plane_icp`]; defaults are Open3D's `ICPConvergenceCriteria` with
/// the system's 0.07 m correspondence distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IcpOptions {
    pub max_correspondence_distance: f64,
    pub max_iterations: usize,
    /// Stop when fitness and inlier RMSE both change by less than these fractions.
    pub relative_fitness: f64,
    pub relative_rmse: f64,
}

impl Default for IcpOptions {
    fn default() -> IcpOptions {
        IcpOptions {
            max_correspondence_distance: super::DEFAULT_MAX_CORRESPONDENCE,
            max_iterations: 30,
            relative_fitness: 1e-6,
            relative_rmse: 1e-6,
        }
    }
}

/// Refines `initial` (target_from_source). The target needs normals.
pub fn point_to_plane_icp(
    source: &PointSet,
    target: &PointSet,
    initial: &Isometry3<f64>,
    options: &IcpOptions,
) -> Result<RegistrationResult, RegistrationError> {
    check_nonempty(source, target)?;
    check_distance("max_correspondence_distance", options.max_correspondence_distance)?;
    if !target.has_normals() {
        return Err(RegistrationError::Missing { cloud: "target", what: "normals" });
    }
    let tree = KdTree::build(&target.points);
    let stopping = IcpStopping {
        max_correspondence_distance: options.max_correspondence_distance,
        max_iterations: options.max_iterations,
        relative_fitness: options.relative_fitness,
        relative_rmse: options.relative_rmse,
    };
    Ok(iterate_icp(source, &tree, initial, &stopping, |transform, pairs| {
        let (mut jtj, mut jtr) = (Matrix6::zeros(), Vector6::zeros());
        for &(i, j, _) in pairs {
            let s = transform * source.points[i];
            let (q, n) = (target.points[j], target.normals[j]);
            let r = (s - q).dot(&n);
            let rot = s.coords.cross(&n);
            let jac = Vector6::new(rot.x, rot.y, rot.z, n.x, n.y, n.z);
            jtj += jac * jac.transpose();
            jtr += jac * r;
        }
        (jtj, jtr)
    }))
}
