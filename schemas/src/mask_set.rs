//! `cellflow/MaskSet`: K binary masks over one W×H image, with the descriptors every consumer
//! of a segmentation needs (area, bounding box, centroid, a point inside, score, stability,
//! granularity level).
//!
//! Two storages, chosen per message by [`MaskSetBuilder::build`] (see `docs/decisions.md`,
//! "MaskSet storage"):
//! - a **label image** (one `u16` per pixel, 0 = no mask, `i + 1` = mask `i`) when the masks do
//!   not overlap and the image is smaller than their runs (a partition from `vision/segment`):
//!   any pixel's mask in O(1), and a fixed 2 B/pixel however ragged the regions are;
//! - **run-length rows** (`[start, len]` pairs, `start` a row-major pixel index, a run never
//!   crossing a row end) for overlapping masks (SAM proposals, several levels in one message)
//!   and for a few small masks, where a label image could not hold them or would waste memory.
//!
//! A record says which storage its mask uses (`label != 0`, or a range of runs), so one message
//! may mix both. Sections: `[frame_id, label_image, records, runs]`, absent ones empty.
//!
//! [`MaskSetView::parse`] checks everything a reader relies on, in one pass over the label
//! image and the runs: runs inside their rows, sorted and disjoint; every label value naming a
//! record that uses the label image; each record's area, bounding box and centroid equal to
//! what its pixels give; its inside point inside the mask. After that every accessor is
//! infallible and in bounds.

use bytemuck::{Pod, Zeroable};

use crate::wire::{MessageLayout, RawMessage, WireError};
use crate::{MessageBuf, MessageKind};

const KIND: &str = "mask set";
const HAS_LABEL_IMAGE: u32 = 1;
/// The largest level a mask may carry: the six granularity levels of §3.2.3 (0 = none given).
pub const MAX_LEVEL: u32 = 6;
/// The most pixels an image of masks may have (areas and run starts are `u32`).
pub const MAX_PIXELS: u64 = u32::MAX as u64;
/// How far a record's centroid may be from its pixels' mean (rounding of `f32`), in pixels.
const CENTROID_TOLERANCE_PX: f64 = 1e-2;

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
struct MaskSetMeta {
    width: u32,
    height: u32,
    mask_count: u32,
    flags: u32,
    run_count: u64,
}

/// One mask's descriptors and where its pixels are. 64 B on the wire.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct MaskRecord {
    /// Pixel count (≥ 1).
    pub area: u32,
    /// `[x, y, width, height]` of the smallest box holding every pixel.
    pub bbox: [u32; 4],
    /// Mean pixel position `[x, y]` (pixel centres at integer coordinates), eq. 3.16.
    pub centroid: [f32; 2],
    /// A pixel `[x, y]` of the mask (the centroid itself may fall outside a non-convex mask).
    pub inside: [u32; 2],
    /// The producer's quality score (SAM's predicted IoU; 1 for a segmentation region).
    pub score: f32,
    /// Stability score of §3.2.3 (1 where the producer has none).
    pub stability: f32,
    /// Granularity level 1..=6 (1 = coarse), 0 when the producer has none.
    pub level: u32,
    /// This mask's value in the label image (`index + 1`), or 0 when its pixels are runs.
    pub label: u32,
    /// First run of this mask in the run section (when `label == 0`).
    pub run_start: u32,
    pub run_count: u32,
    pub _reserved: u32,
}

/// What a producer knows about a mask besides its pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaskProps {
    pub score: f32,
    pub stability: f32,
    pub level: u32,
}

impl Default for MaskProps {
    fn default() -> MaskProps {
        MaskProps { score: 1.0, stability: 1.0, level: 0 }
    }
}

/// A mask as row runs: `[start, len]`, `start` the row-major index of its first pixel.
pub type Run = [u32; 2];

/// Builder of `cellflow/MaskSet` messages.
#[derive(Clone, Debug)]
pub struct MaskSetBuilder {
    width: u32,
    height: u32,
    frame_id: String,
    timestamp_ns: u64,
    masks: Vec<(Vec<Run>, MaskProps)>,
}

/// Why masks could not be put into a message.
fn invalid(what: impl Into<String>) -> WireError {
    WireError::Invalid { kind: KIND, what: what.into() }
}

