//! `vision/roi-view`: the fine views of eqs. 3.8–3.10. For each region of interest — a mark of
//! the coarse inventory, by id — it takes the crop `bbox ⊕ Δ` of the coarse image ([`crate::roi`])
//! or, when `local` is wired, the local camera's image (an arm camera, as in the case study),
//! re-segments it at the fine level, re-marks it (ids restart at 1) and emits the marked view,
//! its inventory (a `cellflow/MarkSet` that names the parent mark and either the crop transform
//! back to the parent image or, for the local camera, no mapping), the unmarked view, its masks
//! and a label image of its marks (pixel = fine mark id), which the planner checks targets
//! against.
//!
//! A crop view's frame id is `roi/<parent id>`; a local camera's view keeps that camera's.
//!
//! The ROIs are `roi_ids`; or, when that is empty, the marks whose class is in `roi_classes`
//! (the robots, whose zones the coarse planner chooses among, §3.3.1); or else the
//! `roi_largest` largest marks whose box does not touch the image border and covers at most a
//! quarter of the image (objects, not the floor they stand on): offline stand-ins for the coarse
//! planner's `roi_ids`. With `classes` wired (a class per pixel of the coarse view, as
//! `vision/marks` takes it), each crop's class map is cropped too and the fine marks get classes.
//! A local camera's view has no class map and its marks no classes.

use cellflow_api::schemas::{
    Encoding, Image, ImageView, MarkSet, MarkSetView, MaskSetBuilder, MaskSetView, MessageBuf, ViewSource,
    ViewTransform, type_names,
};
use cellflow_api::{
    InitContext, Input, ListLen, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamSpec,
    ParamType, ParamValue, Params, PortSpec, PortType,
};

use crate::image_input::ColourImage;
use crate::marks::classes::classes_from_map;
use crate::marks::{MarkRenderer, RenderOptions, mark_label_image};
use crate::roi::{Margin, crop_box, resample, resample_labels, view_size};
use crate::segmentation::postprocess::level_masks;
use crate::segmentation::{LEVELS, SegmentParams, segment};
use crate::stamp_pairs::StampPairs;

/// Coarse sets that may wait for a local frame.
const WAITING: usize = 4;

/// A class map of the coarse view: ids row-major (`names[i]` is id `i + 1`).
struct ClassMap {
    ids: Vec<u16>,
    width: usize,
    height: usize,
}

pub struct RoiView {
    roi_ids: Vec<u32>,
    roi_classes: Vec<String>,
    class_names: Vec<String>,
    classes_wired: bool,
    roi_largest: usize,
    margin: Margin,
    long_side: u32,
    fine_level: u8,
    use_depth: bool,
    params: SegmentParams,
    renderer: MarkRenderer,
    options: RenderOptions,
    pairs: StampPairs,
    local_wired: bool,
    local: Option<ColourImage>,
    waiting: Vec<(ColourImage, MarkSet, Option<ClassMap>)>,
}

fn string_list(params: &Params, name: &str) -> Result<Vec<String>, OperatorError> {
    match params.get(name) {
        None => Ok(vec![]),
        Some(_) => Ok(params.str_list(name)?),
    }
}

