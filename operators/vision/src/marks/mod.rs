//! The Set-of-Mark renderer of §3.2.3, eqs. 3.15–3.18: numbered marks on an image.
//!
//! - **Ids** (eq. 3.15): masks sorted by area, descending (ties by mask index), get 1..K.
//! - **Label point** (eq. 3.16): the centroid μ_i, rounded. Where it falls outside its mask (a
//!   ring, an L, a C), the pixel of the mask farthest from its outside (the maximum of the
//!   mask's distance transform, nearest μ_i on ties) — SoM's rule for non-convex masks.
//! - **Edges** (eq. 3.17): `E(M_i) = Dilate(M_i, k) \ M_i`, a `k`×`k` square with
//!   `k = max(2, ⌊min(H, W)/256⌋ + 2)`, drawn in the mark's colour. With category highlighting
//!   (Hi(I, M)), masks of the listed classes get edges of `2k`, the others `k`.
//! - **Labels** (eq. 3.18): the number in a filled box of the mark's colour with a dark outline,
//!   digits white or black, whichever contrasts more with the box. The font size follows the
//!   image: `clamp(√(H·W)/36, 10, 64)` px.
//! - **Palette**: mark id `i` always gets colour `PALETTE[(i − 1) mod 20]`.
//! - **Placement**: boxes go in id order (the largest masks first) at the first of 17 positions
//!   that overlaps no box placed before: centred on the label point, then moved by one and two box
//!   heights in the 8 directions, each kept inside the image; when all overlap, the centred one.
//!   A uniform grid of placed boxes keeps this linear in K.
//! - Optionally the masks are filled at `fill_opacity` first (0 = eq. 3.18 exactly).

pub mod classes;
pub mod encode;
pub mod font;
pub mod morphology;

use cellflow_schemas::{Mark, MaskSetView};

use font::DigitFont;
use morphology::BitWindow;

/// Twenty colours that stay apart on natural images (Kelly's contrast set without white and
/// black, then Tableau's); mark id `i` gets `PALETTE[(i - 1) % 20]`.
pub const PALETTE: [[u8; 3]; 20] = [
    [255, 179, 0],
    [128, 62, 117],
    [255, 104, 0],
    [166, 189, 215],
    [193, 0, 32],
    [206, 162, 98],
    [0, 125, 52],
    [246, 118, 142],
    [0, 83, 138],
    [255, 122, 92],
    [83, 55, 122],
    [255, 142, 0],
    [179, 40, 81],
    [244, 200, 0],
    [127, 24, 13],
    [147, 170, 0],
    [89, 51, 21],
    [241, 58, 19],
    [35, 44, 22],
    [31, 119, 180],
];

/// The colour of mark `id` (1-based).
pub fn mark_colour(id: u32) -> [u8; 3] {
    PALETTE[(id.max(1) as usize - 1) % PALETTE.len()]
}

/// Eq. 3.17's kernel size for an image of `width`×`height`.
pub fn edge_kernel(width: usize, height: usize) -> usize {
    (width.min(height) / 256 + 2).max(2)
}

/// The label font size for an image of `width`×`height` (pixels per em).
pub fn label_px(width: usize, height: usize, scale: f32) -> f32 {
    (((width * height) as f32).sqrt() / 36.0 * scale).clamp(10.0, 64.0)
}

/// A mask's class from `vision/lseg`.
#[derive(Clone, Debug, PartialEq)]
pub struct MaskClass {
    pub class: String,
    pub confidence: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct RenderOptions {
    /// Opacity of a fill of each mask in its colour, under the edges (0 = none).
    pub fill_opacity: f32,
    /// Classes whose edges are drawn bold (category highlighting); empty = none.
    pub highlight: Vec<String>,
    /// Multiplies the label font size.
    pub label_scale: f32,
}

impl Default for RenderOptions {
    fn default() -> RenderOptions {
        RenderOptions { fill_opacity: 0.0, highlight: vec![], label_scale: 1.0 }
    }
}

/// Why marks could not be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MarkError {
    #[error("the masks are {mask_width}x{mask_height} but the image is {width}x{height}")]
    SizeMismatch { width: usize, height: usize, mask_width: u32, mask_height: u32 },
    #[error("the image has {found} pixels, {width}x{height} needs {expected}")]
    Pixels { width: usize, height: usize, expected: usize, found: usize },
    #[error("{found} classes for {masks} masks")]
    Classes { masks: usize, found: usize },
    #[error("mark {id} names mask {mask} of {masks}")]
    NoMask { id: u32, mask: u32, masks: usize },
    #[error("{marks} marks do not fit a 16-bit label image (at most 65535)")]
    TooManyMarks { marks: usize },
}

