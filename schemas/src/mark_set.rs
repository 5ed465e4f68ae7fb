//! `cellflow/MarkSet`: the numbered marks a planner sees (Set-of-Mark, thesis §3.2.3): per mark
//! its id m(g), the mask it stands for, bbox B_i, centroid μ_i (eq. 3.16), the label point where
//! its number is drawn (inside the mask), area, granularity level, and an optional class with
//! confidence (from `vision/lseg`); plus the source image's id and stamp, and, for a fine view,
//! the parent mark and the crop transform back to the parent image (eqs. 3.8–3.10).
//!
//! The masks themselves are not here: `mask_index` is the mask's index in the
//! `cellflow/MaskSet` of the same source image (same id and stamp). A planner needs only the
//! inventory and one pixel per mark guaranteed inside it (eq. 3.23), which the label point is.
//!
//! Wire: meta [`MarkSetMeta`]; sections `[source_id, marks, class_names]`, where `marks` is an
//! array of [`MarkRecord`] and `class_names` the class vocabulary joined by `\n` (a mark names
//! its class by index). Every invariant below is checked by [`MarkSetView::parse`] and by the
//! builder, so a consumer can rely on them:
//! - ids are unique and at least 1; `mark_count` matches the array;
//! - level is 1..=6 (Semantic-SAM's granularity slider);
//! - the bbox is non-empty and inside the image; the area is at least 1 and at most the bbox's;
//! - the label point is a pixel inside the bbox; the centroid is finite and inside the bbox;
//! - a class index names a class of the vocabulary and comes with a confidence in 0..=1;
//! - the view transform is finite with positive scales.

use bytemuck::{Pod, Zeroable};

use crate::wire::{MessageLayout, RawMessage, WireError};
use crate::{MessageBuf, MessageKind};

const KIND: &str = "mark set";

/// `class_index` of a mark with no class.
pub const NO_CLASS: u32 = u32::MAX;

/// The highest granularity level.
pub const MAX_LEVEL: u32 = 6;

/// Meta block of a mark set.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct MarkSetMeta {
    pub image_width: u32,
    pub image_height: u32,
    pub mark_count: u32,
    /// The mark of the parent image this view was cut around; 0 for a global view.
    pub parent_mark_id: u32,
    /// `[offset_x, offset_y, scale_x, scale_y]`: parent pixel = offset + scale × view pixel.
    pub parent_from_view: [f64; 4],
}

/// One mark on the wire (56 B, 4-aligned).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct MarkRecord {
    /// m(g): the number drawn on the image (eq. 3.15).
    pub id: u32,
    /// Index of the mask in the `cellflow/MaskSet` of the same source image.
    pub mask_index: u32,
    /// Granularity level 1..=6.
    pub level: u32,
    /// Pixels in the mask.
    pub area: u32,
    /// `[x_min, y_min, x_max, y_max]`, pixels, max exclusive.
    pub bbox: [u32; 4],
    /// μ_i: the mean pixel coordinate (x, y) of the mask (eq. 3.16).
    pub centroid: [f32; 2],
    /// The pixel (x, y) where the number is drawn, inside the mask (the centroid, or the
    /// distance-transform maximum where the centroid falls outside a non-convex mask).
    pub label_point: [u32; 2],
    /// Index into the class vocabulary, or [`NO_CLASS`].
    pub class_index: u32,
    /// Class confidence in 0..=1; NaN when there is no class.
    pub confidence: f32,
}

impl MarkRecord {
    /// Whether pixel (x, y) lies inside the bbox.
    pub fn bbox_contains(&self, x: u32, y: u32) -> bool {
        let [x0, y0, x1, y1] = self.bbox;
        x >= x0 && x < x1 && y >= y0 && y < y1
    }
}

/// The transform from a view's pixels to its parent image's pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewTransform {
    pub offset: [f64; 2],
    pub scale: [f64; 2],
}

impl ViewTransform {
    pub const IDENTITY: ViewTransform = ViewTransform { offset: [0.0, 0.0], scale: [1.0, 1.0] };

    /// The parent-image position of view pixel (x, y) (its centre: + 0.5).
    pub fn to_parent(&self, x: u32, y: u32) -> [f64; 2] {
        [self.offset[0] + self.scale[0] * (f64::from(x) + 0.5), self.offset[1] + self.scale[1] * (f64::from(y) + 0.5)]
    }

