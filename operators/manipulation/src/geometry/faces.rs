//! Contact faces of a functional region: eq. 5.26 decided on fitted planes.
//!
//! Eq. 5.26 splits the functional points into faces whose normals are more than θ_threshold
//! apart. Which normals? Compared on *point* normals (or on means of them), the test fails on
//! sensor data: normals estimated from a few millimetres of noisy neighbourhood scatter 50–60°
//! on a flat 1 cm nail head, so clusters of them look like separate faces although planes fitted
//! to their points agree within a few degrees. Here point normals only propose clusters; each
//! cluster gets a robust plane ([`fit_plane`]), points move to the plane that explains them
//! best (distance and normal together, a k-planes refinement), and clusters whose fitted planes
//! are within θ_threshold of each other are merged: the normals eq. 5.26 compares are the
//! fitted planes' (eq. 5.33), oriented by the points' normals (eq. 5.34).

use nalgebra::{Point3, Unit, Vector3};

use super::fit::{PlaneFit, fit_plane_near, median};

/// Point normals within this angle of a proposal's direction join its cluster.
const PROPOSAL_ANGLE_DEG: f64 = 25.0;
/// At most this many clusters are proposed.
const MAX_PROPOSALS: usize = 12;
/// Rounds of the k-planes refinement.
const REFINE_ROUNDS: usize = 4;
/// A cluster whose residual scale exceeds the largest face's by this factor is not a face.
const NOT_PLANAR: f64 = 2.5;
/// An absorption that raises a face's residual scale by more than this bends the face.
const STILL_PLANAR: f64 = 1.25;
/// A plane this far from a face's (up to 180°) faces the other way: a plate's other side.
const OTHER_SIDE_DEG: f64 = 150.0;

/// One face: the indices of its points (into the input) and its fitted plane, whose normal is
/// oriented like the points' normals.
#[derive(Clone, Debug, PartialEq)]
pub struct Face {
    pub indices: Vec<usize>,
    pub plane: PlaneFit,
}

/// Splits `points` (with oriented `normals`) into planar faces; faces whose fitted normals are
/// within `merge_angle` (rad) are one face (eq. 5.26). Faces of fewer than `min_points` points
/// are dropped. Largest first.
pub fn segment_faces(
    points: &[Point3<f64>],
    normals: &[Unit<Vector3<f64>>],
    merge_angle: f64,
    min_points: usize,
) -> Vec<Face> {
    let min_points = min_points.max(3);
    if points.len() < min_points {
        return vec![];
    }
    let mut labels = propose(normals, min_points);
    let mut faces: Vec<Face> = Vec::new();
    for round in 0..=REFINE_ROUNDS {
        let refined = fit_clusters(points, normals, &labels, min_points);
        if refined.is_empty() {
            break;
        }
        faces = refined;
        if round == REFINE_ROUNDS {
            break;
        }
        labels = reassign(points, normals, &faces);
    }
    // Merge the two faces whose planes agree best while they agree within the threshold.
    loop {
        let mut best: Option<(f64, usize, usize)> = None;
        for a in 0..faces.len() {
            for b in a + 1..faces.len() {
                let angle = faces[a].plane.normal.dot(&faces[b].plane.normal).clamp(-1.0, 1.0).acos();
                if angle <= merge_angle && best.is_none_or(|(x, _, _)| angle < x) {
                    best = Some((angle, a, b));
                }
            }
        }
        let Some((_, a, b)) = best else { break };
        let mut indices = faces[a].indices.clone();
        indices.extend_from_slice(&faces[b].indices);
        indices.sort_unstable();
        match face_of(points, normals, indices) {
            Some(merged) => {
                faces.remove(b);
                faces[a] = merged;
            }
            None => break,
        }
    }
    absorb_fragments(points, normals, &mut faces);
    dissolve_explained(points, normals, &mut faces);
    // A cluster whose points scatter off its plane far more than the largest face's do is not
    // a face at this noise: flying pixels, a curved patch.
    let noise = faces.iter().max_by_key(|f| f.indices.len()).map_or(0.0, |f| f.plane.scale);
    faces.retain(|f| f.indices.len() >= min_points && f.plane.scale <= NOT_PLANAR * noise.max(2e-4));
    faces.sort_by(|a, b| b.indices.len().cmp(&a.indices.len()));
    faces
}