impl Operator for RoiView {
    fn spec() -> OperatorSpec {
        OperatorSpec::new(
            "vision/roi-view",
            OperatorKind::Transform,
            "Fine views of regions of interest: crop (or local camera), re-segment at the fine level, re-mark",
        )
        .input(PortSpec::new("image", PortType::Named(type_names::IMAGE), "the coarse view's colour image").optional())
        .input(
            PortSpec::new("rgbd", PortType::Named(type_names::RGBD_FRAME), "the coarse view with depth (cropped too)")
                .optional(),
        )
        .input(PortSpec::new("marks", PortType::Named(type_names::MARK_SET), "the coarse inventory, same stamp"))
        .input(
            PortSpec::new(
                "classes",
                PortType::Named(type_names::IMAGE),
                "class per pixel of the coarse view (label16, id i = class_names[i-1]), same stamp: fine marks get classes",
            )
            .optional(),
        )
        .input(
            PortSpec::new(
                "local",
                PortType::Named(type_names::RGBD_FRAME),
                "a second camera (arm camera): when wired, its latest frame is each ROI's fine view",
            )
            .optional(),
        )
        .output(PortSpec::new("view", PortType::Named(type_names::IMAGE), "the marked fine view, frame `roi/<id>`"))
        .output(PortSpec::new("marks", PortType::Named(type_names::MARK_SET), "the fine inventory with its parent"))
        .output(PortSpec::new("crop", PortType::Named(type_names::IMAGE), "the fine view before marking"))
        .output(PortSpec::new("masks", PortType::Named(type_names::MASK_SET), "the fine view's masks"))
        .output(PortSpec::new(
            "labels",
            PortType::Named(type_names::IMAGE),
            "label16 of the fine view: pixel = id of the (smallest) fine mark covering it, 0 = none",
        ))
        .param(ParamSpec::with_default(
            "roi_ids",
            ParamType::FloatList { len: ListLen::any(), min: Some(1.0), max: Some(1e6) },
            ParamValue::List(vec![]),
            "mark ids of the regions of interest (whole numbers)",
        ))
        .param(ParamSpec::with_default(
            "roi_classes",
            ParamType::StringList { len: ListLen::any() },
            ParamValue::List(vec![]),
            "when roi_ids is empty: every mark of these classes (e.g. the robots), in id order",
        ))
        .param(ParamSpec::with_default(
            "class_names",
            ParamType::StringList { len: ListLen::any() },
            ParamValue::List(vec![]),
            "names of the class ids of `classes`, id 1 first",
        ))
        .param(ParamSpec::with_default(
            "roi_largest",
            ParamType::Int { min: Some(0), max: Some(100) },
            0i64,
            "when roi_ids and roi_classes are empty: the N largest marks whose box is clear of the border and under 1/4 of the image",
        ))
        .param(ParamSpec::with_default(
            "margin_fraction",
            ParamType::Float { min: Some(0.0), max: Some(4.0) },
            0.25,
            "Δ: each side grows by this fraction of the box's side ...",
        ))
        .param(ParamSpec::with_default(
            "margin_px",
            ParamType::Int { min: Some(0), max: Some(4096) },
            16i64,
            "... and by at least this many pixels",
        ))
        .param(ParamSpec::with_default(
            "long_side",
            ParamType::Int { min: Some(16), max: Some(4096) },
            640i64,
            "pixels on the fine view's longer side (the crop is resampled)",
        ))
        .param(ParamSpec::with_default(
            "fine_level",
            ParamType::Int { min: Some(1), max: Some(6) },
            6i64,
            "granularity of the fine segmentation",
        ))
        .param(ParamSpec::with_default("use_depth", ParamType::Bool, true, "segment with depth when there is some"))
        .param(ParamSpec::with_default(
            "fill_opacity",
            ParamType::Float { min: Some(0.0), max: Some(1.0) },
            0.0,
            "as vision/marks",
        ))
    }

