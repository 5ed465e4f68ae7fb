//! `vision/marks`: the Set-of-Mark renderer (eqs. 3.15–3.18, [`crate::marks`]). It joins an
//! image and its `cellflow/MaskSet` by time stamp (and a class map, when one is wired), draws
//! numbered marks, and emits the marked image, the `cellflow/MarkSet` inventory, a label image of
//! the marks (pixel = mark id) and, on request, a PNG or JPEG of the marked image for clients
//! outside cellflow.

use cellflow_api::schemas::{
    EncodedImage, Encoding, Image, ImageFormat, ImageView, MarkSet, MaskSetView, ViewSource, ViewTransform, type_names,
};
use cellflow_api::{
    InitContext, Input, ListLen, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamSpec,
    ParamType, ParamValue, Params, PortSpec, PortType,
};

use crate::image_input::ColourImage;
use crate::marks::classes::classes_from_map;
use crate::marks::encode::encode;
use crate::marks::{MarkRenderer, RenderOptions, mark_label_image};
use crate::stamp_pairs::StampPairs;

const ENCODINGS: &[&str] = &["none", "png", "jpeg"];
/// Stamps that may wait for their other half.
const PENDING: usize = 8;

pub struct Marks {
    renderer: MarkRenderer,
    options: RenderOptions,
    class_names: Vec<String>,
    encode: Option<ImageFormat>,
    jpeg_quality: u8,
    /// Slots: image, masks, and classes when wired.
    pairs: StampPairs,
    with_classes: bool,
    reported_drops: u64,
}

fn string_list(params: &Params, name: &str) -> Result<Vec<String>, OperatorError> {
    match params.get(name) {
        None => Ok(vec![]),
        Some(ParamValue::List(_)) => Ok(params.str_list(name)?),
        Some(other) => Err(OperatorError::BadInput(format!("`{name}` is a list of names, not {}", other.type_name()))),
    }
}

impl Operator for Marks {
    fn spec() -> OperatorSpec {
        OperatorSpec::new(
            "vision/marks",
            OperatorKind::Transform,
            "Set-of-Mark rendering: numbered marks (edges and labels) on an image, and their inventory",
        )
        .input(PortSpec::new("image", PortType::Named(type_names::IMAGE), "the image the masks are of (rgb8)"))
        .input(PortSpec::new("masks", PortType::Named(type_names::MASK_SET), "the masks, same stamp as the image"))
        .input(
            PortSpec::new(
                "classes",
                PortType::Named(type_names::IMAGE),
                "class per pixel (label16, id i = class_names[i-1], 0 = none), e.g. from vision/lseg",
            )
            .optional(),
        )
        .output(PortSpec::new("marked", PortType::Named(type_names::IMAGE), "the marked image (rgb8)"))
        .output(PortSpec::new("marks", PortType::Named(type_names::MARK_SET), "the inventory the planner sees"))
        .output(PortSpec::new(
            "labels",
            PortType::Named(type_names::IMAGE),
            "label16: pixel = id of the (smallest) mark covering it, 0 = none",
        ))
        .output(PortSpec::new(
            "encoded",
            PortType::Named(type_names::ENCODED_IMAGE),
            "the marked image as PNG or JPEG bytes (with `file_format`)",
        ))
        .param(ParamSpec::with_default(
            "fill_opacity",
            ParamType::Float { min: Some(0.0), max: Some(1.0) },
            0.0,
            "fill each mask in its colour at this opacity under the edges (0 = edges and labels only, eq. 3.18)",
        ))
        .param(ParamSpec::with_default(
            "label_scale",
            ParamType::Float { min: Some(0.25), max: Some(4.0) },
            1.0,
            "multiplies the adaptive label size",
        ))
        .param(ParamSpec::with_default(
            "highlight",
            ParamType::StringList { len: ListLen::any() },
            ParamValue::List(vec![]),
            "classes whose edges are drawn bold (category highlighting); needs `classes`",
        ))
        .param(ParamSpec::with_default(
            "class_names",
            ParamType::StringList { len: ListLen::any() },
            ParamValue::List(vec![]),
            "names of the class ids of `classes`, id 1 first",
        ))
        .param(ParamSpec::with_default(
            "file_format",
            ParamType::Choice(ENCODINGS),
            "none",
            "also emit the marked image as `png` or `jpeg` on `encoded`",
        ))
        .param(ParamSpec::with_default(
            "jpeg_quality",
            ParamType::Int { min: Some(1), max: Some(100) },
            90i64,
            "JPEG quality, 1..100",
        ))
    }

