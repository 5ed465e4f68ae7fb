//! `vision/segment`: multi-granularity segmentation with no model weights (the offline default
//! of §3.2.3's segmenter; the method is in [`crate::segmentation`]). Each RGB-D frame or colour
//! image becomes a `cellflow/MaskSet` at granularity `level` (1 = a few large regions, 6 =
//! parts), or at every level in one pass with near-duplicates merged. The colour image goes out
//! beside it, with the same stamp, for `vision/marks` to draw on.

use cellflow_api::schemas::{Encoding, Image, MaskSetBuilder, type_names};
use cellflow_api::{
    InitContext, Input, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamSpec, ParamType, Params,
    PortSpec, PortType, QueuePolicy,
};

use crate::image_input::ColourImage;
use crate::segmentation::postprocess::{level_masks, multi_level_masks};
use crate::segmentation::{LEVELS, SegmentParams, segment};

pub struct Segment {
    levels: Vec<u8>,
    use_depth: bool,
    params: SegmentParams,
}

impl Operator for Segment {
    fn spec() -> OperatorSpec {
        OperatorSpec::new(
            "vision/segment",
            OperatorKind::Transform,
            "Weight-free multi-granularity RGB-D segmentation (graph-based region merging), levels 1..6",
        )
        .input(
            PortSpec::new("rgbd", PortType::Named(type_names::RGBD_FRAME), "colour + depth (+ intrinsics for normals)")
                .optional()
                .queue(2, QueuePolicy::DropOldest),
        )
        .input(
            PortSpec::new("image", PortType::Named(type_names::IMAGE), "colour only (rgb8 or mono8)")
                .optional()
                .queue(2, QueuePolicy::DropOldest),
        )
        .output(PortSpec::new("masks", PortType::Named(type_names::MASK_SET), "the regions, largest first"))
        .output(PortSpec::new("image", PortType::Named(type_names::IMAGE), "the colour image (rgb8), same stamp"))
        .param(ParamSpec::with_default(
            "level",
            ParamType::Int { min: Some(1), max: Some(6) },
            4i64,
            "granularity: 1 = a few large regions ... 6 = parts",
        ))
        .param(ParamSpec::with_default(
            "all_levels",
            ParamType::Bool,
            false,
            "emit every level in one mask set (near-duplicates, IoU > 0.7, merged) instead of `level`",
        ))
        .param(ParamSpec::with_default(
            "use_depth",
            ParamType::Bool,
            true,
            "use depth discontinuities and normals when the input has depth",
        ))
        .param(ParamSpec::with_default(
            "scale",
            ParamType::Float { min: Some(1.0), max: Some(100_000.0) },
            SegmentParams::default().k as f64,
            "Felzenszwalb-Huttenlocher k of the finest level, per 640x480 image: larger = larger regions",
        ))
    }