/// A cluster most of whose points lie on other faces (each within 2.5 σ of one of their planes
/// and within the rectangle that face spans in it) is not a face of its own: it is made of the rims of its
/// neighbours, where the estimated normals lean towards the next surface (the band along a
/// hexagon's top edge, whose normals point up, fits a plane of its own). Its points go to the
/// faces that explain them, each larger than it.
fn dissolve_explained(points: &[Point3<f64>], normals: &[Unit<Vector3<f64>>], faces: &mut Vec<Face>) {
    // A face reaches over the rectangle its own points span in its plane, and 1 mm beyond.
    let extent = |f: &Face| {
        let mut bounds = [(0.0, 0.0); 2];
        for (k, bound) in bounds.iter_mut().enumerate() {
            let mut c: Vec<f64> =
                f.indices.iter().map(|&i| (points[i] - f.plane.centroid).dot(&f.plane.in_plane[k])).collect();
            c.sort_by(f64::total_cmp);
            let at = |q: f64| c[((c.len() - 1) as f64 * q).round() as usize];
            *bound = (at(0.02) - 0.001, at(0.98) + 0.001);
        }
        bounds
    };
    let within = |f: &Face, bounds: &[(f64, f64); 2], p: &Point3<f64>| {
        (0..2).all(|k| {
            let c = (p - f.plane.centroid).dot(&f.plane.in_plane[k]);
            c >= bounds[k].0 && c <= bounds[k].1
        })
    };
    'again: loop {
        faces.sort_by(|a, b| b.indices.len().cmp(&a.indices.len()));
        let extents: Vec<[(f64, f64); 2]> = faces.iter().map(|f| extent(f)).collect();
        for k in (0..faces.len()).rev() {
            let mut moves: Vec<(usize, usize)> = Vec::new();
            for &i in &faces[k].indices {
                let best = (0..faces.len())
                    .filter(|&g| g != k)
                    .filter(|&g| normals[i].dot(&faces[g].plane.normal) > -0.2)
                    .filter(|&g| within(&faces[g], &extents[g], &points[i]))
                    .map(|g| (faces[g].plane.distance(&points[i]).abs() / faces[g].plane.scale.max(1e-4), g))
                    .filter(|(d, _)| *d <= 2.5)
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                if let Some((_, g)) = best {
                    moves.push((i, g));
                }
            }
            // Only into larger faces: a large face is not the rim of smaller ones.
            let receivers_larger = moves.iter().all(|&(_, g)| faces[g].indices.len() > faces[k].indices.len());
            if faces.len() < 2 || !receivers_larger || (moves.len() as f64) < 0.7 * faces[k].indices.len() as f64 {
                continue;
            }
            let mut grown: Vec<Vec<usize>> = faces.iter().map(|f| f.indices.clone()).collect();
            for (i, g) in moves {
                grown[g].push(i);
            }
            grown.remove(k);
            let mut next = Vec::with_capacity(grown.len());
            for mut indices in grown {
                indices.sort_unstable();
                match face_of(points, normals, indices) {
                    Some(f) => next.push(f),
                    None => return,
                }
            }
            *faces = next;
            continue 'again;
        }
        return;
    }
}