    fn new(params: &Params, ctx: &InitContext) -> Result<RoiView, OperatorError> {
        let ids = match params.get("roi_ids") {
            None => vec![],
            Some(_) => params.f64_list("roi_ids")?,
        };
        let mut roi_ids = Vec::with_capacity(ids.len());
        for id in ids {
            if !(id.fract() == 0.0 && (1.0..=1e6).contains(&id)) {
                return Err(OperatorError::BadInput(format!("roi_ids: {id} is not a mark id (1, 2, ...)")));
            }
            roi_ids.push(id as u32);
        }
        let fine_level = params.i64("fine_level")?;
        let fine_level = u8::try_from(fine_level)
            .ok()
            .filter(|l| LEVELS.contains(l))
            .ok_or_else(|| OperatorError::BadInput(format!("fine_level {fine_level} is not 1..=6")))?;
        let fill = params.f64("fill_opacity")?;
        let classes_wired = ctx.input_names.iter().any(|n| n == "classes");
        Ok(RoiView {
            roi_ids,
            roi_classes: string_list(params, "roi_classes")?,
            class_names: string_list(params, "class_names")?,
            classes_wired,
            roi_largest: params.usize("roi_largest")?,
            margin: Margin {
                fraction: params.f64("margin_fraction")?.clamp(0.0, 4.0),
                min_px: params.usize("margin_px")?.min(4096) as u32,
            },
            long_side: params.usize("long_side")?.clamp(16, 4096) as u32,
            fine_level,
            use_depth: params.bool("use_depth")?,
            params: SegmentParams::default(),
            renderer: MarkRenderer::new(),
            options: RenderOptions { fill_opacity: fill.clamp(0.0, 1.0) as f32, ..RenderOptions::default() },
            pairs: StampPairs::new(if classes_wired { 3 } else { 2 }, 8),
            local_wired: ctx.input_names.iter().any(|n| n == "local"),
            local: None,
            waiting: vec![],
        })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let bad = |port: &str, e: &dyn std::fmt::Display| OperatorError::BadInput(format!("input `{port}`: {e}"));
        if input.port == "local" {
            self.local = Some(ColourImage::from_message(input.message).map_err(|e| bad("local", &e))?);
            for (image, marks, classes) in std::mem::take(&mut self.waiting) {
                self.views(&image, &marks, classes.as_ref(), out)?;
            }
            return Ok(());
        }
        let slot = match input.port {
            "image" | "rgbd" => 0,
            "marks" => 1,
            "classes" if self.classes_wired => 2,
            "classes" => return Ok(()),
            other => return Err(OperatorError::BadInput(format!("no input `{other}`"))),
        };
        let stamp = input.message.raw()?.timestamp_ns();
        let Some(set) = self.pairs.insert(slot, stamp, input.message.clone()) else { return Ok(()) };
        let image = ColourImage::from_message(&set[0]).map_err(|e| bad("image", &e))?;
        let marks = MarkSetView::parse(&set[1]).map_err(|e| bad("marks", &e))?.to_owned();
        if (marks.image_width, marks.image_height) != (image.width as u32, image.height as u32) {
            return Err(OperatorError::BadInput(format!(
                "the marks are of a {}x{} image, the image is {}x{}",
                marks.image_width, marks.image_height, image.width, image.height
            )));
        }
        let classes = match set.get(2) {
            Some(msg) => {
                let view = ImageView::parse(msg)?;
                let ids = view.image.label16().map_err(|e| bad("classes", &e))?;
                if (view.image.width(), view.image.height()) != (image.width as u32, image.height as u32) {
                    return Err(OperatorError::BadInput(format!(
                        "input `classes`: the class map is {}x{}, the image {}x{}",
                        view.image.width(),
                        view.image.height(),
                        image.width,
                        image.height
                    )));
                }
                Some(ClassMap { ids: ids.to_vec(), width: image.width, height: image.height })
            }
            None => None,
        };
        if self.local_wired && self.local.is_none() {
            if self.waiting.len() >= WAITING {
                self.waiting.remove(0);
                out.log(LogLevel::Warn, "no local frame yet: dropped the oldest waiting view");
            }
            self.waiting.push((image, marks, classes));
            return Ok(());
        }
        self.views(&image, &marks, classes.as_ref(), out)
    }

    fn on_stop(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        if !self.waiting.is_empty() {
            out.log(LogLevel::Warn, format!("{} coarse views never got a local frame", self.waiting.len()));
        }
        Ok(())
    }
}