    fn to_wire(self) -> [f64; 4] {
        [self.offset[0], self.offset[1], self.scale[0], self.scale[1]]
    }

    fn from_wire(v: [f64; 4]) -> Result<ViewTransform, WireError> {
        if !v.iter().all(|x| x.is_finite()) || v[2] <= 0.0 || v[3] <= 0.0 {
            return Err(invalid(format!("view transform {v:?} is not finite with positive scales")));
        }
        Ok(ViewTransform { offset: [v[0], v[1]], scale: [v[2], v[3]] })
    }
}

/// A mark as a producer writes it.
#[derive(Clone, Debug, PartialEq)]
pub struct Mark {
    pub id: u32,
    pub mask_index: u32,
    pub level: u32,
    pub area: u32,
    pub bbox: [u32; 4],
    pub centroid: [f32; 2],
    pub label_point: [u32; 2],
    /// Class name and confidence, when a classifier ran.
    pub class: Option<(String, f32)>,
}

/// Builder (and owned form) of a `cellflow/MarkSet`.
#[derive(Clone, Debug, PartialEq)]
pub struct MarkSet {
    pub source_id: String,
    pub timestamp_ns: u64,
    pub image_width: u32,
    pub image_height: u32,
    /// `Some` for a fine view: the parent image's mark it was cut around.
    pub parent_mark_id: Option<u32>,
    pub parent_from_view: ViewTransform,
    pub marks: Vec<Mark>,
}

fn invalid(what: String) -> WireError {
    WireError::Invalid { kind: KIND, what }
}

fn check_record(r: &MarkRecord, width: u32, height: u32, classes: usize) -> Result<(), WireError> {
    let id = r.id;
    if id == 0 {
        return Err(invalid("mark id 0; ids start at 1".into()));
    }
    if !(1..=MAX_LEVEL).contains(&r.level) {
        return Err(invalid(format!("mark {id}: level {} is not 1..={MAX_LEVEL}", r.level)));
    }
    let [x0, y0, x1, y1] = r.bbox;
    if x0 >= x1 || y0 >= y1 || x1 > width || y1 > height {
        return Err(invalid(format!("mark {id}: bbox {:?} is empty or outside the {width}x{height} image", r.bbox)));
    }
    let bbox_area = u64::from(x1 - x0) * u64::from(y1 - y0);
    if r.area == 0 || u64::from(r.area) > bbox_area {
        return Err(invalid(format!("mark {id}: area {} is not within 1..={bbox_area} (its bbox)", r.area)));
    }
    let [lx, ly] = r.label_point;
    if !r.bbox_contains(lx, ly) {
        return Err(invalid(format!("mark {id}: label point ({lx}, {ly}) is outside its bbox {:?}", r.bbox)));
    }
    let [cx, cy] = r.centroid;
    let inside =
        cx.is_finite() && cy.is_finite() && cx >= x0 as f32 && cx <= x1 as f32 && cy >= y0 as f32 && cy <= y1 as f32;
    if !inside {
        return Err(invalid(format!("mark {id}: centroid ({cx}, {cy}) is not finite inside its bbox")));
    }
    if r.class_index != NO_CLASS {
        if r.class_index as usize >= classes {
            return Err(invalid(format!("mark {id}: class {} of a vocabulary of {classes}", r.class_index)));
        }
        if !(r.confidence.is_finite() && (0.0..=1.0).contains(&r.confidence)) {
            return Err(invalid(format!("mark {id}: class confidence {} is not in 0..=1", r.confidence)));
        }
    }
    Ok(())
}

fn check_all(records: &[MarkRecord], width: u32, height: u32, classes: usize) -> Result<(), WireError> {
    let mut ids: Vec<u32> = Vec::with_capacity(records.len());
    for r in records {
        check_record(r, width, height, classes)?;
        ids.push(r.id);
    }
    ids.sort_unstable();
    if let Some(w) = ids.windows(2).find(|w| w[0] == w[1]) {
        return Err(invalid(format!("mark id {} appears twice", w[0])));
    }
    Ok(())
}

