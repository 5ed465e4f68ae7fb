//! The per-pixel cues of the segmentation: smoothed colour, depth with its holes filled, surface
//! normals, and the weight of the edge between two neighbouring pixels.
//!
//! The edge weight is Felzenszwalb–Huttenlocher's colour distance (on the σ = 0.8 smoothed
//! image, their preprocessing) plus two geometric terms in the same units, in the spirit of the
//! RGB-D graph segmentations of Strom, Richardson and Olson (IROS 2010) and Silberman et al.
//! (ECCV 2012): a depth-discontinuity term that rises from 0 to `jump_weight` as the depth step
//! grows from one to two times a depth-dependent tolerance, and a crease term
//! `normal_weight · (1 − n_p·n_q)`. Without depth both terms are 0 (colour alone).

use super::SegmentError;

/// Camera intrinsics for back-projection (pixels).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinholeIntrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// One RGB(-D) image to segment; depth in metres, 0 or non-finite where the sensor has none.
#[derive(Clone, Copy, Debug)]
pub struct RgbdImage<'a> {
    pub width: usize,
    pub height: usize,
    pub rgb: &'a [[u8; 3]],
    pub depth_m: Option<&'a [f32]>,
    /// Needed for normals; without them, normals are taken from the depth gradient with a focal
    /// length of 525 px per 640 px of width (TUM's camera).
    pub intrinsics: Option<PinholeIntrinsics>,
}

impl RgbdImage<'_> {
    pub(crate) fn check(&self) -> Result<(), SegmentError> {
        let n = self
            .width
            .checked_mul(self.height)
            .ok_or(SegmentError::TooLarge { width: self.width, height: self.height })?;
        if n > super::MAX_PIXELS {
            return Err(SegmentError::TooLarge { width: self.width, height: self.height });
        }
        if self.rgb.len() != n {
            return Err(SegmentError::Shape { what: "colour", expected: n, found: self.rgb.len() });
        }
        if let Some(d) = self.depth_m
            && d.len() != n
        {
            return Err(SegmentError::Shape { what: "depth", expected: n, found: d.len() });
        }
        Ok(())
    }
}

/// Weights of the cues, in colour-distance units (0..441 for RGB).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CueWeights {
    /// Weight of a depth step of twice the tolerance or more.
    pub jump_weight: f32,
    /// Weight of a 90° crease between surface normals.
    pub normal_weight: f32,
    /// Depth step tolerance `jump_abs_m + jump_rel · z` (metres).
    pub jump_abs_m: f32,
    pub jump_rel: f32,
}

impl Default for CueWeights {
    fn default() -> CueWeights {
        CueWeights { jump_weight: 150.0, normal_weight: 40.0, jump_abs_m: 0.02, jump_rel: 0.03 }
    }
}

/// The cues of every pixel.
pub(crate) struct PixelCues {
    pub width: usize,
    pub height: usize,
    /// Smoothed colour.
    pub colour: Vec<[f32; 3]>,
    /// Depth with small holes filled (0 = none).
    pub depth: Vec<f32>,
    /// Unit normal in the camera frame, towards the camera; zero where unknown.
    pub normal: Vec<[f32; 3]>,
    /// Back-projected point in the camera frame (m), zero where there is no depth.
    pub point: Vec<[f32; 3]>,
    pub weights: CueWeights,
}

/// Separable Gaussian blur of the colour image (σ in pixels), edges clamped.
fn smooth(rgb: &[[u8; 3]], w: usize, h: usize, sigma: f32) -> Vec<[f32; 3]> {
    let radius = (4.0 * sigma).ceil().max(1.0) as usize;
    let mut kernel: Vec<f32> = (0..=radius).map(|i| (-((i * i) as f32) / (2.0 * sigma * sigma)).exp()).collect();
    let sum: f32 = kernel[0] + 2.0 * kernel[1..].iter().sum::<f32>();
    kernel.iter_mut().for_each(|k| *k /= sum);
    let mut tmp = vec![[0.0f32; 3]; w * h];
    for y in 0..h {
        let row = &rgb[y * w..(y + 1) * w];
        for x in 0..w {
            let mut acc = [0.0f32; 3];
            for (i, &k) in kernel.iter().enumerate() {
                let a = row[x.saturating_sub(i)];
                let b = row[(x + i).min(w - 1)];
                for c in 0..3 {
                    acc[c] += k * if i == 0 { a[c] as f32 } else { a[c] as f32 + b[c] as f32 };
                }
            }
            tmp[y * w + x] = acc;
        }
    }
    let mut out = vec![[0.0f32; 3]; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0.0f32; 3];
            for (i, &k) in kernel.iter().enumerate() {
                let a = tmp[y.saturating_sub(i) * w + x];
                let b = tmp[(y + i).min(h - 1) * w + x];
                for c in 0..3 {
                    acc[c] += k * if i == 0 { a[c] } else { a[c] + b[c] };
                }
            }
            out[y * w + x] = acc;
        }
    }
    out
}

