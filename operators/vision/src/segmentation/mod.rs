//! Multi-granularity segmentation without model weights: the offline stand-in for Semantic-SAM's
//! granularity slider (§3.2.3), levels 1 (a few large regions) to 6 (parts).
//!
//! The method is hierarchical graph-based RGB-D segmentation:
//! 1. Felzenszwalb–Huttenlocher's graph segmentation (IJCV 2004) of the 4-connected
//!    pixel graph, with an edge weight of colour distance plus depth-discontinuity and
//!    normal-crease terms ([`rgbd_image`], [`felzenszwalb`]);
//!    — an over-segmentation;
//! 2. levels 6..1 merge its regions greedily over their adjacency graph, cheapest pair
//!    first (a binary partition tree, Salembier and Garrido 2000, as in the hierarchical
//!    graph-based segmentation of Grundmann et al., CVPR 2010), cut at increasing costs
//!    ([`region_merging`]);
//! 3. each level is post-processed as §3.2.3 states ([`postprocess`]): regions under 10 pixels
//!    are dropped, the rest sorted by area (descending), near-duplicates (IoU > 0.7) merged when
//!    several levels go out together.
//!
//! Without depth the geometric terms are 0 and colour alone decides. [`quality`] measures a
//! level against ground-truth instance masks (precision and recall of masks matched at
//! IoU ≥ 0.5).

pub mod felzenszwalb;
pub mod postprocess;
pub mod quality;
pub mod region_merging;
pub mod rgbd_image;

pub use postprocess::{LevelPartition, MIN_REGION_PIXELS, NEAR_DUPLICATE_IOU};
pub use region_merging::{LevelCut, RegionCostWeights};
pub use rgbd_image::{CueWeights, PinholeIntrinsics, RgbdImage};

/// The most pixels an image may have (labels and areas are `u32`; 8192×8192 is plenty).
pub const MAX_PIXELS: usize = 8192 * 8192;
/// The granularity levels.
pub const LEVELS: std::ops::RangeInclusive<u8> = 1..=6;

/// Why an image could not be segmented.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SegmentError {
    #[error("{what} has {found} pixels, the image needs {expected}")]
    Shape { what: &'static str, expected: usize, found: usize },
    #[error("a {width}x{height} image is larger than the {MAX_PIXELS} pixels this segmenter takes")]
    TooLarge { width: usize, height: usize },
    #[error("level {0} is not a granularity level (1..=6)")]
    Level(u8),
}

/// Parameters of the hierarchy. The defaults were tuned on `camera/sim` views of the cell
/// (`docs/decisions.md`, "Weight-free segmentation").
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentParams {
    /// Gaussian σ of the colour smoothing (pixels).
    pub sigma: f32,
    /// Felzenszwalb–Huttenlocher's k for level 6, per 640×480 image (scaled with the area).
    pub k: f32,
    /// Level 6's minimum region size as a fraction of the image.
    pub min_size_frac: f32,
    pub cues: CueWeights,
    pub region_cost: RegionCostWeights,
    /// The cuts of levels 6, 5, 4, 3, 2, 1 (in that order: increasing cost). Level 6 cuts the
    /// tree too: the graph segmentation is an over-segmentation whose texture fragments
    /// (checker squares, grain) merge before anything else.
    pub cuts: [LevelCut; 6],
}

impl Default for SegmentParams {
    fn default() -> SegmentParams {
        let cut = |max_cost, min_size_frac| LevelCut { max_cost, min_size_frac };
        SegmentParams {
            sigma: 0.8,
            k: 400.0,
            min_size_frac: 0.0002,
            cues: CueWeights::default(),
            region_cost: RegionCostWeights::default(),
            cuts: [
                cut(8.0, 0.0003),
                cut(14.0, 0.0005),
                cut(22.0, 0.001),
                cut(35.0, 0.002),
                cut(60.0, 0.004),
                cut(120.0, 0.01),
            ],
        }
    }
}

/// The partitions of the levels asked for.
#[derive(Clone, Debug)]
pub struct Hierarchy {
    pub width: usize,
    pub height: usize,
    /// Coarse to fine, only the levels asked for.
    pub levels: Vec<LevelPartition>,
}

impl Hierarchy {
    pub fn level(&self, level: u8) -> Option<&LevelPartition> {
        self.levels.iter().find(|l| l.level == level)
    }
}

