//! A static 3-D k-d tree over a point slice: nearest neighbour, k nearest within a radius.
//!
//! Layout: the points are copied into tree order, so that a leaf is one run of adjacent
//! coordinates, with each point's index in the caller's slice alongside (every answer names
//! points by that index). The tree itself is implicit: node `n` covers a range `[lo, hi)` of the
//! order and splits it at `mid = lo + (hi − lo) / 2`, the median along the axis of largest
//! spread, into children `2n + 1` (`[lo, mid)`, coordinates ≤ the split) and `2n + 2`
//! (`[mid, hi)`, ≥ the split); only each node's axis and split coordinate are stored. Ranges of
//! at most [`LEAF`] points are leaves, scanned linearly. Queries walk the tree with a fixed
//! stack, nearer child first.
//!
//! The answers are brute force's, bit for bit: squared distances summed in the same order, a
//! point at exactly the radius included, and equal distances ordered by point index (what a
//! stable sort of the whole cloud by distance gives), so no answer depends on the tree's shape.

use std::marker::PhantomData;

use nalgebra::Point3;

/// Points per leaf: of 4, 8 and 16, 16 answered `nearest` and both `knn_into` sizes fastest
/// (kd_tree_timing_640x480_at_5cm), and builds fastest.
const LEAF: usize = 16;

/// Deeper than any tree over `u32` indices gets (each level halves a range).
const MAX_DEPTH: usize = 64;

pub(crate) struct KdTree<'a> {
    /// Coordinates in tree order.
    coords: Vec<[f64; 3]>,
    /// `index[t]`: the position of `coords[t]` in the slice the tree was built from.
    index: Vec<u32>,
    /// The inner nodes, numbered as in a binary heap; leaves have no entry in use.
    nodes: Vec<Split>,
    /// The tree answers in indices into that slice, so it lives no longer than the slice.
    source: PhantomData<&'a [Point3<f64>]>,
}

#[derive(Clone, Copy, Default)]
struct Split {
    value: f64,
    axis: u8,
}

/// Up to `k` neighbours, nearest first: (squared distance, point index).
pub(crate) type Neighbours = Vec<(f64, u32)>;

/// A subtree still to visit: node, range in tree order, and a lower bound on the squared
/// distance from the query to any of its points.
#[derive(Clone, Copy, Default)]
struct Pending {
    node: usize,
    lo: usize,
    hi: usize,
    bound: f64,
}

/// Whether neighbour `a` ranks after `b`: farther, or as far with a larger index.
fn after(a: (f64, u32), b: (f64, u32)) -> bool {
    a.0 > b.0 || (a.0 == b.0 && a.1 > b.1)
}

fn squared_distance(p: &[f64; 3], q: &[f64; 3]) -> f64 {
    // The order of nalgebra's `norm_squared`, so distances equal brute force's to the bit.
    let (dx, dy, dz) = (p[0] - q[0], p[1] - q[1], p[2] - q[2]);
    dx * dx + dy * dy + dz * dz
}

