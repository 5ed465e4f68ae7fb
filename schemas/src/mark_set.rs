//! `cellflow/MarkSet`: the inventory of numbered marks that a planner sees beside a marked
//! image (§3.2.3, eqs. 3.15–3.16), as a JSON payload of `cellflow/Structured`.
//!
//! Mark `i` is the `i`-th largest mask (ids 1..K by area, descending, eq. 3.15); it points at
//! its mask in the `cellflow/MaskSet` of the same image by index. A fine view's inventory
//! (eqs. 3.9–3.10) restarts its ids at 1 and records its parent mark and the crop that maps its
//! pixels back to the parent image ([`FineViewMsg`]).
//!
//! [`MarkSetMsg::validate`] is the checked conversion every consumer runs after decoding: a
//! [`FieldError`] names the field (`marks[3].label_point`).

use serde::{Deserialize, Serialize};

use crate::fields::FieldError;

/// Which image the marks were drawn on.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct MarkedImageMsg {
    /// The source image's frame id (`camera`, `roi/3`).
    pub frame_id: String,
    /// The source image's time stamp (ns), shared by its MaskSet and marked image.
    pub stamp_ns: u64,
    pub width: u32,
    pub height: u32,
}

/// One numbered mark.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MarkMsg {
    /// The number drawn on the image, 1..K (eq. 3.15).
    pub id: u32,
    /// Index of the mask in the `cellflow/MaskSet` of the same image.
    pub mask: u32,
    /// `[x, y, width, height]` in pixels.
    pub bbox: [u32; 4],
    /// Mean pixel position μ_i `[x, y]` (eq. 3.16).
    pub centroid: [f64; 2],
    /// Where the number is drawn, a pixel of the mask: the centroid, or the mask's
    /// distance-transform maximum where the centroid falls outside it.
    pub label_point: [u32; 2],
    /// Pixel count.
    pub area: u64,
    /// Granularity level 1..=6 of the mask (0 = none given).
    pub level: u32,
    /// Class from `vision/lseg`, when it ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class: Option<String>,
    /// The class's confidence in [0, 1].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f64>,
}

/// How a fine view was taken.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "source")]
pub enum FineViewSource {
    /// A crop of the parent image, `crop = [x, y, width, height]` in parent pixels, resampled
    /// to the view's size: view pixel (u, v) shows parent pixel
    /// `(x + (u + 0.5)·width/view_width − 0.5, y + (v + 0.5)·height/view_height − 0.5)`.
    Crop { crop: [u32; 4] },
    /// Another camera (an arm camera's local view): no pixel mapping to the parent image.
    Camera { frame_id: String },
}

/// What a fine view's inventory records about its parent (eqs. 3.8–3.10).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FineViewMsg {
    /// The coarse mark this view refines.
    pub parent_mark: u32,
    /// The image that mark is on.
    pub parent_image: MarkedImageMsg,
    #[serde(flatten)]
    pub source: FineViewSource,
}

/// `cellflow/MarkSet` on the wire.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MarkSetMsg {
    pub image: MarkedImageMsg,
    /// Present on a fine view's inventory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fine_view: Option<FineViewMsg>,
    pub marks: Vec<MarkMsg>,
}

fn invalid(field: String, reason: impl Into<String>) -> FieldError {
    FieldError::Invalid { field, reason: reason.into() }
}

/// A `[x, y, width, height]` box inside a `width`×`height` image, not empty.
fn check_box(b: [u32; 4], width: u32, height: u32, field: &str) -> Result<(), FieldError> {
    let [x, y, w, h] = b.map(u64::from);
    if w == 0 || h == 0 || x + w > width as u64 || y + h > height as u64 {
        return Err(invalid(field.to_string(), format!("{b:?} is not a box inside the {width}x{height} image")));
    }
    Ok(())
}

impl MarkSetMsg {
    /// Checks what a consumer relies on: ids 1..K in order with areas not increasing (eq.
    /// 3.15), mask indices unique, boxes inside the image, centroids finite and inside their
    /// box, label points inside their box, confidences in [0, 1], the fine view's crop inside
    /// its parent image.
    pub fn validate(&self) -> Result<(), FieldError> {
        let (w, h) = (self.image.width, self.image.height);
        let mut masks = std::collections::HashSet::with_capacity(self.marks.len());
        for (i, m) in self.marks.iter().enumerate() {
            let field = |rest: &str| format!("marks[{i}].{rest}");
            if m.id as u64 != i as u64 + 1 {
                return Err(invalid(field("id"), format!("{} where {} was due (ids are 1..K in order)", m.id, i + 1)));
            }
            if i > 0 && m.area > self.marks[i - 1].area {
                return Err(invalid(field("area"), format!("{} is larger than mark {}'s", m.area, i)));
            }
            if !masks.insert(m.mask) {
                return Err(invalid(field("mask"), format!("mask {} has two marks", m.mask)));
            }
            check_box(m.bbox, w, h, &field("bbox"))?;
            let [bx, by, bw, bh] = m.bbox.map(f64::from);
            if m.area == 0 || m.area > (m.bbox[2] as u64) * (m.bbox[3] as u64) {
                return Err(invalid(field("area"), format!("{} pixels do not fit its box", m.area)));
            }
            let [cx, cy] = m.centroid;
            if !(cx.is_finite() && cy.is_finite()) {
                return Err(FieldError::NonFinite { field: field("centroid") });
            }
            if !(cx >= bx && cx <= bx + bw - 1.0 && cy >= by && cy <= by + bh - 1.0) {
                return Err(invalid(field("centroid"), format!("{:?} is outside its box", m.centroid)));
            }
            let [lx, ly] = m.label_point;
            if !(lx >= m.bbox[0] && lx < m.bbox[0] + m.bbox[2] && ly >= m.bbox[1] && ly < m.bbox[1] + m.bbox[3]) {
                return Err(invalid(field("label_point"), format!("{:?} is outside its box", m.label_point)));
            }
            if m.level > crate::mask_set::MAX_LEVEL {
                return Err(invalid(field("level"), format!("{} is above {}", m.level, crate::mask_set::MAX_LEVEL)));
            }
            if m.class.as_deref().is_some_and(str::is_empty) {
                return Err(invalid(field("class"), "is empty"));
            }
            if let Some(c) = m.confidence
                && !(c.is_finite() && (0.0..=1.0).contains(&c))
            {
                return Err(invalid(field("confidence"), format!("{c} is not in [0, 1]")));
            }
        }
        if let Some(view) = &self.fine_view {
            let p = &view.parent_image;
            if view.parent_mark == 0 {
                return Err(invalid("fine_view.parent_mark".into(), "mark ids start at 1"));
            }
            if let FineViewSource::Crop { crop } = view.source {
                check_box(crop, p.width, p.height, "fine_view.crop")?;
            }
        }
        Ok(())
    }
}