impl MaskSetBuilder {
    pub fn new(width: u32, height: u32) -> MaskSetBuilder {
        MaskSetBuilder { width, height, frame_id: String::new(), timestamp_ns: 0, masks: vec![] }
    }
    pub fn frame_id(mut self, id: impl Into<String>) -> MaskSetBuilder {
        self.frame_id = id.into();
        self
    }
    pub fn timestamp_ns(mut self, t: u64) -> MaskSetBuilder {
        self.timestamp_ns = t;
        self
    }

    pub fn len(&self) -> usize {
        self.masks.len()
    }
    pub fn is_empty(&self) -> bool {
        self.masks.is_empty()
    }

    /// Adds a mask given as row runs (sorted, disjoint, inside rows; checked by [`Self::build`]).
    pub fn push_runs(&mut self, runs: Vec<Run>, props: MaskProps) -> &mut MaskSetBuilder {
        self.masks.push((runs, props));
        self
    }

    /// Adds a mask given as one byte per pixel (non-zero = inside) over the whole image.
    pub fn push_bitmap(&mut self, bitmap: &[u8], props: MaskProps) -> Result<&mut MaskSetBuilder, WireError> {
        let (w, h) = (self.width as usize, self.height as usize);
        if bitmap.len() != w * h {
            return Err(WireError::BadShape {
                kind: KIND,
                what: "bitmap pixels",
                expected: (w * h) as u64,
                found: bitmap.len() as u64,
            });
        }
        let mut runs = Vec::new();
        for y in 0..h {
            runs_of_row(&bitmap[y * w..(y + 1) * w], y * w, |start, len| runs.push([start, len]), |&b| b != 0);
        }
        Ok(self.push_runs(runs, props))
    }

    /// Adds every region of a label image (`labels[i] = r + 1` puts pixel `i` in region `r`,
    /// 0 = none), region `r` as the `r`-th mask pushed from here, with `props[r]`. Regions
    /// without pixels are refused.
    pub fn push_label_image(&mut self, labels: &[u32], props: &[MaskProps]) -> Result<&mut MaskSetBuilder, WireError> {
        let (w, h) = (self.width as usize, self.height as usize);
        if labels.len() != w * h {
            return Err(WireError::BadShape {
                kind: KIND,
                what: "label pixels",
                expected: (w * h) as u64,
                found: labels.len() as u64,
            });
        }
        let mut runs: Vec<Vec<Run>> = vec![Vec::new(); props.len()];
        for y in 0..h {
            let row = &labels[y * w..(y + 1) * w];
            let mut x = 0;
            while x < w {
                let v = row[x];
                let start = x;
                while x < w && row[x] == v {
                    x += 1;
                }
                if v == 0 {
                    continue;
                }
                let region = runs
                    .get_mut(v as usize - 1)
                    .ok_or_else(|| invalid(format!("label {v} at pixel {} has no props", y * w + start)))?;
                region.push([(y * w + start) as u32, (x - start) as u32]);
            }
        }
        if let Some(r) = runs.iter().position(Vec::is_empty) {
            return Err(invalid(format!("region {} of the label image has no pixels", r + 1)));
        }
        for (r, p) in runs.into_iter().zip(props) {
            self.masks.push((r, *p));
        }
        Ok(self)
    }

