//! The coarser levels: greedy merging of adjacent regions of the finest level, cheapest pair
//! first, as a binary partition tree (Salembier and Garrido, "Binary partition tree as an
//! efficient representation for image processing, segmentation, and information retrieval",
//! IEEE TIP 9(4), 2000), cut at increasing merge costs — the hierarchical graph-based scheme of
//! Grundmann et al. (CVPR 2010), with region-level RGB-D cues:
//!
//! `cost(A, B) = s(A, B) · (colour(A, B) + jump_weight · jumps(A, B) + concave_weight · concave(A, B))`
//!
//! - `colour` compares the mean smoothed colours as chromaticity (`chroma_weight · ‖ρ_A − ρ_B‖`,
//!   ρ = rgb / (r + g + b)) and brightness (`brightness_weight · |ln(I_A / I_B)|`): shading and
//!   a brightness texture (a checkerboard, wood grain) change the brightness of a surface, not its
//!   hue, so they weigh less than a change of material;
//! - `jumps` is the fraction of boundary pixel pairs (with depth on both sides) that are depth
//!   discontinuities;
//! - `concave` is `1 − n_A·n_B` when the two regions meet in a concave crease and 0 when convex,
//!   the local convexity criterion of Stein et al., "Object partitioning using local convexity"
//!   (CVPR 2014): with normals towards the camera, the boundary is convex when
//!   `(n_A − n_B)·(x_A − x_B) > 0` for the mean points x. Convex creases are an object's own
//!   edges (a box's top and front), concave ones where objects meet (a box on the floor, the
//!   floor and a wall);
//! - `s = min(1, √(min(|A|, |B|) / size_ref))` lets small regions merge before large ones.
//!
//! The partition at each level is the tree cut where the next merge would cost more than the
//! level's threshold, then regions under the level's minimum size, and slivers (thinner than
//! [`MIN_THICKNESS_PX`], the ramps a smoothed step leaves between two regions), are merged into
//! their most similar neighbour (by the cost without `s`, which would make every neighbour of a
//! small region look alike). Levels are nested: every region of level l is a union of regions of
//! level l + 1.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

use super::rgbd_image::PixelCues;

/// Regions thinner than this (2·area / boundary length, in pixels) are slivers.
pub const MIN_THICKNESS_PX: f64 = 2.5;

/// Where one coarser level cuts the tree.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LevelCut {
    /// Merges costing up to this are made.
    pub max_cost: f32,
    /// Then regions smaller than this fraction of the image are merged away.
    pub min_size_frac: f32,
}

/// Weights of the region cost (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RegionCostWeights {
    /// Per unit of chromaticity distance (at most √(2/3) ≈ 0.82).
    pub chroma_weight: f32,
    /// Per unit of |ln| brightness ratio.
    pub brightness_weight: f32,
    pub jump_weight: f32,
    /// For a concave 90° crease.
    pub concave_weight: f32,
    /// `size_ref` as a fraction of the image.
    pub size_ref_frac: f32,
}

impl Default for RegionCostWeights {
    fn default() -> RegionCostWeights {
        RegionCostWeights {
            chroma_weight: 600.0,
            brightness_weight: 30.0,
            jump_weight: 250.0,
            concave_weight: 80.0,
            size_ref_frac: 0.01,
        }
    }
}

#[derive(Clone, Copy, Debug, Default)]
struct Boundary {
    /// 4-neighbour pixel pairs across the boundary.
    pairs: u32,
    /// Pairs with depth on both sides.
    with_depth: u32,
    /// Of those, depth discontinuities.
    jumps: u32,
}

impl Boundary {
    fn add(&mut self, other: &Boundary) {
        self.pairs += other.pairs;
        self.with_depth += other.with_depth;
        self.jumps += other.jumps;
    }
}

#[derive(Clone, Copy, Debug, Default)]
struct Region {
    area: u64,
    sum_colour: [f64; 3],
    sum_normal: [f64; 3],
    normals: u64,
    sum_point: [f64; 3],
    points: u64,
    version: u32,
}

/// A candidate merge in the heap: cheapest first, stale when a version moved on.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    cost: f64,
    a: u32,
    b: u32,
    version_a: u32,
    version_b: u32,
}

