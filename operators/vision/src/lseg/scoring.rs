//! From the encoder's stride-2 features to labels: per feature pixel, the cosine with every
//! prompt's embedding over the temperature (logits = (1/t)·cos(F_ij, T_k)), then for every
//! image pixel the logits bilinearly upsampled from the feature grid through the inverse of the
//! input fit, a softmax over the prompts, the probabilities summed per class (synonyms share a
//! class), and the most likely class with its probability and its margin over the second.

use super::labels::LabelSet;
use super::preprocess::InputGeometry;

/// Per-pixel results at the image's size.
#[derive(Clone, Debug, PartialEq)]
pub struct Segmentation {
    pub width: usize,
    pub height: usize,
    /// Class id per pixel (0 = background).
    pub labels: Vec<u16>,
    /// Probability of that class, 0–255.
    pub confidence: Vec<u8>,
    /// Its lead over the second class, 0–255.
    pub margin: Vec<u8>,
}

/// Cosine logits on the feature grid: `features` is [D, hf, wf] (row-major, the encoder's
/// output without the batch axis), `embeddings` K unit vectors of length D. Returns [K, hf·wf].
pub fn feature_logits(features: &[f32], dim: usize, embeddings: &[Vec<f32>], temperature: f32) -> Vec<f32> {
    let pixels = features.len() / dim;
    let mut norm2 = vec![0f32; pixels];
    for d in 0..dim {
        let plane = &features[d * pixels..(d + 1) * pixels];
        for (n, f) in norm2.iter_mut().zip(plane) {
            *n += f * f;
        }
    }
    let mut logits = vec![0f32; embeddings.len() * pixels];
    for (k, e) in embeddings.iter().enumerate() {
        let out = &mut logits[k * pixels..(k + 1) * pixels];
        for d in 0..dim {
            let w = e[d];
            let plane = &features[d * pixels..(d + 1) * pixels];
            for (o, f) in out.iter_mut().zip(plane) {
                *o += w * f;
            }
        }
        for (o, n) in out.iter_mut().zip(&norm2) {
            *o /= n.sqrt().max(1e-12) * temperature;
        }
    }
    logits
}

/// One axis of the inverse fit: for each image coordinate, the two feature cells and the weight
/// of the second (half-pixel centres, edges clamped). `scale` is input pixels per image pixel,
/// `stride` input pixels per feature cell.
fn axis(image: usize, cells: usize, scale: f64, stride: f64) -> Vec<(usize, usize, f32)> {
    (0..image)
        .map(|i| {
            let src = ((i as f64 + 0.5) * scale / stride - 0.5).clamp(0.0, (cells - 1) as f64);
            let lo = src.floor() as usize;
            let hi = (lo + 1).min(cells - 1);
            (lo, hi, (src - lo as f64) as f32)
        })
        .collect()
}

