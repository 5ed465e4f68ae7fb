//! SAM's automatic mask generator with the post-processing of §3.2.3: prompt the decoder with a
//! grid of points in batches, then filter each batch's masks **in this order** —
//! 1. predicted IoU > 0.88,
//! 2. stability ≥ 0.92: `|logits > t + 1| / |logits > t − 1|` with `t` = 0 (offset 1.0),
//! 3. box non-maximum suppression at IoU 0.7 over all batches (highest predicted IoU first),
//! 4. masks under 10 pixels removed;
//!
//! then sort by area, descending. Granularity comes from which multimask tokens are kept and
//! how dense the grid is ([`Granularity::for_level`]).
//!
//! The decoder is behind [`PromptDecoder`], so this runs on the ONNX model of the inference
//! library or, in tests, on synthetic logits.

use cellflow_schemas::mask_set::Run;
use cellflow_schemas::{MaskProps, MaskSetBuilder};

use super::contract::{LongestSideResize, MASK_THRESHOLD};

/// The thresholds of §3.2.3.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AmgFilters {
    pub pred_iou: f32,
    pub stability: f32,
    pub stability_offset: f32,
    pub box_nms_iou: f64,
    pub min_area: u64,
}

impl Default for AmgFilters {
    fn default() -> AmgFilters {
        AmgFilters { pred_iou: 0.88, stability: 0.92, stability_offset: 1.0, box_nms_iou: 0.7, min_area: 10 }
    }
}

/// Which of SAM's three multimask outputs to keep (0 = subpart, 1 = part, 2 = whole, the order
/// the decoder tends to give them in) and the grid's points per side.
#[derive(Clone, Debug, PartialEq)]
pub struct Granularity {
    pub tokens: Vec<usize>,
    pub points_per_side: usize,
}

impl Granularity {
    /// Level 1 (a few large regions) to 6 (parts): coarse levels keep the "whole" token on a
    /// sparse grid, fine levels the "subpart" token on a dense one; level 4 is SAM's default
    /// generator (all three tokens, 32 points per side).
    pub fn for_level(level: u8) -> Granularity {
        let (tokens, points_per_side) = match level {
            0 | 1 => (vec![2], 8),
            2 => (vec![2], 16),
            3 => (vec![1, 2], 16),
            4 => (vec![0, 1, 2], 32),
            5 => (vec![0, 1], 32),
            _ => (vec![0], 64),
        };
        Granularity { tokens, points_per_side }
    }
}

/// The grid of `n × n` points at the centres of equal cells of a `width`×`height` image.
pub fn point_grid(n: usize, width: usize, height: usize) -> Vec<[f64; 2]> {
    let mut points = Vec::with_capacity(n * n);
    for j in 0..n {
        for i in 0..n {
            points.push([(i as f64 + 0.5) / n as f64 * width as f64, (j as f64 + 0.5) / n as f64 * height as f64]);
        }
    }
    points
}

/// What the decoder returns for a batch of single-point prompts: for prompt `b` and token `m`,
/// `logits[b][m]` is a `width`×`height` row-major mask of logits at the original image size
/// (`orig_im_size`), `iou[b][m]` its predicted IoU.
pub struct DecodedBatch {
    pub logits: Vec<Vec<Vec<f32>>>,
    pub iou: Vec<Vec<f32>>,
}

/// Why masks could not be generated.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AmgError {
    #[error("decoder: {0}")]
    Decoder(String),
    #[error(
        "the decoder returned {found} for a batch of {expected} prompts of {tokens} masks each at {width}x{height}"
    )]
    Shape { expected: usize, tokens: usize, width: usize, height: usize, found: String },
}

/// A prompt decoder: one foreground point per prompt, in the encoder's 1024 frame.
pub trait PromptDecoder {
    /// Masks per prompt the decoder returns (3 for SAM's multimask output).
    fn tokens(&self) -> usize;
    fn decode(&mut self, points: &[[f32; 2]], width: usize, height: usize) -> Result<DecodedBatch, AmgError>;
}

/// A mask that passed the filters.
#[derive(Clone, Debug, PartialEq)]
pub struct Proposal {
    pub runs: Vec<Run>,
    pub area: u64,
    /// `[x0, y0, x1, y1]`, inclusive.
    pub bbox: [u32; 4],
    pub predicted_iou: f32,
    pub stability: f32,
    pub token: usize,
}

/// How many masks each filter let through, for logs and tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FilterCounts {
    pub decoded: usize,
    pub after_iou: usize,
    pub after_stability: usize,
    pub after_nms: usize,
    pub after_area: usize,
}

/// Stability score of one mask's logits: `|l > t + offset| / |l > t − offset|` (1 for a
/// mask with no pixel above `t − offset`).
pub fn stability_score(logits: &[f32], offset: f32) -> f32 {
    let (mut inner, mut outer) = (0u64, 0u64);
    for &l in logits {
        inner += u64::from(l > MASK_THRESHOLD + offset);
        outer += u64::from(l > MASK_THRESHOLD - offset);
    }
    if outer == 0 { 1.0 } else { inner as f32 / outer as f32 }
}