    /// Builds the message: descriptors from the pixels, then the storage (label image when the
    /// masks are disjoint and the image is smaller than their runs; runs otherwise).
    pub fn build(&self) -> Result<MessageBuf, WireError> {
        let (w, h) = (self.width, self.height);
        let pixels = (w as u64) * (h as u64);
        if pixels > MAX_PIXELS {
            return Err(invalid(format!("{w}x{h} has more than {MAX_PIXELS} pixels")));
        }
        let mut records = Vec::with_capacity(self.masks.len());
        let mut total_runs = 0u64;
        for (i, (runs, props)) in self.masks.iter().enumerate() {
            check_runs(runs, w, pixels).map_err(|e| invalid(format!("mask {i}: {e}")))?;
            if !(props.score.is_finite() && props.stability.is_finite()) || props.level > MAX_LEVEL {
                return Err(invalid(format!("mask {i}: score and stability must be finite, level 0..={MAX_LEVEL}")));
            }
            let stats = RunStats::of(runs, w);
            let mut record = stats.record(*props);
            record.inside = inside_point(runs, w, record.centroid);
            records.push(record);
            total_runs += runs.len() as u64;
        }
        let disjoint = self.masks.len() < u16::MAX as usize && masks_disjoint(&self.masks, pixels);
        let label_bytes = pixels * 2;
        let use_labels = disjoint && !self.masks.is_empty() && label_bytes < total_runs * size_of::<Run>() as u64;
        let mut label_image = Vec::new();
        let mut all_runs: Vec<Run> = Vec::new();
        if use_labels {
            label_image = vec![0u16; pixels as usize];
            for (i, (runs, _)) in self.masks.iter().enumerate() {
                for &[start, len] in runs {
                    label_image[start as usize..(start + len) as usize].fill(i as u16 + 1);
                }
                records[i].label = i as u32 + 1;
            }
        } else {
            all_runs.reserve(total_runs as usize);
            for (i, (runs, _)) in self.masks.iter().enumerate() {
                records[i].run_start = u32::try_from(all_runs.len()).map_err(|_| invalid("too many runs"))?;
                records[i].run_count = runs.len() as u32;
                all_runs.extend_from_slice(runs);
            }
        }
        let meta = MaskSetMeta {
            width: w,
            height: h,
            mask_count: u32::try_from(records.len()).map_err(|_| invalid("too many masks"))?,
            flags: if use_labels { HAS_LABEL_IMAGE } else { 0 },
            run_count: all_runs.len() as u64,
        };
        Ok(MessageLayout::build_from_parts(
            MessageKind::MaskSet,
            bytemuck::bytes_of(&meta),
            self.timestamp_ns,
            &[
                self.frame_id.as_bytes(),
                bytemuck::cast_slice(&label_image),
                bytemuck::cast_slice(&records),
                bytemuck::cast_slice(&all_runs),
            ],
        ))
    }
}

/// Calls `emit(start, len)` for each run of pixels of `row` (starting at index `offset`) where
/// `inside` holds.
fn runs_of_row<T>(row: &[T], offset: usize, mut emit: impl FnMut(u32, u32), inside: impl Fn(&T) -> bool) {
    let mut x = 0;
    while x < row.len() {
        if !inside(&row[x]) {
            x += 1;
            continue;
        }
        let start = x;
        while x < row.len() && inside(&row[x]) {
            x += 1;
        }
        emit((offset + start) as u32, (x - start) as u32);
    }
}

/// Runs non-empty, inside their row and the image, sorted and disjoint, at least one.
fn check_runs(runs: &[Run], width: u32, pixels: u64) -> Result<(), String> {
    if runs.is_empty() {
        return Err("a mask needs at least one pixel".into());
    }
    let mut end_of_last = 0u64;
    for (k, &[start, len]) in runs.iter().enumerate() {
        let (s, l) = (start as u64, len as u64);
        if l == 0 {
            return Err(format!("run {k} is empty"));
        }
        if s + l > pixels {
            return Err(format!("run {k} ({start}+{len}) ends past the {pixels} pixels"));
        }
        if (s % width as u64) + l > width as u64 {
            return Err(format!("run {k} ({start}+{len}) crosses the end of its row"));
        }
        if k > 0 && s < end_of_last {
            return Err(format!("run {k} ({start}) overlaps or precedes the run before it"));
        }
        end_of_last = s + l;
    }
    Ok(())
}

/// True when no pixel belongs to two masks (masks' runs are checked already).
fn masks_disjoint(masks: &[(Vec<Run>, MaskProps)], pixels: u64) -> bool {
    let mut seen = vec![0u64; (pixels as usize).div_ceil(64)];
    for (runs, _) in masks {
        for &[start, len] in runs {
            for p in start as usize..(start + len) as usize {
                let (word, bit) = (p / 64, 1u64 << (p % 64));
                if seen[word] & bit != 0 {
                    return false;
                }
                seen[word] |= bit;
            }
        }
    }
    true
}

/// Area, bounding box and pixel sums of one mask, accumulated run by run or pixel by pixel.
#[derive(Clone, Copy, Debug)]
struct RunStats {
    area: u64,
    x_min: u32,
    y_min: u32,
    x_max: u32,
    y_max: u32,
    sum_x: f64,
    sum_y: f64,
}

impl RunStats {
    fn empty() -> RunStats {
        RunStats { area: 0, x_min: u32::MAX, y_min: u32::MAX, x_max: 0, y_max: 0, sum_x: 0.0, sum_y: 0.0 }
    }

