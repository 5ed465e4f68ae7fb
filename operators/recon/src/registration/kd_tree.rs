//! A static 3-D k-d tree over a point slice: nearest neighbour, k nearest within a radius.
//!
//! Implicit layout: the tree is a permutation of point indices where each range `[lo, hi)`
//! splits at its middle element along the axis of largest spread, so no node objects are
//! allocated; ranges of at most [`LEAF`] points are scanned linearly.

use nalgebra::Point3;

const LEAF: usize = 8;

pub(crate) struct KdTree<'a> {
    points: &'a [Point3<f64>],
    order: Vec<u32>,
    /// The split axis of the range whose middle is at this position in `order`.
    axis: Vec<u8>,
}

/// Up to `k` neighbours, nearest first: (squared distance, point index).
pub(crate) type Neighbours = Vec<(f64, u32)>;

impl<'a> KdTree<'a> {
    pub fn build(points: &'a [Point3<f64>]) -> KdTree<'a> {
        let mut tree = KdTree { points, order: (0..points.len() as u32).collect(), axis: vec![0; points.len()] };
        tree.split(0, points.len());
        tree
    }

    fn split(&mut self, lo: usize, hi: usize) {
        if hi - lo <= LEAF {
            return;
        }
        let (mut min, mut max) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for &i in &self.order[lo..hi] {
            let p = &self.points[i as usize];
            for k in 0..3 {
                min[k] = min[k].min(p[k]);
                max[k] = max[k].max(p[k]);
            }
        }
        let axis = (0..3).max_by(|&a, &b| (max[a] - min[a]).total_cmp(&(max[b] - min[b]))).unwrap_or(0);
        let mid = (lo + hi) / 2;
        let points = self.points;
        self.order[lo..hi]
            .select_nth_unstable_by(mid - lo, |&a, &b| points[a as usize][axis].total_cmp(&points[b as usize][axis]));
        self.axis[mid] = axis as u8;
        self.split(lo, mid);
        self.split(mid + 1, hi);
    }

    /// The nearest point within `max_distance`, as (squared distance, index).
    pub fn nearest(&self, query: &Point3<f64>, max_distance: f64) -> Option<(f64, u32)> {
        let mut best = Vec::with_capacity(1);
        self.knn_into(query, 1, max_distance, &mut best);
        best.first().copied()
    }

    /// The `k` nearest points within `radius`, nearest first, into `out` (cleared first).
    pub fn knn_into(&self, query: &Point3<f64>, k: usize, radius: f64, out: &mut Neighbours) {
        out.clear();
        if k == 0 || self.points.is_empty() {
            return;
        }
        let mut worst = radius * radius;
        self.search(0, self.points.len(), query, k, &mut worst, out);
    }

    fn offer(&self, i: u32, query: &Point3<f64>, k: usize, worst: &mut f64, out: &mut Neighbours) {
        let d2 = (self.points[i as usize] - query).norm_squared();
        if d2 > *worst {
            return;
        }
        let at = out.partition_point(|&(d, _)| d <= d2);
        if out.len() == k {
            if at == k {
                return;
            }
            out.pop();
        }
        out.insert(at, (d2, i));
        if out.len() == k {
            *worst = out[k - 1].0;
        }
    }

    fn search(&self, lo: usize, hi: usize, query: &Point3<f64>, k: usize, worst: &mut f64, out: &mut Neighbours) {
        if hi - lo <= LEAF {
            for &i in &self.order[lo..hi] {
                self.offer(i, query, k, worst, out);
            }
            return;
        }
        let mid = (lo + hi) / 2;
        let axis = self.axis[mid] as usize;
        let pivot = self.order[mid];
        let diff = query[axis] - self.points[pivot as usize][axis];
        let (near, far) = if diff < 0.0 { ((lo, mid), (mid + 1, hi)) } else { ((mid + 1, hi), (lo, mid)) };
        self.search(near.0, near.1, query, k, worst, out);
        self.offer(pivot, query, k, worst, out);
        if diff * diff <= *worst {
            self.search(far.0, far.1, query, k, worst, out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_scene::Noise;

    #[test]
    fn agrees_with_brute_force() {
        let mut noise = Noise(3);
        let points: Vec<Point3<f64>> =
            (0..2000).map(|_| Point3::new(noise.uniform(), noise.uniform(), noise.uniform() * 0.1)).collect();
        let tree = KdTree::build(&points);
        let mut found = Vec::new();
        for _ in 0..200 {
            let q = Point3::new(noise.uniform(), noise.uniform(), noise.uniform() * 0.1);
            let mut brute: Vec<(f64, u32)> =
                points.iter().enumerate().map(|(i, p)| ((p - q).norm_squared(), i as u32)).collect();
            brute.sort_by(|a, b| a.0.total_cmp(&b.0));
            tree.knn_into(&q, 10, 0.2, &mut found);
            let expected: Vec<u32> = brute.iter().take_while(|(d, _)| *d <= 0.04).take(10).map(|x| x.1).collect();
            assert_eq!(found.iter().map(|x| x.1).collect::<Vec<_>>(), expected);
            assert_eq!(tree.nearest(&q, 1.0).map(|x| x.1), Some(brute[0].1));
        }
        assert_eq!(tree.nearest(&Point3::new(5.0, 5.0, 5.0), 0.5), None, "nothing within the radius");
        assert_eq!(KdTree::build(&[]).nearest(&Point3::origin(), 1.0), None);
    }

    /// ns per query of `nearest` (ICP correspondences) and `knn_into` (normals k = 30, FPFH
    /// k = 101), and ms per ICP call, on two 640×480 views of the test scene at 5 cm, one thread
    /// for the queries; the best of several rounds. Run with
    /// `cargo test --release -p cellflow-recon kd_tree_timing -- --ignored --nocapture`.
    #[test]
    #[ignore = "timing, for docs/benchmarks.md"]
    fn kd_tree_timing_640x480_at_5cm() {
        use crate::registration::{
            ColouredIcpOptions, DEFAULT_MAX_CORRESPONDENCE, DEFAULT_VOXEL, IcpOptions, PointSet, coloured_icp,
            point_to_plane_icp,
        };
        use crate::test_scene::{camera, render};
        use nalgebra::{Isometry3, Translation3, UnitQuaternion};
        use std::time::{Duration, Instant};

        let cloud_of = |pose: &Isometry3<f64>| {
            let full = PointSet::from_observation(&render(camera(640, 480), pose).observation(), 0.3, 3.0).unwrap();
            let mut cloud = full.voxel_down_sample(DEFAULT_VOXEL);
            cloud.estimate_normals(2.0 * DEFAULT_VOXEL, 30, &Point3::origin());
            cloud
        };
        let moved = Isometry3::from_parts(
            Translation3::new(0.03, -0.01, 0.02),
            UnitQuaternion::from_euler_angles(0.01, 0.03, -0.01),
        );
        let (target, source) = (cloud_of(&Isometry3::identity()), cloud_of(&moved));
        let best_of = |rounds: usize, f: &mut dyn FnMut()| {
            (0..rounds)
                .map(|_| {
                    let start = Instant::now();
                    f();
                    start.elapsed()
                })
                .min()
                .unwrap_or(Duration::ZERO)
        };
        let per_query = |d: Duration| d.as_nanos() as f64 / source.len() as f64;
        let build = best_of(20, &mut || {
            std::hint::black_box(KdTree::build(&target.points));
        });
        let tree = KdTree::build(&target.points);
        let nearest = best_of(20, &mut || {
            for p in &source.points {
                std::hint::black_box(tree.nearest(p, DEFAULT_MAX_CORRESPONDENCE));
            }
        });
        let mut found = Vec::new();
        let mut knn = |k: usize, radius: f64| {
            best_of(5, &mut || {
                for p in &source.points {
                    tree.knn_into(p, k, radius, &mut found);
                    std::hint::black_box(&found);
                }
            })
        };
        let (knn30, knn101) = (knn(30, 2.0 * DEFAULT_VOXEL), knn(101, 5.0 * DEFAULT_VOXEL));
        let id = Isometry3::identity();
        let p2p = best_of(5, &mut || {
            std::hint::black_box(point_to_plane_icp(&source, &target, &id, &IcpOptions::default()).unwrap());
        });
        let col = best_of(5, &mut || {
            std::hint::black_box(coloured_icp(&source, &target, &id, &ColouredIcpOptions::default()).unwrap());
        });
        eprintln!(
            "{} target / {} source points at 5 cm: build {build:?}; nearest {:.0} ns; knn k=30 r=0.1 {:.0} ns; \
             knn k=101 r=0.25 {:.0} ns per query; p2p ICP {p2p:?}; coloured ICP {col:?}",
            target.len(),
            source.len(),
            per_query(nearest),
            per_query(knn30),
            per_query(knn101)
        );
    }
}