impl PartialEq for Candidate {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Candidate {}
impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Candidate {
    // Reversed, so that the max-heap pops the cheapest; ties by ids for determinism.
    fn cmp(&self, other: &Self) -> Ordering {
        other.cost.total_cmp(&self.cost).then_with(|| (other.a, other.b).cmp(&(self.a, self.b)))
    }
}

/// The region adjacency graph of the finest level and the merges made so far.
pub(crate) struct RegionMerger {
    regions: Vec<Region>,
    adjacency: Vec<HashMap<u32, Boundary>>,
    /// Union–find over finest-level regions: each one's current region.
    parent: Vec<u32>,
    heap: BinaryHeap<Candidate>,
    weights: RegionCostWeights,
    pixels: usize,
    alive: usize,
}

impl RegionMerger {
    /// The graph of `labels` (finest-level region per pixel, `0..count`).
    pub(crate) fn new(cues: &PixelCues, labels: &[u32], count: usize, weights: RegionCostWeights) -> RegionMerger {
        let (w, h) = (cues.width, cues.height);
        let mut regions = vec![Region::default(); count];
        for (p, &l) in labels.iter().enumerate() {
            let r = &mut regions[l as usize];
            r.area += 1;
            let add = |sum: &mut [f64; 3], v: [f32; 3]| sum.iter_mut().zip(v).for_each(|(s, v)| *s += v as f64);
            add(&mut r.sum_colour, cues.colour[p]);
            let n = cues.normal[p];
            if n != [0.0; 3] {
                r.normals += 1;
                add(&mut r.sum_normal, n);
            }
            let x = cues.point[p];
            if x[2] > 0.0 {
                r.points += 1;
                add(&mut r.sum_point, x);
            }
        }
        let mut adjacency: Vec<HashMap<u32, Boundary>> = vec![HashMap::new(); count];
        let mut add_pair = |p: usize, q: usize| {
            let (a, b) = (labels[p], labels[q]);
            if a == b {
                return;
            }
            let jump = cues.is_jump(p, q);
            for (x, y) in [(a, b), (b, a)] {
                let e = adjacency[x as usize].entry(y).or_default();
                e.pairs += 1;
                if let Some(j) = jump {
                    e.with_depth += 1;
                    e.jumps += u32::from(j);
                }
            }
        };
        for y in 0..h {
            for x in 0..w {
                let p = y * w + x;
                if x + 1 < w {
                    add_pair(p, p + 1);
                }
                if y + 1 < h {
                    add_pair(p, p + w);
                }
            }
        }
        let mut merger = RegionMerger {
            regions,
            adjacency,
            parent: (0..count as u32).collect(),
            heap: BinaryHeap::new(),
            weights,
            pixels: w * h,
            alive: count,
        };
        for a in 0..count as u32 {
            let neighbours: Vec<u32> = merger.adjacency[a as usize].keys().copied().filter(|&b| b > a).collect();
            for b in neighbours {
                merger.push(a, b);
            }
        }
        merger
    }

    fn mean_colour(&self, r: u32) -> [f64; 3] {
        let r = &self.regions[r as usize];
        r.sum_colour.map(|s| s / r.area as f64)
    }

    fn mean_normal(&self, r: u32) -> Option<[f64; 3]> {
        let r = &self.regions[r as usize];
        let len = r.sum_normal.iter().map(|s| s * s).sum::<f64>().sqrt();
        (r.normals * 2 >= r.area && len > 0.0).then(|| r.sum_normal.map(|s| s / len))
    }

    fn mean_point(&self, r: u32) -> Option<[f64; 3]> {
        let r = &self.regions[r as usize];
        (r.points * 2 >= r.area).then(|| r.sum_point.map(|s| s / r.points as f64))
    }

    /// The cost of merging regions `a` and `b` (see the module doc).
    fn cost(&self, a: u32, b: u32) -> f64 {
        let smaller = self.regions[a as usize].area.min(self.regions[b as usize].area) as f64;
        let size_ref = (self.weights.size_ref_frac as f64 * self.pixels as f64).max(1.0);
        (smaller / size_ref).sqrt().min(1.0) * self.dissimilarity(a, b)
    }

    /// The cost without the size factor: how different two adjacent regions are.
    fn dissimilarity(&self, a: u32, b: u32) -> f64 {
        let wt = self.weights;
        let boundary = self.adjacency[a as usize][&b];
        let (ca, cb) = (self.mean_colour(a), self.mean_colour(b));
        // Chromaticity and brightness, with an offset that keeps near-black colours stable.
        let sum = |c: [f64; 3]| c[0] + c[1] + c[2] + 30.0;
        let (sa, sb) = (sum(ca), sum(cb));
        let chroma = (0..3).map(|k| ((ca[k] + 10.0) / sa - (cb[k] + 10.0) / sb).powi(2)).sum::<f64>().sqrt();
        let colour = wt.chroma_weight as f64 * chroma + wt.brightness_weight as f64 * (sa / sb).ln().abs();
        // Even a contact of one or two pixel pairs counts: regions that touch only across a
        // depth step must not merge through it.
        let jumps = if boundary.with_depth > 0 { boundary.jumps as f64 / boundary.with_depth as f64 } else { 0.0 };
        let crease = match (self.mean_normal(a), self.mean_normal(b), self.mean_point(a), self.mean_point(b)) {
            (Some(na), Some(nb), Some(xa), Some(xb)) => {
                let convexity: f64 = (0..3).map(|k| (na[k] - nb[k]) * (xa[k] - xb[k])).sum();
                let bend = (1.0 - (na[0] * nb[0] + na[1] * nb[1] + na[2] * nb[2])).clamp(0.0, 1.0);
                if convexity > 0.0 { 0.0 } else { bend }
            }
            _ => 0.0,
        };
        colour + wt.jump_weight as f64 * jumps + wt.concave_weight as f64 * crease
    }