    fn add_run(&mut self, x: u32, y: u32, len: u32) {
        let l = len as u64;
        self.area += l;
        self.x_min = self.x_min.min(x);
        self.x_max = self.x_max.max(x + len - 1);
        self.y_min = self.y_min.min(y);
        self.y_max = self.y_max.max(y);
        // Σ x over x..x+len-1 = len·x + len(len-1)/2.
        self.sum_x += (l * x as u64 + l * (l - 1) / 2) as f64;
        self.sum_y += (l * y as u64) as f64;
    }

    fn of(runs: &[Run], width: u32) -> RunStats {
        let mut s = RunStats::empty();
        for &[start, len] in runs {
            s.add_run(start % width, start / width, len);
        }
        s
    }

    fn centroid(&self) -> [f64; 2] {
        [self.sum_x / self.area as f64, self.sum_y / self.area as f64]
    }

    fn bbox(&self) -> [u32; 4] {
        [self.x_min, self.y_min, self.x_max - self.x_min + 1, self.y_max - self.y_min + 1]
    }

    fn record(&self, props: MaskProps) -> MaskRecord {
        let [cx, cy] = self.centroid();
        MaskRecord {
            area: self.area as u32,
            bbox: self.bbox(),
            centroid: [cx as f32, cy as f32],
            inside: [0, 0],
            score: props.score,
            stability: props.stability,
            level: props.level,
            label: 0,
            run_start: 0,
            run_count: 0,
            _reserved: 0,
        }
    }
}

/// A pixel of the mask near its centroid: on the run nearest the centroid (by row, then by
/// column), the pixel of that run closest to the centroid's column.
fn inside_point(runs: &[Run], width: u32, centroid: [f32; 2]) -> [u32; 2] {
    let [cx, cy] = centroid.map(f64::from);
    let mut best = ([0u32, 0u32], f64::INFINITY);
    for &[start, len] in runs {
        let (x0, y) = (start % width, start / width);
        let x = (cx.round().max(x0 as f64).min((x0 + len - 1) as f64)) as u32;
        let d = (x as f64 - cx).powi(2) + (y as f64 - cy).powi(2);
        if d < best.1 {
            best = ([x, y], d);
        }
    }
    best.0
}

/// A checked, borrowed view of a `cellflow/MaskSet` message.
#[derive(Clone, Copy, Debug)]
pub struct MaskSetView<'a> {
    pub frame_id: &'a str,
    pub timestamp_ns: u64,
    pub width: u32,
    pub height: u32,
    /// Present when some mask uses the label image.
    pub label_image: Option<&'a [u16]>,
    pub masks: &'a [MaskRecord],
    runs: &'a [Run],
}

impl<'a> MaskSetView<'a> {
    pub fn parse(msg: &'a MessageBuf) -> Result<MaskSetView<'a>, WireError> {
        let raw = RawMessage::parse(msg.bytes())?;
        let meta: MaskSetMeta = raw.expect(MessageKind::MaskSet, 4)?;
        if meta.flags & !HAS_LABEL_IMAGE != 0 {
            return Err(invalid(format!("unknown flags {:#x}", meta.flags)));
        }
        let pixels = (meta.width as u64) * (meta.height as u64);
        if pixels > MAX_PIXELS {
            return Err(invalid(format!("{}x{} has more than {MAX_PIXELS} pixels", meta.width, meta.height)));
        }
        let sized = |index: usize, expected: u64, what: &'static str| {
            let bytes = raw.section(index).expect("four sections checked").bytes;
            if bytes.len() as u64 != expected {
                return Err(WireError::BadShape { kind: KIND, what, expected, found: bytes.len() as u64 });
            }
            Ok(bytes)
        };
        let has_labels = meta.flags & HAS_LABEL_IMAGE != 0;
        let label_bytes = sized(1, if has_labels { pixels * 2 } else { 0 }, "label image bytes")?;
        let record_bytes = sized(2, meta.mask_count as u64 * size_of::<MaskRecord>() as u64, "record bytes")?;
        let run_bytes = sized(
            3,
            meta.run_count.checked_mul(size_of::<Run>() as u64).ok_or_else(|| invalid("run count overflows"))?,
            "run bytes",
        )?;
        let view = MaskSetView {
            frame_id: raw.section_str(0, KIND)?,
            timestamp_ns: raw.timestamp_ns(),
            width: meta.width,
            height: meta.height,
            label_image: has_labels.then(|| bytemuck::cast_slice(label_bytes)),
            masks: bytemuck::cast_slice(record_bytes),
            runs: bytemuck::cast_slice(run_bytes),
        };
        view.check()?;
        Ok(view)
    }