/// A label image of `marks` over `masks` (row-major, `masks.width × masks.height`): each pixel
/// holds the id of the mark covering it, 0 where none does. Where masks overlap the smaller
/// mark (the higher id, eq. 3.15) wins, as its edges are drawn last too.
pub fn mark_label_image(masks: &MaskSetView<'_>, marks: &[Mark]) -> Result<Vec<u16>, MarkError> {
    if marks.len() > u16::MAX as usize {
        return Err(MarkError::TooManyMarks { marks: marks.len() });
    }
    let width = masks.width as usize;
    let mut ids = vec![0u16; width * masks.height as usize];
    let mut order: Vec<&Mark> = marks.iter().collect();
    order.sort_by_key(|m| m.id);
    for mark in order {
        let (Ok(id), true) = (u16::try_from(mark.id), (mark.mask_index as usize) < masks.len()) else {
            return Err(MarkError::NoMask { id: mark.id, mask: mark.mask_index, masks: masks.len() });
        };
        masks.for_each_span(mark.mask_index as usize, |y, a, b| {
            ids[y as usize * width + a as usize..y as usize * width + b as usize].fill(id);
        });
    }
    Ok(ids)
}

/// What was drawn: the inventory and where each label box went (`[x, y, width, height]`).
#[derive(Clone, Debug, PartialEq)]
pub struct Rendered {
    /// The marks in id order, as `cellflow/MarkSet` holds them (boxes `[x0, y0, x1, y1]`).
    pub marks: Vec<Mark>,
    pub label_boxes: Vec<[i64; 4]>,
}

/// Reusable buffers and the font, so that rendering a stream allocates little.
pub struct MarkRenderer {
    font: Option<DigitFont>,
    mask: BitWindow,
    dilated: BitWindow,
    scratch: Vec<u64>,
}

impl Default for MarkRenderer {
    fn default() -> MarkRenderer {
        MarkRenderer::new()
    }
}

impl MarkRenderer {
    pub fn new() -> MarkRenderer {
        MarkRenderer { font: None, mask: BitWindow::default(), dilated: BitWindow::default(), scratch: vec![] }
    }

    fn font(&mut self, px: f32) -> &DigitFont {
        if self.font.as_ref().is_none_or(|f| f.px != px) {
            self.font = Some(DigitFont::new(px));
        }
        self.font.as_ref().expect("just made")
    }

