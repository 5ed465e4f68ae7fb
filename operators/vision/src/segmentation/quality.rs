//! Quality of a partition against ground-truth instance masks: a predicted mask and a true
//! mask match when their IoU is at least 0.5 (at most one match each, since two masks of one
//! partition cannot both overlap a third by more than half). Precision is the fraction of
//! predicted masks that match, recall the fraction of true masks that do. True masks smaller
//! than `min_truth_area` are ignored, and so are predicted masks whose best partner is one.

use std::collections::HashMap;

/// The IoU at which masks match.
pub const MATCH_IOU: f64 = 0.5;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MatchQuality {
    pub predicted: usize,
    pub truth: usize,
    pub matched: usize,
}

impl MatchQuality {
    pub fn precision(&self) -> f64 {
        if self.predicted == 0 { 0.0 } else { self.matched as f64 / self.predicted as f64 }
    }
    pub fn recall(&self) -> f64 {
        if self.truth == 0 { 0.0 } else { self.matched as f64 / self.truth as f64 }
    }
    /// Harmonic mean of precision and recall.
    pub fn f1(&self) -> f64 {
        let (p, r) = (self.precision(), self.recall());
        if p + r == 0.0 { 0.0 } else { 2.0 * p * r / (p + r) }
    }
    /// Sums counts over several images.
    pub fn add(&mut self, other: &MatchQuality) {
        self.predicted += other.predicted;
        self.truth += other.truth;
        self.matched += other.matched;
    }
}

/// Matches `predicted` (region per pixel, 0 = none) against `truth` (instance per pixel,
/// 0 = none); both of one image.
pub fn match_partitions(predicted: &[u32], truth: &[u32], min_truth_area: u64) -> MatchQuality {
    assert_eq!(predicted.len(), truth.len(), "one image");
    let mut pred_area: HashMap<u32, u64> = HashMap::new();
    let mut true_area: HashMap<u32, u64> = HashMap::new();
    let mut overlap: HashMap<(u32, u32), u64> = HashMap::new();
    for (&p, &t) in predicted.iter().zip(truth) {
        if p != 0 {
            *pred_area.entry(p).or_default() += 1;
        }
        if t != 0 {
            *true_area.entry(t).or_default() += 1;
        }
        if p != 0 && t != 0 {
            *overlap.entry((p, t)).or_default() += 1;
        }
    }
    let counted = |t: &u32| true_area[t] >= min_truth_area;
    let mut best: HashMap<u32, (f64, u32)> = HashMap::new();
    for (&(p, t), &inter) in &overlap {
        let iou = inter as f64 / (pred_area[&p] + true_area[&t] - inter) as f64;
        let e = best.entry(p).or_insert((0.0, t));
        if iou > e.0 {
            *e = (iou, t);
        }
    }
    let mut quality = MatchQuality { truth: true_area.keys().filter(|t| counted(t)).count(), ..Default::default() };
    for p in pred_area.keys() {
        match best.get(p) {
            Some(&(iou, t)) if !counted(&t) && iou >= MATCH_IOU => {}
            Some(&(iou, _)) if iou >= MATCH_IOU => {
                quality.predicted += 1;
                quality.matched += 1;
            }
            _ => quality.predicted += 1,
        }
    }
    quality
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_need_half_the_union() {
        // Truth: 1 = left 6 px, 2 = right 4 px. Prediction: 1 = left 5 px, 2 = the other 5.
        let truth = [1, 1, 1, 1, 1, 1, 2, 2, 2, 2];
        let pred = [1, 1, 1, 1, 1, 2, 2, 2, 2, 2];
        let q = match_partitions(&pred, &truth, 1);
        // IoU(1,1) = 5/6, IoU(2,2) = 4/5: both match.
        assert_eq!(q, MatchQuality { predicted: 2, truth: 2, matched: 2 });
        let one_blob = [1u32; 10];
        let q = match_partitions(&one_blob, &truth, 1);
        // IoU with truth 1 = 0.6: one match, truth 2 missed.
        assert_eq!(q, MatchQuality { predicted: 1, truth: 2, matched: 1 });
        assert_eq!((q.precision(), q.recall()), (1.0, 0.5));
        // Ignoring truths under 5 px drops truth 2 from recall.
        assert_eq!(match_partitions(&pred, &truth, 5), MatchQuality { predicted: 1, truth: 1, matched: 1 });
    }
}