    /// Every record against its pixels (see the module doc).
    fn check(&self) -> Result<(), WireError> {
        let (w, pixels) = (self.width, self.width as u64 * self.height as u64);
        let mut stats = vec![RunStats::empty(); self.masks.len()];
        for (i, m) in self.masks.iter().enumerate() {
            let bad = |what: String| invalid(format!("mask {i}: {what}"));
            if !(m.score.is_finite() && m.stability.is_finite()) {
                return Err(bad("score or stability is not finite".into()));
            }
            if m.level > MAX_LEVEL {
                return Err(bad(format!("level {} is above {MAX_LEVEL}", m.level)));
            }
            if m.label != 0 {
                if self.label_image.is_none() || m.label as u64 != i as u64 + 1 || m.label > u16::MAX as u32 {
                    return Err(bad(format!("label {} is not its index + 1 in a label image", m.label)));
                }
                if m.run_count != 0 {
                    return Err(bad("uses both the label image and runs".into()));
                }
            } else {
                let end = (m.run_start as u64) + (m.run_count as u64);
                if end > self.runs.len() as u64 {
                    return Err(bad(format!("runs {}+{} past the {} runs", m.run_start, m.run_count, self.runs.len())));
                }
                let runs = &self.runs[m.run_start as usize..end as usize];
                check_runs(runs, w.max(1), pixels).map_err(bad)?;
                stats[i] = RunStats::of(runs, w);
            }
        }
        if let Some(labels) = self.label_image {
            for (y, row) in labels.chunks_exact(w.max(1) as usize).enumerate() {
                let mut x = 0;
                while x < row.len() {
                    let v = row[x];
                    let start = x;
                    while x < row.len() && row[x] == v {
                        x += 1;
                    }
                    if v == 0 {
                        continue;
                    }
                    let index = v as usize - 1;
                    if self.masks.get(index).is_none_or(|m| m.label != v as u32) {
                        return Err(invalid(format!("label image pixel ({start}, {y}) names no label mask ({v})")));
                    }
                    stats[index].add_run(start as u32, y as u32, (x - start) as u32);
                }
            }
        }
        for (i, (m, s)) in self.masks.iter().zip(&stats).enumerate() {
            let bad = |what: String| invalid(format!("mask {i}: {what}"));
            if s.area == 0 {
                return Err(bad("has no pixels".into()));
            }
            if m.area as u64 != s.area || m.bbox != s.bbox() {
                return Err(bad(format!(
                    "says area {} and box {:?}, its pixels give {} and {:?}",
                    m.area,
                    m.bbox,
                    s.area,
                    s.bbox()
                )));
            }
            let [cx, cy] = s.centroid();
            let [rx, ry] = m.centroid.map(f64::from);
            if !((rx - cx).abs() <= CENTROID_TOLERANCE_PX && (ry - cy).abs() <= CENTROID_TOLERANCE_PX) {
                return Err(bad(format!("centroid {:?} is not its pixels' mean [{cx:.3}, {cy:.3}]", m.centroid)));
            }
            if !self.contains(i, m.inside[0], m.inside[1]) {
                return Err(bad(format!("inside point {:?} is not in the mask", m.inside)));
            }
        }
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.masks.len()
    }
    pub fn is_empty(&self) -> bool {
        self.masks.is_empty()
    }

    /// Whether pixel (x, y) belongs to mask `index` (false outside the image or for no mask).
    pub fn contains(&self, index: usize, x: u32, y: u32) -> bool {
        let Some(m) = self.masks.get(index) else { return false };
        if x >= self.width || y >= self.height {
            return false;
        }
        let p = y as u64 * self.width as u64 + x as u64;
        if m.label != 0 {
            return self.label_image.is_some_and(|l| l[p as usize] as u32 == m.label);
        }
        let runs = self.runs_of(index);
        let k = runs.partition_point(|r| (r[0] as u64) <= p);
        k > 0 && p < runs[k - 1][0] as u64 + runs[k - 1][1] as u64
    }

