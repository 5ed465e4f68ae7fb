//! The axis of a tool (its handle direction) and of a part (from its functional region).
//!
//! A tool's axis is the principal direction of its `grasp` points (eqs. 5.28–5.30), as the
//! thesis writes it, with the handle's end faces left out: a handle's side has normals across
//! its axis, an end face's normal runs along it, and in a partial view an end face is a lopsided
//! disc that tilts the principal direction. The direction is a robust line fit ([`fit_line`]).
//!
//! A part's axis: PCA of the whole part goes sideways on stubby parts (a bolt whose head is as
//! wide as its visible shaft is long). So it comes from the functional region and what holds it:
//!
//! - the **head plane**: a struck part's functional face (a nail head), or for a screwed part
//!   the largest plane among its other points around the functional region (a bolt's or a
//!   screw's head top), whose outward normal is the axis;
//! - the **faces around the axis**: a bolt head's flats, whose normals are all across it;
//! - the **shaft line**: a line fit of the part's points beyond the head, where they are
//!   elongated;
//! - PCA of the whole part only where the part is elongated and nothing else spoke.
//!
//! The estimates that agree are fused by their uncertainties ([`fuse_directions`]); the axis is
//! oriented by the head plane's outward normal, else by eq. 5.34 from the part's centroid
//! towards the functional region.

use nalgebra::{Matrix3, Point3, SymmetricEigen, Unit, Vector3};

use super::faces::{Face, segment_faces};
use super::fit::{DirectionEstimate, fit_line, fuse_directions};
use super::structure::Region;
use super::{AffordanceCloud, AffordanceLabel, GeometryError, GeometryOptions, Pca, orient};

/// Point normals within this angle of the axis mark a handle's end face.
const END_FACE_DEG: f64 = 45.0;
/// A shaft or body is elongated when it is this many times longer than wide.
const ELONGATED: f64 = 3.0;
/// Faces whose normals are within this of square to an axis are around it.
const AROUND_DEG: f64 = 30.0;

/// The handle direction of a tool from its `grasp` points (sign arbitrary).
pub fn handle_axis(
    points: &[Point3<f64>],
    normals: &[Unit<Vector3<f64>>],
    what: &str,
) -> Result<DirectionEstimate, GeometryError> {
    let pca = Pca::of(points).ok_or_else(|| GeometryError::CoincidentPoints { what: what.to_string() })?;
    let [l1, l2, _] = pca.eigenvalues;
    if l1 - l2 <= super::AXIS_SEPARATION * l1 {
        return Err(GeometryError::NoDominantAxis { what: what.to_string(), lambda1: l1, lambda2: l2 });
    }
    let mut axis = pca.axes[0];
    let mut kept: Vec<Point3<f64>> = points.to_vec();
    let end_face = END_FACE_DEG.to_radians().cos();
    for _ in 0..2 {
        let side: Vec<Point3<f64>> =
            points.iter().zip(normals).filter(|(_, n)| n.dot(&axis).abs() < end_face).map(|(p, _)| *p).collect();
        if side.len() < 10.max(points.len() / 4) {
            break;
        }
        let Some(line) = fit_line(&side) else { break };
        axis = line.direction;
        kept = side;
    }
    let line = fit_line(&kept).ok_or_else(|| GeometryError::NoDominantAxis {
        what: what.to_string(),
        lambda1: l1,
        lambda2: l2,
    })?;
    Ok(DirectionEstimate {
        direction: line.direction,
        sigma: line.direction_sigma(),
        source: "handle line".into(),
        points: kept.len(),
    })
}