    fn new(params: &Params, ctx: &InitContext) -> Result<Marks, OperatorError> {
        let fill_opacity = params.f64("fill_opacity")?;
        let label_scale = params.f64("label_scale")?;
        if !(0.0..=1.0).contains(&fill_opacity) || !(0.25..=4.0).contains(&label_scale) {
            return Err(OperatorError::BadInput(format!(
                "fill_opacity {fill_opacity} must be in [0, 1] and label_scale {label_scale} in [0.25, 4]"
            )));
        }
        let encode = match params.str("file_format")? {
            "none" => None,
            "png" => Some(ImageFormat::Png),
            "jpeg" => Some(ImageFormat::Jpeg),
            other => {
                return Err(OperatorError::BadInput(format!("file_format `{other}` is not one of none, png, jpeg")));
            }
        };
        let quality = params.i64("jpeg_quality")?;
        let with_classes = ctx.input_names.iter().any(|n| n == "classes");
        let highlight = string_list(params, "highlight")?;
        let class_names = string_list(params, "class_names")?;
        if !highlight.is_empty() && !with_classes && !ctx.input_names.is_empty() {
            return Err(OperatorError::BadInput("`highlight` needs the `classes` input wired".into()));
        }
        Ok(Marks {
            renderer: MarkRenderer::new(),
            options: RenderOptions { fill_opacity: fill_opacity as f32, highlight, label_scale: label_scale as f32 },
            class_names,
            encode,
            jpeg_quality: quality.clamp(1, 100) as u8,
            pairs: StampPairs::new(if with_classes { 3 } else { 2 }, PENDING),
            with_classes,
            reported_drops: 0,
        })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let slot = match input.port {
            "image" => 0,
            "masks" => 1,
            "classes" if self.with_classes => 2,
            "classes" => return Ok(()),
            other => return Err(OperatorError::BadInput(format!("no input `{other}`"))),
        };
        let stamp = input.message.raw()?.timestamp_ns();
        let Some(set) = self.pairs.insert(slot, stamp, input.message.clone()) else {
            if self.pairs.dropped() > self.reported_drops {
                self.reported_drops = self.pairs.dropped();
                out.log(LogLevel::Warn, format!("{} image/mask pairs never completed", self.reported_drops));
            }
            return Ok(());
        };
        let image =
            ColourImage::from_message(&set[0]).map_err(|e| OperatorError::BadInput(format!("input `image`: {e}")))?;
        let masks = MaskSetView::parse(&set[1])?;
        let classes = match set.get(2) {
            Some(msg) => {
                let view = ImageView::parse(msg)?;
                let ids = view.image.label16().map_err(|e| OperatorError::BadInput(format!("input `classes`: {e}")))?;
                classes_from_map(&masks, ids, &self.class_names)
                    .map_err(|e| OperatorError::BadInput(format!("input `classes`: {e}")))?
            }
            None => vec![],
        };
        let (w, h) = (image.width, image.height);
        let mut pixels = image.rgb;
        let rendered = self
            .renderer
            .render(&mut pixels, w, h, &masks, &classes, &self.options)
            .map_err(|e| OperatorError::BadInput(format!("stamp {stamp}: {e}")))?;
        let labels = mark_label_image(&masks, &rendered.marks)
            .map_err(|e| OperatorError::BadInput(format!("stamp {stamp}: {e}")))?;
        let inventory = MarkSet {
            source_id: image.frame_id.clone(),
            timestamp_ns: stamp,
            image_width: w as u32,
            image_height: h as u32,
            parent_mark_id: None,
            parent_from_view: ViewTransform::IDENTITY,
            view_source: ViewSource::Whole,
            marks: rendered.marks,
        };
        let marked = Image::new(w as u32, h as u32, Encoding::Rgb8)
            .frame_id(image.frame_id.clone())
            .timestamp_ns(stamp)
            .build_from(pixels.as_flattened())?;
        if let Some(format) = self.encode {
            let bytes = encode(format, pixels.as_flattened(), w as u32, h as u32, self.jpeg_quality)
                .map_err(|e| OperatorError::BadInput(e.to_string()))?;
            out.send("encoded", EncodedImage::build(format, w as u32, h as u32, &bytes, &image.frame_id, stamp)?)?;
        }
        out.send("marked", marked)?;
        out.send("marks", inventory.build()?)?;
        out.send(
            "labels",
            Image::new(w as u32, h as u32, Encoding::Label16)
                .frame_id(image.frame_id.clone())
                .timestamp_ns(stamp)
                .build_from(bytemuck::cast_slice(&labels))?,
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::{EncodedImageView, MarkSetView, MaskProps, MaskSetBuilder};

    use super::*;

    fn image(stamp: u64) -> cellflow_api::MessageBuf {
        Image::new(64, 48, Encoding::Rgb8)
            .timestamp_ns(stamp)
            .frame_id("camera")
            .build_from(&[90u8; 64 * 48 * 3])
            .unwrap()
    }

    fn masks(stamp: u64, w: u32) -> cellflow_api::MessageBuf {
        let mut b = MaskSetBuilder::new(w, 48).timestamp_ns(stamp);
        let bitmap: Vec<u8> = (0..w as usize * 48).map(|i| u8::from(i % w as usize > 30)).collect();
        b.push_bitmap(&bitmap, MaskProps::default()).unwrap();
        let small: Vec<u8> =
            (0..w as usize * 48).map(|i| u8::from(i % w as usize <= 5 && i / w as usize <= 5)).collect();
        b.push_bitmap(&small, MaskProps::default()).unwrap();
        b.build().unwrap()
    }

    fn wired(inputs: &[&str]) -> InitContext {
        InitContext { node_id: "marks".into(), input_names: inputs.iter().map(|s| s.to_string()).collect() }
    }

    #[test]
    fn pairs_by_stamp_and_emits_image_inventory_and_png() {
        let spec = Marks::spec();
        let mut op =
            Marks::new(&spec.default_params().with("file_format", "png"), &wired(&["image", "masks"])).unwrap();
        let mut rec = RecordingEmitter::default();
        let (m5, i7, i5) = (masks(5, 64), image(7), image(5));
        op.on_input(Input { port: "masks", index: 1, message: &m5 }, &mut rec.outputs(&spec)).unwrap();
        op.on_input(Input { port: "image", index: 0, message: &i7 }, &mut rec.outputs(&spec)).unwrap();
        assert!(rec.sent.is_empty(), "no complete pair yet");
        op.on_input(Input { port: "image", index: 0, message: &i5 }, &mut rec.outputs(&spec)).unwrap();
        let marked = ImageView::parse(rec.sent_on(0).next().unwrap()).unwrap();
        assert_eq!(marked.timestamp_ns, 5);
        let inventory = MarkSetView::parse(rec.sent_on(1).next().unwrap()).unwrap();
        assert_eq!((inventory.marks.len(), inventory.view_source), (2, ViewSource::Whole));
        assert_eq!(inventory.marks[0].mask_index, 0, "the larger mask is mark 1");
        let labels = ImageView::parse(rec.sent_on(2).next().unwrap()).unwrap();
        assert_eq!(labels.image.label16().unwrap()[3 * 64 + 3], 2, "pixel (3, 3) is in the small mask, mark 2");
        let png = EncodedImageView::parse(rec.sent_on(3).next().unwrap()).unwrap();
        assert_eq!((png.format, png.width, png.height), (ImageFormat::Png, 64, 48));
    }

    #[test]
    fn masks_of_another_size_are_a_clear_error() {
        let spec = Marks::spec();
        let mut op = Marks::new(&spec.default_params(), &wired(&["image", "masks"])).unwrap();
        let mut rec = RecordingEmitter::default();
        let (m, i) = (masks(1, 80), image(1));
        op.on_input(Input { port: "masks", index: 1, message: &m }, &mut rec.outputs(&spec)).unwrap();
        let err = op.on_input(Input { port: "image", index: 0, message: &i }, &mut rec.outputs(&spec)).unwrap_err();
        assert!(err.to_string().contains("80x48") && err.to_string().contains("64x48"), "{err}");
    }

    #[test]
    fn classes_name_the_marks_and_highlight_needs_them() {
        let spec = Marks::spec();
        let params = spec.default_params().with("class_names", ["floor", "agv"]).with("highlight", ["agv"]);
        assert!(Marks::new(&params, &wired(&["image", "masks"])).is_err());
        let mut op = Marks::new(&params, &wired(&["image", "masks", "classes"])).unwrap();
        let ids: Vec<u16> = (0..64 * 48).map(|i| if i % 64 > 30 { 2 } else { 1 }).collect();
        let classes =
            Image::new(64, 48, Encoding::Label16).timestamp_ns(9).build_from(bytemuck::cast_slice(&ids)).unwrap();
        let mut rec = RecordingEmitter::default();
        let (m, i) = (masks(9, 64), image(9));
        for (port, msg) in [("image", &i), ("classes", &classes), ("masks", &m)] {
            op.on_input(Input { port, index: 0, message: msg }, &mut rec.outputs(&spec)).unwrap();
        }
        let inventory = MarkSetView::parse(rec.sent_on(1).next().unwrap()).unwrap();
        assert_eq!(inventory.class_of(&inventory.marks[0]), Some(("agv", 1.0)));
        assert_eq!(inventory.class_of(&inventory.marks[1]), Some(("floor", 1.0)));
    }
}
