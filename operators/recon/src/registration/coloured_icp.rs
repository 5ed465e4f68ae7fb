//! Coloured ICP (Park, Zhou and Koltun 2017, "Colored point cloud registration revisited";
//! Open3D's `registration_colored_icp`): point-to-plane geometry plus a photometric term on a
//! colour field that is continuous on each target point's tangent plane.
//!
//! Each target point `p` (normal `n`, intensity `C(p)`) gets a colour gradient `d_p ⟂ n`, the
//! least-squares fit of `C(q) − C(p) ≈ d_p · (q' − p)` over its neighbours `q`, projected
//! (`q'`) onto the tangent plane. For a source point moved to `s'`, with `s'⊥` its projection on
//! that plane:
//!
//! - `r_G = (s' − p)·n`, `∂r_G/∂s' = n`
//! - `r_C = C(p) + d_p·(s'⊥ − p) − C(s)`, `∂r_C/∂s' = d_p − (d_p·n) n`
//!
//! weighted `√λ` and `√(1 − λ)` with λ = 0.968 (Open3D's `lambda_geometric`).

use nalgebra::{Isometry3, Matrix3, Matrix6, Vector3, Vector6};
use rayon::prelude::*;

use super::{
    IcpStopping, KdTree, PointSet, RegistrationError, RegistrationResult, check_distance, check_nonempty, iterate_icp,
};

/// Settings of [`coloured_icp`]; defaults as Open3D's system at its finest scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColouredIcpOptions {
    pub max_correspondence_distance: f64,
    pub max_iterations: usize,
    pub lambda_geometric: f64,
    /// Neighbourhood for the colour gradients (m, count).
    pub gradient_radius: f64,
    pub gradient_max_nn: usize,
    pub relative_fitness: f64,
    pub relative_rmse: f64,
}

impl Default for ColouredIcpOptions {
    fn default() -> ColouredIcpOptions {
        ColouredIcpOptions {
            max_correspondence_distance: super::DEFAULT_MAX_CORRESPONDENCE,
            max_iterations: 30,
            lambda_geometric: 0.968,
            gradient_radius: 2.0 * super::DEFAULT_VOXEL,
            gradient_max_nn: 30,
            relative_fitness: 1e-6,
            relative_rmse: 1e-6,
        }
    }
}

fn intensity(c: &[f32; 3]) -> f64 {
    (c[0] as f64 + c[1] as f64 + c[2] as f64) / 3.0
}

/// The tangent-plane colour gradient of every target point.
fn colour_gradients(target: &PointSet, tree: &KdTree<'_>, radius: f64, max_nn: usize) -> Vec<Vector3<f64>> {
    (0..target.len())
        .into_par_iter()
        .map_init(Vec::new, |neighbours, i| {
            let (p, n) = (target.points[i], target.normals[i]);
            let c = intensity(&target.colours[i]);
            tree.knn_into(&p, max_nn, radius, neighbours);
            if neighbours.len() < 4 {
                return Vector3::zeros();
            }
            let (mut ata, mut atb) = (Matrix3::zeros(), Vector3::zeros());
            for &(_, j) in neighbours.iter() {
                let q = target.points[j as usize];
                let along = q - n * (q - p).dot(&n) - p;
                ata += along * along.transpose();
                atb += along * (intensity(&target.colours[j as usize]) - c);
            }
            let spread = ata.trace();
            // The constraint d·n = 0 as one more, strongly weighted equation (Open3D weighs it
            // by the neighbour count).
            let w = (neighbours.len() - 1) as f64;
            ata += n * n.transpose() * (w * w);
            // A small ridge: neighbours along a line (an edge, a scan row) leave one tangent
            // direction unconstrained, and an unbounded gradient there throws ICP off.
            ata += Matrix3::identity() * (1e-2 * spread / 3.0);
            ata.cholesky().map(|ch| ch.solve(&atb)).unwrap_or_else(Vector3::zeros)
        })
        .collect()
}

/// Refines `initial` (target_from_source). Source needs colours; target normals and colours.
pub fn coloured_icp(
    source: &PointSet,
    target: &PointSet,
    initial: &Isometry3<f64>,
    options: &ColouredIcpOptions,
) -> Result<RegistrationResult, RegistrationError> {
    check_nonempty(source, target)?;
    check_distance("max_correspondence_distance", options.max_correspondence_distance)?;
    check_distance("gradient_radius", options.gradient_radius)?;
    if !(0.0..=1.0).contains(&options.lambda_geometric) {
        return Err(RegistrationError::BadOption { name: "lambda_geometric", reason: "must be in [0, 1]".into() });
    }
    if !target.has_normals() {
        return Err(RegistrationError::Missing { cloud: "target", what: "normals" });
    }
    for (cloud, set) in [("source", source), ("target", target)] {
        if !set.has_colours() {
            return Err(RegistrationError::Missing { cloud, what: "colours" });
        }
    }
    let tree = KdTree::build(&target.points);
    let gradients = colour_gradients(target, &tree, options.gradient_radius, options.gradient_max_nn);
    let (wg, wc) = (options.lambda_geometric.sqrt(), (1.0 - options.lambda_geometric).sqrt());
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
            let (p, n, d) = (target.points[j], target.normals[j], gradients[j]);
            let off = (s - p).dot(&n);
            let r_geo = off;
            let on_plane = s - n * off;
            let r_col = intensity(&target.colours[j]) + d.dot(&(on_plane - p)) - intensity(&source.colours[i]);
            let m = d - n * d.dot(&n);
            for (g, r, w) in [(n, r_geo, wg), (m, r_col, wc)] {
                let rot = s.coords.cross(&g);
                let jac = Vector6::new(rot.x, rot.y, rot.z, g.x, g.y, g.z) * w;
                jtj += jac * jac.transpose();
                jtr += jac * (r * w);
            }
        }
        (jtj, jtr)
    }))
}