impl FineViewMsg {
    /// The parent-image position of view pixel `(u, v)` of a `view_width`×`view_height` view,
    /// for a crop (`None` for another camera's view).
    pub fn parent_point(&self, u: f64, v: f64, view_width: u32, view_height: u32) -> Option<[f64; 2]> {
        let FineViewSource::Crop { crop: [x, y, w, h] } = self.source else { return None };
        let sx = w as f64 / view_width.max(1) as f64;
        let sy = h as f64 / view_height.max(1) as f64;
        Some([x as f64 + (u + 0.5) * sx - 0.5, y as f64 + (v + 0.5) * sy - 0.5])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn sample() -> MarkSetMsg {
        let mark = |id: u32, area: u64| MarkMsg {
            id,
            mask: id - 1,
            bbox: [10, 20, 30, 40],
            centroid: [24.5, 39.0],
            label_point: [24, 39],
            area,
            level: 4,
            class: (id == 1).then(|| "workstation".to_string()),
            confidence: (id == 1).then_some(0.8),
        };
        MarkSetMsg {
            image: MarkedImageMsg { frame_id: "roi/2".into(), stamp_ns: 5, width: 64, height: 64 },
            fine_view: Some(FineViewMsg {
                parent_mark: 2,
                parent_image: MarkedImageMsg { frame_id: "camera".into(), stamp_ns: 5, width: 640, height: 480 },
                source: FineViewSource::Crop { crop: [100, 50, 32, 32] },
            }),
            marks: vec![mark(1, 900), mark(2, 900), mark(3, 12)],
        }
    }

    #[test]
    fn a_good_inventory_passes_and_round_trips() {
        let m = sample();
        m.validate().unwrap();
        let json = serde_json::to_string(&m).unwrap();
        assert!(json.contains(r#""source":"crop""#), "{json}");
        let back: MarkSetMsg = serde_json::from_str(&json).unwrap();
        assert_eq!(back, m);
    }

    #[test]
    fn crop_mapping_is_the_resampling_inverse() {
        let view = sample().fine_view.unwrap();
        // A 32-pixel crop shown at 64 pixels: view pixels 0 and 1 straddle parent pixel 100.
        assert_eq!(view.parent_point(0.5, 0.5, 64, 64), Some([100.0, 50.0]));
        assert_eq!(view.parent_point(63.0, 63.0, 64, 64), Some([131.25, 81.25]));
    }

    #[test]
    fn each_bad_field_is_named() {
        type Break = Box<dyn Fn(&mut MarkSetMsg)>;
        let cases: Vec<(&str, Break)> = vec![
            ("marks[1].id", Box::new(|m| m.marks[1].id = 7)),
            ("marks[2].area", Box::new(|m| m.marks[2].area = 5000)),
            ("marks[1].mask", Box::new(|m| m.marks[1].mask = 0)),
            ("marks[0].bbox", Box::new(|m| m.marks[0].bbox = [60, 0, 10, 10])),
            ("marks[0].centroid", Box::new(|m| m.marks[0].centroid = [f64::INFINITY, 0.0])),
            ("marks[0].centroid", Box::new(|m| m.marks[0].centroid = [5.0, 39.0])),
            ("marks[0].label_point", Box::new(|m| m.marks[0].label_point = [0, 0])),
            ("marks[0].confidence", Box::new(|m| m.marks[0].confidence = Some(1.5))),
            ("marks[0].class", Box::new(|m| m.marks[0].class = Some(String::new()))),
            ("marks[0].level", Box::new(|m| m.marks[0].level = 9)),
            (
                "fine_view.crop",
                Box::new(|m| m.fine_view.as_mut().unwrap().source = FineViewSource::Crop { crop: [630, 0, 20, 20] }),
            ),
            ("fine_view.parent_mark", Box::new(|m| m.fine_view.as_mut().unwrap().parent_mark = 0)),
        ];
        for (field, break_it) in cases {
            let mut m = sample();
            break_it(&mut m);
            let err = m.validate().unwrap_err().to_string();
            assert!(err.starts_with(field), "{field}: {err}");
        }
    }
}