/// A cluster at most a third the size of a face whose points lie on that face's plane (median
/// distance within 2.5 σ of its residuals) is part of it: the tails of noisy normals on one flat
/// face, or its rim, where the estimated normals lean towards the neighbouring face; their own
/// fitted planes are as noisy as they are few. The other side of a plate (a plane parallel to
/// the face, facing the other way, a thickness off it) and a hexagon's flats (off each other's
/// planes) stay apart; a cluster facing the other way *in* the face is the face seen with its
/// normals flipped and joins it.
fn absorb_fragments(points: &[Point3<f64>], normals: &[Unit<Vector3<f64>>], faces: &mut Vec<Face>) {
    let mut refused: Vec<Vec<usize>> = Vec::new();
    loop {
        faces.sort_by(|a, b| b.indices.len().cmp(&a.indices.len()));
        let mut best: Option<(f64, usize, usize)> = None;
        for small in (1..faces.len()).rev() {
            for large in 0..small {
                let host = &faces[large];
                let other_side = faces[small].plane.normal.dot(&host.plane.normal) < OTHER_SIDE_DEG.to_radians().cos();
                if faces[small].indices.len() * 3 > host.indices.len() || refused.contains(&faces[small].indices) {
                    continue;
                }
                let mut d: Vec<f64> =
                    faces[small].indices.iter().map(|&i| host.plane.distance(&points[i]).abs()).collect();
                let fit = median(&mut d) / host.plane.scale.max(1e-4);
                // A plane facing the other way is the other side of a plate unless it lies in
                // the face itself (the same surface with its normals estimated flipped).
                let limit = if other_side { 1.0 } else { 2.5 };
                if fit <= limit && best.is_none_or(|(f, _, _)| fit < f) {
                    best = Some((fit, small, large));
                }
            }
        }
        let Some((_, small, large)) = best else { return };
        let mut indices = faces[large].indices.clone();
        indices.extend_from_slice(&faces[small].indices);
        indices.sort_unstable();
        match face_of(points, normals, indices) {
            Some(merged) if merged.plane.scale <= STILL_PLANAR * faces[large].plane.scale => {
                faces[large] = merged;
                faces.remove(small);
            }
            // Absorbing it would bend the face: leave it out of the running.
            Some(_) => refused.push(faces[small].indices.clone()),
            None => return,
        }
    }
}

/// Proposals by the modes of the normals: the normal with the most others within 25° gives a
/// cluster, its members are set aside, and so on; every point then joins the nearest mode.
fn propose(normals: &[Unit<Vector3<f64>>], min_points: usize) -> Vec<usize> {
    let cos = PROPOSAL_ANGLE_DEG.to_radians().cos();
    let mut free: Vec<usize> = (0..normals.len()).collect();
    let mut modes: Vec<Unit<Vector3<f64>>> = Vec::new();
    while free.len() >= min_points && modes.len() < MAX_PROPOSALS {
        // Candidates: an evenly spaced subset of the free normals.
        let step = (free.len() / 200).max(1);
        let (count, centre) = free
            .iter()
            .step_by(step)
            .map(|&c| (free.iter().filter(|&&j| normals[j].dot(&normals[c]) >= cos).count(), c))
            .max_by_key(|(count, _)| *count)
            .unwrap_or((0, free[0]));
        if count < min_points {
            break;
        }
        let members: Vec<usize> = free.iter().copied().filter(|&j| normals[j].dot(&normals[centre]) >= cos).collect();
        let sum: Vector3<f64> = members.iter().map(|&j| normals[j].into_inner()).sum();
        modes.push(Unit::try_new(sum, 1e-12).unwrap_or(normals[centre]));
        free.retain(|j| normals[*j].dot(&normals[centre]) < cos);
    }
    if modes.is_empty() {
        return vec![0; normals.len()];
    }
    normals
        .iter()
        .map(|n| (0..modes.len()).max_by(|&a, &b| n.dot(&modes[a]).total_cmp(&n.dot(&modes[b]))).unwrap_or(0))
        .collect()
}

/// The face of `indices`: a robust plane oriented like the points' normals (eq. 5.34).
pub(crate) fn face_of(points: &[Point3<f64>], normals: &[Unit<Vector3<f64>>], indices: Vec<usize>) -> Option<Face> {
    let members: Vec<Point3<f64>> = indices.iter().map(|&i| points[i]).collect();
    let mean: Vector3<f64> = indices.iter().map(|&i| normals[i].into_inner()).sum();
    let mut plane = fit_plane_near(&members, Unit::try_new(mean, 1e-9).as_ref())?;
    if plane.normal.dot(&mean) < 0.0 {
        plane.normal = -plane.normal;
    }
    Some(Face { indices, plane })
}

