//! Graph-based segmentation of Felzenszwalb and Huttenlocher, "Efficient Graph-Based Image
//! Segmentation", IJCV 59(2), 2004: Kruskal's order over the 4-connected pixel graph, merging
//! two components when the edge between them is no heavier than either one's internal
//! difference plus `k / |C|`; then components under `min_size` pixels are merged along the
//! lightest remaining edges (their section 4.1 post-processing).
//!
//! Edges are sorted by a counting sort on weights quantised to 1/64 of a colour unit, so the
//! sort is linear in the number of edges. The grid is 4-connected rather than the paper's
//! 8-connected: half the edges, a third of the time, and the same object-level quality on the
//! simulated cell (`docs/decisions.md`, "Weight-free segmentation").

use super::rgbd_image::PixelCues;

/// Union–find over pixels with each root's size and internal difference.
pub(crate) struct DisjointSets {
    parent: Vec<u32>,
    size: Vec<u32>,
    internal: Vec<f32>,
}

impl DisjointSets {
    pub(crate) fn new(n: usize) -> DisjointSets {
        DisjointSets { parent: (0..n as u32).collect(), size: vec![1; n], internal: vec![0.0; n] }
    }

    pub(crate) fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let grand = self.parent[self.parent[x as usize] as usize];
            self.parent[x as usize] = grand;
            x = grand;
        }
        x
    }

    /// Joins the sets of roots `a` and `b`; the internal difference becomes `w` (the edge that
    /// joined them is the heaviest of their minimum spanning tree so far, as edges come sorted).
    fn union(&mut self, a: u32, b: u32, w: f32) -> u32 {
        let (big, small) = if self.size[a as usize] >= self.size[b as usize] { (a, b) } else { (b, a) };
        self.parent[small as usize] = big;
        self.size[big as usize] += self.size[small as usize];
        self.internal[big as usize] = w;
        big
    }
}

/// Quantisation of weights for the counting sort.
const BUCKETS_PER_UNIT: f32 = 64.0;
const MAX_BUCKET: usize = 1 << 16;

/// The 4-connected edges, sorted by weight: edge `2p` joins pixel p to its right neighbour,
/// `2p + 1` to the one below. Returns the edge ids in order and every edge's weight (ids,
/// weights and the sort keys stay small: 10 B per edge instead of 12 B structs copied twice).
fn sorted_edges(cues: &PixelCues) -> (Vec<u32>, Vec<f32>) {
    let (w, h) = (cues.width, cues.height);
    let n = w * h;
    let mut weights = vec![f32::INFINITY; 2 * n];
    let mut keys = vec![u16::MAX; 2 * n];
    let mut counts = vec![0u32; MAX_BUCKET + 1];
    let mut edges = 0usize;
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            for (dir, q) in [(0, (x + 1 < w).then(|| p + 1)), (1, (y + 1 < h).then(|| p + w))] {
                let Some(q) = q else { continue };
                let weight = cues.edge_weight(p, q);
                let key = ((weight * BUCKETS_PER_UNIT) as usize).min(MAX_BUCKET - 1);
                weights[2 * p + dir] = weight;
                keys[2 * p + dir] = key as u16;
                counts[key + 1] += 1;
                edges += 1;
            }
        }
    }
    for i in 1..counts.len() {
        counts[i] += counts[i - 1];
    }
    let mut order = vec![0u32; edges];
    for (id, &weight) in weights.iter().enumerate() {
        if weight.is_finite() {
            let slot = &mut counts[keys[id] as usize];
            order[*slot as usize] = id as u32;
            *slot += 1;
        }
    }
    (order, weights)
}

/// The two pixels of edge `id` of a `width`-wide image.
fn ends(id: u32, width: usize) -> (u32, u32) {
    let p = id / 2;
    (p, if id % 2 == 0 { p + 1 } else { p + width as u32 })
}

/// Segments the pixels: returns the union–find (each pixel's component is `find(pixel)`).
pub(crate) fn segment(cues: &PixelCues, k: f32, min_size: u32) -> DisjointSets {
    let n = cues.width * cues.height;
    let (order, weights) = sorted_edges(cues);
    let mut sets = DisjointSets::new(n);
    for &id in &order {
        let (p, q) = ends(id, cues.width);
        let (a, b) = (sets.find(p), sets.find(q));
        if a == b {
            continue;
        }
        let w = weights[id as usize];
        let threshold = |r: u32| sets.internal[r as usize] + k / sets.size[r as usize] as f32;
        if w <= threshold(a).min(threshold(b)) {
            sets.union(a, b, w);
        }
    }
    for &id in &order {
        let (p, q) = ends(id, cues.width);
        let (a, b) = (sets.find(p), sets.find(q));
        if a != b && (sets.size[a as usize] < min_size || sets.size[b as usize] < min_size) {
            let w = sets.internal[a as usize].max(sets.internal[b as usize]);
            sets.union(a, b, w);
        }
    }
    sets
}

/// Component labels `0..count` per pixel from a union–find, numbered in scan order.
pub(crate) fn labels_of(sets: &mut DisjointSets, n: usize) -> (Vec<u32>, usize) {
    let mut id = vec![u32::MAX; n];
    let mut labels = vec![0u32; n];
    let mut count = 0u32;
    for (p, label) in labels.iter_mut().enumerate() {
        let r = sets.find(p as u32) as usize;
        if id[r] == u32::MAX {
            id[r] = count;
            count += 1;
        }
        *label = id[r];
    }
    (labels, count as usize)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::segmentation::rgbd_image::{CueWeights, RgbdImage};

    #[test]
    fn two_flat_halves_are_two_components() {
        let (w, h) = (40, 20);
        let rgb: Vec<[u8; 3]> = (0..w * h).map(|i| if i % w < 20 { [200, 40, 40] } else { [40, 40, 200] }).collect();
        let image = RgbdImage { width: w, height: h, rgb: &rgb, depth_m: None, intrinsics: None };
        let cues = PixelCues::new(&image, 0.8, CueWeights::default());
        // The smoothed step is a ramp of a few columns; each would be a sliver of its own
        // (20 px) without the minimum size.
        let mut sets = segment(&cues, 300.0, 50);
        let (labels, count) = labels_of(&mut sets, w * h);
        assert_eq!(count, 2);
        assert_ne!(labels[0], labels[w - 1]);
        assert_eq!(labels[0], labels[(h - 1) * w + 17]);
    }

    #[test]
    fn a_depth_step_splits_one_colour() {
        let (w, h) = (40, 20);
        let rgb = vec![[120u8, 120, 120]; w * h];
        let depth: Vec<f32> = (0..w * h).map(|i| if i % w < 20 { 1.0 } else { 2.0 }).collect();
        let image = RgbdImage { width: w, height: h, rgb: &rgb, depth_m: Some(&depth), intrinsics: None };
        let cues = PixelCues::new(&image, 0.8, CueWeights::default());
        let mut sets = segment(&cues, 300.0, 50);
        let (labels, count) = labels_of(&mut sets, w * h);
        assert_eq!(count, 2);
        assert_ne!(labels[0], labels[w - 1]);
        // Without depth the same image is one component.
        let image = RgbdImage { depth_m: None, ..image };
        let cues = PixelCues::new(&image, 0.8, CueWeights::default());
        let mut sets = segment(&cues, 300.0, 50);
        assert_eq!(labels_of(&mut sets, w * h).1, 1);
    }
}