    fn push(&mut self, a: u32, b: u32) {
        let (a, b) = if a < b { (a, b) } else { (b, a) };
        let cost = self.cost(a, b);
        let (version_a, version_b) = (self.regions[a as usize].version, self.regions[b as usize].version);
        self.heap.push(Candidate { cost, a, b, version_a, version_b });
    }

    fn is_current(&self, c: &Candidate) -> bool {
        self.parent[c.a as usize] == c.a
            && self.parent[c.b as usize] == c.b
            && self.regions[c.a as usize].version == c.version_a
            && self.regions[c.b as usize].version == c.version_b
    }

    /// Merges the regions `a` and `b` (both current roots); the one with more neighbours stays.
    fn merge(&mut self, a: u32, b: u32) {
        let (keep, gone) =
            if self.adjacency[a as usize].len() >= self.adjacency[b as usize].len() { (a, b) } else { (b, a) };
        self.parent[gone as usize] = keep;
        let g = self.regions[gone as usize];
        let k = &mut self.regions[keep as usize];
        k.area += g.area;
        k.normals += g.normals;
        k.points += g.points;
        for i in 0..3 {
            k.sum_colour[i] += g.sum_colour[i];
            k.sum_normal[i] += g.sum_normal[i];
            k.sum_point[i] += g.sum_point[i];
        }
        k.version += 1;
        let moved = std::mem::take(&mut self.adjacency[gone as usize]);
        self.adjacency[keep as usize].remove(&gone);
        for (n, boundary) in moved {
            if n == keep {
                continue;
            }
            let theirs = &mut self.adjacency[n as usize];
            theirs.remove(&gone);
            theirs.entry(keep).or_default().add(&boundary);
            self.adjacency[keep as usize].entry(n).or_default().add(&boundary);
        }
        self.alive -= 1;
        let neighbours: Vec<u32> = self.adjacency[keep as usize].keys().copied().collect();
        for n in neighbours {
            self.push(keep, n);
        }
    }

    /// Makes every merge costing up to `cut.max_cost`, then merges regions under the cut's
    /// minimum size into their cheapest neighbour.
    pub(crate) fn cut(&mut self, cut: LevelCut) {
        while let Some(top) = self.heap.peek().copied() {
            if !self.is_current(&top) {
                self.heap.pop();
                continue;
            }
            if top.cost > cut.max_cost as f64 {
                break;
            }
            self.heap.pop();
            self.merge(top.a, top.b);
        }
        let min_size = (cut.min_size_frac as f64 * self.pixels as f64).ceil() as u64;
        loop {
            let mut small: Vec<(u64, u32)> = (0..self.regions.len() as u32)
                .filter(|&r| self.parent[r as usize] == r && self.too_small(r, min_size))
                .map(|r| (self.regions[r as usize].area, r))
                .collect();
            if small.is_empty() {
                break;
            }
            small.sort_unstable();
            for (_, r) in small {
                if self.parent[r as usize] != r || !self.too_small(r, min_size) {
                    continue;
                }
                let best = self.adjacency[r as usize]
                    .keys()
                    .copied()
                    .map(|n| (self.dissimilarity(r, n), n))
                    .min_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
                if let Some((_, n)) = best {
                    self.merge(r, n);
                }
            }
        }
    }

    /// Under `min_size` pixels or a sliver, and with a neighbour to merge into.
    fn too_small(&self, r: u32, min_size: u64) -> bool {
        let neighbours = &self.adjacency[r as usize];
        if neighbours.is_empty() {
            return false;
        }
        let area = self.regions[r as usize].area;
        let boundary: u64 = neighbours.values().map(|b| b.pairs as u64).sum();
        area < min_size || 2.0 * (area as f64) < MIN_THICKNESS_PX * boundary as f64
    }

    fn root(&mut self, mut r: u32) -> u32 {
        while self.parent[r as usize] != r {
            let grand = self.parent[self.parent[r as usize] as usize];
            self.parent[r as usize] = grand;
            r = grand;
        }
        r
    }

    /// The current partition: region per pixel `0..count`, numbered in scan order.
    pub(crate) fn labels(&mut self, finest: &[u32]) -> (Vec<u32>, usize) {
        let mut id = vec![u32::MAX; self.regions.len()];
        let mut count = 0u32;
        let labels = finest
            .iter()
            .map(|&l| {
                let r = self.root(l) as usize;
                if id[r] == u32::MAX {
                    id[r] = count;
                    count += 1;
                }
                id[r]
            })
            .collect();
        (labels, count as usize)
    }

    pub(crate) fn region_count(&self) -> usize {
        self.alive
    }
}
