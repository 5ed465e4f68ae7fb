//! The encoder's input: RGB → float, (x/255 − mean)/std per channel (LSeg: mean = std = 0.5),
//! planar [1, 3, H', W'] with H' and W' multiples of 32, reached either by padding (bottom and
//! right, with the value that normalises to 0) or by resizing bilinearly. [`InputGeometry`]
//! records the fit so that scoring can apply its inverse.

/// How an image is brought to sides that are multiples of the model's `side_multiple`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fit {
    /// Pad right and bottom: pixels keep their scale (the default).
    Pad,
    /// Resize to the nearest multiples (at least one multiple each way).
    Resize,
}

impl Fit {
    pub const NAMES: &'static [&'static str] = &["pad", "resize"];

    pub fn parse(name: &str) -> Option<Fit> {
        match name {
            "pad" => Some(Fit::Pad),
            "resize" => Some(Fit::Resize),
            _ => None,
        }
    }
}

/// The image and the tensor the encoder saw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InputGeometry {
    pub width: usize,
    pub height: usize,
    pub input_width: usize,
    pub input_height: usize,
    /// Input pixels per image pixel (1 when padded).
    pub scale_x: f64,
    pub scale_y: f64,
}

impl InputGeometry {
    pub fn new(width: usize, height: usize, multiple: usize, fit: Fit) -> InputGeometry {
        let (input_width, input_height) = match fit {
            Fit::Pad => (width.div_ceil(multiple) * multiple, height.div_ceil(multiple) * multiple),
            Fit::Resize => {
                let nearest = |n: usize| ((n as f64 / multiple as f64).round() as usize).max(1) * multiple;
                (nearest(width), nearest(height))
            }
        };
        let (scale_x, scale_y) = match fit {
            Fit::Pad => (1.0, 1.0),
            Fit::Resize => (input_width as f64 / width as f64, input_height as f64 / height as f64),
        };
        InputGeometry { width, height, input_width, input_height, scale_x, scale_y }
    }

    /// True when the image is the tensor (no padding, no resizing).
    pub fn is_identity(&self) -> bool {
        self.width == self.input_width && self.height == self.input_height
    }
}

/// Writes the normalised planar tensor of `rgb` (`width`×`height` packed RGB) into `tensor`
/// (resized to 3·H'·W'; its allocation is reused from frame to frame).
pub fn normalise_into(
    rgb: &[[u8; 3]],
    geometry: &InputGeometry,
    mean: [f32; 3],
    std: [f32; 3],
    fit: Fit,
    tensor: &mut Vec<f32>,
) {
    let (w, h) = (geometry.width, geometry.height);
    let (iw, ih) = (geometry.input_width, geometry.input_height);
    let plane = iw * ih;
    tensor.clear();
    tensor.resize(3 * plane, 0.0);
    // Per-channel lookup: byte value → normalised value.
    let mut table = [[0f32; 256]; 3];
    for (c, t) in table.iter_mut().enumerate() {
        for (v, x) in t.iter_mut().enumerate() {
            *x = (v as f32 / 255.0 - mean[c]) / std[c];
        }
    }
    match fit {
        Fit::Pad => {
            // Padding is 0 after normalisation (mid grey at mean = 0.5): `resize` filled it.
            for y in 0..h {
                for x in 0..w {
                    let p = rgb[y * w + x];
                    for c in 0..3 {
                        tensor[c * plane + y * iw + x] = table[c][p[c] as usize];
                    }
                }
            }
        }
        Fit::Resize => {
            // Bilinear with half-pixel centres, edges clamped.
            let axis = |n_in: usize, n_out: usize| -> Vec<(usize, usize, f32)> {
                (0..n_out)
                    .map(|o| {
                        let src = ((o as f64 + 0.5) * n_in as f64 / n_out as f64 - 0.5).max(0.0);
                        let lo = (src.floor() as usize).min(n_in - 1);
                        let hi = (lo + 1).min(n_in - 1);
                        (lo, hi, (src - lo as f64) as f32)
                    })
                    .collect()
            };
            let (xs, ys) = (axis(w, iw), axis(h, ih));
            for (oy, &(y0, y1, fy)) in ys.iter().enumerate() {
                for (ox, &(x0, x1, fx)) in xs.iter().enumerate() {
                    for c in 0..3 {
                        let at = |x: usize, y: usize| table[c][rgb[y * w + x][c] as usize];
                        let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
                        let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
                        tensor[c * plane + oy * iw + ox] = top * (1.0 - fy) + bottom * fy;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sides_become_multiples_of_32() {
        let pad = InputGeometry::new(320, 240, 32, Fit::Pad);
        assert_eq!((pad.input_width, pad.input_height, pad.scale_x), (320, 256, 1.0));
        assert!(!pad.is_identity() && InputGeometry::new(640, 480, 32, Fit::Pad).is_identity());
        let resize = InputGeometry::new(160, 120, 32, Fit::Resize);
        assert_eq!((resize.input_width, resize.input_height), (160, 128));
        assert!((resize.scale_y - 128.0 / 120.0).abs() < 1e-12);
        assert_eq!(InputGeometry::new(10, 10, 32, Fit::Resize).input_width, 32, "at least one multiple");
    }

    #[test]
    fn normalisation_and_padding_follow_the_lseg_convention() {
        let rgb = vec![[0u8, 255, 51]; 2 * 3];
        let g = InputGeometry::new(2, 3, 4, Fit::Pad);
        let mut t = Vec::new();
        normalise_into(&rgb, &g, [0.5; 3], [0.5; 3], Fit::Pad, &mut t);
        assert_eq!(t.len(), 3 * 16);
        assert_eq!(t[0], -1.0, "0 -> (0 - 0.5) / 0.5");
        assert_eq!(t[16], 1.0, "255 -> 1");
        assert!((t[32] - (0.2 - 0.5) / 0.5).abs() < 1e-6);
        assert_eq!(t[2], 0.0, "padding right is mid grey, 0 after normalisation");
        assert_eq!(t[3 * 4], 0.0, "padding below too");
        let g = InputGeometry::new(2, 3, 4, Fit::Resize);
        normalise_into(&rgb, &g, [0.5; 3], [0.5; 3], Fit::Resize, &mut t);
        assert!(t[..16].iter().all(|&v| v == -1.0) && t[16..32].iter().all(|&v| v == 1.0), "a flat image stays flat");
    }
}