impl RoiView {
    /// The ROIs of `marks`: the listed ids that exist (others are logged), or the largest
    /// interior marks.
    fn rois(&self, marks: &MarkSet, out: &mut Outputs<'_>) -> Vec<usize> {
        if !self.roi_ids.is_empty() {
            let mut found = Vec::new();
            for &id in &self.roi_ids {
                match marks.marks.iter().position(|m| m.id == id) {
                    Some(i) => found.push(i),
                    None => out.log(
                        LogLevel::Warn,
                        format!("roi id {id} is not a mark of this image (it has {})", marks.marks.len()),
                    ),
                }
            }
            return found;
        }
        if !self.roi_classes.is_empty() {
            return (marks.marks.iter().enumerate())
                .filter(|(_, m)| m.class.as_ref().is_some_and(|(c, _)| self.roi_classes.contains(c)))
                .map(|(i, _)| i)
                .collect();
        }
        let (w, h) = (marks.image_width, marks.image_height);
        marks
            .marks
            .iter()
            .enumerate()
            .filter(|(_, m)| {
                let [x0, y0, x1, y1] = m.bbox;
                let small = 4 * (x1 - x0) as u64 * (y1 - y0) as u64 <= w as u64 * h as u64;
                x0 > 0 && y0 > 0 && x1 < w && y1 < h && small
            })
            .map(|(i, _)| i)
            .take(self.roi_largest)
            .collect()
    }