/// Labels at the image's size from [K, hf, wf] logits.
pub fn classify(
    logits: &[f32],
    feature_width: usize,
    feature_height: usize,
    stride: usize,
    geometry: &InputGeometry,
    labels: &LabelSet,
) -> Segmentation {
    let k = labels.words.len();
    let cells = feature_width * feature_height;
    let xs = axis(geometry.width, feature_width, geometry.scale_x, stride as f64);
    let ys = axis(geometry.height, feature_height, geometry.scale_y, stride as f64);
    let n = geometry.width * geometry.height;
    let mut out = Segmentation {
        width: geometry.width,
        height: geometry.height,
        labels: vec![0; n],
        confidence: vec![0; n],
        margin: vec![0; n],
    };
    let mut pixel = vec![0f32; k];
    let mut class_p = vec![0f32; labels.class_count()];
    for (y, &(y0, y1, fy)) in ys.iter().enumerate() {
        for (x, &(x0, x1, fx)) in xs.iter().enumerate() {
            let (a, b, c, d) =
                (y0 * feature_width + x0, y0 * feature_width + x1, y1 * feature_width + x0, y1 * feature_width + x1);
            let (wa, wb, wc, wd) = ((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy);
            let mut max = f32::NEG_INFINITY;
            for (j, p) in pixel.iter_mut().enumerate() {
                let l = &logits[j * cells..(j + 1) * cells];
                *p = wa * l[a] + wb * l[b] + wc * l[c] + wd * l[d];
                max = max.max(*p);
            }
            class_p.iter_mut().for_each(|p| *p = 0.0);
            let mut total = 0.0;
            for (j, p) in pixel.iter().enumerate() {
                let e = (p - max).exp();
                class_p[labels.word_class[j] as usize] += e;
                total += e;
            }
            let (mut best, mut second) = (0usize, f32::NEG_INFINITY);
            let mut best_p = f32::NEG_INFINITY;
            for (id, &p) in class_p.iter().enumerate() {
                if p > best_p {
                    second = best_p;
                    best_p = p;
                    best = id;
                } else if p > second {
                    second = p;
                }
            }
            let i = y * geometry.width + x;
            out.labels[i] = best as u16;
            let p1 = best_p / total;
            let p2 = if second.is_finite() { second / total } else { 0.0 };
            out.confidence[i] = (p1 * 255.0).round() as u8;
            out.margin[i] = ((p1 - p2) * 255.0).round() as u8;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lseg::preprocess::Fit;

    fn words(w: &[&str]) -> Vec<String> {
        w.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn logits_are_cosines_over_the_temperature() {
        // D = 2, a 1x2 grid: pixel 0 points along x (length 3), pixel 1 along y (length 0.5).
        let features = vec![3.0, 0.0, 0.0, 0.5];
        let e = vec![vec![1.0, 0.0], vec![0.6, 0.8]];
        let l = feature_logits(&features, 2, &e, 0.07);
        let close = |a: f32, b: f32| (a - b).abs() < 1e-4;
        assert!(close(l[0], 1.0 / 0.07) && close(l[1], 0.0), "{l:?}");
        assert!(close(l[2], 0.6 / 0.07) && close(l[3], 0.8 / 0.07), "{l:?}");
    }

    #[test]
    fn synonyms_pool_their_probability_and_upsampling_inverts_the_fit() {
        // Two classes; class 2 has two prompts. Feature grid 2x1: left cell votes class 1,
        // right cell class 2 (split between its prompts).
        let set = LabelSet::new(&words(&["wall", "table"]), &[words(&["table", "desk"])], &[]).unwrap();
        assert_eq!(set.word_class, vec![1, 2, 2]);
        // [K=3, hf=1, wf=2]
        let logits = vec![10.0, 0.0, /* table */ 0.0, 9.5, /* desk */ 0.0, 9.5];
        let g = InputGeometry::new(4, 2, 2, Fit::Pad);
        let seg = classify(&logits, 2, 1, 2, &g, &set);
        assert_eq!(seg.labels, vec![1, 1, 2, 2, 1, 1, 2, 2], "each cell covers 2 image pixels");
        // At the right edge, table + desk together beat wall clearly even though each alone
        // scores below wall's 10 on the left.
        assert!(seg.confidence[3] > 240, "{}", seg.confidence[3]);
        // In the middle the two cells blend: margins shrink.
        assert!(seg.margin[1] < seg.margin[0] && seg.margin[2] < seg.margin[3]);
    }

    #[test]
    fn a_resized_input_maps_back_to_every_image_pixel() {
        let set = LabelSet::new(&words(&["a", "b"]), &[], &[]).unwrap();
        // A 3-wide image resized to 4 input pixels, stride 2: 2 feature cells.
        let g = InputGeometry::new(3, 1, 4, Fit::Resize);
        assert_eq!((g.input_width, g.input_height), (4, 4));
        let logits = vec![5.0, -5.0, -5.0, 5.0];
        let seg = classify(&logits, 2, 1, 2, &g, &set);
        assert_eq!(seg.labels, vec![1, 1, 2]);
    }
}
