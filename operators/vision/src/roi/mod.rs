//! Fine views of regions of interest (eqs. 3.8–3.10): the crop `B_i = bbox(g_i) ⊕ Δ` of eq.
//! 3.16 around a coarse mark, resampled to a working resolution, with the transform that maps
//! its pixels back to the parent image.
//!
//! Δ grows the box on each side by `max(min_px, fraction · side)` (per axis), clipped to the
//! image. Boxes and crops are `[x0, y0, x1, y1]` (max exclusive), as in `cellflow/MarkSet`. The
//! view keeps the crop's aspect ratio and has `long_side` pixels on its longer side; the centre of
//! view pixel (u, v) is parent position `x0 + (u + 0.5)·w/W` in continuous coordinates (pixel x
//! covers [x, x + 1)), which is [`cellflow_schemas::ViewTransform::of_crop`]; the sample is taken
//! there, at pixel-index position `x0 + (u + 0.5)·w/W − 0.5`. Colour is sampled
//! bilinearly; depth by the nearest pixel (blending across a depth edge would invent surfaces),
//! and the intrinsics follow the crop and scale.

use crate::image_input::ColourImage;
use crate::segmentation::PinholeIntrinsics;

/// How much context a crop gets around its mark's box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Margin {
    /// Of the box's side, per side.
    pub fraction: f64,
    /// At least this many pixels per side.
    pub min_px: u32,
}

/// The crop `[x0, y0, x1, y1]` of a mark's box `bbox` (the same form) grown by `margin`, inside
/// `width`×`height`.
pub fn crop_box(bbox: [u32; 4], margin: Margin, width: u32, height: u32) -> [u32; 4] {
    let grow = |side: u32| ((margin.fraction * side as f64).round() as u64).max(margin.min_px as u64);
    let [x0, y0, x1, y1] = bbox.map(u64::from);
    let (dx, dy) = (grow(bbox[2].saturating_sub(bbox[0])), grow(bbox[3].saturating_sub(bbox[1])));
    let cx0 = x0.saturating_sub(dx).min(width as u64);
    let cy0 = y0.saturating_sub(dy).min(height as u64);
    let cx1 = (x1 + dx).min(width as u64).max(cx0);
    let cy1 = (y1 + dy).min(height as u64).max(cy0);
    [cx0 as u32, cy0 as u32, cx1 as u32, cy1 as u32]
}

/// The view size for a `crop` with `long_side` pixels on its longer side (at least 1×1).
pub fn view_size(crop: [u32; 4], long_side: u32) -> (u32, u32) {
    let (w, h) = (crop[2].saturating_sub(crop[0]).max(1) as f64, crop[3].saturating_sub(crop[1]).max(1) as f64);
    let s = long_side as f64 / w.max(h);
    (((w * s).round() as u32).max(1), ((h * s).round() as u32).max(1))
}

/// The crop of `image`, resampled to `view_w`×`view_h` (see the module doc).
pub fn resample(image: &ColourImage, crop: [u32; 4], view_w: u32, view_h: u32, frame_id: String) -> ColourImage {
    let [cx, cy, cx1, cy1] = crop.map(f64::from);
    let (cw, ch) = (cx1 - cx, cy1 - cy);
    let (vw, vh) = (view_w as usize, view_h as usize);
    let (sx, sy) = (cw / view_w as f64, ch / view_h as f64);
    let (w, h) = (image.width, image.height);
    let clampf = |v: f64, hi: usize| v.clamp(0.0, (hi.max(1) - 1) as f64);
    let mut rgb = Vec::with_capacity(vw * vh);
    let mut depth = image.depth_m.as_ref().map(|_| Vec::with_capacity(vw * vh));
    for v in 0..vh {
        let py = clampf(cy + (v as f64 + 0.5) * sy - 0.5, h);
        let (y0, fy) = (py.floor() as usize, py - py.floor());
        let y1 = (y0 + 1).min(h - 1);
        for u in 0..vw {
            let px = clampf(cx + (u as f64 + 0.5) * sx - 0.5, w);
            let (x0, fx) = (px.floor() as usize, px - px.floor());
            let x1 = (x0 + 1).min(w - 1);
            let at = |x: usize, y: usize| image.rgb[y * w + x];
            let (a, b, c, d) = (at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1));
            let mut out = [0u8; 3];
            for k in 0..3 {
                let top = a[k] as f64 * (1.0 - fx) + b[k] as f64 * fx;
                let bottom = c[k] as f64 * (1.0 - fx) + d[k] as f64 * fx;
                out[k] = (top * (1.0 - fy) + bottom * fy).round() as u8;
            }
            rgb.push(out);
            if let (Some(dst), Some(src)) = (depth.as_mut(), image.depth_m.as_ref()) {
                dst.push(src[py.round() as usize * w + px.round() as usize]);
            }
        }
    }
    let intrinsics = image.intrinsics.map(|k| PinholeIntrinsics {
        fx: k.fx / sx,
        fy: k.fy / sy,
        cx: (k.cx - cx + 0.5) / sx - 0.5,
        cy: (k.cy - cy + 0.5) / sy - 0.5,
    });
    ColourImage { frame_id, timestamp_ns: image.timestamp_ns, width: vw, height: vh, rgb, depth_m: depth, intrinsics }
}

