//! The generator on synthetic logits, no model: a decoder that knows three discs and answers a
//! point prompt as SAM would (a "whole" mask of the disc under the point, a "part" half-disc,
//! a poor "subpart" guess), so each filter's effect and their order can be checked.

use cellflow_schemas::{MaskSetBuilder, MaskSetView};

use super::amg::*;
use super::contract::LongestSideResize;

const W: usize = 160;
const H: usize = 120;
const DISCS: [(f64, f64, f64); 3] = [(40.0, 40.0, 25.0), (110.0, 50.0, 30.0), (70.0, 95.0, 15.0)];

/// Logits that fall off steeply from a shape's border (stable) or gently (unstable).
fn disc_logits(cx: f64, cy: f64, r: f64, steep: f32, half: bool) -> Vec<f32> {
    (0..W * H)
        .map(|i| {
            let (x, y) = ((i % W) as f64, (i / W) as f64);
            if half && x > cx {
                return -10.0;
            }
            steep * (r - ((x - cx).powi(2) + (y - cy).powi(2)).sqrt()) as f32
        })
        .collect()
}

struct Discs {
    calls: usize,
}

impl PromptDecoder for Discs {
    fn tokens(&self) -> usize {
        3
    }
    fn decode(&mut self, points: &[[f32; 2]], width: usize, height: usize) -> Result<DecodedBatch, AmgError> {
        self.calls += 1;
        let resize = LongestSideResize::new(width, height);
        let mut logits = Vec::new();
        let mut iou = Vec::new();
        for p in points {
            // Back to image pixels from the 1024 frame.
            let (x, y) =
                (p[0] as f64 * W as f64 / resize.new_width as f64, p[1] as f64 * H as f64 / resize.new_height as f64);
            match DISCS.iter().find(|(cx, cy, r)| (x - cx).powi(2) + (y - cy).powi(2) < r * r) {
                Some(&(cx, cy, r)) => {
                    logits.push(vec![
                        disc_logits(x, y, 4.5, 40.0, false),
                        disc_logits(cx, cy, r, 8.0, true),
                        disc_logits(cx, cy, r, 8.0, false),
                    ]);
                    iou.push(vec![0.5, 0.9, 0.95]);
                }
                None => {
                    // The background: confident but unstable (shallow logits), or unconfident.
                    logits.push(vec![
                        disc_logits(x, y, 40.0, 0.02, false),
                        disc_logits(x, y, 40.0, 0.02, false),
                        disc_logits(x, y, 40.0, 4.0, false),
                    ]);
                    iou.push(vec![0.95, 0.95, 0.7]);
                }
            }
        }
        Ok(DecodedBatch { logits, iou })
    }
}

#[test]
fn the_whole_token_on_a_grid_gives_one_mask_per_disc() {
    let mut decoder = Discs { calls: 0 };
    let (masks, counts) = generate(&mut decoder, W, H, &Granularity::for_level(2), &AmgFilters::default(), 64).unwrap();
    assert_eq!(decoder.calls, 4, "16×16 points in batches of 64");
    assert_eq!(masks.len(), 3, "{counts:?}");
    // Largest first: disc 2 (r 30), disc 1 (r 25), disc 3 (r 15).
    let centres: Vec<[u32; 4]> = masks.iter().map(|m| m.bbox).collect();
    assert!(centres[0][0] >= 79 && centres[0][2] <= 141, "{centres:?}");
    assert!(masks.windows(2).all(|p| p[0].area >= p[1].area));
    assert!(counts.after_iou < counts.decoded && counts.after_nms < counts.after_stability);
    let mut builder = MaskSetBuilder::new(W as u32, H as u32);
    to_mask_set(&masks, &mut builder, 2);
    let msg = builder.build().unwrap();
    let view = MaskSetView::parse(&msg).unwrap();
    assert_eq!(view.len(), 3);
    assert!((view.masks[0].score - 0.95).abs() < 1e-6 && view.masks[0].level == 2);
    assert!(view.contains(0, 110, 50));
}

#[test]
fn finer_levels_keep_finer_tokens() {
    let mut decoder = Discs { calls: 0 };
    let (part, _) = generate(&mut decoder, W, H, &Granularity::for_level(5), &AmgFilters::default(), 64).unwrap();
    // Level 5 keeps subpart (IoU 0.5, dropped) and part (the half discs): three halves.
    assert_eq!(part.len(), 3);
    assert!(part.iter().all(|p| p.token == 1));
    let whole = &generate(&mut decoder, W, H, &Granularity::for_level(1), &AmgFilters::default(), 16).unwrap().0;
    assert!(whole.iter().all(|p| p.token == 2));
    assert!(whole[0].area > part[0].area);
    assert_eq!(Granularity::for_level(6).points_per_side, 64);
}