/// Fills holes of a few pixels (sensor dropout, the holes at depth edges) with the depth of the
/// 4-neighbour whose colour is closest, so that a step stays a step instead of a gap.
fn fill_holes(depth: &mut [f32], colour: &[[f32; 3]], w: usize, h: usize, passes: usize) {
    for _ in 0..passes {
        let mut filled = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if depth[i] > 0.0 {
                    continue;
                }
                let mut best = (f32::INFINITY, 0.0f32);
                let neighbours = [
                    (x > 0).then(|| i - 1),
                    (x + 1 < w).then(|| i + 1),
                    (y > 0).then(|| i - w),
                    (y + 1 < h).then(|| i + w),
                ];
                for j in neighbours.into_iter().flatten() {
                    if depth[j] > 0.0 {
                        let d = colour_distance(&colour[i], &colour[j]);
                        if d < best.0 {
                            best = (d, depth[j]);
                        }
                    }
                }
                if best.1 > 0.0 {
                    filled.push((i, best.1));
                }
            }
        }
        if filled.is_empty() {
            break;
        }
        for (i, d) in filled {
            depth[i] = d;
        }
    }
}

pub(crate) fn colour_distance(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Back-projects every pixel with depth (zero without).
fn points(depth: &[f32], w: usize, k: PinholeIntrinsics) -> Vec<[f32; 3]> {
    depth
        .iter()
        .enumerate()
        .map(|(i, &z)| {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            if z > 0.0 { [((x - k.cx) / k.fx) as f32 * z, ((y - k.cy) / k.fy) as f32 * z, z] } else { [0.0; 3] }
        })
        .collect()
}

/// Normals from the cross product of central differences of back-projected points, `step`
/// pixels either side, turned towards the camera (zero where a needed depth is missing).
fn normals(points: &[[f32; 3]], w: usize, h: usize, step: usize) -> Vec<[f32; 3]> {
    let point = |x: usize, y: usize| -> Option<[f32; 3]> {
        let p = points[y * w + x];
        (p[2] > 0.0).then_some(p)
    };
    let mut out = vec![[0.0f32; 3]; w * h];
    if w <= 2 * step || h <= 2 * step {
        return out;
    }
    for y in step..h - step {
        for x in step..w - step {
            let (Some(l), Some(r), Some(u), Some(d)) =
                (point(x - step, y), point(x + step, y), point(x, y - step), point(x, y + step))
            else {
                continue;
            };
            let a = [r[0] - l[0], r[1] - l[1], r[2] - l[2]];
            let b = [d[0] - u[0], d[1] - u[1], d[2] - u[2]];
            // b × a: rows go down and columns right, so this points at the camera.
            let n = [b[1] * a[2] - b[2] * a[1], b[2] * a[0] - b[0] * a[2], b[0] * a[1] - b[1] * a[0]];
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if len > 0.0 && len.is_finite() {
                out[y * w + x] = [n[0] / len, n[1] / len, n[2] / len];
            }
        }
    }
    out
}

impl PixelCues {
    pub(crate) fn new(image: &RgbdImage<'_>, sigma: f32, weights: CueWeights) -> PixelCues {
        let (w, h) = (image.width, image.height);
        let colour = if w * h == 0 { vec![] } else { smooth(image.rgb, w, h, sigma) };
        let (depth, normal, point) = match image.depth_m {
            Some(d) => {
                // A non-finite or negative reading is no reading.
                let mut depth: Vec<f32> = d.iter().map(|&z| if z.is_finite() && z > 0.0 { z } else { 0.0 }).collect();
                fill_holes(&mut depth, &colour, w, h, 4);
                let k = image.intrinsics.unwrap_or_else(|| {
                    let f = 525.0 * w as f64 / 640.0;
                    PinholeIntrinsics { fx: f, fy: f, cx: (w as f64 - 1.0) / 2.0, cy: (h as f64 - 1.0) / 2.0 }
                });
                let point = points(&depth, w, k);
                let normal = normals(&point, w, h, 2);
                (depth, normal, point)
            }
            None => (vec![0.0; w * h], vec![[0.0; 3]; w * h], vec![[0.0; 3]; w * h]),
        };
        PixelCues { width: w, height: h, colour, depth, normal, point, weights }
    }

    /// Whether the depth step between pixels `p` and `q` is a discontinuity: `None` when either
    /// has no depth.
    pub(crate) fn is_jump(&self, p: usize, q: usize) -> Option<bool> {
        let (a, b) = (self.depth[p], self.depth[q]);
        (a > 0.0 && b > 0.0).then(|| (a - b).abs() > self.tolerance(a, b))
    }

    fn tolerance(&self, a: f32, b: f32) -> f32 {
        self.weights.jump_abs_m + self.weights.jump_rel * 0.5 * (a + b)
    }

    /// The weight of the edge between neighbours `p` and `q` (see the module doc).
    pub(crate) fn edge_weight(&self, p: usize, q: usize) -> f32 {
        let mut w = colour_distance(&self.colour[p], &self.colour[q]);
        let (a, b) = (self.depth[p], self.depth[q]);
        if a > 0.0 && b > 0.0 {
            let tol = self.tolerance(a, b);
            let step = ((a - b).abs() - tol) / tol;
            w += self.weights.jump_weight * step.clamp(0.0, 1.0);
            let (np, nq) = (self.normal[p], self.normal[q]);
            let dot = np[0] * nq[0] + np[1] * nq[1] + np[2] * nq[2];
            if dot != 0.0 {
                w += self.weights.normal_weight * (1.0 - dot).clamp(0.0, 1.0);
            }
        }
        w
    }
}