/// A per-pixel label map (classes, instances) of a `width`×`height` image, cropped and resampled
/// like [`resample`] but by the nearest pixel: labels are not blended.
pub fn resample_labels(
    labels: &[u16],
    width: usize,
    height: usize,
    crop: [u32; 4],
    view_w: u32,
    view_h: u32,
) -> Vec<u16> {
    let [cx, cy, cx1, cy1] = crop.map(f64::from);
    let (sx, sy) = ((cx1 - cx) / view_w as f64, (cy1 - cy) / view_h as f64);
    let clampf = |v: f64, hi: usize| v.clamp(0.0, (hi.max(1) - 1) as f64);
    let mut out = Vec::with_capacity(view_w as usize * view_h as usize);
    for v in 0..view_h as usize {
        let py = clampf(cy + (v as f64 + 0.5) * sy - 0.5, height).round() as usize;
        for u in 0..view_w as usize {
            let px = clampf(cx + (u as f64 + 0.5) * sx - 0.5, width).round() as usize;
            out.push(labels.get(py * width + px).copied().unwrap_or(0));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_margin_grows_the_box_and_stays_in_the_image() {
        let m = Margin { fraction: 0.25, min_px: 8 };
        assert_eq!(crop_box([100, 100, 140, 120], m, 640, 480), [90, 92, 150, 128]);
        assert_eq!(crop_box([0, 470, 40, 480], m, 640, 480), [0, 462, 50, 480]);
        assert_eq!(view_size([0, 0, 60, 30], 640), (640, 320));
        assert_eq!(view_size([0, 0, 1, 1000], 100), (1, 100));
    }

    #[test]
    fn view_pixels_sample_where_the_transform_says() {
        // A gradient whose red channel is the x coordinate and green the y coordinate.
        let (w, h) = (200usize, 100usize);
        let rgb: Vec<[u8; 3]> = (0..w * h).map(|i| [(i % w) as u8, (i / w) as u8, 0]).collect();
        let image = ColourImage {
            frame_id: "c".into(),
            timestamp_ns: 1,
            width: w,
            height: h,
            rgb,
            depth_m: Some(vec![2.0; w * h]),
            intrinsics: Some(PinholeIntrinsics { fx: 100.0, fy: 100.0, cx: 99.5, cy: 49.5 }),
        };
        let crop = [50, 20, 90, 40];
        let view = resample(&image, crop, 160, 80, "roi/1".into());
        let transform = cellflow_schemas::ViewTransform::of_crop(crop, 160, 80);
        for (u, v) in [(0usize, 0usize), (17, 33), (159, 79), (80, 40)] {
            // The pixel-index position of the view pixel's centre: its red and green values.
            let [px, py] = transform.to_parent(u as u32, v as u32).map(|p| p - 0.5);
            let got = view.rgb[v * 160 + u];
            assert!((got[0] as f64 - px.clamp(0.0, 199.0)).abs() <= 0.5, "({u}, {v}): {got:?} vs {px}");
            assert!((got[1] as f64 - py.clamp(0.0, 99.0)).abs() <= 0.5, "({u}, {v}): {got:?} vs {py}");
        }
        // The intrinsics follow: the view's principal point is the parent's, through the
        // transform (pixel-index coordinates on both sides).
        let k = view.intrinsics.unwrap();
        let px = transform.offset[0] + transform.scale[0] * (k.cx + 0.5) - 0.5;
        let py = transform.offset[1] + transform.scale[1] * (k.cy + 0.5) - 0.5;
        assert!((px - 99.5).abs() < 1e-9 && (py - 49.5).abs() < 1e-9);
        assert!((k.fx - 400.0).abs() < 1e-9);
        assert_eq!(view.depth_m.as_ref().unwrap().len(), 160 * 80);
        // Labels take the nearest pixel: a label map that is the column index / 10.
        let labels: Vec<u16> = (0..w * h).map(|i| (i % w / 10) as u16).collect();
        let fine = resample_labels(&labels, w, h, crop, 160, 80);
        assert_eq!(fine.len(), 160 * 80);
        assert_eq!((fine[0], fine[159]), (5, 8), "columns 50 and 89 of the parent");
    }
}
