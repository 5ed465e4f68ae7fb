//! The SAM ONNX export contract (the encoder and the prompt decoder that Segment Anything's
//! export script and MobileSAM's produce), as plain data transforms:
//!
//! - **encoder** input `1×3×1024×1024` f32: the image resized so its longest side is 1024
//!   (aspect kept), normalised per channel with mean (123.675, 116.28, 103.53) and std
//!   (58.395, 57.12, 57.375), then padded with zeros at the bottom and right; output
//!   `image_embeddings` `1×256×64×64`;
//! - **decoder** inputs `image_embeddings`, `point_coords` `B×N×2` (x, y in the frame of the
//!   1024-longest-side resize), `point_labels` `B×N` (1 foreground, 0 background, −1 padding),
//!   `mask_input` `B×1×256×256`, `has_mask_input` `B`, `orig_im_size` `2` (h, w); outputs
//!   `masks` (logits at `orig_im_size`), `iou_predictions` `B×M`, `low_res_masks` `B×M×256×256`.

/// The encoder's input side.
pub const ENCODER_SIDE: usize = 1024;
/// Per-channel mean and standard deviation of the normalisation (RGB, 0..255 scale).
pub const PIXEL_MEAN: [f32; 3] = [123.675, 116.28, 103.53];
pub const PIXEL_STD: [f32; 3] = [58.395, 57.12, 57.375];
/// `image_embeddings`: channels and spatial size.
pub const EMBEDDING_SHAPE: [usize; 4] = [1, 256, 64, 64];
/// `mask_input` / `low_res_masks` side.
pub const LOW_RES_SIDE: usize = 256;
/// Logits above this are inside a mask.
pub const MASK_THRESHOLD: f32 = 0.0;

/// The resize that puts an image's longest side at [`ENCODER_SIDE`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LongestSideResize {
    pub width: usize,
    pub height: usize,
    /// Size after the resize (before padding).
    pub new_width: usize,
    pub new_height: usize,
}

impl LongestSideResize {
    /// As Segment Anything's `ResizeLongestSide.get_preprocess_shape`: scale = 1024 / long
    /// side, each side rounded to the nearest integer (`int(x + 0.5)`).
    pub fn new(width: usize, height: usize) -> LongestSideResize {
        let scale = ENCODER_SIDE as f64 / width.max(height).max(1) as f64;
        let round = |v: usize| ((v as f64 * scale) + 0.5) as usize;
        LongestSideResize { width, height, new_width: round(width), new_height: round(height) }
    }

    /// Point `[x, y]` of the original image in the resized frame (`apply_coords`).
    pub fn to_encoder_frame(&self, p: [f64; 2]) -> [f32; 2] {
        [
            (p[0] * self.new_width as f64 / self.width.max(1) as f64) as f32,
            (p[1] * self.new_height as f64 / self.height.max(1) as f64) as f32,
        ]
    }
}

/// The encoder's input tensor (CHW, 3×1024×1024) for an rgb8 image: bilinear resize of the
/// longest side to 1024, normalisation, zeros as padding.
pub fn encoder_input(rgb: &[[u8; 3]], width: usize, height: usize) -> Vec<f32> {
    let r = LongestSideResize::new(width, height);
    let side = ENCODER_SIDE;
    let mut out = vec![0.0f32; 3 * side * side];
    if width == 0 || height == 0 {
        return out;
    }
    let (sx, sy) = (width as f64 / r.new_width as f64, height as f64 / r.new_height as f64);
    for v in 0..r.new_height {
        let py = ((v as f64 + 0.5) * sy - 0.5).clamp(0.0, (height - 1) as f64);
        let (y0, fy) = (py.floor() as usize, (py - py.floor()) as f32);
        let y1 = (y0 + 1).min(height - 1);
        for u in 0..r.new_width {
            let px = ((u as f64 + 0.5) * sx - 0.5).clamp(0.0, (width - 1) as f64);
            let (x0, fx) = (px.floor() as usize, (px - px.floor()) as f32);
            let x1 = (x0 + 1).min(width - 1);
            for c in 0..3 {
                let at = |x: usize, y: usize| rgb[y * width + x][c] as f32;
                let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
                let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
                let value = top * (1.0 - fy) + bottom * fy;
                out[c * side * side + v * side + u] = (value - PIXEL_MEAN[c]) / PIXEL_STD[c];
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_longest_side_becomes_1024_and_points_follow() {
        let r = LongestSideResize::new(640, 480);
        assert_eq!((r.new_width, r.new_height), (1024, 768));
        assert_eq!(r.to_encoder_frame([320.0, 240.0]), [512.0, 384.0]);
        let r = LongestSideResize::new(1080, 1920);
        assert_eq!((r.new_width, r.new_height), (576, 1024));
    }

    #[test]
    fn normalised_then_padded_with_zeros() {
        let (w, h) = (64, 32);
        let rgb = vec![[123u8, 116, 103]; w * h];
        let t = encoder_input(&rgb, w, h);
        assert_eq!(t.len(), 3 * 1024 * 1024);
        // Inside the resized 1024×512 area: (value - mean) / std.
        let expected = (123.0 - PIXEL_MEAN[0]) / PIXEL_STD[0];
        assert!((t[100 * 1024 + 100] - expected).abs() < 1e-5);
        let blue = (103.0 - PIXEL_MEAN[2]) / PIXEL_STD[2];
        assert!((t[2 * 1024 * 1024 + 511 * 1024 + 1023] - blue).abs() < 1e-5);
        // Below row 512: padding.
        assert_eq!(t[600 * 1024 + 100], 0.0);
    }
}