    fn views(
        &mut self,
        image: &ColourImage,
        marks: &MarkSet,
        classes: Option<&ClassMap>,
        out: &mut Outputs<'_>,
    ) -> Result<(), OperatorError> {
        let stamp = marks.timestamp_ns;
        for i in self.rois(marks, out) {
            let parent = &marks.marks[i];
            let (view, source, transform, class_ids) = match &self.local {
                Some(local) => (local.clone(), ViewSource::Camera, ViewTransform::IDENTITY, None),
                None => {
                    let crop = crop_box(parent.bbox, self.margin, image.width as u32, image.height as u32);
                    let (vw, vh) = view_size(crop, self.long_side);
                    let view = resample(image, crop, vw, vh, format!("roi/{}", parent.id));
                    let class_ids = classes.map(|c| resample_labels(&c.ids, c.width, c.height, crop, vw, vh));
                    (view, ViewSource::Crop, ViewTransform::of_crop(crop, vw, vh), class_ids)
                }
            };
            let frame_id = view.frame_id.clone();
            let (w, h) = (view.width as u32, view.height as u32);
            // Eq. 3.9: the fine segmentation of the view.
            let hierarchy = segment(&view.as_rgbd(self.use_depth), &self.params, &[self.fine_level])
                .map_err(|e| OperatorError::BadInput(format!("fine view of mark {}: {e}", parent.id)))?;
            let mut builder = MaskSetBuilder::new(w, h).frame_id(frame_id.clone()).timestamp_ns(stamp);
            if let Some(level) = hierarchy.levels.first() {
                level_masks(level, &mut builder)?;
            }
            let masks_msg = builder.build()?;
            let masks = MaskSetView::parse(&masks_msg)?;
            // Eq. 3.10: marks on the fine view, ids from 1.
            let mask_classes = match &class_ids {
                Some(ids) => classes_from_map(&masks, ids, &self.class_names)
                    .map_err(|e| OperatorError::BadInput(format!("input `classes`: {e}")))?,
                None => vec![],
            };
            let mut pixels = view.rgb.clone();
            let rendered = self
                .renderer
                .render(&mut pixels, view.width, view.height, &masks, &mask_classes, &self.options)
                .map_err(|e| OperatorError::BadInput(format!("fine view of mark {}: {e}", parent.id)))?;
            let labels = mark_label_image(&masks, &rendered.marks)
                .map_err(|e| OperatorError::BadInput(format!("fine view of mark {}: {e}", parent.id)))?;
            let inventory = MarkSet {
                source_id: frame_id.clone(),
                timestamp_ns: stamp,
                image_width: w,
                image_height: h,
                parent_mark_id: Some(parent.id),
                parent_from_view: transform,
                view_source: source,
                marks: rendered.marks,
            };
            let image_msg = |rgb: &[[u8; 3]]| -> Result<MessageBuf, OperatorError> {
                Ok(Image::new(w, h, Encoding::Rgb8)
                    .frame_id(frame_id.clone())
                    .timestamp_ns(stamp)
                    .build_from(rgb.as_flattened())?)
            };
            out.send("view", image_msg(&pixels)?)?;
            out.send("marks", inventory.build()?)?;
            out.send("crop", image_msg(&view.rgb)?)?;
            out.send("masks", masks_msg.clone())?;
            out.send(
                "labels",
                Image::new(w, h, Encoding::Label16)
                    .frame_id(frame_id.clone())
                    .timestamp_ns(stamp)
                    .build_from(bytemuck::cast_slice(&labels))?,
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::{Intrinsics, Mark, RgbdFrame};

    use super::*;

    /// A 160×120 picture: a grey floor with a red block that holds a blue square, and the
    /// coarse inventory with the block as mark 1.
    fn coarse() -> (MessageBuf, MessageBuf) {
        let (w, h) = (160usize, 120usize);
        let rgb: Vec<u8> = (0..w * h)
            .flat_map(|i| {
                let (x, y) = (i % w, i / w);
                if (70..80).contains(&x) && (50..60).contains(&y) {
                    [30, 40, 200]
                } else if (60..100).contains(&x) && (40..70).contains(&y) {
                    [200, 40, 30]
                } else {
                    [128, 128, 120]
                }
            })
            .collect();
        let image =
            Image::new(w as u32, h as u32, Encoding::Rgb8).timestamp_ns(4).frame_id("camera").build_from(&rgb).unwrap();
        let block = Mark {
            id: 1,
            mask_index: 0,
            level: 4,
            area: 1200,
            bbox: [60, 40, 100, 70],
            centroid: [79.5, 54.5],
            label_point: [79, 54],
            class: None,
        };
        let marks = MarkSet {
            source_id: "camera".into(),
            timestamp_ns: 4,
            image_width: 160,
            image_height: 120,
            parent_mark_id: None,
            parent_from_view: ViewTransform::IDENTITY,
            view_source: ViewSource::Whole,
            marks: vec![block],
        };
        (image, marks.build().unwrap())
    }

    #[test]
    fn a_crop_is_resegmented_and_its_marks_map_back_inside_the_parent_crop() {
        let spec = RoiView::spec();
        let params = spec.default_params().with("roi_ids", [1.0, 9.0]).with("long_side", 320i64);
        let ctx = InitContext { node_id: "roi".into(), input_names: vec!["image".into(), "marks".into()] };
        let mut op = RoiView::new(&params, &ctx).unwrap();
        let mut rec = RecordingEmitter::default();
        let (image, marks) = coarse();
        op.on_input(Input { port: "marks", index: 1, message: &marks }, &mut rec.outputs(&spec)).unwrap();
        op.on_input(Input { port: "image", index: 0, message: &image }, &mut rec.outputs(&spec)).unwrap();
        assert!(rec.log_lines().iter().any(|l| l.contains("roi id 9")), "{:?}", rec.log_lines());
        let view = ImageView::parse(rec.sent_on(0).next().unwrap()).unwrap();
        assert_eq!(view.frame_id, "roi/1");
        let fine = MarkSetView::parse(rec.sent_on(1).next().unwrap()).unwrap().to_owned();
        assert_eq!((fine.parent_mark_id, fine.view_source), (Some(1), ViewSource::Crop));
        // The box [60, 40, 100, 70] grown by max(16 px, 25 %) per side: [44, 24, 116, 86].
        let t = fine.parent_from_view;
        assert_eq!(t, ViewTransform::of_crop([44, 24, 116, 86], 320, 276));
        assert_eq!((fine.image_width, fine.image_height), (320, 276));
        assert!(fine.marks.len() >= 3, "floor, block and square: {}", fine.marks.len());
        assert_eq!(
            fine.marks.iter().map(|m| m.id).collect::<Vec<_>>(),
            (1..=fine.marks.len() as u32).collect::<Vec<_>>()
        );
        for m in &fine.marks {
            let [px, py] = t.to_parent_pixel(m.label_point[0], m.label_point[1]);
            assert!((44..116).contains(&px) && (24..86).contains(&py), "mark {} maps to ({px}, {py})", m.id);
        }
        // The label image names each mark at its label point.
        let labels = ImageView::parse(rec.sent_on(4).next().unwrap()).unwrap();
        let ids = labels.image.label16().unwrap();
        for m in &fine.marks {
            assert_eq!(ids[(m.label_point[1] * 320 + m.label_point[0]) as usize] as u32, m.id);
        }
        // The blue square's mark maps back onto the blue square of the parent.
        let masks = rec.sent_on(3).next().unwrap();
        let masks = MaskSetView::parse(masks).unwrap();
        let crop_image = ImageView::parse(rec.sent_on(2).next().unwrap()).unwrap();
        let rgb = crop_image.image.rgb8().unwrap();
        let blue = fine
            .marks
            .iter()
            .find(|m| {
                let [x, y] = m.label_point;
                rgb[y as usize * 320 + x as usize][2] > 150
            })
            .expect("a mark on the blue square");
        let [px, py] = t.to_parent_pixel(blue.label_point[0], blue.label_point[1]);
        assert!((70..80).contains(&px) && (50..60).contains(&py), "({px}, {py})");
        assert_eq!(masks.len(), fine.marks.len());
    }

    #[test]
    fn a_wired_local_camera_replaces_the_crop() {
        let spec = RoiView::spec();
        let params = spec.default_params().with("roi_ids", [1.0]);
        let ctx =
            InitContext { node_id: "roi".into(), input_names: vec!["image".into(), "marks".into(), "local".into()] };
        let mut op = RoiView::new(&params, &ctx).unwrap();
        let mut rec = RecordingEmitter::default();
        let (image, marks) = coarse();
        op.on_input(Input { port: "image", index: 0, message: &image }, &mut rec.outputs(&spec)).unwrap();
        op.on_input(Input { port: "marks", index: 1, message: &marks }, &mut rec.outputs(&spec)).unwrap();
        assert!(rec.sent.is_empty(), "waits for the local camera");
        let k = Intrinsics { width: 80, height: 60, fx: 80.0, fy: 80.0, cx: 39.5, cy: 29.5 };
        let colour: Vec<u8> =
            (0..80 * 60).flat_map(|i| if i % 80 < 40 { [200, 200, 0] } else { [0, 90, 200] }).collect();
        let depth = vec![1000u16; 80 * 60];
        let local = RgbdFrame::new(k, Encoding::Rgb8, Encoding::Depth16, 1000.0)
            .frame_id("arm_camera")
            .timestamp_ns(8)
            .build_from(&colour, bytemuck::cast_slice(&depth), None)
            .unwrap();
        op.on_input(Input { port: "local", index: 2, message: &local }, &mut rec.outputs(&spec)).unwrap();
        let fine = MarkSetView::parse(rec.sent_on(1).next().unwrap()).unwrap().to_owned();
        assert_eq!((fine.view_source, fine.parent_mark_id), (ViewSource::Camera, Some(1)));
        assert_eq!(fine.source_id, "arm_camera");
        assert_eq!((fine.image_width, fine.image_height), (80, 60));
        assert_eq!(fine.parent_position(1, 1), None);
    }

    #[test]
    fn bad_ids_and_mismatched_inventories_are_refused() {
        let spec = RoiView::spec();
        let ctx = InitContext::new("roi");
        assert!(RoiView::new(&spec.default_params().with("roi_ids", [1.5]), &ctx).is_err());
        let mut op = RoiView::new(&spec.default_params().with("roi_largest", 1i64), &ctx).unwrap();
        let mut rec = RecordingEmitter::default();
        let (_, marks) = coarse();
        let small = Image::new(10, 10, Encoding::Rgb8).timestamp_ns(4).build_from(&[0; 300]).unwrap();
        op.on_input(Input { port: "marks", index: 1, message: &marks }, &mut rec.outputs(&spec)).unwrap();
        let err = op.on_input(Input { port: "image", index: 0, message: &small }, &mut rec.outputs(&spec)).unwrap_err();
        assert!(err.to_string().contains("160x120"), "{err}");
        // roi_largest picks the block (it does not touch the border).
        let (image, marks) = coarse();
        op.on_input(Input { port: "image", index: 0, message: &image }, &mut rec.outputs(&spec)).unwrap();
        op.on_input(Input { port: "marks", index: 1, message: &marks }, &mut rec.outputs(&spec)).unwrap();
        assert_eq!(rec.sent_on(0).count(), 1);
    }
}