fn fit_clusters(
    points: &[Point3<f64>],
    normals: &[Unit<Vector3<f64>>],
    labels: &[usize],
    min_points: usize,
) -> Vec<Face> {
    // Points left out by `reassign` carry `usize::MAX`; they belong to no cluster.
    let clusters = labels.iter().filter(|l| **l != usize::MAX).copied().max().map_or(0, |m| m + 1);
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); clusters];
    for (i, &l) in labels.iter().enumerate() {
        if l < clusters {
            members[l].push(i);
        }
    }
    members
        .into_iter()
        .filter(|m| m.len() >= min_points.min(3).max(3))
        .filter_map(|m| face_of(points, normals, m))
        .collect()
}

/// Each point to the face that explains it best: squared residual over the face's scale plus
/// squared normal angle over the typical normal scatter. A point whose normal faces away from
/// every plane (more than 90°) is left out (label `usize::MAX`).
fn reassign(points: &[Point3<f64>], normals: &[Unit<Vector3<f64>>], faces: &[Face]) -> Vec<usize> {
    let mut angles: Vec<f64> = Vec::new();
    for face in faces {
        for &i in &face.indices {
            angles.push(normals[i].dot(&face.plane.normal).clamp(-1.0, 1.0).acos());
        }
    }
    let normal_scale = (1.25 * median(&mut angles)).max(10f64.to_radians());
    (0..points.len())
        .map(|i| {
            let mut best = (f64::INFINITY, usize::MAX);
            for (k, face) in faces.iter().enumerate() {
                let cos = normals[i].dot(&face.plane.normal);
                if cos <= 0.0 {
                    continue;
                }
                let d = face.plane.distance(&points[i]) / face.plane.scale.max(3e-4);
                let a = cos.clamp(-1.0, 1.0).acos() / normal_scale;
                let cost = d * d + a * a;
                if cost < best.0 {
                    best = (cost, k);
                }
            }
            best.1
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluation::random::Rng;

    /// Points on a square patch of plane `n` through `c`, ±`half` along two in-plane axes, with
    /// noise `sigma` along the normal and point normals scattered by about `scatter_deg`.
    fn patch(
        rng: &mut Rng,
        c: [f64; 3],
        n: [f64; 3],
        half: f64,
        count: usize,
        sigma: f64,
        scatter_deg: f64,
    ) -> (Vec<Point3<f64>>, Vec<Unit<Vector3<f64>>>) {
        let n = Unit::new_normalize(Vector3::from(n));
        let u = Unit::new_normalize(n.cross(&if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() }));
        let v = n.cross(&u);
        (0..count)
            .map(|_| {
                let p = Point3::from(Vector3::from(c))
                    + u.into_inner() * rng.uniform(-half, half)
                    + v * rng.uniform(-half, half)
                    + n.into_inner() * sigma * rng.normal();
                let t = scatter_deg.to_radians() * 0.7;
                let pn = Unit::new_normalize(n.into_inner() + u.into_inner() * t * rng.normal() + v * t * rng.normal());
                (p, pn)
            })
            .unzip()
    }

    #[test]
    fn a_noisy_flat_head_is_one_face() {
        // A 1 cm nail head with 1 mm noise and normals scattered by ~55°: eq. 5.26 on point
        // normals would see several faces; the fitted planes agree.
        let mut rng = Rng::new(11);
        let (p, n) = patch(&mut rng, [0.0; 3], [0.0, 0.0, 1.0], 0.005, 150, 0.001, 55.0);
        let faces = segment_faces(&p, &n, 30f64.to_radians(), 3);
        assert_eq!(faces.len(), 1, "{:?}", faces.iter().map(|f| f.indices.len()).collect::<Vec<_>>());
        assert!(faces[0].indices.len() > 140);
        assert!(faces[0].plane.normal.z > 0.98, "{:?}", faces[0].plane.normal);
    }

    #[test]
    fn opposite_and_adjacent_faces_stay_apart() {
        let mut rng = Rng::new(12);
        // Two sides of a 5 mm plate (normals ±z) and a hexagon's two neighbouring flats (60°).
        let (mut p, mut n) = patch(&mut rng, [0.0, 0.0, 0.0025], [0.0, 0.0, 1.0], 0.01, 200, 0.0008, 30.0);
        let (p2, n2) = patch(&mut rng, [0.0, 0.0, -0.0025], [0.0, 0.0, -1.0], 0.01, 200, 0.0008, 30.0);
        p.extend(p2);
        n.extend(n2);
        let faces = segment_faces(&p, &n, 30f64.to_radians(), 3);
        assert_eq!(faces.len(), 2);
        assert!(faces[0].plane.normal.dot(&faces[1].plane.normal) < -0.99);

        let a = 60f64.to_radians();
        let (mut p, mut n) = patch(&mut rng, [0.008, 0.0, 0.0], [1.0, 0.0, 0.0], 0.004, 120, 0.0005, 20.0);
        let (p2, n2) =
            patch(&mut rng, [0.008 * a.cos(), 0.008 * a.sin(), 0.0], [a.cos(), a.sin(), 0.0], 0.004, 120, 0.0005, 20.0);
        p.extend(p2);
        n.extend(n2);
        let faces = segment_faces(&p, &n, 30f64.to_radians(), 3);
        assert_eq!(faces.len(), 2);
        let between = faces[0].plane.normal.dot(&faces[1].plane.normal).acos().to_degrees();
        assert!((between - 60.0).abs() < 4.0, "{between}");
    }
}

/// Faces around a known direction `around` (a part's axis, the normal of a tool's plane): faces
/// whose normals are square to it, found in the plane across it, where each is a line.
///
/// Projected along the direction, the noise along it (and the band of normals that lean into it
/// at a rim) drops out, and two flats of a hexagon or two jaws of a spanner are lines whose
/// normals are told apart by angle alone. Points whose normals lie within 45° of the direction
/// are left out. The lines are proposed by the modes of the normals' angles, refined as k-lines,
/// and merged where their normals are within `merge_angle` and their lines coincide. Each face
/// is returned as a plane containing the direction (its normal square to it).
pub fn faces_around(
    points: &[Point3<f64>],
    normals: &[Unit<Vector3<f64>>],
    around: &Unit<Vector3<f64>>,
    merge_angle: f64,
    min_points: usize,
) -> Vec<Face> {
    let min_points = min_points.max(3);
    let u = Unit::new_normalize(around.cross(&if around.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() }));
    let v = around.cross(&u);
    let keep: Vec<usize> =
        (0..points.len()).filter(|&i| normals[i].dot(around).abs() < 45f64.to_radians().cos()).collect();
    if keep.len() < min_points {
        return vec![];
    }
    let angle = |i: usize| normals[i].dot(&v).atan2(normals[i].dot(&u));
    let flat: Vec<Unit<Vector3<f64>>> =
        keep.iter().map(|&i| Unit::new_normalize(u.into_inner() * angle(i).cos() + v * angle(i).sin())).collect();
    let mut labels = propose(&flat, min_points);
    let line_of = |members: &[usize]| line_face(points, normals, around, members);
    let mut lines: Vec<Face> = Vec::new();
    for round in 0..=REFINE_ROUNDS {
        let clusters = labels.iter().filter(|l| **l != usize::MAX).copied().max().map_or(0, |m| m + 1);
        let mut members: Vec<Vec<usize>> = vec![Vec::new(); clusters];
        for (k, &l) in labels.iter().enumerate() {
            if l < clusters {
                members[l].push(keep[k]);
            }
        }
        let refined: Vec<Face> = members.iter().filter(|m| m.len() >= 3).filter_map(|m| line_of(m)).collect();
        if refined.is_empty() {
            break;
        }
        lines = refined;
        if round == REFINE_ROUNDS {
            break;
        }
        // k-lines: each point to the line that explains it best (distance, then normal angle).
        let mut spread: Vec<f64> = Vec::new();
        for f in &lines {
            for &i in &f.indices {
                spread.push(flat_normal(normals, around, i).dot(&f.plane.normal).clamp(-1.0, 1.0).acos());
            }
        }
        let normal_scale = (1.25 * median(&mut spread)).max(10f64.to_radians());
        labels = keep
            .iter()
            .map(|&i| {
                let n = flat_normal(normals, around, i);
                let mut best = (f64::INFINITY, usize::MAX);
                for (k, f) in lines.iter().enumerate() {
                    let cos = n.dot(&f.plane.normal);
                    if cos <= 0.0 {
                        continue;
                    }
                    let d = f.plane.distance(&points[i]) / f.plane.scale.max(3e-4);
                    let a = cos.clamp(-1.0, 1.0).acos() / normal_scale;
                    if d * d + a * a < best.0 {
                        best = (d * d + a * a, k);
                    }
                }
                best.1
            })
            .collect();
    }
    // Merge lines whose normals agree and that lie on one line.
    loop {
        let mut best: Option<(f64, usize, usize)> = None;
        for a in 0..lines.len() {
            for b in a + 1..lines.len() {
                let angle = lines[a].plane.normal.dot(&lines[b].plane.normal).clamp(-1.0, 1.0).acos();
                let offset = lines[a].plane.distance(&lines[b].plane.centroid).abs()
                    / lines[a].plane.scale.hypot(lines[b].plane.scale).max(3e-4);
                if angle <= merge_angle && offset <= 2.5 && best.is_none_or(|(x, _, _)| angle < x) {
                    best = Some((angle, a, b));
                }
            }
        }
        let Some((_, a, b)) = best else { break };
        let mut indices = lines[a].indices.clone();
        indices.extend_from_slice(&lines[b].indices);
        indices.sort_unstable();
        match line_of(&indices) {
            Some(merged) => {
                lines.remove(b);
                lines[a] = merged;
            }
            None => break,
        }
    }
    let noise = lines.iter().max_by_key(|f| f.indices.len()).map_or(0.0, |f| f.plane.scale);
    lines.retain(|f| f.indices.len() >= min_points && f.plane.scale <= NOT_PLANAR * noise.max(2e-4));
    lines.sort_by(|a, b| b.indices.len().cmp(&a.indices.len()));
    lines
}

