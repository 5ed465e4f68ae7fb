//! Fast Point Feature Histograms (Rusu, Blodow and Beetz 2009), as Open3D's
//! `compute_fpfh_feature`: 33 bins (3 angular features × 11 bins).
//!
//! For a point pair (p₁, n₁), (p₂, n₂) with `d = p₂ − p₁`, the Darboux frame is taken at the
//! point whose normal makes the smaller angle with the line (so the features do not depend on
//! the order): `u = n_s`, `v = u × d/|d|`, `w = u × v`; the features are `θ = atan2(w·n_t, u·n_t)`,
//! `α = v·n_t`, `φ = u·d/|d|`. A point's SPFH bins these over its neighbours (each 11-bin block
//! summing to 100); its FPFH adds the neighbours' SPFH weighted by 1/distance, then rescales
//! each block to 100 again.

use nalgebra::Vector3;
use rayon::prelude::*;

use super::feature_match::nearest_neighbours;
use super::kd_tree::Neighbours;
use super::{KdTree, PointSet, RegistrationError, check_distance};

pub const FPFH_BINS: usize = 33;

/// One 33-bin histogram per point of the cloud it was computed on.
#[derive(Clone, Debug, PartialEq)]
pub struct Fpfh {
    pub histograms: Vec<[f32; FPFH_BINS]>,
}

/// (θ, α, φ) of a point pair, or None for coincident points.
fn pair_features(p1: &Vector3<f64>, n1: &Vector3<f64>, p2: &Vector3<f64>, n2: &Vector3<f64>) -> Option<[f64; 3]> {
    let d = p2 - p1;
    let len = d.norm();
    if len < 1e-12 {
        return None;
    }
    let d = d / len;
    // The source is the point whose normal is more nearly along the line.
    let (ns, nt, d) = if n1.dot(&d).abs() >= n2.dot(&d).abs() { (n1, n2, d) } else { (n2, n1, -d) };
    let u = *ns;
    let v = u.cross(&d);
    let v_len = v.norm();
    if v_len < 1e-12 {
        // The normal is along the line: the frame's v is undefined; all angles 0 as in Open3D.
        return Some([0.0, 0.0, u.dot(&d)]);
    }
    let v = v / v_len;
    let w = u.cross(&v);
    Some([w.dot(nt).atan2(u.dot(nt)), v.dot(nt), u.dot(&d)])
}

fn bin(value: f64, lo: f64, hi: f64) -> usize {
    (((value - lo) / (hi - lo) * 11.0).floor().max(0.0) as usize).min(10)
}

/// FPFH of every point, with neighbours within `radius` (at most `max_nn`). Open3D's system
/// uses radius = 5 × voxel and `max_nn` = 100. Needs normals.
pub fn fpfh(cloud: &PointSet, radius: f64, max_nn: usize) -> Result<Fpfh, RegistrationError> {
    check_distance("radius", radius)?;
    if !cloud.has_normals() {
        return Err(RegistrationError::Missing { cloud: "feature", what: "normals" });
    }
    let tree = KdTree::build(&cloud.points);
    let neighbourhoods = Neighbourhoods::search(&tree, &cloud.points, max_nn + 1, radius);
    let spfh: Vec<[f64; FPFH_BINS]> = (0..cloud.len())
        .into_par_iter()
        .map(|i| {
            let (p, n) = (cloud.points[i].coords, cloud.normals[i]);
            let mut h = [0.0; FPFH_BINS];
            let others = || neighbourhoods.of(i).iter().map(|x| x.1 as usize).filter(|&j| j != i);
            let count = others().count();
            if count == 0 {
                return h;
            }
            let increment = 100.0 / count as f64;
            for j in others() {
                if let Some([theta, alpha, phi]) = pair_features(&p, &n, &cloud.points[j].coords, &cloud.normals[j]) {
                    h[bin(theta, -std::f64::consts::PI, std::f64::consts::PI)] += increment;
                    h[11 + bin(alpha, -1.0, 1.0)] += increment;
                    h[22 + bin(phi, -1.0, 1.0)] += increment;
                }
            }
            h
        })
        .collect();
    let histograms = (0..cloud.len())
        .into_par_iter()
        .map(|i| {
            let mut h = spfh[i];
            for &(d2, j) in neighbourhoods.of(i) {
                let j = j as usize;
                if j == i || d2 <= 0.0 {
                    continue;
                }
                let w = 1.0 / d2.sqrt();
                for b in 0..FPFH_BINS {
                    h[b] += w * spfh[j][b];
                }
            }
            let mut out = [0.0f32; FPFH_BINS];
            for block in 0..3 {
                let sum: f64 = h[block * 11..block * 11 + 11].iter().sum();
                if sum > 0.0 {
                    for b in block * 11..block * 11 + 11 {
                        out[b] = (h[b] * 100.0 / sum) as f32;
                    }
                }
            }
            out
        })
        .collect();
    Ok(Fpfh { histograms })
}