    /// Draws the marks of `masks` on `image` (`width`×`height`, row-major rgb8) in place, eq.
    /// 3.18, and returns the inventory. `classes` is empty or has one entry per mask.
    pub fn render(
        &mut self,
        image: &mut [[u8; 3]],
        width: usize,
        height: usize,
        masks: &MaskSetView<'_>,
        classes: &[Option<MaskClass>],
        options: &RenderOptions,
    ) -> Result<Rendered, MarkError> {
        if image.len() != width * height {
            return Err(MarkError::Pixels { width, height, expected: width * height, found: image.len() });
        }
        if masks.width as usize != width || masks.height as usize != height {
            return Err(MarkError::SizeMismatch { width, height, mask_width: masks.width, mask_height: masks.height });
        }
        if !classes.is_empty() && classes.len() != masks.len() {
            return Err(MarkError::Classes { masks: masks.len(), found: classes.len() });
        }
        // Eq. 3.15: ids by area, descending.
        let mut order: Vec<usize> = (0..masks.len()).collect();
        order.sort_by(|&a, &b| masks.masks[b].area.cmp(&masks.masks[a].area).then(a.cmp(&b)));
        let spans = label_image_spans(masks);
        let for_spans = |i: usize, f: &mut dyn FnMut(u32, u32, u32)| match &spans {
            Some(s) => s[i].iter().for_each(|&[y, a, b]| f(y, a, b)),
            None => masks.for_each_span(i, &mut *f),
        };
        if options.fill_opacity > 0.0 {
            let alpha = (options.fill_opacity.clamp(0.0, 1.0) * 256.0) as u32;
            for (rank, &i) in order.iter().enumerate() {
                let c = mark_colour(rank as u32 + 1);
                for_spans(i, &mut |y, a, b| {
                    for p in &mut image[y as usize * width + a as usize..y as usize * width + b as usize] {
                        for k in 0..3 {
                            p[k] = ((c[k] as u32 * alpha + p[k] as u32 * (256 - alpha)) >> 8) as u8;
                        }
                    }
                });
            }
        }
        let k = edge_kernel(width, height);
        let highlighted = |i: usize| {
            !options.highlight.is_empty()
                && classes.get(i).and_then(Option::as_ref).is_some_and(|c| options.highlight.contains(&c.class))
        };
        let mut marks = Vec::with_capacity(order.len());
        for (rank, &i) in order.iter().enumerate() {
            let id = rank as u32 + 1;
            let record = &masks.masks[i];
            let kernel = if highlighted(i) { 2 * k } else { k };
            let [bx, by, bw, bh] = record.bbox.map(i64::from);
            // The window holds the mask and its dilation (eq. 3.17).
            let grow = kernel as i64;
            self.mask.reset(bx - grow, by - grow, bw as usize + 2 * kernel, bh as usize + 2 * kernel);
            let mask = &mut self.mask;
            for_spans(i, &mut |y, a, b| mask.set_span(y as i64, a as i64, b as i64));
            self.dilated.reset(self.mask.x0, self.mask.y0, self.mask.width, self.mask.height);
            self.mask.dilate_into(kernel, &mut self.dilated, &mut self.scratch);
            let colour = mark_colour(id);
            self.dilated.for_each_difference(&self.mask, width, height, |x, y| image[y * width + x] = colour);
            // Eq. 3.16, with the distance-transform maximum for a centroid outside the mask.
            let [cx, cy] = record.centroid.map(f64::from);
            let (rx, ry) = (cx.round() as i64, cy.round() as i64);
            let label_point = if self.mask.get(rx, ry) {
                [rx, ry]
            } else {
                self.mask.deepest_point([cx, cy]).unwrap_or([record.inside[0] as i64, record.inside[1] as i64])
            };
            let class = classes.get(i).and_then(Option::as_ref);
            let [x, y, w, h] = record.bbox;
            marks.push(Mark {
                id,
                mask_index: i as u32,
                level: record.level,
                area: record.area,
                bbox: [x, y, x + w, y + h],
                centroid: [cx as f32, cy as f32],
                label_point: [label_point[0] as u32, label_point[1] as u32],
                class: class.map(|c| (c.class.clone(), c.confidence as f32)),
            });
        }
        let px = label_px(width, height, options.label_scale);
        let font = self.font(px).clone();
        let label_boxes = place_labels(&marks, &font, width, height);
        for (mark, b) in marks.iter().zip(&label_boxes) {
            draw_label(image, width, height, &font, mark.id, *b);
        }
        Ok(Rendered { marks, label_boxes })
    }
}

/// For a mask set with a label image: every label-image mask's row spans, from one pass over
/// the image (cheaper than scanning each mask's box). `None` when no mask uses it.
fn label_image_spans(masks: &MaskSetView<'_>) -> Option<Vec<Vec<[u32; 3]>>> {
    let labels = masks.label_image?;
    let w = masks.width as usize;
    let mut spans: Vec<Vec<[u32; 3]>> = vec![Vec::new(); masks.len()];
    for (y, row) in labels.chunks_exact(w.max(1)).enumerate() {
        let mut x = 0;
        while x < w {
            let v = row[x];
            let start = x;
            while x < w && row[x] == v {
                x += 1;
            }
            if v != 0 {
                spans[v as usize - 1].push([y as u32, start as u32, x as u32]);
            }
        }
    }
    for (i, m) in masks.masks.iter().enumerate() {
        if m.label == 0 {
            masks.for_each_span(i, |y, a, b| spans[i].push([y, a, b]));
        }
    }
    Some(spans)
}