/// The normal of point `i` with its component along `around` removed.
fn flat_normal(normals: &[Unit<Vector3<f64>>], around: &Unit<Vector3<f64>>, i: usize) -> Unit<Vector3<f64>> {
    let n = normals[i].into_inner();
    Unit::try_new(n - around.into_inner() * n.dot(around), 1e-9).unwrap_or(normals[i])
}

/// A face square to `around` through `members`: a robust line fit in the plane across
/// `around`, as a plane that contains `around`, oriented like the members' normals.
fn line_face(
    points: &[Point3<f64>],
    normals: &[Unit<Vector3<f64>>],
    around: &Unit<Vector3<f64>>,
    members: &[usize],
) -> Option<Face> {
    let flat: Vec<Point3<f64>> =
        members.iter().map(|&i| points[i] - around.into_inner() * points[i].coords.dot(around)).collect();
    let line = super::fit::fit_line(&flat)?;
    let mean: Vector3<f64> = members.iter().map(|&i| normals[i].into_inner()).sum();
    let mut normal = Unit::try_new(around.cross(&line.direction), 1e-9)?;
    if normal.dot(&mean) < 0.0 {
        normal = -normal;
    }
    // The centroid in 3-D (the line fit's weights, and the members' mean along `around`).
    let total: f64 = line.weights.iter().sum::<f64>().max(1e-12);
    let mut sum = Vector3::zeros();
    for (w, &i) in line.weights.iter().zip(members) {
        sum += points[i].coords * *w;
    }
    let centroid = Point3::from(sum / total);
    // In the plane across `around` the residuals are 1-D (median 0.6745 σ); `fit_line` scaled
    // them as 2-D distances (median 1.1774 σ).
    let scale = line.scale * 1.1774 / 0.6745;
    // The normal is square to `around` by construction: it cannot tilt towards it, as if the
    // face spread without end that way.
    let plane = PlaneFit {
        centroid,
        normal,
        scale,
        spread: [line.along, 1e6],
        in_plane: [line.direction, *around],
        support: line.support,
        weights: line.weights,
    };
    Some(Face { indices: members.to_vec(), plane })
}