/// Every point's neighbours (squared distance, index; nearest first) in one flat array:
/// point `i`'s are `entries[starts[i]..starts[i + 1]]`. One allocation per batch of points
/// instead of one per point.
struct Neighbourhoods {
    starts: Vec<usize>,
    entries: Neighbours,
}

impl Neighbourhoods {
    /// Points searched per rayon task, each task reusing one k-NN buffer.
    const POINTS_PER_TASK: usize = 256;

    fn search(tree: &KdTree<'_>, points: &[nalgebra::Point3<f64>], k: usize, radius: f64) -> Neighbourhoods {
        // Per batch: each point's neighbour count, and the neighbours one after another.
        let batches: Vec<(Vec<usize>, Neighbours)> = points
            .par_chunks(Self::POINTS_PER_TASK)
            .map(|batch| {
                let (mut counts, mut entries, mut found) = (Vec::with_capacity(batch.len()), Vec::new(), Vec::new());
                for p in batch {
                    tree.knn_into(p, k, radius, &mut found);
                    counts.push(found.len());
                    entries.extend_from_slice(&found);
                }
                (counts, entries)
            })
            .collect();
        let mut starts = Vec::with_capacity(points.len() + 1);
        starts.push(0);
        let mut entries = Vec::with_capacity(batches.iter().map(|b| b.1.len()).sum());
        for (counts, batch) in batches {
            for count in counts {
                starts.push(starts[starts.len() - 1] + count);
            }
            entries.extend_from_slice(&batch);
        }
        Neighbourhoods { starts, entries }
    }

    fn of(&self, i: usize) -> &[(f64, u32)] {
        &self.entries[self.starts[i]..self.starts[i + 1]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    use crate::registration::test_clouds::room_cloud;

    #[test]
    fn features_do_not_change_under_a_rigid_motion_and_differ_between_plane_and_corner() {
        let cloud = room_cloud(0.08);
        let motion =
            Isometry3::from_parts(Translation3::new(0.4, -0.2, 1.0), UnitQuaternion::from_euler_angles(0.3, -0.5, 0.8));
        let moved = cloud.transformed(&motion);
        let (a, b) = (fpfh(&cloud, 0.25, 200).unwrap(), fpfh(&moved, 0.25, 200).unwrap());
        for (ha, hb) in a.histograms.iter().zip(&b.histograms) {
            for (x, y) in ha.iter().zip(hb) {
                assert!((x - y).abs() < 1e-3, "{x} vs {y}");
            }
            for block in 0..3 {
                let sum: f32 = ha[block * 11..block * 11 + 11].iter().sum();
                assert!(sum == 0.0 || (sum - 100.0).abs() < 1e-3, "block sums to {sum}");
            }
        }
        // Histograms vary over the cloud (planes vs edges): not all equal to the first.
        let first = a.histograms[0];
        let distinct =
            a.histograms.iter().filter(|h| h.iter().zip(&first).map(|(x, y)| (x - y).abs()).sum::<f32>() > 20.0);
        assert!(distinct.count() > a.histograms.len() / 10);
    }

    #[test]
    fn flat_neighbourhoods_are_each_points_own_search() {
        let cloud = room_cloud(0.05);
        let tree = KdTree::build(&cloud.points);
        let flat = Neighbourhoods::search(&tree, &cloud.points, 101, 0.25);
        assert!(cloud.len() > Neighbourhoods::POINTS_PER_TASK, "spans several batches");
        assert_eq!(flat.starts.len(), cloud.len() + 1);
        let mut found = Vec::new();
        for (i, p) in cloud.points.iter().enumerate() {
            tree.knn_into(p, 101, 0.25, &mut found);
            assert_eq!(flat.of(i), &found[..], "point {i}");
        }
        let none = Neighbourhoods::search(&tree, &[], 101, 0.25);
        assert_eq!((none.starts, none.entries.len()), (vec![0], 0));
    }

    #[test]
    fn a_cloud_without_normals_is_refused() {
        let cloud = PointSet { points: vec![nalgebra::Point3::origin()], ..PointSet::default() };
        assert!(matches!(fpfh(&cloud, 0.25, 10), Err(RegistrationError::Missing { what: "normals", .. })));
    }
}

impl Fpfh {
    /// For each histogram of `self`, the index of the nearest one in `other` (squared Euclidean
    /// distance, exact; the first on ties; 0 when `other` is empty). The feature matching of
    /// RANSAC and of FGR; see [`super::feature_match`] for how.
    pub(crate) fn nearest_in(&self, other: &Fpfh) -> Vec<usize> {
        nearest_neighbours(&self.histograms, &other.histograms)
    }
}

/// splitmix64: a seeded, reproducible index sampler for RANSAC's draws and FGR's tuple test.
pub(crate) struct SplitMix64(pub(crate) u64);

impl SplitMix64 {
    /// A pseudo-random index in `0..n` (`n` > 0).
    pub(crate) fn below(&mut self, n: usize) -> usize {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) % n as u64) as usize
    }
}