impl MarkSet {
    /// Checks every invariant and writes the message.
    pub fn build(&self) -> Result<MessageBuf, WireError> {
        let mut classes: Vec<&str> = Vec::new();
        let mut records = Vec::with_capacity(self.marks.len());
        for mark in &self.marks {
            let (class_index, confidence) = match &mark.class {
                Some((name, confidence)) => {
                    if name.is_empty() || name.contains('\n') {
                        return Err(invalid(format!(
                            "mark {}: class name {name:?} is empty or has a newline",
                            mark.id
                        )));
                    }
                    let index = match classes.iter().position(|c| c == name) {
                        Some(i) => i,
                        None => {
                            classes.push(name);
                            classes.len() - 1
                        }
                    };
                    (index as u32, *confidence)
                }
                None => (NO_CLASS, f32::NAN),
            };
            records.push(MarkRecord {
                id: mark.id,
                mask_index: mark.mask_index,
                level: mark.level,
                area: mark.area,
                bbox: mark.bbox,
                centroid: mark.centroid,
                label_point: mark.label_point,
                class_index,
                confidence,
            });
        }
        check_all(&records, self.image_width, self.image_height, classes.len())?;
        let transform = match self.parent_mark_id {
            Some(0) => return Err(invalid("parent mark id 0; ids start at 1".into())),
            _ => ViewTransform::from_wire(self.parent_from_view.to_wire())?,
        };
        let meta = MarkSetMeta {
            image_width: self.image_width,
            image_height: self.image_height,
            mark_count: records.len() as u32,
            parent_mark_id: self.parent_mark_id.unwrap_or(0),
            parent_from_view: transform.to_wire(),
        };
        let class_text = classes.join("\n");
        Ok(MessageLayout::build_from_parts(
            MessageKind::MarkSet,
            bytemuck::bytes_of(&meta),
            self.timestamp_ns,
            &[self.source_id.as_bytes(), bytemuck::cast_slice(&records), class_text.as_bytes()],
        ))
    }
}

/// A checked view of a `cellflow/MarkSet` message: every invariant of the module holds.
#[derive(Clone, Debug)]
pub struct MarkSetView<'a> {
    pub source_id: &'a str,
    pub timestamp_ns: u64,
    pub image_width: u32,
    pub image_height: u32,
    pub parent_mark_id: Option<u32>,
    pub parent_from_view: ViewTransform,
    pub marks: &'a [MarkRecord],
    pub classes: Vec<&'a str>,
}

impl<'a> MarkSetView<'a> {
    pub fn parse(msg: &'a MessageBuf) -> Result<MarkSetView<'a>, WireError> {
        let raw = RawMessage::parse(msg.bytes())?;
        let meta: MarkSetMeta = raw.expect(MessageKind::MarkSet, 3)?;
        let source_id = raw.section_str(0, KIND)?;
        let marks: &[MarkRecord] = raw.section_slice(1, KIND)?;
        if marks.len() != meta.mark_count as usize {
            return Err(WireError::BadShape {
                kind: "cellflow/MarkSet",
                what: "marks",
                expected: u64::from(meta.mark_count),
                found: marks.len() as u64,
            });
        }
        let class_text = raw.section_str(2, KIND)?;
        let classes: Vec<&str> = if class_text.is_empty() { vec![] } else { class_text.split('\n').collect() };
        if classes.iter().any(|c| c.is_empty()) {
            return Err(invalid("an empty class name in the vocabulary".into()));
        }
        check_all(marks, meta.image_width, meta.image_height, classes.len())?;
        let parent_from_view = ViewTransform::from_wire(meta.parent_from_view)?;
        Ok(MarkSetView {
            source_id,
            timestamp_ns: raw.timestamp_ns(),
            image_width: meta.image_width,
            image_height: meta.image_height,
            parent_mark_id: (meta.parent_mark_id != 0).then_some(meta.parent_mark_id),
            parent_from_view,
            marks,
            classes,
        })
    }

    /// The mark with id `id`.
    pub fn mark(&self, id: u32) -> Option<&'a MarkRecord> {
        self.marks.iter().find(|m| m.id == id)
    }

    /// The class name and confidence of `mark`, if it has one.
    pub fn class_of(&self, mark: &MarkRecord) -> Option<(&'a str, f32)> {
        (mark.class_index != NO_CLASS).then(|| (self.classes[mark.class_index as usize], mark.confidence))
    }

