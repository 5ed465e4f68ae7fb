//! The images the vision operators take, read once from their messages: colour as `rgb8`
//! (grey expanded), depth in metres (0 = none) with the camera's intrinsics when the message is
//! an RGB-D frame.

use cellflow_api::OperatorError;
use cellflow_api::schemas::{Encoding, ImageRef, ImageView, MessageBuf, MessageKind, RgbdFrameView, WireError};

use crate::segmentation::{PinholeIntrinsics, RgbdImage};

/// An owned colour image with optional depth.
#[derive(Clone, Debug, PartialEq)]
pub struct ColourImage {
    pub frame_id: String,
    pub timestamp_ns: u64,
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<[u8; 3]>,
    /// Metres, 0 where there is no reading (non-finite readings become 0).
    pub depth_m: Option<Vec<f32>>,
    pub intrinsics: Option<PinholeIntrinsics>,
}

fn colour_of(image: &ImageRef<'_>) -> Result<Vec<[u8; 3]>, OperatorError> {
    match image.encoding() {
        Encoding::Rgb8 => Ok(image.rgb8()?.to_vec()),
        Encoding::Mono8 => Ok(image.mono8()?.iter().map(|&g| [g, g, g]).collect()),
        other => Err(OperatorError::BadInput(format!("a colour image is rgb8 or mono8, not {}", other.name()))),
    }
}

fn depth_of(image: &ImageRef<'_>) -> Result<Vec<f32>, WireError> {
    let clean = |z: f32| if z.is_finite() && z > 0.0 { z } else { 0.0 };
    Ok(match image.encoding() {
        Encoding::Depth16 => {
            let scale = image.depth_scale() as f32;
            image.depth16()?.iter().map(|&d| clean(d as f32 / scale)).collect()
        }
        Encoding::Depth32f => image.depth32f()?.iter().map(|&z| clean(z)).collect(),
        other => {
            return Err(WireError::Invalid {
                kind: "image",
                what: format!("{} is not a depth encoding", other.name()),
            });
        }
    })
}

impl ColourImage {
    /// From a `cellflow/RgbdFrame` (colour, depth, intrinsics) or a `cellflow/Image` (colour).
    pub fn from_message(msg: &MessageBuf) -> Result<ColourImage, OperatorError> {
        match msg.raw()?.kind() {
            MessageKind::RgbdFrame => {
                let f = RgbdFrameView::parse(msg)?;
                let (w, h) = (f.colour.width() as usize, f.colour.height() as usize);
                let depth = depth_of(&f.depth)?;
                if depth.len() != w * h {
                    return Err(OperatorError::BadInput(format!(
                        "depth is {}x{}, colour {w}x{h}",
                        f.depth.width(),
                        f.depth.height()
                    )));
                }
                let k = f.intrinsics;
                Ok(ColourImage {
                    frame_id: f.frame_id.to_string(),
                    timestamp_ns: f.timestamp_ns,
                    width: w,
                    height: h,
                    rgb: colour_of(&f.colour)?,
                    depth_m: Some(depth),
                    intrinsics: Some(PinholeIntrinsics { fx: k.fx, fy: k.fy, cx: k.cx, cy: k.cy }),
                })
            }
            MessageKind::Image => {
                let v = ImageView::parse(msg)?;
                Ok(ColourImage {
                    frame_id: v.frame_id.to_string(),
                    timestamp_ns: v.timestamp_ns,
                    width: v.image.width() as usize,
                    height: v.image.height() as usize,
                    rgb: colour_of(&v.image)?,
                    depth_m: None,
                    intrinsics: None,
                })
            }
            other => Err(OperatorError::BadInput(format!(
                "expected a cellflow/RgbdFrame or cellflow/Image, got {}",
                other.type_name()
            ))),
        }
    }

    /// The image as the segmenter takes it; `use_depth = false` ignores the depth.
    pub fn as_rgbd(&self, use_depth: bool) -> RgbdImage<'_> {
        RgbdImage {
            width: self.width,
            height: self.height,
            rgb: &self.rgb,
            depth_m: self.depth_m.as_deref().filter(|_| use_depth),
            intrinsics: self.intrinsics,
        }
    }
}