/// The binarised mask (`logit > 0`) as runs, with its area and box; `None` when empty.
fn binarise(logits: &[f32], width: usize) -> Option<(Vec<Run>, u64, [u32; 4])> {
    let mut runs = Vec::new();
    let (mut area, mut bbox) = (0u64, [u32::MAX, u32::MAX, 0, 0]);
    for (y, row) in logits.chunks_exact(width.max(1)).enumerate() {
        let mut x = 0;
        while x < width {
            if row[x] <= MASK_THRESHOLD {
                x += 1;
                continue;
            }
            let start = x;
            while x < width && row[x] > MASK_THRESHOLD {
                x += 1;
            }
            runs.push([(y * width + start) as u32, (x - start) as u32]);
            area += (x - start) as u64;
            bbox = [bbox[0].min(start as u32), bbox[1].min(y as u32), bbox[2].max(x as u32 - 1), bbox[3].max(y as u32)];
        }
    }
    (area > 0).then_some((runs, area, bbox))
}

/// IoU of two inclusive boxes.
pub fn box_iou(a: [u32; 4], b: [u32; 4]) -> f64 {
    let area = |r: [u32; 4]| (r[2] as f64 - r[0] as f64 + 1.0) * (r[3] as f64 - r[1] as f64 + 1.0);
    let w = (a[2].min(b[2]) as f64 - a[0].max(b[0]) as f64 + 1.0).max(0.0);
    let h = (a[3].min(b[3]) as f64 - a[1].max(b[1]) as f64 + 1.0).max(0.0);
    let inter = w * h;
    inter / (area(a) + area(b) - inter)
}

/// Greedy box NMS: highest predicted IoU first (ties by order), dropping any box overlapping a
/// kept one by more than `threshold`.
pub fn box_nms(proposals: Vec<Proposal>, threshold: f64) -> Vec<Proposal> {
    let mut order: Vec<usize> = (0..proposals.len()).collect();
    order.sort_by(|&a, &b| proposals[b].predicted_iou.total_cmp(&proposals[a].predicted_iou).then(a.cmp(&b)));
    let mut kept: Vec<usize> = Vec::new();
    for i in order {
        if kept.iter().all(|&k| box_iou(proposals[i].bbox, proposals[k].bbox) <= threshold) {
            kept.push(i);
        }
    }
    let mut slots: Vec<Option<Proposal>> = proposals.into_iter().map(Some).collect();
    kept.into_iter().map(|i| slots[i].take().expect("kept once")).collect()
}

/// Filters 1 and 2 on one decoded batch (the thresholds are strict for IoU, inclusive for
/// stability, as §3.2.3 writes them).
pub fn filter_batch(
    batch: &DecodedBatch,
    tokens: &[usize],
    width: usize,
    filters: &AmgFilters,
    counts: &mut FilterCounts,
) -> Vec<Proposal> {
    let mut out = Vec::new();
    for (logits, ious) in batch.logits.iter().zip(&batch.iou) {
        for &t in tokens {
            let (Some(l), Some(&iou)) = (logits.get(t), ious.get(t)) else { continue };
            counts.decoded += 1;
            // Strictly above; a NaN prediction fails too.
            if iou.partial_cmp(&filters.pred_iou) != Some(std::cmp::Ordering::Greater) {
                continue;
            }
            counts.after_iou += 1;
            let stability = stability_score(l, filters.stability_offset);
            if stability < filters.stability {
                continue;
            }
            counts.after_stability += 1;
            if let Some((runs, area, bbox)) = binarise(l, width) {
                out.push(Proposal { runs, area, bbox, predicted_iou: iou, stability, token: t });
            }
        }
    }
    out
}

/// Runs the generator over a `width`×`height` image at `granularity`, `batch` prompts at a
/// time; returns the proposals that pass every filter, largest first, and the filter counts.
pub fn generate(
    decoder: &mut dyn PromptDecoder,
    width: usize,
    height: usize,
    granularity: &Granularity,
    filters: &AmgFilters,
    batch: usize,
) -> Result<(Vec<Proposal>, FilterCounts), AmgError> {
    let resize = LongestSideResize::new(width, height);
    let points: Vec<[f32; 2]> = point_grid(granularity.points_per_side, width, height)
        .into_iter()
        .map(|p| resize.to_encoder_frame(p))
        .collect();
    let mut counts = FilterCounts::default();
    let mut proposals = Vec::new();
    for chunk in points.chunks(batch.max(1)) {
        let decoded = decoder.decode(chunk, width, height)?;
        let tokens = decoder.tokens();
        let shape_ok = decoded.logits.len() == chunk.len()
            && decoded.iou.len() == chunk.len()
            && decoded.logits.iter().all(|m| m.len() == tokens && m.iter().all(|l| l.len() == width * height))
            && decoded.iou.iter().all(|i| i.len() == tokens);
        if !shape_ok {
            return Err(AmgError::Shape {
                expected: chunk.len(),
                tokens,
                width,
                height,
                found: format!("{} prompts", decoded.logits.len()),
            });
        }
        proposals.extend(filter_batch(&decoded, &granularity.tokens, width, filters, &mut counts));
    }
    let mut kept = box_nms(proposals, filters.box_nms_iou);
    counts.after_nms = kept.len();
    kept.retain(|p| p.area >= filters.min_area);
    counts.after_area = kept.len();
    kept.sort_by(|a, b| b.area.cmp(&a.area).then(b.predicted_iou.total_cmp(&a.predicted_iou)));
    Ok((kept, counts))
}

/// The proposals as a mask set (overlapping masks: runs), each with its predicted IoU as the
/// score, its stability and `level`.
pub fn to_mask_set(proposals: &[Proposal], builder: &mut MaskSetBuilder, level: u8) {
    for p in proposals {
        builder.push_runs(
            p.runs.clone(),
            MaskProps { score: p.predicted_iou, stability: p.stability, level: level as u32 },
        );
    }
}