/// A part's axis, oriented out of the part through its functional region.
pub fn part_axis(
    cloud: &AffordanceCloud,
    function: AffordanceLabel,
    region: &Region,
    functional_faces: &[Face],
    options: &GeometryOptions,
    what: &str,
) -> Result<DirectionEstimate, GeometryError> {
    let mut estimates: Vec<DirectionEstimate> = Vec::new();
    let mut outward: Option<Vector3<f64>> = None;
    let others: Vec<(Point3<f64>, Unit<Vector3<f64>>)> = cloud
        .points()
        .iter()
        .zip(cloud.normals())
        .zip(cloud.labels())
        .filter(|(_, l)| **l != function)
        .map(|((p, n), _)| (*p, *n))
        .collect();
    let reach = region.radius * 1.5 + 0.002;

    // The head plane.
    let head = if function == AffordanceLabel::Hammer {
        functional_faces.first().map(|f| (f.plane.normal, f.plane.normal_sigma(), f.indices.len(), "head plane"))
    } else {
        let near: Vec<usize> = (0..others.len()).filter(|&i| (others[i].0 - region.centroid).norm() <= reach).collect();
        let points: Vec<Point3<f64>> = near.iter().map(|&i| others[i].0).collect();
        let normals: Vec<Unit<Vector3<f64>>> = near.iter().map(|&i| others[i].1).collect();
        // The head's top: a plane with the functional region behind it (a bolt's flats, a
        // screw's slot lie under it), not one that cuts through it (a shaft's facet).
        let functional: Vec<Point3<f64>> =
            cloud.points().iter().zip(cloud.labels()).filter(|(_, l)| **l == function).map(|(p, _)| *p).collect();
        // Of the planes with the region behind them, the one the region lies closest to (a
        // slot lies just under the head's top, a cylinder's side facet is a radius away).
        let near = segment_faces(&points, &normals, options.face_angle_threshold, 10.max(options.min_face_points));
        near.into_iter()
            .filter(|f| f.plane.normal_sigma() < 15f64.to_radians())
            .filter(|f| {
                let behind = functional.iter().filter(|p| f.plane.distance(p) < 2.0 * f.plane.scale).count();
                behind as f64 >= 0.8 * functional.len() as f64
            })
            .map(|f| {
                let mut d: Vec<f64> = functional.iter().map(|p| f.plane.distance(p).abs()).collect();
                (super::fit::median(&mut d), f)
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, f)| (f.plane.normal, f.plane.normal_sigma(), f.indices.len(), "head plane"))
    };
    if let Some((normal, sigma, points, source)) = head {
        outward = Some(normal.into_inner());
        estimates.push(DirectionEstimate { direction: normal, sigma, source: source.into(), points });
    }

    // The faces around the axis: square to the head plane when there is one.
    if function == AffordanceLabel::Screw {
        let around: Vec<&Face> = functional_faces
            .iter()
            .filter(|f| {
                outward
                    .is_none_or(|o| f.plane.normal.dot(&Unit::new_normalize(o)).abs() < AROUND_DEG.to_radians().sin())
            })
            .collect();
        if let Some(e) = null_direction(&around) {
            estimates.push(e);
        }
    }

    // The shaft line: the part's points beyond the head.
    let beyond: Vec<Point3<f64>> =
        others.iter().filter(|(p, _)| (p - region.centroid).norm() > reach).map(|(p, _)| *p).collect();
    if beyond.len() >= 10
        && let Some(line) = fit_line(&beyond)
        && line.elongation() >= ELONGATED
    {
        estimates.push(DirectionEstimate {
            direction: line.direction,
            sigma: line.direction_sigma(),
            source: "shaft line".into(),
            points: beyond.len(),
        });
    }

    // PCA of the whole part, only where it is elongated and nothing else spoke.
    if estimates.is_empty()
        && let Some(line) = fit_line(cloud.points())
        && line.elongation() >= ELONGATED
    {
        estimates.push(DirectionEstimate {
            direction: line.direction,
            sigma: line.direction_sigma(),
            source: "part PCA".into(),
            points: cloud.len(),
        });
    }
    let fused = fuse_directions(&estimates).ok_or_else(|| GeometryError::NoPartAxis { what: what.to_string() })?;
    // Out of the part: along the head plane's outward normal where one was found, else from the
    // shaft towards the head, else (eq. 5.34) from the part's centroid towards its functional
    // region.
    let shaft = (beyond.len() >= 10).then(|| super::mean(beyond.iter()));
    let direction = match (outward, shaft) {
        (Some(o), _) if fused.direction.dot(&Unit::new_normalize(o)).abs() > 0.7 => orient(fused.direction, &o),
        (_, Some(s)) => orient(fused.direction, &(region.centroid - s)),
        _ => orient(fused.direction, &(region.centroid - super::mean(cloud.points().iter()))),
    };
    Ok(DirectionEstimate { direction, ..fused })
}

/// The direction square to every face normal (the smallest eigenvector of Σ w·n nᵀ), for faces
/// around an axis; `None` unless two of them are at least 20° apart.
fn null_direction(faces: &[&Face]) -> Option<DirectionEstimate> {
    if faces.len() < 2 {
        return None;
    }
    let mut best_pair: Option<(f64, f64)> = None; // (sin of the angle, combined σ)
    let mut scatter = Matrix3::zeros();
    for (i, a) in faces.iter().enumerate() {
        let w = a.indices.len() as f64;
        scatter += a.plane.normal.into_inner() * a.plane.normal.transpose() * w;
        for b in &faces[i + 1..] {
            let sin = a.plane.normal.cross(&b.plane.normal).norm();
            let sigma = (a.plane.normal_sigma().powi(2) + b.plane.normal_sigma().powi(2)).sqrt();
            if sin > 20f64.to_radians().sin() && best_pair.is_none_or(|(_, s)| sigma / sin < s) {
                best_pair = Some((sin, sigma / sin));
            }
        }
    }
    let (_, sigma) = best_pair?;
    let eigen = SymmetricEigen::new(scatter);
    let smallest = (0..3).min_by(|&a, &b| eigen.eigenvalues[a].total_cmp(&eigen.eigenvalues[b]))?;
    let direction = Unit::new_normalize(eigen.eigenvectors.column(smallest).into_owned());
    Some(DirectionEstimate {
        direction,
        sigma,
        source: "faces around the axis".into(),
        points: faces.iter().map(|f| f.indices.len()).sum(),
    })
}