impl<'a> KdTree<'a> {
    /// The tree over `points` (at most `u32::MAX` of them: answers name points by `u32`).
    pub fn build(points: &'a [Point3<f64>]) -> KdTree<'a> {
        let mut entries: Vec<([f64; 3], u32)> =
            points.iter().enumerate().map(|(i, p)| ([p.x, p.y, p.z], i as u32)).collect();
        let mut nodes = Vec::new();
        split(&mut entries, 0, &mut nodes);
        let (coords, index) = entries.into_iter().unzip();
        KdTree { coords, index, nodes, source: PhantomData }
    }

    /// The nearest point within `max_distance`, as (squared distance, index); of equally near
    /// points the one with the smallest index.
    pub fn nearest(&self, query: &Point3<f64>, max_distance: f64) -> Option<(f64, u32)> {
        let q = [query.x, query.y, query.z];
        // The radius is the first bound, so subtrees beyond it are never entered; `u32::MAX`
        // names no point (there are fewer) and ranks after any point at exactly the radius.
        let mut best = (max_distance * max_distance, u32::MAX);
        self.walk(
            &q,
            &mut best,
            |best| best.0,
            |lo, hi, best| {
                for t in lo..hi {
                    let d2 = squared_distance(&self.coords[t], &q);
                    if d2 <= best.0 && after(*best, (d2, self.index[t])) {
                        *best = (d2, self.index[t]);
                    }
                }
            },
        );
        (best.1 != u32::MAX).then_some(best)
    }

    /// The `k` nearest points within `radius`, nearest first (equal distances by index), into
    /// `out` (cleared first).
    pub fn knn_into(&self, query: &Point3<f64>, k: usize, radius: f64, out: &mut Neighbours) {
        out.clear();
        if k == 0 {
            return;
        }
        let q = [query.x, query.y, query.z];
        let r2 = radius * radius;
        // `out` stays sorted: a binary search and a shift per accepted point. A max-heap (O(log k)
        // per offer, one sort at the end) measured slower for k = 30 and 101 (normals, FPFH):
        // those neighbourhoods rarely fill k, and nearer-first visiting makes most insertions
        // land at the end, so the shifts are short.
        let reach = |out: &Neighbours| if out.len() < k { r2 } else { out[k - 1].0 };
        self.walk(&q, out, reach, |lo, hi, out| {
            for t in lo..hi {
                let d2 = squared_distance(&self.coords[t], &q);
                if !(d2 <= reach(out)) {
                    continue;
                }
                let candidate = (d2, self.index[t]);
                let at = out.partition_point(|&x| !after(x, candidate));
                if out.len() == k {
                    if at == k {
                        continue;
                    }
                    out.pop();
                }
                out.insert(at, candidate);
            }
        });
    }

    /// Visits, nearer child first, every leaf that may hold a point within `reach(state)` of
    /// `q` (the reach only shrinks as `scan` improves `state`); `scan(lo, hi, state)` looks at
    /// the points `lo..hi` in tree order.
    fn walk<S>(
        &self,
        q: &[f64; 3],
        state: &mut S,
        reach: impl Fn(&S) -> f64,
        mut scan: impl FnMut(usize, usize, &mut S),
    ) {
        let mut stack = [Pending::default(); MAX_DEPTH];
        let mut top = 0;
        let mut at = Pending { node: 0, lo: 0, hi: self.coords.len(), bound: 0.0 };
        loop {
            if at.hi - at.lo <= LEAF {
                scan(at.lo, at.hi, state);
                // The next subtree still within reach.
                loop {
                    if top == 0 {
                        return;
                    }
                    top -= 1;
                    at = stack[top];
                    if !(at.bound > reach(state)) {
                        break;
                    }
                }
                continue;
            }
            let Split { value, axis } = self.nodes[at.node];
            let mid = at.lo + (at.hi - at.lo) / 2;
            let diff = q[axis as usize] - value;
            let left = Pending { node: 2 * at.node + 1, lo: at.lo, hi: mid, bound: at.bound };
            let right = Pending { node: 2 * at.node + 2, lo: mid, hi: at.hi, bound: at.bound };
            let (near, mut far) = if diff < 0.0 { (left, right) } else { (right, left) };
            // Every point of the far child is at least |diff| away across the split plane, and
            // at least the parent's bound away. (`max` drops a NaN diff, from a NaN coordinate,
            // so NaN never prunes a subtree.)
            far.bound = far.bound.max(diff * diff);
            if !(far.bound > reach(state)) {
                stack[top] = far;
                top += 1;
            }
            at = near;
        }
    }
}

/// Splits `entries` (node `node`'s range) at its median along its axis of largest spread,
/// recursively, recording the inner nodes in `nodes`.
fn split(entries: &mut [([f64; 3], u32)], node: usize, nodes: &mut Vec<Split>) {
    if entries.len() <= LEAF {
        return;
    }
    let (mut min, mut max) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for (p, _) in entries.iter() {
        for k in 0..3 {
            min[k] = min[k].min(p[k]);
            max[k] = max[k].max(p[k]);
        }
    }
    let axis = (0..3).max_by(|&a, &b| (max[a] - min[a]).total_cmp(&(max[b] - min[b]))).unwrap_or(0);
    let mid = entries.len() / 2;
    entries.select_nth_unstable_by(mid, |a, b| a.0[axis].total_cmp(&b.0[axis]));
    if nodes.len() <= node {
        nodes.resize(node + 1, Split::default());
    }
    nodes[node] = Split { value: entries[mid].0[axis], axis: axis as u8 };
    let (left, right) = entries.split_at_mut(mid);
    split(left, 2 * node + 1, nodes);
    split(right, 2 * node + 2, nodes);
}
#[cfg(test)]
mod tests {
    use super::*;
    use cellflow_test_support::Rng as Noise;