    /// The owned form (for planners that keep an inventory past the message).
    pub fn to_owned(&self) -> MarkSet {
        MarkSet {
            source_id: self.source_id.to_string(),
            timestamp_ns: self.timestamp_ns,
            image_width: self.image_width,
            image_height: self.image_height,
            parent_mark_id: self.parent_mark_id,
            parent_from_view: self.parent_from_view,
            marks: self
                .marks
                .iter()
                .map(|r| Mark {
                    id: r.id,
                    mask_index: r.mask_index,
                    level: r.level,
                    area: r.area,
                    bbox: r.bbox,
                    centroid: r.centroid,
                    label_point: r.label_point,
                    class: self.class_of(r).map(|(c, p)| (c.to_string(), p)),
                })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn sample() -> MarkSet {
        MarkSet {
            source_id: "global".into(),
            timestamp_ns: 9,
            image_width: 64,
            image_height: 48,
            parent_mark_id: None,
            parent_from_view: ViewTransform::IDENTITY,
            marks: vec![
                Mark {
                    id: 1,
                    mask_index: 0,
                    level: 4,
                    area: 600,
                    bbox: [0, 0, 40, 20],
                    centroid: [19.5, 9.5],
                    label_point: [19, 9],
                    class: Some(("robot arm".into(), 0.8)),
                },
                Mark {
                    id: 2,
                    mask_index: 1,
                    level: 4,
                    area: 100,
                    bbox: [50, 30, 60, 40],
                    centroid: [54.5, 34.5],
                    label_point: [54, 34],
                    class: None,
                },
            ],
        }
    }

    #[test]
    fn round_trip_keeps_every_field() {
        let set = sample();
        let msg = set.build().unwrap();
        let view = MarkSetView::parse(&msg).unwrap();
        assert_eq!(view.to_owned(), set);
        assert_eq!(view.class_of(view.mark(1).unwrap()), Some(("robot arm", 0.8)));
        assert_eq!(view.class_of(view.mark(2).unwrap()), None);
        assert!(view.mark(3).is_none());
        assert_eq!(std::mem::size_of::<MarkRecord>(), 56);
    }

    #[test]
    fn the_builder_refuses_what_the_view_would() {
        let cases: Vec<(&str, Box<dyn Fn(&mut MarkSet)>)> = vec![
            ("id 0", Box::new(|s| s.marks[0].id = 0)),
            ("a repeated id", Box::new(|s| s.marks[1].id = 1)),
            ("level 7", Box::new(|s| s.marks[0].level = 7)),
            ("a bbox past the image", Box::new(|s| s.marks[0].bbox = [0, 0, 65, 20])),
            ("an empty bbox", Box::new(|s| s.marks[0].bbox = [5, 0, 5, 20])),
            ("area 0", Box::new(|s| s.marks[0].area = 0)),
            ("an area beyond the bbox", Box::new(|s| s.marks[1].area = 101)),
            ("a label point outside the bbox", Box::new(|s| s.marks[1].label_point = [49, 34])),
            ("a NaN centroid", Box::new(|s| s.marks[0].centroid = [f32::NAN, 1.0])),
            ("a confidence of 2", Box::new(|s| s.marks[0].class = Some(("x".into(), 2.0)))),
            ("a class with a newline", Box::new(|s| s.marks[0].class = Some(("a\nb".into(), 0.5)))),
            ("a zero scale", Box::new(|s| s.parent_from_view.scale = [0.0, 1.0])),
            ("parent mark 0", Box::new(|s| s.parent_mark_id = Some(0))),
        ];
        for (what, change) in cases {
            let mut set = sample();
            change(&mut set);
            assert!(set.build().is_err(), "{what} was accepted");
        }
        let empty = MarkSet { image_width: 0, image_height: 0, marks: vec![], ..sample() };
        assert_eq!(MarkSetView::parse(&empty.build().unwrap()).unwrap().marks.len(), 0);
    }

    #[test]
    fn a_fine_view_maps_its_pixels_back_to_the_parent() {
        let transform = ViewTransform { offset: [100.0, 50.0], scale: [0.5, 0.5] };
        let fine = MarkSet { parent_mark_id: Some(3), parent_from_view: transform, ..sample() };
        let msg = fine.build().unwrap();
        let view = MarkSetView::parse(&msg).unwrap();
        assert_eq!(view.parent_mark_id, Some(3));
        assert_eq!(view.parent_from_view.to_parent(0, 0), [100.25, 50.25]);
    }
}