/// Segments `image` at each level in `levels` (any of 1..=6; all are computed in one pass down
/// to the coarsest asked for).
pub fn segment(image: &RgbdImage<'_>, params: &SegmentParams, levels: &[u8]) -> Result<Hierarchy, SegmentError> {
    image.check()?;
    if let Some(&bad) = levels.iter().find(|l| !LEVELS.contains(l)) {
        return Err(SegmentError::Level(bad));
    }
    let (w, h) = (image.width, image.height);
    let n = w * h;
    let mut out = Hierarchy { width: w, height: h, levels: vec![] };
    if n == 0 || levels.is_empty() {
        return Ok(out);
    }
    let cues = rgbd_image::PixelCues::new(image, params.sigma, params.cues);
    let scale = n as f32 / (640.0 * 480.0);
    let min_size = ((params.min_size_frac * n as f32).ceil() as u32).max(1);
    let mut sets = felzenszwalb::segment(&cues, params.k * scale, min_size);
    let (finest, count) = felzenszwalb::labels_of(&mut sets, n);
    let mut partitions = Vec::new();
    let mut merger = region_merging::RegionMerger::new(&cues, &finest, count, params.region_cost);
    let coarsest = *levels.iter().min().expect("not empty");
    for (i, cut) in params.cuts.iter().enumerate() {
        let level = 6 - i as u8;
        if level < coarsest {
            break;
        }
        merger.cut(*cut);
        if levels.contains(&level) {
            let (labels, count) = merger.labels(&finest);
            debug_assert_eq!(count, merger.region_count());
            partitions.push(LevelPartition::new(level, &labels, count));
        }
    }
    partitions.sort_by_key(|p| p.level);
    out.levels = partitions;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three boxes on a floor, seen from above: depth separates what colour does not.
    fn scene(w: usize, h: usize) -> (Vec<[u8; 3]>, Vec<f32>) {
        let mut rgb = vec![[150u8, 150, 140]; w * h];
        let mut depth = vec![3.0f32; w * h];
        let boxes = [
            (10, 10, 30, 25, [200u8, 120, 40], 2.2f32),
            (45, 12, 70, 40, [150, 150, 140], 2.5),
            (20, 32, 38, 44, [40, 90, 200], 2.6),
        ];
        for (x0, y0, x1, y1, c, z) in boxes {
            for y in y0..y1 {
                for x in x0..x1 {
                    rgb[y * w + x] = c;
                    depth[y * w + x] = z;
                }
            }
        }
        // A checker texture on the floor: colour edges that are not object edges.
        for y in 0..h {
            for x in 0..w {
                if depth[y * w + x] == 3.0 && ((x / 8) + (y / 8)) % 2 == 0 {
                    rgb[y * w + x] = [120, 120, 112];
                }
            }
        }
        (rgb, depth)
    }

    #[test]
    fn levels_are_nested_and_coarser_levels_have_fewer_regions() {
        let (w, h) = (80, 50);
        let (rgb, depth) = scene(w, h);
        let image = RgbdImage { width: w, height: h, rgb: &rgb, depth_m: Some(&depth), intrinsics: None };
        let all: Vec<u8> = LEVELS.collect();
        let hierarchy = segment(&image, &SegmentParams::default(), &all).unwrap();
        assert_eq!(hierarchy.levels.iter().map(|l| l.level).collect::<Vec<_>>(), all);
        for pair in hierarchy.levels.windows(2) {
            let (coarse, fine) = (&pair[0], &pair[1]);
            assert!(coarse.areas.len() <= fine.areas.len(), "level {} has more regions", coarse.level);
            // Every fine region lies in one coarse region.
            let mut container = vec![None; fine.areas.len() + 1];
            for (f, c) in fine.labels.iter().zip(&coarse.labels) {
                if *f == 0 || *c == 0 {
                    continue;
                }
                let slot = container[*f as usize].get_or_insert(*c);
                assert_eq!(slot, c, "fine region {f} of level {} straddles two coarse regions", fine.level);
            }
        }
    }

    #[test]
    fn the_same_colour_at_another_depth_is_another_region_only_with_depth() {
        let (w, h) = (80, 50);
        let (rgb, depth) = scene(w, h);
        // Box 2 has the floor's colour: only its depth tells it apart.
        let inside = 25 * w + 57;
        let outside = 45 * w + 75;
        let image = RgbdImage { width: w, height: h, rgb: &rgb, depth_m: Some(&depth), intrinsics: None };
        let with_depth = segment(&image, &SegmentParams::default(), &[3]).unwrap();
        let l = &with_depth.levels[0].labels;
        assert_ne!(l[inside], l[outside]);
        let rgb_only = RgbdImage { depth_m: None, ..image };
        let without = segment(&rgb_only, &SegmentParams::default(), &[3]).unwrap();
        let l = &without.levels[0].labels;
        assert_eq!(l[inside], l[outside], "colour alone cannot see box 2");
    }

    #[test]
    fn bad_inputs_are_errors_and_empty_images_have_no_regions() {
        let rgb = vec![[0u8; 3]; 6];
        let image = RgbdImage { width: 3, height: 3, rgb: &rgb, depth_m: None, intrinsics: None };
        assert!(matches!(segment(&image, &SegmentParams::default(), &[4]), Err(SegmentError::Shape { .. })));
        let image = RgbdImage { width: 3, height: 2, rgb: &rgb, depth_m: None, intrinsics: None };
        assert_eq!(segment(&image, &SegmentParams::default(), &[7]).unwrap_err(), SegmentError::Level(7));
        let depth = [1.0f32; 5];
        let bad_depth = RgbdImage { depth_m: Some(&depth), ..image };
        assert!(matches!(segment(&bad_depth, &SegmentParams::default(), &[4]), Err(SegmentError::Shape { .. })));
        let empty = RgbdImage { width: 0, height: 0, rgb: &[], depth_m: None, intrinsics: None };
        assert!(segment(&empty, &SegmentParams::default(), &[1, 6]).unwrap().levels.is_empty());
        // 6 pixels: one region of fewer than 10 pixels, dropped.
        let tiny = segment(&image, &SegmentParams::default(), &[6]).unwrap();
        assert!(tiny.levels[0].areas.is_empty());
    }

    #[test]
    fn non_finite_depth_is_no_depth() {
        let (w, h) = (80, 50);
        let (rgb, mut depth) = scene(w, h);
        for (i, d) in depth.iter_mut().enumerate() {
            if i % 7 == 0 {
                *d = [f32::NAN, f32::INFINITY, -1.0][i % 3];
            }
        }
        let image = RgbdImage { width: w, height: h, rgb: &rgb, depth_m: Some(&depth), intrinsics: None };
        let hierarchy = segment(&image, &SegmentParams::default(), &[2, 6]).unwrap();
        for level in &hierarchy.levels {
            assert!(!level.areas.is_empty());
            assert_eq!(level.areas.iter().sum::<u64>(), level.labels.iter().filter(|&&l| l > 0).count() as u64);
        }
    }
}
