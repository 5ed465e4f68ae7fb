//! The post-processing of §3.2.3 on one level's partition: regions under 10 pixels are
//! removed, the rest are sorted by area, descending (so that mark ids follow, eq. 3.15), and when
//! several levels go out together, a mask whose IoU with a larger one already kept exceeds 0.7
//! is merged into it (dropped as a near-duplicate).

use cellflow_schemas::{MaskProps, MaskSetBuilder, WireError};

/// Regions smaller than this are removed (§3.2.3: "area < 10 pixels").
pub const MIN_REGION_PIXELS: u64 = 10;
/// Masks overlapping more than this are near-duplicates.
pub const NEAR_DUPLICATE_IOU: f64 = 0.7;

/// One level's partition after post-processing.
#[derive(Clone, Debug, PartialEq)]
pub struct LevelPartition {
    pub level: u8,
    /// Region per pixel: 0 = none (removed as too small), `r + 1` = region `r`.
    pub labels: Vec<u32>,
    /// Pixel count of each region, descending.
    pub areas: Vec<u64>,
}

impl LevelPartition {
    /// From raw region ids `0..count` per pixel.
    pub(crate) fn new(level: u8, raw: &[u32], count: usize) -> LevelPartition {
        let mut areas = vec![0u64; count];
        for &r in raw {
            areas[r as usize] += 1;
        }
        let mut order: Vec<u32> = (0..count as u32).filter(|&r| areas[r as usize] >= MIN_REGION_PIXELS).collect();
        // Largest first; equal areas keep scan order, so the result is deterministic.
        order.sort_by(|&a, &b| areas[b as usize].cmp(&areas[a as usize]).then(a.cmp(&b)));
        let mut rank = vec![0u32; count];
        for (i, &r) in order.iter().enumerate() {
            rank[r as usize] = i as u32 + 1;
        }
        LevelPartition {
            level,
            labels: raw.iter().map(|&r| rank[r as usize]).collect(),
            areas: order.iter().map(|&r| areas[r as usize]).collect(),
        }
    }

    pub fn region_count(&self) -> usize {
        self.areas.len()
    }
}

/// Which masks of several nested levels go out: every region of every level, largest first
/// across levels (coarser first on ties), skipping one whose IoU with a mask already taken
/// exceeds [`NEAR_DUPLICATE_IOU`]. Returns (level index, region) pairs.
///
/// The levels come from one hierarchy, so each region lies inside one region of every coarser
/// level and the IoU with it is the area ratio.
pub fn deduplicated(levels: &[LevelPartition]) -> Vec<(usize, u32)> {
    let mut all: Vec<(u64, usize, u32)> = Vec::new();
    for (li, level) in levels.iter().enumerate() {
        all.extend(level.areas.iter().enumerate().map(|(r, &a)| (a, li, r as u32)));
    }
    all.sort_by(|a, b| b.0.cmp(&a.0).then(levels[a.1].level.cmp(&levels[b.1].level)).then(a.2.cmp(&b.2)));
    // For each (level, region): a pixel of it, to find its container at other levels.
    let mut pixel_of: Vec<Vec<usize>> = levels.iter().map(|l| vec![usize::MAX; l.areas.len()]).collect();
    for (li, level) in levels.iter().enumerate() {
        for (p, &l) in level.labels.iter().enumerate() {
            if l > 0 && pixel_of[li][l as usize - 1] == usize::MAX {
                pixel_of[li][l as usize - 1] = p;
            }
        }
    }
    let mut taken: Vec<Vec<bool>> = levels.iter().map(|l| vec![false; l.areas.len()]).collect();
    let mut out = Vec::new();
    for (area, li, r) in all {
        let p = pixel_of[li][r as usize];
        let duplicate = levels.iter().enumerate().any(|(lj, other)| {
            if lj == li {
                return false;
            }
            let c = other.labels[p];
            if c == 0 || !taken[lj][c as usize - 1] {
                return false;
            }
            let (a, b) = (area as f64, other.areas[c as usize - 1] as f64);
            // Nested: the intersection is the smaller region.
            a.min(b) / a.max(b) > NEAR_DUPLICATE_IOU
        });
        if !duplicate {
            taken[li][r as usize] = true;
            out.push((li, r));
        }
    }
    out
}

/// One level as a mask set (a partition: the builder stores it as a label image or runs,
/// whichever is smaller). Region scores and stabilities are 1: the segmenter has none.
pub fn level_masks(partition: &LevelPartition, builder: &mut MaskSetBuilder) -> Result<(), WireError> {
    let props = vec![MaskProps { score: 1.0, stability: 1.0, level: partition.level as u32 }; partition.areas.len()];
    builder.push_label_image(&partition.labels, &props)?;
    Ok(())
}

/// Several levels as one mask set, near-duplicates merged, largest first.
pub fn multi_level_masks(levels: &[LevelPartition], width: usize, builder: &mut MaskSetBuilder) {
    let chosen = deduplicated(levels);
    let mut runs: Vec<Vec<[u32; 2]>> = Vec::new();
    let mut index: Vec<Vec<usize>> = levels.iter().map(|l| vec![usize::MAX; l.areas.len()]).collect();
    for (i, &(li, r)) in chosen.iter().enumerate() {
        index[li][r as usize] = i;
        runs.push(Vec::new());
    }
    for (li, level) in levels.iter().enumerate() {
        for (y, row) in level.labels.chunks(width.max(1)).enumerate() {
            let mut x = 0;
            while x < row.len() {
                let v = row[x];
                let start = x;
                while x < row.len() && row[x] == v {
                    x += 1;
                }
                if v > 0 && index[li][v as usize - 1] != usize::MAX {
                    runs[index[li][v as usize - 1]].push([(y * width + start) as u32, (x - start) as u32]);
                }
            }
        }
    }
    for ((li, _), r) in chosen.iter().zip(runs) {
        builder.push_runs(r, MaskProps { score: 1.0, stability: 1.0, level: levels[*li].level as u32 });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_regions_go_and_the_rest_are_sorted_by_area() {
        // Region 0: 4 px, region 1: 20 px, region 2: 12 px.
        let mut raw = vec![1u32; 20];
        raw.extend([0; 4]);
        raw.extend([2; 12]);
        let p = LevelPartition::new(3, &raw, 3);
        assert_eq!(p.areas, vec![20, 12]);
        assert_eq!(p.labels[0], 1);
        assert_eq!(p.labels[20], 0, "the 4-pixel region is removed");
        assert_eq!(p.labels[30], 2);
    }

    #[test]
    fn a_region_kept_unchanged_across_levels_goes_out_once() {
        // 10×2 image. Coarse: one region of 20 px. Fine: 16 px + 4 px (dropped: < 10) → the
        // fine 16-px region has IoU 0.8 with the coarse one: a near-duplicate.
        let coarse = LevelPartition::new(2, &[0; 20], 1);
        let mut raw = vec![0u32; 20];
        raw[16..].fill(1);
        let fine = LevelPartition::new(5, &raw, 2);
        assert_eq!(fine.areas, vec![16]);
        assert_eq!(deduplicated(&[coarse.clone(), fine.clone()]), vec![(0, 0)]);
        // With a fine region of half the coarse one (IoU 0.5) both go out.
        let mut raw = vec![0u32; 20];
        raw[10..].fill(1);
        let fine = LevelPartition::new(5, &raw, 2);
        assert_eq!(deduplicated(&[coarse, fine]).len(), 3);
    }
}