    /// The `k` nearest within `radius` by a stable sort of the whole cloud: equal distances
    /// stay in index order.
    fn brute_force(points: &[Point3<f64>], q: &Point3<f64>, k: usize, radius: f64) -> Neighbours {
        let mut all: Neighbours = points.iter().enumerate().map(|(i, p)| ((p - q).norm_squared(), i as u32)).collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0));
        all.into_iter().filter(|(d, _)| *d <= radius * radius).take(k).collect()
    }

    /// Both queries of the tree over `points` agree exactly (distances, indices, order) with
    /// brute force at every query, k and radius.
    fn assert_agrees(points: &[Point3<f64>], queries: &[Point3<f64>], ks: &[usize], radii: &[f64]) {
        let tree = KdTree::build(points);
        let mut found = Vec::new();
        for q in queries {
            for &radius in radii {
                assert_eq!(
                    tree.nearest(q, radius),
                    brute_force(points, q, 1, radius).first().copied(),
                    "{q} r {radius}"
                );
                for &k in ks {
                    tree.knn_into(q, k, radius, &mut found);
                    assert_eq!(found, brute_force(points, q, k, radius), "{q} k {k} r {radius}");
                }
            }
        }
    }

    fn uniform_points(noise: &mut Noise, n: usize, z_scale: f64) -> Vec<Point3<f64>> {
        (0..n).map(|_| Point3::new(noise.uniform(), noise.uniform(), noise.uniform() * z_scale)).collect()
    }

    #[test]
    fn agrees_with_brute_force() {
        let mut noise = Noise(3);
        let points = uniform_points(&mut noise, 2000, 0.1);
        let queries = uniform_points(&mut noise, 200, 0.1);
        assert_agrees(&points, &queries, &[1, 10, 30, 101], &[0.05, 0.2, 1.0]);
        let tree = KdTree::build(&points);
        assert_eq!(tree.nearest(&Point3::new(5.0, 5.0, 5.0), 0.5), None, "nothing within the radius");
    }

    #[test]
    fn duplicate_points_rank_by_index() {
        let mut noise = Noise(5);
        let base = uniform_points(&mut noise, 300, 1.0);
        // Each point three times, the copies far apart in the slice.
        let points: Vec<Point3<f64>> = base.iter().chain(&base).chain(&base).copied().collect();
        let mut queries = base[..40].to_vec();
        queries.extend(uniform_points(&mut noise, 40, 1.0));
        assert_agrees(&points, &queries, &[1, 2, 3, 4, 7, 30], &[0.0, 0.1, 0.5]);
        let tree = KdTree::build(&points);
        assert_eq!(tree.nearest(&base[7], 0.1), Some((0.0, 7)), "the first copy wins");
    }

    #[test]
    fn all_points_equal() {
        let p = Point3::new(0.5, -0.25, 2.0);
        let points = vec![p; 100];
        let tree = KdTree::build(&points);
        let mut found = Vec::new();
        tree.knn_into(&p, 10, 0.0, &mut found);
        assert_eq!(found, (0..10).map(|i| (0.0, i)).collect::<Vec<_>>());
        assert_eq!(tree.nearest(&p, 0.0), Some((0.0, 0)));
        assert_agrees(&points, &[p, Point3::new(0.5, -0.25, 2.1), Point3::origin()], &[1, 5, 100, 200], &[0.0, 0.2]);
    }

    #[test]
    fn k_beyond_the_cloud_answers_every_point_within_the_radius() {
        let mut noise = Noise(7);
        let points = uniform_points(&mut noise, 50, 1.0);
        let tree = KdTree::build(&points);
        let mut found = Vec::new();
        tree.knn_into(&Point3::origin(), 100, f64::INFINITY, &mut found);
        assert_eq!(found.len(), 50);
        assert!(found.windows(2).all(|w| w[0].0 <= w[1].0), "nearest first");
        assert_agrees(&points, &uniform_points(&mut noise, 20, 1.0), &[49, 50, 51, 1000], &[0.3, f64::INFINITY]);
    }

    #[test]
    fn radius_zero_finds_only_exact_copies() {
        let points = vec![Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0)];
        let tree = KdTree::build(&points);
        let mut found = Vec::new();
        tree.knn_into(&Point3::new(1.0, 0.0, 0.0), 5, 0.0, &mut found);
        assert_eq!(found, vec![(0.0, 1), (0.0, 2)]);
        assert_eq!(tree.nearest(&Point3::new(1.0, 0.0, 0.0), 0.0), Some((0.0, 1)));
        assert_eq!(tree.nearest(&Point3::new(1.0, 1e-9, 0.0), 0.0), None);
        tree.knn_into(&Point3::new(0.5, 0.0, 0.0), 5, 0.0, &mut found);
        assert!(found.is_empty());
    }

    #[test]
    fn a_point_at_exactly_the_radius_is_in() {
        let points = vec![Point3::new(0.0, 0.0, 0.0), Point3::new(0.5, 0.0, 0.0)];
        let tree = KdTree::build(&points);
        assert_eq!(tree.nearest(&Point3::new(1.0, 0.0, 0.0), 0.5), Some((0.25, 1)));
        assert_eq!(tree.nearest(&Point3::new(1.0, 0.0, 0.0), 0.4999), None);
    }

    #[test]
    fn empty_tree_answers_nothing() {
        let tree = KdTree::build(&[]);
        assert_eq!(tree.nearest(&Point3::origin(), f64::INFINITY), None);
        let mut found = vec![(1.0, 3)];
        tree.knn_into(&Point3::origin(), 5, f64::INFINITY, &mut found);
        assert!(found.is_empty(), "cleared");
    }

    #[test]
    fn planar_and_grid_clouds_with_many_ties() {
        // A 2-D cloud (z = 0 everywhere, so one axis never spreads) and an integer grid in that
        // plane, where most neighbours tie in distance: ties must still come out by index.
        let mut noise = Noise(11);
        let planar: Vec<Point3<f64>> = (0..1000).map(|_| Point3::new(noise.uniform(), noise.uniform(), 0.0)).collect();
        let queries: Vec<Point3<f64>> =
            (0..60).map(|_| Point3::new(noise.uniform(), noise.uniform(), 0.2 * noise.uniform())).collect();
        assert_agrees(&planar, &queries, &[1, 8, 30], &[0.1, 0.5]);
        let grid: Vec<Point3<f64>> =
            (0..900).map(|i| Point3::new((i % 30) as f64, (i / 30) as f64, 0.0)).rev().collect();
        let grid_queries: Vec<Point3<f64>> =
            (0..30).map(|i| Point3::new((i * 7 % 30) as f64, (i * 11 % 30) as f64, (i % 3) as f64 * 0.5)).collect();
        let midpoints: Vec<Point3<f64>> =
            grid_queries.iter().map(|q| q + nalgebra::Vector3::new(0.5, 0.5, 0.0)).collect();
        assert_agrees(&grid, &grid_queries, &[1, 4, 5, 9, 13, 30, 101], &[0.0, 1.0, 2.0, 5.0]);
        assert_agrees(&grid, &midpoints, &[1, 3, 4, 5, 30], &[0.8, 3.0]);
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
        use crate::test_views::{camera, render};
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
        // ns per query: the queries in chunks of 64, each chunk's best of 15 runs, so that being
        // preempted on a loaded machine (the rule here) does not count.
        let ns_per_query = |query: &mut dyn FnMut(&Point3<f64>)| {
            let total: Duration = source
                .points
                .chunks(64)
                .map(|chunk| {
                    best_of(15, &mut || {
                        for p in chunk {
                            query(p);
                        }
                    })
                })
                .sum();
            total.as_nanos() as f64 / source.len() as f64
        };
        let build = best_of(20, &mut || {
            std::hint::black_box(KdTree::build(&target.points));
        });
        let tree = KdTree::build(&target.points);
        let nearest = ns_per_query(&mut |p| {
            std::hint::black_box(tree.nearest(p, DEFAULT_MAX_CORRESPONDENCE));
        });
        let mut found = Vec::new();
        let mut knn = |k: usize, radius: f64| {
            let ns = ns_per_query(&mut |p| {
                tree.knn_into(p, k, radius, &mut found);
                std::hint::black_box(&found);
            });
            format!("knn k={k} r={radius:.2} {ns:.0} ns ({} found at the last query)", found.len())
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
            "{} target / {} source points at 5 cm: build {build:?}; nearest {nearest:.0} ns; {knn30}; {knn101}; \
             p2p ICP {p2p:?}; coloured ICP {col:?}",
            target.len(),
            source.len()
        );
    }
}