    fn new(params: &Params, ctx: &InitContext) -> Result<Segment, OperatorError> {
        if !ctx.input_names.is_empty() && !ctx.input_names.iter().any(|n| n == "rgbd" || n == "image") {
            return Err(OperatorError::BadInput("wire `rgbd` or `image`".into()));
        }
        let level = params.i64("level")?;
        let levels =
            if params.bool("all_levels")? {
                LEVELS.collect()
            } else {
                vec![u8::try_from(level).ok().filter(|l| LEVELS.contains(l)).ok_or_else(|| {
                    OperatorError::BadInput(format!("level {level} is not a granularity level (1..=6)"))
                })?]
            };
        let k = params.f64("scale")?;
        if !(k.is_finite() && k >= 1.0) {
            return Err(OperatorError::BadInput(format!("scale {k} must be a number >= 1")));
        }
        let params_ = SegmentParams { k: k as f32, ..SegmentParams::default() };
        Ok(Segment { levels, use_depth: params.bool("use_depth")?, params: params_ })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let image = ColourImage::from_message(input.message)
            .map_err(|e| OperatorError::BadInput(format!("input `{}`: {e}", input.port)))?;
        let hierarchy = segment(&image.as_rgbd(self.use_depth), &self.params, &self.levels)
            .map_err(|e| OperatorError::BadInput(format!("input `{}`: {e}", input.port)))?;
        let (w, h) = (image.width as u32, image.height as u32);
        let mut builder = MaskSetBuilder::new(w, h).frame_id(image.frame_id.clone()).timestamp_ns(image.timestamp_ns);
        match hierarchy.levels.as_slice() {
            [] => {}
            [one] => level_masks(one, &mut builder)?,
            several => multi_level_masks(several, image.width, &mut builder),
        }
        out.send("masks", builder.build()?)?;
        let colour = Image::new(w, h, Encoding::Rgb8)
            .frame_id(image.frame_id.clone())
            .timestamp_ns(image.timestamp_ns)
            .build_from(image.rgb.as_flattened())?;
        out.send("image", colour)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::{Intrinsics, MaskSetView, RgbdFrame};

    use super::*;

    fn frame(depth: &[u16]) -> cellflow_api::MessageBuf {
        let k = Intrinsics { width: 40, height: 30, fx: 40.0, fy: 40.0, cx: 19.5, cy: 14.5 };
        let colour: Vec<u8> =
            (0..40 * 30).flat_map(|i| if i % 40 < 20 { [200, 60, 60] } else { [60, 60, 200] }).collect();
        RgbdFrame::new(k, Encoding::Rgb8, Encoding::Depth16, 1000.0)
            .timestamp_ns(77)
            .build_from(&colour, bytemuck::cast_slice(depth), None)
            .unwrap()
    }

    #[test]
    fn a_frame_becomes_masks_and_its_image_with_the_same_stamp() {
        let spec = Segment::spec();
        let ctx = InitContext { node_id: "seg".into(), input_names: vec!["rgbd".into()] };
        let mut op = Segment::new(&spec.default_params().with("level", 4i64), &ctx).unwrap();
        let mut rec = RecordingEmitter::default();
        let msg = frame(&vec![1500u16; 40 * 30]);
        op.on_input(Input { port: "rgbd", index: 0, message: &msg }, &mut rec.outputs(&spec)).unwrap();
        let masks = rec.sent_on(0).next().unwrap();
        let view = MaskSetView::parse(masks).unwrap();
        assert_eq!((view.width, view.height, view.timestamp_ns), (40, 30, 77));
        assert_eq!(view.len(), 2, "two colour halves");
        assert!(view.masks.iter().all(|m| m.level == 4));
        assert!(view.contains(0, 0, 0) != view.contains(0, 39, 0));
        let image = rec.sent_on(1).next().unwrap();
        assert_eq!(cellflow_api::schemas::ImageView::parse(image).unwrap().timestamp_ns, 77);
    }

    #[test]
    fn all_levels_go_out_in_one_set_without_near_duplicates() {
        let spec = Segment::spec();
        let mut op = Segment::new(&spec.default_params().with("all_levels", true), &InitContext::new("seg")).unwrap();
        let mut rec = RecordingEmitter::default();
        let msg = frame(&vec![1500u16; 40 * 30]);
        op.on_input(Input { port: "rgbd", index: 0, message: &msg }, &mut rec.outputs(&spec)).unwrap();
        let view = MaskSetView::parse(rec.sent_on(0).next().unwrap()).unwrap();
        assert!(!view.is_empty());
        let areas: Vec<u32> = view.masks.iter().map(|m| m.area).collect();
        assert!(areas.windows(2).all(|p| p[0] >= p[1]), "largest first: {areas:?}");
    }

    #[test]
    fn an_empty_image_gives_an_empty_set_and_a_depth_image_is_refused() {
        let spec = Segment::spec();
        let mut op = Segment::new(&spec.default_params(), &InitContext::new("seg")).unwrap();
        let mut rec = RecordingEmitter::default();
        let empty = Image::new(0, 0, Encoding::Rgb8).build_from(&[]).unwrap();
        op.on_input(Input { port: "image", index: 0, message: &empty }, &mut rec.outputs(&spec)).unwrap();
        assert!(MaskSetView::parse(rec.sent_on(0).next().unwrap()).unwrap().is_empty());
        let depth = Image::new(2, 2, Encoding::Depth16).build_from(&[0; 8]).unwrap();
        let err = op.on_input(Input { port: "image", index: 0, message: &depth }, &mut rec.outputs(&spec)).unwrap_err();
        assert!(err.to_string().contains("input `image`") && err.to_string().contains("depth16"), "{err}");
    }
}