    /// The runs of a run-coded mask (empty for a label-image mask).
    pub fn runs_of(&self, index: usize) -> &'a [Run] {
        match self.masks.get(index) {
            Some(m) if m.label == 0 => &self.runs[m.run_start as usize..(m.run_start + m.run_count) as usize],
            _ => &[],
        }
    }

    /// Calls `span(y, x_start, x_end_exclusive)` for every row span of mask `index`, top to
    /// bottom, left to right, whatever its storage.
    pub fn for_each_span(&self, index: usize, mut span: impl FnMut(u32, u32, u32)) {
        let Some(m) = self.masks.get(index) else { return };
        if m.label == 0 {
            for &[start, len] in self.runs_of(index) {
                let (x, y) = (start % self.width, start / self.width);
                span(y, x, x + len);
            }
            return;
        }
        let Some(labels) = self.label_image else { return };
        let [bx, by, bw, bh] = m.bbox;
        let w = self.width as usize;
        for y in by..by + bh {
            let row = &labels[y as usize * w + bx as usize..y as usize * w + (bx + bw) as usize];
            runs_of_row(row, 0, |s, l| span(y, bx + s, bx + s + l), |&v| v as u32 == m.label);
        }
    }

    /// Mask `index` as one byte per pixel (1 = inside) over its bounding box, row-major.
    pub fn bbox_bitmap(&self, index: usize) -> Vec<u8> {
        let Some(m) = self.masks.get(index) else { return vec![] };
        let [bx, by, bw, bh] = m.bbox;
        let mut out = vec![0u8; bw as usize * bh as usize];
        self.for_each_span(index, |y, x0, x1| {
            let row = (y - by) as usize * bw as usize;
            out[row + (x0 - bx) as usize..row + (x1 - bx) as usize].fill(1);
        });
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn partition() -> MessageBuf {
        // 4×3: region 1 the left half, region 2 the right column pair's top rows.
        let labels = [1, 1, 2, 2, 1, 1, 2, 2, 1, 1, 0, 0];
        let mut b = MaskSetBuilder::new(4, 3).frame_id("camera").timestamp_ns(9);
        b.push_label_image(&labels, &[MaskProps::default(), MaskProps { level: 4, ..MaskProps::default() }]).unwrap();
        b.build().unwrap()
    }

    #[test]
    fn descriptors_come_from_the_pixels() {
        let msg = partition();
        let v = MaskSetView::parse(&msg).unwrap();
        assert_eq!((v.frame_id, v.timestamp_ns, v.len()), ("camera", 9, 2));
        assert_eq!(v.masks[0].area, 6);
        assert_eq!(v.masks[0].bbox, [0, 0, 2, 3]);
        assert_eq!(v.masks[0].centroid, [0.5, 1.0]);
        assert_eq!(v.masks[1].bbox, [2, 0, 2, 2]);
        assert_eq!(v.masks[1].level, 4);
        assert!(v.contains(1, 3, 1) && !v.contains(1, 3, 2) && !v.contains(0, 2, 0));
        let inside = v.masks[0].inside;
        assert!(v.contains(0, inside[0], inside[1]));
    }

    #[test]
    fn small_disjoint_masks_are_runs_and_a_big_partition_is_a_label_image() {
        // Two masks of one pixel each: runs (16 B) beat a 12-pixel label image (24 B).
        let mut b = MaskSetBuilder::new(4, 3);
        b.push_runs(vec![[0, 1]], MaskProps::default()).push_runs(vec![[5, 1]], MaskProps::default());
        let msg = b.build().unwrap();
        assert!(MaskSetView::parse(&msg).unwrap().label_image.is_none());
        // A checkerboard partition has a run per pixel: the label image is smaller.
        let labels: Vec<u32> = (0..12).map(|i| 1 + ((i % 4 + i / 4) % 2) as u32).collect();
        let mut b = MaskSetBuilder::new(4, 3);
        b.push_label_image(&labels, &[MaskProps::default(); 2]).unwrap();
        let msg = b.build().unwrap();
        let v = MaskSetView::parse(&msg).unwrap();
        assert!(v.label_image.is_some());
        let mut spans = vec![];
        v.for_each_span(1, |y, a, b| spans.push((y, a, b)));
        assert_eq!(spans, vec![(0, 1, 2), (0, 3, 4), (1, 0, 1), (1, 2, 3), (2, 1, 2), (2, 3, 4)]);
    }

    #[test]
    fn overlapping_masks_are_runs() {
        let mut b = MaskSetBuilder::new(4, 1);
        b.push_bitmap(&[1, 1, 1, 0], MaskProps::default()).unwrap();
        b.push_bitmap(&[0, 1, 1, 1], MaskProps::default()).unwrap();
        let msg = b.build().unwrap();
        let v = MaskSetView::parse(&msg).unwrap();
        assert!(v.label_image.is_none());
        assert_eq!(v.runs_of(1), &[[1, 3]]);
        assert_eq!(v.bbox_bitmap(0), vec![1, 1, 1]);
    }

    #[test]
    fn bad_masks_are_refused_by_the_builder() {
        let mut b = MaskSetBuilder::new(4, 2);
        b.push_runs(vec![[3, 2]], MaskProps::default());
        assert!(b.build().unwrap_err().to_string().contains("crosses the end of its row"));
        let mut b = MaskSetBuilder::new(4, 2);
        b.push_runs(vec![], MaskProps::default());
        assert!(b.build().unwrap_err().to_string().contains("at least one pixel"));
        let mut b = MaskSetBuilder::new(4, 2);
        b.push_runs(vec![[0, 2], [1, 2]], MaskProps::default());
        assert!(b.build().unwrap_err().to_string().contains("overlaps"));
        let mut b = MaskSetBuilder::new(2, 2);
        assert!(b.push_label_image(&[1, 0, 3, 0], &[MaskProps::default()]).is_err());
        assert!(b.push_label_image(&[0, 0, 2, 0], &[MaskProps::default(); 2]).is_err(), "region 1 is empty");
        assert!(b.push_bitmap(&[1, 0, 1], MaskProps::default()).is_err());
    }

    #[test]
    fn an_empty_set_and_an_empty_image_are_valid() {
        let msg = MaskSetBuilder::new(0, 0).build().unwrap();
        assert!(MaskSetView::parse(&msg).unwrap().is_empty());
        let msg = MaskSetBuilder::new(640, 480).build().unwrap();
        assert_eq!(MaskSetView::parse(&msg).unwrap().len(), 0);
    }

    fn rewrite(msg: &MessageBuf, section: usize, at: usize, bytes: &[u8]) -> MessageBuf {
        let mut b = msg.bytes().to_vec();
        let offset = msg.raw().unwrap().section(section).unwrap().offset + at;
        b[offset..offset + bytes.len()].copy_from_slice(bytes);
        MessageBuf::copy_from_slice(&b)
    }

    #[test]
    fn records_that_lie_about_their_pixels_are_refused() {
        let msg = partition();
        // area (offset 0 of record 0)
        let lie = rewrite(&msg, 2, 0, &7u32.to_le_bytes());
        assert!(MaskSetView::parse(&lie).unwrap_err().to_string().contains("says area 7"));
        // inside point (offset 28) moved to a pixel of the other mask
        let lie = rewrite(&msg, 2, 28, &[3, 0, 0, 0, 0, 0, 0, 0]);
        assert!(MaskSetView::parse(&lie).unwrap_err().to_string().contains("inside point"));
        // a label pixel naming a mask that does not exist
        let lie = rewrite(&msg, 1, 0, &9u16.to_le_bytes());
        assert!(MaskSetView::parse(&lie).unwrap_err().to_string().contains("names no label mask"));
        // the centroid
        let lie = rewrite(&msg, 2, 20, &f32::NAN.to_le_bytes());
        assert!(MaskSetView::parse(&lie).unwrap_err().to_string().contains("centroid"));
        // a run past the image in a run-coded set
        let mut b = MaskSetBuilder::new(4, 2);
        b.push_runs(vec![[0, 1]], MaskProps::default());
        let msg = b.build().unwrap();
        let lie = rewrite(&msg, 3, 0, &7u32.to_le_bytes());
        assert!(MaskSetView::parse(&lie).is_err());
        let lie = rewrite(&msg, 2, 52, &5u32.to_le_bytes());
        assert!(MaskSetView::parse(&lie).unwrap_err().to_string().contains("past the"));
    }
}