#[test]
fn each_threshold_is_where_the_thesis_puts_it() {
    let f = AmgFilters::default();
    let square = |x0: usize, y0: usize, side: usize, steep: f32| -> Vec<f32> {
        (0..W * H)
            .map(|i| {
                let (x, y) = (i % W, i / W);
                let inside = x >= x0 && x < x0 + side && y >= y0 && y < y0 + side;
                if inside { 5.0 * steep } else { -5.0 * steep }
            })
            .collect()
    };
    // IoU exactly 0.88 is out (strictly greater), 0.8801 in.
    let batch = DecodedBatch { logits: vec![vec![square(10, 10, 20, 1.0)]; 2], iou: vec![vec![0.88], vec![0.8801]] };
    let mut counts = FilterCounts::default();
    assert_eq!(filter_batch(&batch, &[0], W, &f, &mut counts).len(), 1);
    // Stability: logits 0.5 inside (above t − 1 and below t + 1) make the score 0.
    let soft: Vec<f32> = square(10, 10, 20, 0.1);
    assert_eq!(stability_score(&soft, 1.0), 0.0);
    assert_eq!(stability_score(&square(10, 10, 20, 1.0), 1.0), 1.0);
    // 92 of 100 pixels above t + 1, all 100 above t − 1: exactly 0.92 passes.
    let mut edge = vec![-5.0f32; W * H];
    for (i, v) in edge.iter_mut().take(100).enumerate() {
        *v = if i < 92 { 5.0 } else { 0.5 };
    }
    assert!((stability_score(&edge, 1.0) - 0.92).abs() < 1e-6);
    let batch = DecodedBatch { logits: vec![vec![edge]], iou: vec![vec![0.9]] };
    assert_eq!(filter_batch(&batch, &[0], W, &f, &mut FilterCounts::default()).len(), 1);
    // NMS at 0.7: IoU exactly 0.7 survives, above it the lower score goes.
    let p = |bbox, iou| Proposal { runs: vec![], area: 100, bbox, predicted_iou: iou, stability: 1.0, token: 0 };
    let kept = box_nms(vec![p([0, 0, 9, 9], 0.9), p([0, 0, 9, 6], 0.95)], 0.7);
    assert_eq!(kept.len(), 2, "IoU 70/100 = 0.7 is not above the threshold");
    let kept = box_nms(vec![p([0, 0, 9, 9], 0.9), p([0, 0, 9, 7], 0.95)], 0.7);
    assert_eq!(kept.len(), 1);
    assert_eq!(kept[0].predicted_iou, 0.95);
    assert!((box_iou([0, 0, 9, 9], [5, 0, 14, 9]) - 50.0 / 150.0).abs() < 1e-12);
}

/// An unstable mask with the highest predicted IoU must be removed before NMS, or it would
/// suppress the good mask in its place and leave nothing.
struct UnstableFirst;

impl PromptDecoder for UnstableFirst {
    fn tokens(&self) -> usize {
        2
    }
    fn decode(&mut self, points: &[[f32; 2]], _w: usize, _h: usize) -> Result<DecodedBatch, AmgError> {
        let good = disc_logits(80.0, 60.0, 20.0, 4.0, false);
        let unstable = disc_logits(80.0, 60.0, 21.0, 0.02, false);
        Ok(DecodedBatch { logits: vec![vec![unstable, good]; points.len()], iou: vec![vec![0.99, 0.9]; points.len()] })
    }
}

#[test]
fn stability_filters_before_nms_and_small_masks_go_last() {
    let g = Granularity { tokens: vec![0, 1], points_per_side: 1 };
    let (masks, counts) = generate(&mut UnstableFirst, W, H, &g, &AmgFilters::default(), 8).unwrap();
    assert_eq!(masks.len(), 1);
    assert_eq!(masks[0].token, 1);
    assert_eq!(counts, FilterCounts { decoded: 2, after_iou: 2, after_stability: 1, after_nms: 1, after_area: 1 });
    // The subpart guess, a disc of radius 4.5 (69 px), survives min_area 10 and goes
    // with min_area 100. (One prompt, at the image centre, which is in no disc: use a grid of 2.)
    let tiny = Granularity { tokens: vec![0], points_per_side: 2 };
    let loose = AmgFilters { pred_iou: 0.4, ..AmgFilters::default() };
    let (kept, _) = generate(&mut Discs { calls: 0 }, W, H, &tiny, &loose, 4).unwrap();
    assert!(
        !kept.is_empty() && kept.iter().all(|m| m.area < 100 && m.area >= 10),
        "{:?}",
        kept.iter().map(|m| m.area).collect::<Vec<_>>()
    );
    let strict = AmgFilters { min_area: 100, ..loose };
    let (kept, counts) = generate(&mut Discs { calls: 0 }, W, H, &tiny, &strict, 4).unwrap();
    assert!(kept.is_empty() && counts.after_nms > 0, "{counts:?}");
}

struct Wrong;

impl PromptDecoder for Wrong {
    fn tokens(&self) -> usize {
        3
    }
    fn decode(&mut self, points: &[[f32; 2]], _w: usize, _h: usize) -> Result<DecodedBatch, AmgError> {
        Ok(DecodedBatch { logits: vec![vec![vec![0.0; 10]; 3]; points.len()], iou: vec![vec![0.9; 3]; points.len()] })
    }
}

#[test]
fn a_decoder_of_the_wrong_shape_is_an_error() {
    let err = generate(&mut Wrong, W, H, &Granularity::for_level(1), &AmgFilters::default(), 4).err().unwrap();
    assert!(err.to_string().contains("160x120"), "{err}");
}