/// Padding around the digits, and the outline, in pixels (for a `px` font).
fn label_padding(px: f32) -> i64 {
    (px / 6.0).round().max(2.0) as i64
}

/// The label boxes, placed as the module doc says.
fn place_labels(marks: &[Mark], font: &DigitFont, width: usize, height: usize) -> Vec<[i64; 4]> {
    let pad = label_padding(font.px);
    let cell = (font.px as i64 * 2).max(8);
    let (cols, rows) = ((width as i64 / cell + 1) as usize, (height as i64 / cell + 1) as usize);
    let mut grid: Vec<Vec<usize>> = vec![Vec::new(); cols * rows];
    let mut placed: Vec<[i64; 4]> = Vec::with_capacity(marks.len());
    let cells_of = |b: &[i64; 4]| {
        let x0 = (b[0] / cell).clamp(0, cols as i64 - 1) as usize;
        let x1 = ((b[0] + b[2]) / cell).clamp(0, cols as i64 - 1) as usize;
        let y0 = (b[1] / cell).clamp(0, rows as i64 - 1) as usize;
        let y1 = ((b[1] + b[3]) / cell).clamp(0, rows as i64 - 1) as usize;
        (x0, x1, y0, y1)
    };
    for mark in marks {
        let size = font.measure(mark.id);
        let (bw, bh) = (size.width as i64 + 2 * pad, size.height as i64 + 2 * pad);
        let [lx, ly] = mark.label_point.map(i64::from);
        let at = |dx: i64, dy: i64| {
            let x = (lx - bw / 2 + dx).clamp(0, (width as i64 - bw).max(0));
            let y = (ly - bh / 2 + dy).clamp(0, (height as i64 - bh).max(0));
            [x, y, bw, bh]
        };
        let overlaps = |b: &[i64; 4], grid: &Vec<Vec<usize>>, placed: &Vec<[i64; 4]>| {
            let (x0, x1, y0, y1) = cells_of(b);
            (y0..=y1).any(|cy| {
                (x0..=x1).any(|cx| {
                    grid[cy * cols + cx].iter().any(|&j| {
                        let o = placed[j];
                        b[0] < o[0] + o[2] && o[0] < b[0] + b[2] && b[1] < o[1] + o[3] && o[1] < b[1] + b[3]
                    })
                })
            })
        };
        let mut chosen = at(0, 0);
        if overlaps(&chosen, &grid, &placed) {
            let step = bh;
            'search: for ring in 1..=2 {
                for (dx, dy) in [(0, -1), (0, 1), (-1, 0), (1, 0), (-1, -1), (1, -1), (-1, 1), (1, 1)] {
                    let candidate = at(dx * ring * (bw.max(step)), dy * ring * step);
                    if !overlaps(&candidate, &grid, &placed) {
                        chosen = candidate;
                        break 'search;
                    }
                }
            }
        }
        let (x0, x1, y0, y1) = cells_of(&chosen);
        for cy in y0..=y1 {
            for cx in x0..=x1 {
                grid[cy * cols + cx].push(placed.len());
            }
        }
        placed.push(chosen);
    }
    placed
}

/// Relative luminance (ITU-R BT.601 weights), 0..255.
fn luminance(c: [u8; 3]) -> f32 {
    0.299 * c[0] as f32 + 0.587 * c[1] as f32 + 0.114 * c[2] as f32
}

fn draw_label(image: &mut [[u8; 3]], width: usize, height: usize, font: &DigitFont, id: u32, b: [i64; 4]) {
    let fill = mark_colour(id);
    let outline = [20, 20, 20];
    let [x, y, w, h] = b;
    for py in y.max(0)..(y + h).min(height as i64) {
        for px in x.max(0)..(x + w).min(width as i64) {
            let border = py == y || px == x || py == y + h - 1 || px == x + w - 1;
            image[py as usize * width + px as usize] = if border { outline } else { fill };
        }
    }
    let text = if luminance(fill) < 150.0 { [255, 255, 255] } else { [0, 0, 0] };
    let pad = label_padding(font.px);
    let size = font.measure(id);
    // Centre the ink horizontally in the box (the advance includes side bearings).
    let tx = x + (w - size.width as i64) / 2;
    font.draw(id, (tx, y + pad), text, image, (width, height));
}

#[cfg(test)]
mod tests;
